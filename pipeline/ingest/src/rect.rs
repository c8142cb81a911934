//! Per-format conversions of a dataset's rectangle to the schema's five parameters
//! (`schemas/README.md`): centre (`x`, `y`) in pixels (x = column, y = row, down), `width` =
//! the gripper opening (along the opening axis), `jaw` = the pad size (across it), and `theta`
//! = the opening axis angle from image +x, counter-clockwise on screen, θ = atan2(−Δy, Δx),
//! wrapped to [−π/2, π/2).

use std::f64::consts::{FRAC_PI_2, PI};

/// A grasp rectangle in the schema's parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rect5 {
    pub x: f64,
    pub y: f64,
    pub width: f64,
    pub jaw: f64,
    pub theta: f64,
}

impl Rect5 {
    /// Whether every parameter is finite.
    pub fn is_finite(&self) -> bool {
        self.x.is_finite()
            && self.y.is_finite()
            && self.width.is_finite()
            && self.jaw.is_finite()
            && self.theta.is_finite()
    }
}

/// Wraps an angle to [−π/2, π/2) (a grasp and its half turn are the same grasp).
pub fn wrap_half_turn(theta: f64) -> f64 {
    let mut t = theta - PI * ((theta + FRAC_PI_2) / PI).floor();
    // Guard the ends against rounding.
    if t >= FRAC_PI_2 {
        t -= PI;
    }
    if t < -FRAC_PI_2 {
        t += PI;
    }
    t
}

/// Angle of an opening axis Δ = (dx, dy) in (x, y-down) image coordinates, wrapped.
pub fn axis_theta(dx: f64, dy: f64) -> f64 {
    wrap_half_turn((-dy).atan2(dx))
}

/// A Cornell rectangle from its four vertices `[x, y]` in file order: the first edge p0→p1 is
/// the opening axis, width = |p1−p0|, jaw = |p2−p1|, centre = mean of the four vertices.
pub fn from_cornell(p: [[f64; 2]; 4]) -> Rect5 {
    let x = (p[0][0] + p[1][0] + p[2][0] + p[3][0]) / 4.0;
    let y = (p[0][1] + p[1][1] + p[2][1] + p[3][1]) / 4.0;
    let (dx, dy) = (p[1][0] - p[0][0], p[1][1] - p[0][1]);
    Rect5 {
        x,
        y,
        width: dx.hypot(dy),
        jaw: (p[2][0] - p[1][0]).hypot(p[2][1] - p[1][1]),
        theta: axis_theta(dx, dy),
    }
}

/// A Jacquard line `x;y;theta;w;h`: `theta` in degrees, positive clockwise on screen, so
/// θ = wrap(−theta·π/180); width = w (opening), jaw = h.
pub fn from_jacquard(x: f64, y: f64, theta_deg: f64, w: f64, h: f64) -> Rect5 {
    Rect5 {
        x,
        y,
        width: w,
        jaw: h,
        theta: wrap_half_turn(-theta_deg.to_radians()),
    }
}

/// A GraspNet rectangle row: centre (cx, cy), open point (ox, oy), height. The opening axis runs
/// from the centre to the open point, width = 2·|open − centre|, jaw = height.
pub fn from_graspnet(cx: f64, cy: f64, ox: f64, oy: f64, height: f64) -> Rect5 {
    let (dx, dy) = (ox - cx, oy - cy);
    Rect5 {
        x: cx,
        y: cy,
        width: 2.0 * dx.hypot(dy),
        jaw: height,
        theta: axis_theta(dx, dy),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn wrap_examples() {
        assert_eq!(wrap_half_turn(0.0), 0.0);
        assert!((wrap_half_turn(PI) - 0.0).abs() < 1e-12);
        assert!((wrap_half_turn(FRAC_PI_2) + FRAC_PI_2).abs() < 1e-12);
        assert!((wrap_half_turn(-FRAC_PI_2) + FRAC_PI_2).abs() < 1e-12);
        assert!((wrap_half_turn(3.0 * PI / 4.0) + PI / 4.0).abs() < 1e-12);
    }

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
        assert_eq!((r.x, r.y, r.width, r.jaw), (25.0, 25.0, 30.0, 10.0));
        assert_eq!(r.theta, 0.0);
    }

    #[test]
    fn jacquard_sign_flip() {
        let r = from_jacquard(1.0, 2.0, 30.0, 40.0, 10.0);
        assert!((r.theta + 30f64.to_radians()).abs() < 1e-12);
        let r = from_jacquard(1.0, 2.0, 90.0, 40.0, 10.0);
        assert!((r.theta + FRAC_PI_2).abs() < 1e-12);
    }

    #[test]
    fn graspnet_width_is_twice_the_half_axis() {
        let r = from_graspnet(100.0, 100.0, 103.0, 96.0, 20.0);
        assert_eq!(r.width, 10.0);
        assert_eq!(r.jaw, 20.0);
        assert!((r.theta - (4.0f64).atan2(3.0)).abs() < 1e-12);
    }

    proptest! {
        #[test]
        fn wrap_is_in_range_and_a_half_turn_multiple(t in -100.0f64..100.0) {
            let w = wrap_half_turn(t);
            prop_assert!((-FRAC_PI_2..FRAC_PI_2).contains(&w));
            let k = (t - w) / PI;
            prop_assert!((k - k.round()).abs() < 1e-9);
        }
    }
}
