//! Parquet datasets of the unified grasp schema.
//!
//! A table on disk is a folder of part files (`part-00000.parquet`, …), zstd-compressed, with row
//! groups bounded in bytes so that image tables stream with bounded memory. Every part file is
//! written under a hidden temporary name and renamed into place only once complete, so a crash
//! never leaves a part file that looks complete; readers ignore hidden and temporary files.
//! Every part carries the schema version and table name in its key-value metadata, and readers
//! validate each file's schema against the table's, naming the file and the column on mismatch.

mod atomic;
pub mod npy;
mod read;
pub mod remote;
pub mod sample_data;
pub mod stage_table;
pub mod workspace;
mod write;

#[cfg(feature = "polars")]
pub mod polars;

use std::path::PathBuf;

use grasp_schema::error::Foreign;

pub use atomic::{write_atomic, write_atomic_with};
pub use read::{TableReader, list_parts, read_batches, read_records, row_count};
pub use workspace::{CommitToken, Manifest, Workspace};
pub use write::{TableWriter, WriteOptions, WriteSummary};

/// Errors of table I/O. Every variant names the file it concerns; the cause is its
/// [`source`](std::error::Error::source), shown after it by `{:#}` and
/// [`grasp_schema::error::chain`].
#[derive(Debug, thiserror::Error)]
pub enum IoError {
    #[error("{op} {path}")]
    Io {
        op: &'static str,
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("parquet {path}")]
    Parquet {
        path: PathBuf,
        #[source]
        source: Foreign<parquet::errors::ParquetError>,
    },
    #[error("{path}")]
    Schema {
        path: PathBuf,
        #[source]
        source: grasp_schema::SchemaError,
    },
    #[error("{path}")]
    Arrow {
        path: PathBuf,
        #[source]
        source: Foreign<arrow::error::ArrowError>,
    },
    #[error("table folder {path} does not exist")]
    MissingTable { path: PathBuf },
    #[error("{op} {url}")]
    Store {
        op: &'static str,
        url: String,
        #[source]
        source: Foreign<Box<object_store::Error>>,
    },
    #[error("workspace URL `{url}`: {reason}")]
    BadUrl { url: String, reason: String },
    #[error(
        "workspace {workspace} is locked by another grasp run ({holder}); wait for it to finish (the lock is released when that run ends, or taken over once its lease expires)"
    )]
    Locked { workspace: String, holder: String },
    #[error(
        "{url} changed while this stage ran (another run committed it); nothing of this run was published there: rerun"
    )]
    Conflict { url: String },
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

#[cfg(test)]
mod tests {
    use std::error::Error as _;

    use grasp_schema::error::chain;

    use super::*;

    fn gone() -> std::io::Error {
        std::io::Error::new(std::io::ErrorKind::NotFound, "gone away")
    }

    /// Each variant's message leaves its cause to `source()`; the chain holds it once.
    #[test]
    fn each_cause_once() {
        let e = IoError::io("reading", "/w/a.json")(gone());
        assert_eq!(e.to_string(), "reading /w/a.json");
        assert_eq!(chain(&e).to_string(), "reading /w/a.json: gone away");

        // Parquet's `External` prints its source and returns it too: shown once.
        let e = IoError::Parquet {
            path: "/w/p.parquet".into(),
            source: Foreign(parquet::errors::ParquetError::External(Box::new(gone()))),
        };
        assert_eq!(
            chain(&e).to_string(),
            "parquet /w/p.parquet: External: gone away"
        );

        let e = IoError::Arrow {
            path: "/w/p.parquet".into(),
            source: Foreign(arrow::error::ArrowError::ExternalError(Box::new(gone()))),
        };
        assert_eq!(
            chain(&e).to_string(),
            "/w/p.parquet: External error: gone away"
        );

        let e = IoError::Schema {
            path: "/w/p.parquet".into(),
            source: grasp_schema::SchemaError::MissingColumn {
                table: "grasps",
                column: "x_px".into(),
            },
        };
        assert_eq!(
            chain(&e).to_string(),
            "/w/p.parquet: table `grasps`: column `x_px` is missing"
        );
        assert!(e.source().is_some());
    }

    /// A part that is not Parquet: its path once, Parquet's reason once.
    #[test]
    fn a_corrupt_part_is_named_once() {
        let dir = tempfile::tempdir().unwrap();
        let part = dir.path().join("part-00000.parquet");
        std::fs::write(&part, b"not parquet at all").unwrap();
        let e = row_count(dir.path()).unwrap_err();
        let text = chain(&e).to_string();
        assert_eq!(text.matches("part-00000.parquet").count(), 1, "{text}");
        assert!(text.starts_with("parquet "), "{text}");
        let reason = text.rsplit(": ").next().unwrap();
        assert_eq!(text.matches(reason).count(), 1, "{text}");
    }
}
