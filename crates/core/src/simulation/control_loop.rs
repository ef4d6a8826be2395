//! The control loop: the installed controller, whether it acts, how it reaches the actuator
//! (continuously or sampled and held), the model its law is evaluated on, and the saturated
//! voltages of every channel.

use crate::case::DesignError;
use crate::control::Controller;
use crate::modal::ModalModel;

use super::ControlTiming;

#[derive(Clone)]
pub(super) struct ControlLoop {
    pub controller: Option<Box<dyn Controller>>,
    /// Switched on (it acts only when installed too).
    pub on: bool,
    pub timing: ControlTiming,
    pub next_sample_tau: f64,
    pub v_max: f64,
    /// What each channel received at the current state (after saturation), V.
    pub voltages: Vec<f64>,
    /// Held voltages of a sampled controller.
    pub held: Vec<f64>,
    /// Voltages at the point the integrator is evaluating.
    pub acting: Vec<f64>,
    /// The model the controller is designed on and evaluates its law with, when it differs
    /// from the true one (`control.design_error`), and the factors on lambda and T0.
    pub design_modal: Option<Box<ModalModel>>,
    pub design_error: DesignError,
}

impl ControlLoop {
    pub fn controller_on(&self) -> bool {
        self.on && self.controller.is_some()
    }

    /// Fills `acting` with what the actuator receives at (eta, eta'): zero while off, the
    /// saturated continuous law, or the held sample.
    pub fn evaluate_acting(&mut self, plant_modal: &ModalModel, eta: &[f64], vel: &[f64]) {
        if !self.on {
            self.acting.iter_mut().for_each(|v| *v = 0.0);
            return;
        }
        let Some(c) = self.controller.as_mut() else {
            self.acting.iter_mut().for_each(|v| *v = 0.0);
            return;
        };
        match self.timing {
            ControlTiming::Continuous => {
                let law_model = law_model(&self.design_modal, plant_modal);
                c.voltages(law_model, eta, vel, &mut self.acting);
                saturate(&mut self.acting, self.v_max);
            }
            ControlTiming::Sampled { .. } => self.acting.copy_from_slice(&self.held),
        }
    }
}

/// Clamps every channel to [-v_max, v_max]; a non-finite command gives 0 V.
pub(super) fn saturate(voltages: &mut [f64], v_max: f64) {
    for v in voltages {
        *v = if v.is_finite() {
            v.clamp(-v_max, v_max)
        } else {
            0.0
        };
    }
}

/// The model the controller designs on and evaluates its law with: the perturbed one of
/// `control.design_error`, or the true one (a free function, so the controller field can be
/// borrowed mutably beside it).
pub(super) fn law_model<'a>(
    design: &'a Option<Box<ModalModel>>,
    modal: &'a ModalModel,
) -> &'a ModalModel {
    design.as_deref().unwrap_or(modal)
}
