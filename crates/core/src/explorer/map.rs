//! The lambda_max map: lambda_max over (V_max, T0/T0_cr), cells coarse to fine.

use serde::{Deserialize, Serialize};

use super::{
    case_title, check_values, coarse_to_fine, controller_run, csv_text, lambda_max_point, mismatch,
    opt, unit_out_of_range, ExplorerStudy, PlanInputs, StudyControl, StudyResult, UnitResult,
};
use crate::analysis::BuiltCase;
use crate::case::{Case, ControllerKind};
use crate::error::{PanelError, Result};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapSpec {
    pub controller: ControllerKind,
    /// Voltage limits (columns), V.
    pub v_max: Vec<f64>,
    /// T0 / T0_cr (rows).
    pub t0_ratio: Vec<f64>,
}

impl Default for MapSpec {
    fn default() -> Self {
        // 9 x 9, so that the coarse-to-fine order shows 2 x 2, 3 x 3, 5 x 5, then 9 x 9.
        MapSpec::with_cells_per_side(ControllerKind::Lqr, 9)
    }
}

impl MapSpec {
    /// The default ranges, 50-250 V and 0-0.8 T0_cr, with `n` evenly spaced cells per side
    /// (at least 2).
    pub fn with_cells_per_side(controller: ControllerKind, n: usize) -> MapSpec {
        let spread = |from: f64, to: f64| -> Vec<f64> {
            let n = n.max(2);
            (0..n)
                .map(|i| from + (to - from) * i as f64 / (n - 1) as f64)
                .collect()
        };
        MapSpec {
            controller,
            v_max: spread(50.0, 250.0),
            t0_ratio: spread(0.0, 0.8),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapCell {
    pub lambda_cr: Option<f64>,
    pub lambda_max: Option<f64>,
    pub note: Option<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LambdaMaxMap {
    pub title: String,
    pub controller: ControllerKind,
    pub v_max: Vec<f64>,
    pub t0_ratio: Vec<f64>,
    pub t0_cr: Option<f64>,
    /// Row-major, `cells[row * v_max.len() + column]` (row: T0 ratio); None: not computed yet.
    pub cells: Vec<Option<MapCell>>,
}

impl LambdaMaxMap {
    pub fn cell(&self, row: usize, column: usize) -> Option<&MapCell> {
        self.cells.get(row * self.v_max.len() + column)?.as_ref()
    }

    /// The computed cell nearest to (row, column) on the grid: what a coarse pass shows there.
    pub fn nearest_computed(&self, row: usize, column: usize) -> Option<&MapCell> {
        let columns = self.v_max.len();
        self.cells
            .iter()
            .enumerate()
            .filter_map(|(i, c)| c.as_ref().map(|c| (i / columns, i % columns, c)))
            .min_by_key(|&(r, c, _)| r.abs_diff(row).pow(2) + c.abs_diff(column).pow(2))
            .map(|(_, _, c)| c)
    }

    /// The map as CSV: a row per computed cell.
    pub fn to_csv(&self) -> String {
        let mut out = String::new();
        out.push_str(&format!(
            "# {} - {} - T0_cr {} C\n",
            self.title,
            self.controller.name(),
            opt(self.t0_cr)
        ));
        out.push_str("t0_ratio,v_max_v,lambda_cr,lambda_max,note\n");
        for (r, ratio) in self.t0_ratio.iter().enumerate() {
            for (c, v) in self.v_max.iter().enumerate() {
                if let Some(cell) = self.cell(r, c) {
                    out.push_str(&format!(
                        "{ratio:.4},{v:.3},{},{},{}\n",
                        opt(cell.lambda_cr),
                        opt(cell.lambda_max),
                        csv_text(cell.note.as_deref())
                    ));
                }
            }
        }
        out
    }
}

/// The units: (row, column) cells, coarse to fine in both directions.
pub(super) struct MapLayout {
    /// T0_cr, C: the rows are T0 / T0_cr.
    t0_cr: f64,
    cells: Vec<(usize, usize)>,
}

impl ExplorerStudy for MapSpec {
    type Layout = MapLayout;

    // No lambda_cr: the map's base case may be unstable at rest (T0 beyond buckling), where
    // the boundary is undefined.
    fn plan(&self, built: &BuiltCase, _case: &Case) -> Result<(Option<f64>, MapLayout)> {
        check_values("v_max", &self.v_max, 0.0, "voltages > 0")?;
        check_values("t0_ratio", &self.t0_ratio, -1.0, "ratios > -1")?;
        if self.controller == ControllerKind::None {
            return Err(PanelError::field(
                "controller",
                "none",
                "lqr or fl for a lambda_max map",
            ));
        }
        let Some(t0_cr) = built.model.critical_temperature()? else {
            return Err(PanelError::Model(
                "the panel does not buckle thermally: T0/T0_cr is undefined".into(),
            ));
        };
        let rows = coarse_to_fine(self.t0_ratio.len());
        let cols = coarse_to_fine(self.v_max.len());
        // Coarse to fine in both directions: the level of a cell is the later of its row's and
        // its column's place in their orders.
        let mut order: Vec<(usize, usize, usize)> = Vec::new();
        for (ri, &r) in rows.iter().enumerate() {
            for (ci, &c) in cols.iter().enumerate() {
                order.push((ri.max(ci), r, c));
            }
        }
        order.sort();
        let cells = order.into_iter().map(|(_, r, c)| (r, c)).collect();
        Ok((None, MapLayout { t0_cr, cells }))
    }

    fn unit_count(&self, layout: &MapLayout) -> usize {
        layout.cells.len()
    }

    fn run_unit(
        &self,
        inputs: &PlanInputs,
        layout: &MapLayout,
        index: usize,
        control: &StudyControl,
        _partial: &dyn Fn(&UnitResult, usize),
    ) -> Result<UnitResult> {
        let (built, run) = (inputs.built, &inputs.run);
        let &(row, column) = layout
            .cells
            .get(index)
            .ok_or_else(|| unit_out_of_range(index, self.unit_count(layout)))?;
        let mut r = controller_run(run, self.controller, run.point.lambda);
        r.control.v_max = inputs.case.stored_v_max(self.v_max[column]);
        r.point.t0 = self.t0_ratio[row] * layout.t0_cr;
        let lambda_cr =
            crate::flutter::flutter_boundary(&built.modal, r.point.t0)?.map(|f| f.lambda_cr);
        let (lambda_max, _, note) = lambda_max_point(built, &r, control)?;
        Ok(UnitResult::MapCell {
            row,
            column,
            cell: MapCell {
                lambda_cr,
                lambda_max,
                note,
            },
        })
    }

    fn fits(
        &self,
        _inputs: &PlanInputs,
        layout: &MapLayout,
        index: usize,
        unit: &UnitResult,
    ) -> bool {
        match unit {
            UnitResult::MapCell { row, column, .. } => {
                layout.cells.get(index) == Some(&(*row, *column))
            }
            _ => false,
        }
    }

    fn assemble(
        &self,
        inputs: &PlanInputs,
        layout: &MapLayout,
        units: Vec<&UnitResult>,
    ) -> Result<StudyResult> {
        let columns = self.v_max.len();
        let mut result = LambdaMaxMap {
            title: case_title(inputs.case),
            controller: self.controller,
            v_max: self.v_max.clone(),
            t0_ratio: self.t0_ratio.clone(),
            t0_cr: Some(layout.t0_cr),
            cells: vec![None; columns * self.t0_ratio.len()],
        };
        for unit in units {
            let UnitResult::MapCell { row, column, cell } = unit else {
                return Err(mismatch("not a map cell"));
            };
            let slot = result
                .cells
                .get_mut(row * columns + column)
                .filter(|_| *column < columns)
                .ok_or_else(|| mismatch("a cell outside the map"))?;
            *slot = Some(cell.clone());
        }
        Ok(StudyResult::Map(result))
    }
}
