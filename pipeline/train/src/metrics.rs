//! Scoring a top-1 prediction against all ground-truth rectangles of an image.

use grasp_geom::{GraspRect, SuccessRule, angle_diff_rad, iou_exact};

/// Scores of one image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImageScore {
    /// Best exact IoU against any ground truth (0 for none).
    pub iou: f64,
    /// Angle difference (modulo π) to the ground truth of best IoU (the nearest angle when
    /// none overlaps), radians.
    pub angle_err_rad: f64,
    /// Correct under the rectangle metric (IoU > 0.25 and angle < 30° for some ground truth).
    pub correct: bool,
}

/// Scores `pred` against `gts` (the image's successful rectangles).
pub fn score(pred: &GraspRect, gts: &[GraspRect], rule: &SuccessRule) -> ImageScore {
    let mut best: Option<(f64, f64)> = None;
    let mut nearest_angle = f64::INFINITY;
    for gt in gts {
        let iou = iou_exact(pred, gt);
        let ang = angle_diff_rad(pred.theta_rad, gt.theta_rad);
        nearest_angle = nearest_angle.min(ang);
        if iou > 0.0 && best.is_none_or(|(b, _)| iou > b) {
            best = Some((iou, ang));
        }
    }
    let (iou, angle_err_rad) =
        best.unwrap_or((0.0, if gts.is_empty() { 0.0 } else { nearest_angle }));
    ImageScore {
        iou,
        angle_err_rad,
        correct: rule.is_correct(pred, gts),
    }
}

/// Running means over images.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Tally {
    pub images: usize,
    pub iou_sum: f64,
    pub angle_sum_rad: f64,
    pub correct: usize,
    /// Sum over batches of (batch loss × batch images), likewise for mse.
    pub loss_sum: f64,
    pub mse_sum: f64,
    pub loss_images: usize,
}

impl Tally {
    pub fn add(&mut self, s: &ImageScore) {
        self.images += 1;
        self.iou_sum += s.iou;
        self.angle_sum_rad += s.angle_err_rad;
        self.correct += usize::from(s.correct);
    }

    pub fn add_loss(&mut self, loss: f64, mse: f64, images: usize) {
        self.loss_sum += loss * images as f64;
        self.mse_sum += mse * images as f64;
        self.loss_images += images;
    }

    fn mean(sum: f64, n: usize) -> Option<f64> {
        (n > 0).then(|| sum / n as f64)
    }

    pub fn loss(&self) -> Option<f64> {
        Self::mean(self.loss_sum, self.loss_images)
    }
    pub fn mse(&self) -> Option<f64> {
        Self::mean(self.mse_sum, self.loss_images)
    }
    pub fn mean_iou(&self) -> Option<f64> {
        Self::mean(self.iou_sum, self.images)
    }
    pub fn mean_angle_err_deg(&self) -> Option<f64> {
        Self::mean(self.angle_sum_rad.to_degrees(), self.images)
    }
    pub fn accuracy(&self) -> Option<f64> {
        Self::mean(self.correct as f64, self.images)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scores_against_the_best_ground_truth() {
        let rule = SuccessRule::default();
        let gts = [
            GraspRect::new(200.0, 200.0, 40.0, 20.0, 0.0),
            GraspRect::new(50.0, 50.0, 40.0, 20.0, 0.3),
        ];
        let s = score(&GraspRect::new(50.0, 50.0, 40.0, 20.0, 0.3), &gts, &rule);
        assert!((s.iou - 1.0).abs() < 1e-9 && s.angle_err_rad < 1e-12 && s.correct);
        let far = score(&GraspRect::new(500.0, 500.0, 40.0, 20.0, 0.25), &gts, &rule);
        assert_eq!(far.iou, 0.0);
        assert!((far.angle_err_rad - 0.05).abs() < 1e-9);
        assert!(!far.correct);
        let mut t = Tally::default();
        t.add(&s);
        t.add(&far);
        assert_eq!(t.accuracy(), Some(0.5));
        assert!(!score(&gts[0], &[], &rule).correct);
    }
}
