//! The `report` stage kind: its params, and the run that builds a [`Report`] and fills it with
//! the sections of [`crate::sections`] in page order.

use std::collections::BTreeMap;

use grasp_engine::{StageContext, StageError, StageKind};
use grasp_eval::queries;
use serde::{Deserialize, Serialize};

use crate::html::Section;
use crate::report::{Report, err};
use crate::sections;

/// Params of a `report` stage.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ReportParams {
    /// Title of the page (default `grasp report`).
    #[serde(default = "default_title")]
    pub title: String,
    /// Also write an SVG beside every chart's PNG (default true). Image grids are PNG only.
    #[serde(default = "yes")]
    pub svg: bool,
    /// Scenes in the dataset card's sample grid, spread over the sources (default 12).
    #[serde(default = "default_samples")]
    pub samples: usize,
    /// Images per run and subset in the prediction overlays (default 8).
    #[serde(default = "default_overlays")]
    pub overlays: usize,
    /// Longest side of an image tile in the grids, pixels (default 256).
    #[serde(default = "default_tile_px")]
    pub tile_px: u32,
    /// Rows shown of each table in the page (default 60; the queries give all of them).
    #[serde(default = "default_table_rows")]
    pub table_rows: usize,
}

fn default_title() -> String {
    "grasp report".into()
}
fn yes() -> bool {
    true
}
fn default_samples() -> usize {
    12
}
fn default_overlays() -> usize {
    8
}
fn default_tile_px() -> u32 {
    256
}
fn default_table_rows() -> usize {
    60
}

impl Default for ReportParams {
    fn default() -> Self {
        ReportParams {
            title: default_title(),
            svg: true,
            samples: default_samples(),
            overlays: default_overlays(),
            tile_px: default_tile_px(),
            table_rows: default_table_rows(),
        }
    }
}

/// Writes `report/index.html`: plots and tables of its input stages' tables, each with the SQL
/// that made it, in sections data (`scenes`, `grasps`, `splits`), training (`metrics`) and
/// evaluation (`matches`, `predictions`), each present when its tables are.
#[derive(Debug, Default)]
pub struct ReportStage;

/// The artifact a report stage writes: `report/index.html` and its figures.
pub const REPORT: &str = "report";

impl StageKind for ReportStage {
    type Params = ReportParams;
    const KIND: &'static str = "report";
    const WRITES: &'static [grasp_engine::Output] = &[grasp_engine::Output::Artifact(REPORT)];

    /// Every table its query files read (`sql/*.sql` and `sql/report/*.sql`), each optional:
    /// every section draws what exists and says what is missing.
    fn reads(&self, _params: &Self::Params) -> grasp_engine::Reads {
        let mut names: Vec<&'static str> = queries::ALL
            .iter()
            .chain(crate::queries::ALL.iter())
            .flat_map(|q| q.tables.iter().copied())
            .collect();
        names.sort_unstable();
        names.dedup();
        names
            .into_iter()
            .fold(grasp_engine::Reads::new(), grasp_engine::Reads::optional)
    }

    fn describe(&self) -> &'static str {
        "an HTML report (report/index.html, PNG and SVG plots) of its inputs' tables: data, training, evaluation"
    }

    fn validate(&self, p: &ReportParams, inputs: &BTreeMap<String, String>) -> Result<(), String> {
        if inputs.is_empty() {
            return Err("a report stage needs inputs: the stages whose tables it reports".into());
        }
        if !(64..=1024).contains(&p.tile_px) {
            return Err(format!("tile_px must be in 64..=1024, got {}", p.tile_px));
        }
        if p.samples > 200 || p.overlays > 200 {
            return Err("samples and overlays are at most 200".into());
        }
        Ok(())
    }

    fn run(&self, params: &ReportParams, ctx: &StageContext) -> Result<(), StageError> {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .enable_all()
            .build()
            .map_err(|e| StageError::Other(Box::new(e)))?;
        let index = ctx.out_path("report/index.html")?;
        let dir = index.parent().expect("report folder").to_owned();
        let figures = rt.block_on(async {
            let (sql, tables) = grasp_eval::sql::session_for_inputs(&ctx.inputs, &ctx.tables)
                .await
                .map_err(|e| err(grasp_schema::error::Foreign(e)))?;
            ctx.info(format!(
                "tables: {}",
                tables.iter().cloned().collect::<Vec<_>>().join(", ")
            ));
            let inputs: Vec<String> = ctx
                .inputs
                .iter()
                .map(|i| format!("{} ({})", i.stage, i.kind))
                .collect();
            let mut report = Report {
                ctx: sql,
                tables,
                params: params.clone(),
                dir,
                figures: Vec::new(),
            };
            let sections = page_sections(&mut report).await?;
            let subtitle = format!(
                "Stage {} · inputs: {} · tables: {}",
                ctx.stage,
                inputs.join(", "),
                report.tables.iter().cloned().collect::<Vec<_>>().join(", ")
            );
            report.write(&index, &subtitle, &sections)?;
            Ok::<_, StageError>(report.figures)
        })?;
        ctx.info(format!("{} figures: {}", figures.len(), index.display()));
        Ok(())
    }
}

/// The page's sections in order, each present when its tables are: data (scenes), training
/// (metrics), evaluation (matches; a note with predictions only), closed loop (executions),
/// search (trials); a note when none is.
async fn page_sections(r: &mut Report) -> Result<Vec<Section>, StageError> {
    let mut out = Vec::new();
    if r.tables.contains("scenes") {
        out.push(sections::dataset::section(r).await?);
    }
    if r.tables.contains("metrics") {
        out.push(sections::learning_curves::section(r).await?);
    }
    if r.tables.contains("matches") {
        out.push(sections::evaluation(r).await?);
    } else if r.tables.contains("predictions") {
        out.push(sections::evaluation_without_matches());
    }
    if r.tables.contains("executions") {
        out.push(sections::closed_loop::section(r).await?);
    }
    if r.has(&queries::SEARCH_HISTORY) {
        out.push(sections::search::section(r).await?);
    }
    if out.is_empty() {
        out.push(sections::nothing(&r.tables));
    }
    Ok(out)
}
