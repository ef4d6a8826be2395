//! Presentation mode (F11 or the View button; Escape or F11 leaves): for a lecture-hall
//! projector, the 3-D view fills most of the window with one chosen plot under it, the key
//! readouts stand in large type in a strip above the view (never over the panel), a running
//! lesson's text stays under it, and the controls stay hidden until the pointer moves.

use eframe::egui;

use super::plots::{self, LivePlot};
use super::worker::Command;
use super::PanelApp;
use panel_flutter_core::case::ControllerKind;

/// The controls show for this long after the pointer last moved, seconds.
pub const CONTROLS_LINGER_S: f64 = 2.5;
/// UI zoom in presentation mode (large fonts for the back row).
pub const ZOOM: f32 = 1.35;

#[derive(Debug, Clone, PartialEq)]
pub struct Presentation {
    pub plot: LivePlot,
    /// egui time (s) of the last pointer movement or key press.
    pub last_activity: f64,
}

impl PanelApp {
    pub fn presenting(&self) -> bool {
        self.presentation.is_some()
    }

    /// The plot under the view in presentation mode (None outside it).
    pub fn presented_plot(&self) -> Option<LivePlot> {
        self.presentation.as_ref().map(|p| p.plot)
    }

    /// Enters or leaves presentation mode.
    pub fn set_presentation(&mut self, on: bool) {
        match (on, self.presentation.take()) {
            (true, None) => {
                let lesson_plot = self.lesson.as_ref().and_then(|run| run.step().plot);
                self.presentation = Some(Presentation {
                    plot: lesson_plot.unwrap_or(LivePlot::Deflection),
                    last_activity: 0.0,
                });
                self.frame_camera = true;
            }
            (true, Some(p)) => self.presentation = Some(p),
            (false, Some(_)) => self.frame_camera = true,
            (false, None) => {}
        }
        self.presentation_zoom_pending = true;
    }

    /// Applies the zoom (and, natively, full screen) of entering or leaving presentation mode.
    pub(crate) fn apply_presentation_zoom(&mut self, ctx: &egui::Context) {
        if !std::mem::take(&mut self.presentation_zoom_pending) {
            return;
        }
        if self.presenting() {
            if self.zoom_before_presentation.is_none() {
                self.zoom_before_presentation = Some(ctx.zoom_factor());
            }
            ctx.set_zoom_factor(ZOOM);
        } else if let Some(z) = self.zoom_before_presentation.take() {
            ctx.set_zoom_factor(z);
        }
        #[cfg(not(target_arch = "wasm32"))]
        if !self.benchmarking {
            ctx.send_viewport_cmd(egui::ViewportCommand::Fullscreen(self.presenting()));
        }
    }

    /// The whole frame in presentation mode.
    pub(crate) fn presentation_ui(&mut self, ui: &mut egui::Ui, ctx: &egui::Context) {
        let now = ctx.input(|i| i.time);
        let active =
            ctx.input(|i| i.pointer.is_moving() || i.pointer.any_down() || !i.keys_down.is_empty());
        let Some(p) = self.presentation.as_mut() else {
            return;
        };
        if active || p.last_activity == 0.0 {
            p.last_activity = now;
        }
        let show_controls = now - p.last_activity < CONTROLS_LINGER_S;
        if show_controls {
            egui::Panel::top("presentation controls").show(ui, |ui| {
                self.presentation_controls_ui(ui);
            });
            // Hide the controls again when the pointer rests.
            ctx.request_repaint_after(std::time::Duration::from_secs_f64(CONTROLS_LINGER_S));
        }
        if self.lesson.is_some() {
            egui::Panel::bottom("lesson").show(ui, |ui| self.lesson_ui(ui));
        }
        egui::CentralPanel::default().show(ui, |ui| {
            self.readouts_strip(ui);
            let avail = ui.available_size();
            let view_h = (avail.y * 0.66).max(160.0);
            ui.vertical(|ui| {
                super::view3d::panel_view_ui(ui, self, egui::vec2(avail.x, view_h));
            });
            let plot = self
                .presentation
                .as_ref()
                .map_or(LivePlot::Deflection, |p| p.plot);
            let window = plots::window(&self.history, self.settings.window_tau);
            let modes = self.latest.as_ref().map_or(0, |s| s.eta.len());
            plots::plot_ui(
                ui,
                plot,
                &window,
                &self.settings,
                modes,
                plots::PlotLook {
                    size: egui::vec2(avail.x - 8.0, (avail.y - view_h - 16.0).max(80.0)),
                    line_width: 3.0,
                    software: self.software_adapter,
                },
            );
        });
    }

    fn presentation_controls_ui(&mut self, ui: &mut egui::Ui) {
        ui.horizontal_wrapped(|ui| {
            if ui.button("Leave presentation (Esc)").clicked() {
                self.set_presentation(false);
            }
            ui.separator();
            self.lambda_slider(ui, "lambda");
            ui.separator();
            let mut c = self.settings.controller.clone();
            ui.radio_value(&mut c.kind, ControllerKind::None, "None");
            ui.radio_value(&mut c.kind, ControllerKind::Lqr, "LQR");
            ui.radio_value(&mut c.kind, ControllerKind::Fl, "FL");
            self.apply_controller_settings(c);
            ui.separator();
            if let Some(p) = self.presentation.as_mut() {
                egui::ComboBox::from_id_salt("presented plot")
                    .selected_text(p.plot.label())
                    .show_ui(ui, |ui| {
                        for which in LivePlot::ALL {
                            ui.selectable_value(&mut p.plot, which, which.label());
                        }
                    });
            }
            if ui.button("Kick (K)").clicked() {
                self.send(Command::Kick(0.1));
            }
        });
    }

    /// lambda, controller, amplitude, peak voltage and the regime, large, in a strip of their
    /// own above the 3-D view.
    fn readouts_strip(&self, ui: &mut egui::Ui) {
        let lambda = self.settings.case.aero.lambda;
        let kind = self.settings.controller.kind;
        let controller = match kind {
            ControllerKind::None => "no control",
            ControllerKind::Lqr => "LQR",
            ControllerKind::Fl => "feedback linearisation",
        };
        let window = plots::window(&self.history, (0.5 * self.settings.window_tau).max(0.2));
        let amplitude = window.iter().map(|p| p.w_over_h.abs()).fold(0.0, f64::max);
        let peak_v = window.iter().map(|p| p.voltage_v.abs()).fold(0.0, f64::max);
        let lcr = self.model.as_ref().and_then(|m| m.lambda_cr);
        let restabilised = self
            .model
            .as_ref()
            .map(|m| m.restabilised.clone())
            .unwrap_or_default();
        let regime = super::regime_text(lambda, lcr, &restabilised, self.lambda_max_of(kind), kind);
        let ink = egui::Color32::from_rgb(20, 30, 60);
        ui.horizontal_wrapped(|ui| {
            ui.label(
                egui::RichText::new(format!("lambda {lambda:.0}   {controller}"))
                    .size(30.0)
                    .color(ink),
            );
            ui.add_space(24.0);
            ui.label(
                egui::RichText::new(format!("|w/h| {amplitude:.2}   peak {peak_v:.0} V"))
                    .size(22.0)
                    .color(ink),
            );
        });
        let colour = super::regime_colour(&regime);
        ui.label(egui::RichText::new(regime).size(22.0).color(colour));
    }
}
