//! Plots as plain data → PNG (and SVG) files, with plotters.
//!
//! Each figure is a data struct implementing [`Figure`]: its size and how it draws on any
//! plotters backend, so the same code writes the PNG (bitmap backend, embedded font) and the
//! SVG. Image grids ([`grid`]) are PNG only: they are photographs.

pub mod bars;
pub mod curves;
pub mod grid;
pub mod heatmap;
pub mod violin;

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor;

pub use bars::{BarPanel, Bars, HistPanel, Histograms};
pub use curves::{CurvePanel, CurveSeries, LearningCurves};
pub use grid::{ImageGrid, Tile};
pub use heatmap::Heatmap;
pub use violin::{Violin, ViolinColumn};

/// Errors of drawing and writing plots.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("drawing {what}: {message}")]
    Draw { what: String, message: String },
    #[error("font: {0}")]
    Font(String),
    #[error("image {what}")]
    Image {
        what: String,
        #[source]
        source: grasp_schema::error::Foreign<image::ImageError>,
    },
}

/// The result of drawing on a backend; errors are turned into strings (backends differ).
pub type DrawResult = Result<(), String>;

/// Converts any plotters drawing error into the string [`DrawResult`] carries.
pub fn de<E: std::fmt::Debug>(e: E) -> String {
    format!("{e:?}")
}

/// A figure that draws itself on any backend.
pub trait Figure {
    /// Size in pixels (PNG) or user units (SVG).
    fn size(&self) -> (u32, u32);
    /// Draws on a white-filled area of [`Figure::size`].
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult;
}

/// The files written for one figure.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Written {
    pub png: PathBuf,
    pub svg: Option<PathBuf>,
}

/// Writes `stem.png` (and `stem.svg` when `svg`) into `dir`.
pub fn render(fig: &impl Figure, dir: &Path, stem: &str, svg: bool) -> Result<Written, PlotError> {
    crate::font::ensure().map_err(PlotError::Font)?;
    let png = dir.join(format!("{stem}.png"));
    let err = |message: String| PlotError::Draw {
        what: png.display().to_string(),
        message,
    };
    {
        let root = BitMapBackend::new(&png, fig.size()).into_drawing_area();
        root.fill(&WHITE).map_err(de).map_err(err)?;
        fig.draw(&root).map_err(err)?;
        root.present().map_err(de).map_err(err)?;
    }
    let svg = if svg {
        let path = dir.join(format!("{stem}.svg"));
        {
            let root = SVGBackend::new(&path, fig.size()).into_drawing_area();
            root.fill(&WHITE).map_err(de).map_err(err)?;
            fig.draw(&root).map_err(err)?;
            root.present().map_err(de).map_err(err)?;
        }
        Some(path)
    } else {
        None
    };
    Ok(Written { png, svg })
}

/// Colours of subsets and series, colour-blind-friendly (Okabe–Ito).
pub const PALETTE: [RGBColor; 8] = [
    RGBColor(0, 114, 178),   // blue
    RGBColor(230, 159, 0),   // orange
    RGBColor(0, 158, 115),   // green
    RGBColor(204, 121, 167), // purple
    RGBColor(213, 94, 0),    // vermillion
    RGBColor(86, 180, 233),  // sky
    RGBColor(240, 228, 66),  // yellow
    RGBColor(0, 0, 0),       // black
];

/// A text style of the plot font.
pub fn font(size: f64) -> TextStyle<'static> {
    TextStyle::from((crate::font::FAMILY, size).into_font())
}

/// Text centred on a point.
pub fn centred(size: f64, color: RGBColor) -> TextStyle<'static> {
    TextStyle {
        color: color.to_backend_color(),
        pos: text_anchor::Pos::new(text_anchor::HPos::Center, text_anchor::VPos::Center),
        ..font(size)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct TextSample;

    impl Figure for TextSample {
        fn size(&self) -> (u32, u32) {
            (420, 120)
        }
        fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult {
            root.draw(&Text::new(
                "1280×720 px · 1024 · 10 12 · 0.71 · Δθ 30°",
                (10, 20),
                font(13.0),
            ))
            .map_err(de)?;
            root.draw(&Text::new(
                "jacquard · 1a9fa4c269 IoU 0.25",
                (10, 60),
                font(20.0),
            ))
            .map_err(de)
        }
    }

    #[test]
    fn text_renders_with_the_embedded_font() {
        let dir = tempfile::tempdir().unwrap();
        let w = render(&TextSample, dir.path(), "text", true).unwrap();
        let img = image::open(&w.png).unwrap().to_rgb8();
        let dark = img.pixels().filter(|p| p.0[0] < 128).count();
        assert!(dark > 200, "{dark} dark pixels: no text drawn?");
        let svg = std::fs::read_to_string(w.svg.unwrap()).unwrap();
        assert!(svg.contains("1280×720 px"));
        if let Some(out) = std::env::var_os("GRASP_PLOT_OUT") {
            std::fs::copy(&w.png, std::path::Path::new(&out).join("text.png")).unwrap();
        }
    }
}
