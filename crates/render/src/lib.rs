//! The panel renderer: the same wgpu pipelines draw the 3-D view inside the desktop app
//! (through an egui paint callback) and offscreen for `panel-flutter render` and the tests. The
//! scene is computed on the CPU by `panel-flutter-scene`; this crate only uploads and draws it.
//! In the browser only the fonts are used (the app draws the view with egui's painter there).

pub mod fonts;
#[cfg(not(target_arch = "wasm32"))]
mod gpu;
#[cfg(not(target_arch = "wasm32"))]
pub mod ui;

#[cfg(not(target_arch = "wasm32"))]
pub use gpu::*;

use panel_flutter_scene::{SceneGeometry, SurfaceSampler, Uniforms, ViewSettings};

/// A framed panel's outermost point reaches this fraction of the half-width or half-height.
pub const FRAME_FILL: f32 = 0.92;

/// The 3-D view's background, linear RGB: the wgpu renderer clears to it, egui's painter
/// (`panel_flutter_app::panel_mesh`) fills its rect with it.
pub const BACKGROUND_LINEAR: [f32; 3] = [0.97, 0.97, 0.98];

/// Grid intervals (at least) along the longer side of an offscreen picture's surface
/// (`SurfaceSampler::new`).
pub const OFFSCREEN_SURFACE_SAMPLES: usize = 96;

/// The scene of an offscreen panel picture of a deflection: the default view direction,
/// framed so that the panel fills a picture of `aspect`, with `view`'s colours and contours.
pub fn offscreen_scene(
    sampler: &SurfaceSampler,
    eta: &[f64],
    voltage_fraction: f64,
    view: &ViewSettings,
    aspect: f32,
) -> (SceneGeometry, Uniforms) {
    let w = sampler.deflection(eta);
    let geometry = panel_flutter_scene::build_geometry(sampler, &w, view);
    let camera = panel_flutter_scene::OrbitCamera::default().framed(
        sampler.centre(),
        &panel_flutter_scene::geometry_points(&geometry),
        aspect,
        FRAME_FILL,
    );
    let u = panel_flutter_scene::uniforms(sampler, &camera, view, aspect, voltage_fraction as f32);
    (geometry, u)
}
