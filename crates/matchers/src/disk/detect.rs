//! DISK's keypoints (kornia 0.9 `kornia/feature/disk/detector.py` `heatmap_to_keypoints` and
//! `structs.py` `Keypoints.merge_with_descriptors`): the strict maxima of the heatmap in a
//! `window x window` window (`kornia.geometry.subpix.nms2d(mask_only=True)`: greater than
//! every other value of the full window, so the first `(k - 1) // 2` and last `k // 2` rows
//! and columns are never maxima), scoring strictly above the threshold, in raster order; at
//! most `n` of them (the `n` best, ties at the `n`-th score taken in raster order, kept in
//! raster order); each described by the dense descriptor at its pixel, L2-normalised
//! (`F.normalize`, eps 1e-12).

/// The maxima of `heat` (`h x w`) above `threshold`, as raster indices.
pub(crate) fn maxima(heat: &[f32], (h, w): (usize, usize), window: usize, threshold: f32) -> Vec<usize> {
    let (before, after) = ((window - 1) / 2, window / 2);
    let mut out = Vec::new();
    if h < window || w < window {
        return out;
    }
    for y in before..h - after {
        for x in before..w - after {
            let v = heat[y * w + x];
            if v.is_nan() || v <= threshold {
                continue;
            }
            let strict = (y - before..=y + after).all(|yy| {
                let row = &heat[yy * w..(yy + 1) * w];
                (x - before..=x + after).all(|xx| (yy == y && xx == x) || v > row[xx])
            });
            if strict {
                out.push(y * w + x);
            }
        }
    }
    out
}

/// The cut to `n` of candidates in raster order with their scores: the `n` best (ties at the
/// `n`-th score in raster order), kept in raster order; all of them when `n` or fewer.
pub(crate) fn cut(cands: &[usize], scores: &[f32], n: Option<usize>) -> Vec<usize> {
    match n {
        Some(n) if cands.len() > n => {
            let mut order: Vec<usize> = (0..cands.len()).collect();
            // stable: equal scores stay in raster order
            order.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]));
            order.truncate(n);
            order.sort_unstable();
            order
        }
        _ => (0..cands.len()).collect(),
    }
}

/// `F.normalize(desc, dim=-1)` of one descriptor in place: `x / max(|x|, 1e-12)`.
pub(crate) fn normalize(row: &mut [f32]) {
    let norm = row.iter().map(|&v| v as f64 * v as f64).sum::<f64>().sqrt().max(1e-12) as f32;
    row.iter_mut().for_each(|v| *v /= norm);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strict_maxima_only_away_from_the_border() {
        let (h, w) = (7, 7);
        let mut heat = vec![0.0f32; h * w];
        heat[3 * w + 3] = 1.0; // a maximum
        heat[0] = 2.0; // in the border strip (never a keypoint) and outside (3, 3)'s window
        assert_eq!(maxima(&heat, (h, w), 5, 0.0), vec![3 * w + 3]);
        heat[2 * w + 2] = 1.0; // a tie inside the window: neither is a strict maximum
        assert!(maxima(&heat, (h, w), 5, 0.0).is_empty());
    }

    #[test]
    fn cut_keeps_the_best_in_raster_order_ties_first_come() {
        let cands = [10, 11, 12, 13];
        let scores = [0.5, 0.9, 0.5, 0.7];
        assert_eq!(cut(&cands, &scores, Some(3)), vec![0, 1, 3]);
        assert_eq!(cut(&cands, &scores, Some(4)), vec![0, 1, 2, 3]);
        assert_eq!(cut(&cands, &scores, None).len(), 4);
    }
}
