use std::path::PathBuf;

/// Errors of the dense mapping crate. Messages name the file (and line or byte offset) at fault.
#[derive(Debug, thiserror::Error)]
pub enum DenseError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// An output that cannot be written (not the user's input at fault).
    #[error("cannot write {path}: {source}")]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A file whose content is not what its format says (header, layout, truncation).
    #[error("{path}: {message}")]
    Format { path: PathBuf, message: String },
    /// An argument out of its domain (a leaf size of 0, an empty cloud where one is needed).
    #[error("{0}")]
    Invalid(String),
}

impl DenseError {
    pub fn format(path: impl Into<PathBuf>, message: impl Into<String>) -> DenseError {
        DenseError::Format {
            path: path.into(),
            message: message.into(),
        }
    }

    pub fn write(path: impl Into<PathBuf>, source: std::io::Error) -> DenseError {
        DenseError::Write {
            path: path.into(),
            source,
        }
    }

    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> DenseError {
        DenseError::Io {
            path: path.into(),
            source,
        }
    }
}

pub type Result<T> = std::result::Result<T, DenseError>;
