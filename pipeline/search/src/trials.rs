//! The `trials` table: one row per trial of a study.
//!
//! Defined here (Arrow schema with a doc on every field and a serde record, in the style of
//! `grasp-schema`), written as `trials/part-00000.parquet` of the `search` stage's output with
//! grasp-io's atomic file write, the schema version and table name in the file's metadata.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow::datatypes::{DataType, Field, Fields, Schema};
use arrow::record_batch::RecordBatch;
use serde::{Deserialize, Serialize};

use crate::SearchError;

/// Name of the table (its folder in a stage output).
pub const TRIALS_TABLE: &str = "trials";

/// One sentence on what a row is (for `schemas/`).
pub const TRIALS_DOC: &str = "One row per trial of a `search` stage's study: the searched \
     params, how it ended (complete, pruned, failed), the objective metric after each epoch, \
     the objective, seconds and seed.";

/// How a trial ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrialState {
    /// Ran to its end (or its early stop): it has an objective.
    Complete,
    /// Stopped by the pruner.
    Pruned,
    /// Errored or diverged (non-finite value); `error` says why.
    Failed,
}

impl TrialState {
    pub fn as_str(self) -> &'static str {
        match self {
            TrialState::Complete => "complete",
            TrialState::Pruned => "pruned",
            TrialState::Failed => "failed",
        }
    }
}

/// One searched parameter of a trial.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialParam {
    /// Path in the `train` params, e.g. `optimizer.lr`.
    pub name: String,
    /// `float`, `int` or `categorical`.
    pub kind: String,
    /// The value as a number: floats and ints as they are, categoricals as the choice's
    /// index.
    pub value: f64,
    /// The value as text (the choice itself for categoricals).
    pub label: String,
}

/// One row of `trials`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialRecord {
    pub study: String,
    pub trial_id: u32,
    pub state: TrialState,
    pub params_json: String,
    pub params: Vec<TrialParam>,
    pub intermediate: Vec<f64>,
    pub objective: Option<f64>,
    pub direction: String,
    pub seconds: f64,
    pub seed: u64,
    pub sampler: String,
    pub error: Option<String>,
}

impl TrialRecord {
    /// The intermediate value at `epoch`, if reported.
    pub fn at(&self, epoch: usize) -> Option<f64> {
        self.intermediate.get(epoch).copied()
    }

    /// The params as a JSON object (path → value).
    pub fn param_values(&self) -> Result<crate::ParamValues, SearchError> {
        serde_json::from_str(&self.params_json).map_err(|e| SearchError::Trials {
            path: PathBuf::new(),
            message: format!("trial {}: params_json: {e}", self.trial_id),
        })
    }
}

fn f(name: &str, data_type: DataType, nullable: bool, doc: &str) -> Field {
    Field::new(name, data_type, nullable).with_metadata(HashMap::from([(
        grasp_schema::META_DOC.to_owned(),
        doc.to_owned(),
    )]))
}

/// The Arrow schema of `trials`, with the schema version and table name in its metadata.
pub fn trials_schema() -> Arc<Schema> {
    let param = Fields::from(vec![
        f(
            "name",
            DataType::Utf8,
            false,
            "Path of the parameter in the train params, e.g. optimizer.lr.",
        ),
        f("kind", DataType::Utf8, false, "float, int or categorical."),
        f(
            "value",
            DataType::Float64,
            false,
            "The value as a number; for categoricals the index of the choice.",
        ),
        f(
            "label",
            DataType::Utf8,
            false,
            "The value as text (the choice itself for categoricals).",
        ),
    ]);
    let fields = vec![
        f(
            "study",
            DataType::Utf8,
            false,
            "The search stage that ran the trial.",
        ),
        f(
            "trial_id",
            DataType::UInt32,
            false,
            "Trial number, from 0, in the order the sampler drew them.",
        ),
        f(
            "state",
            DataType::Utf8,
            false,
            "complete, pruned (stopped by the pruner) or failed (error or non-finite value).",
        ),
        f(
            "params_json",
            DataType::Utf8,
            false,
            "The searched parameters as a JSON object: path → value, as put into the train params.",
        ),
        f(
            "params",
            DataType::List(Arc::new(Field::new("item", DataType::Struct(param), false))),
            false,
            "The searched parameters as rows: name, kind, value (number or choice index), label.",
        ),
        f(
            "intermediate",
            DataType::List(Arc::new(Field::new("item", DataType::Float64, false))),
            false,
            "The objective metric after each epoch (index = epoch), as reported to the pruner.",
        ),
        f(
            "objective",
            DataType::Float64,
            true,
            "The trial's objective (the metric reduced over epochs); NULL unless complete.",
        ),
        f(
            "direction",
            DataType::Utf8,
            false,
            "maximize or minimize: which objective is better.",
        ),
        f(
            "seconds",
            DataType::Float64,
            false,
            "Wall-clock seconds the trial ran.",
        ),
        f(
            "seed",
            DataType::UInt64,
            false,
            "The train seed the trial ran with.",
        ),
        f(
            "sampler",
            DataType::Utf8,
            false,
            "What drew the params: random, grid, tpe, or tpe_startup (random before TPE starts).",
        ),
        f(
            "error",
            DataType::Utf8,
            true,
            "Why a failed trial failed; NULL otherwise.",
        ),
    ];
    Arc::new(Schema::new_with_metadata(
        fields,
        HashMap::from([
            (
                grasp_schema::META_SCHEMA_VERSION.to_owned(),
                grasp_schema::SCHEMA_VERSION.to_string(),
            ),
            (grasp_schema::META_TABLE.to_owned(), TRIALS_TABLE.to_owned()),
        ]),
    ))
}

fn terr(path: &Path, e: impl std::fmt::Display) -> SearchError {
    SearchError::Trials {
        path: path.to_owned(),
        message: e.to_string(),
    }
}

/// Rows → a batch with the canonical schema.
pub fn trials_batch(rows: &[TrialRecord]) -> Result<RecordBatch, arrow::error::ArrowError> {
    let schema = trials_schema();
    let batch = serde_arrow::to_record_batch(schema.fields(), &rows)
        .map_err(|e| arrow::error::ArrowError::ExternalError(Box::new(e)))?;
    RecordBatch::try_new(schema, batch.columns().to_vec())
}

/// Writes `rows` as `dir/part-00000.parquet` (zstd), atomically.
pub fn write_trials(dir: &Path, rows: &[TrialRecord]) -> Result<PathBuf, SearchError> {
    let path = dir.join("part-00000.parquet");
    let batch = trials_batch(rows).map_err(|e| terr(&path, e))?;
    let props = parquet::file::properties::WriterProperties::builder()
        .set_compression(parquet::basic::Compression::ZSTD(
            parquet::basic::ZstdLevel::try_new(3).expect("level 3"),
        ))
        .set_created_by(format!("grasp {}", env!("CARGO_PKG_VERSION")))
        .build();
    let mut bytes = Vec::new();
    let mut w = parquet::arrow::ArrowWriter::try_new(&mut bytes, batch.schema(), Some(props))
        .map_err(|e| terr(&path, e))?;
    w.write(&batch).map_err(|e| terr(&path, e))?;
    w.close().map_err(|e| terr(&path, e))?;
    grasp_io::write_atomic(&path, &bytes)?;
    Ok(path)
}

/// Reads every Parquet file of a `trials` folder, in file-name order, checking the columns.
pub fn read_trials(dir: &Path) -> Result<Vec<TrialRecord>, SearchError> {
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .map_err(|e| terr(dir, e))?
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
    let want = trials_schema();
    let mut out = Vec::new();
    for p in files {
        let file = std::fs::File::open(&p).map_err(|e| terr(&p, e))?;
        let reader = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(file)
            .and_then(parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::build)
            .map_err(|e| terr(&p, e))?;
        for batch in reader {
            let batch = batch.map_err(|e| terr(&p, e))?;
            for field in want.fields() {
                let Ok(have) = batch.schema().field_with_name(field.name()).cloned() else {
                    return Err(terr(&p, format!("missing column `{}`", field.name())));
                };
                if !have.data_type().equals_datatype(field.data_type()) {
                    return Err(terr(
                        &p,
                        format!(
                            "column `{}`: expected {}, found {}",
                            field.name(),
                            field.data_type(),
                            have.data_type()
                        ),
                    ));
                }
            }
            let rows: Vec<TrialRecord> =
                serde_arrow::from_record_batch(&batch).map_err(|e| terr(&p, e))?;
            out.extend(rows);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn record(id: u32) -> TrialRecord {
        TrialRecord {
            study: "s".into(),
            trial_id: id,
            state: if id == 1 {
                TrialState::Failed
            } else {
                TrialState::Complete
            },
            params_json: r#"{"optimizer.lr":0.001}"#.into(),
            params: vec![TrialParam {
                name: "optimizer.lr".into(),
                kind: "float".into(),
                value: 0.001,
                label: "0.001".into(),
            }],
            intermediate: vec![0.1, 0.2],
            objective: (id != 1).then_some(0.2),
            direction: "maximize".into(),
            seconds: 1.5,
            seed: 3,
            sampler: "random".into(),
            error: (id == 1).then(|| "diverged".into()),
        }
    }

    #[test]
    fn trials_round_trip_through_parquet_with_docs() {
        let dir = tempfile::tempdir().unwrap();
        let rows = vec![record(0), record(1)];
        write_trials(dir.path(), &rows).unwrap();
        assert_eq!(read_trials(dir.path()).unwrap(), rows);
        let schema = trials_schema();
        assert!(
            schema
                .fields()
                .iter()
                .all(|f| f.metadata().contains_key("doc"))
        );
        assert_eq!(schema.metadata()["grasp.table"], "trials");
    }
}
