//! Bar charts of counts per category and histograms, for the dataset card.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::{DrawResult, Figure, PALETTE, centred, de, font};

/// Values per category, one bar each.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct BarPanel {
    pub title: String,
    pub y_label: String,
    pub categories: Vec<String>,
    pub values: Vec<f64>,
    /// The top of the value axis (e.g. 100 for percentages); default: the largest value (at
    /// least 1) plus room for the labels.
    pub y_max: Option<f64>,
    /// An interval per bar (e.g. a 95 % confidence interval), drawn as a whisker; empty or
    /// `None` entries draw none.
    pub intervals: Vec<Option<(f64, f64)>>,
    /// The palette index of each bar; empty: one colour per bar in turn.
    pub colours: Vec<usize>,
    /// The text above each bar; empty: the value, rounded.
    pub value_labels: Vec<String>,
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

/// The top of a panel's value axis: `y_max`, or the largest value or interval end (at least 1),
/// plus 15 % for the labels.
fn axis_top(p: &BarPanel) -> f64 {
    let highest = p
        .values
        .iter()
        .copied()
        .chain(p.intervals.iter().flatten().map(|i| i.1))
        .fold(0.0, f64::max);
    match p.y_max {
        Some(m) => m.max(highest) * 1.12,
        None => highest.max(1.0) * 1.15,
    }
}

fn draw_bars<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, p: &BarPanel) -> DrawResult {
    let n = p.categories.len().max(1);
    let top = axis_top(p);
    let y_max = p.y_max;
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
        .y_label_formatter(&|v| {
            // Nothing above the axis' own top (100 % is the last tick of a percentage).
            if y_max.is_some_and(|m| *v > m + 1e-9) {
                String::new()
            } else if y_max.is_some() && top <= 2.5 {
                // Shares (0–1): one decimal, or the ticks would be 0 and 1 only.
                format!("{v:.1}")
            } else {
                integer_label(*v)
            }
        })
        .label_style(font(13.0))
        .axis_desc_style(font(14.0))
        .light_line_style(TRANSPARENT)
        .draw()
        .map_err(de)?;
    let colour = |i: usize| PALETTE[p.colours.get(i).copied().unwrap_or(i) % PALETTE.len()];
    chart
        .draw_series(p.values.iter().enumerate().map(|(i, &v)| {
            let x = i as f64;
            Rectangle::new([(x - 0.35, 0.0), (x + 0.35, v)], colour(i).filled())
        }))
        .map_err(de)?;
    let interval = |i: usize| p.intervals.get(i).copied().flatten();
    for (i, (lo, hi)) in (0..p.values.len()).filter_map(|i| interval(i).map(|r| (i, r))) {
        let x = i as f64;
        let style = BLACK.stroke_width(2);
        chart
            .draw_series([
                PathElement::new(vec![(x, lo), (x, hi)], style),
                PathElement::new(vec![(x - 0.12, lo), (x + 0.12, lo)], style),
                PathElement::new(vec![(x - 0.12, hi), (x + 0.12, hi)], style),
            ])
            .map_err(de)?;
    }
    chart
        .draw_series(p.values.iter().enumerate().map(|(i, &v)| {
            let above = interval(i).map_or(v, |r| r.1.max(v));
            let text = p
                .value_labels
                .get(i)
                .cloned()
                .unwrap_or_else(|| format!("{v:.0}"));
            Text::new(text, (i as f64, above + top * 0.04), centred(13.0, BLACK))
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
        // Wider panels for many bars (e.g. a model and its baseline per group).
        let widest = self
            .panels
            .iter()
            .map(|p| p.categories.len())
            .max()
            .unwrap_or(1);
        let panel = 460.max(40 + 150 * widest as u32);
        (panel * self.panels.len().max(1) as u32, 44 + 340)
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_percentage_axis_reaches_100_whatever_the_values() {
        let p = BarPanel {
            values: vec![0.0, 0.0],
            y_max: Some(100.0),
            ..BarPanel::default()
        };
        assert!(axis_top(&p) > 100.0 && axis_top(&p) < 115.0);
        // Without y_max, zeros give the old 0–1 axis: what made "%" read 0–1.
        let counts = BarPanel {
            values: vec![0.0],
            ..BarPanel::default()
        };
        assert!(axis_top(&counts) < 2.0);
        // Interval ends count.
        let ci = BarPanel {
            values: vec![10.0],
            intervals: vec![Some((5.0, 40.0))],
            ..BarPanel::default()
        };
        assert!(axis_top(&ci) >= 40.0);
    }

    #[test]
    fn whiskers_and_labels_are_drawn() {
        let fig = Bars {
            title: "t".into(),
            panels: vec![BarPanel {
                title: "success".into(),
                y_label: "lifted (%)".into(),
                categories: vec!["model".into(), "random".into()],
                values: vec![52.0, 19.0],
                y_max: Some(100.0),
                intervals: vec![Some((42.0, 62.0)), None],
                colours: vec![0, 1],
                value_labels: vec!["52% (48/92)".into(), "19%".into()],
            }],
        };
        let dir = tempfile::tempdir().unwrap();
        let w = crate::plot::render(&fig, dir.path(), "bars", true).unwrap();
        let svg = std::fs::read_to_string(w.svg.unwrap()).unwrap();
        assert!(svg.contains("52% (48/92)") && svg.contains("100"), "{svg}");
        let img = image::open(&w.png).unwrap().to_rgb8();
        // The model's bar in palette blue, the baseline in orange.
        let blue = img.pixels().filter(|p| p.0 == [0, 114, 178]).count();
        assert!(blue > 500, "{blue} blue pixels");
    }
}
