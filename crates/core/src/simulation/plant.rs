//! The plant: the reduced model at the current lambda and T0, its linear operators laid out
//! for the time loop, and the nonlinear force with its scratch.

use crate::modal::{CubicWork, ModalModel};

use super::flatten;

/// The simulated structure and flow (the true model, whatever the controller was designed on).
#[derive(Debug, Clone)]
pub(super) struct Plant {
    pub modal: ModalModel,
    pub lambda: f64,
    pub t0: f64,
    // Linear operators at the current lambda and T0, row-major.
    pub k: Vec<f64>,
    pub c: Vec<f64>,
    /// K and C transposed (column-major), for the right-hand side.
    pub k_t: Vec<f64>,
    pub c_t: Vec<f64>,
    pub load: Vec<f64>,
    /// Per-volt geometric stiffness of each channel's in-plane actuation, row-major (one-face
    /// PZT; empty otherwise).
    pub kgv: Vec<Vec<f64>>,
    // Scratch of the nonlinear force and its tangent.
    pub work: CubicWork,
    pub f: Vec<f64>,
    pub tangent: Vec<f64>,
    /// Evaluations of the nonlinear force (the cost of a right-hand side), since the start.
    pub force_evaluations: u64,
}

impl Plant {
    pub fn new(modal: ModalModel, lambda: f64, t0: f64) -> Plant {
        let n = modal.n;
        let mut plant = Plant {
            lambda,
            t0,
            k: Vec::new(),
            c: Vec::new(),
            k_t: Vec::new(),
            c_t: Vec::new(),
            load: Vec::new(),
            kgv: modal.kgv.iter().map(flatten).collect(),
            work: modal.cubic.work(),
            f: vec![0.0; n],
            tangent: vec![0.0; n * n],
            force_evaluations: 0,
            modal,
        };
        plant.update_operators();
        plant
    }

    /// K, C and the thermal load at the current lambda and T0.
    pub fn update_operators(&mut self) {
        let (k, c) = (
            self.modal.stiffness(self.lambda, self.t0),
            self.modal.damping(self.lambda),
        );
        self.k = flatten(&k);
        self.c = flatten(&c);
        self.k_t = flatten(&k.transpose());
        self.c_t = flatten(&c.transpose());
        self.load = self.modal.thermal.iter().map(|v| v * self.t0).collect();
    }

    /// sum_c V_c (kgv_c eta)_i: the stiffness of one-face actuators' in-plane push.
    pub fn actuation_stiffness(&self, acting: &[f64], i: usize, eta: &[f64]) -> f64 {
        let n = eta.len();
        self.kgv
            .iter()
            .zip(acting)
            .filter(|(_, v)| **v != 0.0)
            .map(|(k, v)| v * (0..n).map(|j| k[i * n + j] * eta[j]).sum::<f64>())
            .sum()
    }

    /// eta'' = -C eta' - (K + sum_c V_c K_GV,c) eta - f(eta) + load + B V, with the
    /// voltages `acting` at (eta, eta').
    pub fn rate(&mut self, acting: &[f64], eta: &[f64], vel: &[f64], out: &mut [f64]) {
        let n = self.modal.n;
        self.modal.cubic.force(eta, &mut self.f, &mut self.work);
        self.force_evaluations += 1;
        let (eta, vel) = (&eta[..n], &vel[..n]);
        let out = &mut out[..n];
        for ((o, l), f) in out.iter_mut().zip(&self.load).zip(&self.f) {
            *o = l - f;
        }
        // By columns of K and C (stored transposed): independent lanes, so it vectorises.
        for j in 0..n {
            let (kj, cj) = (&self.k_t[j * n..(j + 1) * n], &self.c_t[j * n..(j + 1) * n]);
            let (e, v) = (eta[j], vel[j]);
            for ((o, k), c) in out.iter_mut().zip(kj).zip(cj) {
                *o -= k * e + c * v;
            }
        }
        if acting.iter().any(|v| *v != 0.0) {
            for i in 0..n {
                let mut s = -self.actuation_stiffness(acting, i, eta);
                for (ch, v) in acting.iter().enumerate() {
                    s += self.modal.input[(i, ch)] * v;
                }
                out[i] += s;
            }
        }
    }

    /// w/h at the observation point of modal values (eta or its rate).
    pub fn observed(&self, modal_values: &[f64]) -> f64 {
        self.modal
            .observation
            .iter()
            .zip(modal_values)
            .map(|(o, e)| o * e)
            .sum()
    }
}
