//! One error type for all file problems: `<path>: <problem>`, on one line.

use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
#[error("{}: {msg}", path.display())]
pub struct Error {
    pub path: PathBuf,
    pub msg: String,
}

impl Error {
    pub fn new(path: impl AsRef<Path>, msg: impl Into<String>) -> Error {
        // Keep the message on one line whatever the underlying library printed.
        let msg = msg.into().replace('\n', " ");
        Error { path: path.as_ref().to_path_buf(), msg }
    }
}

pub type Result<T> = std::result::Result<T, Error>;

/// Attaches a path to an I/O style error.
pub(crate) fn ctx<T, E: std::fmt::Display>(r: std::result::Result<T, E>, path: &Path) -> Result<T> {
    r.map_err(|e| Error::new(path, e.to_string()))
}
