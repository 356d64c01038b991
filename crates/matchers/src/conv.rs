//! CPU convolution kernels shared by the matchers: im2col + GEMM with BatchNorm (or bias),
//! residual and activation fused into the output pass, Winograd F(2x2, 3x3) for 3x3
//! stride-1 layers, span-restricted variants that compute only some outputs ([`Spans`]),
//! and the FPN's `F.interpolate(scale_factor=2, mode="bilinear", align_corners=True)`
//! followed by a crop (kornia's `ResNetFPN_8_2.forward`). Hand-written because candle 0.11's
//! CPU conv2d reached ~50 GFLOP/s here against ~220 for these (BENCHMARKS.md, "LoFTR").
//!
//! Tuning knobs for measurements (environment): `MVASSOC_CONV_COLBUF` (f32 values of im2col
//! columns per strip, default 524288 = 2 MiB) and `MVASSOC_WINOGRAD_TILES` (tiles per Winograd job,
//! default 192); `cargo bench -p mvassoc-matchers --bench loftr_layers` shows their effect.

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

pub(crate) fn with_slice<R>(t: &Tensor, f: impl FnOnce(&[f32]) -> Result<R>) -> Result<R> {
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

/// The widest SIMD level of this CPU (2: AVX-512F, 1: AVX2 + FMA, 0: baseline), detected once.
pub(crate) fn simd_level() -> u8 {
    static LEVEL: std::sync::OnceLock<u8> = std::sync::OnceLock::new();
    *LEVEL.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        {
            let (avx2, fma) = (std::is_x86_feature_detected!("avx2"), std::is_x86_feature_detected!("fma"));
            if std::is_x86_feature_detected!("avx512f") && avx2 && fma {
                return 2;
            }
            if avx2 && fma {
                return 1;
            }
        }
        0
    })
}

/// Calls `f(args)` (an `#[inline(always)]` kernel body) compiled for the CPU's widest SIMD
/// level: the build targets baseline x86-64 (SSE2), so the element-wise loops of the
/// transforms and epilogues only use wide vectors inside these `target_feature` wrappers.
/// No fast-math: every level gives the same bits.
macro_rules! simd_dispatch {
    ($f:ident($($a:expr),* $(,)?)) => {{
        #[cfg(target_arch = "x86_64")]
        {
            #[target_feature(enable = "avx512f,avx2,fma")]
            unsafe fn wide<F: FnOnce()>(g: F) {
                g()
            }
            #[target_feature(enable = "avx2,fma")]
            unsafe fn mid<F: FnOnce()>(g: F) {
                g()
            }
            match $crate::conv::simd_level() {
                2 => unsafe { wide(|| $f($($a),*)) },
                1 => unsafe { mid(|| $f($($a),*)) },
                _ => $f($($a),*),
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            $f($($a),*)
        }
    }};
}
pub(crate) use simd_dispatch;

#[derive(Clone, Copy)]
struct SendPtr(*mut f32);
unsafe impl Send for SendPtr {}
unsafe impl Sync for SendPtr {}

/// `dst (m, n) = lhs (m, k) @ rhs (k, n)`, row-major with the given row strides, single
/// threaded. The `gemm` crate picks its depth blocking from the matrix sizes (whole `k` up
/// to 512 when `m` and `n` are small, a cache-derived block otherwise) and a different
/// summation for `n == 1`; calling it on depth blocks of at most 512 (each one then summed
/// whole) makes every output's rounding independent of how many columns are computed at once,
/// so a span-restricted layer rounds exactly like the whole map (callers keep `n >= 2`).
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
fn balanced_chunks(lo: usize, hi: usize, chunk: usize) -> impl Iterator<Item = (usize, usize)> {
    let n = hi.saturating_sub(lo);
    let parts = n.div_ceil(chunk.max(2)).max(1);
    let per = n.div_ceil(parts);
    (0..parts).map(move |i| (lo + i * per, (lo + (i + 1) * per).min(hi))).filter(|(a, b)| a < b)
}

/// Widens `lo..hi` to at least two items within `0..n` (see [`gemm_rowmajor`]).
fn at_least_two(lo: usize, hi: usize, n: usize) -> (usize, usize) {
    if hi - lo == 1 && n >= 2 {
        let a = lo.min(n - 2);
        (a, a + 2)
    } else {
        (lo, hi)
    }
}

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
    // ~2 MiB of columns per strip (512 Ki floats)
    let budget: usize = std::env::var("MVASSOC_CONV_COLBUF").ok().and_then(|v| v.parse().ok()).unwrap_or(512usize << 10);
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
                // capture the whole `SendPtr`, not its raw-pointer field (closure captures are
                // per field since edition 2021, and `*mut f32` is not `Sync`)
                #[allow(clippy::redundant_locals)]
                let op = op;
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
                let dst = unsafe { op.0.add(bi * cout * oh * ow + r0 * ow + c0) };
                unsafe { gemm_rowmajor(cout, n, kk, dst, plane as usize, wv.as_ptr(), kk, rhs, rhs_rs as usize) };
                for co in 0..cout {
                    let off = (bi * cout + co) * oh * ow + r0 * ow + c0;
                    let seg = unsafe { std::slice::from_raw_parts_mut(op.0.add(off), n) };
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

/// Output columns `lo..hi` of each output row that a layer must compute; rows with
/// `lo >= hi` are skipped. Everything else in the output is left at zero. Used to compute the
/// backbone only where the masked coarse tokens' receptive fields reach ([`Spans::dilate`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Spans(pub Vec<(usize, usize)>);

impl Spans {
    pub fn full(h: usize, w: usize) -> Self {
        Spans(vec![(0, w); h])
    }
    /// Number of pixels covered.
    pub fn area(&self) -> usize {
        self.0.iter().map(|&(a, b)| b.saturating_sub(a)).sum()
    }
    /// The spans over the union of 2x2 Winograd output tiles touching `self` (a tile is
    /// computed whole, so all its outputs must be exact for its neighbours' sake).
    pub fn tile_aligned(&self, w: usize) -> Self {
        let mut v = self.0.clone();
        for ty in 0..v.len().div_ceil(2) {
            let a = v[2 * ty];
            let b = v.get(2 * ty + 1).copied().unwrap_or((0, 0));
            let mut lo = usize::MAX;
            let mut hi = 0;
            for (l, h) in [a, b] {
                if l < h {
                    lo = lo.min(l);
                    hi = hi.max(h);
                }
            }
            let s = if lo < hi { (lo & !1, ((hi + 1) & !1).min(w)) } else { (0, 0) };
            v[2 * ty] = s;
            if 2 * ty + 1 < v.len() {
                v[2 * ty + 1] = s;
            }
        }
        Spans(v)
    }
    /// The input spans a `k x k`, `stride`, `pad` convolution reads to produce `self` on an
    /// input of `h x w` (every pixel of every needed output's window).
    pub fn dilate(&self, k: usize, stride: usize, pad: usize, h: usize, w: usize) -> Self {
        let mut v = vec![(usize::MAX, 0usize); h];
        for (oy, &(lo, hi)) in self.0.iter().enumerate() {
            if lo >= hi {
                continue;
            }
            let x0 = (lo * stride).saturating_sub(pad);
            let x1 = ((hi - 1) * stride + k).saturating_sub(pad).min(w);
            for ky in 0..k {
                let iy = (oy * stride + ky) as isize - pad as isize;
                if iy < 0 || iy >= h as isize {
                    continue;
                }
                let e = &mut v[iy as usize];
                e.0 = e.0.min(x0);
                e.1 = e.1.max(x1);
            }
        }
        Spans(v.into_iter().map(|(a, b)| if a < b { (a, b) } else { (0, 0) }).collect())
    }
    /// Union with `other` (same height), row by row (hull of both spans).
    pub fn union(&self, other: &Spans) -> Self {
        Spans(
            self.0
                .iter()
                .zip(&other.0)
                .map(|(&(a, b), &(c, d))| match (a < b, c < d) {
                    (true, true) => (a.min(c), b.max(d)),
                    (true, false) => (a, b),
                    (false, true) => (c, d),
                    _ => (0, 0),
                })
                .collect(),
        )
    }
}

/// One channel's Winograd input transform `V = B^T d B` for `nt` tiles of one tile row,
/// vectorised across tiles: each of the 4 input rows is split into its even and odd columns,
/// so that the 4 values of tile `t` are `E[t], O[t], E[t+1], O[t+1]` (contiguous loads).
/// Writes `vbuf[(p * cin + ci) * nt + t]` for the 16 positions `p`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn wg_input(
    plane: &[f32],
    h: usize,
    wd: usize,
    iy0: isize,
    ix0: isize,
    nt: usize,
    eo: &mut [f32],
    vbuf: &mut [f32],
    ci: usize,
    cin: usize,
) {
    let n1 = nt + 1;
    for r in 0..4 {
        let (e, o) = eo[2 * r * n1..(2 * r + 2) * n1].split_at_mut(n1);
        let iy = iy0 + r as isize;
        if iy < 0 || iy >= h as isize {
            e.fill(0.0);
            o.fill(0.0);
            continue;
        }
        let row = &plane[iy as usize * wd..(iy as usize + 1) * wd];
        // k in lo..hi reads two columns inside the row (the fast, vectorised copy); the few
        // others touch the zero padding
        let lo = if ix0 < 0 { ((-ix0) as usize).div_ceil(2) } else { 0 }.min(n1);
        let hi = if (ix0 + 2) as usize <= wd { ((wd as isize - ix0) as usize / 2).min(n1) } else { 0 }.max(lo);
        let at = |ix: isize| if ix >= 0 && ix < wd as isize { row[ix as usize] } else { 0.0 };
        for k in (0..lo).chain(hi..n1) {
            e[k] = at(ix0 + 2 * k as isize);
            o[k] = at(ix0 + 2 * k as isize + 1);
        }
        if lo < hi {
            let s0 = (ix0 + 2 * lo as isize) as usize;
            let src = &row[s0..s0 + 2 * (hi - lo)];
            for ((ev, ov), p) in e[lo..hi].iter_mut().zip(o[lo..hi].iter_mut()).zip(src.chunks_exact(2)) {
                *ev = p[0];
                *ov = p[1];
            }
        }
    }
    // vertical transform (B^T over the 4 rows) on the even and the odd columns, in place
    for par in 0..2 {
        let at = |r: usize| (2 * r + par) * n1;
        let (r0, rest) = eo[at(0)..].split_at_mut(2 * n1);
        let (r1, rest) = rest.split_at_mut(2 * n1);
        let (r2, r3) = rest.split_at_mut(2 * n1);
        let (r0, r1, r2, r3) = (&mut r0[..n1], &mut r1[..n1], &mut r2[..n1], &mut r3[..n1]);
        for k in 0..n1 {
            let (d0, d1, d2, d3) = (r0[k], r1[k], r2[k], r3[k]);
            r0[k] = d0 - d2;
            r1[k] = d1 + d2;
            r2[k] = d2 - d1;
            r3[k] = d1 - d3;
        }
    }
    // horizontal transform of each transformed row a into the 4 positions p = a * 4 + q
    let vp = vbuf.as_mut_ptr();
    for a in 0..4 {
        let e = &eo[2 * a * n1..(2 * a + 1) * n1];
        let o = &eo[(2 * a + 1) * n1..(2 * a + 2) * n1];
        let row = |q: usize| unsafe { std::slice::from_raw_parts_mut(vp.add(((a * 4 + q) * cin + ci) * nt), nt) };
        let (v0, v1, v2, v3) = (row(0), row(1), row(2), row(3));
        for t in 0..nt {
            let (e0, o0, e1, o1) = (e[t], o[t], e[t + 1], o[t + 1]);
            v0[t] = e0 - e1;
            v1[t] = o0 + e1;
            v2[t] = e1 - o0;
            v3[t] = o0 - o1;
        }
    }
}

/// 3x3 stride-1 convolution by Winograd F(2x2, 3x3) (2.25x fewer multiplications than the
/// direct GEMM; the transforms only use 0, +-1, +-0.5, so the values stay within ~1e-6 of it),
/// with the same fused epilogue as [`conv2d_fused`]. `u` from [`winograd_weights`].
/// With `spans`, only the 2x2 tiles touching those outputs are computed (the rest stays 0).
pub fn conv3x3_winograd(x: &Tensor, u: &[f32], cout: usize, padding: usize, ep: &Epilogue) -> Result<Tensor> {
    conv3x3_winograd_spans(x, u, cout, padding, ep, None)
}

pub fn conv3x3_winograd_spans(
    x: &Tensor,
    u: &[f32],
    cout: usize,
    padding: usize,
    ep: &Epilogue,
    spans: Option<&Spans>,
) -> Result<Tensor> {
    use rayon::prelude::*;
    let (b, cin, h, wd) = x.dims4()?;
    if u.len() != 16 * cout * cin || h + 2 * padding < 3 || wd + 2 * padding < 3 {
        candle_core::bail!("winograd: bad shapes");
    }
    let oh = h + 2 * padding - 2;
    let ow = wd + 2 * padding - 2;
    if let Some(s) = spans {
        if s.0.len() != oh {
            candle_core::bail!("winograd: {} spans for {oh} output rows", s.0.len());
        }
    }
    let (nty, ntx) = (oh.div_ceil(2), ow.div_ceil(2));
    // tile range of each tile row
    let tiles: Vec<(usize, usize)> = (0..nty)
        .map(|ty| match spans {
            None => (0, ntx),
            Some(s) => {
                let mut lo = usize::MAX;
                let mut hi = 0;
                for oy in [2 * ty, 2 * ty + 1] {
                    if let Some(&(a, bb)) = s.0.get(oy) {
                        if a < bb {
                            lo = lo.min(a / 2);
                            hi = hi.max(bb.min(ow).div_ceil(2));
                        }
                    }
                }
                if lo < hi { at_least_two(lo, hi, ntx) } else { (0, 0) }
            }
        })
        .collect();
    // tiles per job (a tile row is split into chunks)
    let chunk: usize = std::env::var("MVASSOC_WINOGRAD_TILES").ok().and_then(|v| v.parse().ok()).unwrap_or(192);
    let jobs: Vec<(usize, usize, usize, usize)> = (0..b)
        .flat_map(|bi| {
            let tiles = &tiles;
            (0..nty).flat_map(move |ty| {
                let (lo, hi) = tiles[ty];
                balanced_chunks(lo, hi, chunk).map(move |(t0, t1)| (bi, ty, t0, t1 - t0))
            })
        })
        .collect();
    let mut out = vec![0f32; b * cout * oh * ow];
    with_slice(x, |xv| with_opt_slice(ep.residual, b * cout * oh * ow, |res| {
        let op = SendPtr(out.as_mut_ptr());
        jobs.par_iter().for_each_init(
            || (vec![0f32; 16 * cin * chunk], vec![0f32; 16 * cout * chunk], vec![0f32; 8 * (chunk + 1)], vec![0f32; 2 * chunk]),
            |(vbuf, mbuf, eo, ybuf), &job| {
                let ctx = WgCtx { xv, u, res, ep, op, cin, cout, h, wd, oh, ow, padding };
                simd_dispatch!(wg_job(&ctx, vbuf, mbuf, eo, ybuf, job));
            },
        );
        Ok(())
    }))?;
    Tensor::from_vec(out, (b, cout, oh, ow), x.device())
}

/// What every Winograd job reads.
struct WgCtx<'a> {
    xv: &'a [f32],
    u: &'a [f32],
    res: Option<&'a [f32]>,
    ep: &'a Epilogue<'a>,
    op: SendPtr,
    cin: usize,
    cout: usize,
    h: usize,
    wd: usize,
    oh: usize,
    ow: usize,
    padding: usize,
}

/// One Winograd job: tiles `t0..t0 + nt` of tile row `ty` of image `bi`. Scratch: `vbuf`
/// (16 x Cin x nt transformed inputs), `mbuf` (16 x Cout x nt products), `eo` (even/odd
/// input columns), `ybuf` (2 x nt outputs of one row).
#[inline(always)]
fn wg_job(c: &WgCtx, vbuf: &mut [f32], mbuf: &mut [f32], eo: &mut [f32], ybuf: &mut [f32], (bi, ty, t0, nt): (usize, usize, usize, usize)) {
    let WgCtx { xv, u, res, ep, op, cin, cout, h, wd, oh, ow, padding } = *c;
    let xb = &xv[bi * cin * h * wd..(bi + 1) * cin * h * wd];
    let iy0 = (2 * ty) as isize - padding as isize;
    let ix0 = (2 * t0) as isize - padding as isize;
    for ci in 0..cin {
        wg_input(&xb[ci * h * wd..(ci + 1) * h * wd], h, wd, iy0, ix0, nt, eo, vbuf, ci, cin);
    }
    // 16 GEMMs: M[p] (Cout, nt) = U[p] (Cout, Cin) @ V[p] (Cin, nt)
    for p in 0..16 {
        unsafe {
            gemm_rowmajor(cout, nt, cin, mbuf.as_mut_ptr().add(p * cout * nt), nt, u.as_ptr().add(p * cout * cin), cin, vbuf.as_ptr().add(p * cin * nt), nt)
        };
    }
    // output transform Y = A^T M A (vectorised across tiles), epilogue, store
    let (ye, yo) = ybuf[..2 * nt].split_at_mut(nt);
    let (x0, x1) = (2 * t0, (2 * (t0 + nt)).min(ow));
    for co in 0..cout {
        let base = (bi * cout + co) * oh * ow;
        let ms: [&[f32]; 16] = std::array::from_fn(|p| &mbuf[(p * cout + co) * nt..(p * cout + co + 1) * nt]);
        for r in 0..2 {
            let oy = 2 * ty + r;
            if oy >= oh {
                continue;
            }
            // A^T over the rows a of M: output row 0 = m0 + m1 + m2, row 1 = m1 - m2 - m3 (per
            // column q); then the same over the columns
            let [a0, a1, a2] = if r == 0 { [&ms[0..4], &ms[4..8], &ms[8..12]] } else { [&ms[4..8], &ms[8..12], &ms[12..16]] };
            let plus = r == 0;
            for t in 0..nt {
                let col = |q: usize| if plus { a0[q][t] + a1[q][t] + a2[q][t] } else { a0[q][t] - a1[q][t] - a2[q][t] };
                let (c0, c1, c2, c3) = (col(0), col(1), col(2), col(3));
                ye[t] = c0 + c1 + c2;
                yo[t] = c1 - c2 - c3;
            }
            let off = base + oy * ow + x0;
            let seg = unsafe { std::slice::from_raw_parts_mut(op.0.add(off), x1 - x0) };
            let mut pairs = seg.chunks_exact_mut(2);
            for (t, pr) in (&mut pairs).enumerate() {
                pr[0] = ye[t];
                pr[1] = yo[t];
            }
            if let [last] = pairs.into_remainder() {
                *last = ye[(x1 - x0) / 2];
            }
            epilogue(seg, ep.bn.map(|(a, c)| (a[co], c[co])), res.map(|rr| &rr[off..off + (x1 - x0)]), ep.act);
        }
    }
}

/// `y * scale + shift`, `+ residual`, activation, in PyTorch's order, over one output segment.
#[inline(always)]
fn epilogue(seg: &mut [f32], bn: Option<(f32, f32)>, res: Option<&[f32]>, act: Act) {
    if let Some((a, c)) = bn {
        seg.iter_mut().for_each(|v| *v = *v * a + c);
    }
    if let Some(r) = res {
        seg.iter_mut().zip(r).for_each(|(v, q)| *v += q);
    }
    match act {
        Act::None => {}
        Act::Relu => seg.iter_mut().for_each(|v| *v = v.max(0.0)),
        Act::Leaky(s) => seg.iter_mut().for_each(|v| {
            if *v < 0.0 {
                *v *= s
            }
        }),
    }
}
