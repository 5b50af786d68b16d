//! The diffusion noise schedule and the DDIM sampler's time steps (plain numbers, no tensors).

/// Training time steps of the forward process.
pub const TRAIN_STEPS: usize = 1000;

/// Cosine schedule (Nichol & Dhariwal 2021): ᾱ(t) = cos²((t/T + s)/(1 + s) · π/2), normalised
/// to ᾱ(0) = 1 and clipped so the last step keeps a trace of signal.
pub fn alpha_bar(t: usize) -> f32 {
    let s = 0.008f64;
    let f = |t: f64| (((t / TRAIN_STEPS as f64 + s) / (1.0 + s)) * std::f64::consts::FRAC_PI_2).cos().powi(2);
    ((f(t as f64) / f(0.0)) as f32).clamp(1e-4, 1.0)
}

/// The `steps` DDIM time steps, from most to least noisy: evenly spaced over `0..TRAIN_STEPS`.
pub fn ddim_timesteps(steps: usize) -> Vec<usize> {
    let steps = steps.clamp(1, TRAIN_STEPS);
    (0..steps).rev().map(|i| (i * TRAIN_STEPS) / steps + TRAIN_STEPS / steps - 1).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn alpha_bar_falls_from_one_to_almost_zero() {
        assert!((alpha_bar(0) - 1.0).abs() < 1e-6);
        assert!(alpha_bar(TRAIN_STEPS - 1) < 0.01);
        assert!((1..TRAIN_STEPS).all(|t| alpha_bar(t) <= alpha_bar(t - 1)));
    }

    #[test]
    fn ddim_steps_descend_and_end_near_zero() {
        let ts = ddim_timesteps(10);
        assert_eq!(ts.len(), 10);
        assert_eq!(ts[0], 999);
        assert_eq!(*ts.last().unwrap(), 99);
        assert!(ts.windows(2).all(|w| w[0] > w[1]));
        assert_eq!(ddim_timesteps(1), vec![999]);
    }
}
