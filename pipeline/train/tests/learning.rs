//! Learning: a small `ResNet` overfits 32 synthetic scenes; a frozen backbone stays frozen.

use candle_core::Device;
use grasp_train::data::LoaderConfig;
use grasp_train::model::{
    AngleEncoding, Arch, BlockKind, CustomArch, InputKind, ModelConfig, ResNet,
};
use grasp_train::optim::{OptimizerConfig, OptimizerKind};
use grasp_train::synth;
use grasp_train::target::LossConfig;
use grasp_train::trainer::{self, Recorder, TrainConfig};

const SIZE: u32 = 64;

fn small(encoding: AngleEncoding) -> ModelConfig {
    ModelConfig {
        arch: Arch::Custom(CustomArch {
            block: BlockKind::Basic,
            layers: [1, 1, 1, 1],
            planes: 16,
        }),
        input: InputKind::Rgb,
        image_size: SIZE,
        head_hidden: 128,
        dropout: 0.0,
        angle_encoding: encoding,
        head: grasp_train::HeadKind::Regression,
    }
}

fn config(epochs: usize, encoding: AngleEncoding, freeze: bool) -> TrainConfig {
    TrainConfig {
        optimizer: OptimizerConfig {
            kind: OptimizerKind::Adam,
            lr: 2e-3,
            ..OptimizerConfig::default()
        },
        batch_size: 16,
        epochs,
        plateau: None,
        early_stopping_patience: None,
        freeze_backbone: freeze,
        loss: LossConfig {
            encoding,
            angle_weight: 1.0,
        },
        loader: LoaderConfig {
            image_size: SIZE,
            input: InputKind::Rgb,
            encoding,
            target: grasp_train::data::TargetChoice::Consensus,
            augment: None,
            seed: 3,
        },
        predictions: false,
    }
}

/// 32 scenes, batch 16, 100 epochs = 200 Adam steps, seeded: training accuracy (evaluation
/// mode, rectangle metric against all ground truths) goes from chance (< 30 %) to > 90 %.
#[test]
fn overfits_32_synthetic_scenes() {
    let items = synth::bar_scenes(32, SIZE, 11);
    let enc = AngleEncoding::Plain;
    let cfg = config(100, enc, false);
    let model = ResNet::new(&small(enc), &Device::Cpu, 0).unwrap();
    let (before, _) = trainer::evaluate(&model, &items, &cfg.loader, &cfg.loss, 16).unwrap();
    let mut rec = Recorder::default();
    let summary = trainer::train(&model, &cfg, &items, &[], &mut rec).unwrap();
    let (after, _) = trainer::evaluate(&model, &items, &cfg.loader, &cfg.loss, 16).unwrap();
    let (b, a) = (before.accuracy().unwrap(), after.accuracy().unwrap());
    eprintln!(
        "accuracy {b:.3} → {a:.3}, IoU {:.3} → {:.3}, loss {:.4} → {:.4}, best epoch {}",
        before.mean_iou().unwrap(),
        after.mean_iou().unwrap(),
        rec.steps[0],
        rec.steps.last().unwrap(),
        summary.best_epoch
    );
    assert_eq!(rec.steps.len(), 200);
    assert!(b < 0.3, "untrained accuracy {b}");
    assert!(a > 0.9, "trained accuracy {a}");
}

/// Head-only training: every backbone tensor (weights, running statistics, counters) is
/// bit-identical afterwards; the head moved.
#[test]
fn frozen_backbone_does_not_change() {
    let items = synth::bar_scenes(8, SIZE, 5);
    let enc = AngleEncoding::SinCos;
    let model = ResNet::new(&small(enc), &Device::Cpu, 2).unwrap();
    let before = model.state_dict().unwrap();
    trainer::train(
        &model,
        &config(2, enc, true),
        &items,
        &[],
        &mut Recorder::default(),
    )
    .unwrap();
    let after = model.state_dict().unwrap();
    let mut head_moved = false;
    for (name, t) in &before {
        let diff = (t.to_dtype(candle_core::DType::F64).unwrap()
            - after[name].to_dtype(candle_core::DType::F64).unwrap())
        .unwrap()
        .abs()
        .unwrap()
        .sum_all()
        .unwrap()
        .to_scalar::<f64>()
        .unwrap();
        if name.starts_with("fc.") {
            head_moved |= diff > 0.0;
        } else {
            assert_eq!(diff, 0.0, "{name} changed");
        }
    }
    assert!(head_moved);
}

/// The grasp-map head on the same 32 scenes (their three successes and one failure each):
/// from chance to most images right, and its top-1 is one of the rated grasps (the quality
/// maximum), so it needs no consensus target.
#[test]
fn grasp_map_learns_32_synthetic_scenes() {
    let items = synth::bar_scenes(32, SIZE, 11);
    let enc = AngleEncoding::SinCos;
    let mut cfg = config(60, enc, false);
    cfg.optimizer.lr = 3e-3;
    let model_cfg = ModelConfig {
        head: grasp_train::HeadKind::GraspMap,
        head_hidden: 32,
        ..small(enc)
    };
    let model = ResNet::new(&model_cfg, &Device::Cpu, 0).unwrap();
    let (before, _) = trainer::evaluate(&model, &items, &cfg.loader, &cfg.loss, 16).unwrap();
    let mut rec = Recorder::default();
    trainer::train(&model, &cfg, &items, &[], &mut rec).unwrap();
    let (after, preds) = trainer::evaluate(&model, &items, &cfg.loader, &cfg.loss, 16).unwrap();
    let (b, a) = (before.accuracy().unwrap(), after.accuracy().unwrap());
    eprintln!(
        "grasp map: accuracy {b:.3} → {a:.3}, IoU {:.3} → {:.3}, loss {:.4} → {:.4}",
        before.mean_iou().unwrap(),
        after.mean_iou().unwrap(),
        rec.steps[0],
        rec.steps.last().unwrap(),
    );
    assert!(b < 0.3, "untrained accuracy {b}");
    assert!(a > 0.8, "trained accuracy {a}");
    assert!(rec.steps.last().unwrap() < &(rec.steps[0] * 0.5));
    assert_eq!(preds.len(), 32);
}
