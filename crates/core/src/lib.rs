//! panel-flutter-core: nonlinear supersonic flutter of a piezolaminated composite panel and its
//! active suppression. This crate is the headless core:
//! its manifest names no front-end crate (egui, wgpu, rerun), so it cannot know one.
//!
//! Data flow: [`case::Case`] (TOML) -> [`model::PanelModel`] (finite elements) ->
//! [`modal::ModalModel`] (reduced, tau units) -> analyses ([`analysis`], [`flutter`]) and time
//! integration.
//!
//! A case becomes a built model, the built model a simulation:
//!
//! ```
//! use panel_flutter_core::analysis::BuiltCase;
//! use panel_flutter_core::case::Case;
//! use panel_flutter_core::experiment::simulation_for;
//! use panel_flutter_core::flutter::flutter_boundary;
//!
//! let case = Case::paper_note_basis(); // the note's plate in its 6-mode streamwise basis
//! let built = BuiltCase::build(&case)?; // finite elements, then the modal reduction
//! let lambda_cr = flutter_boundary(&built.modal, case.thermal.t0)?
//!     .expect("the paper panel flutters")
//!     .lambda_cr;
//! assert!((lambda_cr - 235.0).abs() < 5.0, "lambda_cr = {lambda_cr}"); // README: 234-236
//!
//! // Above lambda_cr, a small disturbance grows into flutter (tau = omega0 t). The run is
//! // the case's operating point, control and simulation settings on the built model.
//! let run = case.run_spec().at_lambda(1.5 * lambda_cr);
//! let mut sim = simulation_for(&built, &run)?;
//! sim.perturb(1e-3); // w/h at the observation point
//! let mut late_peak: f64 = 0.0;
//! while sim.tau() < 100.0 {
//!     sim.step()?;
//!     if sim.tau() > 90.0 {
//!         late_peak = late_peak.max(sim.w_over_h().abs());
//!     }
//! }
//! assert!(late_peak > 0.1, "peak w/h {late_peak} after tau 90");
//! # Ok::<(), panel_flutter_core::PanelError>(())
//! ```

pub mod analysis;
pub mod atomic_file;
pub mod attractor;
pub mod basis;
pub mod case;
pub mod closed_loop_convergence;
pub mod control;
pub mod design_model;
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
pub mod pair_product;
pub mod run_control;
pub mod scan;
pub mod sensing;
pub mod simulation;
pub mod study;

pub use error::{PanelError, Result};

#[cfg(test)]
mod module_graph_tests {
    use std::collections::{BTreeMap, BTreeSet};

    /// The core's top-level modules and the ones each names (`crate::x`) outside its tests
    /// and comments, read from the sources.
    fn module_graph() -> BTreeMap<String, BTreeSet<String>> {
        let src = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
        let mut files = Vec::new();
        let mut pending = vec![src.clone()];
        while let Some(dir) = pending.pop() {
            for entry in std::fs::read_dir(&dir).unwrap() {
                let path = entry.unwrap().path();
                if path.is_dir() {
                    pending.push(path);
                } else if path.extension().is_some_and(|e| e == "rs") {
                    files.push(path);
                }
            }
        }
        let mut graph: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
        for path in files {
            let relative = path.strip_prefix(&src).unwrap();
            let first = relative.components().next().unwrap().as_os_str();
            let module = first.to_string_lossy().trim_end_matches(".rs").to_string();
            if module == "lib" {
                continue;
            }
            let text = std::fs::read_to_string(&path).unwrap();
            let code = text.split("#[cfg(test)]").next().unwrap_or("");
            let uses = graph.entry(module.clone()).or_default();
            for line in code.lines() {
                let line = line.trim_start();
                if line.starts_with("//") {
                    continue;
                }
                for (i, _) in line.match_indices("crate::") {
                    let name: String = line[i + 7..]
                        .chars()
                        .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                        .collect();
                    if !name.is_empty() && name != module && name.chars().all(|c| !c.is_uppercase())
                    {
                        uses.insert(name);
                    }
                }
            }
        }
        graph
    }

    #[test]
    fn the_core_modules_depend_on_each_other_without_a_cycle() {
        let graph = module_graph();
        assert!(graph.contains_key("modal") && graph.contains_key("flutter"));
        // Depth-first search: a module met again while still on the path closes a cycle.
        fn visit(
            m: &str,
            graph: &BTreeMap<String, BTreeSet<String>>,
            path: &mut Vec<String>,
            done: &mut BTreeSet<String>,
        ) {
            if done.contains(m) {
                return;
            }
            if let Some(at) = path.iter().position(|p| p == m) {
                panic!("module cycle: {} -> {m}", path[at..].join(" -> "));
            }
            path.push(m.to_string());
            for next in graph.get(m).into_iter().flatten() {
                visit(next, graph, path, done);
            }
            path.pop();
            done.insert(m.to_string());
        }
        let mut done = BTreeSet::new();
        for m in graph.keys() {
            visit(m, &graph, &mut Vec::new(), &mut done);
        }
    }
}
