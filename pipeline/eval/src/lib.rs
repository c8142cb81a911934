//! Evaluation of grasp predictions.
//!
//! - [`EvaluateStage`] (`kind: evaluate`) materialises the `matches` table: every prediction
//!   against every ground-truth rectangle of its scene, with the exact and the raster IoU and
//!   the angle difference, so the figures' SQL need not recompute geometry
//!   ([`MATCHES`], [`MatchRecord`]).
//! - [`queries`]: the query files of `sql/` (heatmap, violin statistics and density, learning
//!   curves, breakdowns, dataset card), compiled in.
//! - [`sql`]: a DataFusion session over a stage's inputs, every table by its bare name.
//! - [`bench`]: the heatmap query over a 10-million-row table ([`bench_heatmap`]).

pub mod bench;
pub mod matches;
pub mod queries;
pub mod sql;
mod stage;

pub use bench::{HeatmapBench, Layout, bench_heatmap};
pub use matches::{MATCHES, MatchOptions, MatchRecord, compute_matches, ground_truth};
pub use stage::{EvaluateParams, EvaluateStage};
