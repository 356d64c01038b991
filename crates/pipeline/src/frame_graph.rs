//! One frame's graph, as batch (`associate`) and online (`online`) both build
//! it (docs/METHOD.md §9.1): each camera pair's scores as the clustering takes
//! them (the pair's own answer respected, bounded below by the floor), and the
//! ground position fused from a group's views. Kept apart from both so that
//! neither imports the other for it.

use mvassoc_assoc::ground::GroundModel;
use mvassoc_assoc::multiview::respect_pair_answer;
use mvassoc_assoc::AffinityMatrix;
use mvassoc_geometry::{Camera, PixelBox, WorldPoint};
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

/// How far from a several-view group's projected foot a one-view box's foot
/// may be to join that group, in units of the box's width (across) and
/// height (up and down): see [`attach_fragments`]. At 0.5 the projection
/// falls inside the box's columns and within half its height of its bottom.
/// Chosen among 0.25, 0.5, 0.75 and 1 on seeds 3-8, measured on seeds 11-16
/// (BENCHMARKS.md, "Lone boxes joined").
pub const ATTACH_TOLERANCE: f64 = 0.5;

/// A one-view group whose box stands where a group of several other views
/// puts its person joins that group (docs/METHOD.md §9.1). The clustering
/// leaves a box alone when its pair scores fall below the floor in every
/// pair (a cut box, a foot hidden behind someone, an edge of the image);
/// the tracker then sees one person as two, and the one-view fragment takes
/// or gives away an identity. A group's fused ground position projected
/// into view `k` is where its box should stand there: the fragment joins
/// when its foot (bottom-centre) is within `tol` box widths across and
/// `tol` box heights up or down of that projection, the group has no box in
/// `k`, and the match is unique both ways (one group for the fragment, one
/// fragment of view `k` for the group); an ambiguous fragment stays alone.
/// Groups emptied by joining are removed, with their positions.
pub fn attach_fragments<'a>(
    members: &mut Vec<Vec<(usize, usize)>>,
    positions: &mut Vec<Option<[f64; 2]>>,
    camera: impl Fn(usize) -> &'a Camera,
    view_box: impl Fn(usize, usize) -> &'a PixelBox,
    tol: f64,
) {
    if tol <= 0.0 {
        return;
    }
    // Each fragment's candidate groups, from the positions before any join.
    let candidates: Vec<(usize, Vec<usize>)> = (0..members.len())
        .filter(|&l| members[l].len() == 1)
        .map(|l| {
            let (k, i) = members[l][0];
            let b = view_box(k, i);
            let (w, h) = (b.xmax - b.xmin, b.ymax - b.ymin);
            let foot = b.bottom_centre();
            let hits = (0..members.len())
                .filter(|&g| members[g].len() >= 2 && members[g].iter().all(|m| m.0 != k))
                .filter(|&g| {
                    let Some(x) = positions[g] else { return false };
                    let Some(p) = camera(k).project(&WorldPoint::new(x[0], x[1], 0.0)) else { return false };
                    (p.x - foot.x).abs() <= tol * w && (p.y - foot.y).abs() <= tol * h
                })
                .collect();
            (l, hits)
        })
        .collect();
    let joins: Vec<(usize, usize)> = candidates
        .iter()
        .filter_map(|(l, hits)| match hits[..] {
            [g] => Some((*l, g)),
            _ => None,
        })
        .collect();
    let view_of = |l: usize| members[l][0].0;
    let unique: Vec<(usize, usize)> = joins
        .iter()
        .copied()
        .filter(|&(l, g)| joins.iter().filter(|&&(l2, g2)| g2 == g && view_of(l2) == view_of(l)).count() == 1)
        .collect();
    for &(l, g) in &unique {
        let m = members[l][0];
        members[g].push(m);
        members[l].clear();
    }
    let mut kept = members.iter().map(|m| !m.is_empty()).collect::<Vec<_>>().into_iter();
    positions.retain(|_| kept.next().unwrap_or(true));
    members.retain(|m| !m.is_empty());
}

/// Each group's ground position ([`fused_ground`]) once the lone boxes have
/// joined the groups that put their person where they stand
/// ([`attach_fragments`]): what batch and online both give the tracker, so
/// that they build the same frame. `members`: per group, its boxes as
/// (camera position, box index).
pub fn ground_groups<'a>(
    members: &mut Vec<Vec<(usize, usize)>>,
    camera: impl Fn(usize) -> &'a Camera + Copy,
    view_box: impl Fn(usize, usize) -> &'a PixelBox + Copy,
    model: &GroundModel,
) -> Vec<Option<[f64; 2]>> {
    let mut positions: Vec<Option<[f64; 2]>> = members.iter().map(|m| fused_ground(m.iter().map(|&(k, i)| (camera(k), view_box(k, i))), model)).collect();
    attach_fragments(members, &mut positions, camera, view_box, ATTACH_TOLERANCE);
    positions
}

#[cfg(test)]
mod tests {
    use super::*;
    use mvassoc_geometry::ImageSize;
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

    #[test]
    fn a_lone_box_where_a_group_puts_its_person_joins_it_unless_ambiguous() {
        let k = Matrix3::new(1000.0, 0.0, 960.0, 0.0, 1000.0, 540.0, 0.0, 0.0, 1.0);
        let size = ImageSize::new(1920, 1080);
        let centre = WorldPoint::new(0.0, 1500.0, 0.0);
        let cams = [
            Camera::look_at(k, WorldPoint::new(0.0, -500.0, 300.0), centre, size).unwrap(),
            Camera::look_at(k, WorldPoint::new(2000.0, 1500.0, 300.0), centre, size).unwrap(),
            Camera::look_at(k, WorldPoint::new(-2000.0, 1500.0, 300.0), centre, size).unwrap(),
        ];
        let (p, q) = (WorldPoint::new(0.0, 1500.0, 0.0), WorldPoint::new(300.0, 1200.0, 0.0));
        // Boxes per camera: 0 and 1 see p and q, camera 2 sees boxes built by each case.
        let seen = |cam: &Camera| vec![box_at(cam, &p, 90.0, 0.0), box_at(cam, &q, 90.0, 0.0)];
        let run = |third: Vec<PixelBox>, groups: Vec<Vec<(usize, usize)>>| {
            let boxes = [seen(&cams[0]), seen(&cams[1]), third];
            let model = GroundModel::default();
            let mut members = groups;
            let mut positions: Vec<Option<[f64; 2]>> = members.iter().map(|m| fused_ground(m.iter().map(|&(c, i)| (&cams[c], &boxes[c][i])), &model)).collect();
            attach_fragments(&mut members, &mut positions, |c| &cams[c], |c, i| &boxes[c][i], ATTACH_TOLERANCE);
            assert_eq!(members.len(), positions.len());
            members
        };
        let two_groups = vec![vec![(0, 0), (1, 0)], vec![(0, 1), (1, 1)]];
        // Camera 2's box of p, its foot 10 px low: it joins p's group.
        let mut g = two_groups.clone();
        g.push(vec![(2, 0)]);
        assert_eq!(run(vec![box_at(&cams[2], &p, 90.0, 10.0)], g.clone()), vec![vec![(0, 0), (1, 0), (2, 0)], vec![(0, 1), (1, 1)]]);
        // Its foot 60 px (2/3 of its height) low: no group puts a person there.
        assert_eq!(run(vec![box_at(&cams[2], &p, 90.0, 60.0)], g.clone()), g);
        // A group that has a box in camera 2 already takes no other.
        let mut full = vec![vec![(0, 0), (1, 0), (2, 1)], vec![(0, 1), (1, 1)], vec![(2, 0)]];
        let third = vec![box_at(&cams[2], &p, 90.0, 0.0), box_at(&cams[2], &p, 90.0, 5.0)];
        assert_eq!(run(third.clone(), full.clone()), full);
        // Two lone boxes of camera 2 at p's place: ambiguous, both stay alone.
        full[0].pop();
        full.push(vec![(2, 1)]);
        assert_eq!(run(third, full.clone()), full);
        // One lone box where two groups' people stand close together (both
        // within the tolerance): ambiguous, it stays alone.
        let near = WorldPoint::new(5.0, 1500.0, 0.0);
        let cams2 = &cams;
        let boxes = [
            vec![box_at(&cams2[0], &p, 90.0, 0.0), box_at(&cams2[0], &near, 90.0, 0.0)],
            vec![box_at(&cams2[1], &p, 90.0, 0.0), box_at(&cams2[1], &near, 90.0, 0.0)],
            vec![box_at(&cams2[2], &p, 90.0, 0.0)],
        ];
        let model = GroundModel::default();
        let mut members = g;
        let mut positions: Vec<Option<[f64; 2]>> = members.iter().map(|m| fused_ground(m.iter().map(|&(c, i)| (&cams2[c], &boxes[c][i])), &model)).collect();
        let before = members.clone();
        attach_fragments(&mut members, &mut positions, |c| &cams2[c], |c, i| &boxes[c][i], ATTACH_TOLERANCE);
        assert_eq!(members, before);
        // A tolerance of 0 turns the join off.
        let mut members = before.clone();
        attach_fragments(&mut members, &mut positions, |c| &cams2[c], |c, i| &boxes[c][i], 0.0);
        assert_eq!(members, before);
    }
}
