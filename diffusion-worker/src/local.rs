//! A CGM in this process behind the same [`Reconstruct`] trait as the workers' client, for
//! `diffvas eval` and other runs without a network. Requests go through [`crate::serve`] and
//! replies through the same check the network client applies.

use diffvas_common::{
    msg::{
        ReconRequest, Reconstruction,
        validate::{self, Validated},
    },
    reconstruct::{ReconError, Reconstruct},
};

use crate::{
    cgm::Cgm,
    serve::{answer, shape},
};

/// A CGM sampled here, by its sampler.
pub struct LocalCgm {
    /// The model.
    pub cgm: Cgm,
}

impl Reconstruct for LocalCgm {
    async fn reconstruct_all(&self, requests: Vec<ReconRequest>) -> Result<Vec<Validated<Reconstruction>>, ReconError> {
        let shape = shape(&self.cgm);
        let requests =
            requests.into_iter().map(|r| validate::recon_request(r, &shape)).collect::<Result<Vec<_>, _>>()?;
        let replies = answer(&self.cgm, &requests);
        Ok(requests
            .iter()
            .zip(replies)
            .map(|(req, rec)| validate::reconstruction(req, rec))
            .collect::<Result<_, _>>()?)
    }
}
