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

use rapier3d::prelude::{
    ActiveCollisionTypes, CoefficientCombineRule, ColliderBuilder, ColliderHandle,
    GenericJointBuilder, Group, ImpulseJointHandle, InteractionGroups, InteractionTestMode,
    JointAxesMask, JointAxis, MotorModel, PhysicsWorld, RigidBodyBuilder, RigidBodyHandle,
};
use serde::{Deserialize, Serialize};

use grasp_sim::math::{Quat, Vec3};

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

/// A rigid transform as (rotation, translation) in f64.
#[derive(Debug, Clone, Copy)]
struct Tf {
    r: grasp_sim::math::DMat3,
    t: grasp_sim::math::DVec3,
}

impl Tf {
    fn from_pose(p: &urdf_rs::Pose) -> Tf {
        use grasp_sim::math::{DMat3, DVec3};
        let (r, pch, y) = (p.rpy[0], p.rpy[1], p.rpy[2]);
        Tf {
            r: DMat3::from_rotation_z(y) * DMat3::from_rotation_y(pch) * DMat3::from_rotation_x(r),
            t: DVec3::new(p.xyz[0], p.xyz[1], p.xyz[2]),
        }
    }
    fn then(self, o: Tf) -> Tf {
        Tf {
            r: self.r * o.r,
            t: self.r * o.t + self.t,
        }
    }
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
    let mut tf = Tf {
        r: grasp_sim::math::DMat3::IDENTITY,
        t: grasp_sim::math::DVec3::ZERO,
    };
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

/// The collision-mesh vertices of a link in its own frame, metres (mesh `scale` applied).
fn link_points(
    path: &Path,
    l: &urdf_rs::Link,
) -> Result<Vec<grasp_sim::math::DVec3>, GripperError> {
    let mut out = Vec::new();
    for c in &l.collision {
        let urdf_rs::Geometry::Mesh { filename, scale } = &c.geometry else {
            continue;
        };
        let file = path
            .parent()
            .unwrap_or(Path::new("."))
            .join(filename.trim_start_matches("file://"));
        let err = |message: String| GripperError::Mesh {
            path: file.clone(),
            link: l.name.clone(),
            message,
        };
        let mut f = std::fs::File::open(&file).map_err(|e| err(e.to_string()))?;
        let mesh = stl_io::read_stl(&mut f).map_err(|e| err(e.to_string()))?;
        let s = scale.map_or([1.0; 3], |s| [s[0], s[1], s[2]]);
        let origin = Tf::from_pose(&c.origin);
        for v in &mesh.vertices {
            let p = grasp_sim::math::DVec3::new(
                f64::from(v[0]) * s[0],
                f64::from(v[1]) * s[1],
                f64::from(v[2]) * s[2],
            );
            out.push(origin.r * p + origin.t);
        }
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

/// The gripper's handles in a world.
#[derive(Debug, Clone, Copy)]
pub struct GripperBodies {
    pub palm: RigidBodyHandle,
    /// Left (+x) and right (−x) fingers.
    pub fingers: [RigidBodyHandle; 2],
    pub joints: [ImpulseJointHandle; 2],
    pub palm_collider: ColliderHandle,
    pub finger_colliders: [ColliderHandle; 2],
    pub geometry: GripperGeometry,
    pub drive: GripperDrive,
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

impl GripperBodies {
    /// Adds the gripper to `world` at `position_m` with yaw `yaw_rad`, fingers at
    /// `opening_m`.
    pub fn add(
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
            RigidBodyBuilder::kinematic_position_based()
                .pose(rapier3d::math::Pose::from_parts(position_m, rot)),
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
                    .pose(rapier3d::math::Pose::from_parts(
                        position_m + rot * local,
                        rot,
                    ))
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
            joints,
            palm_collider,
            finger_colliders,
            geometry,
            drive,
        }
    }

    /// Joint coordinate of finger `k` (its pad's inner face from the centre line), metres.
    pub fn finger_q(&self, world: &PhysicsWorld, k: usize) -> f32 {
        let palm = &world.bodies[self.palm];
        let f = &world.bodies[self.fingers[k]];
        let axis = *palm.rotation() * Vec3::X * if k == 0 { 1.0 } else { -1.0 };
        (f.translation() - palm.translation()).dot(axis)
    }

    /// The opening between the pads, metres.
    pub fn opening_m(&self, world: &PhysicsWorld) -> f32 {
        self.finger_q(world, 0) + self.finger_q(world, 1)
    }

    /// Sets both fingers' motors towards `target_q` (each pad's distance from the centre
    /// line), with the speed and force limits. Call once per step.
    pub fn drive_fingers(&self, world: &mut PhysicsWorld, target_q: f32) {
        let dt = world.integration_parameters.dt;
        let d = self.drive;
        for k in 0..2 {
            let q = self.finger_q(world, k);
            let v = (d.position_gain as f32 * (target_q - q) / dt).clamp(
                -d.finger_max_speed_mps as f32,
                d.finger_max_speed_mps as f32,
            );
            if let Some(j) = world.impulse_joints.get_mut(self.joints[k], false) {
                j.data.set_motor_velocity(JointAxis::LinX, v, 1.0e3);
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
        let rot = Quat::from_rotation_z(yaw_rad);
        let pose = rapier3d::math::Pose::from_parts(position_m, rot);
        if let Some(p) = world.bodies.get_mut(self.palm) {
            p.set_position(pose, true);
            p.set_next_kinematic_position(pose);
        }
        let q = (opening_m / 2.0).clamp(0.0, (self.geometry.max_opening_m / 2.0) as f32);
        let zc = self.geometry.pad_centre_z_m() as f32;
        for (k, sign) in [1.0f32, -1.0].into_iter().enumerate() {
            if let Some(f) = world.bodies.get_mut(self.fingers[k]) {
                f.set_position(
                    rapier3d::math::Pose::from_parts(
                        position_m + rot * Vec3::new(sign * q, 0.0, zc),
                        rot,
                    ),
                    true,
                );
                f.set_linvel(Vec3::ZERO, true);
                f.set_angvel(Vec3::ZERO, true);
            }
        }
    }

    /// Moves the palm to `position_m` (yaw `yaw_rad`) over the next step.
    pub fn move_palm(&self, world: &mut PhysicsWorld, position_m: Vec3, yaw_rad: f32) {
        if let Some(p) = world.bodies.get_mut(self.palm) {
            p.set_next_kinematic_position(rapier3d::math::Pose::from_parts(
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

    /// How far the gripper, at its current pose, can move straight down (world −z) before any
    /// of its colliders comes within `margin_m` of a collider outside the gripper: a shape
    /// cast of the palm and both pads through the world's broad phase. `max_m` when nothing
    /// is in reach, 0 when something already is within the margin. Read after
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
        for (c, b) in [
            (self.palm_collider, self.palm),
            (self.finger_colliders[0], self.fingers[0]),
            (self.finger_colliders[1], self.fingers[1]),
        ] {
            let (Some(col), Some(body)) = (world.colliders.get(c), world.bodies.get(b)) else {
                return 0.0;
            };
            let local = col
                .position_wrt_parent()
                .copied()
                .unwrap_or(rapier3d::math::Pose::IDENTITY);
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
        [
            self.palm_collider,
            self.finger_colliders[0],
            self.finger_colliders[1],
        ]
        .into_iter()
        .any(|c| Self::touches(world, c, Some(body), tolerance_m))
    }

    /// Whether any part of the gripper touches anything.
    pub fn any_contact(&self, world: &PhysicsWorld, tolerance_m: f32) -> bool {
        [
            self.palm_collider,
            self.finger_colliders[0],
            self.finger_colliders[1],
        ]
        .into_iter()
        .any(|c| Self::touches(world, c, None, tolerance_m))
    }

    /// World poses of the palm and the two fingers' frames (each on its pad's inner face at
    /// the pad's mid-height), for rendering.
    pub fn poses(&self, world: &PhysicsWorld) -> [(Vec3, Quat); 3] {
        let p = |h: RigidBodyHandle| {
            let b = &world.bodies[h];
            (b.translation(), *b.rotation())
        };
        [p(self.palm), p(self.fingers[0]), p(self.fingers[1])]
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
