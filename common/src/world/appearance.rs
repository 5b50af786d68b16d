//! Appearance randomisation of train-stream scenes (issue 29). Real images differ from the
//! world's one palette by sensor, season, light and place; models trained on that palette
//! map a real patch off everything they learned. With [`Appearance::Randomised`] every train
//! scene gets its own colour transform, light field, grain, blur and sensor noise, drawn from
//! the scene's seed, so what the autoencoder, the CGM and the planner can rely on is shape and
//! context, not colour. The layout (objects, labels, terrain) is the plain scene's.

use image::RgbImage;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::noise::{fbm, hash01};

/// How train-stream scenes look.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Appearance {
    /// As rendered: one palette, no blur, no noise.
    #[default]
    Plain,
    /// Each scene with its own draw of [`Variation`].
    Randomised,
}

impl Appearance {
    /// Plain: what configurations leave out when they are written.
    pub fn is_plain(&self) -> bool {
        *self == Appearance::Plain
    }
}

impl std::fmt::Display for Appearance {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Appearance::Plain => "plain",
            Appearance::Randomised => "randomised",
        })
    }
}

impl std::str::FromStr for Appearance {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "plain" => Ok(Appearance::Plain),
            "randomised" | "randomized" => Ok(Appearance::Randomised),
            _ => Err(format!("appearance {s:?} is not one of plain, randomised")),
        }
    }
}

/// One scene's draw. The ranges cover what DOTA's sensors and places show against the world's
/// palette: washed-out or saturated colour, tinted light, hazy or sharp, clean or grainy.
#[derive(Clone, Debug, PartialEq)]
pub struct Variation {
    /// Chroma turned by this angle (radians) in the YIQ plane.
    hue: f32,
    /// Chroma scaled by this.
    saturation: f32,
    /// Per-channel gain and offset (in 0..255 units) after the chroma change.
    gain: [f32; 3],
    offset: [f32; 3],
    /// Output = 255 · (v / 255)^gamma.
    gamma: f32,
    /// Amplitude of the multiplicative light field (uneven illumination, haze), its period in
    /// cells.
    light: f32,
    light_period: f32,
    /// Amplitude of the per-pixel multiplicative grain (ground texture the palette lacks).
    grain: f32,
    /// Gaussian blur, in pixels at 16 px per cell.
    blur: f32,
    /// Additive sensor noise, standard deviation in 0..255 units.
    noise: f32,
}

impl Variation {
    /// The draw of the scene seeded `seed`.
    pub fn draw(seed: u64) -> Variation {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6170_7065_6172);
        let mut channel = |spread: f32| rng.random_range(1.0 - spread..1.0 + spread);
        let gain = [channel(0.25), channel(0.25), channel(0.25)];
        Variation {
            hue: rng.random_range(-0.4..0.4),
            saturation: rng.random_range(0.3..1.4),
            gain,
            offset: [0; 3].map(|_| rng.random_range(-30.0..30.0)),
            gamma: rng.random_range(0.7..1.4),
            light: rng.random_range(0.0..0.3),
            light_period: rng.random_range(1.0..5.0),
            grain: rng.random_range(0.0..0.25),
            blur: if rng.random_bool(0.5) { rng.random_range(0.3..1.5) } else { 0.0 },
            noise: rng.random_range(0.0..10.0),
        }
    }

    /// Applies the draw to `img`, a scene of `cell_px` pixels per cell; `seed` places the light
    /// field, grain and noise.
    pub fn apply(&self, img: &mut RgbImage, cell_px: u32, seed: u64) {
        let scale = cell_px as f32 / 16.0;
        let (sin, cos) = self.hue.sin_cos();
        for (x, y, p) in img.enumerate_pixels_mut() {
            let [r, g, b] = p.0.map(f32::from);
            let (luma, i, q) = (
                0.299 * r + 0.587 * g + 0.114 * b,
                0.596 * r - 0.274 * g - 0.322 * b,
                0.211 * r - 0.523 * g + 0.312 * b,
            );
            let (i, q) = ((i * cos - q * sin) * self.saturation, (i * sin + q * cos) * self.saturation);
            let rgb = [luma + 0.956 * i + 0.621 * q, luma - 0.272 * i - 0.647 * q, luma - 1.106 * i + 1.703 * q];
            let (fx, fy) = (x as f32, y as f32);
            let light = 1.0 + self.light * (2.0 * fbm(seed, fx, fy, self.light_period * cell_px as f32) - 1.0);
            let grain = 1.0 + self.grain * (2.0 * hash01(seed ^ 0x67, x as i64, y as i64) - 1.0);
            for (c, v) in rgb.into_iter().enumerate() {
                let v = ((v * self.gain[c] + self.offset[c]) * light * grain).clamp(0.0, 255.0);
                p.0[c] = (255.0 * (v / 255.0).powf(self.gamma)).round() as u8;
            }
        }
        blur(img, self.blur * scale);
        for (x, y, p) in img.enumerate_pixels_mut() {
            for (c, v) in p.0.iter_mut().enumerate() {
                let e = gaussian(seed ^ ((c as u64 + 1) * 0x9E37), x as i64, y as i64);
                *v = (f32::from(*v) + self.noise * e).round().clamp(0.0, 255.0) as u8;
            }
        }
    }
}

/// A standard normal deviate from the hashes of a lattice point (Box–Muller).
fn gaussian(seed: u64, x: i64, y: i64) -> f32 {
    let u1 = hash01(seed, x, y).max(1e-7);
    let u2 = hash01(seed ^ 0xB0C5, x, y);
    (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}

/// Separable Gaussian blur of standard deviation `sigma` pixels, edges clamped.
fn blur(img: &mut RgbImage, sigma: f32) {
    if sigma < 0.1 {
        return;
    }
    let radius = (2.5 * sigma).ceil() as i64;
    let kernel: Vec<f32> = (-radius..=radius).map(|d| (-(d * d) as f32 / (2.0 * sigma * sigma)).exp()).collect();
    let total: f32 = kernel.iter().sum();
    let (w, h) = (img.width() as i64, img.height() as i64);
    for horizontal in [true, false] {
        let src = img.clone();
        for y in 0..h {
            for x in 0..w {
                let mut acc = [0.0f32; 3];
                for (k, d) in kernel.iter().zip(-radius..=radius) {
                    let (sx, sy) = if horizontal { ((x + d).clamp(0, w - 1), y) } else { (x, (y + d).clamp(0, h - 1)) };
                    let p = src.get_pixel(sx as u32, sy as u32).0;
                    for c in 0..3 {
                        acc[c] += k * f32::from(p[c]);
                    }
                }
                img.put_pixel(x as u32, y as u32, image::Rgb(acc.map(|v| (v / total).round().clamp(0.0, 255.0) as u8)));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scene() -> RgbImage {
        RgbImage::from_fn(80, 80, |x, y| image::Rgb([(x * 3) as u8, (y * 3) as u8, ((x + y) % 256) as u8]))
    }

    #[test]
    fn each_seed_draws_its_own_look_and_the_same_seed_the_same() {
        let (a, b) = (Variation::draw(1), Variation::draw(2));
        assert_ne!(a, b);
        assert_eq!(a, Variation::draw(1));
        let (mut x, mut y) = (scene(), scene());
        a.apply(&mut x, 16, 1);
        a.apply(&mut y, 16, 1);
        assert_eq!(x, y);
    }

    #[test]
    fn randomised_scenes_spread_in_colour_far_beyond_one_palette() {
        // The mean colour of the same picture under 50 draws: its spread per channel is what
        // the models must now see past.
        let means: Vec<[f32; 3]> = (0..50)
            .map(|s| {
                let mut img = scene();
                Variation::draw(s).apply(&mut img, 16, s);
                let mut m = [0.0f32; 3];
                for p in img.pixels() {
                    for (m, &v) in m.iter_mut().zip(&p.0) {
                        *m += f32::from(v) / (80.0 * 80.0);
                    }
                }
                m
            })
            .collect();
        for c in 0..3 {
            let mean = means.iter().map(|m| m[c]).sum::<f32>() / 50.0;
            let sd = (means.iter().map(|m| (m[c] - mean).powi(2)).sum::<f32>() / 50.0).sqrt();
            assert!(sd > 10.0, "channel {c}: mean colour spreads by only {sd:.1}");
        }
    }

    #[test]
    fn blur_keeps_a_flat_image_flat_and_softens_an_edge() {
        let mut flat = RgbImage::from_pixel(20, 20, image::Rgb([100, 50, 200]));
        blur(&mut flat, 1.2);
        assert!(flat.pixels().all(|p| p.0 == [100, 50, 200]));
        let mut edge = RgbImage::from_fn(20, 20, |x, _| image::Rgb([if x < 10 { 0 } else { 255 }; 3]));
        blur(&mut edge, 1.2);
        let (left, right) = (edge.get_pixel(9, 5).0[0], edge.get_pixel(10, 5).0[0]);
        assert!(left > 20 && left < 128 && right > 128 && right < 235, "edge {left} | {right}");
    }
}
