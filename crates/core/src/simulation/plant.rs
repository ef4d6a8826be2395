//! The plant: the reduced model at the current lambda and T0, its linear operators laid out
//! for the time loop, and the nonlinear force with its scratch.

use crate::modal::{CubicWork, ModalModel};

use super::flatten;

/// The simulated structure and flow (the true model, whatever the controller was designed on).
#[derive(Debug, Clone)]
pub(super) struct Plant {
    pub modal: ModalModel,
    pub lambda: f64,
    pub t0: f64,
    // Linear operators at the current lambda and T0, row-major.
    pub k: Vec<f64>,
    pub c: Vec<f64>,
    /// K and C transposed (column-major), for the right-hand side.
    pub k_t: Vec<f64>,
    pub c_t: Vec<f64>,
    pub load: Vec<f64>,
    /// Per-volt geometric stiffness of each channel's in-plane actuation, row-major (one-face
    /// PZT; empty otherwise).
    pub kgv: Vec<Vec<f64>>,
    // Scratch of the nonlinear force and its tangent.
    pub work: CubicWork,
    pub f: Vec<f64>,
    pub tangent: Vec<f64>,
    /// Evaluations of the nonlinear force (the cost of a right-hand side), since the start.
    pub force_evaluations: u64,
}

impl Plant {
    pub fn new(modal: ModalModel, lambda: f64, t0: f64) -> Plant {
        let n = modal.n;
        let mut plant = Plant {
            lambda,
            t0,
            k: Vec::new(),
            c: Vec::new(),
            k_t: Vec::new(),
            c_t: Vec::new(),
            load: Vec::new(),
            kgv: modal.kgv.iter().map(flatten).collect(),
            work: modal.cubic.work(),
            f: vec![0.0; n],
            tangent: vec![0.0; n * n],
            force_evaluations: 0,
            modal,
        };
        plant.update_operators();
        plant
    }

    /// K, C and the thermal load at the current lambda and T0.
    pub fn update_operators(&mut self) {
        let (k, c) = (
            self.modal.stiffness(self.lambda, self.t0),
            self.modal.damping(self.lambda),
        );
        self.k = flatten(&k);
        self.c = flatten(&c);
        self.k_t = flatten(&k.transpose());
        self.c_t = flatten(&c.transpose());
        self.load = self.modal.thermal.iter().map(|v| v * self.t0).collect();
    }

    /// sum_c V_c (kgv_c eta)_i: the stiffness of one-face actuators' in-plane push.
    pub fn actuation_stiffness(&self, acting: &[f64], i: usize, eta: &[f64]) -> f64 {
        let n = eta.len();
        self.kgv
            .iter()
            .zip(acting)
            .filter(|(_, v)| **v != 0.0)
            .map(|(k, v)| v * (0..n).map(|j| k[i * n + j] * eta[j]).sum::<f64>())
            .sum()
    }

    /// eta'' = -C eta' - (K + sum_c V_c K_GV,c) eta - f(eta) + load + B V, with the
    /// voltages `acting` at (eta, eta').
    pub fn rate(&mut self, acting: &[f64], eta: &[f64], vel: &[f64], out: &mut [f64]) {
        let n = self.modal.n;
        self.modal.cubic.force(eta, &mut self.f, &mut self.work);
        self.force_evaluations += 1;
        let (eta, vel) = (&eta[..n], &vel[..n]);
        let out = &mut out[..n];
        if !self.linear_rate_fixed(eta, vel, out) {
            self.linear_rate(eta, vel, out);
        }
        self.add_actuation(acting, eta, out);
    }

    /// out += B V - sum_c V_c K_GV,c eta, where any voltage is not zero. The test is inlined
    /// into every right-hand side; the sums, needed only with the controller on, are not.
    #[inline(always)]
    pub fn add_actuation(&self, acting: &[f64], eta: &[f64], out: &mut [f64]) {
        if acting.iter().any(|v| *v != 0.0) {
            self.add_nonzero_actuation(acting, eta, out);
        }
    }

    #[inline(never)]
    fn add_nonzero_actuation(&self, acting: &[f64], eta: &[f64], out: &mut [f64]) {
        let n = self.modal.n;
        // The modal input is stored by columns: channel ch's loads are contiguous.
        let input = self.modal.input.as_slice();
        for (i, o) in out.iter_mut().enumerate() {
            // Without one-face actuators the stiffness term is an empty sum, -0.0, negated.
            let mut s = if self.kgv.is_empty() {
                0.0
            } else {
                -self.actuation_stiffness(acting, i, eta)
            };
            for (column, v) in input.chunks_exact(n).zip(acting) {
                s += column[i] * v;
            }
            *o += s;
        }
    }

    /// out = load - f - K eta - C eta': for each i, out_i = load_i - f_i, then
    /// out_i -= K_ij eta_j + C_ij eta'_j for j = 0..N in order.
    fn linear_rate(&self, eta: &[f64], vel: &[f64], out: &mut [f64]) {
        let n = eta.len();
        for ((o, l), f) in out.iter_mut().zip(&self.load).zip(&self.f) {
            *o = l - f;
        }
        // By columns of K and C (stored transposed): independent lanes, so it vectorises.
        for j in 0..n {
            let (kj, cj) = (&self.k_t[j * n..(j + 1) * n], &self.c_t[j * n..(j + 1) * n]);
            let (e, v) = (eta[j], vel[j]);
            for ((o, k), c) in out.iter_mut().zip(kj).zip(cj) {
                *o -= k * e + c * v;
            }
        }
    }

    /// `linear_rate` for the basis sizes the program runs most, with N known to the compiler
    /// (the same sums in the same order, in registers); false (nothing written) for others.
    fn linear_rate_fixed(&self, eta: &[f64], vel: &[f64], out: &mut [f64]) -> bool {
        let n = eta.len();
        // The kernels read and write exactly these lengths.
        if self.k_t.len() != n * n
            || self.c_t.len() != n * n
            || self.load.len() < n
            || self.f.len() < n
            || vel.len() < n
            || out.len() < n
        {
            return false;
        }
        let part = LinearPart {
            k_t: &self.k_t,
            c_t: &self.c_t,
            load: &self.load,
            f: &self.f,
        };
        match eta.len() {
            6 => linear_rate_n::<6>(part, eta, vel, out),
            8 => linear_rate_n::<8>(part, eta, vel, out),
            12 => linear_rate_n::<12>(part, eta, vel, out),
            16 => linear_rate_n::<16>(part, eta, vel, out),
            _ => return false,
        }
        true
    }

    /// w/h at the observation point of modal values (eta or its rate).
    pub fn observed(&self, modal_values: &[f64]) -> f64 {
        self.modal
            .observation
            .iter()
            .zip(modal_values)
            .map(|(o, e)| o * e)
            .sum()
    }
}

/// The operands of the linear part, as `Plant` stores them: K and C transposed, the load and
/// the nonlinear force.
#[derive(Clone, Copy)]
pub(super) struct LinearPart<'a> {
    pub k_t: &'a [f64],
    pub c_t: &'a [f64],
    pub load: &'a [f64],
    pub f: &'a [f64],
}

/// `linear_rate_of` in 4-wide registers where the CPU has AVX2 (the same sums).
fn linear_rate_n<const N: usize>(part: LinearPart, eta: &[f64], vel: &[f64], out: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has the feature the function is compiled for (checked above).
            unsafe { linear_rate_avx2::<N>(part, eta, vel, out) };
            return;
        }
    }
    linear_rate_of::<N>(part, eta, vel, out);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn linear_rate_avx2<const N: usize>(
    part: LinearPart,
    eta: &[f64],
    vel: &[f64],
    out: &mut [f64],
) {
    linear_rate_of::<N>(part, eta, vel, out)
}

#[inline(always)]
pub(super) fn linear_rate_of<const N: usize>(
    part: LinearPart,
    eta: &[f64],
    vel: &[f64],
    out: &mut [f64],
) {
    let (Some(k_t), Some(c_t), Some(load), Some(f), Some(eta), Some(vel), Some(out)) = (
        part.k_t.get(..N * N),
        part.c_t.get(..N * N),
        part.load.first_chunk::<N>(),
        part.f.first_chunk::<N>(),
        eta.first_chunk::<N>(),
        vel.first_chunk::<N>(),
        out.first_chunk_mut::<N>(),
    ) else {
        return;
    };
    let mut acc = [0.0f64; N];
    for ((a, l), f) in acc.iter_mut().zip(load).zip(f) {
        *a = l - f;
    }
    for ((kj, cj), (&e, &v)) in k_t
        .chunks_exact(N)
        .zip(c_t.chunks_exact(N))
        .zip(eta.iter().zip(vel))
    {
        for ((a, k), c) in acc.iter_mut().zip(kj).zip(cj) {
            *a -= k * e + c * v;
        }
    }
    *out = acc;
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The kernels for 6, 8, 12 and 16 modes form the general loop's sums in its order: the
    /// same bits.
    #[test]
    fn the_small_basis_linear_rate_gives_the_same_bits() {
        for n in [6, 8, 12, 16] {
            let entry = |k: usize, scale: f64| ((0.37 * k as f64).sin() + 0.1) * scale;
            let k_t: Vec<f64> = (0..n * n).map(|k| entry(k, 1e3)).collect();
            let c_t: Vec<f64> = (0..n * n).map(|k| entry(k + 11, 2.0)).collect();
            let load: Vec<f64> = (0..n).map(|k| entry(k + 3, 0.5)).collect();
            let f: Vec<f64> = (0..n).map(|k| entry(k + 5, 30.0)).collect();
            let eta: Vec<f64> = (0..n).map(|k| entry(k + 7, 1.0)).collect();
            let vel: Vec<f64> = (0..n).map(|k| entry(k + 13, 40.0)).collect();
            let mut general = vec![0.0; n];
            for ((o, l), f) in general.iter_mut().zip(&load).zip(&f) {
                *o = l - f;
            }
            for j in 0..n {
                for (i, o) in general.iter_mut().enumerate() {
                    *o -= k_t[j * n + i] * eta[j] + c_t[j * n + i] * vel[j];
                }
            }
            let mut fixed = vec![f64::NAN; n];
            let part = LinearPart {
                k_t: &k_t,
                c_t: &c_t,
                load: &load,
                f: &f,
            };
            match n {
                6 => linear_rate_n::<6>(part, &eta, &vel, &mut fixed),
                8 => linear_rate_n::<8>(part, &eta, &vel, &mut fixed),
                12 => linear_rate_n::<12>(part, &eta, &vel, &mut fixed),
                _ => linear_rate_n::<16>(part, &eta, &vel, &mut fixed),
            }
            for i in 0..n {
                assert_eq!(
                    fixed[i].to_bits(),
                    general[i].to_bits(),
                    "{n} modes, row {i}"
                );
            }
        }
    }

    /// The right-hand side as `rate` formed it before the kernels for small bases: the general
    /// linear loop and the actuators' term through the modal input's (row, channel) entries.
    fn reference_rate(plant: &Plant, acting: &[f64], eta: &[f64], vel: &[f64]) -> Vec<f64> {
        let n = plant.modal.n;
        let mut f = vec![0.0; n];
        let mut work = plant.modal.cubic.work();
        plant.modal.cubic.force(eta, &mut f, &mut work);
        let mut out: Vec<f64> = (0..n).map(|i| plant.load[i] - f[i]).collect();
        for j in 0..n {
            for (i, o) in out.iter_mut().enumerate() {
                *o -= plant.k_t[j * n + i] * eta[j] + plant.c_t[j * n + i] * vel[j];
            }
        }
        if acting.iter().any(|v| *v != 0.0) {
            for (i, o) in out.iter_mut().enumerate() {
                let mut s = -plant.actuation_stiffness(acting, i, eta);
                for (ch, v) in acting.iter().enumerate() {
                    s += plant.modal.input[(i, ch)] * v;
                }
                *o += s;
            }
        }
        out
    }

    /// `rate` on the note's 6-mode basis, the default 12 modes and 24 (the general path), with
    /// no voltage, with one, and with one-face actuators' in-plane stiffness: the bits of the
    /// right-hand side as it was formed before.
    #[test]
    fn the_right_hand_side_gives_the_same_bits_with_and_without_voltages() {
        use crate::analysis::BuiltCase;
        use crate::case::Case;
        for (mut case, count) in [
            (Case::paper_note_basis(), 6),
            (Case::paper(), 12),
            (Case::paper(), 24),
        ] {
            case.modes.count = count;
            let Ok(built) = BuiltCase::build(&case) else {
                panic!("the {count}-mode case builds");
            };
            let mut plant = Plant::new(built.modal.clone(), 950.0, 3.0);
            let n = plant.modal.n;
            let eta: Vec<f64> = (0..n).map(|i| 0.4 * (0.9 * i as f64 + 0.2).sin()).collect();
            let vel: Vec<f64> = (0..n).map(|i| 30.0 * (1.7 * i as f64).cos()).collect();
            let channels = plant.modal.channels();
            for (kgv, volts) in [(false, 0.0), (false, 137.5), (true, -88.0)] {
                if kgv {
                    plant.kgv = (0..channels)
                        .map(|c| (0..n * n).map(|k| 1e-4 * ((k + c) as f64).sin()).collect())
                        .collect();
                }
                let acting = vec![volts; channels];
                let mut out = vec![f64::NAN; n];
                plant.rate(&acting, &eta, &vel, &mut out);
                let reference = reference_rate(&plant, &acting, &eta, &vel);
                for i in 0..n {
                    assert_eq!(
                        out[i].to_bits(),
                        reference[i].to_bits(),
                        "{n} modes, {volts} V, one-face stiffness {kgv}: row {i}"
                    );
                }
            }
        }
    }
}
