//! Flutter suppression (physics.md section 5): the controller interface (full state in,
//! voltage out), LQR on the linear modal model with a continuous algebraic Riccati solver, and
//! the feedback-linearisation law of Eqs. 15-20. Saturation is applied by the simulation to
//! what the actuator receives.

use nalgebra::{DMatrix, DVector};

use crate::error::{PanelError, Result};
use crate::modal::{CubicWork, ModalModel};

/// A state-feedback law: designed at (lambda, T0), then asked for the actuator voltages.
pub trait Controller: Send + Sync {
    fn name(&self) -> &'static str;
    /// (Re)designs the law for the current flow and temperature.
    fn design(&mut self, modal: &ModalModel, lambda: f64, t0: f64) -> Result<()>;
    /// The commanded voltage of each channel (V) before saturation, into `out` (one per
    /// column of the modal input).
    fn voltages(&mut self, modal: &ModalModel, eta: &[f64], eta_dot: &[f64], out: &mut [f64]);
    /// `voltages`, where the caller has `modal`'s nonlinear force f(eta) already (the plant's
    /// right-hand side, when the law runs on the plant's own model at the plant's state): a
    /// law that needs it may take it instead of evaluating it again. The same numbers either
    /// way.
    fn voltages_with_force(
        &mut self,
        modal: &ModalModel,
        eta: &[f64],
        eta_dot: &[f64],
        _force: &[f64],
        out: &mut [f64],
    ) {
        self.voltages(modal, eta, eta_dot, out);
    }
    /// A copy with the same design, so a running simulation can be forked.
    fn boxed_clone(&self) -> Box<dyn Controller>;
}

impl Clone for Box<dyn Controller> {
    fn clone(&self) -> Box<dyn Controller> {
        self.boxed_clone()
    }
}

/// The controller's law linearised about rest, m x 2N: V = V(0) + G [eta; eta'] + O(|x|^2).
/// Central differences: exact for LQR; for feedback linearisation the cubic terms have zero
/// slope at rest, so this is its linearisation too.
pub fn linearised_gain(controller: &mut dyn Controller, modal: &ModalModel) -> DMatrix<f64> {
    let n = modal.n;
    let m = modal.channels();
    let mut gain = DMatrix::zeros(m, 2 * n);
    let (mut plus, mut minus) = (vec![0.0; m], vec![0.0; m]);
    let step = 1e-6;
    let mut eta = vec![0.0; n];
    let mut vel = vec![0.0; n];
    for j in 0..2 * n {
        let slot = |eta: &mut Vec<f64>, vel: &mut Vec<f64>, v: f64| {
            if j < n {
                eta[j] = v
            } else {
                vel[j - n] = v
            }
        };
        slot(&mut eta, &mut vel, step);
        controller.voltages(modal, &eta, &vel, &mut plus);
        slot(&mut eta, &mut vel, -step);
        controller.voltages(modal, &eta, &vel, &mut minus);
        slot(&mut eta, &mut vel, 0.0);
        for c in 0..m {
            gain[(c, j)] = (plus[c] - minus[c]) / (2.0 * step);
        }
    }
    gain
}

/// A + B G: the linear modal model closed by a linearised law `gain` (m x 2N), no saturation.
pub fn closed_loop_matrix(
    modal: &ModalModel,
    lambda: f64,
    t0: f64,
    gain: &DMatrix<f64>,
) -> DMatrix<f64> {
    let (a, b) = linear_design_model(modal, lambda, t0);
    a + b * gain
}

/// Largest real part of the eigenvalues of a state matrix (omega0 units): > 0 grows.
pub fn growth_rate(a: &DMatrix<f64>, stage: &'static str) -> Result<f64> {
    Ok(crate::flutter::eigenvalues(a, stage)?
        .iter()
        .map(|z| z.re)
        .fold(f64::NEG_INFINITY, f64::max))
}

/// Solution of A^T X + X A - X G X + Q = 0 with G = B R^-1 B^T.
#[derive(Debug, Clone)]
pub struct RiccatiSolution {
    pub x: DMatrix<f64>,
    /// ||residual||_F / (||A^T X||_F + ||X A||_F + ||X G X||_F + ||Q||_F).
    pub relative_residual: f64,
}

fn frob(m: &DMatrix<f64>) -> f64 {
    m.norm()
}

fn riccati_residual(a: &DMatrix<f64>, g: &DMatrix<f64>, q: &DMatrix<f64>, x: &DMatrix<f64>) -> f64 {
    let atx = a.transpose() * x;
    let xa = x * a;
    let xgx = x * g * x;
    let res = &atx + &xa - &xgx + q;
    frob(&res) / (frob(&atx) + frob(&xa) + frob(&xgx) + frob(q)).max(1e-300)
}

/// Matrix sign function of the Hamiltonian (Newton with determinant scaling), then
/// Newton-Kleinman refinement from the stabilising solution it gives.
pub fn solve_care(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<RiccatiSolution> {
    const STAGE: &str = "Riccati equation";
    let n = a.nrows();
    let r_inv = r
        .clone()
        .try_inverse()
        .ok_or_else(|| PanelError::numerical(STAGE, "R is singular"))?;
    let g = b * &r_inv * b.transpose();
    if a.iter()
        .chain(q.iter())
        .chain(g.iter())
        .any(|v| !v.is_finite())
    {
        return Err(PanelError::numerical(STAGE, "non-finite A, B, Q or R"));
    }
    let mut z = DMatrix::zeros(2 * n, 2 * n);
    z.view_mut((0, 0), (n, n)).copy_from(a);
    z.view_mut((0, n), (n, n)).copy_from(&(-&g));
    z.view_mut((n, 0), (n, n)).copy_from(&(-q));
    z.view_mut((n, n), (n, n)).copy_from(&(-a.transpose()));
    let mut converged = false;
    for _ in 0..100 {
        let lu = z.clone().lu();
        // |det Z|^(1/2n) from the LU diagonal, in logs (a plain det overflows).
        let u = lu.u();
        let log_det: f64 = (0..2 * n).map(|i| u[(i, i)].abs().ln()).sum();
        if !log_det.is_finite() {
            return Err(PanelError::numerical(
                STAGE,
                "Hamiltonian has an eigenvalue on the imaginary axis (not stabilisable/detectable)",
            ));
        }
        let c = (log_det / (2 * n) as f64).exp();
        let z_inv = lu
            .try_inverse()
            .ok_or_else(|| PanelError::numerical(STAGE, "singular iterate in the sign function"))?;
        let next = (&z / c + &z_inv * c) * 0.5;
        let change = frob(&(&next - &z)) / frob(&next);
        z = next;
        if change < 1e-13 {
            converged = true;
            break;
        }
    }
    if !converged {
        return Err(PanelError::numerical(
            STAGE,
            "sign function iteration did not converge",
        ));
    }
    // [W12; W22 + I] X = -[W11 + I; W21], solved in the least-squares sense.
    let mut lhs = DMatrix::zeros(2 * n, n);
    let mut rhs = DMatrix::zeros(2 * n, n);
    lhs.view_mut((0, 0), (n, n))
        .copy_from(&z.view((0, n), (n, n)));
    lhs.view_mut((n, 0), (n, n))
        .copy_from(&(z.view((n, n), (n, n)) + DMatrix::identity(n, n)));
    rhs.view_mut((0, 0), (n, n))
        .copy_from(&(-(z.view((0, 0), (n, n)) + DMatrix::identity(n, n))));
    rhs.view_mut((n, 0), (n, n))
        .copy_from(&(-z.view((n, 0), (n, n))));
    let normal = lhs.transpose() * &lhs;
    let x = normal
        .lu()
        .solve(&(lhs.transpose() * rhs))
        .ok_or_else(|| PanelError::numerical(STAGE, "singular least-squares system for X"))?;
    let mut x = (&x + x.transpose()) * 0.5;
    // Newton-Kleinman: (A - G X)^T X+ + X+ (A - G X) = -(Q + X G X).
    let mut best = riccati_residual(a, &g, q, &x);
    for _ in 0..8 {
        if best < 1e-14 {
            break;
        }
        let ak = a - &g * &x;
        let rhs = -(q + &x * &g * &x);
        let Some(next) = solve_lyapunov(&ak, &rhs) else {
            break;
        };
        let next = (&next + next.transpose()) * 0.5;
        let res = riccati_residual(a, &g, q, &next);
        if res < best {
            best = res;
            x = next;
        } else {
            break;
        }
    }
    if !best.is_finite() {
        return Err(PanelError::numerical(STAGE, "non-finite solution"));
    }
    Ok(RiccatiSolution {
        x,
        relative_residual: best,
    })
}

/// Solves A^T X + X A = C for a stable A (the closed loop of a Newton-Kleinman step) with the
/// matrix sign function of [[A, 0], [C, -A^T]], whose lower-left block is -2X: O(n^3) per
/// iteration, where the Kronecker form costs O(n^6) (seconds at 2 x 24 states). None when A is
/// not stable (the sign of A is not -I) or an iterate is singular.
fn solve_lyapunov(a: &DMatrix<f64>, c: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = a.nrows();
    let mut ak = a.clone();
    let mut qk = c.clone();
    for _ in 0..100 {
        let lu = ak.clone().lu();
        let log_det: f64 = (0..n).map(|i| lu.u()[(i, i)].abs().ln()).sum();
        if !log_det.is_finite() {
            return None;
        }
        let scale = (log_det / n as f64).exp();
        let inv = lu.try_inverse()?;
        let next_a = (&ak / scale + &inv * scale) * 0.5;
        qk = (&qk / scale + inv.transpose() * &qk * &inv * scale) * 0.5;
        let change = frob(&(&next_a - &ak)) / frob(&next_a);
        ak = next_a;
        if change < 1e-13 {
            break;
        }
    }
    let off_sign = frob(&(&ak + DMatrix::identity(n, n))) / (n as f64).sqrt();
    (off_sign < 1e-8 && qk.iter().all(|v| v.is_finite())).then(|| qk * -0.5)
}

/// The structural stiffness used for the LQR state weight: Omega^2 + T0 K_G (symmetric), or
/// Omega^2 alone when the heated panel is past buckling.
pub fn structural_stiffness(modal: &ModalModel, t0: f64) -> DMatrix<f64> {
    let k = modal.stiffness(0.0, t0);
    let k = (&k + k.transpose()) * 0.5;
    match k.clone().cholesky() {
        Some(_) => k,
        None => modal.k0.clone(),
    }
}

/// The linear design model at (lambda, T0): A (2N x 2N) and B (2N x m).
pub fn linear_design_model(
    modal: &ModalModel,
    lambda: f64,
    t0: f64,
) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = modal.n;
    let a = modal.state_matrix(lambda, t0);
    let mut b = DMatrix::zeros(2 * n, modal.channels());
    b.view_mut((n, 0), (n, modal.channels()))
        .copy_from(&modal.input);
    (a, b)
}

fn require_actuator(modal: &ModalModel) -> Result<()> {
    if modal.channels() == 0 || modal.input.norm() == 0.0 {
        return Err(PanelError::Model(
            "the panel has no actuator (pzt.enabled = false or zero modal input)".into(),
        ));
    }
    Ok(())
}

/// LQR on the linear modal model, J = int E^T Q E + R |V|^2 dtau, Q = blockdiag(K_s, I),
/// R = r I over the m channels.
#[derive(Debug, Clone)]
pub struct Lqr {
    pub r: f64,
    /// m x 2N: V = -gain [eta; eta'].
    pub gain: DMatrix<f64>,
    pub q: DMatrix<f64>,
    pub relative_residual: f64,
}

impl Lqr {
    pub fn new(r: f64) -> Lqr {
        Lqr {
            r,
            gain: DMatrix::zeros(0, 0),
            q: DMatrix::zeros(0, 0),
            relative_residual: f64::NAN,
        }
    }

    pub fn designed(modal: &ModalModel, lambda: f64, t0: f64, r: f64) -> Result<Lqr> {
        let mut lqr = Lqr::new(r);
        lqr.design(modal, lambda, t0)?;
        Ok(lqr)
    }

    /// Closed-loop eigenvalues of A - B K (units of omega0).
    pub fn closed_loop_eigenvalues(
        &self,
        modal: &ModalModel,
        lambda: f64,
        t0: f64,
    ) -> Result<Vec<nalgebra::Complex<f64>>> {
        let (a, b) = linear_design_model(modal, lambda, t0);
        let acl = a - &b * &self.gain;
        crate::flutter::eigenvalues(&acl, "LQR closed loop")
    }
}

impl Controller for Lqr {
    fn name(&self) -> &'static str {
        "lqr"
    }

    fn design(&mut self, modal: &ModalModel, lambda: f64, t0: f64) -> Result<()> {
        require_actuator(modal)?;
        let n = modal.n;
        let (a, b) = linear_design_model(modal, lambda, t0);
        let mut q = DMatrix::zeros(2 * n, 2 * n);
        q.view_mut((0, 0), (n, n))
            .copy_from(&structural_stiffness(modal, t0));
        for i in 0..n {
            q[(n + i, n + i)] = 1.0;
        }
        let m = modal.channels();
        let r = DMatrix::identity(m, m) * self.r;
        let sol = solve_care(&a, &b, &q, &r)?;
        self.gain = b.transpose() * &sol.x / self.r;
        self.q = q;
        self.relative_residual = sol.relative_residual;
        Ok(())
    }

    fn voltages(&mut self, _modal: &ModalModel, eta: &[f64], eta_dot: &[f64], out: &mut [f64]) {
        let n = eta.len();
        for (c, v) in out.iter_mut().enumerate() {
            *v = -(0..n)
                .map(|i| self.gain[(c, i)] * eta[i] + self.gain[(c, n + i)] * eta_dot[i])
                .sum::<f64>();
        }
    }

    fn boxed_clone(&self) -> Box<dyn Controller> {
        Box::new(self.clone())
    }
}

/// Feedback linearisation with the pseudoinverse of the modal input (Eqs. 15-20), for any
/// number of actuator channels m (columns of `input`); with m = N it is exact.
#[derive(Debug, Clone)]
pub struct FeedbackLinearisation {
    pub zeta: f64,
    /// Target frequencies w_ni (units of omega0); empty: the open-loop Omega_i / omega0.
    pub omega_n: Vec<f64>,
    input: DMatrix<f64>,
    pinv: DMatrix<f64>,
    stiffness: DMatrix<f64>,
    damping: DMatrix<f64>,
    thermal: DVector<f64>,
    a_m: Vec<f64>,
    b_m: Vec<f64>,
    work: Option<CubicWork>,
    f: Vec<f64>,
    u: DVector<f64>,
    out: DVector<f64>,
}

impl FeedbackLinearisation {
    pub fn new(zeta: f64, omega_n: Vec<f64>) -> Self {
        FeedbackLinearisation {
            zeta,
            omega_n,
            input: DMatrix::zeros(0, 0),
            pinv: DMatrix::zeros(0, 0),
            stiffness: DMatrix::zeros(0, 0),
            damping: DMatrix::zeros(0, 0),
            thermal: DVector::zeros(0),
            a_m: Vec::new(),
            b_m: Vec::new(),
            work: None,
            f: Vec::new(),
            u: DVector::zeros(0),
            out: DVector::zeros(0),
        }
    }

    /// Designs with an explicit input matrix (N x m): the panel passes its channels; tests
    /// pass a fully actuated one.
    pub fn design_with_input(
        &mut self,
        modal: &ModalModel,
        input: DMatrix<f64>,
        lambda: f64,
        t0: f64,
    ) -> Result<()> {
        let n = modal.n;
        let btb = input.transpose() * &input;
        let inv = btb.try_inverse().ok_or_else(|| {
            PanelError::numerical(
                "feedback linearisation",
                "the modal input has no pseudoinverse (B^T B singular)",
            )
        })?;
        self.pinv = inv * input.transpose();
        self.input = input;
        self.stiffness = modal.stiffness(lambda, t0);
        self.damping = modal.damping(lambda);
        self.thermal = &modal.thermal * t0;
        let w: Vec<f64> = if self.omega_n.is_empty() {
            modal.omega2.iter().map(|v| v.sqrt()).collect()
        } else {
            self.omega_n.clone()
        };
        if w.len() != n {
            return Err(PanelError::field(
                "control.omega_n",
                format!("{} values", w.len()),
                format!("{n} values (one per mode)"),
            ));
        }
        self.a_m = w.iter().map(|w| 2.0 * self.zeta * w).collect();
        self.b_m = w.iter().map(|w| w * w).collect();
        self.work = Some(modal.cubic.work());
        self.f = vec![0.0; n];
        self.u = DVector::zeros(n);
        self.out = DVector::zeros(self.input.ncols());
        Ok(())
    }

    /// Actuator commands V = B^+ (-F_T + u), u = (K + K1 + K2) eta + C eta' - A_m eta' - B_m eta.
    pub fn commands(&mut self, modal: &ModalModel, eta: &[f64], eta_dot: &[f64]) -> &DVector<f64> {
        self.commands_with_force(modal, eta, eta_dot, None)
    }

    /// `commands`, with `modal`'s nonlinear force at `eta` when the caller has it.
    fn commands_with_force(
        &mut self,
        modal: &ModalModel,
        eta: &[f64],
        eta_dot: &[f64],
        force: Option<&[f64]>,
    ) -> &DVector<f64> {
        let n = eta.len();
        let Some(work) = self.work.as_mut() else {
            return &self.out;
        };
        // Designed on this model, every length is n: the law is only ever evaluated on the
        // model it was designed on. Were it not, it commands nothing rather than a stale
        // voltage.
        let square = (n, n);
        let designed_for_n = n > 0
            && self.u.len() == n
            && self.f.len() == n
            && self.thermal.len() == n
            && self.a_m.len() == n
            && self.b_m.len() == n
            && eta_dot.len() >= n
            && self.stiffness.shape() == square
            && self.damping.shape() == square
            && self.pinv.shape() == (self.out.len(), n);
        debug_assert!(
            designed_for_n,
            "FL evaluated on a model of {n} modes it was not designed on"
        );
        if !designed_for_n {
            self.out.fill(0.0);
            return &self.out;
        }
        match force {
            Some(f) if f.len() == n => self.f.copy_from_slice(f),
            _ => modal.cubic.force(eta, &mut self.f, work),
        }
        // u_i = f_i - thermal_i - a_i eta'_i - b_i eta_i + sum_j (K_ij eta_j + D_ij eta'_j),
        // each sum in j's order. Column by column (K and D are column-major) the n sums
        // advance side by side: the same operations in the same order as row by row, where
        // each row's sum was one chain of dependent additions.
        let u = self.u.as_mut_slice();
        for i in 0..n {
            u[i] = self.f[i] - self.thermal[i] - self.a_m[i] * eta_dot[i] - self.b_m[i] * eta[i];
        }
        let (stiffness, damping) = (self.stiffness.as_slice(), self.damping.as_slice());
        for j in 0..n {
            let (e, e_dot) = (eta[j], eta_dot[j]);
            let k = &stiffness[j * n..(j + 1) * n];
            let d = &damping[j * n..(j + 1) * n];
            for ((u, k), d) in u[..n].iter_mut().zip(k).zip(d) {
                *u += k * e + d * e_dot;
            }
        }
        // out = pinv u, each entry summed in j's order from its first product, as nalgebra's
        // gemv forms it, but in a register: gemv adds each term into memory, and with one
        // channel the next addition waits for that store.
        let channels = self.out.len();
        let pinv = self.pinv.as_slice();
        for (i, out) in self.out.iter_mut().enumerate() {
            let mut sum = pinv[i] * u[0];
            for j in 1..n {
                sum += pinv[j * channels + i] * u[j];
            }
            *out = sum;
        }
        &self.out
    }
}

impl Controller for FeedbackLinearisation {
    fn name(&self) -> &'static str {
        "fl"
    }

    fn design(&mut self, modal: &ModalModel, lambda: f64, t0: f64) -> Result<()> {
        require_actuator(modal)?;
        self.design_with_input(modal, modal.input.clone(), lambda, t0)
    }

    fn voltages(&mut self, modal: &ModalModel, eta: &[f64], eta_dot: &[f64], out: &mut [f64]) {
        let v = self.commands(modal, eta, eta_dot);
        out.iter_mut().zip(v.iter()).for_each(|(o, v)| *o = *v);
    }

    fn voltages_with_force(
        &mut self,
        modal: &ModalModel,
        eta: &[f64],
        eta_dot: &[f64],
        force: &[f64],
        out: &mut [f64],
    ) {
        let v = self.commands_with_force(modal, eta, eta_dot, Some(force));
        out.iter_mut().zip(v.iter()).for_each(|(o, v)| *o = *v);
    }

    fn boxed_clone(&self) -> Box<dyn Controller> {
        Box::new(self.clone())
    }
}

/// Builds the case's controller, or None for open loop.
pub fn controller_for(control: &crate::case::ControlSpec) -> Option<Box<dyn Controller>> {
    match control.controller {
        crate::case::ControllerKind::None => None,
        crate::case::ControllerKind::Lqr => Some(Box::new(Lqr::new(control.r))),
        crate::case::ControllerKind::Fl => Some(Box::new(FeedbackLinearisation::new(
            control.zeta,
            control.omega_n.clone(),
        ))),
    }
}

/// The linear modal model at (lambda, T0) and its LQR design, for other tools (`model --json`).
#[derive(Debug, Clone, serde::Serialize)]
pub struct ModelReport {
    pub lambda: f64,
    pub t0_c: f64,
    pub units: &'static str,
    pub stiffness: Vec<Vec<f64>>,
    pub damping: Vec<Vec<f64>>,
    /// N x m: row i is mode i, column c is channel c (modal load per volt).
    pub input: Vec<Vec<f64>>,
    pub channels: usize,
    /// sigma_max / sigma_min of the modal input.
    pub input_condition_number: f64,
    pub observation: Vec<f64>,
    /// Largest real part of the open-loop eigenvalues (omega0 units).
    pub open_loop_growth_rate: f64,
    pub lqr: LqrReport,
    pub fl: FlReport,
    /// Modes of the plant (the matrices above) and of the controllers' design model (the
    /// gain below is m x 2 design_modes).
    pub plant_modes: usize,
    pub design_modes: usize,
    /// The design basis when it is not the plant's (`control.design_basis`), else None.
    pub design_basis: Option<DesignBasisReport>,
}

/// The controllers' design basis apart from the plant's.
#[derive(Debug, Clone, serde::Serialize)]
pub struct DesignBasisReport {
    pub selection: String,
    pub modes: Vec<crate::modal::ModeInfo>,
    /// design_modes x plant_modes: eta_design = projection eta_plant.
    pub projection: Vec<Vec<f64>>,
    /// Largest real part of the design model closed by its own LQR and linearised FL (what
    /// the designer sees); `lqr.max_growth_rate` and `fl.max_growth_rate` are the plant's.
    pub lqr_design_max_growth_rate: f64,
    pub fl_design_max_growth_rate: f64,
}

/// The feedback-linearisation loop linearised about rest, without saturation:
/// eta'' = P(-A_m eta' - B_m eta) + (I - P)(-C eta' - K eta), P = B (B^T B)^-1 B^T.
#[derive(Debug, Clone, serde::Serialize)]
pub struct FlReport {
    pub zeta: f64,
    pub omega_n: Vec<f64>,
    pub closed_loop_eigenvalues: Vec<[f64; 2]>,
    /// Largest real part: positive means the partially linearised loop is unstable.
    pub max_growth_rate: f64,
    /// The lambda intervals of the scanned range in which this linearised loop is stable.
    pub stable_intervals: Vec<[f64; 2]>,
    /// The range and grid of that scan.
    pub stable_scan: crate::scan::ScanRange,
}
/// Closed-loop matrix of the linearised feedback-linearisation loop (see [`FlReport`]).
pub fn fl_linear_closed_loop(
    modal: &ModalModel,
    lambda: f64,
    t0: f64,
    zeta: f64,
    omega_n: &[f64],
) -> DMatrix<f64> {
    let n = modal.n;
    let b = &modal.input;
    let p = (b.transpose() * b)
        .try_inverse()
        .map(|inv| b * inv * b.transpose())
        .unwrap_or_else(|| DMatrix::zeros(n, n));
    let q = DMatrix::identity(n, n) - &p;
    let k = modal.stiffness(lambda, t0);
    let c = modal.damping(lambda);
    let bm = DMatrix::from_diagonal(&DVector::from_iterator(n, omega_n.iter().map(|w| w * w)));
    let am = DMatrix::from_diagonal(&DVector::from_iterator(
        n,
        omega_n.iter().map(|w| 2.0 * zeta * w),
    ));
    crate::modal::first_order_matrix(&(&q * &k + &p * &bm), &(&q * &c + &p * &am))
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct LqrReport {
    pub q: Vec<Vec<f64>>,
    pub r: f64,
    /// m x 2N: V = -gain [eta; eta'].
    pub gain: Vec<Vec<f64>>,
    pub closed_loop_eigenvalues: Vec<[f64; 2]>,
    pub max_growth_rate: f64,
    pub riccati_relative_residual: f64,
}

pub(crate) fn rows(m: &DMatrix<f64>) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect())
        .collect()
}

/// The lambda intervals of `range` in which the linearised feedback-linearisation loop is
/// stable (largest real part < 0).
pub fn fl_stable_intervals(
    modal: &ModalModel,
    t0: f64,
    zeta: f64,
    omega_n: &[f64],
    range: crate::scan::ScanRange,
) -> Result<Vec<[f64; 2]>> {
    let result = crate::scan::scan(range, false, |lambda| {
        let a = fl_linear_closed_loop(modal, lambda, t0, zeta, omega_n);
        Ok((
            growth_rate(&a, "feedback-linearisation closed loop")? < 0.0,
            (),
        ))
    })?;
    Ok(result.intervals.iter().map(|i| [i.lo, i.hi]).collect())
}

/// The target frequencies of feedback linearisation: the case's, or the open-loop modal ones.
pub fn fl_target_frequencies(modal: &ModalModel, omega_n: &[f64]) -> Vec<f64> {
    if omega_n.is_empty() {
        modal.omega2.iter().map(|v| v.sqrt()).collect()
    } else {
        omega_n.to_vec()
    }
}

/// The plant's linearised loop closed by `controller` designed on `design` (its basis and
/// projection) at (lambda, T0).
pub fn plant_closed_loop(
    plant: &ModalModel,
    design: &crate::design_model::DesignModel,
    controller: &mut dyn Controller,
    lambda: f64,
    t0: f64,
) -> Result<DMatrix<f64>> {
    controller.design(&design.modal, lambda, t0)?;
    let gain = linearised_gain(controller, &design.modal);
    let gain = crate::design_model::gain_on_plant(&design.projection, &gain);
    Ok(closed_loop_matrix(plant, lambda, t0, &gain))
}

fn max_real_part(e: &[nalgebra::Complex<f64>]) -> f64 {
    e.iter().map(|z| z.re).fold(f64::NEG_INFINITY, f64::max)
}

fn eigen_pairs(e: &[nalgebra::Complex<f64>]) -> Vec<[f64; 2]> {
    e.iter().map(|z| [z.re, z.im]).collect()
}

impl ModelReport {
    /// The plant's linear model at (lambda, T0) and the controllers designed on `design`
    /// (None: on the plant itself); with a design basis the closed-loop eigenvalues and the
    /// FL stability scan are those of the plant closed by the design-basis controllers.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        plant: &ModalModel,
        design: Option<&crate::design_model::DesignModel>,
        lambda: f64,
        t0: f64,
        r: f64,
        zeta: f64,
        omega_n: &[f64],
        stable_scan: crate::scan::ScanRange,
    ) -> Result<ModelReport> {
        let design_modal = design.map_or(plant, |d| &d.modal);
        let lqr = Lqr::designed(design_modal, lambda, t0, r)?;
        let design_eig = lqr.closed_loop_eigenvalues(design_modal, lambda, t0)?;
        let omega_n = fl_target_frequencies(design_modal, omega_n);
        let design_fl_eig = crate::flutter::eigenvalues(
            &fl_linear_closed_loop(design_modal, lambda, t0, zeta, &omega_n),
            "feedback-linearisation closed loop",
        )?;
        let (eig, fl_eig, stable_intervals, design_basis) = match design {
            None => (
                design_eig,
                design_fl_eig,
                fl_stable_intervals(plant, t0, zeta, &omega_n, stable_scan)?,
                None,
            ),
            Some(d) => {
                let mut fl = FeedbackLinearisation::new(zeta, omega_n.clone());
                let plant_eig = crate::flutter::eigenvalues(
                    &plant_closed_loop(plant, d, &mut Lqr::new(r), lambda, t0)?,
                    "LQR closed loop (plant)",
                )?;
                let plant_fl_eig = crate::flutter::eigenvalues(
                    &plant_closed_loop(plant, d, &mut fl, lambda, t0)?,
                    "feedback-linearisation closed loop (plant)",
                )?;
                let stable = crate::scan::scan(stable_scan, false, |lambda| {
                    let mut fl = FeedbackLinearisation::new(zeta, omega_n.clone());
                    let a = plant_closed_loop(plant, d, &mut fl, lambda, t0)?;
                    Ok((
                        growth_rate(&a, "feedback-linearisation closed loop")? < 0.0,
                        (),
                    ))
                })?;
                let report = DesignBasisReport {
                    selection: d.selection.name().to_string(),
                    modes: d.modal.modes.clone(),
                    projection: rows(&d.projection),
                    lqr_design_max_growth_rate: max_real_part(&design_eig),
                    fl_design_max_growth_rate: max_real_part(&design_fl_eig),
                };
                (
                    plant_eig,
                    plant_fl_eig,
                    stable.intervals.iter().map(|i| [i.lo, i.hi]).collect(),
                    Some(report),
                )
            }
        };
        Ok(ModelReport {
            lambda,
            t0_c: t0,
            units: "eta'' + damping eta' + stiffness eta = input V (+ cubic terms), tau = omega0 t, eta = q/h, V in volts (one per channel); w/h at the observation point = observation . eta",
            stiffness: rows(&plant.stiffness(lambda, t0)),
            damping: rows(&plant.damping(lambda)),
            input: rows(&plant.input),
            channels: plant.channels(),
            input_condition_number: plant.input_condition_number(),
            observation: plant.observation.iter().copied().collect(),
            open_loop_growth_rate: growth_rate(&plant.state_matrix(lambda, t0), "open loop")?,
            lqr: LqrReport {
                q: rows(&lqr.q),
                r,
                gain: rows(&lqr.gain),
                max_growth_rate: max_real_part(&eig),
                closed_loop_eigenvalues: eigen_pairs(&eig),
                riccati_relative_residual: lqr.relative_residual,
            },
            fl: FlReport {
                zeta,
                max_growth_rate: max_real_part(&fl_eig),
                closed_loop_eigenvalues: eigen_pairs(&fl_eig),
                stable_intervals,
                stable_scan,
                omega_n,
            },
            plant_modes: plant.n,
            design_modes: design_modal.n,
            design_basis,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A stable, non-normal test matrix with complex eigenvalues: -(M M^T + I) plus a skew part.
    fn stable_matrix(n: usize) -> DMatrix<f64> {
        let m = DMatrix::from_fn(n, n, |i, j| ((i * 7 + j * 3) % 11) as f64 / 11.0 - 0.4);
        let skew = DMatrix::from_fn(n, n, |i, j| (i as f64 - j as f64) * 0.3);
        -(&m * m.transpose() + DMatrix::identity(n, n)) + skew + &m * 0.5
    }

    #[test]
    fn the_lyapunov_solution_satisfies_its_equation() {
        let n = 14;
        let a = stable_matrix(n);
        assert!(growth_rate(&a, "test").unwrap() < 0.0);
        let c = DMatrix::from_fn(n, n, |i, j| 1.0 / (1.0 + i as f64 + j as f64));
        let x = solve_lyapunov(&a, &c).expect("stable A");
        let residual = a.transpose() * &x + &x * &a - &c;
        assert!(frob(&residual) < 1e-10 * frob(&c), "{}", frob(&residual));
    }

    #[test]
    fn an_unstable_matrix_has_no_lyapunov_solution_here() {
        let n = 6;
        let a = -stable_matrix(n);
        let c = DMatrix::identity(n, n);
        assert!(solve_lyapunov(&a, &c).is_none());
    }
}
