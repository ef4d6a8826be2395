//! Actuator placement: T0_cr, lambda_cr and lambda_max of the patch and of its one-element
//! moves.

use serde::{Deserialize, Serialize};

use super::{
    case_title, controller_run, csv_text, lambda_max_point, lambda_max_text, mismatch, opt,
    unit_out_of_range, ExplorerStudy, PlanInputs, StudyControl, StudyResult, UnitResult,
};
use crate::analysis::BuiltCase;
use crate::case::{Case, ControllerKind, Patch};
use crate::error::{PanelError, Result};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlacementSpec {
    /// Index into `pzt.patches`.
    pub patch: usize,
    pub controller: ControllerKind,
}

impl Default for PlacementSpec {
    fn default() -> Self {
        PlacementSpec {
            patch: 0,
            controller: ControllerKind::Lqr,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlacementCandidate {
    /// "current", or the move: "downstream", "upstream", "longer", "shorter", "wider", ...
    pub label: String,
    pub patch: Patch,
    pub t0_cr: Option<f64>,
    pub lambda_cr: Option<f64>,
    pub lambda_max: Option<f64>,
    pub note: Option<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Placement {
    pub title: String,
    pub patch: usize,
    pub controller: ControllerKind,
    /// The current patch first, then its moves.
    pub candidates: Vec<PlacementCandidate>,
}

impl Placement {
    /// Which one-element move raises lambda_max most, in words (None until the moves are in).
    pub fn hint(&self) -> Option<String> {
        let current = self.candidates.first()?;
        let base = current.lambda_max.unwrap_or(0.0);
        let best = self.candidates[1..]
            .iter()
            .filter(|c| c.lambda_max.is_some())
            .max_by(|a, b| {
                a.lambda_max
                    .unwrap_or(0.0)
                    .total_cmp(&b.lambda_max.unwrap_or(0.0))
            })?;
        let top = best.lambda_max.unwrap_or(0.0);
        Some(if top > base * 1.01 {
            format!(
                "move the patch one element {}: lambda_max {} -> {} (lambda_cr {} -> {})",
                best.label,
                lambda_max_text(current.lambda_max, current.note.as_deref()),
                lambda_max_text(best.lambda_max, best.note.as_deref()),
                current.lambda_cr.map_or("-".into(), |l| format!("{l:.0}")),
                best.lambda_cr.map_or("-".into(), |l| format!("{l:.0}")),
            )
        } else {
            format!("no one-element move raises lambda_max above {base:.0} by more than 1 %")
        })
    }

    /// The candidates as CSV: a row per patch.
    pub fn to_csv(&self) -> String {
        let mut out = String::new();
        out.push_str(&format!("# {}\n", self.title));
        out.push_str("move,x0_m,x1_m,y0_m,y1_m,t0_cr_c,lambda_cr,lambda_max,note\n");
        for c in &self.candidates {
            out.push_str(&format!(
                "{},{:.6},{:.6},{:.6},{:.6},{},{},{},{}\n",
                c.label,
                c.patch.x0,
                c.patch.x1,
                c.patch.y0,
                c.patch.y1,
                opt(c.t0_cr),
                opt(c.lambda_cr),
                opt(c.lambda_max),
                csv_text(c.note.as_deref())
            ));
        }
        out
    }
}

/// The units: the patch as it is, then each of its moves, labelled.
pub(super) struct PlacementLayout {
    candidates: Vec<(String, Patch)>,
}

impl ExplorerStudy for PlacementSpec {
    type Layout = PlacementLayout;

    fn plan(&self, _built: &BuiltCase, case: &Case) -> Result<(Option<f64>, PlacementLayout)> {
        let Some(patch) = case.pzt.patches.get(self.patch).cloned() else {
            return Err(PanelError::field(
                "patch",
                self.patch,
                format!("an index below {} (pzt.patches)", case.pzt.patches.len()),
            ));
        };
        let mut candidates = vec![("current".to_string(), patch.clone())];
        candidates.extend(placement_moves(case, &patch));
        // No lambda_cr of the base case: each candidate is its own model, with its own.
        Ok((None, PlacementLayout { candidates }))
    }

    fn unit_count(&self, layout: &PlacementLayout) -> usize {
        layout.candidates.len()
    }

    fn run_unit(
        &self,
        inputs: &PlanInputs,
        layout: &PlacementLayout,
        index: usize,
        control: &StudyControl,
        _partial: &dyn Fn(&UnitResult, usize),
    ) -> Result<UnitResult> {
        let (label, candidate) = layout
            .candidates
            .get(index)
            .ok_or_else(|| unit_out_of_range(index, self.unit_count(layout)))?;
        placement_candidate(inputs.case, self, label, candidate, control).map(UnitResult::Placement)
    }

    fn fits(
        &self,
        _inputs: &PlanInputs,
        layout: &PlacementLayout,
        index: usize,
        unit: &UnitResult,
    ) -> bool {
        match unit {
            UnitResult::Placement(c) => layout
                .candidates
                .get(index)
                .is_some_and(|(label, patch)| *label == c.label && *patch == c.patch),
            _ => false,
        }
    }

    fn assemble(
        &self,
        inputs: &PlanInputs,
        _layout: &PlacementLayout,
        units: Vec<&UnitResult>,
    ) -> Result<StudyResult> {
        let mut result = Placement {
            title: case_title(inputs.case),
            patch: self.patch,
            controller: self.controller,
            candidates: Vec::new(),
        };
        for unit in units {
            let UnitResult::Placement(c) = unit else {
                return Err(mismatch("not a placement candidate"));
            };
            result.candidates.push(c.clone());
        }
        Ok(StudyResult::Placement(result))
    }
}

/// The patch moved or resized by one element each way that stays on the plate.
fn placement_moves(case: &Case, patch: &Patch) -> Vec<(String, Patch)> {
    let dx = case.plate.a / case.mesh.nx as f64;
    let dy = case.plate.b / case.mesh.ny as f64;
    let round = crate::case::round_to_micrometre;
    let moved = |x0: f64, x1: f64, y0: f64, y1: f64| Patch {
        x0: round(x0),
        x1: round(x1),
        y0: round(y0),
        y1: round(y1),
        channel: patch.channel,
    };
    let p = patch;
    let candidates = [
        ("downstream", moved(p.x0 + dx, p.x1 + dx, p.y0, p.y1)),
        ("upstream", moved(p.x0 - dx, p.x1 - dx, p.y0, p.y1)),
        ("longer", moved(p.x0, p.x1 + dx, p.y0, p.y1)),
        ("shorter", moved(p.x0, p.x1 - dx, p.y0, p.y1)),
        ("wider", moved(p.x0, p.x1, p.y0 - dy, p.y1 + dy)),
        ("narrower", moved(p.x0, p.x1, p.y0 + dy, p.y1 - dy)),
    ];
    let eps = 1e-9;
    candidates
        .into_iter()
        .filter(|(_, q)| {
            q.x0 >= -eps
                && q.y0 >= -eps
                && q.x1 <= case.plate.a + eps
                && q.y1 <= case.plate.b + eps
                && q.x1 - q.x0 > dx * 0.5
                && q.y1 - q.y0 > dy * 0.5
        })
        .map(|(l, q)| (l.to_string(), q))
        .collect()
}

/// T0_cr, lambda_cr and lambda_max with the patch replaced by `candidate`.
fn placement_candidate(
    case: &Case,
    spec: &PlacementSpec,
    label: &str,
    candidate: &Patch,
    control: &StudyControl,
) -> Result<PlacementCandidate> {
    let mut c = case.clone();
    c.pzt.patches[spec.patch] = candidate.clone();
    let run = controller_run(&c.run_spec(), spec.controller, c.aero.lambda);
    // The candidate case is validated with the run's control, as it will run.
    c.set_run_spec(&run);
    Ok(match c.validate().and_then(|_| BuiltCase::build(&c)) {
        Ok(built) => {
            let t0_cr = built.model.critical_temperature()?;
            let lambda_cr =
                crate::flutter::flutter_boundary(&built.modal, c.thermal.t0)?.map(|f| f.lambda_cr);
            let (lambda_max, _, note) = lambda_max_point(&built, &run, control)?;
            PlacementCandidate {
                label: label.to_string(),
                patch: candidate.clone(),
                t0_cr,
                lambda_cr,
                lambda_max,
                note,
            }
        }
        Err(e) => PlacementCandidate {
            label: label.to_string(),
            patch: candidate.clone(),
            t0_cr: None,
            lambda_cr: None,
            lambda_max: None,
            note: Some(e.to_string()),
        },
    })
}
