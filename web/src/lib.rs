//! The web entry point: the same app as the desktop, started on the page's canvas. There are no
//! threads in the browser, so the simulation worker runs inside each frame in time slices
//! (`app::worker::WorkerCore::tick`). Build with `scripts/build-web.sh`.
//!
//! The page's query is a share link (`?lambda=500&controller=lqr`, see
//! `panel_flutter_live::share`): it is applied over the settings kept in the browser, a bad
//! parameter shows a notice, and the page title follows the state
//! (`panel-flutter - lambda 500 - LQR`), which also lets a test read it.

#[cfg(target_arch = "wasm32")]
mod entry {
    use eframe::egui;
    use panel_flutter_app::{share, PanelApp};
    use wasm_bindgen::prelude::*;

    /// The app, with the page title kept in step with its state.
    struct WebApp {
        inner: PanelApp,
        title: String,
        /// Notices the share link raised (for the page's test hook).
        link_notices: usize,
        /// The first frame that drew the live simulation has been reported.
        first_frame_reported: bool,
        /// The LQR lambda_max readout has been reported.
        lambda_max_reported: bool,
        /// The job of the explorer view the link opened has been reported.
        view_reported: bool,
    }

    impl WebApp {
        /// The LQR readout, once its Web Worker job is done: to the console and the body's
        /// `data-lambda-max-lqr` (read by scripts/web-test.sh).
        fn report_lambda_max(&mut self) {
            if self.lambda_max_reported {
                return;
            }
            let Some(result) = self
                .inner
                .lambda_max_of(panel_flutter_core::case::ControllerKind::Lqr)
            else {
                return;
            };
            self.lambda_max_reported = true;
            let text = match result {
                Ok([lo, _]) => format!("{lo}"),
                Err(e) => format!("none ({e})"),
            };
            web_sys::console::log_1(&format!("panel-flutter lambda_max lqr = {text}").into());
            if let Some(body) = web_sys::window()
                .and_then(|w| w.document())
                .and_then(|d| d.body())
            {
                let _ = body.set_attribute("data-lambda-max-lqr", &text);
            }
        }

        /// The explorer view a link opened (`?view=loci`), once its Web Worker job is done: to
        /// the console with the number of progress reports (read by scripts/web-test.sh). For
        /// the loci, the first lambda of the grid where the open loop is unstable.
        fn report_view(&mut self) {
            use panel_flutter_core::explorer::StudyResult;
            let tab = self.inner.explorer().tab;
            let Some(slot) = tab.slot() else {
                return;
            };
            if self.view_reported {
                return;
            }
            let Some(job) = self.inner.jobs().get(slot).filter(|j| !j.running) else {
                return;
            };
            self.view_reported = true;
            let text = match (&job.result, &job.error) {
                (Some(StudyResult::Loci(l)), _) => format!(
                    "first unstable open loop at {}",
                    l.first_unstable_lambda("open loop")
                        .map_or("none".into(), |x| format!("{x}"))
                ),
                (Some(_), _) => "done".into(),
                (None, Some(e)) => format!("failed ({e})"),
                (None, None) => "no result".into(),
            };
            web_sys::console::log_1(
                &format!(
                    "panel-flutter view {} = {text} after {} progress reports",
                    tab.stem(),
                    job.reports
                )
                .into(),
            );
        }

        /// Once the simulation is live: the time since the page started loading goes to the
        /// console and, with the state from the link, to `data-*` attributes of the body, so
        /// that a headless browser test can read them (scripts/web-test.sh).
        fn report_first_frame(&mut self) {
            if self.first_frame_reported || self.inner.latest().is_none() {
                return;
            }
            self.first_frame_reported = true;
            let Some(window) = web_sys::window() else {
                return;
            };
            let ms = window.performance().map_or(f64::NAN, |p| p.now());
            web_sys::console::log_1(&format!("panel-flutter first frame at {ms:.0} ms").into());
            if let Some(body) = window.document().and_then(|d| d.body()) {
                let s = &self.inner.settings;
                let _ = body.set_attribute("data-first-frame-ms", &format!("{ms:.0}"));
                let _ = body.set_attribute("data-lambda", &format!("{}", s.case.aero.lambda));
                let _ = body.set_attribute("data-controller", s.controller.kind.name());
                let _ = body.set_attribute("data-link-notices", &self.link_notices.to_string());
            }
        }
    }

    impl eframe::App for WebApp {
        fn ui(&mut self, ui: &mut egui::Ui, frame: &mut eframe::Frame) {
            self.inner.ui(ui, frame);
            // The title first: the test reads it back once the first frame is reported.
            let title = self
                .inner
                .lesson_title()
                .unwrap_or_else(|| share::title(&self.inner.settings));
            if title != self.title {
                if let Some(document) = web_sys::window().and_then(|w| w.document()) {
                    document.set_title(&title);
                }
                self.title = title;
            }
            self.report_first_frame();
            self.report_lambda_max();
            self.report_view();
        }

        fn save(&mut self, storage: &mut dyn eframe::Storage) {
            self.inner.save(storage);
        }

        fn clear_color(&self, visuals: &egui::Visuals) -> [f32; 4] {
            self.inner.clear_color(visuals)
        }

        fn persist_egui_memory(&self) -> bool {
            self.inner.persist_egui_memory()
        }
    }

    /// Downloads and the case-file picker for the app (`panel_flutter_app::files::WebFiles`):
    /// a download is a Blob behind a temporary object URL clicked through an `<a download>`;
    /// a picked file's text arrives asynchronously in a slot the app polls.
    fn web_files() -> panel_flutter_app::files::WebFiles {
        use std::cell::RefCell;
        use std::rc::Rc;
        let picked: Rc<RefCell<Option<String>>> = Rc::new(RefCell::new(None));
        let slot = picked.clone();
        panel_flutter_app::files::WebFiles {
            download: Box::new(|name, mime, bytes| {
                let _ = download(name, mime, bytes);
            }),
            pick_case: Box::new(move || {
                let _ = pick_file(slot.clone());
            }),
            picked_case: Box::new(move || picked.borrow_mut().take()),
        }
    }

    fn download(name: &str, mime: &str, bytes: &[u8]) -> Option<()> {
        let document = web_sys::window()?.document()?;
        let parts = js_sys::Array::new();
        parts.push(&js_sys::Uint8Array::from(bytes));
        let options = web_sys::BlobPropertyBag::new();
        options.set_type(mime);
        let blob = web_sys::Blob::new_with_u8_array_sequence_and_options(&parts, &options).ok()?;
        let url = web_sys::Url::create_object_url_with_blob(&blob).ok()?;
        let anchor = document
            .create_element("a")
            .ok()?
            .dyn_into::<web_sys::HtmlAnchorElement>()
            .ok()?;
        anchor.set_href(&url);
        anchor.set_download(name);
        anchor.click();
        // The browser test waits for this line (F12's screenshot).
        web_sys::console::log_1(
            &format!(
                "panel-flutter downloaded {name} ({} bytes, {mime})",
                bytes.len()
            )
            .into(),
        );
        web_sys::Url::revoke_object_url(&url).ok()
    }

    fn pick_file(slot: std::rc::Rc<std::cell::RefCell<Option<String>>>) -> Option<()> {
        let document = web_sys::window()?.document()?;
        let input = document
            .create_element("input")
            .ok()?
            .dyn_into::<web_sys::HtmlInputElement>()
            .ok()?;
        input.set_type("file");
        input.set_accept(".toml,text/plain");
        let chosen = input.clone();
        let on_change = Closure::<dyn FnMut(web_sys::Event)>::new(move |_: web_sys::Event| {
            let Some(file) = chosen.files().and_then(|f| f.get(0)) else {
                return;
            };
            let slot = slot.clone();
            wasm_bindgen_futures::spawn_local(async move {
                if let Ok(text) = wasm_bindgen_futures::JsFuture::from(file.text()).await {
                    *slot.borrow_mut() = text.as_string();
                }
            });
        });
        input.set_onchange(Some(on_change.as_ref().unchecked_ref()));
        // The input lives as long as the page may still fire its change event.
        on_change.forget();
        input.click();
        Some(())
    }

    thread_local! {
        /// The page's progress callback of the study running in this Web Worker (the study's
        /// progress hook must be `Sync`; a worker has one thread, so a thread-local holds it).
        static STUDY_PROGRESS: std::cell::RefCell<Option<js_sys::Function>> =
            const { std::cell::RefCell::new(None) };
    }

    /// One of the app's background jobs (`panel_flutter_core::explorer::Study`, JSON) on a case
    /// (TOML), run inside a Web Worker (web/study-worker.js): the same `run_study` as a desktop
    /// job's thread. `progress(json)` gets each `StudyProgress`; returns JSON
    /// `{"ok": StudyResult}` or `{"err": "why"}`.
    #[wasm_bindgen]
    pub fn run_study(case_toml: &str, study_json: &str, progress: js_sys::Function) -> String {
        use panel_flutter_core::explorer::{Study, StudyControl, StudyProgress};
        STUDY_PROGRESS.with(|p| *p.borrow_mut() = Some(progress));
        let report = |p: StudyProgress| {
            let Ok(text) = serde_json::to_string(&p) else {
                return;
            };
            STUDY_PROGRESS.with(|f| {
                if let Some(f) = f.borrow().as_ref() {
                    let _ = f.call1(&JsValue::NULL, &JsValue::from(text));
                }
            });
        };
        let result = panel_flutter_core::case::Case::from_toml(case_toml)
            .map_err(|e| e.to_string())
            .and_then(|case| {
                let study: Study = serde_json::from_str(study_json).map_err(|e| e.to_string())?;
                // A cancelled job's worker is terminated by the page.
                let control = StudyControl::reporting(&report);
                panel_flutter_core::explorer::run_study(&case, &study, &control)
                    .map_err(|e| e.to_string())
            });
        STUDY_PROGRESS.with(|p| *p.borrow_mut() = None);
        let reply = match result {
            Ok(r) => JobReply::Ok(r),
            Err(e) => JobReply::Err(e),
        };
        serde_json::to_string(&reply)
            .unwrap_or_else(|_| r#"{"err": "the result could not be written as JSON"}"#.into())
    }

    /// What a job's Web Worker returns, as JSON: `{"ok": StudyResult}` or `{"err": "why"}`.
    /// Typed, so that the result goes through the same JSON code as the progress reports (a
    /// `serde_json::Value` in between cost the module about 10 KB).
    #[derive(serde::Serialize, serde::Deserialize)]
    #[serde(rename_all = "lowercase")]
    enum JobReply {
        Ok(panel_flutter_core::explorer::StudyResult),
        Err(String),
    }

    /// One job in its Web Worker, with the handler of its messages.
    struct RunningJob {
        worker: web_sys::Worker,
        _on_message: Closure<dyn FnMut(web_sys::MessageEvent)>,
    }

    /// The app's background jobs in the browser, one Web Worker each: cancelling terminates the
    /// worker; reports queue up until the app polls them.
    fn web_jobs() -> panel_flutter_live::jobs::WebJobs {
        use panel_flutter_live::jobs::{JobError, JobEvent, JobId};
        use std::cell::RefCell;
        use std::collections::HashMap;
        use std::rc::Rc;
        let events: Rc<RefCell<Vec<JobEvent>>> = Rc::new(RefCell::new(Vec::new()));
        let running: Rc<RefCell<HashMap<JobId, RunningJob>>> =
            Rc::new(RefCell::new(HashMap::new()));
        let queue = events.clone();
        let jobs = running.clone();
        let start = move |id: JobId,
                          study: &panel_flutter_core::explorer::Study,
                          case: &panel_flutter_core::case::Case| {
            let fail = |why: String| JobEvent::Finished {
                id,
                result: Err(JobError::Failed(why)),
            };
            let (text, study_json) = match (case.to_toml(), serde_json::to_string(study)) {
                (Ok(t), Ok(s)) => (t, s),
                (Err(e), _) => return queue.borrow_mut().push(fail(e.to_string())),
                (_, Err(e)) => return queue.borrow_mut().push(fail(e.to_string())),
            };
            let options = web_sys::WorkerOptions::new();
            options.set_type(web_sys::WorkerType::Module);
            let worker = match web_sys::Worker::new_with_options("./study-worker.js", &options) {
                Ok(w) => w,
                Err(e) => {
                    return queue
                        .borrow_mut()
                        .push(fail(format!("no Web Worker: {e:?}")))
                }
            };
            let sink = queue.clone();
            let done = jobs.clone();
            let on_message = Closure::<dyn FnMut(web_sys::MessageEvent)>::new(
                move |message: web_sys::MessageEvent| {
                    let Some(event) = job_event(id, &message.data()) else {
                        return;
                    };
                    if matches!(event, JobEvent::Finished { .. }) {
                        if let Some(job) = done.borrow_mut().remove(&id) {
                            job.worker.terminate();
                        }
                    }
                    sink.borrow_mut().push(event);
                },
            );
            worker.set_onmessage(Some(on_message.as_ref().unchecked_ref()));
            let request = js_sys::Object::new();
            let _ = js_sys::Reflect::set(&request, &"case_toml".into(), &text.into());
            let _ = js_sys::Reflect::set(&request, &"study_json".into(), &study_json.into());
            if let Err(e) = worker.post_message(&request) {
                return queue.borrow_mut().push(fail(format!("{e:?}")));
            }
            jobs.borrow_mut().insert(
                id,
                RunningJob {
                    worker,
                    _on_message: on_message,
                },
            );
        };
        let cancel = move |id: JobId| {
            if let Some(job) = running.borrow_mut().remove(&id) {
                job.worker.terminate();
            }
        };
        panel_flutter_live::jobs::WebJobs {
            start: Box::new(start),
            cancel: Box::new(cancel),
            poll: Box::new(move || std::mem::take(&mut *events.borrow_mut())),
        }
    }

    /// A worker's message as the app's event (see web/study-worker.js for the format).
    fn job_event(id: u64, data: &JsValue) -> Option<panel_flutter_live::jobs::JobEvent> {
        use panel_flutter_live::jobs::{JobError, JobEvent};
        let get = |key: &str| {
            js_sys::Reflect::get(data, &key.into())
                .ok()
                .and_then(|v| v.as_string())
        };
        if let Some(text) = get("progress") {
            let progress = serde_json::from_str(&text).ok()?;
            return Some(JobEvent::Progress { id, progress });
        }
        let text = get("result")?;
        let result = match serde_json::from_str::<JobReply>(&text) {
            Ok(JobReply::Ok(result)) => Ok(result),
            Ok(JobReply::Err(why)) => Err(JobError::Failed(why)),
            Err(e) => Err(JobError::Failed(format!(
                "the study's result did not read: {e}"
            ))),
        };
        Some(JobEvent::Finished { id, result })
    }

    /// Called by the generated JavaScript when the module loads.
    #[wasm_bindgen(start)]
    pub fn start() {
        wasm_bindgen_futures::spawn_local(async {
            let Some(document) = web_sys::window().and_then(|w| w.document()) else {
                return;
            };
            let Some(canvas) = document
                .get_element_by_id("panel_flutter_canvas")
                .and_then(|e| e.dyn_into::<web_sys::HtmlCanvasElement>().ok())
            else {
                return;
            };
            let result = eframe::WebRunner::new()
                .start(
                    canvas,
                    eframe::WebOptions::default(),
                    Box::new(|cc| {
                        let stored = PanelApp::stored_settings(cc);
                        let location = web_sys::window().map(|w| w.location());
                        let query = location
                            .as_ref()
                            .and_then(|l| l.search().ok())
                            .unwrap_or_default();
                        let (settings, notices) = if query.len() > 1 {
                            share::decode(&query, &stored)
                        } else {
                            (stored, Vec::new())
                        };
                        let mut app = PanelApp::with_settings(cc, settings);
                        app.set_web_files(web_files());
                        app.set_web_jobs(web_jobs());
                        let mut notices = notices;
                        // `?lesson=K`: the built-in lesson from step K (its state replaces the
                        // rest of the link).
                        match share::lesson_step(&query) {
                            Some(Ok(k)) => {
                                if let Err(e) = app
                                    .open_lesson(panel_flutter_live::lesson::Lesson::builtin(), k)
                                {
                                    notices.push(e);
                                }
                            }
                            Some(Err(e)) => notices.push(e),
                            None => {}
                        }
                        let link_notices = notices.len();
                        for n in notices {
                            app.push_notice(n, true);
                        }
                        if let Some(l) = location {
                            let base = format!(
                                "{}{}",
                                l.origin().unwrap_or_default(),
                                l.pathname().unwrap_or_default()
                            );
                            app.set_share_base(base);
                        }
                        Ok(Box::new(WebApp {
                            inner: app,
                            title: String::new(),
                            link_notices,
                            first_frame_reported: false,
                            lambda_max_reported: false,
                            view_reported: false,
                        }))
                    }),
                )
                .await;
            if let (Err(e), Some(status)) = (result, document.get_element_by_id("status")) {
                status.set_text_content(Some(&format!("panel-flutter could not start: {e:?}")));
            }
        });
    }
}
