//! The learned rungs of the search ladder: what a trained network is run as. Named here because
//! every role agrees on them: the learner records the rung it trains in its checkpoint, the
//! evaluator and `diffvas eval` run a network as its rung (`diffvas_actor::rung` says how each
//! searches).

use serde::{Deserialize, Serialize};

use crate::nn::tcpm::View;

/// A learned rung.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Rung {
    /// PPO planner with the reconstruction features zeroed.
    NoCgm,
    /// PPO planner on the CGM's reconstruction: DiffVAS.
    Diffvas,
    /// No RL: the presence head of a network trained by supervision alone, searched greedily.
    GreedyCgm,
    /// PPO planner given every cell's true latent (a perfect CGM).
    Fullview,
    /// The fullview network on each CGM sample as if it were the scene, distributions averaged.
    Imagined,
}

impl Rung {
    /// Every learned rung, in the ladder's order.
    pub const LEARNED: [Rung; 5] = [Rung::NoCgm, Rung::Diffvas, Rung::GreedyCgm, Rung::Fullview, Rung::Imagined];

    /// Its name in tables, checkpoints and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Rung::NoCgm => "no-cgm",
            Rung::Diffvas => "diffvas",
            Rung::GreedyCgm => "greedy-cgm",
            Rung::Fullview => "fullview",
            Rung::Imagined => "imagined",
        }
    }

    /// The rung a training run makes: its network's view, searched by the presence head when
    /// only the presence loss trains it.
    pub fn trained(view: View, presence_only: bool) -> Rung {
        match (view, presence_only) {
            (View::Cgm, true) => Rung::GreedyCgm,
            (View::Cgm, false) => Rung::Diffvas,
            (View::Revealed, _) => Rung::NoCgm,
            (View::Full, _) => Rung::Fullview,
        }
    }

    /// The rung whose trained network it runs (its own, but `imagined` runs fullview's).
    pub fn network(self) -> Rung {
        if self == Rung::Imagined { Rung::Fullview } else { self }
    }

    /// What its network is shown of the cells not revealed.
    pub fn view(self) -> View {
        match self {
            Rung::NoCgm => View::Revealed,
            Rung::Diffvas | Rung::GreedyCgm => View::Cgm,
            Rung::Fullview | Rung::Imagined => View::Full,
        }
    }

    /// Whether it reads the CGM's samples (their mean and spread, or each one).
    pub fn reads_samples(self) -> bool {
        matches!(self, Rung::Diffvas | Rung::GreedyCgm | Rung::Imagined)
    }
}

impl std::fmt::Display for Rung {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Rung {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Rung::LEARNED.into_iter().find(|r| r.name() == s).ok_or_else(|| {
            let names: Vec<&str> = Rung::LEARNED.iter().map(|r| r.name()).collect();
            format!("{s:?} is no learned rung; they are {}", names.join(", "))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_rung_parses_from_its_name_and_runs_a_network_of_its_view() {
        for r in Rung::LEARNED {
            assert_eq!(r.name().parse::<Rung>(), Ok(r));
            assert_eq!(serde_json::to_string(&r).unwrap(), format!("\"{r}\""));
            assert_eq!(r.network().view(), r.view());
            let trained = r.network();
            assert_eq!(Rung::trained(trained.view(), trained == Rung::GreedyCgm), trained);
        }
        assert!("greedy".parse::<Rung>().unwrap_err().contains("greedy-cgm, fullview"));
        assert_eq!(Rung::Imagined.network(), Rung::Fullview);
    }
}
