//! Scene → bake-frame triangle soup.
//!
//! Every instance's triangles are transformed to world space in f64, then into a
//! *bake frame* centred on the scene's bounds and scaled so that the largest
//! extent is 1. The bake runs in that frame, so a scene 1e5 units from the origin keeps full
//! f32 precision, and every length the baker uses (ray offsets, unocclusion
//! distances) is relative to the scene. Light-map values do not depend on the frame:
//! emission, sky and directional lights are scale-free, and point/spot
//! intensities are rescaled by 1/scale² (irradiance I/r² is unchanged).

use glam::{DMat3, DVec3, Vec2, Vec3};
use kiln_scene::Scene;

/// Bake frame: `world = center + scale · bake`.
#[derive(Debug, Clone, Copy)]
pub struct Frame {
    pub center: DVec3,
    pub scale: f64,
}

impl Frame {
    /// The frame centred on the union of the scenes' bounds, scaled to their largest extent.
    pub fn enclosing(scenes: &[&Scene]) -> Frame {
        let mut b: Option<(DVec3, DVec3)> = None;
        for s in scenes {
            if let Some((lo, hi)) = s.world_bounds() {
                b = Some(b.map_or((lo, hi), |(l, h)| (l.min(lo), h.max(hi))));
            }
        }
        match b {
            Some((lo, hi)) => {
                let ext = (hi - lo).max_element();
                Frame {
                    center: (lo + hi) * 0.5,
                    scale: if ext > 0.0 && ext.is_finite() { ext } else { 1.0 },
                }
            }
            None => Frame {
                center: DVec3::ZERO,
                scale: 1.0,
            },
        }
    }

    pub fn to_bake(&self, p: DVec3) -> Vec3 {
        ((p - self.center) / self.scale).as_vec3()
    }
}

/// The part of a material the integrator reads, resolved once.
#[derive(Debug, Clone)]
pub struct BakeMaterial {
    /// Linear albedo, clamped to [0, 1] per channel so no surface gains energy.
    pub albedo: Vec3,
    pub albedo_texture: Option<usize>,
    pub emission: Vec3,
    pub emission_texture: Option<usize>,
    pub double_sided: bool,
    /// glTF `alphaMode`, and the alpha factor in [0, 1] that the albedo
    /// texture's alpha multiplies (see [`crate::lightmap::alpha`]).
    pub alpha_mode: kiln_scene::AlphaMode,
    pub alpha: f32,
}

/// Where a bake triangle came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct TriSource {
    pub instance: u32,
    pub primitive: u32,
    /// Triangle index within the primitive.
    pub triangle: u32,
}

/// Per-triangle shading data, read at ray hits and texel samples.
#[derive(Debug, Clone, Copy)]
pub struct TriShading {
    /// Unit shading normals at the three vertices (bake frame).
    pub n: [Vec3; 3],
    /// Unit geometric normal on the front (counter-clockwise in world space) side.
    pub ng: Vec3,
    pub uv0: [Vec2; 3],
    pub material: u32,
}

/// Which texture-coordinate set a texel stage reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UvSet {
    /// TEXCOORD_1 (light maps; `None` on triangles without it).
    Lightmap,
    /// TEXCOORD_0 (material textures, normal maps).
    Material,
}

/// All bakeable triangles of a scene in the bake frame.
pub struct Geometry {
    pub frame: Frame,
    pub positions: Vec<[Vec3; 3]>,
    pub shading: Vec<TriShading>,
    /// Light-map UVs as authored (before any instance's scale_offset).
    pub uv1: Vec<Option<[Vec2; 3]>>,
    pub source: Vec<TriSource>,
    /// Triangle areas in the bake frame.
    pub area: Vec<f32>,
    pub materials: Vec<BakeMaterial>,
    /// Triangles skipped as degenerate (zero area, repeated vertices, slivers).
    pub degenerate: usize,
}

/// A triangle whose area is below this fraction of its longest edge squared is a
/// sliver (aspect ratio beyond ~10⁷): nothing samples it reliably, so it is skipped.
const SLIVER: f64 = 1e-7;

/// The scene's materials as the integrator reads them, and a default (white,
/// single-sided) material last.
fn bake_materials(scene: &Scene) -> Vec<BakeMaterial> {
    let mut materials: Vec<BakeMaterial> = scene
        .materials
        .iter()
        .map(|m| BakeMaterial {
            albedo: m.base_color.truncate().clamp(Vec3::ZERO, Vec3::ONE),
            albedo_texture: m.base_color_texture.map(|t| t.texture),
            emission: m.emissive,
            emission_texture: m.emissive_texture.map(|t| t.texture),
            double_sided: m.double_sided,
            alpha_mode: m.alpha_mode,
            alpha: m.base_color.w.clamp(0.0, 1.0),
        })
        .collect();
    materials.push(BakeMaterial {
        albedo: Vec3::ONE,
        albedo_texture: None,
        emission: Vec3::ZERO,
        emission_texture: None,
        double_sided: false,
        alpha_mode: kiln_scene::AlphaMode::Opaque,
        alpha: 1.0,
    });

    materials
}

/// The (unnormalised) world-space cross product of a triangle's edges, or None for a
/// degenerate triangle: repeated vertices, non-finite, zero area or a sliver.
fn non_degenerate(idx: [u32; 3], wp: [DVec3; 3]) -> Option<DVec3> {
    let e1 = wp[1] - wp[0];
    let e2 = wp[2] - wp[0];
    let cross = e1.cross(e2);
    let longest = e1
        .length_squared()
        .max(e2.length_squared())
        .max((wp[2] - wp[1]).length_squared());
    let repeated = idx[0] == idx[1] || idx[1] == idx[2] || idx[0] == idx[2];
    let bad = repeated || !cross.is_finite() || cross.length() <= SLIVER * longest || longest == 0.0;
    (!bad).then_some(cross)
}

impl Geometry {
    pub fn build(scene: &Scene) -> Geometry {
        Geometry::build_in(scene, Frame::enclosing(&[scene]))
    }

    /// Build in a given frame (several scenes baked against each other share one).
    pub fn build_in(scene: &Scene, frame: Frame) -> Geometry {
        let materials = bake_materials(scene);
        let default_material = (materials.len() - 1) as u32;
        let mut g = Geometry {
            frame,
            positions: Vec::new(),
            shading: Vec::new(),
            uv1: Vec::new(),
            source: Vec::new(),
            area: Vec::new(),
            materials,
            degenerate: 0,
        };
        // Every triangle's slot up front (degenerate ones are few): no copies
        // while the arrays grow (a 326k-triangle mesh moved 50 MB in them).
        let tris: usize = scene
            .instances
            .iter()
            .flat_map(|inst| &scene.meshes[inst.mesh].primitives)
            .map(|p| p.triangles.len())
            .sum();
        g.positions.reserve(tris);
        g.shading.reserve(tris);
        g.uv1.reserve(tris);
        g.source.reserve(tris);
        g.area.reserve(tris);
        crate::mem::huge_pages(&g.positions);
        crate::mem::huge_pages(&g.shading);
        crate::mem::huge_pages(&g.uv1);
        crate::mem::huge_pages(&g.source);
        crate::mem::huge_pages(&g.area);
        for (ii, inst) in scene.instances.iter().enumerate() {
            let m3 = DMat3::from_mat4(inst.world);
            let flip = m3.determinant() < 0.0;
            let normal_m = m3.inverse().transpose();
            for (pi, prim) in scene.meshes[inst.mesh].primitives.iter().enumerate() {
                let material = prim
                    .material
                    .filter(|&m| m < scene.materials.len())
                    .map_or(default_material, |m| m as u32);
                for (ti, tri) in prim.triangles.iter().enumerate() {
                    // glTF §3.7.2.1: a negative determinant flips the winding.
                    let idx = if flip { [tri[0], tri[2], tri[1]] } else { *tri };
                    let wp = idx.map(|i| inst.world.transform_point3(prim.positions[i as usize].as_dvec3()));
                    let Some(cross) = non_degenerate(idx, wp) else {
                        g.degenerate += 1;
                        continue;
                    };
                    let ng = cross.normalize().as_vec3();
                    let n = match &prim.normals {
                        Some(ns) => idx.map(|i| {
                            let v = (normal_m * ns[i as usize].as_dvec3()).as_vec3();
                            v.try_normalize().unwrap_or(ng)
                        }),
                        None => [ng; 3],
                    };
                    let uv0 = prim
                        .uv0
                        .as_ref()
                        .map_or([Vec2::ZERO; 3], |uv| idx.map(|i| uv[i as usize]));
                    let uv1 = prim.uv1.as_ref().map(|uv| idx.map(|i| uv[i as usize]));
                    let p = wp.map(|w| frame.to_bake(w));
                    let area = 0.5 * (p[1] - p[0]).cross(p[2] - p[0]).length();
                    g.positions.push(p);
                    g.shading.push(TriShading { n, ng, uv0, material });
                    g.uv1.push(uv1);
                    g.source.push(TriSource {
                        instance: ii as u32,
                        primitive: pi as u32,
                        triangle: ti as u32,
                    });
                    g.area.push(area);
                }
            }
        }
        g
    }

    pub fn len(&self) -> usize {
        self.positions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// Position and unit shading normal at barycentrics (b1, b2).
    #[inline]
    pub fn surface(&self, tri: u32, b1: f32, b2: f32) -> (Vec3, Vec3) {
        (self.point(tri, b1, b2), self.normal(tri, b1, b2))
    }

    /// Position at barycentrics (b1, b2): [`Self::surface`]'s, for callers
    /// that need no normal (its square root and division).
    #[inline]
    pub fn point(&self, tri: u32, b1: f32, b2: f32) -> Vec3 {
        let p = &self.positions[tri as usize];
        p[0] * (1.0 - b1 - b2) + p[1] * b1 + p[2] * b2
    }

    /// Unit shading normal at barycentrics (b1, b2) (the geometric normal
    /// where the interpolated one vanishes): [`Self::surface`]'s.
    #[inline]
    pub fn normal(&self, tri: u32, b1: f32, b2: f32) -> Vec3 {
        let s = &self.shading[tri as usize];
        (s.n[0] * (1.0 - b1 - b2) + s.n[1] * b1 + s.n[2] * b2)
            .try_normalize()
            .unwrap_or(s.ng)
    }

    /// Triangle `tri`'s uvs in `set`.
    #[inline]
    pub fn uv(&self, set: UvSet, tri: usize) -> Option<[Vec2; 3]> {
        match set {
            UvSet::Lightmap => self.uv1[tri],
            UvSet::Material => Some(self.shading[tri].uv0),
        }
    }

    #[inline]
    pub fn uv0(&self, tri: u32, b1: f32, b2: f32) -> Vec2 {
        let s = &self.shading[tri as usize];
        s.uv0[0] * (1.0 - b1 - b2) + s.uv0[1] * b1 + s.uv0[2] * b2
    }
}
