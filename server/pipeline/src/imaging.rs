//! Small raster toolkit the backends share: decoding, box downscaling with exact coordinate maps,
//! a line/arrow rasteriser and a built-in 5×7 bitmap font (so the instruction image can be sent to
//! a VLM with its sketch drawn on it, as a person would show it), and PNG encoding.

use crossinstruct_core::domain::{Color, Sketch, StrokeKind};

use crate::PipelineError;

/// An 8-bit RGB image, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Rgb {
    pub width: usize,
    pub height: usize,
    pub data: Vec<u8>,
}

impl Rgb {
    pub fn new(width: usize, height: usize) -> Self {
        Rgb {
            width,
            height,
            data: vec![0; width * height * 3],
        }
    }

    /// Decodes PNG or JPEG bytes. Failures are permanent (the bytes will not change).
    pub fn decode(bytes: &[u8], what: &str) -> Result<Self, PipelineError> {
        let img = image::load_from_memory(bytes)
            .map_err(|e| PipelineError::Permanent(format!("{what}: cannot decode image: {e}")))?
            .to_rgb8();
        Ok(Rgb {
            width: img.width() as usize,
            height: img.height() as usize,
            data: img.into_raw(),
        })
    }

    pub fn get(&self, x: usize, y: usize) -> [u8; 3] {
        let i = (y * self.width + x) * 3;
        [self.data[i], self.data[i + 1], self.data[i + 2]]
    }

    /// Alpha-blends a colour into one pixel; out-of-range coordinates are ignored.
    pub fn blend(&mut self, x: i64, y: i64, c: [u8; 3], alpha: f64) {
        if x < 0 || y < 0 || x as usize >= self.width || y as usize >= self.height {
            return;
        }
        let i = (y as usize * self.width + x as usize) * 3;
        for (d, &c) in self.data[i..i + 3].iter_mut().zip(&c) {
            let v = f64::from(*d) * (1.0 - alpha) + f64::from(c) * alpha;
            *d = v.round().clamp(0.0, 255.0) as u8;
        }
    }

    /// Box-filter downscale so that the long side is at most `long_side`. Returns the image and
    /// the factor `f = original / downscaled` per axis.
    pub fn downscale_to(&self, long_side: usize) -> (Rgb, [f64; 2]) {
        let long = self.width.max(self.height);
        if long_side == 0 || long <= long_side {
            return (self.clone(), [1.0, 1.0]);
        }
        let w = ((self.width * long_side) as f64 / long as f64)
            .round()
            .max(1.0) as usize;
        let h = ((self.height * long_side) as f64 / long as f64)
            .round()
            .max(1.0) as usize;
        let mut out = Rgb::new(w, h);
        let (fx, fy) = (self.width as f64 / w as f64, self.height as f64 / h as f64);
        for y in 0..h {
            let y0 = (y as f64 * fy).floor() as usize;
            let y1 = (((y + 1) as f64 * fy).ceil() as usize)
                .min(self.height)
                .max(y0 + 1);
            for x in 0..w {
                let x0 = (x as f64 * fx).floor() as usize;
                let x1 = (((x + 1) as f64 * fx).ceil() as usize)
                    .min(self.width)
                    .max(x0 + 1);
                let mut acc = [0u32; 3];
                for yy in y0..y1 {
                    for xx in x0..x1 {
                        let p = self.get(xx, yy);
                        for (a, v) in acc.iter_mut().zip(p) {
                            *a += u32::from(v);
                        }
                    }
                }
                let n = ((y1 - y0) * (x1 - x0)) as u32;
                let i = (y * w + x) * 3;
                for (o, a) in out.data[i..i + 3].iter_mut().zip(acc) {
                    *o = ((a + n / 2) / n) as u8;
                }
            }
        }
        (out, [fx, fy])
    }

    pub fn encode_png(&self) -> Result<Vec<u8>, PipelineError> {
        let buf =
            image::RgbImage::from_raw(self.width as u32, self.height as u32, self.data.clone())
                .ok_or_else(|| {
                    PipelineError::Permanent("image buffer has the wrong size".into())
                })?;
        let mut out = std::io::Cursor::new(Vec::new());
        buf.write_to(&mut out, image::ImageFormat::Png)
            .map_err(|e| PipelineError::Permanent(format!("cannot encode PNG: {e}")))?;
        Ok(out.into_inner())
    }
}

/// Maps pixel coordinates between an image and its downscaled copy, with the pixel-centre
/// convention of DESIGN §3 (centre of the top-left pixel at (0, 0)), so the round trip is exact.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scale {
    /// original / downscaled, per axis.
    pub factor: [f64; 2],
}

impl Scale {
    pub fn to_small(&self, p: [f64; 2]) -> [f64; 2] {
        [
            (p[0] + 0.5) / self.factor[0] - 0.5,
            (p[1] + 0.5) / self.factor[1] - 0.5,
        ]
    }
    pub fn to_original(&self, p: [f64; 2]) -> [f64; 2] {
        [
            (p[0] + 0.5) * self.factor[0] - 0.5,
            (p[1] + 0.5) * self.factor[1] - 0.5,
        ]
    }
}

/// Draws a thick anti-aliased-free line segment (a disc stamped along it).
pub fn draw_line(img: &mut Rgb, a: [f64; 2], b: [f64; 2], width: f64, c: [u8; 3]) {
    let r = (width / 2.0).max(0.5);
    let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
    let steps = (len / (r * 0.5).max(0.5)).ceil().max(1.0) as usize;
    for s in 0..=steps {
        let f = s as f64 / steps as f64;
        let (x, y) = (a[0] + (b[0] - a[0]) * f, a[1] + (b[1] - a[1]) * f);
        let ri = r.ceil() as i64;
        for dy in -ri..=ri {
            for dx in -ri..=ri {
                if (dx * dx + dy * dy) as f64 <= r * r {
                    img.blend(x.round() as i64 + dx, y.round() as i64 + dy, c, 1.0);
                }
            }
        }
    }
}

/// Draws an arrowhead at `tip`, pointing along `tip − from`.
pub fn draw_arrowhead(img: &mut Rgb, from: [f64; 2], tip: [f64; 2], width: f64, c: [u8; 3]) {
    let (dx, dy) = (tip[0] - from[0], tip[1] - from[1]);
    let n = (dx * dx + dy * dy).sqrt();
    if n < 1e-9 {
        return;
    }
    let (ux, uy) = (dx / n, dy / n);
    let size = (width * 3.0).max(8.0);
    for side in [-1.0, 1.0] {
        let ang: f64 = side * 0.5;
        let (c0, s0) = (ang.cos(), ang.sin());
        let bx = -(ux * c0 - uy * s0) * size;
        let by = -(ux * s0 + uy * c0) * size;
        draw_line(img, tip, [tip[0] + bx, tip[1] + by], width, c);
    }
}

/// Draws every stroke and label of a sketch onto `img` (coordinates already in `img` pixels).
pub fn draw_sketch(img: &mut Rgb, sketch: &Sketch, scale: &Scale) {
    for stroke in &sketch.strokes {
        let pts: Vec<[f64; 2]> = stroke.points.iter().map(|p| scale.to_small(*p)).collect();
        let w = (stroke.width / scale.factor[0]).max(1.0);
        let c = stroke.color.0;
        for pair in pts.windows(2) {
            draw_line(img, pair[0], pair[1], w, c);
        }
        if stroke.kind == StrokeKind::Ellipse && pts.len() > 2 {
            draw_line(img, pts[pts.len() - 1], pts[0], w, c);
        }
        if stroke.kind == StrokeKind::Arrow && pts.len() >= 2 {
            // Base the head's direction on a point some way back, not the last (jittery) segment.
            let tip = pts[pts.len() - 1];
            let back = pts
                .iter()
                .rev()
                .find(|p| ((p[0] - tip[0]).powi(2) + (p[1] - tip[1]).powi(2)).sqrt() > 3.0 * w)
                .copied()
                .unwrap_or(pts[0]);
            draw_arrowhead(img, back, tip, w, c);
        }
    }
    for label in &sketch.texts {
        let at = scale.to_small(label.at);
        let px = (label.size / scale.factor[1] / 8.0).max(1.0);
        draw_text(img, &label.text, at, px, label.color);
    }
}

/// Draws text with the built-in 5×7 font: `at` is the left end of the baseline, `px` the size
/// of one font dot in pixels. A dark outline keeps it legible on any background.
pub fn draw_text(img: &mut Rgb, text: &str, at: [f64; 2], px: f64, color: Color) {
    let dot = px.round().max(1.0) as i64;
    let outline = if color.0.iter().map(|&v| u32::from(v)).sum::<u32>() > 380 {
        [0, 0, 0]
    } else {
        [255, 255, 255]
    };
    let x0 = at[0].round() as i64;
    let y0 = at[1].round() as i64 - 7 * dot;
    for pass in 0..2 {
        let mut x = x0;
        for ch in text.chars() {
            let glyph = glyph(ch);
            for (row, bits) in glyph.iter().enumerate() {
                for col in 0..5 {
                    if bits & (0x10 >> col) == 0 {
                        continue;
                    }
                    let (gx, gy) = (x + col as i64 * dot, y0 + row as i64 * dot);
                    for dy in 0..dot {
                        for dx in 0..dot {
                            if pass == 0 {
                                for (ox, oy) in [(-1, 0), (1, 0), (0, -1), (0, 1)] {
                                    img.blend(gx + dx + ox, gy + dy + oy, outline, 1.0);
                                }
                            } else {
                                img.blend(gx + dx, gy + dy, color.0, 1.0);
                            }
                        }
                    }
                }
            }
            x += 6 * dot;
        }
    }
}

/// 5×7 glyphs, one byte per row, bit 4 = leftmost column. Letters are drawn in capitals;
/// characters without a glyph are drawn as a hollow box.
fn glyph(c: char) -> [u8; 7] {
    match c.to_ascii_uppercase() {
        ' ' => [0; 7],
        'A' => [0x0E, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'B' => [0x1E, 0x11, 0x11, 0x1E, 0x11, 0x11, 0x1E],
        'C' => [0x0E, 0x11, 0x10, 0x10, 0x10, 0x11, 0x0E],
        'D' => [0x1E, 0x11, 0x11, 0x11, 0x11, 0x11, 0x1E],
        'E' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x1F],
        'F' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x10],
        'G' => [0x0E, 0x11, 0x10, 0x17, 0x11, 0x11, 0x0F],
        'H' => [0x11, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'I' => [0x0E, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0E],
        'J' => [0x07, 0x02, 0x02, 0x02, 0x02, 0x12, 0x0C],
        'K' => [0x11, 0x12, 0x14, 0x18, 0x14, 0x12, 0x11],
        'L' => [0x10, 0x10, 0x10, 0x10, 0x10, 0x10, 0x1F],
        'M' => [0x11, 0x1B, 0x15, 0x15, 0x11, 0x11, 0x11],
        'N' => [0x11, 0x11, 0x19, 0x15, 0x13, 0x11, 0x11],
        'O' => [0x0E, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'P' => [0x1E, 0x11, 0x11, 0x1E, 0x10, 0x10, 0x10],
        'Q' => [0x0E, 0x11, 0x11, 0x11, 0x15, 0x12, 0x0D],
        'R' => [0x1E, 0x11, 0x11, 0x1E, 0x14, 0x12, 0x11],
        'S' => [0x0F, 0x10, 0x10, 0x0E, 0x01, 0x01, 0x1E],
        'T' => [0x1F, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04],
        'U' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'V' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x0A, 0x04],
        'W' => [0x11, 0x11, 0x11, 0x15, 0x15, 0x15, 0x0A],
        'X' => [0x11, 0x11, 0x0A, 0x04, 0x0A, 0x11, 0x11],
        'Y' => [0x11, 0x11, 0x11, 0x0A, 0x04, 0x04, 0x04],
        'Z' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x10, 0x1F],
        '0' => [0x0E, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0E],
        '1' => [0x04, 0x0C, 0x04, 0x04, 0x04, 0x04, 0x0E],
        '2' => [0x0E, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1F],
        '3' => [0x1F, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0E],
        '4' => [0x02, 0x06, 0x0A, 0x12, 0x1F, 0x02, 0x02],
        '5' => [0x1F, 0x10, 0x1E, 0x01, 0x01, 0x11, 0x0E],
        '6' => [0x06, 0x08, 0x10, 0x1E, 0x11, 0x11, 0x0E],
        '7' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08],
        '8' => [0x0E, 0x11, 0x11, 0x0E, 0x11, 0x11, 0x0E],
        '9' => [0x0E, 0x11, 0x11, 0x0F, 0x01, 0x02, 0x0C],
        '.' => [0, 0, 0, 0, 0, 0x0C, 0x0C],
        ',' => [0, 0, 0, 0, 0x0C, 0x04, 0x08],
        '!' => [0x04, 0x04, 0x04, 0x04, 0x04, 0, 0x04],
        '?' => [0x0E, 0x11, 0x01, 0x02, 0x04, 0, 0x04],
        '-' => [0, 0, 0, 0x1F, 0, 0, 0],
        '×' | '*' => [0, 0x11, 0x0A, 0x04, 0x0A, 0x11, 0],
        ':' => [0, 0x0C, 0x0C, 0, 0x0C, 0x0C, 0],
        '/' => [0x01, 0x01, 0x02, 0x04, 0x08, 0x10, 0x10],
        '\'' => [0x04, 0x04, 0x08, 0, 0, 0, 0],
        '(' => [0x02, 0x04, 0x08, 0x08, 0x08, 0x04, 0x02],
        ')' => [0x08, 0x04, 0x02, 0x02, 0x02, 0x04, 0x08],
        _ => [0x1F, 0x11, 0x11, 0x11, 0x11, 0x11, 0x1F],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scale_round_trip_is_exact() {
        let s = Scale {
            factor: [480.0 / 320.0, 480.0 / 320.0],
        };
        for p in [[0.0, 0.0], [239.5, 239.5], [479.0, 12.25]] {
            let q = s.to_original(s.to_small(p));
            assert!((q[0] - p[0]).abs() < 1e-9 && (q[1] - p[1]).abs() < 1e-9);
        }
        // The image centre maps to the image centre.
        let c = s.to_small([239.5, 239.5]);
        assert!((c[0] - 159.5).abs() < 1e-9);
    }

    #[test]
    fn text_and_lines_change_pixels() {
        let mut img = Rgb::new(60, 20);
        draw_text(&mut img, "Hi", [2.0, 12.0], 1.0, Color([255, 255, 255]));
        assert!(img.data.contains(&255));
        let mut img2 = Rgb::new(20, 20);
        draw_line(&mut img2, [2.0, 2.0], [17.0, 17.0], 2.0, [9, 9, 9]);
        assert_eq!(img2.get(10, 10), [9, 9, 9]);
        assert_eq!(img2.get(17, 2), [0, 0, 0]);
    }
}
