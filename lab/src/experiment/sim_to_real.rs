//! `sim-to-real`: the embedded-world models on a real folder (`--dota`/`--xview`, its test
//! split), each representation at every rung of the ladder, beside the same models on the
//! world's test split. `fullview` — the planner given every cell's true latent — is each
//! representation's own ceiling: where it is no better than random on real images, nothing
//! downstream of that representation can be.
//!
//! Representations are model sets (`<root>/cgm`, `<root>/planner/<rung>`): the shipped one
//! (`--models`/`--cgm`, shown as `shipped`) and each `--representation NAME=ROOT`, shown as
//! `NAME-<rung>`.

use std::collections::{BTreeMap, btree_map};

use anyhow::{Context as _, Result};
use diffvas_actor::baselines::Baseline;
use diffvas_common::{Category, env::CostModel, scene::GriddedScene};
use diffvas_diffusion_worker::cgm::read_meta;

use super::{
    Context, Findings, ModelSet, Section,
    lineup::{Lineup, Planner, RUNGS, skip_absent},
};
use crate::source::{RealDataArgs, SourceArgs};

/// The categories a real folder is searched for.
pub const CATEGORIES: [&str; 4] = ["ship", "plane", "large-vehicle", "small-vehicle"];

/// A representation of patches: a name and the models trained with it.
#[derive(Clone, Debug)]
pub struct Representation {
    /// What its columns are prefixed with.
    pub name: String,
    /// Its CGM and planners.
    pub models: ModelSet,
}

impl std::str::FromStr for Representation {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let (name, root) = s.split_once('=').ok_or_else(|| format!("{s:?} is not NAME=DIR"))?;
        let valid = !name.is_empty() && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '-');
        if !valid {
            return Err(format!("representation name {name:?}: letters, digits and '-' only"));
        }
        Ok(Representation { name: name.into(), models: ModelSet::under(std::path::Path::new(root)) })
    }
}

pub fn run(ctx: &Context, extra: &[Representation]) -> Result<Findings> {
    anyhow::ensure!(
        ctx.source.real.data().is_some(),
        "sim-to-real evaluates on a real folder: give --dota DIR or --xview DIR (with --tile for large images)"
    );
    let mut representations = vec![Representation { name: "shipped".into(), models: ctx.models.clone() }];
    representations.extend(extra.iter().cloned());
    let several = representations.len() > 1;
    let baselines =
        Lineup { baselines: vec![Baseline::Random, Baseline::Prior, Baseline::Oracle], planners: Vec::new() };
    // Each representation's planners, and the pixels per cell its CGM encodes: its scenes are
    // gridded at that resolution. A real image's cells hold the same labels at any resolution;
    // the world draws other scenes of the same kind at another (unpaired, same distribution).
    let mut lineups: Vec<(Lineup, u32)> = Vec::new();
    let mut ratios = Vec::new();
    for r in &representations {
        let planners: Vec<Planner> = RUNGS
            .into_iter()
            .filter_map(|rung| Planner::shipped(&r.models, rung, CostModel::Uniform))
            .map(|p| if several { Planner { name: format!("{}-{}", r.name, p.name), ..p } } else { p })
            .collect();
        anyhow::ensure!(
            !planners.is_empty(),
            "representation {}: no planners in {}",
            r.name,
            r.models.planners.display()
        );
        for rung in ["diffvas", "fullview"] {
            if let Some(p) = planners.iter().find(|p| p.name.ends_with(rung)) {
                ratios.push((p.name.clone(), "random".to_string()));
            }
        }
        let cgm = read_meta(&r.models.cgm).with_context(|| format!("representation {}", r.name))?;
        lineups.push((Lineup { baselines: Vec::new(), planners }, cgm.autoencoder.patch_px as u32));
    }
    let (categories, budgets): (&[&str], Vec<u32>) =
        if ctx.quick { (&CATEGORIES[1..3], vec![5, 10]) } else { (&CATEGORIES[..], vec![5, 7, 10]) };
    let real = ctx.source.clone();
    let world = SourceArgs { real: RealDataArgs::default(), ..ctx.source.clone() };
    let dir = ctx.source.real.data().map(|d| d.dir().display().to_string()).unwrap_or_default();
    let mut sources = Vec::new();
    for (title, source) in [(format!("real, {dir} test split"), real), ("world test split".to_string(), world)] {
        let mut at = BTreeMap::new();
        for px in std::iter::once(ctx.source.cell_px).chain(lineups.iter().map(|(_, px)| *px)) {
            if let btree_map::Entry::Vacant(e) = at.entry(px) {
                e.insert(SourceArgs { cell_px: px, ..source.clone() }.scenes_and_fit(true).context(title.clone())?);
            }
        }
        sources.push((title, at));
    }
    let ratios: Vec<(&str, &str)> = ratios.iter().map(|(a, b)| (a.as_str(), b.as_str())).collect();
    let mut findings = Findings { sections: Vec::new(), notes: Vec::new() };
    for &name in categories {
        let cfg = ctx.eval_config(&[name], &budgets);
        for (source, at) in &sources {
            let title = format!("{name}, {source}");
            let (scenes, fit) = &at[&ctx.source.cell_px];
            let Some(mut reports) =
                skip_absent(baselines.evaluate(ctx, scenes, fit, &cfg, None), &title, &mut findings)?
            else {
                continue;
            };
            for (lineup, px) in &lineups {
                let (scenes, fit) = &at[px];
                reports.extend(lineup.evaluate(ctx, scenes, fit, &cfg, None)?);
            }
            tracing::info!(%title, "evaluated");
            findings.sections.push(Section::by_budget(title, &reports).with_ratios(&ratios));
        }
        let (real_scenes, _) = &sources[0].1[&ctx.source.cell_px];
        findings.notes.push(format!(
            "{name}: {} of {} real test scenes hold one",
            holding(real_scenes, name),
            real_scenes.len()
        ));
    }
    for (r, (_, px)) in representations.iter().zip(&lineups) {
        findings.notes.push(format!(
            "{}: planners {}, CGM {} ({px} px a cell)",
            r.name,
            r.models.planners.display(),
            r.models.cgm.display()
        ));
    }
    Ok(findings)
}

fn holding(scenes: &[GriddedScene], name: &str) -> usize {
    let category = Category::new(name);
    scenes.iter().filter(|s| s.target_count(&category) > 0).count()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_representation_is_a_name_and_a_model_root() {
        let r: Representation = "randomised=models/randomised".parse().unwrap();
        assert_eq!(r.name, "randomised");
        assert_eq!(r.models.cgm, std::path::Path::new("models/randomised/cgm"));
        assert_eq!(r.models.planners, std::path::Path::new("models/randomised/planner"));
        assert!("models/randomised".parse::<Representation>().unwrap_err().contains("is not NAME=DIR"));
        assert!("a b=x".parse::<Representation>().unwrap_err().contains("letters, digits and '-' only"));
    }
}
