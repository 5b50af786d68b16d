//! `tta`: MPS-VAS-style test-time adaptation — each episode refits the planner's presence head
//! to the outcomes it has seen (`diffvas_actor::planner::adapt`) — with the CGM (the
//! greedy-cgm network, whose cells carry the reconstruction) and without it (the no-CGM
//! network), against the same networks without adaptation and DiffVAS.

use anyhow::Result;
use diffvas_actor::baselines::Baseline;
use diffvas_common::{env::CostModel, rung::Rung};

use super::{
    Context, Findings,
    lineup::{Lineup, Planner},
};

pub fn run(ctx: &Context) -> Result<Findings> {
    let (categories, budgets): (&[&str], Vec<u32>) =
        if ctx.quick { (&["ship"], vec![5, 10]) } else { (&["ship", "plane", "large-vehicle"], vec![5, 7, 10]) };
    let mut lineup = Lineup { baselines: vec![Baseline::Random, Baseline::Prior], planners: Vec::new() };
    for rung in [Rung::NoCgm, Rung::GreedyCgm] {
        let planner = Planner::shipped(&ctx.models, rung, CostModel::Uniform).ok_or_else(|| {
            anyhow::anyhow!("tta adapts the shipped {rung} planner: none in {}", ctx.models.planners.display())
        })?;
        lineup.planners.push(planner.adapted());
        lineup.planners.push(planner);
    }
    lineup.planners.extend(Planner::shipped(&ctx.models, Rung::Diffvas, CostModel::Uniform));
    let (scenes, fit) = ctx.source.scenes_and_fit(true)?;
    let ratios = [("tta-greedy-cgm", "greedy-cgm"), ("tta-no-cgm", "no-cgm"), ("tta-greedy-cgm", "diffvas")];
    let mut findings = lineup.per_category(ctx, (&scenes, &fit), categories, &budgets, &ratios)?;
    findings.notes.push(format!(
        "tta-X: X's presence head refitted after every query to the episode's outcomes (MAP, the trained head as prior, \
         strength {})",
        diffvas_actor::planner::adapt::PRIOR_STRENGTH
    ));
    Ok(findings)
}
