//! Per-layer throughput of the LoFTR CPU kernels at the shapes of a 1280x720 image (random
//! inputs and weights): every backbone conv shape (im2col GEMM and, for 3x3 stride-1 layers,
//! Winograd F(2x2, 3x3)) and the coarse transformer on a masked frame's token counts (weights
//! from `tools/loftr_bench.py --prepare` when present). Prints best-of-3 seconds and GFLOP/s.
//!
//!   cargo bench -p mvassoc-matchers --bench loftr_layers
//!   RAYON_NUM_THREADS=1 cargo bench -p mvassoc-matchers --bench loftr_layers   # per core

use std::time::Instant;

use candle_core::{Device, Tensor};
use mvassoc_matchers::conv;
use mvassoc_matchers::loftr::{Loftr, LoftrConfig};

fn best_of(n: usize, mut f: impl FnMut()) -> f64 {
    (0..n)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

fn main() {
    let dev = Device::Cpu;
    println!("threads: {}", rayon::current_num_threads());
    // (name, cin, cout, k, stride, input h, input w) of ResNetFPN_8_2 at 1280x720
    let shapes = [
        ("conv1 7x7/2 1->128", 1usize, 128usize, 7usize, 2usize, 720usize, 1280usize),
        ("layer1 3x3 128->128", 128, 128, 3, 1, 360, 640),
        ("layer2.0 3x3/2 128->196", 128, 196, 3, 2, 360, 640),
        ("layer2 3x3 196->196", 196, 196, 3, 1, 180, 320),
        ("layer3.0 3x3/2 196->256", 196, 256, 3, 2, 180, 320),
        ("layer3 3x3 256->256", 256, 256, 3, 1, 90, 160),
        ("layer3_outconv 1x1 256->256", 256, 256, 1, 1, 90, 160),
        ("layer2_outconv2 3x3 256->256", 256, 256, 3, 1, 180, 320),
        ("layer1_outconv2 3x3 196->196", 196, 196, 3, 1, 360, 640),
    ];
    println!("{:32} {:>7} {:>18} {:>18}", "layer", "GFLOP", "im2col s (GF/s)", "winograd s (eff.)");
    for (name, cin, cout, k, s, h, w) in shapes {
        let x = Tensor::randn(0f32, 1f32, (1, cin, h, w), &dev).unwrap();
        let wt = Tensor::randn(0f32, 0.05f32, (cout, cin, k, k), &dev).unwrap();
        let (oh, ow) = ((h + 2 * (k / 2) - k) / s + 1, (w + 2 * (k / 2) - k) / s + 1);
        let gf = 2.0 * (oh * ow * cout * cin * k * k) as f64 / 1e9;
        let t = best_of(3, || {
            conv::conv2d_fused(&x, &wt, k / 2, s, &conv::Epilogue::NONE).unwrap();
        });
        let wg = if k == 3 && s == 1 {
            let u = conv::winograd_weights(&wt).unwrap();
            let tw = best_of(3, || {
                conv::conv3x3_winograd(&x, &u, cout, 1, &conv::Epilogue::NONE).unwrap();
            });
            format!("{tw:8.3} ({:5.0})", gf / tw)
        } else {
            "-".into()
        };
        println!("{name:32} {gf:7.1} {t:8.3} ({:6.0}) {wg:>18}", gf / t);
    }
    // The inputs of `tools/loftr_bench.py --prepare`: $MVASSOC_LOFTR_BENCH_DIR, else target/loftr-bench.
    let dir = match std::env::var_os("MVASSOC_LOFTR_BENCH_DIR").filter(|v| !v.is_empty()) {
        Some(d) => std::path::PathBuf::from(d),
        None => std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target/loftr-bench"),
    };
    let weights = &dir.join("loftr_outdoor_random.pt");
    if !weights.exists() {
        println!("(no {}: transformer skipped; run tools/loftr_bench.py --prepare)", weights.display());
        return;
    }
    let model = Loftr::load(weights, LoftrConfig::default(), &dev).unwrap();
    // the benchmark frame's unmasked coarse tokens at 1280x720 (66 % and 58 % of 14400)
    let (l, s) = (9500usize, 8350usize);
    let f0 = Tensor::randn(0f32, 1f32, (1, l, 256), &dev).unwrap();
    let f1 = Tensor::randn(0f32, 1f32, (1, s, 256), &dev).unwrap();
    // 8 layers, each on both sides: 4 C^2 (q, k, v, merge) + 4 C^2 + 2 C^2 (MLP) MACs per token
    let gf = 8.0 * (l + s) as f64 * 2.0 * 10.0 * 256.0 * 256.0 / 1e9;
    let t = best_of(3, || {
        model.parts.loftr_coarse.forward(&f0, &f1).unwrap();
    });
    println!("coarse transformer {l}+{s} tokens {gf:7.1} GFLOP {t:8.3} s ({:.0} GF/s)", gf / t);
}
