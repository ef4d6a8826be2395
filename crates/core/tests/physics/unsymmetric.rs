//! Unsymmetric lay-ups and one-sided PZT: coupled frequencies against Rayleigh-Ritz, energy,
//! in-plane piezo load, design errors.

use super::*;

/// The antisymmetric cross-ply [0/90] of the graphite/epoxy plies (B11 = -B22 != 0), bare.
fn cross_ply(overrides: &[&str]) -> Case {
    let mut o = vec![
        "pzt.enabled=false",
        "plies=[{material=\"graphite-epoxy\",angle_deg=0.0,thickness=0.5e-3},{material=\"graphite-epoxy\",angle_deg=90.0,thickness=0.5e-3}]",
    ];
    o.extend_from_slice(overrides);
    case(Case::paper_note_basis(), &o)
}

#[test]
fn an_unsymmetric_lay_up_runs_and_its_coupled_frequency_matches_rayleigh_ritz() {
    // A symmetric lay-up has no quadratic terms (computed anyway, to round-off), the cross-ply
    // has them; the nonlinear model no longer refuses it.
    let sym = BuiltCase::build(&case(Case::paper_note_basis(), &["pzt.enabled=false"])).unwrap();
    let (q_sym, c_sym) = panel_flutter_core::basis::coupling_magnitudes(&sym.model).unwrap();
    assert!(
        q_sym <= 1e-10 * c_sym,
        "symmetric: quadratic {q_sym} vs cubic {c_sym}"
    );
    assert!(sym.modal.cubic.quadratic.is_empty());
    let c = cross_ply(&["modes.selection=\"lowest\"", "modes.count=12"]);
    let b = BuiltCase::build(&c).unwrap();
    let (q, cubic) = panel_flutter_core::basis::coupling_magnitudes(&b.model).unwrap();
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
        let model = panel_flutter_core::model::PanelModel::build(&c).unwrap();
        let linear = panel_flutter_core::basis::reduce_linear(
            &model,
            24,
            panel_flutter_core::case::ModeSelection::Lowest,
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
        let mut sim = simulation_for(&b, &c.run_spec()).unwrap();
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
    let lam = panel_flutter_core::laminate::patched_laminate(&c).unwrap();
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
        Case::paper_note_basis(),
        &[
            "pzt.faces=\"top\"",
            "control.controller=\"lqr\"",
            "aero.lambda=480",
        ],
    );
    let b1 = BuiltCase::build(&one).unwrap();
    let mut sim = simulation_for(&b1, &one.run_spec()).unwrap();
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
    let built = BuiltCase::build(&Case::paper_note_basis()).unwrap();
    let law = |overrides: &[&str], lambda: f64, r: f64| {
        let mut c = Case::paper_note_basis()
            .with_overrides(&overrides.iter().map(|s| s.to_string()).collect::<Vec<_>>())
            .unwrap();
        c.aero.lambda = lambda;
        c.control.controller = panel_flutter_core::case::ControllerKind::Lqr;
        c.control.r = r;
        let mut sim = simulation_for(&built, &c.run_spec()).unwrap();
        let closed = sim.closed_loop_matrix().unwrap();
        // B G: the closed loop less the true open loop.
        closed - built.modal.state_matrix(lambda, 0.0)
    };
    let r = Case::paper_note_basis().control.r;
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
    let e = panel_flutter_core::case::DesignError {
        stiffness: 0.9,
        ..Default::default()
    };
    let m = built.modal.with_design_error(&e);
    assert!((&m.omega2 - &built.modal.omega2 * 0.9).norm() < 1e-12 * m.omega2.norm());
    assert_eq!(m.input, built.modal.input);
    assert_eq!(m.ka, built.modal.ka);
}
