//! Timing of the LoFTR coarse matching (dual softmax, `coarse_matching::coarse_match`) on
//! random LoFTR-like features: rows of norm 2 sqrt(C) (so a feature with itself has sim 40 at
//! temperature 0.1) and image b a noisy copy of part of image a, so that the dual softmax has
//! real matches.
//!
//!   cargo run --release -p mvassoc-matchers --example coarse_match_bench [-- --dump FILE | --compare FILE]
//!
//! Cases: 14400 x 14400 (1280 x 720 pair, C = 256) and 9500 x 8350 (the masked case).
//! `--dump` writes the matches; `--compare` checks a dump from another build: identical match
//! sets, and the largest relative confidence difference.

use std::io::Write;
use std::time::Instant;

use candle_core::{Device, Tensor};
use mvassoc_matchers::loftr::coarse_matching::{self, CoarseMatch};

/// xorshift + Box-Muller, so that the features do not depend on candle's RNG.
struct Rng(u64);
impl Rng {
    fn u(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn n(&mut self) -> f32 {
        let (a, b) = (self.u().max(1e-300), self.u());
        ((-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()) as f32
    }
}

fn normalise(v: &mut [f32], c: usize) {
    for row in v.chunks_exact_mut(c) {
        let n = row.iter().map(|x| x * x).sum::<f32>().sqrt();
        let s = 2.0 * (c as f32).sqrt() / n;
        row.iter_mut().for_each(|x| *x *= s);
    }
}

fn features(l: usize, s: usize, c: usize, seed: u64) -> (Tensor, Tensor) {
    let mut r = Rng(seed);
    let mut a: Vec<f32> = (0..l * c).map(|_| r.n()).collect();
    normalise(&mut a, c);
    // b: 60 % noisy copies of rows of a (shifted), the rest fresh
    let mut b = vec![0f32; s * c];
    for j in 0..s {
        let row = &mut b[j * c..(j + 1) * c];
        if j % 5 < 3 {
            let i = (j * 7 + 13) % l;
            for (k, x) in row.iter_mut().enumerate() {
                *x = a[i * c + k] + 0.6 * r.n();
            }
        } else {
            row.iter_mut().for_each(|x| *x = r.n());
        }
    }
    normalise(&mut b, c);
    let dev = Device::Cpu;
    (Tensor::from_vec(a, (l, c), &dev).unwrap(), Tensor::from_vec(b, (s, c), &dev).unwrap())
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let opt = |k: &str| args.iter().position(|a| a == k).map(|p| args[p + 1].clone());
    let (dump, compare) = (opt("--dump"), opt("--compare"));
    let reps: usize = opt("--reps").map(|v| v.parse().unwrap()).unwrap_or(3);
    let c = 256;
    let mut all: Vec<Vec<CoarseMatch>> = vec![];
    for (l, s, seed) in [(14400usize, 14400usize, 1u64), (9500, 8350, 2)] {
        let (f0, f1) = features(l, s, c, seed);
        let ids0: Vec<usize> = (0..l).collect();
        let ids1: Vec<usize> = (0..s).collect();
        let (b0, b1) = (vec![true; l], vec![true; s]);
        let (mut best, mut best_st, mut best_cm, mut best_g) = (f64::MAX, f64::MAX, f64::MAX, f64::MAX);
        let mut res = vec![];
        for _ in 0..reps {
            let t = Instant::now();
            res = coarse_matching::coarse_match(&f0, &f1, &ids0, &ids1, &b0, &b1, 0.1, 0.2).unwrap();
            best = best.min(t.elapsed().as_secs_f64());
            // the two passes separately
            let (f0s, f1t) = coarse_matching::scaled_features(&f0, &f1).unwrap();
            let t = Instant::now();
            let st = coarse_matching::dual_softmax_stats(&f0s, &f1t, 0.1).unwrap();
            best_st = best_st.min(t.elapsed().as_secs_f64());
            let t = Instant::now();
            let _ = coarse_matching::conf_max(&f0s, &f1t, 0.1, &st).unwrap();
            best_cm = best_cm.min(t.elapsed().as_secs_f64());
            let t = Instant::now();
            coarse_matching::gemm_only(&f0s, &f1t).unwrap();
            best_g = best_g.min(t.elapsed().as_secs_f64());
        }
        // one similarity GEMM: 2 L S C flop
        let gflop = 2.0 * (l * s * c) as f64 / 1e9;
        println!(
            "{l} x {s} x {c}: coarse_match {best:.3} s (best of {reps}), dual_softmax_stats {best_st:.3} s \
             ({:.0} GFLOP/s for its GEMM), conf_max {best_cm:.3} s, tile GEMMs alone {best_g:.3} s \
             ({:.0} GFLOP/s), {} matches",
            gflop / best_st,
            gflop / best_g,
            res.len()
        );
        all.push(res);
    }
    if let Some(p) = dump {
        let mut f = std::fs::File::create(&p).unwrap();
        for (k, r) in all.iter().enumerate() {
            for m in r {
                writeln!(f, "{k} {} {} {:e}", m.i, m.j, m.conf).unwrap();
            }
        }
    }
    if let Some(p) = compare {
        let txt = std::fs::read_to_string(&p).unwrap();
        let mut other: Vec<Vec<(usize, usize, f32)>> = vec![vec![]; all.len()];
        for line in txt.lines() {
            let v: Vec<&str> = line.split(' ').collect();
            other[v[0].parse::<usize>().unwrap()].push((v[1].parse().unwrap(), v[2].parse().unwrap(), v[3].parse().unwrap()));
        }
        for (k, (a, b)) in all.iter().zip(&other).enumerate() {
            let same = a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.i == y.0 && x.j == y.1);
            let (mut dmax, mut nbits) = (0f32, 0);
            for (x, y) in a.iter().zip(b) {
                dmax = dmax.max((x.conf - y.2).abs() / y.2);
                nbits += (x.conf != y.2) as usize;
            }
            println!(
                "case {k}: match sets {} ({} vs {}), conf: {nbits} differ, max relative difference {dmax:.3e}",
                if same { "identical" } else { "DIFFER" },
                a.len(),
                b.len()
            );
        }
    }
}
