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

use bevy::{gltf::GltfExtras, pbr::Lightmap, prelude::*, render::camera::Exposure};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (dir, gltf) = match args.as_slice() {
        [dir, gltf] => (dir.clone(), gltf.clone()),
        _ => {
            eprintln!("usage: kiln-bevy-example BAKE_DIR STEM.gltf");
            std::process::exit(2);
        }
    };
    App::new()
        .add_plugins(DefaultPlugins.set(AssetPlugin {
            file_path: dir,
            ..default()
        }))
        .insert_resource(Bake(gltf))
        .add_systems(Startup, setup)
        .add_systems(Update, (attach_kiln_lightmaps, remove_baked_lights))
        .run();
}

/// The bake's glTF, relative to the asset root.
#[derive(Resource)]
struct Bake(String);

fn setup(mut commands: Commands, assets: Res<AssetServer>, bake: Res<Bake>) {
    commands.spawn(SceneRoot(
        assets.load(GltfAssetLabel::Scene(0).from_asset(bake.0.clone())),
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

/// The bake already holds the glTF's punctual lights.
fn remove_baked_lights(
    mut commands: Commands,
    lights: Query<Entity, Or<(Added<PointLight>, Added<SpotLight>, Added<DirectionalLight>)>>,
) {
    for e in &lights {
        commands.entity(e).despawn();
    }
}
