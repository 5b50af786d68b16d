//! Text on scene pictures, drawn by plotters in the embedded typeface ([`crate::font`]).

use image::RgbImage;
use plotters::prelude::*;

use crate::font;

/// Height of a line of text, in pixels (12 px type with its leading).
pub const LINE: u32 = 14;

/// Draws `s` with its top-left at (`x`, `y`) in `colour`.
pub fn text(img: &mut RgbImage, x: u32, y: u32, s: &str, colour: [u8; 3]) {
    font::register();
    let size = img.dimensions();
    let root = BitMapBackend::with_buffer(img.as_mut(), size).into_drawing_area();
    let ink = RGBColor(colour[0], colour[1], colour[2]);
    let style = TextStyle::from((font::FAMILY, 12).into_font()).color(&ink);
    // Text outside the picture is clipped by the backend; nothing else can fail on a buffer.
    // Its embedded-font backend sets glyphs about a middle line, capitals' tops 3 px above `y`
    // at 12 px: shifted so that the text's top is at `y`.
    let _ = root.draw_text(s, &style, (x as i32, y as i32 + 3));
    let _ = root.present();
}

#[cfg(test)]
mod tests {
    use image::Rgb;

    use super::*;

    #[test]
    fn text_is_drawn_where_asked_and_nowhere_else() {
        let mut img = RgbImage::from_pixel(120, 40, Rgb([255, 255, 255]));
        text(&mut img, 10, 10, "found 3", [0, 0, 0]);
        let dark: Vec<(u32, u32)> =
            img.enumerate_pixels().filter(|(_, _, p)| p.0[0] < 128).map(|(x, y, _)| (x, y)).collect();
        assert!(dark.len() > 40, "the letters are there");
        let (x0, x1) = (dark.iter().map(|p| p.0).min().unwrap(), dark.iter().map(|p| p.0).max().unwrap());
        let (y0, y1) = (dark.iter().map(|p| p.1).min().unwrap(), dark.iter().map(|p| p.1).max().unwrap());
        assert!(x0 >= 10 && x1 < 70 && y0 >= 10 && y1 < 10 + LINE, "drawn in x {x0}..={x1}, y {y0}..={y1}");
    }
}
