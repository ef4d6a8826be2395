//! The explorer's plots, drawn from a study's result alone: the app shows them in its analysis
//! tabs and `panel-flutter render --view` draws the same functions offscreen.

use eframe::egui;
use egui_plot::{
    Legend, Line, LineStyle, MarkerShape, Plot, PlotPoints, Points, Polygon, Span, Text, VLine,
};

use panel_flutter_core::case::ControllerKind;
use panel_flutter_core::explorer::{
    damping_ratio, BifurcationDiagram, Direction, LambdaMaxMap, Loci, Placement, StudyResult,
    VmaxCurves,
};

/// A study's result drawn as its view, the same in the app's tab and offscreen (`render
/// --view`); a click on the plot comes back as a pick. `height` is the plot's, in points.
pub fn result_view(
    ui: &mut egui::Ui,
    result: &StudyResult,
    loci: &LociOptions,
    live_lambda: Option<f64>,
    height: f32,
) -> Option<Pick> {
    use super::study_ui::StudyUi;
    use panel_flutter_core::explorer::{
        BifurcationSpec, LociSpec, MapSpec, PlacementSpec, VmaxSpec,
    };
    let context = super::study_ui::ViewContext {
        loci_options: loci,
        live_lambda,
        height,
    };
    match result {
        StudyResult::Bifurcation(d) => BifurcationSpec::view(ui, d, &context),
        StudyResult::Loci(l) => LociSpec::view(ui, l, &context),
        StudyResult::Vmax(v) => VmaxSpec::view(ui, v, &context),
        StudyResult::Map(m) => MapSpec::view(ui, m, &context),
        StudyResult::Placement(p) => PlacementSpec::view(ui, p, &context),
        StudyResult::LambdaMax {
            controller,
            bracket,
        } => {
            ui.label(format!(
                "lambda_max of {}: {}",
                controller_label(*controller),
                match bracket {
                    Ok([lo, hi]) => format!("[{lo:.1}, {hi:.1}]"),
                    Err(e) => e.clone(),
                }
            ));
            None
        }
    }
}

/// What a click on a plot asks of the live simulation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pick {
    Lambda(f64),
    /// A voltage limit and a lambda (the V_max curves).
    VmaxLambda {
        v_max: f64,
        lambda: f64,
    },
    /// A map cell: a voltage limit and T0 / T0_cr.
    Cell {
        v_max: f64,
        t0_ratio: f64,
    },
}

pub fn controller_colour(kind: ControllerKind) -> egui::Color32 {
    match kind {
        ControllerKind::None => egui::Color32::from_rgb(70, 70, 70),
        ControllerKind::Lqr => egui::Color32::from_rgb(31, 119, 180),
        ControllerKind::Fl => egui::Color32::from_rgb(230, 120, 10),
    }
}

pub fn controller_label(kind: ControllerKind) -> &'static str {
    match kind {
        ControllerKind::None => "open loop",
        ControllerKind::Lqr => "LQR",
        ControllerKind::Fl => "FL",
    }
}

const LAMBDA_CR_COLOUR: egui::Color32 = egui::Color32::from_rgb(200, 30, 30);
const LIVE_COLOUR: egui::Color32 = egui::Color32::from_rgb(20, 140, 60);

fn title(ui: &mut egui::Ui, text: &str, subtitle: &str) {
    ui.label(egui::RichText::new(text).strong());
    ui.label(egui::RichText::new(subtitle).small());
}

/// The x of a click inside a plot, in plot coordinates.
fn clicked_at<R>(response: &egui_plot::PlotResponse<R>) -> Option<egui_plot::PlotPoint> {
    if !response.response.clicked() {
        return None;
    }
    let pos = response.response.interact_pointer_pos()?;
    Some(response.transform.value_from_position(pos))
}

/// W_max/h against lambda: up sweeps solid, down sweeps dashed, jumps as large diamonds,
/// lambda_cr and the live lambda as vertical lines, suppressible intervals shaded.
pub fn bifurcation_plot(
    ui: &mut egui::Ui,
    d: &BifurcationDiagram,
    live_lambda: Option<f64>,
    height: f32,
) -> Option<Pick> {
    title(
        ui,
        "Bifurcation diagram: limit-cycle amplitude against lambda",
        &format!(
            "{} - continuation, {:.0} tau per lambda: up from rest (solid), down from the open-loop limit cycle (dashed); shaded: suppressible intervals",
            d.title, d.duration_tau
        ),
    );
    let response = Plot::new("explorer_bifurcation")
        .height(height)
        .x_axis_label("lambda")
        .y_axis_label("W_max / h at x = 3a/4")
        .legend(Legend::default().position(egui_plot::Corner::LeftTop))
        .include_y(0.0)
        .show(ui, |p| {
            for i in &d.intervals {
                let colour = controller_colour(i.controller);
                for [lo, hi] in &i.intervals {
                    p.span(
                        Span::new(
                            format!("{} suppressible", controller_label(i.controller)),
                            *lo..=*hi,
                        )
                        .fill(egui::Color32::from_rgba_unmultiplied(
                            colour.r(),
                            colour.g(),
                            colour.b(),
                            36,
                        ))
                        .border_width(0.0),
                    );
                }
            }
            if let Some(l) = d.lambda_cr {
                p.vline(VLine::new(format!("lambda_cr {l:.1}"), l).color(LAMBDA_CR_COLOUR));
            }
            if let Some(l) = live_lambda {
                p.vline(
                    VLine::new("live lambda", l)
                        .color(LIVE_COLOUR)
                        .style(LineStyle::dotted_dense()),
                );
            }
            let top = 1.05
                * d.branches
                    .iter()
                    .flat_map(|b| &b.points)
                    .filter(|q| !q.diverged)
                    .fold(0.1f64, |m, q| m.max(q.amplitude_w_over_h));
            for b in &d.branches {
                let colour = controller_colour(b.controller);
                let up = b.direction == Direction::Up;
                let name = format!(
                    "{} {}",
                    controller_label(b.controller),
                    if up { "up" } else { "down" }
                );
                // A diverged run has no amplitude: a cross at the top of the settled ones.
                let pts: Vec<[f64; 2]> = b
                    .points
                    .iter()
                    .filter(|q| !q.diverged)
                    .map(|q| [q.lambda, q.amplitude_w_over_h])
                    .collect();
                let lost: Vec<[f64; 2]> = b
                    .points
                    .iter()
                    .filter(|q| q.diverged)
                    .map(|q| [q.lambda, top])
                    .collect();
                if !lost.is_empty() {
                    p.points(
                        Points::new("diverged", PlotPoints::from(lost))
                            .color(colour)
                            .radius(6.0)
                            .shape(MarkerShape::Cross),
                    );
                }
                let line = Line::new(name.clone(), PlotPoints::from(pts.clone()))
                    .color(colour)
                    .width(if up { 2.0 } else { 1.5 });
                p.line(if up {
                    line
                } else {
                    line.style(LineStyle::dashed_loose())
                });
                p.points(
                    Points::new(name.clone(), PlotPoints::from(pts))
                        .color(colour)
                        .radius(2.0)
                        .shape(if up {
                            MarkerShape::Circle
                        } else {
                            MarkerShape::Square
                        }),
                );
                let jumps: Vec<[f64; 2]> = b
                    .points
                    .iter()
                    .filter(|q| b.jumps.contains(&q.lambda))
                    .map(|q| [q.lambda, q.amplitude_w_over_h])
                    .collect();
                if !jumps.is_empty() {
                    p.points(
                        Points::new("branch jump", PlotPoints::from(jumps))
                            .color(colour)
                            .radius(6.0)
                            .filled(false)
                            .shape(MarkerShape::Diamond),
                    );
                }
            }
        });
    clicked_at(&response).map(|at| Pick::Lambda(at.x.max(0.0)))
}

/// Which loops and which picture the loci view shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct LociOptions {
    /// open loop, LQR, FL (linearised)
    pub loops: [bool; 3],
    /// The complex plane instead of damping and frequency against lambda (V-g).
    pub complex_plane: bool,
}

impl Default for LociOptions {
    fn default() -> Self {
        LociOptions {
            loops: [true, true, false],
            complex_plane: false,
        }
    }
}

const LOOP_STYLES: [LineStyle; 3] = [
    LineStyle::Solid,
    LineStyle::Dashed { length: 8.0 },
    LineStyle::Dotted { spacing: 6.0 },
];

/// V-g (damping ratio and frequency against lambda) or the complex plane; one colour per
/// branch (the mode it starts as), one line style per loop.
pub fn loci_plots(
    ui: &mut egui::Ui,
    l: &Loci,
    options: &LociOptions,
    live_lambda: Option<f64>,
    height: f32,
) -> Option<Pick> {
    let shown: Vec<&str> = l
        .loops
        .iter()
        .zip(options.loops)
        .filter(|(_, on)| *on)
        .map(|(s, _)| s.name.as_str())
        .collect();
    title(
        ui,
        "Root loci against lambda",
        &format!(
            "{} - {} - colour: the mode a branch starts as; solid open loop, dashed LQR, dotted FL (linearised)",
            l.title,
            shown.join(", ")
        ),
    );
    let branch_colour = |b: usize| super::super::plots::mode_colour(b);
    let branch_name = |set: &str, b: usize| {
        let (m, n) = l.mode_of(b).map_or((0, 0), |m| (m.m, m.n));
        format!("{set}: mode {} ({m},{n})", b + 1)
    };
    let live_index = live_lambda.and_then(|x| {
        l.lambdas
            .iter()
            .enumerate()
            .min_by(|a, b| (a.1 - x).abs().total_cmp(&(b.1 - x).abs()))
            .map(|(i, _)| i)
    });
    let draw_lines = |p: &mut egui_plot::PlotUi, value: &dyn Fn(f64, f64, f64) -> [f64; 2]| {
        for (k, set) in l.loops.iter().enumerate() {
            if !options.loops.get(k).copied().unwrap_or(false) {
                continue;
            }
            for (b, roots) in set.roots.iter().enumerate() {
                let pts: Vec<[f64; 2]> = roots
                    .iter()
                    .zip(&l.lambdas)
                    .map(|([re, im], lambda)| value(*lambda, *re, *im))
                    .collect();
                if let Some(i) = live_index {
                    p.points(
                        Points::new(branch_name(&set.name, b), PlotPoints::from(vec![pts[i]]))
                            .color(branch_colour(b))
                            .radius(4.0),
                    );
                }
                p.line(
                    Line::new(branch_name(&set.name, b), PlotPoints::from(pts))
                        .color(branch_colour(b))
                        .style(LOOP_STYLES[k.min(2)])
                        .width(1.5),
                );
            }
        }
    };
    let label = |what: &'static str| {
        move |hover: &egui_plot::HoverPosition<'_>| match hover {
            egui_plot::HoverPosition::NearDataPoint {
                plot_name,
                position,
                ..
            } => Some(format!(
                "{plot_name}\n{what} {:.4} at {:.1}",
                position.y, position.x
            )),
            egui_plot::HoverPosition::Elsewhere { position } => {
                Some(format!("{:.1}, {:.4}", position.x, position.y))
            }
        }
    };
    let mut pick = None;
    if options.complex_plane {
        Plot::new("explorer_loci_plane")
            .height(height)
            .x_axis_label("Re s / omega0")
            .y_axis_label("Im s / omega0")
            .label_formatter(label("Im"))
            .show(ui, |p| {
                p.vline(VLine::new("stability boundary", 0.0).color(LAMBDA_CR_COLOUR));
                draw_lines(p, &|_, re, im| [re, im]);
            });
    } else {
        let half = (height - 20.0).max(60.0) / 2.0;
        let lines = |p: &mut egui_plot::PlotUi| {
            if let Some(x) = l.lambda_cr {
                p.vline(VLine::new(format!("lambda_cr {x:.1}"), x).color(LAMBDA_CR_COLOUR));
            }
            if let Some(x) = live_lambda {
                p.vline(VLine::new("live lambda", x).color(LIVE_COLOUR));
            }
        };
        let r = Plot::new("explorer_loci_damping")
            .height(half)
            .y_axis_label("damping ratio")
            .label_formatter(label("damping"))
            .link_axis(egui::Id::unique("explorer_loci"), [true, false])
            .show(ui, |p| {
                lines(p);
                p.hline(egui_plot::HLine::new("zero damping", 0.0).color(egui::Color32::GRAY));
                draw_lines(p, &|lambda, re, im| [lambda, damping_ratio(re, im)]);
            });
        pick = clicked_at(&r).map(|at| Pick::Lambda(at.x.max(0.0)));
        let r = Plot::new("explorer_loci_frequency")
            .height(half)
            .x_axis_label("lambda")
            .y_axis_label("Im s / omega0")
            .label_formatter(label("frequency"))
            .link_axis(egui::Id::unique("explorer_loci"), [true, false])
            .show(ui, |p| {
                lines(p);
                draw_lines(p, &|lambda, _, im| [lambda, im]);
            });
        pick = pick.or(clicked_at(&r).map(|at| Pick::Lambda(at.x.max(0.0))));
    }
    pick
}

/// lambda_max against the voltage limit, one curve per controller, lambda_cr as a floor.
pub fn vmax_plot(ui: &mut egui::Ui, v: &VmaxCurves, height: f32) -> Option<Pick> {
    title(
        ui,
        "lambda_max against the voltage limit",
        &format!(
            "{} - the readout's search (5 % grid from lambda_cr, 1 % bisection, one switch-on phase)",
            v.title
        ),
    );
    let response = Plot::new("explorer_vmax")
        .height(height)
        .x_axis_label("V_max (V)")
        .y_axis_label("lambda_max")
        .legend(Legend::default())
        .include_x(0.0)
        .show(ui, |p| {
            if let Some(l) = v.lambda_cr {
                p.hline(
                    egui_plot::HLine::new(format!("lambda_cr {l:.1}"), l).color(LAMBDA_CR_COLOUR),
                );
            }
            for c in &v.curves {
                let pts: Vec<[f64; 2]> = c
                    .points
                    .iter()
                    .filter_map(|q| Some([q.v_max_v, q.lambda_max?]))
                    .collect();
                let name = controller_label(c.controller);
                p.line(
                    Line::new(name, PlotPoints::from(pts.clone()))
                        .color(controller_colour(c.controller))
                        .width(2.0),
                );
                p.points(
                    Points::new(name, PlotPoints::from(pts))
                        .color(controller_colour(c.controller))
                        .radius(3.0),
                );
            }
        });
    clicked_at(&response).map(|at| Pick::VmaxLambda {
        v_max: at.x.max(1.0),
        lambda: at.y.max(0.0),
    })
}

/// The edges of cells centred on `values` (half-way to each neighbour).
fn cell_edges(values: &[f64]) -> Vec<f64> {
    let n = values.len();
    if n == 1 {
        let w = values[0].abs().max(1.0) * 0.1;
        return vec![values[0] - w, values[0] + w];
    }
    let mut edges = Vec::with_capacity(n + 1);
    edges.push(values[0] - 0.5 * (values[1] - values[0]));
    for w in values.windows(2) {
        edges.push(0.5 * (w[0] + w[1]));
    }
    edges.push(values[n - 1] + 0.5 * (values[n - 1] - values[n - 2]));
    edges
}

/// lambda_max over (V_max, T0/T0_cr): cells not computed yet take the nearest computed cell's
/// colour, faded, so the coarse pass fills the picture; numbers only on computed cells.
pub fn map_plot(ui: &mut egui::Ui, m: &LambdaMaxMap, height: f32) -> Option<Pick> {
    let computed = m.cells.iter().filter(|c| c.is_some()).count();
    title(
        ui,
        &format!(
            "lambda_max of {} over (V_max, T0/T0_cr)",
            controller_label(m.controller)
        ),
        &format!(
            "{} - T0_cr {} C - {computed} of {} cells computed (faded: nearest computed cell)",
            m.title,
            m.t0_cr.map_or("-".into(), |t| format!("{t:.2}")),
            m.cells.len()
        ),
    );
    let values: Vec<f64> = m
        .cells
        .iter()
        .flatten()
        .filter_map(|c| c.lambda_max)
        .collect();
    let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let colour_of = |v: Option<f64>| match v {
        Some(v) if hi > lo => {
            let t = ((v - lo) / (hi - lo)) as f32;
            let [r, g, b] = panel_flutter_scene::colormap::cool_warm(2.0 * t as f64 - 1.0);
            let byte = |v: f64| (v * 255.0).round().clamp(0.0, 255.0) as u8;
            egui::Color32::from_rgb(byte(r), byte(g), byte(b))
        }
        Some(_) => egui::Color32::from_rgb(180, 180, 200),
        None => egui::Color32::from_gray(90),
    };
    let xe = cell_edges(&m.v_max);
    let ye = cell_edges(&m.t0_ratio);
    let response = Plot::new("explorer_map")
        .height(height)
        .x_axis_label("V_max (V)")
        .y_axis_label("T0 / T0_cr")
        .show_grid(false)
        .show(ui, |p| {
            for (r, ratio) in m.t0_ratio.iter().enumerate() {
                for (c, v) in m.v_max.iter().enumerate() {
                    let own = m.cell(r, c);
                    let Some(cell) = own.or_else(|| m.nearest_computed(r, c)) else {
                        continue;
                    };
                    let mut fill = colour_of(cell.lambda_max);
                    if own.is_none() {
                        fill = fill.gamma_multiply(0.45);
                    }
                    let (x0, x1, y0, y1) = (xe[c], xe[c + 1], ye[r], ye[r + 1]);
                    p.polygon(
                        Polygon::new(
                            format!("{v:.0} V, {ratio:.2}"),
                            PlotPoints::from(vec![[x0, y0], [x1, y0], [x1, y1], [x0, y1]]),
                        )
                        .fill_color(fill)
                        .stroke(egui::Stroke::new(0.5, egui::Color32::WHITE)),
                    );
                    if own.is_some() {
                        let text = panel_flutter_core::explorer::lambda_max_text(
                            cell.lambda_max,
                            cell.note.as_deref(),
                        );
                        let luma = 0.299 * fill.r() as f32
                            + 0.587 * fill.g() as f32
                            + 0.114 * fill.b() as f32;
                        let ink = if luma > 150.0 {
                            egui::Color32::BLACK
                        } else {
                            egui::Color32::WHITE
                        };
                        p.text(Text::new(
                            "lambda_max",
                            egui_plot::PlotPoint::new(*v, *ratio),
                            egui::RichText::new(text).color(ink).size(16.0).strong(),
                        ));
                    }
                }
            }
        });
    clicked_at(&response).and_then(|at| {
        let c = xe.windows(2).position(|w| at.x >= w[0] && at.x < w[1])?;
        let r = ye.windows(2).position(|w| at.y >= w[0] && at.y < w[1])?;
        Some(Pick::Cell {
            v_max: m.v_max[c],
            t0_ratio: m.t0_ratio[r],
        })
    })
}

/// The placement study as a table with the hint.
pub fn placement_table(ui: &mut egui::Ui, p: &Placement) {
    ui.label(
        egui::RichText::new(format!(
            "Patch {} with {}: one-element moves",
            p.patch + 1,
            controller_label(p.controller)
        ))
        .strong(),
    );
    egui::Grid::new("placement_table")
        .striped(true)
        .show(ui, |ui| {
            for h in [
                "move",
                "x (mm)",
                "y (mm)",
                "T0_cr (C)",
                "lambda_cr",
                "lambda_max",
            ] {
                ui.label(egui::RichText::new(h).strong());
            }
            ui.end_row();
            let f = |v: Option<f64>, d: usize| v.map_or("-".into(), |v| format!("{v:.d$}"));
            for c in &p.candidates {
                ui.label(&c.label);
                ui.label(format!("{:.0}-{:.0}", c.patch.x0 * 1e3, c.patch.x1 * 1e3));
                ui.label(format!("{:.0}-{:.0}", c.patch.y0 * 1e3, c.patch.y1 * 1e3));
                ui.label(f(c.t0_cr, 2));
                ui.label(f(c.lambda_cr, 1));
                ui.label(panel_flutter_core::explorer::lambda_max_text(
                    c.lambda_max,
                    c.note.as_deref(),
                ))
                .on_hover_text(c.note.clone().unwrap_or_default());
                ui.end_row();
            }
        });
    if let Some(h) = p.hint() {
        ui.label(egui::RichText::new(format!("Hint: {h}")).color(LIVE_COLOUR));
    }
}
