//! Physics checks against independent results: closed forms, a separate Rayleigh-Ritz
//! computation written here, and the reference numbers of physics.md section 6. Each test
//! states its tolerance.

use std::f64::consts::PI;

use nalgebra::DMatrix;
use panel_flutter::analysis::{analyze, BuiltCase};
use panel_flutter::case::{Case, IntegratorKind};
use panel_flutter::experiment::{crossing_frequency, run, run_summary, simulation_for, RunOptions};
use panel_flutter::flutter::flutter_boundary;
use panel_flutter::laminate::bare_laminate;
use panel_flutter::PanelError;

fn case(base: Case, overrides: &[&str]) -> Case {
    let o: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    base.with_overrides(&o).expect("valid overrides")
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

fn iso(overrides: &[&str]) -> BuiltCase {
    BuiltCase::build(&case(Case::isotropic_square(), overrides)).expect("build")
}

// ---------------------------------------------------------------- linear: isotropic plate

#[test]
fn isotropic_frequencies_match_the_closed_form_within_half_a_percent() {
    let c = case(Case::isotropic_square(), &["mesh.nx=12", "mesh.ny=12"]);
    let b = BuiltCase::build(&c).unwrap();
    let report = analyze(&b).unwrap();
    let (e, nu, rho, h, a): (f64, f64, f64, f64, f64) = (71.0e9, 0.3, 2700.0, 1.0e-3, 0.3);
    let d = e * h * h * h / (12.0 * (1.0 - nu * nu));
    let mut closed: Vec<f64> = Vec::new();
    for m in 1..=6 {
        for n in 1..=6 {
            let w = PI * PI * ((m * m + n * n) as f64 / (a * a)) * (d / (rho * h)).sqrt();
            closed.push(w / (2.0 * PI));
        }
    }
    closed.sort_by(f64::total_cmp);
    for (i, f) in report.natural_frequencies_hz.iter().take(8).enumerate() {
        assert!(
            rel(*f, closed[i]) < 0.005,
            "mode {}: {f} Hz vs closed form {} Hz",
            i + 1,
            closed[i]
        );
    }
    // omega_11 / omega0 = 2 pi^2 for the square plate.
    assert!(rel(b.modal.modes[0].omega_over_omega0, 2.0 * PI * PI) < 0.005);
}

#[test]
fn isotropic_flutter_boundaries_match_galerkin_within_one_percent() {
    // physics.md section 6, 24 x 12 mesh.
    let cases: [(&str, &str, f64, Option<f64>); 4] = [
        ("modes.count=2", "aero.ca=0", 383.55, Some(37.58)),
        ("modes.count=6", "aero.ca=0", 511.84, Some(42.96)),
        ("modes.count=6", "aero.ca=0.01", 514.09, None),
        ("modes.count=8", "aero.ca=0", 512.49, None),
    ];
    for (modes, ca, lambda_ref, omega_ref) in cases {
        let b = iso(&["mesh.nx=24", "mesh.ny=12", modes, ca]);
        let f = flutter_boundary(&b.modal, 0.0).unwrap().expect("flutters");
        assert!(
            rel(f.lambda_cr, lambda_ref) < 0.01,
            "{modes} {ca}: lambda_cr {} vs {lambda_ref}",
            f.lambda_cr
        );
        if let Some(w) = omega_ref {
            assert!(
                rel(f.omega_over_omega0, w) < 0.01,
                "{modes}: omega_f {} vs {w}",
                f.omega_over_omega0
            );
        }
    }
    // 2-mode closed form 63 pi^4 / 16 at tighter tolerance.
    let b = iso(&["mesh.nx=24", "mesh.ny=12", "modes.count=2"]);
    let f = flutter_boundary(&b.modal, 0.0).unwrap().unwrap();
    assert!(
        rel(f.lambda_cr, 63.0 * PI.powi(4) / 16.0) < 1e-3,
        "{}",
        f.lambda_cr
    );
}

/// lambda_cr of the isotropic simply supported plate with the Galerkin modes sin(m pi x/a)
/// sin(pi y/b), m = 1..modes, c_a = 0, in closed form (physics.md section 6, any a/b):
/// K_m = pi^4 (m^2 + (a/b)^2)^2 and A_mr = 2 m r (1 - (-1)^(m+r)) / (m^2 - r^2); flutter where
/// two eigenvalues of K + lambda A coalesce and turn complex.
fn galerkin_lambda_cr(aspect: f64, modes: usize) -> f64 {
    let k = DMatrix::from_fn(modes, modes, |i, j| {
        if i == j {
            PI.powi(4) * (((i + 1) * (i + 1)) as f64 + aspect * aspect).powi(2)
        } else {
            0.0
        }
    });
    let a = DMatrix::from_fn(modes, modes, |i, j| {
        let (m, r) = ((i + 1) as f64, (j + 1) as f64);
        if (i + j) % 2 == 1 {
            2.0 * m * r * 2.0 / (m * m - r * r)
        } else {
            0.0
        }
    });
    let flutters = |lambda: f64| {
        (&k + &a * lambda)
            .complex_eigenvalues()
            .iter()
            .any(|z| z.im.abs() > 1e-9 * z.re.abs().max(1.0))
    };
    let mut lo = 0.0;
    while !flutters(lo + 1.0) {
        lo += 1.0;
    }
    let mut hi = lo + 1.0;
    while hi - lo > 1e-9 * hi {
        let mid = 0.5 * (lo + hi);
        if flutters(mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    hi
}

#[test]
fn coinciding_modes_give_a_mesh_independent_basis_matching_galerkin() {
    // The Galerkin code reproduces physics.md's square-plate number first.
    assert!(rel(galerkin_lambda_cr(1.0, 6), 511.84) < 1e-4);
    // a/b = 2: the (4,1) and (2,2) modes coincide (16 + 4 = 4 + 16). Without the cluster
    // rotation the eigensolver's arbitrary mix of the two changed lambda_cr by 37 % between
    // meshes; now every mesh picks the pure (4,1) and agrees with the 6-mode Galerkin result
    // (1099.51) within 0.1 % (measured: 1099.44, 1099.50, 1099.51).
    let reference = galerkin_lambda_cr(2.0, 6);
    let mut values = Vec::new();
    for (nx, ny) in [(12, 6), (24, 12), (48, 24)] {
        let b = iso(&[
            "plate.a=0.6",
            &format!("mesh.nx={nx}"),
            &format!("mesh.ny={ny}"),
        ]);
        let f = b
            .modal
            .modes
            .iter()
            .map(|m| m.frequency_hz)
            .collect::<Vec<_>>();
        let hw: Vec<(usize, usize)> = b
            .modal
            .modes
            .iter()
            .map(|m| (m.streamwise_half_waves, m.spanwise_half_waves))
            .collect();
        assert_eq!(
            hw,
            (1..=6).map(|m| (m, 1)).collect::<Vec<_>>(),
            "{nx}x{ny}: {f:?}"
        );
        let lambda_cr = flutter_boundary(&b.modal, 0.0).unwrap().unwrap().lambda_cr;
        assert!(
            rel(lambda_cr, reference) < 1e-3,
            "{nx}x{ny}: lambda_cr {lambda_cr} vs Galerkin {reference}"
        );
        values.push(lambda_cr);
    }
    // Converging: each refinement changes lambda_cr less than the one before, and by < 0.1 %.
    assert!(rel(values[1], values[2]) < rel(values[0], values[2]) + 1e-12);
    assert!(rel(values[0], values[2]) < 1e-3, "{values:?}");
    // Its limit cycle above lambda_cr converges with the mesh too: within 2 % of 48 x 24 on
    // 12 x 6 and 0.5 % on 24 x 12 (the square plate's reference LCO converges alike: 1.044,
    // 1.051, 1.053).
    let lco = |nx: usize, ny: usize| {
        let c = case(
            Case::isotropic_square(),
            &[
                "plate.a=0.6",
                &format!("mesh.nx={nx}"),
                &format!("mesh.ny={ny}"),
                "aero.ca=0.01",
                &format!("aero.lambda={}", 1.3 * reference),
            ],
        );
        let b = BuiltCase::build(&c).unwrap();
        let mut sim = simulation_for(&b, &c).unwrap();
        let s = run_summary(&mut sim, 150.0).unwrap();
        assert!(
            s.settled && s.lco_amplitude_w_over_h > 0.1,
            "{nx}x{ny}: {s:?}"
        );
        s.lco_amplitude_w_over_h
    };
    let fine = lco(48, 24);
    for (nx, ny, tolerance) in [(12, 6, 0.02), (24, 12, 0.005)] {
        let w = lco(nx, ny);
        assert!(
            rel(w, fine) < tolerance,
            "{nx}x{ny}: LCO {w} vs {fine} on 48x24"
        );
    }
}

#[test]
fn the_coalescence_basis_converges_with_few_modes_where_the_streamwise_one_does_not() {
    // physics.md section 6: for the +-45 lay-up a 6-mode streamwise basis is some 15-20 % off
    // the converged lambda_cr. The bare laminate shows it against the lowest 32 modes (which
    // themselves agree with the lowest 24 to 0.5 %); the coalescence basis closes the gap.
    let lambda_cr = |selection: &str, count: usize| {
        let b = BuiltCase::build(&case(
            Case::paper(),
            &[
                "pzt.enabled=false",
                &format!("modes.selection=\"{selection}\""),
                &format!("modes.count={count}"),
            ],
        ))
        .unwrap();
        flutter_boundary(&b.modal, 0.0).unwrap().unwrap().lambda_cr
    };
    let converged = lambda_cr("lowest", 32);
    assert!(rel(lambda_cr("lowest", 24), converged) < 0.005);
    let streamwise = lambda_cr("streamwise", 6);
    let off = (converged - streamwise) / converged;
    assert!(
        (0.15..=0.20).contains(&off),
        "streamwise 6 is {:.1} % low",
        100.0 * off
    );
    // Measured: 6, 8, 12 coalescence modes are +3.3 %, -3.2 %, -0.7 % off.
    for (count, tolerance) in [(6, 0.04), (8, 0.04), (12, 0.01)] {
        let c = lambda_cr("coalescence", count);
        assert!(
            rel(c, converged) < tolerance,
            "coalescence {count}: {c} vs {converged}"
        );
    }
    // With 8 modes the coalescence basis beats the lowest 8 and the streamwise 8.
    let c8 = rel(lambda_cr("coalescence", 8), converged);
    assert!(c8 < rel(lambda_cr("lowest", 8), converged), "{c8}");
    assert!(c8 < rel(lambda_cr("streamwise", 8), converged), "{c8}");
}

// ---------------------------------------------------------------- linear: bare laminate

/// Rayleigh-Ritz with a double sine series for a simply supported anisotropic plate: an
/// independent calculation of the bare laminate's frequencies (Hz), ascending.
fn ritz_frequencies(c: &Case, terms: usize) -> Vec<f64> {
    let lam = bare_laminate(c).unwrap();
    let d = lam.d;
    let (a, b) = (c.plate.a, c.plate.b);
    let sc = |m: usize, p: usize, l: f64| -> f64 {
        // int_0^l sin(m pi x/l) cos(p pi x/l) dx
        if m == p || (m + p).is_multiple_of(2) {
            0.0
        } else {
            let (m, p) = (m as f64, p as f64);
            l * m * 2.0 / (PI * (m * m - p * p))
        }
    };
    let idx: Vec<(usize, usize)> = (1..=terms)
        .flat_map(|m| (1..=terms).map(move |n| (m, n)))
        .collect();
    let k_dim = idx.len();
    let mut k = DMatrix::<f64>::zeros(k_dim, k_dim);
    for (i, &(m, n)) in idx.iter().enumerate() {
        for (j, &(p, q)) in idx.iter().enumerate() {
            let (am, bn, ap, bq) = (
                m as f64 * PI / a,
                n as f64 * PI / b,
                p as f64 * PI / a,
                q as f64 * PI / b,
            );
            let ss = if m == p && n == q { a * b / 4.0 } else { 0.0 };
            let mut v = ss
                * (d[(0, 0)] * am * am * ap * ap
                    + d[(1, 1)] * bn * bn * bq * bq
                    + d[(0, 1)] * (am * am * bq * bq + bn * bn * ap * ap)
                    + 4.0 * d[(2, 2)] * am * bn * ap * bq);
            // w_xx^i w_xy^j: (-am^2 s_m s_n)(ap bq c_p c_q); w_xy^i w_xx^j likewise.
            let xxi_xyj = -am * am * ap * bq * sc(m, p, a) * sc(n, q, b);
            let xyi_xxj = -ap * ap * am * bn * sc(p, m, a) * sc(q, n, b);
            let yyi_xyj = -bn * bn * ap * bq * sc(m, p, a) * sc(n, q, b);
            let xyi_yyj = -bq * bq * am * bn * sc(p, m, a) * sc(q, n, b);
            v += 2.0 * d[(0, 2)] * (xxi_xyj + xyi_xxj) + 2.0 * d[(1, 2)] * (yyi_xyj + xyi_yyj);
            k[(i, j)] = v;
        }
    }
    let mass = lam.mass_per_area * a * b / 4.0;
    let eig = nalgebra::SymmetricEigen::new((&k + k.transpose()) * (0.5 / mass));
    let mut f: Vec<f64> = eig
        .eigenvalues
        .iter()
        .map(|w2| w2.sqrt() / (2.0 * PI))
        .collect();
    f.sort_by(f64::total_cmp);
    f
}

#[test]
fn bare_laminate_matches_rayleigh_ritz_and_the_reference_values() {
    let c = case(Case::paper(), &["pzt.enabled=false"]);
    let b = BuiltCase::build(&c).unwrap();
    let r = analyze(&b).unwrap();
    assert!(rel(r.d110_n_m, 12.949) < 0.015, "D110 {}", r.d110_n_m);
    assert!(
        rel(r.omega0_rad_s, 32.12) < 0.015,
        "omega0 {}",
        r.omega0_rad_s
    );
    assert!(
        rel(r.natural_frequencies_hz[0], 70.16) < 0.015,
        "f1 {}",
        r.natural_frequencies_hz[0]
    );
    let ritz = ritz_frequencies(&c, 16);
    for i in 0..3 {
        assert!(
            rel(r.natural_frequencies_hz[i], ritz[i]) < 0.015,
            "mode {}: FE {} Hz vs Ritz {} Hz",
            i + 1,
            r.natural_frequencies_hz[i],
            ritz[i]
        );
    }
    let t_cr = r.delta_t_cr_c.expect("buckles");
    assert!(rel(t_cr, 18.88) < 0.015, "T0_cr {t_cr}");
    let u = BuiltCase::build(&case(c, &["thermal.distribution=\"uniform\""])).unwrap();
    let t_u = u.model.critical_temperature().unwrap().unwrap();
    assert!(rel(t_u, 9.55) < 0.015, "uniform T0_cr {t_u}");
}

#[test]
fn linear_frequencies_drop_to_zero_at_the_buckling_temperature() {
    // The fundamental of K_b + T0 K_G vanishes as T0 -> T0_cr: omega^2 is linear in T0 for the
    // buckling mode, so omega^2(T0) / omega^2(0) ~ 1 - T0/T0_cr near it (checked at 90 %).
    let c = case(Case::paper(), &["pzt.enabled=false"]);
    let b = BuiltCase::build(&c).unwrap();
    let t_cr = b.model.critical_temperature().unwrap().unwrap();
    let w0 = b.model.vibration_modes(0.0, 1).unwrap()[0].omega;
    let w9 = b.model.vibration_modes(0.9 * t_cr, 1).unwrap()[0].omega;
    let ratio = (w9 / w0).powi(2);
    assert!(
        ratio < 0.2 && ratio > 0.0,
        "omega^2 ratio at 0.9 T0_cr: {ratio}"
    );
    assert!(matches!(
        b.model.vibration_modes(1.01 * t_cr, 1),
        Err(PanelError::Model(_))
    ));
}

// ---------------------------------------------------------------- nonlinear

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
        let mut sim = simulation_for(&b, &c).unwrap();
        let (rows, _) = run(
            &mut sim,
            &RunOptions {
                duration_tau: 5.0,
                record_every: 1,
                switch_on_tau: None,
                stop_when_decided: false,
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
    let mut sim = simulation_for(&b, &c).unwrap();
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
        let mut sim = simulation_for(&b, &c).unwrap();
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
        let mut sim = simulation_for(&b, &c).unwrap();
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
        let mut sim = simulation_for(&b, &c).unwrap();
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
    let built = BuiltCase::build(&Case::paper()).unwrap();
    let amplitude = |integrator: IntegratorKind, rtol: f64, dt_factor: f64| {
        let mut c = Case::paper();
        c.simulation.integrator = integrator;
        c.simulation.rtol = rtol;
        let mut sim = simulation_for(&built, &c).unwrap();
        if dt_factor != 1.0 {
            c.simulation.dt_tau = sim.dt() * dt_factor;
            sim = simulation_for(&built, &c).unwrap();
        }
        run_summary(&mut sim, 400.0).unwrap().lco_amplitude_w_over_h
    };
    let reference = amplitude(IntegratorKind::Adaptive, 1e-10, 1.0);
    let default = amplitude(
        IntegratorKind::Adaptive,
        panel_flutter::case::DEFAULT_RTOL,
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
        let mut c = Case::paper();
        c.simulation.integrator = IntegratorKind::Adaptive;
        c.control.controller = panel_flutter::case::ControllerKind::Lqr;
        c.control.sample_rate_hz = rate;
        let mut sim = simulation_for(&built, &c).unwrap();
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
    let mut sim = simulation_for(&b, &c).unwrap();
    match sim.advance_to(100.0) {
        Err(PanelError::Diverged { tau, reason, .. }) => {
            assert!(tau > 0.0 && tau < 100.0);
            assert!(reason.contains("exceeds the limit 0.5"), "{reason}");
        }
        other => panic!("expected a divergence, got {other:?}"),
    }
    // The experiment layer keeps what ran and says why it stopped.
    let mut sim = simulation_for(&b, &c).unwrap();
    let (_, s) = run(
        &mut sim,
        &RunOptions {
            duration_tau: 100.0,
            record_every: 1,
            switch_on_tau: None,
            stop_when_decided: false,
        },
        |_| {},
    )
    .unwrap();
    assert!(s.diverged.is_some() && !s.settled);
}

#[test]
fn the_default_panel_flutters_in_a_limit_cycle_at_lambda_900() {
    let b = BuiltCase::build(&Case::paper()).unwrap();
    let lcr = flutter_boundary(&b.modal, 0.0).unwrap().unwrap().lambda_cr;
    assert!(lcr < 900.0, "the note: lambda_cr < 900, got {lcr}");
    let mut sim = simulation_for(&b, &b.model.case).unwrap();
    let s = run_summary(&mut sim, 100.0).unwrap();
    assert!(s.settled && s.lco_amplitude_w_over_h > 0.5, "{s:?}");
}

// ---------------------------------------------------------------- control

use nalgebra::DVector;
use panel_flutter::control::{
    closed_loop_matrix, fl_linear_closed_loop, linearised_gain, solve_care, Controller,
    FeedbackLinearisation, Lqr,
};
use panel_flutter::experiment::{lambda_max, note_experiment, LambdaMaxOptions};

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
    let b = BuiltCase::build(&Case::paper()).unwrap();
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
    let open =
        panel_flutter::flutter::eigenvalues(&b.modal.state_matrix(900.0, 0.0), "open").unwrap();
    assert!(open.iter().any(|z| z.re > 0.0));
}

#[test]
fn fully_actuated_feedback_linearisation_gives_the_designed_linear_loop() {
    // A synthetic case with one actuator per mode: the law cancels all of the nonlinear, aero
    // and thermal terms, so each mode must follow eta'' + 2 zeta w eta' + w^2 eta = 0.
    let b = BuiltCase::build(&Case::paper()).unwrap();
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
    let b = BuiltCase::build(&Case::paper()).unwrap();
    for controller in ["lqr", "fl"] {
        let c = case(
            Case::paper(),
            &[
                &format!("control.controller=\"{controller}\""),
                "aero.lambda=1400",
                "actuator.e_max=2e5",
            ],
        );
        let mut sim = simulation_for(&b, &c).unwrap();
        let (rows, s) = run(
            &mut sim,
            &RunOptions {
                duration_tau: 40.0,
                record_every: 1,
                switch_on_tau: Some(20.0),
                stop_when_decided: false,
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
        let mut sim = simulation_for(&b6, &c).unwrap();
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
    let c = case(Case::paper(), &["control.controller=\"lqr\""]);
    let go = || {
        let b = BuiltCase::build(&c).unwrap();
        let mut sim = simulation_for(&b, &c).unwrap();
        let (rows, _) = run(
            &mut sim,
            &RunOptions {
                duration_tau: 20.0,
                record_every: 7,
                switch_on_tau: Some(10.0),
                stop_when_decided: false,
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
    panel_flutter::flutter::eigenvalues(a, "test")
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
    let c = case(Case::paper(), &["control.controller=\"fl\""]);
    let b = BuiltCase::build(&c).unwrap();
    let options = LambdaMaxOptions {
        lambda_to: 600.0,
        resolution: Some(8.0),
        ..Default::default()
    };
    let r = lambda_max(&b, &c, &options, &|_| {}).unwrap();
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
    let build = |overrides: &[&str]| BuiltCase::build(&case(Case::paper(), overrides)).unwrap();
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
}

#[test]
fn feedback_linearisations_second_interval_belongs_to_the_six_mode_basis() {
    // The interval above is a property of the note's 6-mode streamwise basis, not of the
    // panel: with 8 streamwise modes (lambda_cr unchanged to 0.01 %) the linearised FL loop is
    // unstable on the whole scan above lambda_cr, and the nonlinear experiment suppresses
    // nowhere. The README reports this dependence on the basis.
    let c6 = case(Case::paper(), &["control.controller=\"fl\""]);
    let c8 = case(
        Case::paper(),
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
    let r = lambda_max(&b8, &c8, &options, &|_| {}).unwrap();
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
        Case::paper(),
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
    let (a, bm) = panel_flutter::control::linear_design_model(m, lambda, 0.0);
    let ns = a.nrows();
    let held_radius = |rate_hz: f64| {
        let h = m.omega0 / rate_hz;
        let mut aug = DMatrix::zeros(ns + 1, ns + 1);
        aug.view_mut((0, 0), (ns, ns)).copy_from(&(&a * h));
        aug.view_mut((0, ns), (ns, 1)).copy_from(&(&bm * h));
        let e = aug.exp();
        let phi = e.view((0, 0), (ns, ns)).into_owned();
        let gamma = e.view((0, ns), (ns, 1)).into_owned();
        panel_flutter::flutter::eigenvalues(&(phi + gamma * &g), "held loop")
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
        let c = Case::paper().with_overrides(&o).unwrap();
        let mut sim = simulation_for(&b, &c).unwrap();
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
    let b = BuiltCase::build(&Case::paper()).unwrap();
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
        let c = Case::paper().with_overrides(&o).unwrap();
        let mut sim = simulation_for(&b, &c).unwrap();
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
    let c = case(Case::paper(), &["control.controller=\"lqr\""]);
    let b = BuiltCase::build(&c).unwrap();
    let e = note_experiment(&b, &c, 900.0, 8, true).unwrap();
    assert_eq!(e.trials.len(), 8);
    assert!(e.trials.iter().all(|t| t.suppressed), "{:?}", e.trials);
    // The phases span one period of the open-loop limit cycle, whose frequency an independent
    // open-loop run reads from its mean crossings.
    let mut open = case(Case::paper(), &[]);
    open.control.controller = panel_flutter::case::ControllerKind::None;
    let mut sim = simulation_for(&b, &open).unwrap();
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
        let mut got: Vec<(f64, f64)> = panel_flutter::flutter::eigenvalues(&a, "fl")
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
    let c = case(Case::paper(), &["control.controller=\"lqr\""]);
    let b = BuiltCase::build(&c).unwrap();
    let mut sim = simulation_for(&b, &c).unwrap();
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

// ---------------------------------------------------------------- unsymmetric lay-ups

/// The antisymmetric cross-ply [0/90] of the graphite/epoxy plies (B11 = -B22 != 0), bare.
fn cross_ply(overrides: &[&str]) -> Case {
    let mut o = vec![
        "pzt.enabled=false",
        "plies=[{material=\"graphite-epoxy\",angle_deg=0.0,thickness=0.5e-3},{material=\"graphite-epoxy\",angle_deg=90.0,thickness=0.5e-3}]",
    ];
    o.extend_from_slice(overrides);
    case(Case::paper(), &o)
}

/// Composite 4-point Gauss-Legendre rule on [0, l] with `panels` panels.
fn gauss(l: f64, panels: usize) -> Vec<(f64, f64)> {
    let (p, w) = (
        [
            -0.861_136_311_594_052_6,
            -0.339_981_043_584_856_3,
            0.339_981_043_584_856_3,
            0.861_136_311_594_052_6,
        ],
        [
            0.347_854_845_137_453_9,
            0.652_145_154_862_546_1,
            0.652_145_154_862_546_1,
            0.347_854_845_137_453_9,
        ],
    );
    let h = l / panels as f64;
    (0..panels)
        .flat_map(|k| (0..4).map(move |i| ((k as f64 + 0.5 + 0.5 * p[i]) * h, 0.5 * h * w[i])))
        .collect()
}

/// Rayleigh-Ritz for the fundamental frequency (rad/s) of a simply supported plate with
/// immovable edges and bending-stretching coupling, written here: w in sin(m pi x/a)
/// sin(n pi y/b), u and v in sin(i pi x/a) sin(j pi y/b) (zero on every edge), the in-plane
/// terms condensed out (no in-plane inertia). `coupled = false` drops B.
fn ritz_fundamental(c: &Case, bending_terms: usize, inplane_terms: usize, coupled: bool) -> f64 {
    let lam = bare_laminate(c).unwrap();
    let (a, b) = (c.plate.a, c.plate.b);
    let bm = if coupled {
        lam.b
    } else {
        nalgebra::Matrix3::zeros()
    };
    let (nw, nu) = (
        bending_terms * bending_terms,
        2 * inplane_terms * inplane_terms,
    );
    let mut kww = DMatrix::<f64>::zeros(nw, nw);
    let mut kwu = DMatrix::<f64>::zeros(nw, nu);
    let mut kuu = DMatrix::<f64>::zeros(nu, nu);
    let (gx, gy) = (gauss(a, 24), gauss(b, 24));
    let mut kappa = vec![nalgebra::Vector3::zeros(); nw];
    let mut eps = vec![nalgebra::Vector3::zeros(); nu];
    for &(x, wx) in &gx {
        for &(y, wy) in &gy {
            let weight = wx * wy;
            for m in 0..bending_terms {
                for n in 0..bending_terms {
                    let (p, q) = ((m + 1) as f64 * PI / a, (n + 1) as f64 * PI / b);
                    let (sx, cx, sy, cy) =
                        ((p * x).sin(), (p * x).cos(), (q * y).sin(), (q * y).cos());
                    // kappa = (-w_xx, -w_yy, -2 w_xy)
                    kappa[m * bending_terms + n] = nalgebra::Vector3::new(
                        p * p * sx * sy,
                        q * q * sx * sy,
                        -2.0 * p * q * cx * cy,
                    );
                }
            }
            for i in 0..inplane_terms {
                for j in 0..inplane_terms {
                    let (p, q) = ((i + 1) as f64 * PI / a, (j + 1) as f64 * PI / b);
                    let (sx, cx, sy, cy) =
                        ((p * x).sin(), (p * x).cos(), (q * y).sin(), (q * y).cos());
                    let k = i * inplane_terms + j;
                    // u term: (u_x, 0, u_y); v term: (0, v_y, v_x)
                    eps[k] = nalgebra::Vector3::new(p * cx * sy, 0.0, q * sx * cy);
                    eps[inplane_terms * inplane_terms + k] =
                        nalgebra::Vector3::new(0.0, q * sx * cy, p * cx * sy);
                }
            }
            for r in 0..nw {
                let dk = lam.d * kappa[r];
                let bk = bm.transpose() * kappa[r];
                for s in 0..nw {
                    kww[(r, s)] += weight * dk.dot(&kappa[s]);
                }
                for s in 0..nu {
                    kwu[(r, s)] += weight * bk.dot(&eps[s]);
                }
            }
            for r in 0..nu {
                let ae = lam.a * eps[r];
                for s in 0..nu {
                    kuu[(r, s)] += weight * ae.dot(&eps[s]);
                }
            }
        }
    }
    let kuw: DMatrix<f64> = kuu.clone().lu().solve(&kwu.transpose()).unwrap();
    let condensed: DMatrix<f64> = &kww - &kwu * kuw;
    let mass = lam.mass_per_area * a * b / 4.0;
    let k = (&condensed + condensed.transpose()) * (0.5 / mass);
    let lowest = k
        .symmetric_eigen()
        .eigenvalues
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);
    lowest.sqrt()
}

#[test]
fn an_unsymmetric_lay_up_runs_and_its_coupled_frequency_matches_rayleigh_ritz() {
    // A symmetric lay-up has no quadratic terms (computed anyway, to round-off), the cross-ply
    // has them; the nonlinear model no longer refuses it.
    let sym = BuiltCase::build(&case(Case::paper(), &["pzt.enabled=false"])).unwrap();
    let (q_sym, c_sym) = panel_flutter::modal::coupling_magnitudes(&sym.model).unwrap();
    assert!(
        q_sym <= 1e-10 * c_sym,
        "symmetric: quadratic {q_sym} vs cubic {c_sym}"
    );
    assert!(sym.modal.cubic.quadratic.is_empty());
    let c = cross_ply(&["modes.selection=\"lowest\"", "modes.count=12"]);
    let b = BuiltCase::build(&c).unwrap();
    let (q, cubic) = panel_flutter::modal::coupling_magnitudes(&b.model).unwrap();
    assert!(
        q > 1e-3 * cubic,
        "cross-ply: quadratic {q} vs cubic {cubic}"
    );
    assert!(!b.modal.cubic.quadratic.is_empty());
    // The fundamental frequency of the coupled plate: the lowest eigenvalue of the modal
    // stiffness (the 24 lowest bending modes as a Ritz basis, the coupling condensed in)
    // against the Rayleigh-Ritz solution above. Both are upper bounds that converge from above
    // (measured: FE 318.7, 316.3, 315.5 rad/s on 12x6, 24x12, 48x24; Ritz 315.3, 313.8, 312.5
    // with 5/8, 7/12, 11/14 terms), so 1.5 % is allowed, and the mesh must close the gap. B
    // matters: without it the frequency is 9 % higher.
    let fe = |nx: usize, ny: usize| {
        let c = cross_ply(&[&format!("mesh.nx={nx}"), &format!("mesh.ny={ny}")]);
        let model = panel_flutter::model::PanelModel::build(&c).unwrap();
        let linear = panel_flutter::modal::reduce_linear(
            &model,
            24,
            panel_flutter::case::ModeSelection::Lowest,
        )
        .unwrap();
        linear
            .k0
            .symmetric_eigen()
            .eigenvalues
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min)
            .sqrt()
            * linear.omega0
    };
    let ritz = ritz_fundamental(&c, 7, 12, true);
    let ritz_uncoupled = ritz_fundamental(&c, 7, 12, false);
    assert!(
        rel(ritz_uncoupled, ritz) > 0.05,
        "{ritz_uncoupled} vs {ritz}"
    );
    let (coarse, fine) = (fe(12, 6), fe(24, 12));
    assert!(
        rel(fine, ritz) < 0.015,
        "FE {fine} rad/s vs Ritz {ritz} rad/s"
    );
    assert!(
        rel(fine, ritz) < rel(coarse, ritz),
        "{coarse} -> {fine} vs {ritz}"
    );
}

#[test]
fn an_unsymmetric_lay_up_conserves_energy_without_aerodynamics() {
    // No flow, no damping, a large initial deflection (w/h = 1.5, where the quadratic and cubic
    // forces both matter): the modal energy, quadratic terms included, is a constant of motion.
    let c = cross_ply(&[
        "aero.lambda=0",
        "aero.ca=0",
        "simulation.integrator=\"rk4\"",
        "simulation.initial_w_over_h=1.5",
    ]);
    let b = BuiltCase::build(&c).unwrap();
    assert!(!b.modal.cubic.quadratic.is_empty());
    let period = 2.0 * PI / b.modal.omega2[0].sqrt();
    let fastest = b.modal.omega2.max().sqrt();
    // RK4 itself loses energy at O(dt^4): a conservative model shows it falling 16 times when
    // the step halves; a force that is not the energy's gradient would not.
    let drift = |steps_per_fastest_period: f64| {
        let c = case(
            c.clone(),
            &[&format!(
                "simulation.dt_tau={}",
                2.0 * PI / fastest / steps_per_fastest_period
            )],
        );
        let mut sim = simulation_for(&b, &c).unwrap();
        let e0 = sim.energy();
        sim.advance_to(200.0 * period).unwrap();
        (sim.energy() - e0).abs() / e0
    };
    let (coarse, fine) = (drift(40.0), drift(80.0));
    assert!(
        fine < 1e-5,
        "relative energy drift {fine:e} over 200 periods"
    );
    assert!(
        coarse / fine > 10.0,
        "drift {coarse:e} -> {fine:e}: not O(dt^4)"
    );
    // The force is the gradient of that energy and the tangent the force's Jacobian (central
    // differences at a generic state).
    let m = &b.modal;
    let n = m.n;
    let eta: Vec<f64> = (0..n).map(|i| 0.7 - 0.23 * i as f64).collect();
    let mut work = m.cubic.work();
    let (mut f, mut t) = (vec![0.0; n], vec![0.0; n * n]);
    m.cubic.force_and_tangent(&eta, &mut f, &mut t, &mut work);
    let h = 1e-6;
    for k in 0..n {
        let (mut p, mut q) = (eta.clone(), eta.clone());
        p[k] += h;
        q[k] -= h;
        let de = (m.cubic.energy(&p, &mut work) - m.cubic.energy(&q, &mut work)) / (2.0 * h);
        assert!(
            (de - f[k]).abs() < 1e-6 * f[k].abs().max(1.0),
            "force {k}: {de} vs {}",
            f[k]
        );
        let (mut fp, mut fq) = (vec![0.0; n], vec![0.0; n]);
        m.cubic.force(&p, &mut fp, &mut work);
        m.cubic.force(&q, &mut fq, &mut work);
        for i in 0..n {
            let d = (fp[i] - fq[i]) / (2.0 * h);
            let scale = t[i * n + k].abs().max(1.0);
            assert!(
                (d - t[i * n + k]).abs() < 1e-5 * scale,
                "tangent ({i},{k}): {d} vs {}",
                t[i * n + k]
            );
        }
    }
}

#[test]
fn a_pzt_layer_on_one_face_pushes_in_plane_like_a_uniform_temperature() {
    // An aluminium plate with one PZT layer on its top face over the whole plate, edges held:
    // the actuation strain is fully restrained, so 1 V leaves the uniform prestress -N_p, just
    // as a uniform 1 C leaves -N_T. Both resultants are isotropic here, so the actuators'
    // geometric stiffness per volt must be the thermal one per degree times N_p / N_T (two
    // separate in-plane solutions and integrations agreeing).
    let c = case(
        Case::isotropic_square(),
        &[
            "pzt.enabled=true",
            "pzt.faces=\"top\"",
            "pzt.patches=[{x0=0.0,x1=0.3,y0=0.0,y1=0.3}]",
            "thermal.distribution=\"uniform\"",
        ],
    );
    let lam = panel_flutter::laminate::patched_laminate(&c).unwrap();
    assert!(lam.b.norm() > 0.0 && lam.n_piezo.norm() > 0.0);
    assert!((lam.n_piezo[0] - lam.n_piezo[1]).abs() < 1e-12 * lam.n_piezo[0].abs());
    assert!((lam.n_thermal[0] - lam.n_thermal[1]).abs() < 1e-12 * lam.n_thermal[0].abs());
    let b = BuiltCase::build(&c).unwrap();
    let m = &b.modal;
    assert_eq!(m.kgv.len(), 1);
    let expected = &m.kg * (lam.n_piezo[0] / lam.n_thermal[0]);
    let error = (&m.kgv[0] - &expected).norm() / expected.norm();
    assert!(error < 1e-9, "relative difference {error:e}");
    // Both faces (the bimorph) push nothing in-plane.
    let both = BuiltCase::build(&case(c.clone(), &["pzt.faces=\"both\""])).unwrap();
    assert!(both.modal.kgv.is_empty());
    // And a one-face patch runs closed loop: LQR suppresses the default panel's limit cycle at
    // lambda 480 with its leading-edge patch on the top face only.
    let one = case(
        Case::paper(),
        &[
            "pzt.faces=\"top\"",
            "control.controller=\"lqr\"",
            "aero.lambda=480",
        ],
    );
    let b1 = BuiltCase::build(&one).unwrap();
    let mut sim = simulation_for(&b1, &one).unwrap();
    let (_, s) = run(
        &mut sim,
        &RunOptions {
            record_every: usize::MAX,
            switch_on_tau: Some(30.0),
            ..RunOptions::new(60.0)
        },
        |_| {},
    )
    .unwrap();
    assert!(s.open_loop_amplitude_w_over_h.unwrap() > 0.5, "{s:?}");
    assert_eq!(s.suppressed, Some(true), "{s:?}");
}

/// A controller designed on a wrong model (`control.design_error`), checked against identities
/// that hold exactly: designing LQR for an actuator thought twice as strong gives half the
/// gain of the exact design with R/4 (substitute u = 2 u'); designing at 1.1 lambda gives the
/// gain of the exact design at 1.1 lambda. The plant stays the true one in both.
#[test]
fn a_design_error_changes_the_law_and_not_the_plant() {
    let built = BuiltCase::build(&Case::paper()).unwrap();
    let law = |overrides: &[&str], lambda: f64, r: f64| {
        let mut c = Case::paper()
            .with_overrides(&overrides.iter().map(|s| s.to_string()).collect::<Vec<_>>())
            .unwrap();
        c.aero.lambda = lambda;
        c.control.controller = panel_flutter::case::ControllerKind::Lqr;
        c.control.r = r;
        let mut sim = simulation_for(&built, &c).unwrap();
        let closed = sim.closed_loop_matrix().unwrap();
        // B G: the closed loop less the true open loop.
        closed - built.modal.state_matrix(lambda, 0.0)
    };
    let r = Case::paper().control.r;
    let doubled = law(&["control.design_error.actuator_gain=2"], 900.0, r);
    let exact_quarter_r = law(&[], 900.0, r / 4.0);
    let diff = (&doubled - &exact_quarter_r * 0.5).norm();
    assert!(
        diff < 1e-6 * exact_quarter_r.norm(),
        "actuator gain x2: |B G - B G(R/4)/2| = {diff:.3e} of {:.3e}",
        exact_quarter_r.norm()
    );
    let high = law(&["control.design_error.lambda=1.1"], 900.0, r);
    let exact_high = law(&[], 990.0, r);
    let diff = (&high - &exact_high).norm();
    assert!(
        diff < 1e-6 * exact_high.norm(),
        "lambda x1.1: {diff:.3e} of {:.3e}",
        exact_high.norm()
    );
    // And the error is not a no-op: the law differs from the exact design at 900.
    let exact = law(&[], 900.0, r);
    assert!((&high - &exact).norm() > 1e-3 * exact.norm());
    // The stiffness factor scales the designer's Omega^2 and nothing else.
    let e = panel_flutter::case::DesignError {
        stiffness: 0.9,
        ..Default::default()
    };
    let m = built.modal.with_design_error(&e);
    assert!((&m.omega2 - &built.modal.omega2 * 0.9).norm() < 1e-12 * m.omega2.norm());
    assert_eq!(m.input, built.modal.input);
    assert_eq!(m.ka, built.modal.ka);
}

// ---------------------------------------------------------------- observers (issue 12)

/// The default panel with one displacement sensor read at 20 kHz and an observer.
fn observed_case(observer: &str, extra: &[&str]) -> Case {
    let mut overrides = vec![
        format!("control.observer=\"{observer}\""),
        "control.sample_rate_hz=20000".to_string(),
        "sensors=[{kind=\"displacement\", x_over_a=0.3, y_over_b=0.5, noise=0.0}]".to_string(),
    ];
    overrides.extend(extra.iter().map(|s| s.to_string()));
    Case::paper()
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
    built.modal.cubic = panel_flutter::modal::CubicTensor::zero(built.modal.n);
    let mut sim = simulation_for(&built, &c).unwrap();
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
    let mut sim = simulation_for(&b, &c).unwrap();
    let (_, s) = run(
        &mut sim,
        &RunOptions {
            duration_tau: 160.0,
            record_every: usize::MAX,
            switch_on_tau: Some(60.0),
            stop_when_decided: false,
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
        let mut sim = simulation_for(&b, &c).unwrap();
        let (rows, _) = run(
            &mut sim,
            &RunOptions {
                duration_tau: 10.0,
                record_every: 3,
                switch_on_tau: None,
                stop_when_decided: false,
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
