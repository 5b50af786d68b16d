//! The policy an actor acts with: fixed (evaluation) or following the learner's weights
//! (training). Each arrival, in order, is checked before it replaces the network in use: its version must
//! be newer and inside the window of what this actor knows, its network must fit this actor's
//! grid and text width (and, once one is adopted, be the same network), and its weights must
//! be finite. A refused arrival is counted and logged; the actor carries on with what it had.

use std::sync::Arc;

use burn::prelude::Device;
use diffvas_common::{
    msg::{
        PolicyWeights,
        validate::{self, Refusal, Validated},
        weights::PolicyShape,
    },
    nn::tcpm::{Tcpm, TcpmConfig},
    transport::Refusals,
};
use tokio::sync::mpsc::error::TryRecvError;

pub use diffvas_common::transport::WeightsFeed;

/// A policy network and its version.
pub struct CurrentPolicy {
    /// Version of the weights in use.
    pub version: u64,
    /// Episodes the learner had learned from at that version.
    pub episodes: u64,
    /// Whether the learner said no newer version will follow.
    pub last: bool,
    /// The network.
    pub model: Tcpm,
    /// Its hyper-parameters.
    pub config: TcpmConfig,
    feed: Option<(WeightsFeed, PolicyShape)>,
    /// Arrivals refused so far.
    pub refusals: Arc<Refusals>,
    device: Device,
}

impl CurrentPolicy {
    /// A policy that never changes.
    pub fn fixed(model: Tcpm, config: TcpmConfig, version: u64, device: &Device) -> Self {
        CurrentPolicy {
            version,
            episodes: 0,
            last: false,
            model,
            config,
            feed: None,
            refusals: Arc::default(),
            device: device.clone(),
        }
    }

    /// Waits for the first weights on `feed` that fit `shape`, then follows it, counting
    /// refused arrivals in `refusals`; `None` if the feed closes first.
    pub async fn following(
        mut feed: WeightsFeed,
        shape: PolicyShape,
        refusals: Arc<Refusals>,
        device: &Device,
    ) -> Option<Self> {
        loop {
            let w = feed.recv().await?;
            match adopt(w, None, &shape, device) {
                Ok((w, config, model)) => {
                    let shape = PolicyShape { adopted: Some(config.clone()), ..shape };
                    let mut policy = CurrentPolicy {
                        version: w.version,
                        episodes: w.episodes,
                        last: w.last,
                        model,
                        config,
                        feed: Some((feed, shape)),
                        refusals,
                        device: device.clone(),
                    };
                    // Later arrivals already queued are checked at once.
                    policy.refresh();
                    return Some(policy);
                }
                Err(e) => refusals.refuse("weights", "PolicyWeights", &e),
            }
        }
    }

    /// The device the network runs on.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// The CGM latent width this network reads.
    pub fn latent_dim(&self) -> usize {
        self.config.latent_dim().expect("adopted networks have a latent width")
    }

    /// Checks every arrival queued since the last call, in order, adopting each newer one that
    /// fits; returns whether the policy changed.
    pub fn refresh(&mut self) -> bool {
        let mut changed = false;
        loop {
            let Some((feed, _)) = &mut self.feed else { return changed };
            match feed.try_recv() {
                Ok(w) => changed |= self.consider(w),
                Err(TryRecvError::Empty | TryRecvError::Disconnected) => return changed,
            }
        }
    }

    /// Waits for the next arrival and checks it and any queued behind it; returns whether the
    /// policy changed, or `None` once the feed has closed (or for a fixed policy).
    pub async fn next_arrival(&mut self) -> Option<bool> {
        let (feed, _) = self.feed.as_mut()?;
        let w = feed.recv().await?;
        let changed = self.consider(w);
        Some(self.refresh() || changed)
    }

    fn consider(&mut self, w: Arc<PolicyWeights>) -> bool {
        let Some((_, shape)) = &self.feed else { return false };
        if w.version == self.version && w.last && !self.last {
            // The learner finished at the version in use: nothing to load, only the flag.
            self.last = true;
            return true;
        }
        if w.version <= self.version {
            return false;
        }
        match adopt(w, Some(self.version), shape, &self.device) {
            Ok((w, config, model)) => {
                (self.config, self.model) = (config, model);
                (self.version, self.episodes, self.last) = (w.version, w.episodes, w.last);
                true
            }
            Err(e) => {
                self.refusals.refuse("weights", "PolicyWeights", &e);
                false
            }
        }
    }
}

/// The network of `w`, checked against the newest version held and the receiver's shape.
fn adopt(
    w: Arc<PolicyWeights>,
    newest: Option<u64>,
    shape: &PolicyShape,
    device: &Device,
) -> Result<(Validated<PolicyWeights>, TcpmConfig, Tcpm), Refusal> {
    let w = validate::weights(Arc::unwrap_or_clone(w), newest)?;
    let (config, model) = w.to_model(shape, device)?;
    Ok((w, config, model))
}

#[cfg(test)]
mod tests {
    use burn::module::{Module, ModuleMapper, Param};
    use burn::prelude::*;
    use diffvas_common::{GridSpec, msg::validate::MAX_VERSION_JUMP, nn::device, record::module_bytes};

    use super::*;
    use crate::test_support::tiny_config;

    const GRID: GridSpec = GridSpec::new(3, 3);

    fn weights(version: u64, config: &TcpmConfig, seed: u64) -> (PolicyWeights, Tcpm) {
        let dev = device::cpu();
        dev.seed(seed);
        let model = config.init(&dev);
        (PolicyWeights::from_model(version, 10 * version, false, config, &model), model)
    }

    struct Nan;
    impl ModuleMapper for Nan {
        fn map_float<const D: usize>(&mut self, p: Param<Tensor<D>>) -> Param<Tensor<D>> {
            p.map(|t| t.mul_scalar(f32::NAN))
        }
    }

    #[tokio::test(flavor = "multi_thread")]
    async fn newer_fitting_weights_are_adopted_and_everything_else_refused() {
        let cfg = tiny_config(GRID, 3);
        let shape = PolicyShape { cells: GRID.cells(), text_dim: 3, adopted: None };
        let (tx, feed) = tokio::sync::mpsc::channel::<Arc<PolicyWeights>>(16);
        let send = |w: PolicyWeights| tx.try_send(Arc::new(w)).unwrap();
        let refusals = Arc::<Refusals>::default();

        // Before anything fits, misfits are refused and the wait goes on.
        send(weights(1, &tiny_config(GridSpec::new(2, 2), 3), 1).0);
        let first = weights(2, &cfg, 2);
        send(first.0.clone());
        let waiting_refusals = refusals.clone();
        let waiting =
            tokio::spawn(async move { CurrentPolicy::following(feed, shape, waiting_refusals, &device::cpu()).await });
        let mut policy =
            tokio::time::timeout(std::time::Duration::from_secs(30), waiting).await.unwrap().unwrap().unwrap();
        assert_eq!((policy.version, policy.episodes), (2, 20));
        assert_eq!(module_bytes(&policy.model), module_bytes(&first.1), "the adopted network is the one sent");
        assert_eq!(refusals.total(), 1, "the other grid's network was refused");
        let refused_before = refusals.total();

        let mut refuse = |w: PolicyWeights, what: &str| {
            send(w);
            assert!(!policy.refresh(), "{what} was adopted");
            assert_eq!(policy.version, 2, "{what} changed the version");
        };
        refuse(weights(1, &cfg, 3).0, "an older version");
        refuse(weights(2, &cfg, 3).0, "the same version");
        let (mut nan, model) = weights(3, &cfg, 4);
        nan.record = module_bytes(&model.map(&mut Nan));
        refuse(nan, "NaN weights");
        refuse(weights(4, &cfg.clone().with_d_model(8), 5).0, "another network shape");
        refuse(weights(5, &tiny_config(GRID, 4), 5).0, "another text width");
        let (mut garbled, _) = weights(6, &cfg, 6);
        garbled.record.truncate(garbled.record.len() / 2);
        refuse(garbled, "a truncated record");
        refuse(weights(3 + MAX_VERSION_JUMP, &cfg, 7).0, "a version far beyond any seen");
        assert_eq!(policy.refusals.total() - refused_before, 5, "NaN, shape, text, truncation, version");
        // A hostile arrival right after the learner's does not hide it: each is checked in order.
        send(weights(3, &cfg, 9).0);
        let (mut late_nan, model) = weights(4, &cfg, 9);
        late_nan.record = module_bytes(&model.map(&mut Nan));
        send(late_nan);
        assert!(policy.refresh());
        assert_eq!(policy.version, 3);

        // The real learner's next version is still adopted, bit for bit.
        let next = weights(5, &cfg, 8);
        send(next.0);
        assert!(policy.refresh());
        assert_eq!(policy.version, 5);
        assert_eq!(module_bytes(&policy.model), module_bytes(&next.1));
    }
}
