//! grasp-train: grasp-rectangle regression with Candle, as the reference study did it in
//! PyTorch.
//!
//! * [`model`]: ResNet-18/34/50 backbones whose parameter names and shapes are torchvision's
//!   (so `ImageNet` `.pth` / safetensors weights load directly, [`weights`]), RGB or RGB-D input,
//!   and the reference head (global average pool → fc 1024 → `ReLU` → dropout 0.2 → linear 5).
//! * [`target`]: the normalised regression target, the loss (angle scale factor; optional
//!   (sin 2θ, cos 2θ) encoding), decoding with clipping; [`metrics`]: IoU, angle error and
//!   accuracy against all ground truths (grasp-geom).
//! * [`optim`]: SGD (momentum, Nesterov), Adam, `AdamW` (candle-nn's), `RMSProp`,
//!   `ReduceLROnPlateau`, early stopping.
//! * [`data`]: batches from `scenes`/`grasps` records, decoded and augmented on the fly by
//!   grasp-augment in parallel (rayon), prefetched while the step runs.
//! * [`trainer`]: the epoch loop; [`stage`]: the `train` stage kind writing checkpoints,
//!   `metrics`, `predictions` and TensorBoard event files ([`tboard`]).
//! * [`predict`](predict::predict) for `grasp predict`; [`bench`] for `grasp bench train`.
//!
//! CPU by default. The `cuda` cargo feature passes through Candle's CUDA backend: the model
//! then runs on GPU 0 when one is present, with [`ops::Kernels::Reference`] (Candle's own ops)
//! instead of the CPU-only fused kernels. It is not tested here.

pub mod bench;
pub mod data;
pub mod grasp_map;
pub mod metrics;
pub mod model;
mod observer;
pub mod ops;
pub mod optim;
pub mod params;
pub mod predict;
pub mod predict_stage;
pub mod stage;
pub mod synth;
pub mod target;
pub mod tboard;
pub mod trainer;
pub mod weights;

use std::path::PathBuf;

pub use model::{
    AngleEncoding, Arch, BlockKind, CustomArch, HeadKind, InputKind, Mode, ModelConfig, ResNet,
};
pub use predict::{Predictor, predict};
pub use predict_stage::{PredictParams, PredictStage};
pub use stage::{EpochObserver, Train, TrainInputs, TrainParams, TrainRun, run_train};
pub use trainer::{EpochControl, TrainSummary};
pub use weights::{LoadReport, LoadScope, load_checkpoint, load_file, save_checkpoint};

/// Errors of training and inference.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    #[error("weights {path}: {message}")]
    Weights { path: PathBuf, message: String },
    #[error(
        "weights {path} do not fit the model: {} missing [{}], {} mismatched [{}], {} unexpected [{}]",
        missing.len(), missing.join(", "), mismatched.len(), mismatched.join(", "),
        unexpected.len(), unexpected.join(", ")
    )]
    WeightNames {
        path: PathBuf,
        missing: Vec<String>,
        mismatched: Vec<String>,
        unexpected: Vec<String>,
    },
    #[error("{op} {path}")]
    Io {
        op: &'static str,
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error(transparent)]
    Table(#[from] grasp_io::IoError),
    #[error(transparent)]
    Augment(#[from] grasp_augment::AugmentError),
    #[error("{0}")]
    Config(String),
    #[error("{0}")]
    Data(String),
}

impl TrainError {
    /// Maps an `std::io::Error` of `op` on `path`.
    pub fn io(
        op: &'static str,
        path: impl Into<PathBuf>,
    ) -> impl FnOnce(std::io::Error) -> TrainError {
        let path = path.into();
        move |source| TrainError::Io { op, path, source }
    }
}

/// The device training and inference use: GPU 0 with the `cuda` feature when present, else
/// the CPU.
pub fn default_device() -> candle_core::Device {
    #[cfg(feature = "cuda")]
    {
        candle_core::Device::cuda_if_available(0).unwrap_or(candle_core::Device::Cpu)
    }
    #[cfg(not(feature = "cuda"))]
    {
        candle_core::Device::Cpu
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The io error is the source, not part of the message: the chain holds it once.
    #[test]
    fn an_io_error_shows_its_cause_once() {
        let e = TrainError::Io {
            op: "reading",
            path: "/c/model.json".into(),
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "gone away"),
        };
        assert_eq!(e.to_string(), "reading /c/model.json");
        assert_eq!(
            grasp_schema::error::chain(&e).to_string(),
            "reading /c/model.json: gone away"
        );
    }
}
