//! The whole system in one process (Sample Factory's serial mode, SEED RL's local mode): the
//! same role code as `diffvas train` starts, each role on its own Zenoh session over loopback
//! (explicit endpoints, multicast off), driven as tokio tasks. Tiny models, seconds per test.
//!
//! - a run trains: the version rises, every actor contributes and adopts trained weights,
//!   evaluations reach the checkpoint; hostile trajectories published into the run are refused
//!   and counted, and the checkpoint stays finite;
//! - a run on another grid than 5 × 5 (`[episodes] grid`) trains a network for its cells;
//! - a run under travel cost with routed rollouts (`[episodes] route_sharpness`) trains on
//!   routed steps, every one of them fitting the learner;
//! - an actor served by a worker whose CGM has another latent width, and offered weights of
//!   another network or with NaNs, keeps running on what it has and reports the refusals;
//! - a follower busy while many versions are published still gets the last one.

mod support;

use std::time::Duration;

use diffvas_actor::evaluator;
use diffvas_common::{
    GridSpec,
    auth::RunSecret,
    config::TrainConfig,
    env::CostModel,
    keys::{Keys, Role},
    msg::{PolicyWeights, Stamp, Trajectory, TrajectoryStep, encode},
    nn::device,
    transport::{Session, alive, query_stats},
};
use diffvas_learner::checkpoint::load_policy;
use support::{
    T, actor_config, matched_publisher, peer, spawn, stamp, start_actor, start_learner, start_worker, tiny_train,
};
use tokio::time::timeout;

/// Trajectories no learner may train on, each from the rogue's own key.
fn hostile_trajectories() -> Vec<Trajectory> {
    let step = TrajectoryStep {
        inputs: vec![0.0; 25 * 25], // 5×5 cells × feature_width(8, false)
        legal: vec![true; 25],
        action: 3,
        log_prob: -1.0,
        value: 0.0,
        reward: 1.0,
        done: true,
        routed: None,
    };
    let good = Trajectory {
        actor: "rogue".into(),
        policy_version: 0,
        targets: vec!["ship".into()],
        target_embedding: vec![0.1; 384],
        budget: 3,
        found: 1,
        target_cells: vec![false; 25],
        steps: vec![step.clone()],
    };
    vec![
        Trajectory { steps: vec![], ..good.clone() },
        Trajectory { steps: vec![TrajectoryStep { reward: f32::NAN, ..step.clone() }], ..good.clone() },
        Trajectory { policy_version: 1 << 40, ..good.clone() },
        Trajectory { steps: vec![TrajectoryStep { inputs: vec![0.0; 7], ..step.clone() }], ..good.clone() },
        Trajectory { actor: "actor-0".into(), ..good },
    ]
}

/// Publishes `payloads` with the given stamps (`None`: no attachment) once someone listens.
async fn publish_when_matched(session: &Session, key: String, payloads: Vec<(Vec<u8>, Option<Vec<u8>>)>) {
    let publisher = matched_publisher(session, key).await;
    for (p, stamp) in payloads {
        match stamp {
            Some(a) => publisher.put(p).attachment(a).await.unwrap(),
            None => publisher.put(p).await.unwrap(),
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_run_trains_in_process_and_refuses_hostile_trajectories() {
    let dir = tempfile::tempdir().unwrap();
    let keys = Keys::new("in-process").unwrap();
    let train = tiny_train(200);
    let (learner, hub) = start_learner(&keys, &train, dir.path()).await;

    // Hostile trajectories first, so that the learner is still training when they arrive.
    let rogue = peer(&hub).await;
    let mut payloads: Vec<Vec<u8>> = hostile_trajectories().iter().map(encode).collect();
    payloads.push(b"not a frame".to_vec());
    let n = payloads.len() as u64;
    let mut stamped: Vec<_> = payloads.into_iter().zip(0..).map(|(p, i)| (p, Some(stamp(i)))).collect();
    // A replay of the last one, and one without a stamp.
    stamped.push((stamped[0].0.clone(), Some(stamp(n - 1))));
    stamped.push((stamped[0].0.clone(), None));
    publish_when_matched(&rogue, keys.trajectories("rogue").unwrap(), stamped).await;

    let worker = start_worker(&keys, &hub, GridSpec::new(5, 5), 8).await;
    // The evaluator first: the learner waits for its verdict on the last version only when
    // one is there, and tiny runs finish in a second.
    let ecfg = actor_config(&keys, &train, "evaluator-0", 9);
    let eval = spawn(peer(&hub).await, |s, stop| evaluator::run(s, ecfg, async move { drop(stop.await) }));
    timeout(T, async {
        while alive(&rogue, &keys, Role::Evaluator).await.unwrap().is_empty() {
            tokio::task::yield_now().await;
        }
    })
    .await
    .expect("the evaluator announces itself");
    let mut actors = Vec::new();
    for i in 0..2 {
        actors.push(start_actor(&keys, &train, &hub, &format!("actor-{i}"), i).await);
    }

    let stats = timeout(T, learner.done).await.expect("training finishes").unwrap();
    let meta = diffvas_learner::checkpoint::read_meta(dir.path()).unwrap();
    assert!(meta.episodes >= 200 && meta.version >= 2, "{} episodes, version {}", meta.episodes, meta.version);
    assert_eq!(stats.version, meta.version);
    assert_eq!(stats.get("intake/refused"), 8.0, "five misfits, an undecodable frame, a replay, no stamp: {stats:?}");
    assert_eq!(stats.get("intake/gaps"), 0.0, "nothing lost on loopback: {stats:?}");
    for i in 0..2 {
        assert!(stats.get(&format!("intake/episodes/actor-{i}")) > 0.0, "actor-{i} contributed: {stats:?}");
    }
    let evaluated: Vec<u64> = meta.history.iter().map(|p| p.version).collect();
    assert!(evaluated.len() >= 2 && evaluated.last() == Some(&meta.version), "evaluated {evaluated:?}");
    // Nothing hostile reached the weights.
    let (model, _) = load_policy(dir.path(), &device::cpu()).unwrap();
    assert_eq!(diffvas_common::record::first_non_finite(&model), None);

    let listing = timeout(T, query_stats(&rogue, &keys.stats_any(), Duration::from_secs(5))).await.unwrap().unwrap();
    let roles: Vec<&str> = listing.iter().map(|s| s.role.as_str()).collect();
    assert!(
        roles.contains(&"actor") && roles.contains(&"diffusion-worker") && roles.contains(&"evaluator"),
        "{roles:?}"
    );
    for a in actors {
        let s = a.stop().await;
        assert!(s.version >= 1, "{} ended on version {}", s.id, s.version);
        assert_eq!(s.get("weights/refused"), 0.0);
    }
    assert_eq!(eval.stop().await.version, meta.version);
    assert!(worker.stop().await.get("recon/served") > 0.0);
    rogue.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_run_on_a_six_by_four_grid_trains_a_network_for_its_cells() {
    let dir = tempfile::tempdir().unwrap();
    let keys = Keys::new("grid-6x4").unwrap();
    let grid = GridSpec::new(6, 4);
    let mut train = tiny_train(40);
    train.episodes.grid = grid;
    train.episodes.budget_max = 8;
    train.schedule.eval_every = 0;
    train.validate().unwrap();
    let (learner, hub) = start_learner(&keys, &train, dir.path()).await;
    let worker = start_worker(&keys, &hub, grid, 8).await;
    let actor = start_actor(&keys, &train, &hub, "actor-0", 0).await;

    let stats = timeout(T, learner.done).await.expect("training finishes").unwrap();
    assert_eq!(stats.get("intake/refused"), 0.0, "every 6 × 4 trajectory fits the learner: {stats:?}");
    let meta = diffvas_learner::checkpoint::read_meta(dir.path()).unwrap();
    assert!(meta.episodes >= 40 && meta.version >= 1, "{} episodes, version {}", meta.episodes, meta.version);
    assert_eq!(meta.model.cells, 24);
    assert_eq!(meta.train.episodes.grid, grid, "the checkpoint says which grid it plans on");
    let a = actor.stop().await;
    assert_eq!(a.get("recon/refused"), 0.0, "the worker's 6 × 4 reconstructions fit the actor: {a:?}");
    assert!(worker.stop().await.get("recon/served") > 0.0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_run_with_routed_rollouts_trains_on_the_routes_its_actor_drew_by() {
    let dir = tempfile::tempdir().unwrap();
    let keys = Keys::new("routed").unwrap();
    let mut train = tiny_train(40);
    train.episodes.cost = CostModel::Manhattan;
    train.episodes.route_sharpness = 8.0;
    train.schedule.eval_every = 0;
    train.validate().unwrap();
    let (learner, hub) = start_learner(&keys, &train, dir.path()).await;
    let worker = start_worker(&keys, &hub, GridSpec::new(5, 5), 8).await;
    let actor = start_actor(&keys, &train, &hub, "actor-0", 0).await;

    let stats = timeout(T, learner.done).await.expect("training finishes").unwrap();
    assert_eq!(stats.get("intake/refused"), 0.0, "every routed trajectory fits the learner: {stats:?}");
    assert_eq!(stats.get("charts/routed_fraction"), 1.0, "every step was drawn by routes: {stats:?}");
    let meta = diffvas_learner::checkpoint::read_meta(dir.path()).unwrap();
    assert!(meta.episodes >= 40 && meta.version >= 1, "{} episodes, version {}", meta.episodes, meta.version);
    actor.stop().await;
    worker.stop().await;
}

/// Weights a rogue publishes: a network for another grid, and the right network with NaNs.
fn hostile_weights(train: &TrainConfig) -> Vec<Vec<u8>> {
    use burn::module::{Module, ModuleMapper, Param};
    struct Nan;
    impl ModuleMapper for Nan {
        fn map_float<const D: usize>(&mut self, p: Param<burn::Tensor<D>>) -> Param<burn::Tensor<D>> {
            p.map(|t| t.mul_scalar(f32::NAN))
        }
    }
    let dev = device::cpu();
    let right = train.tcpm(25, 8, 384);
    let other_grid = train.tcpm(9, 8, 384);
    let nan = right.init(&dev).map(&mut Nan);
    vec![
        encode(&PolicyWeights::from_model(1, 0, false, &other_grid, &other_grid.init(&dev))),
        encode(&PolicyWeights::from_model(2, 0, false, &right, &nan)),
    ]
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn an_actor_served_by_a_foreign_cgm_keeps_running_and_reports_refusals() {
    let dir = tempfile::tempdir().unwrap();
    let keys = Keys::new("foreign-cgm").unwrap();
    let train = tiny_train(1_000_000);
    let (learner, hub) = start_learner(&keys, &train, dir.path()).await;
    // This worker's CGM has latents of width 4; the policy reads width 8.
    let worker = start_worker(&keys, &hub, GridSpec::new(5, 5), 4).await;
    let actor = start_actor(&keys, &train, &hub, "actor-0", 0).await;
    let watcher = peer(&hub).await;
    let key = keys.stats(Role::Actor, "actor-0").unwrap();
    let rogue = watcher.declare_publisher(keys.weights()).await.unwrap();
    let mut seq = 0;
    let refused = timeout(T, async {
        loop {
            // Offered again and again: the learner's own publication may land in between.
            for w in hostile_weights(&train) {
                seq += 1;
                rogue.put(w).attachment(stamp(seq)).await.unwrap();
            }
            let s = query_stats(&watcher, &key, Duration::from_secs(2)).await.unwrap();
            if let Some(s) = s.first()
                && s.get("recon/refused") >= 2.0
                && s.get("weights/refused") >= 2.0
            {
                return s.clone();
            }
        }
    })
    .await
    .expect("the actor reports the refusals");
    assert!(refused.get("recon/failures") >= 1.0 && refused.get("charts/episodes") == 0.0, "{refused:?}");
    assert_eq!(refused.version, 0, "the actor kept the learner's weights");
    assert!(!actor.done.is_finished(), "the actor keeps running");
    let a = actor.stop().await;
    assert_eq!(a.get("charts/episodes"), 0.0);
    assert!(worker.stop().await.get("recon/rejected") >= 2.0);
    learner.stop().await;
    drop(rogue);
    watcher.close().await.unwrap();
}

/// The peer mesh `diffvas train` runs, with its run secret: weights of the real network at a
/// plausible newer version, validly stamped but not signed, never reach the actor (without
/// the secret it would adopt them, and the learner would then refuse its every trajectory as
/// "never published"); the same message signed with the run's secret is adopted — the check
/// can fail.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn in_a_run_with_a_secret_unsigned_weights_never_reach_the_actor() {
    let dir = tempfile::tempdir().unwrap();
    let secret = std::sync::Arc::new(RunSecret::generate());
    let keys = Keys::new("signed").unwrap().with_secret(secret.clone());
    let train = tiny_train(1_000_000);
    let (learner, hub) = start_learner(&keys, &train, dir.path()).await;
    let worker = start_worker(&keys, &hub, GridSpec::new(5, 5), 8).await;
    let actor = start_actor(&keys, &train, &hub, "actor-0", 0).await;
    let watcher = peer(&hub).await;
    let (actor_key, learner_key) =
        (keys.stats(Role::Actor, "actor-0").unwrap(), keys.stats(Role::Learner, "learner-0").unwrap());
    let net = train.tcpm(25, 8, 384);
    let forged = encode(&PolicyWeights::from_model(1000, 0, false, &net, &net.init(&device::cpu())));
    let rogue = matched_publisher(&watcher, keys.weights()).await;
    let one = |key: String| {
        let watcher = watcher.clone();
        async move { query_stats(&watcher, &key, Duration::from_secs(2)).await.unwrap().into_iter().next() }
    };
    let mut seq = 0;
    let (a, l) = timeout(T, async {
        loop {
            seq += 1;
            rogue.put(forged.clone()).attachment(stamp(seq)).await.unwrap();
            if let (Some(a), Some(l)) = (one(actor_key.clone()).await, one(learner_key.clone()).await)
                && a.get("weights/refused") >= 5.0
                && l.version >= 2
                && l.get("intake/episodes/actor-0") > 0.0
            {
                return (a, l);
            }
        }
    })
    .await
    .expect("the actor refuses the unsigned weights while training goes on");
    assert!(a.version < 1000 && a.version <= l.version, "the actor holds the learner's version: {a:?}");
    assert_eq!(l.get("intake/refused"), 0.0, "the learner accepts the actor's trajectories: {l:?}");

    // Signed with the run's secret, the same weights are adopted.
    timeout(T, async {
        loop {
            seq += 1;
            let unsigned = Stamp { incarnation: 0xbad, seq, tag: None };
            let signed = Stamp { tag: Some(secret.tag(&keys.weights(), &unsigned, &forged)), ..unsigned };
            rogue.put(forged.clone()).attachment(encode(&signed)).await.unwrap();
            if one(actor_key.clone()).await.is_some_and(|a| a.version == 1000) {
                return;
            }
        }
    })
    .await
    .expect("signed weights are adopted");
    drop(rogue);
    actor.stop().await;
    worker.stop().await;
    learner.stop().await;
    watcher.close().await.unwrap();
}

/// A follower busy for a long round (an evaluator evaluating) while more versions are published
/// than its feed and ring hold together still gets the learner's last one: the oldest give way.
/// Before, the feed dropped the newest arrivals when full, the last among them, and the
/// evaluator never evaluated the last version (the learner waited out its timeout).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_last_version_reaches_a_follower_that_was_busy_while_many_were_published() {
    use diffvas_common::transport::{Endpoints, WeightsIn, listening_locators, open};
    // A minute: the whole exchange takes well under a second.
    timeout(Duration::from_secs(60), async {
        let keys = Keys::new("busy-follower").unwrap();
        let learner = open(&Endpoints::loopback_listener()).await.unwrap();
        let follower = peer(&listening_locators(&learner).await).await;
        let (weights_in, mut feed) = WeightsIn::follow(&follower, &keys, Duration::from_millis(5)).await.unwrap();
        let publisher = matched_publisher(&learner, keys.weights()).await;
        let weights = |version: u64, last: bool| {
            encode(&PolicyWeights { version, episodes: version, last, model: String::new(), record: Vec::new() })
        };
        const PUBLISHED: u64 = 40;
        // Each version is followed by something refused: the follower judges arrivals in order,
        // so once it has refused that, the version before it has been offered to the feed —
        // which fills after 16, as an evaluator's does while it evaluates. Only then does the
        // follower look.
        for v in 1..=PUBLISHED {
            publisher.put(weights(v, v == PUBLISHED)).attachment(stamp(2 * v)).await.unwrap();
            publisher.put(b"not weights".to_vec()).attachment(stamp(2 * v + 1)).await.unwrap();
            while weights_in.refusals.total() < v {
                tokio::task::yield_now().await;
            }
        }
        let mut seen = Vec::new();
        loop {
            let w = feed.recv().await.expect("the feed stays open");
            seen.push(w.version);
            if w.last {
                break;
            }
        }
        assert_eq!(seen.last(), Some(&PUBLISHED), "{seen:?}");
        assert!(seen.windows(2).all(|p| p[0] < p[1]), "in order: {seen:?}");
    })
    .await
    .expect("the last version arrives");
}
