//! Image matching for the built-in pointer: exemplar search by normalised cross-correlation over
//! scales (coarse-to-fine), a calibrated colour-name table, and the cross-view choice of one
//! candidate per view that agrees with the epipolar geometry (a consistent triangulation inside
//! the workspace).

use crossinstruct_core::camera::Camera;
use crossinstruct_core::domain::Workspace;
use crossinstruct_core::lift::{LiftOptions, Lifter, Observation};
use nalgebra::Point2;

use crate::imaging::Rgb;

/// Scales (view pixels per instruction pixel) searched.
pub const SCALES: [f64; 6] = [0.6, 0.75, 0.9, 1.05, 1.25, 1.5];
/// Below this matching score a view is "not visible".
pub const VISIBLE_THRESHOLD: f64 = 0.35;
/// What a named colour adds to a candidate's score at most (all of its window of that colour),
/// on top of the correlation's 1.
pub const COLOUR_WEIGHT: f64 = 0.3;
/// Candidates kept per view before the cross-view choice.
const CANDIDATES: usize = 8;
/// Grid scores at or below this are not refined (see `candidates`).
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
    /// Hue, saturation and value per pixel, computed on first use (every colour's regions read
    /// them).
    hsv: std::sync::OnceLock<Vec<(f64, f64, f64)>>,
}

impl Prepared {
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
        }
    }

    /// Hue (degrees), saturation and value of every pixel, row by row.
    fn hsv(&self) -> &[(f64, f64, f64)] {
        self.hsv.get_or_init(|| {
            self.data
                .chunks_exact(3)
                .map(|p| hsv(p[0], p[1], p[2]))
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

/// A zero-mean, unit-norm template of side `2·half + 1`.
struct Template {
    half: usize,
    values: Vec<f32>,
}

/// Samples a template from `src` (same pyramid level as the search image) centred at `centre`
/// (level coordinates), of half-size `half` search pixels, `scale` search pixels per source pixel.
fn template(src: &Prepared, centre: [f64; 2], half: usize, scale: f64) -> Option<Template> {
    let side = 2 * half + 1;
    let mut values = Vec::with_capacity(side * side * 3);
    for j in 0..side {
        for i in 0..side {
            let x = centre[0] + (i as f64 - half as f64) / scale;
            let y = centre[1] + (j as f64 - half as f64) / scale;
            for k in 0..3 {
                values.push(src.sample(x, y, k));
            }
        }
    }
    let mean = values.iter().map(|&v| f64::from(v)).sum::<f64>() / values.len() as f64;
    let mut norm = 0f64;
    for v in &mut values {
        *v -= mean as f32;
        norm += f64::from(*v) * f64::from(*v);
    }
    let norm = norm.sqrt();
    if norm < 1e-3 {
        return None;
    }
    for v in &mut values {
        *v /= norm as f32;
    }
    Some(Template { half, values })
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
/// order either way (Rust never fuses a multiply and an add on its own), so a match does not
/// depend on the processor.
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

/// NCC of the template with the window whose top-left is (x, y).
fn ncc_at(img: &Prepared, t: &Template, x: usize, y: usize) -> f64 {
    let side = 2 * t.half + 1;
    let total = window_dot_widest(img, t, x, y);
    let n = (side * side * 3) as f64;
    let s = img.window(&img.sum, x, y, side);
    let q = img.window(&img.sq, x, y, side);
    let energy = (q - s * s / n).max(0.0).sqrt();
    if energy < 1e-3 {
        0.0
    } else {
        f64::from(total) / energy
    }
}

/// A candidate location in one view.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    /// Pixel in the original view image.
    pub uv: [f64; 2],
    pub score: f64,
    /// View pixels per instruction pixel.
    pub scale: f64,
}

/// What to look for.
pub struct Query<'a> {
    /// Instruction image at full resolution and at the search level.
    pub exemplar: Option<(&'a Prepared, &'a Prepared, [f64; 2], f64)>,
    pub colour: Option<&'a str>,
    /// The regions of that colour in the view (full resolution), when a colour is named.
    pub regions: Option<&'a ColourRegions>,
    /// Where the exemplar's centre lies from the centroid of the region of that colour it is
    /// on in the instruction image (instruction pixels), when it is on one: a candidate on a
    /// region is then placed by that region, not by the appearance peak.
    pub anchor: Option<[f64; 2]>,
    /// The shape of the region of that colour the exemplar is on, when it is on one: a
    /// candidate gains up to [`SHAPE_WEIGHT`] by how like it its own region is
    /// ([`shape_misfit`]).
    pub shape: Option<RegionShape>,
}

/// Finds the best `CANDIDATES` locations of a query in a view, coarse to fine.
pub fn candidates(query: &Query, view_full: &Prepared, view_coarse: &Prepared) -> Vec<Candidate> {
    let colour = query.colour.and_then(colour_range);
    let mut scored: Vec<(f64, usize, usize, f64)> = Vec::new(); // score, x, y (coarse centre), scale
    let k = view_coarse.factor as f64;
    if let Some((_, ins_coarse, uv, radius)) = query.exemplar {
        let c = ins_coarse.from_original(uv);
        // Best score and its scale per coarse position, over all scales.
        let (w, h) = (view_coarse.w, view_coarse.h);
        let mut best = vec![(f64::NEG_INFINITY, 1.0f64); w * h];
        for &scale in &SCALES {
            let half = ((radius * scale / k).round() as usize).max(3);
            let Some(t) = template(ins_coarse, c, half, scale) else {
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
            let mut grid = vec![f64::NEG_INFINITY; nx.div_ceil(2) * ny.div_ceil(2)];
            let gw = nx.div_ceil(2);
            for (gy, y) in (0..ny).step_by(2).enumerate() {
                for (gx, x) in (0..nx).step_by(2).enumerate() {
                    grid[gy * gw + gx] = ncc_at(view_coarse, &t, x, y);
                }
            }
            let gh = ny.div_ceil(2);
            for gy in 0..gh {
                for gx in 0..gw {
                    let g = grid[gy * gw + gx];
                    // Below this no position nearby can reach the keep threshold of 0.2 (a
                    // grid point is at most one pixel from the peak, where NCC falls slowly).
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
                                ncc_at(view_coarse, &t, x, y)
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
        // Keep local maxima only (3×3), which is all non-maximum suppression would keep.
        for y in 1..h.saturating_sub(1) {
            for x in 1..w.saturating_sub(1) {
                let (s, scale) = best[y * w + x];
                if s <= 0.2 {
                    continue;
                }
                let is_max =
                    (0..3).all(|dy| (0..3).all(|dx| best[(y + dy - 1) * w + x + dx - 1].0 <= s));
                if is_max {
                    scored.push((s, x, y, scale));
                }
            }
        }
        // With a colour named, a place showing none of it is not the thing, however well its
        // surroundings (the table's texture, most of a small object's exemplar) match.
        if let Some(regions) = query.regions {
            let shows = |&(_, x, y, scale): &(f64, usize, usize, f64)| {
                let uv = view_coarse.to_original([x as f64, y as f64]);
                regions.any_within(uv, (radius * scale * 0.6).max(k))
            };
            let (with, without): (Vec<_>, Vec<_>) = scored.into_iter().partition(shows);
            scored = with;
            if scored.is_empty() {
                scored = without;
            }
        }
    } else if let Some(range) = colour {
        // Colour alone: windows by the fraction of pixels of that colour.
        let half = (view_coarse.w.min(view_coarse.h) / 40).max(2);
        for y in half..view_coarse.h.saturating_sub(half) {
            for x in half..view_coarse.w.saturating_sub(half) {
                let f = colour_fraction(view_coarse, [x as f64, y as f64], half as f64, &range);
                if f > 0.3 {
                    scored.push((f, x, y, 1.0));
                }
            }
        }
    }
    scored.sort_by(|a, b| b.0.total_cmp(&a.0));
    let min_sep = query
        .exemplar
        .map(|(_, _, _, r)| (r / k).max(2.0))
        .unwrap_or(3.0);
    let mut kept: Vec<(f64, usize, usize, f64)> = Vec::new();
    for s in scored {
        if kept.len() >= CANDIDATES {
            break;
        }
        if kept.iter().all(|q| {
            let d = ((q.1 as f64 - s.1 as f64).powi(2) + (q.2 as f64 - s.2 as f64).powi(2)).sqrt();
            d > min_sep
        }) {
            kept.push(s);
        }
    }
    let mut found: Vec<Candidate> = kept
        .into_iter()
        .map(|(s, x, y, scale)| {
            let coarse_uv = view_coarse.to_original([x as f64, y as f64]);
            let (uv, mut score) = match query.exemplar {
                Some((ins_full, _, uv0, radius)) => refine(
                    ins_full,
                    uv0,
                    radius,
                    scale,
                    view_full,
                    coarse_uv,
                    view_coarse.factor,
                )
                .unwrap_or((coarse_uv, s)),
                None => (coarse_uv, s),
            };
            if let (Some(range), Some(_)) = (&colour, query.exemplar) {
                let r = query.exemplar.map(|e| e.3 * scale * 0.6).unwrap_or(6.0);
                score += COLOUR_WEIGHT * colour_fraction(view_full, uv, r, range);
            }
            Candidate { uv, score, scale }
        })
        .collect();
    if let (Some(regions), Some(range), Some((ins_full, _, uv0, radius))) =
        (query.regions, &colour, query.exemplar)
    {
        // A region of the colour that no appearance peak fell on is a candidate too, at its
        // centroid: the thing may be partly hidden (the arm in front of a cup), which spoils the
        // correlation but not the colour. Specks far smaller than the exemplar are not things.
        let min_pixels = ((0.05 * std::f64::consts::PI * radius * radius) as usize).max(20);
        let reach = |c: &Candidate| radius * c.scale * 0.6;
        let taken: Vec<u32> = found
            .iter()
            .filter_map(|c| regions.region_near(c.uv, reach(c)))
            .collect();
        for (label, _, centre) in regions.regions(min_pixels) {
            if taken.contains(&label) {
                continue;
            }
            let best = SCALES
                .iter()
                .filter_map(|&scale| {
                    let at = view_full.from_original(centre);
                    refine(ins_full, uv0, radius, scale, view_full, at, 1).map(|r| (r, scale))
                })
                .max_by(|a, b| a.0.1.total_cmp(&b.0.1));
            if let Some(((uv, ncc), scale)) = best {
                let score = ncc
                    + COLOUR_WEIGHT * colour_fraction(view_full, uv, radius * scale * 0.6, range);
                found.push(Candidate { uv, score, scale });
            }
        }
        if let Some(expected) = query.shape {
            for c in &mut found {
                let misfit = regions
                    .region_near(c.uv, reach(c))
                    .and_then(|l| regions.shape(l))
                    .map_or(SHAPE_MISFIT_CAP, |seen| {
                        shape_misfit(seen, expected, c.scale)
                    });
                c.score += SHAPE_WEIGHT * (1.0 - misfit / SHAPE_MISFIT_CAP);
            }
        }
        // The exemplar holds more than the thing (the table around a small cup, the fingers
        // over it), and the correlation peak drifts towards whatever of that matches best; the
        // thing's own colour region does not drift.
        if let Some(offset) = query.anchor {
            for c in &mut found {
                let region = regions.region_near(c.uv, reach(c));
                if let Some(centre) = region.and_then(|l| regions.centre(l)) {
                    c.uv = [
                        centre[0] + c.scale * offset[0],
                        centre[1] + c.scale * offset[1],
                    ];
                }
            }
            found.sort_by(|a, b| b.score.total_cmp(&a.score));
            let mut kept: Vec<Candidate> = Vec::with_capacity(found.len());
            for c in found {
                if kept.iter().all(|k| k.uv != c.uv) {
                    kept.push(c);
                }
            }
            found = kept;
        }
    }
    found
}

/// Full-resolution search around a coarse hit.
fn refine(
    ins_full: &Prepared,
    uv0: [f64; 2],
    radius: f64,
    scale: f64,
    view: &Prepared,
    around: [f64; 2],
    factor: usize,
) -> Option<([f64; 2], f64)> {
    let half = ((radius * scale).round() as usize).max(3);
    let t = template(ins_full, uv0, half, scale)?;
    let side = 2 * half + 1;
    if side >= view.w || side >= view.h {
        return None;
    }
    let reach = factor as i64 + 1;
    let mut best: Option<([f64; 2], f64)> = None;
    for dy in -reach..=reach {
        for dx in -reach..=reach {
            let cx = around[0].round() as i64 + dx;
            let cy = around[1].round() as i64 + dy;
            let (x, y) = (cx - half as i64, cy - half as i64);
            if x < 0 || y < 0 || x as usize + side > view.w || y as usize + side > view.h {
                continue;
            }
            let s = ncc_at(view, &t, x as usize, y as usize);
            if best.is_none_or(|b| s > b.1) {
                best = Some(([cx as f64, cy as f64], s));
            }
        }
    }
    best
}

/// A colour name as a hue range (degrees) with saturation and value bounds.
#[derive(Debug, Clone, Copy)]
pub struct ColourRange {
    hue: Option<(f64, f64)>,
    sat: (f64, f64),
    val: (f64, f64),
}

/// The calibrated colour-name table (HSV; hue ranges may wrap through 0°).
pub fn colour_range(name: &str) -> Option<ColourRange> {
    let r = |h0: f64, h1: f64| ColourRange {
        hue: Some((h0, h1)),
        sat: (0.45, 1.0),
        val: (0.25, 1.0),
    };
    Some(match name {
        "red" => r(340.0, 15.0),
        "orange" => r(15.0, 40.0),
        "yellow" => r(40.0, 70.0),
        "green" => r(70.0, 165.0),
        "cyan" => r(165.0, 200.0),
        "blue" => r(200.0, 255.0),
        "purple" => r(255.0, 300.0),
        "pink" => r(300.0, 340.0),
        "brown" => ColourRange {
            hue: Some((10.0, 40.0)),
            sat: (0.35, 1.0),
            val: (0.1, 0.55),
        },
        "white" => ColourRange {
            hue: None,
            sat: (0.0, 0.18),
            val: (0.75, 1.0),
        },
        "black" => ColourRange {
            hue: None,
            sat: (0.0, 1.0),
            val: (0.0, 0.18),
        },
        "gray" | "grey" => ColourRange {
            hue: None,
            sat: (0.0, 0.15),
            val: (0.25, 0.75),
        },
        _ => return None,
    })
}

fn hsv(r: f32, g: f32, b: f32) -> (f64, f64, f64) {
    let (r, g, b) = (f64::from(r), f64::from(g), f64::from(b));
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let d = max - min;
    let h = if d < 1e-9 {
        0.0
    } else if max == r {
        // (g − b)/d is in [−1, 1]: rem_euclid(6) without the general remainder.
        let x = (g - b) / d;
        60.0 * if x < 0.0 { x + 6.0 } else { x }
    } else if max == g {
        60.0 * ((b - r) / d + 2.0)
    } else {
        60.0 * ((r - g) / d + 4.0)
    };
    let s = if max > 0.0 { d / max } else { 0.0 };
    (h, s, max)
}

pub fn matches_colour(range: &ColourRange, p: [f32; 3]) -> bool {
    in_range(range, hsv(p[0], p[1], p[2]))
}

fn in_range(range: &ColourRange, (h, s, v): (f64, f64, f64)) -> bool {
    if s < range.sat.0 || s > range.sat.1 || v < range.val.0 || v > range.val.1 {
        return false;
    }
    match range.hue {
        None => true,
        Some((a, b)) if a <= b => h >= a && h < b,
        Some((a, b)) => h >= a || h < b,
    }
}

/// The two ends of a thin mark of one colour (a line drawn on the table), in the image's pixels:
/// the 2nd and 98th percentiles of that colour's pixels along their principal axis. `None`
/// when too few pixels have the colour or they do not form an elongated mark.
pub fn mark_ends(img: &Prepared, range: &ColourRange) -> Option<[[f64; 2]; 2]> {
    let mut pts: Vec<[f64; 2]> = Vec::new();
    let hsv = img.hsv();
    for y in 0..img.h {
        for x in 0..img.w {
            if in_range(range, hsv[y * img.w + x]) {
                pts.push(img.to_original([x as f64, y as f64]));
            }
        }
    }
    if pts.len() < 20 {
        return None;
    }
    let n = pts.len() as f64;
    let mean = pts
        .iter()
        .fold([0.0, 0.0], |m, p| [m[0] + p[0] / n, m[1] + p[1] / n]);
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in &pts {
        let (dx, dy) = (p[0] - mean[0], p[1] - mean[1]);
        sxx += dx * dx / n;
        sxy += dx * dy / n;
        syy += dy * dy / n;
    }
    // Eigenvalues of the 2×2 covariance; a mark is at least 3× longer than wide (λ ratio 9).
    let half_trace = (sxx + syy) / 2.0;
    let root = (((sxx - syy) / 2.0).powi(2) + sxy * sxy).sqrt();
    let (major, minor) = (half_trace + root, (half_trace - root).max(0.0));
    if !(major > 9.0 * minor && major > 4.0) {
        return None;
    }
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let axis = [angle.cos(), angle.sin()];
    let mut along: Vec<f64> = pts
        .iter()
        .map(|p| (p[0] - mean[0]) * axis[0] + (p[1] - mean[1]) * axis[1])
        .collect();
    along.sort_by(f64::total_cmp);
    let at = |q: f64| along[((along.len() - 1) as f64 * q).round() as usize];
    let end = |s: f64| [mean[0] + axis[0] * s, mean[1] + axis[1] * s];
    Some([end(at(0.02)), end(at(0.98))])
}

/// The centre of the one compact thing of a colour in the image (the centroid of its pixels),
/// `None` when too few pixels have the colour or they spread over much of the image.
pub fn colour_blob_centre(img: &Prepared, range: &ColourRange) -> Option<[f64; 2]> {
    let (mut n, mut sx, mut sy, mut sxx, mut syy) = (0.0, 0.0, 0.0, 0.0, 0.0);
    let hsv = img.hsv();
    for y in 0..img.h {
        for x in 0..img.w {
            if in_range(range, hsv[y * img.w + x]) {
                let p = img.to_original([x as f64, y as f64]);
                n += 1.0;
                sx += p[0];
                sy += p[1];
                sxx += p[0] * p[0];
                syy += p[1] * p[1];
            }
        }
    }
    if n < 20.0 {
        return None;
    }
    let (mx, my) = (sx / n, sy / n);
    let spread = ((sxx / n - mx * mx).max(0.0) + (syy / n - my * my).max(0.0)).sqrt();
    let size = (img.w.max(img.h) * img.factor) as f64;
    (spread < 0.1 * size).then_some([mx, my])
}

/// Fraction of pixels of a colour in the disc of `radius` around `c` (level coordinates).
pub fn colour_fraction(img: &Prepared, c: [f64; 2], radius: f64, range: &ColourRange) -> f64 {
    let (hit, n) = colour_pixels(img, c, radius, range);
    if n == 0 { 0.0 } else { hit as f64 / n as f64 }
}

/// How many pixels of the disc of `radius` around `c` (level coordinates) have a colour, and
/// how many pixels the disc holds inside the image.
pub fn colour_pixels(
    img: &Prepared,
    c: [f64; 2],
    radius: f64,
    range: &ColourRange,
) -> (usize, usize) {
    let r = radius.max(1.0);
    let (mut hit, mut n) = (0usize, 0usize);
    let (x0, x1) = (
        (c[0] - r).floor().max(0.0) as usize,
        ((c[0] + r).ceil() as usize).min(img.w.saturating_sub(1)),
    );
    let (y0, y1) = (
        (c[1] - r).floor().max(0.0) as usize,
        ((c[1] + r).ceil() as usize).min(img.h.saturating_sub(1)),
    );
    for y in y0..=y1 {
        for x in x0..=x1 {
            if (x as f64 - c[0]).powi(2) + (y as f64 - c[1]).powi(2) > r * r {
                continue;
            }
            n += 1;
            let i = (y * img.w + x) * 3;
            if matches_colour(range, [img.data[i], img.data[i + 1], img.data[i + 2]]) {
                hit += 1;
            }
        }
    }
    (hit, n)
}

/// How many pixels of the whole image have each colour, in one pass.
pub fn colour_counts(img: &Prepared, ranges: &[ColourRange]) -> Vec<usize> {
    let mut counts = vec![0; ranges.len()];
    for &hsv in img.hsv() {
        for (count, range) in counts.iter_mut().zip(ranges) {
            *count += usize::from(in_range(range, hsv));
        }
    }
    counts
}

/// The connected regions (8-connected) of one colour in a full-resolution image: what tells
/// apart two things of one colour (a cup and the plate it goes on), and finds a thing of the
/// named colour that a poor appearance match missed (a cup half hidden by the arm). An integral
/// table of the colour's pixels answers "any of it near here" in O(1).
pub struct ColourRegions {
    w: usize,
    h: usize,
    /// Region number per pixel, 0 where the pixel is not of the colour.
    labels: Vec<u32>,
    /// Per region (number − 1): pixel count, centroid, and variances along x and y.
    regions: Vec<(usize, [f64; 2], [f64; 2])>,
    counts: Vec<u32>,
}

impl ColourRegions {
    /// `img` must be at full resolution (factor 1): its coordinates are the view's pixels.
    pub fn new(img: &Prepared, range: &ColourRange) -> Self {
        let (w, h) = (img.w, img.h);
        let mut counts = vec![0u32; (w + 1) * (h + 1)];
        let mut labels = vec![0u32; w * h];
        const UNSEEN: u32 = u32::MAX;
        let hsv = img.hsv();
        for y in 0..h {
            let mut row = 0u32;
            for x in 0..w {
                let hit = in_range(range, hsv[y * w + x]);
                if hit {
                    labels[y * w + x] = UNSEEN;
                }
                row += u32::from(hit);
                counts[(y + 1) * (w + 1) + x + 1] = counts[y * (w + 1) + x + 1] + row;
            }
        }
        let mut regions = Vec::new();
        let mut stack = Vec::new();
        for start in 0..w * h {
            if labels[start] != UNSEEN {
                continue;
            }
            let label = regions.len() as u32 + 1;
            labels[start] = label;
            stack.push(start);
            let (mut n, mut sx, mut sy, mut sxx, mut syy) = (0usize, 0.0, 0.0, 0.0, 0.0);
            while let Some(i) = stack.pop() {
                let (x, y) = ((i % w) as f64, (i / w) as f64);
                n += 1;
                sx += x;
                sy += y;
                sxx += x * x;
                syy += y * y;
                let (x, y) = (i % w, i / w);
                for yy in y.saturating_sub(1)..(y + 2).min(h) {
                    for xx in x.saturating_sub(1)..(x + 2).min(w) {
                        let j = yy * w + xx;
                        if labels[j] == UNSEEN {
                            labels[j] = label;
                            stack.push(j);
                        }
                    }
                }
            }
            let (mx, my) = (sx / n as f64, sy / n as f64);
            // A pixel is a unit square: its own variance (1/12) keeps a one-pixel-thin region's
            // finite.
            let var = |s2: f64, m: f64| (s2 / n as f64 - m * m).max(0.0) + 1.0 / 12.0;
            regions.push((n, [mx, my], [var(sxx, mx), var(syy, my)]));
        }
        ColourRegions {
            w,
            h,
            labels,
            regions,
            counts,
        }
    }

    /// Whether any pixel of the square of half-side `reach` around `uv` has the colour.
    pub fn any_within(&self, uv: [f64; 2], reach: f64) -> bool {
        let (lo, hi) = self.window(uv, reach);
        let w1 = self.w + 1;
        let c = &self.counts;
        c[hi[1] * w1 + hi[0]] + c[lo[1] * w1 + lo[0]]
            > c[lo[1] * w1 + hi[0]] + c[hi[1] * w1 + lo[0]]
    }

    /// The region at `uv`, or else the nearest one within `reach` pixels (a point on a rim).
    pub fn region_near(&self, uv: [f64; 2], reach: f64) -> Option<u32> {
        let (lo, hi) = self.window(uv, reach);
        let mut best: Option<(f64, u32)> = None;
        for y in lo[1]..hi[1] {
            for x in lo[0]..hi[0] {
                let label = self.labels[y * self.w + x];
                if label == 0 {
                    continue;
                }
                let d = (x as f64 - uv[0]).powi(2) + (y as f64 - uv[1]).powi(2);
                if d <= reach * reach && best.is_none_or(|b| d < b.0) {
                    best = Some((d, label));
                }
            }
        }
        best.map(|b| b.1)
    }

    /// The region at `uv` itself.
    pub fn region_at(&self, uv: [f64; 2]) -> Option<u32> {
        let (x, y) = (uv[0].round(), uv[1].round());
        if x < 0.0 || y < 0.0 || x >= self.w as f64 || y >= self.h as f64 {
            return None;
        }
        Some(self.labels[y as usize * self.w + x as usize]).filter(|&l| l != 0)
    }

    /// A region's centroid.
    pub fn centre(&self, label: u32) -> Option<[f64; 2]> {
        let i = label.checked_sub(1)?;
        self.regions.get(i as usize).map(|r| r.1)
    }

    /// A region's shape as the log of its spread across over its spread down the image
    /// (0 for a disc seen straight on; a plate seen from the side is wide, above 0; a standing
    /// cup tall, below 0). Upright cameras keep the sign from any viewpoint.
    pub fn elongation(&self, label: u32) -> Option<f64> {
        let i = label.checked_sub(1)?;
        let r = self.regions.get(i as usize)?;
        Some(0.5 * (r.2[0] / r.2[1]).ln())
    }

    /// A region's shape, for comparing it with the same thing's region in another image.
    pub fn shape(&self, label: u32) -> Option<RegionShape> {
        Some(RegionShape {
            elongation: self.elongation(label)?,
            pixels: self.size(label) as f64,
        })
    }

    /// How many pixels a region (a number from [`ColourRegions::region_near`]) holds.
    pub fn size(&self, label: u32) -> usize {
        label
            .checked_sub(1)
            .and_then(|i| self.regions.get(i as usize))
            .map_or(0, |r| r.0)
    }

    /// Every region of at least `min_pixels`: its number, pixel count and centroid.
    pub fn regions(&self, min_pixels: usize) -> impl Iterator<Item = (u32, usize, [f64; 2])> + '_ {
        self.regions
            .iter()
            .enumerate()
            .filter(move |(_, r)| r.0 >= min_pixels)
            .map(|(i, r)| (i as u32 + 1, r.0, r.1))
    }

    /// The clamped pixel window `[lo, hi)` of half-side `reach` around `uv`.
    fn window(&self, uv: [f64; 2], reach: f64) -> ([usize; 2], [usize; 2]) {
        let r = reach.max(0.0);
        let lo = |c: f64, n: usize| ((c - r).round().max(0.0) as usize).min(n);
        let hi = |c: f64, n: usize| (((c + r).round() + 1.0).max(0.0) as usize).min(n);
        (
            [lo(uv[0], self.w), lo(uv[1], self.h)],
            [hi(uv[0], self.w), hi(uv[1], self.h)],
        )
    }
}

/// What a colour region looks like: its [`ColourRegions::elongation`] and its size in pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RegionShape {
    pub elongation: f64,
    pub pixels: f64,
}

/// What a candidate whose region has just the exemplar region's shape adds to its score; a
/// misfit of [`SHAPE_MISFIT_CAP`] or more (or no region at all) adds nothing.
pub const SHAPE_WEIGHT: f64 = 0.5;
/// The most a shape misfit counts for: beyond it, shapes say nothing more.
pub const SHAPE_MISFIT_CAP: f64 = 1.5;
/// Size ratios within this factor of the expected one say nothing: the scale is known to a
/// step of the search, and a thing may be partly hidden.
const SIZE_SLACK: f64 = 2.0;

/// How unlike a region seen at `scale` (view pixels per instruction pixel) is to the one the
/// exemplar is on: the difference of elongations (a standing cup is tall, its plate wide, from
/// any upright viewpoint) plus the log of the size ratio beyond [`SIZE_SLACK`] (a gripper's
/// fingers are five times the handle's size at the handle's scale), at most the cap.
pub fn shape_misfit(seen: RegionShape, expected: RegionShape, scale: f64) -> f64 {
    let size = (seen.pixels / (expected.pixels * scale * scale)).ln().abs();
    let misfit = (seen.elongation - expected.elongation).abs() + (size - SIZE_SLACK.ln()).max(0.0);
    misfit.min(SHAPE_MISFIT_CAP)
}

/// The choice per view, `None` where not visible.
pub type Choice = Vec<Option<Candidate>>;

/// Picks one candidate per view (or none) so that the chosen pixels triangulate consistently
/// inside the workspace: the sum of matching scores, minus a penalty growing with the
/// reprojection error of their triangulation, which is how far they are from one another's
/// epipolar lines. Without two views' candidates, each view's best above the threshold.
pub fn choose(
    cameras: &[Camera],
    per_view: &[Vec<Candidate>],
    workspace: Option<&Workspace>,
    pixel_sigma: f64,
) -> Choice {
    match ranked(cameras, per_view, workspace, pixel_sigma, 1)
        .into_iter()
        .next()
    {
        Some((_, choice)) => choice,
        None => per_view
            .iter()
            .map(|c| c.first().copied().filter(|c| c.score >= VISIBLE_THRESHOLD))
            .collect(),
    }
}

/// The `keep` best cross-view choices by the value [`choose`] maximises, best first; empty
/// when there are not two views with candidates (or too many combinations to try).
pub fn ranked(
    cameras: &[Camera],
    per_view: &[Vec<Candidate>],
    workspace: Option<&Workspace>,
    pixel_sigma: f64,
    keep: usize,
) -> Vec<(f64, Choice)> {
    let m = per_view.len();
    if m < 2 || cameras.len() != m || keep == 0 {
        return Vec::new();
    }
    let options = LiftOptions::default();
    let mut lifter = Lifter::new();
    // Each view: its candidates above threshold; enumerate combinations (bounded).
    let lists: Vec<Vec<Candidate>> = per_view
        .iter()
        .map(|c| {
            c.iter()
                .copied()
                .filter(|c| c.score >= VISIBLE_THRESHOLD)
                .take(CANDIDATES)
                .collect()
        })
        .collect();
    let total: usize = lists.iter().map(|l| l.len().max(1)).product();
    if total > 5000 || lists.iter().filter(|l| !l.is_empty()).count() < 2 {
        return Vec::new();
    }
    let mut best: Vec<(f64, Choice)> = Vec::with_capacity(keep + 1);
    let mut idx = vec![0usize; m];
    loop {
        let choice: Choice = (0..m).map(|v| lists[v].get(idx[v]).copied()).collect();
        let obs: Vec<Option<Observation>> = choice
            .iter()
            .map(|c| {
                c.map(|c| {
                    Observation::isotropic(Point2::new(c.uv[0], c.uv[1]), pixel_sigma.max(1.0))
                })
            })
            .collect();
        let score_sum: f64 = choice.iter().flatten().map(|c| c.score).sum();
        let value = match lifter.lift(cameras, &obs, &options, 0) {
            Ok(p) => {
                let e = p.reprojection_error_px;
                let mut v = score_sum - 0.15 * ((e / 6.0).powi(2)).min(10.0);
                if let Some(ws) = workspace
                    && !ws.contains([p.mean.x, p.mean.y, p.mean.z], 0.1)
                {
                    v -= 1.0;
                }
                v
            }
            Err(_) => score_sum - 2.0,
        };
        // Insert keeping the list sorted, best first; ties keep the earlier combination.
        if best.len() < keep || best.last().is_some_and(|b| value > b.0) {
            let at = best.partition_point(|b| b.0 >= value);
            best.insert(at, (value, choice));
            best.truncate(keep);
        }
        // Next combination.
        let mut v = 0;
        loop {
            if v == m {
                return best;
            }
            idx[v] += 1;
            if idx[v] < lists[v].len().max(1) {
                break;
            }
            idx[v] = 0;
            v += 1;
        }
    }
}
