//! OBJ + MTL import through tobj: Kd, map_Kd, Ke, map_Ke, d and map_d (alpha), and normal maps.
//!
//! OBJ carries one UV set, so OBJ geometry has no light-map UVs of its own. Its
//! `vt` are material UVs whose v axis points up; Kiln flips them to glTF's
//! top-left origin on import.

use crate::{
    AlphaMode, Instance, Location, Material, Mesh, Primitive, Scene, SceneError, SourceFormat, Texture, TextureRef,
    Wrap, check_finite,
};
use glam::{DMat4, Vec2, Vec3, Vec4};
use std::collections::HashMap;
use std::path::Path;

pub(crate) fn load(path: &Path) -> Result<Scene, SceneError> {
    let base = path.parent().unwrap_or(Path::new(".")).to_path_buf();
    let mut files = Vec::new();
    let mut warnings = Vec::new();
    let (models, mtl) = parse(path, &base, &mut files, &mut warnings)?;
    let mut textures = Vec::new();
    let materials = materials(path, &mtl, &base, &mut textures, &mut files, &mut warnings)?;
    let primitives = models
        .iter()
        .enumerate()
        .map(|(mi, model)| primitive(path, mi, model, materials.len()))
        .collect::<Result<Vec<_>, _>>()?;
    let name = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let meshes = vec![Mesh {
        name: name.clone(),
        primitives,
    }];
    let instances = vec![Instance {
        node: 0,
        name,
        mesh: 0,
        world: DMat4::IDENTITY,
        flags: Default::default(),
    }];
    Ok(Scene {
        path: path.to_path_buf(),
        format: SourceFormat::Obj,
        meshes,
        instances,
        materials,
        textures,
        lights: Vec::new(),
        cameras: Vec::new(),
        reflection_probes: Vec::new(),
        light_probes: Vec::new(),
        files,
        warnings,
    })
}

/// The OBJ's models and its material libraries (default materials, with a
/// warning, when a library cannot be read). Libraries read are added to `files`.
fn parse(
    path: &Path,
    base: &Path,
    files: &mut Vec<crate::SourceFile>,
    warnings: &mut Vec<String>,
) -> Result<(Vec<tobj::Model>, Vec<tobj::Material>), SceneError> {
    let opts = tobj::LoadOptions {
        triangulate: true,
        single_index: true,
        ..Default::default()
    };
    // Read the OBJ ourselves so a missing file is an I/O error, not a parse error.
    let (text, source) = crate::SourceFile::read(path).map_err(|error| SceneError::Io {
        path: path.to_path_buf(),
        error,
    })?;
    files.push(source);
    let mut reader = std::io::BufReader::new(&text[..]);
    let mtl_files = std::cell::RefCell::new(Vec::new());
    let mtl_named = std::cell::Cell::new(false);
    let mtl_problems = std::cell::RefCell::new(Vec::new());
    let loaded = crate::isolate(|| {
        tobj::load_obj_buf(&mut reader, &opts, |p| {
            let full = base.join(p);
            mtl_named.set(true);
            let (bytes, source) = crate::SourceFile::read(&full).map_err(|_| tobj::LoadError::OpenFileFailed)?;
            mtl_files.borrow_mut().push(source);
            if let Some(problem) = mtl_problem(&bytes) {
                mtl_problems.borrow_mut().push(format!("{}: {problem}", full.display()));
                return Err(tobj::LoadError::MaterialParseError);
            }
            tobj::load_mtl_buf(&mut std::io::BufReader::new(&bytes[..]))
        })
    })
    .map_err(|why| SceneError::Obj {
        path: path.to_path_buf(),
        message: format!("malformed input: the OBJ library failed reading it ({why})"),
    })?;
    let (models, mtl) = loaded.map_err(|e| SceneError::Obj {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let mtl_files = mtl_files.into_inner();
    let mtl_problems = mtl_problems.into_inner();
    let mtl = match mtl {
        Ok(m) => {
            files.extend(mtl_files);
            m
        }
        Err(e) => {
            if let Some(problem) = mtl_problems.first() {
                warnings.push(format!("{problem}; using default materials"));
            } else if mtl_named.get() {
                warnings.push(format!(
                    "{}: material library: {e}; using default materials",
                    path.display()
                ));
            }
            Vec::new()
        }
    };
    Ok((models, mtl))
}

/// What tobj 4.0 assumes of an MTL and does not check: a colour statement
/// (`Ka`, `Kd`, `Ks`, `Ke`) has three values (with fewer it panics on an
/// `unwrap`). The first line that breaks it, named.
fn mtl_problem(bytes: &[u8]) -> Option<String> {
    String::from_utf8_lossy(bytes)
        .lines()
        .enumerate()
        .find_map(|(i, line)| {
            let mut words = line.split_whitespace();
            let key = words.next()?;
            let n = words.count();
            (["Ka", "Kd", "Ks", "Ke"].contains(&key) && n < 3)
                .then(|| format!("line {}: {key} needs three numbers (R G B), got {n}", i + 1))
        })
}

/// A texture map statement of an MTL (`map_Kd -clamp on -s 2 2 wood.png`):
/// its file, whether `-clamp on` asks for clamped lookups, and the options
/// read past but not applied.
#[derive(Debug, PartialEq)]
struct MapStatement<'a> {
    file: &'a str,
    clamp: bool,
    /// `-bm`: the bump multiplier (a normal map's strength).
    bump: Option<f32>,
    /// `-imfchan`: the channel a scalar map (`map_d`) is read from.
    channel: Option<&'a str>,
    ignored: Vec<String>,
}

/// Split an MTL map statement into its options and its file name (which may
/// hold spaces), after the MTL specification (Wavefront, "MTL material
/// format", Lewis 1995: "-options args filename"). Options that change
/// nothing Kiln reads (`-blendu`, `-blendv`, `-boost`, `-texres`) are
/// skipped quietly; `-clamp on`, `-bm` and `-imfchan` are read; the rest
/// (`-o`, `-s`, `-t`, `-mm`, `-cc on`, `-type`) are named in `ignored`.
fn map_statement(statement: &str) -> MapStatement<'_> {
    let mut rest = statement.trim();
    let mut out = MapStatement {
        file: rest,
        clamp: false,
        bump: None,
        channel: None,
        ignored: Vec::new(),
    };
    // The next whitespace-separated word, and the text after it.
    fn word(s: &str) -> (&str, &str) {
        let s = s.trim_start();
        let end = s.find(char::is_whitespace).unwrap_or(s.len());
        (&s[..end], s[end..].trim_start())
    }
    loop {
        let (opt, after) = word(rest);
        if !opt.starts_with('-') || after.is_empty() {
            break;
        }
        // How many arguments: fixed, or up to three numbers (-o, -s, -t).
        let (fixed, numbers) = match opt {
            "-blendu" | "-blendv" | "-bm" | "-boost" | "-texres" | "-clamp" | "-cc" | "-imfchan" | "-type" => (1, 0),
            "-mm" => (2, 0),
            "-o" | "-s" | "-t" => (1, 2),
            // Not an option of the format: the file name itself begins here.
            _ => break,
        };
        let (mut args, mut tail) = (Vec::new(), after);
        for k in 0..fixed + numbers {
            let (a, t) = word(tail);
            if t.is_empty() || (k >= fixed && a.parse::<f32>().is_err()) {
                break;
            }
            args.push(a);
            tail = t;
        }
        if args.len() < fixed {
            break;
        }
        let on = args.first().is_some_and(|a| *a == "on");
        match opt {
            "-clamp" => out.clamp = on,
            "-bm" => out.bump = args[0].parse().ok(),
            "-imfchan" => out.channel = Some(args[0]),
            "-cc" if !on => {}
            "-blendu" | "-blendv" | "-boost" | "-texres" => {}
            _ => out.ignored.push(format!("{opt} {}", args.join(" "))),
        }
        rest = tail;
    }
    out.file = rest;
    out
}

/// Whether every texel's red, green and blue agree (to 8-bit rounding): a
/// height map rather than a normal map, which is never grey.
fn is_grey(t: &Texture) -> bool {
    t.texels()
        .all(|c| (c.x - c.y).abs() < 0.5 / 255.0 && (c.x - c.z).abs() < 0.5 / 255.0)
}

/// A dissolve map's opacity per texel: channel `-imfchan` where given (`r`,
/// `g`, `b`, `m` for matte: the alpha channel, `l` for luminance), else the
/// alpha channel where the image has one that is not 1 everywhere (an RGBA
/// image made for it, as Blender writes), else the luminance (Rec. 709
/// weights) of the values as stored: a grey mask. None for another channel
/// name.
fn opacity(t: &Texture, channel: Option<&str>) -> Option<Vec<f32>> {
    let luminance = |c: Vec4| (0.2126 * c.x + 0.7152 * c.y + 0.0722 * c.z).clamp(0.0, 1.0);
    let pick: fn(Vec4) -> f32 = match channel {
        Some("r") => |c| c.x.clamp(0.0, 1.0),
        Some("g") => |c| c.y.clamp(0.0, 1.0),
        Some("b") => |c| c.z.clamp(0.0, 1.0),
        Some("m") => |c| c.w,
        Some("l") => luminance,
        Some(_) => return None,
        None if t.texels().any(|c| c.w < 1.0) => |c| c.w,
        None => luminance,
    };
    Some(t.texels().map(pick).collect())
}

/// What a dissolve map is: a cut-out (at most one texel in ten between 0.1
/// and 0.9: leaves, fences, with soft edges) or a translucency map.
#[derive(Debug, Clone, Copy)]
enum DissolveMode {
    CutOut,
    Translucent,
}

impl DissolveMode {
    /// The alpha mode of a material with this map and dissolve `d`: a
    /// cut-out is MASK at glTF's default cutoff 0.5 unless `d` is below 1,
    /// which makes the whole surface translucent; a translucency map BLEND.
    fn with_d(self, d: f32) -> AlphaMode {
        match self {
            DissolveMode::CutOut if d >= 1.0 => AlphaMode::Mask { cutoff: 0.5 },
            _ => AlphaMode::Blend,
        }
    }
}

/// Base colour textures with a dissolve map as alpha, and what the map is, by
/// (colour texture, dissolve texture, `-imfchan`): see [`Maps::with_dissolve`].
type Dissolved = HashMap<(Option<usize>, usize, Option<String>), (usize, DissolveMode)>;

/// Loads an MTL material's texture maps: each decoded once per file, wrap
/// mode and encoding (`cache`: the index into `textures`, None where it could
/// not be read), its source file recorded, its problems warned about.
struct Maps<'a> {
    material: &'a str,
    base: &'a Path,
    cache: &'a mut HashMap<(String, bool, bool), Option<usize>>,
    dissolved: &'a mut Dissolved,
    textures: &'a mut Vec<Texture>,
    files: &'a mut Vec<crate::SourceFile>,
    warnings: &'a mut Vec<String>,
}

impl Maps<'_> {
    /// The texture of map statement `statement` under `key` (sRGB colour, or
    /// linear for a normal map or a dissolve map) and the statement's options
    /// (MTL's `-clamp`, `-bm`, …: see [`map_statement`]). A file that cannot
    /// be read leaves the material without the map, with a warning.
    fn load<'s>(&mut self, key: &str, statement: &'s str, srgb: bool) -> Option<(TextureRef, MapStatement<'s>)> {
        let mut map = map_statement(statement);
        if let Some(c) = map.channel.filter(|_| key != "map_d") {
            map.ignored.push(format!("-imfchan {c}"));
        }
        if !map.ignored.is_empty() {
            self.warnings.push(format!(
                "material '{}': {key} options {} are not applied",
                self.material,
                map.ignored.join(", ")
            ));
        }
        let t = map.file;
        let wrap = if map.clamp { Wrap::ClampToEdge } else { Wrap::Repeat };
        let idx = *self.cache.entry((t.to_string(), map.clamp, srgb)).or_insert_with(|| {
            let p = self.base.join(t);
            match crate::SourceFile::read(&p)
                .map_err(|e| e.to_string())
                .and_then(|(b, source)| Ok((Texture::decode(t, &b, srgb)?, source)))
            {
                Ok((mut tex, source)) => {
                    self.files.push(source);
                    (tex.wrap_s, tex.wrap_t) = (wrap, wrap);
                    self.textures.push(tex);
                    Some(self.textures.len() - 1)
                }
                Err(e) => {
                    let instead = match key {
                        "map_Kd" | "map_Ke" => format!("using {} alone", &key[4..]),
                        "map_d" => "using d alone".to_string(),
                        _ => "no normal map".to_string(),
                    };
                    self.warnings.push(format!(
                        "material '{}': {key} {}: {e}; {instead}",
                        self.material,
                        p.display()
                    ));
                    None
                }
            }
        });
        idx.map(|texture| (TextureRef { texture, tex_coord: 0 }, map))
    }

    /// The base colour texture with the material's dissolve map `map_d` (its
    /// opacity, see [`opacity`]) as its alpha, and the alpha mode it asks
    /// for (see [`DissolveMode`]); `colour` and no mode where there is no
    /// map or it cannot be read. The texture is `colour`'s texels with that
    /// alpha, or white where there is no colour map, at the size of whichever
    /// map has more texels (the other read bilinear at its texel centres)
    /// with `colour`'s wrap modes; made once per pair of maps.
    fn with_dissolve(
        &mut self,
        m: &tobj::Material,
        colour: Option<TextureRef>,
        d: f32,
    ) -> (Option<TextureRef>, Option<AlphaMode>) {
        let Some((map, statement)) = m.dissolve_texture.as_ref().and_then(|t| self.load("map_d", t, false)) else {
            return (colour, None);
        };
        let channel = statement.channel.map(str::to_string);
        let key = (colour.map(|c| c.texture), map.texture, channel);
        if let Some(&(texture, mode)) = self.dissolved.get(&key) {
            return (Some(TextureRef { texture, tex_coord: 0 }), Some(mode.with_d(d)));
        }
        let op = &self.textures[map.texture];
        let Some(alpha) = opacity(op, statement.channel) else {
            self.warnings.push(format!(
                "material '{}': map_d -imfchan {} is not a channel (r, g, b, m or l); using d alone",
                self.material,
                statement.channel.unwrap_or_default()
            ));
            return (colour, None);
        };
        let cut_out = alpha.iter().filter(|a| (0.1..=0.9).contains(*a)).count() * 10 <= alpha.len();
        let mode = if cut_out {
            DissolveMode::CutOut
        } else {
            DissolveMode::Translucent
        };
        // The larger map's size (so no more texels than one of them has), the
        // other map bilinear at its texel centres. Held in 8 bits, sRGB, as the
        // written glTF's image is: the colour map's own bytes where it has
        // them at that size, so an OBJ and the glTF Kiln writes of it bake
        // the same.
        let c = colour.map(|c| &self.textures[c.texture]);
        let (w, h) = match c {
            Some(c) if (c.width as u64 * c.height as u64) >= (op.width as u64 * op.height as u64) => {
                (c.width, c.height)
            }
            _ => (op.width, op.height),
        };
        let centre = |x: u32, y: u32| Vec2::new((x as f32 + 0.5) / w as f32, (y as f32 + 0.5) / h as f32);
        let same = |t: &Texture| (t.width, t.height) == (w, h);
        let unorm8 = |v: f32| (v.clamp(0.0, 1.0) * 255.0).round() as u8;
        let srgb8 = |v: f32| unorm8(crate::texture::linear_to_srgb(v));
        let alpha_map = crate::texture::AlphaMap::new(op.width, op.height, alpha, (op.wrap_s, op.wrap_t));
        let rgba = (0..h)
            .flat_map(|y| (0..w).map(move |x| (x, y)))
            .map(|(x, y)| {
                let i = (y * w + x) as usize;
                let rgb = match c {
                    None => [255; 3],
                    Some(c) if same(c) => match c.srgb8(i) {
                        Some(p) => [p[0], p[1], p[2]],
                        None => c.texel(i).truncate().to_array().map(srgb8),
                    },
                    Some(c) => c.sample_bilinear(centre(x, y)).truncate().to_array().map(srgb8),
                };
                let a = if same(op) {
                    alpha_map.value(i)
                } else {
                    alpha_map.sample_bilinear(centre(x, y))
                };
                [rgb[0], rgb[1], rgb[2], unorm8(a)]
            })
            .collect();
        let (wrap_s, wrap_t) = c.map_or((op.wrap_s, op.wrap_t), |c| (c.wrap_s, c.wrap_t));
        let name = match c {
            Some(c) => format!("{} with map_d {}", c.name, op.name),
            None => format!("map_d {}", op.name),
        };
        self.textures
            .push(Texture::from_rgba8(&name, w, h, rgba, true).with_wrap(wrap_s, wrap_t));
        let texture = self.textures.len() - 1;
        self.dissolved.insert(key, (texture, mode));
        (Some(TextureRef { texture, tex_coord: 0 }), Some(mode.with_d(d)))
    }
    /// The material's tangent-space normal map and its scale: `norm`, else
    /// `map_Bump` / `bump` where its image is one (they hold a height map in
    /// the original MTL format, a normal map from many exporters: Blender's
    /// writes its normal maps there). A grey image is a height map, not read.
    fn normal_map(&mut self, m: &tobj::Material) -> (Option<TextureRef>, f32) {
        let Some((key, statement)) = m
            .unknown_param
            .get("norm")
            .map(|t| ("norm", t))
            .or(m.normal_texture.as_ref().map(|t| ("map_Bump", t)))
        else {
            return (None, 1.0);
        };
        match self.load(key, statement, false) {
            Some((t, _)) if is_grey(&self.textures[t.texture]) => {
                self.warnings.push(format!(
                    "material '{}': {key} {} is a height (bump) map, which is not read; \
                     `kiln bake normal --height` makes a normal map of it",
                    self.material, self.textures[t.texture].name
                ));
                (None, 1.0)
            }
            // `-bm` scales the map's X and Y, as glTF's normalTexture.scale.
            Some((t, map)) => (Some(t), map.bump.filter(|b| b.is_finite()).unwrap_or(1.0)),
            None => (None, 1.0),
        }
    }
}

/// Kiln materials from MTL: Kd (and map_Kd, decoded once per file), Ke. A
/// colour that does not fit an f32 (`Kd 1e39 …`) is an error naming the
/// material; negative colours are held at 0.
fn materials(
    path: &Path,
    mtl: &[tobj::Material],
    base: &Path,
    textures: &mut Vec<Texture>,
    files: &mut Vec<crate::SourceFile>,
    warnings: &mut Vec<String>,
) -> Result<Vec<Material>, SceneError> {
    let mut tex_cache: HashMap<(String, bool, bool), Option<usize>> = HashMap::new();
    let mut dissolved = HashMap::new();
    let mut out = mtl
        .iter()
        .map(|m| {
            let kd = m.diffuse.unwrap_or([0.8, 0.8, 0.8]);
            let ke = m.emissive.unwrap_or([0.0; 3]);
            if let Some(key) = [("Kd", kd), ("Ke", ke)]
                .iter()
                .find_map(|(k, v)| v.iter().any(|x| !x.is_finite()).then_some(k))
            {
                return Err(SceneError::Obj {
                    path: path.to_path_buf(),
                    message: format!("material '{}': {key} is not a finite 32-bit float", m.name),
                });
            }
            let mut maps = Maps {
                material: &m.name,
                base,
                cache: &mut tex_cache,
                dissolved: &mut dissolved,
                textures: &mut *textures,
                files: &mut *files,
                warnings: &mut *warnings,
            };
            let base_color_texture = m
                .diffuse_texture
                .as_ref()
                .and_then(|t| maps.load("map_Kd", t, true))
                .map(|t| t.0);
            // map_Ke scales Ke, which is 1 where a file gives the map alone.
            let emissive_texture = m
                .unknown_param
                .get("map_Ke")
                .and_then(|t| maps.load("map_Ke", t, true))
                .map(|t| t.0);
            let (normal_texture, normal_scale) = maps.normal_map(m);
            let ke = match (m.emissive, &emissive_texture) {
                (None, Some(_)) => [1.0; 3],
                _ => ke,
            };
            let clean = |v: f32| v.max(0.0);
            // MTL's dissolve `d` is the surface's opacity: below 1 it passes
            // the rest of the light, as glTF's BLEND does with alpha = d
            // (Blender's importer reads it so). A dissolve map multiplies it.
            let d = m.dissolve.filter(|d| d.is_finite()).map_or(1.0, |d| d.clamp(0.0, 1.0));
            let (base_color_texture, dissolve_mode) = maps.with_dissolve(m, base_color_texture, d);
            let alpha_mode = dissolve_mode.unwrap_or(if d < 1.0 { AlphaMode::Blend } else { AlphaMode::Opaque });
            Ok(Material {
                name: m.name.clone(),
                base_color: Vec4::new(clean(kd[0]), clean(kd[1]), clean(kd[2]), d),
                base_color_texture,
                emissive: Vec3::from_array(ke.map(clean)),
                emissive_texture,
                normal_texture,
                normal_scale,
                // OBJ has no notion of face culling; treat its faces as single-sided
                // like glTF's default so back faces mark texels invalid.
                double_sided: false,
                alpha_mode,
                // MTL's Kd is a diffuse colour: a dielectric, fully rough.
                metallic: 0.0,
                roughness: 1.0,
                metallic_roughness_texture: None,
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    drop_unused(&mut out, textures);
    Ok(out)
}

/// Drops the textures no material uses (a dissolve map, once it is some
/// base colour texture's alpha) and renumbers the materials' references.
fn drop_unused(materials: &mut [Material], textures: &mut Vec<Texture>) {
    fn refs(m: &mut Material) -> impl Iterator<Item = &mut usize> {
        [
            &mut m.base_color_texture,
            &mut m.emissive_texture,
            &mut m.normal_texture,
            &mut m.metallic_roughness_texture,
        ]
        .into_iter()
        .flatten()
        .map(|t| &mut t.texture)
    }
    let mut used = vec![false; textures.len()];
    for m in materials.iter_mut() {
        for t in refs(m) {
            used[*t] = true;
        }
    }
    let mut new = vec![0; textures.len()];
    let mut next = 0;
    for (i, &u) in used.iter().enumerate() {
        new[i] = next;
        next += u as usize;
    }
    for m in materials.iter_mut() {
        for t in refs(m) {
            *t = new[*t];
        }
    }
    let mut keep = used.into_iter();
    textures.retain(|_| keep.next().unwrap_or(false));
}

/// One OBJ model as a primitive: finite positions, normals and (v-flipped) uvs,
/// indices in range.
fn primitive(path: &Path, mi: usize, model: &tobj::Model, materials: usize) -> Result<Primitive, SceneError> {
    let m = &model.mesh;
    let at = Location {
        file: path.to_path_buf(),
        mesh: Some((mi, model.name.clone())),
        primitive: Some(0),
        accessor: None,
    };
    let positions: Vec<Vec3> = m
        .positions
        .chunks_exact(3)
        .map(|c| Vec3::new(c[0], c[1], c[2]))
        .collect();
    check_finite(positions.iter().map(|p| p.to_array()), &at)?;
    let n = positions.len();
    let normals = (m.normals.len() == m.positions.len() && !m.normals.is_empty()).then(|| {
        m.normals
            .chunks_exact(3)
            .map(|c| Vec3::new(c[0], c[1], c[2]))
            .collect::<Vec<_>>()
    });
    if let Some(nr) = &normals {
        check_finite(nr.iter().map(|p| p.to_array()), &at)?;
    }
    let uv0 = (m.texcoords.len() / 2 == n && n > 0).then(|| {
        m.texcoords
            .chunks_exact(2)
            .map(|c| Vec2::new(c[0], 1.0 - c[1]))
            .collect::<Vec<_>>()
    });
    if let Some(uv) = &uv0 {
        check_finite(uv.iter().map(|p| p.to_array()), &at)?;
    }
    if let Some(i) = m.indices.iter().position(|&i| i as usize >= n) {
        return Err(SceneError::BadData {
            at: Box::new(at),
            problem: format!("face index {} out of range (vertex count {n})", m.indices[i]),
        });
    }
    Ok(Primitive {
        positions,
        normals,
        uv0,
        uv1: None,
        tangents: None,
        triangles: m.indices.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
        material: m.material_id.filter(|&i| i < materials),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn map_statements_split_into_options_and_a_file_name() {
        let m = |s| map_statement(s);
        // No options: the whole statement, spaces and all, is the file.
        assert_eq!(m("wood.png").file, "wood.png");
        assert_eq!(m("my wood.png").file, "my wood.png");
        // Skipped quietly, applied, and named.
        let a = m("-blendu off -bm 0.5 -clamp on wood.png");
        assert_eq!(
            (a.file, a.clamp, a.bump, a.ignored.len()),
            ("wood.png", true, Some(0.5), 0)
        );
        let b = m("-s 2 2 -o 0.5 -mm 0 1 -imfchan l textures/my wood.png");
        assert_eq!(b.file, "textures/my wood.png");
        assert!(!b.clamp);
        assert_eq!(b.ignored, ["-s 2 2", "-o 0.5", "-mm 0 1"]);
        assert_eq!(b.channel, Some("l"));
        // -s with three numbers, then a file whose name is a number.
        let c = m("-s 1 1 1 2.png");
        assert_eq!((c.file, c.ignored.as_slice()), ("2.png", &["-s 1 1 1".to_string()][..]));
        // A file that looks like an option but ends the statement, and an
        // unknown option, are file names.
        assert_eq!(m("-clamp").file, "-clamp");
        assert_eq!(m("-x wood.png").file, "-x wood.png");
        // `-cc off` changes nothing; `-cc on` is named.
        assert!(m("-cc off a.png").ignored.is_empty());
        assert_eq!(m("-cc on a.png").ignored, ["-cc on"]);
    }
}
