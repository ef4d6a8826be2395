//! Linear checks on the bare laminate: frequencies against Rayleigh-Ritz and the reference
//! values, the buckling temperature.

use super::*;

#[test]
fn bare_laminate_matches_rayleigh_ritz_and_the_reference_values() {
    let c = case(Case::paper_note_basis(), &["pzt.enabled=false"]);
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
    let c = case(Case::paper_note_basis(), &["pzt.enabled=false"]);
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

/// The aerodynamic damping sqrt(lambda c_a) G is proportional to area, G the area-weighted
/// modal overlap. On a plate of uniform mass per area (the bare laminate) the mass-normalised
/// modes make G = I / (rho h) times a constant: the damping is proportional, every mode is
/// damped alike, and lambda_cr moves continuously with c_a (the classical result: a damped
/// coalescence flutters once Im(k)^2 > c^2 Re(k), which tends to the coalescence as c -> 0).
/// The patch (7.6 kg/m^2 of PZT on 1.55 kg/m^2 of laminate) breaks that: G has off-diagonal
/// terms and a small c_a destabilises a near-coalescence well below the undamped boundary,
/// so c_a -> 0 does not give the c_a = 0 boundary (README and the guide, "Aerodynamic
/// damping"). Lowest 32 modes: 446.4 undamped, 300.4 at c_a = 1e-4.
#[test]
fn aerodynamic_damping_is_proportional_only_on_a_uniform_plate() {
    use panel_flutter_core::analysis::lambda_cr_with_damping;
    use panel_flutter_core::basis::reduce_linear;
    use panel_flutter_core::case::ModeSelection;
    use panel_flutter_core::model::PanelModel;
    let basis = |pzt: bool| {
        let mut case = Case::paper_note_basis();
        case.pzt.enabled = pzt;
        let model = PanelModel::build(&case).unwrap();
        reduce_linear(&model, 32, ModeSelection::Lowest).unwrap()
    };
    let off_diagonal = |g: &DMatrix<f64>| {
        let scale = g.diagonal().max();
        let mut worst: f64 = 0.0;
        for i in 0..g.nrows() {
            for j in 0..g.ncols() {
                if i != j {
                    worst = worst.max(g[(i, j)].abs() / scale);
                }
            }
        }
        worst
    };
    let bare = basis(false);
    let diagonal = bare.g.diagonal();
    let spread = (diagonal.max() - diagonal.min()) / diagonal.max();
    assert!(
        spread < 1e-9,
        "bare laminate: G's diagonal spreads by {spread:e}"
    );
    assert!(
        off_diagonal(&bare.g) < 1e-9,
        "bare laminate: G is not diagonal"
    );
    let patched = basis(true);
    assert!(
        off_diagonal(&patched.g) > 0.05,
        "with the patch G should couple the modes: {:e}",
        off_diagonal(&patched.g)
    );
    // The consequence for the boundary: continuous in c_a on the bare plate, not with the
    // patch (within 0.1 % against at least 25 % apart).
    let boundary = |modal, ca| lambda_cr_with_damping(modal, 0.0, ca).unwrap().unwrap();
    let (undamped, slightly) = (boundary(&bare, 0.0), boundary(&bare, 1e-4));
    assert!(
        ((slightly - undamped) / undamped).abs() < 1e-3,
        "bare: {undamped} undamped, {slightly} at c_a = 1e-4"
    );
    let (undamped, slightly) = (boundary(&patched, 0.0), boundary(&patched, 1e-4));
    assert!(
        slightly < 0.75 * undamped,
        "patched: {undamped} undamped, {slightly} at c_a = 1e-4"
    );
    // The damping-free boundary of analyze is the one of a model built with c_a = 0.
    let mut case = Case::paper_note_basis();
    case.aero.ca = 0.0;
    let rebuilt = flutter_boundary(&BuiltCase::build(&case).unwrap().modal, 0.0)
        .unwrap()
        .unwrap()
        .lambda_cr;
    let report = analyze(&BuiltCase::build(&Case::paper_note_basis()).unwrap()).unwrap();
    let from_report = report.lambda_cr_without_damping.unwrap();
    assert!(
        (from_report - rebuilt).abs() < 1e-9 * rebuilt,
        "{from_report} against {rebuilt}"
    );
}
