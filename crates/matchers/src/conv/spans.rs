//! Which outputs a span-restricted layer computes, and what it reads to do so.

/// Output columns `lo..hi` of each output row that a layer must compute; rows with
/// `lo >= hi` are skipped. Everything else in the output is left at zero. Used to compute the
/// backbone only where the masked coarse tokens' receptive fields reach ([`Spans::dilate`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Spans(pub Vec<(usize, usize)>);

impl Spans {
    pub fn full(h: usize, w: usize) -> Self {
        Spans(vec![(0, w); h])
    }
    /// Number of pixels covered.
    pub fn area(&self) -> usize {
        self.0.iter().map(|&(a, b)| b.saturating_sub(a)).sum()
    }
    /// The spans over the union of 2x2 Winograd output tiles touching `self` (a tile is
    /// computed whole, so all its outputs must be exact for its neighbours' sake).
    pub fn tile_aligned(&self, w: usize) -> Self {
        let mut v = self.0.clone();
        for ty in 0..v.len().div_ceil(2) {
            let a = v[2 * ty];
            let b = v.get(2 * ty + 1).copied().unwrap_or((0, 0));
            let mut lo = usize::MAX;
            let mut hi = 0;
            for (l, h) in [a, b] {
                if l < h {
                    lo = lo.min(l);
                    hi = hi.max(h);
                }
            }
            let s = if lo < hi { (lo & !1, ((hi + 1) & !1).min(w)) } else { (0, 0) };
            v[2 * ty] = s;
            if 2 * ty + 1 < v.len() {
                v[2 * ty + 1] = s;
            }
        }
        Spans(v)
    }
    /// The input spans a `k x k`, `stride`, `pad` convolution reads to produce `self` on an
    /// input of `h x w` (every pixel of every needed output's window).
    pub fn dilate(&self, k: usize, stride: usize, pad: usize, h: usize, w: usize) -> Self {
        let mut v = vec![(usize::MAX, 0usize); h];
        for (oy, &(lo, hi)) in self.0.iter().enumerate() {
            if lo >= hi {
                continue;
            }
            let x0 = (lo * stride).saturating_sub(pad);
            let x1 = ((hi - 1) * stride + k).saturating_sub(pad).min(w);
            for ky in 0..k {
                let iy = (oy * stride + ky) as isize - pad as isize;
                if iy < 0 || iy >= h as isize {
                    continue;
                }
                let e = &mut v[iy as usize];
                e.0 = e.0.min(x0);
                e.1 = e.1.max(x1);
            }
        }
        Spans(v.into_iter().map(|(a, b)| if a < b { (a, b) } else { (0, 0) }).collect())
    }
    /// Union with `other` (same height), row by row (hull of both spans).
    pub fn union(&self, other: &Spans) -> Self {
        Spans(
            self.0
                .iter()
                .zip(&other.0)
                .map(|(&(a, b), &(c, d))| match (a < b, c < d) {
                    (true, true) => (a.min(c), b.max(d)),
                    (true, false) => (a, b),
                    (false, true) => (c, d),
                    _ => (0, 0),
                })
                .collect(),
        )
    }
}
