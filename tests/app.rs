//! The app and its renderer with no GPU and no display (Mesa's lavapipe): an offscreen render
//! against a committed reference image, the whole app driven through its accessibility tree,
//! the worker's command handling and divergence report, and a Rerun recording read back.

mod common;

use std::path::PathBuf;

use common::image_difference;

use egui_kittest::kittest::Queryable;

use panel_flutter_app::{AppSettings, PanelApp};
use panel_flutter_core::analysis::BuiltCase;
use panel_flutter_core::case::{Case, ControllerKind};
use panel_flutter_core::experiment::{run, simulation_for, RunOptions};
use panel_flutter_core::explorer::StudyKind;
use panel_flutter_live::worker::{Command, ControllerSettings, Message, WorkerCore, WorkerThread};
use panel_flutter_live::LivePlot;

fn snapshot_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests")
        .join("snapshots")
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("panel-flutter-app-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn offscreen_render_of_the_first_mode_matches_the_reference_image() {
    let built = BuiltCase::build(&Case::paper()).unwrap();
    // The first mode with w/h = 1.5 at the observation point, the actuator at +60 % of V_max.
    let mut eta = vec![0.0; built.modal.n];
    eta[0] = 1.5 / built.modal.observation[0];
    let view = panel_flutter_scene::ViewSettings::default();
    assert!(view.multisampling, "the default view is multisampled");
    let image = panel_flutter_render::offscreen_panel_image(&built, &eta, 0.6, &view, 480, 300)
        .expect("offscreen render (is Mesa's lavapipe installed? scripts/install-system-deps.sh)");
    let reference = snapshot_dir().join("render_first_mode.png");
    if std::env::var_os("UPDATE_SNAPSHOTS").is_some() {
        image.save(&reference).unwrap();
    }
    let expected = image::open(&reference)
        .expect(
            "reference image tests/snapshots/render_first_mode.png (UPDATE_SNAPSHOTS=1 writes it)",
        )
        .to_rgba8();
    let (mean, bad) = image_difference(&image, &expected);
    image.save(scratch("render_first_mode.png")).unwrap();
    assert!(
        mean < 2.0 && bad < 0.005,
        "render differs from the reference: mean {mean:.2}/255, {:.2} % of pixels far off",
        100.0 * bad
    );
    // And it is not an empty frame: the red crest of the mode is there.
    let reddish = image
        .pixels()
        .filter(|p| p[0] > 150 && p[1] < 90 && p[2] < 100)
        .count();
    assert!(reddish > 500, "only {reddish} strongly red pixels");
}

/// The browser's 3-D view (egui's painter: the triangles projected and lit on the CPU, painted
/// far to near) against the wgpu renderer's (depth buffer, per-pixel lighting) on the same
/// deflected mode with contours, both without multisampling: the same picture but for the
/// edges, which egui's mesh leaves unsmoothed, and the lighting, interpolated per vertex.
#[test]
fn the_browsers_painter_draws_the_view_as_the_wgpu_renderer_does() {
    let built = BuiltCase::build(&Case::paper()).unwrap();
    let mut eta = vec![0.0; built.modal.n];
    eta[0] = 1.5 / built.modal.observation[0];
    eta[1] = -0.8 / built.modal.observation[0];
    let view = panel_flutter_scene::ViewSettings {
        multisampling: false,
        contours: true,
        ..Default::default()
    };
    let (width, height) = (480, 300);
    let gpu = panel_flutter_render::offscreen_panel_image(&built, &eta, 0.6, &view, width, height)
        .expect("offscreen render (is Mesa's lavapipe installed? scripts/install-system-deps.sh)");
    // The scene offscreen_panel_image draws.
    let sampler = panel_flutter_scene::SurfaceSampler::new(
        &built.model,
        &built.modal,
        panel_flutter_render::OFFSCREEN_SURFACE_SAMPLES,
    );
    let (geometry, u) = panel_flutter_render::offscreen_scene(
        &sampler,
        &eta,
        0.6,
        &view,
        width as f32 / height as f32,
    );
    let headless = panel_flutter_render::Headless::new().unwrap();
    let cpu = panel_flutter_render::ui::ui_image(&headless, width, height, 1.0, |ui| {
        let rect = ui.ctx().content_rect();
        ui.ctx()
            .layer_painter(eframe::egui::LayerId::background())
            .extend(panel_flutter_app::panel_mesh::panel_shapes(
                &geometry, &u, rect, false,
            ));
    })
    .unwrap();
    cpu.save(scratch("painter_view.png")).unwrap();
    gpu.save(scratch("wgpu_view.png")).unwrap();
    let (mean, bad) = image_difference(&cpu, &gpu);
    assert!(
        mean < 3.0 && bad < 0.02,
        "egui's painter differs from the wgpu renderer: mean {mean:.2}/255, {:.2} % of pixels far off",
        100.0 * bad
    );
}

/// Box-filters an sRGB image down by `k` in each direction, averaging in linear light as a
/// multisample resolve into an sRGB target does.
fn downsample(image: &image::RgbaImage, k: u32) -> image::RgbaImage {
    use panel_flutter_scene::colormap::{linear_to_srgb, srgb_to_linear};
    let to_linear = |c: u8| srgb_to_linear(f64::from(c) / 255.0);
    let to_srgb = |c: f64| (linear_to_srgb(c) * 255.0).round() as u8;
    let (w, h) = (image.width() / k, image.height() / k);
    image::RgbaImage::from_fn(w, h, |x, y| {
        let mut sum = [0.0f64; 3];
        for dy in 0..k {
            for dx in 0..k {
                let p = image.get_pixel(x * k + dx, y * k + dy);
                for c in 0..3 {
                    sum[c] += to_linear(p[c]);
                }
            }
        }
        let n = f64::from(k * k);
        image::Rgba([
            to_srgb(sum[0] / n),
            to_srgb(sum[1] / n),
            to_srgb(sum[2] / n),
            255,
        ])
    })
}

/// 4x multisampling approximates supersampling: against the same frame rendered at 4x the
/// size without multisampling and box-filtered down (16 samples a pixel), the multisampled
/// image is closer on the edges. The mesh lines are off: a 1-pixel line is 1 pixel at any size, so it cannot match a
/// downsampled one.
#[test]
fn multisampling_approaches_a_supersampled_render() {
    let built = BuiltCase::build(&Case::paper()).unwrap();
    let mut eta = vec![0.0; built.modal.n];
    eta[0] = 1.5 / built.modal.observation[0];
    eta[1] = -0.8 / built.modal.observation[0];
    let view = |multisampling| panel_flutter_scene::ViewSettings {
        show_mesh: false,
        multisampling,
        ..Default::default()
    };
    let render = |multisampling, w, h| {
        panel_flutter_render::offscreen_panel_image(&built, &eta, 0.0, &view(multisampling), w, h)
            .expect("offscreen render")
    };
    let reference = downsample(&render(false, 4 * 240, 4 * 160), 4);
    let msaa = render(true, 240, 160);
    let single = render(false, 240, 160);
    // Where either render is visibly off (more than 12/255 a channel on average): the
    // jagged silhouette and the lines. There the multisampled render's error is at most 80 %
    // of the single-sample one's (measured: 64 %).
    let off = |a: &image::Rgba<u8>, r: &image::Rgba<u8>| {
        (0..3)
            .map(|c| (f64::from(a[c]) - f64::from(r[c])).abs())
            .sum::<f64>()
    };
    let (mut single_error, mut msaa_error, mut count) = (0.0, 0.0, 0usize);
    for ((p, q), r) in single.pixels().zip(msaa.pixels()).zip(reference.pixels()) {
        let (e1, e4) = (off(p, r), off(q, r));
        if e1 > 36.0 || e4 > 36.0 {
            single_error += e1;
            msaa_error += e4;
            count += 1;
        }
    }
    msaa.save(scratch("render_msaa.png")).unwrap();
    single.save(scratch("render_single_sample.png")).unwrap();
    assert!(
        count > 100,
        "only {count} pixels differ: the picture is nearly empty"
    );
    assert!(
        msaa_error < 0.8 * single_error,
        "mean error on {count} edge pixels: 4x {:.1}, 1x {:.1}",
        msaa_error / count as f64,
        single_error / count as f64
    );
}

fn settings() -> AppSettings {
    AppSettings {
        playback: 0.002,
        ..AppSettings::default()
    }
}

#[test]
fn the_app_moves_lambda_and_switches_the_controller() {
    let mut harness = egui_kittest::Harness::builder()
        .with_size(eframe::egui::vec2(1280.0, 720.0))
        // The app's own theme (the harness defaults to dark).
        .with_theme(eframe::egui::Theme::Light)
        .wgpu()
        .build_eframe(|cc| PanelApp::with_settings(cc, settings()));
    let mut steps = 0;
    while harness.state().model().is_none() && steps < 400 {
        harness.run_steps(1);
        std::thread::sleep(std::time::Duration::from_millis(10));
        steps += 1;
    }
    let info = harness
        .state()
        .model()
        .expect("the worker built the model")
        .clone();
    let lambda_cr = info.lambda_cr.expect("flutter boundary");
    harness.run_steps(3);
    harness.get_by_label(&format!("lambda_cr = {lambda_cr:.1}"));
    // The converged lambda_cr beside it; the default basis (12 coalescence modes) is within
    // 2 % of it, so no truncation warning.
    let (converged, _) = info
        .lambda_cr_converged
        .clone()
        .expect("converged lambda_cr");
    assert!(
        (converged - lambda_cr).abs() < 0.02 * converged,
        "{converged} vs {lambda_cr}"
    );
    harness.get_by_label(&format!("converged: {converged:.1} (32 lowest modes)"));
    assert!(harness
        .query_by_label_contains("warning: the chosen modal basis")
        .is_none());
    // Above lambda_cr the linear panel is stable again for a stretch (about 400 to 490).
    let [stable_from, stable_to] = *info
        .restabilised
        .first()
        .expect("the default panel is stable again above lambda_cr");
    harness
        .get_by_role_and_label(
            eframe::egui::accesskit::Role::Slider,
            "lambda (dynamic pressure)",
        )
        .set_value_accesskit((0.5 * (stable_from + stable_to)).round());
    harness.run_steps(3);
    harness.get_by_label_contains("above lambda_cr but stable again here");
    harness
        .get_by_role_and_label(
            eframe::egui::accesskit::Role::Slider,
            "lambda (dynamic pressure)",
        )
        .set_value_accesskit(150.0);
    harness.run_steps(3);
    harness.get_by_label("lambda = 150");
    harness.get_by_label_contains("below lambda_cr: the panel is stable");
    harness
        .get_by_role_and_label(
            eframe::egui::accesskit::Role::Slider,
            "lambda (dynamic pressure)",
        )
        .set_value_accesskit(900.0);
    harness.run_steps(3);
    harness.get_by_label_contains("beyond lambda_cr: limit-cycle flutter");
    harness.get_by_label("LQR").click();
    harness.run_steps(3);
    assert_eq!(
        harness.state().settings.controller.kind,
        ControllerKind::Lqr
    );
    // lambda_max of LQR arrives from the background search (at a lower priority, so a busy
    // machine slows it: up to 180 s while the other app tests run their studies beside it).
    let mut waited = 0;
    while harness.state().lambda_max_of(ControllerKind::Lqr).is_none() && waited < 18000 {
        harness.run_steps(1);
        std::thread::sleep(std::time::Duration::from_millis(10));
        waited += 1;
    }
    let lmax = harness
        .state()
        .lambda_max_of(ControllerKind::Lqr)
        .cloned()
        .expect("lambda_max computed")
        .expect("lambda_max found");
    harness.run_steps(2);
    harness.get_by_label_contains(&format!("lambda_max = {:.0}", lmax[0]));
    // 900 is beyond LQR's lambda_max in the default basis (about 640); just below it, past
    // the stable stretch, the panel flutters and LQR suppresses it.
    harness.get_by_label_contains("beyond lambda_max: not suppressible");
    let inside = (lmax[0] - 10.0).round();
    assert!(inside > stable_to, "{inside} vs {stable_to}");
    harness
        .get_by_role_and_label(
            eframe::egui::accesskit::Role::Slider,
            "lambda (dynamic pressure)",
        )
        .set_value_accesskit(inside);
    harness.run_steps(3);
    harness.get_by_label_contains("between lambda_cr and lambda_max: suppressible");
    harness.get_by_label("Feedback linearisation").click();
    harness.run_steps(3);
    assert_eq!(harness.state().settings.controller.kind, ControllerKind::Fl);
    let image = harness.render().expect("the whole UI renders on lavapipe");
    image.save(scratch("app.png")).unwrap();
    // Presentation mode: F11 enters (the controls show while the pointer is active), the
    // plot can be chosen, Escape leaves.
    harness.key_press(eframe::egui::Key::F11);
    harness.run_steps(3);
    assert!(harness.state().presenting());
    harness.get_by_label("Leave presentation (Esc)");
    assert!(
        harness.query_by_label("Flow and temperature").is_none(),
        "the control panel is hidden in presentation mode"
    );
    let image = harness.render().expect("presentation mode renders");
    image.save(scratch("presentation.png")).unwrap();
    harness.key_press(eframe::egui::Key::Escape);
    harness.run_steps(3);
    assert!(!harness.state().presenting());
    harness.get_by_label("Flow and temperature");
}

fn controller(kind: ControllerKind) -> ControllerSettings {
    let c = Case::paper();
    ControllerSettings {
        kind,
        r: c.control.r,
        zeta: c.control.zeta,
        omega_n_scale: 1.0,
        v_max: c.v_max(),
    }
}

#[test]
fn the_worker_handles_every_command_keeps_up_and_reports_divergence() {
    let mut core = WorkerCore::new(Case::paper(), controller(ControllerKind::None), 0.005);
    core.slice_budget_s = 10.0;
    let commands: Vec<Command> = (0..500)
        .map(|i| Command::SetLambda(800.0 + (i % 7) as f64))
        .collect();
    assert!(core.tick(commands, 0.0));
    let mut handled = 0;
    let mut lag = f64::MAX;
    for _ in 0..120 {
        assert!(core.tick([Command::SetPlayback(0.005)], 1.0 / 120.0));
        for m in core.take_messages() {
            if let Message::Snapshot(s) = m {
                handled = s.commands_handled;
                lag = s.lag_s;
            }
        }
    }
    assert_eq!(handled, 500 + 120, "every command is handled exactly once");
    // Keeping up means less than one time step behind (the last command left lambda at 802);
    // at 0.005 s/s one tick of 1/120 s asks for about half an RK4 step.
    let mut at_802 = Case::paper();
    at_802.aero.lambda = 802.0;
    let built = BuiltCase::build(&at_802).unwrap();
    let sim = simulation_for(&built, &at_802.run_spec()).unwrap();
    let one_step_s = sim.dt() / (0.005 * built.model.omega0);
    assert!(
        lag < one_step_s,
        "one second of playback at 0.005 s/s keeps up: lag {lag} s, one step {one_step_s} s"
    );
    // A panel heated far past buckling with a tight limit: the run stops with a report.
    let mut bad = Case::paper();
    bad.simulation.divergence_w_over_h = 0.05;
    let mut core = WorkerCore::new(bad, controller(ControllerKind::None), 0.05);
    core.slice_budget_s = 10.0;
    let mut report = None;
    for _ in 0..200 {
        core.tick([], 1.0 / 60.0);
        for m in core.take_messages() {
            if let Message::Diverged(text) = m {
                report = Some(text);
            }
        }
        if report.is_some() {
            break;
        }
    }
    let report = report.expect("divergence reported");
    assert!(
        report.contains("diverged") && report.contains("exceeds the limit 0.05"),
        "{report}"
    );
    // The thread wrapper delivers snapshots and shuts down cleanly.
    let mut thread =
        WorkerThread::spawn(Case::paper(), controller(ControllerKind::Lqr), 0.005, || {}).unwrap();
    for i in 0..50 {
        thread.send(Command::SetLambda(850.0 + i as f64));
    }
    let mut seen = 0;
    let start = std::time::Instant::now();
    while seen < 50 && start.elapsed().as_secs() < 20 {
        for m in thread.messages() {
            if let Message::Snapshot(s) = m {
                seen = s.commands_handled;
            }
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    assert_eq!(seen, 50);
    thread.shutdown();
}

/// Rows per entity path of a recording, read back with the Rerun version that wrote it.
fn entity_counts(path: &std::path::Path) -> std::collections::BTreeMap<String, usize> {
    let reader = std::io::BufReader::new(std::fs::File::open(path).unwrap());
    let mut counts: std::collections::BTreeMap<String, usize> = Default::default();
    for msg in re_log_encoding::DecoderApp::decode_lazy(reader) {
        if let re_log_types::LogMsg::ArrowMsg(_, arrow) = msg.expect("valid rrd") {
            let chunk = re_chunk::Chunk::from_arrow_msg(&arrow).unwrap();
            *counts.entry(chunk.entity_path().to_string()).or_default() += chunk.num_rows();
        }
    }
    counts
}

#[test]
fn a_rerun_recording_reads_back_with_its_entities_and_samples() {
    let case = Case::paper();
    let built = BuiltCase::build(&case).unwrap();
    let mut sim = simulation_for(&built, &case.run_spec()).unwrap();
    let (rows, _) = run(
        &mut sim,
        &RunOptions {
            duration_tau: 2.0,
            record_every: 1,
            switch_on_tau: None,
            stop_when_decided: false,
            stop_when_failed: false,
        },
        |_| {},
    )
    .unwrap();
    let path = scratch("run.rrd");
    let written =
        panel_flutter_record::record_run(&built, &rows, &path, ControllerKind::None, None).unwrap();
    assert_eq!(written, path);
    assert!(!scratch("run.rrd.partial").exists());
    let counts = entity_counts(&path);
    let n = rows.len();
    assert_eq!(counts.get("/panel/w_over_h"), Some(&n), "{counts:?}");
    assert_eq!(counts.get("/panel/voltage_v"), Some(&n));
    assert_eq!(counts.get("/panel/lambda"), Some(&n));
    for i in 1..=built.modal.n {
        assert_eq!(counts.get(&format!("/panel/eta/{i}")), Some(&n));
    }
    assert_eq!(counts.get("/panel/controller"), Some(&1));
    let surfaces = counts.get("/panel/surface").copied().unwrap_or(0);
    assert!(surfaces > 0 && surfaces <= 600, "{surfaces} surface meshes");
    assert!(
        !counts.contains_key("/panel/voltage_v/ch0"),
        "one channel: no per-channel entity"
    );
    // Six channels under LQR: every channel's voltage is recorded besides the largest.
    let case = Case::preset("paper-6ch").unwrap();
    let built = BuiltCase::build(&case).unwrap();
    let mut case = case;
    case.control.controller = ControllerKind::Lqr;
    let mut sim = simulation_for(&built, &case.run_spec()).unwrap();
    let (rows, _) = run(&mut sim, &RunOptions::new(1.0), |_| {}).unwrap();
    let path = scratch("six.rrd");
    panel_flutter_record::record_run(&built, &rows, &path, ControllerKind::Lqr, None).unwrap();
    let counts = entity_counts(&path);
    for c in 0..6 {
        assert_eq!(
            counts.get(&format!("/panel/voltage_v/ch{c}")),
            Some(&rows.len()),
            "{counts:?}"
        );
    }
}

/// The live run records through the app's Rerun recorder (the live crate knows no recording
/// format): the worker takes the command, and the finished file holds a sample of every step
/// it ran, the controller and the surface.
#[test]
fn the_live_run_records_through_the_apps_rerun_recorder() {
    let mut core = WorkerCore::new(Case::paper(), controller(ControllerKind::Lqr), 0.005);
    core.slice_budget_s = 10.0;
    let path = scratch("live.rrd");
    let start = Command::StartRecording(
        path.clone(),
        panel_flutter_app::recording::rerun_recording(),
    );
    assert!(core.tick([start], 0.0));
    let mut steps_recorded = 0;
    for _ in 0..5 {
        assert!(core.tick([], 1.0 / 60.0));
    }
    assert!(core.tick([Command::StopRecording], 0.0));
    let mut finished = None;
    for m in core.take_messages() {
        match m {
            Message::Recording {
                finished: Some(f), ..
            } => finished = Some(f),
            Message::Snapshot(s) => steps_recorded += s.history.len(),
            _ => {}
        }
    }
    assert_eq!(finished, Some(Ok(path.clone())));
    assert!(!scratch("live.rrd.partial").exists());
    let counts = entity_counts(&path);
    let samples = counts.get("/panel/w_over_h").copied().unwrap_or(0);
    assert!(
        samples > 0 && samples >= steps_recorded,
        "{samples} samples for {steps_recorded} plotted steps: {counts:?}"
    );
    assert_eq!(counts.get("/panel/controller"), Some(&1), "{counts:?}");
    assert!(
        counts.get("/panel/surface").copied().unwrap_or(0) > 0,
        "{counts:?}"
    );
}

/// The observer controls: an EKF on one displacement sensor, applied (the model is rebuilt),
/// then LQR acting on the estimate, which the plots receive beside the true w/h.
#[test]
fn the_app_sets_sensors_and_an_observer_and_plots_the_estimate() {
    let mut harness = egui_kittest::Harness::builder()
        .with_size(eframe::egui::vec2(1280.0, 900.0))
        .with_theme(eframe::egui::Theme::Light)
        .wgpu()
        .build_eframe(|cc| PanelApp::with_settings(cc, settings()));
    let wait_for = |harness: &mut egui_kittest::Harness<'_, PanelApp>,
                    done: &dyn Fn(&PanelApp) -> bool| {
        let mut steps = 0;
        while !done(harness.state()) && steps < 2000 {
            harness.run_steps(1);
            std::thread::sleep(std::time::Duration::from_millis(10));
            steps += 1;
        }
        assert!(done(harness.state()), "timed out");
    };
    wait_for(&mut harness, &|app| app.model().is_some());
    harness.get_by_label("EKF").click();
    harness.run_steps(2);
    harness.get_by_label("+ displacement sensor").click();
    harness.run_steps(2);
    // Choosing an observer on a continuous case sets the default sensor rate.
    let control = &harness.state().settings.case.control;
    assert_eq!(
        control.observer,
        panel_flutter_core::case::ObserverKind::Ekf
    );
    assert_eq!(
        control.sample_rate_hz,
        panel_flutter_app::observer_panel::DEFAULT_OBSERVER_RATE_HZ
    );
    harness.get_by_label("not applied yet");
    harness.get_by_label("Apply (restarts the run)").click();
    wait_for(&mut harness, &|app| {
        app.model().is_some_and(|m| {
            let case = &m.built.model.case;
            case.control.observer == panel_flutter_core::case::ObserverKind::Ekf
                && case.sensors.len() == 1
        })
    });
    harness.get_by_label("LQR").click();
    wait_for(&mut harness, &|app| {
        app.history()
            .iter()
            .rev()
            .take(50)
            .filter(|p| p.estimate_w_over_h.is_finite())
            .count()
            == 50
    });
    assert!(harness.query_by_label("not applied yet").is_none());
    let image = harness.render().expect("the app renders with the observer");
    image.save(scratch("observer.png")).unwrap();
}

// One app session through every explorer tab in turn: split, each part would restart the
// app and its background jobs.
#[allow(clippy::too_many_lines)]
#[test]
fn the_explorer_runs_its_views_in_the_background_and_drives_the_live_view() {
    use eframe::egui;
    use panel_flutter_core::explorer::StudyResult;
    use panel_flutter_live::jobs::Slot;
    let mut harness = egui_kittest::Harness::builder()
        .with_size(egui::vec2(1280.0, 800.0))
        .with_theme(egui::Theme::Light)
        .wgpu()
        .build_eframe(|cc| PanelApp::with_settings(cc, settings()));
    fn wait_for(
        harness: &mut egui_kittest::Harness<'_, PanelApp>,
        what: &str,
        done: &dyn Fn(&PanelApp) -> bool,
    ) {
        let mut steps = 0;
        while !done(harness.state()) && steps < 6000 {
            harness.run_steps(1);
            std::thread::sleep(std::time::Duration::from_millis(10));
            steps += 1;
        }
        assert!(done(harness.state()), "timed out waiting for {what}");
    }
    let finished =
        |slot: Slot| move |app: &PanelApp| app.jobs().get(slot).is_some_and(|j| !j.running);
    wait_for(&mut harness, "the model", &|app| app.model().is_some());
    // Coarse grids, so that each study takes seconds.
    {
        let e = harness.state_mut().explorer_mut();
        e.specs.bifurcation.lambda_from = 0.0;
        e.specs.bifurcation.lambda_to = 600.0;
        e.specs.bifurcation.lambda_step = 100.0;
        e.specs.bifurcation.duration_tau = 60.0;
        e.specs.bifurcation.intervals = false;
        e.specs.bifurcation.controllers = vec![ControllerKind::None, ControllerKind::Lqr];
        e.specs.loci.lambda_step = 20.0;
        e.specs.map.controller = ControllerKind::Lqr;
        e.specs.map.v_max = vec![100.0, 250.0];
        e.specs.map.t0_ratio = vec![0.0, 0.5];
        e.specs.placement.controller = ControllerKind::Fl;
        e.specs.vmax.v_max = vec![100.0, 250.0];
        e.specs.vmax.controllers = vec![ControllerKind::Fl];
    }

    // Opening a view starts its job; it reports progress and its result appears.
    harness.get_by_label("Bifurcation").click();
    harness.run_steps(2);
    assert!(harness
        .state()
        .jobs()
        .get(Slot::Study(StudyKind::Bifurcation))
        .is_some_and(|j| j.running));
    wait_for(&mut harness, "bifurcation progress", &|app| {
        app.jobs()
            .get(Slot::Study(StudyKind::Bifurcation))
            .is_some_and(|j| j.done > 0 && j.total == 28)
    });
    wait_for(
        &mut harness,
        "the bifurcation diagram",
        &finished(Slot::Study(StudyKind::Bifurcation)),
    );
    let job = harness
        .state()
        .jobs()
        .get(Slot::Study(StudyKind::Bifurcation))
        .unwrap()
        .clone();
    assert!(job.error.is_none(), "{:?}", job.error);
    let Some(StudyResult::Bifurcation(d)) = &job.result else {
        panic!("no diagram")
    };
    assert_eq!(d.branches.len(), 4);
    harness.run_steps(2);
    harness.get_by_label("Export CSV");
    // A click in the diagram sets the live lambda to the lambda under the pointer.
    let rect = harness
        .state()
        .explorer()
        .view_rect()
        .expect("the plot was drawn");
    let at = egui::pos2(rect.left() + 0.3 * rect.width(), rect.center().y);
    let before = harness.state().settings.case.aero.lambda;
    harness.hover_at(at);
    harness.run_steps(1);
    harness.drag_at(at);
    harness.run_steps(1);
    harness.drop_at(at);
    harness.run_steps(2);
    let lambda = harness.state().settings.case.aero.lambda;
    assert!(
        lambda != before && (0.0..=600.0).contains(&lambda),
        "live lambda {lambda}"
    );
    harness.get_by_label_contains(&format!("live lambda set to {lambda:.0}"));
    let image = harness.render().expect("the bifurcation tab renders");
    image.save(scratch("explorer-bifurcation.png")).unwrap();
    // Exports: the CSV is the result's, the PNG the plot's pixels (a crop of the frame).
    let exported = |harness: &egui_kittest::Harness<'_, PanelApp>, ending: &str| {
        let node = harness.get_by_label_contains(ending);
        let text = node.value().unwrap_or_default();
        let path = text
            .strip_prefix("exported ")
            .unwrap_or_else(|| panic!("not an export notice: {text}"));
        PathBuf::from(path)
    };
    harness.get_by_label("Export CSV").click();
    harness.run_steps(2);
    let csv_path = exported(&harness, "bifurcation.csv");
    let written = std::fs::read_to_string(&csv_path).unwrap();
    assert_eq!(written, job.result.as_ref().unwrap().to_csv());
    std::fs::remove_file(&csv_path).unwrap();
    harness.get_by_label("Export PNG").click();
    harness.run_steps(4);
    let png_path = exported(&harness, "bifurcation.png");
    let png = image::open(&png_path).unwrap().to_rgba8();
    // The view's rectangle of the frame the screenshot was taken in: its width is the
    // column's; its height changes by a line of text or two between frames.
    let rect = harness.state().explorer().view_rect().unwrap();
    assert!(
        (png.width() as f32 - rect.width()).abs() <= 2.0
            && (png.height() as f32 - rect.height()).abs() <= 40.0,
        "the PNG is {}x{}, the plot {rect:?}",
        png.width(),
        png.height()
    );
    let colours: std::collections::HashSet<[u8; 4]> = png.pixels().map(|p| p.0).collect();
    assert!(
        colours.len() > 100,
        "the exported plot has {} colours",
        colours.len()
    );
    // The lambda_cr line is in it (red: 200, 30, 30).
    assert!(png.pixels().any(|p| p[0] > 180 && p[1] < 60 && p[2] < 60));
    std::fs::remove_file(&png_path).unwrap();
    // The export folder, if the test made it (removed only when empty).
    let _ = std::fs::remove_dir(panel_flutter_app::SCREENSHOT_DIR);

    // The map: cancelled while it runs, then run to the end with every cell.
    harness.get_by_label("lambda_max map").click();
    harness.run_steps(2);
    assert!(harness
        .state()
        .jobs()
        .get(Slot::Study(StudyKind::Map))
        .is_some_and(|j| j.running));
    harness.get_by_label("Cancel").click();
    harness.run_steps(2);
    let job = harness
        .state()
        .jobs()
        .get(Slot::Study(StudyKind::Map))
        .unwrap();
    assert!(!job.running && job.error == Some(panel_flutter_live::jobs::JobError::Cancelled));
    harness.state_mut().explorer_mut().specs.map.controller = ControllerKind::Fl;
    harness.get_by_label("FL").click();
    harness.get_by_label("Run").click();
    harness.run_steps(2);
    wait_for(
        &mut harness,
        "the map",
        &finished(Slot::Study(StudyKind::Map)),
    );
    let job = harness
        .state()
        .jobs()
        .get(Slot::Study(StudyKind::Map))
        .unwrap()
        .clone();
    let Some(StudyResult::Map(m)) = &job.result else {
        panic!("no map: {:?}", job.error)
    };
    assert_eq!(m.controller, ControllerKind::Fl);
    assert!(m.cells.iter().all(Option::is_some));

    // The loci, with their three loops.
    harness.get_by_label("Root loci").click();
    wait_for(
        &mut harness,
        "the loci",
        &finished(Slot::Study(StudyKind::Loci)),
    );
    let Some(StudyResult::Loci(l)) = harness
        .state()
        .jobs()
        .get(Slot::Study(StudyKind::Loci))
        .unwrap()
        .result
        .clone()
    else {
        panic!("no loci")
    };
    assert_eq!(l.loops.len(), 3);

    // lambda_max against V_max: one point per voltage limit, FL's the same at both.
    harness.get_by_label("lambda_max vs V_max").click();
    wait_for(
        &mut harness,
        "the V_max curve",
        &finished(Slot::Study(StudyKind::Vmax)),
    );
    let Some(StudyResult::Vmax(v)) = harness
        .state()
        .jobs()
        .get(Slot::Study(StudyKind::Vmax))
        .unwrap()
        .result
        .clone()
    else {
        panic!("no V_max curve")
    };
    let points = &v.curves[0].points;
    assert_eq!(points.len(), 2);
    assert_eq!(points[0].lambda_max, points[1].lambda_max);

    // Mode shapes: a picked mode is animated.
    harness.get_by_label("Mode shapes").click();
    harness.run_steps(2);
    harness.get_by_label("2").click();
    harness.run_steps(2);
    assert_eq!(harness.state().explorer().animated_mode, Some(1));

    // Placement: dragging the patch one element downstream changes the case and restarts the
    // study on it.
    harness.get_by_label("Placement").click();
    harness.run_steps(3);
    let case = harness.state().settings.case.clone();
    let old = case.pzt.patches[0].clone();
    let r = harness.state().explorer().patch_rects()[0];
    let element_px = r.width() / ((old.x1 - old.x0) / (case.plate.a / case.mesh.nx as f64)) as f32;
    let from = r.center();
    let to = from + egui::vec2(element_px * 1.1, 0.0);
    harness.hover_at(from);
    harness.run_steps(1);
    harness.drag_at(from);
    harness.run_steps(1);
    for k in 1..=5 {
        harness.hover_at(from + (to - from) * (k as f32 / 5.0));
        harness.run_steps(1);
    }
    harness.drop_at(to);
    harness.run_steps(2);
    let moved = harness.state().settings.case.pzt.patches[0].clone();
    let dx = case.plate.a / case.mesh.nx as f64;
    assert!(
        (moved.x0 - old.x0 - dx).abs() < 1e-6,
        "{old:?} -> {moved:?}"
    );
    assert!(
        (moved.x1 - old.x1 - dx).abs() < 1e-6,
        "{old:?} -> {moved:?}"
    );
    wait_for(
        &mut harness,
        "the placement study",
        &finished(Slot::Study(StudyKind::Placement)),
    );
    let job = harness
        .state()
        .jobs()
        .get(Slot::Study(StudyKind::Placement))
        .unwrap()
        .clone();
    let Some(StudyResult::Placement(p)) = &job.result else {
        panic!("no placement: {:?}", job.error)
    };
    assert_eq!(p.candidates[0].patch, moved);
    assert!(p.hint().is_some());
    harness.run_steps(2);
    harness.get_by_label_contains("Hint:");
    let image = harness.render().expect("the explorer renders");
    image.save(scratch("explorer-placement.png")).unwrap();

    // Open study: a study computed elsewhere (the file `study run` and `study merge` write)
    // opens in its tab, on its case and its control settings, marked as read from the file.
    use panel_flutter_core::explorer::{LociSpec, Study, StudyControl};
    use panel_flutter_core::study::{run_unsharded, StudyJob, StudyOutcome, StudySpec};
    let mut case = Case::paper();
    case.control.r *= 2.0;
    let spec = StudySpec {
        case: case.clone(),
        job: StudyJob::View {
            study: Study::Loci(LociSpec {
                lambda_from: 0.0,
                lambda_to: 400.0,
                lambda_step: 50.0,
                ca: None,
            }),
        },
    };
    let control = StudyControl::silent();
    let file = run_unsharded(&spec, &control).unwrap();
    let path = scratch("opened-study.json");
    std::fs::write(&path, serde_json::to_string_pretty(&file).unwrap()).unwrap();
    harness.state_mut().settings.study_path = path.display().to_string();
    // The Files section lies at the foot of the side panel, below the window's edge: the
    // button is pressed through the accessibility tree, as a screen reader would.
    harness.get_by_label("Open study").click_accesskit();
    harness.run_steps(3);
    let app = harness.state();
    assert_eq!(
        app.explorer().tab,
        panel_flutter_app::explorer::Tab::Study(StudyKind::Loci)
    );
    let StudyOutcome::View(expected) = &file.outcome else {
        panic!("not a view")
    };
    assert_eq!(
        app.jobs()
            .get(Slot::Study(StudyKind::Loci))
            .unwrap()
            .result
            .as_ref(),
        Some(expected)
    );
    assert_eq!(
        app.settings.case.pzt, case.pzt,
        "the dragged patch is back as in the file"
    );
    assert_eq!(app.settings.controller.r, case.control.r);
    harness.get_by_label_contains("opened from");
}

/// The built-in lesson as a presenter drives it: opened at step 2, stepped with the keys a
/// clicker sends (Page Down, the right arrow, Page Up), each step's state applied and its text
/// on the screen, the title naming the step; a lessons file loads the same way.
#[test]
fn a_lesson_steps_with_the_keys_a_clicker_sends() {
    use eframe::egui;
    use panel_flutter_live::lesson::Lesson;
    let mut harness = egui_kittest::Harness::builder()
        .with_size(egui::vec2(1280.0, 800.0))
        .with_theme(egui::Theme::Light)
        .wgpu()
        .build_eframe(|cc| PanelApp::with_settings(cc, settings()));
    let lesson = Lesson::builtin();
    harness
        .state_mut()
        .open_lesson(lesson.clone(), 2)
        .expect("step 2 exists");
    harness.run_steps(3);
    let lambda_of = |link: &str| -> f64 {
        link.split('&')
            .find_map(|p| p.strip_prefix("lambda="))
            .and_then(|v| v.parse().ok())
            .expect("the step's link sets lambda")
    };
    let at = |harness: &egui_kittest::Harness<'_, PanelApp>, k: usize| {
        let app = harness.state();
        let step = &lesson.steps[k - 1];
        assert_eq!(app.lesson().map(|r| r.index + 1), Some(k));
        assert_eq!(
            app.lesson_title().as_deref(),
            Some(format!("panel-flutter - lesson {k} - {}", step.title).as_str())
        );
        assert_eq!(
            app.settings.case.aero.lambda,
            lambda_of(&step.link),
            "step {k}"
        );
        harness.get_by_label_contains(&format!("Lesson {k}/{}", lesson.steps.len()));
        harness.get_by_label(&step.text);
    };
    at(&harness, 2);
    harness.key_press(egui::Key::PageDown);
    harness.run_steps(2);
    at(&harness, 3);
    harness.key_press(egui::Key::ArrowRight);
    harness.run_steps(2);
    at(&harness, 4);
    assert!((harness.state().settings.t0_ratio - 0.8).abs() < 1e-12);
    harness.key_press(egui::Key::PageUp);
    harness.run_steps(2);
    at(&harness, 3);
    assert_eq!(harness.state().settings.t0_ratio, 0.0);
    // In presentation mode the step's text stays on the screen and each step presents the
    // plot it points at (the orbit of the limit cycle, then the heated panel's trace).
    harness.state_mut().set_presentation(true);
    harness.run_steps(3);
    at(&harness, 3);
    assert_eq!(harness.state().presented_plot(), lesson.steps[2].plot);
    assert_eq!(lesson.steps[2].plot, Some(LivePlot::Phase));
    harness.key_press(egui::Key::ArrowRight);
    harness.run_steps(2);
    at(&harness, 4);
    assert_eq!(harness.state().presented_plot(), lesson.steps[3].plot);
    assert_ne!(lesson.steps[3].plot, lesson.steps[2].plot);
    harness.key_press(egui::Key::ArrowLeft);
    harness.run_steps(2);
    harness.state_mut().set_presentation(false);
    harness.run_steps(2);
    at(&harness, 3);
    // The step with a voltage limit sets it and the controller; the next one restores them.
    harness.state_mut().open_lesson(lesson.clone(), 6).unwrap();
    harness.run_steps(2);
    assert_eq!(harness.state().settings.controller.v_max, 50.0);
    assert_eq!(
        harness.state().settings.controller.kind,
        ControllerKind::Lqr
    );
    harness.get_by_label("Next >").click();
    harness.run_steps(2);
    at(&harness, 7);
    assert_eq!(harness.state().settings.controller.kind, ControllerKind::Fl);
    assert_eq!(
        harness.state().settings.controller.v_max,
        Case::paper().v_max()
    );
    // At the last step, Next is off and the keys stay there.
    let last = lesson.steps.len();
    harness
        .state_mut()
        .open_lesson(lesson.clone(), last)
        .unwrap();
    harness.run_steps(2);
    harness.key_press(egui::Key::ArrowRight);
    harness.run_steps(2);
    at(&harness, last);
    assert_eq!(
        harness.state().explorer().tab,
        panel_flutter_app::explorer::Tab::Study(StudyKind::Loci)
    );
    harness.get_by_label("Close lesson").click();
    harness.run_steps(2);
    assert!(harness.state().lesson().is_none());
    assert!(harness.state_mut().open_lesson(lesson, last + 1).is_err());
}
