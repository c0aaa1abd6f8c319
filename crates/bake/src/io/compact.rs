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
/// half a step of rgb at its multiplier, (0.5/255)·(a/255)·range, plus f32
/// rounding. Values above `range` cannot occur (the range covers the atlas).
pub fn rgbm_bound(p: [u8; 4], range: f32) -> f32 {
    0.5 / 255.0 * (p[3] as f32 / 255.0) * range * (1.0 + 1e-5)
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

/// VK_FORMAT_R16G16B16A16_SFLOAT (Vulkan 1.0 §"Formats").
const VK_FORMAT_R16G16B16A16_SFLOAT: u32 = 97;
const KTX2_IDENTIFIER: [u8; 12] = [0xAB, 0x4B, 0x54, 0x58, 0x20, 0x32, 0x30, 0xBB, 0x0D, 0x0A, 0x1A, 0x0A];

/// The KTX 2.0 file of an atlas: RGBA16F, one level, no supercompression, rows
/// top first (`KTXorientation` "rd"), the basic data format descriptor of a
/// linear RGBA float texel (Khronos KTX 2.0 §3, Data Format 1.3 §5).
/// Values beyond ±65504 (half's largest) are clamped to it.
pub fn ktx2_rgba16f(width: u32, height: u32, rgba: &[[f32; 4]]) -> Vec<u8> {
    fn u32s(out: &mut Vec<u8>, v: &[u32]) {
        v.iter().for_each(|x| out.extend(x.to_le_bytes()));
    }
    // Data format descriptor: its total size, then the basic block the ktx2
    // crate derives from the format (linear, BT.709, four float samples).
    let (basic, type_size) =
        ktx2::dfd::Basic::from_format(ktx2::Format::R16G16B16A16_SFLOAT).expect("a format the DFD table knows");
    let block = ktx2::dfd::Block::Basic(basic).to_vec();
    let mut dfd = (4 + block.len() as u32).to_le_bytes().to_vec();
    dfd.extend(block);
    // Key/value data, keys in byte order, each entry padded to 4 bytes.
    let mut kvd = Vec::new();
    for (k, v) in [
        ("KTXorientation", "rd"),
        ("KTXwriter", concat!("Kiln ", env!("CARGO_PKG_VERSION"))),
    ] {
        let entry = [k.as_bytes(), &[0], v.as_bytes(), &[0]].concat();
        kvd.extend((entry.len() as u32).to_le_bytes());
        kvd.extend(entry);
        while kvd.len() % 4 != 0 {
            kvd.push(0);
        }
    }
    let texels: Vec<u8> = rgba
        .iter()
        .flat_map(|t| t.map(|v| half::f16::from_f32(v.clamp(-65504.0, 65504.0)).to_bits()))
        .flat_map(u16::to_le_bytes)
        .collect();
    let dfd_offset = 12 + 36 + 32 + 24;
    let kvd_offset = dfd_offset + dfd.len();
    let level_offset = (kvd_offset + kvd.len()).div_ceil(8) * 8;
    let mut out = KTX2_IDENTIFIER.to_vec();
    u32s(
        &mut out,
        &[VK_FORMAT_R16G16B16A16_SFLOAT, type_size, width, height, 0, 0, 1, 1, 0],
    );
    u32s(
        &mut out,
        &[dfd_offset as u32, dfd.len() as u32, kvd_offset as u32, kvd.len() as u32],
    );
    out.extend(0u64.to_le_bytes()); // no supercompression global data
    out.extend(0u64.to_le_bytes());
    for v in [level_offset as u64, texels.len() as u64, texels.len() as u64] {
        out.extend(v.to_le_bytes());
    }
    out.extend(dfd);
    out.extend(kvd);
    out.resize(level_offset, 0);
    out.extend(texels);
    out
}

/// Read a KTX2 file Kiln wrote (through the `ktx2` crate's parser): its size and
/// RGBA texels as f32.
pub fn read_ktx2_rgba16f(bytes: &[u8]) -> Result<(u32, u32, Vec<[f32; 4]>), String> {
    let r = ktx2::Reader::new(bytes).map_err(|e| format!("not a KTX2 file: {e:?}"))?;
    let h = r.header();
    if h.format != Some(ktx2::Format::R16G16B16A16_SFLOAT) {
        return Err(format!("format {:?}, expected R16G16B16A16_SFLOAT", h.format));
    }
    if h.supercompression_scheme.is_some() || h.level_count != 1 || h.face_count != 1 {
        return Err("expected one uncompressed level of one face".into());
    }
    kiln_scene::texture::check_image_size(h.pixel_width as u64, h.pixel_height as u64)?;
    let level = r.levels().next().ok_or("no level")?;
    let n = h.pixel_width as usize * h.pixel_height.max(1) as usize;
    if level.data.len() != n * 8 {
        return Err(format!(
            "level holds {} bytes, {n} texels need {}",
            level.data.len(),
            n * 8
        ));
    }
    let texels = level
        .data
        .chunks_exact(8)
        .map(|t| std::array::from_fn(|k| half::f16::from_le_bytes([t[2 * k], t[2 * k + 1]]).to_f32()))
        .collect();
    Ok((h.pixel_width, h.pixel_height.max(1), texels))
}

/// The largest error RGBA16F may add to a value `v`: half a unit in the last
/// place of binary16 (2⁻¹¹ relative, 2⁻²⁵ absolute below the normal range),
/// and clamping beyond 65504.
pub fn half_bound(v: f32) -> f32 {
    if v.abs() > 65504.0 {
        return v.abs() - 65504.0 + 32.0;
    }
    (v.abs() * 2f32.powi(-11)).max(2f32.powi(-25)) * (1.0 + 1e-5)
}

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
        assert_eq!(rgbm_range(0.3), 1.0);
        assert_eq!(rgbm_range(5.0), 8.0);
        assert_eq!(rgbm_range(16.0), 16.0);
        assert_eq!(rgbm_range(f32::NAN), 1.0);
    }

    #[test]
    fn ktx2_round_trips_through_an_independent_parser() {
        let (w, h) = (5u32, 3u32);
        let rgba: Vec<[f32; 4]> = (0..w * h)
            .map(|i| [i as f32 * 0.37, 1e-6 * i as f32, 7e4, (i % 2) as f32])
            .collect();
        let bytes = ktx2_rgba16f(w, h, &rgba);
        let r = ktx2::Reader::new(&bytes[..]).expect("ktx2 parses it");
        let dfd = r.basic_dfd().expect("a basic DFD block");
        assert_eq!(dfd.sample_information.len(), 4);
        assert_eq!(r.transfer_function(), Some(ktx2::TransferFunction::Linear));
        assert_eq!(r.header().type_size, 2);
        let kv: Vec<(&str, &[u8])> = r.key_value_data().collect();
        assert_eq!(kv[0], ("KTXorientation", &b"rd\0"[..]));
        let (rw, rh, back) = read_ktx2_rgba16f(&bytes).unwrap();
        assert_eq!((rw, rh), (w, h));
        for (a, b) in rgba.iter().zip(&back) {
            for k in 0..4 {
                assert!((a[k] - b[k]).abs() <= half_bound(a[k]), "{a:?} vs {b:?}");
            }
        }
        assert_eq!(back[1][2], 65504.0, "clamped to half's largest");
    }
}
