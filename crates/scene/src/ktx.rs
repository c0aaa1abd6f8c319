//! KTX 2.0 files of linear RGBA16F texels (Khronos KTX 2.0 specification, §3):
//! one writer and one reader for the light-map copies (one face, one level) and
//! the reflection probes' cube maps (six faces, a MIP chain). No well-kept Rust
//! crate writes KTX2; the `ktx2` crate reads it, and both the reader here and
//! the tests parse through it.
//!
//! Layout written: VK_FORMAT_R16G16B16A16_SFLOAT, no supercompression, the basic
//! data format descriptor the `ktx2` crate derives for the format (linear,
//! BT.709, four float samples), key/value data `KTXorientation` = "rd" (2D
//! only: rows top first) and `KTXwriter`; the level index from level 0 (the
//! largest) on, the level images in the file from the smallest to the largest
//! as the specification orders them (§3.9), each 8-byte aligned. Within a
//! level: faces in the order +X, −X, +Y, −Y, +Z, −Z ([`crate::cube`]), each
//! row-major, top row first.

/// VK_FORMAT_R16G16B16A16_SFLOAT (Vulkan 1.0 §"Formats").
const VK_FORMAT_R16G16B16A16_SFLOAT: u32 = 97;
const IDENTIFIER: [u8; 12] = [0xAB, 0x4B, 0x54, 0x58, 0x20, 0x32, 0x30, 0xBB, 0x0D, 0x0A, 0x1A, 0x0A];
/// Most MIP levels a file may hold (a 2¹⁵-texel side has 16).
pub const MAX_LEVELS: usize = 16;

/// An RGBA float image: 2D (`depth` 1) or 3D, with `faces` faces (1, or 6 for
/// a cube map) and a MIP chain: `levels[l]` holds faces × (width >> l) ×
/// (height >> l) × (depth >> l) texels (each side at least 1), face by face,
/// each slice by slice (z), row by row.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub depth: u32,
    pub faces: u32,
    pub levels: Vec<Vec<[f32; 4]>>,
}

impl Image {
    /// Texels of one face at level `l`.
    pub fn face_len(&self, l: usize) -> usize {
        (self.width >> l).max(1) as usize
            * (self.height >> l).max(1) as usize
            * (self.depth.max(1) >> l).max(1) as usize
    }

    /// What the writer and the reader require: 1 or 6 faces (square for 6),
    /// 1..=[`MAX_LEVELS`] levels no smaller than 1×1, each of the right size.
    pub fn check(&self) -> Result<(), String> {
        if !(self.faces == 1 || (self.faces == 6 && self.width == self.height && self.depth == 1)) || self.depth == 0 {
            return Err(format!(
                "{} faces of {}×{}×{}: 1, or 6 square 2D ones",
                self.faces, self.width, self.height, self.depth
            ));
        }
        let most = 32 - self.width.max(self.height).max(self.depth).max(1).leading_zeros() as usize;
        if self.levels.is_empty() || self.levels.len() > most.min(MAX_LEVELS) {
            return Err(format!(
                "{} levels for {}×{}: 1..={}",
                self.levels.len(),
                self.width,
                self.height,
                most.min(MAX_LEVELS)
            ));
        }
        for (l, level) in self.levels.iter().enumerate() {
            let want = self.face_len(l) * self.faces as usize;
            if level.len() != want {
                return Err(format!("level {l} holds {} texels, {want} expected", level.len()));
            }
        }
        Ok(())
    }
}

fn u32s(out: &mut Vec<u8>, v: &[u32]) {
    v.iter().for_each(|x| out.extend(x.to_le_bytes()));
}

/// The KTX 2.0 file of `image` (see the module docs), which must pass
/// [`Image::check`]. Values beyond ±65504 (half's largest) are clamped to it.
pub fn write_rgba16f(image: &Image) -> Result<Vec<u8>, String> {
    image.check()?;
    // Data format descriptor: its total size, then the basic block.
    let (basic, type_size) = ktx2::dfd::Basic::from_format(ktx2::Format::R16G16B16A16_SFLOAT)
        .map_err(|e| format!("the ktx2 crate has no descriptor for RGBA16F: {e:?}"))?;
    let block = ktx2::dfd::Block::Basic(basic).to_vec();
    let mut dfd = (4 + block.len() as u32).to_le_bytes().to_vec();
    dfd.extend(block);
    // Key/value data, keys in byte order, each entry padded to 4 bytes.
    let mut kvd = Vec::new();
    let writer = concat!("Kiln ", env!("CARGO_PKG_VERSION"));
    let orientation = [("KTXorientation", "rd")];
    let keys = if image.faces == 1 && image.depth == 1 {
        &orientation[..]
    } else {
        &[]
    };
    for (k, v) in keys.iter().copied().chain([("KTXwriter", writer)]) {
        let entry = [k.as_bytes(), &[0], v.as_bytes(), &[0]].concat();
        kvd.extend((entry.len() as u32).to_le_bytes());
        kvd.extend(entry);
        while kvd.len() % 4 != 0 {
            kvd.push(0);
        }
    }
    let levels: Vec<Vec<u8>> = image
        .levels
        .iter()
        .map(|level| {
            level
                .iter()
                .flat_map(|t| t.map(|v| half::f16::from_f32(v.clamp(-65504.0, 65504.0)).to_bits()))
                .flat_map(u16::to_le_bytes)
                .collect()
        })
        .collect();
    let index_len = 24 * levels.len();
    let dfd_offset = 12 + 36 + 32 + index_len;
    let kvd_offset = dfd_offset + dfd.len();
    // Level images from the smallest on, each 8-byte aligned.
    let mut offsets = vec![0usize; levels.len()];
    let mut end = kvd_offset + kvd.len();
    for l in (0..levels.len()).rev() {
        offsets[l] = end.div_ceil(8) * 8;
        end = offsets[l] + levels[l].len();
    }
    let mut out = IDENTIFIER.to_vec();
    let depth_layers = [if image.depth > 1 { image.depth } else { 0 }, 0];
    u32s(
        &mut out,
        &[VK_FORMAT_R16G16B16A16_SFLOAT, type_size, image.width, image.height],
    );
    u32s(&mut out, &depth_layers);
    u32s(&mut out, &[image.faces, levels.len() as u32, 0]);
    u32s(
        &mut out,
        &[dfd_offset as u32, dfd.len() as u32, kvd_offset as u32, kvd.len() as u32],
    );
    out.extend(0u64.to_le_bytes()); // no supercompression global data
    out.extend(0u64.to_le_bytes());
    for (o, l) in offsets.iter().zip(&levels) {
        for v in [*o as u64, l.len() as u64, l.len() as u64] {
            out.extend(v.to_le_bytes());
        }
    }
    out.extend(dfd);
    out.extend(kvd);
    for l in (0..levels.len()).rev() {
        out.resize(offsets[l], 0);
        out.extend(&levels[l]);
    }
    Ok(out)
}

/// Read an RGBA16F KTX2 file (through the `ktx2` crate's parser) of at most
/// `max_side` texels a side: its faces and levels as f32. Anything else (another
/// format, supercompression, arrays, sizes that do not match) is an error,
/// found before any texel is converted.
pub fn read_rgba16f(bytes: &[u8], max_side: u32) -> Result<Image, String> {
    let r = ktx2::Reader::new(bytes).map_err(|e| format!("not a KTX2 file: {e:?}"))?;
    let h = r.header();
    if h.format != Some(ktx2::Format::R16G16B16A16_SFLOAT) {
        return Err(format!("format {:?}, expected R16G16B16A16_SFLOAT", h.format));
    }
    if h.supercompression_scheme.is_some() || h.layer_count > 1 {
        return Err("expected an uncompressed texture, not an array".into());
    }
    let (width, height, depth) = (h.pixel_width, h.pixel_height.max(1), h.pixel_depth.max(1));
    if width == 0 || width > max_side || height > max_side || depth > max_side {
        return Err(format!("{width}×{height}×{depth}: 1..={max_side} texels a side"));
    }
    let shape = Image {
        width,
        height,
        depth,
        faces: h.face_count,
        levels: Vec::new(),
    };
    let count = (h.level_count.max(1) as usize).min(MAX_LEVELS + 1);
    let mut levels = Vec::with_capacity(count);
    for (l, level) in r.levels().enumerate().take(count) {
        let n = shape.face_len(l) * shape.faces as usize;
        if level.data.len() != n * 8 {
            return Err(format!(
                "level {l} holds {} bytes, {n} texels need {}",
                level.data.len(),
                n * 8
            ));
        }
        let texels = level
            .data
            .chunks_exact(8)
            .map(|t| std::array::from_fn(|k| half::f16::from_le_bytes([t[2 * k], t[2 * k + 1]]).to_f32()))
            .collect();
        levels.push(texels);
    }
    let image = Image { levels, ..shape };
    image.check()?;
    Ok(image)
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

    fn ramp(n: usize, k: f32) -> Vec<[f32; 4]> {
        (0..n)
            .map(|i| [i as f32 * 0.37 * k, 1e-6 * i as f32, 7e4, (i % 2) as f32])
            .collect()
    }

    #[test]
    fn a_2d_image_round_trips_through_an_independent_parser() {
        let (w, h) = (5u32, 3u32);
        let image = Image {
            width: w,
            height: h,
            depth: 1,
            faces: 1,
            levels: vec![ramp(15, 1.0)],
        };
        let bytes = write_rgba16f(&image).unwrap();
        let r = ktx2::Reader::new(&bytes[..]).expect("ktx2 parses it");
        let dfd = r.basic_dfd().expect("a basic DFD block");
        assert_eq!(dfd.sample_information.len(), 4);
        assert_eq!(r.transfer_function(), Some(ktx2::TransferFunction::Linear));
        assert_eq!(r.header().type_size, 2);
        let kv: Vec<(&str, &[u8])> = r.key_value_data().collect();
        assert_eq!(kv[0], ("KTXorientation", &b"rd\0"[..]));
        let back = read_rgba16f(&bytes, 64).unwrap();
        assert_eq!((back.width, back.height, back.faces), (w, h, 1));
        for (a, b) in image.levels[0].iter().zip(&back.levels[0]) {
            for k in 0..4 {
                assert!((a[k] - b[k]).abs() <= half_bound(a[k]), "{a:?} vs {b:?}");
            }
        }
        assert_eq!(back.levels[0][1][2], 65504.0, "clamped to half's largest");
    }

    #[test]
    fn a_cube_map_with_its_mip_chain_round_trips_in_face_order() {
        // 8² faces, levels 8, 4, 2, 1; each texel holds its level, face and index.
        let levels: Vec<Vec<[f32; 4]>> = (0..4)
            .map(|l| {
                let side = 8usize >> l;
                (0..6 * side * side)
                    .map(|i| [l as f32, (i / (side * side)) as f32, (i % (side * side)) as f32, 1.0])
                    .collect()
            })
            .collect();
        let image = Image {
            width: 8,
            height: 8,
            depth: 1,
            faces: 6,
            levels,
        };
        let bytes = write_rgba16f(&image).unwrap();
        let r = ktx2::Reader::new(&bytes[..]).expect("ktx2 parses it");
        let h = r.header();
        assert_eq!(
            (h.face_count, h.level_count, h.layer_count, h.pixel_depth),
            (6, 4, 0, 0)
        );
        // The level index from level 0; the images in the file smallest first.
        let offsets: Vec<usize> = r
            .levels()
            .map(|l| l.data.as_ptr() as usize - bytes.as_ptr() as usize)
            .collect();
        assert!(offsets.windows(2).all(|w| w[0] > w[1]), "{offsets:?}");
        assert!(offsets.iter().all(|o| o % 8 == 0));
        assert!(r.key_value_data().all(|(k, _)| k != "KTXorientation"));
        assert_eq!(
            read_rgba16f(&bytes, 8).unwrap(),
            image,
            "small integers are exact in half"
        );
        assert!(read_rgba16f(&bytes, 4).is_err(), "larger than the reader allows");
    }

    #[test]
    fn malformed_images_are_refused_before_writing_and_truncated_files_when_reading() {
        let cube = |levels: usize, w: u32, h: u32| Image {
            width: w,
            height: h,
            depth: 1,
            faces: 6,
            levels: (0..levels)
                .map(|l| vec![[0.0; 4]; 6 * ((w >> l).max(1) * (h >> l).max(1)) as usize])
                .collect(),
        };
        assert!(write_rgba16f(&cube(3, 4, 4)).is_ok());
        assert!(write_rgba16f(&cube(4, 4, 4)).is_err(), "more levels than 4² has");
        assert!(write_rgba16f(&cube(1, 4, 2)).is_err(), "non-square faces");
        assert!(write_rgba16f(&cube(0, 4, 4)).is_err());
        let bytes = write_rgba16f(&cube(3, 4, 4)).unwrap();
        for cut in [10, 80, bytes.len() - 1] {
            assert!(read_rgba16f(&bytes[..cut], 64).is_err(), "cut at {cut}");
        }
    }
}
