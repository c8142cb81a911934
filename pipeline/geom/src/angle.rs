//! Angle arithmetic modulo π (a grasp rectangle is symmetric under a half turn).

use std::f64::consts::{FRAC_PI_2, PI};

/// Wraps an angle into `[−π/2, π/2)` (equivalent modulo π). `π/2` maps to `−π/2`;
/// `−π/2` stays. Non-finite input gives NaN.
pub fn wrap_half_pi(theta_rad: f64) -> f64 {
    // `rem_euclid` is in [0, π] (it may return π itself by rounding for inputs just below
    // a multiple of π), so the shifted value is in [−π/2, π/2]; fold the top end down.
    let r = (theta_rad + FRAC_PI_2).rem_euclid(PI) - FRAC_PI_2;
    if r >= FRAC_PI_2 { r - PI } else { r }
}

/// Difference between two grasp angles modulo π, in `[0, π/2]`: 0 and π are the same
/// grasp; 89° and −89° are 2° apart. Exactly symmetric in its arguments.
pub fn angle_diff_rad(a: f64, b: f64) -> f64 {
    // |a − b| is bit-identical for (a, b) and (b, a), which makes the result symmetric.
    let d = (a - b).abs().rem_euclid(PI);
    d.min(PI - d)
}

#[cfg(test)]
mod tests {
    use super::*;

    const DEG: f64 = PI / 180.0;

    #[test]
    fn wrap_edges() {
        assert_eq!(wrap_half_pi(FRAC_PI_2), -FRAC_PI_2);
        assert_eq!(wrap_half_pi(-FRAC_PI_2), -FRAC_PI_2);
        assert_eq!(wrap_half_pi(0.0), 0.0);
        assert!((wrap_half_pi(PI) - 0.0).abs() < 1e-15);
        assert!((wrap_half_pi(-PI) - 0.0).abs() < 1e-15);
        assert!((wrap_half_pi(3.0 * FRAC_PI_2) + FRAC_PI_2).abs() < 1e-15);
        assert!((wrap_half_pi(100.0 * DEG) - (-80.0 * DEG)).abs() < 1e-12);
        assert!((wrap_half_pi(-100.0 * DEG) - (80.0 * DEG)).abs() < 1e-12);
        assert!(wrap_half_pi(f64::NAN).is_nan());
        assert!(wrap_half_pi(f64::INFINITY).is_nan());
    }

    #[test]
    fn wrap_range_near_boundaries() {
        for k in -20..=20 {
            let base = f64::from(k) * FRAC_PI_2;
            for t in [
                base,
                base.next_up(),
                base.next_down(),
                base + 1e-9,
                base - 1e-9,
            ] {
                let w = wrap_half_pi(t);
                assert!((-FRAC_PI_2..FRAC_PI_2).contains(&w), "{t} -> {w}");
                assert!(angle_diff_rad(w, t) < 1e-12);
            }
        }
    }

    #[test]
    fn diff_cases() {
        assert_eq!(angle_diff_rad(0.0, 0.0), 0.0);
        assert!(angle_diff_rad(0.0, PI) < 1e-15);
        assert!((angle_diff_rad(89.0 * DEG, -89.0 * DEG) - 2.0 * DEG).abs() < 1e-12);
        assert!((angle_diff_rad(-89.0 * DEG, 89.0 * DEG) - 2.0 * DEG).abs() < 1e-12);
        assert!((angle_diff_rad(FRAC_PI_2, 0.0) - FRAC_PI_2).abs() < 1e-15);
        assert!((angle_diff_rad(10.0 * DEG, 40.0 * DEG) - 30.0 * DEG).abs() < 1e-12);
        assert!((angle_diff_rad(10.0 * DEG, 370.0 * DEG)).abs() < 1e-12);
    }
}
