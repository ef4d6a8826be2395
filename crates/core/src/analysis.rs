//! The linear analyses of one case, collected into one report (`panel-flutter analyze`).

use serde::Serialize;

use crate::basis::choose_basis;
use crate::case::Case;
use crate::design_model::DesignModel;
use crate::error::{PanelError, Result};
use crate::flutter::{flutter_boundary, FlutterPoint};
use crate::modal::{reduce_basis, ModalModel, ModeInfo};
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
    /// lambda_cr with the converged basis (`converged_basis`), beside the chosen basis's one.
    pub lambda_cr_converged: Option<f64>,
    pub converged_basis: ConvergedBasis,
    /// (lambda_cr - lambda_cr_converged) / lambda_cr_converged.
    pub basis_truncation_error: Option<f64>,
    /// The two boundaries again without aerodynamic damping (c_a = 0), in the same bases: how
    /// much of lambda_cr the damping decides. With the patch's mass far from uniform the
    /// damping (proportional to area) is not proportional to the mass, and even a small c_a
    /// moves the converged boundary (the guide's "Aerodynamic damping").
    pub lambda_cr_without_damping: Option<f64>,
    pub lambda_cr_converged_without_damping: Option<f64>,
    pub lambda: f64,
    pub t0_c: f64,
    pub ca: f64,
    pub v_max_v: f64,
    /// Why a value is missing, if one is.
    pub notes: Vec<String>,
}

/// The basis the converged lambda_cr is computed with.
#[derive(Debug, Clone, Serialize)]
pub struct ConvergedBasis {
    pub selection: String,
    pub modes: usize,
}

/// A chosen basis whose lambda_cr is further than this from the converged one gets a warning.
pub const TRUNCATION_WARNING: f64 = 0.05;

/// lambda_cr of the lowest `CONVERGED_BASIS_MODES` modes (linear model only) and that basis.
pub fn converged_lambda_cr(model: &PanelModel) -> Result<(Option<f64>, ConvergedBasis)> {
    let (linear, basis) = converged_linear_model(model)?;
    let lambda_cr = flutter_boundary(&linear, model.case.thermal.t0)?.map(|f| f.lambda_cr);
    Ok((lambda_cr, basis))
}

/// The linear modal model of the lowest `CONVERGED_BASIS_MODES` modes, and that basis.
fn converged_linear_model(model: &PanelModel) -> Result<(ModalModel, ConvergedBasis)> {
    let modes = crate::basis::CONVERGED_BASIS_MODES.min(model.bending_map.free_count);
    let linear = crate::basis::reduce_linear(model, modes, crate::case::ModeSelection::Lowest)?;
    Ok((
        linear,
        ConvergedBasis {
            selection: "lowest".into(),
            modes,
        },
    ))
}

/// lambda_cr of `modal` with its aerodynamic damping coefficient set to `ca`.
pub fn lambda_cr_with_damping(modal: &ModalModel, t0: f64, ca: f64) -> Result<Option<f64>> {
    Ok(flutter_boundary(&modal.with_aero_damping(ca), t0)?.map(|f| f.lambda_cr))
}

/// The warning for a basis whose lambda_cr is off the converged one by more than
/// `TRUNCATION_WARNING`.
pub fn truncation_warning(
    lambda_cr: f64,
    converged: f64,
    basis: &ConvergedBasis,
) -> Option<String> {
    let error = (lambda_cr - converged) / converged;
    (error.abs() > TRUNCATION_WARNING).then(|| {
        format!(
            "the chosen modal basis puts lambda_cr at {lambda_cr:.1}, {:.0} % {} the converged {converged:.1} ({} {} modes): results depend on the basis, closed-loop answers more than lambda_cr; modes.selection = \"coalescence\" converges lambda_cr with 8 modes",
            100.0 * error.abs(),
            if error < 0.0 { "below" } else { "above" },
            basis.modes,
            basis.selection
        )
    })
}

/// The warning for a closed-loop answer (lambda_max, the controllers' experiment) computed in a
/// basis whose lambda_cr is off the converged one by more than `TRUNCATION_WARNING`: such
/// answers move further with the basis than lambda_cr does (README, "The closed-loop answers
/// in a converged basis").
pub fn closed_loop_basis_warning(model: &PanelModel, lambda_cr: f64) -> Result<Option<String>> {
    let (converged, basis) = converged_lambda_cr(model)?;
    Ok(converged
        .and_then(|c| truncation_warning(lambda_cr, c, &basis))
        .map(|w| {
            format!(
                "{w}, but LQR's lambda_max and FL's suppressible intervals change with the number of modes even then (README: \"The closed-loop answers in a converged basis\")"
            )
        }))
}

/// Everything that one case's model needs, built once.
pub struct BuiltCase {
    /// What it was built from: another case builds the same model exactly when its
    /// `model_spec()` equals this.
    pub spec: crate::case::ModelSpec,
    pub model: PanelModel,
    /// The plant: the reduced model in the case's `modes` basis.
    pub modal: ModalModel,
    /// The controller's design model when `control.design_basis` is not the plant's basis.
    pub design: Option<DesignModel>,
    /// lambda_cr of the lowest modes the basis was chosen from, when its selection computed it
    /// (the coalescence and flutter-range selections): (modes, lambda_cr).
    reference_boundary: Option<(usize, Option<f64>)>,
}

impl BuiltCase {
    pub fn build(case: &Case) -> Result<BuiltCase> {
        let model = PanelModel::build(case)?;
        let basis = choose_basis(&model, case.modes.count, case.modes.selection)?;
        let reference_boundary = basis.reference_boundary;
        let modal = reduce_basis(&model, basis, true)?;
        let design = DesignModel::build(&model, &modal)?;
        Ok(BuiltCase {
            spec: case.model_spec(),
            model,
            modal,
            design,
            reference_boundary,
        })
    }

    /// [`converged_lambda_cr`] of this model, taken from the basis selection when it computed
    /// the same boundary (the same modes, reduced the same way), else computed.
    pub fn converged_lambda_cr(&self) -> Result<(Option<f64>, ConvergedBasis)> {
        let modes = crate::basis::CONVERGED_BASIS_MODES.min(self.model.bending_map.free_count);
        match self.reference_boundary {
            Some((count, lambda_cr)) if count == modes => Ok((
                lambda_cr,
                ConvergedBasis {
                    selection: "lowest".into(),
                    modes,
                },
            )),
            _ => converged_lambda_cr(&self.model),
        }
    }

    /// The model the controller is designed on: the design basis's, or the plant's.
    pub fn design_modal(&self) -> &ModalModel {
        self.design.as_ref().map_or(&self.modal, |d| &d.modal)
    }

    /// The model `case` would build is this one.
    pub fn is_model_of(&self, case: &Case) -> bool {
        self.spec == case.model_spec()
    }

    /// `case` may run on this model: it describes the same model, at any operating point
    /// (lambda, T0), with any controller and simulation settings. Checked where a whole case
    /// meets a built model: the explorer's studies (`StudyPlan::new`), a study file's shards
    /// (`study::shard_units`) and the live run's readout (`live::run`), so that a misuse is one
    /// error, not a note on every point of a study. A run alone (`RunSpec`) holds no model and
    /// needs no check.
    pub fn check_case(&self, case: &Case) -> Result<()> {
        match self.spec.differing_section(&case.model_spec()) {
            Some(section) => Err(PanelError::ModelMismatch { section }),
            None => Ok(()),
        }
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
    if model.has_coupling() {
        notes.push(
            "the lay-up has bending-stretching coupling (B != 0): the natural frequencies and T0_cr above are of the bending stiffness alone; the modal basis, lambda_cr and the nonlinear model include the coupling (its in-plane response condensed into the modal stiffness, and the quadratic modal force)".into(),
        );
    }
    if flutter.is_none() && notes.is_empty() {
        notes.push(format!(
            "no flutter boundary below lambda = {}",
            crate::flutter::SCAN_LIMIT
        ));
    }
    let without_damping = |modal: &ModalModel, notes: &mut Vec<String>| match lambda_cr_with_damping(
        modal, t0, 0.0,
    ) {
        Ok(v) => Ok(v),
        Err(PanelError::Model(msg)) => {
            notes.push(format!("lambda_cr without aerodynamic damping: {msg}"));
            Ok(None)
        }
        Err(e) => Err(e),
    };
    let lambda_cr_without_damping = without_damping(&built.modal, &mut notes)?;
    let (lambda_cr_converged, converged_basis, lambda_cr_converged_without_damping) =
        match converged_linear_model(model) {
            Ok((linear, basis)) => {
                let converged = match flutter_boundary(&linear, t0) {
                    Ok(p) => p.map(|f| f.lambda_cr),
                    Err(PanelError::Model(msg)) => {
                        notes.push(format!("converged lambda_cr: {msg}"));
                        None
                    }
                    Err(e) => return Err(e),
                };
                (converged, basis, without_damping(&linear, &mut notes)?)
            }
            Err(PanelError::Model(msg)) => {
                notes.push(format!("converged lambda_cr: {msg}"));
                (
                    None,
                    ConvergedBasis {
                        selection: "lowest".into(),
                        modes: 0,
                    },
                    None,
                )
            }
            Err(e) => return Err(e),
        };
    let basis_truncation_error = match (flutter, lambda_cr_converged) {
        (Some(f), Some(c)) => {
            notes.extend(truncation_warning(f.lambda_cr, c, &converged_basis));
            Some((f.lambda_cr - c) / c)
        }
        _ => None,
    };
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
        lambda_cr_converged,
        converged_basis,
        basis_truncation_error,
        lambda_cr_without_damping,
        lambda_cr_converged_without_damping,
        lambda: case.aero.lambda,
        t0_c: t0,
        ca: case.aero.ca,
        v_max_v: case.v_max(),
        notes,
    })
}

/// One leading-edge patch layout of the calibration study.
#[derive(Debug, Clone, Serialize)]
pub struct PatchStudyRow {
    /// Element columns from the leading edge.
    pub columns: usize,
    /// Element rows, centred on the span.
    pub rows: usize,
    pub x1_m: f64,
    pub y0_m: f64,
    pub y1_m: f64,
    pub delta_t_cr_c: Option<f64>,
    pub lambda_cr: Option<f64>,
}

/// T0_cr and lambda_cr for rectangular leading-edge patches of whole elements (`columns` x
/// `rows`, centred spanwise), on the case's mesh: the data behind the `paper` patch choice.
pub fn patch_study(case: &Case, max_columns: usize) -> Result<Vec<PatchStudyRow>> {
    let (nx, ny) = (case.mesh.nx, case.mesh.ny);
    let (dx, dy) = (case.plate.a / nx as f64, case.plate.b / ny as f64);
    let mut rows = Vec::new();
    for columns in 1..=max_columns.min(nx) {
        for span in (1..=ny).filter(|r| (ny - r) % 2 == 0) {
            let mut c = case.clone();
            c.pzt.enabled = true;
            let y0 = ((ny - span) / 2) as f64 * dy;
            c.pzt.patches = vec![crate::case::Patch {
                x0: 0.0,
                x1: columns as f64 * dx,
                y0,
                y1: y0 + span as f64 * dy,
                channel: 0,
            }];
            let built = BuiltCase::build(&c)?;
            let t_cr = built.model.critical_temperature()?;
            let lambda_cr = flutter_boundary(&built.modal, 0.0)?.map(|f| f.lambda_cr);
            rows.push(PatchStudyRow {
                columns,
                rows: span,
                x1_m: columns as f64 * dx,
                y0_m: y0,
                y1_m: y0 + span as f64 * dy,
                delta_t_cr_c: t_cr,
                lambda_cr,
            });
        }
    }
    Ok(rows)
}

/// One row of the mesh and mode-count convergence study.
#[derive(Debug, Clone, Serialize)]
pub struct ConvergenceRow {
    pub mesh: [usize; 2],
    pub modes: usize,
    pub selection: String,
    pub first_frequencies_hz: Vec<f64>,
    pub delta_t_cr_c: Option<f64>,
    pub lambda_cr: Option<f64>,
    pub flutter_omega_over_omega0: Option<f64>,
}

/// lambda_cr, T0_cr and the lowest frequencies for each mesh and mode count.
pub fn convergence_study(
    case: &Case,
    meshes: &[[usize; 2]],
    bases: &[(crate::case::ModeSelection, usize)],
) -> Result<Vec<ConvergenceRow>> {
    let mut rows = Vec::new();
    for &[nx, ny] in meshes {
        {
            for &(selection, count) in bases {
                let mut c = case.clone();
                c.mesh.nx = nx;
                c.mesh.ny = ny;
                c.modes.count = count;
                c.modes.selection = selection;
                let built = BuiltCase::build(&c)?;
                let freqs = built
                    .model
                    .vibration_modes(0.0, 3)?
                    .iter()
                    .map(|m| m.omega / (2.0 * std::f64::consts::PI))
                    .collect();
                let flutter = flutter_boundary(&built.modal, c.thermal.t0)?;
                rows.push(ConvergenceRow {
                    mesh: [nx, ny],
                    modes: count,
                    selection: selection.name().into(),
                    first_frequencies_hz: freqs,
                    delta_t_cr_c: built.model.critical_temperature()?,
                    lambda_cr: flutter.map(|f| f.lambda_cr),
                    flutter_omega_over_omega0: flutter.map(|f| f.omega_over_omega0),
                });
            }
        }
    }
    Ok(rows)
}
