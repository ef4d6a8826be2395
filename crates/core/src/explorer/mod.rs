//! The explorer's studies, headless: what the app's analysis views and `render --view` show.
//! A [`Study`] is plain data (serde, so the web build can hand it to a Web Worker); [`run_study`]
//! runs it to the end, reporting progress with partial results and stopping when cancelled.
//! [`StudyKind`] lists the studies; each lives in its own file, its spec implementing
//! `ExplorerStudy` (units laid out, run, recognised, assembled; its result's CSV):
//!
//! - `bifurcation`: limit-cycle amplitude against lambda by continuation, up from rest and
//!   down from the open-loop limit cycle at the top, per controller, with the suppressible
//!   intervals;
//! - `loci`: the eigenvalues of the open loop, the LQR loop and the linearised FL loop against
//!   lambda, each branch tracked through coalescence;
//! - `vmax`: lambda_max against the voltage limit, per controller;
//! - `map`: lambda_max over (V_max, T0/T0_cr), cells coarse to fine;
//! - `placement`: T0_cr, lambda_cr and lambda_max of the patch and of its one-element moves.
//!
//! The app's lambda_max readout runs as a study too ([`Study::LambdaMax`]), here.

mod bifurcation;
mod loci;
mod map;
mod placement;
mod vmax;

use bifurcation::BifurcationLayout;
pub use bifurcation::{
    BifurcationDiagram, BifurcationSpec, Branch, BranchPoint, Direction, SuppressibleIntervals,
    COEXIST_W_OVER_H, JUMP_W_OVER_H,
};
use loci::LociLayout;
pub use loci::{damping_ratio, Loci, LociSpec, LocusSet, ModeLabel};
use map::MapLayout;
pub use map::{LambdaMaxMap, MapCell, MapSpec};
use placement::PlacementLayout;
pub use placement::{Placement, PlacementCandidate, PlacementSpec};
use vmax::VmaxLayout;
pub use vmax::{VmaxCurve, VmaxCurves, VmaxPoint, VmaxSpec};

use std::sync::atomic::Ordering;

use serde::{Deserialize, Serialize};

use crate::analysis::BuiltCase;
use crate::case::{Case, ControllerKind, RunSpec};
use crate::error::{PanelError, Result};
use crate::experiment::{LambdaMax, LambdaMaxOptions, TrialPoint};
use crate::run_control::RunControl;

/// The explorer's studies, one entry each. The app's tabs and job slots, `render --view`,
/// `study run --view`, share links and the study files all take their names from here, so a
/// new study is a new entry, its spec and result, and its arms in [`StudySpecs`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StudyKind {
    Bifurcation,
    Loci,
    Vmax,
    Map,
    Placement,
}

impl StudyKind {
    pub const ALL: [StudyKind; 5] = [
        StudyKind::Bifurcation,
        StudyKind::Loci,
        StudyKind::Vmax,
        StudyKind::Map,
        StudyKind::Placement,
    ];

    /// The study's name: the `view` tag of its spec and result in JSON, the file stem of its
    /// exports, and its name in share links, `render --view` and `study run --view`.
    pub const fn name(self) -> &'static str {
        match self {
            StudyKind::Bifurcation => "bifurcation",
            StudyKind::Loci => "loci",
            StudyKind::Vmax => "vmax",
            StudyKind::Map => "map",
            StudyKind::Placement => "placement",
        }
    }

    /// The study's title on the app's tab.
    pub const fn title(self) -> &'static str {
        match self {
            StudyKind::Bifurcation => "Bifurcation",
            StudyKind::Loci => "Root loci",
            StudyKind::Vmax => "lambda_max vs V_max",
            StudyKind::Map => "lambda_max map",
            StudyKind::Placement => "Placement",
        }
    }

    /// The study named `name` (see [`StudyKind::name`]).
    pub fn from_name(name: &str) -> Option<StudyKind> {
        StudyKind::ALL.into_iter().find(|k| k.name() == name)
    }
}

/// One spec of each study: the explorer's settings, and where a study read from a file puts
/// its own.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct StudySpecs {
    pub bifurcation: BifurcationSpec,
    pub loci: LociSpec,
    pub vmax: VmaxSpec,
    pub map: MapSpec,
    pub placement: PlacementSpec,
}

impl StudySpecs {
    /// The study of `kind` with its current spec.
    pub fn study(&self, kind: StudyKind) -> Study {
        match kind {
            StudyKind::Bifurcation => Study::Bifurcation(self.bifurcation.clone()),
            StudyKind::Loci => Study::Loci(self.loci.clone()),
            StudyKind::Vmax => Study::Vmax(self.vmax.clone()),
            StudyKind::Map => Study::Map(self.map.clone()),
            StudyKind::Placement => Study::Placement(self.placement.clone()),
        }
    }

    /// Takes the spec of `study` as its kind's; None (and nothing taken) for the lambda_max
    /// readout, which is not one of the explorer's studies.
    pub fn set(&mut self, study: &Study) -> Option<StudyKind> {
        match study {
            Study::Bifurcation(s) => self.bifurcation = s.clone(),
            Study::Loci(s) => self.loci = s.clone(),
            Study::Vmax(s) => self.vmax = s.clone(),
            Study::Map(s) => self.map = s.clone(),
            Study::Placement(s) => self.placement = s.clone(),
            Study::LambdaMax { .. } => return None,
        }
        study.kind()
    }
}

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

impl Study {
    /// The explorer's study this is; None for the lambda_max readout.
    pub fn kind(&self) -> Option<StudyKind> {
        Some(match self {
            Study::Bifurcation(_) => StudyKind::Bifurcation,
            Study::Loci(_) => StudyKind::Loci,
            Study::Vmax(_) => StudyKind::Vmax,
            Study::Map(_) => StudyKind::Map,
            Study::Placement(_) => StudyKind::Placement,
            Study::LambdaMax { .. } => return None,
        })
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

impl StudyResult {
    /// The explorer's study this result is of; None for the lambda_max readout.
    pub fn kind(&self) -> Option<StudyKind> {
        Some(match self {
            StudyResult::Bifurcation(_) => StudyKind::Bifurcation,
            StudyResult::Loci(_) => StudyKind::Loci,
            StudyResult::Vmax(_) => StudyKind::Vmax,
            StudyResult::Map(_) => StudyKind::Map,
            StudyResult::Placement(_) => StudyKind::Placement,
            StudyResult::LambdaMax { .. } => return None,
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
    run: &RunSpec,
    control: &RunControl<TrialPoint>,
) -> Result<LambdaMax> {
    let options = LambdaMaxOptions {
        resolution_of_lambda_cr: 0.05,
        tolerance: 0.01,
        first_interval_only: true,
        ..Default::default()
    };
    crate::experiment::lambda_max(built, run, &options, control)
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

/// One of the explorer's studies, implemented on its spec in the study's own file
/// (`bifurcation.rs`, `loci.rs`, `vmax.rs`, `map.rs`, `placement.rs`): how the spec lays out
/// its independent units, runs one, recognises one, and assembles those in hand into its
/// result. [`StudyPlan`] dispatches to it.
trait ExplorerStudy {
    /// The units, laid out once per plan.
    type Layout;
    /// Checks the settings and lays out the units, with lambda_cr where the study draws it.
    fn plan(&self, built: &BuiltCase, case: &Case) -> Result<(Option<f64>, Self::Layout)>;
    fn unit_count(&self, layout: &Self::Layout) -> usize;
    /// A unit's share of the progress bar: its simulations.
    fn weight(&self, _layout: &Self::Layout, _index: usize) -> usize {
        1
    }
    /// Runs unit `index`; `partial` hears the unit's result so far and how many of its weight
    /// are done.
    fn run_unit(
        &self,
        inputs: &PlanInputs,
        layout: &Self::Layout,
        index: usize,
        control: &StudyControl,
        partial: &dyn Fn(&UnitResult, usize),
    ) -> Result<UnitResult>;
    /// Whether `unit` is a result for unit `index` (a sweep may be partial).
    fn fits(
        &self,
        inputs: &PlanInputs,
        layout: &Self::Layout,
        index: usize,
        unit: &UnitResult,
    ) -> bool;
    /// The result from the units in hand, in unit order (each one checked by `fits`).
    fn assemble(
        &self,
        inputs: &PlanInputs,
        layout: &Self::Layout,
        units: Vec<&UnitResult>,
    ) -> Result<StudyResult>;
}

/// What every unit of a plan shares.
struct PlanInputs<'a> {
    built: &'a BuiltCase,
    /// The study's base case: its title, and the model that the placement study varies.
    case: &'a Case,
    /// The base case's run on `built`, which the other studies vary.
    run: RunSpec,
    lambda_cr: Option<f64>,
}

/// The error for a unit index past the study's units.
fn unit_out_of_range(index: usize, count: usize) -> PanelError {
    PanelError::field(
        "unit",
        index,
        format!("an index below {count} (the study's units)"),
    )
}

/// A study made ready to run unit by unit: its grid, its order and what every unit shares,
/// computed once from the built model.
pub struct StudyPlan<'a> {
    inputs: PlanInputs<'a>,
    kind: PlanKind<'a>,
}

/// Each study's spec with its layout.
enum PlanKind<'a> {
    Bifurcation(&'a BifurcationSpec, BifurcationLayout),
    Loci(&'a LociSpec, LociLayout),
    Vmax(&'a VmaxSpec, VmaxLayout),
    Map(&'a MapSpec, MapLayout),
    Placement(&'a PlacementSpec, PlacementLayout),
    /// The app's lambda_max readout: one unit.
    Readout(ControllerKind),
}

/// `$body` for whichever explorer study the plan holds, with its spec and layout bound;
/// `$readout` for the lambda_max readout.
macro_rules! each_study {
    ($kind:expr, ($spec:ident, $layout:ident) => $body:expr, $controller:ident => $readout:expr) => {
        match $kind {
            PlanKind::Bifurcation($spec, $layout) => $body,
            PlanKind::Loci($spec, $layout) => $body,
            PlanKind::Vmax($spec, $layout) => $body,
            PlanKind::Map($spec, $layout) => $body,
            PlanKind::Placement($spec, $layout) => $body,
            PlanKind::Readout($controller) => $readout,
        }
    };
}

impl<'a> StudyPlan<'a> {
    /// Checks the study's settings (and that `case` describes `built`'s model) and lays out
    /// its units.
    pub fn new(built: &'a BuiltCase, case: &'a Case, study: &'a Study) -> Result<StudyPlan<'a>> {
        built.check_case(case)?;
        fn planned<S: ExplorerStudy>(
            spec: &S,
            built: &BuiltCase,
            case: &Case,
            lambda_cr: &mut Option<f64>,
        ) -> Result<S::Layout> {
            let (boundary, layout) = spec.plan(built, case)?;
            *lambda_cr = boundary;
            Ok(layout)
        }
        let mut lambda_cr = None;
        let lc = &mut lambda_cr;
        let kind = match study {
            Study::Bifurcation(s) => PlanKind::Bifurcation(s, planned(s, built, case, lc)?),
            Study::Loci(s) => PlanKind::Loci(s, planned(s, built, case, lc)?),
            Study::Vmax(s) => PlanKind::Vmax(s, planned(s, built, case, lc)?),
            Study::Map(s) => PlanKind::Map(s, planned(s, built, case, lc)?),
            Study::Placement(s) => PlanKind::Placement(s, planned(s, built, case, lc)?),
            Study::LambdaMax { controller } => PlanKind::Readout(*controller),
        };
        Ok(StudyPlan {
            inputs: PlanInputs {
                built,
                case,
                run: case.run_spec(),
                lambda_cr,
            },
            kind,
        })
    }

    /// How many independent units the study has.
    pub fn unit_count(&self) -> usize {
        each_study!(&self.kind, (spec, layout) => spec.unit_count(layout), _c => 1)
    }

    /// A unit's share of the progress bar: its simulations (a sweep has one per lambda).
    pub fn weight(&self, index: usize) -> usize {
        each_study!(&self.kind, (spec, layout) => spec.weight(layout, index), _c => 1)
    }

    /// Runs unit `index`. `partial` hears the unit's result so far and how many of its
    /// weight are done (a sweep after each lambda).
    pub fn run_unit(
        &self,
        index: usize,
        control: &StudyControl,
        partial: &dyn Fn(&UnitResult, usize),
    ) -> Result<UnitResult> {
        if index >= self.unit_count() {
            return Err(unit_out_of_range(index, self.unit_count()));
        }
        let inputs = &self.inputs;
        each_study!(
            &self.kind,
            (spec, layout) => spec.run_unit(inputs, layout, index, control, partial),
            controller => self.run_readout(*controller, control)
        )
    }

    /// The lambda_max readout's one unit.
    fn run_readout(
        &self,
        controller: ControllerKind,
        control: &StudyControl,
    ) -> Result<UnitResult> {
        let run = self.inputs.run.with_controller(controller);
        let trials = std::sync::atomic::AtomicUsize::new(0);
        let trial = |_: TrialPoint| {
            let done = trials.fetch_add(1, Ordering::Relaxed) + 1;
            control.progress(done, 0, None);
        };
        let bracket = match quick_lambda_max(self.inputs.built, &run, &control.nested(&trial)) {
            Ok(r) => r
                .bracket
                .ok_or_else(|| r.message.unwrap_or_else(|| "no lambda_max".into())),
            Err(PanelError::Cancelled) => return Err(PanelError::Cancelled),
            Err(e) => Err(e.to_string()),
        };
        Ok(UnitResult::LambdaMax {
            controller,
            bracket,
        })
    }

    /// Whether `unit` is a result for unit `index` of this plan (a sweep may be partial).
    fn fits(&self, index: usize, unit: &UnitResult) -> bool {
        let inputs = &self.inputs;
        each_study!(
            &self.kind,
            (spec, layout) => spec.fits(inputs, layout, index, unit),
            _c => index == 0 && matches!(unit, UnitResult::LambdaMax { .. })
        )
    }

    /// The study's result from the units in hand (`None`: not run yet): the whole result when
    /// every unit is in, else what the app shows so far.
    pub fn assemble(&self, units: &[Option<UnitResult>]) -> Result<StudyResult> {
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
        let present: Vec<&UnitResult> = units.iter().flatten().collect();
        let inputs = &self.inputs;
        each_study!(
            &self.kind,
            (spec, layout) => spec.assemble(inputs, layout, present),
            controller => match present.first() {
                Some(UnitResult::LambdaMax { bracket, .. }) => Ok(StudyResult::LambdaMax {
                    controller: *controller,
                    bracket: bracket.clone(),
                }),
                Some(_) => Err(mismatch("not a lambda_max readout")),
                None => Err(PanelError::Model(
                    "the lambda_max readout is not in yet".into(),
                )),
            }
        )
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

/// The run with `controller` acting from the start, at `lambda`.
fn controller_run(run: &RunSpec, controller: ControllerKind, lambda: f64) -> RunSpec {
    let mut r = run.with_controller_at(controller, lambda);
    r.control.switch_on_tau = 0.0;
    r
}

/// A unit that is not what the study has in its place.
fn mismatch(what: &str) -> PanelError {
    PanelError::field("unit", what, "a unit of this study, in its place")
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
    run: &RunSpec,
    control: &StudyControl,
) -> Result<QuickLambdaMax> {
    match quick_lambda_max(built, run, &control.nested(&|_| {})) {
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

fn opt(v: Option<f64>) -> String {
    v.map_or(String::new(), |v| format!("{v:.6}"))
}

impl StudyResult {
    /// The result as CSV: one row per plotted point, a header naming the columns and units.
    pub fn to_csv(&self) -> String {
        match self {
            StudyResult::Bifurcation(d) => d.to_csv(),
            StudyResult::Loci(l) => l.to_csv(),
            StudyResult::Vmax(v) => v.to_csv(),
            StudyResult::Map(m) => m.to_csv(),
            StudyResult::Placement(p) => p.to_csv(),
            StudyResult::LambdaMax {
                controller,
                bracket,
            } => {
                let mut out = String::from("controller,lambda_max_lo,lambda_max_hi,note\n");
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
                out
            }
        }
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

    #[test]
    fn each_study_kind_names_its_spec_in_json_and_its_spec_slot() {
        let mut specs = StudySpecs::default();
        for kind in StudyKind::ALL {
            let study = specs.study(kind);
            assert_eq!(study.kind(), Some(kind));
            let json: serde_json::Value = serde_json::to_value(&study).unwrap();
            assert_eq!(json["view"], kind.name(), "{kind:?}");
            assert_eq!(StudyKind::from_name(kind.name()), Some(kind));
            assert_eq!(specs.set(&study), Some(kind));
        }
        let mut map = MapSpec::with_cells_per_side(ControllerKind::Fl, 3);
        map.v_max[0] = 75.0;
        assert_eq!(specs.set(&Study::Map(map.clone())), Some(StudyKind::Map));
        assert_eq!(specs.study(StudyKind::Map), Study::Map(map));
        let readout = Study::LambdaMax {
            controller: ControllerKind::Lqr,
        };
        assert_eq!(specs.set(&readout), None);
        assert_eq!(
            specs.study(StudyKind::Bifurcation).kind(),
            Some(StudyKind::Bifurcation)
        );
    }
}
