//! `single`: the ladder per target category, budget, grid and cost model — the paper's main
//! table — with the path each policy flies (a reviewer's efficiency question).

use anyhow::Result;
use diffvas_actor::{baselines::Baseline, eval::EvalConfig};
use diffvas_common::{GridSpec, env::CostModel, rung::Rung};
use diffvas_learner::checkpoint::read_meta;

use super::{
    Context, Findings, Section,
    lineup::{Lineup, Planner, skip_absent},
};

/// The categories of the paper's single-target table.
pub const CATEGORIES: [&str; 5] = ["ship", "plane", "large-vehicle", "small-vehicle", "storage-tank"];

/// The paper's grids, each with its budgets.
const GRIDS: [(GridSpec, [u32; 3]); 2] = [(GridSpec::new(5, 5), [5, 7, 10]), (GridSpec::new(8, 8), [12, 15, 18])];

pub fn run(ctx: &Context) -> Result<Findings> {
    let categories = if ctx.quick { &CATEGORIES[..2] } else { &CATEGORIES[..] };
    // --quick runs the first grid (or the one --grid names) at its first two budgets.
    let grids: Vec<(GridSpec, Vec<u32>)> = GRIDS
        .iter()
        .filter(|(g, _)| ctx.grid.map_or(!ctx.quick || *g == GRIDS[0].0, |only| only == *g))
        .map(|(g, b)| (*g, if ctx.quick { b[..2].to_vec() } else { b.to_vec() }))
        .collect();
    anyhow::ensure!(
        !grids.is_empty(),
        "single runs {}; --grid {} is neither",
        GRIDS.map(|(g, _)| g.to_string()).join(" and "),
        ctx.grid.map(|g| g.to_string()).unwrap_or_default()
    );
    let mut findings = Findings { sections: Vec::new(), notes: Vec::new() };
    for (grid, budgets) in grids {
        let source = super::SourceArgs { grid, ..ctx.source.clone() };
        let (scenes, fit) = source.scenes_and_fit(true)?;
        let models = ctx.models_for(grid);
        // Under Manhattan cost a rung runs the planner trained under it where one is shipped.
        let lineups = [CostModel::Uniform, CostModel::Manhattan].map(|cost| (cost, Lineup::ladder(models, cost)));
        let first = lineups[0].1.planners.first();
        let planned = first.map(|p| read_meta(&p.dir)).transpose()?.is_some_and(|m| m.model.cells == grid.cells());
        if !planned {
            findings.notes.push(format!(
                "{grid}: baselines only — no planners for {} cells in {} (train a {grid} CGM and planners to add them)",
                grid.cells(),
                models.planners.display(),
            ));
        }
        for (cost, mut lineup) in lineups {
            if !planned {
                lineup = lineup.baselines_only();
            } else if !ctx.quick && source.real.data().is_none() && grid == GridSpec::new(5, 5) {
                // The exact belief and the planner on imagined scenes at 5 × 5 (on 8 × 8 the bank
                // would triple the experiment's time; with --quick, its minutes).
                lineup.baselines.push(Baseline::Posterior);
                lineup.planners.extend(Planner::shipped(models, Rung::Imagined, cost));
            }
            for &name in categories {
                let cfg = EvalConfig { cost, ..ctx.eval_config(&[name], &budgets) };
                let title = format!("{name}, {grid}, {cost} cost");
                let reports = skip_absent(lineup.evaluate(ctx, &scenes, &fit, &cfg, None), &title, &mut findings)?;
                if let Some(reports) = reports {
                    tracing::info!(%title, "evaluated");
                    let ratios = [
                        ("diffvas", "random"),
                        ("diffvas", "no-cgm"),
                        ("diffvas", "greedy-cgm"),
                        ("diffvas", "fullview"),
                        ("diffvas", "posterior"),
                    ];
                    findings.sections.push(Section::by_budget(title, &reports).with_ratios(&ratios).with_path());
                }
            }
        }
    }
    Ok(findings)
}
