//! Image encoding for bake outputs: RGBA f32 EXR atlases, their sRGB previews,
//! and pictures of an atlas's charts. Everything is encoded in memory; the
//! all-or-nothing writers put the bytes on disk.

use crate::BakeError;
use std::path::Path;

/// Encode an RGBA f32 EXR (ZIP compressed) in memory.
pub fn exr_bytes(width: u32, height: u32, rgba: &[[f32; 4]]) -> Result<Vec<u8>, String> {
    use exr::prelude::*;
    let w = width as usize;
    let channels = SpecificChannels::rgba(|p: Vec2<usize>| {
        let t = rgba[p.y() * w + p.x()];
        (t[0], t[1], t[2], t[3])
    });
    let image = Image::from_encoded_channels((w, height as usize), Encoding::SMALL_LOSSLESS, channels);
    let mut out = std::io::Cursor::new(Vec::new());
    image.write().to_buffered(&mut out).map_err(|e| e.to_string())?;
    Ok(out.into_inner())
}

/// Write an RGBA f32 EXR (ZIP compressed), all or nothing.
pub fn write_exr(path: &Path, width: u32, height: u32, rgba: &[[f32; 4]]) -> Result<(), BakeError> {
    let bytes = exr_bytes(width, height, rgba).map_err(|e| super::out_err(path, e))?;
    super::write_all_or_nothing(&[(path.to_path_buf(), bytes)])
}

/// An 8-bit PNG of `channels`-channel data (1 grey, 3 RGB, 4 RGBA), row-major.
pub fn png_bytes(width: u32, height: u32, channels: u8, data: Vec<u8>) -> Result<Vec<u8>, String> {
    let mut out = std::io::Cursor::new(Vec::new());
    let written = match channels {
        1 => image::GrayImage::from_raw(width, height, data).map(|i| i.write_to(&mut out, image::ImageFormat::Png)),
        3 => image::RgbImage::from_raw(width, height, data).map(|i| i.write_to(&mut out, image::ImageFormat::Png)),
        4 => image::RgbaImage::from_raw(width, height, data).map(|i| i.write_to(&mut out, image::ImageFormat::Png)),
        _ => None,
    };
    match written {
        None => Err("bad image size".into()),
        Some(r) => r.map(|()| out.into_inner()).map_err(|e| e.to_string()),
    }
}

/// A 16-bit grey PNG, row-major.
pub fn png16_grey_bytes(width: u32, height: u32, data: Vec<u16>) -> Result<Vec<u8>, String> {
    let img =
        image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(width, height, data).ok_or("bad image size")?;
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png)
        .map_err(|e| e.to_string())?;
    Ok(out.into_inner())
}

/// sRGB preview of an atlas: exposure puts the 99th percentile of valid luminance
/// (Rec. 709, docs/CONVENTIONS.md)
/// at 0.9; dilated texels are shown as they are (what bilinear filtering reads).
pub fn preview_png(width: u32, height: u32, rgba: &[[f32; 4]]) -> Result<Vec<u8>, String> {
    let mut lum: Vec<f32> = rgba
        .iter()
        .filter(|t| t[3] > 0.0)
        .map(|t| 0.2126 * t[0] + 0.7152 * t[1] + 0.0722 * t[2])
        .collect();
    lum.sort_by(f32::total_cmp);
    let p99 = lum.get((lum.len() as f64 * 0.99) as usize).copied().unwrap_or(1.0);
    let exposure = if p99 > 0.0 { 0.9 / p99 } else { 1.0 };
    let mut buf = Vec::with_capacity(rgba.len() * 3);
    for t in rgba {
        for c in &t[..3] {
            buf.push((kiln_scene::texture::linear_to_srgb(c * exposure) * 255.0).round() as u8);
        }
    }
    png_bytes(width, height, 3, buf)
}

/// A picture of an atlas's layout: each chart in its own colour, gutters dark.
pub fn atlas_picture_png(width: u32, height: u32, charts: &[u32]) -> Result<Vec<u8>, String> {
    let colour = |c: u32| -> [u8; 3] {
        if c == u32::MAX {
            return [24, 24, 28];
        }
        // Golden-angle hues, bright and saturated, so neighbours differ.
        let h = (c as f32 * 0.618_034).fract() * 6.0;
        let x = 1.0 - ((h % 2.0) - 1.0).abs();
        let (r, g, b) = match h as u32 {
            0 => (1.0, x, 0.0),
            1 => (x, 1.0, 0.0),
            2 => (0.0, 1.0, x),
            3 => (0.0, x, 1.0),
            4 => (x, 0.0, 1.0),
            _ => (1.0, 0.0, x),
        };
        [
            (60.0 + 195.0 * r) as u8,
            (60.0 + 195.0 * g) as u8,
            (60.0 + 195.0 * b) as u8,
        ]
    };
    png_bytes(width, height, 3, charts.iter().flat_map(|&c| colour(c)).collect())
}
