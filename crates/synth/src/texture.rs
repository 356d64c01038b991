//! Procedural textures: integer hashing and value noise. Everything is a pure
//! function of its coordinates and seeds, so rendering order (threads) does
//! not matter and the output is deterministic.

/// A 32-bit integer hash of three coordinates and a seed.
#[inline]
pub fn hash3(x: i32, y: i32, z: i32, seed: u32) -> u32 {
    let mut h = seed
        ^ (x as u32).wrapping_mul(0x8da6_b343)
        ^ (y as u32).wrapping_mul(0xd816_3841)
        ^ (z as u32).wrapping_mul(0xcb1a_b31f);
    h ^= h >> 16;
    h = h.wrapping_mul(0x7feb_352d);
    h ^= h >> 15;
    h = h.wrapping_mul(0x846c_a68b);
    h ^= h >> 16;
    h
}

/// A hash as a float in [0, 1).
#[inline]
pub fn unit(h: u32) -> f32 {
    (h >> 8) as f32 * (1.0 / 16_777_216.0)
}

/// `floor` without a libm call (the default x86-64 target has no SSE4.1
/// `roundss`); exact for |x| < 2^31.
#[inline]
pub fn floorf(x: f32) -> f32 {
    let i = x as i32 as f32;
    if i > x {
        i - 1.0
    } else {
        i
    }
}

#[inline]
fn smooth(t: f32) -> f32 {
    t * t * (3.0 - 2.0 * t)
}

#[inline]
fn lerp(a: f32, b: f32, t: f32) -> f32 {
    a + (b - a) * t
}

/// Size of the permutation table of the value noise (its period, in cells).
const PERIOD: usize = 1024;

/// A fixed pseudo-random permutation of 0..PERIOD (Fisher-Yates with xorshift).
const fn permutation() -> [u16; PERIOD] {
    let mut p = [0u16; PERIOD];
    let mut i = 0;
    while i < PERIOD {
        p[i] = i as u16;
        i += 1;
    }
    let mut state: u32 = 0x2545_f491;
    let mut i = PERIOD - 1;
    while i > 0 {
        state ^= state << 13;
        state ^= state >> 17;
        state ^= state << 5;
        let j = (state as usize) % (i + 1);
        let t = p[i];
        p[i] = p[j];
        p[j] = t;
        i -= 1;
    }
    p
}

static PERM: [u16; PERIOD] = permutation();

/// The noise value at a lattice point, in [0, 1): table lookups, far
/// cheaper than [`hash3`] in the pixel loop.
#[inline]
fn lattice(ix: i32, iy: i32, iz: i32, seed: u32) -> f32 {
    const M: usize = PERIOD - 1;
    let a = PERM[(ix as u32).wrapping_add(seed) as usize & M] as usize;
    let b = PERM[(a + (iy as u32 as usize & M)) & M] as usize;
    let c = PERM[(b + (iz as u32).wrapping_add(seed >> 10) as usize) & M] as usize;
    c as f32 * (1.0 / PERIOD as f32)
}

/// 2-D value noise in [0, 1), one lattice cell per unit (period 1024 cells).
#[inline]
pub fn noise2(x: f32, y: f32, seed: u32) -> f32 {
    let seed = seed.wrapping_mul(0x9e37_79b9);
    let (fx, fy) = (floorf(x), floorf(y));
    let (ix, iy) = (fx as i32, fy as i32);
    let (tx, ty) = (smooth(x - fx), smooth(y - fy));
    let a = lattice(ix, iy, 0, seed);
    let b = lattice(ix + 1, iy, 0, seed);
    let c = lattice(ix, iy + 1, 0, seed);
    let d = lattice(ix + 1, iy + 1, 0, seed);
    lerp(lerp(a, b, tx), lerp(c, d, tx), ty)
}

/// 3-D value noise in [0, 1), one lattice cell per unit.
#[inline]
pub fn noise3(x: f32, y: f32, z: f32, seed: u32) -> f32 {
    let seed = seed.wrapping_mul(0x9e37_79b9);
    let (fx, fy, fz) = (floorf(x), floorf(y), floorf(z));
    let (ix, iy, iz) = (fx as i32, fy as i32, fz as i32);
    let (tx, ty, tz) = (smooth(x - fx), smooth(y - fy), smooth(z - fz));
    let v = |dx: i32, dy: i32, dz: i32| lattice(ix + dx, iy + dy, iz + dz, seed);
    let x00 = lerp(v(0, 0, 0), v(1, 0, 0), tx);
    let x10 = lerp(v(0, 1, 0), v(1, 1, 0), tx);
    let x01 = lerp(v(0, 0, 1), v(1, 0, 1), tx);
    let x11 = lerp(v(0, 1, 1), v(1, 1, 1), tx);
    lerp(lerp(x00, x10, ty), lerp(x01, x11, ty), tz)
}

/// Mixes two colours.
#[inline]
pub fn mix(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [lerp(a[0], b[0], t), lerp(a[1], b[1], t), lerp(a[2], b[2], t)]
}

/// Scales a colour.
#[inline]
pub fn scale(a: [f32; 3], k: f32) -> [f32; 3] {
    [a[0] * k, a[1] * k, a[2] * k]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_bounded_continuous_and_seeded() {
        let mut prev = noise2(0.0, 0.3, 7);
        for k in 1..1000 {
            let x = k as f32 * 0.01;
            let v = noise2(x, 0.3, 7);
            assert!((0.0..1.0).contains(&v));
            assert!((v - prev).abs() < 0.05, "continuous");
            prev = v;
            let w = noise3(x, 1.7, -2.2, 9);
            assert!((0.0..1.0).contains(&w));
        }
        assert_ne!(noise2(0.5, 0.5, 1), noise2(0.5, 0.5, 2));
        let mut p = PERM.to_vec();
        p.sort_unstable();
        assert!(p.iter().enumerate().all(|(i, &v)| v as usize == i), "a permutation");
        assert_eq!(hash3(1, 2, 3, 4), hash3(1, 2, 3, 4));
        for x in [-2.5f32, -2.0, -0.1, 0.0, 0.3, 1.0, 7.9, -1e6, 1e6] {
            assert_eq!(floorf(x), x.floor());
        }
    }
}
