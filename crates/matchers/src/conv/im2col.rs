//! im2col + GEMM convolutions (any square kernel and stride) with the fused epilogue, and
//! candle's own ops for other devices.

use candle_core::{Result, Tensor};

use super::epilogue::{epilogue, Act, Epilogue};
use super::gemm::{at_least_two, gemm_rowmajor};
use super::host::{with_opt_slice, with_slice, SendPtr};
use super::Spans;

/// Bias-free 2-D convolution, square kernel, zero padding, with a fused epilogue.
/// Strips of output rows run in parallel (rayon); each does im2col into a small buffer (or
/// reads the input directly for 1x1 stride-1 convs) and one single-threaded GEMM
/// `weight (Cout, Cin k k) @ columns (Cin k k, pixels)` straight into the output.
pub fn conv2d_fused(x: &Tensor, w: &Tensor, padding: usize, stride: usize, ep: &Epilogue) -> Result<Tensor> {
    conv2d_fused_spans(x, w, padding, stride, ep, None)
}

/// [`conv2d_fused`] computing only the output pixels of `spans` (one strip per output row;
/// the other outputs stay 0). Each computed output reads its own window only, so it is
/// exact wherever the input is exact over `spans.dilate(k, stride, padding, ..)`.
pub fn conv2d_fused_spans(
    x: &Tensor,
    w: &Tensor,
    padding: usize,
    stride: usize,
    ep: &Epilogue,
    spans: Option<&Spans>,
) -> Result<Tensor> {
    use rayon::prelude::*;
    if !x.device().is_cpu() {
        return conv2d_candle(x, w, padding, stride, ep);
    }
    let (b, cin, h, wd) = x.dims4()?;
    let (cout, cin_k, kh, kw) = w.dims4()?;
    if cin != cin_k || kh != kw {
        candle_core::bail!("conv2d: input {:?} kernel {:?}", x.dims(), w.dims());
    }
    let k = kh;
    if h + 2 * padding < k || wd + 2 * padding < k {
        candle_core::bail!("conv2d: input {h}x{wd} smaller than kernel {k}");
    }
    let oh = (h + 2 * padding - k) / stride + 1;
    let ow = (wd + 2 * padding - k) / stride + 1;
    if let Some(s) = spans {
        if s.0.len() != oh {
            candle_core::bail!("conv2d: {} spans for {oh} output rows", s.0.len());
        }
    }
    let kk = cin * k * k;
    let direct = k == 1 && stride == 1 && padding == 0;
    let budget = crate::knobs::get().conv_colbuf;
    let rows_per = if spans.is_some() { 1 } else { (budget / (kk * ow).max(1)).clamp(1, oh) };
    // strips: (batch, first row, last row + 1, first column, last column + 1)
    let strips: Vec<(usize, usize, usize, usize, usize)> = (0..b)
        .flat_map(|bi| {
            (0..oh.div_ceil(rows_per)).filter_map(move |si| {
                let r0 = si * rows_per;
                let (c0, c1) = match spans {
                    Some(s) => (s.0[r0].0, s.0[r0].1.min(ow)),
                    None => (0, ow),
                };
                (c0 < c1).then(|| {
                    let (c0, c1) = at_least_two(c0, c1, ow);
                    (bi, r0, (r0 + rows_per).min(oh), c0, c1)
                })
            })
        })
        .collect();
    let mut out = vec![0f32; b * cout * oh * ow];
    let wv = w.contiguous()?.flatten_all()?.to_vec1::<f32>()?;
    with_slice(x, |xv| with_opt_slice(ep.residual, b * cout * oh * ow, |res| {
        let op = SendPtr(out.as_mut_ptr());
        strips.par_iter().for_each_init(
            || vec![0f32; if direct { 0 } else { kk * rows_per * ow }],
            |col, &(bi, r0, r1, c0, c1)| {
                let n = (r1 - r0) * (c1 - c0);
                let xb = &xv[bi * cin * h * wd..(bi + 1) * cin * h * wd];
                let (rhs, rhs_rs) = if direct {
                    (xb[r0 * wd + c0..].as_ptr(), (h * wd) as isize)
                } else {
                    im2col(xb, cin, h, wd, k, stride, padding, r0..r1, c0..c1, &mut col[..kk * n]);
                    (col.as_ptr(), n as isize)
                };
                let plane = (oh * ow) as isize;
                // n is either whole rows (c0..c1 = 0..ow) or part of one row: contiguous in `out`
                // SAFETY: the offset is that of output (bi, channel 0, r0, c0), inside `out`.
                let dst = unsafe { op.get().add(bi * cout * oh * ow + r0 * ow + c0) };
                // SAFETY: dst: cout rows (channels, stride one plane) of n outputs, all inside
                // `out` and written by this strip only (strips are disjoint); weights (cout, kk)
                // row-major; rhs kk rows of n: the columns buffer, or for direct 1x1 convs the
                // input planes (stride h * wd) from (r0, c0), n <= h * wd - (r0 * wd + c0).
                unsafe { gemm_rowmajor(cout, n, kk, dst, plane as usize, wv.as_ptr(), kk, rhs, rhs_rs as usize) };
                for co in 0..cout {
                    let off = (bi * cout + co) * oh * ow + r0 * ow + c0;
                    // SAFETY: this strip's n outputs of channel co, inside `out`; no other strip
                    // writes them and the GEMM above is done with them.
                    let seg = unsafe { std::slice::from_raw_parts_mut(op.get().add(off), n) };
                    epilogue(seg, ep.bn.map(|(a, c)| (a[co], c[co])), res.map(|r| &r[off..off + n]), ep.act);
                }
            },
        );
        Ok(())
    }))?;
    Tensor::from_vec(out, (b, cout, oh, ow), x.device())
}

/// The same with candle's own ops (used on non-CPU devices, e.g. CUDA).
pub fn conv2d_candle(x: &Tensor, w: &Tensor, padding: usize, stride: usize, ep: &Epilogue) -> Result<Tensor> {
    let mut y = x.conv2d(w, padding, stride, 1, 1)?;
    if let Some((sc, sh)) = ep.bn {
        let c = sc.len();
        let sc = Tensor::from_slice(sc, (1, c, 1, 1), x.device())?;
        let sh = Tensor::from_slice(sh, (1, c, 1, 1), x.device())?;
        y = y.broadcast_mul(&sc)?.broadcast_add(&sh)?;
    }
    if let Some(r) = ep.residual {
        y = (r + y)?;
    }
    match ep.act {
        Act::None => Ok(y),
        Act::Relu => y.relu(),
        Act::Leaky(s) => candle_nn::ops::leaky_relu(&y, s as f64),
        Act::Selu => {
            let a = f64::from(super::epilogue::SELU_ALPHA * super::epilogue::SELU_SCALE);
            let pos = (y.relu()? * f64::from(super::epilogue::SELU_SCALE))?;
            let neg = ((y.minimum(0.0)?.exp()? - 1.0)? * a)?;
            pos + neg
        }
    }
}

/// Bias-free 2-D convolution, square kernel, zero padding.
pub fn conv2d(x: &Tensor, w: &Tensor, padding: usize, stride: usize) -> Result<Tensor> {
    conv2d_fused(x, w, padding, stride, &Epilogue::NONE)
}

/// Columns of output rows `rows`, output columns `cols` (`(Cin k k, rows x cols)`, row-major).
#[allow(clippy::too_many_arguments)]
fn im2col(
    x: &[f32],
    cin: usize,
    h: usize,
    w: usize,
    k: usize,
    stride: usize,
    pad: usize,
    rows: std::ops::Range<usize>,
    cols: std::ops::Range<usize>,
    col: &mut [f32],
) {
    let nc = cols.len();
    let n = rows.len() * nc;
    for ci in 0..cin {
        let plane = &x[ci * h * w..(ci + 1) * h * w];
        for ky in 0..k {
            for kx in 0..k {
                let row = &mut col[((ci * k + ky) * k + kx) * n..((ci * k + ky) * k + kx + 1) * n];
                for (ri, oy) in rows.clone().enumerate() {
                    let dst = &mut row[ri * nc..(ri + 1) * nc];
                    let iy = (oy * stride + ky) as isize - pad as isize;
                    if iy < 0 || iy >= h as isize {
                        dst.iter_mut().for_each(|v| *v = 0.0);
                        continue;
                    }
                    let src = &plane[iy as usize * w..(iy as usize + 1) * w];
                    if stride == 1 {
                        // ix = ox + kx - pad, valid for ox in [pad - kx, w + pad - kx)
                        let lo = pad.saturating_sub(kx).clamp(cols.start, cols.end);
                        let hi = (w + pad).saturating_sub(kx).clamp(lo, cols.end);
                        let (a, b) = (lo - cols.start, hi - cols.start);
                        dst[..a].iter_mut().for_each(|v| *v = 0.0);
                        dst[a..b].copy_from_slice(&src[lo + kx - pad..hi + kx - pad]);
                        dst[b..].iter_mut().for_each(|v| *v = 0.0);
                    } else {
                        for (d, ox) in dst.iter_mut().zip(cols.clone()) {
                            let ix = (ox * stride + kx) as isize - pad as isize;
                            *d = if ix < 0 || ix >= w as isize { 0.0 } else { src[ix as usize] };
                        }
                    }
                }
            }
        }
    }
}
