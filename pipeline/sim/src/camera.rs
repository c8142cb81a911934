//! The synthetic camera: pinhole intrinsics and a pose, with the pixel ↔ 3-D mappings.
//!
//! Conventions (as `schemas/README.md`): the camera frame has x to the right, y down and z
//! forward (metres); pixel `(u, v)` = (column, row) and integer coordinates are pixel
//! *centres*, so pixel `(0, 0)`'s centre is at `u = 0, v = 0`. A point `(x, y, z)` in the camera
//! frame projects to `u = fx·x/z + cx`, `v = fy·y/z + cy`. Depth is camera z.

use serde::{Deserialize, Serialize};

use crate::math::{DMat3, DVec3};

/// Pinhole intrinsics of a `width_px × height_px` image.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Intrinsics {
    pub width_px: u32,
    pub height_px: u32,
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point column, pixels (pixel centres at integers).
    pub cx: f64,
    /// Principal point row, pixels.
    pub cy: f64,
}

impl Default for Intrinsics {
    fn default() -> Self {
        Intrinsics::d435_color()
    }
}

impl Intrinsics {
    /// Intel `RealSense` D435 colour stream at 640×480: fx = fy = 615 px (the nominal factory
    /// calibration of that stream, a vertical field of view of about 42.6°), principal point at
    /// the image centre. The default camera.
    pub fn d435_color() -> Intrinsics {
        Intrinsics {
            width_px: 640,
            height_px: 480,
            fx: 615.0,
            fy: 615.0,
            cx: 319.5,
            cy: 239.5,
        }
    }

    /// Square pixels from a vertical field of view (as OpenGL/PyBullet projection matrices),
    /// principal point at the image centre.
    pub fn from_vertical_fov(width_px: u32, height_px: u32, fov_y_rad: f64) -> Intrinsics {
        let f = f64::from(height_px) / 2.0 / (fov_y_rad / 2.0).tan();
        Intrinsics {
            width_px,
            height_px,
            fx: f,
            fy: f,
            cx: f64::from(width_px) / 2.0 - 0.5,
            cy: f64::from(height_px) / 2.0 - 0.5,
        }
    }

    /// The reference system's camera (`bench_pybullet_grasp.py`): 640×480, 60° vertical FOV,
    /// f = 415.692 px.
    pub fn reference() -> Intrinsics {
        Intrinsics::from_vertical_fov(640, 480, 60f64.to_radians())
    }

    /// Vertical field of view, radians.
    pub fn fov_y_rad(&self) -> f64 {
        2.0 * (f64::from(self.height_px) / 2.0 / self.fy).atan()
    }

    /// Horizontal field of view, radians.
    pub fn fov_x_rad(&self) -> f64 {
        2.0 * (f64::from(self.width_px) / 2.0 / self.fx).atan()
    }

    /// Number of pixels.
    pub fn len(&self) -> usize {
        self.width_px as usize * self.height_px as usize
    }

    /// Whether the image has no pixels.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Checks sizes and focal lengths.
    pub fn validate(&self) -> Result<(), String> {
        if self.width_px == 0
            || self.height_px == 0
            || self.width_px > 8192
            || self.height_px > 8192
        {
            return Err(format!(
                "camera size {}×{} must be 1…8192 pixels a side",
                self.width_px, self.height_px
            ));
        }
        if !(self.fx > 0.0 && self.fy > 0.0 && self.fx.is_finite() && self.fy.is_finite()) {
            return Err("camera fx and fy must be positive".into());
        }
        if !(self.cx.is_finite() && self.cy.is_finite()) {
            return Err("camera cx and cy must be finite".into());
        }
        Ok(())
    }
}

/// A posed pinhole camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    pub intrinsics: Intrinsics,
    /// Rotation of the camera frame in the world: its columns are the camera's x (right),
    /// y (down) and z (forward) axes in world coordinates.
    pub world_rotation: DMat3,
    /// The optical centre in the world, metres.
    pub position_m: DVec3,
}

impl Camera {
    /// A camera `height_m` above `target` (world z up) looking at it. With `tilt_rad = 0` it
    /// looks straight down with image +u = world +x and image +v (down) = world −y, as the
    /// reference camera; a tilt moves the eye towards world −y (rotated by `azimuth_rad`
    /// about world z) on a sphere of radius `height_m`, still aimed at `target`.
    pub fn looking_down(
        intrinsics: Intrinsics,
        target: DVec3,
        height_m: f64,
        tilt_rad: f64,
        azimuth_rad: f64,
    ) -> Camera {
        let (st, ct) = tilt_rad.sin_cos();
        // Before the azimuth turn: eye offset, forward, right, down.
        let offset = DVec3::new(0.0, -st, ct) * height_m;
        let z = DVec3::new(0.0, st, -ct);
        let x = DVec3::X;
        let y = z.cross(x);
        let turn = DMat3::from_rotation_z(azimuth_rad);
        Camera {
            intrinsics,
            world_rotation: turn * DMat3::from_cols(x, y, z),
            position_m: target + turn * offset,
        }
    }

    /// The 4×4 row-major `world_from_camera` transform of the `scenes` table.
    pub fn world_from_camera_row_major(&self) -> Vec<f64> {
        let r = self.world_rotation;
        let t = self.position_m;
        vec![
            r.x_axis.x, r.y_axis.x, r.z_axis.x, t.x, //
            r.x_axis.y, r.y_axis.y, r.z_axis.y, t.y, //
            r.x_axis.z, r.y_axis.z, r.z_axis.z, t.z, //
            0.0, 0.0, 0.0, 1.0,
        ]
    }

    /// A camera-frame point in the world.
    pub fn camera_to_world(&self, p_camera: DVec3) -> DVec3 {
        self.world_rotation * p_camera + self.position_m
    }

    /// A world point in the camera frame.
    pub fn world_to_camera(&self, p_world: DVec3) -> DVec3 {
        self.world_rotation.transpose() * (p_world - self.position_m)
    }

    /// Projects a world point to `(u, v, z)`: pixel coordinates and camera depth. `None` when
    /// it is not in front of the camera.
    pub fn project(&self, p_world: DVec3) -> Option<(f64, f64, f64)> {
        let p = self.world_to_camera(p_world);
        if p.z <= 0.0 {
            return None;
        }
        let k = &self.intrinsics;
        Some((k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy, p.z))
    }

    /// The camera-frame point of pixel `(u, v)` at camera depth `depth_m` (z).
    pub fn pixel_to_camera(&self, u: f64, v: f64, depth_m: f64) -> DVec3 {
        let k = &self.intrinsics;
        DVec3::new(
            (u - k.cx) / k.fx * depth_m,
            (v - k.cy) / k.fy * depth_m,
            depth_m,
        )
    }

    /// The world point of pixel `(u, v)` at camera depth `depth_m`: what a grasp planner uses
    /// to turn a pixel of the depth image into a 3-D target.
    pub fn pixel_to_world(&self, u: f64, v: f64, depth_m: f64) -> DVec3 {
        self.camera_to_world(self.pixel_to_camera(u, v, depth_m))
    }

    /// The world direction of the ray through pixel `(u, v)`, scaled so its camera-z component
    /// is 1 (a point at depth d is `position_m + d · ray`).
    pub fn pixel_ray(&self, u: f64, v: f64) -> DVec3 {
        self.world_rotation * self.pixel_to_camera(u, v, 1.0)
    }

    /// Pixels per metre of a fronto-parallel length at camera depth `depth_m` (x direction).
    pub fn px_per_m(&self, depth_m: f64) -> f64 {
        self.intrinsics.fx / depth_m
    }

    /// Where the ray through pixel `(u, v)` meets the horizontal plane `z = plane_z`, if it
    /// does in front of the camera.
    pub fn pixel_on_plane(&self, u: f64, v: f64, plane_z: f64) -> Option<DVec3> {
        let ray = self.pixel_ray(u, v);
        if ray.z.abs() < 1e-12 {
            return None;
        }
        let d = (plane_z - self.position_m.z) / ray.z;
        (d > 0.0).then(|| self.position_m + ray * d)
    }

    /// The four image corners (pixel-edge corners) on the plane `z = plane_z`, or `None` if a
    /// corner ray does not reach it (the horizon is in view).
    pub fn footprint_on_plane(&self, plane_z: f64) -> Option<[DVec3; 4]> {
        let w = f64::from(self.intrinsics.width_px) - 0.5;
        let h = f64::from(self.intrinsics.height_px) - 0.5;
        Some([
            self.pixel_on_plane(-0.5, -0.5, plane_z)?,
            self.pixel_on_plane(w, -0.5, plane_z)?,
            self.pixel_on_plane(w, h, plane_z)?,
            self.pixel_on_plane(-0.5, h, plane_z)?,
        ])
    }

    /// Whether a world point projects inside the image, at least `margin_px` from its border.
    pub fn sees(&self, p_world: DVec3, margin_px: f64) -> bool {
        let k = &self.intrinsics;
        self.project(p_world).is_some_and(|(u, v, _)| {
            u >= -0.5 + margin_px
                && v >= -0.5 + margin_px
                && u <= f64::from(k.width_px) - 0.5 - margin_px
                && v <= f64::from(k.height_px) - 0.5 - margin_px
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn top_down_camera_matches_the_reference_axes() {
        let cam = Camera::looking_down(Intrinsics::reference(), DVec3::ZERO, 0.4, 0.0, 0.0);
        // Image +u = world +x, image +v = world −y.
        let (u0, v0, z0) = cam.project(DVec3::ZERO).unwrap();
        assert!((u0 - 319.5).abs() < 1e-9 && (v0 - 239.5).abs() < 1e-9);
        assert!((z0 - 0.4).abs() < 1e-12);
        let (u1, v1, _) = cam.project(DVec3::new(0.01, 0.0, 0.0)).unwrap();
        assert!(u1 > u0 && (v1 - v0).abs() < 1e-9);
        let (u2, v2, _) = cam.project(DVec3::new(0.0, 0.01, 0.0)).unwrap();
        assert!(v2 < v0 && (u2 - u0).abs() < 1e-9);
        // The reference's pixel → world formula: x = (u+0.5−W/2)·d/f, y = −(v+0.5−H/2)·d/f.
        let f = 240.0 / 30f64.to_radians().tan();
        let p = cam.pixel_to_world(100.0, 50.0, 0.4);
        assert!((p.x - (100.5 - 320.0) * 0.4 / f).abs() < 1e-12);
        assert!((p.y + (50.5 - 240.0) * 0.4 / f).abs() < 1e-12);
        assert!(p.z.abs() < 1e-12);
    }

    #[test]
    fn pixel_to_world_inverts_project_with_tilt() {
        let cam = Camera::looking_down(
            Intrinsics::d435_color(),
            DVec3::new(0.1, -0.2, 0.0),
            0.5,
            0.4,
            1.0,
        );
        let p = DVec3::new(0.13, -0.17, 0.02);
        let (u, v, z) = cam.project(p).unwrap();
        let q = cam.pixel_to_world(u, v, z);
        assert!((p - q).length() < 1e-12);
        // Still aimed at the target.
        let (u, v, z) = cam.project(DVec3::new(0.1, -0.2, 0.0)).unwrap();
        assert!((u - 319.5).abs() < 1e-9 && (v - 239.5).abs() < 1e-9 && (z - 0.5).abs() < 1e-12);
        // A right-handed rotation.
        assert!((cam.world_rotation.determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn d435_field_of_view() {
        let k = Intrinsics::d435_color();
        assert!((k.fov_y_rad().to_degrees() - 42.6).abs() < 0.1);
        assert!((Intrinsics::reference().fx - 415.692).abs() < 1e-3);
    }
}
