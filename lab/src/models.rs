//! Where the shipped models are: for each grid they were trained on, a CGM and the planners
//! that plan with it (`models/` for 5 × 5, `models/8x8/` for 8 × 8).

use std::path::{Path, PathBuf};

use diffvas_common::{GridSpec, env::CostModel, rung::Rung};

/// One grid's models: a CGM and the planners that plan with it.
#[derive(Clone, Debug)]
pub struct ModelSet {
    /// Planner checkpoints, one per rung (`<planners>/<rung>`).
    pub planners: PathBuf,
    /// The CGM they plan with.
    pub cgm: PathBuf,
}

impl ModelSet {
    /// The models under `root` (`<root>/planner/<rung>`, `<root>/cgm`).
    pub fn under(root: &Path) -> ModelSet {
        ModelSet { planners: root.join("planner"), cgm: root.join("cgm") }
    }

    /// The shipped models of `grid`: `models/` for 5 × 5, `models/<grid>/` for any other (a
    /// directory that holds nothing gives the baselines only).
    pub fn shipped(grid: GridSpec) -> ModelSet {
        let root = Path::new("models");
        if grid == GridSpec::new(5, 5) { ModelSet::under(root) } else { ModelSet::under(&root.join(grid.to_string())) }
    }
}

/// The shipped checkpoint in `planners` that `rung` runs under `cost`: one trained under
/// Manhattan cost (`<planners>/<network>-manhattan`) where that is the cost and one is there,
/// else `<planners>/<network>` (under Manhattan cost its distribution is routed).
pub fn planner_dir(planners: &Path, rung: Rung, cost: CostModel) -> PathBuf {
    let name = rung.network().name();
    let travel = planners.join(format!("{name}-{cost}"));
    if cost == CostModel::Manhattan && travel.join("learner.json").exists() { travel } else { planners.join(name) }
}
