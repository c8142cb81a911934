//! Scene creation as in the reference: ground, optional rocks, an object dropped from a random
//! pose above the view centre, stepped until it settles, then one RGB-D + mask render (the camera
//! aimed at the view centre, as the reference has it, or at where the object came to rest).
//!
//! Every random draw of scene `index` comes from its own generator seeded by
//! `(seed, index, attempt)`, so a scene is the same whichever thread, shard or order makes it.

use std::cell::RefCell;
use std::sync::Arc;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use grasp_schema::{Image, SceneRecord, SimEnv};

use crate::camera::{Camera, Intrinsics};
use crate::math::{DVec3, Quat, Vec2, Vec3};
use crate::objects::{ObjectModel, ViewFit};
use crate::raster::{Frame, Haze, Lighting, Renderer};
use crate::stage::TubeSet;
use crate::terrain::{GroundSpec, RockSpec, TerrainSource, make_rocks};
use crate::world::{
    PhysicsSpec, SettleError, SettleReport, SettleSpec, SimWorld, Snapshot, StaticScene,
};

/// The camera's intrinsics.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum IntrinsicsSpec {
    /// `RealSense` D435 colour, 640×480, fx = fy = 615 px.
    D435,
    /// The reference system's camera: 640×480, 60° vertical FOV.
    Reference,
    /// Any pinhole camera.
    Custom(Intrinsics),
}

impl IntrinsicsSpec {
    pub fn intrinsics(&self) -> Intrinsics {
        match self {
            IntrinsicsSpec::D435 => Intrinsics::d435_color(),
            IntrinsicsSpec::Reference => Intrinsics::reference(),
            IntrinsicsSpec::Custom(k) => *k,
        }
    }
}

/// What the camera aims at.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Aim {
    /// The view centre (world origin), where the object is dropped (the reference's camera).
    Centre,
    /// The settled object's centre.
    Object,
}

/// The camera.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CameraSpec {
    /// `d435` (default), `reference`, or `{custom: {width_px, height_px, fx, fy, cx, cy}}`.
    #[serde(default = "default_intrinsics")]
    pub intrinsics: IntrinsicsSpec,
    /// Distance from the aim point, metres (default 0.4, the reference's).
    #[serde(default = "default_height")]
    pub height_m: f64,
    /// Tilt from straight down, degrees, drawn uniformly from [min, max] (default [0, 0]).
    #[serde(default)]
    pub tilt_deg: [f64; 2],
    /// Azimuth of the tilt about world z, degrees, [min, max] (default [0, 0]).
    #[serde(default)]
    pub azimuth_deg: [f64; 2],
    /// `centre` (default) or `object`.
    #[serde(default = "default_aim")]
    pub aim: Aim,
    /// With `aim: object`, the aim point moves off the object's centre by a uniform draw in a
    /// disc of this radius, metres (default 0: the object at the image centre), cut so that
    /// the object's bounding sphere stays inside the view: the object lands anywhere in the
    /// middle of the image, as a camera pointed roughly at it sees it.
    #[serde(default)]
    pub aim_offset_m: f64,
}

fn default_intrinsics() -> IntrinsicsSpec {
    IntrinsicsSpec::D435
}
fn default_height() -> f64 {
    0.4
}
fn default_aim() -> Aim {
    Aim::Centre
}

impl Default for CameraSpec {
    fn default() -> Self {
        CameraSpec {
            intrinsics: default_intrinsics(),
            height_m: default_height(),
            tilt_deg: [0.0, 0.0],
            azimuth_deg: [0.0, 0.0],
            aim: default_aim(),
            aim_offset_m: 0.0,
        }
    }
}

/// The light.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct LightingSpec {
    /// Sun azimuth range, degrees counter-clockwise from world +x (default [0, 360]).
    #[serde(default = "default_sun_azimuth")]
    pub sun_azimuth_deg: [f64; 2],
    /// Sun elevation range, degrees (default [12, 35]: a low sun, long shadows).
    #[serde(default = "default_sun_elevation")]
    pub sun_elevation_deg: [f64; 2],
    /// Scale of the sky's ambient light (default 1).
    #[serde(default = "one")]
    pub ambient_scale: f64,
    /// Dust haze extinction, 1/m (default 0: none). Visible from about 0.3.
    #[serde(default)]
    pub haze_per_m: f64,
    /// Shadow-map size, texels a side (default 1024; 0 = no shadows).
    #[serde(default = "default_shadow_px")]
    pub shadow_map_px: u32,
}

fn default_sun_azimuth() -> [f64; 2] {
    [0.0, 360.0]
}
fn default_sun_elevation() -> [f64; 2] {
    [12.0, 35.0]
}
fn one() -> f64 {
    1.0
}
fn default_shadow_px() -> u32 {
    1024
}

impl Default for LightingSpec {
    fn default() -> Self {
        LightingSpec {
            sun_azimuth_deg: default_sun_azimuth(),
            sun_elevation_deg: default_sun_elevation(),
            ambient_scale: 1.0,
            haze_per_m: 0.0,
            shadow_map_px: default_shadow_px(),
        }
    }
}

/// Where the object is dropped from (the reference's draws).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct DropSpec {
    /// x and y uniform in ±this around the view centre, metres (default 0.03).
    #[serde(default = "default_xy")]
    pub xy_half_range_m: f64,
    /// Height of the centre above the ground, uniform in [min, max], metres (default
    /// [0.10, 0.20]); raised where needed so the object starts clear of the ground.
    #[serde(default = "default_z")]
    pub z_range_m: [f64; 2],
}

fn default_xy() -> f64 {
    0.03
}
fn default_z() -> [f64; 2] {
    [0.10, 0.20]
}

impl Default for DropSpec {
    fn default() -> Self {
        DropSpec {
            xy_half_range_m: default_xy(),
            z_range_m: default_z(),
        }
    }
}

/// Optional depth noise.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct DepthNoiseSpec {
    /// Gaussian noise σ at 1 m, metres; σ grows with depth² (default 0.001).
    #[serde(default = "default_sigma")]
    pub sigma_at_1m_m: f64,
    /// Probability that a pixel next to a depth jump becomes a hole (default 0.5).
    #[serde(default = "default_edge_prob")]
    pub edge_hole_prob: f64,
    /// Jump between neighbours that counts as an edge, metres (default 0.01).
    #[serde(default = "default_edge_jump")]
    pub edge_jump_m: f64,
    /// Probability of a hole anywhere (default 0.002).
    #[serde(default = "default_dropout")]
    pub dropout: f64,
}

fn default_sigma() -> f64 {
    0.001
}
fn default_edge_prob() -> f64 {
    0.5
}
fn default_edge_jump() -> f64 {
    0.01
}
fn default_dropout() -> f64 {
    0.002
}

impl Default for DepthNoiseSpec {
    fn default() -> Self {
        DepthNoiseSpec {
            sigma_at_1m_m: default_sigma(),
            edge_hole_prob: default_edge_prob(),
            edge_jump_m: default_edge_jump(),
            dropout: default_dropout(),
        }
    }
}

/// Everything that defines the scenes of a `simulate` stage: its params (`kind: simulate`),
/// and what `label` and `execute` regenerate its scenes from (the stage's scene recipe holds
/// it). Scene `i` is drawn from the spec, its object, `seed` and `i` alone.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SceneSpec {
    /// Scenes to make (default 10).
    #[serde(default = "default_scenes")]
    pub scenes: u64,
    /// Seed: scene i draws from (seed, i) alone (default 0).
    #[serde(default)]
    pub seed: u64,
    /// The tube used when no input has an `objects` table (default: the reference tube).
    #[serde(default)]
    pub tube: TubeSet,
    #[serde(default)]
    pub physics: PhysicsSpec,
    #[serde(default)]
    pub ground: GroundSpec,
    /// Rocks; `null` for none (default: 8 small rocks).
    #[serde(default = "default_rocks")]
    pub rocks: Option<RockSpec>,
    #[serde(default)]
    pub drop: DropSpec,
    #[serde(default)]
    pub settle: SettleSpec,
    #[serde(default)]
    pub camera: CameraSpec,
    #[serde(default)]
    pub lighting: LightingSpec,
    /// Depth noise; `null` (default) for perfect camera-z depth.
    #[serde(default)]
    pub depth_noise: Option<DepthNoiseSpec>,
    /// Fresh draws of a scene that did not settle or left the view, before it counts as
    /// failed (default 3).
    #[serde(default = "default_attempts")]
    pub max_attempts: u32,
    /// Worker threads (default 0: all cores); no scene depends on it.
    #[serde(default)]
    pub threads: usize,
}

impl Default for SceneSpec {
    fn default() -> Self {
        SceneSpec {
            scenes: default_scenes(),
            seed: 0,
            tube: TubeSet::default(),
            physics: PhysicsSpec::default(),
            ground: GroundSpec::default(),
            rocks: default_rocks(),
            drop: DropSpec::default(),
            settle: SettleSpec::default(),
            camera: CameraSpec::default(),
            lighting: LightingSpec::default(),
            depth_noise: None,
            max_attempts: default_attempts(),
            threads: 0,
        }
    }
}

fn default_scenes() -> u64 {
    10
}

#[allow(clippy::unnecessary_wraps)] // A serde default for an optional field.
fn default_rocks() -> Option<RockSpec> {
    Some(RockSpec::default())
}
fn default_attempts() -> u32 {
    3
}

impl SceneSpec {
    /// The JSON of the fields that define a scene's content, which its id hashes: every field
    /// but how many scenes, the seed and the index (hashed apart), the default tube (its
    /// object's id is) and the threads.
    fn defining_json(&self) -> String {
        #[derive(Serialize)]
        struct Defining<'a> {
            physics: &'a PhysicsSpec,
            ground: &'a GroundSpec,
            rocks: &'a Option<RockSpec>,
            drop: &'a DropSpec,
            settle: &'a SettleSpec,
            camera: &'a CameraSpec,
            lighting: &'a LightingSpec,
            depth_noise: &'a Option<DepthNoiseSpec>,
            max_attempts: u32,
        }
        serde_json::to_string(&Defining {
            physics: &self.physics,
            ground: &self.ground,
            rocks: &self.rocks,
            drop: &self.drop,
            settle: &self.settle,
            camera: &self.camera,
            lighting: &self.lighting,
            depth_noise: &self.depth_noise,
            max_attempts: self.max_attempts,
        })
        .expect("spec serialises")
    }

    /// The reference protocol: flat plain plane, no rocks, the reference camera, a fixed
    /// 480-step settle, no shadows.
    pub fn reference() -> SceneSpec {
        SceneSpec {
            ground: GroundSpec::Plane,
            rocks: None,
            settle: SettleSpec::fixed(480),
            camera: CameraSpec {
                intrinsics: IntrinsicsSpec::Reference,
                ..CameraSpec::default()
            },
            max_attempts: 1,
            ..SceneSpec::default()
        }
    }

    /// Checks every range.
    pub fn validate(&self) -> Result<(), String> {
        self.physics.validate()?;
        self.ground.validate()?;
        if let Some(r) = &self.rocks {
            r.validate()?;
        }
        self.settle.validate()?;
        self.camera.intrinsics.intrinsics().validate()?;
        let c = &self.camera;
        if c.height_m.is_nan() || c.height_m <= 0.0 {
            return Err("camera.height_m must be positive".into());
        }
        if !(c.tilt_deg[0] <= c.tilt_deg[1] && c.tilt_deg[0] >= 0.0 && c.tilt_deg[1] < 80.0) {
            return Err("camera.tilt_deg must be [min, max] within [0, 80)".into());
        }
        if !(c.aim_offset_m.is_finite() && c.aim_offset_m >= 0.0) {
            return Err(format!(
                "camera.aim_offset_m must be ≥ 0, got {}",
                c.aim_offset_m
            ));
        }
        if c.aim_offset_m > 0.0 && c.aim != Aim::Object {
            return Err("camera.aim_offset_m needs `aim: object`".into());
        }
        let l = &self.lighting;
        if !(l.sun_elevation_deg[0] <= l.sun_elevation_deg[1]
            && l.sun_elevation_deg[0] > 0.0
            && l.sun_elevation_deg[1] <= 90.0)
        {
            return Err("lighting.sun_elevation_deg must be [min, max] within (0, 90]".into());
        }
        if !(l.haze_per_m >= 0.0 && l.ambient_scale >= 0.0) {
            return Err("lighting.haze_per_m and ambient_scale must be ≥ 0".into());
        }
        if l.shadow_map_px > 8192 {
            return Err("lighting.shadow_map_px must be at most 8192".into());
        }
        let d = &self.drop;
        if !(d.xy_half_range_m >= 0.0 && d.z_range_m[0] > 0.0 && d.z_range_m[0] <= d.z_range_m[1]) {
            return Err(
                "drop: need xy_half_range_m ≥ 0 and 0 < z_range_m[0] ≤ z_range_m[1]".into(),
            );
        }
        if self.max_attempts == 0 {
            return Err("max_attempts must be at least 1".into());
        }
        Ok(())
    }
}

/// Why a scene could not be made. A failed settle is the source of [`SceneError::Settle`]
/// (show it with [`grasp_schema::error::chain`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SceneError {
    #[error("scene {index}")]
    Settle {
        index: u64,
        #[source]
        error: SettleError,
    },
    #[error(
        "scene {index}: object `{object_id}` left the view ({visible_px} pixels visible, touching the border: {at_border})"
    )]
    LeftView {
        index: u64,
        object_id: String,
        visible_px: usize,
        at_border: bool,
    },
}

impl SceneError {
    /// The kind of failure, for the stage's per-object summary.
    pub fn reason(&self) -> &'static str {
        match self {
            SceneError::Settle {
                error: SettleError::NotSettled { .. },
                ..
            } => "did not settle",
            SceneError::Settle {
                error: SettleError::FellOff { .. },
                ..
            } => "fell off the ground",
            SceneError::Settle {
                error: SettleError::NonFinite { .. },
                ..
            } => "non-finite physics",
            SceneError::LeftView { .. } => "left the view",
        }
    }
}

/// A settled, rendered scene.
#[derive(Debug)]
pub struct SimScene {
    pub scene_id: String,
    pub index: u64,
    pub seed: u64,
    /// Which draw succeeded (0 = the first).
    pub attempt: u32,
    pub object_id: String,
    /// The settled world (objects at rest); [`SimScene::snapshot`] restores it.
    pub world: SimWorld,
    pub snapshot: Snapshot,
    pub camera: Camera,
    pub lighting: Lighting,
    /// Rendered view (depth with noise when configured).
    pub frame: Frame,
    /// `camera_z`, or `stereo` with noise holes.
    pub depth_kind: &'static str,
    pub settle: SettleReport,
    pub env: SimEnv,
}

/// The generator of scene `(seed, index, attempt)`.
pub fn scene_rng(seed: u64, index: u64, attempt: u32) -> ChaCha8Rng {
    let mut h = blake3::Hasher::new();
    h.update(b"grasp-sim scene");
    h.update(&seed.to_le_bytes());
    h.update(&index.to_le_bytes());
    h.update(&attempt.to_le_bytes());
    ChaCha8Rng::from_seed(*h.finalize().as_bytes())
}

/// The stable id of a scene: a hash of its spec, object, seed and index.
pub fn scene_id(spec: &SceneSpec, object_id: &str, seed: u64, index: u64) -> String {
    let json = spec.defining_json();
    grasp_schema::content_id(&[
        b"sim",
        json.as_bytes(),
        object_id.as_bytes(),
        &seed.to_le_bytes(),
        &index.to_le_bytes(),
    ])
}

fn uniform(rng: &mut ChaCha8Rng, r: [f64; 2]) -> f64 {
    if r[1] > r[0] {
        rng.random_range(r[0]..r[1])
    } else {
        r[0]
    }
}

thread_local! {
    static RENDERER: RefCell<Renderer> = RefCell::new(Renderer::new());
}

/// Renders with this thread's renderer.
pub fn render_world(world: &SimWorld, camera: &Camera, lighting: &Lighting) -> Frame {
    let mut frame = Frame::default();
    let scene = world.render_instances();
    RENDERER.with(|r| r.borrow_mut().render(camera, &scene, lighting, &mut frame));
    frame
}

/// Makes scene `index` of `seed` with `object` (the caller picks the object).
pub fn generate_scene(
    spec: &SceneSpec,
    terrain: &TerrainSource,
    object: &Arc<ObjectModel>,
    seed: u64,
    index: u64,
) -> Result<SimScene, SceneError> {
    let mut last = None;
    for attempt in 0..spec.max_attempts {
        match generate_attempt(spec, terrain, object, seed, index, attempt) {
            Ok(s) => return Ok(s),
            Err(e) => last = Some(e),
        }
    }
    Err(last.expect("max_attempts ≥ 1"))
}

fn generate_attempt(
    spec: &SceneSpec,
    terrain_source: &TerrainSource,
    object: &Arc<ObjectModel>,
    seed: u64,
    index: u64,
    attempt: u32,
) -> Result<SimScene, SceneError> {
    let mut rng = scene_rng(seed, index, attempt);
    // Draw order: ground, rocks, sun, camera, regolith shift, drop (x, y, z, u1, u2, u3).
    let terrain = terrain_source.terrain(&mut rng);
    let rocks = spec
        .rocks
        .as_ref()
        .map(|r| make_rocks(r, &terrain, &mut rng))
        .unwrap_or_default();
    let l = &spec.lighting;
    let sun_az = uniform(&mut rng, l.sun_azimuth_deg).to_radians();
    let sun_el = uniform(&mut rng, l.sun_elevation_deg).to_radians();
    let tilt = uniform(&mut rng, spec.camera.tilt_deg).to_radians();
    let cam_az = uniform(&mut rng, spec.camera.azimuth_deg).to_radians();
    let offset = Vec2::new(rng.random_range(0.0..1.0f32), rng.random_range(0.0..1.0f32)) * 10.0;
    let d = &spec.drop;
    let x = uniform(&mut rng, [-d.xy_half_range_m, d.xy_half_range_m]);
    let y = uniform(&mut rng, [-d.xy_half_range_m, d.xy_half_range_m]);
    let z_above = uniform(&mut rng, d.z_range_m);
    let (u1, u2, u3): (f64, f64, f64) = (rng.random(), rng.random(), rng.random());
    // Shoemake's uniform rotation, as the reference draws it.
    let tau = std::f64::consts::TAU;
    let q = Quat::from_xyzw(
        ((1.0 - u1).sqrt() * (tau * u2).sin()) as f32,
        ((1.0 - u1).sqrt() * (tau * u2).cos()) as f32,
        (u1.sqrt() * (tau * u3).sin()) as f32,
        (u1.sqrt() * (tau * u3).cos()) as f32,
    )
    .normalize();
    let radius = f64::from(object.bounding_radius_m());
    let mut ground_top = f64::NEG_INFINITY;
    for k in 0..9 {
        let a = tau * f64::from(k) / 8.0;
        let rr = if k == 8 { 0.0 } else { radius };
        ground_top = ground_top.max(terrain.height_at(x + rr * a.cos(), y + rr * a.sin()));
    }
    for r in &rocks {
        let dxy = Vec2::new(r.position_m.x - x as f32, r.position_m.y - y as f32).length();
        let top = r.points.iter().map(|p| p.length()).fold(0.0, f32::max);
        if f64::from(dxy - top) < radius {
            ground_top = ground_top.max(f64::from(r.position_m.z + top));
        }
    }
    let z = (terrain.height_at(x, y) + z_above).max(ground_top + radius + 0.005);

    let label = terrain.label.clone();
    let mut world = SimWorld::new(
        &spec.physics,
        StaticScene {
            terrain,
            rocks,
            regolith_offset_m: offset,
        },
    );
    let rock_count = world.scene.rocks.len() as u32;
    world.add_object(
        object.clone(),
        Vec3::new(x as f32, y as f32, z as f32),
        q,
        1,
    );
    let settle = world
        .settle(&spec.settle)
        .map_err(|error| SceneError::Settle { index, error })?;
    let snapshot = world.snapshot();

    let aim = match spec.camera.aim {
        Aim::Centre => DVec3::new(0.0, 0.0, world.scene.terrain.height_at(0.0, 0.0)),
        Aim::Object => {
            let (p, _) = world.object_pose(0);
            let p = p.as_dvec3();
            let (mut x, mut y) = (p.x, p.y);
            let view = ViewFit {
                intrinsics: spec.camera.intrinsics.intrinsics(),
                height_m: spec.camera.height_m,
            };
            if spec.camera.aim_offset_m > 0.0 {
                let room_m = (view.footprint_short_side_m() / 2.0 - radius - 0.005).max(0.0);
                let (u, v): (f64, f64) = (rng.random(), rng.random());
                let r = spec.camera.aim_offset_m.min(room_m) * u.sqrt();
                x += r * (tau * v).cos();
                y += r * (tau * v).sin();
            }
            // Keep the view on the ground: a straight-down footprint (its longer half-side,
            // since the camera may turn), widened by the tilt's shift, inside the terrain's
            // extent.
            if let Some(g) = &world.scene.terrain.grid {
                let shift = view.height_m * spec.camera.tilt_deg[1].to_radians().tan();
                let half = view.footprint_long_side_m() / 2.0 + shift;
                let [x0, y0, x1, y1] = g.extent();
                let keep = |v: f64, lo: f64, hi: f64| {
                    if hi - lo > 2.0 * half {
                        v.clamp(lo + half, hi - half)
                    } else {
                        f64::midpoint(lo, hi)
                    }
                };
                x = keep(x, x0, x1);
                y = keep(y, y0, y1);
            }
            DVec3::new(x, y, world.scene.terrain.height_at(x, y))
        }
    };
    let camera = Camera::looking_down(
        spec.camera.intrinsics.intrinsics(),
        aim,
        spec.camera.height_m,
        tilt,
        cam_az,
    );
    let defaults = Lighting::default();
    let lighting = Lighting {
        sun_azimuth_rad: sun_az,
        sun_elevation_rad: sun_el,
        ambient_rgb: defaults.ambient_rgb * l.ambient_scale as f32,
        haze: (l.haze_per_m > 0.0).then(|| Haze {
            rgb: Vec3::new(0.55, 0.38, 0.25),
            extinction_per_m: l.haze_per_m as f32,
        }),
        shadow_map_px: l.shadow_map_px,
        ..defaults
    };
    let mut frame = render_world(&world, &camera, &lighting);
    let visible_px = frame.mask_count(1);
    let (w, h) = (frame.width as usize, frame.height as usize);
    let at_border = (0..w).any(|u| frame.mask[u] != 0 || frame.mask[(h - 1) * w + u] != 0)
        || (0..h).any(|v| frame.mask[v * w] != 0 || frame.mask[v * w + w - 1] != 0);
    if visible_px < 20 || at_border {
        return Err(SceneError::LeftView {
            index,
            object_id: object.object_id.clone(),
            visible_px,
            at_border,
        });
    }
    let depth_kind = match &spec.depth_noise {
        Some(n) => {
            apply_depth_noise(&mut frame, n, &mut rng);
            if n.edge_hole_prob > 0.0 || n.dropout > 0.0 {
                "stereo"
            } else {
                "camera_z"
            }
        }
        None => "camera_z",
    };
    let env = SimEnv {
        gravity_mps2: spec.physics.gravity.mps2(),
        terrain: label,
        sun_azimuth_rad: sun_az,
        sun_elevation_rad: sun_el,
        rock_count,
        seed,
    };
    Ok(SimScene {
        scene_id: scene_id(spec, &object.object_id, seed, index),
        index,
        seed,
        attempt,
        object_id: object.object_id.clone(),
        world,
        snapshot,
        camera,
        lighting,
        frame,
        depth_kind,
        settle,
        env,
    })
}

/// Gaussian noise growing with depth², holes at depth edges, and random dropouts.
pub fn apply_depth_noise(frame: &mut Frame, n: &DepthNoiseSpec, rng: &mut ChaCha8Rng) {
    let (w, h) = (frame.width as usize, frame.height as usize);
    let src = frame.depth_m.clone();
    let jump = n.edge_jump_m as f32;
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            let d = src[i];
            if d <= 0.0 {
                continue;
            }
            let edge = [(1i64, 0i64), (-1, 0), (0, 1), (0, -1)]
                .iter()
                .any(|(du, dv)| {
                    let (uu, vv) = (u as i64 + du, v as i64 + dv);
                    uu >= 0
                        && vv >= 0
                        && (uu as usize) < w
                        && (vv as usize) < h
                        && (src[vv as usize * w + uu as usize] - d).abs() > jump
                });
            let hole =
                (edge && rng.random::<f64>() < n.edge_hole_prob) || rng.random::<f64>() < n.dropout;
            frame.depth_m[i] = if hole {
                0.0
            } else {
                // Box–Muller.
                let (a, b): (f64, f64) = (rng.random::<f64>().max(1e-12), rng.random());
                let g = (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos();
                let sigma = n.sigma_at_1m_m * f64::from(d) * f64::from(d);
                (f64::from(d) + g * sigma).max(1e-4) as f32
            };
        }
    }
}

impl SimScene {
    /// The `scenes` row: PNG-encoded RGB and mask, depth bytes, intrinsics, pose, environment.
    pub fn record(&self, source_path: &str) -> SceneRecord {
        let f = &self.frame;
        let k = self.camera.intrinsics;
        SceneRecord {
            scene_id: self.scene_id.clone(),
            source: "sim".into(),
            object_id: self.object_id.clone(),
            width_px: f.width,
            height_px: f.height,
            rgb: Image::png(crate::encode::png_rgb(f.width, f.height, &f.rgb), None),
            mask: Some(Image::png(
                crate::encode::png_gray(f.width, f.height, &f.mask),
                None,
            )),
            depth_m: Some(grasp_schema::encode_depth_m(&f.depth_m)),
            depth_kind: Some(self.depth_kind.into()),
            fx: Some(k.fx),
            fy: Some(k.fy),
            cx: Some(k.cx),
            cy: Some(k.cy),
            world_from_camera: Some(self.camera.world_from_camera_row_major()),
            source_path: source_path.into(),
            sim: Some(self.env.clone()),
            augment_of: None,
            augment_params: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The settle reason is the source, not part of the message: the chain shows it once.
    #[test]
    fn a_settle_error_shows_its_reason_once() {
        let e = SceneError::Settle {
            index: 3,
            error: SettleError::NonFinite { steps: 5 },
        };
        assert_eq!(e.to_string(), "scene 3");
        assert_eq!(
            grasp_schema::error::chain(&e).to_string(),
            "scene 3: the physics became non-finite after 5 steps"
        );
        assert_eq!(e.reason(), "non-finite physics");
    }

    /// The stage's summary groups failures by object and reason (regression: its warning was the
    /// error's own message, "scene 3", without the cause).
    #[test]
    fn failures_have_a_reason_per_kind() {
        let fell = SceneError::Settle {
            index: 1,
            error: SettleError::FellOff {
                object_id: "tube_000".into(),
                z_m: -0.57,
                steps: 900,
            },
        };
        assert_eq!(fell.reason(), "fell off the ground");
        let left = SceneError::LeftView {
            index: 2,
            object_id: "tube_000".into(),
            visible_px: 3,
            at_border: true,
        };
        assert_eq!(left.reason(), "left the view");
    }
}
