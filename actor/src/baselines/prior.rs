//! Where targets usually are: per-category cell frequencies of the train split.

use std::collections::BTreeMap;

use rand::RngCore;

use super::{SearchPolicy, best_legal};
use diffvas_common::{category::Category, env::SearchEnv, scene::GriddedScene};

/// Queries the legal cell most often a target cell in the train split.
#[derive(Debug, Clone)]
pub struct PriorPolicy {
    /// Frequency of being a target cell, per category and cell.
    freq: BTreeMap<Category, Vec<f32>>,
}

impl PriorPolicy {
    /// Counts, for each of `categories`, how often each cell is a target cell over `scenes`.
    pub fn fit<'s>(scenes: impl IntoIterator<Item = &'s GriddedScene>, categories: &[Category]) -> Self {
        let mut counts: BTreeMap<Category, Vec<f32>> = BTreeMap::new();
        let mut total = 0usize;
        for scene in scenes {
            total += 1;
            for cat in categories {
                let row = counts.entry(cat.clone()).or_insert_with(|| vec![0.0; scene.grid.cells()]);
                for (c, t) in scene.targets(cat).iter().enumerate() {
                    row[c] += f32::from(u8::from(*t));
                }
            }
        }
        let freq = counts
            .into_iter()
            .map(|(k, row)| (k, row.into_iter().map(|v| v / total.max(1) as f32).collect()))
            .collect();
        PriorPolicy { freq }
    }

    /// The fitted frequencies of `category` (none if it was not fitted).
    pub fn frequencies(&self, category: &Category) -> Option<&[f32]> {
        self.freq.get(category).map(Vec::as_slice)
    }
}

impl SearchPolicy for PriorPolicy {
    fn name(&self) -> &str {
        "prior"
    }

    fn choose(&mut self, env: &SearchEnv, rng: &mut dyn RngCore) -> usize {
        let n = env.scene().grid.cells();
        let mut scores = vec![0.0; n];
        for cat in env.targets() {
            if let Some(f) = self.freq.get(cat).filter(|f| f.len() == n) {
                scores.iter_mut().zip(f).for_each(|(s, v)| *s += v);
            }
        }
        best_legal(&scores, env, rng)
    }
}
