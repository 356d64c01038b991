//! `LoFTREncoderLayer`, `LocalFeatureTransformer` (kornia `loftr_module/transformer.py`) and
//! `LinearAttention` with the elu+1 feature map (kornia `loftr_module/linear_attention.py`).
//!
//! Masks: kornia zeroes masked queries, keys and values; a masked key then contributes nothing
//! to any query and a masked query's output is never used (its cell cannot match). This port
//! therefore takes only the unmasked tokens (callers drop the masked ones), which gives the same
//! values for every unmasked token without spending work on the masked ones.

use candle_core::{Result, Tensor, D};
use candle_nn::VarBuilder;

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
}

/// `elu(x) + 1`.
fn elu_feature_map(x: &Tensor) -> Result<Tensor> {
    x.elu(1.0)? + 1.0
}

impl EncoderLayer {
    pub fn load(vb: VarBuilder, d: usize, nhead: usize) -> Result<Self> {
        Ok(Self {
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
        })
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
