//! The root loci: the eigenvalues of the open loop, the LQR loop and the linearised FL loop
//! against lambda, each branch tracked through coalescence.

use serde::{Deserialize, Serialize};

use super::{
    case_title, lambda_grid, mismatch, unit_out_of_range, ExplorerStudy, PlanInputs, StudyControl,
    StudyResult, UnitResult,
};
use crate::analysis::BuiltCase;
use crate::case::{Case, RunSpec};
use crate::error::{PanelError, Result};
use crate::modal::ModalModel;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LociSpec {
    pub lambda_from: f64,
    pub lambda_to: f64,
    pub lambda_step: f64,
    /// The aerodynamic damping coefficient c_a of the loci (the damping matrix is
    /// sqrt(lambda c_a) G), in place of the case's `aero.ca`; None: the case's. The model is
    /// not rebuilt: only the damping changes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ca: Option<f64>,
}

impl Default for LociSpec {
    fn default() -> Self {
        LociSpec {
            lambda_from: 0.0,
            lambda_to: 1200.0,
            lambda_step: 5.0,
            ca: None,
        }
    }
}

impl LociSpec {
    /// The modal model the loci are computed on: the built one, with this spec's c_a.
    fn modal<'m>(&self, modal: &'m ModalModel) -> std::borrow::Cow<'m, ModalModel> {
        match self.ca {
            Some(ca) if ca != modal.ca => std::borrow::Cow::Owned(modal.with_aero_damping(ca)),
            _ => std::borrow::Cow::Borrowed(modal),
        }
    }
}

/// A mode of the basis as the loci label it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModeLabel {
    pub index: usize,
    pub m: usize,
    pub n: usize,
    pub omega_over_omega0: f64,
}

/// One loop's roots: `roots[branch][k]` = [re, im] (omega0 units) at `lambdas[k]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LocusSet {
    pub name: String,
    pub roots: Vec<Vec<[f64; 2]>>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Loci {
    pub title: String,
    pub lambda_cr: Option<f64>,
    pub lambdas: Vec<f64>,
    /// Branch b starts (at the lowest lambda) as mode `modes[b]` (frequency order).
    pub modes: Vec<ModeLabel>,
    pub loops: Vec<LocusSet>,
}

impl Loci {
    /// The mode branch `b` starts as (frequency order at the lowest lambda).
    pub fn mode_of(&self, branch: usize) -> Option<&ModeLabel> {
        self.modes.get(branch)
    }

    /// The first lambda of the grid at which a root of the loop `name` has a positive real
    /// part (None when the loop is stable over the whole grid).
    pub fn first_unstable_lambda(&self, name: &str) -> Option<f64> {
        let set = self.loops.iter().find(|s| s.name == name)?;
        (0..self.lambdas.len())
            .find(|&k| set.roots.iter().any(|b| b[k][0] > 1e-9))
            .map(|k| self.lambdas[k])
    }

    /// The loci as CSV: a row per root of each loop and branch at each lambda.
    pub fn to_csv(&self) -> String {
        let mut out = String::new();
        out.push_str(&format!("# {}\n", self.title));
        out.push_str("loop,branch,m,n,lambda,re_over_omega0,im_over_omega0,damping_ratio\n");
        for set in &self.loops {
            for (b, roots) in set.roots.iter().enumerate() {
                let (m, n) = self.mode_of(b).map_or((0, 0), |m| (m.m, m.n));
                for (k, [re, im]) in roots.iter().enumerate() {
                    out.push_str(&format!(
                        "{},{},{},{},{:.6},{:.9},{:.9},{:.9}\n",
                        set.name,
                        b + 1,
                        m,
                        n,
                        self.lambdas[k],
                        re,
                        im,
                        damping_ratio(*re, *im)
                    ));
                }
            }
        }
        out
    }
}

/// The units: the roots at each lambda of the grid.
pub(super) struct LociLayout {
    lambdas: Vec<f64>,
}

impl ExplorerStudy for LociSpec {
    type Layout = LociLayout;

    fn plan(&self, built: &BuiltCase, case: &Case) -> Result<(Option<f64>, LociLayout)> {
        if let Some(ca) = self.ca {
            if !(ca.is_finite() && ca >= 0.0) {
                return Err(PanelError::field("ca", ca, "a finite number >= 0"));
            }
        }
        let lambda_cr =
            crate::flutter::flutter_boundary(&self.modal(&built.modal), case.thermal.t0)?
                .map(|f| f.lambda_cr);
        let lambdas = lambda_grid(self.lambda_from, self.lambda_to, self.lambda_step)?;
        Ok((lambda_cr, LociLayout { lambdas }))
    }

    fn unit_count(&self, layout: &LociLayout) -> usize {
        layout.lambdas.len()
    }

    fn run_unit(
        &self,
        inputs: &PlanInputs,
        layout: &LociLayout,
        index: usize,
        _control: &StudyControl,
        _partial: &dyn Fn(&UnitResult, usize),
    ) -> Result<UnitResult> {
        let lambda = *layout
            .lambdas
            .get(index)
            .ok_or_else(|| unit_out_of_range(index, self.unit_count(layout)))?;
        loci_roots(&self.modal(&inputs.built.modal), &inputs.run, lambda)
            .map(|loops| UnitResult::LociRoots { lambda, loops })
    }

    fn fits(
        &self,
        inputs: &PlanInputs,
        layout: &LociLayout,
        index: usize,
        unit: &UnitResult,
    ) -> bool {
        let modal = &inputs.built.modal;
        match unit {
            UnitResult::LociRoots { lambda, loops } => {
                layout.lambdas.get(index) == Some(lambda)
                    && loops.len() == loci_names(modal).len()
                    && loops.iter().all(|l| l.len() == modal.n)
            }
            _ => false,
        }
    }

    fn assemble(
        &self,
        inputs: &PlanInputs,
        _layout: &LociLayout,
        units: Vec<&UnitResult>,
    ) -> Result<StudyResult> {
        let ca = self.ca.unwrap_or(inputs.built.modal.ca);
        assemble_loci(
            inputs.built,
            inputs.case,
            ca,
            inputs.lambda_cr,
            units.into_iter(),
        )
    }
}

/// The loci from their steps (ascending lambda): each branch follows the roots by nearest
/// distance from one lambda to the next.
fn assemble_loci<'u>(
    built: &BuiltCase,
    case: &Case,
    ca: f64,
    lambda_cr: Option<f64>,
    present: impl Iterator<Item = &'u UnitResult>,
) -> Result<StudyResult> {
    let modal = &built.modal;
    let mut modes: Vec<ModeLabel> = modal
        .modes
        .iter()
        .enumerate()
        .map(|(index, m)| ModeLabel {
            index,
            m: m.streamwise_half_waves,
            n: m.spanwise_half_waves,
            omega_over_omega0: m.omega_over_omega0,
        })
        .collect();
    modes.sort_by(|a, b| a.omega_over_omega0.total_cmp(&b.omega_over_omega0));
    let names = loci_names(modal);
    // Branches follow the roots by nearest distance from one lambda to the next.
    let mut per_loop: Vec<Vec<Vec<nalgebra::Complex<f64>>>> = vec![Vec::new(); names.len()];
    let mut done_lambdas = Vec::new();
    for unit in present {
        let UnitResult::LociRoots { lambda, loops } = unit else {
            return Err(mismatch("not a root-locus step"));
        };
        if loops.len() != names.len() {
            return Err(mismatch("a root-locus step with another set of loops"));
        }
        done_lambdas.push(*lambda);
        for (l, roots) in loops.iter().enumerate() {
            let roots: Vec<nalgebra::Complex<f64>> = roots
                .iter()
                .map(|&[re, im]| nalgebra::Complex::new(re, im))
                .collect();
            let ordered = match per_loop[l].last() {
                None => roots,
                Some(prev) => crate::flutter::match_branches(prev, roots),
            };
            per_loop[l].push(ordered);
        }
    }
    let loops = names
        .iter()
        .zip(per_loop)
        .map(|(name, steps)| LocusSet {
            name: name.to_string(),
            roots: (0..modal.n)
                .map(|b| steps.iter().map(|s| [s[b].re, s[b].im]).collect())
                .collect(),
        })
        .collect();
    Ok(StudyResult::Loci(Loci {
        title: format!("{}, c_a {ca}", case_title(case)),
        lambda_cr,
        lambdas: done_lambdas,
        modes,
        loops,
    }))
}

/// The loops the loci show: the open loop, and LQR and linearised FL where there is an actuator.
fn loci_names(modal: &ModalModel) -> Vec<&'static str> {
    if modal.channels() > 0 {
        vec!["open loop", "LQR", "FL (linearised)"]
    } else {
        vec!["open loop"]
    }
}

/// Each loop's upper roots at one lambda, by frequency.
fn loci_roots(modal: &ModalModel, run: &RunSpec, lambda: f64) -> Result<Vec<Vec<[f64; 2]>>> {
    let (t0, control) = (run.point.t0, &run.control);
    let mut matrices = vec![modal.state_matrix(lambda, t0)];
    if modal.channels() > 0 {
        use crate::control::Controller;
        let omega_n = crate::control::fl_target_frequencies(modal, &control.omega_n);
        let mut lqr = crate::control::Lqr::new(control.r);
        lqr.design(modal, lambda, t0)?;
        let (a, b) = crate::control::linear_design_model(modal, lambda, t0);
        matrices.push(a - b * &lqr.gain);
        matrices.push(crate::control::fl_linear_closed_loop(
            modal,
            lambda,
            t0,
            control.zeta,
            &omega_n,
        ));
    }
    matrices
        .iter()
        .map(|a| {
            Ok(upper_roots(a, modal.n)?
                .into_iter()
                .map(|r| [r.re, r.im])
                .collect())
        })
        .collect()
}

/// The N roots of a 2N state matrix with the largest imaginary parts, by frequency.
fn upper_roots(a: &nalgebra::DMatrix<f64>, n: usize) -> Result<Vec<nalgebra::Complex<f64>>> {
    let mut eig = crate::flutter::eigenvalues(a, "explorer root loci")?;
    eig.sort_by(|a, b| b.im.total_cmp(&a.im));
    let mut upper: Vec<_> = eig.into_iter().take(n).collect();
    upper.sort_by(|a, b| a.im.total_cmp(&b.im));
    Ok(upper)
}

/// -Re/|z|: the damping ratio of a root (positive: decaying).
pub fn damping_ratio(re: f64, im: f64) -> f64 {
    let norm = re.hypot(im);
    if norm > 0.0 {
        -re / norm
    } else {
        0.0
    }
}
