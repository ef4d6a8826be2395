//! Time integration of the reduced nonlinear model (Eq. 12) in tau, and the simulation API
//! that every front end shares: step, read the observation-point deflection, change lambda and
//! T0 or the controller while running, and stop with a typed error when a run diverges.
//!
//! Control is continuous by default: the saturated voltages are evaluated wherever the
//! integrator evaluates the equations of motion (every RK4 stage, every Newton iterate of
//! Newmark). With `control.sample_rate_hz` > 0 the controller is digital: it samples the state
//! at that rate and holds its voltages in between.

use nalgebra::DMatrix;

use crate::case::{IntegratorKind, ObserverKind};
use crate::control::Controller;
use crate::dopri::{AdaptiveStats, Dopri};
use crate::error::{PanelError, Result};
use crate::modal::{CubicWork, ModalModel};
use crate::observer::{ObserverSettings, StateObserver};
use crate::sensing::SeededNoise;

/// Steps per period of the least-damped linear root (the one that grows into the limit cycle),
/// when the case does not set dt_tau: 80 for Newmark (second order) and 40 for RK4 (fourth
/// order) keep the default panel's limit-cycle amplitude within 0.6 % and 0.08 % of the
/// converged one (see `integrators`).
pub const STEPS_PER_REFERENCE_PERIOD: f64 = 80.0;
pub const STEPS_PER_REFERENCE_PERIOD_RK4: f64 = 40.0;
/// And at least this many steps per period of the highest linear frequency (RK4 stability),
/// open loop and, with a controller installed, closed loop.
pub const STEPS_PER_SHORTEST_PERIOD: f64 = 8.0;
/// Output samples per period of the least-damped root for the adaptive integrator: its own
/// steps follow its tolerance, and the run is reported (interpolated) on this grid.
pub const OUTPUTS_PER_REFERENCE_PERIOD_ADAPTIVE: f64 = 40.0;
/// The adaptive step gives up below this fraction of the output interval.
const ADAPTIVE_MIN_STEP_FRACTION: f64 = 1e-10;
/// State components smaller than this (eta and its rates are of order one in a limit cycle)
/// are set to zero after each step: a decayed state would otherwise reach subnormal numbers,
/// on which every operation is many times slower.
pub const FLUSH_TO_ZERO_BELOW: f64 = 1e-60;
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
    /// The channel voltage of largest magnitude, V.
    pub voltage: f64,
    pub eta: Vec<f64>,
    pub eta_dot: Vec<f64>,
}

/// How the controller reaches the actuator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ControlTiming {
    /// Evaluated wherever the integrator evaluates the equations of motion.
    Continuous,
    /// Sampled every `period_tau` and held in between (zero-order hold).
    Sampled { period_tau: f64 },
}

/// A running simulation of one reduced model.
pub struct Simulation {
    modal: ModalModel,
    integrator: IntegratorKind,
    dt: f64,
    /// The step follows the model (open and closed loop) instead of the case's dt_tau.
    dt_auto: bool,
    lambda: f64,
    t0: f64,
    divergence_w_over_h: f64,
    v_max: f64,
    controller: Option<Box<dyn Controller>>,
    controller_on: bool,
    timing: ControlTiming,
    next_sample_tau: f64,
    tau: f64,
    steps: u64,
    /// What each channel received at the current state (after saturation), V.
    voltages: Vec<f64>,
    /// Held voltages of a sampled controller.
    held: Vec<f64>,
    /// Voltages at the point the integrator is evaluating.
    acting: Vec<f64>,
    eta: Vec<f64>,
    vel: Vec<f64>,
    acc: Vec<f64>,
    // Linear operators at the current lambda and T0, row-major.
    k: Vec<f64>,
    c: Vec<f64>,
    /// K and C transposed (column-major), for the right-hand side.
    k_t: Vec<f64>,
    c_t: Vec<f64>,
    load: Vec<f64>,
    /// Per-volt geometric stiffness of each channel's in-plane actuation, row-major (one-face
    /// PZT; empty otherwise).
    kgv: Vec<Vec<f64>>,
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
    /// Finite-difference scratch of the controller's slope: base voltages, perturbed eta, eta'.
    slope: [Vec<f64>; 3],
    /// The adaptive integrator's own state (None for the fixed-step ones).
    dopri: Option<Box<Dopri>>,
    /// The model the controller is designed on and evaluates its law with, when it differs
    /// from the true one (`control.design_error`), and the factors on lambda and T0.
    design_modal: Option<Box<ModalModel>>,
    design_error: crate::case::DesignError,
    /// Evaluations of the nonlinear force (the cost of a right-hand side), since the start.
    force_evaluations: u64,
    /// The observer the controller reads its state from (None: the exact state), designed on
    /// the controller's model, and how it is tuned.
    observer: Option<Box<StateObserver>>,
    observer_settings: ObserverSettings,
    /// The sensors' latest readings (true state plus noise) and the noise behind them.
    readings: Vec<f64>,
    noise: SeededNoise,
    /// Scratch: the estimate the controller reads at a sample.
    estimate_scratch: Vec<f64>,
    /// Readings taken since the start, and the estimated minus the true w/h at the latest.
    readings_taken: u64,
    reading_error_w_over_h: f64,
}

impl Clone for Simulation {
    fn clone(&self) -> Simulation {
        Simulation {
            modal: self.modal.clone(),
            integrator: self.integrator,
            dt: self.dt,
            dt_auto: self.dt_auto,
            lambda: self.lambda,
            t0: self.t0,
            divergence_w_over_h: self.divergence_w_over_h,
            v_max: self.v_max,
            controller: self.controller.as_ref().map(|c| c.boxed_clone()),
            controller_on: self.controller_on,
            timing: self.timing,
            next_sample_tau: self.next_sample_tau,
            tau: self.tau,
            steps: self.steps,
            voltages: self.voltages.clone(),
            held: self.held.clone(),
            acting: self.acting.clone(),
            eta: self.eta.clone(),
            vel: self.vel.clone(),
            acc: self.acc.clone(),
            k: self.k.clone(),
            c: self.c.clone(),
            k_t: self.k_t.clone(),
            c_t: self.c_t.clone(),
            load: self.load.clone(),
            kgv: self.kgv.clone(),
            work: self.work.clone(),
            f: self.f.clone(),
            tangent: self.tangent.clone(),
            jac: self.jac.clone(),
            pivots: self.pivots.clone(),
            jacobian_age: self.jacobian_age,
            stage: self.stage.clone(),
            newmark: self.newmark.clone(),
            slope: self.slope.clone(),
            dopri: self.dopri.clone(),
            design_modal: self.design_modal.clone(),
            design_error: self.design_error,
            force_evaluations: self.force_evaluations,
            observer: self.observer.clone(),
            observer_settings: self.observer_settings,
            readings: self.readings.clone(),
            noise: self.noise.clone(),
            estimate_scratch: self.estimate_scratch.clone(),
            readings_taken: self.readings_taken,
            reading_error_w_over_h: self.reading_error_w_over_h,
        }
    }
}

/// Settings of a simulation that do not belong to the model.
#[derive(Debug, Clone)]
pub struct SimulationOptions {
    pub integrator: IntegratorKind,
    /// 0 derives the step from the linear model (open loop, and closed loop once a controller
    /// is installed).
    pub dt_tau: f64,
    pub lambda: f64,
    pub t0: f64,
    pub initial_w_over_h: f64,
    pub divergence_w_over_h: f64,
    pub v_max: f64,
    /// 0: continuous control; above 0: sample-and-hold at this rate (Hz of physical time).
    pub sample_rate_hz: f64,
    /// Relative tolerance of the adaptive integrator.
    pub rtol: f64,
    /// The controller's model against the true one.
    pub design_error: crate::case::DesignError,
    /// Where the controller's state comes from; an observer needs `sample_rate_hz` > 0.
    pub observer: ObserverKind,
    /// Intensity of the modal acceleration noise the observer assumes (tau units).
    pub process_noise: f64,
    /// Seed of the sensor noise.
    pub seed: u64,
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
            sample_rate_hz: case.control.sample_rate_hz,
            rtol: case.simulation.rtol,
            design_error: case.control.design_error,
            observer: case.control.observer,
            process_noise: case.control.process_noise,
            seed: case.simulation.seed,
        }
    }
}

/// The step rule applied to one linear state matrix: `per_period` steps per period of the
/// least-damped root and `STEPS_PER_SHORTEST_PERIOD` per period of the fastest one.
fn step_for_matrix(
    a: &DMatrix<f64>,
    per_period: f64,
    per_shortest_period: Option<f64>,
    fallback_omega: f64,
) -> Result<f64> {
    let eig = crate::flutter::eigenvalues(a, "time step")?;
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
        fallback_omega
    };
    let two_pi = 2.0 * std::f64::consts::PI;
    let step = two_pi / reference / per_period;
    Ok(match per_shortest_period {
        Some(k) => step.min(two_pi / rho / k),
        None => step,
    })
}

/// The default step at (lambda, T0): `STEPS_PER_REFERENCE_PERIOD` (Newmark) or
/// `STEPS_PER_REFERENCE_PERIOD_RK4` per period of the least-damped root, and at least
/// `STEPS_PER_SHORTEST_PERIOD` per period of the fastest one, for the open loop and, when
/// `closed_loop` is given, for that closed-loop state matrix too (the smaller step wins). For
/// the adaptive integrator it is the output interval,
/// `OUTPUTS_PER_REFERENCE_PERIOD_ADAPTIVE` per period of the least-damped root.
pub fn default_time_step(
    modal: &ModalModel,
    integrator: IntegratorKind,
    lambda: f64,
    t0: f64,
    closed_loop: Option<&DMatrix<f64>>,
) -> Result<f64> {
    let (per_period, shortest) = match integrator {
        IntegratorKind::Newmark => (STEPS_PER_REFERENCE_PERIOD, Some(STEPS_PER_SHORTEST_PERIOD)),
        IntegratorKind::Rk4 => (
            STEPS_PER_REFERENCE_PERIOD_RK4,
            Some(STEPS_PER_SHORTEST_PERIOD),
        ),
        IntegratorKind::Adaptive => (OUTPUTS_PER_REFERENCE_PERIOD_ADAPTIVE, None),
    };
    let fallback = modal.omega2[0].sqrt();
    let open = step_for_matrix(
        &modal.state_matrix(lambda, t0),
        per_period,
        shortest,
        fallback,
    )?;
    match closed_loop {
        Some(a) => Ok(open.min(step_for_matrix(a, per_period, shortest, fallback)?)),
        None => Ok(open),
    }
}

/// Clamps every channel to [-v_max, v_max]; a non-finite command gives 0 V.
fn saturate(voltages: &mut [f64], v_max: f64) {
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
fn law_model<'a>(design: &'a Option<Box<ModalModel>>, modal: &'a ModalModel) -> &'a ModalModel {
    design.as_deref().unwrap_or(modal)
}

fn flush_tiny(values: &mut [f64]) {
    for v in values {
        if v.abs() < FLUSH_TO_ZERO_BELOW {
            *v = 0.0;
        }
    }
}

impl Simulation {
    pub fn new(modal: ModalModel, options: &SimulationOptions) -> Result<Simulation> {
        let n = modal.n;
        let m = modal.channels();
        if !(options.sample_rate_hz.is_finite() && options.sample_rate_hz >= 0.0) {
            return Err(PanelError::field(
                "control.sample_rate_hz",
                options.sample_rate_hz,
                "a finite number >= 0 (0: continuous control)",
            ));
        }
        let timing = if options.sample_rate_hz > 0.0 {
            ControlTiming::Sampled {
                period_tau: modal.omega0 / options.sample_rate_hz,
            }
        } else {
            ControlTiming::Continuous
        };
        let period_tau = match timing {
            ControlTiming::Sampled { period_tau } => period_tau,
            ControlTiming::Continuous => 0.0,
        };
        if options.observer != ObserverKind::None && period_tau <= 0.0 {
            return Err(PanelError::field(
                "control.sample_rate_hz",
                options.sample_rate_hz,
                format!(
                    "a rate > 0 Hz while control.observer = \"{}\": the sensors are read at this rate",
                    options.observer.name()
                ),
            ));
        }
        if !(options.process_noise.is_finite() && options.process_noise > 0.0) {
            return Err(PanelError::field(
                "control.process_noise",
                options.process_noise,
                "a finite number > 0",
            ));
        }
        let work = modal.cubic.work();
        let dopri = match options.integrator {
            IntegratorKind::Adaptive => {
                crate::case::check_rtol(options.rtol)?;
                Some(Box::new(Dopri::new(options.rtol, 2 * n)))
            }
            _ => None,
        };
        let mut sim = Simulation {
            integrator: options.integrator,
            dt: options.dt_tau,
            dt_auto: options.dt_tau <= 0.0,
            lambda: options.lambda,
            t0: options.t0,
            divergence_w_over_h: options.divergence_w_over_h,
            v_max: options.v_max,
            controller: None,
            controller_on: false,
            timing,
            next_sample_tau: 0.0,
            tau: 0.0,
            steps: 0,
            voltages: vec![0.0; m],
            held: vec![0.0; m],
            acting: vec![0.0; m],
            eta: vec![0.0; n],
            vel: vec![0.0; n],
            acc: vec![0.0; n],
            k: Vec::new(),
            c: Vec::new(),
            k_t: Vec::new(),
            c_t: Vec::new(),
            load: Vec::new(),
            kgv: modal.kgv.iter().map(flatten).collect(),
            work,
            f: vec![0.0; n],
            tangent: vec![0.0; n * n],
            jac: vec![0.0; n * n],
            pivots: vec![0; n],
            jacobian_age: usize::MAX,
            stage: std::array::from_fn(|_| vec![0.0; n]),
            newmark: std::array::from_fn(|_| vec![0.0; n]),
            slope: [vec![0.0; m], vec![0.0; n], vec![0.0; n]],
            dopri,
            design_modal: (!options.design_error.is_exact())
                .then(|| Box::new(modal.with_design_error(&options.design_error))),
            design_error: options.design_error,
            force_evaluations: 0,
            observer: None,
            observer_settings: ObserverSettings {
                kind: options.observer,
                process_noise: options.process_noise,
                period_tau,
            },
            readings: vec![0.0; modal.sensors.nrows()],
            noise: SeededNoise::new(options.seed),
            estimate_scratch: vec![0.0; 2 * n],
            readings_taken: 0,
            reading_error_w_over_h: 0.0,
            modal,
        };
        sim.update_operators();
        sim.design_observer()?;
        sim.update_time_step()?;
        sim.perturb(options.initial_w_over_h);
        Ok(sim)
    }

    fn update_operators(&mut self) {
        self.jacobian_age = usize::MAX;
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

    /// The linearised closed loop A + B G of the installed controller (None without one).
    pub fn closed_loop_matrix(&mut self) -> Option<DMatrix<f64>> {
        let c = self.controller.as_mut()?;
        // The law as the controller evaluates it (on its own model), closing the true plant.
        let law_model = law_model(&self.design_modal, &self.modal);
        let gain = crate::control::linearised_gain(c.as_mut(), law_model);
        Some(crate::control::closed_loop_matrix(
            &self.modal,
            self.lambda,
            self.t0,
            &gain,
        ))
    }

    /// Largest real part of the linearised loop (closed with the installed controller, open
    /// without one), omega0 units; no saturation.
    pub fn linear_growth_rate(&mut self) -> Result<f64> {
        match self.closed_loop_matrix() {
            Some(a) => crate::control::growth_rate(&a, "linearised closed loop"),
            None => crate::control::growth_rate(
                &self.modal.state_matrix(self.lambda, self.t0),
                "open loop",
            ),
        }
    }

    /// Re-derives the default step (when the case does not fix it) for the current lambda, T0
    /// and installed controller; a sampled controller's period is a whole number of steps.
    fn update_time_step(&mut self) -> Result<()> {
        if !self.dt_auto {
            return Ok(());
        }
        let closed = self.closed_loop_matrix();
        let mut dt = default_time_step(
            &self.modal,
            self.integrator,
            self.lambda,
            self.t0,
            closed.as_ref(),
        )?;
        if let ControlTiming::Sampled { period_tau } = self.timing {
            dt = period_tau / (period_tau / dt).ceil().max(1.0);
        }
        if dt != self.dt {
            self.dt = dt;
            self.jacobian_age = usize::MAX;
        }
        Ok(())
    }

    pub fn modal(&self) -> &ModalModel {
        &self.modal
    }

    pub fn dt(&self) -> f64 {
        self.dt
    }

    pub fn timing(&self) -> ControlTiming {
        self.timing
    }

    pub fn tau(&self) -> f64 {
        self.tau
    }

    /// Steps on the output grid (for the fixed-step integrators, the steps taken).
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// The adaptive integrator's accepted and rejected steps (None for a fixed-step one).
    pub fn adaptive_stats(&self) -> Option<AdaptiveStats> {
        self.dopri.as_ref().map(|d| d.stats)
    }

    /// Evaluations of the nonlinear modal force since the start: right-hand sides of the
    /// explicit integrators, residuals and tangents of Newmark's Newton iterations.
    pub fn force_evaluations(&self) -> u64 {
        self.force_evaluations
    }

    pub fn integrator(&self) -> IntegratorKind {
        self.integrator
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

    /// The voltage of largest magnitude over the channels at the current state (after
    /// saturation), V; 0 without actuator.
    pub fn voltage(&self) -> f64 {
        self.voltages
            .iter()
            .copied()
            .fold(0.0, |a: f64, v| if v.abs() > a.abs() { v } else { a })
    }

    /// What each channel receives at the current state (after saturation), V.
    pub fn voltages(&self) -> &[f64] {
        &self.voltages
    }

    pub fn v_max(&self) -> f64 {
        self.v_max
    }

    pub fn controller_on(&self) -> bool {
        self.controller_on && self.controller.is_some()
    }

    /// A controller is installed (it acts once switched on).
    pub fn has_controller(&self) -> bool {
        self.controller.is_some()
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
            voltage: self.voltage(),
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
        self.refresh_acceleration();
        Ok(())
    }

    /// Installs a controller (designed at the current lambda and T0); it acts once switched
    /// on. The default step then also resolves the closed-loop poles.
    pub fn set_controller(&mut self, controller: Option<Box<dyn Controller>>) -> Result<()> {
        self.controller = controller;
        self.retune_controller()
    }

    pub fn switch_controller(&mut self, on: bool) {
        let was_on = self.controller_on();
        self.controller_on = on;
        if !self.controller_on() {
            self.held.iter_mut().for_each(|v| *v = 0.0);
        }
        // With an observer the sensors are read on a fixed grid: the controller acts from
        // the next reading.
        if self.controller_on() && !was_on && self.observer.is_none() {
            // A digital controller takes its first sample when it comes on.
            self.next_sample_tau = self.tau;
            self.sample_if_due();
        }
        // The voltage jumps here: Newmark's acceleration must match it.
        self.refresh_acceleration();
    }

    fn retune_controller(&mut self) -> Result<()> {
        if let Some(c) = self.controller.as_mut() {
            let e = self.design_error;
            let law_model = law_model(&self.design_modal, &self.modal);
            c.design(law_model, self.lambda * e.lambda, self.t0 * e.t0)?;
        }
        self.design_observer()?;
        self.update_time_step()?;
        self.refresh_acceleration();
        Ok(())
    }

    /// The controller's command at the current state, before saturation (zeros without one),
    /// whether or not it is switched on: what it would ask of the actuator.
    pub fn commanded_voltages(&mut self, out: &mut [f64]) {
        out.iter_mut().for_each(|v| *v = 0.0);
        if let Some(c) = self.controller.as_mut() {
            let law_model = law_model(&self.design_modal, &self.modal);
            c.voltages(law_model, &self.eta, &self.vel, out);
        }
    }

    /// (Re)designs the observer on the controller's model at the design lambda and T0,
    /// keeping its estimate.
    fn design_observer(&mut self) -> Result<()> {
        if self.observer_settings.kind == ObserverKind::None {
            return Ok(());
        }
        let e = self.design_error;
        let (lambda, t0) = (self.lambda * e.lambda, self.t0 * e.t0);
        let law_model = law_model(&self.design_modal, &self.modal);
        match self.observer.as_mut() {
            Some(o) => o.redesign(law_model, lambda, t0, &self.observer_settings)?,
            None => {
                self.observer =
                    StateObserver::design(law_model, lambda, t0, &self.observer_settings)?
                        .map(Box::new)
            }
        }
        Ok(())
    }

    /// The observer in use (None: the controller reads the exact state).
    pub fn observer(&self) -> Option<&StateObserver> {
        self.observer.as_deref()
    }

    pub fn observer_kind(&self) -> ObserverKind {
        self.observer_settings.kind
    }

    /// The observer's estimate [eta; eta'] at the latest reading: what the controller acted on
    /// (held until the next reading).
    pub fn estimate(&self) -> Option<&[f64]> {
        self.observer
            .as_ref()
            .map(|_| self.estimate_scratch.as_slice())
    }

    /// The estimated w/h at the observation point (at the latest reading).
    pub fn estimated_w_over_h(&self) -> Option<f64> {
        let n = self.modal.n;
        self.estimate().map(|x| self.observed(&x[..n]))
    }

    /// Readings taken since the start, and the observer's error in w/h at the observation
    /// point at the latest one (estimate after that reading minus the truth at that instant).
    pub fn estimation_error(&self) -> Option<(u64, f64)> {
        self.observer
            .as_ref()
            .map(|_| (self.readings_taken, self.reading_error_w_over_h))
    }

    /// The sensors' latest readings, noise included (w/h or strain, as in `[[sensors]]`).
    pub fn readings(&self) -> &[f64] {
        &self.readings
    }

    /// Sensors are read (or the digital controller samples) on the sample grid now.
    fn sampling(&self) -> bool {
        self.controller_on() || self.observer.is_some()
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
        self.next_sample_tau = 0.0;
        self.held.iter_mut().for_each(|v| *v = 0.0);
        if let Some(o) = self.observer.as_mut() {
            o.reset();
        }
        self.estimate_scratch.iter_mut().for_each(|v| *v = 0.0);
        self.noise.restart();
        self.perturb(initial_w_over_h);
    }

    /// Voltages and acceleration at the current state; the adaptive integrator starts over
    /// from it (whatever called this changed the state or the equations).
    fn refresh_acceleration(&mut self) {
        if let Some(d) = self.dopri.as_mut() {
            d.restart = true;
        }
        self.refresh_voltages();
        let mut acc = std::mem::take(&mut self.acc);
        let (eta, vel) = (std::mem::take(&mut self.eta), std::mem::take(&mut self.vel));
        self.rate(&eta, &vel, &mut acc);
        self.eta = eta;
        self.vel = vel;
        self.acc = acc;
    }

    /// `voltages` for the current state: the continuous law, or the held sample.
    fn refresh_voltages(&mut self) {
        let (eta, vel) = (std::mem::take(&mut self.eta), std::mem::take(&mut self.vel));
        self.evaluate_acting(&eta, &vel);
        self.eta = eta;
        self.vel = vel;
        self.voltages.copy_from_slice(&self.acting);
    }

    /// Fills `acting` with what the actuator receives at (eta, eta'): zero while off, the
    /// saturated continuous law, or the held sample.
    fn evaluate_acting(&mut self, eta: &[f64], vel: &[f64]) {
        if !self.controller_on {
            self.acting.iter_mut().for_each(|v| *v = 0.0);
            return;
        }
        let Some(c) = self.controller.as_mut() else {
            self.acting.iter_mut().for_each(|v| *v = 0.0);
            return;
        };
        match self.timing {
            ControlTiming::Continuous => {
                let law_model = law_model(&self.design_modal, &self.modal);
                c.voltages(law_model, eta, vel, &mut self.acting);
                saturate(&mut self.acting, self.v_max);
            }
            ControlTiming::Sampled { .. } => self.acting.copy_from_slice(&self.held),
        }
    }

    /// sum_c V_c (kgv_c eta)_i: the stiffness of one-face actuators' in-plane push.
    fn actuation_stiffness(&self, i: usize, eta: &[f64]) -> f64 {
        let n = eta.len();
        self.kgv
            .iter()
            .zip(&self.acting)
            .filter(|(_, v)| **v != 0.0)
            .map(|(k, v)| v * (0..n).map(|j| k[i * n + j] * eta[j]).sum::<f64>())
            .sum()
    }

    /// eta'' = -C eta' - (K + sum_c V_c K_GV,c) eta - f(eta) + load + B V(eta, eta').
    fn rate(&mut self, eta: &[f64], vel: &[f64], out: &mut [f64]) {
        let n = self.modal.n;
        self.evaluate_acting(eta, vel);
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
        if self.acting.iter().any(|v| *v != 0.0) {
            for i in 0..n {
                let mut s = -self.actuation_stiffness(i, eta);
                for (ch, v) in self.acting.iter().enumerate() {
                    s += self.modal.input[(i, ch)] * v;
                }
                out[i] += s;
            }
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

    /// A digital controller samples the state when a sample is due.
    fn sample_if_due(&mut self) {
        let ControlTiming::Sampled { period_tau } = self.timing else {
            return;
        };
        if !self.sampling() || self.tau + 1e-9 * self.dt < self.next_sample_tau {
            return;
        }
        let acting = self.controller_on();
        let law_model = law_model(&self.design_modal, &self.modal);
        if let Some(observer) = self.observer.as_mut() {
            self.readings.copy_from_slice(
                (&self.modal.sensors * nalgebra::DVector::from_column_slice(&self.eta)).as_slice(),
            );
            for (y, sigma) in self.readings.iter_mut().zip(&self.modal.sensor_noise) {
                if *sigma > 0.0 {
                    *y += sigma * self.noise.normal();
                }
            }
            observer.correct(&self.readings);
            self.estimate_scratch.copy_from_slice(observer.estimate());
            self.held.iter_mut().for_each(|v| *v = 0.0);
            if let (true, Some(c)) = (acting, self.controller.as_mut()) {
                let n = self.modal.n;
                let (eta, vel) = self.estimate_scratch.split_at(n);
                c.voltages(law_model, eta, vel, &mut self.held);
                saturate(&mut self.held, self.v_max);
            }
            observer.predict(law_model, &self.held);
        } else if let Some(c) = self.controller.as_mut() {
            c.voltages(law_model, &self.eta, &self.vel, &mut self.held);
            saturate(&mut self.held, self.v_max);
        }
        if self.observer.is_some() {
            let n = self.modal.n;
            self.reading_error_w_over_h =
                self.observed(&self.estimate_scratch[..n]) - self.observed(&self.eta);
            self.readings_taken += 1;
        }
        while self.next_sample_tau <= self.tau + 1e-9 * self.dt {
            self.next_sample_tau += period_tau;
        }
        // The held voltage acts over the coming steps from their start: Newmark's acceleration
        // at the start of the step must carry it (a zero-order hold, integrated as one).
        self.refresh_acceleration();
    }

    /// One step of the integrator.
    pub fn step(&mut self) -> Result<()> {
        self.sample_if_due();
        match self.integrator {
            IntegratorKind::Newmark => self.newmark_step()?,
            IntegratorKind::Rk4 => self.rk4_step(),
            IntegratorKind::Adaptive => self.adaptive_step()?,
        }
        self.tau += self.dt;
        self.steps += 1;
        flush_tiny(&mut self.eta);
        flush_tiny(&mut self.vel);
        flush_tiny(&mut self.acc);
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
        self.refresh_voltages();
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

    /// The right-hand side of the first-order system y = [eta, eta'] into `out`.
    fn first_order_rate(&mut self, y: &[f64], out: &mut [f64]) {
        let n = self.modal.n;
        let (eta, vel) = y.split_at(n);
        let (d_eta, d_vel) = out.split_at_mut(n);
        d_eta.copy_from_slice(vel);
        self.rate(eta, vel, d_vel);
    }

    /// Advances the output grid by one interval: Dormand-Prince steps of the size its error
    /// control picks (ahead of the grid, a sampled controller's next sample instant being a
    /// step boundary), then the dense output at the grid point.
    fn adaptive_step(&mut self) -> Result<()> {
        let Some(mut d) = self.dopri.take() else {
            return Err(PanelError::numerical(
                "adaptive step",
                "the integrator has no state",
            ));
        };
        let n = self.modal.n;
        let target = self.tau + self.dt;
        if d.restart {
            d.restart = false;
            d.tau = self.tau;
            d.y[..n].copy_from_slice(&self.eta);
            d.y[n..].copy_from_slice(&self.vel);
            let mut k1 = std::mem::take(&mut d.k[0]);
            let y = std::mem::take(&mut d.y);
            self.first_order_rate(&y, &mut k1);
            d.y = y;
            d.k[0] = k1;
            d.h_last = 0.0;
            if d.h <= 0.0 {
                d.h = self.dt;
            }
        }
        let limit = match self.timing {
            ControlTiming::Sampled { .. } if self.sampling() => self.next_sample_tau,
            _ => f64::INFINITY,
        };
        let min_step = ADAPTIVE_MIN_STEP_FRACTION * self.dt;
        let result = loop {
            if d.tau >= target - 1e-12 * self.dt {
                break Ok(());
            }
            let room = limit - d.tau;
            let clamped = room > min_step && d.h >= room;
            let h = if clamped { room } else { d.h };
            for s in 2..=7 {
                d.stage_point(s, h);
                let mut k = std::mem::take(&mut d.k[s - 1]);
                let y_stage = std::mem::take(&mut d.y_stage);
                self.first_order_rate(&y_stage, &mut k);
                d.y_stage = y_stage;
                d.k[s - 1] = k;
            }
            std::mem::swap(&mut d.y_new, &mut d.y_stage);
            let err = d.error_norm(h, 2);
            if err <= 1.0 {
                let grow = d.shrink_factor(err);
                let rejected_before = d.last_rejected;
                d.last_rejected = false;
                d.accept(h, err);
                flush_tiny(&mut d.y);
                flush_tiny(&mut d.k[0]);
                let next = h / grow;
                d.h = if rejected_before { next.min(h) } else { next };
                if clamped {
                    // A clamped step says nothing about the step the tolerance allows.
                    d.h = d.h.max(room);
                }
            } else {
                d.stats.rejected += 1;
                d.h = h / Dopri::reject_factor(err);
                // The step after a rejection may not grow.
                d.last_rejected = true;
                if d.h < min_step {
                    break Err(format!(
                        "the adaptive step fell below {min_step:.3e} tau (error norm {err:.3e}) at tau = {:.6}",
                        d.tau
                    ));
                }
            }
        };
        if let Err(reason) = result {
            self.dopri = Some(d);
            return Err(self.diverged(reason));
        }
        let mut state = std::mem::take(&mut d.y_stage);
        if (d.tau - target).abs() <= 1e-12 * self.dt || d.h_last <= 0.0 {
            state.copy_from_slice(&d.y);
        } else {
            d.interpolate(target, &mut state);
        }
        self.eta.copy_from_slice(&state[..n]);
        self.vel.copy_from_slice(&state[n..]);
        d.y_stage = state;
        self.dopri = Some(d);
        Ok(())
    }

    fn rk4_step(&mut self) {
        let n = self.modal.n;
        let h = self.dt;
        let [k1v, k1a, k2v, k2a, k3v, k3a, k4a, xe, xv] = std::mem::take(&mut self.stage);
        let (mut k1v, mut k1a, mut k2v, mut k2a, mut k3v, mut k3a, mut k4a, mut xe, mut xv) =
            (k1v, k1a, k2v, k2a, k3v, k3a, k4a, xe, xv);
        let (eta, vel) = (std::mem::take(&mut self.eta), std::mem::take(&mut self.vel));
        k1v.copy_from_slice(&vel);
        self.rate(&eta, &vel, &mut k1a);
        for i in 0..n {
            xe[i] = eta[i] + 0.5 * h * k1v[i];
            xv[i] = vel[i] + 0.5 * h * k1a[i];
        }
        k2v.copy_from_slice(&xv);
        self.rate(&xe, &xv, &mut k2a);
        for i in 0..n {
            xe[i] = eta[i] + 0.5 * h * k2v[i];
            xv[i] = vel[i] + 0.5 * h * k2a[i];
        }
        k3v.copy_from_slice(&xv);
        self.rate(&xe, &xv, &mut k3a);
        for i in 0..n {
            xe[i] = eta[i] + h * k3v[i];
            xv[i] = vel[i] + h * k3a[i];
        }
        // k4v = xv
        self.rate(&xe, &xv, &mut k4a);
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
        let mut converged = false;
        for iteration in 0..NEWTON_MAX_ITERATIONS {
            for j in 0..n {
                new_vel[j] = self.vel[j] + 0.5 * h * (self.acc[j] + a0 * (new_eta[j] - pred[j]));
            }
            let refresh = if iteration == 0 {
                !self.jacobian_fresh_enough()
            } else {
                iteration % TANGENT_REFRESH == 0
            };
            if refresh {
                if !self.refactor_jacobian(&new_eta, &new_vel, a0, a1) {
                    if iteration == 0 {
                        self.newmark = [pred, new_eta, new_vel, new_acc, delta];
                        return Err(self.diverged("singular Newmark iteration matrix".into()));
                    }
                    break;
                }
            } else {
                self.modal
                    .cubic
                    .force(&new_eta, &mut self.f, &mut self.work);
                self.force_evaluations += 1;
            }
            if iteration >= 3 {
                self.jacobian_age = usize::MAX;
            }
            self.evaluate_acting(&new_eta, &new_vel);
            let mut scale = 0.0f64;
            for i in 0..n {
                let mut r = a0 * (new_eta[i] - pred[i]) + self.f[i] - self.load[i]
                    + self.actuation_stiffness(i, &new_eta);
                for (ch, v) in self.acting.iter().enumerate() {
                    r -= self.modal.input[(i, ch)] * v;
                }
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

    /// Tangent and force at eta; Jacobian 4/h^2 I + 2/h C + K + K_t(eta) - B dV/d eta_new,
    /// factorised. A continuous controller's slope (eta' follows eta_new with slope 2/h) is
    /// taken by forward differences, so any law (and its saturation) enters the same way.
    fn refactor_jacobian(&mut self, eta: &[f64], vel: &[f64], a0: f64, a1: f64) -> bool {
        let n = self.modal.n;
        self.modal
            .cubic
            .force_and_tangent(eta, &mut self.f, &mut self.tangent, &mut self.work);
        self.force_evaluations += 1;
        for i in 0..n {
            for j in 0..n {
                self.jac[i * n + j] =
                    self.k[i * n + j] + a1 * self.c[i * n + j] + self.tangent[i * n + j];
            }
            self.jac[i * n + i] += a0;
        }
        if !self.kgv.is_empty() {
            self.evaluate_acting(eta, vel);
            for (k, v) in self.kgv.iter().zip(&self.acting) {
                for (j, kv) in self.jac.iter_mut().zip(k) {
                    *j += v * kv;
                }
            }
        }
        if self.controller_on() && self.timing == ControlTiming::Continuous {
            let m = self.modal.channels();
            self.evaluate_acting(eta, vel);
            let [mut base, mut e, mut v] = std::mem::take(&mut self.slope);
            base.copy_from_slice(&self.acting);
            e.copy_from_slice(eta);
            v.copy_from_slice(vel);
            for j in 0..n {
                let step = 1e-7 * eta[j].abs().max(1.0);
                e[j] += step;
                v[j] += a1 * step;
                self.evaluate_acting(&e, &v);
                e[j] = eta[j];
                v[j] = vel[j];
                for i in 0..n {
                    let mut d = 0.0;
                    for ch in 0..m {
                        d += self.modal.input[(i, ch)] * (self.acting[ch] - base[ch]);
                    }
                    self.jac[i * n + j] -= d / step;
                }
            }
            self.slope = [base, e, v];
        }
        self.jacobian_age = 0;
        lu_in_place(&mut self.jac, &mut self.pivots, n)
    }
}
