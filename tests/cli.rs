//! The command line as a user runs it: the resolved case round-trips, every JSON report has its
//! documented keys, exports land whole, and wrong input is an error that names the key, the
//! value and what is allowed (never a panic).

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
    let v = json(&["analyze", "--json"]);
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
    let basis = v["modal_basis"].as_array().unwrap();
    assert_eq!(basis.len(), 6);
    assert!(basis
        .iter()
        .all(|m| m["spanwise_half_waves"] == 1 && m["frequency_hz"].as_f64().unwrap() > 0.0));
    let csv = scratch("loci.csv");
    let (ok, _, err) = panel(&[
        "analyze",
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
        "tau,t_s,w_over_h,voltage_v,eta_1,eta_2,eta_3,eta_4,eta_5,eta_6"
    );
    let steps = v["steps"].as_u64().unwrap() as usize;
    assert_eq!(text.lines().count(), 1 + 1 + steps / 10);
}

#[test]
fn model_and_lambda_max_report_their_keys() {
    let v = json(&["model", "--json"]);
    let n = v["input"].as_array().unwrap().len();
    assert_eq!(v["stiffness"].as_array().unwrap().len(), n);
    assert_eq!(
        v["damping"].as_array().unwrap()[0]
            .as_array()
            .unwrap()
            .len(),
        n
    );
    assert_eq!(v["lqr"]["gain"].as_array().unwrap().len(), 2 * n);
    assert_eq!(v["lqr"]["q"].as_array().unwrap().len(), 2 * n);
    assert_eq!(
        v["lqr"]["closed_loop_eigenvalues"]
            .as_array()
            .unwrap()
            .len(),
        2 * n
    );
    assert!(v["lqr"]["r"].as_f64().unwrap() > 0.0);
    let v = json(&["lambda-max", "--controller", "fl", "--json"]);
    for key in [
        "lambda_max",
        "bracket",
        "lambda_cr",
        "v_max_v",
        "controller",
    ] {
        assert!(v.get(key).is_some(), "missing {key}");
    }
    assert_eq!(v["controller"], "fl");
    let b = v["bracket"].as_array().unwrap();
    assert!(b[0].as_f64().unwrap() < b[1].as_f64().unwrap());
}

#[test]
fn wrong_input_is_an_error_naming_key_value_and_what_is_allowed() {
    let bad: [(&[&str], &[&str]); 9] = [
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
    ];
    for (args, words) in bad {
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
