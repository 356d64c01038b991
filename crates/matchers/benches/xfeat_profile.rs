//! Wall and CPU time per iteration of the XFeat operations on two 1280x720
//! images (same work as benches/xfeat.rs, without criterion), plus per-layer
//! times of the forward pass. Usage:
//! `cargo bench -p mvassoc-matchers --bench xfeat_profile -- [sparse|semidense|all|layers] [iters]`
use std::path::PathBuf;

use candle_core::Device;

#[path = "timing/mod.rs"]
mod timing;
use timing::time;
use mvassoc_matchers::xfeat::{net, ops::Planes, XFeat, XFeatConfig, XFeatMode};


fn image(name: &str) -> mvassoc_matchers::MatcherImage {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/matchers/xfeat").join(name);
    let g = image::open(p).expect("fixture").to_luma8();
    mvassoc_matchers::MatcherImage::from_gray(&image::imageops::resize(&g, 1280, 720, image::imageops::FilterType::Triangle))
}


fn main() {
    let args: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with("--")).collect();
    let what = args.first().cloned().unwrap_or_else(|| "all".into());
    let iters: usize = args.get(1).and_then(|v| v.parse().ok()).unwrap_or(10);
    let Some(w) = mvassoc_matchers::weights::cached_xfeat(None) else {
        eprintln!("no cached XFeat weights");
        return;
    };
    let a = image("astronaut_a.png");
    let b = image("astronaut_b.png");
    let sparse = XFeat::load(&w, XFeatConfig::with_mode(XFeatMode::Sparse), &Device::Cpu).unwrap();
    let star = XFeat::load(&w, XFeatConfig::with_mode(XFeatMode::SemiDense), &Device::Cpu).unwrap();
    if what == "sparse" || what == "all" {
        time("sparse_detect_describe_pair_top4096", iters, || {
            let (fa, fb) = sparse.detect_and_compute_pair(&a, &b, 4096, None).unwrap();
            fa.keypoints.len() + fb.keypoints.len()
        });
        time("sparse_match_pair_top4096", iters, || sparse.match_sparse(&a, &b, None).unwrap().len());
    }
    if what == "semidense" || what == "all" {
        time("semidense_xfeat_star_pair_top4096", iters, || star.match_semidense(&a, &b, None).unwrap().len());
    }
    if what == "layers" {
        let n = net::load_pth(&w, &Device::Cpu).unwrap();
        let img = Planes::new(1, 704, 1280, (0..704 * 1280).map(|i| ((i * 7919) % 255) as f32 / 255.0).collect());
        let _ = n.profile(&img).unwrap();
        let p = n.profile(&img).unwrap();
        for (k, v) in &p {
            println!("{k:40} {v:8.2} ms");
        }
        println!("total {:.1} ms", p.iter().map(|x| x.1).sum::<f64>());
    }
}
