// World pass: every instance of a view's environment, rasterised with a pinhole projection into the
// view's region of the world atlas; Lambert diffuse (per vertex) from one directional light plus ambient.

struct ViewUniform {
    // world -> clip, column-major.
    view_proj: mat4x4<f32>,
    // Direction the light travels (world), unit.
    light_dir: vec4<f32>,
    // rgb: light colour x intensity; a: ambient fraction.
    light_color: vec4<f32>,
    // x: group hidden from this view (0: none).
    params: vec4<u32>,
    // Plate tag frame -> clip, column-major (views whose print is drawn here).
    plate_clip: mat4x4<f32>,
    // xy: plate-plane position of the print texture's (0, 0) corner (m); zw: its extent (m).
    plate_rect: vec4<f32>,
    // rgb: illumination of the print over the plate tint; a: plate texture layer.
    plate_light: vec4<f32>,
    // xyz: camera centre (world), for two-sided lighting.
    eye: vec4<f32>,
};

@group(0) @binding(0) var<uniform> view: ViewUniform;
@group(0) @binding(1) var material_tex: texture_2d_array<f32>;
@group(0) @binding(2) var material_sampler: sampler;
@group(0) @binding(3) var plate_tex: texture_2d_array<f32>;
@group(0) @binding(4) var plate_sampler: sampler;

struct VertexIn {
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) uv: vec2<f32>,
    // Rows of the 3x4 world_from_mesh affine transform.
    @location(3) m0: vec4<f32>,
    @location(4) m1: vec4<f32>,
    @location(5) m2: vec4<f32>,
    // Rows of the normal matrix (inverse transpose of the linear part).
    @location(6) n0: vec3<f32>,
    @location(7) n1: vec3<f32>,
    @location(8) n2: vec3<f32>,
    @location(9) color: vec4<f32>,
    // x: group, y: material texture layer + 1 (0: untextured); z: uv scale (f32 bits);
    // w: 1 when both sides are drawn (light the side facing the camera).
    @location(10) info: vec4<u32>,
};

struct VertexOut {
    @builtin(position) clip: vec4<f32>,
    // Lit colour (rgb) and alpha.
    @location(0) lit: vec4<f32>,
    @location(1) uv: vec2<f32>,
    @location(2) @interpolate(flat) layer: u32,
};

@vertex
fn vs_main(v: VertexIn) -> VertexOut {
    var out: VertexOut;
    let p = vec4<f32>(v.position, 1.0);
    let world = vec4<f32>(dot(v.m0, p), dot(v.m1, p), dot(v.m2, p), 1.0);
    out.clip = view.view_proj * world;
    if (view.params.x != 0u && v.info.x == view.params.x) {
        // Hidden from this view (e.g. the module the camera sits in): a degenerate, clipped vertex.
        out.clip = vec4<f32>(0.0, 0.0, -1.0, 1.0);
    }
    // Lambert per vertex: diffuse only, so it is exact on flat faces, and a CPU rasteriser shades
    // three interpolants per pixel instead of a normal, a colour and the lighting.
    var n = normalize(vec3<f32>(dot(v.n0, v.normal), dot(v.n1, v.normal), dot(v.n2, v.normal)));
    if (v.info.w != 0u && dot(n, view.eye.xyz - world.xyz) < 0.0) {
        n = -n;
    }
    let diffuse = max(dot(n, -view.light_dir.xyz), 0.0);
    let ambient = view.light_color.a;
    let rgb = v.color.rgb * view.light_color.rgb * (ambient + (1.0 - ambient) * diffuse);
    out.lit = vec4<f32>(rgb, v.color.a);
    out.uv = v.uv * bitcast<f32>(v.info.z);
    out.layer = v.info.y;
    return out;
}

@fragment
fn fs_main(f: VertexOut) -> @location(0) vec4<f32> {
    var c = f.lit;
    if (f.layer > 0u) {
        c = c * textureSampleLevel(material_tex, material_sampler, f.uv, i32(f.layer - 1u), 0.0);
    }
    return vec4<f32>(clamp(c.rgb, vec3<f32>(0.0), vec3<f32>(1.0)), c.a);
}

// The printed tag array as a quad in the plate plane (z = 0 of the tag frame), over everything the
// view sees (the plate is the nearest surface); premultiplied (reflectance x coverage, coverage).
struct PlateOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) uv: vec2<f32>,
};

@vertex
fn vs_plate(@builtin(vertex_index) i: u32) -> PlateOut {
    let corner = vec2<f32>(f32(i & 1u), f32(i >> 1u));
    let p = view.plate_rect.xy + corner * view.plate_rect.zw;
    var out: PlateOut;
    out.clip = view.plate_clip * vec4<f32>(p, 0.0, 1.0);
    out.uv = corner;
    return out;
}

@fragment
fn fs_plate(f: PlateOut) -> @location(0) vec4<f32> {
    let s = textureSample(plate_tex, plate_sampler, f.uv, i32(view.plate_light.a)).rg;
    return vec4<f32>(vec3<f32>(s.x) * view.plate_light.rgb, s.y);
}
