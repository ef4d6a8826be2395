//! Finite elements of the plate: a structured mesh of rectangles, Bogner-Fox-Schmit bending
//! shape functions (w, w_x, w_y, w_xy per node), bilinear in-plane shape functions (u, v), Gauss
//! quadrature, the boundary conditions and the banded assembly.

pub mod banded;
pub mod eigen;

use crate::case::EdgeSupport;
use banded::SymBanded;

/// Bending dofs per node: w, w_x, w_y, w_xy.
pub const BENDING_DOFS_PER_NODE: usize = 4;
/// In-plane dofs per node: u, v.
pub const INPLANE_DOFS_PER_NODE: usize = 2;
/// Bending dofs per element.
pub const NB: usize = 16;
/// In-plane dofs per element.
pub const NM: usize = 8;

/// Gauss-Legendre points and weights on [0, 1].
pub fn gauss_1d(order: usize) -> Vec<(f64, f64)> {
    let (x, w): (&[f64], &[f64]) = match order {
        2 => (
            &[-0.577_350_269_189_625_8, 0.577_350_269_189_625_8],
            &[1.0, 1.0],
        ),
        3 => (
            &[-0.774_596_669_241_483_4, 0.0, 0.774_596_669_241_483_4],
            &[
                0.555_555_555_555_555_6,
                0.888_888_888_888_889,
                0.555_555_555_555_555_6,
            ],
        ),
        4 => (
            &[
                -0.861_136_311_594_052_6,
                -0.339_981_043_584_856_3,
                0.339_981_043_584_856_3,
                0.861_136_311_594_052_6,
            ],
            &[
                0.347_854_845_137_453_9,
                0.652_145_154_862_546_1,
                0.652_145_154_862_546_1,
                0.347_854_845_137_453_9,
            ],
        ),
        5 => (
            &[
                -0.906_179_845_938_664,
                -0.538_469_310_105_683,
                0.0,
                0.538_469_310_105_683,
                0.906_179_845_938_664,
            ],
            &[
                0.236_926_885_056_189_1,
                0.478_628_670_499_366_5,
                0.568_888_888_888_888_9,
                0.478_628_670_499_366_5,
                0.236_926_885_056_189_1,
            ],
        ),
        _ => (
            &[
                -0.932_469_514_203_152,
                -0.661_209_386_466_264_5,
                -0.238_619_186_083_196_9,
                0.238_619_186_083_196_9,
                0.661_209_386_466_264_5,
                0.932_469_514_203_152,
            ],
            &[
                0.171_324_492_379_170_3,
                0.360_761_573_048_138_6,
                0.467_913_934_572_691,
                0.467_913_934_572_691,
                0.360_761_573_048_138_6,
                0.171_324_492_379_170_3,
            ],
        ),
    };
    x.iter()
        .zip(w)
        .map(|(&xi, &wi)| (0.5 * (xi + 1.0), 0.5 * wi))
        .collect()
}

/// 1-D Hermite cubics on an element of length `l` at local coordinate `s` in [0, 1]:
/// [value at 0, slope at 0, value at 1, slope at 1], with first and second x-derivatives.
fn hermite(s: f64, l: f64) -> ([f64; 4], [f64; 4], [f64; 4]) {
    let s2 = s * s;
    let s3 = s2 * s;
    let h = [
        1.0 - 3.0 * s2 + 2.0 * s3,
        l * (s - 2.0 * s2 + s3),
        3.0 * s2 - 2.0 * s3,
        l * (s3 - s2),
    ];
    let d = [
        (-6.0 * s + 6.0 * s2) / l,
        1.0 - 4.0 * s + 3.0 * s2,
        (6.0 * s - 6.0 * s2) / l,
        3.0 * s2 - 2.0 * s,
    ];
    let dd = [
        (-6.0 + 12.0 * s) / (l * l),
        (-4.0 + 6.0 * s) / l,
        (6.0 - 12.0 * s) / (l * l),
        (6.0 * s - 2.0) / l,
    ];
    (h, d, dd)
}

/// Shape functions of one element at one point, with the derivatives the strains need.
#[derive(Debug, Clone, Copy)]
pub struct Shape {
    pub n: [f64; NB],
    pub nx: [f64; NB],
    pub ny: [f64; NB],
    pub nxx: [f64; NB],
    pub nyy: [f64; NB],
    pub nxy: [f64; NB],
    /// Bilinear in-plane functions and their derivatives (one per node).
    pub m: [f64; 4],
    pub mx: [f64; 4],
    pub my: [f64; 4],
}

impl Shape {
    /// At local coordinates (s, t) in [0, 1]^2 of an element of size dx x dy. Local node l sits
    /// at (l % 2, l / 2); its dofs are 4 l + [w, w_x, w_y, w_xy].
    pub fn at(s: f64, t: f64, dx: f64, dy: f64) -> Shape {
        let (hx, dhx, ddhx) = hermite(s, dx);
        let (hy, dhy, ddhy) = hermite(t, dy);
        let mut sh = Shape {
            n: [0.0; NB],
            nx: [0.0; NB],
            ny: [0.0; NB],
            nxx: [0.0; NB],
            nyy: [0.0; NB],
            nxy: [0.0; NB],
            m: [0.0; 4],
            mx: [0.0; 4],
            my: [0.0; 4],
        };
        for l in 0..4 {
            let (i, j) = (l % 2, l / 2);
            for k in 0..4 {
                let ix = 2 * i + (k & 1);
                let iy = 2 * j + (k >> 1);
                let d = 4 * l + k;
                sh.n[d] = hx[ix] * hy[iy];
                sh.nx[d] = dhx[ix] * hy[iy];
                sh.ny[d] = hx[ix] * dhy[iy];
                sh.nxx[d] = ddhx[ix] * hy[iy];
                sh.nyy[d] = hx[ix] * ddhy[iy];
                sh.nxy[d] = dhx[ix] * dhy[iy];
            }
            let (fx, gx) = if i == 0 {
                (1.0 - s, -1.0 / dx)
            } else {
                (s, 1.0 / dx)
            };
            let (fy, gy) = if j == 0 {
                (1.0 - t, -1.0 / dy)
            } else {
                (t, 1.0 / dy)
            };
            sh.m[l] = fx * fy;
            sh.mx[l] = gx * fy;
            sh.my[l] = fx * gy;
        }
        sh
    }
}

/// A quadrature point of the reference element: its weight (times the element area), its local
/// coordinates and the shape functions there.
#[derive(Debug, Clone)]
pub struct QuadPoint {
    pub weight: f64,
    pub s: f64,
    pub t: f64,
    pub shape: Shape,
}

/// A structured nx x ny mesh of equal rectangles over [0, a] x [0, b].
#[derive(Debug, Clone)]
pub struct Mesh {
    pub nx: usize,
    pub ny: usize,
    pub a: f64,
    pub b: f64,
    pub dx: f64,
    pub dy: f64,
    /// Nodes numbered along the shorter side first, so the band stays narrow.
    y_fastest: bool,
}

impl Mesh {
    pub fn new(nx: usize, ny: usize, a: f64, b: f64) -> Mesh {
        Mesh {
            nx,
            ny,
            a,
            b,
            dx: a / nx as f64,
            dy: b / ny as f64,
            y_fastest: ny <= nx,
        }
    }

    pub fn node_count(&self) -> usize {
        (self.nx + 1) * (self.ny + 1)
    }

    pub fn element_count(&self) -> usize {
        self.nx * self.ny
    }

    pub fn node_id(&self, ix: usize, iy: usize) -> usize {
        if self.y_fastest {
            ix * (self.ny + 1) + iy
        } else {
            iy * (self.nx + 1) + ix
        }
    }

    /// Element e = ex * ny + ey covers [ex dx, (ex+1) dx] x [ey dy, (ey+1) dy].
    pub fn element_origin(&self, e: usize) -> (usize, usize) {
        (e / self.ny, e % self.ny)
    }

    pub fn element_nodes(&self, e: usize) -> [usize; 4] {
        let (ex, ey) = self.element_origin(e);
        [
            self.node_id(ex, ey),
            self.node_id(ex + 1, ey),
            self.node_id(ex, ey + 1),
            self.node_id(ex + 1, ey + 1),
        ]
    }

    pub fn element_centre(&self, e: usize) -> (f64, f64) {
        let (ex, ey) = self.element_origin(e);
        ((ex as f64 + 0.5) * self.dx, (ey as f64 + 0.5) * self.dy)
    }

    /// Element and local coordinates of a point of the plate (clamped onto the plate).
    pub fn locate(&self, x: f64, y: f64) -> (usize, f64, f64) {
        let fx = (x / self.dx).clamp(0.0, self.nx as f64);
        let fy = (y / self.dy).clamp(0.0, self.ny as f64);
        let ex = (fx.floor() as usize).min(self.nx - 1);
        let ey = (fy.floor() as usize).min(self.ny - 1);
        (ex * self.ny + ey, fx - ex as f64, fy - ey as f64)
    }

    /// Global bending dofs of an element, in local order.
    pub fn bending_dofs(&self, e: usize) -> [usize; NB] {
        let nodes = self.element_nodes(e);
        let mut d = [0; NB];
        for l in 0..4 {
            for k in 0..4 {
                d[4 * l + k] = BENDING_DOFS_PER_NODE * nodes[l] + k;
            }
        }
        d
    }

    pub fn inplane_dofs(&self, e: usize) -> [usize; NM] {
        let nodes = self.element_nodes(e);
        let mut d = [0; NM];
        for l in 0..4 {
            for c in 0..2 {
                d[2 * l + c] = INPLANE_DOFS_PER_NODE * nodes[l] + c;
            }
        }
        d
    }

    pub fn quadrature(&self, order: usize) -> Vec<QuadPoint> {
        let g = gauss_1d(order);
        let area = self.dx * self.dy;
        let mut pts = Vec::with_capacity(g.len() * g.len());
        for &(t, wt) in &g {
            for &(s, ws) in &g {
                pts.push(QuadPoint {
                    weight: ws * wt * area,
                    s,
                    t,
                    shape: Shape::at(s, t, self.dx, self.dy),
                });
            }
        }
        pts
    }

    fn on_x_edge(&self, ix: usize) -> bool {
        ix == 0 || ix == self.nx
    }

    fn on_y_edge(&self, iy: usize) -> bool {
        iy == 0 || iy == self.ny
    }

    /// Which bending dofs the edges fix.
    pub fn bending_constraints(&self, support: EdgeSupport) -> Vec<bool> {
        let mut fixed = vec![false; self.node_count() * BENDING_DOFS_PER_NODE];
        for ix in 0..=self.nx {
            for iy in 0..=self.ny {
                let base = BENDING_DOFS_PER_NODE * self.node_id(ix, iy);
                let (xe, ye) = (self.on_x_edge(ix), self.on_y_edge(iy));
                match support {
                    EdgeSupport::SimplySupported => {
                        if xe {
                            fixed[base] = true; // w
                            fixed[base + 2] = true; // w_y along the edge
                        }
                        if ye {
                            fixed[base] = true;
                            fixed[base + 1] = true; // w_x along the edge
                        }
                    }
                    EdgeSupport::Clamped => {
                        if xe || ye {
                            fixed[base..base + 4].iter_mut().for_each(|f| *f = true);
                        }
                    }
                }
            }
        }
        fixed
    }

    /// Immovable edges: u = v = 0 on every edge node.
    pub fn inplane_constraints(&self) -> Vec<bool> {
        let mut fixed = vec![false; self.node_count() * INPLANE_DOFS_PER_NODE];
        for ix in 0..=self.nx {
            for iy in 0..=self.ny {
                if self.on_x_edge(ix) || self.on_y_edge(iy) {
                    let base = INPLANE_DOFS_PER_NODE * self.node_id(ix, iy);
                    fixed[base] = true;
                    fixed[base + 1] = true;
                }
            }
        }
        fixed
    }
}

/// Numbering of the unconstrained dofs, in the order of the full dofs (which keeps the band).
#[derive(Debug, Clone)]
pub struct DofMap {
    pub full_to_free: Vec<Option<usize>>,
    pub free_count: usize,
}

impl DofMap {
    pub fn new(fixed: &[bool]) -> DofMap {
        let mut next = 0;
        let full_to_free = fixed
            .iter()
            .map(|&f| {
                if f {
                    None
                } else {
                    next += 1;
                    Some(next - 1)
                }
            })
            .collect();
        DofMap {
            full_to_free,
            free_count: next,
        }
    }

    pub fn full_count(&self) -> usize {
        self.full_to_free.len()
    }

    /// Widest band any element produces among its free dofs.
    pub fn bandwidth<const N: usize>(
        &self,
        element_dofs: impl Iterator<Item = [usize; N]>,
    ) -> usize {
        let mut bw = 0;
        for dofs in element_dofs {
            let free: Vec<usize> = dofs.iter().filter_map(|&d| self.full_to_free[d]).collect();
            if let (Some(lo), Some(hi)) = (free.iter().min(), free.iter().max()) {
                bw = bw.max(hi - lo);
            }
        }
        bw
    }

    pub fn to_full(&self, free: &[f64]) -> Vec<f64> {
        self.full_to_free
            .iter()
            .map(|f| f.map_or(0.0, |i| free[i]))
            .collect()
    }

    pub fn to_free(&self, full: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; self.free_count];
        for (d, f) in self.full_to_free.iter().enumerate() {
            if let Some(i) = f {
                out[*i] = full[d];
            }
        }
        out
    }
}

/// Adds element matrices into a banded global matrix over the free dofs.
pub fn assemble<const N: usize>(
    map: &DofMap,
    bandwidth: usize,
    elements: impl Iterator<Item = ([usize; N], [[f64; N]; N])>,
) -> SymBanded {
    let mut global = SymBanded::zeros(map.free_count, bandwidth);
    for (dofs, ke) in elements {
        for i in 0..N {
            let Some(gi) = map.full_to_free[dofs[i]] else {
                continue;
            };
            for j in 0..=i {
                let Some(gj) = map.full_to_free[dofs[j]] else {
                    continue;
                };
                // Symmetric element matrices: the lower triangle stands for both halves.
                global.add(gi, gj, ke[i][j]);
            }
        }
    }
    global
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bfs_functions_reproduce_a_cubic_field_exactly() {
        // w = x^3 y^3 + 2 x y lies in the bicubic span: nodal values give it everywhere.
        let (dx, dy) = (0.3, 0.2);
        let f = |x: f64, y: f64| {
            (
                x.powi(3) * y.powi(3) + 2.0 * x * y,
                3.0 * x * x * y.powi(3) + 2.0 * y,
                3.0 * x.powi(3) * y * y + 2.0 * x,
                9.0 * x * x * y * y + 2.0,
            )
        };
        let mut nodal = [0.0; NB];
        for l in 0..4 {
            let (x, y) = ((l % 2) as f64 * dx, (l / 2) as f64 * dy);
            let (w, wx, wy, wxy) = f(x, y);
            nodal[4 * l..4 * l + 4].copy_from_slice(&[w, wx, wy, wxy]);
        }
        for &(s, t) in &[(0.3, 0.7), (0.5, 0.5), (0.9, 0.1)] {
            let sh = Shape::at(s, t, dx, dy);
            let (x, y) = (s * dx, t * dy);
            let w: f64 = (0..NB).map(|d| sh.n[d] * nodal[d]).sum();
            let wxx: f64 = (0..NB).map(|d| sh.nxx[d] * nodal[d]).sum();
            let wxy: f64 = (0..NB).map(|d| sh.nxy[d] * nodal[d]).sum();
            assert!((w - f(x, y).0).abs() < 1e-12);
            assert!((wxx - 6.0 * x * y.powi(3)).abs() < 1e-10);
            assert!((wxy - f(x, y).3).abs() < 1e-10);
        }
    }

    #[test]
    fn shape_functions_partition_unity_and_rigid_modes() {
        let sh = Shape::at(0.37, 0.81, 0.1, 0.05);
        let sum_w: f64 = (0..4).map(|l| sh.n[4 * l]).sum();
        let sum_m: f64 = sh.m.iter().sum();
        assert!((sum_w - 1.0).abs() < 1e-14 && (sum_m - 1.0).abs() < 1e-14);
        // Rigid translation w = 1 has no slope or curvature.
        let slope: f64 = (0..4).map(|l| sh.nx[4 * l]).sum();
        let curv: f64 = (0..4).map(|l| sh.nxx[4 * l] + sh.nxy[4 * l]).sum();
        assert!(slope.abs() < 1e-12 && curv.abs() < 1e-10);
    }

    #[test]
    fn gauss_rules_integrate_polynomials_exactly() {
        for order in 2..=6 {
            let g = gauss_1d(order);
            let p = 2 * order - 1;
            let integral: f64 = g.iter().map(|(x, w)| w * x.powi(p as i32)).sum();
            assert!(
                (integral - 1.0 / (p as f64 + 1.0)).abs() < 1e-14,
                "order {order}"
            );
        }
    }
}
