//! `zero-shot`: categories left out of training, searched for through their text embedding
//! alone, and every category searched for by names never trained on — synonyms and
//! paraphrases ("boat", "a large cargo ship"), and by a description ("a boat on open water").
//! The same training with every category is the reference.

use std::collections::HashMap;

use anyhow::Result;
use diffvas_actor::{baselines::Baseline, eval::EvalReport};
use diffvas_common::{Category, category::WORLD_CATEGORIES, text::TargetEncoder};

use super::{Context, Findings, Row, Section, cache::trained, lineup::Lineup, table::Cell};

/// Categories the held-out run never trains on.
pub const HELD_OUT: [&str; 2] = ["ship", "plane"];

/// The run that never targets [`HELD_OUT`], and the same with synonym text augmentation.
const HELD_OUT_RUN: &str = "ship, plane held out";
const AUGMENTED_RUN: &str = "held out, trained with synonyms";

/// Per evaluated category, the names it is searched for by: its own, then names no training
/// used, then a description of the object and where it is found — the category embedded from
/// what it is rather than what it is called (the phrases need a MiniLM model: they are in no
/// table).
pub const NAMES: [(&str, &[&str]); 4] = [
    ("ship", &["ship", "boat", "a large cargo ship", "a boat on open water"]),
    ("plane", &["plane", "airplane", "an airplane parked at an airport"]),
    ("large-vehicle", &["large vehicle", "truck", "a truck on a highway"]),
    ("storage-tank", &["storage tank", "oil tank", "a round oil tank at a refinery"]),
];

pub fn run(ctx: &Context) -> Result<Findings> {
    let (names, budget): (&[(&str, &[&str])], u32) = if ctx.quick { (&NAMES[..1], 5) } else { (&NAMES, 7) };
    let every = ctx.preset();
    let mut held_out = every.clone();
    held_out.episodes.categories =
        WORLD_CATEGORIES.iter().filter(|c| !HELD_OUT.contains(c)).map(|c| c.to_string()).collect();
    held_out.schedule.eval_categories = vec!["large-vehicle".into()];
    let mut augmented = held_out.clone();
    augmented.episodes.synonyms = true;
    let planners = Lineup {
        baselines: Vec::new(),
        planners: vec![
            trained(ctx, "zero-shot-every", &every, "trained on every category")?,
            trained(ctx, "zero-shot-held-out", &held_out, HELD_OUT_RUN)?,
            trained(ctx, "zero-shot-held-out-synonyms", &augmented, AUGMENTED_RUN)?,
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
        for text in texts.iter() {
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
            rows.push(Row { label: format!("\"{text}\""), x: None, cells });
        }
        let seen =
            if HELD_OUT.contains(category) { "never trained on by the held-out run" } else { "trained on by both" };
        tracing::info!(category, "evaluated");
        findings.sections.push(Section {
            title: format!("{category} ({seen}), B = {budget}"),
            x_label: "searched for as".into(),
            rows,
            ratios: vec![
                (HELD_OUT_RUN.into(), "random".into()),
                (HELD_OUT_RUN.into(), "trained on every category".into()),
                (AUGMENTED_RUN.into(), HELD_OUT_RUN.into()),
            ],
            show_path: false,
        });
    }
    findings.notes.push(format!(
        "the three runs trained {} episodes from the same preset; the held-out runs' episodes never target {}; \
         \"{AUGMENTED_RUN}\" searched each training episode's category by its name or a synonym (actor::synonyms)",
        every.schedule.total_episodes,
        HELD_OUT.join(" or ")
    ));
    Ok(findings)
}

#[cfg(test)]
mod tests {
    use diffvas_actor::synonyms::SYNONYMS;
    use diffvas_common::text::text_key;

    use super::NAMES;

    #[test]
    fn no_name_the_experiment_evaluates_is_a_training_synonym() {
        // Held-out categories' own names included: a "ship" among the harbour's names would
        // leak the held-out category into training.
        for (category, texts) in NAMES {
            for text in texts.iter() {
                let trained =
                    SYNONYMS.iter().flat_map(|(_, names)| names.iter()).any(|n| text_key(n) == text_key(text));
                assert!(!trained, "{category}: {text:?} is a training synonym, so not unseen");
            }
        }
    }
}
