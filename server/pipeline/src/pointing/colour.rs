//! Colour names, for labels that name one ("the red cup"): a hue, saturation and value range
//! per name, and the connected regions of a colour in an image, which tell two things of one
//! colour apart and find a thing of the named colour that a poor appearance match missed (a
//! cup half hidden by the arm). The ranges are the usual meaning of the words in HSV, wide
//! enough for shading; a colour word only ever narrows the search, it never finds a thing on
//! its own.

use super::exemplar::Prepared;

/// What a named colour adds to a candidate's score at most (all of its window of that colour),
/// on top of the correlation's 1.
pub const COLOUR_WEIGHT: f64 = 0.3;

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

pub fn hsv(r: f32, g: f32, b: f32) -> (f64, f64, f64) {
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

pub fn in_range(range: &ColourRange, (h, s, v): (f64, f64, f64)) -> bool {
    if s < range.sat.0 || s > range.sat.1 || v < range.val.0 || v > range.val.1 {
        return false;
    }
    match range.hue {
        None => true,
        Some((a, b)) if a <= b => h >= a && h < b,
        Some((a, b)) => h >= a || h < b,
    }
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
    let ((x0, x1), (y0, y1)) = img.disc_box(c, r);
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

    /// A region's centroid.
    pub fn centre(&self, label: u32) -> Option<[f64; 2]> {
        let i = label.checked_sub(1)?;
        self.regions.get(i as usize).map(|r| r.1)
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
