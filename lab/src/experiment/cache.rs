//! Planners an experiment trains, kept by the hash of what determines them — the training
//! configuration, the CGM its workers serve and their sampler — so a rerun only evaluates and
//! an interrupted training resumes.

use anyhow::{Context as _, Result};
use diffvas_common::config::TrainConfig;
use diffvas_learner::checkpoint::{meta_path, read_meta};

use super::{Context, lineup::Planner};
use crate::train::{TrainSystem, train_policy};

/// The trained planner of `cfg` (`<cache>/<hash>/policy`), trained first unless the cache holds
/// it with all its episodes, shown as `name` and planning with the CGM its workers served.
/// Experiments share entries: the ablation's AS run is the zero-shot experiment's every-category
/// run. `label` names it in the log.
pub fn trained(ctx: &Context, label: &str, cfg: &TrainConfig, name: &str) -> Result<Planner> {
    cfg.validate()?;
    let cgm_meta = std::fs::read(ctx.models.cgm.join("cgm.json"))
        .with_context(|| format!("reading {}", ctx.models.cgm.join("cgm.json").display()))?;
    // The actors' count sets their seeds; the version stands for the training code.
    let system = format!("{:?}|actors {}|{}", ctx.sampler, ctx.actors, env!("CARGO_PKG_VERSION"));
    let key = [cfg.to_toml().as_bytes(), &cgm_meta, system.as_bytes()].concat();
    let dir = ctx.cache.join(format!("{:016x}", fnv1a(&key)));
    let policy = dir.join("policy");
    if read_meta(&policy).is_ok_and(|m| m.episodes >= cfg.schedule.total_episodes) {
        tracing::info!(%label, dir = %dir.display(), "trained planner found in the cache");
        return Ok(Planner::at(policy, name, &ctx.models.cgm));
    }
    tracing::info!(%label, dir = %dir.display(), episodes = cfg.schedule.total_episodes, "training a planner");
    let system = TrainSystem {
        actors: ctx.actors,
        workers: 1,
        cgm: &ctx.models.cgm,
        sampler: &ctx.sampler,
        progress_every: std::time::Duration::from_secs_f64(crate::progress::LINE_EVERY_S),
    };
    let resume = meta_path(&policy).exists();
    train_policy(cfg, &dir, &system, resume).with_context(|| format!("training {label} in {}", dir.display()))?;
    Ok(Planner::at(policy, name, &ctx.models.cgm))
}

/// 64-bit FNV-1a: stable across builds and platforms, which `std`'s hasher is not promised to be.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_hash_is_fnv1a_and_tells_configurations_apart() {
        // The reference values of the FNV spec.
        assert_eq!(fnv1a(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a(b"a"), 0xaf63_dc4c_8601_ec8c);
        let mut other = TrainConfig::default();
        other.reward.w_lu = 0.1;
        assert_ne!(fnv1a(TrainConfig::default().to_toml().as_bytes()), fnv1a(other.to_toml().as_bytes()));
    }
}
