//! The terrain-aware baseline: sees the land use of every cell, never the objects.

use std::collections::BTreeMap;

use rand::RngCore;

use super::{SearchPolicy, best_legal};
use diffvas_common::{category::Category, env::SearchEnv, scene::GriddedScene, world::terrain::TERRAIN_CLASSES};

/// Scores a cell by `Σ_t fraction_t(cell) · rate_t`, where `rate_t` is the train-split rate at
/// which terrain `t` lies in target cells of the category (a linear model over terrain mix).
#[derive(Debug, Clone)]
pub struct TerrainPolicy {
    rates: BTreeMap<Category, [f32; TERRAIN_CLASSES]>,
}

impl TerrainPolicy {
    /// Fits the per-terrain target rates over `scenes` (which must carry terrain maps).
    pub fn fit<'s>(scenes: impl IntoIterator<Item = &'s GriddedScene>, categories: &[Category]) -> Self {
        let mut hit = vec![[0.0f64; TERRAIN_CLASSES]; categories.len()];
        let mut all = [0.0f64; TERRAIN_CLASSES];
        for scene in scenes {
            let Some(terrain) = &scene.terrain else {
                continue;
            };
            for (c, frac) in terrain.iter().enumerate() {
                for t in 0..TERRAIN_CLASSES {
                    all[t] += f64::from(frac[t]);
                }
                for (k, cat) in categories.iter().enumerate() {
                    if scene.labels.get(cat).is_some_and(|row| row[c]) {
                        for t in 0..TERRAIN_CLASSES {
                            hit[k][t] += f64::from(frac[t]);
                        }
                    }
                }
            }
        }
        let rates = categories
            .iter()
            .zip(hit)
            .map(|(cat, h)| {
                (cat.clone(), std::array::from_fn(|t| if all[t] > 0.0 { (h[t] / all[t]) as f32 } else { 0.0 }))
            })
            .collect();
        TerrainPolicy { rates }
    }

    /// Rate per terrain class for `category`.
    pub fn rates(&self, category: &Category) -> Option<&[f32; TERRAIN_CLASSES]> {
        self.rates.get(category)
    }
}

impl SearchPolicy for TerrainPolicy {
    fn name(&self) -> &str {
        "terrain"
    }

    fn choose(&mut self, env: &SearchEnv, rng: &mut dyn RngCore) -> usize {
        let mut scores = vec![0.0; env.scene().grid.cells()];
        if let Some(terrain) = &env.scene().terrain {
            for cat in env.targets() {
                if let Some(rate) = self.rates.get(cat) {
                    for (s, frac) in scores.iter_mut().zip(terrain) {
                        *s += frac.iter().zip(rate).map(|(f, r)| f * r).sum::<f32>();
                    }
                }
            }
        }
        best_legal(&scores, env, rng)
    }
}
