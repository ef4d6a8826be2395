//! The explorer: the analysis side of the app. Tabs beside the live view (bifurcation, root
//! loci, lambda_max against V_max, the lambda_max map, mode shapes, actuator placement); each
//! analysis runs as a background job ([`super::jobs`]) with a progress bar and a cancel button
//! while the live simulation keeps running in the panel on the right. A click on a diagram sets
//! the live simulation to that point; every plot exports to PNG (the plot's pixels) and CSV.

#[cfg(not(target_arch = "wasm32"))]
pub mod offscreen;
pub mod placement;
pub mod study_ui;
pub mod views;

use eframe::egui;

use super::jobs::{JobState, Slot};
use super::PanelApp;
use panel_flutter_core::case::{Case, ControllerKind};
use panel_flutter_core::explorer::{Study, StudyKind, StudyResult, StudySpecs};
use views::{LociOptions, Pick};

pub use panel_flutter_live::Tab;

/// A plot's pixels on their way to a PNG: the screenshot's crop rectangle and the file stem.
type PendingExport = std::sync::Arc<std::sync::Mutex<Option<(String, egui::ColorImage)>>>;

/// The explorer's settings and transient state (not saved between sessions).
pub struct ExplorerState {
    pub tab: Tab,
    /// Each study's settings, applied at its next Run.
    pub specs: StudySpecs,
    pub loci_options: LociOptions,
    /// The mode animated in the 3-D view (Modes tab), index into the basis.
    pub animated_mode: Option<usize>,
    /// The case each slot's job ran on (without the live lambda, which every study sweeps or
    /// searches): a result on another case is marked stale.
    job_cases: std::collections::HashMap<Slot, Case>,
    pub(crate) drag: placement::DragState,
    /// Where the current view's plot lies on screen (for its PNG export).
    view_rect: Option<egui::Rect>,
    pending_export: PendingExport,
}

impl Default for ExplorerState {
    fn default() -> Self {
        ExplorerState {
            tab: Tab::Live,
            specs: StudySpecs::default(),
            loci_options: LociOptions::default(),
            animated_mode: None,
            job_cases: Default::default(),
            drag: Default::default(),
            view_rect: None,
            pending_export: Default::default(),
        }
    }
}

impl ExplorerState {
    /// The explorer showing the tab named `view` (the live view when the name is unknown).
    pub fn opened_on(view: &str) -> ExplorerState {
        ExplorerState {
            tab: Tab::from_stem(view).unwrap_or(Tab::Live),
            ..Default::default()
        }
    }

    /// Where the current view's plot was drawn last frame (screen points).
    pub fn view_rect(&self) -> Option<egui::Rect> {
        self.view_rect
    }

    /// Where each patch of the placement editor was drawn last frame (screen points).
    pub fn patch_rects(&self) -> &[egui::Rect] {
        &self.drag.screen_rects
    }

    /// The study a tab runs, with its current settings.
    pub fn study(&self, tab: Tab) -> Option<Study> {
        tab.study_kind().map(|kind| self.specs.study(kind))
    }
}

/// The tab strip above the central area.
pub fn tab_bar(ui: &mut egui::Ui, app: &mut PanelApp) {
    ui.horizontal(|ui| {
        for tab in Tab::ALL {
            let running = tab
                .slot()
                .and_then(|s| app.live.jobs.get(s))
                .is_some_and(|j| j.running);
            let text = if running {
                format!("{} ...", tab.label())
            } else {
                tab.label().to_string()
            };
            if ui.selectable_label(app.explorer.tab == tab, text).clicked() {
                app.explorer.tab = tab;
            }
        }
    });
    ui.separator();
}

impl PanelApp {
    /// The case a study runs on: the model of the live view with the controls' settings.
    pub(crate) fn study_case(&self) -> Case {
        let mut case = self.case_for_saving();
        case.control.controller = ControllerKind::None;
        case
    }

    /// Shows a study computed elsewhere (`study run`, `study merge`) in its tab, on its case:
    /// the case and its control settings become the app's, so that the result is current.
    pub fn show_study_file(&mut self, file: panel_flutter_core::study::StudyFile, name: &str) {
        use panel_flutter_core::study::{StudyJob, StudyOutcome};
        let (StudyJob::View { study }, StudyOutcome::View(result)) = (&file.spec.job, file.outcome)
        else {
            self.notice(
                format!(
                    "{name}: a {} study, which the explorer does not draw (it shows {})",
                    file.spec.view_name(),
                    StudyKind::ALL.map(StudyKind::name).join(", ")
                ),
                true,
            );
            return;
        };
        let Some(kind) = self.explorer.specs.set(study) else {
            self.notice(format!("{name}: a lambda_max readout, not a view"), true);
            return;
        };
        let tab = Tab::Study(kind);
        let mut case = file.spec.case.clone();
        case.control.controller = ControllerKind::None;
        let mut controls = self.settings.controller.clone();
        controls.r = case.control.r;
        controls.zeta = case.control.zeta;
        controls.v_max = case.v_max();
        controls.omega_n_scale = 1.0;
        self.apply_controller_settings(controls);
        self.explorer
            .job_cases
            .insert(Slot::Study(kind), study_key(case.clone()));
        self.pending_t0 = Some(case.thermal.t0);
        self.settings.case = case;
        self.live.jobs.insert_finished(study.clone(), result, name);
        self.explorer.tab = tab;
        self.notice(
            format!(
                "opened {name} ({} study {})",
                file.spec.view_name(),
                file.spec_hash
            ),
            false,
        );
        self.rebuild();
    }

    /// Starts a tab's study on the current case.
    pub fn start_study(&mut self, tab: Tab) {
        let (Some(study), Some(slot)) = (self.explorer.study(tab), tab.slot()) else {
            return;
        };
        let case = self.study_case();
        // The live model is reused when the case is the one it was built from.
        let built = self
            .model
            .as_ref()
            .filter(|m| m.built.is_model_of(&case))
            .map(|m| m.built.clone());
        self.explorer
            .job_cases
            .insert(slot, study_key(case.clone()));
        self.live.jobs.start(study, &case, built);
    }

    /// Sets the live simulation to a picked point of a diagram.
    pub(crate) fn apply_pick(&mut self, pick: Pick) {
        let set_lambda = |app: &mut PanelApp, lambda: f64| {
            let lambda = lambda.clamp(0.0, *super::LAMBDA_RANGE.end());
            app.settings.case.aero.lambda = lambda;
            app.send(super::worker::Command::SetLambda(lambda));
        };
        match pick {
            Pick::Lambda(l) => {
                set_lambda(self, l);
                self.notice(format!("live lambda set to {l:.0}"), false);
            }
            Pick::VmaxLambda { v_max, lambda } => {
                let mut c = self.settings.controller.clone();
                c.v_max = v_max.round().max(1.0);
                self.apply_controller_settings(c);
                set_lambda(self, lambda);
                self.notice(
                    format!("live V_max set to {v_max:.0} V and lambda to {lambda:.0}"),
                    false,
                );
            }
            Pick::Cell { v_max, t0_ratio } => {
                let mut c = self.settings.controller.clone();
                c.v_max = v_max;
                self.apply_controller_settings(c);
                self.settings.t0_ratio = t0_ratio;
                self.send_t0();
                self.notice(
                    format!("live V_max set to {v_max:.0} V and T0 to {t0_ratio:.2} T0_cr"),
                    false,
                );
            }
        }
    }

    /// The modal state the 3-D view shows: the animated mode on the Modes tab, else the live one.
    pub(crate) fn displayed_eta(&self, time_s: f64) -> Vec<f64> {
        let live = self.latest().map(|s| s.eta.clone()).unwrap_or_default();
        match (
            self.explorer.tab,
            self.explorer.animated_mode,
            self.sampler(),
        ) {
            (Tab::Modes, Some(k), Some(sampler)) => {
                let n = self.model().map_or(live.len(), |m| m.built.modal.n);
                // One visible cycle per 1.5 s whatever the mode's frequency.
                let phase = (time_s / 1.5 * std::f64::consts::TAU).sin();
                sampler
                    .unit_mode(k, n)
                    .into_iter()
                    .map(|v| v * phase)
                    .collect()
            }
            _ => live,
        }
    }
}

/// What a study's result depends on: the case without the live lambda (every study sweeps
/// lambda or searches it).
fn study_key(mut case: Case) -> Case {
    case.aero.lambda = 0.0;
    case
}

/// The explorer's central area: the view on the left, the live panel on the right.
pub fn explorer_ui(ui: &mut egui::Ui, app: &mut PanelApp) {
    take_pending_export(app);
    let tab = app.explorer.tab;
    // A view's study starts by itself the first time the view opens (its slot stays filled).
    if let Some(slot) = tab.slot() {
        if app.model().is_some() && app.live.jobs.get(slot).is_none() {
            app.start_study(tab);
        }
    }
    let full = ui.available_rect_before_wrap();
    let live_w = (full.width() * 0.28).clamp(160.0, 380.0);
    let gap = 12.0;
    let view_rect = egui::Rect::from_min_max(
        full.min,
        egui::pos2(
            (full.right() - live_w - gap).max(full.left() + 100.0),
            full.bottom(),
        ),
    );
    let live_rect =
        egui::Rect::from_min_max(egui::pos2(view_rect.right() + gap, full.top()), full.max);
    // Two fixed columns, each clipped to its own rectangle: a wide plot cannot cover the
    // live panel.
    ui.scope_builder(egui::UiBuilder::new().max_rect(view_rect), |ui| {
        ui.set_clip_rect(view_rect);
        egui::ScrollArea::vertical()
            .id_salt("explorer_view")
            .show(ui, |ui| {
                ui.set_width(view_rect.width() - 14.0);
                view_ui(ui, app, tab, view_rect.height());
            });
    });
    ui.scope_builder(egui::UiBuilder::new().max_rect(live_rect), |ui| {
        ui.set_clip_rect(live_rect);
        ui.label(egui::RichText::new("Live").strong());
        let w = live_rect.width();
        let h = (w * 0.8).min(full.height() * 0.5);
        super::view3d::panel_view_ui(ui, app, egui::vec2(w, h));
        ui.spacing_mut().slider_width = (w - 150.0).max(60.0);
        app.lambda_slider(ui, "lambda");
        let r = app.recent();
        ui.label(format!(
            "|w/h| = {:.3}, peak V = {:.0} V",
            r.amplitude, r.peak_v
        ));
        ui.label(format!("saturated {:.0} %", 100.0 * r.saturated_fraction));
        ui.label(format!(
            "{}, V_max = {:.0} V, T0 = {:.2} T0_cr",
            views::controller_label(app.settings.controller.kind),
            app.settings.controller.v_max,
            app.settings.t0_ratio
        ));
    });
    ui.allocate_rect(full, egui::Sense::hover());
}

fn view_ui(ui: &mut egui::Ui, app: &mut PanelApp, tab: Tab, height: f32) {
    match tab {
        Tab::Modes => {
            modes_ui(ui, app);
            return;
        }
        Tab::Live => return,
        _ => {}
    }
    let Some(slot) = tab.slot() else { return };
    settings_ui(ui, app, tab);
    let job = app.live.jobs.get(slot).cloned();
    job_bar(ui, app, tab, slot, job.as_ref());
    if tab == Tab::Study(StudyKind::Placement) {
        placement::placement_ui(ui, app, job.as_ref());
        return;
    }
    let Some(result) = job.as_ref().and_then(|j| j.result.clone()) else {
        ui.label(match app.model() {
            None => "waiting for the model ...",
            Some(_) => "press Run to compute this view",
        });
        return;
    };
    let live = Some(app.settings.case.aero.lambda);
    let plot_h = (height - 150.0).max(150.0);
    let before = ui.cursor().min;
    let options = app.explorer.loci_options;
    let pick = views::result_view(ui, &result, &options, live, plot_h);
    let after = ui.min_rect().max;
    app.explorer.view_rect = Some(egui::Rect::from_min_max(before, after));
    if let Some(p) = pick {
        app.apply_pick(p);
    }
    if let StudyResult::Bifurcation(d) = &result {
        for kind in [
            ControllerKind::None,
            ControllerKind::Lqr,
            ControllerKind::Fl,
        ] {
            let both = d.coexisting(kind);
            if let (Some(first), Some(last)) = (both.first(), both.last()) {
                ui.label(format!(
                    "{}: up and down sweeps differ (two coexisting states) at {} lambdas in [{first:.0}, {last:.0}]",
                    views::controller_label(kind),
                    both.len()
                ));
            }
        }
    }
}

/// Run / cancel, progress, time, exports, and a stale-result warning.
fn job_bar(ui: &mut egui::Ui, app: &mut PanelApp, tab: Tab, slot: Slot, job: Option<&JobState>) {
    ui.horizontal(|ui| {
        let running = job.is_some_and(|j| j.running);
        if running {
            if ui.button("Cancel").clicked() {
                app.live.jobs.cancel(slot);
            }
        } else if ui
            .add_enabled(app.model().is_some(), egui::Button::new("Run"))
            .clicked()
        {
            app.start_study(tab);
        }
        if let Some(j) = job {
            let fraction = j.fraction().unwrap_or(0.0);
            let text = if j.total > 0 {
                format!("{} / {}", j.done, j.total)
            } else {
                format!("{}", j.done)
            };
            ui.add(
                egui::ProgressBar::new(if j.running { fraction } else { 1.0 })
                    .desired_width(160.0)
                    .text(text),
            );
            let seconds = j
                .seconds
                .unwrap_or_else(|| j.started.elapsed().as_secs_f64());
            ui.label(match (&j.error, j.running, &j.opened_from) {
                (_, false, Some(file)) => format!("opened from {file}"),
                (_, true, _) => format!("running {seconds:.0} s"),
                (Some(e), false, None) => format!("{e} after {seconds:.1} s"),
                (None, false, None) => format!("done in {seconds:.1} s"),
            });
            let current = study_key(app.study_case());
            if app.explorer.job_cases.get(&slot) != Some(&current) {
                ui.colored_label(
                    egui::Color32::from_rgb(190, 100, 0),
                    "settings changed since: Run again",
                );
            }
            if let Some(result) = &j.result {
                if ui.button("Export CSV").clicked() {
                    let name = format!("{}.csv", tab.stem());
                    app.export_file(&name, "text/csv", result.to_csv().as_bytes());
                }
                if ui.button("Export PNG").clicked() {
                    request_export(ui.ctx(), app, tab);
                }
            }
        }
    });
}

/// Each view's settings (the study's grid), applied at the next Run.
fn settings_ui(ui: &mut egui::Ui, app: &mut PanelApp, tab: Tab) {
    let Some(kind) = tab.study_kind() else { return };
    let e = &mut app.explorer;
    let mut context = study_ui::SettingsContext {
        case_ca: app.settings.case.aero.ca,
        loci_options: &mut e.loci_options,
    };
    study_ui::settings_ui(ui, &mut e.specs, kind, &mut context);
}

/// The mode table: frequency, half-waves, share of the recent response; a click animates it.
fn modes_ui(ui: &mut egui::Ui, app: &mut PanelApp) {
    let Some(info) = app.model().cloned() else {
        ui.label("waiting for the model ...");
        return;
    };
    let modal = &info.built.modal;
    ui.label(egui::RichText::new("Mode shapes of the modal basis").strong());
    ui.label(
        "Pick a mode to animate it in the 3-D view (one cycle per 1.5 s, peak |w/h| = 1). Share: each mode's part of the modal strain energy k_ii <eta_i^2> over the plotted history.",
    );
    let shares = mode_shares(app, modal);
    egui::Grid::new("mode_table").striped(true).show(ui, |ui| {
        for h in [
            "mode",
            "(m, n)",
            "f (Hz)",
            "omega/omega0",
            "share of response",
        ] {
            ui.label(egui::RichText::new(h).strong());
        }
        ui.end_row();
        for (i, m) in modal.modes.iter().enumerate() {
            let selected = app.explorer.animated_mode == Some(i);
            if ui
                .selectable_label(selected, format!("{}", i + 1))
                .clicked()
            {
                app.explorer.animated_mode = if selected { None } else { Some(i) };
            }
            ui.label(format!(
                "({}, {})",
                m.streamwise_half_waves, m.spanwise_half_waves
            ));
            ui.label(format!("{:.1}", m.frequency_hz));
            ui.label(format!("{:.2}", m.omega_over_omega0));
            let share = shares.get(i).copied().unwrap_or(0.0);
            ui.add(
                egui::ProgressBar::new(share as f32)
                    .desired_width(140.0)
                    .text(format!("{:.1} %", 100.0 * share)),
            );
            ui.end_row();
        }
    });
    if app.explorer.animated_mode.is_some() {
        ui.ctx().request_repaint();
        if ui.button("Back to the live response").clicked() {
            app.explorer.animated_mode = None;
        }
    }
}

/// k_ii <eta_i^2> over the plotted history, normalised to sum 1 (the modes that are plotted).
pub fn mode_shares(app: &PanelApp, modal: &panel_flutter_core::modal::ModalModel) -> Vec<f64> {
    let n = modal.n.min(super::worker::MAX_PLOTTED_MODES);
    let mut sums = vec![0.0; n];
    for p in app.history() {
        for (i, s) in sums.iter_mut().enumerate() {
            *s += modal.omega2[i] * p.eta[i] * p.eta[i];
        }
    }
    let total: f64 = sums.iter().sum();
    if total > 0.0 {
        sums.iter().map(|s| s / total).collect()
    } else {
        vec![0.0; n]
    }
}

fn request_export(ctx: &egui::Context, app: &mut PanelApp, tab: Tab) {
    let Some(rect) = app.explorer.view_rect else {
        return;
    };
    let slot = app.explorer.pending_export.clone();
    let ctx2 = ctx.clone();
    let ppp = ctx.pixels_per_point();
    let stem = tab.stem().to_string();
    ctx.request_screenshot(move |image| {
        let crop = image.region(&rect, Some(ppp));
        if let Ok(mut s) = slot.lock() {
            *s = Some((stem, crop));
        }
        ctx2.request_repaint();
    });
}

fn take_pending_export(app: &mut PanelApp) {
    let pending = app
        .explorer
        .pending_export
        .lock()
        .ok()
        .and_then(|mut p| p.take());
    if let Some((stem, image)) = pending {
        match super::files::encode_png(&image) {
            Ok(bytes) => app.export_file(&format!("{stem}.png"), "image/png", &bytes),
            Err(e) => app.notice(format!("cannot export the plot: {e}"), true),
        }
    }
}
