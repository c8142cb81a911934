//! Hyper-parameter search (section `search`): optimisation history, parameter importance and
//! slice plots per study, from the `trials` table (`sql/search_*.sql`).

use std::collections::BTreeSet;

use grasp_engine::StageError;
use grasp_eval::queries;

use crate::html::{self, Block, Section};
use crate::plot::{BarPanel, Bars, CurvePanel, CurveSeries, LearningCurves};
use crate::report::{Report, shown};

/// The `search` section: present when the inputs have trials.
pub(crate) async fn section(r: &mut Report) -> Result<Section, StageError> {
    let mut blocks = Vec::new();
    let hist = r.query(queries::SEARCH_HISTORY.sql).await?;
    let imp = r.query(queries::SEARCH_IMPORTANCE.sql).await?;
    let slices = r.query(queries::SEARCH_SLICES.sql).await?;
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
        blocks.push(r.chart(
            "search",
            "search-history",
            &history,
            &title,
            "Each complete trial's objective (pruned and failed trials have none) and the best so far.".into(),
            vec![shown(&queries::SEARCH_HISTORY)],
        )?);
        let (i_study, i_param, i_imp) = (imp.str("study"), imp.str("param"), imp.f64("importance"));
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
            blocks.push(r.chart(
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
                subtitle: "objective against each searched parameter (categoricals: choice index)"
                    .into(),
                panels,
            };
            let title = fig.title.clone();
            blocks.push(r.chart(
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
        html: html::table(&hist, r.params.table_rows),
        sql: vec![shown(&queries::SEARCH_HISTORY)],
    });
    Ok(Section {
        id: "search",
        title: "Hyper-parameter search",
        intro: "The search stages' studies: trials, pruning and which parameters mattered.".into(),
        blocks,
    })
}
