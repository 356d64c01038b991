//! CPU building blocks that reproduce the exact semantics of the PyTorch
//! operators the XFeat reference uses (`F.interpolate(mode='bilinear',
//! align_corners=False)`, `F.grid_sample(..., align_corners=False)` with zero
//! padding in its nearest / bilinear / bicubic modes, `nn.MaxPool2d` NMS).

/// `c` planes of `h x w` f32 values, row-major, plane after plane.
#[derive(Clone, Debug, PartialEq)]
pub struct Planes {
    pub c: usize,
    pub h: usize,
    pub w: usize,
    pub data: Vec<f32>,
}

impl Planes {
    pub fn new(c: usize, h: usize, w: usize, data: Vec<f32>) -> Self {
        assert_eq!(data.len(), c * h * w);
        Self { c, h, w, data }
    }
    #[inline]
    pub fn at(&self, c: usize, y: usize, x: usize) -> f32 {
        self.data[(c * self.h + y) * self.w + x]
    }
    pub fn plane(&self, c: usize) -> &[f32] {
        &self.data[c * self.h * self.w..(c + 1) * self.h * self.w]
    }
}

/// One output index of PyTorch's linear up/down-sampling (align_corners=False):
/// `src = max(scale * (dst + 0.5) - 0.5, 0)`, taps `i0`, `i0 + (i0 < in - 1)`.
/// `scale` is input-per-output: `in/out` when a size is given, `1/scale_factor`
/// when a scale factor is given (PyTorch's `area_pixel_compute_scale`).
#[inline]
fn linear_taps(scale: f32, dst: usize, in_size: usize) -> (usize, usize, f32, f32) {
    let real = (scale * (dst as f32 + 0.5) - 0.5).max(0.0);
    let i0 = (real.floor() as usize).min(in_size - 1);
    let l1 = (real - i0 as f32).clamp(0.0, 1.0);
    let i1 = if i0 < in_size - 1 { i0 + 1 } else { i0 };
    (i0, i1, 1.0 - l1, l1)
}

/// Bilinear resize of every plane (PyTorch `F.interpolate(mode='bilinear',
/// align_corners=False)`, no antialias). `scale_h`, `scale_w`: input pixels per
/// output pixel as PyTorch computes them (see `linear_taps`).
pub fn resize_bilinear(src: &Planes, oh: usize, ow: usize, scale_h: f32, scale_w: f32) -> Planes {
    let xs: Vec<_> = (0..ow).map(|x| linear_taps(scale_w, x, src.w)).collect();
    let mut out = vec![0f32; src.c * oh * ow];
    for c in 0..src.c {
        let p = src.plane(c);
        for y in 0..oh {
            let (y0, y1, wy0, wy1) = linear_taps(scale_h, y, src.h);
            let r0 = &p[y0 * src.w..(y0 + 1) * src.w];
            let r1 = &p[y1 * src.w..(y1 + 1) * src.w];
            let o = &mut out[(c * oh + y) * ow..(c * oh + y + 1) * ow];
            for (x, &(x0, x1, wx0, wx1)) in xs.iter().enumerate() {
                o[x] = wy0 * (wx0 * r0[x0] + wx1 * r0[x1]) + wy1 * (wx0 * r1[x0] + wx1 * r1[x1]);
            }
        }
    }
    Planes::new(src.c, oh, ow, out)
}

/// The (out x in) matrix of the same 1-D linear resampling, for resizing on the
/// model's device with two matrix products.
pub fn linear_resize_matrix(in_size: usize, out_size: usize) -> Vec<f32> {
    let scale = in_size as f32 / out_size as f32;
    let mut m = vec![0f32; out_size * in_size];
    for o in 0..out_size {
        let (i0, i1, w0, w1) = linear_taps(scale, o, in_size);
        m[o * in_size + i0] += w0;
        m[o * in_size + i1] += w1;
    }
    m
}

/// `InterpolateSparse2d.normgrid` followed by `grid_sample`'s unnormalisation
/// (align_corners=False): position `p` in an image of extent `full` (the
/// reference normalises by `full - 1`) to a sampling coordinate on a map of
/// `size` pixels.
#[inline]
fn grid_coord(p: f32, full: usize, size: usize) -> f32 {
    let g = 2.0 * (p / (full as f32 - 1.0)) - 1.0;
    ((g + 1.0) * size as f32 - 1.0) / 2.0
}

/// `grid_sample(mode='nearest')` of plane 0 at `(x, y)` given in an image of
/// `full_w x full_h` pixels (zero outside).
pub fn sample_nearest(m: &Planes, c: usize, x: f32, y: f32, full_w: usize, full_h: usize) -> f32 {
    let ix = grid_coord(x, full_w, m.w).round_ties_even();
    let iy = grid_coord(y, full_h, m.h).round_ties_even();
    if ix < 0.0 || iy < 0.0 || ix >= m.w as f32 || iy >= m.h as f32 {
        return 0.0;
    }
    m.at(c, iy as usize, ix as usize)
}

#[inline]
fn get0(m: &Planes, c: usize, y: i64, x: i64) -> f32 {
    if x < 0 || y < 0 || x >= m.w as i64 || y >= m.h as i64 {
        0.0
    } else {
        m.at(c, y as usize, x as usize)
    }
}

/// `grid_sample(mode='bilinear', padding_mode='zeros')` of plane `c`.
pub fn sample_bilinear(m: &Planes, c: usize, x: f32, y: f32, full_w: usize, full_h: usize) -> f32 {
    let ix = grid_coord(x, full_w, m.w);
    let iy = grid_coord(y, full_h, m.h);
    let (x0, y0) = (ix.floor(), iy.floor());
    let (tx, ty) = (ix - x0, iy - y0);
    let (x0, y0) = (x0 as i64, y0 as i64);
    let nw = get0(m, c, y0, x0);
    let ne = get0(m, c, y0, x0 + 1);
    let sw = get0(m, c, y0 + 1, x0);
    let se = get0(m, c, y0 + 1, x0 + 1);
    nw * (1.0 - tx) * (1.0 - ty) + ne * tx * (1.0 - ty) + sw * (1.0 - tx) * ty + se * tx * ty
}

/// Cubic convolution weights (A = -0.75), as PyTorch's `get_cubic_upsample_coefficients`.
#[inline]
fn cubic_weights(t: f32) -> [f32; 4] {
    const A: f32 = -0.75;
    let c1 = |x: f32| ((A + 2.0) * x - (A + 3.0)) * x * x + 1.0;
    let c2 = |x: f32| ((A * x - 5.0 * A) * x + 8.0 * A) * x - 4.0 * A;
    [c2(t + 1.0), c1(t), c1(1.0 - t), c2(2.0 - t)]
}

/// `grid_sample(mode='bicubic', padding_mode='zeros')` of all planes at one
/// position, written into `out` (length `m.c`).
pub fn sample_bicubic_all(m: &Planes, x: f32, y: f32, full_w: usize, full_h: usize, out: &mut [f32]) {
    let ix = grid_coord(x, full_w, m.w);
    let iy = grid_coord(y, full_h, m.h);
    let (fx, fy) = (ix.floor(), iy.floor());
    let wx = cubic_weights(ix - fx);
    let wy = cubic_weights(iy - fy);
    let (x0, y0) = (fx as i64 - 1, fy as i64 - 1);
    // Gather the in-bounds taps once; out-of-bounds taps contribute zero.
    let mut taps: [(usize, f32); 16] = [(0, 0.0); 16];
    let mut n = 0;
    for (j, &wyj) in wy.iter().enumerate() {
        let yy = y0 + j as i64;
        if yy < 0 || yy >= m.h as i64 {
            continue;
        }
        for (i, &wxi) in wx.iter().enumerate() {
            let xx = x0 + i as i64;
            if xx < 0 || xx >= m.w as i64 {
                continue;
            }
            taps[n] = (yy as usize * m.w + xx as usize, wyj * wxi);
            n += 1;
        }
    }
    let hw = m.h * m.w;
    for (c, o) in out.iter_mut().enumerate().take(m.c) {
        let p = &m.data[c * hw..(c + 1) * hw];
        let mut s = 0.0f32;
        for &(idx, w) in &taps[..n] {
            s += p[idx] * w;
        }
        *o = s;
    }
}

/// `XFeat.NMS`: positions `(x, y)` where the map equals its `k x k` max-pool
/// (stride 1, padding k/2, -inf padding) and exceeds `threshold`, in row-major order.
pub fn nms(map: &[f32], h: usize, w: usize, threshold: f32, k: usize) -> Vec<(usize, usize)> {
    let r = k / 2;
    // Separable max filter: rows then columns.
    let mut rowmax = vec![f32::NEG_INFINITY; h * w];
    for y in 0..h {
        let row = &map[y * w..(y + 1) * w];
        for x in 0..w {
            let lo = x.saturating_sub(r);
            let hi = (x + r).min(w - 1);
            let mut m = f32::NEG_INFINITY;
            for &v in &row[lo..=hi] {
                m = m.max(v);
            }
            rowmax[y * w + x] = m;
        }
    }
    let mut out = Vec::new();
    for y in 0..h {
        let lo = y.saturating_sub(r);
        let hi = (y + r).min(h - 1);
        for x in 0..w {
            let v = map[y * w + x];
            if v <= threshold {
                continue;
            }
            let mut m = f32::NEG_INFINITY;
            for yy in lo..=hi {
                m = m.max(rowmax[yy * w + x]);
            }
            if v == m {
                out.push((x, y));
            }
        }
    }
    out
}

/// L2 normalisation like `F.normalize` (eps 1e-12).
pub fn l2_normalize(v: &mut [f32]) {
    let n = v.iter().map(|x| x * x).sum::<f32>().sqrt().max(1e-12);
    v.iter_mut().for_each(|x| *x /= n);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resize_identity_and_matrix_agree() {
        let p = Planes::new(1, 3, 4, (0..12).map(|v| v as f32).collect());
        let same = resize_bilinear(&p, 3, 4, 1.0, 1.0);
        assert_eq!(same, p);
        let up = resize_bilinear(&p, 6, 8, 0.5, 0.5);
        let my = linear_resize_matrix(3, 6);
        let mx = linear_resize_matrix(4, 8);
        for y in 0..6 {
            for x in 0..8 {
                let mut s = 0.0;
                for a in 0..3 {
                    for b in 0..4 {
                        s += my[y * 3 + a] * mx[x * 4 + b] * p.at(0, a, b);
                    }
                }
                assert!((s - up.at(0, y, x)).abs() < 1e-5);
            }
        }
        // Reference values from torch: F.interpolate(arange(4).view(1,1,1,4), (1,8), bilinear)
        let row = Planes::new(1, 1, 4, vec![0.0, 1.0, 2.0, 3.0]);
        let r = resize_bilinear(&row, 1, 8, 1.0, 0.5);
        let want = [0.0, 0.25, 0.75, 1.25, 1.75, 2.25, 2.75, 3.0];
        for (a, b) in r.data.iter().zip(want) {
            assert!((a - b).abs() < 1e-6);
        }
    }

    #[test]
    fn nms_finds_isolated_peaks() {
        let mut m = vec![0.0f32; 10 * 10];
        m[2 * 10 + 3] = 0.5;
        m[2 * 10 + 4] = 0.4;
        m[8 * 10 + 8] = 0.2;
        m[8 * 10 + 1] = 0.01;
        assert_eq!(nms(&m, 10, 10, 0.05, 5), vec![(3, 2), (8, 8)]);
    }

    #[test]
    fn bicubic_weights_sum_to_one() {
        for t in [0.0f32, 0.25, 0.5, 0.9] {
            let w = cubic_weights(t);
            assert!((w.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        }
    }
}
