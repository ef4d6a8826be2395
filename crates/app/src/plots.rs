//! Live time histories (egui_plot): w/h at the observation point, the actuator voltage with
//! the +-V_max limits, the modal amplitudes and the phase portrait. The history is a bounded
//! ring buffer. Each history is drawn as its envelope, the min and max of every two pixel
//! columns joined into a band of at least the line's width ([`Envelope`]): one quad per
//! bucket and no anti-aliasing fringe, because a software rasteriser pays for every triangle
//! (egui's own line, a band with an anti-aliased outline, costs three times as many).

use std::collections::VecDeque;

use eframe::egui;
use egui_plot::{
    HLine, Legend, Line, Plot, PlotBounds, PlotGeometry, PlotItem, PlotItemBase, PlotPoint,
    PlotTransform,
};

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

/// The min and max of `f` over each of `buckets` equal slices of `window`, at the slice's
/// middle tau: `[tau, min, max]`, in order.
pub fn envelope(
    window: &[&HistoryPoint],
    buckets: usize,
    f: &dyn Fn(&HistoryPoint) -> f64,
) -> Vec<[f64; 3]> {
    let per = window.len().div_ceil(buckets.max(1)).max(1);
    window
        .chunks(per)
        .filter_map(|chunk| {
            let (lo, hi) = chunk
                .iter()
                .map(|p| f(p))
                .filter(|v| v.is_finite())
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                    (lo.min(v), hi.max(v))
                });
            let (first, last) = (chunk.first()?, chunk.last()?);
            (lo <= hi).then_some([0.5 * (first.tau + last.tau), lo, hi])
        })
        .collect()
}

/// A time history drawn as the band between its bucket minima and maxima, at least `width`
/// points tall: a line where the history is slow, its envelope where it oscillates faster than
/// the buckets. A plain mesh, two triangles per bucket.
struct Envelope {
    base: PlotItemBase,
    /// `[tau, min, max]` per bucket, in order.
    buckets: Vec<[f64; 3]>,
    /// The bucket minima and maxima as points, for the bounds and the hover.
    points: Vec<PlotPoint>,
    colour: egui::Color32,
    width: f32,
}

impl Envelope {
    fn new(name: impl Into<String>, buckets: Vec<[f64; 3]>) -> Self {
        let points = buckets
            .iter()
            .flat_map(|&[t, lo, hi]| [PlotPoint::new(t, lo), PlotPoint::new(t, hi)])
            .collect();
        Envelope {
            base: PlotItemBase::new(name.into()),
            buckets,
            points,
            colour: egui::Color32::GRAY,
            width: 1.0,
        }
    }

    fn color(mut self, colour: egui::Color32) -> Self {
        self.colour = colour;
        self
    }

    fn width(mut self, width: f32) -> Self {
        self.width = width;
        self
    }
}

impl PlotItem for Envelope {
    fn shapes(&self, _ui: &egui::Ui, transform: &PlotTransform, shapes: &mut Vec<egui::Shape>) {
        let half = 0.5
            * if self.highlighted() {
                2.0 * self.width
            } else {
                self.width
            };
        let mut mesh = egui::Mesh::default();
        for (i, &[t, lo, hi]) in self.buckets.iter().enumerate() {
            let top = transform.position_from_point(&PlotPoint::new(t, hi));
            let bottom = transform.position_from_point(&PlotPoint::new(t, lo));
            // Screen y grows downwards: the maximum is the upper edge.
            mesh.colored_vertex(egui::pos2(top.x, top.y - half), self.colour);
            mesh.colored_vertex(egui::pos2(bottom.x, bottom.y + half), self.colour);
            if i > 0 {
                let k = 2 * i as u32;
                mesh.add_triangle(k - 2, k - 1, k);
                mesh.add_triangle(k - 1, k, k + 1);
            }
        }
        if !mesh.is_empty() {
            shapes.push(egui::Shape::mesh(mesh));
        }
    }

    fn initialize(&mut self, _x_range: std::ops::RangeInclusive<f64>) {}

    fn color(&self) -> egui::Color32 {
        self.colour
    }

    fn geometry(&self) -> PlotGeometry<'_> {
        PlotGeometry::Points(&self.points)
    }

    fn bounds(&self) -> PlotBounds {
        let mut bounds = PlotBounds::NOTHING;
        for p in &self.points {
            bounds.extend_with(p);
        }
        bounds
    }

    fn base(&self) -> &PlotItemBase {
        &self.base
    }

    fn base_mut(&mut self) -> &mut PlotItemBase {
        &mut self.base
    }
}

/// A curve drawn as one plain quad per segment, without egui's anti-aliasing fringe (which
/// triples the triangles of a line): the phase portrait, whose limit cycle retraces itself.
struct PlainCurve {
    base: PlotItemBase,
    points: Vec<PlotPoint>,
    colour: egui::Color32,
    width: f32,
}

impl PlainCurve {
    fn new(
        name: impl Into<String>,
        points: &[[f64; 2]],
        colour: egui::Color32,
        width: f32,
    ) -> Self {
        PlainCurve {
            base: PlotItemBase::new(name.into()),
            points: points.iter().map(|&[x, y]| PlotPoint::new(x, y)).collect(),
            colour,
            width,
        }
    }
}

impl PlotItem for PlainCurve {
    fn shapes(&self, _ui: &egui::Ui, transform: &PlotTransform, shapes: &mut Vec<egui::Shape>) {
        let half = 0.5
            * if self.highlighted() {
                2.0 * self.width
            } else {
                self.width
            };
        let mut mesh = egui::Mesh::default();
        let screen: Vec<egui::Pos2> = self
            .points
            .iter()
            .map(|p| transform.position_from_point(p))
            .collect();
        for pair in screen.windows(2) {
            let along = pair[1] - pair[0];
            let length = along.length();
            if length.is_nan() || length <= 1e-3 {
                continue;
            }
            let normal = egui::vec2(-along.y, along.x) * (half / length);
            let k = mesh.vertices.len() as u32;
            for corner in [
                pair[0] - normal,
                pair[0] + normal,
                pair[1] - normal,
                pair[1] + normal,
            ] {
                mesh.colored_vertex(corner, self.colour);
            }
            mesh.add_triangle(k, k + 1, k + 2);
            mesh.add_triangle(k + 1, k + 2, k + 3);
        }
        if !mesh.is_empty() {
            shapes.push(egui::Shape::mesh(mesh));
        }
    }

    fn initialize(&mut self, _x_range: std::ops::RangeInclusive<f64>) {}

    fn color(&self) -> egui::Color32 {
        self.colour
    }

    fn geometry(&self) -> PlotGeometry<'_> {
        PlotGeometry::Points(&self.points)
    }

    fn bounds(&self) -> PlotBounds {
        let mut bounds = PlotBounds::NOTHING;
        for p in &self.points {
            bounds.extend_with(p);
        }
        bounds
    }

    fn base(&self) -> &PlotItemBase {
        &self.base
    }

    fn base_mut(&mut self) -> &mut PlotItemBase {
        &mut self.base
    }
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
    let band = |f: &dyn Fn(&HistoryPoint) -> f64| envelope(window, buckets, f);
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
                    p.add(
                        Envelope::new("w/h", band(&|q| q.w_over_h))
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
                    p.add(
                        Envelope::new("V", band(&|q| q.voltage_v))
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
                        p.add(
                            Envelope::new(format!("eta_{}", i + 1), band(&|q| q.eta[i]))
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
                    p.add(PlainCurve::new(
                        "phase portrait",
                        &phase,
                        egui::Color32::from_rgb(148, 103, 189),
                        0.5 * line_width,
                    ));
                })
                .response
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{decimate, envelope};
    use crate::worker::HistoryPoint;

    fn point(tau: f64, w_over_h: f64) -> HistoryPoint {
        HistoryPoint {
            tau,
            w_over_h,
            w_dot_over_h: 0.0,
            voltage_v: 0.0,
            eta: [0.0; 8],
            estimate_w_over_h: f64::NAN,
        }
    }

    #[test]
    fn the_envelope_keeps_each_buckets_extremes_and_a_slow_history_whole() {
        // 125 cycles over 10 000 points into 100 buckets: every bucket spans the amplitude.
        let fast: Vec<HistoryPoint> = (0..10_000)
            .map(|i| point(i as f64 * 1e-3, (i as f64 * 0.0785).sin()))
            .collect();
        let refs: Vec<&HistoryPoint> = fast.iter().collect();
        let band = envelope(&refs, 100, &|p| p.w_over_h);
        assert_eq!(band.len(), 100);
        assert!(band.windows(2).all(|w| w[0][0] < w[1][0]), "in tau order");
        assert!(band.iter().all(|&[_, lo, hi]| lo < -0.99 && hi > 0.99));
        // Fewer points than buckets: each point is its own bucket, the history is a line.
        let slow: Vec<HistoryPoint> = (0..40).map(|i| point(i as f64, i as f64)).collect();
        let refs: Vec<&HistoryPoint> = slow.iter().collect();
        let line = envelope(&refs, 100, &|p| p.w_over_h);
        assert_eq!(line.len(), 40);
        assert!(line.iter().all(|&[t, lo, hi]| t == lo && lo == hi));
    }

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
