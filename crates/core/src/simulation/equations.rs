//! The equations of motion the integrators advance: the plant closed by the control loop.

use super::control_loop::ControlLoop;
use super::plant::Plant;

#[derive(Clone)]
pub(super) struct Equations {
    pub plant: Plant,
    pub control: ControlLoop,
}

impl Equations {
    /// The control loop's voltages at (eta, eta') into `control.acting`.
    pub fn evaluate_acting(&mut self, eta: &[f64], vel: &[f64]) {
        self.control.evaluate_acting(&self.plant.modal, eta, vel);
    }

    /// eta'' at (eta, eta') with the voltages acting there.
    pub fn rate(&mut self, eta: &[f64], vel: &[f64], out: &mut [f64]) {
        self.evaluate_acting(eta, vel);
        self.plant.rate(&self.control.acting, eta, vel, out);
    }

    /// The right-hand side of the first-order system y = [eta, eta'] into `out`.
    pub fn first_order_rate(&mut self, y: &[f64], out: &mut [f64]) {
        let n = self.plant.modal.n;
        let (eta, vel) = y.split_at(n);
        let (d_eta, d_vel) = out.split_at_mut(n);
        d_eta.copy_from_slice(vel);
        self.rate(eta, vel, d_vel);
    }
}

/// Where the run is: the modal state, its time (tau) and the steps taken.
#[derive(Debug, Clone)]
pub(super) struct State {
    pub eta: Vec<f64>,
    pub vel: Vec<f64>,
    pub acc: Vec<f64>,
    pub tau: f64,
    pub steps: u64,
}
