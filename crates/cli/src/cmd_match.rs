//! `mvassoc match`: correspondences between two images with a learned matcher.

use crate::common::write_output;
use crate::matcher_args::MatcherArgs;
use anyhow::{bail, Context, Result};
use mvassoc_geometry::{ImageSize, Pixel, Resize};
use mvassoc_matchers::Correspondence;
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug, Clone)]
pub struct MatchArgs {
    #[command(flatten)]
    pub matcher: MatcherArgs,
    /// First image (any format the image crate reads; the matcher makes its own grayscale
    /// from the colours, as its reference does).
    #[arg(long, value_name = "FILE")]
    pub image_a: PathBuf,
    /// Second image.
    #[arg(long, value_name = "FILE")]
    pub image_b: PathBuf,
    /// Resize both images to WxH (e.g. 1280x720) before matching; the output is
    /// still in pixels of the images as given.
    #[arg(long, value_name = "WxH")]
    pub size: Option<ImageSize>,
    /// Write the correspondences as JSON here (atomically); default: stdout.
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Write a side-by-side picture of the matches (PNG or JPEG by extension).
    #[arg(long, value_name = "FILE")]
    pub draw: Option<PathBuf>,
}

fn read_image(path: &Path, what: &str) -> Result<image::DynamicImage> {
    if !path.is_file() {
        bail!("{what} {}: no such file", path.display());
    }
    image::open(path).with_context(|| format!("cannot read {what} {}", path.display()))
}

/// The JSON document `{"keypoints_a": [[x, y], ...], "keypoints_b": [...], "confidence": [...]}`.
pub fn matches_json(m: &[Correspondence]) -> String {
    let pts = |f: &dyn Fn(&Correspondence) -> [f32; 2]| {
        serde_json::Value::Array(m.iter().map(|c| serde_json::json!(f(c))).collect())
    };
    serde_json::json!({
        "keypoints_a": pts(&|c| c.pa),
        "keypoints_b": pts(&|c| c.pb),
        "confidence": m.iter().map(|c| c.confidence).collect::<Vec<_>>(),
    })
    .to_string()
}

fn size_of(img: &image::RgbImage) -> ImageSize {
    ImageSize::new(img.width(), img.height())
}

/// Maps a correspondence end back to the image as given (OpenCV convention).
fn back(p: [f32; 2], r: &Resize) -> [f32; 2] {
    let q = r.apply(&Pixel::new(p[0] as f64, p[1] as f64));
    [q.x as f32, q.y as f32]
}

pub fn run(args: &MatchArgs) -> Result<()> {
    let ia = read_image(&args.image_a, "image A")?;
    let ib = read_image(&args.image_b, "image B")?;
    let (ga, gb) = (ia.to_rgb8(), ib.to_rgb8());
    let (wa, wb) = match args.size {
        Some(s) => {
            let f = image::imageops::FilterType::Triangle;
            (image::imageops::resize(&ga, s.width, s.height, f), image::imageops::resize(&gb, s.width, s.height, f))
        }
        None => (ga.clone(), gb.clone()),
    };
    if wa.width() < 32 || wa.height() < 32 || wb.width() < 32 || wb.height() < 32 {
        bail!("images must be at least 32x32 pixels (got {}x{} and {}x{})", wa.width(), wa.height(), wb.width(), wb.height());
    }
    let matcher = args.matcher.load()?;
    let mut m = matcher.match_pair(&matcher.input(&wa), &matcher.input(&wb), None)?;
    let (ra, rb) = (Resize::new(size_of(&wa), size_of(&ga)), Resize::new(size_of(&wb), size_of(&gb)));
    for c in &mut m {
        c.pa = back(c.pa, &ra);
        c.pb = back(c.pb, &rb);
    }
    let json = matches_json(&m);
    match &args.out {
        Some(p) => {
            write_output(p, &json)?;
            eprintln!("{}: {} correspondences -> {}", matcher.name(), m.len(), p.display());
        }
        None => println!("{json}"),
    }
    if let Some(p) = &args.draw {
        let pic = mvassoc_matchers::draw::draw_matches(&ga, &gb, &m);
        let ext = p.extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase());
        let fmt = match ext.as_deref() {
            Some("jpg") | Some("jpeg") => image::ImageFormat::Jpeg,
            Some("png") => image::ImageFormat::Png,
            _ => bail!("--draw {}: use a .png or .jpg file name", p.display()),
        };
        let mut buf = std::io::Cursor::new(Vec::new());
        pic.write_to(&mut buf, fmt).with_context(|| format!("cannot encode {}", p.display()))?;
        if let Some(d) = p.parent().filter(|d| !d.as_os_str().is_empty()) {
            mvassoc_datasets::io::create_dir_all(d)?;
        }
        mvassoc_datasets::io::write_atomic(p, buf.get_ref())?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct T {
        #[command(flatten)]
        m: MatchArgs,
    }

    fn parse(args: &[&str]) -> Result<MatchArgs, clap::Error> {
        T::try_parse_from(std::iter::once("match").chain(args.iter().copied())).map(|t| t.m)
    }

    #[test]
    fn flags_parse_and_bad_sizes_are_refused() {
        let a = parse(&["--image-a", "a.png", "--image-b", "b.png", "--mode", "semidense", "--size", "1280x720"]).unwrap();
        assert_eq!(a.size, Some(ImageSize::new(1280, 720)));
        assert_eq!(a.matcher.xfeat_mode, crate::matcher_args::XFeatModeArg::Semidense);
        for bad in ["1280", "0x10", "ax3"] {
            assert!(parse(&["--image-a", "a", "--image-b", "b", "--size", bad]).is_err(), "{bad}");
        }
    }

    #[test]
    fn json_shape() {
        let m = [Correspondence { pa: [1.0, 2.0], pb: [3.0, 4.5], confidence: 0.5 }];
        let v: serde_json::Value = serde_json::from_str(&matches_json(&m)).unwrap();
        assert_eq!(v["keypoints_a"][0][1], 2.0);
        assert_eq!(v["keypoints_b"][0][1], 4.5);
        assert_eq!(v["confidence"][0], 0.5);
    }

    #[test]
    fn missing_or_unreadable_image_is_a_one_line_error_naming_it() {
        let args = parse(&["--image-a", "/nonexistent/a.png", "--image-b", "/nonexistent/b.png"]).unwrap();
        let e = format!("{:#}", run(&args).unwrap_err());
        assert!(e.contains("/nonexistent/a.png") && !e.contains('\n'), "{e}");
        let d = tempfile::tempdir().unwrap();
        let junk = d.path().join("junk.png");
        std::fs::write(&junk, b"not an image").unwrap();
        let e = format!("{:#}", run(&MatchArgs { image_a: junk.clone(), ..args }).unwrap_err());
        assert!(e.contains("junk.png") && !e.contains('\n'), "{e}");
    }
}
