//! Distilling the one-step student (Luhman & Luhman 2021, "knowledge distillation" of a
//! deterministic sampler): the DDIM chain (η = 0) maps each starting noise to one sample, so a
//! network can learn that map directly. The student starts as a copy of the denoiser (its one
//! step is then the posterior mean) and learns, from the same noise and observations, to land
//! where the teacher's `teacher_steps`-step chain lands: one network evaluation per sample
//! instead of ten, with the spread over noises — the uncertainty — kept.

use std::path::Path;

use burn::{prelude::*, tensor::Distribution};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::{
    CgmTrainingConfig, LossLog, TrainingError, adam, checkpoint_id, descend,
    pool::{Observed, PoolLatents, ScenePool},
    unobserved_mse,
};
use crate::cgm::{autoencoder::PatchAutoencoder, checkpoint, checkpoint::CgmMeta, denoiser::Denoiser, sampler::ddim};

/// What the distillation phase reads and moves on.
pub(super) struct Distillation<'a> {
    /// The frozen autoencoder (saved with every checkpoint).
    pub ae: &'a PatchAutoencoder,
    /// The frozen denoiser whose chain is the target.
    pub teacher: &'a Denoiser,
    /// Training scenes.
    pub pool: &'a mut ScenePool,
    /// Their latents.
    pub latents: &'a mut PoolLatents,
    /// Checkpoint directory.
    pub dir: &'a Path,
    /// The autodiff device it trains on.
    pub dev: &'a Device,
}

impl Distillation<'_> {
    /// Trains `student` until `meta.student_steps` reaches `cfg.distill_steps`; returns it with
    /// the loss of every step.
    pub(super) fn train(
        self,
        cfg: &CgmTrainingConfig,
        meta: &mut CgmMeta,
        mut student: Denoiser,
        optimizer_state: Option<Vec<u8>>,
    ) -> Result<(Denoiser, Vec<f32>), TrainingError> {
        let dev = self.dev;
        let inference = dev.clone().without_autodiff();
        let mut optim = adam(optimizer_state, self.dir)?;
        let (n, d, b) = (cfg.grid().cells(), cfg.latent_dim, cfg.distill_batch);
        let scenes = self.pool.scenes.len();
        let (frozen_ae, teacher) = (self.ae.valid(), self.teacher.valid());
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x5D ^ meta.student_steps as u64);
        let mut log = LossLog::new(cfg.distill_steps, meta.student_steps, "student");
        while meta.student_steps < cfg.distill_steps {
            let fresh = self.pool.refresh(cfg.fresh_per_step);
            self.latents.update(&frozen_ae, self.pool, &fresh, dev);
            let observed = Observed::sample(&self.latents.values, scenes, n, d, b, &mut rng);
            let on = |v: Vec<f32>, width: usize, dev: &Device| {
                Tensor::<3>::from_data(TensorData::new(v, [b, n, width]), dev)
            };
            let (obs, mask) = (on(observed.latents, d, &inference), on(observed.mask, 1, &inference));
            let noise = |dev: &Device| Tensor::<3>::random([b, n, d], Distribution::Normal(0.0, 1.0), dev);
            let x = noise(&inference);
            let target = ddim(&teacher, x.clone(), obs.clone(), mask.clone(), || noise(&inference), cfg.teacher_steps);
            let move_to = |t: Tensor<3>| Tensor::<3>::from_data(t.into_data(), dev);
            let (x, obs, mask, target) = (move_to(x), move_to(obs), move_to(mask), move_to(target));
            let pred = ddim(&student, x, obs.clone(), mask.clone(), || unreachable!("one step"), 1);
            student = descend(&mut optim, cfg.distill_lr, student, unobserved_mse(pred, target, mask), &mut log);
            meta.student_steps += 1;
            if meta.student_steps.is_multiple_of(cfg.checkpoint_every) {
                meta.id = checkpoint_id(meta);
                let state = optim.into_bytes().expect("optimiser state serialises");
                checkpoint::save(self.dir, meta, self.ae, self.teacher, Some(&student), &state)?;
            }
        }
        Ok((student, log.finish("student distilled", meta.student_steps)))
    }
}
