//! Repainting only what changed: a region cleared and repainted with the strokes that reach
//! it, the picture scrolled by whole pixels, a region copied out, and the [`Painter`] that
//! compares each frame's strokes with the last frame's to decide what to repaint.

use crossinstruct_core::domain::Stroke;

use super::{PixelBox, Raster, Region, Transform, overlaps, union};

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

/// After a pan to `t` (from `p.t`, at the same scale): the picture scrolled by the whole
/// pixels it moved and the strips that came into view, to repaint (none without a pan). `None`
/// when the pan is not by whole pixels or by half the buffer or more: then everything is
/// repainted, and nothing was changed here.
fn follow_pan(
    p: &mut Painted,
    r: &mut Raster,
    t: Transform,
    width: usize,
    height: usize,
) -> Option<Vec<Region>> {
    let mut dirty: Vec<Region> = Vec::new();
    if p.t.offset == t.offset {
        return Some(dirty);
    }
    let d = [t.offset[0] - p.t.offset[0], t.offset[1] - p.t.offset[1]];
    let whole = d.map(f64::round);
    let integral = (d[0] - whole[0]).abs() < 1e-6 && (d[1] - whole[1]).abs() < 1e-6;
    if !integral || whole[0].abs() * 2.0 >= width as f64 || whole[1].abs() * 2.0 >= height as f64 {
        return None;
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
    Some(dirty)
}

/// How this frame's strokes differ from the remembered ones: the same `prefix`, then
/// `prefix..old_end` replaced by `prefix..new_end` (whose regions are `new_regions`), then the
/// same suffix; `changed` is the region that needs repainting for it.
struct Diff {
    prefix: usize,
    old_end: usize,
    new_end: usize,
    new_regions: Vec<Option<Region>>,
    changed: Option<Region>,
}

impl Diff {
    fn of(p: &Painted, r: &Raster, t: Transform, new: &[(&Stroke, f64, [f64; 2])]) -> Diff {
        let same = |old: &(Stroke, f64, [f64; 2]), new: &(&Stroke, f64, [f64; 2])| {
            old.1 == new.1 && old.2 == new.2 && old.0 == *new.0
        };
        let old = &p.strokes;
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
        Diff {
            prefix,
            old_end,
            new_end,
            new_regions,
            changed,
        }
    }
}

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
        let Some(mut dirty) = follow_pan(p, r, t, width, height) else {
            return self.paint_all(t, width, height, strokes);
        };
        let diff = Diff::of(p, r, t, strokes);
        dirty.extend(diff.changed);
        let Diff {
            prefix,
            old_end,
            new_end,
            new_regions,
            ..
        } = diff;
        if dirty.is_empty() {
            if prefix != p.strokes.len() || p.strokes.len() != strokes.len() {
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
        self.repaint_dirty(dirty, t, strokes)
    }

    /// Repaints each of `dirty` with the strokes that reach it.
    fn repaint_dirty(
        &mut self,
        dirty: Vec<Region>,
        t: Transform,
        strokes: &[(&Stroke, f64, [f64; 2])],
    ) -> Repaint {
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

impl Raster {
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
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::raster::test_util::{raster, stroke};
    use crossinstruct_core::domain::{Color, StrokeKind};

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
