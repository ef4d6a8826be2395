//! Modal reduction (physics.md section 4, the note's Eq. 12) in a given basis (chosen by
//! `crate::basis`): the linear modal matrices in tau units and the cubic modal
//! stiffness tensor from in-plane condensation.
//!
//! Coordinates: modes are normalised so that phi^T M phi = rho h a b (the bare panel mass) and
//! the modal coordinates are eta = q / h, so w/h = sum eta_i phi_i and eta is of order one in a
//! limit cycle. The equations, divided by rho h a b omega0^2, read (in tau = omega0 t)
//! eta'' + sqrt(lambda c_a) G eta' + (Omega^2 + T0 K_G + lambda K_A) eta + f(eta) = T0 f_T + b V.

use nalgebra::{DMatrix, DVector, Vector3};

use crate::error::{PanelError, Result};
use crate::fem::{Shape, NB};
use crate::model::PanelModel;
use crate::pair_product::PairProduct;

/// A selected mode: its frequency and its dominant half-wave numbers.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ModeInfo {
    pub frequency_hz: f64,
    pub omega_over_omega0: f64,
    pub streamwise_half_waves: usize,
    pub spanwise_half_waves: usize,
}

/// The cubic modal force f_k = 2 sum C_(ks)(it) eta_s eta_i eta_t and its tangent, with C stored
/// over unordered index pairs (for the force) and densely over (k, s, j, t) (for the tangent).
#[derive(Debug, Clone)]
pub struct CubicTensor {
    pub n: usize,
    /// Pair index of (i, j), symmetric.
    pair: Vec<usize>,
    pair_count: usize,
    /// C over pairs, pair_count x pair_count, row-major, in tau units.
    c: Vec<f64>,
    /// C again, laid out for g = C x at its size.
    product: PairProduct,
    /// E[p][j][t] = C_(p)(jt), pair_count x N x N entries.
    by_pair: Vec<f64>,
    /// Quadratic terms of a lay-up with bending-stretching coupling: G[r][p], N x pair_count,
    /// with the energy U3 = sum_r eta_r sum_p G_rp x_p (empty: none).
    pub quadratic: Vec<f64>,
}

/// Scratch space for force and tangent evaluation, so the time loop allocates nothing.
#[derive(Debug, Clone)]
pub struct CubicWork {
    /// x_p = multiplicity * eta_i eta_j, zero past the pairs (to a whole number of tiles)
    x: Vec<f64>,
    /// q_p = sum_r eta_r G_rp (quadratic terms only)
    q: Vec<f64>,
    /// g_p = sum_p' C_pp' x_p' (zero past the pairs)
    g: Vec<f64>,
    /// y_(p, j) = sum_t C_(p)(jt) eta_t
    y: Vec<f64>,
}

impl CubicTensor {
    /// `pair` and the pairs' order as `pair_indexing` gives them (`fill_g` relies on it); `np`
    /// pairs.
    fn new(n: usize, pair: Vec<usize>, np: usize, c: Vec<f64>) -> CubicTensor {
        let mut by_pair = vec![0.0; np * n * n];
        for p in 0..np {
            for j in 0..n {
                for t in 0..n {
                    by_pair[(p * n + j) * n + t] = c[p * np + pair[j * n + t]];
                }
            }
        }
        let product = PairProduct::new(&c, np);
        CubicTensor {
            n,
            pair,
            pair_count: np,
            c,
            product,
            by_pair,
            quadratic: Vec::new(),
        }
    }

    /// The tensor of a model without cubic terms (linear analyses only).
    pub fn zero(n: usize) -> CubicTensor {
        let (pair, pairs) = pair_indexing(n);
        let np = pairs.len();
        CubicTensor::new(n, pair, np, vec![0.0; np * np])
    }

    pub fn pair_index(&self, i: usize, j: usize) -> usize {
        self.pair[i * self.n + j]
    }

    /// Multiply-adds of one pair product g = C x, (N(N+1)/2)^2: most of a force's arithmetic.
    pub fn pair_product_multiply_adds(&self) -> u64 {
        (self.pair_count * self.pair_count) as u64
    }

    pub fn coefficient(&self, p: usize, q: usize) -> f64 {
        self.c[p * self.pair_count + q]
    }

    pub fn work(&self) -> CubicWork {
        CubicWork {
            x: vec![0.0; PairProduct::padded_len(self.pair_count)],
            q: vec![0.0; self.pair_count],
            g: vec![0.0; PairProduct::padded_len(self.pair_count)],
            y: vec![0.0; self.pair_count * self.n],
        }
    }

    /// x_p = multiplicity * eta_i eta_j over the pairs (i <= j, row by row, as `pair_indexing`
    /// numbers them), then g = C x. Each x_p is (m eta_i) eta_j, m = 1 on the diagonal (where
    /// it is eta_i eta_i exactly) and 2 off it.
    fn fill_g(&self, eta: &[f64], work: &mut CubicWork) {
        let eta = &eta[..self.n];
        let mut rest = &mut work.x[..self.pair_count];
        for (i, &ei) in eta.iter().enumerate() {
            let (run, tail) = rest.split_at_mut(eta.len() - i);
            rest = tail;
            run[0] = ei * ei;
            let twice = 2.0 * ei;
            for (x, &ej) in run[1..].iter_mut().zip(&eta[i + 1..]) {
                *x = twice * ej;
            }
        }
        self.product.apply(&work.x, self.pair_count, &mut work.g);
    }

    /// force[k] = 2 sum_s g_(ks) eta_s, g_(ks) = sum_(it) C_(ks)(it) eta_i eta_t, plus the
    /// quadratic force dU3/d eta_k = sum_p G_kp x_p + 2 sum_j eta_j q_(kj) when there is one.
    pub fn force(&self, eta: &[f64], force: &mut [f64], work: &mut CubicWork) {
        let n = self.n;
        if !self.cubic_force_fixed(eta, force, work) {
            self.fill_g(eta, work);
            for k in 0..n {
                let row = &self.pair[k * n..(k + 1) * n];
                force[k] = 2.0
                    * row
                        .iter()
                        .zip(eta)
                        .map(|(&p, e)| work.g[p] * e)
                        .sum::<f64>();
            }
        }
        if self.quadratic.is_empty() {
            return;
        }
        self.fill_q(eta, work);
        let np = self.pair_count;
        for k in 0..n {
            let gk = &self.quadratic[k * np..(k + 1) * np];
            let mut f = gk.iter().zip(&work.x).map(|(g, x)| g * x).sum::<f64>();
            let row = &self.pair[k * n..(k + 1) * n];
            f += 2.0
                * row
                    .iter()
                    .zip(eta)
                    .map(|(&p, e)| work.q[p] * e)
                    .sum::<f64>();
            force[k] += f;
        }
    }

    /// The cubic part of `force` (x, g and f_k = 2 sum_s g_(ks) eta_s) for the basis sizes the
    /// program runs most, in one function that knows N, the pairs and the slabs' width at
    /// compile time (constant loops, values in registers) and, where the CPU has them, uses
    /// AVX2 and FMA throughout. It forms the same sums in the same order as `fill_g` and the
    /// gathered contraction, so the same bits. False (nothing written) for other sizes.
    fn cubic_force_fixed(&self, eta: &[f64], force: &mut [f64], work: &mut CubicWork) -> bool {
        let Some((basis, slabs)) = self.small_basis() else {
            return false;
        };
        // The kernels read and write exactly these lengths; scratch of another tensor takes
        // the general path (which checks every index).
        let (n, _, padded, _) = basis.sizes();
        if eta.len() < n || force.len() < n || work.x.len() < padded || work.g.len() < padded {
            return false;
        }
        let (x, g) = (&mut work.x, &mut work.g);
        match basis {
            SmallBasis::Six => small_force::<6, 21, 24, 24>(slabs, eta, force, x, g),
            SmallBasis::SixNarrow => small_force::<6, 21, 24, 8>(slabs, eta, force, x, g),
            SmallBasis::Eight => small_force::<8, 36, 48, 16>(slabs, eta, force, x, g),
            SmallBasis::Twelve => small_force::<12, 78, 80, 16>(slabs, eta, force, x, g),
            SmallBasis::Sixteen => small_force::<16, 136, 144, 16>(slabs, eta, force, x, g),
        }
        true
    }

    /// The small basis whose kernels this tensor's cubic part can take, with C's slabs: where
    /// N has kernels of its own and C is stored in slabs of the width and length they read.
    /// Not inlined: where RK4's whole step saw the slabs' length, its 6-mode code made 1 055
    /// accesses to the stack against 295, and the note basis's scan took 1.7 times as long.
    #[inline(never)]
    pub(crate) fn small_basis(&self) -> Option<(SmallBasis, &[f64])> {
        let (slabs, lanes) = self.product.slabs()?;
        let basis = match (self.n, lanes) {
            (6, 24) => SmallBasis::Six,
            (6, 8) => SmallBasis::SixNarrow,
            (8, 16) => SmallBasis::Eight,
            (12, 16) => SmallBasis::Twelve,
            (16, 16) => SmallBasis::Sixteen,
            _ => return None,
        };
        let (_, pairs, padded, _) = basis.sizes();
        (self.pair_count == pairs && slabs.len() == pairs * padded).then_some((basis, slabs))
    }

    /// q_p = sum_r eta_r G_rp.
    fn fill_q(&self, eta: &[f64], work: &mut CubicWork) {
        let np = self.pair_count;
        work.q.iter_mut().for_each(|v| *v = 0.0);
        for (r, e) in eta.iter().enumerate().take(self.n) {
            let gr = &self.quadratic[r * np..(r + 1) * np];
            for (q, g) in work.q.iter_mut().zip(gr) {
                *q += e * g;
            }
        }
    }

    /// Force and tangent d f_k / d eta_j = 2 g_(kj) + 4 sum_s eta_s y_((ks), j), row-major.
    pub fn force_and_tangent(
        &self,
        eta: &[f64],
        force: &mut [f64],
        tangent: &mut [f64],
        work: &mut CubicWork,
    ) {
        self.force(eta, force, work);
        let n = self.n;
        let eta = &eta[..n];
        for (row, yv) in self.by_pair.chunks_exact(n).zip(work.y.iter_mut()) {
            let mut acc = 0.0;
            for t in 0..n {
                acc += row[t] * eta[t];
            }
            *yv = acc;
        }
        for k in 0..n {
            let pk = &self.pair[k * n..(k + 1) * n];
            for j in 0..n {
                let mut acc = 0.0;
                for s in 0..n {
                    acc += eta[s] * work.y[pk[s] * n + j];
                }
                tangent[k * n + j] = 2.0 * work.g[pk[j]] + 4.0 * acc;
            }
        }
        if self.quadratic.is_empty() {
            return;
        }
        // d f2_k / d eta_l = 2 sum_j (G_k,(lj) + G_l,(kj)) eta_j + 2 q_(kl); `force` filled q.
        let np = self.pair_count;
        for k in 0..n {
            let pk = &self.pair[k * n..(k + 1) * n];
            let gk = &self.quadratic[k * np..(k + 1) * np];
            for l in 0..n {
                let pl = &self.pair[l * n..(l + 1) * n];
                let gl = &self.quadratic[l * np..(l + 1) * np];
                let mut acc = 0.0;
                for j in 0..n {
                    acc += (gk[pl[j]] + gl[pk[j]]) * eta[j];
                }
                tangent[k * n + l] += 2.0 * acc + 2.0 * work.q[pk[l]];
            }
        }
    }

    /// Strain energy of the nonlinear force: U4 = 1/4 eta . f_cubic(eta) plus, with coupling,
    /// U3 = sum_p q_p x_p.
    pub fn energy(&self, eta: &[f64], work: &mut CubicWork) -> f64 {
        self.fill_g(eta, work);
        // U = 1/2 sum_p x_p g_p (each unordered pair counted with its multiplicity).
        let quartic = 0.5 * work.x.iter().zip(&work.g).map(|(x, g)| x * g).sum::<f64>();
        if self.quadratic.is_empty() {
            return quartic;
        }
        self.fill_q(eta, work);
        quartic + work.q.iter().zip(&work.x).map(|(q, x)| q * x).sum::<f64>()
    }
}

/// The reduced model: everything a simulation or a controller needs, in tau units.
#[derive(Debug, Clone)]
pub struct ModalModel {
    pub n: usize,
    pub modes: Vec<ModeInfo>,
    /// Omega_i^2 / omega0^2 (the diagonal of `k0`).
    pub omega2: DVector<f64>,
    /// Phi^T K_b Phi / (rho h a b omega0^2): diagonal, except inside a cluster of coinciding
    /// frequencies rotated to pure half-waves, where it keeps the small coupling the
    /// finite-element model has there.
    pub k0: DMatrix<f64>,
    /// Phi^T K_G Phi for T0 = 1 C.
    pub kg: DMatrix<f64>,
    /// Phi^T K_A Phi D110/a^3 for lambda = 1.
    pub ka: DMatrix<f64>,
    /// Geometric stiffness of each channel's in-plane actuation per volt (one-face PZT):
    /// eta'' + ... + sum_c V_c kgv[c] eta; empty when the actuators push no in-plane force.
    pub kgv: Vec<DMatrix<f64>>,
    /// Phi^T (rho h G) Phi / (rho h a b), the damping matrix for g_a = 1.
    pub g: DMatrix<f64>,
    /// Modal load per volt, N x m: column c is the load of channel c at 1 V.
    pub input: DMatrix<f64>,
    /// Modal thermal load for T0 = 1 C.
    pub thermal: DVector<f64>,
    pub cubic: CubicTensor,
    /// w/h at the observation point is observation . eta.
    pub observation: DVector<f64>,
    /// What each sensor of `[[sensors]]` reads per unit eta, p x N (w/h or strain).
    pub sensors: DMatrix<f64>,
    /// Standard deviation of each sensor's readings (same units as its row of `sensors`).
    pub sensor_noise: Vec<f64>,
    /// Mode shapes over all bending dofs (w in units of h per unit eta).
    pub shapes: Vec<Vec<f64>>,
    pub omega0: f64,
    pub ca: f64,
}

impl ModalModel {
    /// The model a controller is designed on when its designer's bending stiffness and
    /// actuator gain are off by the given factors (lambda and T0 are applied at design time).
    pub fn with_design_error(&self, error: &crate::case::DesignError) -> ModalModel {
        let mut m = self.clone();
        m.k0 *= error.stiffness;
        m.omega2 *= error.stiffness;
        m.input *= error.actuator_gain;
        for k in &mut m.kgv {
            *k *= error.actuator_gain;
        }
        m
    }

    /// K~(lambda, T0) = Omega^2 + T0 K_G + lambda K_A (tau units).
    pub fn stiffness(&self, lambda: f64, t0: f64) -> DMatrix<f64> {
        &self.k0 + &self.kg * t0 + &self.ka * lambda
    }

    /// C~(lambda) = sqrt(lambda c_a) G.
    pub fn damping(&self, lambda: f64) -> DMatrix<f64> {
        &self.g * (lambda.max(0.0) * self.ca).sqrt()
    }

    /// The same model with the aerodynamic damping coefficient `ca` (nothing else depends on
    /// it, so no rebuild is needed).
    pub fn with_aero_damping(&self, ca: f64) -> ModalModel {
        ModalModel { ca, ..self.clone() }
    }

    /// The first-order system matrix of the linear model, state [eta, eta'].
    pub fn state_matrix(&self, lambda: f64, t0: f64) -> DMatrix<f64> {
        first_order_matrix(&self.stiffness(lambda, t0), &self.damping(lambda))
    }

    /// Number of actuator channels (columns of the modal input).
    pub fn channels(&self) -> usize {
        self.input.ncols()
    }

    /// sigma_max / sigma_min of the modal input (infinite when it loses rank, 0 columns: NaN).
    pub fn input_condition_number(&self) -> f64 {
        if self.input.ncols() == 0 {
            return f64::NAN;
        }
        let Some(svd) = self.input.clone().try_svd(false, false, 1e-14, 1000) else {
            return f64::INFINITY;
        };
        let s = &svd.singular_values;
        let max = s.iter().copied().fold(0.0, f64::max);
        let min = s.iter().copied().fold(f64::INFINITY, f64::min);
        if min > 0.0 {
            max / min
        } else {
            f64::INFINITY
        }
    }

    /// w/h anywhere on the plate for the modal coordinates eta.
    pub fn deflection_over_h(&self, model: &PanelModel, eta: &[f64], x: f64, y: f64) -> f64 {
        eta.iter()
            .zip(&self.shapes)
            .map(|(e, s)| e * model.deflection_at(s, x, y))
            .sum()
    }
}

/// [[0, I], [-K, -C]]: eta'' + C eta' + K eta = 0 as a first-order system in [eta, eta'].
pub fn first_order_matrix(k: &DMatrix<f64>, c: &DMatrix<f64>) -> DMatrix<f64> {
    let n = k.nrows();
    let mut a = DMatrix::zeros(2 * n, 2 * n);
    for i in 0..n {
        a[(i, n + i)] = 1.0;
        for j in 0..n {
            a[(n + i, j)] = -k[(i, j)];
            a[(n + i, n + j)] = -c[(i, j)];
        }
    }
    a
}

/// One mode of the modal basis: its shape (mass-normalised), Rayleigh frequency, dominant
/// half-waves, and which eigenpairs of the spectrum it combines (a mode rotated inside a
/// cluster of coinciding frequencies is a combination of several).
#[derive(Debug, Clone)]
pub struct BasisMode {
    pub mode: crate::model::VibrationMode,
    pub half_waves: (usize, usize),
    /// (index into the spectrum, coefficient): shape = sum c phi_index.
    pub composition: Vec<(usize, f64)>,
}

/// The computed spectrum (rad/s) and the basis chosen from it.
#[derive(Debug, Clone)]
pub struct Basis {
    pub spectrum: Vec<f64>,
    pub modes: Vec<BasisMode>,
    /// The flutter boundary of the lowest-modes reference a selection by participation was
    /// chosen from (None for the other selections): (modes, lambda_cr).
    pub reference_boundary: Option<(usize, Option<f64>)>,
}

impl Basis {
    /// Phi^T K_b Phi / (rho h a b omega0^2), exact for rotated clusters (off-diagonal there).
    pub fn structural_stiffness(&self, omega0: f64) -> DMatrix<f64> {
        let n = self.modes.len();
        DMatrix::from_fn(n, n, |r, s| {
            let mut k = 0.0;
            for &(i, ci) in &self.modes[r].composition {
                for &(j, cj) in &self.modes[s].composition {
                    if i == j {
                        k += ci * cj * (self.spectrum[i] / omega0).powi(2);
                    }
                }
            }
            k
        })
    }
}

/// Values and slopes of the basis at every quadrature point of every element.
struct BasisAtQuad {
    /// [element][quad point][mode] of (w, w_x, w_y) and the curvature (-w_xx, -w_yy, -2 w_xy)
    w: Vec<f64>,
    wx: Vec<f64>,
    wy: Vec<f64>,
    curvature: Vec<Vector3<f64>>,
    nq: usize,
    n: usize,
}

impl BasisAtQuad {
    fn new(model: &PanelModel, shapes: &[Vec<f64>]) -> Self {
        let n = shapes.len();
        let nq = model.quad.len();
        let ne = model.mesh.element_count();
        let mut w = vec![0.0; ne * nq * n];
        let mut wx = w.clone();
        let mut wy = w.clone();
        let mut curvature = vec![Vector3::zeros(); ne * nq * n];
        for e in 0..ne {
            let dofs = model.mesh.bending_dofs(e);
            for (g, q) in model.quad.iter().enumerate() {
                for (r, s) in shapes.iter().enumerate() {
                    let (mut a, mut b, mut c) = (0.0, 0.0, 0.0);
                    let mut kappa = Vector3::zeros();
                    for i in 0..NB {
                        let v = s[dofs[i]];
                        a += q.shape.n[i] * v;
                        b += q.shape.nx[i] * v;
                        c += q.shape.ny[i] * v;
                        kappa +=
                            Vector3::new(-q.shape.nxx[i], -q.shape.nyy[i], -2.0 * q.shape.nxy[i])
                                * v;
                    }
                    let k = (e * nq + g) * n + r;
                    w[k] = a;
                    wx[k] = b;
                    wy[k] = c;
                    curvature[k] = kappa;
                }
            }
        }
        BasisAtQuad {
            w,
            wx,
            wy,
            curvature,
            nq,
            n,
        }
    }

    fn at(&self, e: usize, g: usize) -> usize {
        (e * self.nq + g) * self.n
    }
}

/// Largest |G_rp| of the quadratic modal terms of the case's basis, computed whether or not
/// the lay-up has coupling (a symmetric lay-up must give zero), with the largest cubic
/// coefficient for scale: (quadratic, cubic), in `basis`.
pub fn coupling_magnitudes_in(model: &PanelModel, basis: &Basis) -> Result<(f64, f64)> {
    let case = &model.case;
    let h = case.plate.h;
    let shapes_m: Vec<Vec<f64>> = basis
        .modes
        .iter()
        .map(|m| m.mode.shape.iter().map(|v| v * h).collect())
        .collect();
    let scale =
        1.0 / (model.rho_h * case.plate.a * case.plate.b * h * h * model.omega0 * model.omega0);
    let at_quad = BasisAtQuad::new(model, &shapes_m);
    let coupling = bending_stretching(model, &at_quad, scale, true)?;
    let cubic = cubic_tensor(model, &at_quad, scale)?;
    let largest_cubic = cubic.c.iter().fold(0.0, |a: f64, c| a.max(c.abs()));
    Ok((
        coupling
            .quadratic
            .iter()
            .fold(0.0, |a: f64, g| a.max(g.abs())),
        largest_cubic,
    ))
}

/// The modal matrices of `basis`; the cubic tensor only `with_cubic` (else zero).
pub fn reduce_basis(model: &PanelModel, basis: Basis, with_cubic: bool) -> Result<ModalModel> {
    let case = &model.case;
    let k0 = basis.structural_stiffness(model.omega0);
    let selected: Vec<(crate::model::VibrationMode, (usize, usize))> = basis
        .modes
        .into_iter()
        .map(|m| (m.mode, m.half_waves))
        .collect();
    let n = selected.len();
    let h = case.plate.h;
    let reference_mass = model.rho_h * case.plate.a * case.plate.b;
    let omega0 = model.omega0;
    let w0sq = omega0 * omega0;
    // eta = q/h: shapes scaled to w per unit eta, in metres; the modal mass is m_ref h^2.
    let shapes_m: Vec<Vec<f64>> = selected
        .iter()
        .map(|(m, _)| m.shape.iter().map(|v| v * h).collect())
        .collect();
    let modes: Vec<ModeInfo> = selected
        .iter()
        .map(|(m, (mh, nh))| ModeInfo {
            frequency_hz: m.omega / (2.0 * std::f64::consts::PI),
            omega_over_omega0: m.omega / omega0,
            streamwise_half_waves: *mh,
            spanwise_half_waves: *nh,
        })
        .collect();
    let scale = 1.0 / (reference_mass * h * h * w0sq);

    let basis = BasisAtQuad::new(model, &shapes_m);
    let ne = model.mesh.element_count();
    let mut kg = DMatrix::zeros(n, n);
    let mut ka = DMatrix::zeros(n, n);
    let mut g = DMatrix::zeros(n, n);
    for e in 0..ne {
        for (gi, q) in model.quad.iter().enumerate() {
            let at = basis.at(e, gi);
            let n0 = model.prestress_per_t0[e * model.quad.len() + gi];
            for r in 0..n {
                for s in 0..n {
                    let (wr, wxr, wyr) = (basis.w[at + r], basis.wx[at + r], basis.wy[at + r]);
                    let (ws, wxs, wys) = (basis.w[at + s], basis.wx[at + s], basis.wy[at + s]);
                    kg[(r, s)] += q.weight
                        * (n0[0] * wxr * wxs + n0[1] * wyr * wys + n0[2] * (wxr * wys + wyr * wxs));
                    ka[(r, s)] += q.weight * wr * wxs;
                    g[(r, s)] += q.weight * wr * ws;
                }
            }
        }
    }
    let a3 = case.plate.a.powi(3);
    let kg = kg * scale;
    let ka = ka * (model.d110 / a3) * scale;
    // Piston-theory damping g_a D110/(omega0 a^4) w_t = g_a rho h omega0 w_t, and d/dt = omega0 d/dtau.
    let g = g * (model.rho_h * omega0 * omega0 * scale);
    let channels = model.piezo_load.len();
    let mut input = DMatrix::from_fn(n, channels, |i, c| {
        dot(&shapes_m[i], &model.piezo_load[c]) * scale
    });
    // One-face PZT: the moment of its in-plane strain (through B) and its prestress.
    let mut kgv = Vec::new();
    for (c, prestress) in model.piezo_prestress_per_volt.iter().enumerate() {
        let strain = &model.piezo_membrane_strain_per_volt[c];
        let mut k = DMatrix::zeros(n, n);
        for e in 0..ne {
            let lam = model.laminate(e);
            for (gi, q) in model.quad.iter().enumerate() {
                let at = basis.at(e, gi);
                let np0 = prestress[e * model.quad.len() + gi];
                let moment = lam.b * strain[e * model.quad.len() + gi];
                for r in 0..n {
                    input[(r, c)] -= q.weight * basis.curvature[at + r].dot(&moment) * scale;
                    let (wxr, wyr) = (basis.wx[at + r], basis.wy[at + r]);
                    for s in 0..n {
                        let (wxs, wys) = (basis.wx[at + s], basis.wy[at + s]);
                        k[(r, s)] += q.weight
                            * (np0[0] * wxr * wxs
                                + np0[1] * wyr * wys
                                + np0[2] * (wxr * wys + wyr * wxs));
                    }
                }
            }
        }
        kgv.push(k * scale);
    }
    let mut thermal = DVector::from_iterator(
        n,
        shapes_m.iter().map(|s| dot(s, &model.thermal_load) * scale),
    );
    // Bending-stretching coupling (B != 0): a softer linear stiffness, the thermal membrane
    // strain's moment, and the quadratic modal force (all zero for a symmetric lay-up).
    let coupling = bending_stretching(model, &basis, scale, false)?;
    let k0 = k0 + &coupling.stiffness;
    let omega2 = k0.diagonal();
    // With coupling the basis modes' frequencies are their Rayleigh quotients on k0.
    let modes: Vec<ModeInfo> = modes
        .into_iter()
        .zip(omega2.iter())
        .map(|(m, w2)| {
            let w = w2.max(0.0).sqrt();
            ModeInfo {
                frequency_hz: w * omega0 / (2.0 * std::f64::consts::PI),
                omega_over_omega0: w,
                ..m
            }
        })
        .collect();
    thermal += &coupling.thermal;
    let mut cubic = if with_cubic {
        cubic_tensor(model, &basis, scale)?
    } else {
        CubicTensor::zero(n)
    };
    if with_cubic {
        cubic.quadratic = coupling.quadratic;
    }
    let (xo, yo) = (
        case.observation.x_over_a * case.plate.a,
        case.observation.y_over_b * case.plate.b,
    );
    let observation = DVector::from_iterator(
        n,
        selected
            .iter()
            .map(|(m, _)| model.deflection_at(&m.shape, xo, yo)),
    );
    let shapes: Vec<Vec<f64>> = selected.into_iter().map(|(m, _)| m.shape).collect();
    Ok(ModalModel {
        n,
        modes,
        omega2,
        k0,
        kg,
        ka,
        kgv,
        g,
        input,
        thermal,
        cubic,
        observation,
        sensors: crate::sensing::measurement_matrix(model, &shapes),
        sensor_noise: case.sensors.iter().map(|s| s.noise()).collect(),
        shapes,
        omega0,
        ca: case.aero.ca,
    })
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// What bending-stretching coupling (B != 0) adds to the modal model, in tau units.
struct Coupling {
    /// int e_L,r^T B kappa_s: the in-plane response to bending softens the linear stiffness.
    stiffness: DMatrix<f64>,
    /// -int kappa_r^T B eps0 per degree: the moment of the thermal membrane strain.
    thermal: DVector<f64>,
    /// G[r][p] = int e_p^T N_L,r, with N_L,r = A e_L,r + B kappa_r the membrane force of mode r
    /// and e_p the nonlinear strain of pair p: U3 = int e_nl^T N_L.
    quadratic: Vec<f64>,
}

/// The in-plane condensation of the linear coupling: for each mode, K_m u_L,r =
/// -int B_m^T B kappa_r and e_L,r = B_m u_L,r. With the equilibrium of u_L the condensed
/// energy's order-2 part is 1/2 int (kappa^T D kappa + e_L^T B kappa), its order-3 part
/// int e_nl^T (A e_L + B kappa) (the in-plane solution of the nonlinear strain drops out), and
/// the order-4 part the cubic tensor's.
fn bending_stretching(
    model: &PanelModel,
    basis: &BasisAtQuad,
    scale: f64,
    even_if_symmetric: bool,
) -> Result<Coupling> {
    let n = basis.n;
    let ne = model.mesh.element_count();
    let nq = model.quad.len();
    let map = &model.inplane_map;
    let (_, pairs) = pair_indexing(n);
    let np = pairs.len();
    let mut stiffness = DMatrix::zeros(n, n);
    let mut thermal = DVector::zeros(n);
    let mut quadratic = vec![0.0; n * np];
    if !model.has_coupling() && !even_if_symmetric {
        return Ok(Coupling {
            stiffness,
            thermal,
            quadratic: Vec::new(),
        });
    }
    let mut e_linear = vec![Vector3::zeros(); n * ne * nq];
    let mut rhs_full = vec![0.0; map.full_count()];
    for r in 0..n {
        rhs_full.iter_mut().for_each(|v| *v = 0.0);
        for e in 0..ne {
            let lam = model.laminate(e);
            let dofs = model.mesh.inplane_dofs(e);
            for (g, q) in model.quad.iter().enumerate() {
                let moment_force = lam.b * basis.curvature[basis.at(e, g) + r] * q.weight;
                for (i, &d) in dofs.iter().enumerate() {
                    rhs_full[d] -= membrane_row_dot(&q.shape, i, &moment_force);
                }
            }
        }
        let response = membrane_strain_response(model, &rhs_full);
        e_linear[r * ne * nq..(r + 1) * ne * nq].copy_from_slice(&response);
    }
    for e in 0..ne {
        let lam = model.laminate(e);
        for (g, q) in model.quad.iter().enumerate() {
            let at = basis.at(e, g);
            let w = q.weight;
            let eps0 = model.membrane_strain_per_t0[e * nq + g];
            // Nonlinear strain of each pair at this point.
            let e_pair: Vec<Vector3<f64>> = pairs
                .iter()
                .map(|&(a, b)| {
                    let (xa, ya, xb, yb) = (
                        basis.wx[at + a],
                        basis.wy[at + a],
                        basis.wx[at + b],
                        basis.wy[at + b],
                    );
                    Vector3::new(0.5 * xa * xb, 0.5 * ya * yb, 0.5 * (xa * yb + ya * xb))
                })
                .collect();
            for r in 0..n {
                let kappa_r = basis.curvature[at + r];
                let el_r = e_linear[(r * ne + e) * nq + g];
                thermal[r] -= w * kappa_r.dot(&(lam.b * eps0));
                for s in 0..n {
                    stiffness[(r, s)] += w * el_r.dot(&(lam.b * basis.curvature[at + s]));
                }
                let n_linear = lam.a * el_r + lam.b * kappa_r;
                for (p, ep) in e_pair.iter().enumerate() {
                    quadratic[r * np + p] += w * ep.dot(&n_linear);
                }
            }
        }
    }
    let stiffness = (&stiffness + stiffness.transpose()) * (0.5 * scale);
    let thermal = thermal * scale;
    quadratic.iter_mut().for_each(|g| *g *= scale);
    if quadratic
        .iter()
        .chain(stiffness.iter())
        .any(|v| !v.is_finite())
    {
        return Err(PanelError::numerical(
            "bending-stretching coupling",
            "non-finite coefficient",
        ));
    }
    Ok(Coupling {
        stiffness,
        thermal,
        quadratic,
    })
}

/// The unordered mode pairs (r <= s) in order, and the pair index of every ordered (i, j).
fn pair_indexing(n: usize) -> (Vec<usize>, Vec<(usize, usize)>) {
    let mut pair = vec![0; n * n];
    let mut pairs = Vec::new();
    for r in 0..n {
        for s in r..n {
            pair[r * n + s] = pairs.len();
            pair[s * n + r] = pairs.len();
            pairs.push((r, s));
        }
    }
    (pair, pairs)
}

/// The basis sizes with kernels of their own, N known to the compiler, with the width of C's
/// slabs: the one list the force (`CubicTensor::cubic_force_fixed`) and RK4's whole step
/// (`simulation::rk4_fixed`) dispatch on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum SmallBasis {
    /// 6 modes, C in one slab 24 entries wide (where the CPU has AVX2 and FMA).
    Six,
    /// 6 modes, C in slabs 8 entries wide (without them).
    SixNarrow,
    Eight,
    Twelve,
    Sixteen,
}

impl SmallBasis {
    /// (N, its N(N+1)/2 pairs, the pairs padded to the slab width, the slab width).
    pub(crate) const fn sizes(self) -> (usize, usize, usize, usize) {
        match self {
            SmallBasis::Six => (6, 21, 24, 24),
            SmallBasis::SixNarrow => (6, 21, 24, 8),
            SmallBasis::Eight => (8, 36, 48, 16),
            SmallBasis::Twelve => (12, 78, 80, 16),
            SmallBasis::Sixteen => (16, 136, 144, 16),
        }
    }
}

/// `CubicTensor::cubic_force_fixed` for N modes, NP = N(N+1)/2 pairs padded to NPAD, slabs
/// LANES wide.
fn small_force<const N: usize, const NP: usize, const NPAD: usize, const LANES: usize>(
    slabs: &[f64],
    eta: &[f64],
    force: &mut [f64],
    x: &mut [f64],
    g: &mut [f64],
) {
    const {
        assert!(
            NP == N * (N + 1) / 2 && NPAD.is_multiple_of(LANES) && NPAD >= NP && NPAD < NP + LANES
        )
    };
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU has the features the function is compiled for (checked above).
            unsafe { small_force_avx2::<N, NP, NPAD, LANES>(slabs, eta, force, x, g) };
            return;
        }
    }
    small_force_portable::<N, NP, NPAD, LANES>(slabs, eta, force, x, g);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn small_force_avx2<
    const N: usize,
    const NP: usize,
    const NPAD: usize,
    const LANES: usize,
>(
    slabs: &[f64],
    eta: &[f64],
    force: &mut [f64],
    x: &mut [f64],
    g: &mut [f64],
) {
    small_force_with::<N, NP, NPAD>(slabs, eta, force, x, g, |slabs, x, g| {
        // SAFETY: this function runs only where the CPU has AVX2 and FMA (`small_force`).
        unsafe { crate::pair_product::slab_product_avx2::<LANES>(slabs, x, g) }
    });
}

/// `small_force_avx2` without fused multiply-adds, for CPUs without AVX2 and FMA.
fn small_force_portable<const N: usize, const NP: usize, const NPAD: usize, const LANES: usize>(
    slabs: &[f64],
    eta: &[f64],
    force: &mut [f64],
    x: &mut [f64],
    g: &mut [f64],
) {
    small_force_with::<N, NP, NPAD>(
        slabs,
        eta,
        force,
        x,
        g,
        crate::pair_product::slab_product_blocked::<false, LANES>,
    );
}

/// The pairs, g = C x by `product` and the contraction, inlined into each caller (the force
/// alone here, and inside the whole RK4 step of `simulation`).
#[inline(always)]
pub(crate) fn small_force_with<const N: usize, const NP: usize, const NPAD: usize>(
    slabs: &[f64],
    eta: &[f64],
    force: &mut [f64],
    x: &mut [f64],
    g: &mut [f64],
    product: impl FnOnce(&[f64], &[f64], &mut [f64]),
) {
    let (Some(slabs), Some(x), Some(g)) =
        (slabs.get(..NP * NPAD), x.get_mut(..NP), g.get_mut(..NPAD))
    else {
        return;
    };
    fill_pairs::<N>(eta, x);
    product(slabs, x, g);
    contract::<N>(g, eta, force);
}

/// `CubicTensor::fill_g`'s x_p with N known to the compiler (the same products).
#[inline(always)]
fn fill_pairs<const N: usize>(eta: &[f64], x: &mut [f64]) {
    let (Some(eta), Some(x)) = (eta.first_chunk::<N>(), x.get_mut(..N * (N + 1) / 2)) else {
        return;
    };
    let mut p = 0;
    for i in 0..N {
        x[p] = eta[i] * eta[i];
        p += 1;
        let twice = 2.0 * eta[i];
        for &ej in &eta[i + 1..] {
            x[p] = twice * ej;
            p += 1;
        }
    }
}

/// f_k = 2 sum_s g_(ks) eta_s with N known to the compiler: g over ordered pairs in
/// registers, every k's sum over s = 0..N in order from -0.0, the same sums `Iterator::sum`
/// forms over the pair index in `CubicTensor::force`, so the same bits.
#[inline(always)]
fn contract<const N: usize>(g: &[f64], eta: &[f64], force: &mut [f64]) {
    let (Some(g), Some(eta), Some(force)) = (
        g.get(..N * (N + 1) / 2),
        eta.first_chunk::<N>(),
        force.first_chunk_mut::<N>(),
    ) else {
        return;
    };
    let mut square = [[0.0f64; N]; N];
    let mut p = 0;
    for i in 0..N {
        for j in i..N {
            square[i][j] = g[p];
            square[j][i] = g[p];
            p += 1;
        }
    }
    let mut acc = [-0.0f64; N];
    // square is symmetric: its row s is its column s.
    for (row, &es) in square.iter().zip(eta) {
        for (a, &gks) in acc.iter_mut().zip(row) {
            *a += gks * es;
        }
    }
    for (f, a) in force.iter_mut().zip(acc) {
        *f = 2.0 * a;
    }
}

/// In-plane condensation and the cubic tensor C_(rs)(it) = int eps_rs^T A eps_it.
fn cubic_tensor(model: &PanelModel, basis: &BasisAtQuad, scale: f64) -> Result<CubicTensor> {
    let n = basis.n;
    let (pair, pairs) = pair_indexing(n);
    let np = pairs.len();
    let ne = model.mesh.element_count();
    let nq = model.quad.len();
    let map = &model.inplane_map;
    // eps_rs at every quadrature point: [pair][element][quad] -> Vector3
    let mut eps = vec![Vector3::zeros(); np * ne * nq];
    let mut rhs_full = vec![0.0; map.full_count()];
    for (p, &(r, s)) in pairs.iter().enumerate() {
        rhs_full.iter_mut().for_each(|v| *v = 0.0);
        for e in 0..ne {
            let a = model.laminate(e).a;
            let dofs = model.mesh.inplane_dofs(e);
            for (g, q) in model.quad.iter().enumerate() {
                let k = basis.at(e, g);
                let (xr, yr, xs, ys) = (
                    basis.wx[k + r],
                    basis.wy[k + r],
                    basis.wx[k + s],
                    basis.wy[k + s],
                );
                let e_rs = Vector3::new(0.5 * xr * xs, 0.5 * yr * ys, 0.5 * (xr * ys + yr * xs));
                eps[(p * ne + e) * nq + g] = e_rs;
                let stress = a * e_rs * q.weight;
                for (i, &d) in dofs.iter().enumerate() {
                    rhs_full[d] -= membrane_row_dot(&q.shape, i, &stress);
                }
            }
        }
        let response = membrane_strain_response(model, &rhs_full);
        for (e, r) in eps[p * ne * nq..(p + 1) * ne * nq]
            .iter_mut()
            .zip(&response)
        {
            *e += r;
        }
    }
    // Energy is in J for eta = 1; C then scales by 1/(m_ref h^2 omega0^2).
    let mut c = vec![0.0; np * np];
    for e in 0..ne {
        let a = model.laminate(e).a;
        for (g, q) in model.quad.iter().enumerate() {
            for p in 0..np {
                let sp = a * eps[(p * ne + e) * nq + g] * q.weight;
                for pp in 0..=p {
                    c[p * np + pp] += sp.dot(&eps[(pp * ne + e) * nq + g]);
                }
            }
        }
    }
    for p in 0..np {
        for pp in 0..=p {
            let v = c[p * np + pp] * scale;
            c[p * np + pp] = v;
            c[pp * np + p] = v;
        }
    }
    if c.iter().any(|v| !v.is_finite()) {
        return Err(PanelError::numerical(
            "cubic modal tensor",
            "non-finite coefficient",
        ));
    }
    Ok(CubicTensor::new(n, pair, pairs.len(), c))
}

/// Solves K_m u = load (over all in-plane dofs) and returns the membrane strain B_m u at every
/// element's quadrature points, [element][quad point].
fn membrane_strain_response(model: &PanelModel, load: &[f64]) -> Vec<Vector3<f64>> {
    let map = &model.inplane_map;
    let mut u = map.to_free(load);
    model.k_membrane_factor.solve_in_place(&mut u);
    let u = map.to_full(&u);
    let mut out = Vec::with_capacity(model.mesh.element_count() * model.quad.len());
    for e in 0..model.mesh.element_count() {
        let dofs = model.mesh.inplane_dofs(e);
        for q in &model.quad {
            let mut em = Vector3::zeros();
            for (i, &d) in dofs.iter().enumerate() {
                em += membrane_row_vec(&q.shape, i) * u[d];
            }
            out.push(em);
        }
    }
    out
}

fn membrane_row_vec(sh: &Shape, d: usize) -> Vector3<f64> {
    let (l, c) = (d / 2, d % 2);
    if c == 0 {
        Vector3::new(sh.mx[l], 0.0, sh.my[l])
    } else {
        Vector3::new(0.0, sh.my[l], sh.mx[l])
    }
}

fn membrane_row_dot(sh: &Shape, d: usize, v: &Vector3<f64>) -> f64 {
    membrane_row_vec(sh, d).dot(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The force as it was computed before the small-basis kernels: x_p = (m eta_i) eta_j over
    /// `pair_indexing`'s pairs, g = C x, and f_k = 2 sum_s g_(ks) eta_s gathered through the
    /// pair index and summed by `Iterator::sum`.
    fn reference_force(cubic: &CubicTensor, eta: &[f64]) -> Vec<f64> {
        let n = cubic.n;
        let (pair, pairs) = pair_indexing(n);
        let mut x = vec![0.0; PairProduct::padded_len(pairs.len())];
        for (x, &(i, j)) in x.iter_mut().zip(&pairs) {
            let m = if i == j { 1.0 } else { 2.0 };
            *x = m * eta[i] * eta[j];
        }
        let mut g = vec![0.0; x.len()];
        cubic.product.apply(&x, pairs.len(), &mut g);
        (0..n)
            .map(|k| {
                2.0 * pair[k * n..(k + 1) * n]
                    .iter()
                    .zip(eta)
                    .map(|(&p, e)| g[p] * e)
                    .sum::<f64>()
            })
            .collect()
    }

    /// The kernels for 6, 8, 12 and 16 modes and the general path give the reference's bits
    /// for every entry of the force, so no trajectory changes (sizes around them too).
    #[test]
    fn the_small_basis_force_gives_the_same_bits() {
        for n in [1, 3, 5, 6, 7, 8, 9, 12, 16, 17, 20] {
            let (pair, pairs) = pair_indexing(n);
            let np = pairs.len();
            let c: Vec<f64> = (0..np * np)
                .map(|k| {
                    let (p, q) = (k / np, k % np);
                    ((0.7 + (p * q) as f64).sin() + (p + q) as f64 * 0.01) * 1e3
                })
                .collect();
            let cubic = CubicTensor::new(n, pair, np, c);
            let mut work = cubic.work();
            for trial in 0..5i32 {
                let eta: Vec<f64> = (0..n)
                    .map(|i| {
                        (1.3 * (i as f64 + 7.0 * f64::from(trial))).cos() * 10f64.powi(trial - 2)
                    })
                    .collect();
                let mut force = vec![f64::NAN; n];
                cubic.force(&eta, &mut force, &mut work);
                let reference = reference_force(&cubic, &eta);
                for k in 0..n {
                    assert_eq!(
                        force[k].to_bits(),
                        reference[k].to_bits(),
                        "{n} modes, trial {trial}: f[{k}] = {} against {}",
                        force[k],
                        reference[k]
                    );
                }
            }
        }
    }
}
