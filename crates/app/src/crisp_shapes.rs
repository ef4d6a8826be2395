//! On a software rasteriser: the frame's rectangles and horizontal or vertical line segments
//! tessellated without egui's anti-aliasing rim ("feathering"), with square corners.
//!
//! egui anti-aliases a shape by a ring of thin triangles one pixel wide along its outline.
//! lavapipe shades whole 4 x 4 pixel blocks, so that ring costs several times its pixels: the
//! control panel's slider rails, value fields and buttons, the plots' grid lines and the
//! separators (about 250 shapes) cost more than their fills. A rectangle placed on the pixel
//! grid, which egui does, has edges that need no anti-aliasing, and neither has a horizontal
//! or vertical line; a rounded corner would, so the corners become square. Circles, slanted
//! lines, paths and text keep egui's anti-aliasing.

use eframe::egui;
use egui::epaint::{ClippedShape, Mesh, Shape, Tessellator};

/// Replaces, in every layer of the frame painted so far, each rectangle without a blurred
/// shadow and each horizontal or vertical line segment by its mesh tessellated without
/// feathering. Call at the end of the frame's UI, after everything is painted.
pub fn replace_in_frame(ctx: &egui::Context) {
    let pixels_per_point = ctx.pixels_per_point();
    let mut options = ctx.tessellation_options(|options| *options);
    options.feathering = false;
    // Rectangles and line segments need neither the font texture's size (text) nor the
    // prepared discs (small circles).
    let mut tessellator = Tessellator::new(pixels_per_point, options, [1, 1], Vec::new());
    let layers: Vec<egui::LayerId> = ctx.memory(|memory| memory.layer_ids().collect());
    ctx.graphics_mut(|graphics| {
        for layer in layers {
            let Some(list) = graphics.get_mut(layer) else {
                continue;
            };
            let count = list.all_entries().len();
            for index in 0..count {
                list.mutate_shape(
                    egui::layers::ShapeIdx(index),
                    |clipped: &mut ClippedShape| {
                        replace(&mut clipped.shape, &mut tessellator);
                    },
                );
            }
        }
    });
}

fn replace(shape: &mut Shape, tessellator: &mut Tessellator) {
    match shape {
        Shape::Vec(shapes) => {
            for shape in shapes {
                replace(shape, tessellator);
            }
        }
        Shape::Rect(rect) if rect.blur_width == 0.0 => {
            let mut square = rect.clone();
            square.corner_radius = egui::CornerRadius::ZERO;
            let mut mesh = Mesh::default();
            tessellator.tessellate_rect(&square, &mut mesh);
            *shape = Shape::mesh(mesh);
        }
        Shape::LineSegment { points, stroke } if is_axis_aligned(points) => {
            let mut mesh = Mesh::default();
            tessellator.tessellate_line_segment(*points, *stroke, &mut mesh);
            *shape = Shape::mesh(mesh);
        }
        _ => {}
    }
}

fn is_axis_aligned(points: &[egui::Pos2; 2]) -> bool {
    points[0].x == points[1].x || points[0].y == points[1].y
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tessellator(feathering: bool) -> Tessellator {
        let options = egui::epaint::TessellationOptions {
            feathering,
            ..Default::default()
        };
        Tessellator::new(1.0, options, [1, 1], Vec::new())
    }

    fn triangles(mesh: &Mesh) -> usize {
        mesh.indices.len() / 3
    }

    #[test]
    fn a_rounded_rectangle_becomes_two_square_triangles_per_part() {
        let rect = egui::epaint::RectShape::filled(
            egui::Rect::from_min_size(egui::pos2(10.0, 20.0), egui::vec2(100.0, 8.0)),
            4.0,
            egui::Color32::GRAY,
        );
        let mut feathered = Mesh::default();
        tessellator(true).tessellate_rect(&rect, &mut feathered);
        let mut shape = Shape::Rect(rect);
        replace(&mut shape, &mut tessellator(false));
        let Shape::Mesh(mesh) = shape else {
            panic!("the rectangle was not replaced: {shape:?}");
        };
        // A plain fill: one quad, against egui's rounded fill with its rim.
        assert_eq!(triangles(&mesh), 2);
        assert!(triangles(&feathered) > 20, "{}", triangles(&feathered));
        // The same pixels: the quad spans the rectangle exactly.
        let bounds = mesh.calc_bounds();
        assert_eq!(
            bounds,
            egui::Rect::from_min_size(egui::pos2(10.0, 20.0), egui::vec2(100.0, 8.0))
        );
        assert!(mesh.vertices.iter().all(|v| v.color == egui::Color32::GRAY));
    }

    #[test]
    fn only_axis_aligned_segments_and_unblurred_rectangles_are_replaced() {
        let stroke = egui::Stroke::new(1.0, egui::Color32::BLACK);
        let mut level = Shape::line_segment([egui::pos2(0.0, 5.5), egui::pos2(50.0, 5.5)], stroke);
        let mut slanted =
            Shape::line_segment([egui::pos2(0.0, 0.0), egui::pos2(50.0, 20.0)], stroke);
        let mut shadow = Shape::Rect(
            egui::epaint::RectShape::filled(
                egui::Rect::from_min_size(egui::Pos2::ZERO, egui::vec2(10.0, 10.0)),
                0.0,
                egui::Color32::BLACK,
            )
            .with_blur_width(4.0),
        );
        let mut tessellator = tessellator(false);
        replace(&mut level, &mut tessellator);
        replace(&mut slanted, &mut tessellator);
        replace(&mut shadow, &mut tessellator);
        assert!(
            matches!(level, Shape::Mesh(ref m) if triangles(m) == 2),
            "{level:?}"
        );
        assert!(matches!(slanted, Shape::LineSegment { .. }), "{slanted:?}");
        assert!(matches!(shadow, Shape::Rect(_)), "{shadow:?}");
    }
}
