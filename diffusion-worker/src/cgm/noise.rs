//! The diffusion noise, drawn on the CPU from seeds: each request's noise comes from its own
//! seed, so a reconstruction does not depend on which worker serves it or what it is batched
//! with, and an evaluation reruns to the same searches. Training draws from the same normal.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A standard normal draw (Box–Muller).
pub fn gaussian(rng: &mut impl Rng) -> f32 {
    let u1: f32 = rng.random_range(f32::EPSILON..1.0);
    let u2: f32 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f32::consts::PI * u2).cos()
}

/// `per_seed` standard normal values for each of `seeds`, concatenated; `stream` separates
/// the independent draws one request needs (the chain's start, the noise of held cells).
pub fn seeded(seeds: &[u64], per_seed: usize, stream: u64) -> Vec<f32> {
    seeds
        .iter()
        .flat_map(|&seed| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            rng.set_stream(stream);
            (0..per_seed).map(move |_| gaussian(&mut rng))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_seed_and_stream_give_the_same_standard_normal_values_every_time() {
        let a = seeded(&[3, 4], 5000, 0);
        assert_eq!(a, seeded(&[3, 4], 5000, 0));
        assert_eq!(a[5000..], seeded(&[4], 5000, 0)[..], "a seed's values do not depend on its neighbours");
        assert_ne!(a[..5000], seeded(&[3], 5000, 1)[..], "streams differ");
        let mean = a.iter().sum::<f32>() / a.len() as f32;
        let var = a.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / a.len() as f32;
        assert!(mean.abs() < 0.03 && (var - 1.0).abs() < 0.05, "mean {mean}, variance {var}");
    }
}
