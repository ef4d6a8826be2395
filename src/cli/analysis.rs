//! The linear analyses: `case`, `analyze`, `convergence`, `patch-study`, `model`.

use super::*;

/// The arguments of `case`.
#[derive(Args)]
pub(super) struct ShowCaseArgs {
    #[command(flatten)]
    case: CaseArgs,
}

pub(super) fn run_case(args: ShowCaseArgs) -> Result<()> {
    let ShowCaseArgs { case } = args;
    let case = case.resolve()?;
    print!("{}", case.to_toml()?);
    Ok(())
}

/// The arguments of `analyze`.
#[derive(Args)]
pub(super) struct AnalyzeArgs {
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
}

pub(super) fn run_analyze(args: AnalyzeArgs) -> Result<()> {
    let AnalyzeArgs {
        case,
        json,
        sweep_lambda,
        csv,
    } = args;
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

/// The arguments of `convergence`.
#[derive(Args)]
pub(super) struct ConvergenceArgs {
    #[command(flatten)]
    case: CaseArgs,
    #[arg(long)]
    json: bool,
    /// lambda_max instead of the linear answers: the full lambda_max scan in each basis of
    /// --counts, and the smallest basis the next one confirms within 2 %.
    #[arg(long)]
    closed_loop: bool,
    #[command(flatten)]
    closed: ClosedLoopConvergenceArgs,
}

/// The settings of `convergence --closed-loop` (errors without it).
#[derive(Args)]
pub(super) struct ClosedLoopConvergenceArgs {
    /// lqr or fl (default: the case's control.controller, else lqr).
    #[arg(long)]
    controller: Option<String>,
    /// Basis selection of every row: coalescence (default), lowest or streamwise.
    #[arg(long)]
    selection: Option<String>,
    /// Basis sizes, increasing, comma-separated (default 8,12,16,24,32).
    #[arg(long)]
    counts: Option<String>,
    /// Switch-on phases per lambda (default 4): a lambda counts as suppressed when every
    /// phase is.
    #[arg(long)]
    phases: Option<usize>,
    /// Grid step of each scan in lambda (default: 1 % of each basis's lambda_cr).
    #[arg(long)]
    resolution: Option<f64>,
    /// Upper end of each scan (default 1500).
    #[arg(long)]
    lambda_to: Option<f64>,
}

/// Default switch-on phases of the closed-loop table: near lambda_max suppression depends on
/// the switch-on state, so a lambda counts only when it is suppressed from every one of them.
pub(super) const CONVERGENCE_PHASES: usize = 4;

impl ClosedLoopConvergenceArgs {
    fn given(&self) -> Option<&'static str> {
        [
            (self.controller.is_some(), "--controller"),
            (self.selection.is_some(), "--selection"),
            (self.counts.is_some(), "--counts"),
            (self.phases.is_some(), "--phases"),
            (self.resolution.is_some(), "--resolution"),
            (self.lambda_to.is_some(), "--lambda-to"),
        ]
        .into_iter()
        .find_map(|(given, flag)| given.then_some(flag))
    }
}

pub(super) fn parse_selection(text: &str) -> Result<panel_flutter_core::case::ModeSelection> {
    use panel_flutter_core::case::ModeSelection;
    ModeSelection::ALL
        .into_iter()
        .find(|s| s.name() == text)
        .with_context(|| {
            format!(
                "--selection = {text:?}: expected coalescence, lowest, streamwise or flutter-range"
            )
        })
}

pub(super) fn parse_counts(text: &str) -> Result<Vec<usize>> {
    text.split(',')
        .map(|part| {
            part.trim().parse::<usize>().map_err(|_| {
                anyhow::anyhow!(
                    "--counts = {text:?}: {part:?} is not a basis size (expected integers such as 8,12,16)"
                )
            })
        })
        .collect()
}

fn run_closed_loop_convergence(
    case: CaseArgs,
    args: ClosedLoopConvergenceArgs,
    json: bool,
) -> Result<()> {
    use panel_flutter_core::closed_loop_convergence::{
        closed_loop_convergence, ConvergenceProgress,
    };
    let mut case = case.resolve_with_controller(args.controller.as_deref())?;
    note_model_assumptions(&case);
    if args.controller.is_none() && case.control.controller == ControllerKind::None {
        case.control.controller = ControllerKind::Lqr;
    }
    let selection = parse_selection(args.selection.as_deref().unwrap_or("coalescence"))?;
    let counts = parse_counts(args.counts.as_deref().unwrap_or("8,12,16,24,32"))?;
    let phases = args.phases.unwrap_or(CONVERGENCE_PHASES);
    if phases == 0 {
        bail!("--phases = 0: expected an integer >= 1");
    }
    let options = experiment::LambdaMaxOptions {
        lambda_to: args.lambda_to.unwrap_or(experiment::LMAX_SCAN_TO),
        resolution: args.resolution,
        phases,
        ..Default::default()
    };
    let bar = indicatif::ProgressBar::new_spinner();
    // A row can take many minutes: each one is reported on stderr as it finishes.
    let report = |p: ConvergenceProgress| match p {
        ConvergenceProgress::Trial {
            count,
            trials,
            last,
        } => {
            bar.set_message(format!(
                "{count} modes: trial {trials} at lambda {:.1}",
                last.lambda
            ));
            bar.tick();
        }
        ConvergenceProgress::Row(r) => bar.suspend(|| {
            eprintln!(
                "{} {} modes: lambda_cr {:.2}, lambda_max {} ({} trials, {:.1} s)",
                r.count,
                r.selection,
                r.lambda_cr,
                opt(r.lambda_max, 1),
                r.trials,
                r.wall_s
            )
        }),
    };
    let table = closed_loop_convergence(
        &case,
        selection,
        &counts,
        &options,
        &RunControl::reporting(&report),
    )?;
    bar.finish_and_clear();
    if json {
        println!("{}", serde_json::to_string_pretty(&table)?);
        return Ok(());
    }
    println!(
        "controller {}  phases {}  scan to lambda {:.0}",
        table.controller, phases, table.lambda_to
    );
    println!("| selection | modes | lambda_cr | lambda_max | suppressible intervals | trials | force evaluations | wall (s) |");
    println!("|---|---|---|---|---|---|---|---|");
    for r in &table.rows {
        let intervals: Vec<String> = r
            .intervals
            .iter()
            .map(|[lo, hi]| format!("{lo:.1}-{hi:.1}"))
            .collect();
        println!(
            "| {} | {} | {:.2} | {} | {} | {} | {} | {:.1} |",
            r.selection,
            r.count,
            r.lambda_cr,
            opt(r.lambda_max, 1),
            intervals.join(", "),
            r.trials,
            r.force_evaluations
                .map_or_else(|| "not counted".to_string(), |e| e.to_string()),
            r.wall_s
        );
    }
    println!("converged: {}", table.note);
    Ok(())
}

pub(super) fn run_convergence(args: ConvergenceArgs) -> Result<()> {
    let ConvergenceArgs {
        case,
        json,
        closed_loop,
        closed,
    } = args;
    if closed_loop {
        return run_closed_loop_convergence(case, closed, json);
    }
    if let Some(flag) = closed.given() {
        bail!("{flag} belongs to the closed-loop table: add --closed-loop");
    }
    use panel_flutter_core::case::ModeSelection;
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
        rows.extend(panel_flutter_core::analysis::convergence_study(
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

/// The arguments of `patch-study`.
#[derive(Args)]
pub(super) struct PatchStudyArgs {
    #[command(flatten)]
    case: CaseArgs,
    /// Largest number of element columns from the leading edge.
    #[arg(long, default_value_t = 4)]
    max_columns: usize,
    #[arg(long)]
    json: bool,
}

pub(super) fn run_patch_study(args: PatchStudyArgs) -> Result<()> {
    let PatchStudyArgs {
        case,
        max_columns,
        json,
    } = args;
    let case = case.resolve()?;
    let bare = panel_flutter_core::model::PanelModel::build(&Case {
        pzt: panel_flutter_core::case::Pzt {
            enabled: false,
            ..case.pzt.clone()
        },
        ..case.clone()
    })?
    .critical_temperature()?;
    let rows = panel_flutter_core::analysis::patch_study(&case, max_columns)?;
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

/// The arguments of `model`.
#[derive(Args)]
pub(super) struct ModelArgs {
    #[command(flatten)]
    case: CaseArgs,
    /// Print JSON (the only format).
    #[arg(long)]
    json: bool,
}

pub(super) fn run_model(args: ModelArgs) -> Result<()> {
    let ModelArgs { case, json: _ } = args;
    let case = case.resolve()?;
    let built = BuiltCase::build(&case)?;
    // The stability scan of the linearised FL loop covers lambda-max's default range.
    let lambda_cr = panel_flutter_core::flutter::flutter_boundary(&built.modal, case.thermal.t0)?
        .map(|f| f.lambda_cr);
    let from = lambda_cr.unwrap_or(0.0);
    let stable_scan = panel_flutter_core::scan::ScanRange {
        from,
        to: panel_flutter_core::experiment::LMAX_SCAN_TO.max(from),
        resolution: panel_flutter_core::experiment::LMAX_RESOLUTION_OF_LAMBDA_CR
            * lambda_cr.unwrap_or(panel_flutter_core::experiment::LMAX_SCAN_TO),
        tolerance: panel_flutter_core::experiment::LMAX_TOLERANCE,
    };
    let report = panel_flutter_core::control::ModelReport::new(
        &built.modal,
        built.design.as_ref(),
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
            panel_flutter_core::observer::REPORT_SAMPLE_RATE_HZ
        };
        let lqr_gain = nalgebra::DMatrix::from_fn(
            report.lqr.gain.len(),
            report.lqr.gain.first().map_or(0, Vec::len),
            |i, j| report.lqr.gain[i][j],
        );
        let observer = panel_flutter_core::observer::ObserverReport::new(
            built.design_modal(),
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
