//! `diffvas bench train`: episodes/s and reconstructions/s of the `diffvas train` system with the
//! defaults (2 actors, 1 worker, the learner and the evaluator as processes, the default
//! configuration), measured twice in one run — first as it was before a change (`--before`:
//! workers sampling by 10-step DDIM, or the default sampler with fixed episodes in flight and a
//! fixed largest batch), then with the defaults — so the ratio comes from one machine in one
//! state. Each phase warms up until the learner has published its first update, then counts
//! for `seconds`.

use std::{
    collections::BTreeMap,
    path::Path,
    time::{Duration, Instant},
};

use anyhow::{Context, Result, bail};
use clap::ValueEnum;
use diffvas_common::{
    config::TrainConfig,
    keys::{Keys, Role},
    msg::RoleStats,
    nn::device::DeviceChoice,
    transport::{Endpoints, Session, open, query_stats},
};
use serde::Serialize;

use crate::{
    cgm::{SamplerArgs, SamplerChoice},
    cpu_time::cpu_seconds,
    device::DeviceArgs,
    fleet::{FleetSpec, Member, System, start},
    json::write_json,
};

/// What the defaults are measured against.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Before {
    /// Workers sampling by 10-step DDIM: the reconstruction path before the distilled student.
    #[value(name = "ddim-10")]
    Ddim10,
    /// The default sampler with the constants that sizing by measurement replaced: 8 episodes
    /// in flight per actor and batches of at most 32 requests.
    Fixed,
    /// The defaults with the workers and the learner on the CPU (against `--device`).
    Cpu,
}

/// How one phase's system runs.
struct Setup {
    label: &'static str,
    sampler: SamplerArgs,
    /// Workers' largest batch (`None`: measured by each).
    max_batch: Option<usize>,
    /// Actors keep `episodes.concurrent` in flight instead of tuning it.
    fixed_concurrency: bool,
}

impl Setup {
    /// What the defaults on `device` are compared with.
    fn before(before: Before, device: DeviceChoice) -> Self {
        match before {
            Before::Ddim10 => Setup {
                label: "ddim-10",
                sampler: SamplerArgs { sampler: SamplerChoice::Ddim, steps: 10, ..sampler_on(device) },
                max_batch: None,
                fixed_concurrency: false,
            },
            Before::Fixed => {
                Setup { label: "fixed", sampler: sampler_on(device), max_batch: Some(32), fixed_concurrency: true }
            }
            Before::Cpu => Setup { label: "cpu", ..Setup::defaults(DeviceChoice::Cpu) },
        }
    }

    /// The default system, its workers and learner on `device`.
    fn defaults(device: DeviceChoice) -> Self {
        Setup { label: "default", sampler: sampler_on(device), max_batch: None, fixed_concurrency: false }
    }
}

/// The default sampler, on `device`.
fn sampler_on(device: DeviceChoice) -> SamplerArgs {
    SamplerArgs { device: DeviceArgs { device }, ..SamplerArgs::default() }
}

/// One measured phase.
#[derive(Serialize)]
struct Phase {
    label: String,
    seconds: f64,
    episodes_per_s: f64,
    recons_per_s: f64,
    /// CPU cores each process used over the window (user + system time / wall time).
    cores: BTreeMap<String, f64>,
    /// Episodes in flight per actor at the end of the window.
    concurrent: Vec<f64>,
    /// Each worker's largest batch.
    max_batch: Vec<f64>,
}

/// What `--json` writes: the default sampler's figures at the top level.
#[derive(Serialize)]
struct TrainBench {
    episodes_per_s: f64,
    recons_per_s: f64,
    /// The same figures as before the change (`--before`).
    before: Phase,
    after: Phase,
    /// after / before.
    episodes_ratio: f64,
}

pub fn run_bench(seconds: u64, before: Before, device: DeviceChoice, json: Option<&Path>) -> Result<()> {
    let root = std::env::temp_dir().join(format!("diffvas-bench-train-{}", std::process::id()));
    let phases = measure(&root, &Setup::before(before, device), seconds)
        .and_then(|before| Ok((before, measure(&root, &Setup::defaults(device), seconds)?)));
    let _ = std::fs::remove_dir_all(&root);
    let (before, after) = phases?;
    println!(
        "{:>10} {:>10} {:>12} {:>12} {:>20} {:>10}",
        "system", "seconds", "episodes/s", "recons/s", "in flight per actor", "max batch"
    );
    let list = |v: &[f64]| v.iter().map(|x| format!("{x:.0}")).collect::<Vec<_>>().join(" ");
    for p in [&before, &after] {
        println!(
            "{:>10} {:>10.0} {:>12.2} {:>12.1} {:>20} {:>10}",
            p.label,
            p.seconds,
            p.episodes_per_s,
            p.recons_per_s,
            list(&p.concurrent),
            list(&p.max_batch)
        );
    }
    println!("CPU cores used per process over the window:");
    for p in [&before, &after] {
        let shares: Vec<String> = p.cores.iter().map(|(id, c)| format!("{id} {c:.2}")).collect();
        println!("{:>10}: {}", p.label, shares.join(", "));
    }
    let ratio = after.episodes_per_s / before.episodes_per_s.max(1e-9);
    println!("default vs {}: {ratio:.2}x episodes/s", before.label);
    if let Some(path) = json {
        let out = TrainBench {
            episodes_per_s: after.episodes_per_s,
            recons_per_s: after.recons_per_s,
            before,
            after,
            episodes_ratio: ratio,
        };
        write_json(path, &out)?;
    }
    Ok(())
}

/// Starts the default system in `root/<label>` as `setup` says, counts, and stops it.
fn measure(root: &Path, setup: &Setup, seconds: u64) -> Result<Phase> {
    let label = setup.label;
    let dir = root.join(label);
    let logs = dir.join("logs");
    std::fs::create_dir_all(&logs)?;
    let mut cfg = TrainConfig::default();
    if setup.fixed_concurrency {
        cfg.episodes.concurrent_max = Some(cfg.episodes.concurrent);
    }
    // Never finishes on its own: the bench stops it.
    cfg.schedule.total_episodes = 1 << 40;
    let config = dir.join("train.toml");
    std::fs::write(&config, cfg.to_toml())?;
    let policy_dir = dir.join("policy");
    let spec = FleetSpec {
        actors: 2,
        workers: 1,
        cgm: Path::new("models/cgm"),
        sampler: &setup.sampler,
        max_batch: setup.max_batch,
        resume: false,
        evaluator: cfg.schedule.eval_every > 0,
        config: &config,
        policy_dir: &policy_dir,
        logs: &logs,
    };
    let Some(System { mut fleet, run, hub }) = start(&spec)? else { bail!("the learner exited at once") };
    tracing::info!(%label, seconds, "measuring the training system");
    let rt = tokio::runtime::Builder::new_multi_thread().enable_all().build()?;
    let children = &fleet.members;
    let counted = rt.block_on(async {
        let session = open(&Endpoints::connecting_to(&[hub])).await?;
        let keys = Keys::new(&run)?;
        let warm = Instant::now() + Duration::from_secs(300);
        let (t0, (first, cpu0)) = loop {
            let s = snapshot(&session, &keys).await;
            if s.as_ref().is_some_and(|s| s.version >= 1) {
                break (Instant::now(), (s.expect("checked"), children_cpu(children)));
            }
            if Instant::now() > warm {
                bail!("no learner update within 300 s; see {}", logs.display());
            }
            tokio::time::sleep(Duration::from_millis(500)).await;
        };
        // A fixed measuring window, not a synchronisation.
        tokio::time::sleep(Duration::from_secs(seconds)).await;
        let last = snapshot(&session, &keys).await.context("the learner stopped answering")?;
        let dt = t0.elapsed().as_secs_f64();
        let cores = children_cpu(children)
            .into_iter()
            .map(|(id, t)| (id.clone(), (t - cpu0.get(&id).copied().unwrap_or(0.0)) / dt))
            .collect();
        session.close().await.map_err(|e| anyhow::anyhow!("zenoh close: {e}"))?;
        Ok::<_, anyhow::Error>(Phase {
            label: label.to_string(),
            seconds: dt,
            episodes_per_s: (last.episodes - first.episodes) / dt,
            recons_per_s: (last.recons - first.recons) / dt,
            cores,
            concurrent: last.concurrent,
            max_batch: last.max_batch,
        })
    });
    if let Some((id, code)) = fleet.exited() {
        bail!("{id} exited ({code}) during the bench; see {}", fleet.log(&id).display());
    }
    fleet.stop();
    counted
}

/// The counters a phase reads.
struct Counts {
    version: u64,
    episodes: f64,
    recons: f64,
    concurrent: Vec<f64>,
    max_batch: Vec<f64>,
}

/// The learner's episodes and every worker's served reconstructions now.
async fn snapshot(session: &Session, keys: &Keys) -> Option<Counts> {
    let all: Vec<RoleStats> = query_stats(session, &keys.stats_any(), Duration::from_secs(2)).await.ok()?;
    let learner = all.iter().find(|s| s.role == Role::Learner.to_string())?;
    let of = |role: Role, metric: &str| -> Vec<f64> {
        all.iter().filter(|s| s.role == role.to_string()).map(|s| s.get(metric)).collect()
    };
    Some(Counts {
        version: learner.version,
        episodes: learner.get("charts/episodes"),
        recons: of(Role::DiffusionWorker, "recon/served").iter().sum(),
        concurrent: of(Role::Actor, "actor/concurrent"),
        max_batch: of(Role::DiffusionWorker, "recon/max_batch"),
    })
}

/// CPU seconds of every child so far.
fn children_cpu(children: &[Member]) -> BTreeMap<String, f64> {
    children
        .iter()
        .filter_map(|m| Some((m.id.clone(), cpu_seconds(Path::new(&format!("/proc/{}/stat", m.child.id())))?)))
        .collect()
}
