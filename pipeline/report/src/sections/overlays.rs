//! Predictions over their images (in section `evaluation`): per run and subset, the top-1
//! predictions of one checkpoint drawn over the scene with its positive ground truth, framed by
//! the rectangle metric's verdict (`sql/report/overlays.sql`, `sql/report/positive_grasps.sql`).

use std::collections::BTreeMap;

use grasp_engine::StageError;
use grasp_geom::GraspRect;

use super::ground_truth;
use crate::frame::Group;
use crate::html::Block;
use crate::plot::{self, ImageGrid, Tile};
use crate::queries::{OVERLAYS, overlays_sql};
use crate::report::{Report, err, shown_as_run};

/// One image grid per run and subset, up to `params.overlays` tiles each.
pub(crate) async fn grids(r: &mut Report) -> Result<Vec<Block>, StageError> {
    let n = r.params.overlays;
    let sql = overlays_sql(n);
    let f = r.query(&sql).await?;
    let groups = Group::of_rows(&f);
    let ids = f.str("scene_id");
    let (gt_sql, gt) = ground_truth::positive_rects(r, &ids).await?;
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
            let scale =
                f64::from(r.params.tile_px) / f64::from(image.width().max(image.height()).max(1));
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
            tile_px: r.params.tile_px,
            columns: 4,
        };
        let mut shown_sql = vec![shown_as_run(&OVERLAYS, &sql)];
        shown_sql.extend(gt_sql.clone());
        blocks.push(r.grid(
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
