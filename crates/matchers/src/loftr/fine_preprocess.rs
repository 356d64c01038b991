//! Fine preprocessing: `FinePreprocess` of kornia's `loftr_module/fine_preprocess.py`.
//! The `W x W` window of coarse cell `(y, x)` is the fine map's `F.unfold(kernel W, stride 4,
//! padding W // 2)` window, i.e. fine rows `4y - W//2 ..= 4y + W//2` (zeros outside the map),
//! gathered only for the matched cells (kornia's `_unfold_at`). With
//! `fine_concat_coarse_feat`, `merge_feat(cat[window, repeat(down_proj(coarse token))])`.

use candle_core::{Device, Result, Tensor};
use candle_nn::VarBuilder;

/// A rectangle of a fine feature map `(C, rows, cols)` of a map of full size `full`.
pub struct FineRegion {
    pub data: Vec<f32>,
    pub c: usize,
    pub y0: usize,
    pub x0: usize,
    pub h: usize,
    pub w: usize,
}

/// A fine map, whole or as the set of regions that were computed.
pub struct FineMap {
    pub full_h: usize,
    pub full_w: usize,
    pub regions: Vec<FineRegion>,
}

impl FineMap {
    /// From a whole map `(1, C, H, W)`.
    pub fn whole(t: &Tensor) -> Result<Self> {
        let (_, c, h, w) = t.dims4()?;
        let data = t.flatten_all()?.to_vec1::<f32>()?;
        Ok(Self { full_h: h, full_w: w, regions: vec![FineRegion { data, c, y0: 0, x0: 0, h, w }] })
    }

    /// Window `ww` values `(W*W, C)` centred on fine cell `(cy, cx)`, zero outside the map.
    fn window(&self, cy: i64, cx: i64, win: usize, out: &mut [f32]) {
        let r = (win / 2) as i64;
        let reg = self
            .regions
            .iter()
            .find(|g| {
                let ya = (cy - r).max(0);
                let yb = (cy + r).min(self.full_h as i64 - 1);
                let xa = (cx - r).max(0);
                let xb = (cx + r).min(self.full_w as i64 - 1);
                ya >= g.y0 as i64 && yb < (g.y0 + g.h) as i64 && xa >= g.x0 as i64 && xb < (g.x0 + g.w) as i64
            })
            .expect("fine window outside the computed fine regions");
        let c = reg.c;
        let mut k = 0;
        for dy in -r..=r {
            for dx in -r..=r {
                let (y, x) = (cy + dy, cx + dx);
                let o = &mut out[k * c..(k + 1) * c];
                if y < 0 || x < 0 || y >= self.full_h as i64 || x >= self.full_w as i64 {
                    o.iter_mut().for_each(|v| *v = 0.0);
                } else {
                    let (ly, lx) = (y as usize - reg.y0, x as usize - reg.x0);
                    for (ch, v) in o.iter_mut().enumerate() {
                        *v = reg.data[(ch * reg.h + ly) * reg.w + lx];
                    }
                }
                k += 1;
            }
        }
    }

    /// Windows of coarse cells `cells` (y, x) with fine stride `stride`: `(M, W*W, C)`.
    pub fn windows(&self, cells: &[(usize, usize)], stride: usize, win: usize, dev: &Device) -> Result<Tensor> {
        let c = self.regions.first().map(|r| r.c).unwrap_or(0);
        let ww = win * win;
        let mut out = vec![0f32; cells.len() * ww * c];
        for (m, &(y, x)) in cells.iter().enumerate() {
            self.window((y * stride) as i64, (x * stride) as i64, win, &mut out[m * ww * c..(m + 1) * ww * c]);
        }
        Tensor::from_vec(out, (cells.len(), ww, c), dev)
    }
}

/// `down_proj` / `merge_feat` of `FinePreprocess`.
#[derive(Clone, Debug)]
pub struct FinePreprocess {
    down_proj: Option<(Tensor, Tensor)>,
    merge_feat: Option<(Tensor, Tensor)>,
    pub window: usize,
}

fn linear(x: &Tensor, wb: &(Tensor, Tensor)) -> Result<Tensor> {
    x.broadcast_matmul(&wb.0.t()?)?.broadcast_add(&wb.1)
}

impl FinePreprocess {
    pub fn load(vb: VarBuilder, d_c: usize, d_f: usize, window: usize, cat_c_feat: bool) -> Result<Self> {
        let (down_proj, merge_feat) = if cat_c_feat {
            let d = vb.pp("down_proj");
            let m = vb.pp("merge_feat");
            (
                Some((d.get((d_f, d_c), "weight")?, d.get(d_f, "bias")?)),
                Some((m.get((d_f, 2 * d_f), "weight")?, m.get(d_f, "bias")?)),
            )
        } else {
            (None, None)
        };
        Ok(Self { down_proj, merge_feat, window })
    }

    /// `w0`, `w1`: gathered windows `(M, WW, Cf)`; `c0`, `c1`: the matched coarse tokens `(M, Cc)`.
    pub fn forward(&self, w0: &Tensor, w1: &Tensor, c0: &Tensor, c1: &Tensor) -> Result<(Tensor, Tensor)> {
        let (Some(dp), Some(mf)) = (&self.down_proj, &self.merge_feat) else {
            return Ok((w0.clone(), w1.clone()));
        };
        let m = w0.dim(0)?;
        let (ww, cf) = (w0.dim(1)?, w0.dim(2)?);
        let c_win = linear(&Tensor::cat(&[c0, c1], 0)?, dp)?; // (2M, Cf)
        let c_rep = c_win.unsqueeze(1)?.broadcast_as((2 * m, ww, cf))?.contiguous()?;
        let f = Tensor::cat(&[w0, w1], 0)?;
        let cat = Tensor::cat(&[&f, &c_rep], 2)?; // (2M, WW, 2Cf)
        let merged = linear(&cat.reshape((2 * m * ww, 2 * cf))?, mf)?.reshape((2 * m, ww, cf))?;
        Ok((merged.narrow(0, 0, m)?, merged.narrow(0, m, m)?))
    }
}
