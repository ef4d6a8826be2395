//! What the controller knows: the sensors the observer reads, the observer, and how far the
//! model the controller and observer are designed on is from the true one. These are case
//! settings: "Apply" rebuilds the model and restarts the run with them.

use eframe::egui;

use super::PanelApp;
use panel_flutter_core::case::{ObserverKind, Sensor};

/// The sensor and controller rate an observer starts with when the case runs continuous
/// control (an observer reads its sensors at a rate).
pub const DEFAULT_OBSERVER_RATE_HZ: f64 = 10_000.0;

impl PanelApp {
    pub(crate) fn observer_ui(&mut self, ui: &mut egui::Ui) {
        ui.heading("Sensors and observer");
        let applied = self.model().map(|m| {
            let c = &m.built.model.case;
            (
                c.sensors.clone(),
                c.control.observer,
                c.control.process_noise,
                c.control.sample_rate_hz,
                c.control.design_error,
            )
        });
        let case = &mut self.settings.case;
        let control = &mut case.control;
        ui.horizontal(|ui| {
            ui.label("state from");
            ui.radio_value(&mut control.observer, ObserverKind::None, "exact state");
            ui.radio_value(&mut control.observer, ObserverKind::Kalman, "Kalman");
            ui.radio_value(&mut control.observer, ObserverKind::Ekf, "EKF");
        });
        if control.observer != ObserverKind::None && control.sample_rate_hz <= 0.0 {
            control.sample_rate_hz = DEFAULT_OBSERVER_RATE_HZ;
        }
        ui.horizontal(|ui| {
            let label = ui.label("sample rate");
            ui.add(
                egui::DragValue::new(&mut control.sample_rate_hz)
                    .range(0.0..=1.0e6)
                    .speed(100.0)
                    .suffix(" Hz"),
            )
            .labelled_by(label.id)
            .on_hover_text("controller and sensors; 0: continuous control (exact state only)");
        });
        ui.add(
            egui::Slider::new(&mut control.process_noise, 1e-6..=1e2)
                .logarithmic(true)
                .text("process noise"),
        )
        .on_hover_text(
            "the modal acceleration noise the observer assumes: larger trusts the sensors more",
        );
        let patch = case.pzt.patches.first().map(|p| [p.x0, p.x1, p.y0, p.y1]);
        let mut remove = None;
        for (i, sensor) in case.sensors.iter_mut().enumerate() {
            ui.horizontal(|ui| {
                ui.label(format!("s{}", i + 1));
                match sensor {
                    Sensor::Displacement {
                        x_over_a,
                        y_over_b,
                        noise,
                    } => {
                        ui.label("w/h at x/a");
                        ui.add(egui::DragValue::new(x_over_a).range(0.0..=1.0).speed(0.01));
                        ui.label("y/b");
                        ui.add(egui::DragValue::new(y_over_b).range(0.0..=1.0).speed(0.01));
                        ui.label("noise");
                        ui.add(egui::DragValue::new(noise).range(0.0..=1.0).speed(1e-4));
                    }
                    Sensor::Strain {
                        x0,
                        x1,
                        y0,
                        y1,
                        noise,
                    } => {
                        ui.label(format!(
                            "strain over [{x0:.3}, {x1:.3}] x [{y0:.3}, {y1:.3}] m, noise"
                        ));
                        ui.add(egui::DragValue::new(noise).range(0.0..=1e-3).speed(1e-7));
                    }
                }
                if ui.small_button("remove").clicked() {
                    remove = Some(i);
                }
            });
        }
        if let Some(i) = remove {
            case.sensors.remove(i);
        }
        ui.horizontal(|ui| {
            if ui.button("+ displacement sensor").clicked() {
                case.sensors.push(Sensor::Displacement {
                    x_over_a: 0.3,
                    y_over_b: 0.5,
                    noise: 0.0,
                });
            }
            if let Some([x0, x1, y0, y1]) = patch {
                if ui.button("+ strain sensor on the patch").clicked() {
                    case.sensors.push(Sensor::Strain {
                        x0,
                        x1,
                        y0,
                        y1,
                        noise: 0.0,
                    });
                }
            }
        });
        ui.label(
            egui::RichText::new("Design error (the controller's model / the true one)").strong(),
        );
        let e = &mut case.control.design_error;
        for (value, label) in [
            (&mut e.lambda, "lambda x"),
            (&mut e.t0, "T0 x"),
            (&mut e.stiffness, "bending stiffness x"),
            (&mut e.actuator_gain, "actuator gain x"),
        ] {
            ui.add(egui::Slider::new(value, 0.5..=1.5).text(label));
        }
        let current = (
            case.sensors.clone(),
            case.control.observer,
            case.control.process_noise,
            case.control.sample_rate_hz,
            case.control.design_error,
        );
        let pending = applied.is_some_and(|a| a != current);
        ui.horizontal(|ui| {
            if ui
                .add_enabled(
                    self.building.is_none(),
                    egui::Button::new("Apply (restarts the run)"),
                )
                .clicked()
            {
                self.rebuild();
            }
            if pending {
                ui.label(egui::RichText::new("not applied yet").italics());
            }
        });
    }
}
