use std::{collections::BTreeMap, sync::Arc};

use image::RgbImage;

use super::*;
use crate::{category::Category, grid::GridSpec, scene::GriddedScene};

/// A 3×3 scene: ships in cells 0 and 4, a plane in 4 and 8.
fn scene() -> Arc<GriddedScene> {
    let grid = GridSpec::new(3, 3);
    let mut labels = BTreeMap::new();
    let mut ship = vec![false; 9];
    ship[0] = true;
    ship[4] = true;
    let mut plane = vec![false; 9];
    plane[4] = true;
    plane[8] = true;
    labels.insert(Category::new("ship"), ship);
    labels.insert(Category::new("plane"), plane);
    Arc::new(GriddedScene { name: "t".into(), grid, cell_px: 4, image: RgbImage::new(12, 12), labels, terrain: None })
}

fn ship() -> Vec<Category> {
    vec![Category::new("ship")]
}

#[test]
fn uniform_cost_spends_one_per_query_until_the_budget_is_gone() {
    let s = scene();
    let mut env = SearchEnv::new(s.clone(), &ship(), 3, CostModel::Uniform, EnvOptions::default(), 0);
    let a = env.step(0).unwrap();
    assert_eq!((a.reward, a.cost, a.outcome.clone(), a.done), (1, 1, vec![1], false));
    let b = env.step(1).unwrap();
    assert_eq!((b.reward, b.outcome.clone()), (0, vec![-1]));
    let c = env.step(4).unwrap();
    assert!(c.done);
    assert_eq!(env.found(), 2);
    assert_eq!(env.observation().remaining, 0);
    assert_eq!(env.step(5), Err(QueryError::Unaffordable { cell: 5, cost: 1, remaining: 0 }));
}

#[test]
fn double_and_off_grid_queries_are_refused_and_change_nothing() {
    let s = scene();
    let mut env = SearchEnv::new(s.clone(), &ship(), 5, CostModel::Uniform, EnvOptions::default(), 0);
    env.step(2).unwrap();
    assert_eq!(env.step(2), Err(QueryError::AlreadyQueried(2)));
    assert!(matches!(env.step(9), Err(QueryError::OutOfGrid { cell: 9, .. })));
    assert_eq!(env.observation().remaining, 4);
    assert_eq!(env.history(), &[2]);
}

#[test]
fn manhattan_cost_is_distance_from_the_previous_query() {
    let s = scene();
    let mut env = SearchEnv::new(s.clone(), &ship(), 5, CostModel::Manhattan, EnvOptions::default(), 0);
    assert_eq!(env.query_cost(8), 1, "first query costs 1");
    assert_eq!(env.step(0).unwrap().cost, 1);
    assert_eq!(env.query_cost(8), 4);
    assert_eq!(env.step(8).unwrap().cost, 4);
    // Remaining 0: every cell is now unaffordable and the episode is over.
    assert!(env.done());
    assert_eq!(env.legal(), vec![false; 9]);
}

#[test]
fn far_cells_become_illegal_before_the_budget_is_spent() {
    let s = scene();
    let mut env = SearchEnv::new(s.clone(), &ship(), 3, CostModel::Manhattan, EnvOptions::default(), 0);
    env.step(0).unwrap(); // remaining 2
    let legal = env.legal();
    assert!(legal[1] && legal[2] && legal[4]); // distance 1, 2, 2
    assert!(!legal[5] && !legal[8]); // distance 3, 4
    assert!(matches!(env.step(8), Err(QueryError::Unaffordable { cost: 4, remaining: 2, .. })));
}

#[test]
fn masking_reveals_only_queried_cells_or_the_path_when_asked() {
    let s = scene();
    let mut env = SearchEnv::new(s.clone(), &ship(), 9, CostModel::Manhattan, EnvOptions::default(), 0);
    env.step(0).unwrap();
    env.step(8).unwrap();
    let obs = env.observation();
    assert_eq!(obs.revealed.iter().filter(|&&r| r).count(), 2);
    assert_eq!(obs.revealed, obs.queried);

    let opts = EnvOptions { reveal_path: true, ..EnvOptions::default() };
    let mut env = SearchEnv::new(s.clone(), &ship(), 9, CostModel::Manhattan, opts, 0);
    env.step(0).unwrap();
    env.step(8).unwrap();
    let obs = env.observation();
    // Rows first: (1,0)=3, (2,0)=6, (2,1)=7 are flown over.
    let revealed: Vec<usize> = (0..9).filter(|&c| obs.revealed[c]).collect();
    assert_eq!(revealed, vec![0, 3, 6, 7, 8]);
    assert!(!obs.queried[3] && env.legal()[3], "flown-over cells stay queryable");
    assert_eq!(obs.outcomes[3], 0, "their labels stay hidden");
}

#[test]
fn multi_category_hits_count_once_per_category() {
    let s = scene();
    let targets = vec![Category::new("ship"), Category::new("plane")];
    let mut env = SearchEnv::new(s.clone(), &targets, 5, CostModel::Uniform, EnvOptions::default(), 0);
    let both = env.step(4).unwrap();
    assert_eq!((both.reward, both.outcome.clone()), (2, vec![1, 1]));
    let plane_only = env.step(8).unwrap();
    assert_eq!((plane_only.reward, plane_only.outcome.clone()), (1, vec![-1, 1]));
    let obs = env.observation();
    assert_eq!(obs.outcomes[4], 1); // ship row
    assert_eq!(obs.outcomes[9 + 8], 1); // plane row
    assert_eq!(env.found(), 3);
}

#[test]
fn detector_noise_flips_reports_but_not_rewards() {
    let s = scene();
    let always_wrong = DetectorNoise { false_negative: 1.0, false_positive: 1.0 };
    let opts = EnvOptions { detector_noise: Some(always_wrong), ..EnvOptions::default() };
    let mut env = SearchEnv::new(s.clone(), &ship(), 5, CostModel::Uniform, opts, 7);
    let hit = env.step(0).unwrap();
    assert_eq!((hit.reward, hit.outcome.clone()), (1, vec![-1]));
    let miss = env.step(1).unwrap();
    assert_eq!((miss.reward, miss.outcome.clone()), (0, vec![1]));

    // At 30% false negatives, about 30% of true hits are reported as misses.
    let noisy = EnvOptions {
        detector_noise: Some(DetectorNoise { false_negative: 0.3, false_positive: 0.0 }),
        ..EnvOptions::default()
    };
    let missed = (0..2000u64)
        .filter(|&seed| {
            let mut env = SearchEnv::new(s.clone(), &ship(), 1, CostModel::Uniform, noisy, seed);
            env.step(0).unwrap().outcome[0] == -1
        })
        .count();
    assert!((500..700).contains(&missed), "{missed} of 2000 hits missed");
}
