//! The values that flow through a TF.js graph: row-major, NHWC for images,
//! of the three dtypes the detectors' graphs use.

/// A tensor's elements.
#[derive(Clone, Debug, PartialEq)]
pub enum Data {
    /// float32.
    F32(Vec<f32>),
    /// int32.
    I32(Vec<i32>),
    /// bool.
    Bool(Vec<bool>),
}

/// A row-major tensor.
#[derive(Clone, Debug, PartialEq)]
pub struct Tensor {
    /// Its shape (`[]`: a scalar).
    pub shape: Vec<usize>,
    /// Its elements.
    pub data: Data,
}

impl Tensor {
    /// A float32 tensor.
    pub fn f32(shape: Vec<usize>, v: Vec<f32>) -> Self {
        debug_assert_eq!(shape.iter().product::<usize>(), v.len());
        Self { shape, data: Data::F32(v) }
    }
    /// An int32 tensor.
    pub fn i32(shape: Vec<usize>, v: Vec<i32>) -> Self {
        debug_assert_eq!(shape.iter().product::<usize>(), v.len());
        Self { shape, data: Data::I32(v) }
    }
    /// The number of elements.
    pub fn len(&self) -> usize {
        self.shape.iter().product()
    }
    /// Whether it has no elements.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// The dtype's name as TF.js writes it.
    pub fn dtype(&self) -> &'static str {
        match self.data {
            Data::F32(_) => "float32",
            Data::I32(_) => "int32",
            Data::Bool(_) => "bool",
        }
    }
    /// The float32 elements, or an error naming what it is.
    pub fn as_f32(&self) -> Result<&[f32], String> {
        match &self.data {
            Data::F32(v) => Ok(v),
            _ => Err(format!("a float32 tensor was expected, not {}", self.dtype())),
        }
    }
    /// The elements as integers (int32 as they are; float32 truncated, as TF.js
    /// casts indices and axes).
    pub fn ints(&self) -> Vec<i64> {
        match &self.data {
            Data::F32(v) => v.iter().map(|&x| x as i64).collect(),
            Data::I32(v) => v.iter().map(|&x| x as i64).collect(),
            Data::Bool(v) => v.iter().map(|&x| x as i64).collect(),
        }
    }
    /// The elements as f64 (the arithmetic of TF.js's CPU kernels).
    pub fn f64s(&self) -> Vec<f64> {
        match &self.data {
            Data::F32(v) => v.iter().map(|&x| x as f64).collect(),
            Data::I32(v) => v.iter().map(|&x| x as f64).collect(),
            Data::Bool(v) => v.iter().map(|&x| x as u8 as f64).collect(),
        }
    }
}
