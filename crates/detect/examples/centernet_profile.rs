//! Times one CenterNet inference per op (`MVASSOC_TFJS_PROFILE`); the model
//! from `MVASSOC_CENTERNET` or the cache.
fn main() {
    let path = std::env::var_os("MVASSOC_CENTERNET")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| mvassoc_detect::weights::ensure(mvassoc_detect::weights::Model::CenterNet, None).expect("the model"));
    let net = mvassoc_detect::centernet::CenterNet::load(&path).expect("loads");
    let img = image::RgbImage::from_fn(512, 512, |x, y| image::Rgb([(x % 251) as u8, (y % 241) as u8, ((x + y) % 239) as u8]));
    for _ in 0..3 {
        let t = std::time::Instant::now();
        net.raw(&img).expect("runs");
        eprintln!("total {:.1} ms", t.elapsed().as_secs_f64() * 1e3);
    }
}
