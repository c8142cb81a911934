//! The epoch loop: training steps with prefetched batches, evaluation, the plateau scheduler,
//! early stopping with the best weights kept, and predictions at the first, middle, last and
//! best epochs. Everything it produces goes to an [`Observer`] (the stage writes tables and
//! files from it; tests keep it in memory).

use std::collections::BTreeMap;
use std::time::Instant;

use candle_core::{Device, Tensor};
use grasp_geom::{GraspRect, SuccessRule};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use crate::TrainError;
use crate::data::{self, LoaderConfig, SceneItem};
use crate::grasp_map;
use crate::metrics::{self, Tally};
use crate::model::{AngleEncoding, HeadKind, Mode, ResNet};
use crate::optim::{EarlyStopping, Optim, OptimizerConfig, Plateau, PlateauConfig};
use crate::target::{self, LossConfig};

/// Everything the loop needs besides the model and the data.
#[derive(Debug, Clone)]
pub struct TrainConfig {
    pub optimizer: OptimizerConfig,
    pub batch_size: usize,
    pub epochs: usize,
    /// `ReduceLROnPlateau` on the training loss; `None` keeps the rate.
    pub plateau: Option<PlateauConfig>,
    /// Early stopping on validation accuracy (training accuracy without a validation set).
    pub early_stopping_patience: Option<usize>,
    /// Train the head only (the backbone runs in evaluation mode, untouched).
    pub freeze_backbone: bool,
    pub loss: LossConfig,
    pub loader: LoaderConfig,
    /// Write `predictions` at the first, middle, last and best epochs.
    pub predictions: bool,
}

/// What an [`Observer`] tells the loop at the end of an epoch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum EpochControl {
    /// Go on (the default: the loop behaves as without the hook).
    #[default]
    Continue,
    /// End the run now, as early stopping does: the best weights are restored and the last
    /// and best predictions are written.
    Stop,
    /// End the run now because it is not promising (a pruner's decision): like `Stop`, but
    /// no last/best predictions are computed.
    Prune,
}

/// Which checkpoint a set of predictions comes from.
pub const CHECKPOINTS: [&str; 4] = ["first", "middle", "last", "best"];

/// Receives what the loop produces.
pub trait Observer {
    /// After each training step: epoch, step within the run, total planned steps, the step's
    /// loss, the epoch's running accuracy, the rate.
    fn on_step(
        &mut self,
        _epoch: usize,
        _step: usize,
        _total: usize,
        _loss: f64,
        _acc: f64,
        _lr: f64,
    ) {
    }
    /// One metrics row: epoch, subset (`train`/`val`), tallies, rate, seconds, images/s.
    fn on_epoch(&mut self, _epoch: usize, _subset: &str, _tally: &Tally, _lr: f64, _seconds: f64) {}
    /// Top-1 predictions in the scenes' original pixels.
    fn on_predictions(
        &mut self,
        _epoch: usize,
        _checkpoint: &str,
        _subset: &str,
        _preds: &[(String, GraspRect)],
    ) -> Result<(), TrainError> {
        Ok(())
    }
    /// A new best epoch (save a checkpoint here).
    fn on_best(&mut self, _epoch: usize, _model: &ResNet) -> Result<(), TrainError> {
        Ok(())
    }
    fn on_log(&mut self, _message: &str) {}
    /// The end of an epoch, after its `train` (and `val`) rows and the best-checkpoint
    /// update: the hook a search uses to report intermediate values and to stop or prune the
    /// run. Default: [`EpochControl::Continue`].
    fn on_epoch_end(&mut self, _epoch: usize) -> EpochControl {
        EpochControl::Continue
    }
}

/// Epoch, checkpoint, subset and the predictions (scene id, rectangle).
pub type RecordedPredictions = (usize, String, String, Vec<(String, GraspRect)>);

/// An observer that keeps everything in memory.
#[derive(Debug, Default)]
pub struct Recorder {
    pub epochs: Vec<(usize, String, Tally, f64)>,
    pub predictions: Vec<RecordedPredictions>,
    pub steps: Vec<f64>,
    pub log: Vec<String>,
}

impl Observer for Recorder {
    fn on_step(&mut self, _: usize, _: usize, _: usize, loss: f64, _: f64, _: f64) {
        self.steps.push(loss);
    }
    fn on_epoch(&mut self, epoch: usize, subset: &str, tally: &Tally, lr: f64, _: f64) {
        self.epochs.push((epoch, subset.to_owned(), *tally, lr));
    }
    fn on_predictions(
        &mut self,
        epoch: usize,
        checkpoint: &str,
        subset: &str,
        preds: &[(String, GraspRect)],
    ) -> Result<(), TrainError> {
        self.predictions.push((
            epoch,
            checkpoint.to_owned(),
            subset.to_owned(),
            preds.to_vec(),
        ));
        Ok(())
    }
    fn on_log(&mut self, message: &str) {
        self.log.push(message.to_owned());
    }
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainSummary {
    pub epochs_run: usize,
    pub best_epoch: usize,
    /// Accuracy of the best epoch on the selection subset (val, else train).
    pub best_accuracy: f64,
    pub stopped_early: bool,
    pub final_lr: f64,
    /// What [`Observer::on_epoch_end`] last answered: `Stop` or `Prune` when it ended the
    /// run, `Continue` otherwise.
    pub stopped_by: EpochControl,
}

/// Evaluation of `items` in evaluation mode (centre crop): tallies and top-1 predictions in
/// original pixels. Loss targets use a fixed draw per image, so they do not move between
/// epochs.
pub fn evaluate(
    model: &ResNet,
    items: &[SceneItem],
    loader: &LoaderConfig,
    loss_cfg: &LossConfig,
    batch_size: usize,
) -> Result<(Tally, Vec<(String, GraspRect)>), TrainError> {
    let rule = SuccessRule::default();
    let mut tally = Tally::default();
    let mut preds = Vec::new();
    let device = model.device().clone();
    let jobs: Vec<Vec<&SceneItem>> = items
        .chunks(batch_size.max(1))
        .map(|c| c.iter().collect())
        .collect();
    data::prefetch(
        jobs,
        |job| data::load_batch(&job, loader, u64::MAX, false, &device),
        |batch| {
            let out = model.forward_cnhw(&batch.x, Mode::Eval)?.detach();
            let rects = score_batch(&out, &batch, model, loader, loss_cfg, &rule, &mut tally)?.1;
            for (i, r) in rects.iter().enumerate() {
                let back = batch.to_original[i].map_rect(r);
                preds.push((batch.scene_ids[i].clone(), back));
            }
            Ok(())
        },
    )?;
    Ok((tally, preds))
}

/// The top-1 rectangle of each image of a batch's outputs, in model-input pixels.
pub fn decode_outputs(
    out: &Tensor,
    head: HeadKind,
    image_size: u32,
    encoding: AngleEncoding,
) -> Result<Vec<GraspRect>, TrainError> {
    Ok(match head {
        HeadKind::Regression => {
            let s = f64::from(image_size);
            out.detach()
                .to_vec2::<f32>()?
                .iter()
                .map(|row| target::decode(row, s, encoding))
                .collect()
        }
        HeadKind::GraspMap => grasp_map::decode(&out.detach(), image_size)?
            .into_iter()
            .map(|(r, _)| r)
            .collect(),
    })
}

/// Loss and scores of a batch's outputs: the differentiable loss (when the batch has
/// targets) and the decoded top-1 rectangles. Accuracy counts only images with a positive
/// ground truth (`schemas/README.md`).
fn score_batch(
    out: &Tensor,
    batch: &data::Batch,
    model: &ResNet,
    loader: &LoaderConfig,
    loss_cfg: &LossConfig,
    rule: &SuccessRule,
    tally: &mut Tally,
) -> Result<(Option<Tensor>, Vec<GraspRect>), TrainError> {
    let head = model.config().head;
    let rects = decode_outputs(out, head, loader.image_size, loader.encoding)?;
    for (i, r) in rects.iter().enumerate() {
        if batch.gts[i].is_empty() {
            continue;
        }
        tally.add(&metrics::score(r, &batch.gts[i], rule));
    }
    if head == HeadKind::GraspMap {
        let t = grasp_map::targets(&batch.labelled, loader.image_size, out.device())?;
        let (loss, mse) = grasp_map::loss(out, &t)?;
        tally.add_loss(
            f64::from(loss.to_scalar::<f32>()?),
            f64::from(mse.to_scalar::<f32>()?),
            batch.len(),
        );
        return Ok((Some(loss), rects));
    }
    let Some(t) = &batch.targets else {
        return Ok((None, rects));
    };
    let idx = Tensor::from_vec(
        batch.target_rows.clone(),
        batch.target_rows.len(),
        out.device(),
    )?;
    let sel = out.index_select(&idx, 0)?;
    let (loss, mse) = target::loss(&sel, t, loss_cfg)?;
    tally.add_loss(
        f64::from(loss.to_scalar::<f32>()?),
        f64::from(mse.to_scalar::<f32>()?),
        batch.target_rows.len(),
    );
    Ok((Some(loss), rects))
}

/// Trains `model` in place. On return the model holds the best epoch's weights.
pub fn train(
    model: &ResNet,
    cfg: &TrainConfig,
    train_items: &[SceneItem],
    val_items: &[SceneItem],
    obs: &mut dyn Observer,
) -> Result<TrainSummary, TrainError> {
    train_with_last(model, cfg, train_items, val_items, obs, |_| Ok(()))
}

/// [`train`], calling `on_last` with the last epoch's model before the best weights are
/// restored (the stage saves `checkpoints/last` there).
pub fn train_with_last(
    model: &ResNet,
    cfg: &TrainConfig,
    train_items: &[SceneItem],
    val_items: &[SceneItem],
    obs: &mut dyn Observer,
    on_last: impl FnOnce(&ResNet) -> Result<(), TrainError>,
) -> Result<TrainSummary, TrainError> {
    if train_items.is_empty() {
        return Err(TrainError::Data("no training scenes".into()));
    }
    if cfg.epochs == 0 || cfg.batch_size == 0 {
        return Err(TrainError::Config(
            "epochs and batch_size must be at least 1".into(),
        ));
    }
    let rule = SuccessRule::default();
    let head_only = cfg.freeze_backbone;
    let vars: Vec<_> = model
        .trainable(head_only)
        .into_iter()
        .map(|(_, v)| v)
        .collect();
    let mut opt = Optim::new(vars, &cfg.optimizer)?;
    let mut plateau = cfg.plateau.map(Plateau::new);
    let mut early = EarlyStopping::new(cfg.early_stopping_patience.unwrap_or(usize::MAX));
    let mode = if head_only {
        Mode::TrainHead
    } else {
        Mode::Train
    };
    let steps_per_epoch = train_items.len().div_ceil(cfg.batch_size);
    let total = steps_per_epoch * cfg.epochs;
    let middle = (cfg.epochs - 1) / 2;
    let device: Device = model.device().clone();
    let mut best: Option<(usize, f64, BTreeMap<String, Tensor>)> = None;
    let mut step = 0usize;
    let mut summary = TrainSummary {
        epochs_run: 0,
        best_epoch: 0,
        best_accuracy: 0.0,
        stopped_early: false,
        final_lr: opt.learning_rate(),
        stopped_by: EpochControl::Continue,
    };
    obs.on_log(&format!(
        "training {} scenes (val {}), {} epochs × {steps_per_epoch} steps, batch {}, {}",
        train_items.len(),
        val_items.len(),
        cfg.epochs,
        cfg.batch_size,
        if head_only {
            "backbone frozen"
        } else {
            "whole network"
        }
    ));
    for epoch in 0..cfg.epochs {
        let t0 = Instant::now();
        let mut order: Vec<usize> = (0..train_items.len()).collect();
        order.shuffle(&mut ChaCha8Rng::seed_from_u64(
            cfg.loader.seed ^ (epoch as u64).wrapping_mul(0x9E37_79B9),
        ));
        let jobs: Vec<Vec<&SceneItem>> = order
            .chunks(cfg.batch_size)
            .map(|c| c.iter().map(|&i| &train_items[i]).collect())
            .collect();
        let mut tally = Tally::default();
        let loader = &cfg.loader;
        let lr = opt.learning_rate();
        data::prefetch(
            jobs,
            |job| data::load_batch(&job, loader, epoch as u64, true, &device),
            |batch| {
                let out = model.forward_cnhw(&batch.x, mode)?;
                let before = tally.loss_sum;
                if let (Some(loss), _) =
                    score_batch(&out, &batch, model, loader, &cfg.loss, &rule, &mut tally)?
                {
                    let grads = loss.backward()?;
                    opt.step(&grads)?;
                }
                step += 1;
                let n = batch.target_rows.len().max(1) as f64;
                obs.on_step(
                    epoch,
                    step,
                    total,
                    (tally.loss_sum - before) / n,
                    tally.accuracy().unwrap_or(0.0),
                    lr,
                );
                Ok::<(), TrainError>(())
            },
        )?;
        let secs = t0.elapsed().as_secs_f64();
        obs.on_epoch(epoch, "train", &tally, opt.learning_rate(), secs);
        let select_acc = if val_items.is_empty() {
            tally.accuracy().unwrap_or(0.0)
        } else {
            let t1 = Instant::now();
            let (vt, preds) = evaluate(model, val_items, loader, &cfg.loss, cfg.batch_size)?;
            obs.on_epoch(
                epoch,
                "val",
                &vt,
                opt.learning_rate(),
                t1.elapsed().as_secs_f64(),
            );
            if cfg.predictions && (epoch == 0 || epoch == middle) {
                let label = if epoch == 0 { "first" } else { "middle" };
                obs.on_predictions(epoch, label, "val", &preds)?;
                if epoch == 0 && middle == 0 {
                    obs.on_predictions(epoch, "middle", "val", &preds)?;
                }
            }
            vt.accuracy().unwrap_or(0.0)
        };
        if cfg.predictions && (epoch == 0 || epoch == middle) {
            let (_, preds) = evaluate(model, train_items, loader, &cfg.loss, cfg.batch_size)?;
            let label = if epoch == 0 { "first" } else { "middle" };
            obs.on_predictions(epoch, label, "train", &preds)?;
            if epoch == 0 && middle == 0 {
                obs.on_predictions(epoch, "middle", "train", &preds)?;
            }
        }
        if let (Some(p), Some(l)) = (plateau.as_mut(), tally.loss())
            && let Some(new_lr) = p.step(l, opt.learning_rate())
        {
            obs.on_log(&format!(
                "epoch {epoch}: learning rate {} → {new_lr}",
                opt.learning_rate()
            ));
            opt.set_learning_rate(new_lr);
        }
        let (_, stop) = early.step(select_acc);
        // The best checkpoint: highest accuracy, the later epoch on ties.
        if best.as_ref().is_none_or(|(_, acc, _)| select_acc >= *acc) {
            best = Some((epoch, select_acc, model.state_dict()?));
            obs.on_best(epoch, model)?;
        }
        summary.epochs_run = epoch + 1;
        let control = obs.on_epoch_end(epoch);
        if control == EpochControl::Prune {
            summary.stopped_by = control;
            obs.on_log(&format!("pruned after epoch {epoch}"));
            break;
        }
        if control == EpochControl::Stop {
            summary.stopped_by = control;
            obs.on_log(&format!("stopped by the observer after epoch {epoch}"));
        }
        let last = stop || control == EpochControl::Stop || epoch + 1 == cfg.epochs;
        if last {
            summary.stopped_early = stop && epoch + 1 < cfg.epochs;
            if summary.stopped_early {
                obs.on_log(&format!(
                    "early stop after epoch {epoch}: no better accuracy for {} epochs",
                    cfg.early_stopping_patience.unwrap_or(0)
                ));
            }
            if cfg.predictions {
                for (subset, items) in [("train", train_items), ("val", val_items)] {
                    if !items.is_empty() {
                        let (_, preds) = evaluate(model, items, loader, &cfg.loss, cfg.batch_size)?;
                        obs.on_predictions(epoch, "last", subset, &preds)?;
                    }
                }
            }
            break;
        }
    }
    summary.final_lr = opt.learning_rate();
    on_last(model)?;
    if let Some((epoch, acc, state)) = best {
        for (name, t) in &state {
            if let Some(v) = model.vars().get(name) {
                v.set(t)?;
            } else if name.ends_with(".num_batches_tracked") {
                let n = t.to_dtype(candle_core::DType::F64)?.to_scalar::<f64>()?;
                model.set_counter(name, n as i64);
            }
        }
        summary.best_epoch = epoch;
        summary.best_accuracy = acc;
        if cfg.predictions && summary.stopped_by != EpochControl::Prune {
            for (subset, items) in [("train", train_items), ("val", val_items)] {
                if !items.is_empty() {
                    let (_, preds) =
                        evaluate(model, items, &cfg.loader, &cfg.loss, cfg.batch_size)?;
                    obs.on_predictions(epoch, "best", subset, &preds)?;
                }
            }
        }
    }
    Ok(summary)
}
