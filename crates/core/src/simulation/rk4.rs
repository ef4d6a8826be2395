//! The classical fourth-order Runge-Kutta step and its scratch.

use super::equations::{Equations, State};

#[derive(Debug, Clone)]
pub(super) struct Rk4 {
    stage: [Vec<f64>; 8],
}

impl Rk4 {
    pub fn new(n: usize) -> Rk4 {
        Rk4 {
            stage: std::array::from_fn(|_| vec![0.0; n]),
        }
    }

    /// For y'' = a(y, y'): the stage velocities k_v are the stages' own y' (k1v = y'), so
    /// they are written once, as the stages' inputs, and never copied. `rk4_fixed` forms the
    /// same step for the small bases; its test compares the two bit for bit.
    pub fn step(&mut self, eqs: &mut Equations, state: &mut State, h: f64) {
        let [k1a, k2a, k3a, k4a, k2v, k3v, k4v, xe] = &mut self.stage;
        let (eta, vel) = (&mut state.eta, &mut state.vel);
        // The next stage's input y + c h k, for the state's two halves.
        let advance = |xe: &mut [f64], xv: &mut [f64], c: f64, kv: &[f64], ka: &[f64]| {
            for (x, (y, k)) in xe.iter_mut().zip(eta.iter().zip(kv)) {
                *x = y + c * h * k;
            }
            for (x, (y, k)) in xv.iter_mut().zip(vel.iter().zip(ka)) {
                *x = y + c * h * k;
            }
        };
        eqs.rate(eta, vel, k1a);
        advance(xe, k2v, 0.5, vel, k1a);
        eqs.rate(xe, k2v, k2a);
        advance(xe, k3v, 0.5, k2v, k2a);
        eqs.rate(xe, k3v, k3a);
        advance(xe, k4v, 1.0, k3v, k3a);
        eqs.rate(xe, k4v, k4a);
        let sixth = h / 6.0;
        // eta first: its update reads k1v, the velocity before the step.
        for (y, (((a, b), c), d)) in eta
            .iter_mut()
            .zip(vel.iter().zip(&*k2v).zip(&*k3v).zip(&*k4v))
        {
            *y += sixth * (a + 2.0 * b + 2.0 * c + d);
        }
        for (y, (((a, b), c), d)) in vel
            .iter_mut()
            .zip(k1a.iter().zip(&*k2a).zip(&*k3a).zip(&*k4a))
        {
            *y += sixth * (a + 2.0 * b + 2.0 * c + d);
        }
    }
}
