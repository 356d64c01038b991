use crate::AffinityMatrix;

/// One assigned pair of boxes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Assignment {
    /// Box index in view a.
    pub i: usize,
    /// Box index in view b.
    pub j: usize,
    pub affinity: f64,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum AssignError {
    #[error("affinity matrix has a NaN or infinite entry at ({0}, {1})")]
    NonFinite(usize, usize),
}

/// The Hungarian method on a rectangular matrix: the set of min(rows, cols)
/// pairs, no row or column used twice, with the largest total affinity.
/// Solved by `lsap` (the Jonker-Volgenant variant of SciPy's
/// `linear_sum_assignment`).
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

/// Optimal assignment followed by the gate of SPEC §1.8: keeps assigned
/// pairs with affinity >= `tau` for which `keep(i, j)` holds (M4/M5 pass
/// `w_ij > 0` here).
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
