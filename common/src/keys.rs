//! Every Zenoh key expression diffvas uses, in one place, under a run prefix
//! `diffvas/<run>/…` so that several runs can share one network.
//!
//! | key | what |
//! |---|---|
//! | `diffvas/<run>/recon/<worker>` | a diffusion worker's reconstruction queryable |
//! | `diffvas/<run>/traj/<actor>` | an actor's trajectories (pub/sub) |
//! | `diffvas/<run>/weights` | the learner's policy weights (pub/sub, and a queryable for the newest) |
//! | `diffvas/<run>/eval/<evaluator>` | an evaluator's val-split results (pub/sub) |
//! | `diffvas/<run>/stats/<role>/<id>` | a process's JSON stats queryable |
//! | `diffvas/<run>/alive/<role>/<id>` | a process's liveliness token |

use std::{fmt, sync::Arc};

use crate::auth::RunSecret;

/// The roles of the system.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Role {
    /// Rolls out episodes.
    Actor,
    /// Evaluates policy versions on the val split.
    Evaluator,
    /// Serves reconstructions.
    DiffusionWorker,
    /// Updates the policy.
    Learner,
}

impl Role {
    /// Every role.
    pub const ALL: [Role; 4] = [Role::Actor, Role::Evaluator, Role::DiffusionWorker, Role::Learner];
}

impl fmt::Display for Role {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Role::Actor => "actor",
            Role::Evaluator => "evaluator",
            Role::DiffusionWorker => "diffusion-worker",
            Role::Learner => "learner",
        })
    }
}

/// The instance id a key of `prefix_any`'s form ends with (`…/traj/actor-3` → `actor-3`).
pub fn last_chunk(key: &str) -> &str {
    key.rsplit('/').next().unwrap_or_default()
}

/// A run name or instance id that cannot be one key chunk.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{what} {value:?} must be non-empty and use only letters, digits, '-', '_' and '.'")]
pub struct KeyError {
    what: &'static str,
    value: String,
}

fn chunk(what: &'static str, value: &str) -> Result<String, KeyError> {
    // Zenoh reserves `*`, `$`, `?`, `#` and `/` splits chunks: ids must be plain words.
    let ok = !value.is_empty() && value.chars().all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c));
    if ok { Ok(value.to_string()) } else { Err(KeyError { what, value: value.to_string() }) }
}

/// Key builder for one run, and the run's secret when it has one: every endpoint is declared
/// with the run's `Keys`, so each one signs and verifies with the same secret.
#[derive(Clone, Debug)]
pub struct Keys {
    prefix: String,
    secret: Option<Arc<RunSecret>>,
}

impl Keys {
    /// Keys of run `run`, without a secret (nothing published is signed or verified).
    pub fn new(run: &str) -> Result<Self, KeyError> {
        Ok(Keys { prefix: format!("diffvas/{}", chunk("run name", run)?), secret: None })
    }

    /// The same keys for a run with `secret`: what its endpoints publish is signed with it, and
    /// what they receive must verify ([`crate::auth`]).
    pub fn with_secret(self, secret: Arc<RunSecret>) -> Self {
        Keys { secret: Some(secret), ..self }
    }

    /// The run's secret, if it has one.
    pub fn secret(&self) -> Option<&Arc<RunSecret>> {
        self.secret.as_ref()
    }

    /// The reconstruction queryable of worker `id`.
    pub fn recon(&self, id: &str) -> Result<String, KeyError> {
        Ok(format!("{}/recon/{}", self.prefix, chunk("worker id", id)?))
    }

    /// Every worker's reconstruction queryable.
    pub fn recon_any(&self) -> String {
        format!("{}/recon/*", self.prefix)
    }

    /// Trajectories published by actor `id`.
    pub fn trajectories(&self, id: &str) -> Result<String, KeyError> {
        Ok(format!("{}/traj/{}", self.prefix, chunk("actor id", id)?))
    }

    /// Every actor's trajectories.
    pub fn trajectories_any(&self) -> String {
        format!("{}/traj/*", self.prefix)
    }

    /// Policy weights.
    pub fn weights(&self) -> String {
        format!("{}/weights", self.prefix)
    }

    /// Evaluations published by evaluator `id`.
    pub fn evaluations(&self, id: &str) -> Result<String, KeyError> {
        Ok(format!("{}/eval/{}", self.prefix, chunk("evaluator id", id)?))
    }

    /// Every evaluator's evaluations.
    pub fn evaluations_any(&self) -> String {
        format!("{}/eval/*", self.prefix)
    }

    /// The stats queryable of one process.
    pub fn stats(&self, role: Role, id: &str) -> Result<String, KeyError> {
        Ok(format!("{}/stats/{role}/{}", self.prefix, chunk("instance id", id)?))
    }

    /// The stats of every process of one role.
    pub fn stats_of(&self, role: Role) -> String {
        format!("{}/stats/{role}/*", self.prefix)
    }

    /// Every process's stats.
    pub fn stats_any(&self) -> String {
        format!("{}/stats/**", self.prefix)
    }

    /// The liveliness token of one process.
    pub fn alive(&self, role: Role, id: &str) -> Result<String, KeyError> {
        Ok(format!("{}/alive/{role}/{}", self.prefix, chunk("instance id", id)?))
    }

    /// Liveliness tokens of every process of the run.
    pub fn alive_any(&self) -> String {
        format!("{}/alive/**", self.prefix)
    }

    /// Liveliness tokens of every process of `role`.
    pub fn alive_role(&self, role: Role) -> String {
        format!("{}/alive/{role}/*", self.prefix)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_live_under_the_run_prefix() {
        let k = Keys::new("exp-1").unwrap();
        assert_eq!(k.recon("diffusion-worker-0").unwrap(), "diffvas/exp-1/recon/diffusion-worker-0");
        assert_eq!(k.recon_any(), "diffvas/exp-1/recon/*");
        assert_eq!(k.trajectories("actor-3").unwrap(), "diffvas/exp-1/traj/actor-3");
        assert_eq!(k.trajectories_any(), "diffvas/exp-1/traj/*");
        assert_eq!(k.weights(), "diffvas/exp-1/weights");
        assert_eq!(k.evaluations("evaluator-0").unwrap(), "diffvas/exp-1/eval/evaluator-0");
        assert_eq!(k.evaluations_any(), "diffvas/exp-1/eval/*");
        assert_eq!(k.stats(Role::Evaluator, "evaluator-0").unwrap(), "diffvas/exp-1/stats/evaluator/evaluator-0");
        assert_eq!(k.stats(Role::Learner, "learner-0").unwrap(), "diffvas/exp-1/stats/learner/learner-0");
        assert_eq!(k.stats_any(), "diffvas/exp-1/stats/**");
        assert_eq!(k.stats_of(Role::DiffusionWorker), "diffvas/exp-1/stats/diffusion-worker/*");
        assert_eq!(k.alive(Role::Actor, "actor-0").unwrap(), "diffvas/exp-1/alive/actor/actor-0");
        assert_eq!(k.alive_role(Role::DiffusionWorker), "diffvas/exp-1/alive/diffusion-worker/*");
        assert_eq!(k.alive_any(), "diffvas/exp-1/alive/**");
        assert_ne!(Keys::new("a").unwrap().weights(), Keys::new("b").unwrap().weights());
    }

    #[test]
    fn wildcards_and_separators_are_refused() {
        for bad in ["", "a/b", "run*", "$x", "a b", "q?"] {
            assert!(Keys::new(bad).is_err(), "{bad:?}");
            assert!(Keys::new("ok").unwrap().trajectories(bad).is_err(), "{bad:?}");
        }
    }
}
