//! The `evaluate` stage kind.

use std::collections::BTreeMap;

use grasp_engine::{StageContext, StageError, StageKind};
use grasp_schema::{GraspRecord, PredictionRecord, Table};
use serde::{Deserialize, Serialize};

use crate::matches::{MATCHES, MatchOptions, compute_matches, ground_truth, to_batch};

/// Params of an `evaluate` stage.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct EvaluateParams {
    /// Also compute the GG-CNN-compatible raster IoU into `iou_raster` (default true; it costs
    /// about as much as the rest of the stage together).
    #[serde(default = "yes")]
    pub raster_iou: bool,
    /// Only grasps with `success = true` are ground truth (default true: dataset positives and
    /// successful simulator trials). With false, every grasp row is.
    #[serde(default = "yes")]
    pub positives_only: bool,
}

fn yes() -> bool {
    true
}

impl Default for EvaluateParams {
    fn default() -> Self {
        EvaluateParams {
            raster_iou: true,
            positives_only: true,
        }
    }
}

/// Matches every prediction of its inputs against the ground truth of its scene: a `matches`
/// table (one row per prediction × ground-truth rectangle, with IoU and angle difference).
#[derive(Debug, Default)]
pub struct EvaluateStage;

/// Rows per written batch (and Parquet row group).
const BATCH_ROWS: usize = 1 << 16;

impl StageKind for EvaluateStage {
    type Params = EvaluateParams;
    const KIND: &'static str = "evaluate";
    const WRITES: &'static [grasp_engine::Output] = &[grasp_engine::Output::Table(MATCHES)];

    fn reads(&self, _params: &Self::Params) -> grasp_engine::Reads {
        grasp_engine::Reads::new()
            .required(Table::Predictions.name())
            .required(Table::Grasps.name())
    }

    fn describe(&self) -> &'static str {
        "match each prediction with every ground-truth rectangle of its scene (IoU exact and raster, angle difference): a matches table"
    }

    fn validate(
        &self,
        _: &EvaluateParams,
        inputs: &BTreeMap<String, String>,
    ) -> Result<(), String> {
        if inputs.is_empty() {
            return Err(
                "an evaluate stage needs inputs: a stage with predictions and the stages with the grasps of its scenes"
                    .into(),
            );
        }
        Ok(())
    }

    fn run(&self, params: &EvaluateParams, ctx: &StageContext) -> Result<(), StageError> {
        let pred_dirs = ctx.input_tables(Table::Predictions);
        if pred_dirs.is_empty() {
            return Err(StageError::msg(
                "no input has a predictions table (add the train stage to inputs)",
            ));
        }
        let grasp_dirs = ctx.input_tables(Table::Grasps);
        if grasp_dirs.is_empty() {
            return Err(StageError::msg(
                "no input has a grasps table (add the ingest or trial stages of the predicted scenes to inputs)",
            ));
        }
        let mut grasps = Vec::new();
        for dir in &grasp_dirs {
            grasps.extend(grasp_io::read_records::<GraspRecord>(dir)?);
        }
        let gt = ground_truth(&grasps, params.positives_only);
        drop(grasps);
        let mut predictions = Vec::new();
        for dir in &pred_dirs {
            predictions.extend(grasp_io::read_records::<PredictionRecord>(dir)?);
        }
        let options = MatchOptions {
            raster_iou: params.raster_iou,
            positives_only: params.positives_only,
        };
        let mut writer = ctx.writer(MATCHES)?;
        let (mut rows, mut unmatched) = (0usize, 0usize);
        let bar = ctx.progress(predictions.len() as u64, "predictions");
        // Chunks of predictions bound the memory of the match rows (a Jacquard scene has
        // hundreds of ground-truth rectangles).
        for chunk in predictions.chunks(1024) {
            let matches = compute_matches(chunk, &gt, options);
            unmatched += matches.iter().filter(|m| m.grasp_index.is_none()).count();
            for part in matches.chunks(BATCH_ROWS) {
                let batch = to_batch(part).map_err(|e| grasp_io::IoError::Arrow {
                    path: writer.dir().to_owned(),
                    source: e.into(),
                })?;
                writer.write(&batch)?;
            }
            rows += matches.len();
            bar.inc(chunk.len() as u64);
        }
        bar.finish_and_clear();
        writer.finish()?;
        ctx.info(format!(
            "{} predictions, {} scenes with ground truth: {rows} matches ({unmatched} predictions without ground truth)",
            predictions.len(),
            gt.len()
        ));
        Ok(())
    }
}
