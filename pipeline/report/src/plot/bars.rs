//! Bar charts of counts per category and histograms, for the dataset card.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::{DrawResult, Figure, PALETTE, centred, de, font};

/// Counts per category, one bar each.
#[derive(Debug, Clone, PartialEq)]
pub struct BarPanel {
    pub title: String,
    pub y_label: String,
    pub categories: Vec<String>,
    pub values: Vec<f64>,
}

/// Bar panels side by side.
#[derive(Debug, Clone, PartialEq)]
pub struct Bars {
    pub title: String,
    pub panels: Vec<BarPanel>,
}

/// Histogram bins `(lo, hi, count)`.
pub type Bins = Vec<(f64, f64, f64)>;

/// One histogram panel: bins per series (e.g. per source), overlaid.
#[derive(Debug, Clone, PartialEq)]
pub struct HistPanel {
    pub title: String,
    pub x_label: String,
    pub series: Vec<(String, Bins)>,
}

/// Histogram panels side by side.
#[derive(Debug, Clone, PartialEq)]
pub struct Histograms {
    pub title: String,
    pub panels: Vec<HistPanel>,
}

fn header<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
) -> Result<DrawingArea<DB, Shift>, String> {
    let (head, body) = root.split_vertically(44);
    head.draw(&Text::new(title.to_owned(), (16, 10), font(20.0)))
        .map_err(de)?;
    Ok(body)
}

fn integer_label(v: f64) -> String {
    if (v - v.round()).abs() < 1e-6 {
        format!("{v:.0}")
    } else {
        String::new()
    }
}

fn draw_bars<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, p: &BarPanel) -> DrawResult {
    let n = p.categories.len().max(1);
    let top = p.values.iter().copied().fold(0.0, f64::max).max(1.0) * 1.15;
    let mut chart = ChartBuilder::on(area)
        .caption(p.title.clone(), font(16.0))
        .margin(10)
        .x_label_area_size(36)
        .y_label_area_size(64)
        .build_cartesian_2d(-0.5..n as f64 - 0.5, 0f64..top)
        .map_err(de)?;
    let cats = p.categories.clone();
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(n)
        .x_label_formatter(&|v| {
            let i = v.round();
            if (v - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < cats.len() {
                cats[i as usize].clone()
            } else {
                String::new()
            }
        })
        .y_desc(p.y_label.clone())
        .y_label_formatter(&|v| integer_label(*v))
        .label_style(font(13.0))
        .axis_desc_style(font(14.0))
        .light_line_style(TRANSPARENT)
        .draw()
        .map_err(de)?;
    chart
        .draw_series(p.values.iter().enumerate().map(|(i, &v)| {
            let x = i as f64;
            Rectangle::new(
                [(x - 0.35, 0.0), (x + 0.35, v)],
                PALETTE[i % PALETTE.len()].filled(),
            )
        }))
        .map_err(de)?;
    chart
        .draw_series(p.values.iter().enumerate().map(|(i, &v)| {
            Text::new(
                format!("{v:.0}"),
                (i as f64, v + top * 0.04),
                centred(13.0, BLACK),
            )
        }))
        .map_err(de)?;
    Ok(())
}

fn draw_hist<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, p: &HistPanel) -> DrawResult {
    let bins = p.series.iter().flat_map(|s| s.1.iter());
    let (lo, hi, top) = bins.fold(
        (f64::INFINITY, f64::NEG_INFINITY, 1.0f64),
        |(a, b, t), &(l, h, n)| (a.min(l), b.max(h), t.max(n)),
    );
    let (lo, hi) = if lo.is_finite() { (lo, hi) } else { (0.0, 1.0) };
    let mut chart = ChartBuilder::on(area)
        .caption(p.title.clone(), font(16.0))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(lo..hi, 0f64..top * 1.1)
        .map_err(de)?;
    chart
        .configure_mesh()
        .x_desc(p.x_label.clone())
        .y_desc("positive grasps")
        .y_label_formatter(&|v| integer_label(*v))
        .x_label_formatter(&|v| format!("{v:.0}"))
        .label_style(font(12.0))
        .axis_desc_style(font(13.0))
        .light_line_style(TRANSPARENT)
        .draw()
        .map_err(de)?;
    for (k, (label, bins)) in p.series.iter().enumerate() {
        let c = PALETTE[k % PALETTE.len()];
        chart
            .draw_series(
                bins.iter()
                    .map(|&(l, h, n)| Rectangle::new([(l, 0.0), (h, n)], c.mix(0.55).filled())),
            )
            .map_err(de)?
            .label(label.clone())
            .legend(move |(x, y)| {
                Rectangle::new([(x, y - 5), (x + 14, y + 5)], c.mix(0.55).filled())
            });
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(180, 180, 180))
        .label_font(font(12.0))
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(de)?;
    Ok(())
}

impl Figure for Bars {
    fn size(&self) -> (u32, u32) {
        (460 * self.panels.len().max(1) as u32, 44 + 340)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult {
        let body = header(root, &self.title)?;
        let areas = body.split_evenly((1, self.panels.len().max(1)));
        for (a, p) in areas.iter().zip(&self.panels) {
            draw_bars(a, p)?;
        }
        Ok(())
    }
}

impl Figure for Histograms {
    fn size(&self) -> (u32, u32) {
        (440 * self.panels.len().max(1) as u32, 44 + 340)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult {
        let body = header(root, &self.title)?;
        let areas = body.split_evenly((1, self.panels.len().max(1)));
        for (a, p) in areas.iter().zip(&self.panels) {
            draw_hist(a, p)?;
        }
        Ok(())
    }
}
