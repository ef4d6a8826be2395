//! The headless live run ([`run::LiveRun`]): the simulation worker that owns the live case
//! ([`worker`]) and schedules its lambda_max readout, the background jobs (the readout's
//! searches, the explorer's studies) with one progress/cancel mechanism ([`jobs`]), the app's
//! settings ([`AppSettings`]), its tabs by name ([`Tab`]), share links ([`share`]) and lessons
//! ([`lesson`]). No UI crate: the app draws what this crate computes.

pub mod jobs;
pub mod lesson;
pub mod run;
pub mod settings;
pub mod share;
pub mod tab;
pub mod worker;

pub use settings::{AppSettings, LAMBDA_RANGE};
pub use tab::{LivePlot, Tab};
