//! The parameters of one augmentation, and how they are drawn.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::{Affine2, AugmentConfig, CentreMode, DropRule, Sample};

/// Photometric factors (RGB only), applied in this order: brightness, contrast, saturation,
/// hue. The identity is `1, 1, 1, 0`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Photometric {
    /// RGB multiplied by this.
    pub brightness: f64,
    /// `(rgb − mean luminance) · contrast + mean luminance`.
    pub contrast: f64,
    /// `(rgb − own luminance) · saturation + own luminance`.
    pub saturation: f64,
    /// Chroma rotation in YIQ, radians.
    pub hue_rad: f64,
}

impl Photometric {
    /// No change.
    pub const IDENTITY: Photometric = Photometric {
        brightness: 1.0,
        contrast: 1.0,
        saturation: 1.0,
        hue_rad: 0.0,
    };

    /// Whether this changes nothing.
    pub fn is_identity(&self) -> bool {
        *self == Self::IDENTITY
    }
}

/// A circular depth dropout hole, in output pixels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Hole {
    pub x_px: f64,
    pub y_px: f64,
    pub radius_px: f64,
}

/// Depth corruption, in the output image: Gaussian noise on valid pixels, then holes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct DepthNoise {
    /// Standard deviation of the additive noise, metres (0 = none).
    pub sigma_m: f64,
    /// Seed of the per-pixel noise field (`ChaCha8`, one standard normal per output pixel in
    /// row-major order, `rand_distr` Ziggurat).
    pub seed: u64,
    /// Pixels whose centre is within a hole become invalid (0).
    pub holes: Vec<Hole>,
}

/// Everything one augmentation does, fully determined: the JSON of this struct goes into
/// `scenes.augment_params`, and [`crate::apply`] with the same params on the same input
/// gives the same bytes.
///
/// The geometric map ([`TransformParams::affine`]) takes input pixel `p` to
///
/// ```text
/// p' = o + s · R(rotation) · F(flip_h, flip_v) · (p − centre)
/// ```
///
/// with `F` the mirror(s) about the crop centre, `R` the rotation counter-clockwise on
/// screen, `s = zoom · min(W', H') / crop_px` and `o = ((W' − 1) / 2, (H' − 1) / 2)` the
/// output centre (`W' × H'` = `output_size`): a similarity.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TransformParams {
    /// Output `[width, height]`, pixels.
    pub output_size: [u32; 2],
    /// Input point that lands on the output centre, pixels.
    pub centre_px: [f64; 2],
    /// Input pixels spanning the output's shorter side at zoom 1.
    pub crop_px: f64,
    /// Extra magnification (> 1 zooms in).
    pub zoom: f64,
    /// Rotation, radians, counter-clockwise on screen.
    pub rotation_rad: f64,
    /// Mirror left–right (before the rotation).
    pub flip_h: bool,
    /// Mirror top–bottom (before the rotation).
    pub flip_v: bool,
    /// Box-average RGB before sampling when shrinking (see
    /// [`crate::AugmentConfig::antialias`]).
    pub antialias: bool,
    /// Which rectangles are dropped.
    pub drop_rule: DropRule,
    pub photometric: Photometric,
    pub depth: DepthNoise,
}

impl TransformParams {
    /// Centre crop of the shorter side resized to `output_size`, nothing else.
    pub fn resize_only(input_size: [u32; 2], output_size: [u32; 2]) -> Self {
        TransformParams {
            output_size,
            centre_px: image_centre(input_size),
            crop_px: f64::from(input_size[0].min(input_size[1])),
            zoom: 1.0,
            rotation_rad: 0.0,
            flip_h: false,
            flip_v: false,
            antialias: true,
            drop_rule: DropRule::Centre,
            photometric: Photometric::IDENTITY,
            depth: DepthNoise {
                sigma_m: 0.0,
                seed: 0,
                holes: Vec::new(),
            },
        }
    }

    /// Input→output scale factor `s`.
    pub fn scale(&self) -> f64 {
        self.zoom * f64::from(self.output_size[0].min(self.output_size[1])) / self.crop_px
    }

    /// The geometric map from input to output pixels (see the type's docs).
    pub fn affine(&self) -> Affine2 {
        let [ow, oh] = self.output_size;
        let flip = Affine2::scale_xy(
            if self.flip_h { -1.0 } else { 1.0 },
            if self.flip_v { -1.0 } else { 1.0 },
        );
        Affine2::translate(-self.centre_px[0], -self.centre_px[1])
            .then(&flip)
            .then(&Affine2::rotate(self.rotation_rad))
            .then(&Affine2::scale(self.scale()))
            .then(&Affine2::translate(
                (f64::from(ow) - 1.0) / 2.0,
                (f64::from(oh) - 1.0) / 2.0,
            ))
    }
}

/// The centre `((W − 1) / 2, (H − 1) / 2)` of an image of `size` pixels.
pub fn image_centre(size: [u32; 2]) -> [f64; 2] {
    [
        (f64::from(size[0]) - 1.0) / 2.0,
        (f64::from(size[1]) - 1.0) / 2.0,
    ]
}

/// The generator of one sample: `ChaCha8` keyed by the BLAKE3 hash of
/// `(seed, scene_id, index)`, where `index` is the copy index in the `augment` stage and the
/// epoch in the training loader. Results therefore depend only on these three values, not on
/// thread count or processing order.
pub fn sample_rng(seed: u64, scene_id: &str, index: u64) -> ChaCha8Rng {
    let mut h = blake3::Hasher::new();
    h.update(b"grasp-augment/sample-rng/v1");
    h.update(&seed.to_le_bytes());
    h.update(&(scene_id.len() as u64).to_le_bytes());
    h.update(scene_id.as_bytes());
    h.update(&index.to_le_bytes());
    ChaCha8Rng::from_seed(*h.finalize().as_bytes())
}

/// Uniform in `[lo, hi)` (exactly `lo` when `lo == hi`); one draw either way.
fn uniform(rng: &mut impl Rng, lo: f64, hi: f64) -> f64 {
    let u: f64 = rng.random();
    lo + (hi - lo) * u
}

/// Draws one [`TransformParams`] from `cfg` for `sample` (its size, and its mask or grasps
/// when `cfg.centre` asks for them). The draws happen in a fixed order, each one made whether
/// or not its range is degenerate: translation x, y; rotation; zoom; flip h; flip v;
/// brightness; contrast; saturation; hue; depth-noise seed; hole count; each hole's x, y,
/// radius.
pub fn sample_params(cfg: &AugmentConfig, sample: &Sample, rng: &mut impl Rng) -> TransformParams {
    let size = sample.size();
    let [ow, oh] = cfg.output_size;
    let crop_px = cfg
        .crop_px
        .unwrap_or_else(|| f64::from(size[0].min(size[1])));
    let base = match cfg.centre {
        CentreMode::Image => None,
        CentreMode::Mask => sample.mask.as_ref().and_then(mask_centroid),
        CentreMode::Grasps => {
            let n = sample.grasps.len() as f64;
            (n > 0.0).then(|| {
                let (sx, sy) = sample
                    .grasps
                    .iter()
                    .fold((0.0, 0.0), |(x, y), g| (x + g.rect.x_px, y + g.rect.y_px));
                [sx / n, sy / n]
            })
        }
    }
    .unwrap_or_else(|| image_centre(size));
    let t = cfg.translate * crop_px;
    let dx = uniform(rng, -t, t);
    let dy = uniform(rng, -t, t);
    let rotation_rad = uniform(rng, cfg.rotation_deg[0], cfg.rotation_deg[1]).to_radians();
    let zoom = uniform(rng, cfg.zoom[0], cfg.zoom[1]);
    let flip_h = uniform(rng, 0.0, 1.0) < cfg.flip_h_prob;
    let flip_v = uniform(rng, 0.0, 1.0) < cfg.flip_v_prob;
    let brightness = 1.0 + uniform(rng, -cfg.brightness, cfg.brightness);
    let contrast = 1.0 + uniform(rng, -cfg.contrast, cfg.contrast);
    let saturation = 1.0 + uniform(rng, -cfg.saturation, cfg.saturation);
    let hue_rad = uniform(rng, -cfg.hue_deg, cfg.hue_deg).to_radians();
    let noise_seed: u64 = rng.random();
    let [hlo, hhi] = cfg.depth_holes;
    let hhi = hhi.max(hlo);
    let span = f64::from(hhi - hlo) + 1.0;
    let n_holes = hlo + (uniform(rng, 0.0, span) as u32).min(hhi - hlo);
    let mut holes: Vec<Hole> = (0..n_holes)
        .map(|_| Hole {
            x_px: uniform(rng, -0.5, f64::from(ow) - 0.5),
            y_px: uniform(rng, -0.5, f64::from(oh) - 0.5),
            radius_px: uniform(
                rng,
                cfg.depth_hole_radius_px[0],
                cfg.depth_hole_radius_px[1],
            ),
        })
        .collect();
    if sample.depth_m.is_none() {
        holes.clear();
    }
    TransformParams {
        output_size: cfg.output_size,
        centre_px: [base[0] + dx, base[1] + dy],
        crop_px,
        zoom,
        rotation_rad,
        flip_h,
        flip_v,
        antialias: cfg.antialias,
        drop_rule: cfg.drop_rule,
        photometric: Photometric {
            brightness,
            contrast,
            saturation,
            hue_rad,
        },
        depth: DepthNoise {
            sigma_m: if sample.depth_m.is_some() {
                cfg.depth_noise_sigma_m
            } else {
                0.0
            },
            seed: noise_seed,
            holes,
        },
    }
}

/// Centroid of the non-zero pixels, or `None` for an empty mask.
fn mask_centroid(mask: &image::GrayImage) -> Option<[f64; 2]> {
    let (mut n, mut sx, mut sy) = (0u64, 0u64, 0u64);
    for (y, row) in mask.rows().enumerate() {
        for (x, p) in row.enumerate() {
            if p.0[0] != 0 {
                n += 1;
                sx += x as u64;
                sy += y as u64;
            }
        }
    }
    (n > 0).then(|| [sx as f64 / n as f64, sy as f64 / n as f64])
}
