//! The FPN's 2x bilinear upsampling (`align_corners=True`) and crop, on the whole map or on a
//! region with the same arithmetic.

use candle_core::{Result, Tensor};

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
