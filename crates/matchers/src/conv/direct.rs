//! XFeat's direct 3x3 convolution (padding 1, stride 1 or 2) for few channels: register-blocked
//! over 8 output channels x 8 (AVX2) or 32 (AVX-512) columns, faster than im2col + GEMM for
//! every 3x3 layer of XFeat (BENCHMARKS.md).

use super::host::SendPtr;
use super::simd::simd_level;

/// Output channels and columns computed together by the direct convolution's
/// register-blocked inner kernel.
const CO_BLK: usize = 8;
const X_BLK: usize = 8;
/// Output columns are padded to a multiple of this (the AVX-512 kernel's block).
const X_PAD: usize = 32;

/// Everything one output row of the direct convolution needs.
struct RowJob<'a> {
    src: &'a [f32],
    taps: &'a [(usize, usize)],
    wr: &'a [f32],
    bias: &'a [f32],
    rl: usize,
    s: usize,
    cout: usize,
    coutp: usize,
    wo: usize,
    wop: usize,
    ho: usize,
    relu: bool,
    out: SendPtr,
}

/// AVX2/FMA version of [`row_kernel_generic`] with explicit intrinsics: eight
/// 8-wide accumulators (8 output channels x 8 columns).
///
/// # Safety
/// The CPU must have AVX2 and FMA, and `j` must be a job of [`conv3x3_direct_impl`]: its
/// source rows padded so that every load of `X_PAD` columns at a tap stays inside `src`, its
/// output holding `cout x ho x wo` values of which row `y` is written by this call only.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn row_kernel_avx2(j: &RowJob, y: usize) {
    use std::arch::x86_64::*;
    let row0 = y * j.s;
    let src = j.src.as_ptr();
    let wr = j.wr.as_ptr();
    for cb in (0..j.coutp).step_by(CO_BLK) {
        let mut x0 = 0;
        while x0 < j.wop {
            let mut acc = [_mm256_setzero_ps(); CO_BLK];
            for (c, a) in acc.iter_mut().enumerate() {
                *a = _mm256_set1_ps(j.bias.get(cb + c).copied().unwrap_or(0.0));
            }
            for (t, &(rb, co)) in j.taps.iter().enumerate() {
                let o = (rb + row0) * j.rl + co + x0;
                debug_assert!(o + X_BLK <= j.src.len());
                let sv = _mm256_loadu_ps(src.add(o));
                let wp = wr.add(t * j.coutp + cb);
                acc[0] = _mm256_fmadd_ps(_mm256_broadcast_ss(&*wp), sv, acc[0]);
                acc[1] = _mm256_fmadd_ps(_mm256_broadcast_ss(&*wp.add(1)), sv, acc[1]);
                acc[2] = _mm256_fmadd_ps(_mm256_broadcast_ss(&*wp.add(2)), sv, acc[2]);
                acc[3] = _mm256_fmadd_ps(_mm256_broadcast_ss(&*wp.add(3)), sv, acc[3]);
                acc[4] = _mm256_fmadd_ps(_mm256_broadcast_ss(&*wp.add(4)), sv, acc[4]);
                acc[5] = _mm256_fmadd_ps(_mm256_broadcast_ss(&*wp.add(5)), sv, acc[5]);
                acc[6] = _mm256_fmadd_ps(_mm256_broadcast_ss(&*wp.add(6)), sv, acc[6]);
                acc[7] = _mm256_fmadd_ps(_mm256_broadcast_ss(&*wp.add(7)), sv, acc[7]);
            }
            let n = X_BLK.min(j.wo - x0.min(j.wo));
            let zero = _mm256_setzero_ps();
            for (c, a) in acc.iter().enumerate().take(j.cout.saturating_sub(cb)) {
                let v = if j.relu { _mm256_max_ps(*a, zero) } else { *a };
                let dst = j.out.get().add(((cb + c) * j.ho + y) * j.wo + x0);
                if n == X_BLK {
                    _mm256_storeu_ps(dst, v);
                } else {
                    let mut tmp = [0f32; X_BLK];
                    _mm256_storeu_ps(tmp.as_mut_ptr(), v);
                    std::ptr::copy_nonoverlapping(tmp.as_ptr(), dst, n);
                }
            }
            x0 += X_BLK;
        }
    }
}

/// Output row `y` of the direct convolution: `CO_BLK x X_BLK` accumulators
/// over all taps (portable version).
fn row_kernel_generic(j: &RowJob, y: usize) {
    let row0 = y * j.s;
    for cb in (0..j.coutp).step_by(CO_BLK) {
        for x0 in (0..j.wop).step_by(X_BLK) {
            let mut acc = [[0f32; X_BLK]; CO_BLK];
            for (c, a) in acc.iter_mut().enumerate() {
                *a = [j.bias.get(cb + c).copied().unwrap_or(0.0); X_BLK];
            }
            for (t, &(rb, co)) in j.taps.iter().enumerate() {
                let o = (rb + row0) * j.rl + co + x0;
                let sv: &[f32; X_BLK] = j.src[o..o + X_BLK].try_into().unwrap();
                let wv: &[f32; CO_BLK] = j.wr[t * j.coutp + cb..t * j.coutp + cb + CO_BLK].try_into().unwrap();
                for c in 0..CO_BLK {
                    for i in 0..X_BLK {
                        acc[c][i] += wv[c] * sv[i];
                    }
                }
            }
            let n = X_BLK.min(j.wo - x0.min(j.wo));
            for (c, a) in acc.iter().enumerate().take(j.cout.saturating_sub(cb)) {
                let co = cb + c;
                for (i, &v) in a.iter().take(n).enumerate() {
                    // SAFETY: output i of `n` of row y, channel co, from column x0: inside
                    // `out` (`x0 + n <= wo`), and row y is written by this call only; written
                    // through the pointer, as `out` is not initialised before.
                    unsafe { j.out.get().add((co * j.ho + y) * j.wo + x0 + i).write(if j.relu { v.max(0.0) } else { v }) };
                }
            }
        }
    }
}

/// AVX-512 version: 8 output channels x 32 columns (16 zmm accumulators).
///
/// # Safety
/// The CPU must have AVX-512F; `j` as for [`row_kernel_avx2`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn row_kernel_avx512(j: &RowJob, y: usize) {
    use std::arch::x86_64::*;
    let row0 = y * j.s;
    let src = j.src.as_ptr();
    let wr = j.wr.as_ptr();
    for cb in (0..j.coutp).step_by(CO_BLK) {
        let mut x0 = 0;
        while x0 < j.wop {
            let mut lo = [_mm512_setzero_ps(); CO_BLK];
            let mut hi = [_mm512_setzero_ps(); CO_BLK];
            for c in 0..CO_BLK {
                let b = _mm512_set1_ps(j.bias.get(cb + c).copied().unwrap_or(0.0));
                lo[c] = b;
                hi[c] = b;
            }
            for (t, &(rb, co)) in j.taps.iter().enumerate() {
                let o = (rb + row0) * j.rl + co + x0;
                debug_assert!(o + 32 <= j.src.len());
                let s0 = _mm512_loadu_ps(src.add(o));
                let s1 = _mm512_loadu_ps(src.add(o + 16));
                let wp = wr.add(t * j.coutp + cb);
                for c in 0..CO_BLK {
                    let wv = _mm512_set1_ps(*wp.add(c));
                    lo[c] = _mm512_fmadd_ps(wv, s0, lo[c]);
                    hi[c] = _mm512_fmadd_ps(wv, s1, hi[c]);
                }
            }
            let n = 32.min(j.wo - x0.min(j.wo));
            let zero = _mm512_setzero_ps();
            for c in 0..CO_BLK.min(j.cout.saturating_sub(cb)) {
                let (mut a, mut b) = (lo[c], hi[c]);
                if j.relu {
                    a = _mm512_max_ps(a, zero);
                    b = _mm512_max_ps(b, zero);
                }
                let dst = j.out.get().add(((cb + c) * j.ho + y) * j.wo + x0);
                if n == 32 {
                    _mm512_storeu_ps(dst, a);
                    _mm512_storeu_ps(dst.add(16), b);
                } else {
                    let mut tmp = [0f32; 32];
                    _mm512_storeu_ps(tmp.as_mut_ptr(), a);
                    _mm512_storeu_ps(tmp.as_mut_ptr().add(16), b);
                    std::ptr::copy_nonoverlapping(tmp.as_ptr(), dst, n);
                }
            }
            x0 += 32;
        }
    }
}

/// The row kernel for [`simd_level`] (lowered with `MVASSOC_MAX_SIMD` to compare them).
fn pick_row_kernel() -> fn(&RowJob, usize) {
    #[cfg(target_arch = "x86_64")]
    match simd_level() {
        // SAFETY: level 2 is only reported on CPUs with AVX-512F; the jobs are
        // conv3x3_direct_impl's.
        2 => return |j, y| unsafe { row_kernel_avx512(j, y) },
        // SAFETY: level 1 is only reported on CPUs with AVX2 and FMA; jobs as above.
        1 => return |j, y| unsafe { row_kernel_avx2(j, y) },
        _ => {}
    }
    row_kernel_generic
}

/// Direct 3x3 convolution, padding 1, stride 1 or 2, of a `(cin, h, w)` input:
/// faster than im2col + GEMM when there are few channels. `wr` is the kernel
/// laid out `[(ci * 3 + ky) * 3 + kx][co]` with `co` padded to `coutp` (a
/// multiple of `CO_BLK`). Stride 2 reads the even and odd columns of the padded
/// input from de-interleaved copies so that all reads are contiguous.
#[allow(clippy::too_many_arguments)]
fn conv3x3_direct_impl(x: &[f32], cin: usize, h: usize, w: usize, wr: &[f32], bias: &[f32], cout: usize, coutp: usize, s: usize, relu: bool) -> (Vec<f32>, usize, usize) {
    use rayon::prelude::*;
    let (ho, wo) = ((h - 1) / s + 1, (w - 1) / s + 1);
    let wop = wo.div_ceil(X_PAD) * X_PAD;
    let ph = h + 2;
    // Source planes: for stride 1 one padded copy per channel (row length rl);
    // for stride 2 an even-column and an odd-column copy per channel.
    let rl = if s == 1 { (w + 2).max(wop + 2) } else { wop + 1 };
    let nplanes = if s == 1 { cin } else { 2 * cin };
    // Every value of the planes is written once below (the borders as zeros), by one job
    // per channel: zeroing the whole buffer first, then copying, was two single-threaded
    // passes over it (7 % of XFeat's time was in memset).
    let per_ci = (nplanes / cin) * ph * rl;
    let mut src: Vec<f32> = Vec::with_capacity(cin * per_ci);
    src.spare_capacity_mut()[..cin * per_ci].par_chunks_mut(per_ci).enumerate().for_each(|(ci, planes)| {
        for (pi, plane) in planes.chunks_mut(ph * rl).enumerate() {
            let (first, rest) = plane.split_at_mut(rl);
            let (rows, last) = rest.split_at_mut(h * rl);
            zero(first);
            zero(last);
            for (yy, row) in rows.chunks_mut(rl).enumerate() {
                let r = &x[(ci * h + yy) * w..(ci * h + yy + 1) * w];
                // stride 1: column p of the padded row is input column p - 1; stride 2:
                // padded column p = xx + 1, odd xx in the even plane at (xx + 1) / 2, even xx
                // in the odd plane at xx / 2
                let n = match (s, pi) {
                    (1, _) => {
                        row[0].write(0.0);
                        put(&mut row[1..], r.iter().copied());
                        1 + w
                    }
                    (_, 0) => {
                        row[0].write(0.0);
                        put(&mut row[1..], r.iter().copied().skip(1).step_by(2));
                        1 + w / 2
                    }
                    _ => {
                        put(row, r.iter().copied().step_by(2));
                        w.div_ceil(2)
                    }
                };
                zero(&mut row[n..]);
            }
        }
    });
    // SAFETY: the jobs above wrote all cin * per_ci values: in each plane the first and last
    // rows, and in every other row the columns before, inside and after the copied input.
    unsafe { src.set_len(cin * per_ci) };
    // Offset of tap (ci, ky, kx) relative to the start of output row y's source row.
    let taps: Vec<(usize, usize)> = (0..cin * 9)
        .map(|t| {
            let (ci, ky, kx) = (t / 9, (t / 3) % 3, t % 3);
            if s == 1 {
                (ci * ph + ky, kx) // (row index base, column offset)
            } else {
                let plane = 2 * ci + (kx % 2);
                (plane * ph + ky, kx / 2)
            }
        })
        .collect();
    // Not zeroed: the row kernels write every output value (see below).
    let mut out: Vec<f32> = Vec::with_capacity(cout * ho * wo);
    let optr = SendPtr(out.as_mut_ptr());
    let job = RowJob { src: &src, taps: &taps, wr, bias, rl, s, cout, coutp, wo, wop, ho, relu, out: optr };
    let kernel: fn(&RowJob, usize) = pick_row_kernel();
    (0..ho).into_par_iter().for_each(|y| kernel(&job, y));
    // SAFETY: each row kernel call writes row y of every channel below cout, all wo columns
    // (column blocks up to wop, the last one cut to wo), and every y in 0..ho ran.
    unsafe { out.set_len(cout * ho * wo) };
    (out, ho, wo)
}

/// Writes `v` into the first values of `dst` (as many as both have).
#[inline]
fn put(dst: &mut [std::mem::MaybeUninit<f32>], v: impl Iterator<Item = f32>) {
    for (d, x) in dst.iter_mut().zip(v) {
        d.write(x);
    }
}

#[inline]
fn zero(dst: &mut [std::mem::MaybeUninit<f32>]) {
    for d in dst {
        d.write(0.0);
    }
}


/// [`conv3x3_direct_impl`] for a bias of `cout` values: `(output, ho, wo)`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn conv3x3_direct(x: &[f32], cin: usize, h: usize, w: usize, wr: &[f32], bias: &[f32], s: usize, relu: bool) -> (Vec<f32>, usize, usize) {
    let cout = bias.len();
    let coutp = cout.div_ceil(CO_BLK) * CO_BLK;
    conv3x3_direct_impl(x, cin, h, w, wr, bias, cout, coutp, s, relu)
}

/// `(c_out, c_in, 3, 3)` kernel to the direct convolution's `[tap][co]` layout.
pub(crate) fn direct_layout(w: &[f32], cout: usize, cin: usize) -> Vec<f32> {
    let coutp = cout.div_ceil(CO_BLK) * CO_BLK;
    let mut wr = vec![0f32; cin * 9 * coutp];
    for co in 0..cout {
        for t in 0..cin * 9 {
            wr[t * coutp + co] = w[co * cin * 9 + t];
        }
    }
    wr
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::conv;
    use candle_core::{Device, Tensor};

    fn check(cin: usize, cout: usize, h: usize, w: usize, s: usize) {
        let dev = Device::Cpu;
        let x = Tensor::randn(0f32, 1.0, (1, cin, h, w), &dev).unwrap();
        let k = Tensor::randn(0f32, 1.0, (cout, cin, 3, 3), &dev).unwrap();
        let b = Tensor::randn(0f32, 1.0, (cout,), &dev).unwrap();
        let want = x.conv2d(&k, 1, s, 1, 1).unwrap().broadcast_add(&b.reshape((1, cout, 1, 1)).unwrap()).unwrap();
        let want = want.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let wr = direct_layout(&k.flatten_all().unwrap().to_vec1::<f32>().unwrap(), cout, cin);
        let xs = x.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let bs = b.to_vec1::<f32>().unwrap();
        let (got, _, _) = conv3x3_direct(&xs, cin, h, w, &wr, &bs, s, false);
        let d = want.iter().zip(&got).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
        assert!(d < 1e-3, "cin {cin} cout {cout} {h}x{w} stride {s}: {d}");
        // im2col + GEMM path (crate::conv, bias in the epilogue)
        let ones = vec![1f32; cout];
        let ep = conv::Epilogue { bn: Some((&ones, &bs)), residual: None, act: conv::Act::None };
        let got2 = conv::conv2d_fused(&x, &k, 1, s, &ep).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let d2 = want.iter().zip(&got2).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
        assert!(d2 < 1e-3, "im2col: {d2}");
    }

    #[test]
    fn direct_and_im2col_convolutions_match_candle() {
        for &(cin, cout, h, w, s) in &[(1, 4, 16, 24, 1), (4, 8, 16, 24, 2), (3, 5, 7, 13, 1), (3, 5, 7, 13, 2), (24, 64, 10, 20, 2), (8, 8, 9, 9, 1)] {
            check(cin, cout, h, w, s);
        }
    }
}

