/// An `rows x cols` matrix of affinities between the boxes of view a (rows)
/// and view b (columns). Larger means more likely the same person.
#[derive(Clone, Debug, PartialEq)]
pub struct AffinityMatrix {
    rows: usize,
    cols: usize,
    data: Vec<f64>,
}

impl AffinityMatrix {
    /// A `rows x cols` matrix of zeros (rows: boxes of view a, columns: boxes of view b).
    pub fn zeros(rows: usize, cols: usize) -> Self {
        Self { rows, cols, data: vec![0.0; rows * cols] }
    }
    /// Entry `(i, j)` is `f(i, j)`, with `i` the 0-based box of view a and `j`
    /// the 0-based box of view b; filled row by row.
    pub fn from_fn(rows: usize, cols: usize, mut f: impl FnMut(usize, usize) -> f64) -> Self {
        let mut m = Self::zeros(rows, cols);
        for i in 0..rows {
            for j in 0..cols {
                m.data[i * cols + j] = f(i, j);
            }
        }
        m
    }
    /// From row-major data; panics if the length is not `rows * cols`.
    pub fn from_row_major(rows: usize, cols: usize, data: Vec<f64>) -> Self {
        assert_eq!(data.len(), rows * cols, "affinity data length");
        Self { rows, cols, data }
    }
    /// Number of rows: boxes of view a.
    pub fn rows(&self) -> usize {
        self.rows
    }
    /// Number of columns: boxes of view b.
    pub fn cols(&self) -> usize {
        self.cols
    }
    /// The affinity of box `i` of view a and box `j` of view b (0-based);
    /// panics out of range.
    pub fn get(&self, i: usize, j: usize) -> f64 {
        self.data[i * self.cols + j]
    }
    /// Sets the affinity of box `i` of view a and box `j` of view b (0-based).
    pub fn set(&mut self, i: usize, j: usize, v: f64) {
        self.data[i * self.cols + j] = v;
    }
    /// All entries, row-major (`i * cols + j`).
    pub fn as_slice(&self) -> &[f64] {
        &self.data
    }
    /// Element-wise product (fusion of two affinities, e.g. M4 x G).
    pub fn hadamard(&self, o: &AffinityMatrix) -> AffinityMatrix {
        assert_eq!((self.rows, self.cols), (o.rows, o.cols), "affinity shapes");
        let data = self.data.iter().zip(&o.data).map(|(a, b)| a * b).collect();
        AffinityMatrix { rows: self.rows, cols: self.cols, data }
    }
}
