//! Fine matching: `FineMatching` of kornia's `kornia/feature/loftr/utils/fine_matching.py`.
//! The centre token of window 0 is correlated with the `W x W` tokens of window 1,
//! `softmax(sim / sqrt(C))` is the heatmap, its spatial expectation over the normalised grid
//! (`linspace(-1, 1, W)`, kornia `dsnt.spatial_expectation2d`) the sub-cell offset;
//! `keypoints1 = mkpts1_c + offset * (W // 2) * stride_f`, `keypoints0 = mkpts0_c`. The std of
//! the heatmap is returned as well (kornia's `expec_f[:, 2]`); the match confidence stays the
//! coarse `mconf`.

use candle_core::{Result, Tensor};

/// Normalised offsets `(x, y)` in [-1, 1] and std per match.
pub fn fine_offsets(f0: &Tensor, f1: &Tensor) -> Result<(Vec<[f32; 2]>, Vec<f32>)> {
    let (m, ww, c) = f0.dims3()?;
    if m == 0 {
        return Ok((vec![], vec![]));
    }
    let w = (ww as f64).sqrt() as usize;
    let a = f0.flatten_all()?.to_vec1::<f32>()?;
    let b = f1.flatten_all()?.to_vec1::<f32>()?;
    let temp = (1.0 / (c as f64).sqrt()) as f32;
    let grid: Vec<f32> = (0..w).map(|i| if w > 1 { -1.0 + 2.0 * i as f32 / (w - 1) as f32 } else { 0.0 }).collect();
    let mut offs = Vec::with_capacity(m);
    let mut stds = Vec::with_capacity(m);
    let mut sim = vec![0f32; ww];
    for k in 0..m {
        let centre = &a[(k * ww + ww / 2) * c..(k * ww + ww / 2 + 1) * c];
        for (r, s) in sim.iter_mut().enumerate() {
            let t = &b[(k * ww + r) * c..(k * ww + r + 1) * c];
            *s = temp * centre.iter().zip(t).map(|(x, y)| x * y).sum::<f32>();
        }
        let mx = sim.iter().fold(f32::NEG_INFINITY, |p, &q| p.max(q));
        let mut z = 0f32;
        for s in sim.iter_mut() {
            *s = (*s - mx).exp();
            z += *s;
        }
        let (mut ex, mut ey, mut ex2, mut ey2) = (0f32, 0f32, 0f32, 0f32);
        for (r, s) in sim.iter().enumerate() {
            let h = s / z;
            let (gx, gy) = (grid[r % w], grid[r / w]);
            ex += h * gx;
            ey += h * gy;
            ex2 += h * gx * gx;
            ey2 += h * gy * gy;
        }
        let vx = ex2 - ex * ex;
        let vy = ey2 - ey * ey;
        let sd = |v: f32| if v > 1e-10 { v.sqrt() } else { 1e-10f32.sqrt() };
        offs.push([ex, ey]);
        stds.push(sd(vx) + sd(vy));
    }
    Ok((offs, stds))
}
