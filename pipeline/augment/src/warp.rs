//! Applying an affine to a sample's pixels and labels, then the photometric and depth noise.

use image::{GrayImage, RgbImage};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::{Affine2, DepthNoise, DropRule, Photometric, Sample, SampleGrasp, TransformParams};

/// How [`warp`] resamples and which labels it keeps.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WarpOptions {
    /// When the map shrinks by `1/s ≥ 2`, box-average RGB by `f = ⌊1/s⌋` (at most 8) before
    /// the bilinear sampling, against aliasing.
    pub antialias: bool,
    pub drop_rule: DropRule,
}

impl Default for WarpOptions {
    fn default() -> Self {
        WarpOptions {
            antialias: true,
            drop_rule: DropRule::Centre,
        }
    }
}

/// Applies one augmentation: the geometric map of `params` ([`TransformParams::affine`])
/// through [`warp`], then the photometric factors (RGB, on pixels that came from the input
/// image) and the depth noise and holes (on valid depth). Returns the new sample and the
/// number of rectangles dropped by `params.drop_rule`.
///
/// Deterministic: the same sample and params give bit-identical output on any thread.
/// Panics if `sample` breaks the size invariants of [`Sample`] (see [`Sample::check`]).
pub fn apply(sample: &Sample, params: &TransformParams) -> (Sample, usize) {
    let m = params.affine();
    let options = WarpOptions {
        antialias: params.antialias,
        drop_rule: params.drop_rule,
    };
    let (mut out, inside, dropped) = warp_inner(sample, &m, params.output_size, options);
    if !params.photometric.is_identity() {
        photometric(&mut out.rgb, &inside, &params.photometric);
    }
    if let Some(depth) = out.depth_m.as_mut() {
        depth_noise(depth, params.output_size, &params.depth);
    }
    (out, dropped)
}

/// Resamples `sample` into an `out_size` image through `m` (input → output pixels):
///
/// * each output pixel centre `q` reads the input at `p = m⁻¹(q)`; an output pixel is
///   *inside* when `p` lies in the input image (`[−0.5, W − 0.5) × [−0.5, H − 0.5)`, i.e. the
///   nearest input pixel exists) and gets `0` (black / invalid depth / background) otherwise;
/// * RGB: bilinear (edges replicated within the image); with `options.antialias` and a
///   shrink of `1/s ≥ 2`, bilinear on the image box-averaged by `f = ⌊1/s⌋` (at most 8),
///   at the same image point;
/// * depth and mask: nearest input pixel, so depth never blends foreground with background
///   and invalid (0) depth stays exactly 0;
/// * labels: [`Affine2::map_rect`]; non-finite results and those `options.drop_rule` rejects
///   are dropped (returned count).
///
/// Panics if `m` is singular or `sample` breaks the [`Sample`] invariants.
pub fn warp(
    sample: &Sample,
    m: &Affine2,
    out_size: [u32; 2],
    options: WarpOptions,
) -> (Sample, usize) {
    let (out, _, dropped) = warp_inner(sample, m, out_size, options);
    (out, dropped)
}

/// Marks an output pixel with no source pixel.
const OUTSIDE: usize = usize::MAX;

fn warp_inner(
    sample: &Sample,
    m: &Affine2,
    out_size: [u32; 2],
    options: WarpOptions,
) -> (Sample, Vec<bool>, usize) {
    sample.check().expect("sample invariants");
    let inv = m.inverse().expect("augmentation affine must be invertible");
    let [iw, ih] = sample.size();
    let [ow, oh] = out_size;
    let (iw, ih, ow, oh) = (iw as usize, ih as usize, ow as usize, oh as usize);

    // Nearest source index per output pixel (OUTSIDE = none): shared by all three images.
    let mut src: Vec<usize> = Vec::with_capacity(ow * oh);
    for v in 0..oh {
        for u in 0..ow {
            let [x, y] = inv.apply([u as f64, v as f64]);
            let (xi, yi) = ((x + 0.5).floor(), (y + 0.5).floor());
            let ok = xi >= 0.0 && yi >= 0.0 && xi < iw as f64 && yi < ih as f64;
            src.push(if ok {
                yi as usize * iw + xi as usize
            } else {
                OUTSIDE
            });
        }
    }
    let inside: Vec<bool> = src.iter().map(|&i| i != OUTSIDE).collect();

    let rgb = warp_rgb(&sample.rgb, &inv, [ow, oh], &inside, options.antialias);
    let depth_m = sample.depth_m.as_ref().map(|d| {
        src.iter()
            .map(|&i| if i == OUTSIDE { 0.0 } else { d[i] })
            .collect::<Vec<f32>>()
    });
    let mask = sample.mask.as_ref().map(|mk| {
        let raw = mk.as_raw();
        let data = src
            .iter()
            .map(|&i| if i == OUTSIDE { 0 } else { raw[i] })
            .collect();
        GrayImage::from_raw(ow as u32, oh as u32, data).expect("size")
    });

    let (wf, hf) = (ow as f64, oh as f64);
    let on_image = |p: [f64; 2]| p[0] >= -0.5 && p[1] >= -0.5 && p[0] < wf - 0.5 && p[1] < hf - 0.5;
    let mut dropped = 0;
    let mut grasps = Vec::with_capacity(sample.grasps.len());
    for g in &sample.grasps {
        let rect = m.map_rect(&g.rect);
        let keep = rect.is_finite()
            && match options.drop_rule {
                DropRule::Centre => on_image([rect.x_px, rect.y_px]),
                DropRule::AnyCorner => rect.corners().iter().all(|&c| on_image(c)),
            };
        if keep {
            grasps.push(SampleGrasp { rect, ..*g });
        } else {
            dropped += 1;
        }
    }
    (
        Sample {
            rgb,
            depth_m,
            mask,
            grasps,
        },
        inside,
        dropped,
    )
}

/// Bilinear sample of an RGB8 buffer at `(x, y)`, clamped to the pixel-centre range (edges
/// replicate). Exact (no rounding) at integer coordinates.
#[inline]
fn bilinear(src: &[u8], w: usize, h: usize, x: f64, y: f64) -> [f32; 3] {
    let x = x.clamp(0.0, (w - 1) as f64);
    let y = y.clamp(0.0, (h - 1) as f64);
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
    let (r0, r1) = (y0 * w, y1 * w);
    let mut out = [0.0f32; 3];
    for (ch, o) in out.iter_mut().enumerate() {
        let p = |i: usize| f32::from(src[i * 3 + ch]);
        let top = p(r0 + x0) + (p(r0 + x1) - p(r0 + x0)) * fx;
        let bot = p(r1 + x0) + (p(r1 + x1) - p(r1 + x0)) * fx;
        *o = top + (bot - top) * fy;
    }
    out
}

/// Bilinear sample of an interleaved RGB `f32` buffer (same rules as [`bilinear`]).
#[inline]
fn bilinear_f32(src: &[f32], w: usize, h: usize, x: f64, y: f64) -> [f32; 3] {
    let x = x.clamp(0.0, (w - 1) as f64);
    let y = y.clamp(0.0, (h - 1) as f64);
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
    let (r0, r1) = (y0 * w, y1 * w);
    let mut out = [0.0f32; 3];
    for (ch, o) in out.iter_mut().enumerate() {
        let p = |i: usize| src[i * 3 + ch];
        let top = p(r0 + x0) + (p(r0 + x1) - p(r0 + x0)) * fx;
        let bot = p(r1 + x0) + (p(r1 + x1) - p(r1 + x0)) * fx;
        *o = top + (bot - top) * fy;
    }
    out
}

/// The image box-averaged over `f × f` blocks (`f32`, so no extra rounding): level pixel
/// `(i, j)` is the mean of input pixels `[f·i, f·i + f) × [f·j, f·j + f)`, centred at input
/// coordinate `f·i + (f − 1) / 2`. Columns and rows past the last whole block are left out
/// (fewer than `f` at the right and bottom edges; sampling there clamps to the last block).
/// Returns the level and `[level width, level height, block width, block height]` (the
/// block is smaller than `f` only for an image smaller than `f`).
fn box_level(img: &RgbImage, f: usize) -> (Vec<f32>, [usize; 4]) {
    let (iw, ih) = (img.width() as usize, img.height() as usize);
    let (lw, lh) = ((iw / f).max(1), (ih / f).max(1));
    let (fw, fh) = (f.min(iw), f.min(ih));
    let src = img.as_raw();
    let mut level = vec![0.0f32; lw * lh * 3];
    let mut row = vec![0u32; lw * 3];
    let norm = 1.0 / (fw * fh) as f32;
    for ly in 0..lh {
        row.fill(0);
        for y in ly * fh..ly * fh + fh {
            let line = &src[y * iw * 3..(y * iw + lw * fw) * 3];
            for (lx, block) in line.chunks_exact(fw * 3).enumerate() {
                for px in block.chunks_exact(3) {
                    for c in 0..3 {
                        row[lx * 3 + c] += u32::from(px[c]);
                    }
                }
            }
        }
        for (o, v) in level[ly * lw * 3..(ly + 1) * lw * 3].iter_mut().zip(&row) {
            *o = *v as f32 * norm;
        }
    }
    (level, [lw, lh, fw, fh])
}

/// RGB through `inv` (output → input). With `antialias` and a shrink of `1/s ≥ 2`, the
/// input is first box-averaged by `f = ⌊1/s⌋` (at most 8) and the averaged level sampled
/// bilinearly at `(p − (f − 1)/2) / f`, the same point of the image; else the input is
/// sampled bilinearly. Pixels not `inside` stay black.
fn warp_rgb(
    img: &RgbImage,
    inv: &Affine2,
    [ow, oh]: [usize; 2],
    inside: &[bool],
    antialias: bool,
) -> RgbImage {
    let (iw, ih) = (img.width() as usize, img.height() as usize);
    // inv's scale is 1/s.
    let f = if antialias {
        (inv.scale_factor() + 1e-9).floor().clamp(1.0, 8.0) as usize
    } else {
        1
    };
    let mut out = vec![0u8; ow * oh * 3];
    let mut put = |o: usize, px: [f32; 3]| {
        for c in 0..3 {
            out[o * 3 + c] = px[c].round().clamp(0.0, 255.0) as u8;
        }
    };
    if f == 1 {
        let src = img.as_raw();
        for v in 0..oh {
            for u in 0..ow {
                let o = v * ow + u;
                if inside[o] {
                    let [x, y] = inv.apply([u as f64, v as f64]);
                    put(o, bilinear(src, iw, ih, x, y));
                }
            }
        }
    } else {
        let (level, [lw, lh, fw, fh]) = box_level(img, f);
        let (fw, fh) = (fw as f64, fh as f64);
        let to_level = inv.then(
            &Affine2::translate(-(fw - 1.0) / 2.0, -(fh - 1.0) / 2.0)
                .then(&Affine2::scale_xy(1.0 / fw, 1.0 / fh)),
        );
        for v in 0..oh {
            for u in 0..ow {
                let o = v * ow + u;
                if inside[o] {
                    let [x, y] = to_level.apply([u as f64, v as f64]);
                    put(o, bilinear_f32(&level, lw, lh, x, y));
                }
            }
        }
    }
    RgbImage::from_raw(ow as u32, oh as u32, out).expect("size")
}

const LUMA: [f32; 3] = [0.299, 0.587, 0.114];

fn luma(p: [f32; 3]) -> f32 {
    LUMA[0] * p[0] + LUMA[1] * p[1] + LUMA[2] * p[2]
}

fn clamp255(p: [f32; 3]) -> [f32; 3] {
    p.map(|v| v.clamp(0.0, 255.0))
}

/// Brightness, contrast, saturation, hue (in that order, each clamped to [0, 255]) on the
/// pixels marked `inside`; each factor equal to its identity value is skipped exactly.
fn photometric(img: &mut RgbImage, inside: &[bool], ph: &Photometric) {
    let b = ph.brightness as f32;
    // After brightness, each channel value is a function of the input byte alone.
    let bright: [f32; 256] = std::array::from_fn(|v| {
        let v = v as f32;
        if ph.brightness == 1.0 {
            v
        } else {
            (v * b).clamp(0.0, 255.0)
        }
    });
    let raw: &mut [u8] = img;
    let mean = if ph.contrast == 1.0 {
        0.0
    } else {
        let (mut sum, mut n) = (0.0f64, 0usize);
        for (p, _) in raw.chunks_exact(3).zip(inside).filter(|(_, i)| **i) {
            sum += f64::from(luma([
                bright[p[0] as usize],
                bright[p[1] as usize],
                bright[p[2] as usize],
            ]));
            n += 1;
        }
        if n > 0 { (sum / n as f64) as f32 } else { 0.0 }
    };
    let c = ph.contrast as f32;
    // Brightness then contrast, per channel value.
    let bc: [f32; 256] = std::array::from_fn(|v| {
        let x = bright[v];
        if ph.contrast == 1.0 {
            x
        } else {
            ((x - mean) * c + mean).clamp(0.0, 255.0)
        }
    });
    if ph.saturation == 1.0 && ph.hue_rad == 0.0 {
        let lut: [u8; 256] = std::array::from_fn(|v| bc[v].round() as u8);
        for (p, _) in raw.chunks_exact_mut(3).zip(inside).filter(|(_, i)| **i) {
            for v in p {
                *v = lut[*v as usize];
            }
        }
        return;
    }
    let s = ph.saturation as f32;
    let hue = (ph.hue_rad != 0.0).then(|| hue_matrix(ph.hue_rad));
    for (p, _) in raw.chunks_exact_mut(3).zip(inside).filter(|(_, i)| **i) {
        let mut q = [bc[p[0] as usize], bc[p[1] as usize], bc[p[2] as usize]];
        if ph.saturation != 1.0 {
            let g = luma(q);
            q = clamp255(q.map(|v| (v - g) * s + g));
        }
        if let Some(m) = &hue {
            let r = q;
            q = clamp255([0, 1, 2].map(|k| m[k][0] * r[0] + m[k][1] * r[1] + m[k][2] * r[2]));
        }
        for k in 0..3 {
            p[k] = q[k].round() as u8;
        }
    }
}

/// RGB → YIQ, rotate the chroma (I, Q) by `h`, → RGB, as one matrix.
fn hue_matrix(h: f64) -> [[f32; 3]; 3] {
    const TO_YIQ: [[f64; 3]; 3] = [
        [0.299, 0.587, 0.114],
        [0.595_716, -0.274_453, -0.321_263],
        [0.211_456, -0.522_591, 0.311_135],
    ];
    // The exact inverse of TO_YIQ, so a zero rotation is the identity up to rounding.
    let inv = invert3(TO_YIQ);
    let (s, c) = h.sin_cos();
    let rot = [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]];
    let mul = |a: [[f64; 3]; 3], b: [[f64; 3]; 3]| {
        let mut o = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                o[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
            }
        }
        o
    };
    mul(inv, mul(rot, TO_YIQ)).map(|r| r.map(|v| v as f32))
}

fn invert3(m: [[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
    let cof =
        |r0: usize, r1: usize, c0: usize, c1: usize| m[r0][c0] * m[r1][c1] - m[r0][c1] * m[r1][c0];
    [
        [
            cof(1, 2, 1, 2) / det,
            -cof(0, 2, 1, 2) / det,
            cof(0, 1, 1, 2) / det,
        ],
        [
            -cof(1, 2, 0, 2) / det,
            cof(0, 2, 0, 2) / det,
            -cof(0, 1, 0, 2) / det,
        ],
        [
            cof(1, 2, 0, 1) / det,
            -cof(0, 2, 0, 1) / det,
            cof(0, 1, 0, 1) / det,
        ],
    ]
}

/// Gaussian noise on valid depth (a value the noise would push to ≤ 0 keeps its old value,
/// so valid stays valid), then holes (pixels whose centre is within a hole become 0).
/// Invalid (0) depth stays 0.
fn depth_noise(depth: &mut [f32], [w, h]: [u32; 2], noise: &DepthNoise) {
    if noise.sigma_m > 0.0 {
        let mut rng = ChaCha8Rng::seed_from_u64(noise.seed);
        let sigma = noise.sigma_m;
        for d in depth.iter_mut() {
            // One standard normal (Ziggurat) per pixel, valid or not, so the field does not
            // depend on which pixels are valid.
            let n: f64 = rng.sample(StandardNormal);
            if *d > 0.0 {
                let v = (f64::from(*d) + sigma * n) as f32;
                if v > 0.0 && v.is_finite() {
                    *d = v;
                }
            }
        }
    }
    let (w, h) = (w as usize, h as usize);
    for hole in &noise.holes {
        let r = hole.radius_px;
        if !(r >= 0.0 && hole.x_px.is_finite() && hole.y_px.is_finite()) {
            continue;
        }
        let y_lo = (hole.y_px - r).ceil().max(0.0) as usize;
        let y_hi = ((hole.y_px + r).floor().min(h as f64 - 1.0)).max(-1.0);
        let x_lo = (hole.x_px - r).ceil().max(0.0) as usize;
        let x_hi = ((hole.x_px + r).floor().min(w as f64 - 1.0)).max(-1.0);
        if y_hi < 0.0 || x_hi < 0.0 {
            continue;
        }
        for y in y_lo..=y_hi as usize {
            for x in x_lo..=x_hi as usize {
                let (dx, dy) = (x as f64 - hole.x_px, y as f64 - hole.y_px);
                if dx * dx + dy * dy <= r * r {
                    depth[y * w + x] = 0.0;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Hole;

    #[test]
    fn hue_matrix_at_zero_is_identity() {
        let m = hue_matrix(0.0);
        for (i, row) in m.iter().enumerate() {
            for (j, v) in row.iter().enumerate() {
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((v - want).abs() < 1e-6, "{m:?}");
            }
        }
        // A half turn of hue keeps luminance.
        let m = hue_matrix(std::f64::consts::PI);
        let p = [200.0f32, 50.0, 10.0];
        let q = [0, 1, 2].map(|r| m[r][0] * p[0] + m[r][1] * p[1] + m[r][2] * p[2]);
        assert!((luma(p) - luma(q)).abs() < 1e-2);
    }

    #[test]
    fn brightness_and_contrast_by_hand_on_both_paths() {
        // Grey pixels 100 and 200 (luminance = value), plus one outside pixel.
        let img = RgbImage::from_raw(3, 1, vec![100, 100, 100, 200, 200, 200, 7, 7, 7]).unwrap();
        let inside = [true, true, false];
        for saturation in [1.0, 1.5] {
            // Saturation leaves grey alone: the LUT path (1.0) and the general path (1.5) agree.
            let mut a = img.clone();
            let ph = Photometric {
                brightness: 1.2,
                contrast: 0.5,
                saturation,
                hue_rad: 0.0,
            };
            photometric(&mut a, &inside, &ph);
            // ×1.2 → 120, 240; mean 180; contrast ½ → 150, 210. The outside pixel is untouched.
            assert_eq!(a.as_raw(), &[150, 150, 150, 210, 210, 210, 7, 7, 7]);
        }
    }

    #[test]
    fn holes_cover_the_disc_and_stay_in_bounds() {
        let mut d = vec![1.0f32; 10 * 8];
        let noise = DepthNoise {
            sigma_m: 0.0,
            seed: 0,
            holes: vec![
                Hole {
                    x_px: 2.0,
                    y_px: 2.0,
                    radius_px: 1.0,
                },
                Hole {
                    x_px: -5.0,
                    y_px: 3.0,
                    radius_px: 2.0,
                },
                Hole {
                    x_px: 9.4,
                    y_px: 7.6,
                    radius_px: 0.8,
                },
            ],
        };
        depth_noise(&mut d, [10, 8], &noise);
        let zeros: Vec<usize> = (0..d.len()).filter(|&i| d[i] == 0.0).collect();
        assert_eq!(zeros, vec![12, 21, 22, 23, 32, 79]);
    }
}
