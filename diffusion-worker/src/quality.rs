//! How good are the reconstructions? Measured on held-out scenes for several numbers of
//! observed cells, against two simple references:
//! - **mean**: every unobserved cell is the train set's mean latent (0 after whitening);
//! - **nearest**: every unobserved cell copies the nearest observed cell (grid distance).
//!
//! Metrics on unobserved cells: latent MSE (whitened units), decoded-pixel PSNR, and terrain
//! accuracy (a nearest-centroid classifier on latents, centroids = mean train latent of each
//! dominant terrain class). Uncertainty is reported for observed and unobserved cells.

use diffvas_common::{record::to_vec, scene::GriddedScene, world::terrain::TERRAIN_CLASSES};
use rand::{SeedableRng, seq::index::sample};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::cgm::{Cgm, ReconInput};

/// Metrics of one method at one number of observed cells.
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct MethodScore {
    /// Mean squared error of unobserved cells' whitened latents.
    pub latent_mse: f64,
    /// PSNR (dB) of unobserved cells' decoded pixels.
    pub psnr_db: f64,
    /// Fraction of unobserved cells whose terrain class is recovered.
    pub terrain_accuracy: f64,
}

/// One row of the quality table.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct QualityRow {
    /// Observed cells per scene.
    pub observed: usize,
    /// Scenes evaluated.
    pub scenes: usize,
    /// Pixels a cell side: PSNR compares across resolutions, the whitened latents' MSE does not.
    pub cell_px: u32,
    /// The CGM.
    pub cgm: MethodScore,
    /// Mean-latent reference.
    pub mean: MethodScore,
    /// Nearest-observed-cell reference.
    pub nearest: MethodScore,
    /// Mean uncertainty of observed cells.
    pub uncertainty_observed: f64,
    /// Mean uncertainty of unobserved cells.
    pub uncertainty_unobserved: f64,
}

/// Nearest-centroid terrain classifier on whitened latents.
pub struct TerrainProbe {
    centroids: Vec<Option<Vec<f32>>>,
}

impl TerrainProbe {
    /// Fits centroids of each dominant terrain class over `scenes`' cells.
    pub fn fit(cgm: &Cgm, scenes: &[GriddedScene]) -> Self {
        let d = cgm.latent_dim;
        let mut sums = vec![vec![0f64; d]; TERRAIN_CLASSES];
        let mut counts = vec![0usize; TERRAIN_CLASSES];
        for scene in scenes {
            let latents = scene_latents(cgm, scene);
            for (cell, class) in dominant_terrain(scene).into_iter().enumerate() {
                counts[class] += 1;
                sums[class].iter_mut().zip(&latents[cell * d..][..d]).for_each(|(s, v)| *s += f64::from(*v));
            }
        }
        let centroids = sums
            .into_iter()
            .zip(counts)
            .map(|(s, c)| (c > 0).then(|| s.into_iter().map(|v| (v / c as f64) as f32).collect()))
            .collect();
        TerrainProbe { centroids }
    }

    /// Predicted class of a whitened latent.
    pub fn classify(&self, z: &[f32]) -> usize {
        let dist = |c: &Vec<f32>| c.iter().zip(z).map(|(a, b)| (a - b) * (a - b)).sum::<f32>();
        (0..self.centroids.len())
            .filter_map(|k| self.centroids[k].as_ref().map(|c| (k, dist(c))))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map_or(0, |(k, _)| k)
    }
}

/// Dominant terrain class of each cell (0 when the scene has no terrain map).
fn dominant_terrain(scene: &GriddedScene) -> Vec<usize> {
    match &scene.terrain {
        Some(t) => t.iter().map(|f| (0..TERRAIN_CLASSES).max_by(|&a, &b| f[a].total_cmp(&f[b])).unwrap_or(0)).collect(),
        None => vec![0; scene.grid.cells()],
    }
}

/// Whitened latents of every cell of a scene, `[cell][dim]` flattened.
pub fn scene_latents(cgm: &Cgm, scene: &GriddedScene) -> Vec<f32> {
    let patches: Vec<Vec<u8>> = (0..scene.grid.cells()).map(|c| scene.patch(c)).collect();
    let refs: Vec<&[u8]> = patches.iter().map(Vec::as_slice).collect();
    to_vec(cgm.encode_patches(&refs))
}

/// Scores the CGM and the references on `scenes` for each count in `observed_counts`.
pub fn evaluate_quality(
    cgm: &Cgm,
    probe: &TerrainProbe,
    scenes: &[GriddedScene],
    observed_counts: &[usize],
    samples: usize,
    seed: u64,
) -> Vec<QualityRow> {
    let (n, d) = (cgm.grid.cells(), cgm.latent_dim);
    let truth: Vec<Vec<f32>> = scenes.iter().map(|s| scene_latents(cgm, s)).collect();
    let terrain: Vec<Vec<usize>> = scenes.iter().map(dominant_terrain).collect();
    observed_counts
        .iter()
        .map(|&k| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed ^ k as u64);
            let observed: Vec<Vec<usize>> =
                scenes.iter().map(|_| sample(&mut rng, n, k.min(n - 1)).into_vec()).collect();
            let inputs: Vec<ReconInput> = scenes
                .iter()
                .zip(&observed)
                .enumerate()
                .map(|(i, (s, obs))| ReconInput {
                    observed: obs.iter().map(|&c| (c, s.patch(c))).collect(),
                    seed: seed ^ ((k as u64) << 32) ^ i as u64,
                })
                .collect();
            let mut outputs = Vec::with_capacity(inputs.len());
            for chunk in inputs.chunks(32) {
                outputs.extend(cgm.reconstruct(chunk, samples));
            }
            let mut acc = [Accum::default(), Accum::default(), Accum::default()];
            let (mut u_obs, mut u_unobs, mut n_obs, mut n_unobs) = (0f64, 0f64, 0usize, 0usize);
            for (i, scene) in scenes.iter().enumerate() {
                let is_obs: Vec<bool> = (0..n).map(|c| observed[i].contains(&c)).collect();
                let nearest = nearest_copy(scene, &observed[i], &truth[i], d);
                let mean = vec![0f32; n * d];
                let preds = [&outputs[i].latents, &mean, &nearest];
                let images: Vec<_> = preds.iter().map(|p| cgm.decode_grid(p)).collect();
                for c in (0..n).filter(|&c| !is_obs[c]) {
                    let z = &truth[i][c * d..][..d];
                    let patch = scene.patch(c);
                    for (m, pred) in preds.iter().enumerate() {
                        let zp = &pred[c * d..][..d];
                        acc[m].mse +=
                            zp.iter().zip(z).map(|(a, b)| f64::from((a - b) * (a - b))).sum::<f64>() / d as f64;
                        acc[m].pixel_se += patch_se(&images[m], scene, c, &patch);
                        acc[m].correct += usize::from(probe.classify(zp) == terrain[i][c]);
                        acc[m].cells += 1;
                    }
                }
                for (u, &observed) in outputs[i].uncertainty.iter().zip(&is_obs) {
                    let u = f64::from(*u);
                    if observed {
                        u_obs += u;
                        n_obs += 1;
                    } else {
                        u_unobs += u;
                        n_unobs += 1;
                    }
                }
            }
            let px_per_cell = (scenes[0].cell_px * scenes[0].cell_px * 3) as f64;
            let [cgm_s, mean_s, near_s] = acc.map(|a| a.score(px_per_cell));
            QualityRow {
                observed: k,
                scenes: scenes.len(),
                cell_px: scenes[0].cell_px,
                cgm: cgm_s,
                mean: mean_s,
                nearest: near_s,
                uncertainty_observed: if n_obs > 0 { u_obs / n_obs as f64 } else { 0.0 },
                uncertainty_unobserved: u_unobs / n_unobs.max(1) as f64,
            }
        })
        .collect()
}

#[derive(Default, Clone, Copy)]
struct Accum {
    mse: f64,
    pixel_se: f64,
    correct: usize,
    cells: usize,
}

impl Accum {
    fn score(self, px_per_cell: f64) -> MethodScore {
        let cells = self.cells.max(1) as f64;
        let pixel_mse = self.pixel_se / (cells * px_per_cell);
        MethodScore {
            latent_mse: self.mse / cells,
            psnr_db: 10.0 * (1.0 / pixel_mse.max(1e-12)).log10(),
            terrain_accuracy: self.correct as f64 / cells,
        }
    }
}

/// Each cell takes the latent of the nearest observed cell (the mean latent if none is).
fn nearest_copy(scene: &GriddedScene, observed: &[usize], truth: &[f32], d: usize) -> Vec<f32> {
    let n = scene.grid.cells();
    let mut out = vec![0f32; n * d];
    for c in 0..n {
        if let Some(&src) = observed.iter().min_by_key(|&&o| scene.grid.manhattan(o, c)) {
            out[c * d..][..d].copy_from_slice(&truth[src * d..][..d]);
        }
    }
    out
}

/// Sum of squared pixel errors (in [0, 1] units) of cell `c` of `img` against `patch`.
fn patch_se(img: &image::RgbImage, scene: &GriddedScene, c: usize, patch: &[u8]) -> f64 {
    let p = scene.cell_px;
    let (r, col) = scene.grid.row_col(c);
    let mut se = 0f64;
    for y in 0..p {
        for x in 0..p {
            let got = img.get_pixel(col as u32 * p + x, r as u32 * p + y).0;
            let i = ((y * p + x) * 3) as usize;
            for ch in 0..3 {
                let e = (f64::from(got[ch]) - f64::from(patch[i + ch])) / 255.0;
                se += e * e;
            }
        }
    }
    se
}

/// A plain-text table of quality rows.
pub fn format_quality(rows: &[QualityRow]) -> String {
    let mut out = format!(
        "{:>3} {:>7} | {:>21} | {:>21} | {:>21} | {:>15}\n{:>3} {:>7} | {:>6} {:>6} {:>7} | {:>6} {:>6} {:>7} | {:>6} {:>6} {:>7} | {:>7} {:>7}\n",
        "k",
        "scenes",
        "CGM",
        "mean latent",
        "nearest observed",
        "uncertainty",
        "",
        "",
        "MSE",
        "PSNR",
        "terrain",
        "MSE",
        "PSNR",
        "terrain",
        "MSE",
        "PSNR",
        "terrain",
        "obs",
        "unobs"
    );
    for r in rows {
        let m =
            |s: &MethodScore| format!("{:>6.3} {:>6.2} {:>6.1}%", s.latent_mse, s.psnr_db, 100.0 * s.terrain_accuracy);
        out.push_str(&format!(
            "{:>3} {:>7} | {} | {} | {} | {:>7.3} {:>7.3}\n",
            r.observed,
            r.scenes,
            m(&r.cgm),
            m(&r.mean),
            m(&r.nearest),
            r.uncertainty_observed,
            r.uncertainty_unobserved
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use diffvas_common::{
        GridSpec,
        nn::device,
        world::{World, WorldConfig},
    };

    use super::*;
    use crate::cgm::{autoencoder::PatchAutoencoderConfig, denoiser::DenoiserConfig};

    #[test]
    fn references_are_scored_as_defined() {
        let grid = GridSpec::new(3, 3);
        let ae = PatchAutoencoderConfig::new().with_patch_px(16).with_latent_dim(4).with_channels(8);
        let dn = DenoiserConfig::new(9, 4).with_d_model(16).with_layers(1).with_heads(2);
        let cgm = Cgm::untrained(grid, &ae, &dn, &device::cpu());
        let world = World::new(WorldConfig { scenes: 20, grid, ..WorldConfig::default() });
        let scenes: Vec<_> = (0..8).map(|i| world.gridded(i)).collect();
        let probe = TerrainProbe::fit(&cgm, &scenes);
        let rows = evaluate_quality(&cgm, &probe, &scenes, &[0, 8], 2, 1);
        assert_eq!(rows.len(), 2);
        assert!(rows.iter().all(|r| r.cell_px == 16));
        // The mean reference predicts 0 (whitened) everywhere: its MSE is the mean square latent.
        let truth: Vec<f32> = scenes.iter().flat_map(|s| scene_latents(&cgm, s)).collect();
        let mean_sq = truth.iter().map(|v| f64::from(v * v)).sum::<f64>() / truth.len() as f64;
        assert!(
            (rows[0].mean.latent_mse - mean_sq).abs() < 1e-4 * mean_sq.max(1.0),
            "{} vs {mean_sq}",
            rows[0].mean.latent_mse
        );
        // Nothing observed: the nearest reference falls back to the mean.
        assert_eq!(rows[0].nearest, rows[0].mean);
        assert_eq!(rows[0].uncertainty_observed, 0.0);
        assert!(rows[1].uncertainty_unobserved > 0.0);
        for r in &rows {
            for s in [&r.cgm, &r.mean, &r.nearest] {
                assert!(s.psnr_db.is_finite() && (0.0..=1.0).contains(&s.terrain_accuracy));
            }
        }
        assert_eq!(format_quality(&rows).lines().count(), 4);
    }
}
