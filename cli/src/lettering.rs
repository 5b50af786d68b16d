//! Text on images, from the bitmap glyphs of [`crate::glyphs`] (DejaVu Sans 12 px, generated
//! by `tools/make_glyphs.py`): no font rasteriser in the build.

use image::RgbImage;

use crate::glyphs::GLYPHS;

/// Width in pixels of `s`.
pub fn text_width(s: &str) -> u32 {
    s.chars().map(|c| glyph(c).advance).sum()
}

fn glyph(c: char) -> &'static crate::glyphs::Glyph {
    let i = (c as usize).wrapping_sub(32);
    &GLYPHS[if i < GLYPHS.len() { i } else { '?' as usize - 32 }]
}

/// Draws `s` with its top-left at (`x`, `y`), blending `colour` by each glyph's coverage.
pub fn text(img: &mut RgbImage, x: u32, y: u32, s: &str, colour: [u8; 3]) {
    let mut pen = x;
    for c in s.chars() {
        let g = glyph(c);
        for (i, hex) in g.coverage.bytes().enumerate() {
            let (gx, gy) = (pen + i as u32 % g.width, y + i as u32 / g.width);
            let alpha = f32::from(char::from(hex).to_digit(16).unwrap_or(0) as u8) / 15.0;
            if alpha > 0.0 && gx < img.width() && gy < img.height() {
                let p = img.get_pixel_mut(gx, gy);
                for (ch, &ink) in p.0.iter_mut().zip(&colour) {
                    *ch = (f32::from(*ch) * (1.0 - alpha) + f32::from(ink) * alpha).round() as u8;
                }
            }
        }
        pen += g.advance;
    }
}
