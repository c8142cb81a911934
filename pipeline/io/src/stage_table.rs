//! Stage tables (`objects`, `executions`, …): tables a stage crate defines outside the core
//! schema, written as one Parquet file of serde rows against the crate's Arrow schema and read
//! back folder-wise. One implementation for every such table.

use std::fs::File;
use std::path::Path;

use arrow::datatypes::SchemaRef;
use arrow::record_batch::RecordBatch;
use parquet::arrow::ArrowWriter;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::IoError;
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

/// Writes `rows` as one Parquet file at `path` with `schema`.
pub fn write_rows<R: Serialize>(path: &Path, schema: SchemaRef, rows: &[R]) -> Result<(), IoError> {
    let arrow_err = |source| IoError::Arrow {
        path: path.to_owned(),
        source: Foreign(source),
    };
    let parquet_err = |source| IoError::Parquet {
        path: path.to_owned(),
        source: Foreign(source),
    };
    let batch = rows_to_batch(schema, rows).map_err(arrow_err)?;
    let file = File::create(path).map_err(IoError::io("creating", path))?;
    let mut w = ArrowWriter::try_new(file, batch.schema(), None).map_err(parquet_err)?;
    w.write(&batch).map_err(parquet_err)?;
    w.close().map_err(parquet_err)?;
    Ok(())
}

/// Reads the rows of every Parquet file of a folder, in file-name order.
pub fn read_rows<R: DeserializeOwned>(dir: &Path) -> Result<Vec<R>, IoError> {
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .map_err(IoError::io("listing", dir))?
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "parquet"))
        .collect();
    files.sort();
    let mut out = Vec::new();
    for p in files {
        let parquet_err = |source| IoError::Parquet {
            path: p.clone(),
            source: Foreign(source),
        };
        let file = File::open(&p).map_err(IoError::io("opening", &p))?;
        let reader = ParquetRecordBatchReaderBuilder::try_new(file)
            .and_then(ParquetRecordBatchReaderBuilder::build)
            .map_err(parquet_err)?;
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
