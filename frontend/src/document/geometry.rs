//! The geometry the editor and its view share: label boxes, distances to strokes, ellipse
//! outlines, arrowheads, and the canvas's zoom and pan ([`Viewport`]).

use crossinstruct_core::domain::TextLabel;

/// Points along the outline of an ellipse drawn with the ellipse tool.
pub const ELLIPSE_SAMPLES: usize = 48;

/// Approximate text box `[x0, y0, x1, y1]`: the anchor is the left end of the baseline; a
/// glyph is about 0.6 em wide in the UI's sans-serif font.
pub fn text_bounds(text: &TextLabel) -> [f64; 4] {
    let width = 0.6 * text.size * text.text.chars().count().max(1) as f64;
    [
        text.at[0],
        text.at[1] - text.size,
        text.at[0] + width,
        text.at[1] + 0.25 * text.size,
    ]
}

fn distance_to_segment(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (cx, cy) = (a[0] + t * dx, a[1] + t * dy);
    ((p[0] - cx).powi(2) + (p[1] - cy).powi(2)).sqrt()
}

/// Distance from `p` to a polyline (closed: also the segment from the last point to the first).
pub fn distance_to_polyline(p: [f64; 2], points: &[[f64; 2]], closed: bool) -> f64 {
    match points {
        [] => f64::INFINITY,
        [only] => distance_to_segment(p, *only, *only),
        _ => {
            let open = points
                .windows(2)
                .map(|w| distance_to_segment(p, w[0], w[1]))
                .fold(f64::INFINITY, f64::min);
            if closed {
                open.min(distance_to_segment(p, points[points.len() - 1], points[0]))
            } else {
                open
            }
        }
    }
}

/// The sampled outline of the ellipse inscribed in the box spanned by `a` and `b` (a circle
/// when `circle`, sized by the larger side), as a closed loop starting at angle 0.
pub fn ellipse_outline(a: [f64; 2], b: [f64; 2], circle: bool) -> Vec<[f64; 2]> {
    let (mut rx, mut ry) = ((b[0] - a[0]) / 2.0, (b[1] - a[1]) / 2.0);
    if circle {
        let r = rx.abs().max(ry.abs());
        rx = r.copysign(rx);
        ry = r.copysign(ry);
    }
    let (cx, cy) = (a[0] + rx, a[1] + ry);
    (0..ELLIPSE_SAMPLES)
        .map(|i| {
            let t = std::f64::consts::TAU * i as f64 / ELLIPSE_SAMPLES as f64;
            [cx + rx.abs() * t.cos(), cy + ry.abs() * t.sin()]
        })
        .collect()
}

/// The zoom and pan of the editor canvas: `screen = image * zoom + offset`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Viewport {
    pub zoom: f64,
    pub offset: [f64; 2],
}

impl Default for Viewport {
    fn default() -> Viewport {
        Viewport {
            zoom: 1.0,
            offset: [0.0, 0.0],
        }
    }
}

impl Viewport {
    pub const MIN_ZOOM: f64 = 0.05;
    pub const MAX_ZOOM: f64 = 32.0;

    /// Fits an image `w × h` centred in a canvas `cw × ch` with a small margin.
    pub fn fit(w: f64, h: f64, cw: f64, ch: f64) -> Viewport {
        if w <= 0.0 || h <= 0.0 || cw <= 0.0 || ch <= 0.0 {
            return Viewport::default();
        }
        let zoom = ((cw - 16.0) / w)
            .min((ch - 16.0) / h)
            .clamp(Self::MIN_ZOOM, Self::MAX_ZOOM);
        Viewport {
            zoom,
            offset: [(cw - w * zoom) / 2.0, (ch - h * zoom) / 2.0],
        }
    }

    pub fn to_image(&self, screen: [f64; 2]) -> [f64; 2] {
        [
            (screen[0] - self.offset[0]) / self.zoom,
            (screen[1] - self.offset[1]) / self.zoom,
        ]
    }

    pub fn to_screen(&self, image: [f64; 2]) -> [f64; 2] {
        [
            image[0] * self.zoom + self.offset[0],
            image[1] * self.zoom + self.offset[1],
        ]
    }

    /// Zooms by `factor` keeping the image point under `screen` in place.
    pub fn zoom_at(&mut self, screen: [f64; 2], factor: f64) {
        let anchor = self.to_image(screen);
        self.zoom = (self.zoom * factor).clamp(Self::MIN_ZOOM, Self::MAX_ZOOM);
        self.offset = [
            screen[0] - anchor[0] * self.zoom,
            screen[1] - anchor[1] * self.zoom,
        ];
    }

    pub fn pan(&mut self, dx: f64, dy: f64) {
        self.offset[0] += dx;
        self.offset[1] += dy;
    }

    /// A two-finger gesture: the fingers moved from `before` to `after` (screen points). Zooms
    /// by the ratio of their distances and keeps the image point under their midpoint under the
    /// new midpoint, so the picture follows the fingers (pinch and pan at once).
    pub fn pinch(&mut self, before: [[f64; 2]; 2], after: [[f64; 2]; 2]) {
        let mid = |p: [[f64; 2]; 2]| [(p[0][0] + p[1][0]) / 2.0, (p[0][1] + p[1][1]) / 2.0];
        let dist = |p: [[f64; 2]; 2]| (p[1][0] - p[0][0]).hypot(p[1][1] - p[0][1]);
        let (m0, m1) = (mid(before), mid(after));
        let (d0, d1) = (dist(before), dist(after));
        // Fingers (nearly) on top of each other give no usable ratio: pan only.
        let factor = if d0 > 1.0 && d1 > 1.0 { d1 / d0 } else { 1.0 };
        if !(factor.is_finite() && m0.iter().chain(&m1).all(|v| v.is_finite())) {
            return;
        }
        let anchor = self.to_image(m0);
        self.zoom = (self.zoom * factor).clamp(Self::MIN_ZOOM, Self::MAX_ZOOM);
        self.offset = [m1[0] - anchor[0] * self.zoom, m1[1] - anchor[1] * self.zoom];
    }
}

/// The two points of an arrowhead for a stroke ending at `tip` coming from `from`.
pub fn arrowhead(from: [f64; 2], tip: [f64; 2], width: f64) -> Option<[[f64; 2]; 2]> {
    let (dx, dy) = (tip[0] - from[0], tip[1] - from[1]);
    let len = (dx * dx + dy * dy).sqrt();
    if len < 1e-9 {
        return None;
    }
    let (ux, uy) = (dx / len, dy / len);
    let size = (4.0 * width).max(10.0);
    let back = [tip[0] - ux * size, tip[1] - uy * size];
    let (nx, ny) = (-uy * size * 0.5, ux * size * 0.5);
    Some([[back[0] + nx, back[1] + ny], [back[0] - nx, back[1] - ny]])
}

/// Where an arrowhead's direction is taken from: a point some distance back along the stroke,
/// so the jitter of the last few freehand samples does not swing it around.
pub fn arrow_base(points: &[[f64; 2]], width: f64) -> Option<[f64; 2]> {
    let tip = *points.last()?;
    let want = (4.0 * width).max(10.0);
    points
        .iter()
        .rev()
        .find(|p| ((p[0] - tip[0]).powi(2) + (p[1] - tip[1]).powi(2)).sqrt() >= want)
        .or_else(|| points.first())
        .copied()
}
#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closed_outlines_are_hit_on_their_closing_segment() {
        let square = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]];
        assert!(distance_to_polyline([0.0, 5.0], &square, false) > 4.0);
        assert!(distance_to_polyline([0.0, 5.0], &square, true) < 1e-9);
    }

    #[test]
    fn zoom_keeps_the_point_under_the_cursor() {
        let mut v = Viewport::fit(640.0, 480.0, 1000.0, 600.0);
        let under = v.to_image([300.0, 200.0]);
        v.zoom_at([300.0, 200.0], 2.5);
        let after = v.to_image([300.0, 200.0]);
        assert!((under[0] - after[0]).abs() < 1e-9 && (under[1] - after[1]).abs() < 1e-9);
        let s = v.to_screen(after);
        assert!((s[0] - 300.0).abs() < 1e-9);
        v.zoom_at([0.0, 0.0], 1e9);
        assert_eq!(v.zoom, Viewport::MAX_ZOOM);
    }

    #[test]
    fn pinching_zooms_by_the_finger_spread_about_their_midpoint() {
        let mut v = Viewport::fit(640.0, 480.0, 1000.0, 600.0);
        let z = v.zoom;
        let under = v.to_image([500.0, 300.0]);
        // Fingers 100 px apart around (500, 300) spread to 200 px apart.
        v.pinch(
            [[450.0, 300.0], [550.0, 300.0]],
            [[400.0, 300.0], [600.0, 300.0]],
        );
        assert!((v.zoom - 2.0 * z).abs() < 1e-9);
        let s = v.to_screen(under);
        assert!((s[0] - 500.0).abs() < 1e-9 && (s[1] - 300.0).abs() < 1e-9);
        // Moving both fingers by the same amount pans by it.
        let before = v;
        v.pinch(
            [[400.0, 300.0], [600.0, 300.0]],
            [[430.0, 280.0], [630.0, 280.0]],
        );
        assert_eq!(v.zoom, before.zoom);
        assert!((v.offset[0] - before.offset[0] - 30.0).abs() < 1e-9);
        assert!((v.offset[1] - before.offset[1] + 20.0).abs() < 1e-9);
        // Pinch and pan together: the point under the first midpoint ends under the second.
        let under = v.to_image([500.0, 280.0]);
        v.pinch(
            [[430.0, 280.0], [570.0, 280.0]],
            [[300.0, 100.0], [300.0, 170.0]],
        );
        let s = v.to_screen(under);
        assert!((s[0] - 300.0).abs() < 1e-9 && (s[1] - 135.0).abs() < 1e-9);
        assert!((v.zoom - before.zoom / 2.0).abs() < 1e-9);
    }

    #[test]
    fn pinching_stays_within_the_zoom_limits_and_ignores_touching_fingers() {
        let mut v = Viewport::default();
        v.pinch([[0.0, 0.0], [10.0, 0.0]], [[0.0, 0.0], [10_000.0, 0.0]]);
        assert_eq!(v.zoom, Viewport::MAX_ZOOM);
        let mut v = Viewport::default();
        v.pinch([[5.0, 5.0], [5.0, 5.0]], [[15.0, 5.0], [15.0, 5.0]]);
        assert_eq!(v.zoom, 1.0);
        assert_eq!(v.offset, [10.0, 0.0]);
        v.pinch([[0.0, 0.0], [1.0, 0.0]], [[f64::NAN, 0.0], [1.0, 0.0]]);
        assert_eq!(v.offset, [10.0, 0.0]);
    }

    #[test]
    fn arrowheads_point_along_the_stroke() {
        let [l, r] = arrowhead([0.0, 0.0], [100.0, 0.0], 2.0).expect("head");
        assert!(l[0] < 100.0 && r[0] < 100.0);
        assert!((l[1] + r[1]).abs() < 1e-9 && l[1] != r[1]);
        assert!(arrowhead([5.0, 5.0], [5.0, 5.0], 2.0).is_none());
        let pts = [[0.0, 0.0], [50.0, 0.0], [99.0, 0.0], [100.0, 0.5]];
        assert_eq!(arrow_base(&pts, 2.0), Some([50.0, 0.0]));
    }
}
