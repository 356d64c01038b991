//! Writes the bundled annotation fixture `fixtures/wildtrack-mini`: 40 frames
//! of 20 people modelled as upright cylinders (radius 25 cm, 155-195 cm tall,
//! at least 1 m apart, placed afresh each frame), projected into WILDTRACK's
//! real cameras. Run: `cargo run -p mvassoc-datasets --example cylinder_fixture`.

use mvassoc_datasets::scene::{annotate, random_cylinders};
use mvassoc_datasets::{load_cameras, write_annotations, DatasetDescription, DatasetKind};
use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../fixtures");
    let desc = DatasetDescription::of(DatasetKind::Wildtrack);
    let cams = load_cameras(&root.join("wildtrack-calibrations"), &desc)?;
    let out = root.join("wildtrack-mini/annotations_positions");
    std::fs::create_dir_all(&out)?;
    for f in 0..40u64 {
        let people = random_cylinders(&desc, 20, 100.0, 1000 + f);
        write_annotations(&out.join(format!("{:08}.json", 5 * f)), &annotate(&desc, &cams, &people))?;
    }
    println!("wrote 40 frames to {}", out.display());
    Ok(())
}
