//! All cameras at once (docs/METHOD.md §9.1): one frame's boxes of every view
//! grouped into persons, each person holding at most one box per camera,
//! from the pairwise scores of every overlapping camera pair.
//!
//! The problem is constrained correlation clustering: find the partition of
//! the boxes that maximises the sum of the pairwise scores inside the groups
//! (a score is a log-likelihood ratio "same person" against "not", so the
//! partition of largest total is the most likely one when the pairs are
//! independent), subject to the cannot-link constraint that two boxes of the
//! same camera are never in one group. A partition is an equivalence
//! relation, so the result is cycle-consistent by construction (if a↔b and
//! b↔c then a↔c), which independent pairwise assignments are not.
//!
//! It is NP-hard in general; we follow the greedy additive edge contraction
//! (GAEC) of Keuper et al., "Efficient Decomposition of Image and Mesh Graphs
//! by Lifted Multicuts" (ICCV 2015, §4): repeatedly merge the two groups whose
//! summed scores between them are largest and positive, here only when their
//! cameras are disjoint; then a local search in the spirit of their
//! Kernighan-Lin refinement, restricted to the moves that keep the
//! constraint: move one box to another group (or alone), or swap two boxes of
//! the same camera between groups, while the total improves.
//!
//! The product passes each camera pair's scores through
//! [`respect_pair_answer`] before adding them to the graph: the sum alone
//! counts a group's shared evidence once per pair and would let a box near
//! two persons join the one seen in more views.
//!
//! Hand-written: the crates for correlation clustering we know of neither
//! take cannot-link constraints nor work on sparse graphs of this size.

use std::cmp::Ordering;
use std::collections::{BinaryHeap, HashMap};

use crate::AffinityMatrix;

/// One frame's association graph: nodes are boxes (each of one camera),
/// weighted edges join boxes of cameras that overlap.
#[derive(Clone, Debug, Default)]
pub struct Graph {
    camera: Vec<usize>,
    /// Adjacency: per node, (neighbour, score), one entry per neighbour.
    adj: Vec<Vec<(usize, f64)>>,
}

impl Graph {
    /// A graph of boxes whose cameras are `camera[node]` (any numbering).
    pub fn new(camera: Vec<usize>) -> Self {
        let n = camera.len();
        Self { camera, adj: vec![Vec::new(); n] }
    }

    /// Number of boxes.
    pub fn len(&self) -> usize {
        self.camera.len()
    }

    /// Whether there is no box.
    pub fn is_empty(&self) -> bool {
        self.camera.is_empty()
    }

    /// The camera of node `u`.
    pub fn camera(&self, u: usize) -> usize {
        self.camera[u]
    }

    /// Adds the score of the pair (u, v) (boxes of different cameras; a
    /// second call for the same pair adds to it). Non-finite scores are
    /// refused by the caller's contract: NaN would poison every sum, so it
    /// is treated as 0 (no evidence) here.
    pub fn add_edge(&mut self, u: usize, v: usize, score: f64) {
        assert!(u != v && self.camera[u] != self.camera[v], "edges join boxes of different cameras");
        let s = if score.is_nan() { 0.0 } else { score };
        if let Some(e) = self.adj[u].iter_mut().find(|e| e.0 == v) {
            e.1 += s;
            let e = self.adj[v].iter_mut().find(|e| e.0 == u).expect("symmetric");
            e.1 += s;
        } else {
            self.adj[u].push((v, s));
            self.adj[v].push((u, s));
        }
    }

    /// The score of the pair (u, v), 0 without an edge.
    pub fn score(&self, u: usize, v: usize) -> f64 {
        self.adj[u].iter().find(|e| e.0 == v).map_or(0.0, |e| e.1)
    }

    /// The total score inside the groups of `labels` (the objective).
    pub fn objective(&self, labels: &[usize]) -> f64 {
        let mut total = 0.0;
        for (u, nb) in self.adj.iter().enumerate() {
            for &(v, s) in nb {
                if u < v && labels[u] == labels[v] {
                    total += s;
                }
            }
        }
        total
    }
}

/// One camera pair's scores for the clustering, made to respect the pair's
/// own one-to-one answer (docs/METHOD.md §9.1, "each pair's exclusivity"): a
/// box pair (i, j) whose boxes that answer gives to other partners (i to
/// some j' ≠ j, or j to some i' ≠ i) scores at most 0. Box pairs of the
/// answer, and those of boxes it leaves unmatched, keep their scores.
///
/// Why: within one camera pair a box is at most one of the other view's
/// boxes, and the pair's assignment has weighed the rivals; the sum
/// objective does not see that, so a box within the gate of two persons
/// could join the one seen in more views (more pairs, each fair) against
/// what every pair that sees both persons says. Capped at 0, such a pair
/// abstains: it no longer counts for the group its answer rejects, and its
/// evidence against stays. It is not a cannot-link: where the other views
/// agree, a group still overrides one pair's wrong answer.
pub fn respect_pair_answer(scores: &AffinityMatrix, answer: &[(usize, usize)]) -> AffinityMatrix {
    let (rows, cols) = (scores.rows(), scores.cols());
    let mut partner_of_row = vec![None; rows];
    let mut partner_of_col = vec![None; cols];
    for &(i, j) in answer {
        partner_of_row[i] = Some(j);
        partner_of_col[j] = Some(i);
    }
    AffinityMatrix::from_fn(rows, cols, |i, j| {
        let elsewhere = partner_of_row[i].is_some_and(|p| p != j) || partner_of_col[j].is_some_and(|p| p != i);
        let s = scores.get(i, j);
        if elsewhere {
            s.min(0.0)
        } else {
            s
        }
    })
}

/// The group of every node: labels `0..k`, numbered in order of each group's
/// first node. Two nodes of one camera never share a label.
pub fn cluster(g: &Graph) -> Vec<usize> {
    let mut labels = gaec(g);
    local_search(g, &mut labels, 50);
    canonical(&labels)
}

/// Heap entry: the gain of merging groups `a` and `b` at versions `va`, `vb`.
#[derive(PartialEq)]
struct Candidate {
    gain: f64,
    a: usize,
    b: usize,
    va: u32,
    vb: u32,
}

impl Eq for Candidate {}
impl PartialOrd for Candidate {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Candidate {
    fn cmp(&self, o: &Self) -> Ordering {
        // Largest gain first; ties broken by the smaller indices so the
        // result does not depend on the heap's internal order.
        self.gain.total_cmp(&o.gain).then_with(|| (o.a, o.b).cmp(&(self.a, self.b)))
    }
}

/// Greedy additive edge contraction with the cannot-link constraint.
fn gaec(g: &Graph) -> Vec<usize> {
    let n = g.len();
    let mut cams: Vec<Vec<usize>> = (0..n).map(|u| vec![g.camera[u]]).collect();
    let mut members: Vec<Vec<usize>> = (0..n).map(|u| vec![u]).collect();
    let mut adj: Vec<HashMap<usize, f64>> = g.adj.iter().map(|nb| nb.iter().copied().collect()).collect();
    let mut version = vec![0u32; n];
    let mut alive = vec![true; n];
    let mut heap = BinaryHeap::new();
    let disjoint = |x: &[usize], y: &[usize]| x.iter().all(|c| !y.contains(c));
    for (u, nb) in g.adj.iter().enumerate() {
        for &(v, s) in nb {
            if u < v && s > 0.0 {
                heap.push(Candidate { gain: s, a: u, b: v, va: 0, vb: 0 });
            }
        }
    }
    while let Some(c) = heap.pop() {
        if c.gain <= 0.0 {
            break;
        }
        if !alive[c.a] || !alive[c.b] || version[c.a] != c.va || version[c.b] != c.vb {
            continue;
        }
        if !disjoint(&cams[c.a], &cams[c.b]) {
            continue;
        }
        // Merge b into a.
        let (a, b) = (c.a, c.b);
        alive[b] = false;
        let mb = std::mem::take(&mut members[b]);
        members[a].extend(mb);
        let cb = std::mem::take(&mut cams[b]);
        cams[a].extend(cb);
        let nb = std::mem::take(&mut adj[b]);
        adj[a].remove(&b);
        for (k, w) in nb {
            if k == a {
                continue;
            }
            *adj[a].entry(k).or_insert(0.0) += w;
            let wk = adj[k].remove(&b).unwrap_or(0.0);
            *adj[k].entry(a).or_insert(0.0) += wk;
        }
        version[a] += 1;
        for (&k, &w) in &adj[a] {
            if w > 0.0 && alive[k] && disjoint(&cams[a], &cams[k]) {
                let (x, y) = if a < k { (a, k) } else { (k, a) };
                heap.push(Candidate { gain: w, a: x, b: y, va: version[x], vb: version[y] });
            }
        }
    }
    let mut labels = vec![0; n];
    for (k, m) in members.iter().enumerate() {
        for &u in m {
            labels[u] = k;
        }
    }
    labels
}

/// Improves `labels` by single-box moves and same-camera swaps while the
/// objective grows (by more than a rounding margin), for at most `passes`
/// sweeps over the boxes.
fn local_search(g: &Graph, labels: &mut [usize], passes: usize) {
    const EPS: f64 = 1e-9;
    let n = g.len();
    // groups[label][camera] = node, kept in step with labels.
    let mut groups: HashMap<usize, HashMap<usize, usize>> = HashMap::new();
    for (u, &l) in labels.iter().enumerate() {
        groups.entry(l).or_default().insert(g.camera[u], u);
    }
    let mut next_label = labels.iter().copied().max().map_or(0, |m| m + 1);
    // Score of node u with the members of group `l`, leaving out `skip`.
    let with = |labels: &[usize], u: usize, l: usize, skip: usize| -> f64 {
        g.adj[u].iter().filter(|&&(v, _)| v != skip && labels[v] == l).map(|e| e.1).sum()
    };
    for _ in 0..passes {
        let mut improved = false;
        for u in 0..n {
            let src = labels[u];
            let stay = with(labels, u, src, u);
            // Candidate groups: those u has a positive link to.
            let mut cand: Vec<usize> = g.adj[u].iter().filter(|e| e.1 > 0.0).map(|e| labels[e.0]).filter(|&l| l != src).collect();
            cand.sort_unstable();
            cand.dedup();
            let mut best: Option<(f64, usize, Option<usize>)> = None;
            // Alone.
            if -stay > EPS {
                best = Some((-stay, usize::MAX, None));
            }
            for l in cand {
                let to = with(labels, u, l, usize::MAX);
                match groups[&l].get(&g.camera[u]).copied() {
                    None => {
                        let d = to - stay;
                        if d > EPS && best.is_none_or(|b| d > b.0) {
                            best = Some((d, l, None));
                        }
                    }
                    Some(w) => {
                        // Swap u and w: u leaves src for l (minus its link to w),
                        // w leaves l for src (without u).
                        let d = (to - g.score(u, w)) - stay + with(labels, w, src, u) - with(labels, w, l, w);
                        if d > EPS && best.is_none_or(|b| d > b.0) {
                            best = Some((d, l, Some(w)));
                        }
                    }
                }
            }
            let Some((_, l, swap)) = best else { continue };
            improved = true;
            let cam = g.camera[u];
            let l = if l == usize::MAX {
                next_label += 1;
                next_label - 1
            } else {
                l
            };
            groups.get_mut(&src).expect("group of u").remove(&cam);
            if let Some(w) = swap {
                groups.get_mut(&l).expect("target").remove(&cam);
                groups.get_mut(&src).expect("source").insert(cam, w);
                labels[w] = src;
            }
            groups.entry(l).or_default().insert(cam, u);
            labels[u] = l;
        }
        if !improved {
            break;
        }
    }
}

/// Relabels to `0..k` in order of first appearance.
fn canonical(labels: &[usize]) -> Vec<usize> {
    let mut map = HashMap::new();
    labels
        .iter()
        .map(|&l| {
            let k = map.len();
            *map.entry(l).or_insert(k)
        })
        .collect()
}

/// Whether three pairwise assignments between cameras a, b, c are
/// cycle-inconsistent: some box i of a is paired with j of b, j with k of c,
/// but i is not paired with k (in either direction of the cycle). Pairs are
/// `(box of the first camera, box of the second)`.
pub fn cycle_inconsistent(ab: &[(usize, usize)], bc: &[(usize, usize)], ac: &[(usize, usize)]) -> bool {
    let ab: HashMap<usize, usize> = ab.iter().copied().collect();
    let bc: HashMap<usize, usize> = bc.iter().copied().collect();
    let ac: HashMap<usize, usize> = ac.iter().copied().collect();
    let ca: HashMap<usize, usize> = ac.iter().map(|(&i, &k)| (k, i)).collect();
    let ba: HashMap<usize, usize> = ab.iter().map(|(&i, &j)| (j, i)).collect();
    let cb: HashMap<usize, usize> = bc.iter().map(|(&j, &k)| (k, j)).collect();
    // a→b→c must equal a→c, b→c→a must equal b→a, c→a→b must equal c→b,
    // wherever the two-step path exists.
    let two_step = |x: &HashMap<usize, usize>, y: &HashMap<usize, usize>, direct: &HashMap<usize, usize>| {
        x.iter().any(|(i, j)| y.get(j).is_some_and(|k| direct.get(i) != Some(k)))
    };
    two_step(&ab, &bc, &ac) || two_step(&bc, &ca, &ba) || two_step(&ca, &ab, &cb)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// Best partition by brute force over all set partitions (small n).
    fn brute_force(g: &Graph) -> f64 {
        fn rec(g: &Graph, u: usize, labels: &mut Vec<usize>, k: usize, best: &mut f64) {
            if u == g.len() {
                *best = best.max(g.objective(labels));
                return;
            }
            for l in 0..=k {
                if (0..u).any(|v| labels[v] == l && g.camera(v) == g.camera(u)) {
                    continue;
                }
                labels[u] = l;
                rec(g, u + 1, labels, k.max(l + 1), best);
            }
        }
        let mut best = f64::NEG_INFINITY;
        rec(g, 0, &mut vec![0; g.len()], 0, &mut best);
        best
    }

    #[test]
    fn resolves_a_pairwise_cycle_conflict() {
        // Cameras 0, 1, 2; boxes: a0 a1 (cam 0), b0 b1 (cam 1), c0 c1 (cam 2).
        // Persons: P = {a0, b0, c0}, Q = {a1, b1, c1}. The (b, c) pair alone is
        // confused: it prefers b0-c1 slightly, so pairwise Hungarian pairs
        // a0-b0, a0-c0 and b0-c1: a cycle-inconsistent triplet.
        let mut g = Graph::new(vec![0, 0, 1, 1, 2, 2]);
        let (a0, a1, b0, b1, c0, c1) = (0, 1, 2, 3, 4, 5);
        g.add_edge(a0, b0, 4.0);
        g.add_edge(a1, b1, 4.0);
        g.add_edge(a0, b1, -5.0);
        g.add_edge(a1, b0, -5.0);
        g.add_edge(a0, c0, 4.0);
        g.add_edge(a1, c1, 4.0);
        g.add_edge(a0, c1, -5.0);
        g.add_edge(a1, c0, -5.0);
        g.add_edge(b0, c1, 1.0);
        g.add_edge(b1, c0, 1.0);
        g.add_edge(b0, c0, 0.5);
        g.add_edge(b1, c1, 0.5);
        // The pairwise answers.
        let pairwise_bc = crate::assign_with_unmatched(
            &crate::AffinityMatrix::from_row_major(2, 2, vec![0.5, 1.0, 1.0, 0.5]),
            &[0.0; 2],
            &[0.0; 2],
        )
        .unwrap();
        let bc: Vec<(usize, usize)> = pairwise_bc.iter().map(|x| (x.i, x.j)).collect();
        assert_eq!(bc, vec![(0, 1), (1, 0)]);
        assert!(cycle_inconsistent(&[(0, 0), (1, 1)], &bc, &[(0, 0), (1, 1)]));
        // The multi-view answer: the two persons.
        let labels = cluster(&g);
        assert_eq!(labels, vec![0, 1, 0, 1, 0, 1]);
        assert!(!cycle_inconsistent(&[(0, 0), (1, 1)], &[(0, 0), (1, 1)], &[(0, 0), (1, 1)]));
    }

    /// Adds one camera pair's matrix of scores to `g` as the product does:
    /// the pair's own answer respected (or not), then the floor.
    fn add_pair(g: &mut Graph, rows: &[usize], cols: &[usize], s: &AffinityMatrix, floor: f64, exclusive: bool) {
        let answer: Vec<(usize, usize)> =
            crate::assign_with_unmatched(s, &vec![0.0; s.rows()], &vec![0.0; s.cols()]).unwrap().iter().map(|x| (x.i, x.j)).collect();
        let s = if exclusive { respect_pair_answer(s, &answer) } else { s.clone() };
        for (i, &u) in rows.iter().enumerate() {
            for (j, &v) in cols.iter().enumerate() {
                g.add_edge(u, v, s.get(i, j).max(floor));
            }
        }
    }

    #[test]
    fn respect_pair_answer_caps_only_the_pairs_the_answer_contradicts() {
        // Rows r0 r1 r2, columns c0 c1; the answer pairs r0-c1; r2 and c0 are unmatched.
        let s = AffinityMatrix::from_row_major(3, 2, vec![2.0, 4.0, 1.5, 3.0, 0.5, -1.0]);
        let capped = respect_pair_answer(&s, &[(0, 1)]);
        // r0-c0: r0 is given to c1; r1-c1: c1 is given to r0 (r2-c1 too, already below 0).
        assert_eq!(capped.as_slice(), &[0.0, 4.0, 1.5, 0.0, 0.5, -1.0]);
        // Without an answer nothing changes.
        assert_eq!(respect_pair_answer(&s, &[]), s);
    }

    #[test]
    fn a_box_near_two_persons_follows_the_pairs_that_see_both() {
        // The failure of the sum objective (seed 7, frame 40 of the benchmarks): box x
        // (camera 0) is person Q, seen also in cameras 1 and 2. Person P, 1 m behind Q
        // along camera 0's ray and without a box there, is seen in cameras 1-4. x fits
        // Q well (4.0) and P fairly (2.5, depth along the ray poorly known), so four
        // fair scores outweigh two good ones. The pairs (0, 1) and (0, 2) see both
        // persons and give x to Q, so x's scores with P there count 0: 2 x 2.5 < 2 x 4.0.
        let floor = -2.25;
        let cams = vec![0, 1, 1, 2, 2, 3, 4];
        let (x, q1, p1, q2, p2, p3, p4) = (0, 1, 2, 3, 4, 5, 6);
        let build = |exclusive: bool| {
            let mut g = Graph::new(cams.clone());
            // Camera 0 against cameras 1 and 2 (columns Q, P), then 3 and 4 (P only).
            let s = AffinityMatrix::from_row_major(1, 2, vec![4.0, 2.5]);
            add_pair(&mut g, &[x], &[q1, p1], &s, floor, exclusive);
            add_pair(&mut g, &[x], &[q2, p2], &s, floor, exclusive);
            let s = AffinityMatrix::from_row_major(1, 1, vec![2.5]);
            add_pair(&mut g, &[x], &[p3], &s, floor, exclusive);
            add_pair(&mut g, &[x], &[p4], &s, floor, exclusive);
            // Cameras 1 and 2 (rows and columns Q, P): the persons apart.
            let s = AffinityMatrix::from_row_major(2, 2, vec![4.5, -9.0, -9.0, 4.5]);
            add_pair(&mut g, &[q1, p1], &[q2, p2], &s, floor, exclusive);
            // P's views agree with each other.
            for (a, b) in [(p1, p3), (p1, p4), (p2, p3), (p2, p4), (p3, p4)] {
                let s = AffinityMatrix::from_row_major(1, 1, vec![4.5]);
                add_pair(&mut g, &[a], &[b], &s, floor, exclusive);
            }
            // Q against P's boxes in cameras 3 and 4: far apart.
            for (a, b) in [(q1, p3), (q1, p4), (q2, p3), (q2, p4)] {
                let s = AffinityMatrix::from_row_major(1, 1, vec![-9.0]);
                add_pair(&mut g, &[a], &[b], &s, floor, exclusive);
            }
            g
        };
        // The sum alone: x joins P (4 x 2.5 > 2 x 4.0).
        let labels = cluster(&build(false));
        assert_eq!(labels[x], labels[p1]);
        // With each pair's answer respected: x is Q.
        let labels = cluster(&build(true));
        assert_eq!(labels, vec![0, 0, 1, 0, 1, 1, 1]);
    }

    #[test]
    fn other_views_still_override_one_pairs_wrong_answer() {
        // resolves_a_pairwise_cycle_conflict's scene, built as the product builds it,
        // with the (b, c) pair confidently wrong: alone it pairs b0-c1 and b1-c0 (3.0)
        // over the true b0-c0 and b1-c1 (2.5), which are then capped at 0; the four
        // good links of (a, b) and (a, c) still make the two persons.
        let floor = -2.25;
        let mut g = Graph::new(vec![0, 0, 1, 1, 2, 2]);
        let (a, b, c) = ([0, 1], [2, 3], [4, 5]);
        let good = AffinityMatrix::from_row_major(2, 2, vec![4.0, -5.0, -5.0, 4.0]);
        add_pair(&mut g, &a, &b, &good, floor, true);
        add_pair(&mut g, &a, &c, &good, floor, true);
        add_pair(&mut g, &b, &c, &AffinityMatrix::from_row_major(2, 2, vec![2.5, 3.0, 3.0, 2.5]), floor, true);
        assert_eq!((g.score(2, 4), g.score(2, 5)), (0.0, 3.0));
        assert_eq!(cluster(&g), vec![0, 1, 0, 1, 0, 1]);
    }

    #[test]
    fn a_box_seen_once_stays_alone_and_negative_links_split() {
        // a0 and b0 agree; c0 disagrees with both; d0 (cam 3) has no edge.
        let mut g = Graph::new(vec![0, 1, 2, 3]);
        g.add_edge(0, 1, 3.0);
        g.add_edge(0, 2, -2.0);
        g.add_edge(1, 2, -2.0);
        assert_eq!(cluster(&g), vec![0, 0, 1, 2]);
    }

    #[test]
    fn never_puts_two_boxes_of_one_camera_together() {
        // Two boxes of camera 0 both strongly like b0: only one can have it.
        let mut g = Graph::new(vec![0, 0, 1]);
        g.add_edge(0, 2, 5.0);
        g.add_edge(1, 2, 4.0);
        assert_eq!(cluster(&g), vec![0, 1, 0]);
    }

    #[test]
    fn local_search_repairs_a_greedy_mistake() {
        // GAEC merges the largest edge a0-b0 (6) first; then c0 (links a0 +4,
        // b0 -5) and c... The optimum keeps a0 with b1 and c0 instead.
        let mut g = Graph::new(vec![0, 1, 1, 2]);
        let (a0, b0, b1, c0) = (0, 1, 2, 3);
        g.add_edge(a0, b0, 6.0);
        g.add_edge(a0, b1, 5.0);
        g.add_edge(a0, c0, 4.0);
        g.add_edge(b0, c0, -8.0);
        g.add_edge(b1, c0, 3.0);
        // Optimum: {a0, b1, c0} = 5 + 4 + 3 = 12 > {a0, b0} + {b1, c0} = 9.
        let labels = cluster(&g);
        assert!((g.objective(&labels) - brute_force(&g)).abs() < 1e-12, "{labels:?}");
        assert_eq!(labels[a0], labels[b1]);
        assert_eq!(labels[a0], labels[c0]);
    }

    #[test]
    fn near_optimal_on_random_small_graphs_and_always_feasible() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let (mut optimal, mut total_gap) = (0, 0.0);
        let cases = 300;
        for _ in 0..cases {
            let n = rng.random_range(2..=8);
            let cams: Vec<usize> = (0..n).map(|_| rng.random_range(0..4)).collect();
            let mut g = Graph::new(cams.clone());
            for u in 0..n {
                for v in u + 1..n {
                    if cams[u] != cams[v] && rng.random_bool(0.8) {
                        g.add_edge(u, v, rng.random_range(-6.0..5.0));
                    }
                }
            }
            let labels = cluster(&g);
            for u in 0..n {
                for v in u + 1..n {
                    assert!(!(labels[u] == labels[v] && cams[u] == cams[v]), "constraint broken");
                }
            }
            let best = brute_force(&g);
            let got = g.objective(&labels);
            assert!(got <= best + 1e-9);
            if got >= best - 1e-9 {
                optimal += 1;
            }
            total_gap += best - got;
        }
        // Greedy plus local search is a heuristic: it must find the optimum on
        // most small cases and stay close on the rest.
        assert!(optimal as f64 >= 0.9 * cases as f64, "optimal on {optimal} of {cases}");
        assert!(total_gap / (cases as f64) < 0.3, "mean gap {}", total_gap / cases as f64);
    }

    #[test]
    fn cycle_check_sees_every_direction() {
        // Consistent.
        assert!(!cycle_inconsistent(&[(0, 1)], &[(1, 2)], &[(0, 2)]));
        // a→b→c exists, a→c missing.
        assert!(cycle_inconsistent(&[(0, 1)], &[(1, 2)], &[]));
        // a→c and c... b→c→a exists (b1→c2→a0) but b1's a-partner is absent.
        assert!(cycle_inconsistent(&[], &[(1, 2)], &[(0, 2)]));
        // Only one link: nothing to contradict.
        assert!(!cycle_inconsistent(&[(0, 1)], &[], &[]));
    }
}
