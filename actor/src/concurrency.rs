//! How many episodes an actor keeps in flight, from the measured rate of the whole system
//! rather than a constant. More episodes in flight make bigger reconstruction batches and
//! policy forwards, until the workers saturate; past that, rounds only get longer. Where the
//! knee lies depends on the sampler, the number of workers and actors, and the machine, and it
//! moves while the learner competes for the same cores. So the actor hill-climbs: over each
//! window it reads how many reconstructions *all* workers served ([`WorkerRate`]), tries half
//! as many episodes again, keeps the change if the rate rose by more than the noise margin
//! and otherwise tries fewer, and after settling probes again now and then.
//!
//! The signal is the workers' total, not the actor's own steps: an actor that takes more of a
//! saturated worker's batches raises its own rate at the other actors' expense, so climbing on
//! its own rate ratchets one actor to the cap (measured: one actor at 64 in flight, the other
//! at 8). `episodes.concurrent` is where it starts, `episodes.concurrent_max` its cap.

use std::{
    collections::HashMap,
    time::{Duration, Instant},
};

use diffvas_common::{
    keys::{Keys, Role},
    msg::RoleStats,
    transport::{Session, query_stats},
};
use tokio::sync::watch;

/// A rate must rise by this share to count as better (two shared cores are noisy).
pub const GAIN: f64 = 0.05;

/// One measuring window.
pub const WINDOW: Duration = Duration::from_secs(4);

/// Windows spent at a settled value before probing again (the last one measures it).
pub const SETTLE: u32 = 8;

#[derive(Clone, Copy, Debug, PartialEq)]
enum Phase {
    /// The first window: measuring the starting value.
    Measure,
    /// Trying `current` against the reference, moving up or down.
    Probe { up: bool },
    /// At the best value found, for some windows.
    Settled { windows: u32 },
}

/// The hill climb over episodes in flight.
#[derive(Clone, Debug)]
pub struct ConcurrencyTuner {
    current: usize,
    max: usize,
    /// The reference: a value and its measured rate.
    best: (usize, f64),
    phase: Phase,
    /// Whether the probe down from the reference has been tried since the last measure.
    tried_down: bool,
}

impl ConcurrencyTuner {
    /// Starts at `start` (at least 1), never above `max`.
    pub fn new(start: usize, max: usize) -> Self {
        let max = max.max(1);
        let current = start.clamp(1, max);
        ConcurrencyTuner { current, max, best: (current, 0.0), phase: Phase::Measure, tried_down: false }
    }

    /// Episodes to keep in flight now.
    pub fn current(&self) -> usize {
        self.current
    }

    /// The end of a window measured at [`Self::current`], in which the system served `rate`
    /// (any unit, the same every window); returns the value to use from now on.
    pub fn window(&mut self, rate: f64) -> usize {
        match self.phase {
            // The last settled window measures the reference for the next probe.
            Phase::Measure => self.measured(rate),
            Phase::Settled { windows } if windows + 1 >= SETTLE => self.measured(rate),
            Phase::Settled { windows } => self.phase = Phase::Settled { windows: windows + 1 },
            Phase::Probe { up } => {
                if rate > self.best.1 * (1.0 + GAIN) {
                    self.best = (self.current, rate);
                    // Below a kept step up lies what was measured worse: no probe down then.
                    self.tried_down |= up;
                    self.probe(up);
                } else if up && !self.tried_down {
                    self.probe(false);
                } else {
                    self.settle();
                }
            }
        }
        self.current
    }

    /// `rate` was measured at the current value: the reference; probe upwards from it.
    fn measured(&mut self, rate: f64) {
        self.best = (self.current, rate);
        self.tried_down = false;
        self.probe(true);
    }

    /// Moves one step from the reference (×1.5 up, ×2/3 down), or settles at a bound.
    fn probe(&mut self, up: bool) {
        let from = self.best.0;
        let to = if up { (from * 3).div_ceil(2).min(self.max) } else { (from * 2 / 3).max(1) };
        if !up {
            self.tried_down = true;
        }
        if to == from {
            if up && !self.tried_down {
                self.probe(false)
            } else {
                self.settle()
            }
            return;
        }
        self.current = to;
        self.phase = Phase::Probe { up };
    }

    fn settle(&mut self) {
        self.current = self.best.0;
        self.phase = Phase::Settled { windows: 0 };
    }
}

/// Reconstructions per second served by all of the run's workers, one reading per
/// [`WINDOW`], from their stats (`recon/served`); `None` while no worker answers.
pub struct WorkerRate {
    rx: watch::Receiver<Option<f64>>,
    task: tokio::task::JoinHandle<()>,
}

impl WorkerRate {
    /// Starts reading on `session`.
    pub fn start(session: &Session, keys: &Keys) -> Self {
        let (tx, rx) = watch::channel(None);
        let (session, selector) = (session.clone(), keys.stats_of(Role::DiffusionWorker));
        let task = tokio::spawn(async move {
            let mut last: Option<(Served, Instant)> = None;
            let mut tick = tokio::time::interval(WINDOW);
            loop {
                tick.tick().await;
                let Ok(stats) = query_stats(&session, &selector, WINDOW / 2).await else { continue };
                let served = Served::of(&stats);
                if served.is_empty() {
                    continue;
                }
                let now = Instant::now();
                if let Some(rate) = last.as_ref().and_then(|(before, at)| served.rate_since(before, *at, now))
                    && tx.send(Some(rate)).is_err()
                {
                    return;
                }
                last = Some((served, now));
            }
        });
        WorkerRate { rx, task }
    }

    /// The newest window's rate, once per window (`None` between readings).
    pub fn fresh(&mut self) -> Option<f64> {
        if self.rx.has_changed().unwrap_or(false) { *self.rx.borrow_and_update() } else { None }
    }
}

/// Each worker's served count at one reading, by instance id.
struct Served(HashMap<String, f64>);

impl Served {
    /// From stats replies; counts that are not finite and non-negative are left out (they come
    /// from the network).
    fn of(stats: &[RoleStats]) -> Self {
        Served(
            stats
                .iter()
                .map(|s| (s.id.clone(), s.get("recon/served")))
                .filter(|(_, n)| n.is_finite() && *n >= 0.0)
                .collect(),
        )
    }

    fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// Served per second between `before` (read at `then`) and this (read at `now`), from the
    /// workers present in both readings whose count did not fall (a restart); `None` if there
    /// is none. A worker missing from one reading (a late reply) thus adds nothing, instead
    /// of its whole count at its return.
    fn rate_since(&self, before: &Served, then: Instant, now: Instant) -> Option<f64> {
        let gains: Vec<f64> =
            self.0.iter().filter_map(|(id, &n)| before.0.get(id).filter(|&&b| n >= b).map(|&b| n - b)).collect();
        let dt = now.duration_since(then).as_secs_f64();
        (!gains.is_empty() && dt > 0.0).then(|| gains.iter().sum::<f64>() / dt)
    }
}

impl Drop for WorkerRate {
    fn drop(&mut self) {
        self.task.abort();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Runs the tuner against a rate curve for `windows` windows.
    fn climb(start: usize, max: usize, rate: impl Fn(usize) -> f64, windows: usize) -> Vec<usize> {
        let mut t = ConcurrencyTuner::new(start, max);
        let mut visited = Vec::new();
        for _ in 0..windows {
            visited.push(t.current());
            t.window(rate(t.current()));
        }
        visited
    }

    /// Workers that saturate: 500 reconstructions/s at most, half of it at 8 in flight.
    fn saturating(c: usize) -> f64 {
        500.0 * c as f64 / (c as f64 + 8.0)
    }

    /// The value most windows of the last two settle periods were spent at.
    fn settled(visited: &[usize]) -> usize {
        let tail = &visited[visited.len() - 2 * SETTLE as usize..];
        let count = |v: usize| tail.iter().filter(|&&c| c == v).count();
        let mode = *tail.iter().max_by_key(|&&v| count(v)).unwrap();
        assert!(count(mode) >= SETTLE as usize, "never settled: {visited:?}");
        mode
    }

    #[test]
    fn it_climbs_to_the_knee_of_a_saturating_curve_and_stays_near_it() {
        let visited = climb(2, 256, saturating, 48);
        let settled = settled(&visited);
        // From 62 to 93 in flight gains under 5% (442.8 → 460.4): the climb stops at 62, far
        // below the cap, after the probe to 93 failed — and comes back to 62 after re-probing.
        assert_eq!(settled, 62, "{visited:?}");
        assert!(visited.iter().all(|&c| c <= 93), "{visited:?}");
        // On the way up no probe goes below a kept step (41, 27, … were measured worse).
        assert_eq!(visited[..11], [2, 3, 5, 8, 12, 18, 27, 41, 62, 93, 62], "{visited:?}");
    }

    #[test]
    fn it_comes_down_when_more_in_flight_is_slower() {
        // Best at 4: each episode past it costs 10% (contention).
        let peaked = |c: usize| 100.0 * c.min(4) as f64 * 0.9f64.powi(c.saturating_sub(4) as i32);
        let visited = climb(16, 64, peaked, 40);
        assert_eq!(settled(&visited), 4, "{visited:?}");
    }

    #[test]
    fn a_flat_curve_keeps_the_start_and_the_cap_holds() {
        let visited = climb(8, 64, |_| 300.0, 30);
        assert_eq!(settled(&visited), 8, "{visited:?}");
        let capped = climb(8, 10, saturating, 20);
        assert!(capped.iter().all(|&c| c <= 10), "{capped:?}");
        assert_eq!(ConcurrencyTuner::new(0, 0).current(), 1);
    }

    fn stats(served: &[(&str, f64)]) -> Vec<RoleStats> {
        served
            .iter()
            .map(|&(id, n)| RoleStats::new(Role::DiffusionWorker, id, Instant::now()).metric("recon/served", n))
            .collect()
    }

    #[test]
    fn the_rate_counts_only_what_workers_present_in_both_readings_served() {
        let t0 = Instant::now();
        let t1 = t0 + Duration::from_secs(4);
        let before = Served::of(&stats(&[("w0", 1000.0), ("w1", 5000.0)]));
        let both = Served::of(&stats(&[("w0", 1400.0), ("w1", 5800.0)]));
        assert_eq!(both.rate_since(&before, t0, t1), Some(300.0));
        // w1's reply came late: it adds nothing now, not its whole count when it is back.
        let one = Served::of(&stats(&[("w0", 1400.0)]));
        assert_eq!(one.rate_since(&before, t0, t1), Some(100.0));
        // A restarted worker (its count fell) and a non-finite count are left out.
        let odd = Served::of(&stats(&[("w0", 1400.0), ("w1", 20.0), ("w2", f64::NAN)]));
        assert_eq!(odd.rate_since(&before, t0, t1), Some(100.0));
        assert_eq!(Served::of(&stats(&[("w9", 10.0)])).rate_since(&before, t0, t1), None);
        assert!(Served::of(&stats(&[("w0", f64::INFINITY)])).is_empty());
    }
}
