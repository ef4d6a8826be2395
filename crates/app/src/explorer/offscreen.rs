//! The explorer's views drawn offscreen, for `panel-flutter render --view` and the tests: the
//! same drawing functions as the app's tabs, in a light theme, on the headless device.

use eframe::egui;

use super::views::{self, LociOptions};
use panel_flutter_core::analysis::BuiltCase;
use panel_flutter_core::explorer::StudyResult;
use panel_flutter_render::{ui::ui_image, Headless, RenderError};

/// The scale of the offscreen views: 1 up to 1000 pixels wide, 2 from 2000.
fn pixels_per_point(width: u32) -> f32 {
    (width as f32 / 1000.0).clamp(1.0, 2.0)
}

/// A study's result as the app's view draws it, `width` x `height` pixels.
pub fn render_result(
    result: &StudyResult,
    loci: &LociOptions,
    live_lambda: Option<f64>,
    width: u32,
    height: u32,
) -> Result<image::RgbaImage, RenderError> {
    let headless = Headless::new()?;
    let ppp = pixels_per_point(width);
    let plot_h = height as f32 / ppp - 70.0;
    ui_image(&headless, width, height, ppp, |ui| {
        views::result_view(ui, result, loci, live_lambda, plot_h);
    })
}

/// The placement view: the top view of the patches above the study's table.
pub fn render_placement(
    case: &panel_flutter_core::case::Case,
    result: &StudyResult,
    width: u32,
    height: u32,
) -> Result<image::RgbaImage, RenderError> {
    let headless = Headless::new()?;
    let ppp = pixels_per_point(width);
    ui_image(&headless, width, height, ppp, |ui| {
        let w = (ui.available_width() * 0.45).min(560.0);
        let ratio = (case.plate.b / case.plate.a) as f32;
        let mut drag = super::placement::DragState::default();
        ui.label(egui::RichText::new("Actuator placement").strong());
        ui.label(egui::RichText::new(panel_flutter_core::explorer::case_title(case)).small());
        ui.horizontal_top(|ui| {
            super::placement::placement_editor(
                ui,
                case,
                &mut drag,
                egui::vec2(w, w * ratio + 32.0),
            );
            ui.vertical(|ui| {
                if let StudyResult::Placement(p) = result {
                    views::placement_table(ui, p);
                }
            });
        });
    })
}

/// The modal basis: each mode shape drawn by the panel renderer, labelled with its number,
/// half-waves and frequency, in a grid of tiles.
pub fn render_modes(
    built: &BuiltCase,
    view: &panel_flutter_scene::ViewSettings,
    width: u32,
    height: u32,
) -> Result<image::RgbaImage, RenderError> {
    let modal = &built.modal;
    let columns = if modal.n <= 4 { 2 } else { 3 };
    let rows = modal.n.div_ceil(columns).max(1);
    let ppp = pixels_per_point(width);
    let tile_w = (width / columns as u32).saturating_sub(16).max(32);
    let tile_h = (height.saturating_sub((60.0 * ppp) as u32) / rows as u32)
        .saturating_sub((28.0 * ppp) as u32)
        .max(32);
    let sampler = panel_flutter_scene::SurfaceSampler::new(&built.model, modal, 96);
    let headless = Headless::new()?;
    let etas: Vec<Vec<f64>> = (0..modal.n)
        .map(|k| sampler.unit_mode(k, modal.n))
        .collect();
    let tiles: Vec<egui::ColorImage> = panel_flutter_render::offscreen_panel_images(
        &headless, &sampler, &etas, 0.0, view, tile_w, tile_h,
    )?
    .iter()
    .map(|image| {
        egui::ColorImage::from_rgba_unmultiplied(
            [image.width() as usize, image.height() as usize],
            image.as_raw(),
        )
    })
    .collect();
    let title = panel_flutter_core::explorer::case_title(&built.model.case);
    // Loaded once: a handle dropped between passes would free its texture before the paint.
    let mut textures: Vec<egui::TextureHandle> = Vec::new();
    ui_image(&headless, width, height, ppp, |ui| {
        ui.label(egui::RichText::new("Mode shapes of the modal basis").strong());
        ui.label(egui::RichText::new(format!("{title} - peak |w/h| = 1, colour: w/h")).small());
        egui::Grid::new("modes").show(ui, |ui| {
            for (k, tile) in tiles.iter().enumerate() {
                let m = &modal.modes[k];
                ui.vertical(|ui| {
                    ui.label(format!(
                        "mode {}  ({}, {})  {:.1} Hz  omega/omega0 {:.2}",
                        k + 1,
                        m.streamwise_half_waves,
                        m.spanwise_half_waves,
                        m.frequency_hz,
                        m.omega_over_omega0
                    ));
                    if textures.len() <= k {
                        textures.push(ui.ctx().load_texture(
                            format!("mode-{k}"),
                            tile.clone(),
                            egui::TextureOptions::LINEAR,
                        ));
                    }
                    let texture = &textures[k];
                    let size = egui::vec2(tile.size[0] as f32, tile.size[1] as f32) / ppp;
                    ui.image((texture.id(), size));
                });
                if (k + 1) % columns == 0 {
                    ui.end_row();
                }
            }
        });
    })
}

/// The modes as CSV: number, half-waves, frequency.
pub fn modes_csv(built: &BuiltCase) -> String {
    let mut out = format!(
        "# {}\nmode,m,n,frequency_hz,omega_over_omega0\n",
        panel_flutter_core::explorer::case_title(&built.model.case)
    );
    for (k, m) in built.modal.modes.iter().enumerate() {
        out.push_str(&format!(
            "{},{},{},{:.6},{:.6}\n",
            k + 1,
            m.streamwise_half_waves,
            m.spanwise_half_waves,
            m.frequency_hz,
            m.omega_over_omega0
        ));
    }
    out
}
