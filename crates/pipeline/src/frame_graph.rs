//! One frame's graph, as batch (`associate`) and online (`online`) both build
//! it (docs/METHOD.md §9.1): each camera pair's scores as the clustering takes
//! them (the pair's own answer respected, bounded below by the floor), and the
//! ground position fused from a group's views. Kept apart from both so that
//! neither imports the other for it.

use mvassoc_assoc::ground::GroundModel;
use mvassoc_assoc::multiview::respect_pair_answer;
use mvassoc_assoc::AffinityMatrix;
use mvassoc_geometry::{Camera, PixelBox};
use nalgebra::{Matrix2, Vector2};

/// The lowest score one camera pair may give a box pair in the clustering,
/// in units of the gate's maximum score `g²/2` (4.5 at the default gate 3):
/// one pair's disagreement counts at most half of one pair's full agreement.
/// This is the log-likelihood ratio of a model in which a pair of the same
/// person looks like two different people with a probability of about 10 %
/// (`ln 0.1 ≈ −2.3`: a cut box, a foot hidden behind someone, a pair whose
/// geometry is off). Without a floor one pair outside the gate (score down
/// to −10⁶) vetoes a person that five other views agree on. Measured on the
/// synthetic scenes of seeds 0-2 (12 frames, 20 people, geometric): floors of
/// 0.5, 1, 2 and 4 gave pooled F1 100/100/99.87, 99.94/100/99.87,
/// 99.26/99.68/99.87 and 99.26/98.93/99.87 %; docs/METHOD.md §9.1.
pub const FLOOR_IN_MAX_SCORES: f64 = 0.5;

/// The scores of a robust method's log-likelihood ratios `s` under a
/// gate of `gate` standard deviations: the pair's own answer (what
/// `PreparedPair::associate_with` does with these scores, without computing
/// them twice) and the clustering's edges. The online associator scores its
/// pairs with this too, so batch and live build the same graph.
pub fn robust_edges(s: AffinityMatrix, gate: f64, exclusive: bool) -> (AffinityMatrix, Vec<(usize, usize)>) {
    let alone: Vec<(usize, usize)> = mvassoc_assoc::assign_with_unmatched(&s, &vec![0.0; s.rows()], &vec![0.0; s.cols()])
        .expect("scores are finite")
        .into_iter()
        .map(|x| (x.i, x.j))
        .collect();
    (clustering_edges(s, -FLOOR_IN_MAX_SCORES * 0.5 * gate * gate, &alone, exclusive), alone)
}

/// A pair's scores as the clustering takes them: when `exclusive` capped at 0
/// where the pair's own answer gives either box to another, then bounded below
/// by `floor`.
pub fn clustering_edges(s: AffinityMatrix, floor: f64, alone: &[(usize, usize)], exclusive: bool) -> AffinityMatrix {
    let s = if exclusive { respect_pair_answer(&s, alone) } else { s };
    AffinityMatrix::from_fn(s.rows(), s.cols(), |i, j| s.get(i, j).max(floor))
}

/// The ground position of a group: each foot (bottom-centre of a box, native
/// pixels) back-projected to the ground (Z = 0) by its camera, with the
/// pixel variance of the ground model (`(f θ)² + (κ h)²`, docs/METHOD.md §6.1)
/// carried onto the ground through the back-projection's Jacobian, then
/// fused by the information-weighted mean `(Σ Σᵢ⁻¹)⁻¹ Σ Σᵢ⁻¹ xᵢ`. A far foot's
/// ground error is long along its camera's viewing direction and short
/// across it, so views from different directions pin each other's depth
/// (an isotropic weight per view would let one view's depth error through).
/// One box: its own back-projected foot.
pub fn fused_ground<'a>(views: impl IntoIterator<Item = (&'a Camera, &'a PixelBox)>, model: &GroundModel) -> Option<[f64; 2]> {
    let mut information = Matrix2::zeros();
    let mut weighted = Vector2::zeros();
    for (cam, b) in views {
        let foot = b.bottom_centre();
        let Some((w, j)) = cam.back_project_to_plane_with_jacobian(&foot, 0.0) else { continue };
        let f = 0.5 * (cam.k[(0, 0)] + cam.k[(1, 1)]);
        let h = (b.ymax - b.ymin).max(1.0);
        let px2 = (f * model.angle_deg.to_radians()).powi(2) + (model.relative * h).powi(2);
        let Some(inv) = (j * j.transpose() * px2).try_inverse() else { continue };
        if !inv.iter().all(|v| v.is_finite()) {
            continue;
        }
        information += inv;
        weighted += inv * Vector2::new(w.x, w.y);
    }
    let x = information.try_inverse()? * weighted;
    (x.x.is_finite() && x.y.is_finite()).then_some([x.x, x.y])
}

#[cfg(test)]
mod tests {
    use super::*;
    use mvassoc_geometry::{ImageSize, WorldPoint};
    use nalgebra::Matrix3;

    /// A person's box of `h` pixels standing on the foot pixel of `w` in `cam`, the foot moved down by `dv` pixels.
    fn box_at(cam: &Camera, w: &WorldPoint, h: f64, dv: f64) -> PixelBox {
        let p = cam.project(w).unwrap();
        PixelBox { xmin: p.x - 0.2 * h, ymin: p.y + dv - h, xmax: p.x + 0.2 * h, ymax: p.y + dv }
    }

    #[test]
    fn fused_ground_lets_each_view_fix_the_others_depth() {
        let k = Matrix3::new(1000.0, 0.0, 960.0, 0.0, 1000.0, 540.0, 0.0, 0.0, 1.0);
        let size = ImageSize::new(1920, 1080);
        let foot = WorldPoint::new(0.0, 1500.0, 0.0);
        // Two cameras 3 m up, 20 m from the person, at right angles: each sees
        // the ground at a grazing angle, so a pixel of foot error in one is
        // metres along its own viewing direction and centimetres across it.
        let a = Camera::look_at(k, WorldPoint::new(0.0, -500.0, 300.0), foot, size).unwrap();
        let b = Camera::look_at(k, WorldPoint::new(2000.0, 1500.0, 300.0), foot, size).unwrap();
        let model = GroundModel::default();
        let err = |x: [f64; 2]| (x[0] - foot.x).hypot(x[1] - foot.y);

        // Exact feet: the person's position, from one view or both.
        let (ba, bb) = (box_at(&a, &foot, 90.0, 0.0), box_at(&b, &foot, 90.0, 0.0));
        assert!(err(fused_ground([(&a, &ba), (&b, &bb)], &model).unwrap()) < 1e-6);
        // One view: its own back-projected foot, whatever the model.
        let off = box_at(&a, &foot, 90.0, 3.0);
        let alone = a.back_project_to_plane(&off.bottom_centre(), 0.0).unwrap();
        assert_eq!(fused_ground([(&a, &off)], &model), Some([alone.x, alone.y]));
        let alone_error = err([alone.x, alone.y]);
        assert!(alone_error > 30.0, "3 px at a grazing angle is {alone_error} cm");
        // A's foot 3 px off, B's exact: B's view pins A's depth. Averaging the
        // two positions with one weight per view (as before this fusion) would
        // leave about half of A's error.
        let fused = err(fused_ground([(&a, &off), (&b, &bb)], &model).unwrap());
        assert!(fused < 0.05 * alone_error, "fused {fused} cm, A alone {alone_error} cm");
        // No view with a ground point: no position.
        let sky = PixelBox { xmin: 900.0, ymin: -900.0, xmax: 1000.0, ymax: -800.0 };
        assert_eq!(fused_ground([(&a, &sky)], &model), None);
    }
}
