//! The rectangle-metric grasp success rule.

use crate::angle::angle_diff_rad;
use crate::exact::iou_exact;
use crate::rect::GraspRect;

/// The "rectangle metric": a predicted grasp is correct when, for some ground-truth
/// rectangle, the exact IoU is **above** `iou_threshold` and the angle difference (modulo π)
/// is **below** `angle_threshold_rad`. Both comparisons are strict. (GG-CNN rejects only
/// angle differences strictly above its threshold, so the two differ exactly at the
/// threshold; GG-CNN also uses the raster IoU, see the crate docs.)
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SuccessRule {
    /// IoU must exceed this (default 0.25).
    pub iou_threshold: f64,
    /// Angle difference must be below this, radians (default 30° = π/6).
    pub angle_threshold_rad: f64,
}

impl Default for SuccessRule {
    fn default() -> Self {
        Self {
            iou_threshold: 0.25,
            angle_threshold_rad: 30f64.to_radians(),
        }
    }
}

impl SuccessRule {
    /// Whether `pred` matches this one ground-truth rectangle.
    pub fn matches(&self, pred: &GraspRect, gt: &GraspRect) -> bool {
        // The angle test is cheap and rejects most pairs before any clipping.
        angle_diff_rad(pred.theta_rad, gt.theta_rad) < self.angle_threshold_rad
            && iou_exact(pred, gt) > self.iou_threshold
    }

    /// Whether `pred` matches ANY of the ground-truth rectangles (false for none).
    pub fn is_correct(&self, pred: &GraspRect, gts: &[GraspRect]) -> bool {
        gts.iter().any(|gt| self.matches(pred, gt))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_6;

    #[test]
    fn default_thresholds() {
        let d = SuccessRule::default();
        assert_eq!(d.iou_threshold, 0.25);
        assert!((d.angle_threshold_rad - FRAC_PI_6).abs() < 1e-15);
    }

    #[test]
    fn matches_and_any() {
        let rule = SuccessRule::default();
        let gt = GraspRect::new(50.0, 50.0, 40.0, 20.0, 0.0);
        let near = GraspRect::new(52.0, 50.0, 40.0, 20.0, 0.2);
        assert!(rule.matches(&near, &gt));
        // Same place, angle off by 50°: fails on angle although IoU is large.
        let turned = GraspRect::new(50.0, 50.0, 40.0, 20.0, 50f64.to_radians());
        assert!(iou_exact(&turned, &gt) > 0.25);
        assert!(!rule.matches(&turned, &gt));
        // Right angle, far away: fails on IoU.
        let far = GraspRect::new(150.0, 50.0, 40.0, 20.0, 0.0);
        assert!(!rule.matches(&far, &gt));
        // Angle wraps: 89° vs −89° is 2°.
        let a = GraspRect::new(0.0, 0.0, 40.0, 20.0, 89f64.to_radians());
        let b = GraspRect::new(0.0, 0.0, 40.0, 20.0, -89f64.to_radians());
        assert!(rule.matches(&a, &b));
        assert!(rule.is_correct(&near, &[far, turned, gt]));
        assert!(!rule.is_correct(&near, &[far, turned]));
        assert!(!rule.is_correct(&near, &[]));
        // Strict IoU threshold: IoU exactly 1/3 with a 1/3 threshold fails.
        let strict = SuccessRule {
            iou_threshold: 1.0 / 3.0,
            ..rule
        };
        let h0 = GraspRect::new(0.0, 0.0, 10.0, 10.0, 0.0);
        let h1 = GraspRect::new(5.0, 0.0, 10.0, 10.0, 0.0);
        assert_eq!(iou_exact(&h0, &h1), 1.0 / 3.0);
        assert!(rule.matches(&h0, &h1));
        assert!(!strict.matches(&h0, &h1));
    }
}
