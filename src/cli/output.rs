//! What the commands print and write: tables, CSV rows, atomic files.

use super::*;

pub(super) fn print_lambda_max(r: &experiment::LambdaMax) {
    println!(
        "controller {}  channels {}  control {}  V_max {:.1} V  lambda_cr {:.2}",
        r.controller, r.channels, r.control, r.v_max_v, r.lambda_cr
    );
    if r.design_modes != r.plant_modes {
        println!(
            "designed on {} of the plant's {} modes (control.design_basis)",
            r.design_modes, r.plant_modes
        );
    }
    println!(
        "scan [{:.2}, {:.1}] step {:.3}, boundaries to {:.2} %, {} switch-on phase(s), {} trials",
        r.lambda_cr,
        r.lambda_to,
        r.resolution,
        100.0 * r.tolerance,
        r.phases,
        r.trials.len()
    );
    match r.force_evaluations {
        Some(evaluations) => println!(
            "cost: {evaluations} evaluations of the plant's nonlinear force, {} multiply-adds each in g = C x ({:.3e} in all)",
            r.multiply_adds_per_force,
            evaluations as f64 * r.multiply_adds_per_force as f64
        ),
        None => println!("cost: not counted (a study part written before trials were counted)"),
    }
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

pub(super) fn spread(s: Option<experiment::Spread>, digits: usize) -> String {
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

pub(super) fn print_comparison(c: &experiment::Comparison) {
    println!(
        "lambda {}  T0 {} C  V_max {:.1} V  lambda_cr {}  {} switch-on phases over one limit-cycle period",
        c.lambda,
        c.t0_c,
        c.v_max_v,
        opt(c.lambda_cr, 2),
        c.phases
    );
    if c.design_modes != c.plant_modes {
        println!(
            "controllers designed on {} of the plant's {} modes (control.design_basis)",
            c.design_modes, c.plant_modes
        );
    }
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

pub(super) fn print_summary(s: &experiment::RunSummary) {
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
    if s.design_modes != s.plant_modes {
        println!(
            "  design basis            {} of the plant's {} modes  (energy outside it {:.3e} of the run's)",
            s.design_modes, s.plant_modes, s.out_of_design_energy_fraction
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

/// A file written whole or not at all (`panel_flutter_core::atomic_file`), with the path in
/// every error.
pub struct PartialFile(atomic_file::PartialFile);

impl PartialFile {
    pub fn create(path: &Path) -> Result<PartialFile> {
        atomic_file::PartialFile::create(path)
            .map(PartialFile)
            .with_context(|| format!("cannot write {}", path.display()))
    }

    pub fn write_all(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        self.0.write_all(bytes)
    }

    pub fn finish(self) -> Result<()> {
        let target = self.0.target().display().to_string();
        self.0
            .finish()
            .with_context(|| format!("cannot write {target}"))
    }
}

/// Writes a whole file through its partial name, with the path in the error.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    atomic_file::write_atomically(path, bytes)
        .with_context(|| format!("cannot write {}", path.display()))
}

/// The header of `simulate --csv`: one voltage column per channel when there are several.
pub(super) fn csv_header(built: &BuiltCase) -> String {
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

pub(super) fn csv_line(r: &experiment::Row, omega0: f64) -> String {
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
pub(super) fn peak_rss_kib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
}

/// Runs that would take more than this (wall seconds) are announced first.
pub(super) const SLOW_RUN_S: f64 = 60.0;

/// Times a few thousand steps of a copy of the run and warns when the whole would take longer
/// than `SLOW_RUN_S` (an upper bound: a suppressed run may stop early).
pub(super) fn warn_if_slow(sim: &panel_flutter_core::simulation::Simulation, duration_tau: f64) {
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

pub(super) fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "-".to_string(), |x| format!("{x:.digits$}"))
}

pub(super) fn print_report(r: &AnalysisReport) {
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
    println!(
        "  without aerodynamic damping (c_a = 0): lambda_cr {} (chosen basis), {} (converged)",
        opt(r.lambda_cr_without_damping, 2),
        opt(r.lambda_cr_converged_without_damping, 2)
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

pub(super) fn print_integrators(r: &panel_flutter_core::integrators::IntegratorComparison) {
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
pub(super) fn note_model_assumptions(case: &Case) {
    let e = case.control.design_error;
    if !e.is_exact() {
        eprintln!(
            "note: the controller is designed on a perturbed model (control.design_error: lambda x{}, T0 x{}, bending stiffness x{}, actuator gain x{}); the plant is the true one",
            e.lambda, e.t0, e.stiffness, e.actuator_gain
        );
    }
    if case.control.design_basis.differs_from(&case.modes) {
        let (selection, count) = case.design_basis_resolved();
        eprintln!(
            "note: the controller{} designed on {count} {} modes (control.design_basis); the plant runs in {} {} modes",
            if case.control.observer != ObserverKind::None { " and its observer are" } else { " is" },
            selection.name(),
            case.modes.count,
            case.modes.selection.name()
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
