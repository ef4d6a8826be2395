//! Physics checks against independent results: closed forms, a separate Rayleigh-Ritz
//! computation written here, and the reference numbers of physics.md section 6. Each test
//! states its tolerance. One test binary, one module per topic; the reference problems are
//! in `reference`.

mod control;
mod linear_isotropic;
mod linear_laminate;
mod nonlinear;
mod observers;
mod reference;
mod unsymmetric;

use std::f64::consts::PI;

use nalgebra::DMatrix;
use panel_flutter_core::analysis::{analyze, BuiltCase};
use panel_flutter_core::case::{Case, IntegratorKind};
use panel_flutter_core::experiment::{
    crossing_frequency, run, run_summary, simulation_for, RunOptions,
};
use panel_flutter_core::flutter::flutter_boundary;
use panel_flutter_core::laminate::bare_laminate;
use panel_flutter_core::PanelError;

pub(crate) use reference::*;

fn case(base: Case, overrides: &[&str]) -> Case {
    let o: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    base.with_overrides(&o).expect("valid overrides")
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

fn iso(overrides: &[&str]) -> BuiltCase {
    BuiltCase::build(&case(Case::isotropic_square(), overrides)).expect("build")
}
