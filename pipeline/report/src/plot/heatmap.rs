//! Accuracy over the (IoU threshold, angle threshold) grid, values in the cells and the
//! standard cell outlined.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::{DrawResult, Figure, centred, de, font};

/// A heatmap of accuracy: rows are IoU thresholds (bottom to top), columns angle thresholds.
#[derive(Debug, Clone, PartialEq)]
pub struct Heatmap {
    pub title: String,
    /// Second title line (image count, …).
    pub subtitle: String,
    pub t_iou: Vec<f64>,
    pub t_ang: Vec<i64>,
    /// `accuracy[i][j]` at `t_iou[i]`, `t_ang[j]`, in [0, 1]; `None` draws a grey cell.
    pub accuracy: Vec<Vec<Option<f64>>>,
    /// The cell to outline, `(i, j)`: the standard one (IoU 0.25, 30°).
    pub highlight: Option<(usize, usize)>,
}

/// Viridis at 9 stops (matplotlib's values), linearly interpolated.
const VIRIDIS: [(u8, u8, u8); 9] = [
    (68, 1, 84),
    (71, 44, 122),
    (59, 81, 139),
    (44, 113, 142),
    (33, 144, 141),
    (39, 173, 129),
    (92, 200, 99),
    (170, 220, 50),
    (253, 231, 37),
];

/// The colour of an accuracy in [0, 1] (viridis).
pub fn cell_colour(v: f64) -> RGBColor {
    let x = v.clamp(0.0, 1.0) * (VIRIDIS.len() - 1) as f64;
    let i = (x.floor() as usize).min(VIRIDIS.len() - 2);
    let f = x - i as f64;
    let (a, b) = (VIRIDIS[i], VIRIDIS[i + 1]);
    let mix = |p: u8, q: u8| (f64::from(p) + f * (f64::from(q) - f64::from(p))).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// Black text on light cells, white on dark ones.
fn text_colour(c: RGBColor) -> RGBColor {
    let luma = 0.299 * f64::from(c.0) + 0.587 * f64::from(c.1) + 0.114 * f64::from(c.2);
    if luma > 140.0 { BLACK } else { WHITE }
}

impl Figure for Heatmap {
    fn size(&self) -> (u32, u32) {
        (820, 660)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult {
        let (nx, ny) = (self.t_ang.len(), self.t_iou.len());
        let (head, body) = root.split_vertically(64);
        head.draw(&Text::new(self.title.clone(), (16, 10), font(20.0)))
            .map_err(de)?;
        head.draw(&Text::new(
            self.subtitle.clone(),
            (16, 38),
            font(14.0).color(&RGBColor(80, 80, 80)),
        ))
        .map_err(de)?;
        let (main, bar) = body.split_horizontally(720);
        let (nxf, nyf) = (nx as f64, ny as f64);
        let mut chart = ChartBuilder::on(&main)
            .margin(12)
            .x_label_area_size(56)
            .y_label_area_size(76)
            .build_cartesian_2d(-0.5..nxf - 0.5, -0.5..nyf - 0.5)
            .map_err(de)?;
        let t_ang = self.t_ang.clone();
        let t_iou = self.t_iou.clone();
        let at = |v: f64, n: usize| -> Option<usize> {
            let i = v.round();
            ((v - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < n).then_some(i as usize)
        };
        chart
            .configure_mesh()
            .disable_mesh()
            .x_labels(nx)
            .y_labels(ny)
            .x_label_formatter(&|v| {
                at(*v, t_ang.len()).map_or_else(String::new, |i| t_ang[i].to_string())
            })
            .y_label_formatter(&|v| {
                at(*v, t_iou.len()).map_or_else(String::new, |i| format!("{:.2}", t_iou[i]))
            })
            .x_desc("angle threshold t_ang (°): angle difference < t_ang")
            .y_desc("IoU threshold t_iou: IoU > t_iou")
            .label_style(font(14.0))
            .axis_desc_style(font(15.0))
            .draw()
            .map_err(de)?;
        let cells: Vec<(usize, usize, Option<f64>)> = (0..ny)
            .flat_map(|i| (0..nx).map(move |j| (i, j)))
            .map(|(i, j)| {
                (
                    i,
                    j,
                    self.accuracy
                        .get(i)
                        .and_then(|r| r.get(j))
                        .copied()
                        .flatten(),
                )
            })
            .collect();
        let rect = |i: usize, j: usize| {
            [
                (j as f64 - 0.5, i as f64 + 0.5),
                (j as f64 + 0.5, i as f64 - 0.5),
            ]
        };
        chart
            .draw_series(cells.iter().map(|&(i, j, v)| {
                let c = v.map_or(RGBColor(210, 210, 210), cell_colour);
                Rectangle::new(rect(i, j), c.filled())
            }))
            .map_err(de)?;
        chart
            .draw_series(cells.iter().map(|&(i, j, v)| {
                let c = v.map_or(RGBColor(210, 210, 210), cell_colour);
                let label = v.map_or_else(|| "–".to_owned(), |v| format!("{v:.2}"));
                Text::new(label, (j as f64, i as f64), centred(14.0, text_colour(c)))
            }))
            .map_err(de)?;
        if let Some((i, j)) = self.highlight {
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    rect(i, j),
                    ShapeStyle {
                        color: RED.to_rgba(),
                        filled: false,
                        stroke_width: 4,
                    },
                )))
                .map_err(de)?;
        }
        // Colour bar, in pixels of its area: 0 at the bottom, 1 at the top.
        let (_, bh) = bar.dim_in_pixel();
        let (top, bottom) = (12i32, bh as i32 - 68);
        let steps = 100;
        for k in 0..steps {
            let v0 = f64::from(k) / f64::from(steps);
            let v1 = f64::from(k + 1) / f64::from(steps);
            let y = |v: f64| bottom - ((f64::from(bottom - top)) * v).round() as i32;
            bar.draw(&Rectangle::new(
                [(8, y(v1)), (30, y(v0))],
                cell_colour(f64::midpoint(v0, v1)).filled(),
            ))
            .map_err(de)?;
        }
        bar.draw(&Rectangle::new(
            [(8, top), (30, bottom)],
            BLACK.stroke_width(1),
        ))
        .map_err(de)?;
        for k in 0..=5 {
            let v = f64::from(k) / 5.0;
            let y = bottom - ((f64::from(bottom - top)) * v).round() as i32;
            bar.draw(&PathElement::new(
                vec![(30, y), (35, y)],
                BLACK.stroke_width(1),
            ))
            .map_err(de)?;
            bar.draw(&Text::new(
                format!("{v:.1}"),
                (38, y),
                font(13.0).pos(plotters::style::text_anchor::Pos::new(
                    plotters::style::text_anchor::HPos::Left,
                    plotters::style::text_anchor::VPos::Center,
                )),
            ))
            .map_err(de)?;
        }
        bar.draw(&Text::new("accuracy", (4, bottom + 14), font(13.0)))
            .map_err(de)?;
        Ok(())
    }
}
