//! Decoded material textures and bilinear sampling.
//!
//! Texels read linear (colour textures are sRGB-decoded), so filtering happens
//! in linear space as the glTF spec requires. An 8-bit image keeps its 8-bit
//! texels (4 bytes each, a quarter of linear f32 RGBA) and decodes each tap
//! through a table, to the same f32 values a linear copy would hold. UV (0, 0) is the
//! image's top-left corner (glTF convention); texel (x, y) has its centre at
//! uv ((x + 0.5) / W, (y + 0.5) / H).

use glam::{Vec2, Vec4};

/// How a texture coordinate outside [0, 1] is folded back (glTF sampler wrap modes).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Wrap {
    #[default]
    Repeat,
    ClampToEdge,
    MirroredRepeat,
}

impl Wrap {
    /// Texel index `i` of an axis of `n` texels, folded in by this mode.
    #[inline]
    fn fold(self, i: i64, n: i64) -> usize {
        // Every mode leaves an index on the axis where it is (and most lookups
        // land there): no 64-bit division for them.
        if (0..n).contains(&i) {
            return i as usize;
        }
        let r = match self {
            Wrap::Repeat => i.rem_euclid(n),
            Wrap::ClampToEdge => i.clamp(0, n - 1),
            Wrap::MirroredRepeat => {
                let p = i.rem_euclid(2 * n);
                if p < n { p } else { 2 * n - 1 - p }
            }
        };
        r as usize
    }
}

/// The four texels a bilinear lookup at `uv` blends (top-left, top-right,
/// bottom-left, bottom-right, as indices into row-major texels) and its
/// weights along x and y; None where `uv` is not finite. Texel centres sit at
/// half-integers.
#[inline]
fn taps(width: u32, height: u32, wrap_s: Wrap, wrap_t: Wrap, uv: Vec2) -> Option<([usize; 4], f32, f32)> {
    let (w, h) = (width as i64, height as i64);
    // Shift so that integer coordinates hit texel centres.
    let x = uv.x as f64 * w as f64 - 0.5;
    let y = uv.y as f64 * h as f64 - 0.5;
    if !x.is_finite() || !y.is_finite() {
        return None;
    }
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = ((x - x0) as f32, (y - y0) as f32);
    let (x0, y0) = (x0 as i64, y0 as i64);
    // The two columns and rows, each folded once.
    let (xa, xb) = (wrap_s.fold(x0, w), wrap_s.fold(x0.wrapping_add(1), w));
    let (ya, yb) = (wrap_t.fold(y0, h), wrap_t.fold(y0.wrapping_add(1), h));
    let (ra, rb) = (ya * width as usize, yb * width as usize);
    Some(([ra + xa, ra + xb, rb + xa, rb + xb], fx, fy))
}

/// A texture's alpha channel ([`Texture::alpha_map`]), sampled as the
/// texture is.
#[derive(Debug, Clone)]
pub struct AlphaMap {
    width: u32,
    height: u32,
    /// Row-major, top row first, in [0, 1].
    alpha: Vec<f32>,
    wrap_s: Wrap,
    wrap_t: Wrap,
}

impl AlphaMap {
    /// An alpha map of `alpha` (row-major, top row first, in [0, 1]; `width`
    /// × `height` of them) with these wrap modes.
    ///
    /// # Panics
    /// Where `alpha` does not hold `width` × `height` values (a caller's
    /// mistake).
    pub fn new(width: u32, height: u32, alpha: Vec<f32>, (wrap_s, wrap_t): (Wrap, Wrap)) -> AlphaMap {
        assert_eq!(alpha.len(), width as usize * height as usize, "alpha map: value count");
        AlphaMap {
            width,
            height,
            alpha,
            wrap_s,
            wrap_t,
        }
    }

    /// Value `i` (row-major).
    #[inline]
    pub fn value(&self, i: usize) -> f32 {
        self.alpha[i]
    }

    /// Bilinear lookup at `uv`, as [`Texture::sample_bilinear`]'s alpha.
    #[inline]
    pub fn sample_bilinear(&self, uv: Vec2) -> f32 {
        let Some(([a, b, c, d], fx, fy)) = taps(self.width, self.height, self.wrap_s, self.wrap_t, uv) else {
            return self.alpha[0];
        };
        // glam's `lerp`, so the value is the texture's alpha bit for bit.
        let lerp = |p: f32, q: f32, f: f32| p * (1.0 - f) + q * f;
        let t = &self.alpha;
        lerp(lerp(t[a], t[b], fx), lerp(t[c], t[d], fx), fy)
    }
}

/// A decoded RGBA texture in linear values.
#[derive(Debug, Clone)]
pub struct Texture {
    pub name: String,
    pub width: u32,
    pub height: u32,
    /// Row-major, top row first.
    texels: Texels,
    pub wrap_s: Wrap,
    pub wrap_t: Wrap,
}

/// How a texture holds its texels.
#[derive(Debug, Clone)]
enum Texels {
    /// An 8-bit image's texels as stored, read through [`SRGB8`] (colour)
    /// or [`UNORM8`] (linear data and alpha).
    Unorm8 { rgba: Vec<[u8; 4]>, srgb: bool },
    /// Linear RGBA.
    Float(Vec<Vec4>),
}

/// v / 255 for every 8-bit v: linear data and alpha.
static UNORM8: std::sync::LazyLock<[f32; 256]> = std::sync::LazyLock::new(|| std::array::from_fn(|v| v as f32 / 255.0));
/// [`srgb_to_linear`] of v / 255 for every 8-bit v: colour.
static SRGB8: std::sync::LazyLock<[f32; 256]> =
    std::sync::LazyLock::new(|| std::array::from_fn(|v| srgb_to_linear(v as f32 / 255.0)));

impl Texture {
    /// A texture of linear RGBA `texels` (row-major, top row first; `width`
    /// × `height` of them), repeating.
    ///
    /// # Panics
    /// Where `texels` does not hold `width` × `height` texels: a caller's
    /// mistake, not an input's (importers size the vector from the image).
    pub fn from_texels(name: &str, width: u32, height: u32, texels: Vec<Vec4>) -> Texture {
        Texture::holding(name, (width, height, texels.len()), Texels::Float(texels))
    }

    /// A repeating texture of `texels`, `count` of them, which must be
    /// `width` × `height`.
    fn holding(name: &str, (width, height, count): (u32, u32, usize), texels: Texels) -> Texture {
        assert_eq!(count, width as usize * height as usize, "texture '{name}': texel count");
        Texture {
            name: name.to_string(),
            width,
            height,
            texels,
            wrap_s: Wrap::Repeat,
            wrap_t: Wrap::Repeat,
        }
    }

    /// This texture with wrap modes `wrap_s` and `wrap_t`.
    pub fn with_wrap(self, wrap_s: Wrap, wrap_t: Wrap) -> Texture {
        Texture { wrap_s, wrap_t, ..self }
    }

    /// Texel `i` (row-major), linear RGBA.
    #[inline]
    pub fn texel(&self, i: usize) -> Vec4 {
        match &self.texels {
            Texels::Unorm8 { rgba, srgb } => {
                let (c, a) = (if *srgb { &*SRGB8 } else { &*UNORM8 }, &*UNORM8);
                let p = rgba[i];
                Vec4::new(c[p[0] as usize], c[p[1] as usize], c[p[2] as usize], a[p[3] as usize])
            }
            Texels::Float(t) => t[i],
        }
    }

    /// Every texel in order (row-major, top row first), linear RGBA.
    pub fn texels(&self) -> impl ExactSizeIterator<Item = Vec4> + '_ {
        (0..self.width as usize * self.height as usize).map(|i| self.texel(i))
    }

    /// Bytes the texels take.
    pub fn texel_bytes(&self) -> usize {
        match &self.texels {
            Texels::Unorm8 { rgba, .. } => rgba.len() * 4,
            Texels::Float(t) => t.len() * 16,
        }
    }

    /// Bilinear lookup at `uv` (glTF convention, origin top-left).
    pub fn sample_bilinear(&self, uv: Vec2) -> Vec4 {
        let Some(([a, b, c, d], fx, fy)) = taps(self.width, self.height, self.wrap_s, self.wrap_t, uv) else {
            return self.texel(0);
        };
        let t = |i| self.texel(i);
        t(a).lerp(t(b), fx).lerp(t(c).lerp(t(d), fx), fy)
    }

    /// The alpha channel alone, for lookups that read nothing else (a ray's
    /// alpha test).
    pub fn alpha_map(&self) -> AlphaMap {
        AlphaMap {
            width: self.width,
            height: self.height,
            alpha: self.texels().map(|t| t.w).collect(),
            wrap_s: self.wrap_s,
            wrap_t: self.wrap_t,
        }
    }

    /// Decode an encoded image (PNG, JPEG, …). `srgb` selects sRGB decoding of the
    /// colour channels (base colour and emissive textures); alpha is always linear.
    pub fn decode(name: &str, bytes: &[u8], srgb: bool) -> Result<Texture, String> {
        let img = decode_image(bytes, None)?;
        if img.color().bytes_per_pixel() == img.color().channel_count() {
            let rgba = img.into_rgba8();
            let (w, h) = rgba.dimensions();
            return Ok(Texture::from_rgba8(
                name,
                w,
                h,
                rgba.pixels().map(|p| p.0).collect(),
                srgb,
            ));
        }
        Texture::from_rgba32f(name, &img.to_rgba32f(), srgb)
    }

    /// A texture of 8-bit RGBA texels (row-major, top row first), kept as
    /// they are: each channel reads v / 255, sRGB-decoded in RGB where `srgb`
    /// (colour), through a table; repeating. What [`Self::decode`] makes of
    /// an 8-bit image (most PNGs, every JPEG).
    ///
    /// # Panics
    /// Where `rgba` does not hold `width` × `height` texels (a caller's
    /// mistake).
    pub fn from_rgba8(name: &str, width: u32, height: u32, rgba: Vec<[u8; 4]>, srgb: bool) -> Texture {
        Texture::holding(name, (width, height, rgba.len()), Texels::Unorm8 { rgba, srgb })
    }

    /// The 8-bit texels as stored (row-major, top row first) and whether
    /// their RGB is sRGB-encoded, where the texture holds 8-bit texels (an
    /// 8-bit image): None for float textures.
    pub fn rgba8(&self) -> Option<(&[[u8; 4]], bool)> {
        match &self.texels {
            Texels::Unorm8 { rgba, srgb } => Some((rgba, *srgb)),
            Texels::Float(_) => None,
        }
    }

    /// Texel `i` as stored, where the texture holds 8-bit sRGB colour (an
    /// 8-bit colour image): None for other textures.
    pub fn srgb8(&self, i: usize) -> Option<[u8; 4]> {
        match &self.texels {
            Texels::Unorm8 { rgba, srgb: true } => Some(rgba[i]),
            _ => None,
        }
    }

    /// [`Self::decode`] of any image as 32-bit float RGBA.
    fn from_rgba32f(name: &str, rgba: &image::Rgba32FImage, srgb: bool) -> Result<Texture, String> {
        let (width, height) = rgba.dimensions();
        if width == 0 || height == 0 {
            return Err("image has zero size".into());
        }
        let lut: Vec<f32> = (0..=255u32).map(|v| srgb_to_linear(v as f32 / 255.0)).collect();
        let texels = rgba
            .pixels()
            .map(|p| {
                let c = |v: f32| {
                    let v = if v.is_finite() { v.max(0.0) } else { 0.0 };
                    if srgb {
                        // 8-bit sources go through an exact table; others through the formula.
                        let q = (v * 255.0).round();
                        if (q / 255.0 - v).abs() < 1e-6 {
                            lut[q as usize]
                        } else {
                            srgb_to_linear(v)
                        }
                    } else {
                        v
                    }
                };
                Vec4::new(c(p[0]), c(p[1]), c(p[2]), p[3].clamp(0.0, 1.0))
            })
            .collect();
        Ok(Texture::from_texels(name, width, height, texels))
    }
}

/// [`srgb_to_linear`] of v / 255 (the table every 8-bit colour lookup reads).
pub fn srgb8_to_linear(v: u8) -> f32 {
    SRGB8[v as usize]
}

/// IEC 61966-2-1 sRGB electro-optical transfer function.
pub fn srgb_to_linear(v: f32) -> f32 {
    if v <= 0.04045 {
        v / 12.92
    } else {
        ((v + 0.055) / 1.055).powf(2.4)
    }
}

/// Inverse of [`srgb_to_linear`], for writing previews.
pub fn linear_to_srgb(v: f32) -> f32 {
    let v = v.clamp(0.0, 1.0);
    if v <= 0.003_130_8 {
        v * 12.92
    } else {
        1.055 * v.powf(1.0 / 2.4) - 0.055
    }
}

/// Largest image side Kiln reads (textures, height maps, sky maps, light maps):
/// the largest atlas or map it writes. A larger size in a file's header is an
/// error before any pixel is allocated.
pub const MAX_IMAGE_SIDE: u64 = 16384;

/// An error unless `width`×`height` is a size Kiln reads ([`MAX_IMAGE_SIDE`]).
pub fn check_image_size(width: u64, height: u64) -> Result<(), String> {
    if width > MAX_IMAGE_SIDE || height > MAX_IMAGE_SIDE {
        return Err(format!(
            "image is {width}×{height}; Kiln reads images of at most {MAX_IMAGE_SIDE} texels a side"
        ));
    }
    Ok(())
}

/// Decode a PNG, JPEG or Radiance HDR (`format`, or guessed from the bytes),
/// its size checked from the header first ([`check_image_size`]).
pub fn decode_image(bytes: &[u8], format: Option<image::ImageFormat>) -> Result<image::DynamicImage, String> {
    let reader = || -> Result<image::ImageReader<std::io::Cursor<&[u8]>>, String> {
        let cursor = std::io::Cursor::new(bytes);
        match format {
            Some(f) => Ok(image::ImageReader::with_format(cursor, f)),
            None => image::ImageReader::new(cursor)
                .with_guessed_format()
                .map_err(|e| e.to_string()),
        }
    };
    let r = reader()?;
    let guessed = r.format();
    let (w, h) = r.into_dimensions().map_err(|e| e.to_string())?;
    check_image_size(w as u64, h as u64)?;
    check_image_data(w as u64, h as u64, bytes.len() as u64, guessed)?;
    reader()?.decode().map_err(|e| e.to_string())
}

/// Texels a compressed image can hold per byte of its file, at most: PNG,
/// 1-bit texels under deflate's largest ratio (1032:1: 258-byte matches coded
/// in 2 bits, RFC 1951), 8 × 1032; JPEG, at least one bit per 8×8 block (its
/// DC difference, even in a progressive first scan; ITU T.81 §G.1.2.1), 512;
/// anything else, the PNG figure.
fn texels_per_byte(format: Option<image::ImageFormat>) -> u64 {
    match format {
        Some(image::ImageFormat::Jpeg) => 512,
        _ => 8 * 1032,
    }
}

/// An error unless a `width`×`height` image can be held in `bytes` bytes of its
/// format (at most `texels_per_byte` a byte): a small file that declares a large image (a
/// truncated or corrupt header; a 1 KB JPEG claiming 8269×10408 took 5.5 s and
/// 1.4 GB to decode into noise) is refused before decoding.
pub fn check_image_data(width: u64, height: u64, bytes: u64, format: Option<image::ImageFormat>) -> Result<(), String> {
    let most = bytes.saturating_mul(texels_per_byte(format));
    if width * height > most {
        return Err(format!(
            "image declares {width}×{height} texels but its file holds {bytes} bytes, which can encode at most {most}: truncated or corrupt"
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flat_images_decode_and_small_files_claiming_large_ones_do_not() {
        // The most compressible real images: flat 4096² grey PNG and 2048² JPEG
        // (16.7 M and 4.2 M texels in a few KB) are within the bound.
        let mut png = std::io::Cursor::new(Vec::new());
        image::GrayImage::from_pixel(4096, 4096, image::Luma([77]))
            .write_to(&mut png, image::ImageFormat::Png)
            .unwrap();
        let png = png.into_inner();
        assert!(decode_image(&png, None).is_ok(), "{} bytes", png.len());
        let mut jpg = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpg, 90)
            .encode(
                &vec![200u8; 2048 * 2048 * 3],
                2048,
                2048,
                image::ExtendedColorType::Rgb8,
            )
            .unwrap();
        assert!(decode_image(&jpg, None).is_ok(), "{} bytes", jpg.len());
        // The same JPEG's frame header rewritten to 8269×10408 and the file cut to
        // 1 KB: refused before decoding.
        let sof = jpg.windows(2).position(|w| w == [0xFF, 0xC0]).unwrap();
        let mut bad = jpg[..1024].to_vec();
        bad[sof + 5..sof + 9].copy_from_slice(&[0x28, 0xA8, 0x20, 0x4D]);
        let e = decode_image(&bad, None).unwrap_err();
        assert!(e.contains("8269×10408") && e.contains("truncated or corrupt"), "{e}");
    }

    fn tex(w: u32, h: u32, f: impl Fn(u32, u32) -> f32, wrap: Wrap) -> Texture {
        let texels = (0..h)
            .flat_map(|y| (0..w).map(move |x| (x, y)))
            .map(|(x, y)| Vec4::splat(f(x, y)))
            .collect();
        Texture::from_texels("t", w, h, texels).with_wrap(wrap, wrap)
    }

    #[test]
    fn eight_bit_images_decode_to_each_value_over_255_exactly() {
        // Every 8-bit value in every channel layout, sRGB and linear: channel
        // value v reads v / 255 (the f32 quotient), through the sRGB curve for
        // colour; alpha v / 255, 1 where the image has none; grey fills R, G, B.
        fn v(i: u32, k: u32) -> u8 {
            ((i * 37 + k * 101) % 256) as u8
        }
        fn grey(i: u32) -> [u8; 3] {
            [v(i, 0); 3]
        }
        type Expected = Box<dyn Fn(u32) -> [u8; 4]>;
        let cases: Vec<(image::DynamicImage, Expected)> = vec![
            (
                image::DynamicImage::ImageLuma8(image::GrayImage::from_fn(16, 16, |x, y| {
                    image::Luma([v(y * 16 + x, 0)])
                })),
                Box::new(move |i| [grey(i)[0], grey(i)[1], grey(i)[2], 255]),
            ),
            (
                image::DynamicImage::ImageLumaA8(image::GrayAlphaImage::from_fn(16, 16, |x, y| {
                    image::LumaA([v(y * 16 + x, 0), v(y * 16 + x, 1)])
                })),
                Box::new(move |i| [grey(i)[0], grey(i)[1], grey(i)[2], v(i, 1)]),
            ),
            (
                image::DynamicImage::ImageRgb8(image::RgbImage::from_fn(16, 16, |x, y| {
                    let i = y * 16 + x;
                    image::Rgb([v(i, 0), v(i, 1), v(i, 2)])
                })),
                Box::new(move |i| [v(i, 0), v(i, 1), v(i, 2), 255]),
            ),
            (
                image::DynamicImage::ImageRgba8(image::RgbaImage::from_fn(16, 16, |x, y| {
                    let i = y * 16 + x;
                    image::Rgba([v(i, 0), v(i, 1), v(i, 2), v(i, 3)])
                })),
                Box::new(move |i| [v(i, 0), v(i, 1), v(i, 2), v(i, 3)]),
            ),
        ];
        for (img, want) in cases {
            let mut png = std::io::Cursor::new(Vec::new());
            img.write_to(&mut png, image::ImageFormat::Png).unwrap();
            for srgb in [true, false] {
                let t = Texture::decode("t", png.get_ref(), srgb).unwrap();
                assert_eq!(t.texels().len(), 256);
                // Kept as 8-bit texels: 4 bytes each.
                assert_eq!(t.texel_bytes(), 256 * 4);
                for (i, got) in t.texels().enumerate() {
                    let w = want(i as u32).map(|c| c as f32 / 255.0);
                    let c = |x: f32| if srgb { srgb_to_linear(x) } else { x };
                    let w = Vec4::new(c(w[0]), c(w[1]), c(w[2]), w[3]);
                    assert_eq!(
                        got.to_array().map(f32::to_bits),
                        w.to_array().map(f32::to_bits),
                        "{:?} srgb {srgb} texel {i}",
                        img.color()
                    );
                }
            }
        }
    }

    #[test]
    fn bilinear_hits_texel_centres_and_interpolates_linearly() {
        let t = tex(4, 2, |x, y| (x + 10 * y) as f32, Wrap::ClampToEdge);
        // Centre of texel (1, 0) is uv (1.5/4, 0.5/2).
        assert_eq!(t.sample_bilinear(Vec2::new(1.5 / 4.0, 0.25)).x, 1.0);
        // Halfway between texel (1,0) and (2,1) centres: mean of 1, 2, 11, 12.
        assert!((t.sample_bilinear(Vec2::new(0.5, 0.5)).x - 6.5).abs() < 1e-5);
        // Clamp: far outside the top-left gives texel (0, 0).
        assert_eq!(t.sample_bilinear(Vec2::new(-3.0, -3.0)).x, 0.0);
    }

    #[test]
    fn wrap_modes_fold_as_the_gltf_spec_says() {
        assert_eq!(Wrap::Repeat.fold(-1, 4), 3);
        assert_eq!(Wrap::Repeat.fold(5, 4), 1);
        assert_eq!(Wrap::ClampToEdge.fold(7, 4), 3);
        assert_eq!(Wrap::MirroredRepeat.fold(4, 4), 3);
        assert_eq!(Wrap::MirroredRepeat.fold(-1, 4), 0);
    }

    #[test]
    fn srgb_round_trip_and_known_values() {
        assert!((srgb_to_linear(0.5) - 0.214_041).abs() < 1e-5);
        for i in 0..=100 {
            let v = i as f32 / 100.0;
            assert!((linear_to_srgb(srgb_to_linear(v)) - v).abs() < 1e-5);
        }
    }
}
