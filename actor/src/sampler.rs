//! Training episodes as the paper draws them: a scene from the train split, a target category
//! present in it, and a budget uniform in `budget_min..=budget_max`.

use diffvas_common::{category::Category, config::EpisodeConfig, scene::GriddedScene};
use rand::{Rng, seq::IndexedRandom};
use rand_chacha::ChaCha8Rng;

use crate::lockstep::EpisodeSpec;

/// Draws training episodes over a fixed scene list.
pub struct EpisodeSampler {
    /// Per scene, the configured categories it holds.
    present: Vec<Vec<Category>>,
    /// Scenes holding at least one of them.
    usable: Vec<usize>,
    budgets: std::ops::RangeInclusive<u32>,
    rng: ChaCha8Rng,
    drawn: usize,
}

impl EpisodeSampler {
    /// A sampler over `scenes`; `None` when no scene holds any configured category.
    pub fn new(scenes: &[GriddedScene], cfg: &EpisodeConfig, rng: ChaCha8Rng) -> Option<Self> {
        let categories: Vec<Category> = cfg.categories.iter().map(|c| Category::new(c)).collect();
        let present: Vec<Vec<Category>> =
            scenes.iter().map(|s| categories.iter().filter(|c| s.target_count(c) > 0).cloned().collect()).collect();
        let usable: Vec<usize> = (0..scenes.len()).filter(|&i| !present[i].is_empty()).collect();
        (!usable.is_empty()).then_some(EpisodeSampler {
            present,
            usable,
            budgets: cfg.budget_min..=cfg.budget_max,
            rng,
            drawn: 0,
        })
    }

    /// The next episode.
    pub fn draw(&mut self) -> EpisodeSpec {
        let scene = *self.usable.choose(&mut self.rng).expect("usable is non-empty");
        let target = self.present[scene].choose(&mut self.rng).expect("usable scenes hold a category").clone();
        self.drawn += 1;
        EpisodeSpec {
            id: self.drawn - 1,
            scene,
            targets: vec![target],
            budget: self.rng.random_range(self.budgets.clone()),
            seed: self.rng.random(),
        }
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;

    use super::*;
    use diffvas_common::world::{Split, World, WorldConfig};

    #[test]
    fn drawn_targets_are_present_and_budgets_in_range() {
        let world = World::new(WorldConfig { scenes: 200, ..WorldConfig::default() });
        let scenes: Vec<_> = world.gridded_split(Split::Train);
        let cfg = EpisodeConfig {
            categories: vec!["ship".into(), "plane".into()],
            budget_min: 4,
            budget_max: 6,
            ..EpisodeConfig::default()
        };
        let mut s = EpisodeSampler::new(&scenes, &cfg, ChaCha8Rng::seed_from_u64(1)).unwrap();
        let mut budgets = std::collections::BTreeSet::new();
        let mut cats = std::collections::BTreeSet::new();
        for _ in 0..300 {
            let e = s.draw();
            assert!(scenes[e.scene].target_count(&e.targets[0]) > 0);
            budgets.insert(e.budget);
            cats.insert(e.targets[0].to_string());
        }
        assert_eq!(budgets.into_iter().collect::<Vec<_>>(), [4, 5, 6]);
        assert_eq!(cats.len(), 2);
        let none = EpisodeConfig { categories: vec!["helicopter".into()], ..EpisodeConfig::default() };
        let few: Vec<_> =
            scenes.iter().filter(|s| s.target_count(&Category::new("helicopter")) == 0).take(3).cloned().collect();
        assert!(EpisodeSampler::new(&few, &none, ChaCha8Rng::seed_from_u64(1)).is_none());
    }
}
