//! Policy checkpoints: a directory with `policy-v<N>.bpk` (burnpack), `optimizer-v<N>.bin`
//! (Adam state) and `learner.json`, which names them and is written last. Each file is written
//! atomically and the old version's files are removed only after `learner.json` points to
//! the new ones, so a crash at any moment leaves one whole checkpoint.

use std::path::{Path, PathBuf};

use burn::prelude::Device;
use serde::{Deserialize, Serialize};

use diffvas_common::{
    config::TrainConfig,
    msg::{Evaluation, validate::Validated},
    nn::tcpm::{Tcpm, TcpmConfig},
    record::{
        CheckpointError, Checksums, load_module, module_bytes, read, read_json_meta, read_summed, write, write_summed,
    },
    rung::Rung,
};

/// Format version of `learner.json`.
pub const FORMAT: u32 = 2;

/// One periodic evaluation on the val split (from an evaluator's [`Evaluation`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalPoint {
    /// Episodes learned from when it ran.
    pub episodes: u64,
    /// Policy version evaluated.
    pub version: u64,
    /// ANT per category, in `schedule.eval_categories` order.
    pub ant: Vec<f64>,
    /// Half-widths of their 95% confidence intervals.
    #[serde(default)]
    pub ant_ci95: Vec<f64>,
}

impl From<&Validated<Evaluation>> for EvalPoint {
    fn from(e: &Validated<Evaluation>) -> Self {
        EvalPoint { episodes: e.episodes, version: e.version, ant: e.ant.clone(), ant_ci95: e.ant_ci95.clone() }
    }
}

/// Contents of `learner.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LearnerMeta {
    /// [`FORMAT`].
    pub format: u32,
    /// Policy version (+1 per PPO update; a resume skips past what the stopped run published).
    pub version: u64,
    /// Episodes learned from.
    pub episodes: u64,
    /// Environment steps learned from.
    pub steps: u64,
    /// Trajectories dropped for policy lag.
    pub dropped_stale: u64,
    /// Wall-clock seconds trained, over all resumes.
    pub train_seconds: f64,
    /// The network's hyper-parameters.
    pub model: TcpmConfig,
    /// The training configuration.
    pub train: TrainConfig,
    /// The ladder rung it trains ([`TrainConfig::rung`]), for whoever runs the network.
    pub rung: Rung,
    /// Evaluations so far.
    pub history: Vec<EvalPoint>,
    /// Weights file, relative to the directory.
    pub policy_file: String,
    /// Optimiser file, relative to the directory.
    pub optimizer_file: String,
    /// CRC-32 of the weights and optimiser files.
    #[serde(default)]
    pub checksums: Checksums,
}

impl LearnerMeta {
    /// The metadata of a run that has not trained yet.
    pub fn fresh(model: TcpmConfig, train: TrainConfig) -> Self {
        LearnerMeta {
            format: FORMAT,
            version: 0,
            episodes: 0,
            steps: 0,
            dropped_stale: 0,
            train_seconds: 0.0,
            model,
            rung: train.rung(),
            train,
            history: Vec::new(),
            policy_file: String::new(),
            optimizer_file: String::new(),
            checksums: Checksums::new(),
        }
    }
}

/// Writes `model` and `optimizer` as version `meta.version`, then `learner.json`, then
/// removes the previous version's files.
pub fn save(dir: &Path, meta: &LearnerMeta, model: &Tcpm, optimizer: &[u8]) -> Result<(), CheckpointError> {
    save_policy(dir, meta, &module_bytes(model), Some(optimizer))
}

/// [`save`] from the weights' bytes; without an optimiser state the checkpoint evaluates but
/// does not resume (as the shipped planners).
pub fn save_policy(
    dir: &Path,
    meta: &LearnerMeta,
    weights: &[u8],
    optimizer: Option<&[u8]>,
) -> Result<(), CheckpointError> {
    std::fs::create_dir_all(dir).map_err(|source| CheckpointError::Io { path: dir.to_path_buf(), source })?;
    let previous = read_meta(dir).ok();
    let mut meta = meta.clone();
    meta.policy_file = format!("policy-v{}.bpk", meta.version);
    meta.optimizer_file = if optimizer.is_some() { format!("optimizer-v{}.bin", meta.version) } else { String::new() };
    meta.checksums.clear();
    write_summed(dir, &meta.policy_file, weights, &mut meta.checksums)?;
    if let Some(optimizer) = optimizer {
        write_summed(dir, &meta.optimizer_file, optimizer, &mut meta.checksums)?;
    }
    write(&dir.join("learner.json"), &serde_json::to_vec_pretty(&meta).expect("metadata serialises"))?;
    if let Some(old) = previous {
        for f in [old.policy_file, old.optimizer_file] {
            if !f.is_empty() && f != meta.policy_file && f != meta.optimizer_file {
                let _ = std::fs::remove_file(dir.join(f));
            }
        }
    }
    Ok(())
}

/// Reads `learner.json` of a checkpoint directory.
pub fn read_meta(dir: &Path) -> Result<LearnerMeta, CheckpointError> {
    read_json_meta(&meta_path(dir), "policy", |m: &LearnerMeta| m.format, FORMAT)
}

/// Loads the policy of a checkpoint onto `device`.
pub fn load_policy(dir: &Path, device: &Device) -> Result<(Tcpm, LearnerMeta), CheckpointError> {
    let meta = read_meta(dir)?;
    let path = dir.join(&meta.policy_file);
    meta.model.check().map_err(|why| CheckpointError::corrupt(&meta_path(dir), format!("model: {why}")))?;
    let model = load_module(meta.model.init(device), read_summed(dir, &meta.policy_file, &meta.checksums)?, &path)?;
    Ok((model, meta))
}

/// The weights a fresh run starts from (`[model] init_from`): those of the checkpoint in `dir`,
/// refused unless its network has the shape this run builds. A network trained under uniform
/// cost starts a run under travel cost with its travel inputs at zero weight
/// ([`Tcpm::with_travel_inputs`]).
pub fn load_initial_weights(dir: &Path, expected: &TcpmConfig, device: &Device) -> Result<Tcpm, CheckpointError> {
    let (model, meta) = load_policy(dir, device)?;
    let model = if meta.model.same_network(expected) {
        model
    } else if meta.model.widens_to(expected) {
        tracing::info!(dir = %dir.display(), "a uniform-cost network: its travel inputs start at zero weight");
        model.with_travel_inputs()
    } else {
        return Err(CheckpointError::corrupt(
            &meta_path(dir),
            format!("its network {:?} is not this run's {:?}: init_from needs the same shape", meta.model, expected),
        ));
    };
    tracing::info!(dir = %dir.display(), episodes = meta.episodes, "starting from a trained policy's weights");
    Ok(model)
}

/// The optimiser state of a checkpoint.
pub fn load_optimizer(dir: &Path, meta: &LearnerMeta) -> Result<Vec<u8>, CheckpointError> {
    read_summed(dir, &meta.optimizer_file, &meta.checksums)
}

/// Path of `learner.json` in `dir`, for messages.
pub fn meta_path(dir: &Path) -> PathBuf {
    dir.join("learner.json")
}

/// Path of `published.json` in `dir`: the newest version the learner ever let out.
fn published_path(dir: &Path) -> PathBuf {
    dir.join("published.json")
}

/// Records, atomically and before the weights go out, that `version` is published: whatever
/// crashes follow, a resumed learner starts past it.
pub fn record_published(dir: &Path, version: u64) -> Result<(), CheckpointError> {
    write(&published_path(dir), format!("{{\"version\": {version}}}\n").as_bytes())
}

/// The newest version recorded as published in `dir`, if any (a checkpoint written before the
/// record existed has none).
pub fn published(dir: &Path) -> Result<Option<u64>, CheckpointError> {
    let path = published_path(dir);
    if !path.exists() {
        return Ok(None);
    }
    #[derive(Deserialize)]
    struct Published {
        version: u64,
    }
    let p: Published = serde_json::from_slice(&read(&path)?)
        .map_err(|e| CheckpointError::corrupt(&path, format!("not a published-version record: {e}")))?;
    Ok(Some(p.version))
}

/// The version a resumed learner continues at: one past the newest it ever published (its
/// record), so that every version actors hold is one it published, however many crashes came
/// between checkpoints. Without a record (an older checkpoint) it falls back to one past
/// `saved + checkpoint_every`, the most the stopped run published if it crashed once.
pub fn version_after_resume(saved: u64, checkpoint_every: u64, published: Option<u64>) -> u64 {
    published.map_or(saved + checkpoint_every, |p| p.max(saved)) + 1
}

/// Removes the temporary files a process killed mid-write left in `dir` (`.<name>.<pid>.tmp`,
/// [`diffvas_common::record::write_atomic`]); returns how many. Only one learner writes a
/// checkpoint directory, so none of them is being written now.
pub fn remove_leftovers(dir: &Path) -> usize {
    let Ok(entries) = std::fs::read_dir(dir) else { return 0 };
    entries
        .filter_map(Result::ok)
        .filter(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            name.starts_with('.') && name.ends_with(".tmp") && e.path().is_file()
        })
        .filter(|e| std::fs::remove_file(e.path()).is_ok())
        .count()
}

#[cfg(test)]
mod tests {
    use super::*;
    use diffvas_common::nn::{device, tcpm::TRAVEL_FEATURES};

    fn meta(version: u64, model: TcpmConfig) -> LearnerMeta {
        LearnerMeta { version, episodes: 10 * version, ..LearnerMeta::fresh(model, TrainConfig::default()) }
    }

    #[test]
    fn a_new_version_replaces_the_old_and_truncation_is_reported() {
        let dev = device::cpu();
        let cfg = TcpmConfig::new(4, 3).with_text_dim(8).with_d_model(16);
        let dir = tempfile::tempdir().unwrap();
        save(dir.path(), &meta(1, cfg.clone()), &cfg.init(&dev), b"adam-1").unwrap();
        save(dir.path(), &meta(2, cfg.clone()), &cfg.init(&dev), b"adam-2").unwrap();
        let (_, m) = load_policy(dir.path(), &dev).unwrap();
        assert_eq!(m.version, 2);
        assert_eq!(load_optimizer(dir.path(), &m).unwrap(), b"adam-2");
        let mut files: Vec<String> =
            std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
        files.sort();
        assert_eq!(files, ["learner.json", "optimizer-v2.bin", "policy-v2.bpk"]);
        let weights = dir.path().join("policy-v2.bpk");
        let bytes = std::fs::read(&weights).unwrap();
        let mut flipped = bytes.clone();
        flipped[bytes.len() / 2] ^= 0x01;
        std::fs::write(&weights, &flipped).unwrap();
        let err = load_policy(dir.path(), &dev).unwrap_err().to_string();
        assert!(err.contains("policy-v2.bpk") && err.contains("checksum mismatch"), "{err}");
        std::fs::write(&weights, &bytes[..bytes.len() / 2]).unwrap();
        let err = load_policy(dir.path(), &dev).unwrap_err().to_string();
        assert!(err.contains("policy-v2.bpk"), "{err}");
    }

    #[test]
    fn a_run_starts_from_a_checkpoint_of_its_own_shape_only() {
        let dev = device::cpu();
        let cfg = TcpmConfig::new(4, 3).with_text_dim(8).with_d_model(16);
        let dir = tempfile::tempdir().unwrap();
        let trained = cfg.init(&dev);
        save(dir.path(), &meta(3, cfg.clone()), &trained, b"adam").unwrap();
        let started = load_initial_weights(dir.path(), &cfg, &dev).unwrap();
        assert_eq!(module_bytes(&started), module_bytes(&trained), "the run starts from the saved weights");
        let wider = cfg.clone().with_d_model(32);
        let err = load_initial_weights(dir.path(), &wider, &dev).unwrap_err().to_string();
        assert!(err.contains("learner.json") && err.contains("same shape"), "{err}");
        // A network recorded before the travel inputs existed (`travel: None`) is one that does
        // not read them; under travel cost it starts with them added.
        let spelled = cfg.clone().with_travel(Some(false));
        assert_eq!(module_bytes(&load_initial_weights(dir.path(), &spelled, &dev).unwrap()), module_bytes(&trained));
        let travel = TcpmConfig { features: 3 + TRAVEL_FEATURES, ..cfg.clone() }.with_travel(Some(true));
        assert!(load_initial_weights(dir.path(), &travel, &dev).is_ok());
    }

    #[test]
    fn a_resumed_learner_starts_past_every_version_the_stopped_one_published() {
        // Without a record: checkpoints at multiples of 5, the last complete one at 10; the run
        // published up to 15 if it died writing the next one.
        for published in 10..=15 {
            assert!(version_after_resume(10, 5, None) > published);
        }
        assert_eq!(version_after_resume(0, 0, None), 1, "without periodic checkpoints, still newer");
        // Two crashes inside one checkpoint interval: saved v2, published v3, died; resumed at v4,
        // published v5, died. The record says 5, whatever `checkpoint_every` is now.
        assert_eq!(version_after_resume(2, 1, Some(5)), 6);
        assert_eq!(version_after_resume(247, 1, Some(249)), 250, "a smaller checkpoint_every on resume");
    }

    #[test]
    fn the_published_record_survives_and_leftover_temporaries_are_removed() {
        let dir = tempfile::tempdir().unwrap();
        assert_eq!(published(dir.path()).unwrap(), None);
        record_published(dir.path(), 7).unwrap();
        record_published(dir.path(), 8).unwrap();
        assert_eq!(published(dir.path()).unwrap(), Some(8));
        std::fs::write(dir.path().join("published.json"), "{").unwrap();
        let err = published(dir.path()).unwrap_err().to_string();
        assert!(err.contains("published.json"), "{err}");
        std::fs::write(dir.path().join(".learner.json.4242.tmp"), "half").unwrap();
        std::fs::write(dir.path().join(".policy-v3.bpk.17.tmp"), "half").unwrap();
        std::fs::write(dir.path().join("keep.tmp.txt"), "mine").unwrap();
        assert_eq!(remove_leftovers(dir.path()), 2);
        let left: Vec<String> =
            std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
        assert!(left.contains(&"keep.tmp.txt".to_string()) && left.len() == 2, "{left:?}");
    }
}
