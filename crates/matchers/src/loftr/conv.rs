//! Low-level kernels shared by the LoFTR parts: 2-D convolution and the FPN's
//! `F.interpolate(scale_factor=2, mode="bilinear", align_corners=True)` followed by a crop to the
//! skip connection's size (kornia's `ResNetFPN_8_2.forward`).

use candle_core::{Result, Tensor};

/// What follows the convolution, fused into its output pass (same arithmetic order as
/// PyTorch's separate ops): `y * scale + shift` (eval BatchNorm), `+ residual`, activation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Act {
    None,
    Relu,
    Leaky(f32),
}

pub struct Epilogue<'a> {
    pub bn: Option<(&'a [f32], &'a [f32])>,
    pub residual: Option<&'a Tensor>,
    pub act: Act,
}

impl Epilogue<'_> {
    pub const NONE: Epilogue<'static> = Epilogue { bn: None, residual: None, act: Act::None };
}

fn with_slice<R>(t: &Tensor, f: impl FnOnce(&[f32]) -> Result<R>) -> Result<R> {
    let t = if t.is_contiguous() { t.clone() } else { t.contiguous()? };
    let (g, l) = t.storage_and_layout();
    match &*g {
        candle_core::Storage::Cpu(c) => {
            let v = c.as_slice::<f32>()?;
            f(&v[l.start_offset()..l.start_offset() + l.shape().elem_count()])
        }
        _ => candle_core::bail!("loftr conv: CPU tensors only"),
    }
}

/// [`with_slice`] for the optional fused residual, which must hold `len`
/// values (the convolution's output size).
fn with_opt_slice<R>(t: Option<&Tensor>, len: usize, f: impl FnOnce(Option<&[f32]>) -> Result<R>) -> Result<R> {
    match t {
        Some(t) => with_slice(t, |s| {
            if s.len() != len {
                candle_core::bail!("loftr conv: residual has {} values, the output {len}", s.len());
            }
            f(Some(s))
        }),
        None => f(None),
    }
}

#[derive(Clone, Copy)]
struct SendPtr(*mut f32);
unsafe impl Send for SendPtr {}
unsafe impl Sync for SendPtr {}

/// Bias-free 2-D convolution, square kernel, zero padding, with a fused epilogue.
/// Strips of output rows run in parallel (rayon); each does im2col into a small buffer (or
/// reads the input directly for 1x1 stride-1 convs) and one single-threaded GEMM
/// `weight (Cout, Cin k k) @ columns (Cin k k, pixels)` straight into the output.
pub fn conv2d_fused(x: &Tensor, w: &Tensor, padding: usize, stride: usize, ep: &Epilogue) -> Result<Tensor> {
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
    let kk = cin * k * k;
    let direct = k == 1 && stride == 1 && padding == 0;
    // ~2 MB of columns per strip
    let budget: usize = std::env::var("LOFTR_COLBUF").ok().and_then(|v| v.parse().ok()).unwrap_or(512usize << 10);
    let rows_per = (budget / (kk * ow).max(1)).clamp(1, oh);
    let nstrips = oh.div_ceil(rows_per);
    let mut out = vec![0f32; b * cout * oh * ow];
    let wv = w.contiguous()?.flatten_all()?.to_vec1::<f32>()?;
    with_slice(x, |xv| with_opt_slice(ep.residual, b * cout * oh * ow, |res| {
        let op = SendPtr(out.as_mut_ptr());
        (0..b * nstrips).into_par_iter().for_each_init(
            || vec![0f32; if direct { 0 } else { kk * rows_per * ow }],
            |col, job| {
                let op = op;
                let (bi, si) = (job / nstrips, job % nstrips);
                let r0 = si * rows_per;
                let r1 = (r0 + rows_per).min(oh);
                let n = (r1 - r0) * ow;
                let xb = &xv[bi * cin * h * wd..(bi + 1) * cin * h * wd];
                let (rhs, rhs_rs) = if direct {
                    (xb[r0 * wd..].as_ptr(), (h * wd) as isize)
                } else {
                    im2col(xb, cin, h, wd, k, stride, padding, r0, r1, ow, &mut col[..kk * n]);
                    (col.as_ptr(), n as isize)
                };
                let plane = (oh * ow) as isize;
                let dst = unsafe { op.0.add(bi * cout * oh * ow + r0 * ow) };
                unsafe {
                    gemm::gemm(
                        cout,
                        n,
                        kk,
                        dst,
                        1,
                        plane,
                        false,
                        wv.as_ptr(),
                        1,
                        kk as isize,
                        rhs,
                        1,
                        rhs_rs,
                        0.0,
                        1.0,
                        false,
                        false,
                        false,
                        gemm::Parallelism::None,
                    );
                }
                // epilogue on this strip
                for co in 0..cout {
                    let off = (bi * cout + co) * oh * ow + r0 * ow;
                    let seg = unsafe { std::slice::from_raw_parts_mut(op.0.add(off), n) };
                    if let Some((sc, sh)) = ep.bn {
                        let (a, c) = (sc[co], sh[co]);
                        seg.iter_mut().for_each(|v| *v = *v * a + c);
                    }
                    if let Some(r) = res {
                        seg.iter_mut().zip(&r[off..off + n]).for_each(|(v, q)| *v = q + *v);
                    }
                    match ep.act {
                        Act::None => {}
                        Act::Relu => seg.iter_mut().for_each(|v| *v = v.max(0.0)),
                        Act::Leaky(s) => seg.iter_mut().for_each(|v| {
                            if *v < 0.0 {
                                *v *= s
                            }
                        }),
                    }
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
    }
}

/// Bias-free 2-D convolution, square kernel, zero padding.
pub fn conv2d(x: &Tensor, w: &Tensor, padding: usize, stride: usize) -> Result<Tensor> {
    conv2d_fused(x, w, padding, stride, &Epilogue::NONE)
}

#[allow(clippy::too_many_arguments)]
fn im2col(
    x: &[f32],
    cin: usize,
    h: usize,
    w: usize,
    k: usize,
    stride: usize,
    pad: usize,
    r0: usize,
    r1: usize,
    ow: usize,
    col: &mut [f32],
) {
    let n = (r1 - r0) * ow;
    for ci in 0..cin {
        let plane = &x[ci * h * w..(ci + 1) * h * w];
        for ky in 0..k {
            for kx in 0..k {
                let row = &mut col[((ci * k + ky) * k + kx) * n..((ci * k + ky) * k + kx + 1) * n];
                for (ri, oy) in (r0..r1).enumerate() {
                    let dst = &mut row[ri * ow..(ri + 1) * ow];
                    let iy = (oy * stride + ky) as isize - pad as isize;
                    if iy < 0 || iy >= h as isize {
                        dst.iter_mut().for_each(|v| *v = 0.0);
                        continue;
                    }
                    let src = &plane[iy as usize * w..(iy as usize + 1) * w];
                    if stride == 1 {
                        // ix = ox + kx - pad
                        let lo = pad.saturating_sub(kx).min(ow);
                        let hi = (w + pad).saturating_sub(kx).min(ow).max(lo);
                        dst[..lo].iter_mut().for_each(|v| *v = 0.0);
                        dst[lo..hi].copy_from_slice(&src[lo + kx - pad..hi + kx - pad]);
                        dst[hi..].iter_mut().for_each(|v| *v = 0.0);
                    } else {
                        for (ox, d) in dst.iter_mut().enumerate() {
                            let ix = (ox * stride + kx) as isize - pad as isize;
                            *d = if ix < 0 || ix >= w as isize { 0.0 } else { src[ix as usize] };
                        }
                    }
                }
            }
        }
    }
}

/// Source index and weights of PyTorch's bilinear upsampling with `align_corners=True`
/// (`area_pixel_compute_scale` / `compute_indices_weights_linear`, computed in f32).
fn lin_weights(in_size: usize, out_full: usize, dst: usize) -> (usize, usize, f32, f32) {
    let scale = if out_full > 1 { (in_size as f32 - 1.0) / (out_full as f32 - 1.0) } else { 0.0 };
    let real = scale * dst as f32;
    let i0 = (real.floor() as usize).min(in_size - 1);
    let i1 = if i0 < in_size - 1 { i0 + 1 } else { i0 };
    let l1 = (real - i0 as f32).clamp(0.0, 1.0);
    (i0, i1, 1.0 - l1, l1)
}

/// 2x bilinear upsampling (align_corners) of `x` `(B, C, h, w)` to `(2h, 2w)`, then cropped to
/// `(out_h, out_w)`. Only output rows `rows` and columns `cols` (global indices of the full
/// upsampled map) are produced, from `x` that holds input rows/cols starting at `in_off`
/// of a map of full size `in_full`: this lets a crop of the FPN be computed with the same
/// arithmetic as the whole map.
pub fn upsample2x_region(
    x: &Tensor,
    in_off: (usize, usize),
    in_full: (usize, usize),
    rows: std::ops::Range<usize>,
    cols: std::ops::Range<usize>,
) -> Result<Tensor> {
    let (b, c, h, w) = x.dims4()?;
    let data = x.flatten_all()?.to_vec1::<f32>()?;
    let (hf, wf) = in_full;
    let ry: Vec<_> = rows.clone().map(|r| lin_weights(hf, 2 * hf, r)).collect();
    let rx: Vec<_> = cols.clone().map(|q| lin_weights(wf, 2 * wf, q)).collect();
    let (oh, ow) = (ry.len(), rx.len());
    let mut out = vec![0f32; b * c * oh * ow];
    for p in 0..b * c {
        let src = &data[p * h * w..(p + 1) * h * w];
        let dst = &mut out[p * oh * ow..(p + 1) * oh * ow];
        for (oy, &(y0, y1, hy0, hy1)) in ry.iter().enumerate() {
            let (y0, y1) = (y0 - in_off.0, y1 - in_off.0);
            let r0 = &src[y0 * w..(y0 + 1) * w];
            let r1 = &src[y1 * w..(y1 + 1) * w];
            let drow = &mut dst[oy * ow..(oy + 1) * ow];
            for (ox, &(x0, x1, wx0, wx1)) in rx.iter().enumerate() {
                let (x0, x1) = (x0 - in_off.1, x1 - in_off.1);
                drow[ox] = hy0 * (wx0 * r0[x0] + wx1 * r0[x1]) + hy1 * (wx0 * r1[x0] + wx1 * r1[x1]);
            }
        }
    }
    Tensor::from_vec(out, (b, c, oh, ow), x.device())
}

/// Whole-map version: `(B, C, h, w)` -> `(B, C, out_h, out_w)`, `out_h <= 2h`, `out_w <= 2w`.
pub fn upsample2x_align_corners(x: &Tensor, out_h: usize, out_w: usize) -> Result<Tensor> {
    let (_, _, h, w) = x.dims4()?;
    upsample2x_region(x, (0, 0), (h, w), 0..out_h, 0..out_w)
}

/// Input rows needed to produce output rows `r` of [`upsample2x_region`].
pub fn upsample_src_range(in_size: usize, r: &std::ops::Range<usize>) -> std::ops::Range<usize> {
    let a = lin_weights(in_size, 2 * in_size, r.start).0;
    let b = lin_weights(in_size, 2 * in_size, r.end - 1).1;
    a..b + 1
}

/// Winograd F(2x2, 3x3) weights `U = G g G^T`, laid out `(16, Cout, Cin)`.
pub fn winograd_weights(w: &Tensor) -> Result<Vec<f32>> {
    let (cout, cin, kh, kw) = w.dims4()?;
    if kh != 3 || kw != 3 {
        candle_core::bail!("winograd: 3x3 kernels only");
    }
    let g = w.contiguous()?.flatten_all()?.to_vec1::<f32>()?;
    let gm = [[1.0f32, 0.0, 0.0], [0.5, 0.5, 0.5], [0.5, -0.5, 0.5], [0.0, 0.0, 1.0]];
    let mut u = vec![0f32; 16 * cout * cin];
    for co in 0..cout {
        for ci in 0..cin {
            let k = &g[(co * cin + ci) * 9..(co * cin + ci + 1) * 9];
            // t = G k (4x3), U = t G^T (4x4)
            let mut t = [[0f32; 3]; 4];
            for i in 0..4 {
                for j in 0..3 {
                    t[i][j] = gm[i][0] * k[j] + gm[i][1] * k[3 + j] + gm[i][2] * k[6 + j];
                }
            }
            for i in 0..4 {
                for j in 0..4 {
                    let v = t[i][0] * gm[j][0] + t[i][1] * gm[j][1] + t[i][2] * gm[j][2];
                    u[((i * 4 + j) * cout + co) * cin + ci] = v;
                }
            }
        }
    }
    Ok(u)
}

/// 3x3 stride-1 convolution by Winograd F(2x2, 3x3) (2.25x fewer multiplications than the
/// direct GEMM; the transforms only use 0, +-1, +-0.5, so the values stay within ~1e-6 of it),
/// with the same fused epilogue as [`conv2d_fused`]. `u` from [`winograd_weights`].
pub fn conv3x3_winograd(x: &Tensor, u: &[f32], cout: usize, padding: usize, ep: &Epilogue) -> Result<Tensor> {
    use rayon::prelude::*;
    let (b, cin, h, wd) = x.dims4()?;
    if u.len() != 16 * cout * cin || h + 2 * padding < 3 || wd + 2 * padding < 3 {
        candle_core::bail!("winograd: bad shapes");
    }
    let oh = h + 2 * padding - 2;
    let ow = wd + 2 * padding - 2;
    let (nty, ntx) = (oh.div_ceil(2), ow.div_ceil(2));
    // tiles per job (one tile row is split into chunks)
    let chunk: usize = std::env::var("LOFTR_WG_CHUNK").ok().and_then(|v| v.parse().ok()).unwrap_or(96);
    let nch = ntx.div_ceil(chunk);
    let mut out = vec![0f32; b * cout * oh * ow];
    with_slice(x, |xv| with_opt_slice(ep.residual, b * cout * oh * ow, |res| {
        let op = SendPtr(out.as_mut_ptr());
        (0..b * nty * nch).into_par_iter().for_each_init(
            || (vec![0f32; 16 * cin * chunk], vec![0f32; 16 * cout * chunk]),
            |(vbuf, mbuf), job| {
                let op = op;
                let bi = job / (nty * nch);
                let ty = (job / nch) % nty;
                let cx = job % nch;
                let t0 = cx * chunk;
                let nt = (ntx - t0).min(chunk);
                let xb = &xv[bi * cin * h * wd..(bi + 1) * cin * h * wd];
                // input transform V = B^T d B for every channel and tile
                let iy0 = (2 * ty) as isize - padding as isize;
                for ci in 0..cin {
                    let plane = &xb[ci * h * wd..(ci + 1) * h * wd];
                    for t in 0..nt {
                        let ix0 = (2 * (t0 + t)) as isize - padding as isize;
                        let mut d = [[0f32; 4]; 4];
                        for (r, dr) in d.iter_mut().enumerate() {
                            let iy = iy0 + r as isize;
                            if iy < 0 || iy >= h as isize {
                                continue;
                            }
                            let row = &plane[iy as usize * wd..(iy as usize + 1) * wd];
                            for (c, dv) in dr.iter_mut().enumerate() {
                                let ix = ix0 + c as isize;
                                if ix >= 0 && ix < wd as isize {
                                    *dv = row[ix as usize];
                                }
                            }
                        }
                        // B^T d
                        let mut e = [[0f32; 4]; 4];
                        for c in 0..4 {
                            e[0][c] = d[0][c] - d[2][c];
                            e[1][c] = d[1][c] + d[2][c];
                            e[2][c] = d[2][c] - d[1][c];
                            e[3][c] = d[1][c] - d[3][c];
                        }
                        // (B^T d) B
                        for r in 0..4 {
                            let v = [e[r][0] - e[r][2], e[r][1] + e[r][2], e[r][2] - e[r][1], e[r][1] - e[r][3]];
                            for c in 0..4 {
                                vbuf[((r * 4 + c) * cin + ci) * nt + t] = v[c];
                            }
                        }
                    }
                }
                // 16 GEMMs: M[p] (Cout, nt) = U[p] (Cout, Cin) @ V[p] (Cin, nt)
                for p in 0..16 {
                    unsafe {
                        gemm::gemm(
                            cout,
                            nt,
                            cin,
                            mbuf.as_mut_ptr().add(p * cout * nt),
                            1,
                            nt as isize,
                            false,
                            u.as_ptr().add(p * cout * cin),
                            1,
                            cin as isize,
                            vbuf.as_ptr().add(p * cin * nt),
                            1,
                            nt as isize,
                            0.0,
                            1.0,
                            false,
                            false,
                            false,
                            gemm::Parallelism::None,
                        );
                    }
                }
                // output transform Y = A^T M A, epilogue, store
                let plane_sz = oh * ow;
                for co in 0..cout {
                    let (sc, sh) = match ep.bn {
                        Some((a, c)) => (a[co], c[co]),
                        None => (1.0, 0.0),
                    };
                    let base = (bi * cout + co) * plane_sz;
                    for t in 0..nt {
                        let mut m = [[0f32; 4]; 4];
                        for r in 0..4 {
                            for c in 0..4 {
                                m[r][c] = mbuf[((r * 4 + c) * cout + co) * nt + t];
                            }
                        }
                        // A^T m: rows (m0 + m1 + m2, m1 - m2 - m3)
                        let mut a = [[0f32; 4]; 2];
                        for c in 0..4 {
                            a[0][c] = m[0][c] + m[1][c] + m[2][c];
                            a[1][c] = m[1][c] - m[2][c] - m[3][c];
                        }
                        let oy0 = 2 * ty;
                        let ox0 = 2 * (t0 + t);
                        for (r, ar) in a.iter().enumerate() {
                            let oy = oy0 + r;
                            if oy >= oh {
                                continue;
                            }
                            let y2 = [ar[0] + ar[1] + ar[2], ar[1] - ar[2] - ar[3]];
                            for (c, &yv) in y2.iter().enumerate() {
                                let ox = ox0 + c;
                                if ox >= ow {
                                    continue;
                                }
                                let idx = base + oy * ow + ox;
                                let mut v = if ep.bn.is_some() { yv * sc + sh } else { yv };
                                if let Some(rr) = res {
                                    v += rr[idx];
                                }
                                v = match ep.act {
                                    Act::None => v,
                                    Act::Relu => v.max(0.0),
                                    Act::Leaky(s) => {
                                        if v < 0.0 {
                                            v * s
                                        } else {
                                            v
                                        }
                                    }
                                };
                                unsafe { *op.0.add(idx) = v };
                            }
                        }
                    }
                }
            },
        );
        Ok(())
    }))?;
    Tensor::from_vec(out, (b, cout, oh, ow), x.device())
}
