//! The per-pixel core, written branch-free so that it vectorises (wasm SIMD): the coverage of
//! the points within a radius of a segment (a capsule) and of a triangle, antialiased over one
//! pixel, and compositing that coverage source-over into the buffer.

use super::{PixelBox, Raster};

/// Segments up to this many times the stroke's outer radius long are scanned over their box.
const SHORT_SEGMENT: f64 = 3.0;

impl Raster {
    /// Adds the points within `r` of segment `a`–`b` to the scratch coverage (antialiased over
    /// one pixel; lines thinner than a pixel get their width as coverage, like a hairline).
    /// Each row visits only the pixels the capsule can reach: for a short segment those near the
    /// part of it within reach of the row, for a long one the row's exact span.
    pub(super) fn capsule(&mut self, area: PixelBox, a: [f64; 2], b: [f64; 2], r: f64) {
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
    pub(super) fn triangle(&mut self, area: PixelBox, tri: [[f64; 2]; 3]) {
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
    pub(super) fn composite(&mut self, area: PixelBox, rgb: [u8; 3], alpha: f64) {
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
#[cfg(test)]
mod tests {
    use super::*;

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
}
