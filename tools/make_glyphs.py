#!/usr/bin/env python3
"""Writes cli/src/glyphs.rs: printable ASCII rendered from DejaVu Sans at 12 px into 4-bit
coverage bitmaps, so the plots can carry text without a font rasteriser in the build.
Needs Pillow and the DejaVu Sans file (Debian's fonts-dejavu-core):

    python3 tools/make_glyphs.py [/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf]
"""
import sys
from pathlib import Path

from PIL import Image, ImageDraw, ImageFont

font_path = sys.argv[1] if len(sys.argv) > 1 else "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf"
font = ImageFont.truetype(font_path, 12)
ascent, descent = font.getmetrics()
height = ascent + descent
rows = []
for code in range(32, 127):
    ch = chr(code)
    advance = round(font.getlength(ch))
    width = max(1, font.getbbox(ch)[2] if ch != " " else 1)
    img = Image.new("L", (width, height), 0)
    ImageDraw.Draw(img).text((0, 0), ch, font=font, fill=255)
    pixels = "".join("0123456789abcdef"[v >> 4] for v in img.tobytes())
    rows.append(f'    Glyph {{ advance: {advance}, width: {width}, coverage: "{pixels}" }}, // {ch!r}')

out = f"""//! Printable ASCII as 4-bit coverage bitmaps, {height} px high, made by
//! `tools/make_glyphs.py` from DejaVu Sans at 12 px (Bitstream Vera / DejaVu licence: free to
//! use and derive from). Generated: edit the script, not this file.

/// Rows of every glyph, baseline at row {ascent}.
pub const HEIGHT: u32 = {height};

/// One character's bitmap: `width × HEIGHT` hex digits (0 = empty, f = full), row-major.
pub struct Glyph {{
    /// Pen advance in pixels.
    pub advance: u32,
    /// Bitmap width.
    pub width: u32,
    /// Coverage, one hex digit per pixel.
    pub coverage: &'static str,
}}

/// `GLYPHS[c - 32]` for printable ASCII `c`.
pub const GLYPHS: [Glyph; 95] = [
{chr(10).join(rows)}
];
"""
Path(__file__).resolve().parent.parent.joinpath("cli/src/glyphs.rs").write_text(out)
