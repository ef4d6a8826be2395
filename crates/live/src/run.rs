//! The one live run: the simulation worker that owns the live case ([`crate::worker`]), and the
//! background jobs, among them the lambda_max readout that the worker schedules when the
//! settings change. A front end sends it commands and draws what it reports; it starts its
//! own studies on the same [`Jobs`] (one runner, so that a web page's job hooks have one
//! reader). Headless: the tests drive it without a window.

use panel_flutter_core::case::{Case, ControllerKind};
use panel_flutter_core::explorer::{Study, StudyResult};

use crate::jobs::{JobError, Jobs, Slot};
use crate::worker::{Command, ControllerSettings, Message, ModelInfo, WorkerCore};

/// Where the worker runs.
enum Backend {
    #[cfg(not(target_arch = "wasm32"))]
    Thread(crate::worker::WorkerThread),
    /// In the caller's time slices (the web build, and natively when no thread can start).
    Inline(Box<WorkerCore>, Vec<Command>),
}

/// lambda_max of a controller as the readout shows it: its bracket, or why there is none.
pub type LambdaMaxReadout = Result<[f64; 2], String>;

/// The live run: the worker, its model, the jobs and the lambda_max readout.
pub struct LiveRun {
    backend: Backend,
    /// Every background job: the readout's searches (slots `Slot::LambdaMax`) and the front
    /// end's studies.
    pub jobs: Jobs,
    /// The model the worker last reported ready: the readout's searches run on it.
    model: Option<ModelInfo>,
    /// LQR's and FL's readout, once known for the current settings.
    lambda_max: [Option<LambdaMaxReadout>; 2],
}

impl LiveRun {
    /// The run on its own thread, which calls `wake` after each slice (to ask for a frame);
    /// in the caller's slices where no thread can start.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn spawn(
        case: Case,
        controller: ControllerSettings,
        playback: f64,
        wake: impl Fn() + Send + 'static,
    ) -> LiveRun {
        let backend = match crate::worker::WorkerThread::spawn(
            case.clone(),
            controller.clone(),
            playback,
            wake,
        ) {
            Ok(thread) => Backend::Thread(thread),
            Err(_) => Backend::Inline(
                Box::new(WorkerCore::new(case, controller, playback)),
                Vec::new(),
            ),
        };
        LiveRun::on(backend)
    }

    /// The run in the caller's time slices ([`LiveRun::poll`] steps it).
    pub fn inline(case: Case, controller: ControllerSettings, playback: f64) -> LiveRun {
        LiveRun::on(Backend::Inline(
            Box::new(WorkerCore::new(case, controller, playback)),
            Vec::new(),
        ))
    }

    fn on(backend: Backend) -> LiveRun {
        LiveRun {
            backend,
            jobs: Jobs::default(),
            model: None,
            lambda_max: [None, None],
        }
    }

    pub fn send(&mut self, command: Command) {
        match &mut self.backend {
            #[cfg(not(target_arch = "wasm32"))]
            Backend::Thread(t) => t.send(command),
            Backend::Inline(_, queue) => queue.push(command),
        }
    }

    /// What the worker reported since the last call (stepping an inline worker by `wall_dt`
    /// seconds first). The run has acted on it already: a new model is the readout's, a
    /// settings change cancels the readout's searches and a search request starts one.
    pub fn poll(&mut self, wall_dt: f64) -> Vec<Message> {
        let messages = match &mut self.backend {
            #[cfg(not(target_arch = "wasm32"))]
            Backend::Thread(t) => t.messages(),
            Backend::Inline(core, queue) => {
                core.tick(std::mem::take(queue), wall_dt);
                core.take_messages()
            }
        };
        for m in &messages {
            match m {
                Message::ModelReady(info) => {
                    self.model = Some(info.clone());
                    self.lambda_max = [None, None];
                }
                Message::LambdaMaxPending => {
                    self.lambda_max = [None, None];
                    for kind in [ControllerKind::Lqr, ControllerKind::Fl] {
                        self.jobs.cancel(Slot::LambdaMax(kind));
                    }
                }
                Message::LambdaMaxSearch { controller, case } => {
                    // After a rebuild that failed, the model in hand is the previous case's:
                    // the job then builds its own and reports the real error.
                    let built = self
                        .model
                        .as_ref()
                        .filter(|m| m.built.check_case(case).is_ok())
                        .map(|m| m.built.clone());
                    self.jobs.start(
                        Study::LambdaMax {
                            controller: *controller,
                        },
                        case,
                        built,
                    );
                }
                _ => {}
            }
        }
        messages
    }

    /// Applies what the jobs reported: a finished readout search sets its controller's
    /// lambda_max. Returns the other slots (the front end's studies) that finished.
    pub fn pump_jobs(&mut self) -> Vec<Slot> {
        let mut studies = Vec::new();
        for slot in self.jobs.pump() {
            let Slot::LambdaMax(kind) = slot else {
                studies.push(slot);
                continue;
            };
            let Some(job) = self.jobs.get(slot) else {
                continue;
            };
            let readout = match (&job.result, &job.error) {
                (Some(StudyResult::LambdaMax { bracket, .. }), _) => bracket.clone(),
                (_, Some(JobError::Cancelled)) => continue,
                (_, Some(e)) => Err(e.to_string()),
                (_, None) => continue,
            };
            self.lambda_max[readout_index(kind)] = Some(readout);
        }
        studies
    }

    /// lambda_max of a controller at the current settings, once its search is done.
    pub fn lambda_max_of(&self, kind: ControllerKind) -> Option<&LambdaMaxReadout> {
        match kind {
            ControllerKind::None => None,
            _ => self.lambda_max[readout_index(kind)].as_ref(),
        }
    }

    /// Stops the worker (which finishes, and so flushes, any recording).
    pub fn shutdown(&mut self) {
        #[cfg(not(target_arch = "wasm32"))]
        if let Backend::Thread(t) = &mut self.backend {
            t.shutdown();
        }
    }
}

/// The readout's index of a controller (LQR 0, FL 1).
fn readout_index(kind: ControllerKind) -> usize {
    match kind {
        ControllerKind::Lqr => 0,
        _ => 1,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use panel_flutter_core::analysis::BuiltCase;
    use panel_flutter_core::explorer::quick_lambda_max;
    use panel_flutter_core::run_control::RunControl;

    /// The run schedules its own readout: a run started headless reports, with no front end
    /// doing anything but polling, the LQR lambda_max that the core's readout search gives
    /// for the same case and controls (bit for bit), and a settings change starts it again.
    #[test]
    fn the_live_run_schedules_and_reports_its_own_lambda_max() {
        let case = Case::paper_note_basis();
        let controller = ControllerSettings {
            kind: ControllerKind::Lqr,
            r: case.control.r,
            zeta: case.control.zeta,
            omega_n_scale: 1.0,
            v_max: case.v_max(),
        };
        let mut run = LiveRun::inline(case.clone(), controller.clone(), 0.005);
        let wait_for_lqr = |run: &mut LiveRun| {
            let start = std::time::Instant::now();
            while start.elapsed().as_secs_f64() < 120.0 {
                run.poll(0.01);
                run.pump_jobs();
                if let Some(r) = run.lambda_max_of(ControllerKind::Lqr) {
                    return r.clone();
                }
                std::thread::sleep(std::time::Duration::from_millis(5));
            }
            panic!("no lambda_max readout within 120 s");
        };
        let readout = wait_for_lqr(&mut run);
        let built = BuiltCase::build(&case).unwrap();
        let design = crate::worker::design_case(&case, &controller, Some(built.design_modal()));
        let expected = quick_lambda_max(&built, &design.run_spec(), &RunControl::silent())
            .unwrap()
            .bracket
            .ok_or("no lambda_max")
            .map_err(String::from);
        assert_eq!(readout, expected);
        // A lower voltage limit: the readout is pending, then searched again, and lower.
        run.send(Command::SetController(ControllerSettings {
            v_max: 0.5 * controller.v_max,
            ..controller.clone()
        }));
        let start = std::time::Instant::now();
        while run.lambda_max_of(ControllerKind::Lqr).is_some() {
            assert!(
                start.elapsed().as_secs_f64() < 30.0,
                "the readout never went pending"
            );
            run.poll(0.01);
            run.pump_jobs();
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        let lower = wait_for_lqr(&mut run);
        match (lower, readout) {
            (Ok([lower, _]), Ok([full, _])) => assert!(lower < full, "{lower} >= {full}"),
            other => panic!("{other:?}"),
        }
    }
}
