//! Errors of the readers. Every variant names the file (and the 1-based line where there is one).

use std::path::{Path, PathBuf};

use crate::Format;

/// An ingest error. Per-item errors end up in [`crate::IngestSummary::skipped_items`]; the
/// others end [`crate::ingest`].
#[derive(Debug, thiserror::Error)]
pub enum IngestError {
    /// The dataset root does not exist or is not a directory.
    #[error("dataset root `{}` does not exist or is not a directory", path.display())]
    MissingRoot { path: PathBuf },
    /// The root holds no item of the format.
    #[error("no {format} items found under `{}`", root.display())]
    NoItems { format: Format, root: PathBuf },
    /// Reading a file or listing a folder failed.
    #[error("`{}`: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// An image (PNG) did not decode.
    #[error("`{}`: cannot decode image: {source}", path.display())]
    Image {
        path: PathBuf,
        #[source]
        source: image::ImageError,
    },
    /// A TIFF did not decode.
    #[error("`{}`: cannot decode TIFF: {source}", path.display())]
    Tiff {
        path: PathBuf,
        #[source]
        source: tiff::TiffError,
    },
    /// A MATLAB file did not parse or lacks a needed array.
    #[error("`{}`: MAT file: {message}", path.display())]
    Mat { path: PathBuf, message: String },
    /// A NumPy `.npy` file did not parse.
    #[error("`{}`: cannot read .npy: {source}", path.display())]
    Npy {
        path: PathBuf,
        #[source]
        source: ndarray_npy::ReadNpyError,
    },
    /// A text file has a malformed line.
    #[error("`{}`, line {line}: {message}", path.display())]
    Line {
        path: PathBuf,
        line: usize,
        message: String,
    },
    /// A file decoded but its content is unusable (wrong size, wrong pixel type, …).
    #[error("`{}`: {message}", path.display())]
    Invalid { path: PathBuf, message: String },
    /// The sink failed.
    #[error("sink failed: {0}")]
    Sink(#[source] Box<dyn std::error::Error + Send + Sync>),
}

impl IngestError {
    /// The file the error is about, where there is one.
    pub fn path(&self) -> Option<&Path> {
        match self {
            IngestError::MissingRoot { path }
            | IngestError::Io { path, .. }
            | IngestError::Image { path, .. }
            | IngestError::Tiff { path, .. }
            | IngestError::Mat { path, .. }
            | IngestError::Npy { path, .. }
            | IngestError::Line { path, .. }
            | IngestError::Invalid { path, .. } => Some(path),
            IngestError::NoItems { root, .. } => Some(root),
            IngestError::Sink(_) => None,
        }
    }

    /// The 1-based line, for [`IngestError::Line`].
    pub fn line(&self) -> Option<usize> {
        match self {
            IngestError::Line { line, .. } => Some(*line),
            _ => None,
        }
    }

    pub(crate) fn io(path: &Path, source: std::io::Error) -> Self {
        IngestError::Io {
            path: path.to_path_buf(),
            source,
        }
    }

    pub(crate) fn line_err(path: &Path, line: usize, message: impl Into<String>) -> Self {
        IngestError::Line {
            path: path.to_path_buf(),
            line,
            message: message.into(),
        }
    }

    pub(crate) fn invalid(path: &Path, message: impl Into<String>) -> Self {
        IngestError::Invalid {
            path: path.to_path_buf(),
            message: message.into(),
        }
    }
}
