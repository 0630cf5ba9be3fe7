//! The one font every picture uses, compiled into the binary.
//!
//! plotters' `ttf` backend finds fonts through the system's fontconfig, which needs
//! `libfontconfig1-dev` at build time and a font at run time: a fresh machine may have neither.
//! With plotters' `ab_glyph` backend the glyphs are rasterised in pure Rust from bytes we ship
//! (DejaVu Sans, free licence in `assets/DejaVuSans-LICENSE`), so every picture looks the same on
//! every machine and nothing needs installing.

use std::sync::Once;

use plotters::style::FontStyle;

/// The family name the pictures ask for.
pub const FAMILY: &str = "sans-serif";

static DEJAVU_SANS: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// Registers the bundled font under [`FAMILY`] (all styles fall back to it). Idempotent and
/// cheap after the first call; call it before drawing any text.
pub fn register() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The bytes are a valid TrueType file checked by the test below, so this cannot fail
        // at run time; ignoring the result keeps drawing code free of a panic path.
        let _ = plotters::style::register_font(FAMILY, FontStyle::Normal, DEJAVU_SANS);
    });
}

#[cfg(test)]
mod tests {
    #[test]
    fn bundled_font_parses() {
        assert!(plotters::style::register_font(
            super::FAMILY,
            plotters::style::FontStyle::Normal,
            super::DEJAVU_SANS
        )
        .is_ok());
    }
}
