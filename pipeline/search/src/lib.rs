//! grasp-search: hyper-parameter search over `train` stages, as the reference study did it
//! with Optuna.
//!
//! * [`space`]: per-parameter distributions (uniform, log-uniform, int, categorical), any
//!   `train` param by its path (`optimizer.lr`, `batch_size`, `dropout`, `freeze`, …).
//! * [`sampler`]: random, grid, and TPE ([`tpe`], written here; the module says why).
//! * [`pruner`]: median pruning and (asynchronous) successive halving on the intermediate
//!   value each epoch reports.
//! * [`study`]: the trial loop, sequential or in rounds of parallel trials, deterministic per
//!   seed, journalled so an interrupted study resumes; failed trials are recorded and the
//!   search goes on. Generic over an [`Objective`](study::Objective): a `train` run in the
//!   stage, a cheap function in tests.
//! * [`trials`]: the `trials` table ([`TRIALS`]).
//! * [`stage`]: the `search` stage kind; its output is its best trial's `train` output plus
//!   `trials`, so `init_from: <search stage>` works as for a `train` stage.
//! * [`plots`]: optimisation history, parameter importance and slices for the report.

pub mod plots;
pub mod pruner;
pub mod sampler;
pub mod space;
pub mod stage;
pub mod study;
pub mod tpe;
pub mod trials;

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

pub use plots::{
    HistoryPoint, Importance, SlicePoint, optimization_history, param_importance, slices,
};
pub use pruner::PrunerConfig;
pub use sampler::SamplerConfig;
pub use space::{Distribution, ParamValues, Space};
pub use stage::{ObjectiveConfig, Search, SearchParams};
pub use study::{Journal, Objective, Reporter, StudyConfig, Trial, Verdict, run_study};
pub use trials::{TRIALS, TrialParam, TrialRecord, TrialState, read_trials, write_trials};

/// Which objective is better.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Direction {
    #[default]
    Maximize,
    Minimize,
}

impl Direction {
    /// Whether `a` is strictly better than `b`.
    pub fn is_better(self, a: f64, b: f64) -> bool {
        match self {
            Direction::Maximize => a > b,
            Direction::Minimize => a < b,
        }
    }

    /// The better of two values (`a` on ties).
    pub fn better_of(self, a: f64, b: f64) -> f64 {
        if self.is_better(b, a) { b } else { a }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Direction::Maximize => "maximize",
            Direction::Minimize => "minimize",
        }
    }
}

/// How a trial's per-epoch values become its objective.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Reduce {
    /// The best epoch's value (the `train` stage keeps that epoch's checkpoint as `best`).
    #[default]
    Best,
    /// The last epoch's value.
    Last,
}

impl Reduce {
    /// The objective of a trial that reported `values` (`None` when it reported none).
    pub fn apply(self, values: &[f64], direction: Direction) -> Option<f64> {
        match self {
            Reduce::Best => values
                .iter()
                .copied()
                .reduce(|a, b| direction.better_of(a, b)),
            Reduce::Last => values.last().copied(),
        }
    }
}

/// Errors of a search.
#[derive(Debug, thiserror::Error)]
pub enum SearchError {
    #[error("space.{param}: {message}")]
    Space { param: String, message: String },
    #[error("trials {path}: {message}")]
    Trials { path: PathBuf, message: String },
    #[error("{op} {path}")]
    Io {
        op: &'static str,
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error(transparent)]
    Table(#[from] grasp_io::IoError),
    #[error(transparent)]
    Train(#[from] grasp_train::TrainError),
    #[error("{0}")]
    Config(String),
}

impl SearchError {
    pub(crate) fn io(op: &'static str, path: &std::path::Path, source: std::io::Error) -> Self {
        SearchError::Io {
            op,
            path: path.to_owned(),
            source,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The io error is the source, not part of the message: the chain holds it once.
    #[test]
    fn an_io_error_shows_its_cause_once() {
        let e = SearchError::io(
            "reading",
            std::path::Path::new("/s/trial.json"),
            std::io::Error::other("disk full"),
        );
        assert_eq!(e.to_string(), "reading /s/trial.json");
        assert_eq!(
            grasp_schema::error::chain(&e).to_string(),
            "reading /s/trial.json: disk full"
        );
        let e = SearchError::from(grasp_io::IoError::io("listing", "/s")(
            std::io::Error::other("gone"),
        ));
        assert_eq!(
            grasp_schema::error::chain(&e).to_string(),
            "listing /s: gone"
        );
    }
}
