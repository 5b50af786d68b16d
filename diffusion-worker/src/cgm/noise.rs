//! The diffusion noise, drawn on the CPU from seeds: each request's noise comes from its own
//! seed, so a reconstruction does not depend on which worker serves it or what it is batched
//! with, and an evaluation reruns to the same searches. Training draws from the same normal.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A standard normal draw (Box–Muller's first value).
pub fn gaussian(rng: &mut impl Rng) -> f32 {
    box_muller(rng).0
}

/// Two independent standard normal values from two uniforms.
fn box_muller(rng: &mut impl Rng) -> (f32, f32) {
    let u1: f32 = rng.random_range(f32::EPSILON..1.0);
    let u2: f32 = rng.random();
    let (r, angle) = ((-2.0 * u1.ln()).sqrt(), 2.0 * std::f32::consts::PI * u2);
    (r * angle.cos(), r * angle.sin())
}

/// The independent draws one request needs, each from its own stream of the request's seed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stream {
    /// The chain's starting noise, one row per sample.
    Start,
    /// The noise observed cells are held at between steps.
    Held,
    /// The starting noise of the posterior mean's one row.
    MeanStart,
}

/// `per_seed` standard normal values for each of `seeds`, concatenated.
pub fn seeded(seeds: &[u64], per_seed: usize, stream: Stream) -> Vec<f32> {
    let mut out = Vec::with_capacity(seeds.len() * per_seed);
    for &seed in seeds {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(stream as u64);
        // Both of Box–Muller's values: half the logarithms and square roots.
        let pairs = std::iter::repeat_with(|| box_muller(&mut rng)).flat_map(|(a, b)| [a, b]);
        out.extend(pairs.take(per_seed));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_seed_and_stream_give_the_same_standard_normal_values_every_time() {
        let a = seeded(&[3, 4], 5001, Stream::Start);
        assert_eq!(a.len(), 2 * 5001, "an odd count per seed");
        assert_eq!(a, seeded(&[3, 4], 5001, Stream::Start));
        assert_eq!(a[5001..], seeded(&[4], 5001, Stream::Start)[..], "a seed's values do not depend on its neighbours");
        assert_ne!(a[..5001], seeded(&[3], 5001, Stream::Held)[..], "streams differ");
        let mean = a.iter().sum::<f32>() / a.len() as f32;
        let var = a.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / a.len() as f32;
        assert!(mean.abs() < 0.03 && (var - 1.0).abs() < 0.05, "mean {mean}, variance {var}");
    }
}
