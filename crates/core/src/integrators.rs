//! The three integrators compared at equal accuracy on one limit cycle: for each, the cheapest
//! setting on a ladder (the step halved, or the tolerance tightened) whose limit-cycle
//! amplitude is within a target of a tightly converged reference, with its steps, force
//! evaluations and wall time. The `integrators` command prints it; the README quotes it.

use serde::Serialize;

use crate::analysis::BuiltCase;
use crate::case::{Case, IntegratorKind, RunSpec};
use crate::error::{PanelError, Result};
use crate::experiment::{integrator_name, run_summary, simulation_for};

/// The reference: the adaptive integrator at this tolerance.
pub const REFERENCE_RTOL: f64 = 1e-10;
/// Fixed-step ladders go down to the default step over 2^this.
const MAX_HALVINGS: u32 = 6;
const RTOL_LADDER: [f64; 8] = [1e-3, 3e-4, 1e-4, 3e-5, 1e-5, 3e-6, 1e-6, 1e-7];

#[derive(Debug, Clone, Serialize)]
pub struct IntegratorRow {
    pub integrator: String,
    /// "default" for the setting a case gets when it does not set dt_tau or rtol.
    pub setting: String,
    pub dt_tau: f64,
    pub rtol: Option<f64>,
    /// Steps the integrator took (the adaptive one: accepted and rejected).
    pub steps: u64,
    pub force_evaluations: u64,
    pub wall_s: f64,
    /// Physical seconds simulated per wall second.
    pub real_time_factor: f64,
    pub lco_amplitude_w_over_h: f64,
    /// |amplitude - reference|.
    pub error: f64,
    pub meets_target: bool,
}

#[derive(Debug, Clone, Serialize)]
pub struct IntegratorComparison {
    pub lambda: f64,
    pub duration_tau: f64,
    pub duration_s: f64,
    pub target: f64,
    pub reference_amplitude_w_over_h: f64,
    pub reference: String,
    /// Per integrator: its default setting, then the cheapest setting on its ladder that
    /// meets the target (fixed-step ones only when the default does not).
    pub rows: Vec<IntegratorRow>,
}

fn measure(built: &BuiltCase, run: &RunSpec, duration_tau: f64) -> Result<(IntegratorRow, f64)> {
    let mut sim = simulation_for(built, run)?;
    let started = web_time::Instant::now();
    let summary = run_summary(&mut sim, duration_tau)?;
    let wall_s = started.elapsed().as_secs_f64();
    if let Some(reason) = summary.diverged {
        return Err(PanelError::Diverged {
            tau: sim.tau(),
            time_s: sim.tau() / sim.modal().omega0,
            step: sim.steps(),
            reason,
        });
    }
    let adaptive = sim.adaptive_stats();
    let row = IntegratorRow {
        integrator: integrator_name(run.simulation.integrator).into(),
        setting: String::new(),
        dt_tau: sim.dt(),
        rtol: adaptive.map(|_| run.simulation.rtol),
        steps: adaptive.map_or(sim.steps(), |a| a.accepted + a.rejected),
        force_evaluations: sim.force_evaluations(),
        wall_s,
        real_time_factor: summary.duration_s / wall_s.max(1e-9),
        lco_amplitude_w_over_h: summary.lco_amplitude_w_over_h,
        error: 0.0,
        meets_target: false,
    };
    Ok((row, summary.lco_amplitude_w_over_h))
}

/// Runs the comparison on `case` (its lambda, T0 and controller) for `duration_tau`.
/// `target`: the largest |amplitude error| in w/h that counts as accurate.
pub fn compare_integrators(
    case: &Case,
    duration_tau: f64,
    target: f64,
    mut progress: impl FnMut(&str),
) -> Result<IntegratorComparison> {
    if !(target.is_finite() && target > 0.0) {
        return Err(PanelError::field("--target", target, "a number > 0"));
    }
    let built = BuiltCase::build(case)?;
    let run = case.run_spec();
    let mut reference_run = run.clone();
    reference_run.simulation.integrator = IntegratorKind::Adaptive;
    reference_run.simulation.rtol = REFERENCE_RTOL;
    reference_run.simulation.dt_tau = 0.0;
    progress("reference");
    let (_, reference) = measure(&built, &reference_run, duration_tau)?;
    let mut rows = Vec::new();
    for kind in [
        IntegratorKind::Newmark,
        IntegratorKind::Rk4,
        IntegratorKind::Adaptive,
    ] {
        let name = integrator_name(kind);
        let mut trial = run.clone();
        trial.simulation.integrator = kind;
        trial.simulation.dt_tau = 0.0;
        trial.simulation.rtol = crate::case::DEFAULT_RTOL;
        progress(&format!("{name} default"));
        let (mut row, amplitude) = measure(&built, &trial, duration_tau)?;
        row.setting = "default".into();
        row.error = (amplitude - reference).abs();
        row.meets_target = row.error <= target;
        let default_dt = row.dt_tau;
        // A fixed-step integrator that meets the target at its default step is done; the
        // adaptive ladder starts looser than its default, so it is always climbed.
        let done = row.meets_target && kind != IntegratorKind::Adaptive;
        rows.push(row);
        if done {
            continue;
        }
        let settings: Vec<(String, RunSpec)> = match kind {
            IntegratorKind::Adaptive => RTOL_LADDER
                .iter()
                .map(|&rtol| {
                    let mut c = trial.clone();
                    c.simulation.rtol = rtol;
                    (format!("rtol {rtol:e}"), c)
                })
                .collect(),
            _ => (1..=MAX_HALVINGS)
                .map(|k| {
                    let mut c = trial.clone();
                    c.simulation.dt_tau = default_dt / f64::from(1u32 << k);
                    (format!("default dt / {}", 1u32 << k), c)
                })
                .collect(),
        };
        for (setting, c) in settings {
            progress(&format!("{name} {setting}"));
            let (mut row, amplitude) = measure(&built, &c, duration_tau)?;
            row.setting = setting;
            row.error = (amplitude - reference).abs();
            row.meets_target = row.error <= target;
            let met = row.meets_target;
            if met {
                rows.push(row);
                break;
            }
        }
    }
    Ok(IntegratorComparison {
        lambda: case.aero.lambda,
        duration_tau,
        duration_s: duration_tau / built.modal.omega0,
        target,
        reference_amplitude_w_over_h: reference,
        reference: format!("adaptive, rtol {REFERENCE_RTOL:e}"),
        rows,
    })
}
