//! The simulation worker: owns the model and the running [`Simulation`], takes commands and
//! returns messages. [`WorkerCore`] is a plain state machine stepped in time slices, so the web
//! build (no threads) can call it each frame; [`WorkerThread`] runs it on a thread natively and
//! wakes the UI after each slice.

use std::collections::VecDeque;
#[cfg(not(target_arch = "wasm32"))]
use std::sync::mpsc::{self, Receiver, Sender};
use std::sync::Arc;

use panel_flutter_core::analysis::BuiltCase;
use panel_flutter_core::case::{Case, ControllerKind};
use panel_flutter_core::control::controller_for;
use panel_flutter_core::error::PanelError;
use panel_flutter_core::flutter::flutter_boundary;
use panel_flutter_core::simulation::{Simulation, SimulationOptions};

/// Controller choice and its design parameters, as the app's controls set them.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ControllerSettings {
    pub kind: ControllerKind,
    pub r: f64,
    pub zeta: f64,
    /// Target frequencies of feedback linearisation as a multiple of the open-loop ones.
    pub omega_n_scale: f64,
    pub v_max: f64,
}

/// What the UI asks of the worker.
#[derive(Debug, Clone)]
pub enum Command {
    SetLambda(f64),
    SetT0(f64),
    SetController(ControllerSettings),
    /// Simulated seconds per wall-clock second.
    SetPlayback(f64),
    Pause(bool),
    Reset,
    /// Adds this w/h at the observation point, in the first mode's shape.
    Kick(f64),
    /// Builds a new model (mesh, modes, plate...) and restarts on it.
    Rebuild(Box<Case>),
    /// Records the run from now on into a file, through the front end's recording.
    #[cfg(not(target_arch = "wasm32"))]
    StartRecording(std::path::PathBuf, RecordingStarter),
    #[cfg(not(target_arch = "wasm32"))]
    StopRecording,
    Quit,
}

/// A recording of the live run, fed every step. The app hands the worker a Rerun recorder
/// (`panel-flutter-record`); the live run knows no recording format, so this crate links no
/// rerun.
#[cfg(not(target_arch = "wasm32"))]
pub trait LiveRecording: Send {
    /// The state after one step; `playback` (simulated seconds per wall-clock second) paces
    /// what the recording keeps of the surface.
    fn log_step(&mut self, sim: &Simulation, controller: &str, playback: f64);
    /// Flushes the recording and moves its file into place.
    fn finish(self: Box<Self>) -> Result<std::path::PathBuf, String>;
}

/// Opens a recording of a built model at a path.
#[cfg(not(target_arch = "wasm32"))]
pub type StartRecording =
    dyn Fn(&std::path::Path, &BuiltCase) -> Result<Box<dyn LiveRecording>, String> + Send + Sync;

/// How the front end records (a command carries it, so the worker needs no recording crate).
#[cfg(not(target_arch = "wasm32"))]
#[derive(Clone)]
pub struct RecordingStarter(pub Arc<StartRecording>);

#[cfg(not(target_arch = "wasm32"))]
impl std::fmt::Debug for RecordingStarter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("RecordingStarter")
    }
}

/// One kept step of the history.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HistoryPoint {
    pub tau: f64,
    pub w_over_h: f64,
    pub w_dot_over_h: f64,
    pub voltage_v: f64,
    pub eta: [f64; MAX_PLOTTED_MODES],
    /// The observer's estimate of w/h at the latest reading; NaN without an observer.
    pub estimate_w_over_h: f64,
}

/// Modal coordinates beyond this are simulated but not plotted.
pub const MAX_PLOTTED_MODES: usize = 8;

/// The state after a slice, with the history since the last one.
#[derive(Debug, Clone)]
pub struct Snapshot {
    pub history: Vec<HistoryPoint>,
    pub tau: f64,
    pub time_s: f64,
    pub eta: Vec<f64>,
    /// The channel voltage of largest magnitude, V.
    pub voltage_v: f64,
    /// Every channel's voltage, V.
    pub voltages_v: Vec<f64>,
    pub w_over_h: f64,
    pub lambda: f64,
    pub t0: f64,
    pub controller_on: bool,
    pub paused: bool,
    /// How far the simulation is behind the requested playback, in wall-clock seconds.
    pub lag_s: f64,
    pub commands_handled: u64,
    pub steps: u64,
    /// Modes of the plant and of the controller's design model (`control.design_basis`).
    pub plant_modes: usize,
    pub design_modes: usize,
    /// The share of the plant's modal energy outside the design basis over about the last
    /// `DESIGN_ENERGY_WINDOW_TAU` (None when the controller is designed on the plant's basis).
    pub out_of_design_energy_fraction: Option<f64>,
}

/// Time constant (tau) of the running share of the energy outside the design basis.
pub const DESIGN_ENERGY_WINDOW_TAU: f64 = 10.0;

/// A model that is ready, with its linear analyses.
#[derive(Clone)]
pub struct ModelInfo {
    pub built: Arc<BuiltCase>,
    pub lambda_cr: Option<f64>,
    /// lambda_cr with the converged basis, and that basis.
    pub lambda_cr_converged: Option<(f64, panel_flutter_core::analysis::ConvergedBasis)>,
    pub t0_cr: Option<f64>,
    /// Where the open loop is stable again above lambda_cr, within the app's lambda range.
    pub restabilised: Vec<[f64; 2]>,
    pub build_seconds: f64,
}

pub enum Message {
    Building(String),
    ModelReady(ModelInfo),
    Snapshot(Snapshot),
    /// The settings changed: earlier lambda_max results no longer hold.
    LambdaMaxPending,
    /// lambda_max of this controller should be searched at these settings (the live run starts
    /// a background job, see [`crate::run`]).
    LambdaMaxSearch {
        controller: ControllerKind,
        case: Box<Case>,
    },
    /// The run stopped; the text says when and why. The worker pauses.
    Diverged(String),
    Error(String),
    #[cfg(not(target_arch = "wasm32"))]
    Recording {
        path: Option<std::path::PathBuf>,
        finished: Option<Result<std::path::PathBuf, String>>,
    },
}

/// The case as the controls set it: the controller, R, zeta, V_max and the FL target
/// frequencies (the modal ones times the controls' w_n/Omega, when `modal` is known).
pub fn design_case(
    case: &Case,
    controller: &ControllerSettings,
    modal: Option<&panel_flutter_core::modal::ModalModel>,
) -> Case {
    let mut c = case.clone();
    c.control.controller = controller.kind;
    c.control.r = controller.r;
    c.control.zeta = controller.zeta;
    c.control.omega_n = match modal {
        Some(modal) if (controller.omega_n_scale - 1.0).abs() > 1e-12 => modal
            .omega2
            .iter()
            .map(|w2| w2.sqrt() * controller.omega_n_scale)
            .collect(),
        _ => Vec::new(),
    };
    c.set_v_max(controller.v_max);
    c
}

/// Quiet time after a settings change before lambda_max is searched again.
const LAMBDA_MAX_DEBOUNCE_S: f64 = 0.6;
/// Largest slice of wall-clock time a lagging simulation tries to catch up on.
const MAX_CATCH_UP_S: f64 = 0.25;
/// History points per snapshot at most (the rest are decimated).
const MAX_HISTORY_PER_SLICE: usize = 400;

pub struct WorkerCore {
    case: Case,
    info: Option<ModelInfo>,
    sim: Option<Simulation>,
    controller: ControllerSettings,
    playback: f64,
    paused: bool,
    /// tau the simulation should have reached.
    target_tau: f64,
    commands_handled: u64,
    /// Exponentially weighted sums of the energy outside the design basis and in all.
    design_energy: (f64, f64),
    history: Vec<HistoryPoint>,
    outbox: VecDeque<Message>,
    #[cfg(not(target_arch = "wasm32"))]
    recorder: Option<Box<dyn LiveRecording>>,
    /// Wall-clock seconds one tick may spend stepping.
    pub slice_budget_s: f64,
    /// When a debounced lambda_max search is due (wall-clock seconds).
    lambda_max_due: Option<f64>,
}

impl WorkerCore {
    pub fn new(case: Case, controller: ControllerSettings, playback: f64) -> WorkerCore {
        let mut core = WorkerCore {
            case,
            info: None,
            sim: None,
            controller,
            playback,
            paused: false,
            target_tau: 0.0,
            commands_handled: 0,
            design_energy: (0.0, 0.0),
            history: Vec::new(),
            outbox: VecDeque::new(),
            #[cfg(not(target_arch = "wasm32"))]
            recorder: None,
            slice_budget_s: 0.8 * SLICE_S,
            lambda_max_due: None,
        };
        core.rebuild();
        core
    }

    pub fn case(&self) -> &Case {
        &self.case
    }

    pub fn take_messages(&mut self) -> Vec<Message> {
        self.outbox.drain(..).collect()
    }

    fn rebuild(&mut self) {
        self.outbox.push_back(Message::Building(format!(
            "building the {} x {} model with {} modes",
            self.case.mesh.nx, self.case.mesh.ny, self.case.modes.count
        )));
        let start = web_time_now();
        match BuiltCase::build(&self.case) {
            Ok(built) => {
                let lambda_cr = flutter_boundary(&built.modal, self.case.thermal.t0)
                    .ok()
                    .flatten()
                    .map(|f| f.lambda_cr);
                let t0_cr = built.model.critical_temperature().ok().flatten();
                let lambda_cr_converged = built
                    .converged_lambda_cr()
                    .ok()
                    .and_then(|(l, basis)| l.map(|l| (l, basis)));
                let restabilised = lambda_cr
                    .and_then(|l| {
                        panel_flutter_core::flutter::restabilised_stretches(
                            &built.modal,
                            self.case.thermal.t0,
                            l,
                            *crate::LAMBDA_RANGE.end(),
                            0.01 * l,
                        )
                        .ok()
                    })
                    .unwrap_or_default();
                let info = ModelInfo {
                    built: Arc::new(built),
                    lambda_cr,
                    lambda_cr_converged,
                    t0_cr,
                    restabilised,
                    build_seconds: web_time_now() - start,
                };
                self.info = Some(info.clone());
                self.outbox.push_back(Message::ModelReady(info));
                self.restart();
                self.request_lambda_max();
            }
            Err(e) => self
                .outbox
                .push_back(Message::Error(format!("model not built: {e}"))),
        }
    }

    fn restart(&mut self) {
        let Some(info) = &self.info else { return };
        let mut run = self.case.run_spec();
        run.control.v_max = self.controller.v_max;
        match Simulation::with_design_model(
            info.built.modal.clone(),
            info.built.design.as_ref(),
            &SimulationOptions::from_run(&run),
        ) {
            Ok(sim) => {
                self.sim = Some(sim);
                self.target_tau = 0.0;
                self.design_energy = (0.0, 0.0);
                self.apply_controller();
            }
            Err(e) => self
                .outbox
                .push_back(Message::Error(format!("simulation not started: {e}"))),
        }
    }

    fn design_case(&self) -> Case {
        design_case(
            &self.case,
            &self.controller,
            self.info.as_ref().map(|i| i.built.design_modal()),
        )
    }

    fn apply_controller(&mut self) {
        let control = self.design_case().control_spec();
        let Some(sim) = self.sim.as_mut() else { return };
        let result = sim
            .set_v_max(self.controller.v_max)
            .and_then(|_| sim.set_controller(controller_for(&control)));
        match result {
            Ok(()) => {
                // The note's experiment: with control.switch_on_tau set, open loop until then.
                let due = self.case.control.switch_on_tau <= sim.tau();
                sim.switch_controller(self.controller.kind != ControllerKind::None && due);
            }
            Err(e) => {
                let _ = sim.set_controller(None);
                self.outbox
                    .push_back(Message::Error(format!("controller not designed: {e}")));
            }
        }
    }

    /// Asks for lambda_max of both controllers at the current settings (the live run starts a
    /// background job each) once the settings have been still for `LAMBDA_MAX_DEBOUNCE_S`, so
    /// dragging a slider does not start one search per frame.
    fn schedule_lambda_max(&mut self) {
        self.lambda_max_due = Some(web_time_now() + LAMBDA_MAX_DEBOUNCE_S);
    }

    fn request_lambda_max(&mut self) {
        self.lambda_max_due = None;
        self.outbox.push_back(Message::LambdaMaxPending);

        if self.info.is_some() {
            let base = self.design_case();
            for kind in [ControllerKind::Lqr, ControllerKind::Fl] {
                let mut case = base.clone();
                case.control.controller = kind;
                self.outbox.push_back(Message::LambdaMaxSearch {
                    controller: kind,
                    case: Box::new(case),
                });
            }
        }
    }

    fn handle(&mut self, command: Command) -> bool {
        self.commands_handled += 1;
        match command {
            Command::SetLambda(l) => {
                self.case.aero.lambda = l;
                if let Some(sim) = self.sim.as_mut() {
                    if let Err(e) = sim.set_lambda(l) {
                        self.outbox.push_back(Message::Error(e.to_string()));
                    }
                }
            }
            Command::SetT0(t) => {
                if t != self.case.thermal.t0 {
                    self.schedule_lambda_max();
                }
                self.case.thermal.t0 = t;
                if let Some(sim) = self.sim.as_mut() {
                    if let Err(e) = sim.set_t0(t) {
                        self.outbox.push_back(Message::Error(e.to_string()));
                    }
                }
            }
            Command::SetController(c) => {
                let redo_lambda_max = c.r != self.controller.r
                    || c.zeta != self.controller.zeta
                    || c.v_max != self.controller.v_max
                    || c.omega_n_scale != self.controller.omega_n_scale;
                self.controller = c;
                self.apply_controller();
                if redo_lambda_max {
                    self.schedule_lambda_max();
                }
            }
            Command::SetPlayback(p) => self.playback = p.clamp(1e-6, 10.0),
            Command::Pause(p) => self.paused = p,
            Command::Reset => self.restart(),
            Command::Kick(w) => {
                if let Some(sim) = self.sim.as_mut() {
                    sim.perturb(w);
                }
            }
            Command::Rebuild(case) => {
                self.case = *case;
                self.rebuild();
            }
            #[cfg(not(target_arch = "wasm32"))]
            Command::StartRecording(path, starter) => self.start_recording(&path, &starter),
            #[cfg(not(target_arch = "wasm32"))]
            Command::StopRecording => self.stop_recording(),
            Command::Quit => {
                #[cfg(not(target_arch = "wasm32"))]
                self.stop_recording();
                return false;
            }
        }
        true
    }

    #[cfg(not(target_arch = "wasm32"))]
    fn start_recording(&mut self, path: &std::path::Path, starter: &RecordingStarter) {
        self.stop_recording();
        let Some(info) = &self.info else { return };
        match (starter.0)(path, &info.built) {
            Ok(recorder) => {
                self.recorder = Some(recorder);
                self.outbox.push_back(Message::Recording {
                    path: Some(path.to_path_buf()),
                    finished: None,
                });
            }
            Err(e) => self.outbox.push_back(Message::Error(e)),
        }
    }

    #[cfg(not(target_arch = "wasm32"))]
    fn stop_recording(&mut self) {
        if let Some(state) = self.recorder.take() {
            let finished = state.finish();
            self.outbox.push_back(Message::Recording {
                path: None,
                finished: Some(finished),
            });
        }
    }

    /// Handles the commands, then steps for `wall_dt` seconds of playback (catching up at most
    /// `MAX_CATCH_UP_S` behind). Returns false once asked to quit.
    pub fn tick(&mut self, commands: impl IntoIterator<Item = Command>, wall_dt: f64) -> bool {
        for c in commands {
            if !self.handle(c) {
                return false;
            }
        }
        if self.lambda_max_due.is_some_and(|t| web_time_now() >= t) {
            self.request_lambda_max();
        }
        let Some(sim) = self.sim.as_mut() else {
            return true;
        };
        let omega0 = sim.modal().omega0;
        if !self.paused {
            self.target_tau += wall_dt.max(0.0) * self.playback * omega0;
            // Never let the target run away from a slow machine: drop what cannot be caught up.
            let max_behind = MAX_CATCH_UP_S * self.playback * omega0;
            if self.target_tau - sim.tau() > max_behind {
                self.target_tau = sim.tau() + max_behind;
            }
        } else {
            self.target_tau = sim.tau();
        }
        let steps_needed = ((self.target_tau - sim.tau()) / sim.dt()).max(0.0) as usize;
        let keep_every = steps_needed.div_ceil(MAX_HISTORY_PER_SLICE).max(1);
        let mut diverged = None;
        let mut k = 0usize;
        let budget_start = web_time_now();
        let switch_on = self.case.control.switch_on_tau;
        let wants_controller = self.controller.kind != ControllerKind::None;
        let has_design_basis = sim.has_design_basis();
        let energy_decay = (-sim.dt() / DESIGN_ENERGY_WINDOW_TAU).exp();
        while sim.tau() + 0.5 * sim.dt() < self.target_tau {
            if wants_controller && !sim.controller_on() && sim.tau() >= switch_on {
                sim.switch_controller(true);
            }
            // Give the slice back on time; what is left shows up as lag.
            if k % 64 == 63 && web_time_now() - budget_start > self.slice_budget_s {
                break;
            }
            if let Err(e) = sim.step() {
                diverged = Some(e);
                break;
            }
            k += 1;
            if has_design_basis {
                let (outside, total) = sim.energy_outside_design();
                let e = &mut self.design_energy;
                *e = (e.0 * energy_decay + outside, e.1 * energy_decay + total);
            }
            if k.is_multiple_of(keep_every) {
                let mut eta = [0.0; MAX_PLOTTED_MODES];
                for (d, s) in eta.iter_mut().zip(sim.eta()) {
                    *d = *s;
                }
                self.history.push(HistoryPoint {
                    tau: sim.tau(),
                    w_over_h: sim.w_over_h(),
                    w_dot_over_h: sim.w_dot_over_h(),
                    voltage_v: sim.voltage(),
                    eta,
                    estimate_w_over_h: sim.estimated_w_over_h().unwrap_or(f64::NAN),
                });
            }
            #[cfg(not(target_arch = "wasm32"))]
            if let Some(recorder) = self.recorder.as_mut() {
                let controller = if sim.controller_on() {
                    self.controller.kind.name()
                } else {
                    "none"
                };
                recorder.log_step(sim, controller, self.playback);
            }
        }
        if let Some(e) = diverged {
            self.paused = true;
            let text = match e {
                PanelError::Diverged { .. } => e.to_string(),
                other => format!("simulation stopped: {other}"),
            };
            self.outbox.push_back(Message::Diverged(text));
        }
        let lag_s = ((self.target_tau - sim.tau()) / (self.playback * omega0)).max(0.0);
        self.outbox.push_back(Message::Snapshot(Snapshot {
            history: std::mem::take(&mut self.history),
            tau: sim.tau(),
            time_s: sim.tau() / omega0,
            eta: sim.eta().to_vec(),
            voltage_v: sim.voltage(),
            voltages_v: sim.voltages().to_vec(),
            w_over_h: sim.w_over_h(),
            lambda: sim.lambda(),
            t0: sim.t0(),
            controller_on: sim.controller_on(),
            paused: self.paused,
            lag_s,
            commands_handled: self.commands_handled,
            steps: sim.steps(),
            plant_modes: sim.plant_modes(),
            design_modes: sim.design_modes(),
            out_of_design_energy_fraction: (has_design_basis && self.design_energy.1 > 0.0)
                .then(|| self.design_energy.0 / self.design_energy.1),
        }));
        true
    }
}

fn web_time_now() -> f64 {
    use std::sync::OnceLock;
    static START: OnceLock<web_time::Instant> = OnceLock::new();
    START
        .get_or_init(web_time::Instant::now)
        .elapsed()
        .as_secs_f64()
}

/// The worker on its own thread: commands in, messages out, the UI woken after each slice.
#[cfg(not(target_arch = "wasm32"))]
pub struct WorkerThread {
    commands: Sender<Command>,
    messages: Receiver<Message>,
    thread: Option<std::thread::JoinHandle<()>>,
}

/// Wall-clock length of one worker slice.
pub const SLICE_S: f64 = 1.0 / 120.0;

#[cfg(not(target_arch = "wasm32"))]
impl WorkerThread {
    pub fn spawn(
        case: Case,
        controller: ControllerSettings,
        playback: f64,
        wake: impl Fn() + Send + 'static,
    ) -> std::io::Result<WorkerThread> {
        let (cmd_tx, cmd_rx) = mpsc::channel::<Command>();
        let (msg_tx, msg_rx) = mpsc::channel::<Message>();
        let thread = std::thread::Builder::new()
            .name("simulation".into())
            .spawn(move || {
                let mut core = WorkerCore::new(case, controller, playback);
                let mut last = std::time::Instant::now();
                loop {
                    let commands: Vec<Command> = cmd_rx.try_iter().collect();
                    let now = std::time::Instant::now();
                    let dt = (now - last).as_secs_f64();
                    last = now;
                    let running = core.tick(commands, dt);
                    for m in core.take_messages() {
                        if msg_tx.send(m).is_err() {
                            return;
                        }
                    }
                    wake();
                    if !running {
                        return;
                    }
                    let spent = now.elapsed().as_secs_f64();
                    // Sleep the rest of the slice, or until a command arrives.
                    match cmd_rx.recv_timeout(std::time::Duration::from_secs_f64(
                        (SLICE_S - spent).max(0.0),
                    )) {
                        Ok(c) => {
                            if !core.tick([c], 0.0) {
                                for m in core.take_messages() {
                                    let _ = msg_tx.send(m);
                                }
                                return;
                            }
                        }
                        Err(mpsc::RecvTimeoutError::Timeout) => {}
                        Err(mpsc::RecvTimeoutError::Disconnected) => return,
                    }
                }
            })?;
        Ok(WorkerThread {
            commands: cmd_tx,
            messages: msg_rx,
            thread: Some(thread),
        })
    }

    pub fn send(&self, command: Command) {
        // A closed channel means the worker has stopped; the UI reports that from its messages.
        let _ = self.commands.send(command);
    }

    pub fn messages(&self) -> Vec<Message> {
        self.messages.try_iter().collect()
    }

    /// Asks the worker to stop (finishing any recording) and waits for it.
    pub fn shutdown(&mut self) {
        let _ = self.commands.send(Command::Quit);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(not(target_arch = "wasm32"))]
impl Drop for WorkerThread {
    fn drop(&mut self) {
        self.shutdown();
    }
}
