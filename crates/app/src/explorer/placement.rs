//! Actuator placement: the patches on a top view of the plate, one colour per channel; drag a
//! patch to move it, drag its corner handle to resize it. On release it snaps to whole
//! elements, the model is rebuilt and the placement study (T0_cr, lambda_cr and lambda_max of the
//! patch and its one-element moves) runs in the background, ending in a hint.

use eframe::egui;

use super::{PanelApp, Tab};
use crate::jobs::JobState;
use panel_flutter_core::case::{Case, Patch};
use panel_flutter_core::explorer::{StudyKind, StudyResult};

/// A drag in progress: which patch, and whether the handle (resize) or the body (move).
#[derive(Debug, Clone, Default)]
pub struct DragState {
    pub active: Option<(usize, bool)>,
    /// The patch as it is being dragged (metres, not yet snapped).
    pub preview: Option<Patch>,
    /// Where each patch was drawn (screen points), for the tests.
    pub screen_rects: Vec<egui::Rect>,
}

const CHANNEL_COLOURS: [egui::Color32; 4] = [
    egui::Color32::from_rgb(60, 140, 60),
    egui::Color32::from_rgb(40, 100, 190),
    egui::Color32::from_rgb(200, 120, 20),
    egui::Color32::from_rgb(160, 60, 160),
];

/// The patch snapped to element edges, at least one element each way, on the plate.
pub fn snap_to_elements(case: &Case, p: &Patch) -> Patch {
    let dx = case.plate.a / case.mesh.nx as f64;
    let dy = case.plate.b / case.mesh.ny as f64;
    let snap = |v: f64, d: f64, n: usize| ((v / d).round().clamp(0.0, n as f64)) as usize;
    let mut i0 = snap(p.x0, dx, case.mesh.nx);
    let mut i1 = snap(p.x1, dx, case.mesh.nx);
    let mut j0 = snap(p.y0, dy, case.mesh.ny);
    let mut j1 = snap(p.y1, dy, case.mesh.ny);
    if i1 <= i0 {
        if i0 >= case.mesh.nx {
            i0 = case.mesh.nx - 1;
        }
        i1 = i0 + 1;
    }
    if j1 <= j0 {
        if j0 >= case.mesh.ny {
            j0 = case.mesh.ny - 1;
        }
        j1 = j0 + 1;
    }
    let round = panel_flutter_core::case::round_to_micrometre;
    Patch {
        x0: round(i0 as f64 * dx),
        x1: round(i1 as f64 * dx),
        y0: round(j0 as f64 * dy),
        y1: round(j1 as f64 * dy),
        channel: p.channel,
    }
}

/// The editable top view; returns the patch index and its new (snapped) rectangle on release.
pub fn placement_editor(
    ui: &mut egui::Ui,
    case: &Case,
    drag: &mut DragState,
    size: egui::Vec2,
) -> Option<(usize, Patch)> {
    let (rect, response) = ui.allocate_exact_size(size, egui::Sense::click_and_drag());
    let painter = ui.painter_at(rect);
    let margin = 16.0;
    let (a, b) = (case.plate.a as f32, case.plate.b as f32);
    let scale = ((rect.width() - 2.0 * margin) / a).min((rect.height() - 2.0 * margin) / b);
    let origin = egui::pos2(rect.left() + margin, rect.bottom() - margin);
    let to_screen =
        |x: f64, y: f64| egui::pos2(origin.x + x as f32 * scale, origin.y - y as f32 * scale);
    painter.rect_filled(
        egui::Rect::from_two_pos(to_screen(0.0, 0.0), to_screen(a as f64, b as f64)),
        0.0,
        egui::Color32::from_rgb(225, 228, 235),
    );
    let grid = egui::Stroke::new(1.0, egui::Color32::from_gray(175));
    for i in 0..=case.mesh.nx {
        let x = case.plate.a * i as f64 / case.mesh.nx as f64;
        painter.line_segment([to_screen(x, 0.0), to_screen(x, case.plate.b)], grid);
    }
    for j in 0..=case.mesh.ny {
        let y = case.plate.b * j as f64 / case.mesh.ny as f64;
        painter.line_segment([to_screen(0.0, y), to_screen(case.plate.a, y)], grid);
    }
    painter.text(
        to_screen(0.0, case.plate.b) + egui::vec2(4.0, -4.0),
        egui::Align2::LEFT_BOTTOM,
        "flow ->   leading edge at x = 0",
        egui::FontId::proportional(12.0),
        egui::Color32::DARK_GRAY,
    );
    let screen_rect =
        |p: &Patch| egui::Rect::from_two_pos(to_screen(p.x0, p.y0), to_screen(p.x1, p.y1));
    let handle_of =
        |r: egui::Rect| egui::Rect::from_center_size(r.right_top(), egui::vec2(12.0, 12.0));
    drag.screen_rects.clear();
    for (i, p) in case.pzt.patches.iter().enumerate() {
        drag.screen_rects.push(screen_rect(p));
        let shown = match (&drag.active, &drag.preview) {
            (Some((k, _)), Some(preview)) if *k == i => preview.clone(),
            _ => p.clone(),
        };
        let colour = CHANNEL_COLOURS[p.channel % CHANNEL_COLOURS.len()];
        let r = screen_rect(&shown);
        painter.rect_filled(r, 0.0, colour.gamma_multiply(0.6));
        painter.rect_stroke(
            r,
            0.0,
            egui::Stroke::new(2.0, colour),
            egui::StrokeKind::Inside,
        );
        painter.rect_filled(handle_of(r), 2.0, colour);
        painter.text(
            r.center(),
            egui::Align2::CENTER_CENTER,
            format!("{} (ch {})", i + 1, p.channel + 1),
            egui::FontId::proportional(12.0),
            egui::Color32::BLACK,
        );
    }
    if response.drag_started() {
        if let Some(pos) = response.interact_pointer_pos() {
            drag.active = case
                .pzt
                .patches
                .iter()
                .enumerate()
                .rev()
                .find_map(|(i, p)| {
                    let r = screen_rect(p);
                    if handle_of(r).contains(pos) {
                        Some((i, true))
                    } else {
                        r.contains(pos).then_some((i, false))
                    }
                });
            drag.preview = drag
                .active
                .and_then(|(i, _)| case.pzt.patches.get(i).cloned());
        }
    }
    if response.dragged() {
        if let (Some((_, resize)), Some(p)) = (drag.active, drag.preview.as_mut()) {
            let d = response.drag_delta();
            let (dx, dy) = ((d.x / scale) as f64, (-d.y / scale) as f64);
            if resize {
                p.x1 += dx;
                p.y1 += dy;
            } else {
                p.x0 += dx;
                p.x1 += dx;
                p.y0 += dy;
                p.y1 += dy;
            }
        }
    }
    if response.drag_stopped() {
        let done = drag.active.take();
        let preview = drag.preview.take();
        if let (Some((i, _)), Some(p)) = (done, preview) {
            let snapped = snap_to_elements(case, &p);
            if case.pzt.patches.get(i) != Some(&snapped) {
                return Some((i, snapped));
            }
        }
    }
    None
}

pub fn placement_ui(ui: &mut egui::Ui, app: &mut PanelApp, job: Option<&JobState>) {
    let info = app.model().map(|m| (m.t0_cr, m.lambda_cr));
    ui.label(format!(
        "Now: T0_cr = {} C, lambda_cr = {}, lambda_max ({}) = {}",
        info.and_then(|i| i.0)
            .map_or("-".into(), |v| format!("{v:.2}")),
        info.and_then(|i| i.1)
            .map_or("-".into(), |v| format!("{v:.1}")),
        super::views::controller_label(app.explorer.specs.placement.controller),
        app.lambda_max_of(app.explorer.specs.placement.controller)
            .and_then(|r| r.as_ref().ok())
            .map_or("-".into(), |b| format!("{:.0}", b[0]))
    ));
    ui.label(
        "Drag a patch to move it, its corner square to resize it; it snaps to elements on release.",
    );
    let width = ui.available_width().min(640.0);
    let case = app.settings.case.clone();
    let ratio = (case.plate.b / case.plate.a) as f32;
    let size = egui::vec2(width, (width * ratio + 32.0).min(360.0));
    let before = ui.cursor().min;
    let mut drag = std::mem::take(&mut app.explorer.drag);
    let released = placement_editor(ui, &case, &mut drag, size);
    app.explorer.drag = drag;
    if let Some((i, patch)) = released {
        app.settings.case.pzt.patches[i] = patch.clone();
        app.explorer.specs.placement.patch = i;
        app.notice(
            format!(
                "patch {} moved to x {:.0}-{:.0} mm, y {:.0}-{:.0} mm: rebuilding",
                i + 1,
                patch.x0 * 1e3,
                patch.x1 * 1e3,
                patch.y0 * 1e3,
                patch.y1 * 1e3
            ),
            false,
        );
        app.rebuild();
        app.start_study(Tab::Study(StudyKind::Placement));
    }
    if let Some(StudyResult::Placement(p)) = job.and_then(|j| j.result.as_ref()) {
        super::views::placement_table(ui, p);
    }
    app.explorer.view_rect = Some(egui::Rect::from_min_max(before, ui.min_rect().max));
}
