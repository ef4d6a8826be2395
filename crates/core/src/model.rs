//! The finite-element model of the panel (physics.md section 3): per-element laminates, the
//! global matrices M, K_b, K_m, K_G (per degree of T0), the thermal and piezoelectric loads,
//! and the analyses that need the full model (vibration modes, thermal buckling).

use nalgebra::{Matrix3, Vector3};

use crate::case::{Case, TemperatureShape};
use crate::error::{PanelError, Result};
use crate::fem::banded::{BandedCholesky, SymBanded};
use crate::fem::{assemble, eigen, DofMap, Mesh, QuadPoint, Shape, NB, NM};
use crate::laminate::{bare_laminate, patched_laminate, reference_bending_stiffness, Laminate};

/// Gauss order of every element integral (4 x 4 is exact for the linear matrices).
pub const GAUSS_ORDER: usize = 4;

/// A vibration mode of the full model: angular frequency (rad/s) and the shape over all bending
/// dofs (constrained ones zero).
#[derive(Debug, Clone)]
pub struct VibrationMode {
    pub omega: f64,
    pub shape: Vec<f64>,
}

/// The assembled finite-element model of one case.
#[derive(Debug, Clone)]
pub struct PanelModel {
    pub case: Case,
    pub mesh: Mesh,
    pub bare: Laminate,
    pub patched: Option<Laminate>,
    /// One flag per element: covered by the PZT patch.
    pub patched_elements: Vec<bool>,
    /// The actuator channel of each patched element (None: bare).
    pub element_channel: Vec<Option<usize>>,
    /// D110 of physics.md section 2, N m.
    pub d110: f64,
    /// Reference frequency omega0 = sqrt(D110 / (rho h a^4)), rad/s (bare laminate density).
    pub omega0: f64,
    /// Mass per area of the bare laminate, kg/m^2.
    pub rho_h: f64,
    pub bending_map: DofMap,
    pub inplane_map: DofMap,
    pub quad: Vec<QuadPoint>,
    pub k_bending: SymBanded,
    pub mass: SymBanded,
    /// Geometric stiffness of the thermal prestress for T0 = 1 C.
    pub k_geometric: SymBanded,
    pub k_membrane_factor: BandedCholesky,
    /// In-plane stress resultants (Nx, Ny, Nxy) at each element's quadrature points for T0 = 1 C.
    pub prestress_per_t0: Vec<Vector3<f64>>,
    /// The membrane strain of that thermal state at the same points, for T0 = 1 C.
    pub membrane_strain_per_t0: Vec<Vector3<f64>>,
    /// Bending load of the thermal moment for T0 = 1 C, over all bending dofs.
    pub thermal_load: Vec<f64>,
    /// Bending load of each actuator channel for 1 V, over all bending dofs.
    pub piezo_load: Vec<Vec<f64>>,
    /// PZT on one face also pushes in-plane: for each channel at 1 V, the membrane strain and
    /// the prestress N = A eps - N_p at every element's quadrature points (empty when the
    /// actuators exert no in-plane force, as a bimorph on both faces).
    pub piezo_membrane_strain_per_volt: Vec<Vec<Vector3<f64>>>,
    pub piezo_prestress_per_volt: Vec<Vec<Vector3<f64>>>,
}

fn curvature_row(sh: &Shape, d: usize) -> Vector3<f64> {
    Vector3::new(-sh.nxx[d], -sh.nyy[d], -2.0 * sh.nxy[d])
}

fn membrane_row(sh: &Shape, d: usize) -> Vector3<f64> {
    let (l, c) = (d / 2, d % 2);
    if c == 0 {
        Vector3::new(sh.mx[l], 0.0, sh.my[l])
    } else {
        Vector3::new(0.0, sh.my[l], sh.mx[l])
    }
}

fn bending_stiffness(quad: &[QuadPoint], d: &Matrix3<f64>) -> [[f64; NB]; NB] {
    let mut k = [[0.0; NB]; NB];
    for q in quad {
        let rows: Vec<Vector3<f64>> = (0..NB).map(|i| curvature_row(&q.shape, i)).collect();
        for i in 0..NB {
            let di = d * rows[i] * q.weight;
            for j in 0..=i {
                k[i][j] += di.dot(&rows[j]);
            }
        }
    }
    symmetrise(&mut k);
    k
}

fn membrane_stiffness(quad: &[QuadPoint], a: &Matrix3<f64>) -> [[f64; NM]; NM] {
    let mut k = [[0.0; NM]; NM];
    for q in quad {
        for i in 0..NM {
            let ai = a * membrane_row(&q.shape, i) * q.weight;
            for j in 0..=i {
                k[i][j] += ai.dot(&membrane_row(&q.shape, j));
            }
        }
    }
    symmetrise(&mut k);
    k
}

fn mass_matrix(quad: &[QuadPoint], rho_h: f64) -> [[f64; NB]; NB] {
    let mut m = [[0.0; NB]; NB];
    for q in quad {
        for i in 0..NB {
            for j in 0..=i {
                m[i][j] += rho_h * q.weight * q.shape.n[i] * q.shape.n[j];
            }
        }
    }
    symmetrise(&mut m);
    m
}

fn symmetrise<const N: usize>(k: &mut [[f64; N]; N]) {
    for i in 0..N {
        for j in 0..i {
            k[j][i] = k[i][j];
        }
    }
}

/// The actuator channel of every element (None: bare): each element takes the channel of the
/// patches whose rectangle holds its centre; patches of two channels over one element would
/// wire one PZT to two amplifiers, an error, and so is a patch or channel that drives no
/// element of the mesh.
fn element_channels(case: &Case, mesh: &Mesh) -> Result<Vec<Option<usize>>> {
    let mut element_channel: Vec<Option<usize>> = vec![None; mesh.element_count()];
    if case.pzt.enabled {
        for (e, slot) in element_channel.iter_mut().enumerate() {
            let (x, y) = mesh.element_centre(e);
            for (i, p) in case.pzt.patches.iter().enumerate() {
                if !(x > p.x0 && x < p.x1 && y > p.y0 && y < p.y1) {
                    continue;
                }
                match *slot {
                    Some(c) if c != p.channel => {
                        return Err(PanelError::field(
                            &format!("pzt.patches[{i}].channel"),
                            p.channel,
                            format!(
                                "channel {c}: the patch overlaps a patch of channel {c} on the element at ({x:.4}, {y:.4}) m"
                            ),
                        ))
                    }
                    _ => *slot = Some(p.channel),
                }
            }
        }
    }
    let patched_elements: Vec<bool> = element_channel.iter().map(Option::is_some).collect();
    if case.pzt.enabled && !patched_elements.iter().any(|&p| p) {
        return Err(PanelError::field(
            "pzt.patches",
            case.pzt
                .patches
                .iter()
                .map(|p| format!("[x {}..{} m, y {}..{} m]", p.x0, p.x1, p.y0, p.y1))
                .collect::<Vec<_>>()
                .join(", "),
            format!(
                "patches that contain at least one element centre of the {} x {} mesh",
                mesh.nx, mesh.ny
            ),
        ));
    }
    let channels = case.channel_count();
    if let Some(empty) = (0..channels).find(|c| !element_channel.contains(&Some(*c))) {
        let i = case
            .pzt
            .patches
            .iter()
            .position(|p| p.channel == empty)
            .unwrap_or(0);
        return Err(PanelError::field(
            &format!("pzt.patches[{i}].channel"),
            empty,
            format!(
                "a channel whose patches contain at least one element centre of the {} x {} mesh (channel {empty} drives no element)",
                mesh.nx, mesh.ny
            ),
        ));
    }
    Ok(element_channel)
}

/// Per channel and volt, the in-plane strain and prestress at every quadrature point of the
/// one-face PZT's in-plane push: K_m u_P = int B_m^T N_p over the elements the channel drives.
fn piezo_in_plane_actuation<'a>(
    mesh: &Mesh,
    quad: &[QuadPoint],
    inplane_map: &DofMap,
    k_membrane_factor: &BandedCholesky,
    channels: usize,
    laminate_of: &dyn Fn(usize) -> &'a Laminate,
    drives: &dyn Fn(usize, usize) -> bool,
) -> PerChannelMembraneState {
    let mut piezo_membrane_strain_per_volt = Vec::new();
    let mut piezo_prestress_per_volt = Vec::new();
    let elements = 0..mesh.element_count();
    for ch in 0..channels {
        let on = |e: usize| drives(e, ch);
        let mut p_piezo = vec![0.0; inplane_map.full_count()];
        for e in elements.clone().filter(|&e| on(e)) {
            let lam = laminate_of(e);
            let mdofs = mesh.inplane_dofs(e);
            for q in quad {
                for (i, &d) in mdofs.iter().enumerate() {
                    p_piezo[d] += q.weight * membrane_row(&q.shape, i).dot(&lam.n_piezo);
                }
            }
        }
        let mut u = inplane_map.to_free(&p_piezo);
        k_membrane_factor.solve_in_place(&mut u);
        let u = inplane_map.to_full(&u);
        let mut strains = Vec::with_capacity(mesh.element_count() * quad.len());
        let mut prestress = Vec::with_capacity(mesh.element_count() * quad.len());
        for e in elements.clone() {
            let lam = laminate_of(e);
            let mdofs = mesh.inplane_dofs(e);
            for q in quad {
                let mut eps = Vector3::zeros();
                for (i, &d) in mdofs.iter().enumerate() {
                    eps += membrane_row(&q.shape, i) * u[d];
                }
                let actuation = if on(e) { lam.n_piezo } else { Vector3::zeros() };
                strains.push(eps);
                prestress.push(lam.a * eps - actuation);
            }
        }
        piezo_membrane_strain_per_volt.push(strains);
        piezo_prestress_per_volt.push(prestress);
    }
    (piezo_membrane_strain_per_volt, piezo_prestress_per_volt)
}

/// Membrane strain and prestress at every quadrature point, one list per actuator channel.
type PerChannelMembraneState = (Vec<Vec<Vector3<f64>>>, Vec<Vec<Vector3<f64>>>);

/// Per degree of T0: the prestress N0 = A eps0 - N_T theta and the membrane strain eps0 at
/// every quadrature point, and each element's geometric stiffness.
fn thermal_prestress<'a>(
    mesh: &Mesh,
    quad: &[QuadPoint],
    u_thermal: &[f64],
    laminate_of: &dyn Fn(usize) -> &'a Laminate,
    theta: &dyn Fn(usize, &QuadPoint) -> f64,
) -> ThermalPrestress {
    let mut prestress_per_t0 = Vec::with_capacity(mesh.element_count() * quad.len());
    let mut membrane_strain_per_t0 = Vec::with_capacity(mesh.element_count() * quad.len());
    let mut kg_elements = Vec::with_capacity(mesh.element_count());
    for e in 0..mesh.element_count() {
        let lam = laminate_of(e);
        let mdofs = mesh.inplane_dofs(e);
        let mut kg = [[0.0; NB]; NB];
        for q in quad {
            let mut eps = Vector3::zeros();
            for (i, &d) in mdofs.iter().enumerate() {
                eps += membrane_row(&q.shape, i) * u_thermal[d];
            }
            let n0 = lam.a * eps - lam.n_thermal * theta(e, q);
            prestress_per_t0.push(n0);
            membrane_strain_per_t0.push(eps);
            let sh = &q.shape;
            for i in 0..NB {
                let gx = n0[0] * sh.nx[i] + n0[2] * sh.ny[i];
                let gy = n0[2] * sh.nx[i] + n0[1] * sh.ny[i];
                for j in 0..=i {
                    kg[i][j] += q.weight * (gx * sh.nx[j] + gy * sh.ny[j]);
                }
            }
        }
        symmetrise(&mut kg);
        kg_elements.push(kg);
    }
    ThermalPrestress {
        prestress_per_t0,
        membrane_strain_per_t0,
        kg_elements,
    }
}

/// What `thermal_prestress` gives, per degree of T0.
struct ThermalPrestress {
    prestress_per_t0: Vec<Vector3<f64>>,
    membrane_strain_per_t0: Vec<Vector3<f64>>,
    kg_elements: Vec<[[f64; NB]; NB]>,
}

/// The in-plane thermal load per degree, and the bending loads per degree of T0 and per volt
/// of each channel.
fn loads<'a>(
    mesh: &Mesh,
    quad: &[QuadPoint],
    inplane_map: &DofMap,
    bending_map: &DofMap,
    channels: usize,
    laminate_of: &dyn Fn(usize) -> &'a Laminate,
    theta: &dyn Fn(usize, &QuadPoint) -> f64,
    driven_by: &dyn Fn(usize) -> Option<usize>,
) -> Loads {
    let mut p_thermal = vec![0.0; inplane_map.full_count()];
    let mut thermal_load = vec![0.0; bending_map.full_count()];
    let mut piezo_load = vec![vec![0.0; bending_map.full_count()]; channels];
    for e in 0..mesh.element_count() {
        let lam = laminate_of(e);
        let mdofs = mesh.inplane_dofs(e);
        let bdofs = mesh.bending_dofs(e);
        for q in quad {
            let th = theta(e, q);
            for (i, &d) in mdofs.iter().enumerate() {
                p_thermal[d] += q.weight * th * membrane_row(&q.shape, i).dot(&lam.n_thermal);
            }
            for (i, &d) in bdofs.iter().enumerate() {
                let row = curvature_row(&q.shape, i);
                thermal_load[d] += q.weight * th * row.dot(&lam.m_thermal);
                if let Some(ch) = driven_by(e) {
                    piezo_load[ch][d] += q.weight * row.dot(&lam.m_piezo);
                }
            }
        }
    }
    Loads {
        p_thermal,
        thermal_load,
        piezo_load,
    }
}

struct Loads {
    p_thermal: Vec<f64>,
    thermal_load: Vec<f64>,
    piezo_load: Vec<Vec<f64>>,
}

/// The temperature rise per degree of T0 at quadrature point `q` of element `e`.
fn temperature_shape(shape: TemperatureShape, mesh: &Mesh, e: usize, q: &QuadPoint) -> f64 {
    match shape {
        TemperatureShape::Uniform => 1.0,
        TemperatureShape::Sine => {
            let (ex, ey) = mesh.element_origin(e);
            let x = (ex as f64 + q.s) * mesh.dx;
            let y = (ey as f64 + q.t) * mesh.dy;
            (std::f64::consts::PI * x / mesh.a).sin() * (std::f64::consts::PI * y / mesh.b).sin()
        }
    }
}

impl PanelModel {
    /// Assembles the model of a (validated) case.
    pub fn build(case: &Case) -> Result<PanelModel> {
        case.validate()?;
        let mesh = Mesh::new(case.mesh.nx, case.mesh.ny, case.plate.a, case.plate.b);
        let bare = bare_laminate(case)?;
        let patched = if case.pzt.enabled {
            Some(patched_laminate(case)?)
        } else {
            None
        };
        let element_channel = element_channels(case, &mesh)?;
        let patched_elements: Vec<bool> = element_channel.iter().map(Option::is_some).collect();
        let channels = case.channel_count();
        let d110 = reference_bending_stiffness(case)?;
        let rho_h = bare.mass_per_area;
        let omega0 = (d110 / (rho_h * case.plate.a.powi(4))).sqrt();
        let laminate_of = |e: usize| -> &Laminate {
            match (&patched, patched_elements[e]) {
                (Some(p), true) => p,
                _ => &bare,
            }
        };

        let quad = mesh.quadrature(GAUSS_ORDER);
        let bending_map = DofMap::new(&mesh.bending_constraints(case.boundary.condition));
        let inplane_map = DofMap::new(&mesh.inplane_constraints());
        let elements = 0..mesh.element_count();
        let bw_b = bending_map.bandwidth(elements.clone().map(|e| mesh.bending_dofs(e)));
        let bw_m = inplane_map.bandwidth(elements.clone().map(|e| mesh.inplane_dofs(e)));
        if bending_map.free_count == 0 || inplane_map.free_count == 0 {
            return Err(PanelError::field(
                "mesh",
                format!("{} x {}", mesh.nx, mesh.ny),
                "a mesh with interior nodes (at least 2 x 2 elements)",
            ));
        }

        let kb_bare = bending_stiffness(&quad, &bare.d);
        let m_bare = mass_matrix(&quad, bare.mass_per_area);
        let km_bare = membrane_stiffness(&quad, &bare.a);
        let (kb_patch, m_patch, km_patch) = match &patched {
            Some(p) => (
                bending_stiffness(&quad, &p.d),
                mass_matrix(&quad, p.mass_per_area),
                membrane_stiffness(&quad, &p.a),
            ),
            None => (kb_bare, m_bare, km_bare),
        };
        let pick = |e: usize| patched.is_some() && patched_elements[e];
        let k_bending = assemble(
            &bending_map,
            bw_b,
            elements.clone().map(|e| {
                (
                    mesh.bending_dofs(e),
                    if pick(e) { kb_patch } else { kb_bare },
                )
            }),
        );
        let mass = assemble(
            &bending_map,
            bw_b,
            elements
                .clone()
                .map(|e| (mesh.bending_dofs(e), if pick(e) { m_patch } else { m_bare })),
        );
        let k_membrane = assemble(
            &inplane_map,
            bw_m,
            elements.clone().map(|e| {
                (
                    mesh.inplane_dofs(e),
                    if pick(e) { km_patch } else { km_bare },
                )
            }),
        );
        let k_membrane_factor = k_membrane.cholesky("in-plane stiffness K_m")?;

        // Temperature shape at the quadrature points, and the in-plane thermal load.
        let theta =
            |e: usize, q: &QuadPoint| temperature_shape(case.thermal.distribution, &mesh, e, q);
        let Loads {
            p_thermal,
            thermal_load,
            piezo_load,
        } = loads(
            &mesh,
            &quad,
            &inplane_map,
            &bending_map,
            channels,
            &laminate_of,
            &theta,
            &|e| if pick(e) { element_channel[e] } else { None },
        );
        let mut u_thermal = inplane_map.to_free(&p_thermal);
        k_membrane_factor.solve_in_place(&mut u_thermal);
        let u_thermal = inplane_map.to_full(&u_thermal);

        // In-plane actuation of one-face PZT: K_m u_P = int B_m^T N_p per channel and volt.
        let pushes_in_plane = patched
            .as_ref()
            .is_some_and(|p| p.n_piezo.norm() * case.plate.h > 1e-9 * p.m_piezo.norm());
        let (piezo_membrane_strain_per_volt, piezo_prestress_per_volt) = if pushes_in_plane {
            let drives = |e: usize, ch: usize| pick(e) && element_channel[e] == Some(ch);
            piezo_in_plane_actuation(
                &mesh,
                &quad,
                &inplane_map,
                &k_membrane_factor,
                channels,
                &laminate_of,
                &drives,
            )
        } else {
            (Vec::new(), Vec::new())
        };

        // Prestress N0 = A eps0 - N_T theta, and its geometric stiffness.
        let ThermalPrestress {
            prestress_per_t0,
            membrane_strain_per_t0,
            kg_elements,
        } = thermal_prestress(&mesh, &quad, &u_thermal, &laminate_of, &theta);
        let k_geometric = assemble(
            &bending_map,
            bw_b,
            elements.map(|e| (mesh.bending_dofs(e), kg_elements[e])),
        );

        Ok(PanelModel {
            case: case.clone(),
            mesh,
            bare,
            patched,
            patched_elements,
            element_channel,
            d110,
            omega0,
            rho_h,
            bending_map,
            inplane_map,
            quad,
            k_bending,
            mass,
            k_geometric,
            k_membrane_factor,
            prestress_per_t0,
            membrane_strain_per_t0,
            thermal_load,
            piezo_load,
            piezo_membrane_strain_per_volt,
            piezo_prestress_per_volt,
        })
    }

    /// Laminate of element e.
    pub fn laminate(&self, e: usize) -> &Laminate {
        match (&self.patched, self.patched_elements[e]) {
            (Some(p), true) => p,
            _ => &self.bare,
        }
    }

    /// Whether any element has bending-extension coupling (unsymmetric lay-up).
    pub fn has_coupling(&self) -> bool {
        let scale = self.bare.a.norm() * self.case.plate.h;
        self.bare.b.norm() > 1e-9 * scale || self.patched.is_some_and(|p| p.b.norm() > 1e-9 * scale)
    }

    /// The `count` lowest vibration modes of K_b + t0 K_G, normalised so that
    /// phi^T M phi equals the bare panel mass rho h a b.
    pub fn vibration_modes(&self, t0: f64, count: usize) -> Result<Vec<VibrationMode>> {
        let k = if t0 == 0.0 {
            self.k_bending.clone()
        } else {
            self.k_bending.plus_scaled(t0, &self.k_geometric)
        };
        let factor = k.cholesky("vibration stiffness K_b + T0 K_G").map_err(|e| match e {
            PanelError::Numerical { .. } => PanelError::Model(format!(
                "K_b + T0 K_G is not positive definite at T0 = {t0} C: the panel is buckled (T0 >= T0_cr), so it has no linear vibration modes there"
            )),
            other => other,
        })?;
        let count = count.min(self.bending_map.free_count);
        let pairs =
            eigen::largest_positive(&k, &factor, &self.mass, count, 1e-10, "vibration modes")?;
        let reference_mass = self.rho_h * self.case.plate.a * self.case.plate.b;
        Ok(pairs
            .mu
            .iter()
            .zip(pairs.vectors)
            .map(|(&mu, x)| {
                // x^T K x = 1 and x^T M x = mu.
                let scale = (reference_mass / mu).sqrt();
                VibrationMode {
                    omega: (1.0 / mu).sqrt(),
                    shape: self
                        .bending_map
                        .to_full(&x.iter().map(|v| v * scale).collect::<Vec<_>>()),
                }
            })
            .collect())
    }

    /// The critical amplitude T0_cr (C) of the case's temperature shape: the smallest T0 > 0 for
    /// which K_b + T0 K_G is singular. None when heating never buckles the panel.
    pub fn critical_temperature(&self) -> Result<Option<f64>> {
        let factor = self.k_bending.cholesky("bending stiffness K_b")?;
        let minus_kg = SymBanded::zeros(self.k_geometric.dim(), self.k_geometric.bandwidth())
            .plus_scaled(-1.0, &self.k_geometric);
        match eigen::largest_positive(
            &self.k_bending,
            &factor,
            &minus_kg,
            1,
            1e-11,
            "thermal buckling",
        ) {
            Ok(p) => Ok(p.mu.first().map(|mu| 1.0 / mu)),
            Err(PanelError::Numerical { reason, .. })
                if reason.contains("positive eigenvalues") =>
            {
                Ok(None)
            }
            Err(e) => Err(e),
        }
    }

    /// w at (x, y) of a field given over all bending dofs, m.
    pub fn deflection_at(&self, field: &[f64], x: f64, y: f64) -> f64 {
        let (e, s, t) = self.mesh.locate(x, y);
        let sh = Shape::at(s, t, self.mesh.dx, self.mesh.dy);
        self.mesh
            .bending_dofs(e)
            .iter()
            .enumerate()
            .map(|(i, &d)| sh.n[i] * field[d])
            .sum()
    }

    /// Element matrices of the aerodynamic operators for one element (the same for all):
    /// K_A^e = int N^T N_x and G^e = int N^T N.
    pub fn aero_element_matrices(&self) -> ([[f64; NB]; NB], [[f64; NB]; NB]) {
        let mut ka = [[0.0; NB]; NB];
        let mut g = [[0.0; NB]; NB];
        for q in &self.quad {
            for i in 0..NB {
                for j in 0..NB {
                    ka[i][j] += q.weight * q.shape.n[i] * q.shape.nx[j];
                    g[i][j] += q.weight * q.shape.n[i] * q.shape.n[j];
                }
            }
        }
        (ka, g)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::case::Case;

    fn element_quad() -> (Mesh, Vec<QuadPoint>) {
        let mesh = Mesh::new(4, 3, 0.4, 0.3);
        let quad = mesh.quadrature(GAUSS_ORDER);
        (mesh, quad)
    }

    /// Nodal bending values of w = c0 + c1 x + c2 y + kxx x^2/2 on one element at the origin.
    fn nodal_bending(mesh: &Mesh, c: [f64; 3], kxx: f64) -> [f64; NB] {
        let mut u = [0.0; NB];
        for l in 0..4 {
            let (x, y) = ((l % 2) as f64 * mesh.dx, (l / 2) as f64 * mesh.dy);
            u[4 * l] = c[0] + c[1] * x + c[2] * y + 0.5 * kxx * x * x;
            u[4 * l + 1] = c[1] + kxx * x;
            u[4 * l + 2] = c[2];
        }
        u
    }

    fn energy<const N: usize>(k: &[[f64; N]; N], u: &[f64; N]) -> f64 {
        (0..N)
            .map(|i| (0..N).map(|j| u[i] * k[i][j] * u[j]).sum::<f64>())
            .sum()
    }

    #[test]
    fn rigid_motions_strain_nothing_and_constant_curvature_gives_d11_times_area() {
        let (mesh, quad) = element_quad();
        let lam = bare_laminate(&Case::paper_note_basis()).unwrap();
        let kb = bending_stiffness(&quad, &lam.d);
        let rigid = nodal_bending(&mesh, [0.3, -1.2, 0.7], 0.0);
        let scale = lam.d[(0, 0)] * mesh.dx * mesh.dy;
        assert!(
            energy(&kb, &rigid).abs() < 1e-9 * scale,
            "rigid energy {}",
            energy(&kb, &rigid)
        );
        // w = x^2 / 2: kappa = (-1, 0, 0), so u^T K u = D11 * area exactly.
        let bend = nodal_bending(&mesh, [0.0, 0.0, 0.0], 1.0);
        let e = energy(&kb, &bend);
        assert!((e - scale).abs() < 1e-10 * scale, "{e} vs {scale}");
    }

    #[test]
    fn constant_membrane_strain_gives_a11_times_area() {
        let (mesh, quad) = element_quad();
        let lam = bare_laminate(&Case::paper_note_basis()).unwrap();
        let km = membrane_stiffness(&quad, &lam.a);
        let mut u = [0.0; NM];
        let mut rigid = [0.0; NM];
        for l in 0..4 {
            let (x, y) = ((l % 2) as f64 * mesh.dx, (l / 2) as f64 * mesh.dy);
            u[2 * l] = x; // eps_x = 1
            rigid[2 * l] = 0.2 - 0.5 * y; // translation + rotation
            rigid[2 * l + 1] = -0.1 + 0.5 * x;
        }
        let area = mesh.dx * mesh.dy;
        assert!((energy(&km, &u) - lam.a[(0, 0)] * area).abs() < 1e-10 * lam.a[(0, 0)] * area);
        assert!(energy(&km, &rigid).abs() < 1e-12 * lam.a[(0, 0)] * area);
    }

    #[test]
    fn global_matrices_are_symmetric_and_the_aero_matrix_is_skew_after_constraints() {
        let model = PanelModel::build(&Case::paper_note_basis()).unwrap();
        let (ka, g) = model.aero_element_matrices();
        for i in 0..NB {
            for j in 0..NB {
                assert!((g[i][j] - g[j][i]).abs() < 1e-15);
            }
        }
        // Assemble K_A densely over the free dofs and check K_A + K_A^T = 0.
        let map = &model.bending_map;
        let n = map.free_count;
        let mut dense = nalgebra::DMatrix::<f64>::zeros(n, n);
        for e in 0..model.mesh.element_count() {
            let dofs = model.mesh.bending_dofs(e);
            for i in 0..NB {
                for j in 0..NB {
                    if let (Some(a), Some(b)) =
                        (map.full_to_free[dofs[i]], map.full_to_free[dofs[j]])
                    {
                        dense[(a, b)] += ka[i][j];
                    }
                }
            }
        }
        let skew = (&dense + dense.transpose()).norm() / dense.norm();
        assert!(skew < 1e-12, "K_A + K_A^T relative norm {skew}");
        // Banded storage is symmetric by construction; check a product against its transpose.
        let x: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).sin()).collect();
        let y: Vec<f64> = (0..n).map(|i| (i as f64 * 0.11).cos()).collect();
        for m in [&model.k_bending, &model.mass, &model.k_geometric] {
            let (a, b) = (m.bilinear(&x, &y), m.bilinear(&y, &x));
            assert!((a - b).abs() < 1e-12 * a.abs().max(1e-30));
        }
    }
}
