//! Lowest-frequency and buckling eigenpairs of the banded finite-element matrices: Lanczos with
//! full reorthogonalisation on T = K^-1 B in the K inner product (K positive definite, B
//! symmetric, possibly indefinite), which has the eigenvalues mu = 1 / lambda of K x = lambda B x.

use nalgebra::{DMatrix, SymmetricEigen};

use super::banded::{BandedCholesky, SymBanded};
use crate::error::{PanelError, Result};

/// Eigenpairs of K x = lambda B x with the largest positive mu = 1/lambda, in descending mu order
/// (ascending positive lambda). Vectors are K-orthonormal.
#[derive(Debug, Clone)]
pub struct EigenPairs {
    pub mu: Vec<f64>,
    pub vectors: Vec<Vec<f64>>,
}

/// A deterministic, well-spread start vector (so that results are bit-identical run to run).
fn start_vector(n: usize) -> Vec<f64> {
    let mut state: u64 = 0x9E37_79B9_7F4A_7C15;
    (0..n)
        .map(|_| {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        })
        .collect()
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn axpy(alpha: f64, x: &[f64], y: &mut [f64]) {
    y.iter_mut().zip(x).for_each(|(yi, xi)| *yi += alpha * xi);
}

/// Finds the `wanted` largest positive mu of K^-1 B, to relative residual `tol`.
pub fn largest_positive(
    k: &SymBanded,
    k_factor: &BandedCholesky,
    b: &SymBanded,
    wanted: usize,
    tol: f64,
    stage: &'static str,
) -> Result<EigenPairs> {
    let n = k.dim();
    if wanted == 0 || n == 0 {
        return Ok(EigenPairs {
            mu: Vec::new(),
            vectors: Vec::new(),
        });
    }
    let max_steps = n.min(wanted * 6 + 120).max(wanted.min(n));
    let mut v_basis: Vec<Vec<f64>> = Vec::with_capacity(max_steps);
    let mut kv_basis: Vec<Vec<f64>> = Vec::with_capacity(max_steps);
    let mut alpha: Vec<f64> = Vec::with_capacity(max_steps);
    let mut beta: Vec<f64> = Vec::with_capacity(max_steps);

    let mut w = start_vector(n);
    let mut kw = vec![0.0; n];
    let mut bv = vec![0.0; n];
    let mut restarts = 0u64;
    loop {
        // Normalise w in the K inner product; a breakdown starts a fresh direction.
        k.mul_vec(&w, &mut kw);
        let mut norm2 = dot(&w, &kw);
        if !(norm2.is_finite()) {
            return Err(PanelError::numerical(stage, "non-finite Lanczos vector"));
        }
        let scale = alpha.iter().fold(1e-300f64, |m, a| m.max(a.abs()));
        if norm2.sqrt() <= 1e-10 * scale && !v_basis.is_empty() {
            restarts += 1;
            let mut fresh = start_vector(n + restarts as usize);
            fresh.truncate(n);
            w = fresh;
            for _ in 0..2 {
                k.mul_vec(&w, &mut kw);
                for (v, kvv) in v_basis.iter().zip(&kv_basis) {
                    let c = dot(&w, kvv);
                    axpy(-c, v, &mut w);
                }
            }
            k.mul_vec(&w, &mut kw);
            norm2 = dot(&w, &kw);
            if let Some(last) = beta.last_mut() {
                *last = 0.0;
            }
        }
        let norm = norm2.sqrt();
        if norm == 0.0 {
            return Err(PanelError::numerical(
                stage,
                "Lanczos start vector has zero norm",
            ));
        }
        let v: Vec<f64> = w.iter().map(|x| x / norm).collect();
        let kv: Vec<f64> = kw.iter().map(|x| x / norm).collect();
        if let Some(last) = beta.last_mut() {
            if *last != 0.0 {
                *last = norm;
            }
        }
        // w = K^-1 B v
        b.mul_vec(&v, &mut bv);
        w.copy_from_slice(&bv);
        k_factor.solve_in_place(&mut w);
        let a = dot(&bv, &v);
        alpha.push(a);
        v_basis.push(v);
        kv_basis.push(kv);
        let m = v_basis.len();
        // Full reorthogonalisation, twice (Kahan-Parlett "twice is enough").
        for _ in 0..2 {
            for (vi, kvi) in v_basis.iter().zip(&kv_basis) {
                let c = dot(&w, kvi);
                axpy(-c, vi, &mut w);
            }
        }
        beta.push(1.0); // placeholder, set from the next norm (0 marks a restart)

        let check = m >= wanted && (m.is_multiple_of(8) || m == max_steps || m == n);
        if check {
            k.mul_vec(&w, &mut kw);
            let beta_m = dot(&w, &kw).max(0.0).sqrt();
            let (theta, s) = tridiagonal_eigen(&alpha, &beta[..m - 1], stage)?;
            let mut order: Vec<usize> = (0..m).filter(|&i| theta[i] > 0.0).collect();
            order.sort_by(|&i, &j| theta[j].total_cmp(&theta[i]));
            let done = m == n || m == max_steps;
            let converged = order.len() >= wanted
                && order[..wanted]
                    .iter()
                    .all(|&i| (beta_m * s[(m - 1, i)]).abs() <= tol * theta[i].abs());
            if converged || done {
                if !converged && order.len() < wanted {
                    return Err(PanelError::numerical(
                        stage,
                        format!(
                            "found {} of {wanted} positive eigenvalues in {m} Lanczos steps",
                            order.len()
                        ),
                    ));
                }
                let take = wanted.min(order.len());
                let mut mu = Vec::with_capacity(take);
                let mut vectors = Vec::with_capacity(take);
                for &i in &order[..take] {
                    let mut x = vec![0.0; n];
                    for (jj, vj) in v_basis.iter().enumerate() {
                        axpy(s[(jj, i)], vj, &mut x);
                    }
                    mu.push(theta[i]);
                    vectors.push(x);
                }
                return Ok(EigenPairs { mu, vectors });
            }
        }
        if m >= max_steps {
            return Err(PanelError::numerical(
                stage,
                format!("Lanczos did not converge in {m} steps"),
            ));
        }
    }
}

fn tridiagonal_eigen(
    alpha: &[f64],
    beta: &[f64],
    stage: &'static str,
) -> Result<(Vec<f64>, DMatrix<f64>)> {
    let m = alpha.len();
    let mut t = DMatrix::<f64>::zeros(m, m);
    for i in 0..m {
        t[(i, i)] = alpha[i];
        if i + 1 < m {
            t[(i, i + 1)] = beta[i];
            t[(i + 1, i)] = beta[i];
        }
    }
    if t.iter().any(|x| !x.is_finite()) {
        return Err(PanelError::numerical(
            stage,
            "non-finite tridiagonal matrix",
        ));
    }
    let eig = SymmetricEigen::try_new(t, 1e-15, 10_000).ok_or_else(|| {
        PanelError::numerical(stage, "tridiagonal eigen-solution did not converge")
    })?;
    Ok((eig.eigenvalues.iter().copied().collect(), eig.eigenvectors))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lanczos_finds_the_lowest_modes_of_a_spring_chain() {
        // Fixed-fixed chain of unit springs and masses: lambda_k = 4 sin^2(k pi / (2 (n + 1))).
        let n = 200;
        let mut k = SymBanded::zeros(n, 1);
        let mut m = SymBanded::zeros(n, 1);
        for i in 0..n {
            k.add(i, i, 2.0);
            m.add(i, i, 1.0);
            if i > 0 {
                k.add(i, i - 1, -1.0);
            }
        }
        let f = k.cholesky("test").unwrap();
        let pairs = largest_positive(&k, &f, &m, 5, 1e-12, "test").unwrap();
        for (idx, mu) in pairs.mu.iter().enumerate() {
            let kk = (idx + 1) as f64;
            let exact = 4.0
                * (kk * std::f64::consts::PI / (2.0 * (n as f64 + 1.0)))
                    .sin()
                    .powi(2);
            assert!(
                (1.0 / mu - exact).abs() < 1e-9 * exact,
                "mode {idx}: {} vs {exact}",
                1.0 / mu
            );
        }
    }
}
