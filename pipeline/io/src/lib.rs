//! Parquet datasets of the unified grasp schema.
//!
//! A table on disk is a folder of part files (`part-00000.parquet`, …), zstd-compressed, with row
//! groups bounded in bytes so that image tables stream with bounded memory. Every part file is
//! written under a hidden temporary name and renamed into place only once complete, so a crash
//! never leaves a part file that looks complete; readers ignore hidden and temporary files.
//! Every part carries the schema version and table name in its key-value metadata, and readers
//! validate each file's schema against the table's, naming the file and the column on mismatch.

mod atomic;
mod read;
pub mod sample_data;
pub mod stage_table;
pub mod workspace;
mod write;

#[cfg(feature = "polars")]
pub mod polars;

use std::path::PathBuf;

pub use atomic::{write_atomic, write_atomic_with};
pub use read::{TableReader, list_parts, read_batches, read_records, row_count};
pub use workspace::{Manifest, Workspace};
pub use write::{TableWriter, WriteOptions, WriteSummary};

/// Errors of table I/O. Every variant names the file it concerns.
#[derive(Debug, thiserror::Error)]
pub enum IoError {
    #[error("{op} {path}: {source}")]
    Io {
        op: &'static str,
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("parquet {path}: {source}")]
    Parquet {
        path: PathBuf,
        #[source]
        source: parquet::errors::ParquetError,
    },
    #[error("{path}: {source}")]
    Schema {
        path: PathBuf,
        #[source]
        source: grasp_schema::SchemaError,
    },
    #[error("{path}: {source}")]
    Arrow {
        path: PathBuf,
        #[source]
        source: arrow::error::ArrowError,
    },
    #[error("table folder {path} does not exist")]
    MissingTable { path: PathBuf },
}

impl IoError {
    /// Maps an `std::io::Error` of operation `op` on `path`.
    pub fn io(
        op: &'static str,
        path: impl Into<PathBuf>,
    ) -> impl FnOnce(std::io::Error) -> IoError {
        let path = path.into();
        move |source| IoError::Io { op, path, source }
    }
}
