//! Time integration of the reduced nonlinear model (Eq. 12) in tau, and the simulation API
//! that every front end shares: step, read the observation-point deflection, change lambda and
//! T0 or the controller while running, and stop with a typed error when a run diverges.
//!
//! Control is continuous by default: the saturated voltages are evaluated wherever the
//! integrator evaluates the equations of motion (every RK4 stage, every Newton iterate of
//! Newmark). With `control.sample_rate_hz` > 0 the controller is digital: it samples the state
//! at that rate and holds its voltages in between.

mod adaptive;
mod control_loop;
mod equations;
mod estimator;
mod newmark;
mod plant;
mod rk4;
#[cfg(target_arch = "x86_64")]
mod rk4_fixed;

use nalgebra::{Complex, DMatrix};

use crate::case::{ClosedLoopStep, IntegratorKind, ObserverKind};
use crate::control::Controller;
use crate::dopri::{AdaptiveStats, Dopri};
use crate::error::{PanelError, Result};
use crate::modal::ModalModel;
use crate::observer::{ObserverSettings, StateObserver};
use crate::sensing::SeededNoise;

use control_loop::{law_model, law_voltages, saturate, ControlLoop, LawModel};
use equations::{Equations, State};
use estimator::Estimator;
use newmark::Newmark;
use plant::Plant;
use rk4::Rk4;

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
/// State components smaller than this (eta and its rates are of order one in a limit cycle)
/// are set to zero after each step: a decayed state would otherwise reach subnormal numbers,
/// on which every operation is many times slower.
pub const FLUSH_TO_ZERO_BELOW: f64 = 1e-60;
pub(crate) fn flatten(m: &DMatrix<f64>) -> Vec<f64> {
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

/// The integrator and its own scratch.
#[derive(Debug, Clone)]
enum Method {
    Newmark(Newmark),
    Rk4(Rk4),
    Adaptive(Box<Dopri>),
}

impl Method {
    fn kind(&self) -> IntegratorKind {
        match self {
            Method::Newmark(_) => IntegratorKind::Newmark,
            Method::Rk4(_) => IntegratorKind::Rk4,
            Method::Adaptive(_) => IntegratorKind::Adaptive,
        }
    }

    /// The operators or the step changed: the implicit method refactors its Jacobian.
    fn invalidate_tangent(&mut self) {
        if let Method::Newmark(n) = self {
            n.invalidate();
        }
    }
}

/// A running simulation of one reduced model: the plant closed by the control loop
/// ([`Equations`]), the state, the integrator with its scratch, and the estimator. Clone
/// forks it (the note's experiment runs forks from several switch-on phases).
#[derive(Clone)]
pub struct Simulation {
    eqs: Equations,
    state: State,
    method: Method,
    estimator: Estimator,
    dt: f64,
    /// The step follows the model instead of the case's dt_tau.
    dt_auto: bool,
    /// The derived steps [open loop, closed loop] (equal without a controller): the step in
    /// use follows the loop, so the open-loop phase before a switch-on is not integrated at
    /// the step the faster closed-loop poles need.
    derived_steps: [f64; 2],
    closed_loop_step: ClosedLoopStep,
    divergence_w_over_h: f64,
}

/// Settings of a simulation that do not belong to the model.
#[derive(Debug, Clone)]
pub struct SimulationOptions {
    pub integrator: IntegratorKind,
    /// 0 derives the step from the linear model: from the open loop, and from the closed loop
    /// too while an installed controller is switched on.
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
    /// The closed loop's part in the default step.
    pub closed_loop_step: ClosedLoopStep,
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
    /// The options of a run specification.
    pub fn from_run(run: &crate::case::RunSpec) -> SimulationOptions {
        let crate::case::RunSpec {
            point,
            control,
            simulation,
        } = run;
        SimulationOptions {
            integrator: simulation.integrator,
            dt_tau: simulation.dt_tau,
            lambda: point.lambda,
            t0: point.t0,
            initial_w_over_h: simulation.initial_w_over_h,
            divergence_w_over_h: simulation.divergence_w_over_h,
            v_max: control.v_max,
            sample_rate_hz: control.sample_rate_hz,
            rtol: simulation.rtol,
            closed_loop_step: simulation.closed_loop_step,
            design_error: control.design_error,
            observer: control.observer,
            process_noise: control.process_noise,
            seed: simulation.seed,
        }
    }
}

/// The roots of one linear state matrix that the step rule reads (omega0 units).
struct StepRoots {
    /// The largest modulus: the fastest root.
    rho: f64,
    /// The least-damped root (of those with the largest real part, the fastest).
    least_damped: Complex<f64>,
    /// Its frequency, or `fallback_omega` where it does not oscillate.
    reference: f64,
}

impl StepRoots {
    fn of(a: &DMatrix<f64>, fallback_omega: f64) -> Result<StepRoots> {
        let eig = crate::flutter::eigenvalues(a, "time step")?;
        let rho = eig.iter().map(|z| z.norm()).fold(0.0, f64::max).max(1e-6);
        let top = eig.iter().map(|z| z.re).fold(f64::NEG_INFINITY, f64::max);
        let least_damped = eig.iter().filter(|z| z.re >= top - 1e-6 * rho).fold(
            Complex::new(top, 0.0),
            |best, z| {
                if z.im.abs() > best.im.abs() {
                    *z
                } else {
                    best
                }
            },
        );
        let reference = if least_damped.im.abs() > 1e-3 * rho {
            least_damped.im.abs()
        } else {
            fallback_omega
        };
        Ok(StepRoots {
            rho,
            least_damped,
            reference,
        })
    }

    /// `per_period` steps a period of the least-damped root.
    fn resolving(&self, per_period: f64) -> f64 {
        2.0 * std::f64::consts::PI / self.reference / per_period
    }

    /// `per_shortest_period` steps a period of the fastest root (None: no bound).
    fn stable(&self, per_shortest_period: Option<f64>) -> f64 {
        per_shortest_period.map_or(f64::INFINITY, |k| 2.0 * std::f64::consts::PI / self.rho / k)
    }
}

/// How far the decay rate the integrator gives the closed loop's least-damped root may be
/// from its own before the step must resolve that root (`least-damped-if-slow`).
pub const CLOSED_LOOP_DECAY_TOLERANCE: f64 = 0.1;

/// Whether RK4 at step `h` (tau) decays the linear mode e^{z tau} (z in omega0 units,
/// Re z < 0) at a rate within `CLOSED_LOOP_DECAY_TOLERANCE` of its own; its amplification
/// is the fourth-order Taylor polynomial of e^{z h}. Only RK4 asks: Newmark's 80 steps a
/// period are for its phase error, which a decay rate does not see, so it always resolves.
fn rk4_decays_as_itself(z: Complex<f64>, h: f64) -> bool {
    if !(z.re < 0.0 && h.is_finite() && h > 0.0) {
        return false;
    }
    let zh = z * h;
    let one = Complex::new(1.0, 0.0);
    let amplification = one + zh * (one + zh / 2.0 * (one + zh / 3.0 * (one + zh / 4.0)));
    let rate = amplification.norm().ln() / h;
    (rate - z.re).abs() <= CLOSED_LOOP_DECAY_TOLERANCE * z.re.abs()
}

/// The default step at (lambda, T0): `STEPS_PER_REFERENCE_PERIOD` (Newmark) or
/// `STEPS_PER_REFERENCE_PERIOD_RK4` per period of the least-damped root, and at least
/// `STEPS_PER_SHORTEST_PERIOD` per period of the fastest one, for the open loop and, when
/// `closed_loop` is given, for that closed-loop state matrix too (the smaller step wins;
/// `closed_loop_step` says whether the closed loop's least-damped root counts). For the
/// adaptive integrator it is the output interval,
/// `OUTPUTS_PER_REFERENCE_PERIOD_ADAPTIVE` per period of the least-damped root.
pub fn default_time_step(
    modal: &ModalModel,
    integrator: IntegratorKind,
    lambda: f64,
    t0: f64,
    closed_loop: Option<&DMatrix<f64>>,
    closed_loop_step: ClosedLoopStep,
) -> Result<f64> {
    let [open, closed] =
        default_time_steps(modal, integrator, lambda, t0, closed_loop, closed_loop_step)?;
    Ok(open.min(closed))
}

/// [`default_time_step`] of the open loop alone and of the open and closed loops together
/// (equal without `closed_loop`), from one eigen-decomposition of each matrix.
fn default_time_steps(
    modal: &ModalModel,
    integrator: IntegratorKind,
    lambda: f64,
    t0: f64,
    closed_loop: Option<&DMatrix<f64>>,
    closed_loop_step: ClosedLoopStep,
) -> Result<[f64; 2]> {
    let (per_period, shortest) = match integrator {
        IntegratorKind::Newmark => (STEPS_PER_REFERENCE_PERIOD, Some(STEPS_PER_SHORTEST_PERIOD)),
        IntegratorKind::Rk4 => (
            STEPS_PER_REFERENCE_PERIOD_RK4,
            Some(STEPS_PER_SHORTEST_PERIOD),
        ),
        IntegratorKind::Adaptive => (OUTPUTS_PER_REFERENCE_PERIOD_ADAPTIVE, None),
    };
    let fallback = modal.omega2[0].sqrt();
    let open_roots = StepRoots::of(&modal.state_matrix(lambda, t0), fallback)?;
    let open = open_roots
        .resolving(per_period)
        .min(open_roots.stable(shortest));
    let Some(a) = closed_loop else {
        return Ok([open; 2]);
    };
    let roots = StepRoots::of(a, fallback)?;
    let stable = open.min(roots.stable(shortest));
    let resolved = stable.min(roots.resolving(per_period));
    // Under LQR the closed loop's least-damped root is often a fast mode the controller
    // leaves (about 160 omega0 in the default basis), which decays within a tau or two
    // whether or not the step resolves it; a spilled-over mode on a larger plant instead
    // sits near zero damping, and a step that does not resolve it damps it numerically.
    let closed = match (integrator, closed_loop_step.resolved(integrator)) {
        (IntegratorKind::Adaptive, _) | (_, ClosedLoopStep::LeastDampedRoot) => resolved,
        (_, ClosedLoopStep::FastestRoot) => stable,
        (IntegratorKind::Rk4, ClosedLoopStep::LeastDampedIfSlow | ClosedLoopStep::Integrator)
            if rk4_decays_as_itself(roots.least_damped, stable) =>
        {
            stable
        }
        (_, ClosedLoopStep::LeastDampedIfSlow | ClosedLoopStep::Integrator) => resolved,
    };
    Ok([open, closed])
}

/// w/h at the observation point of a model's modal values.
fn observed(modal: &ModalModel, values: &[f64]) -> f64 {
    modal
        .observation
        .iter()
        .zip(values)
        .map(|(o, e)| o * e)
        .sum()
}

/// RK4's whole step for the small bases where it is built (x86_64 with AVX2 and FMA); false
/// (nothing changed) elsewhere, for `Rk4::step`.
fn whole_rk4_step(eqs: &mut Equations, state: &mut State, h: f64) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        rk4_fixed::step(eqs, state, h)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = (eqs, state, h);
        false
    }
}

pub(crate) fn flush_tiny(values: &mut [f64]) {
    for v in values {
        if v.abs() < FLUSH_TO_ZERO_BELOW {
            *v = 0.0;
        }
    }
}

impl Simulation {
    /// A simulation whose controller (if any) is designed on the plant's own basis.
    pub fn new(modal: ModalModel, options: &SimulationOptions) -> Result<Simulation> {
        Simulation::with_design_model(modal, None, options)
    }

    /// A simulation of the plant `modal` whose controller and observer are designed on
    /// `design` (its own basis, `control.design_basis`; None: the plant's basis).
    pub fn with_design_model(
        modal: ModalModel,
        design: Option<&crate::design_model::DesignModel>,
        options: &SimulationOptions,
    ) -> Result<Simulation> {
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
        let method = match options.integrator {
            IntegratorKind::Adaptive => {
                crate::case::check_rtol(options.rtol)?;
                Method::Adaptive(Box::new(Dopri::new(options.rtol, 2 * n)))
            }
            IntegratorKind::Rk4 => Method::Rk4(Rk4::new(n)),
            IntegratorKind::Newmark => Method::Newmark(Newmark::new(n, m)),
        };
        let control = ControlLoop {
            controller: None,
            on: false,
            timing,
            next_sample_tau: 0.0,
            v_max: options.v_max,
            voltages: vec![0.0; m],
            held: vec![0.0; m],
            acting: vec![0.0; m],
            design: match design {
                Some(d) => Some(Box::new(LawModel::new(
                    d.modal.with_design_error(&options.design_error),
                    Some(d.projection.clone()),
                ))),
                None => (!options.design_error.is_exact()).then(|| {
                    Box::new(LawModel::new(
                        modal.with_design_error(&options.design_error),
                        None,
                    ))
                }),
            },
            design_error: options.design_error,
        };
        let estimator = Estimator {
            observer: None,
            settings: ObserverSettings {
                kind: options.observer,
                process_noise: options.process_noise,
                period_tau,
            },
            readings: vec![0.0; modal.sensors.nrows()],
            noise: SeededNoise::new(options.seed),
            estimate: vec![0.0; 2 * law_model(&control.design, &modal).n],
            readings_taken: 0,
            reading_error_w_over_h: 0.0,
        };
        let mut sim = Simulation {
            eqs: Equations {
                plant: Plant::new(modal, options.lambda, options.t0),
                control,
            },
            state: State {
                eta: vec![0.0; n],
                vel: vec![0.0; n],
                acc: vec![0.0; n],
                tau: 0.0,
                steps: 0,
            },
            method,
            estimator,
            dt: options.dt_tau,
            dt_auto: options.dt_tau <= 0.0,
            derived_steps: [options.dt_tau; 2],
            closed_loop_step: options.closed_loop_step,
            divergence_w_over_h: options.divergence_w_over_h,
        };
        sim.design_observer()?;
        sim.update_time_step()?;
        sim.perturb(options.initial_w_over_h);
        Ok(sim)
    }

    fn update_operators(&mut self) {
        self.method.invalidate_tangent();
        self.eqs.plant.update_operators();
    }

    /// The linearised closed loop A + B G of the installed controller (None without one).
    pub fn closed_loop_matrix(&mut self) -> Option<DMatrix<f64>> {
        let (plant, control) = (&self.eqs.plant, &mut self.eqs.control);
        let c = control.controller.as_mut()?;
        // The law as the controller evaluates it (on its own model), closing the true plant.
        let law_model = law_model(&control.design, &plant.modal);
        let gain = crate::control::linearised_gain(c.as_mut(), law_model);
        let gain = match control
            .design
            .as_deref()
            .and_then(|d| d.projection.as_ref())
        {
            Some(p) => crate::design_model::gain_on_plant(p, &gain),
            None => gain,
        };
        Some(crate::control::closed_loop_matrix(
            &plant.modal,
            plant.lambda,
            plant.t0,
            &gain,
        ))
    }

    /// Largest real part of the linearised loop (closed with the installed controller, open
    /// without one), omega0 units; no saturation.
    pub fn linear_growth_rate(&mut self) -> Result<f64> {
        match self.closed_loop_matrix() {
            Some(a) => crate::control::growth_rate(&a, "linearised closed loop"),
            None => crate::control::growth_rate(
                &self
                    .eqs
                    .plant
                    .modal
                    .state_matrix(self.eqs.plant.lambda, self.eqs.plant.t0),
                "open loop",
            ),
        }
    }

    /// Re-derives the default steps (when the case does not fix them) for the current lambda,
    /// T0 and installed controller, and takes the one of the loop as it is now (switched on or
    /// not); a sampled controller's period is a whole number of steps.
    fn update_time_step(&mut self) -> Result<()> {
        if !self.dt_auto {
            return Ok(());
        }
        let closed = self.closed_loop_matrix();
        let plant = &self.eqs.plant;
        let kind = self.method.kind();
        let mut steps = default_time_steps(
            &plant.modal,
            kind,
            plant.lambda,
            plant.t0,
            closed.as_ref(),
            self.closed_loop_step,
        )?;
        if let ControlTiming::Sampled { period_tau } = self.eqs.control.timing {
            for dt in &mut steps {
                *dt = period_tau / (period_tau / *dt).ceil().max(1.0);
            }
        }
        self.derived_steps = steps;
        self.select_time_step();
        Ok(())
    }

    /// The derived step of the loop as it is now: closed-loop once the controller is on.
    fn select_time_step(&mut self) {
        if !self.dt_auto {
            return;
        }
        let dt = self.derived_steps[usize::from(self.controller_on())];
        if dt != self.dt {
            self.dt = dt;
            self.method.invalidate_tangent();
        }
    }

    pub fn modal(&self) -> &ModalModel {
        &self.eqs.plant.modal
    }

    pub fn dt(&self) -> f64 {
        self.dt
    }

    pub fn timing(&self) -> ControlTiming {
        self.eqs.control.timing
    }

    pub fn tau(&self) -> f64 {
        self.state.tau
    }

    /// Steps on the output grid (for the fixed-step integrators, the steps taken).
    pub fn steps(&self) -> u64 {
        self.state.steps
    }

    /// The adaptive integrator's accepted and rejected steps (None for a fixed-step one).
    pub fn adaptive_stats(&self) -> Option<AdaptiveStats> {
        match &self.method {
            Method::Adaptive(d) => Some(d.stats),
            _ => None,
        }
    }

    /// Evaluations of the nonlinear modal force since the start: right-hand sides of the
    /// explicit integrators, residuals and tangents of Newmark's Newton iterations.
    pub fn force_evaluations(&self) -> u64 {
        self.eqs.plant.force_evaluations
    }

    pub fn integrator(&self) -> IntegratorKind {
        self.method.kind()
    }

    pub fn lambda(&self) -> f64 {
        self.eqs.plant.lambda
    }

    pub fn t0(&self) -> f64 {
        self.eqs.plant.t0
    }

    pub fn eta(&self) -> &[f64] {
        &self.state.eta
    }

    pub fn eta_dot(&self) -> &[f64] {
        &self.state.vel
    }

    /// The voltage of largest magnitude over the channels at the current state (after
    /// saturation), V; 0 without actuator.
    pub fn voltage(&self) -> f64 {
        self.eqs
            .control
            .voltages
            .iter()
            .copied()
            .fold(0.0, |a: f64, v| if v.abs() > a.abs() { v } else { a })
    }

    /// What each channel receives at the current state (after saturation), V.
    pub fn voltages(&self) -> &[f64] {
        &self.eqs.control.voltages
    }

    pub fn v_max(&self) -> f64 {
        self.eqs.control.v_max
    }

    pub fn controller_on(&self) -> bool {
        self.eqs.control.controller_on()
    }

    /// A controller is installed (it acts once switched on).
    pub fn has_controller(&self) -> bool {
        self.eqs.control.controller.is_some()
    }

    /// w/h at the observation point.
    pub fn w_over_h(&self) -> f64 {
        self.eqs.plant.observed(&self.state.eta)
    }

    /// d(w/h)/dtau at the observation point.
    pub fn w_dot_over_h(&self) -> f64 {
        self.eqs.plant.observed(&self.state.vel)
    }

    pub fn sample(&self) -> Sample {
        Sample {
            tau: self.state.tau,
            w_over_h: self.w_over_h(),
            voltage: self.voltage(),
            eta: self.state.eta.clone(),
            eta_dot: self.state.vel.clone(),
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
        self.eqs.plant.lambda = lambda;
        self.update_operators();
        self.retune_controller()
    }

    pub fn set_t0(&mut self, t0: f64) -> Result<()> {
        if !t0.is_finite() {
            return Err(PanelError::field("thermal.t0", t0, "a finite number"));
        }
        self.eqs.plant.t0 = t0;
        self.update_operators();
        self.refresh_acceleration();
        self.retune_controller()
    }

    pub fn set_v_max(&mut self, v_max: f64) -> Result<()> {
        if !(v_max.is_finite() && v_max > 0.0) {
            return Err(PanelError::field("V_max", v_max, "a finite number > 0"));
        }
        self.eqs.control.v_max = v_max;
        self.refresh_acceleration();
        Ok(())
    }

    /// Installs a controller (designed at the current lambda and T0); it acts once switched
    /// on. While it is on, the default step also follows the closed-loop poles
    /// (`simulation.closed_loop_step`).
    pub fn set_controller(&mut self, controller: Option<Box<dyn Controller>>) -> Result<()> {
        self.eqs.control.controller = controller;
        self.retune_controller()
    }

    pub fn switch_controller(&mut self, on: bool) {
        let was_on = self.controller_on();
        self.eqs.control.on = on;
        if !self.controller_on() {
            self.eqs.control.held.iter_mut().for_each(|v| *v = 0.0);
        }
        self.select_time_step();
        // With an observer the sensors are read on a fixed grid: the controller acts from
        // the next reading.
        if self.controller_on() && !was_on && self.estimator.observer.is_none() {
            // A digital controller takes its first sample when it comes on.
            self.eqs.control.next_sample_tau = self.state.tau;
            self.sample_if_due();
        }
        // The voltage jumps here: Newmark's acceleration must match it.
        self.refresh_acceleration();
    }

    fn retune_controller(&mut self) -> Result<()> {
        let (plant, control) = (&self.eqs.plant, &mut self.eqs.control);
        if let Some(c) = control.controller.as_mut() {
            let e = control.design_error;
            let law_model = law_model(&control.design, &plant.modal);
            c.design(law_model, plant.lambda * e.lambda, plant.t0 * e.t0)?;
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
        let (plant, control) = (&self.eqs.plant, &mut self.eqs.control);
        if let Some(c) = control.controller.as_mut() {
            law_voltages(
                c.as_mut(),
                &mut control.design,
                (&plant.modal, None),
                &self.state.eta,
                &self.state.vel,
                out,
            );
        }
    }

    /// (Re)designs the observer on the controller's model at the design lambda and T0,
    /// keeping its estimate.
    fn design_observer(&mut self) -> Result<()> {
        let estimator = &mut self.estimator;
        if estimator.settings.kind == ObserverKind::None {
            return Ok(());
        }
        let (plant, control) = (&self.eqs.plant, &self.eqs.control);
        let e = control.design_error;
        let (lambda, t0) = (plant.lambda * e.lambda, plant.t0 * e.t0);
        let law_model = law_model(&control.design, &plant.modal);
        match estimator.observer.as_mut() {
            Some(o) => o.redesign(law_model, lambda, t0, &estimator.settings)?,
            None => {
                estimator.observer =
                    StateObserver::design(law_model, lambda, t0, &estimator.settings)?.map(Box::new)
            }
        }
        Ok(())
    }

    /// The observer in use (None: the controller reads the exact state).
    pub fn observer(&self) -> Option<&StateObserver> {
        self.estimator.observer.as_deref()
    }

    pub fn observer_kind(&self) -> ObserverKind {
        self.estimator.settings.kind
    }

    /// The observer's estimate [eta; eta'] at the latest reading: what the controller acted on
    /// (held until the next reading).
    pub fn estimate(&self) -> Option<&[f64]> {
        self.estimator
            .observer
            .as_ref()
            .map(|_| self.estimator.estimate.as_slice())
    }

    /// The estimated w/h at the observation point (at the latest reading).
    pub fn estimated_w_over_h(&self) -> Option<f64> {
        let law_model = self.law_model();
        self.estimate()
            .map(|x| observed(law_model, &x[..law_model.n]))
    }

    /// The model the controller is designed on and evaluates its law with: its own basis
    /// (`control.design_basis`) and design errors, or the plant's model.
    pub fn law_model(&self) -> &ModalModel {
        law_model(&self.eqs.control.design, &self.eqs.plant.modal)
    }

    /// Modes of the simulated plant and of the controller's design model.
    pub fn plant_modes(&self) -> usize {
        self.eqs.plant.modal.n
    }

    pub fn design_modes(&self) -> usize {
        self.law_model().n
    }

    /// The controller works in a basis of its own (`control.design_basis`): its law sees the
    /// plant state projected on it.
    pub fn has_design_basis(&self) -> bool {
        self.eqs
            .control
            .design
            .as_ref()
            .is_some_and(|d| d.projection.is_some())
    }

    /// The modal energy at the current state outside the controller's design basis and in
    /// all: (E_outside, E_total), with E = (|eta'|^2 + eta^T K0 eta) / 2 in the plant's
    /// coordinates; (0, E_total) when the controller works in the plant's basis.
    pub fn energy_outside_design(&self) -> (f64, f64) {
        let plant = &self.eqs.plant.modal;
        let (eta, vel) = (&self.state.eta, &self.state.vel);
        match self
            .eqs
            .control
            .design
            .as_deref()
            .and_then(|d| d.projection.as_ref())
        {
            Some(p) => crate::design_model::energy_outside(p, &plant.k0, eta, vel),
            None => (
                0.0,
                crate::design_model::linear_modal_energy(&plant.k0, eta, vel),
            ),
        }
    }

    /// Readings taken since the start, and the observer's error in w/h at the observation
    /// point at the latest one (estimate after that reading minus the truth at that instant).
    pub fn estimation_error(&self) -> Option<(u64, f64)> {
        let e = &self.estimator;
        e.observer
            .as_ref()
            .map(|_| (e.readings_taken, e.reading_error_w_over_h))
    }

    /// The sensors' latest readings, noise included (w/h or strain, as in `[[sensors]]`).
    pub fn readings(&self) -> &[f64] {
        &self.estimator.readings
    }

    /// Sensors are read (or the digital controller samples) on the sample grid now.
    fn sampling(&self) -> bool {
        self.controller_on() || self.estimator.observer.is_some()
    }

    /// Adds a deflection of `w_over_h` at the observation point in the shape of the first mode.
    pub fn perturb(&mut self, w_over_h: f64) {
        let o = self.eqs.plant.modal.observation[0];
        let amp = if o.abs() > 1e-9 {
            w_over_h / o
        } else {
            w_over_h
        };
        self.state.eta[0] += amp;
        self.refresh_acceleration();
    }

    /// Puts the plant at the modal state (eta, eta') without moving the run's time (a twin
    /// displaced from a run, say): the acceleration and a continuous controller's voltages
    /// follow the new state; a sampled controller's held voltage and an observer's estimate
    /// stay as they were until the next sample.
    pub fn set_modal_state(&mut self, eta: &[f64], eta_dot: &[f64]) -> Result<()> {
        let n = self.state.eta.len();
        if eta.len() != n || eta_dot.len() != n {
            return Err(PanelError::field(
                "modal state",
                format!("{} coordinates and {} rates", eta.len(), eta_dot.len()),
                format!("{n} of each (the plant's modes)"),
            ));
        }
        self.state.eta.copy_from_slice(eta);
        self.state.vel.copy_from_slice(eta_dot);
        self.refresh_acceleration();
        Ok(())
    }

    /// Puts the panel back at rest.
    pub fn reset(&mut self, initial_w_over_h: f64) {
        self.state.eta.iter_mut().for_each(|v| *v = 0.0);
        self.state.vel.iter_mut().for_each(|v| *v = 0.0);
        self.state.tau = 0.0;
        self.state.steps = 0;
        self.eqs.control.next_sample_tau = 0.0;
        self.eqs.control.held.iter_mut().for_each(|v| *v = 0.0);
        self.estimator.reset();
        self.perturb(initial_w_over_h);
    }

    /// Voltages and acceleration at the current state; the adaptive integrator starts over
    /// from it (whatever called this changed the state or the equations).
    fn refresh_acceleration(&mut self) {
        if let Method::Adaptive(d) = &mut self.method {
            d.restart = true;
        }
        self.refresh_voltages();
        let state = &mut self.state;
        self.eqs.rate(&state.eta, &state.vel, &mut state.acc);
    }

    /// `voltages` for the current state: the continuous law, or the held sample.
    fn refresh_voltages(&mut self) {
        self.eqs.evaluate_acting(&self.state.eta, &self.state.vel);
        let control = &mut self.eqs.control;
        control.voltages.copy_from_slice(&control.acting);
    }

    /// Modal energy: kinetic + linear strain (symmetric part at lambda = 0) + cubic strain.
    pub fn energy(&mut self) -> f64 {
        let plant = &mut self.eqs.plant;
        let n = plant.modal.n;
        let ks = plant.modal.stiffness(0.0, plant.t0);
        let (eta, vel) = (&self.state.eta, &self.state.vel);
        let mut e = 0.0;
        for i in 0..n {
            e += 0.5 * vel[i] * vel[i];
            for j in 0..n {
                e += 0.5 * eta[i] * ks[(i, j)] * eta[j];
            }
        }
        e + plant.modal.cubic.energy(eta, &mut plant.work)
    }

    /// A digital controller samples the state when a sample is due.
    fn sample_if_due(&mut self) {
        let ControlTiming::Sampled { period_tau } = self.eqs.control.timing else {
            return;
        };
        if !self.sampling() || self.state.tau + 1e-9 * self.dt < self.eqs.control.next_sample_tau {
            return;
        }
        let acting = self.controller_on();
        let (plant, control) = (&self.eqs.plant, &mut self.eqs.control);
        let Estimator {
            observer,
            readings,
            noise,
            estimate,
            readings_taken,
            reading_error_w_over_h,
            ..
        } = &mut self.estimator;
        if let Some(observer) = observer.as_mut() {
            // The sensors read the true (plant) state; the observer and the law work in the
            // controller's own model.
            estimator::read_sensors(readings, noise, &plant.modal, &self.state.eta);
            observer.correct(readings);
            estimate.copy_from_slice(observer.estimate());
            control.held.iter_mut().for_each(|v| *v = 0.0);
            let law_model = law_model(&control.design, &plant.modal);
            let n = law_model.n;
            if let (true, Some(c)) = (acting, control.controller.as_mut()) {
                let (eta, vel) = estimate.split_at(n);
                c.voltages(law_model, eta, vel, &mut control.held);
                saturate(&mut control.held, control.v_max);
            }
            observer.predict(law_model, &control.held);
            *reading_error_w_over_h =
                observed(law_model, &estimate[..n]) - plant.observed(&self.state.eta);
            *readings_taken += 1;
        } else if let Some(c) = control.controller.as_mut() {
            law_voltages(
                c.as_mut(),
                &mut control.design,
                (&plant.modal, None),
                &self.state.eta,
                &self.state.vel,
                &mut control.held,
            );
            saturate(&mut control.held, control.v_max);
        }
        while control.next_sample_tau <= self.state.tau + 1e-9 * self.dt {
            control.next_sample_tau += period_tau;
        }
        // The held voltage acts over the coming steps from their start: Newmark's acceleration
        // at the start of the step must carry it (a zero-order hold, integrated as one).
        self.refresh_acceleration();
    }

    /// One step of the integrator.
    pub fn step(&mut self) -> Result<()> {
        self.sample_if_due();
        let limit = match self.eqs.control.timing {
            ControlTiming::Sampled { .. } if self.sampling() => self.eqs.control.next_sample_tau,
            _ => f64::INFINITY,
        };
        let outcome = match &mut self.method {
            Method::Newmark(nm) => nm.step(&mut self.eqs, &mut self.state, self.dt),
            Method::Rk4(rk) => {
                if !whole_rk4_step(&mut self.eqs, &mut self.state, self.dt) {
                    rk.step(&mut self.eqs, &mut self.state, self.dt);
                }
                Ok(())
            }
            Method::Adaptive(d) => {
                adaptive::step(d, &mut self.eqs, &mut self.state, self.dt, limit)
            }
        };
        if let Err(reason) = outcome {
            return Err(self.diverged(reason));
        }
        self.state.tau += self.dt;
        self.state.steps += 1;
        flush_tiny(&mut self.state.eta);
        flush_tiny(&mut self.state.vel);
        flush_tiny(&mut self.state.acc);
        let w = self.w_over_h();
        if !w.is_finite()
            || self
                .state
                .eta
                .iter()
                .chain(&self.state.vel)
                .any(|v| !v.is_finite())
        {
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
            tau: self.state.tau,
            time_s: self.state.tau / self.eqs.plant.modal.omega0,
            step: self.state.steps,
            reason,
        }
    }

    /// Steps until tau reaches `tau_end` (the last step may pass it by less than one step).
    pub fn advance_to(&mut self, tau_end: f64) -> Result<()> {
        while self.state.tau + 0.5 * self.dt < tau_end {
            self.step()?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The decay check's verdicts against RK4's decay rates computed from its stages on
    /// y' = z y.
    #[test]
    fn the_decay_check_reads_rk4s_own_damping_of_a_mode() {
        let rk4_step = |z: Complex<f64>, h: f64| {
            let f = |y: Complex<f64>| z * y;
            let y = Complex::new(1.0, 0.0);
            let k1 = f(y);
            let k2 = f(y + k1 * (h / 2.0));
            let k3 = f(y + k2 * (h / 2.0));
            let k4 = f(y + k3 * h);
            y + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0)
        };
        // The default basis's least-damped LQR root at lambda 700 and its open-loop step.
        let fast = Complex::new(-1.11, 161.0);
        let h = 0.00269;
        let rate = rk4_step(fast, h).norm().ln() / h;
        // RK4 loses about (omega h)^6 / 144 a step on the imaginary axis: 0.017 a tau here.
        assert!((rate - fast.re).abs() < 0.02, "{rate}");
        assert!(rk4_decays_as_itself(fast, h));
        // The 12-mode design's spilled-over root on the 24-mode plant at lambda 480: RK4 at
        // the same step damps it by 0.05 a tau, as much as its own 0.05.
        let slow = Complex::new(-0.0475, 187.3);
        let rate = rk4_step(slow, h).norm().ln() / h;
        assert!((rate - slow.re).abs() > 0.5 * slow.re.abs(), "{rate}");
        assert!(!rk4_decays_as_itself(slow, h));
        // Resolved at 40 steps a period it decays as itself.
        let resolved = 2.0 * std::f64::consts::PI / slow.im / STEPS_PER_REFERENCE_PERIOD_RK4;
        assert!(rk4_decays_as_itself(slow, resolved));
        // A growing root is always resolved.
        assert!(!rk4_decays_as_itself(Complex::new(0.01, 187.0), 1e-6));
    }
}
