//! The evaluator process (`diffvas evaluator`): follows the learner's weights like an actor,
//! and every `schedule.eval_every` versions (and the learner's last one) runs greedy episodes
//! on the val split through the diffusion workers, publishing an [`Evaluation`] that the
//! learner records in its checkpoint and any monitor can read. The learner itself never
//! runs an episode. On start it runs `random` and `prior` on the same val episodes, so that
//! the curve can be read against them.

use std::{
    future::Future,
    sync::{Arc, Mutex},
    time::Instant,
};

use diffvas_common::{
    category::Category,
    config::{EpisodeConfig, ScheduleConfig, TrainConfig},
    keys::Role,
    msg::{Evaluation, RoleStats},
    scene::GriddedScene,
    text::TargetEncoder,
    transport::{Outbox, Session, announce, serve_stats},
    world::Split,
};
use indicatif::ProgressBar;

use crate::{
    baselines::{PriorPolicy, RandomPolicy, SearchPolicy},
    eval::{EvalConfig, LearnedEvalConfig, evaluate, evaluate_learned},
    rung::RungSearch,
    service::{ActorConfig, ActorError, Follower},
};

/// Episodes a val evaluation runs at once.
const CONCURRENT: usize = 16;

/// Whether `version` is due: the learner's last, and with `every > 0` also the first one
/// seen and every `every`-th.
fn due(version: u64, last: bool, every: u64, done: Option<u64>) -> bool {
    done != Some(version) && (last || (every > 0 && (done.is_none() || version.is_multiple_of(every))))
}

/// Evaluates policy versions until `shutdown` resolves; returns the final stats.
pub async fn run(
    session: Session,
    cfg: ActorConfig,
    shutdown: impl Future<Output = ()>,
) -> Result<RoleStats, ActorError> {
    let started = Instant::now();
    let scenes: Vec<_> = cfg.train.scenes(Split::Val)?;
    let s = cfg.train.schedule.clone();
    let categories: Vec<Category> = s.eval_categories.iter().map(|c| Category::new(c)).collect();
    let text = TargetEncoder::new()?.embed_categories(&categories)?;
    let follower = Arc::new(Follower::join(&session, &cfg.keys, &cfg.train).await?);
    let latest = Arc::new(Mutex::new(None::<Evaluation>));
    let _stats = {
        let (latest, id, follower) = (latest.clone(), cfg.id.clone(), follower.clone());
        serve_stats(&session, cfg.keys.stats(Role::Evaluator, &cfg.id)?, move || {
            let mut st = RoleStats::new(Role::Evaluator, &id, started);
            if let Some(e) = latest.lock().expect("evaluation lock").as_ref() {
                st = st.with_ant(&e.categories, &e.ant);
                st.version = e.version;
            }
            follower.refusal_metrics(st)
        })
        .await?
    };
    let out = Outbox::<Evaluation>::declare(&session, &cfg.keys, cfg.keys.evaluations(&cfg.id)?).await?;
    let _token = announce(&session, &cfg.keys, Role::Evaluator, &cfg.id).await?;
    tokio::pin!(shutdown);
    let mut policy = tokio::select! {
        _ = &mut shutdown => return Ok(RoleStats::new(Role::Evaluator, &cfg.id, started)),
        p = follower.ready(&cfg.id) => p.ok_or(ActorError::NoWeights)?,
    };
    let rung = cfg.train.rung();
    let run = LearnedEvalConfig::of(rung.name().into(), RungSearch::of(rung, &cfg.train, false), CONCURRENT);
    log_references(&cfg.train, &scenes, &categories);
    let mut done: Option<u64> = None;
    loop {
        policy.refresh();
        if due(policy.version, policy.last, s.eval_every, done) {
            let mut ant = Vec::new();
            let mut ci = Vec::new();
            for c in &categories {
                let eval = val_config(c, &s, &cfg.train.episodes);
                let hidden = ProgressBar::hidden();
                let one = evaluate_learned(&policy, &follower.client, &scenes, &text, &eval, &run, &hidden);
                let report = tokio::select! {
                    _ = &mut shutdown => return Ok(RoleStats::new(Role::Evaluator, &cfg.id, started)),
                    r = one => r,
                };
                match report {
                    Ok(r) => {
                        ant.push(r.rows[0].ant);
                        ci.push(r.rows[0].ant_ci95);
                    }
                    Err(e) => tracing::warn!(error = %e, version = policy.version, "val evaluation failed"),
                }
            }
            if ant.len() == categories.len() {
                let e = Evaluation {
                    evaluator: cfg.id.clone(),
                    version: policy.version,
                    episodes: policy.episodes,
                    budget: s.eval_budget,
                    episodes_per_category: s.eval_episodes as u32,
                    categories: s.eval_categories.clone(),
                    ant,
                    ant_ci95: ci,
                };
                tracing::info!(
                    version = e.version,
                    episodes = e.episodes,
                    ant = ?e.ant,
                    ci95 = ?e.ant_ci95,
                    "val ANT (B = {})",
                    s.eval_budget
                );
                out.put(&e).await?;
                *latest.lock().expect("evaluation lock") = Some(e);
                done = Some(policy.version);
            }
        }
        tokio::select! {
            _ = &mut shutdown => break,
            arrived = policy.next_arrival() => if arrived.is_none() { break },
        }
    }
    let last = latest.lock().expect("evaluation lock").as_ref().map_or(0, |e| e.version);
    let mut st = follower.refusal_metrics(RoleStats::new(Role::Evaluator, &cfg.id, started));
    st.version = last;
    Ok(st)
}

/// The val episodes of one category, under the training episodes' cost and detector noise.
fn val_config(category: &Category, s: &ScheduleConfig, episodes: &EpisodeConfig) -> EvalConfig {
    EvalConfig {
        targets: vec![category.clone()],
        budgets: vec![s.eval_budget],
        episodes: s.eval_episodes,
        cost: episodes.cost,
        options: episodes.options(),
        seed: 0,
    }
}

/// Logs `random` and `prior` (fitted on the train split) on the val episodes: the references
/// of the val curve.
fn log_references(train: &TrainConfig, scenes: &[GriddedScene], categories: &[Category]) {
    let fit = match train.scenes(Split::Train) {
        Ok(fit) => fit,
        Err(e) => return tracing::warn!("no val references: {e}"),
    };
    let (s, hidden) = (&train.schedule, ProgressBar::hidden());
    for c in categories {
        let eval = val_config(c, s, &train.episodes);
        let mut prior = PriorPolicy::fit(&fit, std::slice::from_ref(c));
        for policy in [&mut RandomPolicy as &mut dyn SearchPolicy, &mut prior] {
            if let Ok(r) = evaluate(policy, scenes, &eval, &hidden) {
                let row = &r.rows[0];
                tracing::info!(category = %c, policy = policy.name(), ant = row.ant, ci95 = row.ant_ci95, "val reference (B = {})", s.eval_budget);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::due;

    #[test]
    fn the_first_every_nth_and_the_last_version_are_due_once() {
        assert!(due(0, false, 5, None));
        assert!(due(3, false, 5, None), "the first version seen");
        assert!(!due(3, false, 5, Some(3)));
        assert!(!due(4, false, 5, Some(3)));
        assert!(due(5, false, 5, Some(3)));
        assert!(due(7, true, 5, Some(5)), "the last version");
        assert!(!due(7, true, 5, Some(7)));
        assert!(!due(0, false, 0, None) && due(9, true, 0, None), "every = 0: only the last");
    }
}
