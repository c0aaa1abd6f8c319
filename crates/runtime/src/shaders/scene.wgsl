// Kiln runtime: light-mapped, normal-mapped forward pass.
//
// colour = base_color × (lightmap + direct) + emission (factor × emissive texture),
// all linear, in the light
// map's units (E/π: the radiance a white Lambertian surface reflects), times the
// frame's exposure.
// - lightmap: bilinear, no MIPs, at TEXCOORD_1 × scale_offset.xy + scale_offset.zw;
//   A directional light map (flags.w layers of L1, stacked vertically in
//   lightmap_dir_texture) is evaluated at the mapped normal N: see
//   directional_irradiance and docs/CONVENTIONS.md, "Directional light maps";
// - direct: the optional realtime directional light, E⊥·max(N·L, 0)/π × shadow
//   with the mapped normal N; shadow = the shadow map's PCF term (shadow_term),
//   and with a shadow-mask channel min(mask, shadow map) on light-mapped
//   receivers (docs/CONVENTIONS.md, "Mixed lighting"; the CPU definition is
//   kiln_runtime::reference);
// - punctual: Σ realtime point and spot lights, I·cos θ/r²/π × range window ×
//   cone falloff × shadow (spots: a perspective shadow map; points: the shadow
//   mask only), as the baker's lights (docs/CONVENTIONS.md, "Lights");
// - N: tangent-space normal mapping in the MikkTSpace convention: per fragment,
//   from the interpolated, unnormalised normal n and tangent t,
//   b = w·s·cross(n, t) and N = normalize(x·t + y·b + z·n), with x and y scaled by
//   glTF normalTexture.scale and s = sign(det) of the model matrix (a mirroring
//   node flips cross(Mn, Mt); Bevy does the same). Such a node also reverses the
//   winding, so its front faces are the clockwise ones.
// - specular (REFLECT, where the scene has reflection probes): glTF
//   metallic-roughness; colour = base × (1 − metallic) × light + emission +
//   prefiltered × (F0·A + B), F0 = mix(0.04, base, metallic), prefiltered the
//   draw's probe read at level roughness × (levels − 1) along the reflected
//   view direction (parallax-corrected by the probe's box), (A, B) Karis's
//   split-sum environment BRDF in Lazarov's fit (kiln_scene::reflection).

struct Frame {
    view_proj: mat4x4<f32>,
    // xyz: unit direction towards the light; w: 1 when the light is on.
    light_dir: vec4<f32>,
    // rgb: illuminance E⊥ of the light (linear); a unused.
    light_color: vec4<f32>,
    // x: exposure; y: 1 when directional light maps are evaluated.
    params: vec4<f32>,
    // xyz: camera forward; w: −forward·position (view depth = dot(xyz, p) + w).
    view_depth: vec4<f32>,
    // x: cascades in use (0: no shadow map); y: shadow-mask channel (−1: none);
    // z: depth bias and w: slope bias (per unit tan θ), in texels of the cascade.
    shadow: vec4<f32>,
    // View depth where cascade i ends.
    cascade_far: vec4<f32>,
    // World size of a texel of cascade i.
    cascade_texel: vec4<f32>,
    // Depth (0..1) per world unit along the light, of cascade i.
    cascade_depth: vec4<f32>,
    // The light's view axes in world space: +u (right) and +y (up) of its maps.
    light_right: vec4<f32>,
    light_up: vec4<f32>,
    cascades: array<mat4x4<f32>, 4>,
    // x: point and spot lights drawn.
    counts: vec4<f32>,
    punctual: array<Punctual, 8>,
    spot_view_proj: array<mat4x4<f32>, 4>,
    // xyz: the camera's position.
    camera: vec4<f32>,
};

struct Punctual {
    // xyz: position; w: range (0: infinite).
    position: vec4<f32>,
    // xyz: spot direction; w: 1 for a spot.
    direction: vec4<f32>,
    // rgb: intensity (candela); w: spot shadow layer (−1: none).
    intensity: vec4<f32>,
    // x, y: cone scale and offset; z: shadow-mask channel (−1: none);
    // w: the spot map's texel at unit distance.
    cone: vec4<f32>,
};

struct Draw {
    model: mat4x4<f32>,
    // Inverse transpose of the model matrix's upper 3×3, in the columns of a mat4.
    normal_matrix: mat4x4<f32>,
    lightmap_scale_offset: vec4<f32>,
    base_color: vec4<f32>,
    // rgb: emission; a: normalTexture.scale.
    emissive: vec4<f32>,
    // x: has a light map; y: has a normal map; z: the model matrix mirrors (det < 0);
    // w: layers of the light map's directional image (0 none, 1 mono-sh, 3 sh).
    flags: vec4<u32>,
    // Light probes: grid origin (xyz), spacing (w).
    probe_grid: vec4<f32>,
    // Probes along x, y, z; w: 1 when this draw is lit by them.
    probe_counts: vec4<u32>,
    // x: metallic, y: perceptual roughness; z: 1 with a metallic-roughness texture;
    // w: alphaMode MASK's cutoff (fragments of lower alpha are discarded), −1 for none.
    material: vec4<f32>,
    // The reflection probe: position (xyz) and MIP levels (w, 0: none); its
    // box's min (xyz) and whether it has one (w); its box's max (xyz).
    reflection_position: vec4<f32>,
    reflection_box_min: vec4<f32>,
    reflection_box_max: vec4<f32>,
};

// Pipeline variants (gpu.rs): without realtime lights or probes a draw runs a
// shader without their code (software rasterisers pay for untaken branches).
override REALTIME: bool = true;
override PROBES: bool = true;
override REFLECT: bool = true;
// glTF BLEND's pipelines: the fragment's alpha composites it over what is drawn.
override BLEND: bool = false;

@group(0) @binding(0) var<uniform> frame: Frame;
@group(0) @binding(1) var shadow_map: texture_depth_2d_array;
@group(0) @binding(2) var shadow_sampler: sampler_comparison;
// The caster pass's own group 0: the cascade being drawn.
@group(0) @binding(3) var<uniform> caster_view_proj: mat4x4<f32>;
@group(0) @binding(4) var spot_shadow_map: texture_depth_2d_array;
// Nearest-texel comparison (textureLoad of depth textures is not in GLSL).
@group(0) @binding(5) var shadow_point_sampler: sampler_comparison;
@group(1) @binding(0) var<uniform> draw: Draw;
@group(2) @binding(0) var base_color_texture: texture_2d<f32>;
@group(2) @binding(1) var normal_texture: texture_2d<f32>;
@group(2) @binding(2) var material_sampler: sampler;
@group(2) @binding(3) var emissive_texture: texture_2d<f32>;
@group(2) @binding(4) var metallic_roughness_texture: texture_2d<f32>;
@group(3) @binding(0) var lightmap_texture: texture_2d<f32>;
@group(3) @binding(1) var lightmap_sampler: sampler;
@group(3) @binding(2) var lightmap_dir_texture: texture_2d<f32>;
@group(3) @binding(3) var shadowmask_texture: texture_2d<f32>;
// Light probes (kiln_runtime::scene::ProbeData): 9 SH texels per probe (A of
// the first: validity), 64 probes a row; VIS_SIDE² visibility moments per probe.
@group(3) @binding(4) var probe_sh: texture_2d<f32>;
@group(3) @binding(5) var probe_visibility: texture_2d<f32>;
// The draw's reflection probe: its GGX MIP chain by roughness.
@group(3) @binding(6) var reflection_cube: texture_cube<f32>;
@group(3) @binding(7) var reflection_sampler: sampler;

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
    @location(4) world: vec3<f32>,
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
    out.world = world.xyz;
    return out;
}

// The shadow map's caster pass: depth only, from the light.
@vertex
fn vs_shadow(@location(0) position: vec3<f32>) -> @builtin(position) vec4<f32> {
    return caster_view_proj * draw.model * vec4<f32>(position, 1.0);
}

// The caster pass of a glTF MASK material: its cut-out fragments cast nothing.
struct MaskedCaster {
    @builtin(position) clip: vec4<f32>,
    @location(0) uv0: vec2<f32>,
};

@vertex
fn vs_shadow_masked(@location(0) position: vec3<f32>, @location(3) uv0: vec2<f32>) -> MaskedCaster {
    var out: MaskedCaster;
    out.clip = caster_view_proj * draw.model * vec4<f32>(position, 1.0);
    out.uv0 = uv0;
    return out;
}

@fragment
fn fs_shadow_masked(in: MaskedCaster) {
    let alpha = draw.base_color.a * textureSample(base_color_texture, material_sampler, in.uv0).a;
    if alpha < draw.material.w {
        discard;
    }
}

// Visibility (0..1) of the realtime light at world point p on a triangle of
// unit normal ng (its geometric normal, facing the viewer's side): the cascade
// holding p's view depth, then PCF with receiver-plane depth: the 4×4 texels
// around p, each compared with the depth p's triangle plane has at that
// texel's centre (Isidoro, "Shadow Mapping: GPU-based Tips and Techniques",
// GDC 2006), weighted (1 − f, 1, 1, f) per axis: the 3×3 taps of a 2×2 bilinear
// comparison, each exact for a planar receiver; 0 where any of the 4 texels
// nearest the receiver is occluded (the penumbra lies on the lit side). A bias of frame.shadow.z
// texels plus frame.shadow.w texels per unit tan θ (at most 10) covers curved
// receivers and depth rounding; it only lets light through occluders that
// close. 1 beyond the last cascade and outside the map. The light-space
// position is computed per fragment from the interpolated world position, so it
// is perspective-correct.
fn shadow_term(p: vec3<f32>, ng: vec3<f32>) -> f32 {
    let count = u32(frame.shadow.x);
    let depth = dot(frame.view_depth.xyz, p) + frame.view_depth.w;
    var c = 0u;
    loop {
        if c >= count || depth <= frame.cascade_far[c] {
            break;
        }
        c += 1u;
    }
    if c >= count {
        return 1.0;
    }
    let texel = frame.cascade_texel[c];
    let scale = frame.cascade_depth[c];
    let l = frame.light_dir.xyz;
    let cos_t = max(dot(ng, l), 0.1);
    let tan_t = min(sqrt(max(1.0 - cos_t * cos_t, 0.0)) / cos_t, 10.0);
    // The receiver plane's depth per texel step in +u and +v (v runs down the
    // map, against the light's up).
    let dz_du = dot(ng, frame.light_right.xyz) / cos_t * texel * scale;
    let dz_dv = -dot(ng, frame.light_up.xyz) / cos_t * texel * scale;
    let bias = (frame.shadow.z + frame.shadow.w * tan_t) * texel * scale;
    let clip = frame.cascades[c] * vec4<f32>(p, 1.0);
    let uv = vec2<f32>(clip.x * 0.5 + 0.5, 0.5 - clip.y * 0.5);
    if any(uv < vec2<f32>(0.0)) || any(uv > vec2<f32>(1.0)) || clip.z > 1.0 {
        return 1.0;
    }
    let size = vec2<i32>(textureDimensions(shadow_map));
    let f = uv * vec2<f32>(size) - 0.5;
    let base = vec2<i32>(floor(f));
    let fr = f - floor(f);
    let wx = array<f32, 4>(1.0 - fr.x, 1.0, 1.0, fr.x);
    let wy = array<f32, 4>(1.0 - fr.y, 1.0, 1.0, fr.y);
    var lit = 0.0;
    var own_lit = 1.0;
    for (var j = 0; j < 4; j += 1) {
        for (var i = 0; i < 4; i += 1) {
            let at = clamp(base + vec2<i32>(i - 1, j - 1), vec2<i32>(0), size - 1);
            let centre = (vec2<f32>(at) + 0.5) / vec2<f32>(size);
            let off = vec2<f32>(f32(i - 1), f32(j - 1)) - fr;
            let z = clip.z + dz_du * off.x + dz_dv * off.y - bias;
            // 1 where z ≤ the texel's stored depth.
            let s = textureSampleCompareLevel(shadow_map, shadow_point_sampler, centre, i32(c), z);
            lit += s * wx[i] * wy[j];
            if i >= 1 && i <= 2 && j >= 1 && j <= 2 {
                own_lit = min(own_lit, s);
            }
        }
    }
    // A receiver any of whose 4 nearest texels is occluded stays dark: within a
    // texel of an occluder's silhouette the map cannot tell, and where nothing
    // lies behind that edge (a floor meeting a wall, a room's corner from
    // inside) the kernel would let light in that cannot reach the point.
    // Shadows grow by at most a texel; contact shadows hold.
    return select(lit / 9.0, 0.0, own_lit == 0.0);
}

// PCF: 3×3 taps one texel apart of the 2×2 bilinear comparison in layer
// `layer` of `map` at uv, against depth z.
fn pcf(map: texture_depth_2d_array, layer: i32, uv: vec2<f32>, z: f32) -> f32 {
    let step = 1.0 / vec2<f32>(textureDimensions(map));
    var lit = 0.0;
    for (var j = -1; j <= 1; j += 1) {
        for (var i = -1; i <= 1; i += 1) {
            let at = uv + vec2<f32>(f32(i), f32(j)) * step;
            lit += textureSampleCompareLevel(map, shadow_sampler, at, layer, z);
        }
    }
    return lit / 9.0;
}

// Spot maps' bias in texels: constant and per unit tan θ (the 2×2 bilinear
// taps reach 2 texels, the stored depth is a texel's centre: 2.5, and a margin).
const SPOT_DEPTH_BIAS: f32 = 1.0;
const SPOT_SLOPE_BIAS: f32 = 3.0;

// Visibility of spot light `l` at p (unit normal n, unit wi towards the light at
// distance r): p moved towards the light by a constant + slope bias (the
// receiver-plane depth of a perspective map is not linear), in texels of the
// spot's map at that distance, then PCF. 1 outside its map.
fn spot_shadow(l: Punctual, p: vec3<f32>, n: vec3<f32>, wi: vec3<f32>, r: f32) -> f32 {
    let layer = i32(l.intensity.w);
    let cos_t = clamp(dot(n, wi), 1e-4, 1.0);
    let tan_t = min(sqrt(1.0 - cos_t * cos_t) / cos_t, 10.0);
    let texel = l.cone.w * r;
    let q = p + wi * ((SPOT_DEPTH_BIAS + SPOT_SLOPE_BIAS * tan_t) * texel);
    let clip = frame.spot_view_proj[layer] * vec4<f32>(q, 1.0);
    if clip.w <= 0.0 {
        return 1.0;
    }
    let ndc = clip.xyz / clip.w;
    let uv = vec2<f32>(ndc.x * 0.5 + 0.5, 0.5 - ndc.y * 0.5);
    if any(uv < vec2<f32>(0.0)) || any(uv > vec2<f32>(1.0)) || ndc.z > 1.0 {
        return 1.0;
    }
    return pcf(spot_shadow_map, layer, uv, ndc.z);
}

const PROBES_PER_ROW: u32 = 64u;
// kiln_scene::probes::VISIBILITY_SIDE.
const VIS_SIDE: u32 = 16u;
const PROBE_NORMAL_BIAS: f32 = 0.05;

// Octahedral map of a unit direction to [0, 1]² (kiln_scene::probes::octahedral).
fn octahedral(d0: vec3<f32>) -> vec2<f32> {
    let d = d0 / max(abs(d0.x) + abs(d0.y) + abs(d0.z), 1e-20);
    var p = vec2<f32>(d.x, d.z);
    if d.y < 0.0 {
        let s = select(vec2<f32>(-1.0), vec2<f32>(1.0), vec2<f32>(d.x, d.z) >= vec2<f32>(0.0));
        p = vec2<f32>(1.0 - abs(d.z), 1.0 - abs(d.x)) * s;
    }
    return p * 0.5 + 0.5;
}

// SH irradiance at n of probe i (kiln_scene::probes::sh_irradiance).
fn probe_irradiance(i: u32, n: vec3<f32>) -> vec3<f32> {
    let at = vec2<i32>(i32((i % PROBES_PER_ROW) * 9u), i32(i / PROBES_PER_ROW));
    let w = array<f32, 9>(
        0.886227,
        2.0 * 0.511664 * n.y,
        2.0 * 0.511664 * n.z,
        2.0 * 0.511664 * n.x,
        2.0 * 0.429043 * n.x * n.y,
        2.0 * 0.429043 * n.y * n.z,
        0.743125 * n.z * n.z - 0.247708,
        2.0 * 0.429043 * n.x * n.z,
        0.429043 * (n.x * n.x - n.y * n.y),
    );
    var e = vec3<f32>(0.0);
    for (var k = 0; k < 9; k += 1) {
        e += textureLoad(probe_sh, at + vec2<i32>(k, 0), 0).rgb * w[k];
    }
    return e;
}

// E/π at p (unit normal n) from the light probes of its grid cell: trilinear ×
// validity × ((1 + cos)/2)² + 0.2 × Chebyshev visibility³, normalised
// (kiln_runtime::scene::ProbeData::irradiance).
fn probe_light(p: vec3<f32>, n: vec3<f32>) -> vec3<f32> {
    let counts = vec3<i32>(draw.probe_counts.xyz);
    let origin = draw.probe_grid.xyz;
    let spacing = draw.probe_grid.w;
    let q = p + n * (PROBE_NORMAL_BIAS * spacing);
    let cell = (q - origin) / spacing;
    let base = clamp(vec3<i32>(floor(cell)), vec3<i32>(0), max(counts - 2, vec3<i32>(0)));
    let f = clamp(cell - vec3<f32>(base), vec3<f32>(0.0), vec3<f32>(1.0));
    var sum = vec3<f32>(0.0);
    var wsum = 0.0;
    for (var corner = 0; corner < 8; corner += 1) {
        let o = vec3<i32>(corner & 1, (corner >> 1u) & 1, (corner >> 2u) & 1);
        let idx = min(base + o, counts - 1);
        let i = u32(idx.x + counts.x * (idx.y + counts.y * idx.z));
        let valid = textureLoad(probe_sh, vec2<i32>(i32((i % PROBES_PER_ROW) * 9u), i32(i / PROBES_PER_ROW)), 0).a;
        if valid <= 0.0 {
            continue;
        }
        let tri3 = select(vec3<f32>(1.0) - f, f, o == vec3<i32>(1));
        let tri = tri3.x * tri3.y * tri3.z;
        var w = tri;
        let to_probe = origin + vec3<f32>(idx) * spacing - q;
        let dist = length(to_probe);
        if dist > 1e-6 * spacing {
            let dir = to_probe / dist;
            let c = 0.5 * (1.0 + dot(dir, n));
            w *= c * c + 0.2;
            let uv = octahedral(-dir) * f32(VIS_SIDE);
            let t = min(vec2<i32>(uv), vec2<i32>(i32(VIS_SIDE) - 1));
            let block = vec2<i32>(i32((i % PROBES_PER_ROW) * VIS_SIDE), i32((i / PROBES_PER_ROW) * VIS_SIDE));
            let m = textureLoad(probe_visibility, block + t, 0).rg;
            if dist > m.x {
                let v = max(abs(m.y - m.x * m.x), 1e-4 * spacing * spacing);
                let cheb = v / (v + (dist - m.x) * (dist - m.x));
                w *= cheb * cheb * cheb;
            }
        }
        w = max(w, 1e-6 * tri);
        sum += probe_irradiance(i, n) * w;
        wsum += w;
    }
    if wsum <= 0.0 {
        return vec3<f32>(0.0);
    }
    return max(sum / wsum, vec3<f32>(0.0)) * INV_PI;
}

// The point and spot lights at p: Σ I·cos θ/r² × window × falloff × shadow / π.
// n: the mapped normal; n_surface: the surface's, for the bias; uv: the
// light-map uv (the shadow mask) when `lightmapped`.
fn punctual_light(p: vec3<f32>, n: vec3<f32>, n_surface: vec3<f32>, uv: vec2<f32>, lightmapped: bool) -> vec3<f32> {
    var sum = vec3<f32>(0.0);
    for (var i = 0u; i < u32(frame.counts.x); i += 1u) {
        let l = frame.punctual[i];
        let to = l.position.xyz - p;
        let r2 = max(dot(to, to), 1e-12);
        let r = sqrt(r2);
        let wi = to / r;
        let cos_l = dot(n, wi);
        if cos_l <= 0.0 {
            continue;
        }
        var k = 1.0 / r2;
        if l.position.w > 0.0 {
            let q = r / l.position.w;
            k *= clamp(1.0 - q * q * q * q, 0.0, 1.0);
        }
        if l.direction.w > 0.0 {
            let a = clamp(dot(l.direction.xyz, -wi) * l.cone.x + l.cone.y, 0.0, 1.0);
            k *= a * a;
        }
        if k <= 0.0 {
            continue;
        }
        var shadow = 1.0;
        if l.intensity.w >= 0.0 {
            shadow = spot_shadow(l, p, n_surface, wi, r);
        }
        let channel = i32(l.cone.z);
        if channel >= 0 && lightmapped {
            shadow = min(shadow, textureSampleLevel(shadowmask_texture, lightmap_sampler, uv, 0.0)[channel]);
        }
        sum += l.intensity.rgb * (k * cos_l * shadow * INV_PI);
    }
    return sum;
}

const INV_PI: f32 = 0.31830988618379067;
const LUMINANCE: vec3<f32> = vec3<f32>(0.2126, 0.7152, 0.0722);
const MAX_DIRECTIONAL_GAIN: f32 = 8.0;

// E(n')/π of one channel from its L0 and L1 (kiln_runtime::directional_irradiance):
// a uniform sky over the surface's hemisphere (share L0 − w) plus one distant
// light from d (share w), fitted exactly to (L0, L1); n the surface normal, np
// the mapped one.
fn directional_irradiance(l0: f32, l1: vec3<f32>, n: vec3<f32>, np: vec3<f32>) -> f32 {
    if l0 <= 0.0 {
        return max(l0, 0.0);
    }
    let a = dot(l1, n);
    let b = length(l1 - n * a);
    let big_a = a - (2.0 / 3.0) * l0;
    let w = clamp(0.3 * (4.0 * big_a + sqrt(36.0 * big_a * big_a + 20.0 * b * b)), 0.0, l0);
    let sky = (l0 - w) * 0.5 * (1.0 + dot(n, np));
    let d = l1 - n * ((2.0 / 3.0) * (l0 - w));
    let along_n = dot(d, n);
    var gain = 0.0;
    if along_n > 0.0 {
        gain = min(max(dot(d, np), 0.0) / along_n, MAX_DIRECTIONAL_GAIN);
    }
    return max(sky, 0.0) + w * gain;
}

// Layer k of the directional image at atlas uv: v clamped to the layer's texel
// centres, so bilinear filtering never reads the next layer.
fn dir_layer(uv: vec2<f32>, k: u32, layers: u32) -> vec3<f32> {
    let h = f32(textureDimensions(lightmap_texture).y);
    let v = clamp(uv.y, 0.5 / h, 1.0 - 0.5 / h);
    let at = vec2<f32>(uv.x, (v + f32(k)) / f32(layers));
    return textureSampleLevel(lightmap_dir_texture, lightmap_sampler, at, 0.0).rgb;
}

// The direction the probe is read along for a ray from p along r: towards
// where r leaves the probe's box, seen from the probe (Lagarde and Zanuttini
// 2012); r itself without a box. kiln_runtime::ReflectionData::lookup_direction.
fn reflection_direction(p: vec3<f32>, r: vec3<f32>) -> vec3<f32> {
    if draw.reflection_box_min.w == 0.0 {
        return r;
    }
    let inv = 1.0 / r;
    let far = max((draw.reflection_box_max.xyz - p) * inv, (draw.reflection_box_min.xyz - p) * inv);
    let t = min(min(far.x, far.y), far.z);
    if !(t > 0.0) || t > 3.0e38 {
        return r;
    }
    let d = p + r * t - draw.reflection_position.xyz;
    if dot(d, d) <= 0.0 {
        return r;
    }
    return normalize(d);
}

// Karis's split-sum environment BRDF in Lazarov's fit: (scale, bias) of F0.
fn env_brdf(roughness: f32, n_dot_v: f32) -> vec2<f32> {
    let c0 = vec4<f32>(-1.0, -0.0275, -0.572, 0.022);
    let c1 = vec4<f32>(1.0, 0.0425, 1.04, -0.04);
    let r = roughness * c0 + c1;
    let a004 = min(r.x * r.x, exp2(-9.28 * n_dot_v)) * r.x + r.y;
    return vec2<f32>(-1.04, 1.04) * a004 + r.zw;
}

@fragment
fn fs_main(in: VertexOut, @builtin(front_facing) front: bool) -> @location(0) vec4<f32> {
    // Double-sided surfaces seen from behind shade with the flipped normal.
    let mirrored = draw.flags.z != 0u;
    let side = select(-1.0, 1.0, front != mirrored);
    var n = in.normal * side;
    let n_surface = normalize(n);
    // The triangle's plane (derivatives: here, in uniform control flow).
    var ng = cross(dpdx(in.world), dpdy(in.world));
    if dot(ng, ng) > 0.0 {
        ng = normalize(ng) * select(-1.0, 1.0, dot(ng, n_surface) >= 0.0);
    } else {
        ng = n_surface;
    }
    if draw.flags.y != 0u {
        let t = in.tangent.xyz * side;
        let b = in.tangent.w * select(1.0, -1.0, mirrored) * cross(n, t);
        var s = textureSample(normal_texture, material_sampler, in.uv0).xyz * 2.0 - 1.0;
        s = vec3<f32>(s.xy * draw.emissive.a, s.z);
        n = s.x * t + s.y * b + s.z * n;
    }
    n = normalize(n);
    let base = draw.base_color * textureSample(base_color_texture, material_sampler, in.uv0);
    // glTF alphaMode MASK: the cut-out parts are not there.
    if draw.material.w >= 0.0 && base.a < draw.material.w {
        discard;
    }
    var light = vec3<f32>(0.0);
    if PROBES && draw.probe_counts.w != 0u {
        light = probe_light(in.world, n);
    }
    if draw.flags.x != 0u {
        let so = draw.lightmap_scale_offset;
        let uv = in.uv1 * so.xy + so.zw;
        light = textureSampleLevel(lightmap_texture, lightmap_sampler, uv, 0.0).rgb;
        let layers = draw.flags.w;
        if layers > 0u && frame.params.y > 0.0 {
            var l1r: vec3<f32>;
            var l1g: vec3<f32>;
            var l1b: vec3<f32>;
            if layers == 3u {
                let x = dir_layer(uv, 0u, 3u);
                let y = dir_layer(uv, 1u, 3u);
                let z = dir_layer(uv, 2u, 3u);
                l1r = vec3<f32>(x.r, y.r, z.r);
                l1g = vec3<f32>(x.g, y.g, z.g);
                l1b = vec3<f32>(x.b, y.b, z.b);
            } else {
                let lum = dot(light, LUMINANCE);
                var k = vec3<f32>(0.0);
                if lum > 0.0 {
                    k = dir_layer(uv, 0u, 1u) / lum;
                }
                l1r = k * light.r;
                l1g = k * light.g;
                l1b = k * light.b;
            }
            light = vec3<f32>(
                directional_irradiance(light.r, l1r, n_surface, n),
                directional_irradiance(light.g, l1g, n_surface, n),
                directional_irradiance(light.b, l1b, n_surface, n),
            );
        }
    }
    if REALTIME && frame.light_dir.w > 0.0 {
        let cos_l = max(dot(n, frame.light_dir.xyz), 0.0);
        var shadow = 1.0;
        if cos_l > 0.0 {
            shadow = shadow_term(in.world, ng);
            let channel = i32(frame.shadow.y);
            if channel >= 0 && draw.flags.x != 0u {
                let so = draw.lightmap_scale_offset;
                let mask = textureSampleLevel(shadowmask_texture, lightmap_sampler, in.uv1 * so.xy + so.zw, 0.0);
                shadow = min(shadow, mask[channel]);
            }
        }
        light += frame.light_color.rgb * cos_l * shadow * INV_PI;
    }
    if REALTIME && frame.counts.x > 0.0 {
        let so = draw.lightmap_scale_offset;
        light += punctual_light(in.world, n, n_surface, in.uv1 * so.xy + so.zw, draw.flags.x != 0u);
    }
    let emission = draw.emissive.rgb * textureSample(emissive_texture, material_sampler, in.uv0).rgb;
    var colour = base.rgb * light + emission;
    if REFLECT && draw.reflection_position.w > 0.0 {
        let mr = textureSample(metallic_roughness_texture, material_sampler, in.uv0);
        let metallic = clamp(draw.material.x * mr.b, 0.0, 1.0);
        let roughness = clamp(draw.material.y * mr.g, 0.0, 1.0);
        let v = normalize(frame.camera.xyz - in.world);
        let r = reflect(-v, n);
        let lod = roughness * (draw.reflection_position.w - 1.0);
        // Cube maps are left-handed (KTX2's, Bevy's): world (x, y, z) is at (x, y, −z).
        let d = reflection_direction(in.world, r);
        let pre = textureSampleLevel(reflection_cube, reflection_sampler, vec3<f32>(d.xy, -d.z), lod).rgb;
        let ab = env_brdf(roughness, clamp(dot(n, v), 0.0, 1.0));
        let f0 = mix(vec3<f32>(0.04), base.rgb, metallic);
        colour = base.rgb * (1.0 - metallic) * light + emission + pre * (f0 * ab.x + ab.y);
    }
    return vec4<f32>(colour * frame.params.x, select(1.0, clamp(base.a, 0.0, 1.0), BLEND));
}
