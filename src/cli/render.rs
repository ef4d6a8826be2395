//! `render`: the panel after a run, or one of the explorer's views, drawn offscreen to a PNG.

use super::*;
use panel_flutter_core::explorer::StudyKind;

/// What an explorer view computes: the flags `render --view` and `study run` share.
#[derive(Args, Clone)]
pub(super) struct StudyFlags {
    /// lambda grid of bifurcation and loci, START:STOP:STEP (default 0:1500:25 and 0:1200:5).
    #[arg(long, value_name = "START:STOP:STEP")]
    pub(super) lambda: Option<String>,
    /// Simulated time per lambda of the bifurcation view, tau.
    #[arg(long, default_value_t = 150.0)]
    pub(super) duration_tau: f64,
    /// Leave the suppressible intervals out of the bifurcation view (faster).
    #[arg(long)]
    pub(super) no_intervals: bool,
    /// Voltage limits of vmax and map, comma-separated (V).
    #[arg(long, value_name = "V,V,...")]
    pub(super) v_max: Option<String>,
    /// T0 / T0_cr rows of map, comma-separated.
    #[arg(long, value_name = "R,R,...")]
    pub(super) t0_ratio: Option<String>,
    /// The aerodynamic damping coefficient c_a of the loci view, in place of the case's
    /// aero.ca (0: no aerodynamic damping; the model is not rebuilt).
    #[arg(long, value_name = "C_A", allow_negative_numbers = true)]
    pub(super) ca: Option<f64>,
}

/// The arguments of `render`.
#[derive(Args)]
pub(super) struct RenderArgs {
    #[command(flatten)]
    case: CaseArgs,
    #[arg(long)]
    out: PathBuf,
    /// panel (the default), bifurcation, loci, vmax, map, placement or modes; with --from, the
    /// file's view.
    #[arg(long, value_enum)]
    view: Option<RenderView>,
    /// The view's numbers as CSV (explorer views).
    #[arg(long)]
    csv: Option<PathBuf>,
    /// Draw a study already computed (`study run` or `study merge`) instead of running it;
    /// --view defaults to the file's.
    #[arg(long, value_name = "F.json")]
    from: Option<PathBuf>,
    #[command(flatten)]
    study: StudyFlags,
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
        from,
        study:
            StudyFlags {
                lambda,
                duration_tau,
                no_intervals,
                v_max,
                t0_ratio,
                ca,
            },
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
        ("--ca", ca.is_some()),
        ("--complex-plane", complex_plane),
    ];
    let (from, render_view) = match from {
        Some(path) => {
            // --complex-plane is how the loci are drawn, not what was computed.
            let changed = explorer_flags[..5]
                .iter()
                .find(|(_, given)| *given)
                .map(|(flag, _)| *flag)
                .or((duration_tau != 150.0).then_some("--duration-tau"))
                .or(controller.is_some().then_some("--controller"))
                .or(case
                    .changes_the_case()
                    .then_some("--preset, --case, --set, --sensor and --observer"));
            let (file, view) = study_file_view(&path, render_view, changed)?;
            (Some(file), view)
        }
        None => (None, render_view.unwrap_or(RenderView::Panel)),
    };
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
            ca,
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
            from,
        );
    }
    if csv.is_some() {
        bail!(
            "--csv: only the explorer views (--view {}, modes) write a CSV",
            StudyKind::ALL.map(StudyKind::name).join(", ")
        );
    }
    if let Some((flag, _)) = explorer_flags.iter().find(|(_, given)| *given) {
        bail!("{flag}: applies to the explorer views (--view bifurcation, loci, vmax, map), not to --view panel");
    }
    let case = case.resolve_with_controller(controller.as_deref())?;
    let built = BuiltCase::build(&case)?;
    let mut sim = experiment::simulation_for(&built, &case.run_spec())?;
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

/// What `render` draws: the panel, one of the explorer's studies, or the mode shapes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum RenderView {
    Panel,
    Study(StudyKind),
    Modes,
}

impl RenderView {
    const ALL: [RenderView; StudyKind::ALL.len() + 2] = {
        let mut all = [RenderView::Panel; StudyKind::ALL.len() + 2];
        let mut i = 0;
        while i < StudyKind::ALL.len() {
            all[i + 1] = RenderView::Study(StudyKind::ALL[i]);
            i += 1;
        }
        all[StudyKind::ALL.len() + 1] = RenderView::Modes;
        all
    };

    /// The name --view takes.
    pub(super) fn name(self) -> &'static str {
        match self {
            RenderView::Panel => "panel",
            RenderView::Study(kind) => kind.name(),
            RenderView::Modes => "modes",
        }
    }
}

impl clap::ValueEnum for RenderView {
    fn value_variants<'a>() -> &'a [Self] {
        &RenderView::ALL
    }

    fn to_possible_value(&self) -> Option<clap::builder::PossibleValue> {
        Some(clap::builder::PossibleValue::new(self.name()))
    }
}

/// The explorer-view flags of `render`.
pub(super) struct ViewOptions {
    pub(super) lambda: Option<String>,
    pub(super) duration_tau: f64,
    pub(super) intervals: bool,
    pub(super) v_max: Option<String>,
    pub(super) t0_ratio: Option<String>,
    pub(super) ca: Option<f64>,
    pub(super) loops: String,
    pub(super) complex_plane: bool,
    pub(super) controller: Option<String>,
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

/// The study in `path` (`study run`, `study merge`) and the view that draws it: --view when
/// given (it must be the file's), else the file's. `changed` names a flag that would change
/// what was computed, which is an error.
fn study_file_view(
    path: &Path,
    view: Option<RenderView>,
    changed: Option<&str>,
) -> Result<(panel_flutter_core::study::StudyFile, RenderView)> {
    let file = super::study::read_study_file(path)?;
    if let Some(flag) = changed {
        bail!(
            "{flag}: --from draws the study in {} as it was computed, on its case and settings",
            path.display()
        );
    }
    let found = file.spec.view_name();
    let Some(kind) = StudyKind::from_name(found) else {
        bail!(
            "{}: a {found} study, which has no picture; render draws the explorer views ({})",
            path.display(),
            StudyKind::ALL.map(StudyKind::name).join(", ")
        );
    };
    let drawn = RenderView::Study(kind);
    if let Some(view) = view.filter(|v| *v != drawn) {
        bail!(
            "--view {}: {} holds a {found} study (give --view {found}, or leave --view out)",
            view.name(),
            path.display()
        );
    }
    Ok((file, drawn))
}

/// The controller an explorer view uses: --controller, else the case's (--set, --case), else
/// None (each view's default).
pub(super) fn view_controller(
    options: &ViewOptions,
    case: &Case,
) -> Result<Option<ControllerKind>> {
    Ok(
        match options
            .controller
            .as_deref()
            .map(parse_controller)
            .transpose()?
        {
            Some(k) => Some(k),
            None => {
                (case.control.controller != ControllerKind::None).then_some(case.control.controller)
            }
        },
    )
}

/// `render --view` for the explorer's views: runs the study with a progress bar (or reads it
/// from a study file, `--from`), draws it as the app does, writes the PNG (and the CSV) whole
/// or not at all.
#[allow(clippy::too_many_arguments)]
pub(super) fn render_explorer_view(
    args: &CaseArgs,
    view: RenderView,
    options: &ViewOptions,
    view_settings: &panel_flutter_scene::ViewSettings,
    out: &Path,
    csv: Option<&Path>,
    (width, height): (u32, u32),
    from: Option<panel_flutter_core::study::StudyFile>,
) -> Result<()> {
    use panel_flutter_app::explorer::{offscreen, views::LociOptions};
    use panel_flutter_core::explorer as ex;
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
    let (case, result) = match from {
        Some(file) => {
            let panel_flutter_core::study::StudyOutcome::View(result) = file.outcome else {
                bail!("the study file holds no explorer view");
            };
            (file.spec.case, result)
        }
        None => {
            let case = args.resolve()?;
            let controller = view_controller(options, &case)?;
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
            let RenderView::Study(kind) = view else {
                bail!("the {} view has no study to run", view.name());
            };
            let study = explorer_study(kind, options, controller)?;
            let bar = progress_bar(0, "study");
            let report = |p: ex::StudyProgress| {
                bar.set_length(p.total as u64);
                bar.set_position(p.done as u64);
            };
            let control = ex::StudyControl::reporting(&report);
            let result = ex::run_study(&case, &study, &control)?;
            bar.finish_and_clear();
            (case, result)
        }
    };
    let image = if view == RenderView::Study(StudyKind::Placement) {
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

/// The study an explorer view runs, from the view's flags. `controller` is the one named by
/// --controller, else the case's, else None (each view's default).
pub(super) fn explorer_study(
    kind: StudyKind,
    options: &ViewOptions,
    controller: Option<ControllerKind>,
) -> Result<panel_flutter_core::explorer::Study> {
    use panel_flutter_core::explorer::{self as ex, Study};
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
    if options.ca.is_some() && kind != StudyKind::Loci {
        bail!("--ca: a setting of --view loci only (the case's damping is --set aero.ca=...)");
    }
    Ok(match kind {
        StudyKind::Bifurcation => {
            let d = ex::BifurcationSpec::default();
            let (from, to, step) = grid((d.lambda_from, d.lambda_to, d.lambda_step))?;
            Study::Bifurcation(ex::BifurcationSpec {
                lambda_from: from,
                lambda_to: to,
                lambda_step: step,
                duration_tau: options.duration_tau,
                intervals: options.intervals,
                controllers: match controller {
                    Some(k) => vec![k],
                    None => d.controllers,
                },
            })
        }
        StudyKind::Loci => {
            let d = ex::LociSpec::default();
            let (from, to, step) = grid((d.lambda_from, d.lambda_to, d.lambda_step))?;
            Study::Loci(ex::LociSpec {
                lambda_from: from,
                lambda_to: to,
                lambda_step: step,
                ca: options.ca,
            })
        }
        StudyKind::Vmax => Study::Vmax(ex::VmaxSpec {
            v_max: v_max.unwrap_or_else(|| ex::VmaxSpec::default().v_max),
            controllers: match controller {
                Some(ControllerKind::None) => bail!("--controller none: vmax needs lqr or fl"),
                Some(k) => vec![k],
                None => ex::VmaxSpec::default().controllers,
            },
        }),
        StudyKind::Map => Study::Map(ex::MapSpec {
            controller: controller.unwrap_or(ControllerKind::Lqr),
            v_max: v_max.unwrap_or_else(|| ex::MapSpec::default().v_max),
            t0_ratio: options
                .t0_ratio
                .as_deref()
                .map(|t| parse_list("--t0-ratio", t))
                .transpose()?
                .unwrap_or_else(|| ex::MapSpec::default().t0_ratio),
        }),
        StudyKind::Placement => Study::Placement(ex::PlacementSpec {
            patch: 0,
            controller: controller.unwrap_or(ControllerKind::Lqr),
        }),
    })
}
