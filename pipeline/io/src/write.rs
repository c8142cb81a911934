//! Streaming table writer.

use std::fs::{self, File};
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use arrow::record_batch::RecordBatch;
use grasp_schema::{Record, TableDef};
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;

use crate::IoError;
use crate::atomic::{sync_dir, temp_path_for};
use grasp_schema::error::Foreign;

/// How a table is laid out in part files.
#[derive(Debug, Clone)]
pub struct WriteOptions {
    /// A row group is flushed once its buffered size reaches this many bytes. Bounds the
    /// writer's memory: image tables hold megabytes per row. Default 64 MiB.
    pub row_group_bytes: usize,
    /// A part file is closed and a new one started past this many bytes. Default 512 MiB.
    pub part_bytes: usize,
    /// zstd level (1–22). Default 3.
    pub zstd_level: i32,
    /// File-name prefix of the parts, e.g. `shard-0001-of-0004-` for a shard's parts.
    pub part_prefix: String,
}

impl Default for WriteOptions {
    fn default() -> Self {
        WriteOptions {
            row_group_bytes: 64 << 20,
            part_bytes: 512 << 20,
            zstd_level: 3,
            part_prefix: String::new(),
        }
    }
}

/// What a finished writer wrote.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct WriteSummary {
    pub rows: u64,
    pub parts: Vec<PathBuf>,
}

struct OpenPart {
    writer: ArrowWriter<BufWriter<File>>,
    tmp: PathBuf,
    path: PathBuf,
}

/// Writes one table as a folder of Parquet part files, streaming, with atomic part commits.
pub struct TableWriter {
    dir: PathBuf,
    table: TableDef,
    schema: arrow::datatypes::SchemaRef,
    options: WriteOptions,
    props: WriterProperties,
    open: Option<OpenPart>,
    summary: WriteSummary,
}

impl std::fmt::Debug for TableWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TableWriter")
            .field("dir", &self.dir)
            .field("table", &self.table)
            .field("rows", &self.summary.rows)
            .finish_non_exhaustive()
    }
}

impl TableWriter {
    /// Starts writing `table` (a core table or a stage table) into folder `dir` (created if
    /// missing).
    pub fn create(
        dir: impl Into<PathBuf>,
        table: impl Into<TableDef>,
        options: WriteOptions,
    ) -> Result<Self, IoError> {
        let dir = dir.into();
        let table: TableDef = table.into();
        let schema = table.schema();
        // The schema's metadata (version, table, `datasets` features) also goes into the file's
        // own key-value metadata, where engines that ignore `ARROW:schema` find it.
        let mut key_values: Vec<KeyValue> = schema
            .metadata()
            .iter()
            .map(|(k, v)| KeyValue::new(k.clone(), v.clone()))
            .collect();
        key_values.sort_by(|a, b| a.key.cmp(&b.key));
        fs::create_dir_all(&dir).map_err(IoError::io("creating folder", &dir))?;
        let level = ZstdLevel::try_new(options.zstd_level).map_err(|source| IoError::Parquet {
            path: dir.clone(),
            source: Foreign(source),
        })?;
        let props = WriterProperties::builder()
            .set_compression(Compression::ZSTD(level))
            .set_max_row_group_bytes(Some(options.row_group_bytes))
            .set_max_row_group_row_count(Some(1 << 20))
            .set_key_value_metadata(Some(key_values))
            .set_created_by(format!("grasp {}", env!("CARGO_PKG_VERSION")))
            .build();
        Ok(TableWriter {
            dir,
            table,
            schema,
            options,
            props,
            open: None,
            summary: WriteSummary::default(),
        })
    }

    /// The folder being written.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Rows written so far.
    pub fn rows(&self) -> u64 {
        self.summary.rows
    }

    /// Appends a batch, validated against the table's schema.
    pub fn write(&mut self, batch: &RecordBatch) -> Result<(), IoError> {
        let batch = grasp_schema::with_table_schema(self.table, batch).map_err(|source| {
            IoError::Schema {
                path: self.dir.clone(),
                source,
            }
        })?;
        if batch.num_rows() == 0 {
            return Ok(());
        }
        if self.open.is_none() {
            self.open_part()?;
        }
        let part = self.open.as_mut().expect("open part");
        part.writer
            .write(&batch)
            .map_err(|source| IoError::Parquet {
                path: part.path.clone(),
                source: Foreign(source),
            })?;
        self.summary.rows += batch.num_rows() as u64;
        if part.writer.bytes_written() + part.writer.in_progress_size() >= self.options.part_bytes {
            self.close_part()?;
        }
        Ok(())
    }

    /// Appends records.
    pub fn write_records<R: Record>(&mut self, rows: &[R]) -> Result<(), IoError> {
        assert_eq!(R::TABLE.def(), self.table, "records of another table");
        let batch = grasp_schema::to_batch(rows).map_err(|source| IoError::Schema {
            path: self.dir.clone(),
            source,
        })?;
        self.write(&batch)
    }

    /// Appends serde rows of a stage table (`objects`, `executions`, …), converted against the
    /// table's schema.
    pub fn write_rows<R: serde::Serialize>(&mut self, rows: &[R]) -> Result<(), IoError> {
        let batch =
            crate::stage_table::rows_to_batch(self.schema.clone(), rows).map_err(|source| {
                IoError::Arrow {
                    path: self.dir.clone(),
                    source: Foreign(source),
                }
            })?;
        self.write(&batch)
    }

    /// Closes the open part and returns what was written. A table with no rows gets one empty
    /// part, so that its schema is on disk.
    pub fn finish(mut self) -> Result<WriteSummary, IoError> {
        if self.summary.parts.is_empty() && self.open.is_none() {
            self.open_part()?;
        }
        self.close_part()?;
        Ok(std::mem::take(&mut self.summary))
    }

    fn open_part(&mut self) -> Result<(), IoError> {
        let index = self.summary.parts.len();
        let path = self.dir.join(format!(
            "{}part-{index:05}.parquet",
            self.options.part_prefix
        ));
        let tmp = temp_path_for(&path);
        let file = File::create(&tmp).map_err(IoError::io("creating", &tmp))?;
        let writer = ArrowWriter::try_new(
            BufWriter::new(file),
            self.schema.clone(),
            Some(self.props.clone()),
        )
        .map_err(|source| IoError::Parquet {
            path: path.clone(),
            source: Foreign(source),
        })?;
        self.open = Some(OpenPart { writer, tmp, path });
        Ok(())
    }

    fn close_part(&mut self) -> Result<(), IoError> {
        let Some(part) = self.open.take() else {
            return Ok(());
        };
        let OpenPart { writer, tmp, path } = part;
        let buf = writer.into_inner().map_err(|source| IoError::Parquet {
            path: path.clone(),
            source: Foreign(source),
        })?;
        let file = buf
            .into_inner()
            .map_err(|e| IoError::io("flushing", &tmp)(e.into_error()))?;
        file.sync_all().map_err(IoError::io("syncing", &tmp))?;
        drop(file);
        fs::rename(&tmp, &path).map_err(IoError::io("renaming into place", &path))?;
        sync_dir(Some(&self.dir));
        self.summary.parts.push(path);
        Ok(())
    }
}

impl Drop for TableWriter {
    fn drop(&mut self) {
        // An unfinished part is abandoned: remove its temporary file.
        if let Some(part) = self.open.take() {
            drop(part.writer);
            let _ = fs::remove_file(&part.tmp);
        }
    }
}
