//! `diffvas monitor`: every process of a run, live, through Zenoh queries only — each
//! process's stats (`diffvas/<run>/stats/**`), liveliness tokens for who is alive, and the
//! learner's memory of who has left (its `members/<role>/<id>` metrics), so a process that
//! died is still listed. Each snapshot waits for every living process to answer (`--wait`).
//! `--once --json` prints one snapshot for scripts; `--plot` draws what the view collected.

use std::{
    collections::{BTreeMap, BTreeSet},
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

use diffvas_viz::plot::{Panel, Point, Series, plot};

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
    /// Longest a snapshot waits for every living process to answer; those that have not are
    /// shown as alive without an answer.
    #[arg(long, default_value_t = 5.0)]
    wait: f64,
    /// Also draw the learner's episodes collected so far (against seconds) into this PNG on
    /// exit (Ctrl-C) or after --once.
    #[arg(long)]
    plot: Option<PathBuf>,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

/// One process as the monitor sees it (in JSON also `alive`, what scripts read: not dead).
#[derive(Clone, Debug)]
pub struct Process {
    /// `<role>/<id>`.
    pub name: String,
    /// Answering, alive without an answer in time, or dead.
    pub state: State,
    /// Its stats, when it answered (absent for one that died).
    pub stats: Option<RoleStats>,
    /// Rates since the previous snapshot (or since it started), per second.
    pub rates: BTreeMap<String, f64>,
}

impl Process {
    /// Alive now: it answered, or holds its liveliness token, or the learner sees it.
    pub fn alive(&self) -> bool {
        self.state != State::Dead
    }
}

impl Serialize for Process {
    fn serialize<S: serde::Serializer>(&self, out: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        let mut p = out.serialize_struct("Process", 5)?;
        p.serialize_field("name", &self.name)?;
        p.serialize_field("alive", &self.alive())?;
        p.serialize_field("state", &self.state)?;
        p.serialize_field("stats", &self.stats)?;
        p.serialize_field("rates", &self.rates)?;
        p.end()
    }
}

/// Counters shown as rates.
const RATES: [(&str, &str); 3] =
    [("charts/episodes", "episodes_per_s"), ("recon/served", "recons_per_s"), ("charts/steps", "steps_per_s")];

/// Where a process stands in a snapshot.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum State {
    /// Alive, and its stats came.
    Answering,
    /// Alive (its token, or the learner, says so) but its stats did not come in time: busy, or
    /// not yet reachable from this session.
    NoAnswer,
    /// Gone: the learner saw it leave, or it answered an earlier snapshot and is gone now.
    Dead,
}

/// Who a snapshot waits for: alive by their liveliness tokens or by the learner's memory.
#[derive(Default)]
struct Roll {
    alive: BTreeSet<String>,
    left: BTreeSet<String>,
    stats: BTreeMap<String, RoleStats>,
}

impl Roll {
    /// Takes in one round of answers: stats, tokens, and the learner's members.
    fn take(&mut self, stats: Vec<RoleStats>, living: Vec<String>) {
        for s in stats {
            if s.role == Role::Learner.to_string() {
                for (k, v) in &s.metrics {
                    if let Some(name) = k.strip_prefix("members/") {
                        let set = if *v > 0.0 { &mut self.alive } else { &mut self.left };
                        set.insert(name.to_string());
                    }
                }
            }
            self.stats.insert(format!("{}/{}", s.role, s.id), s);
        }
        self.alive.extend(living);
    }

    /// Everyone alive has answered (and someone is there to have answered).
    fn complete(&self) -> bool {
        !self.stats.is_empty() && self.alive.iter().all(|n| self.stats.contains_key(n) || self.left.contains(n))
    }
}

/// Every process of the run now, dead ones included: queries until every living process has
/// answered or `wait` has passed (a session just opened does not reach every peer at once, and
/// a busy process answers late), so that one snapshot shows everyone who is there.
async fn snapshot(
    session: &Session,
    keys: &Keys,
    previous: &BTreeMap<String, Process>,
    dt: f64,
    wait: Duration,
) -> Result<Vec<Process>> {
    let deadline = Instant::now() + wait;
    let mut roll = Roll::default();
    loop {
        let round = deadline.saturating_duration_since(Instant::now()).clamp(Duration::from_millis(100), QUERY);
        roll.take(query_stats(session, &keys.stats_any(), round).await?, living(session, keys).await?);
        if roll.complete() || Instant::now() >= deadline {
            break;
        }
        tokio::time::sleep(RETRY).await;
    }
    let mut by_name: BTreeMap<String, Process> = BTreeMap::new();
    for name in roll.left.iter().chain(&roll.alive).chain(previous.keys()) {
        by_name.entry(name.clone()).or_insert_with(|| dead(name));
    }
    for (name, s) in roll.stats {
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
        by_name.insert(name.clone(), Process { name, state: State::Answering, stats: Some(s), rates });
    }
    for p in by_name.values_mut().filter(|p| p.stats.is_none()) {
        let alive = roll.alive.contains(&p.name) && !roll.left.contains(&p.name);
        p.state = if alive { State::NoAnswer } else { State::Dead };
    }
    Ok(by_name.into_values().collect())
}

/// Longest one stats query of a snapshot gathers replies.
const QUERY: Duration = Duration::from_secs(1);
/// Pause between rounds of a snapshot still missing someone.
const RETRY: Duration = Duration::from_millis(100);

fn dead(name: &str) -> Process {
    Process { name: name.to_string(), state: State::Dead, stats: None, rates: BTreeMap::new() }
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
            let why = if p.alive() { "yes    (no answer in time)" } else { "DEAD" };
            out.push_str(&format!("{:<32} {why:>5}\n", p.name));
            continue;
        };
        let queue = s.get("intake/queued") + s.get("recon/queue_depth");
        let ant: Vec<String> =
            s.metrics.iter().filter_map(|(k, v)| k.strip_prefix("eval/ant/").map(|c| format!("{c} {v:.2}"))).collect();
        out.push_str(&format!(
            "{:<32} {:>5} {:<12} {:>7} {:>7} {:>9.1} {:>9.1} {:>6} {:>8.1} {:>8.1} {:>8.3} {:>8.4} {:>7}  {}\n",
            p.name,
            if p.alive() { "yes" } else { "DEAD" },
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
        let wait = Duration::from_secs_f64(args.wait.max(0.1));
        let redraw = std::io::stdout().is_terminal() && !args.json;
        loop {
            let dt = if previous.is_empty() { 0.0 } else { last.elapsed().as_secs_f64() };
            last = Instant::now();
            let now = snapshot(&session, &keys, &previous, dt, wait).await?;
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
                _ = crate::roles::shutdown_signal() => break,
            }
        }
        if let Some(path) = &args.plot {
            plot(&learner_curve(&curve), path)?;
        }
        session.close().await.map_err(|e| anyhow::anyhow!("zenoh close: {e}"))?;
        Ok(())
    })
}

/// The learner's episodes learned from against seconds of monitoring (`--plot`).
fn learner_curve(curve: &[(f64, f64, f64)]) -> Panel {
    let points = curve.iter().map(|&(t, episodes, _)| Point { x: t, y: episodes, ci95: 0.0 }).collect();
    Panel {
        title: "learner".into(),
        x_label: "seconds monitored".into(),
        y_label: "episodes learned from".into(),
        series: vec![Series { name: "learner".into(), points }],
        categories: Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use diffvas_common::keys::Role;

    use super::*;

    fn stats(role: Role, id: &str, members: &[(&str, f64)]) -> RoleStats {
        let mut s = RoleStats::new(role, id, Instant::now());
        for (name, alive) in members {
            s.metrics.insert(format!("members/{name}"), *alive);
        }
        s
    }

    #[test]
    fn a_snapshot_is_complete_once_everyone_alive_has_answered() {
        let mut roll = Roll::default();
        assert!(!roll.complete(), "nobody has answered yet");
        // The learner answers first (the session reaches it first) and names who is alive.
        let learner = stats(Role::Learner, "learner-0", &[("actor/actor-0", 1.0), ("actor/actor-1", 0.0)]);
        roll.take(vec![learner], vec!["learner/learner-0".into(), "diffusion-worker/diffusion-worker-0".into()]);
        assert!(!roll.complete(), "actor-0 and the worker are alive and silent");
        roll.take(vec![stats(Role::Actor, "actor-0", &[])], vec![]);
        assert!(!roll.complete(), "the worker is still silent");
        roll.take(vec![stats(Role::DiffusionWorker, "diffusion-worker-0", &[])], vec![]);
        assert!(roll.complete(), "actor-1 has left: nobody waits for it");
    }
}
