//! The policies one comparison runs, on the same episodes: baselines and learned planners
//! (shipped, or trained for the experiment), each under the name its table shows.

use std::{
    collections::HashMap,
    path::{Path, PathBuf},
};

use anyhow::Result;
use diffvas_actor::{
    baselines::Baseline,
    eval::{EvalConfig, EvalError, EvalReport, evaluate},
};
use diffvas_common::{Category, env::CostModel, rung::Rung, scene::GriddedScene};

use super::{Context, Findings, ModelSet, Section};
use crate::{
    eval::{LearnedPolicies, RungDir},
    models::planner_dir,
    progress::episodes_bar,
    source::SourceArgs,
};

/// A learned planner in a lineup.
#[derive(Clone, Debug)]
pub struct Planner {
    /// Its checkpoint directory.
    pub dir: PathBuf,
    /// The name its column shows.
    pub name: String,
    /// How its network searches.
    pub search: Search,
    /// The CGM it plans with (one of its grid).
    pub cgm: PathBuf,
}

/// How a planner's network searches.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Search {
    /// As it was trained.
    AsTrained,
    /// By its presence head refitted to each episode's outcomes (`tta`).
    Adapted,
    /// A full-view network on each CGM sample as if it were the scene (`imagined`).
    Imagined,
}

impl Planner {
    /// The shipped planner of `rung` in `models` for searching under `cost`
    /// ([`planner_dir`]), when there is one.
    pub fn shipped(models: &ModelSet, rung: Rung, cost: CostModel) -> Option<Planner> {
        let dir = planner_dir(&models.planners, rung, cost);
        let search = if rung == Rung::Imagined { Search::Imagined } else { Search::AsTrained };
        dir.join("learner.json").exists().then(|| Planner { search, ..Planner::at(dir, rung.name(), &models.cgm) })
    }

    /// The planner in `dir`, shown as `name`, planning with the CGM in `cgm`.
    pub fn at(dir: PathBuf, name: impl Into<String>, cgm: &Path) -> Planner {
        Planner { dir, name: name.into(), search: Search::AsTrained, cgm: cgm.to_path_buf() }
    }

    /// The same network searching with test-time adaptation, shown as `tta-<name>`.
    pub fn adapted(&self) -> Planner {
        Planner { name: format!("tta-{}", self.name), search: Search::Adapted, ..self.clone() }
    }
}

/// Baselines and planners.
#[derive(Clone, Debug, Default)]
pub struct Lineup {
    /// Baselines, in column order (before the planners).
    pub baselines: Vec<Baseline>,
    /// Planners, in column order.
    pub planners: Vec<Planner>,
}

/// An evaluation's reports, or `None` with a note when no scene holds the targets (a real
/// dataset may lack a category); other errors pass.
pub fn skip_absent(
    reports: Result<Vec<EvalReport>>,
    title: &str,
    findings: &mut Findings,
) -> Result<Option<Vec<EvalReport>>> {
    match reports {
        Ok(r) => Ok(Some(r)),
        Err(e) if e.downcast_ref::<EvalError>().is_some() => {
            findings.notes.push(format!("{title}: {e}"));
            Ok(None)
        }
        Err(e) => Err(e),
    }
}

/// The learned rungs of the ladder that train a network of their own, in its order.
pub const RUNGS: [Rung; 4] = [Rung::NoCgm, Rung::Diffvas, Rung::GreedyCgm, Rung::Fullview];

impl Lineup {
    /// Every baseline and every rung of the ladder shipped in `models` for searching under `cost`.
    pub fn ladder(models: &ModelSet, cost: CostModel) -> Lineup {
        Lineup {
            baselines: Baseline::ALL.to_vec(),
            planners: RUNGS.into_iter().filter_map(|r| Planner::shipped(models, r, cost)).collect(),
        }
    }

    /// Without the planners (another grid than theirs, say).
    pub fn baselines_only(mut self) -> Lineup {
        self.planners.clear();
        self
    }

    /// One section per category — its rows the budgets, `ratios` beside — on the scenes; a
    /// category no scene holds (real data) is a note instead.
    pub fn per_category(
        &self,
        ctx: &Context,
        (scenes, fit): (&[GriddedScene], &[GriddedScene]),
        categories: &[&str],
        budgets: &[u32],
        ratios: &[(&str, &str)],
    ) -> Result<Findings> {
        let mut findings = Findings { sections: Vec::new(), notes: Vec::new() };
        for &name in categories {
            let cfg = ctx.eval_config(&[name], budgets);
            if let Some(reports) = skip_absent(self.evaluate(ctx, scenes, fit, &cfg, None), name, &mut findings)? {
                tracing::info!(category = name, "evaluated");
                findings.sections.push(Section::by_budget(name, &reports).with_ratios(ratios));
            }
        }
        Ok(findings)
    }

    /// One report per policy on the episodes of `cfg` over `scenes` (baselines fitted on
    /// `fit`); the planners are conditioned on `text` where given (a synonym's embedding for a
    /// category), else on their categories' own names. Terrain is left out without terrain
    /// maps (real data).
    pub fn evaluate(
        &self,
        ctx: &Context,
        scenes: &[GriddedScene],
        fit: &[GriddedScene],
        cfg: &EvalConfig,
        text: Option<&HashMap<Category, Vec<f32>>>,
    ) -> Result<Vec<EvalReport>> {
        let has_terrain = scenes.iter().all(|s| s.terrain.is_some());
        let baselines: Vec<Baseline> =
            self.baselines.iter().copied().filter(|b| *b != Baseline::Terrain || has_terrain).collect();
        let runs = baselines.len() + self.planners.len();
        let bar = episodes_bar(
            (runs * cfg.budgets.len() * cfg.episodes) as u64,
            "{msg:>14} [{bar:40}] {pos}/{len} episodes ({eta})",
        );
        // The posterior banks scenes of the world the episodes come from, on their grid.
        let world = match (ctx.source.real.data(), scenes.first()) {
            (None, Some(scene)) => Some(SourceArgs { grid: scene.grid, ..ctx.source.clone() }.world()),
            _ => None,
        };
        let mut reports = Vec::new();
        for b in baselines {
            let mut policy = b.policy(fit, world.as_ref(), &cfg.targets).map_err(anyhow::Error::msg)?;
            bar.set_message(b.to_string());
            reports.push(evaluate(policy.as_mut(), scenes, cfg, &bar)?);
        }
        for p in &self.planners {
            let cgm = ctx.sampler.load(&p.cgm)?.0;
            let dirs = std::slice::from_ref(&p.dir);
            let learned = match p.search {
                Search::AsTrained => LearnedPolicies::load(dirs, cgm)?,
                Search::Adapted => LearnedPolicies::load_adaptive(dirs, cgm)?,
                Search::Imagined => {
                    LearnedPolicies::load_rungs(&[RungDir { dir: p.dir.clone(), rung: Rung::Imagined }], cgm)?
                }
            };
            let own;
            let text = match text {
                Some(t) => t,
                None => {
                    own = diffvas_common::text::TargetEncoder::new()?.embed_categories(&cfg.targets)?;
                    &own
                }
            };
            let mut report = learned.evaluate_with_text(scenes, cfg, text, 32, false, &bar)?.remove(0);
            report.policy = p.name.clone();
            reports.push(report);
        }
        bar.finish_and_clear();
        Ok(reports)
    }
}
