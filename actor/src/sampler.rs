//! Training episodes: a target category drawn uniformly from the configured ones (so a category
//! in a tenth of the scenes trains as often as one in nine tenths), a scene that holds it — a
//! new one of the world's unbounded train stream, or one of a real dataset's train images —
//! and a budget uniform in `budget_min..=budget_max`.

use std::{collections::BTreeMap, sync::Arc};

use diffvas_common::{
    category::Category,
    config::EpisodeConfig,
    scene::GriddedScene,
    world::{Split, TRAIN_STREAM_LEN, World},
};
use rand::{Rng, seq::IndexedRandom};
use rand_chacha::ChaCha8Rng;

use crate::lockstep::EpisodeSpec;

/// Scenes kept per category from the search for another one (generating scenes costs CPU).
const SPARES: usize = 4;

/// Where training scenes come from.
pub enum TrainScenes {
    /// The embedded world's unbounded train stream.
    Stream(World),
    /// A fixed set (a real dataset's train split).
    Fixed(Vec<Arc<GriddedScene>>),
}

/// Draws training episodes.
pub struct EpisodeSampler {
    scenes: TrainScenes,
    categories: Vec<Category>,
    /// Scenes generated while looking for one category that hold others, kept for those.
    spares: BTreeMap<Category, Vec<Arc<GriddedScene>>>,
    budgets: std::ops::RangeInclusive<u32>,
    rng: ChaCha8Rng,
    drawn: usize,
}

impl EpisodeSampler {
    /// A sampler over `scenes` for the configured categories that occur in them (for the
    /// stream: in the world's train split; the others are logged and left out); `None` when
    /// none does.
    pub fn new(scenes: TrainScenes, cfg: &EpisodeConfig, rng: ChaCha8Rng) -> Option<Self> {
        let wanted: Vec<Category> = cfg.categories.iter().map(|c| Category::new(c)).collect();
        let mut seen = vec![false; wanted.len()];
        // Notes what `scene` holds; true once every category has been seen.
        let mut note = |scene: &GriddedScene| {
            wanted.iter().zip(&mut seen).for_each(|(c, s)| *s |= scene.target_count(c) > 0);
            seen.iter().all(|&s| s)
        };
        match &scenes {
            // Gridding costs CPU: stop once every category has been seen.
            TrainScenes::Stream(world) => _ = world.split(Split::Train).any(|i| note(&world.gridded(i))),
            TrainScenes::Fixed(all) => _ = all.iter().any(|s| note(s)),
        }
        let (categories, absent): (Vec<_>, Vec<_>) = wanted.into_iter().zip(seen).partition(|(_, s)| *s);
        if !absent.is_empty() {
            let names: Vec<String> = absent.into_iter().map(|(c, _)| c.to_string()).collect();
            tracing::warn!(?names, "categories absent from the train split: no episodes for them");
        }
        let categories: Vec<Category> = categories.into_iter().map(|(c, _)| c).collect();
        (!categories.is_empty()).then_some(EpisodeSampler {
            scenes,
            categories,
            spares: BTreeMap::new(),
            budgets: cfg.budget_min..=cfg.budget_max,
            rng,
            drawn: 0,
        })
    }

    /// The categories episodes are drawn for.
    pub fn categories(&self) -> &[Category] {
        &self.categories
    }

    /// The next episode.
    pub fn draw(&mut self) -> EpisodeSpec {
        let target = self.categories.choose(&mut self.rng).expect("categories is non-empty").clone();
        let scene = self.scene_holding(&target);
        self.drawn += 1;
        EpisodeSpec {
            id: self.drawn - 1,
            scene,
            targets: vec![target],
            budget: self.rng.random_range(self.budgets.clone()),
            seed: self.rng.random(),
        }
    }

    /// A scene holding `target`: of a fixed set, one drawn uniformly among those that hold it;
    /// of the stream, a spare, or new stream scenes until one does. Ends: `target` was seen in
    /// the train split, so stream scenes hold it with positive probability.
    fn scene_holding(&mut self, target: &Category) -> Arc<GriddedScene> {
        let world = match &self.scenes {
            TrainScenes::Fixed(all) => {
                let holding: Vec<&Arc<GriddedScene>> = all.iter().filter(|s| s.target_count(target) > 0).collect();
                return Arc::clone(holding.choose(&mut self.rng).expect("the category was seen in these scenes"));
            }
            TrainScenes::Stream(world) => world,
        };
        if let Some(scene) = self.spares.get_mut(target).and_then(Vec::pop) {
            return scene;
        }
        loop {
            let scene = Arc::new(world.gridded_train(self.rng.random_range(0..TRAIN_STREAM_LEN)));
            if scene.target_count(target) > 0 {
                return scene;
            }
            // Kept for one of the categories it holds, so every scene serves one episode.
            let room: Vec<&Category> = self
                .categories
                .iter()
                .filter(|c| scene.target_count(c) > 0 && self.spares.get(*c).is_none_or(|s| s.len() < SPARES))
                .collect();
            if let Some(&c) = room.choose(&mut self.rng) {
                self.spares.entry(c.clone()).or_default().push(scene);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;

    use super::*;
    use diffvas_common::world::WorldConfig;

    #[test]
    fn categories_are_balanced_targets_present_budgets_in_range_and_scenes_new() {
        let world = World::new(WorldConfig { scenes: 200, ..WorldConfig::default() });
        let cfg = EpisodeConfig {
            categories: vec!["ship".into(), "helicopter".into(), "small-vehicle".into()],
            budget_min: 4,
            budget_max: 6,
            ..EpisodeConfig::default()
        };
        let mut s = EpisodeSampler::new(TrainScenes::Stream(world), &cfg, ChaCha8Rng::seed_from_u64(1)).unwrap();
        let mut budgets = std::collections::BTreeSet::new();
        let mut per_category: BTreeMap<String, usize> = BTreeMap::new();
        let mut names = std::collections::BTreeSet::new();
        for _ in 0..300 {
            let e = s.draw();
            assert!(e.scene.target_count(&e.targets[0]) > 0);
            budgets.insert(e.budget);
            *per_category.entry(e.targets[0].to_string()).or_default() += 1;
            names.insert(e.scene.name.clone());
        }
        assert_eq!(budgets.into_iter().collect::<Vec<_>>(), [4, 5, 6]);
        // Helicopters are in ~1 scene in 10, small vehicles in ~8 in 10: both get ~100 of 300.
        for (name, n) in &per_category {
            assert!((70..=130).contains(n), "{name}: {n} of 300 episodes ({per_category:?})");
        }
        // A spare scene serves one episode: repeats are only stream collisions (none in 2^40).
        assert_eq!(names.len(), 300, "scenes repeat");
    }

    #[test]
    fn categories_absent_from_the_world_are_left_out() {
        let world = World::new(WorldConfig { scenes: 40, ..WorldConfig::default() });
        let cfg = EpisodeConfig { categories: vec!["ship".into(), "windmill".into()], ..EpisodeConfig::default() };
        let s = EpisodeSampler::new(TrainScenes::Stream(world), &cfg, ChaCha8Rng::seed_from_u64(1)).unwrap();
        assert_eq!(s.categories(), [Category::new("ship")]);
        let none = EpisodeConfig { categories: vec!["windmill".into()], ..EpisodeConfig::default() };
        assert!(EpisodeSampler::new(TrainScenes::Stream(world), &none, ChaCha8Rng::seed_from_u64(1)).is_none());
    }

    #[test]
    fn a_fixed_set_serves_only_its_scenes_that_hold_the_target() {
        let world = World::new(WorldConfig { scenes: 60, ..WorldConfig::default() });
        let fixed: Vec<Arc<GriddedScene>> = (0..12).map(|i| Arc::new(world.gridded(i))).collect();
        let cfg = EpisodeConfig { categories: vec!["ship".into(), "windmill".into()], ..EpisodeConfig::default() };
        let mut s = EpisodeSampler::new(TrainScenes::Fixed(fixed.clone()), &cfg, ChaCha8Rng::seed_from_u64(3)).unwrap();
        assert_eq!(s.categories(), [Category::new("ship")], "windmill is in none of them");
        let holding: std::collections::BTreeSet<String> =
            fixed.iter().filter(|f| f.target_count(&Category::new("ship")) > 0).map(|f| f.name.clone()).collect();
        let drawn: std::collections::BTreeSet<String> = (0..200).map(|_| s.draw().scene.name.clone()).collect();
        assert_eq!(drawn, holding, "every ship scene of the set, and only those");
    }
}
