//! Appearance matching of an exemplar — the patch of the instruction image under a sketch's
//! anchor — in a view: normalised cross-correlation (NCC, which ignores brightness and
//! contrast, so a change of light matters little) over a range of scales, coarse to fine.
//!
//! The exemplar is *masked*: only the pixels of the thing count, not whatever else the square
//! patch holds. A circled thing's mask is the inside of its loop; where the instruction is
//! registered to a view ([`crate::registration`]), only the pixels that changed between the two
//! pictures (what moved) stay in it, so the robot's own gripper beside a handle, or the table
//! behind a cup, never pulls the match towards themselves.
//!
//! The coarse scan correlates the masked template with every window and normalises by the
//! window's overall contrast (an integral-image lookup); every candidate it keeps is then
//! scored exactly, with the window's mean and contrast taken over the mask alone.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use crate::imaging::Rgb;

/// Scales (view pixels per instruction pixel) the scan tries.
pub const SCALES: [f64; 8] = [0.5, 0.6, 0.75, 0.9, 1.05, 1.25, 1.5, 1.8];
/// Candidates a scan keeps per view.
pub const CANDIDATES: usize = 8;
/// The fewest pixels a template may have: a thing as small as a marker dot. Fewer match
/// anything somewhere; the chance level of a match over few pixels is taken off its score.
pub const MIN_PIXELS: usize = 12;
/// Coarse scores at or below this are not refined.
const GRID_FLOOR: f64 = 0.1;

/// A float RGB image with integral images of Σv and Σv² (over the three channels), so that the
/// mean and energy of any window cost O(1).
pub struct Prepared {
    pub w: usize,
    pub h: usize,
    pub data: Vec<f32>,
    sum: Vec<f64>,
    sq: Vec<f64>,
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
    fn histogram(&self, c: [f64; 2], radius: f64) -> Option<[f32; BINS]> {
        let (h, n) = self.histogram_counts(c, radius);
        (n > 0.0).then(|| h.map(|v| v / n as f32))
    }

    /// How many pixels of each colour bin the disc of `radius` around `c` holds, and in all.
    fn histogram_counts(&self, c: [f64; 2], radius: f64) -> ([f32; BINS], f64) {
        let bins = self.bins();
        let r = radius.max(1.0);
        let mut h = [0f32; BINS];
        let mut n = 0usize;
        let ((x0, x1), (y0, y1)) = self.disc_box(c, r);
        // Every other pixel each way for a larger disc: a quarter of the work, the same shares.
        let step = if r >= 6.0 { 2 } else { 1 };
        for y in (y0..=y1).step_by(step) {
            for x in (x0..=x1).step_by(step) {
                if (x as f64 - c[0]).powi(2) + (y as f64 - c[1]).powi(2) <= r * r {
                    h[bins[y * self.w + x] as usize] += 1.0;
                    n += 1;
                }
            }
        }
        let per = (step * step) as f32;
        (h.map(|v| v * per), n as f64 * f64::from(per))
    }

    /// Hue (degrees), saturation and value of every pixel, row by row.
    pub fn hsv(&self) -> &[(f64, f64, f64)] {
        self.hsv.get_or_init(|| {
            self.data
                .chunks_exact(3)
                .map(|p| super::colour::hsv(p[0], p[1], p[2]))
                .collect()
        })
    }

    fn window(&self, table: &[f64], x: usize, y: usize, s: usize) -> f64 {
        let w1 = self.w + 1;
        table[(y + s) * w1 + x + s] - table[y * w1 + x + s] - table[(y + s) * w1 + x]
            + table[y * w1 + x]
    }

    /// Bilinear sample of channel `k` at continuous coordinates (pixel centres at integers).
    fn sample(&self, x: f64, y: f64, k: usize) -> f32 {
        let x = x.clamp(0.0, (self.w - 1) as f64);
        let y = y.clamp(0.0, (self.h - 1) as f64);
        let (x0, y0) = (x.floor() as usize, y.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(self.w - 1), (y0 + 1).min(self.h - 1));
        let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
        let g = |xx: usize, yy: usize| self.data[(yy * self.w + xx) * 3 + k];
        (g(x0, y0) * (1.0 - fx) + g(x1, y0) * fx) * (1.0 - fy)
            + (g(x0, y1) * (1.0 - fx) + g(x1, y1) * fx) * fy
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

/// Colour bins of [`colour_bin`].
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
fn overlap(a: &[f32; BINS], b: &[f32; BINS]) -> f64 {
    a.iter().zip(b).map(|(x, y)| f64::from(x.min(*y))).sum()
}

/// How much the exact score counts the pattern (NCC) when the view sees the thing from about
/// where the instruction did; the colours (histogram overlap) count the rest.
pub const PATTERN_WEIGHT: f64 = 0.6;
/// What colours alone lose against pattern and colours together.
const SIDEWAYS_DISCOUNT: f64 = 0.05;

/// Which instruction pixels belong to an exemplar, as a bitmap over the square around it.
#[derive(Debug, Clone)]
pub struct Mask {
    x0: i64,
    y0: i64,
    side: usize,
    bits: Vec<bool>,
    /// How many pixels are in it.
    pub count: usize,
}

impl Mask {
    /// The pixels within `radius` of `centre` for which `keep` holds.
    pub fn new(centre: [f64; 2], radius: f64, keep: impl Fn(i64, i64) -> bool) -> Mask {
        let r = radius.ceil().max(1.0) as i64;
        let (cx, cy) = (centre[0].round() as i64, centre[1].round() as i64);
        let (x0, y0, side) = (cx - r, cy - r, (2 * r + 1) as usize);
        let mut bits = vec![false; side * side];
        let mut count = 0;
        for j in 0..side {
            for i in 0..side {
                let (x, y) = (x0 + i as i64, y0 + j as i64);
                let d2 = (x as f64 - centre[0]).powi(2) + (y as f64 - centre[1]).powi(2);
                if d2 <= radius * radius && keep(x, y) {
                    bits[j * side + i] = true;
                    count += 1;
                }
            }
        }
        Mask {
            x0,
            y0,
            side,
            bits,
            count,
        }
    }

    /// Whether the instruction pixel nearest to `(x, y)` is in the mask.
    /// The instruction pixels in the mask.
    pub fn pixels(&self) -> impl Iterator<Item = (i64, i64)> + '_ {
        (0..self.side * self.side)
            .filter(|&i| self.bits[i])
            .map(|i| {
                (
                    self.x0 + (i % self.side) as i64,
                    self.y0 + (i / self.side) as i64,
                )
            })
    }

    pub fn contains(&self, x: f64, y: f64) -> bool {
        let (i, j) = (x.round() as i64 - self.x0, y.round() as i64 - self.y0);
        i >= 0
            && j >= 0
            && (i as usize) < self.side
            && (j as usize) < self.side
            && self.bits[j as usize * self.side + i as usize]
    }
}

/// A masked, zero-mean, unit-norm template of side `2·half + 1` at one scale.
struct Template {
    half: usize,
    /// Row-major RGB; zero outside the mask.
    values: Vec<f32>,
    /// Offsets (pixel index within the window) and values of the masked pixels.
    masked: Vec<(usize, [f32; 3])>,
    /// Masked pixels over all pixels of the square.
    fill: f64,
}

/// Samples the template from `src` (the level of the search image) around `centre` (level
/// coordinates): `half` search pixels each side, `scale` search pixels per source pixel. The
/// mask is in original instruction pixels. `None` when the masked patch is flat.
fn template(
    src: &Prepared,
    centre: [f64; 2],
    half: usize,
    scale: f64,
    mask: &Mask,
) -> Option<Template> {
    let side = 2 * half + 1;
    let f = src.factor as f64;
    let mut raw: Vec<Option<[f32; 3]>> = Vec::with_capacity(side * side);
    for j in 0..side {
        for i in 0..side {
            let x = centre[0] + (i as f64 - half as f64) / scale;
            let y = centre[1] + (j as f64 - half as f64) / scale;
            let original = [(x + 0.5) * f - 0.5, (y + 0.5) * f - 0.5];
            raw.push(
                mask.contains(original[0], original[1])
                    .then(|| [0, 1, 2].map(|k| src.sample(x, y, k))),
            );
        }
    }
    let n = raw.iter().flatten().count();
    if n < MIN_PIXELS {
        return None;
    }
    let mean = raw
        .iter()
        .flatten()
        .flatten()
        .map(|&v| f64::from(v))
        .sum::<f64>()
        / (3 * n) as f64;
    let norm = raw
        .iter()
        .flatten()
        .flatten()
        .map(|&v| (f64::from(v) - mean).powi(2))
        .sum::<f64>()
        .sqrt();
    if norm < 1e-3 {
        return None;
    }
    let mut values = vec![0f32; side * side * 3];
    let mut masked = Vec::with_capacity(n);
    for (p, v) in raw.iter().enumerate() {
        if let Some(v) = v {
            let z = v.map(|c| ((f64::from(c) - mean) / norm) as f32);
            values[p * 3..p * 3 + 3].copy_from_slice(&z);
            masked.push((p, z));
        }
    }
    Some(Template {
        half,
        values,
        masked,
        fill: n as f64 / (side * side) as f64,
    })
}

/// Dot product in eight independent lanes, so the compiler can vectorise it (a plain
/// iterator sum of floats must keep its order and cannot).
#[inline(always)]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for k in 0..8 {
            acc[k] += x[k] * y[k];
        }
    }
    let tail: f32 = ra.iter().zip(rb).map(|(p, q)| p * q).sum();
    acc.iter().sum::<f32>() + tail
}

/// Σ template × window over the window whose top-left is (x, y).
#[inline(always)]
fn window_dot(img: &Prepared, t: &Template, x: usize, y: usize) -> f32 {
    let side = 2 * t.half + 1;
    let mut total = 0f32;
    for j in 0..side {
        let row = ((y + j) * img.w + x) * 3;
        let trow = j * side * 3;
        total += dot(
            &img.data[row..row + side * 3],
            &t.values[trow..trow + side * 3],
        );
    }
    total
}

/// [`window_dot`] with the widest vector instructions this processor has: the eight lanes of
/// [`dot`] are one AVX register where the processor has AVX (checked at run time; the build
/// targets the baseline), two SSE2 registers otherwise. The same IEEE operations in the same
/// order either way, so a match does not depend on the processor.
fn window_dot_widest(img: &Prepared, t: &Template, x: usize, y: usize) -> f32 {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx") {
        // SAFETY: `window_dot_avx` only requires AVX, which the processor was just found to have.
        return unsafe { window_dot_avx(img, t, x, y) };
    }
    window_dot(img, t, x, y)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
fn window_dot_avx(img: &Prepared, t: &Template, x: usize, y: usize) -> f32 {
    window_dot(img, t, x, y)
}

/// The coarse scan's score at the window whose top-left is (x, y): the masked template's
/// correlation, normalised by the whole window's contrast scaled to the mask's share of it.
fn coarse_ncc_at(img: &Prepared, t: &Template, x: usize, y: usize) -> f64 {
    let side = 2 * t.half + 1;
    let total = window_dot_widest(img, t, x, y);
    let n = (side * side * 3) as f64;
    let s = img.window(&img.sum, x, y, side);
    let q = img.window(&img.sq, x, y, side);
    let energy = ((q - s * s / n).max(0.0) * t.fill).sqrt();
    if energy < 1e-3 {
        0.0
    } else {
        (f64::from(total) / energy).clamp(-1.0, 1.0)
    }
}

/// Exact masked NCC at the window whose top-left is (x, y): mean and contrast over the mask,
/// and over those of its pixels whose view pixel `keep` accepts. Returns the NCC and how many
/// pixels it was taken over.
fn masked_ncc_at(
    img: &Prepared,
    t: &Template,
    x: usize,
    y: usize,
    keep: Option<&ViewFilter>,
    mirror: bool,
) -> (f64, usize) {
    let side = 2 * t.half + 1;
    let (mut dot, mut s, mut q, mut tsum, mut tsq) = (0f64, 0f64, 0f64, 0f64, 0f64);
    let mut n = 0usize;
    for &(p, tv) in &t.masked {
        let (i, j) = (p % side, p / side);
        // Mirrored: left and right of the template swapped.
        let i = if mirror { side - 1 - i } else { i };
        if let Some(keep) = keep
            && !keep((x + i) as i64, (y + j) as i64)
        {
            continue;
        }
        n += 1;
        let base = ((y + j) * img.w + x + i) * 3;
        for (k, &tk) in tv.iter().enumerate() {
            let v = f64::from(img.data[base + k]);
            let tk = f64::from(tk);
            dot += tk * v;
            s += v;
            q += v * v;
            tsum += tk;
            tsq += tk * tk;
        }
    }
    if n == 0 {
        return (0.0, 0);
    }
    let m = (3 * n) as f64;
    // The template is zero-mean and unit-norm over all its pixels; over a subset it is
    // neither, so both sides are centred and normalised over what is kept.
    let energy = (q - s * s / m).max(0.0).sqrt();
    let tenergy = (tsq - tsum * tsum / m).max(0.0).sqrt();
    if energy < 1e-3 || tenergy < 1e-6 {
        (0.0, n)
    } else {
        ((dot - tsum * s / m) / (energy * tenergy), n)
    }
}

/// Which view pixels may show the thing (the others are known to show something else).
pub type ViewFilter = dyn Fn(i64, i64) -> bool + Send + Sync;

/// A candidate location in one view.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    /// Pixel in the original view image.
    pub uv: [f64; 2],
    pub score: f64,
    /// View pixels per instruction pixel.
    pub scale: f64,
    /// Found whole where it was in the instruction (it did not move), not by what moved.
    pub unmoved: bool,
}

/// An exemplar ready to be matched: the instruction image at full resolution and at the scan's
/// level, the patch's centre and radius (instruction pixels), its mask, and the templates made
/// so far, per scale.
pub struct Exemplar<'a> {
    pub full: &'a Prepared,
    pub coarse: &'a Prepared,
    pub uv: [f64; 2],
    pub radius: f64,
    pub mask: Mask,
    templates: Mutex<HashMap<i64, Option<Arc<Template>>>>,
    /// The colours of the disc around it (the thing and what is next to it), which survive a
    /// change of viewpoint that the pattern does not.
    colours: Option<[f32; BINS]>,
    /// Which view pixels the exact score looks at (all when `None`).
    view_filter: Option<Arc<ViewFilter>>,
    /// The thing's own colours (share per bin) and its size in instruction pixels, when its own
    /// pixels are known (what moved): then a view is asked whether it holds those colours in
    /// that amount near a candidate, whatever is around.
    own_colours: Option<([f32; BINS], f64)>,
}

impl<'a> Exemplar<'a> {
    pub fn new(
        full: &'a Prepared,
        coarse: &'a Prepared,
        uv: [f64; 2],
        radius: f64,
        mask: Mask,
    ) -> Self {
        Exemplar {
            full,
            coarse,
            uv,
            radius,
            mask,
            templates: Mutex::new(HashMap::new()),
            colours: full.histogram(uv, radius),
            view_filter: None,
            own_colours: None,
        }
    }

    /// The same exemplar, whose own pixels (in the instruction image) are `own`.
    pub fn with_own_pixels(mut self, own: &Mask) -> Self {
        let bins = self.full.bins();
        let (w, h) = (self.full.w as i64, self.full.h as i64);
        let mut hist = [0f32; BINS];
        let mut n = 0f64;
        for (x, y) in own.pixels() {
            if x >= 0 && y >= 0 && x < w && y < h {
                hist[bins[(y * w + x) as usize] as usize] += 1.0;
                n += 1.0;
            }
        }
        if n > 0.0 {
            self.own_colours = Some((hist.map(|v| v / n as f32), n));
        }
        self
    }

    /// The same exemplar, scored only on the view pixels `keep` accepts.
    pub fn with_view_filter(mut self, keep: Arc<ViewFilter>) -> Self {
        self.view_filter = Some(keep);
        self
    }

    /// The full-resolution template at `scale`, quantised to steps of 2 % (one template serves
    /// every nearby scale; 2 % of a 30-pixel patch is well under a pixel).
    fn full_template(&self, scale: f64) -> Option<Arc<Template>> {
        let key = (scale.ln() / 0.02).round() as i64;
        let lock = || self.templates.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(t) = lock().get(&key) {
            return t.clone();
        }
        let s = (key as f64 * 0.02).exp();
        let half = ((self.radius * s).round() as usize).max(3);
        let t = template(self.full, self.uv, half, s, &self.mask).map(Arc::new);
        lock().insert(key, t.clone());
        t
    }

    /// The exact score at `uv` (view pixels) and `scale`: the masked NCC of the pattern and the
    /// overlap of the colours around it, weighted. `None` where the window leaves the image or
    /// the patch is flat.
    pub fn score_at(&self, view: &Prepared, uv: [f64; 2], scale: f64) -> Option<f64> {
        self.score_with(view, uv, scale, PATTERN_WEIGHT)
    }

    /// [`Exemplar::score_at`] with the pattern counted `pattern_weight` (the colours the rest):
    /// the pattern says less the more the view sees the thing from another side.
    pub fn score_with(
        &self,
        view: &Prepared,
        uv: [f64; 2],
        scale: f64,
        pattern_weight: f64,
    ) -> Option<f64> {
        let t = self.full_template(scale)?;
        let half = t.half as i64;
        let (x, y) = (uv[0].round() as i64 - half, uv[1].round() as i64 - half);
        let side = 2 * half + 1;
        if x < 0 || y < 0 || x + side > view.w as i64 || y + side > view.h as i64 {
            return None;
        }
        // A correlation over few pixels is high by chance: its chance level (one standard
        // deviation of the NCC of unrelated patches, 1/√n) is taken off, with n the pixels that
        // carry information — the view's, or the instruction's where the view's are upsampled.
        let (ncc, kept) = masked_ncc_at(
            view,
            &t,
            x as usize,
            y as usize,
            self.view_filter.as_deref(),
            false,
        );
        // Seen from the other side, a thing's left and right swap: its mirror image is tried too.
        let (ncc, kept) = if pattern_weight < 0.0 {
            let (m, k) = masked_ncc_at(
                view,
                &t,
                x as usize,
                y as usize,
                self.view_filter.as_deref(),
                true,
            );
            if m > ncc { (m, k) } else { (ncc, kept) }
        } else {
            (ncc, kept)
        };
        if kept < MIN_PIXELS {
            return Some(0.0);
        }
        let n = kept.min(self.mask.count).max(1) as f64;
        let pattern = ncc - 1.0 / n.sqrt();
        let at = [uv[0].round(), uv[1].round()];
        let around = self.colours.as_ref().map(|a| {
            view.histogram(at, self.radius * scale)
                .map_or(0.0, |b| overlap(a, &b))
        });
        // With the thing's own colours known: also how much of them, in the amount its size at
        // this scale needs, the disc around the candidate holds; the two count alike.
        let own = self.own_colours.as_ref().map(|(share, count)| {
            let (seen, _) = view.histogram_counts(at, self.radius * scale);
            let expected = count * scale * scale;
            share
                .iter()
                .zip(&seen)
                .map(|(s, w)| (f64::from(*s) * expected).min(f64::from(*w)))
                .sum::<f64>()
                / expected.max(1.0)
        });
        let colours = match (around, own) {
            (Some(a), Some(o)) => 0.5 * (a + o),
            (a, o) => a.or(o).unwrap_or(0.0),
        };
        // From another side, either the pattern still holds (a round thing) or the colours do.
        if pattern_weight < 0.0 {
            return Some(
                (PATTERN_WEIGHT * pattern + (1.0 - PATTERN_WEIGHT) * colours)
                    .max(colours - SIDEWAYS_DISCOUNT),
            );
        }
        Some(pattern_weight * pattern + (1.0 - pattern_weight) * colours)
    }

    /// The best exact score within `reach` pixels of `around`, at `scale` and a step either
    /// side of it.
    pub fn refine(
        &self,
        view: &Prepared,
        around: [f64; 2],
        scale: f64,
        reach: i64,
    ) -> Option<([f64; 2], f64, f64)> {
        self.refine_with(view, around, scale, reach, PATTERN_WEIGHT)
    }

    /// [`Exemplar::refine`] with the pattern counted `pattern_weight` ([`Exemplar::score_with`]).
    pub fn refine_with(
        &self,
        view: &Prepared,
        around: [f64; 2],
        scale: f64,
        reach: i64,
        pattern_weight: f64,
    ) -> Option<([f64; 2], f64, f64)> {
        [scale / 1.1, scale, scale * 1.1]
            .into_iter()
            .filter_map(|s| self.refine_at(view, around, s, reach, pattern_weight))
            .max_by(|a, b| a.1.total_cmp(&b.1))
    }

    /// The best exact score within `reach` pixels of `around` at `scale`.
    fn refine_at(
        &self,
        view: &Prepared,
        around: [f64; 2],
        scale: f64,
        reach: i64,
        pattern_weight: f64,
    ) -> Option<([f64; 2], f64, f64)> {
        let mut best: Option<([f64; 2], f64, f64)> = None;
        for dy in -reach..=reach {
            for dx in -reach..=reach {
                let uv = [around[0].round() + dx as f64, around[1].round() + dy as f64];
                if let Some(v) = self.score_with(view, uv, scale, pattern_weight)
                    && best.is_none_or(|b| v > b.1)
                {
                    best = Some((uv, v, scale));
                }
            }
        }
        best
    }

    /// The best [`CANDIDATES`] places of the exemplar in a view, coarse to fine, each scored
    /// exactly; `allowed` says which places of the view may hold it at all (view pixels and the
    /// radius of the thing there).
    pub fn search(
        &self,
        view_full: &Prepared,
        view_coarse: &Prepared,
        allowed: &dyn Fn([f64; 2], f64) -> bool,
    ) -> Vec<Candidate> {
        let k = view_coarse.factor as f64;
        let c = self.coarse.from_original(self.uv);
        let (w, h) = (view_coarse.w, view_coarse.h);
        // Best coarse score and its scale per coarse position, over all scales.
        let mut best = vec![(f64::NEG_INFINITY, 1.0f64); w * h];
        for &scale in &SCALES {
            let half = ((self.radius * scale / k).round() as usize).max(3);
            let Some(t) = template(self.coarse, c, half, scale, &self.mask) else {
                continue;
            };
            let side = 2 * half + 1;
            if side >= w || side >= h {
                continue;
            }
            // A correlation peak of a template this size is several pixels wide, so a grid of
            // every other position finds every peak; the full-density 3×3 around each promising
            // grid maximum then places it exactly. A quarter of the work of a dense scan.
            let (nx, ny) = (w - side + 1, h - side + 1);
            let (gw, gh) = (nx.div_ceil(2), ny.div_ceil(2));
            let mut grid = vec![f64::NEG_INFINITY; gw * gh];
            for (gy, y) in (0..ny).step_by(2).enumerate() {
                for (gx, x) in (0..nx).step_by(2).enumerate() {
                    grid[gy * gw + gx] = coarse_ncc_at(view_coarse, &t, x, y);
                }
            }
            for gy in 0..gh {
                for gx in 0..gw {
                    let g = grid[gy * gw + gx];
                    if g <= GRID_FLOOR {
                        continue;
                    }
                    let neighbour_better = (gy.saturating_sub(1)..(gy + 2).min(gh)).any(|yy| {
                        (gx.saturating_sub(1)..(gx + 2).min(gw)).any(|xx| grid[yy * gw + xx] > g)
                    });
                    if neighbour_better {
                        continue;
                    }
                    let (x0, y0) = (2 * gx, 2 * gy);
                    for y in y0.saturating_sub(1)..(y0 + 2).min(ny) {
                        for x in x0.saturating_sub(1)..(x0 + 2).min(nx) {
                            let s = if (x, y) == (x0, y0) {
                                g
                            } else {
                                coarse_ncc_at(view_coarse, &t, x, y)
                            };
                            let b = &mut best[(y + half) * w + x + half];
                            if s > b.0 {
                                *b = (s, scale);
                            }
                        }
                    }
                }
            }
        }
        // Local maxima (3×3) where the thing may be.
        let mut scored: Vec<(f64, usize, usize, f64)> = Vec::new();
        for y in 1..h.saturating_sub(1) {
            for x in 1..w.saturating_sub(1) {
                let (s, scale) = best[y * w + x];
                if s <= 0.2 {
                    continue;
                }
                let is_max =
                    (0..3).all(|dy| (0..3).all(|dx| best[(y + dy - 1) * w + x + dx - 1].0 <= s));
                if is_max
                    && allowed(
                        view_coarse.to_original([x as f64, y as f64]),
                        self.radius * scale,
                    )
                {
                    scored.push((s, x, y, scale));
                }
            }
        }
        scored.sort_by(|a, b| b.0.total_cmp(&a.0));
        let min_sep = (self.radius / k).max(2.0);
        let mut kept: Vec<(f64, usize, usize, f64)> = Vec::new();
        for s in scored {
            if kept.len() >= CANDIDATES {
                break;
            }
            if kept.iter().all(|q| {
                ((q.1 as f64 - s.1 as f64).powi(2) + (q.2 as f64 - s.2 as f64).powi(2)).sqrt()
                    > min_sep
            }) {
                kept.push(s);
            }
        }
        let mut found: Vec<Candidate> = kept
            .into_iter()
            .filter_map(|(_, x, y, scale)| {
                // The coarse scan places a thing well but sizes it poorly: placed at the coarse
                // size first, then every size tried there, then place and size fine-tuned.
                let at = view_coarse.to_original([x as f64, y as f64]);
                let reach = view_coarse.factor as i64 + 1;
                let (uv, _, _) = self.refine_at(view_full, at, scale, reach, PATTERN_WEIGHT)?;
                let (uv, _, scale) = SCALES
                    .iter()
                    .filter_map(|&s| self.refine_at(view_full, uv, s, 0, PATTERN_WEIGHT))
                    .max_by(|a, b| a.1.total_cmp(&b.1))?;
                let (uv, score, scale) = self.refine(view_full, uv, scale, 1)?;
                Some(Candidate {
                    uv,
                    score,
                    scale,
                    unmoved: false,
                })
            })
            .collect();
        found.sort_by(|a, b| b.score.total_cmp(&a.score));
        found
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A grey image with a red square and a blue square of side 12 at the given corners.
    fn picture(red: (usize, usize), blue: (usize, usize)) -> Rgb {
        let mut img = Rgb::new(160, 120);
        for (i, v) in img.data.iter_mut().enumerate() {
            *v = 90 + ((i / 3 * 7919) % 23) as u8; // faint texture
        }
        for (at, c) in [(red, [220u8, 30, 30]), (blue, [30u8, 40, 220])] {
            for y in at.1..at.1 + 12 {
                for x in at.0..at.0 + 12 {
                    let i = (y * 160 + x) * 3;
                    img.data[i..i + 3].copy_from_slice(&c);
                }
            }
        }
        img
    }

    #[test]
    fn a_masked_exemplar_finds_its_thing_and_not_its_neighbour() {
        // In the instruction the red square stands right next to the blue one; in the view
        // they are apart. The mask keeps only the red square's side of the patch.
        let instruction = picture((40, 40), (54, 40));
        let view = picture((100, 70), (20, 20));
        let (ins_full, ins_coarse) = (
            Prepared::new(&instruction, 1),
            Prepared::new(&instruction, 2),
        );
        let (view_full, view_coarse) = (Prepared::new(&view, 1), Prepared::new(&view, 2));
        let centre = [45.5, 45.5];
        let mask = Mask::new(centre, 10.0, |x, _| x < 53);
        let ex = Exemplar::new(&ins_full, &ins_coarse, centre, 10.0, mask);
        let found = ex.search(&view_full, &view_coarse, &|_, _| true);
        let best = found[0];
        // On the red square (12 px), not on the blue one beside it.
        assert!(
            (best.uv[0] - 105.5).abs() <= 6.0 && (best.uv[1] - 75.5).abs() <= 6.0,
            "{best:?}"
        );
        assert!(best.score > 0.7, "{best:?}");
        // A place the caller rules out is never a candidate.
        let found = ex.search(&view_full, &view_coarse, &|uv, _| uv[0] < 80.0);
        assert!(found.iter().all(|c| c.uv[0] < 80.0));
    }

    #[test]
    fn the_exact_score_ignores_what_is_outside_the_mask() {
        let instruction = picture((40, 40), (54, 40));
        let ins = Prepared::new(&instruction, 1);
        let mask = Mask::new([45.5, 45.5], 10.0, |x, _| x < 53);
        let ex = Exemplar::new(&ins, &ins, [45.5, 45.5], 10.0, mask);
        // The view's red square has a different neighbour: the masked score is still ~1.
        let view = Prepared::new(&picture((100, 70), (20, 20)), 1);
        let s = ex.score_at(&view, [105.5, 75.5], 1.0).unwrap();
        assert!(s > 0.9, "{s}");
    }
}
