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

use std::sync::atomic::Ordering;

use serde::{Deserialize, Serialize};

use crate::analysis::BuiltCase;
use crate::case::{Case, ControllerKind, Patch};
use crate::error::{PanelError, Result};
use crate::experiment::{
    run_summary, simulation_for, LambdaMax, LambdaMaxOptions, TrialPoint, LMAX_SETTLE_TAU,
};
use crate::modal::ModalModel;
use crate::run_control::RunControl;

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
    /// The aerodynamic damping coefficient c_a of the loci (the damping matrix is
    /// sqrt(lambda c_a) G), in place of the case's `aero.ca`; None: the case's. The model is
    /// not rebuilt: only the damping changes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ca: Option<f64>,
}

impl Default for LociSpec {
    fn default() -> Self {
        LociSpec {
            lambda_from: 0.0,
            lambda_to: 1200.0,
            lambda_step: 5.0,
            ca: None,
        }
    }
}

impl LociSpec {
    /// The modal model the loci are computed on: the built one, with this spec's c_a.
    fn modal<'m>(&self, modal: &'m ModalModel) -> std::borrow::Cow<'m, ModalModel> {
        match self.ca {
            Some(ca) if ca != modal.ca => std::borrow::Cow::Owned(modal.with_aero_damping(ca)),
            _ => std::borrow::Cow::Borrowed(modal),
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

/// What a running study reports to and is stopped by: the core's one [`RunControl`].
pub type StudyControl<'a> = RunControl<'a, StudyProgress>;

impl StudyControl<'_> {
    fn progress(&self, done: usize, total: usize, partial: Option<StudyResult>) {
        self.report(StudyProgress {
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
    control: &RunControl<TrialPoint>,
) -> Result<LambdaMax> {
    let options = LambdaMaxOptions {
        resolution_of_lambda_cr: 0.05,
        tolerance: 0.01,
        first_interval_only: true,
        ..Default::default()
    };
    crate::experiment::lambda_max(built, case, &options, control)
}

/// Runs a study on a case to the end (or until cancelled: `PanelError::Cancelled`).
pub fn run_study(case: &Case, study: &Study, control: &StudyControl) -> Result<StudyResult> {
    case.validate()?;
    let built = BuiltCase::build(case)?;
    run_study_on(&built, case, study, control)
}

/// [`run_study`] on a model already built from `case`: its units in turn (see
/// [`StudyPlan`]), reporting the result assembled so far after each.
pub fn run_study_on(
    built: &BuiltCase,
    case: &Case,
    study: &Study,
    control: &StudyControl,
) -> Result<StudyResult> {
    let plan = StudyPlan::new(built, case, study)?;
    let weights: Vec<usize> = (0..plan.unit_count()).map(|i| plan.weight(i)).collect();
    let total: usize = weights.iter().sum();
    let mut units: Vec<Option<UnitResult>> = vec![None; weights.len()];
    let mut done = 0;
    for (index, weight) in weights.iter().enumerate() {
        control.check_cancelled()?;
        let unit = plan.run_unit(index, control, &|partial: &UnitResult, steps: usize| {
            if matches!(study, Study::Loci(_)) {
                return;
            }
            let mut so_far = units.clone();
            so_far[index] = Some(partial.clone());
            if let Ok(result) = plan.assemble(&so_far) {
                control.progress(done + steps, total, Some(result));
            }
        })?;
        units[index] = Some(unit);
        done += weight;
        // The loci are cheap and drawn whole; every other view grows on screen.
        let partial = if matches!(study, Study::Loci(_)) {
            None
        } else {
            Some(plan.assemble(&units)?)
        };
        control.progress(done, total, partial);
    }
    plan.assemble(&units)
}

/// One independent piece of a study: a sweep, a root-locus step, a map cell, a candidate...
/// Units depend on nothing but the plan, so they run in any order, on any machine, and
/// assemble into the same result (see `study` for sharded runs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "unit", rename_all = "snake_case")]
pub enum UnitResult {
    /// One bifurcation sweep (its jumps are marked when both sweeps are in).
    Sweep(Branch),
    /// One controller's suppressible intervals (the bifurcation view's lambda_max scan).
    Intervals(SuppressibleIntervals),
    /// Each loop's roots at one lambda of the loci: upper half-plane, by frequency, [re, im].
    LociRoots {
        lambda: f64,
        loops: Vec<Vec<[f64; 2]>>,
    },
    VmaxPoint {
        curve: usize,
        point: VmaxPoint,
    },
    MapCell {
        row: usize,
        column: usize,
        cell: MapCell,
    },
    Placement(PlacementCandidate),
    LambdaMax {
        controller: ControllerKind,
        bracket: std::result::Result<[f64; 2], String>,
    },
}

/// A study made ready to run unit by unit: its grid, its order and what every unit shares,
/// computed once from the built model.
pub struct StudyPlan<'a> {
    built: &'a BuiltCase,
    case: &'a Case,
    study: &'a Study,
    lambda_cr: Option<f64>,
    kind: PlanKind,
}

enum PlanKind {
    Bifurcation {
        lambdas: Vec<f64>,
        /// (controller, direction) of each sweep, then the controllers of the interval scans.
        sweeps: Vec<(ControllerKind, Direction)>,
        intervals: Vec<ControllerKind>,
    },
    Loci {
        lambdas: Vec<f64>,
    },
    /// (curve, v_max index) of each unit, coarse to fine over V_max.
    Vmax {
        points: Vec<(usize, usize)>,
    },
    /// (row, column) of each unit, coarse to fine in both directions.
    Map {
        t0_cr: f64,
        cells: Vec<(usize, usize)>,
    },
    Placement {
        candidates: Vec<(String, Patch)>,
    },
    LambdaMax,
}

impl<'a> StudyPlan<'a> {
    /// Checks the study's settings and lays out its units.
    pub fn new(built: &'a BuiltCase, case: &'a Case, study: &'a Study) -> Result<StudyPlan<'a>> {
        // Only the views that draw lambda_cr need it: the others work on a base case that is
        // unstable at rest (T0 beyond buckling), where the boundary is undefined.
        if let Study::Loci(LociSpec { ca: Some(ca), .. }) = study {
            if !(ca.is_finite() && *ca >= 0.0) {
                return Err(PanelError::field("ca", ca, "a finite number >= 0"));
            }
        }
        let lambda_cr = match study {
            Study::Bifurcation(_) | Study::Vmax(_) => {
                crate::flutter::flutter_boundary(&built.modal, case.thermal.t0)?
                    .map(|f| f.lambda_cr)
            }
            Study::Loci(spec) => {
                crate::flutter::flutter_boundary(&spec.modal(&built.modal), case.thermal.t0)?
                    .map(|f| f.lambda_cr)
            }
            _ => None,
        };
        let kind = match study {
            Study::Bifurcation(spec) => {
                let lambdas = lambda_grid(spec.lambda_from, spec.lambda_to, spec.lambda_step)?;
                if !(spec.duration_tau.is_finite() && spec.duration_tau > 0.0) {
                    return Err(PanelError::field(
                        "duration_tau",
                        spec.duration_tau,
                        "a finite number > 0",
                    ));
                }
                let sweeps = spec
                    .controllers
                    .iter()
                    .flat_map(|&c| [(c, Direction::Up), (c, Direction::Down)])
                    .collect();
                let intervals = if spec.intervals {
                    spec.controllers
                        .iter()
                        .copied()
                        .filter(|c| *c != ControllerKind::None)
                        .collect()
                } else {
                    Vec::new()
                };
                PlanKind::Bifurcation {
                    lambdas,
                    sweeps,
                    intervals,
                }
            }
            Study::Loci(spec) => PlanKind::Loci {
                lambdas: lambda_grid(spec.lambda_from, spec.lambda_to, spec.lambda_step)?,
            },
            Study::Vmax(spec) => {
                check_values("v_max", &spec.v_max, 0.0, "voltages > 0")?;
                let curves = spec.controllers.len();
                PlanKind::Vmax {
                    points: coarse_to_fine(spec.v_max.len())
                        .into_iter()
                        .flat_map(|i| (0..curves).map(move |k| (k, i)))
                        .collect(),
                }
            }
            Study::Map(spec) => {
                check_values("v_max", &spec.v_max, 0.0, "voltages > 0")?;
                check_values("t0_ratio", &spec.t0_ratio, -1.0, "ratios > -1")?;
                if spec.controller == ControllerKind::None {
                    return Err(PanelError::field(
                        "controller",
                        "none",
                        "lqr or fl for a lambda_max map",
                    ));
                }
                let Some(t0_cr) = built.model.critical_temperature()? else {
                    return Err(PanelError::Model(
                        "the panel does not buckle thermally: T0/T0_cr is undefined".into(),
                    ));
                };
                let rows = coarse_to_fine(spec.t0_ratio.len());
                let cols = coarse_to_fine(spec.v_max.len());
                // Coarse to fine in both directions: the level of a cell is the later of its
                // row's and its column's place in their orders.
                let mut order: Vec<(usize, usize, usize)> = Vec::new();
                for (ri, &r) in rows.iter().enumerate() {
                    for (ci, &c) in cols.iter().enumerate() {
                        order.push((ri.max(ci), r, c));
                    }
                }
                order.sort();
                PlanKind::Map {
                    t0_cr,
                    cells: order.into_iter().map(|(_, r, c)| (r, c)).collect(),
                }
            }
            Study::Placement(spec) => {
                let Some(patch) = case.pzt.patches.get(spec.patch).cloned() else {
                    return Err(PanelError::field(
                        "patch",
                        spec.patch,
                        format!("an index below {} (pzt.patches)", case.pzt.patches.len()),
                    ));
                };
                let mut candidates = vec![("current".to_string(), patch.clone())];
                candidates.extend(placement_moves(case, &patch));
                PlanKind::Placement { candidates }
            }
            Study::LambdaMax { .. } => PlanKind::LambdaMax,
        };
        Ok(StudyPlan {
            built,
            case,
            study,
            lambda_cr,
            kind,
        })
    }

    /// How many independent units the study has.
    pub fn unit_count(&self) -> usize {
        match &self.kind {
            PlanKind::Bifurcation {
                sweeps, intervals, ..
            } => sweeps.len() + intervals.len(),
            PlanKind::Loci { lambdas } => lambdas.len(),
            PlanKind::Vmax { points } => points.len(),
            PlanKind::Map { cells, .. } => cells.len(),
            PlanKind::Placement { candidates } => candidates.len(),
            PlanKind::LambdaMax => 1,
        }
    }

    /// A unit's share of the progress bar: its simulations (a sweep has one per lambda).
    pub fn weight(&self, index: usize) -> usize {
        match &self.kind {
            PlanKind::Bifurcation {
                lambdas, sweeps, ..
            } if index < sweeps.len() => lambdas.len(),
            _ => 1,
        }
    }

    /// Runs unit `index`. `partial` hears the unit's result so far and how many of its
    /// weight are done (a sweep after each lambda).
    pub fn run_unit(
        &self,
        index: usize,
        control: &StudyControl,
        partial: &dyn Fn(&UnitResult, usize),
    ) -> Result<UnitResult> {
        let (built, case) = (self.built, self.case);
        let out_of_range = || {
            PanelError::field(
                "unit",
                index,
                format!("an index below {} (the study's units)", self.unit_count()),
            )
        };
        match (&self.kind, self.study) {
            (
                PlanKind::Bifurcation {
                    lambdas,
                    sweeps,
                    intervals,
                },
                Study::Bifurcation(spec),
            ) => {
                if let Some(&(controller, direction)) = sweeps.get(index) {
                    let branch = sweep(
                        built, case, spec, lambdas, controller, direction, control, partial,
                    )?;
                    Ok(UnitResult::Sweep(branch))
                } else {
                    let controller = *intervals
                        .get(index - sweeps.len())
                        .ok_or_else(out_of_range)?;
                    suppressible_intervals(built, case, spec, self.lambda_cr, controller, control)
                        .map(UnitResult::Intervals)
                }
            }
            (PlanKind::Loci { lambdas }, Study::Loci(spec)) => {
                let lambda = *lambdas.get(index).ok_or_else(out_of_range)?;
                loci_roots(&spec.modal(&built.modal), case, lambda)
                    .map(|loops| UnitResult::LociRoots { lambda, loops })
            }
            (PlanKind::Vmax { points }, Study::Vmax(spec)) => {
                let &(curve, i) = points.get(index).ok_or_else(out_of_range)?;
                let v = spec.v_max[i];
                let mut c = controller_case(case, spec.controllers[curve], case.aero.lambda);
                c.set_v_max(v);
                let (lambda_max, bracket, note) = lambda_max_point(built, &c, control)?;
                Ok(UnitResult::VmaxPoint {
                    curve,
                    point: VmaxPoint {
                        v_max_v: v,
                        lambda_max,
                        bracket,
                        note,
                    },
                })
            }
            (PlanKind::Map { t0_cr, cells }, Study::Map(spec)) => {
                let &(row, column) = cells.get(index).ok_or_else(out_of_range)?;
                let mut c = controller_case(case, spec.controller, case.aero.lambda);
                c.set_v_max(spec.v_max[column]);
                c.thermal.t0 = spec.t0_ratio[row] * t0_cr;
                let lambda_cr = crate::flutter::flutter_boundary(&built.modal, c.thermal.t0)?
                    .map(|f| f.lambda_cr);
                let (lambda_max, _, note) = lambda_max_point(built, &c, control)?;
                Ok(UnitResult::MapCell {
                    row,
                    column,
                    cell: MapCell {
                        lambda_cr,
                        lambda_max,
                        note,
                    },
                })
            }
            (PlanKind::Placement { candidates }, Study::Placement(spec)) => {
                let (label, candidate) = candidates.get(index).ok_or_else(out_of_range)?;
                placement_candidate(case, spec, label, candidate, control)
                    .map(UnitResult::Placement)
            }
            (PlanKind::LambdaMax, Study::LambdaMax { controller }) => {
                if index != 0 {
                    return Err(out_of_range());
                }
                let mut c = case.clone();
                c.control.controller = *controller;
                let trials = std::sync::atomic::AtomicUsize::new(0);
                let trial = |_: TrialPoint| {
                    let done = trials.fetch_add(1, Ordering::Relaxed) + 1;
                    control.progress(done, 0, None);
                };
                let bracket = match quick_lambda_max(built, &c, &control.nested(&trial)) {
                    Ok(r) => r
                        .bracket
                        .ok_or_else(|| r.message.unwrap_or_else(|| "no lambda_max".into())),
                    Err(PanelError::Cancelled) => return Err(PanelError::Cancelled),
                    Err(e) => Err(e.to_string()),
                };
                Ok(UnitResult::LambdaMax {
                    controller: *controller,
                    bracket,
                })
            }
            _ => Err(PanelError::Model(
                "internal: a study plan run with another study".into(),
            )),
        }
    }

    /// Whether `unit` is a result for unit `index` of this plan (a sweep may be partial).
    fn fits(&self, index: usize, unit: &UnitResult) -> bool {
        match (&self.kind, self.study, unit) {
            (
                PlanKind::Bifurcation {
                    lambdas, sweeps, ..
                },
                _,
                UnitResult::Sweep(b),
            ) => {
                sweeps.get(index) == Some(&(b.controller, b.direction))
                    && b.points.len() <= lambdas.len()
            }
            (
                PlanKind::Bifurcation {
                    sweeps, intervals, ..
                },
                _,
                UnitResult::Intervals(i),
            ) => {
                index >= sweeps.len() && intervals.get(index - sweeps.len()) == Some(&i.controller)
            }
            (PlanKind::Loci { lambdas }, _, UnitResult::LociRoots { lambda, loops }) => {
                lambdas.get(index) == Some(lambda)
                    && loops.len() == loci_names(&self.built.modal).len()
                    && loops.iter().all(|l| l.len() == self.built.modal.n)
            }
            (
                PlanKind::Vmax { points },
                Study::Vmax(spec),
                UnitResult::VmaxPoint { curve, point },
            ) => points
                .get(index)
                .is_some_and(|&(c, i)| c == *curve && spec.v_max.get(i) == Some(&point.v_max_v)),
            (PlanKind::Map { cells, .. }, _, UnitResult::MapCell { row, column, .. }) => {
                cells.get(index) == Some(&(*row, *column))
            }
            (PlanKind::Placement { candidates }, _, UnitResult::Placement(c)) => candidates
                .get(index)
                .is_some_and(|(label, patch)| *label == c.label && *patch == c.patch),
            (PlanKind::LambdaMax, _, UnitResult::LambdaMax { .. }) => index == 0,
            _ => false,
        }
    }

    /// The study's result from the units in hand (`None`: not run yet): the whole result when
    /// every unit is in, else what the app shows so far.
    pub fn assemble(&self, units: &[Option<UnitResult>]) -> Result<StudyResult> {
        let (built, case) = (self.built, self.case);
        if units.len() != self.unit_count() {
            return Err(PanelError::field(
                "units",
                units.len(),
                format!("{} (the study's units)", self.unit_count()),
            ));
        }
        if let Some(i) = units
            .iter()
            .enumerate()
            .position(|(i, u)| u.as_ref().is_some_and(|u| !self.fits(i, u)))
        {
            return Err(PanelError::field(
                "unit",
                i,
                "a result for the unit the study has in that place (another study's, or edited?)",
            ));
        }
        let present = units
            .iter()
            .enumerate()
            .filter_map(|(i, u)| Some((i, u.as_ref()?)));
        match (&self.kind, self.study) {
            (PlanKind::Bifurcation { .. }, Study::Bifurcation(spec)) => {
                let mut diagram = BifurcationDiagram {
                    title: case_title(case),
                    lambda_cr: self.lambda_cr,
                    duration_tau: spec.duration_tau,
                    branches: Vec::new(),
                    intervals: Vec::new(),
                };
                for (_, unit) in present {
                    match unit {
                        UnitResult::Sweep(b) => diagram.branches.push(b.clone()),
                        UnitResult::Intervals(i) => diagram.intervals.push(i.clone()),
                        _ => return Err(mismatch("not a sweep or an interval scan")),
                    }
                }
                // Jumps need both sweeps of a controller.
                for k in 0..diagram.branches.len() {
                    let (b, direction) = (&diagram.branches[k], diagram.branches[k].direction);
                    let Some(other) = diagram
                        .branches
                        .iter()
                        .find(|o| o.controller == b.controller && o.direction != direction)
                    else {
                        continue;
                    };
                    let jumps = mark_jumps(&b.points, &other.points, direction);
                    diagram.branches[k].jumps = jumps;
                }
                Ok(StudyResult::Bifurcation(diagram))
            }
            (PlanKind::Loci { .. }, Study::Loci(spec)) => {
                let ca = spec.ca.unwrap_or(built.modal.ca);
                assemble_loci(built, case, ca, self.lambda_cr, present.map(|(_, u)| u))
            }
            (PlanKind::Vmax { .. }, Study::Vmax(spec)) => {
                let mut curves = VmaxCurves {
                    title: case_title(case),
                    lambda_cr: self.lambda_cr,
                    curves: spec
                        .controllers
                        .iter()
                        .map(|&controller| VmaxCurve {
                            controller,
                            points: Vec::new(),
                        })
                        .collect(),
                };
                for (_, unit) in present {
                    let UnitResult::VmaxPoint { curve, point } = unit else {
                        return Err(mismatch("not a lambda_max point"));
                    };
                    let points = &mut curves
                        .curves
                        .get_mut(*curve)
                        .ok_or_else(|| mismatch("a point of a curve the study lacks"))?
                        .points;
                    points.push(point.clone());
                    points.sort_by(|a, b| a.v_max_v.total_cmp(&b.v_max_v));
                }
                Ok(StudyResult::Vmax(curves))
            }
            (PlanKind::Map { t0_cr, .. }, Study::Map(spec)) => {
                let columns = spec.v_max.len();
                let mut result = LambdaMaxMap {
                    title: case_title(case),
                    controller: spec.controller,
                    v_max: spec.v_max.clone(),
                    t0_ratio: spec.t0_ratio.clone(),
                    t0_cr: Some(*t0_cr),
                    cells: vec![None; columns * spec.t0_ratio.len()],
                };
                for (_, unit) in present {
                    let UnitResult::MapCell { row, column, cell } = unit else {
                        return Err(mismatch("not a map cell"));
                    };
                    let slot = result
                        .cells
                        .get_mut(row * columns + column)
                        .filter(|_| *column < columns)
                        .ok_or_else(|| mismatch("a cell outside the map"))?;
                    *slot = Some(cell.clone());
                }
                Ok(StudyResult::Map(result))
            }
            (PlanKind::Placement { .. }, Study::Placement(spec)) => {
                let mut result = Placement {
                    title: case_title(case),
                    patch: spec.patch,
                    controller: spec.controller,
                    candidates: Vec::new(),
                };
                for (_, unit) in present {
                    let UnitResult::Placement(c) = unit else {
                        return Err(mismatch("not a placement candidate"));
                    };
                    result.candidates.push(c.clone());
                }
                Ok(StudyResult::Placement(result))
            }
            (PlanKind::LambdaMax, Study::LambdaMax { controller }) => {
                match units.first().and_then(|u| u.as_ref()) {
                    Some(UnitResult::LambdaMax { bracket, .. }) => Ok(StudyResult::LambdaMax {
                        controller: *controller,
                        bracket: bracket.clone(),
                    }),
                    Some(_) => Err(mismatch("not a lambda_max readout")),
                    None => Err(PanelError::Model(
                        "the lambda_max readout is not in yet".into(),
                    )),
                }
            }
            _ => Err(PanelError::Model(
                "internal: a study plan assembled with another study".into(),
            )),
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

/// A unit that is not what the study has in its place.
fn mismatch(what: &str) -> PanelError {
    PanelError::field("unit", what, "a unit of this study, in its place")
}

/// The loci from their steps (ascending lambda): each branch follows the roots by nearest
/// distance from one lambda to the next.
fn assemble_loci<'u>(
    built: &BuiltCase,
    case: &Case,
    ca: f64,
    lambda_cr: Option<f64>,
    present: impl Iterator<Item = &'u UnitResult>,
) -> Result<StudyResult> {
    let modal = &built.modal;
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
    let names = loci_names(modal);
    // Branches follow the roots by nearest distance from one lambda to the next.
    let mut per_loop: Vec<Vec<Vec<nalgebra::Complex<f64>>>> = vec![Vec::new(); names.len()];
    let mut done_lambdas = Vec::new();
    for unit in present {
        let UnitResult::LociRoots { lambda, loops } = unit else {
            return Err(mismatch("not a root-locus step"));
        };
        if loops.len() != names.len() {
            return Err(mismatch("a root-locus step with another set of loops"));
        }
        done_lambdas.push(*lambda);
        for (l, roots) in loops.iter().enumerate() {
            let roots: Vec<nalgebra::Complex<f64>> = roots
                .iter()
                .map(|&[re, im]| nalgebra::Complex::new(re, im))
                .collect();
            let ordered = match per_loop[l].last() {
                None => roots,
                Some(prev) => crate::flutter::match_branches(prev, roots),
            };
            per_loop[l].push(ordered);
        }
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
    Ok(StudyResult::Loci(Loci {
        title: format!("{}, c_a {ca}", case_title(case)),
        lambda_cr,
        lambdas: done_lambdas,
        modes,
        loops,
    }))
}

/// One continuation sweep: each lambda starts from the state the previous one ended in. Up
/// from rest (nudged by the initial perturbation wherever the response has died out, so that
/// an unstable rest state shows); down from the open-loop limit cycle at the top, the
/// controller switched on. Points in ascending lambda whichever way the sweep goes.
#[allow(clippy::too_many_arguments)]
fn sweep(
    built: &BuiltCase,
    case: &Case,
    spec: &BifurcationSpec,
    lambdas: &[f64],
    controller: ControllerKind,
    direction: Direction,
    control: &StudyControl,
    partial: &dyn Fn(&UnitResult, usize),
) -> Result<Branch> {
    let nudge = case.simulation.initial_w_over_h;
    let floor = (2.0 * nudge.abs()).max(1e-4);
    let ordered: Vec<f64> = match direction {
        Direction::Up => lambdas.to_vec(),
        Direction::Down => lambdas.iter().rev().copied().collect(),
    };
    let start = |lambda: f64| -> Result<crate::simulation::Simulation> {
        match direction {
            Direction::Up => simulation_for(built, &controller_case(case, controller, lambda)),
            Direction::Down => {
                let mut open =
                    simulation_for(built, &controller_case(case, ControllerKind::None, lambda))?;
                run_summary(&mut open, LMAX_SETTLE_TAU)?;
                open.set_controller(crate::control::controller_for(&controller_case(
                    case, controller, lambda,
                )))?;
                Ok(open)
            }
        }
    };
    let Some(&first) = ordered.first() else {
        return Err(PanelError::field(
            "lambda range",
            "empty",
            "at least one lambda",
        ));
    };
    let mut sim = start(first)?;
    let mut points = Vec::with_capacity(ordered.len());
    for (k, &lambda) in ordered.iter().enumerate() {
        control.check_cancelled()?;
        sim.set_lambda(lambda)?;
        if direction == Direction::Up && sim.w_over_h().abs() < nudge.abs() {
            sim.perturb(nudge);
        }
        let summary = run_summary(&mut sim, spec.duration_tau)?;
        let point = branch_point(lambda, &summary, floor);
        match direction {
            Direction::Up => points.push(point),
            Direction::Down => points.insert(0, point),
        }
        if summary.diverged.is_some() {
            // The state is gone: the sweep starts again as it began, at this lambda.
            sim = start(lambda)?;
        }
        partial(
            &UnitResult::Sweep(Branch {
                controller,
                direction,
                points: points.clone(),
                jumps: Vec::new(),
            }),
            k + 1,
        );
    }
    Ok(Branch {
        controller,
        direction,
        points,
        jumps: Vec::new(),
    })
}

/// The bifurcation view's suppressible intervals of one controller (its lambda_max scan).
fn suppressible_intervals(
    built: &BuiltCase,
    case: &Case,
    spec: &BifurcationSpec,
    lambda_cr: Option<f64>,
    controller: ControllerKind,
    control: &StudyControl,
) -> Result<SuppressibleIntervals> {
    let c = controller_case(case, controller, case.aero.lambda);
    let options = LambdaMaxOptions {
        resolution_of_lambda_cr: 0.05,
        tolerance: 0.01,
        lambda_to: spec.lambda_to.max(lambda_cr.unwrap_or(0.0)),
        ..Default::default()
    };
    match crate::experiment::lambda_max(built, &c, &options, &control.nested(&|_| {})) {
        Ok(r) => Ok(SuppressibleIntervals {
            controller,
            lambda_max: r.lambda_max,
            intervals: r.intervals,
        }),
        Err(PanelError::Cancelled) => Err(PanelError::Cancelled),
        // No flutter: nothing to suppress.
        Err(_) => Ok(SuppressibleIntervals {
            controller,
            lambda_max: None,
            intervals: Vec::new(),
        }),
    }
}

/// The loops the loci show: the open loop, and LQR and linearised FL where there is an actuator.
fn loci_names(modal: &ModalModel) -> Vec<&'static str> {
    if modal.channels() > 0 {
        vec!["open loop", "LQR", "FL (linearised)"]
    } else {
        vec!["open loop"]
    }
}

/// Each loop's upper roots at one lambda, by frequency.
fn loci_roots(modal: &ModalModel, case: &Case, lambda: f64) -> Result<Vec<Vec<[f64; 2]>>> {
    let t0 = case.thermal.t0;
    let mut matrices = vec![modal.state_matrix(lambda, t0)];
    if modal.channels() > 0 {
        use crate::control::Controller;
        let omega_n = crate::control::fl_target_frequencies(modal, &case.control.omega_n);
        let mut lqr = crate::control::Lqr::new(case.control.r);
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
    matrices
        .iter()
        .map(|a| {
            Ok(upper_roots(a, modal.n)?
                .into_iter()
                .map(|r| [r.re, r.im])
                .collect())
        })
        .collect()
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
    match quick_lambda_max(built, case, &control.nested(&|_| {})) {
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

/// T0_cr, lambda_cr and lambda_max with the patch replaced by `candidate`.
fn placement_candidate(
    case: &Case,
    spec: &PlacementSpec,
    label: &str,
    candidate: &Patch,
    control: &StudyControl,
) -> Result<PlacementCandidate> {
    let mut c = controller_case(case, spec.controller, case.aero.lambda);
    c.pzt.patches[spec.patch] = candidate.clone();
    Ok(match c.validate().and_then(|_| BuiltCase::build(&c)) {
        Ok(built) => {
            let t0_cr = built.model.critical_temperature()?;
            let lambda_cr =
                crate::flutter::flutter_boundary(&built.modal, c.thermal.t0)?.map(|f| f.lambda_cr);
            let (lambda_max, _, note) = lambda_max_point(&built, &c, control)?;
            PlacementCandidate {
                label: label.to_string(),
                patch: candidate.clone(),
                t0_cr,
                lambda_cr,
                lambda_max,
                note,
            }
        }
        Err(e) => PlacementCandidate {
            label: label.to_string(),
            patch: candidate.clone(),
            t0_cr: None,
            lambda_cr: None,
            lambda_max: None,
            note: Some(e.to_string()),
        },
    })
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
        let cancelled = std::sync::atomic::AtomicBool::new(true);
        let control = StudyControl {
            cancel: Some(&cancelled),
            report: &|_| {},
        };
        let study = Study::Loci(LociSpec::default());
        assert!(matches!(
            run_study(&Case::paper_note_basis(), &study, &control),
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
