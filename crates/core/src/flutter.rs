//! Linear flutter of the reduced modal model: eigenvalues of the state matrix against lambda,
//! the flutter boundary lambda_cr (first lambda where an eigenvalue crosses into Re > 0, found
//! by a scan in steps of `SCAN_STEP` and bisection), and root loci tracked through coalescence.

use nalgebra::{Complex, DMatrix};

use crate::error::{PanelError, Result};
use crate::modal::ModalModel;

/// Step of the scan that brackets lambda_cr before bisection.
pub const SCAN_STEP: f64 = 5.0;
/// Largest lambda searched for a flutter boundary.
pub const SCAN_LIMIT: f64 = 20_000.0;

/// Eigenvalues (in units of omega0) of a real square matrix, with an iteration limit.
pub fn eigenvalues(a: &DMatrix<f64>, stage: &'static str) -> Result<Vec<Complex<f64>>> {
    if a.iter().any(|v| !v.is_finite()) {
        return Err(PanelError::numerical(
            stage,
            "matrix has non-finite entries",
        ));
    }
    let schur = nalgebra::Schur::try_new(a.clone(), 1e-14, 100_000)
        .ok_or_else(|| PanelError::numerical(stage, "Schur decomposition did not converge"))?;
    Ok(schur.complex_eigenvalues().iter().copied().collect())
}

fn max_growth(model: &ModalModel, lambda: f64, t0: f64) -> Result<(f64, Complex<f64>)> {
    let eig = eigenvalues(&model.state_matrix(lambda, t0), "flutter eigenvalues")?;
    let mut best = Complex::new(f64::NEG_INFINITY, 0.0);
    for z in eig {
        if z.re > best.re {
            best = z;
        }
    }
    Ok((best.re, best))
}

/// The flutter boundary of the linear modal model at temperature amplitude t0.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct FlutterPoint {
    pub lambda_cr: f64,
    /// |Im| of the critical eigenvalue, in units of omega0.
    pub omega_over_omega0: f64,
}

/// Growth rates below this (in omega0 units) count as neutral: with c_a = 0 the roots below
/// flutter are imaginary up to round-off.
fn neutral_tolerance(model: &ModalModel) -> f64 {
    1e-9 * model.omega2.max().max(1.0)
}

/// lambda_cr: None when the model does not flutter below `SCAN_LIMIT`. An error when it is
/// already unstable at lambda = 0 (a buckled panel).
pub fn flutter_boundary(model: &ModalModel, t0: f64) -> Result<Option<FlutterPoint>> {
    let tol = neutral_tolerance(model);
    let (g0, _) = max_growth(model, 0.0, t0)?;
    if g0 > tol {
        return Err(PanelError::Model(format!(
            "the linear model is unstable at lambda = 0 (growth rate {g0:.3e}); T0 = {t0} C is beyond buckling"
        )));
    }
    let mut lo = 0.0;
    let mut hi = None;
    let mut lambda = SCAN_STEP;
    while lambda <= SCAN_LIMIT {
        if max_growth(model, lambda, t0)?.0 > tol {
            hi = Some(lambda);
            break;
        }
        lo = lambda;
        lambda += SCAN_STEP;
    }
    let Some(mut hi) = hi else { return Ok(None) };
    while hi - lo > 1e-9 * hi {
        let mid = 0.5 * (lo + hi);
        if max_growth(model, mid, t0)?.0 > tol {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    let (_, z) = max_growth(model, hi, t0)?;
    Ok(Some(FlutterPoint {
        lambda_cr: 0.5 * (lo + hi),
        omega_over_omega0: z.im.abs(),
    }))
}

/// The stretches of [lambda_cr, to] in which the linear panel is stable again above its
/// flutter boundary (the default panel, from 8 coalescence modes up: about 400 to 490), each
/// end bisected to 1e-3 of it on a grid of `step`. Empty when it flutters throughout.
pub fn restabilised_stretches(
    model: &ModalModel,
    t0: f64,
    lambda_cr: f64,
    to: f64,
    step: f64,
) -> Result<Vec<[f64; 2]>> {
    let tol = neutral_tolerance(model);
    let stable = |lambda: f64| -> Result<bool> { Ok(max_growth(model, lambda, t0)?.0 <= tol) };
    let bisect = |mut lo: f64, mut hi: f64, stable_at_lo: bool| -> Result<f64> {
        while hi - lo > 1e-3 * hi {
            let mid = 0.5 * (lo + hi);
            if stable(mid)? == stable_at_lo {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        Ok(0.5 * (lo + hi))
    };
    let mut out = Vec::new();
    let (mut previous, mut previous_stable) = (lambda_cr, false);
    let mut start = None;
    let mut lambda = lambda_cr + step;
    while lambda <= to && step > 0.0 {
        let now = stable(lambda)?;
        if now != previous_stable {
            let edge = bisect(previous, lambda, previous_stable)?;
            if now {
                start = Some(edge);
            } else if let Some(lo) = start.take() {
                out.push([lo, edge]);
            }
        }
        (previous, previous_stable) = (lambda, now);
        lambda += step;
    }
    if let Some(lo) = start {
        out.push([lo, previous]);
    }
    Ok(out)
}

/// One root of a locus at one lambda.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct LocusPoint {
    pub lambda: f64,
    pub branch: usize,
    pub re: f64,
    pub im: f64,
}

/// The upper-half-plane roots (N of them) at each lambda, each branch continued from the last
/// step by nearest distance, so branches stay themselves through coalescence.
pub fn root_loci(model: &ModalModel, t0: f64, lambdas: &[f64]) -> Result<Vec<LocusPoint>> {
    let n = model.n;
    let mut previous: Option<Vec<Complex<f64>>> = None;
    let mut out = Vec::with_capacity(lambdas.len() * n);
    for &lambda in lambdas {
        let mut eig = eigenvalues(&model.state_matrix(lambda, t0), "root loci")?;
        eig.sort_by(|a, b| b.im.total_cmp(&a.im));
        let mut upper: Vec<Complex<f64>> = eig.into_iter().take(n).collect();
        let ordered = match &previous {
            None => {
                upper.sort_by(|a, b| a.im.total_cmp(&b.im));
                upper
            }
            Some(prev) => match_branches(prev, upper),
        };
        for (branch, z) in ordered.iter().enumerate() {
            out.push(LocusPoint {
                lambda,
                branch,
                re: z.re,
                im: z.im,
            });
        }
        previous = Some(ordered);
    }
    Ok(out)
}

/// Greedy assignment of the new roots to the old branches, closest pair first.
pub(crate) fn match_branches(prev: &[Complex<f64>], new: Vec<Complex<f64>>) -> Vec<Complex<f64>> {
    let n = prev.len();
    let mut pairs: Vec<(f64, usize, usize)> = Vec::with_capacity(n * n);
    for (i, p) in prev.iter().enumerate() {
        for (j, z) in new.iter().enumerate() {
            pairs.push(((p - z).norm(), i, j));
        }
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut out = vec![None; n];
    let mut used = vec![false; new.len()];
    for (_, i, j) in pairs {
        if out[i].is_none() && !used[j] {
            out[i] = Some(new[j]);
            used[j] = true;
        }
    }
    out.into_iter()
        .zip(prev)
        .map(|(z, p)| z.unwrap_or(*p))
        .collect()
}

/// How much each mode takes part in the least-stable root at `lambda`: the modal energy
/// k0_ii |x_i|^2 + |x'_i|^2 of its eigenvector (inverse iteration at that eigenvalue),
/// normalised to sum 1. Just above lambda_cr that root is the flutter root.
pub fn participation_at(model: &ModalModel, lambda: f64, t0: f64) -> Result<Vec<f64>> {
    let a = model.state_matrix(lambda, t0);
    let (_, root) = max_growth(model, lambda, t0)?;
    let n2 = a.nrows();
    let shift = root + Complex::new(1e-9 * root.norm().max(1.0), 0.0);
    let shifted = DMatrix::from_fn(n2, n2, |i, j| {
        Complex::new(a[(i, j)], 0.0)
            - if i == j {
                shift
            } else {
                Complex::new(0.0, 0.0)
            }
    });
    let lu = shifted.lu();
    let mut x = nalgebra::DVector::from_element(n2, Complex::new(1.0, 0.0));
    for _ in 0..4 {
        let Some(next) = lu.solve(&x) else {
            return Err(PanelError::numerical(
                "flutter eigenvector",
                "singular shifted state matrix",
            ));
        };
        let norm = next.norm();
        if !(norm.is_finite() && norm > 0.0) {
            return Err(PanelError::numerical(
                "flutter eigenvector",
                "inverse iteration broke down",
            ));
        }
        x = next / Complex::new(norm, 0.0);
    }
    let n = model.n;
    let energy: Vec<f64> = (0..n)
        .map(|i| model.k0[(i, i)].max(0.0) * x[i].norm_sqr() + x[n + i].norm_sqr())
        .collect();
    let total: f64 = energy.iter().sum();
    Ok(energy.iter().map(|e| e / total.max(1e-300)).collect())
}
