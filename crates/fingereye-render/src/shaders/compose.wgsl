// Compose pass: one full-screen triangle per view. Each output pixel looks up its undistorted ray in
// the lens table, samples the world pass there and, for views that look through a FingerEye plate,
// intersects n x n sub-pixel rays with the plate plane and blends the printed tag array over the world.

struct ComposeUniform {
    // xy: output region origin in the atlas (px).
    out_origin: vec4<f32>,
    // xy: world region origin in the world atlas (px); zw: 1 / world atlas size.
    world_origin: vec4<f32>,
    // fx, fy, cx, cy of the world pass's pinhole (px, pixel centres at integers).
    world_k: vec4<f32>,
    // Rows of R^T (camera directions -> plate directions); r0.w = 1 when a plate is seen.
    plate_r0: vec4<f32>,
    plate_r1: vec4<f32>,
    plate_r2: vec4<f32>,
    // xyz: R^T t; w: plate texture layer.
    plate_t: vec4<f32>,
    // xy: plate-plane position of the texture's (0, 0) corner (m); zw: 1 / texture extent (1/m).
    plate_rect: vec4<f32>,
    // rgb: illumination of the print; a: sub-samples per axis.
    plate_light: vec4<f32>,
    // rgb: tint of the world seen through the plate; a: unused.
    plate_tint: vec4<f32>,
};

@group(0) @binding(0) var<uniform> u: ComposeUniform;
@group(0) @binding(1) var world_tex: texture_2d<f32>;
@group(0) @binding(2) var lens_lut: texture_2d<f32>;
@group(0) @binding(3) var plate_tex: texture_2d_array<f32>;
@group(0) @binding(4) var linear_sampler: sampler;

@vertex
fn vs_main(@builtin(vertex_index) i: u32) -> @builtin(position) vec4<f32> {
    let x = f32(i32(i & 1u) * 4 - 1);
    let y = f32(i32(i >> 1u) * 4 - 1);
    return vec4<f32>(x, y, 0.0, 1.0);
}

fn world_at(xn: vec2<f32>) -> vec3<f32> {
    let px = u.world_origin.xy + u.world_k.xy * xn + u.world_k.zw + vec2<f32>(0.5);
    return textureSampleLevel(world_tex, linear_sampler, px * u.world_origin.zw, 0.0).rgb;
}

// Plate texture coordinates where the ray through normalised point xn meets the plate; z = 1 when it
// does (in front of the camera and inside the texture), 0 otherwise.
fn plate_uv(xn: vec2<f32>) -> vec3<f32> {
    let d = vec3<f32>(xn, 1.0);
    let q = vec3<f32>(dot(u.plate_r0.xyz, d), dot(u.plate_r1.xyz, d), dot(u.plate_r2.xyz, d));
    let lambda = u.plate_t.z / q.z;
    if (!(lambda > 0.0)) {
        return vec3<f32>(0.0, 0.0, 0.0);
    }
    let p = lambda * q.xy - u.plate_t.xy;
    let uv = (p - u.plate_rect.xy) * u.plate_rect.zw;
    if (any(uv < vec2<f32>(0.0)) || any(uv > vec2<f32>(1.0))) {
        return vec3<f32>(uv, 0.0);
    }
    return vec3<f32>(uv, 1.0);
}

// (reflectance x coverage, coverage) of the print at plate texture coordinates t, at mip level lod.
fn print_at(t: vec3<f32>, lod: f32) -> vec2<f32> {
    if (t.z < 0.5) {
        return vec2<f32>(0.0, 0.0);
    }
    return textureSampleLevel(plate_tex, linear_sampler, t.xy, i32(u.plate_t.w), lod).rg;
}

// Views without sub-rays through a plate: the world (print included when the world pass drew it),
// tinted by the plate (1 for views without one).
@fragment
fn fs_plain(@builtin(position) frag: vec4<f32>) -> @location(0) vec4<f32> {
    let here = textureLoad(lens_lut, vec2<i32>(floor(frag.xy)), 0);
    if (here.b < 0.5) {
        return vec4<f32>(0.0, 0.0, 0.0, 1.0);
    }
    return vec4<f32>(world_at(here.rg) * u.plate_tint.rgb, 1.0);
}

@fragment
fn fs_main(@builtin(position) frag: vec4<f32>) -> @location(0) vec4<f32> {
    let p = vec2<i32>(floor(frag.xy));
    let size = vec2<i32>(textureDimensions(lens_lut));
    let here = textureLoad(lens_lut, p, 0);
    if (here.b < 0.5) {
        // No ray through this pixel (beyond the lens model's valid radius).
        return vec4<f32>(0.0, 0.0, 0.0, 1.0);
    }
    let xn = here.rg;
    let world = world_at(xn);
    if (u.plate_r0.w < 0.5) {
        return vec4<f32>(world, 1.0);
    }
    // Lens Jacobian from the neighbouring table entries (one-sided at the region's far edges).
    let o = vec2<i32>(u.out_origin.xy);
    let r = textureLoad(lens_lut, p + vec2<i32>(1, 0), 0);
    let l = textureLoad(lens_lut, p - vec2<i32>(1, 0), 0);
    let dn = textureLoad(lens_lut, p + vec2<i32>(0, 1), 0);
    let up = textureLoad(lens_lut, p - vec2<i32>(0, 1), 0);
    var jx = r.rg - xn;
    if (r.b < 0.5 || p.x + 1 >= o.x + i32(u.out_origin.z)) {
        jx = xn - l.rg;
    }
    var jy = dn.rg - xn;
    if (dn.b < 0.5 || p.y + 1 >= o.y + i32(u.out_origin.w)) {
        jy = xn - up.rg;
    }
    let n = max(i32(u.plate_light.a), 1);
    let through = world * u.plate_tint.rgb;
    // Mip level for the sub-ray spacing: the texture footprint of one sub-ray step, in texels.
    let tex = vec2<f32>(textureDimensions(plate_tex));
    let c = plate_uv(xn);
    let ax = plate_uv(xn + jx / f32(n));
    let ay = plate_uv(xn + jy / f32(n));
    let footprint = max(length((ax.xy - c.xy) * tex), length((ay.xy - c.xy) * tex));
    let lod = max(log2(max(footprint, 1e-6)), 0.0);
    var acc = vec3<f32>(0.0);
    for (var j = 0; j < n; j = j + 1) {
        for (var i = 0; i < n; i = i + 1) {
            let off = (vec2<f32>(f32(i), f32(j)) + vec2<f32>(0.5)) / f32(n) - vec2<f32>(0.5);
            let x = xn + jx * off.x + jy * off.y;
            let s = print_at(plate_uv(x), lod);
            acc = acc + through * (1.0 - s.y) + vec3<f32>(s.x) * u.plate_light.rgb;
        }
    }
    return vec4<f32>(clamp(acc / f32(n * n), vec3<f32>(0.0), vec3<f32>(1.0)), 1.0);
}
