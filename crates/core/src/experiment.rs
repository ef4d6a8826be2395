//! Experiments built on the simulation: a recorded run with its summary (limit-cycle amplitude
//! and frequency, voltages, suppression), the note's
//! experiment over switch-on phases, the suppressible intervals of lambda (lambda_max) and the
//! controller comparison. Definitions (windows, thresholds) are the constants below.

use serde::Serialize;

use crate::analysis::BuiltCase;
use crate::case::{Case, RunSpec};
use crate::control::controller_for;
use crate::error::{PanelError, Result};
use crate::run_control::RunControl;
use crate::scan::{par_map, scan, scan_block, Interval, ScanBlock, ScanRange, ScanResult};
use crate::simulation::{ControlTiming, Simulation, SimulationOptions};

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
/// A continuous closed loop whose linearisation is stable and whose modal state (every eta
/// and eta') is below this has decided its outcome: it only decays from there, so a run that
/// may stop early stops (the voltages then are below 1e-6 of any limit).
pub const DECIDED_STATE_NORM: f64 = 1e-6;
/// The default end of the lambda_max scan and its grid step as a fraction of lambda_cr.
pub const LMAX_SCAN_TO: f64 = 1500.0;
pub const LMAX_RESOLUTION_OF_LAMBDA_CR: f64 = 0.01;
pub const LMAX_TOLERANCE: f64 = 0.005;
/// Switch-on phases of `compare` when not given.
pub const DEFAULT_PHASES: usize = 8;

/// One recorded step.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    pub tau: f64,
    pub w_over_h: f64,
    /// The channel voltage of largest magnitude, V.
    pub voltage_v: f64,
    /// Every channel's voltage, V.
    pub voltages_v: Vec<f64>,
    pub eta: Vec<f64>,
    /// The observer's estimate of w/h at the latest reading (None without an observer).
    pub estimate_w_over_h: Option<f64>,
}

#[derive(Debug, Clone, Serialize)]
pub struct RunSummary {
    pub lco_amplitude_w_over_h: f64,
    pub lco_omega_over_omega0: Option<f64>,
    pub final_amplitude_w_over_h: f64,
    /// Peak |w/h| over the last `SUPPRESSION_CHECK_TAU` of the run.
    pub last_check_peak_w_over_h: f64,
    pub settled: bool,
    pub duration_tau: f64,
    pub duration_s: f64,
    /// Steps on the output grid (for Newmark and RK4, the steps taken).
    pub steps: u64,
    pub dt_tau: f64,
    /// "newmark", "rk4" or "adaptive".
    pub integrator: String,
    /// Evaluations of the nonlinear modal force (right-hand sides, Newton residuals).
    pub force_evaluations: u64,
    /// The adaptive integrator's own accepted and rejected steps.
    pub adaptive_steps: Option<u64>,
    pub rejected_steps: Option<u64>,
    pub lambda: f64,
    pub t0_c: f64,
    pub controller: String,
    /// "continuous", or "sampled at F Hz" (zero-order hold).
    pub control: String,
    pub channels: usize,
    pub switch_on_tau: Option<f64>,
    /// Largest |V| over the channels and the controlled steps.
    pub peak_voltage_v: f64,
    pub peak_voltage_per_channel_v: Vec<f64>,
    /// RMS over the controlled steps, pooled over the channels.
    pub rms_voltage_v: f64,
    /// Fraction of the controlled steps at which some channel is at V_max.
    pub saturated_fraction: f64,
    pub suppressed: Option<bool>,
    /// Time from switch-on until |w/h| stays below the suppression threshold, when suppressed.
    pub settling_tau: Option<f64>,
    /// Peak |w/h| over the `SUPPRESSION_CHECK_TAU` before the controller came on, when it came
    /// on during the run.
    pub open_loop_amplitude_w_over_h: Option<f64>,
    pub v_max_v: f64,
    /// Set when the run stopped early; the summary then covers what ran.
    pub diverged: Option<String>,
    /// Set when the run stopped because its outcome was decided (see `DECIDED_STATE_NORM`);
    /// voltage statistics count the remaining steps as 0 V.
    pub stopped_early: Option<String>,
    /// Set when the run stopped because it had already failed the suppression check
    /// (`RunOptions::stop_when_failed`); the summary covers what ran.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stopped_not_suppressed: Option<String>,
    /// Settings that make the answer doubtful (see [`warnings`]).
    pub warnings: Vec<String>,
    /// "none" (the exact state), "kalman" or "ekf".
    pub observer: String,
    /// RMS over the run's sensor readings of the estimated minus the true w/h at the
    /// observation point at each reading, when an observer runs.
    pub estimation_rms_error_w_over_h: Option<f64>,
    /// Modes of the simulated plant (`modes`) and of the controller's design model
    /// (`control.design_basis`).
    pub plant_modes: usize,
    pub design_modes: usize,
    /// The share of the plant's linear modal energy in the part of its state outside the
    /// design basis, summed over the run's steps: sum E(x - P^T P x) / sum E(x), with
    /// E = (|eta'|^2 + eta^T K0 eta) / 2; 0 when the controller is designed on the plant's
    /// basis.
    pub out_of_design_energy_fraction: f64,
}

#[derive(Debug, Clone)]
pub struct RunOptions {
    pub duration_tau: f64,
    /// Keep every k-th step in the returned rows (the summary uses every step).
    pub record_every: usize,
    /// Controller switched on at this tau; None: an installed controller acts from the start.
    pub switch_on_tau: Option<f64>,
    /// Stop once a continuous closed loop is decided (see `DECIDED_STATE_NORM`).
    pub stop_when_decided: bool,
    /// Stop once the run has failed the suppression check: a step's |w/h| at or above
    /// `SUPPRESSION_THRESHOLD_W_OVER_H` inside the last `SUPPRESSION_CHECK_TAU` of the run,
    /// after which nothing can make it suppressed. For callers that need only the outcome
    /// (lambda_max's trials): the voltage statistics then cover what ran.
    pub stop_when_failed: bool,
}

impl RunOptions {
    /// A run of `duration_tau`, every step recorded, controller (if any) from the start.
    pub fn new(duration_tau: f64) -> RunOptions {
        RunOptions {
            duration_tau,
            record_every: 1,
            switch_on_tau: None,
            stop_when_decided: false,
            stop_when_failed: false,
        }
    }
}

/// Builds the simulation of a run on a built model, with its controller installed (it acts
/// from tau = 0 in `run` unless a switch-on time is given). A case's run is
/// `simulation_for(&built, &case.run_spec())`.
pub fn simulation_for(built: &BuiltCase, run: &RunSpec) -> Result<Simulation> {
    let mut sim = Simulation::with_design_model(
        built.modal.clone(),
        built.design.as_ref(),
        &SimulationOptions::from_run(run),
    )?;
    sim.set_controller(controller_for(&run.control))?;
    Ok(sim)
}

/// How the controller of a simulation reaches its actuator, in words.
pub fn timing_label(sim: &Simulation) -> String {
    match sim.timing() {
        ControlTiming::Continuous => "continuous".into(),
        ControlTiming::Sampled { period_tau } => {
            format!("sampled at {:.6} Hz", sim.modal().omega0 / period_tau)
        }
    }
}

/// Warnings about settings the user chose that make the answer doubtful: a digital controller
/// sampling below twice the frequency of the fastest closed-loop pole (it cannot represent
/// that pole, and the hold alone can destabilise the loop).
pub fn warnings(sim: &mut Simulation) -> Vec<String> {
    let mut out = Vec::new();
    if let ControlTiming::Sampled { period_tau } = sim.timing() {
        if let Some(a) = sim.closed_loop_matrix() {
            if let Ok(eig) = crate::flutter::eigenvalues(&a, "closed-loop bandwidth") {
                let fastest = eig.iter().map(|z| z.norm()).fold(0.0, f64::max);
                let omega0 = sim.modal().omega0;
                let pole_hz = fastest * omega0 / (2.0 * std::f64::consts::PI);
                let rate_hz = omega0 / period_tau;
                if rate_hz < 2.0 * pole_hz {
                    out.push(format!(
                        "control.sample_rate_hz = {rate_hz:.1} Hz is below twice the fastest closed-loop pole ({pole_hz:.1} Hz): the sample-and-hold may change or destabilise the loop; 0 = continuous control"
                    ));
                }
            }
        }
    }
    out
}

/// Online statistics of the controlled voltages.
struct VoltageStats {
    peak: Vec<f64>,
    sum_sq: f64,
    count: u64,
    saturated: u64,
}

impl VoltageStats {
    fn new(channels: usize) -> VoltageStats {
        VoltageStats {
            peak: vec![0.0; channels],
            sum_sq: 0.0,
            count: 0,
            saturated: 0,
        }
    }

    fn add(&mut self, voltages: &[f64], v_max: f64) {
        let mut at_limit = false;
        for (p, v) in self.peak.iter_mut().zip(voltages) {
            *p = p.max(v.abs());
            self.sum_sq += v * v;
            at_limit |= v.abs() >= v_max * (1.0 - 1e-12);
        }
        self.count += 1;
        self.saturated += u64::from(at_limit);
    }
}

/// One step; a divergence comes back as its description (the run ends there and reports it),
/// any other error as an error.
fn step_or_diverged(sim: &mut Simulation) -> Result<Option<String>> {
    match sim.step() {
        Ok(()) => Ok(None),
        Err(e @ PanelError::Diverged { .. }) => Ok(Some(e.to_string())),
        Err(other) => Err(other),
    }
}

/// Runs and records, keeping every recorded row. A divergence ends the run and is reported in
/// the summary, not lost. For long runs use [`run_with`], which streams the rows.
pub fn run(
    sim: &mut Simulation,
    options: &RunOptions,
    progress: impl FnMut(f64),
) -> Result<(Vec<Row>, RunSummary)> {
    let mut rows = Vec::new();
    let summary = run_with(sim, options, progress, &mut |row: &Row| {
        rows.push(row.clone());
        Ok(())
    })?;
    Ok((rows, summary))
}

/// The summary looks back at most this far (tau); up to runs of 5 `MAX_LOOKBACK_TAU` its
/// windows are the stated fractions of the run, beyond that they stop growing, so memory stays
/// bounded however long the run.
pub const MAX_LOOKBACK_TAU: f64 = 200.0;

/// Runs, handing every recorded row to `sink` as it is made (a CSV or .rrd writer), and keeps
/// only the last stretch of the history that the summary reads: memory does not grow with the
/// length of the run. A divergence ends the run and is reported in the summary.
pub fn run_with(
    sim: &mut Simulation,
    options: &RunOptions,
    mut progress: impl FnMut(f64),
    sink: &mut dyn FnMut(&Row) -> Result<()>,
) -> Result<RunSummary> {
    let duration = options.duration_tau;
    if !(duration.is_finite() && duration > 0.0) {
        return Err(PanelError::field(
            "--duration-tau",
            duration,
            "a finite number > 0",
        ));
    }
    let every = options.record_every.max(1);
    let has_controller = sim.has_controller();
    let switch_on = options.switch_on_tau.filter(|_| has_controller);
    if switch_on.is_none() && has_controller {
        sim.switch_controller(true);
    }
    let may_decide = options.stop_when_decided
        && has_controller
        && sim.timing() == ControlTiming::Continuous
        && sim.linear_growth_rate()? < 0.0;
    let start_tau = sim.tau();
    let controlled_from = switch_on.unwrap_or(start_tau);
    let channels = sim.voltages().len();
    let mut stats = VoltageStats::new(channels);
    let mut online = OnlineWindows::new(
        controlled_from,
        has_controller && controlled_from > start_tau,
    );
    let lookback =
        (SETTLED_WINDOW_FRACTION * duration).clamp(SUPPRESSION_CHECK_TAU, MAX_LOOKBACK_TAU);
    let mut trace: std::collections::VecDeque<(f64, f64, f64)> = std::collections::VecDeque::new();
    let row = |sim: &Simulation| Row {
        tau: sim.tau(),
        w_over_h: sim.w_over_h(),
        voltage_v: sim.voltage(),
        voltages_v: sim.voltages().to_vec(),
        eta: sim.eta().to_vec(),
        estimate_w_over_h: sim.estimated_w_over_h(),
    };
    if every != usize::MAX {
        sink(&row(sim))?;
    }
    let mut keep = |sim: &Simulation, trace: &mut std::collections::VecDeque<(f64, f64, f64)>| {
        let (tau, w) = (sim.tau(), sim.w_over_h());
        online.add(tau, w);
        trace.push_back((tau, w, sim.w_dot_over_h()));
        while trace.front().is_some_and(|f| f.0 < tau - lookback) {
            trace.pop_front();
        }
    };
    keep(sim, &mut trace);
    let (mut estimation_sq, mut estimation_count, mut readings_seen) = (0.0, 0u64, 0u64);
    let (mut energy_outside, mut energy_total) = (0.0, 0.0);
    // Only a design basis of its own has energy outside it (and this runs every step).
    let measure_design_energy = sim.has_design_basis();
    let mut diverged = None;
    let mut stopped_early = None;
    let mut stopped_not_suppressed = None;
    let end = start_tau + duration;
    let mut early = EarlyOutcome {
        check_from: end - SUPPRESSION_CHECK_TAU,
        end,
        controlled_from,
        may_decide,
        stop_when_failed: options.stop_when_failed && has_controller,
        failed_check: false,
        undecidable: false,
    };
    let mut last_report = start_tau;
    while sim.tau() + 0.5 * sim.dt() < end {
        if let Some(t) = switch_on {
            if !sim.controller_on() && sim.tau() + 0.5 * sim.dt() >= t {
                sim.switch_controller(true);
            }
        }
        if let Some(reason) = step_or_diverged(sim)? {
            diverged = Some(reason);
            break;
        }
        keep(sim, &mut trace);
        if measure_design_energy {
            let (outside, total) = sim.energy_outside_design();
            energy_outside += outside;
            energy_total += total;
        }
        if let Some((readings, error)) = sim.estimation_error() {
            if readings != readings_seen {
                readings_seen = readings;
                estimation_sq += error * error;
                estimation_count += 1;
            }
        }
        if sim.controller_on() {
            stats.add(sim.voltages(), sim.v_max());
        }
        if sim.steps().is_multiple_of(every as u64) {
            sink(&row(sim))?;
        }
        if sim.tau() - last_report > 0.01 * duration {
            last_report = sim.tau();
            progress((sim.tau() - start_tau) / duration);
        }
        match early.after_step(sim, &trace) {
            Some(EarlyStop::Suppressed(why)) => {
                stopped_early = Some(why);
                break;
            }
            Some(EarlyStop::NotSuppressed(why)) => {
                stopped_not_suppressed = Some(why);
                break;
            }
            None => {}
        }
    }
    // An early stop counts the steps it did not take as 0 V.
    if stopped_early.is_some() {
        let remaining = ((end - sim.tau()) / sim.dt()).round().max(0.0) as u64;
        stats.count += remaining;
    }
    let (taus, ws, rates) = trace_columns(trace.iter());
    let mut summary = summarise(
        &Trace {
            start_tau,
            taus: &taus,
            ws: &ws,
            rates: &rates,
            online: &online,
        },
        &stats,
        sim,
        controlled_from,
        has_controller,
        diverged,
        stopped_early,
        stopped_not_suppressed,
    );
    summary.estimation_rms_error_w_over_h =
        (estimation_count > 0).then(|| (estimation_sq / estimation_count as f64).sqrt());
    summary.out_of_design_energy_fraction = if energy_total > 0.0 {
        energy_outside / energy_total
    } else {
        0.0
    };
    Ok(summary)
}

/// Why a run may stop before its end: its outcome is known.
enum EarlyStop {
    Suppressed(String),
    NotSuppressed(String),
}

/// Watches a run for an outcome that the rest of it cannot change.
struct EarlyOutcome {
    /// The suppression check reads |w/h| over the last `SUPPRESSION_CHECK_TAU` of the run,
    /// which ends within half a step of `end`: a step from `check_from + dt` on is inside that
    /// window however the last step falls, and one at or above the threshold fails the check.
    check_from: f64,
    end: f64,
    controlled_from: f64,
    /// The run may stop once decided (`DECIDED_STATE_NORM`).
    may_decide: bool,
    /// The run may stop once it has failed the check.
    stop_when_failed: bool,
    /// A step of the closed loop inside the check window was at or above the threshold.
    failed_check: bool,
    /// The part of the check window the run has seen fails the check (peaks between steps
    /// included): it can only fail from here, so it is never decided suppressed.
    undecidable: bool,
}

impl EarlyOutcome {
    fn after_step(
        &mut self,
        sim: &Simulation,
        trace: &std::collections::VecDeque<(f64, f64, f64)>,
    ) -> Option<EarlyStop> {
        let (tau, dt) = (sim.tau(), sim.dt());
        // Only with the controller on: a step size that changed at a switch-on inside the
        // window would make `check_from + dt` the wrong margin.
        let in_window = !self.failed_check && sim.controller_on() && tau >= self.check_from + dt;
        let w_over_h = if in_window { sim.w_over_h().abs() } else { 0.0 };
        if in_window && w_over_h >= SUPPRESSION_THRESHOLD_W_OVER_H {
            self.failed_check = true;
            if self.stop_when_failed {
                return Some(EarlyStop::NotSuppressed(format!(
                    "not suppressed at tau = {tau:.3}: |w/h| = {w_over_h:.3e} inside the last {SUPPRESSION_CHECK_TAU} tau of the run, at or above the threshold {SUPPRESSION_THRESHOLD_W_OVER_H}, so the remaining {:.3} tau cannot make it suppressed",
                    self.end - tau
                )));
            }
        }
        // The whole run counts as suppressed only when it has more than the check window of
        // control after its switch-on; it ends no more than half a step before `end`.
        let decided = self.may_decide
            && !self.failed_check
            && !self.undecidable
            && sim.controller_on()
            && self.end - self.controlled_from > SUPPRESSION_CHECK_TAU + dt
            && sim
                .eta()
                .iter()
                .chain(sim.eta_dot())
                .all(|v| v.abs() < DECIDED_STATE_NORM);
        if decided && !passes_check_so_far(trace, self.check_from - dt, tau) {
            self.undecidable = true;
        }
        (decided && !self.undecidable).then(|| {
            EarlyStop::Suppressed(format!(
                "suppressed at tau = {tau:.3}: every modal coordinate and rate below {DECIDED_STATE_NORM:e} with a stable linearised closed loop, so the remaining {:.3} tau only decay",
                self.end - tau
            ))
        })
    }
}

/// Whether |w/h| over [from, to] of the trace (its step samples and the peaks between them,
/// as the suppression check reads them) stays below the threshold: a run decided at `to` may
/// count as suppressed only then, since the part of the check window it ran is what the full
/// run's check would read (the rest only decays). Computed once, when a run is first decided:
/// `from` stays and `to` only grows, so a failure stays one.
fn passes_check_so_far(
    trace: &std::collections::VecDeque<(f64, f64, f64)>,
    from: f64,
    to: f64,
) -> bool {
    if to < from {
        return true;
    }
    let (taus, ws, rates) = trace_columns(trace.iter().filter(|s| s.0 >= from));
    window_peak(&taus, &ws, &rates, from, to) < SUPPRESSION_THRESHOLD_W_OVER_H
}

/// The (tau, w/h, its rate) samples of a run's trace as three columns, for `window_peak`.
fn trace_columns<'a>(
    samples: impl Iterator<Item = &'a (f64, f64, f64)>,
) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let (mut taus, mut ws, mut rates) = (Vec::new(), Vec::new(), Vec::new());
    for &(t, w, r) in samples {
        taus.push(t);
        ws.push(w);
        rates.push(r);
    }
    (taus, ws, rates)
}

/// What the summary needs from the whole run, gathered step by step.
struct OnlineWindows {
    controlled_from: f64,
    /// Peak |w/h| in the `SUPPRESSION_CHECK_TAU` before switch-on (when it comes on later).
    before_switch_on: Option<f64>,
    /// tau of the sample after the last one at or above the suppression threshold, once the
    /// controller is on (None: none was above).
    after_last_above: Option<f64>,
    last_was_above: bool,
}

impl OnlineWindows {
    fn new(controlled_from: f64, switches_on_later: bool) -> OnlineWindows {
        OnlineWindows {
            controlled_from,
            before_switch_on: switches_on_later.then_some(0.0),
            after_last_above: None,
            last_was_above: false,
        }
    }

    fn add(&mut self, tau: f64, w: f64) {
        if let Some(peak) = self.before_switch_on.as_mut() {
            if tau >= self.controlled_from - SUPPRESSION_CHECK_TAU && tau <= self.controlled_from {
                *peak = peak.max(w.abs());
            }
        }
        if tau >= self.controlled_from {
            if self.last_was_above {
                self.after_last_above = Some(tau);
            }
            self.last_was_above = w.abs() >= SUPPRESSION_THRESHOLD_W_OVER_H;
        }
    }
}

/// The kept stretch of the history and the online quantities.
struct Trace<'a> {
    start_tau: f64,
    taus: &'a [f64],
    ws: &'a [f64],
    /// d(w/h)/dtau at the same samples.
    rates: &'a [f64],
    online: &'a OnlineWindows,
}

/// The case-file name of an integrator.
pub fn integrator_name(kind: crate::case::IntegratorKind) -> &'static str {
    match kind {
        crate::case::IntegratorKind::Newmark => "newmark",
        crate::case::IntegratorKind::Rk4 => "rk4",
        crate::case::IntegratorKind::Adaptive => "adaptive",
    }
}

/// Peak |w| over [from, to] of samples of w and its rate w'. Between two samples where w'
/// changes sign the cubic Hermite interpolant (fourth-order accurate) gives the crest, so the
/// peak does not depend on where the samples fall: at 40 samples a period the largest sample
/// alone is up to 0.3 % low, and a parabola through three samples misses a limit cycle's crest
/// (sharpened by its harmonics) by 2e-4.
fn window_peak(taus: &[f64], ws: &[f64], rates: &[f64], from: f64, to: f64) -> f64 {
    let mut peak = 0.0f64;
    let inside = |t: f64| t >= from && t <= to;
    for i in 0..taus.len() {
        if !inside(taus[i]) {
            continue;
        }
        peak = peak.max(ws[i].abs());
        if i + 1 < taus.len() && inside(taus[i + 1]) && rates[i] * rates[i + 1] <= 0.0 {
            peak = peak.max(hermite_extreme(
                taus[i + 1] - taus[i],
                (ws[i], rates[i]),
                (ws[i + 1], rates[i + 1]),
            ));
        }
    }
    peak
}

/// The largest |p| at an interior stationary point of the cubic Hermite interpolant over one
/// interval of length h with values and slopes (w0, r0), (w1, r1); 0 when it has none.
fn hermite_extreme(h: f64, (w0, r0): (f64, f64), (w1, r1): (f64, f64)) -> f64 {
    let (m0, m1) = (h * r0, h * r1);
    // p(s) = w0 + m0 s + c2 s^2 + c3 s^3 on s in [0, 1].
    let c2 = 3.0 * (w1 - w0) - 2.0 * m0 - m1;
    let c3 = 2.0 * (w0 - w1) + m0 + m1;
    let p = |s: f64| w0 + s * (m0 + s * (c2 + s * c3));
    // p'(s) = m0 + 2 c2 s + 3 c3 s^2
    let (a, b, c) = (3.0 * c3, 2.0 * c2, m0);
    let mut best = 0.0f64;
    let mut consider = |s: f64| {
        if (0.0..=1.0).contains(&s) && s.is_finite() {
            best = best.max(p(s).abs());
        }
    };
    if a.abs() < 1e-14 * (b.abs() + c.abs()) {
        if b != 0.0 {
            consider(-c / b);
        }
    } else {
        let disc = b * b - 4.0 * a * c;
        if disc >= 0.0 {
            let q = -0.5 * (b + b.signum() * disc.sqrt());
            if q != 0.0 {
                consider(q / a);
                consider(c / q);
            } else {
                consider(0.0);
            }
        }
    }
    best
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
    trace: &Trace<'_>,
    stats: &VoltageStats,
    sim: &mut Simulation,
    controlled_from: f64,
    has_controller: bool,
    diverged: Option<String>,
    stopped_early: Option<String>,
    stopped_not_suppressed: Option<String>,
) -> RunSummary {
    let (taus, ws, rates) = (trace.taus, trace.ws, trace.rates);
    let t_start = trace.start_tau;
    let t_end = *taus.last().unwrap_or(&t_start);
    let span = t_end - t_start;
    let lco_from = t_end - (SETTLED_WINDOW_FRACTION * span).min(MAX_LOOKBACK_TAU);
    let lco_amplitude = window_peak(taus, ws, rates, lco_from, t_end);
    let c = (SETTLE_COMPARE_FRACTION * span).min(0.5 * MAX_LOOKBACK_TAU);
    let last = window_peak(taus, ws, rates, t_end - c, t_end);
    let before = window_peak(taus, ws, rates, t_end - 2.0 * c, t_end - c);
    let settled =
        diverged.is_none() && (last - before).abs() <= SETTLED_TOLERANCE * last.max(before) + 1e-9;
    let omega = if lco_amplitude > 1e-6 {
        crossing_frequency(taus, ws, lco_from)
    } else {
        None
    };
    let final_amplitude = window_peak(
        taus,
        ws,
        rates,
        t_end - (0.05 * span).min(0.25 * MAX_LOOKBACK_TAU).max(sim.dt()),
        t_end,
    );
    let last_check = window_peak(taus, ws, rates, t_end - SUPPRESSION_CHECK_TAU, t_end);
    let v_max = sim.v_max();
    let controlled = has_controller && stats.count > 0;
    let count = stats.count.max(1) as f64;
    let channels = stats.peak.len().max(1) as f64;
    let suppressed = has_controller.then(|| {
        diverged.is_none()
            && stopped_not_suppressed.is_none()
            && (stopped_early.is_some()
                || (t_end - controlled_from > SUPPRESSION_CHECK_TAU
                    && last_check < SUPPRESSION_THRESHOLD_W_OVER_H))
    });
    // Settling: the first instant after which |w/h| stays below the threshold.
    let settling_tau = (suppressed == Some(true)).then(|| {
        if trace.online.last_was_above {
            t_end - controlled_from
        } else {
            trace
                .online
                .after_last_above
                .map_or(0.0, |t| t - controlled_from)
        }
    });
    let control = timing_label(sim);
    let warnings = warnings(sim);
    RunSummary {
        lco_amplitude_w_over_h: lco_amplitude,
        lco_omega_over_omega0: omega,
        final_amplitude_w_over_h: final_amplitude,
        last_check_peak_w_over_h: last_check,
        settled,
        duration_tau: span,
        duration_s: span / sim.modal().omega0,
        steps: sim.steps(),
        dt_tau: sim.dt(),
        integrator: integrator_name(sim.integrator()).to_string(),
        force_evaluations: sim.force_evaluations(),
        adaptive_steps: sim.adaptive_stats().map(|s| s.accepted),
        rejected_steps: sim.adaptive_stats().map(|s| s.rejected),
        lambda: sim.lambda(),
        t0_c: sim.t0(),
        controller: String::new(),
        observer: sim.observer_kind().name().to_string(),
        estimation_rms_error_w_over_h: None,
        plant_modes: sim.plant_modes(),
        design_modes: sim.design_modes(),
        out_of_design_energy_fraction: 0.0,
        control,
        channels: stats.peak.len(),
        switch_on_tau: has_controller.then_some(controlled_from),
        peak_voltage_v: if controlled {
            stats.peak.iter().copied().fold(0.0, f64::max)
        } else {
            0.0
        },
        peak_voltage_per_channel_v: if controlled {
            stats.peak.clone()
        } else {
            vec![0.0; stats.peak.len()]
        },
        rms_voltage_v: if controlled {
            (stats.sum_sq / (count * channels)).sqrt()
        } else {
            0.0
        },
        saturated_fraction: if controlled {
            stats.saturated as f64 / count
        } else {
            0.0
        },
        suppressed,
        settling_tau,
        open_loop_amplitude_w_over_h: trace.online.before_switch_on,
        v_max_v: v_max,
        diverged,
        stopped_early,
        stopped_not_suppressed,
        warnings,
    }
}

/// Runs open loop (or with the installed controller from the start) for `duration_tau` and
/// returns the summary alone.
pub fn run_summary(sim: &mut Simulation, duration_tau: f64) -> Result<RunSummary> {
    let options = RunOptions {
        record_every: usize::MAX,
        ..RunOptions::new(duration_tau)
    };
    Ok(run(sim, &options, |_| {})?.1)
}

/// min / median / max of a set of values.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Spread {
    pub min: f64,
    pub median: f64,
    pub max: f64,
}

impl Spread {
    /// None for an empty set.
    pub fn of(values: &[f64]) -> Option<Spread> {
        let mut v: Vec<f64> = values.iter().copied().filter(|x| !x.is_nan()).collect();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        let mid = v.len() / 2;
        let median = if v.len() % 2 == 1 {
            v[mid]
        } else {
            0.5 * (v[mid - 1] + v[mid])
        };
        Some(Spread {
            min: v[0],
            median,
            max: v[v.len() - 1],
        })
    }
}

/// One switch-on of the note's experiment.
#[derive(Debug, Clone, Serialize)]
pub struct PhaseTrial {
    pub switch_on_tau: f64,
    /// Where in the limit-cycle period the controller came on, 0..1.
    pub phase: f64,
    pub suppressed: bool,
    pub peak_voltage_v: f64,
    pub peak_voltage_per_channel_v: Vec<f64>,
    pub rms_voltage_v: f64,
    pub saturated_fraction: f64,
    pub settling_tau: Option<f64>,
    pub final_amplitude_w_over_h: f64,
    pub diverged: Option<String>,
    pub stopped_early: bool,
    /// The closed loop stopped once it had failed the suppression check (`NoteDetail::Outcome`).
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub stopped_not_suppressed: bool,
}

/// The note's experiment at one lambda: open loop for `LMAX_SETTLE_TAU`, then the saturated
/// controller (designed at this lambda) switched on at `phases` instants spread over one
/// limit-cycle period, each run for `LMAX_CONTROL_TAU`.
#[derive(Debug, Clone, Serialize)]
pub struct NoteExperiment {
    pub lambda: f64,
    pub controller: String,
    pub channels: usize,
    pub control: String,
    pub v_max_v: f64,
    pub dt_tau: f64,
    /// Peak |w/h| over the last `SUPPRESSION_CHECK_TAU` of the open-loop phase.
    pub open_loop_amplitude_w_over_h: f64,
    /// Period the switch-on phases are spread over: the limit cycle's, or (without one) that of
    /// the least-damped linear root.
    pub period_tau: Option<f64>,
    /// Largest unsaturated command over one period of the open-loop limit cycle, V.
    pub demand_peak_v: Option<f64>,
    /// Largest real part of the linearised loop (closed with the controller), omega0 units.
    pub linear_growth_rate: f64,
    pub suppressed_fraction: f64,
    pub peak_voltage_v: Option<Spread>,
    pub rms_voltage_v: Option<Spread>,
    pub saturated_fraction: Option<Spread>,
    /// Over the suppressed switch-ons.
    pub settling_tau: Option<Spread>,
    /// Set when the open-loop phase itself diverged (no switch-on happened).
    pub open_loop_diverged: Option<String>,
    pub trials: Vec<PhaseTrial>,
    pub warnings: Vec<String>,
    /// Evaluations of the plant's nonlinear force (its right-hand sides) the experiment took:
    /// its open loop once, the closed loop after each switch-on, and one for the acceleration
    /// wherever the state or the loop was set. A feedback-linearising law and the EKF evaluate
    /// their design model's force on top of these.
    pub force_evaluations: u64,
}

/// What a note experiment reports beyond each switch-on's outcome.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NoteDetail {
    /// The outcome alone (lambda_max's trials): a switch-on that has failed the suppression
    /// check stops there (`RunOptions::stop_when_failed`), so its voltage statistics cover the
    /// closed loop up to that instant; every outcome is the one the full run gives.
    Outcome,
    /// Every switch-on's whole closed loop and its voltage statistics (`compare`).
    Full,
    /// As `Full`, and the controller's unsaturated demand over one open-loop period.
    FullWithDemand,
}

/// Runs the note's experiment at `lambda` with `phases` switch-on instants (see
/// [`NoteExperiment`]), reporting `detail`.
pub fn note_experiment(
    built: &BuiltCase,
    spec: &RunSpec,
    lambda: f64,
    phases: usize,
    detail: NoteDetail,
) -> Result<NoteExperiment> {
    let with_demand = detail == NoteDetail::FullWithDemand;
    if phases == 0 {
        return Err(PanelError::field("--phases", 0, "an integer >= 1"));
    }
    let mut sim = simulation_for(built, &spec.at_lambda(lambda))?;
    let has_controller = sim.has_controller();
    let linear_growth_rate = sim.linear_growth_rate()?;
    let warnings = warnings(&mut sim);
    let controller = spec.control.controller.name().to_string();
    let channels = sim.voltages().len();
    // Open loop to the settled limit cycle, keeping its last stretch for the period.
    let mut taus = Vec::new();
    let mut ws = Vec::new();
    let mut rates = Vec::new();
    let record_from = LMAX_SETTLE_TAU - 2.0 * SUPPRESSION_CHECK_TAU;
    let mut open_loop_diverged = None;
    while sim.tau() + 0.5 * sim.dt() < LMAX_SETTLE_TAU {
        if let Some(reason) = step_or_diverged(&mut sim)? {
            open_loop_diverged = Some(reason);
            break;
        }
        if sim.tau() >= record_from {
            taus.push(sim.tau());
            ws.push(sim.w_over_h());
            rates.push(sim.w_dot_over_h());
        }
    }
    let open_loop_amplitude = window_peak(
        &taus,
        &ws,
        &rates,
        LMAX_SETTLE_TAU - SUPPRESSION_CHECK_TAU,
        f64::INFINITY,
    );
    let base = NoteExperiment {
        lambda,
        controller,
        channels,
        control: timing_label(&sim),
        v_max_v: sim.v_max(),
        dt_tau: sim.dt(),
        open_loop_amplitude_w_over_h: open_loop_amplitude,
        period_tau: None,
        demand_peak_v: None,
        linear_growth_rate,
        suppressed_fraction: 0.0,
        peak_voltage_v: None,
        rms_voltage_v: None,
        saturated_fraction: None,
        settling_tau: None,
        open_loop_diverged: None,
        trials: Vec::new(),
        warnings,
        force_evaluations: 0,
    };
    if let Some(reason) = open_loop_diverged {
        return Ok(NoteExperiment {
            open_loop_diverged: Some(reason),
            force_evaluations: sim.force_evaluations(),
            ..base
        });
    }
    let period_tau = if open_loop_amplitude > 1e-6 {
        crossing_frequency(&taus, &ws, record_from)
    } else {
        None
    }
    .or_else(|| least_damped_frequency(&sim))
    .map(|omega| 2.0 * std::f64::consts::PI / omega);
    // Switch-on instants over one period; the demand over the same period, open loop.
    let settle = sim.tau();
    let span = period_tau.unwrap_or(0.0);
    let offsets: Vec<f64> = (0..phases)
        .map(|k| span * k as f64 / phases as f64)
        .collect();
    let mut forks = Vec::with_capacity(phases);
    let mut demand = 0.0f64;
    let mut command = vec![0.0; channels];
    let follow_to = if with_demand {
        settle + span
    } else {
        settle + offsets[phases - 1]
    };
    let mut next = 0;
    loop {
        while next < phases && sim.tau() + 0.5 * sim.dt() >= settle + offsets[next] {
            forks.push((offsets[next], sim.clone()));
            next += 1;
        }
        if with_demand && has_controller {
            sim.commanded_voltages(&mut command);
            demand = command.iter().fold(demand, |d, v| d.max(v.abs()));
        }
        if next >= phases && sim.tau() + 0.5 * sim.dt() >= follow_to {
            break;
        }
        if sim.step().is_err() {
            break;
        }
    }
    let trials: Vec<(u64, PhaseTrial)> = par_map(&forks, &|(offset, fork)| {
        let mut fork = fork.clone();
        let switch_on_tau = fork.tau();
        let evaluations_before = fork.force_evaluations();
        let options = RunOptions {
            record_every: usize::MAX,
            stop_when_decided: true,
            stop_when_failed: detail == NoteDetail::Outcome,
            ..RunOptions::new(LMAX_CONTROL_TAU)
        };
        let (_, s) = run(&mut fork, &options, |_| {})?;
        let suppressed = s.suppressed.unwrap_or(
            s.diverged.is_none() && s.last_check_peak_w_over_h < SUPPRESSION_THRESHOLD_W_OVER_H,
        );
        let closed_loop_evaluations = s.force_evaluations.saturating_sub(evaluations_before);
        Ok((
            closed_loop_evaluations,
            PhaseTrial {
                switch_on_tau,
                phase: if span > 0.0 { offset / span } else { 0.0 },
                suppressed,
                peak_voltage_v: s.peak_voltage_v,
                peak_voltage_per_channel_v: s.peak_voltage_per_channel_v,
                rms_voltage_v: s.rms_voltage_v,
                saturated_fraction: s.saturated_fraction,
                settling_tau: s.settling_tau,
                final_amplitude_w_over_h: s.final_amplitude_w_over_h,
                diverged: s.diverged,
                stopped_early: s.stopped_early.is_some(),
                stopped_not_suppressed: s.stopped_not_suppressed.is_some(),
            },
        ))
    })?;
    let force_evaluations = sim.force_evaluations() + trials.iter().map(|(e, _)| e).sum::<u64>();
    let trials: Vec<PhaseTrial> = trials.into_iter().map(|(_, t)| t).collect();
    let of = |f: &dyn Fn(&PhaseTrial) -> Option<f64>| {
        Spread::of(&trials.iter().filter_map(f).collect::<Vec<f64>>())
    };
    Ok(NoteExperiment {
        period_tau,
        demand_peak_v: (with_demand && has_controller).then_some(demand),
        suppressed_fraction: trials.iter().filter(|t| t.suppressed).count() as f64
            / trials.len().max(1) as f64,
        peak_voltage_v: of(&|t| Some(t.peak_voltage_v)),
        rms_voltage_v: of(&|t| Some(t.rms_voltage_v)),
        saturated_fraction: of(&|t| Some(t.saturated_fraction)),
        settling_tau: of(&|t| t.settling_tau),
        trials,
        force_evaluations,
        ..base
    })
}

/// |Im| of the open-loop root with the largest real part, when it oscillates.
fn least_damped_frequency(sim: &Simulation) -> Option<f64> {
    let a = sim.modal().state_matrix(sim.lambda(), sim.t0());
    let eig = crate::flutter::eigenvalues(&a, "least-damped root").ok()?;
    let top = eig.iter().max_by(|a, b| a.re.total_cmp(&b.re))?;
    (top.im.abs() > 1e-9).then_some(top.im.abs())
}

/// One lambda of the scan, compactly.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct TrialPoint {
    pub lambda: f64,
    pub suppressed: bool,
    pub suppressed_fraction: f64,
    pub open_loop_amplitude_w_over_h: f64,
    /// Largest peak voltage over the switch-on phases, each over the closed loop it ran: a
    /// switch-on that failed the suppression check stopped there (`NoteDetail::Outcome`).
    pub peak_voltage_v: f64,
    /// Some phase diverged before its outcome was known.
    pub diverged: bool,
    /// What the trial cost: evaluations of the plant's nonlinear force (`NoteExperiment`); 0
    /// in a study part written before trials were counted.
    #[serde(default)]
    pub force_evaluations: u64,
}

#[derive(Debug, Clone)]
pub struct LambdaMaxOptions {
    /// Upper end of the scan.
    pub lambda_to: f64,
    /// Grid step of the scan; None: `resolution_of_lambda_cr` times lambda_cr.
    pub resolution: Option<f64>,
    /// The default grid step as a fraction of lambda_cr (`LMAX_RESOLUTION_OF_LAMBDA_CR`).
    pub resolution_of_lambda_cr: f64,
    /// Each boundary is bisected until its bracket is narrower than this fraction.
    pub tolerance: f64,
    /// A lambda counts as suppressed when every one of this many switch-on phases is.
    pub phases: usize,
    /// Stop at the first unsuppressed grid point (the app's readout needs only lambda_max).
    pub first_interval_only: bool,
}

impl Default for LambdaMaxOptions {
    fn default() -> Self {
        LambdaMaxOptions {
            lambda_to: LMAX_SCAN_TO,
            resolution: None,
            resolution_of_lambda_cr: LMAX_RESOLUTION_OF_LAMBDA_CR,
            tolerance: LMAX_TOLERANCE,
            phases: 1,
            first_interval_only: false,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct LambdaMax {
    pub controller: String,
    pub channels: usize,
    pub control: String,
    pub lambda_cr: f64,
    /// Upper end of the suppressible interval that starts at lambda_cr; None when there is none.
    pub lambda_max: Option<f64>,
    /// [highest lambda suppressed, lowest lambda not suppressed above it] of that interval.
    pub bracket: Option<[f64; 2]>,
    /// Every suppressible interval of the scanned range, [lo, hi].
    pub intervals: Vec<[f64; 2]>,
    pub interval_brackets: Vec<Interval>,
    /// Grid step of the scan (absolute, lambda).
    pub resolution: f64,
    pub lambda_to: f64,
    pub tolerance: f64,
    pub phases: usize,
    pub v_max_v: f64,
    /// A plain sentence when lambda_max is None or the scan stopped early.
    pub message: Option<String>,
    /// Settings that make the answer doubtful, checked at the top of the scan (`warnings`).
    pub warnings: Vec<String>,
    pub trials: Vec<TrialPoint>,
    /// Modes of the simulated plant and of the controller's design model
    /// (`control.design_basis`).
    #[serde(default)]
    pub plant_modes: usize,
    #[serde(default)]
    pub design_modes: usize,
    /// Evaluations of the plant's nonlinear force (its right-hand sides) over every trial of
    /// the scan, and the multiply-adds of one evaluation's pair product g = C x,
    /// (N(N+1)/2)^2: together, most of an LQR scan's arithmetic (docs/benchmarks.md sets them
    /// beside the machine's peak). A feedback-linearising law and the EKF evaluate their
    /// design model's force on top of these (FL: once more per step, and per right-hand side
    /// too except in RK4's whole step on the plant's own model, which hands it the plant's).
    /// None when a trial was not counted (a study part written before trials were).
    #[serde(default)]
    pub force_evaluations: Option<u64>,
    #[serde(default)]
    pub multiply_adds_per_force: u64,
}

/// The suppressible intervals of lambda over [lambda_cr, lambda_to]: the note's experiment
/// (`note_experiment`) at every point of a grid, each boundary bisected to the tolerance; each
/// trial is reported to `control`, which can stop the scan before its next trial.
pub fn lambda_max(
    built: &BuiltCase,
    run: &RunSpec,
    options: &LambdaMaxOptions,
    control: &RunControl<TrialPoint>,
) -> Result<LambdaMax> {
    let (lambda_cr, range) = lambda_max_range(built, run, options)?;
    let result = scan(range, options.first_interval_only, |lambda| {
        lambda_max_trial(built, run, options, lambda, control)
    })?;
    lambda_max_from_scan(built, run, options, lambda_cr, result)
}

/// lambda_cr and the scan grid of a lambda_max search (checks the controller and the options).
pub fn lambda_max_range(
    built: &BuiltCase,
    run: &RunSpec,
    options: &LambdaMaxOptions,
) -> Result<(f64, ScanRange)> {
    if run.control.controller == crate::case::ControllerKind::None {
        return Err(PanelError::field(
            "control.controller",
            "none",
            "lqr or fl for a lambda_max search",
        ));
    }
    if options.phases == 0 {
        return Err(PanelError::field("--phases", 0, "an integer >= 1"));
    }
    let lambda_cr = crate::flutter::flutter_boundary(&built.modal, run.point.t0)?
        .ok_or_else(|| {
            PanelError::Model("the panel does not flutter: no lambda_max to search".into())
        })?
        .lambda_cr;
    let resolution = options
        .resolution
        .unwrap_or(options.resolution_of_lambda_cr * lambda_cr);
    let range = ScanRange {
        from: lambda_cr,
        to: options.lambda_to,
        resolution,
        tolerance: options.tolerance,
    };
    range.validate()?;
    Ok((lambda_cr, range))
}

/// Grid points `block` of the lambda_max scan, with the boundaries that start there bisected:
/// one shard of the full scan (see `scan::scan_block`; `first_interval_only` does not split).
pub fn lambda_max_block(
    built: &BuiltCase,
    run: &RunSpec,
    options: &LambdaMaxOptions,
    block: std::ops::Range<usize>,
    control: &RunControl<TrialPoint>,
) -> Result<ScanBlock<TrialPoint>> {
    if options.first_interval_only {
        return Err(PanelError::field(
            "first_interval_only",
            true,
            "false: a scan that stops at its first failure cannot be split into blocks",
        ));
    }
    let (_, range) = lambda_max_range(built, run, options)?;
    scan_block(range, block, |lambda| {
        lambda_max_trial(built, run, options, lambda, control)
    })
}

fn lambda_max_trial(
    built: &BuiltCase,
    run: &RunSpec,
    options: &LambdaMaxOptions,
    lambda: f64,
    control: &RunControl<TrialPoint>,
) -> Result<(bool, TrialPoint)> {
    control.check_cancelled()?;
    let e = note_experiment(built, run, lambda, options.phases, NoteDetail::Outcome)?;
    let point = TrialPoint {
        lambda,
        suppressed: e.suppressed_fraction >= 1.0,
        suppressed_fraction: e.suppressed_fraction,
        open_loop_amplitude_w_over_h: e.open_loop_amplitude_w_over_h,
        peak_voltage_v: e.peak_voltage_v.map_or(0.0, |s| s.max),
        diverged: e.open_loop_diverged.is_some() || e.trials.iter().any(|t| t.diverged.is_some()),
        force_evaluations: e.force_evaluations,
    };
    control.report(point.clone());
    Ok((point.suppressed, point))
}

/// The search's answer from its scan (run whole, or assembled from blocks).
pub fn lambda_max_from_scan(
    built: &BuiltCase,
    run: &RunSpec,
    options: &LambdaMaxOptions,
    lambda_cr: f64,
    result: ScanResult<TrialPoint>,
) -> Result<LambdaMax> {
    let resolution = result.range.resolution;
    let first = result
        .intervals
        .first()
        .filter(|i| i.lower_bracket[0] == lambda_cr && i.lo == lambda_cr);
    let lambda_max = first.map(|i| i.hi);
    let bracket = first.map(|i| i.upper_bracket);
    let message = match (first, result.intervals.is_empty()) {
        (Some(i), _) if i.upper_bracket[0] == i.upper_bracket[1] => Some(format!(
            "suppressed up to the end of the scan, lambda = {:.1}: raise --lambda-to to find lambda_max",
            i.hi
        )),
        (Some(_), _) => None,
        (None, true) if options.first_interval_only => Some(format!(
            "lambda just above lambda_cr = {lambda_cr:.2} is not suppressed, so there is no lambda_max (the scan stopped there)"
        )),
        (None, true) => Some(format!(
            "no lambda in [{lambda_cr:.2}, {:.1}] is suppressed: there is no lambda_max",
            options.lambda_to
        )),
        (None, false) => Some(format!(
            "lambda just above lambda_cr = {lambda_cr:.2} is not suppressed, so there is no lambda_max; suppressible intervals further up are listed"
        )),
    };
    let controller = run.control.controller.name().to_string();
    let mut sim = simulation_for(built, &run.at_lambda(options.lambda_to))?;
    let warnings = warnings(&mut sim);
    Ok(LambdaMax {
        controller,
        channels: built.modal.channels(),
        control: timing_label(&sim),
        lambda_cr,
        lambda_max,
        bracket,
        intervals: result.intervals.iter().map(|i| [i.lo, i.hi]).collect(),
        interval_brackets: result.intervals.clone(),
        resolution,
        lambda_to: options.lambda_to,
        tolerance: options.tolerance,
        phases: options.phases,
        v_max_v: run.control.v_max,
        message: if options.first_interval_only && lambda_max.is_some() {
            message.or(Some(
                "the scan stopped at the first unsuppressed lambda; higher intervals were not searched".into(),
            ))
        } else {
            message
        },
        warnings,
        // A trial always costs evaluations: 0 is a trial read from a study part written
        // before trials were counted, and then the total is unknown.
        force_evaluations: result
            .points
            .iter()
            .map(|p| Some(p.detail.force_evaluations).filter(|&e| e > 0))
            .sum(),
        multiply_adds_per_force: built.modal.cubic.pair_product_multiply_adds(),
        trials: result.points.into_iter().map(|p| p.detail).collect(),
        plant_modes: sim.plant_modes(),
        design_modes: sim.design_modes(),
    })
}

/// One row of `compare`.
#[derive(Debug, Clone, Serialize)]
pub struct CompareRow {
    pub controller: String,
    pub channels: usize,
    pub suppressed_fraction: f64,
    pub peak_voltage_v: Option<Spread>,
    pub demand_peak_v: Option<f64>,
    /// Median over the switch-on phases.
    pub rms_voltage_v: Option<f64>,
    pub saturated_fraction: Option<f64>,
    /// Median over the suppressed switch-ons.
    pub settling_tau: Option<f64>,
    pub linear_growth_rate: f64,
    pub open_loop_amplitude_w_over_h: f64,
    pub experiment: NoteExperiment,
}

#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    pub lambda: f64,
    pub t0_c: f64,
    pub v_max_v: f64,
    pub phases: usize,
    pub lambda_cr: Option<f64>,
    /// Where the controllers' state comes from: "none" (exact), "kalman" or "ekf".
    pub observer: String,
    pub rows: Vec<CompareRow>,
    /// The closed-loop basis warning (`analysis::closed_loop_basis_warning`), if any.
    pub warnings: Vec<String>,
    /// Modes of the simulated plant and of the controllers' design model
    /// (`control.design_basis`).
    pub plant_modes: usize,
    pub design_modes: usize,
}

/// The case with every patch on channel 0 (one shared voltage).
pub fn single_channel(case: &Case) -> Case {
    let mut c = case.clone();
    for p in &mut c.pzt.patches {
        p.channel = 0;
    }
    c
}

/// The note's experiment at one lambda for none / LQR / FL, on one channel and (when the case
/// has more) on all of the case's channels.
pub fn compare(case: &Case, lambda: f64, phases: usize) -> Result<Comparison> {
    use crate::case::ControllerKind;
    if phases == 0 {
        return Err(PanelError::field("--phases", 0, "an integer >= 1"));
    }
    let m = case.channel_count();
    let mut variants = vec![single_channel(case)];
    if m > 1 {
        variants.push(case.clone());
    }
    let mut rows = Vec::new();
    let mut lambda_cr = None;
    let mut warnings = Vec::new();
    let mut modes = (0, 0);
    for (v, variant) in variants.iter().enumerate() {
        let built = BuiltCase::build(variant)?;
        modes = (built.modal.n, built.design_modal().n);
        if v == 0 {
            lambda_cr = crate::flutter::flutter_boundary(&built.modal, case.thermal.t0)?
                .map(|f| f.lambda_cr);
            if let Some(lambda_cr) = lambda_cr {
                warnings.extend(crate::analysis::closed_loop_basis_warning(
                    &built.model,
                    lambda_cr,
                )?);
            }
        }
        let kinds: &[ControllerKind] = if v == 0 {
            &[
                ControllerKind::None,
                ControllerKind::Lqr,
                ControllerKind::Fl,
            ]
        } else {
            &[ControllerKind::Lqr, ControllerKind::Fl]
        };
        let variant_run = variant.run_spec();
        for &kind in kinds {
            let e = note_experiment(
                &built,
                &variant_run.with_controller(kind),
                lambda,
                phases,
                NoteDetail::FullWithDemand,
            )?;
            rows.push(CompareRow {
                controller: e.controller.clone(),
                channels: built.modal.channels(),
                suppressed_fraction: e.suppressed_fraction,
                peak_voltage_v: e.peak_voltage_v,
                demand_peak_v: e.demand_peak_v,
                rms_voltage_v: e.rms_voltage_v.map(|s| s.median),
                saturated_fraction: e.saturated_fraction.map(|s| s.median),
                settling_tau: e.settling_tau.map(|s| s.median),
                linear_growth_rate: e.linear_growth_rate,
                open_loop_amplitude_w_over_h: e.open_loop_amplitude_w_over_h,
                experiment: e,
            });
        }
    }
    Ok(Comparison {
        lambda,
        t0_c: case.thermal.t0,
        v_max_v: case.v_max(),
        phases,
        lambda_cr,
        observer: case.control.observer.name().to_string(),
        rows,
        warnings,
        plant_modes: modes.0,
        design_modes: modes.1,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// lambda_max's trials stop a closed loop once it has failed the suppression check; every
    /// switch-on must still get the outcome of its whole 40 tau. LQR at lambdas in and between
    /// the note basis's suppressible intervals (a hole at 1251.5, single points beyond), and
    /// FL, which settles more slowly (9 tau after switch-on at lambda 240, 10 at 480: a check
    /// that started 20 tau early would fail them), two phases each.
    #[test]
    fn trials_that_stop_at_their_failure_keep_the_outcome_of_the_whole_run() {
        use crate::case::ControllerKind::{Fl, Lqr};
        let case = Case::paper_note_basis();
        let built = BuiltCase::build(&case).unwrap();
        let (mut suppressed, mut failed) = (0, 0);
        let trials = [
            (Lqr, 600.0),
            (Lqr, 1251.5),
            (Lqr, 1260.0),
            (Lqr, 1450.0),
            (Lqr, 1500.0),
            (Fl, 240.0),
            (Fl, 480.0),
            (Fl, 500.0),
        ];
        for (controller, lambda) in trials {
            let spec = case.run_spec().with_controller(controller);
            let full = note_experiment(&built, &spec, lambda, 2, NoteDetail::Full).unwrap();
            let outcome = note_experiment(&built, &spec, lambda, 2, NoteDetail::Outcome).unwrap();
            for (f, o) in full.trials.iter().zip(&outcome.trials) {
                assert_eq!(f.suppressed, o.suppressed, "lambda {lambda}: {f:?} / {o:?}");
                assert_eq!(f.stopped_early, o.stopped_early, "lambda {lambda}");
                assert!(!f.stopped_not_suppressed);
                assert_eq!(
                    o.stopped_not_suppressed, !o.suppressed,
                    "lambda {lambda}: {o:?}"
                );
                if f.suppressed {
                    suppressed += 1;
                } else {
                    failed += 1;
                }
            }
            assert_eq!(full.suppressed_fraction, outcome.suppressed_fraction);
            if full.suppressed_fraction < 1.0 {
                assert!(outcome.force_evaluations < full.force_evaluations);
            }
        }
        assert!(suppressed > 0 && failed > 0, "{suppressed} / {failed}");
    }

    /// The part of the check window a decided run has seen: a crest between two steps counts
    /// (the check reads the Hermite interpolant's peaks), steps before `from` do not, and an
    /// empty stretch passes.
    #[test]
    fn a_decided_run_reads_the_peaks_between_its_steps() {
        let trace = |samples: &[(f64, f64, f64)]| {
            samples
                .iter()
                .copied()
                .collect::<std::collections::VecDeque<_>>()
        };
        // w rises through 0.0095 to 0.0095 with slopes that put a crest of about 0.0104
        // between the two steps: both steps below the threshold, the interpolant above it.
        let crest = trace(&[(1.0, 0.0, 0.0), (2.0, 0.0095, 0.004), (3.0, 0.0095, -0.004)]);
        assert!(window_peak(&[2.0, 3.0], &[0.0095, 0.0095], &[0.004, -0.004], 2.0, 3.0) > 0.01);
        assert!(!passes_check_so_far(&crest, 1.5, 3.0));
        assert!(passes_check_so_far(&crest, 1.5, 2.0));
        let early = trace(&[(1.0, 0.5, 0.0), (2.0, 0.001, 0.0), (3.0, 0.001, 0.0)]);
        assert!(passes_check_so_far(&early, 1.5, 3.0));
        assert!(!passes_check_so_far(&early, 0.5, 3.0));
        assert!(passes_check_so_far(&early, 4.0, 3.0));
    }

    /// A run that may stop once it is decided must give the outcome of the run that does not.
    /// LQR from tau 0 brings |w/h| below the threshold at tau 0.21 and the state below
    /// `DECIDED_STATE_NORM` within a few tau; over 10.1 tau the suppression check reads
    /// [0.1, 10.1], which holds the first 0.1 tau of the transient, so the whole run is not
    /// suppressed, and an early decision must not say it is (it did before: here the steps
    /// above the threshold in the window block it). Over 10.5 tau the window starts after the
    /// transient. A run of 9.5 tau is too short to count (it needs more than 10 tau of
    /// control), even from an initial deflection already below the threshold.
    /// `passes_check_so_far`, which reads the peaks between steps, has a test of its own.
    #[test]
    fn a_decided_run_counts_as_suppressed_only_where_the_whole_run_does() {
        let case = Case::paper_note_basis();
        let built = BuiltCase::build(&case).unwrap();
        let spec = case
            .run_spec()
            .at_lambda(600.0)
            .with_controller(crate::case::ControllerKind::Lqr);
        let mut small = case.clone();
        small.simulation.initial_w_over_h = 0.001;
        let small_spec = small
            .run_spec()
            .at_lambda(600.0)
            .with_controller(crate::case::ControllerKind::Lqr);
        for (duration, spec, expected) in [
            (10.1, &spec, false),
            (10.5, &spec, true),
            (9.5, &small_spec, false),
        ] {
            let outcome = |stop_when_decided: bool| {
                let mut sim = simulation_for(&built, spec).unwrap();
                let options = RunOptions {
                    record_every: usize::MAX,
                    stop_when_decided,
                    ..RunOptions::new(duration)
                };
                run(&mut sim, &options, |_| {}).unwrap().1
            };
            let (whole, may_stop) = (outcome(false), outcome(true));
            assert_eq!(
                whole.suppressed,
                Some(expected),
                "{duration} tau: {whole:?}"
            );
            assert_eq!(
                may_stop.suppressed, whole.suppressed,
                "{duration} tau: {may_stop:?}"
            );
            assert_eq!(may_stop.stopped_early.is_some(), expected, "{duration} tau");
        }
    }

    /// A limit-cycle-like wave (a cosine with a third harmonic, which sharpens its crests)
    /// sampled 40 times a period with no sample on a crest: the largest sample is 0.3 % low,
    /// the Hermite-refined peak within 3e-5 of the crest found on a fine grid (its error bound,
    /// h^4 max|w''''| / 384, is 2.8e-5 here).
    #[test]
    fn window_peak_does_not_depend_on_the_sampling() {
        let w = |t: f64| 1.7 * t.cos() + 0.2 * (3.0 * t).cos();
        let rate = |t: f64| -1.7 * t.sin() - 0.6 * (3.0 * t).sin();
        let crest = (0..200_000)
            .map(|i| w(i as f64 * 1e-5 - 1.0).abs())
            .fold(0.0, f64::max);
        let dt = 2.0 * std::f64::consts::PI / 40.0;
        let taus: Vec<f64> = (0..400).map(|i| i as f64 * dt + 0.5 * dt).collect();
        let ws: Vec<f64> = taus.iter().map(|&t| w(t)).collect();
        let rates: Vec<f64> = taus.iter().map(|&t| rate(t)).collect();
        let largest_sample = ws.iter().fold(0.0f64, |a, w| a.max(w.abs()));
        assert!(crest - largest_sample > 2e-3 * crest);
        let peak = window_peak(&taus, &ws, &rates, 0.0, f64::INFINITY);
        assert!(
            (peak - crest).abs() < 3e-5 * crest,
            "peak {peak}, crest {crest}"
        );
    }

    /// A trial's cost in evaluations of the plant's force is four (RK4's stages) per step of
    /// its 60 tau of open loop, of the open loop followed to the last phase's switch-on, and of
    /// each switch-on's closed loop, plus one for the acceleration wherever the state or the
    /// loop is set: twice when the simulation is built (the initial deflection, the
    /// controller) and once at each switch-on. Where the controller does not suppress the
    /// limit cycle, the closed loop runs its whole 40 tau, so at a fixed step the count is
    /// known in closed form.
    #[test]
    fn a_trial_costs_four_force_evaluations_per_step() {
        let mut case = Case::paper_note_basis();
        let dt = 0.0015;
        case.simulation.dt_tau = dt;
        let built = BuiltCase::build(&case).unwrap();
        let spec = case
            .run_spec()
            .with_controller(crate::case::ControllerKind::Lqr);
        for phases in [1, 3] {
            let e = note_experiment(&built, &spec, 1500.0, phases, NoteDetail::Full).unwrap();
            assert!(
                e.trials
                    .iter()
                    .all(|t| !t.suppressed && !t.stopped_early && t.diverged.is_none()),
                "the premise: the limit cycle at lambda 1500 is not suppressed, {:?}",
                e.trials
            );
            let last_offset = e.period_tau.unwrap() * (phases - 1) as f64 / phases as f64;
            let open_steps = (LMAX_SETTLE_TAU / dt).round() + (last_offset / dt).round();
            let closed_steps = phases as f64 * (LMAX_CONTROL_TAU / dt).round();
            let expected = 4.0 * (open_steps + closed_steps) + 2.0 + phases as f64;
            assert_eq!(e.force_evaluations as f64, expected, "{phases} phase(s)");
        }
    }

    /// A run specification holds no model: a case runs on a built model through its operating
    /// point, control and simulation settings, and applying a case's run to another case of
    /// the same model gives that case. Where a case itself meets a built model (the
    /// explorer's studies, a study file's shards) only those sections and T0 (where the basis
    /// was chosen at another T0) may differ; another mesh, modes or sensor is another model,
    /// and the error names the section.
    #[test]
    fn a_case_of_another_model_is_refused_by_name() {
        let case = Case::paper();
        let built = BuiltCase::build(&case).unwrap();
        let mut run = case.clone();
        run.aero.lambda = 700.0;
        run.thermal.t0 = 5.0;
        run.control.controller = crate::case::ControllerKind::Lqr;
        run.simulation.dt_tau = 1e-3;
        run.set_v_max(150.0);
        assert!(built.check_case(&run).is_ok());
        assert!(simulation_for(&built, &run.run_spec()).is_ok());
        let mut applied = case.clone();
        applied.set_run_spec(&run.run_spec());
        assert_eq!(applied, run);
        applied.set_run_spec(&case.run_spec());
        assert_eq!(applied, case);
        let refused = |change: &dyn Fn(&mut Case)| {
            let mut other = case.clone();
            change(&mut other);
            match built.check_case(&other) {
                Err(PanelError::ModelMismatch { section }) => section,
                Err(e) => panic!("another error: {e}"),
                Ok(()) => panic!("accepted"),
            }
        };
        assert_eq!(refused(&|c| c.mesh.nx = 8), "mesh");
        // The explorer's studies refuse it once, up front.
        let mut coarse = run.clone();
        coarse.mesh.nx = 8;
        let loci = crate::explorer::Study::Loci(crate::explorer::LociSpec::default());
        assert!(matches!(
            crate::explorer::StudyPlan::new(&built, &coarse, &loci),
            Err(PanelError::ModelMismatch { section: "mesh" })
        ));
        assert_eq!(refused(&|c| c.modes.count = 6), "modes");
        assert_eq!(refused(&|c| c.aero.ca = 0.0), "aero.ca");
        assert_eq!(
            refused(&|c| c.sensors.push(crate::case::Sensor::Displacement {
                x_over_a: 0.75,
                y_over_b: 0.5,
                noise: 1e-3,
            })),
            "sensors"
        );
    }
}
