// The deformed panel: a height field coloured by w/h (Moreland's cool-to-warm diverging map,
// looked up per vertex on the CPU), optional contour lines of w/h, lit by one directional
// light, with the PZT patches tinted by the applied voltage; and coloured lines (mesh, patch
// outlines, flow arrow).

struct Uniforms {
    world_to_clip: mat4x4<f32>,
    // xyz: direction towards the light (world), w: ambient.
    light: vec4<f32>,
    // x: |w/h| that maps to full colour, y: V / V_max in [-1, 1], z: PZT tint strength.
    params: vec4<f32>,
    // x: contour spacing in w/h (0: none), y: contour strength.
    contours: vec4<f32>,
};

@group(0) @binding(0) var<uniform> u: Uniforms;

struct SurfaceIn {
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) w_over_h: f32,
    @location(3) pzt: f32,
    @location(4) colour: vec3<f32>,
};

struct SurfaceOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) normal: vec3<f32>,
    @location(1) w_over_h: f32,
    @location(2) pzt: f32,
    @location(3) colour: vec3<f32>,
};

@vertex
fn vs_surface(v: SurfaceIn) -> SurfaceOut {
    var out: SurfaceOut;
    out.clip = u.world_to_clip * vec4<f32>(v.position, 1.0);
    out.normal = v.normal;
    out.w_over_h = v.w_over_h;
    out.pzt = v.pzt;
    out.colour = v.colour;
    return out;
}

@fragment
fn fs_surface(v: SurfaceOut, @builtin(front_facing) front: bool) -> @location(0) vec4<f32> {
    // Contour coordinate and its screen-space rate (derivatives in uniform control flow).
    let level = v.w_over_h / max(u.contours.x, 1e-6);
    let level_rate = max(fwidth(level), 1e-6);
    var n = normalize(v.normal);
    if (!front) {
        n = -n;
    }
    let lambert = max(dot(n, normalize(u.light.xyz)), 0.0);
    let shade = u.light.w + (1.0 - u.light.w) * lambert;
    var base = v.colour;
    // PZT: a green-grey ceramic at 0 V, orange for positive and violet for negative voltage.
    let volts = u.params.y;
    let ceramic = vec3<f32>(0.45, 0.55, 0.45);
    let driven = select(vec3<f32>(0.55, 0.25, 0.85), vec3<f32>(1.0, 0.55, 0.05), volts >= 0.0);
    let pzt_colour = mix(ceramic, driven, clamp(abs(volts), 0.0, 1.0));
    base = mix(base, pzt_colour, v.pzt * u.params.z);
    if (u.contours.x > 0.0) {
        // A line about 1.5 px wide where w/h crosses a multiple of the spacing.
        let distance_px = abs(fract(level + 0.5) - 0.5) / level_rate;
        let line = 1.0 - clamp(distance_px - 0.75, 0.0, 1.0);
        base = mix(base, vec3<f32>(0.08, 0.08, 0.10), line * u.contours.y);
    }
    return vec4<f32>(base * shade, 1.0);
}

struct LineIn {
    @location(0) position: vec3<f32>,
    @location(1) colour: vec4<f32>,
};

struct LineOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) colour: vec4<f32>,
};

@vertex
fn vs_line(v: LineIn) -> LineOut {
    var out: LineOut;
    out.clip = u.world_to_clip * vec4<f32>(v.position, 1.0);
    // Pull lines slightly towards the camera so they win the depth test against the surface.
    out.clip.z = out.clip.z - 0.0005 * out.clip.w;
    out.colour = v.colour;
    return out;
}

@fragment
fn fs_line(v: LineOut) -> @location(0) vec4<f32> {
    return v.colour;
}
