//! `diffvas monitor`: every process of a run, live, through Zenoh queries only — each
//! process's stats (`diffvas/<run>/stats/**`), liveliness tokens for who is alive, and the
//! learner's memory of who has left (its `members/<role>/<id>` metrics), so a process that
//! died is still listed. `--once --json` prints one snapshot for scripts; `--plot` draws what
//! the view collected.

use std::{
    collections::BTreeMap,
    io::IsTerminal,
    path::PathBuf,
    time::{Duration, Instant},
};

use anyhow::Result;
use clap::Args;
use diffvas_common::{
    keys::{Keys, Role},
    msg::RoleStats,
    transport::{Session, living, open, query_stats},
};
use serde::Serialize;

use crate::zenoh_args::ZenohArgs;

/// Flags of `diffvas monitor`.
#[derive(Args, Debug)]
pub struct MonitorArgs {
    /// One snapshot, then exit.
    #[arg(long)]
    once: bool,
    /// Print JSON (one array of processes per snapshot) instead of a table.
    #[arg(long)]
    json: bool,
    /// Seconds between refreshes.
    #[arg(long, default_value_t = 2.0)]
    interval: f64,
    /// Also draw the learner's episodes collected so far (against seconds) into this PNG on
    /// exit (Ctrl-C) or after --once.
    #[arg(long)]
    plot: Option<PathBuf>,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

/// One process as the monitor sees it.
#[derive(Clone, Debug, Serialize)]
pub struct Process {
    /// `<role>/<id>`.
    pub name: String,
    /// Holds its liveliness token now.
    pub alive: bool,
    /// Its stats, when it answered (absent for one that died).
    pub stats: Option<RoleStats>,
    /// Rates since the previous snapshot (or since it started), per second.
    pub rates: BTreeMap<String, f64>,
}

/// Counters shown as rates.
const RATES: [(&str, &str); 3] =
    [("charts/episodes", "episodes_per_s"), ("recon/served", "recons_per_s"), ("charts/steps", "steps_per_s")];

/// Every process of the run now, dead ones included.
async fn snapshot(
    session: &Session,
    keys: &Keys,
    previous: &BTreeMap<String, Process>,
    dt: f64,
) -> Result<Vec<Process>> {
    let stats = query_stats(session, &keys.stats_any(), Duration::from_secs(2)).await?;
    let mut by_name: BTreeMap<String, Process> = BTreeMap::new();
    let living = living(session, keys).await?;
    // The learner remembers everyone it saw; whoever it saw leave is listed as dead.
    for s in stats.iter().filter(|s| s.role == Role::Learner.to_string()) {
        for name in s.metrics.keys().filter_map(|k| k.strip_prefix("members/")) {
            by_name.entry(name.to_string()).or_insert_with(|| dead(name));
        }
    }
    for name in previous.keys() {
        by_name.entry(name.clone()).or_insert_with(|| dead(name));
    }
    for s in stats {
        let name = format!("{}/{}", s.role, s.id);
        let rates = RATES
            .iter()
            .filter(|(counter, _)| s.metrics.contains_key(*counter))
            .map(|(counter, rate)| {
                let now = s.get(counter);
                let per_s = match previous.get(&name).and_then(|p| p.stats.as_ref()) {
                    Some(p) if dt > 0.0 => (now - p.get(counter)) / dt,
                    _ => now / s.uptime_s.max(1e-9),
                };
                (rate.to_string(), per_s)
            })
            .collect();
        by_name.insert(name.clone(), Process { name, alive: false, stats: Some(s), rates });
    }
    for p in by_name.values_mut() {
        p.alive = living.contains(&p.name);
    }
    Ok(by_name.into_values().collect())
}

fn dead(name: &str) -> Process {
    Process { name: name.to_string(), alive: false, stats: None, rates: BTreeMap::new() }
}

/// Sum of every metric named `…/refused` or `…/rejected`.
fn refusals(s: &RoleStats) -> f64 {
    s.metrics.iter().filter(|(k, _)| k.ends_with("/refused") || k.ends_with("/rejected")).map(|(_, v)| v).sum()
}

/// The table a person reads.
pub fn table(processes: &[Process]) -> String {
    let mut out = format!(
        "{:<32} {:>5} {:<12} {:>7} {:>7} {:>9} {:>9} {:>6} {:>8} {:>8} {:>8} {:>8} {:>7}  {}\n",
        "process",
        "alive",
        "host",
        "pid",
        "version",
        "episodes/s",
        "recons/s",
        "queue",
        "p50 ms",
        "p99 ms",
        "entropy",
        "kl",
        "refused",
        "val ANT"
    );
    for p in processes {
        let Some(s) = &p.stats else {
            out.push_str(&format!("{:<32} {:>5}  (no answer)\n", p.name, if p.alive { "yes" } else { "DEAD" }));
            continue;
        };
        let queue = s.get("intake/queued") + s.get("recon/queue_depth");
        let ant: Vec<String> =
            s.metrics.iter().filter_map(|(k, v)| k.strip_prefix("eval/ant/").map(|c| format!("{c} {v:.2}"))).collect();
        out.push_str(&format!(
            "{:<32} {:>5} {:<12} {:>7} {:>7} {:>9.1} {:>9.1} {:>6} {:>8.1} {:>8.1} {:>8.3} {:>8.4} {:>7}  {}\n",
            p.name,
            if p.alive { "yes" } else { "DEAD" },
            s.host.chars().take(12).collect::<String>(),
            s.labels.get("pid").map_or("-", String::as_str),
            s.version,
            p.rates.get("episodes_per_s").copied().unwrap_or(0.0),
            p.rates.get("recons_per_s").copied().unwrap_or(0.0),
            queue,
            s.get("recon/latency_p50_ms"),
            s.get("recon/latency_p99_ms"),
            s.get("losses/entropy"),
            s.get("losses/approx_kl"),
            refusals(s),
            ant.join(", ")
        ));
    }
    out
}

/// The learner's curve so far: (seconds since the monitor started, episodes, entropy).
type Curve = Vec<(f64, f64, f64)>;

/// Runs the monitor.
pub fn run(args: MonitorArgs) -> Result<()> {
    let keys = Keys::new(&args.zenoh.run)?;
    let rt = tokio::runtime::Builder::new_multi_thread().enable_all().build()?;
    rt.block_on(async {
        let session = open(&(&args.zenoh).into()).await?;
        let started = Instant::now();
        let mut previous = BTreeMap::new();
        let mut last = Instant::now();
        let mut curve: Curve = Vec::new();
        let interval = Duration::from_secs_f64(args.interval.max(0.1));
        let redraw = std::io::stdout().is_terminal() && !args.json;
        loop {
            let dt = if previous.is_empty() { 0.0 } else { last.elapsed().as_secs_f64() };
            last = Instant::now();
            let now = snapshot(&session, &keys, &previous, dt).await?;
            if let Some(s) = now.iter().find_map(|p| p.stats.as_ref().filter(|s| s.role == "learner")) {
                curve.push((started.elapsed().as_secs_f64(), s.get("charts/episodes"), s.get("losses/entropy")));
            }
            if args.json {
                println!("{}", serde_json::to_string(&now)?);
            } else {
                if redraw {
                    print!("\x1b[2J\x1b[H");
                }
                println!("run {}  ({} processes)\n{}", args.zenoh.run, now.len(), table(&now));
            }
            previous = now.into_iter().map(|p| (p.name.clone(), p)).collect();
            if args.once {
                break;
            }
            tokio::select! {
                _ = tokio::time::sleep(interval) => {}
                _ = crate::cgm::shutdown_signal() => break,
            }
        }
        if let Some(path) = &args.plot {
            crate::plot::plot_learner_curve(&curve, path)?;
        }
        session.close().await.map_err(|e| anyhow::anyhow!("zenoh close: {e}"))?;
        Ok(())
    })
}
