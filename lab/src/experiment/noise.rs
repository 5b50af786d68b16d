//! `noise`: ANT as the detector's reports get noisier — false negatives (a target cell reported
//! empty) and false positives (an empty cell reported a hit), 0 to 0.3 — a question the paper
//! left open; a planner trained under noise against the same training without it.

use anyhow::Result;
use diffvas_actor::{
    baselines::Baseline,
    eval::{EvalConfig, EvalReport},
};
use diffvas_common::{
    env::{CostModel, DetectorNoise, EnvOptions},
    rung::Rung,
};

use super::{
    Context, Findings, Row, Section,
    cache::trained,
    lineup::{Lineup, Planner},
    table::Cell,
};

/// The detector error rate the noisy planner trains under (both kinds).
pub const TRAIN_RATE: f64 = 0.15;

pub fn run(ctx: &Context) -> Result<Findings> {
    let (categories, rates, budget): (&[&str], Vec<f64>, u32) = if ctx.quick {
        (&["ship"], vec![0.0, 0.3], 5)
    } else {
        (&["ship", "plane", "large-vehicle"], vec![0.0, 0.1, 0.2, 0.3], 7)
    };
    let clean = ctx.preset();
    let mut noisy = clean.clone();
    noisy.episodes.false_negative = TRAIN_RATE;
    noisy.episodes.false_positive = TRAIN_RATE;
    let mut lineup = Lineup { baselines: vec![Baseline::Random, Baseline::Prior], planners: Vec::new() };
    lineup.planners.push(trained(ctx, "diffvas", &clean, "diffvas")?);
    lineup.planners.push(trained(ctx, "diffvas-noisy", &noisy, "diffvas-noise-trained")?);
    if let Some(greedy) = Planner::shipped(&ctx.models, Rung::GreedyCgm, CostModel::Uniform) {
        lineup.planners.push(greedy.adapted());
        lineup.planners.push(greedy);
    }
    let (scenes, fit) = ctx.source.scenes_and_fit(true)?;
    let mut findings = Findings { sections: Vec::new(), notes: Vec::new() };
    for &name in categories {
        let at = |false_negative: f64, false_positive: f64| -> Result<Vec<EvalReport>> {
            let noise = DetectorNoise { false_negative, false_positive };
            let options = EnvOptions { detector_noise: Some(noise), reveal_path: false };
            let cfg = EvalConfig { options, ..ctx.eval_config(&[name], &[budget]) };
            lineup.evaluate(ctx, &scenes, &fit, &cfg, None)
        };
        let exact = at(0.0, 0.0)?;
        for (kind, false_negatives) in [("false-negative", true), ("false-positive", false)] {
            let mut rows = vec![row(0.0, &exact)];
            for &r in rates.iter().filter(|&&r| r > 0.0) {
                let reports = if false_negatives { at(r, 0.0)? } else { at(0.0, r)? };
                rows.push(row(r, &reports));
            }
            tracing::info!(category = name, kind, "evaluated");
            findings.sections.push(Section {
                title: format!("{name}, B = {budget}, {kind} rate"),
                x_label: format!("{kind} rate"),
                rows,
                ratios: vec![("diffvas-noise-trained".into(), "diffvas".into()), ("diffvas".into(), "random".into())],
                show_path: false,
            });
        }
    }
    findings.notes.push(format!(
        "diffvas and diffvas-noise-trained: the same training ({} episodes), without and with detector noise \
         (false-negative = false-positive = {TRAIN_RATE}); the reward counts true hits, the policy sees the reports",
        clean.schedule.total_episodes
    ));
    findings.notes.push("ANT counts the targets truly found, whatever the detector reported".into());
    Ok(findings)
}

fn row(rate: f64, reports: &[EvalReport]) -> Row {
    Row { label: format!("{rate:.2}"), x: Some(rate), cells: reports.iter().map(|r| Cell::of(r, 0)).collect() }
}
