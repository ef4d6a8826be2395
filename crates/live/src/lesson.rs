//! Lessons: a sequence of states, each a share link (`share`) with two or three sentences on
//! what to look at and why, stepped through in front of a class (the arrow keys, Page Up/Down:
//! what a presenter's clicker sends). [`Lesson::builtin`] walks from the panel at rest to
//! flutter, the limit cycle, heating, LQR, saturation, FL and the basis; a teacher's own
//! sequence is a `lessons.toml` of links and texts ([`Lesson::from_toml`]).
//!
//! Where a step states a number, its [`Claim`] names the quantity, and the tests check it
//! against the program's own analysis, so a lesson cannot drift from the physics.

use serde::{Deserialize, Serialize};

use panel_flutter_core::case::ControllerKind;

use crate::{AppSettings, LivePlot};

/// A sequence of steps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Lesson {
    pub title: String,
    #[serde(rename = "step")]
    pub steps: Vec<LessonStep>,
}

/// One state of a lesson and what to say about it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LessonStep {
    pub title: String,
    /// The state as a share link's query, e.g. `lambda=900&controller=lqr&view=vmax` (a whole
    /// link, `https://host/panel-flutter/?lambda=900`, works too: its query is used).
    pub link: String,
    /// What to look at and why: two or three sentences, shown on the screen.
    pub text: String,
    /// The plot to look at: framed in the live view, the one under the view in presentation
    /// mode (`plot = "deflection" | "voltage" | "modes" | "phase"`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plot: Option<LivePlot>,
    /// The numbers the text states, each checked by the tests against the analysis.
    #[serde(default)]
    pub claims: Vec<Claim>,
}

/// A number a step states about its own state (the case its link opens).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "quantity", rename_all = "snake_case", deny_unknown_fields)]
pub enum Claim {
    /// The flutter boundary of the step's case at its T0.
    LambdaCr { value: f64 },
    /// The flutter boundary of the lowest 32 modes (`analyze`'s converged lambda_cr).
    ConvergedLambdaCr { value: f64 },
    /// The app's lambda_max readout of a controller at the step's V_max and T0.
    LambdaMax {
        controller: ControllerKind,
        value: f64,
    },
}

impl Claim {
    pub fn value(&self) -> f64 {
        match self {
            Claim::LambdaCr { value }
            | Claim::ConvergedLambdaCr { value }
            | Claim::LambdaMax { value, .. } => *value,
        }
    }
}

/// Why a lessons file did not load.
#[derive(Debug, thiserror::Error)]
pub enum LessonError {
    #[error("lessons file: {0}")]
    Syntax(String),
    #[error("lessons file: {0}")]
    Invalid(String),
}

impl Lesson {
    /// A lessons file (TOML): `title = "..."` and `[[step]]` tables with `title`, `link` and
    /// `text` (and optionally `claims`).
    pub fn from_toml(text: &str) -> Result<Lesson, LessonError> {
        let lesson: Lesson =
            toml::from_str(text).map_err(|e| LessonError::Syntax(e.to_string()))?;
        if lesson.steps.is_empty() {
            return Err(LessonError::Invalid(
                "`step` is empty: a lesson needs at least one [[step]] with title, link and text"
                    .into(),
            ));
        }
        Ok(lesson)
    }

    /// Step `number` (1-based, as `?lesson=K` and `app --lesson K` count), or why not.
    pub fn step(&self, number: usize) -> Result<&LessonStep, String> {
        number
            .checked_sub(1)
            .and_then(|i| self.steps.get(i))
            .ok_or_else(|| {
                format!(
                    "lesson step {number}: expected 1 to {} ({})",
                    self.steps.len(),
                    self.title
                )
            })
    }

    /// The built-in lesson on the note's plate in the note's basis (its 6 lowest streamwise
    /// modes, the preset `paper-note-basis`), so that the note's numbers can be shown; its last
    /// step contrasts the converged basis and the app's default.
    pub fn builtin() -> Lesson {
        let step = |title: &str, link: &str, text: &str, claims: Vec<Claim>| LessonStep {
            title: title.into(),
            link: link.into(),
            text: text.into(),
            plot: None,
            claims,
        };
        let mut lesson = Lesson {
            title: "Panel flutter and its suppression".into(),
            steps: vec![
                step(
                    "The panel at rest",
                    "preset=paper-note-basis&lambda=150&t0=0&controller=none&view=live",
                    "A composite plate in supersonic flow, at a dynamic pressure lambda = 150 below \
                     its flutter boundary. Kick it (K): the air damps every disturbance, and the \
                     deflection trace dies out.",
                    vec![],
                ),
                step(
                    "Flutter onset",
                    "preset=paper-note-basis&lambda=300&t0=0&controller=none&view=live",
                    "Above lambda_cr = LAMBDA_CR_COLD two modes coalesce and the flow feeds energy into the \
                     plate: a small disturbance grows by itself. Watch the trace grow, then level \
                     off.",
                    vec![Claim::LambdaCr {
                        value: LAMBDA_CR_COLD,
                    }],
                ),
                step(
                    "The limit cycle",
                    "preset=paper-note-basis&lambda=900&t0=0&controller=none&view=live",
                    "At lambda = 900 the panel settles on a limit cycle: stretching of the \
                     mid-plane (von Karman) stiffens it as it bends, so the amplitude stays \
                     finite. Such a panel does not break at once; it fails by fatigue.",
                    vec![],
                ),
                step(
                    "Heating",
                    "preset=paper-note-basis&lambda=150&t0=0.8&controller=none&view=live",
                    "Heat the plate to 0.8 of its buckling temperature: the thermal stress \
                     softens it, and lambda_cr falls from LAMBDA_CR_COLD to LAMBDA_CR_HOT, so lambda = 150, \
                     stable when cold, now flutters.",
                    vec![Claim::LambdaCr {
                        value: LAMBDA_CR_HOT,
                    }],
                ),
                step(
                    "LQR switched on",
                    "preset=paper-note-basis&lambda=900&t0=0&controller=lqr&view=live",
                    "The PZT patches near the leading edge now bend the plate against its motion, \
                     with gains from an LQR designed on the linear modal model. The limit cycle \
                     dies out within a few periods; the voltage trace shows the effort.",
                    vec![],
                ),
                step(
                    "Saturation",
                    "preset=paper-note-basis&lambda=900&t0=0&controller=lqr&vmax=50&view=live",
                    "The actuator's voltage is limited. At V_max = 50 V the LQR saturates and \
                     lambda_max, the highest lambda it suppresses, falls to about \
                     LAMBDA_MAX_50 (the readout at the top): at lambda = 900 the panel flutters \
                     again.",
                    vec![Claim::LambdaMax {
                        controller: ControllerKind::Lqr,
                        value: LAMBDA_MAX_50,
                    }],
                ),
                step(
                    "Feedback linearisation",
                    "preset=paper-note-basis&lambda=900&t0=0&controller=fl&view=live",
                    "Feedback linearisation is designed on the nonlinear model: it cancels the \
                     cubic stiffness and places the poles. Saturated at V_max it does not \
                     suppress the limit cycle at lambda = 900, although the source note says it \
                     does; the model disagrees with the note here.",
                    vec![],
                ),
                step(
                    "Where feedback linearisation works",
                    "preset=paper-note-basis&lambda=480&t0=0&controller=fl&view=live",
                    "FL does suppress flutter, but only just above lambda_cr (its lambda_max is \
                     LAMBDA_MAX_FL) and in a narrow window around lambda = 480, where the limit \
                     cycle dies out with little voltage. Its cancellation of the nonlinear terms \
                     needs more voltage than the actuator has almost everywhere else.",
                    vec![Claim::LambdaMax {
                        controller: ControllerKind::Fl,
                        value: LAMBDA_MAX_FL,
                    }],
                ),
                step(
                    "lambda_max against the voltage",
                    "preset=paper-note-basis&lambda=900&t0=0&controller=none&view=vmax",
                    "How far each controller pushes lambda_max as the voltage limit grows, \
                     computed in the background. LQR gains steadily with V_max; FL hardly moves \
                     past lambda_cr. At the default V_max = 250 V the LQR readout gives about LAMBDA_MAX_250.",
                    vec![Claim::LambdaMax {
                        controller: ControllerKind::Lqr,
                        value: LAMBDA_MAX_250,
                    }],
                ),
                step(
                    "Why the basis matters",
                    "preset=paper-note-basis&lambda=300&t0=0&controller=none&view=loci",
                    "Everything so far used the note's 6 streamwise modes. The root loci show the \
                     coalescence that sets lambda_cr = LAMBDA_CR_COLD; with the 32 lowest modes the boundary \
                     moves to LAMBDA_CR_32, and the closed-loop answers change with it (see the \
                     guide's converged-basis chapter). The app's default panel keeps the 12 modes \
                     that take most part in the coalescence, within 2 % of that boundary.",
                    vec![
                        Claim::LambdaCr {
                            value: LAMBDA_CR_COLD,
                        },
                        Claim::ConvergedLambdaCr {
                            value: LAMBDA_CR_32,
                        },
                    ],
                ),
            ],
        };
        // Where each live step's text points: the trace, the orbit, the actuator's effort (the
        // last two steps are explorer views).
        use LivePlot::{Deflection, Phase, Voltage};
        let plots = [
            Deflection, Deflection, Phase, Deflection, Voltage, Voltage, Voltage, Deflection,
        ];
        for (step, plot) in lesson.steps.iter_mut().zip(plots) {
            step.plot = Some(plot);
        }
        lesson.with_numbers()
    }

    /// The built-in texts name their numbers by placeholder; the claims hold them once.
    fn with_numbers(mut self) -> Lesson {
        for step in &mut self.steps {
            for (name, value) in [
                ("LAMBDA_CR_COLD", LAMBDA_CR_COLD),
                ("LAMBDA_CR_HOT", LAMBDA_CR_HOT),
                ("LAMBDA_MAX_50", LAMBDA_MAX_50),
                ("LAMBDA_MAX_250", LAMBDA_MAX_250),
                ("LAMBDA_MAX_FL", LAMBDA_MAX_FL),
                ("LAMBDA_CR_32", LAMBDA_CR_32),
            ] {
                step.text = step.text.replace(name, &format!("{value:.0}"));
            }
        }
        self
    }
}

// The built-in lesson's numbers, measured with `panel-flutter analyze` and `lambda-max` on the
// note's basis, preset paper-note-basis (the app's readout: 5 % grid, bisected to 1 %) and checked by the tests
// against the analysis within `CLAIM_TOLERANCE`.
const LAMBDA_CR_COLD: f64 = 233.9;
/// At T0 = 0.8 T0_cr.
const LAMBDA_CR_HOT: f64 = 136.1;
/// LQR at V_max = 50 V.
const LAMBDA_MAX_50: f64 = 590.7;
/// LQR at the default V_max, 250 V.
const LAMBDA_MAX_250: f64 = 1239.9;
/// FL at the default V_max (its suppressible window near 480, 468-494, is not its lambda_max).
const LAMBDA_MAX_FL: f64 = 245.6;
/// The lowest 32 modes.
const LAMBDA_CR_32: f64 = 303.5;
/// How far a claim may be from the program's number: the readout's bisection tolerance (1 %)
/// and a margin for the basis and integrator settings of the day.
pub const CLAIM_TOLERANCE: f64 = 0.02;

/// A lesson running in the app: the lesson and the step shown (0-based).
#[derive(Debug, Clone, PartialEq)]
pub struct LessonRun {
    pub lesson: Lesson,
    pub index: usize,
}

impl LessonRun {
    pub fn step(&self) -> &LessonStep {
        &self.lesson.steps[self.index.min(self.lesson.steps.len().saturating_sub(1))]
    }

    /// The page title: `panel-flutter - lesson K - <step title>`.
    pub fn title(&self) -> String {
        format!(
            "panel-flutter - lesson {} - {}",
            self.index + 1,
            self.step().title
        )
    }

    /// The settings of the current step, from `base`, and the link's notices.
    pub fn settings(&self, base: &AppSettings) -> (AppSettings, Vec<String>) {
        let link = self.step().link.as_str();
        let query = link.split_once('?').map_or(link, |(_, q)| q);
        crate::share::decode(query, base)
    }

    /// Moves by `delta` steps, staying within the lesson; true when it moved.
    pub fn advance(&mut self, delta: isize) -> bool {
        let last = self.lesson.steps.len().saturating_sub(1) as isize;
        let next = (self.index as isize + delta).clamp(0, last) as usize;
        let moved = next != self.index;
        self.index = next;
        moved
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_builtin_lesson_is_whole_and_its_links_are_clean() {
        let lesson = Lesson::builtin();
        assert!((8..=10).contains(&lesson.steps.len()));
        for (k, step) in lesson.steps.iter().enumerate() {
            let run = LessonRun {
                lesson: lesson.clone(),
                index: k,
            };
            let (settings, notices) = run.settings(&AppSettings::default());
            assert!(notices.is_empty(), "step {}: {notices:?}", k + 1);
            // A step in the live view points at one of its plots; an explorer view has none.
            assert_eq!(
                step.plot.is_some(),
                settings.tab == "live",
                "step {}: plot {:?} in view {}",
                k + 1,
                step.plot,
                settings.tab
            );
            assert!(
                !step.text.contains("LAMBDA_"),
                "step {}: {}",
                k + 1,
                step.text
            );
            // The text states every number its claims check.
            for claim in &step.claims {
                let shown = format!("{:.0}", claim.value());
                assert!(
                    step.text.contains(&shown),
                    "step {}: {shown} not in {}",
                    k + 1,
                    step.text
                );
            }
        }
    }

    /// Every number the built-in lesson states, against the program's own analysis of the
    /// step's state: lambda_cr at its T0, the lowest 32 modes' lambda_cr, and the app's
    /// lambda_max readout (the worker's design case, `explorer::quick_lambda_max`).
    #[test]
    fn the_builtin_lessons_numbers_are_the_programs() {
        use panel_flutter_core::analysis::{analyze, BuiltCase};
        use panel_flutter_core::explorer::quick_lambda_max;
        use panel_flutter_core::flutter::flutter_boundary;
        use panel_flutter_core::run_control::RunControl;
        let lesson = Lesson::builtin();
        let mut checked = 0;
        for (k, step) in lesson.steps.iter().enumerate() {
            if step.claims.is_empty() {
                continue;
            }
            let run = LessonRun {
                lesson: lesson.clone(),
                index: k,
            };
            let (settings, _) = run.settings(&AppSettings::default());
            let mut case = settings.case.clone();
            let built = BuiltCase::build(&case).unwrap();
            let t0_cr = built.model.critical_temperature().unwrap().unwrap();
            // As the app does: T0 from the slider's ratio, on the model already built.
            case.thermal.t0 = settings.t0_ratio * t0_cr;
            for claim in &step.claims {
                let found = match claim {
                    Claim::LambdaCr { .. } => {
                        flutter_boundary(&built.modal, case.thermal.t0)
                            .unwrap()
                            .unwrap()
                            .lambda_cr
                    }
                    Claim::ConvergedLambdaCr { .. } => {
                        analyze(&built).unwrap().lambda_cr_converged.unwrap()
                    }
                    Claim::LambdaMax { controller, .. } => {
                        let mut controls = settings.controller.clone();
                        controls.kind = *controller;
                        let c = crate::worker::design_case(
                            &case,
                            &controls,
                            Some(built.design_modal()),
                        );
                        quick_lambda_max(&built, &c.run_spec(), &RunControl::silent())
                            .unwrap()
                            .lambda_max
                            .unwrap()
                    }
                };
                let stated = claim.value();
                assert!(
                    (stated - found).abs() <= CLAIM_TOLERANCE * found,
                    "step {} ({}): the text states {stated}, the program finds {found}",
                    k + 1,
                    step.title
                );
                checked += 1;
            }
        }
        assert_eq!(checked, 7);
    }

    #[test]
    fn a_lessons_file_loads_and_steps_stay_in_range() {
        let text = r#"
title = "Two steps"
[[step]]
title = "Rest"
link = "https://example.org/panel-flutter/?lambda=100"
text = "Nothing happens."
[[step]]
title = "Flutter"
link = "lambda=600&controller=none"
text = "It flutters."
plot = "phase"
"#;
        let lesson = Lesson::from_toml(text).unwrap();
        let mut run = LessonRun { lesson, index: 0 };
        let (s, notices) = run.settings(&AppSettings::default());
        assert!(notices.is_empty(), "{notices:?}");
        assert_eq!(s.case.aero.lambda, 100.0);
        assert!(!run.advance(-1));
        assert!(run.advance(1));
        assert!(!run.advance(5));
        assert_eq!(run.index, 1);
        assert_eq!(run.title(), "panel-flutter - lesson 2 - Flutter");
        assert_eq!(run.step().plot, Some(LivePlot::Phase));
        assert_eq!(run.lesson.steps[0].plot, None);
        let e = Lesson::from_toml(&text.replace("\"phase\"", "\"pressure\"")).unwrap_err();
        assert!(e.to_string().contains("pressure"), "{e}");
        assert!(run.lesson.step(3).unwrap_err().contains("expected 1 to 2"));
        let example = Lesson::from_toml(include_str!("../../../assets/lessons-example.toml"))
            .expect("the example lessons file loads");
        for (k, step) in example.steps.iter().enumerate() {
            let run = LessonRun {
                lesson: example.clone(),
                index: k,
            };
            assert!(
                run.settings(&AppSettings::default()).1.is_empty(),
                "{}",
                step.link
            );
        }
        let e = Lesson::from_toml("title = \"x\"\nstep = []").unwrap_err();
        assert!(e.to_string().contains("at least one [[step]]"), "{e}");
        let e = Lesson::from_toml(
            "title = \"x\"\n[[step]]\ntitle = \"a\"\nlink = \"\"\ntext = \"\"\ncolour = 1",
        )
        .unwrap_err();
        assert!(e.to_string().contains("colour"), "{e}");
    }
}
