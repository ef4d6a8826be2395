//! Share links: the app's state as a URL query (`?lambda=500&controller=lqr&...`), and back.
//! A teacher sends the link; opening it restores lambda, T0/T0_cr, the controller and its
//! settings, V_max, the preset, the channel layout (when the case has several channels) and
//! the camera. An unknown parameter or a value out of range is ignored with a notice that
//! names it, and the rest of the link still applies.

use crate::AppSettings;
use panel_flutter_core::case::{Case, ControllerKind, MAX_CHANNELS, PRESET_NAMES};

/// Ranges a link may set (the app's own slider ranges).
const LAMBDA: (f64, f64) = (*crate::LAMBDA_RANGE.start(), *crate::LAMBDA_RANGE.end());
const T0_RATIO: (f64, f64) = (-2.0, 2.0);
const R: (f64, f64) = (1e-6, 1e3);
const ZETA: (f64, f64) = (0.01, 5.0);
const OMEGA_N_SCALE: (f64, f64) = (0.1, 10.0);
const V_MAX: (f64, f64) = (1.0, 10_000.0);
const YAW: (f64, f64) = (-100.0, 100.0);
const PITCH: (f64, f64) = (-1.5, 1.5);
const DISTANCE: (f64, f64) = (0.3, 10.0);

/// The query string (without `?`) of the current state.
pub fn encode(settings: &AppSettings) -> String {
    let c = &settings.controller;
    let cam = &settings.camera;
    let mut parts = Vec::new();
    // A case that is not a preset (opened from a file) cannot travel in a link: its lambda,
    // controller and camera still do, on the receiver's panel.
    if PRESET_NAMES.contains(&settings.case.name.as_str()) {
        parts.push(format!("preset={}", settings.case.name));
    }
    parts.extend([
        format!("lambda={}", round(settings.case.aero.lambda, 2)),
        format!("t0={}", round(settings.t0_ratio, 4)),
        format!("controller={}", c.kind.name()),
        format!("r={}", c.r),
        format!("zeta={}", round(c.zeta, 4)),
        format!("wn={}", round(c.omega_n_scale, 4)),
        format!("vmax={}", round(c.v_max, 2)),
        format!("yaw={}", round(f64::from(cam.yaw), 3)),
        format!("pitch={}", round(f64::from(cam.pitch), 3)),
        format!("distance={}", round(f64::from(cam.distance), 3)),
    ]);
    if settings.tab != "live" {
        parts.push(format!("view={}", settings.tab));
    }
    if settings.case.channel_count() > 1 {
        let channels: Vec<String> = settings
            .case
            .pzt
            .patches
            .iter()
            .map(|p| p.channel.to_string())
            .collect();
        parts.push(format!("channels={}", channels.join(",")));
    }
    parts.join("&")
}

fn round(v: f64, digits: i32) -> f64 {
    let k = 10f64.powi(digits);
    (v * k).round() / k
}

/// The state a query asks for, starting from `base`, and a notice for every parameter that
/// was ignored. Never fails: a bad link falls back to `base` parameter by parameter.
pub fn decode(query: &str, base: &AppSettings) -> (AppSettings, Vec<String>) {
    let mut s = base.clone();
    let mut notices = Vec::new();
    let query = query.strip_prefix('?').unwrap_or(query);
    let pairs: Vec<(String, String)> = query
        .split('&')
        .filter(|p| !p.is_empty())
        .map(|p| match p.split_once('=') {
            Some((k, v)) => (percent_decode(k), percent_decode(v)),
            None => (percent_decode(p), String::new()),
        })
        .collect();
    // The preset first: the other parameters apply to it.
    if let Some((_, name)) = pairs.iter().find(|(k, _)| k == "preset") {
        match Case::preset(name) {
            Ok(case) => {
                s.controller.v_max = case.v_max();
                s.case = case;
            }
            Err(_) => notices.push(format!(
                "link parameter `preset={name}` ignored: expected one of {}",
                PRESET_NAMES.join(", ")
            )),
        }
    }
    let number = |key: &str, value: &str, range: (f64, f64), notices: &mut Vec<String>| match value
        .parse::<f64>(
    ) {
        Ok(v) if v.is_finite() && v >= range.0 && v <= range.1 => Some(v),
        _ => {
            notices.push(format!(
                "link parameter `{key}={value}` ignored: expected a number in [{}, {}]",
                range.0, range.1
            ));
            None
        }
    };
    for (key, value) in &pairs {
        let v = value.as_str();
        match key.as_str() {
            // Handled by `lesson_step`: the lesson's step sets the rest.
            "preset" | "lesson" => {}
            "lambda" => {
                if let Some(x) = number(key, v, LAMBDA, &mut notices) {
                    s.case.aero.lambda = x;
                }
            }
            "t0" => {
                if let Some(x) = number(key, v, T0_RATIO, &mut notices) {
                    s.t0_ratio = x;
                }
            }
            "controller" => match v {
                "none" => s.controller.kind = ControllerKind::None,
                "lqr" => s.controller.kind = ControllerKind::Lqr,
                "fl" => s.controller.kind = ControllerKind::Fl,
                _ => notices.push(format!(
                    "link parameter `controller={v}` ignored: expected none, lqr or fl"
                )),
            },
            "r" => {
                if let Some(x) = number(key, v, R, &mut notices) {
                    s.controller.r = x;
                }
            }
            "zeta" => {
                if let Some(x) = number(key, v, ZETA, &mut notices) {
                    s.controller.zeta = x;
                }
            }
            "wn" => {
                if let Some(x) = number(key, v, OMEGA_N_SCALE, &mut notices) {
                    s.controller.omega_n_scale = x;
                }
            }
            "vmax" => {
                if let Some(x) = number(key, v, V_MAX, &mut notices) {
                    s.controller.v_max = x;
                }
            }
            "yaw" => {
                if let Some(x) = number(key, v, YAW, &mut notices) {
                    s.camera.yaw = x as f32;
                }
            }
            "pitch" => {
                if let Some(x) = number(key, v, PITCH, &mut notices) {
                    s.camera.pitch = x as f32;
                }
            }
            "distance" => {
                if let Some(x) = number(key, v, DISTANCE, &mut notices) {
                    s.camera.distance = x as f32;
                }
            }
            "channels" => apply_channels(&mut s.case, v, &mut notices),
            "view" => match crate::Tab::from_stem(v) {
                Some(tab) => s.tab = tab.stem().to_string(),
                None => notices.push(format!(
                    "link parameter `view={v}` ignored: expected one of {}",
                    crate::Tab::ALL.map(|t| t.stem()).join(", ")
                )),
            },
            other => notices.push(format!("unknown link parameter `{other}` ignored")),
        }
    }
    (s, notices)
}

/// `channels=0,1,2`: the channel of each patch, in order; all or nothing.
fn apply_channels(case: &mut Case, value: &str, notices: &mut Vec<String>) {
    let parsed: Option<Vec<usize>> = value.split(',').map(|c| c.trim().parse().ok()).collect();
    let patches = case.pzt.patches.len();
    match parsed {
        Some(list) if list.len() == patches && list.iter().all(|&c| c < MAX_CHANNELS) => {
            let mut trial = case.clone();
            for (p, c) in trial.pzt.patches.iter_mut().zip(list) {
                p.channel = c;
            }
            match trial.validate() {
                Ok(()) => *case = trial,
                Err(e) => notices.push(format!("link parameter `channels={value}` ignored: {e}")),
            }
        }
        _ => notices.push(format!(
            "link parameter `channels={value}` ignored: expected {patches} channel numbers below {MAX_CHANNELS}, one per patch"
        )),
    }
}

/// %XX escapes and '+' as space (a malformed escape is kept as it is).
fn percent_decode(s: &str) -> String {
    let hex = |b: u8| (b as char).to_digit(16).map(|d| d as u8);
    let bytes = s.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        match bytes[i] {
            b'+' => out.push(b' '),
            b'%' if i + 2 < bytes.len() => match (hex(bytes[i + 1]), hex(bytes[i + 2])) {
                (Some(h), Some(l)) => {
                    out.push(16 * h + l);
                    i += 2;
                }
                _ => out.push(b'%'),
            },
            b => out.push(b),
        }
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// The built-in lesson's step a link opens (`lesson=K`, K from 1), or why the parameter is
/// ignored; None when the link names no lesson.
pub fn lesson_step(query: &str) -> Option<Result<usize, String>> {
    let query = query.strip_prefix('?').unwrap_or(query);
    let value = query
        .split('&')
        .filter_map(|p| p.split_once('='))
        .find(|(k, _)| percent_decode(k) == "lesson")
        .map(|(_, v)| percent_decode(v))?;
    let steps = crate::lesson::Lesson::builtin().steps.len();
    Some(match value.parse::<usize>() {
        Ok(k) if (1..=steps).contains(&k) => Ok(k),
        _ => Err(format!(
            "link parameter `lesson={value}` ignored: expected a step from 1 to {steps}"
        )),
    })
}

/// The page title of a state, in words: `panel-flutter - lambda 500 - LQR`.
pub fn title(settings: &AppSettings) -> String {
    let controller = match settings.controller.kind {
        ControllerKind::None => "open loop",
        ControllerKind::Lqr => "LQR",
        ControllerKind::Fl => "feedback linearisation",
    };
    format!(
        "panel-flutter - lambda {:.0} - {controller}",
        settings.case.aero.lambda
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_link_round_trips_the_state() {
        let mut s = AppSettings::default();
        s.case.aero.lambda = 512.5;
        s.t0_ratio = 0.3;
        s.controller.kind = ControllerKind::Fl;
        s.controller.zeta = 0.5;
        s.controller.v_max = 180.0;
        s.camera.yaw = 0.4;
        s.tab = "map".into();
        let (back, notices) = decode(&encode(&s), &AppSettings::default());
        assert!(notices.is_empty(), "{notices:?}");
        assert_eq!(back.tab, "map");
        let (_, notices) = decode("view=sideways", &AppSettings::default());
        assert!(
            notices[0].contains("view=sideways") && notices[0].contains("bifurcation"),
            "{notices:?}"
        );
        assert_eq!(back.case.aero.lambda, 512.5);
        assert_eq!(back.t0_ratio, 0.3);
        assert_eq!(back.controller.kind, ControllerKind::Fl);
        assert_eq!(back.controller.zeta, 0.5);
        assert_eq!(back.controller.v_max, 180.0);
        assert!((back.camera.yaw - 0.4).abs() < 1e-6);
        assert_eq!(
            title(&back),
            "panel-flutter - lambda 512 - feedback linearisation"
        );
    }

    #[test]
    fn a_link_names_a_lesson_step() {
        assert_eq!(lesson_step("?lambda=3&lesson=2"), Some(Ok(2)));
        assert_eq!(lesson_step("lambda=3"), None);
        let e = lesson_step("lesson=99").unwrap().unwrap_err();
        assert!(e.contains("lesson=99") && e.contains("from 1 to"), "{e}");
        let (_, notices) = decode("lesson=2&lambda=300", &AppSettings::default());
        assert!(notices.is_empty(), "{notices:?}");
    }

    #[test]
    fn a_six_channel_layout_travels_in_the_link() {
        let mut s = AppSettings {
            case: Case::preset("paper-6ch").unwrap(),
            ..AppSettings::default()
        };
        s.case.pzt.patches[5].channel = 4;
        let query = encode(&s);
        assert!(query.contains("channels=0,1,2,3,4,4"), "{query}");
        let (back, notices) = decode(&query, &AppSettings::default());
        assert!(notices.is_empty(), "{notices:?}");
        assert_eq!(back.case.name, "paper-6ch");
        assert_eq!(back.case.pzt.patches[5].channel, 4);
    }

    /// A malformed link: each bad parameter is named in a notice and falls back to the
    /// default; the good ones still apply.
    #[test]
    fn a_malformed_link_falls_back_with_notices() {
        let base = AppSettings::default();
        let (s, notices) = decode(
            "?lambda=abc&controller=x&vmax=1e300&zeta=0.5&colour=red&preset=flat&channels=9",
            &base,
        );
        assert_eq!(s.case.aero.lambda, base.case.aero.lambda);
        assert_eq!(s.controller.kind, base.controller.kind);
        assert_eq!(s.controller.v_max, base.controller.v_max);
        assert_eq!(s.controller.zeta, 0.5);
        for word in [
            "lambda=abc",
            "controller=x",
            "vmax=1e300",
            "`colour`",
            "preset=flat",
            "channels=9",
        ] {
            assert!(
                notices.iter().any(|n| n.contains(word)),
                "no notice names {word}: {notices:?}"
            );
        }
        assert_eq!(notices.len(), 6, "{notices:?}");
        let (_, none) = decode("", &base);
        assert!(none.is_empty());
        assert_eq!(percent_decode("a%20b+c%2"), "a b c%2");
    }
}
