//! How each learned rung ([`Rung`]) searches with its network: which head picks the queries,
//! how many CGM samples it reads, whether it plans on each sample. The evaluator, `diffvas
//! eval` and the experiments all run a network through [`RungSearch`], so a rung means the same
//! search everywhere.

use diffvas_common::{config::TrainConfig, rung::Rung};

use crate::planner::{Mode, Route};

/// Samples the `imagined` rung averages over: with 4 (what the other rungs read a mean and a
/// spread from) ship ANT at B = 5 / 7 / 10 was 1.01 / 1.62 / 2.37, with 16 1.09 / 1.66 / 2.46.
pub const IMAGINED_SAMPLES: u8 = 16;

/// How a rung searches.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RungSearch {
    /// The rung.
    pub rung: Rung,
    /// Which head picks, and how.
    pub mode: Mode,
    /// CGM samples per reconstruction.
    pub samples: u8,
    /// Plans on each CGM sample as if it were the scene ([`crate::lockstep::LockstepConfig::imagine`]).
    pub imagine: bool,
    /// Whether its greedy choice is routed under travel cost.
    pub route: Route,
}

impl RungSearch {
    /// How `rung` searches with a network trained by `trained`: greedily by its presence head
    /// (`greedy-cgm`) or by its policy (drawing from it with `sample`), reading the samples it
    /// was trained with (`imagined`: [`IMAGINED_SAMPLES`]).
    pub fn of(rung: Rung, trained: &TrainConfig, sample: bool) -> RungSearch {
        let mode = match (rung, sample) {
            (Rung::GreedyCgm, _) => Mode::Presence,
            (_, true) => Mode::Sample,
            (_, false) => Mode::Greedy,
        };
        let samples = if rung == Rung::Imagined { IMAGINED_SAMPLES } else { trained.recon_samples() };
        RungSearch { rung, mode, samples, imagine: rung == Rung::Imagined, route: Route::Always }
    }

    /// The same search by the presence head refitted to each episode's outcomes (test-time
    /// adaptation).
    pub fn adapted(self) -> RungSearch {
        RungSearch { mode: Mode::Adaptive, ..self }
    }
}

#[cfg(test)]
mod tests {
    use diffvas_common::nn::tcpm::View;

    use super::*;

    #[test]
    fn greedy_cgm_searches_by_presence_and_imagined_plans_on_sixteen_samples() {
        let mut train = TrainConfig::default();
        let diffvas = RungSearch::of(Rung::Diffvas, &train, false);
        assert_eq!((diffvas.mode, diffvas.samples, diffvas.imagine), (Mode::Greedy, 4, false));
        assert_eq!(RungSearch::of(Rung::Diffvas, &train, true).mode, Mode::Sample);
        assert_eq!(RungSearch::of(Rung::GreedyCgm, &train, true).mode, Mode::Presence);
        train.model.view = View::Full;
        let imagined = RungSearch::of(Rung::Imagined, &train, false);
        assert_eq!((imagined.samples, imagined.imagine), (IMAGINED_SAMPLES, true));
        assert_eq!(RungSearch::of(Rung::Fullview, &train, false).samples, 1, "exact latents: one sample");
        assert_eq!(diffvas.adapted().mode, Mode::Adaptive);
    }
}
