//! Per-cell policy inputs. For cell c and target category k the row is
//!
//! | width | feature |
//! |---|---|
//! | D | reconstructed latent of c (0 when c is revealed, or without the CGM) |
//! | D | observed latent of c (0 while unrevealed) |
//! | 1 | CGM uncertainty of c (0 without the CGM) |
//! | 1 | outcome of category k at c: +1 hit, −1 miss, 0 not queried |
//! | 1 | queried |
//! | 1 | revealed |
//! | 1 | legal now |
//! | 1 | remaining budget / initial budget |
//!
//! The worker's reconstruction holds observed cells at their true latent, so the observed
//! latents come from the same reply: actors need no model of their own.

use diffvas_common::{env::Observation, msg::Reconstruction, nn::tcpm::feature_width};

/// The `[cell][feature]` rows (flattened) for target category `k` of `obs`.
///
/// `use_cgm = false` zeroes the reconstruction of unrevealed cells and the uncertainty: the
/// no-CGM baseline sees only what was revealed.
pub fn cell_features(
    obs: &Observation<'_>,
    k: usize,
    legal: &[bool],
    recon: &Reconstruction,
    use_cgm: bool,
) -> Vec<f32> {
    let n = obs.grid.cells();
    let d = recon.latent_dim as usize;
    let budget = obs.budget.max(1) as f32;
    let mut out = Vec::with_capacity(n * feature_width(d));
    for (c, &is_legal) in legal.iter().enumerate().take(n) {
        let latent = &recon.latents[c * d..(c + 1) * d];
        let revealed = obs.revealed[c];
        match (revealed, use_cgm) {
            (false, true) => out.extend_from_slice(latent),
            _ => out.extend(std::iter::repeat_n(0.0, d)),
        }
        if revealed {
            out.extend_from_slice(latent);
        } else {
            out.extend(std::iter::repeat_n(0.0, d));
        }
        out.push(if use_cgm { recon.uncertainty[c] } else { 0.0 });
        out.push(f32::from(obs.outcomes[k * n + c]));
        out.push(f32::from(u8::from(obs.queried[c])));
        out.push(f32::from(u8::from(revealed)));
        out.push(f32::from(u8::from(is_legal)));
        out.push(obs.remaining as f32 / budget);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use diffvas_common::GridSpec;

    #[test]
    fn rows_hold_what_the_table_says() {
        let grid = GridSpec::new(1, 2);
        let recon =
            Reconstruction { latent_dim: 2, latents: vec![1.0, 2.0, 3.0, 4.0], uncertainty: vec![0.0, 0.7], rgb: None };
        let obs = Observation {
            grid,
            revealed: &[true, false],
            queried: &[true, false],
            outcomes: &[1, 0],
            remaining: 1,
            budget: 4,
            last: Some(0),
        };
        let f = cell_features(&obs, 0, &[false, true], &recon, true);
        assert_eq!(f.len(), 2 * feature_width(2));
        assert_eq!(&f[..10], &[0.0, 0.0, 1.0, 2.0, 0.0, 1.0, 1.0, 1.0, 0.0, 0.25]);
        assert_eq!(&f[10..], &[3.0, 4.0, 0.0, 0.0, 0.7, 0.0, 0.0, 0.0, 1.0, 0.25]);
        let blind = cell_features(&obs, 0, &[false, true], &recon, false);
        assert_eq!(&blind[..10], &f[..10], "what was revealed stays");
        assert_eq!(&blind[10..15], &[0.0; 5], "no reconstruction, no uncertainty");
    }
}
