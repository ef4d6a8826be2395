//! Benchmarks of the core: model building, one nonlinear force evaluation, time integration.
//! Run with `cargo bench`; the README and closing notes quote these numbers.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use panel_flutter_core::analysis::BuiltCase;
use panel_flutter_core::case::{Case, ControllerKind, IntegratorKind, ModeSelection};
use panel_flutter_core::experiment::simulation_for;

fn build(c: &mut Criterion) {
    let paper = Case::paper_note_basis();
    c.bench_function(
        "build default model (12x6, assembly + modes + modal model)",
        |b| b.iter(|| BuiltCase::build(black_box(&paper)).expect("build")),
    );
    let fine = paper
        .with_overrides(&["mesh.nx=48".into(), "mesh.ny=24".into()])
        .expect("case");
    let mut group = c.benchmark_group("fine");
    group.sample_size(10);
    group.bench_function("build 48x24 model", |b| {
        b.iter(|| BuiltCase::build(black_box(&fine)).expect("build"))
    });
    group.finish();
}

fn force(c: &mut Criterion) {
    let built = BuiltCase::build(&Case::paper_note_basis()).expect("build");
    let cubic = &built.modal.cubic;
    let eta: Vec<f64> = (0..cubic.n).map(|i| 0.3 / (1.0 + i as f64)).collect();
    let mut f = vec![0.0; cubic.n];
    let mut t = vec![0.0; cubic.n * cubic.n];
    let mut work = cubic.work();
    c.bench_function("nonlinear modal force, 6 modes", |b| {
        b.iter(|| cubic.force(black_box(&eta), &mut f, &mut work))
    });
    c.bench_function("nonlinear modal force and tangent, 6 modes", |b| {
        b.iter(|| cubic.force_and_tangent(black_box(&eta), &mut f, &mut t, &mut work))
    });
    // The force's cost against its count of multiply-adds, (N(N+1)/2)^2 for g = C x: criterion
    // prints the rate as "thrpt" in elements (multiply-adds) per second, to set beside the
    // core's peak of fused multiply-adds (docs/benchmarks.md).
    let mut group = c.benchmark_group("force by basis size");
    for n in [6, 12, 24, 32, 40] {
        let mut case = Case::paper_note_basis();
        case.modes.count = n;
        case.modes.selection = ModeSelection::Coalescence;
        let built = BuiltCase::build(&case).expect("build");
        let cubic = &built.modal.cubic;
        let eta: Vec<f64> = (0..n).map(|i| 0.3 / (1.0 + i as f64)).collect();
        let mut f = vec![0.0; n];
        let mut work = cubic.work();
        let pairs = n * (n + 1) / 2;
        let multiply_adds = pairs * pairs;
        group.throughput(Throughput::Elements(multiply_adds as u64));
        group.bench_function(format!("{n} modes ({multiply_adds} multiply-adds)"), |b| {
            b.iter(|| cubic.force(black_box(&eta), &mut f, &mut work))
        });
    }
    group.finish();
}

fn integrate(c: &mut Criterion) {
    let mut group = c.benchmark_group("integrate");
    group.sample_size(10);
    for integrator in [
        IntegratorKind::Newmark,
        IntegratorKind::Rk4,
        IntegratorKind::Adaptive,
    ] {
        let mut case = Case::paper_note_basis();
        case.simulation.integrator = integrator;
        let built = BuiltCase::build(&case).expect("build");
        let run = case.run_spec();
        // Settle into the limit cycle first (setup, not timed), then time one second of
        // physical time from there.
        let one_second_tau = built.model.omega0;
        group.bench_function(
            format!("default panel, lambda 900, 1 s of limit cycle, {integrator:?}"),
            |b| {
                b.iter_batched(
                    || {
                        let mut sim = simulation_for(&built, &run).expect("sim");
                        sim.advance_to(60.0).expect("settle");
                        sim
                    },
                    |mut sim| {
                        let end = sim.tau() + one_second_tau;
                        sim.advance_to(end).expect("run");
                        black_box(sim.w_over_h())
                    },
                    criterion::BatchSize::LargeInput,
                )
            },
        );
        let iso = {
            let mut c = Case::isotropic_square();
            c.aero.ca = 0.01;
            c.simulation.integrator = integrator;
            c
        };
        let built_iso = BuiltCase::build(&iso).expect("build");
        let run_iso = iso.run_spec();
        group.bench_function(
            format!("isotropic square, lambda 800, tau 0..100, {integrator:?}"),
            |b| {
                b.iter(|| {
                    let mut sim = simulation_for(&built_iso, &run_iso).expect("sim");
                    sim.advance_to(100.0).expect("run");
                    black_box(sim.w_over_h())
                })
            },
        );
    }
    group.finish();
}

fn lambda_max_search(c: &mut Criterion) {
    let mut group = c.benchmark_group("control");
    group.sample_size(10);
    for kind in [ControllerKind::Lqr, ControllerKind::Fl] {
        let mut case = Case::paper_note_basis();
        case.control.controller = kind;
        let built = BuiltCase::build(&case).expect("build");
        let run = case.run_spec();
        // The full-interval scan of `lambda-max`: lambda_cr to 1500 at 1 % of lambda_cr.
        let options = panel_flutter_core::experiment::LambdaMaxOptions::default();
        group.bench_function(
            format!("lambda-max scan to 1500, {kind:?}, default panel"),
            |b| {
                b.iter(|| {
                    black_box(
                        panel_flutter_core::experiment::lambda_max(
                            &built,
                            &run,
                            &options,
                            &panel_flutter_core::run_control::RunControl::silent(),
                        )
                        .expect("search")
                        .lambda_max,
                    )
                })
            },
        );
    }
    // One trial of the scan in the large bases the converged answers need (docs/benchmarks.md,
    // "Large bases"): the note's experiment at lambda 600, one switch-on phase.
    for (selection, count) in [
        (ModeSelection::Coalescence, 24),
        (ModeSelection::Lowest, 32),
    ] {
        let mut case = Case::paper_note_basis();
        case.control.controller = ControllerKind::Lqr;
        case.modes.selection = selection;
        case.modes.count = count;
        let built = BuiltCase::build(&case).expect("build");
        let run = case.run_spec();
        group.bench_function(
            format!("one lambda-max trial at lambda 600, LQR, {count} {selection:?} modes"),
            |b| {
                b.iter(|| {
                    black_box(
                        panel_flutter_core::experiment::note_experiment(
                            &built,
                            &run,
                            600.0,
                            1,
                            panel_flutter_core::experiment::NoteDetail::Outcome,
                        )
                        .expect("trial")
                        .suppressed_fraction,
                    )
                })
            },
        );
    }
    group.finish();
}

/// Time per step of a run that LQR has suppressed (the state decays towards zero) against the
/// open-loop limit cycle: equal when the decayed state is kept out of subnormal numbers.
fn suppressed_against_open_loop(c: &mut Criterion) {
    let mut group = c.benchmark_group("suppressed run");
    group.sample_size(10);
    for kind in [ControllerKind::None, ControllerKind::Lqr] {
        let mut case = Case::paper_note_basis();
        case.control.controller = kind;
        let built = BuiltCase::build(&case).expect("build");
        let run = case.run_spec();
        group.bench_function(
            format!("1000 tau at lambda 900, {kind:?} from the start"),
            |b| {
                b.iter(|| {
                    let mut sim = simulation_for(&built, &run).expect("sim");
                    sim.switch_controller(true);
                    sim.advance_to(1000.0).expect("run");
                    black_box(sim.w_over_h())
                })
            },
        );
    }
    group.finish();
}

/// The explorer's cheapest and most common studies on the default panel: the root loci on the
/// app's grid, and one lambda_max readout (a V_max curve point or a map cell).
fn explorer_studies(c: &mut Criterion) {
    use panel_flutter_core::explorer::{run_study_on, LociSpec, Study, StudyControl};
    let mut group = c.benchmark_group("explorer");
    group.sample_size(10);
    let case = Case::paper_note_basis();
    let built = BuiltCase::build(&case).expect("build");
    let control = StudyControl::silent();
    let studies = [
        (
            "root loci 0:1200:5, three loops",
            Study::Loci(LociSpec::default()),
        ),
        (
            "lambda_max readout, LQR",
            Study::LambdaMax {
                controller: ControllerKind::Lqr,
            },
        ),
    ];
    for (name, study) in studies {
        group.bench_function(name, |b| {
            b.iter(|| black_box(run_study_on(&built, &case, &study, &control).expect("study")))
        });
    }
    group.finish();
}

criterion_group!(
    benches,
    build,
    force,
    integrate,
    lambda_max_search,
    suppressed_against_open_loop,
    explorer_studies
);
criterion_main!(benches);
