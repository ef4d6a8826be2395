//! The independent results the physics tests compare with, each a named reference problem
//! written here and not in the core: closed forms, a Galerkin flutter solution and
//! Rayleigh-Ritz computations with sine series.

use super::*;

/// lambda_cr of the isotropic simply supported plate with the Galerkin modes sin(m pi x/a)
/// sin(pi y/b), m = 1..modes, c_a = 0, in closed form (physics.md section 6, any a/b):
/// K_m = pi^4 (m^2 + (a/b)^2)^2 and A_mr = 2 m r (1 - (-1)^(m+r)) / (m^2 - r^2); flutter where
/// two eigenvalues of K + lambda A coalesce and turn complex.
pub(crate) fn galerkin_lambda_cr(aspect: f64, modes: usize) -> f64 {
    let k = DMatrix::from_fn(modes, modes, |i, j| {
        if i == j {
            PI.powi(4) * (((i + 1) * (i + 1)) as f64 + aspect * aspect).powi(2)
        } else {
            0.0
        }
    });
    let a = DMatrix::from_fn(modes, modes, |i, j| {
        let (m, r) = ((i + 1) as f64, (j + 1) as f64);
        if (i + j) % 2 == 1 {
            2.0 * m * r * 2.0 / (m * m - r * r)
        } else {
            0.0
        }
    });
    let flutters = |lambda: f64| {
        (&k + &a * lambda)
            .complex_eigenvalues()
            .iter()
            .any(|z| z.im.abs() > 1e-9 * z.re.abs().max(1.0))
    };
    let mut lo = 0.0;
    while !flutters(lo + 1.0) {
        lo += 1.0;
    }
    let mut hi = lo + 1.0;
    while hi - lo > 1e-9 * hi {
        let mid = 0.5 * (lo + hi);
        if flutters(mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    hi
}

/// Rayleigh-Ritz with a double sine series for a simply supported anisotropic plate: an
/// independent calculation of the bare laminate's frequencies (Hz), ascending.
pub(crate) fn ritz_frequencies(c: &Case, terms: usize) -> Vec<f64> {
    let lam = bare_laminate(c).unwrap();
    let d = lam.d;
    let (a, b) = (c.plate.a, c.plate.b);
    let sc = |m: usize, p: usize, l: f64| -> f64 {
        // int_0^l sin(m pi x/l) cos(p pi x/l) dx
        if m == p || (m + p).is_multiple_of(2) {
            0.0
        } else {
            let (m, p) = (m as f64, p as f64);
            l * m * 2.0 / (PI * (m * m - p * p))
        }
    };
    let idx: Vec<(usize, usize)> = (1..=terms)
        .flat_map(|m| (1..=terms).map(move |n| (m, n)))
        .collect();
    let k_dim = idx.len();
    let mut k = DMatrix::<f64>::zeros(k_dim, k_dim);
    for (i, &(m, n)) in idx.iter().enumerate() {
        for (j, &(p, q)) in idx.iter().enumerate() {
            let (am, bn, ap, bq) = (
                m as f64 * PI / a,
                n as f64 * PI / b,
                p as f64 * PI / a,
                q as f64 * PI / b,
            );
            let ss = if m == p && n == q { a * b / 4.0 } else { 0.0 };
            let mut v = ss
                * (d[(0, 0)] * am * am * ap * ap
                    + d[(1, 1)] * bn * bn * bq * bq
                    + d[(0, 1)] * (am * am * bq * bq + bn * bn * ap * ap)
                    + 4.0 * d[(2, 2)] * am * bn * ap * bq);
            // w_xx^i w_xy^j: (-am^2 s_m s_n)(ap bq c_p c_q); w_xy^i w_xx^j likewise.
            let xxi_xyj = -am * am * ap * bq * sc(m, p, a) * sc(n, q, b);
            let xyi_xxj = -ap * ap * am * bn * sc(p, m, a) * sc(q, n, b);
            let yyi_xyj = -bn * bn * ap * bq * sc(m, p, a) * sc(n, q, b);
            let xyi_yyj = -bq * bq * am * bn * sc(p, m, a) * sc(q, n, b);
            v += 2.0 * d[(0, 2)] * (xxi_xyj + xyi_xxj) + 2.0 * d[(1, 2)] * (yyi_xyj + xyi_yyj);
            k[(i, j)] = v;
        }
    }
    let mass = lam.mass_per_area * a * b / 4.0;
    let eig = nalgebra::SymmetricEigen::new((&k + k.transpose()) * (0.5 / mass));
    let mut f: Vec<f64> = eig
        .eigenvalues
        .iter()
        .map(|w2| w2.sqrt() / (2.0 * PI))
        .collect();
    f.sort_by(f64::total_cmp);
    f
}

/// Composite 4-point Gauss-Legendre rule on [0, l] with `panels` panels.
pub(crate) fn gauss(l: f64, panels: usize) -> Vec<(f64, f64)> {
    let (p, w) = (
        [
            -0.861_136_311_594_052_6,
            -0.339_981_043_584_856_3,
            0.339_981_043_584_856_3,
            0.861_136_311_594_052_6,
        ],
        [
            0.347_854_845_137_453_9,
            0.652_145_154_862_546_1,
            0.652_145_154_862_546_1,
            0.347_854_845_137_453_9,
        ],
    );
    let h = l / panels as f64;
    (0..panels)
        .flat_map(|k| (0..4).map(move |i| ((k as f64 + 0.5 + 0.5 * p[i]) * h, 0.5 * h * w[i])))
        .collect()
}

/// Rayleigh-Ritz for the fundamental frequency (rad/s) of a simply supported plate with
/// immovable edges and bending-stretching coupling, written here: w in sin(m pi x/a)
/// sin(n pi y/b), u and v in sin(i pi x/a) sin(j pi y/b) (zero on every edge), the in-plane
/// terms condensed out (no in-plane inertia). `coupled = false` drops B.
pub(crate) fn ritz_fundamental(
    c: &Case,
    bending_terms: usize,
    inplane_terms: usize,
    coupled: bool,
) -> f64 {
    let lam = bare_laminate(c).unwrap();
    let (a, b) = (c.plate.a, c.plate.b);
    let bm = if coupled {
        lam.b
    } else {
        nalgebra::Matrix3::zeros()
    };
    let (nw, nu) = (
        bending_terms * bending_terms,
        2 * inplane_terms * inplane_terms,
    );
    let mut kww = DMatrix::<f64>::zeros(nw, nw);
    let mut kwu = DMatrix::<f64>::zeros(nw, nu);
    let mut kuu = DMatrix::<f64>::zeros(nu, nu);
    let (gx, gy) = (gauss(a, 24), gauss(b, 24));
    let mut kappa = vec![nalgebra::Vector3::zeros(); nw];
    let mut eps = vec![nalgebra::Vector3::zeros(); nu];
    for &(x, wx) in &gx {
        for &(y, wy) in &gy {
            let weight = wx * wy;
            for m in 0..bending_terms {
                for n in 0..bending_terms {
                    let (p, q) = ((m + 1) as f64 * PI / a, (n + 1) as f64 * PI / b);
                    let (sx, cx, sy, cy) =
                        ((p * x).sin(), (p * x).cos(), (q * y).sin(), (q * y).cos());
                    // kappa = (-w_xx, -w_yy, -2 w_xy)
                    kappa[m * bending_terms + n] = nalgebra::Vector3::new(
                        p * p * sx * sy,
                        q * q * sx * sy,
                        -2.0 * p * q * cx * cy,
                    );
                }
            }
            for i in 0..inplane_terms {
                for j in 0..inplane_terms {
                    let (p, q) = ((i + 1) as f64 * PI / a, (j + 1) as f64 * PI / b);
                    let (sx, cx, sy, cy) =
                        ((p * x).sin(), (p * x).cos(), (q * y).sin(), (q * y).cos());
                    let k = i * inplane_terms + j;
                    // u term: (u_x, 0, u_y); v term: (0, v_y, v_x)
                    eps[k] = nalgebra::Vector3::new(p * cx * sy, 0.0, q * sx * cy);
                    eps[inplane_terms * inplane_terms + k] =
                        nalgebra::Vector3::new(0.0, q * sx * cy, p * cx * sy);
                }
            }
            for r in 0..nw {
                let dk = lam.d * kappa[r];
                let bk = bm.transpose() * kappa[r];
                for s in 0..nw {
                    kww[(r, s)] += weight * dk.dot(&kappa[s]);
                }
                for s in 0..nu {
                    kwu[(r, s)] += weight * bk.dot(&eps[s]);
                }
            }
            for r in 0..nu {
                let ae = lam.a * eps[r];
                for s in 0..nu {
                    kuu[(r, s)] += weight * ae.dot(&eps[s]);
                }
            }
        }
    }
    let kuw: DMatrix<f64> = kuu.clone().lu().solve(&kwu.transpose()).unwrap();
    let condensed: DMatrix<f64> = &kww - &kwu * kuw;
    let mass = lam.mass_per_area * a * b / 4.0;
    let k = (&condensed + condensed.transpose()) * (0.5 / mass);
    let lowest = k
        .symmetric_eigen()
        .eigenvalues
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);
    lowest.sqrt()
}
