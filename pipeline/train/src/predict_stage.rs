//! The `predict` stage kind: a model trained elsewhere (a checkpoint folder as `train` writes
//! it) predicts the scenes of its inputs, into a `predictions` table that `evaluate` and
//! `execute` read as they read a `train` stage's.
//!
//! ```yaml
//! saved:
//!   kind: predict
//!   inputs: [new_sim]                 # scenes (and optionally splits)
//!   params: { checkpoint: ../../runs/mars-study/stages/finetune_map/v-…/checkpoints/best }
//! ```

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use grasp_engine::{StageContext, StageError, StageKind};
use grasp_schema::{SceneRecord, SplitRecord, Table};
use serde::{Deserialize, Serialize};

use crate::TrainError;
use crate::data::{self, LoaderConfig, TargetChoice};
use crate::predict::checkpoint_dir;
use crate::stage::{SplitSelect, prediction_rows, read_all, stage_run_id};
use crate::trainer;
use crate::weights;

/// Params of a `predict` stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PredictParams {
    /// A checkpoint folder (`model.json` + `model.safetensors`) or a `train` stage's output
    /// folder (its `checkpoints/best` is used), relative to the pipeline file.
    pub checkpoint: PathBuf,
    /// Predict only the scenes that these split rows put in `subset` (default: every scene
    /// of the inputs).
    #[serde(default)]
    pub split: Option<SplitSelect>,
    /// The `subset` column, and with `split` the subset predicted. Default `test`.
    #[serde(default = "default_subset")]
    pub subset: String,
    /// The `phase` column. Default: the stage name.
    #[serde(default)]
    pub phase: Option<String>,
    /// Images per forward pass. Default 16.
    #[serde(default = "default_batch")]
    pub batch_size: usize,
}

fn default_subset() -> String {
    "test".into()
}
fn default_batch() -> usize {
    16
}

/// Runs a saved model on the scenes of its inputs.
#[derive(Debug, Default)]
pub struct PredictStage;

impl StageKind for PredictStage {
    type Params = PredictParams;
    const KIND: &'static str = "predict";
    const WRITES: &'static [grasp_engine::Output] =
        &[grasp_engine::Output::Table(grasp_schema::PREDICTIONS)];

    /// Scenes (and splits, to select a subset) from its inputs; the checkpoint is a folder
    /// named in its params, from outside the pipeline.
    fn reads(&self, _params: &PredictParams) -> grasp_engine::Reads {
        grasp_engine::Reads::new()
            .required(Table::Scenes.name())
            .optional(Table::Splits.name())
    }

    fn describe(&self) -> &'static str {
        "predict the scenes of its inputs with a saved checkpoint (a folder written by a train stage); writes predictions"
    }

    fn validate(
        &self,
        p: &PredictParams,
        _inputs: &BTreeMap<String, String>,
    ) -> Result<(), String> {
        if p.batch_size == 0 {
            return Err("batch_size must be at least 1".into());
        }
        if p.subset.is_empty() {
            return Err("subset: give a name, e.g. test".into());
        }
        Ok(())
    }

    fn source_paths(&self, p: &PredictParams, base_dir: &Path) -> Vec<PathBuf> {
        let dir = checkpoint_dir(&base_dir.join(&p.checkpoint));
        vec![
            dir.join(weights::CONFIG_FILE),
            dir.join(weights::WEIGHTS_FILE),
        ]
    }

    fn run(&self, p: &PredictParams, ctx: &StageContext) -> Result<(), StageError> {
        run_predict(p, ctx).map_err(|e| StageError::Other(Box::new(e)))
    }
}

fn run_predict(p: &PredictParams, ctx: &StageContext) -> Result<(), TrainError> {
    let dir = checkpoint_dir(&ctx.resolve(&p.checkpoint));
    if !dir.join(weights::CONFIG_FILE).is_file() {
        return Err(TrainError::Config(format!(
            "checkpoint: {} has no {} (give a checkpoint folder or a train stage's output folder)",
            dir.display(),
            weights::CONFIG_FILE
        )));
    }
    let model = weights::load_checkpoint(&dir, &crate::default_device())?;
    let cfg = model.config().clone();
    let mut scenes: Vec<SceneRecord> = read_all(ctx, Table::Scenes)?;
    // One prediction per scene, whichever inputs repeat it.
    let mut seen = BTreeSet::new();
    scenes.retain(|s| seen.insert(s.scene_id.clone()));
    if let Some(sel) = &p.split {
        let splits: Vec<SplitRecord> = read_all(ctx, Table::Splits)?;
        let keep: BTreeSet<&str> = splits
            .iter()
            .filter(|r| r.scheme == sel.scheme && r.fold == sel.fold && r.subset == p.subset)
            .map(|r| r.scene_id.as_str())
            .collect();
        if keep.is_empty() {
            return Err(TrainError::Config(format!(
                "split: no `{}` rows for scheme `{}` fold {} among the inputs",
                p.subset, sel.scheme, sel.fold
            )));
        }
        scenes.retain(|s| keep.contains(s.scene_id.as_str()));
    }
    if scenes.is_empty() {
        return Err(TrainError::Data(
            "no scenes to predict among the inputs".into(),
        ));
    }
    ctx.info(format!(
        "{} scenes with {} ({:?} {:?} head, {}×{} {:?})",
        scenes.len(),
        dir.display(),
        cfg.arch,
        cfg.head,
        cfg.image_size,
        cfg.image_size,
        cfg.input
    ));
    let items = data::join(scenes, Vec::new());
    let loader = LoaderConfig {
        image_size: cfg.image_size,
        input: cfg.input,
        encoding: cfg.angle_encoding,
        target: TargetChoice::Consensus,
        augment: None,
        seed: 0,
    };
    let loss = crate::target::LossConfig {
        encoding: cfg.angle_encoding,
        angle_weight: 1.0,
    };
    let (_, preds) = trainer::evaluate(&model, &items, &loader, &loss, p.batch_size)?;
    let checkpoint = dir
        .file_name()
        .map_or_else(|| "given".to_owned(), |n| n.to_string_lossy().into_owned());
    let phase = p.phase.clone().unwrap_or_else(|| ctx.stage.clone());
    let rows = prediction_rows(
        &stage_run_id(ctx),
        &phase,
        0,
        &checkpoint,
        &p.subset,
        &preds,
    );
    let mut w = ctx.writer(Table::Predictions)?;
    w.write_records(&rows)?;
    w.finish()?;
    ctx.info(format!("{} predictions", rows.len()));
    Ok(())
}
