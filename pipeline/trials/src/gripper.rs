//! The floating parallel-jaw gripper: its dimensions (from a URDF), and its bodies in a
//! rapier world.
//!
//! The gripper is a **mapped two-pad model**: a kinematic palm (no arm, moved by setting its
//! next pose every step, as the reference moves a floating base with dummy constraints) and two
//! dynamic finger pads on prismatic joints along the palm's local x, each with a velocity motor
//! whose force is limited (the reference's `POSITION_CONTROL` with `force` and
//! `maxVelocity`). The linkage of the Robotiq 2F-85 (a four-bar per side, mimic joints) is
//! not simulated: [`GripperGeometry::from_urdf`] reads the URDF with `urdf-rs`, runs its
//! forward kinematics with every mimic joint at the open position, loads the inner-finger
//! collision meshes (binary STL, honouring each mesh's `scale`), and maps them to the
//! two-pad model's dimensions: the opening between the pads, the pad size across (the
//! label's jaw size) and along the approach, and the palm-to-fingertip offset. A URDF that
//! already is a two-pad gripper (two prismatic joints with box fingers, like the reference's
//! `anchors/gripper.urdf`) is read directly.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use rapier3d::math::Pose;
use rapier3d::prelude::{
    ActiveCollisionTypes, CoefficientCombineRule, ColliderBuilder, ColliderHandle,
    GenericJointBuilder, Group, ImpulseJointHandle, InteractionGroups, InteractionTestMode,
    JointAxesMask, JointAxis, MassProperties, MotorModel, Multibody, MultibodyDofCoupling,
    MultibodyJointSet, PhysicsWorld, RigidBodyBuilder, RigidBodyHandle,
};
use serde::{Deserialize, Serialize};

use grasp_sim::math::{Quat, Vec3};

use crate::linkage::{JointKind, JointRole, Linkage, Tf};

/// Why a gripper description could not be read.
#[derive(Debug, thiserror::Error)]
pub enum GripperError {
    #[error("reading the URDF {path}: {message}")]
    Urdf { path: PathBuf, message: String },
    #[error("reading the mesh {path} (link `{link}`): {message}")]
    Mesh {
        path: PathBuf,
        link: String,
        message: String,
    },
    #[error("the URDF {path} is not a parallel-jaw gripper this crate can map: {message}")]
    Unsupported { path: PathBuf, message: String },
}

/// The two-pad model's dimensions, metres. Frame: the palm's centre, fingers hanging along
/// −z, closing along ±x, pads `pad_depth_m` wide along y.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct GripperGeometry {
    /// Palm box half-extents (x, y, z), metres (reference: 0.055, 0.01, 0.01).
    pub palm_half_m: [f64; 3],
    /// Largest opening between the pads' inner faces, metres (reference: 0.085).
    pub max_opening_m: f64,
    /// Pad thickness along the closing axis, metres (reference: 0.01).
    pub pad_thickness_m: f64,
    /// Pad size across the closing axis (local y), metres: the label's jaw size `h`
    /// (reference `FINGER_PAD_DEPTH` 0.02).
    pub pad_depth_m: f64,
    /// Pad length along the approach axis, metres (reference: 0.05).
    pub pad_length_m: f64,
    /// Palm origin to the fingertips (pad bottoms) along −z, metres (reference
    /// `FINGER_TIP_OFFSET` 0.06).
    pub tip_offset_m: f64,
    /// Mass of each finger, kg (reference: 0.02).
    pub finger_mass_kg: f64,
}

impl Default for GripperGeometry {
    fn default() -> Self {
        GripperGeometry::reference()
    }
}

impl GripperGeometry {
    /// The reference's `anchors/gripper.urdf`: palm 0.11 × 0.02 × 0.02 m, box fingers
    /// 0.01 × 0.02 × 0.05 m spanning z ∈ [−0.06, −0.01], opening 0–0.085 m.
    pub fn reference() -> GripperGeometry {
        GripperGeometry {
            palm_half_m: [0.055, 0.01, 0.01],
            max_opening_m: 0.085,
            pad_thickness_m: 0.01,
            pad_depth_m: 0.02,
            pad_length_m: 0.05,
            tip_offset_m: 0.06,
            finger_mass_kg: 0.02,
        }
    }

    /// Height of the pads' centre in the palm frame, metres (negative: below the palm).
    /// Each finger's body frame sits there, on its pad's inner face.
    pub fn pad_centre_z_m(&self) -> f64 {
        -self.tip_offset_m + self.pad_length_m / 2.0
    }

    /// Checks ranges.
    pub fn validate(&self) -> Result<(), String> {
        let all = [
            self.max_opening_m,
            self.pad_thickness_m,
            self.pad_depth_m,
            self.pad_length_m,
            self.tip_offset_m,
            self.finger_mass_kg,
        ];
        if all
            .iter()
            .chain(&self.palm_half_m)
            .any(|v| !(v.is_finite() && *v > 0.0))
        {
            return Err("gripper: every dimension and the finger mass must be positive".into());
        }
        if self.pad_length_m > self.tip_offset_m {
            return Err("gripper: pad_length_m must not exceed tip_offset_m".into());
        }
        Ok(())
    }

    /// Reads a URDF: a two-pad gripper directly, or a Robotiq-2F-85-style linkage mapped to
    /// two pads (see the module docs).
    pub fn from_urdf(path: &Path) -> Result<GripperGeometry, GripperError> {
        let robot = urdf_rs::read_file(path).map_err(|e| GripperError::Urdf {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
        let prismatic: Vec<&urdf_rs::Joint> = robot
            .joints
            .iter()
            .filter(|j| matches!(j.joint_type, urdf_rs::JointType::Prismatic))
            .collect();
        if prismatic.len() == 2 {
            return two_pad_from_urdf(path, &robot, &prismatic);
        }
        linkage_from_urdf(path, &robot)
    }
}

fn unsupported(path: &Path, message: impl Into<String>) -> GripperError {
    GripperError::Unsupported {
        path: path.to_owned(),
        message: message.into(),
    }
}

fn link<'a>(robot: &'a urdf_rs::Robot, name: &str) -> Option<&'a urdf_rs::Link> {
    robot.links.iter().find(|l| l.name == name)
}

fn box_of(l: &urdf_rs::Link) -> Option<([f64; 3], [f64; 3])> {
    l.collision.iter().find_map(|c| match &c.geometry {
        urdf_rs::Geometry::Box { size } => Some(([size[0], size[1], size[2]], *c.origin.xyz)),
        _ => None,
    })
}

fn two_pad_from_urdf(
    path: &Path,
    robot: &urdf_rs::Robot,
    prismatic: &[&urdf_rs::Joint],
) -> Result<GripperGeometry, GripperError> {
    let parent = &prismatic[0].parent.link;
    let palm = link(robot, parent).ok_or_else(|| unsupported(path, "no palm link"))?;
    let (palm_size, _) = box_of(palm).ok_or_else(|| unsupported(path, "palm has no box"))?;
    let finger =
        link(robot, &prismatic[0].child.link).ok_or_else(|| unsupported(path, "no finger link"))?;
    let (size, origin) = box_of(finger).ok_or_else(|| unsupported(path, "finger has no box"))?;
    let upper = prismatic
        .iter()
        .map(|j| j.limit.upper)
        .fold(f64::INFINITY, f64::min);
    let mass = finger.inertial.mass.value;
    Ok(GripperGeometry {
        palm_half_m: palm_size.map(|s| s / 2.0),
        max_opening_m: 2.0 * upper,
        pad_thickness_m: size[0],
        pad_depth_m: size[1],
        pad_length_m: size[2],
        tip_offset_m: -(origin[2] - size[2] / 2.0),
        finger_mass_kg: if mass > 0.0 { mass } else { 0.02 },
    })
}

/// Forward kinematics of `link_name` from the root with every joint at its lower limit (the
/// Robotiq's open position: `finger_joint` = 0 and its mimics at 0).
fn fk(robot: &urdf_rs::Robot, link_name: &str) -> Option<Tf> {
    let mut chain = Vec::new();
    let mut cur = link_name.to_owned();
    while let Some(j) = robot.joints.iter().find(|j| j.child.link == cur) {
        chain.push(j);
        cur = j.parent.link.clone();
        if chain.len() > 64 {
            return None;
        }
    }
    let mut tf = Tf::IDENTITY;
    for j in chain.iter().rev() {
        // Joint value: the lower limit (0 for every 2F-85 joint), through the mimic rule.
        let q = match &j.mimic {
            Some(m) => m.offset.unwrap_or(0.0),
            None => j.limit.lower.max(0.0),
        };
        let mut step = Tf::from_pose(&j.origin);
        if matches!(j.joint_type, urdf_rs::JointType::Revolute) && q != 0.0 {
            let axis = grasp_sim::math::DVec3::new(j.axis.xyz[0], j.axis.xyz[1], j.axis.xyz[2]);
            step.r *= grasp_sim::math::DMat3::from_axis_angle(axis.normalize(), q);
        }
        tf = tf.then(step);
    }
    Some(tf)
}

/// The collision-mesh vertices of a link in its own frame, metres (mesh `scale` applied;
/// primitive shapes are not read).
fn link_points(
    path: &Path,
    l: &urdf_rs::Link,
) -> Result<Vec<grasp_sim::math::DVec3>, GripperError> {
    let mut out = Vec::new();
    for c in &l.collision {
        let urdf_rs::Geometry::Mesh { filename, scale } = &c.geometry else {
            continue;
        };
        let (pts, _) = crate::linkage::read_mesh(path, l, filename, *scale)?;
        let origin = Tf::from_pose(&c.origin);
        out.extend(pts.into_iter().map(|p| origin.apply(p)));
    }
    Ok(out)
}

fn linkage_from_urdf(path: &Path, robot: &urdf_rs::Robot) -> Result<GripperGeometry, GripperError> {
    let find = |side: &str| {
        robot
            .links
            .iter()
            .find(|l| l.name.contains(side) && l.name.contains("inner_finger"))
            .ok_or_else(|| unsupported(path, format!("no `{side}…inner_finger` link")))
    };
    let mut pts = [Vec::new(), Vec::new()];
    for (k, side) in ["left", "right"].into_iter().enumerate() {
        let l = find(side)?;
        let tf = fk(robot, &l.name).ok_or_else(|| unsupported(path, "joint loop"))?;
        pts[k] = link_points(path, l)?
            .into_iter()
            .map(|p| tf.r * p + tf.t)
            .collect();
        if pts[k].is_empty() {
            return Err(unsupported(
                path,
                format!("`{}` has no collision mesh", l.name),
            ));
        }
    }
    // The 2F-85's base frame: approach along +z, closing along x, left finger at +x.
    let lo = |v: &[grasp_sim::math::DVec3], f: fn(&grasp_sim::math::DVec3) -> f64| {
        v.iter().map(f).fold(f64::INFINITY, f64::min)
    };
    let hi = |v: &[grasp_sim::math::DVec3], f: fn(&grasp_sim::math::DVec3) -> f64| {
        v.iter().map(f).fold(f64::NEG_INFINITY, f64::max)
    };
    let (left, right) = (&pts[0], &pts[1]);
    let (lx, rx) = (lo(left, |p| p.x), hi(right, |p| p.x));
    let (left, right) = if lx > rx {
        (left, right)
    } else {
        (right, left)
    };
    // The pad: the part of the inner finger within `pad` of its tip (the finger's far end).
    let tip_z = hi(left, |p| p.z).max(hi(right, |p| p.z));
    let finger_len = tip_z - lo(left, |p| p.z);
    let pad_length = finger_len.min(0.04);
    let pad: Vec<_> = left
        .iter()
        .filter(|p| p.z >= tip_z - pad_length)
        .copied()
        .collect();
    let pad_r: Vec<_> = right
        .iter()
        .filter(|p| p.z >= tip_z - pad_length)
        .copied()
        .collect();
    let opening = lo(&pad, |p| p.x) - hi(&pad_r, |p| p.x);
    let thickness = (hi(&pad, |p| p.x) - lo(&pad, |p| p.x)).clamp(0.002, 0.02);
    let depth = hi(&pad, |p| p.y) - lo(&pad, |p| p.y);
    let base = robot
        .links
        .iter()
        .find(|l| !robot.joints.iter().any(|j| j.child.link == l.name))
        .ok_or_else(|| unsupported(path, "no root link"))?;
    let base_pts = link_points(path, base)?;
    let palm_half = if base_pts.is_empty() {
        [opening / 2.0 + thickness, depth / 2.0, 0.01]
    } else {
        [
            (hi(&base_pts, |p| p.x) - lo(&base_pts, |p| p.x)) / 2.0,
            (hi(&base_pts, |p| p.y) - lo(&base_pts, |p| p.y)) / 2.0,
            (hi(&base_pts, |p| p.z) - lo(&base_pts, |p| p.z)) / 2.0,
        ]
    };
    // The palm box centred on the base's mesh; the tip offset from that centre.
    let palm_centre_z = if base_pts.is_empty() {
        0.0
    } else {
        f64::midpoint(hi(&base_pts, |p| p.z), lo(&base_pts, |p| p.z))
    };
    let mass = find("left")?.inertial.mass.value;
    let g = GripperGeometry {
        palm_half_m: palm_half,
        max_opening_m: opening,
        pad_thickness_m: thickness,
        pad_depth_m: depth,
        pad_length_m: pad_length,
        tip_offset_m: tip_z - palm_centre_z,
        finger_mass_kg: if mass > 0.0 { mass } else { 0.02 },
    };
    g.validate().map_err(|m| unsupported(path, m))?;
    Ok(g)
}

/// Which gripper a stage uses.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum GripperSpec {
    /// The reference's two-box gripper (`anchors/gripper.urdf`), built in.
    #[default]
    Reference,
    /// A URDF file (relative to the pipeline file): the Robotiq 2F-85 in
    /// `shared/data/gripper/pick-place-robot/urdf/robotiq_2f_85.urdf` maps to two pads.
    Urdf(PathBuf),
    /// Explicit dimensions.
    Custom(GripperGeometry),
}

impl GripperSpec {
    /// The geometry, reading the URDF when there is one (paths against `base_dir`).
    pub fn geometry(&self, base_dir: &Path) -> Result<GripperGeometry, GripperError> {
        match self {
            GripperSpec::Reference => Ok(GripperGeometry::reference()),
            GripperSpec::Custom(g) => Ok(*g),
            GripperSpec::Urdf(p) => GripperGeometry::from_urdf(&base_dir.join(p)),
        }
    }
}

/// Contact and motor settings of the gripper (defaults: the reference's constants).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct GripperDrive {
    /// Friction of the pads and palm (default 1.0, `FINGER_LATERAL_FRICTION`; pairs multiply).
    #[serde(default = "default_friction")]
    pub friction: f64,
    /// Force limit of each finger's motor, N (default 10, `FINGER_FORCE`).
    #[serde(default = "default_force")]
    pub finger_force_n: f64,
    /// Speed limit of each finger, m/s (default 0.1, `FINGER_MAX_VEL`).
    #[serde(default = "default_max_vel")]
    pub finger_max_speed_mps: f64,
    /// Position gain: commanded speed = gain · error / dt, clamped (default 0.1, Bullet's
    /// default `positionGain`).
    #[serde(default = "default_gain")]
    pub position_gain: f64,
}

fn default_friction() -> f64 {
    1.0
}
fn default_force() -> f64 {
    10.0
}
fn default_max_vel() -> f64 {
    0.1
}
fn default_gain() -> f64 {
    0.1
}

impl Default for GripperDrive {
    fn default() -> Self {
        GripperDrive {
            friction: default_friction(),
            finger_force_n: default_force(),
            finger_max_speed_mps: default_max_vel(),
            position_gain: default_gain(),
        }
    }
}

/// Which physics model of the gripper a stage simulates.
///
/// The default is decided by measurement against PyBullet driving the same URDF with gear
/// constraints (`benches/replay_pybullet_robotiq.py`), on the reference scene (plane, the
/// reference tube) and the same commands: of 2,048 random trials PyBullet's 2F-85 lifts the
/// tube in 10.6 %, the articulated model in 14.7 % and the pads in 19.9 %; the articulated
/// model agrees with PyBullet's outcome on 93.1 % of the trials (and finds 188 of its 217
/// successes), the pads on 83.3 % (141 of 217). On 256 antipodal proposals all three lift
/// 93–98 % and agree on 93–94 %.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum GripperModel {
    /// Two box pads on prismatic joints, with the URDF's dimensions mapped to them (see
    /// [`GripperGeometry::from_urdf`]): level pads as wide as the finger's widest part, so
    /// more grasps hold than on the real fingers.
    Pads,
    /// The URDF's own links, joints and collision meshes (a hull per mesh), the loops closed
    /// by pins and the coupled sides by a gear (see [`crate::linkage`]). A gripper given by
    /// its dimensions (`reference`, `custom`) has no linkage: it is its two pads either way.
    #[default]
    Articulated,
}

impl GripperModel {
    pub fn as_str(self) -> &'static str {
        match self {
            GripperModel::Pads => "pads",
            GripperModel::Articulated => "articulated",
        }
    }
}

/// A gripper ready to be built in worlds: its dimensions, and its linkage when the model is
/// articulated.
#[derive(Debug, Clone)]
pub struct Gripper {
    pub geometry: GripperGeometry,
    pub linkage: Option<Arc<Linkage>>,
    /// How rapier simulates the linkage (the articulated model only).
    pub linkage_joints: LinkageJoints,
}

/// How the articulated model's joints are simulated in rapier. Chosen by measurement on
/// 2,048 random reference trials replayed in PyBullet driving the same URDF
/// (`examples/agreement_export_robotiq.rs`, z-limit for the closing fingertips): PyBullet
/// lifts 22.8 %; `ImpulseLoops` 23.0 %, agreeing on 95.6 % (finding 424 of PyBullet's 466
/// successes); `Multibody` 17.6 % at 50 substeps and 16.2 % at 4, agreeing on 92.5 % and
/// 91.6 % (337 and 312). The multibody is 2.0× faster on the realistic scenes (27.4 against
/// 13.8 trials/s exact, 4 substeps against the impulse joints' 50; `grasp bench models`), but
/// its grasps hold less: a tube taken near one end
/// pivots out between its pads where both other engines carry it. Not the friction model:
/// rapier solves multibody contacts with per-point Coulomb friction where its rigid-body
/// contacts add a twist constraint, but the impulse model under `FrictionModel::Coulomb` still
/// agrees with PyBullet on 94.6 % (1,024 of the trials above; 94.9 % with the twist). What
/// differs visibly is the squeeze: the exact couplings press the pads 1 mm into the tube,
/// where the impulse joints yield 2.5 mm. So the impulse joints are the default
/// and the multibody is kept for the bench (`grasp bench models`) until it holds as well.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LinkageJoints {
    /// Every link a free rigid body: the tree's joints and the loops' pins as impulse joints,
    /// the sides geared through their motors.
    #[default]
    ImpulseLoops,
    /// One reduced-coordinate multibody (rapier's Featherstone articulation): the tree's
    /// joints exact by construction, every mimic joint a coupling of its coordinate to the
    /// actuated joint's (`q = multiplier·q_actuated + offset`, as PyBullet's gear
    /// constraints), which also keeps the four-bar loops closed; the palm is the free root,
    /// heavy and its velocity prescribed every step, so the links' velocities carry its
    /// motion. Runs [`crate::trial::MULTIBODY_SUBSTEPS`] substeps by default.
    Multibody,
}

impl From<&Gripper> for Gripper {
    fn from(g: &Gripper) -> Gripper {
        g.clone()
    }
}

impl From<GripperGeometry> for Gripper {
    fn from(geometry: GripperGeometry) -> Gripper {
        Gripper {
            geometry,
            linkage: None,
            linkage_joints: LinkageJoints::default(),
        }
    }
}

impl Gripper {
    pub fn model(&self) -> GripperModel {
        if self.linkage.is_some() {
            GripperModel::Articulated
        } else {
            GripperModel::Pads
        }
    }
}

impl GripperSpec {
    /// The gripper in `model`, reading the URDF when there is one (paths against
    /// `base_dir`).
    pub fn build(&self, base_dir: &Path, model: GripperModel) -> Result<Gripper, GripperError> {
        let geometry = self.geometry(base_dir)?;
        match model {
            GripperModel::Pads => Ok(geometry.into()),
            GripperModel::Articulated => {
                let GripperSpec::Urdf(p) = self else {
                    // Dimensions only: the two pads are the gripper.
                    return Ok(geometry.into());
                };
                let lk = Linkage::from_urdf(&base_dir.join(p))?;
                // The trial's heights and openings come from the same description.
                let (open, _) = lk.opening_range_m();
                Ok(Gripper {
                    geometry: GripperGeometry {
                        max_opening_m: open,
                        ..geometry
                    },
                    linkage: Some(Arc::new(lk)),
                    linkage_joints: LinkageJoints::default(),
                })
            }
        }
    }
}

/// How the fingers are driven.
#[derive(Debug, Clone)]
enum Drive {
    /// The two-pad model: one prismatic joint per pad.
    Pads { joints: [ImpulseJointHandle; 2] },
    /// The articulated model: a joint per linkage joint (same order), the linkage's bodies.
    Linkage {
        linkage: Arc<Linkage>,
        bodies: Vec<RigidBodyHandle>,
        joints: JointHandles,
        /// Joint frames in the parent and the child body (x along the joint axis).
        frames: Vec<(Pose, Pose)>,
    },
}

/// The articulated model's joints in the world (see [`LinkageJoints`]).
#[derive(Debug, Clone)]
enum JointHandles {
    /// One impulse joint per linkage joint (same order).
    Impulse(Vec<ImpulseJointHandle>),
    /// The multibody: every linkage joint is the joint of its child body's link.
    Multibody,
}

/// The gripper's handles in a world.
#[derive(Debug, Clone)]
pub struct GripperBodies {
    pub palm: RigidBodyHandle,
    /// The bodies holding the left (+x) and right (−x) pads.
    pub fingers: [RigidBodyHandle; 2],
    /// Every dynamic body of the gripper (the fingers included).
    pub moving: Vec<RigidBodyHandle>,
    /// The colliders of each pad's body.
    pub finger_colliders: [Vec<ColliderHandle>; 2],
    /// Every collider of the gripper (palm, links, pads).
    pub colliders: Vec<ColliderHandle>,
    pub geometry: GripperGeometry,
    pub drive: GripperDrive,
    model: Drive,
}

/// The gripper's collision group: it does not collide with itself.
fn groups() -> InteractionGroups {
    InteractionGroups::new(Group::GROUP_32, !Group::GROUP_32, InteractionTestMode::And)
}

fn material(b: ColliderBuilder, friction: f64) -> ColliderBuilder {
    b.friction(friction as f32)
        .restitution(0.0)
        .friction_combine_rule(CoefficientCombineRule::Multiply)
        .restitution_combine_rule(CoefficientCombineRule::Multiply)
        .collision_groups(groups())
        .active_collision_types(ActiveCollisionTypes::all())
}

/// A convex part as a collider (its hull), massless: the body's mass comes from the URDF.
fn hull_collider(points: &[grasp_sim::math::DVec3], friction: f64) -> Option<ColliderBuilder> {
    let pts: Vec<Vec3> = points.iter().map(|p| p.as_vec3()).collect();
    ColliderBuilder::convex_hull(&pts).map(|b| material(b.density(0.0), friction))
}

/// Joint coordinate from the two bodies' poses and the joint's frames in them: the angle
/// about (revolute) or the offset along (prismatic) the frames' shared x axis.
fn joint_coordinate(parent: &Pose, child: &Pose, frames: &(Pose, Pose), kind: JointKind) -> f32 {
    let rel = (*parent * frames.0).inverse() * (*child * frames.1);
    match kind {
        JointKind::Revolute => {
            let mut q = rel.rotation;
            if q.w < 0.0 {
                q = -q;
            }
            2.0 * q.x.atan2(q.w)
        }
        JointKind::Prismatic => rel.translation.x,
    }
}

/// Index of a one-axis joint's coordinate in rapier's multibody coordinates (translation
/// along x, rotation about x: the joint frames put the axis on x).
fn coordinate_axis(kind: JointKind) -> usize {
    match kind {
        JointKind::Prismatic => 0,
        JointKind::Revolute => 3,
    }
}

/// The multibody `body` is a link of, and that link's id in it.
fn multibody_of(
    joints: &mut MultibodyJointSet,
    body: RigidBodyHandle,
) -> Option<(&mut Multibody, usize)> {
    let link = *joints.rigid_body_link(body)?;
    Some((joints.get_multibody_mut(link.multibody)?, link.id))
}

/// Mass and inertia of the articulated multibody's palm. Its root is free: rapier 0.36's
/// kinematic multibody joints break the joint limits, motors and couplings of the other links
/// (their constraints solve against a mass matrix that leaves the kinematic degrees of
/// freedom out: "LU solve matrix dimension mismatch"), and a kinematic root body passes no
/// velocity to its links, so pads moved that way carry nothing. A palm this heavy, its velocity
/// prescribed every step, moves as commanded (within 0.1 mm) whatever the 7–40 g links and the
/// object push back; 1,000 kg made the f32 mass matrix too ill-conditioned to solve, 1 kg let
/// the contacts lift the palm 0.4 mm.
const MULTIBODY_PALM_KG: f32 = 50.0;
const MULTIBODY_PALM_KGM2: f32 = 0.2;

/// Sets the multibody's palm (its free root) moving to `position_m` with yaw `yaw_rad` over
/// the next step; the links' velocities then carry the palm's motion into their contacts.
fn move_multibody_palm(
    world: &mut PhysicsWorld,
    palm: RigidBodyHandle,
    position_m: Vec3,
    yaw_rad: f32,
) {
    let dt = world.integration_parameters.dt;
    let Some(rb) = world.bodies.get(palm) else {
        return;
    };
    let lin = (position_m - rb.translation()) / dt;
    let ang = (Quat::from_rotation_z(yaw_rad) * rb.rotation().inverse()).to_scaled_axis() / dt;
    set_multibody_palm_velocity(&mut world.multibody_joints, palm, lin, ang, false);
}

/// Sets the multibody's palm (its free root: three linear, then three angular degrees of
/// freedom) to `lin`, `ang`; with `links_at_rest`, every joint's velocity to zero as well.
fn set_multibody_palm_velocity(
    joints: &mut MultibodyJointSet,
    palm: RigidBodyHandle,
    lin: Vec3,
    ang: Vec3,
    links_at_rest: bool,
) {
    if let Some((mb, id)) = multibody_of(joints, palm)
        && let Some(aid) = mb
            .link(id)
            .map(rapier3d::dynamics::MultibodyLink::assembly_id)
    {
        let mut v = mb.generalized_velocity_mut();
        if links_at_rest {
            v.fill(0.0);
        }
        for i in 0..3 {
            v[aid + i] = lin[i];
            v[aid + 3 + i] = ang[i];
        }
    }
}

/// Poses the multibody: the palm at `position_m` with yaw `yaw_rad`, every linkage joint at
/// `q` (in [`Linkage::joints`] order, each the joint of `bodies[child]`'s link), at rest.
fn pose_multibody(
    world: &mut PhysicsWorld,
    palm: RigidBodyHandle,
    linkage: &Linkage,
    bodies: &[RigidBodyHandle],
    position_m: Vec3,
    yaw_rad: f32,
    q: &[f64],
) {
    if let Some(rb) = world.bodies.get_mut(palm) {
        rb.set_position(
            Pose::from_parts(position_m, Quat::from_rotation_z(yaw_rad)),
            true,
        );
    }
    let ids: Vec<Option<usize>> = linkage
        .joints
        .iter()
        .map(|j| {
            world
                .multibody_joints
                .rigid_body_link(bodies[j.child])
                .map(|l| l.id)
        })
        .collect();
    let Some((mb, _)) = multibody_of(&mut world.multibody_joints, palm) else {
        return;
    };
    let mut disp = vec![0.0f32; mb.ndofs()];
    for ((j, q), id) in linkage.joints.iter().zip(q).zip(&ids) {
        if let Some(link) = id.and_then(|id| mb.link(id)) {
            disp[link.assembly_id()] = *q as f32 - link.joint().coords()[coordinate_axis(j.kind)];
        }
    }
    mb.apply_displacements(&disp);
    mb.generalized_velocity_mut().fill(0.0);
    // The root (free) takes the palm's pose.
    mb.forward_kinematics(&world.bodies, true);
    mb.update_rigid_bodies(&mut world.bodies, false);
}

impl GripperBodies {
    /// Adds the gripper to `world` at `position_m` with yaw `yaw_rad`, fingers at
    /// `opening_m`.
    pub fn add(
        world: &mut PhysicsWorld,
        gripper: &Gripper,
        drive: GripperDrive,
        position_m: Vec3,
        yaw_rad: f32,
        opening_m: f32,
    ) -> GripperBodies {
        match &gripper.linkage {
            None => Self::add_pads(
                world,
                gripper.geometry,
                drive,
                position_m,
                yaw_rad,
                opening_m,
            ),
            Some(lk) => Self::add_linkage(
                world,
                gripper.geometry,
                lk,
                gripper.linkage_joints,
                drive,
                position_m,
                yaw_rad,
                opening_m,
            ),
        }
    }

    fn add_pads(
        world: &mut PhysicsWorld,
        geometry: GripperGeometry,
        drive: GripperDrive,
        position_m: Vec3,
        yaw_rad: f32,
        opening_m: f32,
    ) -> GripperBodies {
        let g = geometry;
        let rot = Quat::from_rotation_z(yaw_rad);
        let palm = world.insert_body(
            RigidBodyBuilder::kinematic_position_based().pose(Pose::from_parts(position_m, rot)),
        );
        let ph = g.palm_half_m.map(|v| v as f32);
        let palm_collider = world.insert_collider(
            material(ColliderBuilder::cuboid(ph[0], ph[1], ph[2]), drive.friction),
            Some(palm),
        );
        let q = (opening_m / 2.0).clamp(0.0, (g.max_opening_m / 2.0) as f32);
        let (t, d, l) = (
            g.pad_thickness_m as f32,
            g.pad_depth_m as f32,
            g.pad_length_m as f32,
        );
        let zc = g.pad_centre_z_m() as f32;
        let mut fingers = [palm; 2];
        let mut joints = [ImpulseJointHandle::invalid(); 2];
        let mut finger_colliders = [palm_collider; 2];
        for (k, sign) in [1.0f32, -1.0].into_iter().enumerate() {
            // The finger's frame: on its pad's inner face at the pad's mid-height (see
            // `pad_centre_z_m`), so the joint acts where the pad's contact forces do.
            let local = Vec3::new(sign * q, 0.0, zc);
            let body = world.insert_body(
                RigidBodyBuilder::dynamic()
                    .pose(Pose::from_parts(position_m + rot * local, rot))
                    .can_sleep(false)
                    // The palm never turns during a trial (its yaw is set once, at the
                    // teleport), so a finger rigidly guided by it keeps its orientation: locking
                    // the rotations is exact, and it spares the joint its three angular rows,
                    // which the 50 Gauss–Seidel iterations per step solve 50 times each (the
                    // joint rows were half of a trial's time, 7 rows per finger; now 4).
                    .lock_rotations(),
            );
            let c = world.insert_collider(
                material(
                    ColliderBuilder::cuboid(t / 2.0, d / 2.0, l / 2.0)
                        .translation(Vec3::new(sign * t / 2.0, 0.0, 0.0))
                        .density(g.finger_mass_kg as f32 / (t * d * l)),
                    drive.friction,
                ),
                Some(body),
            );
            // A prismatic joint along the palm's local ±x whose angular part the locked
            // rotations above already enforce: the two cross-axis translations locked, the
            // axis limited and motorised.
            let joint = GenericJointBuilder::new(JointAxesMask::LIN_Y | JointAxesMask::LIN_Z)
                .local_axis1(Vec3::new(sign, 0.0, 0.0))
                .local_axis2(Vec3::new(sign, 0.0, 0.0))
                .local_anchor1(Vec3::new(0.0, 0.0, zc))
                .local_anchor2(Vec3::ZERO)
                .limits(JointAxis::LinX, [0.0, (g.max_opening_m / 2.0) as f32])
                .motor_model(JointAxis::LinX, MotorModel::ForceBased)
                .motor_velocity(JointAxis::LinX, 0.0, 1.0e3)
                .motor_max_force(JointAxis::LinX, drive.finger_force_n as f32)
                .contacts_enabled(false);
            // The joint coordinate is the distance of the finger frame (its pad's inner
            // face) from the palm's centre line. Anchoring it at the pad, not at the palm
            // centre, matters for long fingers: with the anchor `tip_offset` above a light
            // pad, the pad's contact forces act through a long lever on a tiny rotational
            // inertia (the Robotiq's 7 g pad 0.09 m below the palm: an effective mass at the
            // anchor ~50× below the pad's), which a single-step PGS solve cannot converge,
            // and the pads rotate off the object during the lift. The palm is kinematic, so
            // where the anchor sits along the rigid finger changes only the conditioning.
            let j = world.insert_impulse_joint(palm, body, joint);
            fingers[k] = body;
            joints[k] = j;
            finger_colliders[k] = c;
        }
        GripperBodies {
            palm,
            fingers,
            moving: fingers.to_vec(),
            finger_colliders: finger_colliders.map(|c| vec![c]),
            colliders: vec![palm_collider, finger_colliders[0], finger_colliders[1]],
            geometry,
            drive,
            model: Drive::Pads { joints },
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn add_linkage(
        world: &mut PhysicsWorld,
        geometry: GripperGeometry,
        lk: &Arc<Linkage>,
        solver: LinkageJoints,
        drive: GripperDrive,
        position_m: Vec3,
        yaw_rad: f32,
        opening_m: f32,
    ) -> GripperBodies {
        let multibody = solver == LinkageJoints::Multibody;
        let palm_pose = Pose::from_parts(position_m, Quat::from_rotation_z(yaw_rad));
        let palm = world.insert_body(if multibody {
            // The multibody's free root, its velocity prescribed (see MULTIBODY_PALM_KG).
            RigidBodyBuilder::dynamic()
                .pose(palm_pose)
                .can_sleep(false)
                .gravity_scale(0.0)
                .additional_mass_properties(MassProperties::new(
                    Vec3::ZERO,
                    MULTIBODY_PALM_KG,
                    Vec3::splat(MULTIBODY_PALM_KGM2),
                ))
        } else {
            RigidBodyBuilder::kinematic_position_based().pose(palm_pose)
        });
        let mut colliders = Vec::new();
        for part in &lk.palm_parts {
            if let Some(b) = hull_collider(part, drive.friction) {
                colliders.push(world.insert_collider(b, Some(palm)));
            }
        }
        let s = lk.s_for_opening(f64::from(opening_m));
        let poses = lk.body_poses(s);
        let mut bodies = Vec::new();
        let mut body_colliders = Vec::new();
        for (b, pose) in lk.bodies.iter().zip(&poses) {
            let mp = MassProperties::with_inertia_matrix(
                b.com_m.as_vec3(),
                b.mass_kg as f32,
                b.inertia_kgm2.as_mat3(),
            );
            let h = world.insert_body(
                RigidBodyBuilder::dynamic()
                    .pose(palm_pose * pose.to_pose())
                    .can_sleep(false)
                    .additional_mass_properties(mp),
            );
            let mut cs = Vec::new();
            for part in &b.parts {
                if let Some(c) = hull_collider(part, drive.friction) {
                    cs.push(world.insert_collider(c, Some(h)));
                }
            }
            colliders.extend(&cs);
            body_colliders.push(cs);
            bodies.push(h);
        }
        let mut joints = Vec::new();
        let mut frames = Vec::new();
        for j in &lk.joints {
            let f1 = j.parent_from_joint.then(j.align()).to_pose();
            let f2 = j.align().to_pose();
            let (axis, locked) = match j.kind {
                JointKind::Revolute => (JointAxis::AngX, JointAxesMask::LOCKED_REVOLUTE_AXES),
                JointKind::Prismatic => (JointAxis::LinX, JointAxesMask::LOCKED_PRISMATIC_AXES),
            };
            let mut jb = GenericJointBuilder::new(locked)
                .local_frame1(f1)
                .local_frame2(f2)
                .contacts_enabled(false);
            // A multibody's mimic joints follow by their couplings: only the actuated drive.
            let motorised = if multibody {
                j.role == JointRole::Actuated
            } else {
                j.role != JointRole::Loop
            };
            if motorised {
                jb = jb
                    .motor_model(axis, MotorModel::ForceBased)
                    .motor_velocity(axis, 0.0, 1.0e3)
                    .motor_max_force(axis, drive.finger_force_n as f32);
            }
            if j.role == JointRole::Actuated {
                jb = jb.limits(axis, [j.limits[0] as f32, j.limits[1] as f32]);
            }
            let parent = j.parent.map_or(palm, |p| bodies[p]);
            if multibody {
                world
                    .multibody_joints
                    .insert(parent, bodies[j.child], jb, true);
            } else {
                joints.push(world.insert_impulse_joint(parent, bodies[j.child], jb));
            }
            frames.push((f1, f2));
        }
        if multibody {
            // Every mimic joint coupled to its actuated joint: the gears, and the loops.
            let link_of = |w: &PhysicsWorld, b: RigidBodyHandle| {
                w.multibody_joints.rigid_body_link(b).copied()
            };
            let couplings: Vec<MultibodyDofCoupling> = lk
                .joints
                .iter()
                .filter(|j| j.role != JointRole::Actuated)
                .filter_map(|j| {
                    let src = &lk.joints[j.source];
                    let l1 = link_of(world, bodies[src.child])?;
                    let l2 = link_of(world, bodies[j.child])?;
                    // Owned by the mimic joint's link (one coupling per owner): q_a = (q − offset) / multiplier.
                    Some(MultibodyDofCoupling {
                        link1: l2.id,
                        dof1: 0,
                        axis1: coordinate_axis(j.kind),
                        link2: l1.id,
                        dof2: 0,
                        axis2: coordinate_axis(src.kind),
                        coeff: (1.0 / j.multiplier) as f32,
                        offset: (-j.offset / j.multiplier) as f32,
                    })
                })
                .collect();
            if let Some(l) = link_of(world, palm)
                && let Some(mb) = world.multibody_joints.get_multibody_mut(l.multibody)
            {
                for c in couplings {
                    mb.add_dof_coupling(c);
                }
                // rapier gives every angular degree of freedom a default damping of
                // 0.1 N·m·s/rad; the URDF's joints have none, as in the impulse model and in
                // PyBullet (with it, the coupled linkage closed at 40 % of the drive's speed).
                mb.damping_mut().fill(0.0);
            }
        }
        for c in lk.closures.iter().filter(|_| !multibody) {
            // A pin: the anchors coincide across the axis; along it the tree's joints hold.
            let align = |axis: grasp_sim::math::DVec3, at: grasp_sim::math::DVec3| {
                Tf {
                    r: grasp_sim::math::DMat3::from_quat(
                        grasp_sim::math::DQuat::from_rotation_arc(
                            grasp_sim::math::DVec3::X,
                            axis.normalize(),
                        ),
                    ),
                    t: at,
                }
                .to_pose()
            };
            let jb = GenericJointBuilder::new(JointAxesMask::LIN_Y | JointAxesMask::LIN_Z)
                .local_frame1(align(c.axis_a, c.anchor_a))
                .local_frame2(align(c.axis_b, c.anchor_b))
                .contacts_enabled(false);
            world.insert_impulse_joint(bodies[c.a], bodies[c.b], jb);
        }
        let fingers = lk.pads.map(|(b, _)| bodies[b]);
        let finger_colliders = lk.pads.map(|(b, _)| body_colliders[b].clone());
        let g = GripperBodies {
            palm,
            fingers,
            moving: bodies.clone(),
            finger_colliders,
            colliders,
            geometry,
            drive,
            model: Drive::Linkage {
                linkage: lk.clone(),
                bodies,
                joints: if multibody {
                    JointHandles::Multibody
                } else {
                    JointHandles::Impulse(joints)
                },
                frames,
            },
        };
        if multibody {
            // The multibody placed its links at zero coordinates: pose it.
            g.teleport(world, position_m, yaw_rad, opening_m);
        }
        g
    }

    /// The physics model.
    pub fn model(&self) -> GripperModel {
        match self.model {
            Drive::Pads { .. } => GripperModel::Pads,
            Drive::Linkage { .. } => GripperModel::Articulated,
        }
    }

    /// How the articulated model's joints are simulated (`None` for the pads).
    pub fn linkage_joints(&self) -> Option<LinkageJoints> {
        match &self.model {
            Drive::Pads { .. } => None,
            Drive::Linkage {
                joints: JointHandles::Impulse(_),
                ..
            } => Some(LinkageJoints::ImpulseLoops),
            Drive::Linkage {
                joints: JointHandles::Multibody,
                ..
            } => Some(LinkageJoints::Multibody),
        }
    }

    /// Joint coordinate of finger `k` (its pad's inner face from the centre line), metres.
    pub fn finger_q(&self, world: &PhysicsWorld, k: usize) -> f32 {
        let palm = &world.bodies[self.palm];
        let sign = if k == 0 { 1.0 } else { -1.0 };
        match &self.model {
            Drive::Pads { .. } => {
                let f = &world.bodies[self.fingers[k]];
                let axis = *palm.rotation() * Vec3::X * sign;
                (f.translation() - palm.translation()).dot(axis)
            }
            Drive::Linkage { linkage, .. } => {
                let (_, p) = linkage.pads[k];
                let f = &world.bodies[self.fingers[k]];
                let world_p = *f.position() * p.as_vec3();
                (palm.position().inverse() * world_p).x * sign
            }
        }
    }

    /// The opening between the pads, metres.
    pub fn opening_m(&self, world: &PhysicsWorld) -> f32 {
        self.finger_q(world, 0) + self.finger_q(world, 1)
    }

    /// The opening of the fingers shut on nothing, metres (0 for the pads; the linkage's
    /// smallest).
    pub fn shut_opening_m(&self) -> f32 {
        match &self.model {
            Drive::Pads { .. } => 0.0,
            Drive::Linkage { linkage, .. } => linkage.opening_range_m().1.max(0.0) as f32,
        }
    }

    /// Palm origin to the fingertips along −z with the fingers at `opening_m`, metres: the
    /// geometry's `tip_offset_m` for the level pads; for the articulated model that plus how
    /// far its pads have swung down from fully open (about 10 mm at a 30 mm opening on the
    /// 2F-85), so that a trial's heights are the fingertips' as they are.
    pub fn tip_offset_at_m(&self, opening_m: f64) -> f64 {
        match &self.model {
            Drive::Pads { .. } => self.geometry.tip_offset_m,
            Drive::Linkage { linkage, .. } => {
                self.geometry.tip_offset_m + linkage.pad_drop_at_m(linkage.s_for_opening(opening_m))
            }
        }
    }

    /// The most the fingertips still move down (away from the palm) as the fingers close from
    /// `opening_m`, metres: 0 for the pads (they slide level), the rest of the linkage's arc
    /// for the articulated model.
    pub fn close_drop_m(&self, opening_m: f64) -> f32 {
        match &self.model {
            Drive::Pads { .. } => 0.0,
            Drive::Linkage { linkage, .. } => {
                linkage.further_drop_m(linkage.s_for_opening(opening_m)) as f32
            }
        }
    }

    /// Sets the fingers' motors towards `target_q` (each pad's distance from the centre
    /// line), with the speed and force limits. Call once per step.
    ///
    /// The articulated model drives its actuated joint at the angular speed and torque that
    /// give the pads the drive's speed and force limits through the linkage at its current
    /// angle (so both models close with the same pad force), and couples each geared joint
    /// to it both ways: the follower's speed is the actuator's times the mimic multiplier
    /// plus a correction of the mismatch, and the actuator slows by the same mismatch, so a
    /// blocked side holds the other back as a gear does (rapier has no joint-to-joint
    /// constraint; the coupling acts through the two motors, a step behind).
    pub fn drive_fingers(&self, world: &mut PhysicsWorld, target_q: f32) {
        // Share of a geared joint's mismatch each of its two motors corrects per step.
        const COUPLING: f32 = 0.25;
        let dt = world.integration_parameters.dt;
        let d = self.drive;
        match &self.model {
            Drive::Pads { joints } => {
                for (k, joint) in joints.iter().enumerate() {
                    let q = self.finger_q(world, k);
                    let v = (d.position_gain as f32 * (target_q - q) / dt).clamp(
                        -d.finger_max_speed_mps as f32,
                        d.finger_max_speed_mps as f32,
                    );
                    if let Some(j) = world.impulse_joints.get_mut(*joint, false) {
                        j.data.set_motor_velocity(JointAxis::LinX, v, 1.0e3);
                    }
                }
            }
            Drive::Linkage {
                linkage,
                bodies,
                joints,
                ..
            } => {
                let q = self.joint_coordinates(world);
                // Actuation now and its target.
                let s_of = |k: usize| {
                    let l = linkage.joints[k].limits;
                    (f64::from(q[k]) - l[0]) / (l[1] - l[0])
                };
                let act: Vec<usize> = (0..q.len())
                    .filter(|k| linkage.joints[*k].role == JointRole::Actuated)
                    .collect();
                let s_now = act.iter().map(|k| s_of(*k)).sum::<f64>() / act.len().max(1) as f64;
                let s_target = linkage.s_for_opening(2.0 * f64::from(target_q));
                let rate = linkage.opening_rate(s_now.clamp(0.0, 1.0)).max(1e-4);
                // Mismatch of each geared joint, in its actuator's units.
                let mut slow = vec![0.0f32; q.len()];
                let mut speed = vec![0.0f32; q.len()];
                let mut torque = vec![0.0f32; q.len()];
                for &k in &act {
                    let j = &linkage.joints[k];
                    let range = j.limits[1] - j.limits[0];
                    // Pad travel per unit of this joint.
                    let jac = (rate / (2.0 * range)) as f32;
                    let v_max = d.finger_max_speed_mps as f32 / jac;
                    let target = (j.limits[0] + s_target * range) as f32;
                    speed[k] = (d.position_gain as f32 * (target - q[k]) / dt).clamp(-v_max, v_max);
                    torque[k] = d.finger_force_n as f32 * jac;
                }
                for (k, j) in linkage.joints.iter().enumerate() {
                    if j.role != JointRole::Servo {
                        continue;
                    }
                    let src = j.source;
                    let m = j.multiplier as f32;
                    let want = m * q[src] + j.offset as f32;
                    let err = q[k] - want;
                    speed[k] = m * speed[src] - COUPLING * err / dt;
                    torque[k] = torque[src] * m.abs();
                    if m.abs() > 1e-6 {
                        slow[src] += COUPLING * err / m / dt;
                    }
                }
                for (k, j) in linkage.joints.iter().enumerate() {
                    if j.role == JointRole::Loop {
                        continue;
                    }
                    let axis = match j.kind {
                        JointKind::Revolute => JointAxis::AngX,
                        JointKind::Prismatic => JointAxis::LinX,
                    };
                    let v = speed[k]
                        + if j.role == JointRole::Actuated {
                            slow[k]
                        } else {
                            0.0
                        };
                    match joints {
                        JointHandles::Impulse(joints) => {
                            if let Some(h) = world.impulse_joints.get_mut(joints[k], false) {
                                h.data.set_motor_velocity(axis, v, 1.0e3);
                                h.data.set_motor_max_force(axis, torque[k]);
                            }
                        }
                        // The couplings move the mimic joints: only the actuated ones drive.
                        JointHandles::Multibody => {
                            if j.role == JointRole::Actuated
                                && let Some((mb, id)) =
                                    multibody_of(&mut world.multibody_joints, bodies[j.child])
                                && let Some(link) = mb.link_mut(id)
                            {
                                link.joint.data.set_motor_velocity(axis, v, 1.0e3);
                                link.joint.data.set_motor_max_force(axis, torque[k]);
                            }
                        }
                    }
                }
            }
        }
    }

    /// The articulated model's joint coordinates (in [`Linkage::joints`] order, rad or m),
    /// measured from the bodies' poses; empty for the pads.
    pub fn joint_coordinates(&self, world: &PhysicsWorld) -> Vec<f32> {
        let Drive::Linkage {
            linkage,
            bodies,
            frames,
            ..
        } = &self.model
        else {
            return Vec::new();
        };
        let palm = *world.bodies[self.palm].position();
        let pose = |b: Option<usize>| b.map_or(palm, |b| *world.bodies[bodies[b]].position());
        linkage
            .joints
            .iter()
            .zip(frames)
            .map(|(j, f)| joint_coordinate(&pose(j.parent), &pose(Some(j.child)), f, j.kind))
            .collect()
    }

    /// Sets every moving body's velocity (the fingers moving with the palm).
    pub fn set_moving_velocity(&self, world: &mut PhysicsWorld, v: Vec3) {
        if self.linkage_joints() == Some(LinkageJoints::Multibody) {
            set_multibody_palm_velocity(
                &mut world.multibody_joints,
                self.palm,
                v,
                Vec3::ZERO,
                true,
            );
            return;
        }
        for b in &self.moving {
            if let Some(b) = world.bodies.get_mut(*b) {
                b.set_linvel(v, true);
                b.set_angvel(Vec3::ZERO, true);
            }
        }
    }

    /// Teleports the palm (and the fingers with it, at `opening_m`), at rest.
    pub fn teleport(
        &self,
        world: &mut PhysicsWorld,
        position_m: Vec3,
        yaw_rad: f32,
        opening_m: f32,
    ) {
        if let Drive::Linkage {
            linkage,
            bodies,
            joints: JointHandles::Multibody,
            ..
        } = &self.model
        {
            let q = linkage.joint_values(linkage.s_for_opening(f64::from(opening_m)));
            pose_multibody(world, self.palm, linkage, bodies, position_m, yaw_rad, &q);
            return;
        }
        let rot = Quat::from_rotation_z(yaw_rad);
        let pose = Pose::from_parts(position_m, rot);
        if let Some(p) = world.bodies.get_mut(self.palm) {
            p.set_position(pose, true);
            p.set_next_kinematic_position(pose);
        }
        let mut place = |h: RigidBodyHandle, p: Pose| {
            if let Some(f) = world.bodies.get_mut(h) {
                f.set_position(p, true);
                f.set_linvel(Vec3::ZERO, true);
                f.set_angvel(Vec3::ZERO, true);
            }
        };
        match &self.model {
            Drive::Pads { .. } => {
                let q = (opening_m / 2.0).clamp(0.0, (self.geometry.max_opening_m / 2.0) as f32);
                let zc = self.geometry.pad_centre_z_m() as f32;
                for (k, sign) in [1.0f32, -1.0].into_iter().enumerate() {
                    place(
                        self.fingers[k],
                        Pose::from_parts(position_m + rot * Vec3::new(sign * q, 0.0, zc), rot),
                    );
                }
            }
            Drive::Linkage {
                linkage, bodies, ..
            } => {
                let s = linkage.s_for_opening(f64::from(opening_m));
                for (h, p) in bodies.iter().zip(linkage.body_poses(s)) {
                    place(*h, pose * p.to_pose());
                }
            }
        }
    }

    /// Moves the palm to `position_m` (yaw `yaw_rad`) over the next step.
    pub fn move_palm(&self, world: &mut PhysicsWorld, position_m: Vec3, yaw_rad: f32) {
        if self.linkage_joints() == Some(LinkageJoints::Multibody) {
            move_multibody_palm(world, self.palm, position_m, yaw_rad);
            return;
        }
        if let Some(p) = world.bodies.get_mut(self.palm) {
            p.set_next_kinematic_position(Pose::from_parts(
                position_m,
                Quat::from_rotation_z(yaw_rad),
            ));
        }
    }

    /// Whether collider `c` touches anything (a manifold point closer than `tolerance_m`),
    /// or, with `other`, touches that body.
    pub fn touches(
        world: &PhysicsWorld,
        c: ColliderHandle,
        other: Option<RigidBodyHandle>,
        tolerance_m: f32,
    ) -> bool {
        world.narrow_phase.contact_pairs_with(c).any(|pair| {
            if let Some(body) = other {
                let other_c = if pair.collider1 == c {
                    pair.collider2
                } else {
                    pair.collider1
                };
                if world
                    .colliders
                    .get(other_c)
                    .and_then(rapier3d::geometry::Collider::parent)
                    != Some(body)
                {
                    return false;
                }
            }
            pair.rigid().is_some_and(|r| {
                r.manifolds
                    .iter()
                    .any(|m| m.points.iter().any(|p| p.dist <= tolerance_m))
            })
        })
    }

    /// Whether pad `k`'s body touches `body`.
    pub fn pad_touches(
        &self,
        world: &PhysicsWorld,
        k: usize,
        body: RigidBodyHandle,
        tolerance_m: f32,
    ) -> bool {
        self.finger_colliders[k]
            .iter()
            .any(|c| Self::touches(world, *c, Some(body), tolerance_m))
    }

    /// How far the gripper, at its current pose, can move straight down (world −z) before any
    /// of its colliders comes within `margin_m` of a collider outside the gripper: a shape
    /// cast of every collider of the gripper through the world's broad phase. `max_m` when
    /// nothing is in reach, 0 when something already is within the margin. Read after
    /// [`GripperBodies::teleport`] (it reads the bodies' poses, not the colliders', which
    /// the next step updates).
    pub fn free_travel_down_m(&self, world: &PhysicsWorld, max_m: f32, margin_m: f32) -> f32 {
        use rapier3d::parry::query::ShapeCastOptions;
        use rapier3d::pipeline::QueryFilter;
        let filter = QueryFilter {
            groups: Some(groups()),
            ..QueryFilter::default()
        };
        let options = ShapeCastOptions {
            max_time_of_impact: max_m,
            target_distance: margin_m,
            stop_at_penetration: true,
            compute_impact_geometry_on_penetration: false,
        };
        let qp = world.query_pipeline_with_filter(filter);
        let mut travel = max_m;
        for c in &self.colliders {
            let Some(col) = world.colliders.get(*c) else {
                return 0.0;
            };
            let Some(body) = col.parent().and_then(|b| world.bodies.get(b)) else {
                return 0.0;
            };
            let local = col.position_wrt_parent().copied().unwrap_or(Pose::IDENTITY);
            let pose = *body.position() * local;
            if let Some((_, hit)) = qp.cast_shape(&pose, -Vec3::Z, col.shape(), options) {
                travel = travel.min(hit.time_of_impact);
            }
        }
        travel.max(0.0)
    }

    /// Whether any part of the gripper touches `body`.
    pub fn touches_body(
        &self,
        world: &PhysicsWorld,
        body: RigidBodyHandle,
        tolerance_m: f32,
    ) -> bool {
        self.colliders
            .iter()
            .any(|c| Self::touches(world, *c, Some(body), tolerance_m))
    }

    /// Whether any part of the gripper touches anything.
    pub fn any_contact(&self, world: &PhysicsWorld, tolerance_m: f32) -> bool {
        self.colliders
            .iter()
            .any(|c| Self::touches(world, *c, None, tolerance_m))
    }

    /// Lowest point of the gripper's colliders, m.
    pub fn bottom_z_m(&self, world: &PhysicsWorld) -> f64 {
        self.colliders
            .iter()
            .filter_map(|c| world.colliders.get(*c))
            .map(|c| f64::from(c.compute_aabb().mins.z))
            .fold(f64::INFINITY, f64::min)
    }

    /// Every collider's world pose and part of the gripper (0 palm, 1 left pad's body, 2
    /// right pad's body, 3 another link), for rendering.
    pub fn parts(&self, world: &PhysicsWorld) -> Vec<(ColliderHandle, Pose, u8)> {
        self.colliders
            .iter()
            .filter_map(|c| {
                let col = world.colliders.get(*c)?;
                let b = col.parent()?;
                let pose = *world.bodies.get(b)?.position()
                    * col.position_wrt_parent().copied().unwrap_or(Pose::IDENTITY);
                let part = if b == self.palm {
                    0
                } else if b == self.fingers[0] {
                    1
                } else if b == self.fingers[1] {
                    2
                } else {
                    3
                };
                Some((*c, pose, part))
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reference_urdf_reads_as_the_built_in_reference() {
        // The anchors sit beside the sample data: `shared/anchors`.
        let Some(p) = grasp_io::sample_data::find("../anchors/gripper.urdf") else {
            return;
        };
        let g = GripperGeometry::from_urdf(&p).unwrap();
        let r = GripperGeometry::reference();
        assert!((g.max_opening_m - r.max_opening_m).abs() < 1e-9);
        assert!((g.tip_offset_m - r.tip_offset_m).abs() < 1e-9);
        assert!((g.pad_depth_m - r.pad_depth_m).abs() < 1e-9);
        assert!((g.pad_length_m - r.pad_length_m).abs() < 1e-9);
        assert!((g.palm_half_m[0] - r.palm_half_m[0]).abs() < 1e-9);
    }

    #[test]
    fn robotiq_maps_to_an_85_mm_two_pad_gripper() {
        let Some(p) =
            grasp_io::sample_data::find("gripper/pick-place-robot/urdf/robotiq_2f_85.urdf")
        else {
            return;
        };
        let g = GripperGeometry::from_urdf(&p).unwrap();
        g.validate().unwrap();
        // The 2F-85 opens 85 mm; its pads are about 22 mm wide and the fingertips about
        // 0.13–0.17 m from the base.
        assert!((0.07..0.10).contains(&g.max_opening_m), "{g:?}");
        assert!((0.01..0.04).contains(&g.pad_depth_m), "{g:?}");
        assert!((0.08..0.2).contains(&g.tip_offset_m), "{g:?}");
    }
}
