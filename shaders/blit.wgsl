// Copies the offscreen panel image into egui's render pass (a paint callback), re-encoding
// to gamma space when egui's target is not an sRGB format.

@group(0) @binding(0) var scene: texture_2d<f32>;
@group(0) @binding(1) var scene_sampler: sampler;

struct Out {
    @builtin(position) clip: vec4<f32>,
    @location(0) uv: vec2<f32>,
};

@vertex
fn vs_blit(@builtin(vertex_index) i: u32) -> Out {
    // One triangle that covers the viewport.
    let x = f32((i << 1u) & 2u);
    let y = f32(i & 2u);
    var out: Out;
    out.clip = vec4<f32>(x * 2.0 - 1.0, 1.0 - y * 2.0, 0.0, 1.0);
    out.uv = vec2<f32>(x, y);
    return out;
}

fn linear_to_srgb(c: vec3<f32>) -> vec3<f32> {
    let lo = c * 12.92;
    let hi = 1.055 * pow(c, vec3<f32>(1.0 / 2.4)) - 0.055;
    return select(hi, lo, c <= vec3<f32>(0.0031308));
}

@fragment
fn fs_blit_linear_target(v: Out) -> @location(0) vec4<f32> {
    return textureSample(scene, scene_sampler, v.uv);
}

@fragment
fn fs_blit_gamma_target(v: Out) -> @location(0) vec4<f32> {
    let c = textureSample(scene, scene_sampler, v.uv);
    return vec4<f32>(linear_to_srgb(c.rgb), c.a);
}
