//! LightGlue's CPU kernels: the attention of one head as fused passes that never hold more
//! than a block of the score matrix, GELU with PyTorch's vectorised `erf`, and the
//! assignment's log-sum-exps and mutual-best scan. The element-wise loops run at the CPU's SIMD width
//! ([`crate::conv::simd_fn`]); the products by the `gemm` crate.

use rayon::prelude::*;

use crate::conv::simd_fn;
use crate::loftr::coarse_matching::fast_exp;

/// Query rows per job (a block of `RB x m` scores, 2 MiB at m = 4096). Measured against 16, 32,
/// 64 and 256 on LighterGlue's 4096 + 4096 points: smaller blocks pay the GEMM's packing of
/// `k` and `v` more often than they gain in cache.
pub(super) const RB: usize = 128;

/// Lanes of the reductions: independent accumulators, so that they vectorise.
const LANES: usize = 16;

/// `exp(y)` for `y <= 0` (a softmax numerator), 0 below -80. `fast_exp` clamps its argument
/// at -87.3 and so returns ~1.2e-38 for every far-from-best score; multiplied by the values
/// those are subnormal, and each subnormal product costs the CPU a microcode assist: half of
/// LighterGlue's time went there. A numerator below e^-80 changes its row's sum by less than
/// 2e-35 of it, which no f32 result can show.
#[inline(always)]
fn expc(y: f32) -> f32 {
    if y < -80.0 { 0.0 } else { fast_exp(y) }
}

#[inline(always)]
fn max_body(x: &[f32]) -> f32 {
    let mut m = [f32::NEG_INFINITY; LANES];
    let mut it = x.chunks_exact(LANES);
    for c in &mut it {
        for (a, &b) in m.iter_mut().zip(c) {
            *a = if b > *a { b } else { *a };
        }
    }
    it.remainder().iter().chain(&m).fold(f32::NEG_INFINITY, |a, &b| a.max(b))
}

/// `x = exp((x - max(x)) * scale)`; returns `sum(x)`.
#[inline(always)]
fn softmax_in_place_body(x: &mut [f32], scale: f32) -> f32 {
    let mx = max_body(x);
    let mut s = [0f32; LANES];
    let n = x.len() / LANES * LANES;
    for c in x[..n].chunks_exact_mut(LANES) {
        for k in 0..LANES {
            c[k] = expc((c[k] - mx) * scale);
            s[k] += c[k];
        }
    }
    let mut z: f32 = s.iter().sum();
    for v in &mut x[n..] {
        *v = expc((*v - mx) * scale);
        z += *v;
    }
    z
}

/// `dst = exp((src - max(src)) * scale)`; returns `sum(dst)`: the in-place pass on a copy
/// (the copy is a fraction of the `exp`s' cost).
#[inline(always)]
fn softmax_numerators_body(src: &[f32], dst: &mut [f32], scale: f32) -> f32 {
    dst.copy_from_slice(src);
    softmax_in_place_body(dst, scale)
}

/// `cm = max(cm, row)` element-wise.
#[inline(always)]
fn col_max_body(cm: &mut [f32], row: &[f32]) {
    for (c, &x) in cm.iter_mut().zip(row) {
        *c = if x > *c { x } else { *c };
    }
}

/// `dst = exp((row - cm) * scale)` and `cs += dst`, element-wise.
#[inline(always)]
fn col_numerators_body(row: &[f32], dst: &mut [f32], cm: &[f32], cs: &mut [f32], scale: f32) {
    for (((&x, d), &m), s) in row.iter().zip(dst.iter_mut()).zip(cm).zip(cs.iter_mut()) {
        *d = expc((x - m) * scale);
        *s += *d;
    }
}

#[inline(always)]
fn scale_body(v: &mut [f32], f: f32) {
    v.iter_mut().for_each(|x| *x *= f);
}

/// `erf` as PyTorch's `Vectorized<float>::erf` (ATen `cpu/vec/vec512/vec512_float.h`, torch
/// 2.x): Abramowitz and Stegun 7.1.26, `1 - (((((p5 t + p4) t + p3) t + p2) t + p1) t
/// exp(-x^2)` with `t = 1 / (1 + p |x|)`, the sign of `x` restored; absolute error <= 1.5e-7.
#[inline(always)]
fn erf_as(x: f32) -> f32 {
    let a = x.abs();
    let t = 1.0 / (0.327_591_1 * a + 1.0);
    let r = (((1.061_405_4 * t - 1.453_152) * t + 1.421_413_8) * t - 0.284_496_74) * t + 0.254_829_6;
    let e = 1.0 - r * t * fast_exp(-(x * x));
    e.copysign(x)
}

/// GELU (`nn.GELU()`, exact form) in place, as PyTorch's CPU kernel computes it
/// (`x * 0.5 * (1 + erf(x / sqrt 2))` with the vectorised `erf`): candle's `gelu_erf` calls
/// a scalar `erf` per element, a fifth of LighterGlue's time before this.
#[inline(always)]
fn gelu_body(x: &mut [f32]) {
    for v in x.iter_mut() {
        *v = *v * 0.5 * (1.0 + erf_as(*v * std::f32::consts::FRAC_1_SQRT_2));
    }
}

simd_fn!(vmax, max_body, (x: &[f32]) -> f32);
simd_fn!(softmax_numerators, softmax_numerators_body, (src: &[f32], dst: &mut [f32], scale: f32) -> f32);
simd_fn!(softmax_numerators_in_place, softmax_in_place_body, (x: &mut [f32], scale: f32) -> f32);
simd_fn!(col_max, col_max_body, (cm: &mut [f32], row: &[f32]) -> ());
simd_fn!(col_numerators, col_numerators_body, (row: &[f32], dst: &mut [f32], cm: &[f32], cs: &mut [f32], scale: f32) -> ());
simd_fn!(vscale, scale_body, (v: &mut [f32], f: f32) -> ());
simd_fn!(gelu_chunk, gelu_body, (x: &mut [f32]) -> ());

/// GELU in place, in parallel chunks.
pub(super) fn gelu(x: &mut [f32]) {
    x.par_chunks_mut(1 << 14).for_each(gelu_chunk);
}

/// `s (rn, m) = q (rn, dh) k^T`, `k` `(m, dh)` row-major.
fn scores(q: &[f32], k: &[f32], rn: usize, m: usize, dh: usize, s: &mut [f32]) {
    debug_assert!(q.len() >= rn * dh && k.len() >= m * dh && s.len() >= rn * m);
    // SAFETY: s holds rn x m values; q rn rows of dh; k is read as its transpose (dh x m: row
    // stride 1, column stride dh) within its m x dh values (checked above in debug builds,
    // guaranteed by the callers' slicing).
    unsafe { crate::conv::gemm::gemm_strided(rn, m, dh, s.as_mut_ptr(), m, (q.as_ptr(), dh, 1), (k.as_ptr(), 1, dh), false) }
}

thread_local! {
    /// Each thread's scratch for the score blocks, kept between calls: a fresh multi-MiB
    /// buffer per block is a fresh mapping, and its page faults and zeroing cost a tenth of
    /// LighterGlue's time.
    static SCRATCH: std::cell::RefCell<Vec<f32>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// `f` on this thread's scratch of at least `len` values (their contents are left over from
/// earlier calls). `f` must not reach another call of this function on the same thread (none
/// of the kernels here starts parallel work).
fn with_scratch<R>(len: usize, f: impl FnOnce(&mut [f32]) -> R) -> R {
    SCRATCH.with(|c| {
        let mut v = c.borrow_mut();
        if v.len() < len {
            v.resize(len, 0.0);
        }
        f(&mut v[..len])
    })
}

/// One head of attention on row-major slices, `q` `(n, dh)`, `k` and `v` `(m, dh)`:
/// `softmax(q k^T * scale) v`. Per block of [`RB`] query rows: the scores by GEMM, each row's
/// `exp((s - max) * scale)` and sum in one pass, the weighted sum of `v` by GEMM, divided by
/// the row's sum. Never holds the whole `n x m` matrix; blocks run in parallel.
pub(super) fn attention(q: &[f32], k: &[f32], v: &[f32], n: usize, m: usize, dh: usize, scale: f32) -> Vec<f32> {
    let mut out = vec![0f32; n * dh];
    if n == 0 || m == 0 {
        return out;
    }
    out.par_chunks_mut(RB * dh).enumerate().for_each(|(bi, o)| {
        let rn = o.len() / dh;
        with_scratch(rn * m, |s| {
            scores(&q[bi * RB * dh..], k, rn, m, dh, s);
            let sums: Vec<f32> = s.chunks_exact_mut(m).map(|row| softmax_numerators_in_place(row, scale)).collect();
            // SAFETY: o is this job's rn x dh block; s holds rn x m values (filled above); v is
            // m x dh.
            unsafe { crate::conv::gemm::gemm_strided(rn, dh, m, o.as_mut_ptr(), dh, (s.as_ptr(), m, 1), (v.as_ptr(), dh, 1), false) }
            for (orow, &sum) in o.chunks_exact_mut(dh).zip(&sums) {
                vscale(orow, 1.0 / sum);
            }
        })
    });
    out
}

/// Rows per job of the assignment's passes over the `m x n` similarity matrix: enough work per
/// job to amortise the per-job column vectors (`n` values each), few enough jobs' worth to keep
/// both cores busy on LighterGlue's 4096 rows.
const ASSIGN_ROWS: usize = 256;

/// The log-sum-exp of every row and every column of the row-major `m x n` matrix `x` (`n > 0`).
/// Jobs of [`ASSIGN_ROWS`] rows run in parallel; their column sums are added in job order, so
/// the result does not depend on the number of threads.
pub(super) fn log_sum_exps(x: &[f32], m: usize, n: usize) -> (Vec<f32>, Vec<f32>) {
    debug_assert!(n > 0 && x.len() == m * n);
    let chunk = ASSIGN_ROWS * n;
    let col_mx = x
        .par_chunks(chunk)
        .map(|rows| {
            let mut cm = vec![f32::NEG_INFINITY; n];
            for row in rows.chunks_exact(n) {
                col_max(&mut cm, row);
            }
            cm
        })
        .reduce_with(|mut a, b| {
            col_max(&mut a, &b);
            a
        })
        .unwrap_or_else(|| vec![f32::NEG_INFINITY; n]);
    let parts: Vec<(Vec<f32>, Vec<f32>)> = x
        .par_chunks(chunk)
        .map(|rows| {
            let mut col_sum = vec![0f32; n];
            let mut scratch = vec![0f32; n];
            let mut row_lse = Vec::with_capacity(rows.len() / n);
            for row in rows.chunks_exact(n) {
                let mx = vmax(row);
                row_lse.push(mx + softmax_numerators(row, &mut scratch, 1.0).ln());
                col_numerators(row, &mut scratch, &col_mx, &mut col_sum, 1.0);
            }
            (row_lse, col_sum)
        })
        .collect();
    let mut row_lse = Vec::with_capacity(m);
    let mut col_sum = vec![0f32; n];
    for (lse, cs) in parts {
        row_lse.extend(lse);
        col_sum.iter_mut().zip(&cs).for_each(|(a, b)| *a += b);
    }
    let col_lse = col_mx.iter().zip(&col_sum).map(|(m, s)| m + s.ln()).collect();
    (row_lse, col_lse)
}

/// A best score and the index (column of a row, row of a column) where it is.
pub(super) type Best = (f32, usize);

/// The best `(score, column)` of every row and `(score, row)` of every column of LightGlue's
/// log assignment `x - row_lse[r] + x - col_lse[c] + l0[r] + l1[c]`, `x = sim[r * n + c]`:
/// the first index on ties, as `torch.max`. Jobs of [`ASSIGN_ROWS`] rows run in parallel and
/// their column bests are merged in job order (a later job only wins by a strictly greater
/// score), so the result is the sequential scan's.
pub(super) fn mutual_best(
    sim: &[f32],
    n: usize,
    row_lse: &[f32],
    col_lse: &[f32],
    l0: &[f32],
    l1: &[f32],
) -> (Vec<Best>, Vec<Best>) {
    debug_assert!(n > 0 && sim.len() == row_lse.len() * n && col_lse.len() == n && l0.len() == row_lse.len() && l1.len() == n);
    let parts: Vec<(Vec<Best>, Vec<Best>)> = sim
        .par_chunks(ASSIGN_ROWS * n)
        .enumerate()
        .map(|(job, rows)| {
            let mut col = vec![(f32::NEG_INFINITY, 0usize); n];
            let mut best_of_rows = Vec::with_capacity(rows.len() / n);
            for (k, srow) in rows.chunks_exact(n).enumerate() {
                let r = job * ASSIGN_ROWS + k;
                let mut best = (f32::NEG_INFINITY, 0usize);
                for (c, (cb, &x)) in col.iter_mut().zip(srow).enumerate() {
                    let v = (x - row_lse[r]) + (x - col_lse[c]) + l0[r] + l1[c];
                    if v > best.0 {
                        best = (v, c);
                    }
                    if v > cb.0 {
                        *cb = (v, r);
                    }
                }
                best_of_rows.push(best);
            }
            (best_of_rows, col)
        })
        .collect();
    let mut rows = Vec::with_capacity(row_lse.len());
    let mut col = vec![(f32::NEG_INFINITY, 0usize); n];
    for (r, c) in parts {
        rows.extend(r);
        for (a, b) in col.iter_mut().zip(c) {
            if b.0 > a.0 {
                *a = b;
            }
        }
    }
    (rows, col)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn val(i: usize) -> f32 {
        ((i * 2654435761usize) % 1000) as f32 / 500.0 - 1.0
    }

    /// softmax(q k^T s) v in f64, row by row.
    fn reference_attention(q: &[f32], k: &[f32], v: &[f32], n: usize, m: usize, dh: usize, s: f64) -> Vec<f64> {
        let mut out = vec![0f64; n * dh];
        for i in 0..n {
            let sc: Vec<f64> = (0..m).map(|j| (0..dh).map(|d| (q[i * dh + d] * k[j * dh + d]) as f64).sum::<f64>() * s).collect();
            let mx = sc.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let e: Vec<f64> = sc.iter().map(|x| (x - mx).exp()).collect();
            let z: f64 = e.iter().sum();
            for d in 0..dh {
                out[i * dh + d] = (0..m).map(|j| e[j] * v[j * dh + d] as f64).sum::<f64>() / z;
            }
        }
        out
    }

    #[test]
    fn maximum() {
        let x: Vec<f32> = (0..37).map(|i| ((i * 7919) % 101) as f32 / 10.0 - 3.0).collect();
        assert_eq!(vmax(&x), x.iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b)));
        assert_eq!(vmax(&[]), f32::NEG_INFINITY);
    }

    #[test]
    fn numerators_far_below_the_best_are_zero_not_subnormal() {
        // 17 values: the 16-lane body and the tail
        let mut row: Vec<f32> = (0..17).map(|i| -10.0 * i as f32).collect();
        let mut dst = vec![f32::NAN; 17];
        let z = softmax_numerators(&row, &mut dst, 1.0);
        let zi = softmax_numerators_in_place(&mut row, 1.0);
        for (i, (&d, &r)) in dst.iter().zip(&row).enumerate() {
            let want = if i <= 8 { (-10.0 * i as f64).exp() } else { 0.0 };
            assert!(d == r && (d as f64 - want).abs() <= 1e-6 * want, "{i}: {d} vs {want}");
            assert!(d == 0.0 || d.is_normal(), "{i}: {d}");
        }
        assert_eq!(z, zi);
        assert!((z as f64 - (0..9).map(|i| (-10.0 * i as f64).exp()).sum::<f64>()).abs() < 1e-6);
    }

    #[test]
    fn fused_attention_equals_plain_softmax_attention() {
        // more rows than a block, and a last block that is not full
        let (n, m, dh) = (3 * RB + 5, 23, 6);
        let q: Vec<f32> = (0..n * dh).map(val).collect();
        let k: Vec<f32> = (0..m * dh).map(|i| val(i + 7)).collect();
        let v: Vec<f32> = (0..m * dh).map(|i| val(i + 13)).collect();
        let got = attention(&q, &k, &v, n, m, dh, 0.4);
        let want = reference_attention(&q, &k, &v, n, m, dh, 0.4);
        for (i, (g, w)) in got.iter().zip(&want).enumerate() {
            assert!((*g as f64 - w).abs() < 1e-5, "{i}: {g} vs {w}");
        }
    }

    #[test]
    fn gelu_as_pytorch_within_its_erf_error() {
        // Abramowitz-Stegun's erf is within 1.5e-7, so GELU within 0.75e-7 |x| plus f32
        // rounding of the exact value (erf in f64 below)
        let mut x: Vec<f32> = (-800..=800).map(|i| i as f32 / 100.0).collect();
        let orig = x.clone();
        gelu(&mut x);
        for (&g, &v) in x.iter().zip(&orig) {
            let erf = erf_f64(v as f64 / std::f64::consts::SQRT_2);
            let want = v as f64 * 0.5 * (1.0 + erf);
            assert!((g as f64 - want).abs() <= 2e-7 * (1.0 + v.abs() as f64), "{v}: {g} vs {want}");
        }
        assert_eq!(erf_as(0.0), 0.0);
        assert!(erf_as(-3.0) < -0.9999 && erf_as(3.0) > 0.9999);
    }

    /// erf in f64 by its Maclaurin series (|x| <= 3) or its asymptotic expansion (beyond):
    /// accurate to ~1e-12 over the tested range.
    fn erf_f64(x: f64) -> f64 {
        let a = x.abs();
        let r = if a <= 3.0 {
            let (mut term, mut sum, mut k) = (a, a, 0.0);
            while term.abs() > 1e-17 {
                k += 1.0;
                term *= -a * a / k;
                sum += term / (2.0 * k + 1.0);
            }
            sum * 2.0 / std::f64::consts::PI.sqrt()
        } else {
            let (mut term, mut s) = (1.0, 1.0);
            for n in 1..8 {
                term *= -((2 * n - 1) as f64) / (2.0 * a * a);
                s += term;
            }
            1.0 - (-a * a).exp() / (a * std::f64::consts::PI.sqrt()) * s
        };
        r.copysign(x)
    }

    #[test]
    fn mutual_best_equals_the_sequential_scan_with_ties_to_the_first_index() {
        // More rows than one job, values on a coarse grid so that ties happen across jobs.
        let (m, n) = (2 * ASSIGN_ROWS + 37, 29);
        let sim: Vec<f32> = (0..m * n).map(|i| (4.0 * val(i)).round() / 4.0).collect();
        let row_lse: Vec<f32> = (0..m).map(|r| (val(r + 7) * 2.0).round() / 2.0).collect();
        let col_lse: Vec<f32> = (0..n).map(|c| (val(c + 11) * 2.0).round() / 2.0).collect();
        let (l0, l1) = (vec![0.0f32; m], vec![-0.5f32; n]);
        let (rows, cols) = mutual_best(&sim, n, &row_lse, &col_lse, &l0, &l1);
        let mut want_r = vec![(f32::NEG_INFINITY, 0usize); m];
        let mut want_c = vec![(f32::NEG_INFINITY, 0usize); n];
        for r in 0..m {
            for c in 0..n {
                let x = sim[r * n + c];
                let v = (x - row_lse[r]) + (x - col_lse[c]) + l0[r] + l1[c];
                if v > want_r[r].0 {
                    want_r[r] = (v, c);
                }
                if v > want_c[c].0 {
                    want_c[c] = (v, r);
                }
            }
        }
        assert_eq!(rows, want_r);
        assert_eq!(cols, want_c);
        assert!(cols.iter().any(|&(_, r)| r >= ASSIGN_ROWS), "some column's best lies beyond the first job");
    }

    #[test]
    fn log_sum_exps_of_rows_and_columns() {
        // More rows than one job: the column sums are merged across jobs.
        let (m, n) = (ASSIGN_ROWS + 5, 37);
        let x: Vec<f32> = (0..m * n).map(|i| 8.0 * val(i)).collect();
        let (r, c) = log_sum_exps(&x, m, n);
        for i in 0..m {
            let want = (0..n).map(|j| (x[i * n + j] as f64).exp()).sum::<f64>().ln();
            assert!((r[i] as f64 - want).abs() < 1e-5);
        }
        for j in 0..n {
            let want = (0..m).map(|i| (x[i * n + j] as f64).exp()).sum::<f64>().ln();
            assert!((c[j] as f64 - want).abs() < 1e-5);
        }
    }
}
