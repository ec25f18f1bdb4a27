//! Painting one stroke as the canvas would: its points moved into buffer pixels and simplified
//! (Douglas–Peucker to a quarter pixel), a capsule per segment into the scratch coverage,
//! composited once; then an arrow's filled head.

use crossinstruct_core::domain::{Stroke, StrokeKind};

use super::{PixelBox, Raster, Transform, bounds};
use crate::document::{arrow_base, arrowhead};

/// How far (buffer pixels) a simplified polyline may stray from the original: a quarter pixel,
/// the tolerance 2D renderers (Skia among them) flatten curves to, below what antialiasing
/// shows; freehand input often has several points per pixel.
const SIMPLIFY_PX: f64 = 0.25;

impl Raster {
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
    pub(super) fn clip(&self, b: [f64; 4], margin: f64) -> Option<PixelBox> {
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

    pub(super) fn begin(&mut self, area: PixelBox) {
        // The scratch is all zeros between shapes (`composite` clears what it reads), so it only
        // has to be long enough: no pass over the whole box per stroke.
        let n = (area.x1 - area.x0) * (area.y1 - area.y0);
        if self.scratch.len() < n {
            self.scratch.resize(n, 0.0);
        }
        self.rows.clear();
        self.rows.resize(area.y1 - area.y0, (usize::MAX, 0));
    }
}

/// Douglas–Peucker's working space, kept between strokes so that simplifying allocates nothing.
#[derive(Debug, Default)]
pub(super) struct Simplify {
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
#[cfg(test)]
mod tests {
    use super::*;
    use crate::raster::test_util::{ID, raster, stroke};
    use crossinstruct_core::domain::Color;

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
