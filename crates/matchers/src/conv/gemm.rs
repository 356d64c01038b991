//! Single-threaded GEMM calls (the `gemm` crate) whose rounding does not depend on how many
//! output columns are computed at once, and the job splitting that keeps it so.

/// `dst (m, n) = lhs (m, k) @ rhs (k, n)`, row-major with the given row strides, single
/// threaded. The `gemm` crate picks its depth blocking from the matrix sizes (whole `k` up
/// to 512 when `m` and `n` are small, a cache-derived block otherwise) and a different
/// summation for `n == 1`; calling it on depth blocks of at most 512 (each one then summed
/// whole) makes every output's rounding independent of how many columns are computed at once,
/// so a span-restricted layer rounds exactly like the whole map (callers keep `n >= 2`).
///
/// # Safety
/// `dst` must be valid for writes, and `lhs` / `rhs` for reads, of every element the row
/// strides address: `m` rows of `n` (`dst`), `m` rows of `k` (`lhs`), `k` rows of `n` (`rhs`);
/// `dst` must not overlap the operands.
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn gemm_rowmajor(
    m: usize,
    n: usize,
    k: usize,
    dst: *mut f32,
    dst_rs: usize,
    lhs: *const f32,
    lhs_rs: usize,
    rhs: *const f32,
    rhs_rs: usize,
) {
    gemm_strided(m, n, k, dst, dst_rs, (lhs, lhs_rs, 1), (rhs, rhs_rs, 1), false)
}

/// [`gemm_rowmajor`] with explicit `(pointer, row stride, column stride)` operands;
/// `accumulate` adds to `dst` instead of overwriting it.
///
/// # Safety
/// As [`gemm_rowmajor`], with every operand element addressed through its two strides.
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn gemm_strided(
    m: usize,
    n: usize,
    k: usize,
    dst: *mut f32,
    dst_rs: usize,
    lhs: (*const f32, usize, usize),
    rhs: (*const f32, usize, usize),
    accumulate: bool,
) {
    let blocks = k.div_ceil(512).max(1);
    let kb = k.div_ceil(blocks);
    let mut k0 = 0;
    while k0 < k {
        let kn = kb.min(k - k0);
        // SAFETY: the caller's contract covers all `k` columns of `lhs` and rows of `rhs`; the
        // block `k0..k0 + kn` lies within them.
        gemm::gemm(
            m,
            n,
            kn,
            dst,
            1,
            dst_rs as isize,
            accumulate || k0 > 0,
            lhs.0.add(k0 * lhs.2),
            lhs.2 as isize,
            lhs.1 as isize,
            rhs.0.add(k0 * rhs.1),
            rhs.2 as isize,
            rhs.1 as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
        k0 += kn;
    }
}

/// Splits `lo..hi` into chunks of at most about `chunk` items, balanced so that no chunk has a
/// single item unless the range has (see [`gemm_rowmajor`]).
pub(super) fn balanced_chunks(lo: usize, hi: usize, chunk: usize) -> impl Iterator<Item = (usize, usize)> {
    let n = hi.saturating_sub(lo);
    let parts = n.div_ceil(chunk.max(2)).max(1);
    let per = n.div_ceil(parts);
    (0..parts).map(move |i| (lo + i * per, (lo + (i + 1) * per).min(hi))).filter(|(a, b)| a < b)
}

/// Widens `lo..hi` to at least two items within `0..n` (see [`gemm_rowmajor`]).
pub(super) fn at_least_two(lo: usize, hi: usize, n: usize) -> (usize, usize) {
    if hi - lo == 1 && n >= 2 {
        let a = lo.min(n - 2);
        (a, a + 2)
    } else {
        (lo, hi)
    }
}
