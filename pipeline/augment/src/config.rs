//! The distributions augmentation parameters are drawn from.

use serde::{Deserialize, Serialize};

/// Where the crop window is centred before the random translation.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum CentreMode {
    /// The input image's centre, `((W − 1) / 2, (H − 1) / 2)`.
    #[default]
    Image,
    /// The centroid of the mask's foreground (the image centre when there is no mask or it
    /// is empty).
    Mask,
    /// The mean of the grasp centres (the image centre when there are none).
    Grasps,
}

/// Which rectangles are dropped after the transform.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum DropRule {
    /// Drop a rectangle when its centre leaves the output image (falls outside
    /// `[−0.5, W − 0.5) × [−0.5, H − 0.5)`, i.e. on no output pixel).
    #[default]
    Centre,
    /// Drop a rectangle when any of its four corners leaves the output image.
    AnyCorner,
}

/// Distributions of the augmentation parameters. Every draw is uniform over the given range;
/// [`crate::sample_params`] turns a config and a seeded generator into one
/// [`crate::TransformParams`]. Unknown keys are errors; every key has the default shown.
///
/// The geometric part is one similarity per sample: the crop window (side `crop_px`, centred
/// per `centre`, shifted by up to `translate · crop_px` per axis) is mirrored (`flip_h_prob`,
/// `flip_v_prob`), rotated by `rotation_deg` about its centre, zoomed by `zoom` and resized
/// onto the `output_size` image.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct AugmentConfig {
    /// Output image `[width, height]`, pixels. Default `[224, 224]`.
    pub output_size: [u32; 2],
    /// Input pixels that span the output's shorter side at zoom 1 (the crop window has the
    /// output's aspect ratio). Default `null`: the input's shorter side (the whole image
    /// for a square input and output).
    pub crop_px: Option<f64>,
    /// Where the crop window is centred before translation: `image`, `mask` or `grasps`.
    /// Default `image`.
    pub centre: CentreMode,
    /// Largest shift of the crop centre along each axis, as a fraction of `crop_px`.
    /// Default `0.1`.
    pub translate: f64,
    /// Rotation range `[lo, hi]`, degrees, counter-clockwise on screen. Default `[-180, 180]`.
    pub rotation_deg: [f64; 2],
    /// Zoom range `[lo, hi]` (> 1 magnifies). Default `[0.8, 1.2]`.
    pub zoom: [f64; 2],
    /// Probability of a left–right mirror. Default `0.5`.
    pub flip_h_prob: f64,
    /// Probability of a top–bottom mirror. Default `0.0` (with full rotations it adds
    /// nothing a left–right mirror does not).
    pub flip_v_prob: f64,
    /// Which rectangles are dropped: `centre` (centre leaves the output) or `any_corner`.
    /// Default `centre`.
    pub drop_rule: DropRule,
    /// Against aliasing when the transform shrinks the image by `1/s ≥ 2`: box-average RGB by
    /// the integer factor `f = ⌊1/s⌋` (at most 8) before the bilinear sampling (at the same
    /// image point, so labels are unaffected). Depth and mask are always nearest.
    /// Default `true`.
    pub antialias: bool,
    /// Brightness: RGB multiplied by a factor in `[1 − b, 1 + b]`, `b ∈ [0, 1]`. Default `0.2`.
    pub brightness: f64,
    /// Contrast: RGB pushed from / pulled towards its mean luminance by a factor in
    /// `[1 − c, 1 + c]`, `c ∈ [0, 1]`. Default `0.2`.
    pub contrast: f64,
    /// Saturation: each pixel pushed from / pulled towards its own luminance by a factor in
    /// `[1 − s, 1 + s]`, `s ∈ [0, 1]`. Default `0.0` (off).
    pub saturation: f64,
    /// Hue: chroma rotated (in YIQ) by an angle in `[−h, h]` degrees, `h ∈ [0, 180]`.
    /// Default `0.0` (off).
    pub hue_deg: f64,
    /// Standard deviation of the Gaussian noise added to valid depth, metres. Default `0.001`.
    pub depth_noise_sigma_m: f64,
    /// Number of depth dropout holes per sample, `[lo, hi]` inclusive. Default `[0, 3]`.
    pub depth_holes: [u32; 2],
    /// Radius range of a dropout hole, output pixels. Default `[2, 8]`.
    pub depth_hole_radius_px: [f64; 2],
}

impl Default for AugmentConfig {
    fn default() -> Self {
        AugmentConfig {
            output_size: [224, 224],
            crop_px: None,
            centre: CentreMode::Image,
            translate: 0.1,
            rotation_deg: [-180.0, 180.0],
            zoom: [0.8, 1.2],
            flip_h_prob: 0.5,
            flip_v_prob: 0.0,
            drop_rule: DropRule::Centre,
            antialias: true,
            brightness: 0.2,
            contrast: 0.2,
            saturation: 0.0,
            hue_deg: 0.0,
            depth_noise_sigma_m: 0.001,
            depth_holes: [0, 3],
            depth_hole_radius_px: [2.0, 8.0],
        }
    }
}

impl AugmentConfig {
    /// A config that changes nothing but the size: centre crop of the shorter side, resized
    /// to `output_size`; no randomness has any effect.
    pub fn resize_only(output_size: [u32; 2]) -> Self {
        AugmentConfig {
            output_size,
            translate: 0.0,
            rotation_deg: [0.0, 0.0],
            zoom: [1.0, 1.0],
            flip_h_prob: 0.0,
            flip_v_prob: 0.0,
            brightness: 0.0,
            contrast: 0.0,
            saturation: 0.0,
            hue_deg: 0.0,
            depth_noise_sigma_m: 0.0,
            depth_holes: [0, 0],
            ..AugmentConfig::default()
        }
    }

    /// Checks ranges; the message names the key.
    pub fn validate(&self) -> Result<(), String> {
        fn range(name: &str, r: [f64; 2], min: f64) -> Result<(), String> {
            if !(r[0].is_finite() && r[1].is_finite() && r[0] >= min && r[0] <= r[1]) {
                return Err(format!(
                    "{name}: expected finite [lo, hi] with {min} ≤ lo ≤ hi, got [{}, {}]",
                    r[0], r[1]
                ));
            }
            Ok(())
        }
        fn within(name: &str, v: f64, lo: f64, hi: f64) -> Result<(), String> {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return Err(format!("{name}: expected a value in [{lo}, {hi}], got {v}"));
            }
            Ok(())
        }
        let [w, h] = self.output_size;
        if w == 0 || h == 0 || w > 16384 || h > 16384 {
            return Err(format!(
                "output_size: expected 1..=16384 pixels per side, got [{w}, {h}]"
            ));
        }
        if let Some(c) = self.crop_px
            && !(c.is_finite() && c > 0.0)
        {
            return Err(format!("crop_px: expected a positive size, got {c}"));
        }
        within("translate", self.translate, 0.0, 10.0)?;
        range("rotation_deg", self.rotation_deg, f64::NEG_INFINITY)?;
        range("zoom", self.zoom, 0.0)?;
        if self.zoom[0] <= 0.0 {
            return Err(format!("zoom: lo must be > 0, got {}", self.zoom[0]));
        }
        within("flip_h_prob", self.flip_h_prob, 0.0, 1.0)?;
        within("flip_v_prob", self.flip_v_prob, 0.0, 1.0)?;
        within("brightness", self.brightness, 0.0, 1.0)?;
        within("contrast", self.contrast, 0.0, 1.0)?;
        within("saturation", self.saturation, 0.0, 1.0)?;
        within("hue_deg", self.hue_deg, 0.0, 180.0)?;
        within("depth_noise_sigma_m", self.depth_noise_sigma_m, 0.0, 10.0)?;
        if self.depth_holes[0] > self.depth_holes[1] || self.depth_holes[1] > 10_000 {
            return Err(format!(
                "depth_holes: expected [lo, hi] with lo ≤ hi ≤ 10000, got [{}, {}]",
                self.depth_holes[0], self.depth_holes[1]
            ));
        }
        range("depth_hole_radius_px", self.depth_hole_radius_px, 0.0)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_fill_in_and_unknown_keys_fail() {
        let c: AugmentConfig = serde_json::from_str(r#"{"zoom": [1.0, 2.0]}"#).unwrap();
        assert_eq!(c.zoom, [1.0, 2.0]);
        assert_eq!(c.output_size, [224, 224]);
        c.validate().unwrap();
        let e = serde_json::from_str::<AugmentConfig>(r#"{"zoomm": [1.0, 2.0]}"#).unwrap_err();
        assert!(e.to_string().contains("zoomm"), "{e}");
        assert!(AugmentConfig::default().validate().is_ok());
        assert!(AugmentConfig::resize_only([64, 32]).validate().is_ok());
    }

    #[test]
    fn validation_names_the_key() {
        let bad = AugmentConfig {
            zoom: [0.0, 1.0],
            ..AugmentConfig::default()
        };
        assert!(bad.validate().unwrap_err().starts_with("zoom"));
        let bad = AugmentConfig {
            rotation_deg: [10.0, -10.0],
            ..AugmentConfig::default()
        };
        assert!(bad.validate().unwrap_err().starts_with("rotation_deg"));
        let bad = AugmentConfig {
            flip_h_prob: 1.5,
            ..AugmentConfig::default()
        };
        assert!(bad.validate().unwrap_err().starts_with("flip_h_prob"));
    }
}
