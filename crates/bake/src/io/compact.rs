//! Compact light-map encodings written beside the EXR (which stays the source of
//! truth): RGBM in an 8-bit PNG, and KTX2 RGBA16F. docs/CONVENTIONS.md,
//! "Compact encodings", gives each layout, its decoding and its error bound;
//! `kiln check` decodes every copy and holds it to that bound.

use serde::{Deserialize, Serialize};

/// A compact encoding of the light-map atlases (`--encoding`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Encoding {
    /// RGB × A × range in an 8-bit RGBA PNG, as three.js's `RGBMLoader` reads it.
    Rgbm,
    /// KTX 2.0, VK_FORMAT_R16G16B16A16_SFLOAT, one level.
    Ktx2,
}

impl Encoding {
    /// The file of atlas `i` in this encoding.
    pub fn file(self, i: usize) -> String {
        match self {
            Encoding::Rgbm => format!("lightmap-{i}.rgbm.png"),
            Encoding::Ktx2 => format!("lightmap-{i}.ktx2"),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Encoding::Rgbm => "rgbm",
            Encoding::Ktx2 => "ktx2",
        }
    }
}

/// One encoded copy of an atlas, as bake.json and the glTF's root extras list it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Encoded {
    pub encoding: Encoding,
    pub uri: String,
    /// RGBM only: the multiplier range (decoded = rgb × a × range, bytes / 255).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub range: Option<f32>,
}

/// RGBM's range for an atlas whose largest channel value is `max`: the smallest
/// power of two at or above it, at least 1 (so nothing clips), at most 2¹⁶.
pub fn rgbm_range(max: f32) -> f32 {
    let m = if max.is_finite() { max.clamp(1.0, 65536.0) } else { 1.0 };
    2f32.powi(m.log2().ceil() as i32)
}

/// Encode one linear RGB value as RGBM bytes for `range` (Karis 2009, "RGBM color
/// encoding"; the rounding of three.js's encoder): a = ⌈max(rgb)/range · 255⌉/255,
/// at least 1/255; rgb = round(c / (range·a) · 255).
pub fn rgbm_encode(c: [f32; 3], range: f32) -> [u8; 4] {
    let m = (c[0].max(c[1]).max(c[2]) / range).clamp(0.0, 1.0);
    let a = ((m * 255.0).ceil().max(1.0)) / 255.0;
    let q = |v: f32| ((v.max(0.0) / (range * a)) * 255.0).round().clamp(0.0, 255.0) as u8;
    [q(c[0]), q(c[1]), q(c[2]), (a * 255.0).round() as u8]
}

/// Decode RGBM bytes: rgb / 255 · a / 255 · range.
pub fn rgbm_decode(p: [u8; 4], range: f32) -> [f32; 3] {
    let m = p[3] as f32 / 255.0 * range;
    [0, 1, 2].map(|k| p[k] as f32 / 255.0 * m)
}

/// The largest error RGBM may add to a channel of a texel whose bytes are `p`:
/// half a step of rgb at its multiplier m = (a/255)·range, (0.5/255)·m, plus
/// f32 rounding in the encoder's division and the decoder's products: 4 ulps
/// of m (a relative slack on the half step alone was a few 10⁻⁸ short of one
/// ulp of a decoded 0.15: `kiln check` failed two channels of a demo bake).
/// Values above `range` cannot occur (the range covers the atlas).
pub fn rgbm_bound(p: [u8; 4], range: f32) -> f32 {
    let m = p[3] as f32 / 255.0 * range;
    0.5 / 255.0 * m + 4.0 * f32::EPSILON * m
}

/// An 8-bit RGBA PNG of the atlas in RGBM for `range`.
pub fn rgbm_png(width: u32, height: u32, rgba: &[[f32; 4]], range: f32) -> Result<Vec<u8>, String> {
    let data: Vec<u8> = rgba
        .iter()
        .flat_map(|t| rgbm_encode([t[0], t[1], t[2]], range))
        .collect();
    let img = image::RgbaImage::from_raw(width, height, data).ok_or("bad image size")?;
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png)
        .map_err(|e| e.to_string())?;
    Ok(out.into_inner())
}

/// The RGBA bytes of an RGBM PNG.
pub fn read_rgbm_png(bytes: &[u8]) -> Result<(u32, u32, Vec<[u8; 4]>), String> {
    let img = kiln_scene::texture::decode_image(bytes, Some(image::ImageFormat::Png))?;
    if !matches!(img.color(), image::ColorType::Rgba8) {
        return Err(format!("is {:?}, RGBM is 8-bit RGBA", img.color()));
    }
    let img = img.to_rgba8();
    let (w, h) = img.dimensions();
    Ok((w, h, img.pixels().map(|p| p.0).collect()))
}

/// The KTX 2.0 file of an atlas: RGBA16F, one level, rows top first
/// ([`kiln_scene::ktx`] writes it). Values beyond ±65504 (half's largest) are
/// clamped to it.
pub fn ktx2_rgba16f(width: u32, height: u32, rgba: &[[f32; 4]]) -> Result<Vec<u8>, String> {
    let image = kiln_scene::ktx::Image {
        width,
        height,
        depth: 1,
        faces: 1,
        levels: vec![rgba.to_vec()],
    };
    kiln_scene::ktx::write_rgba16f(&image)
}

/// Read a KTX2 file Kiln wrote (through the `ktx2` crate's parser): its size and
/// RGBA texels as f32.
pub fn read_ktx2_rgba16f(bytes: &[u8]) -> Result<(u32, u32, Vec<[f32; 4]>), String> {
    let image = kiln_scene::ktx::read_rgba16f(bytes, kiln_scene::texture::MAX_IMAGE_SIDE as u32)?;
    if image.faces != 1 || image.depth != 1 || image.levels.len() != 1 {
        return Err("expected one level of one 2D face".into());
    }
    let (w, h) = (image.width, image.height);
    let texels = image.levels.into_iter().next().unwrap_or_default();
    Ok((w, h, texels))
}

pub use kiln_scene::ktx::half_bound;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rgbm_round_trips_within_its_bound_and_keeps_black_and_the_range() {
        for range in [1.0f32, 16.0, 1024.0] {
            assert_eq!(rgbm_encode([0.0; 3], range), [0, 0, 0, 1]);
            assert_eq!(rgbm_decode(rgbm_encode([range; 3], range), range), [range; 3]);
            let mut x = 0x1234_5678u32;
            for _ in 0..20000 {
                let c: [f32; 3] = std::array::from_fn(|_| {
                    x ^= x << 13;
                    x ^= x >> 17;
                    x ^= x << 5;
                    // Log-uniform over six decades below the range.
                    range * 10f32.powf(-6.0 * (x as f32 / u32::MAX as f32))
                });
                let p = rgbm_encode(c, range);
                let d = rgbm_decode(p, range);
                for k in 0..3 {
                    assert!((d[k] - c[k]).abs() <= rgbm_bound(p, range), "{c:?} → {p:?} → {d:?}");
                }
            }
        }
        // Two texels of a demo bake (range 4) whose decoded channel lay one f32
        // ulp past a bound that had only a relative slack on the half step.
        for c in [
            [0.150_557_47f32, 0.159_010_29, 0.093_407_26],
            [0.228_673_93, 0.208_302_62, 0.137_024_22],
        ] {
            let p = rgbm_encode(c, 4.0);
            let d = rgbm_decode(p, 4.0);
            for k in 0..3 {
                assert!((d[k] - c[k]).abs() <= rgbm_bound(p, 4.0), "{c:?} → {p:?} → {d:?}");
            }
        }
        assert_eq!(rgbm_range(0.3), 1.0);
        assert_eq!(rgbm_range(5.0), 8.0);
        assert_eq!(rgbm_range(16.0), 16.0);
        assert_eq!(rgbm_range(f32::NAN), 1.0);
    }
}
