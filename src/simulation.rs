//! Time integration of the reduced nonlinear model (Eq. 12) in tau, and the simulation API
//! that every front end shares: step, read the observation-point deflection, change lambda and
//! T0 or the controller while running, and stop with a typed error when a run diverges.

use nalgebra::DMatrix;

use crate::case::IntegratorKind;
use crate::control::Controller;
use crate::error::{PanelError, Result};
use crate::modal::{CubicWork, ModalModel};

/// Steps per period of the least-damped linear root (the one that grows into the limit cycle),
/// when the case does not set dt_tau: 80 for Newmark (second order) and 40 for RK4 (fourth
/// order) keep the limit-cycle amplitude within 0.5 % of the converged one for both presets.
pub const STEPS_PER_REFERENCE_PERIOD: f64 = 80.0;
pub const STEPS_PER_REFERENCE_PERIOD_RK4: f64 = 40.0;
/// And at least this many steps per period of the highest linear frequency (RK4 stability).
pub const STEPS_PER_SHORTEST_PERIOD: f64 = 8.0;
const NEWTON_MAX_ITERATIONS: usize = 30;
const NEWTON_TOLERANCE: f64 = 1e-9;
/// Modified-Newton iterations before the tangent is re-evaluated within a step.
const TANGENT_REFRESH: usize = 4;
/// Steps a factorised Newmark Jacobian is reused for.
const TANGENT_MAX_AGE: usize = 8;

/// LU with partial pivoting of a small row-major matrix, in place (the time loop does not allocate).
fn lu_in_place(a: &mut [f64], pivots: &mut [usize], n: usize) -> bool {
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

fn lu_solve(lu: &[f64], pivots: &[usize], b: &mut [f64], n: usize) {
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

fn flatten(m: &DMatrix<f64>) -> Vec<f64> {
    let (r, c) = m.shape();
    let mut out = vec![0.0; r * c];
    for i in 0..r {
        for j in 0..c {
            out[i * c + j] = m[(i, j)];
        }
    }
    out
}

/// A snapshot of the state, in tau units.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    pub tau: f64,
    pub w_over_h: f64,
    pub voltage: f64,
    pub eta: Vec<f64>,
    pub eta_dot: Vec<f64>,
}

/// A running simulation of one reduced model.
pub struct Simulation {
    modal: ModalModel,
    integrator: IntegratorKind,
    dt: f64,
    lambda: f64,
    t0: f64,
    divergence_w_over_h: f64,
    v_max: f64,
    controller: Option<Box<dyn Controller>>,
    controller_on: bool,
    tau: f64,
    steps: u64,
    voltage: f64,
    eta: Vec<f64>,
    vel: Vec<f64>,
    acc: Vec<f64>,
    // Linear operators at the current lambda and T0, row-major.
    k: Vec<f64>,
    c: Vec<f64>,
    load: Vec<f64>,
    // Scratch.
    work: CubicWork,
    f: Vec<f64>,
    tangent: Vec<f64>,
    jac: Vec<f64>,
    pivots: Vec<usize>,
    /// Steps since the Newmark Jacobian was factorised (usize::MAX: must be refreshed).
    jacobian_age: usize,
    stage: [Vec<f64>; 9],
    newmark: [Vec<f64>; 5],
}

/// Settings of a simulation that do not belong to the model.
#[derive(Debug, Clone)]
pub struct SimulationOptions {
    pub integrator: IntegratorKind,
    /// 0 derives the step from the highest frequency of the linear model.
    pub dt_tau: f64,
    pub lambda: f64,
    pub t0: f64,
    pub initial_w_over_h: f64,
    pub divergence_w_over_h: f64,
    pub v_max: f64,
}

impl SimulationOptions {
    pub fn from_case(case: &crate::case::Case) -> SimulationOptions {
        SimulationOptions {
            integrator: case.simulation.integrator,
            dt_tau: case.simulation.dt_tau,
            lambda: case.aero.lambda,
            t0: case.thermal.t0,
            initial_w_over_h: case.simulation.initial_w_over_h,
            divergence_w_over_h: case.simulation.divergence_w_over_h,
            v_max: case.v_max(),
        }
    }
}

/// The default step at (lambda, T0): `STEPS_PER_REFERENCE_PERIOD` (Newmark) or
/// `STEPS_PER_REFERENCE_PERIOD_RK4` per period of the least-damped root, and at least
/// `STEPS_PER_SHORTEST_PERIOD` per period of the fastest one.
pub fn default_time_step(
    modal: &ModalModel,
    integrator: IntegratorKind,
    lambda: f64,
    t0: f64,
) -> Result<f64> {
    let per_period = match integrator {
        IntegratorKind::Newmark => STEPS_PER_REFERENCE_PERIOD,
        IntegratorKind::Rk4 => STEPS_PER_REFERENCE_PERIOD_RK4,
    };
    let eig = crate::flutter::eigenvalues(&modal.state_matrix(lambda, t0), "time step")?;
    let rho = eig.iter().map(|z| z.norm()).fold(0.0, f64::max).max(1e-6);
    let top = eig.iter().map(|z| z.re).fold(f64::NEG_INFINITY, f64::max);
    let reference = eig
        .iter()
        .filter(|z| z.re >= top - 1e-6 * rho)
        .map(|z| z.im.abs())
        .fold(0.0, f64::max);
    let reference = if reference > 1e-3 * rho {
        reference
    } else {
        modal.omega2[0].sqrt()
    };
    let two_pi = 2.0 * std::f64::consts::PI;
    Ok((two_pi / reference / per_period).min(two_pi / rho / STEPS_PER_SHORTEST_PERIOD))
}

impl Simulation {
    pub fn new(modal: ModalModel, options: &SimulationOptions) -> Result<Simulation> {
        let n = modal.n;
        let dt = if options.dt_tau > 0.0 {
            options.dt_tau
        } else {
            default_time_step(&modal, options.integrator, options.lambda, options.t0)?
        };
        let work = modal.cubic.work();
        let mut sim = Simulation {
            integrator: options.integrator,
            dt,
            lambda: options.lambda,
            t0: options.t0,
            divergence_w_over_h: options.divergence_w_over_h,
            v_max: options.v_max,
            controller: None,
            controller_on: false,
            tau: 0.0,
            steps: 0,
            voltage: 0.0,
            eta: vec![0.0; n],
            vel: vec![0.0; n],
            acc: vec![0.0; n],
            k: Vec::new(),
            c: Vec::new(),
            load: Vec::new(),
            work,
            f: vec![0.0; n],
            tangent: vec![0.0; n * n],
            jac: vec![0.0; n * n],
            pivots: vec![0; n],
            jacobian_age: usize::MAX,
            stage: std::array::from_fn(|_| vec![0.0; n]),
            newmark: std::array::from_fn(|_| vec![0.0; n]),
            modal,
        };
        sim.update_operators();
        sim.perturb(options.initial_w_over_h);
        Ok(sim)
    }

    fn update_operators(&mut self) {
        self.jacobian_age = usize::MAX;
        self.k = flatten(&self.modal.stiffness(self.lambda, self.t0));
        self.c = flatten(&self.modal.damping(self.lambda));
        self.load = self.modal.thermal.iter().map(|v| v * self.t0).collect();
    }

    pub fn modal(&self) -> &ModalModel {
        &self.modal
    }

    pub fn dt(&self) -> f64 {
        self.dt
    }

    pub fn tau(&self) -> f64 {
        self.tau
    }

    pub fn steps(&self) -> u64 {
        self.steps
    }

    pub fn lambda(&self) -> f64 {
        self.lambda
    }

    pub fn t0(&self) -> f64 {
        self.t0
    }

    pub fn eta(&self) -> &[f64] {
        &self.eta
    }

    pub fn eta_dot(&self) -> &[f64] {
        &self.vel
    }

    /// The voltage the actuator received in the last step (after saturation), V.
    pub fn voltage(&self) -> f64 {
        self.voltage
    }

    pub fn v_max(&self) -> f64 {
        self.v_max
    }

    pub fn controller_on(&self) -> bool {
        self.controller_on && self.controller.is_some()
    }

    /// w/h at the observation point.
    pub fn w_over_h(&self) -> f64 {
        self.observed(&self.eta)
    }

    /// d(w/h)/dtau at the observation point.
    pub fn w_dot_over_h(&self) -> f64 {
        self.observed(&self.vel)
    }

    fn observed(&self, modal_values: &[f64]) -> f64 {
        self.modal
            .observation
            .iter()
            .zip(modal_values)
            .map(|(o, e)| o * e)
            .sum()
    }

    pub fn sample(&self) -> Sample {
        Sample {
            tau: self.tau,
            w_over_h: self.w_over_h(),
            voltage: self.voltage,
            eta: self.eta.clone(),
            eta_dot: self.vel.clone(),
        }
    }

    pub fn set_lambda(&mut self, lambda: f64) -> Result<()> {
        if !(lambda.is_finite() && lambda >= 0.0) {
            return Err(PanelError::field(
                "aero.lambda",
                lambda,
                "a finite number >= 0",
            ));
        }
        self.lambda = lambda;
        self.update_operators();
        self.retune_controller()
    }

    pub fn set_t0(&mut self, t0: f64) -> Result<()> {
        if !t0.is_finite() {
            return Err(PanelError::field("thermal.t0", t0, "a finite number"));
        }
        self.t0 = t0;
        self.update_operators();
        self.refresh_acceleration();
        self.retune_controller()
    }

    pub fn set_v_max(&mut self, v_max: f64) -> Result<()> {
        if !(v_max.is_finite() && v_max > 0.0) {
            return Err(PanelError::field("V_max", v_max, "a finite number > 0"));
        }
        self.v_max = v_max;
        Ok(())
    }

    /// Installs a controller (designed at the current lambda and T0); it acts once switched on.
    pub fn set_controller(&mut self, controller: Option<Box<dyn Controller>>) -> Result<()> {
        self.controller = controller;
        self.retune_controller()
    }

    pub fn switch_controller(&mut self, on: bool) {
        self.controller_on = on;
    }

    fn retune_controller(&mut self) -> Result<()> {
        if let Some(c) = self.controller.as_mut() {
            c.design(&self.modal, self.lambda, self.t0)?;
        }
        Ok(())
    }

    /// Adds a deflection of `w_over_h` at the observation point in the shape of the first mode.
    pub fn perturb(&mut self, w_over_h: f64) {
        let o = self.modal.observation[0];
        let amp = if o.abs() > 1e-9 {
            w_over_h / o
        } else {
            w_over_h
        };
        self.eta[0] += amp;
        self.refresh_acceleration();
    }

    /// Puts the panel back at rest.
    pub fn reset(&mut self, initial_w_over_h: f64) {
        self.eta.iter_mut().for_each(|v| *v = 0.0);
        self.vel.iter_mut().for_each(|v| *v = 0.0);
        self.tau = 0.0;
        self.steps = 0;
        self.voltage = 0.0;
        self.perturb(initial_w_over_h);
    }

    fn refresh_acceleration(&mut self) {
        let mut acc = std::mem::take(&mut self.acc);
        let (eta, vel) = (self.eta.clone(), self.vel.clone());
        self.rate(&eta, &vel, self.voltage, &mut acc);
        self.acc = acc;
    }

    /// eta'' = -C eta' - K eta - f(eta) + load + b V.
    fn rate(&mut self, eta: &[f64], vel: &[f64], voltage: f64, out: &mut [f64]) {
        let n = self.modal.n;
        self.modal.cubic.force(eta, &mut self.f, &mut self.work);
        for i in 0..n {
            let mut s = self.load[i] + self.modal.input[i] * voltage - self.f[i];
            for j in 0..n {
                s -= self.k[i * n + j] * eta[j] + self.c[i * n + j] * vel[j];
            }
            out[i] = s;
        }
    }

    /// Modal energy: kinetic + linear strain (symmetric part at lambda = 0) + cubic strain.
    pub fn energy(&mut self) -> f64 {
        let n = self.modal.n;
        let ks = self.modal.stiffness(0.0, self.t0);
        let mut e = 0.0;
        for i in 0..n {
            e += 0.5 * self.vel[i] * self.vel[i];
            for j in 0..n {
                e += 0.5 * self.eta[i] * ks[(i, j)] * self.eta[j];
            }
        }
        let eta = self.eta.clone();
        e + self.modal.cubic.energy(&eta, &mut self.work)
    }

    /// The voltage the actuator gets for the coming step: the controller's command, saturated.
    fn command_voltage(&mut self) -> f64 {
        if !self.controller_on {
            return 0.0;
        }
        let Some(c) = self.controller.as_mut() else {
            return 0.0;
        };
        let v = c.voltage(&self.modal, &self.eta, &self.vel);
        if v.is_finite() {
            v.clamp(-self.v_max, self.v_max)
        } else {
            0.0
        }
    }

    /// One step of the integrator; the voltage is sampled at the start and held over the step.
    pub fn step(&mut self) -> Result<()> {
        self.voltage = self.command_voltage();
        match self.integrator {
            IntegratorKind::Newmark => self.newmark_step()?,
            IntegratorKind::Rk4 => self.rk4_step(),
        }
        self.tau += self.dt;
        self.steps += 1;
        let w = self.w_over_h();
        if !w.is_finite() || self.eta.iter().chain(&self.vel).any(|v| !v.is_finite()) {
            return Err(self.diverged("non-finite modal state".into()));
        }
        if w.abs() > self.divergence_w_over_h {
            return Err(self.diverged(format!(
                "|w/h| = {:.3} at the observation point exceeds the limit {}",
                w.abs(),
                self.divergence_w_over_h
            )));
        }
        Ok(())
    }

    fn diverged(&self, reason: String) -> PanelError {
        PanelError::Diverged {
            tau: self.tau,
            time_s: self.tau / self.modal.omega0,
            step: self.steps,
            reason,
        }
    }

    /// Steps until tau reaches `tau_end` (the last step may pass it by less than one step).
    pub fn advance_to(&mut self, tau_end: f64) -> Result<()> {
        while self.tau + 0.5 * self.dt < tau_end {
            self.step()?;
        }
        Ok(())
    }

    fn rk4_step(&mut self) {
        let n = self.modal.n;
        let h = self.dt;
        let v = self.voltage;
        let [k1v, k1a, k2v, k2a, k3v, k3a, k4a, xe, xv] = std::mem::take(&mut self.stage);
        let (mut k1v, mut k1a, mut k2v, mut k2a, mut k3v, mut k3a, mut k4a, mut xe, mut xv) =
            (k1v, k1a, k2v, k2a, k3v, k3a, k4a, xe, xv);
        let (eta, vel) = (std::mem::take(&mut self.eta), std::mem::take(&mut self.vel));
        k1v.copy_from_slice(&vel);
        self.rate(&eta, &vel, v, &mut k1a);
        for i in 0..n {
            xe[i] = eta[i] + 0.5 * h * k1v[i];
            xv[i] = vel[i] + 0.5 * h * k1a[i];
        }
        k2v.copy_from_slice(&xv);
        self.rate(&xe, &xv, v, &mut k2a);
        for i in 0..n {
            xe[i] = eta[i] + 0.5 * h * k2v[i];
            xv[i] = vel[i] + 0.5 * h * k2a[i];
        }
        k3v.copy_from_slice(&xv);
        self.rate(&xe, &xv, v, &mut k3a);
        for i in 0..n {
            xe[i] = eta[i] + h * k3v[i];
            xv[i] = vel[i] + h * k3a[i];
        }
        // k4v = xv
        self.rate(&xe, &xv, v, &mut k4a);
        let (mut eta, mut vel) = (eta, vel);
        for i in 0..n {
            eta[i] += h / 6.0 * (k1v[i] + 2.0 * k2v[i] + 2.0 * k3v[i] + xv[i]);
            vel[i] += h / 6.0 * (k1a[i] + 2.0 * k2a[i] + 2.0 * k3a[i] + k4a[i]);
        }
        self.eta = eta;
        self.vel = vel;
        self.stage = [k1v, k1a, k2v, k2a, k3v, k3a, k4a, xe, xv];
    }

    /// Newmark-beta, average acceleration (beta = 1/4, gamma = 1/2), Newton on the exact tangent.
    fn newmark_step(&mut self) -> Result<()> {
        let n = self.modal.n;
        let h = self.dt;
        let a0 = 4.0 / (h * h);
        let a1 = 2.0 / h;
        let [pred, new_eta, new_vel, new_acc, delta] = std::mem::take(&mut self.newmark);
        let (mut pred, mut new_eta, mut new_vel, mut new_acc, mut delta) =
            (pred, new_eta, new_vel, new_acc, delta);
        for i in 0..n {
            pred[i] = self.eta[i] + h * self.vel[i] + 0.25 * h * h * self.acc[i];
            new_eta[i] = pred[i];
        }
        // Modified Newton on the exact tangent: the factorised Jacobian is reused from step to
        // step (the mass term 4/h^2 dominates it) and re-evaluated at the current iterate when
        // it is older than `TANGENT_MAX_AGE` steps or when convergence slows.
        if self.jacobian_fresh_enough() {
            self.modal
                .cubic
                .force(&new_eta, &mut self.f, &mut self.work);
        } else if !self.refactor_jacobian(&new_eta, a0, a1) {
            self.newmark = [pred, new_eta, new_vel, new_acc, delta];
            return Err(self.diverged("singular Newmark iteration matrix".into()));
        }
        let mut converged = false;
        for iteration in 0..NEWTON_MAX_ITERATIONS {
            if iteration > 0 && iteration % TANGENT_REFRESH == 0 {
                if !self.refactor_jacobian(&new_eta, a0, a1) {
                    break;
                }
            } else if iteration > 0 {
                self.modal
                    .cubic
                    .force(&new_eta, &mut self.f, &mut self.work);
            }
            if iteration >= 3 {
                self.jacobian_age = usize::MAX;
            }
            let mut scale = 0.0f64;
            for j in 0..n {
                new_vel[j] = self.vel[j] + 0.5 * h * (self.acc[j] + a0 * (new_eta[j] - pred[j]));
            }
            for i in 0..n {
                let mut r = a0 * (new_eta[i] - pred[i]) + self.f[i]
                    - self.load[i]
                    - self.modal.input[i] * self.voltage;
                let (ki, ci) = (&self.k[i * n..(i + 1) * n], &self.c[i * n..(i + 1) * n]);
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
            self.newmark = [pred, new_eta, new_vel, new_acc, delta];
            return Err(self.diverged(format!(
                "Newton iterations of the Newmark step did not converge in {NEWTON_MAX_ITERATIONS}"
            )));
        }
        for i in 0..n {
            new_acc[i] = a0 * (new_eta[i] - pred[i]);
            new_vel[i] = self.vel[i] + 0.5 * h * (self.acc[i] + new_acc[i]);
        }
        std::mem::swap(&mut self.eta, &mut new_eta);
        std::mem::swap(&mut self.vel, &mut new_vel);
        std::mem::swap(&mut self.acc, &mut new_acc);
        self.newmark = [pred, new_eta, new_vel, new_acc, delta];
        self.jacobian_age = self.jacobian_age.saturating_add(1);
        Ok(())
    }

    fn jacobian_fresh_enough(&self) -> bool {
        self.jacobian_age < TANGENT_MAX_AGE
    }

    /// Tangent and force at eta; Jacobian 4/h^2 I + 2/h C + K + K_t(eta), factorised.
    fn refactor_jacobian(&mut self, eta: &[f64], a0: f64, a1: f64) -> bool {
        let n = self.modal.n;
        self.modal
            .cubic
            .force_and_tangent(eta, &mut self.f, &mut self.tangent, &mut self.work);
        for i in 0..n {
            for j in 0..n {
                self.jac[i * n + j] =
                    self.k[i * n + j] + a1 * self.c[i * n + j] + self.tangent[i * n + j];
            }
            self.jac[i * n + i] += a0;
        }
        self.jacobian_age = 0;
        lu_in_place(&mut self.jac, &mut self.pivots, n)
    }
}
