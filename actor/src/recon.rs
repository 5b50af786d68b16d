//! Where reconstructions come from: diffusion workers over Zenoh (training, the learner's
//! evaluations) or a CGM in this process (`diffvas eval`, no network needed).

use std::sync::Arc;

use diffvas_common::{
    model::cgm::{Cgm, ReconInput},
    msg::{ReconRequest, Reconstruction},
    transport::{ClientError, ReconClient},
};
use tokio::task::JoinSet;

/// A source of reconstructions.
pub enum Reconstructor {
    /// Diffusion workers, asked concurrently so that they can batch.
    Remote(Arc<ReconClient>),
    /// A CGM run here, one batch per call, with this many DDIM steps.
    Local(Box<Cgm>, usize),
}

impl Reconstructor {
    /// Reconstructs every request, in order.
    pub async fn reconstruct_all(&self, requests: Vec<ReconRequest>) -> Result<Vec<Reconstruction>, ClientError> {
        match self {
            Reconstructor::Remote(client) => {
                let mut set = JoinSet::new();
                let n = requests.len();
                for (i, req) in requests.into_iter().enumerate() {
                    let client = client.clone();
                    set.spawn(async move { (i, client.reconstruct(&req).await) });
                }
                let mut out: Vec<Option<Reconstruction>> = vec![None; n];
                while let Some(done) = set.join_next().await {
                    let (i, r) = done.map_err(|e| ClientError::Zenoh(format!("request task failed: {e}")))?;
                    out[i] = Some(r?.0);
                }
                Ok(out.into_iter().map(|r| r.expect("every request task reported")).collect())
            }
            Reconstructor::Local(cgm, steps) => {
                let samples = requests.first().map_or(1, |r| r.samples as usize);
                let inputs: Vec<ReconInput> = requests
                    .iter()
                    .map(|r| ReconInput {
                        observed: r.observed.iter().map(|o| (o.cell as usize, o.rgb.clone())).collect(),
                    })
                    .collect();
                let outputs = cgm.reconstruct(&inputs, samples, *steps);
                Ok(outputs
                    .into_iter()
                    .zip(&requests)
                    .map(|(o, r)| Reconstruction {
                        latent_dim: cgm.latent_dim as u16,
                        rgb: r.decode.then(|| cgm.decode_grid(&o.latents).into_raw()),
                        latents: o.latents,
                        uncertainty: o.uncertainty,
                    })
                    .collect())
            }
        }
    }
}
