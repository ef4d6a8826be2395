//! What the 3-D view shows, computed on the CPU from the modal state: the deflected surface
//! sampled from the finite-element shape functions on a grid finer than the mesh, its normals,
//! the PZT coverage, the mesh lines and the flow arrow. World units: x/a, y/a, and z = w/a
//! times the exaggeration.

pub mod colormap;

use nalgebra::{Matrix4, Point3, Vector3};
use serde::{Deserialize, Serialize};

use panel_flutter_core::modal::ModalModel;
use panel_flutter_core::model::PanelModel;

#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub struct SurfaceVertex {
    pub position: [f32; 3],
    pub normal: [f32; 3],
    pub w_over_h: f32,
    pub pzt: f32,
    /// The diverging map's colour of w/h here, linear RGB (interpolated across the triangle:
    /// the map is looked up once a vertex, not once a pixel).
    pub colour: [f32; 3],
}

#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub struct LineVertex {
    pub position: [f32; 3],
    pub colour: [f32; 4],
}

#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub struct Uniforms {
    pub world_to_clip: [[f32; 4]; 4],
    pub light: [f32; 4],
    pub params: [f32; 4],
    /// x: contour spacing in w/h (0: no contours), y: contour strength.
    pub contours: [f32; 4],
}

/// An orbit camera around the panel centre.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OrbitCamera {
    /// Azimuth about the vertical, radians (0 looks along +y).
    pub yaw: f32,
    /// Elevation above the plate, radians.
    pub pitch: f32,
    /// Distance from the panel centre in units of a.
    pub distance: f32,
}

impl Default for OrbitCamera {
    fn default() -> Self {
        OrbitCamera {
            yaw: -0.55,
            pitch: 0.6,
            distance: 1.45,
        }
    }
}

impl OrbitCamera {
    pub fn orbit(&mut self, d_yaw: f32, d_pitch: f32) {
        self.yaw += d_yaw;
        self.pitch = (self.pitch + d_pitch).clamp(-1.5, 1.5);
    }

    pub fn zoom(&mut self, factor: f32) {
        self.distance = (self.distance * factor).clamp(0.3, 10.0);
    }

    /// Clip coordinates from world coordinates for a viewport of the given aspect ratio.
    pub fn clip_from_world(&self, centre: [f32; 3], aspect: f32) -> Matrix4<f32> {
        let target = Point3::new(centre[0], centre[1], centre[2]);
        let eye = target
            + Vector3::new(
                self.distance * self.pitch.cos() * self.yaw.sin(),
                -self.distance * self.pitch.cos() * self.yaw.cos(),
                self.distance * self.pitch.sin(),
            );
        let view_from_world = Matrix4::look_at_rh(&eye, &target, &Vector3::z());
        // wgpu clip space: depth in [0, 1].
        let (near, far) = (0.02f32, 50.0f32);
        let f = 1.0 / (0.5 * 45f32.to_radians()).tan();
        let clip_from_view = Matrix4::new(
            f / aspect.max(1e-3),
            0.0,
            0.0,
            0.0,
            0.0,
            f,
            0.0,
            0.0,
            0.0,
            0.0,
            far / (near - far),
            near * far / (near - far),
            0.0,
            0.0,
            -1.0,
            0.0,
        );
        clip_from_view * view_from_world
    }

    /// The same view direction at the distance where `points` (world) fill the view: the
    /// outermost one at `fill` of the half-width or half-height, whichever binds.
    pub fn framed(&self, centre: [f32; 3], points: &[[f32; 3]], aspect: f32, fill: f32) -> Self {
        let fits = |distance: f32| {
            let camera = OrbitCamera { distance, ..*self };
            let m = camera.clip_from_world(centre, aspect);
            points.iter().all(|p| {
                let c = m * nalgebra::Vector4::new(p[0], p[1], p[2], 1.0);
                c.w > 0.0 && c.x.abs() <= fill * c.w && c.y.abs() <= fill * c.w
            })
        };
        let (mut near, mut far) = (0.3f32, 10.0f32);
        if !fits(far) {
            return OrbitCamera {
                distance: far,
                ..*self
            };
        }
        for _ in 0..40 {
            let mid = 0.5 * (near + far);
            if fits(mid) {
                far = mid;
            } else {
                near = mid;
            }
        }
        OrbitCamera {
            distance: far,
            ..*self
        }
    }
}

/// How the scene is drawn (the app's view settings).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ViewSettings {
    /// Multiplier on the true deflection.
    pub exaggeration: f32,
    pub show_mesh: bool,
    /// |w/h| shown at full colour.
    pub colour_range: f32,
    /// Contour lines of w/h every `contour_spacing`.
    pub contours: bool,
    pub contour_spacing: f32,
    /// 4x multisampling (anti-aliased edges) where the adapter supports it.
    pub multisampling: bool,
    /// The same on a software rasteriser (no graphics card), where it is off unless asked
    /// for: there it cost about a sixth of the default view's frame (the process's CPU time
    /// per frame, lavapipe at 1280 x 800, 2026-12-21).
    pub multisampling_in_software: bool,
    /// On a software rasteriser, switch egui's anti-aliasing of lines and shapes off: a
    /// quarter of the frame time saved, at the price of jagged, broken steep plot lines.
    pub plain_lines_in_software: bool,
}

impl Default for ViewSettings {
    fn default() -> Self {
        ViewSettings {
            exaggeration: 30.0,
            show_mesh: true,
            colour_range: 1.5,
            contours: false,
            contour_spacing: 0.25,
            multisampling: true,
            multisampling_in_software: false,
            plain_lines_in_software: false,
        }
    }
}

/// Points the camera frames: the panel's corners (a simply supported edge does not move),
/// interior points at +-`z` (world units: the deflection the view should hold) and the flow
/// arrow.
pub fn framing_points(sampler: &SurfaceSampler, z: f32) -> Vec<[f32; 3]> {
    let b = sampler.b_over_a;
    let mut points = vec![
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [0.0, b, 0.0],
        [1.0, b, 0.0],
    ];
    for x in [0.25, 0.5, 0.75] {
        for y in [0.25 * b, 0.5 * b, 0.75 * b] {
            points.push([x, y, z]);
            points.push([x, y, -z]);
        }
    }
    points.push([ARROW_START, 0.5 * b, 0.0]);
    points
}

/// The surface as it is drawn and the flow arrow: what an offscreen picture frames.
pub fn geometry_points(geometry: &SceneGeometry) -> Vec<[f32; 3]> {
    geometry
        .vertices
        .iter()
        .step_by(7)
        .map(|v| v.position)
        .chain(geometry.lines.iter().map(|l| l.position))
        .collect()
}

/// The flow arrow starts this far upstream of the leading edge (x/a).
const ARROW_START: f32 = -0.32;

/// Mode shapes sampled on a fine grid, so that a frame costs one small matrix-vector product.
#[derive(Debug, Clone)]
pub struct SurfaceSampler {
    pub columns: usize,
    pub rows: usize,
    /// Grid coordinates x/a and y/a.
    pub xs: Vec<f32>,
    pub ys: Vec<f32>,
    /// w/h per unit eta of each mode at each grid point (row-major over points).
    pub mode_values: Vec<Vec<f32>>,
    /// 1 where the grid point lies on a PZT-covered element.
    pub pzt: Vec<f32>,
    /// Grid points per element edge.
    pub per_element: usize,
    pub mesh: [usize; 2],
    pub h_over_a: f32,
    pub b_over_a: f32,
    /// Patch rectangles [x0, x1, y0, y1] over a, in whole elements.
    pub patches: Vec<[f32; 4]>,
    /// The actuator channel of each of `patches`.
    pub patch_channels: Vec<usize>,
    /// Observation point over a.
    pub observation: [f32; 2],
}

impl SurfaceSampler {
    /// Samples with at least `min_points` grid intervals along the longer side.
    pub fn new(model: &PanelModel, modal: &ModalModel, min_points: usize) -> SurfaceSampler {
        let mesh = &model.mesh;
        let per_element = min_points.div_ceil(mesh.nx.max(mesh.ny)).clamp(1, 8);
        let columns = mesh.nx * per_element + 1;
        let rows = mesh.ny * per_element + 1;
        let a = mesh.a;
        let xs: Vec<f32> = (0..columns)
            .map(|i| (i as f64 * mesh.a / (columns - 1) as f64 / a) as f32)
            .collect();
        let ys: Vec<f32> = (0..rows)
            .map(|j| (j as f64 * mesh.b / (rows - 1) as f64 / a) as f32)
            .collect();
        let mut mode_values = vec![Vec::with_capacity(columns * rows); modal.n];
        let mut pzt = Vec::with_capacity(columns * rows);
        for j in 0..rows {
            for i in 0..columns {
                let (x, y) = (xs[i] as f64 * a, ys[j] as f64 * a);
                for (m, shape) in modal.shapes.iter().enumerate() {
                    mode_values[m].push(model.deflection_at(shape, x, y) as f32);
                }
                let covered = [(-1e-9, -1e-9), (1e-9, -1e-9), (-1e-9, 1e-9), (1e-9, 1e-9)]
                    .iter()
                    .any(|(ox, oy)| {
                        let (e, _, _) = mesh.locate(x + ox * a, y + oy * a);
                        model.patched_elements[e]
                    });
                pzt.push(if covered { 1.0 } else { 0.0 });
            }
        }
        let case = &model.case;
        let covering: Vec<(usize, [f32; 4])> = if case.pzt.enabled {
            // The covered elements' bounding boxes per patch.
            case.pzt
                .patches
                .iter()
                .filter_map(|p| {
                    let cover: Vec<(f64, f64)> = (0..mesh.element_count())
                        .filter(|&e| model.patched_elements[e])
                        .map(|e| mesh.element_centre(e))
                        .filter(|(x, y)| *x > p.x0 && *x < p.x1 && *y > p.y0 && *y < p.y1)
                        .collect();
                    if cover.is_empty() {
                        return None;
                    }
                    let x0 = cover.iter().map(|c| c.0).fold(f64::MAX, f64::min) - 0.5 * mesh.dx;
                    let x1 = cover.iter().map(|c| c.0).fold(f64::MIN, f64::max) + 0.5 * mesh.dx;
                    let y0 = cover.iter().map(|c| c.1).fold(f64::MAX, f64::min) - 0.5 * mesh.dy;
                    let y1 = cover.iter().map(|c| c.1).fold(f64::MIN, f64::max) + 0.5 * mesh.dy;
                    Some((
                        p.channel,
                        [
                            (x0 / a) as f32,
                            (x1 / a) as f32,
                            (y0 / a) as f32,
                            (y1 / a) as f32,
                        ],
                    ))
                })
                .collect()
        } else {
            Vec::new()
        };
        let (patch_channels, patches) = covering.into_iter().unzip();
        SurfaceSampler {
            columns,
            rows,
            xs,
            ys,
            mode_values,
            pzt,
            per_element,
            mesh: [mesh.nx, mesh.ny],
            h_over_a: (case.plate.h / a) as f32,
            b_over_a: (mesh.b / a) as f32,
            patches,
            patch_channels,
            observation: [
                case.observation.x_over_a as f32,
                (case.observation.y_over_b * mesh.b / a) as f32,
            ],
        }
    }

    /// The modal state of mode `k` alone (of `n`), scaled so that its peak |w/h| on the grid
    /// is 1: what the mode-shape views draw.
    pub fn unit_mode(&self, k: usize, n: usize) -> Vec<f64> {
        let mut eta = vec![0.0; n];
        if k >= n {
            return eta;
        }
        eta[k] = 1.0;
        let peak = self
            .deflection(&eta)
            .iter()
            .fold(0.0f32, |m, v| m.max(v.abs()))
            .max(1e-9) as f64;
        eta[k] = 1.0 / peak;
        eta
    }

    /// w/h at every grid point for the modal coordinates eta.
    pub fn deflection(&self, eta: &[f64]) -> Vec<f32> {
        let mut w = vec![0.0f32; self.columns * self.rows];
        for (values, &e) in self.mode_values.iter().zip(eta) {
            let e = e as f32;
            for (wi, v) in w.iter_mut().zip(values) {
                *wi += e * v;
            }
        }
        w
    }

    pub fn centre(&self) -> [f32; 3] {
        [0.5, 0.5 * self.b_over_a, 0.0]
    }
}

/// Triangles, lines and uniforms of one frame.
#[derive(Debug, Clone, Default)]
pub struct SceneGeometry {
    pub vertices: Vec<SurfaceVertex>,
    pub indices: Vec<u32>,
    pub lines: Vec<LineVertex>,
}

const MESH_COLOUR: [f32; 4] = [0.15, 0.15, 0.18, 1.0];
const PATCH_COLOUR: [f32; 4] = [0.05, 0.35, 0.05, 1.0];
const FLOW_COLOUR: [f32; 4] = [0.10, 0.45, 0.95, 1.0];

/// The surface at deflection `w_over_h` (one value per grid point).
pub fn build_geometry(
    sampler: &SurfaceSampler,
    w_over_h: &[f32],
    view: &ViewSettings,
) -> SceneGeometry {
    let (nc, nr) = (sampler.columns, sampler.rows);
    let z_scale = sampler.h_over_a * view.exaggeration;
    let z = |i: usize, j: usize| w_over_h[j * nc + i] * z_scale;
    let lut = crate::colormap::Lut::shared();
    let range = view.colour_range.max(1e-6);
    let mut vertices = Vec::with_capacity(nc * nr);
    for j in 0..nr {
        for i in 0..nc {
            let (il, ir) = (i.saturating_sub(1), (i + 1).min(nc - 1));
            let (jd, ju) = (j.saturating_sub(1), (j + 1).min(nr - 1));
            let dzdx = (z(ir, j) - z(il, j)) / (sampler.xs[ir] - sampler.xs[il]);
            let dzdy = (z(i, ju) - z(i, jd)) / (sampler.ys[ju] - sampler.ys[jd]);
            let n = Vector3::new(-dzdx, -dzdy, 1.0).normalize();
            vertices.push(SurfaceVertex {
                position: [sampler.xs[i], sampler.ys[j], z(i, j)],
                normal: [n.x, n.y, n.z],
                w_over_h: w_over_h[j * nc + i],
                pzt: sampler.pzt[j * nc + i],
                colour: lut.linear(w_over_h[j * nc + i] / range),
            });
        }
    }
    let mut indices = Vec::with_capacity((nc - 1) * (nr - 1) * 6);
    for j in 0..nr - 1 {
        for i in 0..nc - 1 {
            let k = (j * nc + i) as u32;
            let nc32 = nc as u32;
            indices.extend_from_slice(&[k, k + 1, k + nc32 + 1, k, k + nc32 + 1, k + nc32]);
        }
    }
    let mut lines = Vec::new();
    let point = |i: usize, j: usize| [sampler.xs[i], sampler.ys[j], z(i, j)];
    let mut segment = |a: [f32; 3], b: [f32; 3], colour: [f32; 4]| {
        lines.push(LineVertex {
            position: a,
            colour,
        });
        lines.push(LineVertex {
            position: b,
            colour,
        });
    };
    // Grid lines from (i0, j0) to (i1, j1) along the surface, one grid interval at a time.
    let along = |i0: usize,
                 j0: usize,
                 i1: usize,
                 j1: usize,
                 colour: [f32; 4],
                 segment: &mut dyn FnMut([f32; 3], [f32; 3], [f32; 4])| {
        if j0 == j1 {
            for i in i0..i1 {
                segment(point(i, j0), point(i + 1, j0), colour);
            }
        } else {
            for j in j0..j1 {
                segment(point(i0, j), point(i0, j + 1), colour);
            }
        }
    };
    if view.show_mesh {
        let step = sampler.per_element;
        for j in (0..nr).step_by(step) {
            along(0, j, nc - 1, j, MESH_COLOUR, &mut segment);
        }
        for i in (0..nc).step_by(step) {
            along(i, 0, i, nr - 1, MESH_COLOUR, &mut segment);
        }
    }
    // Patch outlines follow the surface along the grid.
    let index_of = |v: f32, coords: &[f32]| {
        coords
            .iter()
            .enumerate()
            .min_by(|a, b| (a.1 - v).abs().total_cmp(&(b.1 - v).abs()))
            .map(|(k, _)| k)
            .unwrap_or(0)
    };
    for p in &sampler.patches {
        let (i0, i1) = (index_of(p[0], &sampler.xs), index_of(p[1], &sampler.xs));
        let (j0, j1) = (index_of(p[2], &sampler.ys), index_of(p[3], &sampler.ys));
        along(i0, j0, i1, j0, PATCH_COLOUR, &mut segment);
        along(i0, j1, i1, j1, PATCH_COLOUR, &mut segment);
        along(i0, j0, i0, j1, PATCH_COLOUR, &mut segment);
        along(i1, j0, i1, j1, PATCH_COLOUR, &mut segment);
    }
    // Flow arrow upstream of the leading edge, along +x.
    let yc = 0.5 * sampler.b_over_a;
    let arrow = [
        ([ARROW_START, yc, 0.0], [-0.06, yc, 0.0]),
        ([-0.06, yc, 0.0], [-0.12, yc + 0.04, 0.0]),
        ([-0.06, yc, 0.0], [-0.12, yc - 0.04, 0.0]),
    ];
    for (a, b) in arrow {
        segment(a, b, FLOW_COLOUR);
    }
    SceneGeometry {
        vertices,
        indices,
        lines,
    }
}

/// Uniforms for a camera, viewport aspect and actuator state.
pub fn uniforms(
    sampler: &SurfaceSampler,
    camera: &OrbitCamera,
    view: &ViewSettings,
    aspect: f32,
    voltage_fraction: f32,
) -> Uniforms {
    let m = camera.clip_from_world(sampler.centre(), aspect);
    let mut world_to_clip = [[0.0f32; 4]; 4];
    for c in 0..4 {
        for r in 0..4 {
            world_to_clip[c][r] = m[(r, c)];
        }
    }
    Uniforms {
        world_to_clip,
        light: [0.3, -0.5, 0.8, 0.35],
        params: [
            view.colour_range,
            voltage_fraction.clamp(-1.0, 1.0),
            0.65,
            0.0,
        ],
        contours: [
            if view.contours {
                view.contour_spacing.max(0.0)
            } else {
                0.0
            },
            0.45,
            0.0,
            0.0,
        ],
    }
}

/// The diverging map of the shader (Moreland's cool to warm: -1 blue, 0 near white, +1 red),
/// sRGB, for legends and exports.
pub fn diverging_colour(t: f32) -> [f32; 3] {
    crate::colormap::Lut::shared().srgb(t)
}
