//! Rerun recordings (.rrd) of a run: the time series (w/h, voltage, modal coordinates, lambda,
//! controller) on the `step` and `time` timelines, and the panel surface as a mesh at a reduced
//! rate. Written to `<file>.partial` and renamed when finished, so a failed or interrupted
//! export never leaves a file that looks complete. Native only.

use std::path::{Path, PathBuf};

use panel_flutter_scene::{build_geometry, SurfaceSampler, ViewSettings};

/// Rerun SDK version the recordings are written with; a recording opens in this viewer
/// version or the next one.
pub const RERUN_VERSION: &str = "0.36.3";

#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("cannot start the Rerun recording {path}: {reason}")]
    Start { path: String, reason: String },
    #[error("cannot finish the Rerun recording {path}: {reason}")]
    Finish { path: String, reason: String },
}

/// One sample of the time series.
#[derive(Debug, Clone)]
pub struct RecordSample<'a> {
    pub step: u64,
    pub time_s: f64,
    pub tau: f64,
    pub w_over_h: f64,
    /// The channel voltage of largest magnitude.
    pub voltage_v: f64,
    /// Every channel's voltage (logged per channel when there are several).
    pub voltages_v: &'a [f64],
    pub eta: &'a [f64],
    pub lambda: f64,
}

pub struct Recorder {
    stream: rerun::RecordingStream,
    partial: PathBuf,
    target: PathBuf,
    last_controller: Option<String>,
}

/// Entity paths, so readers and tests agree with the writer.
pub const ENTITY_W: &str = "panel/w_over_h";
pub const ENTITY_VOLTAGE: &str = "panel/voltage_v";
pub const ENTITY_LAMBDA: &str = "panel/lambda";
pub const ENTITY_CONTROLLER: &str = "panel/controller";
pub const ENTITY_SURFACE: &str = "panel/surface";

pub fn eta_entity(i: usize) -> String {
    format!("panel/eta/{}", i + 1)
}

/// The voltage of actuator channel c (recorded when there are several channels).
pub fn channel_voltage_entity(c: usize) -> String {
    format!("panel/voltage_v/ch{c}")
}

impl Recorder {
    pub fn create(path: &Path) -> Result<Recorder, RecordError> {
        let target = path.to_path_buf();
        let partial = panel_flutter_core::atomic_file::partial_path(path);
        let fail = |reason: String| RecordError::Start {
            path: target.display().to_string(),
            reason,
        };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            if !dir.is_dir() {
                return Err(fail(format!("folder {} does not exist", dir.display())));
            }
        }
        let stream = rerun::RecordingStreamBuilder::new("panel-flutter")
            .save(&partial)
            .map_err(|e| fail(e.to_string()))?;
        Ok(Recorder {
            stream,
            partial,
            target,
            last_controller: None,
        })
    }

    pub fn log_sample(&mut self, s: &RecordSample<'_>, controller: &str) {
        let rec = &self.stream;
        rec.set_time_sequence("step", s.step as i64);
        rec.set_duration_secs("time", s.time_s);
        // Logging into a file sink fails only once the sink is gone; finish() reports that.
        let _ = rec.log(ENTITY_W, &rerun::Scalars::new([s.w_over_h]));
        let _ = rec.log(ENTITY_VOLTAGE, &rerun::Scalars::new([s.voltage_v]));
        if s.voltages_v.len() > 1 {
            for (c, v) in s.voltages_v.iter().enumerate() {
                let _ = rec.log(channel_voltage_entity(c), &rerun::Scalars::new([*v]));
            }
        }
        let _ = rec.log(ENTITY_LAMBDA, &rerun::Scalars::new([s.lambda]));
        for (i, e) in s.eta.iter().enumerate() {
            let _ = rec.log(eta_entity(i), &rerun::Scalars::new([*e]));
        }
        if self.last_controller.as_deref() != Some(controller) {
            let _ = rec.log(
                ENTITY_CONTROLLER,
                &rerun::TextLog::new(format!("controller: {controller} (tau = {:.3})", s.tau)),
            );
            self.last_controller = Some(controller.to_string());
        }
    }

    /// The deflected surface (exaggerated as in the view) as a coloured triangle mesh.
    pub fn log_surface(&mut self, sampler: &SurfaceSampler, w_over_h: &[f32], view: &ViewSettings) {
        let g = build_geometry(
            sampler,
            w_over_h,
            &ViewSettings {
                show_mesh: false,
                ..*view
            },
        );
        let positions: Vec<[f32; 3]> = g.vertices.iter().map(|v| v.position).collect();
        let normals: Vec<[f32; 3]> = g.vertices.iter().map(|v| v.normal).collect();
        let colours: Vec<[u8; 4]> = g
            .vertices
            .iter()
            .map(|v| {
                let [r, g, b] =
                    panel_flutter_scene::diverging_colour(v.w_over_h / view.colour_range.max(1e-6));
                [(r * 255.0) as u8, (g * 255.0) as u8, (b * 255.0) as u8, 255]
            })
            .collect();
        let triangles: Vec<[u32; 3]> = g
            .indices
            .chunks_exact(3)
            .map(|t| [t[0], t[1], t[2]])
            .collect();
        let _ = self.stream.log(
            ENTITY_SURFACE,
            &rerun::Mesh3D::new(positions)
                .with_vertex_normals(normals)
                .with_vertex_colors(colours)
                .with_triangle_indices(triangles),
        );
    }

    /// Flushes everything to disk and moves the file into place.
    pub fn finish(self) -> Result<PathBuf, RecordError> {
        let fail = |reason: String| RecordError::Finish {
            path: self.target.display().to_string(),
            reason,
        };
        if let Err(e) = self.stream.flush_blocking() {
            let _ = std::fs::remove_file(&self.partial);
            return Err(fail(e.to_string()));
        }
        drop(self.stream);
        panel_flutter_core::atomic_file::commit_partial(&self.partial, &self.target)
            .map_err(|e| fail(e.to_string()))?;
        Ok(self.target)
    }
}

/// A recording of a run written as its rows arrive: the time series every row, the surface at
/// most `SURFACE_FRAMES` times over the expected number of rows.
pub struct RunRecorder {
    recorder: Recorder,
    sampler: SurfaceSampler,
    surface_every: usize,
    omega0: f64,
    lambda: f64,
    controller: panel_flutter_core::case::ControllerKind,
    switch_on_tau: Option<f64>,
    index: usize,
}

/// Surface meshes per recording, at most.
pub const SURFACE_FRAMES: usize = 600;

impl RunRecorder {
    pub fn create(
        built: &panel_flutter_core::analysis::BuiltCase,
        path: &Path,
        controller: panel_flutter_core::case::ControllerKind,
        switch_on_tau: Option<f64>,
        expected_rows: usize,
    ) -> Result<RunRecorder, RecordError> {
        Ok(RunRecorder {
            recorder: Recorder::create(path)?,
            sampler: SurfaceSampler::new(&built.model, &built.modal, 48),
            surface_every: expected_rows.div_ceil(SURFACE_FRAMES).max(1),
            omega0: built.model.omega0,
            lambda: built.model.case.aero.lambda,
            controller,
            switch_on_tau,
            index: 0,
        })
    }

    pub fn log_row(&mut self, r: &panel_flutter_core::experiment::Row) {
        use panel_flutter_core::case::ControllerKind;
        let on = self.controller != ControllerKind::None
            && self.switch_on_tau.is_none_or(|t| r.tau >= t);
        let name = if on {
            self.controller.name().to_string()
        } else {
            "none".to_string()
        };
        self.recorder.log_sample(
            &RecordSample {
                step: self.index as u64,
                time_s: r.tau / self.omega0,
                tau: r.tau,
                w_over_h: r.w_over_h,
                voltage_v: r.voltage_v,
                voltages_v: &r.voltages_v,
                eta: &r.eta,
                lambda: self.lambda,
            },
            &name,
        );
        if self.index.is_multiple_of(self.surface_every) {
            self.recorder.log_surface(
                &self.sampler,
                &self.sampler.deflection(&r.eta),
                &ViewSettings::default(),
            );
        }
        self.index += 1;
    }

    pub fn finish(self) -> Result<PathBuf, RecordError> {
        self.recorder.finish()
    }
}

/// Records the rows of a finished run (time series every row, the surface at most
/// `SURFACE_FRAMES` times).
pub fn record_run(
    built: &panel_flutter_core::analysis::BuiltCase,
    rows: &[panel_flutter_core::experiment::Row],
    path: &Path,
    controller: panel_flutter_core::case::ControllerKind,
    switch_on_tau: Option<f64>,
) -> Result<PathBuf, RecordError> {
    let mut recorder = RunRecorder::create(built, path, controller, switch_on_tau, rows.len())?;
    for r in rows {
        recorder.log_row(r);
    }
    recorder.finish()
}
