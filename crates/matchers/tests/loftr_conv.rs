//! The LoFTR convolution kernel against candle's conv2d.

use candle_core::{Device, Tensor};
use mvassoc_matchers::loftr::conv;

#[test]
fn im2col_conv_matches_candle() {
    let dev = Device::Cpu;
    for &(cin, cout, k, s, h, w) in &[
        (1usize, 8usize, 7usize, 2usize, 37usize, 50usize),
        (5, 7, 3, 1, 19, 23),
        (5, 7, 3, 2, 19, 23),
        (6, 4, 1, 2, 17, 12),
        (6, 4, 1, 1, 17, 12),
    ] {
        let x = Tensor::randn(0f32, 1.0, (2, cin, h, w), &dev).unwrap();
        let wt = Tensor::randn(0f32, 1.0, (cout, cin, k, k), &dev).unwrap();
        for pad in [k / 2, 0] {
            let a = conv::conv2d(&x, &wt, pad, s).unwrap();
            let b = x.conv2d(&wt, pad, s, 1, 1).unwrap();
            assert_eq!(a.dims(), b.dims());
            // the non-CPU fallback with an epilogue
            let r = Tensor::randn(0f32, 1.0, a.dims(), &dev).unwrap();
            let sc: Vec<f32> = (0..cout).map(|i| 0.5 + i as f32 * 0.1).collect();
            let sh: Vec<f32> = (0..cout).map(|i| -0.2 + i as f32 * 0.05).collect();
            let ep = conv::Epilogue { bn: Some((&sc, &sh)), residual: Some(&r), act: conv::Act::Leaky(0.01) };
            let fa = conv::conv2d_fused(&x, &wt, pad, s, &ep).unwrap();
            let fb = conv::conv2d_candle(&x, &wt, pad, s, &ep).unwrap();
            let d = (fa - fb).unwrap().abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar::<f32>().unwrap();
            assert!(d < 1e-4, "fused vs candle k{k} s{s} p{pad}: {d}");
            let d = (a - b).unwrap().abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar::<f32>().unwrap();
            assert!(d < 1e-4, "k{k} s{s} p{pad}: {d}");
        }
    }
}

#[test]
#[ignore = "timing"]
fn conv_timing() {
    let dev = Device::Cpu;
    let x = Tensor::randn(0f32, 1.0, (1, 128, 360, 640), &dev).unwrap();
    let wt = Tensor::randn(0f32, 1.0, (128, 128, 3, 3), &dev).unwrap();
    let fl = 2.0 * 128.0 * 128.0 * 9.0 * 360.0 * 640.0;
    for _ in 0..2 {
        let t = std::time::Instant::now();
        let _a = conv::conv2d(&x, &wt, 1, 1).unwrap();
        let e = t.elapsed().as_secs_f64();
        eprintln!("im2col: {e:.3}s {:.1} GFLOP/s", fl / e / 1e9);
        let t = std::time::Instant::now();
        let _b = x.conv2d(&wt, 1, 1, 1, 1).unwrap();
        let e = t.elapsed().as_secs_f64();
        eprintln!("candle: {e:.3}s {:.1} GFLOP/s", fl / e / 1e9);
    }
}

#[test]
fn winograd_matches_im2col() {
    let dev = Device::Cpu;
    for &(cin, cout, h, w) in &[(8usize, 5usize, 13usize, 18usize), (16, 12, 20, 7), (9, 3, 3, 4)] {
        let x = Tensor::randn(0f32, 1.0, (2, cin, h, w), &dev).unwrap();
        let wt = Tensor::randn(0f32, 1.0, (cout, cin, 3, 3), &dev).unwrap();
        let r = Tensor::randn(0f32, 1.0, (2, cout, h, w), &dev).unwrap();
        let sc: Vec<f32> = (0..cout).map(|i| 0.5 + i as f32 * 0.1).collect();
        let sh: Vec<f32> = (0..cout).map(|i| -0.2 + i as f32 * 0.05).collect();
        let u = conv::winograd_weights(&wt).unwrap();
        for pad in [1, 0] {
            let ep = conv::Epilogue {
                bn: Some((&sc, &sh)),
                residual: if pad == 1 { Some(&r) } else { None },
                act: conv::Act::Leaky(0.01),
            };
            let a = conv::conv3x3_winograd(&x, &u, cout, pad, &ep).unwrap();
            let b = conv::conv2d_fused(&x, &wt, pad, 1, &ep).unwrap();
            assert_eq!(a.dims(), b.dims());
            let d = (a - &b).unwrap().abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar::<f32>().unwrap();
            let m = b.abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar::<f32>().unwrap();
            assert!(d / m < 1e-5, "pad {pad}: {d} / {m}");
        }
    }
}

#[test]
#[ignore = "timing"]
fn coarse_matching_timing() {
    use mvassoc_matchers::loftr::coarse_matching as cm;
    let dev = Device::Cpu;
    let (l, s, c) = (9500usize, 8300usize, 256usize);
    let f0 = Tensor::randn(0f32, 1.0, (l, c), &dev).unwrap();
    let f1 = Tensor::randn(0f32, 1.0, (s, c), &dev).unwrap();
    let (a, b) = cm::scaled_features(&f0, &f1).unwrap();
    let t = std::time::Instant::now();
    let st = cm::dual_softmax_stats(&a, &b, 0.1).unwrap();
    eprintln!("pass 1: {:.3}s", t.elapsed().as_secs_f64());
    let t = std::time::Instant::now();
    let _m = cm::conf_max(&a, &b, 0.1, &st).unwrap();
    eprintln!("pass 2: {:.3}s", t.elapsed().as_secs_f64());
    let t = std::time::Instant::now();
    let _ = a.matmul(&b).unwrap();
    eprintln!("one full matmul: {:.3}s", t.elapsed().as_secs_f64());
}
