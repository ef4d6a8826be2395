//! egui drawn offscreen: the explorer's plots as the app draws them, rendered to an image on the
//! headless device (`panel-flutter render --view ...`).

use eframe::egui;
use eframe::egui_wgpu;

use super::{read_texture, wgpu, Headless, RenderError};

const FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8UnormSrgb;

/// Draws `draw` in a `width` x `height` pixel frame at `pixels_per_point` and reads it back.
/// The frame runs a few times first so that plots settle their bounds and text its layout.
pub fn ui_image(
    headless: &Headless,
    width: u32,
    height: u32,
    pixels_per_point: f32,
    mut draw: impl FnMut(&mut egui::Ui),
) -> Result<image::RgbaImage, RenderError> {
    if width == 0 || height == 0 || width > 8192 || height > 8192 {
        return Err(RenderError::Size(width, height));
    }
    let (device, queue) = (&headless.device, &headless.queue);
    let ctx = egui::Context::default();
    super::fonts::install(&ctx);
    ctx.set_visuals(egui::Visuals::light());
    let size_points = egui::vec2(width as f32, height as f32) / pixels_per_point;
    let input = || {
        let mut raw = egui::RawInput {
            screen_rect: Some(egui::Rect::from_min_size(egui::Pos2::ZERO, size_points)),
            ..Default::default()
        };
        raw.viewports
            .entry(egui::ViewportId::ROOT)
            .or_default()
            .native_pixels_per_point = Some(pixels_per_point);
        raw
    };
    let mut renderer = egui_wgpu::Renderer::new(device, FORMAT, Default::default());
    let mut last = None;
    for _ in 0..3 {
        let output = ctx.run_ui(input(), |ui| {
            egui::CentralPanel::default().show(ui, |ui| draw(ui));
        });
        for (id, deltas) in &output.textures_delta.set {
            for delta in deltas {
                renderer.update_texture(device, queue, *id, delta);
            }
        }
        for id in &output.textures_delta.free {
            renderer.free_texture(id);
        }
        last = Some(output);
    }
    let output = last.ok_or_else(|| RenderError::Readback("no frame".into()))?;
    let primitives = ctx.tessellate(output.shapes, output.pixels_per_point);
    let screen = egui_wgpu::ScreenDescriptor {
        size_in_pixels: [width, height],
        pixels_per_point: output.pixels_per_point,
    };
    let texture = device.create_texture(&wgpu::TextureDescriptor {
        label: Some("ui offscreen"),
        size: wgpu::Extent3d {
            width,
            height,
            depth_or_array_layers: 1,
        },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: FORMAT,
        usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
        view_formats: &[],
    });
    let view = texture.create_view(&Default::default());
    let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
        label: Some("ui offscreen"),
    });
    let extra = renderer.update_buffers(device, queue, &mut encoder, &primitives, &screen);
    let background = egui::Visuals::light().panel_fill;
    {
        let pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("ui offscreen"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view: &view,
                depth_slice: None,
                resolve_target: None,
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Clear(colour(background)),
                    store: wgpu::StoreOp::Store,
                },
            })],
            depth_stencil_attachment: None,
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        });
        renderer.render(&mut pass.forget_lifetime(), &primitives, &screen);
    }
    queue.submit(extra.into_iter().chain([encoder.finish()]));
    read_texture(device, queue, &texture, (width, height))
}

fn colour(c: egui::Color32) -> wgpu::Color {
    let [r, g, b, _] = egui::Rgba::from(c).to_array();
    wgpu::Color {
        r: r as f64,
        g: g as f64,
        b: b as f64,
        a: 1.0,
    }
}
