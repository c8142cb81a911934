//! Reports: plots of grasp's tables (plotters, PNG and SVG) and the `report` stage that writes
//! them into a self-contained HTML page.
//!
//! - [`plot`]: figures as plain data (heatmap, violin with share bars, learning curves, bar
//!   charts and histograms, image grids with grasp overlays), each drawn to PNG and SVG;
//! - [`ReportStage`] (`kind: report`): runs the query files of `sql/` (see
//!   `grasp_eval::queries`) with DataFusion over its inputs' tables and writes
//!   `report/index.html` with every figure, the SQL that made it in a collapsed `<details>`,
//!   and `report/figures.json` (the list of figures).
//!
//! - [`stats`]: the Wilson score interval of the closed-loop success rates.
//!
//! Text is drawn with the embedded `DejaVu Sans` font ([`font`]).

pub mod font;
pub mod frame;
pub mod html;
pub mod plot;
mod stage;
pub mod stats;

pub use stage::{FigureEntry, ReportParams, ReportStage, sample_scenes_sql};
