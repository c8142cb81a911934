//! The params of a `train` stage: what is trained (`freeze`, `init_from`), on which split, the
//! model, the optimiser and its schedule, augmentation, and their checks.

use std::path::PathBuf;

use grasp_augment::AugmentConfig;
use serde::{Deserialize, Serialize};

use crate::data::{LoaderConfig, TargetChoice};
use crate::model::{AngleEncoding, Arch, HeadKind, InputKind, ModelConfig};
use crate::optim::{OptimizerConfig, PlateauConfig};
use crate::target::LossConfig;
use crate::trainer::TrainConfig;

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

    pub(crate) fn check(&self) -> Result<(), String> {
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
