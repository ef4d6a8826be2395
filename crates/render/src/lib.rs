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

/// A framed panel's outermost point reaches this fraction of the half-width or half-height.
pub const FRAME_FILL: f32 = 0.92;
