//! The app's tabs by name: the live view and the explorer's views (share links carry them),
//! and the live view's plots by name (lessons name the one to look at).

use serde::{Deserialize, Serialize};

use crate::jobs::Slot;
use panel_flutter_core::explorer::StudyKind;

/// The app's tabs: the live view, the explorer's studies (in [`StudyKind::ALL`]'s order) and
/// the mode shapes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tab {
    Live,
    Study(StudyKind),
    Modes,
}

impl Tab {
    pub const ALL: [Tab; StudyKind::ALL.len() + 2] = {
        let mut all = [Tab::Live; StudyKind::ALL.len() + 2];
        let mut i = 0;
        while i < StudyKind::ALL.len() {
            all[i + 1] = Tab::Study(StudyKind::ALL[i]);
            i += 1;
        }
        all[StudyKind::ALL.len() + 1] = Tab::Modes;
        all
    };

    pub fn label(self) -> &'static str {
        match self {
            Tab::Live => "Live",
            Tab::Study(kind) => kind.title(),
            Tab::Modes => "Mode shapes",
        }
    }

    /// The study the tab shows, if it shows one.
    pub fn study_kind(self) -> Option<StudyKind> {
        match self {
            Tab::Study(kind) => Some(kind),
            Tab::Live | Tab::Modes => None,
        }
    }

    pub fn slot(self) -> Option<Slot> {
        self.study_kind().map(Slot::Study)
    }

    /// The tab whose stem this is.
    pub fn from_stem(stem: &str) -> Option<Tab> {
        Tab::ALL.into_iter().find(|t| t.stem() == stem)
    }

    /// The file-name stem of the tab's exports (and its name in a share link).
    pub fn stem(self) -> &'static str {
        match self {
            Tab::Live => "live",
            Tab::Study(kind) => kind.name(),
            Tab::Modes => "modes",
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
