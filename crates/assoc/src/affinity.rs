/// An `rows x cols` matrix of affinities between the boxes of view a (rows)
/// and view b (columns). Larger means more likely the same person.
#[derive(Clone, Debug, PartialEq)]
pub struct AffinityMatrix {
    rows: usize,
    cols: usize,
    data: Vec<f64>,
}

impl AffinityMatrix {
    pub fn zeros(rows: usize, cols: usize) -> Self {
        Self { rows, cols, data: vec![0.0; rows * cols] }
    }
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
    pub fn rows(&self) -> usize {
        self.rows
    }
    pub fn cols(&self) -> usize {
        self.cols
    }
    pub fn get(&self, i: usize, j: usize) -> f64 {
        self.data[i * self.cols + j]
    }
    pub fn set(&mut self, i: usize, j: usize, v: f64) {
        self.data[i * self.cols + j] = v;
    }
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
