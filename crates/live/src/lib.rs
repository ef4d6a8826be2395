//! The headless live run: the simulation worker that owns the live case ([`worker`]), the
//! background jobs (the lambda_max readout, the explorer's studies) with one progress/cancel
//! mechanism ([`jobs`]), the app's settings ([`AppSettings`]), its tabs by name ([`Tab`]) and
//! share links ([`share`]) and lessons ([`lesson`]). No UI crate: the app draws what this crate computes.

pub mod jobs;
pub mod lesson;
pub mod settings;
pub mod share;
pub mod tab;
pub mod worker;

pub use settings::{AppSettings, LAMBDA_RANGE};
pub use tab::{LivePlot, Tab};
