//! `multi`: multi-target search — the planners multiply their per-category distributions
//! (greedy-cgm sums expected hits) — on pairs of categories, against the baselines.

use super::{
    Context, Findings, Section,
    lineup::{Lineup, skip_absent},
};
use anyhow::Result;
use diffvas_common::env::CostModel;

/// The category pairs searched for together.
pub const PAIRS: [[&str; 2]; 4] =
    [["ship", "harbor"], ["plane", "helicopter"], ["large-vehicle", "small-vehicle"], ["ship", "storage-tank"]];

pub fn run(ctx: &Context) -> Result<Findings> {
    let (pairs, budgets): (&[[&str; 2]], Vec<u32>) =
        if ctx.quick { (&PAIRS[..2], vec![5]) } else { (&PAIRS, vec![5, 7, 10]) };
    let (scenes, fit) = ctx.source.scenes_and_fit(true)?;
    let lineup = Lineup::ladder(&ctx.models, CostModel::Uniform);
    let mut findings = Findings { sections: Vec::new(), notes: Vec::new() };
    for pair in pairs {
        let cfg = ctx.eval_config(pair, &budgets);
        let title = format!("{} + {}", pair[0], pair[1]);
        let Some(reports) = skip_absent(lineup.evaluate(ctx, &scenes, &fit, &cfg, None), &title, &mut findings)? else {
            continue;
        };
        tracing::info!(%title, "evaluated");
        findings.sections.push(Section::by_budget(title, &reports).with_ratios(&[
            ("diffvas", "random"),
            ("diffvas", "prior"),
            ("diffvas", "greedy-cgm"),
        ]));
    }
    findings.notes.push(
        "ANT counts target categories found: a cell holding both categories counts twice; scenes hold at least one cell of each"
            .into(),
    );
    Ok(findings)
}
