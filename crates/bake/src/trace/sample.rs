//! Low-discrepancy samples that are reproducible per texel and per sample.
//!
//! Owen-scrambled Sobol (0,2)-sequence points, one independent shuffled and
//! scrambled 2D sequence per dimension pair: Burley, "Practical Hash-based Owen
//! Scrambling", JCGT 9(4), 2020. Each texel seeds its own scramble from
//! (seed, atlas, x, y), so a texel's samples do not depend on which thread runs it
//! or in which order: bakes are bit-identical on any thread count.

use glam::Vec3;
use std::f32::consts::PI;

/// 64-bit finaliser (splitmix64 / Stafford variant 13): a fast, well-mixed hash.
#[inline]
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

#[inline]
fn hash_combine(seed: u32, v: u32) -> u32 {
    (mix64(((seed as u64) << 32) | v as u64) >> 32) as u32
}

/// Laine–Karras style permutation (Burley 2020, listing 2: the improved constants).
#[inline]
fn laine_karras_permutation(mut x: u32, seed: u32) -> u32 {
    x ^= x.wrapping_mul(0x3d20_adea);
    x = x.wrapping_add(seed);
    x = x.wrapping_mul((seed >> 16) | 1);
    x ^= x.wrapping_mul(0x0552_6c56);
    x ^= x.wrapping_mul(0x53a2_2864);
    x
}

/// Nested uniform (Owen) scramble of the bits of `x`.
#[inline]
fn nested_uniform_scramble(x: u32, seed: u32) -> u32 {
    laine_karras_permutation(x.reverse_bits(), seed).reverse_bits()
}

/// Direction numbers of Sobol dimension 1 (primitive polynomial x + 1):
/// v_0 = 2^31, v_k = v_{k-1} ^ (v_{k-1} >> 1).
const SOBOL_DIM1: [u32; 32] = {
    let mut v = [0u32; 32];
    v[0] = 1 << 31;
    let mut k = 1;
    while k < 32 {
        v[k] = v[k - 1] ^ (v[k - 1] >> 1);
        k += 1;
    }
    v
};

/// Dimension 1 by bytes: `SOBOL_DIM1_BYTES[k][b]` is the XOR of the direction
/// numbers of the bits set in byte value `b` at byte position `k`, so a point
/// takes four table reads instead of a loop over its (scrambled, so random)
/// index bits with a branch on each. Bit for bit the same as that loop (XOR is
/// exact; the test below compares them).
const SOBOL_DIM1_BYTES: [[u32; 256]; 4] = {
    let mut t = [[0u32; 256]; 4];
    let mut k = 0;
    while k < 4 {
        let mut b = 0;
        while b < 256 {
            let mut y = 0u32;
            let mut bit = 0;
            while bit < 8 {
                if (b >> bit) & 1 != 0 {
                    y ^= SOBOL_DIM1[k * 8 + bit];
                }
                bit += 1;
            }
            t[k][b] = y;
            b += 1;
        }
        k += 1;
    }
    t
};

/// [`SOBOL_DIM1_BYTES`] bit-reversed (reversal commutes with XOR): dimension 1
/// reversed, as its scramble's first step wants it.
const SOBOL_DIM1_BYTES_REV: [[u32; 256]; 4] = {
    let mut t = SOBOL_DIM1_BYTES;
    let mut k = 0;
    while k < 4 {
        let mut b = 0;
        while b < 256 {
            t[k][b] = t[k][b].reverse_bits();
            b += 1;
        }
        k += 1;
    }
    t
};

/// The unscrambled 2D Sobol point `index` (the definition `get_2d` follows).
#[cfg_attr(not(test), allow(dead_code))]
#[inline]
fn sobol2d(index: u32) -> (u32, u32) {
    // Dimension 0 is the van der Corput sequence: bit reversal.
    (index.reverse_bits(), by_bytes(&SOBOL_DIM1_BYTES, index))
}

/// The XOR of `tables[k]` at each byte k of `index` (dimension 1 from its byte
/// tables).
#[inline]
fn by_bytes(tables: &[[u32; 256]; 4], index: u32) -> u32 {
    let b = index.to_le_bytes();
    tables[0][b[0] as usize] ^ tables[1][b[1] as usize] ^ tables[2][b[2] as usize] ^ tables[3][b[3] as usize]
}

const TO_UNIT: f32 = 1.0 / 4_294_967_296.0;

/// How many dimension pairs, from 0, a [`TexelSampler`] derives its scramble
/// seeds for once, when it is made: the four that a path's first vertex reads
/// (BSDF direction, emitter point, emitter choice, sky), which are most of a
/// light-map bake's draws (its radiance cache ends most paths at their first
/// hit). Other pairs derive theirs at each draw.
const MEMO_PAIRS: usize = 4;

/// The scramble seeds of one dimension pair of one texel: Burley's per-pair
/// index scramble, and the two dimensions' own derived from it by
/// `hash_combine`, which depend on (texel, pair) only and not on the index.
/// Deriving them is three 64-bit hashes, two waiting on the first;
/// [`PairSampler::get`] then reads a point with no hash.
#[derive(Clone, Copy, Debug)]
pub struct PairSampler {
    index: u32,
    x: u32,
    y: u32,
}

impl PairSampler {
    #[inline]
    fn new(texel_seed: u32, pair: u32) -> PairSampler {
        let s = hash_combine(texel_seed, pair);
        PairSampler {
            index: s,
            x: hash_combine(s, 0x9e37_79b9),
            y: hash_combine(s, 0x7f4a_7c15),
        }
    }

    /// 2D point `index` of this pair, in [0, 1)²: [`TexelSampler::get_2d`].
    #[inline]
    pub fn get(&self, index: u32) -> [f32; 2] {
        let i = nested_uniform_scramble(index, self.index);
        // Each dimension is `sobol2d(i)` scrambled by `nested_uniform_scramble`,
        // whose first bit reversal is folded in (bit for bit the same: tested):
        // dimension 0 is reverse(i), so its scramble permutes i itself, and
        // dimension 1 comes reversed from its tables. Four bit reversals instead
        // of seven (no single instruction on x86-64 without target features).
        let y_rev = by_bytes(&SOBOL_DIM1_BYTES_REV, i);
        let x = laine_karras_permutation(i, self.x).reverse_bits();
        let y = laine_karras_permutation(y_rev, self.y).reverse_bits();
        // Keep the top 24 bits so that the result is strictly below 1.0 in f32.
        [
            ((x >> 8) as f32) * (TO_UNIT * 256.0),
            ((y >> 8) as f32) * (TO_UNIT * 256.0),
        ]
    }
}

/// The sample stream of one texel.
#[derive(Clone, Copy, Debug)]
pub struct TexelSampler {
    seed: u32,
    /// Pairs `0..MEMO_PAIRS`, derived once (see [`MEMO_PAIRS`]).
    memo: [PairSampler; MEMO_PAIRS],
}

impl TexelSampler {
    pub fn new(bake_seed: u64, atlas: u32, x: u32, y: u32) -> Self {
        let h = mix64(bake_seed ^ mix64(((atlas as u64) << 48) ^ ((y as u64) << 24) ^ x as u64));
        let seed = (h >> 32) as u32 ^ h as u32;
        TexelSampler {
            seed,
            memo: std::array::from_fn(|p| PairSampler::new(seed, p as u32)),
        }
    }

    /// Dimension pair `pair`'s points, its seeds derived once: for a pair
    /// that a loop draws from many times.
    #[inline]
    pub fn pair(&self, pair: u32) -> PairSampler {
        match self.memo.get(pair as usize) {
            Some(&p) => p,
            None => PairSampler::new(self.seed, pair),
        }
    }

    /// 2D point `index` of dimension pair `pair`, in [0, 1)².
    #[inline]
    pub fn get_2d(&self, index: u32, pair: u32) -> [f32; 2] {
        self.pair(pair).get(index)
    }
}

// Directions from uniform samples, shared by the light-map integrator and the
// normal bake's ambient occlusion.

/// Orthonormal basis around unit `n` (Duff et al., "Building an Orthonormal Basis,
/// Revisited", JCGT 6(1), 2017).
#[inline]
pub fn onb(n: Vec3) -> (Vec3, Vec3) {
    let sign = 1.0f32.copysign(n.z);
    let a = -1.0 / (sign + n.z);
    let b = n.x * n.y * a;
    (
        Vec3::new(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x),
        Vec3::new(b, sign + n.y * n.y * a, -n.y),
    )
}

/// Cosine-weighted hemisphere direction around +Z (Shirley–Chiu concentric mapping).
#[inline]
pub fn cosine_hemisphere(u: [f32; 2]) -> Vec3 {
    let (a, b) = (2.0 * u[0] - 1.0, 2.0 * u[1] - 1.0);
    let (r, phi) = if a == 0.0 && b == 0.0 {
        (0.0, 0.0)
    } else if a * a > b * b {
        (a, (PI / 4.0) * (b / a))
    } else {
        (b, (PI / 2.0) - (PI / 4.0) * (a / b))
    };
    let (s, c) = phi.sin_cos();
    let (x, y) = (r * c, r * s);
    Vec3::new(x, y, (1.0 - x * x - y * y).max(0.0).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_byte_tables_give_the_direction_number_sum() {
        // Dimension 1 as the definition has it: XOR of v_k over the set bits.
        let by_bits = |mut i: u32| {
            let (mut y, mut k) = (0u32, 0);
            while i != 0 {
                if i & 1 != 0 {
                    y ^= SOBOL_DIM1[k];
                }
                i >>= 1;
                k += 1;
            }
            y
        };
        for n in 0..200_000u64 {
            let i = if n < 70_000 { n as u32 } else { (mix64(n) >> 32) as u32 };
            assert_eq!(sobol2d(i).1, by_bits(i), "index {i}");
        }
        assert_eq!(sobol2d(u32::MAX).1, by_bits(u32::MAX));
    }

    #[test]
    fn get_2d_is_the_scrambled_sobol_point_bit_for_bit() {
        // The definition: scramble the index, take the Sobol point, scramble
        // each dimension with its own seed.
        let reference = |sampler: &TexelSampler, index: u32, pair: u32| {
            let s = hash_combine(sampler.seed, pair);
            let (x, y) = sobol2d(nested_uniform_scramble(index, s));
            let x = nested_uniform_scramble(x, hash_combine(s, 0x9e37_79b9));
            let y = nested_uniform_scramble(y, hash_combine(s, 0x7f4a_7c15));
            [x >> 8, y >> 8].map(|v| (v as f32) * (TO_UNIT * 256.0))
        };
        for t in 0..64u32 {
            let sampler = TexelSampler::new(t as u64 * 7919, t % 3, t, t / 2);
            for k in 0..2000u32 {
                let index = if k < 1000 {
                    k
                } else {
                    (mix64((t as u64) << 32 | k as u64) >> 32) as u32
                };
                // Pairs below and above MEMO_PAIRS: derived once and at each draw.
                let pair = k % 17;
                let (a, b) = (sampler.get_2d(index, pair), reference(&sampler, index, pair));
                assert_eq!(a.map(f32::to_bits), b.map(f32::to_bits), "texel {t}, index {index}");
                let c = sampler.pair(pair).get(index);
                assert_eq!(c.map(f32::to_bits), b.map(f32::to_bits), "texel {t}, index {index}");
            }
        }
    }

    #[test]
    fn unscrambled_sobol_matches_the_reference_sequence() {
        // First points of the 2D Sobol sequence in index (not Gray-code) order.
        let f = |i| {
            let (x, y) = sobol2d(i);
            (x as f64 / 4294967296.0, y as f64 / 4294967296.0)
        };
        assert_eq!(f(0), (0.0, 0.0));
        assert_eq!(f(1), (0.5, 0.5));
        assert_eq!(f(2), (0.25, 0.75));
        assert_eq!(f(3), (0.75, 0.25));
        assert_eq!(f(4), (0.125, 0.625));
    }

    #[test]
    fn scrambled_points_stay_stratified() {
        // A (0,2)-sequence keeps every elementary interval of area 1/n filled exactly
        // once by its first n = 2^m points; Owen scrambling preserves that.
        let s = TexelSampler::new(7, 0, 3, 5);
        for m in [2u32, 4, 6] {
            let n = 1u32 << m;
            for kx in 0..=m {
                let (cx, cy) = (1u32 << kx, 1u32 << (m - kx));
                let mut seen = vec![0u32; n as usize];
                for i in 0..n {
                    let [x, y] = s.get_2d(i, 3);
                    assert!((0.0..1.0).contains(&x) && (0.0..1.0).contains(&y));
                    let cell = ((x * cx as f32) as u32) * cy + (y * cy as f32) as u32;
                    seen[cell as usize] += 1;
                }
                assert!(seen.iter().all(|&c| c == 1), "m={m} kx={kx}: {seen:?}");
            }
        }
    }

    #[test]
    fn different_texels_and_pairs_decorrelate() {
        let a = TexelSampler::new(1, 0, 0, 0);
        let b = TexelSampler::new(1, 0, 1, 0);
        assert_ne!(a.get_2d(0, 0), b.get_2d(0, 0));
        assert_ne!(a.get_2d(0, 0), a.get_2d(0, 1));
        // Same inputs, same output.
        assert_eq!(a.get_2d(5, 2), TexelSampler::new(1, 0, 0, 0).get_2d(5, 2));
    }
}
