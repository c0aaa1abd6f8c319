//! Directional light maps: the first spherical-harmonic band (L1) of each
//! texel's incident light beside its irradiance (L0), so a normal map answers to
//! baked light (docs/CONVENTIONS.md, "Directional light maps").
//!
//! What a texel stores, per colour channel, are the first two moments of its
//! cosine-weighted incident radiance G(ω) = L(ω)·max(0, n·ω)/π over the sphere,
//! in world space:
//! - L0 = ∫ G dω = E(n)/π: exactly today's light map (the same estimator, the
//!   same bits), so a reader that ignores L1 sees the non-directional bake;
//! - L1 = ∫ G ω dω: a vector with |L1| ≤ L0 (its direction the mean arrival
//!   direction of the light, its length how directional the light is).
//!
//! These are the SH L0 and L1 projections of G up to the constant factors of Y₀₀
//! and Y₁ₘ (Godot 4 LightmapGI projects cosine-distributed rays the same way).
//! Each path sample adds its contribution c (already weighted by cos/π/pdf and
//! MIS) to L0 and c·ω to L1, with ω the direction it arrived from at the texel:
//! a light's shadow ray for next-event estimation, the first bounce's direction
//! for everything the path gathers after it. Weighting by the cosine keeps the
//! L1 estimator's variance bounded (an estimate of the radiance's own moments
//! would divide by cos θ and have infinite variance under cosine sampling).
//!
//! The runtime reconstructs E(n′)/π for a normal-mapped normal n′ from L0 and
//! L1 (the formula is in docs/CONVENTIONS.md and in `kiln-runtime`'s reference
//! shading); this module only accumulates and lays out the data.

use glam::Vec3;

/// `--directional`: what a bake stores of the light's direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Directional {
    /// `mono-sh` when a light-mapped instance has a normal-mapped material (the
    /// only surfaces L1 changes), else `none`: a scene without normal maps
    /// pays nothing. The default.
    #[default]
    Auto,
    /// L0 only: `lightmap-<i>.exr` as before directional maps existed.
    None,
    /// L0 RGB plus one L1 vector of the luminance, shared by the channels (each
    /// channel's L1 is its L0 times L1_Y / L0_Y): `lightmap-<i>-dir.exr` RGB.
    MonoSh,
    /// L0 RGB plus an L1 vector per channel: `lightmap-<i>-dir.exr` holds three
    /// layers stacked vertically (x, y, z components, each RGB).
    Sh,
}

impl Directional {
    pub fn is_none(&self) -> bool {
        *self == Directional::None
    }

    /// What manifests written before the setting existed baked.
    pub fn none() -> Directional {
        Directional::None
    }

    /// The mode a bake of `scene` with light maps placed as `placements`
    /// writes: `Auto` resolved, the others as they are.
    pub fn resolve(self, scene: &kiln_scene::Scene, placements: &[crate::texel::placement::Placement]) -> Directional {
        if self != Directional::Auto {
            return self;
        }
        let normal_mapped = placements.iter().any(|p| {
            let mesh = &scene.meshes[scene.instances[p.instance as usize].mesh];
            mesh.primitives.iter().any(|p| {
                p.material
                    .and_then(|m| scene.materials.get(m))
                    .is_some_and(|m| m.normal_texture.is_some())
            })
        });
        if normal_mapped {
            Directional::MonoSh
        } else {
            Directional::None
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Directional::Auto => "auto",
            Directional::None => "none",
            Directional::MonoSh => "mono-sh",
            Directional::Sh => "sh",
        }
    }

    /// Layers of the `-dir` image: 0 (no file), 1 or 3.
    pub fn layers(self) -> usize {
        match self {
            Directional::Auto | Directional::None => 0,
            Directional::MonoSh => 1,
            Directional::Sh => 3,
        }
    }
}

/// Rec. 709 luminance weights (the same as the runtime's).
pub const LUMINANCE: Vec3 = Vec3::new(0.2126, 0.7152, 0.0722);

/// L1 of one texel, per colour channel: `x` holds the x components of the red,
/// green and blue L1 vectors, and so on.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct L1 {
    pub x: Vec3,
    pub y: Vec3,
    pub z: Vec3,
}

impl L1 {
    pub const ZERO: L1 = L1 {
        x: Vec3::ZERO,
        y: Vec3::ZERO,
        z: Vec3::ZERO,
    };

    /// Add contribution `c` (RGB) arriving from unit direction `w`.
    #[inline]
    pub fn add(&mut self, c: Vec3, w: Vec3) {
        self.x += c * w.x;
        self.y += c * w.y;
        self.z += c * w.z;
    }

    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.z.is_finite()
    }

    /// The L1 vector of one channel (0 red, 1 green, 2 blue).
    pub fn channel(&self, c: usize) -> Vec3 {
        Vec3::new(self.x[c], self.y[c], self.z[c])
    }

    /// The luminance's L1 vector (`mono-sh`).
    pub fn luminance(&self) -> Vec3 {
        Vec3::new(self.x.dot(LUMINANCE), self.y.dot(LUMINANCE), self.z.dot(LUMINANCE))
    }
}

impl std::ops::Add for L1 {
    type Output = L1;
    #[inline]
    fn add(self, o: L1) -> L1 {
        L1 {
            x: self.x + o.x,
            y: self.y + o.y,
            z: self.z + o.z,
        }
    }
}

impl std::ops::Sub for L1 {
    type Output = L1;
    #[inline]
    fn sub(self, o: L1) -> L1 {
        L1 {
            x: self.x - o.x,
            y: self.y - o.y,
            z: self.z - o.z,
        }
    }
}

impl std::ops::Mul<f32> for L1 {
    type Output = L1;
    #[inline]
    fn mul(self, s: f32) -> L1 {
        L1 {
            x: self.x * s,
            y: self.y * s,
            z: self.z * s,
        }
    }
}

/// The `-dir` image of one atlas (`None`: no file): `mono-sh`, W×H RGBA with RGB
/// the luminance's L1 vector; `sh`, W×3H RGBA, rows [kH, (k+1)H) holding
/// component k (x, y, z) of the red, green and blue L1 vectors. A is the
/// texel's validity, as in the L0 image. `src[i]` is the texel whose value texel
/// i shows (the dilation of the L0 image), `l1` each texel's L1.
pub fn image(
    mode: Directional,
    w: usize,
    h: usize,
    src: &[u32],
    valid: &[bool],
    l1: &[Option<L1>],
) -> Option<Vec<[f32; 4]>> {
    let layers = mode.layers();
    if layers == 0 {
        return None;
    }
    let mut out = vec![[0.0f32; 4]; w * h * layers];
    for i in 0..w * h {
        let Some(d) = src.get(i).filter(|&&j| j != u32::MAX).and_then(|&j| l1[j as usize]) else {
            continue;
        };
        let a = if valid[i] { 1.0 } else { 0.0 };
        match mode {
            Directional::MonoSh => {
                let v = d.luminance();
                out[i] = [v.x, v.y, v.z, a];
            }
            _ => {
                for (k, c) in [d.x, d.y, d.z].into_iter().enumerate() {
                    out[k * w * h + i] = [c.x, c.y, c.z, a];
                }
            }
        }
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_layers_hold_the_components_of_each_channel() {
        let mut d = L1::ZERO;
        d.add(Vec3::new(1.0, 2.0, 3.0), Vec3::new(0.0, 0.6, 0.8));
        let l1 = vec![Some(d), None];
        let sh = image(Directional::Sh, 2, 1, &[0, 0], &[true, false], &l1).unwrap();
        assert_eq!(sh.len(), 6);
        // Layer y (rows 1..2), texel 0: the y components 0.6 × (1, 2, 3).
        assert_eq!(sh[2], [0.6, 1.2, 1.8000001, 1.0]);
        // Texel 1 is dilated from texel 0 and invalid.
        assert_eq!(sh[5][3], 0.0);
        assert_eq!(sh[5][2], sh[4][2]);
        let mono = image(Directional::MonoSh, 2, 1, &[0, u32::MAX], &[true, false], &l1).unwrap();
        let y = LUMINANCE.dot(Vec3::new(1.0, 2.0, 3.0));
        assert!((mono[0][1] - 0.6 * y).abs() < 1e-6 && (mono[0][2] - 0.8 * y).abs() < 1e-6);
        assert_eq!(mono[1], [0.0; 4]);
        assert!(image(Directional::None, 2, 1, &[0, 0], &[true, true], &l1).is_none());
    }
}
