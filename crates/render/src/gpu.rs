//! The wgpu pipelines (desktop only: the browser draws the view with egui's painter,
//! `panel_flutter_app::panel_mesh`).

pub use eframe::egui_wgpu::wgpu;
use thiserror::Error;

use crate::{offscreen_scene, BACKGROUND_LINEAR, OFFSCREEN_SURFACE_SAMPLES};

use panel_flutter_scene::{LineVertex, SceneGeometry, SurfaceVertex, Uniforms};

pub const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;
/// The offscreen colour format: 8-bit sRGB, so a readback is a PNG as it stands.
pub const COLOUR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8UnormSrgb;
const BACKGROUND: wgpu::Color = wgpu::Color {
    r: BACKGROUND_LINEAR[0] as f64,
    g: BACKGROUND_LINEAR[1] as f64,
    b: BACKGROUND_LINEAR[2] as f64,
    a: 1.0,
};

#[derive(Debug, Error)]
pub enum RenderError {
    #[error("no graphics adapter: {0}")]
    NoAdapter(String),
    #[error("cannot create a graphics device: {0}")]
    Device(String),
    #[error("reading the image back failed: {0}")]
    Readback(String),
    #[error("image size {0} x {1} is not allowed (1 to 8192 pixels per side)")]
    Size(u32, u32),
}

/// Samples per pixel of the 3-D view where the adapter supports them (lavapipe, WebGL2 and
/// every desktop GPU do).
pub const DEFAULT_MSAA: u32 = 4;

/// `wanted` samples if the adapter can render the view's colour and depth formats with them,
/// else 1.
pub fn supported_samples(adapter: &wgpu::Adapter, wanted: u32) -> u32 {
    let ok = |format| {
        adapter
            .get_texture_format_features(format)
            .flags
            .sample_count_supported(wanted)
    };
    if wanted > 1 && ok(COLOUR_FORMAT) && ok(DEPTH_FORMAT) {
        wanted
    } else {
        1
    }
}

struct Target {
    size: (u32, u32),
    /// The single-sample image (what is shown or read back).
    colour: wgpu::Texture,
    colour_view: wgpu::TextureView,
    /// The multisampled colour that resolves into `colour` (None without multisampling).
    msaa_view: Option<wgpu::TextureView>,
    depth_view: wgpu::TextureView,
}

/// Pipelines and buffers of the panel view, drawing into its own colour + depth target.
pub struct PanelRenderer {
    surface_pipeline: wgpu::RenderPipeline,
    line_pipeline: wgpu::RenderPipeline,
    uniform_buffer: wgpu::Buffer,
    bind_group: wgpu::BindGroup,
    vertex_buffer: wgpu::Buffer,
    index_buffer: wgpu::Buffer,
    line_buffer: wgpu::Buffer,
    index_count: u32,
    line_count: u32,
    target: Option<Target>,
    samples: u32,
}

fn buffer(
    device: &wgpu::Device,
    label: &str,
    size: u64,
    usage: wgpu::BufferUsages,
) -> wgpu::Buffer {
    device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: size.max(16),
        usage: usage | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    })
}

/// What differs between the surface and the line pipelines.
struct PipelineKind<'a> {
    label: &'a str,
    vertex_entry: &'a str,
    fragment_entry: &'a str,
    stride: u64,
    attributes: &'a [wgpu::VertexAttribute],
    topology: wgpu::PrimitiveTopology,
    depth_write: bool,
    samples: u32,
}

fn pipeline(
    device: &wgpu::Device,
    layout: &wgpu::PipelineLayout,
    shader: &wgpu::ShaderModule,
    kind: PipelineKind<'_>,
) -> wgpu::RenderPipeline {
    let targets = [Some(wgpu::ColorTargetState {
        format: COLOUR_FORMAT,
        blend: Some(wgpu::BlendState::ALPHA_BLENDING),
        write_mask: wgpu::ColorWrites::ALL,
    })];
    device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some(kind.label),
        layout: Some(layout),
        vertex: wgpu::VertexState {
            module: shader,
            entry_point: Some(kind.vertex_entry),
            compilation_options: Default::default(),
            buffers: &[Some(wgpu::VertexBufferLayout {
                array_stride: kind.stride,
                step_mode: wgpu::VertexStepMode::Vertex,
                attributes: kind.attributes,
            })],
        },
        primitive: wgpu::PrimitiveState {
            topology: kind.topology,
            cull_mode: None,
            ..Default::default()
        },
        depth_stencil: Some(wgpu::DepthStencilState {
            format: DEPTH_FORMAT,
            depth_write_enabled: Some(kind.depth_write),
            depth_compare: Some(wgpu::CompareFunction::LessEqual),
            stencil: wgpu::StencilState::default(),
            bias: wgpu::DepthBiasState::default(),
        }),
        multisample: wgpu::MultisampleState {
            count: kind.samples,
            ..Default::default()
        },
        fragment: Some(wgpu::FragmentState {
            module: shader,
            entry_point: Some(kind.fragment_entry),
            compilation_options: Default::default(),
            targets: &targets,
        }),
        multiview_mask: None,
        cache: None,
    })
}

impl PanelRenderer {
    /// A renderer drawing with `samples` samples per pixel (1 or a count from
    /// [`supported_samples`]).
    pub fn new(device: &wgpu::Device, samples: u32) -> PanelRenderer {
        let samples = samples.max(1);
        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("panel.wgsl"),
            source: wgpu::ShaderSource::Wgsl(include_str!("../../../shaders/panel.wgsl").into()),
        });
        let bind_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("panel uniforms"),
            entries: &[wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            }],
        });
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("panel"),
            bind_group_layouts: &[Some(&bind_layout)],
            immediate_size: 0,
        });
        let uniform_buffer = buffer(
            device,
            "panel uniforms",
            std::mem::size_of::<Uniforms>() as u64,
            wgpu::BufferUsages::UNIFORM,
        );
        let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("panel uniforms"),
            layout: &bind_layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: uniform_buffer.as_entire_binding(),
            }],
        });
        let surface_attributes = wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Float32, 3 => Float32, 4 => Float32x3];
        let line_attributes = wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x4];
        let surface_pipeline = pipeline(
            device,
            &layout,
            &shader,
            PipelineKind {
                label: "panel surface",
                vertex_entry: "vs_surface",
                fragment_entry: "fs_surface",
                stride: std::mem::size_of::<SurfaceVertex>() as u64,
                attributes: &surface_attributes,
                topology: wgpu::PrimitiveTopology::TriangleList,
                depth_write: true,
                samples,
            },
        );
        let line_pipeline = pipeline(
            device,
            &layout,
            &shader,
            PipelineKind {
                label: "panel lines",
                vertex_entry: "vs_line",
                fragment_entry: "fs_line",
                stride: std::mem::size_of::<LineVertex>() as u64,
                attributes: &line_attributes,
                topology: wgpu::PrimitiveTopology::LineList,
                depth_write: false,
                samples,
            },
        );
        PanelRenderer {
            surface_pipeline,
            line_pipeline,
            uniform_buffer,
            bind_group,
            vertex_buffer: buffer(device, "panel vertices", 16, wgpu::BufferUsages::VERTEX),
            index_buffer: buffer(device, "panel indices", 16, wgpu::BufferUsages::INDEX),
            line_buffer: buffer(device, "panel lines", 16, wgpu::BufferUsages::VERTEX),
            index_count: 0,
            line_count: 0,
            target: None,
            samples,
        }
    }

    pub fn samples(&self) -> u32 {
        self.samples
    }

    /// Uploads one frame's geometry and uniforms, growing the buffers when needed.
    pub fn upload(
        &mut self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        geometry: &SceneGeometry,
        uniforms: &Uniforms,
    ) {
        fn fill<T: bytemuck::Pod>(
            device: &wgpu::Device,
            queue: &wgpu::Queue,
            buf: &mut wgpu::Buffer,
            data: &[T],
            label: &str,
            usage: wgpu::BufferUsages,
        ) {
            let bytes: &[u8] = bytemuck::cast_slice(data);
            if bytes.len() as u64 > buf.size() {
                *buf = buffer(
                    device,
                    label,
                    (bytes.len() as u64).next_power_of_two(),
                    usage,
                );
            }
            if !bytes.is_empty() {
                queue.write_buffer(buf, 0, bytes);
            }
        }
        fill(
            device,
            queue,
            &mut self.vertex_buffer,
            &geometry.vertices,
            "panel vertices",
            wgpu::BufferUsages::VERTEX,
        );
        fill(
            device,
            queue,
            &mut self.index_buffer,
            &geometry.indices,
            "panel indices",
            wgpu::BufferUsages::INDEX,
        );
        fill(
            device,
            queue,
            &mut self.line_buffer,
            &geometry.lines,
            "panel lines",
            wgpu::BufferUsages::VERTEX,
        );
        queue.write_buffer(&self.uniform_buffer, 0, bytemuck::bytes_of(uniforms));
        self.index_count = geometry.indices.len() as u32;
        self.line_count = geometry.lines.len() as u32;
    }

    fn ensure_target(&mut self, device: &wgpu::Device, size: (u32, u32)) {
        if self.target.as_ref().is_some_and(|t| t.size == size) {
            return;
        }
        let extent = wgpu::Extent3d {
            width: size.0.max(1),
            height: size.1.max(1),
            depth_or_array_layers: 1,
        };
        let make = |format, usage, label, sample_count| {
            device.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size: extent,
                mip_level_count: 1,
                sample_count,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            })
        };
        let colour = make(
            COLOUR_FORMAT,
            wgpu::TextureUsages::RENDER_ATTACHMENT
                | wgpu::TextureUsages::TEXTURE_BINDING
                | wgpu::TextureUsages::COPY_SRC,
            "panel colour",
            1,
        );
        let msaa_view = (self.samples > 1).then(|| {
            make(
                COLOUR_FORMAT,
                wgpu::TextureUsages::RENDER_ATTACHMENT,
                "panel colour (multisampled)",
                self.samples,
            )
            .create_view(&Default::default())
        });
        let depth = make(
            DEPTH_FORMAT,
            wgpu::TextureUsages::RENDER_ATTACHMENT,
            "panel depth",
            self.samples,
        );
        let colour_view = colour.create_view(&Default::default());
        let depth_view = depth.create_view(&Default::default());
        self.target = Some(Target {
            size,
            colour,
            colour_view,
            msaa_view,
            depth_view,
        });
    }

    /// Draws the uploaded frame into the renderer's own target of `size` pixels.
    pub fn draw(
        &mut self,
        device: &wgpu::Device,
        encoder: &mut wgpu::CommandEncoder,
        size: (u32, u32),
    ) {
        self.ensure_target(device, size);
        let Some(target) = self.target.as_ref() else {
            return;
        };
        let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("panel view"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view: target.msaa_view.as_ref().unwrap_or(&target.colour_view),
                depth_slice: None,
                resolve_target: target.msaa_view.as_ref().map(|_| &target.colour_view),
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Clear(BACKGROUND),
                    // The multisampled image is resolved and not needed after the pass.
                    store: if target.msaa_view.is_some() {
                        wgpu::StoreOp::Discard
                    } else {
                        wgpu::StoreOp::Store
                    },
                },
            })],
            depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                view: &target.depth_view,
                depth_ops: Some(wgpu::Operations {
                    load: wgpu::LoadOp::Clear(1.0),
                    store: wgpu::StoreOp::Store,
                }),
                stencil_ops: None,
            }),
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        });
        pass.set_bind_group(0, &self.bind_group, &[]);
        if self.index_count > 0 {
            pass.set_pipeline(&self.surface_pipeline);
            pass.set_vertex_buffer(0, self.vertex_buffer.slice(..));
            pass.set_index_buffer(self.index_buffer.slice(..), wgpu::IndexFormat::Uint32);
            pass.draw_indexed(0..self.index_count, 0, 0..1);
        }
        if self.line_count > 0 {
            pass.set_pipeline(&self.line_pipeline);
            pass.set_vertex_buffer(0, self.line_buffer.slice(..));
            pass.draw(0..self.line_count, 0..1);
        }
    }

    pub fn colour_view(&self) -> Option<&wgpu::TextureView> {
        self.target.as_ref().map(|t| &t.colour_view)
    }

    /// Copies the target into RGBA8 rows (sRGB).
    pub fn read_back(
        &self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
    ) -> Result<image::RgbaImage, RenderError> {
        let target = self
            .target
            .as_ref()
            .ok_or_else(|| RenderError::Readback("nothing drawn yet".into()))?;
        read_texture(device, queue, &target.colour, target.size)
    }
}

/// Copies an RGBA8 texture into an image, padding rows to 256 bytes for the copy.
pub fn read_texture(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    texture: &wgpu::Texture,
    (w, h): (u32, u32),
) -> Result<image::RgbaImage, RenderError> {
    let unpadded = 4 * w;
    let padded =
        unpadded.div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT) * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
    let staging = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("readback"),
        size: (padded * h) as u64,
        usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
        mapped_at_creation: false,
    });
    let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
        label: Some("readback"),
    });
    encoder.copy_texture_to_buffer(
        wgpu::TexelCopyTextureInfo {
            texture,
            mip_level: 0,
            origin: wgpu::Origin3d::ZERO,
            aspect: wgpu::TextureAspect::All,
        },
        wgpu::TexelCopyBufferInfo {
            buffer: &staging,
            layout: wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(padded),
                rows_per_image: Some(h),
            },
        },
        wgpu::Extent3d {
            width: w,
            height: h,
            depth_or_array_layers: 1,
        },
    );
    queue.submit([encoder.finish()]);
    let slice = staging.slice(..);
    let (tx, rx) = std::sync::mpsc::channel();
    slice.map_async(wgpu::MapMode::Read, move |r| {
        let _ = tx.send(r);
    });
    device
        .poll(wgpu::PollType::wait_indefinitely())
        .map_err(|e| RenderError::Readback(e.to_string()))?;
    rx.recv()
        .map_err(|e| RenderError::Readback(e.to_string()))?
        .map_err(|e| RenderError::Readback(e.to_string()))?;
    let data = slice
        .get_mapped_range()
        .map_err(|e| RenderError::Readback(e.to_string()))?;
    let mut pixels = Vec::with_capacity((unpadded * h) as usize);
    for row in data.chunks(padded as usize).take(h as usize) {
        pixels.extend_from_slice(&row[..unpadded as usize]);
    }
    drop(data);
    staging.unmap();
    image::RgbaImage::from_raw(w, h, pixels)
        .ok_or_else(|| RenderError::Readback("buffer size mismatch".into()))
}

/// A headless device (no window, no display): honours WGPU_BACKEND, finds lavapipe or llvmpipe
/// on a machine without a GPU.
pub struct Headless {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub adapter_name: String,
    pub adapter: wgpu::Adapter,
}

impl Headless {
    pub fn new() -> Result<Headless, RenderError> {
        let instance =
            wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let adapter = pollster::block_on(wgpu::util::initialize_adapter_from_env_or_default(
            &instance, None,
        ))
        .map_err(|e| RenderError::NoAdapter(e.to_string()))?;
        let adapter_name = adapter.get_info().name;
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("panel-flutter headless"),
            required_limits:
                wgpu::Limits::downlevel_webgl2_defaults().using_resolution(adapter.limits()),
            ..Default::default()
        }))
        .map_err(|e| RenderError::Device(e.to_string()))?;
        Ok(Headless {
            device,
            queue,
            adapter_name,
            adapter,
        })
    }

    /// Renders a frame offscreen and reads it back.
    pub fn render(
        &self,
        renderer: &mut PanelRenderer,
        geometry: &SceneGeometry,
        uniforms: &Uniforms,
        width: u32,
        height: u32,
    ) -> Result<image::RgbaImage, RenderError> {
        if width == 0 || height == 0 || width > 8192 || height > 8192 {
            return Err(RenderError::Size(width, height));
        }
        renderer.upload(&self.device, &self.queue, geometry, uniforms);
        let mut encoder = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("offscreen"),
            });
        renderer.draw(&self.device, &mut encoder, (width, height));
        self.queue.submit([encoder.finish()]);
        renderer.read_back(&self.device, &self.queue)
    }
}

/// The panel view of a deflection, drawn offscreen with the app's renderer: the default view
/// direction, framed so the panel fills the picture, with `view`'s colours, contours and
/// multisampling.
pub fn offscreen_panel_image(
    built: &panel_flutter_core::analysis::BuiltCase,
    eta: &[f64],
    voltage_fraction: f64,
    view: &panel_flutter_scene::ViewSettings,
    width: u32,
    height: u32,
) -> Result<image::RgbaImage, RenderError> {
    let sampler = panel_flutter_scene::SurfaceSampler::new(
        &built.model,
        &built.modal,
        OFFSCREEN_SURFACE_SAMPLES,
    );
    let headless = Headless::new()?;
    let mut images = offscreen_panel_images(
        &headless,
        &sampler,
        &[eta.to_vec()],
        voltage_fraction,
        view,
        width,
        height,
    )?;
    images
        .pop()
        .ok_or_else(|| RenderError::Readback("no image".into()))
}

/// [`offscreen_panel_image`] for several deflections on one device and renderer, each framed
/// on its own (the mode-shape tiles).
pub fn offscreen_panel_images(
    headless: &Headless,
    sampler: &panel_flutter_scene::SurfaceSampler,
    etas: &[Vec<f64>],
    voltage_fraction: f64,
    view: &panel_flutter_scene::ViewSettings,
    width: u32,
    height: u32,
) -> Result<Vec<image::RgbaImage>, RenderError> {
    let samples = if view.multisampling {
        supported_samples(&headless.adapter, DEFAULT_MSAA)
    } else {
        1
    };
    let mut renderer = PanelRenderer::new(&headless.device, samples);
    let aspect = width as f32 / height.max(1) as f32;
    etas.iter()
        .map(|eta| {
            let (geometry, u) = offscreen_scene(sampler, eta, voltage_fraction, view, aspect);
            headless.render(&mut renderer, &geometry, &u, width, height)
        })
        .collect()
}
