//! The one font of every plot: `DejaVu Sans`, compiled in.
//!
//! plotters' `ab_glyph` text needs its fonts registered from TTF bytes. The font is embedded
//! (`assets/DejaVuSans.ttf`, from Debian's `fonts-dejavu-core`; its licence, beside it in
//! `assets/LICENSE-DejaVu.txt`, allows redistribution with the notice), so plots look the same on
//! every machine and no system font package is needed to build or run.

use std::sync::OnceLock;

use plotters::style::FontStyle;

/// The font family name plots use.
pub const FAMILY: &str = "sans-serif";

static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
static REGISTERED: OnceLock<Result<(), String>> = OnceLock::new();

/// Registers the embedded font as [`FAMILY`] (once per process).
pub fn ensure() -> Result<(), String> {
    REGISTERED
        .get_or_init(|| {
            plotters::style::register_font(FAMILY, FontStyle::Normal, FONT)
                .map_err(|_| "the embedded DejaVuSans.ttf is not a valid font".to_owned())
        })
        .clone()
}
