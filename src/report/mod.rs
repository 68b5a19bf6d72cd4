//! PNG figures (plotters, bitmap backend). Text needs a TrueType font: the first of a
//! few standard system paths is loaded once (`ZLIK_FONT` overrides); Debian/Ubuntu
//! ship one in `fonts-dejavu-core`.
pub mod curves;
pub mod drive_plots;
pub mod inspect_plot;
pub mod study_plots;

use crate::error::{Error, Result};
use std::sync::OnceLock;

const FONT_PATHS: [&str; 4] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/Library/Fonts/Arial.ttf",
];

/// Register "sans-serif" with plotters once; an error names the fix.
pub fn ensure_font() -> Result<()> {
    static DONE: OnceLock<std::result::Result<(), String>> = OnceLock::new();
    DONE.get_or_init(|| {
        let env = std::env::var("ZLIK_FONT").ok();
        let candidates = env.iter().map(String::as_str).chain(FONT_PATHS);
        for p in candidates {
            if let Ok(bytes) = std::fs::read(p) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", plotters::style::FontStyle::Normal, bytes)
                    .is_ok()
                {
                    return Ok(());
                }
            }
        }
        Err("no TrueType font found for figure text; install one (`apt-get install fonts-dejavu-core`) \
             or point ZLIK_FONT at a .ttf file"
            .to_string())
    })
    .clone()
    .map_err(Error::Invalid)
}

pub(crate) fn draw_err(e: impl std::fmt::Display) -> Error {
    Error::Invalid(format!("drawing a figure: {e}"))
}
