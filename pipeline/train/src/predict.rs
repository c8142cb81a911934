//! On-board inference: one image in, one rectangle out (what `grasp predict` runs).

use std::path::{Path, PathBuf};

use candle_core::Tensor;
use grasp_augment::{Sample, TransformParams};
use grasp_geom::GraspRect;
use image::RgbImage;

use crate::TrainError;
use crate::data;
use crate::model::{Mode, ResNet};
use crate::weights;

/// A loaded checkpoint.
#[derive(Debug)]
pub struct Predictor {
    model: ResNet,
    dir: PathBuf,
}

/// The checkpoint folder of `path`: the folder itself when it holds `model.json`; the current
/// version's `checkpoints/best` when it is a workspace's stage folder (`stages/<stage>`, with
/// its `MANIFEST.json`); else `path/checkpoints/best` (a train stage's version folder).
pub fn checkpoint_dir(path: &Path) -> PathBuf {
    if path.join(weights::CONFIG_FILE).is_file() {
        return path.to_owned();
    }
    let manifest = std::fs::read_to_string(path.join(grasp_io::workspace::MANIFEST))
        .ok()
        .and_then(|t| serde_json::from_str::<grasp_io::workspace::Manifest>(&t).ok());
    match manifest {
        Some(m) => path.join(m.version).join("checkpoints").join("best"),
        None => path.join("checkpoints").join("best"),
    }
}

impl Predictor {
    /// Loads `model.json` + `model.safetensors` (see [`checkpoint_dir`]).
    pub fn load(path: &Path) -> Result<Predictor, TrainError> {
        let dir = checkpoint_dir(path);
        let model = weights::load_checkpoint(&dir, &crate::default_device())?;
        Ok(Predictor { model, dir })
    }

    pub fn model(&self) -> &ResNet {
        &self.model
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The top-1 rectangle for an image (and its depth, metres, row-major, 0 = invalid),
    /// in the image's own pixels. The image is centre-cropped to its shorter side and resized
    /// to the model's input, as in evaluation.
    pub fn predict(
        &self,
        rgb: &RgbImage,
        depth_m: Option<&[f32]>,
    ) -> Result<GraspRect, TrainError> {
        let cfg = self.model.config();
        let s = cfg.image_size;
        let sample = Sample {
            rgb: rgb.clone(),
            depth_m: depth_m.map(<[f32]>::to_vec),
            mask: None,
            grasps: Vec::new(),
        };
        sample.check()?;
        let params = TransformParams::resize_only(sample.size(), [s, s]);
        let (input, _) = grasp_augment::apply(&sample, &params);
        let planes = data::to_planes(&input, cfg.input);
        let c = cfg.input.channels();
        let x = Tensor::from_vec(planes, (c, 1, s as usize, s as usize), self.model.device())?;
        let out = self.model.forward_cnhw(&x, Mode::Eval)?;
        let r = crate::trainer::decode_outputs(&out, cfg.head, s, cfg.angle_encoding)?[0];
        let back = params
            .affine()
            .inverse()
            .ok_or_else(|| TrainError::Data("singular transform".into()))?;
        Ok(back.map_rect(&r))
    }
}

/// Loads the checkpoint at `checkpoint_dir` and predicts one image (see [`Predictor`]; keep
/// a `Predictor` to predict many).
pub fn predict(
    checkpoint_dir: &Path,
    rgb: &RgbImage,
    depth_m: Option<&[f32]>,
) -> Result<GraspRect, TrainError> {
    Predictor::load(checkpoint_dir)?.predict(rgb, depth_m)
}
