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
    /// While repainting a region, nothing outside it is touched.
    limit: Option<PixelBox>,
}

/// A box of buffer pixels, `[x0, y0, x1, y1]` with exclusive ends.
pub type Region = [usize; 4];

/// The smallest region holding both.
pub fn union(a: Region, b: Region) -> Region {
    [
        a[0].min(b[0]),
        a[1].min(b[1]),
        a[2].max(b[2]),
        a[3].max(b[3]),
    ]
}

/// Whether two regions share a pixel.
pub fn overlaps(a: Region, b: Region) -> bool {
    a[0] < b[2] && b[0] < a[2] && a[1] < b[3] && b[1] < a[3]
}

/// A [`Raster`] that remembers what it holds, so that a frame repaints only what changed: the
/// strokes that differ from the last frame (undo, redo, a stroke dragged or under the eraser)
/// and, after a pan by whole pixels, the strip that comes into view. A zoom, a resize or a
/// change to most of the picture repaints it all.
#[derive(Debug, Default)]
pub struct Painter {
    pub raster: Raster,
    painted: Option<Painted>,
}

/// What the raster holds: painted at `t` into a `size` buffer, these strokes (with their
/// opacity and shift) and the region each reaches.
#[derive(Debug)]
struct Painted {
    t: Transform,
    size: (usize, usize),
    strokes: Vec<(Stroke, f64, [f64; 2])>,
    regions: Vec<Option<Region>>,
}

/// What a [`Painter::update`] changed in the raster.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Repaint {
    Nothing,
    /// Only inside this region.
    Region(Region),
    Full,
}

/// Beyond this share of the buffer, repainting everything is no slower than finding what to.
const MOST_OF_THE_PICTURE: f64 = 0.5;

impl Painter {
    /// The transform the raster was painted at, if it holds a picture.
    pub fn painted_at(&self) -> Option<Transform> {
        self.painted.as_ref().map(|p| p.t)
    }

    /// Forgets what the raster holds: the next update paints everything.
    pub fn invalidate(&mut self) {
        self.painted = None;
    }

    /// Brings the raster to `strokes` (with opacity and shift) painted at `t` into a
    /// `width × height` buffer, repainting as little as it can.
    pub fn update(
        &mut self,
        t: Transform,
        width: usize,
        height: usize,
        strokes: &[(&Stroke, f64, [f64; 2])],
    ) -> Repaint {
        let Some(p) = self
            .painted
            .as_mut()
            .filter(|p| p.size == (width, height) && p.t.scale == t.scale)
        else {
            return self.paint_all(t, width, height, strokes);
        };
        let r = &mut self.raster;
        let mut dirty: Vec<Region> = Vec::new();
        if p.t.offset != t.offset {
            let d = [t.offset[0] - p.t.offset[0], t.offset[1] - p.t.offset[1]];
            let whole = d.map(f64::round);
            let integral = (d[0] - whole[0]).abs() < 1e-6 && (d[1] - whole[1]).abs() < 1e-6;
            if !integral
                || whole[0].abs() * 2.0 >= width as f64
                || whole[1].abs() * 2.0 >= height as f64
            {
                return self.paint_all(t, width, height, strokes);
            }
            let (dx, dy) = (whole[0] as isize, whole[1] as isize);
            r.scroll(dx, dy);
            let (ux, uy) = (dx.unsigned_abs(), dy.unsigned_abs());
            if dx > 0 {
                dirty.push([0, 0, ux, height]);
            } else if dx < 0 {
                dirty.push([width - ux, 0, width, height]);
            }
            if dy > 0 {
                dirty.push([0, 0, width, uy]);
            } else if dy < 0 {
                dirty.push([0, height - uy, width, height]);
            }
            p.t = t;
            p.regions = p
                .strokes
                .iter()
                .map(|(s, _, shift)| r.bounds_of(s, t, *shift))
                .collect();
        }
        let same = |old: &(Stroke, f64, [f64; 2]), new: &(&Stroke, f64, [f64; 2])| {
            old.1 == new.1 && old.2 == new.2 && old.0 == *new.0
        };
        let (old, new) = (&p.strokes, strokes);
        let prefix = old.iter().zip(new).take_while(|(a, b)| same(a, b)).count();
        let suffix = old[prefix..]
            .iter()
            .rev()
            .zip(new[prefix..].iter().rev())
            .take_while(|(a, b)| same(a, b))
            .count();
        let (old_end, new_end) = (old.len() - suffix, new.len() - suffix);
        let new_regions: Vec<Option<Region>> = new[prefix..new_end]
            .iter()
            .map(|(s, _, shift)| r.bounds_of(s, t, *shift))
            .collect();
        // As many strokes before as after (a drag, the eraser's highlight): only the pairs that
        // differ; otherwise (strokes added or removed) all of the range.
        let aligned = old_end - prefix == new_end - prefix;
        let changed = (prefix..old_end)
            .zip(0..)
            .filter(|&(i, j)| !aligned || !same(&old[i], &new[prefix + j]))
            .flat_map(|(i, j)| {
                let after = if aligned {
                    new_regions.get(j).copied().flatten()
                } else {
                    None
                };
                [p.regions[i], after]
            })
            .chain(if aligned {
                Vec::new()
            } else {
                new_regions.clone()
            })
            .flatten()
            .reduce(union);
        dirty.extend(changed);
        if dirty.is_empty() {
            if prefix != old.len() || old.len() != new.len() {
                // Strokes that paint nothing came or went.
                self.store(prefix, old_end, new_end, new_regions, strokes);
            }
            return Repaint::Nothing;
        }
        let area: usize = dirty.iter().map(|d| (d[2] - d[0]) * (d[3] - d[1])).sum();
        if area as f64 > MOST_OF_THE_PICTURE * (width * height) as f64 {
            return self.paint_all(t, width, height, strokes);
        }
        self.store(prefix, old_end, new_end, new_regions, strokes);
        let (r, regions) = match &self.painted {
            Some(p) => (&mut self.raster, &p.regions),
            None => return Repaint::Nothing,
        };
        for d in &dirty {
            let reaching = strokes
                .iter()
                .zip(regions)
                .filter(|(_, region)| region.is_some_and(|b| overlaps(b, *d)))
                .map(|((s, alpha, shift), _)| (*s, *alpha, *shift));
            r.repaint(*d, reaching, t);
        }
        dirty
            .into_iter()
            .reduce(union)
            .map_or(Repaint::Nothing, Repaint::Region)
    }

    /// Replaces the remembered strokes `prefix..old_end` by `strokes[prefix..new_end]`.
    fn store(
        &mut self,
        prefix: usize,
        old_end: usize,
        new_end: usize,
        new_regions: Vec<Option<Region>>,
        strokes: &[(&Stroke, f64, [f64; 2])],
    ) {
        if let Some(p) = self.painted.as_mut() {
            p.strokes.splice(
                prefix..old_end,
                strokes[prefix..new_end]
                    .iter()
                    .map(|(s, alpha, shift)| ((*s).clone(), *alpha, *shift)),
            );
            p.regions.splice(prefix..old_end, new_regions);
        }
    }

    fn paint_all(
        &mut self,
        t: Transform,
        width: usize,
        height: usize,
        strokes: &[(&Stroke, f64, [f64; 2])],
    ) -> Repaint {
        let r = &mut self.raster;
        r.reset(width, height);
        for (s, alpha, shift) in strokes {
            r.stroke(s, t, *alpha, *shift);
        }
        self.painted = Some(Painted {
            t,
            size: (width, height),
            strokes: strokes
                .iter()
                .map(|(s, alpha, shift)| ((*s).clone(), *alpha, *shift))
                .collect(),
            regions: strokes
                .iter()
                .map(|(s, _, shift)| r.bounds_of(s, t, *shift))
                .collect(),
        });
        Repaint::Full
    }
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

    /// The region a stroke paints at most (its line's width and antialiasing included), `None`
    /// when it paints nothing in the buffer.
    pub fn bounds_of(&self, s: &Stroke, t: Transform, shift: [f64; 2]) -> Option<Region> {
        if s.points.len() < 2 {
            return None;
        }
        let moved = |p: &[f64; 2]| t.apply([p[0] + shift[0], p[1] + shift[1]]);
        let r = (s.width * t.scale / 2.0).max(0.0);
        let line = self.clip(bounds_of_points(s.points.iter().map(moved)), r + 1.0);
        let head = (s.kind == StrokeKind::Arrow)
            .then(|| {
                let base = arrow_base(&s.points, s.width)?;
                let [l, rr] = arrowhead(base, *s.points.last()?, s.width)?;
                let tip = *s.points.last()?;
                self.clip(bounds(&[moved(&tip), moved(&l), moved(&rr)]), 1.0)
            })
            .flatten();
        let as_region = |b: PixelBox| [b.x0, b.y0, b.x1, b.y1];
        match (line.map(as_region), head.map(as_region)) {
            (Some(a), Some(b)) => Some(union(a, b)),
            (a, b) => a.or(b),
        }
    }

    /// Clears `region` and paints into it, and nowhere else, the strokes (with their opacity
    /// and shift) that reach it: what painting every stroke afresh would leave there.
    pub fn repaint<'s>(
        &mut self,
        region: Region,
        strokes: impl IntoIterator<Item = (&'s Stroke, f64, [f64; 2])>,
        t: Transform,
    ) {
        let region = [
            region[0].min(self.width),
            region[1].min(self.height),
            region[2].min(self.width),
            region[3].min(self.height),
        ];
        if region[0] >= region[2] || region[1] >= region[3] {
            return;
        }
        for y in region[1]..region[3] {
            let row = (y * self.width + region[0]) * 4;
            self.rgba[row..row + (region[2] - region[0]) * 4].fill(0);
        }
        self.limit = Some(PixelBox {
            x0: region[0],
            y0: region[1],
            x1: region[2],
            y1: region[3],
        });
        for (s, alpha, shift) in strokes {
            self.stroke(s, t, alpha, shift);
        }
        self.limit = None;
    }

    /// Moves the picture by whole pixels (`dx` right, `dy` down); what comes into view is
    /// transparent, to be repainted.
    pub fn scroll(&mut self, dx: isize, dy: isize) {
        let (w, h) = (self.width as isize, self.height as isize);
        if dx.abs() >= w || dy.abs() >= h {
            self.rgba.fill(0);
            return;
        }
        let row_bytes = self.width * 4;
        let moved = ((w - dx.abs()) * 4) as usize;
        let (src_x, dst_x) = if dx >= 0 {
            (0, dx as usize * 4)
        } else {
            ((-dx) as usize * 4, 0)
        };
        let rows: Box<dyn Iterator<Item = isize>> = if dy > 0 {
            Box::new((0..h).rev())
        } else {
            Box::new(0..h)
        };
        for y in rows {
            let dst_row = y as usize * row_bytes;
            let src_y = y - dy;
            if (0..h).contains(&src_y) {
                let src_row = src_y as usize * row_bytes;
                self.rgba
                    .copy_within(src_row + src_x..src_row + src_x + moved, dst_row + dst_x);
                let (clear_from, clear_to) = if dx >= 0 {
                    (0, dst_x)
                } else {
                    (moved, row_bytes)
                };
                self.rgba[dst_row + clear_from..dst_row + clear_to].fill(0);
            } else {
                self.rgba[dst_row..dst_row + row_bytes].fill(0);
            }
        }
    }

    /// The straight RGBA of `region`, row after row, into `out` (as `ImageData` wants it).
    pub fn copy_region(&self, region: Region, out: &mut Vec<u8>) {
        out.clear();
        for y in region[1]..region[3].min(self.height) {
            let row = (y * self.width + region[0]) * 4;
            out.extend_from_slice(
                &self.rgba[row..row + (region[2].min(self.width) - region[0]) * 4],
            );
        }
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
        let mut area = PixelBox {
            x0: lo(b[0], self.width),
            y0: lo(b[1], self.height),
            x1: hi(b[2], self.width),
            y1: hi(b[3], self.height),
        };
        if let Some(l) = self.limit {
            area = PixelBox {
                x0: area.x0.max(l.x0),
                y0: area.y0.max(l.y0),
                x1: area.x1.min(l.x1),
                y1: area.y1.min(l.y1),
            };
        }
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
    bounds_of_points(pts.iter().copied())
}

fn bounds_of_points(pts: impl Iterator<Item = [f64; 2]>) -> [f64; 4] {
    pts.fold(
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

    /// A few dozen overlapping strokes of every kind, some translucent.
    fn scene() -> Vec<(Stroke, f64, [f64; 2])> {
        (0..40usize)
            .map(|i| {
                let (x, y) = ((i * 37 % 150) as f64 + 5.0, (i * 53 % 90) as f64 + 5.0);
                let kind = [
                    StrokeKind::Freehand,
                    StrokeKind::Arrow,
                    StrokeKind::Line,
                    StrokeKind::Ellipse,
                ][i % 4];
                let points = (0..12)
                    .map(|k| {
                        let t = k as f64 / 11.0;
                        [x + 30.0 * t, y + 9.0 * (t * 5.0).sin()]
                    })
                    .collect();
                let mut s = stroke(kind, points, 1.0 + (i % 5) as f64);
                s.color = Color([(i * 29 % 255) as u8, 90, (i * 61 % 255) as u8]);
                (s, if i % 3 == 0 { 0.5 } else { 1.0 }, [0.0, 0.0])
            })
            .collect()
    }

    fn paint_all(w: usize, h: usize, t: Transform, strokes: &[(Stroke, f64, [f64; 2])]) -> Raster {
        let mut r = raster(w, h);
        for (s, a, shift) in strokes {
            r.stroke(s, t, *a, *shift);
        }
        r
    }

    #[test]
    fn repainting_the_changed_region_equals_painting_everything_afresh() {
        let t = Transform {
            scale: 1.3,
            offset: [3.25, -2.5],
        };
        let before = scene();
        let mut after = before.clone();
        after.remove(17); // undo of a stroke in the middle of the stack
        after[5].2 = [7.5, -3.0]; // a stroke being dragged
        after[30].1 = 0.25; // a stroke under the eraser
        let mut r = paint_all(240, 160, t, &before);
        let mut dirty: Option<Region> = None;
        for (s, _, shift) in [&before[17], &before[5], &after[5], &before[31]] {
            if let Some(b) = r.bounds_of(s, t, *shift) {
                dirty = Some(dirty.map_or(b, |d| union(d, b)));
            }
        }
        let dirty = dirty.expect("the changes paint something");
        let reaching: Vec<_> = after
            .iter()
            .filter(|(s, _, shift)| {
                r.bounds_of(s, t, *shift)
                    .is_some_and(|b| overlaps(b, dirty))
            })
            .map(|(s, a, shift)| (s, *a, *shift))
            .collect();
        assert!(
            reaching.len() < after.len(),
            "only some strokes reach the region"
        );
        r.repaint(dirty, reaching, t);
        let fresh = paint_all(240, 160, t, &after);
        assert!(r.rgba == fresh.rgba, "bit for bit");
        // A stroke's bounds hold everything it paints.
        for (s, a, shift) in &before {
            let alone = paint_all(240, 160, t, &[(s.clone(), *a, *shift)]);
            let b = alone.bounds_of(s, t, *shift).expect("in view");
            for y in 0..160 {
                for x in 0..240 {
                    let inside = x >= b[0] && x < b[2] && y >= b[1] && y < b[3];
                    assert!(
                        inside || alone.pixel(x, y)[3] == 0,
                        "({x}, {y}) outside {b:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn scrolling_and_repainting_what_comes_into_view_equals_painting_the_moved_view() {
        let t = Transform {
            scale: 1.1,
            offset: [0.5, 1.25],
        };
        for (dx, dy) in [(13isize, -7isize), (-20, 0), (0, 11), (-3, -4)] {
            let moved = Transform {
                scale: t.scale,
                offset: [t.offset[0] + dx as f64, t.offset[1] + dy as f64],
            };
            let strokes = scene();
            let mut r = paint_all(200, 120, t, &strokes);
            r.scroll(dx, dy);
            let (w, h) = (200usize, 120usize);
            let strips: [Region; 2] = [
                if dx >= 0 {
                    [0, 0, dx as usize, h]
                } else {
                    [w - (-dx) as usize, 0, w, h]
                },
                if dy >= 0 {
                    [0, 0, w, dy as usize]
                } else {
                    [0, h - (-dy) as usize, w, h]
                },
            ];
            for strip in strips {
                let reaching: Vec<_> = strokes.iter().map(|(s, a, sh)| (s, *a, *sh)).collect();
                r.repaint(strip, reaching, moved);
            }
            let fresh = paint_all(200, 120, moved, &strokes);
            // Moving by whole pixels paints the same picture, up to the last bit of rounding in
            // `p·scale + offset` (one level of one channel at most).
            let worst = r
                .rgba
                .iter()
                .zip(&fresh.rgba)
                .map(|(a, b)| a.abs_diff(*b))
                .max()
                .unwrap_or(0);
            assert!(worst <= 1, "({dx}, {dy}): {worst}");
        }
    }

    #[test]
    fn the_painter_repaints_only_what_changed_and_always_ends_with_the_whole_picture() {
        let (w, h) = (240usize, 160usize);
        let mut t = Transform {
            scale: 1.2,
            offset: [2.0, 1.5],
        };
        let mut strokes = scene();
        let mut painter = Painter::default();
        let looks = |v: &[(Stroke, f64, [f64; 2])]| -> Vec<(Stroke, f64, [f64; 2])> { v.to_vec() };
        let check = |painter: &mut Painter, t: Transform, v: &[(Stroke, f64, [f64; 2])]| {
            let refs: Vec<(&Stroke, f64, [f64; 2])> =
                v.iter().map(|(s, a, sh)| (s, *a, *sh)).collect();
            let kind = painter.update(t, w, h, &refs);
            let fresh = paint_all(w, h, t, v);
            let worst = painter
                .raster
                .rgba
                .iter()
                .zip(&fresh.rgba)
                .map(|(a, b)| a.abs_diff(*b))
                .max()
                .unwrap_or(0);
            // Bit for bit, but for the last bit of rounding that a scroll by whole pixels can
            // leave (see the scrolling test).
            assert!(worst <= 1, "{kind:?}: off by {worst}");
            kind
        };
        assert_eq!(check(&mut painter, t, &strokes), Repaint::Full);
        assert_eq!(check(&mut painter, t, &strokes), Repaint::Nothing);
        // Undo of the last stroke, then redo.
        let last = strokes.pop().expect("strokes");
        assert!(matches!(
            check(&mut painter, t, &strokes),
            Repaint::Region(_)
        ));
        strokes.push(last);
        assert!(matches!(
            check(&mut painter, t, &strokes),
            Repaint::Region(_)
        ));
        // A stroke dragged over several frames, and one under the eraser.
        for k in 1..4 {
            strokes[8].2 = [2.5 * k as f64, -(k as f64)];
            strokes[20].1 = 0.25;
            assert!(matches!(
                check(&mut painter, t, &strokes),
                Repaint::Region(_)
            ));
        }
        // Deleting from the middle of the stack.
        strokes.remove(12);
        assert!(matches!(
            check(&mut painter, t, &looks(&strokes)),
            Repaint::Region(_)
        ));
        // Panning by whole pixels scrolls; by a fraction, or zooming, repaints everything.
        t.offset = [t.offset[0] + 9.0, t.offset[1] - 4.0];
        assert!(matches!(
            check(&mut painter, t, &strokes),
            Repaint::Region(_)
        ));
        t.offset[0] += 0.5;
        assert_eq!(check(&mut painter, t, &strokes), Repaint::Full);
        t.scale *= 1.1;
        assert_eq!(check(&mut painter, t, &strokes), Repaint::Full);
        // A new document replaces every stroke: everything.
        let other: Vec<_> = scene().into_iter().rev().collect();
        assert_eq!(check(&mut painter, t, &other), Repaint::Full);
    }
}
