//! Kiln's baker: light maps and normal maps.
//!
//! The crate is laid out as the pipelines it runs. Data flows one way:
//!
//! ```text
//! texel/     shared texel stages, both bake kinds
//!            geometry (scene → bake frame) → placement → coverage → raster (UV set)
//!            → driver (parallel texel loop, progress) → dilate (gutters, per chart)
//! trace/     the BVH (the only module that knows obvhs) and the per-texel samplers
//! lightmap/  settings → plan (receivers, unwrap, authored, quality) → lights
//!            → integrate (+ adaptive) → reduce (stats, error, dilation) → output; check
//! normal/    NormalJob (height | mesh | procedural) → height / mesh / procedural → encode
//! mapping    projection mappings (planar, box, cylindrical, spherical) → glTF out
//! io/        the typed Manifest, images, glTF out (no bake kind inside)
//! ```
//!
//! The light-map bake never imports from the normal bake or back: what both need
//! lives in `texel/`, `trace/` and `io/`, which import neither. The library never prints: progress goes
//! through [`Progress`], problems come back as [`BakeError`] or as warnings in the
//! results.
//!
//! ```no_run
//! use kiln_bake::{bake_lightmap, LightmapSettings, NoProgress};
//! let scene = kiln_scene::load("fixtures/demo/demo.gltf".as_ref()).unwrap();
//! let bake = bake_lightmap(&scene, &LightmapSettings::default(), &NoProgress).unwrap();
//! kiln_bake::lightmap::output::write(&scene, &bake, "out/demo".as_ref()).unwrap();
//! ```

#![deny(rustdoc::broken_intra_doc_links)]

mod error;
pub mod io;
pub mod lightmap;
pub mod mapping;
mod mem;
pub mod normal;
pub mod texel;
pub mod trace;

pub use error::BakeError;
pub use lightmap::{
    Atlas, AtlasStats, BakeStats, Estimator, Indirect, LightmapBake, LightmapSettings, Plan, Skipped, SkippedLight,
    SkippedNode, Timings, bake_lightmap, plan_layout,
};
pub use texel::driver::{NoProgress, Progress};

/// Scenes built in unit tests.
#[cfg(test)]
mod test_scene {
    use glam::DMat4;
    use kiln_scene::{Instance, Mesh, Primitive, Scene, SourceFormat};

    /// One mesh of `prims` (default material) in one instance placed by `world`.
    pub fn scene_of(prims: Vec<Primitive>, world: DMat4) -> Scene {
        Scene {
            path: "test.gltf".into(),
            format: SourceFormat::Gltf,
            meshes: vec![Mesh {
                name: "m".into(),
                primitives: prims,
            }],
            instances: vec![Instance {
                node: 0,
                name: "n".into(),
                mesh: 0,
                world,
                flags: Default::default(),
            }],
            materials: vec![],
            textures: vec![],
            lights: vec![],
            cameras: vec![],
            reflection_probes: vec![],
            light_probes: vec![],
            files: vec![],
            warnings: vec![],
        }
    }
}
