//! The roles as separate `diffvas` processes over loopback Zenoh. Assertions are on behaviour
//! only (no timed asserts): every wait is bounded, and the recovery times are printed for the
//! fault table of `docs/faults.md` (`cargo test --test processes -- --nocapture`).
//!
//! Operations: the learner hosts the router (`--mode router`), a worker and two actors join it
//! as clients through `deploy/zenoh/client.json5`; training advances through the router, and
//! `diffvas monitor --once --json` lists every process with its stats, a killed actor as dead;
//! the learner's `metrics.jsonl` has a line per update.
//!
//! Crashes as a cluster has them: the learner, two diffusion workers and two actors as peers,
//! and the test `kill -9`s one of each role while training runs:
//!
//! - a worker killed under load: the actors keep completing rounds on the other one;
//! - an actor killed mid-episode: the learner logs its departure and keeps training, nothing
//!   partial is refused or trained on, and a new actor acts with the newest weights;
//! - the learner killed (it checkpoints every update, so a kill often lands mid-write) and
//!   restarted with `--resume`, twice: each resumes from a complete checkpoint, its versions
//!   are newer than any published before the crash, and the actors follow without a restart;
//!   while it is away (it is also the run's rendezvous) the actors' logs stay short.
// Process-level: built and run with `--features process-tests` (`.ci/run` runs them all).
#![cfg(feature = "process-tests")]

mod roles;

use std::{
    path::{Path, PathBuf},
    process::Command,
    time::Duration,
};

use diffvas_common::{
    msg::RoleStats,
    nn::device,
    record::first_non_finite,
    transport::{Endpoints, open},
};
use diffvas_learner::checkpoint::{load_policy, read_meta};
use roles::{Role, T, diffvas, free_port, metric, of, repo, stats, until, version};
use tokio::time::{sleep, timeout};

const RUN: &str = "faults";

/// The run's processes and where they meet.
struct Cluster {
    dir: PathBuf,
    hub: String,
    config: PathBuf,
    /// The learner hosts a router and the others are its clients (else: peers that mesh).
    routed: bool,
}

impl Cluster {
    /// A tiny run in `dir`, meeting on a free loopback port.
    fn new(dir: &Path, routed: bool) -> Cluster {
        let hub = format!("tcp/127.0.0.1:{}", free_port());
        Cluster { dir: dir.to_path_buf(), hub, config: roles::tiny_config(dir), routed }
    }

    /// Network flags: the hub listens; the others connect to it (clients of the router, or
    /// peers that also listen so that gossip can mesh them).
    fn net(&self, hub: bool) -> Vec<String> {
        let mut a = vec!["--run".into(), RUN.into()];
        match (hub, self.routed) {
            (true, true) => a.extend(["--mode".into(), "router".into(), "--listen".into(), self.hub.clone()]),
            (true, false) => a.extend(["--listen".into(), self.hub.clone()]),
            (false, true) => a.extend([
                "--zenoh-config".into(),
                repo("deploy/zenoh/client.json5"),
                "--connect".into(),
                self.hub.clone(),
            ]),
            (false, false) => {
                a.extend(["--connect".into(), self.hub.clone(), "--listen".into(), "tcp/127.0.0.1:0".into()])
            }
        }
        a
    }

    /// `diffvas monitor --once --json` against the run: every process it lists.
    fn monitor(&self) -> Vec<serde_json::Value> {
        let mut args: Vec<String> = vec!["monitor".into(), "--once".into(), "--json".into()];
        args.extend(["--plot".into(), self.dir.join("monitor.png").display().to_string()]);
        args.extend(self.net(false));
        let out = diffvas().args(&args).output().unwrap();
        assert!(out.status.success(), "monitor failed: {}", String::from_utf8_lossy(&out.stderr));
        serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stdout)))
    }

    fn learner(&self, resume: bool) -> Role {
        let mut a = roles::learner_args(&self.config, &self.dir.join("policy"));
        if resume {
            a.push("--resume".into());
        }
        a.extend(self.net(true));
        Role::start(&self.dir, "learner-0", &a)
    }

    fn worker(&self, id: &str) -> Role {
        let mut a = roles::worker_args(id);
        a.extend(self.net(false));
        Role::start(&self.dir, id, &a)
    }

    fn actor(&self, id: &str, seed: u64) -> Role {
        let mut a = roles::actor_args(id, seed, &self.config);
        a.extend(self.net(false));
        Role::start(&self.dir, id, &a)
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_run_survives_kill_9_of_a_worker_an_actor_and_the_learner() {
    let dir = tempfile::tempdir().unwrap();
    let cluster = Cluster::new(dir.path(), false);
    let mut learner = cluster.learner(false);
    let workers = [cluster.worker("diffusion-worker-0"), cluster.worker("diffusion-worker-1")];
    let [w0, w1] = workers;
    let a0 = cluster.actor("actor-0", 0);
    let a1 = cluster.actor("actor-1", 1);
    let watcher =
        timeout(T, open(&Endpoints::loopback_peer_of(std::slice::from_ref(&cluster.hub)))).await.unwrap().unwrap();

    let (all, _) = until(&watcher, "the learner has trained two versions", |s| version(s, "learner-0") >= 2).await;
    assert_eq!(metric(&all, "learner-0", "intake/refused"), 0.0);

    // A worker killed under load: both actors go on completing rounds on the other one.
    let rounds = |all: &[RoleStats], id| metric(all, id, "actor/rounds");
    let before = [rounds(&all, "actor-0"), rounds(&all, "actor-1")];
    w1.kill_9();
    let (_, took) = until(&watcher, "both actors complete rounds after a worker died", |s| {
        rounds(s, "actor-0") > before[0] + 2.0 && rounds(s, "actor-1") > before[1] + 2.0
    })
    .await;
    println!("worker kill -9: both actors two rounds further after {took:?}");

    // An actor killed mid-episode: the learner says so and trains on.
    let (all, _) =
        until(&watcher, "actor-1 has contributed", |s| metric(s, "learner-0", "intake/episodes/actor-1") > 0.0).await;
    let v = version(&all, "learner-0");
    a1.kill_9();
    until(&watcher, "the learner trains on without actor-1", |s| version(s, "learner-0") >= v + 2).await;
    assert!(learner.log().contains("actor/actor-1") && learner.log().contains("left"), "{}", learner.log());
    let a2 = cluster.actor("actor-2", 2);
    let (all, took) = until(&watcher, "a new actor acts with trained weights", |s| {
        version(s, "actor-2") >= 1 && metric(s, "actor-2", "charts/episodes") > 0.0
    })
    .await;
    println!("new actor: acting with version {} after {took:?}", version(&all, "actor-2"));
    assert_eq!(metric(&all, "learner-0", "intake/refused"), 0.0, "no partial trajectory arrived");

    // The learner killed and resumed, twice: each time mid-training (checkpointing every update).
    for crash in 0..2 {
        let v = version(&stats(&watcher).await, "learner-0");
        until(&watcher, "the learner makes a version", |s| version(s, "learner-0") > v).await;
        let lines = [a0.log_lines(), a2.log_lines()];
        learner.kill_9();
        let policy = cluster.dir.join("policy");
        let saved = read_meta(&policy).expect("the last complete checkpoint's meta loads");
        let (model, _) = load_policy(&policy, &device::cpu()).expect("the last complete checkpoint loads");
        assert_eq!(first_non_finite(&model), None);
        // The newest version anyone may hold (it publishes a version before checkpointing it,
        // and some may still be on the way): the resumed learner must publish past it.
        let all = stats(&watcher).await;
        let held = version(&all, "actor-0").max(version(&all, "actor-2")).max(saved.version + 1);
        // While the rendezvous is gone, the others keep their policy and log little.
        sleep(Duration::from_secs(3)).await;
        learner = cluster.learner(true);
        let (all, took) = until(&watcher, "both actors follow the resumed learner", |s| {
            version(s, "actor-0") > held && version(s, "actor-2") > held
        })
        .await;
        println!(
            "learner kill -9 #{crash}: checkpoint at version {}, actors held {held}, on {} after {took:?}",
            saved.version,
            version(&all, "actor-0")
        );
        assert!(version(&all, "learner-0") >= version(&all, "actor-0"), "versions went backwards: {all:?}");
        for (actor, before) in [(&a0, lines[0]), (&a2, lines[1])] {
            let added = actor.log_lines() - before;
            assert!(added <= 20, "{} wrote {added} log lines through the outage:\n{}", actor.id, actor.log());
        }
        assert!(learner.log().contains("resuming"), "{}", learner.log());
        let log = a0.log();
        assert!(log.contains("left who=learner/learner-0") && log.contains("joined who=learner/learner-0"), "{log}");
    }
    let (all, _) = until(&watcher, "actor-0 is counted by the resumed learner", |s| {
        metric(s, "learner-0", "intake/episodes/actor-0") > 0.0
    })
    .await;
    assert_eq!(metric(&all, "learner-0", "intake/refused"), 0.0);
    assert!(metric(&all, "actor-0", "weights/restarts") >= 1.0, "the actor saw the learner restart");
    println!("trajectories published while the learner was away: {}", metric(&all, "actor-0", "trajectories/unsent"));

    learner.stop();
    let meta = read_meta(&cluster.dir.join("policy")).unwrap();
    assert!(meta.version > v, "the final checkpoint holds version {}", meta.version);
    for r in [a0, a2, w0] {
        r.stop();
    }
    timeout(T, watcher.close()).await.unwrap().unwrap();
}

/// Two crashes inside one checkpoint interval (issue 27): the learner checkpoints at version
/// `saved` on SIGTERM, then is killed twice without a checkpoint in between (it checkpoints
/// every 1,000 updates), each time after publishing past `saved`; and, first, killed before
/// any checkpoint when it was started with `--resume` from the beginning (as the systemd unit
/// starts it). Each restarted learner publishes past every version an actor holds, so the
/// actors follow it and its intake refuses none of their episodes.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn two_learner_crashes_inside_one_checkpoint_interval_never_take_versions_back() {
    let dir = tempfile::tempdir().unwrap();
    let cluster = Cluster::new(dir.path(), false);
    let config = std::fs::read_to_string(&cluster.config).unwrap();
    std::fs::write(&cluster.config, config.replace("checkpoint_every = 1\n", "checkpoint_every = 1000\n")).unwrap();
    let mut learner = cluster.learner(true);
    let worker = cluster.worker("diffusion-worker-0");
    let actor = cluster.actor("actor-0", 0);
    let watcher =
        timeout(T, open(&Endpoints::loopback_peer_of(std::slice::from_ref(&cluster.hub)))).await.unwrap().unwrap();
    let policy = cluster.dir.join("policy");

    // Killed before any checkpoint: the fresh weights of the restarted learner start past what
    // the first one published.
    let (all, _) = until(&watcher, "the actor holds version 2", |s| version(s, "actor-0") >= 2).await;
    learner.kill_9();
    assert!(read_meta(&policy).is_err(), "no checkpoint yet");
    let held = version(&all, "actor-0").max(version(&stats(&watcher).await, "actor-0"));
    learner = cluster.learner(true);
    let (all, took) =
        until(&watcher, "the actor follows the learner that had no checkpoint", |s| version(s, "actor-0") > held).await;
    println!("kill -9 before the first checkpoint: actor held {held}, on {} after {took:?}", version(&all, "actor-0"));

    learner.stop();
    let saved = read_meta(&policy).unwrap().version;
    learner = cluster.learner(true);
    for crash in 0..2 {
        let v = version(&stats(&watcher).await, "actor-0").max(saved);
        let (all, _) = until(&watcher, "the actor holds two versions more", |s| version(s, "actor-0") >= v + 2).await;
        learner.kill_9();
        assert_eq!(read_meta(&policy).unwrap().version, saved, "no checkpoint since version {saved}");
        let held = version(&all, "actor-0").max(version(&stats(&watcher).await, "actor-0"));
        learner = cluster.learner(true);
        let (all, took) = until(&watcher, "the actor follows the resumed learner, which answers", |s| {
            version(s, "actor-0") > held && of(s, "learner-0").is_some()
        })
        .await;
        println!(
            "kill -9 #{crash} after the checkpoint at {saved}: actor held {held}, on {} after {took:?}",
            version(&all, "actor-0")
        );
        // Asked after the actor's answer, since replies to one query arrive at different times
        // and the learner may publish between them.
        let (now, _) = until(&watcher, "the learner answers again", |s| of(s, "learner-0").is_some()).await;
        let learner_now = version(&now, "learner-0");
        assert!(learner_now >= version(&all, "actor-0"), "versions went backwards: learner on {learner_now}, {all:?}");
    }
    let (all, _) = until(&watcher, "the resumed learner counts the actor's episodes", |s| {
        metric(s, "learner-0", "intake/episodes/actor-0") > 0.0
    })
    .await;
    assert_eq!(metric(&all, "learner-0", "intake/refused"), 0.0, "{}", learner.log());
    learner.stop();
    for r in [actor, worker] {
        r.stop();
    }
    timeout(T, watcher.close()).await.unwrap().unwrap();
}

/// The soak (issue 27): `diffvas bench soak` runs the training system undisturbed and then
/// under every attack at once (forged weights, evaluations and sequence numbers, a silent and
/// an all-zero phantom worker, a flood, noise) plus a `kill -9` of a random actor or worker
/// every 6 s; it fails by itself if training stops, a version goes backwards or a checkpoint is
/// not finite. Here its JSON is checked for those and for the attacks having been made and
/// refused; its episodes/s ratio is a measurement for `docs/faults.md`, not asserted.
#[test]
fn a_soak_under_every_attack_and_random_kill_9s_keeps_training() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("soak.json");
    let out = diffvas()
        .args(["bench", "soak", "--seconds", "30", "--json"])
        .arg(&json)
        .current_dir(repo(""))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "bench soak failed:\n{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    println!("{stdout}");
    let soak: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(soak["holds"], true);
    let attacked = &soak["attacked"];
    assert!(attacked["kills"].as_array().unwrap().len() >= 3, "{attacked}");
    assert_eq!(attacked["backwards"].as_array().unwrap().len(), 0);
    assert_eq!(attacked["checkpoint_finite"], true);
    assert_eq!(attacked["evaluations_recorded"], false, "a forged evaluation entered the val history");
    let (v0, v1) =
        (attacked["learner_versions"][0].as_u64().unwrap(), attacked["learner_versions"][1].as_u64().unwrap());
    assert!(v1 > v0 + 1, "the learner trained under attack: {v0}..{v1}");
    for attack in ["forged weights", "forged evaluations", "sequence 2^64-1", "phantom workers", "malformed"] {
        assert!(attacked["sent"]["counts"][attack].as_u64().unwrap() > 0, "{attack} was not sent");
    }
    let refused = |what: &str| attacked["refused"][what].as_f64().unwrap();
    assert!(refused("learner intake/refused") > 0.0 && refused("actors weights/refused") > 0.0, "{attacked}");
    assert!(refused("actors recon/suspected") > 0.0, "the phantom workers were passed over: {attacked}");
}

/// Any Zenoh client reads the same keys: `deploy/stats.py` (Python, eclipse-zenoh) lists every
/// process of a routed run with its stats.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
#[ignore = "needs Python's eclipse-zenoh 1.10; .ci/run installs it and runs this"]
async fn deploy_stats_py_lists_every_process_of_a_routed_run() {
    let dir = tempfile::tempdir().unwrap();
    let cluster = Cluster::new(dir.path(), true);
    let learner = cluster.learner(false);
    let worker = cluster.worker("diffusion-worker-0");
    let actor = cluster.actor("actor-0", 0);
    let mut ep = Endpoints::connecting_to(std::slice::from_ref(&cluster.hub));
    ep.config_file = Some(repo("deploy/zenoh/client.json5").into());
    let watcher = timeout(T, open(&ep)).await.unwrap().unwrap();
    until(&watcher, "the actor's episodes train the policy through the router", |s| {
        version(s, "learner-0") >= 1 && metric(s, "learner-0", "intake/episodes/actor-0") > 0.0
    })
    .await;
    let out = Command::new("python3").arg(repo("deploy/stats.py")).args([cluster.hub.as_str(), RUN]).output().unwrap();
    assert!(out.status.success(), "deploy/stats.py: {}", String::from_utf8_lossy(&out.stderr));
    let all: Vec<RoleStats> =
        String::from_utf8(out.stdout).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    for id in ["learner-0", "diffusion-worker-0", "actor-0"] {
        assert!(of(&all, id).is_some(), "deploy/stats.py lists {id}: {all:?}");
    }
    for r in [actor, worker, learner] {
        r.stop();
    }
    timeout(T, watcher.close()).await.unwrap().unwrap();
}

/// The processes the monitor lists, by name.
fn listed<'a>(all: &'a [serde_json::Value], name: &str) -> &'a serde_json::Value {
    all.iter().find(|p| p["name"] == name).unwrap_or_else(|| panic!("{name} not listed: {all:?}"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn clients_train_through_the_learners_router_and_the_monitor_lists_every_process() {
    let dir = tempfile::tempdir().unwrap();
    let cluster = Cluster::new(dir.path(), true);
    let mut learner = cluster.learner(true);
    let worker = cluster.worker("diffusion-worker-0");
    let a0 = cluster.actor("actor-0", 0);
    let a1 = cluster.actor("actor-1", 1);
    // The test watches as one more client of the router, from the same file (which waits for
    // a router that is not up yet).
    let mut ep = Endpoints::connecting_to(std::slice::from_ref(&cluster.hub));
    ep.config_file = Some(repo("deploy/zenoh/client.json5").into());
    let watcher = timeout(T, open(&ep)).await.unwrap().unwrap();
    until(&watcher, "both actors' episodes train the policy through the router", |s| {
        version(s, "learner-0") >= 2
            && metric(s, "learner-0", "intake/episodes/actor-0") > 0.0
            && metric(s, "learner-0", "intake/episodes/actor-1") > 0.0
    })
    .await;
    a1.kill_9();
    until(&watcher, "the learner saw actor-1 leave", |s| {
        of(s, "learner-0").is_some_and(|l| l.metrics.get("members/actor/actor-1") == Some(&0.0))
    })
    .await;

    let all = cluster.monitor();
    let l = listed(&all, "learner/learner-0");
    assert_eq!(l["alive"], true);
    assert!(l["stats"]["version"].as_u64().unwrap() >= 2, "{l}");
    let w = listed(&all, "diffusion-worker/diffusion-worker-0");
    assert!(w["alive"] == true && w["stats"]["metrics"]["recon/served"].as_f64().unwrap() > 0.0, "{w}");
    assert!(w["rates"]["recons_per_s"].as_f64().unwrap() > 0.0, "{w}");
    let a = listed(&all, "actor/actor-0");
    assert!(a["alive"] == true && a["stats"]["metrics"]["charts/episodes"].as_f64().unwrap() > 0.0, "{a}");
    let dead = listed(&all, "actor/actor-1");
    assert!(dead["alive"] == false && dead["stats"].is_null(), "the killed actor is listed dead: {dead}");
    assert!(image::open(cluster.dir.join("monitor.png")).is_ok(), "--plot drew a PNG");
    let log = std::fs::read_to_string(cluster.dir.join("policy/metrics.jsonl")).unwrap();
    let updates = log.lines().filter(|l| l.contains("\"kind\":\"update\"")).count();
    assert!(updates >= 2, "metrics.jsonl: {log}");

    // The router goes down with the learner (kill -9) and comes back: the clients reconnect
    // by themselves and the actor follows the resumed learner.
    learner.kill_9();
    let saved = read_meta(&cluster.dir.join("policy")).unwrap().version;
    sleep(Duration::from_secs(2)).await;
    learner = cluster.learner(true);
    let (all, took) = until(&watcher, "the actor follows the learner behind the restarted router", |s| {
        version(s, "actor-0") > saved + 1 && metric(s, "learner-0", "intake/episodes/actor-0") > 0.0
    })
    .await;
    println!("router (in the learner) kill -9: actor on version {} after {took:?}", version(&all, "actor-0"));

    for r in [a0, worker, learner] {
        r.stop();
    }
    timeout(T, watcher.close()).await.unwrap().unwrap();
}
