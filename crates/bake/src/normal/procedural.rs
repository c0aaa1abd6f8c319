//! Procedural height sources (`kiln bake normal --procedural SPEC`): tileable
//! height fields evaluated analytically, value and gradient together, at each
//! texel, so the normal map's slopes are exact rather than finite differences.
//!
//! Every field lives on the unit torus: (u, v) ∈ [0, 1)², u to the right and v
//! down the image, h(u + 1, v) = h(u, v + 1) = h(u, v), h ∈ [0, 1]. The
//! generators (docs/CONVENTIONS.md, "Procedural height sources"):
//! - `sine:fx,fy`: h = ½ + ½·sin(2π·fx·u)·sin(2π·fy·v), the test field.
//! - `fbm:octaves,frequency,lacunarity,gain,seed`: fractional Brownian motion
//!   of 2-D gradient noise (Perlin 2002, "Improving noise": quintic fade,
//!   analytic derivatives as in Quílez, "Gradient noise derivatives") on a
//!   lattice of `frequency·lacunarity^k` cells per map at octave k, its
//!   gradients (one of 256 unit directions) hashed from the lattice point taken
//!   modulo that period, so every octave wraps. With unit gradients |noise| ≤ √2/2, so
//!   h = ½ + (√2/2)·Σ gain^k·n_k / Σ gain^k stays in [0, 1] without clamping.
//! - `cells:count,seed`: Worley (1996) F1, the distance to the nearest of
//!   `count` hashed feature points on the torus (points copied into the 3×3
//!   neighbouring tiles; nearest-neighbour queries on their Delaunay
//!   triangulation, spade), divided by the largest F1 anywhere: the largest
//!   circumradius of a Delaunay triangle whose circumcentre (a Voronoi vertex)
//!   lies in the tile. So h ∈ [0, 1] exactly, 0 at the points and 1 at the
//!   farthest corner of the widest cell.
//! - `bricks:rows,columns,mortar,bevel`: a running bond (odd rows shifted by
//!   half a brick), bricks at 1 and mortar at 0; `mortar` (joint width) and
//!   `bevel` (width of the rounded edge, smoothstep 3t² − 2t³) are fractions of
//!   a row's height.
//!
//! Hashing: Wellons' `lowbias32` integer hash (2018, "Prospecting for hash
//! functions"), chained over the integer arguments: the same bits on any machine.

use serde::Serialize;
use std::f64::consts::TAU;

/// A generator and its parameters, as `--procedural` names them.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "generator", rename_all = "lowercase")]
pub enum Generator {
    Fbm {
        octaves: u32,
        frequency: u32,
        lacunarity: u32,
        gain: f64,
        seed: u32,
    },
    Cells {
        count: u32,
        seed: u32,
    },
    Bricks {
        rows: u32,
        columns: u32,
        mortar: f64,
        bevel: f64,
    },
    Sine {
        fx: u32,
        fy: u32,
    },
}

/// Every generator with its parameters and their defaults, for error messages and `--help`.
pub const GENERATORS: &str = "fbm:octaves=5,frequency=4,lacunarity=2,gain=0.5,seed=0 (octaves 1..=16, \
     frequency and lacunarity whole, frequency·lacunarity^(octaves−1) ≤ 65536, gain in (0, 1]); \
     cells:count=32,seed=0 (count 1..=65536); \
     bricks:rows=8,columns=4,mortar=0.05,bevel=0.02 (rows even 2..=1024, columns 1..=1024, mortar in [0, 1), \
     bevel in (0, (1 − mortar)/2], both in row heights); \
     sine:fx=8,fy=8 (whole numbers 0..=4096)";

/// A parse error: `what`, then every generator and its parameters.
fn fail(what: String) -> String {
    format!("{what}; generators: {GENERATORS}")
}

/// The `key=value` pairs of `params` (comma-separated, trimmed, each key once).
fn key_values(params: &str) -> Result<Vec<(&str, &str)>, String> {
    let mut pairs: Vec<(&str, &str)> = Vec::new();
    for item in params.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let (k, v) = item
            .split_once('=')
            .ok_or_else(|| fail(format!("'{item}' is not key=value")))?;
        if pairs.iter().any(|(seen, _)| *seen == k.trim()) {
            return Err(fail(format!("{} is given twice", k.trim())));
        }
        pairs.push((k.trim(), v.trim()));
    }
    Ok(pairs)
}

/// The generator `spec` names (`name:key=value,key=value`); the error says what
/// is wrong and lists [`GENERATORS`].
pub fn parse(spec: &str) -> Result<Generator, String> {
    let (name, params) = spec.split_once(':').unwrap_or((spec, ""));
    let pairs = key_values(params)?;
    let known: &[&str] = match name.trim() {
        "fbm" => &["octaves", "frequency", "lacunarity", "gain", "seed"],
        "cells" => &["count", "seed"],
        "bricks" => &["rows", "columns", "mortar", "bevel"],
        "sine" => &["fx", "fy"],
        other => return Err(fail(format!("unknown generator '{other}'"))),
    };
    if let Some((k, _)) = pairs.iter().find(|(k, _)| !known.contains(k)) {
        return Err(fail(format!(
            "{name} has no parameter '{k}' (it takes {})",
            known.join(", ")
        )));
    }
    let get = |key: &str| pairs.iter().find(|(k, _)| *k == key).map(|(_, v)| *v);
    let whole = |key: &str, default: u32, lo: u32, hi: u32| -> Result<u32, String> {
        let Some(v) = get(key) else { return Ok(default) };
        let n: u32 = v
            .parse()
            .map_err(|_| fail(format!("{key}={v} is not a whole number")))?;
        if n < lo || n > hi {
            return Err(fail(format!("{key}={n} is outside {lo}..={hi}")));
        }
        Ok(n)
    };
    let real = |key: &str, default: f64| -> Result<f64, String> {
        let Some(v) = get(key) else { return Ok(default) };
        v.parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| fail(format!("{key}={v} is not a finite number")))
    };
    Ok(match name.trim() {
        "fbm" => {
            let octaves = whole("octaves", 5, 1, 16)?;
            let frequency = whole("frequency", 4, 1, 65536)?;
            let lacunarity = whole("lacunarity", 2, 1, 256)?;
            let gain = real("gain", 0.5)?;
            if !(gain > 0.0 && gain <= 1.0) {
                return Err(fail(format!("gain={gain} is outside (0, 1]")));
            }
            let top = frequency as f64 * (lacunarity as f64).powi(octaves as i32 - 1);
            if top > 65536.0 {
                return Err(fail(format!(
                    "the last octave has {top} lattice cells per map, more than 65536"
                )));
            }
            Generator::Fbm {
                octaves,
                frequency,
                lacunarity,
                gain,
                seed: whole("seed", 0, 0, u32::MAX)?,
            }
        }
        "cells" => Generator::Cells {
            count: whole("count", 32, 1, 65536)?,
            seed: whole("seed", 0, 0, u32::MAX)?,
        },
        "bricks" => {
            let rows = whole("rows", 8, 2, 1024)?;
            if rows % 2 != 0 {
                return Err(fail(format!(
                    "rows={rows} is odd: a running bond tiles only with an even number of rows"
                )));
            }
            let columns = whole("columns", 4, 1, 1024)?;
            let mortar = real("mortar", 0.05)?;
            if !(0.0..1.0).contains(&mortar) {
                return Err(fail(format!("mortar={mortar} is outside [0, 1)")));
            }
            let bevel = real("bevel", 0.02)?;
            if !(bevel > 0.0 && bevel <= (1.0 - mortar) / 2.0) {
                return Err(fail(format!(
                    "bevel={bevel} is outside (0, {}] (a step has no slope; wider meets in the middle)",
                    (1.0 - mortar) / 2.0
                )));
            }
            Generator::Bricks {
                rows,
                columns,
                mortar,
                bevel,
            }
        }
        _ => Generator::Sine {
            fx: whole("fx", 8, 0, 4096)?,
            fy: whole("fy", 8, 0, 4096)?,
        },
    })
}

impl Generator {
    /// A warning when the field has detail finer than the map samples: fewer than
    /// two sample points (texels × the k×k grid) across its finest feature.
    pub fn aliasing(&self, resolution: u32, grid: u32) -> Option<String> {
        let points = (resolution * grid.max(1)) as f64;
        let (what, across) = match *self {
            Generator::Sine { fx, fy } => ("a sine period", points / fx.max(fy).max(1) as f64),
            Generator::Fbm {
                octaves,
                frequency,
                lacunarity,
                ..
            } => (
                "a cell of the finest octave",
                points / (frequency as f64 * (lacunarity as f64).powi(octaves as i32 - 1)),
            ),
            Generator::Cells { count, .. } => ("a cell (on average)", points / (count as f64).sqrt()),
            Generator::Bricks {
                rows, mortar, bevel, ..
            } => {
                let row = points / rows as f64;
                if mortar > 0.0 && mortar * row < bevel * row {
                    ("a mortar joint", mortar * row)
                } else {
                    ("a bevel", bevel * row)
                }
            }
        };
        (across < 2.0).then(|| {
            format!(
                "{what} spans {across:.2} sample points at this --resolution and --samples: the map aliases \
                 (raise either)"
            )
        })
    }
}

/// `lowbias32` (Wellons 2018).
#[inline]
fn hash(mut x: u32) -> u32 {
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb_352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846c_a68b);
    x ^= x >> 16;
    x
}

#[inline]
fn hash4(a: u32, b: u32, c: u32, d: u32) -> u32 {
    hash(a ^ hash(b ^ hash(c ^ hash(d))))
}

/// A uniform number in [0, 1) from a hash.
#[inline]
fn unit(h: u32) -> f64 {
    h as f64 / 4_294_967_296.0
}

type Delaunay = spade::DelaunayTriangulation<spade::Point2<f64>, (), (), (), spade::HierarchyHintGenerator<f64>>;

/// A generator made ready to evaluate (the cells' triangulation, the noise's
/// gradient directions, built once).
pub struct Field {
    generator: Generator,
    cells: Option<(Delaunay, f64)>,
    /// 256 unit gradients at angles 2π(i + ½)/256; a lattice point's hash picks one.
    gradients: Vec<(f64, f64)>,
}

/// Height and gradient at a point: (h, ∂h/∂u, ∂h/∂v).
pub type Sample = [f64; 3];

impl Field {
    pub fn new(generator: &Generator) -> Field {
        let cells = match *generator {
            Generator::Cells { count, seed } => Some(cell_points(count, seed)),
            _ => None,
        };
        let gradients = (0..256)
            .map(|i| {
                let (s, c) = (TAU * (i as f64 + 0.5) / 256.0).sin_cos();
                (c, s)
            })
            .collect();
        Field {
            generator: generator.clone(),
            cells,
            gradients,
        }
    }

    /// (h, ∂h/∂u, ∂h/∂v) at (u, v); any real (u, v), the field repeating with period 1.
    pub fn eval(&self, u: f64, v: f64) -> Sample {
        match self.generator {
            Generator::Sine { fx, fy } => {
                let (a, b) = (TAU * fx as f64, TAU * fy as f64);
                let (su, cu) = (a * u).sin_cos();
                let (sv, cv) = (b * v).sin_cos();
                [0.5 + 0.5 * su * sv, 0.5 * a * cu * sv, 0.5 * b * su * cv]
            }
            Generator::Fbm {
                octaves,
                frequency,
                lacunarity,
                gain,
                seed,
            } => {
                let (mut h, mut du, mut dv, mut amp, mut norm) = (0.0, 0.0, 0.0, 1.0, 0.0);
                let mut period = frequency as u64;
                for k in 0..octaves {
                    let key = hash(k ^ hash(seed));
                    let [n, nx, ny] = gradient_noise(
                        u * period as f64,
                        v * period as f64,
                        period as u32,
                        key,
                        &self.gradients,
                    );
                    h += amp * n;
                    du += amp * nx * period as f64;
                    dv += amp * ny * period as f64;
                    norm += amp;
                    amp *= gain;
                    period *= lacunarity as u64;
                }
                let s = std::f64::consts::FRAC_1_SQRT_2 / norm;
                [0.5 + s * h, s * du, s * dv]
            }
            Generator::Cells { .. } => {
                let (dt, max_f1) = self.cells.as_ref().expect("cells are built with the field");
                let (u, v) = (u.rem_euclid(1.0), v.rem_euclid(1.0));
                let q = dt
                    .nearest_neighbor(spade::Point2::new(u, v))
                    .expect("at least one feature point")
                    .position();
                let (dx, dy) = (u - q.x, v - q.y);
                let f1 = dx.hypot(dy);
                if f1 == 0.0 {
                    return [0.0, 0.0, 0.0];
                }
                [f1 / max_f1, dx / (f1 * max_f1), dy / (f1 * max_f1)]
            }
            Generator::Bricks {
                rows,
                columns,
                mortar,
                bevel,
            } => bricks(u, v, rows, columns, mortar, bevel),
        }
    }
}

/// 2-D gradient noise at (x, y) on a lattice repeating every `period` cells, and
/// its derivatives in lattice units: (n, ∂n/∂x, ∂n/∂y). `key` (octave and seed
/// hashed) and the lattice point pick each corner's gradient from `table`.
fn gradient_noise(x: f64, y: f64, period: u32, key: u32, table: &[(f64, f64)]) -> Sample {
    let (ix, iy) = (x.floor(), y.floor());
    let (fx, fy) = (x - ix, y - iy);
    let p = period as i64;
    let wrap = |i: f64| (i as i64).rem_euclid(p) as u32;
    let (x0, y0) = (wrap(ix), wrap(iy));
    let (x1, y1) = ((x0 + 1) % period, (y0 + 1) % period);
    let grad = |gx: u32, gy: u32| table[(hash(gx ^ hash(gy ^ key)) & 255) as usize];
    let (g00, g10, g01, g11) = (grad(x0, y0), grad(x1, y0), grad(x0, y1), grad(x1, y1));
    let a = g00.0 * fx + g00.1 * fy;
    let b = g10.0 * (fx - 1.0) + g10.1 * fy;
    let c = g01.0 * fx + g01.1 * (fy - 1.0);
    let d = g11.0 * (fx - 1.0) + g11.1 * (fy - 1.0);
    // Quintic fade 6t⁵ − 15t⁴ + 10t³ and its derivative 30t²(t − 1)².
    let fade = |t: f64| t * t * t * (t * (t * 6.0 - 15.0) + 10.0);
    let dfade = |t: f64| 30.0 * t * t * (t - 1.0) * (t - 1.0);
    let (sx, sy, dsx, dsy) = (fade(fx), fade(fy), dfade(fx), dfade(fy));
    let k = a - b - c + d;
    let n = a + (b - a) * sx + (c - a) * sy + k * sx * sy;
    let dx = g00.0
        + (g10.0 - g00.0) * sx
        + (g01.0 - g00.0) * sy
        + (g00.0 - g10.0 - g01.0 + g11.0) * sx * sy
        + ((b - a) + k * sy) * dsx;
    let dy = g00.1
        + (g10.1 - g00.1) * sx
        + (g01.1 - g00.1) * sy
        + (g00.1 - g10.1 - g01.1 + g11.1) * sx * sy
        + ((c - a) + k * sx) * dsy;
    [n, dx, dy]
}

/// The feature points copied into the 3×3 tiles around [0, 1)², triangulated,
/// and the largest F1 of the tile (the largest circumradius of a Delaunay
/// triangle with its circumcentre in the tile).
fn cell_points(count: u32, seed: u32) -> (Delaunay, f64) {
    let mut pts = Vec::with_capacity(count as usize * 9);
    for j in 0..count {
        let (x, y) = (unit(hash4(j, 0, 0x5eed, seed)), unit(hash4(j, 1, 0x5eed, seed)));
        for (ox, oy) in [
            (0.0, 0.0),
            (-1.0, -1.0),
            (0.0, -1.0),
            (1.0, -1.0),
            (-1.0, 0.0),
            (1.0, 0.0),
            (-1.0, 1.0),
            (0.0, 1.0),
            (1.0, 1.0),
        ] {
            pts.push(spade::Point2::new(x + ox, y + oy));
        }
    }
    let dt = Delaunay::bulk_load_stable(pts).expect("finite points in [-1, 2)²");
    use spade::Triangulation as _;
    let mut max_f1 = 0.0f64;
    for f in dt.inner_faces() {
        let c = f.circumcenter();
        if (0.0..1.0).contains(&c.x) && (0.0..1.0).contains(&c.y) {
            let p = f.positions()[0];
            max_f1 = max_f1.max((c.x - p.x).hypot(c.y - p.y));
        }
    }
    (dt, max_f1.max(f64::MIN_POSITIVE))
}

/// Running-bond bricks at (u, v).
fn bricks(u: f64, v: f64, rows: u32, columns: u32, mortar: f64, bevel: f64) -> Sample {
    let (rh, bw) = (1.0 / rows as f64, 1.0 / columns as f64);
    let v = v.rem_euclid(1.0);
    let row = ((v / rh).floor() as u32).min(rows - 1);
    let shift = if row % 2 == 1 { 0.5 * bw } else { 0.0 };
    let x = (u - shift).rem_euclid(bw);
    let y = v - row as f64 * rh;
    let g = 0.5 * mortar * rh;
    // Distance into the brick from its nearest edge, and that distance's gradient.
    let edges = [
        (x - g, [1.0, 0.0]),
        (bw - g - x, [-1.0, 0.0]),
        (y - g, [0.0, 1.0]),
        (rh - g - y, [0.0, -1.0]),
    ];
    let (e, grad) = edges.into_iter().fold(
        (f64::MAX, [0.0, 0.0]),
        |best, (d, g)| if d < best.0 { (d, g) } else { best },
    );
    if e <= 0.0 {
        return [0.0, 0.0, 0.0];
    }
    let w = bevel * rh;
    if e >= w {
        return [1.0, 0.0, 0.0];
    }
    let t = e / w;
    let slope = 6.0 * t * (1.0 - t) / w;
    [t * t * (3.0 - 2.0 * t), slope * grad[0], slope * grad[1]]
}

/// A baked procedural map: heights and gradients per texel, top row first.
pub struct Baked {
    pub resolution: usize,
    /// h per texel (the mean over its samples).
    pub heights: Vec<f32>,
    /// (∂h/∂u, ∂h/∂v) per texel (the mean over its samples: the gradient of the
    /// texel-box-filtered height).
    pub gradients: Vec<[f32; 2]>,
}

/// Evaluate `field` at every texel of a `resolution`² map: at the texel centre
/// ((x + ½)/N, (y + ½)/N), or the mean of a k×k grid of points spread over the
/// texel when `grid` = k > 1.
pub fn bake(field: &Field, resolution: usize, grid: usize) -> Baked {
    use rayon::prelude::*;
    let n = resolution as f64;
    let k = grid.max(1);
    let rows: Vec<Vec<(f32, [f32; 2])>> = (0..resolution)
        .into_par_iter()
        .with_max_len(1)
        .map(|y| {
            (0..resolution)
                .map(|x| {
                    let mut acc = [0.0; 3];
                    for j in 0..k {
                        for i in 0..k {
                            let u = (x as f64 + (i as f64 + 0.5) / k as f64) / n;
                            let v = (y as f64 + (j as f64 + 0.5) / k as f64) / n;
                            let s = field.eval(u, v);
                            (0..3).for_each(|c| acc[c] += s[c]);
                        }
                    }
                    let m = (k * k) as f64;
                    ((acc[0] / m) as f32, [(acc[1] / m) as f32, (acc[2] / m) as f32])
                })
                .collect()
        })
        .collect();
    let (heights, gradients) = rows.into_iter().flatten().unzip();
    Baked {
        resolution,
        heights,
        gradients,
    }
}

/// Unit normals from gradients in uv units (docs/CONVENTIONS.md, "From a height
/// map"): with H = height_scale·h over a map `size` world units wide, x = u·size
/// and y = −v·size (y up the image), n = normalize(−∂H/∂x, −∂H/∂y, 1).
pub fn normals(gradients: &[[f32; 2]], size: f64, height_scale: f64, y_down: bool) -> Vec<glam::Vec3> {
    let k = height_scale / size;
    let flip = if y_down { -1.0 } else { 1.0 };
    gradients
        .iter()
        .map(|g| {
            glam::DVec3::new(-k * g[0] as f64, flip * k * g[1] as f64, 1.0)
                .normalize()
                .as_vec3()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Central differences of h at step δ: truncation error δ²/6·h‴.
    fn central(f: &Field, u: f64, v: f64, d: f64) -> [f64; 2] {
        [
            (f.eval(u + d, v)[0] - f.eval(u - d, v)[0]) / (2.0 * d),
            (f.eval(u, v + d)[0] - f.eval(u, v - d)[0]) / (2.0 * d),
        ]
    }

    #[test]
    fn analytic_gradients_agree_with_central_differences() {
        // Central differences have truncation error δ²/6·h‴: halving δ quarters
        // the gap to the true gradient. So at each point the gap of the analytic
        // gradient to differences at δ = 1e-4 and δ/2 either is at rounding level
        // (< 1e-9 relative: flat or linear there) or shrinks by 4 (ratio 0.2–0.3).
        // The exceptions are stencils straddling a crease (cell borders, brick
        // edges), where the gap does not shrink: at most 10 % of the points.
        let d = 1e-4;
        for spec in [
            "sine:fx=3,fy=5",
            "fbm:octaves=5,frequency=4,seed=7",
            "cells:count=20,seed=3",
            "bricks:rows=4,columns=2,mortar=0.1,bevel=0.4",
        ] {
            let f = Field::new(&parse(spec).unwrap());
            let (mut quadratic, mut exact, mut crease) = (0, 0, 0);
            for i in 0..400 {
                let (u, v) = (unit(hash4(i, 9, 1, 2)), unit(hash4(i, 8, 1, 2)));
                let [h, gu, gv] = f.eval(u, v);
                assert!((0.0..=1.0).contains(&h), "{spec}: h = {h}");
                let gap = |c: [f64; 2]| (gu - c[0]).abs() + (gv - c[1]).abs();
                let (e1, e2) = (gap(central(&f, u, v, d)), gap(central(&f, u, v, d / 2.0)));
                let scale = 1.0 + gu.abs() + gv.abs();
                if e1 < 1e-9 * scale && e2 < 1e-9 * scale {
                    exact += 1;
                } else if (0.2..0.3).contains(&(e2 / e1)) {
                    quadratic += 1;
                } else {
                    crease += 1;
                }
            }
            eprintln!("{spec}: {quadratic} points O(δ²), {exact} exact, {crease} across a crease");
            assert!(
                crease <= 40,
                "{spec}: {crease} of 400 points disagree beyond truncation"
            );
            assert!(quadratic >= 100, "{spec}: only {quadratic} curved points");
        }
    }

    #[test]
    fn every_generator_repeats_with_period_one() {
        for spec in [
            "sine:fx=3,fy=5",
            "fbm:octaves=4,frequency=3,lacunarity=3,seed=1",
            "cells:count=7,seed=5",
            "bricks:rows=4,columns=3",
        ] {
            let f = Field::new(&parse(spec).unwrap());
            for i in 0..100 {
                let (u, v) = (unit(hash4(i, 1, 2, 3)), unit(hash4(i, 4, 5, 6)));
                let a = f.eval(u, v);
                for (du, dv) in [(1.0, 0.0), (0.0, 1.0), (-1.0, 2.0)] {
                    let b = f.eval(u + du, v + dv);
                    for c in 0..3 {
                        assert!(
                            (a[c] - b[c]).abs() < 1e-9 * (1.0 + a[c].abs()),
                            "{spec} at ({u}, {v}) + ({du}, {dv})"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn cells_are_zero_at_the_points_and_one_at_the_widest_voronoi_vertex() {
        // One point: its farthest place on the torus is half a tile away on both
        // axes, at distance √½; so h there is exactly 1.
        let f = Field::new(&parse("cells:count=1,seed=4").unwrap());
        let q = (unit(hash4(0, 0, 0x5eed, 4)), unit(hash4(0, 1, 0x5eed, 4)));
        assert_eq!(f.eval(q.0, q.1)[0], 0.0);
        let h = f.eval(q.0 + 0.5, q.1 + 0.5)[0];
        assert!((h - 1.0).abs() < 1e-12, "{h}");
        // Many points: no texel of a fine map exceeds 1, and the maximum is nearly reached.
        let f = Field::new(&parse("cells:count=40,seed=2").unwrap());
        let b = bake(&f, 256, 1);
        let top = b.heights.iter().copied().fold(0.0f32, f32::max);
        assert!(top <= 1.0 && top > 0.97, "max h {top}");
    }

    #[test]
    fn bricks_have_mortar_at_zero_faces_at_one_and_a_bevel_between() {
        // rows 8 (height 1/8), columns 4, mortar 0.1 → joints 1/80 wide around
        // each brick's edge (1/160 each side), bevel 0.2 → 1/40.
        let f = Field::new(&parse("bricks:rows=8,columns=4,mortar=0.1,bevel=0.2").unwrap());
        assert_eq!(f.eval(0.0, 0.05)[0], 0.0, "vertical joint at u = 0 in row 0");
        assert_eq!(f.eval(0.125, 0.05)[0], 1.0, "brick middle");
        assert_eq!(
            f.eval(0.125, 0.175)[0],
            0.0,
            "row 1 is shifted half a brick: its joint at u = 0.125"
        );
        let e = 1.0 / 160.0 + 0.5 / 40.0; // half-way up the bevel from the joint at u = 0
        let [h, gu, _] = f.eval(e, 0.0625);
        assert!((h - 0.5).abs() < 1e-12 && (gu - 1.5 * 40.0).abs() < 1e-9, "{h} {gu}");
    }

    #[test]
    fn bad_specs_name_the_problem_and_list_the_generators() {
        for (spec, says) in [
            ("perlin", "unknown generator 'perlin'"),
            ("fbm:octaves=0", "octaves=0 is outside 1..=16"),
            ("fbm:frequency=2.5", "frequency=2.5 is not a whole number"),
            ("fbm:gain=0", "gain=0 is outside (0, 1]"),
            ("fbm:octaves=16,frequency=8", "more than 65536"),
            ("cells:count=0", "count=0 is outside 1..=65536"),
            ("cells:size=3", "cells has no parameter 'size'"),
            ("bricks:rows=7", "rows=7 is odd"),
            ("bricks:bevel=0", "bevel=0 is outside"),
            ("bricks:mortar=nan", "mortar=nan is not a finite number"),
            ("sine:fx", "'fx' is not key=value"),
            ("sine:fx=1,fx=2", "fx is given twice"),
        ] {
            let e = parse(spec).unwrap_err();
            assert!(e.contains(says) && e.contains(GENERATORS), "{spec}: {e}");
        }
    }
}
