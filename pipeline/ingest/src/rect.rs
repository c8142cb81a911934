//! Per-format conversions of a dataset's rectangle to the schema's five parameters
//! (`schemas/README.md`): centre (`x_px`, `y_px`), `width_px` = the gripper opening (along the
//! opening axis), `jaw_px` = the pad size (across it), and `theta_rad` = the opening-axis angle
//! from image +x, counter-clockwise on screen, θ = atan2(−Δy, Δx), wrapped to [−π/2, π/2).
//! The geometry itself (wrapping, corners) is `grasp-geom`'s.

pub use grasp_geom::GraspRect;
use grasp_geom::wrap_half_pi;

/// Angle of an opening axis Δ = (dx, dy) in (x, y-down) image coordinates, wrapped.
pub fn axis_theta(dx: f64, dy: f64) -> f64 {
    wrap_half_pi((-dy).atan2(dx))
}

/// A Cornell rectangle from its four vertices `[x, y]` in file order: the first edge p0→p1 is
/// the opening axis, width = |p1−p0|, jaw = |p2−p1|, centre = mean of the four vertices.
pub fn from_cornell(p: [[f64; 2]; 4]) -> GraspRect {
    GraspRect::from_corners(&p)
}

/// A Jacquard line `x;y;theta;w;h`: `theta` in degrees, positive clockwise on screen, so
/// θ = wrap(−theta·π/180); width = w (opening), jaw = h.
pub fn from_jacquard(x: f64, y: f64, theta_deg: f64, w: f64, h: f64) -> GraspRect {
    GraspRect::new(x, y, w, h, -theta_deg.to_radians())
}

/// A GraspNet rectangle row: centre (cx, cy), open point (ox, oy), height. The opening axis runs
/// from the centre to the open point, width = 2·|open − centre|, jaw = height.
pub fn from_graspnet(cx: f64, cy: f64, ox: f64, oy: f64, height: f64) -> GraspRect {
    let (dx, dy) = (ox - cx, oy - cy);
    GraspRect::new(cx, cy, 2.0 * dx.hypot(dy), height, axis_theta(dx, dy))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    #[test]
    fn axis_angle_is_counter_clockwise_on_screen() {
        // Opening axis pointing up on screen (towards row 0): +90°, wrapped to −90°.
        assert!((axis_theta(0.0, -1.0) + FRAC_PI_2).abs() < 1e-12);
        // Up and to the right: +45°.
        assert!((axis_theta(1.0, -1.0) - PI / 4.0).abs() < 1e-12);
        // Down and to the right: −45°.
        assert!((axis_theta(1.0, 1.0) + PI / 4.0).abs() < 1e-12);
        // Either direction along the axis is the same grasp.
        assert!((axis_theta(-1.0, 1.0) - PI / 4.0).abs() < 1e-12);
    }

    #[test]
    fn cornell_axis_aligned() {
        let r = from_cornell([[10.0, 20.0], [40.0, 20.0], [40.0, 30.0], [10.0, 30.0]]);
        assert_eq!(
            (r.x_px, r.y_px, r.width_px, r.jaw_px),
            (25.0, 25.0, 30.0, 10.0)
        );
        assert_eq!(r.theta_rad, 0.0);
    }

    #[test]
    fn jacquard_sign_flip() {
        let r = from_jacquard(1.0, 2.0, 30.0, 40.0, 10.0);
        assert!((r.theta_rad + 30f64.to_radians()).abs() < 1e-12);
        let r = from_jacquard(1.0, 2.0, 90.0, 40.0, 10.0);
        assert!((r.theta_rad + FRAC_PI_2).abs() < 1e-12);
    }

    #[test]
    fn graspnet_width_is_twice_the_half_axis() {
        let r = from_graspnet(100.0, 100.0, 103.0, 96.0, 20.0);
        assert_eq!(r.width_px, 10.0);
        assert_eq!(r.jaw_px, 20.0);
        assert!((r.theta_rad - (4.0f64).atan2(3.0)).abs() < 1e-12);
    }
}
