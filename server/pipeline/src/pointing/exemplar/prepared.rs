//! A view or instruction image made ready for matching: float RGB at a level of the image
//! pyramid (an integer box-downscale factor), with integral images of Σv and Σv² so a window's
//! mean and energy cost O(1), and per-pixel hue, saturation, value and coarse colour bins
//! (with the colour histograms of discs) computed on first use.

use crate::imaging::Rgb;

/// A float RGB image with integral images of Σv and Σv² (over the three channels), so that the
/// mean and energy of any window cost O(1).
pub struct Prepared {
    pub w: usize,
    pub h: usize,
    pub data: Vec<f32>,
    pub(super) sum: Vec<f64>,
    pub(super) sq: Vec<f64>,
    /// Integer factor from the original image.
    pub factor: usize,
    /// Hue, saturation and value per pixel, computed on first use.
    hsv: std::sync::OnceLock<Vec<(f64, f64, f64)>>,
    /// Colour bin ([`colour_bin`]) per pixel, computed on first use.
    bins: std::sync::OnceLock<Vec<u8>>,
}

impl Prepared {
    /// The pixel box (inclusive, clipped to the image) that holds the disc of radius `r`
    /// around `c`: `((x0, x1), (y0, y1))`.
    pub fn disc_box(&self, c: [f64; 2], r: f64) -> ((usize, usize), (usize, usize)) {
        let span = |centre: f64, len: usize| {
            (
                (centre - r).floor().max(0.0) as usize,
                ((centre + r).ceil().max(0.0) as usize).min(len.saturating_sub(1)),
            )
        };
        (span(c[0], self.w), span(c[1], self.h))
    }

    pub fn new(img: &Rgb, factor: usize) -> Self {
        let factor = factor.max(1);
        let (w, h) = (img.width / factor, img.height / factor);
        // At full resolution a pixel is its own box: the same values without the box loops.
        let data: Vec<f32> = if factor == 1 {
            img.data[..w * h * 3]
                .iter()
                .map(|&v| f32::from(v) / 255.0)
                .collect()
        } else {
            let n = (factor * factor) as f32;
            let mut data = vec![0f32; w * h * 3];
            for y in 0..h {
                for x in 0..w {
                    let mut acc = [0f32; 3];
                    for yy in 0..factor {
                        for xx in 0..factor {
                            let p = img.get(x * factor + xx, y * factor + yy);
                            for k in 0..3 {
                                acc[k] += f32::from(p[k]);
                            }
                        }
                    }
                    for k in 0..3 {
                        data[(y * w + x) * 3 + k] = acc[k] / n / 255.0;
                    }
                }
            }
            data
        };
        let (mut sum, mut sq) = (vec![0f64; (w + 1) * (h + 1)], vec![0f64; (w + 1) * (h + 1)]);
        for y in 0..h {
            let (mut rs, mut rq) = (0f64, 0f64);
            for x in 0..w {
                for k in 0..3 {
                    let v = f64::from(data[(y * w + x) * 3 + k]);
                    rs += v;
                    rq += v * v;
                }
                sum[(y + 1) * (w + 1) + x + 1] = sum[y * (w + 1) + x + 1] + rs;
                sq[(y + 1) * (w + 1) + x + 1] = sq[y * (w + 1) + x + 1] + rq;
            }
        }
        Prepared {
            w,
            h,
            data,
            sum,
            sq,
            factor,
            hsv: std::sync::OnceLock::new(),
            bins: std::sync::OnceLock::new(),
        }
    }

    /// The colour bin of every pixel, row by row.
    pub fn bins(&self) -> &[u8] {
        self.bins.get_or_init(|| {
            self.hsv()
                .iter()
                .map(|&(h, s, v)| colour_bin(h, s, v))
                .collect()
        })
    }

    /// The normalised colour histogram of the disc of `radius` around `c` (level pixels).
    pub(super) fn histogram(&self, c: [f64; 2], radius: f64) -> Option<[f32; BINS]> {
        let (h, n) = self.histogram_counts(c, radius);
        (n > 0.0).then(|| h.map(|v| v / n as f32))
    }

    /// How many pixels of each colour bin the disc of `radius` around `c` holds, and in all.
    pub(super) fn histogram_counts(&self, c: [f64; 2], radius: f64) -> ([f32; BINS], f64) {
        let bins = self.bins();
        let r = radius.max(1.0);
        // (whole counts: an integer increment does not wait on the last one as a float add does)
        let mut h = [0u32; BINS];
        let mut n = 0usize;
        let ((x0, x1), (y0, y1)) = self.disc_box(c, r);
        // Every other pixel each way for a larger disc: a quarter of the work, the same shares.
        let step = if r >= 6.0 { 2 } else { 1 };
        let inside =
            |x: usize, y: usize| (x as f64 - c[0]).powi(2) + (y as f64 - c[1]).powi(2) <= r * r;
        for y in (y0..=y1).step_by(step) {
            // The row's stretch inside the disc, from its half-width, then made exact at both
            // ends by the same test a pixel at a time would take.
            let half = (r * r - (y as f64 - c[1]).powi(2)).max(0.0).sqrt();
            let first = ((c[0] - half).ceil().max(x0 as f64) as usize).min(x1 + 1);
            let mut lo = x0 + (first - x0).div_ceil(step) * step;
            while lo >= x0 + step && inside(lo - step, y) {
                lo -= step;
            }
            while lo <= x1 && !inside(lo, y) {
                lo += step;
            }
            if lo > x1 {
                continue;
            }
            let last = (c[0] + half).floor().min(x1 as f64).max(lo as f64) as usize;
            let mut hi = lo + (last - lo) / step * step;
            while hi + step <= x1 && inside(hi + step, y) {
                hi += step;
            }
            while hi > lo && !inside(hi, y) {
                hi -= step;
            }
            let row = &bins[y * self.w..];
            for x in (lo..=hi).step_by(step) {
                h[row[x] as usize] += 1;
            }
            n += (hi - lo) / step + 1;
        }
        let per = (step * step) as f32;
        (h.map(|v| v as f32 * per), n as f64 * f64::from(per))
    }

    /// Hue (degrees), saturation and value of every pixel, row by row.
    pub fn hsv(&self) -> &[(f64, f64, f64)] {
        self.hsv.get_or_init(|| {
            self.data
                .chunks_exact(3)
                .map(|p| crate::pointing::colour::hsv(p[0], p[1], p[2]))
                .collect()
        })
    }

    pub(super) fn window(&self, table: &[f64], x: usize, y: usize, s: usize) -> f64 {
        let w1 = self.w + 1;
        table[(y + s) * w1 + x + s] - table[y * w1 + x + s] - table[(y + s) * w1 + x]
            + table[y * w1 + x]
    }

    /// The sum over the `len` pixels of row `y` from column `x` on, from an integral image.
    pub(super) fn run(&self, table: &[f64], x: usize, y: usize, len: usize) -> f64 {
        let w1 = self.w + 1;
        let (top, bottom) = (y * w1, (y + 1) * w1);
        (table[bottom + x + len] - table[top + x + len]) - (table[bottom + x] - table[top + x])
    }

    /// Bilinear sample of the three channels at continuous coordinates (pixel centres at
    /// integers).
    pub(super) fn sample(&self, x: f64, y: f64) -> [f32; 3] {
        let x = x.clamp(0.0, (self.w - 1) as f64);
        let y = y.clamp(0.0, (self.h - 1) as f64);
        let (x0, y0) = (x.floor() as usize, y.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(self.w - 1), (y0 + 1).min(self.h - 1));
        let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
        let at = |xx: usize, yy: usize| (yy * self.w + xx) * 3;
        let (a, b, c, d) = (at(x0, y0), at(x1, y0), at(x0, y1), at(x1, y1));
        let p = &self.data;
        [0, 1, 2].map(|k| {
            (p[a + k] * (1.0 - fx) + p[b + k] * fx) * (1.0 - fy)
                + (p[c + k] * (1.0 - fx) + p[d + k] * fx) * fy
        })
    }

    /// Converts a coordinate of this level to the original image (pixel-centre convention).
    pub fn to_original(&self, p: [f64; 2]) -> [f64; 2] {
        let f = self.factor as f64;
        [(p[0] + 0.5) * f - 0.5, (p[1] + 0.5) * f - 0.5]
    }
    pub fn from_original(&self, p: [f64; 2]) -> [f64; 2] {
        let f = self.factor as f64;
        [(p[0] + 0.5) / f - 0.5, (p[1] + 0.5) / f - 0.5]
    }
}

/// How many colour bins `colour_bin` sorts pixels into.
pub const BINS: usize = 52;

/// A coarse colour name per pixel, robust to shading: four grey levels for unsaturated pixels,
/// else 24 hues (15° each, so red, brown and orange differ), dark or bright.
fn colour_bin(h: f64, s: f64, v: f64) -> u8 {
    if s < 0.25 || v < 0.12 {
        (v * 3.999).floor().clamp(0.0, 3.0) as u8
    } else {
        let hue = ((h / 15.0).floor() as i64).rem_euclid(24) as u8;
        4 + hue * 2 + u8::from(v >= 0.5)
    }
}

/// How alike two colour histograms are (their intersection, 0..1).
pub(super) fn overlap(a: &[f32; BINS], b: &[f32; BINS]) -> f64 {
    a.iter().zip(b).map(|(x, y)| f64::from(x.min(*y))).sum()
}
