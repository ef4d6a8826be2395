//! The web entry point: the same app as the desktop, started on the page's canvas. There are no
//! threads in the browser, so the simulation worker runs inside each frame in time slices
//! (`app::worker::WorkerCore::tick`). Build with `scripts/build-web.sh`.

#[cfg(target_arch = "wasm32")]
mod entry {
    use wasm_bindgen::prelude::*;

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
                    Box::new(|cc| Ok(Box::new(panel_flutter::app::PanelApp::new(cc)))),
                )
                .await;
            if let (Err(e), Some(status)) = (result, document.get_element_by_id("status")) {
                status.set_text_content(Some(&format!("panel-flutter could not start: {e:?}")));
            }
        });
    }
}
