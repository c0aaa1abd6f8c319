// Kiln runtime: light-mapped, normal-mapped forward pass.
//
// colour = base_color × (lightmap + direct) + emission (factor × emissive texture),
// all linear, in the light
// map's units (E/π: the radiance a white Lambertian surface reflects), times the
// frame's exposure.
// - lightmap: bilinear, no MIPs, at TEXCOORD_1 × scale_offset.xy + scale_offset.zw;
// - direct: the optional realtime directional light, E⊥·max(N·L, 0)/π with the
//   mapped normal N (the hook directional light maps will replace);
// - N: tangent-space normal mapping in the MikkTSpace convention: per fragment,
//   from the interpolated, unnormalised normal n and tangent t,
//   b = w·s·cross(n, t) and N = normalize(x·t + y·b + z·n), with x and y scaled by
//   glTF normalTexture.scale and s = sign(det) of the model matrix (a mirroring
//   node flips cross(Mn, Mt); Bevy does the same). Such a node also reverses the
//   winding, so its front faces are the clockwise ones.

struct Frame {
    view_proj: mat4x4<f32>,
    // xyz: unit direction towards the light; w: 1 when the light is on.
    light_dir: vec4<f32>,
    // rgb: illuminance E⊥ of the light (linear); a unused.
    light_color: vec4<f32>,
    // x: exposure.
    params: vec4<f32>,
};

struct Draw {
    model: mat4x4<f32>,
    // Inverse transpose of the model matrix's upper 3×3, in the columns of a mat4.
    normal_matrix: mat4x4<f32>,
    lightmap_scale_offset: vec4<f32>,
    base_color: vec4<f32>,
    // rgb: emission; a: normalTexture.scale.
    emissive: vec4<f32>,
    // x: has a light map; y: has a normal map; z: the model matrix mirrors (det < 0).
    flags: vec4<u32>,
};

@group(0) @binding(0) var<uniform> frame: Frame;
@group(1) @binding(0) var<uniform> draw: Draw;
@group(2) @binding(0) var base_color_texture: texture_2d<f32>;
@group(2) @binding(1) var normal_texture: texture_2d<f32>;
@group(2) @binding(2) var material_sampler: sampler;
@group(2) @binding(3) var emissive_texture: texture_2d<f32>;
@group(3) @binding(0) var lightmap_texture: texture_2d<f32>;
@group(3) @binding(1) var lightmap_sampler: sampler;

struct VertexIn {
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) tangent: vec4<f32>,
    @location(3) uv0: vec2<f32>,
    @location(4) uv1: vec2<f32>,
};

struct VertexOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) normal: vec3<f32>,
    @location(1) tangent: vec4<f32>,
    @location(2) uv0: vec2<f32>,
    @location(3) uv1: vec2<f32>,
};

@vertex
fn vs_main(v: VertexIn) -> VertexOut {
    var out: VertexOut;
    let world = draw.model * vec4<f32>(v.position, 1.0);
    out.clip = frame.view_proj * world;
    let nm = mat3x3<f32>(draw.normal_matrix[0].xyz, draw.normal_matrix[1].xyz, draw.normal_matrix[2].xyz);
    let m = mat3x3<f32>(draw.model[0].xyz, draw.model[1].xyz, draw.model[2].xyz);
    out.normal = nm * v.normal;
    out.tangent = vec4<f32>(m * v.tangent.xyz, v.tangent.w);
    out.uv0 = v.uv0;
    out.uv1 = v.uv1;
    return out;
}

const INV_PI: f32 = 0.31830988618379067;

@fragment
fn fs_main(in: VertexOut, @builtin(front_facing) front: bool) -> @location(0) vec4<f32> {
    // Double-sided surfaces seen from behind shade with the flipped normal.
    let mirrored = draw.flags.z != 0u;
    let side = select(-1.0, 1.0, front != mirrored);
    var n = in.normal * side;
    if draw.flags.y != 0u {
        let t = in.tangent.xyz * side;
        let b = in.tangent.w * select(1.0, -1.0, mirrored) * cross(n, t);
        var s = textureSample(normal_texture, material_sampler, in.uv0).xyz * 2.0 - 1.0;
        s = vec3<f32>(s.xy * draw.emissive.a, s.z);
        n = s.x * t + s.y * b + s.z * n;
    }
    n = normalize(n);
    let base = draw.base_color * textureSample(base_color_texture, material_sampler, in.uv0);
    var light = vec3<f32>(0.0);
    if draw.flags.x != 0u {
        let so = draw.lightmap_scale_offset;
        light = textureSampleLevel(lightmap_texture, lightmap_sampler, in.uv1 * so.xy + so.zw, 0.0).rgb;
    }
    if frame.light_dir.w > 0.0 {
        light += frame.light_color.rgb * max(dot(n, frame.light_dir.xyz), 0.0) * INV_PI;
    }
    let emission = draw.emissive.rgb * textureSample(emissive_texture, material_sampler, in.uv0).rgb;
    let colour = base.rgb * light + emission;
    return vec4<f32>(colour * frame.params.x, 1.0);
}
