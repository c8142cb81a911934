//! The articulated gripper's description: the URDF's own links and joints, with the loops
//! the URDF leaves open closed where its mimic kinematics say two links share a pivot.
//!
//! A URDF is a tree, so a four-bar linkage such as each side of the Robotiq 2F-85 (outer
//! knuckle, outer finger, inner knuckle, inner finger) is written as two open chains whose
//! mimic joints keep them consistent: the inner finger hangs from the inner knuckle only,
//! and nothing says it is also pinned to the outer finger. [`Linkage::from_urdf`] reads the
//! tree (merging fixed joints into one body), resolves every mimic joint to the actuated
//! joint, and finds the missing pins: for two bodies on different branches, the relative
//! motion between their poses at rest and at a joint value is a rotation about one point,
//! and when that point is the same at several joint values and lies on both bodies, the two
//! are pinned there (for the 2F-85's parallelogram: the point `A + D − B` of its three
//! pivots, the closure the real mechanism has). In the rapier world those pins are impulse
//! joints, so each side is a closed loop with one degree of freedom; the mimic joints a loop
//! already determines are left free, and the one mimic that couples the sides (the right
//! knuckle following `finger_joint`) is a servo: a gear. The other realization
//! ([`crate::gripper::LinkageJoints::Multibody`]) keeps the tree as a reduced-coordinate
//! multibody and couples every mimic joint to the actuated one, as PyBullet's gear
//! constraints do: the loops then close by the couplings alone.
//!
//! Frames: the palm frame of [`crate::gripper`] (fingers along −z, closing along ±x, the
//! origin at the centre of the base link's collision mesh); a URDF whose fingers point along
//! +z (the 2F-85) is turned by π about x. No crate reads xacro; expand it as ROS does
//! (`xacro model.xacro > model.urdf`).

use std::collections::HashMap;
use std::path::Path;

use grasp_sim::math::{DMat3, DQuat, DVec3};

use crate::gripper::GripperError;

/// A rigid transform (rotation, translation) in f64.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tf {
    pub r: DMat3,
    pub t: DVec3,
}

impl Tf {
    pub const IDENTITY: Tf = Tf {
        r: DMat3::IDENTITY,
        t: DVec3::ZERO,
    };

    /// A URDF origin: `rpy` is fixed-axis roll, pitch, yaw (R = Rz·Ry·Rx).
    pub fn from_pose(p: &urdf_rs::Pose) -> Tf {
        let (r, pch, y) = (p.rpy[0], p.rpy[1], p.rpy[2]);
        Tf {
            r: DMat3::from_rotation_z(y) * DMat3::from_rotation_y(pch) * DMat3::from_rotation_x(r),
            t: DVec3::new(p.xyz[0], p.xyz[1], p.xyz[2]),
        }
    }

    /// `self ∘ o`: o's frame expressed through self.
    pub fn then(self, o: Tf) -> Tf {
        Tf {
            r: self.r * o.r,
            t: self.r * o.t + self.t,
        }
    }

    pub fn inverse(self) -> Tf {
        let rt = self.r.transpose();
        Tf {
            r: rt,
            t: -(rt * self.t),
        }
    }

    pub fn apply(self, p: DVec3) -> DVec3 {
        self.r * p + self.t
    }

    /// As a single-precision rapier pose.
    pub fn to_pose(self) -> rapier3d::math::Pose {
        let q = DQuat::from_mat3(&self.r).normalize();
        rapier3d::math::Pose::from_parts(self.t.as_vec3(), q.as_quat())
    }
}

/// A joint's motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    Revolute,
    Prismatic,
}

/// How a joint is driven in the world.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointRole {
    /// Not a mimic joint: a force-limited motor towards the commanded opening.
    Actuated,
    /// A mimic joint no closed loop determines: servoed to its mimic value (a gear).
    Servo,
    /// A mimic joint a closed loop already determines: free.
    Loop,
}

/// One movable joint of the tree.
#[derive(Debug, Clone)]
pub struct LinkJoint {
    pub name: String,
    pub kind: JointKind,
    /// Parent body (index into [`Linkage::bodies`]); `None`: the palm.
    pub parent: Option<usize>,
    pub child: usize,
    /// The joint frame in the parent body's frame (the palm frame for the palm).
    pub parent_from_joint: Tf,
    /// Unit axis in the joint frame (the child body's frame at zero).
    pub axis: DVec3,
    /// The actuated joint this one follows (itself for an actuated joint), and its rule
    /// `q = multiplier·q_actuated + offset`.
    pub source: usize,
    pub multiplier: f64,
    pub offset: f64,
    /// Range of an actuated joint (rad or m).
    pub limits: [f64; 2],
    pub role: JointRole,
}

impl LinkJoint {
    /// The joint's motion at coordinate `q`.
    pub fn motion(&self, q: f64) -> Tf {
        match self.kind {
            JointKind::Revolute => Tf {
                r: DMat3::from_axis_angle(self.axis, q),
                t: DVec3::ZERO,
            },
            JointKind::Prismatic => Tf {
                r: DMat3::IDENTITY,
                t: self.axis * q,
            },
        }
    }

    /// A rotation taking +x to the axis: rapier's joint frames measure along or about x.
    pub fn align(&self) -> Tf {
        Tf {
            r: DMat3::from_quat(DQuat::from_rotation_arc(DVec3::X, self.axis)),
            t: DVec3::ZERO,
        }
    }
}

/// One rigid body of the linkage: a movable link with the links fixed to it.
#[derive(Debug, Clone)]
pub struct LinkBody {
    /// The URDF links in it, the joint's child first.
    pub links: Vec<String>,
    /// Convex parts of its collision meshes, points in the body frame, metres.
    pub parts: Vec<Vec<DVec3>>,
    pub mass_kg: f64,
    /// Centre of mass and the inertia about it, body frame.
    pub com_m: DVec3,
    pub inertia_kgm2: DMat3,
}

/// A pin that closes a loop: `anchor_a` on body `a` and `anchor_b` on body `b` coincide,
/// free to turn about `axis_*`.
#[derive(Debug, Clone, Copy)]
pub struct Closure {
    pub a: usize,
    pub b: usize,
    pub anchor_a: DVec3,
    pub anchor_b: DVec3,
    pub axis_a: DVec3,
    pub axis_b: DVec3,
}

/// The articulated gripper, ready to be built in a world (see the module docs).
#[derive(Debug, Clone)]
pub struct Linkage {
    /// The palm's convex parts, palm frame.
    pub palm_parts: Vec<Vec<DVec3>>,
    pub bodies: Vec<LinkBody>,
    /// Parents before children.
    pub joints: Vec<LinkJoint>,
    pub closures: Vec<Closure>,
    /// The pads: the body holding each fingertip and the middle of its inner face (body
    /// frame); left (+x) first.
    pub pads: [(usize, DVec3); 2],
    /// Opening between the pads' inner faces against the actuation s ∈ [0, 1] (every
    /// actuated joint at `lower + s·(upper − lower)`), 257 samples.
    opening_by_s: Vec<f64>,
}

/// Samples of the opening table.
const TABLE: usize = 257;

fn unsupported(path: &Path, message: impl Into<String>) -> GripperError {
    GripperError::Unsupported {
        path: path.to_owned(),
        message: message.into(),
    }
}

/// A link's collision geometry in the link frame: triangle meshes (points, triangles).
type Meshes = Vec<(Vec<DVec3>, Vec<[u32; 3]>)>;

/// A link's binary-STL collision mesh (`filename` relative to the URDF at `path`, each axis
/// scaled by `scale`), in the mesh's frame: points in metres and triangles.
pub(crate) fn read_mesh(
    path: &Path,
    l: &urdf_rs::Link,
    filename: &str,
    scale: Option<urdf_rs::Vec3>,
) -> Result<(Vec<DVec3>, Vec<[u32; 3]>), GripperError> {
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
    let pts = mesh
        .vertices
        .iter()
        .map(|v| {
            DVec3::new(
                f64::from(v[0]) * s[0],
                f64::from(v[1]) * s[1],
                f64::from(v[2]) * s[2],
            )
        })
        .collect();
    let tris = mesh
        .faces
        .iter()
        .map(|f| f.vertices.map(|i| i as u32))
        .collect();
    Ok((pts, tris))
}

fn link_meshes(path: &Path, l: &urdf_rs::Link) -> Result<Meshes, GripperError> {
    let mut out = Vec::new();
    for c in &l.collision {
        let origin = Tf::from_pose(&c.origin);
        let (pts, tris): (Vec<DVec3>, Vec<[u32; 3]>) = match &c.geometry {
            urdf_rs::Geometry::Mesh { filename, scale } => read_mesh(path, l, filename, *scale)?,
            urdf_rs::Geometry::Box { size } => {
                let h = DVec3::new(size[0], size[1], size[2]) / 2.0;
                let pts = (0..8)
                    .map(|k| {
                        DVec3::new(
                            if k & 1 == 0 { -h.x } else { h.x },
                            if k & 2 == 0 { -h.y } else { h.y },
                            if k & 4 == 0 { -h.z } else { h.z },
                        )
                    })
                    .collect();
                (pts, Vec::new())
            }
            urdf_rs::Geometry::Cylinder { radius, length } => {
                let pts = (0..32)
                    .map(|k| {
                        let a = f64::from(k % 16) * std::f64::consts::TAU / 16.0;
                        let z = if k < 16 { -length / 2.0 } else { length / 2.0 };
                        DVec3::new(radius * a.cos(), radius * a.sin(), z)
                    })
                    .collect();
                (pts, Vec::new())
            }
            urdf_rs::Geometry::Sphere { radius } => {
                let mut pts = Vec::new();
                for i in 0..7 {
                    let th = f64::from(i) * std::f64::consts::PI / 6.0;
                    for j in 0..12 {
                        let ph = f64::from(j) * std::f64::consts::TAU / 12.0;
                        pts.push(
                            *radius
                                * DVec3::new(th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos()),
                        );
                    }
                }
                (pts, Vec::new())
            }
            urdf_rs::Geometry::Capsule { .. } => {
                return Err(unsupported(
                    path,
                    format!(
                        "link `{}`: a collision geometry other than mesh, box, cylinder or sphere",
                        l.name
                    ),
                ));
            }
        };
        out.push((pts.into_iter().map(|p| origin.apply(p)).collect(), tris));
    }
    Ok(out)
}

/// Convex parts of one link's meshes: the hull of each collision mesh, as PyBullet treats
/// the mesh of a moving link (its default without `GEOM_FORCE_CONCAVE_TRIMESH`), and as the
/// 2F-85's coarse collision meshes are drawn to be used. (V-HACD at resolution 48 cut each
/// finger link into 8–15 parts, 63 colliders for the gripper against 3 for the pads, and
/// every part is another pair for the DEM's triangles.)
fn convex_parts(meshes: &Meshes) -> Vec<Vec<DVec3>> {
    meshes
        .iter()
        .filter(|(pts, _)| pts.len() >= 4)
        .map(|(pts, _)| pts.clone())
        .collect()
}

/// Mass, centre of mass and inertia about it of several URDF inertials (each in the body
/// frame by `body_from_link`).
fn combine_inertials(items: &[(Tf, &urdf_rs::Inertial)]) -> (f64, DVec3, DMat3) {
    let mass: f64 = items.iter().map(|(_, i)| i.mass.value).sum();
    if mass <= 0.0 {
        return (0.0, DVec3::ZERO, DMat3::ZERO);
    }
    let com = items
        .iter()
        .map(|(tf, i)| tf.apply(DVec3::from(*i.origin.xyz)) * i.mass.value)
        .fold(DVec3::ZERO, |a, b| a + b)
        / mass;
    let mut inertia = DMat3::ZERO;
    for (tf, i) in items {
        let o = tf.then(Tf::from_pose(&i.origin));
        let j = &i.inertia;
        let local = DMat3::from_cols(
            DVec3::new(j.ixx, j.ixy, j.ixz),
            DVec3::new(j.ixy, j.iyy, j.iyz),
            DVec3::new(j.ixz, j.iyz, j.izz),
        );
        // Rotate into the body frame, then shift to the common centre (parallel axes).
        let d = o.t - com;
        let shift = (DMat3::IDENTITY * d.length_squared()
            - DMat3::from_cols(d * d.x, d * d.y, d * d.z))
            * i.mass.value;
        inertia += o.r * local * o.r.transpose() + shift;
    }
    (mass, com, inertia)
}

/// The point a planar rigid motion turns about, with its axis: (point, unit axis, angle), or
/// `None` for a translation or a screw.
fn pivot_of(m: Tf) -> Option<(DVec3, DVec3, f64)> {
    let q = DQuat::from_mat3(&m.r).normalize();
    let (axis, angle) = q.to_axis_angle();
    if angle.abs() < 1e-3 {
        return None;
    }
    let u = axis.normalize();
    if m.t.dot(u).abs() > 1e-7 {
        return None;
    }
    let e1 = u.any_orthonormal_vector();
    let e2 = u.cross(e1);
    let (c, s) = (e1.dot(m.r * e1), e2.dot(m.r * e1));
    let (t1, t2) = (m.t.dot(e1), m.t.dot(e2));
    // (R − I)·x = −t in the plane: [[c−1, −s], [s, c−1]]·[a, b] = −[t1, t2].
    let det = (c - 1.0) * (c - 1.0) + s * s;
    let a = (-(c - 1.0) * t1 - s * t2) / det;
    let b = (s * t1 - (c - 1.0) * t2) / det;
    Some((e1 * a + e2 * b, u, angle))
}

impl Linkage {
    /// Reads a URDF (see the module docs).
    pub fn from_urdf(path: &Path) -> Result<Linkage, GripperError> {
        let robot = urdf_rs::read_file(path).map_err(|e| GripperError::Urdf {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
        let link_by_name: HashMap<&str, &urdf_rs::Link> =
            robot.links.iter().map(|l| (l.name.as_str(), l)).collect();
        let root = robot
            .links
            .iter()
            .find(|l| !robot.joints.iter().any(|j| j.child.link == l.name))
            .ok_or_else(|| unsupported(path, "no root link"))?;
        // Walk the tree from the root: fixed joints merge a link into its parent's body.
        // `place[link] = (body or None for the palm, body_from_link)`, palm in base frame
        // for now.
        let mut place: HashMap<String, (Option<usize>, Tf)> = HashMap::new();
        place.insert(root.name.clone(), (None, Tf::IDENTITY));
        let mut bodies: Vec<Vec<(String, Tf)>> = Vec::new();
        let mut tree: Vec<(&urdf_rs::Joint, Option<usize>, Tf, usize)> = Vec::new();
        let mut frontier = vec![root.name.clone()];
        while let Some(parent) = frontier.pop() {
            let (pb, body_from_parent) = place[&parent];
            for j in robot.joints.iter().filter(|j| j.parent.link == parent) {
                let child = j.child.link.clone();
                let origin = body_from_parent.then(Tf::from_pose(&j.origin));
                match j.joint_type {
                    urdf_rs::JointType::Fixed => {
                        if let Some(b) = pb {
                            bodies[b].push((child.clone(), origin));
                        }
                        place.insert(child.clone(), (pb, origin));
                    }
                    urdf_rs::JointType::Revolute
                    | urdf_rs::JointType::Continuous
                    | urdf_rs::JointType::Prismatic => {
                        let b = bodies.len();
                        bodies.push(vec![(child.clone(), Tf::IDENTITY)]);
                        place.insert(child.clone(), (Some(b), Tf::IDENTITY));
                        tree.push((j, pb, origin, b));
                    }
                    _ => {
                        return Err(unsupported(
                            path,
                            format!(
                                "joint `{}`: only fixed, revolute, continuous and prismatic joints",
                                j.name
                            ),
                        ));
                    }
                }
                frontier.push(child);
            }
        }
        if tree.is_empty() {
            return Err(unsupported(path, "no movable joint"));
        }
        // The palm: every link merged into the root.
        let palm_links: Vec<(String, Tf)> = place
            .iter()
            .filter(|(_, (b, _))| b.is_none())
            .map(|(n, (_, tf))| (n.clone(), *tf))
            .collect();
        let mut base_pts = Vec::new();
        for (name, tf) in &palm_links {
            for (pts, _) in link_meshes(path, link_by_name[name.as_str()])? {
                base_pts.extend(pts.into_iter().map(|p| tf.apply(p)));
            }
        }
        // Every body's points at the zero pose, base frame, to find the approach direction.
        let joints_by_name: HashMap<&str, usize> = tree
            .iter()
            .enumerate()
            .map(|(k, (j, ..))| (j.name.as_str(), k))
            .collect();
        let mut body_meshes: Vec<Meshes> = Vec::new();
        for links in &bodies {
            let mut m = Meshes::new();
            for (name, tf) in links {
                for (pts, tris) in link_meshes(path, link_by_name[name.as_str()])? {
                    m.push((pts.into_iter().map(|p| tf.apply(p)).collect(), tris));
                }
            }
            body_meshes.push(m);
        }
        // Zero-pose body frames in the base frame.
        let mut zero = vec![Tf::IDENTITY; bodies.len()];
        for (_, pb, origin, b) in &tree {
            zero[*b] = pb.map_or(*origin, |p| zero[p].then(*origin));
        }
        let moving: Vec<DVec3> = body_meshes
            .iter()
            .zip(&zero)
            .flat_map(|(m, tf)| {
                m.iter()
                    .flat_map(move |(p, _)| p.iter().map(move |v| tf.apply(*v)))
            })
            .collect();
        if moving.is_empty() {
            return Err(unsupported(path, "the fingers have no collision geometry"));
        }
        let (lo, hi) = bounds(if base_pts.is_empty() {
            &moving
        } else {
            &base_pts
        });
        let centre = if base_pts.is_empty() {
            DVec3::ZERO
        } else {
            (lo + hi) / 2.0
        };
        let mean_z = moving.iter().map(|p| p.z).sum::<f64>() / moving.len() as f64;
        // Palm frame: fingers along −z.
        let turn = if mean_z > centre.z {
            DMat3::from_rotation_x(std::f64::consts::PI)
        } else {
            DMat3::IDENTITY
        };
        let palm_from_base = Tf {
            r: turn,
            t: -(turn * centre),
        };
        // Resolve the mimic rules to actuated joints.
        let resolve = |k: usize| -> Result<(usize, f64, f64), GripperError> {
            let (mut cur, mut m, mut o) = (k, 1.0, 0.0);
            for _ in 0..=tree.len() {
                match &tree[cur].0.mimic {
                    None => return Ok((cur, m, o)),
                    Some(mm) => {
                        let next = *joints_by_name.get(mm.joint.as_str()).ok_or_else(|| {
                            unsupported(
                                path,
                                format!(
                                    "joint `{}` mimics `{}`, not a movable joint",
                                    tree[cur].0.name, mm.joint
                                ),
                            )
                        })?;
                        let (a, b) = (mm.multiplier.unwrap_or(1.0), mm.offset.unwrap_or(0.0));
                        // q_cur = a·q_next + b, q_next = …
                        o += m * b;
                        m *= a;
                        cur = next;
                    }
                }
            }
            Err(unsupported(path, "mimic joints form a cycle"))
        };
        let mut joints = Vec::new();
        for (k, (j, pb, origin, b)) in tree.iter().enumerate() {
            let (source, multiplier, offset) = resolve(k)?;
            let axis = DVec3::from(*j.axis.xyz);
            if axis.length() < 1e-9 {
                return Err(unsupported(path, format!("joint `{}` has no axis", j.name)));
            }
            let kind = if matches!(j.joint_type, urdf_rs::JointType::Prismatic) {
                JointKind::Prismatic
            } else {
                JointKind::Revolute
            };
            let parent_from_joint = match pb {
                None => palm_from_base.then(*origin),
                Some(_) => *origin,
            };
            let limits = [j.limit.lower, j.limit.upper];
            let role = if source == k {
                if limits[1].partial_cmp(&limits[0]) != Some(std::cmp::Ordering::Greater) {
                    return Err(unsupported(
                        path,
                        format!(
                            "actuated joint `{}` has no range (lower {} upper {})",
                            j.name, limits[0], limits[1]
                        ),
                    ));
                }
                JointRole::Actuated
            } else {
                JointRole::Servo
            };
            joints.push(LinkJoint {
                name: j.name.clone(),
                kind,
                parent: *pb,
                child: *b,
                parent_from_joint,
                axis: axis.normalize(),
                source,
                multiplier,
                offset,
                limits,
                role,
            });
        }
        let mut out_bodies = Vec::new();
        for (links, meshes) in bodies.iter().zip(&body_meshes) {
            let items: Vec<(Tf, &urdf_rs::Inertial)> = links
                .iter()
                .map(|(n, tf)| (*tf, &link_by_name[n.as_str()].inertial))
                .collect();
            let (mass_kg, com_m, inertia_kgm2) = combine_inertials(&items);
            if mass_kg.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
                return Err(unsupported(
                    path,
                    format!("link `{}` has no mass", links[0].0),
                ));
            }
            out_bodies.push(LinkBody {
                links: links.iter().map(|(n, _)| n.clone()).collect(),
                parts: convex_parts(meshes),
                mass_kg,
                com_m,
                inertia_kgm2,
            });
        }
        let palm_parts = if base_pts.len() >= 4 {
            vec![base_pts.iter().map(|p| palm_from_base.apply(*p)).collect()]
        } else {
            Vec::new()
        };
        let mut lk = Linkage {
            palm_parts,
            bodies: out_bodies,
            joints,
            closures: Vec::new(),
            pads: [(0, DVec3::ZERO); 2],
            opening_by_s: Vec::new(),
        };
        lk.close_loops(path)?;
        lk.find_pads(path)?;
        let table: Vec<f64> = (0..TABLE)
            .map(|i| lk.opening_at(i as f64 / (TABLE - 1) as f64))
            .collect();
        let rising = table.windows(2).all(|w| w[1] >= w[0]);
        let falling = table.windows(2).all(|w| w[1] <= w[0]);
        if !(rising || falling) || (table[0] - table[TABLE - 1]).abs() < 1e-4 {
            return Err(unsupported(
                path,
                "the opening between the pads does not change monotonically with the actuated joints",
            ));
        }
        lk.opening_by_s = table;
        Ok(lk)
    }

    /// Joint coordinates at actuation `s` (see [`Linkage::opening_by_s`]).
    pub fn joint_values(&self, s: f64) -> Vec<f64> {
        self.joints
            .iter()
            .map(|j| {
                let a = &self.joints[j.source];
                let qa = a.limits[0] + s * (a.limits[1] - a.limits[0]);
                j.multiplier * qa + j.offset
            })
            .collect()
    }

    /// Every body's pose in the palm frame at actuation `s`.
    pub fn body_poses(&self, s: f64) -> Vec<Tf> {
        let q = self.joint_values(s);
        let mut out = vec![Tf::IDENTITY; self.bodies.len()];
        for (j, qj) in self.joints.iter().zip(q) {
            let parent = j.parent.map_or(Tf::IDENTITY, |p| out[p]);
            out[j.child] = parent.then(j.parent_from_joint).then(j.motion(qj));
        }
        out
    }

    /// The pads' inner-face points in the palm frame at actuation `s`.
    pub fn pad_points(&self, s: f64) -> [DVec3; 2] {
        let poses = self.body_poses(s);
        self.pads.map(|(b, p)| poses[b].apply(p))
    }

    fn opening_at(&self, s: f64) -> f64 {
        let [l, r] = self.pad_points(s);
        l.x - r.x
    }

    /// Opening between the pads at actuation `s`, m (interpolated in the table).
    pub fn opening_m(&self, s: f64) -> f64 {
        let x = s.clamp(0.0, 1.0) * (TABLE - 1) as f64;
        let i = (x.floor() as usize).min(TABLE - 2);
        let f = x - i as f64;
        self.opening_by_s[i] * (1.0 - f) + self.opening_by_s[i + 1] * f
    }

    /// The actuation giving `opening_m` (clamped to the range).
    pub fn s_for_opening(&self, opening_m: f64) -> f64 {
        let t = &self.opening_by_s;
        let falling = t[0] > t[TABLE - 1];
        let (lo, hi) = if falling {
            (t[TABLE - 1], t[0])
        } else {
            (t[0], t[TABLE - 1])
        };
        let o = opening_m.clamp(lo, hi);
        let k = t
            .windows(2)
            .position(|w| (w[0] - o) * (w[1] - o) <= 0.0)
            .unwrap_or(TABLE - 2);
        let (a, b) = (t[k], t[k + 1]);
        let f = if (b - a).abs() > 1e-15 {
            (o - a) / (b - a)
        } else {
            0.0
        };
        (k as f64 + f) / (TABLE - 1) as f64
    }

    /// |d opening / d s|, m per unit actuation, at `s`.
    pub fn opening_rate(&self, s: f64) -> f64 {
        let h = 1.0 / (TABLE - 1) as f64;
        let (a, b) = ((s - h).max(0.0), (s + h).min(1.0));
        ((self.opening_m(b) - self.opening_m(a)) / (b - a)).abs()
    }

    /// How far the pads sit below (palm −z) where they sit fully open, at actuation `s`, m
    /// (the mean of the two sides).
    pub fn pad_drop_at_m(&self, s: f64) -> f64 {
        let (a, b) = (self.pad_points(0.0), self.pad_points(s));
        f64::midpoint(a[0].z - b[0].z, a[1].z - b[1].z)
    }

    /// The most the pads still move down (palm −z) below where they are at actuation `s` as
    /// the fingers close from there, m.
    pub fn further_drop_m(&self, s: f64) -> f64 {
        let start = self.pad_drop_at_m(s);
        let (lo, hi, n) = if self.opening_m(1.0) < self.opening_m(0.0) {
            (s, 1.0, 64)
        } else {
            (0.0, s, 64)
        };
        (0..=n)
            .map(|i| self.pad_drop_at_m(lo + (hi - lo) * f64::from(i) / f64::from(n)) - start)
            .fold(0.0, f64::max)
    }

    /// The most a pad moves down (palm −z) between any two actuations, m: how much lower the
    /// fingertips can reach as the fingers close than where they were.
    pub fn max_pad_drop_m(&self) -> f64 {
        let z: Vec<[f64; 2]> = (0..TABLE)
            .map(|i| {
                let p = self.pad_points(i as f64 / (TABLE - 1) as f64);
                [p[0].z, p[1].z]
            })
            .collect();
        let mut drop = 0.0f64;
        for side in 0..2 {
            let mut high = f64::NEG_INFINITY;
            for zi in &z {
                high = high.max(zi[side]);
                drop = drop.max(high - zi[side]);
            }
            // And closing the other way (a hand whose opening grows with s).
            let mut high = f64::NEG_INFINITY;
            for zi in z.iter().rev() {
                high = high.max(zi[side]);
                drop = drop.max(high - zi[side]);
            }
        }
        drop
    }

    /// The largest and the smallest opening, m.
    pub fn opening_range_m(&self) -> (f64, f64) {
        let (a, b) = (self.opening_by_s[0], self.opening_by_s[TABLE - 1]);
        (a.max(b), a.min(b))
    }

    /// Whether body `a` is an ancestor of body `b` (or `b` itself).
    fn is_ancestor(&self, a: usize, b: usize) -> bool {
        let mut cur = Some(b);
        while let Some(c) = cur {
            if c == a {
                return true;
            }
            cur = self
                .joints
                .iter()
                .find(|j| j.child == c)
                .and_then(|j| j.parent);
        }
        false
    }

    /// The joints from body `b` up to the palm.
    fn chain(&self, b: usize) -> Vec<usize> {
        let mut out = Vec::new();
        let mut cur = Some(b);
        while let Some(c) = cur {
            match self.joints.iter().position(|j| j.child == c) {
                Some(k) => {
                    out.push(k);
                    cur = self.joints[k].parent;
                }
                None => break,
            }
        }
        out
    }

    fn close_loops(&mut self, path: &Path) -> Result<(), GripperError> {
        let rest = self.body_poses(0.0);
        let samples: Vec<Vec<Tf>> = [0.3, 0.6, 0.9]
            .iter()
            .map(|s| self.body_poses(*s))
            .collect();
        let n = self.bodies.len();
        for a in 0..n {
            for b in a + 1..n {
                if self.is_ancestor(a, b) || self.is_ancestor(b, a) {
                    continue;
                }
                let mut found: Option<(DVec3, DVec3)> = None;
                let mut ok = true;
                for poses in &samples {
                    // Each body's motion from rest, palm frame; the relative motion b⁻¹∘a.
                    let ga = poses[a].then(rest[a].inverse());
                    let gb = poses[b].then(rest[b].inverse());
                    let Some((p, u, _)) = pivot_of(gb.inverse().then(ga)) else {
                        ok = false;
                        break;
                    };
                    // The pivot's position along the axis is free: take it nearest the
                    // midpoint of the two bodies' origins.
                    let mid = (rest[a].t + rest[b].t) / 2.0;
                    let p = p + u * u.dot(mid - p);
                    match found {
                        None => found = Some((p, u)),
                        Some((p0, u0)) => {
                            if (p - p0).length() > 1e-6 || u.cross(u0).length() > 1e-6 {
                                ok = false;
                                break;
                            }
                        }
                    }
                }
                let Some((p, u)) = found.filter(|_| ok) else {
                    continue;
                };
                // The pin must lie on both links (within 5 mm of each one's collision box).
                let near = |k: usize| {
                    let pts: Vec<DVec3> = self.bodies[k]
                        .parts
                        .iter()
                        .flatten()
                        .map(|v| rest[k].apply(*v))
                        .collect();
                    if pts.is_empty() {
                        return false;
                    }
                    let (lo, hi) = bounds(&pts);
                    (p - p.clamp(lo, hi)).length() < 0.005
                };
                if !(near(a) && near(b)) {
                    continue;
                }
                let (ia, ib) = (rest[a].inverse(), rest[b].inverse());
                self.closures.push(Closure {
                    a,
                    b,
                    anchor_a: ia.apply(p),
                    anchor_b: ib.apply(p),
                    axis_a: ia.r * u,
                    axis_b: ib.r * u,
                });
            }
        }
        // Roles: in each loop, one driven joint (the actuated one when it is in the loop);
        // the rest of the loop follows from the pin.
        for c in self.closures.clone() {
            let (ca, cb) = (self.chain(c.a), self.chain(c.b));
            let mut lp: Vec<usize> = ca
                .iter()
                .filter(|k| !cb.contains(k))
                .chain(cb.iter().filter(|k| !ca.contains(k)))
                .copied()
                .collect();
            lp.sort_unstable();
            let driven = lp
                .iter()
                .any(|k| matches!(self.joints[*k].role, JointRole::Actuated));
            let mut keep = if driven {
                None
            } else {
                // Prefer a joint on the palm (the gear of a knuckle), else the first.
                lp.iter()
                    .copied()
                    .find(|k| self.joints[*k].parent.is_none())
                    .or_else(|| lp.first().copied())
            };
            for k in lp {
                if matches!(self.joints[k].role, JointRole::Actuated) {
                    continue;
                }
                if keep == Some(k) {
                    keep = None;
                    continue;
                }
                self.joints[k].role = JointRole::Loop;
            }
        }
        if self.closures.len() > 2 * self.bodies.len() {
            return Err(unsupported(path, "too many loop closures found"));
        }
        Ok(())
    }

    fn find_pads(&mut self, path: &Path) -> Result<(), GripperError> {
        let rest = self.body_poses(0.0);
        // Per side, the body reaching lowest (palm −z) is the finger holding the pad.
        let mut best: [Option<(usize, f64)>; 2] = [None, None];
        let pts_of = |k: usize| -> Vec<DVec3> {
            self.bodies[k]
                .parts
                .iter()
                .flatten()
                .map(|v| rest[k].apply(*v))
                .collect()
        };
        for k in 0..self.bodies.len() {
            let pts = pts_of(k);
            if pts.is_empty() {
                continue;
            }
            let cx = pts.iter().map(|p| p.x).sum::<f64>() / pts.len() as f64;
            let side = usize::from(cx < 0.0);
            let tip = pts.iter().map(|p| p.z).fold(f64::INFINITY, f64::min);
            if best[side].is_none_or(|(_, t)| tip < t) {
                best[side] = Some((k, tip));
            }
        }
        let [Some((l, tl)), Some((r, tr))] = best else {
            return Err(unsupported(
                path,
                "no finger on each side of the closing axis",
            ));
        };
        let tip = tl.min(tr);
        for (side, (k, _)) in [(0usize, (l, tl)), (1, (r, tr))] {
            let pts = pts_of(k);
            let (lo, hi) = bounds(&pts);
            let pad_len = (hi.z - lo.z).min(0.04);
            let pad: Vec<&DVec3> = pts.iter().filter(|p| p.z <= tip + pad_len).collect();
            let x = if side == 0 {
                pad.iter().map(|p| p.x).fold(f64::INFINITY, f64::min)
            } else {
                pad.iter().map(|p| p.x).fold(f64::NEG_INFINITY, f64::max)
            };
            let y = pad.iter().map(|p| p.y).sum::<f64>() / pad.len().max(1) as f64;
            let point = DVec3::new(x, y, tip + pad_len / 2.0);
            self.pads[side] = (k, rest[k].inverse().apply(point));
        }
        Ok(())
    }
}

fn bounds(pts: &[DVec3]) -> (DVec3, DVec3) {
    pts.iter().fold(
        (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
        |(lo, hi), p| (lo.min(*p), hi.max(*p)),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn robotiq() -> Option<Linkage> {
        let p = grasp_io::sample_data::find("gripper/pick-place-robot/urdf/robotiq_2f_85.urdf")?;
        Some(Linkage::from_urdf(&p).unwrap())
    }

    #[test]
    fn the_2f85_closes_each_side_with_one_pin_and_keeps_one_gear() {
        let Some(lk) = robotiq() else { return };
        // Six movable joints, five bodies merged from nine links (the outer fingers are
        // fixed to their knuckles).
        assert_eq!(lk.joints.len(), 6);
        assert_eq!(lk.bodies.len(), 6);
        assert_eq!(lk.closures.len(), 2, "{:?}", lk.closures);
        let roles: Vec<_> = lk
            .joints
            .iter()
            .map(|j| (j.name.as_str(), j.role))
            .collect();
        let count = |r: JointRole| roles.iter().filter(|(_, x)| *x == r).count();
        assert_eq!(count(JointRole::Actuated), 1, "{roles:?}");
        assert_eq!(count(JointRole::Servo), 1, "{roles:?}");
        assert_eq!(count(JointRole::Loop), 4, "{roles:?}");
        assert!(roles.contains(&("finger_joint", JointRole::Actuated)));
    }

    #[test]
    fn the_pins_hold_at_every_angle() {
        let Some(lk) = robotiq() else { return };
        for i in 0..=20 {
            let poses = lk.body_poses(f64::from(i) / 20.0);
            for c in &lk.closures {
                let (pa, pb) = (poses[c.a].apply(c.anchor_a), poses[c.b].apply(c.anchor_b));
                assert!((pa - pb).length() < 1e-9, "{i}: {pa} vs {pb}");
            }
        }
    }

    #[test]
    fn the_2f85_opens_85_mm_and_its_pads_swing_down_as_it_closes() {
        let Some(lk) = robotiq() else { return };
        let (open, shut) = lk.opening_range_m();
        assert!((0.075..0.095).contains(&open), "open {open}");
        assert!(shut < 0.01, "shut {shut}");
        // The pads translate on an arc about the inner knuckles' pivots: open, the knuckles
        // lean outwards, so closing swings them through the vertical and the pads move
        // away from the palm (palm −z) by about 11 mm, towards the ground under a grasp.
        let a = lk.pad_points(0.0);
        let b = lk.pad_points(1.0);
        for k in 0..2 {
            let drop = a[k].z - b[k].z;
            assert!((0.008..0.015).contains(&drop), "{a:?} → {b:?}");
        }
        let most = lk.max_pad_drop_m();
        assert!(most >= (a[0].z - b[0].z) - 1e-12 && most < 0.015, "{most}");
        // The URDF's two sides differ by under half a millimetre.
        assert!((a[0].z - a[1].z).abs() < 1e-6 && (b[0].z - b[1].z).abs() < 5e-4);
        let pad = lk.bodies[lk.pads[0].0].links[0].as_str();
        assert!(pad.contains("inner_finger"), "{pad}");
        for s in [0.0, 0.37, 0.8] {
            let o = lk.opening_m(s);
            assert!((lk.s_for_opening(o) - s).abs() < 1e-6);
        }
    }

    #[test]
    fn the_reference_two_prismatic_hand_reads_as_a_linkage() {
        let Some(p) = grasp_io::sample_data::find("../anchors/gripper.urdf") else {
            return;
        };
        let lk = Linkage::from_urdf(&p).unwrap();
        assert!(lk.closures.is_empty());
        let (open, shut) = lk.opening_range_m();
        assert!(
            (open - 0.085).abs() < 1e-9 && shut.abs() < 1e-9,
            "{open} {shut}"
        );
    }
}
