//! The time-domain experiments: `simulate`, `lambda-max`, `compare`, `integrators`, `bifurcation`, `attractor`.

use super::*;

/// The arguments of `lambda-max`.
#[derive(Args)]
pub(super) struct LambdaMaxArgs {
    #[command(flatten)]
    case: CaseArgs,
    /// lqr or fl (default: the case's control.controller, else lqr).
    #[arg(long)]
    controller: Option<String>,
    /// Upper end of the scan.
    #[arg(long, default_value_t = panel_flutter_core::experiment::LMAX_SCAN_TO)]
    lambda_to: f64,
    /// Grid step of the scan in lambda (default: 1 % of lambda_cr).
    #[arg(long)]
    resolution: Option<f64>,
    /// Bisect each boundary until its bracket is narrower than this fraction of it.
    #[arg(long, default_value_t = panel_flutter_core::experiment::LMAX_TOLERANCE)]
    tolerance: f64,
    /// Switch-on phases per lambda (spread over one limit-cycle period); a lambda counts as
    /// suppressed when every phase is.
    #[arg(long, default_value_t = 1)]
    phases: usize,
    /// Digital controller: sample-and-hold at this rate (Hz); 0 = continuous.
    #[arg(long)]
    sample_rate_hz: Option<f64>,
    /// Stop at the first lambda above lambda_cr that is not suppressed: lambda_max alone,
    /// without the suppressible intervals further up (as the app searches it).
    #[arg(long)]
    first_interval: bool,
    #[arg(long)]
    json: bool,
}

pub(super) fn run_lambda_max(args: LambdaMaxArgs) -> Result<()> {
    let LambdaMaxArgs {
        case,
        controller,
        lambda_to,
        resolution,
        tolerance,
        phases,
        sample_rate_hz,
        first_interval,
        json,
    } = args;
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
        first_interval_only: first_interval,
        ..Default::default()
    };
    let bar = indicatif::ProgressBar::new_spinner();
    let report = |t: experiment::TrialPoint| {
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
    };
    let mut result = experiment::lambda_max(
        &built,
        &case.run_spec(),
        &options,
        &RunControl::reporting(&report),
    )?;
    bar.finish_and_clear();
    result
        .warnings
        .extend(closed_loop_basis_warning(&built.model, result.lambda_cr)?);
    if json {
        println!("{}", serde_json::to_string_pretty(&result)?);
    } else {
        print_lambda_max(&result);
    }
    Ok(())
}

/// The arguments of `compare`.
#[derive(Args)]
pub(super) struct CompareArgs {
    #[command(flatten)]
    case: CaseArgs,
    /// lambda of the experiment (default: the case's aero.lambda).
    #[arg(long)]
    lambda: Option<f64>,
    /// Switch-on phases spread over one limit-cycle period.
    #[arg(long, default_value_t = panel_flutter_core::experiment::DEFAULT_PHASES)]
    phases: usize,
    /// Digital controller: sample-and-hold at this rate (Hz); 0 = continuous.
    #[arg(long)]
    sample_rate_hz: Option<f64>,
    #[arg(long)]
    json: bool,
}

pub(super) fn run_compare(args: CompareArgs) -> Result<()> {
    let CompareArgs {
        case,
        lambda,
        phases,
        sample_rate_hz,
        json,
    } = args;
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
        for w in &result.warnings {
            println!("warning: {w}");
        }
    }
    Ok(())
}

/// The arguments of `integrators`.
#[derive(Args)]
pub(super) struct IntegratorsArgs {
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
}

pub(super) fn run_integrators(args: IntegratorsArgs) -> Result<()> {
    let IntegratorsArgs {
        case,
        duration_tau,
        target,
        json,
    } = args;
    let case = case.resolve()?;
    if !(duration_tau.is_finite() && duration_tau > 0.0) {
        bail!("--duration-tau = {duration_tau}: expected a finite number > 0");
    }
    let result = panel_flutter_core::integrators::compare_integrators(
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

/// The arguments of `simulate`.
#[derive(Args)]
pub(super) struct SimulateArgs {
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
}

pub(super) fn run_simulate(args: SimulateArgs) -> Result<()> {
    let SimulateArgs {
        case,
        duration_tau,
        controller,
        switch_on_tau,
        sample_rate_hz,
        csv,
        csv_every,
        json,
        rrd,
    } = args;
    let case = case.resolve_with(controller.as_deref(), sample_rate_hz)?;
    note_model_assumptions(&case);
    let switch_on_tau =
        switch_on_tau.or((case.control.switch_on_tau > 0.0).then_some(case.control.switch_on_tau));
    if switch_on_tau.is_some() && case.control.controller == ControllerKind::None {
        bail!("--switch-on-tau needs a controller (--controller lqr or fl)");
    }
    let built = BuiltCase::build(&case)?;
    let mut sim = experiment::simulation_for(&built, &case.run_spec())?;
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
        Some(path) => Some(panel_flutter_record::RunRecorder::create(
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
                    .map_err(|source| panel_flutter_core::PanelError::Io {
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
            panel_flutter_record::RERUN_VERSION
        );
    }
    if let (Some(f), Some(path)) = (csv_file, csv.as_ref()) {
        f.finish()?;
        eprintln!("wrote {rows_written} rows to {}", path.display());
    }
    summary.controller = case.control.controller.name().to_string();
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

/// The arguments of `bifurcation`.
#[derive(Args)]
pub(super) struct BifurcationArgs {
    #[command(flatten)]
    case: CaseArgs,
    /// START:STOP:STEP
    #[arg(long, default_value = "0:1200:20")]
    lambda: String,
    /// Length of each run in tau.
    #[arg(long, default_value_t = 150.0)]
    duration_tau: f64,
    /// none (the default), lqr or fl: whose branches (the controller's, continued up from rest
    /// and down from the open-loop limit cycle).
    #[arg(long)]
    controller: Option<String>,
    #[arg(long)]
    csv: Option<PathBuf>,
    #[arg(long)]
    json: bool,
}

/// The bifurcation diagram: the explorer's study (`render --view bifurcation`), continued up
/// from rest and down from the limit cycle, without the suppressible intervals.
pub(super) fn run_bifurcation(args: BifurcationArgs) -> Result<()> {
    use panel_flutter_core::explorer::{self as ex, Direction, Study, StudyResult};
    let BifurcationArgs {
        case,
        lambda,
        duration_tau,
        controller,
        csv,
        json,
    } = args;
    let case = case.resolve()?;
    let (from, to, step) = super::render::parse_grid("--lambda", &lambda)?;
    let controller = controller
        .as_deref()
        .map(parse_controller)
        .transpose()?
        .unwrap_or(ControllerKind::None);
    let study = Study::Bifurcation(ex::BifurcationSpec {
        lambda_from: from,
        lambda_to: to,
        lambda_step: step,
        duration_tau,
        controllers: vec![controller],
        intervals: false,
    });
    let built = BuiltCase::build(&case)?;
    let bar = indicatif::ProgressBar::new_spinner();
    let report = |p: ex::StudyProgress| {
        bar.set_message(format!("bifurcation {}/{}", p.done, p.total));
        bar.tick();
    };
    let control = ex::StudyControl::reporting(&report);
    let result = ex::run_study_on(&built, &case, &study, &control)?;
    bar.finish_and_clear();
    let StudyResult::Bifurcation(diagram) = &result else {
        bail!("the bifurcation study returned another view");
    };
    if let Some(path) = csv {
        write_atomically(&path, result.to_csv().as_bytes())?;
        eprintln!("wrote {} to {}", diagram.title, path.display());
    }
    if json {
        println!("{}", serde_json::to_string_pretty(diagram)?);
        return Ok(());
    }
    println!("{}", diagram.title);
    for branch in &diagram.branches {
        println!(
            "{} {}:",
            branch.controller.name(),
            match branch.direction {
                Direction::Up => "up from rest",
                Direction::Down => "down from the limit cycle",
            }
        );
        println!(
            "{:>10} {:>14} {:>14} {:>8}",
            "lambda", "W_max/h", "omega/omega0", "settled"
        );
        for p in &branch.points {
            println!(
                "{:>10.2} {:>14.5} {:>14} {:>8}{}{}",
                p.lambda,
                p.amplitude_w_over_h,
                opt(p.omega_over_omega0, 3),
                p.settled,
                if p.diverged { "  diverged" } else { "" },
                if branch.jumps.contains(&p.lambda) {
                    "  jump"
                } else {
                    ""
                }
            );
        }
    }
    let both = diagram.coexisting(controller);
    if !both.is_empty() {
        println!("two branches coexist at lambda {both:?}");
    }
    Ok(())
}

/// The arguments of `attractor`.
#[derive(Args)]
pub(super) struct AttractorArgs {
    #[command(flatten)]
    case: CaseArgs,
    /// START:STOP:STEP of lambda.
    #[arg(long, default_value = "300:1500:100")]
    lambda: String,
    /// none, lqr or fl (default: the case's control.controller): with a controller, the motion
    /// of the closed loop switched on at --transient-tau, measured from
    /// --closed-loop-settle-tau later.
    #[arg(long)]
    controller: Option<String>,
    /// Open loop up to this tau (the note's switch-on instant).
    #[arg(long, default_value_t = panel_flutter_core::experiment::LMAX_SETTLE_TAU)]
    transient_tau: f64,
    /// With a controller: closed loop for this long before the measurement.
    #[arg(long, default_value_t = 20.0)]
    closed_loop_settle_tau: f64,
    /// Length of the measurement in tau.
    #[arg(long, default_value_t = 100.0)]
    window_tau: f64,
    #[arg(long)]
    csv: Option<PathBuf>,
    #[arg(long)]
    json: bool,
}

/// Lambdas from a START:STOP:STEP grid of `flag`, checked.
fn lambda_grid(flag: &str, text: &str) -> Result<Vec<f64>> {
    let (from, to, step) = super::render::parse_grid(flag, text)?;
    if !(from.is_finite() && from >= 0.0 && to.is_finite() && to >= from) {
        bail!("{flag} = {text:?}: START and STOP must be finite, 0 <= START <= STOP");
    }
    if !(step.is_finite() && step > 0.0) {
        bail!("{flag} = {text:?}: STEP must be a finite number > 0");
    }
    let steps = ((to - from) / step + 1e-9).floor();
    if steps.is_nan() || steps >= 2000.0 {
        bail!("{flag} = {text:?}: {} lambdas; at most 2000", steps + 1.0);
    }
    let count = steps as usize + 1;
    Ok((0..count).map(|i| from + i as f64 * step).collect())
}

/// The motion after the transient against lambda, open loop or closed by the case's
/// controller: at rest, settling, periodic, modulated or chaotic, with the largest Lyapunov
/// exponent.
pub(super) fn run_attractor(args: AttractorArgs) -> Result<()> {
    use panel_flutter_core::attractor::{characterise_each, AttractorOptions};
    let AttractorArgs {
        case,
        lambda,
        controller,
        transient_tau,
        closed_loop_settle_tau,
        window_tau,
        csv,
        json,
    } = args;
    let case = case.resolve_with_controller(controller.as_deref())?;
    case.validate()?;
    let lambdas = lambda_grid("--lambda", &lambda)?;
    let options = AttractorOptions {
        transient_tau,
        closed_loop_settle_tau,
        window_tau,
        ..AttractorOptions::default()
    };
    options.validate()?;
    let built = BuiltCase::build(&case)?;
    let started = std::time::Instant::now();
    let bar = super::progress_bar(lambdas.len() as u64, "lambdas");
    let report = |a: panel_flutter_core::attractor::Attractor| {
        bar.set_message(format!("lambda {:.1}: {}", a.lambda, a.character.name()));
        bar.inc(1);
    };
    let rows = characterise_each(
        &built,
        &case.run_spec(),
        &lambdas,
        &options,
        &RunControl::reporting(&report),
    )?;
    bar.finish_and_clear();
    let wall_s = started.elapsed().as_secs_f64();
    if let Some(path) = csv {
        let mut text = format!(
            "# {}, controller {}: the motion after the transient (attractor)\nlambda,character,lyapunov_exponent_per_tau,lyapunov_exponent_per_s,envelope_min_w_over_h,envelope_max_w_over_h,peak_min_w_over_h,peak_max_w_over_h,diverged\n",
            panel_flutter_core::explorer::case_title(&case),
            case.control.controller.name()
        );
        let num = |v: Option<f64>| {
            v.filter(|x| x.is_finite())
                .map_or(String::new(), |x| format!("{x}"))
        };
        for r in &rows {
            text.push_str(&format!(
                "{},{},{},{},{},{},{},{},{}\n",
                r.lambda,
                r.character.key(),
                num(r.lyapunov_exponent_per_tau),
                num(r.lyapunov_exponent_per_s),
                num(Some(r.envelope_w_over_h[0])),
                num(Some(r.envelope_w_over_h[1])),
                num(Some(r.peaks_w_over_h[0])),
                num(Some(r.peaks_w_over_h[1])),
                r.diverged
                    .as_deref()
                    .unwrap_or("")
                    .replace([',', '\n'], ";"),
            ));
        }
        write_atomically(&path, text.as_bytes())?;
        eprintln!("wrote {} lambdas to {}", rows.len(), path.display());
    }
    if json {
        let out = serde_json::json!({
            "case": case.name,
            "controller": case.control.controller.name(),
            "modes": case.modes.count,
            "selection": case.modes.selection,
            "options": options,
            "rows": rows,
            "wall_s": wall_s,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    let phase = if case.control.controller == ControllerKind::None {
        format!("open loop from tau {transient_tau}")
    } else {
        format!(
            "{} switched on at tau {transient_tau}, from tau {}",
            case.control.controller.name(),
            transient_tau + closed_loop_settle_tau
        )
    };
    println!(
        "{} ({} modes), {phase} for {window_tau} tau: largest Lyapunov exponent (per tau), envelope = peak |w/h| per {} tau",
        case.name,
        case.modes.count,
        panel_flutter_core::attractor::ENVELOPE_WINDOW_TAU
    );
    println!(
        "{:>10} {:>10} {:>12} {:>18} {:>18}",
        "lambda", "motion", "exponent", "envelope W/h", "peaks w/h"
    );
    let pair = |p: [f64; 2]| {
        if p[0].is_finite() {
            format!("{:.3}-{:.3}", p[0], p[1])
        } else {
            "-".into()
        }
    };
    for r in &rows {
        println!(
            "{:>10.1} {:>10} {:>12} {:>18} {:>18}{}",
            r.lambda,
            r.character.name(),
            opt(r.lyapunov_exponent_per_tau, 4),
            pair(r.envelope_w_over_h),
            pair(r.peaks_w_over_h),
            r.diverged
                .as_deref()
                .map_or(String::new(), |d| format!("  ({d})"))
        );
    }
    println!("{} lambdas in {wall_s:.1} s", rows.len());
    Ok(())
}
