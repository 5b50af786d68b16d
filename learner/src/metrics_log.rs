//! `metrics.jsonl` beside the checkpoint: one JSON object per PPO update (`"kind":"update"`)
//! and per val evaluation recorded (`"kind":"eval"`), appended as they happen, so training can
//! be plotted elsewhere (pandas, gnuplot, a notebook) without Zenoh. A resumed run appends.

use std::{
    fs::{File, OpenOptions},
    io::Write,
    path::{Path, PathBuf},
    sync::Mutex,
};

use serde::Serialize;

use crate::{checkpoint::EvalPoint, ppo::UpdateStats};

/// The file's name in the checkpoint directory.
pub const METRICS_FILE: &str = "metrics.jsonl";

/// The open log; a write error is logged once and the run goes on without it.
pub struct MetricsLog {
    path: PathBuf,
    file: Mutex<Option<File>>,
}

#[derive(Serialize)]
struct UpdateLine<'a> {
    kind: &'static str,
    version: u64,
    episodes: u64,
    steps: u64,
    train_seconds: f64,
    #[serde(flatten)]
    losses: &'a UpdateStats,
}

#[derive(Serialize)]
struct EvalLine<'a> {
    kind: &'static str,
    categories: &'a [String],
    #[serde(flatten)]
    point: &'a EvalPoint,
}

impl MetricsLog {
    /// Appends to `dir/metrics.jsonl` (created if absent).
    pub fn open(dir: &Path) -> Self {
        let path = dir.join(METRICS_FILE);
        let file = std::fs::create_dir_all(dir)
            .and_then(|()| OpenOptions::new().create(true).append(true).open(&path))
            .map_err(|e| tracing::warn!(path = %path.display(), error = %e, "no metrics log"))
            .ok();
        MetricsLog { path, file: Mutex::new(file) }
    }

    /// Logs one update.
    pub fn update(&self, version: u64, episodes: u64, steps: u64, train_seconds: f64, losses: &UpdateStats) {
        self.line(&UpdateLine { kind: "update", version, episodes, steps, train_seconds, losses });
    }

    /// Logs one recorded evaluation.
    pub fn eval(&self, categories: &[String], point: &EvalPoint) {
        self.line(&EvalLine { kind: "eval", categories, point });
    }

    fn line(&self, value: &impl Serialize) {
        let mut file = self.file.lock().expect("metrics log lock");
        let Some(f) = file.as_mut() else { return };
        let mut text = serde_json::to_string(value).expect("metrics serialise");
        text.push('\n');
        if let Err(e) = f.write_all(text.as_bytes()) {
            tracing::warn!(path = %self.path.display(), error = %e, "metrics log write failed; no more lines");
            *file = None;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn updates_and_evaluations_are_one_json_object_per_line_appended_across_runs() {
        let dir = tempfile::tempdir().unwrap();
        let losses = UpdateStats { entropy: 2.5, steps: 48, ..UpdateStats::default() };
        MetricsLog::open(dir.path()).update(1, 24, 48, 0.5, &losses);
        let resumed = MetricsLog::open(dir.path());
        let point = EvalPoint { episodes: 24, version: 1, ant: vec![0.8], ant_ci95: vec![0.1] };
        resumed.eval(&["ship".to_string()], &point);
        let text = std::fs::read_to_string(dir.path().join(METRICS_FILE)).unwrap();
        let lines: Vec<serde_json::Value> = text.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
        assert_eq!(lines.len(), 2);
        assert_eq!((lines[0]["kind"].as_str(), lines[0]["version"].as_u64()), (Some("update"), Some(1)));
        assert_eq!(lines[0]["entropy"], 2.5);
        assert_eq!((lines[1]["kind"].as_str(), lines[1]["ant"][0].as_f64()), (Some("eval"), Some(0.8)));
        assert_eq!(lines[1]["categories"][0], "ship");
    }
}
