//! Colour-space conversions of 8-bit RGB pixels. Each channel is computed in `f64` and
//! rounded to the nearest integer (halves away from zero), then clamped to 0..=255.
//!
//! - **YUV** ([`rgb_to_yuv`]): ITU-R BT.601 full range, as in JPEG/JFIF (the same numbers as
//!   OpenCV's `COLOR_RGB2YCrCb`, with the channels in Y, Cb, Cr order):
//!   `Y = 0.299 R + 0.587 G + 0.114 B`,
//!   `U = Cb = 128 − 0.168736 R − 0.331264 G + 0.5 B`,
//!   `V = Cr = 128 + 0.5 R − 0.418688 G − 0.081312 B`.
//! - **HSV** ([`rgb_to_hsv`]): OpenCV's 8-bit convention (`COLOR_RGB2HSV`): `V = max(R, G, B)`,
//!   `S = 255 (V − min) / V` (0 when V = 0), and `H` = hue in degrees / 2, so 0..180 (a hue that
//!   rounds to 180 wraps to 0); the hue is `60 (G − B) / (V − min)` when V = R,
//!   `120 + 60 (B − R) / (V − min)` when V = G, else `240 + 60 (R − G) / (V − min)`, plus 360
//!   when negative, and 0 for greys. OpenCV computes 8-bit conversions in fixed point, so its
//!   output may differ from these by 1 in a channel.

use crate::ColorSpace;

fn to_u8(v: f64) -> u8 {
    v.round().clamp(0.0, 255.0) as u8
}

/// BT.601 full-range RGB → (Y, Cb, Cr), see the module docs.
pub fn rgb_to_yuv([r, g, b]: [u8; 3]) -> [u8; 3] {
    let (r, g, b) = (f64::from(r), f64::from(g), f64::from(b));
    let y = 0.299 * r + 0.587 * g + 0.114 * b;
    let u = 128.0 - 0.168_736 * r - 0.331_264 * g + 0.5 * b;
    let v = 128.0 + 0.5 * r - 0.418_688 * g - 0.081_312 * b;
    [to_u8(y), to_u8(u), to_u8(v)]
}

/// RGB → OpenCV 8-bit HSV (H in 0..180), see the module docs.
pub fn rgb_to_hsv([r8, g8, b8]: [u8; 3]) -> [u8; 3] {
    let (r, g, b) = (f64::from(r8), f64::from(g8), f64::from(b8));
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let delta = max - min;
    let s = if max > 0.0 { 255.0 * delta / max } else { 0.0 };
    let hue = if delta == 0.0 {
        0.0
    } else if max == r {
        60.0 * (g - b) / delta
    } else if max == g {
        120.0 + 60.0 * (b - r) / delta
    } else {
        240.0 + 60.0 * (r - g) / delta
    };
    let hue = if hue < 0.0 { hue + 360.0 } else { hue };
    let mut h = (hue / 2.0).round();
    if h >= 180.0 {
        h -= 180.0;
    }
    [h as u8, to_u8(s), to_u8(max)]
}

/// Converts interleaved RGB8 pixels in place (a no-op for [`ColorSpace::Rgb`]).
pub fn convert_in_place(pixels: &mut [u8], space: ColorSpace) {
    let f: fn([u8; 3]) -> [u8; 3] = match space {
        ColorSpace::Rgb => return,
        ColorSpace::Yuv => rgb_to_yuv,
        ColorSpace::Hsv => rgb_to_hsv,
    };
    for px in pixels.chunks_exact_mut(3) {
        let out = f([px[0], px[1], px[2]]);
        px.copy_from_slice(&out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yuv_known_values() {
        assert_eq!(rgb_to_yuv([0, 0, 0]), [0, 128, 128]);
        assert_eq!(rgb_to_yuv([255, 255, 255]), [255, 128, 128]);
        assert_eq!(rgb_to_yuv([128, 128, 128]), [128, 128, 128]);
        // Red: Y = 76.245, Cb = 84.97, Cr = 255.5 (clamped).
        assert_eq!(rgb_to_yuv([255, 0, 0]), [76, 85, 255]);
        // Green: Y = 149.685, Cb = 43.53, Cr = 21.23.
        assert_eq!(rgb_to_yuv([0, 255, 0]), [150, 44, 21]);
        // Blue: Y = 29.07, Cb = 255.5 (clamped), Cr = 107.27.
        assert_eq!(rgb_to_yuv([0, 0, 255]), [29, 255, 107]);
        // (100, 150, 200): Y = 140.75, Cb = 161.44, Cr = 98.93.
        assert_eq!(rgb_to_yuv([100, 150, 200]), [141, 161, 99]);
    }

    #[test]
    fn hsv_known_values() {
        assert_eq!(rgb_to_hsv([0, 0, 0]), [0, 0, 0]);
        assert_eq!(rgb_to_hsv([255, 255, 255]), [0, 0, 255]);
        assert_eq!(rgb_to_hsv([255, 0, 0]), [0, 255, 255]);
        assert_eq!(rgb_to_hsv([0, 255, 0]), [60, 255, 255]);
        assert_eq!(rgb_to_hsv([0, 0, 255]), [120, 255, 255]);
        assert_eq!(rgb_to_hsv([255, 255, 0]), [30, 255, 255]);
        assert_eq!(rgb_to_hsv([0, 255, 255]), [90, 255, 255]);
        assert_eq!(rgb_to_hsv([255, 0, 255]), [150, 255, 255]);
        // Orange (255, 128, 0): hue 30.12° → 15; grey-blue (100, 150, 200): hue 210° → 105,
        // S = 255·100/200 = 127.5 → 128.
        assert_eq!(rgb_to_hsv([255, 128, 0]), [15, 255, 255]);
        assert_eq!(rgb_to_hsv([100, 150, 200]), [105, 128, 200]);
        // Hue 359.76° rounds to 180 and wraps to 0.
        assert_eq!(rgb_to_hsv([255, 0, 1]), [0, 255, 255]);
    }

    #[test]
    fn convert_buffer() {
        let mut px = vec![255, 0, 0, 0, 0, 255];
        convert_in_place(&mut px, ColorSpace::Hsv);
        assert_eq!(px, [0, 255, 255, 120, 255, 255]);
        let mut px = vec![1, 2, 3];
        convert_in_place(&mut px, ColorSpace::Rgb);
        assert_eq!(px, [1, 2, 3]);
    }
}
