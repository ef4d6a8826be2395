//! The classical fourth-order Runge-Kutta step and its scratch.

use super::equations::{Equations, State};

#[derive(Debug, Clone)]
pub(super) struct Rk4 {
    stage: [Vec<f64>; 9],
}

impl Rk4 {
    pub fn new(n: usize) -> Rk4 {
        Rk4 {
            stage: std::array::from_fn(|_| vec![0.0; n]),
        }
    }

    pub fn step(&mut self, eqs: &mut Equations, state: &mut State, h: f64) {
        let n = eqs.plant.modal.n;
        let [k1v, k1a, k2v, k2a, k3v, k3a, k4a, xe, xv] = &mut self.stage;
        let (eta, vel) = (&mut state.eta, &mut state.vel);
        k1v.copy_from_slice(vel);
        eqs.rate(eta, vel, k1a);
        for i in 0..n {
            xe[i] = eta[i] + 0.5 * h * k1v[i];
            xv[i] = vel[i] + 0.5 * h * k1a[i];
        }
        k2v.copy_from_slice(xv);
        eqs.rate(xe, xv, k2a);
        for i in 0..n {
            xe[i] = eta[i] + 0.5 * h * k2v[i];
            xv[i] = vel[i] + 0.5 * h * k2a[i];
        }
        k3v.copy_from_slice(xv);
        eqs.rate(xe, xv, k3a);
        for i in 0..n {
            xe[i] = eta[i] + h * k3v[i];
            xv[i] = vel[i] + h * k3a[i];
        }
        // k4v = xv
        eqs.rate(xe, xv, k4a);
        for i in 0..n {
            eta[i] += h / 6.0 * (k1v[i] + 2.0 * k2v[i] + 2.0 * k3v[i] + xv[i]);
            vel[i] += h / 6.0 * (k1a[i] + 2.0 * k2a[i] + 2.0 * k3a[i] + k4a[i]);
        }
    }
}
