//! `app`: the interactive app (the default command) and its frame benchmark.

use super::*;

/// The arguments of `app`.
#[derive(Args)]
pub(super) struct AppArgs {
    #[command(flatten)]
    pub(super) case: CaseArgs,
    /// Start from the given case instead of the settings saved by the last session.
    #[arg(long)]
    pub(super) fresh: bool,
    /// Playback speed: simulated seconds per wall-clock second (slow motion below 1).
    #[arg(long)]
    pub(super) playback: Option<f64>,
    /// Length of the plotted history, tau.
    #[arg(long)]
    pub(super) plot_window_tau: Option<f64>,
    /// Run N frames with the simulation live, print the median and 95th-percentile frame
    /// time and the UI CPU time, and exit.
    #[arg(long, value_name = "N")]
    pub(super) bench_frames: Option<usize>,
    /// With --bench-frames: print JSON.
    #[arg(long)]
    pub(super) json: bool,
    /// With --bench-frames: open this explorer view (bifurcation, loci, vmax, map, placement),
    /// start its job, and measure the frames while it runs.
    #[arg(long, value_name = "VIEW")]
    pub(super) bench_during: Option<String>,
    /// Start in presentation mode (the 3-D view large with one plot; F11 or Esc leaves).
    #[arg(long)]
    pub(super) presentation: bool,
    /// Without a GPU: draw lines and shapes without egui's anti-aliasing (faster, jagged).
    #[arg(long)]
    pub(super) plain_lines: bool,
    /// Open the lesson at step K (1-based; the built-in lesson unless --lessons): each step is
    /// a state with a few sentences; the arrow keys and Page Up/Down step through.
    #[arg(long, value_name = "K")]
    pub(super) lesson: Option<usize>,
    /// A lessons file (TOML: a title and [[step]] tables with title, link and text) instead
    /// of the built-in lesson; starts at step 1 unless --lesson says otherwise.
    #[arg(long, value_name = "FILE.toml")]
    pub(super) lessons: Option<PathBuf>,
}

pub(super) fn run_app(args: AppArgs) -> Result<()> {
    let AppArgs {
        case,
        fresh,
        playback,
        plot_window_tau,
        bench_frames,
        json,
        bench_during,
        presentation,
        plain_lines,
        lesson,
        lessons,
    } = args;
    let lesson = match (lesson, lessons) {
        (None, None) => None,
        (step, file) => {
            let lesson = match &file {
                Some(path) => {
                    let text = std::fs::read_to_string(path)
                        .with_context(|| format!("cannot read lessons file {}", path.display()))?;
                    panel_flutter_live::lesson::Lesson::from_toml(&text)
                        .with_context(|| format!("--lessons {}", path.display()))?
                }
                None => panel_flutter_live::lesson::Lesson::builtin(),
            };
            let step = step.unwrap_or(1);
            lesson
                .step(step)
                .map_err(|e| anyhow::anyhow!("--lesson = {step}: {e}"))?;
            Some((lesson, step))
        }
    };
    if json && bench_frames.is_none() {
        bail!("--json applies to --bench-frames only");
    }
    use panel_flutter_app::explorer::Tab;
    use panel_flutter_core::explorer::StudyKind;
    let during = match bench_during.as_deref() {
        None => None,
        Some(_) if bench_frames.is_none() => bail!("--bench-during applies to --bench-frames only"),
        Some(name) => Some(Tab::Study(StudyKind::from_name(name).with_context(
            || {
                format!(
                    "--bench-during = {name:?}: expected one of {}",
                    StudyKind::ALL.map(StudyKind::name).join(", ")
                )
            },
        )?)),
    };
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
        return start_app(
            explicit.then_some(case),
            playback,
            plot_window_tau,
            None,
            AppStart {
                presentation,
                plain_lines,
                lesson,
            },
        );
    };
    let result = Arc::new(Mutex::new(None));
    start_app(
        Some(case),
        playback,
        Some(plot_window_tau.unwrap_or(BENCH_PLOT_WINDOW_TAU)),
        Some((frames, result.clone(), during)),
        AppStart {
            presentation,
            plain_lines,
            lesson,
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
            "{} frames at {} x {} on {}{}: median {:.1} ms, 95th percentile {:.1} ms, UI CPU median {:.2} ms, process CPU {} per frame, simulation lag 95th percentile {:.0} ms",
            r.frames,
            r.width,
            r.height,
            r.adapter,
            r.during.as_ref().map_or(String::new(), |d| format!(" while the {d} job runs")),
            r.median_frame_ms,
            r.p95_frame_ms,
            r.median_ui_cpu_ms,
            r.process_cpu_ms_per_frame
                .map_or("-".to_string(), |ms| format!("{ms:.1} ms")),
            r.p95_lag_ms
        );
    }
    Ok(())
}

/// How the app starts, beyond its settings.
pub(super) struct AppStart {
    presentation: bool,
    plain_lines: bool,
    /// A lesson and the step (1-based) to open it at.
    lesson: Option<(panel_flutter_live::lesson::Lesson, usize)>,
}

/// Plot window of `app --bench-frames` unless --plot-window-tau says otherwise.
pub(super) const BENCH_PLOT_WINDOW_TAU: f64 = 10.0;

type FrameBenchSlot = Arc<Mutex<Option<panel_flutter_app::frame_bench::FrameBenchResult>>>;
/// Frames to measure, where the result goes, and the explorer view whose job runs meanwhile.
type FrameBenchRequest = (
    usize,
    FrameBenchSlot,
    Option<panel_flutter_app::explorer::Tab>,
);

pub(super) fn start_app(
    case: Option<Case>,
    playback: Option<f64>,
    plot_window_tau: Option<f64>,
    bench: Option<FrameBenchRequest>,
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
                    let mut settings = panel_flutter_app::AppSettings::default();
                    settings.controller.v_max = case.v_max();
                    settings.controller.r = case.control.r;
                    settings.controller.zeta = case.control.zeta;
                    settings.controller.kind = case.control.controller;
                    settings.case = case;
                    settings
                }
                None => panel_flutter_app::PanelApp::stored_settings(cc),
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
            let mut app = panel_flutter_app::PanelApp::with_settings(cc, settings);
            if let Some((frames, slot, during)) = bench {
                app.bench_frames(frames, slot, during);
            }
            if start.presentation {
                app.set_presentation(true);
            }
            if let Some((lesson, step)) = start.lesson {
                if let Err(e) = app.open_lesson(lesson, step) {
                    app.push_notice(e, true);
                }
            }
            Ok(Box::new(app))
        }),
    )
    .map_err(|e| anyhow::anyhow!("the app could not start: {e}"))
}
