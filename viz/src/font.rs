//! The one typeface of every picture: DejaVu Sans, embedded (the `dejavu` crate), so text draws
//! the same on any machine without system fonts.

use std::sync::Once;

use plotters::style::{FontStyle, register_font};

/// The family name plotters knows it by.
pub const FAMILY: &str = "sans-serif";

/// Registers the typeface with plotters; every drawing calls it first.
pub fn register() {
    static REGISTER: Once = Once::new();
    REGISTER.call_once(|| {
        register_font(FAMILY, FontStyle::Normal, dejavu::sans::regular())
            .unwrap_or_else(|_| panic!("the embedded DejaVu Sans is a valid font"));
    });
}
