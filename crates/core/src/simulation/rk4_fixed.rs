//! The RK4 step of `rk4` as one function for the basis sizes the program runs most, on x86_64
//! CPUs with AVX2 and FMA: N, the pairs and C's slab width known at compile time, the stages
//! on the stack, and the whole step compiled for those features. Between a step's four
//! right-hand sides the general step goes through the tensor's dispatch, the plant's length
//! checks and its scratch vectors each time; in the note basis's `lambda-max` scan that glue
//! cost about as much as the linear part of the right-hand side. Every sum is formed as in
//! `Rk4::step`, `Plant::rate` and `CubicTensor::force`, in the same order and with the same
//! operations, so the same bits: fused multiply-adds only in C's product, where the force has
//! them too (Rust never fuses `a * b + c` by itself, so the rest stays as the general path
//! rounds it). Elsewhere (other CPUs, wasm32) the general step runs: a portable form of this
//! step made the browser's first frame come later (2027-2050 ms against 1786 ms).

use crate::modal::{small_force_with, SmallBasis};

use super::control_loop::ControlLoop;
use super::equations::{Equations, State};
use super::plant::{linear_rate_of, LinearPart, Plant};

/// One RK4 step of `h` (tau) when the basis has a kernel here; false (nothing changed)
/// otherwise (other sizes, or a force with quadratic terms), for the general step.
pub(super) fn step(eqs: &mut Equations, state: &mut State, h: f64) -> bool {
    let plant = &eqs.plant;
    // Quadratic terms (an unsymmetric lay-up or one-face actuators) take the general step.
    if !plant.modal.cubic.quadratic.is_empty() {
        return false;
    }
    let Some((basis, _)) = plant.modal.cubic.small_basis() else {
        return false;
    };
    let n = plant.modal.n;
    // The kernels read and write exactly these lengths.
    if basis.sizes().0 != n
        || state.eta.len() != n
        || state.vel.len() != n
        || plant.k_t.len() != n * n
        || plant.c_t.len() != n * n
        || plant.load.len() < n
        || plant.f.len() < n
    {
        return false;
    }
    match basis {
        SmallBasis::Six => step_n::<6, 21, 24, 24>(eqs, state, h),
        SmallBasis::SixNarrow => step_n::<6, 21, 24, 8>(eqs, state, h),
        SmallBasis::Eight => step_n::<8, 36, 48, 16>(eqs, state, h),
        SmallBasis::Twelve => step_n::<12, 78, 80, 16>(eqs, state, h),
        SmallBasis::Sixteen => step_n::<16, 136, 144, 16>(eqs, state, h),
    }
}

/// The whole step where the CPU has AVX2 and FMA; false elsewhere (the general step runs).
fn step_n<const N: usize, const NP: usize, const NPAD: usize, const LANES: usize>(
    eqs: &mut Equations,
    state: &mut State,
    h: f64,
) -> bool {
    if !(std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma"))
    {
        return false;
    }
    // SAFETY: the CPU has the features the function is compiled for (checked above).
    unsafe { step_avx2::<N, NP, NPAD, LANES>(eqs, state, h) }
}

/// g = C x over C's slabs, as `CubicTensor::force` forms it on this CPU.
trait SlabProduct {
    /// # Safety
    /// The CPU has the features the implementation is compiled for (`Fused`: AVX2 and FMA).
    unsafe fn apply(slabs: &[f64], x: &[f64], g: &mut [f64]);
}

/// With AVX2 and FMA: `small_force_avx2`'s product.
struct Fused<const LANES: usize>;

impl<const LANES: usize> SlabProduct for Fused<LANES> {
    #[inline(always)]
    unsafe fn apply(slabs: &[f64], x: &[f64], g: &mut [f64]) {
        // SAFETY: the caller's promise (the CPU has AVX2 and FMA).
        unsafe { crate::pair_product::slab_product_avx2::<LANES>(slabs, x, g) }
    }
}

#[target_feature(enable = "avx2,fma")]
unsafe fn step_avx2<const N: usize, const NP: usize, const NPAD: usize, const LANES: usize>(
    eqs: &mut Equations,
    state: &mut State,
    h: f64,
) -> bool {
    // SAFETY: this function runs only where the CPU has AVX2 and FMA (`step_n`).
    unsafe { step_with::<N, NP, NPAD, Fused<LANES>>(eqs, state, h) }
}

/// The scratch of one step's right-hand sides: the pairs, g and the force.
struct Scratch<const N: usize, const NPAD: usize> {
    x: [f64; NPAD],
    g: [f64; NPAD],
    f: [f64; N],
}

/// `Equations::rate` at (e, v): the force and the voltages there, then the rest of
/// `Plant::rate` with them.
///
/// # Safety
/// As `P::apply`.
#[inline(always)]
unsafe fn rate<const N: usize, const NP: usize, const NPAD: usize, P: SlabProduct>(
    plant: &Plant,
    control: &mut ControlLoop,
    slabs: &[f64],
    scratch: &mut Scratch<N, NPAD>,
    e: &[f64; N],
    v: &[f64; N],
) -> [f64; N] {
    let Scratch { x, g, f } = scratch;
    // SAFETY: the caller's promise.
    let product = |slabs: &[f64], x: &[f64], g: &mut [f64]| unsafe { P::apply(slabs, x, g) };
    small_force_with::<N, NP, NPAD>(slabs, e, f, x, g, product);
    // The force first: a law on the plant's own model (feedback linearisation) takes it
    // instead of evaluating it again, the same numbers as the general step's second one.
    control.evaluate_acting_with_force(&plant.modal, e, v, Some(&f[..]));
    let mut out = [0.0f64; N];
    let part = LinearPart {
        k_t: &plant.k_t,
        c_t: &plant.c_t,
        load: &plant.load,
        f: &f[..],
    };
    linear_rate_of::<N>(part, e, v, &mut out);
    plant.add_actuation(&control.acting, e, &mut out);
    out
}

/// The next stage's input y + c h k, for the state's two halves: the closure `advance` of
/// `Rk4::step`, with the same products.
#[inline(always)]
fn advance<const N: usize>(
    (eta, vel): (&[f64; N], &[f64; N]),
    c: f64,
    h: f64,
    kv: &[f64; N],
    ka: &[f64; N],
) -> ([f64; N], [f64; N]) {
    let (mut xe, mut xv) = ([0.0f64; N], [0.0f64; N]);
    for i in 0..N {
        xe[i] = eta[i] + c * h * kv[i];
        xv[i] = vel[i] + c * h * ka[i];
    }
    (xe, xv)
}

/// `Rk4::step` with `Equations::rate` inlined four times. False (nothing changed) where the
/// lengths `step` checked do not hold after all.
///
/// # Safety
/// As `P::apply`.
#[inline(always)]
unsafe fn step_with<const N: usize, const NP: usize, const NPAD: usize, P: SlabProduct>(
    eqs: &mut Equations,
    state: &mut State,
    h: f64,
) -> bool {
    let Equations { plant, control } = eqs;
    let (Some(eta), Some(vel), Some((_, slabs))) = (
        state.eta.first_chunk_mut::<N>(),
        state.vel.first_chunk_mut::<N>(),
        plant.modal.cubic.small_basis(),
    ) else {
        return false;
    };
    let mut scratch = Scratch::<N, NPAD> {
        x: [0.0; NPAD],
        g: [0.0; NPAD],
        f: [0.0; N],
    };
    // SAFETY (each `rate`): the caller's promise.
    let k1a = unsafe { rate::<N, NP, NPAD, P>(plant, control, slabs, &mut scratch, eta, vel) };
    let (xe, k2v) = advance((eta, vel), 0.5, h, vel, &k1a);
    let k2a = unsafe { rate::<N, NP, NPAD, P>(plant, control, slabs, &mut scratch, &xe, &k2v) };
    let (xe, k3v) = advance((eta, vel), 0.5, h, &k2v, &k2a);
    let k3a = unsafe { rate::<N, NP, NPAD, P>(plant, control, slabs, &mut scratch, &xe, &k3v) };
    let (xe, k4v) = advance((eta, vel), 1.0, h, &k3v, &k3a);
    let k4a = unsafe { rate::<N, NP, NPAD, P>(plant, control, slabs, &mut scratch, &xe, &k4v) };
    let sixth = h / 6.0;
    for i in 0..N {
        // eta first: its update reads k1v, the velocity before the step.
        eta[i] += sixth * (vel[i] + 2.0 * k2v[i] + 2.0 * k3v[i] + k4v[i]);
        vel[i] += sixth * (k1a[i] + 2.0 * k2a[i] + 2.0 * k3a[i] + k4a[i]);
    }
    // The last right-hand side's force, where `Plant::rate` leaves it.
    plant.f[..N].copy_from_slice(&scratch.f);
    plant.force_evaluations += 4;
    true
}

#[cfg(test)]
mod tests {
    use super::super::rk4::Rk4;
    use crate::analysis::BuiltCase;
    use crate::case::{Case, ControllerKind};
    use crate::experiment::simulation_for;

    /// The whole step for 6, 8, 12 and 16 modes against `Rk4::step` on the same state: the
    /// same bits of the state, of the last force and of the voltages over 200 steps from a
    /// large disturbance (w/h = 0.5 at lambda 900), open loop, with LQR and with feedback
    /// linearisation acting, and with LQR on one-face actuators' in-plane stiffness. A basis
    /// without a kernel here (24 modes) is left to the general step.
    #[test]
    fn the_whole_step_gives_the_bits_of_the_general_step() {
        for (mut case, count) in [
            (Case::paper_note_basis(), 6),
            (Case::paper(), 8),
            (Case::paper(), 12),
            (Case::paper(), 16),
        ] {
            case.modes.count = count;
            let Ok(built) = BuiltCase::build(&case) else {
                panic!("the {count}-mode case builds");
            };
            for (controller, one_face) in [
                (ControllerKind::None, false),
                (ControllerKind::Lqr, false),
                (ControllerKind::Fl, false),
                (ControllerKind::Lqr, true),
            ] {
                let mut run = case.run_spec().at_lambda(900.0);
                run.control.controller = controller;
                let Ok(mut sim) = simulation_for(&built, &run) else {
                    panic!("{count} modes, {controller:?}: the simulation builds");
                };
                sim.perturb(0.5);
                sim.switch_controller(controller != ControllerKind::None);
                if one_face {
                    let (n, channels) = (sim.eqs.plant.modal.n, sim.eqs.plant.modal.channels());
                    sim.eqs.plant.kgv = (0..channels)
                        .map(|c| (0..n * n).map(|k| 1e-4 * ((k + c) as f64).sin()).collect())
                        .collect();
                }
                let (mut fixed_eqs, mut fixed_state) = (sim.eqs.clone(), sim.state.clone());
                let (mut eqs, mut state) = (sim.eqs.clone(), sim.state.clone());
                let mut general = Rk4::new(count);
                let h = sim.dt();
                let available = std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma");
                if !available {
                    assert!(!super::step(&mut fixed_eqs, &mut fixed_state, h));
                    continue;
                }
                for step in 0..200 {
                    assert!(
                        super::step(&mut fixed_eqs, &mut fixed_state, h),
                        "{count} modes have a whole step"
                    );
                    general.step(&mut eqs, &mut state, h);
                    for (a, b) in fixed_state
                        .eta
                        .iter()
                        .chain(&fixed_state.vel)
                        .zip(state.eta.iter().chain(&state.vel))
                    {
                        assert_eq!(
                            a.to_bits(),
                            b.to_bits(),
                            "{count} modes, {controller:?}, one-face {one_face}, step {step}"
                        );
                    }
                }
                assert_eq!(
                    fixed_eqs.plant.force_evaluations,
                    eqs.plant.force_evaluations
                );
                assert_eq!(
                    bits_of(&fixed_eqs.plant.f),
                    bits_of(&eqs.plant.f),
                    "the last force"
                );
                assert_eq!(
                    bits_of(&fixed_eqs.control.acting),
                    bits_of(&eqs.control.acting),
                    "the last voltages"
                );
                let acting = eqs.control.acting.iter().any(|v| *v != 0.0);
                assert_eq!(
                    acting,
                    controller != ControllerKind::None,
                    "{count} modes, {controller:?}: the voltages act"
                );
            }
        }
        let mut case = Case::paper();
        case.modes.count = 24;
        let Ok(built) = BuiltCase::build(&case) else {
            panic!("the 24-mode case builds");
        };
        let Ok(sim) = simulation_for(&built, &case.run_spec().at_lambda(900.0)) else {
            panic!("the 24-mode simulation builds");
        };
        let (mut eqs, mut state) = (sim.eqs.clone(), sim.state.clone());
        assert!(!super::step(&mut eqs, &mut state, sim.dt()), "24 modes");
        assert_eq!(
            bits_of(&state.eta),
            bits_of(&sim.state.eta),
            "24 modes: unchanged"
        );
    }

    fn bits_of(v: &[f64]) -> Vec<u64> {
        v.iter().map(|x| x.to_bits()).collect()
    }
}
