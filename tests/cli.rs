//! The command line as a user runs it: the resolved case round-trips, every JSON report has its
//! documented keys, exports land whole, and wrong input is an error that names the key, the
//! value and what is allowed (never a panic).

mod common;

use std::process::Command;

fn panel(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_panel-flutter"))
        .args(args)
        .output()
        .expect("run panel-flutter");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn json(args: &[&str]) -> serde_json::Value {
    let (ok, out, err) = panel(args);
    assert!(ok, "{args:?} failed: {err}");
    serde_json::from_str(&out).unwrap_or_else(|e| panic!("{args:?}: not JSON ({e}): {out}"))
}

/// The command fails, without a panic, with an error that names each of `words`.
fn assert_fails_naming(args: &[&str], words: &[&str]) {
    let (ok, _, err) = panel(args);
    assert!(!ok, "{args:?} should fail");
    assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
    for w in words {
        assert!(
            err.contains(w),
            "{args:?}: error does not name `{w}`: {err}"
        );
    }
}

fn scratch(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("panel-flutter-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn the_printed_case_loads_back_unchanged() {
    let (ok, toml, err) = panel(&["case", "--set", "aero.lambda=700", "--set", "mesh.nx=16"]);
    assert!(ok, "{err}");
    let path = scratch("case.toml");
    std::fs::write(&path, &toml).unwrap();
    let (ok, again, err) = panel(&["case", "--case", path.to_str().unwrap()]);
    assert!(ok, "{err}");
    assert_eq!(toml, again);
    assert!(toml.contains("lambda = 700.0") && toml.contains("nx = 16"));
}

#[test]
fn analyze_reports_the_documented_keys_and_the_sweep_writes_loci() {
    // The note's basis, 23 % below the converged lambda_cr: the warning case.
    let v = json(&["analyze", "--json", "--preset", "paper-note-basis"]);
    for key in [
        "d110_n_m",
        "omega0_rad_s",
        "natural_frequencies_hz",
        "modal_basis",
        "delta_t_cr_c",
        "lambda_cr",
        "flutter_omega_over_omega0",
        "flutter_frequency_hz",
    ] {
        assert!(v.get(key).is_some_and(|x| !x.is_null()), "missing {key}");
    }
    assert_eq!(v["natural_frequencies_hz"].as_array().unwrap().len(), 10);
    // The truncation error in plain sight: the converged lambda_cr, its basis, and a warning.
    let converged = v["lambda_cr_converged"].as_f64().unwrap();
    let chosen = v["lambda_cr"].as_f64().unwrap();
    assert_eq!(v["converged_basis"]["selection"], "lowest");
    assert_eq!(v["converged_basis"]["modes"], 32);
    assert!(
        (v["basis_truncation_error"].as_f64().unwrap() - (chosen - converged) / converged).abs()
            < 1e-12
    );
    assert!(
        v["notes"]
            .as_array()
            .unwrap()
            .iter()
            .any(|n| n.as_str().unwrap().contains("converged")),
        "{}",
        v["notes"]
    );
    // The coalescence basis comes within 5 % with 8 modes and says nothing.
    let c = json(&[
        "analyze",
        "--json",
        "--set",
        "modes.selection=coalescence",
        "--set",
        "modes.count=12",
    ]);
    assert!(
        c["basis_truncation_error"].as_f64().unwrap().abs() < 0.05,
        "{c}"
    );
    assert!(c["notes"].as_array().unwrap().is_empty(), "{}", c["notes"]);
    // That is the default panel's basis: the same report.
    let default = json(&["analyze", "--json"]);
    assert_eq!(default["lambda_cr"], c["lambda_cr"]);
    assert_eq!(default["modal_basis"].as_array().unwrap().len(), 12);
    let basis = v["modal_basis"].as_array().unwrap();
    assert_eq!(basis.len(), 6);
    assert!(basis
        .iter()
        .all(|m| m["spanwise_half_waves"] == 1 && m["frequency_hz"].as_f64().unwrap() > 0.0));
    let csv = scratch("loci.csv");
    let (ok, _, err) = panel(&[
        "analyze",
        "--preset",
        "paper-note-basis",
        "--sweep-lambda",
        "0:400:100",
        "--csv",
        csv.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let text = std::fs::read_to_string(&csv).unwrap();
    assert!(
        text.starts_with("lambda,branch,re_over_omega0,im_over_omega0,frequency_hz,damping_ratio")
    );
    assert_eq!(text.lines().count(), 1 + 5 * 6, "5 lambdas x 6 branches");
    // Without aerodynamic damping: analyze's boundaries with c_a = 0 are those of the case
    // with --set aero.ca=0, and the loci view's --ca 0 draws the loci of that case.
    let undamped = json(&[
        "analyze",
        "--json",
        "--preset",
        "paper-note-basis",
        "--set",
        "aero.ca=0",
    ]);
    for (key, again) in [
        ("lambda_cr_without_damping", "lambda_cr"),
        ("lambda_cr_converged_without_damping", "lambda_cr_converged"),
    ] {
        let (a, b) = (v[key].as_f64().unwrap(), undamped[again].as_f64().unwrap());
        assert!((a - b).abs() < 1e-9 * b, "{key} {a} against {b}");
    }
    let loci = |args: &[&str], name: &str| {
        let (png, csv) = (
            scratch(&format!("{name}.png")),
            scratch(&format!("{name}.csv")),
        );
        // (In a streamwise basis: a coalescence basis is chosen again for another c_a.)
        let mut all = vec![
            "render",
            "--view",
            "loci",
            "--preset",
            "paper-note-basis",
            "--lambda",
            "200:300:50",
        ];
        all.extend_from_slice(args);
        all.extend([
            "--out",
            png.to_str().unwrap(),
            "--csv",
            csv.to_str().unwrap(),
        ]);
        let (ok, _, err) = panel(&all);
        assert!(ok, "{err}");
        std::fs::read_to_string(&csv).unwrap()
    };
    let by_flag = loci(&["--ca", "0"], "loci-ca-flag");
    assert_eq!(by_flag, loci(&["--set", "aero.ca=0"], "loci-ca-set"));
    assert_ne!(by_flag, loci(&[], "loci-ca-case"));
    assert!(
        by_flag.lines().next().unwrap().ends_with("c_a 0"),
        "{by_flag}"
    );
    let (ok, _, err) = panel(&["render", "--view", "map", "--ca", "0", "--out", "x.png"]);
    assert!(!ok && err.contains("--ca"), "{err}");
}

#[test]
fn simulate_reports_its_summary_and_writes_the_history() {
    let csv = scratch("history.csv");
    let v = json(&[
        "simulate",
        "--duration-tau",
        "20",
        "--controller",
        "lqr",
        "--switch-on-tau",
        "10",
        "--json",
        "--csv",
        csv.to_str().unwrap(),
        "--csv-every",
        "10",
    ]);
    for key in [
        "lco_amplitude_w_over_h",
        "lco_omega_over_omega0",
        "final_amplitude_w_over_h",
        "settled",
        "duration_tau",
        "steps",
        "peak_voltage_v",
        "rms_voltage_v",
        "saturated_fraction",
        "suppressed",
    ] {
        assert!(v.get(key).is_some(), "missing {key}");
    }
    assert!(v["peak_voltage_v"].as_f64().unwrap() <= 250.0);
    let text = std::fs::read_to_string(&csv).unwrap();
    let header = text.lines().next().unwrap();
    assert_eq!(
        header,
        "tau,t_s,w_over_h,voltage_v,eta_1,eta_2,eta_3,eta_4,eta_5,eta_6,eta_7,eta_8,eta_9,eta_10,eta_11,eta_12"
    );
    let steps = v["steps"].as_u64().unwrap() as usize;
    assert_eq!(text.lines().count(), 1 + 1 + steps / 10);
}

#[test]
fn model_and_lambda_max_report_their_keys() {
    let v = json(&["model", "--json"]);
    let n = v["stiffness"].as_array().unwrap().len();
    // The input is N x m: one row per mode, one column per channel (the paper panel has one).
    let input = v["input"].as_array().unwrap();
    assert_eq!(input.len(), n);
    assert!(input.iter().all(|r| r.as_array().unwrap().len() == 1));
    assert_eq!(v["channels"], 1);
    assert_eq!(
        v["damping"].as_array().unwrap()[0]
            .as_array()
            .unwrap()
            .len(),
        n
    );
    let gain = v["lqr"]["gain"].as_array().unwrap();
    assert_eq!(gain.len(), 1);
    assert_eq!(gain[0].as_array().unwrap().len(), 2 * n);
    assert_eq!(v["lqr"]["q"].as_array().unwrap().len(), 2 * n);
    assert_eq!(
        v["lqr"]["closed_loop_eigenvalues"]
            .as_array()
            .unwrap()
            .len(),
        2 * n
    );
    assert!(v["lqr"]["r"].as_f64().unwrap() > 0.0);
    // The linearised FL loop of the one-channel panel in the note's basis is stable just
    // above lambda_cr only.
    let v = json(&["model", "--json", "--preset", "paper-note-basis"]);
    let stable = v["fl"]["stable_intervals"].as_array().unwrap();
    assert!(!stable.is_empty());
    let hi = stable[0][1].as_f64().unwrap();
    assert!(hi > 234.0 && hi < 300.0, "{stable:?}");
    // Six channels: a 6 x 6 input, reported with its condition number.
    let v = json(&["model", "--json", "--preset", "paper-6ch"]);
    let input = v["input"].as_array().unwrap();
    assert_eq!(input.len(), 6);
    assert!(input.iter().all(|r| r.as_array().unwrap().len() == 6));
    let cond = v["input_condition_number"].as_f64().unwrap();
    assert!(cond.is_finite() && cond >= 1.0, "{cond}");
    assert_eq!(v["lqr"]["gain"].as_array().unwrap().len(), 6);

    // FL in the note's basis on a coarse grid to 400, with more flags after these.
    let fl_scan_args = [
        "lambda-max",
        "--preset",
        "paper-note-basis",
        "--controller",
        "fl",
        "--lambda-to",
        "400",
        "--resolution",
        "20",
    ];
    let fl_scan = |extra: &[&str]| {
        let mut args = fl_scan_args.to_vec();
        args.push("--json");
        args.extend_from_slice(extra);
        json(&args)
    };
    let v = fl_scan(&[]);
    for key in [
        "controller",
        "lambda_cr",
        "lambda_max",
        "intervals",
        "resolution",
        "v_max_v",
        "bracket",
    ] {
        assert!(v.get(key).is_some(), "missing {key}");
    }
    assert_eq!(v["controller"], "fl");
    assert_eq!(v["resolution"].as_f64().unwrap(), 20.0);
    let intervals = v["intervals"].as_array().unwrap();
    let lmax = v["lambda_max"]
        .as_f64()
        .expect("FL suppresses just above lambda_cr");
    assert_eq!(intervals[0][1].as_f64().unwrap(), lmax);
    assert_eq!(
        intervals[0][0].as_f64().unwrap(),
        v["lambda_cr"].as_f64().unwrap()
    );
    let b = v["bracket"].as_array().unwrap();
    assert!(b[0].as_f64().unwrap() < b[1].as_f64().unwrap());
    // The scan's cost is the sum of its trials', each at least the 60 tau of open loop at the
    // note basis's longest default step (under 0.004 tau: its fastest mode's period / 8).
    let trials = v["trials"].as_array().unwrap();
    let per_trial: Vec<u64> = trials
        .iter()
        .map(|t| t["force_evaluations"].as_u64().unwrap())
        .collect();
    assert!(per_trial.iter().all(|&e| e > 4 * 60 * 250), "{per_trial:?}");
    assert_eq!(
        v["force_evaluations"].as_u64(),
        Some(per_trial.iter().sum::<u64>())
    );
    assert_eq!(v["multiply_adds_per_force"].as_u64(), Some(21 * 21));
    // The text output says the same.
    let (ok, text, err) = panel(&fl_scan_args);
    assert!(ok, "{err}");
    let cost = format!(
        "cost: {} evaluations of the plant's nonlinear force, 441 multiply-adds each",
        v["force_evaluations"]
    );
    assert!(text.contains(&cost), "no `{cost}` in {text}");
    // The note's basis is 23 % off the converged lambda_cr: the answer says it depends on it.
    let warnings = v["warnings"].as_array().unwrap();
    assert!(
        warnings.iter().any(|w| w
            .as_str()
            .unwrap()
            .contains("closed-loop answers more than lambda_cr")),
        "{warnings:?}"
    );
    // --first-interval stops at lambda_max: the same answer from fewer trials.
    let first = fl_scan(&["--first-interval"]);
    assert_eq!(first["lambda_max"], v["lambda_max"]);
    assert_eq!(first["bracket"], v["bracket"]);
    assert!(first["trials"].as_array().unwrap().len() < v["trials"].as_array().unwrap().len());
    assert_eq!(
        (first["plant_modes"].clone(), first["design_modes"].clone()),
        (6.into(), 6.into())
    );
    // The controller may come from --set (or a case file) instead of the flag.
    let v = json(&[
        "lambda-max",
        "--set",
        "control.controller=fl",
        "--lambda-to",
        "300",
        "--resolution",
        "30",
        "--json",
    ]);
    assert_eq!(v["controller"], "fl");
    assert_eq!(v["lambda_to"].as_f64(), Some(300.0));
}

#[test]
fn convergence_closed_loop_rows_are_the_lambda_max_scans_of_their_bases() {
    let scan = ["--resolution", "20", "--lambda-to", "400", "--phases", "1"];
    let mut args = vec![
        "convergence",
        "--closed-loop",
        "--controller",
        "fl",
        "--selection",
        "streamwise",
        "--counts",
        "4,6",
        "--json",
    ];
    args.extend(scan);
    let table = json(&args);
    assert_eq!(table["controller"], "fl");
    let rows = table["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    for (row, count) in rows.iter().zip(["4", "6"]) {
        for key in [
            "selection",
            "count",
            "phases",
            "lambda_cr",
            "lambda_max",
            "intervals",
            "wall_s",
        ] {
            assert!(row.get(key).is_some(), "row without {key}: {row}");
        }
        assert_eq!(row["selection"], "streamwise");
        assert_eq!(row["count"].to_string(), count);
        // The same scan through `lambda-max` in that basis gives the same numbers.
        let set_count = format!("modes.count={count}");
        let mut lmax_args = vec![
            "lambda-max",
            "--controller",
            "fl",
            "--set",
            &set_count,
            "--set",
            "modes.selection=\"streamwise\"",
            "--json",
        ];
        lmax_args.extend(scan);
        let single = json(&lmax_args);
        for key in ["lambda_cr", "lambda_max", "intervals", "force_evaluations"] {
            assert_eq!(row[key], single[key], "{count} modes, {key}");
        }
        assert!(row["force_evaluations"].as_u64().unwrap() > 0);
    }
    // `converged` follows the 2 % rule on lambda_max and lambda_cr.
    let value = |r: &serde_json::Value, k: &str| r[k].as_f64();
    let agree = match (value(&rows[0], "lambda_max"), value(&rows[1], "lambda_max")) {
        (Some(a), Some(b)) => {
            let (c0, c1) = (
                value(&rows[0], "lambda_cr").unwrap(),
                value(&rows[1], "lambda_cr").unwrap(),
            );
            (a - b).abs() <= 0.02 * b && (c0 - c1).abs() <= 0.02 * c1
        }
        _ => false,
    };
    if agree {
        assert_eq!(table["converged"]["count"], 4, "{table}");
    } else {
        assert!(table["converged"].is_null(), "{table}");
        assert!(table["note"].as_str().unwrap().contains("not converged"));
    }
    // The controller may come from --set instead of the flag.
    let mut args = vec![
        "convergence",
        "--closed-loop",
        "--set",
        "control.controller=fl",
        "--selection",
        "streamwise",
        "--counts",
        "4,6",
        "--json",
    ];
    args.extend(scan);
    assert_eq!(json(&args)["controller"], "fl");
    // Closed-loop settings without --closed-loop, and bad ones, are named.
    assert_fails_naming(
        &["convergence", "--counts", "4,6"],
        &["--counts", "--closed-loop"],
    );
    assert_fails_naming(
        &["convergence", "--closed-loop", "--counts", "6,4"],
        &["--counts", "increasing"],
    );
    assert_fails_naming(
        &["convergence", "--closed-loop", "--counts", "4,x"],
        &["--counts", "\"x\""],
    );
    assert_fails_naming(
        &["convergence", "--closed-loop", "--selection", "diagonal"],
        &["--selection", "coalescence"],
    );
}

/// `simulate --json` with the given extra arguments, 30 tau at lambda 900.
fn simulate(extra: &[&str]) -> serde_json::Value {
    let mut args = vec!["simulate", "--duration-tau", "30", "--json"];
    args.extend_from_slice(extra);
    json(&args)
}

#[test]
fn a_controller_named_anywhere_acts_from_the_start() {
    let (_, toml, _) = panel(&["case", "--set", "control.controller=lqr"]);
    let path = scratch("lqr.toml");
    std::fs::write(&path, &toml).unwrap();
    let path = path.to_str().unwrap().to_string();
    for (how, extra) in [
        ("--controller", vec!["--controller", "lqr"]),
        ("--set", vec!["--set", "control.controller=lqr"]),
        ("--set, quoted", vec!["--set", "control.controller=\"lqr\""]),
        ("case file", vec!["--case", path.as_str()]),
    ] {
        let v = simulate(&extra);
        assert_eq!(v["controller"], "lqr", "{how}");
        assert_eq!(v["switch_on_tau"].as_f64(), Some(0.0), "{how}");
        assert!(v["peak_voltage_v"].as_f64().unwrap() > 1.0, "{how}: {v}");
        assert_eq!(v["suppressed"], true, "{how}: {v}");
        assert_eq!(v["control"], "continuous", "{how}");
    }
    // A switch-on time from the flag or the case keeps the open-loop phase.
    for extra in [
        vec!["--controller", "lqr", "--switch-on-tau", "10"],
        vec!["--controller", "lqr", "--set", "control.switch_on_tau=10"],
    ] {
        let v = simulate(&extra);
        assert_eq!(v["switch_on_tau"].as_f64(), Some(10.0), "{extra:?}");
    }
    // Without a controller the run is open loop and says nothing about suppression.
    let v = simulate(&[]);
    assert_eq!(v["controller"], "none");
    assert!(v["suppressed"].is_null() && v["peak_voltage_v"].as_f64() == Some(0.0));
}

/// `integrators` on a short run (the limit cycle is reached within 50 tau at lambda 900): each
/// integrator's default row and a row that meets the 1e-4 target, and the defaults ordered by
/// accuracy as their orders say (Newmark 2 at 80 steps a period, RK4 4 at 40, adaptive 5(4)).
#[test]
fn integrators_compares_the_three_at_equal_accuracy() {
    let v = json(&[
        "integrators",
        "--preset",
        "paper-note-basis",
        "--duration-tau",
        "50",
        "--json",
    ]);
    let rows = v["rows"].as_array().unwrap();
    let reference = v["reference_amplitude_w_over_h"].as_f64().unwrap();
    assert!((reference - 1.647).abs() < 0.01, "{reference}");
    let mut default_error = std::collections::BTreeMap::new();
    for name in ["newmark", "rk4", "adaptive"] {
        let mine: Vec<&serde_json::Value> =
            rows.iter().filter(|r| r["integrator"] == name).collect();
        assert_eq!(mine[0]["setting"], "default", "{name}: {mine:?}");
        default_error.insert(name, mine[0]["error"].as_f64().unwrap());
        let last = mine.last().unwrap();
        assert_eq!(last["meets_target"], true, "{name}: {last}");
        assert!(last["error"].as_f64().unwrap() <= 1e-4);
        assert!(last["force_evaluations"].as_u64().unwrap() > 0);
    }
    assert!(
        default_error["adaptive"] < default_error["rk4"]
            && default_error["rk4"] < default_error["newmark"],
        "{default_error:?}"
    );
}

/// The adaptive integrator chosen through --set or a case file (it has no flag of its own),
/// with its tolerance, reports its own steps; LQR through the flag acts with it.
#[test]
fn the_adaptive_integrator_is_chosen_by_set_or_case_file() {
    let (_, toml, _) = panel(&[
        "case",
        "--set",
        "simulation.integrator=\"adaptive\"",
        "--set",
        "simulation.rtol=1e-7",
    ]);
    assert!(toml.contains("integrator = \"adaptive\"") && toml.contains("rtol = 0.0000001"));
    let path = scratch("adaptive.toml");
    std::fs::write(&path, &toml).unwrap();
    for extra in [
        vec![
            "--set",
            "simulation.integrator=adaptive",
            "--set",
            "simulation.rtol=1e-7",
        ],
        vec!["--case", path.to_str().unwrap()],
    ] {
        let mut args = vec!["--controller", "lqr"];
        args.extend_from_slice(&extra);
        let v = simulate(&args);
        assert_eq!(v["integrator"], "adaptive", "{extra:?}");
        assert!(v["adaptive_steps"].as_u64().unwrap() > 0, "{v}");
        assert_eq!(v["suppressed"], true, "{extra:?}: {v}");
    }
}

/// RK4's closed loop steps at the open loop's step in the default basis (its least-damped
/// root, near 160 omega0 under LQR, decays fast, and resolving it would take a 2.6 times
/// finer step); the rule before 2026-12-24 comes back through --set or a case file, and
/// Newmark keeps it by default.
#[test]
fn the_closed_loops_step_rule_is_chosen_by_set_or_case_file() {
    let base = ["--set", "aero.lambda=700"];
    let dt = |extra: &[&str]| {
        let mut args = base.to_vec();
        args.extend_from_slice(extra);
        simulate(&args)["dt_tau"].as_f64().unwrap()
    };
    let open = dt(&[]);
    let closed = dt(&["--controller", "lqr"]);
    assert_eq!(closed, open, "RK4's closed loop at the open loop's step");
    let named = [
        "--controller",
        "lqr",
        "--set",
        "simulation.closed_loop_step=least-damped-if-slow",
    ];
    assert_eq!(dt(&named), closed, "RK4's own rule named");
    let (_, toml, _) = panel(&[
        "case",
        "--set",
        "simulation.closed_loop_step=\"least-damped-root\"",
    ]);
    assert!(
        toml.contains("closed_loop_step = \"least-damped-root\""),
        "{toml}"
    );
    let path = scratch("least-damped.toml");
    std::fs::write(&path, &toml).unwrap();
    for extra in [
        vec!["--set", "simulation.closed_loop_step=least-damped-root"],
        vec!["--case", path.to_str().unwrap()],
    ] {
        let mut args = vec!["--controller", "lqr"];
        args.extend_from_slice(&extra);
        let finer = dt(&args);
        assert!(finer < closed / 2.0, "{extra:?}: {finer} against {closed}");
    }
    let newmark = [
        "--controller",
        "lqr",
        "--set",
        "simulation.integrator=newmark",
    ];
    let newmark_default = dt(&newmark);
    let mut named = newmark.to_vec();
    named.extend_from_slice(&["--set", "simulation.closed_loop_step=least-damped-root"]);
    assert_eq!(newmark_default, dt(&named), "Newmark's own rule");
    let mut coarser = newmark.to_vec();
    coarser.extend_from_slice(&["--set", "simulation.closed_loop_step=fastest-root"]);
    assert!(dt(&coarser) > 2.0 * newmark_default, "{newmark_default}");
    // The adaptive integrator's output grid takes the closed loop's least-damped root under
    // every setting.
    let adaptive = [
        "--controller",
        "lqr",
        "--set",
        "simulation.integrator=adaptive",
    ];
    let grid = dt(&adaptive);
    for rule in ["least-damped-if-slow", "fastest-root", "least-damped-root"] {
        let setting = format!("simulation.closed_loop_step={rule}");
        let mut named = adaptive.to_vec();
        named.extend_from_slice(&["--set", &setting]);
        assert_eq!(dt(&named), grid, "{rule}");
    }
    assert!(grid < closed / 2.0, "the adaptive output grid {grid}");
}

#[test]
fn a_digital_controller_is_set_by_flag_set_or_case_file_and_warns_when_slow() {
    let (_, toml, _) = panel(&["case", "--set", "control.sample_rate_hz=20000"]);
    let path = scratch("sampled.toml");
    std::fs::write(&path, &toml).unwrap();
    for extra in [
        vec!["--sample-rate-hz", "20000"],
        vec!["--set", "control.sample_rate_hz=20000"],
        vec!["--case", path.to_str().unwrap()],
    ] {
        let mut args = vec!["--controller", "lqr"];
        args.extend_from_slice(&extra);
        let v = simulate(&args);
        assert_eq!(v["control"], "sampled at 20000.000000 Hz", "{extra:?}");
        assert_eq!(v["suppressed"], true, "{extra:?}: {v}");
        // The step divides the sample period omega0 / 20 kHz (tau).
        let dt = v["dt_tau"].as_f64().unwrap();
        let omega0 = v["duration_tau"].as_f64().unwrap() / v["duration_s"].as_f64().unwrap();
        let period = omega0 / 2e4;
        let ratio = period / dt;
        assert!((ratio - ratio.round()).abs() < 1e-6, "{period} / {dt}");
    }
    let (ok, _, err) = panel(&[
        "simulate",
        "--duration-tau",
        "2",
        "--controller",
        "fl",
        "--sample-rate-hz",
        "500",
    ]);
    assert!(ok, "{err}");
    assert!(
        err.contains("warning") && err.contains("sample_rate_hz = 500.0 Hz"),
        "{err}"
    );
}

#[test]
fn compare_reports_every_controller_over_switch_on_phases() {
    let v = json(&["compare", "--lambda", "600", "--phases", "2", "--json"]);
    assert_eq!(v["lambda"].as_f64(), Some(600.0));
    assert_eq!(v["phases"], 2);
    let rows = v["rows"].as_array().unwrap();
    let names: Vec<&str> = rows
        .iter()
        .map(|r| r["controller"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["none", "lqr", "fl"]);
    for r in rows {
        for key in [
            "controller",
            "channels",
            "suppressed_fraction",
            "peak_voltage_v",
            "demand_peak_v",
            "rms_voltage_v",
            "saturated_fraction",
            "settling_tau",
            "linear_growth_rate",
        ] {
            assert!(r.get(key).is_some(), "missing {key} in {r}");
        }
        assert_eq!(r["experiment"]["trials"].as_array().unwrap().len(), 2);
    }
    // Six channels: the same controllers on one shared channel and on all six.
    let v = json(&[
        "compare",
        "--preset",
        "paper-6ch",
        "--lambda",
        "900",
        "--phases",
        "1",
        "--json",
    ]);
    let rows6: Vec<(String, u64)> = v["rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            (
                r["controller"].as_str().unwrap().to_string(),
                r["channels"].as_u64().unwrap(),
            )
        })
        .collect();
    let expected: Vec<(String, u64)> = [("none", 1), ("lqr", 1), ("fl", 1), ("lqr", 6), ("fl", 6)]
        .iter()
        .map(|(c, m)| (c.to_string(), *m))
        .collect();
    assert_eq!(rows6, expected);
    let fl6 = &v["rows"][4];
    assert_eq!(
        fl6["experiment"]["trials"][0]["peak_voltage_per_channel_v"]
            .as_array()
            .unwrap()
            .len(),
        6
    );
    assert!(fl6["linear_growth_rate"].as_f64().unwrap() < 0.0);
    // LQR suppresses at lambda 600 from both phases; open loop does not.
    assert_eq!(rows[1]["suppressed_fraction"].as_f64(), Some(1.0));
    assert_eq!(rows[0]["suppressed_fraction"].as_f64(), Some(0.0));
    let p = &rows[1]["peak_voltage_v"];
    assert!(p["min"].as_f64() <= p["median"].as_f64() && p["median"].as_f64() <= p["max"].as_f64());
    assert!(rows[1]["demand_peak_v"].as_f64().unwrap() > 0.0);
    // The basis warning: given in the note's basis, not in one within 5 % of the converged
    // lambda_cr, where FL suppresses at lambda 350 (README, "The closed-loop answers in a
    // converged basis").
    let note = json(&[
        "compare",
        "--preset",
        "paper-note-basis",
        "--lambda",
        "600",
        "--phases",
        "1",
        "--json",
    ]);
    assert!(note["warnings"][0]
        .as_str()
        .unwrap()
        .contains("closed-loop answers more than lambda_cr"));
    let v = json(&[
        "compare",
        "--lambda",
        "350",
        "--phases",
        "2",
        "--set",
        "modes.selection=\"coalescence\"",
        "--set",
        "modes.count=8",
        "--json",
    ]);
    assert_eq!(
        v["warnings"].as_array().unwrap().len(),
        0,
        "{}",
        v["warnings"]
    );
    assert_eq!(v["rows"][2]["controller"], "fl");
    assert_eq!(v["rows"][2]["suppressed_fraction"].as_f64(), Some(1.0));
    assert_eq!(v["rows"][0]["suppressed_fraction"].as_f64(), Some(0.0));
}

#[test]
fn wrong_input_is_an_error_naming_key_value_and_what_is_allowed() {
    let bad: [(&[&str], &[&str]); 28] = [
        (
            &["analyze", "--set", "aero.lamda=900"],
            &["aero.lamda", "lambda"],
        ),
        (
            &["analyze", "--set", "mesh.nx=abc"],
            &["mesh.nx", "abc", "integer"],
        ),
        (&["analyze", "--set", "plate.h=0"], &["plate.h", "0", "> 0"]),
        (
            &["analyze", "--set", "plate.h=-0.001"],
            &["plate.h", "-0.001", "> 0"],
        ),
        (
            &["analyze", "--set", "mesh.nx=0"],
            &["mesh.nx", "0", "1 to 200"],
        ),
        (
            &["analyze", "--set", "aero.lambda=nan"],
            &["aero.lambda", "NaN", "finite"],
        ),
        (
            &["analyze", "--set", "modes.selection=\"diagonal\""],
            &["selection", "diagonal"],
        ),
        (
            &["analyze", "--preset", "flat"],
            &["preset", "flat", "paper"],
        ),
        (
            &["simulate", "--controller", "pid"],
            &["--controller", "pid", "lqr"],
        ),
        (
            &[
                "analyze",
                "--preset",
                "paper-6ch",
                "--set",
                "pzt.patches[5].channel=7",
            ],
            &["pzt.patches[5].channel", "7", "channel 5 has no patch"],
        ),
        (
            &["analyze", "--set", "pzt.patches[3].channel=1"],
            &["pzt.patches[3].channel", "index 3", "0 to 0"],
        ),
        (&["compare", "--phases", "0"], &["--phases", "0", ">= 1"]),
        (
            &["lambda-max", "--lambda-to", "100"],
            &["--lambda-to", "100", "lambda_cr"],
        ),
        (
            &["simulate", "--set", "control.sample_rate_hz=-5"],
            &["control.sample_rate_hz", "-5", ">= 0"],
        ),
        (
            &["simulate", "--sample-rate-hz", "inf"],
            &["--sample-rate-hz", "inf", ">= 0"],
        ),
        (
            &["analyze", "--set", "modes.cluster_tolerance=0"],
            &["modes.cluster_tolerance", "0", "between 0 and 0.5"],
        ),
        (
            &["analyze", "--set", "modes.cluster_tolerance=-0.01"],
            &["modes.cluster_tolerance", "-0.01", "between 0 and 0.5"],
        ),
        (
            &["analyze", "--set", "plies=[]"],
            &["plies", "[]", "at least one ply"],
        ),
        (
            &["analyze", "--set", "pzt.faces=left"],
            &["faces", "left", "both", "top", "bottom"],
        ),
        (
            &["simulate", "--set", "simulation.integrator=\"euler\""],
            &["integrator", "euler", "adaptive"],
        ),
        (
            &[
                "simulate",
                "--set",
                "simulation.closed_loop_step=\"coarse\"",
            ],
            &[
                "closed_loop_step",
                "coarse",
                "least-damped-if-slow",
                "fastest-root",
                "least-damped-root",
                "integrator",
            ],
        ),
        (
            &["simulate", "--set", "simulation.rtol=0"],
            &["simulation.rtol", "0", "[1e-13, 0.1]"],
        ),
        (
            &["render", "--out", "x.png", "--msaa", "3"],
            &["--msaa", "3", "1 or 4"],
        ),
        (
            &["render", "--out", "x.png", "--contours=-1"],
            &["--contours", "-1", ">= 0"],
        ),
        (
            &["app", "--bench-frames", "0"],
            &["--bench-frames", "0", ">= 1"],
        ),
        (&["integrators", "--target", "0"], &["--target", "0", "> 0"]),
        (
            &["lambda-max", "--set", "control.design_error.lambda=0"],
            &["control.design_error.lambda", "0", "[0.1, 10]"],
        ),
        (
            &["compare", "--set", "control.design_error.gain=1.1"],
            &["control.design_error.gain", "actuator_gain"],
        ),
    ];
    for (args, words) in bad {
        assert_fails_naming(args, words);
    }
    // A patch outside the plate, from a case file.
    let (_, toml, _) = panel(&["case"]);
    let path = scratch("outside.toml");
    std::fs::write(&path, toml.replacen("x1 = 0.075", "x1 = 0.5", 1)).unwrap();
    let (ok, _, err) = panel(&["analyze", "--case", path.to_str().unwrap()]);
    assert!(
        !ok && err.contains("pzt.patches[0].x0..x1")
            && err.contains("0.5")
            && err.contains("plate.a"),
        "{err}"
    );
}

#[test]
fn a_long_simulation_runs_in_bounded_memory_and_streams_its_exports() {
    // The process's own peak memory counter, reported by simulate --json: 4 times the length
    // (1.4 million steps against 340 000) may not cost more than 8 MiB more. Storing the history
    // as the previous release did took 24 bytes a step (25 MiB more here) and far more with --csv.
    let peak = |duration: &str| {
        let v = simulate_for(duration, &[]);
        v["process_peak_rss_kib"].as_u64().expect("VmHWM on Linux")
    };
    let short = peak("400");
    let long = peak("1600");
    assert!(
        long < short + 8 * 1024,
        "peak RSS {short} KiB -> {long} KiB"
    );
    // The streamed CSV and .rrd are whole: a row every 100 steps, and the recording finished.
    let csv = scratch("long.csv");
    let rrd = scratch("long.rrd");
    let v = simulate_for(
        "400",
        &[
            "--csv",
            csv.to_str().unwrap(),
            "--csv-every",
            "100",
            "--rrd",
            rrd.to_str().unwrap(),
        ],
    );
    let steps = v["steps"].as_u64().unwrap() as usize;
    let text = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(text.lines().count(), 1 + 1 + steps / 100);
    assert!(rrd.exists() && !scratch("long.rrd.partial").exists());
}

fn simulate_for(duration: &str, extra: &[&str]) -> serde_json::Value {
    let mut args = vec!["simulate", "--duration-tau", duration, "--json"];
    args.extend_from_slice(extra);
    json(&args)
}

#[test]
fn a_failed_export_leaves_no_file_behind() {
    let dir = scratch("no-such-dir");
    let target = dir.join("nested").join("out.csv");
    let (ok, _, err) = panel(&[
        "analyze",
        "--sweep-lambda",
        "0:10:10",
        "--csv",
        target.to_str().unwrap(),
    ]);
    assert!(!ok && err.contains("cannot write"), "{err}");
    assert!(!target.exists() && !dir.join("nested").exists());
}

/// Sensors and observers through the flags, `--set` and a case file reach the run; wrong ones
/// are errors naming the field.
#[test]
fn an_observer_is_chosen_by_flag_set_or_case_file_and_bad_sensors_are_named() {
    let sensor = "sensors=[{kind=\"displacement\", x_over_a=0.3, y_over_b=0.5, noise=0.0001}]";
    // In the note's basis, where LQR suppresses the limit cycle at lambda = 900.
    let (_, toml, _) = panel(&[
        "case",
        "--preset",
        "paper-note-basis",
        "--set",
        "control.observer=ekf",
        "--set",
        sensor,
        "--set",
        "control.sample_rate_hz=10000",
    ]);
    let path = scratch("ekf.toml");
    std::fs::write(&path, &toml).unwrap();
    for (how, extra) in [
        (
            "flags",
            vec![
                "--observer",
                "ekf",
                "--sensor",
                "displacement:0.3,0.5:0.0001",
                "--sample-rate-hz",
                "10000",
            ],
        ),
        (
            "--set",
            vec![
                "--set",
                "control.observer=ekf",
                "--set",
                sensor,
                "--set",
                "control.sample_rate_hz=10000",
            ],
        ),
        ("case file", vec!["--case", path.to_str().unwrap()]),
    ] {
        let mut args = vec!["--controller", "lqr"];
        if how != "case file" {
            args.extend(["--preset", "paper-note-basis"]);
        }
        args.extend_from_slice(&extra);
        let v = simulate(&args);
        assert_eq!(v["observer"], "ekf", "{how}: {v}");
        assert_eq!(v["control"], "sampled at 10000.000000 Hz", "{how}");
        // The estimate starts at rest, 0.01 w/h from the truth, and converges (rate 1.2 per
        // tau): its RMS error over the run stays below that first 0.01.
        let e = v["estimation_rms_error_w_over_h"].as_f64().unwrap();
        assert!(e > 1e-6 && e < 1e-2, "{how}: {e}");
        assert_eq!(v["suppressed"], true, "{how}: {v}");
    }
    // The estimate goes to the CSV beside the truth.
    let csv = scratch("observed.csv");
    let (ok, _, err) = panel(&[
        "simulate",
        "--duration-tau",
        "5",
        "--observer",
        "kalman",
        "--sensor",
        "strain:0,0.075,0.05,0.25",
        "--sample-rate-hz",
        "10000",
        "--csv",
        csv.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let text = std::fs::read_to_string(&csv).unwrap();
    assert!(text.lines().next().unwrap().ends_with(",w_over_h_estimate"));
    // lambda-max and compare run with the observer and say so.
    let observed = [
        "--observer",
        "kalman",
        "--sensor",
        "displacement:0.3,0.5",
        "--sample-rate-hz",
        "10000",
    ];
    let mut args = vec![
        "lambda-max",
        "--controller",
        "lqr",
        "--lambda-to",
        "600",
        "--resolution",
        "100",
        "--json",
    ];
    args.extend_from_slice(&observed);
    let (ok, out, err) = panel(&args);
    assert!(ok, "{err}");
    assert!(err.contains("the kalman observer"), "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let lmax = v["lambda_max"].as_f64().unwrap();
    // The README's table: 540 for this layout at the default resolution (coarser here).
    assert!(lmax > 300.0 && lmax < 600.0, "{lmax}");
    let mut args = vec!["compare", "--phases", "1", "--json"];
    args.extend_from_slice(&observed);
    let v = json(&args);
    assert_eq!(v["observer"], "kalman", "{v}");
    assert_eq!(v["rows"].as_array().map(Vec::len), Some(3), "{v}");
    let bad: [(&[&str], &[&str]); 7] = [
        (
            &["--sensor", "displacement:1.2,0.5"],
            &["sensors[0].x_over_a", "1.2", "0 to 1"],
        ),
        (
            &["--sensor", "displacement:0.3,0.5:-0.1"],
            &["sensors[0].noise", "-0.1", ">= 0"],
        ),
        (
            &["--sensor", "strain:0.2,0.4,0.05,0.25"],
            &["sensors[0].x0..x1", "0.2..0.4", "plate.a = 0.3"],
        ),
        (
            &["--sensor", "pressure:0.3,0.5"],
            &["--sensor", "pressure", "displacement:X_OVER_A"],
        ),
        (
            &["--observer", "kalman", "--sample-rate-hz", "10000"],
            &["control.observer", "kalman", "[[sensors]]"],
        ),
        (
            &["--observer", "ekf", "--sensor", "displacement:0.3,0.5"],
            &["control.sample_rate_hz", "0", "> 0 Hz"],
        ),
        (
            &["--observer", "luenberger"],
            &["--observer", "luenberger", "kalman"],
        ),
    ];
    for (extra, words) in bad {
        let mut args = vec!["simulate", "--duration-tau", "1"];
        args.extend_from_slice(extra);
        assert_fails_naming(&args, words);
    }
}

/// The rows of a CSV with a `# title` line first: the header's names and the cells.
fn read_csv(path: &std::path::Path) -> (String, Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let title = lines.next().unwrap().to_string();
    assert!(title.starts_with("# paper: 12x6 elements"), "{title}");
    let header: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    let rows = lines
        .filter(|l| !l.starts_with('#'))
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    (title, header, rows)
}

/// Mean absolute channel difference against a committed reference (UPDATE_SNAPSHOTS=1 writes it).
fn assert_matches_reference(image_path: &std::path::Path, reference: &str) {
    let image = image::open(image_path).unwrap().to_rgba8();
    let path = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/snapshots")
        .join(reference);
    if std::env::var_os("UPDATE_SNAPSHOTS").is_some() {
        image.save(&path).unwrap();
    }
    let expected = image::open(&path)
        .unwrap_or_else(|e| panic!("reference {reference} (UPDATE_SNAPSHOTS=1 writes it): {e}"))
        .to_rgba8();
    assert_eq!(image.dimensions(), expected.dimensions(), "{reference}");
    let (mean, far) = common::image_difference(&image, &expected);
    assert!(
        mean < 2.0 && far < 0.01,
        "{reference}: mean difference {mean:.2}/255, {:.2} % of pixels far off",
        100.0 * far
    );
}

// One scenario over every view of one case: split, each part would rebuild the model and
// rerun the views it compares against.
#[allow(clippy::too_many_lines)]
#[test]
fn render_draws_every_explorer_view_and_its_csv_holds_the_cores_numbers() {
    let analysis = json(&["analyze", "--json"]);
    let lambda_cr = analysis["lambda_cr"].as_f64().unwrap();
    let out = |name: &str| scratch(name).to_str().unwrap().to_string();
    // `render --view VIEW ARGS --out VIEW.png --csv VIEW.csv`, which must succeed.
    let render = |view: &str, args: &[&str]| {
        let (png, csv) = (out(&format!("{view}.png")), out(&format!("{view}.csv")));
        let mut all = vec!["render", "--view", view];
        all.extend_from_slice(args);
        all.extend_from_slice(&["--out", &png, "--csv", &csv]);
        let (ok, _, err) = panel(&all);
        assert!(ok, "{err}");
        (png, csv)
    };

    // Root loci: the open-loop branch that loses its damping does so at lambda_cr, and at
    // lambda = 0 the branches are the modal frequencies of `analyze`.
    let (png, csv) = render(
        "loci",
        &["--lambda", "0:600:2", "--width", "800", "--height", "500"],
    );
    assert_matches_reference(std::path::Path::new(&png), "view_loci.png");
    let (_, header, rows) = read_csv(std::path::Path::new(&csv));
    assert_eq!(
        header,
        [
            "loop",
            "branch",
            "m",
            "n",
            "lambda",
            "re_over_omega0",
            "im_over_omega0",
            "damping_ratio"
        ]
    );
    let f = |row: &Vec<String>, i: usize| row[i].parse::<f64>().unwrap();
    let open: Vec<&Vec<String>> = rows.iter().filter(|r| r[0] == "open loop").collect();
    let basis = analysis["modal_basis"].as_array().unwrap();
    for (b, mode) in basis.iter().enumerate() {
        let first = open
            .iter()
            .find(|r| r[1] == (b + 1).to_string() && f(r, 4) == 0.0)
            .unwrap();
        let expected = mode["omega_over_omega0"].as_f64().unwrap();
        assert!(
            (f(first, 6) - expected).abs() < 1e-6 * expected,
            "branch {}",
            b + 1
        );
        assert_eq!(first[2], mode["streamwise_half_waves"].to_string());
    }
    let first_unstable = open
        .iter()
        .filter(|r| f(r, 5) > 1e-9)
        .map(|r| f(r, 4))
        .fold(f64::INFINITY, f64::min);
    assert!(
        first_unstable >= lambda_cr && first_unstable <= lambda_cr + 2.0,
        "first unstable grid lambda {first_unstable} against lambda_cr {lambda_cr}"
    );
    assert!(rows.iter().any(|r| r[0] == "LQR") && rows.iter().any(|r| r[0] == "FL (linearised)"));

    // lambda_max against V_max: the same number as `lambda-max` with the readout's grid.
    let (_, csv) = render("vmax", &["--controller", "lqr", "--v-max", "100,250"]);
    let (_, _, rows) = read_csv(std::path::Path::new(&csv));
    assert_eq!(rows.len(), 2);
    let scan = json(&[
        "lambda-max",
        "--controller",
        "lqr",
        "--first-interval",
        "--resolution",
        &format!("{}", 0.05 * lambda_cr),
        "--tolerance",
        "0.01",
        "--json",
    ]);
    let at_250 = rows.iter().find(|r| r[1] == "250.000").unwrap();
    assert_eq!(at_250[0], "lqr");
    let expected = scan["lambda_max"].as_f64().unwrap();
    assert!(
        (f(at_250, 2) - expected).abs() < 1e-6 * expected,
        "{at_250:?} against {expected}"
    );

    // The map: FL on 2 x 2 cells, every cell computed, lambda_cr of the T0 = 0 row the case's.
    let (png, csv) = render(
        "map",
        &[
            "--set",
            "control.controller=fl",
            "--v-max",
            "100,250",
            "--t0-ratio",
            "0,0.5",
            "--width",
            "800",
            "--height",
            "500",
        ],
    );
    assert_matches_reference(std::path::Path::new(&png), "view_map.png");
    let (title, header, rows) = read_csv(std::path::Path::new(&csv));
    assert!(
        title.contains("fl"),
        "the controller from --set is the map's: {title}"
    );
    assert_eq!(
        header,
        ["t0_ratio", "v_max_v", "lambda_cr", "lambda_max", "note"]
    );
    assert_eq!(rows.len(), 4);
    for row in rows.iter().filter(|r| r[0] == "0.0000") {
        assert!((f(row, 2) - lambda_cr).abs() < 1e-3, "{row:?}");
    }
    // Heating softens the panel: lambda_cr falls at T0 = 0.5 T0_cr.
    let hot = rows.iter().find(|r| r[0] == "0.5000").unwrap();
    assert!(f(hot, 2) < lambda_cr, "{hot:?}");

    // Bifurcation, coarse: open loop at rest below lambda_cr, in flutter above it; LQR at rest.
    let (png, csv) = render(
        "bifurcation",
        &[
            "--lambda",
            "0:600:100",
            "--duration-tau",
            "100",
            "--no-intervals",
            "--width",
            "800",
            "--height",
            "500",
        ],
    );
    assert_matches_reference(std::path::Path::new(&png), "view_bifurcation.png");
    let (_, _, rows) = read_csv(std::path::Path::new(&csv));
    let amplitude = |controller: &str, direction: &str, lambda: &str| {
        let r = rows
            .iter()
            .find(|r| r[0] == controller && r[1] == direction && r[2] == lambda)
            .unwrap_or_else(|| panic!("{controller} {direction} {lambda}"));
        f(r, 3)
    };
    assert_eq!(amplitude("none", "up", "200.000000"), 0.0);
    assert!(amplitude("none", "up", "600.000000") > 0.2);
    assert_eq!(amplitude("lqr", "down", "500.000000"), 0.0);
    // The continuation reaches the same open-loop limit cycle as a fresh run from rest.
    let fresh = json(&[
        "simulate",
        "--set",
        "aero.lambda=600",
        "--duration-tau",
        "150",
        "--json",
    ]);
    let fresh = fresh["lco_amplitude_w_over_h"].as_f64().unwrap();
    let continued = amplitude("none", "down", "600.000000");
    assert!(
        (continued - fresh).abs() < 0.02 * fresh,
        "{continued} against {fresh}"
    );
    // `bifurcation` is the same study: its open-loop branches are the view's, number for number.
    let cli_csv = scratch("bifurcation-cli.csv");
    let diagram = json(&[
        "bifurcation",
        "--lambda",
        "0:600:100",
        "--duration-tau",
        "100",
        "--csv",
        cli_csv.to_str().unwrap(),
        "--json",
    ]);
    let (_, _, cli_rows) = read_csv(&cli_csv);
    let open_rows: Vec<&Vec<String>> = rows.iter().filter(|r| r[0] == "none").collect();
    assert_eq!(cli_rows.iter().collect::<Vec<_>>(), open_rows);
    let branches = diagram["branches"].as_array().unwrap();
    assert_eq!(branches.len(), 2, "up and down");
    assert!(branches.iter().all(|b| b["controller"] == "none"));

    // Placement: the current patch is the case's (lambda_cr of `analyze`), and the move one
    // element longer is the model `analyze` builds with that patch.
    let (_, csv) = render("placement", &["--controller", "fl"]);
    let (_, header, rows) = read_csv(std::path::Path::new(&csv));
    assert_eq!(header[0], "move");
    let row = |name: &str| {
        rows.iter()
            .find(|r| r[0] == name)
            .unwrap_or_else(|| panic!("{name}"))
    };
    assert!((f(row("current"), 6) - lambda_cr).abs() < 1e-3);
    assert!(
        rows.iter().all(|r| r[0] != "upstream"),
        "the patch is at the leading edge"
    );
    let longer = row("longer");
    let moved = json(&[
        "analyze",
        "--set",
        &format!("pzt.patches[0].x1={}", longer[2]),
        "--json",
    ]);
    let expected = moved["lambda_cr"].as_f64().unwrap();
    assert!(
        (f(longer, 6) - expected).abs() < 1e-3 * expected,
        "{longer:?} against {expected}"
    );

    // Mode shapes render; a CSV only where a view has one.
    let (png, csv) = render("modes", &["--width", "900", "--height", "500"]);
    assert_matches_reference(std::path::Path::new(&png), "view_modes.png");
    let (_, _, rows) = read_csv(std::path::Path::new(&csv));
    assert_eq!(rows.len(), basis.len());
    assert_fails_naming(
        &["render", "--csv", &out("x.csv"), "--out", &out("x.png")],
        &["--csv", "--view"],
    );
    assert_fails_naming(
        &[
            "render",
            "--view",
            "map",
            "--v-max",
            "100,abc",
            "--out",
            &out("x.png"),
        ],
        &["--v-max", "100,abc"],
    );
    assert_fails_naming(
        &[
            "render",
            "--view",
            "loci",
            "--lambda",
            "0:600",
            "--out",
            &out("x.png"),
        ],
        &["--lambda", "START:STOP:STEP"],
    );
    assert_fails_naming(
        &[
            "render",
            "--view",
            "loci",
            "--loops",
            "open,xyz",
            "--out",
            &out("x.png"),
        ],
        &["--loops", "xyz"],
    );
    assert_fails_naming(
        &["render", "--view", "sideways", "--out", &out("x.png")],
        &["sideways", "bifurcation"],
    );
    assert_fails_naming(
        &[
            "render",
            "--view",
            "loci",
            "--time-tau",
            "5",
            "--out",
            &out("x.png"),
        ],
        &["--time-tau", "--view panel"],
    );
    assert_fails_naming(
        &[
            "render",
            "--view",
            "map",
            "--contours",
            "0.25",
            "--out",
            &out("x.png"),
        ],
        &["--contours", "panel and modes"],
    );
    assert_fails_naming(
        &["render", "--lambda", "0:100:10", "--out", &out("x.png")],
        &["--lambda", "explorer views"],
    );
    assert_fails_naming(
        &["app", "--bench-during", "map"],
        &["--bench-during", "--bench-frames"],
    );
    assert_fails_naming(
        &["app", "--bench-frames", "5", "--bench-during", "sideways"],
        &["--bench-during", "sideways", "map"],
    );
    assert!(!scratch("x.png").exists(), "a failed render leaves no file");
}

/// `study run --shard K/N` then `study merge` gives, byte for byte, the file the unsharded run
/// writes (the app's and `render --view`'s code path), for a lambda_max map and for the full
/// lambda_max scan, whose merged answer is also `lambda-max --json`'s. A complete shard is
/// skipped on resubmission and a stopped one resumes; parts that do not fit together are errors
/// that name the files or the shard.
// One scenario: the error cases reuse the parts the first half computes.
#[allow(clippy::too_many_lines)]
#[test]
fn study_shards_merge_into_the_unsharded_run() {
    // File names of their own: the tests run in parallel in one scratch folder.
    let file = |name: &str| scratch(&format!("study-{name}"));
    let path = |name: &str| file(name).to_str().unwrap().to_string();
    let read = |name: &str| std::fs::read_to_string(file(name)).unwrap();
    let run = |args: &[&str]| {
        let (ok, _, err) = panel(args);
        assert!(ok, "{args:?} failed: {err}");
        err
    };
    // A 2 x 2 map on 3 shards: shard 0 owns two cells, the others one each.
    let map = ["--view", "map", "--v-max", "40,80", "--t0-ratio", "0,0.5"];
    let with = |extra: &[&str]| -> Vec<String> {
        ["study", "run"]
            .iter()
            .chain(map.iter())
            .chain(extra.iter())
            .map(|s| s.to_string())
            .collect()
    };
    fn argv(v: &[String]) -> Vec<&str> {
        v.iter().map(String::as_str).collect()
    }
    run(&argv(&with(&["--out", &path("map.json")])));
    for k in 0..3 {
        let shard = format!("{k}/3");
        run(&argv(&with(&[
            "--shard",
            &shard,
            "--out",
            &path(&format!("map-{k}.json")),
        ])));
    }
    run(&[
        "study",
        "merge",
        &path("map-2.json"),
        &path("map-0.json"),
        &path("map-1.json"),
        "--out",
        &path("merged.json"),
    ]);
    assert_eq!(
        read("merged.json"),
        read("map.json"),
        "merged map differs from the unsharded one"
    );
    let part: serde_json::Value = serde_json::from_str(&read("map-0.json")).unwrap();
    assert_eq!(part["units_owned"], serde_json::json!([0, 3]));
    assert_eq!(part["complete"], true);

    // The merged file draws as the computed view does, with the same numbers.
    run(&[
        "render",
        "--view",
        "map",
        "--v-max",
        "40,80",
        "--t0-ratio",
        "0,0.5",
        "--out",
        &path("map.png"),
        "--csv",
        &path("map.csv"),
    ]);
    run(&[
        "render",
        "--from",
        &path("merged.json"),
        "--out",
        &path("from.png"),
        "--csv",
        &path("from.csv"),
    ]);
    assert_eq!(read("from.csv"), read("map.csv"));
    assert!(file("from.png").metadata().unwrap().len() > 1000);

    // Resubmitting a complete shard does nothing; a checkpoint resumes to the same part.
    let again = run(&argv(&with(&[
        "--shard",
        "0/3",
        "--out",
        &path("map-0.json"),
    ])));
    assert!(again.contains("already complete"), "{again}");
    let mut stopped = part.clone();
    stopped["complete"] = serde_json::json!(false);
    stopped["results"]["units"]
        .as_array_mut()
        .unwrap()
        .truncate(1);
    std::fs::write(file("map-0.json"), serde_json::to_string(&stopped).unwrap()).unwrap();
    let resumed = run(&argv(&with(&[
        "--shard",
        "0/3",
        "--out",
        &path("map-0.json"),
    ])));
    assert!(
        resumed.contains("resuming shard 0/3 (1 of its units done)"),
        "{resumed}"
    );
    let mut after: serde_json::Value = serde_json::from_str(&read("map-0.json")).unwrap();
    let mut before = part.clone();
    after["wall_s"] = serde_json::json!(0);
    before["wall_s"] = serde_json::json!(0);
    assert_eq!(
        after, before,
        "the resumed part differs from the one run straight through"
    );

    // Parts that do not fit together.
    let merge_fails = |parts: &[&str], words: &[&str]| {
        let mut args = vec!["study".to_string(), "merge".into()];
        args.extend(parts.iter().map(|p| path(p)));
        args.extend(["--out".into(), path("bad.json")]);
        assert_fails_naming(&argv(&args), words);
        assert!(
            !file("bad.json").exists(),
            "a failed merge wrote its output"
        );
    };
    merge_fails(&["map-0.json", "map-1.json"], &["shard 2/3 missing"]);
    merge_fails(
        &["map-0.json", "map-1.json", "map-1.json"],
        &["map-1.json", "both shard 1/3"],
    );
    run(&[
        "study",
        "run",
        "--view",
        "map",
        "--v-max",
        "40,80",
        "--t0-ratio",
        "0,0.4",
        "--shard",
        "2/3",
        "--out",
        &path("other-2.json"),
    ]);
    merge_fails(
        &["map-0.json", "map-1.json", "other-2.json"],
        &["other-2.json", "map-0.json", "different specs"],
    );
    merge_fails(&["map.json"], &["map.json", "not a study part"]);
    let (ok, _, err) = panel(&[
        "study",
        "merge",
        &path("map-0.json"),
        &path("map-1.json"),
        &path("map-2.json"),
        "--out",
        &path("map-1.json"),
    ]);
    assert!(!ok && err.contains("one of the parts"), "{err}");
    assert_eq!(
        serde_json::from_str::<serde_json::Value>(&read("map-1.json")).unwrap()["complete"],
        true
    );
    assert_fails_naming(
        &argv(&with(&["--shard", "0/5", "--out", &path("x.json")])),
        &["--shard", "at most 4 shards"],
    );
    assert_fails_naming(
        &argv(&with(&["--shard", "3/3", "--out", &path("x.json")])),
        &["--shard", "shard 3 does not exist in 3"],
    );
    assert_fails_naming(
        &argv(&with(&["--shard", "1/3", "--out", &path("map-0.json")])),
        &["map-0.json", "shard 0/3", "not shard 1/3"],
    );
    // A part another version of the program computed is not resumed (nor merged).
    let mut older: serde_json::Value = serde_json::from_str(&read("map-0.json")).unwrap();
    older["program"] = "panel-flutter 0.0.9".into();
    std::fs::write(file("older.json"), older.to_string()).unwrap();
    assert_fails_naming(
        &argv(&with(&["--shard", "0/3", "--out", &path("older.json")])),
        &[
            "older.json",
            "computed by panel-flutter 0.0.9",
            "not by this program",
        ],
    );
    let (ok, _, err) = panel(&[
        "study",
        "merge",
        &path("older.json"),
        &path("map-1.json"),
        &path("map-2.json"),
        "--out",
        &path("mixed.json"),
    ]);
    assert!(!ok && err.contains("panel-flutter 0.0.9"), "{err}");
    // A whole study this program computed is complete; one of another program is not, nor
    // one that did not record its program (written before 2026-12-24).
    let again = run(&argv(&with(&["--out", &path("map.json")])));
    assert!(again.contains("already complete"), "{again}");
    let mut older: serde_json::Value = serde_json::from_str(&read("map.json")).unwrap();
    older["program"] = "panel-flutter 0.0.9".into();
    std::fs::write(file("older-whole.json"), older.to_string()).unwrap();
    assert_fails_naming(
        &argv(&with(&["--out", &path("older-whole.json")])),
        &[
            "older-whole.json",
            "computed by panel-flutter 0.0.9",
            "not by this program",
        ],
    );
    older.as_object_mut().unwrap().remove("program");
    std::fs::write(file("unrecorded.json"), older.to_string()).unwrap();
    assert_fails_naming(
        &argv(&with(&["--out", &path("unrecorded.json")])),
        &["unrecorded.json", "an earlier program", "--force"],
    );
    assert_fails_naming(
        &argv(&with(&["--phases", "2", "--out", &path("x.json")])),
        &["--phases", "not a setting of the explorer views"],
    );
    assert_fails_naming(
        &[
            "render",
            "--from",
            &path("map-1.json"),
            "--out",
            &path("x.png"),
        ],
        &["map-1.json", "study merge"],
    );

    // Every study of the core's list is a view of `study run` and of `render`, by its name.
    let (_, render_help, _) = panel(&["render", "--help"]);
    let render_views = render_help
        .split("[possible values: ")
        .nth(1)
        .and_then(|rest| rest.split(']').next())
        .unwrap_or_default()
        .split(", ")
        .collect::<Vec<_>>();
    for kind in panel_flutter_core::explorer::StudyKind::ALL {
        let name = kind.name();
        let (ok, out, err) = panel(&["study", "run", "--view", name, "--dry-run", "--count-only"]);
        assert!(ok, "study run --view {name}: {err}");
        assert!(out.starts_with(&format!("{name} study ")), "{out}");
        assert!(
            render_views.contains(&name),
            "render --view: {render_views:?}"
        );
    }

    // The controller named by the flag, by --set and by a case file: one spec, one hash.
    let hash = |extra: &[&str]| {
        let mut args = vec![
            "study",
            "run",
            "--view",
            "vmax",
            "--v-max",
            "50",
            "--dry-run",
            "--count-only",
        ];
        args.extend_from_slice(extra);
        let (ok, out, err) = panel(&args);
        assert!(ok, "{args:?}: {err}");
        out.split_whitespace()
            .nth(2)
            .unwrap_or_default()
            .to_string()
    };
    std::fs::write(
        file("fl.toml"),
        panel(&["case", "--set", "control.controller=\"fl\""]).1,
    )
    .unwrap();
    let by_flag = hash(&["--controller", "fl"]);
    assert_eq!(by_flag, hash(&["--set", "control.controller=\"fl\""]));
    assert_eq!(by_flag, hash(&["--case", &path("fl.toml")]));
    assert_ne!(by_flag, hash(&["--controller", "lqr"]));

    // The full lambda_max scan in 2 blocks: the grid's boundary falls in one of them.
    let scan = [
        "--view",
        "lambda-max",
        "--controller",
        "lqr",
        "--resolution",
        "150",
        "--lambda-to",
        "900",
    ];
    let scan_run = |extra: &[&str]| {
        let mut args = vec!["study", "run"];
        args.extend_from_slice(&scan);
        args.extend_from_slice(extra);
        run(&args);
    };
    scan_run(&["--out", &path("scan.json")]);
    scan_run(&["--shard", "0/2", "--out", &path("scan-0.json")]);
    scan_run(&["--shard", "1/2", "--out", &path("scan-1.json")]);
    run(&[
        "study",
        "merge",
        &path("scan-0.json"),
        &path("scan-1.json"),
        "--out",
        &path("scan-merged.json"),
    ]);
    assert_eq!(read("scan-merged.json"), read("scan.json"));
    let merged: serde_json::Value = serde_json::from_str(&read("scan-merged.json")).unwrap();
    // The same flags after `--view lambda-max`, given to `lambda-max` itself.
    let mut direct_args = vec!["lambda-max"];
    direct_args.extend_from_slice(&scan[2..]);
    direct_args.push("--json");
    let direct = json(&direct_args);
    let mut outcome = merged["outcome"].clone();
    outcome.as_object_mut().unwrap().remove("kind");
    assert_eq!(
        outcome, direct,
        "the merged scan is not lambda-max's answer"
    );
    assert!(direct["lambda_max"].as_f64().is_some(), "{direct}");
}

/// `control.design_basis` by flag, `--set` or case file: the same run each way; `model` gives
/// the gain in the design basis beside the plant's matrices; a design basis the plant cannot
/// hold is named.
#[test]
fn a_design_basis_is_set_by_flag_set_or_case_file_and_bad_ones_are_named() {
    let plant = [
        "--set",
        "modes.selection=\"coalescence\"",
        "--set",
        "modes.count=8",
        "--controller",
        "lqr",
    ];
    let (_, toml, _) = panel(&[
        "case",
        "--set",
        "modes.selection=\"coalescence\"",
        "--set",
        "modes.count=8",
        "--set",
        "control.design_basis.selection=\"streamwise\"",
        "--set",
        "control.design_basis.count=3",
    ]);
    let path = scratch("design-basis.toml");
    std::fs::write(&path, &toml).unwrap();
    let mut runs = Vec::new();
    for extra in [
        vec!["--design-basis", "streamwise:3"],
        vec![
            "--set",
            "control.design_basis.selection=\"streamwise\"",
            "--set",
            "control.design_basis.count=3",
        ],
        vec!["--case", path.to_str().unwrap(), "--controller", "lqr"],
    ] {
        let mut args: Vec<&str> = if extra[0] == "--case" {
            Vec::new()
        } else {
            plant.to_vec()
        };
        args.extend_from_slice(&extra);
        let mut v = simulate(&args);
        assert_eq!(v["plant_modes"], 8, "{extra:?}");
        assert_eq!(v["design_modes"], 3, "{extra:?}");
        let f = v["out_of_design_energy_fraction"].as_f64().unwrap();
        assert!(f > 0.0 && f < 1.0, "{extra:?}: {f}");
        v["warnings"] = serde_json::Value::Null;
        v["process_peak_rss_kib"] = serde_json::Value::Null;
        runs.push(v);
    }
    assert_eq!(runs[0], runs[1]);
    assert_eq!(runs[0], runs[2]);
    // `plant` is the default: the same run as without the flag, nothing outside the basis.
    let mut with_plant = plant.to_vec();
    with_plant.extend(["--design-basis", "plant"]);
    let mut v = simulate(&with_plant);
    let mut without = simulate(&plant);
    v["process_peak_rss_kib"] = serde_json::Value::Null;
    without["process_peak_rss_kib"] = serde_json::Value::Null;
    assert_eq!(v, without);
    assert_eq!(v["design_modes"], 8);
    assert_eq!(v["out_of_design_energy_fraction"].as_f64(), Some(0.0));

    let mut model_args = vec!["model", "--json", "--design-basis", "streamwise:3"];
    model_args.extend_from_slice(&plant[..4]);
    let m = json(&model_args);
    assert_eq!(
        (m["plant_modes"].clone(), m["design_modes"].clone()),
        (8.into(), 3.into())
    );
    assert_eq!(m["stiffness"].as_array().unwrap().len(), 8);
    let gain = m["lqr"]["gain"].as_array().unwrap();
    assert_eq!(gain[0].as_array().unwrap().len(), 6, "m x 2 design_modes");
    let projection = m["design_basis"]["projection"].as_array().unwrap();
    assert_eq!(projection.len(), 3);
    assert_eq!(projection[0].as_array().unwrap().len(), 8);
    assert_eq!(m["design_basis"]["selection"], "streamwise");
    assert!(json(&["model", "--json"])["design_basis"].is_null());
    // lambda-max and compare run the same design model on the same plant.
    for (command, plant) in [
        (vec!["lambda-max", "--first-interval", "--json"], &plant[..]),
        // (compare runs every controller)
        (
            vec!["compare", "--lambda", "400", "--phases", "1", "--json"],
            &plant[..4],
        ),
    ] {
        let mut args = command.clone();
        args.extend_from_slice(plant);
        args.extend(["--design-basis", "streamwise:3"]);
        let v = json(&args);
        assert_eq!(
            (v["plant_modes"].clone(), v["design_modes"].clone()),
            (8.into(), 3.into()),
            "{command:?}"
        );
    }

    let mut too_many = plant.to_vec();
    too_many.extend(["--design-basis", "9"]);
    let mut args = vec!["simulate"];
    args.extend_from_slice(&too_many);
    assert_fails_naming(
        &args,
        &["control.design_basis.count", "9", "modes.count = 8"],
    );
    assert_fails_naming(
        &[
            "simulate",
            "--controller",
            "lqr",
            "--design-basis",
            "lowest:3",
        ],
        &["control.design_basis", "lowest:3", "12 coalescence"],
    );
    assert_fails_naming(
        &["simulate", "--design-basis", "upwind:3"],
        &[
            "--design-basis",
            "upwind:3",
            "streamwise, lowest, coalescence or flutter-range",
        ],
    );
    assert_fails_naming(
        &[
            "simulate",
            "--controller",
            "fl",
            "--design-basis",
            "streamwise:3",
            "--set",
            "control.omega_n=[1.0,2.0,3.0,4.0,5.0,6.0]",
        ],
        &["control.omega_n", "6 values", "design basis's 3 modes"],
    );
}

#[test]
fn attractor_reports_the_open_loop_motion_and_names_bad_grids() {
    // Below lambda_cr (234) the note-basis panel comes to rest; at lambda 600 it is in a limit
    // cycle, whose largest Lyapunov exponent is 0 and whose peak is the one `simulate` reads.
    let csv = scratch("attractor.csv");
    let report = json(&[
        "attractor",
        "--preset",
        "paper-note-basis",
        "--lambda",
        "100:600:500",
        "--transient-tau",
        "30",
        "--json",
        "--csv",
        csv.to_str().unwrap(),
    ]);
    let rows = report["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2, "{report}");
    assert_eq!(rows[0]["character"], "at-rest", "{}", rows[0]);
    assert!(rows[0]["lyapunov_exponent_per_tau"].as_f64().unwrap() < 0.0);
    assert_eq!(rows[1]["character"], "periodic", "{}", rows[1]);
    let exponent = rows[1]["lyapunov_exponent_per_tau"].as_f64().unwrap();
    assert!(
        exponent.abs() < 0.05,
        "exponent of a limit cycle {exponent}"
    );
    let envelope = rows[1]["envelope_w_over_h"][1].as_f64().unwrap();
    let simulated = json(&[
        "simulate",
        "--preset",
        "paper-note-basis",
        "--set",
        "aero.lambda=600",
        "--duration-tau",
        "130",
        "--json",
    ])["lco_amplitude_w_over_h"]
        .as_f64()
        .unwrap();
    assert!(
        (envelope - simulated).abs() < 0.01 * simulated,
        "envelope {envelope} against simulate's limit-cycle amplitude {simulated}"
    );
    let text = std::fs::read_to_string(&csv).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert!(
        lines[0].starts_with("# paper-note-basis: 12x6 elements"),
        "{text}"
    );
    assert!(
        lines[1].starts_with("lambda,character,lyapunov_exponent_per_tau"),
        "{text}"
    );
    assert_eq!(lines.len(), 4, "{text}");
    assert!(lines[3].starts_with("600,periodic,"), "{text}");
    // The same case through --set is the same report (the motion does not depend on the path).
    let via_set = json(&[
        "attractor",
        "--preset",
        "paper",
        "--set",
        "modes.count=6",
        "--set",
        "modes.selection=\"streamwise\"",
        "--lambda",
        "600:600:1",
        "--transient-tau",
        "30",
        "--json",
    ]);
    assert_eq!(
        via_set["rows"][0]["lyapunov_exponent_per_tau"],
        rows[1]["lyapunov_exponent_per_tau"]
    );
    // A controller named by flag, by --set or in a case file closes the loop after the
    // transient: LQR suppresses the note-basis panel at lambda 600 (README), so the closed loop
    // is at rest and decays (negative exponent), the same on every path.
    let closed = |extra: &[&str]| {
        let mut args = vec![
            "attractor",
            "--lambda",
            "600:600:1",
            "--transient-tau",
            "30",
            "--closed-loop-settle-tau",
            "10",
            "--window-tau",
            "30",
            "--json",
        ];
        args.extend_from_slice(extra);
        json(&args)
    };
    let by_flag = closed(&["--preset", "paper-note-basis", "--controller", "lqr"]);
    assert_eq!(by_flag["controller"], "lqr");
    assert_eq!(by_flag["rows"][0]["controller"], "lqr");
    assert_eq!(by_flag["rows"][0]["character"], "at-rest", "{by_flag}");
    assert!(
        by_flag["rows"][0]["lyapunov_exponent_per_tau"]
            .as_f64()
            .unwrap()
            < 0.0
    );
    let by_set = closed(&[
        "--preset",
        "paper-note-basis",
        "--set",
        "control.controller=\"lqr\"",
    ]);
    assert_eq!(by_set["rows"], by_flag["rows"]);
    let case_file = scratch("attractor-lqr.toml");
    let (ok, toml, err) = panel(&[
        "case",
        "--preset",
        "paper-note-basis",
        "--set",
        "control.controller=\"lqr\"",
    ]);
    assert!(ok, "{err}");
    std::fs::write(&case_file, toml).unwrap();
    let by_file = closed(&["--case", case_file.to_str().unwrap()]);
    assert_eq!(by_file["rows"], by_flag["rows"]);
    assert_fails_naming(
        &["attractor", "--controller", "pid"],
        &["--controller", "pid", "none, lqr or fl"],
    );
    assert_fails_naming(
        &["attractor", "--lambda", "900:600:100"],
        &["--lambda", "900:600:100"],
    );
    assert_fails_naming(
        &["attractor", "--lambda", "300:600:0"],
        &["--lambda", "STEP"],
    );
    assert_fails_naming(
        &["attractor", "--window-tau", "20"],
        &["--window-tau", "20", ">= 25"],
    );
    assert_fails_naming(
        &["attractor", "--transient-tau=-1"],
        &["--transient-tau", "-1", ">= 0"],
    );
    assert_fails_naming(
        &["attractor", "--set", "simulation.integrator=\"adaptive\""],
        &["simulation.integrator", "adaptive", "rk4"],
    );
    assert_fails_naming(
        &["attractor", "--lambda", "0:1e300:1e-10"],
        &["--lambda", "at most 2000"],
    );
}
