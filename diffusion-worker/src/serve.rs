//! Serving reconstruction requests: the one place a request becomes a reply, used by the
//! worker's batcher and by [`crate::local::LocalCgm`] alike, so the in-process path checks
//! requests exactly as the network path does.

use std::collections::BTreeMap;

use diffvas_common::msg::{
    ReconRequest, Reconstruction,
    validate::{ReconShape, Validated},
};

use crate::cgm::{Cgm, ReconInput};

/// What `cgm` serves.
pub fn shape(cgm: &Cgm) -> ReconShape {
    ReconShape { grid: cgm.grid, cell_px: cgm.patch_px, latent_dim: cgm.latent_dim, every_cell: cgm.autoencoder_only() }
}

/// Answers every request, in order: requests checked against the model, run together, one
/// batch per sample count (one network forward per sampler step each).
pub fn answer(cgm: &Cgm, requests: &[Validated<ReconRequest>]) -> Vec<Reconstruction> {
    let mut out: Vec<Option<Reconstruction>> = vec![None; requests.len()];
    let mut groups: BTreeMap<u8, Vec<usize>> = BTreeMap::new();
    for (i, r) in requests.iter().enumerate() {
        groups.entry(r.samples).or_default().push(i);
    }
    for (samples, group) in groups {
        let inputs: Vec<ReconInput> = group
            .iter()
            .map(|&i| ReconInput {
                observed: requests[i].observed.iter().map(|o| (o.cell as usize, o.rgb.clone())).collect(),
                seed: requests[i].seed,
            })
            .collect();
        let outputs = cgm.reconstruct(&inputs, samples as usize);
        // The images R^GR needs, decoded in one batch.
        let wanted: Vec<&[f32]> = group
            .iter()
            .zip(&outputs)
            .filter(|(i, _)| requests[**i].decode)
            .map(|(_, o)| o.latents.as_slice())
            .collect();
        let mut images = cgm.decode_grids(&wanted).into_iter();
        for (&i, o) in group.iter().zip(outputs) {
            let rgb = if requests[i].decode { images.next().map(image::RgbImage::into_raw) } else { None };
            let rec = Reconstruction {
                latent_dim: cgm.latent_dim as u16,
                latents: o.latents,
                uncertainty: o.uncertainty,
                rgb,
                samples: if requests[i].return_samples { o.samples } else { Vec::new() },
            };
            out[i] = Some(rec);
        }
    }
    out.into_iter().map(|r| r.expect("every request answered")).collect()
}
