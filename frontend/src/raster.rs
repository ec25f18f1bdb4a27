//! A small software rasteriser for sketch strokes: round-capped, round-joined polylines and
//! arrowheads painted into an RGBA buffer the editor hands to its canvas in one copy.
//!
//! Why not the canvas: without a GPU, Chromium strokes every wide polyline by building its
//! outline (round joins at each of its points) and filling that, about 2 µs a segment and 10 µs
//! a path, so 2,000 freehand strokes take ~100 ms per full redraw, batched into shared paths or
//! not. Coverage from the distance to each segment paints the same shapes (a stroke of width
//! `w` is every point within `w / 2` of its polyline) in a few milliseconds.

use crossinstruct_core::domain::{Stroke, StrokeKind};

use crate::document::{arrow_base, arrowhead};

/// Straight (not premultiplied) RGBA, row-major, as `ImageData` wants it.
#[derive(Debug, Default)]
pub struct Raster {
    pub width: usize,
    pub height: usize,
    pub rgba: Vec<u8>,
    /// Coverage of the shape being painted, over `scratch_box`: one stroke is composited once
    /// even where its segments overlap, as a canvas fills a stroke's outline once.
    scratch: Vec<f32>,
    /// Per scratch row, the columns `lo..hi` (relative to the box) that may be covered, so
    /// compositing skips the empty parts of a curvy stroke's box.
    rows: Vec<(usize, usize)>,
    /// The box every painted pixel is in, if any: only it needs copying out.
    painted: Option<PixelBox>,
    /// Reused between strokes: the stroke's points in buffer pixels, and simplified.
    moved: Vec<[f64; 2]>,
    simplified: Vec<[f64; 2]>,
    simplify_scratch: Simplify,
}

/// Image pixels to buffer pixels: `buffer = image * scale + offset`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transform {
    pub scale: f64,
    pub offset: [f64; 2],
}

impl Transform {
    fn apply(&self, p: [f64; 2]) -> [f64; 2] {
        [
            p[0] * self.scale + self.offset[0],
            p[1] * self.scale + self.offset[1],
        ]
    }
}

/// An integer pixel box, `x0..x1 × y0..y1`.
#[derive(Debug, Clone, Copy)]
struct PixelBox {
    x0: usize,
    y0: usize,
    x1: usize,
    y1: usize,
}

impl Raster {
    /// Clears to transparent at `width × height`, keeping the allocation.
    pub fn reset(&mut self, width: usize, height: usize) {
        self.width = width;
        self.height = height;
        self.rgba.clear();
        self.rgba.resize(width * height * 4, 0);
        self.painted = None;
    }

    /// `[x, y, width, height]` of a box holding every painted pixel, if any was.
    pub fn painted(&self) -> Option<[u32; 4]> {
        self.painted.map(|b| {
            let n = |v: usize| u32::try_from(v).unwrap_or(u32::MAX);
            [n(b.x0), n(b.y0), n(b.x1 - b.x0), n(b.y1 - b.y0)]
        })
    }

    /// Straight RGBA of the pixel at `(x, y)`.
    pub fn pixel(&self, x: usize, y: usize) -> [u8; 4] {
        let i = (y * self.width + x) * 4;
        [
            self.rgba[i],
            self.rgba[i + 1],
            self.rgba[i + 2],
            self.rgba[i + 3],
        ]
    }

    /// Paints a stroke as the canvas would (`lineCap`/`lineJoin` round, the ellipse closed, the
    /// arrowhead filled after the line), at opacity `alpha`, moved by `shift` image pixels.
    pub fn stroke(&mut self, s: &Stroke, t: Transform, alpha: f64, shift: [f64; 2]) {
        let finite = s
            .points
            .iter()
            .all(|p| p[0].is_finite() && p[1].is_finite());
        if s.points.len() < 2 || !finite || alpha.is_nan() || alpha <= 0.0 {
            return; // a lone point is an empty path to a canvas too
        }
        let mut moved = std::mem::take(&mut self.moved);
        moved.clear();
        moved.extend(
            s.points
                .iter()
                .map(|p| t.apply([p[0] + shift[0], p[1] + shift[1]])),
        );
        let mut pts = std::mem::take(&mut self.simplified);
        self.simplify_scratch.run(&moved, SIMPLIFY_PX, &mut pts);
        let r = (s.width * t.scale / 2.0).max(0.0);
        if let Some(area) = self.clip(bounds(&pts), r + 1.0) {
            self.begin(area);
            for w in pts.windows(2) {
                self.capsule(area, w[0], w[1], r);
            }
            if s.kind == StrokeKind::Ellipse {
                self.capsule(area, pts[pts.len() - 1], pts[0], r);
            }
            self.composite(area, s.color.0, alpha);
        }
        self.moved = moved;
        self.simplified = pts;
        self.arrow(s, t, alpha, shift);
    }

    fn arrow(&mut self, s: &Stroke, t: Transform, alpha: f64, shift: [f64; 2]) {
        if s.kind != StrokeKind::Arrow {
            return;
        }
        let moved = |p: [f64; 2]| [p[0] + shift[0], p[1] + shift[1]];
        let (Some(tip), Some(base)) = (s.points.last(), arrow_base(&s.points, s.width)) else {
            return;
        };
        let Some([l, r]) = arrowhead(base, *tip, s.width) else {
            return;
        };
        let tri = [t.apply(moved(*tip)), t.apply(moved(l)), t.apply(moved(r))];
        let Some(area) = self.clip(bounds(&tri), 1.0) else {
            return;
        };
        self.begin(area);
        self.triangle(area, tri);
        self.composite(area, s.color.0, alpha);
    }

    /// The pixels within `margin` of `b`, inside the buffer.
    fn clip(&self, b: [f64; 4], margin: f64) -> Option<PixelBox> {
        let lo = |v: f64, max: usize| ((v - margin).floor().max(0.0) as usize).min(max);
        let hi = |v: f64, max: usize| ((v + margin).ceil().max(0.0) as usize).min(max);
        let area = PixelBox {
            x0: lo(b[0], self.width),
            y0: lo(b[1], self.height),
            x1: hi(b[2], self.width),
            y1: hi(b[3], self.height),
        };
        (b.iter().all(|v| v.is_finite()) && area.x0 < area.x1 && area.y0 < area.y1).then_some(area)
    }

    fn begin(&mut self, area: PixelBox) {
        // The scratch is all zeros between shapes (`composite` clears what it reads), so it only
        // has to be long enough: no pass over the whole box per stroke.
        let n = (area.x1 - area.x0) * (area.y1 - area.y0);
        if self.scratch.len() < n {
            self.scratch.resize(n, 0.0);
        }
        self.rows.clear();
        self.rows.resize(area.y1 - area.y0, (usize::MAX, 0));
    }

    /// Adds the points within `r` of segment `a`–`b` to the scratch coverage (antialiased over
    /// one pixel; lines thinner than a pixel get their width as coverage, like a hairline).
    /// Each row visits only the pixels the capsule can reach: for a short segment those near the
    /// part of it within reach of the row, for a long one the row's exact span.
    fn capsule(&mut self, area: PixelBox, a: [f64; 2], b: [f64; 2], r: f64) {
        let (edge, peak) = (r + 0.5, (2.0 * r).min(1.0));
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len2 = dx * dx + dy * dy;
        let len = len2.sqrt();
        let inv = if len2 > 0.0 { 1.0 / len2 } else { 0.0 };
        let stride = area.x1 - area.x0;
        let y_lo = ((a[1].min(b[1]) - edge).floor().max(area.y0 as f64)) as usize;
        let y_hi = ((a[1].max(b[1]) + edge).ceil().min(area.y1 as f64)).max(0.0) as usize;
        // A short segment (most of a freehand stroke) needs no exact span per row: the points
        // of the segment within `edge` of the row, widened by `edge`, bound it and cost no
        // square root. Long ones get the exact span, which skips much more.
        let short = len <= SHORT_SEGMENT * edge;
        let inv_dy = if dy.abs() > 1e-9 { 1.0 / dy } else { 0.0 };
        let seg = SegmentRows::new(a, b, len);
        let (x_min, x_max) = (area.x0 as f64, area.x1 as f64);
        for y in y_lo..y_hi {
            let yc = y as f64 + 0.5;
            let (xl, xr) = if short {
                let (t0, t1) = if inv_dy == 0.0 {
                    (0.0, 1.0)
                } else {
                    let (p, q) = ((yc - edge - a[1]) * inv_dy, (yc + edge - a[1]) * inv_dy);
                    (p.min(q).max(0.0), p.max(q).min(1.0))
                };
                if t0 > t1 {
                    continue;
                }
                let (xa, xb) = (a[0] + t0 * dx, a[0] + t1 * dx);
                (xa.min(xb) - edge, xa.max(xb) + edge)
            } else {
                let Some(span) = capsule_row_with(a, b, seg, len, edge, yc) else {
                    continue;
                };
                span
            };
            let x0 = ((xl - 0.5).ceil().max(x_min)) as usize;
            let x1 = ((xr - 0.5).floor() + 1.0).clamp(0.0, x_max) as usize;
            if x0 >= x1 {
                continue;
            }
            let used = &mut self.rows[y - area.y0];
            *used = (used.0.min(x0 - area.x0), used.1.max(x1 - area.x0));
            let py = yc - a[1];
            let row = &mut self.scratch[(y - area.y0) * stride..][..stride];
            // The projection onto the segment grows by dx·inv per pixel along the row.
            let px = x0 as f64 + 0.5 - a[0];
            let along = (px * dx + py * dy) * inv;
            let step = dx * inv;
            // Branch-free, so that it vectorises and no pixel costs a mispredicted branch:
            // coverage `edge − d` clamped to `[0, peak]`, kept where it beats what is there.
            let (edge32, peak32) = (edge as f32, peak as f32);
            let (dx32, dy32, py32, step32) = (dx as f32, dy as f32, py as f32, step as f32);
            let (px0, along0) = (px as f32, along as f32);
            // Comparisons and selects rather than `clamp`/`max`, whose NaN rules have no
            // single packed instruction (wasm's `pmin`/`pmax` are exactly these selects).
            let min = |x: f32, y: f32| if y < x { y } else { x };
            let max = |x: f32, y: f32| if x < y { y } else { x };
            for (k, cell) in row[x0 - area.x0..x1 - area.x0].iter_mut().enumerate() {
                let k = k as f32;
                let t = min(max(along0 + k * step32, 0.0), 1.0);
                let (ex, ey) = (px0 + k - t * dx32, py32 - t * dy32);
                let c = min(max(edge32 - (ex * ex + ey * ey).sqrt(), 0.0), peak32);
                *cell = max(*cell, c);
            }
        }
    }

    /// Fills a triangle into the scratch coverage, antialiased over one pixel at its edges.
    fn triangle(&mut self, area: PixelBox, tri: [[f64; 2]; 3]) {
        // Edges as unit normals pointing inwards, whichever way the corners wind.
        let twice_area = (tri[1][0] - tri[0][0]) * (tri[2][1] - tri[0][1])
            - (tri[1][1] - tri[0][1]) * (tri[2][0] - tri[0][0]);
        if twice_area.abs() < 1e-12 {
            return;
        }
        let sign = twice_area.signum();
        let edges: Vec<([f64; 2], [f64; 2])> = (0..3)
            .map(|i| {
                let (a, b) = (tri[i], tri[(i + 1) % 3]);
                let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
                let len = (dx * dx + dy * dy).sqrt().max(1e-12);
                (a, [-dy * sign / len, dx * sign / len])
            })
            .collect();
        let stride = area.x1 - area.x0;
        for y in area.y0..area.y1 {
            self.rows[y - area.y0] = (0, stride);
            for x in area.x0..area.x1 {
                let p = [x as f64 + 0.5, y as f64 + 0.5];
                let inside = edges
                    .iter()
                    .map(|(a, n)| (p[0] - a[0]) * n[0] + (p[1] - a[1]) * n[1])
                    .fold(f64::INFINITY, f64::min);
                self.scratch[(y - area.y0) * stride + x - area.x0] =
                    (inside + 0.5).clamp(0.0, 1.0) as f32;
            }
        }
    }

    /// Source-over of `rgb` at `alpha` × the scratch coverage.
    fn composite(&mut self, area: PixelBox, rgb: [u8; 3], alpha: f64) {
        let alpha = alpha.clamp(0.0, 1.0) as f32;
        self.painted = Some(match self.painted {
            None => area,
            Some(b) => PixelBox {
                x0: b.x0.min(area.x0),
                y0: b.y0.min(area.y0),
                x1: b.x1.max(area.x1),
                y1: b.y1.max(area.y1),
            },
        });
        let src = rgb.map(f32::from);
        let stride = area.x1 - area.x0;
        for y in area.y0..area.y1 {
            let (lo, hi) = self.rows[y - area.y0];
            if lo >= hi {
                continue;
            }
            let cover = &mut self.scratch[(y - area.y0) * stride..][lo..hi];
            let line = &mut self.rgba[(y * self.width + area.x0 + lo) * 4..][..(hi - lo) * 4];
            for (c, px) in cover.iter_mut().zip(line.chunks_exact_mut(4)) {
                let a = std::mem::take(c) * alpha;
                if a <= 0.0 {
                    continue;
                }
                let da = f32::from(px[3]) * (1.0 / 255.0);
                if a >= 1.0 || da == 0.0 {
                    px[..3].copy_from_slice(&rgb);
                    px[3] = (a * 255.0 + 0.5) as u8;
                    continue;
                }
                let keep = da * (1.0 - a);
                let out = a + keep;
                let scale = 1.0 / out;
                for k in 0..3 {
                    px[k] = ((src[k] * a + f32::from(px[k]) * keep) * scale + 0.5) as u8;
                }
                px[3] = (out * 255.0 + 0.5) as u8;
            }
        }
    }
}

/// A segment's row-independent terms for [`capsule_row`]: its unit direction and the
/// reciprocals used to solve for x, computed once per segment rather than once per row.
#[derive(Clone, Copy)]
struct SegmentRows {
    ux: f64,
    uy: f64,
    inv_ux: f64,
    inv_uy: f64,
}

impl SegmentRows {
    fn new(a: [f64; 2], b: [f64; 2], len: f64) -> Option<SegmentRows> {
        (len > 0.0).then(|| {
            let (ux, uy) = ((b[0] - a[0]) / len, (b[1] - a[1]) / len);
            let inv = |k: f64| if k.abs() < 1e-12 { 0.0 } else { 1.0 / k };
            SegmentRows {
                ux,
                uy,
                inv_ux: inv(ux),
                inv_uy: inv(-uy),
            }
        })
    }
}

/// Where the row at height `y` crosses the points within `radius` of segment `a`–`b` (of
/// length `len`): the capsule is convex, so its end discs and its band give one interval.
#[cfg(test)]
fn capsule_row(a: [f64; 2], b: [f64; 2], len: f64, radius: f64, y: f64) -> Option<(f64, f64)> {
    capsule_row_with(a, b, SegmentRows::new(a, b, len), len, radius, y)
}

fn capsule_row_with(
    a: [f64; 2],
    b: [f64; 2],
    seg: Option<SegmentRows>,
    len: f64,
    radius: f64,
    y: f64,
) -> Option<(f64, f64)> {
    let mut span: Option<(f64, f64)> = None;
    let mut add = |lo: f64, hi: f64| {
        if lo <= hi {
            span = Some(span.map_or((lo, hi), |(l, h)| (l.min(lo), h.max(hi))));
        }
    };
    for c in [a, b] {
        let h = y - c[1];
        let w2 = radius * radius - h * h;
        if w2 > 0.0 {
            let w = w2.sqrt();
            add(c[0] - w, c[0] + w);
        }
    }
    if let Some(SegmentRows {
        ux,
        uy,
        inv_ux,
        inv_uy,
    }) = seg
    {
        // Along the segment 0 ≤ u·(p − a) ≤ len, across it |n·(p − a)| ≤ radius, n = (−uy, ux):
        // both linear in x on this row.
        let along = linear_range(ux, inv_ux, uy * (y - a[1]) - ux * a[0], 0.0, len);
        let across = linear_range(-uy, inv_uy, ux * (y - a[1]) + uy * a[0], -radius, radius);
        if let (Some(p), Some(q)) = (along, across) {
            add(p.0.max(q.0), p.1.min(q.1));
        }
    }
    span
}

/// The x with `lo ≤ k·x + c ≤ hi`, if any (every x when `k` is 0 and `c` fits); `inv_k` is
/// 1/k (unused when k is 0).
fn linear_range(k: f64, inv_k: f64, c: f64, lo: f64, hi: f64) -> Option<(f64, f64)> {
    if k.abs() < 1e-12 {
        return (lo <= c && c <= hi).then_some((f64::NEG_INFINITY, f64::INFINITY));
    }
    let (p, q) = ((lo - c) * inv_k, (hi - c) * inv_k);
    Some((p.min(q), p.max(q)))
}

/// Segments up to this many times the stroke's outer radius long are scanned over their box.
const SHORT_SEGMENT: f64 = 3.0;

/// How far (buffer pixels) a simplified polyline may stray from the original: a quarter pixel,
/// the tolerance 2D renderers (Skia among them) flatten curves to, below what antialiasing
/// shows; freehand input often has several points per pixel.
const SIMPLIFY_PX: f64 = 0.25;

/// Douglas–Peucker's working space, kept between strokes so that simplifying allocates nothing.
#[derive(Debug, Default)]
struct Simplify {
    keep: Vec<bool>,
    stack: Vec<(usize, usize)>,
}

impl Simplify {
    /// The points of `pts` needed to stay within `tolerance` of it, in order, into `out`.
    fn run(&mut self, pts: &[[f64; 2]], tolerance: f64, out: &mut Vec<[f64; 2]>) {
        out.clear();
        if pts.len() < 3 {
            out.extend_from_slice(pts);
            return;
        }
        let keep = &mut self.keep;
        keep.clear();
        keep.resize(pts.len(), false);
        keep[0] = true;
        keep[pts.len() - 1] = true;
        let tolerance2 = tolerance * tolerance;
        self.stack.clear();
        self.stack.push((0, pts.len() - 1));
        while let Some((i, j)) = self.stack.pop() {
            let (a, b) = (pts[i], pts[j]);
            let (far, d2) = (i + 1..j)
                .map(|k| (k, distance2_to_segment(pts[k], a, b)))
                .fold((i, 0.0), |best, c| if c.1 > best.1 { c } else { best });
            if d2 > tolerance2 {
                keep[far] = true;
                self.stack.push((i, far));
                self.stack.push((far, j));
            }
        }
        out.extend(
            pts.iter()
                .zip(keep.iter())
                .filter_map(|(p, k)| k.then_some(*p)),
        );
    }
}

/// Douglas–Peucker: the points of `pts` needed to stay within `tolerance` of it, in order.
#[cfg(test)]
fn simplify(pts: &[[f64; 2]], tolerance: f64) -> Vec<[f64; 2]> {
    let mut out = Vec::new();
    Simplify::default().run(pts, tolerance, &mut out);
    out
}

/// Squared distance from `p` to the segment `a`–`b`.
fn distance2_to_segment(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let (px, py) = (p[0] - a[0], p[1] - a[1]);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 {
        ((px * dx + py * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (ex, ey) = (px - t * dx, py - t * dy);
    ex * ex + ey * ey
}

fn bounds(pts: &[[f64; 2]]) -> [f64; 4] {
    pts.iter().fold(
        [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ],
        |b, p| {
            [
                b[0].min(p[0]),
                b[1].min(p[1]),
                b[2].max(p[0]),
                b[3].max(p[1]),
            ]
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crossinstruct_core::domain::Color;

    const ID: Transform = Transform {
        scale: 1.0,
        offset: [0.0, 0.0],
    };

    fn stroke(kind: StrokeKind, points: Vec<[f64; 2]>, width: f64) -> Stroke {
        Stroke {
            kind,
            points,
            color: Color([200, 30, 10]),
            width,
        }
    }

    fn raster(w: usize, h: usize) -> Raster {
        let mut r = Raster::default();
        r.reset(w, h);
        r
    }

    #[test]
    fn a_line_covers_its_width_with_round_caps() {
        let mut r = raster(40, 20);
        r.stroke(
            &stroke(StrokeKind::Line, vec![[10.0, 10.0], [30.0, 10.0]], 5.0),
            ID,
            1.0,
            [0.0, 0.0],
        );
        assert_eq!(r.pixel(20, 9), [200, 30, 10, 255]);
        assert_eq!(r.pixel(20, 10), [200, 30, 10, 255]);
        assert_eq!(r.pixel(20, 13)[3], 0, "outside the width");
        assert_eq!(r.pixel(20, 4)[3], 0);
        // The round cap reaches 2.5 px past the end along the line, not at the corner.
        assert_eq!(r.pixel(31, 10)[3], 255);
        assert_eq!(r.pixel(32, 12)[3], 0);
        // Antialiased edge: a pixel straddling the boundary is partly covered.
        let edge = r.pixel(20, 12)[3];
        assert!(edge > 0 && edge < 255, "{edge}");
    }

    #[test]
    fn overlapping_segments_of_one_stroke_blend_once() {
        let mut r = raster(40, 40);
        let zigzag = vec![[5.0, 20.0], [35.0, 20.0], [5.0, 20.5], [35.0, 21.0]];
        r.stroke(
            &stroke(StrokeKind::Freehand, zigzag, 6.0),
            ID,
            0.5,
            [0.0, 0.0],
        );
        assert_eq!(
            r.pixel(20, 20)[3],
            128,
            "half opacity, not more where segments overlap"
        );
    }

    #[test]
    fn strokes_follow_the_view_transform_and_shift() {
        let mut r = raster(100, 100);
        let t = Transform {
            scale: 2.0,
            offset: [10.0, 5.0],
        };
        let s = stroke(StrokeKind::Line, vec![[0.0, 0.0], [20.0, 0.0]], 2.0);
        r.stroke(&s, t, 1.0, [0.0, 10.0]);
        // (10, 10) image → (30, 25) buffer, 4 px wide.
        assert_eq!(r.pixel(30, 25)[3], 255);
        assert_eq!(r.pixel(30, 26)[3], 255);
        assert_eq!(r.pixel(30, 28)[3], 0);
        assert_eq!(r.pixel(30, 5)[3], 0, "moved down by the shift");
    }

    #[test]
    fn closed_outlines_include_the_closing_segment() {
        let square = vec![[10.0, 10.0], [30.0, 10.0], [30.0, 30.0], [10.0, 30.0]];
        let mut open = raster(40, 40);
        open.stroke(
            &stroke(StrokeKind::Freehand, square.clone(), 2.0),
            ID,
            1.0,
            [0.0, 0.0],
        );
        let mut closed = raster(40, 40);
        closed.stroke(
            &stroke(StrokeKind::Ellipse, square, 2.0),
            ID,
            1.0,
            [0.0, 0.0],
        );
        assert_eq!(open.pixel(10, 20)[3], 0);
        assert_eq!(closed.pixel(10, 20)[3], 255);
    }

    #[test]
    fn arrows_get_a_filled_head_at_their_tip() {
        let mut r = raster(120, 40);
        r.stroke(
            &stroke(StrokeKind::Arrow, vec![[10.0, 20.0], [100.0, 20.0]], 2.0),
            ID,
            1.0,
            [0.0, 0.0],
        );
        // The head is 10 px long and 10 px wide: 3 px off the line, near its base, is inside.
        assert_eq!(r.pixel(92, 17)[3], 255);
        let mut line = raster(120, 40);
        line.stroke(
            &stroke(StrokeKind::Line, vec![[10.0, 20.0], [100.0, 20.0]], 2.0),
            ID,
            1.0,
            [0.0, 0.0],
        );
        assert_eq!(line.pixel(92, 17)[3], 0);
    }

    #[test]
    fn later_strokes_paint_over_earlier_ones_and_translucency_blends() {
        let mut r = raster(40, 20);
        let mut red = stroke(StrokeKind::Line, vec![[5.0, 10.0], [35.0, 10.0]], 6.0);
        r.stroke(&red, ID, 1.0, [0.0, 0.0]);
        red.color = Color([0, 0, 255]);
        r.stroke(&red, ID, 0.25, [0.0, 0.0]);
        let [cr, cg, cb, ca] = r.pixel(20, 10);
        assert_eq!(ca, 255);
        assert!((f64::from(cr) - 150.0).abs() <= 1.0, "{cr}");
        assert!((f64::from(cg) - 22.5).abs() <= 1.0, "{cg}");
        assert!((f64::from(cb) - 71.25).abs() <= 1.0, "{cb}");
    }

    #[test]
    fn row_spans_cover_exactly_the_pixels_near_a_segment() {
        // Every pixel centre within the radius is inside its row's span, and none far outside.
        for (a, b) in [
            ([3.0f64, 4.0], [17.0, 11.0]),
            ([10.0, 2.0], [10.0, 18.0]),
            ([2.0, 9.0], [18.0, 9.0]),
            ([7.0, 7.0], [7.0, 7.0]),
        ] {
            let len = (b[0] - a[0]).hypot(b[1] - a[1]);
            for y in 0..20 {
                let yc = f64::from(y) + 0.5;
                let span = capsule_row(a, b, len, 2.5, yc);
                for x in 0..20 {
                    let p = [f64::from(x) + 0.5, yc];
                    let d = crate::document::distance_to_polyline(p, &[a, b], false);
                    let inside = span.is_some_and(|(l, r)| l <= p[0] && p[0] <= r);
                    if d < 2.5 - 1e-9 {
                        assert!(inside, "{a:?}-{b:?} at {p:?}, d {d}, span {span:?}");
                    } else if d > 2.5 + 1e-9 {
                        assert!(!inside, "{a:?}-{b:?} at {p:?}, d {d}, span {span:?}");
                    }
                }
            }
        }
    }

    #[test]
    fn simplifying_drops_only_points_that_change_nothing_visible() {
        let dense: Vec<[f64; 2]> = (0..=100).map(|i| [f64::from(i) * 0.1, 0.0]).collect();
        assert_eq!(simplify(&dense, 0.1), vec![[0.0, 0.0], [10.0, 0.0]]);
        let corner = vec![
            [0.0, 0.0],
            [5.0, 0.0],
            [5.0, 5.0],
            [5.05, 10.0],
            [5.0, 15.0],
        ];
        assert_eq!(
            simplify(&corner, 0.1),
            vec![[0.0, 0.0], [5.0, 0.0], [5.0, 15.0]]
        );
        let closed_loop = vec![[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 0.0]];
        assert_eq!(simplify(&closed_loop, 0.1), closed_loop);
    }

    #[test]
    fn off_buffer_and_degenerate_strokes_draw_nothing() {
        let mut r = raster(20, 20);
        r.stroke(
            &stroke(
                StrokeKind::Line,
                vec![[-100.0, -100.0], [-50.0, -60.0]],
                3.0,
            ),
            ID,
            1.0,
            [0.0, 0.0],
        );
        r.stroke(
            &stroke(StrokeKind::Line, vec![[5.0, 5.0]], 3.0),
            ID,
            1.0,
            [0.0, 0.0],
        );
        r.stroke(
            &stroke(StrokeKind::Line, vec![[f64::NAN, 5.0], [9.0, 9.0]], 3.0),
            ID,
            1.0,
            [0.0, 0.0],
        );
        assert!(r.rgba.iter().all(|&b| b == 0));
        assert_eq!(r.painted(), None);
        r.stroke(
            &stroke(StrokeKind::Line, vec![[5.0, 5.0], [9.0, 5.0]], 2.0),
            ID,
            1.0,
            [0.0, 0.0],
        );
        let [x, y, w, h] = r.painted().expect("painted");
        assert!(
            x <= 4 && y <= 4 && x + w >= 10 && y + h >= 6 && x + w <= 20,
            "{x} {y} {w} {h}"
        );
    }
}
