//! Observers: the Kalman filter's error decay, the EKF with LQR, seeded noise.

use super::*;

/// The default panel with one displacement sensor read at 20 kHz and an observer.
fn observed_case(observer: &str, extra: &[&str]) -> Case {
    let mut overrides = vec![
        format!("control.observer=\"{observer}\""),
        "control.sample_rate_hz=20000".to_string(),
        "sensors=[{kind=\"displacement\", x_over_a=0.3, y_over_b=0.5, noise=0.0}]".to_string(),
    ];
    overrides.extend(extra.iter().map(|s| s.to_string()));
    Case::paper_note_basis()
        .with_overrides(&overrides)
        .expect("valid overrides")
}

#[test]
fn the_kalman_estimation_error_on_the_linear_model_decays_at_the_rate_of_its_poles() {
    // The plant without its cubic terms is the filter's own model: the error then obeys the
    // filter's dynamics alone, whatever the plant does (open loop at lambda 150, decaying).
    let c = observed_case(
        "kalman",
        &["aero.lambda=150", "simulation.integrator=\"rk4\""],
    );
    let mut built = BuiltCase::build(&c).unwrap();
    built.modal.cubic = panel_flutter_core::modal::CubicTensor::zero(built.modal.n);
    let mut sim = simulation_for(&built, &c.run_spec()).unwrap();
    let slowest = sim
        .observer()
        .and_then(|o| o.linear_poles())
        .expect("a Kalman filter")
        .iter()
        .map(|z| (z.re, z.im.abs()))
        .fold(
            (f64::NEG_INFINITY, 0.0),
            |a, b| if b.0 > a.0 { b } else { a },
        );
    let n = built.modal.n;
    // |e| is sampled at each reading; its envelope over one period of the slowest pole.
    let window = 2.0 * PI / slowest.1.max(1.0);
    let (t1, t2) = (2.0, 8.0);
    let (mut peak1, mut peak2) = (0.0f64, 0.0f64);
    while sim.tau() < t2 + window {
        let tau = sim.tau();
        let truth: Vec<f64> = sim.eta().iter().chain(sim.eta_dot()).copied().collect();
        sim.step().unwrap();
        let estimate = sim.estimate().unwrap();
        let e = truth
            .iter()
            .zip(estimate)
            .map(|(x, xh)| (x - xh).powi(2))
            .sum::<f64>()
            .sqrt();
        assert_eq!(estimate.len(), 2 * n);
        if (t1..t1 + window).contains(&tau) {
            peak1 = peak1.max(e);
        }
        if (t2..t2 + window).contains(&tau) {
            peak2 = peak2.max(e);
        }
    }
    let rate = (peak2 / peak1).ln() / (t2 - t1);
    eprintln!(
        "estimation error decays at {rate:.5}; slowest filter pole {:.5}",
        slowest.0
    );
    // Within 5 % of the slowest pole's real part (the sampled filter's poles differ from the
    // continuous ones by O(T^2); the envelope of a mix of poles converges to the slowest).
    assert!(
        rel(rate, slowest.0) < 0.05,
        "error decays at {rate:.4}, slowest filter pole {:.4}",
        slowest.0
    );
    assert!(peak2 < 1e-2 * peak1, "{peak1:e} -> {peak2:e}");
}

#[test]
fn an_extended_kalman_filter_lets_lqr_suppress_the_lambda_900_limit_cycle() {
    let c = observed_case("ekf", &["control.controller=\"lqr\""]);
    let b = BuiltCase::build(&c).unwrap();
    let mut sim = simulation_for(&b, &c.run_spec()).unwrap();
    let (_, s) = run(
        &mut sim,
        &RunOptions {
            duration_tau: 160.0,
            record_every: usize::MAX,
            switch_on_tau: Some(60.0),
            stop_when_decided: false,
            stop_when_failed: false,
        },
        |_| {},
    )
    .unwrap();
    // The limit cycle was there (W/h 1.6) when the controller came on from the estimate.
    assert!(s.open_loop_amplitude_w_over_h.unwrap() > 1.0, "{s:?}");
    assert_eq!(s.suppressed, Some(true), "{s:?}");
    assert!(s.final_amplitude_w_over_h < 1e-3, "{s:?}");
    assert_eq!(s.observer, "ekf");
}

#[test]
fn seeded_sensor_noise_gives_bit_identical_reruns() {
    let go = |seed: u64| {
        let c = observed_case(
            "kalman",
            &[
                "control.controller=\"lqr\"",
                &format!("simulation.seed={seed}"),
                "sensors=[{kind=\"displacement\", x_over_a=0.3, y_over_b=0.5, noise=0.01}]",
            ],
        );
        let b = BuiltCase::build(&c).unwrap();
        let mut sim = simulation_for(&b, &c.run_spec()).unwrap();
        let (rows, _) = run(
            &mut sim,
            &RunOptions {
                duration_tau: 10.0,
                record_every: 3,
                switch_on_tau: None,
                stop_when_decided: false,
                stop_when_failed: false,
            },
            |_| {},
        )
        .unwrap();
        rows.iter()
            .flat_map(|r| {
                [r.w_over_h, r.voltage_v, r.estimate_w_over_h.unwrap()]
                    .into_iter()
                    .map(f64::to_bits)
            })
            .collect::<Vec<u64>>()
    };
    let first = go(7);
    assert_eq!(first, go(7));
    assert_ne!(first, go(8), "another seed must give other noise");
}
