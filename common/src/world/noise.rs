//! Cheap deterministic noise: integer hashing and smooth value noise, for terrain and texture.

/// SplitMix64 finaliser: a well-mixed 64-bit hash of `x`.
pub fn mix64(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

/// Hash of a lattice point and a seed, as a float in `[0, 1)`.
pub fn hash01(seed: u64, x: i64, y: i64) -> f32 {
    let h = mix64(seed ^ mix64((x as u64).wrapping_mul(0x1F1F_1F1F) ^ (y as u64).rotate_left(32)));
    (h >> 40) as f32 / (1u64 << 24) as f32
}

/// Smooth 2-D value noise in `[0, 1)` with lattice spacing `period` (in the caller's units).
/// Bilinear interpolation of lattice hashes with a smoothstep fade: cheap and seamless.
pub fn value_noise(seed: u64, x: f32, y: f32, period: f32) -> f32 {
    let (fx, fy) = (x / period, y / period);
    let (ix, iy) = (fx.floor(), fy.floor());
    let (tx, ty) = (fade(fx - ix), fade(fy - iy));
    let (ix, iy) = (ix as i64, iy as i64);
    let top = lerp(hash01(seed, ix, iy), hash01(seed, ix + 1, iy), tx);
    let bottom = lerp(hash01(seed, ix, iy + 1), hash01(seed, ix + 1, iy + 1), tx);
    lerp(top, bottom, ty)
}

/// Two octaves of [`value_noise`], renormalised to `[0, 1)`.
pub fn fbm(seed: u64, x: f32, y: f32, period: f32) -> f32 {
    (value_noise(seed, x, y, period) * 2.0 + value_noise(seed ^ 0xA5A5, x, y, period * 0.5)) / 3.0
}

fn fade(t: f32) -> f32 {
    t * t * (3.0 - 2.0 * t)
}

fn lerp(a: f32, b: f32, t: f32) -> f32 {
    a + (b - a) * t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_deterministic_bounded_and_smooth() {
        for i in 0..200 {
            let (x, y) = (i as f32 * 0.37, i as f32 * 0.91);
            let v = fbm(7, x, y, 10.0);
            assert!((0.0..1.0).contains(&v));
            assert_eq!(v, fbm(7, x, y, 10.0));
            // A step of 1% of the period moves the value only a little.
            assert!((v - fbm(7, x + 0.1, y, 10.0)).abs() < 0.1);
        }
        assert_ne!(fbm(1, 3.3, 4.4, 10.0), fbm(2, 3.3, 4.4, 10.0));
    }
}
