//! Reports: plots of grasp's tables (plotters, PNG and SVG) and the `report` stage that writes
//! them into a self-contained HTML page.
//!
//! - [`plot`]: figures as plain data (heatmap, violin with share bars, learning curves, bar
//!   charts and histograms, image grids with grasp overlays), each drawn to PNG and SVG;
//! - [`ReportStage`] (`kind: report`): runs the query files of `sql/` (see
//!   `grasp_eval::queries`) and `sql/report/` (see [`queries`]) with DataFusion over its inputs'
//!   tables and writes `report/index.html` with every figure, the SQL that made it in a
//!   collapsed `<details>`, and `report/figures.json` (the list of figures).
//!
//! The stage's modules, one per job:
//!
//! - `stage`: [`ReportParams`], [`ReportStage`] and its run, which calls the sections in order;
//! - `report`: the report under construction (SQL session, tables, figures) and its chart,
//!   image-grid and page writers ([`FigureEntry`]);
//! - [`queries`]: the report's own query files, `sql/report/*.sql`, and the filters around them;
//! - `sections`: one module per section or part of one (dataset card, samples, learning
//!   curves, accuracy heatmaps, violins, breakdowns, prediction overlays, closed loop, search);
//! - [`frame`]: query results as columns; [`html`]: the page; [`stats`]: the Wilson score
//!   interval of the closed-loop success rates.
//!
//! Text is drawn with the embedded `DejaVu Sans` font ([`font`]).

pub mod font;
pub mod frame;
pub mod html;
pub mod plot;
pub mod queries;
mod report;
mod sections;
mod stage;
pub mod stats;

pub use queries::sample_scenes_sql;
pub use report::FigureEntry;
pub use stage::{ReportParams, ReportStage};
