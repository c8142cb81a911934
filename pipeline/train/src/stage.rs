//! The `train` stage kind.
//!
//! Reads `scenes`, `grasps` and `splits` from its inputs, trains, and writes
//!
//! * `checkpoints/best/` and `checkpoints/last/`: `model.safetensors` (torchvision names) and
//!   `model.json` (the [`ModelConfig`]);
//! * `metrics`: one row per epoch and subset (`train`: running figures of the epoch's
//!   augmented batches; `val`: evaluation-mode pass);
//! * `predictions`: top-1 rectangles for train and val at the first, middle and last epochs and
//!   for the best checkpoint, in the scenes' original pixels;
//! * `tensorboard/events.out.tfevents.*`: step loss, and per-epoch loss, accuracy, mean IoU,
//!   angle error and learning rate (hand-written event files, see [`crate::tboard`]).
//!
//! The reference's three-phase schedule is three stages:
//!
//! ```yaml
//! head:
//!   kind: train
//!   inputs: [cornell, cornell_split]
//!   params: { freeze: backbone, weights: weights/resnet50-imagenet.pth, epochs: 10,
//!             optimizer: { kind: adam, lr: 1.0e-3 }, split: { scheme: image_wise_holdout } }
//! full:
//!   kind: train
//!   inputs: [cornell, cornell_split, head]
//!   params: { init_from: head, epochs: 30, optimizer: { kind: adam, lr: 1.0e-4 },
//!             split: { scheme: image_wise_holdout } }
//! finetune:
//!   kind: train
//!   inputs: [sim, sim_split, full]
//!   params: { init_from: full, epochs: 20, optimizer: { kind: sgd, lr: 1.0e-4, momentum: 0.9 },
//!             split: { scheme: object_wise_holdout } }
//! ```

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use grasp_augment::AugmentConfig;
use grasp_engine::{Reads, StageContext, StageError, StageKind};
use grasp_geom::GraspRect;
use grasp_io::{TableWriter, WriteOptions};
use grasp_schema::{GraspRecord, MetricRecord, PredictionRecord, SceneRecord, SplitRecord, Table};
use indicatif::ProgressBar;
use serde::{Deserialize, Serialize};

use crate::TrainError;
use crate::data::{self, LoaderConfig, TargetChoice};
use crate::metrics::Tally;
use crate::model::{AngleEncoding, Arch, HeadKind, InputKind, ModelConfig, ResNet};
use crate::optim::{OptimizerConfig, PlateauConfig};
use crate::target::LossConfig;
use crate::tboard::EventWriter;
use crate::trainer::{self, EpochControl, Observer, TrainConfig, TrainSummary};
use crate::weights::{self, LoadScope};

/// What is trained.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Freeze {
    /// Everything trains.
    #[default]
    None,
    /// Only the head trains; the backbone runs in evaluation mode and does not change.
    Backbone,
}

/// Which split rows select the train and val subsets.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SplitSelect {
    /// `splits.scheme`, e.g. `image_wise_holdout`, `object_wise_5fold`.
    pub scheme: String,
    /// `splits.fold`. Default 0.
    #[serde(default)]
    pub fold: u32,
}

/// Params of a `train` stage. Every key has the default shown.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TrainParams {
    /// Backbone: `resnet18`, `resnet34`, `resnet50` or `{custom: {block, layers, planes}}`.
    /// Default `resnet50`.
    #[serde(default = "default_arch")]
    pub arch: Arch,
    /// `rgb` or `rgbd`. Default `rgb`.
    #[serde(default)]
    pub input: InputKind,
    /// Square input side, pixels. Default 224.
    #[serde(default = "default_image_size")]
    pub image_size: u32,
    /// Hidden units of the head. Default 1024.
    #[serde(default = "default_hidden")]
    pub head_hidden: usize,
    /// Dropout of the head. Default 0.2.
    #[serde(default = "default_dropout")]
    pub dropout: f64,
    /// `plain` (θ/(π/2), the reference) or `sin_cos`. Default `plain`.
    #[serde(default)]
    pub angle_encoding: AngleEncoding,
    /// Loss weight of the angle term(s). Default 1.
    #[serde(default = "default_one")]
    pub angle_weight: f64,
    /// `regression` (the reference's: one rectangle from pooled features) or `grasp_map`
    /// (dense per-cell quality, angle and width at stride 4, trained on every trial,
    /// failures included; `image_size` a multiple of 32). Default `regression`.
    #[serde(default)]
    pub head: HeadKind,
    /// Which successful rectangle of a scene is its regression target: `consensus` (the one
    /// that agrees, under the rectangle metric, with the most others: the same target every
    /// epoch, itself a valid grasp) or `random` (the reference's: a random positive each
    /// epoch, whose average over epochs can be an invalid grasp). Default `consensus`.
    #[serde(default)]
    pub target: TargetChoice,
    /// Backbone weights to start from (torchvision `.pth` or `.safetensors`, e.g. `ImageNet`),
    /// relative to the pipeline file; the head starts random. Default none: random
    /// initialisation (the log says so).
    #[serde(default)]
    pub weights: Option<PathBuf>,
    /// Start from another `train` stage's best checkpoint, or a `search` stage's (its best
    /// trial's); it must be one of the inputs and have the same arch, input, head and angle
    /// encoding. Default none.
    #[serde(default)]
    pub init_from: Option<String>,
    /// `none` or `backbone` (train the head only). Default `none`.
    #[serde(default)]
    pub freeze: Freeze,
    #[serde(default)]
    pub optimizer: OptimizerConfig,
    /// Default 32.
    #[serde(default = "default_batch")]
    pub batch_size: usize,
    /// Default 10.
    #[serde(default = "default_epochs")]
    pub epochs: usize,
    /// `ReduceLROnPlateau` on the training loss; `null` turns it off. Default
    /// `{factor: 0.1, patience: 3, min_lr: 1e-7}`.
    #[serde(default = "default_plateau")]
    pub plateau: Option<PlateauConfig>,
    /// Early stopping on validation accuracy after this many epochs without improvement;
    /// `null` turns it off. Default 5.
    #[serde(default = "default_patience")]
    pub early_stopping_patience: Option<usize>,
    /// Split rows selecting `train` and `val`; `null`: every scene trains, no validation.
    /// Default `null`.
    #[serde(default)]
    pub split: Option<SplitSelect>,
    /// On-the-fly augmentation of training samples (grasp-augment's config; `output_size`
    /// follows `image_size`); `null` turns it off. Default grasp-augment's defaults.
    #[serde(default = "default_augment")]
    pub augment: Option<AugmentConfig>,
    /// Seed of initialisation, shuffling, augmentation, targets and dropout. Default 0.
    #[serde(default)]
    pub seed: u64,
    /// The `phase` column of metrics and predictions. Default: the stage name.
    #[serde(default)]
    pub phase: Option<String>,
    /// Write the `predictions` table. Default true.
    #[serde(default = "default_true")]
    pub predictions: bool,
    /// Write TensorBoard event files. Default true.
    #[serde(default = "default_true")]
    pub tensorboard: bool,
}

fn default_arch() -> Arch {
    Arch::Resnet50
}
fn default_image_size() -> u32 {
    224
}
fn default_hidden() -> usize {
    1024
}
fn default_dropout() -> f64 {
    0.2
}
fn default_one() -> f64 {
    1.0
}
fn default_batch() -> usize {
    32
}
fn default_epochs() -> usize {
    10
}
#[allow(clippy::unnecessary_wraps)]
fn default_plateau() -> Option<PlateauConfig> {
    Some(PlateauConfig::default())
}
#[allow(clippy::unnecessary_wraps)]
fn default_patience() -> Option<usize> {
    Some(5)
}
#[allow(clippy::unnecessary_wraps)]
fn default_augment() -> Option<AugmentConfig> {
    Some(AugmentConfig::default())
}
fn default_true() -> bool {
    true
}

impl Default for TrainParams {
    fn default() -> Self {
        serde_json::from_str("{}").expect("every key has a default")
    }
}

impl TrainParams {
    /// The model these params build.
    pub fn model_config(&self) -> ModelConfig {
        ModelConfig {
            arch: self.arch,
            input: self.input,
            image_size: self.image_size,
            head_hidden: self.head_hidden,
            dropout: self.dropout,
            angle_encoding: self.angle_encoding,
            head: self.head,
        }
    }

    /// The loop's settings.
    pub fn train_config(&self) -> TrainConfig {
        TrainConfig {
            optimizer: self.optimizer.clone(),
            batch_size: self.batch_size,
            epochs: self.epochs,
            plateau: self.plateau,
            early_stopping_patience: self.early_stopping_patience,
            freeze_backbone: self.freeze == Freeze::Backbone,
            loss: LossConfig {
                encoding: self.angle_encoding,
                angle_weight: self.angle_weight,
            },
            loader: LoaderConfig {
                image_size: self.image_size,
                input: self.input,
                encoding: self.angle_encoding,
                target: self.target,
                augment: self.augment.clone(),
                seed: self.seed,
            },
            predictions: self.predictions,
        }
    }

    fn check(&self) -> Result<(), String> {
        self.optimizer.validate()?;
        if let Some(a) = &self.augment {
            a.validate().map_err(|e| format!("augment.{e}"))?;
        }
        if !(32..=4096).contains(&self.image_size) {
            return Err(format!(
                "image_size: expected 32..=4096, got {}",
                self.image_size
            ));
        }
        if self.head == HeadKind::GraspMap && !self.image_size.is_multiple_of(32) {
            return Err(format!(
                "image_size: a grasp_map head needs a multiple of 32, got {}",
                self.image_size
            ));
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return Err(format!("dropout: expected [0, 1), got {}", self.dropout));
        }
        if self.batch_size == 0 || self.epochs == 0 || self.head_hidden == 0 {
            return Err("batch_size, epochs and head_hidden must be at least 1".into());
        }
        if !(self.angle_weight.is_finite() && self.angle_weight >= 0.0) {
            return Err("angle_weight: expected ≥ 0".into());
        }
        if let Arch::Custom(c) = self.arch
            && (c.planes == 0 || c.layers.contains(&0))
        {
            return Err("arch.custom: planes and every stage's block count must be ≥ 1".into());
        }
        if self.weights.is_some() && self.init_from.is_some() {
            return Err("weights and init_from: give one, not both".into());
        }
        if self.freeze == Freeze::Backbone && self.weights.is_none() && self.init_from.is_none() {
            return Err(
                "freeze: backbone needs a trained backbone: give `weights:` (a torchvision \
                        .pth or .safetensors file, e.g. ImageNet's) or `init_from:` a trained \
                        stage; a randomly initialised backbone that never trains learns nothing \
                        useful (use `freeze: none` to train the whole network)"
                    .into(),
            );
        }
        if let Some(p) = &self.plateau
            && !(p.factor > 0.0 && p.factor < 1.0)
        {
            return Err(format!("plateau.factor: expected (0, 1), got {}", p.factor));
        }
        Ok(())
    }
}

/// The artifact of a `train` (or `search`) output that `init_from` and `predict` read: its
/// `checkpoints/` folder.
pub const CHECKPOINT: &str = "checkpoint";

/// What a stage training on `params` reads: scenes and grasps, splits when `split` selects
/// some, and the checkpoint of its `init_from` input.
pub fn train_reads(params: &TrainParams) -> Reads {
    let r = Reads::new()
        .required(Table::Scenes.name())
        .required(Table::Grasps.name());
    let r = if params.split.is_some() {
        r.required(Table::Splits.name())
    } else {
        r.optional(Table::Splits.name())
    };
    match &params.init_from {
        Some(from) => r.required_from(CHECKPOINT, from.clone()),
        None => r,
    }
}

/// The `train` stage kind.
#[derive(Debug, Default)]
pub struct Train;

impl StageKind for Train {
    type Params = TrainParams;
    const KIND: &'static str = "train";
    const WRITES: &'static [grasp_engine::Output] = &[
        grasp_engine::Output::Table(grasp_schema::METRICS),
        grasp_engine::Output::Table(grasp_schema::PREDICTIONS),
        grasp_engine::Output::Artifact(CHECKPOINT),
    ];

    fn reads(&self, params: &TrainParams) -> Reads {
        train_reads(params)
    }
    /// 2: the grasp map's output layer starts near zero and its geometry is taught around
    /// each success ([`crate::grasp_map`]).
    const VERSION: u32 = 2;

    fn describe(&self) -> &'static str {
        "train a ResNet grasp regressor (Candle) on scenes/grasps/splits; writes checkpoints, metrics, predictions"
    }

    fn validate(
        &self,
        params: &TrainParams,
        inputs: &BTreeMap<String, String>,
    ) -> Result<(), String> {
        params.check()?;
        if let Some(from) = &params.init_from {
            // That it holds a checkpoint is the contract's check (`train_reads`).
            if !inputs.contains_key(from) {
                return Err(format!(
                    "init_from: `{from}` must be one of this stage's inputs"
                ));
            }
        }
        Ok(())
    }

    fn source_paths(&self, params: &TrainParams, base_dir: &Path) -> Vec<PathBuf> {
        params.weights.iter().map(|w| base_dir.join(w)).collect()
    }

    fn run(&self, params: &TrainParams, ctx: &StageContext) -> Result<(), StageError> {
        run_stage(params, ctx).map_err(|e| StageError::Other(Box::new(e)))
    }
}

/// Called by a [`run_train`] run at the end of every epoch with that epoch's `metrics` rows
/// (`train`, then `val` when there is a validation set); its answer can end the run. The
/// `search` stage reports a trial's intermediate values and prunes through it.
pub trait EpochObserver {
    fn after_epoch(&mut self, epoch: usize, rows: &[MetricRecord]) -> EpochControl;
}

/// A stage's `scenes`, `grasps` and `splits` inputs, read once (a search's trials share them).
#[derive(Debug, Clone)]
pub struct TrainInputs {
    pub items: Vec<data::SceneItem>,
    pub splits: Vec<SplitRecord>,
}

impl TrainInputs {
    /// Reads every input's `scenes`, `grasps` and `splits`.
    pub fn read(ctx: &StageContext) -> Result<TrainInputs, TrainError> {
        let scenes: Vec<SceneRecord> = read_all(ctx, Table::Scenes)?;
        let grasps: Vec<GraspRecord> = read_all(ctx, Table::Grasps)?;
        let splits: Vec<SplitRecord> = read_all(ctx, Table::Splits)?;
        Ok(TrainInputs {
            items: data::join(scenes, grasps),
            splits,
        })
    }
}

/// Where a [`run_train`] run writes and who watches it.
pub struct TrainRun<'a> {
    /// Output folder of `checkpoints/`, `metrics/`, `predictions/` and `tensorboard/`.
    pub out_dir: PathBuf,
    /// The `run_id` column of metrics and predictions.
    pub run_id: String,
    /// The `phase` column when the params give none.
    pub phase: String,
    /// Prefix of the run's log lines (e.g. `trial 7: `).
    pub log_prefix: String,
    /// Called after every epoch; `None`: the plain `train` behaviour.
    pub observer: Option<&'a mut dyn EpochObserver>,
}

impl std::fmt::Debug for TrainRun<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TrainRun")
            .field("out_dir", &self.out_dir)
            .field("run_id", &self.run_id)
            .field("phase", &self.phase)
            .finish_non_exhaustive()
    }
}

/// Every row of `table` across the stage's inputs.
pub(crate) fn read_all<R: grasp_schema::Record>(
    ctx: &StageContext,
    table: Table,
) -> Result<Vec<R>, TrainError> {
    let mut out = Vec::new();
    for dir in ctx.input_tables(table) {
        out.extend(grasp_io::read_records::<R>(&dir)?);
    }
    Ok(out)
}

/// The `run_id` column of a stage's tables: its name and the head of its fingerprint.
pub(crate) fn stage_run_id(ctx: &StageContext) -> String {
    format!(
        "{}-{}",
        ctx.stage,
        &ctx.fingerprint[..ctx.fingerprint.len().min(12)]
    )
}

/// `predictions` rows of top-1 rectangles (scene id, rectangle in the scene's pixels).
pub(crate) fn prediction_rows(
    run_id: &str,
    phase: &str,
    epoch: u32,
    checkpoint: &str,
    subset: &str,
    preds: &[(String, GraspRect)],
) -> Vec<PredictionRecord> {
    preds
        .iter()
        .map(|(id, r)| PredictionRecord {
            run_id: run_id.to_owned(),
            phase: phase.to_owned(),
            epoch,
            checkpoint: checkpoint.to_owned(),
            subset: subset.to_owned(),
            scene_id: id.clone(),
            x_px: r.x_px,
            y_px: r.y_px,
            width_px: r.width_px,
            jaw_px: r.jaw_px,
            theta_rad: r.theta_rad,
            score: None,
        })
        .collect()
}

/// Splits items into (train, val) by the split rows.
fn select(
    items: Vec<data::SceneItem>,
    splits: &[SplitRecord],
    sel: Option<&SplitSelect>,
) -> Result<(Vec<data::SceneItem>, Vec<data::SceneItem>), TrainError> {
    let Some(sel) = sel else {
        return Ok((items, Vec::new()));
    };
    let rows: BTreeMap<&str, &str> = splits
        .iter()
        .filter(|r| r.scheme == sel.scheme && r.fold == sel.fold)
        .map(|r| (r.scene_id.as_str(), r.subset.as_str()))
        .collect();
    if rows.is_empty() {
        let have: BTreeSet<String> = splits
            .iter()
            .map(|r| format!("{} fold {}", r.scheme, r.fold))
            .collect();
        return Err(TrainError::Config(format!(
            "split: no rows for scheme `{}` fold {}; the inputs have [{}]",
            sel.scheme,
            sel.fold,
            have.into_iter().collect::<Vec<_>>().join(", ")
        )));
    }
    let (mut train, mut val) = (Vec::new(), Vec::new());
    for it in items {
        match rows.get(it.scene.scene_id.as_str()) {
            Some(&"train") => train.push(it),
            Some(&"val") => val.push(it),
            _ => {}
        }
    }
    Ok((train, val))
}

struct StageObserver<'a, 'o> {
    ctx: &'a StageContext,
    log_prefix: String,
    epoch_observer: Option<&'o mut dyn EpochObserver>,
    run_id: String,
    phase: String,
    metrics: Vec<MetricRecord>,
    predictions: Option<TableWriter>,
    tb: Option<EventWriter>,
    bar: ProgressBar,
    ckpt_dir: PathBuf,
    batch_images: usize,
}

impl StageObserver<'_, '_> {
    fn info(&self, message: impl std::fmt::Display) {
        self.ctx.info(format!("{}{message}", self.log_prefix));
    }
}

impl Observer for StageObserver<'_, '_> {
    fn on_step(&mut self, epoch: usize, step: usize, total: usize, loss: f64, acc: f64, lr: f64) {
        self.bar.set_length(total as u64);
        self.bar.set_position(step as u64);
        self.bar.set_message(format!(
            "epoch {epoch} loss {loss:.4} acc {:.1}% lr {lr:.1e}",
            100.0 * acc
        ));
        if let Some(tb) = &mut self.tb {
            let _ = tb.scalars(step as i64, &[("train/step_loss", loss as f32)]);
        }
    }

    fn on_epoch(&mut self, epoch: usize, subset: &str, t: &Tally, lr: f64, seconds: f64) {
        let images = if subset == "train" {
            t.loss_images.max(t.images)
        } else {
            t.images
        };
        let _ = self.batch_images;
        let row = MetricRecord {
            run_id: self.run_id.clone(),
            phase: self.phase.clone(),
            epoch: epoch as u32,
            subset: subset.to_owned(),
            loss: t.loss(),
            mse: t.mse(),
            rmse: t.mse().map(f64::sqrt),
            mean_iou: t.mean_iou(),
            mean_angle_err_deg: t.mean_angle_err_deg(),
            accuracy: t.accuracy(),
            lr: Some(lr),
            seconds: Some(seconds),
            images_per_s: (seconds > 0.0).then(|| images as f64 / seconds),
        };
        self.info(format!(
            "epoch {epoch} {subset}: loss {:.5} acc {:.3} IoU {:.3} angle {:.1}° lr {lr:.2e} {seconds:.1} s",
            row.loss.unwrap_or(f64::NAN),
            row.accuracy.unwrap_or(f64::NAN),
            row.mean_iou.unwrap_or(f64::NAN),
            row.mean_angle_err_deg.unwrap_or(f64::NAN),
        ));
        if let Some(tb) = &mut self.tb {
            let v = |x: Option<f64>| x.unwrap_or(f64::NAN) as f32;
            let tags = [
                (format!("{subset}/loss"), v(row.loss)),
                (format!("{subset}/accuracy"), v(row.accuracy)),
                (format!("{subset}/mean_iou"), v(row.mean_iou)),
                (format!("{subset}/angle_err_deg"), v(row.mean_angle_err_deg)),
                (format!("{subset}/lr"), lr as f32),
            ];
            let refs: Vec<(&str, f32)> = tags.iter().map(|(k, v)| (k.as_str(), *v)).collect();
            let _ = tb.scalars(epoch as i64, &refs);
        }
        self.metrics.push(row);
    }

    fn on_predictions(
        &mut self,
        epoch: usize,
        checkpoint: &str,
        subset: &str,
        preds: &[(String, GraspRect)],
    ) -> Result<(), TrainError> {
        let Some(w) = &mut self.predictions else {
            return Ok(());
        };
        let rows = prediction_rows(
            &self.run_id,
            &self.phase,
            epoch as u32,
            checkpoint,
            subset,
            preds,
        );
        w.write_records(&rows)?;
        Ok(())
    }

    fn on_best(&mut self, epoch: usize, model: &ResNet) -> Result<(), TrainError> {
        self.info(format!("epoch {epoch}: new best, saving checkpoints/best"));
        weights::save_checkpoint(model, &self.ckpt_dir.join("best"))
    }

    fn on_log(&mut self, message: &str) {
        self.info(message);
    }

    fn on_epoch_end(&mut self, epoch: usize) -> EpochControl {
        let Some(o) = self.epoch_observer.as_mut() else {
            return EpochControl::Continue;
        };
        let rows: Vec<MetricRecord> = self
            .metrics
            .iter()
            .filter(|m| m.epoch as usize == epoch)
            .cloned()
            .collect();
        o.after_epoch(epoch, &rows)
    }
}

fn run_stage(params: &TrainParams, ctx: &StageContext) -> Result<(), TrainError> {
    let inputs = TrainInputs::read(ctx)?;
    let run = TrainRun {
        out_dir: ctx.out_dir.clone(),
        run_id: stage_run_id(ctx),
        phase: ctx.stage.clone(),
        log_prefix: String::new(),
        observer: None,
    };
    run_train(params, ctx, inputs, run).map(|_| ())
}

/// A `train` run into `run.out_dir` with the stage's inputs already read: what the `train`
/// stage does (into its own output folder), and what a `search` stage does per trial. `ctx`
/// gives the log, the progress bars, and the `init_from` input.
pub fn run_train(
    params: &TrainParams,
    ctx: &StageContext,
    inputs: TrainInputs,
    run: TrainRun<'_>,
) -> Result<TrainSummary, TrainError> {
    let TrainRun {
        out_dir,
        run_id,
        phase,
        log_prefix,
        observer,
    } = run;
    let own_output = out_dir == ctx.out_dir;
    let out_path = |rel: &str| -> Result<PathBuf, TrainError> {
        if own_output {
            return Ok(ctx.out_path(rel)?);
        }
        let p = out_dir.join(rel);
        if let Some(parent) = p.parent() {
            std::fs::create_dir_all(parent).map_err(TrainError::io("creating folder", parent))?;
        }
        Ok(p)
    };
    let writer = |table: Table| -> Result<TableWriter, TrainError> {
        if own_output {
            return Ok(ctx.writer(table)?);
        }
        Ok(TableWriter::create(
            out_dir.join(table.name()),
            table,
            WriteOptions::default(),
        )?)
    };
    let info = |m: String| ctx.info(format!("{log_prefix}{m}"));
    let (train_items, val_items) = select(inputs.items, &inputs.splits, params.split.as_ref())?;
    info(format!(
        "{} training scenes, {} validation scenes",
        train_items.len(),
        val_items.len()
    ));

    let device = crate::default_device();
    let cfg = params.model_config();
    let model = ResNet::new(&cfg, &device, params.seed)?;
    model.seed_dropout(params.seed);
    if let Some(w) = &params.weights {
        let path = ctx.resolve(w);
        let r = weights::load_file(&model, &path, LoadScope::Backbone)?;
        info(format!(
            "loaded {} backbone tensors from {}{}{}; head initialised randomly",
            r.loaded,
            path.display(),
            if r.widened_conv1 {
                " (conv1 widened to RGB-D with the mean RGB filter)"
            } else {
                ""
            },
            if r.ignored.is_empty() {
                String::new()
            } else {
                format!(", ignored {}", r.ignored.join(", "))
            },
        ));
    } else if let Some(from) = &params.init_from {
        let input = ctx
            .input(from)
            .ok_or_else(|| TrainError::Config(format!("init_from: `{from}` is not an input")))?;
        let dir = input.dir.join("checkpoints").join("best");
        let theirs = weights::read_config(&dir)?;
        let same = ModelConfig {
            dropout: cfg.dropout,
            ..theirs.clone()
        };
        if same == cfg {
            weights::load_file(&model, &dir.join(weights::WEIGHTS_FILE), LoadScope::Full)?;
            info(format!(
                "initialised from `{from}`'s best checkpoint ({})",
                dir.display()
            ));
        } else if theirs.arch == cfg.arch && theirs.input == cfg.input {
            // Another head on the same backbone (e.g. a grasp map after a regression phase):
            // the backbone transfers, the head starts from its initialisation.
            weights::load_file(
                &model,
                &dir.join(weights::WEIGHTS_FILE),
                LoadScope::Backbone,
            )?;
            info(format!(
                "initialised the backbone from `{from}`'s best checkpoint ({}); its head \
                 ({:?}, {} hidden, {:?}) differs from this stage's, which starts random",
                dir.display(),
                theirs.head,
                theirs.head_hidden,
                theirs.angle_encoding
            ));
        } else {
            return Err(TrainError::Config(format!(
                "init_from `{from}`: its model {theirs:?} differs from this stage's {cfg:?}"
            )));
        }
    } else {
        info(format!(
            "no weights given: random initialisation (torchvision's scheme, seed {})",
            params.seed
        ));
    }

    let tb = if params.tensorboard {
        let dir = out_path("tensorboard/.keep")?;
        let dir = dir.parent().map(Path::to_path_buf).unwrap_or_default();
        let w = EventWriter::create(&dir).map_err(TrainError::io("creating", &dir))?;
        info(format!(
            "TensorBoard: tensorboard --logdir {}",
            dir.display()
        ));
        Some(w)
    } else {
        None
    };
    let ckpt_dir = out_path("checkpoints/.keep")?;
    let ckpt_dir = ckpt_dir.parent().map(Path::to_path_buf).unwrap_or_default();
    let mut obs = StageObserver {
        ctx,
        log_prefix: log_prefix.clone(),
        epoch_observer: observer,
        run_id,
        phase: params.phase.clone().unwrap_or(phase),
        metrics: Vec::new(),
        predictions: if params.predictions {
            Some(writer(Table::Predictions)?)
        } else {
            None
        },
        tb,
        bar: ctx.progress(1, "train"),
        ckpt_dir: ckpt_dir.clone(),
        batch_images: params.batch_size,
    };
    let summary = trainer::train_with_last(
        &model,
        &params.train_config(),
        &train_items,
        &val_items,
        &mut obs,
        |m| weights::save_checkpoint(m, &ckpt_dir.join("last")),
    )?;
    obs.bar.finish_and_clear();
    ctx.info(format!(
        "done: {} epochs{}, best epoch {} (accuracy {:.3}), final lr {:.2e}",
        summary.epochs_run,
        match (summary.stopped_by, summary.stopped_early) {
            (EpochControl::Prune, _) => " (pruned)",
            (EpochControl::Stop, _) => " (stopped)",
            (_, true) => " (early stop)",
            _ => "",
        },
        summary.best_epoch,
        summary.best_accuracy,
        summary.final_lr
    ));
    let mut mw = writer(Table::Metrics)?;
    mw.write_records(&obs.metrics)?;
    mw.finish()?;
    if let Some(w) = obs.predictions.take() {
        w.finish()?;
    }
    Ok(summary)
}
