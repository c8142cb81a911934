//! The `evaluate` stage kind.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;

use grasp_engine::{StageContext, StageError, StageKind};
use grasp_schema::{
    GraspRecord, META_SCHEMA_VERSION, META_TABLE, PredictionRecord, SCHEMA_VERSION, Table,
};
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;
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
    const WRITES: &'static [&'static str] = &[MATCHES];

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
        let path = ctx.out_path(format!("{MATCHES}/part-00000.parquet"))?;
        let file = File::create(&path).map_err(grasp_io::IoError::io("creating", &path))?;
        let props = WriterProperties::builder()
            .set_compression(Compression::ZSTD(ZstdLevel::try_new(3).expect("level")))
            .set_max_row_group_row_count(Some(BATCH_ROWS))
            .set_key_value_metadata(Some(vec![
                KeyValue::new(META_SCHEMA_VERSION.to_owned(), SCHEMA_VERSION.to_string()),
                KeyValue::new(META_TABLE.to_owned(), MATCHES.to_owned()),
            ]))
            .set_created_by(format!("grasp {}", env!("CARGO_PKG_VERSION")))
            .build();
        let parquet_err = |e: parquet::errors::ParquetError| grasp_io::IoError::Parquet {
            path: path.clone(),
            source: e.into(),
        };
        let mut writer =
            ArrowWriter::try_new(BufWriter::new(file), crate::matches_schema(), Some(props))
                .map_err(parquet_err)?;
        let (mut rows, mut unmatched) = (0usize, 0usize);
        let bar = ctx.progress(predictions.len() as u64, "predictions");
        // Chunks of predictions bound the memory of the match rows (a Jacquard scene has
        // hundreds of ground-truth rectangles).
        for chunk in predictions.chunks(1024) {
            let matches = compute_matches(chunk, &gt, options);
            unmatched += matches.iter().filter(|m| m.grasp_index.is_none()).count();
            for part in matches.chunks(BATCH_ROWS) {
                let batch = to_batch(part).map_err(|e| grasp_io::IoError::Arrow {
                    path: path.clone(),
                    source: e.into(),
                })?;
                writer.write(&batch).map_err(parquet_err)?;
            }
            rows += matches.len();
            bar.inc(chunk.len() as u64);
        }
        bar.finish_and_clear();
        let file = writer.into_inner().map_err(parquet_err)?;
        file.into_inner()
            .map_err(|e| grasp_io::IoError::io("writing", &path)(e.into_error()))?
            .sync_all()
            .map_err(grasp_io::IoError::io("syncing", &path))?;
        ctx.info(format!(
            "{} predictions, {} scenes with ground truth: {rows} matches ({unmatched} predictions without ground truth)",
            predictions.len(),
            gt.len()
        ));
        Ok(())
    }
}
