//! Argument parsing and the commands. Library errors arrive typed and are reported here.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};

use panel_flutter::analysis::{analyze, AnalysisReport, BuiltCase};
use panel_flutter::case::Case;
use panel_flutter::flutter::root_loci;

#[derive(Parser)]
#[command(
    name = "panel-flutter",
    version,
    about = "Nonlinear supersonic panel flutter of a piezolaminated plate and its active suppression"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Args, Clone)]
struct CaseArgs {
    /// Built-in case: paper (default) or isotropic-square.
    #[arg(long, default_value = "paper")]
    preset: String,
    /// A case file (TOML); replaces the preset.
    #[arg(long)]
    case: Option<PathBuf>,
    /// Override one case key, e.g. --set aero.lambda=900 (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
}

impl CaseArgs {
    fn resolve(&self) -> Result<Case> {
        let base = match &self.case {
            Some(path) => {
                let text = std::fs::read_to_string(path)
                    .with_context(|| format!("cannot read case file {}", path.display()))?;
                Case::from_toml(&text).with_context(|| format!("case file {}", path.display()))?
            }
            None => Case::preset(&self.preset)?,
        };
        Ok(base.with_overrides(&self.set)?)
    }
}

#[derive(Subcommand)]
enum Command {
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
}

pub fn run() -> Result<()> {
    let cli = Cli::parse();
    match cli.command {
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

/// Writes to a temporary file beside the target and renames it, so a failed export leaves no
/// half-written file.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_else(|| "out".into());
    let tmp = dir.join(format!(".{name}.partial"));
    let result = (|| -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(e).with_context(|| format!("cannot write {}", path.display()));
    }
    Ok(())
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
