//! Nonlinear motion: the Duffing coefficient, limit cycles against the reference, energy
//! conservation, the integrators against each other, typed divergence.

use super::*;

#[test]
fn single_mode_duffing_coefficient_and_frequency_ratio() {
    let b = iso(&[
        "mesh.nx=24",
        "mesh.ny=24",
        "modes.count=1",
        "observation.x_over_a=0.5",
        "aero.lambda=0",
    ]);
    let m = &b.modal;
    let phi_c = m.observation[0];
    let p = m.cubic.pair_index(0, 0);
    // eta'' + w^2 eta + 2 C eta^3 = 0 and W/h = phi_c eta: kappa = 2 C / (w^2 phi_c^2).
    let kappa = 2.0 * m.cubic.coefficient(p, p) / (m.omega2[0] * phi_c * phi_c);
    assert!(rel(kappa, 1.323) < 0.01, "kappa {kappa}");
    // Released from W/h = 1 at rest: the period gives omega_NL / omega_L = 1.404 (exact Duffing).
    for integrator in [IntegratorKind::Newmark, IntegratorKind::Rk4] {
        let mut c = b.model.case.clone();
        c.simulation.integrator = integrator;
        c.simulation.initial_w_over_h = 1.0;
        let mut sim = simulation_for(&b, &c.run_spec()).unwrap();
        let (rows, _) = run(
            &mut sim,
            &RunOptions {
                duration_tau: 5.0,
                record_every: 1,
                switch_on_tau: None,
                stop_when_decided: false,
                stop_when_failed: false,
            },
            |_| {},
        )
        .unwrap();
        let taus: Vec<f64> = rows.iter().map(|r| r.tau).collect();
        let ws: Vec<f64> = rows.iter().map(|r| r.w_over_h).collect();
        let peak = ws.iter().fold(0.0f64, |m, w| m.max(w.abs()));
        assert!(rel(peak, 1.0) < 1e-3, "amplitude stays 1: {peak}");
        let omega = crossing_frequency(&taus, &ws, 0.0).unwrap();
        let ratio = omega / m.omega2[0].sqrt();
        assert!(rel(ratio, 1.404) < 0.01, "{integrator:?}: ratio {ratio}");
    }
}

#[test]
fn isotropic_limit_cycle_at_lambda_800_matches_the_reference() {
    // physics.md: 6 modes, c_a = 0.01, lambda = 800: W_max/h = 1.055 at (0.75a, 0.5b), 55.6 omega0.
    let b = iso(&[
        "mesh.nx=24",
        "mesh.ny=12",
        "aero.ca=0.01",
        "aero.lambda=800",
    ]);
    let c = b.model.case.clone();
    let mut sim = simulation_for(&b, &c.run_spec()).unwrap();
    let s = run_summary(&mut sim, 100.0).unwrap();
    assert!(s.settled);
    assert!(
        rel(s.lco_amplitude_w_over_h, 1.055) < 0.03,
        "W_max/h {}",
        s.lco_amplitude_w_over_h
    );
    let w = s.lco_omega_over_omega0.unwrap();
    assert!(rel(w, 55.6) < 0.03, "omega {w}");
}

#[test]
fn perturbations_decay_below_the_flutter_boundary_and_grow_above_it() {
    let b = iso(&["aero.ca=0.01"]);
    let lcr = flutter_boundary(&b.modal, 0.0).unwrap().unwrap().lambda_cr;
    for (factor, grows) in [(0.9, false), (1.1, true)] {
        let mut c = b.model.case.clone();
        c.aero.lambda = factor * lcr;
        let mut sim = simulation_for(&b, &c.run_spec()).unwrap();
        let s = run_summary(&mut sim, 200.0).unwrap();
        let start = c.simulation.initial_w_over_h;
        if grows {
            assert!(
                s.final_amplitude_w_over_h > 10.0 * start,
                "lambda {}: {}",
                c.aero.lambda,
                s.final_amplitude_w_over_h
            );
        } else {
            assert!(
                s.final_amplitude_w_over_h < 0.1 * start,
                "lambda {}: {}",
                c.aero.lambda,
                s.final_amplitude_w_over_h
            );
        }
    }
}

#[test]
fn undamped_nonlinear_motion_conserves_energy_over_1000_periods() {
    let b = iso(&["aero.lambda=0", "aero.ca=0"]);
    let period = 2.0 * PI / b.modal.omega2[0].sqrt();
    // RK4 loses energy at O(h^4) per period; average-acceleration Newmark conserves it exactly
    // only for linear forces, and for the cubic ones keeps a bounded O(h^2) error.
    for (integrator, bound) in [(IntegratorKind::Rk4, 1e-4), (IntegratorKind::Newmark, 1e-3)] {
        let mut c = b.model.case.clone();
        c.simulation.integrator = integrator;
        c.simulation.initial_w_over_h = 1.0;
        // 20 steps per period of the fastest mode (the cubic terms feed all of them).
        let fastest = b.modal.omega2.max().sqrt();
        c.simulation.dt_tau = 2.0 * PI / fastest / 20.0;
        let mut sim = simulation_for(&b, &c.run_spec()).unwrap();
        let e0 = sim.energy();
        let mut drift = 0.0f64;
        for k in 1..=10 {
            sim.advance_to(100.0 * k as f64 * period).unwrap();
            drift = drift.max((sim.energy() - e0).abs() / e0);
        }
        assert!(drift < bound, "{integrator:?}: relative energy drift {drift:.3e} over 1000 periods (bound {bound:.0e})");
    }
}

#[test]
fn both_integrators_converge_to_the_same_limit_cycle() {
    let amplitude = |integrator: IntegratorKind, dt: f64| {
        let b = iso(&["aero.ca=0.01", "aero.lambda=800"]);
        let mut c = b.model.case.clone();
        c.simulation.integrator = integrator;
        c.simulation.dt_tau = dt;
        let mut sim = simulation_for(&b, &c.run_spec()).unwrap();
        run_summary(&mut sim, 60.0).unwrap().lco_amplitude_w_over_h
    };
    let coarse =
        (amplitude(IntegratorKind::Newmark, 2e-3) - amplitude(IntegratorKind::Rk4, 2e-3)).abs();
    let fine =
        (amplitude(IntegratorKind::Newmark, 5e-4) - amplitude(IntegratorKind::Rk4, 5e-4)).abs();
    assert!(fine < 1e-3, "difference at dtau = 5e-4: {fine}");
    assert!(
        fine < coarse,
        "the difference shrinks with the step: {coarse} -> {fine}"
    );
}

/// The adaptive Dormand-Prince integrator on the default panel's limit cycle (lambda 900):
/// at its default tolerance the amplitude is within 1e-4 (w/h) of the same integrator at
/// rtol 1e-10, a looser tolerance misses by more, and RK4 at its default step and Newmark at a
/// quarter of its default step agree with it within 1e-3 of the amplitude. With LQR acting
/// (continuously, and sampled at 50 kHz) it suppresses the limit cycle as the others do.
#[test]
fn the_adaptive_integrator_meets_its_tolerance_and_agrees_with_rk4_and_newmark() {
    let built = BuiltCase::build(&Case::paper_note_basis()).unwrap();
    let amplitude = |integrator: IntegratorKind, rtol: f64, dt_factor: f64| {
        let mut c = Case::paper_note_basis();
        c.simulation.integrator = integrator;
        c.simulation.rtol = rtol;
        let mut sim = simulation_for(&built, &c.run_spec()).unwrap();
        if dt_factor != 1.0 {
            c.simulation.dt_tau = sim.dt() * dt_factor;
            sim = simulation_for(&built, &c.run_spec()).unwrap();
        }
        run_summary(&mut sim, 400.0).unwrap().lco_amplitude_w_over_h
    };
    let reference = amplitude(IntegratorKind::Adaptive, 1e-10, 1.0);
    let default = amplitude(
        IntegratorKind::Adaptive,
        panel_flutter_core::case::DEFAULT_RTOL,
        1.0,
    );
    let loose = amplitude(IntegratorKind::Adaptive, 1e-3, 1.0);
    assert!(
        (default - reference).abs() < 1e-4,
        "default rtol: {default} against {reference}"
    );
    assert!(
        (loose - reference).abs() > (default - reference).abs(),
        "rtol 1e-3 ({loose}) should miss by more than the default ({default})"
    );
    let rk4 = amplitude(IntegratorKind::Rk4, 1e-5, 1.0);
    let newmark = amplitude(IntegratorKind::Newmark, 1e-5, 0.25);
    for (name, a) in [("RK4", rk4), ("Newmark dt/4", newmark)] {
        assert!(
            (a - default).abs() < 1e-3 * default,
            "{name}: {a} against adaptive {default}"
        );
    }
    for rate in [0.0, 50_000.0] {
        let mut c = Case::paper_note_basis();
        c.simulation.integrator = IntegratorKind::Adaptive;
        c.control.controller = panel_flutter_core::case::ControllerKind::Lqr;
        c.control.sample_rate_hz = rate;
        let mut sim = simulation_for(&built, &c.run_spec()).unwrap();
        let options = RunOptions {
            record_every: usize::MAX,
            stop_when_decided: true,
            ..RunOptions::new(300.0)
        };
        let summary = run(&mut sim, &options, |_| {}).unwrap().1;
        assert_eq!(
            summary.suppressed,
            Some(true),
            "LQR at {rate} Hz: {summary:?}"
        );
        assert!(sim.adaptive_stats().unwrap().accepted > 0);
    }
}

#[test]
fn a_diverging_run_stops_with_a_typed_error() {
    // Far past buckling the nonlinear model has no bounded answer once w/h passes the limit.
    let b = iso(&[
        "aero.ca=0.01",
        "aero.lambda=800",
        "simulation.divergence_w_over_h=0.5",
    ]);
    let c = b.model.case.clone();
    let mut sim = simulation_for(&b, &c.run_spec()).unwrap();
    match sim.advance_to(100.0) {
        Err(PanelError::Diverged { tau, reason, .. }) => {
            assert!(tau > 0.0 && tau < 100.0);
            assert!(reason.contains("exceeds the limit 0.5"), "{reason}");
        }
        other => panic!("expected a divergence, got {other:?}"),
    }
    // The experiment layer keeps what ran and says why it stopped.
    let mut sim = simulation_for(&b, &c.run_spec()).unwrap();
    let (_, s) = run(
        &mut sim,
        &RunOptions {
            duration_tau: 100.0,
            record_every: 1,
            switch_on_tau: None,
            stop_when_decided: false,
            stop_when_failed: false,
        },
        |_| {},
    )
    .unwrap();
    assert!(s.diverged.is_some() && !s.settled);
}

#[test]
fn the_default_panel_flutters_in_a_limit_cycle_at_lambda_900() {
    let b = BuiltCase::build(&Case::paper_note_basis()).unwrap();
    let lcr = flutter_boundary(&b.modal, 0.0).unwrap().unwrap().lambda_cr;
    assert!(lcr < 900.0, "the note: lambda_cr < 900, got {lcr}");
    let mut sim = simulation_for(&b, &b.model.case.run_spec()).unwrap();
    let s = run_summary(&mut sim, 100.0).unwrap();
    assert!(s.settled && s.lco_amplitude_w_over_h > 0.5, "{s:?}");
}

#[test]
fn the_lyapunov_exponent_of_a_decaying_linear_motion_is_its_least_damped_rate() {
    // Closed form: a linear system's nearby trajectories separate at the largest real part of
    // its state matrix. Below lambda_cr, from a disturbance of 1e-6 h, the cubic terms are 1e-12
    // of the linear ones. 1 %: the estimate's finite-time error over 40 tau of averaging (0.3 %
    // here, with the frequency-weighted distance).
    use panel_flutter_core::attractor::{characterise, AttractorOptions, Character};
    let b = iso(&["aero.ca=0.01", "simulation.initial_w_over_h=1e-6"]);
    let lcr = flutter_boundary(&b.modal, 0.0).unwrap().unwrap().lambda_cr;
    let lambda = 0.6 * lcr;
    let rate =
        panel_flutter_core::control::growth_rate(&b.modal.state_matrix(lambda, 0.0), "open loop")
            .unwrap();
    assert!(rate < 0.0);
    let options = AttractorOptions {
        transient_tau: 0.0,
        window_tau: 60.0,
        align_tau: 20.0,
        ..AttractorOptions::default()
    };
    let a = characterise(&b, &b.model.case.run_spec(), lambda, &options).unwrap();
    let exponent = a.lyapunov_exponent_per_tau.unwrap();
    assert_eq!(a.character, Character::AtRest);
    assert!(
        rel(exponent, rate) < 0.01,
        "exponent {exponent} against the least-damped rate {rate}"
    );
}

#[test]
fn the_isotropic_limit_cycle_is_periodic_with_a_zero_lyapunov_exponent() {
    // physics.md: 6 modes, c_a = 0.01, lambda = 800: a limit cycle, W_max/h = 1.055. A stable
    // limit cycle's largest exponent is 0 (the direction along the orbit neither grows nor
    // decays); the estimate over 90 tau resolves it to about 0.02 (README).
    use panel_flutter_core::attractor::{characterise, AttractorOptions, Character};
    let b = iso(&["mesh.nx=24", "mesh.ny=12", "aero.ca=0.01"]);
    let a = characterise(
        &b,
        &b.model.case.run_spec(),
        800.0,
        &AttractorOptions::default(),
    )
    .unwrap();
    let exponent = a.lyapunov_exponent_per_tau.unwrap();
    assert_eq!(a.character, Character::Periodic, "{a:?}");
    assert!(exponent.abs() < 0.03, "exponent {exponent}");
    assert!(rel(a.envelope_w_over_h[1], 1.055) < 0.03, "{a:?}");
}
