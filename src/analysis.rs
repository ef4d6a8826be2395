//! The linear analyses of one case, collected into one report (`panel-flutter analyze`).

use serde::Serialize;

use crate::case::Case;
use crate::error::{PanelError, Result};
use crate::flutter::{flutter_boundary, FlutterPoint};
use crate::modal::{reduce, ModalModel, ModeInfo};
use crate::model::PanelModel;

#[derive(Debug, Clone, Serialize)]
pub struct AnalysisReport {
    pub case: String,
    pub mesh: [usize; 2],
    pub bending_dofs: usize,
    pub inplane_dofs: usize,
    pub patched_elements: usize,
    pub d110_n_m: f64,
    pub omega0_rad_s: f64,
    /// The lowest ten of the full model at the case's T0 (empty when T0 >= T0_cr).
    pub natural_frequencies_hz: Vec<f64>,
    pub modal_basis: Vec<ModeInfo>,
    /// Critical amplitude of the case's temperature shape, C.
    pub delta_t_cr_c: Option<f64>,
    pub lambda_cr: Option<f64>,
    pub flutter_omega_over_omega0: Option<f64>,
    pub flutter_frequency_hz: Option<f64>,
    pub lambda: f64,
    pub t0_c: f64,
    pub ca: f64,
    pub v_max_v: f64,
    /// Why a value is missing, if one is.
    pub notes: Vec<String>,
}

/// Everything that one case's model needs, built once.
pub struct BuiltCase {
    pub model: PanelModel,
    pub modal: ModalModel,
}

impl BuiltCase {
    pub fn build(case: &Case) -> Result<BuiltCase> {
        let model = PanelModel::build(case)?;
        let modal = reduce(&model)?;
        Ok(BuiltCase { model, modal })
    }
}

pub fn analyze(built: &BuiltCase) -> Result<AnalysisReport> {
    let model = &built.model;
    let case = &model.case;
    let mut notes = Vec::new();
    let delta_t_cr = model.critical_temperature()?;
    let t0 = case.thermal.t0;
    let natural = match model.vibration_modes(t0, 10) {
        Ok(modes) => modes
            .iter()
            .map(|m| m.omega / (2.0 * std::f64::consts::PI))
            .collect(),
        Err(PanelError::Model(msg)) => {
            notes.push(msg);
            Vec::new()
        }
        Err(e) => return Err(e),
    };
    let flutter: Option<FlutterPoint> = match flutter_boundary(&built.modal, t0) {
        Ok(p) => p,
        Err(PanelError::Model(msg)) => {
            notes.push(msg);
            None
        }
        Err(e) => return Err(e),
    };
    if flutter.is_none() && notes.is_empty() {
        notes.push(format!(
            "no flutter boundary below lambda = {}",
            crate::flutter::SCAN_LIMIT
        ));
    }
    Ok(AnalysisReport {
        case: case.name.clone(),
        mesh: [case.mesh.nx, case.mesh.ny],
        bending_dofs: model.bending_map.free_count,
        inplane_dofs: model.inplane_map.free_count,
        patched_elements: model.patched_elements.iter().filter(|&&p| p).count(),
        d110_n_m: model.d110,
        omega0_rad_s: model.omega0,
        natural_frequencies_hz: natural,
        modal_basis: built.modal.modes.clone(),
        delta_t_cr_c: delta_t_cr,
        lambda_cr: flutter.map(|f| f.lambda_cr),
        flutter_omega_over_omega0: flutter.map(|f| f.omega_over_omega0),
        flutter_frequency_hz: flutter
            .map(|f| f.omega_over_omega0 * model.omega0 / (2.0 * std::f64::consts::PI)),
        lambda: case.aero.lambda,
        t0_c: t0,
        ca: case.aero.ca,
        v_max_v: case.v_max(),
        notes,
    })
}
