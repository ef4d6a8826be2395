//! lambda_max against the voltage limit, per controller.

use serde::{Deserialize, Serialize};

use super::{
    case_title, check_values, coarse_to_fine, controller_run, csv_text, lambda_max_point, mismatch,
    opt, unit_out_of_range, ExplorerStudy, PlanInputs, StudyControl, StudyResult, UnitResult,
};
use crate::analysis::BuiltCase;
use crate::case::{Case, ControllerKind};
use crate::error::Result;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VmaxSpec {
    /// Voltage limits, V.
    pub v_max: Vec<f64>,
    pub controllers: Vec<ControllerKind>,
}

impl Default for VmaxSpec {
    fn default() -> Self {
        VmaxSpec {
            v_max: vec![25.0, 50.0, 100.0, 150.0, 200.0, 250.0, 350.0, 500.0],
            controllers: vec![ControllerKind::Lqr, ControllerKind::Fl],
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VmaxPoint {
    pub v_max_v: f64,
    pub lambda_max: Option<f64>,
    pub bracket: Option<[f64; 2]>,
    /// Why there is no lambda_max, or a caveat.
    pub note: Option<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VmaxCurve {
    pub controller: ControllerKind,
    pub points: Vec<VmaxPoint>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VmaxCurves {
    pub title: String,
    pub lambda_cr: Option<f64>,
    pub curves: Vec<VmaxCurve>,
}

impl VmaxCurves {
    /// The curves as CSV: a row per voltage limit and controller.
    pub fn to_csv(&self) -> String {
        let mut out = String::new();
        out.push_str(&format!("# {}\n", self.title));
        out.push_str("controller,v_max_v,lambda_max,bracket_lo,bracket_hi,note\n");
        for c in &self.curves {
            for p in &c.points {
                out.push_str(&format!(
                    "{},{:.3},{},{},{},{}\n",
                    c.controller.name(),
                    p.v_max_v,
                    opt(p.lambda_max),
                    opt(p.bracket.map(|b| b[0])),
                    opt(p.bracket.map(|b| b[1])),
                    csv_text(p.note.as_deref())
                ));
            }
        }
        out
    }
}

/// The units: (curve, V_max index), coarse to fine over V_max.
pub(super) struct VmaxLayout {
    points: Vec<(usize, usize)>,
}

impl ExplorerStudy for VmaxSpec {
    type Layout = VmaxLayout;

    fn plan(&self, built: &BuiltCase, case: &Case) -> Result<(Option<f64>, VmaxLayout)> {
        let lambda_cr =
            crate::flutter::flutter_boundary(&built.modal, case.thermal.t0)?.map(|f| f.lambda_cr);
        check_values("v_max", &self.v_max, 0.0, "voltages > 0")?;
        let curves = self.controllers.len();
        let points = coarse_to_fine(self.v_max.len())
            .into_iter()
            .flat_map(|i| (0..curves).map(move |k| (k, i)))
            .collect();
        Ok((lambda_cr, VmaxLayout { points }))
    }

    fn unit_count(&self, layout: &VmaxLayout) -> usize {
        layout.points.len()
    }

    fn run_unit(
        &self,
        inputs: &PlanInputs,
        layout: &VmaxLayout,
        index: usize,
        control: &StudyControl,
        _partial: &dyn Fn(&UnitResult, usize),
    ) -> Result<UnitResult> {
        let &(curve, i) = layout
            .points
            .get(index)
            .ok_or_else(|| unit_out_of_range(index, self.unit_count(layout)))?;
        let v = self.v_max[i];
        let run = &inputs.run;
        let mut r = controller_run(run, self.controllers[curve], run.point.lambda);
        r.control.v_max = inputs.case.stored_v_max(v);
        let (lambda_max, bracket, note) = lambda_max_point(inputs.built, &r, control)?;
        Ok(UnitResult::VmaxPoint {
            curve,
            point: VmaxPoint {
                v_max_v: v,
                lambda_max,
                bracket,
                note,
            },
        })
    }

    fn fits(
        &self,
        _inputs: &PlanInputs,
        layout: &VmaxLayout,
        index: usize,
        unit: &UnitResult,
    ) -> bool {
        match unit {
            UnitResult::VmaxPoint { curve, point } => layout
                .points
                .get(index)
                .is_some_and(|&(c, i)| c == *curve && self.v_max.get(i) == Some(&point.v_max_v)),
            _ => false,
        }
    }

    fn assemble(
        &self,
        inputs: &PlanInputs,
        _layout: &VmaxLayout,
        units: Vec<&UnitResult>,
    ) -> Result<StudyResult> {
        let mut curves = VmaxCurves {
            title: case_title(inputs.case),
            lambda_cr: inputs.lambda_cr,
            curves: self
                .controllers
                .iter()
                .map(|&controller| VmaxCurve {
                    controller,
                    points: Vec::new(),
                })
                .collect(),
        };
        for unit in units {
            let UnitResult::VmaxPoint { curve, point } = unit else {
                return Err(mismatch("not a lambda_max point"));
            };
            let points = &mut curves
                .curves
                .get_mut(*curve)
                .ok_or_else(|| mismatch("a point of a curve the study lacks"))?
                .points;
            points.push(point.clone());
            points.sort_by(|a, b| a.v_max_v.total_cmp(&b.v_max_v));
        }
        Ok(StudyResult::Vmax(curves))
    }
}
