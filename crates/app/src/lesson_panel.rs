//! A lesson on the screen: the step's title and text under the view, Previous and Next, and the
//! keys a presenter's clicker sends (the arrow keys, Page Up and Page Down). Each step is a
//! share link (`panel_flutter_live::lesson`), applied as if the link had been opened.

use eframe::egui;

use panel_flutter_live::lesson::{Lesson, LessonRun};

use super::*;

impl PanelApp {
    /// Opens `lesson` at step `number` (1-based) and applies that step's state.
    pub fn open_lesson(&mut self, lesson: Lesson, number: usize) -> Result<(), String> {
        lesson.step(number)?;
        self.lesson = Some(LessonRun {
            lesson,
            index: number - 1,
        });
        self.apply_lesson_step();
        Ok(())
    }

    /// The lesson being shown, if any.
    pub fn lesson(&self) -> Option<&LessonRun> {
        self.lesson.as_ref()
    }

    /// The page title while a lesson runs: `panel-flutter - lesson K - <step title>`.
    pub fn lesson_title(&self) -> Option<String> {
        self.lesson.as_ref().map(LessonRun::title)
    }

    /// Moves the lesson by `delta` steps (within its ends) and applies the new step.
    pub fn step_lesson(&mut self, delta: isize) {
        if self.lesson.as_mut().is_some_and(|run| run.advance(delta)) {
            self.apply_lesson_step();
        }
    }

    fn apply_lesson_step(&mut self) {
        let Some(run) = &self.lesson else { return };
        // Every step from the same base, so that a step shows the same state however it was
        // reached: the defaults, with the user's own playback, view style and files.
        let base = AppSettings {
            playback: self.settings.playback,
            view: self.settings.view,
            window_tau: self.settings.window_tau,
            case_path: self.settings.case_path.clone(),
            study_path: self.settings.study_path.clone(),
            ..AppSettings::default()
        };
        let (settings, notices) = run.settings(&base);
        let plot = run.step().plot;
        for n in notices {
            self.notice(n, true);
        }
        self.apply_settings(settings);
        if let (Some(presented), Some(plot)) = (self.presentation.as_mut(), plot) {
            presented.plot = plot;
        }
    }

    /// Takes a whole new state (a lesson step, a link): the model is rebuilt only when the
    /// case differs beyond lambda and T0; lambda, T0, the controller, the camera and the tab
    /// go to the running simulation as the controls would send them.
    pub fn apply_settings(&mut self, new: AppSettings) {
        let model_of = |case: &panel_flutter_core::case::Case| {
            let mut c = case.clone();
            c.aero.lambda = 0.0;
            c.thermal.t0 = 0.0;
            c
        };
        self.settings.camera = new.camera;
        self.settings.tab = new.tab.clone();
        self.explorer.tab = explorer::Tab::from_stem(&new.tab).unwrap_or(explorer::Tab::Live);
        self.apply_controller_settings(new.controller.clone());
        // The Model controls edit the case before they rebuild, so the running model is asked
        // too: another case, or a model built from something else, is rebuilt.
        let mut as_running = new.case.clone();
        as_running.thermal.t0 = self.settings.case.thermal.t0;
        let stale = self
            .model()
            .is_some_and(|m| !m.built.is_model_of(&as_running));
        if stale || model_of(&new.case) != model_of(&self.settings.case) {
            self.settings.case = new.case;
            self.settings.t0_ratio = new.t0_ratio;
            // T0 follows once the new model reports its T0_cr.
            self.rebuild();
            return;
        }
        if new.case.aero.lambda != self.settings.case.aero.lambda {
            self.settings.case.aero.lambda = new.case.aero.lambda;
            self.send(Command::SetLambda(new.case.aero.lambda));
        }
        if new.t0_ratio != self.settings.t0_ratio {
            self.settings.t0_ratio = new.t0_ratio;
            self.send_t0();
        }
    }

    /// Next: the right or down arrow, Page Down; previous: left, up, Page Up.
    pub(crate) fn lesson_keys(&mut self, ctx: &egui::Context) {
        if self.lesson.is_none() {
            return;
        }
        let (next, previous) = ctx.input(|i| {
            (
                i.key_pressed(egui::Key::ArrowRight)
                    || i.key_pressed(egui::Key::ArrowDown)
                    || i.key_pressed(egui::Key::PageDown),
                i.key_pressed(egui::Key::ArrowLeft)
                    || i.key_pressed(egui::Key::ArrowUp)
                    || i.key_pressed(egui::Key::PageUp),
            )
        });
        if next {
            self.step_lesson(1);
        } else if previous {
            self.step_lesson(-1);
        }
    }

    /// The step's title and text, with Previous, Next and Close.
    pub(crate) fn lesson_ui(&mut self, ui: &mut egui::Ui) {
        let Some(run) = &self.lesson else { return };
        let (index, count) = (run.index, run.lesson.steps.len());
        let step = run.step().clone();
        let title = run.title();
        let mut delta = 0;
        let mut close = false;
        ui.horizontal(|ui| {
            ui.strong(format!("Lesson {}/{count}: {}", index + 1, step.title));
            if ui
                .add_enabled(index > 0, egui::Button::new("< Previous"))
                .clicked()
            {
                delta = -1;
            }
            if ui
                .add_enabled(index + 1 < count, egui::Button::new("Next >"))
                .clicked()
            {
                delta = 1;
            }
            if ui.button("Close lesson").clicked() {
                close = true;
            }
            ui.weak("(arrow keys or Page Up/Down)");
        });
        ui.label(egui::RichText::new(&step.text).size(17.0));
        if self.window_title.as_deref() != Some(title.as_str()) {
            ui.ctx()
                .send_viewport_cmd(egui::ViewportCommand::Title(title.clone()));
            self.window_title = Some(title);
        }
        if close {
            self.lesson = None;
            self.window_title = None;
            ui.ctx()
                .send_viewport_cmd(egui::ViewportCommand::Title("panel-flutter".into()));
        } else if delta != 0 {
            self.step_lesson(delta);
        }
    }
}
