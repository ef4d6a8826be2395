//! Live time histories (egui_plot): w/h at the observation point, the actuator voltage with
//! the +-V_max limits, the modal amplitudes and the phase portrait. The history is a bounded
//! ring buffer; each curve is decimated to about two points per pixel column (min and max of
//! each bucket), so a long run stays smooth.

use std::collections::VecDeque;

use eframe::egui;
use egui_plot::{HLine, Legend, Line, Plot};

use super::worker::{HistoryPoint, MAX_PLOTTED_MODES};
use super::AppSettings;
pub use panel_flutter_live::LivePlot;

/// Keeps the extremes of each of `buckets` equal slices, in order.
pub fn decimate(points: &[[f64; 2]], buckets: usize) -> Vec<[f64; 2]> {
    if points.len() <= 2 * buckets.max(1) {
        return points.to_vec();
    }
    let per = points.len().div_ceil(buckets.max(1));
    let mut out = Vec::with_capacity(2 * buckets + 2);
    for chunk in points.chunks(per) {
        let (mut lo, mut hi) = (0, 0);
        for (i, p) in chunk.iter().enumerate() {
            if p[1] < chunk[lo][1] {
                lo = i;
            }
            if p[1] > chunk[hi][1] {
                hi = i;
            }
        }
        let (a, b) = if lo <= hi { (lo, hi) } else { (hi, lo) };
        out.push(chunk[a]);
        if b != a {
            out.push(chunk[b]);
        }
    }
    out
}

const MODE_COLOURS: [egui::Color32; MAX_PLOTTED_MODES] = [
    egui::Color32::from_rgb(31, 119, 180),
    egui::Color32::from_rgb(255, 127, 14),
    egui::Color32::from_rgb(44, 160, 44),
    egui::Color32::from_rgb(214, 39, 40),
    egui::Color32::from_rgb(148, 103, 189),
    egui::Color32::from_rgb(140, 86, 75),
    egui::Color32::from_rgb(227, 119, 194),
    egui::Color32::from_rgb(127, 127, 127),
];

/// The colour of mode (or root-locus branch) `i`, repeating after eight.
pub fn mode_colour(i: usize) -> egui::Color32 {
    MODE_COLOURS[i % MODE_COLOURS.len()]
}

/// The plotted stretch of the history: the last `window_tau`.
pub fn window(history: &VecDeque<HistoryPoint>, window_tau: f64) -> Vec<&HistoryPoint> {
    let now = history.back().map_or(0.0, |p| p.tau);
    let start = history.partition_point(|p| p.tau < now - window_tau);
    let (a, b) = history.as_slices();
    a.iter().chain(b.iter()).skip(start).collect()
}

/// The four live plots, two by two; `framed`: the one a lesson step points at.
pub fn plots_ui(
    ui: &mut egui::Ui,
    history: &VecDeque<HistoryPoint>,
    settings: &AppSettings,
    modes: usize,
    framed: Option<LivePlot>,
) {
    let window = window(history, settings.window_tau);
    let avail = ui.available_size();
    let size = egui::vec2(
        ((avail.x - 16.0) / 2.0).max(100.0),
        ((avail.y - 24.0) / 2.0).max(80.0),
    );
    for row in LivePlot::ALL.chunks(2) {
        ui.horizontal(|ui| {
            for &which in row {
                let response = plot_ui(ui, which, &window, settings, modes, size, 2.0);
                if framed == Some(which) {
                    ui.painter().rect_stroke(
                        response.rect.expand(2.0),
                        4.0,
                        egui::Stroke::new(2.0, LESSON_ACCENT),
                        egui::StrokeKind::Outside,
                    );
                }
            }
        });
    }
}

/// The frame around the plot a lesson step points at.
pub const LESSON_ACCENT: egui::Color32 = egui::Color32::from_rgb(230, 160, 20);

/// One live plot of `size`; `line_width` in points.
pub fn plot_ui(
    ui: &mut egui::Ui,
    which: LivePlot,
    window: &[&HistoryPoint],
    settings: &AppSettings,
    modes: usize,
    size: egui::Vec2,
    line_width: f32,
) -> egui::Response {
    // A min-max pair every two pixel columns: a line's look is kept, and its triangles, which
    // a software rasteriser pays for one by one, are halved.
    let buckets = ((0.5 * size.x) as usize).max(50);
    let series = |f: &dyn Fn(&HistoryPoint) -> f64| -> Vec<[f64; 2]> {
        decimate(
            &window.iter().map(|p| [p.tau, f(p)]).collect::<Vec<_>>(),
            buckets,
        )
    };
    let v_max = settings.controller.v_max;
    let fixed = |id: &str, x_label: &str, y_label: &str| {
        Plot::new(id)
            .width(size.x)
            .height(size.y)
            .x_axis_label(x_label)
            .y_axis_label(y_label)
            // The frame is cleared to the background: a filled plot area costs several ms a
            // frame on a software rasteriser.
            .show_background(false)
            .allow_drag(false)
            .allow_zoom(false)
            .allow_scroll(false)
    };
    match which {
        LivePlot::Deflection => {
            fixed("w_plot", "tau", "w/h (observed)")
                .include_y(-0.1)
                .include_y(0.1)
                .legend(Legend::default())
                .show(ui, |p| {
                    p.line(
                        Line::new("w/h", series(&|q| q.w_over_h))
                            .color(egui::Color32::from_rgb(31, 119, 180))
                            .width(line_width),
                    );
                    if window.iter().any(|q| q.estimate_w_over_h.is_finite()) {
                        p.line(
                            Line::new("observer estimate", series(&|q| q.estimate_w_over_h))
                                .color(egui::Color32::from_rgb(230, 85, 13))
                                .style(egui_plot::LineStyle::dashed_dense())
                                .width(0.75 * line_width),
                        );
                    }
                })
                .response
        }
        LivePlot::Voltage => {
            fixed("v_plot", "tau", "voltage (V)")
                .include_y(-1.1 * v_max)
                .include_y(1.1 * v_max)
                .show(ui, |p| {
                    let limit = egui::Color32::from_rgb(200, 40, 40);
                    p.hline(HLine::new("+V_max", v_max).color(limit));
                    p.hline(HLine::new("-V_max", -v_max).color(limit));
                    p.line(
                        Line::new("V", series(&|q| q.voltage_v))
                            .color(egui::Color32::from_rgb(214, 120, 20))
                            .width(line_width),
                    );
                })
                .response
        }
        LivePlot::Modes => {
            fixed("eta_plot", "tau", "modal eta_i")
                .legend(Legend::default())
                .show(ui, |p| {
                    for i in 0..modes.min(MAX_PLOTTED_MODES) {
                        p.line(
                            Line::new(format!("eta_{}", i + 1), series(&|q| q.eta[i]))
                                .color(MODE_COLOURS[i])
                                .width(0.5 * line_width),
                        );
                    }
                })
                .response
        }
        LivePlot::Phase => {
            let phase: Vec<[f64; 2]> = window
                .iter()
                .map(|p| [p.w_over_h, p.w_dot_over_h])
                .collect();
            let step = phase.len().div_ceil(4 * buckets).max(1);
            let phase: Vec<[f64; 2]> = phase.into_iter().step_by(step).collect();
            fixed("phase_plot", "w/h", "d(w/h)/dtau")
                .show(ui, |p| {
                    p.line(
                        Line::new("phase portrait", phase)
                            .color(egui::Color32::from_rgb(148, 103, 189))
                            .width(0.5 * line_width),
                    );
                })
                .response
        }
    }
}

#[cfg(test)]
mod tests {
    use super::decimate;

    #[test]
    fn decimation_keeps_the_extremes_and_bounds_the_count() {
        let pts: Vec<[f64; 2]> = (0..10_000)
            .map(|i| [i as f64, (i as f64 * 0.01).sin()])
            .collect();
        let d = decimate(&pts, 100);
        assert!(d.len() <= 200);
        let max = d.iter().map(|p| p[1]).fold(f64::MIN, f64::max);
        let min = d.iter().map(|p| p[1]).fold(f64::MAX, f64::min);
        assert!((max - 1.0).abs() < 1e-4 && (min + 1.0).abs() < 1e-4);
        assert!(d.windows(2).all(|w| w[0][0] <= w[1][0]), "order kept");
    }
}
