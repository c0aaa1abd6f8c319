//! Normal-map files: encoding, MIP levels, height-map input.
//!
//! Encoding (docs/CONVENTIONS.md): RGB = n·0.5 + 0.5, linear (no sRGB or gamma
//! chunk), rounded to nearest so a flat normal is exactly (128, 128, 255) in 8 bit
//! and (32768, 32768, 65535) in 16 bit. `xy` writes R, G = n.xy·0.5 + 0.5 and B = 0:
//! the consumer reconstructs z = √(1 − x² − y²).

use super::height::HeightMap;
use crate::BakeError;
use glam::Vec3;
use std::path::Path;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    #[default]
    Xyz,
    Xy,
}

/// Quantise a unit normal to `bits` per channel.
#[inline]
pub fn quantize(n: Vec3, bits: u32, format: Format) -> [u16; 3] {
    let max = ((1u32 << bits) - 1) as f32;
    // n·0.5 + 0.5 puts 0 exactly on a rounding boundary (127.5 in 8 bit): float noise
    // of ±1e-8 would flip flat texels between 127 and 128. Components within half a
    // 16-bit step of zero are zero.
    let q = |v: f32| {
        let v = if v.abs() < 1.0 / 65536.0 { 0.0 } else { v };
        ((v * 0.5 + 0.5).clamp(0.0, 1.0) * max).round() as u16
    };
    match format {
        Format::Xyz => [q(n.x), q(n.y), q(n.z)],
        Format::Xy => [q(n.x), q(n.y), 0],
    }
}

/// Decode an 8/16-bit normal (xyz format) back to a unit vector.
pub fn dequantize(c: [u16; 3], bits: u32) -> Vec3 {
    let max = ((1u32 << bits) - 1) as f32;
    Vec3::new(
        c[0] as f32 / max * 2.0 - 1.0,
        c[1] as f32 / max * 2.0 - 1.0,
        c[2] as f32 / max * 2.0 - 1.0,
    )
    .normalize_or(Vec3::Z)
}

/// Angle between two vectors in degrees, accurate for tiny angles
/// (atan2(|a × b|, a · b) in f64; acos loses everything below ~0.02° in f32).
pub fn angle_deg(a: Vec3, b: Vec3) -> f64 {
    let (a, b) = (a.as_dvec3(), b.as_dvec3());
    a.cross(b).length().atan2(a.dot(b)).to_degrees()
}

/// One 2×2 box-filtered, renormalised MIP level below `n` (odd sizes keep their last row/column).
pub fn downsample(w: usize, h: usize, n: &[Vec3]) -> (usize, usize, Vec<Vec3>) {
    let (w2, h2) = ((w / 2).max(1), (h / 2).max(1));
    let mut out = Vec::with_capacity(w2 * h2);
    for y in 0..h2 {
        for x in 0..w2 {
            let mut s = Vec3::ZERO;
            for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                let (sx, sy) = ((2 * x + dx).min(w - 1), (2 * y + dy).min(h - 1));
                s += n[sy * w + sx];
            }
            out.push(s.normalize_or(Vec3::Z));
        }
    }
    (w2, h2, out)
}

/// Encode as PNG bytes.
pub fn png_bytes(w: usize, h: usize, n: &[Vec3], bits: u32, format: Format) -> Result<Vec<u8>, String> {
    let mut out = std::io::Cursor::new(Vec::new());
    if bits == 16 {
        let data: Vec<u16> = n.iter().flat_map(|v| quantize(*v, 16, format)).collect();
        let img = image::ImageBuffer::<image::Rgb<u16>, _>::from_raw(w as u32, h as u32, data).ok_or("size")?;
        img.write_to(&mut out, image::ImageFormat::Png)
            .map_err(|e| e.to_string())?;
    } else {
        let data: Vec<u8> = n
            .iter()
            .flat_map(|v| quantize(*v, 8, format).map(|c| c as u8))
            .collect();
        let img = image::RgbImage::from_raw(w as u32, h as u32, data).ok_or("size")?;
        img.write_to(&mut out, image::ImageFormat::Png)
            .map_err(|e| e.to_string())?;
    }
    Ok(out.into_inner())
}

/// Which channel of a colour height map to read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Channel {
    /// R (grey maps have R = G = B).
    #[default]
    R,
    G,
    B,
    A,
}

/// Read a height map: 8/16-bit grey or RGB(A) PNG (full precision kept) or float
/// EXR. Returns the map, its quantisation step (0 for float input) and the
/// record of the bytes decoded.
pub fn load_height(path: &Path, channel: Channel) -> Result<(HeightMap, f32, kiln_scene::SourceFile), BakeError> {
    let bad = |m: String| BakeError::Input {
        path: path.to_path_buf(),
        message: m,
    };
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase());
    let ci = channel as usize;
    let (w, h, values, step, source) = if ext.as_deref() == Some("exr") {
        let (img, source) = kiln_scene::read_float_image(path).map_err(|e| match e {
            kiln_scene::SceneError::Image { message, .. } => bad(message),
            e => bad(e.to_string()),
        })?;
        (
            img.width,
            img.height,
            img.texels.iter().map(|t| t[ci]).collect::<Vec<f32>>(),
            0.0,
            source,
        )
    } else {
        let (bytes, source) = kiln_scene::SourceFile::read(path).map_err(|e| bad(format!("cannot read: {e}")))?;
        let img =
            kiln_scene::texture::decode_image(&bytes, None).map_err(|e| bad(format!("cannot decode image: {e}")))?;
        let step = match img.color() {
            image::ColorType::L16 | image::ColorType::La16 | image::ColorType::Rgb16 | image::ColorType::Rgba16 => {
                1.0 / 65535.0
            }
            image::ColorType::Rgb32F | image::ColorType::Rgba32F => 0.0,
            _ => 1.0 / 255.0,
        };
        let rgba = img.to_rgba32f();
        let (w, h) = rgba.dimensions();
        (
            w as usize,
            h as usize,
            rgba.pixels().map(|p| p[ci]).collect(),
            step,
            source,
        )
    };
    if w == 0 || h == 0 {
        return Err(bad("image has zero size".into()));
    }
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        let what = if values[i].is_nan() { "NaN" } else { "Inf" };
        return Err(bad(format!("{what} at pixel ({}, {})", i % w, i / w)));
    }
    Ok((
        HeightMap {
            width: w,
            height: h,
            values,
        },
        step,
        source,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flat_normals_round_trip_exactly_in_8_and_16_bit() {
        assert_eq!(quantize(Vec3::Z, 8, Format::Xyz), [128, 128, 255]);
        assert_eq!(quantize(Vec3::Z, 16, Format::Xyz), [32768, 32768, 65535]);
        assert_eq!(quantize(Vec3::new(0.3, -0.4, 0.866).normalize(), 8, Format::Xy)[2], 0);
        // Decoding 128,128,255 gives a normal within 0.32° of +Z (half a step).
        let d = dequantize([128, 128, 255], 8);
        assert!(d.angle_between(Vec3::Z).to_degrees() < 0.32);
        // Any unit normal survives quantisation within half a code step per channel,
        // an error of at most √3 / (2^bits − 1) in normal units: atan(√3/255) = 0.389°
        // in 8 bit, atan(√3/65535) = 0.0015° in 16 bit.
        for (bits, bound) in [(8u32, 0.389f64), (16, 0.0016)] {
            for i in 0..2000 {
                let z = 1.0 - (i as f32 + 0.5) / 2000.0; // the upper hemisphere
                let phi = i as f32 * 2.399_963; // golden angle
                let r = (1.0 - z * z).sqrt();
                let n = Vec3::new(r * phi.cos(), r * phi.sin(), z);
                let err = angle_deg(dequantize(quantize(n, bits, Format::Xyz), bits), n);
                assert!(err < bound, "{bits}-bit: {n} off by {err}°");
            }
        }
    }

    #[test]
    fn mip_levels_stay_unit_length() {
        let n: Vec<Vec3> = (0..64)
            .map(|i| Vec3::new((i as f32 * 0.7).sin(), (i as f32 * 1.3).cos(), 1.0).normalize())
            .collect();
        let (w, h, m) = downsample(8, 8, &n);
        assert_eq!((w, h, m.len()), (4, 4, 16));
        assert!(m.iter().all(|v| (v.length() - 1.0).abs() < 1e-6));
        let (w, h, m) = downsample(1, 1, &[Vec3::Z]);
        assert_eq!((w, h), (1, 1));
        assert_eq!(m[0], Vec3::Z);
    }

    #[test]
    fn png_is_linear_with_no_colour_space_chunks() {
        let bytes = png_bytes(2, 2, &[Vec3::Z; 4], 8, Format::Xyz).unwrap();
        for chunk in [b"sRGB", b"gAMA", b"iCCP"] {
            assert!(
                !bytes.windows(4).any(|w| w == chunk),
                "PNG has {}",
                String::from_utf8_lossy(chunk)
            );
        }
        let img = image::load_from_memory(&bytes).unwrap().to_rgb8();
        assert_eq!(img.get_pixel(1, 1).0, [128, 128, 255]);
    }
}
