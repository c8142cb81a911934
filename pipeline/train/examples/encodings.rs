//! `cargo run --release -p grasp-train --example encodings`: plain θ vs (sin 2θ, cos 2θ) on
//! synthetic bar scenes (small `ResNet`, 64 px, augmentation with full rotations), validation
//! accuracy and angle error per encoding.

use candle_core::Device;
use grasp_augment::AugmentConfig;
use grasp_train::data::LoaderConfig;
use grasp_train::model::{
    AngleEncoding, Arch, BlockKind, CustomArch, InputKind, ModelConfig, ResNet,
};
use grasp_train::optim::{OptimizerConfig, OptimizerKind};
use grasp_train::target::LossConfig;
use grasp_train::trainer::{self, Recorder, TrainConfig};

fn main() {
    let epochs: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(30);
    let size = 64;
    let all = grasp_train::synth::bar_scenes(160, size, 21);
    let (train, val) = all.split_at(128);
    for enc in [AngleEncoding::Plain, AngleEncoding::SinCos] {
        let model_cfg = ModelConfig {
            arch: Arch::Custom(CustomArch {
                block: BlockKind::Basic,
                layers: [1, 1, 1, 1],
                planes: 16,
            }),
            input: InputKind::Rgb,
            image_size: size,
            head_hidden: 128,
            dropout: 0.2,
            angle_encoding: enc,
            head: grasp_train::HeadKind::Regression,
        };
        let cfg = TrainConfig {
            optimizer: OptimizerConfig {
                kind: OptimizerKind::Adam,
                lr: 2e-3,
                ..OptimizerConfig::default()
            },
            batch_size: 16,
            epochs,
            plateau: None,
            early_stopping_patience: None,
            freeze_backbone: false,
            loss: LossConfig {
                encoding: enc,
                angle_weight: 1.0,
            },
            loader: LoaderConfig {
                image_size: size,
                input: InputKind::Rgb,
                encoding: enc,
                target: grasp_train::data::TargetChoice::Consensus,
                augment: Some(AugmentConfig {
                    zoom: [0.9, 1.1],
                    depth_holes: [0, 0],
                    ..AugmentConfig::default()
                }),
                seed: 5,
            },
            predictions: false,
        };
        let model = ResNet::new(&model_cfg, &Device::Cpu, 0).expect("model");
        let mut rec = Recorder::default();
        let t = std::time::Instant::now();
        let s = trainer::train(&model, &cfg, train, val, &mut rec).expect("train");
        let (v, _) = trainer::evaluate(&model, val, &cfg.loader, &cfg.loss, 16).expect("eval");
        println!(
            "{enc:?}: best epoch {} val accuracy {:.3} mean IoU {:.3} angle error {:.1}° ({:.0} s)",
            s.best_epoch,
            v.accuracy().unwrap_or(0.0),
            v.mean_iou().unwrap_or(0.0),
            v.mean_angle_err_deg().unwrap_or(0.0),
            t.elapsed().as_secs_f64()
        );
    }
}
