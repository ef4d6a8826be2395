//! The live run recorded to Rerun (.rrd): `panel-flutter-record` behind the live crate's
//! `LiveRecording`, the time series every step and the surface about 60 times per second of
//! playback.

use std::path::PathBuf;
use std::sync::Arc;

use panel_flutter_core::simulation::Simulation;
use panel_flutter_live::worker::{LiveRecording, RecordingStarter};
use panel_flutter_record::{RecordSample, Recorder};
use panel_flutter_scene::{SurfaceSampler, ViewSettings};

struct RerunRecording {
    recorder: Recorder,
    sampler: SurfaceSampler,
    last_surface_tau: f64,
}

impl LiveRecording for RerunRecording {
    fn log_step(&mut self, sim: &Simulation, controller: &str, playback: f64) {
        let omega0 = sim.modal().omega0;
        self.recorder.log_sample(
            &RecordSample {
                step: sim.steps(),
                time_s: sim.tau() / omega0,
                tau: sim.tau(),
                w_over_h: sim.w_over_h(),
                voltage_v: sim.voltage(),
                voltages_v: sim.voltages(),
                eta: sim.eta(),
                lambda: sim.lambda(),
            },
            controller,
        );
        // The surface at about 60 frames per simulated-and-played second.
        if sim.tau() - self.last_surface_tau >= (playback * omega0 / 60.0).max(sim.dt()) {
            self.last_surface_tau = sim.tau();
            let w = self.sampler.deflection(sim.eta());
            self.recorder
                .log_surface(&self.sampler, &w, &ViewSettings::default());
        }
    }

    fn finish(self: Box<Self>) -> Result<PathBuf, String> {
        self.recorder.finish().map_err(|e| e.to_string())
    }
}

/// Records the live run to a Rerun file.
pub fn rerun_recording() -> RecordingStarter {
    RecordingStarter(Arc::new(|path, built| {
        let recorder = Recorder::create(path).map_err(|e| e.to_string())?;
        let sampler = SurfaceSampler::new(&built.model, &built.modal, 48);
        Ok(Box::new(RerunRecording {
            recorder,
            sampler,
            last_surface_tau: f64::NEG_INFINITY,
        }) as Box<dyn LiveRecording>)
    }))
}
