//! Learning curves: one panel per metric, train vs validation, per phase.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::{DrawResult, Figure, PALETTE, de, font};

/// One line of a panel.
#[derive(Debug, Clone, PartialEq)]
pub struct CurveSeries {
    /// Legend text, e.g. `train · head`.
    pub label: String,
    /// Index into [`PALETTE`] (one per subset).
    pub colour: usize,
    /// Marker shape (one per phase): 0 circle, 1 triangle, 2 cross, else square.
    pub marker: usize,
    /// `(epoch, value)`, by epoch.
    pub points: Vec<(f64, f64)>,
    /// Join the points with a line (false: markers only, a scatter).
    pub line: bool,
}

/// One metric.
#[derive(Debug, Clone, PartialEq)]
pub struct CurvePanel {
    pub title: String,
    /// The x axis: `epoch` and `trial` are whole numbers (ticks at integers, ±0.5 margins);
    /// anything else is continuous.
    pub x_label: String,
    /// Axis label with the unit.
    pub y_label: String,
    pub series: Vec<CurveSeries>,
    /// Where each phase after the first starts: `(epoch, phase)`.
    pub phase_starts: Vec<(f64, String)>,
    /// Whether the metric grows as training goes well (the legend goes bottom right).
    pub rising: bool,
}

/// The learning curves of one run.
#[derive(Debug, Clone, PartialEq)]
pub struct LearningCurves {
    pub title: String,
    pub subtitle: String,
    pub panels: Vec<CurvePanel>,
}

const PANEL: (u32, u32) = (440, 340);

impl LearningCurves {
    fn grid(&self) -> (usize, usize) {
        let cols = self.panels.len().clamp(1, 3);
        (cols, self.panels.len().div_ceil(cols).max(1))
    }
}

fn padded(lo: f64, hi: f64) -> (f64, f64) {
    if !(lo.is_finite() && hi.is_finite()) {
        return (0.0, 1.0);
    }
    let span = hi - lo;
    if span <= f64::EPSILON * hi.abs().max(1.0) {
        let d = (hi.abs() * 0.1).max(0.05);
        (lo - d, hi + d)
    } else {
        (lo - 0.08 * span, hi + 0.08 * span)
    }
}

/// A tick label with as many digits as the axis span needs (scientific below 0.02).
fn tick(v: f64, span: f64) -> String {
    if span >= 20.0 {
        format!("{v:.0}")
    } else if span >= 2.0 {
        format!("{v:.1}")
    } else if span >= 0.2 {
        format!("{v:.2}")
    } else if span >= 0.02 {
        format!("{v:.3}")
    } else if v == 0.0 {
        "0".into()
    } else {
        format!("{v:.2e}")
    }
}

fn draw_panel<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, p: &CurvePanel) -> DrawResult {
    let xs = p.series.iter().flat_map(|s| s.points.iter().map(|q| q.0));
    let ys = p.series.iter().flat_map(|s| s.points.iter().map(|q| q.1));
    let (x0, x1) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    let (y0, y1) = ys.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    let whole = matches!(p.x_label.as_str(), "epoch" | "trial");
    let (x0, x1) = if !x0.is_finite() {
        (0.0, 1.0)
    } else if whole {
        (x0 - 0.5, x1 + 0.5)
    } else {
        padded(x0, x1)
    };
    let (y0, y1) = padded(y0, y1);
    let mut chart = ChartBuilder::on(area)
        .caption(p.title.clone(), font(16.0))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(62)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(de)?;
    chart
        .configure_mesh()
        .x_desc(p.x_label.clone())
        .y_desc(p.y_label.clone())
        .x_label_formatter(&|v| {
            if !whole {
                tick(*v, x1 - x0)
            } else if (v - v.round()).abs() < 1e-6 {
                format!("{v:.0}")
            } else {
                String::new()
            }
        })
        .y_label_formatter(&|v| tick(*v, y1 - y0))
        .label_style(font(12.0))
        .axis_desc_style(font(13.0))
        .light_line_style(TRANSPARENT)
        .draw()
        .map_err(de)?;
    for (x, phase) in &p.phase_starts {
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(*x - 0.5, y0), (*x - 0.5, y1)],
                RGBColor(150, 150, 150).stroke_width(1),
            )))
            .map_err(de)?;
        chart
            .draw_series(std::iter::once(Text::new(
                phase.clone(),
                (*x - 0.4, y1 - 0.02 * (y1 - y0)),
                font(11.0).color(&RGBColor(110, 110, 110)),
            )))
            .map_err(de)?;
    }
    for s in &p.series {
        let c = PALETTE[s.colour % PALETTE.len()];
        let joined = if s.line { s.points.clone() } else { Vec::new() };
        chart
            .draw_series(LineSeries::new(joined, c.stroke_width(2)))
            .map_err(de)?
            .label(s.label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 22, y)], c.stroke_width(3)));
        match s.marker {
            0 => chart
                .draw_series(s.points.iter().map(|&q| Circle::new(q, 3, c.filled())))
                .map(|_| ()),
            1 => chart
                .draw_series(
                    s.points
                        .iter()
                        .map(|&q| TriangleMarker::new(q, 4, c.filled())),
                )
                .map(|_| ()),
            2 => chart
                .draw_series(
                    s.points
                        .iter()
                        .map(|&q| Cross::new(q, 4, c.stroke_width(2))),
                )
                .map(|_| ()),
            _ => {
                chart
                    .draw_series(s.points.iter().map(|&q| {
                        EmptyElement::at(q) + Rectangle::new([(-3, -3), (3, 3)], c.filled())
                    }))
                    .map(|_| ())
            }
        }
        .map_err(de)?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(180, 180, 180))
        .label_font(font(12.0))
        .position(if p.rising {
            SeriesLabelPosition::LowerRight
        } else {
            SeriesLabelPosition::UpperRight
        })
        .draw()
        .map_err(de)?;
    Ok(())
}

impl Figure for LearningCurves {
    fn size(&self) -> (u32, u32) {
        let (cols, rows) = self.grid();
        (PANEL.0 * cols as u32, 64 + PANEL.1 * rows as u32)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult {
        let (head, body) = root.split_vertically(64);
        head.draw(&Text::new(self.title.clone(), (16, 10), font(20.0)))
            .map_err(de)?;
        head.draw(&Text::new(
            self.subtitle.clone(),
            (16, 38),
            font(14.0).color(&RGBColor(80, 80, 80)),
        ))
        .map_err(de)?;
        let (cols, rows) = self.grid();
        let areas = body.split_evenly((rows, cols));
        for (area, panel) in areas.iter().zip(&self.panels) {
            draw_panel(area, panel)?;
        }
        Ok(())
    }
}
