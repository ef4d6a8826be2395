//! Control: the Riccati solver against closed forms, LQR, feedback linearisation, saturation,
//! determinism, the suppressible intervals of lambda and their basis dependence, sampling.

use super::*;

use nalgebra::DVector;
use panel_flutter_core::control::{
    closed_loop_matrix, fl_linear_closed_loop, linearised_gain, solve_care, Controller,
    FeedbackLinearisation, Lqr,
};
use panel_flutter_core::experiment::{lambda_max, note_experiment, LambdaMaxOptions, NoteDetail};
use panel_flutter_core::run_control::RunControl;

#[test]
fn riccati_matches_closed_forms() {
    // Scalar: 2 a X - X^2 b^2 / r + q = 0, stabilising root X = r (a + sqrt(a^2 + b^2 q / r)) / b^2.
    let (a, b, q, r) = (1.0, 2.0, 3.0, 0.5);
    let s = solve_care(
        &DMatrix::from_element(1, 1, a),
        &DMatrix::from_element(1, 1, b),
        &DMatrix::from_element(1, 1, q),
        &DMatrix::from_element(1, 1, r),
    )
    .unwrap();
    let exact = r * (a + (a * a + b * b * q / r).sqrt()) / (b * b);
    assert!(
        rel(s.x[(0, 0)], exact) < 1e-12,
        "{} vs {exact}",
        s.x[(0, 0)]
    );
    // Double integrator, Q = I, R = 1: X = [[sqrt 3, 1], [1, sqrt 3]].
    let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]);
    let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
    let s = solve_care(&a, &b, &DMatrix::identity(2, 2), &DMatrix::identity(1, 1)).unwrap();
    let exact = DMatrix::from_row_slice(2, 2, &[3f64.sqrt(), 1.0, 1.0, 3f64.sqrt()]);
    assert!((&s.x - &exact).norm() < 1e-12, "{}", s.x);
}

#[test]
fn lqr_at_lambda_900_has_a_small_residual_and_a_hurwitz_closed_loop() {
    let b = BuiltCase::build(&Case::paper_note_basis()).unwrap();
    let lqr = Lqr::designed(&b.modal, 900.0, 0.0, b.model.case.control.r).unwrap();
    assert!(
        lqr.relative_residual < 1e-9,
        "relative residual {:.3e}",
        lqr.relative_residual
    );
    let eig = lqr.closed_loop_eigenvalues(&b.modal, 900.0, 0.0).unwrap();
    let worst = eig.iter().map(|z| z.re).fold(f64::NEG_INFINITY, f64::max);
    assert!(worst < 0.0, "closed loop not Hurwitz: max Re {worst}");
    // And the open loop it stabilises is unstable there.
    let open = panel_flutter_core::flutter::eigenvalues(&b.modal.state_matrix(900.0, 0.0), "open")
        .unwrap();
    assert!(open.iter().any(|z| z.re > 0.0));
}

#[test]
fn fully_actuated_feedback_linearisation_gives_the_designed_linear_loop() {
    // A synthetic case with one actuator per mode: the law cancels all of the nonlinear, aero
    // and thermal terms, so each mode must follow eta'' + 2 zeta w eta' + w^2 eta = 0.
    let b = BuiltCase::build(&Case::paper_note_basis()).unwrap();
    let m = &b.modal;
    let n = m.n;
    let (zeta, lambda, t0) = (0.1, 900.0, 5.0);
    let omega_n: Vec<f64> = (0..n).map(|i| 20.0 + 10.0 * i as f64).collect();
    let mut fl = FeedbackLinearisation::new(zeta, omega_n.clone());
    let input = DMatrix::from_fn(n, n, |i, j| {
        if i == j {
            1.0 + 0.1 * i as f64
        } else {
            0.05 * (i + j) as f64
        }
    });
    fl.design_with_input(m, input.clone(), lambda, t0).unwrap();
    // RK4 on the full nonlinear modal model, the law evaluated at every stage (continuous time).
    let k = m.stiffness(lambda, t0);
    let c = m.damping(lambda);
    let mut work = m.cubic.work();
    let mut rhs = |eta: &DVector<f64>, vel: &DVector<f64>| -> DVector<f64> {
        let u = fl.commands(m, eta.as_slice(), vel.as_slice()).clone();
        let mut f = vec![0.0; n];
        m.cubic.force(eta.as_slice(), &mut f, &mut work);
        -(&c * vel) - (&k * eta) - DVector::from_vec(f) + &m.thermal * t0 + &input * u
    };
    let mut eta = DVector::zeros(n);
    eta[0] = 1.0 / m.observation[0].abs().max(1e-3);
    let mut vel = DVector::zeros(n);
    let h = 2.0 * PI / omega_n[n - 1] / 400.0;
    let mut history = Vec::new();
    for step in 0..(6.0 * 2.0 * PI / omega_n[0] / h) as usize {
        let k1v = vel.clone();
        let k1a = rhs(&eta, &vel);
        let k2v = &vel + &k1a * (0.5 * h);
        let k2a = rhs(&(&eta + &k1v * (0.5 * h)), &k2v);
        let k3v = &vel + &k2a * (0.5 * h);
        let k3a = rhs(&(&eta + &k2v * (0.5 * h)), &k3v);
        let k4v = &vel + &k3a * h;
        let k4a = rhs(&(&eta + &k3v * h), &k4v);
        eta += (&k1v + &k2v * 2.0 + &k3v * 2.0 + &k4v) * (h / 6.0);
        vel += (&k1a + &k2a * 2.0 + &k3a * 2.0 + &k4a) * (h / 6.0);
        history.push(((step + 1) as f64 * h, eta[0], eta.rows(1, n - 1).norm()));
    }
    // Peaks of mode 1: log decrement gives zeta, spacing gives the damped frequency.
    let peaks: Vec<(f64, f64)> = history
        .windows(3)
        .filter(|w| w[1].1 > w[0].1 && w[1].1 >= w[2].1)
        .map(|w| (w[1].0, w[1].1))
        .collect();
    assert!(peaks.len() >= 3, "peaks {peaks:?}");
    let (t1, a1) = peaks[0];
    let (t2, a2) = peaks[1];
    let delta = (a1 / a2).ln();
    let zeta_measured = delta / (4.0 * PI * PI + delta * delta).sqrt();
    let wd = 2.0 * PI / (t2 - t1);
    let wn_measured = wd / (1.0 - zeta_measured * zeta_measured).sqrt();
    assert!(rel(zeta_measured, zeta) < 0.01, "zeta {zeta_measured}");
    assert!(rel(wn_measured, omega_n[0]) < 0.01, "w_n {wn_measured}");
    // The other modes stay at rest: the loop is decoupled.
    let leak = history.iter().map(|h| h.2).fold(0.0, f64::max);
    assert!(leak < 1e-9, "other modes moved: {leak}");
}

#[test]
fn the_actuator_never_receives_more_than_v_max() {
    let b = BuiltCase::build(&Case::paper_note_basis()).unwrap();
    for controller in ["lqr", "fl"] {
        let c = case(
            Case::paper_note_basis(),
            &[
                &format!("control.controller=\"{controller}\""),
                "aero.lambda=1400",
                "actuator.e_max=2e5",
            ],
        );
        let mut sim = simulation_for(&b, &c.run_spec()).unwrap();
        let (rows, s) = run(
            &mut sim,
            &RunOptions {
                duration_tau: 40.0,
                record_every: 1,
                switch_on_tau: Some(20.0),
                stop_when_decided: false,
                stop_when_failed: false,
            },
            |_| {},
        )
        .unwrap();
        let v_max = c.v_max();
        assert!((v_max - 100.0).abs() < 1e-9);
        let peak = rows.iter().map(|r| r.voltage_v.abs()).fold(0.0, f64::max);
        assert!(peak <= v_max, "{controller}: {peak} V > {v_max} V");
        assert!(rows.iter().all(|r| r.voltages_v.len() == 1));
        if controller == "lqr" {
            assert!(
                s.saturated_fraction > 0.0,
                "the test must drive the actuator into saturation"
            );
        }
    }
    // Six channels: each saturates on its own.
    let six = Case::preset("paper-6ch").unwrap();
    let b6 = BuiltCase::build(&six).unwrap();
    for controller in ["lqr", "fl"] {
        let c = case(
            six.clone(),
            &[
                &format!("control.controller=\"{controller}\""),
                "aero.lambda=900",
            ],
        );
        let mut sim = simulation_for(&b6, &c.run_spec()).unwrap();
        let (rows, s) = run(
            &mut sim,
            &RunOptions {
                switch_on_tau: Some(20.0),
                ..RunOptions::new(30.0)
            },
            |_| {},
        )
        .unwrap();
        let v_max = c.v_max();
        let mut peaks = [0.0f64; 6];
        for r in &rows {
            assert_eq!(r.voltages_v.len(), 6);
            for (p, v) in peaks.iter_mut().zip(&r.voltages_v) {
                assert!(v.abs() <= v_max, "{controller}: {v} V");
                *p = p.max(v.abs());
            }
        }
        assert!(s.saturated_fraction > 0.0, "{controller}: {s:?}");
        for (p, q) in peaks.iter().zip(&s.peak_voltage_per_channel_v) {
            assert!(
                (p - q).abs() < 1e-9,
                "{peaks:?} vs {:?}",
                s.peak_voltage_per_channel_v
            );
        }
        assert!(peaks.iter().filter(|p| **p > 1.0).count() >= 2, "{peaks:?}");
    }
}

#[test]
fn the_same_case_gives_bit_identical_results() {
    let c = case(Case::paper_note_basis(), &["control.controller=\"lqr\""]);
    let go = || {
        let b = BuiltCase::build(&c).unwrap();
        let mut sim = simulation_for(&b, &c.run_spec()).unwrap();
        let (rows, _) = run(
            &mut sim,
            &RunOptions {
                duration_tau: 20.0,
                record_every: 7,
                switch_on_tau: Some(10.0),
                stop_when_decided: false,
                stop_when_failed: false,
            },
            |_| {},
        )
        .unwrap();
        rows.iter()
            .flat_map(|r| {
                std::iter::once(r.w_over_h.to_bits())
                    .chain(std::iter::once(r.voltage_v.to_bits()))
                    .chain(r.eta.iter().map(|e| e.to_bits()))
            })
            .collect::<Vec<u64>>()
    };
    assert_eq!(go(), go());
}

/// Largest real part of the eigenvalues of a state matrix.
fn max_re(a: &DMatrix<f64>) -> f64 {
    panel_flutter_core::flutter::eigenvalues(a, "test")
        .unwrap()
        .iter()
        .map(|z| z.re)
        .fold(f64::NEG_INFINITY, f64::max)
}

/// The stretches of a grid of `step` from `from` to `to` where `holds` is true, each as
/// [first, last] grid point (the last stretch ends at `to`).
fn grid_intervals(from: f64, to: f64, step: f64, holds: impl Fn(f64) -> bool) -> Vec<[f64; 2]> {
    let mut out: Vec<[f64; 2]> = Vec::new();
    let mut open: Option<f64> = None;
    let mut lambda = from;
    while lambda <= to {
        match (holds(lambda), open) {
            (true, None) => open = Some(lambda),
            (false, Some(lo)) => {
                out.push([lo, lambda - step]);
                open = None;
            }
            _ => {}
        }
        lambda += step;
    }
    if let Some(lo) = open {
        out.push([lo, to]);
    }
    out
}

/// The stable intervals of the linearised FL loop on a fine grid of `step`, computed here
/// with a plain loop (independent of the library's scan and bisection).
fn fl_linear_stable_intervals(
    b: &BuiltCase,
    zeta: f64,
    from: f64,
    to: f64,
    step: f64,
) -> Vec<[f64; 2]> {
    let w: Vec<f64> = b.modal.omega2.iter().map(|v| v.sqrt()).collect();
    grid_intervals(from, to, step, |lambda| {
        max_re(&fl_linear_closed_loop(&b.modal, lambda, 0.0, zeta, &w)) < 0.0
    })
}

#[test]
fn feedback_linearisation_suppresses_on_two_separate_intervals_of_lambda() {
    // One channel: the law cancels the dynamics along the modal input only, and the rest of the
    // loop is stable on two separate stretches of lambda. The nonlinear experiment must find
    // both (the old search stopped at the first unsuppressed lambda).
    let c = case(Case::paper_note_basis(), &["control.controller=\"fl\""]);
    let b = BuiltCase::build(&c).unwrap();
    let options = LambdaMaxOptions {
        lambda_to: 600.0,
        resolution: Some(8.0),
        ..Default::default()
    };
    let r = lambda_max(&b, &c.run_spec(), &options, &RunControl::silent()).unwrap();
    assert_eq!(r.intervals.len(), 2, "{:?}", r.intervals);
    let lmax = r.lambda_max.expect("FL suppresses just above lambda_cr");
    assert_eq!(r.intervals[0][0], r.lambda_cr);
    let br = r.bracket.unwrap();
    assert!(
        br[1] - br[0] <= 0.005 * br[0] + 1e-9 && br[0] == lmax,
        "{br:?}"
    );
    // Independent: the linearised loop, scanned on a 0.5 grid, is stable on two intervals, and
    // each suppressible interval lies inside one of them (to 2 %: the nonlinear loop cannot do
    // better than its linearisation about rest, and the limit cycle it starts from may make it
    // do worse near the ends).
    let linear = fl_linear_stable_intervals(&b, c.control.zeta, r.lambda_cr, 600.0, 0.5);
    assert_eq!(linear.len(), 2, "{linear:?}");
    for (nl, lin) in r.intervals.iter().zip(&linear) {
        assert!(
            nl[0] >= lin[0] * 0.98 && nl[1] <= lin[1] * 1.02,
            "suppressed {nl:?} outside the linear stable interval {lin:?}"
        );
        assert!(nl[1] - nl[0] > 0.5 * (lin[1] - lin[0]), "{nl:?} vs {lin:?}");
    }
    assert!(r.intervals[1][0] > 1.5 * lmax, "{:?}", r.intervals);
}

/// Where the open loop linearised about rest is unstable, on a grid of `step` from `from` to `to`.
fn open_loop_unstable_intervals(b: &BuiltCase, from: f64, to: f64, step: f64) -> Vec<[f64; 2]> {
    grid_intervals(from, to, step, |lambda| {
        max_re(&b.modal.state_matrix(lambda, 0.0)) > 1e-9
    })
}

#[test]
fn in_a_converged_basis_the_panel_flutters_restabilises_and_flutters_again() {
    // Two different reductions of the same finite-element model, 8 modes picked by their share
    // of the flutter eigenvector and the 24 lowest modes, must agree on where the linear panel
    // is unstable: from lambda_cr to about 400, stable again, unstable from about 490. The
    // note's 6-mode streamwise basis misses the window (unstable from its lambda_cr on).
    let build =
        |overrides: &[&str]| BuiltCase::build(&case(Case::paper_note_basis(), overrides)).unwrap();
    let coalescence = build(&["modes.selection=\"coalescence\"", "modes.count=8"]);
    let lowest = build(&["modes.selection=\"lowest\"", "modes.count=24"]);
    let streamwise = build(&[]);
    let a = open_loop_unstable_intervals(&coalescence, 200.0, 700.0, 1.0);
    let b = open_loop_unstable_intervals(&lowest, 200.0, 700.0, 1.0);
    assert_eq!(a.len(), 2, "coalescence 8: {a:?}");
    assert_eq!(b.len(), 2, "lowest 24: {b:?}");
    for (x, y) in a.iter().zip(&b) {
        assert!(rel(x[0], y[0]) < 0.05, "{a:?} vs {b:?}");
    }
    assert!(rel(a[0][1], b[0][1]) < 0.05, "{a:?} vs {b:?}");
    assert!(
        (380.0..420.0).contains(&a[0][1]) && a[1][0] - a[0][1] > 50.0,
        "{a:?}"
    );
    let s = open_loop_unstable_intervals(&streamwise, 200.0, 700.0, 1.0);
    assert_eq!(s.len(), 1, "streamwise 6: {s:?}");
    // The stretch the app reports as stable again (bisected) lies between the grid's two
    // unstable intervals, to within one grid step.
    let lambda_cr = flutter_boundary(&coalescence.modal, 0.0)
        .unwrap()
        .unwrap()
        .lambda_cr;
    let stretches = panel_flutter_core::flutter::restabilised_stretches(
        &coalescence.modal,
        0.0,
        lambda_cr,
        700.0,
        0.01 * lambda_cr,
    )
    .unwrap();
    assert_eq!(stretches.len(), 1, "{stretches:?}");
    assert!(
        (stretches[0][0] - a[0][1]).abs() <= 1.0 && (stretches[0][1] - a[1][0]).abs() <= 1.0,
        "{stretches:?} against the grid's {a:?}"
    );
    assert!(panel_flutter_core::flutter::restabilised_stretches(
        &streamwise.modal,
        0.0,
        233.9,
        700.0,
        2.3
    )
    .unwrap()
    .is_empty());
}

#[test]
fn the_flutter_range_basis_keeps_lambda_cr_of_a_larger_basis() {
    // The modes with the largest share in the least-stable root anywhere up to lambda 1500:
    // with 16 of them lambda_cr is within 1 % of the 32 lowest modes' (an independent, larger
    // reduction of the same finite-element model), and the 8 chosen at lambda_cr alone are
    // among them.
    let build =
        |overrides: &[&str]| BuiltCase::build(&case(Case::paper_note_basis(), overrides)).unwrap();
    let range = build(&["modes.selection=\"flutter-range\"", "modes.count=16"]);
    let lowest = build(&["modes.selection=\"lowest\"", "modes.count=32"]);
    let cr = |b: &BuiltCase| flutter_boundary(&b.modal, 0.0).unwrap().unwrap().lambda_cr;
    assert!(
        rel(cr(&range), cr(&lowest)) < 0.01,
        "{} vs {}",
        cr(&range),
        cr(&lowest)
    );
    let coalescence = build(&["modes.selection=\"coalescence\"", "modes.count=8"]);
    let hz = |b: &BuiltCase| -> Vec<f64> { b.modal.modes.iter().map(|m| m.frequency_hz).collect() };
    let in_range = hz(&range);
    for f in hz(&coalescence) {
        assert!(
            in_range.iter().any(|g| rel(*g, f) < 1e-9),
            "{f} Hz not in {in_range:?}"
        );
    }
    assert_eq!(
        panel_flutter_core::basis::FLUTTER_RANGE_TO,
        panel_flutter_core::experiment::LMAX_SCAN_TO
    );
    // The converged lambda_cr the selection computed on its way is the one computed afresh.
    for b in [&range, &coalescence, &lowest] {
        let fresh = panel_flutter_core::analysis::converged_lambda_cr(&b.model).unwrap();
        assert_eq!(b.converged_lambda_cr().unwrap().0, fresh.0);
    }
}

#[test]
fn feedback_linearisations_second_interval_belongs_to_the_six_mode_basis() {
    // The interval above is a property of the note's 6-mode streamwise basis, not of the
    // panel: with 8 streamwise modes (lambda_cr unchanged to 0.01 %) the linearised FL loop is
    // unstable on the whole scan above lambda_cr, and the nonlinear experiment suppresses
    // nowhere. The README reports this dependence on the basis.
    let c6 = case(Case::paper_note_basis(), &["control.controller=\"fl\""]);
    let c8 = case(
        Case::paper_note_basis(),
        &["control.controller=\"fl\"", "modes.count=8"],
    );
    let (b6, b8) = (
        BuiltCase::build(&c6).unwrap(),
        BuiltCase::build(&c8).unwrap(),
    );
    let lambda_cr6 = flutter_boundary(&b6.modal, 0.0).unwrap().unwrap().lambda_cr;
    let lambda_cr8 = flutter_boundary(&b8.modal, 0.0).unwrap().unwrap().lambda_cr;
    assert!(
        rel(lambda_cr8, lambda_cr6) < 1e-3,
        "{lambda_cr6} {lambda_cr8}"
    );
    let in_six = fl_linear_stable_intervals(&b6, c6.control.zeta, lambda_cr6, 600.0, 0.5);
    assert!(
        in_six.iter().any(|i| i[0] < 480.0 && 480.0 < i[1]),
        "{in_six:?}"
    );
    let in_eight = fl_linear_stable_intervals(&b8, c8.control.zeta, lambda_cr8, 600.0, 0.5);
    assert!(
        in_eight.iter().all(|i| i[1] < 1.02 * lambda_cr8),
        "8 modes: {in_eight:?}"
    );
    let options = LambdaMaxOptions {
        lambda_to: 600.0,
        resolution: Some(8.0),
        ..Default::default()
    };
    let r = lambda_max(&b8, &c8.run_spec(), &options, &RunControl::silent()).unwrap();
    assert!(
        r.intervals.iter().all(|i| i[1] < 1.02 * lambda_cr8),
        "8 modes, nonlinear: {:?}",
        r.intervals
    );
}

#[test]
fn a_sample_and_hold_destabilises_a_feedback_linearisation_loop_stable_in_continuous_time() {
    // lambda = 480 lies in FL's second stable interval. Independent of the simulation: the loop
    // linearised about rest, A + B G, is stable, but its zero-order-hold discretisation at
    // 10 kHz, x+ = (Phi + Gamma G) x with [Phi Gamma; 0 I] = exp([A B; 0 0] h), is not.
    let lambda = 480.0;
    let c = case(
        Case::paper_note_basis(),
        &[
            "control.controller=\"fl\"",
            &format!("aero.lambda={lambda}"),
        ],
    );
    let b = BuiltCase::build(&c).unwrap();
    let m = &b.modal;
    let mut fl = FeedbackLinearisation::new(c.control.zeta, Vec::new());
    fl.design(m, lambda, 0.0).unwrap();
    let g = linearised_gain(&mut fl, m);
    assert!(max_re(&closed_loop_matrix(m, lambda, 0.0, &g)) < 0.0);
    let (a, bm) = panel_flutter_core::control::linear_design_model(m, lambda, 0.0);
    let ns = a.nrows();
    let held_radius = |rate_hz: f64| {
        let h = m.omega0 / rate_hz;
        let mut aug = DMatrix::zeros(ns + 1, ns + 1);
        aug.view_mut((0, 0), (ns, ns)).copy_from(&(&a * h));
        aug.view_mut((0, ns), (ns, 1)).copy_from(&(&bm * h));
        let e = aug.exp();
        let phi = e.view((0, 0), (ns, ns)).into_owned();
        let gamma = e.view((0, ns), (ns, 1)).into_owned();
        panel_flutter_core::flutter::eigenvalues(&(phi + gamma * &g), "held loop")
            .unwrap()
            .iter()
            .map(|z| z.norm())
            .fold(0.0, f64::max)
    };
    assert!(held_radius(1e4) > 1.0, "{}", held_radius(1e4));
    assert!(held_radius(1e5) < 1.0, "{}", held_radius(1e5));
    // The simulations agree: continuous control suppresses the limit cycle, the 10 kHz
    // sample-and-hold (10 integration steps per sample) does not.
    let outcome = |extra: &[&str]| {
        let mut o = vec![
            "control.controller=\"fl\"".to_string(),
            format!("aero.lambda={lambda}"),
        ];
        o.extend(extra.iter().map(|s| s.to_string()));
        let c = Case::paper_note_basis().with_overrides(&o).unwrap();
        let mut sim = simulation_for(&b, &c.run_spec()).unwrap();
        let (_, s) = run(
            &mut sim,
            &RunOptions {
                record_every: usize::MAX,
                switch_on_tau: Some(60.0),
                ..RunOptions::new(100.0)
            },
            |_| {},
        )
        .unwrap();
        s
    };
    let continuous = outcome(&[]);
    assert_eq!(continuous.suppressed, Some(true), "{continuous:?}");
    assert_eq!(continuous.control, "continuous");
    let dt = format!("simulation.dt_tau={}", m.omega0 / 1e4 / 10.0);
    let held = outcome(&["control.sample_rate_hz=10000", &dt]);
    assert_eq!(held.suppressed, Some(false), "{held:?}");
    assert!(held.last_check_peak_w_over_h > 0.1, "{held:?}");
}

#[test]
fn continuous_control_keeps_the_integrators_order_and_a_held_voltage_does_not() {
    // LQR switched on at w/h = 1 at lambda 900 (saturated at first), w/h at tau = 0.5 against a
    // fine RK4 reference. Evaluated at every Newton iterate, the closed loop keeps Newmark's
    // second order (measured 2.0 between dt = 1e-3 and 5e-4); held over each step, the voltage
    // lags by up to a step and the error is first order (0.9).
    let b = BuiltCase::build(&Case::paper_note_basis()).unwrap();
    let w_end = |integrator: &str, dt: f64, held: bool| {
        let mut o = vec![
            "control.controller=\"lqr\"".to_string(),
            format!("simulation.integrator=\"{integrator}\""),
            format!("simulation.dt_tau={dt}"),
            "simulation.initial_w_over_h=1.0".to_string(),
        ];
        if held {
            o.push(format!("control.sample_rate_hz={}", b.modal.omega0 / dt));
        }
        let c = Case::paper_note_basis().with_overrides(&o).unwrap();
        let mut sim = simulation_for(&b, &c.run_spec()).unwrap();
        sim.switch_controller(true);
        sim.advance_to(0.5).unwrap();
        sim.w_over_h()
    };
    let dt = 1.0e-3;
    let reference = w_end("rk4", dt / 32.0, false);
    let err = |dt: f64, held: bool| (w_end("newmark", dt, held) - reference).abs();
    let continuous_order = (err(dt, false) / err(dt / 2.0, false)).log2();
    let held_order = (err(dt, true) / err(dt / 2.0, true)).log2();
    assert!(
        continuous_order > 1.8,
        "continuous order {continuous_order}"
    );
    assert!(held_order < 1.3, "held order {held_order}");
}

#[test]
fn lqr_peak_voltage_depends_on_where_in_the_limit_cycle_it_comes_on() {
    let c = case(Case::paper_note_basis(), &["control.controller=\"lqr\""]);
    let b = BuiltCase::build(&c).unwrap();
    let e = note_experiment(&b, &c.run_spec(), 900.0, 8, NoteDetail::FullWithDemand).unwrap();
    assert_eq!(e.trials.len(), 8);
    assert!(e.trials.iter().all(|t| t.suppressed), "{:?}", e.trials);
    // The phases span one period of the open-loop limit cycle, whose frequency an independent
    // open-loop run reads from its mean crossings.
    let mut open = case(Case::paper_note_basis(), &[]);
    open.control.controller = panel_flutter_core::case::ControllerKind::None;
    let mut sim = simulation_for(&b, &open.run_spec()).unwrap();
    let s = run_summary(&mut sim, 100.0).unwrap();
    let period = 2.0 * PI / s.lco_omega_over_omega0.unwrap();
    assert!(
        rel(e.period_tau.unwrap(), period) < 0.01,
        "{:?} vs {period}",
        e.period_tau
    );
    for (k, t) in e.trials.iter().enumerate() {
        assert!((t.phase - k as f64 / 8.0).abs() < 0.02, "{t:?}");
    }
    // The unsaturated command along the orbit exceeds V_max, so some switch-ons saturate at
    // once, while others start where the command is small: the peak spreads over phases.
    let v_max = c.v_max();
    assert!(e.demand_peak_v.unwrap() > v_max, "{:?}", e.demand_peak_v);
    let p = e.peak_voltage_v.unwrap();
    assert!(p.max <= v_max && (p.max - v_max).abs() < 1e-9, "{p:?}");
    assert!(p.min < 0.9 * p.max, "no spread over phases: {p:?}");
}

#[test]
fn six_channels_make_feedback_linearisation_exact_with_the_designed_poles() {
    let c = Case::preset("paper-6ch").unwrap();
    let b = BuiltCase::build(&c).unwrap();
    let m = &b.modal;
    assert_eq!(m.channels(), 6);
    let cond = m.input_condition_number();
    assert!(cond.is_finite() && cond < 50.0, "condition number {cond}");
    // With m = N the projector is the identity: the linearised loop has exactly the target
    // poles -zeta w +- i w sqrt(1 - zeta^2) (closed form), at any lambda.
    let zeta = c.control.zeta;
    let w: Vec<f64> = m.omega2.iter().map(|v| v.sqrt()).collect();
    let mut expected: Vec<(f64, f64)> = w
        .iter()
        .flat_map(|w| {
            let wd = w * (1.0 - zeta * zeta).sqrt();
            [(-zeta * w, wd), (-zeta * w, -wd)]
        })
        .collect();
    let sort =
        |v: &mut Vec<(f64, f64)>| v.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    sort(&mut expected);
    let mut fl = FeedbackLinearisation::new(zeta, Vec::new());
    fl.design(m, 900.0, 0.0).unwrap();
    let g = linearised_gain(&mut fl, m);
    for a in [
        fl_linear_closed_loop(m, 900.0, 0.0, zeta, &w),
        closed_loop_matrix(m, 900.0, 0.0, &g),
    ] {
        let mut got: Vec<(f64, f64)> = panel_flutter_core::flutter::eigenvalues(&a, "fl")
            .unwrap()
            .iter()
            .map(|z| (z.re, z.im))
            .collect();
        sort(&mut got);
        for (g, e) in got.iter().zip(&expected) {
            let scale = e.0.hypot(e.1);
            assert!(
                (g.0 - e.0).abs() < 1e-6 * scale && (g.1 - e.1).abs() < 1e-6 * scale,
                "{g:?} vs {e:?}"
            );
        }
    }
    // LQR with six inputs: small Riccati residual and a Hurwitz loop.
    let lqr = Lqr::designed(m, 900.0, 0.0, c.control.r).unwrap();
    assert_eq!(lqr.gain.nrows(), 6);
    assert!(lqr.relative_residual < 1e-10, "{}", lqr.relative_residual);
    let eig = lqr.closed_loop_eigenvalues(m, 900.0, 0.0).unwrap();
    assert!(eig.iter().all(|z| z.re < 0.0));
}

#[test]
fn a_suppressed_run_never_reaches_subnormal_numbers() {
    // LQR from the start at lambda 900 for 1000 tau: the state decays by some 300 orders of
    // magnitude. Without the flush to zero it ends near 5e-320, where every operation is slow
    // (8.5 s for this run against 0.95 s open loop); with it every coordinate is either zero or
    // a normal number at every step.
    let c = case(Case::paper_note_basis(), &["control.controller=\"lqr\""]);
    let b = BuiltCase::build(&c).unwrap();
    let mut sim = simulation_for(&b, &c.run_spec()).unwrap();
    sim.switch_controller(true);
    let mut subnormal = 0u64;
    while sim.tau() < 1000.0 {
        sim.step().unwrap();
        subnormal += sim
            .eta()
            .iter()
            .chain(sim.eta_dot())
            .filter(|v| v.is_subnormal())
            .count() as u64;
    }
    assert_eq!(subnormal, 0);
    assert!(sim.eta().iter().all(|v| *v == 0.0), "{:?}", sim.eta());
}

/// `control.design_basis`: the controller designed on its own basis, the plant in the case's.
mod design_basis {
    use super::*;

    fn controlled_run(case: &Case, duration_tau: f64) -> (Vec<f64>, experiment::RunSummary) {
        let built = BuiltCase::build(case).unwrap();
        let mut sim = simulation_for(&built, &case.run_spec()).unwrap();
        let (rows, summary) = run(&mut sim, &RunOptions::new(duration_tau), |_| {}).unwrap();
        (rows.iter().map(|r| r.w_over_h).collect(), summary)
    }

    use panel_flutter_core::experiment;

    #[test]
    fn a_design_basis_equal_to_the_plants_gives_the_same_run_bit_for_bit() {
        // The plant's basis named explicitly (selection and count), or by count alone, is the
        // plant's: no projection, the same numbers as without the setting.
        let plain = case(
            Case::paper_note_basis(),
            &["control.controller=lqr", "aero.lambda=900"],
        );
        let (reference, s) = controlled_run(&plain, 20.0);
        assert_eq!((s.plant_modes, s.design_modes), (6, 6));
        for overrides in [
            vec![
                "control.design_basis.selection=\"streamwise\"",
                "control.design_basis.count=6",
            ],
            vec!["control.design_basis.count=6"],
        ] {
            let mut o = vec!["control.controller=lqr", "aero.lambda=900"];
            o.extend(overrides.iter().copied());
            let c = case(Case::paper_note_basis(), &o);
            assert!(BuiltCase::build(&c).unwrap().design.is_none(), "{o:?}");
            let (w, s) = controlled_run(&c, 20.0);
            assert_eq!(w, reference, "{o:?}");
            assert_eq!(s.out_of_design_energy_fraction, 0.0);
        }
    }

    #[test]
    fn a_plant_with_only_the_design_modes_has_no_energy_outside_them() {
        // The lowest two modes of the paper panel are its first two streamwise ones, found by
        // two different selections (and eigen-solves): the projection is a signed identity, so
        // the run equals the plant-basis design's to rounding and no energy lies outside.
        let plant = [
            "modes.selection=\"lowest\"",
            "modes.count=2",
            "control.controller=lqr",
            "aero.lambda=900",
        ];
        let (reference, _) = controlled_run(&case(Case::paper_note_basis(), &plant), 20.0);
        let mut o = plant.to_vec();
        o.push("control.design_basis.selection=\"streamwise\"");
        let c = case(Case::paper_note_basis(), &o);
        let built = BuiltCase::build(&c).unwrap();
        let design = built.design.as_ref().expect("a projected design model");
        for (i, v) in design.projection.iter().enumerate() {
            let expected = if i % 3 == 0 { 1.0 } else { 0.0 };
            assert!(
                (v.abs() - expected).abs() < 1e-6,
                "projection {}",
                design.projection
            );
        }
        let (w, s) = controlled_run(&c, 20.0);
        assert_eq!((s.plant_modes, s.design_modes), (2, 2));
        assert!(
            s.out_of_design_energy_fraction < 1e-12,
            "{}",
            s.out_of_design_energy_fraction
        );
        let scale = reference.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for (a, b) in w.iter().zip(&reference) {
            assert!((a - b).abs() < 1e-6 * scale, "{a} vs {b}");
        }
    }

    #[test]
    fn a_six_mode_design_runs_on_a_24_mode_plant_and_leaves_energy_outside_it() {
        // The note's 6 streamwise modes as the design model of a 24-mode coalescence plant:
        // the plant keeps modes the controller does not know, and some energy goes there.
        for controller in ["lqr", "fl"] {
            let c = case(
                Case::paper_note_basis(),
                &[
                    "modes.selection=\"coalescence\"",
                    "modes.count=24",
                    "control.design_basis.selection=\"streamwise\"",
                    "control.design_basis.count=6",
                    &format!("control.controller={controller}"),
                    "aero.lambda=400",
                ],
            );
            let (w, s) = controlled_run(&c, 10.0);
            assert_eq!((s.plant_modes, s.design_modes), (24, 6), "{controller}");
            assert!(w.iter().all(|v| v.is_finite()));
            let f = s.out_of_design_energy_fraction;
            assert!(f > 1e-6 && f < 1.0, "{controller}: fraction {f}");
        }
    }

    #[test]
    fn a_design_basis_the_plant_cannot_hold_is_refused_naming_the_field() {
        let e = Case::paper_note_basis()
            .with_overrides(&["control.design_basis.count=7".to_string()])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("control.design_basis.count") && e.contains('7'),
            "{e}"
        );
        // The (1,2) mode is among the lowest three but not among the plant's streamwise modes.
        let outside = case(
            Case::paper_note_basis(),
            &[
                "control.design_basis.selection=\"lowest\"",
                "control.design_basis.count=3",
            ],
        );
        let Err(e) = BuiltCase::build(&outside) else {
            panic!("lowest:3 built as a design basis of 6 streamwise modes");
        };
        let e = e.to_string();
        assert!(
            e.contains("control.design_basis") && e.contains("lowest:3"),
            "{e}"
        );
    }
}

#[test]
fn rk4s_closed_loop_keeps_the_open_loops_step_and_its_answer() {
    // In the default basis (12 coalescence modes) LQR leaves its least-damped closed-loop root
    // near 160 omega0, where 40 steps a period would ask for about 0.001 tau. That root decays
    // at 1.1 a tau, and RK4 at the open loop's step decays it within 10 % of that rate, so
    // the step stays the open loop's at lambda 700.
    // The answer at that step is checked against the same loop at a quarter of it: LQR
    // switched on at w/h = 1 (saturated at first), w/h and the voltage over 12 tau. Under
    // the old rule (40 steps a period of the closed loop too) the first assertion fails.
    let overrides = [
        "control.controller=\"lqr\"",
        "aero.lambda=700",
        "simulation.initial_w_over_h=1.0",
    ];
    let c = case(Case::paper(), &overrides);
    let b = BuiltCase::build(&c).unwrap();
    let mut sim = simulation_for(&b, &c.run_spec()).unwrap();
    let open_step = sim.dt();
    sim.switch_controller(true);
    assert_eq!(sim.dt(), open_step, "the closed loop's step");
    // Whole steps, so that both runs are read at the same instants (every 100 coarse steps).
    let trace = |sim: &mut panel_flutter_core::simulation::Simulation, steps_per_sample: usize| {
        let mut out = Vec::new();
        while sim.tau() < 12.0 {
            for _ in 0..steps_per_sample {
                sim.step().unwrap();
            }
            out.push((sim.tau(), sim.w_over_h(), sim.voltage()));
        }
        out
    };
    let coarse = trace(&mut sim, 100);
    let fine_case = case(
        Case::paper(),
        &[
            overrides[0],
            overrides[1],
            overrides[2],
            &format!("simulation.dt_tau={}", open_step / 4.0),
        ],
    );
    let mut fine = simulation_for(&b, &fine_case.run_spec()).unwrap();
    fine.switch_controller(true);
    let fine = trace(&mut fine, 400);
    assert_eq!(coarse.len(), fine.len());
    let mut largest = [0.0f64; 3];
    for (a, b) in coarse.iter().zip(&fine) {
        largest[0] = largest[0].max((a.0 - b.0).abs());
        largest[1] = largest[1].max((a.1 - b.1).abs());
        largest[2] = largest[2].max((a.2 - b.2).abs());
    }
    let [t_err, w_err, v_err] = largest;
    assert!(t_err < 1e-9, "the two runs read at {t_err} tau apart");
    // Measured: 0.0042 (0.4 % of the switch-on amplitude; 0.0003 at the old rule's 0.00098
    // tau) and 2.4 V. The open loop at the same step drifts further from its own fine run
    // over the same 12 tau (0.026 of its 2.1, mostly phase).
    assert!(w_err < 0.01, "w/h {w_err} from the fine step's");
    assert!(
        v_err < 0.02 * c.v_max(),
        "voltage {v_err} V from the fine step's"
    );
    // The closed loop's fastest root still bounds the step: a gain made cheap in voltage
    // (control.r 1e4 times smaller) puts that root past what the open loop's step allows.
    let hot = case(
        Case::paper(),
        &[overrides[0], overrides[1], "control.r=3e-6"],
    );
    let mut hot = simulation_for(&b, &hot.run_spec()).unwrap();
    hot.switch_controller(true);
    let a = hot.closed_loop_matrix().unwrap();
    let rho = panel_flutter_core::flutter::eigenvalues(&a, "test")
        .unwrap()
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max);
    let bound = 2.0 * PI / rho / 8.0;
    assert!(bound < open_step, "the bound {bound} does not bind");
    assert!(rel(hot.dt(), bound) < 1e-12, "{} against {bound}", hot.dt());
}

#[test]
fn a_spilled_over_root_near_zero_damping_keeps_the_resolving_step() {
    // LQR designed on 12 coalescence modes, run on the 24-mode plant: at lambda 480 the
    // linearised closed loop's least-damped root is a mode the design does not know, at 187
    // omega0 and decaying at only 0.05 a tau. RK4 at the open loop's step would damp it by
    // about as much again, so the step resolves it (40 steps a period), 3.3 times finer than
    // the open loop's.
    let c = case(
        Case::paper(),
        &[
            "modes.count=24",
            "control.controller=\"lqr\"",
            "control.design_basis.selection=\"coalescence\"",
            "control.design_basis.count=12",
            "aero.lambda=480",
        ],
    );
    let b = BuiltCase::build(&c).unwrap();
    let mut sim = simulation_for(&b, &c.run_spec()).unwrap();
    let open_step = sim.dt();
    sim.switch_controller(true);
    let a = sim.closed_loop_matrix().unwrap();
    let roots = panel_flutter_core::flutter::eigenvalues(&a, "test").unwrap();
    let top = roots.iter().map(|z| z.re).fold(f64::NEG_INFINITY, f64::max);
    let least_damped = roots
        .iter()
        .filter(|z| z.re >= top - 1e-9)
        .map(|z| z.im.abs())
        .fold(0.0, f64::max);
    assert!(top < 0.0 && top > -0.1, "decay rate {top}");
    assert!((least_damped - 187.0).abs() < 2.0, "{least_damped}");
    let resolving = 2.0 * PI / least_damped / 40.0;
    assert!(
        rel(sim.dt(), resolving) < 1e-12,
        "{} against {resolving}",
        sim.dt()
    );
    assert!(
        sim.dt() < open_step / 3.0,
        "{} against {open_step}",
        sim.dt()
    );
}
