//! The 3-D panel drawn with egui's own painter: the scene's triangles projected on the CPU,
//! lit per vertex as the wgpu shader (`shaders/panel.wgsl`) lights them per pixel, and painted
//! far to near (no depth buffer), then its lines on top. The browser build draws the view this
//! way (it has no wgpu: WebGL through egui's glow painter, 0.63 MB less wasm gzipped), and so
//! does a desktop without a wgpu renderer.

use eframe::egui;
use panel_flutter_scene::{SceneGeometry, Uniforms};

const CERAMIC: [f32; 3] = [0.45, 0.55, 0.45];
const DRIVEN_POSITIVE: [f32; 3] = [1.0, 0.55, 0.05];
const DRIVEN_NEGATIVE: [f32; 3] = [0.55, 0.25, 0.85];

fn mix(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    std::array::from_fn(|k| a[k] + (b[k] - a[k]) * t)
}

fn linear_colour([r, g, b]: [f32; 3]) -> egui::Color32 {
    egui::Rgba::from_rgb(r, g, b).into()
}

/// A point's clip coordinates (x, y, z, w) under the column-major `world_to_clip`.
fn clip(m: &[[f32; 4]; 4], p: [f32; 3]) -> [f32; 4] {
    std::array::from_fn(|r| m[0][r] * p[0] + m[1][r] * p[1] + m[2][r] * p[2] + m[3][r])
}

/// Screen position of clip coordinates in `rect` (None behind the camera).
fn screen(rect: egui::Rect, [x, y, _, w]: [f32; 4]) -> Option<egui::Pos2> {
    (w > 1e-6).then(|| {
        egui::pos2(
            rect.left() + 0.5 * (x / w + 1.0) * rect.width(),
            rect.top() + 0.5 * (1.0 - y / w) * rect.height(),
        )
    })
}

/// The shapes that draw `geometry` with `u` into `rect`: the background, the surface as one
/// mesh, its contour lines (`u.contours`) and the scene's lines. `from_below`: the camera is
/// under the plate (a negative pitch), whose lower side the shader lights (it flips the normals
/// of back faces).
pub fn panel_shapes(
    geometry: &SceneGeometry,
    u: &Uniforms,
    rect: egui::Rect,
    from_below: bool,
) -> Vec<egui::Shape> {
    let m = &u.world_to_clip;
    let light = {
        let [x, y, z, _] = u.light;
        let norm = (x * x + y * y + z * z).sqrt().max(1e-6);
        [x / norm, y / norm, z / norm]
    };
    let ambient = u.light[3];
    let volts = u.params[1];
    let driven = if volts >= 0.0 {
        DRIVEN_POSITIVE
    } else {
        DRIVEN_NEGATIVE
    };
    let pzt_colour = mix(CERAMIC, driven, volts.abs().clamp(0.0, 1.0));
    let mut mesh = egui::Mesh::default();
    let mut depth = Vec::with_capacity(geometry.vertices.len());
    let mut visible = Vec::with_capacity(geometry.vertices.len());
    for v in &geometry.vertices {
        let c = clip(m, v.position);
        let pos = screen(rect, c);
        visible.push(pos.is_some());
        depth.push(c[3]);
        let [nx, ny, nz] = v.normal;
        let norm = (nx * nx + ny * ny + nz * nz).sqrt().max(1e-6);
        let facing = if from_below { -norm } else { norm };
        let lambert = ((nx * light[0] + ny * light[1] + nz * light[2]) / facing).max(0.0);
        let shade = ambient + (1.0 - ambient) * lambert;
        let base = mix(v.colour, pzt_colour, v.pzt * u.params[2]);
        mesh.vertices.push(egui::epaint::Vertex {
            pos: pos.unwrap_or(rect.center()),
            uv: egui::epaint::WHITE_UV,
            color: linear_colour(base.map(|c| c * shade)),
        });
    }
    // Far to near by the triangle's mean distance (clip w): the nearer surface paints over.
    let mut order: Vec<(f32, u32)> = geometry
        .indices
        .chunks_exact(3)
        .enumerate()
        .filter(|(_, t)| t.iter().all(|&k| visible[k as usize]))
        .map(|(n, t)| {
            let d = t.iter().map(|&k| depth[k as usize]).sum::<f32>();
            (d, n as u32)
        })
        .collect();
    order.sort_unstable_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    mesh.indices.reserve(3 * order.len());
    for (_, n) in order {
        let t = 3 * n as usize;
        mesh.indices.extend_from_slice(&geometry.indices[t..t + 3]);
    }
    let mut shapes = vec![egui::Shape::rect_filled(
        rect,
        0.0,
        linear_colour(panel_flutter_render::BACKGROUND_LINEAR),
    )];
    let contours = contour_lines(geometry, &mesh, u);
    shapes.push(egui::Shape::mesh(mesh));
    shapes.extend(contours);
    for pair in geometry.lines.chunks_exact(2) {
        let (a, b) = (
            screen(rect, clip(m, pair[0].position)),
            screen(rect, clip(m, pair[1].position)),
        );
        if let (Some(a), Some(b)) = (a, b) {
            let [r, g, bl, alpha] = pair[0].colour;
            let colour: egui::Color32 = egui::Rgba::from_rgba_unmultiplied(r, g, bl, alpha).into();
            shapes.push(egui::Shape::line_segment(
                [a, b],
                egui::Stroke::new(1.0, colour),
            ));
        }
    }
    shapes
}

/// Where w/h crosses a multiple of the contour spacing, a line across each triangle between
/// the crossings on its edges (the shader draws the same lines per pixel), in the shader's
/// line colour mixed into the surface's at the contour strength. Opaque, so that the ends of
/// neighbouring segments do not darken where they overlap. `mesh` holds the projected, lit
/// vertices.
fn contour_lines(geometry: &SceneGeometry, mesh: &egui::Mesh, u: &Uniforms) -> Vec<egui::Shape> {
    let [spacing, strength, ..] = u.contours;
    if spacing <= 0.0 {
        return Vec::new();
    }
    let dark = linear_colour([0.08, 0.08, 0.10]);
    let strength = strength.clamp(0.0, 1.0);
    let level = |k: u32| geometry.vertices[k as usize].w_over_h / spacing;
    let vertex = |k: u32| &mesh.vertices[k as usize];
    let mut shapes = Vec::new();
    for t in geometry.indices.chunks_exact(3) {
        let (lo, hi) = t
            .iter()
            .map(|&k| level(k))
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), v| {
                (lo.min(v), hi.max(v))
            });
        // (A triangle crossing thousands of levels is a diverged state: nothing to read.)
        if !(lo.is_finite() && hi.is_finite()) || hi - lo > 1000.0 {
            continue;
        }
        let mut n = lo.ceil();
        while n <= hi {
            // The crossing on each edge whose ends straddle level n, and the surface's
            // colour there.
            let mut ends = Vec::with_capacity(2);
            for (a, b) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])] {
                let (la, lb) = (level(a), level(b));
                if (la < n) != (lb < n) {
                    let s = (n - la) / (lb - la);
                    let (va, vb) = (vertex(a), vertex(b));
                    ends.push((
                        va.pos + (vb.pos - va.pos) * s,
                        va.color.lerp_to_gamma(vb.color, s),
                    ));
                }
            }
            if let [(p, cp), (q, cq)] = ends[..] {
                let colour = cp.lerp_to_gamma(cq, 0.5).lerp_to_gamma(dark, strength);
                shapes.push(egui::Shape::line_segment(
                    [p, q],
                    egui::Stroke::new(1.5, colour),
                ));
            }
            n += 1.0;
        }
    }
    shapes
}

#[cfg(test)]
mod tests {
    use super::*;
    use panel_flutter_scene::{LineVertex, SurfaceVertex};

    fn vertex(position: [f32; 3], colour: [f32; 3]) -> SurfaceVertex {
        SurfaceVertex {
            position,
            normal: [0.0, 0.0, 1.0],
            w_over_h: 0.0,
            pzt: 0.0,
            colour,
        }
    }

    /// The identity camera: clip = world, so the square [-1, 1]^2 fills the rect.
    fn identity_uniforms(ambient: f32) -> Uniforms {
        let mut world_to_clip = [[0.0f32; 4]; 4];
        for (k, column) in world_to_clip.iter_mut().enumerate() {
            column[k] = 1.0;
        }
        Uniforms {
            world_to_clip,
            light: [0.0, 0.0, 1.0, ambient],
            params: [1.0, 0.0, 0.65, 0.0],
            contours: [0.0; 4],
        }
    }

    #[test]
    fn the_projection_maps_clip_space_onto_the_rect_with_y_up() {
        let rect = egui::Rect::from_min_size(egui::pos2(10.0, 20.0), egui::vec2(200.0, 100.0));
        let at = |x: f32, y: f32, w: f32| screen(rect, [x * w, y * w, 0.0, w]).unwrap();
        assert_eq!(at(-1.0, 1.0, 1.0), rect.left_top());
        assert_eq!(at(1.0, -1.0, 2.0), rect.right_bottom());
        assert_eq!(at(0.0, 0.0, 3.0), rect.center());
        assert!(screen(rect, [0.0, 0.0, 0.0, -1.0]).is_none());
    }

    /// A surface facing the light at full strength keeps its colour; one edge-on to it keeps
    /// the ambient share, as `fs_surface` shades them.
    #[test]
    fn vertices_are_lit_as_the_shader_lights_them() {
        let rect = egui::Rect::from_min_size(egui::Pos2::ZERO, egui::vec2(100.0, 100.0));
        let colour = [0.5, 0.25, 0.125];
        let mut edge_on = vertex([0.5, 0.5, 0.0], colour);
        edge_on.normal = [1.0, 0.0, 0.0];
        let geometry = SceneGeometry {
            vertices: vec![vertex([0.0, 0.0, 0.0], colour), edge_on],
            indices: vec![],
            lines: vec![],
        };
        let shapes = panel_shapes(&geometry, &identity_uniforms(0.35), rect, false);
        let egui::Shape::Mesh(mesh) = &shapes[1] else {
            panic!("the surface is the second shape");
        };
        assert_eq!(mesh.vertices[0].color, linear_colour(colour));
        assert_eq!(
            mesh.vertices[1].color,
            linear_colour(colour.map(|c| c * 0.35))
        );
    }

    /// Two overlapping triangles come out far one first, whatever their order in the scene.
    #[test]
    fn triangles_are_painted_far_to_near() {
        let rect = egui::Rect::from_min_size(egui::Pos2::ZERO, egui::vec2(100.0, 100.0));
        // The same triangle twice, the second one farther (larger clip w through z).
        let mut u = identity_uniforms(1.0);
        u.world_to_clip[2][3] = 1.0; // w = 1 + z
        let corners = |z: f32| {
            [
                vertex([0.0, 0.0, z], [1.0, 0.0, 0.0]),
                vertex([0.5, 0.0, z], [1.0, 0.0, 0.0]),
                vertex([0.0, 0.5, z], [1.0, 0.0, 0.0]),
            ]
        };
        let mut vertices = corners(0.0).to_vec();
        vertices.extend(corners(1.0));
        let geometry = SceneGeometry {
            vertices,
            indices: vec![0, 1, 2, 3, 4, 5],
            lines: vec![
                LineVertex {
                    position: [0.0, 0.0, 0.0],
                    colour: [0.0, 0.0, 0.0, 1.0],
                },
                LineVertex {
                    position: [0.5, 0.5, 0.0],
                    colour: [0.0, 0.0, 0.0, 1.0],
                },
            ],
        };
        let shapes = panel_shapes(&geometry, &u, rect, false);
        let egui::Shape::Mesh(mesh) = &shapes[1] else {
            panic!("the surface is the second shape");
        };
        assert_eq!(mesh.indices, vec![3, 4, 5, 0, 1, 2]);
        assert_eq!(shapes.len(), 3, "background, surface, one line");
    }

    /// A triangle rising from w/h 0 to 1 and back, contours every 0.4: the lines at 0.4 and
    /// 0.8 cross its two rising edges where linear interpolation puts them.
    #[test]
    fn contours_cross_the_edges_at_their_levels() {
        let rect = egui::Rect::from_min_size(egui::Pos2::ZERO, egui::vec2(100.0, 100.0));
        let mut u = identity_uniforms(1.0);
        u.contours = [0.4, 1.0, 0.0, 0.0];
        let mut peak = vertex([0.0, 1.0, 0.0], [1.0; 3]);
        peak.w_over_h = 1.0;
        let geometry = SceneGeometry {
            vertices: vec![
                vertex([-1.0, -1.0, 0.0], [1.0; 3]),
                peak,
                vertex([1.0, -1.0, 0.0], [1.0; 3]),
            ],
            indices: vec![0, 1, 2],
            lines: vec![],
        };
        let shapes = panel_shapes(&geometry, &u, rect, false);
        let segments: Vec<[egui::Pos2; 2]> = shapes
            .iter()
            .filter_map(|s| match s {
                egui::Shape::LineSegment { points, .. } => Some(*points),
                _ => None,
            })
            .collect();
        assert_eq!(segments.len(), 2, "levels 0.4 and 0.8");
        // On screen the peak is at (50, 0) and the base corners at (0, 100) and (100, 100).
        let close = |a: egui::Pos2, b: egui::Pos2| (a - b).length() < 1e-3;
        for (segment, s) in segments.iter().zip([0.4f32, 0.8]) {
            let left = egui::pos2(50.0 * s, 100.0 - 100.0 * s);
            let right = egui::pos2(100.0 - 50.0 * s, 100.0 - 100.0 * s);
            assert!(
                segment.iter().any(|&p| close(p, left)) && segment.iter().any(|&p| close(p, right)),
                "level {s}: {segment:?}"
            );
        }
    }
}
