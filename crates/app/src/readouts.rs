//! The readouts above the view (lambda against lambda_cr and lambda_max, amplitude, voltage,
//! saturation) and the status line below it (time, lag, frame time, notices).

use eframe::egui;

use super::*;

impl PanelApp {
    pub(crate) fn readouts_ui(&mut self, ui: &mut egui::Ui) {
        let lambda = self.settings.case.aero.lambda;
        let lcr = self.model.as_ref().and_then(|m| m.lambda_cr);
        let converged = self
            .model
            .as_ref()
            .and_then(|m| m.lambda_cr_converged.clone());
        let tcr = self.model.as_ref().and_then(|m| m.t0_cr);
        let kind = self.settings.controller.kind;
        let lmax = self.lambda_max_of(kind).cloned();
        let Recent {
            amplitude: amp,
            peak_v,
            saturated_fraction: sat_frac,
        } = self.recent();
        ui.horizontal_wrapped(|ui| {
            ui.heading("panel-flutter");
            ui.separator();
            ui.label(egui::RichText::new(format!("lambda = {lambda:.0}")).strong());
            ui.label(format!("lambda_cr = {}", fmt_opt(lcr, 1)))
                .on_hover_text("flutter boundary of the chosen modal basis");
            if let Some((c, basis)) = &converged {
                ui.label(format!(
                    "converged: {c:.1} ({} {} modes)",
                    basis.modes, basis.selection
                ));
            }
            let lmax_text = match &lmax {
                Some(Ok([lo, _])) => format!("lambda_max = {lo:.0}"),
                Some(Err(_)) => "lambda_max = n/a".into(),
                None if kind == ControllerKind::None => "lambda_max: choose a controller".into(),
                None => match self.live.jobs.get(jobs::Slot::LambdaMax(kind)) {
                    Some(job) if job.running && job.done > 0 => {
                        format!("lambda_max = ... (trial {})", job.done)
                    }
                    _ => "lambda_max = ...".into(),
                },
            };
            ui.label(lmax_text);
            ui.label(format!("T0_cr = {} C", fmt_opt(tcr, 2)));
            ui.separator();
            ui.label(format!("amplitude |w/h| = {amp:.3}"));
            ui.label(format!("peak V = {peak_v:.0} V"));
            ui.label(format!("saturated = {:.0} %", 100.0 * sat_frac));
            if let Some(s) = self.latest.as_ref().filter(|s| s.design_modes != s.plant_modes) {
                ui.separator();
                let share = s
                    .out_of_design_energy_fraction
                    .map_or("-".into(), |f| format!("{:.1} %", 100.0 * f));
                ui.label(format!(
                    "designed on {} of {} modes, energy outside {share}",
                    s.design_modes, s.plant_modes
                ))
                .on_hover_text(format!(
                    "control.design_basis: the controller (and its observer) know only {} of the plant's modes; the share of the modal energy outside them over the last {} tau (spillover)",
                    s.design_modes,
                    worker::DESIGN_ENERGY_WINDOW_TAU
                ));
            }
        });
        if let (Some(l), Some((c, basis))) = (lcr, &converged) {
            if let Some(w) = panel_flutter_core::analysis::truncation_warning(l, *c, basis) {
                ui.colored_label(
                    egui::Color32::from_rgb(230, 160, 40),
                    format!("warning: {w}"),
                );
            }
        }
        let restabilised = self
            .model
            .as_ref()
            .map(|m| m.restabilised.clone())
            .unwrap_or_default();
        let regime = regime_text(lambda, lcr, &restabilised, lmax.as_ref(), kind);
        let colour = regime_colour(&regime);
        ui.label(egui::RichText::new(regime).color(colour).strong());
    }

    /// The readouts over the last half plot window (at least 0.2 tau).
    pub(crate) fn recent(&self) -> Recent {
        let window = (self.settings.window_tau * 0.5).max(0.2);
        let now = self.history.back().map_or(0.0, |p| p.tau);
        let v_max = self.settings.controller.v_max;
        let (mut amplitude, mut peak_v, mut saturated, mut count) = (0.0f64, 0.0f64, 0usize, 0);
        for p in self
            .history
            .iter()
            .rev()
            .take_while(|p| p.tau >= now - window)
        {
            amplitude = amplitude.max(p.w_over_h.abs());
            peak_v = peak_v.max(p.voltage_v.abs());
            if p.voltage_v.abs() >= v_max * (1.0 - 1e-9) {
                saturated += 1;
            }
            count += 1;
        }
        Recent {
            amplitude,
            peak_v,
            saturated_fraction: if count > 0 {
                saturated as f64 / count as f64
            } else {
                0.0
            },
        }
    }

    pub(crate) fn status_ui(&mut self, ui: &mut egui::Ui) {
        ui.horizontal_wrapped(|ui| {
            if let Some(base) = self.share_base.clone() {
                if ui
                    .button("Copy link")
                    .on_hover_text(
                        "a link that opens this state: lambda, controller, V_max, camera",
                    )
                    .clicked()
                {
                    let url = format!("{base}?{}", share::encode(&self.settings));
                    ui.ctx().copy_text(url.clone());
                    self.notice(format!("link copied: {url}"), false);
                }
            }
            if let Some(s) = &self.latest {
                ui.label(format!(
                    "tau = {:.2}  t = {:.4} s  steps {}",
                    s.tau, s.time_s, s.steps
                ));
                let lag_colour = if s.lag_s > 0.05 {
                    egui::Color32::from_rgb(200, 80, 0)
                } else {
                    ui.visuals().text_color()
                };
                ui.label(
                    egui::RichText::new(format!("lag behind playback {:.0} ms", 1000.0 * s.lag_s))
                        .color(lag_colour),
                );
                ui.label(format!(
                    "frame {:.1} ms (UI CPU {} ms)",
                    1000.0 * self.frame_dt,
                    self.cpu_frame_s
                        .map_or("-".into(), |c| format!("{:.1}", 1000.0 * c))
                ));
                if s.paused {
                    ui.label(egui::RichText::new("PAUSED").strong());
                }
            }
            if let Some(b) = &self.building {
                ui.spinner();
                ui.label(b);
            }
            if let Some(r) = &self.recording {
                ui.label(
                    egui::RichText::new(format!("recording {}", r.display()))
                        .color(egui::Color32::RED),
                );
            }
        });
        for n in &self.notices {
            let colour = if n.error {
                egui::Color32::from_rgb(200, 30, 30)
            } else {
                ui.visuals().weak_text_color()
            };
            ui.label(egui::RichText::new(&n.text).color(colour));
        }
    }
}
