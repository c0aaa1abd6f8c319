//! Show a Kiln light-map bake in Bevy.
//!
//! ```text
//! kiln bake lightmap fixtures/demo/demo.gltf --out out/demo --encoding ktx2
//! cargo run --manifest-path examples/bevy/Cargo.toml -- out/demo demo.gltf
//! ```
//!
//! The bake's directory is the asset root. Each glTF node whose extras carry
//! `kiln_lightmap` gets Bevy's `Lightmap` on its mesh entities: the KTX2 copy of
//! its atlas (RGBA16F, which wgpu filters everywhere; Rgba32Float is not
//! filterable on every backend), and `uv_rect` from its `scale_offset` (Bevy's
//! rect and Kiln's atlas both have their origin at the top left). Bevy adds
//! `lightmap × lightmap_exposure × diffuse_color` and multiplies all light by the
//! camera's exposure, so the camera gets `Exposure { ev100: -log2(1.2) }`
//! (factor 1) and the materials `lightmap_exposure = 1`: the picture is
//! `base × E/π`, as in `kiln preview`. The glTF's punctual lights are already in
//! the map, so the ones Bevy spawns from KHR_lights_punctual are removed.
//!
//! Probes, when the bake has them: `probes-bevy.ktx2` (`--probes`) becomes an
//! `IrradianceVolume` light probe over the grid, and each reflection probe
//! (`--reflection-probe`, probe nodes) an `EnvironmentMapLight` light probe of
//! its two cube maps (Kiln's cube maps are left-handed, as Bevy reads them),
//! over its box, or over everything without one. Neither adds diffuse light to
//! light-mapped meshes, whose light maps hold it already.

use bevy::{
    gltf::GltfExtras,
    pbr::{Lightmap, irradiance_volume::IrradianceVolume},
    prelude::*,
    render::camera::Exposure,
};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (dir, gltf) = match args.as_slice() {
        [flag, dir] if flag == "--check" => std::process::exit(check(dir)),
        [dir, gltf] => (dir.clone(), gltf.clone()),
        _ => {
            eprintln!("usage: kiln-bevy-example BAKE_DIR STEM.gltf | --check BAKE_DIR");
            std::process::exit(2);
        }
    };
    App::new()
        .add_plugins(DefaultPlugins.set(AssetPlugin {
            file_path: dir.clone(),
            ..default()
        }))
        .insert_resource(Bake { dir, gltf })
        .add_systems(Startup, (setup, spawn_probes))
        .add_systems(Update, (attach_kiln_lightmaps, remove_baked_lights))
        .run();
}

/// `--check DIR`: load every KTX2 file of a bake with Bevy's own loader (no
/// window, no GPU) and insist on what the light probes need of each: 3D for
/// the irradiance volume, cube maps for the reflection probes, 2D for the
/// light maps. The exit status: 0 when all load as that, 1 otherwise.
fn check(dir: &str) -> i32 {
    use bevy::render::render_resource::{TextureDimension, TextureViewDimension};
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .map(|d| {
            d.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default();
    names.retain(|n| n.ends_with(".ktx2"));
    names.sort();
    let mut failed = names.is_empty();
    for name in &names {
        let bytes = std::fs::read(std::path::Path::new(dir).join(name)).unwrap_or_default();
        let image = bevy::image::ktx2_buffer_to_image(&bytes, bevy::image::CompressedImageFormats::NONE, false);
        let view = |i: &Image| i.texture_view_descriptor.as_ref().and_then(|v| v.dimension);
        let ok = match &image {
            Ok(i) if name == "probes-bevy.ktx2" => i.texture_descriptor.dimension == TextureDimension::D3,
            Ok(i) if name.starts_with("reflection-") => view(i) == Some(TextureViewDimension::Cube),
            Ok(i) => i.texture_descriptor.dimension == TextureDimension::D2,
            Err(_) => false,
        };
        match &image {
            Ok(i) => println!(
                "{name}: {:?} {:?}, {} levels, {:?}: {}",
                i.texture_descriptor.size,
                view(i).unwrap_or(TextureViewDimension::D2),
                i.texture_descriptor.mip_level_count,
                i.texture_descriptor.format,
                if ok { "ok" } else { "NOT what a probe needs" }
            ),
            Err(e) => println!("{name}: Bevy cannot load it: {e}"),
        }
        failed |= !ok;
    }
    i32::from(failed)
}

/// The bake's directory (the asset root) and its glTF, relative to it.
#[derive(Resource)]
struct Bake {
    dir: String,
    gltf: String,
}

fn setup(mut commands: Commands, assets: Res<AssetServer>, bake: Res<Bake>) {
    commands.spawn(SceneRoot(
        assets.load(GltfAssetLabel::Scene(0).from_asset(bake.gltf.clone())),
    ));
    // The camera of the README's demo picture, exposure factor 1.
    commands.spawn((
        Camera3d::default(),
        Projection::Perspective(PerspectiveProjection {
            fov: 49f32.to_radians(),
            ..default()
        }),
        Transform::from_xyz(0.0, 1.5, 5.6).looking_at(Vec3::new(0.0, 1.5, 0.0), Vec3::Y),
        Exposure {
            ev100: -(1.2f32).log2(),
        },
    ));
}

/// Attach Kiln's atlases to the meshes of nodes whose extras carry `kiln_lightmap`.
fn attach_kiln_lightmaps(
    mut commands: Commands,
    assets: Res<AssetServer>,
    nodes: Query<(Entity, &GltfExtras, Option<&Children>), Added<GltfExtras>>,
    meshes: Query<&MeshMaterial3d<StandardMaterial>>,
    mut materials: ResMut<Assets<StandardMaterial>>,
) {
    for (node, extras, children) in &nodes {
        let Ok(v) = serde_json::from_str::<serde_json::Value>(&extras.value) else {
            continue;
        };
        let Some(lm) = v.get("kiln_lightmap") else {
            continue;
        };
        let atlas = lm["atlas"].as_u64().unwrap_or(0);
        let so: Vec<f32> = lm["scale_offset"]
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(|x| x.as_f64().map(|x| x as f32))
            .collect();
        let [sx, sy, ox, oy] = so[..] else {
            continue;
        };
        let rect = Rect::new(ox, oy, ox + sx, oy + sy);
        let image = assets.load(format!("lightmap-{atlas}.ktx2"));
        // A node's primitives are its child entities (the node itself may be one).
        let entities = std::iter::once(node).chain(children.into_iter().flat_map(|c| c.iter()));
        for e in entities {
            let Ok(material) = meshes.get(e) else {
                continue;
            };
            if let Some(m) = materials.get_mut(&material.0) {
                m.lightmap_exposure = 1.0;
            }
            commands.entity(e).insert(Lightmap {
                image: image.clone(),
                uv_rect: rect,
                bicubic_sampling: false,
            });
        }
    }
}

/// A bake file beside the glTF, as JSON (None when the bake has none).
fn bake_json(dir: &str, name: &str) -> Option<serde_json::Value> {
    let bytes = std::fs::read(std::path::Path::new(dir).join(name)).ok()?;
    serde_json::from_slice(&bytes).ok()
}

fn vec3(v: &serde_json::Value) -> Option<Vec3> {
    let a: Vec<f32> = v
        .as_array()?
        .iter()
        .filter_map(|x| x.as_f64().map(|x| x as f32))
        .collect();
    (a.len() == 3).then(|| Vec3::new(a[0], a[1], a[2]))
}

/// The bake's light probes and reflection probes as Bevy light probes.
fn spawn_probes(mut commands: Commands, assets: Res<AssetServer>, bake: Res<Bake>) {
    let dir = &bake.dir;
    if let Some(p) = bake_json(dir, "probes.json") {
        // docs/CONVENTIONS.md, "Light probes": the unit cube over the probes' cells.
        let g = &p["grid"];
        if let (Some(origin), Some(spacing)) = (vec3(&g["origin"]), g["spacing"].as_f64()) {
            let counts = vec3(&g["counts"]).unwrap_or(Vec3::ONE);
            let size = counts * spacing as f32;
            let centre = origin - Vec3::splat(spacing as f32 * 0.5) + size * 0.5;
            commands.spawn((
                LightProbe,
                IrradianceVolume {
                    voxels: assets.load("probes-bevy.ktx2"),
                    intensity: 1.0,
                    affects_lightmapped_meshes: false,
                },
                Transform::from_translation(centre).with_scale(size),
            ));
        }
    }
    let Some(r) = bake_json(dir, "reflections.json") else {
        return;
    };
    for probe in r["probes"].as_array().into_iter().flatten() {
        let (Some(uri), Some(diffuse)) = (probe["uri"].as_str(), probe["diffuse"].as_str()) else {
            continue;
        };
        let transform = match (vec3(&probe["box"][0]), vec3(&probe["box"][1])) {
            (Some(lo), Some(hi)) => Transform::from_translation((lo + hi) * 0.5).with_scale(hi - lo),
            _ => Transform::from_translation(vec3(&probe["position"]).unwrap_or(Vec3::ZERO))
                .with_scale(Vec3::splat(1.0e4)),
        };
        commands.spawn((
            LightProbe,
            EnvironmentMapLight {
                diffuse_map: assets.load(diffuse.to_string()),
                specular_map: assets.load(uri.to_string()),
                intensity: 1.0,
                affects_lightmapped_mesh_diffuse: false,
                ..default()
            },
            transform,
        ));
    }
}

/// The bake already holds the glTF's punctual lights.
fn remove_baked_lights(
    mut commands: Commands,
    lights: Query<Entity, Or<(Added<PointLight>, Added<SpotLight>, Added<DirectionalLight>)>>,
) {
    for e in &lights {
        commands.entity(e).despawn();
    }
}
