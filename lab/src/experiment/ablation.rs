//! `ablation`: what each reward term and the CGM's inputs add — AS, AS+GR, AS+LU, AS+GR+LU
//! (the row a reviewer found missing), and AS without the reconstruction — each trained with
//! the same budget from the same preset, evaluated on the same episodes.

use anyhow::Result;
use diffvas_actor::baselines::Baseline;
use diffvas_common::{
    config::{RewardWeights, TrainConfig},
    nn::tcpm::View,
};

use super::{Context, Findings, cache::trained, lineup::Lineup};

/// Weight of R^GR and R^LU where a variant has them (R^AS has 1).
pub const AUX_WEIGHT: f32 = 0.1;

/// The variants: name, reward weights, what the planner sees.
fn variants() -> [(&'static str, RewardWeights, View); 5] {
    let w = |w_gr, w_lu| RewardWeights { w_as: 1.0, w_gr, w_lu };
    [
        ("AS", w(0.0, 0.0), View::Cgm),
        ("AS+GR", w(AUX_WEIGHT, 0.0), View::Cgm),
        ("AS+LU", w(0.0, AUX_WEIGHT), View::Cgm),
        ("AS+GR+LU", w(AUX_WEIGHT, AUX_WEIGHT), View::Cgm),
        ("AS, no CGM inputs", w(0.0, 0.0), View::Revealed),
    ]
}

pub fn run(ctx: &Context) -> Result<Findings> {
    let (categories, budgets): (&[&str], Vec<u32>) =
        if ctx.quick { (&["ship"], vec![5]) } else { (&["ship", "plane", "large-vehicle"], vec![5, 7, 10]) };
    let preset = ctx.preset();
    let mut lineup = Lineup { baselines: vec![Baseline::Random], planners: Vec::new() };
    for (name, reward, view) in variants() {
        let mut cfg = TrainConfig { reward, ..preset.clone() };
        cfg.model.view = view;
        let label = name.to_lowercase().replace([' ', ',', '+'], "-");
        lineup.planners.push(trained(ctx, &format!("ablation-{label}"), &cfg, name)?);
    }
    let (scenes, fit) = ctx.source.scenes_and_fit(false)?;
    let ratios = [("AS+GR", "AS"), ("AS+LU", "AS"), ("AS+GR+LU", "AS"), ("AS", "AS, no CGM inputs")];
    let mut findings = lineup.per_category(ctx, (&scenes, &fit), categories, &budgets, &ratios)?;
    findings.notes.push(format!(
        "every variant trained {} episodes from the same preset; R^GR and R^LU weighted {AUX_WEIGHT} where on (R^AS 1)",
        preset.schedule.total_episodes
    ));
    Ok(findings)
}
