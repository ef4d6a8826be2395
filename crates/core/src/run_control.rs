//! How every long computation of the core is followed and stopped: the lambda_max scans, the
//! closed-loop convergence table, the explorer's studies and the sharded studies all take one
//! `RunControl`, whatever they report.

use std::sync::atomic::{AtomicBool, Ordering};

use crate::error::{PanelError, Result};

/// What a long run reports its progress to (`P`: a scan's trial, a study's progress, a table's
/// row) and is stopped by: once `cancel` is set it returns `PanelError::Cancelled` before its
/// next unit of work (a trial, a cell, a run).
pub struct RunControl<'a, P> {
    pub cancel: Option<&'a AtomicBool>,
    pub report: &'a (dyn Fn(P) + Sync),
}

// By hand: a derive would ask P to be Copy, but only references are copied.
impl<P> Clone for RunControl<'_, P> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<P> Copy for RunControl<'_, P> {}

impl<P: 'static> RunControl<'static, P> {
    /// Runs to the end and reports to nobody.
    pub fn silent() -> RunControl<'static, P> {
        RunControl {
            cancel: None,
            report: &|_| {},
        }
    }
}

impl<'a, P> RunControl<'a, P> {
    /// Reports to `report`; cannot be cancelled.
    pub fn reporting(report: &'a (dyn Fn(P) + Sync)) -> RunControl<'a, P> {
        RunControl {
            cancel: None,
            report,
        }
    }

    /// `PanelError::Cancelled` once the run's user has asked it to stop.
    pub fn check_cancelled(&self) -> Result<()> {
        if self.cancel.is_some_and(|c| c.load(Ordering::Relaxed)) {
            Err(PanelError::Cancelled)
        } else {
            Ok(())
        }
    }

    pub fn report(&self, progress: P) {
        (self.report)(progress);
    }

    /// The same cancellation with other reports: a run inside this one (a study's lambda_max
    /// search) stops when this one is cancelled.
    pub fn nested<'b, Q>(&'b self, report: &'b (dyn Fn(Q) + Sync)) -> RunControl<'b, Q> {
        RunControl {
            cancel: self.cancel,
            report,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_set_flag_cancels_the_run_and_its_nested_runs() {
        let flag = AtomicBool::new(false);
        let seen = std::sync::Mutex::new(Vec::new());
        let report = |p: usize| seen.lock().unwrap().push(p);
        let control = RunControl {
            cancel: Some(&flag),
            report: &report,
        };
        let nested = control.nested(&|_: &str| {});
        control.report(3);
        assert!(control.check_cancelled().is_ok() && nested.check_cancelled().is_ok());
        flag.store(true, Ordering::Relaxed);
        assert!(matches!(
            control.check_cancelled(),
            Err(PanelError::Cancelled)
        ));
        assert!(matches!(
            nested.check_cancelled(),
            Err(PanelError::Cancelled)
        ));
        assert!(RunControl::<usize>::silent().check_cancelled().is_ok());
        assert_eq!(*seen.lock().unwrap(), vec![3]);
    }
}
