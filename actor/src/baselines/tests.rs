use std::sync::Arc;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::*;
use diffvas_common::{
    category::Category,
    env::{CostModel, EnvOptions},
    world::{Split, World, WorldConfig, terrain::Terrain},
};

fn run(policy: &mut dyn SearchPolicy, env: &mut SearchEnv, rng: &mut ChaCha8Rng) {
    while !env.done() {
        let c = policy.choose(env, rng);
        env.step(c).expect("policies only pick legal cells");
    }
}

#[test]
fn oracle_finds_min_of_budget_and_targets() {
    let world = World::new(WorldConfig::default());
    let ship = vec![Category::new("ship")];
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    // Both sides of the minimum must occur, or the test would not tell them apart.
    let (mut budget_bound, mut target_bound) = (0, 0);
    for i in 0..60 {
        let scene = Arc::new(world.gridded(i));
        let n = scene.target_count(&ship[0]) as u32;
        for budget in [1, 3, 7] {
            let mut env = SearchEnv::new(scene.clone(), &ship, budget, CostModel::Uniform, EnvOptions::default(), 0);
            run(&mut OraclePolicy, &mut env, &mut rng);
            assert_eq!(env.found(), n.min(budget), "scene {i}, budget {budget}");
            if n > budget {
                budget_bound += 1
            } else if n > 0 {
                target_bound += 1
            }
        }
    }
    assert!(budget_bound > 0 && target_bound > 0, "{budget_bound} budget-bound, {target_bound} target-bound");
}

#[test]
fn every_baseline_stays_legal_under_manhattan_costs() {
    let world = World::new(WorldConfig { scenes: 60, ..WorldConfig::default() });
    let train: Vec<_> = world.gridded_split(Split::Train);
    let cats = vec![Category::new("plane"), Category::new("ship")];
    let mut policies: Vec<Box<dyn SearchPolicy>> = vec![
        Box::new(RandomPolicy),
        Box::new(PriorPolicy::fit(&train, &cats)),
        Box::new(TerrainPolicy::fit(&train, &cats)),
        Box::new(OraclePolicy),
    ];
    let scene = Arc::new(world.gridded(50));
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for p in &mut policies {
        let mut env = SearchEnv::new(scene.clone(), &cats, 12, CostModel::Manhattan, EnvOptions::default(), 0);
        run(p.as_mut(), &mut env, &mut rng);
        assert!(!env.legal().contains(&true), "{} stopped with an affordable cell left", p.name());
        assert_eq!(env.history().len(), env.history().iter().collect::<std::collections::BTreeSet<_>>().len());
    }
    // Random jumps cost more than one unit on average: fewer queries than the budget.
    let mut env = SearchEnv::new(scene.clone(), &cats, 12, CostModel::Manhattan, EnvOptions::default(), 0);
    run(&mut RandomPolicy, &mut env, &mut rng);
    assert!(env.history().len() < 12, "{} queries under Manhattan cost", env.history().len());
}

#[test]
fn fitted_rates_follow_the_world_context() {
    let world = World::new(WorldConfig { scenes: 400, ..WorldConfig::default() });
    let train: Vec<_> = world.gridded_split(Split::Train);
    let (ship, plane) = (Category::new("ship"), Category::new("plane"));
    let fitted = TerrainPolicy::fit(&train, &[ship.clone(), plane.clone()]);
    let ship_rates = fitted.rates(&ship).unwrap();
    let plane_rates = fitted.rates(&plane).unwrap();
    println!(
        "ship rates: water {:.3} forest {:.3}",
        ship_rates[Terrain::Water as usize],
        ship_rates[Terrain::Forest as usize]
    );
    assert!(ship_rates[Terrain::Water as usize] > 5.0 * ship_rates[Terrain::Forest as usize]);
    assert!(plane_rates[Terrain::Apron as usize] > 5.0 * plane_rates[Terrain::Urban as usize]);
    let prior = PriorPolicy::fit(&train, std::slice::from_ref(&ship));
    let f = prior.frequencies(&ship).unwrap();
    assert_eq!(f.len(), 25);
    assert!(f.iter().all(|v| (0.0..=1.0).contains(v)) && f.iter().any(|&v| v > 0.0));
}

#[test]
fn baseline_names_parse() {
    for b in Baseline::ALL {
        assert_eq!(b.to_string().parse::<Baseline>(), Ok(b));
    }
    assert_eq!("posterior".parse::<Baseline>(), Ok(Baseline::Posterior));
    assert_eq!("lookahead".parse::<Baseline>(), Ok(Baseline::Lookahead));
    assert!("greedy".parse::<Baseline>().is_err());
}

#[test]
fn the_posterior_believes_what_it_saw_and_searches_better_than_the_prior() {
    let world = World::new(WorldConfig { scenes: 300, ..WorldConfig::default() });
    let ship = vec![Category::new("ship")];
    let mut posterior = PosteriorPolicy::from_world(&world, 1500, &ship);
    assert_eq!(posterior.len(), 1500);
    let fit = world.gridded_split(Split::Train);
    let mut prior = PriorPolicy::fit(&fit, &ship);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let scenes: Vec<_> =
        world.gridded_split(Split::Test).into_iter().filter(|s| s.target_count(&ship[0]) > 0).map(Arc::new).collect();
    let (mut by_posterior, mut by_prior) = (0, 0);
    let (mut on_hits, mut on_misses) = (Vec::new(), Vec::new());
    for (i, scene) in scenes.iter().enumerate() {
        let mut env = SearchEnv::new(scene.clone(), &ship, 5, CostModel::Uniform, EnvOptions::default(), i as u64);
        run(&mut posterior, &mut env, &mut rng);
        by_posterior += env.found();
        // Outcomes seen are believed: a queried cell holds the target iff the query hit (as far as
        // a small bank holds scenes agreeing with every outcome).
        let hits = posterior.expected_hits(&env);
        let truth = scene.targets(&ship[0]);
        for &c in env.history() {
            if truth[c] { &mut on_hits } else { &mut on_misses }.push(hits[c]);
        }
        let mut env = SearchEnv::new(scene.clone(), &ship, 5, CostModel::Uniform, EnvOptions::default(), i as u64);
        run(&mut prior, &mut env, &mut rng);
        by_prior += env.found();
    }
    assert!(scenes.len() >= 30, "{} test scenes with ships", scenes.len());
    let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len().max(1) as f32;
    assert!(!on_hits.is_empty() && mean(&on_hits) > 0.95, "belief in cells that hit: {on_hits:?}");
    assert!(mean(&on_misses) < 0.05, "belief in cells that missed: {on_misses:?}");
    assert!(by_posterior as f64 > 1.3 * by_prior as f64, "posterior {by_posterior} vs prior {by_prior} hits");
}

/// A one-row scene named `name`: each cell wholly of the land use `shown` gives it, ships where
/// `ships` says.
fn row_scene(name: String, shown: &[usize], ships: Vec<bool>) -> GriddedScene {
    use diffvas_common::world::terrain::TERRAIN_CLASSES;
    let cols = shown.len();
    let terrain = shown
        .iter()
        .map(|&t| {
            let mut f = [0f32; TERRAIN_CLASSES];
            f[t] = 1.0;
            f
        })
        .collect();
    GriddedScene {
        name,
        grid: diffvas_common::grid::GridSpec { rows: 1, cols },
        cell_px: 1,
        image: image::RgbImage::new(cols as u32, 1),
        labels: [(Category::new("ship"), ships)].into(),
        terrain: Some(terrain),
    }
}

/// A 1 × 6 bank where cell 0 never holds the target but its patch tells which of cells 1–3
/// does (one of three land uses), and cell 4 holds it in 40% of scenes whatever cell 0 shows.
fn telling_bank() -> Vec<GriddedScene> {
    (0..15)
        .map(|i| {
            let kind = i % 3;
            let mut ships = vec![false; 6];
            ships[1 + kind] = true;
            ships[4] = i / 3 < 2;
            row_scene(format!("telling-{i}"), &[1 + kind, 0, 0, 0, 0, 0], ships)
        })
        .collect()
}

/// One ship search per scene of `bank` by the look-ahead and one by the posterior, both fitted on
/// the bank, `budget` under `cost`; `before` sees the look-ahead and each episode's start. The
/// look-ahead's finished episodes, and the targets the posterior found in all.
fn lookahead_beside_posterior(
    bank: &[GriddedScene],
    budget: u32,
    cost: CostModel,
    seed: u64,
    mut before: impl FnMut(&mut LookaheadPolicy, &SearchEnv, &mut ChaCha8Rng),
) -> (Vec<SearchEnv>, u32) {
    let ship = vec![Category::new("ship")];
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut ahead_episodes, mut by_posterior) = (Vec::new(), 0);
    for (i, scene) in bank.iter().enumerate() {
        let scene = Arc::new(scene.clone());
        let new_env = || SearchEnv::new(scene.clone(), &ship, budget, cost, EnvOptions::default(), i as u64);
        let mut lookahead = LookaheadPolicy::new(PosteriorPolicy::fit(bank, &ship));
        let mut ahead = new_env();
        before(&mut lookahead, &new_env(), &mut rng);
        run(&mut lookahead, &mut ahead, &mut rng);
        ahead_episodes.push(ahead);
        let mut searched = new_env();
        run(&mut PosteriorPolicy::fit(bank, &ship), &mut searched, &mut rng);
        by_posterior += searched.found();
    }
    (ahead_episodes, by_posterior)
}

#[test]
fn looking_ahead_queries_the_cell_whose_reply_tells_where_the_targets_are() {
    let (ahead, by_posterior) =
        lookahead_beside_posterior(&telling_bank(), 2, CostModel::Uniform, 5, |la, env, rng| {
            // Cell 0: worth 0 + 1 (the next query hits for sure, in either half of the bank); cell 4
            // at most 0.4 + 1/3, cell 1 at most 0.8.
            let values = la.values(env);
            assert!((values[0] - 1.0).abs() < 1e-3 && values[1] < 0.81 && values[4] < 0.74, "{values:?}");
            assert_eq!(la.choose(env, rng), 0);
        });
    let by_lookahead: u32 = ahead.iter().map(SearchEnv::found).sum();
    // Looking ahead finds one target in every scene; the greedy belief takes cell 4 first.
    assert_eq!(by_lookahead, 15);
    assert!(by_posterior < 15, "greedy posterior found {by_posterior}");
}

/// A 1 × 7 bank where the middle cell never holds the target but its patch tells which side
/// does: cells 0–2 in half the scenes, 4–6 in the others.
fn telling_side_bank() -> Vec<GriddedScene> {
    (0..8)
        .map(|i| {
            let left = i % 2 == 0;
            let ships = (0..7).map(|c| if left { c < 3 } else { c > 3 }).collect();
            row_scene(format!("side-{i}"), &[0, 0, 0, if left { 1 } else { 2 }, 0, 0, 0], ships)
        })
        .collect()
}

#[test]
fn under_travel_cost_looking_ahead_flies_to_the_cell_that_tells_which_way_to_go() {
    let bank = telling_side_bank();
    let (ahead, by_posterior) = lookahead_beside_posterior(&bank, 4, CostModel::Manhattan, 7, |la, env, _| {
        // The middle cell, then the three cells of the side it tells (3 left after the first
        // query): 3 hits. Cell 2 hits half the time, and its outcome tells the side too: then two
        // more on the left, or two on the right after a flight of two: 0.5 + 2 = 2.5. Routed on
        // the belief alone (every side cell 0.5) the two look the same, 1.5.
        let values = la.values(env);
        assert!((values[3] - 3.0).abs() < 1e-3 && (values[2] - 2.5).abs() < 1e-3, "{values:?}");
    });
    assert!(ahead.iter().all(|e| e.history()[0] == 3), "the middle cell first");
    let by_lookahead: u32 = ahead.iter().map(SearchEnv::found).sum();
    assert_eq!(by_lookahead as usize, 3 * bank.len());
    assert!(by_posterior < by_lookahead, "routed posterior found {by_posterior}");
}
