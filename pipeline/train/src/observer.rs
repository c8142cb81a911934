//! What a `train` stage does as the trainer runs: log lines and the progress bar per step, the
//! `metrics` rows and TensorBoard events per epoch, the predictions of the chosen epochs and the
//! checkpoints, and the epoch hook a `search` stage prunes through.

use std::path::PathBuf;

use grasp_engine::StageContext;
use grasp_geom::GraspRect;
use grasp_io::TableWriter;
use grasp_schema::MetricRecord;
use indicatif::ProgressBar;

use crate::TrainError;
use crate::metrics::Tally;
use crate::model::ResNet;
use crate::tboard::EventWriter;
use crate::trainer::{EpochControl, Observer};
use crate::weights::{self};

use crate::stage::{EpochObserver, prediction_rows};

/// The train stage's observer of the trainer: the log and progress bar, metrics rows, the
/// predictions written at the chosen epochs, TensorBoard events, checkpoints.
pub(crate) struct StageObserver<'a, 'o> {
    pub(crate) ctx: &'a StageContext,
    pub(crate) log_prefix: String,
    pub(crate) epoch_observer: Option<&'o mut dyn EpochObserver>,
    pub(crate) run_id: String,
    pub(crate) phase: String,
    pub(crate) metrics: Vec<MetricRecord>,
    pub(crate) predictions: Option<TableWriter>,
    pub(crate) tb: Option<EventWriter>,
    pub(crate) bar: ProgressBar,
    pub(crate) ckpt_dir: PathBuf,
    pub(crate) batch_images: usize,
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
