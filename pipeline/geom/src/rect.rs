//! The 5-parameter grasp rectangle and its corner form.

use crate::angle::wrap_half_pi;

/// An oriented grasp rectangle in image pixels (see the crate docs for the conventions).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GraspRect {
    /// Centre column (x, to the right), pixels.
    pub x_px: f64,
    /// Centre row (y, down), pixels.
    pub y_px: f64,
    /// Gripper opening: side length along the opening axis, pixels.
    pub width_px: f64,
    /// Finger-pad size: side length across the opening axis, pixels.
    pub jaw_px: f64,
    /// Angle of the opening axis from image +x, counter-clockwise on screen, radians.
    pub theta_rad: f64,
}

impl GraspRect {
    /// A rectangle in canonical form: θ wrapped into `[−π/2, π/2)`, and width and jaw made
    /// non-negative (a negative side length describes the same rectangle). Values that
    /// bypass `new` (the fields are public) are accepted everywhere as they are.
    pub fn new(x_px: f64, y_px: f64, width_px: f64, jaw_px: f64, theta_rad: f64) -> Self {
        Self {
            x_px,
            y_px,
            width_px: width_px.abs(),
            jaw_px: jaw_px.abs(),
            theta_rad: wrap_half_pi(theta_rad),
        }
    }

    /// The four corners `[x, y]`: `p0→p1` along the opening axis (length `width_px`),
    /// `p1→p2` along the jaw (length `jaw_px`).
    pub fn corners(&self) -> [[f64; 2]; 4] {
        let (s, c) = self.theta_rad.sin_cos();
        let (ux, uy) = (c, -s); // opening axis
        let (vx, vy) = (s, c); // jaw axis
        let hl = self.width_px / 2.0;
        let hw = self.jaw_px / 2.0;
        // Same operation order as the reference benchmark's numpy code, so identical
        // parameters give bit-identical corners (up to the sin/cos implementation).
        let p = |sgn_l: f64, sgn_w: f64| {
            [
                self.x_px + sgn_l * hl * ux + sgn_w * hw * vx,
                self.y_px + sgn_l * hl * uy + sgn_w * hw * vy,
            ]
        };
        [p(-1.0, -1.0), p(1.0, -1.0), p(1.0, 1.0), p(-1.0, 1.0)]
    }

    /// The rectangle from four corners in Cornell order: θ from the `p0→p1` edge
    /// (`atan2(−Δy, Δx)`, wrapped), width `|p1−p0|`, jaw `|p2−p1|`, centre the mean of the
    /// four points. For a non-rectangular quad this is GG-CNN's reading of it.
    pub fn from_corners(c: &[[f64; 2]; 4]) -> Self {
        let (dx, dy) = (c[1][0] - c[0][0], c[1][1] - c[0][1]);
        let (ex, ey) = (c[2][0] - c[1][0], c[2][1] - c[1][1]);
        Self {
            x_px: (c[0][0] + c[1][0] + c[2][0] + c[3][0]) / 4.0,
            y_px: (c[0][1] + c[1][1] + c[2][1] + c[3][1]) / 4.0,
            width_px: dx.hypot(dy),
            jaw_px: ex.hypot(ey),
            theta_rad: wrap_half_pi((-dy).atan2(dx)),
        }
    }

    /// Area in square pixels, `|width · jaw|`.
    pub fn area(&self) -> f64 {
        (self.width_px * self.jaw_px).abs()
    }

    /// Whether all five parameters are finite.
    pub fn is_finite(&self) -> bool {
        self.x_px.is_finite()
            && self.y_px.is_finite()
            && self.width_px.is_finite()
            && self.jaw_px.is_finite()
            && self.theta_rad.is_finite()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_6, PI};

    fn close(a: [f64; 2], b: [f64; 2]) -> bool {
        (a[0] - b[0]).abs() < 1e-12 && (a[1] - b[1]).abs() < 1e-12
    }

    #[test]
    fn corners_axis_aligned() {
        let r = GraspRect::new(10.0, 20.0, 8.0, 4.0, 0.0);
        let c = r.corners();
        assert_eq!(c, [[6.0, 18.0], [14.0, 18.0], [14.0, 22.0], [6.0, 22.0]]);
    }

    #[test]
    fn corners_quarter_turn_opening_axis_points_up() {
        // θ = +90°: counter-clockwise on screen from +x is straight up, i.e. −y.
        let r = GraspRect {
            x_px: 0.0,
            y_px: 0.0,
            width_px: 10.0,
            jaw_px: 2.0,
            theta_rad: FRAC_PI_2,
        };
        let c = r.corners();
        assert!(close(c[0], [-1.0, 5.0]));
        assert!(close(c[1], [-1.0, -5.0])); // p0→p1 goes up the screen
        assert!(close(c[2], [1.0, -5.0]));
        assert!(close(c[3], [1.0, 5.0]));
    }

    #[test]
    fn corners_thirty_degrees() {
        let r = GraspRect::new(100.0, 50.0, 20.0, 10.0, FRAC_PI_6);
        let c = r.corners();
        let (h3, half) = (3f64.sqrt() / 2.0, 0.5);
        // p1 − p0 = 20·(cos 30°, −sin 30°); p2 − p1 = 10·(sin 30°, cos 30°).
        let p0 = [
            100.0 - 10.0 * h3 - 5.0 * half,
            50.0 + 10.0 * half - 5.0 * h3,
        ];
        assert!(close(c[0], p0));
        assert!(close(c[1], [p0[0] + 20.0 * h3, p0[1] - 20.0 * half]));
        assert!(close(c[2], [c[1][0] + 10.0 * half, c[1][1] + 10.0 * h3]));
        let back = GraspRect::from_corners(&c);
        assert!((back.theta_rad - FRAC_PI_6).abs() < 1e-12);
        assert!((back.width_px - 20.0).abs() < 1e-12);
        assert!((back.jaw_px - 10.0).abs() < 1e-12);
        assert!((back.x_px - 100.0).abs() < 1e-12 && (back.y_px - 50.0).abs() < 1e-12);
    }

    #[test]
    fn from_corners_cornell_style() {
        // Opening edge from (0,0) to (0,−10) in (x, y-down): straight up, θ = +90° → −90°.
        let c = [[0.0, 0.0], [0.0, -10.0], [4.0, -10.0], [4.0, 0.0]];
        let r = GraspRect::from_corners(&c);
        assert_eq!(r.theta_rad, -FRAC_PI_2);
        assert_eq!(
            (r.width_px, r.jaw_px, r.x_px, r.y_px),
            (10.0, 4.0, 2.0, -5.0)
        );
    }

    #[test]
    fn new_canonicalises() {
        let r = GraspRect::new(1.0, 2.0, -3.0, -4.0, PI);
        assert_eq!((r.width_px, r.jaw_px), (3.0, 4.0));
        assert!(r.theta_rad.abs() < 1e-15);
        assert_eq!(r.area(), 12.0);
        assert!(r.is_finite());
        assert!(!GraspRect::new(f64::NAN, 0.0, 1.0, 1.0, 0.0).is_finite());
        assert!(!GraspRect::new(0.0, 0.0, f64::INFINITY, 1.0, 0.0).is_finite());
    }
}
