//! The `matches` table: one row per prediction × ground-truth rectangle of its scene.
//!
//! A stage table of this crate ([`MATCHES`]), registered through the `evaluate` kind that
//! writes it; same conventions as every table (a `doc` entry in every field's metadata, the
//! metadata stamped by [`TableDef::schema`]).

use std::collections::HashMap;

use arrow::datatypes::{DataType, Field};
use arrow::record_batch::RecordBatch;
use grasp_geom::{GraspRect, angle_diff_rad, iou_exact, iou_raster};
use grasp_schema::field as f;
use grasp_schema::{GraspRecord, PredictionRecord, TableDef};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// The `matches` table, owned by this crate.
pub const MATCHES: TableDef = TableDef::new(
    "matches",
    "One row per prediction and ground-truth rectangle of its scene: IoU (exact and raster) and \
     angle difference; a prediction whose scene has no ground truth has one row with NULL \
     ground-truth columns.",
    env!("CARGO_PKG_NAME"),
    matches_fields,
);

fn matches_fields() -> Vec<Field> {
    let mut v = grasp_schema::prediction_columns(&grasp_schema::PREDICTION_KEY);
    v.extend([
        f(
            "grasp_index",
            DataType::UInt32,
            true,
            "Ground-truth rectangle (grasps.grasp_index) of the scene; NULL when the scene has none.",
        ),
        f(
            "iou",
            DataType::Float64,
            true,
            "Exact IoU of the predicted and the ground-truth rectangle.",
        ),
        f(
            "iou_raster",
            DataType::Float64,
            true,
            "GG-CNN-compatible raster IoU (NULL when the stage ran with raster_iou: false).",
        ),
        f(
            "angle_diff_deg",
            DataType::Float64,
            true,
            "Angle difference modulo 180°, degrees in [0, 90].",
        ),
    ]);
    v
}

/// One row of `matches`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MatchRecord {
    pub run_id: String,
    pub phase: String,
    pub epoch: u32,
    pub checkpoint: String,
    pub subset: String,
    pub scene_id: String,
    pub grasp_index: Option<u32>,
    pub iou: Option<f64>,
    pub iou_raster: Option<f64>,
    pub angle_diff_deg: Option<f64>,
}

/// Converts rows into a batch with [`MATCHES`]'s schema.
pub fn to_batch(rows: &[MatchRecord]) -> Result<RecordBatch, arrow::error::ArrowError> {
    let schema = MATCHES.schema();
    let batch = serde_arrow::to_record_batch(schema.fields(), &rows)
        .map_err(|e| arrow::error::ArrowError::ExternalError(Box::new(e)))?;
    RecordBatch::try_new(schema, batch.columns().to_vec())
}

/// Converts a `matches` batch back into rows (columns taken by name).
pub fn from_batch(batch: &RecordBatch) -> Result<Vec<MatchRecord>, arrow::error::ArrowError> {
    let schema = MATCHES.schema();
    let columns = schema
        .fields()
        .iter()
        .map(|f| {
            batch.column_by_name(f.name()).cloned().ok_or_else(|| {
                arrow::error::ArrowError::SchemaError(format!("matches: no column `{}`", f.name()))
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    serde_arrow::from_arrow(schema.fields(), &columns)
        .map_err(|e| arrow::error::ArrowError::ExternalError(Box::new(e)))
}

/// How [`compute_matches`] matches.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MatchOptions {
    /// Also compute the raster IoU.
    pub raster_iou: bool,
    /// Only grasps with `success = true` are ground truth.
    pub positives_only: bool,
}

impl Default for MatchOptions {
    fn default() -> Self {
        MatchOptions {
            raster_iou: true,
            positives_only: true,
        }
    }
}

/// The ground-truth rectangles of each scene, `(grasp_index, rectangle)` sorted by index.
pub type GroundTruth = HashMap<String, Vec<(u32, GraspRect)>>;

/// Groups grasp rows into [`GroundTruth`].
pub fn ground_truth(grasps: &[GraspRecord], positives_only: bool) -> GroundTruth {
    let mut gt: GroundTruth = HashMap::new();
    for g in grasps.iter().filter(|g| g.success || !positives_only) {
        gt.entry(g.scene_id.clone()).or_default().push((
            g.grasp_index,
            GraspRect {
                x_px: g.x_px,
                y_px: g.y_px,
                width_px: g.width_px,
                jaw_px: g.jaw_px,
                theta_rad: g.theta_rad,
            },
        ));
    }
    for v in gt.values_mut() {
        v.sort_by_key(|(i, _)| *i);
    }
    gt
}

fn rect_of(p: &PredictionRecord) -> GraspRect {
    GraspRect {
        x_px: p.x_px,
        y_px: p.y_px,
        width_px: p.width_px,
        jaw_px: p.jaw_px,
        theta_rad: p.theta_rad,
    }
}

/// Every prediction against every ground-truth rectangle of its scene, in prediction order
/// (in parallel). A prediction whose scene has no ground truth gets one row with NULLs.
pub fn compute_matches(
    predictions: &[PredictionRecord],
    gt: &GroundTruth,
    options: MatchOptions,
) -> Vec<MatchRecord> {
    predictions
        .par_iter()
        .flat_map_iter(|p| {
            let pred = rect_of(p);
            let row = |grasp_index, iou, iou_raster, angle_diff_deg| MatchRecord {
                run_id: p.run_id.clone(),
                phase: p.phase.clone(),
                epoch: p.epoch,
                checkpoint: p.checkpoint.clone(),
                subset: p.subset.clone(),
                scene_id: p.scene_id.clone(),
                grasp_index,
                iou,
                iou_raster,
                angle_diff_deg,
            };
            match gt.get(&p.scene_id) {
                Some(rects) if !rects.is_empty() => rects
                    .iter()
                    .map(|(i, g)| {
                        row(
                            Some(*i),
                            Some(iou_exact(&pred, g)),
                            options.raster_iou.then(|| iou_raster(&pred, g, None)),
                            Some(angle_diff_rad(pred.theta_rad, g.theta_rad).to_degrees()),
                        )
                    })
                    .collect::<Vec<_>>(),
                _ => vec![row(None, None, None, None)],
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pred(scene: &str, x: f64, theta_deg: f64) -> PredictionRecord {
        PredictionRecord {
            run_id: "r".into(),
            phase: "full".into(),
            epoch: 1,
            checkpoint: "last".into(),
            subset: "val".into(),
            scene_id: scene.into(),
            x_px: x,
            y_px: 50.0,
            width_px: 40.0,
            jaw_px: 20.0,
            theta_rad: theta_deg.to_radians(),
            score: None,
        }
    }

    fn grasp(scene: &str, i: u32, theta_deg: f64, success: bool) -> GraspRecord {
        GraspRecord {
            scene_id: scene.into(),
            grasp_index: i,
            x_px: 50.0,
            y_px: 50.0,
            width_px: 40.0,
            jaw_px: 20.0,
            theta_rad: theta_deg.to_radians(),
            success,
            label_source: "dataset".into(),
            score: None,
            trial: None,
        }
    }

    #[test]
    fn every_prediction_against_every_positive_of_its_scene() {
        let grasps = [
            grasp("a", 1, 90.0, true),
            grasp("a", 0, 0.0, true),
            grasp("a", 2, 0.0, false),
            grasp("b", 0, 0.0, false),
        ];
        let gt = ground_truth(&grasps, true);
        let preds = [
            pred("a", 50.0, 10.0),
            pred("b", 50.0, 0.0),
            pred("z", 0.0, 0.0),
        ];
        let m = compute_matches(&preds, &gt, MatchOptions::default());
        assert_eq!(m.len(), 2 + 1 + 1);
        assert_eq!((m[0].scene_id.as_str(), m[0].grasp_index), ("a", Some(0)));
        assert_eq!(m[1].grasp_index, Some(1));
        assert!((m[0].angle_diff_deg.unwrap() - 10.0).abs() < 1e-9);
        assert!((m[1].angle_diff_deg.unwrap() - 80.0).abs() < 1e-9);
        assert!(m[0].iou.unwrap() > 0.7 && m[0].iou.unwrap() < 1.0);
        assert!((m[0].iou_raster.unwrap() - m[0].iou.unwrap()).abs() < 0.1);
        // b has only a negative grasp and z nothing: one NULL row each.
        for r in &m[2..] {
            assert_eq!((r.grasp_index, r.iou, r.angle_diff_deg), (None, None, None));
        }
        // With negatives as ground truth, b gets its rectangle (IoU 1) and a gets three.
        let all = ground_truth(&grasps, false);
        let opts = MatchOptions {
            raster_iou: false,
            positives_only: false,
        };
        let m = compute_matches(&preds, &all, opts);
        assert_eq!(m.len(), 3 + 1 + 1);
        assert_eq!(m[3].iou, Some(1.0));
        assert_eq!(m[3].iou_raster, None);
    }

    #[test]
    fn batches_round_trip_with_the_schema() {
        let gt = ground_truth(&[grasp("a", 0, 0.0, true)], true);
        let m = compute_matches(
            &[pred("a", 55.0, 0.0), pred("q", 0.0, 0.0)],
            &gt,
            MatchOptions::default(),
        );
        let batch = to_batch(&m).unwrap();
        assert_eq!(batch.schema(), MATCHES.schema());
        assert_eq!(
            batch.schema().metadata()[grasp_schema::META_TABLE],
            MATCHES.name
        );
        assert_eq!(from_batch(&batch).unwrap(), m);
        // 40×20 shifted by 5 px along the opening axis: 35×20 / (2·800 − 700).
        assert!((m[0].iou.unwrap() - 700.0 / 900.0).abs() < 1e-12);
    }
}
