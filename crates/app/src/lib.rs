//! The interactive app (eframe; wgpu on the desktop, egui's glow painter in the browser): the
//! live 3-D panel, the PZT layout, live plots and the controls. The simulation, its lambda_max
//! readout and the background jobs run in `panel-flutter-live`'s live run; this crate only
//! draws and sends commands.

pub mod controls;
pub mod crisp_shapes;
pub mod explorer;
pub mod files;
pub mod frame_bench;
pub mod lesson_panel;
pub mod observer_panel;
pub mod panel_mesh;
pub mod plot_raster;
pub mod plots;
pub mod presentation;
pub mod readouts;
#[cfg(not(target_arch = "wasm32"))]
pub mod recording;
pub mod view3d;
#[cfg(not(target_arch = "wasm32"))]
mod view3d_gpu;

pub use panel_flutter_live::{jobs, share, worker, AppSettings, LAMBDA_RANGE};

use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use eframe::egui;

use panel_flutter_core::atomic_file;
use panel_flutter_core::case::{ControllerKind, DesignSelection, ModeSelection};
use panel_flutter_live::run::LiveRun;
use panel_flutter_scene::{OrbitCamera, SurfaceSampler};
use worker::{Command, ControllerSettings, HistoryPoint, Message, ModelInfo, Snapshot};

/// Where screenshots and recordings go (relative to the working directory).
pub const SCREENSHOT_DIR: &str = "screenshots";
pub const RECORDING_DIR: &str = "recordings";
/// The 3-D view's resolution scale on a software rasteriser (see `view_render_scale`).
pub const SOFTWARE_VIEW_SCALE: f32 = 0.75;
/// History kept for the plots.
const HISTORY_CAPACITY: usize = 60_000;

/// Status line entries.
#[derive(Debug, Clone)]
struct Notice {
    text: String,
    error: bool,
}

pub struct PanelApp {
    pub settings: AppSettings,
    /// The live run: the worker, its lambda_max readout and every background job.
    pub(crate) live: LiveRun,
    model: Option<ModelInfo>,
    sampler: Option<Arc<SurfaceSampler>>,
    history: VecDeque<HistoryPoint>,
    latest: Option<Snapshot>,
    building: Option<String>,
    diverged: Option<String>,
    notices: VecDeque<Notice>,
    recording: Option<PathBuf>,
    screenshot_result: Arc<Mutex<Option<Result<PathBuf, String>>>>,
    /// A screenshot for download (the web build), encoded as PNG.
    screenshot_png: files::PendingPng,
    /// The page's download and file-picker hooks (the web build).
    web_files: Option<files::WebFiles>,
    /// The explorer's tabs, settings and results.
    pub(crate) explorer: explorer::ExplorerState,
    render_available: bool,
    /// The adapter is a CPU rasteriser (lavapipe, llvmpipe, WARP).
    software_adapter: bool,
    /// Wall-clock seconds between frames (for the lag and frame-time readouts).
    frame_dt: f64,
    /// CPU time of the last frame's UI code, as eframe measures it.
    cpu_frame_s: Option<f64>,
    /// `app --bench-frames`: measuring frame times, then closing.
    frame_bench: Option<frame_bench::FrameBench>,
    /// Set for the whole of a frame benchmark: the settings are not saved.
    benchmarking: bool,
    /// `app --bench-frames --bench-during VIEW`: the explorer job the frames are measured under.
    bench_during: Option<explorer::Tab>,
    /// The page's address without its query (the web build): enables "Copy link".
    share_base: Option<String>,
    /// Frame the camera on the panel at the next 3-D frame (after a model change or a reset).
    pub(crate) frame_camera: bool,
    /// Presentation mode: the 3-D view large, one plot, readouts overlaid.
    pub(crate) presentation: Option<presentation::Presentation>,
    presentation_zoom_pending: bool,
    zoom_before_presentation: Option<f32>,
    adapter: String,
    /// The lesson being stepped through, if any.
    lesson: Option<panel_flutter_live::lesson::LessonRun>,
    /// The window title last sent (a lesson's step), so that it is sent on change only.
    window_title: Option<String>,
    /// An absolute T0 (C) to turn into the slider's T0/T0_cr once the model being built
    /// reports T0_cr (a study file's case).
    pending_t0: Option<f64>,
}

impl PanelApp {
    /// The settings saved by the last session, or the defaults.
    /// (Stored as JSON, not eframe's RON: the browser build leaves RON out.) Settings that do
    /// not parse, an older program's among them, give the defaults.
    pub fn stored_settings(cc: &eframe::CreationContext<'_>) -> AppSettings {
        cc.storage
            .and_then(|s| s.get_string(eframe::APP_KEY))
            .and_then(|json| serde_json::from_str(&json).ok())
            .unwrap_or_default()
    }

    pub fn new(cc: &eframe::CreationContext<'_>) -> PanelApp {
        Self::with_settings(cc, Self::stored_settings(cc))
    }

    /// Starts with explicit settings (tests, and the command line's case options).
    pub fn with_settings(cc: &eframe::CreationContext<'_>, settings: AppSettings) -> PanelApp {
        panel_flutter_render::fonts::install(&cc.egui_ctx);
        cc.egui_ctx.set_theme(egui::Theme::Light);
        style_for_projector(&cc.egui_ctx);
        let explorer = explorer::ExplorerState::opened_on(&settings.tab);
        let Renderer {
            render_available,
            software_adapter,
            adapter,
        } = Renderer::of(cc);
        if software_adapter && settings.view.plain_lines_in_software {
            // Feathering (egui's anti-aliasing of lines and shapes) triples the triangles and
            // widens every line: without a graphics card it costs 10 ms of a 43 ms frame.
            cc.egui_ctx
                .tessellation_options_mut(|t| t.feathering = false);
        }
        let mut case = settings.case.clone();
        case.control.controller = ControllerKind::None;
        #[cfg(not(target_arch = "wasm32"))]
        let live = {
            let ctx = cc.egui_ctx.clone();
            LiveRun::spawn(
                case,
                settings.controller.clone(),
                settings.playback,
                move || ctx.request_repaint(),
            )
        };
        #[cfg(target_arch = "wasm32")]
        let live = LiveRun::inline(case, settings.controller.clone(), settings.playback);
        PanelApp {
            settings,
            live,
            model: None,
            sampler: None,
            history: VecDeque::with_capacity(HISTORY_CAPACITY),
            latest: None,
            building: None,
            diverged: None,
            notices: VecDeque::new(),
            recording: None,
            screenshot_result: Arc::new(Mutex::new(None)),
            screenshot_png: Arc::new(Mutex::new(None)),
            web_files: None,
            explorer,
            render_available,
            software_adapter,
            frame_dt: 0.0,
            cpu_frame_s: None,
            frame_bench: None,
            benchmarking: false,
            bench_during: None,
            share_base: None,
            frame_camera: true,
            presentation: None,
            presentation_zoom_pending: false,
            zoom_before_presentation: None,
            adapter,
            lesson: None,
            window_title: None,
            pending_t0: None,
        }
    }

    /// Enables "Copy link": links are `base?query` (see [`share`]).
    pub fn set_share_base(&mut self, base: impl Into<String>) {
        self.share_base = Some(base.into());
    }

    /// Shows a line in the status area (e.g. a link parameter that was ignored).
    pub fn push_notice(&mut self, text: impl Into<String>, error: bool) {
        self.notice(text, error);
    }

    /// Measures `frames` frames once the simulation is live, puts the result in `result` and
    /// closes the app (`app --bench-frames`).
    /// `app --bench-frames`: measures that many live frames, then closes; with `during`, the
    /// explorer opens that view and the frames are measured while its job runs.
    pub fn bench_frames(
        &mut self,
        frames: usize,
        result: Arc<Mutex<Option<frame_bench::FrameBenchResult>>>,
        during: Option<explorer::Tab>,
    ) {
        let mut bench = frame_bench::FrameBench::new(frames, result);
        bench.adapter = self.adapter.clone();
        bench.during = during.map(|t| t.stem().to_string());
        self.frame_bench = Some(bench);
        self.bench_during = during;
        self.benchmarking = true;
    }

    fn bench_frame(&mut self, ctx: &egui::Context) {
        // Measured once the background lambda_max searches of the start are done: the
        // steady state a class sees (during them the frames are slower; see the README).
        let searches_done = [ControllerKind::Lqr, ControllerKind::Fl]
            .iter()
            .all(|&kind| self.live.lambda_max_of(kind).is_some());
        let mut live = self.latest.as_ref().is_some_and(|s| !s.paused) && searches_done;
        let size = ctx.content_rect().size() * ctx.pixels_per_point();
        let size = [size.x as u32, size.y as u32];
        let lag = self.latest.as_ref().map(|s| s.lag_s);
        if let (Some(tab), true) = (self.bench_during, live) {
            let slot = tab.slot();
            let job = slot.and_then(|s| self.live.jobs.get(s)).map(|j| j.running);
            match job {
                None => {
                    self.explorer.tab = tab;
                    self.start_study(tab);
                    live = false;
                }
                Some(running) => {
                    if !running {
                        // The job ended before enough frames: what was measured is the result.
                        if let Some(bench) = self.frame_bench.as_mut() {
                            bench.finish(size);
                        }
                        self.frame_bench = None;
                        ctx.send_viewport_cmd(egui::ViewportCommand::Close);
                        return;
                    }
                }
            }
        }
        let cpu = self.cpu_frame_s;
        if let Some(bench) = self.frame_bench.as_mut() {
            if bench.frame(live, cpu, lag, size) {
                self.frame_bench = None;
                ctx.send_viewport_cmd(egui::ViewportCommand::Close);
            }
        }
    }

    fn notice(&mut self, text: impl Into<String>, error: bool) {
        self.notices.push_back(Notice {
            text: text.into(),
            error,
        });
        while self.notices.len() > 4 {
            self.notices.pop_front();
        }
    }

    pub fn model(&self) -> Option<&ModelInfo> {
        self.model.as_ref()
    }

    /// The plotted history (the last `HISTORY_CAPACITY` kept steps).
    pub fn history(&self) -> &VecDeque<HistoryPoint> {
        &self.history
    }

    pub fn latest(&self) -> Option<&Snapshot> {
        self.latest.as_ref()
    }

    /// Installs the page's way of running background jobs (the web build: Web Workers).
    pub fn set_web_jobs(&mut self, web: jobs::WebJobs) {
        self.live.jobs.runner.set_web(web);
    }

    /// The explorer's state (tab, results), for the tests.
    pub fn explorer(&self) -> &explorer::ExplorerState {
        &self.explorer
    }

    /// The explorer's settings (each view's grid), for the tests.
    pub fn explorer_mut(&mut self) -> &mut explorer::ExplorerState {
        &mut self.explorer
    }

    /// The background jobs and their state, for the tests.
    pub fn jobs(&self) -> &jobs::Jobs {
        &self.live.jobs
    }

    /// lambda_max bracket of a controller, when known.
    pub fn lambda_max_of(&self, kind: ControllerKind) -> Option<&Result<[f64; 2], String>> {
        self.live.lambda_max_of(kind)
    }

    fn pump(&mut self) {
        for m in self.live.poll(self.frame_dt) {
            match m {
                Message::Building(text) => self.building = Some(text),
                Message::ModelReady(info) => {
                    self.building = None;
                    self.sampler = Some(Arc::new(SurfaceSampler::new(
                        &info.built.model,
                        &info.built.modal,
                        96,
                    )));
                    self.history.clear();
                    self.diverged = None;
                    let t_cr = info.t0_cr;
                    self.notice(
                        format!(
                            "model ready in {:.2} s: lambda_cr = {}, T0_cr = {}",
                            info.build_seconds,
                            fmt_opt(info.lambda_cr, 1),
                            fmt_opt(t_cr, 2)
                        ),
                        false,
                    );
                    // A study file's case brings an absolute T0: the slider's ratio from it.
                    if let (Some(t0), Some(t_cr)) = (self.pending_t0.take(), t_cr) {
                        if t_cr > 0.0 {
                            self.settings.t0_ratio = t0 / t_cr;
                        }
                    }
                    self.model = Some(info);
                    self.send_t0();
                }
                Message::Snapshot(s) => {
                    for p in &s.history {
                        if self.history.len() == HISTORY_CAPACITY {
                            self.history.pop_front();
                        }
                        self.history.push_back(*p);
                    }
                    if let Some(last) = self.history.back() {
                        // A reset starts tau again: drop the old history.
                        if s.tau + 1e-12 < last.tau {
                            self.history.clear();
                        }
                    }
                    self.latest = Some(Snapshot {
                        history: Vec::new(),
                        ..s
                    });
                }
                // The live run has scheduled (or cancelled) its readout's searches.
                Message::LambdaMaxPending | Message::LambdaMaxSearch { .. } => {}
                Message::Diverged(text) => {
                    self.notice(text.clone(), true);
                    self.diverged = Some(text);
                }
                Message::Error(text) => {
                    self.building = None;
                    self.notice(text, true);
                }
                #[cfg(not(target_arch = "wasm32"))]
                Message::Recording { path, finished } => {
                    self.recording = path;
                    match finished {
                        Some(Ok(p)) => {
                            self.notice(format!("Rerun recording saved: {}", p.display()), false)
                        }
                        Some(Err(e)) => self.notice(e, true),
                        None => {}
                    }
                }
            }
        }
        let shot = self
            .screenshot_result
            .lock()
            .ok()
            .and_then(|mut r| r.take());
        match shot {
            Some(Ok(p)) => self.notice(format!("screenshot saved: {}", p.display()), false),
            Some(Err(e)) => self.notice(format!("screenshot failed: {e}"), true),
            None => {}
        }
        self.poll_web_files();
        for slot in self.live.pump_jobs() {
            if let Some(e) = self.live.jobs.get(slot).and_then(|j| j.error.clone()) {
                if e != jobs::JobError::Cancelled {
                    self.notice(format!("{slot:?} study failed: {e}"), true);
                }
            }
        }
    }

    fn send(&mut self, c: Command) {
        self.live.send(c);
    }

    fn send_t0(&mut self) {
        if let Some(t_cr) = self.model.as_ref().and_then(|m| m.t0_cr) {
            let t0 = self.settings.t0_ratio * t_cr;
            self.settings.case.thermal.t0 = t0;
            self.send(Command::SetT0(t0));
        }
    }

    #[cfg(not(target_arch = "wasm32"))]
    fn take_screenshot(&self, ctx: &egui::Context) {
        let result = self.screenshot_result.clone();
        let ctx2 = ctx.clone();
        ctx.request_screenshot(move |image| {
            let outcome = save_screenshot(&image);
            if let Ok(mut r) = result.lock() {
                *r = Some(outcome);
            }
            ctx2.request_repaint();
        });
    }
}

/// What draws the frame: whether the 3-D view has the wgpu renderer (the desktop) or egui's
/// painter ([`panel_mesh`]), whether the rasteriser is a CPU's, and its name.
struct Renderer {
    render_available: bool,
    software_adapter: bool,
    adapter: String,
}

impl Renderer {
    #[cfg(not(target_arch = "wasm32"))]
    fn of(cc: &eframe::CreationContext<'_>) -> Renderer {
        match cc.wgpu_render_state.as_ref() {
            Some(rs) => {
                view3d_gpu::install(rs);
                let info = rs.adapter.get_info();
                Renderer {
                    render_available: true,
                    software_adapter: info.device_type == eframe::egui_wgpu::wgpu::DeviceType::Cpu,
                    adapter: format!("{} ({:?})", info.name, info.backend),
                }
            }
            None => Renderer {
                render_available: false,
                software_adapter: false,
                adapter: "none".to_string(),
            },
        }
    }

    /// WebGL through egui's glow painter; the rasteriser named by the browser's (unmasked)
    /// renderer string, which names SwiftShader, llvmpipe and the like when there is no GPU.
    #[cfg(target_arch = "wasm32")]
    fn of(cc: &eframe::CreationContext<'_>) -> Renderer {
        use eframe::glow::{self, HasContext};
        const UNMASKED_RENDERER_WEBGL: u32 = 0x9246;
        let name = cc.gl.as_ref().map_or_else(
            || "none".to_string(),
            |gl| {
                // SAFETY: parameter queries on the painter's live context, on the thread that
                // owns it; glow enables the extension at creation when the browser has it.
                unsafe {
                    if gl
                        .supported_extensions()
                        .contains("WEBGL_debug_renderer_info")
                    {
                        gl.get_parameter_string(UNMASKED_RENDERER_WEBGL)
                    } else {
                        gl.get_parameter_string(glow::RENDERER)
                    }
                }
            },
        );
        Renderer {
            render_available: false,
            software_adapter: is_software_rasteriser(&name),
            adapter: format!("{name} (WebGL)"),
        }
    }
}

/// Whether a GL renderer string names a CPU rasteriser: the names wgpu's GL backend treats as
/// one (it did the browser's telling before), and Mesa's and Windows' other software drivers.
pub fn is_software_rasteriser(renderer: &str) -> bool {
    let name = renderer.to_lowercase();
    [
        "mesa offscreen",
        "swiftshader",
        "llvmpipe",
        "lavapipe",
        "softpipe",
        "swrast",
        "microsoft basic render",
    ]
    .iter()
    .any(|s| name.contains(s))
}

#[cfg(not(target_arch = "wasm32"))]
fn save_screenshot(image: &egui::ColorImage) -> Result<PathBuf, String> {
    std::fs::create_dir_all(SCREENSHOT_DIR)
        .map_err(|e| format!("cannot create {SCREENSHOT_DIR}/: {e}"))?;
    let stamp = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis())
        .unwrap_or(0);
    let path = PathBuf::from(SCREENSHOT_DIR).join(format!("panel-flutter-{stamp}.png"));
    let bytes = files::encode_png(image)?;
    atomic_file::write_atomically(&path, &bytes)
        .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    Ok(path)
}

/// PNG through its partial file: a failed save leaves nothing behind.
pub fn save_png_atomically(image: &image::RgbaImage, path: &std::path::Path) -> Result<(), String> {
    let mut bytes = Vec::new();
    image
        .write_to(
            &mut std::io::Cursor::new(&mut bytes),
            image::ImageFormat::Png,
        )
        .map_err(|e| e.to_string())
        .and_then(|()| atomic_file::write_atomically(path, &bytes).map_err(|e| e.to_string()))
        .map_err(|e| format!("cannot write {}: {e}", path.display()))
}

fn fmt_opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "-".into(), |x| format!("{x:.digits$}"))
}

/// Large type for a lecture hall.
fn style_for_projector(ctx: &egui::Context) {
    use egui::{FontId, TextStyle};
    ctx.global_style_mut(|style| {
        style.text_styles = [
            (TextStyle::Small, FontId::proportional(13.0)),
            (TextStyle::Body, FontId::proportional(16.0)),
            (TextStyle::Button, FontId::proportional(16.0)),
            (TextStyle::Heading, FontId::proportional(22.0)),
            (TextStyle::Monospace, FontId::monospace(15.0)),
        ]
        .into();
        style.spacing.slider_width = 190.0;
    });
    // On a software rasteriser (lavapipe, llvmpipe: a PC without a graphics card, a virtual
    // machine, a remote desktop) every filled pixel costs: one full-window panel fill took
    // 34 ms of a frame at 1280 x 800. The panels are therefore left unfilled and the frame is
    // cleared to their colour instead (`clear_color`), which costs next to nothing.
    ctx.all_styles_mut(|style| {
        style.visuals.panel_fill = egui::Color32::TRANSPARENT;
    });
}

/// What the panels would have been filled with: the frame is cleared to it.
pub fn background_colour(visuals: &egui::Visuals) -> egui::Color32 {
    if visuals.dark_mode {
        egui::Color32::from_gray(27)
    } else {
        egui::Color32::from_gray(248)
    }
}

/// Amplitude, peak voltage and saturated fraction over the recent history.
pub(crate) struct Recent {
    pub amplitude: f64,
    pub peak_v: f64,
    pub saturated_fraction: f64,
}

/// Green for a regime where the panel is safe (below lambda_cr, or suppressible), red else.
pub fn regime_colour(regime: &str) -> egui::Color32 {
    if regime.starts_with("below")
        || regime.starts_with("between")
        || regime.contains("stable again")
    {
        egui::Color32::from_rgb(20, 120, 40)
    } else {
        egui::Color32::from_rgb(190, 60, 20)
    }
}

/// Where lambda stands against lambda_cr and the controller's lambda_max.
pub fn regime_text(
    lambda: f64,
    lambda_cr: Option<f64>,
    restabilised: &[[f64; 2]],
    lambda_max: Option<&Result<[f64; 2], String>>,
    controller: ControllerKind,
) -> String {
    let Some(lcr) = lambda_cr else {
        return "no flutter boundary found".into();
    };
    if lambda < lcr {
        return format!("below lambda_cr: the panel is stable (lambda {lambda:.0} < {lcr:.0})");
    }
    if let Some([lo, hi]) = restabilised
        .iter()
        .find(|[lo, hi]| (*lo..=*hi).contains(&lambda))
    {
        return format!(
            "above lambda_cr but stable again here: the open loop is stable from {lo:.0} to {hi:.0}"
        );
    }
    match (controller, lambda_max) {
        (ControllerKind::None, _) => {
            format!("beyond lambda_cr: limit-cycle flutter (lambda {lambda:.0} > {lcr:.0})")
        }
        (_, Some(Ok([lo, _]))) if lambda <= *lo => format!(
            "between lambda_cr and lambda_max: suppressible ({lcr:.0} < {lambda:.0} <= {lo:.0})"
        ),
        (_, Some(Ok([lo, _]))) => {
            format!("beyond lambda_max: not suppressible (lambda {lambda:.0} > {lo:.0})")
        }
        (_, Some(Err(e))) => format!("beyond lambda_cr; lambda_max unknown ({e})"),
        (_, None) => "beyond lambda_cr; lambda_max being computed".into(),
    }
}

impl eframe::App for PanelApp {
    fn ui(&mut self, ui: &mut egui::Ui, frame: &mut eframe::Frame) {
        self.cpu_frame_s = frame.info().cpu_usage.map(f64::from);
        let ctx = ui.ctx().clone();
        self.frame_ui(ui, &ctx);
        if self.software_adapter {
            crisp_shapes::replace_in_frame(&ctx);
        }
    }

    /// egui's own memory (its UI zoom among it) is not saved from a benchmark or from
    /// presentation mode, whose zoom would otherwise greet the next session.
    fn persist_egui_memory(&self) -> bool {
        !self.benchmarking && !self.presenting()
    }

    fn clear_color(&self, visuals: &egui::Visuals) -> [f32; 4] {
        background_colour(visuals).to_normalized_gamma_f32()
    }

    fn save(&mut self, storage: &mut dyn eframe::Storage) {
        if self.benchmarking {
            return;
        }
        if let Ok(json) = serde_json::to_string(&self.settings) {
            storage.set_string(eframe::APP_KEY, json);
        }
    }

    #[cfg(not(target_arch = "wasm32"))]
    fn on_exit(&mut self) {
        // Stops the worker, which finishes (flushes) any Rerun recording.
        self.live.shutdown();
    }

    // eframe's glow painter (the browser's) hands its GL context to `on_exit`.
    #[cfg(target_arch = "wasm32")]
    fn on_exit(&mut self, _gl: Option<&eframe::glow::Context>) {
        self.live.shutdown();
    }
}

impl PanelApp {
    /// The whole frame's UI (`ui` then adjusts what it painted for a software rasteriser).
    fn frame_ui(&mut self, ui: &mut egui::Ui, ctx: &egui::Context) {
        if self.live.jobs.any_running() {
            ctx.request_repaint_after(std::time::Duration::from_millis(100));
        }
        if self.frame_bench.is_some() {
            self.bench_frame(ctx);
            ctx.request_repaint();
        }
        self.frame_dt = ctx.input(|i| i.stable_dt as f64).min(0.25);
        self.pump();
        self.shortcuts(ctx);
        self.apply_presentation_zoom(ctx);
        if self.presenting() {
            self.presentation_ui(ui, ctx);
            if self.latest.as_ref().is_some_and(|s| !s.paused) {
                ctx.request_repaint();
            }
            return;
        }
        egui::Panel::top("readouts").show(ui, |ui| self.readouts_ui(ui));
        egui::Panel::bottom("status").show(ui, |ui| self.status_ui(ui));
        if self.lesson.is_some() {
            egui::Panel::bottom("lesson").show(ui, |ui| self.lesson_ui(ui));
        }
        egui::Panel::left("controls")
            .resizable(true)
            .default_size(340.0)
            .show(ui, |ui| {
                egui::ScrollArea::vertical().show(ui, |ui| self.controls_ui(ui, ctx));
            });
        egui::CentralPanel::default().show(ui, |ui| self.central_ui(ui));
        if self.latest.as_ref().is_some_and(|s| !s.paused) {
            ctx.request_repaint();
        }
    }

    fn shortcuts(&mut self, ctx: &egui::Context) {
        if ctx.memory(|m| m.focused().is_some()) {
            return;
        }
        self.lesson_keys(ctx);
        let (shot, pause, kick, reset, present, escape) = ctx.input(|i| {
            (
                // F12 on the desktop; S in the browser, where F12 is the developer tools'.
                if cfg!(target_arch = "wasm32") {
                    i.key_pressed(egui::Key::S)
                } else {
                    i.key_pressed(egui::Key::F12)
                },
                i.key_pressed(egui::Key::Space),
                i.key_pressed(egui::Key::K),
                i.key_pressed(egui::Key::R),
                i.key_pressed(egui::Key::F11),
                i.key_pressed(egui::Key::Escape),
            )
        });
        if present {
            self.set_presentation(!self.presenting());
        } else if escape && self.presenting() {
            self.set_presentation(false);
        }
        #[cfg(not(target_arch = "wasm32"))]
        if shot {
            self.take_screenshot(ctx);
        }
        #[cfg(target_arch = "wasm32")]
        if shot && self.web_files.is_some() {
            self.request_download_screenshot(ctx);
        }
        if pause {
            let paused = self.latest.as_ref().is_some_and(|s| s.paused);
            self.send(Command::Pause(!paused));
        }
        if kick {
            self.send(Command::Kick(0.1));
        }
        if reset {
            self.diverged = None;
            self.send(Command::Reset);
        }
    }

    fn central_ui(&mut self, ui: &mut egui::Ui) {
        explorer::tab_bar(ui, self);
        if self.explorer.tab != explorer::Tab::Live {
            explorer::explorer_ui(ui, self);
            return;
        }
        if let Some(d) = &self.diverged {
            ui.colored_label(
                egui::Color32::from_rgb(200, 30, 30),
                format!("{d} - press Reset (R)"),
            );
        }
        let avail = ui.available_size();
        let top_h = (avail.y * 0.55).max(200.0);
        ui.horizontal(|ui| {
            let w3d = (avail.x * 0.66).max(200.0);
            ui.vertical(|ui| {
                ui.set_width(w3d);
                view3d::panel_view_ui(ui, self, egui::vec2(w3d, top_h));
            });
            ui.vertical(|ui| {
                view3d::top_view_ui(
                    ui,
                    self,
                    egui::vec2((avail.x - w3d - 12.0).max(120.0), top_h),
                );
            });
        });
        plots::plots_ui(
            ui,
            &self.history,
            &self.settings,
            self.latest.as_ref().map_or(0, |s| s.eta.len()),
            self.lesson.as_ref().and_then(|run| run.step().plot),
            self.software_adapter,
        );
    }

    pub(crate) fn render_available(&self) -> bool {
        self.render_available
    }

    /// Whether the 3-D view is multisampled: the view setting for the adapter at hand.
    #[cfg(not(target_arch = "wasm32"))]
    pub(crate) fn multisample_view(&self) -> bool {
        if self.software_adapter {
            self.settings.view.multisampling_in_software
        } else {
            self.settings.view.multisampling
        }
    }

    /// The view setting [`Self::multisample_view`] reads, for its checkbox.
    pub(crate) fn multisampling_setting_mut(&mut self) -> &mut bool {
        if self.software_adapter {
            &mut self.settings.view.multisampling_in_software
        } else {
            &mut self.settings.view.multisampling
        }
    }

    /// Pixels of the 3-D view's own image per screen pixel, per direction: on a software
    /// rasteriser (no graphics card) it is drawn at `SOFTWARE_VIEW_SCALE` and scaled up with
    /// linear filtering, which saves about a third of its cost; on a GPU at full resolution.
    #[cfg(not(target_arch = "wasm32"))]
    pub(crate) fn view_render_scale(&self) -> f32 {
        if self.software_adapter {
            SOFTWARE_VIEW_SCALE
        } else {
            1.0
        }
    }

    pub(crate) fn sampler(&self) -> Option<&Arc<SurfaceSampler>> {
        self.sampler.as_ref()
    }
}

#[cfg(test)]
mod renderer_tests {
    use super::is_software_rasteriser;

    /// The renderer strings of the CPU rasterisers a browser or Mesa reports, and of GPUs.
    #[test]
    fn software_rasterisers_are_told_from_gpus_by_name() {
        for software in [
            "ANGLE (Google, Vulkan 1.3.0 (SwiftShader Device (Subzero) (0x0000C0DE)), SwiftShader driver)",
            "llvmpipe (LLVM 19.1.7, 256 bits)",
            "Mesa/X.org, llvmpipe",
            "Microsoft Basic Render Driver",
        ] {
            assert!(is_software_rasteriser(software), "{software}");
        }
        for gpu in [
            "ANGLE (NVIDIA, NVIDIA GeForce RTX 3060 Direct3D11 vs_5_0 ps_5_0, D3D11)",
            "Apple M2",
            "Mesa Intel(R) UHD Graphics 620 (KBL GT2)",
        ] {
            assert!(!is_software_rasteriser(gpu), "{gpu}");
        }
    }
}

#[cfg(test)]
mod font_tests {
    use eframe::egui::{self, FontFamily, FontId};
    use std::path::Path;

    /// Every character in the text of the front-end crates (string literals, lesson texts,
    /// not comments), what egui itself draws (the ellipsis of truncated text, the minus sign
    /// of negative drag values) and printable ASCII. (egui's macOS shortcut symbols are in
    /// none of its default fonts without the emoji fonts, which egui leaves out by default.)
    fn characters_the_app_shows() -> Vec<char> {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let mut text = String::from("\u{2026}\u{2212}");
        text.extend((' '..='~').collect::<Vec<char>>());
        let mut files = vec![root.join("assets/lessons-example.toml")];
        for dir in [
            "crates/app/src",
            "crates/live/src",
            "crates/render/src",
            "web/src",
        ] {
            let mut stack = vec![root.join(dir)];
            while let Some(d) = stack.pop() {
                for entry in std::fs::read_dir(&d).unwrap() {
                    let path = entry.unwrap().path();
                    if path.is_dir() {
                        stack.push(path);
                    } else if path.extension().is_some_and(|e| e == "rs") {
                        files.push(path);
                    }
                }
            }
        }
        for file in files {
            let source = std::fs::read_to_string(&file).unwrap();
            for line in source.lines() {
                let code = line.trim_start();
                if !code.starts_with("//") {
                    text.push_str(code);
                }
            }
        }
        let mut chars: Vec<char> = text.chars().filter(|c| !c.is_control()).collect();
        chars.sort_unstable();
        chars.dedup();
        chars
    }

    #[test]
    fn the_subset_fonts_cover_the_apps_text() {
        let ctx = egui::Context::default();
        panel_flutter_render::fonts::install(&ctx);
        let _ = ctx.run_ui(egui::RawInput::default(), |_| {});
        let chars = characters_the_app_shows();
        assert!(chars.len() > 95, "{} characters", chars.len());
        for family in [FontFamily::Proportional, FontFamily::Monospace] {
            let font = FontId::new(14.0, family.clone());
            let missing: String =
                ctx.fonts_mut(|f| chars.iter().filter(|&&c| !f.has_glyph(&font, c)).collect());
            assert!(
                missing.is_empty(),
                "{family:?} lacks {missing:?}: add its range to scripts/subset-fonts.sh"
            );
        }
    }
}
