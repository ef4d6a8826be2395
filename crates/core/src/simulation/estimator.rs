//! Estimation: the observer the controller reads its state from (None: the exact state),
//! the sensors' latest readings with their seeded noise, and how far the estimate is off.

use crate::observer::{ObserverSettings, StateObserver};
use crate::sensing::SeededNoise;

#[derive(Debug, Clone)]
pub(super) struct Estimator {
    /// Designed on the controller's model.
    pub observer: Option<Box<StateObserver>>,
    pub settings: ObserverSettings,
    /// The sensors' latest readings (true state plus noise) and the noise behind them.
    pub readings: Vec<f64>,
    pub noise: SeededNoise,
    /// The estimate the controller read at the latest sample.
    pub estimate: Vec<f64>,
    /// Readings taken since the start, and the estimated minus the true w/h at the latest.
    pub readings_taken: u64,
    pub reading_error_w_over_h: f64,
}

impl Estimator {
    pub fn reset(&mut self) {
        if let Some(o) = self.observer.as_mut() {
            o.reset();
        }
        self.estimate.iter_mut().for_each(|v| *v = 0.0);
        self.noise.restart();
    }
}

/// Reads the sensors at the true modal state `eta` into `readings`: the model's sensor matrix
/// times eta plus each sensor's seeded noise.
pub(super) fn read_sensors(
    readings: &mut [f64],
    noise: &mut SeededNoise,
    modal: &crate::modal::ModalModel,
    eta: &[f64],
) {
    readings
        .copy_from_slice((&modal.sensors * nalgebra::DVector::from_column_slice(eta)).as_slice());
    for (y, sigma) in readings.iter_mut().zip(&modal.sensor_noise) {
        if *sigma > 0.0 {
            *y += sigma * noise.normal();
        }
    }
}
