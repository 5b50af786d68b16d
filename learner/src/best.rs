//! The best validated version, kept beside the last as `<checkpoint>/best`: a policy checkpoint
//! (weights and `learner.json`, no optimiser: it evaluates, it does not resume) of the version
//! whose val evaluation scored highest so far. Evaluations arrive after the trainer has moved
//! on, so the trainer hands over the weights of each version an evaluator will judge, and the
//! few not yet judged are held here.

use std::{collections::BTreeMap, path::PathBuf};

use diffvas_common::record::{CheckpointError, module_bytes};

use crate::checkpoint::{self, EvalPoint, LearnerMeta};

/// Versions waiting for their evaluation at most (an evaluator that lags further loses the
/// oldest: it judges the newest it has, so older ones rarely come).
const PENDING: usize = 4;

/// The directory of the best version inside a checkpoint directory.
pub fn best_dir(checkpoint: &std::path::Path) -> PathBuf {
    checkpoint.join("best")
}

/// What a version is ranked by: its mean val ANT over the evaluated categories — every val
/// episode counts, so the choice rests on all of them (3 × 200 by default), not on one category.
pub fn score(point: &EvalPoint) -> f64 {
    point.ant.iter().sum::<f64>() / point.ant.len().max(1) as f64
}

/// Half-width of the 95% interval of [`score`], the categories' evaluations being independent.
pub fn score_ci95(point: &EvalPoint) -> f64 {
    point.ant_ci95.iter().map(|c| c * c).sum::<f64>().sqrt() / point.ant_ci95.len().max(1) as f64
}

/// The best version so far and the weights of versions awaiting their evaluation.
pub struct BestPolicy {
    dir: PathBuf,
    /// Version and score of what `dir` holds.
    best: Option<(u64, f64)>,
    /// Weights by version, with the metadata to write them under.
    pending: BTreeMap<u64, (LearnerMeta, Vec<u8>)>,
}

impl BestPolicy {
    /// Keeps the best of `checkpoint`'s versions in [`best_dir`]; one written by an earlier run
    /// of the same checkpoint (a resume) is the one to beat, scored by `history`.
    pub fn new(checkpoint: &std::path::Path, history: &[EvalPoint]) -> Self {
        let dir = best_dir(checkpoint);
        let best = checkpoint::read_meta(&dir)
            .ok()
            .and_then(|m| history.iter().find(|p| p.version == m.version).map(|p| (p.version, score(p))));
        BestPolicy { dir, best, pending: BTreeMap::new() }
    }

    /// The best version and its score, if any has been judged.
    pub fn best(&self) -> Option<(u64, f64)> {
        self.best
    }

    /// Holds the weights of `meta.version` until its evaluation arrives.
    pub fn offer(&mut self, meta: &LearnerMeta, model: &diffvas_common::nn::tcpm::Tcpm) {
        self.pending.insert(meta.version, (meta.clone(), module_bytes(model)));
        while self.pending.len() > PENDING {
            self.pending.pop_first();
        }
    }

    /// Judges an evaluation: a version that scores above the best so far (and whose weights
    /// are held) becomes the best, written with `history`. Returns whether it did.
    pub fn judge(&mut self, point: &EvalPoint, history: &[EvalPoint]) -> Result<bool, CheckpointError> {
        let held = self.pending.remove(&point.version);
        // Versions before it will not be judged any more (the evaluator judges in order).
        self.pending.retain(|&v, _| v > point.version);
        let s = score(point);
        if self.best.is_some_and(|(_, best)| best >= s) {
            return Ok(false);
        }
        let Some((mut meta, weights)) = held else {
            tracing::debug!(version = point.version, "evaluated a version whose weights were not kept");
            return Ok(false);
        };
        meta.history = history.to_vec();
        checkpoint::save_policy(&self.dir, &meta, &weights, None)?;
        tracing::info!(version = point.version, score = s, dir = %self.dir.display(), "a new best val ANT");
        self.best = Some((point.version, s));
        Ok(true)
    }
}

#[cfg(test)]
mod tests {
    use diffvas_common::{
        config::TrainConfig,
        nn::{device, tcpm::TcpmConfig},
    };

    use super::*;

    fn point(version: u64, ant: [f64; 2]) -> EvalPoint {
        EvalPoint { episodes: 10 * version, version, ant: ant.to_vec(), ant_ci95: vec![0.1, 0.1] }
    }

    #[test]
    fn the_score_is_the_mean_over_categories_with_its_interval() {
        let p = point(1, [0.5, 1.0]);
        assert_eq!(score(&p), 0.75);
        assert!((score_ci95(&p) - 0.02f64.sqrt() / 2.0).abs() < 1e-12, "{}", score_ci95(&p));
    }

    #[test]
    fn the_best_judged_version_is_written_and_a_resume_keeps_it_to_beat() {
        let dev = device::cpu();
        let cfg = TcpmConfig::new(4, 3).with_text_dim(8).with_d_model(16);
        let dir = tempfile::tempdir().unwrap();
        let meta = |version: u64| LearnerMeta { version, ..LearnerMeta::fresh(cfg.clone(), TrainConfig::default()) };
        let models: Vec<_> = (0..4).map(|_| cfg.init(&dev)).collect();
        let mut best = BestPolicy::new(dir.path(), &[]);
        for (v, m) in [0, 40, 80].into_iter().zip(&models) {
            best.offer(&meta(v), m);
        }
        let history = [point(0, [0.5, 0.5]), point(40, [0.75, 0.5]), point(80, [0.5, 0.625])];
        assert!(best.judge(&history[0], &history[..1]).unwrap());
        assert!(best.judge(&history[1], &history[..2]).unwrap(), "0.625 beats 0.5");
        assert!(!best.judge(&history[2], &history).unwrap(), "0.5625 does not beat 0.625");
        let (saved, m) = checkpoint::load_policy(&best_dir(dir.path()), &dev).unwrap();
        assert_eq!(m.version, 40);
        assert_eq!(module_bytes(&saved), module_bytes(&models[1]), "the weights of the version judged best");
        assert_eq!(m.history.len(), 2, "the val curve as it stood then");

        // A resumed run must beat 0.625; a better version whose weights were never held is not written.
        let mut resumed = BestPolicy::new(dir.path(), &history);
        assert_eq!(resumed.best(), Some((40, 0.625)));
        assert!(!resumed.judge(&point(120, [1.0, 1.0]), &history).unwrap());
        resumed.offer(&meta(160), &models[3]);
        assert!(resumed.judge(&point(160, [1.0, 1.0]), &history).unwrap());
        assert_eq!(checkpoint::read_meta(&best_dir(dir.path())).unwrap().version, 160);
    }
}
