//! The Dormand-Prince 5(4) pair (Dormand & Prince 1980; Hairer, Norsett & Wanner, Solving ODEs I,
//! II.5 and the code DOPRI5): its tableau, the error norm, the step-size controller and the
//! fourth-order dense output. The simulation supplies the right-hand side; this module holds
//! the state that the integrator keeps between its own steps.

/// Nodes c2..c6 (c7 = 1).
pub const C: [f64; 6] = [0.0, 1.0 / 5.0, 3.0 / 10.0, 4.0 / 5.0, 8.0 / 9.0, 1.0];

/// Rows 2..7 of the tableau (row 7 is the fifth-order solution: first same as last).
pub const A: [[f64; 6]; 6] = [
    [1.0 / 5.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0, 0.0],
    [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0, 0.0],
    [
        19372.0 / 6561.0,
        -25360.0 / 2187.0,
        64448.0 / 6561.0,
        -212.0 / 729.0,
        0.0,
        0.0,
    ],
    [
        9017.0 / 3168.0,
        -355.0 / 33.0,
        46732.0 / 5247.0,
        49.0 / 176.0,
        -5103.0 / 18656.0,
        0.0,
    ],
    [
        35.0 / 384.0,
        0.0,
        500.0 / 1113.0,
        125.0 / 192.0,
        -2187.0 / 6784.0,
        11.0 / 84.0,
    ],
];

/// Fifth-order minus embedded fourth-order weights, k1..k7.
pub const E: [f64; 7] = [
    71.0 / 57600.0,
    0.0,
    -71.0 / 16695.0,
    71.0 / 1920.0,
    -17253.0 / 339200.0,
    22.0 / 525.0,
    -1.0 / 40.0,
];

/// Dense-output weights of DOPRI5's continuous extension, k1..k7.
pub const D: [f64; 7] = [
    -12715105075.0 / 11282082432.0,
    0.0,
    87487479700.0 / 32700410799.0,
    -10690763975.0 / 1880347072.0,
    701980252875.0 / 199316789632.0,
    -1453857185.0 / 822651844.0,
    69997945.0 / 29380423.0,
];

/// The absolute tolerance is this times the relative one: the modal coordinates of a limit
/// cycle are of order one, so errors below 1e-3 rtol in a coordinate near zero do not count.
pub const ATOL_PER_RTOL: f64 = 1e-3;

const SAFETY: f64 = 0.9;
/// The step shrinks by at most 5 and grows by at most 10 per step.
const MAX_SHRINK: f64 = 5.0;
const MAX_GROWTH: f64 = 10.0;
/// Lund stabilisation (PI control) exponent of DOPRI5.
const BETA: f64 = 0.04;
const EXPONENT: f64 = 0.2 - BETA * 0.75;

/// Counters of the adaptive integrator.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct AdaptiveStats {
    pub accepted: u64,
    pub rejected: u64,
}

/// What the adaptive integrator keeps between its steps: its own time and state, which run
/// ahead of the simulation's reported (interpolated) state, and the last step's interpolant.
#[derive(Debug, Clone)]
pub struct Dopri {
    pub rtol: f64,
    /// Start over from the simulation's state at the next step (the right-hand side or the
    /// state changed discontinuously).
    pub restart: bool,
    pub tau: f64,
    /// [eta, eta'].
    pub y: Vec<f64>,
    pub y_new: Vec<f64>,
    pub y_stage: Vec<f64>,
    /// k1..k7; after an accepted step k1 holds its k7 (first same as last).
    pub k: [Vec<f64>; 7],
    /// Dense-output coefficients of the last accepted step, which spans [tau - h_last, tau].
    pub dense: [Vec<f64>; 5],
    pub h_last: f64,
    /// The next step to try (0: not yet chosen).
    pub h: f64,
    pub err_old: f64,
    pub last_rejected: bool,
    pub stats: AdaptiveStats,
}

impl Dopri {
    pub fn new(rtol: f64, dimension: usize) -> Dopri {
        Dopri {
            rtol,
            restart: true,
            tau: 0.0,
            y: vec![0.0; dimension],
            y_new: vec![0.0; dimension],
            y_stage: vec![0.0; dimension],
            k: std::array::from_fn(|_| vec![0.0; dimension]),
            dense: std::array::from_fn(|_| vec![0.0; dimension]),
            h_last: 0.0,
            h: 0.0,
            err_old: 1e-4,
            last_rejected: false,
            stats: AdaptiveStats::default(),
        }
    }

    /// Fills `y_stage` with y + h sum_j a_sj k_j for stage s (2..=7, the 7th being y_new).
    pub fn stage_point(&mut self, stage: usize, h: f64) {
        self.y_stage.copy_from_slice(&self.y);
        for (j, a) in A[stage - 2].iter().enumerate().take(stage - 1) {
            if *a == 0.0 {
                continue;
            }
            let ha = h * a;
            for (s, k) in self.y_stage.iter_mut().zip(&self.k[j]) {
                *s += ha * k;
            }
        }
    }

    /// RMS of the local error estimate over the tolerance (accept at <= 1). The state is two
    /// blocks, displacements and rates (`blocks` equal parts); each component's error counts
    /// against its block's largest magnitude, not its own: every modal coordinate adds to the
    /// deflection, and a coordinate near zero must not be held to a relative tolerance.
    pub fn error_norm(&self, h: f64, blocks: usize) -> f64 {
        let atol = self.rtol * ATOL_PER_RTOL;
        let n = self.y.len();
        let block = (n / blocks.max(1)).max(1);
        let mut sum = 0.0;
        for range in (0..n).step_by(block).map(|s| s..(s + block).min(n)) {
            let largest = range
                .clone()
                .map(|i| self.y[i].abs().max(self.y_new[i].abs()))
                .fold(0.0, f64::max);
            let scale = atol + self.rtol * largest;
            for i in range {
                let mut e = 0.0;
                for (j, w) in E.iter().enumerate() {
                    e += w * self.k[j][i];
                }
                let r = h * e / scale;
                sum += r * r;
            }
        }
        (sum / n.max(1) as f64).sqrt()
    }

    /// The factor the step is divided by after an error `err`: DOPRI5's PI controller.
    pub fn shrink_factor(&self, err: f64) -> f64 {
        if !err.is_finite() {
            return MAX_SHRINK;
        }
        let fac11 = err.powf(EXPONENT);
        (fac11 / self.err_old.powf(BETA) / SAFETY).clamp(1.0 / MAX_GROWTH, MAX_SHRINK)
    }

    /// After rejecting a step with error `err`: the factor without the PI history.
    pub fn reject_factor(err: f64) -> f64 {
        if !err.is_finite() {
            return MAX_SHRINK;
        }
        (err.powf(EXPONENT) / SAFETY).clamp(1.0, MAX_SHRINK)
    }

    /// Accepts the step of size h: builds the interpolant over it and moves to y_new.
    pub fn accept(&mut self, h: f64, err: f64) {
        for i in 0..self.y.len() {
            let y0 = self.y[i];
            let y1 = self.y_new[i];
            let diff = y1 - y0;
            let bspl = h * self.k[0][i] - diff;
            self.dense[0][i] = y0;
            self.dense[1][i] = diff;
            self.dense[2][i] = bspl;
            self.dense[3][i] = diff - h * self.k[6][i] - bspl;
            let mut d = 0.0;
            for (j, w) in D.iter().enumerate() {
                d += w * self.k[j][i];
            }
            self.dense[4][i] = h * d;
        }
        std::mem::swap(&mut self.y, &mut self.y_new);
        let [k1, _, _, _, _, _, k7] = &mut self.k;
        std::mem::swap(k1, k7);
        self.tau += h;
        self.h_last = h;
        self.err_old = err.max(1e-4);
        self.stats.accepted += 1;
    }

    /// The state at `tau` within the last accepted step, into `out`.
    pub fn interpolate(&self, tau: f64, out: &mut [f64]) {
        let theta = if self.h_last > 0.0 {
            ((tau - (self.tau - self.h_last)) / self.h_last).clamp(0.0, 1.0)
        } else {
            1.0
        };
        let theta1 = 1.0 - theta;
        for (i, o) in out.iter_mut().enumerate() {
            let d = &self.dense;
            *o = d[0][i]
                + theta * (d[1][i] + theta1 * (d[2][i] + theta * (d[3][i] + theta1 * d[4][i])));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One step of the pair on y' = f(y), driven the way the simulation drives it.
    fn step(d: &mut Dopri, h: f64, f: &dyn Fn(&[f64], &mut [f64])) -> f64 {
        for s in 2..=7 {
            d.stage_point(s, h);
            let mut k = std::mem::take(&mut d.k[s - 1]);
            f(&d.y_stage, &mut k);
            d.k[s - 1] = k;
            if s == 7 {
                d.y_new.copy_from_slice(&d.y_stage);
            }
        }
        d.error_norm(h, 1)
    }

    fn oscillator(y: &[f64], out: &mut [f64]) {
        out[0] = y[1];
        out[1] = -y[0];
    }

    fn start(h: f64) -> Dopri {
        let mut d = Dopri::new(1e-6, 2);
        d.y.copy_from_slice(&[1.0, 0.0]);
        oscillator(&[1.0, 0.0], &mut d.k[0]);
        d.h = h;
        d
    }

    /// Each row of the tableau sums to its node, and the weights are consistent: the pair is
    /// exact on y' = 1 and its error estimate vanishes there.
    #[test]
    fn tableau_is_consistent() {
        for (s, row) in A.iter().enumerate() {
            let c = if s + 1 < C.len() { C[s + 1] } else { 1.0 };
            assert!((row.iter().sum::<f64>() - c).abs() < 1e-14, "row {}", s + 2);
        }
        assert!(E.iter().sum::<f64>().abs() < 1e-15);
        assert!((D.iter().sum::<f64>()).abs() < 1e-12);
    }

    /// On the harmonic oscillator the fifth-order solution's error falls by 2^5 when h halves
    /// (local error h^6, measured over a fixed span), and the interpolant is fourth-order
    /// accurate inside the step: its error falls by at least 2^4.5 per halving.
    #[test]
    fn orders_of_the_solution_and_the_interpolant() {
        let run = |h: f64| {
            let mut d = start(h);
            let steps = (1.0 / h).round() as usize;
            let mut worst_dense = 0.0f64;
            for _ in 0..steps {
                step(&mut d, h, &oscillator);
                d.accept(h, 0.5);
                let mid = d.tau - 0.37 * h;
                let mut y = [0.0; 2];
                d.interpolate(mid, &mut y);
                worst_dense = worst_dense.max((y[0] - mid.cos()).abs());
            }
            ((d.y[0] - d.tau.cos()).abs(), worst_dense)
        };
        let (e1, d1) = run(0.1);
        let (e2, d2) = run(0.05);
        let order = (e1 / e2).log2();
        let dense_order = (d1 / d2).log2();
        assert!((order - 5.0).abs() < 0.3, "global order {order}");
        assert!(dense_order > 4.5, "dense-output order {dense_order}");
    }

    /// The error estimate is of order h^5 (and so falls by 2^5 when h halves) and the controller shrinks a step whose error is
    /// above tolerance and grows one below.
    #[test]
    fn error_estimate_and_controller() {
        // Started where neither coordinate is near zero, so the tolerance scale is the same
        // for both steps.
        let mut d = start(0.1);
        d.y.copy_from_slice(&[1.0, 1.0]);
        oscillator(&[1.0, 1.0], &mut d.k[0]);
        let e1 = step(&mut d, 0.1, &oscillator);
        let e2 = step(&mut d, 0.05, &oscillator);
        let ratio = (e1 / e2).log2();
        assert!((ratio - 5.0).abs() < 0.6, "estimate order {ratio}");
        assert!(d.shrink_factor(10.0) > 1.0);
        assert!(d.shrink_factor(1e-3) < 1.0);
        assert_eq!(Dopri::reject_factor(f64::NAN), MAX_SHRINK);
    }
}
