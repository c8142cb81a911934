//! grasp-augment: label-consistent augmentation of RGB-D grasp scenes.
//!
//! One sample is augmented by **one** composed 2-D similarity ([`Affine2`]: crop centre,
//! translation, mirror, rotation, zoom, crop-and-resize to the training resolution) applied
//! once to the RGB image (bilinear, box-filtered when shrinking), the depth and the mask
//! (nearest: depth never blends an object edge with the background, and invalid depth,
//! `0.0`, stays exactly `0.0`), and to every grasp rectangle ([`Affine2::map_rect`]: centre
//! mapped, θ rotated or mirrored in the schema's y-down, counter-clockwise-on-screen
//! convention and wrapped to `[−π/2, π/2)`, width and jaw scaled). Rectangles whose centre
//! (or, with [`DropRule::AnyCorner`], any corner) leaves the output image are dropped and
//! counted. Then photometric jitter (RGB only: brightness, contrast, saturation, hue) and
//! depth corruption (Gaussian noise on valid pixels, dropout holes).
//!
//! # Determinism
//!
//! All randomness comes from [`sample_rng`]`(seed, scene_id, index)`: a `ChaCha8` generator
//! keyed by a hash of the three, so a sample's result does not depend on thread count or
//! processing order. [`sample_params`] draws a [`TransformParams`] (serialisable: it is the
//! `scenes.augment_params` JSON of an augmented copy) and [`apply`] is a pure function of a
//! sample and its params: same seed, same bytes.
//!
//! # Two paths, one implementation
//!
//! * Offline: the [`Augment`] stage kind (`kind: augment`) writes `copies` augmented copies
//!   of every input scene as new `scenes` / `grasps` rows.
//! * On the fly: the training data loader calls [`augment_for_training`] (from records) or
//!   [`augment_decoded`] (from a cached decoded [`Sample`]) once per sample and epoch, with
//!   the epoch as the index. It runs exactly the functions the stage runs
//!   ([`decode_scene`], [`sample_rng`], [`sample_params`], [`apply`]); epoch `k` of the
//!   loader reproduces copy `k` of a stage with the same seed and config.
//!
//! [`contact_sheet`] draws samples and their rectangles in a grid for visual checks;
//! [`bench_augment`] measures single-thread throughput.

mod affine;
mod bench;
mod config;
mod params;
mod sample;
mod sheet;
mod stage;
mod warp;

use grasp_schema::{GraspRecord, SceneRecord};

pub use affine::Affine2;
pub use bench::{BenchReport, bench_augment, jacquard_like_scene};
pub use config::{AugmentConfig, CentreMode, DropRule};
pub use params::{
    DepthNoise, Hole, Photometric, TransformParams, image_centre, sample_params, sample_rng,
};
pub use sample::{
    Sample, SampleGrasp, augmented_scene_id, decode_scene, encode_png_gray, encode_png_rgb,
    encode_scene,
};
pub use sheet::{SheetColors, contact_sheet, draw_rect, draw_text};
pub use stage::{Augment, AugmentCounts, AugmentParams, augment_scenes};
pub use warp::{WarpOptions, apply, warp};

/// Errors of decoding, encoding and configuring augmentation.
#[derive(Debug, thiserror::Error)]
pub enum AugmentError {
    #[error("scene {scene_id}: {what}: {message}")]
    Decode {
        scene_id: String,
        what: &'static str,
        message: String,
    },
    #[error("{0}")]
    Size(String),
    #[error("augment config: {0}")]
    Config(String),
}

/// One augmented sample with the parameters that produced it.
#[derive(Debug, Clone, PartialEq)]
pub struct Augmented {
    pub sample: Sample,
    pub params: TransformParams,
    /// Rectangles dropped because they left the output image.
    pub dropped: usize,
}

/// Augments a decoded sample: `sample_params(cfg, sample, sample_rng(seed, scene_id,
/// index))`, then [`apply`]. This is what the `augment` stage does for copy `index`, and what
/// the training loader should call per epoch (`index` = epoch) when it keeps decoded samples.
pub fn augment_decoded(
    sample: &Sample,
    scene_id: &str,
    cfg: &AugmentConfig,
    seed: u64,
    index: u64,
) -> Augmented {
    let mut rng = sample_rng(seed, scene_id, index);
    let params = sample_params(cfg, sample, &mut rng);
    let (out, dropped) = apply(sample, &params);
    Augmented {
        sample: out,
        params,
        dropped,
    }
}

/// The on-the-fly path of the training data loader: decodes `scene` and its `grasps`
/// ([`decode_scene`]) and augments it for `epoch` ([`augment_decoded`] with
/// `index = epoch`). Same `seed`, `cfg`, scene and epoch → same sample, on any thread; epoch
/// `k` equals copy `k` of an `augment` stage run with the same seed and config.
pub fn augment_for_training(
    scene: &SceneRecord,
    grasps: &[GraspRecord],
    cfg: &AugmentConfig,
    seed: u64,
    epoch: u64,
) -> Result<Sample, AugmentError> {
    cfg.validate().map_err(AugmentError::Config)?;
    let sample = decode_scene(scene, grasps)?;
    Ok(augment_decoded(&sample, &scene.scene_id, cfg, seed, epoch).sample)
}
