//! The 3-D view's wgpu path (the desktop): the scene drawn offscreen with depth in `prepare`,
//! then copied into egui's pass in `paint`.

use std::sync::Arc;

use eframe::egui;
use eframe::egui_wgpu::{self, wgpu};

use panel_flutter_render::{PanelRenderer, COLOUR_FORMAT, DEFAULT_MSAA};
use panel_flutter_scene::{SceneGeometry, Uniforms};

/// GPU state kept in egui-wgpu's callback resources.
struct ViewResources {
    renderer: PanelRenderer,
    /// Samples per pixel the adapter supports for the view (4, or 1).
    max_samples: u32,
    blit: wgpu::RenderPipeline,
    blit_layout: wgpu::BindGroupLayout,
    sampler: wgpu::Sampler,
    blit_group: Option<(wgpu::BindGroup, (u32, u32))>,
}

/// Creates the pipelines once, for egui's target format.
pub fn install(render_state: &egui_wgpu::RenderState) {
    let device = &render_state.device;
    let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("blit.wgsl"),
        source: wgpu::ShaderSource::Wgsl(include_str!("../../../shaders/blit.wgsl").into()),
    });
    let blit_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("blit"),
        entries: &[
            wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::FRAGMENT,
                ty: wgpu::BindingType::Texture {
                    sample_type: wgpu::TextureSampleType::Float { filterable: true },
                    view_dimension: wgpu::TextureViewDimension::D2,
                    multisampled: false,
                },
                count: None,
            },
            wgpu::BindGroupLayoutEntry {
                binding: 1,
                visibility: wgpu::ShaderStages::FRAGMENT,
                ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Filtering),
                count: None,
            },
        ],
    });
    let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some("blit"),
        bind_group_layouts: &[Some(&blit_layout)],
        immediate_size: 0,
    });
    let fragment = if render_state.target_format.is_srgb() {
        "fs_blit_linear_target"
    } else {
        "fs_blit_gamma_target"
    };
    let blit = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some("blit"),
        layout: Some(&layout),
        vertex: wgpu::VertexState {
            module: &shader,
            entry_point: Some("vs_blit"),
            compilation_options: Default::default(),
            buffers: &[],
        },
        primitive: wgpu::PrimitiveState::default(),
        depth_stencil: None,
        multisample: wgpu::MultisampleState::default(),
        fragment: Some(wgpu::FragmentState {
            module: &shader,
            entry_point: Some(fragment),
            compilation_options: Default::default(),
            targets: &[Some(wgpu::ColorTargetState {
                format: render_state.target_format,
                blend: None,
                write_mask: wgpu::ColorWrites::ALL,
            })],
        }),
        multiview_mask: None,
        cache: None,
    });
    let sampler = device.create_sampler(&wgpu::SamplerDescriptor {
        label: Some("blit"),
        mag_filter: wgpu::FilterMode::Linear,
        min_filter: wgpu::FilterMode::Linear,
        ..Default::default()
    });
    let _ = COLOUR_FORMAT;
    let max_samples = panel_flutter_render::supported_samples(&render_state.adapter, DEFAULT_MSAA);
    let resources = ViewResources {
        renderer: PanelRenderer::new(device, max_samples),
        max_samples,
        blit,
        blit_layout,
        sampler,
        blit_group: None,
    };
    render_state
        .renderer
        .write()
        .callback_resources
        .insert(resources);
}

struct PanelCallback {
    geometry: Arc<SceneGeometry>,
    uniforms: Uniforms,
    size_px: (u32, u32),
    multisampling: bool,
}

impl egui_wgpu::CallbackTrait for PanelCallback {
    fn prepare(
        &self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        _screen: &egui_wgpu::ScreenDescriptor,
        encoder: &mut wgpu::CommandEncoder,
        resources: &mut egui_wgpu::CallbackResources,
    ) -> Vec<wgpu::CommandBuffer> {
        let Some(res) = resources.get_mut::<ViewResources>() else {
            return Vec::new();
        };
        let samples = if self.multisampling {
            res.max_samples
        } else {
            1
        };
        if res.renderer.samples() != samples {
            res.renderer = PanelRenderer::new(device, samples);
            res.blit_group = None;
        }
        res.renderer
            .upload(device, queue, &self.geometry, &self.uniforms);
        res.renderer.draw(device, encoder, self.size_px);
        if res.blit_group.as_ref().map(|(_, s)| *s) != Some(self.size_px) {
            if let Some(view) = res.renderer.colour_view() {
                let group = device.create_bind_group(&wgpu::BindGroupDescriptor {
                    label: Some("blit"),
                    layout: &res.blit_layout,
                    entries: &[
                        wgpu::BindGroupEntry {
                            binding: 0,
                            resource: wgpu::BindingResource::TextureView(view),
                        },
                        wgpu::BindGroupEntry {
                            binding: 1,
                            resource: wgpu::BindingResource::Sampler(&res.sampler),
                        },
                    ],
                });
                res.blit_group = Some((group, self.size_px));
            }
        }
        Vec::new()
    }

    fn paint(
        &self,
        _info: egui::PaintCallbackInfo,
        pass: &mut wgpu::RenderPass<'static>,
        resources: &egui_wgpu::CallbackResources,
    ) {
        let Some(res) = resources.get::<ViewResources>() else {
            return;
        };
        let Some((group, _)) = &res.blit_group else {
            return;
        };
        pass.set_pipeline(&res.blit);
        pass.set_bind_group(0, group, &[]);
        pass.draw(0..3, 0..1);
    }
}

/// The view as a paint callback of `rect`, drawn at the app's resolution scale.
pub(crate) fn add_callback(
    ui: &egui::Ui,
    app: &super::PanelApp,
    rect: egui::Rect,
    geometry: Arc<SceneGeometry>,
    uniforms: Uniforms,
) {
    let ppp = ui.ctx().pixels_per_point() * app.view_render_scale();
    let size_px = (
        (rect.width() * ppp).round().max(1.0) as u32,
        (rect.height() * ppp).round().max(1.0) as u32,
    );
    ui.painter().add(egui_wgpu::Callback::new_paint_callback(
        rect,
        PanelCallback {
            geometry,
            uniforms,
            size_px,
            multisampling: app.multisample_view(),
        },
    ));
}
