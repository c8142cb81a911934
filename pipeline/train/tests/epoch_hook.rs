//! The end-of-epoch hook (`Observer::on_epoch_end`): `Stop` ends a run like early stopping,
//! `Prune` ends it without the last/best predictions; without an answer the run is unchanged.

use candle_core::Device;
use grasp_geom::GraspRect;
use grasp_train::TrainError;
use grasp_train::data::LoaderConfig;
use grasp_train::metrics::Tally;
use grasp_train::model::{
    AngleEncoding, Arch, BlockKind, CustomArch, InputKind, ModelConfig, ResNet,
};
use grasp_train::optim::OptimizerConfig;
use grasp_train::synth;
use grasp_train::target::LossConfig;
use grasp_train::trainer::{self, EpochControl, Observer, TrainConfig};

const SIZE: u32 = 32;

fn model() -> ResNet {
    let cfg = ModelConfig {
        arch: Arch::Custom(CustomArch {
            block: BlockKind::Basic,
            layers: [1, 1, 1, 1],
            planes: 4,
        }),
        input: InputKind::Rgb,
        image_size: SIZE,
        head_hidden: 16,
        dropout: 0.0,
        angle_encoding: AngleEncoding::Plain,
        head: grasp_train::HeadKind::Regression,
    };
    ResNet::new(&cfg, &Device::Cpu, 0).unwrap()
}

fn config() -> TrainConfig {
    TrainConfig {
        optimizer: OptimizerConfig::default(),
        batch_size: 4,
        epochs: 5,
        plateau: None,
        early_stopping_patience: None,
        freeze_backbone: false,
        loss: LossConfig {
            encoding: AngleEncoding::Plain,
            angle_weight: 1.0,
        },
        loader: LoaderConfig {
            image_size: SIZE,
            input: InputKind::Rgb,
            encoding: AngleEncoding::Plain,
            target: grasp_train::data::TargetChoice::Consensus,
            augment: None,
            seed: 1,
        },
        predictions: true,
    }
}

/// Answers `answer` at the end of epoch `at`, counting epochs and prediction sets.
struct Hook {
    at: usize,
    answer: EpochControl,
    epochs_seen: Vec<usize>,
    checkpoints: Vec<String>,
}

impl Observer for Hook {
    fn on_epoch(&mut self, epoch: usize, subset: &str, _: &Tally, _: f64, _: f64) {
        if subset == "val" {
            self.epochs_seen.push(epoch);
        }
    }
    fn on_predictions(
        &mut self,
        _: usize,
        checkpoint: &str,
        subset: &str,
        _: &[(String, GraspRect)],
    ) -> Result<(), TrainError> {
        if subset == "val" {
            self.checkpoints.push(checkpoint.to_owned());
        }
        Ok(())
    }
    fn on_epoch_end(&mut self, epoch: usize) -> EpochControl {
        if epoch == self.at {
            self.answer
        } else {
            EpochControl::Continue
        }
    }
}

fn run(at: usize, answer: EpochControl) -> (trainer::TrainSummary, Hook) {
    let items = synth::bar_scenes(8, 48, 2);
    let (train, val) = items.split_at(6);
    let mut hook = Hook {
        at,
        answer,
        epochs_seen: Vec::new(),
        checkpoints: Vec::new(),
    };
    let s = trainer::train(&model(), &config(), train, val, &mut hook).unwrap();
    (s, hook)
}

#[test]
fn stop_and_prune_end_the_run_after_that_epoch() {
    let (s, h) = run(99, EpochControl::Continue);
    assert_eq!((s.epochs_run, s.stopped_by), (5, EpochControl::Continue));
    assert_eq!(h.epochs_seen, vec![0, 1, 2, 3, 4]);

    let (s, h) = run(1, EpochControl::Stop);
    assert_eq!((s.epochs_run, s.stopped_by), (2, EpochControl::Stop));
    assert!(!s.stopped_early);
    assert_eq!(h.epochs_seen, vec![0, 1]);
    assert!(
        h.checkpoints.contains(&"last".to_owned()) && h.checkpoints.contains(&"best".to_owned())
    );

    let (s, h) = run(1, EpochControl::Prune);
    assert_eq!((s.epochs_run, s.stopped_by), (2, EpochControl::Prune));
    assert_eq!(h.epochs_seen, vec![0, 1]);
    assert!(
        !h.checkpoints.iter().any(|c| c == "last" || c == "best"),
        "{:?}",
        h.checkpoints
    );
}
