//! Reflection probes as baked and read (docs/CONVENTIONS.md, "Reflection
//! probes"): the one type of `reflections.json`, the MIP-level ↔ roughness
//! convention of the prefiltered cube maps, and the GGX terms that the baker's
//! prefilter and the runtime's CPU reference share.
//!
//! Each probe is a KTX2 cube map ([`crate::ktx`], faces in [`crate::cube`]'s
//! order) of the radiance arriving at the probe's point: level 0 the mirror
//! image, level m of L the GGX-prefiltered one for perceptual roughness
//! r = m/(L − 1) (α = r²), Bevy's mapping (`lod = roughness × (levels − 1)`).

use crate::probes::SH_COEFFS;
use glam::Vec3;

/// The `format` of a [`ReflectionFile`].
pub const REFLECTION_FORMAT: &str = "kiln-reflections-1";
/// Most reflection probes one bake holds.
pub const MAX_REFLECTION_PROBES: usize = 256;
/// Largest face side (texels).
pub const MAX_REFLECTION_SIZE: u32 = 2048;
/// The smallest face of a MIP chain (texels): below it a face no longer
/// resolves a roughness-1 lobe's shape.
pub const SMALLEST_FACE: u32 = 4;

/// `reflections.json`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ReflectionFile {
    /// Always "kiln-reflections-1".
    pub format: String,
    pub probes: Vec<ReflectionProbe>,
}

/// One reflection probe.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ReflectionProbe {
    /// The node's name, or `probe<i>` for `--reflection-probe`.
    pub name: String,
    /// World point the cube map is seen from.
    pub position: [f32; 3],
    /// Face side of level 0, texels.
    pub size: u32,
    /// MIP levels in the file (level m: perceptual roughness m/(levels − 1)).
    pub levels: u32,
    /// The KTX2 file beside this one.
    pub uri: String,
    /// World box [min, max] its reflections are parallax-corrected against.
    #[serde(rename = "box", default, skip_serializing_if = "Option::is_none")]
    pub parallax_box: Option<[[f32; 3]; 2]>,
    /// SH L2 of the radiance arriving at the probe (three.js order, as light
    /// probes: [`crate::probes::sh_irradiance`] gives its irradiance).
    pub sh: [[f32; 3]; SH_COEFFS],
    /// Rays per level-0 texel.
    pub samples: u32,
    /// The probe's diffuse cube map beside this file ([`diffuse_cube`]), for
    /// engines that take one (Bevy's `EnvironmentMapLight::diffuse_map`).
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub diffuse: String,
}

/// Face side of a probe's diffuse cube map.
pub const DIFFUSE_SIZE: u32 = 32;

/// A probe's diffuse light as a cube map of `size`² faces, one level: each
/// texel the E/π its SH gives a surface facing the texel's world direction
/// ([`crate::cube::cube_to_world`]), clamped at 0; the Lambertian map that
/// Bevy's `EnvironmentMapLight` reads beside the specular one.
pub fn diffuse_cube(sh: &[[f32; 3]; SH_COEFFS], size: u32) -> crate::ktx::Image {
    let s = size as usize;
    let texels = (0..crate::cube::FACES * s * s)
        .map(|i| {
            let (face, x, y) = (i / (s * s), i % s, (i / s) % s);
            let n = crate::cube::cube_to_world(crate::cube::texel_direction(face, x, y, s));
            (crate::probes::sh_irradiance(sh, n) / std::f32::consts::PI)
                .max(Vec3::ZERO)
                .extend(1.0)
                .to_array()
        })
        .collect();
    crate::ktx::Image {
        width: size,
        height: size,
        depth: 1,
        faces: 6,
        levels: vec![texels],
    }
}

impl ReflectionFile {
    /// Check what a reader relies on: the format, 1..=[`MAX_REFLECTION_PROBES`]
    /// probes, sizes and level counts in range, finite numbers, a box that
    /// holds its probe, file names without directories.
    pub fn validate(&self) -> Result<(), String> {
        if self.format != REFLECTION_FORMAT {
            return Err(format!("format {:?}, expected {REFLECTION_FORMAT:?}", self.format));
        }
        if self.probes.is_empty() || self.probes.len() > MAX_REFLECTION_PROBES {
            return Err(format!("{} probes: 1..={MAX_REFLECTION_PROBES}", self.probes.len()));
        }
        for (i, p) in self.probes.iter().enumerate() {
            let at = |m: String| format!("probe {i} '{}': {m}", p.name);
            if p.size == 0 || p.size > MAX_REFLECTION_SIZE || p.levels != levels_for(p.size) {
                return Err(at(format!(
                    "size {} with {} levels: size 1..={MAX_REFLECTION_SIZE}, levels {}",
                    p.size,
                    p.levels,
                    levels_for(p.size.clamp(1, MAX_REFLECTION_SIZE))
                )));
            }
            let finite = p.position.iter().chain(p.sh.iter().flatten()).all(|v| v.is_finite());
            if !finite {
                return Err(at("a position or SH value is not a finite number".into()));
            }
            if let Some([lo, hi]) = p.parallax_box {
                let inside = (0..3).all(|k| lo[k] <= p.position[k] && p.position[k] <= hi[k]);
                if !(lo.iter().chain(&hi).all(|v| v.is_finite()) && inside) {
                    return Err(at(format!("box {lo:?}..{hi:?} must be finite and hold the probe")));
                }
            }
            let bare = |u: &str| !(u.contains(['/', '\\']) || u.starts_with('.'));
            if p.uri.is_empty() || !bare(&p.uri) || !bare(&p.diffuse) {
                return Err(at(format!(
                    "uri {:?} and diffuse {:?} must name files beside reflections.json",
                    p.uri, p.diffuse
                )));
            }
        }
        Ok(())
    }
}

impl ReflectionProbe {
    /// Whether `image` is this probe's cube map: 6 faces of `size`², `levels`
    /// levels of the right sizes, every texel finite.
    pub fn check_cube(&self, image: &crate::ktx::Image) -> Result<(), String> {
        image.check()?;
        if image.faces != 6 || image.width != self.size || image.levels.len() != self.levels as usize {
            return Err(format!(
                "{} faces of {}² in {} levels; probe '{}' is 6 of {}² in {}",
                image.faces,
                image.width,
                image.levels.len(),
                self.name,
                self.size,
                self.levels
            ));
        }
        if image.levels.iter().flatten().flatten().any(|v| !v.is_finite()) {
            return Err(format!("probe '{}': a texel is NaN or Inf", self.name));
        }
        Ok(())
    }
}

/// MIP levels of a face of `size` texels: down to [`SMALLEST_FACE`] (one level
/// for faces no larger).
pub fn levels_for(size: u32) -> u32 {
    let mut levels = 1;
    while (size >> levels) >= SMALLEST_FACE {
        levels += 1;
    }
    levels
}

/// Perceptual roughness of level `level` of `levels`.
pub fn level_roughness(level: u32, levels: u32) -> f32 {
    if levels <= 1 {
        return 0.0;
    }
    level as f32 / (levels - 1) as f32
}

/// The GGX (Trowbridge–Reitz) normal distribution D(h) at cos θ_h = `n_dot_h`
/// for α = roughness² (Walter et al., "Microfacet Models for Refraction", 2007).
pub fn ggx_d(n_dot_h: f32, alpha: f32) -> f32 {
    let a2 = (alpha * alpha).max(1e-12);
    let d = n_dot_h * n_dot_h * (a2 - 1.0) + 1.0;
    a2 / (std::f32::consts::PI * d * d)
}

/// The split-sum environment BRDF (Karis, "Real Shading in Unreal Engine 4",
/// 2013) in Lazarov's analytic fit ("Getting More Physical in Call of Duty:
/// Black Ops II", 2013): the scale and bias of F0 that, times the prefiltered
/// radiance, give the specular light at perceptual `roughness` and n·v.
pub fn env_brdf(roughness: f32, n_dot_v: f32) -> (f32, f32) {
    let c0 = [-1.0, -0.0275, -0.572, 0.022];
    let c1 = [1.0, 0.0425, 1.04, -0.04];
    let r: [f32; 4] = std::array::from_fn(|k| roughness * c0[k] + c1[k]);
    let a004 = (r[0] * r[0]).min((-9.28 * n_dot_v).exp2()) * r[0] + r[1];
    (-1.04 * a004 + r[2], 1.04 * a004 + r[3])
}

/// The specular light of a surface of base colour `base`, `metallic` and
/// perceptual `roughness` seeing `prefiltered` (the probe's radiance along the
/// reflected direction at that roughness's level), and its diffuse weight:
/// F0 = mix(0.04, base, metallic), specular = prefiltered × (F0·A + B), diffuse
/// colour = base × (1 − metallic).
pub fn shade_specular(base: Vec3, metallic: f32, roughness: f32, n_dot_v: f32, prefiltered: Vec3) -> (Vec3, Vec3) {
    let f0 = Vec3::splat(0.04).lerp(base, metallic);
    let (a, b) = env_brdf(roughness, n_dot_v.clamp(0.0, 1.0));
    (prefiltered * (f0 * a + Vec3::splat(b)), base * (1.0 - metallic))
}

/// A reflection-probe file that cannot be read: the file and the problem.
pub type ReadError = (std::path::PathBuf, String);

/// Read `reflections.json` at `path` and every cube map it names, each file's
/// size checked before it is read, every texel finite. Errors name the file.
pub fn read(path: &std::path::Path) -> Result<(ReflectionFile, Vec<crate::ktx::Image>), ReadError> {
    let bad = |p: &std::path::Path, m: String| (p.to_path_buf(), m);
    let read_bounded = |p: &std::path::Path, limit: u64| -> Result<Vec<u8>, ReadError> {
        let len = std::fs::metadata(p)
            .map_err(|e| bad(p, format!("cannot be read: {e}")))?
            .len();
        if len > limit {
            return Err(bad(p, format!("{len} bytes: more than {limit} expected")));
        }
        std::fs::read(p).map_err(|e| bad(p, format!("cannot be read: {e}")))
    };
    let bytes = read_bounded(path, (MAX_REFLECTION_PROBES as u64 + 1) * 4096)?;
    let file: ReflectionFile = serde_json::from_slice(&bytes).map_err(|e| bad(path, e.to_string()))?;
    file.validate().map_err(|m| bad(path, m))?;
    let dir = path.parent().unwrap_or(std::path::Path::new("."));
    let mut cubes = Vec::with_capacity(file.probes.len());
    for p in &file.probes {
        let cube_path = dir.join(&p.uri);
        // Six faces of 8-byte texels, the chain at most 4/3 of level 0, plus headers.
        let limit = 6 * 8 * (p.size as u64).pow(2) * 4 / 3 + 4096;
        let bytes = read_bounded(&cube_path, limit)?;
        let image = crate::ktx::read_rgba16f(&bytes, p.size).map_err(|m| bad(&cube_path, m))?;
        p.check_cube(&image).map_err(|m| bad(&cube_path, m))?;
        cubes.push(image);
    }
    Ok((file, cubes))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_stop_at_the_smallest_face_and_roughness_spans_zero_to_one() {
        assert_eq!(levels_for(1), 1);
        assert_eq!(levels_for(4), 1);
        assert_eq!(levels_for(8), 2);
        assert_eq!(levels_for(128), 6);
        assert_eq!(levels_for(256), 7);
        assert_eq!(level_roughness(0, 6), 0.0);
        assert_eq!(level_roughness(5, 6), 1.0);
        assert_eq!(level_roughness(0, 1), 0.0);
    }

    #[test]
    fn ggx_d_integrates_to_one_over_projected_microfacets() {
        // ∫ D(h) cos θ_h dω_h = 1 for every α (the normalisation of a microfacet
        // distribution), by the midpoint rule in cos θ.
        for alpha in [0.05f32, 0.3, 1.0] {
            let n = 200_000;
            let total: f64 = (0..n)
                .map(|i| {
                    let c = (i as f64 + 0.5) / n as f64;
                    ggx_d(c as f32, alpha) as f64 * c * 2.0 * std::f64::consts::PI / n as f64
                })
                .sum();
            assert!((total - 1.0).abs() < 2e-3, "α {alpha}: {total}");
        }
    }

    #[test]
    fn the_environment_brdf_reflects_a_mirror_fully_and_keeps_rough_dielectrics_dim() {
        // A smooth metal seen head-on returns the radiance it reflects (within the fit's 1 %).
        let (spec, diffuse) = shade_specular(Vec3::ONE, 1.0, 0.0, 1.0, Vec3::splat(2.0));
        assert!((spec - Vec3::splat(2.0)).abs().max_element() < 0.02, "{spec}");
        assert_eq!(diffuse, Vec3::ZERO);
        // A rough dielectric head-on: F0 = 0.04 times ~1, plus a small bias.
        let (spec, diffuse) = shade_specular(Vec3::splat(0.5), 0.0, 1.0, 1.0, Vec3::ONE);
        assert!(spec.x > 0.0 && spec.x < 0.06, "{spec}");
        assert_eq!(diffuse, Vec3::splat(0.5));
    }
}
