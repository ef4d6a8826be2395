//! The controller's design model apart from the plant (`control.design_basis`): the reduced
//! model in the design basis, and the projection that maps the plant's modal coordinates onto
//! it. A controller is designed on a small model and runs on the real structure; with a design
//! basis smaller than the plant's, the energy in plant modes it does not know (spillover) is
//! part of the simulation.

use nalgebra::DMatrix;

use crate::basis::choose_basis;
use crate::case::ModeSelection;
use crate::error::{PanelError, Result};
use crate::modal::{reduce_basis, ModalModel};
use crate::model::PanelModel;

/// A design mode must lie in the plant's span to this share of its mass norm: the bases are
/// mass-orthonormal eigenvectors of one finite-element model, so a design mode the plant keeps
/// projects with a residual of order the eigensolver's tolerance (1e-10), and one it does not
/// keep with a residual of order one.
pub const REPRESENTATION_TOLERANCE: f64 = 1e-6;

/// The controller's model in its own basis and the map from the plant's coordinates to it.
#[derive(Debug, Clone)]
pub struct DesignModel {
    pub selection: ModeSelection,
    /// The reduced model in the design basis (with its cubic tensor: the feedback
    /// linearisation law and the EKF use it).
    pub modal: ModalModel,
    /// n_design x n_plant: eta_design = projection eta_plant, the mass-weighted projection
    /// Phi_d^T M Phi_p / (rho h a b) of the plant's modes on the design modes.
    pub projection: DMatrix<f64>,
}

impl DesignModel {
    /// The design model of the case's `control.design_basis`, or None when it is the plant's
    /// own basis (the controller then works in the plant's coordinates, as without one).
    pub fn build(model: &PanelModel, plant: &ModalModel) -> Result<Option<DesignModel>> {
        let case = &model.case;
        if !case.control.design_basis.differs_from(&case.modes) {
            return Ok(None);
        }
        let (selection, count) = case.design_basis_resolved();
        if count > plant.n {
            return Err(PanelError::field(
                "control.design_basis.count",
                count,
                format!("at most the plant's {} modes (modes.count)", plant.n),
            ));
        }
        let basis = choose_basis(model, count, selection)?;
        let modal = reduce_basis(model, basis, true)?;
        let reference_mass = model.rho_h * case.plate.a * case.plate.b;
        let free = |shape: &[f64]| model.bending_map.to_free(shape);
        let plant_free: Vec<Vec<f64>> = plant.shapes.iter().map(|s| free(s)).collect();
        let mut projection = DMatrix::zeros(modal.n, plant.n);
        for (d, shape) in modal.shapes.iter().enumerate() {
            let design_free = free(shape);
            for (p, plant_shape) in plant_free.iter().enumerate() {
                projection[(d, p)] =
                    model.mass.bilinear(&design_free, plant_shape) / reference_mass;
            }
            let represented: f64 = projection.row(d).iter().map(|v| v * v).sum();
            let outside = 1.0 - represented;
            if outside > REPRESENTATION_TOLERANCE {
                let info = &modal.modes[d];
                return Err(PanelError::field(
                    "control.design_basis",
                    format!("\"{}:{count}\"", selection.name()),
                    format!(
                        "a basis the plant's modes ({} {}) contain: its mode {} ({} x {} half-waves, {:.1} Hz) lies {:.1} % outside them; enlarge modes.count or design on the plant's selection",
                        case.modes.count,
                        case.modes.selection.name(),
                        d + 1,
                        info.streamwise_half_waves,
                        info.spanwise_half_waves,
                        info.frequency_hz,
                        100.0 * outside
                    ),
                ));
            }
        }
        Ok(Some(DesignModel {
            selection,
            modal,
            projection,
        }))
    }
}

/// The plant's modal coordinates on the design basis: `out` = `projection` `plant`.
pub fn project(projection: &DMatrix<f64>, plant: &[f64], out: &mut [f64]) {
    for (d, o) in out.iter_mut().enumerate() {
        *o = plant
            .iter()
            .enumerate()
            .map(|(p, x)| projection[(d, p)] * x)
            .sum();
    }
}

/// A gain on the design state (m x 2 n_design) as a gain on the plant state
/// (m x 2 n_plant): G [P 0; 0 P].
pub fn gain_on_plant(projection: &DMatrix<f64>, design_gain: &DMatrix<f64>) -> DMatrix<f64> {
    let (nd, np) = projection.shape();
    let m = design_gain.nrows();
    let mut out = DMatrix::zeros(m, 2 * np);
    for half in 0..2 {
        let g = design_gain.columns(half * nd, nd);
        out.columns_mut(half * np, np).copy_from(&(g * projection));
    }
    out
}

/// The share of the plant's modal energy outside the design basis at (eta, eta'):
/// E(r) / E(x), with r = x - P^T P x and E = (|eta'|^2 + eta^T K0 eta) / 2 with the plant's
/// structural stiffness K0 (the design modes are mass-orthonormal, so P^T P x is the part of
/// x the design basis holds). Returns (E(r), E(x)).
pub fn energy_outside(
    projection: &DMatrix<f64>,
    k0: &DMatrix<f64>,
    eta: &[f64],
    vel: &[f64],
) -> (f64, f64) {
    let residual = |x: &[f64]| {
        let mut design = vec![0.0; projection.nrows()];
        project(projection, x, &mut design);
        let mut r = x.to_vec();
        for (d, y) in design.iter().enumerate() {
            for (p, ri) in r.iter_mut().enumerate() {
                *ri -= projection[(d, p)] * y;
            }
        }
        r
    };
    (
        linear_modal_energy(k0, &residual(eta), &residual(vel)),
        linear_modal_energy(k0, eta, vel),
    )
}

/// (|eta'|^2 + eta^T K0 eta) / 2: the linear modal energy of a state (tau units).
pub fn linear_modal_energy(k0: &DMatrix<f64>, eta: &[f64], vel: &[f64]) -> f64 {
    let n = eta.len();
    let mut s: f64 = vel.iter().map(|x| x * x).sum();
    for i in 0..n {
        for j in 0..n {
            s += eta[i] * k0[(i, j)] * eta[j];
        }
    }
    0.5 * s
}
