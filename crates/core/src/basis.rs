//! The modal basis: which vibration modes the reduction keeps (`modes.selection`: the lowest,
//! the lowest with one spanwise half-wave, or those taking most part in the flutter
//! coalescence), each cluster of coinciding frequencies rotated to pure half-waves and every
//! mode classified by its half-waves; and the case's reduced model in its chosen basis.
//! Above [`crate::modal`] (which reduces in a given basis) and [`crate::flutter`] (which the
//! coalescence selection asks for the critical eigenvector).

use nalgebra::DMatrix;

use crate::case::ModeSelection;
use crate::error::{PanelError, Result};
use crate::flutter;
use crate::modal::{reduce_basis, Basis, BasisMode, ModalModel};
use crate::model::PanelModel;

/// Sine-series coefficients c_mn of a mode on a sample grid, index (m-1) * max_n + (n-1).
fn sine_coefficients(model: &PanelModel, shape: &[f64], samples: &SampleGrid) -> Vec<f64> {
    let (mx, my) = (samples.max_m, samples.max_n);
    let values = samples.evaluate(model, shape);
    let (nxs, nys) = (samples.xs.len(), samples.ys.len());
    // W_n(x) = sum_y w(x, y) sin(n pi y / b), then c_mn = sum_x W_n(x) sin(m pi x / a).
    let mut wn = vec![0.0; nxs * my];
    for ix in 0..nxs {
        for n in 0..my {
            wn[ix * my + n] = (0..nys)
                .map(|iy| values[ix * nys + iy] * samples.sin_y[n * nys + iy])
                .sum();
        }
    }
    let mut out = vec![0.0; mx * my];
    for m in 0..mx {
        for n in 0..my {
            out[m * my + n] = (0..nxs)
                .map(|ix| wn[ix * my + n] * samples.sin_x[m * nxs + ix])
                .sum();
        }
    }
    out
}

/// Index of the largest |c| (the first one on ties).
fn dominant_term(coefficients: &[f64]) -> usize {
    let mut best = (0, 0.0);
    for (i, c) in coefficients.iter().enumerate() {
        if c.abs() > best.1 {
            best = (i, c.abs());
        }
    }
    best.0
}

/// Dominant (m, n) of a mode from its sine-series coefficients on a sample grid.
fn half_waves(coefficients: &[f64], samples: &SampleGrid) -> (usize, usize) {
    let t = dominant_term(coefficients);
    (t / samples.max_n + 1, t % samples.max_n + 1)
}

struct SampleGrid {
    xs: Vec<f64>,
    ys: Vec<f64>,
    max_m: usize,
    max_n: usize,
    sin_x: Vec<f64>,
    sin_y: Vec<f64>,
}

impl SampleGrid {
    fn new(model: &PanelModel) -> SampleGrid {
        let mesh = &model.mesh;
        let per = 4;
        let xs: Vec<f64> = (0..mesh.nx * per)
            .map(|i| (i as f64 + 0.5) * mesh.a / (mesh.nx * per) as f64)
            .collect();
        let ys: Vec<f64> = (0..mesh.ny * per)
            .map(|i| (i as f64 + 0.5) * mesh.b / (mesh.ny * per) as f64)
            .collect();
        let max_m = (2 * mesh.nx).clamp(1, 30);
        let max_n = (2 * mesh.ny).clamp(1, 30);
        let pi = std::f64::consts::PI;
        let sin_x = (1..=max_m)
            .flat_map(|m| xs.iter().map(move |x| (m as f64 * pi * x / mesh.a).sin()))
            .collect();
        let sin_y = (1..=max_n)
            .flat_map(|n| ys.iter().map(move |y| (n as f64 * pi * y / mesh.b).sin()))
            .collect();
        SampleGrid {
            xs,
            ys,
            max_m,
            max_n,
            sin_x,
            sin_y,
        }
    }

    fn evaluate(&self, model: &PanelModel, shape: &[f64]) -> Vec<f64> {
        let mut out = Vec::with_capacity(self.xs.len() * self.ys.len());
        for &x in &self.xs {
            for &y in &self.ys {
                out.push(model.deflection_at(shape, x, y));
            }
        }
        out
    }
}

/// Groups consecutive frequencies whose relative gap is below `tolerance` (ascending input).
fn clusters(omegas: &[f64], tolerance: f64) -> Vec<std::ops::Range<usize>> {
    let mut out = Vec::new();
    let mut start = 0;
    for i in 1..=omegas.len() {
        let split = i == omegas.len()
            || (omegas[i] - omegas[i - 1]) > tolerance * omegas[i - 1].abs().max(1e-300);
        if split {
            out.push(start..i);
            start = i;
        }
    }
    out
}

/// Rotates each cluster of coinciding frequencies to pure half-wave content: the orthogonal
/// rotation (Procrustes, through the SVD) that best aligns the cluster's modes with its k
/// strongest sine terms. Orthogonal, so the modes stay mass-normalised; deterministic (signs
/// fixed by the dominant coefficient, ties by term order).
fn rotate_clusters(
    modes: Vec<crate::model::VibrationMode>,
    coefficients: Vec<Vec<f64>>,
    tolerance: f64,
) -> Vec<(BasisMode, Vec<f64>)> {
    let omegas: Vec<f64> = modes.iter().map(|m| m.omega).collect();
    let mut out = Vec::with_capacity(modes.len());
    for range in clusters(&omegas, tolerance) {
        let k = range.len();
        if k == 1 {
            let i = range.start;
            out.push((
                BasisMode {
                    mode: modes[i].clone(),
                    half_waves: (0, 0),
                    composition: vec![(i, 1.0)],
                },
                coefficients[i].clone(),
            ));
            continue;
        }
        let terms = coefficients[range.start].len();
        // The k strongest terms over the cluster.
        let mut energy: Vec<(usize, f64)> = (0..terms)
            .map(|t| (t, range.clone().map(|j| coefficients[j][t].powi(2)).sum()))
            .collect();
        energy.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
        let chosen: Vec<usize> = energy.iter().take(k).map(|e| e.0).collect();
        let s = DMatrix::from_fn(k, k, |t, j| coefficients[range.start + j][chosen[t]]);
        // max tr(S Q) over orthogonal Q: S = U Sigma V^T, Q = V U^T.
        let q = match s.clone().try_svd(true, true, 1e-14, 1000) {
            Some(svd) => match (svd.u, svd.v_t) {
                (Some(u), Some(v_t)) => v_t.transpose() * u.transpose(),
                _ => DMatrix::identity(k, k),
            },
            None => DMatrix::identity(k, k),
        };
        let mut rotated = Vec::with_capacity(k);
        for col in 0..k {
            let weights: Vec<f64> = (0..k).map(|j| q[(j, col)]).collect();
            let combine = |get: &dyn Fn(usize) -> f64| -> f64 {
                weights
                    .iter()
                    .enumerate()
                    .map(|(j, w)| w * get(range.start + j))
                    .sum()
            };
            let mut coeff: Vec<f64> = (0..terms)
                .map(|t| combine(&|j| coefficients[j][t]))
                .collect();
            let len = modes[range.start].shape.len();
            let mut shape: Vec<f64> = (0..len).map(|d| combine(&|j| modes[j].shape[d])).collect();
            let mut composition: Vec<(usize, f64)> = weights
                .iter()
                .enumerate()
                .map(|(j, w)| (range.start + j, *w))
                .collect();
            if coeff[dominant_term(&coeff)] < 0.0 {
                coeff.iter_mut().for_each(|c| *c = -*c);
                shape.iter_mut().for_each(|v| *v = -*v);
                composition.iter_mut().for_each(|c| c.1 = -c.1);
            }
            let omega = composition
                .iter()
                .map(|&(i, c)| c * c * omegas[i] * omegas[i])
                .sum::<f64>()
                .sqrt();
            rotated.push((
                BasisMode {
                    mode: crate::model::VibrationMode { omega, shape },
                    half_waves: (0, 0),
                    composition,
                },
                coeff,
            ));
        }
        rotated.sort_by(|a, b| {
            a.0.mode
                .omega
                .total_cmp(&b.0.mode.omega)
                .then(dominant_term(&a.1).cmp(&dominant_term(&b.1)))
        });
        out.extend(rotated);
    }
    out
}

/// Picks the modal basis: `count` modes, either the lowest or the lowest with one spanwise
/// half-wave, after each cluster of coinciding frequencies (relative gap below
/// `modes.cluster_tolerance`) has been rotated to pure half-wave content, so the choice does
/// not depend on which combination the eigensolver returned inside a repeated eigenspace.
pub fn select_modes(model: &PanelModel, count: usize, selection: ModeSelection) -> Result<Basis> {
    let samples = SampleGrid::new(model);
    let free = model.bending_map.free_count;
    let tolerance = model.case.modes.cluster_tolerance;
    // A few more than needed, so a cluster at the cut is complete.
    let mut wanted = match selection {
        ModeSelection::Lowest | ModeSelection::Coalescence | ModeSelection::FlutterRange => {
            count + 4
        }
        ModeSelection::Streamwise => (3 * count + 6).max(12),
    }
    .min(free);
    loop {
        let modes = model.vibration_modes(0.0, wanted)?;
        let spectrum: Vec<f64> = modes.iter().map(|m| m.omega).collect();
        let coefficients: Vec<Vec<f64>> = modes
            .iter()
            .map(|m| sine_coefficients(model, &m.shape, &samples))
            .collect();
        // The last cluster may continue beyond the computed modes: leave it out unless the
        // whole spectrum is there.
        let last_complete = if wanted < free {
            clusters(&spectrum, tolerance)
                .last()
                .map_or(spectrum.len(), |r| r.start)
        } else {
            spectrum.len()
        };
        let classified: Vec<BasisMode> = rotate_clusters(modes, coefficients, tolerance)
            .into_iter()
            .filter(|(m, _)| m.composition.iter().all(|(i, _)| *i < last_complete))
            .map(|(mut m, c)| {
                m.half_waves = half_waves(&c, &samples);
                m
            })
            .collect();
        let chosen: Vec<BasisMode> = match selection {
            // (`choose_basis` routes coalescence to `select_coalescence`, which asks for the
            // lowest modes here.)
            ModeSelection::Lowest | ModeSelection::Coalescence | ModeSelection::FlutterRange => {
                classified.into_iter().take(count).collect()
            }
            ModeSelection::Streamwise => classified
                .into_iter()
                .filter(|m| m.half_waves.1 == 1)
                .take(count)
                .collect(),
        };
        if chosen.len() == count {
            return Ok(Basis {
                spectrum,
                modes: chosen,
                reference_boundary: None,
            });
        }
        if wanted >= free || wanted >= 400 {
            return Err(PanelError::Model(format!(
                "found {} of {count} modes with one spanwise half-wave among the lowest {wanted}; refine the mesh or use modes.selection = \"lowest\"",
                chosen.len()
            )));
        }
        wanted = (wanted * 2).min(free).min(400);
    }
}

/// Modes of the reference basis for the converged lambda_cr and the coalescence selection:
/// the lowest 32 (the default panel's lambda_cr changes by 0.3 % from 24 to 32 of them).
pub const CONVERGED_BASIS_MODES: usize = 32;

/// The basis of a case's `modes` settings.
pub fn choose_basis(model: &PanelModel, count: usize, selection: ModeSelection) -> Result<Basis> {
    match selection {
        ModeSelection::Coalescence => select_coalescence(model, count),
        ModeSelection::FlutterRange => select_flutter_range(model, count),
        other => select_modes(model, count, other),
    }
}

/// The `count` modes of the lowest `CONVERGED_BASIS_MODES` that take the largest part in the
/// flutter root at their lambda_cr (modal energy of the critical eigenvector), in order of
/// frequency: a basis chosen by the coalescence it has to represent.
pub fn select_coalescence(model: &PanelModel, count: usize) -> Result<Basis> {
    select_by_participation(model, count, "coalescence", |linear, lambda_cr, t0| {
        flutter::participation_at(linear, lambda_cr * (1.0 + 1e-6), t0)
    })
}

/// Where the flutter-range selection looks: lambda_cr, then every `FLUTTER_RANGE_STEP` up to
/// `FLUTTER_RANGE_TO`, lambda-max's default end (`experiment::LMAX_SCAN_TO`, checked by a test).
pub const FLUTTER_RANGE_TO: f64 = 1500.0;
pub const FLUTTER_RANGE_STEP: f64 = 50.0;

/// The `count` modes of the lowest `CONVERGED_BASIS_MODES` with the largest share in the
/// least-stable root at some lambda from lambda_cr to `FLUTTER_RANGE_TO` (the largest share
/// over that grid), in order of frequency: a basis for the closed-loop answers, which live
/// there, where the coalescence selection looks at lambda_cr only.
pub fn select_flutter_range(model: &PanelModel, count: usize) -> Result<Basis> {
    select_by_participation(model, count, "flutter-range", |linear, lambda_cr, t0| {
        let mut best = flutter::participation_at(linear, lambda_cr * (1.0 + 1e-6), t0)?;
        let mut lambda = (lambda_cr / FLUTTER_RANGE_STEP).floor() * FLUTTER_RANGE_STEP;
        while lambda + FLUTTER_RANGE_STEP <= FLUTTER_RANGE_TO {
            lambda += FLUTTER_RANGE_STEP;
            let shares = flutter::participation_at(linear, lambda, t0)?;
            for (b, s) in best.iter_mut().zip(shares) {
                *b = b.max(s);
            }
        }
        Ok(best)
    })
}

/// The `count` modes of the lowest `CONVERGED_BASIS_MODES` ranked by `participation` (one
/// share per mode of their linear model, given its lambda_cr and T0), in order of frequency.
fn select_by_participation(
    model: &PanelModel,
    count: usize,
    name: &str,
    participation: impl Fn(&ModalModel, f64, f64) -> Result<Vec<f64>>,
) -> Result<Basis> {
    let free = model.bending_map.free_count;
    let reference_count = CONVERGED_BASIS_MODES.max(count).min(free);
    let reference = select_modes(model, reference_count, ModeSelection::Lowest)?;
    let linear = reduce_basis(model, reference.clone(), false)?;
    let t0 = model.case.thermal.t0;
    let lambda_cr = flutter::flutter_boundary(&linear, t0)?
        .ok_or_else(|| {
            PanelError::Model(format!(
                "modes.selection = \"{name}\" needs a flutter boundary of the lowest {reference_count} modes below lambda = {}; use \"lowest\" or \"streamwise\"",
                flutter::SCAN_LIMIT
            ))
        })?
        .lambda_cr;
    let participation = participation(&linear, lambda_cr, t0)?;
    let mut order: Vec<usize> = (0..participation.len()).collect();
    order.sort_by(|&a, &b| {
        participation[b]
            .total_cmp(&participation[a])
            .then(a.cmp(&b))
    });
    let mut chosen: Vec<usize> = order.into_iter().take(count).collect();
    chosen.sort_unstable();
    Ok(Basis {
        spectrum: reference.spectrum,
        modes: chosen
            .into_iter()
            .map(|i| reference.modes[i].clone())
            .collect(),
        reference_boundary: Some((reference_count, Some(lambda_cr))),
    })
}

/// Largest |G_rp| of the quadratic modal terms of the case's basis, computed whether or not
/// the lay-up has coupling (a symmetric lay-up must give zero), with the largest cubic
/// coefficient for scale: (quadratic, cubic).
pub fn coupling_magnitudes(model: &PanelModel) -> Result<(f64, f64)> {
    let case = &model.case;
    let basis = choose_basis(model, case.modes.count, case.modes.selection)?;
    crate::modal::coupling_magnitudes_in(model, &basis)
}

/// The linear part of the reduced model (no cubic tensor): for flutter boundaries with many
/// modes, e.g. the converged lambda_cr.
pub fn reduce_linear(
    model: &PanelModel,
    count: usize,
    selection: ModeSelection,
) -> Result<ModalModel> {
    let basis = choose_basis(model, count, selection)?;
    reduce_basis(model, basis, false)
}

/// Builds the reduced model from the full one (physics.md section 4).
pub fn reduce(model: &PanelModel) -> Result<ModalModel> {
    let case = &model.case;
    let basis = choose_basis(model, case.modes.count, case.modes.selection)?;
    reduce_basis(model, basis, true)
}
