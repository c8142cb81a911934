//! Simulated grasp success (section `closed-loop`): the executed predictions' lift rate with
//! its sample size and 95 % Wilson interval beside the random-trial baseline of the same scenes
//! (`sql/closed_loop_baseline.sql`), their rectangle accuracy (`sql/closed_loop_summary.sql`),
//! and the per-scene table (`sql/closed_loop.sql`).

use grasp_engine::StageError;
use grasp_eval::queries;

use crate::frame::Group;
use crate::html::{self, Block, Section};
use crate::plot::{BarPanel, Bars};
use crate::report::{Report, shown};
use crate::stats;

/// The `closed-loop` section: present when the inputs have executions.
pub(crate) async fn section(r: &mut Report) -> Result<Section, StageError> {
    let mut blocks = Vec::new();
    let baseline = if r.has(&queries::CLOSED_LOOP_BASELINE) {
        Some(r.query(queries::CLOSED_LOOP_BASELINE.sql).await?)
    } else {
        None
    };
    let summary = if r.has(&queries::CLOSED_LOOP_SUMMARY) {
        Some(r.query(queries::CLOSED_LOOP_SUMMARY.sql).await?)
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
            push_rate(&mut p, k, n, (lo[i], hi[i]), 0, rate_label(k, n));
            if let Some((trials, lifted, b_lo, b_hi)) = &base_cols {
                let (bn, bk) = (trials[i].unwrap_or_default(), lifted[i].unwrap_or_default());
                // The label stage's trials of the reference's random sampler.
                p.categories.push("random trials".into());
                let label = if bn > 0 {
                    rate_label(bk, bn)
                } else {
                    "no trials".to_owned()
                };
                push_rate(&mut p, bk, bn, (b_lo[i], b_hi[i]), 1, label);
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
            title: "Simulated grasp success (closed loop) beside the random-trial baseline".into(),
            panels,
        };
        blocks.push(r.chart(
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
            html: html::table(f, r.params.table_rows),
            sql: vec![shown(&queries::CLOSED_LOOP_BASELINE)],
        }),
        None => blocks.push(Block::Note(
            "No grasps table among the inputs: add the label stage of the executed scenes to this report's inputs for the random-trial baseline.".into(),
        )),
    }
    if let Some(f) = &summary {
        blocks.push(Block::Table {
            caption: "Per group: executed, lifted (with the 95 % Wilson interval), rectangle-scored and correct, and where the two verdicts disagree (n_rect_only: a correct rectangle that failed to lift; n_lift_only: lifted although the rectangle is wrong). n_no_positive and n_not_evaluated: executions the rectangle metric cannot score (no positive label; no matches rows)".into(),
            html: html::table(f, r.params.table_rows),
            sql: vec![shown(&queries::CLOSED_LOOP_SUMMARY)],
        });
        let per_scene = r.query(queries::CLOSED_LOOP.sql).await?;
        blocks.push(Block::Table {
            caption: "Per scene".into(),
            html: html::table(&per_scene, r.params.table_rows),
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

/// One bar of a rate panel (its category already pushed): `k` of `n` in percent (0 when `n` is
/// 0), its interval (fractions) in percent, its colour and its label.
fn push_rate(
    p: &mut BarPanel,
    k: i64,
    n: i64,
    (lo, hi): (Option<f64>, Option<f64>),
    colour: usize,
    label: String,
) {
    p.values.push(if n > 0 {
        100.0 * k as f64 / n as f64
    } else {
        0.0
    });
    p.intervals
        .push(lo.zip(hi).map(|(a, b)| (a * 100.0, b * 100.0)));
    p.colours.push(colour);
    p.value_labels.push(label);
}
