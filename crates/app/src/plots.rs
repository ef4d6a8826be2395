//! Live time histories (egui_plot): w/h at the observation point, the actuator voltage with
//! the +-V_max limits, the modal amplitudes and the phase portrait. The history is a bounded
//! ring buffer, decimated to a bucket every two points of the plot's width. With a graphics
//! card the histories are egui_plot's anti-aliased lines. On a software rasteriser, which pays
//! for every triangle and every pixel, each history is drawn as its envelope (the bucket
//! minima and maxima joined into a band at least the line's width tall) and the phase
//! portrait as a stroke, all of one plot into one image on the CPU ([`PlainItem`],
//! [`crate::plot_raster`]), shown as the image's tiles that have something in them.

use std::collections::VecDeque;

use eframe::egui;
use egui_plot::{
    HLine, Legend, Line, Plot, PlotBounds, PlotGeometry, PlotItem, PlotItemBase, PlotPoint,
    PlotTransform,
};

use super::plot_raster::Canvas;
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
/// middle tau: `[tau, min, max]`, in order. Each slice's range also takes in the previous
/// slice's last value, so that neighbouring bands overlap and a jump between two slices stays
/// drawn, as a polyline would draw it. Non-finite values are left out (a slice of them only is
/// dropped, and the band joins its neighbours across it).
pub fn envelope(
    window: &[&HistoryPoint],
    buckets: usize,
    f: &dyn Fn(&HistoryPoint) -> f64,
) -> Vec<[f64; 3]> {
    let per = window.len().div_ceil(buckets.max(1)).max(1);
    let mut previous: Option<f64> = None;
    window
        .chunks(per)
        .filter_map(|chunk| {
            let finite = chunk.iter().map(|p| f(p)).filter(|v| v.is_finite());
            let (lo, hi) = finite
                .clone()
                .chain(previous)
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                    (lo.min(v), hi.max(v))
                });
            previous = finite.last().or(previous);
            let (first, last) = (chunk.first()?, chunk.last()?);
            (lo <= hi).then_some([0.5 * (first.tau + last.tau), lo, hi])
        })
        .collect()
}

/// What one curve of a [`PlainItem`] is.
enum PlainShape {
    /// A time history as the band between its bucket minima and maxima, `[tau, min, max]` per
    /// bucket in order, at least the curve's width tall: a line where the history is slow, its
    /// envelope where it oscillates faster than the buckets.
    Envelope(Vec<[f64; 3]>),
    /// A curve through points: the phase portrait, whose limit cycle retraces itself.
    Curve(Vec<PlotPoint>),
}

/// One curve of a [`PlainItem`], in its colour and width (points).
struct PlainCurve {
    shape: PlainShape,
    colour: egui::Color32,
    width: f32,
}

/// The curves of one plot drawn into one image on the CPU ([`crate::plot_raster`]) and shown
/// as the image's tiles with something in them: for a software rasteriser, which pays for
/// each triangle of egui's lines several times over.
struct PlainItem {
    base: PlotItemBase,
    curves: Vec<PlainCurve>,
    /// Every curve's points (an envelope's bucket minima and maxima), for the bounds and the
    /// hover.
    points: Vec<PlotPoint>,
}

impl PlainItem {
    fn new(name: String, curves: Vec<PlainCurve>) -> Self {
        let points = curves
            .iter()
            .flat_map(|curve| match &curve.shape {
                PlainShape::Envelope(buckets) => buckets
                    .iter()
                    .flat_map(|&[t, lo, hi]| [PlotPoint::new(t, lo), PlotPoint::new(t, hi)])
                    .collect::<Vec<_>>(),
                PlainShape::Curve(points) => points.clone(),
            })
            .collect();
        PlainItem {
            base: PlotItemBase::new(name),
            curves,
            points,
        }
    }

    /// The curves drawn into `canvas`, reset to the physical pixels the plot area touches,
    /// whose top left corner is at `origin` (physical pixels).
    fn draw(
        &self,
        canvas: &mut Canvas,
        transform: &PlotTransform,
        pixels_per_point: f32,
        origin: egui::Pos2,
    ) {
        let frame = *transform.frame();
        let far = (frame.max.to_vec2() * pixels_per_point).ceil();
        let size = (far - origin.to_vec2()).max(egui::Vec2::ZERO);
        canvas.reset(size.x as usize, size.y as usize);
        let pixel = |p: &PlotPoint| {
            transform.position_from_point(p).to_vec2() * pixels_per_point - origin.to_vec2()
        };
        // Doubled where the legend highlights the item.
        let widen = if self.highlighted() { 2.0 } else { 1.0 };
        for curve in &self.curves {
            let half = 0.5 * curve.width * widen * pixels_per_point;
            match &curve.shape {
                PlainShape::Envelope(buckets) => {
                    let mut xs = Vec::with_capacity(buckets.len());
                    let mut tops = Vec::with_capacity(buckets.len());
                    let mut bottoms = Vec::with_capacity(buckets.len());
                    for &[t, lo, hi] in buckets {
                        // Screen y grows downwards: the maximum is the upper edge.
                        let top = pixel(&PlotPoint::new(t, hi));
                        xs.push(top.x);
                        tops.push(top.y - half);
                        bottoms.push(pixel(&PlotPoint::new(t, lo)).y + half);
                    }
                    canvas.band(&xs, &tops, &bottoms);
                }
                PlainShape::Curve(points) => {
                    let screen: Vec<egui::Vec2> = points.iter().map(pixel).collect();
                    for pair in screen.windows(2) {
                        canvas.segment(pair[0].to_pos2(), pair[1].to_pos2(), half);
                    }
                }
            }
            canvas.composite(curve.colour);
        }
    }
}

impl PlotItem for PlainItem {
    fn shapes(&self, ui: &egui::Ui, transform: &PlotTransform, shapes: &mut Vec<egui::Shape>) {
        // On the physical pixel grid, so that each of the image's pixels is one on the screen
        // (the plot area's corners fall between pixels: its axes are as wide as their text).
        let pixels_per_point = ui.ctx().pixels_per_point();
        let origin = (transform.frame().min.to_vec2() * pixels_per_point)
            .floor()
            .to_pos2();
        // One canvas and one texture per plot, kept in egui's memory from frame to frame.
        let key = ui.scope_id().with(self.id());
        let canvas_key = key.with("canvas");
        let mut canvas: Canvas = ui
            .ctx()
            .data_mut(|d| d.remove_temp(canvas_key))
            .unwrap_or_default();
        self.draw(&mut canvas, transform, pixels_per_point, origin);
        if canvas.size().contains(&0) {
            return;
        }
        let image = canvas.image();
        let kept: Option<egui::TextureHandle> = ui.ctx().data(|d| d.get_temp(key));
        let options = egui::TextureOptions::NEAREST;
        let texture = match kept {
            Some(mut texture) if texture.size() == image.size => {
                texture.set_partial([0, 0], image, options);
                texture
            }
            Some(mut texture) => {
                texture.set(image, options);
                texture
            }
            None => {
                let texture = ui.ctx().load_texture(self.name(), image, options);
                ui.ctx().data_mut(|d| d.insert_temp(key, texture.clone()));
                texture
            }
        };
        // Only the tiles with something drawn: a transparent pixel costs as much as another.
        let [width, height] = canvas.size().map(|v| v as f32);
        let point =
            |x: usize, y: usize| (origin + egui::vec2(x as f32, y as f32)) / pixels_per_point;
        let mut mesh = egui::Mesh::with_texture(texture.id());
        for [column, row, w, h] in canvas.drawn_tiles(RASTER_TILE) {
            // Each corner from whole pixels, so that neighbouring tiles share their edges.
            let rect = egui::Rect::from_min_max(point(column, row), point(column + w, row + h));
            let uv = egui::Rect::from_min_max(
                egui::pos2(column as f32 / width, row as f32 / height),
                egui::pos2((column + w) as f32 / width, (row + h) as f32 / height),
            );
            mesh.add_rect_with_uv(rect, uv, egui::Color32::WHITE);
        }
        if !mesh.indices.is_empty() {
            shapes.push(egui::Shape::mesh(mesh));
        }
        ui.ctx().data_mut(|d| d.insert_temp(canvas_key, canvas));
    }

    fn initialize(&mut self, _x_range: std::ops::RangeInclusive<f64>) {}

    fn color(&self) -> egui::Color32 {
        self.curves
            .first()
            .map_or(egui::Color32::GRAY, |curve| curve.colour)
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

/// The side of the squares of a plot's image drawn on their own (pixels): the transparent ones
/// are left out.
const RASTER_TILE: usize = 32;

/// About the height (points) a plot's x axis, its label and the margins take from its size.
const PLOT_AXES_HEIGHT: f32 = 40.0;

/// The modes plot's names, `eta_1` to `eta_shown` in their colours, in one row along the top
/// of the plot area `rect`.
fn paint_mode_labels(ui: &egui::Ui, rect: egui::Rect, shown: usize) {
    let painter = ui.painter_at(rect);
    let font = egui::TextStyle::Small.resolve(ui.style());
    let mut at = rect.left_top() + egui::vec2(4.0, 2.0);
    for (i, colour) in MODE_COLOURS.iter().enumerate().take(shown) {
        let drawn = painter.text(
            at,
            egui::Align2::LEFT_TOP,
            format!("eta_{}", i + 1),
            font.clone(),
            *colour,
        );
        at.x = drawn.right() + 6.0;
    }
}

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

/// The four live plots, two by two; `framed`: the one a lesson step points at; `software`:
/// drawn for a software rasteriser (on the CPU, see the module's doc).
pub fn plots_ui(
    ui: &mut egui::Ui,
    history: &VecDeque<HistoryPoint>,
    settings: &AppSettings,
    modes: usize,
    framed: Option<LivePlot>,
    software: bool,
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
                let look = PlotLook {
                    size,
                    line_width: 2.0,
                    software,
                };
                let response = plot_ui(ui, which, &window, settings, modes, look);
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

/// How a live plot is drawn: its size, its lines' width in points, and whether for a software
/// rasteriser.
#[derive(Debug, Clone, Copy)]
pub struct PlotLook {
    pub size: egui::Vec2,
    pub line_width: f32,
    pub software: bool,
}

/// One time history of a plot: its name, its value at a history point, its colour and its
/// width (points).
struct History<'f> {
    name: String,
    value: &'f dyn Fn(&HistoryPoint) -> f64,
    colour: egui::Color32,
    width: f32,
}

/// Adds the curves of one plot, each drawn as the look asks: the one place that picks the
/// CPU-drawn image or egui_plot's lines.
struct Histories<'w> {
    window: &'w [&'w HistoryPoint],
    buckets: usize,
    software: bool,
}

impl Histories<'_> {
    /// The histories of one plot: on a software rasteriser one [`PlainItem`] called `name`
    /// with every history's envelope, with a GPU an egui_plot line each.
    fn add(&self, plot: &mut egui_plot::PlotUi<'_>, name: &str, histories: &[History<'_>]) {
        if self.software {
            let curves = histories
                .iter()
                .map(|h| PlainCurve {
                    shape: PlainShape::Envelope(envelope(self.window, self.buckets, h.value)),
                    colour: h.colour,
                    width: h.width,
                })
                .collect();
            plot.add(PlainItem::new(name.to_owned(), curves));
        } else {
            for h in histories {
                plot.line(
                    Line::new(h.name.clone(), self.series(h.value))
                        .color(h.colour)
                        .width(h.width),
                );
            }
        }
    }

    /// A curve through `points` (not a time history: no envelope).
    fn add_curve(
        &self,
        plot: &mut egui_plot::PlotUi<'_>,
        name: String,
        points: &[[f64; 2]],
        colour: egui::Color32,
        width: f32,
    ) {
        if self.software {
            let shape =
                PlainShape::Curve(points.iter().map(|&[x, y]| PlotPoint::new(x, y)).collect());
            plot.add(PlainItem::new(
                name,
                vec![PlainCurve {
                    shape,
                    colour,
                    width,
                }],
            ));
        } else {
            plot.line(Line::new(name, points.to_vec()).color(colour).width(width));
        }
    }

    /// A min-max pair a bucket, in time order, for egui_plot's line.
    fn series(&self, f: &dyn Fn(&HistoryPoint) -> f64) -> Vec<[f64; 2]> {
        decimate(
            &self
                .window
                .iter()
                .map(|p| [p.tau, f(p)])
                .collect::<Vec<_>>(),
            self.buckets,
        )
    }
}

/// One live plot of `look.size`.
pub fn plot_ui(
    ui: &mut egui::Ui,
    which: LivePlot,
    window: &[&HistoryPoint],
    settings: &AppSettings,
    modes: usize,
    look: PlotLook,
) -> egui::Response {
    let PlotLook {
        size,
        line_width,
        software,
    } = look;
    // A bucket every two points of the width: the lines keep their look, and their triangles,
    // which a software rasteriser pays for one by one, are halved.
    let histories = Histories {
        window,
        buckets: ((0.5 * size.x) as usize).max(50),
        software,
    };
    let v_max = settings.controller.v_max;
    // egui_plot fades grid lines in from 8 points apart; on a software rasteriser each line
    // one pixel wide costs a row of 4 x 4 blocks, so the faintest (8 to 24 points apart) are
    // left out there.
    let grid_spacing = if software {
        egui::Rangef::new(24.0, 300.0)
    } else {
        egui::Rangef::new(8.0, 300.0)
    };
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
            .grid_spacing(grid_spacing)
    };
    match which {
        LivePlot::Deflection => {
            fixed("w_plot", "tau", "w/h (observed)")
                .include_y(-0.1)
                .include_y(0.1)
                .legend(Legend::default())
                .show(ui, |p| {
                    let w = History {
                        name: "w/h".into(),
                        value: &|q| q.w_over_h,
                        colour: egui::Color32::from_rgb(31, 119, 180),
                        width: line_width,
                    };
                    histories.add(p, "w/h", &[w]);
                    if window.iter().any(|q| q.estimate_w_over_h.is_finite()) {
                        p.line(
                            Line::new(
                                "observer estimate",
                                histories.series(&|q| q.estimate_w_over_h),
                            )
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
                    let v = History {
                        name: "V".into(),
                        value: &|q| q.voltage_v,
                        colour: egui::Color32::from_rgb(214, 120, 20),
                        width: line_width,
                    };
                    histories.add(p, "V", &[v]);
                })
                .response
        }
        LivePlot::Modes => {
            let shown = modes.min(MAX_PLOTTED_MODES);
            let (low, high) = window
                .iter()
                .flat_map(|q| q.eta[..shown].iter().copied())
                .filter(|v| v.is_finite())
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                    (lo.min(v), hi.max(v))
                });
            // Eight names in a column would cover most of a small plot (and egui_plot's
            // legend ran past its bottom): they are one row at the top, above the curves, in
            // room added to the y range for a row of small text.
            let mut plot = fixed("eta_plot", "tau", "modal eta_i");
            if high > low {
                let label = ui.text_style_height(&egui::TextStyle::Small) + 4.0;
                let area = (size.y - PLOT_AXES_HEIGHT).max(2.0 * label);
                plot = plot
                    .include_y(low)
                    .include_y(high + (high - low) * f64::from(label / (area - label)));
            }
            let response = plot
                .show(ui, |p| {
                    let values: Vec<_> = (0..shown)
                        .map(|i| move |q: &HistoryPoint| q.eta[i])
                        .collect();
                    let modes: Vec<History<'_>> = values
                        .iter()
                        .enumerate()
                        .map(|(i, value)| History {
                            name: format!("eta_{}", i + 1),
                            value,
                            colour: MODE_COLOURS[i],
                            width: 0.5 * line_width,
                        })
                        .collect();
                    histories.add(p, "modes", &modes);
                })
                .response;
            paint_mode_labels(ui, response.rect, shown);
            response
        }
        LivePlot::Phase => {
            let phase: Vec<[f64; 2]> = window
                .iter()
                .map(|p| [p.w_over_h, p.w_dot_over_h])
                .collect();
            // About eight points a pixel column: the limit cycle (about 40 points a cycle in
            // the history) keeps its shape instead of becoming a polygon of a few sides.
            let step = phase.len().div_ceil(16 * histories.buckets).max(1);
            let phase: Vec<[f64; 2]> = phase.into_iter().step_by(step).collect();
            fixed("phase_plot", "w/h", "d(w/h)/dtau")
                .show(ui, |p| {
                    histories.add_curve(
                        p,
                        "phase portrait".into(),
                        &phase,
                        egui::Color32::from_rgb(148, 103, 189),
                        0.5 * line_width,
                    );
                })
                .response
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{decimate, envelope};
    use crate::worker::{HistoryPoint, MAX_PLOTTED_MODES};

    fn point(tau: f64, w_over_h: f64) -> HistoryPoint {
        HistoryPoint {
            tau,
            w_over_h,
            w_dot_over_h: 0.0,
            voltage_v: 0.0,
            eta: [0.0; MAX_PLOTTED_MODES],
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
        assert_eq!(line[0], [0.0, 0.0, 0.0]);
        // Each bucket also spans the previous one's last value: the bands join.
        assert!(line[1..]
            .iter()
            .all(|&[t, lo, hi]| lo == t - 1.0 && hi == t));
    }

    #[test]
    fn a_jump_between_two_buckets_stays_drawn() {
        // 0 for the first 50 points, 1 after, in buckets of 10: the jump falls between two.
        let step: Vec<HistoryPoint> = (0..100)
            .map(|i| point(i as f64, if i < 50 { 0.0 } else { 1.0 }))
            .collect();
        let refs: Vec<&HistoryPoint> = step.iter().collect();
        let band = envelope(&refs, 10, &|p| p.w_over_h);
        assert_eq!(band.len(), 10);
        assert_eq!(
            band[5][1..],
            [0.0, 1.0],
            "the bucket after the jump spans it"
        );
        assert_eq!(band[4][1..], [0.0, 0.0]);
        assert_eq!(band[6][1..], [1.0, 1.0]);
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
