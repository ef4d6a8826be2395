//! The explorer's studies, headless: what the app's analysis views and `render --view` show.
//! A [`Study`] is plain data (serde, so the web build can hand it to a Web Worker); [`run_study`]
//! runs it to the end, reporting progress with partial results and stopping when cancelled.
//!
//! - bifurcation: limit-cycle amplitude against lambda by continuation, up from rest and down
//!   from the open-loop limit cycle at the top, per controller, with the suppressible intervals;
//! - loci: the eigenvalues of the open loop, the LQR loop and the linearised FL loop against
//!   lambda, each branch tracked through coalescence;
//! - vmax: lambda_max against the voltage limit, per controller;
//! - map: lambda_max over (V_max, T0/T0_cr), cells coarse to fine;
//! - placement: T0_cr, lambda_cr and lambda_max of the patch and of its one-element moves.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::analysis::BuiltCase;
use crate::case::{Case, ControllerKind, Patch};
use crate::error::{PanelError, Result};
use crate::experiment::{
    run_summary, simulation_for, LambdaMax, LambdaMaxOptions, TrialPoint, LMAX_SETTLE_TAU,
};

/// A branch jump: neighbouring points of one sweep whose amplitudes differ by more than this
/// (w/h). A grid step that resolves the square-root growth above lambda_cr stays below it.
pub const JUMP_W_OVER_H: f64 = 0.3;
/// Up and down sweeps that differ by more than this (w/h) at one lambda: coexisting branches.
pub const COEXIST_W_OVER_H: f64 = 0.3;

/// What to compute.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "view", rename_all = "snake_case")]
pub enum Study {
    Bifurcation(BifurcationSpec),
    Loci(LociSpec),
    Vmax(VmaxSpec),
    Map(MapSpec),
    Placement(PlacementSpec),
    /// The app's lambda_max readout for one controller (see [`quick_lambda_max`]).
    LambdaMax {
        controller: ControllerKind,
    },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BifurcationSpec {
    pub lambda_from: f64,
    pub lambda_to: f64,
    pub lambda_step: f64,
    /// Simulated time at each lambda, tau.
    pub duration_tau: f64,
    pub controllers: Vec<ControllerKind>,
    /// Also scan each controller's suppressible intervals (the lambda_max experiment).
    pub intervals: bool,
}

impl Default for BifurcationSpec {
    fn default() -> Self {
        BifurcationSpec {
            lambda_from: 0.0,
            lambda_to: 1500.0,
            lambda_step: 25.0,
            duration_tau: 150.0,
            controllers: vec![
                ControllerKind::None,
                ControllerKind::Lqr,
                ControllerKind::Fl,
            ],
            intervals: true,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LociSpec {
    pub lambda_from: f64,
    pub lambda_to: f64,
    pub lambda_step: f64,
}

impl Default for LociSpec {
    fn default() -> Self {
        LociSpec {
            lambda_from: 0.0,
            lambda_to: 1200.0,
            lambda_step: 5.0,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VmaxSpec {
    /// Voltage limits, V.
    pub v_max: Vec<f64>,
    pub controllers: Vec<ControllerKind>,
}

impl Default for VmaxSpec {
    fn default() -> Self {
        VmaxSpec {
            v_max: vec![25.0, 50.0, 100.0, 150.0, 200.0, 250.0, 350.0, 500.0],
            controllers: vec![ControllerKind::Lqr, ControllerKind::Fl],
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapSpec {
    pub controller: ControllerKind,
    /// Voltage limits (columns), V.
    pub v_max: Vec<f64>,
    /// T0 / T0_cr (rows).
    pub t0_ratio: Vec<f64>,
}

impl Default for MapSpec {
    fn default() -> Self {
        // 9 x 9, so that the coarse-to-fine order shows 2 x 2, 3 x 3, 5 x 5, then 9 x 9.
        MapSpec::with_cells_per_side(ControllerKind::Lqr, 9)
    }
}

impl MapSpec {
    /// The default ranges, 50-250 V and 0-0.8 T0_cr, with `n` evenly spaced cells per side
    /// (at least 2).
    pub fn with_cells_per_side(controller: ControllerKind, n: usize) -> MapSpec {
        let spread = |from: f64, to: f64| -> Vec<f64> {
            let n = n.max(2);
            (0..n)
                .map(|i| from + (to - from) * i as f64 / (n - 1) as f64)
                .collect()
        };
        MapSpec {
            controller,
            v_max: spread(50.0, 250.0),
            t0_ratio: spread(0.0, 0.8),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlacementSpec {
    /// Index into `pzt.patches`.
    pub patch: usize,
    pub controller: ControllerKind,
}

impl Default for PlacementSpec {
    fn default() -> Self {
        PlacementSpec {
            patch: 0,
            controller: ControllerKind::Lqr,
        }
    }
}

/// What a study found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "view", rename_all = "snake_case")]
pub enum StudyResult {
    Bifurcation(BifurcationDiagram),
    Loci(Loci),
    Vmax(VmaxCurves),
    Map(LambdaMaxMap),
    Placement(Placement),
    LambdaMax {
        controller: ControllerKind,
        /// [highest suppressed, lowest not suppressed] of lambda_max, or why there is none.
        bracket: std::result::Result<[f64; 2], String>,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Direction {
    /// From rest (the case's initial perturbation) at the lowest lambda, upwards.
    Up,
    /// From the open-loop limit cycle at the highest lambda (controller switched on), downwards.
    Down,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BranchPoint {
    pub lambda: f64,
    /// Peak |w/h| at x = 3a/4 over the last part of the run; 0 when the response decayed.
    pub amplitude_w_over_h: f64,
    pub omega_over_omega0: Option<f64>,
    pub settled: bool,
    pub diverged: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Branch {
    pub controller: ControllerKind,
    pub direction: Direction,
    pub points: Vec<BranchPoint>,
    /// lambdas at which the sweep jumped (|change| > `JUMP_W_OVER_H` from the previous point).
    pub jumps: Vec<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SuppressibleIntervals {
    pub controller: ControllerKind,
    pub lambda_max: Option<f64>,
    pub intervals: Vec<[f64; 2]>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BifurcationDiagram {
    pub title: String,
    pub lambda_cr: Option<f64>,
    pub duration_tau: f64,
    pub branches: Vec<Branch>,
    pub intervals: Vec<SuppressibleIntervals>,
}

impl BifurcationDiagram {
    /// lambdas where one controller's up and down sweeps disagree: two branches coexist.
    pub fn coexisting(&self, controller: ControllerKind) -> Vec<f64> {
        let find = |d: Direction| {
            self.branches
                .iter()
                .find(|b| b.controller == controller && b.direction == d)
        };
        let (Some(up), Some(down)) = (find(Direction::Up), find(Direction::Down)) else {
            return Vec::new();
        };
        up.points
            .iter()
            .filter_map(|p| {
                let q = down.points.iter().find(|q| q.lambda == p.lambda)?;
                ((p.amplitude_w_over_h - q.amplitude_w_over_h).abs() > COEXIST_W_OVER_H)
                    .then_some(p.lambda)
            })
            .collect()
    }
}

/// A mode of the basis as the loci label it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModeLabel {
    pub index: usize,
    pub m: usize,
    pub n: usize,
    pub omega_over_omega0: f64,
}

/// One loop's roots: `roots[branch][k]` = [re, im] (omega0 units) at `lambdas[k]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LocusSet {
    pub name: String,
    pub roots: Vec<Vec<[f64; 2]>>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Loci {
    pub title: String,
    pub lambda_cr: Option<f64>,
    pub lambdas: Vec<f64>,
    /// Branch b starts (at the lowest lambda) as mode `modes[b]` (frequency order).
    pub modes: Vec<ModeLabel>,
    pub loops: Vec<LocusSet>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VmaxPoint {
    pub v_max_v: f64,
    pub lambda_max: Option<f64>,
    pub bracket: Option<[f64; 2]>,
    /// Why there is no lambda_max, or a caveat.
    pub note: Option<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VmaxCurve {
    pub controller: ControllerKind,
    pub points: Vec<VmaxPoint>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VmaxCurves {
    pub title: String,
    pub lambda_cr: Option<f64>,
    pub curves: Vec<VmaxCurve>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapCell {
    pub lambda_cr: Option<f64>,
    pub lambda_max: Option<f64>,
    pub note: Option<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LambdaMaxMap {
    pub title: String,
    pub controller: ControllerKind,
    pub v_max: Vec<f64>,
    pub t0_ratio: Vec<f64>,
    pub t0_cr: Option<f64>,
    /// Row-major, `cells[row * v_max.len() + column]` (row: T0 ratio); None: not computed yet.
    pub cells: Vec<Option<MapCell>>,
}

impl LambdaMaxMap {
    pub fn cell(&self, row: usize, column: usize) -> Option<&MapCell> {
        self.cells.get(row * self.v_max.len() + column)?.as_ref()
    }

    /// The computed cell nearest to (row, column) on the grid: what a coarse pass shows there.
    pub fn nearest_computed(&self, row: usize, column: usize) -> Option<&MapCell> {
        let columns = self.v_max.len();
        self.cells
            .iter()
            .enumerate()
            .filter_map(|(i, c)| c.as_ref().map(|c| (i / columns, i % columns, c)))
            .min_by_key(|&(r, c, _)| r.abs_diff(row).pow(2) + c.abs_diff(column).pow(2))
            .map(|(_, _, c)| c)
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlacementCandidate {
    /// "current", or the move: "downstream", "upstream", "longer", "shorter", "wider", ...
    pub label: String,
    pub patch: Patch,
    pub t0_cr: Option<f64>,
    pub lambda_cr: Option<f64>,
    pub lambda_max: Option<f64>,
    pub note: Option<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Placement {
    pub title: String,
    pub patch: usize,
    pub controller: ControllerKind,
    /// The current patch first, then its moves.
    pub candidates: Vec<PlacementCandidate>,
}

impl Placement {
    /// Which one-element move raises lambda_max most, in words (None until the moves are in).
    pub fn hint(&self) -> Option<String> {
        let current = self.candidates.first()?;
        let base = current.lambda_max.unwrap_or(0.0);
        let best = self.candidates[1..]
            .iter()
            .filter(|c| c.lambda_max.is_some())
            .max_by(|a, b| {
                a.lambda_max
                    .unwrap_or(0.0)
                    .total_cmp(&b.lambda_max.unwrap_or(0.0))
            })?;
        let top = best.lambda_max.unwrap_or(0.0);
        Some(if top > base * 1.01 {
            format!(
                "move the patch one element {}: lambda_max {} -> {} (lambda_cr {} -> {})",
                best.label,
                lambda_max_text(current.lambda_max, current.note.as_deref()),
                lambda_max_text(best.lambda_max, best.note.as_deref()),
                current.lambda_cr.map_or("-".into(), |l| format!("{l:.0}")),
                best.lambda_cr.map_or("-".into(), |l| format!("{l:.0}")),
            )
        } else {
            format!("no one-element move raises lambda_max above {base:.0} by more than 1 %")
        })
    }
}

/// How far a study has come; `partial` is the result so far (cells, points) when there is one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StudyProgress {
    pub done: usize,
    pub total: usize,
    pub partial: Option<StudyResult>,
}

/// What a running study reports to and is stopped by.
pub struct StudyControl<'a> {
    pub cancel: Arc<AtomicBool>,
    pub report: &'a (dyn Fn(StudyProgress) + Sync),
}

impl StudyControl<'_> {
    fn check(&self) -> Result<()> {
        if self.cancel.load(Ordering::Relaxed) {
            Err(PanelError::Cancelled)
        } else {
            Ok(())
        }
    }

    fn progress(&self, done: usize, total: usize, partial: Option<StudyResult>) {
        (self.report)(StudyProgress {
            done,
            total,
            partial,
        });
    }
}

/// The case in a few words, for plot titles.
pub fn case_title(case: &Case) -> String {
    format!(
        "{}: {}x{} elements, {} modes, V_max {:.0} V, T0 {:.1} C",
        case.name,
        case.mesh.nx,
        case.mesh.ny,
        case.modes.count,
        case.v_max(),
        case.thermal.t0
    )
}

/// The app's lambda_max readout: the interval that starts at lambda_cr only, so a coarse scan
/// (5 % of lambda_cr) that stops at the first unsuppressed lambda, bisected to 1 %.
pub fn quick_lambda_max(
    built: &BuiltCase,
    case: &Case,
    cancel: Option<Arc<AtomicBool>>,
    progress: &(dyn Fn(&TrialPoint) + Sync),
) -> Result<LambdaMax> {
    let options = LambdaMaxOptions {
        resolution_of_lambda_cr: 0.05,
        tolerance: 0.01,
        first_interval_only: true,
        cancel,
        ..Default::default()
    };
    crate::experiment::lambda_max(built, case, &options, progress)
}

/// Runs a study on a case to the end (or until cancelled: `PanelError::Cancelled`).
pub fn run_study(case: &Case, study: &Study, control: &StudyControl) -> Result<StudyResult> {
    case.validate()?;
    let built = BuiltCase::build(case)?;
    run_study_on(&built, case, study, control)
}

/// [`run_study`] on a model already built from `case`.
pub fn run_study_on(
    built: &BuiltCase,
    case: &Case,
    study: &Study,
    control: &StudyControl,
) -> Result<StudyResult> {
    match study {
        Study::Bifurcation(spec) => {
            bifurcation(built, case, spec, control).map(StudyResult::Bifurcation)
        }
        Study::Loci(spec) => loci(built, case, spec, control).map(StudyResult::Loci),
        Study::Vmax(spec) => vmax(built, case, spec, control).map(StudyResult::Vmax),
        Study::Map(spec) => map(built, case, spec, control).map(StudyResult::Map),
        Study::Placement(spec) => placement(case, spec, control).map(StudyResult::Placement),
        Study::LambdaMax { controller } => {
            let mut c = case.clone();
            c.control.controller = *controller;
            let trials = std::sync::atomic::AtomicUsize::new(0);
            let bracket = match quick_lambda_max(built, &c, Some(control.cancel.clone()), &|_| {
                let done = trials.fetch_add(1, Ordering::Relaxed) + 1;
                control.progress(done, 0, None);
            }) {
                Ok(r) => r
                    .bracket
                    .ok_or_else(|| r.message.unwrap_or_else(|| "no lambda_max".into())),
                Err(PanelError::Cancelled) => return Err(PanelError::Cancelled),
                Err(e) => Err(e.to_string()),
            };
            Ok(StudyResult::LambdaMax {
                controller: *controller,
                bracket,
            })
        }
    }
}

fn lambda_grid(from: f64, to: f64, step: f64) -> Result<Vec<f64>> {
    crate::scan::ScanRange {
        from,
        to,
        resolution: step,
        tolerance: 0.01,
    }
    .validate()
    .map_err(|_| {
        PanelError::field(
            "lambda range",
            format!("{from}:{to}:{step}"),
            "0 <= START <= STOP and STEP > 0, at most 20000 points",
        )
    })?;
    let count = ((to - from) / step + 1e-9).floor() as usize;
    Ok((0..=count).map(|i| from + i as f64 * step).collect())
}

fn controller_case(case: &Case, controller: ControllerKind, lambda: f64) -> Case {
    let mut c = case.clone();
    c.control.controller = controller;
    c.control.switch_on_tau = 0.0;
    c.aero.lambda = lambda;
    c
}

fn branch_point(lambda: f64, s: &crate::experiment::RunSummary, floor: f64) -> BranchPoint {
    // A response that did not grow beyond the perturbation that started it is at rest.
    let amplitude = if s.lco_amplitude_w_over_h > floor {
        s.lco_amplitude_w_over_h
    } else {
        0.0
    };
    BranchPoint {
        lambda,
        amplitude_w_over_h: amplitude,
        omega_over_omega0: s.lco_omega_over_omega0.filter(|_| amplitude > 0.0),
        settled: s.settled,
        diverged: s.diverged.is_some(),
    }
}

/// The lambdas where a sweep jumps to another branch: its amplitude changes by more than
/// `JUMP_W_OVER_H` between neighbours, and either it leaves a stretch where it disagreed with the
/// opposite sweep (the end of a hysteresis loop), or the change is more than three times both
/// neighbouring changes (a discontinuity, not a steep but smooth rise).
fn mark_jumps(points: &[BranchPoint], other: &[BranchPoint], direction: Direction) -> Vec<f64> {
    let amp = |i: usize| points[i].amplitude_w_over_h;
    let differs = |i: usize| {
        other
            .iter()
            .find(|q| q.lambda == points[i].lambda)
            .is_some_and(|q| (q.amplitude_w_over_h - amp(i)).abs() > COEXIST_W_OVER_H)
    };
    let n = points.len();
    let mut jumps = Vec::new();
    for k in 1..n {
        // A diverged run has no amplitude to jump from or to.
        if points[k].diverged || points[k - 1].diverged {
            continue;
        }
        let step = (amp(k) - amp(k - 1)).abs();
        if step <= JUMP_W_OVER_H {
            continue;
        }
        // The sweep moves from `from` to `to`.
        let (from, to) = match direction {
            Direction::Up => (k - 1, k),
            Direction::Down => (k, k - 1),
        };
        let leaves_other_branch = differs(from) && !differs(to);
        let before = if k >= 2 {
            (amp(k - 1) - amp(k - 2)).abs()
        } else {
            0.0
        };
        let after = if k + 1 < n {
            (amp(k + 1) - amp(k)).abs()
        } else {
            0.0
        };
        if leaves_other_branch || step > 3.0 * before.max(after) {
            jumps.push(points[to].lambda);
        }
    }
    jumps
}

/// Continuation: each lambda starts from the state the previous one ended in. Up from rest
/// (nudged by the initial perturbation wherever the response has died out, so that an unstable
/// rest state shows); down from the open-loop limit cycle at the top, the controller switched on.
fn bifurcation(
    built: &BuiltCase,
    case: &Case,
    spec: &BifurcationSpec,
    control: &StudyControl,
) -> Result<BifurcationDiagram> {
    let lambdas = lambda_grid(spec.lambda_from, spec.lambda_to, spec.lambda_step)?;
    if !(spec.duration_tau.is_finite() && spec.duration_tau > 0.0) {
        return Err(PanelError::field(
            "duration_tau",
            spec.duration_tau,
            "a finite number > 0",
        ));
    }
    let lambda_cr =
        crate::flutter::flutter_boundary(&built.modal, case.thermal.t0)?.map(|f| f.lambda_cr);
    let mut diagram = BifurcationDiagram {
        title: case_title(case),
        lambda_cr,
        duration_tau: spec.duration_tau,
        branches: Vec::new(),
        intervals: Vec::new(),
    };
    let with_intervals: Vec<ControllerKind> = if spec.intervals {
        spec.controllers
            .iter()
            .copied()
            .filter(|c| *c != ControllerKind::None)
            .collect()
    } else {
        Vec::new()
    };
    let total = spec.controllers.len() * 2 * lambdas.len() + with_intervals.len();
    let mut done = 0;
    let nudge = case.simulation.initial_w_over_h;
    let floor = (2.0 * nudge.abs()).max(1e-4);
    for &controller in &spec.controllers {
        for direction in [Direction::Up, Direction::Down] {
            let ordered: Vec<f64> = match direction {
                Direction::Up => lambdas.clone(),
                Direction::Down => lambdas.iter().rev().copied().collect(),
            };
            // Up from rest; down from the open-loop limit cycle with the controller switched on.
            let start = |lambda: f64| -> Result<crate::simulation::Simulation> {
                match direction {
                    Direction::Up => {
                        simulation_for(built, &controller_case(case, controller, lambda))
                    }
                    Direction::Down => {
                        let mut open = simulation_for(
                            built,
                            &controller_case(case, ControllerKind::None, lambda),
                        )?;
                        run_summary(&mut open, LMAX_SETTLE_TAU)?;
                        open.set_controller(crate::control::controller_for(&controller_case(
                            case, controller, lambda,
                        )))?;
                        Ok(open)
                    }
                }
            };
            let mut sim = start(ordered[0])?;
            let mut points = Vec::with_capacity(ordered.len());
            for &lambda in &ordered {
                control.check()?;
                sim.set_lambda(lambda)?;
                if direction == Direction::Up && sim.w_over_h().abs() < nudge.abs() {
                    sim.perturb(nudge);
                }
                let summary = run_summary(&mut sim, spec.duration_tau)?;
                let diverged = summary.diverged.is_some();
                // Kept in ascending lambda whichever way the sweep goes.
                let point = branch_point(lambda, &summary, floor);
                match direction {
                    Direction::Up => points.push(point),
                    Direction::Down => points.insert(0, point),
                }
                if diverged {
                    // The state is gone: the sweep starts again as it began, at this lambda.
                    sim = start(lambda)?;
                }
                done += 1;
                let mut partial = diagram.clone();
                partial.branches.push(Branch {
                    controller,
                    direction,
                    points: points.clone(),
                    jumps: Vec::new(),
                });
                control.progress(done, total, Some(StudyResult::Bifurcation(partial)));
            }
            diagram.branches.push(Branch {
                controller,
                direction,
                points,
                jumps: Vec::new(),
            });
        }
        // Jumps need both sweeps of this controller.
        let count = diagram.branches.len();
        let (up, down) = (&diagram.branches[count - 2], &diagram.branches[count - 1]);
        let up_jumps = mark_jumps(&up.points, &down.points, Direction::Up);
        let down_jumps = mark_jumps(&down.points, &up.points, Direction::Down);
        diagram.branches[count - 2].jumps = up_jumps;
        diagram.branches[count - 1].jumps = down_jumps;
    }
    for controller in with_intervals {
        let c = controller_case(case, controller, case.aero.lambda);
        let options = LambdaMaxOptions {
            resolution_of_lambda_cr: 0.05,
            tolerance: 0.01,
            lambda_to: spec.lambda_to.max(lambda_cr.unwrap_or(0.0)),
            cancel: Some(control.cancel.clone()),
            ..Default::default()
        };
        let entry = match crate::experiment::lambda_max(built, &c, &options, &|_| {}) {
            Ok(r) => SuppressibleIntervals {
                controller,
                lambda_max: r.lambda_max,
                intervals: r.intervals,
            },
            Err(PanelError::Cancelled) => return Err(PanelError::Cancelled),
            // No flutter: nothing to suppress.
            Err(_) => SuppressibleIntervals {
                controller,
                lambda_max: None,
                intervals: Vec::new(),
            },
        };
        diagram.intervals.push(entry);
        done += 1;
        control.progress(done, total, Some(StudyResult::Bifurcation(diagram.clone())));
    }
    Ok(diagram)
}

/// Roots tracked by nearest distance from one lambda to the next.
fn loci(built: &BuiltCase, case: &Case, spec: &LociSpec, control: &StudyControl) -> Result<Loci> {
    let lambdas = lambda_grid(spec.lambda_from, spec.lambda_to, spec.lambda_step)?;
    let modal = &built.modal;
    let t0 = case.thermal.t0;
    let mut modes: Vec<ModeLabel> = modal
        .modes
        .iter()
        .enumerate()
        .map(|(index, m)| ModeLabel {
            index,
            m: m.streamwise_half_waves,
            n: m.spanwise_half_waves,
            omega_over_omega0: m.omega_over_omega0,
        })
        .collect();
    modes.sort_by(|a, b| a.omega_over_omega0.total_cmp(&b.omega_over_omega0));
    let has_actuator = modal.channels() > 0;
    let omega_n = crate::control::fl_target_frequencies(modal, &case.control.omega_n);
    let mut names = vec!["open loop"];
    if has_actuator {
        names.push("LQR");
        names.push("FL (linearised)");
    }
    let total = lambdas.len();
    let mut lqr = crate::control::Lqr::new(case.control.r);
    let mut per_loop: Vec<Vec<Vec<nalgebra::Complex<f64>>>> = vec![Vec::new(); names.len()];
    for (k, &lambda) in lambdas.iter().enumerate() {
        control.check()?;
        let mut matrices = vec![modal.state_matrix(lambda, t0)];
        if has_actuator {
            use crate::control::Controller;
            lqr.design(modal, lambda, t0)?;
            let (a, b) = crate::control::linear_design_model(modal, lambda, t0);
            matrices.push(a - b * &lqr.gain);
            matrices.push(crate::control::fl_linear_closed_loop(
                modal,
                lambda,
                t0,
                case.control.zeta,
                &omega_n,
            ));
        }
        for (l, a) in matrices.iter().enumerate() {
            let roots = upper_roots(a, modal.n)?;
            let ordered = match per_loop[l].last() {
                None => roots,
                Some(prev) => crate::flutter::match_branches(prev, roots),
            };
            per_loop[l].push(ordered);
        }
        control.progress(k + 1, total, None);
    }
    let loops = names
        .iter()
        .zip(per_loop)
        .map(|(name, steps)| LocusSet {
            name: name.to_string(),
            roots: (0..modal.n)
                .map(|b| steps.iter().map(|s| [s[b].re, s[b].im]).collect())
                .collect(),
        })
        .collect();
    Ok(Loci {
        title: case_title(case),
        lambda_cr: crate::flutter::flutter_boundary(modal, t0)?.map(|f| f.lambda_cr),
        lambdas,
        modes,
        loops,
    })
}

/// The N roots of a 2N state matrix with the largest imaginary parts, by frequency.
fn upper_roots(a: &nalgebra::DMatrix<f64>, n: usize) -> Result<Vec<nalgebra::Complex<f64>>> {
    let mut eig = crate::flutter::eigenvalues(a, "explorer root loci")?;
    eig.sort_by(|a, b| b.im.total_cmp(&a.im));
    let mut upper: Vec<_> = eig.into_iter().take(n).collect();
    upper.sort_by(|a, b| a.im.total_cmp(&b.im));
    Ok(upper)
}

/// A note that says lambda_max is only a lower bound: the scan ended still suppressed.
pub fn at_scan_end(note: Option<&str>) -> bool {
    note.is_some_and(|n| n.starts_with("suppressed up to the end of the scan"))
}

/// lambda_max as text: "1310", ">= 1500" at the end of the scan, "none".
pub fn lambda_max_text(lambda_max: Option<f64>, note: Option<&str>) -> String {
    match lambda_max {
        Some(l) if at_scan_end(note) => format!(">= {l:.0}"),
        Some(l) => format!("{l:.0}"),
        None => "none".into(),
    }
}

/// lambda_max, its bracket, and why there is none (or a caveat).
type QuickLambdaMax = (Option<f64>, Option<[f64; 2]>, Option<String>);

fn lambda_max_point(
    built: &BuiltCase,
    case: &Case,
    control: &StudyControl,
) -> Result<QuickLambdaMax> {
    match quick_lambda_max(built, case, Some(control.cancel.clone()), &|_| {}) {
        // The quick search always stops at the first failure: that caveat is not news here.
        Ok(r) => Ok((
            r.lambda_max,
            r.bracket,
            r.message.filter(|m| !m.starts_with("the scan stopped")),
        )),
        Err(PanelError::Cancelled) => Err(PanelError::Cancelled),
        Err(e) => Ok((None, None, Some(e.to_string()))),
    }
}

fn vmax(
    built: &BuiltCase,
    case: &Case,
    spec: &VmaxSpec,
    control: &StudyControl,
) -> Result<VmaxCurves> {
    check_values("v_max", &spec.v_max, 0.0, "voltages > 0")?;
    let mut curves = VmaxCurves {
        title: case_title(case),
        lambda_cr: crate::flutter::flutter_boundary(&built.modal, case.thermal.t0)?
            .map(|f| f.lambda_cr),
        curves: spec
            .controllers
            .iter()
            .map(|&controller| VmaxCurve {
                controller,
                points: Vec::new(),
            })
            .collect(),
    };
    let total = spec.v_max.len() * spec.controllers.len();
    let mut done = 0;
    // Coarse to fine over V_max, so that the curve's shape shows early.
    for i in coarse_to_fine(spec.v_max.len()) {
        let v = spec.v_max[i];
        for (k, &controller) in spec.controllers.iter().enumerate() {
            control.check()?;
            let mut c = controller_case(case, controller, case.aero.lambda);
            c.set_v_max(v);
            let (lambda_max, bracket, note) = lambda_max_point(built, &c, control)?;
            let points = &mut curves.curves[k].points;
            points.push(VmaxPoint {
                v_max_v: v,
                lambda_max,
                bracket,
                note,
            });
            points.sort_by(|a, b| a.v_max_v.total_cmp(&b.v_max_v));
            done += 1;
            control.progress(done, total, Some(StudyResult::Vmax(curves.clone())));
        }
    }
    Ok(curves)
}

fn check_values(field: &str, values: &[f64], above: f64, allowed: &str) -> Result<()> {
    if values.is_empty() || values.iter().any(|v| !(v.is_finite() && *v > above)) {
        return Err(PanelError::field(
            field,
            format!("{values:?}"),
            format!("a non-empty list of {allowed}"),
        ));
    }
    Ok(())
}

/// Indices 0..n ordered coarse to fine: the ends, the middle, the quarters, ...
pub fn coarse_to_fine(n: usize) -> Vec<usize> {
    if n == 0 {
        return Vec::new();
    }
    let mut order = vec![0];
    if n > 1 {
        order.push(n - 1);
    }
    let mut stride = (n - 1).next_power_of_two();
    while stride > 1 {
        stride /= 2;
        let mut i = stride;
        while i < n {
            if !order.contains(&i) {
                order.push(i);
            }
            i += 2 * stride.max(1);
        }
    }
    for i in 0..n {
        if !order.contains(&i) {
            order.push(i);
        }
    }
    order
}

fn map(
    built: &BuiltCase,
    case: &Case,
    spec: &MapSpec,
    control: &StudyControl,
) -> Result<LambdaMaxMap> {
    check_values("v_max", &spec.v_max, 0.0, "voltages > 0")?;
    check_values("t0_ratio", &spec.t0_ratio, -1.0, "ratios > -1")?;
    if spec.controller == ControllerKind::None {
        return Err(PanelError::field(
            "controller",
            "none",
            "lqr or fl for a lambda_max map",
        ));
    }
    let t0_cr = built.model.critical_temperature()?;
    let Some(t0_cr) = t0_cr else {
        return Err(PanelError::Model(
            "the panel does not buckle thermally: T0/T0_cr is undefined".into(),
        ));
    };
    let columns = spec.v_max.len();
    let mut result = LambdaMaxMap {
        title: case_title(case),
        controller: spec.controller,
        v_max: spec.v_max.clone(),
        t0_ratio: spec.t0_ratio.clone(),
        t0_cr: Some(t0_cr),
        cells: vec![None; columns * spec.t0_ratio.len()],
    };
    let total = result.cells.len();
    let rows = coarse_to_fine(spec.t0_ratio.len());
    let cols = coarse_to_fine(columns);
    // Coarse to fine in both directions: the level of a cell is the later of its row's and its
    // column's place in their orders.
    let mut order: Vec<(usize, usize, usize)> = Vec::with_capacity(total);
    for (ri, &r) in rows.iter().enumerate() {
        for (ci, &c) in cols.iter().enumerate() {
            order.push((ri.max(ci), r, c));
        }
    }
    order.sort();
    for (done, &(_, row, column)) in order.iter().enumerate() {
        control.check()?;
        let mut c = controller_case(case, spec.controller, case.aero.lambda);
        c.set_v_max(spec.v_max[column]);
        c.thermal.t0 = spec.t0_ratio[row] * t0_cr;
        let lambda_cr =
            crate::flutter::flutter_boundary(&built.modal, c.thermal.t0)?.map(|f| f.lambda_cr);
        let (lambda_max, _, note) = lambda_max_point(built, &c, control)?;
        result.cells[row * columns + column] = Some(MapCell {
            lambda_cr,
            lambda_max,
            note,
        });
        control.progress(done + 1, total, Some(StudyResult::Map(result.clone())));
    }
    Ok(result)
}

/// The patch moved or resized by one element each way that stays on the plate.
fn placement_moves(case: &Case, patch: &Patch) -> Vec<(String, Patch)> {
    let dx = case.plate.a / case.mesh.nx as f64;
    let dy = case.plate.b / case.mesh.ny as f64;
    let round = crate::case::round_to_micrometre;
    let moved = |x0: f64, x1: f64, y0: f64, y1: f64| Patch {
        x0: round(x0),
        x1: round(x1),
        y0: round(y0),
        y1: round(y1),
        channel: patch.channel,
    };
    let p = patch;
    let candidates = [
        ("downstream", moved(p.x0 + dx, p.x1 + dx, p.y0, p.y1)),
        ("upstream", moved(p.x0 - dx, p.x1 - dx, p.y0, p.y1)),
        ("longer", moved(p.x0, p.x1 + dx, p.y0, p.y1)),
        ("shorter", moved(p.x0, p.x1 - dx, p.y0, p.y1)),
        ("wider", moved(p.x0, p.x1, p.y0 - dy, p.y1 + dy)),
        ("narrower", moved(p.x0, p.x1, p.y0 + dy, p.y1 - dy)),
    ];
    let eps = 1e-9;
    candidates
        .into_iter()
        .filter(|(_, q)| {
            q.x0 >= -eps
                && q.y0 >= -eps
                && q.x1 <= case.plate.a + eps
                && q.y1 <= case.plate.b + eps
                && q.x1 - q.x0 > dx * 0.5
                && q.y1 - q.y0 > dy * 0.5
        })
        .map(|(l, q)| (l.to_string(), q))
        .collect()
}

fn placement(case: &Case, spec: &PlacementSpec, control: &StudyControl) -> Result<Placement> {
    let Some(patch) = case.pzt.patches.get(spec.patch).cloned() else {
        return Err(PanelError::field(
            "patch",
            spec.patch,
            format!("an index below {} (pzt.patches)", case.pzt.patches.len()),
        ));
    };
    let mut all = vec![("current".to_string(), patch.clone())];
    all.extend(placement_moves(case, &patch));
    let mut result = Placement {
        title: case_title(case),
        patch: spec.patch,
        controller: spec.controller,
        candidates: Vec::new(),
    };
    let total = all.len();
    for (done, (label, candidate)) in all.into_iter().enumerate() {
        control.check()?;
        let mut c = controller_case(case, spec.controller, case.aero.lambda);
        c.pzt.patches[spec.patch] = candidate.clone();
        let entry = match c.validate().and_then(|_| BuiltCase::build(&c)) {
            Ok(built) => {
                let t0_cr = built.model.critical_temperature()?;
                let lambda_cr = crate::flutter::flutter_boundary(&built.modal, c.thermal.t0)?
                    .map(|f| f.lambda_cr);
                let (lambda_max, _, note) = lambda_max_point(&built, &c, control)?;
                PlacementCandidate {
                    label,
                    patch: candidate,
                    t0_cr,
                    lambda_cr,
                    lambda_max,
                    note,
                }
            }
            Err(e) => PlacementCandidate {
                label,
                patch: candidate,
                t0_cr: None,
                lambda_cr: None,
                lambda_max: None,
                note: Some(e.to_string()),
            },
        };
        result.candidates.push(entry);
        control.progress(
            done + 1,
            total,
            Some(StudyResult::Placement(result.clone())),
        );
    }
    Ok(result)
}

fn opt(v: Option<f64>) -> String {
    v.map_or(String::new(), |v| format!("{v:.6}"))
}

impl StudyResult {
    /// The result as CSV: one row per plotted point, a header naming the columns and units.
    pub fn to_csv(&self) -> String {
        let mut out = String::new();
        match self {
            StudyResult::Bifurcation(d) => {
                out.push_str(&format!("# {}\n", d.title));
                out.push_str("controller,direction,lambda,w_max_over_h,omega_over_omega0,settled,diverged,jump\n");
                for b in &d.branches {
                    for p in &b.points {
                        out.push_str(&format!(
                            "{},{},{:.6},{:.6},{},{},{},{}\n",
                            b.controller.name(),
                            if b.direction == Direction::Up {
                                "up"
                            } else {
                                "down"
                            },
                            p.lambda,
                            p.amplitude_w_over_h,
                            opt(p.omega_over_omega0),
                            p.settled,
                            p.diverged,
                            b.jumps.contains(&p.lambda)
                        ));
                    }
                }
                for i in &d.intervals {
                    for [lo, hi] in &i.intervals {
                        out.push_str(&format!(
                            "# suppressible,{},{lo:.6},{hi:.6}\n",
                            i.controller.name()
                        ));
                    }
                }
            }
            StudyResult::Loci(l) => {
                out.push_str(&format!("# {}\n", l.title));
                out.push_str(
                    "loop,branch,m,n,lambda,re_over_omega0,im_over_omega0,damping_ratio\n",
                );
                for set in &l.loops {
                    for (b, roots) in set.roots.iter().enumerate() {
                        let (m, n) = l.mode_of(b).map_or((0, 0), |m| (m.m, m.n));
                        for (k, [re, im]) in roots.iter().enumerate() {
                            out.push_str(&format!(
                                "{},{},{},{},{:.6},{:.9},{:.9},{:.9}\n",
                                set.name,
                                b + 1,
                                m,
                                n,
                                l.lambdas[k],
                                re,
                                im,
                                damping_ratio(*re, *im)
                            ));
                        }
                    }
                }
            }
            StudyResult::Vmax(v) => {
                out.push_str(&format!("# {}\n", v.title));
                out.push_str("controller,v_max_v,lambda_max,bracket_lo,bracket_hi,note\n");
                for c in &v.curves {
                    for p in &c.points {
                        out.push_str(&format!(
                            "{},{:.3},{},{},{},{}\n",
                            c.controller.name(),
                            p.v_max_v,
                            opt(p.lambda_max),
                            opt(p.bracket.map(|b| b[0])),
                            opt(p.bracket.map(|b| b[1])),
                            csv_text(p.note.as_deref())
                        ));
                    }
                }
            }
            StudyResult::Map(m) => {
                out.push_str(&format!(
                    "# {} - {} - T0_cr {} C\n",
                    m.title,
                    m.controller.name(),
                    opt(m.t0_cr)
                ));
                out.push_str("t0_ratio,v_max_v,lambda_cr,lambda_max,note\n");
                for (r, ratio) in m.t0_ratio.iter().enumerate() {
                    for (c, v) in m.v_max.iter().enumerate() {
                        if let Some(cell) = m.cell(r, c) {
                            out.push_str(&format!(
                                "{ratio:.4},{v:.3},{},{},{}\n",
                                opt(cell.lambda_cr),
                                opt(cell.lambda_max),
                                csv_text(cell.note.as_deref())
                            ));
                        }
                    }
                }
            }
            StudyResult::Placement(p) => {
                out.push_str(&format!("# {}\n", p.title));
                out.push_str("move,x0_m,x1_m,y0_m,y1_m,t0_cr_c,lambda_cr,lambda_max,note\n");
                for c in &p.candidates {
                    out.push_str(&format!(
                        "{},{:.6},{:.6},{:.6},{:.6},{},{},{},{}\n",
                        c.label,
                        c.patch.x0,
                        c.patch.x1,
                        c.patch.y0,
                        c.patch.y1,
                        opt(c.t0_cr),
                        opt(c.lambda_cr),
                        opt(c.lambda_max),
                        csv_text(c.note.as_deref())
                    ));
                }
            }
            StudyResult::LambdaMax {
                controller,
                bracket,
            } => {
                out.push_str("controller,lambda_max_lo,lambda_max_hi,note\n");
                match bracket {
                    Ok([lo, hi]) => {
                        out.push_str(&format!("{},{lo:.6},{hi:.6},\n", controller.name()))
                    }
                    Err(why) => out.push_str(&format!(
                        "{},,,{}\n",
                        controller.name(),
                        csv_text(Some(why))
                    )),
                }
            }
        }
        out
    }
}

impl Loci {
    /// The mode branch `b` starts as (frequency order at the lowest lambda).
    pub fn mode_of(&self, branch: usize) -> Option<&ModeLabel> {
        self.modes.get(branch)
    }

    /// The first lambda of the grid at which a root of the loop `name` has a positive real
    /// part (None when the loop is stable over the whole grid).
    pub fn first_unstable_lambda(&self, name: &str) -> Option<f64> {
        let set = self.loops.iter().find(|s| s.name == name)?;
        (0..self.lambdas.len())
            .find(|&k| set.roots.iter().any(|b| b[k][0] > 1e-9))
            .map(|k| self.lambdas[k])
    }
}

/// -Re/|z|: the damping ratio of a root (positive: decaying).
pub fn damping_ratio(re: f64, im: f64) -> f64 {
    let norm = re.hypot(im);
    if norm > 0.0 {
        -re / norm
    } else {
        0.0
    }
}

fn csv_text(text: Option<&str>) -> String {
    text.map_or(String::new(), |t| format!("\"{}\"", t.replace('"', "'")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coarse_to_fine_visits_every_index_once_ends_first() {
        for n in 1..12 {
            let order = coarse_to_fine(n);
            let mut sorted = order.clone();
            sorted.sort();
            assert_eq!(sorted, (0..n).collect::<Vec<_>>(), "n = {n}");
            assert_eq!(order[0], 0);
            if n > 1 {
                assert_eq!(order[1], n - 1);
            }
        }
        assert_eq!(coarse_to_fine(5), vec![0, 4, 2, 1, 3]);
    }

    #[test]
    fn a_cancelled_study_stops_with_cancelled() {
        let control = StudyControl {
            cancel: Arc::new(AtomicBool::new(true)),
            report: &|_| {},
        };
        let study = Study::Loci(LociSpec::default());
        assert!(matches!(
            run_study(&Case::paper(), &study, &control),
            Err(PanelError::Cancelled)
        ));
    }

    #[test]
    fn a_study_round_trips_through_json() {
        let study = Study::Map(MapSpec::default());
        let text = serde_json::to_string(&study).unwrap();
        assert_eq!(serde_json::from_str::<Study>(&text).unwrap(), study);
    }
}
