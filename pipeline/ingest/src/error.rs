//! Errors of the readers. Every variant names the file (and the 1-based line where there is one).

use std::path::{Path, PathBuf};

use grasp_schema::error::{chain, foreign};

use crate::Format;

/// An ingest error. Per-item errors end up in [`crate::IngestSummary::skipped_items`]; the
/// others end [`crate::ingest`].
///
/// A library's error (`io`, `image`, `tiff`, `ndarray_npy`) is written into the message, once
/// ([`foreign`]), and is not also returned from `source()`: a skipped item's reason is this
/// message alone (`Skipped::from`), so it must hold the cause.
#[derive(Debug, thiserror::Error)]
pub enum IngestError {
    /// The dataset root does not exist or is not a directory.
    #[error("dataset root `{}` does not exist or is not a directory", path.display())]
    MissingRoot { path: PathBuf },
    /// The root holds no item of the format.
    #[error("no {format} items found under `{}`", root.display())]
    NoItems { format: Format, root: PathBuf },
    /// Reading a file or listing a folder failed.
    #[error("`{}`: {}", path.display(), foreign(error))]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    /// An image (PNG) did not decode.
    #[error("`{}`: cannot decode image: {}", path.display(), foreign(error))]
    Image {
        path: PathBuf,
        error: image::ImageError,
    },
    /// A TIFF did not decode.
    #[error("`{}`: cannot decode TIFF: {}", path.display(), foreign(error))]
    Tiff {
        path: PathBuf,
        error: tiff::TiffError,
    },
    /// A MATLAB file did not parse or lacks a needed array.
    #[error("`{}`: MAT file: {message}", path.display())]
    Mat { path: PathBuf, message: String },
    /// A NumPy `.npy` file did not parse.
    #[error("`{}`: cannot read .npy: {}", path.display(), foreign(error))]
    Npy {
        path: PathBuf,
        error: ndarray_npy::ReadNpyError,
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
    /// The sink failed: its error with every cause ([`chain`]).
    #[error("sink failed: {}", chain(.0.as_ref()))]
    Sink(Box<dyn std::error::Error + Send + Sync>),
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

    pub(crate) fn io(path: &Path, error: std::io::Error) -> Self {
        IngestError::Io {
            path: path.to_path_buf(),
            error,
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

#[cfg(test)]
mod tests {
    use std::error::Error as _;

    use super::*;

    /// The library's reason is in the message once, and not again as a source.
    #[test]
    fn each_cause_once() {
        let e = IngestError::io(
            Path::new("/d/a.txt"),
            std::io::Error::new(std::io::ErrorKind::NotFound, "gone away"),
        );
        assert_eq!(e.to_string(), "`/d/a.txt`: gone away");
        assert!(e.source().is_none());

        let bad =
            image::load_from_memory_with_format(b"not a png", image::ImageFormat::Png).unwrap_err();
        let reason = bad.to_string();
        let e = IngestError::Image {
            path: "/d/a.png".into(),
            error: bad,
        };
        let text = chain(&e).to_string();
        assert_eq!(text.matches(&reason).count(), 1, "{text}");
        assert!(
            text.starts_with("`/d/a.png`: cannot decode image: "),
            "{text}"
        );

        // A grasp error in the sink: its causes are shown (once), though it holds them in
        // `source()`.
        let sink =
            grasp_io::IoError::io("writing", "/w/part.parquet")(std::io::Error::other("disk full"));
        let e = IngestError::Sink(Box::new(sink));
        assert_eq!(
            chain(&e).to_string(),
            "sink failed: writing /w/part.parquet: disk full"
        );
    }
}
