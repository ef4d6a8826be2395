//! Sensors on the plate (`[[sensors]]`): what each one reads per unit modal coordinate, and the
//! seeded measurement noise, so that runs with noise stay reproducible bit for bit.

use nalgebra::DMatrix;

use crate::case::Sensor;
use crate::fem::{gauss_1d, Shape};
use crate::model::PanelModel;

/// Gauss points per direction on each element's share of a strain sensor's rectangle: the
/// curvature of a mode shape is cubic in each direction within an element, so 4 points
/// integrate it exactly.
const STRAIN_GAUSS_ORDER: usize = 4;

/// The readings of all sensors per unit eta, p x N: row s is sensor s, column i mode i (w/h
/// for a displacement sensor, strain for a strain sensor). `shapes` are over all bending dofs,
/// in units of h per unit eta.
pub fn measurement_matrix(model: &PanelModel, shapes: &[Vec<f64>]) -> DMatrix<f64> {
    let sensors = &model.case.sensors;
    let mut rows = DMatrix::zeros(sensors.len(), shapes.len());
    for (s, sensor) in sensors.iter().enumerate() {
        for (i, shape) in shapes.iter().enumerate() {
            rows[(s, i)] = reading(model, shape, sensor);
        }
    }
    rows
}

/// One sensor's reading for one bending field (w in units of h, over all bending dofs).
fn reading(model: &PanelModel, field: &[f64], sensor: &Sensor) -> f64 {
    let plate = &model.case.plate;
    match *sensor {
        Sensor::Displacement {
            x_over_a, y_over_b, ..
        } => model.deflection_at(field, x_over_a * plate.a, y_over_b * plate.b),
        Sensor::Strain { x0, x1, y0, y1, .. } => {
            mean_surface_strain(model, field, [x0, x1], [y0, y1])
        }
    }
}

/// The mean of eps_x + eps_y = -z_top (w_xx + w_yy) over a rectangle, z_top = h/2, for w = h
/// field: integrated element by element over each element's overlap with the rectangle.
fn mean_surface_strain(model: &PanelModel, field: &[f64], xs: [f64; 2], ys: [f64; 2]) -> f64 {
    let mesh = &model.mesh;
    let h = model.case.plate.h;
    let gauss = gauss_1d(STRAIN_GAUSS_ORDER);
    let mut integral = 0.0;
    for e in 0..mesh.element_count() {
        let (ex, ey) = mesh.element_origin(e);
        let (ex0, ey0) = (ex as f64 * mesh.dx, ey as f64 * mesh.dy);
        let (lo_x, hi_x) = (xs[0].max(ex0), xs[1].min(ex0 + mesh.dx));
        let (lo_y, hi_y) = (ys[0].max(ey0), ys[1].min(ey0 + mesh.dy));
        if hi_x <= lo_x || hi_y <= lo_y {
            continue;
        }
        let dofs = mesh.bending_dofs(e);
        for &(gx, wx) in &gauss {
            for &(gy, wy) in &gauss {
                let x = lo_x + gx * (hi_x - lo_x);
                let y = lo_y + gy * (hi_y - lo_y);
                let sh = Shape::at((x - ex0) / mesh.dx, (y - ey0) / mesh.dy, mesh.dx, mesh.dy);
                let laplacian: f64 = dofs
                    .iter()
                    .enumerate()
                    .map(|(k, &d)| (sh.nxx[k] + sh.nyy[k]) * field[d])
                    .sum();
                integral += wx * wy * (hi_x - lo_x) * (hi_y - lo_y) * laplacian;
            }
        }
    }
    let area = (xs[1] - xs[0]) * (ys[1] - ys[0]);
    -0.5 * h * h * integral / area
}

/// Gaussian noise from a fixed seed (SplitMix64 and Box-Muller): platform-independent, so
/// the same seed gives the same readings everywhere.
#[derive(Debug, Clone)]
pub struct SeededNoise {
    seed: u64,
    state: u64,
    spare: Option<f64>,
}

impl SeededNoise {
    pub fn new(seed: u64) -> SeededNoise {
        SeededNoise {
            seed,
            state: seed,
            spare: None,
        }
    }

    /// Back to the first number of the seed (a reset run reads the same noise again).
    pub fn restart(&mut self) {
        *self = SeededNoise::new(self.seed);
    }

    fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in (0, 1]: 53 random bits.
    fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) + 1) as f64 / (1u64 << 53) as f64
    }

    /// A standard normal number.
    pub fn normal(&mut self) -> f64 {
        if let Some(v) = self.spare.take() {
            return v;
        }
        let (u1, u2) = (self.uniform(), self.uniform());
        let radius = (-2.0 * u1.ln()).sqrt();
        let angle = 2.0 * std::f64::consts::PI * u2;
        self.spare = Some(radius * angle.sin());
        radius * angle.cos()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeded_noise_has_unit_variance_and_repeats() {
        let mut noise = SeededNoise::new(42);
        let draws: Vec<f64> = (0..200_000).map(|_| noise.normal()).collect();
        let mean = draws.iter().sum::<f64>() / draws.len() as f64;
        let var = draws.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / draws.len() as f64;
        // Standard errors: 1/sqrt(n) = 0.0022 for the mean, sqrt(2/n) = 0.0032 for the variance.
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((var - 1.0).abs() < 0.015, "variance {var}");
        noise.restart();
        assert_eq!(noise.normal().to_bits(), draws[0].to_bits());
        assert_ne!(SeededNoise::new(43).normal().to_bits(), draws[0].to_bits());
    }
}

#[cfg(test)]
mod reading_tests {
    use super::*;
    use crate::case::Case;
    use std::f64::consts::PI;

    /// w/h = sin(pi x / a) sin(pi y / b) on the bending dofs (w, w_x, w_y, w_xy per node).
    fn sine_field(model: &PanelModel) -> Vec<f64> {
        let mesh = &model.mesh;
        let (a, b) = (mesh.a, mesh.b);
        let mut field = vec![0.0; 4 * mesh.node_count()];
        for ix in 0..=mesh.nx {
            for iy in 0..=mesh.ny {
                let (x, y) = (ix as f64 * mesh.dx, iy as f64 * mesh.dy);
                let (sx, cx) = ((PI * x / a).sin(), PI / a * (PI * x / a).cos());
                let (sy, cy) = ((PI * y / b).sin(), PI / b * (PI * y / b).cos());
                let d = 4 * mesh.node_id(ix, iy);
                field[d..d + 4].copy_from_slice(&[sx * sy, cx * sy, sx * cy, cx * cy]);
            }
        }
        field
    }

    #[test]
    fn readings_of_a_sine_field_match_the_closed_form() {
        let mut case = Case::paper_note_basis();
        let (x0, x1, y0, y1) = (0.0, 0.075, 0.05, 0.25);
        case.sensors = vec![
            Sensor::Displacement {
                x_over_a: 0.3,
                y_over_b: 0.45,
                noise: 0.0,
            },
            Sensor::Strain {
                x0,
                x1,
                y0,
                y1,
                noise: 0.0,
            },
        ];
        let model = PanelModel::build(&case).unwrap();
        let field = sine_field(&model);
        let rows = measurement_matrix(&model, &[field]);
        let (a, b, h) = (case.plate.a, case.plate.b, case.plate.h);
        let w = (PI * 0.3).sin() * (PI * 0.45).sin();
        assert!(
            (rows[(0, 0)] - w).abs() < 2e-3 * w,
            "{} vs {w}",
            rows[(0, 0)]
        );
        // eps_x + eps_y = (h/2) h (pi^2/a^2 + pi^2/b^2) sin sin, averaged over the rectangle.
        let mean_x = ((PI * x0 / a).cos() - (PI * x1 / a).cos()) * a / PI / (x1 - x0);
        let mean_y = ((PI * y0 / b).cos() - (PI * y1 / b).cos()) * b / PI / (y1 - y0);
        let strain = 0.5 * h * h * (PI * PI / (a * a) + PI * PI / (b * b)) * mean_x * mean_y;
        let got = rows[(1, 0)];
        // The bicubic elements' curvature of a sine on a 12 x 6 mesh: within 1 %.
        assert!((got - strain).abs() < 1e-2 * strain, "{got} vs {strain}");
    }
}
