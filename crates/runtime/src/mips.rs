//! MIP chains for material textures, built on the CPU before upload.
//!
//! Each level halves the size, rounding down as graphics APIs do, and is the 2×2
//! box average of the level above in linear values, down to 1×1 (Williams 1983,
//! "Pyramidal Parametrics"). Colour levels are averaged in linear light, then
//! sRGB-encoded for `Rgba8UnormSrgb`. Normal-map levels decode to vectors,
//! average and renormalise, then re-encode, so a minified bumpy region still
//! holds unit normals. Light maps get no MIPs: a lower level would blend texels of
//! neighbouring charts.

use crate::scene::{ImageData, ImageTexels};
use kiln_scene::texture::srgb_to_linear;
use std::sync::LazyLock;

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

/// Where 8-bit sRGB steps from k to k + 1, in linear values: [`srgb_to_linear`]
/// of (k + ½) / 255 for k in 0..255.
static SRGB8_STEPS: LazyLock<[f32; 255]> =
    LazyLock::new(|| std::array::from_fn(|k| srgb_to_linear((k as f32 + 0.5) / 255.0)));

/// Linear `v` as 8-bit sRGB: the byte whose step of the sRGB curve holds it
/// (round to nearest in sRGB, found among the steps' linear bounds in eight
/// comparisons, instead of a power function per channel). Every byte's own
/// decoded value encodes back to it; NaN and values below 0 give 0, above 1 255.
fn linear_to_srgb8(v: f32) -> u8 {
    SRGB8_STEPS.partition_point(|&t| t <= v) as u8
}

/// `v` in 0..=1 as 8-bit linear, rounded to nearest (half up); NaN gives 0.
/// Without `f32::round`, which is a libm call on x86-64's baseline.
fn unorm8(v: f32) -> u8 {
    let x = v.clamp(0.0, 1.0) * 255.0;
    let t = x as u8;
    t + (x - t as f32 >= 0.5) as u8
}

/// One linear texel encoded as RGBA8 for `role`.
fn encode(v: [f32; 4], role: Role) -> [u8; 4] {
    let rgb = |c: f32| match role {
        Role::Color => linear_to_srgb8(c),
        Role::Normal | Role::Data => unorm8(c),
    };
    [rgb(v[0]), rgb(v[1]), rgb(v[2]), unorm8(v[3])]
}

/// Box-filter one level down from a `w` × `h` level whose texel i is `at(i)`.
fn down(w: u32, h: u32, at: impl Fn(usize) -> [f32; 4], role: Role) -> (u32, u32, Vec<[f32; 4]>) {
    let (w2, h2) = ((w / 2).max(1), (h / 2).max(1));
    let mut out = Vec::with_capacity((w2 * h2) as usize);
    for y in 0..h2 {
        for x in 0..w2 {
            let mut s = [0.0f32; 4];
            for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                let (xx, yy) = ((2 * x + dx).min(w - 1), (2 * y + dy).min(h - 1));
                let v = at((yy * w + xx) as usize);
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

/// Level 0 of `img`, encoded as RGBA8 for its role: an 8-bit image already
/// in that encoding (sRGB colour, linear normals and data) as its own bytes;
/// any other image encoded texel by texel.
pub fn level0(img: &ImageData, role: Role) -> Vec<u8> {
    match &img.texels {
        ImageTexels::Rgba8 { texels, srgb } if *srgb == (role == Role::Color) => texels.as_flattened().to_vec(),
        _ => (0..img.len()).flat_map(|i| encode(img.texel(i), role)).collect(),
    }
}

/// Every level of `img`, encoded as RGBA8 for its role, level 0 first
/// ([`level0`]). The first level down reads `img`'s texels where they are
/// (an 8-bit image through a table), so no full-size float copy is made.
pub fn chain(img: &ImageData, role: Role) -> Vec<(u32, u32, Vec<u8>)> {
    let (w, h) = (img.width.max(1), img.height.max(1));
    let mut levels = vec![(w, h, level0(img, role))];
    if w == 1 && h == 1 {
        return levels;
    }
    let (mut w, mut h, mut level) = down(w, h, |i| img.texel(i), role);
    loop {
        levels.push((w, h, level.iter().flat_map(|&v| encode(v, role)).collect()));
        if w == 1 && h == 1 {
            return levels;
        }
        let (w2, h2, next) = down(w, h, |i| level[i], role);
        (w, h, level) = (w2, h2, next);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use kiln_scene::texture::srgb8_to_linear;

    #[test]
    fn colour_levels_average_in_linear_light_and_normals_stay_unit() {
        // Black and white texels average to linear 0.5: sRGB 188, not 128.
        let img = ImageData::linear(2, 1, vec![[0.0, 0.0, 0.0, 1.0], [1.0, 1.0, 1.0, 1.0]]);
        let c = chain(&img, Role::Color);
        assert_eq!(c.len(), 2);
        assert_eq!(&c[1].2[..4], &[188, 188, 188, 255]);
        // Two normals tilted ±45° in x average to +Z, renormalised (not 0.707 long).
        let s = std::f32::consts::FRAC_1_SQRT_2;
        let img = ImageData::linear(
            2,
            1,
            vec![
                [s * 0.5 + 0.5, 0.5, s * 0.5 + 0.5, 1.0],
                [-s * 0.5 + 0.5, 0.5, s * 0.5 + 0.5, 1.0],
            ],
        );
        let n = chain(&img, Role::Normal);
        assert_eq!(&n[1].2[..4], &[128, 128, 255, 255]);
        // A 5×3 image: levels 2×1, 1×1.
        let img = ImageData::linear(5, 3, vec![[0.5; 4]; 15]);
        let dims: Vec<(u32, u32)> = chain(&img, Role::Color).iter().map(|l| (l.0, l.1)).collect();
        assert_eq!(dims, vec![(5, 3), (2, 1), (1, 1)]);
    }

    #[test]
    fn eight_bit_images_upload_their_own_bytes_and_encode_as_the_srgb_formula() {
        // Every byte decodes and encodes back to itself, in both encodings.
        for b in 0..=255u8 {
            assert_eq!(linear_to_srgb8(srgb8_to_linear(b)), b, "sRGB {b}");
            assert_eq!(unorm8(b as f32 / 255.0), b, "linear {b}");
        }
        // The table encoder is the sRGB formula's rounding (as the headless
        // renderer's PNGs encode): over a dense sweep of
        // [0, 1] they agree except within 1e-6 (relative) of a step, where
        // the formula's own float error decides.
        let steps = &*SRGB8_STEPS;
        for i in 0..=200_000 {
            let v = i as f32 / 200_000.0;
            if steps.iter().any(|&t| (v - t).abs() <= 1e-6 * t.max(1e-3)) {
                continue;
            }
            assert_eq!(linear_to_srgb8(v), crate::offscreen::encode_srgb(v), "linear {v}");
        }
        assert_eq!(
            [linear_to_srgb8(f32::NAN), linear_to_srgb8(-1.0), linear_to_srgb8(2.0)],
            [0, 0, 255]
        );
        assert_eq!(
            [unorm8(f32::NAN), unorm8(-1.0), unorm8(2.0), unorm8(0.5 / 255.0)],
            [0, 0, 255, 1]
        );
        // A 3×2 8-bit sRGB image: level 0 is its bytes in the colour role, and
        // every level matches the chain of its linear twin, byte for byte.
        let bytes: Vec<[u8; 4]> = (0..6u8).map(|i| [i * 40, 255 - i * 30, 7 + i, 255 - i]).collect();
        let eight = ImageData {
            width: 3,
            height: 2,
            texels: ImageTexels::Rgba8 {
                texels: bytes.clone(),
                srgb: true,
            },
        };
        let twin = ImageData::linear(3, 2, (0..6).map(|i| eight.texel(i)).collect());
        assert_eq!(level0(&eight, Role::Color), bytes.as_flattened());
        for role in [Role::Color, Role::Normal, Role::Data] {
            assert_eq!(chain(&eight, role), chain(&twin, role), "{role:?}");
        }
        // Read as data, the same bytes are decoded and stored linear.
        let data = level0(&eight, Role::Data);
        assert_eq!(
            data[4..8],
            [40, 225, 8]
                .map(|v| unorm8(srgb8_to_linear(v)))
                .into_iter()
                .chain([254])
                .collect::<Vec<_>>()
        );
    }
}
