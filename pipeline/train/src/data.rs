//! Batches from `scenes` / `grasps` records: decoded and augmented on the fly by grasp-augment
//! (one sample per rayon task), assembled into the model's `(C, N, S, S)` input, with the
//! regression target drawn per image and epoch; and a one-batch-ahead prefetcher.
//!
//! Training samples go through [`grasp_augment::augment_decoded`] with `index = epoch` (the
//! function behind `augment_for_training`; epoch `k` reproduces copy `k` of an `augment`
//! stage with the same seed and config). Evaluation samples get the deterministic centre crop
//! of [`TransformParams::resize_only`]; its inverse maps predictions back to the scene's
//! original pixels.

use std::collections::BTreeMap;
use std::sync::mpsc;

use candle_core::{Device, Tensor};
use grasp_augment::{Affine2, AugmentConfig, Sample, TransformParams};
use grasp_geom::{GraspRect, SuccessRule};
use grasp_schema::{GraspRecord, SceneRecord};
use rand::Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::TrainError;
use crate::model::{AngleEncoding, InputKind};
use crate::target;

/// `ImageNet` channel means and standard deviations (torchvision's normalisation).
pub const RGB_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
pub const RGB_STD: [f32; 3] = [0.229, 0.224, 0.225];
/// Depth channel: metres minus the image's mean valid depth, divided by this, clipped to ±5;
/// invalid depth is 0.
pub const DEPTH_SCALE_M: f32 = 0.1;

/// One scene with all its grasp rows (successes and failures).
#[derive(Debug, Clone)]
pub struct SceneItem {
    pub scene: SceneRecord,
    pub grasps: Vec<GraspRecord>,
}

/// Groups grasp rows under their scenes (scenes without grasps get none).
pub fn join(scenes: Vec<SceneRecord>, grasps: Vec<GraspRecord>) -> Vec<SceneItem> {
    let mut by_scene: BTreeMap<String, Vec<GraspRecord>> = BTreeMap::new();
    for g in grasps {
        by_scene.entry(g.scene_id.clone()).or_default().push(g);
    }
    scenes
        .into_iter()
        .map(|scene| {
            let mut grasps = by_scene.remove(&scene.scene_id).unwrap_or_default();
            grasps.sort_by_key(|g| g.grasp_index);
            SceneItem { scene, grasps }
        })
        .collect()
}

/// How samples become model inputs.
#[derive(Debug, Clone)]
pub struct LoaderConfig {
    pub image_size: u32,
    pub input: InputKind,
    pub encoding: AngleEncoding,
    /// Which positive is an image's regression target.
    pub target: TargetChoice,
    /// Augmentation of training samples (`output_size` is forced to the image size); `None`
    /// trains on the centre crop.
    pub augment: Option<AugmentConfig>,
    pub seed: u64,
}

/// Which successful rectangle of an image is its regression target.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum TargetChoice {
    /// The consensus positive ([`consensus_target`]): the same every epoch.
    #[default]
    Consensus,
    /// A random positive per image and epoch (the reference's).
    Random,
}

/// The index of the positive that matches the most others under `rule` (IoU and angle, the
/// rectangle metric's test), ties to the one nearest the positives' mean centre, then the
/// lowest index. A regression target must be one grasp: the mean of several valid grasps (two
/// ends of a tube, two opposite faces) is often no grasp at all, and a target that changes
/// every epoch teaches that mean.
pub fn consensus_target(gts: &[GraspRect], rule: &SuccessRule) -> usize {
    if gts.len() <= 2 {
        return 0;
    }
    let n = gts.len() as f64;
    let (mx, my) = gts
        .iter()
        .fold((0.0, 0.0), |(x, y), g| (x + g.x_px / n, y + g.y_px / n));
    let mut best = (0usize, usize::MAX, f64::INFINITY);
    for (i, a) in gts.iter().enumerate() {
        let agree = gts
            .iter()
            .enumerate()
            .filter(|&(j, b)| j != i && rule.is_correct(a, std::slice::from_ref(b)))
            .count();
        let d = (a.x_px - mx).hypot(a.y_px - my);
        let better = best.1 == usize::MAX || agree > best.1 || (agree == best.1 && d < best.2);
        if better {
            best = (i, agree, d);
        }
    }
    best.0
}

/// A batch, ready for the model.
#[derive(Debug)]
pub struct Batch {
    /// `(C, N, S, S)`.
    pub x: Tensor,
    /// Encoded targets of the images that have one (`(M, K)`, M ≤ N), and their rows in the
    /// batch.
    pub targets: Option<Tensor>,
    pub target_rows: Vec<u32>,
    /// Successful ground truths of each image, in model-input pixels.
    pub gts: Vec<Vec<GraspRect>>,
    /// Every labelled rectangle of each image (successes and failures), in model-input
    /// pixels: the grasp map's targets.
    pub labelled: Vec<Vec<(GraspRect, bool)>>,
    pub scene_ids: Vec<String>,
    /// Model-input pixels → the scene's original pixels.
    pub to_original: Vec<Affine2>,
}

impl Batch {
    pub fn len(&self) -> usize {
        self.scene_ids.len()
    }

    pub fn is_empty(&self) -> bool {
        self.scene_ids.is_empty()
    }
}

struct Prepared {
    planes: Vec<f32>,
    target: Option<Vec<f32>>,
    gts: Vec<GraspRect>,
    labelled: Vec<(GraspRect, bool)>,
    to_original: Affine2,
}

/// Salt of the target-choice stream (independent of the augmentation stream).
const TARGET_SALT: u64 = 0x7A26_E7C4_0B1D_5EED;

/// The index of the successful rectangle used as the target of `scene_id` in `epoch`.
pub fn pick_target(seed: u64, scene_id: &str, epoch: u64, n: usize) -> usize {
    let mut rng = grasp_augment::sample_rng(seed ^ TARGET_SALT, scene_id, epoch);
    rng.random_range(0..n)
}

/// Planes `C × S × S` of a sample of side `S` (RGB normalised, then depth if `input` has it).
pub fn to_planes(sample: &Sample, input: InputKind) -> Vec<f32> {
    let (w, h) = sample.rgb.dimensions();
    let n = (w * h) as usize;
    let mut out = vec![0f32; input.channels() * n];
    for (i, px) in sample.rgb.pixels().enumerate() {
        for c in 0..3 {
            out[c * n + i] = (f32::from(px.0[c]) / 255.0 - RGB_MEAN[c]) / RGB_STD[c];
        }
    }
    if input == InputKind::Rgbd
        && let Some(d) = &sample.depth_m
    {
        let valid: Vec<f32> = d.iter().copied().filter(|v| *v > 0.0).collect();
        if !valid.is_empty() {
            let mean = valid.iter().map(|&v| f64::from(v)).sum::<f64>() / valid.len() as f64;
            for (o, &v) in out[3 * n..].iter_mut().zip(d) {
                *o = if v > 0.0 {
                    ((v - mean as f32) / DEPTH_SCALE_M).clamp(-5.0, 5.0)
                } else {
                    0.0
                };
            }
        }
    }
    out
}

fn prepare(
    item: &SceneItem,
    cfg: &LoaderConfig,
    epoch: u64,
    train: bool,
) -> Result<Prepared, TrainError> {
    let s = cfg.image_size;
    let sample = grasp_augment::decode_scene(&item.scene, &item.grasps)?;
    let id = &item.scene.scene_id;
    let (out, params) = if let (Some(aug), true) = (&cfg.augment, train) {
        let aug = AugmentConfig {
            output_size: [s, s],
            ..aug.clone()
        };
        let a = grasp_augment::augment_decoded(&sample, id, &aug, cfg.seed, epoch);
        (a.sample, a.params)
    } else {
        let p = TransformParams::resize_only(sample.size(), [s, s]);
        (grasp_augment::apply(&sample, &p).0, p)
    };
    let gts: Vec<GraspRect> = out
        .grasps
        .iter()
        .filter(|g| g.success)
        .map(|g| g.rect)
        .collect();
    let target = (!gts.is_empty()).then(|| {
        let k = match cfg.target {
            TargetChoice::Random => pick_target(cfg.seed, id, epoch, gts.len()),
            TargetChoice::Consensus => consensus_target(&gts, &SuccessRule::default()),
        };
        target::encode(&gts[k], f64::from(s), cfg.encoding)
    });
    let to_original = params
        .affine()
        .inverse()
        .ok_or_else(|| TrainError::Data(format!("scene {id}: singular transform")))?;
    let labelled = out.grasps.iter().map(|g| (g.rect, g.success)).collect();
    Ok(Prepared {
        planes: to_planes(&out, cfg.input),
        target,
        gts,
        labelled,
        to_original,
    })
}

/// Decodes, augments (when `train`) and assembles one batch. `epoch` selects the augmentation
/// and the target; evaluation passes a fixed epoch so that targets do not move.
pub fn load_batch(
    items: &[&SceneItem],
    cfg: &LoaderConfig,
    epoch: u64,
    train: bool,
    device: &Device,
) -> Result<Batch, TrainError> {
    let prepared: Vec<Prepared> = items
        .par_iter()
        .map(|it| prepare(it, cfg, epoch, train))
        .collect::<Result<_, _>>()?;
    let n = prepared.len();
    let c = cfg.input.channels();
    let ss = (cfg.image_size * cfg.image_size) as usize;
    let mut x = vec![0f32; c * n * ss];
    x.par_chunks_mut(ss).enumerate().for_each(|(i, dst)| {
        let (ch, b) = (i / n, i % n);
        dst.copy_from_slice(&prepared[b].planes[ch * ss..(ch + 1) * ss]);
    });
    let s = cfg.image_size as usize;
    let x = Tensor::from_vec(x, (c, n, s, s), device)?;
    let mut rows = Vec::new();
    let mut target_rows = Vec::new();
    for (i, p) in prepared.iter().enumerate() {
        if let Some(t) = &p.target {
            rows.push(t.clone());
            target_rows.push(i as u32);
        }
    }
    let targets = if rows.is_empty() {
        None
    } else {
        Some(target::target_tensor(&rows, device)?)
    };
    Ok(Batch {
        x,
        targets,
        target_rows,
        gts: prepared.iter().map(|p| p.gts.clone()).collect(),
        labelled: prepared.iter().map(|p| p.labelled.clone()).collect(),
        scene_ids: items.iter().map(|it| it.scene.scene_id.clone()).collect(),
        to_original: prepared.iter().map(|p| p.to_original).collect(),
    })
}

/// Runs `make` for each job on a background thread, one job ahead of `consume`, which runs on
/// the calling thread (so batch `i + 1` is decoded while step `i` runs). Stops at the first
/// error of either.
pub fn prefetch<J, T, E>(
    jobs: Vec<J>,
    make: impl Fn(J) -> Result<T, E> + Send + Sync,
    mut consume: impl FnMut(T) -> Result<(), E>,
) -> Result<(), E>
where
    J: Send,
    T: Send,
    E: Send,
{
    std::thread::scope(|scope| {
        let (tx, rx) = mpsc::sync_channel::<Result<T, E>>(1);
        let make = &make;
        scope.spawn(move || {
            for job in jobs {
                let r = make(job);
                let failed = r.is_err();
                if tx.send(r).is_err() || failed {
                    break;
                }
            }
        });
        for r in rx {
            consume(r?)?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prefetch_keeps_order_and_stops_on_error() {
        let mut seen = Vec::new();
        prefetch(
            (0..10).collect(),
            |i: i32| Ok::<_, String>(i * 2),
            |v| {
                seen.push(v);
                Ok(())
            },
        )
        .unwrap();
        assert_eq!(seen, (0..10).map(|i| i * 2).collect::<Vec<_>>());
        let r = prefetch(
            (0..10).collect(),
            |i: i32| {
                if i == 3 {
                    Err("three".to_owned())
                } else {
                    Ok(i)
                }
            },
            |_| Ok(()),
        );
        assert_eq!(r, Err("three".to_owned()));
    }

    #[test]
    fn consensus_is_the_grasp_most_others_agree_with() {
        let rule = SuccessRule::default();
        // Three grasps across one end of a tube, one across the other end: the consensus is
        // one of the three (each agrees with the other two; the tie goes to the one nearest
        // the mean centre of all four, x = 116.5: the third), never the lone one.
        let gts = [
            GraspRect::new(100.0, 50.0, 30.0, 10.0, 1.5),
            GraspRect::new(102.0, 50.0, 32.0, 10.0, 1.45),
            GraspRect::new(104.0, 50.0, 30.0, 10.0, 1.5),
            GraspRect::new(160.0, 50.0, 30.0, 10.0, 1.5),
        ];
        assert_eq!(consensus_target(&gts, &rule), 2);
        assert_eq!(consensus_target(&gts[..1], &rule), 0);
        // Every positive disagrees: the one nearest the mean centre.
        let apart = [
            GraspRect::new(0.0, 0.0, 10.0, 5.0, 0.0),
            GraspRect::new(50.0, 0.0, 10.0, 5.0, 0.0),
            GraspRect::new(200.0, 0.0, 10.0, 5.0, 0.0),
        ];
        assert_eq!(consensus_target(&apart, &rule), 1);
    }

    #[test]
    fn target_choice_is_seeded_and_varies_by_epoch() {
        let a: Vec<usize> = (0..20).map(|e| pick_target(1, "s", e, 5)).collect();
        let b: Vec<usize> = (0..20).map(|e| pick_target(1, "s", e, 5)).collect();
        assert_eq!(a, b);
        assert!(a.iter().any(|&k| k != a[0]), "{a:?}");
        assert!(a.iter().all(|&k| k < 5));
    }
}
