//! Files out of the app and into it: the case as TOML, the plotted history as CSV, the window
//! as PNG. The desktop writes them to disk (`PanelApp::save_case`, screenshots); in the browser
//! they become downloads and a case comes from the page's file picker, through the hooks the
//! web crate installs (`WebFiles`), so this crate needs no browser bindings.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};

use eframe::egui;

use super::worker::{HistoryPoint, MAX_PLOTTED_MODES};
use super::PanelApp;
use panel_flutter_core::case::Case;

/// A screenshot on its way to a download: PNG bytes, or why it failed.
pub type PendingPng = Arc<Mutex<Option<Result<Vec<u8>, String>>>>;

/// Hands a file to the page as a download: name, MIME type, contents.
pub type Downloader = Box<dyn Fn(&str, &str, &[u8])>;

/// The page's side of the file actions (installed by the web crate).
pub struct WebFiles {
    pub download: Downloader,
    /// Opens the page's file picker for a case file.
    pub pick_case: Box<dyn Fn()>,
    /// The text of a case file the user picked, once (polled every frame).
    pub picked_case: Box<dyn FnMut() -> Option<String>>,
}

/// The plotted history as CSV: tau, t_s, w_over_h, voltage_v, the plotted eta_i and, when an
/// observer ran, w_over_h_estimate.
pub fn history_csv(history: &VecDeque<HistoryPoint>, omega0: f64, modes: usize) -> String {
    let modes = modes.min(MAX_PLOTTED_MODES);
    let estimate = history.iter().any(|p| p.estimate_w_over_h.is_finite());
    let mut text = String::from("tau,t_s,w_over_h,voltage_v");
    for i in 1..=modes {
        text.push_str(&format!(",eta_{i}"));
    }
    if estimate {
        text.push_str(",w_over_h_estimate");
    }
    text.push('\n');
    for p in history {
        text.push_str(&format!(
            "{:.9e},{:.9e},{:.9e},{:.9e}",
            p.tau,
            p.tau / omega0,
            p.w_over_h,
            p.voltage_v
        ));
        for e in &p.eta[..modes] {
            text.push_str(&format!(",{e:.9e}"));
        }
        if estimate {
            text.push_str(&format!(",{:.9e}", p.estimate_w_over_h));
        }
        text.push('\n');
    }
    text
}

/// A screenshot as PNG bytes.
pub fn encode_png(image: &egui::ColorImage) -> Result<Vec<u8>, String> {
    let [w, h] = image.size;
    let bytes: Vec<u8> = image.pixels.iter().flat_map(|c| c.to_array()).collect();
    let rgba = image::RgbaImage::from_raw(w as u32, h as u32, bytes)
        .ok_or("screenshot has the wrong size")?;
    let mut out = std::io::Cursor::new(Vec::new());
    rgba.write_to(&mut out, image::ImageFormat::Png)
        .map_err(|e| e.to_string())?;
    Ok(out.into_inner())
}

impl PanelApp {
    /// Installs the page's download and file-picker hooks (the web build).
    pub fn set_web_files(&mut self, files: WebFiles) {
        self.web_files = Some(files);
    }

    /// The case as the app runs it: the controller settings of the controls applied.
    pub fn case_for_saving(&self) -> Case {
        super::worker::design_case(
            &self.settings.case,
            &self.settings.controller,
            self.model().map(|m| m.built.design_modal()),
        )
    }

    /// An export of the explorer: a download in the browser, natively a file in
    /// `SCREENSHOT_DIR` (written whole or not at all).
    pub(crate) fn export_file(&mut self, name: &str, mime: &str, bytes: &[u8]) {
        if self.web_files.is_some() {
            self.download(name, mime, bytes);
            return;
        }
        #[cfg(not(target_arch = "wasm32"))]
        {
            let stamp = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_millis())
                .unwrap_or(0);
            let dir = std::path::PathBuf::from(super::SCREENSHOT_DIR);
            let path = dir.join(format!("{stamp}-{name}"));
            let result = std::fs::create_dir_all(&dir)
                .and_then(|_| panel_flutter_core::atomic_file::write_atomically(&path, bytes));
            match result {
                Ok(()) => self.notice(format!("exported {}", path.display()), false),
                Err(e) => self.notice(format!("cannot write {}: {e}", path.display()), true),
            }
        }
        #[cfg(target_arch = "wasm32")]
        self.notice(format!("cannot export {name}: no download hook"), true);
    }

    fn download(&mut self, name: &str, mime: &str, bytes: &[u8]) {
        if let Some(files) = &self.web_files {
            (files.download)(name, mime, bytes);
            self.notice(format!("downloaded {name}"), false);
        }
    }

    /// The window as a PNG download once egui has drawn the next frame (the browser's
    /// screenshot: the Files button and the S key).
    pub(crate) fn request_download_screenshot(&mut self, ctx: &egui::Context) {
        let slot: PendingPng = self.screenshot_png.clone();
        let ctx2 = ctx.clone();
        ctx.request_screenshot(move |image| {
            if let Ok(mut s) = slot.lock() {
                *s = Some(encode_png(&image));
            }
            ctx2.request_repaint();
        });
    }

    /// A picked case file is opened, a finished screenshot downloaded (called every frame).
    pub(crate) fn poll_web_files(&mut self) {
        let picked = self.web_files.as_mut().and_then(|f| (f.picked_case)());
        if let Some(text) = picked {
            match Case::from_toml(&text) {
                Ok(case) => {
                    self.settings.case = case;
                    self.notice("opened the case file", false);
                    self.rebuild();
                }
                Err(e) => self.notice(format!("cannot open the case file: {e}"), true),
            }
        }
        let png = self.screenshot_png.lock().ok().and_then(|mut s| s.take());
        match png {
            Some(Ok(bytes)) => self.download("panel-flutter.png", "image/png", &bytes),
            Some(Err(e)) => self.notice(format!("screenshot failed: {e}"), true),
            None => {}
        }
    }

    /// The browser's file actions: downloads of the window, the case and the history, and a
    /// case opened from disk.
    pub(crate) fn web_files_ui(&mut self, ui: &mut egui::Ui, ctx: &egui::Context) {
        if self.web_files.is_none() {
            return;
        }
        ui.separator();
        ui.heading("Files");
        ui.horizontal(|ui| {
            if ui.button("Screenshot (PNG, S)").clicked() {
                self.request_download_screenshot(ctx);
            }
            if ui.button("Case (TOML)").clicked() {
                match self.case_for_saving().to_toml() {
                    Ok(text) => self.download("panel.toml", "application/toml", text.as_bytes()),
                    Err(e) => self.notice(format!("cannot write the case: {e}"), true),
                }
            }
            if ui.button("History (CSV)").clicked() {
                let omega0 = self.model().map_or(1.0, |m| m.built.modal.omega0);
                let modes = self.model().map_or(0, |m| m.built.modal.n);
                let text = history_csv(&self.history, omega0, modes);
                self.download("panel-flutter-history.csv", "text/csv", text.as_bytes());
            }
        });
        if ui.button("Open case file...").clicked() {
            if let Some(files) = &self.web_files {
                (files.pick_case)();
            }
        }
        ui.label(
            egui::RichText::new(
                "Rerun recordings are desktop-only (the Rerun SDK is built for native targets only); the CSV has the same time series.",
            )
            .small(),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_history_csv_has_a_row_per_point_and_the_estimate_when_there_is_one() {
        let point = |tau: f64, estimate: f64| HistoryPoint {
            tau,
            w_over_h: 0.5 * tau,
            w_dot_over_h: 0.0,
            voltage_v: -tau,
            eta: [0.25; MAX_PLOTTED_MODES],
            estimate_w_over_h: estimate,
        };
        let history: VecDeque<HistoryPoint> = (0..3).map(|i| point(i as f64, f64::NAN)).collect();
        let text = history_csv(&history, 2.0, 2);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], "tau,t_s,w_over_h,voltage_v,eta_1,eta_2");
        assert_eq!(lines.len(), 4);
        let cells: Vec<f64> = lines[2].split(',').map(|c| c.parse().unwrap()).collect();
        assert_eq!(cells, vec![1.0, 0.5, 0.5, -1.0, 0.25, 0.25]);
        let observed: VecDeque<HistoryPoint> = [point(0.0, 0.1)].into_iter().collect();
        let text = history_csv(&observed, 2.0, 1);
        assert!(text.starts_with("tau,t_s,w_over_h,voltage_v,eta_1,w_over_h_estimate\n"));
        assert!(text.trim_end().ends_with("1.000000000e-1"), "{text}");
    }

    #[test]
    fn a_screenshot_encodes_to_a_png_of_its_size() {
        let image = egui::ColorImage::new([7, 3], vec![egui::Color32::RED; 21]);
        let bytes = encode_png(&image).unwrap();
        let back = image::load_from_memory(&bytes).unwrap().to_rgba8();
        assert_eq!(back.dimensions(), (7, 3));
        assert_eq!(back.get_pixel(6, 2).0, [255, 0, 0, 255]);
    }
}
