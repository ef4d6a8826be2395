//! The live run's settings: what the app shows and the share links carry, saved between
//! sessions (eframe storage) as plain data.

use serde::{Deserialize, Serialize};

use panel_flutter_core::case::{Case, ControllerKind};
use panel_flutter_scene::{OrbitCamera, ViewSettings};

use crate::worker::ControllerSettings;

/// Settings that survive a restart (eframe storage).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default)]
pub struct AppSettings {
    pub case: Case,
    /// T0 as a fraction of T0_cr.
    pub t0_ratio: f64,
    pub controller: ControllerSettings,
    /// Simulated seconds per wall-clock second.
    pub playback: f64,
    pub view: ViewSettings,
    pub camera: OrbitCamera,
    /// Length of the plotted history, tau.
    pub window_tau: f64,
    pub case_path: String,
    /// The study file File > Open study reads (`panel-flutter study run` or `study merge`).
    pub study_path: String,
    /// The tab shown: "live" or an explorer view (`explorer::Tab::stem`).
    pub tab: String,
}

impl Default for AppSettings {
    fn default() -> Self {
        let case = Case::paper();
        AppSettings {
            controller: ControllerSettings {
                kind: ControllerKind::None,
                r: case.control.r,
                zeta: case.control.zeta,
                omega_n_scale: 1.0,
                v_max: case.v_max(),
            },
            case,
            t0_ratio: 0.0,
            playback: 0.005,
            view: ViewSettings::default(),
            camera: OrbitCamera::default(),
            window_tau: 2.0,
            case_path: "panel.toml".into(),
            study_path: "study.json".into(),
            tab: "live".into(),
        }
    }
}

/// The range of lambda the app's sliders and share links allow.
pub const LAMBDA_RANGE: std::ops::RangeInclusive<f64> = 0.0..=1500.0;
