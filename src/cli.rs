//! Argument parsing and the commands. Library errors arrive typed and are reported here.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};

use panel_flutter::analysis::{analyze, AnalysisReport, BuiltCase};
use panel_flutter::case::Case;
use panel_flutter::case::{ControllerKind, ObserverKind};
use panel_flutter::experiment::{self, RunOptions};
use panel_flutter::flutter::root_loci;

#[derive(Parser)]
#[command(
    name = "panel-flutter",
    version,
    about = "Nonlinear supersonic panel flutter of a piezolaminated plate and its active suppression"
)]
struct Cli {
    /// Without a command, the interactive app opens on the default panel.
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Args, Clone)]
struct CaseArgs {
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
                .map(|spec| panel_flutter::case::Sensor::parse_spec(spec))
                .collect::<std::result::Result<_, _>>()?;
        }
        if let Some(o) = &self.observer {
            case.control.observer = parse_observer(o)?;
        }
        Ok(case)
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
    App {
        #[command(flatten)]
        case: CaseArgs,
        /// Start from the given case instead of the settings saved by the last session.
        #[arg(long)]
        fresh: bool,
        /// Playback speed: simulated seconds per wall-clock second (slow motion below 1).
        #[arg(long)]
        playback: Option<f64>,
        /// Length of the plotted history, tau.
        #[arg(long)]
        plot_window_tau: Option<f64>,
        /// Run N frames with the simulation live, print the median and 95th-percentile frame
        /// time and the UI CPU time, and exit.
        #[arg(long, value_name = "N")]
        bench_frames: Option<usize>,
        /// With --bench-frames: print JSON.
        #[arg(long)]
        json: bool,
        /// Start in presentation mode (the 3-D view large with one plot; F11 or Esc leaves).
        #[arg(long)]
        presentation: bool,
        /// Without a GPU: draw lines and shapes without egui's anti-aliasing (faster, jagged).
        #[arg(long)]
        plain_lines: bool,
    },
    /// Draw a view offscreen (no window) to a PNG: the panel after --time-tau (the default), or
    /// one of the explorer's views computed on the case.
    Render {
        #[command(flatten)]
        case: CaseArgs,
        #[arg(long)]
        out: PathBuf,
        /// panel, bifurcation, loci, vmax, map, modes or placement.
        #[arg(long, value_enum, default_value_t = RenderView::Panel)]
        view: RenderView,
        /// The view's numbers as CSV (explorer views).
        #[arg(long)]
        csv: Option<PathBuf>,
        /// lambda grid of bifurcation and loci, START:STOP:STEP (default 0:1500:25 and 0:1200:5).
        #[arg(long, value_name = "START:STOP:STEP")]
        lambda: Option<String>,
        /// Simulated time per lambda of the bifurcation view, tau.
        #[arg(long, default_value_t = 150.0)]
        duration_tau: f64,
        /// Leave the suppressible intervals out of the bifurcation view (faster).
        #[arg(long)]
        no_intervals: bool,
        /// Voltage limits of vmax and map, comma-separated (V).
        #[arg(long, value_name = "V,V,...")]
        v_max: Option<String>,
        /// T0 / T0_cr rows of map, comma-separated.
        #[arg(long, value_name = "R,R,...")]
        t0_ratio: Option<String>,
        /// Loops of the loci view: any of open, lqr, fl, comma-separated.
        #[arg(long, default_value = "open,lqr")]
        loops: String,
        /// The loci in the complex plane instead of damping and frequency against lambda.
        #[arg(long)]
        complex_plane: bool,
        #[arg(long, default_value_t = 1280)]
        width: u32,
        #[arg(long, default_value_t = 720)]
        height: u32,
        /// Simulated time before the picture, tau.
        #[arg(long, default_value_t = 0.0)]
        time_tau: f64,
        /// Controller during the run: none, lqr or fl. Explorer views: bifurcation and vmax show
        /// this one only, map and placement use it (default lqr).
        #[arg(long)]
        controller: Option<String>,
        /// Deflection exaggeration of the view.
        #[arg(long, default_value_t = 30.0)]
        exaggeration: f32,
        /// |w/h| at full colour of the diverging map.
        #[arg(long, default_value_t = 1.5)]
        colour_range: f32,
        /// Contour lines of w/h every this much (0: none).
        #[arg(long, default_value_t = 0.0)]
        contours: f32,
        /// Samples per pixel: 4 (anti-aliased, the default) or 1.
        #[arg(long, default_value_t = 4)]
        msaa: u32,
        /// Leave out the finite-element mesh lines.
        #[arg(long)]
        no_mesh: bool,
    },
    /// Print the resolved case as TOML (save it, edit it, load it with --case).
    Case {
        #[command(flatten)]
        case: CaseArgs,
    },
    /// Linear analyses: frequencies, modal basis, thermal buckling, flutter boundary.
    Analyze {
        #[command(flatten)]
        case: CaseArgs,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
        /// Root loci against lambda, START:STOP:STEP (needs --csv).
        #[arg(long, value_name = "START:STOP:STEP")]
        sweep_lambda: Option<String>,
        /// Where the sweep's CSV goes.
        #[arg(long)]
        csv: Option<PathBuf>,
    },
    /// Frequencies, T0_cr and lambda_cr for meshes 12x6, 24x12, 48x24 and 4, 6, 8, 12 modes
    /// (streamwise and coalescence) and 4 to 32 (lowest).
    Convergence {
        #[command(flatten)]
        case: CaseArgs,
        #[arg(long)]
        json: bool,
    },
    /// T0_cr and lambda_cr against the size of a leading-edge PZT patch (whole elements).
    PatchStudy {
        #[command(flatten)]
        case: CaseArgs,
        /// Largest number of element columns from the leading edge.
        #[arg(long, default_value_t = 4)]
        max_columns: usize,
        #[arg(long)]
        json: bool,
    },
    /// The linear modal model at the case's lambda and T0 (tau units) and its LQR design.
    Model {
        #[command(flatten)]
        case: CaseArgs,
        /// Print JSON (the only format).
        #[arg(long)]
        json: bool,
    },
    /// Every interval of lambda in which the saturated controller suppresses the settled limit
    /// cycle, scanned from lambda_cr; lambda_max is the top of the interval that starts there.
    LambdaMax {
        #[command(flatten)]
        case: CaseArgs,
        /// lqr or fl (default: the case's control.controller, else lqr).
        #[arg(long)]
        controller: Option<String>,
        /// Upper end of the scan.
        #[arg(long, default_value_t = panel_flutter::experiment::LMAX_SCAN_TO)]
        lambda_to: f64,
        /// Grid step of the scan in lambda (default: 1 % of lambda_cr).
        #[arg(long)]
        resolution: Option<f64>,
        /// Bisect each boundary until its bracket is narrower than this fraction of it.
        #[arg(long, default_value_t = panel_flutter::experiment::LMAX_TOLERANCE)]
        tolerance: f64,
        /// Switch-on phases per lambda (spread over one limit-cycle period); a lambda counts as
        /// suppressed when every phase is.
        #[arg(long, default_value_t = 1)]
        phases: usize,
        /// Digital controller: sample-and-hold at this rate (Hz); 0 = continuous.
        #[arg(long)]
        sample_rate_hz: Option<f64>,
        #[arg(long)]
        json: bool,
    },
    /// The note's experiment at one lambda for none / LQR / FL (and every channel count of the
    /// case), over switch-on phases spread across one limit-cycle period.
    Compare {
        #[command(flatten)]
        case: CaseArgs,
        /// lambda of the experiment (default: the case's aero.lambda).
        #[arg(long)]
        lambda: Option<f64>,
        /// Switch-on phases spread over one limit-cycle period.
        #[arg(long, default_value_t = panel_flutter::experiment::DEFAULT_PHASES)]
        phases: usize,
        /// Digital controller: sample-and-hold at this rate (Hz); 0 = continuous.
        #[arg(long)]
        sample_rate_hz: Option<f64>,
        #[arg(long)]
        json: bool,
    },
    /// The three integrators at equal accuracy on the case's limit cycle: steps, force
    /// evaluations and wall time of the cheapest setting of each whose amplitude is within
    /// --target of a converged reference (adaptive, rtol 1e-10).
    Integrators {
        #[command(flatten)]
        case: CaseArgs,
        /// Length of each run in tau.
        #[arg(long, default_value_t = 2000.0)]
        duration_tau: f64,
        /// Largest |limit-cycle amplitude error| (w/h) that counts as accurate.
        #[arg(long, default_value_t = 1e-4)]
        target: f64,
        #[arg(long)]
        json: bool,
    },
    /// Time history of the nonlinear modal model, open or closed loop.
    Simulate {
        #[command(flatten)]
        case: CaseArgs,
        /// Length of the run in tau = omega0 t.
        #[arg(long, default_value_t = 100.0)]
        duration_tau: f64,
        /// Controller: none, lqr or fl (default: the case's control.controller). It acts from
        /// tau = 0 unless --switch-on-tau (or control.switch_on_tau) says later.
        #[arg(long)]
        controller: Option<String>,
        /// Run open loop until this tau, then switch the controller on (the note's experiment).
        #[arg(long)]
        switch_on_tau: Option<f64>,
        /// Digital controller: sample-and-hold at this rate (Hz); 0 = continuous.
        #[arg(long)]
        sample_rate_hz: Option<f64>,
        /// Time history to CSV: tau, t_s, w_over_h, voltage_v, eta_1..eta_N.
        #[arg(long)]
        csv: Option<PathBuf>,
        /// Keep every k-th step in the CSV.
        #[arg(long, default_value_t = 1)]
        csv_every: usize,
        /// Print the summary as JSON.
        #[arg(long)]
        json: bool,
        /// Rerun recording (.rrd) of the run: time series and the panel surface.
        #[arg(long)]
        rrd: Option<PathBuf>,
    },
    /// Limit-cycle amplitude and frequency against lambda (parallel over lambda).
    Bifurcation {
        #[command(flatten)]
        case: CaseArgs,
        /// START:STOP:STEP
        #[arg(long, default_value = "0:1200:20")]
        lambda: String,
        /// Length of each run in tau.
        #[arg(long, default_value_t = 150.0)]
        duration_tau: f64,
        #[arg(long)]
        csv: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
}

/// What `render` draws.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum RenderView {
    Panel,
    Bifurcation,
    Loci,
    Vmax,
    Map,
    Modes,
    Placement,
}

/// The explorer-view flags of `render`.
struct ViewOptions {
    lambda: Option<String>,
    duration_tau: f64,
    intervals: bool,
    v_max: Option<String>,
    t0_ratio: Option<String>,
    loops: String,
    complex_plane: bool,
    controller: Option<String>,
}

fn parse_list(flag: &str, text: &str) -> Result<Vec<f64>> {
    text.split(',')
        .map(|t| {
            t.trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .with_context(|| {
                    format!("{flag} = {text:?}: expected comma-separated numbers, like 50,150,250")
                })
        })
        .collect()
}

fn parse_grid(flag: &str, text: &str) -> Result<(f64, f64, f64)> {
    let parts: Vec<f64> = text
        .split(':')
        .map(|t| t.trim().parse::<f64>())
        .collect::<std::result::Result<_, _>>()
        .ok()
        .filter(|p: &Vec<f64>| p.len() == 3)
        .with_context(|| format!("{flag} = {text:?}: expected START:STOP:STEP, like 0:1200:20"))?;
    Ok((parts[0], parts[1], parts[2]))
}

/// `render --view` for the explorer's views: runs the study with a progress bar, draws it as the
/// app does, writes the PNG (and the CSV) whole or not at all.
fn render_explorer_view(
    args: &CaseArgs,
    view: RenderView,
    options: &ViewOptions,
    out: &Path,
    csv: Option<&Path>,
    (width, height): (u32, u32),
) -> Result<()> {
    use panel_flutter::app::explorer::{offscreen, views::LociOptions};
    use panel_flutter::explorer::{self as ex, Study};
    let case = args.resolve()?;
    // The controller named by --controller, else the case's (--set, --case), else each view's
    // default.
    let controller = match options
        .controller
        .as_deref()
        .map(parse_controller)
        .transpose()?
    {
        Some(k) => Some(k),
        None => {
            (case.control.controller != ControllerKind::None).then_some(case.control.controller)
        }
    };
    let grid = |default: (f64, f64, f64)| -> Result<(f64, f64, f64)> {
        options
            .lambda
            .as_deref()
            .map_or(Ok(default), |t| parse_grid("--lambda", t))
    };
    let v_max = options
        .v_max
        .as_deref()
        .map(|t| parse_list("--v-max", t))
        .transpose()?;
    if view == RenderView::Modes {
        let built = BuiltCase::build(&case)?;
        let image = offscreen::render_modes(&built, &Default::default(), width, height)?;
        panel_flutter::app::save_png_atomically(&image, out).map_err(anyhow::Error::msg)?;
        if let Some(path) = csv {
            write_atomically(path, offscreen::modes_csv(&built).as_bytes())?;
        }
        eprintln!("wrote {} ({width} x {height})", out.display());
        return Ok(());
    }
    let study = match view {
        RenderView::Bifurcation => {
            let (from, to, step) = grid((0.0, 1500.0, 25.0))?;
            Study::Bifurcation(ex::BifurcationSpec {
                lambda_from: from,
                lambda_to: to,
                lambda_step: step,
                duration_tau: options.duration_tau,
                intervals: options.intervals,
                controllers: match controller {
                    Some(k) => vec![k],
                    None => ex::BifurcationSpec::default().controllers,
                },
            })
        }
        RenderView::Loci => {
            let (from, to, step) = grid((0.0, 1200.0, 5.0))?;
            Study::Loci(ex::LociSpec {
                lambda_from: from,
                lambda_to: to,
                lambda_step: step,
            })
        }
        RenderView::Vmax => Study::Vmax(ex::VmaxSpec {
            v_max: v_max.unwrap_or_else(|| ex::VmaxSpec::default().v_max),
            controllers: match controller {
                Some(ControllerKind::None) => bail!("--controller none: vmax needs lqr or fl"),
                Some(k) => vec![k],
                None => ex::VmaxSpec::default().controllers,
            },
        }),
        RenderView::Map => Study::Map(ex::MapSpec {
            controller: controller.unwrap_or(ControllerKind::Lqr),
            v_max: v_max.unwrap_or_else(|| ex::MapSpec::default().v_max),
            t0_ratio: options
                .t0_ratio
                .as_deref()
                .map(|t| parse_list("--t0-ratio", t))
                .transpose()?
                .unwrap_or_else(|| ex::MapSpec::default().t0_ratio),
        }),
        RenderView::Placement => Study::Placement(ex::PlacementSpec {
            patch: 0,
            controller: controller.unwrap_or(ControllerKind::Lqr),
        }),
        RenderView::Panel | RenderView::Modes => unreachable!("handled above"),
    };
    let mut loci = LociOptions {
        loops: [false; 3],
        complex_plane: options.complex_plane,
    };
    for name in options.loops.split(',') {
        match name.trim() {
            "open" => loci.loops[0] = true,
            "lqr" => loci.loops[1] = true,
            "fl" => loci.loops[2] = true,
            other => {
                bail!("--loops: {other:?} is not a loop; expected open, lqr or fl, comma-separated")
            }
        }
    }
    let bar = progress_bar(0, "study");
    let report = |p: ex::StudyProgress| {
        bar.set_length(p.total as u64);
        bar.set_position(p.done as u64);
    };
    let control = ex::StudyControl {
        cancel: Arc::new(std::sync::atomic::AtomicBool::new(false)),
        report: &report,
    };
    let result = ex::run_study(&case, &study, &control)?;
    bar.finish_and_clear();
    let image = if view == RenderView::Placement {
        offscreen::render_placement(&case, &result, width, height)?
    } else {
        offscreen::render_result(&result, &loci, Some(case.aero.lambda), width, height)?
    };
    panel_flutter::app::save_png_atomically(&image, out).map_err(anyhow::Error::msg)?;
    if let Some(path) = csv {
        write_atomically(path, result.to_csv().as_bytes())?;
    }
    eprintln!("wrote {} ({width} x {height})", out.display());
    Ok(())
}

fn parse_controller(text: &str) -> Result<ControllerKind> {
    match text {
        "none" => Ok(ControllerKind::None),
        "lqr" => Ok(ControllerKind::Lqr),
        "fl" => Ok(ControllerKind::Fl),
        other => bail!("--controller = \"{other}\": expected none, lqr or fl"),
    }
}

fn parse_observer(text: &str) -> Result<ObserverKind> {
    match text {
        "none" => Ok(ObserverKind::None),
        "kalman" => Ok(ObserverKind::Kalman),
        "ekf" => Ok(ObserverKind::Ekf),
        other => bail!("--observer = \"{other}\": expected none, kalman or ekf"),
    }
}

fn progress_bar(len: u64, what: &str) -> indicatif::ProgressBar {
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

pub fn run() -> Result<()> {
    let cli = Cli::parse();
    let command = cli.command.unwrap_or(Command::App {
        case: CaseArgs {
            preset: "paper".into(),
            case: None,
            set: Vec::new(),
            sensors: Vec::new(),
            observer: None,
        },
        fresh: false,
        playback: None,
        plot_window_tau: None,
        bench_frames: None,
        json: false,
        presentation: false,
        plain_lines: false,
    });
    match command {
        Command::App {
            case,
            fresh,
            playback,
            plot_window_tau,
            bench_frames,
            json,
            presentation,
            plain_lines,
        } => {
            if json && bench_frames.is_none() {
                bail!("--json applies to --bench-frames only");
            }
            if bench_frames == Some(0) {
                bail!("--bench-frames = 0: expected an integer >= 1");
            }
            // A benchmark runs the given case, not the last session's settings.
            let explicit = fresh
                || bench_frames.is_some()
                || case.case.is_some()
                || !case.set.is_empty()
                || case.preset != "paper";
            let case = case.resolve()?;
            if let Some(p) = playback {
                if !(p.is_finite() && p > 0.0 && p <= 10.0) {
                    bail!("--playback = {p}: expected a number in (0, 10]");
                }
            }
            if let Some(w) = plot_window_tau {
                if !(w.is_finite() && w > 0.0) {
                    bail!("--plot-window-tau = {w}: expected a number > 0");
                }
            }
            let Some(frames) = bench_frames else {
                return run_app(
                    explicit.then_some(case),
                    playback,
                    plot_window_tau,
                    None,
                    AppStart {
                        presentation,
                        plain_lines,
                    },
                );
            };
            let result = Arc::new(Mutex::new(None));
            run_app(
                Some(case),
                playback,
                Some(plot_window_tau.unwrap_or(BENCH_PLOT_WINDOW_TAU)),
                Some((frames, result.clone())),
                AppStart {
                    presentation,
                    plain_lines,
                },
            )?;
            let measured = result
                .lock()
                .map_err(|_| anyhow::anyhow!("the frame benchmark's result was poisoned"))?
                .clone();
            let Some(r) = measured else {
                bail!("the app closed before {frames} frames were measured");
            };
            if json {
                println!("{}", serde_json::to_string_pretty(&r)?);
            } else {
                println!(
                    "{} frames at {} x {} on {}: median {:.1} ms, 95th percentile {:.1} ms, UI CPU median {:.2} ms",
                    r.frames, r.width, r.height, r.adapter, r.median_frame_ms, r.p95_frame_ms, r.median_ui_cpu_ms
                );
            }
            Ok(())
        }
        Command::Render {
            case,
            out,
            view: render_view,
            csv,
            lambda,
            duration_tau,
            no_intervals,
            v_max,
            t0_ratio,
            loops,
            complex_plane,
            width,
            height,
            time_tau,
            controller,
            exaggeration,
            colour_range,
            contours,
            msaa,
            no_mesh,
        } => {
            if render_view != RenderView::Panel {
                let options = ViewOptions {
                    lambda,
                    duration_tau,
                    intervals: !no_intervals,
                    v_max,
                    t0_ratio,
                    loops,
                    complex_plane,
                    controller,
                };
                return render_explorer_view(
                    &case,
                    render_view,
                    &options,
                    &out,
                    csv.as_deref(),
                    (width, height),
                );
            }
            if csv.is_some() {
                bail!("--csv: only the explorer views (--view bifurcation, loci, vmax, map, modes, placement) write a CSV");
            }
            let case = case.resolve_with_controller(controller.as_deref())?;
            if !(time_tau.is_finite() && time_tau >= 0.0) {
                bail!("--time-tau = {time_tau}: expected a finite number >= 0");
            }
            if !(exaggeration.is_finite() && exaggeration > 0.0) {
                bail!("--exaggeration = {exaggeration}: expected a number > 0");
            }
            if !(colour_range.is_finite() && colour_range > 0.0) {
                bail!("--colour-range = {colour_range}: expected a number > 0");
            }
            if !(contours.is_finite() && contours >= 0.0) {
                bail!("--contours = {contours}: expected a number >= 0 (0: no contours)");
            }
            if msaa != 1 && msaa != 4 {
                bail!("--msaa = {msaa}: expected 1 or 4");
            }
            let view = panel_flutter::render::scene::ViewSettings {
                exaggeration,
                colour_range,
                show_mesh: !no_mesh,
                contours: contours > 0.0,
                contour_spacing: contours,
                multisampling: msaa == 4,
                ..Default::default()
            };
            let built = BuiltCase::build(&case)?;
            let mut sim = experiment::simulation_for(&built, &case)?;
            if case.control.controller != ControllerKind::None {
                sim.switch_controller(true);
            }
            sim.advance_to(time_tau)?;
            let image = panel_flutter::render::offscreen_panel_image(
                &built,
                sim.eta(),
                sim.voltage() / case.v_max(),
                &view,
                width,
                height,
            )?;
            panel_flutter::app::save_png_atomically(&image, &out).map_err(anyhow::Error::msg)?;
            eprintln!(
                "wrote {} ({width} x {height}) at tau = {:.3}, w/h = {:.4}",
                out.display(),
                sim.tau(),
                sim.w_over_h()
            );
            Ok(())
        }
        Command::Case { case } => {
            let case = case.resolve()?;
            print!("{}", case.to_toml()?);
            Ok(())
        }
        Command::Analyze {
            case,
            json,
            sweep_lambda,
            csv,
        } => {
            let case = case.resolve()?;
            let built = BuiltCase::build(&case)?;
            if let Some(range) = sweep_lambda {
                let lambdas = parse_range("--sweep-lambda", &range)?;
                let Some(path) = csv else {
                    bail!("--sweep-lambda needs --csv FILE")
                };
                let loci = root_loci(&built.modal, case.thermal.t0, &lambdas)?;
                let mut text = String::from(
                    "lambda,branch,re_over_omega0,im_over_omega0,frequency_hz,damping_ratio\n",
                );
                for p in &loci {
                    let mag = (p.re * p.re + p.im * p.im).sqrt();
                    let zeta = if mag > 0.0 { -p.re / mag } else { 0.0 };
                    let f = p.im.abs() * built.model.omega0 / (2.0 * std::f64::consts::PI);
                    text.push_str(&format!(
                        "{},{},{:.9e},{:.9e},{:.9e},{:.9e}\n",
                        p.lambda, p.branch, p.re, p.im, f, zeta
                    ));
                }
                write_atomically(&path, text.as_bytes())?;
                eprintln!(
                    "wrote {} roots at {} values of lambda to {}",
                    loci.len(),
                    lambdas.len(),
                    path.display()
                );
            } else if csv.is_some() {
                bail!("--csv needs --sweep-lambda START:STOP:STEP");
            }
            let report = analyze(&built)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                print_report(&report);
            }
            Ok(())
        }
        Command::Simulate {
            case,
            duration_tau,
            controller,
            switch_on_tau,
            sample_rate_hz,
            csv,
            csv_every,
            json,
            rrd,
        } => {
            let case = case.resolve_with(controller.as_deref(), sample_rate_hz)?;
            note_model_assumptions(&case);
            let switch_on_tau = switch_on_tau
                .or((case.control.switch_on_tau > 0.0).then_some(case.control.switch_on_tau));
            if switch_on_tau.is_some() && case.control.controller == ControllerKind::None {
                bail!("--switch-on-tau needs a controller (--controller lqr or fl)");
            }
            let built = BuiltCase::build(&case)?;
            let mut sim = experiment::simulation_for(&built, &case)?;
            warn_if_slow(&sim, duration_tau);
            let omega0 = built.model.omega0;
            let expected_rows = (duration_tau / sim.dt() / csv_every.max(1) as f64) as usize + 1;
            // Both exports are written while the run goes, so memory does not grow with it.
            let mut csv_file = match &csv {
                Some(path) => {
                    let mut f = PartialFile::create(path)?;
                    f.write_all(csv_header(&built).as_bytes())?;
                    Some(f)
                }
                None => None,
            };
            let mut recorder = match &rrd {
                Some(path) => Some(panel_flutter::record::RunRecorder::create(
                    &built,
                    path,
                    case.control.controller,
                    switch_on_tau,
                    expected_rows,
                )?),
                None => None,
            };
            let bar = progress_bar(100, "simulate");
            let options = RunOptions {
                record_every: if csv.is_some() || rrd.is_some() {
                    csv_every.max(1)
                } else {
                    usize::MAX
                },
                switch_on_tau,
                ..RunOptions::new(duration_tau)
            };
            let mut rows_written = 0usize;
            let mut summary = experiment::run_with(
                &mut sim,
                &options,
                |f| bar.set_position((f * 100.0) as u64),
                &mut |r| {
                    if let (Some(f), Some(path)) = (csv_file.as_mut(), csv.as_ref()) {
                        f.write_all(csv_line(r, omega0).as_bytes())
                            .map_err(|source| panel_flutter::PanelError::Io {
                                path: path.display().to_string(),
                                source,
                            })?;
                    }
                    if let Some(rec) = recorder.as_mut() {
                        rec.log_row(r);
                    }
                    rows_written += 1;
                    Ok(())
                },
            )?;
            bar.finish_and_clear();
            if let Some(rec) = recorder {
                let written = rec.finish()?;
                eprintln!(
                    "wrote the Rerun recording {} (Rerun {})",
                    written.display(),
                    panel_flutter::record::RERUN_VERSION
                );
            }
            if let (Some(f), Some(path)) = (csv_file, csv.as_ref()) {
                f.finish()?;
                eprintln!("wrote {rows_written} rows to {}", path.display());
            }
            summary.controller = format!("{:?}", case.control.controller).to_lowercase();
            for w in &summary.warnings {
                eprintln!("warning: {w}");
            }
            if json {
                let mut value = serde_json::to_value(&summary)?;
                if let (Some(map), Some(kib)) = (value.as_object_mut(), peak_rss_kib()) {
                    map.insert("process_peak_rss_kib".into(), kib.into());
                }
                println!("{}", serde_json::to_string_pretty(&value)?);
            } else {
                print_summary(&summary);
            }
            Ok(())
        }
        Command::Convergence { case, json } => {
            use panel_flutter::case::ModeSelection;
            let case = case.resolve()?;
            let meshes = [[12, 6], [24, 12], [48, 24]];
            let bar = progress_bar(meshes.len() as u64, "convergence");
            let mut rows = Vec::new();
            for mesh in meshes {
                let bases: Vec<(ModeSelection, usize)> = [4, 6, 8, 12]
                    .iter()
                    .map(|&n| (ModeSelection::Streamwise, n))
                    .chain(
                        [4, 6, 8, 12]
                            .iter()
                            .map(|&n| (ModeSelection::Coalescence, n)),
                    )
                    .chain(
                        [4, 6, 8, 12, 24, 32]
                            .iter()
                            .map(|&n| (ModeSelection::Lowest, n)),
                    )
                    .collect();
                rows.extend(panel_flutter::analysis::convergence_study(
                    &case,
                    &[mesh],
                    &bases,
                )?);
                bar.inc(1);
            }
            bar.finish_and_clear();
            if json {
                println!("{}", serde_json::to_string_pretty(&rows)?);
            } else {
                println!("| mesh | modes | selection | f1, f2, f3 (Hz) | T0_cr (C) | lambda_cr | omega_f/omega0 |");
                println!("|---|---|---|---|---|---|---|");
                for r in &rows {
                    let f: Vec<String> = r
                        .first_frequencies_hz
                        .iter()
                        .map(|f| format!("{f:.2}"))
                        .collect();
                    println!(
                        "| {}x{} | {} | {} | {} | {} | {} | {} |",
                        r.mesh[0],
                        r.mesh[1],
                        r.modes,
                        r.selection,
                        f.join(", "),
                        opt(r.delta_t_cr_c, 3),
                        opt(r.lambda_cr, 2),
                        opt(r.flutter_omega_over_omega0, 2)
                    );
                }
            }
            Ok(())
        }
        Command::PatchStudy {
            case,
            max_columns,
            json,
        } => {
            let case = case.resolve()?;
            let bare = panel_flutter::model::PanelModel::build(&Case {
                pzt: panel_flutter::case::Pzt {
                    enabled: false,
                    ..case.pzt.clone()
                },
                ..case.clone()
            })?
            .critical_temperature()?;
            let rows = panel_flutter::analysis::patch_study(&case, max_columns)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&rows)?);
            } else {
                println!(
                    "bare laminate: T0_cr = {} C   (the note, with its patch: 18.37 C)",
                    opt(bare, 3)
                );
                println!(
                    "{:>8} {:>6} {:>10} {:>16} {:>10} {:>10}",
                    "columns", "rows", "x1 (m)", "y0..y1 (m)", "T0_cr (C)", "lambda_cr"
                );
                for r in &rows {
                    println!(
                        "{:>8} {:>6} {:>10.4} {:>16} {:>10} {:>10}",
                        r.columns,
                        r.rows,
                        r.x1_m,
                        format!("{:.3}..{:.3}", r.y0_m, r.y1_m),
                        opt(r.delta_t_cr_c, 3),
                        opt(r.lambda_cr, 1)
                    );
                }
            }
            Ok(())
        }
        Command::Model { case, json: _ } => {
            let case = case.resolve()?;
            let built = BuiltCase::build(&case)?;
            // The stability scan of the linearised FL loop covers lambda-max's default range.
            let lambda_cr =
                panel_flutter::flutter::flutter_boundary(&built.modal, case.thermal.t0)?
                    .map(|f| f.lambda_cr);
            let from = lambda_cr.unwrap_or(0.0);
            let stable_scan = panel_flutter::scan::ScanRange {
                from,
                to: panel_flutter::experiment::LMAX_SCAN_TO.max(from),
                resolution: panel_flutter::experiment::LMAX_RESOLUTION_OF_LAMBDA_CR
                    * lambda_cr.unwrap_or(panel_flutter::experiment::LMAX_SCAN_TO),
                tolerance: panel_flutter::experiment::LMAX_TOLERANCE,
            };
            let report = panel_flutter::control::ModelReport::new(
                &built.modal,
                case.aero.lambda,
                case.thermal.t0,
                case.control.r,
                case.control.zeta,
                &case.control.omega_n,
                stable_scan,
            )?;
            let mut value = serde_json::to_value(&report)?;
            if !case.sensors.is_empty() {
                // The filter runs at the case's rate; a continuous case is reported at 10 kHz.
                let rate = if case.control.sample_rate_hz > 0.0 {
                    case.control.sample_rate_hz
                } else {
                    panel_flutter::observer::REPORT_SAMPLE_RATE_HZ
                };
                let lqr_gain = nalgebra::DMatrix::from_fn(
                    report.lqr.gain.len(),
                    report.lqr.gain.first().map_or(0, Vec::len),
                    |i, j| report.lqr.gain[i][j],
                );
                let observer = panel_flutter::observer::ObserverReport::new(
                    &built.modal,
                    case.aero.lambda,
                    case.thermal.t0,
                    case.control.process_noise,
                    rate,
                    &lqr_gain,
                )?;
                if let Some(map) = value.as_object_mut() {
                    map.insert("observer".into(), serde_json::to_value(&observer)?);
                }
            }
            println!("{}", serde_json::to_string_pretty(&value)?);
            Ok(())
        }
        Command::LambdaMax {
            case,
            controller,
            lambda_to,
            resolution,
            tolerance,
            phases,
            sample_rate_hz,
            json,
        } => {
            let mut case = case.resolve_with(controller.as_deref(), sample_rate_hz)?;
            note_model_assumptions(&case);
            if controller.is_none() && case.control.controller == ControllerKind::None {
                case.control.controller = ControllerKind::Lqr;
            }
            if phases == 0 {
                bail!("--phases = 0: expected an integer >= 1");
            }
            let built = BuiltCase::build(&case)?;
            let options = experiment::LambdaMaxOptions {
                lambda_to,
                resolution,
                tolerance,
                phases,
                ..Default::default()
            };
            let bar = indicatif::ProgressBar::new_spinner();
            let result = experiment::lambda_max(&built, &case, &options, &|t| {
                bar.set_message(format!(
                    "lambda {:.1}: {}",
                    t.lambda,
                    if t.suppressed {
                        "suppressed"
                    } else {
                        "not suppressed"
                    }
                ));
                bar.tick();
            })?;
            bar.finish_and_clear();
            if json {
                println!("{}", serde_json::to_string_pretty(&result)?);
            } else {
                print_lambda_max(&result);
            }
            Ok(())
        }
        Command::Compare {
            case,
            lambda,
            phases,
            sample_rate_hz,
            json,
        } => {
            let case = case.resolve_with(None, sample_rate_hz)?;
            note_model_assumptions(&case);
            if phases == 0 {
                bail!("--phases = 0: expected an integer >= 1");
            }
            let lambda = lambda.unwrap_or(case.aero.lambda);
            if !(lambda.is_finite() && lambda >= 0.0) {
                bail!("--lambda = {lambda}: expected a finite number >= 0");
            }
            let result = experiment::compare(&case, lambda, phases)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&result)?);
            } else {
                print_comparison(&result);
            }
            Ok(())
        }
        Command::Integrators {
            case,
            duration_tau,
            target,
            json,
        } => {
            let case = case.resolve()?;
            if !(duration_tau.is_finite() && duration_tau > 0.0) {
                bail!("--duration-tau = {duration_tau}: expected a finite number > 0");
            }
            let result = panel_flutter::integrators::compare_integrators(
                &case,
                duration_tau,
                target,
                |stage| eprintln!("running {stage}"),
            )?;
            if json {
                println!("{}", serde_json::to_string_pretty(&result)?);
            } else {
                print_integrators(&result);
            }
            Ok(())
        }
        Command::Bifurcation {
            case,
            lambda,
            duration_tau,
            csv,
            json,
        } => {
            let case = case.resolve()?;
            let lambdas = parse_range("--lambda", &lambda)?;
            let built = BuiltCase::build(&case)?;
            let bar = progress_bar(lambdas.len() as u64, "bifurcation");
            let points =
                experiment::bifurcation(&built, &case, &lambdas, duration_tau, &|| bar.inc(1))?;
            bar.finish_and_clear();
            if let Some(path) = csv {
                let mut text = String::from(
                    "lambda,lco_amplitude_w_over_h,lco_omega_over_omega0,settled,diverged\n",
                );
                for p in &points {
                    text.push_str(&format!(
                        "{},{:.9e},{},{},{}\n",
                        p.lambda,
                        p.lco_amplitude_w_over_h,
                        p.lco_omega_over_omega0
                            .map_or(String::new(), |w| format!("{w:.9e}")),
                        p.settled,
                        p.diverged.is_some()
                    ));
                }
                write_atomically(&path, text.as_bytes())?;
                eprintln!("wrote {} points to {}", points.len(), path.display());
            }
            if json {
                println!("{}", serde_json::to_string_pretty(&points)?);
            } else {
                println!(
                    "{:>10} {:>14} {:>14} {:>8}",
                    "lambda", "W_max/h", "omega/omega0", "settled"
                );
                for p in &points {
                    println!(
                        "{:>10.2} {:>14.5} {:>14} {:>8}{}",
                        p.lambda,
                        p.lco_amplitude_w_over_h,
                        opt(p.lco_omega_over_omega0, 3),
                        p.settled,
                        if p.diverged.is_some() {
                            "  diverged"
                        } else {
                            ""
                        }
                    );
                }
            }
            Ok(())
        }
    }
}

/// How the app starts, beyond its settings.
struct AppStart {
    presentation: bool,
    plain_lines: bool,
}

/// Plot window of `app --bench-frames` unless --plot-window-tau says otherwise.
const BENCH_PLOT_WINDOW_TAU: f64 = 10.0;

type FrameBenchSlot = Arc<Mutex<Option<panel_flutter::app::frame_bench::FrameBenchResult>>>;

fn run_app(
    case: Option<Case>,
    playback: Option<f64>,
    plot_window_tau: Option<f64>,
    bench: Option<(usize, FrameBenchSlot)>,
    start: AppStart,
) -> Result<()> {
    let options = eframe::NativeOptions {
        viewport: eframe::egui::ViewportBuilder::default()
            .with_inner_size([1280.0, 800.0])
            .with_min_inner_size([900.0, 600.0])
            .with_title("panel-flutter"),
        // A benchmark leaves the user's saved settings alone.
        persist_window: bench.is_none(),
        ..Default::default()
    };
    eframe::run_native(
        "panel-flutter",
        options,
        Box::new(move |cc| {
            let mut settings = match case {
                Some(case) => {
                    let mut settings = panel_flutter::app::AppSettings::default();
                    settings.controller.v_max = case.v_max();
                    settings.controller.r = case.control.r;
                    settings.controller.zeta = case.control.zeta;
                    settings.controller.kind = case.control.controller;
                    settings.case = case;
                    settings
                }
                None => panel_flutter::app::PanelApp::stored_settings(cc),
            };
            if let Some(p) = playback {
                settings.playback = p;
            }
            if let Some(w) = plot_window_tau {
                settings.window_tau = w;
            }
            if start.plain_lines {
                settings.view.plain_lines_in_software = true;
            }
            let mut app = panel_flutter::app::PanelApp::with_settings(cc, settings);
            if let Some((frames, slot)) = bench {
                app.bench_frames(frames, slot);
            }
            if start.presentation {
                app.set_presentation(true);
            }
            Ok(Box::new(app))
        }),
    )
    .map_err(|e| anyhow::anyhow!("the app could not start: {e}"))
}

fn print_lambda_max(r: &experiment::LambdaMax) {
    println!(
        "controller {}  channels {}  control {}  V_max {:.1} V  lambda_cr {:.2}",
        r.controller, r.channels, r.control, r.v_max_v, r.lambda_cr
    );
    println!(
        "scan [{:.2}, {:.1}] step {:.3}, boundaries to {:.2} %, {} switch-on phase(s), {} trials",
        r.lambda_cr,
        r.lambda_to,
        r.resolution,
        100.0 * r.tolerance,
        r.phases,
        r.trials.len()
    );
    match (r.lambda_max, r.bracket) {
        (Some(l), Some(b)) => println!("lambda_max = {l:.2}   bracket [{:.2}, {:.2}]", b[0], b[1]),
        _ => println!("lambda_max = none"),
    }
    println!("suppressible intervals:");
    if r.interval_brackets.is_empty() {
        println!("  none");
    }
    for i in &r.interval_brackets {
        println!(
            "  [{:.2}, {:.2}]   lower end in [{:.2}, {:.2}], upper end in [{:.2}, {:.2}]",
            i.lo,
            i.hi,
            i.lower_bracket[0],
            i.lower_bracket[1],
            i.upper_bracket[0],
            i.upper_bracket[1]
        );
    }
    if let Some(m) = &r.message {
        println!("note: {m}");
    }
    for w in &r.warnings {
        println!("warning: {w}");
    }
}

fn spread(s: Option<experiment::Spread>, digits: usize) -> String {
    s.map_or_else(
        || "-".to_string(),
        |s| {
            format!(
                "{:.digits$} / {:.digits$} / {:.digits$}",
                s.min, s.median, s.max
            )
        },
    )
}

fn print_comparison(c: &experiment::Comparison) {
    println!(
        "lambda {}  T0 {} C  V_max {:.1} V  lambda_cr {}  {} switch-on phases over one limit-cycle period",
        c.lambda,
        c.t0_c,
        c.v_max_v,
        opt(c.lambda_cr, 2),
        c.phases
    );
    println!("| controller | channels | suppressed | peak V min / median / max | demand V | RMS V | saturated | settling tau | linear growth |");
    println!("|---|---|---|---|---|---|---|---|---|");
    for r in &c.rows {
        println!(
            "| {} | {} | {:.0} % | {} | {} | {} | {} | {} | {:+.3} |",
            r.controller,
            r.channels,
            100.0 * r.suppressed_fraction,
            spread(r.peak_voltage_v, 1),
            opt(r.demand_peak_v, 1),
            opt(r.rms_voltage_v, 1),
            r.saturated_fraction
                .map_or("-".into(), |f| format!("{:.1} %", 100.0 * f)),
            opt(r.settling_tau, 2),
            r.linear_growth_rate
        );
    }
    for r in &c.rows {
        for w in &r.experiment.warnings {
            println!("warning ({} on {} channels): {w}", r.controller, r.channels);
        }
        if let Some(d) = &r.experiment.open_loop_diverged {
            println!("note: the open loop diverged before switch-on: {d}");
        }
    }
}

fn print_summary(s: &experiment::RunSummary) {
    println!(
        "lambda {}  T0 {} C  controller {}  {} steps of dtau {:.3e} ({:.2} tau, {:.4} s)",
        s.lambda, s.t0_c, s.controller, s.steps, s.dt_tau, s.duration_tau, s.duration_s
    );
    println!(
        "  LCO amplitude W_max/h   {:.5}  (settled: {})",
        s.lco_amplitude_w_over_h, s.settled
    );
    println!(
        "  LCO frequency           {} omega0",
        opt(s.lco_omega_over_omega0, 3)
    );
    println!(
        "  final amplitude         {:.5}",
        s.final_amplitude_w_over_h
    );
    if let Some(sup) = s.suppressed {
        println!("  suppressed              {sup}  (control {})", s.control);
        if let Some(t) = s.settling_tau {
            println!("  settling                {t:.3} tau after switch-on");
        }
        println!("  peak / rms voltage      {:.1} V / {:.1} V  (V_max {:.1} V, saturated {:.1} % of steps)", s.peak_voltage_v, s.rms_voltage_v, s.v_max_v, 100.0 * s.saturated_fraction);
        if s.channels > 1 {
            let per: Vec<String> = s
                .peak_voltage_per_channel_v
                .iter()
                .map(|v| format!("{v:.1}"))
                .collect();
            println!("  peak voltage per channel {} V", per.join(", "));
        }
    }
    if let Some(e) = s.estimation_rms_error_w_over_h {
        println!(
            "  observer                {}  (RMS estimation error of w/h {e:.3e})",
            s.observer
        );
    }
    if let Some(e) = &s.stopped_early {
        println!("  stopped early: {e}");
    }
    if let Some(d) = &s.diverged {
        println!("  stopped: {d}");
    }
}

/// START:STOP:STEP, inclusive of STOP when it falls on the grid.
pub fn parse_range(flag: &str, text: &str) -> Result<Vec<f64>> {
    let parts: Vec<&str> = text.split(':').collect();
    let parsed: Option<Vec<f64>> = parts.iter().map(|p| p.trim().parse::<f64>().ok()).collect();
    let Some([start, stop, step]) = parsed.as_deref().and_then(|v| <[f64; 3]>::try_from(v).ok())
    else {
        bail!("{flag} = \"{text}\": expected START:STOP:STEP with three numbers, e.g. 0:1200:10");
    };
    if !(start.is_finite() && stop.is_finite() && step.is_finite()) || step <= 0.0 || stop < start {
        bail!("{flag} = \"{text}\": need finite numbers with STEP > 0 and STOP >= START");
    }
    let count = ((stop - start) / step + 1e-9).floor() as usize + 1;
    if count > 100_000 {
        bail!("{flag} = \"{text}\": {count} points; at most 100000 are allowed");
    }
    Ok((0..count).map(|i| start + i as f64 * step).collect())
}

/// A file written under a temporary name beside its target and renamed when finished. Dropped
/// unfinished (an error, a panic), it removes itself: a failed export leaves no half-written
/// file.
pub struct PartialFile {
    tmp: PathBuf,
    target: PathBuf,
    writer: Option<std::io::BufWriter<std::fs::File>>,
}

impl PartialFile {
    pub fn create(path: &Path) -> Result<PartialFile> {
        let dir = path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().to_string())
            .unwrap_or_else(|| "out".into());
        let tmp = dir.join(format!(".{name}.partial"));
        let file = std::fs::File::create(&tmp)
            .with_context(|| format!("cannot write {}", path.display()))?;
        Ok(PartialFile {
            tmp,
            target: path.to_path_buf(),
            writer: Some(std::io::BufWriter::new(file)),
        })
    }

    pub fn write_all(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        match self.writer.as_mut() {
            Some(w) => w.write_all(bytes),
            None => Err(std::io::Error::other("file already finished")),
        }
    }

    /// Flushes, syncs and renames to the target.
    pub fn finish(mut self) -> Result<()> {
        let target = self.target.clone();
        let result = (|| -> std::io::Result<()> {
            if let Some(w) = self.writer.take() {
                let file = w.into_inner().map_err(|e| e.into_error())?;
                file.sync_all()?;
            }
            std::fs::rename(&self.tmp, &self.target)
        })();
        result.with_context(|| format!("cannot write {}", target.display()))
    }
}

impl Drop for PartialFile {
    fn drop(&mut self) {
        if self.tmp.exists() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Writes to a temporary file beside the target and renames it, so a failed export leaves no
/// half-written file.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut f = PartialFile::create(path)?;
    f.write_all(bytes)
        .with_context(|| format!("cannot write {}", path.display()))?;
    f.finish()
}

/// The header of `simulate --csv`: one voltage column per channel when there are several.
fn csv_header(built: &BuiltCase) -> String {
    let mut text = String::from("tau,t_s,w_over_h,voltage_v");
    if built.modal.channels() > 1 {
        for c in 0..built.modal.channels() {
            text.push_str(&format!(",voltage_ch{c}_v"));
        }
    }
    for i in 1..=built.modal.n {
        text.push_str(&format!(",eta_{i}"));
    }
    if built.model.case.control.observer != ObserverKind::None {
        text.push_str(",w_over_h_estimate");
    }
    text.push('\n');
    text
}

fn csv_line(r: &experiment::Row, omega0: f64) -> String {
    let mut text = format!(
        "{:.9e},{:.9e},{:.9e},{:.9e}",
        r.tau,
        r.tau / omega0,
        r.w_over_h,
        r.voltage_v
    );
    if r.voltages_v.len() > 1 {
        for v in &r.voltages_v {
            text.push_str(&format!(",{v:.9e}"));
        }
    }
    for e in &r.eta {
        text.push_str(&format!(",{e:.9e}"));
    }
    if let Some(w) = r.estimate_w_over_h {
        text.push_str(&format!(",{w:.9e}"));
    }
    text.push('\n');
    text
}

/// The process's peak resident memory (VmHWM of /proc/self/status), KiB; None off Linux.
fn peak_rss_kib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
}

/// Runs that would take more than this (wall seconds) are announced first.
const SLOW_RUN_S: f64 = 60.0;

/// Times a few thousand steps of a copy of the run and warns when the whole would take longer
/// than `SLOW_RUN_S` (an upper bound: a suppressed run may stop early).
fn warn_if_slow(sim: &panel_flutter::simulation::Simulation, duration_tau: f64) {
    const PROBE_STEPS: usize = 2000;
    let mut probe = sim.clone();
    probe.switch_controller(probe.has_controller());
    let start = std::time::Instant::now();
    for _ in 0..PROBE_STEPS {
        if probe.step().is_err() {
            return;
        }
    }
    let per_step = start.elapsed().as_secs_f64() / PROBE_STEPS as f64;
    let steps = duration_tau / sim.dt();
    let estimate = steps * per_step;
    if estimate > SLOW_RUN_S {
        eprintln!(
            "warning: this run is {steps:.3e} steps of dtau {:.3e} and will take about {:.0} s ({:.1} min); a shorter --duration-tau or a coarser simulation.dt_tau is faster",
            sim.dt(),
            estimate,
            estimate / 60.0
        );
    }
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "-".to_string(), |x| format!("{x:.digits$}"))
}

fn print_report(r: &AnalysisReport) {
    println!(
        "case {}  mesh {} x {}  ({} bending, {} in-plane dofs; {} PZT elements)",
        r.case, r.mesh[0], r.mesh[1], r.bending_dofs, r.inplane_dofs, r.patched_elements
    );
    println!("  D110          {:>12.4} N m", r.d110_n_m);
    println!("  omega0        {:>12.4} rad/s", r.omega0_rad_s);
    println!("  T0_cr         {:>12} C", opt(r.delta_t_cr_c, 3));
    println!(
        "  lambda_cr     {:>12}   (c_a = {}, T0 = {} C)",
        opt(r.lambda_cr, 2),
        r.ca,
        r.t0_c
    );
    println!(
        "  flutter omega {:>12} omega0  ({} Hz)",
        opt(r.flutter_omega_over_omega0, 3),
        opt(r.flutter_frequency_hz, 2)
    );
    println!(
        "  lambda_cr converged {:>6}   ({} {} modes; chosen basis off by {})",
        opt(r.lambda_cr_converged, 2),
        r.converged_basis.modes,
        r.converged_basis.selection,
        r.basis_truncation_error
            .map_or("-".into(), |e| format!("{:+.1} %", 100.0 * e))
    );
    println!("  V_max         {:>12.1} V", r.v_max_v);
    println!(
        "  natural frequencies (Hz): {}",
        r.natural_frequencies_hz
            .iter()
            .map(|f| format!("{f:.2}"))
            .collect::<Vec<_>>()
            .join("  ")
    );
    println!("  modal basis:");
    println!(
        "    {:>4} {:>12} {:>12} {:>6}",
        "mode", "f (Hz)", "w/w0", "(m,n)"
    );
    for (i, m) in r.modal_basis.iter().enumerate() {
        println!(
            "    {:>4} {:>12.3} {:>12.3} {:>6}",
            i + 1,
            m.frequency_hz,
            m.omega_over_omega0,
            format!("({},{})", m.streamwise_half_waves, m.spanwise_half_waves)
        );
    }
    for note in &r.notes {
        println!("  note: {note}");
    }
}

fn print_integrators(r: &panel_flutter::integrators::IntegratorComparison) {
    println!(
        "lambda {}  {} tau ({:.3} s)  reference {} -> W/h = {:.7}  target |error| <= {:e}",
        r.lambda,
        r.duration_tau,
        r.duration_s,
        r.reference,
        r.reference_amplitude_w_over_h,
        r.target
    );
    println!(
        "{:<10} {:<18} {:>11} {:>10} {:>12} {:>8} {:>9} {:>10}  ok",
        "integrator", "setting", "dt_tau", "steps", "force evals", "wall s", "x real", "|error|"
    );
    for row in &r.rows {
        println!(
            "{:<10} {:<18} {:>11.3e} {:>10} {:>12} {:>8.3} {:>9.1} {:>10.2e}  {}",
            row.integrator,
            row.setting,
            row.dt_tau,
            row.steps,
            row.force_evaluations,
            row.wall_s,
            row.real_time_factor,
            row.error,
            if row.meets_target { "yes" } else { "no" }
        );
    }
}

/// Says on stderr when the controller is designed on a perturbed model, so that a result is
/// never read as the exact design's.
fn note_model_assumptions(case: &Case) {
    let e = case.control.design_error;
    if !e.is_exact() {
        eprintln!(
            "note: the controller is designed on a perturbed model (control.design_error: lambda x{}, T0 x{}, bending stiffness x{}, actuator gain x{}); the plant is the true one",
            e.lambda, e.t0, e.stiffness, e.actuator_gain
        );
    }
    if case.control.observer != ObserverKind::None {
        let sensors: Vec<String> = case.sensors.iter().map(|s| s.describe()).collect();
        eprintln!(
            "note: the controller reads the state from the {} observer (process noise {}), {} sensor(s) read at {} Hz: {}",
            case.control.observer.name(),
            case.control.process_noise,
            case.sensors.len(),
            case.control.sample_rate_hz,
            sensors.join("; ")
        );
    }
}
