//! The app's tabs by name: the live view and the explorer's views (share links carry them),
//! and the live view's plots by name (lessons name the one to look at).

use serde::{Deserialize, Serialize};

use crate::jobs::Slot;

/// The app's tabs: the live view and the explorer's views.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tab {
    Live,
    Bifurcation,
    Loci,
    Vmax,
    Map,
    Modes,
    Placement,
}

impl Tab {
    pub const ALL: [Tab; 7] = [
        Tab::Live,
        Tab::Bifurcation,
        Tab::Loci,
        Tab::Vmax,
        Tab::Map,
        Tab::Modes,
        Tab::Placement,
    ];

    pub fn label(self) -> &'static str {
        match self {
            Tab::Live => "Live",
            Tab::Bifurcation => "Bifurcation",
            Tab::Loci => "Root loci",
            Tab::Vmax => "lambda_max vs V_max",
            Tab::Map => "lambda_max map",
            Tab::Modes => "Mode shapes",
            Tab::Placement => "Placement",
        }
    }

    pub fn slot(self) -> Option<Slot> {
        match self {
            Tab::Bifurcation => Some(Slot::Bifurcation),
            Tab::Loci => Some(Slot::Loci),
            Tab::Vmax => Some(Slot::Vmax),
            Tab::Map => Some(Slot::Map),
            Tab::Placement => Some(Slot::Placement),
            Tab::Live | Tab::Modes => None,
        }
    }

    /// The tab whose stem this is.
    pub fn from_stem(stem: &str) -> Option<Tab> {
        Tab::ALL.into_iter().find(|t| t.stem() == stem)
    }

    /// The file-name stem of the tab's exports (and its name in a share link).
    pub fn stem(self) -> &'static str {
        match self {
            Tab::Live => "live",
            Tab::Bifurcation => "bifurcation",
            Tab::Loci => "loci",
            Tab::Vmax => "vmax",
            Tab::Map => "map",
            Tab::Modes => "modes",
            Tab::Placement => "placement",
        }
    }
}

/// One of the live plots (by the names a lessons file uses: `plot = "voltage"`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LivePlot {
    Deflection,
    Voltage,
    Modes,
    Phase,
}

impl LivePlot {
    pub const ALL: [LivePlot; 4] = [
        LivePlot::Deflection,
        LivePlot::Voltage,
        LivePlot::Modes,
        LivePlot::Phase,
    ];

    pub fn label(self) -> &'static str {
        match self {
            LivePlot::Deflection => "w/h against tau",
            LivePlot::Voltage => "voltage against tau",
            LivePlot::Modes => "modal amplitudes",
            LivePlot::Phase => "phase portrait",
        }
    }
}
