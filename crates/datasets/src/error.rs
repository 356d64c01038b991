use std::path::{Path, PathBuf};

/// An error about one file (or folder) of a dataset. Displays as one line:
/// `path: what is wrong`.
#[derive(Debug, thiserror::Error)]
#[error("{}: {message}", path.display())]
pub struct DatasetError {
    /// The file or folder the error is about.
    pub path: PathBuf,
    /// What is wrong with it, without the path.
    pub message: String,
}

impl DatasetError {
    /// An error about `path`.
    /// Control characters in the message (a key or value quoted from a broken
    /// file may hold a newline) are escaped, so the error stays one line.
    pub fn new(path: impl AsRef<Path>, message: impl Into<String>) -> Self {
        let message: String = message.into();
        let message = if message.chars().any(char::is_control) { message.escape_debug().to_string() } else { message };
        Self { path: path.as_ref().to_path_buf(), message }
    }
}
