//! MIP chains for material textures, built on the CPU before upload.
//!
//! Each level halves the size, rounding down as graphics APIs do, and is the 2×2
//! box average of the level above in linear values, down to 1×1 (Williams 1983,
//! "Pyramidal Parametrics"). Colour levels are averaged in linear light, then
//! sRGB-encoded for `Rgba8UnormSrgb`. Normal-map levels decode to vectors,
//! average and renormalise, then re-encode, so a minified bumpy region still
//! holds unit normals. Light maps get no MIPs: a lower level would blend texels of
//! neighbouring charts.

use crate::scene::ImageData;

/// What a texture holds, which decides how its levels are built and encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// Base colour: sRGB-encoded 8-bit.
    Color,
    /// Tangent-space normals: RGB = n·0.5 + 0.5, linear 8-bit.
    Normal,
    /// Other data (metallic-roughness): linear 8-bit, plainly averaged.
    Data,
}

fn linear_to_srgb(v: f32) -> f32 {
    let v = v.clamp(0.0, 1.0);
    if v <= 0.003_130_8 {
        v * 12.92
    } else {
        1.055 * v.powf(1.0 / 2.4) - 0.055
    }
}

fn unorm8(v: f32) -> u8 {
    (v.clamp(0.0, 1.0) * 255.0).round() as u8
}

/// Box-filter one level down.
fn down(w: u32, h: u32, t: &[[f32; 4]], role: Role) -> (u32, u32, Vec<[f32; 4]>) {
    let (w2, h2) = ((w / 2).max(1), (h / 2).max(1));
    let mut out = Vec::with_capacity((w2 * h2) as usize);
    for y in 0..h2 {
        for x in 0..w2 {
            let mut s = [0.0f32; 4];
            for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                let (xx, yy) = ((2 * x + dx).min(w - 1), (2 * y + dy).min(h - 1));
                let v = t[(yy * w + xx) as usize];
                for c in 0..4 {
                    s[c] += 0.25 * v[c];
                }
            }
            if role == Role::Normal {
                let n =
                    glam::Vec3::new(2.0 * s[0] - 1.0, 2.0 * s[1] - 1.0, 2.0 * s[2] - 1.0).normalize_or(glam::Vec3::Z);
                s = [n.x * 0.5 + 0.5, n.y * 0.5 + 0.5, n.z * 0.5 + 0.5, s[3]];
            }
            out.push(s);
        }
    }
    (w2, h2, out)
}

/// Every level of `img`, encoded as RGBA8 for its role, level 0 first.
pub fn chain(img: &ImageData, role: Role) -> Vec<(u32, u32, Vec<u8>)> {
    let encode = |t: &[[f32; 4]]| -> Vec<u8> {
        t.iter()
            .flat_map(|v| {
                let rgb = |c: f32| match role {
                    Role::Color => unorm8(linear_to_srgb(c)),
                    Role::Normal | Role::Data => unorm8(c),
                };
                [rgb(v[0]), rgb(v[1]), rgb(v[2]), unorm8(v[3])]
            })
            .collect()
    };
    let (mut w, mut h, mut level) = (img.width.max(1), img.height.max(1), img.texels.clone());
    let mut levels = vec![(w, h, encode(&level))];
    while w > 1 || h > 1 {
        let (w2, h2, next) = down(w, h, &level, role);
        levels.push((w2, h2, encode(&next)));
        (w, h, level) = (w2, h2, next);
    }
    levels
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colour_levels_average_in_linear_light_and_normals_stay_unit() {
        // Black and white texels average to linear 0.5: sRGB 188, not 128.
        let img = ImageData {
            width: 2,
            height: 1,
            texels: vec![[0.0, 0.0, 0.0, 1.0], [1.0, 1.0, 1.0, 1.0]],
        };
        let c = chain(&img, Role::Color);
        assert_eq!(c.len(), 2);
        assert_eq!(&c[1].2[..4], &[188, 188, 188, 255]);
        // Two normals tilted ±45° in x average to +Z, renormalised (not 0.707 long).
        let s = std::f32::consts::FRAC_1_SQRT_2;
        let img = ImageData {
            width: 2,
            height: 1,
            texels: vec![
                [s * 0.5 + 0.5, 0.5, s * 0.5 + 0.5, 1.0],
                [-s * 0.5 + 0.5, 0.5, s * 0.5 + 0.5, 1.0],
            ],
        };
        let n = chain(&img, Role::Normal);
        assert_eq!(&n[1].2[..4], &[128, 128, 255, 255]);
        // A 5×3 image: levels 2×1, 1×1.
        let img = ImageData {
            width: 5,
            height: 3,
            texels: vec![[0.5; 4]; 15],
        };
        let dims: Vec<(u32, u32)> = chain(&img, Role::Color).iter().map(|l| (l.0, l.1)).collect();
        assert_eq!(dims, vec![(5, 3), (2, 1), (1, 1)]);
    }
}
