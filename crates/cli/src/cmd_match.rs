//! `mvassoc match`: correspondences between two images with a learned matcher.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};
use mvassoc_matchers::xfeat::{XFeat, XFeatConfig, XFeatMode};
use mvassoc_matchers::{Correspondence, Matcher};

/// Which matcher to run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum MatcherKind {
    /// XFeat (CVPR 2024) with its published weights (fetched on first use).
    Xfeat,
    /// LoFTR (CVPR 2021): needs --weights (the official outdoor_ds.ckpt or kornia's
    /// loftr_outdoor.ckpt); --loftr-config selects another kornia configuration.
    Loftr,
}

/// XFeat's matching procedure.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ModeArg {
    /// Top-k keypoints, mutual nearest neighbours with a cosine threshold.
    Sparse,
    /// XFeat*: coarse dense features at two scales with sub-pixel refinement.
    Semidense,
}

#[derive(clap::Args, Debug, Clone)]
pub struct MatchArgs {
    /// The matcher.
    #[arg(long, value_enum, default_value = "xfeat")]
    pub matcher: MatcherKind,
    /// First image (any format the image crate reads; converted to grayscale).
    #[arg(long)]
    pub image_a: PathBuf,
    /// Second image.
    #[arg(long)]
    pub image_b: PathBuf,
    /// Matching procedure.
    #[arg(long, value_enum, default_value = "semidense")]
    pub mode: ModeArg,
    /// Resize both images to WxH (e.g. 1280x720) before matching; the output is
    /// still in pixels of the images as given.
    #[arg(long, value_parser = parse_size)]
    pub size: Option<(u32, u32)>,
    /// Write the correspondences as JSON here (atomically); default: stdout.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write a side-by-side picture of the matches (PNG or JPEG by extension).
    #[arg(long)]
    pub draw: Option<PathBuf>,
    /// Model cache folder (default: $MVASSOC_MODELS_DIR, else the XDG cache).
    #[arg(long)]
    pub models_dir: Option<PathBuf>,
    /// Features kept per image.
    #[arg(long, default_value_t = 4096)]
    pub top_k: usize,
    /// LoFTR weights (a Lightning checkpoint or a plain state dict).
    #[arg(long, value_name = "FILE")]
    pub weights: Option<PathBuf>,
    /// LoFTR configuration as JSON with kornia's keys (default: the outdoor model).
    #[arg(long, value_name = "FILE")]
    pub loftr_config: Option<PathBuf>,
    /// Compute device: cpu, cuda, cuda:N or auto (CUDA needs the `cuda` build feature).
    #[arg(long, default_value = "cpu")]
    pub device: String,
}

/// `WxH` with positive integers.
pub fn parse_size(s: &str) -> std::result::Result<(u32, u32), String> {
    let bad = || format!("bad size '{s}': expected WxH with positive integers, e.g. 1280x720");
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    let w: u32 = w.trim().parse().map_err(|_| bad())?;
    let h: u32 = h.trim().parse().map_err(|_| bad())?;
    if w == 0 || h == 0 || w > 1 << 15 || h > 1 << 15 {
        return Err(bad());
    }
    Ok((w, h))
}

fn read_image(path: &Path, what: &str) -> Result<image::DynamicImage> {
    if !path.is_file() {
        bail!("{what} {}: no such file", path.display());
    }
    image::open(path).with_context(|| format!("cannot read {what} {}", path.display()))
}

/// Map a pixel of a `from`-sized image to the `to`-sized image (OpenCV convention).
fn rescale(p: [f32; 2], from: (u32, u32), to: (u32, u32)) -> [f32; 2] {
    let sx = to.0 as f32 / from.0 as f32;
    let sy = to.1 as f32 / from.1 as f32;
    [(p[0] + 0.5) * sx - 0.5, (p[1] + 0.5) * sy - 0.5]
}

/// The JSON document `{"keypoints_a": [[x, y], ...], "keypoints_b": [...], "confidence": [...]}`.
pub fn matches_json(m: &[Correspondence]) -> String {
    let pts = |f: &dyn Fn(&Correspondence) -> [f32; 2]| {
        serde_json::Value::Array(m.iter().map(|c| { let p = f(c); serde_json::json!([p[0], p[1]]) }).collect())
    };
    let doc = serde_json::json!({
        "keypoints_a": pts(&|c| c.pa),
        "keypoints_b": pts(&|c| c.pb),
        "confidence": m.iter().map(|c| c.confidence).collect::<Vec<_>>(),
    });
    doc.to_string()
}

/// Write `bytes` to `path` through a temporary file in the same folder.
fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let mut tmp = tempfile::NamedTempFile::new_in(dir).with_context(|| format!("cannot write in {}", dir.display()))?;
    tmp.write_all(bytes).with_context(|| format!("cannot write {}", path.display()))?;
    tmp.persist(path).map_err(|e| anyhow!("cannot write {}: {}", path.display(), e.error))?;
    Ok(())
}

pub fn run(args: &MatchArgs) -> Result<()> {
    let ia = read_image(&args.image_a, "image A")?;
    let ib = read_image(&args.image_b, "image B")?;
    let (da, db) = ((ia.width(), ia.height()), (ib.width(), ib.height()));
    let (ga, gb) = (ia.to_luma8(), ib.to_luma8());
    let (wa, wb) = match args.size {
        Some((w, h)) => {
            let f = image::imageops::FilterType::Triangle;
            (image::imageops::resize(&ga, w, h, f), image::imageops::resize(&gb, w, h, f))
        }
        None => (ga, gb),
    };
    if wa.width() < 32 || wa.height() < 32 || wb.width() < 32 || wb.height() < 32 {
        bail!("images must be at least 32x32 pixels (got {}x{} and {}x{})", wa.width(), wa.height(), wb.width(), wb.height());
    }
    let device = mvassoc_matchers::select_device(&args.device)?;
    let matcher: Box<dyn Matcher> = match args.matcher {
        MatcherKind::Xfeat => {
            let mode = match args.mode {
                ModeArg::Sparse => XFeatMode::Sparse,
                ModeArg::Semidense => XFeatMode::SemiDense,
            };
            let weights = mvassoc_matchers::weights::ensure_xfeat(args.models_dir.as_deref())?;
            let cfg = XFeatConfig { mode, top_k: args.top_k, ..XFeatConfig::default() };
            Box::new(XFeat::load(&weights, cfg, &device)?)
        }
        MatcherKind::Loftr => {
            let Some(weights) = &args.weights else {
                bail!("--matcher loftr needs --weights FILE (the official outdoor_ds.ckpt or kornia's loftr_outdoor.ckpt)")
            };
            let cfg = match &args.loftr_config {
                Some(p) => mvassoc_matchers::loftr::LoftrConfig::from_json_file(p).map_err(anyhow::Error::msg)?,
                None => mvassoc_matchers::loftr::LoftrConfig::default(),
            };
            Box::new(mvassoc_matchers::loftr::Loftr::load(weights, cfg, &device)?)
        }
    };
    let mut m = matcher.match_pair(&wa, &wb, None)?;
    if args.size.is_some() {
        for c in &mut m {
            c.pa = rescale(c.pa, wa.dimensions(), da);
            c.pb = rescale(c.pb, wb.dimensions(), db);
        }
    }
    let json = matches_json(&m);
    match &args.out {
        Some(p) => {
            write_atomically(p, json.as_bytes())?;
            eprintln!("{}: {} correspondences -> {}", matcher.name(), m.len(), p.display());
        }
        None => println!("{json}"),
    }
    if let Some(p) = &args.draw {
        let pic = mvassoc_matchers::draw::draw_matches(&ia.to_rgb8(), &ib.to_rgb8(), &m);
        let ext = p.extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase());
        let fmt = match ext.as_deref() {
            Some("jpg") | Some("jpeg") => image::ImageFormat::Jpeg,
            Some("png") => image::ImageFormat::Png,
            _ => bail!("--draw {}: use a .png or .jpg file name", p.display()),
        };
        let mut buf = std::io::Cursor::new(Vec::new());
        pic.write_to(&mut buf, fmt).with_context(|| format!("cannot encode {}", p.display()))?;
        write_atomically(p, buf.get_ref())?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_parse_or_fail_with_the_value() {
        assert_eq!(parse_size("1280x720"), Ok((1280, 720)));
        assert_eq!(parse_size("64X48"), Ok((64, 48)));
        for bad in ["", "1280", "0x10", "ax3", "12x-3", "1x2x3"] {
            let e = parse_size(bad).unwrap_err();
            assert!(e.contains(bad), "{e}");
        }
    }

    #[test]
    fn rescale_follows_the_pixel_centre_convention() {
        assert_eq!(rescale([0.0, 0.0], (10, 10), (10, 10)), [0.0, 0.0]);
        assert_eq!(rescale([-0.5, -0.5], (10, 10), (20, 40)), [-0.5, -0.5]);
        assert_eq!(rescale([9.5, 9.5], (10, 10), (20, 40)), [19.5, 39.5]);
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
    fn missing_image_is_a_one_line_error_naming_it() {
        let args = MatchArgs {
            matcher: MatcherKind::Xfeat,
            image_a: PathBuf::from("/nonexistent/a.png"),
            image_b: PathBuf::from("/nonexistent/b.png"),
            mode: ModeArg::Sparse,
            size: None,
            out: None,
            draw: None,
            models_dir: None,
            top_k: 16,
            weights: None,
            loftr_config: None,
            device: "cpu".into(),
        };
        let e = format!("{:#}", run(&args).unwrap_err());
        assert!(e.contains("/nonexistent/a.png") && !e.contains('\n'), "{e}");
        let d = tempfile::tempdir().unwrap();
        let junk = d.path().join("junk.png");
        std::fs::write(&junk, b"not an image").unwrap();
        let e = format!("{:#}", run(&MatchArgs { image_a: junk.clone(), ..args }).unwrap_err());
        assert!(e.contains("junk.png") && !e.contains('\n'), "{e}");
    }
}
