//! The crate's CPU convolution kernels (im2col GEMM, Winograd, span-restricted) against
//! candle's conv2d and against each other.

use candle_core::{Device, Tensor};
use mvassoc_matchers::conv;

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

/// Random per-row spans over `h x w` (some rows empty).
fn random_spans(h: usize, w: usize, seed: u64) -> conv::Spans {
    let mut st = seed;
    let mut next = move || {
        st = st.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (st >> 33) as usize
    };
    conv::Spans(
        (0..h)
            .map(|_| {
                if next() % 4 == 0 {
                    return (0, 0);
                }
                let a = next() % w;
                let b = a + 1 + next() % (w - a);
                (a, b)
            })
            .collect(),
    )
}

fn values(t: &Tensor) -> Vec<f32> {
    t.flatten_all().unwrap().to_vec1::<f32>().unwrap()
}

/// Computing only some outputs gives those outputs bit for bit (im2col and Winograd), and the
/// outputs read only the inputs `Spans::dilate` names: garbage elsewhere changes nothing.
#[test]
fn span_restricted_convs_equal_the_whole_map() {
    let dev = Device::Cpu;
    for &(cin, cout, k, s, h, w) in &[(8usize, 6usize, 3usize, 1usize, 21usize, 30usize), (8, 6, 3, 2, 21, 30), (64, 6, 3, 2, 15, 20), (70, 6, 3, 1, 15, 20), (5, 4, 1, 2, 16, 19), (3, 4, 7, 2, 23, 26), (8, 5, 1, 1, 9, 11)] {
        let x = Tensor::randn(0f32, 1.0, (1, cin, h, w), &dev).unwrap();
        let wt = Tensor::randn(0f32, 1.0, (cout, cin, k, k), &dev).unwrap();
        let p = k / 2;
        let (oh, ow) = ((h + 2 * p - k) / s + 1, (w + 2 * p - k) / s + 1);
        let r = Tensor::randn(0f32, 1.0, (1, cout, oh, ow), &dev).unwrap();
        let sc: Vec<f32> = (0..cout).map(|i| 0.5 + i as f32 * 0.1).collect();
        let sh: Vec<f32> = (0..cout).map(|i| -0.2 + i as f32 * 0.05).collect();
        let ep = conv::Epilogue { bn: Some((&sc, &sh)), residual: Some(&r), act: conv::Act::Relu };
        let winograd = k == 3 && s == 1;
        let u = conv::winograd_weights(&Tensor::randn(0f32, 1.0, (cout, cin, 3, 3), &dev).unwrap()).unwrap();
        let full_of = |x: &Tensor| {
            if winograd { conv::conv3x3_winograd(x, &u, cout, p, &ep) } else { conv::conv2d_fused(x, &wt, p, s, &ep) }.unwrap()
        };
        let full = values(&full_of(&x));
        for seed in 0..6 {
            let sp = random_spans(oh, ow, seed);
            // the inputs the outputs may depend on; replace everything else with garbage
            let need = if winograd { sp.tile_aligned(ow) } else { sp.clone() }.dilate(k, s, p, h, w);
            let mut xv = values(&x);
            for c in 0..cin {
                for y in 0..h {
                    let (a, b) = need.0[y];
                    for xx in 0..w {
                        if !(a <= xx && xx < b) {
                            xv[(c * h + y) * w + xx] = 1e3 * (((c + y * 7 + xx * 13) % 17) as f32 - 8.0);
                        }
                    }
                }
            }
            let xg = Tensor::from_vec(xv, (1, cin, h, w), &dev).unwrap();
            let part = if winograd {
                conv::conv3x3_winograd_spans(&xg, &u, cout, p, &ep, Some(&sp))
            } else {
                conv::conv2d_fused_spans(&xg, &wt, p, s, &ep, Some(&sp))
            }
            .unwrap();
            let pv = values(&part);
            let mut n = 0;
            for c in 0..cout {
                for y in 0..oh {
                    let (a, b) = sp.0[y];
                    for xx in a..b {
                        let i = (c * oh + y) * ow + xx;
                        assert_eq!(pv[i].to_bits(), full[i].to_bits(), "k{k} s{s} seed {seed} at c{c} y{y} x{xx}");
                        n += 1;
                    }
                }
            }
            assert_eq!(n, cout * sp.area());
        }
    }
}

/// `Spans::dilate` names every input pixel in the window of a needed output, and no row or
/// column outside the hull of those windows.
#[test]
fn dilate_covers_the_windows() {
    for &(k, s, p, h, w) in &[(3usize, 1usize, 1usize, 20usize, 25usize), (3, 2, 1, 20, 25), (7, 2, 3, 41, 33), (1, 2, 0, 20, 25)] {
        let (oh, ow) = ((h + 2 * p - k) / s + 1, (w + 2 * p - k) / s + 1);
        for seed in 0..10 {
            let sp = random_spans(oh, ow, seed + 100);
            let d = sp.dilate(k, s, p, h, w);
            let mut hull = vec![(usize::MAX, 0usize); h];
            for (oy, &(a, b)) in sp.0.iter().enumerate() {
                for ox in a..b {
                    for ky in 0..k {
                        for kx in 0..k {
                            let (iy, ix) = ((oy * s + ky) as isize - p as isize, (ox * s + kx) as isize - p as isize);
                            if iy >= 0 && ix >= 0 && (iy as usize) < h && (ix as usize) < w {
                                let e = &mut hull[iy as usize];
                                e.0 = e.0.min(ix as usize);
                                e.1 = e.1.max(ix as usize + 1);
                            }
                        }
                    }
                }
            }
            let want: Vec<_> = hull.into_iter().map(|(a, b)| if a < b { (a, b) } else { (0, 0) }).collect();
            assert_eq!(d.0, want, "k{k} s{s} seed {seed}");
        }
    }
}
