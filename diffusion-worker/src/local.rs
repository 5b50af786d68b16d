//! A CGM in this process behind the same [`Reconstruct`] trait as the workers' client, for
//! `diffvas eval` and other runs without a network. Requests go through [`crate::serve`] and
//! replies through the same check the network client applies.

use diffvas_common::{
    msg::{ReconRequest, Reconstruction, validate},
    reconstruct::{ReconError, Reconstruct},
};

use crate::{cgm::Cgm, serve::answer};

/// A CGM sampled here, by its sampler.
pub struct LocalCgm {
    /// The model.
    pub cgm: Cgm,
}

impl Reconstruct for LocalCgm {
    async fn reconstruct_all(&self, requests: Vec<ReconRequest>) -> Result<Vec<Reconstruction>, ReconError> {
        answer(&self.cgm, &requests)
            .into_iter()
            .zip(&requests)
            .map(|(rec, req)| {
                let rec = rec?;
                validate::reconstruction(req, &rec)?;
                Ok(rec)
            })
            .collect()
    }
}
