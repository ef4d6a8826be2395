//! Newmark-beta with average acceleration (beta = 1/4, gamma = 1/2): implicit, second order,
//! modified Newton on the exact tangent with the factorised Jacobian reused from step to step.

use super::control_loop::ControlLoop;
use super::equations::{Equations, State};
use super::ControlTiming;

const NEWTON_MAX_ITERATIONS: usize = 30;
const NEWTON_TOLERANCE: f64 = 1e-9;
/// Modified-Newton iterations before the tangent is re-evaluated within a step.
const TANGENT_REFRESH: usize = 4;
/// Steps a factorised Newmark Jacobian is reused for.
const TANGENT_MAX_AGE: usize = 8;

#[derive(Debug, Clone)]
pub(super) struct Newmark {
    jac: Vec<f64>,
    pivots: Vec<usize>,
    /// Steps since the Jacobian was factorised (usize::MAX: must be refreshed).
    jacobian_age: usize,
    /// Predictor, iterate (eta, eta', eta''), Newton correction.
    scratch: [Vec<f64>; 5],
    /// Finite-difference scratch of the controller's slope: base voltages, perturbed eta, eta'.
    slope: [Vec<f64>; 3],
}

impl Newmark {
    pub fn new(n: usize, channels: usize) -> Newmark {
        Newmark {
            jac: vec![0.0; n * n],
            pivots: vec![0; n],
            jacobian_age: usize::MAX,
            scratch: std::array::from_fn(|_| vec![0.0; n]),
            slope: [vec![0.0; channels], vec![0.0; n], vec![0.0; n]],
        }
    }

    /// The equations or the step changed: the next step refactors the Jacobian.
    pub fn invalidate(&mut self) {
        self.jacobian_age = usize::MAX;
    }

    /// One step of `h`; the reason when it fails.
    pub fn step(&mut self, eqs: &mut Equations, state: &mut State, h: f64) -> Result<(), String> {
        let n = eqs.plant.modal.n;
        let a0 = 4.0 / (h * h);
        let a1 = 2.0 / h;
        let [pred, new_eta, new_vel, new_acc, delta] = std::mem::take(&mut self.scratch);
        let (mut pred, mut new_eta, mut new_vel, mut new_acc, mut delta) =
            (pred, new_eta, new_vel, new_acc, delta);
        for i in 0..n {
            pred[i] = state.eta[i] + h * state.vel[i] + 0.25 * h * h * state.acc[i];
            new_eta[i] = pred[i];
        }
        // Modified Newton on the exact tangent: the factorised Jacobian is reused from step to
        // step (the mass term 4/h^2 dominates it) and re-evaluated at the current iterate when
        // it is older than `TANGENT_MAX_AGE` steps or when convergence slows.
        let mut converged = false;
        for iteration in 0..NEWTON_MAX_ITERATIONS {
            for j in 0..n {
                new_vel[j] = state.vel[j] + 0.5 * h * (state.acc[j] + a0 * (new_eta[j] - pred[j]));
            }
            let refresh = if iteration == 0 {
                self.jacobian_age >= TANGENT_MAX_AGE
            } else {
                iteration % TANGENT_REFRESH == 0
            };
            if refresh {
                if !self.refactor_jacobian(eqs, &new_eta, &new_vel, a0, a1) {
                    if iteration == 0 {
                        self.scratch = [pred, new_eta, new_vel, new_acc, delta];
                        return Err("singular Newmark iteration matrix".into());
                    }
                    break;
                }
            } else {
                let plant = &mut eqs.plant;
                plant
                    .modal
                    .cubic
                    .force(&new_eta, &mut plant.f, &mut plant.work);
                plant.force_evaluations += 1;
            }
            if iteration >= 3 {
                self.jacobian_age = usize::MAX;
            }
            eqs.evaluate_acting(&new_eta, &new_vel);
            let (plant, acting) = (&eqs.plant, &eqs.control.acting);
            let mut scale = 0.0f64;
            for i in 0..n {
                let mut r = a0 * (new_eta[i] - pred[i]) + plant.f[i] - plant.load[i]
                    + plant.actuation_stiffness(acting, i, &new_eta);
                for (ch, v) in acting.iter().enumerate() {
                    r -= plant.modal.input[(i, ch)] * v;
                }
                let (ki, ci) = (&plant.k[i * n..(i + 1) * n], &plant.c[i * n..(i + 1) * n]);
                for j in 0..n {
                    r += ki[j] * new_eta[j] + ci[j] * new_vel[j];
                }
                delta[i] = -r;
                scale = scale.max(new_eta[i].abs());
            }
            lu_solve(&self.jac, &self.pivots, &mut delta, n);
            let mut step_norm = 0.0f64;
            for i in 0..n {
                new_eta[i] += delta[i];
                step_norm = step_norm.max(delta[i].abs());
            }
            if !step_norm.is_finite() {
                break;
            }
            if step_norm <= NEWTON_TOLERANCE * (1.0 + scale) {
                converged = true;
                break;
            }
        }
        if !converged {
            self.scratch = [pred, new_eta, new_vel, new_acc, delta];
            return Err(format!(
                "Newton iterations of the Newmark step did not converge in {NEWTON_MAX_ITERATIONS}"
            ));
        }
        for i in 0..n {
            new_acc[i] = a0 * (new_eta[i] - pred[i]);
            new_vel[i] = state.vel[i] + 0.5 * h * (state.acc[i] + new_acc[i]);
        }
        std::mem::swap(&mut state.eta, &mut new_eta);
        std::mem::swap(&mut state.vel, &mut new_vel);
        std::mem::swap(&mut state.acc, &mut new_acc);
        self.scratch = [pred, new_eta, new_vel, new_acc, delta];
        self.jacobian_age = self.jacobian_age.saturating_add(1);
        Ok(())
    }

    /// Tangent and force at eta; Jacobian 4/h^2 I + 2/h C + K + K_t(eta) - B dV/d eta_new,
    /// factorised. A continuous controller's slope (eta' follows eta_new with slope 2/h) is
    /// taken by forward differences, so any law (and its saturation) enters the same way.
    fn refactor_jacobian(
        &mut self,
        eqs: &mut Equations,
        eta: &[f64],
        vel: &[f64],
        a0: f64,
        a1: f64,
    ) -> bool {
        let n = eqs.plant.modal.n;
        {
            let plant = &mut eqs.plant;
            plant.modal.cubic.force_and_tangent(
                eta,
                &mut plant.f,
                &mut plant.tangent,
                &mut plant.work,
            );
            plant.force_evaluations += 1;
            for i in 0..n {
                for j in 0..n {
                    self.jac[i * n + j] =
                        plant.k[i * n + j] + a1 * plant.c[i * n + j] + plant.tangent[i * n + j];
                }
                self.jac[i * n + i] += a0;
            }
        }
        if !eqs.plant.kgv.is_empty() {
            eqs.evaluate_acting(eta, vel);
            for (k, v) in eqs.plant.kgv.iter().zip(&eqs.control.acting) {
                for (j, kv) in self.jac.iter_mut().zip(k) {
                    *j += v * kv;
                }
            }
        }
        if continuous_and_on(&eqs.control) {
            let m = eqs.plant.modal.channels();
            eqs.evaluate_acting(eta, vel);
            let [base, e, v] = &mut self.slope;
            base.copy_from_slice(&eqs.control.acting);
            e.copy_from_slice(eta);
            v.copy_from_slice(vel);
            for j in 0..n {
                let step = 1e-7 * eta[j].abs().max(1.0);
                e[j] += step;
                v[j] += a1 * step;
                eqs.evaluate_acting(e, v);
                e[j] = eta[j];
                v[j] = vel[j];
                for i in 0..n {
                    let mut d = 0.0;
                    for ch in 0..m {
                        d += eqs.plant.modal.input[(i, ch)] * (eqs.control.acting[ch] - base[ch]);
                    }
                    self.jac[i * n + j] -= d / step;
                }
            }
        }
        self.jacobian_age = 0;
        lu_in_place(&mut self.jac, &mut self.pivots, n)
    }
}

fn continuous_and_on(control: &ControlLoop) -> bool {
    control.controller_on() && control.timing == ControlTiming::Continuous
}

/// LU with partial pivoting of a small row-major matrix, in place (the time loop does not allocate).
pub(super) fn lu_in_place(a: &mut [f64], pivots: &mut [usize], n: usize) -> bool {
    for col in 0..n {
        let mut piv = col;
        for r in col + 1..n {
            if a[r * n + col].abs() > a[piv * n + col].abs() {
                piv = r;
            }
        }
        pivots[col] = piv;
        if a[piv * n + col] == 0.0 || !a[piv * n + col].is_finite() {
            return false;
        }
        if piv != col {
            for k in 0..n {
                a.swap(col * n + k, piv * n + k);
            }
        }
        let d = a[col * n + col];
        for r in col + 1..n {
            let f = a[r * n + col] / d;
            a[r * n + col] = f;
            if f != 0.0 {
                for k in col + 1..n {
                    a[r * n + k] -= f * a[col * n + k];
                }
            }
        }
    }
    true
}

pub(super) fn lu_solve(lu: &[f64], pivots: &[usize], b: &mut [f64], n: usize) {
    for col in 0..n {
        b.swap(col, pivots[col]);
        for r in col + 1..n {
            b[r] -= lu[r * n + col] * b[col];
        }
    }
    for r in (0..n).rev() {
        let mut s = b[r];
        for k in r + 1..n {
            s -= lu[r * n + k] * b[k];
        }
        b[r] = s / lu[r * n + r];
    }
}
