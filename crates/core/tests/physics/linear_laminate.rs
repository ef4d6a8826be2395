//! Linear checks on the bare laminate: frequencies against Rayleigh-Ritz and the reference
//! values, the buckling temperature.

use super::*;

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
