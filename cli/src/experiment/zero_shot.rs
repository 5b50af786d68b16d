//! `zero-shot`: categories left out of training, searched for through their text embedding
//! alone, and every category searched for by names never trained on — synonyms and
//! paraphrases ("boat", "a large cargo ship"). The same training with every category is the
//! reference.

use std::collections::HashMap;

use anyhow::Result;
use diffvas_actor::{baselines::Baseline, eval::EvalReport};
use diffvas_common::{Category, category::WORLD_CATEGORIES, text::TargetEncoder};

use super::{
    Context, Findings, Row, Section,
    cache::trained,
    lineup::{Lineup, Planner},
    table::Cell,
};

/// Categories the held-out run never trains on.
pub const HELD_OUT: [&str; 2] = ["ship", "plane"];

/// Per evaluated category, the names it is searched for by: its own, then names no training
/// used (the last needs a MiniLM model: it is in no table).
pub const NAMES: [(&str, &[&str]); 4] = [
    ("ship", &["ship", "boat", "a large cargo ship"]),
    ("plane", &["plane", "airplane"]),
    ("large-vehicle", &["large vehicle", "truck"]),
    ("storage-tank", &["storage tank", "oil tank"]),
];

pub fn run(ctx: &Context) -> Result<Findings> {
    let (names, budget): (&[(&str, &[&str])], u32) = if ctx.quick { (&NAMES[..1], 5) } else { (&NAMES, 7) };
    let every = ctx.preset();
    let mut held_out = every.clone();
    held_out.episodes.categories =
        WORLD_CATEGORIES.iter().filter(|c| !HELD_OUT.contains(c)).map(|c| c.to_string()).collect();
    held_out.schedule.eval_categories = vec!["large-vehicle".into()];
    let planners = Lineup {
        baselines: Vec::new(),
        planners: vec![
            Planner::at(trained(ctx, "zero-shot-every", &every)?, "trained on every category"),
            Planner::at(trained(ctx, "zero-shot-held-out", &held_out)?, "ship, plane held out"),
        ],
    };
    let references = Lineup { baselines: vec![Baseline::Random, Baseline::Prior], planners: Vec::new() };
    let encoder = TargetEncoder::new()?;
    let (scenes, fit) = ctx.source.scenes_and_fit(true)?;
    let mut findings = Findings { sections: Vec::new(), notes: Vec::new() };
    for (category, texts) in names {
        let target = Category::new(category);
        let cfg = ctx.eval_config(&[category], &[budget]);
        let base: Vec<EvalReport> = references.evaluate(ctx, &scenes, &fit, &cfg, None)?;
        let mut rows = Vec::new();
        for (i, text) in texts.iter().enumerate() {
            let embedding = match encoder.embed(text) {
                Ok(e) => e,
                Err(e) => {
                    findings.notes.push(format!("{category} as {text:?}: skipped ({e})"));
                    continue;
                }
            };
            let table = HashMap::from([(target.clone(), embedding)]);
            let reports = planners.evaluate(ctx, &scenes, &fit, &cfg, Some(&table))?;
            let cells = base.iter().chain(&reports).map(|r| Cell::of(r, 0)).collect();
            rows.push(Row { label: format!("\"{text}\""), x: i as f64, cells });
        }
        let seen =
            if HELD_OUT.contains(category) { "never trained on by the held-out run" } else { "trained on by both" };
        tracing::info!(category, "evaluated");
        findings.sections.push(Section {
            title: format!("{category} ({seen}), B = {budget}"),
            x_label: "searched for as".into(),
            rows,
            ratios: vec![
                ("ship, plane held out".into(), "random".into()),
                ("ship, plane held out".into(), "trained on every category".into()),
            ],
            show_path: false,
        });
    }
    findings.notes.push(format!(
        "both runs trained {} episodes from the same preset; the held-out run's episodes never target {}",
        every.schedule.total_episodes,
        HELD_OUT.join(" or ")
    ));
    Ok(findings)
}
