//! The dataset card (section `data`): what each source contributes (`sql/dataset_sources.sql`),
//! the positive rectangles' parameters (`sql/grasp_params.sql`), the simulated labels' yield
//! (`sql/label_yield.sql`), the splits (`sql/split_counts.sql`) and the sample scenes
//! ([`super::samples`]).

use std::collections::{BTreeMap, BTreeSet};

use grasp_engine::StageError;
use grasp_eval::queries;

use super::samples;
use crate::html::{self, Block, Section};
use crate::plot::{BarPanel, Bars, HistPanel, Histograms};
use crate::report::{Report, shown};

/// The `data` section: present when the inputs have scenes.
pub(crate) async fn section(r: &mut Report) -> Result<Section, StageError> {
    let mut blocks = Vec::new();
    if r.has(&queries::DATASET_SOURCES) {
        let f = r.query(queries::DATASET_SOURCES.sql).await?;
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
        blocks.push(r.chart(
            "data",
            "sources",
            &bars,
            "Dataset card: sources",
            "Scenes, objects and positive grasp rectangles per source.".into(),
            vec![shown(&queries::DATASET_SOURCES)],
        )?);
        blocks.push(Block::Table {
            caption: "Per source".into(),
            html: html::table(&f, r.params.table_rows),
            sql: vec![shown(&queries::DATASET_SOURCES)],
        });
    }
    if r.has(&queries::GRASP_PARAMS) {
        let f = r.query(queries::GRASP_PARAMS.sql).await?;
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
            blocks.push(r.chart(
                "data",
                "grasp-params",
                &fig,
                "Grasp-parameter histograms",
                "Histograms of the positive rectangles' opening width (10 px bins), jaw size (5 px) and angle (10°), per source.".into(),
                vec![shown(&queries::GRASP_PARAMS)],
            )?);
        }
    }
    if r.has(&queries::LABEL_YIELD) {
        let f = r.query(queries::LABEL_YIELD.sql).await?;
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
                html: html::table(&f, r.params.table_rows),
                sql: vec![shown(&queries::LABEL_YIELD)],
            });
        }
    }
    if r.has(&queries::SPLIT_COUNTS) {
        let f = r.query(queries::SPLIT_COUNTS.sql).await?;
        blocks.push(Block::Heading("Splits".into()));
        blocks.push(Block::Table {
            caption: "Scenes and objects per split scheme, fold and subset".into(),
            html: html::table(&f, r.params.table_rows),
            sql: vec![shown(&queries::SPLIT_COUNTS)],
        });
    }
    if r.params.samples > 0 {
        blocks.push(Block::Heading("Samples".into()));
        blocks.push(samples::grid(r).await?);
    }
    Ok(Section {
        id: "data",
        title: "Data",
        intro: "What the pipeline's scenes and grasp labels hold (the dataset card).".into(),
        blocks,
    })
}
