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

use grasp_engine::{Reads, StageContext, StageError, StageKind};
use grasp_geom::GraspRect;
use grasp_io::{TableWriter, WriteOptions};
use grasp_schema::{GraspRecord, MetricRecord, PredictionRecord, SceneRecord, SplitRecord, Table};

use crate::TrainError;
use crate::data::{self};
use crate::model::{ModelConfig, ResNet};
use crate::tboard::EventWriter;
use crate::trainer::{self, EpochControl, TrainSummary};
use crate::weights::{self, LoadScope};

use crate::observer::StageObserver;
pub use crate::params::{Freeze, SplitSelect, TrainParams};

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
