//! Linear checks on the isotropic square: frequencies and flutter boundaries against closed
//! forms and a Galerkin solution, coinciding modes, the coalescence basis.

use super::*;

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
        let mut sim = simulation_for(&b, &c.run_spec()).unwrap();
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
            Case::paper_note_basis(),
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
