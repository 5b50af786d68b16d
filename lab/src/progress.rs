//! What `diffvas train` says of a running training, from the learner's stats: episodes, their
//! rate, the policy version and phase, the latest val ANT per category and the time left. On a
//! terminal it is a bar's message; anywhere else (a file, `nohup`, a service manager) the same
//! facts come as a log line at a steady interval, so a piped run is never silent.

use std::{
    io::IsTerminal,
    time::{Duration, Instant},
};

use diffvas_common::msg::RoleStats;
use indicatif::{ProgressBar, ProgressStyle};

/// Seconds between progress lines off a terminal, unless `train --progress-every` says otherwise.
pub const LINE_EVERY_S: f64 = 20.0;

/// A bar over `len` episodes drawn with `template` on a terminal; anywhere else a log line of
/// its message and position every [`LINE_EVERY_S`] until it is finished or dropped, so that an
/// evaluation whose output goes to a file is not silent for its minutes.
pub fn episodes_bar(len: u64, template: &str) -> ProgressBar {
    let bar = ProgressBar::new(len);
    bar.set_style(ProgressStyle::with_template(template).expect("valid template"));
    if !std::io::stderr().is_terminal() {
        let bar = bar.downgrade();
        std::thread::spawn(move || {
            loop {
                std::thread::sleep(Duration::from_secs_f64(LINE_EVERY_S));
                match bar.upgrade() {
                    Some(bar) if !bar.is_finished() => {
                        let (done, of) = (bar.position(), bar.length().unwrap_or(0));
                        tracing::info!("progress: {} {done}/{of} episodes", bar.message().trim());
                    }
                    _ => break,
                }
            }
        });
    }
    bar
}

/// Episodes/s over the last this long (the rate of a training shifts as actors tune up).
const RATE_WINDOW: Duration = Duration::from_secs(60);

/// The learner's progress as it was last seen.
pub struct Progress {
    total: u64,
    categories: Vec<String>,
    /// (when, episodes) of recent readings, oldest first.
    readings: Vec<(Instant, f64)>,
    latest: Option<RoleStats>,
}

impl Progress {
    /// Follows a training of `total` episodes whose val curve covers `categories`.
    pub fn new(total: u64, categories: &[String]) -> Self {
        Progress { total, categories: categories.to_vec(), readings: Vec::new(), latest: None }
    }

    /// Takes a new reading of the learner's stats.
    pub fn observe(&mut self, stats: RoleStats, now: Instant) {
        self.readings.push((now, stats.get("charts/episodes")));
        let recent = self.readings.iter().position(|(at, _)| now.duration_since(*at) <= RATE_WINDOW).unwrap_or(0);
        self.readings.drain(..recent);
        self.latest = Some(stats);
    }

    /// Episodes the training runs for.
    pub fn total(&self) -> u64 {
        self.total
    }

    /// Episodes learned from so far.
    pub fn episodes(&self) -> u64 {
        self.latest.as_ref().map_or(0, |s| s.get("charts/episodes") as u64)
    }

    /// Episodes per second over the recent readings (`None` before two readings apart).
    pub fn rate(&self) -> Option<f64> {
        let (first, last) = (self.readings.first()?, self.readings.last()?);
        let dt = last.0.duration_since(first.0).as_secs_f64();
        (dt > 0.0).then(|| (last.1 - first.1) / dt)
    }

    /// The facts after the episode count: rate, version and phase, val ANT, time left.
    pub fn summary(&self) -> String {
        let Some(s) = &self.latest else { return "waiting for the learner".into() };
        let rate = self.rate().filter(|r| *r > 0.0);
        let mut out = match rate {
            Some(r) => format!("{r:.1} episodes/s"),
            None => "- episodes/s".into(),
        };
        let phase = if s.get("learner/supervised") > 0.0 { "supervised" } else { "PPO" };
        out.push_str(&format!(", v{} ({phase})", s.version));
        let val: Vec<String> = self
            .categories
            .iter()
            .filter_map(|c| s.metrics.get(&format!("eval/ant/{c}")).map(|a| format!("{c} {a:.2}")))
            .collect();
        if !val.is_empty() {
            out.push_str(&format!(", val ANT {} (v{})", val.join(" "), s.get("eval/version")));
        }
        if let Some(r) = rate {
            let left = self.total.saturating_sub(self.episodes()) as f64 / r;
            out.push_str(&format!(", ~{} left", minutes(left)));
        }
        out
    }

    /// One log line: the episode count, then [`Progress::summary`].
    pub fn line(&self) -> String {
        let e = self.episodes();
        let pct = 100.0 * e as f64 / self.total.max(1) as f64;
        format!("{e}/{} episodes ({pct:.0}%), {}", self.total, self.summary())
    }
}

fn minutes(seconds: f64) -> String {
    if seconds < 90.0 { format!("{seconds:.0} s") } else { format!("{:.1} min", seconds / 60.0) }
}

#[cfg(test)]
mod tests {
    use diffvas_common::keys::Role;

    use super::*;

    fn learner(episodes: f64, version: u64, supervised: bool) -> RoleStats {
        let mut s = RoleStats::new(Role::Learner, "learner-0", Instant::now())
            .metric("charts/episodes", episodes)
            .metric("learner/supervised", f64::from(u8::from(supervised)));
        s.version = version;
        s
    }

    #[test]
    fn a_line_says_episodes_rate_version_phase_val_and_time_left() {
        let cats = ["ship".to_string(), "plane".to_string()];
        let mut p = Progress::new(1000, &cats);
        assert_eq!(p.line(), "0/1000 episodes (0%), waiting for the learner");
        let t0 = Instant::now();
        p.observe(learner(100.0, 2, true), t0);
        assert_eq!(p.line(), "100/1000 episodes (10%), - episodes/s, v2 (supervised)");
        let later = learner(300.0, 6, false).with_ant(&cats, &[1.234, 0.5]).metric("eval/version", 4.0);
        p.observe(later, t0 + Duration::from_secs(10));
        assert_eq!(
            p.line(),
            "300/1000 episodes (30%), 20.0 episodes/s, v6 (PPO), val ANT ship 1.23 plane 0.50 (v4), ~35 s left"
        );
    }

    #[test]
    fn the_rate_follows_the_last_minute() {
        let mut p = Progress::new(100_000, &[]);
        let t0 = Instant::now();
        p.observe(learner(0.0, 0, false), t0);
        p.observe(learner(10_000.0, 1, false), t0 + Duration::from_secs(100));
        p.observe(learner(10_100.0, 1, false), t0 + Duration::from_secs(150));
        // The reading at 0 s has left the window; the one at 100 s is the oldest kept.
        assert_eq!(p.rate(), Some(2.0));
    }
}
