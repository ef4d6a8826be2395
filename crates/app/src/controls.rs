//! The control panel: flow and temperature, the controller and its limits, playback, the
//! model (mesh, modes), files (case, screenshot, recording).

use eframe::egui;

use super::*;

impl PanelApp {
    /// The lambda slider; a change goes to the worker.
    pub(crate) fn lambda_slider(&mut self, ui: &mut egui::Ui, label: &str) {
        let mut lambda = self.settings.case.aero.lambda;
        if ui
            .add(egui::Slider::new(&mut lambda, LAMBDA_RANGE).text(label))
            .changed()
        {
            self.settings.case.aero.lambda = lambda;
            self.send(Command::SetLambda(lambda));
        }
    }

    /// Takes edited controller settings: a change goes to the worker.
    pub(crate) fn apply_controller_settings(&mut self, c: ControllerSettings) {
        if c != self.settings.controller {
            self.settings.controller = c.clone();
            self.send(Command::SetController(c));
        }
    }

    pub(crate) fn controls_ui(&mut self, ui: &mut egui::Ui, ctx: &egui::Context) {
        self.flow_ui(ui);
        ui.separator();
        self.controller_ui(ui);
        ui.separator();
        self.observer_ui(ui);
        ui.separator();
        self.playback_ui(ui);
        ui.separator();
        self.view_ui(ui);
        ui.separator();
        self.model_ui(ui);
        #[cfg(not(target_arch = "wasm32"))]
        self.files_ui(ui, ctx);
        self.web_files_ui(ui, ctx);
    }

    /// lambda and T0.
    fn flow_ui(&mut self, ui: &mut egui::Ui) {
        ui.heading("Flow and temperature");
        self.lambda_slider(ui, "lambda (dynamic pressure)");
        let mut ratio = self.settings.t0_ratio;
        if ui
            .add(egui::Slider::new(&mut ratio, 0.0..=0.95).text("T0 / T0_cr"))
            .changed()
        {
            self.settings.t0_ratio = ratio;
            self.send_t0();
        }
    }

    /// The controller, its weights and the voltage limit.
    fn controller_ui(&mut self, ui: &mut egui::Ui) {
        ui.heading("Controller");
        let mut c = self.settings.controller.clone();
        ui.horizontal(|ui| {
            ui.radio_value(&mut c.kind, ControllerKind::None, "None");
            ui.radio_value(&mut c.kind, ControllerKind::Lqr, "LQR");
            ui.radio_value(&mut c.kind, ControllerKind::Fl, "Feedback linearisation");
        });
        ui.add(
            egui::Slider::new(&mut c.r, 1e-4..=10.0)
                .logarithmic(true)
                .text("LQR weight R"),
        );
        ui.add(egui::Slider::new(&mut c.zeta, 0.05..=2.0).text("FL damping zeta"));
        ui.add(
            egui::Slider::new(&mut c.omega_n_scale, 0.25..=4.0)
                .logarithmic(true)
                .text("FL w_n / Omega"),
        );
        ui.add(
            egui::Slider::new(&mut c.v_max, 10.0..=1000.0)
                .logarithmic(true)
                .suffix(" V")
                .text("V_max"),
        );
        self.apply_controller_settings(c);
    }

    /// Playback rate, pause and the plotted window.
    fn playback_ui(&mut self, ui: &mut egui::Ui) {
        ui.heading("Playback");
        let mut rate = self.settings.playback;
        if ui
            .add(
                egui::Slider::new(&mut rate, 1e-4..=1.0)
                    .logarithmic(true)
                    .text("speed (sim s / wall s)"),
            )
            .changed()
        {
            self.settings.playback = rate;
            self.send(Command::SetPlayback(rate));
        }
        ui.horizontal(|ui| {
            let paused = self.latest.as_ref().is_some_and(|s| s.paused);
            if ui
                .button(if paused {
                    "Run (space)"
                } else {
                    "Pause (space)"
                })
                .clicked()
            {
                self.send(Command::Pause(!paused));
            }
            if ui.button("Reset (R)").clicked() {
                self.diverged = None;
                self.send(Command::Reset);
            }
            if ui.button("Kick (K)").clicked() {
                self.send(Command::Kick(0.1));
            }
        });
        ui.add(
            egui::Slider::new(&mut self.settings.window_tau, 0.2..=20.0)
                .logarithmic(true)
                .text("plot window (tau)"),
        );
    }

    /// How the 3-D view looks.
    fn view_ui(&mut self, ui: &mut egui::Ui) {
        ui.heading("View");
        ui.add(
            egui::Slider::new(&mut self.settings.view.exaggeration, 1.0..=100.0)
                .logarithmic(true)
                .text("deflection x"),
        );
        ui.add(
            egui::Slider::new(&mut self.settings.view.colour_range, 0.05..=5.0)
                .logarithmic(true)
                .text("colour range |w/h|"),
        );
        ui.checkbox(&mut self.settings.view.show_mesh, "mesh lines");
        ui.horizontal(|ui| {
            ui.checkbox(&mut self.settings.view.contours, "contours every");
            ui.add_enabled(
                self.settings.view.contours,
                egui::DragValue::new(&mut self.settings.view.contour_spacing)
                    .range(0.01..=2.0)
                    .speed(0.01)
                    .suffix(" w/h"),
            );
        });
        // The wgpu renderer's (egui's painter, the browser's, has no multisampling).
        if self.render_available {
            let label = if self.software_adapter {
                "anti-aliasing (4x multisampling; slow without a GPU)"
            } else {
                "anti-aliasing (4x multisampling)"
            };
            ui.checkbox(self.multisampling_setting_mut(), label);
        }
        if self.software_adapter
            && ui
                .checkbox(
                    &mut self.settings.view.plain_lines_in_software,
                    "plain lines (faster without a GPU, jagged)",
                )
                .changed()
        {
            let smooth = !self.settings.view.plain_lines_in_software;
            ui.ctx().tessellation_options_mut(|t| t.feathering = smooth);
        }
        ui.horizontal(|ui| {
            if ui
                .button("Reset camera")
                .on_hover_text("the default view, framed to fill the 3-D view")
                .clicked()
            {
                self.settings.camera = OrbitCamera::default();
                self.frame_camera = true;
            }
            if ui
                .button("Presentation (F11)")
                .on_hover_text("the 3-D view large with one plot, for a projector")
                .clicked()
            {
                self.set_presentation(true);
            }
        });
    }

    /// The mesh, the basis and the PZT patch: applied by rebuilding the model.
    fn model_ui(&mut self, ui: &mut egui::Ui) {
        ui.heading("Model");
        let case = &mut self.settings.case;
        ui.add(egui::Slider::new(&mut case.mesh.nx, 2..=48).text("elements along x"));
        ui.add(egui::Slider::new(&mut case.mesh.ny, 2..=24).text("elements along y"));
        ui.add(egui::Slider::new(&mut case.modes.count, 1..=24).text("modes"));
        ui.horizontal_wrapped(|ui| {
            ui.radio_value(
                &mut case.modes.selection,
                ModeSelection::Streamwise,
                "streamwise",
            );
            ui.radio_value(&mut case.modes.selection, ModeSelection::Lowest, "lowest");
            ui.radio_value(
                &mut case.modes.selection,
                ModeSelection::Coalescence,
                "coalescence",
            );
            ui.radio_value(
                &mut case.modes.selection,
                ModeSelection::FlutterRange,
                "flutter-range",
            )
            .on_hover_text("the modes with the largest share in the least-stable root anywhere from lambda_cr to 1500");
        });
        let plant_count = case.modes.count;
        let design = &mut case.control.design_basis;
        design.count = design.count.min(plant_count);
        ui.add(
            egui::Slider::new(&mut design.count, 0..=plant_count)
                .text("design modes (0: the plant's)"),
        )
        .on_hover_text(
            "control.design_basis: the controller and its observer are designed on this many modes; the plant keeps all of its own (spillover into the rest)",
        );
        ui.horizontal_wrapped(|ui| {
            ui.label("design basis");
            for selection in [
                DesignSelection::Plant,
                DesignSelection::Streamwise,
                DesignSelection::Lowest,
                DesignSelection::Coalescence,
                DesignSelection::FlutterRange,
            ] {
                ui.radio_value(&mut design.selection, selection, selection.name());
            }
        });
        ui.checkbox(&mut case.pzt.enabled, "PZT patch bonded");
        if ui
            .add_enabled(self.building.is_none(), egui::Button::new("Rebuild model"))
            .clicked()
        {
            self.rebuild();
        }
    }

    #[cfg(not(target_arch = "wasm32"))]
    pub(crate) fn files_ui(&mut self, ui: &mut egui::Ui, ctx: &egui::Context) {
        ui.separator();
        ui.heading("Files");
        ui.horizontal(|ui| {
            let label = ui.label("case file");
            ui.text_edit_singleline(&mut self.settings.case_path)
                .labelled_by(label.id);
        });
        ui.horizontal(|ui| {
            if ui.button("Open case").clicked() {
                self.open_case();
            }
            if ui.button("Save case").clicked() {
                self.save_case();
            }
        });
        ui.horizontal(|ui| {
            let label = ui.label("study file");
            ui.text_edit_singleline(&mut self.settings.study_path)
                .labelled_by(label.id);
        });
        if ui
            .button("Open study")
            .on_hover_text("a study computed by `panel-flutter study run` or `study merge`")
            .clicked()
        {
            self.open_study();
        }
        ui.horizontal(|ui| {
            if ui.button("Screenshot (F12)").clicked() {
                self.take_screenshot(ctx);
            }
            #[cfg(not(target_arch = "wasm32"))]
            {
                let label = if self.recording.is_some() {
                    "Stop recording"
                } else {
                    "Record Rerun"
                };
                if ui.button(label).clicked() {
                    if self.recording.is_some() {
                        self.send(Command::StopRecording);
                    } else if std::fs::create_dir_all(RECORDING_DIR).is_ok() {
                        let stamp = std::time::SystemTime::now()
                            .duration_since(std::time::UNIX_EPOCH)
                            .map(|d| d.as_millis())
                            .unwrap_or(0);
                        self.send(Command::StartRecording(
                            PathBuf::from(RECORDING_DIR).join(format!("panel-flutter-{stamp}.rrd")),
                            crate::recording::rerun_recording(),
                        ));
                    } else {
                        self.notice(format!("cannot create {RECORDING_DIR}/"), true);
                    }
                }
            }
        });
        ui.label(
            egui::RichText::new(format!(
                "screenshots go to {SCREENSHOT_DIR}/, recordings to {RECORDING_DIR}/ (Rerun {})",
                panel_flutter_record::RERUN_VERSION
            ))
            .small(),
        );
    }

    pub(crate) fn rebuild(&mut self) {
        let mut case = self.settings.case.clone();
        case.control.controller = ControllerKind::None;
        if let Err(e) = case.validate() {
            self.notice(e.to_string(), true);
            return;
        }
        self.send(Command::Rebuild(Box::new(case)));
    }

    #[cfg(not(target_arch = "wasm32"))]
    pub(crate) fn open_case(&mut self) {
        let path = self.settings.case_path.clone();
        match std::fs::read_to_string(&path)
            .map_err(|e| e.to_string())
            .and_then(|t| panel_flutter_core::case::Case::from_toml(&t).map_err(|e| e.to_string()))
        {
            Ok(case) => {
                self.settings.case = case;
                self.notice(format!("opened {path}"), false);
                self.rebuild();
            }
            Err(e) => self.notice(format!("cannot open {path}: {e}"), true),
        }
    }

    #[cfg(not(target_arch = "wasm32"))]
    pub(crate) fn open_study(&mut self) {
        let path = self.settings.study_path.clone();
        match std::fs::read_to_string(&path)
            .map_err(|e| e.to_string())
            .and_then(|t| {
                serde_json::from_str::<panel_flutter_core::study::StudyFile>(&t)
                    .map_err(|e| format!("not a merged study file ({e})"))
            }) {
            Ok(file) => self.show_study_file(file, &path),
            Err(e) => self.notice(format!("cannot open {path}: {e}"), true),
        }
    }

    #[cfg(not(target_arch = "wasm32"))]
    pub(crate) fn save_case(&mut self) {
        let path = PathBuf::from(&self.settings.case_path);
        let case = self.case_for_saving();
        let result = case.to_toml().map_err(|e| e.to_string()).and_then(|text| {
            panel_flutter_core::atomic_file::write_atomically(&path, text.as_bytes())
                .map_err(|e| e.to_string())
        });
        match result {
            Ok(()) => self.notice(format!("saved {}", path.display()), false),
            Err(e) => self.notice(format!("cannot save {}: {e}", path.display()), true),
        }
    }
}
