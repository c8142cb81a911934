//! Learning curves (section `training`): per run, every metric per epoch and subset, phases
//! marked (`sql/learning_curves.sql`).

use std::collections::BTreeSet;

use grasp_engine::StageError;
use grasp_eval::queries;
use grasp_schema::Metric;

use crate::html::{Block, Section};
use crate::plot::{CurvePanel, CurveSeries, LearningCurves};
use crate::report::{Report, shown};

/// The `training` section: present when the inputs have metrics.
pub(crate) async fn section(report: &mut Report) -> Result<Section, StageError> {
    let f = report.query(queries::LEARNING_CURVES.sql).await?;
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
                        .filter_map(|i| vals[i].map(|v| (epoch[i].unwrap_or_default() as f64, v)))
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
        blocks.push(report.chart(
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
