//! Debug recording of a trial: frames from an oblique camera, written as PNGs, so a person
//! can watch what the gripper did.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use grasp_sim::math::{DVec3, Pose32, Vec3};
use grasp_sim::scene::SimScene;
use grasp_sim::{Albedo, Camera, Frame, Instance, Intrinsics, Lighting, Mesh, Renderer, SimWorld};

use crate::gripper::GripperBodies;
use crate::trial::{GraspCommand, Protocol, TrialOutcome, TrialWorld};

/// How to record.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RecordSpec {
    /// A frame every this many steps (default 10).
    #[serde(default = "d_every")]
    pub every_steps: u32,
    /// Camera tilt from straight down, degrees (default 55).
    #[serde(default = "d_tilt")]
    pub tilt_deg: f64,
    /// Camera distance from the grasp target, m (default 0.45).
    #[serde(default = "d_dist")]
    pub distance_m: f64,
    /// Frame size, pixels (default [480, 360]).
    #[serde(default = "d_size")]
    pub size_px: [u32; 2],
}

fn d_every() -> u32 {
    10
}
fn d_tilt() -> f64 {
    55.0
}
fn d_dist() -> f64 {
    0.45
}
fn d_size() -> [u32; 2] {
    [480, 360]
}

impl Default for RecordSpec {
    fn default() -> Self {
        RecordSpec {
            every_steps: d_every(),
            tilt_deg: d_tilt(),
            distance_m: d_dist(),
            size_px: d_size(),
        }
    }
}

/// Why a recording failed. The io error is written into the message (and not returned from
/// `source()`): the label stage records a failed recording by its message alone.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("writing frame {path}: {}", grasp_schema::error::foreign(error))]
    Write {
        path: PathBuf,
        error: std::io::Error,
    },
}

fn gripper_instances(world: &SimWorld, g: &GripperBodies) -> Vec<Instance> {
    let colours = [
        Vec3::new(0.25, 0.25, 0.28),
        Vec3::new(0.05, 0.3, 0.8),
        Vec3::new(0.8, 0.2, 0.05),
        Vec3::new(0.12, 0.12, 0.14),
    ];
    g.parts(&world.physics)
        .into_iter()
        .filter_map(|(c, pose, part)| {
            let shape = world.physics.colliders.get(c)?.shape();
            let (positions, triangles) = if let Some(b) = shape.as_cuboid() {
                b.to_trimesh()
            } else {
                shape.as_convex_polyhedron()?.to_trimesh()
            };
            // No normals: flat shading, one face per hull facet.
            let mesh = Mesh {
                positions,
                triangles,
                ..Mesh::default()
            };
            Some(Instance {
                mesh: Arc::new(mesh),
                world_from_local: Pose32::new(pose.rotation, pose.translation),
                albedo: Albedo::Constant(colours[usize::from(part)]),
                mask_id: 0,
                casts_shadow: true,
            })
        })
        .collect()
}

/// Runs a trial and writes a frame every `spec.every_steps` steps (and the first and last)
/// to `dir/frame_NNNN.png`. Returns the outcome and the files written.
pub fn record_trial(
    scene: &SimScene,
    tw: &TrialWorld,
    cmd: &GraspCommand,
    protocol: &Protocol,
    spec: &RecordSpec,
    dir: &Path,
) -> Result<(TrialOutcome, Vec<PathBuf>), RecordError> {
    std::fs::create_dir_all(dir).map_err(|source| RecordError::Write {
        path: dir.to_owned(),
        error: source,
    })?;
    let ground = scene.world.scene.terrain.height_at(cmd.x_m, cmd.y_m);
    let target = DVec3::new(cmd.x_m, cmd.y_m, ground + 0.04);
    let k = Intrinsics::from_vertical_fov(spec.size_px[0], spec.size_px[1], 50f64.to_radians());
    let camera = Camera::looking_down(k, target, spec.distance_m, spec.tilt_deg.to_radians(), 0.0);
    let lighting = Lighting {
        shadow_map_px: 512,
        ..scene.lighting
    };
    let mut renderer = Renderer::new();
    let mut frame = Frame::default();
    let mut files = Vec::new();
    let mut error = None;
    let every = spec.every_steps.max(1);
    let mut shoot = |world: &SimWorld, g: &GripperBodies, n: u32, files: &mut Vec<PathBuf>| {
        let mut inst = world.render_instances();
        inst.extend(gripper_instances(world, g));
        renderer.render(&camera, &inst, &lighting, &mut frame);
        let path = dir.join(format!("frame_{n:04}.png"));
        let png = grasp_sim::encode::png_rgb(frame.width, frame.height, &frame.rgb);
        if let Err(source) = std::fs::write(&path, png) {
            error.get_or_insert(RecordError::Write {
                path: path.clone(),
                error: source,
            });
        }
        files.push(path);
    };
    let outcome = {
        let mut hook = |world: &SimWorld, g: &GripperBodies, n: u32| {
            if n == 1 || n.is_multiple_of(every) {
                shoot(world, g, n, &mut files);
            }
        };
        tw.run_with(cmd, protocol, Some(&mut hook))
    };
    if let Some(e) = error {
        return Err(e);
    }
    Ok((outcome, files))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The io reason is in the message once, and not again as a source.
    #[test]
    fn a_write_error_shows_its_reason_once() {
        let e = RecordError::Write {
            path: "/d/frame_0001.png".into(),
            error: std::io::Error::other("disk full"),
        };
        assert_eq!(e.to_string(), "writing frame /d/frame_0001.png: disk full");
        assert_eq!(grasp_schema::error::chain(&e).to_string(), e.to_string());
    }
}
