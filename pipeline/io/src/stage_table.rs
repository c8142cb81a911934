//! Stage tables (`objects`, `executions`, …): tables a stage crate defines (a [`TableDef`]
//! beside its code) whose rows are plain serde structs, written through the one
//! [`TableWriter`] and read back folder-wise.

use std::fs::File;
use std::path::Path;

use arrow::datatypes::SchemaRef;
use arrow::record_batch::RecordBatch;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::{IoError, TableWriter, WriteOptions, WriteSummary};
use grasp_schema::TableDef;
use grasp_schema::error::Foreign;

/// Rows → a batch with exactly `schema` (its metadata included).
pub fn rows_to_batch<R: Serialize>(
    schema: SchemaRef,
    rows: &[R],
) -> Result<RecordBatch, arrow::error::ArrowError> {
    let batch = serde_arrow::to_record_batch(schema.fields(), &rows)
        .map_err(|e| arrow::error::ArrowError::ExternalError(Box::new(e)))?;
    RecordBatch::try_new(schema, batch.columns().to_vec())
}

/// Writes `rows` of `table` into folder `dir` through a [`TableWriter`], the writer of every
/// table (a stage writes through [`StageContext::writer`], which adds the shard prefix).
///
/// [`StageContext::writer`]: https://docs.rs/grasp-engine
pub fn write_rows<R: Serialize>(
    dir: &Path,
    table: TableDef,
    rows: &[R],
) -> Result<WriteSummary, IoError> {
    let mut w = TableWriter::create(dir, table, WriteOptions::default())?;
    w.write_rows(rows)?;
    w.finish()
}

/// Reads the rows of every Parquet file of a folder of `table`, in file-name order; each file's
/// schema is checked against the table's.
pub fn read_rows<R: DeserializeOwned>(dir: &Path, table: TableDef) -> Result<Vec<R>, IoError> {
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .map_err(IoError::io("listing", dir))?
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.extension().is_some_and(|e| e == "parquet")
                && !p
                    .file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with('.'))
        })
        .collect();
    files.sort();
    let mut out = Vec::new();
    for p in files {
        let parquet_err = |source| IoError::Parquet {
            path: p.clone(),
            source: Foreign(source),
        };
        let file = File::open(&p).map_err(IoError::io("opening", &p))?;
        let builder = ParquetRecordBatchReaderBuilder::try_new(file).map_err(parquet_err)?;
        grasp_schema::validate_schema(table, builder.schema()).map_err(|source| {
            IoError::Schema {
                path: p.clone(),
                source,
            }
        })?;
        let reader = builder.build().map_err(parquet_err)?;
        for batch in reader {
            let batch = batch.map_err(|source| IoError::Arrow {
                path: p.clone(),
                source: Foreign(source),
            })?;
            let rows: Vec<R> =
                serde_arrow::from_record_batch(&batch).map_err(|e| IoError::Arrow {
                    path: p.clone(),
                    source: Foreign(arrow::error::ArrowError::ExternalError(Box::new(e))),
                })?;
            out.extend(rows);
        }
    }
    Ok(out)
}
