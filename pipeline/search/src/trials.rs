//! The `trials` table: one row per trial of a study.
//!
//! Defined here (Arrow schema with a doc on every field and a serde record, in the style of
//! `grasp-schema`), written as `trials/part-00000.parquet` of the `search` stage's output with
//! grasp-io's atomic file write, the schema version and table name in the file's metadata.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow::datatypes::{DataType, Field, Fields};
use grasp_schema::TableDef;
use grasp_schema::field as f;
use serde::{Deserialize, Serialize};

use crate::SearchError;

/// The `trials` table, owned by this crate.
pub const TRIALS: TableDef = TableDef::new(
    "trials",
    "One row per trial of a `search` stage's study: the searched params, how it ended \
     (complete, pruned, failed), the objective metric after each epoch, the objective, seconds \
     and seed.",
    env!("CARGO_PKG_NAME"),
    trials_fields,
);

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

fn trials_fields() -> Vec<Field> {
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
    vec![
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
    ]
}

/// Writes `rows` into a `trials` folder (outside a stage; the search stage writes through
/// `ctx.writer(TRIALS)`).
pub fn write_trials(dir: &Path, rows: &[TrialRecord]) -> Result<(), SearchError> {
    grasp_io::stage_table::write_rows(dir, TRIALS, rows)?;
    Ok(())
}

/// Reads every Parquet file of a `trials` folder, in file-name order, checking the schema.
pub fn read_trials(dir: &Path) -> Result<Vec<TrialRecord>, SearchError> {
    Ok(grasp_io::stage_table::read_rows(dir, TRIALS)?)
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
        let schema = TRIALS.schema();
        assert!(
            schema
                .fields()
                .iter()
                .all(|f| f.metadata().contains_key("doc"))
        );
        assert_eq!(schema.metadata()["grasp.table"], "trials");
    }
}
