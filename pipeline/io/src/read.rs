//! Validating table readers.

use std::fs::{self, File};
use std::path::{Path, PathBuf};

use arrow::record_batch::RecordBatch;
use grasp_schema::{Record, TableDef};
use parquet::arrow::arrow_reader::{ParquetRecordBatchReader, ParquetRecordBatchReaderBuilder};

use crate::IoError;
use grasp_schema::error::Foreign;

/// The committed part files of a table folder, sorted by name. Hidden files (temporary parts
/// of a writer that is running or crashed) are ignored.
pub fn list_parts(dir: &Path) -> Result<Vec<PathBuf>, IoError> {
    if !dir.is_dir() {
        return Err(IoError::MissingTable {
            path: dir.to_owned(),
        });
    }
    let mut parts = Vec::new();
    for entry in fs::read_dir(dir).map_err(IoError::io("listing", dir))? {
        let entry = entry.map_err(IoError::io("listing", dir))?;
        let name = entry.file_name();
        let name = name.to_string_lossy();
        if !name.starts_with('.') && name.ends_with(".parquet") {
            parts.push(entry.path());
        }
    }
    parts.sort();
    Ok(parts)
}

fn open_part(
    path: &Path,
    table: TableDef,
    batch_size: usize,
    columns: Option<&[String]>,
) -> Result<ParquetRecordBatchReader, IoError> {
    let file = File::open(path).map_err(IoError::io("opening", path))?;
    let builder =
        ParquetRecordBatchReaderBuilder::try_new(file).map_err(|source| IoError::Parquet {
            path: path.to_owned(),
            source: Foreign(source),
        })?;
    grasp_schema::validate_schema(table, builder.schema()).map_err(|source| IoError::Schema {
        path: path.to_owned(),
        source,
    })?;
    if let Some(kv) = builder.metadata().file_metadata().key_value_metadata()
        && let Some(v) = kv
            .iter()
            .find(|kv| kv.key == grasp_schema::META_SCHEMA_VERSION)
        && v.value.as_deref() != Some(grasp_schema::SCHEMA_VERSION.to_string().as_str())
    {
        return Err(IoError::Schema {
            path: path.to_owned(),
            source: grasp_schema::SchemaError::Version {
                table: table.name,
                found: v.value.clone().unwrap_or_default(),
            },
        });
    }
    let builder = match columns {
        Some(cols) => {
            let mask = parquet::arrow::ProjectionMask::columns(
                builder.parquet_schema(),
                cols.iter().map(String::as_str),
            );
            builder.with_projection(mask)
        }
        None => builder,
    };
    builder
        .with_batch_size(batch_size)
        .build()
        .map_err(|source| IoError::Parquet {
            path: path.to_owned(),
            source: Foreign(source),
        })
}

/// Streams the batches of a table folder, part after part, validating each part's schema.
pub struct TableReader {
    table: TableDef,
    batch_size: usize,
    parts: std::vec::IntoIter<PathBuf>,
    current: Option<(PathBuf, ParquetRecordBatchReader)>,
    columns: Option<Vec<String>>,
}

impl std::fmt::Debug for TableReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TableReader")
            .field("table", &self.table)
            .finish_non_exhaustive()
    }
}

impl TableReader {
    /// Opens a table folder. `batch_size` rows per batch (image tables: keep it small).
    pub fn open(
        dir: &Path,
        table: impl Into<TableDef>,
        batch_size: usize,
    ) -> Result<Self, IoError> {
        let table: TableDef = table.into();
        Ok(TableReader {
            table,
            batch_size: batch_size.max(1),
            parts: list_parts(dir)?.into_iter(),
            current: None,
            columns: None,
        })
    }

    /// Opens a table folder reading only `columns` (each file's schema is still validated
    /// whole). Batches then hold just those columns, in file order.
    pub fn open_columns(
        dir: &Path,
        table: impl Into<TableDef>,
        batch_size: usize,
        columns: &[&str],
    ) -> Result<Self, IoError> {
        let mut r = TableReader::open(dir, table, batch_size)?;
        r.columns = Some(columns.iter().map(|c| (*c).to_owned()).collect());
        Ok(r)
    }
}

impl Iterator for TableReader {
    type Item = Result<RecordBatch, IoError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some((path, reader)) = &mut self.current {
                match reader.next() {
                    Some(Ok(batch)) if self.columns.is_some() => return Some(Ok(batch)),
                    Some(Ok(batch)) => {
                        return Some(grasp_schema::with_table_schema(self.table, &batch).map_err(
                            |source| IoError::Schema {
                                path: path.clone(),
                                source,
                            },
                        ));
                    }
                    Some(Err(source)) => {
                        return Some(Err(IoError::Arrow {
                            path: path.clone(),
                            source: Foreign(source),
                        }));
                    }
                    None => self.current = None,
                }
            }
            let path = self.parts.next()?;
            match open_part(&path, self.table, self.batch_size, self.columns.as_deref()) {
                Ok(reader) => self.current = Some((path, reader)),
                Err(e) => return Some(Err(e)),
            }
        }
    }
}

/// Reads a whole table folder into memory.
pub fn read_batches(dir: &Path, table: impl Into<TableDef>) -> Result<Vec<RecordBatch>, IoError> {
    TableReader::open(dir, table, 8192)?.collect()
}

/// Reads a whole table folder as records.
pub fn read_records<R: Record>(dir: &Path) -> Result<Vec<R>, IoError> {
    let mut out = Vec::new();
    for batch in TableReader::open(dir, R::TABLE, 1024)? {
        let batch = batch?;
        out.extend(
            grasp_schema::from_batch::<R>(&batch).map_err(|source| IoError::Schema {
                path: dir.to_owned(),
                source,
            })?,
        );
    }
    Ok(out)
}

/// Row count of a table folder from the part footers alone.
pub fn row_count(dir: &Path) -> Result<u64, IoError> {
    let mut rows = 0u64;
    for path in list_parts(dir)? {
        let file = File::open(&path).map_err(IoError::io("opening", &path))?;
        let builder =
            ParquetRecordBatchReaderBuilder::try_new(file).map_err(|source| IoError::Parquet {
                path: path.clone(),
                source: Foreign(source),
            })?;
        rows += builder.metadata().file_metadata().num_rows() as u64;
    }
    Ok(rows)
}
