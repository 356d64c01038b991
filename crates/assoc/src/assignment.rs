use crate::AffinityMatrix;

/// One assigned pair of boxes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Assignment {
    /// Box index in view a.
    pub i: usize,
    /// Box index in view b.
    pub j: usize,
    /// The matrix entry of the pair: the affinity for [`assign`], the score
    /// (not the gain) for [`assign_with_unmatched`].
    pub affinity: f64,
}

/// Why an assignment could not be computed.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum AssignError {
    /// The entry at (row, column), 0-based, is NaN or infinite: the
    /// Hungarian method needs finite values (callers map impossible pairs to
    /// a finite value, e.g. 0 affinity or a gain clipped at 0).
    #[error("affinity matrix has a NaN or infinite entry at ({0}, {1})")]
    NonFinite(usize, usize),
}

/// The Hungarian method on a rectangular matrix: the set of min(rows, cols)
/// pairs, no row or column used twice, with the largest total affinity.
/// Solved by `lsap` (the Jonker-Volgenant variant of SciPy's
/// `linear_sum_assignment`), docs/METHOD.md §1.8. Returns `(i, j)` pairs of
/// 0-based indices (row: box of view a, column: box of view b); empty when
/// either side has no box.
pub fn hungarian_max(m: &AffinityMatrix) -> Result<Vec<(usize, usize)>, AssignError> {
    if let Some(k) = m.as_slice().iter().position(|v| !v.is_finite()) {
        return Err(AssignError::NonFinite(k / m.cols(), k % m.cols()));
    }
    if m.rows() == 0 || m.cols() == 0 {
        return Ok(Vec::new());
    }
    let (rows, cols) = lsap::solve(m.rows(), m.cols(), &m.as_slice().to_vec(), true)
        .expect("finite rectangular matrices are always feasible");
    Ok(rows.into_iter().zip(cols).collect())
}

/// Optimal assignment followed by the gate of docs/METHOD.md §1.8: keeps assigned
/// pairs with affinity >= `tau` for which `keep(i, j)` holds (M4/M5 pass
/// `w_ij > 0` here; `i`, `j` are 0-based boxes of view a / view b).
pub fn assign(
    m: &AffinityMatrix,
    tau: f64,
    keep: impl Fn(usize, usize) -> bool,
) -> Result<Vec<Assignment>, AssignError> {
    Ok(hungarian_max(m)?
        .into_iter()
        .map(|(i, j)| Assignment { i, j, affinity: m.get(i, j) })
        .filter(|a| a.affinity >= tau && keep(a.i, a.j))
        .collect())
}

/// Assignment in which "unmatched" is an explicit option for every box:
/// the set of pairs, no box used twice, that maximises
/// `sum of score(i, j) over the pairs + unmatched_a(i) over the rows left out +
/// unmatched_b(j) over the columns left out`. No box is ever forced onto a
/// partner: a pair is taken only when it beats leaving both boxes alone.
///
/// Taking (i, j) changes the total by `score(i, j) − unmatched_a(i) −
/// unmatched_b(j)`, so the problem is a maximum-weight bipartite matching
/// on those gains with the non-positive ones removed, which the Hungarian
/// method on the gains clipped at 0 solves exactly (a pair of gain 0 adds
/// nothing, so dropping it afterwards keeps the optimum). This is the
/// assignment of the robust methods, docs/METHOD.md §6.2; `score` is
/// `rows x cols` (boxes of view a x boxes of view b, 0-based), `unmatched_a`
/// and `unmatched_b` hold one value per row / column (panics otherwise).
/// The returned [`Assignment::affinity`] is the score of the pair.
///
/// # Example
///
/// Box 0 of a is box 0 of b; box 1 of a is seen in view a only. Maximising
/// the sum of affinities forces the wrong cross pairs (0.5 + 0.5 > 0.9);
/// with log-likelihood scores and the unmatched option (value 0) only the
/// right pair is taken and box 1 of a stays alone.
///
/// ```
/// use mvassoc_assoc::{assign_with_unmatched, hungarian_max, AffinityMatrix};
///
/// let affinity = AffinityMatrix::from_row_major(2, 2, vec![0.9, 0.5, 0.5, 0.0]);
/// assert_eq!(hungarian_max(&affinity).unwrap(), vec![(0, 1), (1, 0)]);
///
/// // Scores: positive = more likely the same person than not.
/// let score = AffinityMatrix::from_row_major(2, 2, vec![4.0, -1.0, -1.0, -6.0]);
/// let pairs = assign_with_unmatched(&score, &[0.0; 2], &[0.0; 2]).unwrap();
/// assert_eq!(pairs.len(), 1);
/// assert_eq!((pairs[0].i, pairs[0].j, pairs[0].affinity), (0, 0, 4.0));
/// ```
pub fn assign_with_unmatched(
    score: &AffinityMatrix,
    unmatched_a: &[f64],
    unmatched_b: &[f64],
) -> Result<Vec<Assignment>, AssignError> {
    assert_eq!((unmatched_a.len(), unmatched_b.len()), (score.rows(), score.cols()), "unmatched costs per box");
    let gain = AffinityMatrix::from_fn(score.rows(), score.cols(), |i, j| {
        (score.get(i, j) - unmatched_a[i] - unmatched_b[j]).max(0.0)
    });
    if let Some(k) = score.as_slice().iter().position(|v| !v.is_finite()) {
        return Err(AssignError::NonFinite(k / score.cols(), k % score.cols()));
    }
    Ok(hungarian_max(&gain)?
        .into_iter()
        .filter(|&(i, j)| gain.get(i, j) > 0.0)
        .map(|(i, j)| Assignment { i, j, affinity: score.get(i, j) })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// Best total over all injective maps of the smaller side into the larger.
    fn brute_force(m: &AffinityMatrix) -> f64 {
        fn rec(m: &AffinityMatrix, i: usize, used: &mut Vec<bool>, transpose: bool) -> f64 {
            let (n, k) = if transpose { (m.cols(), m.rows()) } else { (m.rows(), m.cols()) };
            if i == n {
                return 0.0;
            }
            let mut best = f64::NEG_INFINITY;
            for j in 0..k {
                if !used[j] {
                    used[j] = true;
                    let v = if transpose { m.get(j, i) } else { m.get(i, j) };
                    best = best.max(v + rec(m, i + 1, used, transpose));
                    used[j] = false;
                }
            }
            best
        }
        let transpose = m.rows() > m.cols();
        let k = if transpose { m.rows() } else { m.cols() };
        rec(m, 0, &mut vec![false; k], transpose)
    }

    #[test]
    fn hungarian_equals_brute_force_on_random_matrices() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for trial in 0..1000 {
            let (r, c) = (rng.random_range(1..=7), rng.random_range(1..=7));
            // Mix continuous values with ties and zeros, as affinities have.
            let m = AffinityMatrix::from_fn(r, c, |_, _| match rng.random_range(0..4) {
                0 => 0.0,
                1 => (rng.random_range(0..4) as f64) * 0.25,
                _ => rng.random::<f64>(),
            });
            let pairs = hungarian_max(&m).unwrap();
            assert_eq!(pairs.len(), r.min(c), "trial {trial}");
            let mut rows: Vec<_> = pairs.iter().map(|p| p.0).collect();
            let mut cols: Vec<_> = pairs.iter().map(|p| p.1).collect();
            rows.sort();
            rows.dedup();
            cols.sort();
            cols.dedup();
            assert_eq!((rows.len(), cols.len()), (pairs.len(), pairs.len()), "one-to-one");
            let total: f64 = pairs.iter().map(|&(i, j)| m.get(i, j)).sum();
            let best = brute_force(&m);
            assert!((total - best).abs() < 1e-9, "trial {trial} {r}x{c}: {total} vs {best}");
        }
    }

    /// Best total over every partial matching, each box either paired once
    /// or left unmatched at its own cost.
    fn brute_force_unmatched(m: &AffinityMatrix, ua: &[f64], ub: &[f64]) -> f64 {
        fn rec(m: &AffinityMatrix, ua: &[f64], ub: &[f64], i: usize, used: &mut Vec<bool>) -> f64 {
            if i == m.rows() {
                return (0..m.cols()).filter(|&j| !used[j]).map(|j| ub[j]).sum();
            }
            let mut best = ua[i] + rec(m, ua, ub, i + 1, used);
            for j in 0..m.cols() {
                if !used[j] {
                    used[j] = true;
                    best = best.max(m.get(i, j) + rec(m, ua, ub, i + 1, used));
                    used[j] = false;
                }
            }
            best
        }
        rec(m, ua, ub, 0, &mut vec![false; m.cols()])
    }

    #[test]
    fn assignment_with_unmatched_equals_brute_force() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for trial in 0..1500 {
            let (r, c) = (rng.random_range(0..=6), rng.random_range(0..=6));
            let m = AffinityMatrix::from_fn(r, c, |_, _| match rng.random_range(0..5) {
                0 => 0.0,
                1 => -(rng.random::<f64>() * 5.0),
                2 => (rng.random_range(0..4) as f64) * 0.5,
                _ => rng.random::<f64>() * 4.0 - 1.0,
            });
            let ua: Vec<f64> = (0..r).map(|_| if rng.random_bool(0.5) { 0.0 } else { rng.random::<f64>() - 0.5 }).collect();
            let ub: Vec<f64> = (0..c).map(|_| if rng.random_bool(0.5) { 0.0 } else { rng.random::<f64>() - 0.5 }).collect();
            let got = assign_with_unmatched(&m, &ua, &ub).unwrap();
            let mut rows: Vec<_> = got.iter().map(|a| a.i).collect();
            let mut cols: Vec<_> = got.iter().map(|a| a.j).collect();
            rows.sort();
            rows.dedup();
            cols.sort();
            cols.dedup();
            assert_eq!((rows.len(), cols.len()), (got.len(), got.len()), "one-to-one");
            let total: f64 = got.iter().map(|a| m.get(a.i, a.j)).sum::<f64>()
                + (0..r).filter(|i| !rows.contains(i)).map(|i| ua[i]).sum::<f64>()
                + (0..c).filter(|j| !cols.contains(j)).map(|j| ub[j]).sum::<f64>();
            let best = brute_force_unmatched(&m, &ua, &ub);
            assert!((total - best).abs() < 1e-9, "trial {trial} {r}x{c}: {total} vs {best}");
            // Never a pair that loses against leaving both boxes alone.
            assert!(got.iter().all(|a| m.get(a.i, a.j) - ua[a.i] - ub[a.j] > 0.0));
        }
    }

    #[test]
    fn unmatched_option_refuses_a_forced_wrong_pair() {
        // Box 0 of a is clearly box 0 of b; box 1 of a is seen in a only.
        // Maximising the sum of affinities would pair (0,1) and (1,0)
        // (0.5 + 0.5 > 0.9); with scores and an unmatched option only (0,0) is taken.
        let aff = AffinityMatrix::from_row_major(2, 2, vec![0.9, 0.5, 0.5, 0.0]);
        let forced = hungarian_max(&aff).unwrap();
        assert_eq!(forced.len(), 2);
        let score = AffinityMatrix::from_row_major(2, 2, vec![4.0, -1.0, -1.0, -6.0]);
        let got = assign_with_unmatched(&score, &[0.0; 2], &[0.0; 2]).unwrap();
        assert_eq!(got.iter().map(|a| (a.i, a.j)).collect::<Vec<_>>(), vec![(0, 0)]);
    }

    #[test]
    fn tau_gate_and_keep_filter() {
        let m = AffinityMatrix::from_row_major(2, 3, vec![0.9, 0.1, 0.0, 0.2, 0.04, 0.3]);
        let a = assign(&m, 0.05, |_, _| true).unwrap();
        assert_eq!(a.iter().map(|a| (a.i, a.j)).collect::<Vec<_>>(), vec![(0, 0), (1, 2)]);
        let a = assign(&m, 0.5, |_, _| true).unwrap();
        assert_eq!(a.len(), 1);
        let a = assign(&m, 0.0, |i, _| i == 1).unwrap();
        assert_eq!(a.iter().map(|a| (a.i, a.j)).collect::<Vec<_>>(), vec![(1, 2)]);
        assert!(assign(&AffinityMatrix::zeros(0, 4), 0.05, |_, _| true).unwrap().is_empty());
    }

    #[test]
    fn rejects_nan() {
        let m = AffinityMatrix::from_row_major(1, 2, vec![0.5, f64::NAN]);
        assert_eq!(hungarian_max(&m), Err(AssignError::NonFinite(0, 1)));
    }
}
