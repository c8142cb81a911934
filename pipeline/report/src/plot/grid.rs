//! Image grids with grasp rectangles drawn over them: the dataset card's sample grid and the
//! prediction overlays. Ground truth green, predictions red, the predicted finger pads'
//! projection (the two rectangle sides across the opening axis, where the pads close) blue.
//! A prediction too small to see at the tile's scale (e.g. a collapsed regressor's zero width)
//! is drawn at a minimum visible size, dashed, with a ring and a cross on its centre.

use std::path::Path;

use grasp_geom::GraspRect;
use image::RgbImage;
use image::imageops::FilterType;
use plotters::prelude::*;

use super::{PlotError, de, font};

/// Colours of the overlays.
pub const GT_COLOUR: RGBColor = RGBColor(0, 200, 60);
pub const PRED_COLOUR: RGBColor = RGBColor(230, 20, 20);
pub const PAD_COLOUR: RGBColor = RGBColor(30, 90, 255);

/// One image of a grid.
#[derive(Debug, Clone)]
pub struct Tile {
    pub image: RgbImage,
    /// Up to three lines under the image.
    pub label: Vec<String>,
    pub gt: Vec<GraspRect>,
    pub preds: Vec<GraspRect>,
    /// Whether the prediction is correct (frames the tile green or red), when known.
    pub verdict: Option<bool>,
}

/// A grid of tiles.
#[derive(Debug, Clone)]
pub struct ImageGrid {
    pub title: String,
    pub tiles: Vec<Tile>,
    /// Longest side of a tile's image, pixels.
    pub tile_px: u32,
    pub columns: usize,
}

const PAD: u32 = 10;
const HEADER: u32 = 64;
const LABEL: u32 = 58;
/// Lines of a tile's label.
const LABEL_LINES: usize = 3;
/// The smallest drawn width and jaw of a prediction, tile pixels.
pub const MIN_VISIBLE_PX: f64 = 8.0;

/// The rectangle drawn for `r` on a tile of `scale` (tile pixels per image pixel): `r` itself,
/// or, when its width or jaw would be under [`MIN_VISIBLE_PX`] on the tile, `r` grown to that
/// size about its centre; the flag says it was grown (drawn dashed, with a centre marker).
pub fn visible(r: &GraspRect, scale: f64) -> (GraspRect, bool) {
    let min = MIN_VISIBLE_PX / scale.max(1e-9);
    let finite = |v: f64| if v.is_finite() { v.abs() } else { 0.0 };
    let (w, j) = (finite(r.width_px), finite(r.jaw_px));
    if w >= min && j >= min {
        return (*r, false);
    }
    (
        GraspRect {
            width_px: w.max(min),
            jaw_px: j.max(min),
            ..*r
        },
        true,
    )
}

fn to_px(r: &GraspRect, scale: f64, ox: i32, oy: i32) -> Vec<(i32, i32)> {
    r.corners()
        .iter()
        .map(|c| {
            (
                ox + (c[0] * scale).round() as i32,
                oy + (c[1] * scale).round() as i32,
            )
        })
        .collect()
}

impl ImageGrid {
    /// Scale (tile pixels per image pixel) and thumbnail size of each tile.
    fn thumbs(&self) -> Vec<(f64, u32, u32)> {
        self.tiles
            .iter()
            .map(|t| {
                let (iw, ih) = t.image.dimensions();
                let scale = f64::from(self.tile_px) / f64::from(iw.max(ih).max(1));
                (
                    scale,
                    ((f64::from(iw) * scale).round() as u32).max(1),
                    ((f64::from(ih) * scale).round() as u32).max(1),
                )
            })
            .collect()
    }

    /// Columns, the top of each row (and the canvas height last), and the canvas width: a row
    /// is as tall as its tallest thumbnail, so landscape images leave no gaps.
    fn layout(&self, thumbs: &[(f64, u32, u32)]) -> (usize, Vec<u32>, u32) {
        let cols = self.columns.clamp(1, self.tiles.len().max(1));
        let rows = self.tiles.len().div_ceil(cols).max(1);
        let w = PAD + cols as u32 * (self.tile_px + PAD);
        let mut tops = vec![HEADER];
        for r in 0..rows {
            let tallest = thumbs
                .iter()
                .skip(r * cols)
                .take(cols)
                .map(|t| t.2)
                .max()
                .unwrap_or(self.tile_px);
            tops.push(tops[r] + tallest + LABEL + PAD);
        }
        *tops.last_mut().expect("one row at least") += PAD;
        (cols, tops, w.max(640))
    }

    /// Writes the grid as a PNG.
    pub fn write_png(&self, path: &Path) -> Result<(u32, u32), PlotError> {
        crate::font::ensure().map_err(PlotError::Font)?;
        let thumbs = self.thumbs();
        let (cols, tops, w) = self.layout(&thumbs);
        let h = *tops.last().expect("canvas height");
        let mut canvas = RgbImage::from_pixel(w, h, image::Rgb([255, 255, 255]));
        let mut placed = Vec::new();
        for (k, (t, &(scale, tw, th))) in self.tiles.iter().zip(&thumbs).enumerate() {
            let (c, r) = ((k % cols) as u32, k / cols);
            let (x0, y0) = (PAD + c * (self.tile_px + PAD), tops[r]);
            let thumb = image::imageops::resize(&t.image, tw, th, FilterType::Triangle);
            image::imageops::overlay(&mut canvas, &thumb, i64::from(x0), i64::from(y0));
            placed.push((x0, y0, tw, th, scale));
        }
        let mut buf = canvas.into_raw();
        {
            let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
            let err = |message: String| PlotError::Draw {
                what: path.display().to_string(),
                message,
            };
            root.draw(&Text::new(self.title.clone(), (PAD as i32, 10), font(20.0)))
                .map_err(de)
                .map_err(err)?;
            let legend = [
                (GT_COLOUR, "ground truth"),
                (PRED_COLOUR, "prediction"),
                (PAD_COLOUR, "finger pads (prediction)"),
            ];
            let show_pred = self.tiles.iter().any(|t| !t.preds.is_empty());
            let mut lx = PAD as i32;
            for (colour, text) in legend.iter().take(if show_pred { 3 } else { 1 }) {
                root.draw(&PathElement::new(
                    vec![(lx, 46), (lx + 24, 46)],
                    colour.stroke_width(4),
                ))
                .map_err(de)
                .map_err(err)?;
                root.draw(&Text::new(*text, (lx + 30, 38), font(14.0)))
                    .map_err(de)
                    .map_err(err)?;
                lx += 40 + 9 * text.len() as i32;
            }
            for (t, &(x0, y0, tw, th, scale)) in self.tiles.iter().zip(&placed) {
                let (ox, oy) = (x0 as i32, y0 as i32);
                // Clip drawing to the thumbnail.
                let area = root.clone().shrink((x0, y0), (tw, th));
                let local = |r: &GraspRect| to_px(r, scale, 0, 0);
                for g in &t.gt {
                    let mut p = local(g);
                    p.push(p[0]);
                    area.draw(&PathElement::new(p, GT_COLOUR.stroke_width(1)))
                        .map_err(de)
                        .map_err(err)?;
                }
                for g in &t.preds {
                    let (drawn, grown) = visible(g, scale);
                    let p = local(&drawn);
                    let mut closed = p.clone();
                    closed.push(p[0]);
                    if grown {
                        area.draw(&plotters::element::DashedPathElement::new(
                            closed,
                            4,
                            3,
                            PRED_COLOUR.stroke_width(2),
                        ))
                        .map_err(de)
                        .map_err(err)?;
                        let c = (
                            (g.x_px * scale).round() as i32,
                            (g.y_px * scale).round() as i32,
                        );
                        let r = (1.5 * MIN_VISIBLE_PX) as i32;
                        area.draw(&Circle::new(c, r, PRED_COLOUR.stroke_width(2)))
                            .map_err(de)
                            .map_err(err)?;
                        for (a, b) in [((-r, -r), (r, r)), ((-r, r), (r, -r))] {
                            area.draw(&PathElement::new(
                                vec![(c.0 + a.0, c.1 + a.1), (c.0 + b.0, c.1 + b.1)],
                                PRED_COLOUR.stroke_width(2),
                            ))
                            .map_err(de)
                            .map_err(err)?;
                        }
                    } else {
                        area.draw(&PathElement::new(closed, PRED_COLOUR.stroke_width(3)))
                            .map_err(de)
                            .map_err(err)?;
                    }
                    for (a, b) in [(1, 2), (3, 0)] {
                        area.draw(&PathElement::new(
                            vec![p[a], p[b]],
                            PAD_COLOUR.stroke_width(if grown { 2 } else { 4 }),
                        ))
                        .map_err(de)
                        .map_err(err)?;
                    }
                }
                if let Some(ok) = t.verdict {
                    let c = if ok { GT_COLOUR } else { PRED_COLOUR };
                    root.draw(&Rectangle::new(
                        [(ox - 3, oy - 3), (ox + tw as i32 + 2, oy + th as i32 + 2)],
                        c.stroke_width(3),
                    ))
                    .map_err(de)
                    .map_err(err)?;
                }
                for (i, line) in t.label.iter().take(LABEL_LINES).enumerate() {
                    root.draw(&Text::new(
                        fit(line, (self.tile_px as usize) * 10 / 68),
                        (ox, oy + th as i32 + 4 + 17 * i as i32),
                        font(13.0),
                    ))
                    .map_err(de)
                    .map_err(err)?;
                }
            }
            root.present().map_err(de).map_err(err)?;
        }
        let img = RgbImage::from_raw(w, h, buf).expect("buffer of the canvas size");
        img.save_with_format(path, image::ImageFormat::Png)
            .map_err(|source| PlotError::Image {
                what: path.display().to_string(),
                source: source.into(),
            })?;
        Ok((w, h))
    }
}

/// `s` cut to `max` characters, with an ellipsis when cut.
pub fn fit(s: &str, max: usize) -> String {
    if s.chars().count() <= max {
        s.to_owned()
    } else {
        let mut t: String = s.chars().take(max.saturating_sub(1)).collect();
        t.push('…');
        t
    }
}

/// Decodes a PNG (the `rgb` column of `scenes`) into RGB.
pub fn decode_png(bytes: &[u8], what: &str) -> Result<RgbImage, PlotError> {
    image::load_from_memory_with_format(bytes, image::ImageFormat::Png)
        .map(|i| i.to_rgb8())
        .map_err(|source| PlotError::Image {
            what: what.to_owned(),
            source: source.into(),
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A PNG that does not decode: `image`'s reason once, after what it was.
    #[test]
    fn a_bad_png_shows_its_reason_once() {
        let e = decode_png(b"not a png", "scene s1").unwrap_err();
        let text = grasp_schema::error::chain(&e).to_string();
        assert_eq!(e.to_string(), "image scene s1");
        let reason = text
            .strip_prefix("image scene s1: ")
            .expect("the reason follows");
        assert!(!reason.is_empty());
        assert_eq!(text.matches(reason).count(), 1, "{text}");
    }

    #[test]
    fn tiny_predictions_are_grown_to_a_visible_size() {
        let zero = GraspRect::new(50.0, 40.0, 0.0, 0.0, 0.3);
        let (d, grown) = visible(&zero, 0.5);
        assert!(grown);
        // 8 tile px at 0.5 tile px per image px: 16 image px, centre and angle kept.
        assert!((d.width_px - 16.0).abs() < 1e-9 && (d.jaw_px - 16.0).abs() < 1e-9);
        assert_eq!((d.x_px, d.y_px, d.theta_rad), (50.0, 40.0, zero.theta_rad));
        let big = GraspRect::new(50.0, 40.0, 60.0, 20.0, 0.3);
        assert_eq!(visible(&big, 0.5), (big, false));
        // Only the small side grows.
        let thin = GraspRect::new(50.0, 40.0, 60.0, 2.0, 0.0);
        let (d, grown) = visible(&thin, 1.0);
        assert!(grown && d.width_px == 60.0 && d.jaw_px == 8.0);
    }

    fn red_pixels(preds: Vec<GraspRect>) -> usize {
        let grid = ImageGrid {
            title: "t".into(),
            tiles: vec![Tile {
                image: RgbImage::from_pixel(200, 100, image::Rgb([120, 120, 120])),
                label: vec!["a".into(), "b".into(), "width 0 px".into()],
                gt: Vec::new(),
                preds,
                verdict: None,
            }],
            tile_px: 200,
            columns: 1,
        };
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("g.png");
        grid.write_png(&path).unwrap();
        if let Some(out) = std::env::var_os("GRASP_PLOT_OUT") {
            let name = format!("grid-{}.png", grid.tiles[0].preds.len());
            std::fs::copy(&path, Path::new(&out).join(name)).unwrap();
        }
        let img = image::open(&path).unwrap().to_rgb8();
        // Below the legend, inside the tile.
        img.enumerate_pixels()
            .filter(|(_, y, p)| *y > HEADER && p.0 == [PRED_COLOUR.0, PRED_COLOUR.1, PRED_COLOUR.2])
            .count()
    }

    #[test]
    fn a_zero_width_prediction_is_drawn() {
        assert_eq!(red_pixels(Vec::new()), 0);
        let n = red_pixels(vec![GraspRect::new(100.0, 50.0, 0.0, 0.0, 0.0)]);
        assert!(n > 40, "{n} red pixels for a zero-width prediction");
    }
}
