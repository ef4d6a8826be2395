//! Classical lamination theory: ply stiffness transformed to the plate axes, the A, B, D
//! matrices, thermal resultants per degree and piezoelectric resultants per volt.

use nalgebra::{Matrix3, Vector3};

use crate::case::{Case, Material};
use crate::error::{PanelError, Result};

/// Plane-stress stiffness of one layer in plate axes, with its expansion and actuation strains.
#[derive(Debug, Clone, Copy)]
struct Layer {
    z_bottom: f64,
    z_top: f64,
    qbar: Matrix3<f64>,
    /// Free thermal strain per degree C (engineering shear strain).
    alpha: Vector3<f64>,
    /// Free actuation strain per volt across the whole two-layer actuator (bending sense).
    strain_per_volt: Vector3<f64>,
    rho: f64,
}

/// The laminate resultants that the element matrices need. Units: A in N/m, B in N, D in N m,
/// thermal in N/m/C and N/C, piezo in N/m/V and N/V, mass per area in kg/m^2.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Laminate {
    pub a: Matrix3<f64>,
    pub b: Matrix3<f64>,
    pub d: Matrix3<f64>,
    pub n_thermal: Vector3<f64>,
    pub m_thermal: Vector3<f64>,
    pub n_piezo: Vector3<f64>,
    pub m_piezo: Vector3<f64>,
    pub mass_per_area: f64,
    pub thickness: f64,
}

fn orthotropic_q(e1: f64, e2: f64, g12: f64, nu12: f64) -> Matrix3<f64> {
    let nu21 = nu12 * e2 / e1;
    let den = 1.0 - nu12 * nu21;
    Matrix3::new(
        e1 / den,
        nu12 * e2 / den,
        0.0,
        nu12 * e2 / den,
        e2 / den,
        0.0,
        0.0,
        0.0,
        g12,
    )
}

fn isotropic_q(e: f64, nu: f64) -> Matrix3<f64> {
    orthotropic_q(e, e, e / (2.0 * (1.0 + nu)), nu)
}

/// Rotates a ply's stiffness from its material axes to the plate axes (angle from x).
fn transform_q(q: &Matrix3<f64>, angle_deg: f64) -> Matrix3<f64> {
    let t = angle_deg.to_radians();
    let (s, c) = t.sin_cos();
    let (q11, q12, q22, q66) = (q[(0, 0)], q[(0, 1)], q[(1, 1)], q[(2, 2)]);
    let (c2, s2) = (c * c, s * s);
    let (c4, s4, c2s2) = (c2 * c2, s2 * s2, c2 * s2);
    let qb11 = q11 * c4 + 2.0 * (q12 + 2.0 * q66) * c2s2 + q22 * s4;
    let qb22 = q11 * s4 + 2.0 * (q12 + 2.0 * q66) * c2s2 + q22 * c4;
    let qb12 = (q11 + q22 - 4.0 * q66) * c2s2 + q12 * (c4 + s4);
    let qb66 = (q11 + q22 - 2.0 * q12 - 2.0 * q66) * c2s2 + q66 * (c4 + s4);
    let qb16 = (q11 - q12 - 2.0 * q66) * c2 * c * s + (q12 - q22 + 2.0 * q66) * s2 * s * c;
    let qb26 = (q11 - q12 - 2.0 * q66) * s2 * s * c + (q12 - q22 + 2.0 * q66) * c2 * c * s;
    Matrix3::new(qb11, qb12, qb16, qb12, qb22, qb26, qb16, qb26, qb66)
}

fn transform_alpha(alpha1: f64, alpha2: f64, angle_deg: f64) -> Vector3<f64> {
    let t = angle_deg.to_radians();
    let (s, c) = t.sin_cos();
    Vector3::new(
        alpha1 * c * c + alpha2 * s * s,
        alpha1 * s * s + alpha2 * c * c,
        2.0 * (alpha1 - alpha2) * c * s,
    )
}

/// Thickness of each ply after scaling the nominal thicknesses to `plate.h`.
pub fn ply_thicknesses(case: &Case) -> Vec<f64> {
    let nominal: f64 = case.plies.iter().map(|p| p.thickness).sum();
    case.plies
        .iter()
        .map(|p| p.thickness * case.plate.h / nominal)
        .collect()
}

fn structural_layers(case: &Case) -> Result<Vec<Layer>> {
    let thicknesses = ply_thicknesses(case);
    let mut z = -0.5 * case.plate.h;
    let mut layers = Vec::with_capacity(case.plies.len() + 2);
    for (ply, t) in case.plies.iter().zip(thicknesses) {
        let (q, alpha, rho) = match case.materials.get(&ply.material) {
            Some(&Material::Orthotropic {
                e1,
                e2,
                g12,
                nu12,
                rho,
                alpha1,
                alpha2,
            }) => (
                transform_q(&orthotropic_q(e1, e2, g12, nu12), ply.angle_deg),
                transform_alpha(alpha1, alpha2, ply.angle_deg),
                rho,
            ),
            Some(&Material::Isotropic { e, nu, rho, alpha }) => {
                (isotropic_q(e, nu), Vector3::new(alpha, alpha, 0.0), rho)
            }
            _ => {
                return Err(PanelError::field(
                    "plies.material",
                    format!("\"{}\"", ply.material),
                    "an orthotropic or isotropic material of [materials]",
                ))
            }
        };
        layers.push(Layer {
            z_bottom: z,
            z_top: z + t,
            qbar: q,
            alpha,
            strain_per_volt: Vector3::zeros(),
            rho,
        });
        z += t;
    }
    Ok(layers)
}

fn piezo_layers(case: &Case) -> Result<[Layer; 2]> {
    let Some(&Material::Piezo {
        e,
        nu,
        rho,
        alpha,
        d31,
        d32,
        ..
    }) = case.materials.get(&case.pzt.material)
    else {
        return Err(PanelError::field(
            "pzt.material",
            format!("\"{}\"", case.pzt.material),
            "a material of kind \"piezo\"",
        ));
    };
    let hp = case.pzt.thickness;
    let h2 = 0.5 * case.plate.h;
    let q = isotropic_q(e, nu);
    let alpha = Vector3::new(alpha, alpha, 0.0);
    // One voltage V across each layer, opposite polarity: E3 = +V/hp on top, -V/hp below.
    let d = Vector3::new(d31, d32, 0.0) / hp;
    Ok([
        Layer {
            z_bottom: -h2 - hp,
            z_top: -h2,
            qbar: q,
            alpha,
            strain_per_volt: -d,
            rho,
        },
        Layer {
            z_bottom: h2,
            z_top: h2 + hp,
            qbar: q,
            alpha,
            strain_per_volt: d,
            rho,
        },
    ])
}

fn integrate(layers: &[Layer]) -> Laminate {
    let mut lam = Laminate {
        a: Matrix3::zeros(),
        b: Matrix3::zeros(),
        d: Matrix3::zeros(),
        n_thermal: Vector3::zeros(),
        m_thermal: Vector3::zeros(),
        n_piezo: Vector3::zeros(),
        m_piezo: Vector3::zeros(),
        mass_per_area: 0.0,
        thickness: 0.0,
    };
    for l in layers {
        let (z0, z1) = (l.z_bottom, l.z_top);
        let dz1 = z1 - z0;
        let dz2 = 0.5 * (z1 * z1 - z0 * z0);
        let dz3 = (z1.powi(3) - z0.powi(3)) / 3.0;
        lam.a += l.qbar * dz1;
        lam.b += l.qbar * dz2;
        lam.d += l.qbar * dz3;
        let qa = l.qbar * l.alpha;
        lam.n_thermal += qa * dz1;
        lam.m_thermal += qa * dz2;
        let qd = l.qbar * l.strain_per_volt;
        lam.n_piezo += qd * dz1;
        lam.m_piezo += qd * dz2;
        lam.mass_per_area += l.rho * dz1;
        lam.thickness += dz1;
    }
    lam
}

/// The bare laminate of the case's plies.
pub fn bare_laminate(case: &Case) -> Result<Laminate> {
    Ok(integrate(&structural_layers(case)?))
}

/// The plies with a PZT layer bonded on each face.
pub fn patched_laminate(case: &Case) -> Result<Laminate> {
    let mut layers = structural_layers(case)?;
    let [bottom, top] = piezo_layers(case)?;
    use crate::case::PztFaces;
    if matches!(case.pzt.faces, PztFaces::Both | PztFaces::Bottom) {
        layers.insert(0, bottom);
    }
    if matches!(case.pzt.faces, PztFaces::Both | PztFaces::Top) {
        layers.push(top);
    }
    Ok(integrate(&layers))
}

/// D110: the D11 of the plies with every fibre along x (physics.md section 2), N m.
pub fn reference_bending_stiffness(case: &Case) -> Result<f64> {
    let mut aligned = case.clone();
    for ply in &mut aligned.plies {
        ply.angle_deg = 0.0;
    }
    Ok(bare_laminate(&aligned)?.d[(0, 0)])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn d110_of_the_paper_laminate_matches_the_closed_form() {
        let case = Case::paper_note_basis();
        let d110 = reference_bending_stiffness(&case).expect("laminate");
        // E1 h^3 / (12 (1 - nu12 nu21)), physics.md section 2.
        let (e1, e2, nu12, h): (f64, f64, f64, f64) = (155.0e9, 8.07e9, 0.22, 1.0e-3);
        let closed = e1 * h.powi(3) / (12.0 * (1.0 - nu12 * nu12 * e2 / e1));
        assert!((d110 - closed).abs() / closed < 1e-12, "{d110} vs {closed}");
        assert!(
            (d110 - 12.949).abs() < 0.001 * 12.949,
            "physics.md: 12.949 N m, got {d110}"
        );
    }

    #[test]
    fn symmetric_laminates_have_no_coupling_and_the_bimorph_no_net_force() {
        let case = Case::paper_note_basis();
        for lam in [
            bare_laminate(&case).unwrap(),
            patched_laminate(&case).unwrap(),
        ] {
            assert!(lam.b.norm() < 1e-9 * lam.a.norm() * case.plate.h);
            assert!(lam.m_thermal.norm() < 1e-12 * lam.n_thermal.norm() * case.plate.h + 1e-30);
            assert!(lam.n_piezo.norm() < 1e-12);
        }
        let lam = patched_laminate(&case).unwrap();
        // Closed form: M_p = Q_pzt d31 (h + h_p) per volt, Q_pzt = E/(1-nu) on the diagonal sum.
        let (e, nu, d31, h, hp) = (63.0e9, 0.3, 254.0e-12, 1.0e-3, 0.5e-3);
        let expected = e / (1.0 - nu) * d31 * (h + hp);
        assert!(
            (lam.m_piezo[0] - expected).abs() < 1e-9 * expected,
            "{} vs {expected}",
            lam.m_piezo[0]
        );
    }

    #[test]
    fn rotation_by_ninety_degrees_swaps_the_axes() {
        let q = orthotropic_q(155.0e9, 8.07e9, 4.55e9, 0.22);
        let r = transform_q(&q, 90.0);
        assert!((r[(0, 0)] - q[(1, 1)]).abs() < 1e-3);
        assert!((r[(1, 1)] - q[(0, 0)]).abs() < 1e-3);
        assert!(r[(0, 2)].abs() < 1e-3 && r[(1, 2)].abs() < 1e-3);
        // Invariant: Q11 + Q22 + 2 Q12 is the same at every angle.
        let inv = |m: &Matrix3<f64>| m[(0, 0)] + m[(1, 1)] + 2.0 * m[(0, 1)];
        let r45 = transform_q(&q, 45.0);
        assert!((inv(&r45) - inv(&q)).abs() < 1e-6 * inv(&q));
    }
}
