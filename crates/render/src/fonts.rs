//! The fonts of every egui surface (the app, the browser, offscreen plots): egui's default
//! Ubuntu Light, cut down by `scripts/subset-fonts.sh` to the characters the app can show and
//! without its TrueType hinting. egui's fonts were 675 KB of the browser module, 320 KB of it
//! gzipped; this one is 29 KB (15 KB). The app shows no monospaced text, so the monospace
//! family is Ubuntu Light too, and no brand logos, so egui's icon font is left out.

use eframe::egui::{self, FontData, FontDefinitions, FontFamily};
use std::sync::Arc;

const UBUNTU_LIGHT: &[u8] = include_bytes!("../../../assets/fonts/Ubuntu-Light-subset.ttf");

/// egui's default proportional font for both families.
pub fn definitions() -> FontDefinitions {
    let mut fonts = FontDefinitions::empty();
    fonts.font_data.insert(
        "Ubuntu-Light".to_owned(),
        Arc::new(FontData::from_static(UBUNTU_LIGHT)),
    );
    for family in [FontFamily::Proportional, FontFamily::Monospace] {
        fonts
            .families
            .insert(family, vec!["Ubuntu-Light".to_owned()]);
    }
    fonts
}

/// Installs [`definitions`] in `ctx`.
pub fn install(ctx: &egui::Context) {
    ctx.set_fonts(definitions());
}
