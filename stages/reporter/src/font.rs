//! The one font of every picture: Hack, embedded in the binary by `epaint_default_fonts`,
//! registered once with plotters' font table (no system fonts, no downloads).

use std::sync::OnceLock;

/// The family name pictures ask plotters for.
pub(crate) const FAMILY: &str = "diffsym-sans";

/// Registers the embedded font under [`FAMILY`]; later calls return the first outcome.
pub(crate) fn ensure_registered() -> Result<(), String> {
    static REGISTERED: OnceLock<Result<(), String>> = OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            plotters::style::register_font(
                FAMILY,
                plotters::style::FontStyle::Normal,
                epaint_default_fonts::HACK_REGULAR,
            )
            .map_err(|_| "the embedded Hack font could not be parsed".to_string())
        })
        .clone()
}
