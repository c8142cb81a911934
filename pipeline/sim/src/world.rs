//! The physics world (rapier3d): ground, rocks and dropped objects; stepping until settled;
//! snapshots of the settled state.

use std::sync::Arc;

use rapier3d::prelude::{
    CoefficientCombineRule, ColliderBuilder, PhysicsWorld, RigidBodyBuilder, RigidBodyHandle,
    SharedShape, TriMeshFlags,
};
use serde::{Deserialize, Serialize};

use crate::math::{Pose32, Quat, Vec2, Vec3};
use crate::objects::ObjectModel;
use crate::raster::{Albedo, Instance};
use crate::terrain::{Rock, Terrain};

/// Gravity presets.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum GravityPreset {
    /// 3.71 m/s².
    Mars,
    /// 1.62 m/s².
    Moon,
    /// 9.81 m/s².
    Earth,
}

/// Gravity: a preset name or a value in m/s² (pointing down, −z).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(untagged)]
pub enum Gravity {
    Preset(GravityPreset),
    Mps2(f64),
}

impl Default for Gravity {
    fn default() -> Self {
        Gravity::Preset(GravityPreset::Mars)
    }
}

impl Gravity {
    pub fn mps2(self) -> f64 {
        match self {
            Gravity::Preset(GravityPreset::Mars) => 3.71,
            Gravity::Preset(GravityPreset::Moon) => 1.62,
            Gravity::Preset(GravityPreset::Earth) => 9.81,
            Gravity::Mps2(g) => g,
        }
    }
}

/// Contact coefficients of a material. Pairs combine by multiplication, as Bullet does.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Material {
    pub friction: f64,
    pub restitution: f64,
    /// Rolling friction, m (default 0 here; 0.0005 for objects when `object` is not given,
    /// the reference tube's `rollingFriction`): a torque against rolling of up to this times
    /// the contact's normal force, times the other side's friction as Bullet combines it
    /// (r₁·μ₂ + r₂·μ₁), for every pair: object on ground, on rock, on object. Rapier has
    /// none; [`SimWorld::step`] applies it after each step.
    #[serde(default)]
    pub rolling_friction: f64,
}

/// Physics settings. Defaults are the reference system's protocol constants.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PhysicsSpec {
    /// `mars` (3.71 m/s², default), `moon` (1.62), `earth` (9.81) or a value in m/s².
    #[serde(default)]
    pub gravity: Gravity,
    /// Time step, seconds (default 1/240, the reference's).
    #[serde(default = "default_timestep")]
    pub timestep_s: f64,
    /// Solver iterations per step (default 50, the reference's `numSolverIterations`; in
    /// rapier these are TGS-soft substeps).
    #[serde(default = "default_iterations")]
    pub solver_iterations: u32,
    /// Linear velocity damping of objects, 1/s (default 0.04, Bullet's multibody default).
    #[serde(default = "default_damping")]
    pub linear_damping: f64,
    /// Angular velocity damping of objects, 1/s (default 0.04).
    #[serde(default = "default_damping")]
    pub angular_damping: f64,
    /// The ground (default friction 0.8, restitution 0: the reference's plane).
    #[serde(default = "default_ground_material")]
    pub ground: Material,
    /// Objects (default friction 0.8, restitution 0: the reference's tube).
    #[serde(default = "default_object_material")]
    pub object: Material,
    /// Rocks (default friction 0.9, restitution 0.05).
    #[serde(default = "default_rock_material")]
    pub rock: Material,
}

fn default_timestep() -> f64 {
    1.0 / 240.0
}
fn default_iterations() -> u32 {
    50
}
fn default_damping() -> f64 {
    0.04
}
fn default_ground_material() -> Material {
    Material {
        friction: 0.8,
        restitution: 0.0,
        rolling_friction: 0.0,
    }
}
fn default_object_material() -> Material {
    Material {
        friction: 0.8,
        restitution: 0.0,
        rolling_friction: 0.0005,
    }
}
fn default_rock_material() -> Material {
    Material {
        friction: 0.9,
        restitution: 0.05,
        rolling_friction: 0.0,
    }
}

impl Default for PhysicsSpec {
    fn default() -> Self {
        PhysicsSpec {
            gravity: Gravity::default(),
            timestep_s: default_timestep(),
            solver_iterations: default_iterations(),
            linear_damping: default_damping(),
            angular_damping: default_damping(),
            ground: default_ground_material(),
            object: default_object_material(),
            rock: default_rock_material(),
        }
    }
}

impl PhysicsSpec {
    /// Checks ranges.
    pub fn validate(&self) -> Result<(), String> {
        let g = self.gravity.mps2();
        if !(g.is_finite() && g >= 0.0) {
            return Err(format!("physics.gravity must be ≥ 0, got {g}"));
        }
        if !(self.timestep_s > 0.0 && self.timestep_s <= 0.1) {
            return Err("physics.timestep_s must be in (0, 0.1]".into());
        }
        if !(1..=500).contains(&self.solver_iterations) {
            return Err("physics.solver_iterations must be 1…500".into());
        }
        for (name, m) in [
            ("ground", self.ground),
            ("object", self.object),
            ("rock", self.rock),
        ] {
            if !(m.friction >= 0.0
                && (0.0..=1.0).contains(&m.restitution)
                && m.rolling_friction >= 0.0)
            {
                return Err(format!(
                    "physics.{name}: friction and rolling_friction must be ≥ 0 and \
                     restitution in [0, 1]"
                ));
            }
        }
        Ok(())
    }
}

/// When a drop counts as settled.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SettleSpec {
    /// Speed below which an object is calm, m/s (default 0.005).
    #[serde(default = "default_linear")]
    pub linear_mps: f64,
    /// Angular speed below which an object is calm, rad/s (default 0.1: a 1 cm tube still
    /// rolling at 1 mm/s counts as calm).
    #[serde(default = "default_angular")]
    pub angular_radps: f64,
    /// Consecutive calm steps needed (default 24, 0.1 s at 240 Hz).
    #[serde(default = "default_calm")]
    pub calm_steps: u32,
    /// Steps always taken first (default 0).
    #[serde(default)]
    pub min_steps: u32,
    /// Step cap (default 2400, 10 s at 240 Hz): reaching it is an error. With
    /// `min_steps ≥ max_steps` exactly `max_steps` are taken and calm is not required (the
    /// reference's fixed 480-step settle).
    #[serde(default = "default_max_steps")]
    pub max_steps: u32,
}

fn default_linear() -> f64 {
    0.005
}
fn default_angular() -> f64 {
    0.1
}
fn default_calm() -> u32 {
    24
}
fn default_max_steps() -> u32 {
    2400
}

impl Default for SettleSpec {
    fn default() -> Self {
        SettleSpec {
            linear_mps: default_linear(),
            angular_radps: default_angular(),
            calm_steps: default_calm(),
            min_steps: 0,
            max_steps: default_max_steps(),
        }
    }
}

impl SettleSpec {
    /// The reference's protocol: exactly 480 steps.
    pub fn fixed(steps: u32) -> SettleSpec {
        SettleSpec {
            min_steps: steps,
            max_steps: steps,
            ..SettleSpec::default()
        }
    }

    /// Checks ranges.
    pub fn validate(&self) -> Result<(), String> {
        if self.max_steps == 0 || self.max_steps > 1_000_000 {
            return Err("settle.max_steps must be 1…1000000".into());
        }
        if !(self.linear_mps > 0.0 && self.angular_radps > 0.0) {
            return Err("settle thresholds must be positive".into());
        }
        Ok(())
    }
}

/// Why a drop did not settle.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SettleError {
    #[error(
        "object `{object_id}` did not settle within {steps} steps (still moving at {speed_mps:.4} m/s, {angular_radps:.3} rad/s)"
    )]
    NotSettled {
        object_id: String,
        steps: u32,
        speed_mps: f64,
        angular_radps: f64,
    },
    #[error("object `{object_id}` fell off the ground (z = {z_m:.3} m after {steps} steps)")]
    FellOff {
        object_id: String,
        z_m: f64,
        steps: u32,
    },
    #[error("the physics became non-finite after {steps} steps")]
    NonFinite { steps: u32 },
}

/// How a drop settled.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SettleReport {
    pub steps: u32,
    /// Simulated time, seconds.
    pub sim_time_s: f64,
}

/// A dynamic object in the world.
#[derive(Debug, Clone)]
pub struct WorldObject {
    pub model: Arc<ObjectModel>,
    pub body: RigidBodyHandle,
    /// Its value in the instance mask.
    pub mask_id: u8,
}

/// The static part of a world (what a snapshot shares instead of copying).
#[derive(Debug, Clone)]
pub struct StaticScene {
    pub terrain: Terrain,
    pub rocks: Vec<Rock>,
    /// Shift of the regolith pattern, metres.
    pub regolith_offset_m: Vec2,
}

/// A physics world with its ground, rocks and objects.
pub struct SimWorld {
    /// The rapier world: all of it is public, so a grasp trial can add its gripper.
    pub physics: PhysicsWorld,
    pub scene: Arc<StaticScene>,
    pub objects: Vec<WorldObject>,
    pub spec: PhysicsSpec,
    /// Steps taken since the world was built.
    pub steps: u64,
}

impl std::fmt::Debug for SimWorld {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimWorld")
            .field("objects", &self.objects)
            .field("steps", &self.steps)
            .finish_non_exhaustive()
    }
}

/// The settled physics state, restorable any number of times.
#[derive(Clone)]
pub struct Snapshot {
    physics: Arc<Vec<u8>>,
    scene: Arc<StaticScene>,
    objects: Vec<WorldObject>,
    spec: PhysicsSpec,
    steps: u64,
}

impl std::fmt::Debug for Snapshot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Snapshot")
            .field("bytes", &self.physics.len())
            .field("steps", &self.steps)
            .finish_non_exhaustive()
    }
}

impl Snapshot {
    /// A world exactly as it was when the snapshot was taken: stepping it gives bit-identical
    /// results to stepping the original.
    pub fn restore(&self) -> SimWorld {
        let physics: PhysicsWorld =
            bincode::deserialize(&self.physics).expect("a snapshot this process serialised");
        SimWorld {
            physics,
            scene: self.scene.clone(),
            objects: self.objects.clone(),
            spec: self.spec.clone(),
            steps: self.steps,
        }
    }

    /// The serialised rapier world (bincode of `PhysicsWorld`).
    pub fn physics_bytes(&self) -> &[u8] {
        &self.physics
    }
}

fn collider_material(b: ColliderBuilder, m: Material) -> ColliderBuilder {
    b.friction(m.friction as f32)
        .restitution(m.restitution as f32)
        .friction_combine_rule(CoefficientCombineRule::Multiply)
        .restitution_combine_rule(CoefficientCombineRule::Multiply)
        .user_data(rolling_friction_user_data(m.rolling_friction))
}

/// A collider's rolling friction, m, as its `user_data` carries it (the low 64 bits: the
/// `f64`'s bits). Rapier has no rolling friction of its own; colliders that do not set it (a
/// gripper's, say) have none, as in Bullet, whose default is 0.
pub fn rolling_friction_user_data(rolling_friction_m: f64) -> u128 {
    u128::from(rolling_friction_m.to_bits())
}

fn collider_rolling_friction(c: &rapier3d::geometry::Collider) -> f64 {
    f64::from_bits(c.user_data as u64)
}

/// `h` when it is a dynamic body that is awake (one that rolling friction can turn).
fn awake_dynamic(ph: &PhysicsWorld, h: Option<RigidBodyHandle>) -> Option<RigidBodyHandle> {
    h.filter(|&h| {
        ph.bodies
            .get(h)
            .is_some_and(|b| b.is_dynamic() && !b.is_sleeping())
    })
}

/// Bullet's rolling friction, which rapier lacks, for every contact pair: an angular impulse
/// against the bodies' relative rolling (their relative angular velocity less the part about
/// the contact normal, which rapier's twist friction covers) of at most `r · Jₙ` per manifold
/// (Jₙ its normal impulse this step; r combined as Bullet combines it, r₁·μ₂ + r₂·μ₁, so the
/// ground's and the rocks' rolling friction count as the object's does), shared between the
/// two bodies as equal and opposite impulses (the reaction on the other body, when it is
/// dynamic), and never more than stops the relative rolling. Bullet solves it inside its
/// iterations; here it is one pass after the solve, manifold by manifold, which gives the same
/// deceleration (r·N / I) for a body rolling on the ground. Without it a tube dropped on a
/// plane rolls on at its landing speed for good.
///
/// Pairs are visited body by body, the scene's `objects` before every other awake dynamic
/// body, each pair once.
fn apply_rolling_friction(ph: &mut PhysicsWorld, objects: &[WorldObject]) {
    struct Work {
        b1: Option<RigidBodyHandle>,
        b2: Option<RigidBodyHandle>,
        normal: Vec3,
        limit: f32,
    }
    let mut work: Vec<Work> = Vec::new();
    // The pairs of the awake dynamic bodies, each once, through each collider's own pairs.
    // (Walking the narrow phase's list of all pairs instead gave manifolds with impulses that
    // no collider's own pairs list, and changed settled scenes.) On triangle-mesh grounds
    // most manifold points report no normal impulse after the step, so there the torque is
    // mostly missing: an open finding, see `rolling_friction_of_every_pair_...` in the tests.
    let mut pairs = Vec::new();
    let mut seen = std::collections::HashSet::new();
    let is_object = |h: &RigidBodyHandle| objects.iter().any(|o| o.body == *h);
    let rest = ph.bodies.iter().map(|(h, _)| h).filter(|h| !is_object(h));
    for h in objects.iter().map(|o| o.body).chain(rest) {
        let Some(b) = awake_dynamic(ph, Some(h)) else {
            continue;
        };
        for &c in ph.bodies[b].colliders() {
            for pair in ph.narrow_phase.contact_pairs_with(c) {
                if seen.insert((pair.collider1, pair.collider2)) {
                    pairs.push(pair);
                }
            }
        }
    }
    for pair in pairs {
        let Some(contact) = pair.rigid() else {
            continue;
        };
        let (Some(c1), Some(c2)) = (
            ph.colliders.get(pair.collider1),
            ph.colliders.get(pair.collider2),
        ) else {
            continue;
        };
        let r = collider_rolling_friction(c1) * f64::from(c2.friction())
            + collider_rolling_friction(c2) * f64::from(c1.friction());
        if r <= 0.0 {
            continue;
        }
        let (b1, b2) = (
            awake_dynamic(ph, c1.parent()),
            awake_dynamic(ph, c2.parent()),
        );
        if b1.is_none() && b2.is_none() {
            continue;
        }
        for m in &contact.manifolds {
            let jn: f32 = m.points.iter().map(|p| p.data.impulse.abs()).sum();
            if jn > 0.0 {
                work.push(Work {
                    b1,
                    b2,
                    normal: m.data.normal,
                    limit: r as f32 * jn,
                });
            }
        }
    }
    for w in &work {
        let state = |h: Option<RigidBodyHandle>| {
            h.and_then(|h| ph.bodies.get(h))
                .map_or((Vec3::ZERO, rapier3d::math::AngularInertia::zero()), |b| {
                    (b.angvel(), b.mass_properties().effective_world_inv_inertia)
                })
        };
        let (w1, inv1) = state(w.b1);
        let (w2, inv2) = state(w.b2);
        let rel = w1 - w2;
        let roll = rel - w.normal * w.normal.dot(rel);
        let speed = roll.length();
        if speed <= 0.0 {
            continue;
        }
        let d = roll / speed;
        let (dw1, dw2) = (inv1 * d, inv2 * d);
        let k = dw1.dot(d) + dw2.dot(d);
        if k <= 0.0 {
            continue;
        }
        let impulse = w.limit.min(speed / k);
        // Only bodies that turn (a pad with locked rotations has no angular inverse inertia):
        // setting a velocity marks the body changed for rapier.
        if dw1 != Vec3::ZERO
            && let Some(b) = w.b1.and_then(|h| ph.bodies.get_mut(h))
        {
            b.set_angvel(w1 - dw1 * impulse, false);
        }
        if dw2 != Vec3::ZERO
            && let Some(b) = w.b2.and_then(|h| ph.bodies.get_mut(h))
        {
            b.set_angvel(w2 + dw2 * impulse, false);
        }
    }
}

impl SimWorld {
    /// A world with the ground and the rocks (fixed colliders) and no objects yet.
    pub fn new(spec: &PhysicsSpec, scene: StaticScene) -> SimWorld {
        let mut physics = PhysicsWorld::new();
        physics.gravity = rapier3d::math::Vector::new(0.0, 0.0, -(spec.gravity.mps2() as f32));
        let ip = &mut physics.integration_parameters;
        ip.dt = spec.timestep_s as f32;
        ip.num_solver_iterations = spec.solver_iterations as usize;
        // Objects are centimetres across: tolerances (slop, prediction) ten times finer.
        ip.length_unit = 0.1;
        let ground = if scene.terrain.grid.is_none() {
            ColliderBuilder::new(SharedShape::halfspace(Vec3::Z))
        } else {
            let m = &scene.terrain.mesh;
            ColliderBuilder::trimesh_with_flags(
                m.positions.clone(),
                m.triangles.clone(),
                TriMeshFlags::FIX_INTERNAL_EDGES,
            )
            .expect("a height grid is a valid triangle mesh")
        };
        physics.insert_collider(collider_material(ground, spec.ground), None);
        for rock in &scene.rocks {
            if let Some(b) = ColliderBuilder::convex_hull(&rock.points) {
                let pose = rapier3d::math::Pose::from_parts(
                    rock.position_m,
                    Quat::from_rotation_z(rock.yaw_rad),
                );
                physics.insert_collider(collider_material(b.position(pose), spec.rock), None);
            }
        }
        SimWorld {
            physics,
            scene: Arc::new(scene),
            objects: Vec::new(),
            spec: spec.clone(),
            steps: 0,
        }
    }

    /// Adds a dynamic object at `position_m` with `rotation`, at rest. Returns its index.
    pub fn add_object(
        &mut self,
        model: Arc<ObjectModel>,
        position_m: Vec3,
        rotation: Quat,
        mask_id: u8,
    ) -> usize {
        let body = RigidBodyBuilder::dynamic()
            .pose(rapier3d::math::Pose::from_parts(position_m, rotation))
            .linear_damping(self.spec.linear_damping as f32)
            .angular_damping(self.spec.angular_damping as f32)
            .additional_mass_properties(model.mass.to_parry());
        let handle = self.physics.insert_body(body);
        for part in &model.parts {
            if let Some(b) = ColliderBuilder::convex_hull(&part.points) {
                self.physics.insert_collider(
                    collider_material(b.density(0.0), self.spec.object),
                    Some(handle),
                );
            }
        }
        self.objects.push(WorldObject {
            model,
            body: handle,
            mask_id,
        });
        self.objects.len() - 1
    }

    /// One physics step, then rolling friction (see [`Material::rolling_friction`]).
    pub fn step(&mut self) {
        self.physics.step();
        apply_rolling_friction(&mut self.physics, &self.objects);
        self.steps += 1;
    }

    /// World pose of object `i`: (translation, rotation).
    pub fn object_pose(&self, i: usize) -> (Vec3, Quat) {
        let rb = &self.physics.bodies[self.objects[i].body];
        (rb.translation(), *rb.rotation())
    }

    /// Steps until every object is calm for `calm_steps` consecutive steps (or sleeps).
    pub fn settle(&mut self, spec: &SettleSpec) -> Result<SettleReport, SettleError> {
        let fixed = spec.min_steps >= spec.max_steps;
        let floor = self.scene.terrain.min_height() - 0.5;
        let mut calm = 0u32;
        for n in 1..=spec.max_steps {
            self.step();
            let mut all_calm = true;
            for o in &self.objects {
                let rb = &self.physics.bodies[o.body];
                let p = rb.translation();
                if !p.is_finite() {
                    return Err(SettleError::NonFinite { steps: n });
                }
                if f64::from(p.z) < floor {
                    return Err(SettleError::FellOff {
                        object_id: o.model.object_id.clone(),
                        z_m: f64::from(p.z),
                        steps: n,
                    });
                }
                let calm_now = rb.is_sleeping()
                    || (f64::from(rb.linvel().length()) < spec.linear_mps
                        && f64::from(rb.angvel().length()) < spec.angular_radps);
                all_calm &= calm_now;
            }
            calm = if all_calm { calm + 1 } else { 0 };
            if !fixed && n >= spec.min_steps && calm >= spec.calm_steps {
                return Ok(self.report(n));
            }
        }
        if fixed {
            return Ok(self.report(spec.max_steps));
        }
        let (object_id, speed_mps, angular_radps) = self
            .objects
            .iter()
            .map(|o| {
                let rb = &self.physics.bodies[o.body];
                (
                    o.model.object_id.clone(),
                    f64::from(rb.linvel().length()),
                    f64::from(rb.angvel().length()),
                )
            })
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap_or_default();
        Err(SettleError::NotSettled {
            object_id,
            steps: spec.max_steps,
            speed_mps,
            angular_radps,
        })
    }

    fn report(&self, steps: u32) -> SettleReport {
        SettleReport {
            steps,
            sim_time_s: f64::from(steps) * self.spec.timestep_s,
        }
    }

    /// The current state, for [`Snapshot::restore`].
    pub fn snapshot(&self) -> Snapshot {
        Snapshot {
            physics: Arc::new(bincode::serialize(&self.physics).expect("PhysicsWorld serialises")),
            scene: self.scene.clone(),
            objects: self.objects.clone(),
            spec: self.spec.clone(),
            steps: self.steps,
        }
    }

    /// What the camera sees: ground, rocks and objects at their current poses.
    pub fn render_instances(&self) -> Vec<Instance> {
        let t = &self.scene.terrain;
        let mut out = Vec::with_capacity(1 + self.scene.rocks.len() + self.objects.len());
        out.push(Instance {
            mesh: t.mesh.clone(),
            world_from_local: Pose32::IDENTITY,
            albedo: if t.regolith {
                Albedo::Regolith {
                    offset_m: self.scene.regolith_offset_m,
                    tint: Vec3::ONE,
                }
            } else {
                // The reference's plane colour (0.35, 0.2, 0.1) sRGB, in linear.
                Albedo::Constant(Vec3::new(0.1, 0.033, 0.01))
            },
            mask_id: 0,
            casts_shadow: t.grid.is_some(),
        });
        for r in &self.scene.rocks {
            out.push(Instance {
                mesh: r.mesh.clone(),
                world_from_local: Pose32::new(Quat::from_rotation_z(r.yaw_rad), r.position_m),
                albedo: Albedo::Constant(r.albedo),
                mask_id: 0,
                casts_shadow: true,
            });
        }
        for (i, o) in self.objects.iter().enumerate() {
            let (p, q) = self.object_pose(i);
            out.push(Instance {
                mesh: o.model.visual.clone(),
                world_from_local: Pose32::new(q, p),
                albedo: match &o.model.texture {
                    Some(tex) => Albedo::Texture(tex.clone(), o.model.albedo),
                    None => Albedo::Constant(o.model.albedo),
                },
                mask_id: o.mask_id,
                casts_shadow: true,
            });
        }
        out
    }
}
