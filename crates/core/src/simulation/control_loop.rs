//! The control loop: the installed controller, whether it acts, how it reaches the actuator
//! (continuously or sampled and held), the model its law is evaluated on (and the basis of
//! that model, when it is not the plant's), and the saturated voltages of every channel.

use nalgebra::DMatrix;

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
    /// from the true one (`control.design_error`, `control.design_basis`), and the factors on
    /// lambda and T0.
    pub design: Option<Box<LawModel>>,
    pub design_error: DesignError,
}

/// The controller's own model: perturbed by `control.design_error`, and in its own basis when
/// `control.design_basis` is not the plant's.
#[derive(Debug, Clone)]
pub(crate) struct LawModel {
    pub modal: ModalModel,
    /// n_design x n_plant from the plant's coordinates to the model's; None: the plant's.
    pub projection: Option<DMatrix<f64>>,
    /// The projected state the law is evaluated at.
    eta: Vec<f64>,
    vel: Vec<f64>,
}

impl LawModel {
    pub fn new(modal: ModalModel, projection: Option<DMatrix<f64>>) -> LawModel {
        let n = modal.n;
        LawModel {
            modal,
            projection,
            eta: vec![0.0; n],
            vel: vec![0.0; n],
        }
    }
}

impl ControlLoop {
    pub fn controller_on(&self) -> bool {
        self.on && self.controller.is_some()
    }

    /// Fills `acting` with what the actuator receives at (eta, eta'): zero while off, the
    /// saturated continuous law, or the held sample.
    pub fn evaluate_acting(&mut self, plant_modal: &ModalModel, eta: &[f64], vel: &[f64]) {
        self.evaluate_acting_with_force(plant_modal, eta, vel, None);
    }

    /// `evaluate_acting`, with the plant's nonlinear force at `eta` when the caller has it
    /// (a law on the plant's own model may take it instead of evaluating it again).
    #[inline]
    pub fn evaluate_acting_with_force(
        &mut self,
        plant_modal: &ModalModel,
        eta: &[f64],
        vel: &[f64],
        plant_force: Option<&[f64]>,
    ) {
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
                law_voltages(
                    c.as_mut(),
                    &mut self.design,
                    (plant_modal, plant_force),
                    eta,
                    vel,
                    &mut self.acting,
                );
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

/// The model the controller designs on and evaluates its law with: its own (perturbed, or in
/// its own basis), or the true one (a free function, so the controller field can be borrowed
/// mutably beside it).
pub(super) fn law_model<'a>(
    design: &'a Option<Box<LawModel>>,
    modal: &'a ModalModel,
) -> &'a ModalModel {
    design.as_deref().map_or(modal, |d| &d.modal)
}

/// The controller's command at the plant state (eta, eta'), unsaturated, into `out`: the law
/// evaluated on its own model at the plant state projected on that model's basis. The plant's
/// nonlinear force at eta, where given, serves a law that runs on the plant's own model.
pub(super) fn law_voltages(
    controller: &mut dyn Controller,
    design: &mut Option<Box<LawModel>>,
    (plant_modal, plant_force): (&ModalModel, Option<&[f64]>),
    eta: &[f64],
    vel: &[f64],
    out: &mut [f64],
) {
    match design.as_deref_mut() {
        Some(LawModel {
            modal,
            projection: Some(p),
            eta: design_eta,
            vel: design_vel,
        }) => {
            crate::design_model::project(p, eta, design_eta);
            crate::design_model::project(p, vel, design_vel);
            controller.voltages(modal, design_eta, design_vel, out);
        }
        Some(LawModel { modal, .. }) => controller.voltages(modal, eta, vel, out),
        None => match plant_force {
            Some(f) => controller.voltages_with_force(plant_modal, eta, vel, f, out),
            None => controller.voltages(plant_modal, eta, vel, out),
        },
    }
}
