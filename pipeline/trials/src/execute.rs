//! Closed-loop evaluation: run predicted rectangles as grasp trials and record the outcomes
//! in the `executions` table.

use std::collections::BTreeMap;
use std::path::Path;

use arrow::datatypes::{DataType, Field};
use arrow::record_batch::RecordBatch;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use grasp_schema::field as f;
use grasp_schema::{PREDICTIONS, PredictionRecord, TableDef};

use crate::catalog::SceneCatalog;
use crate::gripper::{Gripper, GripperDrive};
use crate::label::{ImageGrasp, image_to_world};
use crate::trial::{Protocol, TrialWorld};

/// The `executions` table, owned by this crate.
pub const EXECUTIONS: TableDef = TableDef::new(
    "executions",
    "One row per executed prediction of an `execute` stage: the predicted rectangle run as a \
     gripper trial on its (regenerated) simulated scene, with the physical outcome.",
    env!("CARGO_PKG_NAME"),
    executions_fields,
);

/// One row of `executions`: a predicted rectangle run as a trial.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[allow(clippy::struct_excessive_bools)] // One column per flag, as the table has them.
pub struct ExecutionRecord {
    pub run_id: String,
    pub phase: String,
    pub epoch: u32,
    pub checkpoint: String,
    pub subset: String,
    pub scene_id: String,
    pub x_px: f64,
    pub y_px: f64,
    pub width_px: f64,
    pub jaw_px: f64,
    pub theta_rad: f64,
    pub score: Option<f64>,
    pub executed: bool,
    pub error: Option<String>,
    pub success: bool,
    pub opening_m: f64,
    pub opening_at_close_m: f64,
    pub grasp_depth_m: Option<f64>,
    pub yaw_rad: f64,
    pub contact_left: bool,
    pub contact_right: bool,
    pub lifted_height_m: f64,
    pub steps: u32,
    /// How far the trial was simulated (`end`, `descent`, `close`, `lift`, `hold`); NULL
    /// when it did not run.
    pub simulated_to: Option<String>,
}

fn executions_fields() -> Vec<Field> {
    use DataType::{Boolean, Float64, UInt32, Utf8};
    // Every column of the executed prediction, then the trial's.
    let mut v = PREDICTIONS.fields();
    v.extend([
        f(
            "executed",
            Boolean,
            false,
            "Whether the trial ran (false: the scene could not be regenerated or the pixel had no depth).",
        ),
        f("error", Utf8, true, "Why the trial did not run."),
        f(
            "success",
            Boolean,
            false,
            "The object was lifted at least the protocol's threshold and touches both pads (false when not executed).",
        ),
        f(
            "opening_m",
            Float64,
            false,
            "Commanded opening: width_px back-projected at the pixel's depth, clamped to the gripper's range, metres.",
        ),
        f(
            "opening_at_close_m",
            Float64,
            false,
            "Measured opening between the pads when the close began, metres.",
        ),
        f(
            "grasp_depth_m",
            Float64,
            true,
            "Camera depth of the rectangle's centre pixel, metres.",
        ),
        f(
            "yaw_rad",
            Float64,
            false,
            "World yaw of the closing axis about +z, radians.",
        ),
        f(
            "contact_left",
            Boolean,
            false,
            "The left (+x) pad touches the object at the end.",
        ),
        f(
            "contact_right",
            Boolean,
            false,
            "The right (−x) pad touches the object at the end.",
        ),
        f(
            "lifted_height_m",
            Float64,
            false,
            "Rise of the object's centre of mass over its settled height at the end, metres.",
        ),
        f("steps", UInt32, false, "Physics steps of the trial."),
        f(
            "simulated_to",
            Utf8,
            true,
            "How far the trial was simulated: end (every step), or the phase a decided-outcome shortcut ended it in (descent, close, lift, hold), where lifted_height_m and the contact flags are measured; NULL when it did not run.",
        ),
    ]);
    v
}

/// Why the table could not be written.
#[derive(Debug, thiserror::Error)]
pub enum ExecuteError {
    #[error("executions table {path}: {message}")]
    Table { path: String, message: String },
}

fn terr(path: &Path, e: &grasp_io::IoError) -> ExecuteError {
    ExecuteError::Table {
        path: path.display().to_string(),
        message: grasp_schema::error::chain(e).to_string(),
    }
}

/// Rows → a batch with the canonical schema.
pub fn executions_batch(rows: &[ExecutionRecord]) -> Result<RecordBatch, arrow::error::ArrowError> {
    grasp_io::stage_table::rows_to_batch(EXECUTIONS.schema(), rows)
}

/// Writes `rows` into an `executions` folder (outside a stage; a stage writes through
/// `ctx.writer(EXECUTIONS)`).
pub fn write_executions(dir: &Path, rows: &[ExecutionRecord]) -> Result<(), ExecuteError> {
    grasp_io::stage_table::write_rows(dir, EXECUTIONS, rows)
        .map(drop)
        .map_err(|e| terr(dir, &e))
}

/// Reads every Parquet file of an `executions` folder, in file-name order.
pub fn read_executions(dir: &Path) -> Result<Vec<ExecutionRecord>, ExecuteError> {
    grasp_io::stage_table::read_rows(dir, EXECUTIONS).map_err(|e| terr(dir, &e))
}

fn not_run(p: &PredictionRecord, why: String) -> ExecutionRecord {
    base(p, Some(why))
}

fn base(p: &PredictionRecord, error: Option<String>) -> ExecutionRecord {
    ExecutionRecord {
        run_id: p.run_id.clone(),
        phase: p.phase.clone(),
        epoch: p.epoch,
        checkpoint: p.checkpoint.clone(),
        subset: p.subset.clone(),
        scene_id: p.scene_id.clone(),
        x_px: p.x_px,
        y_px: p.y_px,
        width_px: p.width_px,
        jaw_px: p.jaw_px,
        theta_rad: p.theta_rad,
        score: p.score,
        executed: error.is_none(),
        error,
        success: false,
        opening_m: 0.0,
        opening_at_close_m: 0.0,
        grasp_depth_m: None,
        yaw_rad: 0.0,
        contact_left: false,
        contact_right: false,
        lifted_height_m: 0.0,
        steps: 0,
        simulated_to: None,
    }
}

/// Runs every prediction as a trial on its (regenerated) scene, in parallel over scenes;
/// returns one row per prediction, in the predictions' order. Predictions on scenes the
/// catalog does not hold (other sources, augmented copies) get `executed = false`.
pub fn execute(
    predictions: &[PredictionRecord],
    catalog: &SceneCatalog,
    gripper: &Gripper,
    drive: GripperDrive,
    protocol: &Protocol,
) -> Vec<ExecutionRecord> {
    let mut by_scene: BTreeMap<u64, Vec<usize>> = BTreeMap::new();
    let mut out: Vec<Option<ExecutionRecord>> = vec![None; predictions.len()];
    for (k, p) in predictions.iter().enumerate() {
        match catalog.index_of(&p.scene_id) {
            Some(i) => by_scene.entry(i).or_default().push(k),
            None => {
                out[k] = Some(not_run(
                    p,
                    "scene not in the simulate output (not a simulated scene, or an augmented copy)".into(),
                ));
            }
        }
    }
    let work: Vec<(u64, Vec<usize>)> = by_scene.into_iter().collect();
    let done: Vec<Vec<(usize, ExecutionRecord)>> = work
        .par_iter()
        .map(|(index, ks)| {
            let scene = match catalog.scene(*index) {
                Ok(s) => s,
                Err(e) => {
                    return ks
                        .iter()
                        .map(|&k| (k, not_run(&predictions[k], e.to_string())))
                        .collect();
                }
            };
            let tw = TrialWorld::new(&scene.snapshot, gripper, drive);
            ks.iter()
                .map(|&k| {
                    let p = &predictions[k];
                    (k, execute_one(p, &scene, &tw, protocol))
                })
                .collect()
        })
        .collect();
    for v in done {
        for (k, r) in v {
            out[k] = Some(r);
        }
    }
    out.into_iter()
        .map(|r| r.expect("every row filled"))
        .collect()
}

/// Runs one prediction on a scene already prepared for trials.
pub fn execute_one(
    p: &PredictionRecord,
    scene: &grasp_sim::scene::SimScene,
    tw: &TrialWorld,
    protocol: &Protocol,
) -> ExecutionRecord {
    let k = scene.camera.intrinsics;
    let (u, v) = (p.x_px.round(), p.y_px.round());
    let inside = u >= 0.0 && v >= 0.0 && u < f64::from(k.width_px) && v < f64::from(k.height_px);
    let d = if inside {
        f64::from(scene.frame.depth_m[v as usize * k.width_px as usize + u as usize])
    } else {
        0.0
    };
    let opening = if d > 0.0 {
        (p.width_px / scene.camera.px_per_m(d)).clamp(0.0, tw.gripper.geometry.max_opening_m)
    } else {
        0.0
    };
    let g = ImageGrasp {
        x_px: p.x_px,
        y_px: p.y_px,
        theta_rad: p.theta_rad,
        opening_m: opening,
    };
    match image_to_world(&g, &scene.camera, &scene.frame.depth_m) {
        Err(e) => not_run(p, e.to_string()),
        Ok((cmd, depth)) => {
            let o = tw.run(&cmd, protocol);
            ExecutionRecord {
                success: o.success,
                opening_m: opening,
                opening_at_close_m: o.opening_at_close_m,
                grasp_depth_m: Some(depth),
                yaw_rad: cmd.yaw_rad,
                contact_left: o.contact_left,
                contact_right: o.contact_right,
                lifted_height_m: o.lifted_height_m,
                steps: o.steps,
                simulated_to: Some(o.simulated_to.as_str().into()),
                ..base(p, None)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_field_has_a_doc_and_rows_round_trip() {
        for fld in EXECUTIONS.schema().fields() {
            assert!(
                fld.metadata().contains_key(grasp_schema::META_DOC),
                "{}",
                fld.name()
            );
        }
        let p = PredictionRecord {
            run_id: "r".into(),
            phase: "p".into(),
            epoch: 1,
            checkpoint: "c".into(),
            subset: "test".into(),
            scene_id: "s".into(),
            x_px: 1.0,
            y_px: 2.0,
            width_px: 3.0,
            jaw_px: 4.0,
            theta_rad: 0.1,
            score: None,
        };
        let rows = vec![not_run(&p, "why".into()), base(&p, None)];
        let dir = tempfile::tempdir().unwrap();
        write_executions(dir.path(), &rows).unwrap();
        assert_eq!(read_executions(dir.path()).unwrap(), rows);
    }
}
