//! `mvassoc project` and `mvassoc homography`.

use crate::common::{camera, parse_pair, DatasetArgs};
use anyhow::{bail, Result};
use mvassoc_geometry::{max_transfer_difference, paper_homography, plane_homography, ImageSize, WorldPoint};

#[derive(clap::Args, Debug)]
pub struct ProjectArgs {
    #[command(flatten)]
    pub dataset: DatasetArgs,
    /// Camera number, 1-based as in the paper (C1..C7).
    #[arg(long, value_name = "N")]
    pub camera: usize,
    /// World point X,Y,Z in the dataset's unit (cm for WILDTRACK).
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_world, allow_hyphen_values = true)]
    pub world: WorldPoint,
}

fn parse_world(s: &str) -> Result<WorldPoint, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|t| t.trim().parse::<f64>().map_err(|_| format!("'{t}' is not a number")))
        .collect::<Result<_, _>>()?;
    if v.len() != 3 || v.iter().any(|x| !x.is_finite()) {
        return Err(format!("'{s}' is not three finite numbers X,Y,Z"));
    }
    Ok(WorldPoint::new(v[0], v[1], v[2]))
}

pub fn project(args: &ProjectArgs) -> Result<()> {
    let ds = args.dataset.open()?;
    let c = camera(args.camera, ds.num_cameras())?;
    let cam = ds.camera(c)?;
    match cam.project(&args.world) {
        Some(p) => {
            println!("{} {}", p.x, p.y);
            if !cam.size.contains(&p) {
                eprintln!("note: the pixel lies outside the {} image of camera {c}", cam.size);
            }
            Ok(())
        }
        None => bail!("world point ({}, {}, {}) is behind camera {c}", args.world.x, args.world.y, args.world.z),
    }
}

#[derive(clap::Args, Debug)]
pub struct HomographyArgs {
    #[command(flatten)]
    pub dataset: DatasetArgs,
    /// Camera pair A,B (1-based): H maps pixels of A to pixels of B.
    #[arg(long, value_name = "A,B", value_parser = parse_pair)]
    pub pair: (usize, usize),
    /// Height of the plane the homography is exact for, in centimetres.
    #[arg(long, default_value_t = 100.0, value_name = "CM")]
    pub plane_height_cm: f64,
    /// Working resolution the homography is expressed in.
    #[arg(long, default_value = "1280x720", value_name = "WxH")]
    pub size: ImageSize,
    /// RANSAC inlier tolerance in pixels.
    #[arg(long, default_value_t = 10.0, value_name = "PX")]
    pub ransac_px: f64,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
    /// Also refine the pair's ground homography (plane Z = 0) from the feet
    /// of the annotated people over all frames (or --frames), and print it
    /// with the median foot transfer residual before and after.
    #[arg(long)]
    pub refine: bool,
    /// Frames the refinement uses: `A-B`, `0,5,10` or `first:N` (all when omitted).
    #[arg(long, value_name = "RANGE", requires = "refine")]
    pub frames: Option<String>,
}

/// The refinement of a pair's ground homography from the dataset's annotations.
fn refine_pair(
    ds: &mvassoc_datasets::Dataset,
    a: mvassoc_datasets::CameraIndex,
    b: mvassoc_datasets::CameraIndex,
    args: &HomographyArgs,
) -> Result<mvassoc_assoc::refine::Refinement> {
    let frames = crate::common::selected_frames(ds, args.frames.as_deref())?;
    let annotations = frames.iter().map(|&f| ds.annotations(f)).collect::<Result<Vec<_>, _>>()?;
    let geom = mvassoc_pipeline::pair::PairGeometry::new(ds, a, b, args.size, args.plane_height_cm)?;
    let prepared = mvassoc_pipeline::method::PreparedPair::new(&ds.description, &geom, &annotations, None, &Default::default())?;
    Ok(prepared.refinement)
}

pub fn homography(args: &HomographyArgs) -> Result<()> {
    let ds = args.dataset.open()?;
    let (a, b) = (camera(args.pair.0, ds.num_cameras())?, camera(args.pair.1, ds.num_cameras())?);
    let (ca, cb) = (ds.camera(a)?.scaled_to(args.size), ds.camera(b)?.scaled_to(args.size));
    let h = ds.description.cm(args.plane_height_cm);
    let fit = paper_homography(&ca, &cb, &ds.description.grid_points(), h, args.ransac_px)
        .map_err(|e| anyhow::anyhow!("pair ({},{}): {e}", args.pair.0, args.pair.1))?;
    let exact = plane_homography(&ca, &cb, h)?;
    let diff = max_transfer_difference(&fit.homography, &exact, &exact, args.size, args.size, 2);
    let m = fit.homography.row_major();
    let refined = if args.refine { Some(refine_pair(&ds, a, b, args)?) } else { None };
    if args.json {
        let mut v = serde_json::json!({
            "pair": [args.pair.0, args.pair.1], "size": args.size.to_string(),
            "plane_height_cm": args.plane_height_cm, "h": m,
            "inliers": fit.inlier_count, "max_difference_px": diff,
        });
        if let Some(r) = &refined {
            v["ground_refinement"] = serde_json::to_value(r)?;
        }
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        for r in 0..3 {
            println!("{:.10e} {:.10e} {:.10e}", m[3 * r], m[3 * r + 1], m[3 * r + 2]);
        }
        println!(
            "inliers: {} grid points; largest difference to the closed form over the overlap: {:.6} px",
            fit.inlier_count, diff
        );
        if let Some(r) = &refined {
            let print = |name: &str, h: &[f64; 9]| {
                println!("{name}:");
                for row in h.chunks(3) {
                    println!("{:.10e} {:.10e} {:.10e}", row[0], row[1], row[2]);
                }
            };
            print("ground homography (Z = 0) from the calibration", &r.initial);
            print(&format!("refined from the feet of {} associated pairs ({:?} start)", r.pairs, r.start), &r.refined);
            let px = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.3} px"));
            println!(
                "median foot transfer residual: before {}, after {}",
                px(r.residual_before_px),
                px(r.residual_after_px)
            );
        }
    }
    Ok(())
}
