//! A small software rasteriser for sketch strokes: round-capped, round-joined polylines and
//! arrowheads painted into an RGBA buffer the editor hands to its canvas in one copy.
//!
//! Why not the canvas: without a GPU, Chromium strokes every wide polyline by building its
//! outline (round joins at each of its points) and filling that, about 2 µs a segment and 10 µs
//! a path, so 2,000 freehand strokes take ~100 ms per full redraw, batched into shared paths or
//! not. Coverage from the distance to each segment paints the same shapes (a stroke of width
//! `w` is every point within `w / 2` of its polyline) in a few milliseconds.
//!
//! [`Raster`] is the buffer and what it can tell ([`Raster::bounds_of`], [`Raster::painted`]);
//! [`strokes`] paints a stroke into it (simplified polyline, arrowhead), [`coverage`] is the
//! per-pixel core (antialiased coverage of segments and triangles, and compositing), and
//! [`painter`] repaints only what changed from one frame to the next.

mod coverage;
mod painter;
mod strokes;

use crossinstruct_core::domain::{Stroke, StrokeKind};

use crate::document::{arrow_base, arrowhead};

pub use painter::{Painter, Repaint};
use strokes::Simplify;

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

/// Shared by the tests of the submodules.
#[cfg(test)]
pub(crate) mod test_util {
    use super::*;
    use crossinstruct_core::domain::Color;

    pub const ID: Transform = Transform {
        scale: 1.0,
        offset: [0.0, 0.0],
    };

    pub fn stroke(kind: StrokeKind, points: Vec<[f64; 2]>, width: f64) -> Stroke {
        Stroke {
            kind,
            points,
            color: Color([200, 30, 10]),
            width,
        }
    }

    pub fn raster(w: usize, h: usize) -> Raster {
        let mut r = Raster::default();
        r.reset(w, h);
        r
    }
}
