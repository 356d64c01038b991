//! Coarse matching: `CoarseMatching` (dual softmax) of kornia's
//! `kornia/feature/loftr/utils/coarse_matching.py`, streamed in row tiles so that the
//! `L x S` similarity / confidence matrix is never materialised.
//!
//! kornia: `sim = <f0/sqrt(C), f1/sqrt(C)> / temperature`, `conf = softmax(sim, 1) *
//! softmax(sim, 2)`, a match is row `i`'s first arg-max `j` with `conf > max(thr, 0)`, `conf`
//! also the maximum of column `j`, and both cells off the border. Here:
//! 1. pass 1 over row tiles: each row's max `m_i` and `z_i = sum exp(sim - m_i)` (exact), each
//!    column's max `M_j` and sum `Z_j` (online log-sum-exp, rescaled as tiles arrive);
//! 2. pass 2 recomputes the tiles, `conf = exp(sim - m_i) / z_i * exp(sim - M_j) / Z_j`, and keeps
//!    each row's max and first arg-max and each column's max;
//! 3. the mutual test reads only those vectors.
//!
//! Masked cells (kornia fills their similarity with -1e9 and their confidence with 0) are not
//! passed in at all: they add exact zeros to kornia's sums and can never be a positive maximum.

use candle_core::{Result, Tensor};

/// One coarse match, in coarse-grid indices of the whole maps.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CoarseMatch {
    pub i: usize,
    pub j: usize,
    pub conf: f32,
}

/// Row/column softmax statistics of the similarity matrix.
pub struct DualSoftmaxStats {
    pub row_max: Vec<f32>,
    pub row_sum: Vec<f32>,
    pub col_max: Vec<f32>,
    pub col_sum: Vec<f32>,
}

/// `exp` for f32 (Cephes `expf` scheme: range reduction by ln 2 in two parts, degree-6
/// polynomial; within 2 ulp of the correctly rounded value), written so that it vectorises.
#[inline(always)]
pub fn fast_exp(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const C1: f32 = 0.693_359_4;
    const C2: f32 = -2.121_944_4e-4;
    // round to nearest with the 1.5 * 2^23 trick (vectorises without SSE4.1 `roundps`)
    const MAGIC: f32 = 12_582_912.0;
    let x = x.clamp(-87.3, 88.3);
    let n = (x * LOG2E + MAGIC) - MAGIC;
    let r = x - n * C1 - n * C2;
    let mut p = 1.987_569_1e-4f32;
    p = p * r + 1.398_199_9e-3;
    p = p * r + 8.333_452e-3;
    p = p * r + 4.166_579_6e-2;
    p = p * r + 1.666_666_5e-1;
    p = p * r + 5.000_000_1e-1;
    let e = p * r * r + r + 1.0;
    let bits = ((n as i32 + 127) as u32) << 23;
    e * f32::from_bits(bits)
}

fn tile_rows(s: usize) -> usize {
    // ~8 MB tiles
    ((2 << 20) / s.max(1)).clamp(16, 4096)
}

fn sim_tile(f0: &Tensor, f1t: &Tensor, r0: usize, r1: usize, temperature: f32) -> Result<Vec<f32>> {
    let t = f0.narrow(0, r0, r1 - r0)?.matmul(f1t)?;
    let mut v = t.flatten_all()?.to_vec1::<f32>()?;
    for x in v.iter_mut() {
        *x /= temperature;
    }
    Ok(v)
}

// Hot loops; compiled twice (baseline and AVX2+FMA, picked at run time). Rust does not
// contract `a * b + c` into FMA, so both give the same bits.
#[inline(always)]
fn row_stats_body(row: &[f32]) -> (f32, f32) {
    let m = row.iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b));
    let mut acc = [0f32; 8];
    let ch = row.chunks_exact(8);
    let rem = ch.remainder();
    for c in ch {
        for k in 0..8 {
            acc[k] += fast_exp(c[k] - m);
        }
    }
    let mut z: f32 = acc.iter().sum();
    for &x in rem {
        z += fast_exp(x - m);
    }
    (m, z)
}

#[inline(always)]
fn col_acc_body(cs: &mut [f32], cm: &[f32], row: &[f32]) {
    for ((c, &m), &x) in cs.iter_mut().zip(cm).zip(row) {
        *c += fast_exp(x - m);
    }
}

#[inline(always)]
fn conf_row_body(conf: &mut [f32], row: &[f32], m: f32, iz: f32, cm: &[f32], ic: &[f32]) {
    for (((c, &x), &cmx), &icx) in conf.iter_mut().zip(row).zip(cm).zip(ic) {
        *c = fast_exp(x - m) * iz * (fast_exp(x - cmx) * icx);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn row_stats_avx2(row: &[f32]) -> (f32, f32) {
    row_stats_body(row)
}
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn col_acc_avx2(cs: &mut [f32], cm: &[f32], row: &[f32]) {
    col_acc_body(cs, cm, row)
}
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn conf_row_avx2(conf: &mut [f32], row: &[f32], m: f32, iz: f32, cm: &[f32], ic: &[f32]) {
    conf_row_body(conf, row, m, iz, cm, ic)
}

fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        static F: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
        *F.get_or_init(|| is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma"))
    }
    #[cfg(not(target_arch = "x86_64"))]
    false
}

fn row_stats(row: &[f32]) -> (f32, f32) {
    #[cfg(target_arch = "x86_64")]
    if has_avx2() {
        return unsafe { row_stats_avx2(row) };
    }
    row_stats_body(row)
}
fn col_acc(cs: &mut [f32], cm: &[f32], row: &[f32]) {
    #[cfg(target_arch = "x86_64")]
    if has_avx2() {
        return unsafe { col_acc_avx2(cs, cm, row) };
    }
    col_acc_body(cs, cm, row)
}
fn conf_row(conf: &mut [f32], row: &[f32], m: f32, iz: f32, cm: &[f32], ic: &[f32]) {
    #[cfg(target_arch = "x86_64")]
    if has_avx2() {
        return unsafe { conf_row_avx2(conf, row, m, iz, cm, ic) };
    }
    conf_row_body(conf, row, m, iz, cm, ic)
}

/// Pass 1: softmax statistics. `f0` (L, C), `f1t` (C, S), already divided by sqrt(C).
pub fn dual_softmax_stats(f0: &Tensor, f1t: &Tensor, temperature: f32) -> Result<DualSoftmaxStats> {
    use rayon::prelude::*;
    let l = f0.dim(0)?;
    let s = f1t.dim(1)?;
    let mut st = DualSoftmaxStats {
        row_max: vec![f32::NEG_INFINITY; l],
        row_sum: vec![0.0; l],
        col_max: vec![f32::NEG_INFINITY; s],
        col_sum: vec![0.0; s],
    };
    let tr = tile_rows(s);
    let cblk = 256;
    let mut r0 = 0;
    while r0 < l {
        let r1 = (r0 + tr).min(l);
        let v = sim_tile(f0, f1t, r0, r1, temperature)?;
        // rows: exact max and sum
        st.row_max[r0..r1]
            .par_iter_mut()
            .zip(st.row_sum[r0..r1].par_iter_mut())
            .zip(v.par_chunks_exact(s))
            .for_each(|((m, z), row)| {
                let (a, b) = row_stats(row);
                *m = a;
                *z = b;
            });
        // columns: online log-sum-exp, blocks of columns in parallel
        st.col_max.par_chunks_mut(cblk).zip(st.col_sum.par_chunks_mut(cblk)).enumerate().for_each(
            |(bi, (cm, cs))| {
                let j0 = bi * cblk;
                let nb = cm.len();
                let mut tmax = vec![f32::NEG_INFINITY; nb];
                for row in v.chunks_exact(s) {
                    for (t, &x) in tmax.iter_mut().zip(&row[j0..j0 + nb]) {
                        *t = t.max(x);
                    }
                }
                for j in 0..nb {
                    let nm = cm[j].max(tmax[j]);
                    if cm[j] != nm {
                        cs[j] *= fast_exp(cm[j] - nm);
                        cm[j] = nm;
                    }
                }
                for row in v.chunks_exact(s) {
                    col_acc(cs, cm, &row[j0..j0 + nb]);
                }
            },
        );
        r0 = r1;
    }
    Ok(st)
}

/// Per-row max / first arg-max and per-column max of the confidence matrix (pass 2).
pub struct ConfMax {
    pub row_max: Vec<f32>,
    pub row_arg: Vec<usize>,
    pub col_max: Vec<f32>,
}

pub fn conf_max(f0: &Tensor, f1t: &Tensor, temperature: f32, st: &DualSoftmaxStats) -> Result<ConfMax> {
    use rayon::prelude::*;
    let l = f0.dim(0)?;
    let s = f1t.dim(1)?;
    let mut out = ConfMax { row_max: vec![0.0; l], row_arg: vec![0; l], col_max: vec![0.0; s] };
    let inv_col: Vec<f32> = st.col_sum.iter().map(|z| 1.0 / z).collect();
    let tr = tile_rows(s);
    let mut r0 = 0;
    while r0 < l {
        let r1 = (r0 + tr).min(l);
        let v = sim_tile(f0, f1t, r0, r1, temperature)?;
        let nchunks = rayon::current_num_threads().max(1);
        let per = (r1 - r0).div_ceil(nchunks);
        let parts: Vec<(Vec<f32>, Vec<(f32, usize)>)> = v
            .par_chunks(per * s)
            .map(|rows| {
                let mut cmax = vec![0f32; s];
                let mut conf = vec![0f32; s];
                let mut rm = vec![];
                for (ri, row) in rows.chunks_exact(s).enumerate() {
                    let _ = ri;
                    rm.push((0.0, 0));
                    let last = rm.len() - 1;
                    let i = r0 + (rows.as_ptr() as usize - v.as_ptr() as usize) / 4 / s + last;
                    conf_row(&mut conf, row, st.row_max[i], 1.0 / st.row_sum[i], &st.col_max, &inv_col);
                    let (mut best, mut arg) = (f32::NEG_INFINITY, 0);
                    for (j, &c) in conf.iter().enumerate() {
                        if c > best {
                            best = c;
                            arg = j;
                        }
                    }
                    rm[last] = (best, arg);
                    for (m, &c) in cmax.iter_mut().zip(&conf) {
                        *m = m.max(c);
                    }
                }
                (cmax, rm)
            })
            .collect();
        let mut i = r0;
        for (cmax, rm) in parts {
            for (m, c) in out.col_max.iter_mut().zip(cmax) {
                *m = m.max(c);
            }
            for (b, a) in rm {
                out.row_max[i] = b;
                out.row_arg[i] = a;
                i += 1;
            }
        }
        r0 = r1;
    }
    Ok(out)
}

/// Explicit confidences of some rows (for tests against kornia's `conf_matrix`).
pub fn conf_rows(f0: &Tensor, f1t: &Tensor, temperature: f32, st: &DualSoftmaxStats, rows: &[usize]) -> Result<Vec<Vec<f32>>> {
    let s = f1t.dim(1)?;
    let mut res = vec![];
    for &i in rows {
        let v = sim_tile(f0, f1t, i, i + 1, temperature)?;
        let (m, iz) = (st.row_max[i], 1.0 / st.row_sum[i]);
        let inv_col: Vec<f32> = st.col_sum.iter().map(|z| 1.0 / z).collect();
        let mut conf = vec![0f32; s];
        conf_row(&mut conf, &v, m, iz, &st.col_max, &inv_col);
        res.push(conf);
    }
    Ok(res)
}

/// kornia's `_off_border`: which cells of an `h x w` grid survive border removal. With a mask,
/// the extent is read from it as `mask_border_with_padding` does (max column count of valid
/// rows, max row count of valid columns), the valid region assumed top-left aligned.
pub fn off_border(h: usize, w: usize, b: usize, mask: Option<&[bool]>) -> Vec<bool> {
    let (h_end, w_end) = match mask {
        None => (h as i64, w as i64),
        Some(m) => {
            let h_end = (0..w).map(|x| (0..h).filter(|&y| m[y * w + x]).count()).max().unwrap_or(0);
            let w_end = (0..h).map(|y| (0..w).filter(|&x| m[y * w + x]).count()).max().unwrap_or(0);
            (h_end as i64, w_end as i64)
        }
    };
    let b = b as i64;
    let mut keep = vec![false; h * w];
    for y in 0..h as i64 {
        for x in 0..w as i64 {
            keep[(y * w as i64 + x) as usize] =
                b <= 0 || (y >= b && x >= b && y < h_end - b && x < w_end - b);
        }
    }
    keep
}

/// Dual-softmax coarse matching over the unmasked tokens.
/// `f0` (L, C), `f1` (S, C): transformer outputs of the tokens `ids0` / `ids1` (grid indices);
/// `border0/1`: `off_border` over the whole grids.
#[allow(clippy::too_many_arguments)]
pub fn coarse_match(
    f0: &Tensor,
    f1: &Tensor,
    ids0: &[usize],
    ids1: &[usize],
    border0: &[bool],
    border1: &[bool],
    temperature: f64,
    thr: f64,
) -> Result<Vec<CoarseMatch>> {
    if ids0.is_empty() || ids1.is_empty() {
        return Ok(vec![]);
    }
    let (f0s, f1t) = scaled_features(f0, f1)?;
    let t = temperature as f32;
    let st = dual_softmax_stats(&f0s, &f1t, t)?;
    let cm = conf_max(&f0s, &f1t, t, &st)?;
    let thr = thr.max(0.0) as f32;
    let mut out = vec![];
    for (a, &i) in ids0.iter().enumerate() {
        let (v, b) = (cm.row_max[a], cm.row_arg[a]);
        let j = ids1[b];
        if v > thr && cm.col_max[b] == v && border0[i] && border1[j] {
            out.push(CoarseMatch { i, j, conf: v });
        }
    }
    Ok(out)
}

/// `feat / sqrt(C)` for both sides; the second one transposed to (C, S) for the tile matmuls.
pub fn scaled_features(f0: &Tensor, f1: &Tensor) -> Result<(Tensor, Tensor)> {
    let c = f0.dim(1)?;
    let s = (c as f32).sqrt() as f64;
    let f0s = (f0 / s)?.contiguous()?;
    let f1t = (f1 / s)?.t()?.contiguous()?;
    Ok((f0s, f1t))
}
