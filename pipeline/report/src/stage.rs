//! The `report` stage kind.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::{Path, PathBuf};

use datafusion::prelude::SessionContext;
use grasp_engine::{StageContext, StageError, StageKind};
use grasp_eval::queries::{self, Query, STANDARD_CELL, T_ANG, T_IOU};
use grasp_geom::GraspRect;
use grasp_schema::Metric;
use serde::{Deserialize, Serialize};

use crate::frame::{Frame, Group};
use crate::html::{self, Block, Section, ShownSql};
use crate::plot::{
    self, BarPanel, Bars, CurvePanel, CurveSeries, Figure, Heatmap, HistPanel, Histograms,
    ImageGrid, LearningCurves, Tile, Violin, ViolinColumn,
};
use crate::stats;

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
    const WRITES: &'static [&'static str] = &[REPORT];

    /// Whatever its inputs have: every section draws what exists and says what is missing.
    fn reads(&self, _params: &Self::Params) -> grasp_engine::Reads {
        grasp_eval::sql::known_tables()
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
            let (sql, tables) = grasp_eval::sql::session_for_inputs(&ctx.inputs)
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
            report.build(&index, &ctx.stage, &inputs).await?;
            Ok::<_, StageError>(report.figures)
        })?;
        ctx.info(format!("{} figures: {}", figures.len(), index.display()));
        Ok(())
    }
}

/// One written figure, for `report/figures.json`.
#[derive(Debug, Clone, Serialize)]
pub struct FigureEntry {
    pub section: &'static str,
    pub kind: &'static str,
    pub title: String,
    pub png: String,
    pub svg: Option<String>,
    pub sql: Vec<String>,
}

struct Report {
    ctx: SessionContext,
    tables: BTreeSet<String>,
    params: ReportParams,
    dir: PathBuf,
    figures: Vec<FigureEntry>,
}

fn err(e: impl std::error::Error + Send + Sync + 'static) -> StageError {
    StageError::Other(Box::new(e))
}

fn shown(q: &Query) -> ShownSql {
    ShownSql {
        label: q.file.to_owned(),
        sql: q.sql.to_owned(),
    }
}

fn inline(sql: &str) -> ShownSql {
    ShownSql {
        label: "inline (pipeline/report)".into(),
        sql: sql.to_owned(),
    }
}

fn quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', "''"))
}

/// The y-axis label, with its unit, of each learning-curve metric.
fn metric_label(metric: Metric) -> (&'static str, &'static str) {
    match metric {
        Metric::Loss => ("Loss", "loss (training objective)"),
        Metric::Mse => ("MSE", "MSE (normalised targets, squared)"),
        Metric::Rmse => ("RMSE", "RMSE (normalised targets)"),
        Metric::MeanIou => ("Mean best IoU", "mean IoU (0–1)"),
        Metric::MeanAngleErrDeg => ("Mean angle error", "mean angle error (°)"),
        Metric::Accuracy => (
            "Accuracy (labelled images)",
            "accuracy (share, IoU>0.25 & Δθ<30°)",
        ),
    }
}

fn subset_colour(subset: &str) -> usize {
    match subset {
        "train" => 0,
        "val" => 1,
        "test" => 2,
        _ => 3,
    }
}

impl Report {
    fn has(&self, q: &Query) -> bool {
        q.tables.iter().all(|t| self.tables.contains(*t))
    }

    async fn query(&self, sql: &str) -> Result<Frame, StageError> {
        grasp_eval::sql::run_query(&self.ctx, sql)
            .await
            .map(Frame::new)
            .map_err(err)
    }

    fn stem(&self, kind: &str) -> String {
        format!("fig-{:02}-{kind}", self.figures.len() + 1)
    }

    /// Renders a chart (PNG and, with `svg`, SVG) and returns its block.
    fn chart(
        &mut self,
        section: &'static str,
        kind: &'static str,
        fig: &impl Figure,
        title: &str,
        caption: String,
        sql: Vec<ShownSql>,
    ) -> Result<Block, StageError> {
        let stem = self.stem(kind);
        let w = plot::render(fig, &self.dir, &stem, self.params.svg).map_err(err)?;
        let (width, height) = fig.size();
        Ok(self.entry(
            section,
            kind,
            title,
            &w.png,
            w.svg.as_deref(),
            (width, height),
            caption,
            sql,
        ))
    }

    fn grid(
        &mut self,
        section: &'static str,
        kind: &'static str,
        grid: &ImageGrid,
        caption: String,
        sql: Vec<ShownSql>,
    ) -> Result<Block, StageError> {
        let stem = self.stem(kind);
        let png = self.dir.join(format!("{stem}.png"));
        let size = grid.write_png(&png).map_err(err)?;
        Ok(self.entry(
            section,
            kind,
            &grid.title.clone(),
            &png,
            None,
            size,
            caption,
            sql,
        ))
    }

    fn entry(
        &mut self,
        section: &'static str,
        kind: &'static str,
        title: &str,
        png: &Path,
        svg: Option<&Path>,
        (width, height): (u32, u32),
        caption: String,
        sql: Vec<ShownSql>,
    ) -> Block {
        let name = |p: &Path| p.file_name().expect("file").to_string_lossy().into_owned();
        self.figures.push(FigureEntry {
            section,
            kind,
            title: title.to_owned(),
            png: name(png),
            svg: svg.map(name),
            sql: sql.iter().map(|s| s.label.clone()).collect(),
        });
        Block::Figure {
            png: name(png),
            svg: svg.map(name),
            width,
            height,
            alt: title.to_owned(),
            caption,
            sql,
            half: matches!(kind, "heatmap" | "violin"),
        }
    }

    async fn build(
        &mut self,
        index: &Path,
        stage: &str,
        inputs: &[String],
    ) -> Result<(), StageError> {
        let mut sections = Vec::new();
        if self.tables.contains("scenes") {
            sections.push(self.data_section().await?);
        }
        if self.tables.contains("metrics") {
            sections.push(self.training_section().await?);
        }
        if self.tables.contains("matches") {
            sections.push(self.evaluation_section().await?);
        } else if self.tables.contains("predictions") {
            sections.push(Section {
                id: "evaluation",
                title: "Evaluation",
                intro: String::new(),
                blocks: vec![Block::Note(
                    "The inputs have predictions but no matches table: add an evaluate stage (kind: evaluate) and make it an input of this report.".into(),
                )],
            });
        }
        if self.tables.contains("executions") {
            sections.push(self.closed_loop_section().await?);
        }
        if self.has(&queries::SEARCH_HISTORY) {
            sections.push(self.search_section().await?);
        }
        if sections.is_empty() {
            sections.push(Section {
                id: "empty",
                title: "Nothing to report",
                intro: String::new(),
                blocks: vec![Block::Note(format!(
                    "None of the inputs has a scenes, metrics or matches table (found: {}).",
                    self.tables.iter().cloned().collect::<Vec<_>>().join(", ")
                ))],
            });
        }
        let subtitle = format!(
            "Stage {stage} · inputs: {} · tables: {}",
            inputs.join(", "),
            self.tables.iter().cloned().collect::<Vec<_>>().join(", ")
        );
        let footer = "Made by grasp's report stage. Every figure shows the SQL that made it; \
                      run it yourself with `grasp sql --file sql/<name>.sql`.";
        let page = html::page(&self.params.title, &subtitle, &sections, footer);
        grasp_io::write_atomic(index, page.as_bytes())?;
        let json = serde_json::to_string_pretty(&self.figures).expect("figures serialise");
        grasp_io::write_atomic(&self.dir.join("figures.json"), json.as_bytes())?;
        Ok(())
    }

    // ---------------------------------------------------------------- data

    async fn data_section(&mut self) -> Result<Section, StageError> {
        let mut blocks = Vec::new();
        if self.has(&queries::DATASET_SOURCES) {
            let f = self.query(queries::DATASET_SOURCES.sql).await?;
            let sources = f.str("source");
            let counts = |name: &str| -> Vec<f64> {
                f.i64(name).iter().map(|v| v.unwrap_or(0) as f64).collect()
            };
            let bars = Bars {
                title: "Dataset card: sources".into(),
                panels: vec![
                    BarPanel {
                        title: "Scenes".into(),
                        y_label: "scenes (views)".into(),
                        categories: sources.clone(),
                        values: counts("n_scenes"),
                        ..BarPanel::default()
                    },
                    BarPanel {
                        title: "Objects".into(),
                        y_label: "distinct objects".into(),
                        categories: sources.clone(),
                        values: counts("n_objects"),
                        ..BarPanel::default()
                    },
                    BarPanel {
                        title: "Positive grasps".into(),
                        y_label: "grasp rectangles (success)".into(),
                        categories: sources,
                        values: counts("n_positive"),
                        ..BarPanel::default()
                    },
                ],
            };
            blocks.push(Block::Heading("Sources".into()));
            blocks.push(self.chart(
                "data",
                "sources",
                &bars,
                "Dataset card: sources",
                "Scenes, objects and positive grasp rectangles per source.".into(),
                vec![shown(&queries::DATASET_SOURCES)],
            )?);
            blocks.push(Block::Table {
                caption: "Per source".into(),
                html: html::table(&f, self.params.table_rows),
                sql: vec![shown(&queries::DATASET_SOURCES)],
            });
        }
        if self.has(&queries::GRASP_PARAMS) {
            let f = self.query(queries::GRASP_PARAMS.sql).await?;
            if f.is_empty() {
                blocks.push(Block::Note(
                    "No positive grasp rectangles: no parameter histograms.".into(),
                ));
            } else {
                let (param, source, lo, hi, n) = (
                    f.str("parameter"),
                    f.str("source"),
                    f.f64("bin_lo"),
                    f.f64("bin_hi"),
                    f.i64("n"),
                );
                let mut panels = Vec::new();
                for (p, title, x_label) in [
                    (
                        "width_px",
                        "Gripper opening (width_px)",
                        "opening width (px)",
                    ),
                    ("jaw_px", "Finger-pad size (jaw_px)", "jaw size (px)"),
                    (
                        "theta_deg",
                        "Opening-axis angle θ",
                        "θ (°, counter-clockwise)",
                    ),
                ] {
                    let mut series: BTreeMap<String, Vec<(f64, f64, f64)>> = BTreeMap::new();
                    for i in (0..f.len()).filter(|&i| param[i] == p) {
                        series.entry(source[i].clone()).or_default().push((
                            lo[i].unwrap_or_default(),
                            hi[i].unwrap_or_default(),
                            n[i].unwrap_or_default() as f64,
                        ));
                    }
                    panels.push(HistPanel {
                        title: title.into(),
                        x_label: x_label.into(),
                        series: series.into_iter().collect(),
                    });
                }
                let fig = Histograms {
                    title: "Dataset card: grasp parameters (positive rectangles)".into(),
                    panels,
                };
                blocks.push(Block::Heading("Grasp parameters".into()));
                blocks.push(self.chart(
                    "data",
                    "grasp-params",
                    &fig,
                    "Grasp-parameter histograms",
                    "Histograms of the positive rectangles' opening width (10 px bins), jaw size (5 px) and angle (10°), per source.".into(),
                    vec![shown(&queries::GRASP_PARAMS)],
                )?);
            }
        }
        if self.has(&queries::LABEL_YIELD) {
            let f = self.query(queries::LABEL_YIELD.sql).await?;
            if !f.is_empty() {
                let (object, sampler, liftable) =
                    (f.str("object_id"), f.str("sampler"), f.bool("liftable"));
                let unliftable: BTreeSet<&String> = (0..f.len())
                    .filter(|&i| sampler[i] == "all" && liftable[i] == Some(false))
                    .map(|i| &object[i])
                    .collect();
                blocks.push(Block::Heading(
                    "Simulated labels: successes per object and sampler".into(),
                ));
                if !unliftable.is_empty() {
                    blocks.push(Block::Note(format!(
                        "Never lifted by any trial, so no positive label (e.g. wider than the gripper opens): {}. Their scenes are left out of rectangle accuracy (no positive ground truth), not counted as model failures.",
                        unliftable
                            .iter()
                            .map(|s| s.as_str())
                            .collect::<Vec<_>>()
                            .join(", ")
                    )));
                }
                blocks.push(Block::Table {
                    caption: "Monte-Carlo label trials (label_source sim_trial) per object and grasp sampler (reference: the reference's random draw; antipodal: proposals across the object; all: every sampler): scenes, trials, successes, success rate, scenes with at least one success, and whether any trial lifted the object".into(),
                    html: html::table(&f, self.params.table_rows),
                    sql: vec![shown(&queries::LABEL_YIELD)],
                });
            }
        }
        if self.has(&queries::SPLIT_COUNTS) {
            let f = self.query(queries::SPLIT_COUNTS.sql).await?;
            blocks.push(Block::Heading("Splits".into()));
            blocks.push(Block::Table {
                caption: "Scenes and objects per split scheme, fold and subset".into(),
                html: html::table(&f, self.params.table_rows),
                sql: vec![shown(&queries::SPLIT_COUNTS)],
            });
        }
        if self.params.samples > 0 {
            blocks.push(Block::Heading("Samples".into()));
            blocks.push(self.sample_grid().await?);
        }
        Ok(Section {
            id: "data",
            title: "Data",
            intro: "What the pipeline's scenes and grasp labels hold (the dataset card).".into(),
            blocks,
        })
    }

    async fn ground_truth(
        &self,
        scenes: &[String],
    ) -> Result<(String, HashMap<String, Vec<GraspRect>>), StageError> {
        let mut gt: HashMap<String, Vec<GraspRect>> = HashMap::new();
        if !self.tables.contains("grasps") || scenes.is_empty() {
            return Ok((String::new(), gt));
        }
        let ids: BTreeSet<&String> = scenes.iter().collect();
        let list = ids.iter().map(|s| quote(s)).collect::<Vec<_>>().join(", ");
        let sql = format!(
            "-- DISTINCT: a grasp row that several stages publish is drawn once.\nSELECT DISTINCT scene_id, grasp_index, x_px, y_px, width_px, jaw_px, theta_rad\nFROM grasps\nWHERE success AND scene_id IN ({list})\nORDER BY scene_id, grasp_index"
        );
        let f = self.query(&sql).await?;
        let (id, x, y, w, j, t) = (
            f.str("scene_id"),
            f.f64("x_px"),
            f.f64("y_px"),
            f.f64("width_px"),
            f.f64("jaw_px"),
            f.f64("theta_rad"),
        );
        for i in 0..f.len() {
            gt.entry(id[i].clone()).or_default().push(GraspRect {
                x_px: x[i].unwrap_or_default(),
                y_px: y[i].unwrap_or_default(),
                width_px: w[i].unwrap_or_default(),
                jaw_px: j[i].unwrap_or_default(),
                theta_rad: t[i].unwrap_or_default(),
            });
        }
        Ok((sql, gt))
    }

    async fn sample_grid(&mut self) -> Result<Block, StageError> {
        let n = self.params.samples;
        let sql = sample_scenes_sql(n);
        let f = self.query(&sql).await?;
        let (ids, sources, objects, pngs) = (
            f.str("scene_id"),
            f.str("source"),
            f.str("object_id"),
            f.bytes("png"),
        );
        let (gt_sql, gt) = self.ground_truth(&ids).await?;
        let mut tiles = Vec::new();
        for i in 0..f.len() {
            let Some(png) = &pngs[i] else { continue };
            let image = plot::grid::decode_png(png, &ids[i]).map_err(err)?;
            let rects = gt.get(&ids[i]).cloned().unwrap_or_default();
            tiles.push(Tile {
                label: vec![
                    format!("{} · {}", sources[i], objects[i]),
                    format!("{} positive grasps", rects.len()),
                ],
                image,
                gt: rects,
                preds: Vec::new(),
                verdict: None,
            });
        }
        let grid = ImageGrid {
            title: "Dataset card: sample scenes with their positive grasp rectangles".into(),
            tiles,
            tile_px: self.params.tile_px,
            columns: 4,
        };
        let mut sql = vec![inline(&sql)];
        if !gt_sql.is_empty() {
            sql.push(inline(&gt_sql));
        }
        self.grid(
            "data",
            "samples",
            &grid,
            "Sample scenes (RGB) with every positive ground-truth rectangle in green; labels: source · object.".into(),
            sql,
        )
    }

    // ---------------------------------------------------------------- training

    async fn training_section(&mut self) -> Result<Section, StageError> {
        let f = self.query(queries::LEARNING_CURVES.sql).await?;
        let (run, phase, first, metric, epoch) = (
            f.str("run_id"),
            f.str("phase"),
            f.i64("first_epoch"),
            f.str("metric"),
            f.i64("epoch"),
        );
        let values: Vec<(&str, Vec<Option<f64>>)> = ["train", "val", "test"]
            .into_iter()
            .map(|s| (s, f.f64(s)))
            .collect();
        let runs: BTreeSet<&String> = run.iter().collect();
        let mut blocks = Vec::new();
        for r in runs {
            // Phases by first epoch.
            let mut phases: Vec<(i64, String)> = (0..f.len())
                .filter(|&i| &run[i] == r)
                .map(|i| (first[i].unwrap_or_default(), phase[i].clone()))
                .collect();
            phases.sort();
            phases.dedup();
            let mut panels = Vec::new();
            for m in Metric::ALL {
                let mut series = Vec::new();
                for (pi, (_, ph)) in phases.iter().enumerate() {
                    for (subset, vals) in &values {
                        let points: Vec<(f64, f64)> = (0..f.len())
                            .filter(|&i| &run[i] == r && metric[i] == m.name() && &phase[i] == ph)
                            .filter_map(|i| {
                                vals[i].map(|v| (epoch[i].unwrap_or_default() as f64, v))
                            })
                            .collect();
                        if !points.is_empty() {
                            series.push(CurveSeries {
                                label: if phases.len() > 1 {
                                    format!("{subset} · {ph}")
                                } else {
                                    (*subset).to_owned()
                                },
                                colour: subset_colour(subset),
                                marker: pi,
                                points,
                                line: true,
                            });
                        }
                    }
                }
                if !series.is_empty() {
                    let (title, y_label) = metric_label(m);
                    panels.push(CurvePanel {
                        title: title.into(),
                        x_label: "epoch".into(),
                        y_label: y_label.into(),
                        series,
                        phase_starts: phases
                            .iter()
                            .skip(1)
                            .map(|(e, p)| (*e as f64, p.clone()))
                            .collect(),
                        rising: m.higher_is_better(),
                    });
                }
            }
            if panels.is_empty() {
                continue;
            }
            let fig = LearningCurves {
                title: format!("Learning curves · {r}"),
                subtitle: format!(
                    "phases: {} · train vs validation per epoch",
                    phases
                        .iter()
                        .map(|p| p.1.clone())
                        .collect::<Vec<_>>()
                        .join(" → ")
                ),
                panels,
            };
            let title = fig.title.clone();
            blocks.push(self.chart(
                "training",
                "curves",
                &fig,
                &title,
                "Per epoch: train (blue) vs validation (orange); marker shape = phase, grey lines = phase starts.".into(),
                vec![shown(&queries::LEARNING_CURVES)],
            )?);
        }
        if blocks.is_empty() {
            blocks.push(Block::Note("The metrics table has no values.".into()));
        }
        Ok(Section {
            id: "training",
            title: "Training",
            intro: "Learning curves from the metrics table.".into(),
            blocks,
        })
    }

    // ---------------------------------------------------------------- search

    /// Hyper-parameter search: optimisation history, parameter importance and slice plots per
    /// study, from the `trials` table.
    async fn search_section(&mut self) -> Result<Section, StageError> {
        let mut blocks = Vec::new();
        let hist = self.query(queries::SEARCH_HISTORY.sql).await?;
        let imp = self.query(queries::SEARCH_IMPORTANCE.sql).await?;
        let slices = self.query(queries::SEARCH_SLICES.sql).await?;
        let (h_study, h_trial, h_state, h_obj, h_best) = (
            hist.str("study"),
            hist.i64("trial_id"),
            hist.str("state"),
            hist.f64("objective"),
            hist.f64("best_so_far"),
        );
        let studies: BTreeSet<String> = h_study.iter().cloned().collect();
        for study in &studies {
            let rows: Vec<usize> = (0..hist.len()).filter(|&i| &h_study[i] == study).collect();
            let pts = |f: &dyn Fn(usize) -> Option<f64>| -> Vec<(f64, f64)> {
                rows.iter()
                    .filter_map(|&i| f(i).map(|v| (h_trial[i].unwrap_or_default() as f64, v)))
                    .collect()
            };
            let n_pruned = rows.iter().filter(|&&i| h_state[i] == "pruned").count();
            let n_failed = rows.iter().filter(|&&i| h_state[i] == "failed").count();
            let history = LearningCurves {
                title: format!("Search `{study}`: optimisation history"),
                subtitle: format!(
                    "{} trials ({} pruned, {} failed)",
                    rows.len(),
                    n_pruned,
                    n_failed
                ),
                panels: vec![CurvePanel {
                    title: "Objective per trial".into(),
                    x_label: "trial".into(),
                    y_label: "objective".into(),
                    series: vec![
                        CurveSeries {
                            label: "complete trial".into(),
                            colour: 0,
                            marker: 0,
                            points: pts(&|i| h_obj[i]),
                            line: false,
                        },
                        CurveSeries {
                            label: "best so far".into(),
                            colour: 1,
                            marker: 3,
                            points: pts(&|i| h_best[i]),
                            line: true,
                        },
                    ],
                    phase_starts: Vec::new(),
                    rising: true,
                }],
            };
            blocks.push(Block::Heading(format!("Study `{study}`")));
            let title = history.title.clone();
            blocks.push(self.chart(
                "search",
                "search-history",
                &history,
                &title,
                "Each complete trial's objective (pruned and failed trials have none) and the best so far.".into(),
                vec![shown(&queries::SEARCH_HISTORY)],
            )?);
            let (i_study, i_param, i_imp) =
                (imp.str("study"), imp.str("param"), imp.f64("importance"));
            let irows: Vec<usize> = (0..imp.len()).filter(|&i| &i_study[i] == study).collect();
            if !irows.is_empty() {
                let bars = Bars {
                    title: format!("Search `{study}`: parameter importance"),
                    panels: vec![BarPanel {
                        title: "Share of the objective's variance (η², normalised)".into(),
                        y_label: "importance".into(),
                        categories: irows.iter().map(|&i| i_param[i].clone()).collect(),
                        values: irows
                            .iter()
                            .map(|&i| (i_imp[i].unwrap_or(0.0) * 1000.0).round() / 1000.0)
                            .collect(),
                        y_max: Some(1.0),
                        value_labels: irows
                            .iter()
                            .map(|&i| format!("{:.2}", i_imp[i].unwrap_or(0.0)))
                            .collect(),
                        ..BarPanel::default()
                    }],
                };
                let title = bars.title.clone();
                blocks.push(self.chart(
                    "search",
                    "search-importance",
                    &bars,
                    &title,
                    "First-order variance split over binned marginals (categoricals: one bin per choice; numbers: quartiles): a ranking, biased upward with few trials.".into(),
                    vec![shown(&queries::SEARCH_IMPORTANCE)],
                )?);
            }
            let (s_study, s_param, s_value, s_obj) = (
                slices.str("study"),
                slices.str("param"),
                slices.f64("value"),
                slices.f64("objective"),
            );
            let params: BTreeSet<String> = (0..slices.len())
                .filter(|&i| &s_study[i] == study)
                .map(|i| s_param[i].clone())
                .collect();
            let mut panels = Vec::new();
            for param in &params {
                let mut points: Vec<(f64, f64)> = (0..slices.len())
                    .filter(|&i| &s_study[i] == study && &s_param[i] == param)
                    .filter_map(|i| Some((s_value[i]?, s_obj[i]?)))
                    .collect();
                // Log-scale parameters are shown as log10: positive, over a decade or more,
                // and bunched at the low end on a linear axis (half the trials in its lowest
                // tenth, as a log-uniform draw gives).
                let (lo, hi) = points.iter().fold((f64::INFINITY, 0.0f64), |(a, b), p| {
                    (a.min(p.0), b.max(p.0))
                });
                let low_end = points.iter().filter(|p| p.0 < lo + 0.1 * (hi - lo)).count();
                let log = lo > 0.0 && hi / lo >= 10.0 && 2 * low_end >= points.len();
                if log {
                    for p in &mut points {
                        p.0 = p.0.log10();
                    }
                }
                panels.push(CurvePanel {
                    title: param.clone(),
                    x_label: if log {
                        format!("log10({param})")
                    } else {
                        param.clone()
                    },
                    y_label: "objective".into(),
                    series: vec![CurveSeries {
                        label: "complete trial".into(),
                        colour: 0,
                        marker: 0,
                        points,
                        line: false,
                    }],
                    phase_starts: Vec::new(),
                    rising: true,
                });
            }
            if !panels.is_empty() {
                let fig = LearningCurves {
                    title: format!("Search `{study}`: slices"),
                    subtitle:
                        "objective against each searched parameter (categoricals: choice index)"
                            .into(),
                    panels,
                };
                let title = fig.title.clone();
                blocks.push(self.chart(
                    "search",
                    "search-slices",
                    &fig,
                    &title,
                    "One scatter per parameter over the complete trials.".into(),
                    vec![shown(&queries::SEARCH_SLICES)],
                )?);
            }
        }
        blocks.push(Block::Table {
            caption: "Trials".into(),
            html: html::table(&hist, self.params.table_rows),
            sql: vec![shown(&queries::SEARCH_HISTORY)],
        });
        Ok(Section {
            id: "search",
            title: "Hyper-parameter search",
            intro: "The search stages' studies: trials, pruning and which parameters mattered."
                .into(),
            blocks,
        })
    }

    // ---------------------------------------------------------------- closed loop

    /// Simulated grasp success: the executed predictions' lift rate with its sample size and
    /// 95 % Wilson interval beside the random-trial baseline of the same scenes
    /// (`sql/closed_loop_baseline.sql`), their rectangle accuracy (`sql/closed_loop_summary.sql`),
    /// and the per-scene table.
    async fn closed_loop_section(&mut self) -> Result<Section, StageError> {
        let mut blocks = Vec::new();
        let baseline = if self.has(&queries::CLOSED_LOOP_BASELINE) {
            Some(self.query(queries::CLOSED_LOOP_BASELINE.sql).await?)
        } else {
            None
        };
        let summary = if self.has(&queries::CLOSED_LOOP_SUMMARY) {
            Some(self.query(queries::CLOSED_LOOP_SUMMARY.sql).await?)
        } else {
            None
        };
        let pct = |v: Option<f64>| v.map(|v| (v * 1000.0).round() / 10.0);
        let rate_label = |k: i64, n: i64| {
            if n > 0 {
                format!("{:.0}% ({k}/{n})", 100.0 * k as f64 / n as f64)
            } else {
                "none ran".to_owned()
            }
        };
        let mut panels = Vec::new();
        let mut sql = Vec::new();
        // The model's lift rate (from either query: both compute it the same way) and the
        // random-trial baseline beside it.
        if let Some(f) = baseline.as_ref().or(summary.as_ref()) {
            let groups = Group::of_rows(f);
            let (n, k, lo, hi) = (
                f.i64("n_executed"),
                f.i64("n_lifted"),
                f.f64("success_lo"),
                f.f64("success_hi"),
            );
            let mut p = BarPanel {
                title: "Objects lifted in the simulator (95 % Wilson interval)".into(),
                y_label: "executed grasps that lifted the object (%)".into(),
                y_max: Some(100.0),
                ..BarPanel::default()
            };
            let base_cols = baseline.as_ref().map(|b| {
                (
                    b.i64("n_trials"),
                    b.i64("n_trials_lifted"),
                    b.f64("baseline_lo"),
                    b.f64("baseline_hi"),
                )
            });
            for (i, g) in groups.iter().enumerate() {
                let (n, k) = (n[i].unwrap_or_default(), k[i].unwrap_or_default());
                p.categories
                    .push(format!("{} {} · {}", g.phase, g.checkpoint, g.subset));
                p.values.push(if n > 0 {
                    100.0 * k as f64 / n as f64
                } else {
                    0.0
                });
                p.intervals
                    .push(lo[i].zip(hi[i]).map(|(a, b)| (a * 100.0, b * 100.0)));
                p.colours.push(0);
                p.value_labels.push(rate_label(k, n));
                if let Some((trials, lifted, b_lo, b_hi)) = &base_cols {
                    let (bn, bk) = (trials[i].unwrap_or_default(), lifted[i].unwrap_or_default());
                    // The label stage's trials of the reference's random sampler.
                    p.categories.push("random trials".into());
                    p.values.push(if bn > 0 {
                        100.0 * bk as f64 / bn as f64
                    } else {
                        0.0
                    });
                    p.intervals
                        .push(b_lo[i].zip(b_hi[i]).map(|(a, c)| (a * 100.0, c * 100.0)));
                    p.colours.push(1);
                    p.value_labels.push(if bn > 0 {
                        rate_label(bk, bn)
                    } else {
                        "no trials".to_owned()
                    });
                }
            }
            panels.push(p);
            if baseline.is_some() {
                sql.push(shown(&queries::CLOSED_LOOP_BASELINE));
            }
        }
        if let Some(f) = summary.as_ref() {
            let groups = Group::of_rows(f);
            let (scored, correct, accuracy) = (
                f.i64("n_rect_scored"),
                f.i64("n_rect_correct"),
                f.f64("rect_accuracy"),
            );
            let mut p = BarPanel {
                title: "Rectangle metric (IoU > 0.25, Δθ < 30°), same predictions".into(),
                y_label: "labelled images correct (%)".into(),
                y_max: Some(100.0),
                ..BarPanel::default()
            };
            for (i, g) in groups.iter().enumerate() {
                let (n, k) = (
                    scored[i].unwrap_or_default().max(0) as u64,
                    correct[i].unwrap_or_default().max(0) as u64,
                );
                p.categories
                    .push(format!("{} {} · {}", g.phase, g.checkpoint, g.subset));
                p.values.push(pct(accuracy[i]).unwrap_or(0.0));
                p.intervals.push(
                    stats::wilson_interval(k, n, stats::Z95).map(|(a, b)| (a * 100.0, b * 100.0)),
                );
                p.colours.push(2);
                p.value_labels.push(if n > 0 {
                    rate_label(k as i64, n as i64)
                } else {
                    "no labels".to_owned()
                });
            }
            panels.push(p);
            sql.push(shown(&queries::CLOSED_LOOP_SUMMARY));
        }
        if !panels.is_empty() {
            let bars = Bars {
                title: "Simulated grasp success (closed loop) beside the random-trial baseline"
                    .into(),
                panels,
            };
            blocks.push(self.chart(
                "closed-loop",
                "closed-loop",
                &bars,
                "Simulated grasp success",
                "Left: the share of each model's executed top-1 predictions that lifted the object (blue), beside the share of the random Monte-Carlo grasp trials (the reference's sampler) that labelled the same scenes (orange: the baseline a model must beat); whiskers are 95 % Wilson score intervals, labels give lifted/executed. Right, when an evaluate stage is an input: the rectangle metric of the same predictions, over those whose scene has a positive label (Wilson interval likewise).".into(),
                sql,
            )?);
        }
        match &baseline {
            Some(f) => blocks.push(Block::Table {
                caption: "Lift rate and the random-trial baseline per group: sample sizes, 95 % Wilson intervals, and the lift rate over the baseline".into(),
                html: html::table(f, self.params.table_rows),
                sql: vec![shown(&queries::CLOSED_LOOP_BASELINE)],
            }),
            None => blocks.push(Block::Note(
                "No grasps table among the inputs: add the label stage of the executed scenes to this report's inputs for the random-trial baseline.".into(),
            )),
        }
        if let Some(f) = &summary {
            blocks.push(Block::Table {
                caption: "Per group: executed, lifted (with the 95 % Wilson interval), rectangle-scored and correct, and where the two verdicts disagree (n_rect_only: a correct rectangle that failed to lift; n_lift_only: lifted although the rectangle is wrong). n_no_positive and n_not_evaluated: executions the rectangle metric cannot score (no positive label; no matches rows)".into(),
                html: html::table(f, self.params.table_rows),
                sql: vec![shown(&queries::CLOSED_LOOP_SUMMARY)],
            });
            let per_scene = self.query(queries::CLOSED_LOOP.sql).await?;
            blocks.push(Block::Table {
                caption: "Per scene".into(),
                html: html::table(&per_scene, self.params.table_rows),
                sql: vec![shown(&queries::CLOSED_LOOP)],
            });
        } else {
            blocks.push(Block::Note(
                "The inputs have executions but no matches table: add the evaluate stage of the same predictions to this report's inputs to relate physical success to the rectangle metric.".into(),
            ));
        }
        Ok(Section {
            id: "closed-loop",
            title: "Simulated grasp success",
            intro: "Predicted grasps executed by the simulated gripper (closed loop): physical success, not only rectangle overlap, with its sample size, a 95 % interval and the random-grasp baseline of the same scenes.".into(),
            blocks,
        })
    }

    // ---------------------------------------------------------------- evaluation

    async fn evaluation_section(&mut self) -> Result<Section, StageError> {
        let mut blocks = Vec::new();
        // Heatmaps.
        let f = self.query(queries::HEATMAP.sql).await?;
        let groups = Group::of_rows(&f);
        let (ti, ta, acc, n_img, n_none) = (
            f.f64("t_iou"),
            f.i64("t_ang"),
            f.f64("accuracy"),
            f.i64("n_images"),
            f.i64("n_no_positive"),
        );
        let mut by_group: BTreeMap<Group, Vec<usize>> = BTreeMap::new();
        for (i, g) in groups.iter().enumerate() {
            by_group.entry(g.clone()).or_default().push(i);
        }
        let index = |t: f64| T_IOU.iter().position(|v| (v - t).abs() < 1e-9);
        let std_cell = (
            index(STANDARD_CELL.0).expect("standard IoU in grid"),
            T_ANG
                .iter()
                .position(|a| *a == STANDARD_CELL.1)
                .expect("standard angle in grid"),
        );
        blocks.push(Block::Heading("Accuracy over the threshold grid".into()));
        for (g, rows) in &by_group {
            let mut grid = vec![vec![None; T_ANG.len()]; T_IOU.len()];
            let (mut n, mut none) = (0, 0);
            for &i in rows {
                if let (Some(a), Some(b)) = (
                    ti[i].and_then(index),
                    ta[i].and_then(|t| T_ANG.iter().position(|v| *v == t)),
                ) {
                    grid[a][b] = acc[i];
                }
                n = n_img[i].unwrap_or_default();
                none = n_none[i].unwrap_or_default();
            }
            let standard = grid[std_cell.0][std_cell.1]
                .map_or_else(|| "none".to_owned(), |a| format!("{:.1}%", a * 100.0));
            let fig = Heatmap {
                title: format!("Accuracy · {}", g.label()),
                subtitle: format!(
                    "{n} images with a positive label{} · outlined: the standard cell IoU > 0.25, Δθ < 30° = {standard}",
                    if none > 0 {
                        format!(" ({none} without: excluded)")
                    } else {
                        String::new()
                    }
                ),
                t_iou: T_IOU.to_vec(),
                t_ang: T_ANG.to_vec(),
                accuracy: grid,
                highlight: Some(std_cell),
            };
            let title = fig.title.clone();
            blocks.push(self.chart(
                "evaluation",
                "heatmap",
                &fig,
                &title,
                format!("Share of the {n} images with at least one positive ground-truth grasp whose top-1 prediction matches one with IoU > t_iou and angle difference < t_ang. {none} predicted images whose scene has no positive label are left out: accuracy is over labelled scenes only, as the trainer computes it (schemas/README.md)."),
                vec![shown(&queries::HEATMAP)],
            )?);
        }
        // Violins.
        let stats = self.query(queries::VIOLIN.sql).await?;
        let dens = self.query(queries::VIOLIN_DENSITY.sql).await?;
        let mut density: HashMap<(Group, i64), Vec<(f64, f64)>> = HashMap::new();
        {
            let (g, t, a, d) = (
                Group::of_rows(&dens),
                dens.f64("t_iou"),
                dens.f64("angle_deg"),
                dens.f64("density"),
            );
            for i in 0..dens.len() {
                let key = (
                    g[i].clone(),
                    (t[i].unwrap_or_default() * 100.0).round() as i64,
                );
                density
                    .entry(key)
                    .or_default()
                    .push((a[i].unwrap_or_default(), d[i].unwrap_or_default()));
            }
        }
        let bw: HashMap<(Group, i64), f64> = {
            let (g, t, h) = (
                Group::of_rows(&dens),
                dens.f64("t_iou"),
                dens.f64("bandwidth_deg"),
            );
            (0..dens.len())
                .map(|i| {
                    (
                        (
                            g[i].clone(),
                            (t[i].unwrap_or_default() * 100.0).round() as i64,
                        ),
                        h[i].unwrap_or(1.0),
                    )
                })
                .collect()
        };
        let sg = Group::of_rows(&stats);
        let mut columns: BTreeMap<Group, Vec<ViolinColumn>> = BTreeMap::new();
        let (t, nm, share, q1, med, q3, wl, wh, mn, mx, n_images) = (
            stats.f64("t_iou"),
            stats.i64("n_meeting"),
            stats.f64("share"),
            stats.f64("q1"),
            stats.f64("median"),
            stats.f64("q3"),
            stats.f64("whisker_low"),
            stats.f64("whisker_high"),
            stats.f64("min_err"),
            stats.f64("max_err"),
            stats.i64("n_images"),
        );
        let mut images: BTreeMap<Group, i64> = BTreeMap::new();
        for i in 0..stats.len() {
            let key = (
                sg[i].clone(),
                (t[i].unwrap_or_default() * 100.0).round() as i64,
            );
            images.insert(sg[i].clone(), n_images[i].unwrap_or_default());
            columns
                .entry(sg[i].clone())
                .or_default()
                .push(ViolinColumn {
                    t_iou: t[i].unwrap_or_default(),
                    n_meeting: nm[i].unwrap_or_default(),
                    share: share[i].unwrap_or_default(),
                    q1: q1[i],
                    median: med[i],
                    q3: q3[i],
                    whisker_low: wl[i],
                    whisker_high: wh[i],
                    min_err: mn[i],
                    max_err: mx[i],
                    bandwidth_deg: bw.get(&key).copied(),
                    density: density.remove(&key).unwrap_or_default(),
                });
        }
        blocks.push(Block::Heading("Orientation error per IoU threshold".into()));
        for (g, cols) in columns {
            let fig = Violin {
                title: format!("Orientation error · {}", g.label()),
                subtitle: format!(
                    "{} images with a positive label · per threshold, the images whose prediction has IoU > threshold with some ground truth: the smallest angle difference among those",
                    images.get(&g).copied().unwrap_or_default()
                ),
                columns: cols,
            };
            let title = fig.title.clone();
            blocks.push(self.chart(
                "evaluation",
                "violin",
                &fig,
                &title,
                "Violins: kernel density of the orientation error; black bar Q1–Q3, white dot median, thin line the whiskers. Bars: share of images meeting each IoU threshold.".into(),
                vec![shown(&queries::VIOLIN), shown(&queries::VIOLIN_DENSITY)],
            )?);
        }
        // Breakdowns.
        if self.has(&queries::BREAKDOWNS) {
            let f = self.query(queries::BREAKDOWNS.sql).await?;
            blocks.push(Block::Heading("Breakdowns".into()));
            blocks.push(Block::Table {
                caption:
                    "Accuracy (IoU > 0.25, Δθ < 30°) by source, object and simulated environment, over the images with a positive label (n_images); n_no_positive: predicted images whose scene has none, left out"
                        .into(),
                html: html::table(&f, self.params.table_rows),
                sql: vec![shown(&queries::BREAKDOWNS)],
            });
        }
        if self.has(&queries::BREAKDOWN_SPLITS) {
            let f = self.query(queries::BREAKDOWN_SPLITS.sql).await?;
            blocks.push(Block::Table {
                caption: "Accuracy by split scheme and fold (images with a positive label; n_no_positive left out)".into(),
                html: html::table(&f, self.params.table_rows),
                sql: vec![shown(&queries::BREAKDOWN_SPLITS)],
            });
        }
        // Overlays.
        if ["predictions", "scenes"]
            .iter()
            .all(|t| self.tables.contains(*t))
            && self.params.overlays > 0
        {
            blocks.push(Block::Heading("Predictions over the images".into()));
            blocks.extend(self.overlays().await?);
        }
        Ok(Section {
            id: "evaluation",
            title: "Evaluation",
            intro: "Rectangle-metric evaluation from the matches table (evaluate stage): each top-1 prediction against every positive ground-truth rectangle of its scene. Accuracy is over the images whose scene has at least one positive ground-truth grasp; the others are counted apart (n_no_positive), never as wrong: the trainer's validation accuracy follows the same rule. Physical success in the simulator is the closed-loop section.".into(),
            blocks,
        })
    }

    async fn overlays(&mut self) -> Result<Vec<Block>, StageError> {
        let n = self.params.overlays;
        let sql = format!(
            "-- Per run and subset, up to {n} predictions of one checkpoint, with their best match: the
-- best checkpoint (the model the stage hands on), else the latest epoch's. One tile per scene.
-- evaluated: whether the evaluate stage took the prediction's run and phase at all; n_gt: the
-- positive ground-truth rectangles evaluate matched it with (0: none in its inputs).
WITH chosen AS (
  SELECT run_id, epoch, checkpoint FROM (
    SELECT run_id, epoch, checkpoint,
           row_number() OVER (
             PARTITION BY run_id
             ORDER BY CASE WHEN checkpoint = 'best' THEN 0 ELSE 1 END, epoch DESC,
                      CASE checkpoint WHEN 'last' THEN 0 WHEN 'middle' THEN 1 ELSE 2 END
           ) AS r
    FROM (SELECT DISTINCT run_id, epoch, checkpoint FROM predictions)
  ) WHERE r = 1
),
evaluated AS (
  SELECT DISTINCT run_id, phase FROM matches
),
best AS (
  SELECT run_id, phase, epoch, checkpoint, subset, scene_id,
         count(iou) AS n_gt,
         max(iou) AS best_iou,
         first_value(angle_diff_deg ORDER BY iou DESC NULLS LAST, angle_diff_deg) AS angle_err_deg,
         coalesce(bool_or(iou > 0.25 AND angle_diff_deg < 30), false) AS correct
  FROM matches
  GROUP BY run_id, phase, epoch, checkpoint, subset, scene_id
),
picked AS (
  SELECT p.run_id, p.phase, p.epoch, p.checkpoint, p.subset, p.scene_id,
         p.x_px, p.y_px, p.width_px, p.jaw_px, p.theta_rad,
         row_number() OVER (PARTITION BY p.run_id, p.subset ORDER BY p.scene_id) AS k
  FROM predictions p
  JOIN chosen c ON c.run_id = p.run_id AND c.epoch = p.epoch AND c.checkpoint = p.checkpoint
),
-- One copy of each scene (the label stage publishes the scenes of simulate again).
scene AS (
  SELECT scene_id, source, object_id, rgb['bytes'] AS png,
         row_number() OVER (PARTITION BY scene_id) AS copy
  FROM scenes
)
SELECT pk.run_id, pk.phase, pk.epoch, pk.checkpoint, pk.subset, pk.scene_id,
       s.source, s.object_id, s.png,
       pk.x_px, pk.y_px, pk.width_px, pk.jaw_px, pk.theta_rad,
       e.run_id IS NOT NULL AS evaluated, b.n_gt, b.best_iou, b.angle_err_deg, b.correct
FROM picked pk
JOIN scene s ON s.scene_id = pk.scene_id AND s.copy = 1
LEFT JOIN evaluated e ON e.run_id = pk.run_id AND e.phase = pk.phase
LEFT JOIN best b
  ON b.run_id = pk.run_id AND b.phase = pk.phase AND b.epoch = pk.epoch
 AND b.checkpoint = pk.checkpoint AND b.subset = pk.subset AND b.scene_id = pk.scene_id
WHERE pk.k <= {n}
ORDER BY pk.run_id, pk.subset, pk.k"
        );
        let f = self.query(&sql).await?;
        let groups = Group::of_rows(&f);
        let ids = f.str("scene_id");
        let (gt_sql, gt) = self.ground_truth(&ids).await?;
        let (src, obj, png) = (f.str("source"), f.str("object_id"), f.bytes("png"));
        let (x, y, w, j, t) = (
            f.f64("x_px"),
            f.f64("y_px"),
            f.f64("width_px"),
            f.f64("jaw_px"),
            f.f64("theta_rad"),
        );
        let (evaluated, n_gt) = (f.bool("evaluated"), f.i64("n_gt"));
        let (iou, ang, ok) = (f.f64("best_iou"), f.f64("angle_err_deg"), f.bool("correct"));
        let mut by: BTreeMap<(String, String), Vec<usize>> = BTreeMap::new();
        for (i, g) in groups.iter().enumerate() {
            by.entry((g.run_id.clone(), g.subset.clone()))
                .or_default()
                .push(i);
        }
        let mut blocks = Vec::new();
        for ((run, subset), rows) in by {
            let mut tiles = Vec::new();
            let mut counts = OverlayCounts::default();
            for &i in &rows {
                let Some(bytes) = &png[i] else { continue };
                let image = plot::grid::decode_png(bytes, &ids[i]).map_err(err)?;
                let rects = gt.get(&ids[i]).cloned().unwrap_or_default();
                let pred = GraspRect {
                    x_px: x[i].unwrap_or_default(),
                    y_px: y[i].unwrap_or_default(),
                    width_px: w[i].unwrap_or_default(),
                    jaw_px: j[i].unwrap_or_default(),
                    theta_rad: t[i].unwrap_or_default(),
                };
                let verdict = Verdict::of(
                    evaluated[i].unwrap_or(false),
                    n_gt[i],
                    iou[i],
                    ang[i],
                    ok[i],
                    &groups[i].phase,
                    !rects.is_empty(),
                );
                counts.add(&verdict);
                let scale = f64::from(self.params.tile_px)
                    / f64::from(image.width().max(image.height()).max(1));
                tiles.push(Tile {
                    label: vec![
                        format!("{} · {}", src[i], obj[i]),
                        verdict.caption(),
                        prediction_caption(&pred, scale),
                    ],
                    image,
                    gt: rects,
                    preds: vec![pred],
                    verdict: verdict.correct(),
                });
            }
            if tiles.is_empty() {
                continue;
            }
            let g = &groups[rows[0]];
            let grid = ImageGrid {
                title: format!(
                    "Predictions · {run} · {subset} · epoch {} ({})",
                    g.epoch, g.checkpoint
                ),
                tiles,
                tile_px: self.params.tile_px,
                columns: 4,
            };
            let mut shown_sql = vec![inline(&sql)];
            if !gt_sql.is_empty() {
                shown_sql.push(inline(&gt_sql));
            }
            blocks.push(self.grid(
                "evaluation",
                "overlay",
                &grid,
                format!(
                    "{subset} images: positive ground truth (from grasps) green, the top-1 prediction red with its finger pads blue; frame green when correct (IoU > 0.25, Δθ < 30°), red when wrong, none when not scored. {} A prediction whose width or jaw is under {} tile pixels is drawn at that size, dashed, with a ring and a cross on its centre; the third line gives its real size.",
                    counts.sentence(&g.phase),
                    plot::grid::MIN_VISIBLE_PX
                ),
                shown_sql,
            )?);
        }
        Ok(blocks)
    }
}

/// What the rectangle metric says about one overlay tile, and why when it says nothing.
#[derive(Debug, Clone, PartialEq)]
enum Verdict {
    /// Scored against the positive ground truth of `matches`.
    Scored {
        iou: f64,
        angle_deg: f64,
        correct: bool,
    },
    /// The evaluate stage did not take this run and phase: no `matches` rows at all.
    NotEvaluated { phase: String },
    /// Evaluated, but `matches` has no positive ground truth for the scene although `grasps`
    /// has (drawn): the evaluate stage lacked the stage that labels it.
    GroundTruthNotInEvaluate,
    /// Evaluated, and the scene has no positive ground-truth rectangle anywhere.
    NoPositive,
}

impl Verdict {
    fn of(
        evaluated: bool,
        n_gt: Option<i64>,
        iou: Option<f64>,
        angle_deg: Option<f64>,
        correct: Option<bool>,
        phase: &str,
        gt_drawn: bool,
    ) -> Verdict {
        match (evaluated, n_gt, iou, angle_deg) {
            (true, Some(n), Some(iou), Some(angle_deg)) if n > 0 => Verdict::Scored {
                iou,
                angle_deg,
                correct: correct.unwrap_or(false),
            },
            (false, _, _, _) => Verdict::NotEvaluated {
                phase: phase.to_owned(),
            },
            _ if gt_drawn => Verdict::GroundTruthNotInEvaluate,
            _ => Verdict::NoPositive,
        }
    }

    /// The tile's frame: green or red when scored, none otherwise.
    fn correct(&self) -> Option<bool> {
        match self {
            Verdict::Scored { correct, .. } => Some(*correct),
            _ => None,
        }
    }

    /// The second line under a tile (short: it fits a 256 px tile).
    fn caption(&self) -> String {
        match self {
            Verdict::Scored {
                iou,
                angle_deg,
                correct,
            } => format!(
                "IoU {iou:.2} · Δθ {angle_deg:.0}° · {}",
                if *correct { "correct" } else { "wrong" }
            ),
            Verdict::NotEvaluated { phase } => format!("no matches: {phase} not evaluated"),
            Verdict::GroundTruthNotInEvaluate => "not scored: GT not in evaluate".to_owned(),
            Verdict::NoPositive => "no positive ground truth".to_owned(),
        }
    }
}

/// The third line under a tile: the prediction's size, and whether it is drawn enlarged.
fn prediction_caption(pred: &GraspRect, scale: f64) -> String {
    if plot::grid::visible(pred, scale).1 {
        format!(
            "width {:.1} px, jaw {:.1} px (enlarged)",
            pred.width_px, pred.jaw_px
        )
    } else {
        format!(
            "prediction width {:.0} px · jaw {:.0} px",
            pred.width_px, pred.jaw_px
        )
    }
}

/// How many tiles of a grid are in each [`Verdict`] case, for the caption.
#[derive(Debug, Default)]
struct OverlayCounts {
    scored: usize,
    not_evaluated: usize,
    gt_not_in_evaluate: usize,
    no_positive: usize,
}

impl OverlayCounts {
    fn add(&mut self, v: &Verdict) {
        match v {
            Verdict::Scored { .. } => self.scored += 1,
            Verdict::NotEvaluated { .. } => self.not_evaluated += 1,
            Verdict::GroundTruthNotInEvaluate => self.gt_not_in_evaluate += 1,
            Verdict::NoPositive => self.no_positive += 1,
        }
    }

    fn sentence(&self, phase: &str) -> String {
        let mut parts = vec![format!("{} scored", self.scored)];
        if self.not_evaluated > 0 {
            parts.push(format!(
                "{} not scored because the evaluate stage did not take phase `{phase}` as input (no matches rows; add that train stage to evaluate's inputs)",
                self.not_evaluated
            ));
        }
        if self.gt_not_in_evaluate > 0 {
            parts.push(format!(
                "{} not scored because the evaluate stage's inputs lack the stage that labels the scene (its ground truth, drawn, comes from another input of this report)",
                self.gt_not_in_evaluate
            ));
        }
        if self.no_positive > 0 {
            parts.push(format!(
                "{} not scored because the scene has no positive ground-truth grasp (excluded from accuracy, as everywhere in this report)",
                self.no_positive
            ));
        }
        format!("Tiles: {}.", parts.join("; "))
    }
}

/// The dataset card's sample query: up to `n` distinct scenes (one copy each, however many
/// stages publish a scene), in turn from each source, with their PNG.
pub fn sample_scenes_sql(n: usize) -> String {
    format!(
        "-- Up to {n} distinct scenes, taken in turn from each source (by scene_id, a hash: a fair
-- sample). A scene that several stages publish (simulate, then label) is one scene.
WITH s AS (
  SELECT scene_id, min(source) AS source, min(object_id) AS object_id
  FROM scenes
  GROUP BY scene_id
),
ranked AS (
  SELECT scene_id, source, object_id,
         row_number() OVER (PARTITION BY source ORDER BY scene_id) AS k
  FROM s
),
picked AS (
  SELECT scene_id, source, object_id, k FROM ranked WHERE k <= {n}
),
copies AS (
  SELECT sc.scene_id, sc.width_px, sc.height_px, sc.rgb['bytes'] AS png,
         row_number() OVER (PARTITION BY sc.scene_id) AS copy
  FROM scenes sc JOIN picked p ON p.scene_id = sc.scene_id
)
SELECT p.source, p.object_id, p.scene_id, c.width_px, c.height_px, c.png
FROM picked p JOIN copies c ON c.scene_id = p.scene_id AND c.copy = 1
ORDER BY p.k, p.source
LIMIT {n}"
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overlay_verdicts_say_what_is_missing() {
        let scored = Verdict::of(
            true,
            Some(2),
            Some(0.4),
            Some(12.0),
            Some(true),
            "full",
            true,
        );
        assert_eq!(scored.correct(), Some(true));
        assert_eq!(scored.caption(), "IoU 0.40 · Δθ 12° · correct");
        // The phase was not an input of evaluate: no frame, and the caption says so, although
        // the ground truth is drawn.
        let not = Verdict::of(false, None, None, None, None, "head", true);
        assert_eq!(not.correct(), None);
        assert_eq!(not.caption(), "no matches: head not evaluated");
        // Evaluated, no positive in matches, but grasps has one: evaluate lacked the labels.
        let lacking = Verdict::of(true, Some(0), None, None, Some(false), "full", true);
        assert_eq!(lacking, Verdict::GroundTruthNotInEvaluate);
        assert_eq!(lacking.correct(), None);
        // No positive anywhere.
        let none = Verdict::of(true, Some(0), None, None, Some(false), "full", false);
        assert_eq!(none, Verdict::NoPositive);
        assert_eq!(none.caption(), "no positive ground truth");
        let mut c = OverlayCounts::default();
        for v in [&scored, &not, &not, &none] {
            c.add(v);
        }
        let text = c.sentence("head");
        assert!(
            text.starts_with(
                "Tiles: 1 scored; 2 not scored because the evaluate stage did not take phase `head`"
            ),
            "{text}"
        );
        assert!(
            text.contains("1 not scored because the scene has no positive"),
            "{text}"
        );
        // Every caption line fits a 256 px tile (37 characters).
        for v in [scored, not, lacking, none] {
            assert!(v.caption().chars().count() <= 37, "{}", v.caption());
        }
    }

    #[test]
    fn zero_width_predictions_say_so() {
        let zero = GraspRect::new(10.0, 10.0, 0.0, 0.0, 0.0);
        let text = prediction_caption(&zero, 0.25);
        assert_eq!(text, "width 0.0 px, jaw 0.0 px (enlarged)");
        let fine = GraspRect::new(10.0, 10.0, 80.0, 40.0, 0.0);
        assert_eq!(
            prediction_caption(&fine, 0.25),
            "prediction width 80 px · jaw 40 px"
        );
    }
}
