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
    /// Which sampler draws the grasps: `reference` (default: w, pixel and θ at random, the
    /// reference's), `antipodal` (proposals across the object's local width, see
    /// [`antipodal_grasp`]) or `mixed` (even trials antipodal, odd trials reference).
    #[serde(default)]
    pub sampler: SamplerKind,
    /// Antipodal proposals: clearance added to the object's extent along the opening axis,
    /// m, drawn uniformly from [min, max] (default [0.01, 0.025]); the opening is then
    /// clipped to `opening_m`.
    #[serde(default = "d_margin")]
    pub antipodal_margin_m: [f64; 2],
    /// Antipodal proposals: σ of the yaw jitter around the local width axis, radians
    /// (default 0.15, about 9°).
    #[serde(default = "d_yaw_sigma")]
    pub antipodal_yaw_sigma_rad: f64,
}

/// The grasp sampler of a `label` stage.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum SamplerKind {
    /// The reference's: w ~ U, pixel ~ N(box centre, σ·box) clipped to the box, θ ~ U.
    #[default]
    Reference,
    /// Antipodal proposals from the mask: a random object pixel, the opening axis across the
    /// object's local principal axis, centred on the chord, opening = extent + clearance.
    Antipodal,
    /// Even trials antipodal, odd trials reference.
    Mixed,
}

impl SamplerKind {
    /// The sampler that draws trial `t`.
    pub fn for_trial(self, t: usize) -> DrawnBy {
        match self {
            SamplerKind::Antipodal => DrawnBy::Antipodal,
            SamplerKind::Mixed if t.is_multiple_of(2) => DrawnBy::Antipodal,
            SamplerKind::Reference | SamplerKind::Mixed => DrawnBy::Reference,
        }
    }
}

/// Who drew one grasp: the `trial.sampler` column.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DrawnBy {
    Reference,
    Antipodal,
    Manual,
}

impl DrawnBy {
    pub fn as_str(self) -> &'static str {
        match self {
            DrawnBy::Reference => "reference",
            DrawnBy::Antipodal => "antipodal",
            DrawnBy::Manual => "manual",
        }
    }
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
fn d_margin() -> [f64; 2] {
    [0.01, 0.025]
}
fn d_yaw_sigma() -> f64 {
    0.15
}

impl Default for Sampling {
    fn default() -> Self {
        Sampling {
            trials_per_scene: d_trials(),
            opening_m: d_w(),
            pixel_sigma_frac: d_sigma(),
            theta_rad: d_theta(),
            sampler: SamplerKind::default(),
            antipodal_margin_m: d_margin(),
            antipodal_yaw_sigma_rad: d_yaw_sigma(),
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
        let m = self.antipodal_margin_m;
        if !(m[0] >= 0.0 && m[0] <= m[1] && m[1].is_finite()) {
            return Err("sampling.antipodal_margin_m must be [min, max] with 0 ≤ min ≤ max".into());
        }
        if !(self.antipodal_yaw_sigma_rad >= 0.0 && self.antipodal_yaw_sigma_rad.is_finite()) {
            return Err("sampling.antipodal_yaw_sigma_rad must be ≥ 0".into());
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

/// The pixels of one object in a frame's mask, for antipodal proposals.
#[derive(Debug, Clone)]
pub struct ObjectPixels {
    /// `(x, y)` of every pixel whose mask is the object's.
    pub pixels: Vec<(u32, u32)>,
    width: u32,
    height: u32,
    mask_id: u8,
}

impl ObjectPixels {
    /// `None` when the object is not visible.
    pub fn new(frame: &Frame, mask_id: u8) -> Option<ObjectPixels> {
        let w = frame.width as usize;
        let pixels: Vec<(u32, u32)> = frame
            .mask
            .iter()
            .enumerate()
            .filter(|&(_, &m)| m == mask_id)
            .map(|(i, _)| ((i % w) as u32, (i / w) as u32))
            .collect();
        (!pixels.is_empty()).then_some(ObjectPixels {
            pixels,
            width: frame.width,
            height: frame.height,
            mask_id,
        })
    }

    fn inside(&self, frame: &Frame, x: f64, y: f64) -> bool {
        let (u, v) = (x.floor(), y.floor());
        u >= 0.0
            && v >= 0.0
            && u < f64::from(self.width)
            && v < f64::from(self.height)
            && frame.mask[v as usize * self.width as usize + u as usize] == self.mask_id
    }
}

/// Principal axis of the object pixels within `radius_px` of `(px, py)`: the angle of the
/// major axis counter-clockwise on screen from image +x, and the ratio of the larger to the
/// smaller eigenvalue of their covariance (≈ 1 on round patches).
fn local_axis(obj: &ObjectPixels, px: f64, py: f64, radius_px: f64) -> (f64, f64) {
    let r2 = radius_px * radius_px;
    let (mut n, mut sx, mut sy, mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for &(x, y) in &obj.pixels {
        let (dx, dy) = (f64::from(x) - px, f64::from(y) - py);
        if dx * dx + dy * dy <= r2 {
            n += 1.0;
            sx += dx;
            sy += dy;
            sxx += dx * dx;
            syy += dy * dy;
            sxy += dx * dy;
        }
    }
    if n < 3.0 {
        return (0.0, 1.0);
    }
    let (mx, my) = (sx / n, sy / n);
    let (cxx, cyy, cxy) = (sxx / n - mx * mx, syy / n - my * my, sxy / n - mx * my);
    // Image rows grow downwards: an angle φ in pixel coordinates is −φ on screen.
    let phi_px = 0.5 * (2.0 * cxy).atan2(cxx - cyy);
    let tr = cxx + cyy;
    let disc = ((cxx - cyy).powi(2) + 4.0 * cxy * cxy).sqrt();
    let (l1, l2) = (0.5 * (tr + disc), 0.5 * (tr - disc));
    (-phi_px, l1 / l2.max(1e-9))
}

/// An antipodal proposal (draw order: pixel, yaw jitter, clearance): a uniformly drawn object
/// pixel; the opening axis across the local principal axis of the object around it (any axis
/// where the patch is round), jittered by `antipodal_yaw_sigma_rad`; the grasp centred on the
/// chord of the mask along that axis; the opening the chord's length in metres at that
/// pixel's depth plus a clearance, clipped to `opening_m`. An object wider than the gripper
/// opens still gets proposals: they fail in the trial, which is the right label.
pub fn antipodal_grasp(
    s: &Sampling,
    frame: &Frame,
    obj: &ObjectPixels,
    camera: &Camera,
    rng: &mut ChaCha8Rng,
) -> ImageGrasp {
    let (x, y) = obj.pixels[rng.random_range(0..obj.pixels.len())];
    let (px, py) = (f64::from(x) + 0.5, f64::from(y) + 0.5);
    // The neighbourhood: a disc about the gripper's largest opening at this depth (what the
    // fingers can span), at least 4 px.
    let d = f64::from(frame.depth_m[y as usize * frame.width as usize + x as usize]);
    let px_per_m = if d > 0.0 && d.is_finite() {
        camera.px_per_m(d)
    } else {
        camera.px_per_m(0.4)
    };
    let radius = (0.5 * s.opening_m[1] * px_per_m).max(4.0);
    let (major, ratio) = local_axis(obj, px, py, radius);
    let jitter = if s.antipodal_yaw_sigma_rad > 0.0 {
        Normal::new(0.0, s.antipodal_yaw_sigma_rad)
            .expect("σ > 0")
            .sample(rng)
    } else {
        0.0
    };
    let theta = if ratio < 1.3 {
        rng.random_range(-std::f64::consts::FRAC_PI_2..std::f64::consts::FRAC_PI_2)
    } else {
        major + std::f64::consts::FRAC_PI_2 + jitter
    };
    let margin = if s.antipodal_margin_m[1] > s.antipodal_margin_m[0] {
        rng.random_range(s.antipodal_margin_m[0]..s.antipodal_margin_m[1])
    } else {
        s.antipodal_margin_m[0]
    };
    // The chord through the pixel along the opening axis (on screen: +x right, +y up).
    let (dx, dy) = (theta.cos(), -theta.sin());
    let step = 0.5;
    let limit = 4.0 * radius + 8.0;
    let reach = |sign: f64| {
        let mut t = 0.0;
        while t < limit
            && obj.inside(
                frame,
                px + sign * (t + step) * dx,
                py + sign * (t + step) * dy,
            )
        {
            t += step;
        }
        t
    };
    let (tp, tm) = (reach(1.0), reach(-1.0));
    let shift = 0.5 * (tp - tm);
    let (cx, cy) = (px + shift * dx, py + shift * dy);
    let (cx, cy) = if obj.inside(frame, cx, cy) {
        (cx, cy)
    } else {
        (px, py)
    };
    let extent_m = (tp + tm + 1.0) / px_per_m;
    let opening = (extent_m + margin).clamp(s.opening_m[0], s.opening_m[1]);
    ImageGrasp {
        x_px: cx.floor(),
        y_px: cy.floor(),
        theta_rad: wrap_theta(theta),
        opening_m: opening,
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
    /// Who drew the grasp.
    pub sampler: DrawnBy,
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
                sampler: self.sampler.as_str().into(),
                simulated_to: self.outcome.simulated_to.as_str().into(),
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
    let pixels = ObjectPixels::new(&scene.frame, mask_id);
    for t in 0..n {
        let tseed = trial_seed(seed, &scene.scene_id, t as u32);
        let (g, sampler) = if let Some(g) = grasps {
            (g[t], DrawnBy::Manual)
        } else {
            let (Some(b), Some(obj)) = (bbox, pixels.as_ref()) else {
                break;
            };
            let mut rng = ChaCha8Rng::seed_from_u64(tseed);
            match sampling.sampler.for_trial(t) {
                DrawnBy::Antipodal => (
                    antipodal_grasp(sampling, &scene.frame, obj, &scene.camera, &mut rng),
                    DrawnBy::Antipodal,
                ),
                _ => (sample_grasp(sampling, b, &mut rng), DrawnBy::Reference),
            }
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
            sampler,
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A 640×480 frame at 0.38 m depth whose object is a bar of `len_px × wid_px` centred at
    /// (320, 240), its long axis at `axis_rad` counter-clockwise on screen.
    fn bar_frame(axis_rad: f64, len_px: f64, wid_px: f64) -> Frame {
        let (w, h) = (640u32, 480u32);
        let mut mask = vec![0u8; (w * h) as usize];
        let (c, s) = (axis_rad.cos(), -axis_rad.sin());
        for y in 0..h {
            for x in 0..w {
                let (dx, dy) = (f64::from(x) + 0.5 - 320.0, f64::from(y) + 0.5 - 240.0);
                let along = dx * c + dy * s;
                let across = -dx * s + dy * c;
                if along.abs() <= len_px / 2.0 && across.abs() <= wid_px / 2.0 {
                    mask[(y * w + x) as usize] = 3;
                }
            }
        }
        Frame {
            width: w,
            height: h,
            rgb: vec![0; (w * h * 3) as usize],
            depth_m: vec![0.38; (w * h) as usize],
            mask,
        }
    }

    proptest! {
        #[test]
        fn antipodal_proposals_cross_the_bar(seed in 0u64..10_000, axis in -1.5f64..1.5, wid in 12.0f64..40.0) {
            let cam = Camera::looking_down(grasp_sim::Intrinsics::reference(), DVec3::ZERO, 0.4, 0.0, 0.0);
            let frame = bar_frame(axis, 200.0, wid);
            let obj = ObjectPixels::new(&frame, 3).unwrap();
            let s = Sampling { antipodal_yaw_sigma_rad: 0.0, ..Sampling::default() };
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let g = antipodal_grasp(&s, &frame, &obj, &cam, &mut rng);
            // Centre on the object.
            let i = g.y_px as usize * 640 + g.x_px as usize;
            prop_assert_eq!(frame.mask[i], 3);
            // Where the neighbourhood disc lies wholly inside the bar's length: the opening
            // axis across the bar, the opening at least its width plus the clearance. (Near the
            // ends the disc holds the end, whose patch can be round: any axis, any chord.)
            let radius = 0.5 * 0.085 * cam.px_per_m(0.38);
            let (dx, dy) = (g.x_px + 0.5 - 320.0, g.y_px + 0.5 - 240.0);
            let along = dx * axis.cos() - dy * axis.sin();
            let wid_m = wid / cam.px_per_m(0.38);
            if along.abs() < 100.0 - radius - 2.0 {
                let across = axis + std::f64::consts::FRAC_PI_2;
                let d = (g.theta_rad - across).rem_euclid(std::f64::consts::PI);
                let err = d.min(std::f64::consts::PI - d);
                // The bar is rasterised: its pixels' axis is the true one within a few degrees.
                prop_assert!(err < 0.05, "θ {} vs {}", g.theta_rad, across);
                prop_assert!(g.opening_m >= (wid_m + 0.009).min(0.085) - 1e-9, "{} vs {}", g.opening_m, wid_m);
            }
            prop_assert!(g.opening_m <= (wid_m + 0.026 + 4.0 / cam.px_per_m(0.38)).max(0.02) + 1e-9);
            prop_assert!((0.02..=0.085).contains(&g.opening_m));
        }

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
