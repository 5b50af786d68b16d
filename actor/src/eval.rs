//! Evaluation: ANT (average number of targets found) per budget, with 95% confidence intervals,
//! and the success ratio (found / the best any searcher could do with B uniform-cost queries,
//! which is min(B, #targets) for one target).
//!
//! As in the paper, an episode's scene holds at least one target cell of every target
//! category; other scenes are skipped and counted. Episode `e` searches eligible scene
//! `e mod #eligible`, so every budget and every policy sees the same scenes in the same order.

use std::{collections::HashMap, sync::Arc};

use diffvas_common::{
    category::{Category, nearest_name},
    config::RewardWeights,
    env::{CostModel, EnvOptions, SearchEnv},
    reconstruct::{ReconError, Reconstruct},
    scene::{GriddedScene, categories_present},
    world::noise::mix64,
};
use indicatif::ProgressBar;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::{
    baselines::SearchPolicy,
    current_policy::CurrentPolicy,
    lockstep::{EpisodeSpec, Lockstep, LockstepConfig},
    planner::{Mode, Route},
    rollout::run_episode,
    rung::RungSearch,
};

/// What to evaluate.
#[derive(Clone, Debug)]
pub struct EvalConfig {
    /// Target set Z of every episode.
    pub targets: Vec<Category>,
    /// Budgets B, one table row each.
    pub budgets: Vec<u32>,
    /// Episodes per budget.
    pub episodes: usize,
    /// Query cost model.
    pub cost: CostModel,
    /// Environment options.
    pub options: EnvOptions,
    /// Seed for policy randomness and detector noise.
    pub seed: u64,
}

/// Results of one policy at one budget.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct BudgetResult {
    /// Budget B.
    pub budget: u32,
    /// Episodes run.
    pub episodes: usize,
    /// Mean targets found.
    pub ant: f64,
    /// Half-width of the 95% confidence interval of `ant`.
    pub ant_ci95: f64,
    /// Mean of found / best possible.
    pub success_ratio: f64,
    /// Half-width of the 95% confidence interval of `success_ratio`.
    pub success_ci95: f64,
    /// Mean grid distance flown from the first query to the last.
    pub path: f64,
}

/// Results of one policy over all budgets.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct EvalReport {
    /// Policy name.
    pub policy: String,
    /// Target categories.
    pub targets: Vec<String>,
    /// Cost model.
    pub cost: String,
    /// Scenes offered.
    pub scenes: usize,
    /// Scenes skipped for lacking a target category.
    pub skipped: usize,
    /// One row per budget.
    pub rows: Vec<BudgetResult>,
}

/// Why an evaluation could not run.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// No scene holds every target category.
    #[error(
        "none of the {scenes} scenes holds a target cell of every category in {targets:?}{}; the scenes hold: {}{}",
        if absent.is_empty() { String::new() } else { format!(" ({} in none of them)", absent.join(", ")) },
        present.join(", "),
        nearest.iter().map(|(name, near)| format!("; {name}: did you mean {near}?")).collect::<String>()
    )]
    NoEligibleScene {
        /// Scenes offered.
        scenes: usize,
        /// The target set.
        targets: Vec<String>,
        /// The targets no scene holds at all (a misspelt or unknown category shows here).
        absent: Vec<String>,
        /// The categories with target cells in some scene.
        present: Vec<String>,
        /// An absent name and the known category it is likely a misspelling of.
        nearest: Vec<(String, String)>,
    },
}

/// The episodes of an evaluation: per budget, `cfg.episodes` (scene index, seed) pairs.
struct Plan {
    names: Vec<String>,
    skipped: usize,
    /// Per budget: scene index and seed of each episode.
    episodes: Vec<Vec<(usize, u64)>>,
}

fn plan(scenes: &[GriddedScene], cfg: &EvalConfig) -> Result<Plan, EvalError> {
    let eligible: Vec<usize> =
        (0..scenes.len()).filter(|&i| cfg.targets.iter().all(|t| scenes[i].target_count(t) > 0)).collect();
    let names: Vec<String> = cfg.targets.iter().map(ToString::to_string).collect();
    if eligible.is_empty() {
        let present = categories_present(scenes);
        let absent: Vec<&Category> = cfg.targets.iter().filter(|t| !present.contains(t)).collect();
        let seen: Vec<Category> = present.iter().copied().cloned().collect();
        let nearest =
            absent.iter().filter_map(|&t| Some((t.to_string(), nearest_name(t, &seen)?.to_string()))).collect();
        return Err(EvalError::NoEligibleScene {
            scenes: scenes.len(),
            targets: names,
            absent: absent.iter().map(ToString::to_string).collect(),
            present: present.iter().map(ToString::to_string).collect(),
            nearest,
        });
    }
    let episodes = cfg
        .budgets
        .iter()
        .map(|&budget| {
            (0..cfg.episodes)
                .map(|e| (eligible[e % eligible.len()], mix64(cfg.seed ^ mix64(e as u64) ^ (u64::from(budget) << 40))))
                .collect()
        })
        .collect();
    Ok(Plan { names, skipped: scenes.len() - eligible.len(), episodes })
}

/// What one evaluation episode gave: targets found and the grid distance flown.
#[derive(Clone, Copy, Debug, Default)]
struct Outcome {
    found: u32,
    path: u32,
}

impl Outcome {
    fn of(scene: &GriddedScene, found: u32, queries: &[usize]) -> Self {
        Outcome { found, path: scene.grid.path_length(queries) }
    }
}

fn report(policy: &str, scenes: &[GriddedScene], cfg: &EvalConfig, plan: Plan, found: Vec<Vec<Outcome>>) -> EvalReport {
    let rows = cfg
        .budgets
        .iter()
        .zip(plan.episodes.iter().zip(found))
        .map(|(&budget, (episodes, found))| {
            let success: Vec<f64> = episodes
                .iter()
                .zip(&found)
                .map(|(&(scene, _), o)| f64::from(o.found) / best_possible(&scenes[scene], &cfg.targets, budget))
                .collect();
            let path = found.iter().map(|o| f64::from(o.path)).sum::<f64>() / found.len().max(1) as f64;
            let found: Vec<f64> = found.iter().map(|o| f64::from(o.found)).collect();
            let (ant, ant_ci95) = mean_ci95(&found);
            let (success_ratio, success_ci95) = mean_ci95(&success);
            BudgetResult { budget, episodes: cfg.episodes, ant, ant_ci95, success_ratio, success_ci95, path }
        })
        .collect();
    EvalReport {
        policy: policy.to_string(),
        targets: plan.names,
        cost: cfg.cost.to_string(),
        scenes: scenes.len(),
        skipped: plan.skipped,
        rows,
    }
}

/// Runs `policy` for `cfg.episodes` episodes per budget over `scenes`, ticking `progress` once
/// per episode.
pub fn evaluate(
    policy: &mut dyn SearchPolicy,
    scenes: &[GriddedScene],
    cfg: &EvalConfig,
    progress: &ProgressBar,
) -> Result<EvalReport, EvalError> {
    let plan = plan(scenes, cfg)?;
    let shared: Vec<Arc<GriddedScene>> = scenes.iter().cloned().map(Arc::new).collect();
    let found = cfg
        .budgets
        .iter()
        .zip(&plan.episodes)
        .map(|(&budget, episodes)| {
            episodes
                .iter()
                .map(|&(scene, seed)| {
                    let mut rng = ChaCha8Rng::seed_from_u64(seed);
                    let mut env =
                        SearchEnv::new(shared[scene].clone(), &cfg.targets, budget, cfg.cost, cfg.options, seed);
                    progress.inc(1);
                    let result = run_episode(policy, &mut env, &mut rng);
                    Outcome::of(&scenes[scene], result.found, env.history())
                })
                .collect()
        })
        .collect();
    Ok(report(policy.name(), scenes, cfg, plan, found))
}

/// Evaluates a learned policy: the same episodes as [`evaluate`], run in lockstep batches of
/// `concurrent` over `recon`. `text` must embed every target category.
pub async fn evaluate_learned(
    policy: &CurrentPolicy,
    recon: &impl Reconstruct,
    scenes: &[GriddedScene],
    text: &HashMap<Category, Vec<f32>>,
    cfg: &EvalConfig,
    run: &LearnedEvalConfig,
    progress: &ProgressBar,
) -> Result<EvalReport, LearnedEvalError> {
    let plan = plan(scenes, cfg)?;
    let shared: Vec<Arc<GriddedScene>> = scenes.iter().cloned().map(Arc::new).collect();
    let mut found = Vec::with_capacity(cfg.budgets.len());
    for (&budget, episodes) in cfg.budgets.iter().zip(&plan.episodes) {
        let lock_cfg = LockstepConfig {
            mode: run.mode,
            reward: RewardWeights::ACTIVE_SEARCH,
            cost: cfg.cost,
            options: cfg.options,
            samples: run.samples,
            concurrent: run.concurrent,
            seed: cfg.seed,
            trace: false,
            imagine: run.imagine,
            route: run.route,
            route_sharpness: 0.0,
        };
        let mut lockstep = Lockstep::new(text, lock_cfg);
        let mut queue = episodes.iter().enumerate();
        let mut next = || {
            queue.next().map(|(id, &(scene, seed))| EpisodeSpec {
                id,
                scene: shared[scene].clone(),
                targets: cfg.targets.clone(),
                budget,
                seed,
            })
        };
        let mut row = vec![Outcome::default(); episodes.len()];
        // Count finished episodes: a whole batch can finish in one round with more queued.
        let mut left = episodes.len();
        while left > 0 {
            let done = lockstep.round(policy, recon, &mut next).await?;
            for f in &done {
                row[f.spec.id] = Outcome::of(&f.spec.scene, f.found, &f.queries);
                progress.inc(1);
            }
            left -= done.len();
        }
        found.push(row);
    }
    Ok(report(&run.name, scenes, cfg, plan, found))
}

/// How a learned policy's evaluation runs.
#[derive(Clone, Debug)]
pub struct LearnedEvalConfig {
    /// Name in the report.
    pub name: String,
    /// Most likely cell ([`Mode::Greedy`], the default) or a draw from the policy.
    pub mode: Mode,
    /// Diffusion samples per reconstruction.
    pub samples: u8,
    /// Episodes in flight.
    pub concurrent: usize,
    /// Plan on each sample as if it were the scene ([`LockstepConfig::imagine`]).
    pub imagine: bool,
    /// Whether the greedy choice is routed under travel cost ([`LockstepConfig::route`]).
    pub route: Route,
}

impl LearnedEvalConfig {
    /// A rung's search, reported as `name`, with `concurrent` episodes in flight.
    pub fn of(name: String, search: RungSearch, concurrent: usize) -> Self {
        let RungSearch { mode, samples, imagine, route, .. } = search;
        LearnedEvalConfig { name, mode, samples, concurrent, imagine, route }
    }
}

/// Why a learned policy's evaluation failed.
#[derive(Debug, thiserror::Error)]
pub enum LearnedEvalError {
    /// The episodes could not be planned.
    #[error(transparent)]
    Plan(#[from] EvalError),
    /// Reconstructions failed.
    #[error("reconstruction: {0}")]
    Recon(#[from] ReconError),
}

/// Most hits B uniform-cost queries can collect: the B cells with the most target categories.
fn best_possible(scene: &GriddedScene, targets: &[Category], budget: u32) -> f64 {
    let rows: Vec<Vec<bool>> = targets.iter().map(|t| scene.targets(t)).collect();
    let mut hits: Vec<u32> = (0..scene.grid.cells()).map(|c| rows.iter().filter(|r| r[c]).count() as u32).collect();
    hits.sort_unstable_by(|a, b| b.cmp(a));
    f64::from(hits.iter().take(budget as usize).sum::<u32>().max(1))
}

/// Mean and the half-width of its normal 95% confidence interval.
pub fn mean_ci95(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    if xs.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let mean = xs.iter().sum::<f64>() / n;
    if xs.len() < 2 {
        return (mean, f64::NAN);
    }
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, 1.96 * (var / n).sqrt())
}

/// A plain-text table: one row per policy and budget.
pub fn format_table(reports: &[EvalReport]) -> String {
    let mut out = String::new();
    if let Some(first) = reports.first() {
        out.push_str(&format!(
            "targets: {}   cost: {}   scenes: {} ({} skipped: no target)\n",
            first.targets.join(" + "),
            first.cost,
            first.scenes,
            first.skipped
        ));
    }
    out.push_str(&format!(
        "{:<10} {:>3} {:>9} {:>16} {:>18} {:>6}\n",
        "policy", "B", "episodes", "ANT ± 95% CI", "success ± 95% CI", "path"
    ));
    for r in reports {
        for row in &r.rows {
            out.push_str(&format!(
                "{:<10} {:>3} {:>9} {:>9.3} ± {:<5.3} {:>10.3} ± {:<5.3} {:>6.2}\n",
                r.policy,
                row.budget,
                row.episodes,
                row.ant,
                row.ant_ci95,
                row.success_ratio,
                row.success_ci95,
                row.path
            ));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use diffvas_common::world::{Split, World, WorldConfig};

    use super::*;
    use crate::baselines::{OraclePolicy, RandomPolicy};

    fn cfg(targets: &[&str], budgets: Vec<u32>) -> EvalConfig {
        EvalConfig {
            targets: targets.iter().map(|t| Category::new(t)).collect(),
            budgets,
            episodes: 200,
            cost: CostModel::Uniform,
            options: EnvOptions::default(),
            seed: 3,
        }
    }

    #[test]
    fn confidence_interval_of_known_samples() {
        let (m, ci) = mean_ci95(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(m, 2.5);
        // sd = 1.29099, se = 0.645497, × 1.96
        assert!((ci - 1.265_174).abs() < 1e-5);
    }

    #[test]
    fn oracle_has_success_one_and_random_less() {
        let world = World::new(WorldConfig { scenes: 600, ..WorldConfig::default() });
        let scenes: Vec<_> = world.gridded_split(Split::Test);
        let cfg = cfg(&["small-vehicle"], vec![3, 5]);
        let bar = ProgressBar::hidden();
        let oracle = evaluate(&mut OraclePolicy, &scenes, &cfg, &bar).unwrap();
        let random = evaluate(&mut RandomPolicy, &scenes, &cfg, &bar).unwrap();
        for (o, r) in oracle.rows.iter().zip(&random.rows) {
            assert!((o.success_ratio - 1.0).abs() < 1e-12, "oracle success {}", o.success_ratio);
            assert!(r.ant < o.ant && r.success_ratio < 0.9);
            // B queries fly B − 1 legs of 1 to 8 cells on a 5×5 grid; random ones average 3.2.
            let legs = f64::from(r.budget - 1);
            assert!(r.path > 2.5 * legs && r.path < 4.0 * legs, "random path {} over {legs} legs", r.path);
        }
        assert!(oracle.rows[1].ant > oracle.rows[0].ant, "more budget finds more");
        assert_eq!(bar.position(), 800);
        assert!(format_table(&[oracle, random]).lines().count() == 6);
    }

    #[tokio::test(flavor = "multi_thread")]
    async fn a_learned_policy_runs_every_planned_episode_in_small_batches() {
        use crate::test_support::{StubRecon, tiny_policy};
        let world = World::new(WorldConfig { scenes: 90, ..WorldConfig::default() });
        let scenes: Vec<_> = world.gridded_split(Split::Test);
        let grid = scenes[0].grid;
        let recon = StubRecon;
        let policy = tiny_policy(grid, 2, 0);
        let cfg = EvalConfig { episodes: 21, ..cfg(&["small-vehicle"], vec![3, 4]) };
        let text = HashMap::from([(Category::new("small-vehicle"), vec![0.5, -0.5])]);
        let run = LearnedEvalConfig {
            name: "tiny".into(),
            mode: Mode::Greedy,
            samples: 1,
            concurrent: 4,
            imagine: false,
            route: Route::Always,
        };
        let bar = ProgressBar::hidden();
        let learned = evaluate_learned(&policy, &recon, &scenes, &text, &cfg, &run, &bar).await.unwrap();
        // Same-budget episodes finish together, batch after batch: every one must still run.
        assert_eq!(bar.position(), 42);
        assert!(learned.rows.iter().all(|r| r.episodes == 21 && r.ant.is_finite()));
        // Greedy episodes on the same plan are reproducible.
        let again = evaluate_learned(&policy, &recon, &scenes, &text, &cfg, &run, &bar).await.unwrap();
        assert_eq!(learned.rows, again.rows);
    }

    #[test]
    fn scenes_without_the_target_are_skipped_and_counted() {
        let world = World::new(WorldConfig { scenes: 300, ..WorldConfig::default() });
        let scenes: Vec<_> = world.gridded_split(Split::Test);
        let absent = scenes.iter().filter(|s| s.target_count(&Category::new("plane")) == 0).count();
        let report = evaluate(&mut RandomPolicy, &scenes, &cfg(&["plane"], vec![5]), &ProgressBar::hidden()).unwrap();
        assert_eq!(report.skipped, absent);
        assert!(absent > 0);
        // An unknown (or misspelt) category is named, beside what the scenes do hold.
        let none = evaluate(&mut RandomPolicy, &scenes, &cfg(&["plane", "airport"], vec![5]), &ProgressBar::hidden());
        let e = none.unwrap_err();
        assert!(matches!(&e, EvalError::NoEligibleScene { absent, .. } if absent == &["airport"]), "{e}");
        assert!(e.to_string().contains("(airport in none of them)") && e.to_string().contains("plane"), "{e}");
        let typo = evaluate(&mut RandomPolicy, &scenes, &cfg(&["shipp"], vec![5]), &ProgressBar::hidden());
        assert!(typo.unwrap_err().to_string().ends_with("; shipp: did you mean ship?"));
    }
}
