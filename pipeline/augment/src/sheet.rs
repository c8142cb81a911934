//! Contact sheets: samples in a grid with their grasp rectangles drawn, for visual checks.

use grasp_geom::GraspRect;
use image::{Rgb, RgbImage};

use crate::{Affine2, Sample, WarpOptions, warp};

/// Colours of a contact sheet.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SheetColors {
    /// The two sides along the opening axis (length `width_px`, edges `p0p1` and `p2p3`).
    pub opening: Rgb<u8>,
    /// The two jaw sides, where the fingers are (length `jaw_px`, edges `p1p2` and `p3p0`).
    pub jaw: Rgb<u8>,
    /// Both kinds of side of a failed grasp (`success = false`).
    pub failed: Rgb<u8>,
    pub text: Rgb<u8>,
    pub background: Rgb<u8>,
}

impl Default for SheetColors {
    fn default() -> Self {
        SheetColors {
            opening: Rgb([40, 230, 40]),
            jaw: Rgb([255, 40, 40]),
            failed: Rgb([60, 150, 255]),
            text: Rgb([255, 255, 255]),
            background: Rgb([24, 24, 24]),
        }
    }
}

const LABEL_PX: u32 = 14;
const GAP_PX: u32 = 4;

/// A grid of `columns` cells, one per sample, in order: each cell is the sample's RGB scaled
/// to fit `cell_px × cell_px` (through the same [`warp`] as augmentation) under its label,
/// with every rectangle drawn through the same scale: opening sides in
/// [`SheetColors::opening`] (green), jaw sides in [`SheetColors::jaw`] (red), failed grasps
/// in [`SheetColors::failed`], and the centre as a dot. Labels use a built-in 3×5 pixel font
/// (letters, digits, `. , : ; - + = / ( ) _ % #`; other characters are blank).
pub fn contact_sheet(samples: &[(Sample, String)], columns: usize, cell_px: u32) -> RgbImage {
    let colors = SheetColors::default();
    let columns = columns.max(1);
    let rows = samples.len().div_ceil(columns).max(1);
    let cw = cell_px + GAP_PX;
    let ch = cell_px + LABEL_PX + GAP_PX;
    let mut sheet = RgbImage::from_pixel(
        columns as u32 * cw + GAP_PX,
        rows as u32 * ch + GAP_PX,
        colors.background,
    );
    for (i, (sample, label)) in samples.iter().enumerate() {
        let (col, row) = ((i % columns) as u32, (i / columns) as u32);
        let (x0, y0) = (GAP_PX + col * cw, GAP_PX + row * ch);
        draw_text(&mut sheet, x0 + 1, y0 + 2, label, colors.text);
        let [w, h] = sample.size();
        let s = f64::from(cell_px) / f64::from(w.max(h));
        let (tw, th) = (
            ((f64::from(w) * s).round() as u32).max(1),
            ((f64::from(h) * s).round() as u32).max(1),
        );
        // Pixel edges onto pixel edges: x' = (x + 0.5)·s − 0.5.
        let m = Affine2::translate(0.5, 0.5)
            .then(&Affine2::scale(s))
            .then(&Affine2::translate(-0.5, -0.5));
        let bare = Sample {
            rgb: sample.rgb.clone(),
            depth_m: None,
            mask: None,
            grasps: Vec::new(),
        };
        let (thumb, _) = warp(&bare, &m, [tw, th], WarpOptions::default());
        let (ox, oy) = (x0, y0 + LABEL_PX);
        image::imageops::replace(&mut sheet, &thumb.rgb, i64::from(ox), i64::from(oy));
        let to_cell = m.then(&Affine2::translate(f64::from(ox), f64::from(oy)));
        let clip = [ox, oy, ox + tw, oy + th];
        for g in &sample.grasps {
            let r = to_cell.map_rect(&g.rect);
            let (open, jaw) = if g.success {
                (colors.opening, colors.jaw)
            } else {
                (colors.failed, colors.failed)
            };
            draw_rect_clipped(&mut sheet, &r, open, jaw, clip);
        }
    }
    sheet
}

/// Draws a grasp rectangle (1 px lines): opening sides `p0p1`, `p2p3` in `opening`, jaw
/// sides `p1p2`, `p3p0` in `jaw`, and a 3×3 dot at the centre in `jaw`.
pub fn draw_rect(img: &mut RgbImage, r: &GraspRect, opening: Rgb<u8>, jaw: Rgb<u8>) {
    let clip = [0, 0, img.width(), img.height()];
    draw_rect_clipped(img, r, opening, jaw, clip);
}

fn draw_rect_clipped(
    img: &mut RgbImage,
    r: &GraspRect,
    opening: Rgb<u8>,
    jaw: Rgb<u8>,
    clip: [u32; 4],
) {
    if !r.is_finite() {
        return;
    }
    let c = r.corners();
    draw_line(img, c[0], c[1], opening, clip);
    draw_line(img, c[2], c[3], opening, clip);
    draw_line(img, c[1], c[2], jaw, clip);
    draw_line(img, c[3], c[0], jaw, clip);
    for dy in -1..=1 {
        for dx in -1..=1 {
            put(
                img,
                r.x_px.round() + f64::from(dx),
                r.y_px.round() + f64::from(dy),
                jaw,
                clip,
            );
        }
    }
}

fn put(img: &mut RgbImage, x: f64, y: f64, color: Rgb<u8>, clip: [u32; 4]) {
    if x >= f64::from(clip[0])
        && y >= f64::from(clip[1])
        && x < f64::from(clip[2])
        && y < f64::from(clip[3])
    {
        img.put_pixel(x as u32, y as u32, color);
    }
}

fn draw_line(img: &mut RgbImage, p: [f64; 2], q: [f64; 2], color: Rgb<u8>, clip: [u32; 4]) {
    let (dx, dy) = (q[0] - p[0], q[1] - p[1]);
    let steps = dx.abs().max(dy.abs()).ceil().clamp(1.0, 100_000.0) as u32;
    for i in 0..=steps {
        let t = f64::from(i) / f64::from(steps);
        put(
            img,
            (p[0] + t * dx).round(),
            (p[1] + t * dy).round(),
            color,
            clip,
        );
    }
}

/// 3×5 glyphs, one row per byte (bit 2 = left column).
fn glyph(ch: char) -> [u8; 5] {
    match ch.to_ascii_uppercase() {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 1, 1],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        'A' => [2, 5, 7, 5, 5],
        'B' => [6, 5, 6, 5, 6],
        'C' => [3, 4, 4, 4, 3],
        'D' => [6, 5, 5, 5, 6],
        'E' => [7, 4, 6, 4, 7],
        'F' => [7, 4, 6, 4, 4],
        'G' => [3, 4, 5, 5, 3],
        'H' => [5, 5, 7, 5, 5],
        'I' => [7, 2, 2, 2, 7],
        'J' => [1, 1, 1, 5, 2],
        'K' => [5, 5, 6, 5, 5],
        'L' => [4, 4, 4, 4, 7],
        'M' => [5, 7, 7, 5, 5],
        'N' => [6, 5, 5, 5, 5],
        'O' => [2, 5, 5, 5, 2],
        'P' => [6, 5, 6, 4, 4],
        'Q' => [2, 5, 5, 6, 3],
        'R' => [6, 5, 6, 5, 5],
        'S' => [3, 4, 2, 1, 6],
        'T' => [7, 2, 2, 2, 2],
        'U' => [5, 5, 5, 5, 7],
        'V' => [5, 5, 5, 5, 2],
        'W' => [5, 5, 7, 7, 5],
        'X' => [5, 5, 2, 5, 5],
        'Y' => [5, 5, 2, 2, 2],
        'Z' => [7, 1, 2, 4, 7],
        '.' => [0, 0, 0, 0, 2],
        ',' => [0, 0, 0, 2, 4],
        ':' => [0, 2, 0, 2, 0],
        ';' => [0, 2, 0, 2, 4],
        '-' => [0, 0, 7, 0, 0],
        '+' => [0, 2, 7, 2, 0],
        '=' => [0, 7, 0, 7, 0],
        '/' => [1, 1, 2, 4, 4],
        '(' => [2, 4, 4, 4, 2],
        ')' => [2, 1, 1, 1, 2],
        '_' => [0, 0, 0, 0, 7],
        '%' => [5, 1, 2, 4, 5],
        '#' => [5, 7, 5, 7, 5],
        _ => [0; 5],
    }
}

/// Draws `text` with the built-in 3×5 font at 2× (6×10 px per glyph, 8 px advance), top-left
/// at `(x, y)`, clipped to the image.
pub fn draw_text(img: &mut RgbImage, x: u32, y: u32, text: &str, color: Rgb<u8>) {
    let clip = [0, 0, img.width(), img.height()];
    for (i, ch) in text.chars().enumerate() {
        let gx = f64::from(x) + 8.0 * i as f64;
        for (row, bits) in glyph(ch).iter().enumerate() {
            for col in 0..3u32 {
                if bits & (4 >> col) != 0 {
                    for (dx, dy) in [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)] {
                        let px = gx + f64::from(col) * 2.0 + dx;
                        let py = f64::from(y) + row as f64 * 2.0 + dy;
                        put(img, px, py, color, clip);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::SampleGrasp;

    #[test]
    fn sheet_layout_and_colours() {
        let sample = Sample {
            rgb: RgbImage::from_pixel(100, 50, Rgb([128, 128, 128])),
            depth_m: None,
            mask: None,
            grasps: vec![
                SampleGrasp {
                    rect: GraspRect::new(50.0, 25.0, 40.0, 10.0, 0.3),
                    success: true,
                    index: 0,
                },
                SampleGrasp {
                    rect: GraspRect::new(20.0, 20.0, 10.0, 4.0, 0.0),
                    success: false,
                    index: 1,
                },
            ],
        };
        let cells = vec![(sample.clone(), "A-1".to_owned()); 3];
        let sheet = contact_sheet(&cells, 2, 64);
        let c = SheetColors::default();
        assert_eq!(sheet.dimensions(), (2 * 68 + 4, 2 * (64 + 14 + 4) + 4));
        let count = |col: Rgb<u8>| sheet.pixels().filter(|p| **p == col).count();
        assert!(count(c.opening) > 0 && count(c.jaw) > 0 && count(c.failed) > 0);
        assert!(count(c.text) > 0);
        // The empty fourth cell stays background.
        assert_eq!(
            *sheet.get_pixel(68 + 4 + 30, 82 + 4 + 14 + 20),
            c.background
        );
    }
}
