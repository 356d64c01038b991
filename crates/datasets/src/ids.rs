//! The two indices every file of a dataset is named by: the camera (0-based inside, the
//! paper's 1-based number at the edges) and the frame. Both the annotations and the dataset
//! reader use them, so they live apart from either.

use std::fmt;

/// A camera of a dataset, 0-based (C1 is `CameraIndex(0)`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct CameraIndex(pub usize);

impl CameraIndex {
    /// From the paper's 1-based camera number (C1..C7).
    pub fn from_one_based(n: usize) -> Option<Self> {
        n.checked_sub(1).map(CameraIndex)
    }
    /// The paper's 1-based camera number.
    pub fn one_based(self) -> usize {
        self.0 + 1
    }
}

impl fmt::Display for CameraIndex {
    /// Displays the 1-based number the user sees, e.g. `C1`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "C{}", self.one_based())
    }
}

/// A frame id as in the file names (`00000005.png` is `FrameId(5)`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct FrameId(pub u32);

impl fmt::Display for FrameId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:08}", self.0)
    }
}
