//! Light probes as baked and read (docs/CONVENTIONS.md, "Light probes"): the one
//! type of `probes.json` and `probes-visibility.bin`, the SH L2 basis and its
//! irradiance convolution, and the octahedral map of the visibility texels.
//!
//! SH: real spherical harmonics in three.js `SphericalHarmonics3`'s order and
//! normalisation, coefficients of *radiance* (c_k = ∫ L(ω) Y_k(ω) dω), so a
//! three.js `LightProbe` takes a probe's nine RGB coefficients as they are.
//! Irradiance E(n) = Σ Â_l c_k Y_k(n) with Â = (π, 2π/3, π/4) per band
//! (Ramamoorthi and Hanrahan, "An Efficient Representation for Irradiance
//! Environment Maps", 2001); the constants are three.js's `getIrradianceAt`.

use glam::{Vec2, Vec3};

/// SH L2: nine coefficients.
pub const SH_COEFFS: usize = 9;
/// Side of each probe's octahedral visibility map (texels): DDGI's 16, so a texel spans ~15°.
pub const VISIBILITY_SIDE: usize = 16;
/// Most probes a grid may hold.
pub const MAX_PROBES: usize = 1 << 16;

/// The real SH L2 basis at unit direction `d` (three.js `getBasisAt`).
pub fn sh_basis(d: Vec3) -> [f32; SH_COEFFS] {
    let (x, y, z) = (d.x, d.y, d.z);
    [
        0.282_095,
        0.488_603 * y,
        0.488_603 * z,
        0.488_603 * x,
        1.092_548 * x * y,
        1.092_548 * y * z,
        0.315_392 * (3.0 * z * z - 1.0),
        1.092_548 * x * z,
        0.546_274 * (x * x - y * y),
    ]
}

/// Irradiance E(n) at unit normal `n` from radiance coefficients `c` (three.js
/// `getIrradianceAt`): the clamped-cosine convolution of the SH, band by band.
pub fn sh_irradiance(c: &[[f32; 3]; SH_COEFFS], n: Vec3) -> Vec3 {
    let (x, y, z) = (n.x, n.y, n.z);
    let w = [
        0.886_227,
        2.0 * 0.511_664 * y,
        2.0 * 0.511_664 * z,
        2.0 * 0.511_664 * x,
        2.0 * 0.429_043 * x * y,
        2.0 * 0.429_043 * y * z,
        0.743_125 * z * z - 0.247_708,
        2.0 * 0.429_043 * x * z,
        0.429_043 * (x * x - y * y),
    ];
    c.iter()
        .zip(w)
        .fold(Vec3::ZERO, |acc, (k, w)| acc + Vec3::from_array(*k) * w)
}

/// Octahedral map (Cigolle et al., "A Survey of Efficient Representations for
/// Independent Unit Vectors", 2014): unit direction → [0, 1]².
pub fn octahedral(d: Vec3) -> Vec2 {
    let d = d / (d.x.abs() + d.y.abs() + d.z.abs()).max(1e-20);
    let p = if d.y >= 0.0 {
        Vec2::new(d.x, d.z)
    } else {
        // The lower half folds over the diagonals.
        let sign = |v: f32| if v >= 0.0 { 1.0 } else { -1.0 };
        Vec2::new((1.0 - d.z.abs()) * sign(d.x), (1.0 - d.x.abs()) * sign(d.z))
    };
    p * 0.5 + Vec2::splat(0.5)
}

/// The visibility texel of direction `d`: row-major index in the side² map.
pub fn visibility_texel(d: Vec3) -> usize {
    let uv = octahedral(d) * VISIBILITY_SIDE as f32;
    let (x, y) = (
        (uv.x as usize).min(VISIBILITY_SIDE - 1),
        (uv.y as usize).min(VISIBILITY_SIDE - 1),
    );
    y * VISIBILITY_SIDE + x
}

/// A probe grid: `counts` probes along x, y and z, probe (i, j, k) at
/// `origin + spacing · (i, j, k)`, stored x fastest.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ProbeGrid {
    pub origin: [f32; 3],
    pub spacing: f32,
    pub counts: [u32; 3],
}

impl ProbeGrid {
    pub fn len(&self) -> usize {
        self.counts.iter().map(|&c| c as usize).product()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn position(&self, i: usize) -> Vec3 {
        let [nx, ny, _] = self.counts.map(|c| c as usize);
        let (x, y, z) = (i % nx, (i / nx) % ny, i / (nx * ny));
        Vec3::from_array(self.origin) + Vec3::new(x as f32, y as f32, z as f32) * self.spacing
    }
}

impl ProbeGrid {
    /// Where Bevy's `IrradianceVolume` of this grid goes: its light probe's
    /// `Transform` (translation, scale), the unit cube stretched over the
    /// probes' cells (Bevy puts voxel centres at (i + 0.5)/R of it).
    pub fn bevy_transform(&self) -> (Vec3, Vec3) {
        let counts = Vec3::from_array(self.counts.map(|c| c as f32));
        let lo = Vec3::from_array(self.origin) - Vec3::splat(self.spacing * 0.5);
        let size = counts * self.spacing;
        (lo + size * 0.5, size)
    }
}

/// The grid as Bevy's irradiance volume (`bevy_pbr::irradiance_volume`): a 3D
/// RGBA16F texture of (nx, 2·ny, 3·nz) texels holding each probe's ambient
/// cube (Valve's, Mitchell 2006), the E/π a surface facing ±X, ±Y, ±Z
/// receives, from its SH: probe (x, y, z) facing +a (a = 0, 1, 2 for X, Y, Z)
/// at texel (x, y, z + a·nz), facing −a at (x, y + ny, z + a·nz), as Bevy's
/// shader reads it. Probes inside geometry take the mean of their valid
/// neighbours (repeatedly, outwards), as Bevy has no validity; a grid without
/// any valid probe is black.
pub fn bevy_volume(file: &ProbeFile) -> crate::ktx::Image {
    let [nx, ny, nz] = file.grid.counts.map(|c| c as usize);
    let mut cubes: Vec<Option<[Vec3; 6]>> = file
        .probes
        .iter()
        .map(|p| {
            p.valid.then(|| {
                std::array::from_fn(|k| {
                    let mut n = Vec3::ZERO;
                    n[k % 3] = if k < 3 { 1.0 } else { -1.0 };
                    (sh_irradiance(&p.sh, n) / std::f32::consts::PI).max(Vec3::ZERO)
                })
            })
        })
        .collect();
    // Fill invalid probes from valid 6-neighbours, one ring per pass.
    let at = |x: usize, y: usize, z: usize| (z * ny + y) * nx + x;
    while cubes.iter().any(Option::is_none) && cubes.iter().any(Option::is_some) {
        let prev = cubes.clone();
        for z in 0..nz {
            for y in 0..ny {
                for x in 0..nx {
                    if prev[at(x, y, z)].is_some() {
                        continue;
                    }
                    let near = [
                        (x > 0).then(|| at(x - 1, y, z)),
                        (x + 1 < nx).then(|| at(x + 1, y, z)),
                        (y > 0).then(|| at(x, y - 1, z)),
                        (y + 1 < ny).then(|| at(x, y + 1, z)),
                        (z > 0).then(|| at(x, y, z - 1)),
                        (z + 1 < nz).then(|| at(x, y, z + 1)),
                    ];
                    let valid: Vec<[Vec3; 6]> = near.into_iter().flatten().filter_map(|i| prev[i]).collect();
                    if !valid.is_empty() {
                        let mean =
                            std::array::from_fn(|k| valid.iter().map(|c| c[k]).sum::<Vec3>() / valid.len() as f32);
                        cubes[at(x, y, z)] = Some(mean);
                    }
                }
            }
        }
    }
    let (w, h, d) = (nx, 2 * ny, 3 * nz);
    let mut texels = vec![[0.0f32, 0.0, 0.0, 1.0]; w * h * d];
    for z in 0..nz {
        for y in 0..ny {
            for x in 0..nx {
                let Some(c) = cubes[at(x, y, z)] else { continue };
                for a in 0..3 {
                    for (k, dy) in [(a, 0), (a + 3, ny)] {
                        texels[((z + a * nz) * h + y + dy) * w + x] = c[k].extend(1.0).to_array();
                    }
                }
            }
        }
    }
    crate::ktx::Image {
        width: w as u32,
        height: h as u32,
        depth: d as u32,
        faces: 1,
        levels: vec![texels],
    }
}

/// One probe: its radiance SH and whether it lies in open space.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Probe {
    /// SH L2 of incident radiance, RGB per coefficient, three.js order.
    pub sh: [[f32; 3]; SH_COEFFS],
    /// False when the probe is inside geometry (its rays see back faces): a
    /// runtime gives it no weight.
    pub valid: bool,
}

/// `probes.json`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ProbeFile {
    /// Always "kiln-probes-1".
    pub format: String,
    pub grid: ProbeGrid,
    /// Directions traced per probe.
    pub samples: u32,
    /// Probes inside geometry (`valid: false`), of the grid and the points.
    pub invalid: u32,
    /// The visibility file beside it: per probe, side² texels (row-major,
    /// octahedral, [`octahedral`]) of (mean, mean square) of the distance to
    /// the first hit, f32 little-endian, clamped at `max_distance`.
    pub visibility: String,
    pub visibility_side: u32,
    pub max_distance: f32,
    pub probes: Vec<Probe>,
    /// Probes the scene's nodes place (`extras.kiln.probe = "light"`), baked
    /// as the grid's are; for engines that light an object from the probe
    /// nearest it (three.js `LightProbe`). Kiln's runtime reads the grid.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub points: Vec<PointProbe>,
}

/// A light probe at a point a scene node places.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PointProbe {
    /// The node's name.
    pub name: String,
    pub position: [f32; 3],
    pub sh: [[f32; 3]; SH_COEFFS],
    pub valid: bool,
}

/// The `format` of a [`ProbeFile`].
pub const PROBE_FORMAT: &str = "kiln-probes-1";

impl ProbeFile {
    /// Check what a reader relies on: the format, a grid within
    /// [`MAX_PROBES`] that matches the probe list, finite numbers.
    pub fn validate(&self) -> Result<(), String> {
        if self.format != PROBE_FORMAT {
            return Err(format!("format {:?}, expected {PROBE_FORMAT:?}", self.format));
        }
        let n = self
            .grid
            .counts
            .iter()
            .try_fold(1usize, |a, &c| a.checked_mul(c as usize));
        if n.is_none_or(|n| n == 0 || n > MAX_PROBES) {
            return Err(format!("grid counts {:?}: 1..={MAX_PROBES} probes", self.grid.counts));
        }
        if n != Some(self.probes.len()) {
            return Err(format!(
                "{} probes for a grid of {:?}",
                self.probes.len(),
                self.grid.counts
            ));
        }
        let finite = self.grid.origin.iter().all(|v| v.is_finite())
            && self.grid.spacing.is_finite()
            && self.grid.spacing > 0.0
            && self.max_distance.is_finite()
            && self.probes.iter().all(|p| p.sh.iter().flatten().all(|v| v.is_finite()))
            && self
                .points
                .iter()
                .all(|p| p.position.iter().chain(p.sh.iter().flatten()).all(|v| v.is_finite()));
        if !finite {
            return Err("a grid value or an SH coefficient is not a finite number".into());
        }
        if self.points.len() > MAX_PROBES {
            return Err(format!("{} point probes: at most {MAX_PROBES}", self.points.len()));
        }
        if self.visibility_side as usize != VISIBILITY_SIDE {
            return Err(format!(
                "visibility_side {}, expected {VISIBILITY_SIDE}",
                self.visibility_side
            ));
        }
        Ok(())
    }

    /// Bytes of the visibility file for this many probes.
    pub fn visibility_bytes(&self) -> usize {
        self.probes.len() * VISIBILITY_SIDE * VISIBILITY_SIDE * 8
    }
}

/// A probe file that cannot be read: the file and the problem.
pub type ReadError = (std::path::PathBuf, String);

/// Read `probes.json` at `path` and the visibility file beside it, each size
/// checked before it is read (the grid's probe count bounds both), the file
/// validated and every moment finite and non-negative. Errors name the file.
pub fn read(path: &std::path::Path) -> Result<(ProbeFile, Vec<[f32; 2]>), ReadError> {
    let bad = |p: &std::path::Path, m: String| (p.to_path_buf(), m);
    // A probe is at most ~40 numbers of JSON: 1 KiB with pretty-printing.
    let limit = (MAX_PROBES as u64 + 1) * 1024;
    let len = std::fs::metadata(path)
        .map_err(|e| bad(path, format!("cannot be read: {e}")))?
        .len();
    if len > limit {
        return Err(bad(path, format!("{len} bytes: more than {MAX_PROBES} probes hold")));
    }
    let bytes = std::fs::read(path).map_err(|e| bad(path, format!("cannot be read: {e}")))?;
    let file: ProbeFile = serde_json::from_slice(&bytes).map_err(|e| bad(path, e.to_string()))?;
    file.validate().map_err(|m| bad(path, m))?;
    let vis_path = path
        .parent()
        .unwrap_or(std::path::Path::new("."))
        .join(&file.visibility);
    let want = file.visibility_bytes() as u64;
    let got = std::fs::metadata(&vis_path)
        .map_err(|e| bad(&vis_path, format!("cannot be read: {e}")))?
        .len();
    if got != want {
        return Err(bad(
            &vis_path,
            format!("{got} bytes, {want} expected for {} probes", file.probes.len()),
        ));
    }
    let raw = std::fs::read(&vis_path).map_err(|e| bad(&vis_path, format!("cannot be read: {e}")))?;
    let visibility: Vec<[f32; 2]> = raw
        .chunks_exact(8)
        .map(|c| {
            let v = |k: usize| f32::from_le_bytes([c[k], c[k + 1], c[k + 2], c[k + 3]]);
            [v(0), v(4)]
        })
        .collect();
    if visibility.iter().flatten().any(|v| !v.is_finite() || *v < 0.0) {
        return Err(bad(&vis_path, "a distance moment is negative, NaN or Inf".into()));
    }
    Ok((file, visibility))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_uniform_radiance_projects_and_convolves_to_pi_l() {
        // c0 = L·0.282095·4π; E = c0·0.886227 = πL in every direction.
        let l = 2.0f32;
        let mut c = [[0.0f32; 3]; SH_COEFFS];
        c[0] = [l * 0.282_095 * 4.0 * std::f32::consts::PI; 3];
        for n in [Vec3::X, Vec3::NEG_Y, Vec3::new(0.3, 0.4, -0.5).normalize()] {
            let e = sh_irradiance(&c, n);
            assert!((e.x - std::f32::consts::PI * l).abs() < 1e-4 * l, "{e}");
        }
    }

    #[test]
    fn the_bevy_volume_holds_ambient_cubes_and_fills_probes_inside_geometry() {
        // Three probes along x: uniform radiance 1, (inside), 3; the middle one
        // takes its neighbours' mean, 2, on all six sides.
        let uniform = |l: f32| {
            let mut c = [[0.0f32; 3]; SH_COEFFS];
            c[0] = [l * 0.282_095 * 4.0 * std::f32::consts::PI; 3];
            Probe { sh: c, valid: true }
        };
        let mut middle = uniform(100.0);
        middle.valid = false;
        let file = ProbeFile {
            format: PROBE_FORMAT.into(),
            grid: ProbeGrid {
                origin: [0.5, 0.5, 0.5],
                spacing: 1.0,
                counts: [3, 1, 1],
            },
            samples: 1,
            invalid: 1,
            visibility: "v.bin".into(),
            visibility_side: VISIBILITY_SIDE as u32,
            max_distance: 1.0,
            probes: vec![uniform(1.0), middle, uniform(3.0)],
            points: Vec::new(),
        };
        let v = bevy_volume(&file);
        assert_eq!((v.width, v.height, v.depth), (3, 2, 3));
        for side in 0..6 {
            let (dy, a) = (side / 3, side % 3);
            let row = |x: usize| v.levels[0][(a * 2 + dy) * 3 + x][0];
            assert!((row(0) - 1.0).abs() < 1e-4 && (row(1) - 2.0).abs() < 1e-4 && (row(2) - 3.0).abs() < 1e-4);
        }
        assert_eq!(
            file.grid.bevy_transform(),
            (Vec3::new(1.5, 0.5, 0.5), Vec3::new(3.0, 1.0, 1.0))
        );
    }

    #[test]
    fn octahedral_texels_cover_the_sphere_and_neighbours_stay_near() {
        // Every texel is reached, and a texel's directions lie within a cone.
        let mut seen = [false; VISIBILITY_SIDE * VISIBILITY_SIDE];
        let mut dirs: Vec<Vec<Vec3>> = vec![Vec::new(); seen.len()];
        for i in 0..4000 {
            let z = 1.0 - 2.0 * (i as f32 + 0.5) / 4000.0;
            let phi = i as f32 * 2.399_963;
            let r = (1.0 - z * z).sqrt();
            let d = Vec3::new(r * phi.cos(), z, r * phi.sin());
            let t = visibility_texel(d);
            seen[t] = true;
            dirs[t].push(d);
        }
        assert!(seen.iter().all(|&s| s), "every texel holds directions");
        for (t, ds) in dirs.iter().enumerate() {
            let mean = ds.iter().copied().sum::<Vec3>().normalize();
            let spread = ds.iter().map(|d| d.dot(mean)).fold(1.0f32, f32::min);
            assert!(
                spread > 0.7,
                "texel {t}: directions within 46° of their mean ({spread})"
            );
        }
    }
}
