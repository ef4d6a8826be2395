//! Argument parsing and the commands. Library errors arrive typed and are reported here.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};

use panel_flutter_core::analysis::{analyze, closed_loop_basis_warning, AnalysisReport, BuiltCase};
use panel_flutter_core::case::Case;
use panel_flutter_core::case::{ControllerKind, ObserverKind};
use panel_flutter_core::experiment::{self, RunOptions};
use panel_flutter_core::flutter::root_loci;
use panel_flutter_core::run_control::RunControl;

mod analysis;
mod app;
mod experiments;
mod output;
mod render;
mod study;

use output::*;
use panel_flutter_core::atomic_file;

#[derive(Parser)]
#[command(
    name = "panel-flutter",
    version,
    about = "Nonlinear supersonic panel flutter of a piezolaminated plate and its active suppression"
)]
pub(super) struct Cli {
    /// Without a command, the interactive app opens on the default panel.
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Args, Clone)]
pub(super) struct CaseArgs {
    /// Built-in case: paper (default), paper-6ch (six actuator channels) or isotropic-square.
    #[arg(long, default_value = "paper")]
    preset: String,
    /// A case file (TOML); replaces the preset.
    #[arg(long)]
    case: Option<PathBuf>,
    /// Override one case key, e.g. --set aero.lambda=900 (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// A sensor the observer reads (repeatable; replaces the case's [[sensors]]):
    /// displacement:X_OVER_A,Y_OVER_B[:NOISE] (w/h) or strain:X0,X1,Y0,Y1[:NOISE] (metres, strain).
    #[arg(long = "sensor", value_name = "SPEC")]
    sensors: Vec<String>,
    /// Where the controller's state comes from: none (the exact state), kalman or ekf (from
    /// the sensors, at control.sample_rate_hz).
    #[arg(long)]
    observer: Option<String>,
    /// The basis the controller and its observer are designed on, apart from the plant's
    /// `modes`: SELECTION:COUNT (e.g. streamwise:6), SELECTION, COUNT, or plant (the
    /// default: the plant's own); the same as control.design_basis.
    #[arg(long = "design-basis", value_name = "SELECTION:COUNT")]
    design_basis: Option<String>,
}

impl CaseArgs {
    /// The case file or preset with `--set`, `--sensor` and `--observer` applied, not yet
    /// checked (more flags may follow).
    fn resolve_unchecked(&self) -> Result<Case> {
        let base = match &self.case {
            Some(path) => {
                let text = std::fs::read_to_string(path)
                    .with_context(|| format!("cannot read case file {}", path.display()))?;
                Case::from_toml(&text).with_context(|| format!("case file {}", path.display()))?
            }
            None => Case::preset(&self.preset)?,
        };
        let mut case = base.with_overrides_unchecked(&self.set)?;
        if !self.sensors.is_empty() {
            case.sensors = self
                .sensors
                .iter()
                .map(|spec| panel_flutter_core::case::Sensor::parse_spec(spec))
                .collect::<std::result::Result<_, _>>()?;
        }
        if let Some(o) = &self.observer {
            case.control.observer = parse_observer(o)?;
        }
        if let Some(spec) = &self.design_basis {
            case.control.design_basis = panel_flutter_core::case::DesignBasis::parse_spec(spec)?;
        }
        Ok(case)
    }

    /// Whether any flag names or changes the case (anything but the default preset).
    fn changes_the_case(&self) -> bool {
        self.preset != "paper"
            || self.case.is_some()
            || !self.set.is_empty()
            || !self.sensors.is_empty()
            || self.observer.is_some()
            || self.design_basis.is_some()
    }

    /// The resolved and checked case (flags applied).
    fn resolve(&self) -> Result<Case> {
        let case = self.resolve_unchecked()?;
        case.validate()?;
        Ok(case)
    }

    /// The resolved case with `--controller` (none, lqr or fl) applied when given.
    fn resolve_with_controller(&self, controller: Option<&str>) -> Result<Case> {
        self.resolve_with(controller, None)
    }

    /// The resolved case with `--controller` and `--sample-rate-hz` applied when given (the
    /// flags win over the case file and `--set`).
    fn resolve_with(&self, controller: Option<&str>, sample_rate_hz: Option<f64>) -> Result<Case> {
        let mut case = self.resolve_unchecked()?;
        if let Some(c) = controller {
            case.control.controller = parse_controller(c)?;
        }
        if let Some(rate) = sample_rate_hz {
            if !(rate.is_finite() && rate >= 0.0) {
                bail!("--sample-rate-hz = {rate}: expected a finite number >= 0 (0: continuous control)");
            }
            case.control.sample_rate_hz = rate;
        }
        case.validate()?;
        Ok(case)
    }
}

#[derive(Subcommand)]
enum Command {
    /// The interactive app (the default): live 3-D panel, plots and controls.
    App(app::AppArgs),
    /// Draw a view offscreen (no window) to a PNG: the panel after --time-tau (the default), or
    /// one of the explorer's views computed on the case.
    Render(render::RenderArgs),
    /// Print the resolved case as TOML (save it, edit it, load it with --case).
    Case(analysis::ShowCaseArgs),
    /// Linear analyses: frequencies, modal basis, thermal buckling, flutter boundary.
    Analyze(analysis::AnalyzeArgs),
    /// Frequencies, T0_cr and lambda_cr for meshes 12x6, 24x12, 48x24 and 4, 6, 8, 12 modes
    /// (streamwise and coalescence) and 4 to 32 (lowest); with --closed-loop, lambda_max
    /// against the basis size.
    Convergence(analysis::ConvergenceArgs),
    /// T0_cr and lambda_cr against the size of a leading-edge PZT patch (whole elements).
    PatchStudy(analysis::PatchStudyArgs),
    /// The linear modal model at the case's lambda and T0 (tau units) and its LQR design.
    Model(analysis::ModelArgs),
    /// Every interval of lambda in which the saturated controller suppresses the settled limit
    /// cycle, scanned from lambda_cr; lambda_max is the top of the interval that starts there.
    LambdaMax(experiments::LambdaMaxArgs),
    /// The note's experiment at one lambda for none / LQR / FL (and every channel count of the
    /// case), over switch-on phases spread across one limit-cycle period.
    Compare(experiments::CompareArgs),
    /// The three integrators at equal accuracy on the case's limit cycle: steps, force
    /// evaluations and wall time of the cheapest setting of each whose amplitude is within
    /// --target of a converged reference (adaptive, rtol 1e-10).
    Integrators(experiments::IntegratorsArgs),
    /// Time history of the nonlinear modal model, open or closed loop.
    Simulate(experiments::SimulateArgs),
    /// Limit-cycle amplitude and frequency against lambda (parallel over lambda).
    Bifurcation(experiments::BifurcationArgs),
    /// The motion after the transient against lambda: open loop (the one a controller is
    /// switched on in) or closed by --controller: at rest, settling, periodic, modulated or
    /// chaotic, with its largest Lyapunov exponent.
    Attractor(experiments::AttractorArgs),
    /// A study as shards for a batch engine (Slurm array, Kubernetes indexed job): `study run
    /// --shard K/N` computes one part, `study merge` puts the parts together.
    #[command(subcommand)]
    Study(study::StudyCommand),
}

pub(super) fn parse_controller(text: &str) -> Result<ControllerKind> {
    match text {
        "none" => Ok(ControllerKind::None),
        "lqr" => Ok(ControllerKind::Lqr),
        "fl" => Ok(ControllerKind::Fl),
        other => bail!("--controller = \"{other}\": expected none, lqr or fl"),
    }
}

pub(super) fn parse_observer(text: &str) -> Result<ObserverKind> {
    match text {
        "none" => Ok(ObserverKind::None),
        "kalman" => Ok(ObserverKind::Kalman),
        "ekf" => Ok(ObserverKind::Ekf),
        other => bail!("--observer = \"{other}\": expected none, kalman or ekf"),
    }
}

pub(super) fn progress_bar(len: u64, what: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::with_draw_target(
        Some(len),
        indicatif::ProgressDrawTarget::stderr(),
    );
    if let Ok(style) = indicatif::ProgressStyle::with_template(&format!(
        "{what} [{{bar:40}}] {{pos}}/{{len}} {{elapsed}}"
    )) {
        bar.set_style(style.progress_chars("=> "));
    }
    bar
}

/// A headless command piped into `head` (or any reader that stops early) ends the way Unix
/// tools do, killed by SIGPIPE, instead of panicking in `println!` on the closed pipe: Rust
/// ignores SIGPIPE by default.
fn quit_quietly_on_closed_pipe() {
    #[cfg(unix)]
    // SAFETY: restores the default disposition of one signal before any thread is started; no
    // handler of this program is replaced.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

pub fn run() -> Result<()> {
    let cli = Cli::parse();
    let command = cli.command.unwrap_or(Command::App(app::AppArgs {
        case: CaseArgs {
            preset: "paper".into(),
            case: None,
            set: Vec::new(),
            sensors: Vec::new(),
            observer: None,
            design_basis: None,
        },
        fresh: false,
        playback: None,
        plot_window_tau: None,
        bench_frames: None,
        json: false,
        bench_during: None,
        presentation: false,
        plain_lines: false,
        lesson: None,
        lessons: None,
    }));
    if !matches!(command, Command::App(_)) {
        quit_quietly_on_closed_pipe();
    }
    match command {
        Command::App(args) => app::run_app(args),
        Command::Render(args) => render::run_render(args),
        Command::Case(args) => analysis::run_case(args),
        Command::Analyze(args) => analysis::run_analyze(args),
        Command::Convergence(args) => analysis::run_convergence(args),
        Command::PatchStudy(args) => analysis::run_patch_study(args),
        Command::Model(args) => analysis::run_model(args),
        Command::LambdaMax(args) => experiments::run_lambda_max(args),
        Command::Compare(args) => experiments::run_compare(args),
        Command::Integrators(args) => experiments::run_integrators(args),
        Command::Simulate(args) => experiments::run_simulate(args),
        Command::Bifurcation(args) => experiments::run_bifurcation(args),
        Command::Attractor(args) => experiments::run_attractor(args),
        Command::Study(command) => study::run_study_command(command),
    }
}
