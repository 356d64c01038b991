//! Mutual nearest neighbours of two descriptor sets on the CPU (`XFeat.match`: `argmax` of
//! the similarity `f0 f1^T` along both axes, `torch.max`'s first index on ties), without
//! materialising the `n0 x n1` similarity matrix, and a box-restricted variant that computes
//! only the rows and columns the association can use.
//!
//! Hand-written rather than a GEMM plus two arg-max passes (the previous version, candle's
//! matmul then one pass over the 64 MB matrix for 4096 x 4096): the arg-max passes were
//! memory-bound and took as long as the product. Here each block of similarities is reduced
//! while it is still in registers.
//!
//! Every similarity is the same chain of fused multiply-adds over the 64 channels in order
//! (`acc = fma(a[k], b[k], acc)`, from 0), whichever routine computes it and whichever side
//! is the query: so the box-restricted result is exactly the full result filtered, and both
//! give the bits of a GEMM that accumulates the same way (tested against candle's matmul).

// The kernels walk fixed-size register blocks in lockstep by index: the form the
// auto-vectoriser turns into vector code.
#![allow(clippy::needless_range_loop)]

use rayon::prelude::*;

use crate::conv::simd_dispatch;

/// Descriptor width.
pub const DIM: usize = 64;
/// Rows of a register block.
const ROWS: usize = 4;
/// Columns of a register block (two AVX-512 vectors per row: 8 independent accumulators).
const LANES: usize = 32;

/// `n x 64` row-major descriptors as `64 x n` (channel-major), the layout the kernels stream.
pub fn transpose(desc: &[f32], n: usize) -> Vec<f32> {
    debug_assert_eq!(desc.len(), n * DIM);
    let mut t = vec![0f32; n * DIM];
    for (i, d) in desc.chunks_exact(DIM).enumerate() {
        for (k, &v) in d.iter().enumerate() {
            t[k * n + i] = v;
        }
    }
    t
}

/// The best target of a query: index (first on ties) and similarity.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Best {
    pub index: usize,
    pub sim: f32,
}

impl Best {
    const NONE: Best = Best { index: usize::MAX, sim: f32::NEG_INFINITY };
    /// The better of two candidates: higher similarity, then lower index (`torch.argmax`).
    #[inline(always)]
    fn or(self, o: Best) -> Best {
        if o.sim > self.sim || (o.sim == self.sim && o.index < self.index) {
            o
        } else {
            self
        }
    }
}

/// One similarity, the scalar form of the block kernel (the same operations in the same order).
#[inline(always)]
fn dot(q: &[f32], tt: &[f32], n: usize, j: usize) -> f32 {
    let mut s = 0f32;
    for (k, &a) in q.iter().enumerate() {
        s = a.mul_add(tt[k * n + j], s);
    }
    s
}

/// The `R x LANES` similarities of queries `q` (rows of 64) with targets `j0..j0 + LANES`.
#[inline(always)]
fn block<const R: usize>(q: [&[f32]; R], tt: &[f32], n: usize, j0: usize) -> [[f32; LANES]; R] {
    let mut acc = [[0f32; LANES]; R];
    for k in 0..DIM {
        let t: &[f32; LANES] = tt[k * n + j0..k * n + j0 + LANES].try_into().expect("block inside");
        for r in 0..R {
            let a = q[r][k];
            for l in 0..LANES {
                acc[r][l] = a.mul_add(t[l], acc[r][l]);
            }
        }
    }
    acc
}

/// Each target's best query so far, as two arrays (the vectorised updates need them apart).
struct ColBest<'a> {
    sim: &'a mut [f32],
    index: &'a mut [u32],
}

/// Best target of each of `R` queries, and (when `cols` is given) each target's best query
/// among them: `cols` is updated with the queries' indices `i0..i0 + R`.
#[inline(always)]
fn scan<const R: usize>(q: [&[f32]; R], i0: usize, tt: &[f32], n: usize, mut cols: Option<&mut ColBest>) -> [Best; R] {
    let mut lane_best = [[f32::NEG_INFINITY; LANES]; R];
    let mut lane_arg = [[u32::MAX; LANES]; R];
    let full = n / LANES * LANES;
    for j0 in (0..full).step_by(LANES) {
        let s = block(q, tt, n, j0);
        for r in 0..R {
            for l in 0..LANES {
                let better = s[r][l] > lane_best[r][l];
                lane_best[r][l] = if better { s[r][l] } else { lane_best[r][l] };
                lane_arg[r][l] = if better { (j0 + l) as u32 } else { lane_arg[r][l] };
            }
        }
        if let Some(c) = cols.as_deref_mut() {
            let cs: &mut [f32; LANES] = (&mut c.sim[j0..j0 + LANES]).try_into().expect("block inside");
            let ci: &mut [u32; LANES] = (&mut c.index[j0..j0 + LANES]).try_into().expect("block inside");
            for r in 0..R {
                let row = (i0 + r) as u32;
                for l in 0..LANES {
                    // rows in increasing order and a strict comparison: the first row on ties
                    let better = s[r][l] > cs[l];
                    cs[l] = if better { s[r][l] } else { cs[l] };
                    ci[l] = if better { row } else { ci[l] };
                }
            }
        }
    }
    let mut best = [Best::NONE; R];
    for r in 0..R {
        for l in 0..LANES {
            if lane_arg[r][l] != u32::MAX {
                best[r] = best[r].or(Best { index: lane_arg[r][l] as usize, sim: lane_best[r][l] });
            }
        }
        for j in full..n {
            let s = dot(q[r], tt, n, j);
            best[r] = best[r].or(Best { index: j, sim: s });
            if let Some(c) = cols.as_deref_mut() {
                if s > c.sim[j] {
                    c.sim[j] = s;
                    c.index[j] = (i0 + r) as u32;
                }
            }
        }
    }
    best
}

/// [`scan`] over consecutive queries (rows `i0..` of `queries`), in blocks of [`ROWS`].
#[inline(always)]
fn scan_rows(queries: &[f32], i0: usize, tt: &[f32], n: usize, out: &mut [Best], mut cols: Option<&mut ColBest>) {
    let m = queries.len() / DIM;
    let row = |i: usize| &queries[i * DIM..(i + 1) * DIM];
    let mut i = 0;
    while i + ROWS <= m {
        let b = scan([row(i), row(i + 1), row(i + 2), row(i + 3)], i0 + i, tt, n, cols.as_deref_mut());
        out[i..i + ROWS].copy_from_slice(&b);
        i += ROWS;
    }
    while i < m {
        out[i] = scan([row(i)], i0 + i, tt, n, cols.as_deref_mut())[0];
        i += 1;
    }
}

/// Queries per parallel job.
const JOB_ROWS: usize = 64;

/// For each query (rows of `queries`, `m x 64`) its best target among the `n` of `tt`
/// (`64 x n`, [`transpose`]): `torch.max(sim, dim=1)`.
pub fn best_targets(queries: &[f32], tt: &[f32], n: usize) -> Vec<Best> {
    let m = queries.len() / DIM;
    let mut out = vec![Best::NONE; m];
    if n == 0 {
        return out;
    }
    out.par_chunks_mut(JOB_ROWS).zip(queries.par_chunks(JOB_ROWS * DIM)).for_each(|(o, q)| {
        simd_dispatch!(scan_rows(q, 0, tt, n, o, None));
    });
    out
}

/// Both directions at once: each row of `a` (`n0 x 64`) its best column of `b_t`
/// (`64 x n1`), and each column its best row.
pub fn best_both(a: &[f32], n0: usize, b_t: &[f32], n1: usize) -> (Vec<Best>, Vec<Best>) {
    let mut rows = vec![Best::NONE; n0];
    if n0 == 0 || n1 == 0 {
        return (rows, vec![Best::NONE; n1]);
    }
    // Each job reduces its rows and keeps its own column maxima; the jobs' column maxima are
    // merged in row order (ties to the lower row, as within a job).
    let job_rows = n0.div_ceil(rayon::current_num_threads().max(1) * 4).max(ROWS);
    let cols_parts: Vec<(Vec<f32>, Vec<u32>)> = rows
        .par_chunks_mut(job_rows)
        .zip(a.par_chunks(job_rows * DIM))
        .enumerate()
        .map(|(ji, (o, q))| {
            let (mut sim, mut index) = (vec![f32::NEG_INFINITY; n1], vec![u32::MAX; n1]);
            let mut cols = ColBest { sim: &mut sim, index: &mut index };
            simd_dispatch!(scan_rows(q, ji * job_rows, b_t, n1, o, Some(&mut cols)));
            (sim, index)
        })
        .collect();
    let mut cols = vec![Best::NONE; n1];
    for (sim, index) in cols_parts {
        for ((c, s), i) in cols.iter_mut().zip(sim).zip(index) {
            if i != u32::MAX {
                *c = c.or(Best { index: i as usize, sim: s });
            }
        }
    }
    (rows, cols)
}

/// Mutual nearest neighbours with similarity above `min_sim` (none when `min_sim <= 0`):
/// `(i, j, sim)` in increasing `i` (`XFeat.match`).
pub fn mutual_nn(f0: &[f32], n0: usize, f1: &[f32], n1: usize, min_sim: f32) -> Vec<(usize, usize, f32)> {
    let (rows, cols) = best_both(f0, n0, &transpose(f1, n1), n1);
    rows.iter()
        .enumerate()
        .filter(|&(i, b)| b.index != usize::MAX && cols[b.index].index == i && (min_sim <= 0.0 || b.sim > min_sim))
        .map(|(i, b)| (i, b.index, b.sim))
        .collect()
}

/// The mutual nearest neighbours `(i, j, sim)` of [`mutual_nn`] with `keep0[i] || keep1[j]`,
/// in the same order, computing only the similarities that decide them: the rows of the kept
/// `i`, the columns of the kept `j`, and then the columns (rows) their best partners need to be
/// checked for mutuality. About `2 (k0 + k1) / (n0 + n1)` of the full work for `k0`, `k1`
/// kept points.
pub fn mutual_nn_kept(
    f0: &[f32],
    n0: usize,
    keep0: &[bool],
    f1: &[f32],
    n1: usize,
    keep1: &[bool],
    min_sim: f32,
) -> Vec<(usize, usize, f32)> {
    assert_eq!((keep0.len(), keep1.len()), (n0, n1), "keep masks");
    if n0 == 0 || n1 == 0 {
        return Vec::new();
    }
    let gather = |f: &[f32], idx: &[usize]| -> Vec<f32> { idx.iter().flat_map(|&i| f[i * DIM..(i + 1) * DIM].iter().copied()).collect() };
    let (t0, t1) = (transpose(f0, n0), transpose(f1, n1));
    // best[i] of rows and best[j] of columns, computed where needed
    let mut row_best: Vec<Option<Best>> = vec![None; n0];
    let mut col_best: Vec<Option<Best>> = vec![None; n1];
    let rows_a: Vec<usize> = (0..n0).filter(|&i| keep0[i]).collect();
    let cols_b: Vec<usize> = (0..n1).filter(|&j| keep1[j]).collect();
    for (&i, b) in rows_a.iter().zip(best_targets(&gather(f0, &rows_a), &t1, n1)) {
        row_best[i] = Some(b);
    }
    for (&j, b) in cols_b.iter().zip(best_targets(&gather(f1, &cols_b), &t0, n0)) {
        col_best[j] = Some(b);
    }
    // the partners: columns the kept rows point to, rows the kept columns point to
    let mut more_cols: Vec<usize> = rows_a.iter().filter_map(|&i| row_best[i]).map(|b| b.index).filter(|&j| col_best[j].is_none()).collect();
    let mut more_rows: Vec<usize> = cols_b.iter().filter_map(|&j| col_best[j]).map(|b| b.index).filter(|&i| row_best[i].is_none()).collect();
    for v in [&mut more_cols, &mut more_rows] {
        v.sort_unstable();
        v.dedup();
    }
    for (&j, b) in more_cols.iter().zip(best_targets(&gather(f1, &more_cols), &t0, n0)) {
        col_best[j] = Some(b);
    }
    for (&i, b) in more_rows.iter().zip(best_targets(&gather(f0, &more_rows), &t1, n1)) {
        row_best[i] = Some(b);
    }
    (0..n0)
        .filter_map(|i| {
            let b = row_best[i]?;
            let j = b.index;
            let mutual = col_best[j]?.index == i;
            (mutual && (keep0[i] || keep1[j]) && (min_sim <= 0.0 || b.sim > min_sim)).then_some((i, j, b.sim))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn descriptors(rng: &mut impl Rng, n: usize) -> Vec<f32> {
        let mut d: Vec<f32> = (0..n * DIM).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        for v in d.chunks_exact_mut(DIM) {
            let s = v.iter().map(|x| x * x).sum::<f32>().sqrt();
            v.iter_mut().for_each(|x| *x /= s);
        }
        d
    }

    /// The definition: the whole matrix, then arg-max along both axes, first index on ties.
    fn brute(f0: &[f32], n0: usize, f1: &[f32], n1: usize, min_sim: f32) -> Vec<(usize, usize, f32)> {
        if n1 == 0 {
            return Vec::new();
        }
        let t1 = transpose(f1, n1);
        let sim = |i: usize, j: usize| dot(&f0[i * DIM..(i + 1) * DIM], &t1, n1, j);
        let m12: Vec<(usize, f32)> = (0..n0)
            .map(|i| (0..n1).fold((0, f32::NEG_INFINITY), |(bj, bv), j| if sim(i, j) > bv { (j, sim(i, j)) } else { (bj, bv) }))
            .collect();
        let m21: Vec<usize> = (0..n1).map(|j| (0..n0).fold((0, f32::NEG_INFINITY), |(bi, bv), i| if sim(i, j) > bv { (i, sim(i, j)) } else { (bi, bv) }).0).collect();
        (0..n0).filter(|&i| m21[m12[i].0] == i && (min_sim <= 0.0 || m12[i].1 > min_sim)).map(|i| (i, m12[i].0, m12[i].1)).collect()
    }

    #[test]
    fn mutual_nn_is_the_definition_on_every_size_class() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for &(n0, n1) in &[(1, 1), (3, 40), (77, 31), (130, 129), (257, 300), (0, 5), (5, 0)] {
            let (f0, f1) = (descriptors(&mut rng, n0), descriptors(&mut rng, n1));
            for min in [-1.0, 0.2] {
                assert_eq!(mutual_nn(&f0, n0, &f1, n1, min), brute(&f0, n0, &f1, n1, min), "{n0}x{n1} min {min}");
            }
        }
    }

    #[test]
    fn ties_go_to_the_first_index_in_both_directions() {
        // every descriptor the same: row 0 <-> column 0 only
        let one: Vec<f32> = (0..DIM).map(|k| if k == 0 { 1.0 } else { 0.0 }).collect();
        let f = |n: usize| one.iter().copied().cycle().take(n * DIM).collect::<Vec<_>>();
        for &(n0, n1) in &[(9, 70), (70, 9), (33, 33)] {
            assert_eq!(mutual_nn(&f(n0), n0, &f(n1), n1, -1.0), vec![(0, 0, 1.0)]);
            let keep0: Vec<bool> = (0..n0).map(|i| i == n0 - 1).collect();
            let keep1 = vec![false; n1];
            // kept row n0-1 points to column 0, whose best row is 0: not mutual
            assert!(mutual_nn_kept(&f(n0), n0, &keep0, &f(n1), n1, &keep1, -1.0).is_empty());
        }
    }

    #[test]
    fn the_kept_variant_is_the_full_result_filtered() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for trial in 0..40 {
            let (n0, n1) = (rng.random_range(1..300), rng.random_range(1..300));
            // clustered descriptors so that many points have mutual partners
            let centres = descriptors(&mut rng, 20);
            let mut noisy = |n: usize| -> Vec<f32> {
                let mut d = Vec::with_capacity(n * DIM);
                for _ in 0..n {
                    let c = rng.random_range(0..20);
                    d.extend((0..DIM).map(|k| centres[c * DIM + k] + rng.random_range(-0.05f32..0.05)));
                }
                d
            };
            let (f0, f1) = (noisy(n0), noisy(n1));
            let p0 = rng.random_range(0.0..1.0);
            let keep0: Vec<bool> = (0..n0).map(|_| rng.random_bool(p0)).collect();
            let keep1: Vec<bool> = (0..n1).map(|_| rng.random_bool(0.3)).collect();
            let min = if trial % 2 == 0 { -1.0 } else { 0.9 };
            let want: Vec<_> = mutual_nn(&f0, n0, &f1, n1, min).into_iter().filter(|&(i, j, _)| keep0[i] || keep1[j]).collect();
            assert_eq!(mutual_nn_kept(&f0, n0, &keep0, &f1, n1, &keep1, min), want, "trial {trial}");
        }
    }
}

#[cfg(test)]
mod gemm_bits {
    use super::*;
    use candle_core::{Device, Tensor};
    use rand::{Rng, SeedableRng};

    /// What the previous version computed (candle's matmul): the same bits, so the new
    /// kernel changes no match.
    #[test]
    fn similarities_have_the_bits_of_candles_matmul() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let (n0, n1) = (300, 517);
        let f0: Vec<f32> = (0..n0 * DIM).map(|_| rng.random_range(-0.3f32..0.3)).collect();
        let f1: Vec<f32> = (0..n1 * DIM).map(|_| rng.random_range(-0.3f32..0.3)).collect();
        let a = Tensor::from_slice(&f0, (n0, DIM), &Device::Cpu).unwrap();
        let b = Tensor::from_slice(&f1, (n1, DIM), &Device::Cpu).unwrap();
        let sim = a.matmul(&b.t().unwrap()).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let t1 = transpose(&f1, n1);
        let differ = (0..n0 * n1).filter(|&x| dot(&f0[x / n1 * DIM..(x / n1 + 1) * DIM], &t1, n1, x % n1) != sim[x]).count();
        assert_eq!(differ, 0, "{differ} of {} similarities differ from candle's", n0 * n1);
    }
}
