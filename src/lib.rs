//! panel-flutter: nonlinear supersonic flutter of a piezolaminated composite panel and its
//! active suppression. This crate is the headless core: it knows nothing of any front end.
//!
//! Data flow: [`case::Case`] (TOML) -> [`model::PanelModel`] (finite elements) ->
//! [`modal::ModalModel`] (reduced, tau units) -> analyses ([`analysis`], [`flutter`]) and time
//! integration.

pub mod analysis;
pub mod app;
pub mod case;
pub mod control;
pub mod dopri;
pub mod error;
pub mod experiment;
pub mod explorer;
pub mod fem;
pub mod flutter;
pub mod integrators;
pub mod laminate;
pub mod modal;
pub mod model;
pub mod observer;
#[cfg(not(target_arch = "wasm32"))]
pub mod record;
pub mod render;
pub mod scan;
pub mod sensing;
pub mod simulation;

pub use error::{PanelError, Result};
