//! Studies split into shards for a batch engine (a Slurm job array, a Kubernetes indexed job):
//! a [`StudySpec`] names the case and what to compute; shard K of N runs its share of the
//! study's independent units and writes a [`StudyPart`]; [`merge`] checks the parts and
//! assembles the [`StudyOutcome`], bit for bit the one an unsharded run gives
//! ([`run_unsharded`], the code path the app and `render --view` use).
//!
//! The units: an explorer view's (`explorer::StudyPlan`: sweeps, loci steps, map cells, V_max
//! points, patch candidates), taken in turn K, K + N, K + 2N, ... so that the coarse-to-fine
//! order spreads the cost; the full lambda_max scan's grid points, in contiguous blocks
//! (`scan::scan_block`, each boundary bisected by the block that holds its left point); the
//! rows of the closed-loop convergence table, one basis each.

use serde::{Deserialize, Serialize};

use crate::analysis::BuiltCase;
use crate::case::{Case, ModeSelection};
use crate::closed_loop_convergence::{
    check_counts, closed_loop_convergence, convergence_row, convergence_table,
    ClosedLoopConvergence, ConvergenceProgress, ConvergenceRow,
};
use crate::error::{PanelError, Result};
use crate::experiment::{
    lambda_max, lambda_max_block, lambda_max_from_scan, lambda_max_range, LambdaMax,
    LambdaMaxOptions, TrialPoint,
};
use crate::explorer::{run_study_on, Study, StudyControl, StudyPlan, StudyResult, UnitResult};
use crate::scan::{assemble_scan, ScanBlock};

/// The `format` field of a shard's file.
pub const PART_FORMAT: &str = "panel-flutter study part";
/// The `format` field of a whole study's file (`study run` unsharded, `study merge`).
pub const STUDY_FORMAT: &str = "panel-flutter study";
/// Bumped when the files change shape; parts of another version do not merge.
pub const FORMAT_VERSION: u32 = 1;

/// Changed whenever a change of the program changes what a study computes: an outcome, a
/// number it reports, or a count (2026-12-22: lambda_max's trials stop once they have failed,
/// so a failed trial's force evaluations and peak voltage cover the closed loop up to there;
/// 2026-12-24.2: RK4's closed loop keeps the open loop's step where its least-damped root
/// decays fast enough; 2026-12-24, its fastest-root rule of a few hours, is refused too).
/// Parts computed before and after do not merge, and a shard does not resume across it.
pub const RESULTS_REVISION: &str = "2026-12-24.2";

/// This program's version and its results' revision, as parts record it.
pub fn program_version() -> String {
    format!(
        "panel-flutter {} (results {RESULTS_REVISION})",
        env!("CARGO_PKG_VERSION")
    )
}

/// Grid points a lambda_max shard runs between two checkpoints (at least two per thread). Each block also evaluates the
/// point after its last (to see a boundary there), so larger blocks waste less.
const LAMBDA_MAX_CHECKPOINT_POINTS: usize = 16;

/// Everything a study needs, on any machine: the case and what to compute on it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StudySpec {
    pub case: Case,
    pub job: StudyJob,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "job", rename_all = "snake_case")]
pub enum StudyJob {
    /// An explorer view (what `render --view` draws).
    View { study: Study },
    /// The full lambda_max scan of the case's controller (`lambda-max`).
    LambdaMax { scan: ScanSettings },
    /// lambda_max against the basis size (`convergence --closed-loop`).
    Convergence {
        selection: ModeSelection,
        counts: Vec<usize>,
        scan: ScanSettings,
    },
}

/// The settings of a full lambda_max scan (see `experiment::LambdaMaxOptions`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScanSettings {
    pub lambda_to: f64,
    /// Grid step in lambda; None: `resolution_of_lambda_cr` x lambda_cr.
    pub resolution: Option<f64>,
    pub resolution_of_lambda_cr: f64,
    pub tolerance: f64,
    pub phases: usize,
}

impl ScanSettings {
    pub fn options(&self) -> LambdaMaxOptions {
        LambdaMaxOptions {
            lambda_to: self.lambda_to,
            resolution: self.resolution,
            resolution_of_lambda_cr: self.resolution_of_lambda_cr,
            tolerance: self.tolerance,
            phases: self.phases,
            first_interval_only: false,
        }
    }
}

impl StudySpec {
    /// A short fingerprint of the spec (FNV-1a of its JSON): parts of one study share it.
    pub fn hash(&self) -> String {
        let text = serde_json::to_string(self).unwrap_or_default();
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for byte in text.bytes() {
            h ^= u64::from(byte);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
        format!("{h:016x}")
    }

    /// The job's name as the command line writes it.
    pub fn view_name(&self) -> &'static str {
        match &self.job {
            StudyJob::View { study } => study.kind().map_or("lambda-readout", |k| k.name()),
            StudyJob::LambdaMax { .. } => "lambda-max",
            StudyJob::Convergence { .. } => "convergence",
        }
    }
}

/// Shard `index` of `count` (`--shard K/N`, K from 0: `SLURM_ARRAY_TASK_ID`,
/// `JOB_COMPLETION_INDEX`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    pub const WHOLE: Shard = Shard { index: 0, count: 1 };

    /// "K/N" with 0 <= K < N.
    pub fn parse(text: &str) -> Result<Shard> {
        let bad = || {
            PanelError::field(
                "--shard",
                format!("{text:?}"),
                "K/N with whole numbers 0 <= K < N, like 0/3 (K is the array task id)",
            )
        };
        let (k, n) = text.split_once('/').ok_or_else(bad)?;
        let index: usize = k.trim().parse().map_err(|_| bad())?;
        let count: usize = n.trim().parse().map_err(|_| bad())?;
        if count == 0 || index >= count {
            return Err(PanelError::field(
                "--shard",
                format!("{text:?}"),
                format!("K/N with 0 <= K < N: shard {index} does not exist in {count}"),
            ));
        }
        Ok(Shard { index, count })
    }

    /// The units of a strided split: index, index + count, ...
    fn strided(&self, total: usize) -> Vec<usize> {
        (self.index..total).step_by(self.count).collect()
    }

    /// The contiguous block of `total` items this shard owns.
    fn block(&self, total: usize) -> std::ops::Range<usize> {
        (self.index * total / self.count)..((self.index + 1) * total / self.count)
    }
}

/// What one shard computed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum PartUnits {
    /// (unit index, result) of an explorer view.
    View { units: Vec<(usize, UnitResult)> },
    /// Contiguous blocks of the scan's grid, in order.
    LambdaMax { blocks: Vec<ScanBlock<TrialPoint>> },
    /// (row index, row) of the convergence table.
    Convergence { rows: Vec<(usize, ConvergenceRow)> },
}

/// One shard's file: its spec (whole, so that any part can be checked and merged alone), what
/// it computed, and whether it finished.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StudyPart {
    pub format: String,
    pub version: u32,
    /// The program that computed it (`CARGO_PKG_VERSION`): parts of different versions do not
    /// merge, since their numbers need not agree.
    pub program: String,
    pub spec_hash: String,
    pub shard: Shard,
    /// The study's units in all (of every shard).
    pub units_total: usize,
    /// The units this shard owns.
    pub units_owned: Vec<usize>,
    /// False while the shard runs (a checkpoint): a resubmission resumes it.
    pub complete: bool,
    pub spec: StudySpec,
    pub results: PartUnits,
    /// Wall time of this shard's runs so far, s (not part of the merged result).
    pub wall_s: f64,
}

/// A whole study's answer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum StudyOutcome {
    View(StudyResult),
    LambdaMax(LambdaMax),
    Convergence(ClosedLoopConvergence),
}

/// A whole study's file: what `study run` writes unsharded and `study merge` from the parts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StudyFile {
    pub format: String,
    pub version: u32,
    pub spec_hash: String,
    pub spec: StudySpec,
    /// The program and results revision that computed it ([`program_version`]; empty in
    /// files written before 2026-12-24, which did not record it).
    #[serde(default)]
    pub program: String,
    pub outcome: StudyOutcome,
}

impl StudyFile {
    fn new(spec: &StudySpec, program: String, outcome: StudyOutcome) -> StudyFile {
        StudyFile {
            format: STUDY_FORMAT.into(),
            version: FORMAT_VERSION,
            spec_hash: spec.hash(),
            spec: spec.clone(),
            program,
            outcome,
        }
    }

    /// Whether this file is `spec`'s study as this program computes it, so that running it
    /// again would write the same file.
    pub fn is_current(&self, spec: &StudySpec) -> bool {
        self.spec == *spec && self.spec_hash == spec.hash() && self.program == program_version()
    }
}

/// The study's units in all and, for `shard`, the ones it owns.
pub fn shard_units(
    built: &BuiltCase,
    spec: &StudySpec,
    shard: Shard,
) -> Result<(usize, Vec<usize>)> {
    let total = match &spec.job {
        StudyJob::View { study } => StudyPlan::new(built, &spec.case, study)?.unit_count(),
        StudyJob::LambdaMax { scan } => {
            built.check_case(&spec.case)?;
            let (_, range) = lambda_max_range(built, &spec.case.run_spec(), &scan.options())?;
            range.grid().len()
        }
        StudyJob::Convergence { counts, .. } => counts.len(),
    };
    check_shard_count(shard, total)?;
    let owned = match &spec.job {
        StudyJob::LambdaMax { .. } => shard.block(total).collect(),
        _ => shard.strided(total),
    };
    Ok((total, owned))
}

/// More shards than units would leave some with nothing to do.
fn check_shard_count(shard: Shard, total: usize) -> Result<()> {
    if shard.count > total.max(1) {
        return Err(PanelError::field(
            "--shard",
            format!("{}/{}", shard.index, shard.count),
            format!(
                "at most {} shards: the study has {total} units",
                total.max(1)
            ),
        ));
    }
    Ok(())
}

/// Checks a spec before it runs anywhere: the case, the job's settings.
pub fn check_spec(spec: &StudySpec) -> Result<()> {
    spec.case.validate()?;
    match &spec.job {
        StudyJob::View { .. } => Ok(()),
        StudyJob::LambdaMax { scan } | StudyJob::Convergence { scan, .. } => {
            if spec.case.control.controller == crate::case::ControllerKind::None {
                return Err(PanelError::field(
                    "control.controller",
                    "none",
                    "lqr or fl for a lambda_max scan",
                ));
            }
            if scan.phases == 0 {
                return Err(PanelError::field("--phases", 0, "an integer >= 1"));
            }
            if let StudyJob::Convergence { counts, .. } = &spec.job {
                check_counts(counts)?;
            }
            Ok(())
        }
    }
}

/// The whole study in one piece, by the code path the app, `render --view`, `lambda-max` and
/// `convergence --closed-loop` use: what a sharded run must reproduce.
pub fn run_unsharded(spec: &StudySpec, control: &StudyControl) -> Result<StudyFile> {
    check_spec(spec)?;
    let case = &spec.case;
    let outcome = match &spec.job {
        StudyJob::View { study } => {
            let built = BuiltCase::build(case)?;
            StudyOutcome::View(run_study_on(&built, case, study, control)?)
        }
        StudyJob::LambdaMax { scan } => {
            let built = BuiltCase::build(case)?;
            let options = scan.options();
            let mut result =
                lambda_max(&built, &case.run_spec(), &options, &control.nested(&|_| {}))?;
            add_basis_warning(&built, &mut result)?;
            StudyOutcome::LambdaMax(result)
        }
        StudyJob::Convergence {
            selection,
            counts,
            scan,
        } => {
            let options = scan.options();
            StudyOutcome::Convergence(closed_loop_convergence(
                case,
                *selection,
                counts,
                &options,
                &control.nested(&|_| {}),
            )?)
        }
    };
    Ok(StudyFile::new(spec, program_version(), outcome))
}

/// The closed-loop basis warning that `lambda-max` adds to its answer.
fn add_basis_warning(built: &BuiltCase, result: &mut LambdaMax) -> Result<()> {
    result
        .warnings
        .extend(crate::analysis::closed_loop_basis_warning(
            &built.model,
            result.lambda_cr,
        )?);
    Ok(())
}

/// Runs shard `shard` of `spec`. `resume` is this shard's earlier file, if any: its units are
/// kept and only the missing ones run (a complete one is returned as it is). `checkpoint`
/// hears the part after every unit (or block of the scan), so that a killed shard resumes.
pub fn run_shard(
    spec: &StudySpec,
    shard: Shard,
    resume: Option<StudyPart>,
    control: &StudyControl,
    checkpoint: &mut dyn FnMut(&StudyPart) -> Result<()>,
) -> Result<StudyPart> {
    check_spec(spec)?;
    let case = &spec.case;
    let hash = spec.hash();
    if let Some(old) = &resume {
        // The program first: another revision may read the same spec with other defaults,
        // so that its hash no longer matches.
        if old.program != program_version() {
            return Err(PanelError::Study(format!(
                "the existing file was computed by {}, not by this program ({}), whose numbers need not agree: remove it or write elsewhere",
                old.program,
                program_version()
            )));
        }
        if old.spec_hash != hash || old.spec != *spec || old.shard != shard {
            return Err(PanelError::Study(format!(
                "the existing file holds shard {}/{} of study {}, not shard {}/{} of study {hash}: remove it or write elsewhere",
                old.shard.index, old.shard.count, old.spec_hash, shard.index, shard.count
            )));
        }
        if old.complete {
            return Ok(old.clone());
        }
    }
    let start = web_time::Instant::now();
    let earlier_wall_s = resume.as_ref().map_or(0.0, |p| p.wall_s);
    // Convergence rows build their own bases.
    let built = match &spec.job {
        StudyJob::Convergence { .. } => None,
        _ => Some(BuiltCase::build(case)?),
    };
    let (units_total, units_owned) = match (&built, &spec.job) {
        (Some(b), _) => shard_units(b, spec, shard)?,
        (None, StudyJob::Convergence { counts, .. }) => {
            check_shard_count(shard, counts.len())?;
            (counts.len(), shard.strided(counts.len()))
        }
        (None, _) => {
            return Err(PanelError::Study(
                "internal: no model built for the study".into(),
            ))
        }
    };
    let empty = match &spec.job {
        StudyJob::View { .. } => PartUnits::View { units: Vec::new() },
        StudyJob::LambdaMax { .. } => PartUnits::LambdaMax { blocks: Vec::new() },
        StudyJob::Convergence { .. } => PartUnits::Convergence { rows: Vec::new() },
    };
    let mut part = StudyPart {
        format: PART_FORMAT.into(),
        version: FORMAT_VERSION,
        program: program_version(),
        spec_hash: hash,
        shard,
        units_total,
        units_owned: units_owned.clone(),
        complete: false,
        spec: spec.clone(),
        results: resume.map_or(empty, |p| p.results),
        wall_s: earlier_wall_s,
    };
    let wall = |part: &mut StudyPart| {
        part.wall_s = earlier_wall_s + start.elapsed().as_secs_f64();
    };
    match (&spec.job, built.as_ref()) {
        (StudyJob::View { study }, Some(built)) => {
            let plan = StudyPlan::new(built, case, study)?;
            for &index in &units_owned {
                let PartUnits::View { units } = &part.results else {
                    return Err(PanelError::Study("a part of another kind of study".into()));
                };
                if units.iter().any(|(i, _)| *i == index) {
                    continue;
                }
                control.check_cancelled()?;
                let unit = plan.run_unit(index, control, &|_, _| {})?;
                if let PartUnits::View { units } = &mut part.results {
                    units.push((index, unit));
                }
                wall(&mut part);
                checkpoint(&part)?;
            }
        }
        (StudyJob::LambdaMax { scan }, Some(built)) => {
            let options = scan.options();
            let run = case.run_spec();
            let owned =
                units_owned.first().copied().unwrap_or(0)..units_owned.last().map_or(0, |l| l + 1);
            let mut next = owned.start;
            if let PartUnits::LambdaMax { blocks } = &part.results {
                if let Some(last) = blocks.last() {
                    next = last.first + last.points.len();
                }
            }
            while next < owned.end {
                control.check_cancelled()?;
                let points = LAMBDA_MAX_CHECKPOINT_POINTS.max(2 * crate::scan::worker_count());
                let end = (next + points).min(owned.end);
                let block =
                    lambda_max_block(built, &run, &options, next..end, &control.nested(&|_| {}))?;
                if let PartUnits::LambdaMax { blocks } = &mut part.results {
                    blocks.push(block);
                }
                next = end;
                wall(&mut part);
                checkpoint(&part)?;
            }
        }
        (
            StudyJob::Convergence {
                selection,
                counts,
                scan,
            },
            None,
        ) => {
            let options = scan.options();
            for &index in &units_owned {
                let PartUnits::Convergence { rows } = &part.results else {
                    return Err(PanelError::Study("a part of another kind of study".into()));
                };
                if rows.iter().any(|(i, _)| *i == index) {
                    continue;
                }
                control.check_cancelled()?;
                let row = convergence_row(
                    case,
                    *selection,
                    counts[index],
                    &options,
                    &control.nested(&|_: ConvergenceProgress| {}),
                )?;
                if let PartUnits::Convergence { rows } = &mut part.results {
                    rows.push((index, row));
                }
                wall(&mut part);
                checkpoint(&part)?;
            }
        }
        _ => {
            return Err(PanelError::Study(
                "internal: no model built for the study".into(),
            ))
        }
    }
    part.complete = true;
    wall(&mut part);
    Ok(part)
}

/// The parts of one study (each with the name of its file, for the errors) merged into the
/// whole: every shard once, all of one spec and complete, each with the units its shard owns.
pub fn merge(parts: &[(String, StudyPart)]) -> Result<StudyFile> {
    let Some((first_name, first)) = parts.first() else {
        return Err(PanelError::Study("no parts to merge".into()));
    };
    for (name, p) in parts {
        if p.format != PART_FORMAT || p.version != FORMAT_VERSION {
            return Err(PanelError::Study(format!(
                "{name}: not a study part of this version (format {:?}, version {}; expected {PART_FORMAT:?}, version {FORMAT_VERSION})",
                p.format, p.version
            )));
        }
        if p.spec_hash != first.spec_hash || p.spec != first.spec {
            return Err(PanelError::Study(format!(
                "{name} is a part of study {} but {first_name} of study {}: parts of different specs do not merge",
                p.spec_hash, first.spec_hash
            )));
        }
        if p.program != first.program {
            return Err(PanelError::Study(format!(
                "{name} was computed by {} but {first_name} by {}: parts of different programs do not merge",
                p.program, first.program
            )));
        }
        if p.spec.hash() != p.spec_hash {
            let why = if p.program == program_version() {
                "edited by hand?".to_string()
            } else {
                format!(
                    "it was computed by {}, which reads its spec with other settings than this program ({}): merge it with that program",
                    p.program,
                    program_version()
                )
            };
            return Err(PanelError::Study(format!(
                "{name}: its spec does not match its hash {} ({why})",
                p.spec_hash
            )));
        }
        if p.shard.count != first.shard.count {
            return Err(PanelError::Study(format!(
                "{name} is shard {}/{} but {first_name} is shard {}/{}: the parts come from different splits",
                p.shard.index, p.shard.count, first.shard.index, first.shard.count
            )));
        }
        if !p.complete {
            return Err(PanelError::Study(format!(
                "{name}: shard {}/{} did not finish (run it again: it resumes)",
                p.shard.index, p.shard.count
            )));
        }
    }
    let count = first.shard.count;
    check_shard_count(first.shard, first.units_total)?;
    let mut seen: Vec<Option<&str>> = vec![None; count];
    for (name, p) in parts {
        let slot = seen.get_mut(p.shard.index).ok_or_else(|| {
            PanelError::Study(format!(
                "{name}: shard {}/{} does not exist (K must be below N)",
                p.shard.index, count
            ))
        })?;
        if let Some(other) = slot {
            return Err(PanelError::Study(format!(
                "{name} and {other} are both shard {}/{count}",
                p.shard.index
            )));
        }
        *slot = Some(name);
    }
    let missing: Vec<String> = seen
        .iter()
        .enumerate()
        .filter(|(_, s)| s.is_none())
        .map(|(k, _)| format!("{k}/{count}"))
        .collect();
    if !missing.is_empty() {
        return Err(PanelError::Study(format!(
            "shard {} missing: give every part, {}/{count} to {}/{count}",
            missing.join(", "),
            0,
            count - 1
        )));
    }
    let spec = &first.spec;
    check_spec(spec)?;
    let case = &spec.case;
    let outcome = match &spec.job {
        StudyJob::View { study } => {
            let built = BuiltCase::build(case)?;
            let plan = StudyPlan::new(&built, case, study)?;
            let mut units: Vec<Option<UnitResult>> = vec![None; plan.unit_count()];
            for (name, p) in parts {
                let PartUnits::View { units: found } = &p.results else {
                    return Err(wrong_kind(name));
                };
                for (index, unit) in found {
                    place(name, &mut units, *index, unit.clone(), &p.units_owned)?;
                }
            }
            check_all_in(&units)?;
            StudyOutcome::View(plan.assemble(&units)?)
        }
        StudyJob::LambdaMax { scan } => {
            let built = BuiltCase::build(case)?;
            let options = scan.options();
            let run = case.run_spec();
            let (lambda_cr, range) = lambda_max_range(&built, &run, &options)?;
            let mut blocks = Vec::new();
            for (name, p) in parts {
                let PartUnits::LambdaMax { blocks: found } = &p.results else {
                    return Err(wrong_kind(name));
                };
                blocks.extend(found.iter().cloned());
            }
            let result = assemble_scan(range, blocks)?;
            let mut answer = lambda_max_from_scan(&built, &run, &options, lambda_cr, result)?;
            add_basis_warning(&built, &mut answer)?;
            StudyOutcome::LambdaMax(answer)
        }
        StudyJob::Convergence {
            selection,
            counts,
            scan,
        } => {
            let mut rows: Vec<Option<ConvergenceRow>> = vec![None; counts.len()];
            for (name, p) in parts {
                let PartUnits::Convergence { rows: found } = &p.results else {
                    return Err(wrong_kind(name));
                };
                for (index, row) in found {
                    place(name, &mut rows, *index, row.clone(), &p.units_owned)?;
                }
            }
            check_all_in(&rows)?;
            let rows = rows.into_iter().flatten().collect();
            StudyOutcome::Convergence(convergence_table(case, *selection, &scan.options(), rows))
        }
    };
    Ok(StudyFile::new(spec, first.program.clone(), outcome))
}

fn wrong_kind(name: &str) -> PanelError {
    PanelError::Study(format!("{name}: its results are not of its spec's kind"))
}

fn place<T>(
    name: &str,
    slots: &mut [Option<T>],
    index: usize,
    value: T,
    owned: &[usize],
) -> Result<()> {
    if !owned.contains(&index) {
        return Err(PanelError::Study(format!(
            "{name}: unit {index} is not one its shard owns"
        )));
    }
    let slot = slots
        .get_mut(index)
        .ok_or_else(|| PanelError::Study(format!("{name}: unit {index} is outside the study")))?;
    if slot.is_some() {
        return Err(PanelError::Study(format!(
            "{name}: unit {index} appears twice"
        )));
    }
    *slot = Some(value);
    Ok(())
}

fn check_all_in<T>(slots: &[Option<T>]) -> Result<()> {
    match slots.iter().position(|s| s.is_none()) {
        Some(i) => Err(PanelError::Study(format!(
            "unit {i} is in no part: the parts do not cover the study"
        ))),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_parse_and_split_the_units_once() {
        assert_eq!(Shard::parse("2/3").unwrap(), Shard { index: 2, count: 3 });
        for bad in ["3/3", "0/0", "1", "a/2", "-1/2"] {
            let e = Shard::parse(bad).unwrap_err().to_string();
            assert!(e.contains("--shard"), "{bad}: {e}");
        }
        for total in [0, 1, 5, 17] {
            for count in 1..=6 {
                let mut strided: Vec<usize> = Vec::new();
                let mut blocks: Vec<usize> = Vec::new();
                for index in 0..count {
                    let s = Shard { index, count };
                    strided.extend(s.strided(total));
                    blocks.extend(s.block(total));
                }
                strided.sort();
                assert_eq!(strided, (0..total).collect::<Vec<_>>());
                assert_eq!(blocks, (0..total).collect::<Vec<_>>());
            }
        }
    }

    #[test]
    fn the_hash_follows_the_spec() {
        let spec = StudySpec {
            case: Case::paper_note_basis(),
            job: StudyJob::View {
                study: Study::Map(crate::explorer::MapSpec::default()),
            },
        };
        let mut other = spec.clone();
        other.case.thermal.t0 += 1.0;
        assert_eq!(spec.hash(), spec.clone().hash());
        assert_ne!(spec.hash(), other.hash());
        assert_eq!(spec.hash().len(), 16);
    }
}
