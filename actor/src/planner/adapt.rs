//! Test-time adaptation, as MPS-VAS does it: a target-presence module updated online from the
//! outcomes seen during the episode.
//!
//! The network's presence head is a logistic regression over each cell's trunk embedding.
//! An episode starts from the trained head (w₀, b₀). Every query adds an example — the
//! embedding the queried cell had when it was chosen, and the reported outcome — and the head
//! is refitted to the episode's examples with the trained head as its prior:
//! minimise Σ BCE(σ(w·h + b), y) + λ/2 ‖(w, b) − (w₀, b₀)‖². A miss on a cell that looked
//! like a target lowers every look-alike; a hit raises them. With the CGM the embeddings of
//! unrevealed cells carry their reconstruction, so what is learned spreads to them; without
//! it they differ only by position and what the revealed cells around them say.

/// Strength λ of the pull towards the trained head (in units of one example's loss).
pub const PRIOR_STRENGTH: f32 = 4.0;
/// Gradient steps per refit: the problem is small (≤ budget × categories examples) and convex.
const STEPS: usize = 40;

/// One episode's presence head.
#[derive(Clone, Debug)]
pub struct AdaptiveHead {
    /// Trained weights then bias.
    prior: Vec<f32>,
    /// Current weights then bias.
    fitted: Vec<f32>,
    /// (embedding, label) of every outcome seen.
    examples: Vec<(Vec<f32>, f32)>,
    /// Per category, the chosen cell's embedding, waiting for its outcome.
    pending: Vec<Vec<f32>>,
}

impl AdaptiveHead {
    /// Starts from the trained head `(weights, bias)`.
    pub fn new((weights, bias): (Vec<f32>, f32)) -> Self {
        let mut prior = weights;
        prior.push(bias);
        AdaptiveHead { fitted: prior.clone(), prior, examples: Vec::new(), pending: Vec::new() }
    }

    /// The probability that a cell with embedding `h` holds the target.
    pub fn probability(&self, h: &[f32]) -> f32 {
        sigmoid(self.logit(h))
    }

    fn logit(&self, h: &[f32]) -> f32 {
        let d = h.len();
        h.iter().zip(&self.fitted[..d]).map(|(x, w)| x * w).sum::<f32>() + self.fitted[d]
    }

    /// Remembers the embeddings (one per category) of the cell just chosen.
    pub fn chose(&mut self, embeddings: Vec<Vec<f32>>) {
        self.pending = embeddings;
    }

    /// The chosen cell's reported outcomes (one per category: +1 hit, −1 miss) arrive: they join
    /// the examples and the head is refitted.
    pub fn observe(&mut self, outcomes: &[i8]) {
        for (h, &o) in std::mem::take(&mut self.pending).into_iter().zip(outcomes) {
            self.examples.push((h, if o > 0 { 1.0 } else { 0.0 }));
        }
        self.refit();
    }

    /// Gradient descent with a step below 1/L (L bounds the loss's curvature: λ plus a quarter
    /// of the examples' squared norms), so every step decreases the objective.
    fn refit(&mut self) {
        let curvature = PRIOR_STRENGTH
            + 0.25 * self.examples.iter().map(|(h, _)| h.iter().map(|x| x * x).sum::<f32>() + 1.0).sum::<f32>();
        let lr = 1.0 / curvature;
        let d = self.prior.len() - 1;
        for _ in 0..STEPS {
            let mut grad: Vec<f32> =
                self.fitted.iter().zip(&self.prior).map(|(w, w0)| PRIOR_STRENGTH * (w - w0)).collect();
            for (h, y) in &self.examples {
                let err = self.probability(h) - y;
                grad[..d].iter_mut().zip(h).for_each(|(g, x)| *g += err * x);
                grad[d] += err;
            }
            self.fitted.iter_mut().zip(&grad).for_each(|(w, g)| *w -= lr * g);
        }
    }
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_miss_lowers_look_alike_cells_and_leaves_different_ones() {
        // Two directions: the trained head likes both equally.
        let mut head = AdaptiveHead::new((vec![1.0, 1.0], 0.0));
        let (like_miss, other) = ([2.0, 0.0], [0.0, 2.0]);
        let before = (head.probability(&like_miss), head.probability(&other));
        assert!((before.0 - before.1).abs() < 1e-6);
        head.chose(vec![like_miss.to_vec()]);
        head.observe(&[-1]);
        let after = (head.probability(&like_miss), head.probability(&other));
        assert!(after.0 < before.0 - 0.1, "the missed look-alike fell: {before:?} → {after:?}");
        assert!(after.0 < after.1, "it now ranks below the different cell: {after:?}");
    }

    #[test]
    fn the_fit_stays_near_the_trained_head_and_follows_the_evidence() {
        let mut head = AdaptiveHead::new((vec![0.0], 0.0));
        for _ in 0..6 {
            head.chose(vec![vec![1.0]]);
            head.observe(&[1]);
        }
        let p = head.probability(&[1.0]);
        // Six hits pull the logit up, the prior keeps it finite: the MAP fit, not the MLE (∞).
        assert!(p > 0.6 && p < 0.99, "{p}");
        assert_eq!(head.examples.len(), 6);
        assert!(head.pending.is_empty());
    }
}
