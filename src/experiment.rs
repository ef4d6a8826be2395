//! Experiments built on the simulation: a recorded run with its summary (limit-cycle amplitude
//! and frequency, voltages, suppression), bifurcation sweeps over lambda and the lambda_max
//! search. Definitions (windows, thresholds) are the constants below.

#[cfg(not(target_arch = "wasm32"))]
use rayon::prelude::*;
use serde::Serialize;

use crate::analysis::BuiltCase;
use crate::case::Case;
use crate::control::controller_for;
use crate::error::{PanelError, Result};
use crate::simulation::{Simulation, SimulationOptions};

/// The limit-cycle amplitude and frequency are read over this last fraction of a run.
pub const SETTLED_WINDOW_FRACTION: f64 = 0.2;
/// A run is settled when the peak |w/h| of its last two windows of this fraction differ by less
/// than `SETTLED_TOLERANCE` (relative).
pub const SETTLE_COMPARE_FRACTION: f64 = 0.1;
pub const SETTLED_TOLERANCE: f64 = 0.01;
/// A controlled response counts as suppressed when the peak |w/h| over the last
/// `SUPPRESSION_CHECK_TAU` of the run stays below this.
pub const SUPPRESSION_THRESHOLD_W_OVER_H: f64 = 0.01;
pub const SUPPRESSION_CHECK_TAU: f64 = 10.0;
/// lambda_max experiment: open loop for `LMAX_SETTLE_TAU`, then closed loop for `LMAX_CONTROL_TAU`.
pub const LMAX_SETTLE_TAU: f64 = 60.0;
pub const LMAX_CONTROL_TAU: f64 = 40.0;

/// One recorded step.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    pub tau: f64,
    pub w_over_h: f64,
    pub voltage_v: f64,
    pub eta: Vec<f64>,
}

#[derive(Debug, Clone, Serialize)]
pub struct RunSummary {
    pub lco_amplitude_w_over_h: f64,
    pub lco_omega_over_omega0: Option<f64>,
    pub final_amplitude_w_over_h: f64,
    pub settled: bool,
    pub duration_tau: f64,
    pub duration_s: f64,
    pub steps: u64,
    pub dt_tau: f64,
    pub lambda: f64,
    pub t0_c: f64,
    pub controller: String,
    pub switch_on_tau: Option<f64>,
    pub peak_voltage_v: f64,
    pub rms_voltage_v: f64,
    pub saturated_fraction: f64,
    pub suppressed: Option<bool>,
    /// Peak |w/h| over the `SUPPRESSION_CHECK_TAU` before the controller came on, when it came
    /// on during the run.
    pub open_loop_amplitude_w_over_h: Option<f64>,
    pub v_max_v: f64,
    /// Set when the run stopped early; the summary then covers what ran.
    pub diverged: Option<String>,
}

#[derive(Debug, Clone)]
pub struct RunOptions {
    pub duration_tau: f64,
    /// Keep every k-th step in the returned rows (the summary uses every step).
    pub record_every: usize,
    /// Controller switched on at this tau; None: open loop unless the case has a controller,
    /// which then acts from the start.
    pub switch_on_tau: Option<f64>,
}

/// Builds the simulation of a case, with its controller installed and switched on at tau = 0
/// unless `switch_on_tau` says later.
pub fn simulation_for(built: &BuiltCase, case: &Case) -> Result<Simulation> {
    let mut sim = Simulation::new(built.modal.clone(), &SimulationOptions::from_case(case))?;
    sim.set_controller(controller_for(case))?;
    Ok(sim)
}

/// Runs and records. A divergence ends the run and is reported in the summary, not lost.
pub fn run(
    sim: &mut Simulation,
    options: &RunOptions,
    mut progress: impl FnMut(f64),
) -> Result<(Vec<Row>, RunSummary)> {
    let duration = options.duration_tau;
    if !(duration.is_finite() && duration > 0.0) {
        return Err(PanelError::field(
            "--duration-tau",
            duration,
            "a finite number > 0",
        ));
    }
    let every = options.record_every.max(1);
    let has_controller = sim.controller_on() || options.switch_on_tau.is_some();
    let switch_on = options.switch_on_tau;
    if switch_on.is_none() && has_controller {
        sim.switch_controller(true);
    }
    let start_tau = sim.tau();
    let mut taus = Vec::new();
    let mut ws = Vec::new();
    let mut vs = Vec::new();
    let mut rows = Vec::new();
    let record = |sim: &Simulation, rows: &mut Vec<Row>| {
        rows.push(Row {
            tau: sim.tau(),
            w_over_h: sim.w_over_h(),
            voltage_v: sim.voltage(),
            eta: sim.eta().to_vec(),
        })
    };
    record(sim, &mut rows);
    taus.push(sim.tau());
    ws.push(sim.w_over_h());
    vs.push(0.0);
    let mut diverged = None;
    let end = start_tau + duration;
    let mut last_report = start_tau;
    while sim.tau() + 0.5 * sim.dt() < end {
        if let Some(t) = switch_on {
            if !sim.controller_on() && sim.tau() + 0.5 * sim.dt() >= t {
                sim.switch_controller(true);
            }
        }
        if let Err(e) = sim.step() {
            match e {
                PanelError::Diverged { .. } => {
                    diverged = Some(e.to_string());
                    break;
                }
                other => return Err(other),
            }
        }
        taus.push(sim.tau());
        ws.push(sim.w_over_h());
        vs.push(sim.voltage());
        if sim.steps().is_multiple_of(every as u64) {
            record(sim, &mut rows);
        }
        if sim.tau() - last_report > 0.01 * duration {
            last_report = sim.tau();
            progress((sim.tau() - start_tau) / duration);
        }
    }
    let controlled_from = switch_on.unwrap_or(start_tau);
    let summary = summarise(
        &taus,
        &ws,
        &vs,
        sim,
        controlled_from,
        has_controller,
        diverged,
    );
    Ok((rows, summary))
}

fn window_peak(taus: &[f64], ws: &[f64], from: f64, to: f64) -> f64 {
    taus.iter()
        .zip(ws)
        .filter(|(t, _)| **t >= from && **t <= to)
        .map(|(_, w)| w.abs())
        .fold(0.0, f64::max)
}

/// Fundamental frequency from upward crossings of the mean in [from, to], in omega0 units.
pub fn crossing_frequency(taus: &[f64], ws: &[f64], from: f64) -> Option<f64> {
    let idx: Vec<usize> = (0..taus.len()).filter(|&i| taus[i] >= from).collect();
    if idx.len() < 4 {
        return None;
    }
    let mean = idx.iter().map(|&i| ws[i]).sum::<f64>() / idx.len() as f64;
    let mut crossings = Vec::new();
    for w in idx.windows(2) {
        let (i, j) = (w[0], w[1]);
        let (a, b) = (ws[i] - mean, ws[j] - mean);
        if a < 0.0 && b >= 0.0 {
            crossings.push(taus[i] + (taus[j] - taus[i]) * (-a) / (b - a));
        }
    }
    if crossings.len() < 3 {
        return None;
    }
    let span = crossings[crossings.len() - 1] - crossings[0];
    Some(2.0 * std::f64::consts::PI * (crossings.len() - 1) as f64 / span)
}

fn summarise(
    taus: &[f64],
    ws: &[f64],
    vs: &[f64],
    sim: &Simulation,
    controlled_from: f64,
    has_controller: bool,
    diverged: Option<String>,
) -> RunSummary {
    let t_start = taus[0];
    let t_end = *taus.last().unwrap_or(&t_start);
    let span = t_end - t_start;
    let lco_from = t_end - SETTLED_WINDOW_FRACTION * span;
    let lco_amplitude = window_peak(taus, ws, lco_from, t_end);
    let c = SETTLE_COMPARE_FRACTION * span;
    let last = window_peak(taus, ws, t_end - c, t_end);
    let before = window_peak(taus, ws, t_end - 2.0 * c, t_end - c);
    let settled =
        diverged.is_none() && (last - before).abs() <= SETTLED_TOLERANCE * last.max(before) + 1e-9;
    let omega = if lco_amplitude > 1e-6 {
        crossing_frequency(taus, ws, lco_from)
    } else {
        None
    };
    let final_amplitude = window_peak(taus, ws, t_end - (0.05 * span).max(sim.dt()), t_end);
    let controlled: Vec<f64> = taus
        .iter()
        .zip(vs)
        .filter(|(t, _)| **t > controlled_from)
        .map(|(_, v)| *v)
        .collect();
    let v_max = sim.v_max();
    let (peak, rms, sat) = if has_controller && !controlled.is_empty() {
        let peak = controlled.iter().map(|v| v.abs()).fold(0.0, f64::max);
        let rms = (controlled.iter().map(|v| v * v).sum::<f64>() / controlled.len() as f64).sqrt();
        let sat = controlled
            .iter()
            .filter(|v| v.abs() >= v_max * (1.0 - 1e-12))
            .count() as f64
            / controlled.len() as f64;
        (peak, rms, sat)
    } else {
        (0.0, 0.0, 0.0)
    };
    let suppressed = has_controller.then(|| {
        diverged.is_none()
            && t_end - controlled_from > SUPPRESSION_CHECK_TAU
            && window_peak(taus, ws, t_end - SUPPRESSION_CHECK_TAU, t_end)
                < SUPPRESSION_THRESHOLD_W_OVER_H
    });
    RunSummary {
        lco_amplitude_w_over_h: lco_amplitude,
        lco_omega_over_omega0: omega,
        final_amplitude_w_over_h: final_amplitude,
        settled,
        duration_tau: span,
        duration_s: span / sim.modal().omega0,
        steps: sim.steps(),
        dt_tau: sim.dt(),
        lambda: sim.lambda(),
        t0_c: sim.t0(),
        controller: String::new(),
        switch_on_tau: has_controller.then_some(controlled_from),
        peak_voltage_v: peak,
        rms_voltage_v: rms,
        saturated_fraction: sat,
        suppressed,
        open_loop_amplitude_w_over_h: (has_controller && controlled_from > t_start).then(|| {
            window_peak(
                taus,
                ws,
                controlled_from - SUPPRESSION_CHECK_TAU,
                controlled_from,
            )
        }),
        v_max_v: v_max,
        diverged,
    }
}

/// Runs open loop (or with the installed controller from the start) for `duration_tau` and
/// returns the summary alone.
pub fn run_summary(sim: &mut Simulation, duration_tau: f64) -> Result<RunSummary> {
    let options = RunOptions {
        duration_tau,
        record_every: usize::MAX,
        switch_on_tau: None,
    };
    Ok(run(sim, &options, |_| {})?.1)
}

/// One point of a bifurcation diagram.
#[derive(Debug, Clone, Serialize)]
pub struct BifurcationPoint {
    pub lambda: f64,
    pub lco_amplitude_w_over_h: f64,
    pub lco_omega_over_omega0: Option<f64>,
    pub settled: bool,
    pub diverged: Option<String>,
}

/// Limit-cycle amplitude and frequency against lambda, in parallel over lambda.
pub fn bifurcation(
    built: &BuiltCase,
    case: &Case,
    lambdas: &[f64],
    duration_tau: f64,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<BifurcationPoint>> {
    lambdas
        .par_iter_or_iter()
        .map(|&lambda| {
            let mut c = case.clone();
            c.aero.lambda = lambda;
            c.control.controller = crate::case::ControllerKind::None;
            let mut sim = simulation_for(built, &c)?;
            let s = run_summary(&mut sim, duration_tau)?;
            progress();
            // Below flutter the perturbation decays (or, undamped at lambda = 0, merely persists):
            // a limit cycle is a response that grew well beyond its start.
            let grown =
                s.lco_amplitude_w_over_h > (2.0 * c.simulation.initial_w_over_h.abs()).max(1e-4);
            let amp = if !grown {
                0.0
            } else {
                s.lco_amplitude_w_over_h
            };
            Ok(BifurcationPoint {
                lambda,
                lco_amplitude_w_over_h: amp,
                lco_omega_over_omega0: if amp > 0.0 {
                    s.lco_omega_over_omega0
                } else {
                    None
                },
                settled: s.settled,
                diverged: s.diverged,
            })
        })
        .collect()
}

/// The outcome of one closed-loop trial of the lambda_max experiment.
#[derive(Debug, Clone, Serialize)]
pub struct SuppressionTrial {
    pub lambda: f64,
    pub suppressed: bool,
    /// Peak |w/h| of the open-loop limit cycle when the controller came on.
    pub lco_amplitude_w_over_h: f64,
    pub summary: RunSummary,
}

/// The note's experiment at one lambda: open loop for `LMAX_SETTLE_TAU`, then the saturated
/// controller (designed at this lambda) for `LMAX_CONTROL_TAU`; suppressed when the peak |w/h|
/// of the last `SUPPRESSION_CHECK_TAU` is below `SUPPRESSION_THRESHOLD_W_OVER_H`.
pub fn suppression_trial(built: &BuiltCase, case: &Case, lambda: f64) -> Result<SuppressionTrial> {
    let mut c = case.clone();
    c.aero.lambda = lambda;
    let mut sim = simulation_for(built, &c)?;
    let options = RunOptions {
        duration_tau: LMAX_SETTLE_TAU + LMAX_CONTROL_TAU,
        record_every: usize::MAX,
        switch_on_tau: Some(LMAX_SETTLE_TAU),
    };
    let (_, summary) = run(&mut sim, &options, |_| {})?;
    let lco = summary.open_loop_amplitude_w_over_h.unwrap_or(0.0);
    Ok(SuppressionTrial {
        lambda,
        suppressed: summary.suppressed.unwrap_or(false),
        lco_amplitude_w_over_h: lco,
        summary,
    })
}

#[derive(Debug, Clone, Serialize)]
pub struct LambdaMax {
    pub controller: String,
    pub lambda_max: f64,
    /// [highest lambda suppressed, lowest lambda found not suppressed above it].
    pub bracket: [f64; 2],
    pub lambda_cr: f64,
    pub v_max_v: f64,
    pub trials: Vec<SuppressionTrial>,
    /// Relative width of the bracket the search stops at.
    pub tolerance: f64,
}

/// Brackets the largest suppressible lambda upward from lambda_cr (steps of 25 %), then
/// bisects until the bracket is narrower than `tolerance` of its lower end.
pub fn lambda_max(
    built: &BuiltCase,
    case: &Case,
    tolerance: f64,
    progress: &dyn Fn(&SuppressionTrial),
) -> Result<LambdaMax> {
    if case.control.controller == crate::case::ControllerKind::None {
        return Err(PanelError::field(
            "control.controller",
            "none",
            "lqr or fl for a lambda_max search",
        ));
    }
    let lambda_cr = crate::flutter::flutter_boundary(&built.modal, case.thermal.t0)?
        .ok_or_else(|| {
            PanelError::Model("the panel does not flutter: no lambda_max to search".into())
        })?
        .lambda_cr;
    let mut trials = Vec::new();
    let trial = |lambda: f64, trials: &mut Vec<SuppressionTrial>| -> Result<bool> {
        let t = suppression_trial(built, case, lambda)?;
        progress(&t);
        let ok = t.suppressed;
        trials.push(t);
        Ok(ok)
    };
    let mut lo = lambda_cr;
    let mut hi = None;
    let mut lambda = lambda_cr * 1.25;
    while lambda <= crate::flutter::SCAN_LIMIT {
        if trial(lambda, &mut trials)? {
            lo = lambda;
            lambda *= 1.25;
        } else {
            hi = Some(lambda);
            break;
        }
    }
    let Some(mut hi) = hi else {
        return Err(PanelError::Model(format!(
            "suppressed up to lambda = {lo:.1}; no upper end below {}",
            crate::flutter::SCAN_LIMIT
        )));
    };
    while hi - lo > tolerance * lo {
        let mid = 0.5 * (lo + hi);
        if trial(mid, &mut trials)? {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Ok(LambdaMax {
        controller: format!("{:?}", case.control.controller).to_lowercase(),
        lambda_max: lo,
        bracket: [lo, hi],
        lambda_cr,
        v_max_v: case.v_max(),
        trials,
        tolerance,
    })
}

/// Parallel over lambda natively; sequential on the web, which has no threads.
trait ParIterOrIter<T: Sync> {
    #[cfg(not(target_arch = "wasm32"))]
    fn par_iter_or_iter(&self) -> rayon::slice::Iter<'_, T>;
    #[cfg(target_arch = "wasm32")]
    fn par_iter_or_iter(&self) -> std::slice::Iter<'_, T>;
}

impl<T: Sync> ParIterOrIter<T> for [T] {
    #[cfg(not(target_arch = "wasm32"))]
    fn par_iter_or_iter(&self) -> rayon::slice::Iter<'_, T> {
        self.par_iter()
    }
    #[cfg(target_arch = "wasm32")]
    fn par_iter_or_iter(&self) -> std::slice::Iter<'_, T> {
        self.iter()
    }
}
