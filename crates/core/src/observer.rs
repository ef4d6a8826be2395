//! State observers from a few sensors (the note's future work): a steady-state Kalman filter
//! on the linear modal model (Kalman-Bucy gain from the Riccati solver in its dual form) and an
//! extended Kalman filter on the nonlinear one. Both run at the digital controller's rate:
//! at each sample the sensors are read, the controller acts on the estimate, and the estimate
//! is carried to the next sample with the voltage the actuator holds.
//!
//! State x = [eta; eta'] (2N), tau units; readings y = S eta (+ noise), S = `modal.sensors`.

use nalgebra::{Complex, DMatrix, DVector};

use crate::case::ObserverKind;
use crate::error::{PanelError, Result};
use crate::modal::{CubicWork, ModalModel};

/// A noise-free sensor is designed for as if its readings had this noise, relative to its
/// reading of a unit modal state (the Riccati equation needs a positive-definite R).
pub const SENSOR_NOISE_FLOOR: f64 = 1e-3;
/// The extended filter's sub-steps are at most this fraction of the fastest linear period
/// divided by 2 pi (RK4 on the estimate and its covariance).
const EKF_STEP_PER_SPECTRAL_RADIUS: f64 = 0.5;
/// The sample rate `model` reports a continuous case's filter at.
pub const REPORT_SAMPLE_RATE_HZ: f64 = 10_000.0;

/// How an observer is tuned and how often it runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObserverSettings {
    pub kind: ObserverKind,
    /// Intensity of the white modal acceleration noise assumed (tau units).
    pub process_noise: f64,
    /// Time between sensor readings, tau.
    pub period_tau: f64,
}

/// The Kalman-Bucy filter of x' = A x + w, y = C x + v, E[w w^T] = Q, E[v v^T] = R (intensities):
/// A P + P A^T - P C^T R^-1 C P + Q = 0, L = P C^T R^-1.
#[derive(Debug, Clone)]
pub struct KalmanDesign {
    /// 2N x p.
    pub gain: DMatrix<f64>,
    /// The steady-state error covariance P.
    pub covariance: DMatrix<f64>,
    pub relative_residual: f64,
}

/// The filter Riccati equation is the control one for (A^T, C^T): the duality of estimation
/// and control.
pub fn kalman_bucy(
    a: &DMatrix<f64>,
    c: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<KalmanDesign> {
    let sol = crate::control::solve_care(&a.transpose(), &c.transpose(), q, r).map_err(|e| {
        PanelError::numerical(
            "Kalman filter",
            format!(
                "{e}; the sensors may not see every mode (a sensor on a nodal line of a mode, or too few sensors)"
            ),
        )
    })?;
    let r_inv = r
        .clone()
        .try_inverse()
        .ok_or_else(|| PanelError::numerical("Kalman filter", "R is singular"))?;
    Ok(KalmanDesign {
        gain: &sol.x * c.transpose() * r_inv,
        covariance: sol.x,
        relative_residual: sol.relative_residual,
    })
}

/// The sensors' readings of the state, p x 2N: [S, 0].
pub fn output_matrix(modal: &ModalModel) -> DMatrix<f64> {
    let (p, n) = (modal.sensors.nrows(), modal.n);
    let mut c = DMatrix::zeros(p, 2 * n);
    c.view_mut((0, 0), (p, n)).copy_from(&modal.sensors);
    c
}

/// The standard deviation each sensor is designed for: its own, or the floor.
fn design_sigma(modal: &ModalModel) -> Vec<f64> {
    (0..modal.sensors.nrows())
        .map(|s| {
            let scale = modal.sensors.row(s).norm();
            modal.sensor_noise[s].max(SENSOR_NOISE_FLOOR * scale)
        })
        .collect()
}

/// Q = process_noise blockdiag(0, I).
fn process_covariance(n: usize, process_noise: f64) -> DMatrix<f64> {
    let mut q = DMatrix::zeros(2 * n, 2 * n);
    for i in n..2 * n {
        q[(i, i)] = process_noise;
    }
    q
}

/// The Kalman-Bucy design of the linear modal model at (lambda, T0): readings every
/// `period_tau` with variance sigma^2 are white noise of intensity sigma^2 period_tau.
pub fn design_kalman(
    modal: &ModalModel,
    lambda: f64,
    t0: f64,
    settings: &ObserverSettings,
) -> Result<KalmanDesign> {
    if modal.sensors.nrows() == 0 {
        return Err(PanelError::field(
            "control.observer",
            format!("\"{}\"", settings.kind.name()),
            "\"none\" while the case has no [[sensors]]",
        ));
    }
    let a = modal.state_matrix(lambda, t0);
    let c = output_matrix(modal);
    let q = process_covariance(modal.n, settings.process_noise);
    let r = DMatrix::from_diagonal(&DVector::from_iterator(
        c.nrows(),
        design_sigma(modal)
            .iter()
            .map(|s| s * s * settings.period_tau),
    ));
    kalman_bucy(&a, &c, &q, &r)
}

/// exp(A T) and int_0^T exp(A s) ds, from the exponential of [[A, I], [0, 0]] T.
fn exp_and_integral(a: &DMatrix<f64>, period: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = a.nrows();
    let mut big = DMatrix::zeros(2 * n, 2 * n);
    big.view_mut((0, 0), (n, n)).copy_from(&(a * period));
    big.view_mut((0, n), (n, n))
        .copy_from(&(DMatrix::identity(n, n) * period));
    let e = big.exp();
    (
        e.view((0, 0), (n, n)).into_owned(),
        e.view((0, n), (n, n)).into_owned(),
    )
}

/// The steady-state Kalman filter run at the sample rate: the exact sampled linear model with
/// the continuous filter's correction integrated over one sample,
/// x+ = A_d x + B_d [V; 1] + L_d (y - C x), L_d = int_0^T exp((A - L C) s) ds L.
/// For the linear plant its error obeys e+ = (A_d - L_d C) e, whose poles are
/// exp((A - L C) T) + O(T^2): the continuous filter's.
#[derive(Debug, Clone)]
pub struct SteadyKalman {
    pub design: KalmanDesign,
    a_d: DMatrix<f64>,
    /// 2N x (m + 1): the channels, then the thermal load.
    b_d: DMatrix<f64>,
    l_d: DMatrix<f64>,
    c: DMatrix<f64>,
    /// The continuous filter's poles, eig(A - L C) (omega0 units).
    pub poles: Vec<Complex<f64>>,
    x: DVector<f64>,
    innovation: DVector<f64>,
    inputs: DVector<f64>,
}

impl SteadyKalman {
    pub fn new(
        modal: &ModalModel,
        lambda: f64,
        t0: f64,
        settings: &ObserverSettings,
    ) -> Result<SteadyKalman> {
        let design = design_kalman(modal, lambda, t0, settings)?;
        let (n, m) = (modal.n, modal.channels());
        let a = modal.state_matrix(lambda, t0);
        let c = output_matrix(modal);
        let mut b = DMatrix::zeros(2 * n, m + 1);
        b.view_mut((n, 0), (n, m)).copy_from(&modal.input);
        for i in 0..n {
            b[(n + i, m)] = modal.thermal[i] * t0;
        }
        let (a_d, integral) = exp_and_integral(&a, settings.period_tau);
        let filter = &a - &design.gain * &c;
        let poles = crate::flutter::eigenvalues(&filter, "Kalman filter poles")?;
        let (_, filter_integral) = exp_and_integral(&filter, settings.period_tau);
        let l_d = filter_integral * &design.gain;
        if a_d.iter().chain(l_d.iter()).any(|v| !v.is_finite()) {
            return Err(PanelError::numerical(
                "Kalman filter",
                "the sampled filter is not finite (sample rate far too low for the model)",
            ));
        }
        Ok(SteadyKalman {
            b_d: integral * b,
            a_d,
            l_d,
            poles,
            innovation: DVector::zeros(c.nrows()),
            c,
            design,
            x: DVector::zeros(2 * n),
            inputs: DVector::zeros(m + 1),
        })
    }
}

/// The extended Kalman filter on the nonlinear modal model (continuous-discrete): between
/// readings the estimate and its covariance follow x' = f(x, V), P' = F P + P F^T + Q (RK4),
/// at each reading K = P C^T (C P C^T + R)^-1 corrects both (Joseph form).
#[derive(Debug, Clone)]
pub struct ExtendedKalman {
    stiffness: DMatrix<f64>,
    damping: DMatrix<f64>,
    load: DVector<f64>,
    c: DMatrix<f64>,
    q: DMatrix<f64>,
    r: DMatrix<f64>,
    initial_covariance: DMatrix<f64>,
    substeps: usize,
    period_tau: f64,
    x: DVector<f64>,
    p: DMatrix<f64>,
    work: CubicWork,
    force: Vec<f64>,
    tangent: Vec<f64>,
}

impl ExtendedKalman {
    pub fn new(
        modal: &ModalModel,
        lambda: f64,
        t0: f64,
        settings: &ObserverSettings,
    ) -> Result<ExtendedKalman> {
        // The linear filter's steady covariance starts it off.
        let linear = design_kalman(modal, lambda, t0, settings)?;
        let n = modal.n;
        let a = modal.state_matrix(lambda, t0);
        let rho = crate::flutter::eigenvalues(&a, "extended Kalman filter")?
            .iter()
            .map(|z| z.norm())
            .fold(1e-6, f64::max);
        let substeps = (settings.period_tau * rho / EKF_STEP_PER_SPECTRAL_RADIUS)
            .ceil()
            .max(1.0) as usize;
        let sigma = design_sigma(modal);
        Ok(ExtendedKalman {
            stiffness: modal.stiffness(lambda, t0),
            damping: modal.damping(lambda),
            load: &modal.thermal * t0,
            c: output_matrix(modal),
            q: process_covariance(n, settings.process_noise),
            r: DMatrix::from_diagonal(&DVector::from_iterator(
                sigma.len(),
                sigma.iter().map(|s| s * s),
            )),
            p: linear.covariance.clone(),
            initial_covariance: linear.covariance,
            substeps,
            period_tau: settings.period_tau,
            x: DVector::zeros(2 * n),
            work: modal.cubic.work(),
            force: vec![0.0; n],
            tangent: vec![0.0; n * n],
        })
    }

    /// x' = f(x, V) and its Jacobian F at x.
    fn rate(
        &mut self,
        modal: &ModalModel,
        x: &DVector<f64>,
        voltages: &[f64],
    ) -> (DVector<f64>, DMatrix<f64>) {
        let n = modal.n;
        let eta: Vec<f64> = x.rows(0, n).iter().copied().collect();
        modal
            .cubic
            .force_and_tangent(&eta, &mut self.force, &mut self.tangent, &mut self.work);
        let mut k = self.stiffness.clone();
        for i in 0..n {
            for j in 0..n {
                k[(i, j)] += self.tangent[i * n + j];
            }
        }
        let mut acting_stiffness = DMatrix::zeros(n, n);
        for (kgv, v) in modal.kgv.iter().zip(voltages) {
            acting_stiffness += kgv * *v;
        }
        let eta_v = x.rows(0, n).into_owned();
        let vel = x.rows(n, n).into_owned();
        let force = DVector::from_column_slice(&self.force);
        let volts = DVector::from_column_slice(voltages);
        let acc = &self.load - &force - &self.stiffness * &eta_v - &self.damping * &vel
            + &modal.input * volts
            - &acting_stiffness * &eta_v;
        let mut dx = DVector::zeros(2 * n);
        dx.rows_mut(0, n).copy_from(&vel);
        dx.rows_mut(n, n).copy_from(&acc);
        let mut f = DMatrix::zeros(2 * n, 2 * n);
        f.view_mut((0, n), (n, n))
            .copy_from(&DMatrix::identity(n, n));
        f.view_mut((n, 0), (n, n))
            .copy_from(&(-(k + acting_stiffness)));
        f.view_mut((n, n), (n, n)).copy_from(&(-&self.damping));
        (dx, f)
    }

    fn covariance_rate(&self, f: &DMatrix<f64>, p: &DMatrix<f64>) -> DMatrix<f64> {
        let fp = f * p;
        &fp + fp.transpose() + &self.q
    }

    fn predict(&mut self, modal: &ModalModel, voltages: &[f64]) {
        let h = self.period_tau / self.substeps as f64;
        for _ in 0..self.substeps {
            let (x0, p0) = (self.x.clone(), self.p.clone());
            let (k1, f1) = self.rate(modal, &x0, voltages);
            let m1 = self.covariance_rate(&f1, &p0);
            let x1 = &x0 + &k1 * (0.5 * h);
            let p1 = &p0 + &m1 * (0.5 * h);
            let (k2, f2) = self.rate(modal, &x1, voltages);
            let m2 = self.covariance_rate(&f2, &p1);
            let x2 = &x0 + &k2 * (0.5 * h);
            let p2 = &p0 + &m2 * (0.5 * h);
            let (k3, f3) = self.rate(modal, &x2, voltages);
            let m3 = self.covariance_rate(&f3, &p2);
            let x3 = &x0 + &k3 * h;
            let p3 = &p0 + &m3 * h;
            let (k4, f4) = self.rate(modal, &x3, voltages);
            let m4 = self.covariance_rate(&f4, &p3);
            self.x = x0 + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
            let p = p0 + (m1 + m2 * 2.0 + m3 * 2.0 + m4) * (h / 6.0);
            self.p = (&p + p.transpose()) * 0.5;
        }
    }

    fn correct(&mut self, readings: &[f64]) {
        let y = DVector::from_column_slice(readings);
        let pct = &self.p * self.c.transpose();
        let s = &self.c * &pct + &self.r;
        let Some(s_inv) = s.try_inverse() else {
            return;
        };
        let gain = pct * s_inv;
        let innovation = y - &self.c * &self.x;
        self.x += &gain * innovation;
        let i_kc = DMatrix::identity(self.x.len(), self.x.len()) - &gain * &self.c;
        let p = &i_kc * &self.p * i_kc.transpose() + &gain * &self.r * gain.transpose();
        self.p = (&p + p.transpose()) * 0.5;
    }
}

/// One of the observers, with its estimate.
#[derive(Debug, Clone)]
pub enum StateObserver {
    Kalman(Box<SteadyKalman>),
    Ekf(Box<ExtendedKalman>),
}

impl StateObserver {
    /// The observer of `settings.kind` designed on `modal` at (lambda, T0); None for
    /// `ObserverKind::None`.
    pub fn design(
        modal: &ModalModel,
        lambda: f64,
        t0: f64,
        settings: &ObserverSettings,
    ) -> Result<Option<StateObserver>> {
        Ok(match settings.kind {
            ObserverKind::None => None,
            ObserverKind::Kalman => Some(StateObserver::Kalman(Box::new(SteadyKalman::new(
                modal, lambda, t0, settings,
            )?))),
            ObserverKind::Ekf => Some(StateObserver::Ekf(Box::new(ExtendedKalman::new(
                modal, lambda, t0, settings,
            )?))),
        })
    }

    /// Designs again (new lambda or T0) and keeps the current estimate.
    pub fn redesign(
        &mut self,
        modal: &ModalModel,
        lambda: f64,
        t0: f64,
        settings: &ObserverSettings,
    ) -> Result<()> {
        let estimate = self.estimate().to_vec();
        let covariance = match self {
            StateObserver::Ekf(e) => Some(e.p.clone()),
            StateObserver::Kalman(_) => None,
        };
        if let Some(mut fresh) = StateObserver::design(modal, lambda, t0, settings)? {
            match &mut fresh {
                StateObserver::Kalman(k) => k.x.copy_from_slice(&estimate),
                StateObserver::Ekf(e) => {
                    e.x.copy_from_slice(&estimate);
                    if let Some(p) = covariance {
                        e.p = p;
                    }
                }
            }
            *self = fresh;
        }
        Ok(())
    }

    pub fn kind(&self) -> ObserverKind {
        match self {
            StateObserver::Kalman(_) => ObserverKind::Kalman,
            StateObserver::Ekf(_) => ObserverKind::Ekf,
        }
    }

    /// The estimate [eta; eta'] at the latest reading.
    pub fn estimate(&self) -> &[f64] {
        match self {
            StateObserver::Kalman(k) => k.x.as_slice(),
            StateObserver::Ekf(e) => e.x.as_slice(),
        }
    }

    /// Takes a reading: the extended filter corrects its estimate with it; the steady filter
    /// (predictor form) uses it on the way to the next sample.
    pub fn correct(&mut self, readings: &[f64]) {
        match self {
            StateObserver::Kalman(k) => {
                let y = DVector::from_column_slice(readings);
                k.innovation = y - &k.c * &k.x;
            }
            StateObserver::Ekf(e) => e.correct(readings),
        }
    }

    /// Carries the estimate to the next reading, the actuator holding `voltages`.
    pub fn predict(&mut self, modal: &ModalModel, voltages: &[f64]) {
        match self {
            StateObserver::Kalman(k) => {
                let m = voltages.len();
                k.inputs.rows_mut(0, m).copy_from_slice(voltages);
                k.inputs[m] = 1.0;
                k.x = &k.a_d * &k.x + &k.b_d * &k.inputs + &k.l_d * &k.innovation;
            }
            StateObserver::Ekf(e) => e.predict(modal, voltages),
        }
    }

    /// Back to the estimate "at rest" (and the initial covariance).
    pub fn reset(&mut self) {
        match self {
            StateObserver::Kalman(k) => {
                k.x.fill(0.0);
                k.innovation.fill(0.0);
            }
            StateObserver::Ekf(e) => {
                e.x.fill(0.0);
                e.p = e.initial_covariance.clone();
            }
        }
    }

    /// The steady filter's poles eig(A - L C) (omega0 units); None for the extended filter,
    /// whose gain changes with the state.
    pub fn linear_poles(&self) -> Option<&[Complex<f64>]> {
        match self {
            StateObserver::Kalman(k) => Some(&k.poles),
            StateObserver::Ekf(_) => None,
        }
    }
}

/// The linear sampled loop of a state-feedback gain (V = -gain x) acting on the steady
/// Kalman filter's estimate, the plant being the filter's own sampled model (exact at the
/// sample instants): [x; x^]+ = [[A_d, -B_d G], [L_d C, A_d - B_d G - L_d C]] [x; x^].
/// Returns the largest growth rate ln|mu| / T over its eigenvalues mu (omega0 units; > 0
/// grows); `period_tau` is the filter's sample period T.
pub fn sampled_loop_growth_rate(
    gain: &DMatrix<f64>,
    filter: &SteadyKalman,
    period_tau: f64,
) -> Result<f64> {
    let n2 = filter.a_d.nrows();
    let m = gain.nrows();
    let bd = filter.b_d.columns(0, m).into_owned();
    let a_d = &filter.a_d;
    let bg = &bd * gain;
    let lc = &filter.l_d * &filter.c;
    let mut big = DMatrix::zeros(2 * n2, 2 * n2);
    big.view_mut((0, 0), (n2, n2)).copy_from(a_d);
    big.view_mut((0, n2), (n2, n2)).copy_from(&(-&bg));
    big.view_mut((n2, 0), (n2, n2)).copy_from(&lc);
    big.view_mut((n2, n2), (n2, n2))
        .copy_from(&(&filter.a_d - &bg - &lc));
    let eig = crate::flutter::eigenvalues(&big, "sampled observer loop")?;
    Ok(eig
        .iter()
        .map(|z| z.norm().max(1e-300).ln() / period_tau)
        .fold(f64::NEG_INFINITY, f64::max))
}

/// The steady Kalman filter of a case with sensors, for `model --json`: its gain and poles and,
/// at the case's sample rate, the growth rate of LQR acting on its estimate (linear, sampled).
#[derive(Debug, Clone, serde::Serialize)]
pub struct ObserverReport {
    /// p x N: each sensor's reading per unit eta.
    pub sensors: Vec<Vec<f64>>,
    pub sensor_noise: Vec<f64>,
    pub process_noise: f64,
    pub sample_rate_hz: f64,
    /// 2N x p.
    pub kalman_gain: Vec<Vec<f64>>,
    /// eig(A - L C), omega0 units, as [re, im].
    pub filter_poles: Vec<[f64; 2]>,
    pub slowest_filter_decay_rate: f64,
    /// Largest ln|mu| / T of the sampled loop of LQR on the filter's estimate (< 0: stable).
    pub lqr_on_estimate_growth_rate: f64,
    pub riccati_relative_residual: f64,
}

impl ObserverReport {
    pub fn new(
        modal: &ModalModel,
        lambda: f64,
        t0: f64,
        process_noise: f64,
        sample_rate_hz: f64,
        lqr_gain: &DMatrix<f64>,
    ) -> Result<ObserverReport> {
        let settings = ObserverSettings {
            kind: ObserverKind::Kalman,
            process_noise,
            period_tau: modal.omega0 / sample_rate_hz,
        };
        let filter = SteadyKalman::new(modal, lambda, t0, &settings)?;
        let rows = crate::control::rows;
        Ok(ObserverReport {
            sensors: rows(&modal.sensors),
            sensor_noise: modal.sensor_noise.clone(),
            process_noise,
            sample_rate_hz,
            kalman_gain: rows(&filter.design.gain),
            filter_poles: filter.poles.iter().map(|z| [z.re, z.im]).collect(),
            slowest_filter_decay_rate: -filter
                .poles
                .iter()
                .map(|z| z.re)
                .fold(f64::NEG_INFINITY, f64::max),
            lqr_on_estimate_growth_rate: sampled_loop_growth_rate(
                lqr_gain,
                &filter,
                settings.period_tau,
            )?,
            riccati_relative_residual: filter.design.relative_residual,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_kalman_gain_matches_the_scalar_and_double_integrator_closed_forms() {
        // x' = a x + w, y = c x + v: 2 a P - P^2 c^2 / r + q = 0.
        let (a, c, q, r) = (0.5, 2.0, 3.0, 0.7);
        let d = kalman_bucy(
            &DMatrix::from_element(1, 1, a),
            &DMatrix::from_element(1, 1, c),
            &DMatrix::from_element(1, 1, q),
            &DMatrix::from_element(1, 1, r),
        )
        .unwrap();
        let p = r * (a + (a * a + c * c * q / r).sqrt()) / (c * c);
        assert!((d.covariance[(0, 0)] - p).abs() < 1e-12 * p);
        assert!((d.gain[(0, 0)] - p * c / r).abs() < 1e-12 * p * c / r);
        // Double integrator, position measured, acceleration noise of intensity q:
        // L = [sqrt(2) (q/r)^(1/4), (q/r)^(1/2)].
        let (q, r) = (4.0, 0.01);
        let d = kalman_bucy(
            &DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]),
            &DMatrix::from_row_slice(1, 2, &[1.0, 0.0]),
            &DMatrix::from_row_slice(2, 2, &[0.0, 0.0, 0.0, q]),
            &DMatrix::from_element(1, 1, r),
        )
        .unwrap();
        let ratio: f64 = q / r;
        let expected = [2f64.sqrt() * ratio.powf(0.25), ratio.sqrt()];
        for (got, want) in d.gain.iter().zip(expected) {
            assert!((got - want).abs() < 1e-9 * want, "{got} vs {want}");
        }
        assert!(d.relative_residual < 1e-12);
    }

    #[test]
    fn an_unobservable_mode_is_a_clear_error() {
        // The second state is neither measured nor coupled to the first.
        let err = kalman_bucy(
            &DMatrix::from_row_slice(2, 2, &[-1.0, 0.0, 0.0, 0.0]),
            &DMatrix::from_row_slice(1, 2, &[1.0, 0.0]),
            &DMatrix::identity(2, 2),
            &DMatrix::from_element(1, 1, 1.0),
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("sensors may not see every mode"), "{err}");
    }
}
