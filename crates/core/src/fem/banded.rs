//! Symmetric banded matrices: storage, products and Cholesky. The meshes are structured, so a
//! node numbering along the shorter side keeps every global matrix inside a narrow band.

use crate::error::{PanelError, Result};

/// A symmetric n x n matrix holding its lower band: entry (i, j), i - bw <= j <= i.
#[derive(Debug, Clone)]
pub struct SymBanded {
    n: usize,
    bw: usize,
    data: Vec<f64>,
}

impl SymBanded {
    pub fn zeros(n: usize, bw: usize) -> Self {
        SymBanded {
            n,
            bw,
            data: vec![0.0; n * (bw + 1)],
        }
    }

    pub fn dim(&self) -> usize {
        self.n
    }

    pub fn bandwidth(&self) -> usize {
        self.bw
    }

    #[inline]
    fn index(&self, i: usize, j: usize) -> usize {
        // Caller guarantees j <= i and i - j <= bw.
        i * (self.bw + 1) + (self.bw + j - i)
    }

    /// Adds v to (i, j) and, by symmetry, (j, i). Entries outside the band are a numbering bug.
    #[inline]
    pub fn add(&mut self, i: usize, j: usize, v: f64) {
        let (r, c) = if i >= j { (i, j) } else { (j, i) };
        debug_assert!(
            r - c <= self.bw,
            "entry ({r}, {c}) outside bandwidth {}",
            self.bw
        );
        let k = self.index(r, c);
        self.data[k] += v;
    }

    pub fn get(&self, i: usize, j: usize) -> f64 {
        let (r, c) = if i >= j { (i, j) } else { (j, i) };
        if r - c > self.bw {
            0.0
        } else {
            self.data[self.index(r, c)]
        }
    }

    /// y = A x.
    pub fn mul_vec(&self, x: &[f64], y: &mut [f64]) {
        y.iter_mut().for_each(|v| *v = 0.0);
        for i in 0..self.n {
            let j0 = i.saturating_sub(self.bw);
            let row = &self.data[i * (self.bw + 1)..(i + 1) * (self.bw + 1)];
            let offset = self.bw + j0 - i;
            let mut acc = row[self.bw] * x[i];
            let xi = x[i];
            for (k, j) in (j0..i).enumerate() {
                let a = row[offset + k];
                acc += a * x[j];
                y[j] += a * xi;
            }
            y[i] += acc;
        }
    }

    /// Cholesky factor L (A = L L^T), in the same band.
    pub fn cholesky(&self, stage: &'static str) -> Result<BandedCholesky> {
        let (n, bw) = (self.n, self.bw);
        let mut l = self.data.clone();
        let w = bw + 1;
        for i in 0..n {
            let j0 = i.saturating_sub(bw);
            for j in j0..=i {
                // l(i,j) = (a(i,j) - sum_k l(i,k) l(j,k)) / l(j,j), k from max(i,j)-bw.. j-1
                let k0 = j0.max(j.saturating_sub(bw));
                let mut s = l[i * w + bw + j - i];
                let ri = i * w + bw - i;
                let rj = j * w + bw - j;
                for k in k0..j {
                    s -= l[ri + k] * l[rj + k];
                }
                if j == i {
                    if s.is_nan() || s <= 0.0 || !s.is_finite() {
                        return Err(PanelError::numerical(
                            stage,
                            format!(
                                "matrix is not positive definite (pivot {i} of {n} is {s:.3e})"
                            ),
                        ));
                    }
                    l[ri + i] = s.sqrt();
                } else {
                    l[ri + j] = s / l[rj + j];
                }
            }
        }
        Ok(BandedCholesky { n, bw, l })
    }
}

/// The lower-triangular factor of a [`SymBanded`] matrix.
#[derive(Debug, Clone)]
pub struct BandedCholesky {
    n: usize,
    bw: usize,
    l: Vec<f64>,
}

impl BandedCholesky {
    pub fn dim(&self) -> usize {
        self.n
    }

    /// Solves A x = b in place.
    pub fn solve_in_place(&self, x: &mut [f64]) {
        let (n, bw) = (self.n, self.bw);
        let w = bw + 1;
        for i in 0..n {
            let j0 = i.saturating_sub(bw);
            let ri = i * w + bw - i;
            let mut s = x[i];
            for j in j0..i {
                s -= self.l[ri + j] * x[j];
            }
            x[i] = s / self.l[ri + i];
        }
        for i in (0..n).rev() {
            let ri = i * w + bw - i;
            x[i] /= self.l[ri + i];
            let xi = x[i];
            let j0 = i.saturating_sub(bw);
            for j in j0..i {
                x[j] -= self.l[ri + j] * xi;
            }
        }
    }

    /// Sum of log of the pivots squared: log det A.
    pub fn log_det(&self) -> f64 {
        let w = self.bw + 1;
        (0..self.n)
            .map(|i| 2.0 * self.l[i * w + self.bw].ln())
            .sum()
    }
}

impl SymBanded {
    /// self + alpha * other; both must share dimension and bandwidth.
    pub fn plus_scaled(&self, alpha: f64, other: &SymBanded) -> SymBanded {
        debug_assert_eq!((self.n, self.bw), (other.n, other.bw));
        let data = self
            .data
            .iter()
            .zip(&other.data)
            .map(|(a, b)| a + alpha * b)
            .collect();
        SymBanded {
            n: self.n,
            bw: self.bw,
            data,
        }
    }

    /// x^T A y.
    pub fn bilinear(&self, x: &[f64], y: &[f64]) -> f64 {
        let mut ay = vec![0.0; self.n];
        self.mul_vec(y, &mut ay);
        x.iter().zip(&ay).map(|(a, b)| a * b).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cholesky_solves_a_banded_system_against_dense_lu() {
        let n = 30;
        let bw = 4;
        let mut a = SymBanded::zeros(n, bw);
        let mut dense = nalgebra::DMatrix::<f64>::zeros(n, n);
        for i in 0..n {
            for j in i.saturating_sub(bw)..=i {
                let v = if i == j {
                    10.0 + i as f64
                } else {
                    1.0 / (1.0 + (i + 2 * j) as f64)
                };
                a.add(i, j, v);
                dense[(i, j)] = v;
                dense[(j, i)] = v;
            }
        }
        let b: Vec<f64> = (0..n).map(|i| (i as f64 * 0.7).sin()).collect();
        let mut x = b.clone();
        a.cholesky("test").expect("spd").solve_in_place(&mut x);
        let expected = dense
            .clone()
            .lu()
            .solve(&nalgebra::DVector::from_vec(b.clone()))
            .expect("lu");
        for i in 0..n {
            assert!(
                (x[i] - expected[i]).abs() < 1e-12,
                "{i}: {} vs {}",
                x[i],
                expected[i]
            );
        }
        let mut y = vec![0.0; n];
        a.mul_vec(&x, &mut y);
        for i in 0..n {
            assert!((y[i] - b[i]).abs() < 1e-12);
        }
    }

    #[test]
    fn cholesky_rejects_an_indefinite_matrix() {
        let mut a = SymBanded::zeros(2, 1);
        a.add(0, 0, 1.0);
        a.add(1, 1, 1.0);
        a.add(1, 0, 2.0);
        assert!(a.cholesky("test").is_err());
    }
}
