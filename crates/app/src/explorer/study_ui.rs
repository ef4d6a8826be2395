//! What the app shows of each study: the settings row above its view and its result drawn as
//! the view. One [`StudyUi`] impl per study of the core's list (`explorer::StudyKind`), on the
//! study's spec: the tab's settings row ([`settings_ui`]) and the drawing of every result
//! ([`super::views::result_view`], the app's tab and `render --view` alike) dispatch to it, so
//! a new study is one impl here beside its `ExplorerStudy` impl in the core.

use eframe::egui;

use panel_flutter_core::case::ControllerKind;
use panel_flutter_core::explorer::{
    BifurcationDiagram, BifurcationSpec, LambdaMaxMap, Loci, LociSpec, MapSpec, Placement,
    PlacementSpec, StudyKind, StudySpecs, VmaxCurves, VmaxSpec,
};

use super::views::{self, LociOptions, Pick};

/// What a study's settings row reads and changes besides the study's own spec.
pub struct SettingsContext<'a> {
    /// The case's aerodynamic damping coefficient c_a (the loci's unless they set their own).
    pub case_ca: f64,
    /// How the loci are drawn (not a setting of the study: changing it needs no new Run).
    pub loci_options: &'a mut LociOptions,
}

/// What a view is drawn with besides its result.
pub struct ViewContext<'a> {
    pub loci_options: &'a LociOptions,
    /// The live simulation's lambda, marked on the lambda axes.
    pub live_lambda: Option<f64>,
    /// The plot's height, in points.
    pub height: f32,
}

/// The app's side of one study.
pub trait StudyUi {
    /// What the study's run gives (its `StudyResult` variant).
    type Result;
    /// The settings row above the view: the study's grid, applied at the next Run.
    fn settings_ui(&mut self, ui: &mut egui::Ui, context: &mut SettingsContext);
    /// The result drawn as the view; a click on it comes back as a pick for the live run.
    fn view(ui: &mut egui::Ui, result: &Self::Result, context: &ViewContext) -> Option<Pick>;
}

/// The settings row of study `kind`, on its spec in `specs`.
pub fn settings_ui(
    ui: &mut egui::Ui,
    specs: &mut StudySpecs,
    kind: StudyKind,
    context: &mut SettingsContext,
) {
    ui.horizontal_wrapped(|ui| match kind {
        StudyKind::Bifurcation => specs.bifurcation.settings_ui(ui, context),
        StudyKind::Loci => specs.loci.settings_ui(ui, context),
        StudyKind::Vmax => specs.vmax.settings_ui(ui, context),
        StudyKind::Map => specs.map.settings_ui(ui, context),
        StudyKind::Placement => specs.placement.settings_ui(ui, context),
    });
}

impl StudyUi for BifurcationSpec {
    type Result = BifurcationDiagram;

    fn settings_ui(&mut self, ui: &mut egui::Ui, _context: &mut SettingsContext) {
        lambda_grid_ui(
            ui,
            [
                &mut self.lambda_from,
                &mut self.lambda_to,
                &mut self.lambda_step,
            ],
            1.0..=500.0,
        );
        ui.label("tau per lambda");
        ui.add(egui::DragValue::new(&mut self.duration_tau).range(20.0..=2000.0));
        ui.checkbox(&mut self.intervals, "suppressible intervals");
    }

    fn view(ui: &mut egui::Ui, result: &BifurcationDiagram, context: &ViewContext) -> Option<Pick> {
        views::bifurcation_plot(ui, result, context.live_lambda, context.height)
    }
}

impl StudyUi for LociSpec {
    type Result = Loci;

    fn settings_ui(&mut self, ui: &mut egui::Ui, context: &mut SettingsContext) {
        lambda_grid_ui(
            ui,
            [
                &mut self.lambda_from,
                &mut self.lambda_to,
                &mut self.lambda_step,
            ],
            0.5..=200.0,
        );
        // The damping's share of the boundary: with the patch's mass far from uniform even a
        // small c_a moves it (the guide's "Aerodynamic damping").
        let mut own_ca = self.ca.is_some();
        if ui
            .checkbox(&mut own_ca, "c_a")
            .on_hover_text(
                "the aerodynamic damping coefficient of the loci (off: the case's aero.ca)",
            )
            .changed()
        {
            self.ca = own_ca.then_some(context.case_ca);
        }
        match &mut self.ca {
            Some(ca) => {
                ui.add(egui::DragValue::new(ca).range(0.0..=1.0).speed(0.001));
            }
            None => {
                ui.weak(format!("{} (the case's)", context.case_ca));
            }
        }
        let o = &mut *context.loci_options;
        ui.separator();
        ui.checkbox(&mut o.loops[0], "open loop");
        ui.checkbox(&mut o.loops[1], "LQR");
        ui.checkbox(&mut o.loops[2], "FL (linearised)");
        ui.separator();
        ui.radio_value(&mut o.complex_plane, false, "V-g");
        ui.radio_value(&mut o.complex_plane, true, "complex plane");
    }

    fn view(ui: &mut egui::Ui, result: &Loci, context: &ViewContext) -> Option<Pick> {
        views::loci_plots(
            ui,
            result,
            context.loci_options,
            context.live_lambda,
            context.height,
        )
    }
}

impl StudyUi for VmaxSpec {
    type Result = VmaxCurves;

    fn settings_ui(&mut self, ui: &mut egui::Ui, _context: &mut SettingsContext) {
        ui.label("V_max (V):");
        ui.label(
            self.v_max
                .iter()
                .map(|v| format!("{v:.0}"))
                .collect::<Vec<_>>()
                .join(", "),
        );
    }

    fn view(ui: &mut egui::Ui, result: &VmaxCurves, context: &ViewContext) -> Option<Pick> {
        views::vmax_plot(ui, result, context.height)
    }
}

impl StudyUi for MapSpec {
    type Result = LambdaMaxMap;

    fn settings_ui(&mut self, ui: &mut egui::Ui, _context: &mut SettingsContext) {
        controller_choice_ui(ui, &mut self.controller);
        let mut n = self.v_max.len();
        ui.label("cells per side");
        if ui.add(egui::DragValue::new(&mut n).range(2..=9)).changed() {
            *self = MapSpec::with_cells_per_side(self.controller, n);
        }
        ui.label("(coarse cells first; a click on a cell sets the live V_max and T0)");
    }

    fn view(ui: &mut egui::Ui, result: &LambdaMaxMap, context: &ViewContext) -> Option<Pick> {
        views::map_plot(ui, result, context.height)
    }
}

impl StudyUi for PlacementSpec {
    type Result = Placement;

    fn settings_ui(&mut self, ui: &mut egui::Ui, _context: &mut SettingsContext) {
        controller_choice_ui(ui, &mut self.controller);
    }

    fn view(ui: &mut egui::Ui, result: &Placement, _context: &ViewContext) -> Option<Pick> {
        views::placement_table(ui, result);
        None
    }
}

/// A lambda grid's from, to and step (the step within `step_range`).
fn lambda_grid_ui(
    ui: &mut egui::Ui,
    [from, to, step]: [&mut f64; 3],
    step_range: std::ops::RangeInclusive<f64>,
) {
    ui.label("lambda");
    ui.add(egui::DragValue::new(from).range(0.0..=5000.0));
    ui.label("to");
    ui.add(egui::DragValue::new(to).range(0.0..=5000.0));
    ui.label("step");
    ui.add(egui::DragValue::new(step).range(step_range));
}

/// LQR or FL for a study that runs one controller.
fn controller_choice_ui(ui: &mut egui::Ui, controller: &mut ControllerKind) {
    ui.label("controller");
    ui.radio_value(controller, ControllerKind::Lqr, "LQR");
    ui.radio_value(controller, ControllerKind::Fl, "FL");
}
