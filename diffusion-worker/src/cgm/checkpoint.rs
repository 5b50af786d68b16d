//! CGM checkpoints: a directory holding `autoencoder.bpk`, `denoiser.bpk` (which an
//! autoencoder-only checkpoint may lack) and, once distilled, `student.bpk` (burnpack records),
//! `optimizer.bin` (training state, for `--resume`) and `cgm.json` (configs, latent statistics,
//! progress). Every file is written atomically and `cgm.json` last, so a crash mid-save leaves
//! the previous checkpoint whole; loading checks every file and names the one that is wrong.

use std::path::Path;

use burn::prelude::Device;
use diffvas_common::{
    grid::GridSpec,
    nn::size_within,
    record::{CheckpointError, Checksums, load_module, module_bytes, read_json_meta, read_summed, write, write_summed},
};
use serde::{Deserialize, Serialize};

use super::{
    autoencoder::{PatchAutoencoder, PatchAutoencoderConfig},
    denoiser::{Denoiser, DenoiserConfig},
    sampler::{Cgm, LatentNorm, Sampler},
};

/// Format version of `cgm.json`.
pub const FORMAT: u32 = 1;

/// Which training phase a checkpoint is in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Phase {
    /// Training the autoencoder.
    Autoencoder,
    /// Training the denoiser (the autoencoder is frozen).
    Denoiser,
    /// Distilling the one-step student from the frozen denoiser.
    Distill,
    /// Finished.
    Done,
}

/// Contents of `cgm.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CgmMeta {
    /// [`FORMAT`].
    pub format: u32,
    /// Identifier served in replies, e.g. `cgm-d001200`.
    pub id: String,
    /// Grid the denoiser models.
    pub grid: GridSpec,
    /// Autoencoder hyper-parameters.
    pub autoencoder: PatchAutoencoderConfig,
    /// Denoiser hyper-parameters.
    pub denoiser: DenoiserConfig,
    /// Latent whitening (absent before the denoiser phase).
    pub norm: Option<LatentNorm>,
    /// Training phase.
    pub phase: Phase,
    /// Autoencoder optimiser steps done.
    pub autoencoder_steps: usize,
    /// Denoiser optimiser steps done.
    pub denoiser_steps: usize,
    /// Student (distillation) optimiser steps done; 0: no student.
    #[serde(default)]
    pub student_steps: usize,
    /// The training configuration, verbatim, so a resumed run continues the same experiment.
    pub training: serde_json::Value,
    /// CRC-32 of each file written with this metadata.
    #[serde(default)]
    pub checksums: Checksums,
}

impl CgmMeta {
    /// Whether no denoiser step was trained: the checkpoint encodes patches and reconstructs only
    /// what it is shown (every cell observed, as the full view asks), nothing unseen.
    pub fn autoencoder_only(&self) -> bool {
        self.denoiser_steps == 0
    }

    /// Every size the models are built from, checked, so a bad value is an error naming it
    /// instead of a panic inside a layer.
    pub fn check(&self) -> Result<(), String> {
        let within = |name: &str, v: usize, lo: usize, hi: usize| size_within(name, v, lo..=hi);
        let (ae, dn) = (&self.autoencoder, &self.denoiser);
        within("grid rows", self.grid.rows, 1, 64)?;
        within("grid cols", self.grid.cols, 1, 64)?;
        within("autoencoder.patch_px", ae.patch_px, 8, 256)?;
        if !ae.patch_px.is_multiple_of(4) {
            return Err(format!("autoencoder.patch_px = {} is not a multiple of 4", ae.patch_px));
        }
        within("autoencoder.latent_dim", ae.latent_dim, 1, 256)?;
        within("autoencoder.channels", ae.channels, 2, 512)?;
        within("denoiser.d_model", dn.d_model, 2, 1024)?;
        within("denoiser.heads", dn.heads, 1, 64)?;
        within("denoiser.layers", dn.layers, 0, 32)?;
        // The time embedding is half cosines, half sines; attention splits d_model by head.
        if !dn.d_model.is_multiple_of(2) || !dn.d_model.is_multiple_of(dn.heads) {
            return Err(format!(
                "denoiser.d_model = {} must be even and a multiple of heads = {}",
                dn.d_model, dn.heads
            ));
        }
        if dn.cells != self.grid.cells() || dn.latent_dim != ae.latent_dim {
            return Err(format!(
                "denoiser.cells = {} and latent_dim = {} must match the grid's {} cells and the autoencoder's {}",
                dn.cells,
                dn.latent_dim,
                self.grid.cells(),
                ae.latent_dim
            ));
        }
        Ok(())
    }
}

/// Reads `cgm.json` of a checkpoint directory, its sizes checked.
pub fn read_meta(dir: &Path) -> Result<CgmMeta, CheckpointError> {
    let path = dir.join("cgm.json");
    let meta = read_json_meta(&path, "CGM", |m: &CgmMeta| m.format, FORMAT)?;
    meta.check().map_err(|why| CheckpointError::corrupt(&path, why))?;
    Ok(meta)
}

/// Writes a checkpoint: models and optimiser state first, `cgm.json` last.
pub fn save(
    dir: &Path,
    meta: &CgmMeta,
    autoencoder: &PatchAutoencoder,
    denoiser: &Denoiser,
    student: Option<&Denoiser>,
    optimizer: &[u8],
) -> Result<(), CheckpointError> {
    std::fs::create_dir_all(dir).map_err(|source| CheckpointError::Io { path: dir.to_path_buf(), source })?;
    let mut meta = meta.clone();
    let sums = &mut meta.checksums;
    sums.clear();
    write_summed(dir, "autoencoder.bpk", &module_bytes(autoencoder), sums)?;
    write_summed(dir, "denoiser.bpk", &module_bytes(denoiser), sums)?;
    if let Some(student) = student {
        write_summed(dir, "student.bpk", &module_bytes(student), sums)?;
    }
    write_summed(dir, "optimizer.bin", optimizer, sums)?;
    let json = serde_json::to_vec_pretty(&meta).expect("metadata serialises");
    write(&dir.join("cgm.json"), &json)
}

/// The models of a checkpoint.
pub struct Models {
    /// Patch codec.
    pub autoencoder: PatchAutoencoder,
    /// Latent denoiser (freshly initialised where the checkpoint holds none).
    pub denoiser: Denoiser,
    /// One-step student, once distillation has taken a step.
    pub student: Option<Denoiser>,
}

/// Loads the models of a checkpoint onto `device`.
pub fn load_models(dir: &Path, meta: &CgmMeta, device: &Device) -> Result<Models, CheckpointError> {
    let load = |name: &str| {
        let path = dir.join(name);
        load_module(meta.denoiser.init(device), read_summed(dir, name, &meta.checksums)?, &path)
    };
    let ae_path = dir.join("autoencoder.bpk");
    let ae_bytes = read_summed(dir, "autoencoder.bpk", &meta.checksums)?;
    Ok(Models {
        autoencoder: load_module(meta.autoencoder.init(device), ae_bytes, &ae_path)?,
        // An autoencoder-only checkpoint may hold no denoiser: training one starts afresh.
        denoiser: if meta.checksums.contains_key("denoiser.bpk") || !meta.autoencoder_only() {
            load("denoiser.bpk")?
        } else {
            meta.denoiser.init(device)
        },
        student: if meta.student_steps > 0 { Some(load("student.bpk")?) } else { None },
    })
}

/// The optimiser state of a checkpoint.
pub fn load_optimizer(dir: &Path, meta: &CgmMeta) -> Result<Vec<u8>, CheckpointError> {
    read_summed(dir, "optimizer.bin", &meta.checksums)
}

/// Loads a finished CGM for sampling.
pub fn load_cgm(dir: &Path, device: &Device) -> Result<(Cgm, CgmMeta), CheckpointError> {
    let meta = read_meta(dir)?;
    let norm = match (&meta.norm, meta.phase) {
        (Some(norm), Phase::Denoiser | Phase::Distill | Phase::Done) => norm.clone(),
        _ => {
            return Err(CheckpointError::Corrupt {
                path: dir.join("cgm.json"),
                msg: "the denoiser has not been trained yet (phase autoencoder); run `diffvas train-cgm --resume`"
                    .into(),
            });
        }
    };
    let d = meta.autoencoder.latent_dim;
    let usable = |v: &[f32]| v.len() == d && v.iter().all(|x| x.is_finite());
    if !usable(&norm.mean) || !usable(&norm.std) || norm.std.iter().any(|s| *s <= 0.0) {
        let msg = format!("latent normalisation must hold {d} finite means and positive deviations");
        return Err(CheckpointError::corrupt(&dir.join("cgm.json"), msg));
    }
    let Models { autoencoder, denoiser, student } = load_models(dir, &meta, device)?;
    let cgm = Cgm {
        autoencoder,
        denoiser: (!meta.autoencoder_only()).then_some(denoiser),
        student,
        norm,
        grid: meta.grid,
        patch_px: meta.autoencoder.patch_px,
        latent_dim: meta.autoencoder.latent_dim,
        device: device.clone(),
        sampler: Sampler::Ddim { steps: 10 },
    };
    Ok((cgm, meta))
}
