//! The declarative pipeline engine.
//!
//! A pipeline is a YAML file naming a workspace folder and a set of named stages, each with a
//! `kind`, `params` and `inputs` (other stages whose output tables it reads). The engine
//!
//! 1. parses it in two steps ([`spec`]: YAML → raw spec with `deny_unknown_fields`; [`plan`]:
//!    raw spec → validated plan, each kind validating its own params into a typed struct),
//!    with errors naming the file, line, column and stage;
//! 2. orders the stages as a DAG and fingerprints each one (kind, kind version, validated params,
//!    input fingerprints, external source files, engine version) like DVC or Dagster;
//! 3. runs the stale ones ([`run`]), independent stages in parallel, each into a staging folder
//!    committed by an atomic manifest rename, so a stage killed at any moment leaves the previous
//!    committed output intact;
//! 4. records every stage execution in the `runs` lineage table.
//!
//! Stage kinds implement [`StageKind`] and are collected in a [`Registry`] by the binary.

mod context;
pub mod contract;
mod error;
mod fingerprint;
mod kind;
mod lineage;
mod lock;
mod output;
pub mod plan;
pub mod run;
mod shards;
pub mod spec;
mod staleness;
pub mod status;

pub use context::{InputOutput, Shard, StageContext};
pub use contract::{Contract, Output, Read, Reads};
pub use error::{EngineError, StageError};
pub use kind::{DynStage, Registry, StageKind};
pub use plan::{Plan, PlannedStage};
pub use run::{RunOptions, RunSummary, StageOutcome, StageReport, run};
pub use status::{StageStatus, status};

/// The engine's code version, part of every fingerprint: a new engine reruns everything.
pub const ENGINE_VERSION: &str = env!("CARGO_PKG_VERSION");
