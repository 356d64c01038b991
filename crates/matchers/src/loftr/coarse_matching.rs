//! Coarse matching: `CoarseMatching` (dual softmax) of kornia's
//! `kornia/feature/loftr/utils/coarse_matching.py`, streamed in tiles so that the `L x S`
//! similarity / confidence matrix is never materialised.
//!
//! kornia: `sim = <f0/sqrt(C), f1/sqrt(C)> / temperature`, `conf = softmax(sim, 1) *
//! softmax(sim, 2)`, a match is row `i`'s first arg-max `j` with `conf > max(thr, 0)`, `conf`
//! also the maximum of column `j`, and both cells off the border. Here the rows are cut into
//! blocks of [`RB`] rows (the parallel work units, fixed, so results do not depend on the thread
//! count) and each block into tiles of [`CB`] columns; each tile is one single-threaded GEMM and
//! is used while it is in cache:
//! 1. pass 1: each row's max `m_i` and `z_i = sum exp(sim - m_i)` (merged over the tiles of the
//!    row), each column's max `M_j` and sum `Z_j` per row block (merged over the blocks, in
//!    order, at the end);
//! 2. `conf = exp((sim - m_i) + (sim - M_j)) / z_i / Z_j`; each row's max and first arg-max, each
//!    column's max. With `thr > 0` only cells with `softmax(sim, 2) > thr` can be a match or
//!    decide one (`conf <= softmax(sim, 2)`: a cell with `conf > thr` has it, and a row or
//!    column maximum that is a match is `> thr`), so pass 1 keeps the cells with `sim > m_i +
//!    ln thr - 1` (margin e against rounding) and pass 2 reads only those: no second GEMM. A row
//!    with more than [`MAX_CAND`] such cells (a flat row) falls back to recomputing its tiles;
//! 3. the mutual test reads only the row / column maxima.
//!
//! Masked cells (kornia fills their similarity with -1e9 and their confidence with 0) are not
//! passed in at all: they add exact zeros to kornia's sums and can never be a positive maximum.
//!
//! Precision (tests/loftr_parity.rs): the float32 similarity GEMM dominates (|sim| reaches
//! hundreds with random weights, with a 64- or 256-term sum of one sign); the rest is float32
//! `exp` within 2 ulp and sums over tiles.

use candle_core::{DType, Result, Tensor};
use rayon::prelude::*;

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

/// Rows per work unit.
pub const RB: usize = 256;
/// Columns per tile (`RB x CB` floats, 256 KB, stay in L2; 256 x 256 was the fastest of
/// 64/128/256 x 256/512/1024 in examples/coarse_match_bench.rs).
pub const CB: usize = 256;
/// Candidate cells kept per row before the row falls back to recomputation.
pub const MAX_CAND: usize = 512;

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
    let t = x * LOG2E + MAGIC;
    let n = t - MAGIC;
    let r = x - n * C1 - n * C2;
    let mut p = 1.987_569_1e-4f32;
    p = p * r + 1.398_199_9e-3;
    p = p * r + 8.333_452e-3;
    p = p * r + 4.166_579_6e-2;
    p = p * r + 1.666_666_5e-1;
    p = p * r + 0.5; // Cephes: 5.0000001e-1, the same f32
    let e = p * r * r + r + 1.0;
    // 2^n: the integer n sits in the low mantissa bits of t (t = 1.5 * 2^23 + n), and n + 127
    // is in 1..=255, so the low 9 bits of t's bits + 127 are those of n + 127; the shift drops
    // the rest. (Same bits as `((n as i32 + 127) as u32) << 23`, whose saturating
    // conversion does not vectorise.)
    let bits = t.to_bits().wrapping_add(127) << 23;
    e * f32::from_bits(bits)
}

/// The confidence of one cell from its similarity and the softmax statistics (the one formula
/// used everywhere, so that a cell has the same value in every pass).
#[inline(always)]
fn conf_cell(x: f32, m: f32, iz: f32, cm: f32, ic: f32) -> f32 {
    fast_exp((x - m) + (x - cm)) * iz * ic
}

// ---------------------------------------------------------------------------------------------
// Hot loops; compiled three times (baseline, AVX2+FMA, AVX-512F; picked at run time). Rust does
// not contract `a * b + c` into FMA, so all give the same bits.

const LANES: usize = 16;

#[inline(always)]
fn max_body(v: &[f32]) -> f32 {
    let mut acc = [f32::NEG_INFINITY; LANES];
    let ch = v.chunks_exact(LANES);
    let rem = ch.remainder();
    for c in ch {
        for k in 0..LANES {
            acc[k] = if c[k] > acc[k] { c[k] } else { acc[k] };
        }
    }
    let mut m = acc.iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b));
    for &x in rem {
        m = m.max(x);
    }
    m
}

#[inline(always)]
fn col_max_body(cm: &mut [f32], row: &[f32]) {
    for (c, &x) in cm.iter_mut().zip(row) {
        *c = if x > *c { x } else { *c };
    }
}

/// `sum_j exp(row_j - m)`, and `cs_j += exp(row_j - cm_j)`.
#[inline(always)]
fn exp_sums_body(row: &[f32], m: f32, cm: &[f32], cs: &mut [f32]) -> f32 {
    let mut acc = [0f32; LANES];
    let n = row.len() / LANES * LANES;
    for ((c, cmc), csc) in row[..n].chunks_exact(LANES).zip(cm[..n].chunks_exact(LANES)).zip(cs[..n].chunks_exact_mut(LANES)) {
        for k in 0..LANES {
            acc[k] += fast_exp(c[k] - m);
            csc[k] += fast_exp(c[k] - cmc[k]);
        }
    }
    let mut z: f32 = acc.iter().sum();
    for j in n..row.len() {
        z += fast_exp(row[j] - m);
        cs[j] += fast_exp(row[j] - cm[j]);
    }
    z
}

#[inline(always)]
fn conf_row_body(conf: &mut [f32], row: &[f32], m: f32, iz: f32, cm: &[f32], ic: &[f32]) {
    for (((c, &x), &cmx), &icx) in conf.iter_mut().zip(row).zip(cm).zip(ic) {
        *c = conf_cell(x, m, iz, cmx, icx);
    }
}

#[inline(always)]
fn div_body(v: &mut [f32], t: f32) {
    for x in v.iter_mut() {
        *x /= t;
    }
}

/// Appends the cells `>= lim` of a tile row (column offset `j0`); 16-wide chunks tested first.
#[inline(always)]
fn collect_body(row: &[f32], lim: f32, j0: usize, list: &mut Vec<(u32, f32)>) {
    for (k, c) in row.chunks(LANES).enumerate() {
        if c.iter().fold(false, |a, &x| a | (x >= lim)) {
            for (q, &x) in c.iter().enumerate() {
                if x >= lim {
                    list.push(((j0 + k * LANES + q) as u32, x));
                }
            }
        }
    }
}

use crate::conv::simd_fn;

simd_fn!(vmax, max_body, (v: &[f32]) -> f32);
simd_fn!(col_max, col_max_body, (cm: &mut [f32], row: &[f32]) -> ());
simd_fn!(exp_sums, exp_sums_body, (row: &[f32], m: f32, cm: &[f32], cs: &mut [f32]) -> f32);
simd_fn!(conf_row, conf_row_body, (conf: &mut [f32], row: &[f32], m: f32, iz: f32, cm: &[f32], ic: &[f32]) -> ());
simd_fn!(vdiv, div_body, (v: &mut [f32], t: f32) -> ());
simd_fn!(collect, collect_body, (row: &[f32], lim: f32, j0: usize, list: &mut Vec<(u32, f32)>) -> ());

// ---------------------------------------------------------------------------------------------
// Similarity tiles

/// The features of both sides, on the host for the GEMM crate or (other devices) as tensors.
enum Feats {
    Host { a: Vec<f32>, bt: Vec<f32>, c: usize },
    Device { f0: Tensor, f1t: Tensor },
}

/// Rows of `f0` for a tile: a range (start, count), or gathered (host copy and count, or device copy).
enum Lhs {
    Range(usize, usize),
    Host(Vec<f32>, usize),
    Device(Tensor),
}

struct Sim {
    feats: Feats,
    l: usize,
    s: usize,
    temperature: f32,
}

impl Sim {
    /// `f0` (L, C), `f1t` (C, S), already divided by sqrt(C).
    fn new(f0: &Tensor, f1t: &Tensor, temperature: f32) -> Result<Self> {
        let (l, c) = f0.dims2()?;
        let (_, s) = f1t.dims2()?;
        let feats = if f0.device().is_cpu() {
            let v = |t: &Tensor| t.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>();
            Feats::Host { a: v(f0)?, bt: v(f1t)?, c }
        } else {
            Feats::Device { f0: f0.clone(), f1t: f1t.clone() }
        };
        Ok(Sim { feats, l, s, temperature })
    }

    /// The rows `rows`: a range of the features, or (not contiguous) gathered.
    fn lhs(&self, rows: &[usize]) -> Result<Lhs> {
        let contiguous = rows.windows(2).all(|w| w[1] == w[0] + 1);
        Ok(match &self.feats {
            _ if contiguous => Lhs::Range(rows.first().copied().unwrap_or(0), rows.len()),
            Feats::Host { a, c, .. } => Lhs::Host(rows.iter().flat_map(|&i| a[i * c..(i + 1) * c].iter().copied()).collect(), rows.len()),
            Feats::Device { f0, .. } => {
                let ix = Tensor::from_vec(rows.iter().map(|&i| i as u32).collect::<Vec<_>>(), rows.len(), f0.device())?;
                Lhs::Device(f0.index_select(&ix, 0)?)
            }
        })
    }

    /// `out[r * nc + q] = sim(row r of lhs, j0 + q)`, one single-threaded GEMM.
    fn tile(&self, lhs: &Lhs, j0: usize, nc: usize, out: &mut Vec<f32>) -> Result<()> {
        match (&self.feats, lhs) {
            (Feats::Host { a, bt, c }, _) => {
                let (ptr, nr) = match lhs {
                    Lhs::Range(r0, nr) => (a[r0 * c..].as_ptr(), *nr),
                    Lhs::Host(v, nr) => (v.as_ptr(), *nr),
                    Lhs::Device(_) => unreachable!(),
                };
                out.resize(nr * nc, 0.0);
                // SAFETY: dst is nr x nc row-major in `out`; lhs nr rows of C (row-major, in
                // bounds: a range of `a` or a gathered copy); rhs columns j0..j0+nc of the
                // (C, S) row-major `bt`.
                unsafe {
                    gemm::gemm(
                        nr,
                        nc,
                        *c,
                        out.as_mut_ptr(),
                        1,
                        nc as isize,
                        false,
                        ptr,
                        1,
                        *c as isize,
                        bt.as_ptr().add(j0),
                        1,
                        self.s as isize,
                        0.0,
                        1.0,
                        false,
                        false,
                        false,
                        gemm::Parallelism::None,
                    );
                }
            }
            (Feats::Device { f0, f1t }, _) => {
                let x = match lhs {
                    Lhs::Range(r0, nr) => f0.narrow(0, *r0, *nr)?,
                    Lhs::Device(t) => t.clone(),
                    Lhs::Host(..) => unreachable!(),
                };
                let t = x.matmul(&f1t.narrow(1, j0, nc)?.contiguous()?)?;
                *out = t.flatten_all()?.to_vec1::<f32>()?;
            }
        }
        vdiv(out, self.temperature);
        Ok(())
    }

    fn units(&self) -> usize {
        self.l.div_ceil(RB)
    }
}

/// A row's candidate cells (column, sim) in column order; `None`: more than [`MAX_CAND`].
type Cand = Option<Vec<(u32, f32)>>;
/// Per row (max, first arg-max), and the column maxima, of a group of rows.
type RowsMax = (Vec<(f32, usize)>, Vec<f32>);

/// Pass-1 result of one row block.
struct Block {
    row_max: Vec<f32>,
    row_sum: Vec<f32>,
    /// per column: max and sum over this block's rows
    col_max: Vec<f32>,
    col_sum: Vec<f32>,
    /// per row: candidate cells
    cand: Vec<Cand>,
}

/// Pass 1 over one row block; `cut` = ln(thr) - 1 to collect candidates.
fn stats_block(sim: &Sim, u: usize, cut: Option<f32>) -> Result<Block> {
    let r0 = u * RB;
    let nr = RB.min(sim.l - r0);
    let s = sim.s;
    let mut b = Block {
        row_max: vec![f32::NEG_INFINITY; nr],
        row_sum: vec![0.0; nr],
        col_max: vec![f32::NEG_INFINITY; s],
        col_sum: vec![0.0; s],
        cand: vec![cut.map(|_| vec![]); nr],
    };
    let mut zr = vec![0f64; nr];
    let mut tile = vec![];
    let lhs = Lhs::Range(r0, nr);
    let mut j0 = 0;
    while j0 < s {
        let nc = CB.min(s - j0);
        sim.tile(&lhs, j0, nc, &mut tile)?;
        let cm = &mut b.col_max[j0..j0 + nc];
        for row in tile.chunks_exact(nc) {
            col_max(cm, row);
        }
        let cs = &mut b.col_sum[j0..j0 + nc];
        for (r, row) in tile.chunks_exact(nc).enumerate() {
            let mt = vmax(row);
            let zt = exp_sums(row, mt, cm, cs);
            // merge this tile into the row's running (max, sum)
            let m = b.row_max[r];
            let nm = m.max(mt);
            zr[r] = zr[r] * fast_exp(m - nm) as f64 + zt as f64 * fast_exp(mt - nm) as f64;
            b.row_max[r] = nm;
            if let (Some(cut), Some(list)) = (cut, b.cand[r].as_mut()) {
                let lim = nm + cut;
                if mt >= lim {
                    collect(row, lim, j0, list);
                    if list.len() > MAX_CAND {
                        list.retain(|c| c.1 >= lim);
                        if list.len() > MAX_CAND {
                            b.cand[r] = None;
                        }
                    }
                }
            }
        }
        j0 += nc;
    }
    for (((rs, &z), &m), cand) in b.row_sum.iter_mut().zip(&zr).zip(&b.row_max).zip(b.cand.iter_mut()) {
        *rs = z as f32;
        if let (Some(cut), Some(list)) = (cut, cand.as_mut()) {
            let lim = m + cut;
            list.retain(|c| c.1 >= lim);
        }
    }
    Ok(b)
}

/// Pass 1 over all row blocks in parallel; the column statistics merged in block order.
fn stats_blocks(sim: &Sim, cut: Option<f32>) -> Result<(DualSoftmaxStats, Vec<Cand>)> {
    let blocks: Vec<Block> = (0..sim.units()).into_par_iter().map(|u| stats_block(sim, u, cut)).collect::<Result<_>>()?;
    let s = sim.s;
    let mut col_max = vec![f32::NEG_INFINITY; s];
    for b in &blocks {
        col_max_body(&mut col_max, &b.col_max);
    }
    let mut zc = vec![0f64; s];
    for b in &blocks {
        for j in 0..s {
            zc[j] += b.col_sum[j] as f64 * fast_exp(b.col_max[j] - col_max[j]) as f64;
        }
    }
    let mut st = DualSoftmaxStats {
        row_max: Vec::with_capacity(sim.l),
        row_sum: Vec::with_capacity(sim.l),
        col_max,
        col_sum: zc.iter().map(|&z| z as f32).collect(),
    };
    let mut cand = Vec::with_capacity(sim.l);
    for b in blocks {
        st.row_max.extend(b.row_max);
        st.row_sum.extend(b.row_sum);
        cand.extend(b.cand);
    }
    Ok((st, cand))
}

/// The tile GEMMs of one pass alone (the same blocks, in parallel, results dropped): the floor
/// of a pass, for the benchmark.
pub fn gemm_only(f0: &Tensor, f1t: &Tensor) -> Result<()> {
    let sim = Sim::new(f0, f1t, 1.0)?;
    (0..sim.units()).into_par_iter().try_for_each(|u| {
        let lhs = Lhs::Range(u * RB, RB.min(sim.l - u * RB));
        let mut tile = vec![];
        let mut j0 = 0;
        while j0 < sim.s {
            let nc = CB.min(sim.s - j0);
            sim.tile(&lhs, j0, nc, &mut tile)?;
            j0 += nc;
        }
        Ok(())
    })
}

/// Pass 1: softmax statistics. `f0` (L, C), `f1t` (C, S), already divided by sqrt(C).
pub fn dual_softmax_stats(f0: &Tensor, f1t: &Tensor, temperature: f32) -> Result<DualSoftmaxStats> {
    let sim = Sim::new(f0, f1t, temperature)?;
    Ok(stats_blocks(&sim, None)?.0)
}

/// Per-row max / first arg-max and per-column max of the confidence matrix (pass 2).
pub struct ConfMax {
    pub row_max: Vec<f32>,
    pub row_arg: Vec<usize>,
    pub col_max: Vec<f32>,
}

/// `(max, first arg-max)` of a row.
fn row_best(conf: &[f32]) -> (f32, usize) {
    let best = vmax(conf);
    (best, conf.iter().position(|&c| c == best).unwrap_or(0))
}

/// Pass 2 over all cells of the row groups `groups` (row blocks, or gathered rows): each row's
/// max and first arg-max, and the column maxima over the group.
fn conf_max_rows(sim: &Sim, st: &DualSoftmaxStats, inv_col: &[f32], groups: &[Vec<usize>]) -> Result<Vec<RowsMax>> {
    let s = sim.s;
    groups
        .par_iter()
        .map(|rows| {
            let lhs = sim.lhs(rows)?;
            let nr = rows.len();
            let mut best = vec![(f32::NEG_INFINITY, 0usize); nr];
            let mut cmax = vec![0f32; s];
            let mut tile = vec![];
            let mut conf = vec![0f32; CB];
            let mut j0 = 0;
            while j0 < s {
                let nc = CB.min(s - j0);
                sim.tile(&lhs, j0, nc, &mut tile)?;
                let conf = &mut conf[..nc];
                for (r, row) in tile.chunks_exact(nc).enumerate() {
                    let i = rows[r];
                    conf_row(conf, row, st.row_max[i], 1.0 / st.row_sum[i], &st.col_max[j0..j0 + nc], &inv_col[j0..j0 + nc]);
                    let (v, q) = row_best(conf);
                    if v > best[r].0 {
                        best[r] = (v, j0 + q);
                    }
                    col_max(&mut cmax[j0..j0 + nc], conf);
                }
                j0 += nc;
            }
            Ok((best, cmax))
        })
        .collect()
}

pub fn conf_max(f0: &Tensor, f1t: &Tensor, temperature: f32, st: &DualSoftmaxStats) -> Result<ConfMax> {
    let sim = Sim::new(f0, f1t, temperature)?;
    conf_max_sim(&sim, st)
}

fn conf_max_sim(sim: &Sim, st: &DualSoftmaxStats) -> Result<ConfMax> {
    let inv_col: Vec<f32> = st.col_sum.iter().map(|z| 1.0 / z).collect();
    let blocks: Vec<Vec<usize>> = (0..sim.units()).map(|u| (u * RB..(u * RB + RB).min(sim.l)).collect()).collect();
    let parts = conf_max_rows(sim, st, &inv_col, &blocks)?;
    let mut out = ConfMax { row_max: Vec::with_capacity(sim.l), row_arg: Vec::with_capacity(sim.l), col_max: vec![0.0; sim.s] };
    for (best, cmax) in parts {
        col_max_body(&mut out.col_max, &cmax);
        for (v, a) in best {
            out.row_max.push(v);
            out.row_arg.push(a);
        }
    }
    Ok(out)
}

/// Pass 2 from the candidate cells of pass 1 (`thr > 0`); rows without a list recomputed.
/// Row and column maxima equal those of [`conf_max`] wherever they exceed `thr`.
fn conf_max_cand(sim: &Sim, st: &DualSoftmaxStats, cand: &[Cand]) -> Result<ConfMax> {
    let inv_col: Vec<f32> = st.col_sum.iter().map(|z| 1.0 / z).collect();
    let mut out = ConfMax { row_max: vec![0.0; sim.l], row_arg: vec![0; sim.l], col_max: vec![0.0; sim.s] };
    let mut flat = vec![];
    for (i, c) in cand.iter().enumerate() {
        match c {
            Some(list) => {
                let (m, iz) = (st.row_max[i], 1.0 / st.row_sum[i]);
                let mut best = (0f32, 0usize);
                for &(j, x) in list {
                    let j = j as usize;
                    let v = conf_cell(x, m, iz, st.col_max[j], inv_col[j]);
                    if v > best.0 {
                        best = (v, j);
                    }
                    if v > out.col_max[j] {
                        out.col_max[j] = v;
                    }
                }
                out.row_max[i] = best.0;
                out.row_arg[i] = best.1;
            }
            None => flat.push(i),
        }
    }
    if !flat.is_empty() {
        // the rows with too many candidates, gathered in groups of RB rows, every cell
        let groups: Vec<Vec<usize>> = flat.chunks(RB).map(|c| c.to_vec()).collect();
        for ((best, cmax), rows) in conf_max_rows(sim, st, &inv_col, &groups)?.into_iter().zip(&groups) {
            col_max_body(&mut out.col_max, &cmax);
            for ((v, a), &i) in best.into_iter().zip(rows) {
                out.row_max[i] = v;
                out.row_arg[i] = a;
            }
        }
    }
    Ok(out)
}

/// Explicit confidences of some rows (for tests against kornia's `conf_matrix`).
pub fn conf_rows(f0: &Tensor, f1t: &Tensor, temperature: f32, st: &DualSoftmaxStats, rows: &[usize]) -> Result<Vec<Vec<f32>>> {
    let sim = Sim::new(f0, f1t, temperature)?;
    let s = sim.s;
    let inv_col: Vec<f32> = st.col_sum.iter().map(|z| 1.0 / z).collect();
    let mut res = vec![];
    let mut tile = vec![];
    for &i in rows {
        // the same tiles as the passes (a GEMM's rounding can depend on the row's position)
        let (u0, r) = (i / RB * RB, i % RB);
        let lhs = Lhs::Range(u0, RB.min(sim.l - u0));
        let mut conf = vec![0f32; s];
        let mut j0 = 0;
        while j0 < s {
            let nc = CB.min(s - j0);
            sim.tile(&lhs, j0, nc, &mut tile)?;
            let row = &tile[r * nc..(r + 1) * nc];
            conf_row(&mut conf[j0..j0 + nc], row, st.row_max[i], 1.0 / st.row_sum[i], &st.col_max[j0..j0 + nc], &inv_col[j0..j0 + nc]);
            j0 += nc;
        }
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
    let sim = Sim::new(&f0s, &f1t, temperature as f32)?;
    drop((f0s, f1t));
    let thr = thr.max(0.0) as f32;
    let cm = if thr > 0.0 {
        let (st, cand) = stats_blocks(&sim, Some(thr.ln() - 1.0))?;
        conf_max_cand(&sim, &st, &cand)?
    } else {
        let (st, _) = stats_blocks(&sim, None)?;
        conf_max_sim(&sim, &st)?
    };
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

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Tensor};

    /// kornia's dual softmax computed densely in f64: (i, j) pairs of the mutual maxima above
    /// `thr` (all cells unmasked, no border).
    fn dense_reference(f0: &[f32], f1: &[f32], l: usize, s: usize, c: usize, t: f64, thr: f64) -> Vec<(usize, usize)> {
        let sc = 1.0 / (c as f64).sqrt();
        let sim: Vec<f64> = (0..l * s)
            .map(|k| {
                let (i, j) = (k / s, k % s);
                (0..c).map(|q| f0[i * c + q] as f64 * sc * f1[j * c + q] as f64 * sc).sum::<f64>() / t
            })
            .collect();
        let lse = |it: &mut dyn Iterator<Item = f64>| {
            let v: Vec<f64> = it.collect();
            let m = v.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            m + v.iter().map(|x| (x - m).exp()).sum::<f64>().ln()
        };
        let rl: Vec<f64> = (0..l).map(|i| lse(&mut (0..s).map(|j| sim[i * s + j]))).collect();
        let cl: Vec<f64> = (0..s).map(|j| lse(&mut (0..l).map(|i| sim[i * s + j]))).collect();
        let conf = |i: usize, j: usize| (2.0 * sim[i * s + j] - rl[i] - cl[j]).exp();
        let mut out = vec![];
        for i in 0..l {
            let j = (0..s).max_by(|&a, &b| conf(i, a).total_cmp(&conf(i, b))).unwrap();
            let v = conf(i, j);
            if v > thr && (0..l).all(|q| conf(q, j) <= v) {
                out.push((i, j));
            }
        }
        out
    }

    /// Random features where most rows of f1 are noisy copies of rows of f0, so that both
    /// confident matches and flat rows occur; `scale` sets how peaked the softmax is.
    fn features(l: usize, s: usize, c: usize, scale: f32) -> (Vec<f32>, Vec<f32>) {
        let dev = Device::Cpu;
        let f0 = (Tensor::randn(0f32, 1.0, (l, c), &dev).unwrap() * scale as f64).unwrap();
        let noise = Tensor::randn(0f32, 0.3, (s, c), &dev).unwrap();
        let idx = Tensor::from_vec((0..s as u32).map(|j| (j * 7) % l as u32).collect::<Vec<_>>(), s, &dev).unwrap();
        let f1 = (f0.index_select(&idx, 0).unwrap() + (noise * scale as f64).unwrap()).unwrap();
        (f0.flatten_all().unwrap().to_vec1().unwrap(), f1.flatten_all().unwrap().to_vec1().unwrap())
    }

    /// The streamed two-pass matching (candidate cells, and the recomputed flat rows of more
    /// than MAX_CAND candidates) finds exactly the dense computation's matches.
    #[test]
    fn streamed_matching_equals_the_dense_dual_softmax() {
        let (l, s, c) = (700usize, 900usize, 32usize);
        for (scale, thr) in [(1.0f32, 0.2f64), (0.6, 1e-7), (1.0, 1e-9)] {
            let (a, b) = features(l, s, c, scale);
            let dev = Device::Cpu;
            let f0 = Tensor::from_vec(a.clone(), (l, c), &dev).unwrap();
            let f1 = Tensor::from_vec(b.clone(), (s, c), &dev).unwrap();
            let ids0: Vec<usize> = (0..l).collect();
            let ids1: Vec<usize> = (0..s).collect();
            let got: Vec<(usize, usize)> =
                coarse_match(&f0, &f1, &ids0, &ids1, &vec![true; l], &vec![true; s], 0.1, thr).unwrap().iter().map(|m| (m.i, m.j)).collect();
            let want = dense_reference(&a, &b, l, s, c, 0.1, thr);
            assert!(!want.is_empty());
            assert_eq!(got, want, "scale {scale} thr {thr}");
        }
    }
}
