//! The 3-D panel inside the egui layout (on the desktop a wgpu paint callback,
//! `view3d_gpu`; in the browser, or without wgpu, egui's painter, `panel_mesh`), its colour
//! legend, and the 2-D top view of the PZT layout and the observation point.

use std::sync::Arc;

use eframe::egui;

use super::PanelApp;
use panel_flutter_scene::{build_geometry, diverging_colour, uniforms};

/// The 3-D view: drag to orbit, scroll to zoom; the legend beside it.
pub fn panel_view_ui(ui: &mut egui::Ui, app: &mut PanelApp, size: egui::Vec2) {
    let legend_w = 70.0;
    ui.horizontal(|ui| {
        let view_size = egui::vec2((size.x - legend_w).max(50.0), size.y);
        let (rect, response) = ui.allocate_exact_size(view_size, egui::Sense::drag());
        if response.dragged() {
            let d = response.drag_delta();
            app.settings.camera.orbit(-d.x * 0.01, d.y * 0.01);
        }
        if response.hovered() {
            let scroll = ui.input(|i| i.smooth_scroll_delta.y);
            if scroll != 0.0 {
                app.settings.camera.zoom((-scroll * 0.002).exp());
            }
        }
        let Some(sampler) = app.sampler().cloned() else {
            ui.painter()
                .rect_filled(rect, 4.0, egui::Color32::from_gray(235));
            ui.painter().text(
                rect.center(),
                egui::Align2::CENTER_CENTER,
                "building the model...",
                egui::FontId::proportional(18.0),
                egui::Color32::DARK_GRAY,
            );
            return;
        };
        let eta = app.displayed_eta(ui.input(|i| i.time));
        let w = sampler.deflection(&eta);
        let view = app.settings.view;
        let aspect = rect.width() / rect.height().max(1.0);
        if app.frame_camera {
            app.frame_camera = false;
            // Framed for a deflection of the colour range (the expected amplitude).
            let z = sampler.h_over_a * view.exaggeration * view.colour_range;
            app.settings.camera = app.settings.camera.framed(
                sampler.centre(),
                &panel_flutter_scene::framing_points(&sampler, z),
                aspect,
                panel_flutter_render::FRAME_FILL,
            );
        }
        let geometry = Arc::new(build_geometry(&sampler, &w, &view));
        let voltage =
            app.latest().map_or(0.0, |s| s.voltage_v) / app.settings.controller.v_max.max(1e-9);
        let u = uniforms(
            &sampler,
            &app.settings.camera,
            &view,
            aspect,
            voltage as f32,
        );
        if app.render_available() {
            #[cfg(not(target_arch = "wasm32"))]
            super::view3d_gpu::add_callback(ui, app, rect, geometry, u);
        } else {
            paint_with_egui(ui, app, rect, &geometry, &u);
        }
        ui.painter().text(
            rect.left_top() + egui::vec2(8.0, 6.0),
            egui::Align2::LEFT_TOP,
            format!("deflection x{:.0}   flow ->", view.exaggeration),
            egui::FontId::proportional(14.0),
            egui::Color32::from_rgb(30, 60, 140),
        );
        legend_ui(
            ui,
            app.settings.view.colour_range,
            egui::vec2(legend_w, size.y),
        );
    });
}

/// The view drawn by egui's painter (`panel_mesh`): the browser's way, and the desktop's
/// without wgpu.
fn paint_with_egui(
    ui: &egui::Ui,
    app: &PanelApp,
    rect: egui::Rect,
    geometry: &panel_flutter_scene::SceneGeometry,
    u: &panel_flutter_scene::Uniforms,
) {
    let from_below = app.settings.camera.pitch < 0.0;
    ui.painter()
        .with_clip_rect(rect)
        .extend(super::panel_mesh::panel_shapes(
            geometry, u, rect, from_below,
        ));
}

fn legend_ui(ui: &mut egui::Ui, range: f32, size: egui::Vec2) {
    let (rect, _) = ui.allocate_exact_size(size, egui::Sense::hover());
    let painter = ui.painter();
    let bar = egui::Rect::from_min_size(
        rect.left_top() + egui::vec2(6.0, 24.0),
        egui::vec2(16.0, rect.height() - 48.0),
    );
    let steps = 48;
    for k in 0..steps {
        let t0 = k as f32 / steps as f32;
        let t1 = (k + 1) as f32 / steps as f32;
        let value = 1.0 - 2.0 * (t0 + t1) * 0.5;
        let [r, g, b] = diverging_colour(value);
        let cell = egui::Rect::from_min_max(
            egui::pos2(bar.left(), bar.top() + t0 * bar.height()),
            egui::pos2(bar.right(), bar.top() + t1 * bar.height()),
        );
        painter.rect_filled(
            cell,
            0.0,
            egui::Color32::from_rgb((r * 255.0) as u8, (g * 255.0) as u8, (b * 255.0) as u8),
        );
    }
    let font = egui::FontId::proportional(13.0);
    let text = ui.visuals().text_color();
    painter.text(
        egui::pos2(bar.left(), rect.top() + 4.0),
        egui::Align2::LEFT_TOP,
        "w/h",
        font.clone(),
        text,
    );
    for (frac, v) in [(0.0, range), (0.5, 0.0), (1.0, -range)] {
        painter.text(
            egui::pos2(bar.right() + 4.0, bar.top() + frac * bar.height()),
            egui::Align2::LEFT_CENTER,
            format!("{v:+.2}"),
            font.clone(),
            text,
        );
    }
}

/// The sensors the observer reads: a displacement sensor as a diamond, a strain sensor as its
/// rectangle, each numbered as in `[[sensors]]`.
fn draw_sensors(
    painter: &egui::Painter,
    sensors: &[panel_flutter_core::case::Sensor],
    b_over_a: f32,
    a: f32,
    to_screen: &dyn Fn(f32, f32) -> egui::Pos2,
    font: &egui::FontId,
) {
    let colour = egui::Color32::from_rgb(20, 110, 200);
    let stroke = egui::Stroke::new(2.0, colour);
    for (i, sensor) in sensors.iter().enumerate() {
        let label_at = match *sensor {
            panel_flutter_core::case::Sensor::Displacement {
                x_over_a, y_over_b, ..
            } => {
                let c = to_screen(x_over_a as f32, y_over_b as f32 * b_over_a);
                let r = 6.0;
                painter.add(egui::Shape::convex_polygon(
                    vec![
                        c + egui::vec2(0.0, -r),
                        c + egui::vec2(r, 0.0),
                        c + egui::vec2(0.0, r),
                        c + egui::vec2(-r, 0.0),
                    ],
                    colour,
                    egui::Stroke::NONE,
                ));
                c + egui::vec2(8.0, 0.0)
            }
            panel_flutter_core::case::Sensor::Strain { x0, x1, y0, y1, .. } => {
                let r = egui::Rect::from_two_pos(
                    to_screen(x0 as f32 / a, y0 as f32 / a),
                    to_screen(x1 as f32 / a, y1 as f32 / a),
                );
                painter.rect_stroke(r.shrink(3.0), 0.0, stroke, egui::StrokeKind::Inside);
                r.right_top() + egui::vec2(4.0, 8.0)
            }
        };
        painter.text(
            label_at,
            egui::Align2::LEFT_CENTER,
            format!("s{}", i + 1),
            font.clone(),
            colour,
        );
    }
}

/// Top view: plate, elements, PZT patches tinted by voltage, observation point, sensors, flow
/// direction.
pub fn top_view_ui(ui: &mut egui::Ui, app: &PanelApp, size: egui::Vec2) {
    ui.label(egui::RichText::new("PZT layout (top view)").strong());
    let (rect, _) = ui.allocate_exact_size(
        egui::vec2(size.x, (size.y - 30.0).max(60.0)),
        egui::Sense::hover(),
    );
    let Some(s) = app.sampler() else { return };
    let painter = ui.painter();
    let margin = 24.0;
    let scale = ((rect.width() - 2.0 * margin) / 1.0)
        .min((rect.height() - 2.0 * margin) / s.b_over_a.max(1e-3));
    let origin = egui::pos2(rect.left() + margin, rect.bottom() - margin);
    let to_screen = |x: f32, y: f32| egui::pos2(origin.x + x * scale, origin.y - y * scale);
    let plate = egui::Rect::from_two_pos(to_screen(0.0, 0.0), to_screen(1.0, s.b_over_a));
    painter.rect_filled(plate, 0.0, egui::Color32::from_rgb(225, 228, 235));
    let grid = egui::Stroke::new(1.0, egui::Color32::from_gray(170));
    for i in 0..=s.mesh[0] {
        let x = i as f32 / s.mesh[0] as f32;
        painter.line_segment([to_screen(x, 0.0), to_screen(x, s.b_over_a)], grid);
    }
    for j in 0..=s.mesh[1] {
        let y = j as f32 / s.mesh[1] as f32 * s.b_over_a;
        painter.line_segment([to_screen(0.0, y), to_screen(1.0, y)], grid);
    }
    // Each patch in its own channel's voltage.
    let v_max = app.settings.controller.v_max.max(1e-9);
    let ceramic = egui::Color32::from_rgb(115, 140, 115);
    let fill_for = |volts: f64| {
        let frac = (volts / v_max).clamp(-1.0, 1.0) as f32;
        let driven = if frac >= 0.0 {
            egui::Color32::from_rgb(255, 140, 13)
        } else {
            egui::Color32::from_rgb(140, 64, 217)
        };
        ceramic.lerp_to_gamma(driven, frac.abs())
    };
    for (p, channel) in s.patches.iter().zip(&s.patch_channels) {
        let volts = app
            .latest()
            .and_then(|l| l.voltages_v.get(*channel).copied())
            .unwrap_or(0.0);
        let r = egui::Rect::from_two_pos(to_screen(p[0], p[2]), to_screen(p[1], p[3]));
        painter.rect_filled(r, 0.0, fill_for(volts));
        painter.rect_stroke(
            r,
            0.0,
            egui::Stroke::new(2.0, egui::Color32::from_rgb(13, 90, 13)),
            egui::StrokeKind::Inside,
        );
    }
    let obs = to_screen(s.observation[0], s.observation[1]);
    painter.circle_filled(obs, 5.0, egui::Color32::from_rgb(200, 20, 20));
    let font = egui::FontId::proportional(13.0);
    if let Some(info) = app.model() {
        let case = &info.built.model.case;
        let a = case.plate.a as f32;
        draw_sensors(
            painter,
            &case.sensors,
            case.plate.b as f32 / a,
            a,
            &to_screen,
            &font,
        );
    }
    painter.text(
        obs + egui::vec2(7.0, -7.0),
        egui::Align2::LEFT_BOTTOM,
        "w observed",
        font.clone(),
        egui::Color32::from_rgb(160, 20, 20),
    );
    let y_mid = rect.top() + 10.0;
    painter.arrow(
        egui::pos2(plate.left(), y_mid),
        egui::vec2(plate.width() * 0.4, 0.0),
        egui::Stroke::new(2.0, egui::Color32::from_rgb(26, 115, 242)),
    );
    painter.text(
        egui::pos2(plate.left() + plate.width() * 0.42, y_mid),
        egui::Align2::LEFT_CENTER,
        "flow",
        font.clone(),
        egui::Color32::from_rgb(26, 115, 242),
    );
    painter.text(
        plate.left_bottom() + egui::vec2(0.0, 4.0),
        egui::Align2::LEFT_TOP,
        {
            let volts = app.latest().map_or(&[][..], |l| &l.voltages_v[..]);
            let text: Vec<String> = volts.iter().map(|v| format!("{v:+.0}")).collect();
            format!(
                "{} x {} elements, PZT {} V",
                s.mesh[0],
                s.mesh[1],
                if text.is_empty() {
                    "-".to_string()
                } else {
                    text.join(" / ")
                }
            )
        },
        font,
        ui.visuals().text_color(),
    );
}
