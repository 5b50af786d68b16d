//! `diffvas bench soak`: the training system (the learner, 2 workers, 2 actors, a run secret,
//! the default configuration) undisturbed, then under every attack of issue 27's table at once
//! plus a `kill -9` of a random actor or worker every few seconds (started again at once, as a
//! supervisor would), side by side in one run. It checks what must hold whatever happens — the
//! learner trains through it, no process's policy version goes backwards, no forged
//! evaluation is recorded, the final checkpoint is finite — and fails when any does not; the episodes/s ratio is measured and
//! reported, not judged (machines are noisy).

mod attacks;

use std::{
    collections::BTreeMap,
    path::Path,
    time::{Duration, Instant},
};

use anyhow::{Context, Result, bail};
use diffvas_common::{
    config::TrainConfig,
    keys::{Keys, Role},
    msg::RoleStats,
    nn::device,
    record::first_non_finite,
    transport::{Endpoints, Session, open, query_stats},
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::{
    cgm::SamplerArgs,
    fleet::{FleetSpec, System, start},
    json::write_json,
};
use attacks::{Attacker, Sent};

/// How often the attacker sends a round of every attack, and the stats are looked at.
const ROUND: Duration = Duration::from_millis(250);

/// The processes a crash may hit.
const CRASHABLE: [&str; 4] = ["actor-0", "actor-1", "diffusion-worker-0", "diffusion-worker-1"];

/// One measured phase.
#[derive(Serialize)]
struct Phase {
    label: &'static str,
    seconds: f64,
    episodes_per_s: f64,
    /// The learner's version when counting began and ended.
    learner_versions: (u64, u64),
    /// The processes killed, in order.
    kills: Vec<String>,
    /// Every time a process's policy version went down between two looks (none may).
    backwards: Vec<String>,
    /// Refusal counters at the end (`intake/refused` of the learner; the rest summed over the
    /// actors living then).
    refused: BTreeMap<&'static str, f64>,
    /// Evaluations the learner recorded: none, since no evaluator runs (a forged one would be).
    evaluations_recorded: bool,
    /// What the attacker sent.
    sent: Sent,
    /// Requests the all-zero phantom worker answered.
    zero_replies: u64,
    /// The learner's final checkpoint: its version, and whether every weight is finite.
    checkpoint_version: u64,
    checkpoint_finite: bool,
}

/// What `--json` writes.
#[derive(Serialize)]
struct SoakBench {
    undisturbed: Phase,
    attacked: Phase,
    /// attacked / undisturbed episodes/s.
    episodes_ratio: f64,
    /// Training went on, versions never went backwards and the checkpoints are finite.
    holds: bool,
}

pub fn run_bench(seconds: u64, json: Option<&Path>) -> Result<()> {
    let root = std::env::temp_dir().join(format!("diffvas-bench-soak-{}", std::process::id()));
    let phases = measure(&root, "undisturbed", false, seconds)
        .and_then(|quiet| Ok((quiet, measure(&root, "attacked", true, seconds)?)));
    let _ = std::fs::remove_dir_all(&root);
    let (undisturbed, attacked) = phases?;
    println!(
        "{:>12} {:>8} {:>11} {:>10} {:>6} {:>10} {:>11}",
        "phase", "seconds", "episodes/s", "versions", "kills", "backwards", "checkpoint"
    );
    for p in [&undisturbed, &attacked] {
        let (v0, v1) = p.learner_versions;
        println!(
            "{:>12} {:>8.0} {:>11.2} {:>10} {:>6} {:>10} {:>11}",
            p.label,
            p.seconds,
            p.episodes_per_s,
            format!("{v0}..{v1}"),
            p.kills.len(),
            p.backwards.len(),
            format!("v{} {}", p.checkpoint_version, if p.checkpoint_finite { "finite" } else { "NON-FINITE" })
        );
    }
    let sent: Vec<String> = attacked.sent.counts.iter().map(|(k, n)| format!("{k} {n}")).collect();
    println!("attacks sent: {}; all-zero replies answered: {}", sent.join(", "), attacked.zero_replies);
    let refused: Vec<String> = attacked.refused.iter().map(|(k, n)| format!("{k} {n:.0}")).collect();
    println!("refused: {}", refused.join(", "));
    let ratio = attacked.episodes_per_s / undisturbed.episodes_per_s.max(1e-9);
    println!("attacked vs undisturbed: {ratio:.2}x episodes/s");
    let mut broken = Vec::new();
    for p in [&undisturbed, &attacked] {
        if p.learner_versions.1 <= p.learner_versions.0 {
            broken.push(format!("{}: the learner made no version while counting", p.label));
        }
        broken.extend(p.backwards.iter().map(|b| format!("{}: {b}", p.label)));
        if p.evaluations_recorded {
            broken.push(format!("{}: the learner recorded an evaluation no evaluator made", p.label));
        }
        if !p.checkpoint_finite {
            broken.push(format!("{}: the final checkpoint is not finite", p.label));
        }
    }
    let holds = broken.is_empty();
    if let Some(path) = json {
        write_json(path, &SoakBench { undisturbed, attacked, episodes_ratio: ratio, holds })?;
    }
    if !holds {
        bail!("the soak broke what must hold: {}", broken.join("; "));
    }
    println!("holds: training went on, no version went backwards, every checkpoint is finite");
    Ok(())
}

/// Starts the system in `root/<label>`, counts for `seconds` (attacking and crashing it if
/// `attacked`), stops it and checks its checkpoint.
fn measure(root: &Path, label: &'static str, attacked: bool, seconds: u64) -> Result<Phase> {
    let dir = root.join(label);
    let logs = dir.join("logs");
    std::fs::create_dir_all(&logs)?;
    let mut cfg = TrainConfig::default();
    // Never finishes on its own: the bench stops it.
    cfg.schedule.total_episodes = 1 << 40;
    let config = dir.join("train.toml");
    std::fs::write(&config, cfg.to_toml())?;
    let (policy_dir, cgm) = (dir.join("policy"), Path::new("models/cgm"));
    let spec = FleetSpec {
        actors: 2,
        workers: 2,
        cgm,
        sampler: &SamplerArgs::default(),
        max_batch: None,
        resume: false,
        evaluator: false,
        config: &config,
        policy_dir: &policy_dir,
        logs: &logs,
    };
    let Some(System { mut fleet, run, hub }) = start(&spec)? else { bail!("the learner exited at once") };
    tracing::info!(%label, seconds, "soaking the training system");
    let keys = Keys::new(&run)?;
    let rt = tokio::runtime::Builder::new_multi_thread().enable_all().build()?;
    let mut phase = rt.block_on(async {
        let watcher = open(&Endpoints::loopback_peer_of(std::slice::from_ref(&hub))).await?;
        let mut attacker = match attacked {
            true => {
                let session = open(&Endpoints::loopback_peer_of(std::slice::from_ref(&hub))).await?;
                let mut a = Attacker::new(session, keys.clone(), &cfg, cgm, 27)?;
                a.impersonate_workers().await?;
                Some(a)
            }
            false => None,
        };
        // The pace of the looks, and the attacker's: 4 rounds a second (a flood of 400
        // evaluations/s, 8 forged weights/s, …), so that its own CPU does not decide the ratio
        // on a small machine.
        let mut pace = tokio::time::interval(ROUND);
        let warm = Instant::now() + Duration::from_secs(300);
        let first = loop {
            pace.tick().await;
            let all = look(&watcher, &keys).await;
            if learner(&all).is_some_and(|l| l.version >= 1) {
                break all;
            }
            if Instant::now() > warm {
                bail!("no learner update within 300 s; see {}", logs.display());
            }
        };
        let (t0, mut rng) = (Instant::now(), ChaCha8Rng::seed_from_u64(27));
        let crash_every = Duration::from_secs((seconds / 5).max(3));
        let (mut kills, mut versions) = (Vec::new(), Versions::default());
        versions.observe(&first);
        let mut last = first.clone();
        while t0.elapsed() < Duration::from_secs(seconds) {
            pace.tick().await;
            if let Some(a) = attacker.as_mut() {
                a.round(learner(&last).map_or(0, |l| l.version)).await?;
                if t0.elapsed() >= crash_every * (kills.len() as u32 + 1) {
                    let victim = CRASHABLE[rng.random_range(0..CRASHABLE.len())];
                    fleet.crash_and_restart(victim)?;
                    kills.push(victim.to_string());
                }
            }
            last = look(&watcher, &keys).await;
            versions.observe(&last);
        }
        let dt = t0.elapsed().as_secs_f64();
        let episodes = |all: &[RoleStats]| learner(all).map_or(0.0, |l| l.get("charts/episodes"));
        let sum = |metric: &str| last.iter().filter(|s| s.role == Role::Actor.to_string()).map(|s| s.get(metric)).sum();
        let refused = BTreeMap::from([
            ("learner intake/refused", learner(&last).map_or(0.0, |l| l.get("intake/refused"))),
            ("actors weights/refused", sum("weights/refused")),
            ("actors recon/refused", sum("recon/refused")),
            ("actors recon/suspected", sum("recon/suspected")),
        ]);
        let (sent, zero_replies) = match attacker {
            Some(a) => a.finish().await?,
            None => (Sent::default(), 0),
        };
        watcher.close().await.map_err(|e| anyhow::anyhow!("zenoh close: {e}"))?;
        Ok::<_, anyhow::Error>(Phase {
            label,
            seconds: dt,
            episodes_per_s: (episodes(&last) - episodes(&first)) / dt,
            learner_versions: (learner(&first).map_or(0, |l| l.version), learner(&last).map_or(0, |l| l.version)),
            kills,
            backwards: versions.backwards,
            evaluations_recorded: learner(&last).is_some_and(|l| l.metrics.contains_key("eval/version")),
            refused,
            sent,
            zero_replies,
            checkpoint_version: 0,
            checkpoint_finite: false,
        })
    })?;
    if let Some((id, code)) = fleet.exited() {
        bail!("{id} exited ({code}) during the soak; see {}", fleet.log(&id).display());
    }
    fleet.stop();
    let meta = diffvas_learner::checkpoint::read_meta(&policy_dir).context("the final checkpoint's meta")?;
    let (model, _) =
        diffvas_learner::checkpoint::load_policy(&policy_dir, &device::cpu()).context("the final checkpoint")?;
    phase.checkpoint_version = meta.version;
    phase.checkpoint_finite = first_non_finite(&model).is_none();
    Ok(phase)
}

/// Every process's stats now (an empty list when nobody answers in time).
async fn look(watcher: &Session, keys: &Keys) -> Vec<RoleStats> {
    query_stats(watcher, &keys.stats_any(), Duration::from_secs(1)).await.unwrap_or_default()
}

fn learner(all: &[RoleStats]) -> Option<&RoleStats> {
    all.iter().find(|s| s.role == Role::Learner.to_string())
}

/// The policy version each process (id and pid: a restarted one starts afresh) held when last
/// seen, and every time one went down.
#[derive(Default)]
struct Versions {
    held: BTreeMap<(String, String), u64>,
    backwards: Vec<String>,
}

impl Versions {
    fn observe(&mut self, all: &[RoleStats]) {
        for s in all {
            let pid = s.labels.get("pid").cloned().unwrap_or_default();
            let held = self.held.entry((s.id.clone(), pid)).or_insert(s.version);
            if s.version < *held {
                self.backwards.push(format!("{} went from version {} to {}", s.id, held, s.version));
            }
            *held = (*held).max(s.version);
        }
    }
}
