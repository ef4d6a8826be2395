//! The motion of the panel after a transient: at rest, settling, periodic, modulated or
//! chaotic. Open loop, it is the motion a controller is switched on in: the note's experiment
//! switches it on at tau = `LMAX_SETTLE_TAU`, in "the settled open-loop limit cycle"; where
//! that motion is chaotic, the state met at switch-on is effectively random. With the case's
//! controller, it is the motion the saturated closed loop settles into after that switch-on
//! (at rest where it suppresses the flutter).
//!
//! The largest Lyapunov exponent is estimated in the standard way (Benettin et al. 1980): a
//! twin of the run, displaced by `separation` in the modal state, is stepped beside it and
//! pulled back to that distance every `renormalise_tau`; the exponent is the mean logarithmic
//! growth of the distance per tau, after `align_tau` (the time the displacement needs to turn
//! into the most unstable direction). The distance weighs each mode's coordinate by its
//! in-vacuo frequency, sqrt(sum eta'_i^2 + omega_i^2 eta_i^2), so that an oscillation does not
//! stretch it twice a period (with the plain (eta, eta') norm the estimate carries a bias of
//! about 2/window). Linear dynamics give the largest real part of the state matrix; a
//! periodic or quasi-periodic motion gives 0; a chaotic one a positive number. Only the
//! plant's state is displaced: a sampled controller's held voltage and an observer's estimate
//! are the run's own. It needs a fixed-step integrator: the adaptive one would choose other
//! steps for the twin, whose truncation errors (about its tolerance) swamp the separation.

use serde::Serialize;

use crate::analysis::BuiltCase;
use crate::case::{ControllerKind, IntegratorKind, RunSpec};
use crate::error::{PanelError, Result};
use crate::experiment::{simulation_for, LMAX_SETTLE_TAU, SETTLED_TOLERANCE};
use crate::run_control::RunControl;
use crate::scan::par_map;

/// An exponent above this (per tau) counts as chaotic: more than three times the largest
/// |exponent| the default 90 tau estimate gave on a limit cycle (0.015: the guide's table,
/// six bases at 25 lambdas each).
pub const CHAOTIC_EXPONENT_PER_TAU: f64 = 0.05;
/// A motion whose half range of w/h is below this is at rest (flat or buckled).
pub const AT_REST_W_OVER_H: f64 = 1e-4;
/// The envelope is the peak |w/h| of each window of this length.
pub const ENVELOPE_WINDOW_TAU: f64 = 5.0;
/// The measurement holds at least this many envelope windows after the alignment (three: a
/// rise or fall from window to window needs two steps).
pub const MIN_ENVELOPE_WINDOWS: usize = 3;

/// How the characterisation runs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AttractorOptions {
    /// Open loop from the case's initial disturbance up to this tau (the switch-on instant of
    /// the note's experiment by default).
    pub transient_tau: f64,
    /// With a controller: closed loop from `transient_tau` for this long before the
    /// measurement.
    pub closed_loop_settle_tau: f64,
    /// Length of the measurement after the transient.
    pub window_tau: f64,
    /// The first part of the window, in which the twin's displacement turns into the most
    /// unstable direction, is not averaged.
    pub align_tau: f64,
    pub renormalise_tau: f64,
    /// Euclidean distance of the twin in (eta, eta') (eta = q/h, eta' per tau).
    pub separation: f64,
}

impl Default for AttractorOptions {
    fn default() -> Self {
        AttractorOptions {
            transient_tau: LMAX_SETTLE_TAU,
            closed_loop_settle_tau: 20.0,
            window_tau: 100.0,
            align_tau: 10.0,
            renormalise_tau: 0.5,
            separation: 1e-8,
        }
    }
}

impl AttractorOptions {
    pub fn validate(&self) -> Result<()> {
        let positive = |key: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(PanelError::field(key, v, "a finite number > 0"))
            }
        };
        if !(self.transient_tau.is_finite() && self.transient_tau >= 0.0) {
            return Err(PanelError::field(
                "--transient-tau",
                self.transient_tau,
                "a finite number >= 0",
            ));
        }
        if !(self.closed_loop_settle_tau.is_finite() && self.closed_loop_settle_tau >= 0.0) {
            return Err(PanelError::field(
                "--closed-loop-settle-tau",
                self.closed_loop_settle_tau,
                "a finite number >= 0",
            ));
        }
        positive("renormalise_tau", self.renormalise_tau)?;
        positive("separation", self.separation)?;
        if !(self.align_tau.is_finite() && self.align_tau >= 0.0) {
            return Err(PanelError::field(
                "align_tau",
                self.align_tau,
                "a finite number >= 0",
            ));
        }
        let shortest = self.align_tau + MIN_ENVELOPE_WINDOWS as f64 * ENVELOPE_WINDOW_TAU;
        if !(self.window_tau.is_finite() && self.window_tau >= shortest) {
            return Err(PanelError::field(
                "--window-tau",
                self.window_tau,
                format!(
                    "a finite number >= {shortest} (the {} tau the twin aligns in and {MIN_ENVELOPE_WINDOWS} envelope windows of {ENVELOPE_WINDOW_TAU} tau)",
                    self.align_tau
                ),
            ));
        }
        Ok(())
    }
}

/// What the open-loop motion is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Character {
    /// No motion left (flat, or buckled and still).
    AtRest,
    /// A limit cycle: the envelope (every window's peak) constant within `SETTLED_TOLERANCE`
    /// and the exponent not chaotic.
    Periodic,
    /// Still growing or decaying: the envelope rises or falls from window to window (near
    /// lambda_cr, where the growth is slow, or a longer transient).
    Settling,
    /// Regular (exponent about 0) but its envelope varies up and down: a quasi-periodic motion
    /// or a periodic one with a period longer than the envelope's windows.
    Modulated,
    /// The largest Lyapunov exponent is above `CHAOTIC_EXPONENT_PER_TAU` (and the envelope
    /// is not simply rising or falling).
    Chaotic,
    /// The run left the physical range before or during the measurement.
    Diverged,
}

impl Character {
    /// The name in JSON and CSV.
    pub fn key(self) -> &'static str {
        match self {
            Character::AtRest => "at-rest",
            Character::Settling => "settling",
            Character::Periodic => "periodic",
            Character::Modulated => "modulated",
            Character::Chaotic => "chaotic",
            Character::Diverged => "diverged",
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Character::AtRest => "at rest",
            Character::Periodic => "periodic",
            Character::Settling => "settling",
            Character::Modulated => "modulated",
            Character::Chaotic => "chaotic",
            Character::Diverged => "diverged",
        }
    }
}

/// The motion at one lambda.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Attractor {
    pub lambda: f64,
    /// none (the open loop), lqr or fl (the closed loop after its switch-on).
    pub controller: String,
    pub character: Character,
    /// Largest Lyapunov exponent, per tau (omega0 units); None when the run diverged.
    pub lyapunov_exponent_per_tau: Option<f64>,
    /// The same per second of physical time.
    pub lyapunov_exponent_per_s: Option<f64>,
    /// The smallest and largest peak |w/h| of the windows of `ENVELOPE_WINDOW_TAU`.
    pub envelope_w_over_h: [f64; 2],
    /// The smallest and largest local maximum of w/h over the window.
    pub peaks_w_over_h: [f64; 2],
    pub diverged: Option<String>,
}

/// The motion of a run at `lambda`: open loop, or closed by the run's controller after the
/// open-loop transient.
pub fn characterise(
    built: &BuiltCase,
    run: &RunSpec,
    lambda: f64,
    options: &AttractorOptions,
) -> Result<Attractor> {
    options.validate()?;
    if run.simulation.integrator == IntegratorKind::Adaptive {
        return Err(PanelError::field(
            "simulation.integrator",
            "\"adaptive\"",
            "\"rk4\" or \"newmark\" for the Lyapunov exponent (the twin of an adaptive run takes other steps)",
        ));
    }
    let mut sim = simulation_for(built, &run.at_lambda(lambda))?;
    let controller = run.control.controller.name().to_string();
    let diverged = |lambda: f64, reason: String| Attractor {
        lambda,
        controller: controller.clone(),
        character: Character::Diverged,
        lyapunov_exponent_per_tau: None,
        lyapunov_exponent_per_s: None,
        envelope_w_over_h: [f64::NAN; 2],
        peaks_w_over_h: [f64::NAN; 2],
        diverged: Some(reason),
    };
    match sim.advance_to(options.transient_tau) {
        Err(PanelError::Diverged { reason, .. }) => return Ok(diverged(lambda, reason)),
        other => other?,
    }
    if run.control.controller != ControllerKind::None {
        sim.switch_controller(true);
        match sim.advance_to(options.transient_tau + options.closed_loop_settle_tau) {
            Err(PanelError::Diverged { reason, .. }) => return Ok(diverged(lambda, reason)),
            other => other?,
        }
    }
    let mut twin = sim.clone();
    let weights: Vec<f64> = sim
        .modal()
        .omega2
        .iter()
        .map(|&w2| if w2 > 0.0 { w2.sqrt() } else { 1.0 })
        .collect();
    // The displacement has a component along every direction, each of the same weighted size.
    let n = weights.len();
    let along = options.separation / ((2 * n) as f64).sqrt();
    let eta: Vec<f64> = sim
        .eta()
        .iter()
        .zip(&weights)
        .map(|(v, w)| v + along / w)
        .collect();
    let rate: Vec<f64> = sim.eta_dot().iter().map(|v| v + along).collect();
    twin.set_modal_state(&eta, &rate)?;

    let start = sim.tau();
    let end = start + options.window_tau;
    let mut next_renormalise = start + options.renormalise_tau;
    let mut last_renormalised = start;
    let (mut log_growth, mut averaged_tau) = (0.0, 0.0);
    let mut envelope = Envelope::new(start);
    let (mut before, mut last) = (f64::NAN, sim.w_over_h());
    let (mut peak_lo, mut peak_hi) = (f64::INFINITY, f64::NEG_INFINITY);
    let (mut w_lo, mut w_hi) = (last, last);
    while sim.tau() + 0.5 * sim.dt() < end {
        for s in [&mut sim, &mut twin] {
            match s.step() {
                Err(PanelError::Diverged { reason, .. }) => return Ok(diverged(lambda, reason)),
                other => other?,
            }
        }
        let w = sim.w_over_h();
        envelope.add(sim.tau(), w);
        (w_lo, w_hi) = (w_lo.min(w), w_hi.max(w));
        if last > before && last >= w {
            let peak = parabola_peak(before, last, w);
            (peak_lo, peak_hi) = (peak_lo.min(peak), peak_hi.max(peak));
        }
        (before, last) = (last, w);
        if sim.tau() + 0.5 * sim.dt() >= next_renormalise {
            next_renormalise += options.renormalise_tau;
            let distance = distance(&sim, &twin, &weights);
            if !(distance.is_finite() && distance > 0.0) {
                return Err(PanelError::Numerical {
                    stage: "Lyapunov exponent",
                    reason: format!("twin distance {distance:e} at tau {:.3}", sim.tau()),
                });
            }
            if sim.tau() - start > options.align_tau + 0.5 * sim.dt() {
                log_growth += (distance / options.separation).ln();
                averaged_tau += sim.tau() - last_renormalised;
            }
            last_renormalised = sim.tau();
            let pull = options.separation / distance;
            let back = |a: &[f64], b: &[f64]| -> Vec<f64> {
                a.iter().zip(b).map(|(a, b)| a + pull * (b - a)).collect()
            };
            let (eta, vel) = (
                back(sim.eta(), twin.eta()),
                back(sim.eta_dot(), twin.eta_dot()),
            );
            twin.set_modal_state(&eta, &vel)?;
        }
    }
    let exponent = log_growth / averaged_tau.max(f64::MIN_POSITIVE);
    envelope.finish(sim.tau(), sim.dt());
    let envelope_range = envelope.range();
    let chaotic = exponent > CHAOTIC_EXPONENT_PER_TAU;
    let constant = envelope_range[1] - envelope_range[0] <= SETTLED_TOLERANCE * envelope_range[1];
    // A motion still growing has a positive exponent too: settling is told apart first.
    let character = if 0.5 * (w_hi - w_lo) < AT_REST_W_OVER_H {
        Character::AtRest
    } else if constant {
        if chaotic {
            Character::Chaotic
        } else {
            Character::Periodic
        }
    } else if envelope.monotonic() {
        Character::Settling
    } else if chaotic {
        Character::Chaotic
    } else {
        Character::Modulated
    };
    let no_peaks = !peak_lo.is_finite();
    Ok(Attractor {
        lambda,
        controller,
        character,
        lyapunov_exponent_per_tau: Some(exponent),
        lyapunov_exponent_per_s: Some(exponent * sim.modal().omega0),
        envelope_w_over_h: envelope_range,
        peaks_w_over_h: if no_peaks {
            [f64::NAN; 2]
        } else {
            [peak_lo, peak_hi]
        },
        diverged: None,
    })
}

/// [`characterise`] at each lambda (parallel natively), in order; each finished lambda is
/// reported to `control`, which can stop the rest.
pub fn characterise_each(
    built: &BuiltCase,
    run: &RunSpec,
    lambdas: &[f64],
    options: &AttractorOptions,
    control: &RunControl<Attractor>,
) -> Result<Vec<Attractor>> {
    options.validate()?;
    par_map(lambdas, &|&lambda| {
        control.check_cancelled()?;
        let attractor = characterise(built, run, lambda, options)?;
        control.report(attractor.clone());
        Ok(attractor)
    })
}

/// sqrt(sum (eta'_a - eta'_b)^2 + omega_i^2 (eta_a - eta_b)^2), omega_i = `weights[i]`.
fn distance(
    a: &crate::simulation::Simulation,
    b: &crate::simulation::Simulation,
    weights: &[f64],
) -> f64 {
    let displacement = a
        .eta()
        .iter()
        .zip(b.eta())
        .zip(weights)
        .map(|((x, y), w)| (w * (x - y)).powi(2));
    let rate = a
        .eta_dot()
        .iter()
        .zip(b.eta_dot())
        .map(|(x, y)| (x - y).powi(2));
    displacement.chain(rate).sum::<f64>().sqrt()
}

/// The top of the parabola through three equally spaced samples whose middle one is highest.
fn parabola_peak(a: f64, b: f64, c: f64) -> f64 {
    let curvature = a - 2.0 * b + c;
    if curvature < 0.0 {
        b - (a - c) * (a - c) / (8.0 * curvature)
    } else {
        b
    }
}

/// Peak |w/h| per window of `ENVELOPE_WINDOW_TAU`; only whole windows count.
struct Envelope {
    window_start: f64,
    current: f64,
    peaks: Vec<f64>,
}

impl Envelope {
    fn new(start: f64) -> Envelope {
        Envelope {
            window_start: start,
            current: 0.0,
            peaks: Vec::new(),
        }
    }

    fn add(&mut self, tau: f64, w: f64) {
        if tau >= self.window_start + ENVELOPE_WINDOW_TAU {
            self.peaks.push(self.current);
            self.window_start += ENVELOPE_WINDOW_TAU;
            self.current = 0.0;
        }
        self.current = self.current.max(w.abs());
    }

    /// Closes the last window when the run ended within half a step of its end.
    fn finish(&mut self, tau: f64, dt: f64) {
        if tau + 0.5 * dt >= self.window_start + ENVELOPE_WINDOW_TAU {
            self.peaks.push(self.current);
            self.window_start += ENVELOPE_WINDOW_TAU;
            self.current = 0.0;
        }
    }

    fn range(&self) -> [f64; 2] {
        if self.peaks.is_empty() {
            return [self.current; 2];
        }
        self.peaks
            .iter()
            .fold([f64::INFINITY, 0.0], |[lo, hi], &p| [lo.min(p), hi.max(p)])
    }

    /// Every window's peak above the one before, or every one below.
    fn monotonic(&self) -> bool {
        let steps = || self.peaks.windows(2).map(|p| p[1] - p[0]);
        self.peaks.len() >= 3 && (steps().all(|d| d > 0.0) || steps().all(|d| d < 0.0))
    }
}
