//! Violin plot of the orientation error per IoU threshold, with the bar plot of the share of
//! images meeting each threshold beneath.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::{DrawResult, Figure, PALETTE, centred, de, font};

/// One IoU threshold: the statistics of `sql/violin.sql` and the outline of
/// `sql/violin_density.sql`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ViolinColumn {
    pub t_iou: f64,
    pub n_meeting: i64,
    /// Share of all images meeting the threshold, in [0, 1].
    pub share: f64,
    pub q1: Option<f64>,
    pub median: Option<f64>,
    pub q3: Option<f64>,
    pub whisker_low: Option<f64>,
    pub whisker_high: Option<f64>,
    pub min_err: Option<f64>,
    pub max_err: Option<f64>,
    pub bandwidth_deg: Option<f64>,
    /// `(angle_deg, density)` on a grid.
    pub density: Vec<(f64, f64)>,
}

/// The violin figure.
#[derive(Debug, Clone, PartialEq)]
pub struct Violin {
    pub title: String,
    pub subtitle: String,
    pub columns: Vec<ViolinColumn>,
}

const Y_MAX: f64 = 90.0;
/// Half the width of the widest violin, in column units.
const HALF_WIDTH: f64 = 0.42;

impl ViolinColumn {
    /// The outline's half-widths, clipped to the data range ± 2 bandwidths (as seaborn's
    /// `cut = 2`), scaled so the widest point is [`HALF_WIDTH`].
    fn outline(&self) -> Vec<(f64, f64)> {
        let max = self.density.iter().map(|p| p.1).fold(0.0, f64::max);
        if max <= 0.0 {
            return Vec::new();
        }
        let h = self.bandwidth_deg.unwrap_or(1.0);
        let lo = self.min_err.map_or(0.0, |v| (v - 2.0 * h).max(0.0));
        let hi = self.max_err.map_or(Y_MAX, |v| (v + 2.0 * h).min(Y_MAX));
        self.density
            .iter()
            .filter(|(a, _)| (lo..=hi).contains(a))
            .map(|&(a, d)| (a, HALF_WIDTH * d / max))
            .collect()
    }
}

fn index_label(v: f64, columns: &[ViolinColumn]) -> String {
    let i = v.round();
    if (v - i).abs() > 1e-6 || i < 0.0 {
        return String::new();
    }
    columns
        .get(i as usize)
        .map_or_else(String::new, |c| format!("{:.2}", c.t_iou))
}

impl Figure for Violin {
    fn size(&self) -> (u32, u32) {
        (960, 820)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult {
        let n = self.columns.len().max(1) as f64;
        let (head, body) = root.split_vertically(64);
        head.draw(&Text::new(self.title.clone(), (16, 10), font(20.0)))
            .map_err(de)?;
        head.draw(&Text::new(
            self.subtitle.clone(),
            (16, 38),
            font(14.0).color(&RGBColor(80, 80, 80)),
        ))
        .map_err(de)?;
        let (upper, lower) = body.split_vertically(520);
        let x_range = -0.5f64..(n - 0.5);
        let columns = self.columns.clone();
        let fill = PALETTE[5].mix(0.45);
        let edge = PALETTE[0];

        let mut chart = ChartBuilder::on(&upper)
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(70)
            .build_cartesian_2d(x_range.clone(), 0f64..Y_MAX)
            .map_err(de)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(self.columns.len())
            .x_label_formatter(&|v| index_label(*v, &columns))
            .y_labels(10)
            .y_label_formatter(&|v| format!("{v:.0}"))
            .y_desc("orientation error (°)")
            .x_desc("IoU threshold (images with IoU > threshold)")
            .label_style(font(14.0))
            .axis_desc_style(font(15.0))
            .light_line_style(TRANSPARENT)
            .draw()
            .map_err(de)?;
        for (i, c) in self.columns.iter().enumerate() {
            let x = i as f64;
            let outline = c.outline();
            if outline.len() >= 2 {
                let mut poly: Vec<(f64, f64)> = outline.iter().map(|&(a, w)| (x - w, a)).collect();
                poly.extend(outline.iter().rev().map(|&(a, w)| (x + w, a)));
                chart
                    .draw_series(std::iter::once(Polygon::new(poly.clone(), fill.filled())))
                    .map_err(de)?;
                poly.push(poly[0]);
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        poly,
                        edge.stroke_width(1),
                    )))
                    .map_err(de)?;
            }
            if let (Some(lo), Some(hi)) = (c.whisker_low, c.whisker_high) {
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        vec![(x, lo), (x, hi)],
                        BLACK.stroke_width(1),
                    )))
                    .map_err(de)?;
            }
            if let (Some(q1), Some(q3)) = (c.q1, c.q3) {
                // The IQR line, and Q1/Q3 ticks.
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        vec![(x, q1), (x, q3)],
                        BLACK.stroke_width(6),
                    )))
                    .map_err(de)?;
                for q in [q1, q3] {
                    chart
                        .draw_series(std::iter::once(PathElement::new(
                            vec![(x - 0.09, q), (x + 0.09, q)],
                            BLACK.stroke_width(2),
                        )))
                        .map_err(de)?;
                }
            }
            if let Some(m) = c.median {
                chart
                    .draw_series(std::iter::once(Circle::new((x, m), 5, WHITE.filled())))
                    .map_err(de)?;
                chart
                    .draw_series(std::iter::once(Circle::new(
                        (x, m),
                        5,
                        BLACK.stroke_width(1),
                    )))
                    .map_err(de)?;
            }
        }
        // Legend of the markers, top right.
        let legend_x = n - 0.5 - 2.1;
        let ly = Y_MAX - 6.0;
        chart
            .draw_series([
                PathElement::new(
                    vec![(legend_x, ly), (legend_x, ly - 6.0)],
                    BLACK.stroke_width(6),
                ),
                PathElement::new(
                    vec![(legend_x, ly - 12.0), (legend_x, ly - 20.0)],
                    BLACK.stroke_width(1),
                ),
            ])
            .map_err(de)?;
        chart
            .draw_series([
                Circle::new((legend_x, ly - 26.0), 5, WHITE.filled()),
                Circle::new((legend_x, ly - 26.0), 5, BLACK.stroke_width(1)),
            ])
            .map_err(de)?;
        let note = font(13.0);
        chart
            .draw_series([
                Text::new("Q1–Q3 (IQR)", (legend_x + 0.12, ly + 1.0), note.clone()),
                Text::new(
                    "whiskers (1.5 IQR)",
                    (legend_x + 0.12, ly - 13.0),
                    note.clone(),
                ),
                Text::new("median", (legend_x + 0.12, ly - 23.0), note),
            ])
            .map_err(de)?;

        let mut bars = ChartBuilder::on(&lower)
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(70)
            .build_cartesian_2d(x_range, 0f64..1.1f64)
            .map_err(de)?;
        let columns = self.columns.clone();
        bars.configure_mesh()
            .disable_x_mesh()
            .x_labels(self.columns.len())
            .x_label_formatter(&|v| index_label(*v, &columns))
            .y_labels(6)
            .y_label_formatter(&|v| format!("{:.0}%", v * 100.0))
            .y_desc("share of images")
            .x_desc("IoU threshold")
            .label_style(font(14.0))
            .axis_desc_style(font(15.0))
            .light_line_style(TRANSPARENT)
            .draw()
            .map_err(de)?;
        bars.draw_series(self.columns.iter().enumerate().map(|(i, c)| {
            let x = i as f64;
            Rectangle::new([(x - 0.35, 0.0), (x + 0.35, c.share)], PALETTE[0].filled())
        }))
        .map_err(de)?;
        bars.draw_series(self.columns.iter().enumerate().map(|(i, c)| {
            Text::new(
                format!("{:.0}%", c.share * 100.0),
                (i as f64, c.share + 0.06),
                centred(13.0, BLACK),
            )
        }))
        .map_err(de)?;
        Ok(())
    }
}
