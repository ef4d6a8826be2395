//! The case: the whole model in one TOML document, built-in presets, and `--set key=value`
//! overrides. SI units throughout (metres, pascals, kelvin differences in degrees C, volts).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::error::{PanelError, Result};

/// A material of the library. Angles and orientations are applied per ply, not here.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Material {
    /// A unidirectional ply: moduli in Pa, density in kg/m^3, expansion in 1/C.
    Orthotropic {
        e1: f64,
        e2: f64,
        g12: f64,
        nu12: f64,
        rho: f64,
        alpha1: f64,
        alpha2: f64,
    },
    Isotropic {
        e: f64,
        nu: f64,
        rho: f64,
        alpha: f64,
    },
    /// A poled piezoceramic, isotropic in its plane: d31, d32 in m/V, eps33 in F/m.
    Piezo {
        e: f64,
        nu: f64,
        rho: f64,
        alpha: f64,
        d31: f64,
        d32: f64,
        eps33: f64,
    },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Plate {
    /// Length along the flow, m.
    pub a: f64,
    /// Span, m.
    pub b: f64,
    /// Total laminate thickness, m. The plies' thicknesses are scaled to it.
    pub h: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ply {
    pub material: String,
    /// Fibre angle from the flow direction x, degrees.
    pub angle_deg: f64,
    /// Nominal ply thickness, m (scaled so that the plies add up to `plate.h`).
    pub thickness: f64,
}

/// A rectangle on the plate, m. The PZT covers every element whose centre lies inside it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Patch {
    pub x0: f64,
    pub x1: f64,
    pub y0: f64,
    pub y1: f64,
    /// Actuator channel: patches on one channel share one voltage. Channels are numbered
    /// 0..m-1, each with at least one patch.
    #[serde(default)]
    pub channel: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pzt {
    /// false leaves the bare laminate (no PZT mass, stiffness or actuation).
    pub enabled: bool,
    pub material: String,
    /// Thickness of each PZT layer, m.
    pub thickness: f64,
    /// Where the PZT is bonded: both faces (a bimorph driven in opposite polarity: a pure
    /// moment), or one face only (a moment and an in-plane force: bending-stretching coupling).
    #[serde(default)]
    pub faces: PztFaces,
    pub patches: Vec<Patch>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PztFaces {
    #[default]
    Both,
    Top,
    Bottom,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EdgeSupport {
    /// w = 0 on every edge, rotations free, in-plane displacements u = v = 0.
    SimplySupported,
    /// w and both slopes zero on every edge, u = v = 0.
    Clamped,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Boundary {
    pub condition: EdgeSupport,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Aero {
    /// Nondimensional dynamic pressure lambda = rho_a V^2 a^3 / (beta D110).
    pub lambda: f64,
    /// Aerodynamic damping coefficient c_a; g_a = sqrt(lambda c_a).
    pub ca: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TemperatureShape {
    /// dT = T0 sin(pi x / a) sin(pi y / b).
    Sine,
    /// dT = T0 everywhere.
    Uniform,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Thermal {
    /// Amplitude of the temperature rise, C.
    pub t0: f64,
    pub distribution: TemperatureShape,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mesh {
    /// Elements along the flow (x).
    pub nx: usize,
    /// Elements along the span (y).
    pub ny: usize,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ModeSelection {
    /// The lowest modes with one spanwise half-wave, picked by shape.
    Streamwise,
    /// The lowest modes, whatever their shape.
    Lowest,
    /// The modes that take the largest part in the flutter root at lambda_cr of the lowest
    /// `basis::CONVERGED_BASIS_MODES` (see `basis::select_coalescence`).
    Coalescence,
    /// The modes that take the largest part in the least-stable root anywhere from lambda_cr
    /// to lambda-max's default end (see `basis::select_flutter_range`): a basis for the
    /// closed-loop answers, which live up there.
    FlutterRange,
}

impl ModeSelection {
    /// The name a case file and a flag use: streamwise, lowest, coalescence, flutter-range.
    pub fn name(self) -> &'static str {
        match self {
            ModeSelection::Streamwise => "streamwise",
            ModeSelection::Lowest => "lowest",
            ModeSelection::Coalescence => "coalescence",
            ModeSelection::FlutterRange => "flutter-range",
        }
    }

    /// Every selection, in the order the help text names them.
    pub const ALL: [ModeSelection; 4] = [
        ModeSelection::Streamwise,
        ModeSelection::Lowest,
        ModeSelection::Coalescence,
        ModeSelection::FlutterRange,
    ];

    /// The selection depends on T0 (it is chosen at the flutter boundary of the case's T0).
    pub fn depends_on_t0(self) -> bool {
        matches!(
            self,
            ModeSelection::Coalescence | ModeSelection::FlutterRange
        )
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Modes {
    pub count: usize,
    pub selection: ModeSelection,
    /// Modes whose frequencies differ by less than this fraction are one cluster, rotated
    /// to pure half-wave content before they are classified (see `basis::select_modes`).
    #[serde(default = "default_cluster_tolerance")]
    pub cluster_tolerance: f64,
}

/// 2 %: two analytically coinciding frequencies split in the finite-element model by the
/// difference of their discretisation errors. Among the lowest 10 modes of the presets on the
/// 12 x 6 mesh that split reaches 0.98 % (the square's (1,4) and (4,1), 1.5 elements per
/// spanwise half-wave; the (2,1)/(1,2) pair splits by 0.05 %), while the closest distinct pair
/// is 5.5 % apart (paper, modes 9 and 10). Merging two distinct modes would do no harm either:
/// the rotation stays inside their span and the modal stiffness keeps their coupling exactly.
pub const DEFAULT_CLUSTER_TOLERANCE: f64 = 0.02;

fn default_cluster_tolerance() -> f64 {
    DEFAULT_CLUSTER_TOLERANCE
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Actuator {
    /// Largest allowed electric field in the PZT, V/m; V_max = e_max * pzt.thickness.
    pub e_max: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Observation {
    pub x_over_a: f64,
    pub y_over_b: f64,
}

/// A sensor on the plate (`[[sensors]]`), read by the observer at the controller's rate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Sensor {
    /// w/h at (x_over_a a, y_over_b b); `noise` is the standard deviation of each reading, in
    /// w/h.
    Displacement {
        x_over_a: f64,
        y_over_b: f64,
        #[serde(default)]
        noise: f64,
    },
    /// The mean over the rectangle [x0, x1] x [y0, y1] (metres) of eps_x + eps_y at the
    /// laminate's top face, from bending (what a PZT film with d31 = d32 bonded there
    /// integrates; the membrane strain is left out, see README "Observers"); `noise` is the
    /// standard deviation of each reading, in strain.
    Strain {
        x0: f64,
        x1: f64,
        y0: f64,
        y1: f64,
        #[serde(default)]
        noise: f64,
    },
}

impl Sensor {
    pub fn noise(&self) -> f64 {
        match self {
            Sensor::Displacement { noise, .. } | Sensor::Strain { noise, .. } => *noise,
        }
    }

    /// What one reading is, in words, for tables and plots.
    pub fn describe(&self) -> String {
        match self {
            Sensor::Displacement {
                x_over_a, y_over_b, ..
            } => format!("w/h at ({x_over_a}, {y_over_b})"),
            Sensor::Strain { x0, x1, y0, y1, .. } => {
                format!("strain over [{x0}, {x1}] x [{y0}, {y1}] m")
            }
        }
    }

    /// Parses the command line's `--sensor`: `displacement:X_OVER_A,Y_OVER_B[:NOISE]` or
    /// `strain:X0,X1,Y0,Y1[:NOISE]` (metres); the case checks the ranges.
    pub fn parse_spec(spec: &str) -> Result<Sensor> {
        let allowed = "displacement:X_OVER_A,Y_OVER_B[:NOISE] or strain:X0,X1,Y0,Y1[:NOISE] (metres), e.g. displacement:0.3,0.5:0.001";
        let bad = || PanelError::field("--sensor", format!("\"{spec}\""), allowed);
        let mut parts = spec.split(':');
        let kind = parts.next().unwrap_or_default().trim();
        let coords: Vec<f64> = parts
            .next()
            .ok_or_else(bad)?
            .split(',')
            .map(|v| v.trim().parse::<f64>())
            .collect::<std::result::Result<_, _>>()
            .map_err(|_| bad())?;
        let noise = match parts.next() {
            Some(v) => v.trim().parse::<f64>().map_err(|_| bad())?,
            None => 0.0,
        };
        if parts.next().is_some() {
            return Err(bad());
        }
        match (kind, coords.as_slice()) {
            ("displacement", [x, y]) => Ok(Sensor::Displacement {
                x_over_a: *x,
                y_over_b: *y,
                noise,
            }),
            ("strain", [x0, x1, y0, y1]) => Ok(Sensor::Strain {
                x0: *x0,
                x1: *x1,
                y0: *y0,
                y1: *y1,
                noise,
            }),
            _ => Err(bad()),
        }
    }
}

/// How the controller learns the state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ObserverKind {
    /// The exact modal state (the note's assumption).
    #[default]
    None,
    /// A steady-state Kalman filter on the linear modal model.
    Kalman,
    /// An extended Kalman filter on the nonlinear modal model.
    Ekf,
}

impl ObserverKind {
    pub fn name(self) -> &'static str {
        match self {
            ObserverKind::None => "none",
            ObserverKind::Kalman => "kalman",
            ObserverKind::Ekf => "ekf",
        }
    }
}

/// Default intensity of the modal acceleration noise the observers assume (tau units).
pub const DEFAULT_PROCESS_NOISE: f64 = 1e-2;

fn default_process_noise() -> f64 {
    DEFAULT_PROCESS_NOISE
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum IntegratorKind {
    /// Newmark-beta, average acceleration, Newton iterations on the exact tangent.
    Newmark,
    /// Classical fourth-order Runge-Kutta.
    Rk4,
    /// Dormand-Prince 5(4) with error control (`simulation.rtol`) and dense output: the
    /// integrator picks its own steps and the run is reported on a uniform grid.
    Adaptive,
}

/// What the linearised closed loop asks of the default step while a controller is on
/// (`simulation.closed_loop_step`; the fixed-step integrators, when `dt_tau` is 0; the
/// adaptive integrator's output grid ignores it). The open loop's rule always applies, and
/// so does the closed loop's fastest root (8 steps a period, RK4's stability).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ClosedLoopStep {
    /// The integrator's own rule: least-damped-if-slow for RK4, least-damped-root for
    /// Newmark.
    #[default]
    Integrator,
    /// 40 RK4 steps a period of the closed loop's least-damped root, unless RK4 at the coarser
    /// step already decays that root at a rate within 10 % of its own: RK4's rule since
    /// 2026-12-24. Newmark under it resolves the root always, as under least-damped-root.
    LeastDampedIfSlow,
    /// The fastest root's bound alone.
    FastestRoot,
    /// Always 40 (RK4) or 80 (Newmark) steps a period of the least-damped root: Newmark's
    /// rule, and RK4's before 2026-12-24, with which the guide's older tables were made.
    LeastDampedRoot,
}

impl ClosedLoopStep {
    /// The rule `integrator` follows under this setting: never `Integrator`.
    pub fn resolved(self, integrator: IntegratorKind) -> ClosedLoopStep {
        match (self, integrator) {
            (ClosedLoopStep::Integrator, IntegratorKind::Rk4) => ClosedLoopStep::LeastDampedIfSlow,
            (ClosedLoopStep::Integrator, _) => ClosedLoopStep::LeastDampedRoot,
            (rule, _) => rule,
        }
    }
}

/// Default relative tolerance of the adaptive integrator.
pub const DEFAULT_RTOL: f64 = 1e-5;

fn default_rtol() -> f64 {
    DEFAULT_RTOL
}

/// The adaptive integrator's relative tolerance must lie in [1e-13, 0.1].
pub fn check_rtol(rtol: f64) -> Result<()> {
    if rtol.is_finite() && (1e-13..=1e-1).contains(&rtol) {
        Ok(())
    } else {
        Err(PanelError::field(
            "simulation.rtol",
            rtol,
            "a number in [1e-13, 0.1]",
        ))
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulationSettings {
    pub integrator: IntegratorKind,
    /// Time step in tau; 0 derives it from the highest modal frequency. For the adaptive
    /// integrator this is the output interval, not the step it takes.
    pub dt_tau: f64,
    /// Relative tolerance of the adaptive integrator (per step, on the modal state); its
    /// absolute tolerance is `rtol * ADAPTIVE_ATOL_PER_RTOL`.
    #[serde(default = "default_rtol")]
    pub rtol: f64,
    /// The closed loop's part in the default step: "integrator" (its own rule),
    /// "least-damped-if-slow", "fastest-root" or "least-damped-root".
    #[serde(default)]
    pub closed_loop_step: ClosedLoopStep,
    /// Initial deflection at the observation point, w/h, put into the first mode.
    pub initial_w_over_h: f64,
    /// A run whose |w|/h at the observation point exceeds this is stopped as diverged.
    pub divergence_w_over_h: f64,
    /// Seed of the sensor noise: the same seed gives bit-identical runs.
    #[serde(default)]
    pub seed: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerKind {
    None,
    Lqr,
    Fl,
}

impl ControllerKind {
    /// The name a case file, a flag and a share link use: none, lqr, fl.
    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::None => "none",
            ControllerKind::Lqr => "lqr",
            ControllerKind::Fl => "fl",
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Control {
    pub controller: ControllerKind,
    /// LQR weight on V^2 (V in volts, tau units).
    pub r: f64,
    /// Damping ratio of the feedback-linearisation target dynamics.
    pub zeta: f64,
    /// Target frequencies w_ni in units of omega0, one per mode; empty uses the open-loop
    /// modal frequencies Omega_i / omega0.
    pub omega_n: Vec<f64>,
    /// Open-loop time (tau) before the controller is switched on.
    pub switch_on_tau: f64,
    /// 0: continuous control (the voltage is evaluated wherever the integrator evaluates the
    /// equations of motion). Above 0: a digital controller sampling at this rate (Hz of
    /// physical time) with a zero-order hold between samples.
    #[serde(default)]
    pub sample_rate_hz: f64,
    /// How far the model the controller is designed on is from the true one (1: exact).
    #[serde(default)]
    pub design_error: DesignError,
    /// Where the controller's state comes from: the exact modal state, or an observer
    /// reading `[[sensors]]` at `sample_rate_hz`.
    #[serde(default)]
    pub observer: ObserverKind,
    /// Intensity of the white modal acceleration noise the observers assume (tau units):
    /// larger trusts the sensors more (faster, noisier estimates).
    #[serde(default = "default_process_noise")]
    pub process_noise: f64,
    /// The basis the controller and its observer are designed on (default: the plant's own,
    /// the case's `modes`).
    #[serde(default)]
    pub design_basis: DesignBasis,
}

/// The controller's design basis against the plant's `modes` basis. The LQR gain, the FL law
/// and the observer are designed on the reduced model in this basis; the simulated plant runs
/// in the case's `modes` basis, and the controller sees the plant state projected on the
/// design basis (or its observer's estimate).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DesignBasis {
    /// Which modes: "plant" (the plant's own `modes.selection`) or a selection.
    pub selection: DesignSelection,
    /// How many: 0 (the plant's own `modes.count`) or 1 to `modes.count`.
    pub count: usize,
}

impl Default for DesignBasis {
    fn default() -> Self {
        DesignBasis {
            selection: DesignSelection::Plant,
            count: 0,
        }
    }
}

/// A design basis's selection: the plant's own or one of `modes.selection`'s.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DesignSelection {
    Plant,
    Streamwise,
    Lowest,
    Coalescence,
    FlutterRange,
}

impl DesignSelection {
    /// The name a case file and a flag use: plant, streamwise, lowest, coalescence,
    /// flutter-range.
    pub fn name(self) -> &'static str {
        match self {
            DesignSelection::Plant => "plant",
            DesignSelection::Streamwise => "streamwise",
            DesignSelection::Lowest => "lowest",
            DesignSelection::Coalescence => "coalescence",
            DesignSelection::FlutterRange => "flutter-range",
        }
    }
}

impl DesignBasis {
    /// The design basis in full: (selection, count) with the plant's filled in.
    pub fn resolved(&self, plant: &Modes) -> (ModeSelection, usize) {
        let selection = match self.selection {
            DesignSelection::Plant => plant.selection,
            DesignSelection::Streamwise => ModeSelection::Streamwise,
            DesignSelection::Lowest => ModeSelection::Lowest,
            DesignSelection::Coalescence => ModeSelection::Coalescence,
            DesignSelection::FlutterRange => ModeSelection::FlutterRange,
        };
        let count = if self.count == 0 {
            plant.count
        } else {
            self.count
        };
        (selection, count)
    }

    /// The controller is designed on a basis other than the plant's.
    pub fn differs_from(&self, plant: &Modes) -> bool {
        self.resolved(plant) != (plant.selection, plant.count)
    }

    /// Parses `SELECTION:COUNT`, `SELECTION` or `COUNT` (the flag's form), or `plant`.
    pub fn parse_spec(spec: &str) -> Result<DesignBasis> {
        let allowed = "plant, SELECTION:COUNT, SELECTION or COUNT (SELECTION: streamwise, lowest, coalescence or flutter-range; COUNT: an integer >= 1)";
        let bad = || PanelError::field("--design-basis", format!("\"{spec}\""), allowed);
        let selection = |name: &str| match name {
            "plant" => Some(DesignSelection::Plant),
            "streamwise" => Some(DesignSelection::Streamwise),
            "lowest" => Some(DesignSelection::Lowest),
            "coalescence" => Some(DesignSelection::Coalescence),
            "flutter-range" => Some(DesignSelection::FlutterRange),
            _ => None,
        };
        let count = |text: &str| text.parse::<usize>().ok().filter(|c| *c >= 1);
        let spec_trimmed = spec.trim();
        match spec_trimmed.split_once(':') {
            Some((s, c)) => Ok(DesignBasis {
                selection: selection(s.trim())
                    .filter(|s| *s != DesignSelection::Plant)
                    .ok_or_else(bad)?,
                count: count(c.trim()).ok_or_else(bad)?,
            }),
            None => {
                if let Some(s) = selection(spec_trimmed) {
                    Ok(DesignBasis {
                        selection: s,
                        count: 0,
                    })
                } else {
                    Ok(DesignBasis {
                        selection: DesignSelection::Plant,
                        count: count(spec_trimmed).ok_or_else(bad)?,
                    })
                }
            }
        }
    }
}

/// The designer's model against the true one, as factors (1.1: 10 % above the truth). The
/// controller (its design and, for feedback linearisation, its law) uses the perturbed model;
/// the plant is simulated with the true one.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DesignError {
    /// Designed at lambda times this.
    pub lambda: f64,
    /// Designed at T0 times this (no effect at T0 = 0).
    pub t0: f64,
    /// The bending stiffness (the structural modal stiffness, Omega_i^2) times this.
    pub stiffness: f64,
    /// The actuator's modal load per volt times this.
    pub actuator_gain: f64,
}

impl Default for DesignError {
    fn default() -> Self {
        DesignError {
            lambda: 1.0,
            t0: 1.0,
            stiffness: 1.0,
            actuator_gain: 1.0,
        }
    }
}

impl DesignError {
    /// All factors 1: the controller is designed on the true model.
    pub fn is_exact(&self) -> bool {
        *self == DesignError::default()
    }
}

/// The whole model: everything an analysis or a simulation needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Case {
    pub name: String,
    pub plate: Plate,
    /// Plies from the bottom face (z = -h/2) to the top face.
    pub plies: Vec<Ply>,
    pub materials: BTreeMap<String, Material>,
    pub pzt: Pzt,
    pub boundary: Boundary,
    pub aero: Aero,
    pub thermal: Thermal,
    pub mesh: Mesh,
    pub modes: Modes,
    pub actuator: Actuator,
    pub observation: Observation,
    pub simulation: SimulationSettings,
    pub control: Control,
    /// Sensors the observer reads (none: the controllers read the exact modal state).
    #[serde(default)]
    pub sensors: Vec<Sensor>,
}

/// What decides the built model (the finite elements and the modal basis and reduction): the
/// case without its operating point (lambda, and T0 where the basis does not depend on it),
/// controller, actuator limit, simulation settings and name. Two cases with equal model
/// specifications build the same `BuiltCase`, so "same model" is `==`.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelSpec {
    pub plate: Plate,
    pub plies: Vec<Ply>,
    pub materials: BTreeMap<String, Material>,
    pub pzt: Pzt,
    pub boundary: Boundary,
    /// The aerodynamic damping coefficient c_a (the damping matrix is sqrt(lambda c_a) G).
    pub ca: f64,
    pub temperature_shape: TemperatureShape,
    /// T0 (C) where the basis depends on it: the coalescence selection picks its modes at
    /// lambda_cr of the case's T0. None for the other selections.
    pub basis_t0: Option<f64>,
    pub mesh: Mesh,
    pub modes: Modes,
    pub observation: Observation,
    /// The sensors' rows of the modal model (reading per modal coordinate, noise).
    pub sensors: Vec<Sensor>,
    /// The controller's design basis, (selection, count) resolved against `modes`.
    pub design_basis: (ModeSelection, usize),
}

impl ModelSpec {
    /// The first case section in which `other` describes another model than this one, leaving
    /// `basis_t0` aside: the T0 a coalescence basis was chosen at is the model's, while a run
    /// on it may sit at another T0 (the lambda_max map's rows do). None: the same model.
    pub fn differing_section(&self, other: &ModelSpec) -> Option<&'static str> {
        // Destructured, so that a field added to the model specification is compared here too.
        let ModelSpec {
            plate,
            plies,
            materials,
            pzt,
            boundary,
            ca,
            temperature_shape,
            basis_t0: _,
            mesh,
            modes,
            observation,
            sensors,
            design_basis,
        } = self;
        let sections = [
            ("plate", *plate == other.plate),
            ("plies", *plies == other.plies),
            ("materials", *materials == other.materials),
            ("pzt", *pzt == other.pzt),
            ("boundary", *boundary == other.boundary),
            ("aero.ca", *ca == other.ca),
            (
                "thermal.distribution",
                *temperature_shape == other.temperature_shape,
            ),
            ("mesh", *mesh == other.mesh),
            ("modes", *modes == other.modes),
            ("observation", *observation == other.observation),
            ("sensors", *sensors == other.sensors),
            ("control.design_basis", *design_basis == other.design_basis),
        ];
        sections
            .into_iter()
            .find(|(_, same)| !same)
            .map(|(section, _)| section)
    }
}

/// Where a built model is run: the operating point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OperatingPoint {
    /// Nondimensional dynamic pressure lambda = rho_a V^2 a^3 / (beta D110).
    pub lambda: f64,
    /// Amplitude of the temperature rise T0, C (the shape is the model's).
    pub t0: f64,
}

/// How the loop is closed on a built model: the case's `control` section without its design
/// basis (which decides the built model: [`ModelSpec::design_basis`]), and the actuator's
/// voltage limit.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlSpec {
    pub controller: ControllerKind,
    /// LQR weight on V^2 (V in volts, tau units).
    pub r: f64,
    /// Damping ratio of the feedback-linearisation target dynamics.
    pub zeta: f64,
    /// FL target frequencies in units of omega0, one per design mode; empty: the open-loop ones.
    pub omega_n: Vec<f64>,
    /// Open-loop time (tau) before the controller is switched on.
    pub switch_on_tau: f64,
    /// 0: continuous control; above 0: sampled at this rate (Hz) with a zero-order hold.
    pub sample_rate_hz: f64,
    pub design_error: DesignError,
    pub observer: ObserverKind,
    /// Modal acceleration noise intensity the observers assume (tau units).
    pub process_noise: f64,
    /// The voltage limit V_max (V) the controllers saturate at.
    pub v_max: f64,
}

impl ControlSpec {
    /// The same control with another controller.
    pub fn with_controller(&self, controller: ControllerKind) -> ControlSpec {
        ControlSpec {
            controller,
            ..self.clone()
        }
    }
}

/// Everything a run on a built model needs besides the model: the operating point, the
/// control and the simulation settings. It holds nothing of the model, so any run
/// specification may run on any built model; together with a [`ModelSpec`] it is the case.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSpec {
    pub point: OperatingPoint,
    pub control: ControlSpec,
    pub simulation: SimulationSettings,
}

impl RunSpec {
    /// The same run at another lambda.
    pub fn at_lambda(&self, lambda: f64) -> RunSpec {
        let mut run = self.clone();
        run.point.lambda = lambda;
        run
    }

    /// The same run with another controller.
    pub fn with_controller(&self, controller: ControllerKind) -> RunSpec {
        RunSpec {
            control: self.control.with_controller(controller),
            ..self.clone()
        }
    }

    /// The same run with another controller at another lambda.
    pub fn with_controller_at(&self, controller: ControllerKind, lambda: f64) -> RunSpec {
        RunSpec {
            point: OperatingPoint {
                lambda,
                t0: self.point.t0,
            },
            control: self.control.with_controller(controller),
            simulation: self.simulation.clone(),
        }
    }
}

pub const PRESET_NAMES: [&str; 4] = ["paper", "paper-note-basis", "paper-6ch", "isotropic-square"];

/// Modes of the default panel's basis (coalescence selection); see [`Case::paper`].
pub const DEFAULT_BASIS_MODES: usize = 12;

/// The graphite/epoxy ply of physics.md section 1 (the Mei-group set).
pub fn graphite_epoxy() -> Material {
    Material::Orthotropic {
        e1: 155.0e9,
        e2: 8.07e9,
        g12: 4.55e9,
        nu12: 0.22,
        rho: 1550.0,
        alpha1: -0.07e-6,
        alpha2: 30.1e-6,
    }
}

/// The G-1195N piezoceramic of physics.md section 1.
pub fn g1195n() -> Material {
    Material::Piezo {
        e: 63.0e9,
        nu: 0.3,
        rho: 7600.0,
        alpha: 0.9e-6,
        d31: 254.0e-12,
        d32: 254.0e-12,
        eps33: 15.0e-9,
    }
}

fn material_library() -> BTreeMap<String, Material> {
    let mut lib = BTreeMap::new();
    lib.insert("graphite-epoxy".to_string(), graphite_epoxy());
    lib.insert("g1195n".to_string(), g1195n());
    lib.insert(
        "aluminium".to_string(),
        Material::Isotropic {
            e: 71.0e9,
            nu: 0.3,
            rho: 2700.0,
            alpha: 22.5e-6,
        },
    );
    lib
}

/// The leading-edge patch of the `paper` preset, in elements of the 12 x 6 mesh: the first
/// `PAPER_PATCH_ELEMENTS_X` element columns and element rows `PAPER_PATCH_ELEMENTS_Y` (the
/// middle two thirds of the span). See README ("The PZT patch") for how it was chosen.
pub const PAPER_PATCH_ELEMENTS_X: usize = 3;
pub const PAPER_PATCH_ELEMENTS_Y: (usize, usize) = (1, 5);
/// The `paper-6ch` strips: one element column each, every other column of the 12 x 6 mesh
/// from the leading edge (columns 0, 2, ..., 10), over element rows `PAPER_6CH_ROWS`.
pub const PAPER_6CH_COLUMN_PITCH: usize = 2;
pub const PAPER_6CH_ROWS: (usize, usize) = (2, 4);

impl Case {
    /// The part of the case that decides the built model.
    pub fn model_spec(&self) -> ModelSpec {
        ModelSpec {
            plate: self.plate.clone(),
            plies: self.plies.clone(),
            materials: self.materials.clone(),
            pzt: self.pzt.clone(),
            boundary: self.boundary.clone(),
            ca: self.aero.ca,
            temperature_shape: self.thermal.distribution,
            basis_t0: (self.modes.selection.depends_on_t0()
                || self.design_basis_resolved().0.depends_on_t0())
            .then_some(self.thermal.t0),
            mesh: self.mesh.clone(),
            modes: self.modes.clone(),
            observation: self.observation.clone(),
            sensors: self.sensors.clone(),
            design_basis: self.design_basis_resolved(),
        }
    }

    /// The operating point of the case (lambda, T0).
    pub fn operating_point(&self) -> OperatingPoint {
        OperatingPoint {
            lambda: self.aero.lambda,
            t0: self.thermal.t0,
        }
    }

    /// The control of the case: its `control` section but the design basis, and V_max.
    pub fn control_spec(&self) -> ControlSpec {
        // Destructured, so that a field added to the control section is placed here too.
        let Control {
            controller,
            r,
            zeta,
            omega_n,
            switch_on_tau,
            sample_rate_hz,
            design_error,
            observer,
            process_noise,
            design_basis: _,
        } = &self.control;
        ControlSpec {
            controller: *controller,
            r: *r,
            zeta: *zeta,
            omega_n: omega_n.clone(),
            switch_on_tau: *switch_on_tau,
            sample_rate_hz: *sample_rate_hz,
            design_error: *design_error,
            observer: *observer,
            process_noise: *process_noise,
            v_max: self.v_max(),
        }
    }

    /// What a run of the case needs besides its model.
    pub fn run_spec(&self) -> RunSpec {
        RunSpec {
            point: self.operating_point(),
            control: self.control_spec(),
            simulation: self.simulation.clone(),
        }
    }

    /// Applies a run specification to the case: its operating point, control and simulation
    /// settings (the model sections and the design basis stay).
    pub fn set_run_spec(&mut self, run: &RunSpec) {
        let RunSpec {
            point,
            control,
            simulation,
        } = run;
        self.aero.lambda = point.lambda;
        self.thermal.t0 = point.t0;
        self.control = Control {
            controller: control.controller,
            r: control.r,
            zeta: control.zeta,
            omega_n: control.omega_n.clone(),
            switch_on_tau: control.switch_on_tau,
            sample_rate_hz: control.sample_rate_hz,
            design_error: control.design_error,
            observer: control.observer,
            process_noise: control.process_noise,
            design_basis: self.control.design_basis,
        };
        // Only when it differs: E_max = V_max / h_p and back need not round-trip exactly.
        if control.v_max != self.v_max() {
            self.set_v_max(control.v_max);
        }
        self.simulation = simulation.clone();
    }

    /// The controller's design basis, (selection, count), with the plant's filled in.
    pub fn design_basis_resolved(&self) -> (ModeSelection, usize) {
        self.control.design_basis.resolved(&self.modes)
    }

    /// The default panel: the note's plate (physics.md section 1) with the calibrated
    /// leading-edge patch, reduced to the `DEFAULT_BASIS_MODES` modes taking most part in the
    /// flutter coalescence: lambda_cr 299.8, within 2 % of the converged 303.5, and the
    /// smallest such basis whose open-loop limit cycle at the app's default lambda = 900 is the
    /// converged one's (amplitude within 3 %, frequency within 14 %; 8 modes flutter there in
    /// their highest mode instead). It runs live at hundreds of tau a second with a controller
    /// on (the guide's "The default basis").
    pub fn paper() -> Case {
        let mut case = Case::paper_note_basis();
        case.name = "paper".to_string();
        case.modes.count = DEFAULT_BASIS_MODES;
        case.modes.selection = ModeSelection::Coalescence;
        case
    }

    /// The note's panel in the note's own basis, its 6 lowest streamwise modes (the preset
    /// `paper-note-basis`): the basis the note's numbers are reproduced in. It puts lambda_cr
    /// at 233.9, 23 % below the converged boundary.
    pub fn paper_note_basis() -> Case {
        let a = 0.3;
        let b = 0.3;
        let angles = [45.0, -45.0, 90.0, 0.0, 0.0, 90.0, -45.0, 45.0];
        let plies = angles
            .iter()
            .map(|&angle_deg| Ply {
                material: "graphite-epoxy".to_string(),
                angle_deg,
                thickness: 0.125e-3,
            })
            .collect();
        let dx = a / 12.0;
        let dy = b / 6.0;
        Case {
            name: "paper-note-basis".to_string(),
            plate: Plate { a, b, h: 1.0e-3 },
            plies,
            materials: material_library(),
            pzt: Pzt {
                enabled: true,
                material: "g1195n".to_string(),
                thickness: 0.5e-3,
                faces: PztFaces::Both,
                patches: vec![Patch {
                    x0: 0.0,
                    x1: round_to_micrometre(PAPER_PATCH_ELEMENTS_X as f64 * dx),
                    y0: round_to_micrometre(PAPER_PATCH_ELEMENTS_Y.0 as f64 * dy),
                    y1: round_to_micrometre(PAPER_PATCH_ELEMENTS_Y.1 as f64 * dy),
                    channel: 0,
                }],
            },
            boundary: Boundary {
                condition: EdgeSupport::SimplySupported,
            },
            aero: Aero {
                lambda: 900.0,
                ca: 0.01,
            },
            thermal: Thermal {
                t0: 0.0,
                distribution: TemperatureShape::Sine,
            },
            mesh: Mesh { nx: 12, ny: 6 },
            modes: Modes {
                count: 6,
                selection: ModeSelection::Streamwise,
                cluster_tolerance: DEFAULT_CLUSTER_TOLERANCE,
            },
            actuator: Actuator { e_max: 0.5e6 },
            observation: Observation {
                x_over_a: 0.75,
                y_over_b: 0.5,
            },
            simulation: SimulationSettings {
                integrator: IntegratorKind::Rk4,
                dt_tau: 0.0,
                rtol: DEFAULT_RTOL,
                closed_loop_step: ClosedLoopStep::Integrator,
                initial_w_over_h: 0.01,
                divergence_w_over_h: 20.0,
                seed: 0,
            },
            control: Control {
                controller: ControllerKind::None,
                r: 3.0e-2,
                zeta: 0.707,
                omega_n: Vec::new(),
                switch_on_tau: 0.0,
                sample_rate_hz: 0.0,
                design_error: DesignError::default(),
                observer: ObserverKind::None,
                process_noise: DEFAULT_PROCESS_NOISE,
                design_basis: DesignBasis::default(),
            },
            sensors: Vec::new(),
        }
    }

    /// The benchmark plate of physics.md section 6: isotropic, nu = 0.3, square, no PZT, c_a = 0.
    pub fn isotropic_square() -> Case {
        let mut case = Case::paper_note_basis();
        case.name = "isotropic-square".to_string();
        case.plies = vec![Ply {
            material: "aluminium".to_string(),
            angle_deg: 0.0,
            thickness: 1.0e-3,
        }];
        case.pzt.enabled = false;
        case.pzt.patches.clear();
        case.aero = Aero {
            lambda: 800.0,
            ca: 0.0,
        };
        case
    }

    /// The note's laminate with six independently driven PZT patches: six spanwise strips one
    /// element column wide (of the 12 x 6 mesh), on every other column from the leading edge,
    /// over the middle element rows `PAPER_6CH_ROWS`; channel k drives strip k. Together they
    /// cover 12 elements, as the `paper` patch does; spread over the chord they give every
    /// streamwise mode (m = 1..6) its own lever, so the 6 x 6 modal input is well conditioned
    /// (condition number 16.6; README, "Actuator channels").
    pub fn paper_six_channels() -> Case {
        let mut case = Case::paper_note_basis();
        case.name = "paper-6ch".to_string();
        let dx = case.plate.a / 12.0;
        let dy = case.plate.b / 6.0;
        case.pzt.patches = (0..6)
            .map(|k| Patch {
                x0: round_to_micrometre((k * PAPER_6CH_COLUMN_PITCH) as f64 * dx),
                x1: round_to_micrometre((k * PAPER_6CH_COLUMN_PITCH + 1) as f64 * dx),
                y0: round_to_micrometre(PAPER_6CH_ROWS.0 as f64 * dy),
                y1: round_to_micrometre(PAPER_6CH_ROWS.1 as f64 * dy),
                channel: k,
            })
            .collect();
        case
    }

    /// Number of actuator channels: one more than the highest channel index (0 without PZT).
    pub fn channel_count(&self) -> usize {
        if !self.pzt.enabled {
            return 0;
        }
        self.pzt
            .patches
            .iter()
            .map(|p| p.channel + 1)
            .max()
            .unwrap_or(0)
    }

    pub fn preset(name: &str) -> Result<Case> {
        match name {
            "paper" => Ok(Case::paper()),
            "paper-note-basis" => Ok(Case::paper_note_basis()),
            "paper-6ch" => Ok(Case::paper_six_channels()),
            "isotropic-square" => Ok(Case::isotropic_square()),
            other => Err(PanelError::field(
                "preset",
                format!("\"{other}\""),
                format!("one of {}", PRESET_NAMES.join(", ")),
            )),
        }
    }

    /// Parses a whole case document and validates it.
    pub fn from_toml(text: &str) -> Result<Case> {
        let case: Case = toml::from_str(text).map_err(|e| PanelError::CaseSyntax(e.to_string()))?;
        case.validate()?;
        Ok(case)
    }

    pub fn to_toml(&self) -> Result<String> {
        toml::to_string_pretty(self).map_err(|e| PanelError::CaseSyntax(e.to_string()))
    }

    /// Applies `key=value` overrides (dotted keys of the TOML document). The value is read as
    /// TOML (a number, bool, string or array); a bare word is taken as a string.
    pub fn with_overrides(&self, overrides: &[String]) -> Result<Case> {
        let case = self.with_overrides_unchecked(overrides)?;
        if !overrides.is_empty() {
            case.validate()?;
        }
        Ok(case)
    }

    /// `with_overrides` without the final check, for front ends that change more fields
    /// (command-line flags) before validating once.
    pub fn with_overrides_unchecked(&self, overrides: &[String]) -> Result<Case> {
        if overrides.is_empty() {
            return Ok(self.clone());
        }
        let mut doc =
            toml::Value::try_from(self).map_err(|e| PanelError::CaseSyntax(e.to_string()))?;
        for item in overrides {
            let Some((key, raw)) = item.split_once('=') else {
                return Err(PanelError::field(
                    "--set",
                    format!("\"{item}\""),
                    "key=value, for example aero.lambda=900",
                ));
            };
            let key = key.trim();
            let value = parse_override_value(raw.trim());
            set_dotted(&mut doc, key, value)?;
        }
        let text = toml::to_string(&doc).map_err(|e| PanelError::CaseSyntax(e.to_string()))?;
        toml::from_str(&text).map_err(|e| PanelError::CaseSyntax(e.to_string()))
    }

    /// Total PZT layer thickness check aside, V_max = E_max h_p.
    pub fn v_max(&self) -> f64 {
        self.actuator.e_max * self.pzt.thickness
    }

    /// The voltage limit the case holds after `set_v_max(v_max)`: it stores the field limit
    /// E_max = V_max / h_p, and V_max / h_p * h_p need not be V_max to the last bit. A study
    /// that varies V_max on a run uses it, so that its runs are the ones of the cases it
    /// stands for.
    pub fn stored_v_max(&self, v_max: f64) -> f64 {
        v_max / self.pzt.thickness * self.pzt.thickness
    }

    /// Sets the voltage limit (the actuator's field limit times the PZT thickness).
    pub fn set_v_max(&mut self, v_max: f64) {
        self.actuator.e_max = v_max / self.pzt.thickness;
    }

    /// Checks every field that deserialisation cannot: ranges, references, NaN.
    pub fn validate(&self) -> Result<()> {
        // In the order a reader meets the sections of a case file; the first error is reported.
        self.validate_geometry()?;
        self.validate_plies()?;
        self.validate_operating_point_and_simulation()?;
        self.validate_control()?;
        self.validate_sensors()?;
        self.validate_modal_frequencies()?;
        self.validate_pzt()
    }

    /// The plate, the mesh and the modal basis.
    fn validate_geometry(&self) -> Result<()> {
        positive("plate.a", self.plate.a)?;
        positive("plate.b", self.plate.b)?;
        positive("plate.h", self.plate.h)?;
        if self.mesh.nx == 0 || self.mesh.nx > 200 {
            return Err(PanelError::field(
                "mesh.nx",
                self.mesh.nx,
                "an integer from 1 to 200",
            ));
        }
        if self.mesh.ny == 0 || self.mesh.ny > 200 {
            return Err(PanelError::field(
                "mesh.ny",
                self.mesh.ny,
                "an integer from 1 to 200",
            ));
        }
        if self.modes.count == 0 || self.modes.count > 40 {
            return Err(PanelError::field(
                "modes.count",
                self.modes.count,
                "an integer from 1 to 40",
            ));
        }
        if !(self.modes.cluster_tolerance.is_finite()
            && self.modes.cluster_tolerance > 0.0
            && self.modes.cluster_tolerance < 0.5)
        {
            return Err(PanelError::field(
                "modes.cluster_tolerance",
                self.modes.cluster_tolerance,
                "a fraction between 0 and 0.5 (0.02: frequencies within 2 % are one cluster)",
            ));
        }
        Ok(())
    }

    /// The lay-up and the materials it names.
    fn validate_plies(&self) -> Result<()> {
        if self.plies.is_empty() {
            return Err(PanelError::field("plies", "[]", "at least one ply"));
        }
        for (i, ply) in self.plies.iter().enumerate() {
            let key = format!("plies[{i}]");
            positive(&format!("{key}.thickness"), ply.thickness)?;
            finite(&format!("{key}.angle_deg"), ply.angle_deg)?;
            match self.materials.get(&ply.material) {
                Some(Material::Orthotropic { .. }) | Some(Material::Isotropic { .. }) => {}
                Some(Material::Piezo { .. }) => {
                    return Err(PanelError::field(
                        &format!("{key}.material"),
                        format!("\"{}\"", ply.material),
                        "a structural (orthotropic or isotropic) material; PZT goes in [pzt]",
                    ))
                }
                None => {
                    return Err(self.unknown_material(&format!("{key}.material"), &ply.material))
                }
            }
        }
        for (name, material) in &self.materials {
            validate_material(name, material)?;
        }
        Ok(())
    }

    /// lambda, c_a, T0, the actuator limit, the observation point and the integrator's settings.
    fn validate_operating_point_and_simulation(&self) -> Result<()> {
        finite("aero.lambda", self.aero.lambda)?;
        if self.aero.lambda < 0.0 {
            return Err(PanelError::field(
                "aero.lambda",
                self.aero.lambda,
                "a number >= 0",
            ));
        }
        non_negative("aero.ca", self.aero.ca)?;
        finite("thermal.t0", self.thermal.t0)?;
        positive("actuator.e_max", self.actuator.e_max)?;
        unit_interval("observation.x_over_a", self.observation.x_over_a)?;
        unit_interval("observation.y_over_b", self.observation.y_over_b)?;
        non_negative("simulation.dt_tau", self.simulation.dt_tau)?;
        check_rtol(self.simulation.rtol)?;
        finite(
            "simulation.initial_w_over_h",
            self.simulation.initial_w_over_h,
        )?;
        positive(
            "simulation.divergence_w_over_h",
            self.simulation.divergence_w_over_h,
        )?;
        Ok(())
    }

    /// The controller's weights, timing and design errors.
    fn validate_control(&self) -> Result<()> {
        positive("control.r", self.control.r)?;
        positive("control.zeta", self.control.zeta)?;
        non_negative("control.switch_on_tau", self.control.switch_on_tau)?;
        non_negative("control.sample_rate_hz", self.control.sample_rate_hz)?;
        let design_count = self.control.design_basis.count;
        if design_count > self.modes.count {
            return Err(PanelError::field(
                "control.design_basis.count",
                design_count,
                format!(
                    "0 (the plant's own) or 1 to modes.count = {}: the controller's design basis cannot be larger than the plant's",
                    self.modes.count
                ),
            ));
        }
        let e = self.control.design_error;
        for (key, value) in [
            ("control.design_error.lambda", e.lambda),
            ("control.design_error.t0", e.t0),
            ("control.design_error.stiffness", e.stiffness),
            ("control.design_error.actuator_gain", e.actuator_gain),
        ] {
            if !(value.is_finite() && (0.1..=10.0).contains(&value)) {
                return Err(PanelError::field(
                    key,
                    value,
                    "a factor in [0.1, 10] (1: the true model)",
                ));
            }
        }
        Ok(())
    }

    /// FL's target frequencies: none, or one per mode.
    fn validate_modal_frequencies(&self) -> Result<()> {
        for (i, w) in self.control.omega_n.iter().enumerate() {
            positive(&format!("control.omega_n[{i}]"), *w)?;
        }
        let design_count = self.design_basis_resolved().1;
        if !self.control.omega_n.is_empty() && self.control.omega_n.len() != design_count {
            let what = if design_count == self.modes.count {
                format!("modes.count = {design_count}")
            } else {
                format!("the design basis's {design_count} modes (control.design_basis.count)")
            };
            return Err(PanelError::field(
                "control.omega_n",
                format!("{} values", self.control.omega_n.len()),
                format!("empty (use the modal frequencies) or exactly {what} values"),
            ));
        }
        Ok(())
    }

    /// The PZT layer, its patches and their channels.
    fn validate_pzt(&self) -> Result<()> {
        if self.pzt.enabled {
            positive("pzt.thickness", self.pzt.thickness)?;
            match self.materials.get(&self.pzt.material) {
                Some(Material::Piezo { .. }) => {}
                Some(_) => {
                    return Err(PanelError::field(
                        "pzt.material",
                        format!("\"{}\"", self.pzt.material),
                        "a material of kind \"piezo\"",
                    ))
                }
                None => return Err(self.unknown_material("pzt.material", &self.pzt.material)),
            }
            if self.pzt.patches.is_empty() {
                return Err(PanelError::field(
                    "pzt.patches",
                    "[]",
                    "at least one patch while pzt.enabled = true",
                ));
            }
            for (i, p) in self.pzt.patches.iter().enumerate() {
                let key = format!("pzt.patches[{i}]");
                for (field, v) in [("x0", p.x0), ("x1", p.x1), ("y0", p.y0), ("y1", p.y1)] {
                    finite(&format!("{key}.{field}"), v)?;
                }
                let tol = 1e-12 * self.plate.a.max(self.plate.b);
                if p.x0 < -tol || p.x1 > self.plate.a + tol || p.x0 >= p.x1 {
                    return Err(PanelError::field(
                        &format!("{key}.x0..x1"),
                        format!("{}..{}", p.x0, p.x1),
                        format!("0 <= x0 < x1 <= plate.a = {}", self.plate.a),
                    ));
                }
                if p.y0 < -tol || p.y1 > self.plate.b + tol || p.y0 >= p.y1 {
                    return Err(PanelError::field(
                        &format!("{key}.y0..y1"),
                        format!("{}..{}", p.y0, p.y1),
                        format!("0 <= y0 < y1 <= plate.b = {}", self.plate.b),
                    ));
                }
            }
            // Both channel errors name the patch with the highest channel index.
            let channels = self.channel_count();
            let (i, top) = self
                .pzt
                .patches
                .iter()
                .enumerate()
                .max_by_key(|(_, p)| p.channel)
                .ok_or_else(|| PanelError::field("pzt.patches", "[]", "at least one patch"))?;
            let key = format!("pzt.patches[{i}].channel");
            if channels > MAX_CHANNELS {
                return Err(PanelError::field(
                    &key,
                    top.channel,
                    format!("a channel index from 0 to {}", MAX_CHANNELS - 1),
                ));
            }
            if let Some(missing) =
                (0..channels).find(|c| !self.pzt.patches.iter().any(|p| p.channel == *c))
            {
                return Err(PanelError::field(
                    &key,
                    top.channel,
                    format!(
                        "channels numbered 0..m-1 with at least one patch each; channel {missing} has no patch"
                    ),
                ));
            }
        }
        Ok(())
    }

    fn validate_sensors(&self) -> Result<()> {
        let (a, b) = (self.plate.a, self.plate.b);
        for (i, sensor) in self.sensors.iter().enumerate() {
            let key = format!("sensors[{i}]");
            non_negative(&format!("{key}.noise"), sensor.noise())?;
            match sensor {
                Sensor::Displacement {
                    x_over_a, y_over_b, ..
                } => {
                    unit_interval(&format!("{key}.x_over_a"), *x_over_a)?;
                    unit_interval(&format!("{key}.y_over_b"), *y_over_b)?;
                }
                Sensor::Strain { x0, x1, y0, y1, .. } => {
                    let inside = |lo: f64, hi: f64, side: f64| {
                        lo.is_finite() && hi.is_finite() && lo >= 0.0 && lo < hi && hi <= side
                    };
                    if !inside(*x0, *x1, a) {
                        return Err(PanelError::field(
                            &format!("{key}.x0..x1"),
                            format!("{x0}..{x1}"),
                            format!("0 <= x0 < x1 <= plate.a = {a} (metres, on the plate)"),
                        ));
                    }
                    if !inside(*y0, *y1, b) {
                        return Err(PanelError::field(
                            &format!("{key}.y0..y1"),
                            format!("{y0}..{y1}"),
                            format!("0 <= y0 < y1 <= plate.b = {b} (metres, on the plate)"),
                        ));
                    }
                }
            }
        }
        positive("control.process_noise", self.control.process_noise)?;
        if self.control.observer != ObserverKind::None {
            let name = self.control.observer.name();
            if self.sensors.is_empty() {
                return Err(PanelError::field(
                    "control.observer",
                    format!("\"{name}\""),
                    "\"none\" while the case has no [[sensors]]: an observer needs at least one (e.g. --sensor displacement:0.3,0.5)",
                ));
            }
            if self.control.sample_rate_hz <= 0.0 {
                return Err(PanelError::field(
                    "control.sample_rate_hz",
                    self.control.sample_rate_hz,
                    format!("a rate > 0 Hz while control.observer = \"{name}\": the sensors are read and the observer updated at this rate (10000 is a good start)"),
                ));
            }
        }
        Ok(())
    }

    fn unknown_material(&self, key: &str, name: &str) -> PanelError {
        let known: Vec<&str> = self.materials.keys().map(String::as_str).collect();
        PanelError::field(
            key,
            format!("\"{name}\""),
            format!("a material of [materials]: {}", known.join(", ")),
        )
    }
}

fn validate_material(name: &str, m: &Material) -> Result<()> {
    let key = |f: &str| format!("materials.{name}.{f}");
    match *m {
        Material::Orthotropic {
            e1,
            e2,
            g12,
            nu12,
            rho,
            alpha1,
            alpha2,
        } => {
            positive(&key("e1"), e1)?;
            positive(&key("e2"), e2)?;
            positive(&key("g12"), g12)?;
            positive(&key("rho"), rho)?;
            finite(&key("alpha1"), alpha1)?;
            finite(&key("alpha2"), alpha2)?;
            // Positive definiteness of the ply compliance: nu12^2 < E1/E2.
            if !(nu12.is_finite() && nu12 * nu12 < e1 / e2) {
                return Err(PanelError::field(
                    &key("nu12"),
                    nu12,
                    format!("|nu12| < sqrt(e1/e2) = {:.3}", (e1 / e2).sqrt()),
                ));
            }
        }
        Material::Isotropic { e, nu, rho, alpha }
        | Material::Piezo {
            e, nu, rho, alpha, ..
        } => {
            positive(&key("e"), e)?;
            positive(&key("rho"), rho)?;
            finite(&key("alpha"), alpha)?;
            if !(nu.is_finite() && nu > -1.0 && nu < 0.5) {
                return Err(PanelError::field(&key("nu"), nu, "-1 < nu < 0.5"));
            }
            if let Material::Piezo {
                d31, d32, eps33, ..
            } = *m
            {
                finite(&key("d31"), d31)?;
                finite(&key("d32"), d32)?;
                positive(&key("eps33"), eps33)?;
            }
        }
    }
    Ok(())
}

/// Most actuator channels a case may have.
pub const MAX_CHANNELS: usize = 16;

/// Keeps printed case files readable (0.05, not 0.049999999999999996); patches cover whole
/// elements by their centres, so a micrometre changes nothing.
pub fn round_to_micrometre(v: f64) -> f64 {
    (v * 1e6).round() / 1e6
}

fn positive(key: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(PanelError::field(key, v, "a finite number > 0"))
    }
}

fn non_negative(key: &str, v: f64) -> Result<()> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(PanelError::field(key, v, "a finite number >= 0"))
    }
}

fn finite(key: &str, v: f64) -> Result<()> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(PanelError::field(key, v, "a finite number"))
    }
}

fn unit_interval(key: &str, v: f64) -> Result<()> {
    if v.is_finite() && (0.0..=1.0).contains(&v) {
        Ok(())
    } else {
        Err(PanelError::field(key, v, "a number from 0 to 1"))
    }
}

fn parse_override_value(raw: &str) -> toml::Value {
    // `x = <raw>` parses any TOML value; anything else (a bare word) is a string.
    match toml::from_str::<toml::Table>(&format!("x = {raw}")) {
        Ok(mut t) => t
            .remove("x")
            .unwrap_or_else(|| toml::Value::String(raw.to_string())),
        Err(_) => toml::Value::String(raw.to_string()),
    }
}

/// Splits `patches[2]` into ("patches", Some(2)); a plain part has no index.
fn split_index(key: &str, part: &str) -> Result<(String, Option<usize>)> {
    let Some((name, rest)) = part.split_once('[') else {
        return Ok((part.to_string(), None));
    };
    let index = rest
        .strip_suffix(']')
        .and_then(|i| i.trim().parse::<usize>().ok())
        .ok_or_else(|| PanelError::UnknownKey {
            key: key.to_string(),
            known: format!(
                "`{part}`: an array element is written name[index], e.g. pzt.patches[0].channel"
            ),
        })?;
    Ok((name.to_string(), Some(index)))
}

fn set_dotted(doc: &mut toml::Value, key: &str, value: toml::Value) -> Result<()> {
    let parts: Vec<&str> = key.split('.').collect();
    let mut node = &mut *doc;
    for (depth, part) in parts.iter().enumerate() {
        let (name, index) = split_index(key, part)?;
        let known = known_keys(node);
        let toml::Value::Table(table) = node else {
            return Err(PanelError::UnknownKey {
                key: key.to_string(),
                known: format!("`{}` is a value, not a table", parts[..depth].join(".")),
            });
        };
        let Some(mut child) = table.get_mut(&name) else {
            return Err(PanelError::UnknownKey {
                key: key.to_string(),
                known: known.unwrap_or_default(),
            });
        };
        if let Some(i) = index {
            let toml::Value::Array(items) = child else {
                return Err(PanelError::UnknownKey {
                    key: key.to_string(),
                    known: format!("`{name}` is not an array"),
                });
            };
            let len = items.len();
            let Some(item) = items.get_mut(i) else {
                return Err(PanelError::field(
                    key,
                    format!("index {i}"),
                    format!(
                        "an index from 0 to {} ({name} has {len} entries)",
                        len.max(1) - 1
                    ),
                ));
            };
            child = item;
        }
        if depth + 1 == parts.len() {
            let value = coerce_like(child, value);
            if std::mem::discriminant(child) != std::mem::discriminant(&value) {
                return Err(PanelError::field(
                    key,
                    value.to_string(),
                    format!("a value of type {} (now {})", child.type_str(), child),
                ));
            }
            *child = value;
            return Ok(());
        }
        node = child;
    }
    Ok(())
}

/// Integers given for float fields (`aero.lambda=900`) are taken as floats.
fn coerce_like(existing: &toml::Value, value: toml::Value) -> toml::Value {
    match (existing, &value) {
        (toml::Value::Float(_), toml::Value::Integer(i)) => toml::Value::Float(*i as f64),
        (toml::Value::Float(_), toml::Value::String(s)) if s.eq_ignore_ascii_case("nan") => {
            toml::Value::Float(f64::NAN)
        }
        (toml::Value::Array(_), toml::Value::Array(items)) => toml::Value::Array(
            items
                .iter()
                .map(|v| match v {
                    toml::Value::Integer(i) => toml::Value::Float(*i as f64),
                    other => other.clone(),
                })
                .collect(),
        ),
        _ => value,
    }
}

fn known_keys(node: &toml::Value) -> Option<String> {
    match node {
        toml::Value::Table(t) => Some(t.keys().cloned().collect::<Vec<_>>().join(", ")),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with(case: &Case, overrides: &[&str]) -> Case {
        let o: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
        case.with_overrides(&o).unwrap()
    }

    #[test]
    fn the_model_spec_ignores_the_operating_point_and_controller_but_not_the_basis_t0() {
        let base = Case::paper_note_basis();
        let moved = with(
            &base,
            &[
                "aero.lambda=900",
                "thermal.t0=20",
                "control.controller=\"lqr\"",
                "simulation.integrator=\"rk4\"",
            ],
        );
        assert_eq!(base.model_spec(), moved.model_spec());
        assert_ne!(base.model_spec(), with(&base, &["mesh.nx=24"]).model_spec());
        assert_ne!(base.model_spec(), with(&base, &["aero.ca=0"]).model_spec());
        // The coalescence basis is chosen at lambda_cr of the case's T0.
        let coalescence = with(&base, &["modes.selection=\"coalescence\"", "modes.count=8"]);
        let heated = with(&coalescence, &["thermal.t0=20"]);
        assert_ne!(coalescence.model_spec(), heated.model_spec());
    }
}
