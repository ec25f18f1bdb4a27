//! The masked template and its correlation with a view: which instruction pixels belong to an
//! exemplar ([`Mask`]), the zero-mean unit-norm template sampled from them at one scale, the
//! coarse scan's score (the template against a whole window, normalised by an integral-image
//! lookup; vectorised) and the exact masked NCC, taken over the mask alone.

use super::prepared::Prepared;
use super::{MIN_PIXELS, ViewFilter};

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

    /// Whether the instruction pixel nearest to `(x, y)` is in the mask.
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
pub(super) struct Template {
    pub(super) half: usize,
    /// Row-major RGB; zero outside the mask.
    values: Vec<f32>,
    /// Column and row within the window, and values, of the masked pixels.
    masked: Vec<(usize, usize, [f32; 3])>,
    /// Masked pixels over all pixels of the square.
    fill: f64,
    /// Σ and Σ² of the masked values, so a window that keeps every masked pixel needs neither
    /// sum again.
    masked_sum: f64,
    masked_sq: f64,
    /// The masked pixels as runs along rows.
    runs: Runs,
    /// The same for the template mirrored left to right (a thing seen from its other side),
    /// made the first time a view asks for it (most never do).
    mirror_runs: std::sync::OnceLock<Runs>,
}

impl Template {
    fn mirror_runs(&self) -> &Runs {
        self.mirror_runs.get_or_init(|| {
            let side = 2 * self.half + 1;
            let mut mirrored: Vec<(usize, usize, [f32; 3])> = self
                .masked
                .iter()
                .map(|&(i, j, z)| (side - 1 - i, j, z))
                .collect();
            mirrored.sort_by_key(|&(i, j, _)| (j, i));
            Runs::of(&mirrored)
        })
    }
}

/// Masked pixels as runs along rows (row, first column, length), and their values run after
/// run: what a window that keeps every masked pixel reads, contiguously.
pub(super) struct Runs {
    runs: Vec<(usize, usize, usize)>,
    values: Vec<f32>,
}

impl Runs {
    /// The masked pixels (column, row, values), in row order.
    fn of(masked: &[(usize, usize, [f32; 3])]) -> Runs {
        let mut runs: Vec<(usize, usize, usize)> = Vec::new();
        let mut values = Vec::with_capacity(3 * masked.len());
        for &(i, j, z) in masked {
            match runs.last_mut() {
                Some((row, first, len)) if *row == j && *first + *len == i => *len += 1,
                _ => runs.push((j, i, 1)),
            }
            values.extend_from_slice(&z);
        }
        Runs { runs, values }
    }
}

/// Samples the template from `src` (the level of the search image) around `centre` (level
/// coordinates): `half` search pixels each side, `scale` search pixels per source pixel. The
/// mask is in original instruction pixels. `None` when the masked patch is flat.
pub(super) fn template(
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
                    .then(|| src.sample(x, y)),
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
    let (mut masked_sum, mut masked_sq) = (0f64, 0f64);
    for (p, v) in raw.iter().enumerate() {
        if let Some(v) = v {
            let z = v.map(|c| ((f64::from(c) - mean) / norm) as f32);
            values[p * 3..p * 3 + 3].copy_from_slice(&z);
            masked.push((p % side, p / side, z));
            for tk in z.map(f64::from) {
                masked_sum += tk;
                masked_sq += tk * tk;
            }
        }
    }
    let runs = Runs::of(&masked);
    Some(Template {
        half,
        values,
        masked,
        fill: n as f64 / (side * side) as f64,
        masked_sum,
        masked_sq,
        runs,
        mirror_runs: std::sync::OnceLock::new(),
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
pub(super) fn coarse_ncc_at(img: &Prepared, t: &Template, x: usize, y: usize) -> f64 {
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

/// Σ template × view over the masked pixels of the window whose top-left is (x, y), read run
/// by run (the template's runs or its mirror image's) in eight f32 lanes (the template
/// is zero-mean, so the score subtracts nothing large from this sum); and Σ view and Σ view²
/// over the same pixels, in f64 from the integral images, a run at a time (the score subtracts
/// nearly equal sums of those).
#[inline(always)]
fn window_sums(img: &Prepared, t: &Runs, x: usize, y: usize) -> (f64, f64, f64) {
    let mut total = 0f32;
    let (mut s, mut q) = (0f64, 0f64);
    let mut at = 0;
    for &(j, i, len) in &t.runs {
        let base = ((y + j) * img.w + x + i) * 3;
        let view = &img.data[base..base + 3 * len];
        let template = &t.values[at..at + 3 * len];
        at += 3 * len;
        total += dot(view, template);
        s += img.run(&img.sum, x + i, y + j, len);
        q += img.run(&img.sq, x + i, y + j, len);
    }
    (f64::from(total), s, q)
}

/// [`window_sums`] with AVX where the processor has it (as [`window_dot_widest`]).
fn window_sums_widest(img: &Prepared, t: &Runs, x: usize, y: usize) -> (f64, f64, f64) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx") {
        // SAFETY: `window_sums_avx` only requires AVX, which the processor was just found to have.
        return unsafe { window_sums_avx(img, t, x, y) };
    }
    window_sums(img, t, x, y)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
fn window_sums_avx(img: &Prepared, t: &Runs, x: usize, y: usize) -> (f64, f64, f64) {
    window_sums(img, t, x, y)
}

/// Exact masked NCC at the window whose top-left is (x, y): mean and contrast over the mask,
/// and over those of its pixels whose view pixel `keep` accepts. Returns the NCC and how many
/// pixels it was taken over.
pub(super) fn masked_ncc_at(
    img: &Prepared,
    t: &Template,
    x: usize,
    y: usize,
    keep: Option<&ViewFilter>,
    mirror: bool,
) -> (f64, usize) {
    let side = 2 * t.half + 1;
    let (mut dot, mut s, mut q) = (0f64, 0f64, 0f64);
    let (tsum, tsq, n) = if keep.is_none() {
        // Every masked pixel counts: the template's own sums are known, and the window is read
        // run by run.
        (dot, s, q) = window_sums_widest(img, if mirror { t.mirror_runs() } else { &t.runs }, x, y);
        (t.masked_sum, t.masked_sq, t.masked.len())
    } else {
        let (mut tsum, mut tsq, mut n) = (0f64, 0f64, 0usize);
        for &(i, j, tv) in &t.masked {
            // Mirrored: left and right of the template swapped.
            let i = if mirror { side - 1 - i } else { i };
            if let Some(keep) = keep
                && !keep(img, (x + i) as i64, (y + j) as i64)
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
        (tsum, tsq, n)
    };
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
