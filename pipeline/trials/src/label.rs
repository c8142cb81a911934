//! Monte-Carlo labelling: the reference's sampling of (w, pixel, θ) on a rendered scene, the
//! image ↔ world mapping of a grasp, and the `grasps` rows.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use grasp_schema::{GraspRecord, TrialDetails};
use grasp_sim::math::DVec3;
use grasp_sim::scene::SimScene;
use grasp_sim::{Camera, Frame};

use crate::gripper::GripperGeometry;
use crate::trial::{GraspCommand, Protocol, TrialOutcome, TrialWorld};

/// The `label_source` of every row this crate writes.
pub const LABEL_SOURCE: &str = "sim_trial";

/// How random grasps are drawn. Defaults are the reference's constants.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Sampling {
    /// Trials per scene (default 10, `ATTEMPTS_PER_SCENE`).
    #[serde(default = "d_trials")]
    pub trials_per_scene: u32,
    /// Opening range, m: w ~ U[min, max] (default [0.02, 0.085], `W_MIN`, `W_MAX`).
    #[serde(default = "d_w")]
    pub opening_m: [f64; 2],
    /// Pixel σ as a fraction of the object's bounding-box size (default 0.25,
    /// `PIXEL_SIGMA_FRAC`); draws are clipped to the box and floored.
    #[serde(default = "d_sigma")]
    pub pixel_sigma_frac: f64,
    /// Yaw range of the closing axis in the image, radians (default [−π/2, π/2)).
    #[serde(default = "d_theta")]
    pub theta_rad: [f64; 2],
}

fn d_trials() -> u32 {
    10
}
fn d_w() -> [f64; 2] {
    [0.02, 0.085]
}
fn d_sigma() -> f64 {
    0.25
}
fn d_theta() -> [f64; 2] {
    [-std::f64::consts::FRAC_PI_2, std::f64::consts::FRAC_PI_2]
}

impl Default for Sampling {
    fn default() -> Self {
        Sampling {
            trials_per_scene: d_trials(),
            opening_m: d_w(),
            pixel_sigma_frac: d_sigma(),
            theta_rad: d_theta(),
        }
    }
}

impl Sampling {
    pub fn validate(&self) -> Result<(), String> {
        if !(self.opening_m[0] >= 0.0 && self.opening_m[0] <= self.opening_m[1]) {
            return Err("sampling.opening_m must be [min, max] with 0 ≤ min ≤ max".into());
        }
        if !(self.pixel_sigma_frac >= 0.0 && self.theta_rad[0] <= self.theta_rad[1]) {
            return Err("sampling: pixel_sigma_frac ≥ 0 and theta_rad [min, max]".into());
        }
        Ok(())
    }
}

/// A grasp in image terms: pixel (integer pixel centres, the schema's frame), the opening
/// axis angle (counter-clockwise on screen from +x), the opening.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ImageGrasp {
    /// Column, pixels.
    pub x_px: f64,
    /// Row, pixels.
    pub y_px: f64,
    /// θ, radians, counter-clockwise on screen.
    pub theta_rad: f64,
    /// Opening, metres.
    pub opening_m: f64,
}

/// The object's bounding box in the mask, inclusive pixel bounds `(x0, y0, x1, y1)`.
pub fn mask_bbox(frame: &Frame, mask_id: u8) -> Option<(u32, u32, u32, u32)> {
    let w = frame.width as usize;
    let mut b: Option<(u32, u32, u32, u32)> = None;
    for (i, &m) in frame.mask.iter().enumerate() {
        if m == mask_id {
            let (x, y) = ((i % w) as u32, (i / w) as u32);
            b = Some(match b {
                None => (x, y, x, y),
                Some((x0, y0, x1, y1)) => (x0.min(x), y0.min(y), x1.max(x), y1.max(y)),
            });
        }
    }
    b
}

/// The generator of trial `trial` of scene `scene_id` under `seed`: independent of threads,
/// shards and order.
pub fn trial_seed(seed: u64, scene_id: &str, trial: u32) -> u64 {
    let mut h = blake3::Hasher::new();
    h.update(b"grasp-trials trial");
    h.update(&seed.to_le_bytes());
    h.update(scene_id.as_bytes());
    h.update(&trial.to_le_bytes());
    let b = h.finalize();
    u64::from_le_bytes(b.as_bytes()[..8].try_into().expect("8 bytes"))
}

/// Draws one grasp the reference's way (order: w, x, y, θ).
pub fn sample_grasp(s: &Sampling, bbox: (u32, u32, u32, u32), rng: &mut ChaCha8Rng) -> ImageGrasp {
    let (x0, y0, x1, y1) = bbox;
    let (x0, y0, x1, y1) = (f64::from(x0), f64::from(y0), f64::from(x1), f64::from(y1));
    let u = |rng: &mut ChaCha8Rng, r: [f64; 2]| {
        if r[1] > r[0] {
            rng.random_range(r[0]..r[1])
        } else {
            r[0]
        }
    };
    let w = u(rng, s.opening_m);
    let (cx, cy) = (f64::midpoint(x0, x1), f64::midpoint(y0, y1));
    let (bw, bh) = (x1 - x0 + 1.0, y1 - y0 + 1.0);
    let n = |rng: &mut ChaCha8Rng, m: f64, sd: f64| {
        if sd > 0.0 {
            Normal::new(m, sd).expect("σ > 0").sample(rng)
        } else {
            m
        }
    };
    let pu = n(rng, cx, s.pixel_sigma_frac * bw);
    let pv = n(rng, cy, s.pixel_sigma_frac * bh);
    let theta = u(rng, s.theta_rad);
    ImageGrasp {
        x_px: pu.clamp(x0, x1).floor(),
        y_px: pv.clamp(y0, y1).floor(),
        theta_rad: theta,
        opening_m: w,
    }
}

/// Why an image grasp has no world target.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TargetError {
    #[error("pixel ({x_px}, {y_px}) is outside the {width}×{height} image")]
    Outside {
        x_px: f64,
        y_px: f64,
        width: u32,
        height: u32,
    },
    #[error("pixel ({x_px}, {y_px}) has no depth")]
    NoDepth { x_px: f64, y_px: f64 },
}

/// The world grasp of an image grasp: the depth pixel's 3-D point, the opening axis turned
/// into a world yaw (for any camera pose: two nearby pixels along the axis are lifted to the
/// same depth), and the camera depth used to project lengths.
pub fn image_to_world(
    g: &ImageGrasp,
    camera: &Camera,
    depth_m: &[f32],
) -> Result<(GraspCommand, f64), TargetError> {
    let k = camera.intrinsics;
    let (u, v) = (g.x_px.round(), g.y_px.round());
    if !(u >= 0.0 && v >= 0.0 && u < f64::from(k.width_px) && v < f64::from(k.height_px)) {
        return Err(TargetError::Outside {
            x_px: g.x_px,
            y_px: g.y_px,
            width: k.width_px,
            height: k.height_px,
        });
    }
    let d = f64::from(depth_m[v as usize * k.width_px as usize + u as usize]);
    if !(d > 0.0 && d.is_finite()) {
        return Err(TargetError::NoDepth {
            x_px: g.x_px,
            y_px: g.y_px,
        });
    }
    let p = camera.pixel_to_world(g.x_px, g.y_px, d);
    let (c, s) = (g.theta_rad.cos(), g.theta_rad.sin());
    let q = camera.pixel_to_world(g.x_px + 10.0 * c, g.y_px - 10.0 * s, d);
    let dir: DVec3 = q - p;
    Ok((
        GraspCommand {
            x_m: p.x,
            y_m: p.y,
            yaw_rad: dir.y.atan2(dir.x),
            opening_m: g.opening_m,
        },
        d,
    ))
}

/// One labelled trial.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelledTrial {
    pub grasp: ImageGrasp,
    pub command: GraspCommand,
    /// Camera depth of the grasp pixel, m.
    pub depth_m: f64,
    pub outcome: TrialOutcome,
    pub seed: u64,
}

impl LabelledTrial {
    /// The `grasps` row: w = the opening when the close began, h = the pad size, both
    /// projected at the grasp pixel's depth.
    pub fn record(
        &self,
        scene_id: &str,
        grasp_index: u32,
        camera: &Camera,
        geometry: &GripperGeometry,
    ) -> GraspRecord {
        let s = camera.px_per_m(self.depth_m);
        GraspRecord {
            scene_id: scene_id.into(),
            grasp_index,
            x_px: self.grasp.x_px,
            y_px: self.grasp.y_px,
            width_px: self.outcome.opening_at_close_m * s,
            jaw_px: geometry.pad_depth_m * s,
            theta_rad: wrap_theta(self.grasp.theta_rad),
            success: self.outcome.success,
            label_source: LABEL_SOURCE.into(),
            score: None,
            trial: Some(TrialDetails {
                opening_m: self.outcome.opening_at_close_m,
                grasp_depth_m: self.depth_m,
                contact_left: self.outcome.contact_left,
                contact_right: self.outcome.contact_right,
                lifted_height_m: self.outcome.lifted_height_m,
                steps: self.outcome.steps,
                seed: self.seed,
            }),
        }
    }
}

/// θ wrapped to [−π/2, π/2).
pub fn wrap_theta(t: f64) -> f64 {
    let pi = std::f64::consts::PI;
    let mut x = (t + pi / 2.0).rem_euclid(pi) - pi / 2.0;
    if x >= pi / 2.0 {
        x -= pi;
    }
    x
}

/// Runs `grasps` (or, with `None`, `sampling.trials_per_scene` random ones) on `scene`.
/// Trials whose pixel has no depth are skipped (a random pixel inside the mask always has
/// depth). Every trial restores the same settled state.
pub fn label_scene(
    scene: &SimScene,
    trial_world: &TrialWorld,
    sampling: &Sampling,
    protocol: &Protocol,
    seed: u64,
    grasps: Option<&[ImageGrasp]>,
) -> Vec<LabelledTrial> {
    let mask_id = scene.world.objects[0].mask_id;
    let mut out = Vec::new();
    let n = grasps.map_or(sampling.trials_per_scene as usize, <[ImageGrasp]>::len);
    let bbox = mask_bbox(&scene.frame, mask_id);
    for t in 0..n {
        let tseed = trial_seed(seed, &scene.scene_id, t as u32);
        let g = if let Some(g) = grasps {
            g[t]
        } else {
            let Some(b) = bbox else { break };
            let mut rng = ChaCha8Rng::seed_from_u64(tseed);
            sample_grasp(sampling, b, &mut rng)
        };
        let Ok((command, depth_m)) = image_to_world(&g, &scene.camera, &scene.frame.depth_m) else {
            continue;
        };
        let outcome = trial_world.run(&command, protocol);
        out.push(LabelledTrial {
            grasp: g,
            command,
            depth_m,
            outcome,
            seed: tseed,
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn samples_stay_in_the_box(seed in 0u64..10_000, x0 in 0u32..600, y0 in 0u32..400, bw in 0u32..40, bh in 0u32..40) {
            let b = (x0, y0, x0 + bw, y0 + bh);
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let g = sample_grasp(&Sampling::default(), b, &mut rng);
            prop_assert!(g.x_px >= f64::from(b.0) && g.x_px <= f64::from(b.2));
            prop_assert!(g.y_px >= f64::from(b.1) && g.y_px <= f64::from(b.3));
            prop_assert!((0.02..0.085).contains(&g.opening_m));
            prop_assert!(g.theta_rad >= -std::f64::consts::FRAC_PI_2 && g.theta_rad < std::f64::consts::FRAC_PI_2);
        }

        #[test]
        fn wrap_is_in_range_and_keeps_the_axis(t in -20.0f64..20.0) {
            let w = wrap_theta(t);
            prop_assert!((-std::f64::consts::FRAC_PI_2..std::f64::consts::FRAC_PI_2).contains(&w));
            // Same axis: the difference is a multiple of π.
            let k = (t - w) / std::f64::consts::PI;
            prop_assert!((k - k.round()).abs() < 1e-9);
        }

        #[test]
        fn top_down_yaw_equals_theta(theta in -1.5f64..1.5, x in 100.0f64..500.0, y in 100.0f64..380.0) {
            // The reference camera: image +u = world +x, +v = world −y, so the world yaw of
            // an opening axis at θ (counter-clockwise on screen) is θ.
            let cam = Camera::looking_down(grasp_sim::Intrinsics::reference(), DVec3::ZERO, 0.4, 0.0, 0.0);
            let depth = vec![0.38f32; 640 * 480];
            let g = ImageGrasp { x_px: x.floor(), y_px: y.floor(), theta_rad: theta, opening_m: 0.05 };
            let (c, d) = image_to_world(&g, &cam, &depth).unwrap();
            prop_assert!((c.yaw_rad - theta).abs() < 1e-9);
            prop_assert!((d - 0.38).abs() < 1e-6);
        }
    }
}
