//! TF.js graph models: the reader ([`model`]), the values ([`tensor`]) and
//! the executor ([`exec`]) of the ops the detectors' graphs use.

pub mod exec;
pub mod model;
pub mod tensor;

pub use exec::ExecError;
pub use model::{GraphModel, ModelError};
pub use tensor::{Data, Tensor};
