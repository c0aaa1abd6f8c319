//! Height map → tangent-space normal map (the lecture's third bump-map flavour).
//!
//! Physical strength: the map spans `size` × `size` world units and a height
//! value of 1.0 is `height_scale` world units. With H the height in world units,
//! x to the right and y towards the top of the image,
//! n = normalize(−∂H/∂x, −∂H/∂y, 1) (OpenGL / glTF convention: green up).
//!
//! Derivative kernels, each normalised so a linear ramp gives its true slope:
//! - `accurate` (default): 8th-order central difference, coefficients
//!   (4/5, −1/5, 4/105, −1/280) (Fornberg 1988). On h = ½ + ½ sin·sin at 16 px
//!   per period its mean angular error is 0.001°, against 0.43° for `central`
//!   and 1.07° for `sobel`.
//! - `central`: (h[x+1] − h[x−1]) / 2.
//! - `sobel`: 3×3 Sobel / 8; `scharr`: 3×3 Scharr / 32 (both smooth across).
//!
//! Edges: `repeat` treats the map as tileable; `clamp` extends it by point
//! reflection about the edge texel (h\[−i\] = 2h\[0\] − h\[i\]), which keeps the
//! slope continuous at the border, so a linear ramp stays exact there too.

use glam::Vec3;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Kernel {
    #[default]
    Accurate,
    Central,
    Sobel,
    Scharr,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Wrap {
    #[default]
    Repeat,
    Clamp,
}

/// A single-channel height field, values nominally in [0, 1], top row first.
#[derive(Debug, Clone)]
pub struct HeightMap {
    pub width: usize,
    pub height: usize,
    pub values: Vec<f32>,
}

#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct HeightSettings {
    /// World units spanned by the map's width and height.
    pub size: f32,
    /// World units of a height value of 1.0.
    pub height_scale: f32,
    pub kernel: Kernel,
    pub wrap: Wrap,
    /// Write DirectX-style normals (green down) instead of OpenGL (green up).
    pub y_down: bool,
}

impl Default for HeightSettings {
    fn default() -> Self {
        HeightSettings {
            size: 1.0,
            height_scale: 1.0,
            kernel: Kernel::Accurate,
            wrap: Wrap::Repeat,
            y_down: false,
        }
    }
}

impl HeightSettings {
    /// The settings a height bake needs to be meaningful.
    pub fn validate(&self) -> Result<(), crate::BakeError> {
        if !(self.size > 0.0 && self.size.is_finite()) {
            return Err(crate::BakeError::setting(
                "size",
                format!("must be positive, got {}", self.size),
            ));
        }
        if !self.height_scale.is_finite() {
            return Err(crate::BakeError::setting(
                "height_scale",
                format!("must be finite, got {}", self.height_scale),
            ));
        }
        Ok(())
    }
}

impl HeightMap {
    /// Value at integer coordinates, extended beyond the edges by `wrap`.
    #[inline]
    fn at(&self, x: i64, y: i64, wrap: Wrap) -> f32 {
        let (w, h) = (self.width as i64, self.height as i64);
        match wrap {
            Wrap::Repeat => self.values[(y.rem_euclid(h) * w + x.rem_euclid(w)) as usize],
            Wrap::Clamp => {
                // Point reflection: h(−i) = 2h(0) − h(i), h(w−1+i) = 2h(w−1) − h(w−1−i).
                let reflect = |i: i64, n: i64| -> (i64, i64, bool) {
                    if i < 0 {
                        (0, (-i).min(n - 1), true)
                    } else if i >= n {
                        (n - 1, (2 * (n - 1) - i).max(0), true)
                    } else {
                        (i, i, false)
                    }
                };
                let (ex, ix, rx) = reflect(x, w);
                let (ey, iy, ry) = reflect(y, h);
                let v = |xx: i64, yy: i64| self.values[(yy * w + xx) as usize];
                match (rx, ry) {
                    (false, false) => v(x, y),
                    (true, false) => 2.0 * v(ex, y) - v(ix, y),
                    (false, true) => 2.0 * v(x, ey) - v(x, iy),
                    (true, true) => 2.0 * v(ex, ey) - v(ix, iy),
                }
            }
        }
    }

    /// (∂h/∂x, ∂h/∂row) in height units per pixel at (x, y).
    #[inline]
    pub fn gradient(&self, x: i64, y: i64, kernel: Kernel, wrap: Wrap) -> (f32, f32) {
        let h = |dx: i64, dy: i64| self.at(x + dx, y + dy, wrap);
        match kernel {
            Kernel::Central => ((h(1, 0) - h(-1, 0)) * 0.5, (h(0, 1) - h(0, -1)) * 0.5),
            Kernel::Accurate => {
                const C: [f32; 4] = [4.0 / 5.0, -1.0 / 5.0, 4.0 / 105.0, -1.0 / 280.0];
                let (mut gx, mut gy) = (0.0, 0.0);
                for (i, c) in C.iter().enumerate() {
                    let k = i as i64 + 1;
                    gx += c * (h(k, 0) - h(-k, 0));
                    gy += c * (h(0, k) - h(0, -k));
                }
                (gx, gy)
            }
            Kernel::Sobel | Kernel::Scharr => {
                let (w, norm) = if kernel == Kernel::Sobel {
                    ([1.0, 2.0, 1.0], 8.0)
                } else {
                    ([3.0, 10.0, 3.0], 32.0)
                };
                let (mut gx, mut gy) = (0.0, 0.0);
                for (k, wk) in w.iter().enumerate() {
                    let o = k as i64 - 1;
                    gx += wk * (h(1, o) - h(-1, o));
                    gy += wk * (h(o, 1) - h(o, -1));
                }
                (gx / norm, gy / norm)
            }
        }
    }
}

/// Unit normals (OpenGL convention unless `y_down`), one per texel, top row first.
pub fn height_to_normals(map: &HeightMap, s: &HeightSettings) -> Vec<Vec3> {
    use rayon::prelude::*;
    // World units of height per height-unit-per-pixel, along x and y.
    let kx = s.height_scale * map.width as f32 / s.size;
    let ky = s.height_scale * map.height as f32 / s.size;
    let flip = if s.y_down { -1.0 } else { 1.0 };
    (0..map.height)
        .into_par_iter()
        .with_max_len(1)
        .flat_map_iter(|y| {
            (0..map.width).map(move |x| {
                let (gx, grow) = map.gradient(x as i64, y as i64, s.kernel, s.wrap);
                // Rows go down the image, +y goes up: ∂H/∂y = −ky·∂h/∂row.
                Vec3::new(-kx * gx, flip * ky * grow, 1.0).normalize()
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn field(n: usize, f: impl Fn(f64, f64) -> f64) -> HeightMap {
        HeightMap {
            width: n,
            height: n,
            values: (0..n * n).map(|i| f((i % n) as f64, (i / n) as f64) as f32).collect(),
        }
    }

    #[test]
    fn every_kernel_gives_a_linear_ramp_its_true_slope_in_both_wrap_modes() {
        // h = 0.25 + a·x + b·row over the interior; clamp's point reflection keeps
        // the ramp exact at the border as well.
        let (a, b) = (0.002f64, -0.001f64);
        let m = field(32, |x, y| 0.25 + a * x + b * y);
        for k in [Kernel::Accurate, Kernel::Central, Kernel::Sobel, Kernel::Scharr] {
            for y in 0..32 {
                for x in 0..32 {
                    let (gx, gy) = m.gradient(x, y, k, Wrap::Clamp);
                    assert!(
                        (gx as f64 - a).abs() < 1e-6 && (gy as f64 - b).abs() < 1e-6,
                        "{k:?} at ({x},{y}): {gx} {gy}"
                    );
                }
            }
        }
    }

    #[test]
    fn opengl_and_directx_conventions() {
        // Height rising to the right tilts the normal to −X; rising towards the top
        // of the image (row decreasing) tilts it to −Y in OpenGL, +Y in DirectX.
        let right = field(16, |x, _| 0.01 * x);
        let up = field(16, |_, y| -0.01 * y);
        let s = HeightSettings {
            wrap: Wrap::Clamp,
            ..Default::default()
        };
        let n = height_to_normals(&right, &s)[8 * 16 + 8];
        assert!(n.x < -0.1 && n.y.abs() < 1e-6);
        let n = height_to_normals(&up, &s)[8 * 16 + 8];
        assert!(n.y < -0.1 && n.x.abs() < 1e-6);
        let n = height_to_normals(&up, &HeightSettings { y_down: true, ..s })[8 * 16 + 8];
        assert!(n.y > 0.1);
        // Slope 0.01 per pixel × 16 px / size 1 = 0.16: n = normalize(−0.16, 0, 1).
        let n = height_to_normals(&right, &s)[8 * 16 + 8];
        assert!((n - Vec3::new(-0.16, 0.0, 1.0).normalize()).length() < 1e-5);
    }

    /// Mean angular error (degrees) of `height_to_normals` against the analytic
    /// normal from `grad(x, row) = (∂h/∂x, ∂h/∂row)`, over texels at least `margin`
    /// from the border.
    fn mean_error(m: &HeightMap, s: &HeightSettings, grad: impl Fn(f64, f64) -> (f64, f64), margin: usize) -> f64 {
        let n = height_to_normals(m, s);
        let (kx, ky) = (
            s.height_scale as f64 * m.width as f64 / s.size as f64,
            s.height_scale as f64 * m.height as f64 / s.size as f64,
        );
        let flip = if s.y_down { -1.0 } else { 1.0 };
        let (mut sum, mut count) = (0.0, 0);
        for y in margin..m.height - margin {
            for x in margin..m.width - margin {
                let (gx, gr) = grad(x as f64, y as f64);
                let exact = glam::DVec3::new(-kx * gx, flip * ky * gr, 1.0).normalize().as_vec3();
                sum += crate::normal::encode::angle_deg(n[y * m.width + x], exact);
                count += 1;
            }
        }
        sum / count as f64
    }

    /// h = ½ + ½ sin(2πx/p) sin(2πy/p) on n×n texels, quantised to 16 bit.
    fn sine_product(n: usize, p: f64) -> (HeightMap, impl Fn(f64, f64) -> (f64, f64)) {
        let w = 2.0 * std::f64::consts::PI / p;
        let m = field(n, |x, y| {
            ((0.5 + 0.5 * (w * x).sin() * (w * y).sin()) * 65535.0).round() / 65535.0
        });
        (m, move |x: f64, y: f64| {
            (
                0.5 * w * (w * x).cos() * (w * y).sin(),
                0.5 * w * (w * x).sin() * (w * y).cos(),
            )
        })
    }

    #[test]
    fn sine_product_at_16_px_per_period_matches_the_reference_errors() {
        // 256² texels = 16 periods, size 1, height scale 0.01, 16-bit heights: the
        // issue's reference setting. Expected mean errors (numpy model of the same
        // kernels): central 0.435°, Sobel 1.073°, Scharr 0.913°, accurate 0.001°.
        // Bounds: ±5 % around the model for the reference kernels; accurate < 0.05°.
        let (m, grad) = sine_product(256, 16.0);
        for wrap in [Wrap::Repeat, Wrap::Clamp] {
            // Clamp's reflection is not the sine's continuation: skip 8 px at the border.
            let margin = if wrap == Wrap::Clamp { 8 } else { 0 };
            for y_down in [false, true] {
                let s = |kernel| HeightSettings {
                    size: 1.0,
                    height_scale: 0.01,
                    kernel,
                    wrap,
                    y_down,
                };
                let e = |k| mean_error(&m, &s(k), &grad, margin);
                let (acc, cen, sob, sch) = (
                    e(Kernel::Accurate),
                    e(Kernel::Central),
                    e(Kernel::Sobel),
                    e(Kernel::Scharr),
                );
                assert!(acc < 0.05, "{wrap:?}: accurate {acc}°");
                assert!((cen / 0.435 - 1.0).abs() < 0.05, "{wrap:?}: central {cen}°");
                assert!((sob / 1.073 - 1.0).abs() < 0.05, "{wrap:?}: sobel {sob}°");
                assert!((sch / 0.913 - 1.0).abs() < 0.05, "{wrap:?}: scharr {sch}°");
            }
        }
    }

    #[test]
    fn accurate_kernel_is_exact_to_quantisation_at_64_px_per_period() {
        // 16-bit quantisation alone moves a height by ≤ 1/131070; through the
        // 8th-order stencil (Σ|c| = 2.08) that bounds the gradient error by 1.59e-5
        // per pixel, × strength k = 0.05 · 256 = 12.8 → a slope error ≤ 2.0e-4, i.e.
        // ≤ 0.0117° of normal: the bound (measured mean 0.004°). The central
        // difference's truncation error (measured 0.032°) must stay above twice it,
        // so the test tells the kernels apart.
        let (m, grad) = sine_product(256, 64.0);
        let s = |kernel| HeightSettings {
            size: 1.0,
            height_scale: 0.05,
            kernel,
            ..Default::default()
        };
        let acc = mean_error(&m, &s(Kernel::Accurate), &grad, 0);
        let cen = mean_error(&m, &s(Kernel::Central), &grad, 0);
        assert!(acc < 0.0117, "accurate {acc}°");
        assert!(
            cen > 2.0 * 0.0117,
            "central {cen}° (the test must separate the kernels)"
        );
    }

    #[test]
    fn gaussian_bump_for_every_kernel_and_wrap_mode() {
        // h = exp(−r²/2σ²), σ = 10 px, centred in 128²; it is < 1e-17 at the border,
        // so both wrap modes see the same field. Smoothing kernels blur the bump:
        // bounds are 1.25× the measured errors (accurate 0.002°, central 0.30°,
        // Sobel 0.75°, Scharr 0.64°), accurate additionally below 0.05°.
        let (n, sigma) = (128usize, 10.0f64);
        let c = 63.5;
        let m = field(n, |x, y| {
            (-((x - c).powi(2) + (y - c).powi(2)) / (2.0 * sigma * sigma)).exp()
        });
        let grad = |x: f64, y: f64| {
            let g = (-((x - c).powi(2) + (y - c).powi(2)) / (2.0 * sigma * sigma)).exp();
            (-(x - c) / (sigma * sigma) * g, -(y - c) / (sigma * sigma) * g)
        };
        for wrap in [Wrap::Repeat, Wrap::Clamp] {
            for y_down in [false, true] {
                for (kernel, bound) in [
                    (Kernel::Accurate, 0.05),
                    (Kernel::Central, 0.375),
                    (Kernel::Sobel, 0.94),
                    (Kernel::Scharr, 0.8),
                ] {
                    let s = HeightSettings {
                        size: 1.0,
                        height_scale: 0.05,
                        kernel,
                        wrap,
                        y_down,
                    };
                    let e = mean_error(&m, &s, grad, 0);
                    assert!(e < bound, "{kernel:?} {wrap:?} y_down={y_down}: {e}°");
                }
            }
        }
    }

    #[test]
    fn repeat_is_seamless_and_clamp_is_not() {
        // A ramp that wraps (0 → 1 across the map) has a cliff between the last and
        // first column when tiled: repeat must see it at the border, clamp must not.
        let m = field(32, |x, _| x / 32.0);
        let s = HeightSettings {
            kernel: Kernel::Central,
            ..Default::default()
        };
        let rep = height_to_normals(&m, &s);
        let cla = height_to_normals(&m, &HeightSettings { wrap: Wrap::Clamp, ..s });
        let interior = rep[16 * 32 + 16];
        assert!(
            crate::normal::encode::angle_deg(rep[16 * 32], interior) > 10.0,
            "repeat sees the tiling seam"
        );
        assert!(
            crate::normal::encode::angle_deg(cla[16 * 32], interior) < 1e-3,
            "clamp continues the ramp"
        );
    }
}
