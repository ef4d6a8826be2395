//! The bifurcation study: limit-cycle amplitude against lambda by continuation, up from rest
//! and down from the open-loop limit cycle at the top, per controller, with the suppressible
//! intervals.

use serde::{Deserialize, Serialize};

use super::{
    case_title, controller_run, lambda_grid, mismatch, opt, unit_out_of_range, ExplorerStudy,
    PlanInputs, StudyControl, StudyResult, UnitResult,
};
use crate::analysis::BuiltCase;
use crate::case::{Case, ControllerKind, RunSpec};
use crate::error::{PanelError, Result};
use crate::experiment::{run_summary, simulation_for, LambdaMaxOptions, LMAX_SETTLE_TAU};

/// A branch jump: neighbouring points of one sweep whose amplitudes differ by more than this
/// (w/h). A grid step that resolves the square-root growth above lambda_cr stays below it.
pub const JUMP_W_OVER_H: f64 = 0.3;

/// Up and down sweeps that differ by more than this (w/h) at one lambda: coexisting branches.
pub const COEXIST_W_OVER_H: f64 = 0.3;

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

    /// The diagram as CSV: a row per point of each sweep, the intervals as comments.
    pub fn to_csv(&self) -> String {
        let mut out = String::new();
        out.push_str(&format!("# {}\n", self.title));
        out.push_str(
            "controller,direction,lambda,w_max_over_h,omega_over_omega0,settled,diverged,jump\n",
        );
        for b in &self.branches {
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
        for i in &self.intervals {
            for [lo, hi] in &i.intervals {
                out.push_str(&format!(
                    "# suppressible,{},{lo:.6},{hi:.6}\n",
                    i.controller.name()
                ));
            }
        }
        out
    }
}

/// The units: a sweep per (controller, direction), then an interval scan per controller.
pub(super) struct BifurcationLayout {
    lambdas: Vec<f64>,
    sweeps: Vec<(ControllerKind, Direction)>,
    intervals: Vec<ControllerKind>,
}

impl ExplorerStudy for BifurcationSpec {
    type Layout = BifurcationLayout;

    fn plan(&self, built: &BuiltCase, case: &Case) -> Result<(Option<f64>, BifurcationLayout)> {
        let lambda_cr =
            crate::flutter::flutter_boundary(&built.modal, case.thermal.t0)?.map(|f| f.lambda_cr);
        let lambdas = lambda_grid(self.lambda_from, self.lambda_to, self.lambda_step)?;
        if !(self.duration_tau.is_finite() && self.duration_tau > 0.0) {
            return Err(PanelError::field(
                "duration_tau",
                self.duration_tau,
                "a finite number > 0",
            ));
        }
        let sweeps = self
            .controllers
            .iter()
            .flat_map(|&c| [(c, Direction::Up), (c, Direction::Down)])
            .collect();
        let intervals = if self.intervals {
            self.controllers
                .iter()
                .copied()
                .filter(|c| *c != ControllerKind::None)
                .collect()
        } else {
            Vec::new()
        };
        Ok((
            lambda_cr,
            BifurcationLayout {
                lambdas,
                sweeps,
                intervals,
            },
        ))
    }

    fn unit_count(&self, layout: &BifurcationLayout) -> usize {
        layout.sweeps.len() + layout.intervals.len()
    }

    fn weight(&self, layout: &BifurcationLayout, index: usize) -> usize {
        if index < layout.sweeps.len() {
            layout.lambdas.len()
        } else {
            1
        }
    }

    fn run_unit(
        &self,
        inputs: &PlanInputs,
        layout: &BifurcationLayout,
        index: usize,
        control: &StudyControl,
        partial: &dyn Fn(&UnitResult, usize),
    ) -> Result<UnitResult> {
        let (built, run) = (inputs.built, &inputs.run);
        if let Some(&(controller, direction)) = layout.sweeps.get(index) {
            let branch = sweep(
                built,
                run,
                self,
                &layout.lambdas,
                controller,
                direction,
                control,
                partial,
            )?;
            Ok(UnitResult::Sweep(branch))
        } else {
            let controller = *layout
                .intervals
                .get(index - layout.sweeps.len())
                .ok_or_else(|| unit_out_of_range(index, self.unit_count(layout)))?;
            suppressible_intervals(built, run, self, inputs.lambda_cr, controller, control)
                .map(UnitResult::Intervals)
        }
    }

    fn fits(
        &self,
        _inputs: &PlanInputs,
        layout: &BifurcationLayout,
        index: usize,
        unit: &UnitResult,
    ) -> bool {
        match unit {
            UnitResult::Sweep(b) => {
                layout.sweeps.get(index) == Some(&(b.controller, b.direction))
                    && b.points.len() <= layout.lambdas.len()
            }
            UnitResult::Intervals(i) => {
                index >= layout.sweeps.len()
                    && layout.intervals.get(index - layout.sweeps.len()) == Some(&i.controller)
            }
            _ => false,
        }
    }

    fn assemble(
        &self,
        inputs: &PlanInputs,
        _layout: &BifurcationLayout,
        units: Vec<&UnitResult>,
    ) -> Result<StudyResult> {
        let mut diagram = BifurcationDiagram {
            title: case_title(inputs.case),
            lambda_cr: inputs.lambda_cr,
            duration_tau: self.duration_tau,
            branches: Vec::new(),
            intervals: Vec::new(),
        };
        for unit in units {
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

/// One continuation sweep: each lambda starts from the state the previous one ended in. Up
/// from rest (nudged by the initial perturbation wherever the response has died out, so that
/// an unstable rest state shows); down from the open-loop limit cycle at the top, the
/// controller switched on. Points in ascending lambda whichever way the sweep goes.
#[allow(clippy::too_many_arguments)]
fn sweep(
    built: &BuiltCase,
    run: &RunSpec,
    spec: &BifurcationSpec,
    lambdas: &[f64],
    controller: ControllerKind,
    direction: Direction,
    control: &StudyControl,
    partial: &dyn Fn(&UnitResult, usize),
) -> Result<Branch> {
    let nudge = run.simulation.initial_w_over_h;
    let floor = (2.0 * nudge.abs()).max(1e-4);
    let ordered: Vec<f64> = match direction {
        Direction::Up => lambdas.to_vec(),
        Direction::Down => lambdas.iter().rev().copied().collect(),
    };
    let start = |lambda: f64| -> Result<crate::simulation::Simulation> {
        match direction {
            Direction::Up => simulation_for(built, &controller_run(run, controller, lambda)),
            Direction::Down => {
                let mut open =
                    simulation_for(built, &controller_run(run, ControllerKind::None, lambda))?;
                run_summary(&mut open, LMAX_SETTLE_TAU)?;
                open.set_controller(crate::control::controller_for(
                    &controller_run(run, controller, lambda).control,
                ))?;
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
    run: &RunSpec,
    spec: &BifurcationSpec,
    lambda_cr: Option<f64>,
    controller: ControllerKind,
    control: &StudyControl,
) -> Result<SuppressibleIntervals> {
    let r = controller_run(run, controller, run.point.lambda);
    let options = LambdaMaxOptions {
        resolution_of_lambda_cr: 0.05,
        tolerance: 0.01,
        lambda_to: spec.lambda_to.max(lambda_cr.unwrap_or(0.0)),
        ..Default::default()
    };
    match crate::experiment::lambda_max(built, &r, &options, &control.nested(&|_| {})) {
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
