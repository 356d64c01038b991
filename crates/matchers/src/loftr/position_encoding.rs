//! Sine position encoding: `PositionEncodingSine` of kornia's
//! `kornia/feature/loftr/utils/position_encoding.py`, both `temp_bug_fix` settings.

use candle_core::{Device, Result, Tensor};

/// The encoding `(d_model, h, w)` for an `h x w` coarse map (kornia's `pe[:, :, :h, :w]`;
/// its values do not depend on the buffer's `max_shape`).
pub fn position_encoding(d_model: usize, h: usize, w: usize, temp_bug_fix: bool, dev: &Device) -> Result<Tensor> {
    // div_term = exp(arange(0, d/2, 2) * k), computed in f32 like torch; k is a Python float.
    let k: f64 = if temp_bug_fix {
        -(10000f64.ln()) / (d_model / 2) as f64
    } else {
        // the buggy original: `-log(10000) / d_model // 2` == floor((-log(10000) / d_model) / 2)
        ((-(10000f64.ln()) / d_model as f64) / 2.0).floor()
    };
    let k = k as f32;
    let div: Vec<f32> = (0..d_model / 2).step_by(2).map(|i| (i as f32 * k).exp()).collect();
    let mut pe = vec![0f32; d_model * h * w];
    for (q, &dv) in div.iter().enumerate() {
        for y in 0..h {
            let yp = (y + 1) as f32 * dv;
            let (sy, cy) = (yp.sin(), yp.cos());
            for x in 0..w {
                let xp = (x + 1) as f32 * dv;
                let o = y * w + x;
                pe[(4 * q) * h * w + o] = xp.sin();
                pe[(4 * q + 1) * h * w + o] = xp.cos();
                pe[(4 * q + 2) * h * w + o] = sy;
                pe[(4 * q + 3) * h * w + o] = cy;
            }
        }
    }
    Tensor::from_vec(pe, (d_model, h, w), dev)
}
