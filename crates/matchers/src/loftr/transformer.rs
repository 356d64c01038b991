//! `LoFTREncoderLayer`, `LocalFeatureTransformer` (kornia `loftr_module/transformer.py`) and
//! `LinearAttention` with the elu+1 feature map (kornia `loftr_module/linear_attention.py`).
//!
//! Masks: kornia zeroes masked queries, keys and values; a masked key then contributes nothing
//! to any query and a masked query's output is never used (its cell cannot match). This port
//! therefore takes only the unmasked tokens (callers drop the masked ones), which gives the same
//! values for every unmasked token without spending work on the masked ones.

use candle_core::{Result, Tensor, D};
use candle_nn::VarBuilder;

use crate::conv::{gemm_rowmajor, gemm_strided, simd_dispatch, with_slice, SendPtr};

fn linear_nobias(x: &Tensor, w: &Tensor) -> Result<Tensor> {
    // x: (N, L, Cin), w: (Cout, Cin)
    let (n, l, c) = x.dims3()?;
    let y = x.reshape((n * l, c))?.matmul(&w.t()?)?;
    y.reshape((n, l, ()))
}

#[derive(Clone, Debug)]
pub struct LayerNorm {
    w: Tensor,
    b: Tensor,
}

impl LayerNorm {
    fn load(vb: VarBuilder, c: usize) -> Result<Self> {
        Ok(Self { w: vb.get(c, "weight")?, b: vb.get(c, "bias")? })
    }
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        candle_nn::ops::layer_norm(&x.contiguous()?, &self.w, &self.b, 1e-5)
    }
}

/// `LoFTREncoderLayer` with `LinearAttention`.
#[derive(Clone, Debug)]
pub struct EncoderLayer {
    q_proj: Tensor,
    k_proj: Tensor,
    v_proj: Tensor,
    merge: Tensor,
    mlp0: Tensor,
    mlp2: Tensor,
    norm1: LayerNorm,
    norm2: LayerNorm,
    nhead: usize,
    dim: usize,
    cpu: Option<std::sync::Arc<CpuLayer>>,
}

/// The layer's weights laid out for [`EncoderLayer::forward_cpu`]: transposed `(Cin, Cout)`
/// matrices (GEMM right-hand sides) and the LayerNorm affines.
#[derive(Debug)]
struct CpuLayer {
    wq: Vec<f32>,
    wk: Vec<f32>,
    wv: Vec<f32>,
    wm: Vec<f32>,
    w0: Vec<f32>,
    w2: Vec<f32>,
    n1: (Vec<f32>, Vec<f32>),
    n2: (Vec<f32>, Vec<f32>),
}

/// `elu(x) + 1`.
fn elu_feature_map(x: &Tensor) -> Result<Tensor> {
    x.elu(1.0)? + 1.0
}

impl EncoderLayer {
    pub fn load(vb: VarBuilder, d: usize, nhead: usize) -> Result<Self> {
        let mut l = Self {
            q_proj: vb.pp("q_proj").get((d, d), "weight")?,
            k_proj: vb.pp("k_proj").get((d, d), "weight")?,
            v_proj: vb.pp("v_proj").get((d, d), "weight")?,
            merge: vb.pp("merge").get((d, d), "weight")?,
            mlp0: vb.pp("mlp").pp("0").get((2 * d, 2 * d), "weight")?,
            mlp2: vb.pp("mlp").pp("2").get((d, 2 * d), "weight")?,
            norm1: LayerNorm::load(vb.pp("norm1"), d)?,
            norm2: LayerNorm::load(vb.pp("norm2"), d)?,
            nhead,
            dim: d / nhead,
            cpu: None,
        };
        if l.q_proj.device().is_cpu() {
            let t = |w: &Tensor| -> Result<Vec<f32>> { w.t()?.contiguous()?.flatten_all()?.to_vec1::<f32>() };
            let v = |w: &Tensor| -> Result<Vec<f32>> { w.to_vec1::<f32>() };
            l.cpu = Some(std::sync::Arc::new(CpuLayer {
                wq: t(&l.q_proj)?,
                wk: t(&l.k_proj)?,
                wv: t(&l.v_proj)?,
                wm: t(&l.merge)?,
                w0: t(&l.mlp0)?,
                w2: t(&l.mlp2)?,
                n1: (v(&l.norm1.w)?, v(&l.norm1.b)?),
                n2: (v(&l.norm2.w)?, v(&l.norm2.b)?),
            }));
        }
        Ok(l)
    }

    /// Multi-head linear attention: queries (N, L, H, D), keys/values (N, S, H, D).
    fn attention(&self, q: &Tensor, k: &Tensor, v: &Tensor) -> Result<Tensor> {
        let (n, l, _) = q.dims3()?;
        let s = k.dim(1)?;
        let (h, d) = (self.nhead, self.dim);
        let q = elu_feature_map(&q.reshape((n, l, h, d))?)?.transpose(1, 2)?.contiguous()?; // N H L D
        let k = elu_feature_map(&k.reshape((n, s, h, d))?)?.transpose(1, 2)?.contiguous()?; // N H S D
        let v_len = s as f64;
        let v = (v.reshape((n, s, h, d))?.transpose(1, 2)? / v_len)?.contiguous()?; // N H S D
        let kv = k.transpose(2, 3)?.matmul(&v)?; // N H D D
        let ksum = k.sum_keepdim(2)?.transpose(2, 3)?; // N H D 1
        let z = (q.matmul(&ksum.contiguous()?)? + 1e-6)?.recip()?; // N H L 1
        let out = q.matmul(&kv)?.broadcast_mul(&z)?; // N H L D
        let out = (out * v_len)?;
        out.transpose(1, 2)?.reshape((n, l, h * d))
    }

    pub fn forward(&self, x: &Tensor, source: &Tensor) -> Result<Tensor> {
        if let Some(cpu) = &self.cpu {
            if !crate::knobs::get().loftr_candle_transformer {
                return self.forward_cpu(cpu, x, source);
            }
        }
        let q = linear_nobias(x, &self.q_proj)?;
        let k = linear_nobias(source, &self.k_proj)?;
        let v = linear_nobias(source, &self.v_proj)?;
        let msg = self.attention(&q, &k, &v)?;
        let msg = linear_nobias(&msg, &self.merge)?;
        let msg = self.norm1.forward(&msg)?;
        let msg = Tensor::cat(&[x, &msg], D::Minus1)?;
        let msg = linear_nobias(&linear_nobias(&msg, &self.mlp0)?.relu()?, &self.mlp2)?;
        let msg = self.norm2.forward(&msg)?;
        x + msg
    }
}

/// `elu(x) + 1` in place (`exp` via the vectorisable [`fast_exp`]).
#[inline(always)]
fn elu1(v: &mut [f32]) {
    for x in v.iter_mut() {
        *x = if *x > 0.0 { *x + 1.0 } else { fast_exp(*x) };
    }
}

use super::coarse_matching::fast_exp;

/// LayerNorm over each `c`-long row of `v` (biased variance, eps 1e-5, statistics in f64).
#[inline(always)]
fn layer_norm_rows(v: &mut [f32], c: usize, w: &[f32], b: &[f32]) {
    for row in v.chunks_exact_mut(c) {
        let mean = row.iter().map(|&x| x as f64).sum::<f64>() / c as f64;
        let var = row.iter().map(|&x| (x as f64 - mean).powi(2)).sum::<f64>() / c as f64;
        let rstd = (1.0 / (var + 1e-5).sqrt()) as f32;
        let mean = mean as f32;
        for ((x, &g), &bb) in row.iter_mut().zip(w).zip(b) {
            *x = (*x - mean) * rstd * g + bb;
        }
    }
}

/// Rows per parallel job of the token-wise stages.
const ROWS: usize = 256;

impl EncoderLayer {
    /// The layer on the CPU in three parallel passes over row blocks, with every token-wise
    /// step (projections, elu+1, merge, LayerNorms, the MLP, the residual) fused per block:
    /// 1. `K = elu(src Wk^T) + 1`, `V = src Wv^T / S`;
    /// 2. per batch item and head `KV = K^T V` and `ksum = sum K` (partial sums over fixed
    ///    row blocks, added in order);
    /// 3. per query block `Q = elu(x Wq^T) + 1`, `msg = (Q KV) / (Q ksum + 1e-6) * S`, then
    ///    `x + norm2(mlp([x, norm1(msg Wm^T)]))`.
    ///
    /// Same arithmetic as kornia's `LinearAttention` / `LoFTREncoderLayer` up to summation order.
    fn forward_cpu(&self, w: &CpuLayer, x: &Tensor, source: &Tensor) -> Result<Tensor> {
        use rayon::prelude::*;
        let (n, l, c) = x.dims3()?;
        let (n2, s, c2) = source.dims3()?;
        if n2 != n || c2 != c || c != self.nhead * self.dim {
            candle_core::bail!("encoder layer: x {:?}, source {:?}", x.dims(), source.dims());
        }
        let (h, d) = (self.nhead, self.dim);
        let out = with_slice(x, |xv| {
            with_slice(source, |sv| {
                // pass 1: K, V over all source rows
                let mut kf = vec![0f32; n * s * c];
                let mut vv = vec![0f32; n * s * c];
                kf.par_chunks_mut(ROWS * c).zip(vv.par_chunks_mut(ROWS * c)).enumerate().for_each(|(bi, (kb, vb))| {
                    simd_dispatch!(kv_block(w, &sv[bi * ROWS * c..], kb, vb, c, s as f32))
                });
                // pass 2: KV (n, h, d, d) and ksum (n, h, d), partial sums over blocks of rows
                let blk = 512usize;
                let nb = s.div_ceil(blk);
                let parts: Vec<(Vec<f32>, Vec<f32>)> = (0..n * nb)
                    .into_par_iter()
                    .map(|job| {
                        let (item, b) = (job / nb, job % nb);
                        let r0 = b * blk;
                        let rows = blk.min(s - r0);
                        let base = (item * s + r0) * c;
                        let mut kv = vec![0f32; h * d * d];
                        let mut ks = vec![0f32; h * d];
                        for hh in 0..h {
                            // (d, rows) @ (rows, d): K^T as a strided view
                            // SAFETY: head hh's d columns of `rows` rows from `base` (row stride
                            // c) lie inside kf and vv (n * s * c values); kv holds h * d * d.
                            unsafe {
                                gemm_strided(
                                    d,
                                    d,
                                    rows,
                                    kv.as_mut_ptr().add(hh * d * d),
                                    d,
                                    (kf.as_ptr().add(base + hh * d), 1, c),
                                    (vv.as_ptr().add(base + hh * d), c, 1),
                                    false,
                                );
                            }
                        }
                        for row in kf[base..base + rows * c].chunks_exact(c) {
                            ks.iter_mut().zip(row).for_each(|(a, &b)| *a += b);
                        }
                        (kv, ks)
                    })
                    .collect();
                let mut kv = vec![0f32; n * h * d * d];
                let mut ks = vec![0f32; n * h * d];
                for (job, (pkv, pks)) in parts.iter().enumerate() {
                    let item = job / nb;
                    kv[item * h * d * d..(item + 1) * h * d * d].iter_mut().zip(pkv).for_each(|(a, &b)| *a += b);
                    ks[item * h * d..(item + 1) * h * d].iter_mut().zip(pks).for_each(|(a, &b)| *a += b);
                }
                drop((kf, vv));
                // pass 3: query blocks (never across batch items)
                let per_item = l.div_ceil(ROWS);
                let mut out = vec![0f32; n * l * c];
                let jobs: Vec<(usize, usize, usize)> =
                    (0..n).flat_map(|i| (0..per_item).map(move |b| (i, b * ROWS, (b * ROWS + ROWS).min(l)))).collect();
                let op = SendPtr(out.as_mut_ptr());
                jobs.par_iter().for_each_init(
                    || (vec![0f32; ROWS * c], vec![0f32; ROWS * c], vec![0f32; ROWS * 2 * c], vec![0f32; ROWS * 2 * c]),
                    |(q, msg, cat, hid), &(item, r0, r1)| {
                        let ctx = QueryCtx { w, xv, kv: &kv, ks: &ks, out: op, h, d, c, l, s };
                        simd_dispatch!(query_block(&ctx, q, msg, cat, hid, item, r0, r1))
                    },
                );
                Ok(out)
            })
        })?;
        Tensor::from_vec(out, (n, l, c), x.device())
    }
}

/// What the query blocks of [`EncoderLayer::forward_cpu`] read.
struct QueryCtx<'a> {
    w: &'a CpuLayer,
    xv: &'a [f32],
    kv: &'a [f32],
    ks: &'a [f32],
    out: SendPtr,
    h: usize,
    d: usize,
    c: usize,
    l: usize,
    s: usize,
}

/// Pass 1 of [`EncoderLayer::forward_cpu`] on one block of source rows.
#[inline(always)]
fn kv_block(w: &CpuLayer, src: &[f32], kb: &mut [f32], vb: &mut [f32], c: usize, s_len: f32) {
    // kornia: `values / v_length` (a division, as there)
    let rows = kb.len() / c;
    // SAFETY: kb and vb hold `rows` rows of c; `src` at least as many (the block's source rows);
    // the weights are (c, c).
    unsafe {
        gemm_rowmajor(rows, c, c, kb.as_mut_ptr(), c, src.as_ptr(), c, w.wk.as_ptr(), c);
        gemm_rowmajor(rows, c, c, vb.as_mut_ptr(), c, src.as_ptr(), c, w.wv.as_ptr(), c);
    }
    elu1(kb);
    vb.iter_mut().for_each(|v| *v /= s_len);
}

/// Pass 3 of [`EncoderLayer::forward_cpu`] on query rows `r0..r1` of batch item `item`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn query_block(ctx: &QueryCtx, q: &mut [f32], msg: &mut [f32], cat: &mut [f32], hid: &mut [f32], item: usize, r0: usize, r1: usize) {
    let QueryCtx { w, xv, kv, ks, out, h, d, c, l, s } = *ctx;
    let rows = r1 - r0;
    let xb = &xv[(item * l + r0) * c..(item * l + r1) * c];
    let (q, msg) = (&mut q[..rows * c], &mut msg[..rows * c]);
    // SAFETY: q and xb hold rows x c values, wq is (c, c).
    unsafe { gemm_rowmajor(rows, c, c, q.as_mut_ptr(), c, xb.as_ptr(), c, w.wq.as_ptr(), c) };
    elu1(q);
    let kvi = &kv[item * h * d * d..(item + 1) * h * d * d];
    let ksi = &ks[item * h * d..(item + 1) * h * d];
    for hh in 0..h {
        // SAFETY: head hh's d columns of the rows x c `q` and `msg` (row stride c), and its
        // (d, d) block of kvi.
        unsafe {
            gemm_strided(
                rows,
                d,
                d,
                msg.as_mut_ptr().add(hh * d),
                c,
                (q.as_ptr().add(hh * d), c, 1),
                (kvi.as_ptr().add(hh * d * d), d, 1),
                false,
            );
        }
    }
    let sf = s as f32;
    for (qr, mr) in q.chunks_exact(c).zip(msg.chunks_exact_mut(c)) {
        for hh in 0..h {
            let qs = &qr[hh * d..(hh + 1) * d];
            let z = 1.0 / (qs.iter().zip(&ksi[hh * d..(hh + 1) * d]).map(|(a, b)| a * b).sum::<f32>() + 1e-6);
            mr[hh * d..(hh + 1) * d].iter_mut().for_each(|v| *v = *v * z * sf);
        }
    }
    // merge, norm1 -> second half of [x, msg]
    let cat = &mut cat[..rows * 2 * c];
    for (cr, xr) in cat.chunks_exact_mut(2 * c).zip(xb.chunks_exact(c)) {
        cr[..c].copy_from_slice(xr);
    }
    // SAFETY: the second halves of the rows x 2c `cat` (row stride 2c), msg rows x c, wm (c, c).
    unsafe { gemm_rowmajor(rows, c, c, cat.as_mut_ptr().add(c), 2 * c, msg.as_ptr(), c, w.wm.as_ptr(), c) };
    for cr in cat.chunks_exact_mut(2 * c) {
        layer_norm_rows(&mut cr[c..], c, &w.n1.0, &w.n1.1);
    }
    let hid = &mut hid[..rows * 2 * c];
    // SAFETY: hid and cat hold rows x 2c values, w0 is (2c, 2c).
    unsafe { gemm_rowmajor(rows, 2 * c, 2 * c, hid.as_mut_ptr(), 2 * c, cat.as_ptr(), 2 * c, w.w0.as_ptr(), 2 * c) };
    hid.iter_mut().for_each(|v| *v = v.max(0.0));
    // SAFETY: rows r0..r1 of batch item `item` of the (n, l, c) output, written by this job only
    // (the jobs' row blocks are disjoint).
    let dst = unsafe { std::slice::from_raw_parts_mut(out.get().add((item * l + r0) * c), rows * c) };
    // SAFETY: dst rows x c, hid rows x 2c, w2 (2c, c).
    unsafe { gemm_rowmajor(rows, c, 2 * c, dst.as_mut_ptr(), c, hid.as_ptr(), 2 * c, w.w2.as_ptr(), c) };
    layer_norm_rows(dst, c, &w.n2.0, &w.n2.1);
    dst.iter_mut().zip(xb).for_each(|(v, &xx)| *v += xx);
}

/// `LocalFeatureTransformer`: `self` / `cross` layers, feat1's cross update seeing the updated feat0.
#[derive(Clone, Debug)]
pub struct LocalFeatureTransformer {
    layers: Vec<(EncoderLayer, bool)>,
}

impl LocalFeatureTransformer {
    pub fn load(vb: VarBuilder, d: usize, nhead: usize, layer_names: &[String]) -> Result<Self> {
        let mut layers = vec![];
        for (i, name) in layer_names.iter().enumerate() {
            layers.push((EncoderLayer::load(vb.pp("layers").pp(i.to_string()), d, nhead)?, name == "cross"));
        }
        Ok(Self { layers })
    }

    /// feat0 (N, L, C), feat1 (N, S, C): unmasked tokens only.
    pub fn forward(&self, feat0: &Tensor, feat1: &Tensor) -> Result<(Tensor, Tensor)> {
        let (mut f0, mut f1) = (feat0.clone(), feat1.clone());
        for (layer, cross) in &self.layers {
            if *cross {
                f0 = layer.forward(&f0, &f1)?;
                f1 = layer.forward(&f1, &f0)?;
            } else {
                f0 = layer.forward(&f0, &f0)?;
                f1 = layer.forward(&f1, &f1)?;
            }
        }
        Ok((f0, f1))
    }
}
