//! lambda_max against the size of the modal basis (`panel-flutter convergence --closed-loop`):
//! the full lambda_max scan (`experiment::lambda_max`) in one basis per row, and the smallest
//! basis whose answer the next one confirms.

use serde::{Deserialize, Serialize};

use crate::analysis::BuiltCase;
use crate::case::{Case, ModeSelection};
use crate::error::{PanelError, Result};
use crate::experiment::{lambda_max, LambdaMaxOptions, TrialPoint};
use crate::run_control::RunControl;

/// Two basis sizes agree when lambda_cr and lambda_max differ by at most this fraction.
pub const AGREEMENT: f64 = 0.02;

/// One basis of the table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConvergenceRow {
    pub selection: String,
    pub count: usize,
    pub phases: usize,
    pub lambda_cr: f64,
    /// None when no interval starts at lambda_cr (`message` says why).
    pub lambda_max: Option<f64>,
    /// Every suppressible interval of the scan, [lo, hi].
    pub intervals: Vec<[f64; 2]>,
    /// Nonlinear trials the scan ran (grid points and bisections).
    pub trials: usize,
    /// Evaluations of the plant's nonlinear force over those trials
    /// (`LambdaMax::force_evaluations`; None: not counted).
    #[serde(default)]
    pub force_evaluations: Option<u64>,
    pub wall_s: f64,
    pub message: Option<String>,
}

/// The smallest basis that the next larger one confirms.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Converged {
    pub selection: String,
    pub count: usize,
    pub lambda_max: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClosedLoopConvergence {
    pub controller: String,
    pub lambda_to: f64,
    /// The scan's grid step as a fraction of each row's lambda_cr.
    pub resolution_of_lambda_cr: f64,
    pub tolerance: f64,
    pub agreement: f64,
    pub rows: Vec<ConvergenceRow>,
    pub converged: Option<Converged>,
    /// Why `converged` is null, or what it does not compare.
    pub note: String,
}

/// Where the table has come: a trial of the basis being scanned, or a finished row.
#[derive(Debug, Clone)]
pub enum ConvergenceProgress {
    Trial {
        count: usize,
        trials: usize,
        last: TrialPoint,
    },
    Row(ConvergenceRow),
}

fn relative_difference(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-300)
}

/// Whether `row` agrees with `next` (the next larger basis): lambda_cr and lambda_max within
/// `AGREEMENT`. The isolated intervals above lambda_max are not compared: they are single grid
/// points in a band where the outcome depends on the switch-on state (see the guide).
pub fn agrees(row: &ConvergenceRow, next: &ConvergenceRow) -> bool {
    match (row.lambda_max, next.lambda_max) {
        (Some(a), Some(b)) => {
            relative_difference(a, b) <= AGREEMENT
                && relative_difference(row.lambda_cr, next.lambda_cr) <= AGREEMENT
        }
        _ => false,
    }
}

/// The full lambda_max scan of `case` (its controller, lambda range options and phases) in
/// each basis `selection` x `counts[k]`, then the smallest count whose lambda_max the next
/// count confirms.
pub fn closed_loop_convergence(
    case: &Case,
    selection: ModeSelection,
    counts: &[usize],
    options: &LambdaMaxOptions,
    control: &RunControl<ConvergenceProgress>,
) -> Result<ClosedLoopConvergence> {
    check_counts(counts)?;
    let rows = counts
        .iter()
        .map(|&count| convergence_row(case, selection, count, options, control))
        .collect::<Result<Vec<_>>>()?;
    Ok(convergence_table(case, selection, options, rows))
}

/// Checks the basis sizes of a convergence table: at least two, increasing, none zero.
pub fn check_counts(counts: &[usize]) -> Result<()> {
    if counts.len() < 2 {
        return Err(PanelError::field(
            "--counts",
            format!("{counts:?}"),
            "at least two basis sizes (each row is checked against the next)",
        ));
    }
    if counts.windows(2).any(|w| w[0] >= w[1]) || counts[0] == 0 {
        return Err(PanelError::field(
            "--counts",
            format!("{counts:?}"),
            "increasing basis sizes >= 1",
        ));
    }
    Ok(())
}

/// One row of the table: the full lambda_max scan in the basis `selection` x `count`.
pub fn convergence_row(
    case: &Case,
    selection: ModeSelection,
    count: usize,
    options: &LambdaMaxOptions,
    control: &RunControl<ConvergenceProgress>,
) -> Result<ConvergenceRow> {
    let mut c = case.clone();
    c.modes.count = count;
    c.modes.selection = selection;
    c.validate()?;
    let start = web_time::Instant::now();
    let built = BuiltCase::build(&c)?;
    let trials = std::sync::atomic::AtomicUsize::new(0);
    let trial = |last: TrialPoint| {
        let done = trials.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        control.report(ConvergenceProgress::Trial {
            count,
            trials: done,
            last,
        });
    };
    let result = lambda_max(&built, &c.run_spec(), options, &control.nested(&trial))?;
    let row = ConvergenceRow {
        selection: selection.name().into(),
        count,
        phases: options.phases,
        lambda_cr: result.lambda_cr,
        lambda_max: result.lambda_max,
        intervals: result.intervals,
        trials: result.trials.len(),
        force_evaluations: result.force_evaluations,
        wall_s: start.elapsed().as_secs_f64(),
        message: result.message,
    };
    control.report(ConvergenceProgress::Row(row.clone()));
    Ok(row)
}

/// The table from its rows (in increasing basis size): which basis the next one confirms.
pub fn convergence_table(
    case: &Case,
    selection: ModeSelection,
    options: &LambdaMaxOptions,
    rows: Vec<ConvergenceRow>,
) -> ClosedLoopConvergence {
    let converged = rows
        .windows(2)
        .find(|w| agrees(&w[0], &w[1]))
        .and_then(|w| {
            w[0].lambda_max.map(|lambda_max| Converged {
                selection: w[0].selection.clone(),
                count: w[0].count,
                lambda_max,
            })
        });
    let note = match &converged {
        Some(c) => format!(
            "{} {} modes: lambda_max {:.1} agrees with the next basis within {:.0} % (lambda_cr too); the isolated intervals above lambda_max are not compared",
            c.count,
            c.selection,
            c.lambda_max,
            100.0 * AGREEMENT
        ),
        None => {
            let trend: Vec<String> = rows
                .iter()
                .map(|r| {
                    format!(
                        "{}: {}",
                        r.count,
                        r.lambda_max.map_or("none".into(), |l| format!("{l:.1}"))
                    )
                })
                .collect();
            format!(
                "no basis size agrees with the next within {:.0} %: lambda_max is not converged at {} {} modes ({})",
                100.0 * AGREEMENT,
                rows.last().map_or(0, |r| r.count),
                selection.name(),
                trend.join(", ")
            )
        }
    };
    ClosedLoopConvergence {
        controller: case.control.controller.name().into(),
        lambda_to: options.lambda_to,
        resolution_of_lambda_cr: options.resolution_of_lambda_cr,
        tolerance: options.tolerance,
        agreement: AGREEMENT,
        rows,
        converged,
        note,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(count: usize, lambda_cr: f64, lambda_max: Option<f64>) -> ConvergenceRow {
        ConvergenceRow {
            selection: "coalescence".into(),
            count,
            phases: 1,
            lambda_cr,
            lambda_max,
            intervals: Vec::new(),
            trials: 0,
            force_evaluations: None,
            wall_s: 0.0,
            message: None,
        }
    }

    #[test]
    fn agreement_needs_both_lambda_cr_and_lambda_max_within_two_percent() {
        let base = row(8, 300.0, Some(1000.0));
        assert!(agrees(&base, &row(12, 303.0, Some(1015.0))));
        assert!(!agrees(&base, &row(12, 303.0, Some(1030.0))));
        assert!(!agrees(&base, &row(12, 320.0, Some(1000.0))));
        assert!(!agrees(&base, &row(12, 300.0, None)));
    }

    #[test]
    fn counts_must_be_at_least_two_and_increasing() {
        let case = Case::paper_note_basis();
        let options = LambdaMaxOptions::default();
        for counts in [&[8][..], &[8, 8], &[12, 8], &[0, 4]] {
            let err = closed_loop_convergence(
                &case,
                ModeSelection::Coalescence,
                counts,
                &options,
                &RunControl::silent(),
            )
            .expect_err("bad counts");
            assert!(err.to_string().contains("--counts"), "{err}");
        }
    }
}
