//! `study run` and `study merge`: a study as independent shards for a batch engine, and the
//! parts put back together (see `panel_flutter_core::study`).

use super::render::{explorer_study, view_controller, StudyFlags, ViewOptions};
use super::*;
use panel_flutter_core::explorer::{StudyControl, StudyKind, StudyProgress};
use panel_flutter_core::study::{
    self as st, Shard, StudyFile, StudyJob, StudyPart, StudySpec, PART_FORMAT, STUDY_FORMAT,
};

#[derive(Subcommand)]
pub(super) enum StudyCommand {
    /// Run a study whole, or one shard of it (--shard K/N), into a JSON file. A shard resumes
    /// from its own file when it was stopped, and is skipped when that file is complete.
    Run(Box<StudyRunArgs>),
    /// Merge the parts of one study (every shard, once) into the file an unsharded run writes.
    Merge(StudyMergeArgs),
}

/// What `study run` computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum StudyView {
    /// One of the explorer's views, as `render --view` draws it.
    Explorer(StudyKind),
    /// The full lambda_max scan (`lambda-max`), its grid split into blocks.
    LambdaMax,
    /// lambda_max against the basis size (`convergence --closed-loop`), a basis per unit.
    Convergence,
}

impl StudyView {
    const ALL: [StudyView; StudyKind::ALL.len() + 2] = {
        let mut all = [StudyView::LambdaMax; StudyKind::ALL.len() + 2];
        let mut i = 0;
        while i < StudyKind::ALL.len() {
            all[i] = StudyView::Explorer(StudyKind::ALL[i]);
            i += 1;
        }
        all[StudyKind::ALL.len()] = StudyView::LambdaMax;
        all[StudyKind::ALL.len() + 1] = StudyView::Convergence;
        all
    };
}

impl clap::ValueEnum for StudyView {
    fn value_variants<'a>() -> &'a [Self] {
        &StudyView::ALL
    }

    fn to_possible_value(&self) -> Option<clap::builder::PossibleValue> {
        use clap::builder::PossibleValue;
        Some(match self {
            StudyView::Explorer(kind) => PossibleValue::new(kind.name()),
            StudyView::LambdaMax => PossibleValue::new("lambda-max")
                .help("The full lambda_max scan (`lambda-max`), its grid split into blocks"),
            StudyView::Convergence => PossibleValue::new("convergence").help(
                "lambda_max against the basis size (`convergence --closed-loop`), a basis per unit",
            ),
        })
    }
}

#[derive(Args)]
pub(super) struct StudyRunArgs {
    #[command(flatten)]
    case: CaseArgs,
    /// bifurcation, loci, vmax, map, placement (the explorer's views, as `render --view`),
    /// lambda-max or convergence.
    #[arg(long, value_enum)]
    view: StudyView,
    /// Only shard K of N (K from 0 to N-1: SLURM_ARRAY_TASK_ID with --array=0-(N-1), or
    /// JOB_COMPLETION_INDEX); without it, the whole study.
    #[arg(long, value_name = "K/N")]
    shard: Option<String>,
    /// The JSON file: a part (with --shard) or the whole study.
    #[arg(long, value_name = "F.json")]
    out: Option<PathBuf>,
    /// Print the study's units and an estimate of the time per shard (from one unit, or one
    /// trial of the scan, run now) instead of running it; with --shard, for that many shards.
    #[arg(long)]
    dry_run: bool,
    /// With --dry-run: count the units only, without the calibration run (checks the flags).
    #[arg(long, requires = "dry_run")]
    count_only: bool,
    /// Replace --out when it holds another study (otherwise an error: nothing is overwritten).
    #[arg(long)]
    force: bool,
    #[command(flatten)]
    study: StudyFlags,
    /// none, lqr or fl (as `render --view`; lambda-max and convergence: default the case's,
    /// else lqr).
    #[arg(long)]
    controller: Option<String>,
    /// lambda-max and convergence: upper end of the scan (default 1500).
    #[arg(long)]
    lambda_to: Option<f64>,
    /// lambda-max and convergence: grid step in lambda (default 1 % of lambda_cr).
    #[arg(long)]
    resolution: Option<f64>,
    /// lambda-max and convergence: bisect each boundary to this fraction.
    #[arg(long)]
    tolerance: Option<f64>,
    /// lambda-max and convergence: switch-on phases per lambda (default 1 and 4).
    #[arg(long)]
    phases: Option<usize>,
    /// convergence: the basis selection (default coalescence).
    #[arg(long)]
    selection: Option<String>,
    /// convergence: basis sizes, increasing (default 8,12,16,24,32).
    #[arg(long)]
    counts: Option<String>,
}

#[derive(Args)]
pub(super) struct StudyMergeArgs {
    /// The parts (`study run --shard K/N`), every shard once, in any order.
    #[arg(required = true, value_name = "PART.json")]
    parts: Vec<PathBuf>,
    #[arg(long, value_name = "F.json")]
    out: PathBuf,
}

pub(super) fn run_study_command(command: StudyCommand) -> Result<()> {
    match command {
        StudyCommand::Run(args) => run(*args),
        StudyCommand::Merge(args) => merge(args),
    }
}

/// Reads a study's JSON file and its `format` (the value, still to be typed).
fn read_study_json(path: &Path, what: &str) -> Result<(Option<String>, serde_json::Value)> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read {what} {}", path.display()))?;
    let value: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))?;
    let format = value
        .get("format")
        .and_then(|f| f.as_str())
        .map(String::from);
    Ok((format, value))
}

/// Reads a whole study's file (`study run` unsharded, `study merge`).
pub(super) fn read_study_file(path: &Path) -> Result<StudyFile> {
    let (format, value) = read_study_json(path, "study file")?;
    match format.as_deref() {
        Some(STUDY_FORMAT) => {}
        Some(PART_FORMAT) => bail!(
            "{}: one shard's part; merge the parts first (panel-flutter study merge PARTS... --out F.json)",
            path.display()
        ),
        _ => bail!(
            "{}: not a panel-flutter study file (no \"format\": {STUDY_FORMAT:?})",
            path.display()
        ),
    }
    serde_json::from_value(value)
        .with_context(|| format!("{}: not a study of this version", path.display()))
}

fn read_part(path: &Path) -> Result<StudyPart> {
    let (format, value) = read_study_json(path, "part")?;
    if format.as_deref() != Some(PART_FORMAT) {
        bail!(
            "{}: not a study part (no \"format\": {PART_FORMAT:?}); parts come from study run --shard K/N",
            path.display()
        );
    }
    serde_json::from_value(value)
        .with_context(|| format!("{}: not a study part of this version", path.display()))
}

impl StudyRunArgs {
    /// The spec from the flags; a flag the chosen study does not use is an error.
    fn spec(&self) -> Result<StudySpec> {
        let view_flags = [
            ("--lambda", self.study.lambda.is_some()),
            ("--no-intervals", self.study.no_intervals),
            ("--v-max", self.study.v_max.is_some()),
            ("--t0-ratio", self.study.t0_ratio.is_some()),
            ("--ca", self.study.ca.is_some()),
        ];
        let scan_flags = [
            ("--lambda-to", self.lambda_to.is_some()),
            ("--resolution", self.resolution.is_some()),
            ("--tolerance", self.tolerance.is_some()),
            ("--phases", self.phases.is_some()),
        ];
        let convergence_flags = [
            ("--selection", self.selection.is_some()),
            ("--counts", self.counts.is_some()),
        ];
        let refuse = |flags: &[(&str, bool)], what: &str| -> Result<()> {
            match flags.iter().find(|(_, given)| *given) {
                Some((flag, _)) => bail!("{flag}: not a setting of {what}"),
                None => Ok(()),
            }
        };
        let explorer = |kind: StudyKind| -> Result<StudySpec> {
            refuse(
                &scan_flags,
                "the explorer views (it is one of lambda-max and convergence)",
            )?;
            refuse(
                &convergence_flags,
                "the explorer views (it is one of convergence)",
            )?;
            // The flag sets the case's controller too, so that --controller, --set and a
            // case file that name one controller give one spec (and one hash).
            let case = self
                .case
                .resolve_with_controller(self.controller.as_deref())?;
            let options = ViewOptions {
                lambda: self.study.lambda.clone(),
                duration_tau: self.study.duration_tau,
                intervals: !self.study.no_intervals,
                v_max: self.study.v_max.clone(),
                t0_ratio: self.study.t0_ratio.clone(),
                ca: self.study.ca,
                loops: "open,lqr".into(),
                complex_plane: false,
                controller: self.controller.clone(),
            };
            let controller = view_controller(&options, &case)?;
            let study = explorer_study(kind, &options, controller)?;
            Ok(StudySpec {
                case,
                job: StudyJob::View { study },
            })
        };
        let scan_case = || -> Result<(Case, st::ScanSettings)> {
            refuse(
                &view_flags,
                "lambda-max or convergence (it is one of the explorer views)",
            )?;
            if self.study.duration_tau != 150.0 {
                bail!("--duration-tau: a setting of --view bifurcation only");
            }
            let mut case = self
                .case
                .resolve_with_controller(self.controller.as_deref())?;
            if self.controller.is_none() && case.control.controller == ControllerKind::None {
                case.control.controller = ControllerKind::Lqr;
            }
            let default_phases = if self.view == StudyView::Convergence {
                super::analysis::CONVERGENCE_PHASES
            } else {
                1
            };
            let phases = self.phases.unwrap_or(default_phases);
            if phases == 0 {
                bail!("--phases = 0: expected an integer >= 1");
            }
            Ok((
                case,
                st::ScanSettings {
                    lambda_to: self.lambda_to.unwrap_or(experiment::LMAX_SCAN_TO),
                    resolution: self.resolution,
                    resolution_of_lambda_cr: experiment::LMAX_RESOLUTION_OF_LAMBDA_CR,
                    tolerance: self.tolerance.unwrap_or(experiment::LMAX_TOLERANCE),
                    phases,
                },
            ))
        };
        match self.view {
            StudyView::Explorer(kind) => explorer(kind),
            StudyView::LambdaMax => {
                refuse(&convergence_flags, "lambda-max (it is one of convergence)")?;
                let (case, scan) = scan_case()?;
                Ok(StudySpec {
                    case,
                    job: StudyJob::LambdaMax { scan },
                })
            }
            StudyView::Convergence => {
                let (case, scan) = scan_case()?;
                let selection = super::analysis::parse_selection(
                    self.selection.as_deref().unwrap_or("coalescence"),
                )?;
                let counts = super::analysis::parse_counts(
                    self.counts.as_deref().unwrap_or("8,12,16,24,32"),
                )?;
                Ok(StudySpec {
                    case,
                    job: StudyJob::Convergence {
                        selection,
                        counts,
                        scan,
                    },
                })
            }
        }
    }
}

fn run(args: StudyRunArgs) -> Result<()> {
    let spec = args.spec()?;
    st::check_spec(&spec)?;
    let shard = args.shard.as_deref().map(Shard::parse).transpose()?;
    if args.dry_run {
        return dry_run(&spec, shard.unwrap_or(Shard::WHOLE), !args.count_only);
    }
    let Some(out) = args.out.as_deref() else {
        bail!("--out: give the JSON file to write (or --dry-run to see the study's size)");
    };
    let bar = progress_bar(0, "study");
    let report = |p: StudyProgress| {
        if p.total > 0 {
            bar.set_length(p.total as u64);
            bar.set_position(p.done as u64);
        }
    };
    let control = StudyControl::reporting(&report);
    let hash = spec.hash();
    let Some(shard) = shard else {
        if out.exists() && !args.force {
            match read_study_file(out) {
                Ok(old) if old.is_current(&spec) => {
                    bar.finish_and_clear();
                    eprintln!("{}: already complete (study {hash}); nothing to do", out.display());
                    return Ok(());
                }
                Ok(old) if old.spec == spec => bail!(
                    "{}: holds this study as computed by {}, not by this program ({}), whose numbers need not agree; remove it, write elsewhere, or give --force",
                    out.display(),
                    if old.program.is_empty() {
                        "an earlier program (before 2026-12-24, which did not record itself)"
                    } else {
                        &old.program
                    },
                    st::program_version()
                ),
                Ok(old) => bail!(
                    "{}: holds study {}, not this one ({hash}); remove it, write elsewhere, or give --force",
                    out.display(),
                    old.spec_hash
                ),
                Err(e) => bail!("{e:#}; remove it, write elsewhere, or give --force"),
            }
        }
        let start = std::time::Instant::now();
        let file = st::run_unsharded(&spec, &control)?;
        bar.finish_and_clear();
        write_json(out, &file)?;
        eprintln!(
            "wrote {} ({} study {hash}, {:.1} s)",
            out.display(),
            spec.view_name(),
            start.elapsed().as_secs_f64()
        );
        return Ok(());
    };
    let resume = if out.exists() && !args.force {
        let old = read_part(out)
            .map_err(|e| anyhow::anyhow!("{e:#}; remove it, write elsewhere, or give --force"))?;
        if old.spec != spec || old.shard != shard {
            bail!(
                "{}: holds shard {}/{} of study {}, not shard {}/{} of this one ({hash}); remove it, write elsewhere, or give --force",
                out.display(),
                old.shard.index,
                old.shard.count,
                old.spec_hash,
                shard.index,
                shard.count
            );
        }
        if old.program != st::program_version() {
            bail!(
                "{}: computed by {}, not by this program ({}), whose numbers need not agree; remove it, write elsewhere, or give --force",
                out.display(),
                old.program,
                st::program_version()
            );
        }
        if old.complete {
            bar.finish_and_clear();
            eprintln!(
                "{}: shard {}/{} already complete (study {hash}); nothing to do",
                out.display(),
                shard.index,
                shard.count
            );
            return Ok(());
        }
        eprintln!(
            "{}: resuming shard {}/{} ({} of its units done)",
            out.display(),
            shard.index,
            shard.count,
            done_units(&old)
        );
        Some(old)
    } else {
        None
    };
    let part = st::run_shard(&spec, shard, resume, &control, &mut |part| {
        bar.set_length(part.units_owned.len() as u64);
        bar.set_position(done_units(part) as u64);
        write_json(out, part)
            .map_err(|e| panel_flutter_core::error::PanelError::Study(format!("{e:#}")))
    })?;
    bar.finish_and_clear();
    write_json(out, &part)?;
    eprintln!(
        "wrote {} (shard {}/{} of {} study {hash}: {} of {} units, {:.1} s)",
        out.display(),
        shard.index,
        shard.count,
        spec.view_name(),
        part.units_owned.len(),
        part.units_total,
        part.wall_s
    );
    Ok(())
}

/// Units (grid points of a scan) a part holds.
fn done_units(part: &StudyPart) -> usize {
    match &part.results {
        st::PartUnits::View { units } => units.len(),
        st::PartUnits::LambdaMax { blocks } => blocks.iter().map(|b| b.points.len()).sum(),
        st::PartUnits::Convergence { rows } => rows.len(),
    }
}

fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<()> {
    let mut text = serde_json::to_string_pretty(value)?;
    text.push('\n');
    write_atomically(path, text.as_bytes())
}

/// The study's size and a time per shard from one unit (or one trial of a scan) run now.
fn dry_run(spec: &StudySpec, shard: Shard, calibrate: bool) -> Result<()> {
    use panel_flutter_core::explorer::StudyPlan;
    let case = &spec.case;
    let start = std::time::Instant::now();
    let built = match &spec.job {
        StudyJob::Convergence { .. } => None,
        _ => Some(BuiltCase::build(case)?),
    };
    let build_s = start.elapsed().as_secs_f64();
    let (total, unit_name) = match (&spec.job, &built) {
        (StudyJob::Convergence { counts, .. }, _) => (counts.len(), "bases"),
        (StudyJob::LambdaMax { .. }, Some(b)) => {
            (st::shard_units(b, spec, Shard::WHOLE)?.0, "grid points")
        }
        (_, Some(b)) => (st::shard_units(b, spec, Shard::WHOLE)?.0, "units"),
        _ => bail!("internal: no model for the dry run"),
    };
    let per_shard = total.div_ceil(shard.count);
    println!(
        "{} study {}: {total} {unit_name}; {} shard(s): at most {per_shard} each",
        spec.view_name(),
        spec.hash(),
        shard.count
    );
    if !calibrate {
        return Ok(());
    }
    let control = StudyControl::silent();
    match (&spec.job, &built) {
        (StudyJob::View { study }, Some(built)) => {
            let plan = StudyPlan::new(built, case, study)?;
            let Some(&unit) = st::shard_units(built, spec, shard)?.1.first() else {
                println!(
                    "shard {}/{} owns no units: nothing to estimate",
                    shard.index, shard.count
                );
                return Ok(());
            };
            let t = std::time::Instant::now();
            plan.run_unit(unit, &control, &|_, _| {})?;
            let unit_s = t.elapsed().as_secs_f64();
            println!(
                "calibration: unit {unit} took {unit_s:.2} s (model built in {build_s:.2} s); estimate {:.0} s per shard ({per_shard} units x {unit_s:.2} s; units differ in cost, so take it as a guide)",
                build_s + per_shard as f64 * unit_s
            );
        }
        (StudyJob::LambdaMax { scan }, Some(built)) => {
            let options = scan.options();
            let run = case.run_spec();
            let (_, range) = experiment::lambda_max_range(built, &run, &options)?;
            // The middle of this shard's block: a trial there, its neighbour after it, and the
            // bisection between them when they differ. A trial that is decided early (far
            // above lambda_max) is cheaper than one near it, so the middle is a fair sample.
            let (_, owned) = st::shard_units(built, spec, shard)?;
            let grid_len = range.grid().len();
            let mid = owned.get(owned.len() / 2).copied().unwrap_or(0);
            let t = std::time::Instant::now();
            let block = experiment::lambda_max_block(
                built,
                &run,
                &options,
                mid..mid + 1,
                &RunControl::silent(),
            )?;
            let seconds = t.elapsed().as_secs_f64();
            let trials = 1
                + usize::from(mid + 1 < grid_len)
                + block
                    .boundaries
                    .iter()
                    .map(|b| b.trials.len())
                    .sum::<usize>();
            let trial_s = seconds / trials as f64;
            let bisection = (range.resolution / (range.tolerance * range.from))
                .log2()
                .ceil()
                .max(0.0);
            println!(
                "calibration: {trials} trial(s) at lambda {:.1} took {seconds:.2} s ({trial_s:.3} s each); estimate {:.1} s per shard ({} grid points x {trial_s:.3} s), plus about {bisection:.0} trials for each boundary of the suppressible intervals in the shard",
                block.points.first().map_or(range.to, |p| p.lambda),
                build_s + (per_shard + 1) as f64 * trial_s,
                per_shard + 1
            );
        }
        (StudyJob::Convergence { counts, .. }, _) => {
            println!(
                "each unit is a full lambda_max scan in one basis ({}); its cost grows steeply with the basis: `panel-flutter study run --view lambda-max --set modes.count=N --dry-run` estimates one",
                counts.iter().map(|c| c.to_string()).collect::<Vec<_>>().join(", ")
            );
        }
        _ => bail!("internal: no model for the dry run"),
    }
    Ok(())
}

fn merge(args: StudyMergeArgs) -> Result<()> {
    let same_file = |a: &Path, b: &Path| match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => a == b,
    };
    if let Some(part) = args.parts.iter().find(|p| same_file(p, &args.out)) {
        bail!(
            "--out {}: that is one of the parts ({}); the merged study goes to a file of its own",
            args.out.display(),
            part.display()
        );
    }
    let parts: Vec<(String, StudyPart)> = args
        .parts
        .iter()
        .map(|p| Ok((p.display().to_string(), read_part(p)?)))
        .collect::<Result<_>>()?;
    let file = st::merge(&parts)?;
    write_json(&args.out, &file)?;
    eprintln!(
        "wrote {} ({} study {}, merged from {} parts)",
        args.out.display(),
        file.spec.view_name(),
        file.spec_hash,
        parts.len()
    );
    Ok(())
}
