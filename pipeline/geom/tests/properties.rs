//! Property tests for the rectangle geometry.

use std::f64::consts::{FRAC_PI_2, PI};

use grasp_geom::{GraspRect, angle_diff_rad, iou_exact, iou_raster, wrap_half_pi};
use proptest::prelude::*;

fn rect_with(side: std::ops::Range<f64>) -> impl Strategy<Value = GraspRect> {
    (
        0.0..200.0f64,
        0.0..200.0f64,
        side.clone(),
        side,
        -4.0..4.0f64,
    )
        .prop_map(|(x, y, w, j, t)| GraspRect::new(x, y, w, j, t))
}

fn rect() -> impl Strategy<Value = GraspRect> {
    rect_with(0.5..80.0)
}

/// A pair that usually overlaps: B near A.
fn near_pair(side: std::ops::Range<f64>) -> impl Strategy<Value = (GraspRect, GraspRect)> {
    (
        rect_with(side.clone()),
        -30.0..30.0f64,
        -30.0..30.0f64,
        side.clone(),
        side,
        -4.0..4.0f64,
    )
        .prop_map(|(a, dx, dy, w, j, t)| (a, GraspRect::new(a.x_px + dx, a.y_px + dy, w, j, t)))
}

/// Rotates a rectangle by `phi` (counter-clockwise on screen) about `(px, py)`, then shifts it.
fn moved(r: &GraspRect, phi: f64, px: f64, py: f64, tx: f64, ty: f64) -> GraspRect {
    let (s, c) = phi.sin_cos();
    let (dx, dy) = (r.x_px - px, r.y_px - py);
    // Screen-CCW rotation in (x, y-down): the same map takes u(θ) to u(θ + φ).
    let x = px + dx * c + dy * s + tx;
    let y = py - dx * s + dy * c + ty;
    GraspRect::new(x, y, r.width_px, r.jaw_px, r.theta_rad + phi)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn iou_symmetric_and_bounded((a, b) in near_pair(0.5..80.0)) {
        let ab = iou_exact(&a, &b);
        let ba = iou_exact(&b, &a);
        prop_assert!((0.0..=1.0).contains(&ab));
        prop_assert!((ab - ba).abs() < 1e-9, "{ab} vs {ba}");
        let rab = iou_raster(&a, &b, None);
        prop_assert!((0.0..=1.0).contains(&rab));
        prop_assert_eq!(rab, iou_raster(&b, &a, None));
    }

    #[test]
    fn iou_identical_is_one(a in rect()) {
        prop_assert!((iou_exact(&a, &a) - 1.0).abs() < 1e-12);
        // Same rectangle written with θ + π.
        let flipped = GraspRect { theta_rad: a.theta_rad + PI, ..a };
        prop_assert!((iou_exact(&a, &flipped) - 1.0).abs() < 1e-9);
    }

    #[test]
    fn iou_invariant_under_rigid_motion(
        (a, b) in near_pair(0.5..80.0),
        phi in -PI..PI, px in -100.0..300.0f64, py in -100.0..300.0f64,
        tx in -500.0..500.0f64, ty in -500.0..500.0f64,
    ) {
        let before = iou_exact(&a, &b);
        let after = iou_exact(&moved(&a, phi, px, py, tx, ty), &moved(&b, phi, px, py, tx, ty));
        prop_assert!((before - after).abs() < 1e-7, "{before} vs {after}");
    }

    #[test]
    fn iou_zero_when_far_apart(a in rect(), b in rect(), dir in -PI..PI, gap in 0.0..1e4f64) {
        // Centres further apart than the sum of the half-diagonals.
        let reach = 0.5 * (a.width_px.hypot(a.jaw_px) + b.width_px.hypot(b.jaw_px)) + 1e-6 + gap;
        let b = GraspRect { x_px: a.x_px + reach * dir.cos(), y_px: a.y_px + reach * dir.sin(), ..b };
        prop_assert_eq!(iou_exact(&a, &b), 0.0);
        prop_assert_eq!(iou_raster(&a, &b, None), 0.0);
    }

    #[test]
    fn iou_never_nan(
        v in proptest::array::uniform10(prop_oneof![
            -1e6..1e6f64, Just(0.0), Just(1e-300), -1e150..1e150f64, -1e300..1e300f64, Just(-0.0)
        ]),
    ) {
        let a = GraspRect { x_px: v[0], y_px: v[1], width_px: v[2], jaw_px: v[3], theta_rad: v[4] };
        let b = GraspRect { x_px: v[5], y_px: v[6], width_px: v[7], jaw_px: v[8], theta_rad: v[9] };
        let r = iou_exact(&a, &b);
        prop_assert!((0.0..=1.0).contains(&r), "{r}");
    }

    #[test]
    fn angle_diff_bounded_and_symmetric(a in -20.0..20.0f64, b in -20.0..20.0f64) {
        let d = angle_diff_rad(a, b);
        prop_assert!((0.0..=FRAC_PI_2).contains(&d));
        prop_assert_eq!(d, angle_diff_rad(b, a));
        prop_assert!(angle_diff_rad(a, a + PI) < 1e-12);
        let w = wrap_half_pi(a);
        prop_assert!((-FRAC_PI_2..FRAC_PI_2).contains(&w));
        prop_assert!(angle_diff_rad(w, a) < 1e-12);
    }

    #[test]
    fn corners_round_trip(
        x in -500.0..500.0f64, y in -500.0..500.0f64,
        w in 0.01..300.0f64, j in 0.01..300.0f64, t in -10.0..10.0f64,
    ) {
        let r = GraspRect::new(x, y, w, j, t);
        let c = r.corners();
        prop_assert!(((c[1][0] - c[0][0]).hypot(c[1][1] - c[0][1]) - w).abs() < 1e-9);
        prop_assert!(((c[2][0] - c[1][0]).hypot(c[2][1] - c[1][1]) - j).abs() < 1e-9);
        let back = GraspRect::from_corners(&c);
        prop_assert!((back.x_px - r.x_px).abs() < 1e-9 && (back.y_px - r.y_px).abs() < 1e-9);
        prop_assert!((back.width_px - r.width_px).abs() < 1e-9);
        prop_assert!((back.jaw_px - r.jaw_px).abs() < 1e-9);
        prop_assert!((-FRAC_PI_2..FRAC_PI_2).contains(&back.theta_rad));
        // Equal modulo π (at ±π/2 the wrapped value may land on either end).
        prop_assert!(angle_diff_rad(back.theta_rad, r.theta_rad) < 1e-9);
        if r.theta_rad.abs() < FRAC_PI_2 - 1e-6 {
            prop_assert!((back.theta_rad - r.theta_rad).abs() < 1e-9);
        }
    }

    #[test]
    fn raster_close_to_exact_for_large_rects((a, b) in near_pair(40.0..120.0)) {
        // Keep both rectangles clear of the image's negative edge, where raster clips.
        let shift = |r: GraspRect| GraspRect { x_px: r.x_px + 200.0, y_px: r.y_px + 200.0, ..r };
        let (a, b) = (shift(a), shift(b));
        let e = iou_exact(&a, &b);
        let r = iou_raster(&a, &b, None);
        prop_assert!((e - r).abs() < 0.05, "exact {e} raster {r}");
    }
}
