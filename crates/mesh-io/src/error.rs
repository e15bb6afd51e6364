//! The load error the user sees, and the path-less problem the format modules return.

use std::fmt;
use std::path::{Path, PathBuf};

/// Why a file could not be loaded. The message always starts with the file's path.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// The file could not be opened or read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the operating system said.
        #[source]
        source: std::io::Error,
    },
    /// The content is malformed; `place` says where (line, element, face, vertex, accessor).
    #[error("{}: {place}: {message}", path.display())]
    Malformed {
        /// The file.
        path: PathBuf,
        /// Where in the file, e.g. `line 12` or `face 7`.
        place: String,
        /// What is wrong there.
        message: String,
    },
    /// The file is well formed but uses something sample does not read (Draco, sparse
    /// accessors, an unknown format).
    #[error("{}: not supported: {message}", path.display())]
    Unsupported {
        /// The file.
        path: PathBuf,
        /// What is not supported.
        message: String,
    },
}

impl LoadError {
    /// The file the error is about.
    pub fn path(&self) -> &Path {
        match self {
            LoadError::Io { path, .. } | LoadError::Malformed { path, .. } | LoadError::Unsupported { path, .. } => {
                path
            }
        }
    }
}

/// A problem found by a format module, before the file's path is attached.
#[derive(Debug)]
pub(crate) enum Problem {
    Malformed { place: String, message: String },
    Unsupported(String),
}

impl Problem {
    pub(crate) fn at(self, path: &Path) -> LoadError {
        let path = path.to_owned();
        match self {
            Problem::Malformed { place, message } => LoadError::Malformed { path, place, message },
            Problem::Unsupported(message) => LoadError::Unsupported { path, message },
        }
    }
}

/// Shorthand for a malformed-content problem at a place.
pub(crate) fn malformed(place: impl fmt::Display, message: impl fmt::Display) -> Problem {
    Problem::Malformed {
        place: place.to_string(),
        message: message.to_string(),
    }
}

/// Shorthand for an unsupported-feature problem.
pub(crate) fn unsupported(message: impl fmt::Display) -> Problem {
    Problem::Unsupported(message.to_string())
}

pub(crate) type Parse<T> = Result<T, Problem>;
