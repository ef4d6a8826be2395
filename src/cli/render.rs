//! `render`: the panel after a run, or one of the explorer's views, drawn offscreen to a PNG.

use super::*;

/// The arguments of `render`.
#[derive(Args)]
pub(super) struct RenderArgs {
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
}

pub(super) fn run_render(args: RenderArgs) -> Result<()> {
    let RenderArgs {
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
    } = args;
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
    let view = panel_flutter_scene::ViewSettings {
        exaggeration,
        colour_range,
        show_mesh: !no_mesh,
        contours: contours > 0.0,
        contour_spacing: contours,
        multisampling: msaa == 4,
        ..Default::default()
    };
    // A flag the chosen view does not use is an error, not silently ignored.
    let defaults = panel_flutter_scene::ViewSettings::default();
    let styled = exaggeration != defaults.exaggeration
        || colour_range != defaults.colour_range
        || contours > 0.0
        || msaa != 4
        || no_mesh;
    let explorer_flags = [
        ("--lambda", lambda.is_some()),
        ("--no-intervals", no_intervals),
        ("--v-max", v_max.is_some()),
        ("--t0-ratio", t0_ratio.is_some()),
        ("--complex-plane", complex_plane),
    ];
    if render_view != RenderView::Panel {
        if time_tau != 0.0 {
            bail!("--time-tau: only --view panel simulates before the picture");
        }
        if styled && render_view != RenderView::Modes {
            bail!("--exaggeration, --colour-range, --contours, --msaa and --no-mesh apply to --view panel and modes only");
        }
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
            &view,
            &out,
            csv.as_deref(),
            (width, height),
        );
    }
    if csv.is_some() {
        bail!("--csv: only the explorer views (--view bifurcation, loci, vmax, map, modes, placement) write a CSV");
    }
    if let Some((flag, _)) = explorer_flags.iter().find(|(_, given)| *given) {
        bail!("{flag}: applies to the explorer views (--view bifurcation, loci, vmax, map), not to --view panel");
    }
    let case = case.resolve_with_controller(controller.as_deref())?;
    let built = BuiltCase::build(&case)?;
    let mut sim = experiment::simulation_for(&built, &case)?;
    if case.control.controller != ControllerKind::None {
        sim.switch_controller(true);
    }
    sim.advance_to(time_tau)?;
    let image = panel_flutter_render::offscreen_panel_image(
        &built,
        sim.eta(),
        sim.voltage() / case.v_max(),
        &view,
        width,
        height,
    )?;
    panel_flutter_app::save_png_atomically(&image, &out).map_err(anyhow::Error::msg)?;
    eprintln!(
        "wrote {} ({width} x {height}) at tau = {:.3}, w/h = {:.4}",
        out.display(),
        sim.tau(),
        sim.w_over_h()
    );
    Ok(())
}

/// What `render` draws.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(super) enum RenderView {
    Panel,
    Bifurcation,
    Loci,
    Vmax,
    Map,
    Modes,
    Placement,
}

/// The explorer-view flags of `render`.
pub(super) struct ViewOptions {
    lambda: Option<String>,
    duration_tau: f64,
    intervals: bool,
    v_max: Option<String>,
    t0_ratio: Option<String>,
    loops: String,
    complex_plane: bool,
    controller: Option<String>,
}

pub(super) fn parse_list(flag: &str, text: &str) -> Result<Vec<f64>> {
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

pub(super) fn parse_grid(flag: &str, text: &str) -> Result<(f64, f64, f64)> {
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
pub(super) fn render_explorer_view(
    args: &CaseArgs,
    view: RenderView,
    options: &ViewOptions,
    view_settings: &panel_flutter_scene::ViewSettings,
    out: &Path,
    csv: Option<&Path>,
    (width, height): (u32, u32),
) -> Result<()> {
    use panel_flutter_app::explorer::{offscreen, views::LociOptions};
    use panel_flutter_core::explorer::{self as ex, Study};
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
        let image = offscreen::render_modes(&built, view_settings, width, height)?;
        panel_flutter_app::save_png_atomically(&image, out).map_err(anyhow::Error::msg)?;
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
        RenderView::Panel | RenderView::Modes => bail!("the {view:?} view has no study to run"),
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
    panel_flutter_app::save_png_atomically(&image, out).map_err(anyhow::Error::msg)?;
    if let Some(path) = csv {
        write_atomically(path, result.to_csv().as_bytes())?;
    }
    eprintln!("wrote {} ({width} x {height})", out.display());
    Ok(())
}
