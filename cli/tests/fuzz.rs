//! Hostile traffic against a training run (in process, loopback Zenoh): a rogue session sends
//! over 10,000 malformed, truncated, bit-flipped, wrong-version, unstamped, replayed,
//! oversized (64 MiB) and well-formed-but-poisonous messages to every key the run subscribes
//! to or queries (trajectories, weights, evaluations, reconstruction, stats), seeded so a
//! failure replays. Nothing panics, every trajectory the rogue sends is refused or dropped
//! and counted (exactly), every reconstruction query is answered with a refusal (exactly),
//! the actor adopts nothing hostile, training goes on, the checkpoint stays finite and the
//! process's peak memory stays bounded.

mod support;

use std::time::Duration;

use diffvas_common::{
    GridSpec,
    keys::{Keys, Role},
    msg::{
        Evaluation, Message, ObservedPatch, PolicyWeights, ReconRequest, RoleStats, Trajectory, TrajectoryStep, encode,
    },
    nn::device,
    record::first_non_finite,
    transport::{Session, query_stats},
};
use diffvas_learner::checkpoint::load_policy;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use support::{T, matched_publisher, peer, stamp, start_actor, start_learner, start_worker, tiny_train};
use tokio::time::{sleep, timeout};
use zenoh::bytes::ZBytes;

/// Rogue trajectory senders (keys `…/traj/rogue-K`).
const ROGUES: usize = 50;
const TRAJECTORIES: usize = 4_000;
const WEIGHTS: usize = 2_500;
const EVALUATIONS: usize = 1_500;
const RECON_QUERIES: usize = 2_000;
const STATS_QUERIES: usize = 200;
/// Peak resident memory the whole run (learner, worker, actor, rogue) may reach.
const MAX_PEAK_RSS_MIB: u64 = 4096;

/// A malformed variant of `valid`: random bytes, a truncation, a flipped byte, or a foreign
/// schema version. (Bases are wrong in at least two ways, so one flipped byte cannot make a
/// valid message.)
fn mangle(valid: &[u8], rng: &mut ChaCha8Rng) -> Vec<u8> {
    match rng.random_range(0..4) {
        0 => (0..rng.random_range(0..300)).map(|_| rng.random()).collect(),
        1 => valid[..rng.random_range(0..valid.len())].to_vec(),
        2 => {
            let mut v = valid.to_vec();
            let i = rng.random_range(0..v.len());
            v[i] ^= rng.random_range(1..=255u8);
            v
        }
        _ => {
            let mut v = valid.to_vec();
            v[3] = v[3].wrapping_add(1); // the schema version's low byte
            v
        }
    }
}

fn step(done: bool) -> TrajectoryStep {
    TrajectoryStep {
        inputs: vec![0.1; 25 * 25],
        legal: vec![true; 25],
        action: 3,
        log_prob: -1.0,
        value: 0.0,
        reward: 1.0,
        done,
        routed: None,
    }
}

/// Trajectories that claim another actor's name (every decodable mangling stays refused),
/// and from their own name poisonous ones: non-finite, empty, absurd version, wrong widths.
fn hostile_trajectory(i: usize, sender: &str, rng: &mut ChaCha8Rng) -> Vec<u8> {
    let base = Trajectory {
        actor: "actor-0".into(),
        policy_version: 0,
        targets: vec!["ship".into()],
        target_embedding: vec![0.1; 384],
        budget: 3,
        found: 1,
        target_cells: vec![false; 25],
        steps: vec![step(false), step(true)],
    };
    let own = Trajectory { actor: sender.into(), ..base.clone() };
    match i % 8 {
        0 => encode(&Trajectory { steps: vec![TrajectoryStep { reward: f32::NAN, ..step(true) }], ..own }),
        1 => encode(&Trajectory { steps: vec![], ..own }),
        2 => encode(&Trajectory { policy_version: u64::MAX, ..own }),
        3 => encode(&Trajectory { steps: vec![TrajectoryStep { inputs: vec![1e30; 25 * 25], ..step(true) }], ..own }),
        4 => encode(&Trajectory { target_embedding: vec![f32::INFINITY; 384], ..own }),
        _ => mangle(&encode(&base), rng),
    }
}

/// Evaluations no learner may record: versions never published, non-finite or impossible
/// ANTs, mismatched lengths, and their manglings.
fn hostile_evaluation(i: usize, rng: &mut ChaCha8Rng) -> Vec<u8> {
    let base = Evaluation {
        evaluator: "rogue-eval".into(),
        version: 1 << 50,
        episodes: 0,
        budget: 5,
        episodes_per_category: 2,
        categories: vec!["ship".into()],
        ant: vec![1.0],
        ant_ci95: vec![],
    };
    match i % 4 {
        0 => encode(&Evaluation { version: 0, ant: vec![f64::NAN], ant_ci95: vec![0.1], ..base }),
        1 => encode(&Evaluation { version: 0, ant: vec![99.0], ant_ci95: vec![0.1], ..base }),
        2 => encode(&Evaluation { version: 0, ..base }),
        _ => mangle(&encode(&base), rng),
    }
}

/// Requests no worker can serve: another grid, latent width and sample count at once; and
/// their manglings.
fn hostile_request(i: usize, rng: &mut ChaCha8Rng) -> Vec<u8> {
    let base = ReconRequest {
        request_id: i as u64,
        grid: GridSpec::new(9, 9),
        cell_px: 16,
        observed: vec![ObservedPatch { cell: 80, rgb: vec![7; 16 * 16 * 3] }],
        samples: 0,
        decode: true,
        return_samples: false,
        latent_dim: 3,
        seed: i as u64,
    };
    if i.is_multiple_of(2) { encode(&base) } else { mangle(&encode(&base), rng) }
}

fn oversized(m: usize) -> Vec<u8> {
    vec![0xAB; m + 1]
}

/// `id`'s stats, asked until it answers (a session that just joined may not see it yet).
async fn stats_of(session: &Session, keys: &Keys, role: Role, id: &str) -> RoleStats {
    let key = keys.stats(role, id).unwrap();
    timeout(T, async {
        loop {
            if let Some(s) = query_stats(session, &key, Duration::from_secs(2)).await.unwrap().pop() {
                return s;
            }
            sleep(Duration::from_millis(50)).await;
        }
    })
    .await
    .unwrap_or_else(|_| panic!("{id} answers stats"))
}

/// What the learner counted against the rogue trajectory senders.
/// Evaluations the learner refused from the rogue, and those its inbox dropped unread.
fn examined_or_counted(learner: &RoleStats) -> f64 {
    learner.get("intake/refused/rogue-eval") + learner.get("evaluations/unread")
}

fn counted_against_rogues(learner: &RoleStats) -> f64 {
    learner
        .metrics
        .iter()
        .filter(|(k, _)| k.starts_with("intake/refused/rogue-") || k.starts_with("intake/dropped_full/rogue-"))
        .filter(|(k, _)| !k.ends_with("rogue-eval"))
        .map(|(_, v)| v)
        .sum()
}

fn peak_rss_mib() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    let line = status.lines().find(|l| l.starts_with("VmHWM:")).unwrap();
    line.split_whitespace().nth(1).unwrap().parse::<u64>().unwrap() / 1024
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn ten_thousand_hostile_messages_are_refused_and_counted_while_training_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    let keys = Keys::new("fuzz").unwrap();
    let train = tiny_train(1_000_000);
    let (learner, hub) = start_learner(&keys, &train, dir.path()).await;
    let worker = start_worker(&keys, &hub, GridSpec::new(5, 5), 8).await;
    let actor = start_actor(&keys, &train, &hub, "actor-0", 0).await;
    let rogue = peer(&hub).await;
    let mut rng = ChaCha8Rng::seed_from_u64(0xF022);
    let learner_version = async |s: &Session| stats_of(s, &keys, Role::Learner, "learner-0").await.version;
    timeout(T, async {
        while learner_version(&rogue).await < 1 {
            sleep(Duration::from_millis(50)).await;
        }
    })
    .await
    .expect("training starts");

    // Trajectories: most stamped in order (so their content is judged), some unstamped, some
    // with a mangled stamp, some replayed; one oversized.
    let mut publishers = Vec::new();
    for k in 0..ROGUES {
        let key = keys.trajectories(&format!("rogue-{k}")).unwrap();
        publishers.push(matched_publisher(&rogue, key).await);
    }
    let mut seq = vec![0u64; ROGUES];
    for i in 0..TRAJECTORIES - 1 {
        let k = i % ROGUES;
        let payload = hostile_trajectory(i, &format!("rogue-{k}"), &mut rng);
        let attachment = match i % 10 {
            0 => None,
            1 => Some(mangle(&stamp(seq[k]), &mut rng)),
            2 => Some(stamp(seq[k].saturating_sub(1))),
            _ => {
                seq[k] += 1;
                Some(stamp(seq[k]))
            }
        };
        let put = publishers[k].put(payload);
        match attachment {
            Some(a) => put.attachment(a).await.unwrap(),
            None => put.await.unwrap(),
        }
    }
    publishers[0].put(oversized(Trajectory::MAX_BYTES.max(64 << 20))).attachment(stamp(1 << 40)).await.unwrap();

    // Weights and evaluations.
    // Weights: a network for another grid (the real one's flipped bits would be weights a
    // rogue may legitimately craft; the access-control policy keeps rogues off this key), and
    // its manglings.
    let other = train.tcpm(9, 8, 384);
    let valid = encode(&PolicyWeights::from_model(1, 0, false, &other, &other.init(&device::cpu())));
    let weights = matched_publisher(&rogue, keys.weights()).await;
    for i in 0..WEIGHTS - 1 {
        let w = if i % 2 == 0 { valid.clone() } else { mangle(&valid, &mut rng) };
        weights.put(w).attachment(stamp(i as u64)).await.unwrap();
    }
    weights.put(oversized(PolicyWeights::MAX_BYTES)).attachment(stamp(1 << 40)).await.unwrap();
    let evals = matched_publisher(&rogue, keys.evaluations("rogue-eval").unwrap()).await;
    for i in 0..EVALUATIONS {
        evals.put(hostile_evaluation(i, &mut rng)).attachment(stamp(i as u64)).await.unwrap();
    }

    // Reconstruction queries, 32 in flight at a time (within the worker's queue); one
    // oversized, one empty. Every one must come back as a refusal.
    let recon_key = keys.recon("diffusion-worker-0").unwrap();
    let mut payloads: Vec<Vec<u8>> = (0..RECON_QUERIES - 2).map(|i| hostile_request(i, &mut rng)).collect();
    payloads.push(oversized(64 << 20));
    payloads.push(Vec::new());
    let mut refused_replies = 0;
    for chunk in payloads.chunks(32) {
        let mut pending = Vec::new();
        for p in chunk {
            let get = rogue.get(&recon_key).timeout(T);
            let get = if p.is_empty() { get } else { get.payload(ZBytes::from(p.clone())) };
            pending.push(get.await.unwrap());
        }
        for replies in pending {
            let reply = timeout(T, replies.recv_async()).await.unwrap().expect("the worker answers every query");
            refused_replies += usize::from(reply.result().is_err());
        }
    }
    assert_eq!(refused_replies, RECON_QUERIES, "every hostile request is answered with a refusal");

    // Stats queries with garbage payloads: every process still answers with its stats.
    for i in 0..STATS_QUERIES {
        let junk: Vec<u8> = (0..rng.random_range(0..64)).map(|_| rng.random()).collect();
        let replies = rogue.get(keys.stats_any()).payload(junk).timeout(Duration::from_secs(5)).await.unwrap();
        let mut n = 0;
        while let Ok(r) = timeout(T, replies.recv_async()).await.unwrap() {
            let s = r.result().expect("a stats reply");
            let bytes = s.payload().to_bytes();
            if let Err(e) = serde_json::from_slice::<RoleStats>(&bytes) {
                let t = String::from_utf8_lossy(&bytes);
                panic!("{e}: {}", &t[t.len().min(3900)..t.len().min(4100)]);
            }
            n += 1;
        }
        assert!(n >= 3, "stats query {i}: {n} replies");
    }

    // Every rogue trajectory is accounted for, and training goes on past it.
    let after = learner_version(&rogue).await;
    let mut last = None;
    let learner_stats = timeout(T, async {
        loop {
            let s = stats_of(&rogue, &keys, Role::Learner, "learner-0").await;
            if counted_against_rogues(&s) >= TRAJECTORIES as f64
                && examined_or_counted(&s) >= EVALUATIONS as f64
                && s.version >= after + 2
            {
                return s;
            }
            last = Some(s);
            sleep(Duration::from_millis(100)).await;
        }
    })
    .await
    .unwrap_or_else(|_| {
        let counted = last.as_ref().map(counted_against_rogues);
        panic!(
            "the learner accounts for every rogue trajectory ({counted:?} of {TRAJECTORIES}) and trains on past \
             version {after}: {last:?}"
        )
    });
    assert_eq!(counted_against_rogues(&learner_stats), TRAJECTORIES as f64, "{learner_stats:?}");
    assert_eq!(learner_stats.get("intake/dropped_full/actor-0"), 0.0, "the flood cannot starve the actor");
    assert!(learner_stats.get("intake/refused/rogue-eval") > 0.0, "{learner_stats:?}");
    // Every hostile evaluation was examined and refused, or counted as dropped unread.
    assert_eq!(examined_or_counted(&learner_stats), EVALUATIONS as f64, "{learner_stats:?}");
    assert!(learner_stats.get("eval/version") == 0.0, "no hostile evaluation was recorded: {learner_stats:?}");
    assert_eq!(learner_stats.get("learner/undone_updates"), 0.0, "the validators let nothing poisonous through");
    let worker_stats = stats_of(&rogue, &keys, Role::DiffusionWorker, "diffusion-worker-0").await;
    assert_eq!(worker_stats.get("recon/rejected"), RECON_QUERIES as f64, "{worker_stats:?}");

    let a = actor.stop().await;
    worker.stop().await;
    let l = learner.stop().await;
    assert!(a.get("weights/refused") > 0.0, "{a:?}");
    assert!(a.version >= 1 && a.version <= l.version, "the actor holds one of the learner's versions: {a:?}");
    assert!(a.get("charts/episodes") > 0.0);
    let (model, _) = load_policy(dir.path(), &device::cpu()).unwrap();
    assert_eq!(first_non_finite(&model), None, "the checkpoint stays finite");
    let peak = peak_rss_mib();
    println!(
        "{} hostile messages; peak RSS {peak} MiB",
        TRAJECTORIES + WEIGHTS + EVALUATIONS + RECON_QUERIES + STATS_QUERIES
    );
    assert!(peak < MAX_PEAK_RSS_MIB, "peak resident memory {peak} MiB");
    rogue.close().await.unwrap();
}
