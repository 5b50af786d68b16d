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
//! | 1 | remaining budget / 10 |
//! | 1 | queries so far / 10 |
//! | 1 | hits of category k so far / 10 |
//! | 1 | with travel: the cost of querying c next / 10 |
//! | 1 | with travel: the budget left after it / initial budget (0 if it is unaffordable) |
//!
//! The last four are equal in every cell: the horizon and the progress, which a value depends
//! on (the fraction alone is 1.0 at the start of a 3-query and of a 10-query episode). The
//! network's critic reads them before AdaIN, which would remove them. The travel columns are
//! for networks trained under Manhattan cost (`TcpmConfig::travel`): where the searcher is
//! and what a flight there leaves decide what a cell is worth, and a route planned on scores
//! that ignore it cannot value what a detour's reply would change.
//!
//! With `full_view` (the ladder's `fullview` rung) the worker was sent every cell's patch, so the
//! "reconstruction" of unrevealed cells is their true latent: what a perfect CGM would give.
//!
//! The worker's reconstruction holds observed cells at their true latent, so the observed
//! latents come from the same reply: actors need no model of their own.

use diffvas_common::{
    env::Observation,
    msg::Reconstruction,
    nn::tcpm::{View, feature_width},
};

/// Budgets, queries and hits are divided by this to keep inputs near 1 (budgets are 3–10 here).
const PROGRESS_SCALE: f32 = 10.0;

/// The `[cell][feature]` rows (flattened) for target category `k` of `obs`.
///
/// [`View::Revealed`] zeroes the reconstruction of unrevealed cells and the uncertainty: the
/// no-CGM baseline sees only what was revealed. `travel` adds the travel columns.
pub fn cell_features(
    obs: &Observation<'_>,
    k: usize,
    legal: &[bool],
    recon: &Reconstruction,
    view: View,
    travel: bool,
) -> Vec<f32> {
    let use_cgm = view != View::Revealed;
    let n = obs.grid.cells();
    let d = recon.latent_dim as usize;
    let budget = obs.budget.max(1) as f32;
    let queries = obs.queried.iter().filter(|&&q| q).count() as f32;
    let hits = obs.outcomes[k * n..(k + 1) * n].iter().filter(|&&o| o > 0).count() as f32;
    let mut out = Vec::with_capacity(n * feature_width(d, travel));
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
        out.push(obs.remaining as f32 / PROGRESS_SCALE);
        out.push(queries / PROGRESS_SCALE);
        out.push(hits / PROGRESS_SCALE);
        if travel {
            let cost = obs.cost.cost(obs.grid, obs.last, c);
            out.push(cost as f32 / PROGRESS_SCALE);
            out.push(obs.remaining.saturating_sub(cost) as f32 / budget);
        }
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
        let recon = Reconstruction {
            latent_dim: 2,
            latents: vec![1.0, 2.0, 3.0, 4.0],
            uncertainty: vec![0.0, 0.7],
            rgb: None,
            samples: Vec::new(),
        };
        let obs = Observation {
            grid,
            revealed: &[true, false],
            queried: &[true, false],
            outcomes: &[1, 0],
            remaining: 1,
            budget: 4,
            last: Some(0),
            cost: diffvas_common::env::CostModel::Uniform,
        };
        let f = cell_features(&obs, 0, &[false, true], &recon, View::Cgm, false);
        assert_eq!(f.len(), 2 * feature_width(2, false));
        assert_eq!(&f[..13], &[0.0, 0.0, 1.0, 2.0, 0.0, 1.0, 1.0, 1.0, 0.0, 0.25, 0.1, 0.1, 0.1]);
        assert_eq!(&f[13..], &[3.0, 4.0, 0.0, 0.0, 0.7, 0.0, 0.0, 0.0, 1.0, 0.25, 0.1, 0.1, 0.1]);
        let blind = cell_features(&obs, 0, &[false, true], &recon, View::Revealed, false);
        assert_eq!(&blind[..13], &f[..13], "what was revealed stays");
        assert_eq!(&blind[13..18], &[0.0; 5], "no reconstruction, no uncertainty");
    }

    #[test]
    fn travel_columns_say_what_each_cell_costs_from_where_the_searcher_is() {
        // A 2 × 3 grid; the searcher queried cell 0 and has 3 of 5 left.
        let grid = GridSpec::new(2, 3);
        let recon = Reconstruction {
            latent_dim: 1,
            latents: vec![0.0; 6],
            uncertainty: vec![0.0; 6],
            rgb: None,
            samples: Vec::new(),
        };
        let obs = Observation {
            grid,
            revealed: &[true, false, false, false, false, false],
            queried: &[true, false, false, false, false, false],
            outcomes: &[0; 6],
            remaining: 3,
            budget: 5,
            last: Some(0),
            cost: diffvas_common::env::CostModel::Manhattan,
        };
        let legal = [false, true, true, true, true, true];
        let f = cell_features(&obs, 0, &legal, &recon, View::Cgm, true);
        let w = feature_width(1, true);
        assert_eq!(f.len(), 6 * w);
        assert_eq!(w, feature_width(1, false) + 2);
        let travel: Vec<(f32, f32)> = f.chunks(w).map(|row| (row[w - 2], row[w - 1])).collect();
        // Cell 5 (row 1, column 2) is 3 away: it takes all that is left.
        assert_eq!(travel[1], (0.1, 0.4));
        assert_eq!(travel[2], (0.2, 0.2));
        assert_eq!(travel[5], (0.3, 0.0));
        let plain = cell_features(&obs, 0, &legal, &recon, View::Cgm, false);
        let widths = f.chunks(w).zip(plain.chunks(w - 2));
        assert!(widths.into_iter().all(|(t, p)| &t[..w - 2] == p), "the other columns are unchanged");
    }
}
