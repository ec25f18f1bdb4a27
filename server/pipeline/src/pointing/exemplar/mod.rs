//! Appearance matching of an exemplar — the patch of the instruction image under a sketch's
//! anchor — in a view: normalised cross-correlation (NCC, which ignores brightness and
//! contrast, so a change of light matters little) over a range of scales, coarse to fine.
//!
//! The exemplar is *masked*: only the pixels of the thing count, not whatever else the square
//! patch holds. A circled thing's mask is the inside of its loop; where the instruction is
//! registered to a view ([`crate::registration`]), only the pixels that changed between the two
//! pictures (what moved) stay in it, so the robot's own gripper beside a handle, or the table
//! behind a cup, never pulls the match towards themselves.
//!
//! The coarse scan correlates the masked template with every window and normalises by the
//! window's overall contrast (an integral-image lookup); every candidate it keeps is then
//! scored exactly, with the window's mean and contrast taken over the mask alone.
//!
//! The images ready for matching ([`Prepared`]) are in `prepared.rs`; the mask, the template and
//! their correlation in `template.rs`; the scan of a view in `search.rs`; the exact score here.

mod prepared;
mod search;
mod template;

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use prepared::overlap;
pub use prepared::{BINS, Prepared};
pub use template::Mask;
use template::{Template, masked_ncc_at, template};

/// Scales (view pixels per instruction pixel) the scan tries.
pub const SCALES: [f64; 8] = [0.5, 0.6, 0.75, 0.9, 1.05, 1.25, 1.5, 1.8];
/// Candidates a scan keeps per view.
pub const CANDIDATES: usize = 8;
/// The fewest pixels a template may have: a thing as small as a marker dot. Fewer match
/// anything somewhere; the chance level of a match over few pixels is taken off its score.
pub const MIN_PIXELS: usize = 12;
/// Coarse scores at or below this are not refined.
const GRID_FLOOR: f64 = 0.1;

/// How much the exact score counts the pattern (NCC) when the view sees the thing from about
/// where the instruction did; the colours (histogram overlap) count the rest.
pub const PATTERN_WEIGHT: f64 = 0.6;
/// What colours alone lose against pattern and colours together.
const SIDEWAYS_DISCOUNT: f64 = 0.05;

/// Which view pixels may show the thing (the others are known to show something else).
pub type ViewFilter = dyn Fn(&Prepared, i64, i64) -> bool + Send + Sync;

/// A candidate location in one view.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    /// Pixel in the original view image.
    pub uv: [f64; 2],
    pub score: f64,
    /// View pixels per instruction pixel.
    pub scale: f64,
    /// Found whole where it was in the instruction (it did not move), not by what moved.
    pub unmoved: bool,
    /// Moved onto the centroid of the thing's own region: already where the thing is placed.
    pub centred: bool,
    /// At an end of a bar, sized by the bar's length: how long a bar looks depends on which way
    /// it points from the camera, so this scale says nothing of its depth.
    pub foreshortened: bool,
}

/// An exemplar ready to be matched: the instruction image at full resolution and at the scan's
/// level, the patch's centre and radius (instruction pixels), its mask, and the templates made
/// so far, per scale.
pub struct Exemplar<'a> {
    pub full: &'a Prepared,
    pub coarse: &'a Prepared,
    pub uv: [f64; 2],
    pub radius: f64,
    pub mask: Mask,
    templates: Mutex<HashMap<i64, Option<Arc<Template>>>>,
    /// The colours of the disc around it (the thing and what is next to it), which survive a
    /// change of viewpoint that the pattern does not.
    colours: Option<[f32; BINS]>,
    /// Which view pixels the exact score looks at (all when `None`).
    view_filter: Option<Arc<ViewFilter>>,
    /// The thing's own colours (share per bin) and its size in instruction pixels, when its own
    /// pixels are known (what moved): then a view is asked whether it holds those colours in
    /// that amount near a candidate, whatever is around.
    own_colours: Option<([f32; BINS], f64)>,
}

impl<'a> Exemplar<'a> {
    pub fn new(
        full: &'a Prepared,
        coarse: &'a Prepared,
        uv: [f64; 2],
        radius: f64,
        mask: Mask,
    ) -> Self {
        Exemplar {
            full,
            coarse,
            uv,
            radius,
            mask,
            templates: Mutex::new(HashMap::new()),
            colours: full.histogram(uv, radius),
            view_filter: None,
            own_colours: None,
        }
    }

    /// The same exemplar, whose own pixels (in the instruction image) are `own`.
    pub fn with_own_pixels(mut self, own: &Mask) -> Self {
        let bins = self.full.bins();
        let (w, h) = (self.full.w as i64, self.full.h as i64);
        let mut hist = [0f32; BINS];
        let mut n = 0f64;
        for (x, y) in own.pixels() {
            if x >= 0 && y >= 0 && x < w && y < h {
                hist[bins[(y * w + x) as usize] as usize] += 1.0;
                n += 1.0;
            }
        }
        if n > 0.0 {
            self.own_colours = Some((hist.map(|v| v / n as f32), n));
        }
        self
    }

    /// The same exemplar, scored only on the view pixels `keep` accepts.
    pub fn with_view_filter(mut self, keep: Arc<ViewFilter>) -> Self {
        self.view_filter = Some(keep);
        self
    }

    /// The full-resolution template at `scale`, quantised to steps of 2 % (one template serves
    /// every nearby scale; 2 % of a 30-pixel patch is well under a pixel).
    fn full_template(&self, scale: f64) -> Option<Arc<Template>> {
        let key = (scale.ln() / 0.02).round() as i64;
        let lock = || self.templates.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(t) = lock().get(&key) {
            return t.clone();
        }
        let s = (key as f64 * 0.02).exp();
        let half = ((self.radius * s).round() as usize).max(3);
        let t = template(self.full, self.uv, half, s, &self.mask).map(Arc::new);
        lock().insert(key, t.clone());
        t
    }

    /// The exact score at `uv` (view pixels) and `scale`: the masked NCC of the pattern and the
    /// overlap of the colours around it, weighted. `None` where the window leaves the image or
    /// the patch is flat.
    pub fn score_at(&self, view: &Prepared, uv: [f64; 2], scale: f64) -> Option<f64> {
        self.score_with(view, uv, scale, PATTERN_WEIGHT)
    }

    /// [`Exemplar::score_at`] with the pattern counted `pattern_weight` (the colours the rest):
    /// the pattern says less the more the view sees the thing from another side.
    pub fn score_with(
        &self,
        view: &Prepared,
        uv: [f64; 2],
        scale: f64,
        pattern_weight: f64,
    ) -> Option<f64> {
        let t = self.full_template(scale)?;
        let half = t.half as i64;
        let (x, y) = (uv[0].round() as i64 - half, uv[1].round() as i64 - half);
        let side = 2 * half + 1;
        if x < 0 || y < 0 || x + side > view.w as i64 || y + side > view.h as i64 {
            return None;
        }
        // A correlation over few pixels is high by chance: its chance level (one standard
        // deviation of the NCC of unrelated patches, 1/√n) is taken off, with n the pixels that
        // carry information — the view's, or the instruction's where the view's are upsampled.
        let (ncc, kept) = masked_ncc_at(
            view,
            &t,
            x as usize,
            y as usize,
            self.view_filter.as_deref(),
            false,
        );
        // Seen from the other side, a thing's left and right swap: its mirror image is tried too.
        let (ncc, kept) = if pattern_weight < 0.0 {
            let (m, k) = masked_ncc_at(
                view,
                &t,
                x as usize,
                y as usize,
                self.view_filter.as_deref(),
                true,
            );
            if m > ncc { (m, k) } else { (ncc, kept) }
        } else {
            (ncc, kept)
        };
        if kept < MIN_PIXELS {
            return Some(0.0);
        }
        let n = kept.min(self.mask.count).max(1) as f64;
        let pattern = ncc - 1.0 / n.sqrt();
        let at = [uv[0].round(), uv[1].round()];
        // The colours of the disc around the candidate, counted once for both uses below.
        let disc = (self.colours.is_some() || self.own_colours.is_some())
            .then(|| view.histogram_counts(at, self.radius * scale));
        let around = self
            .colours
            .as_ref()
            .zip(disc.as_ref())
            .map(|(a, (seen, n))| {
                if *n > 0.0 {
                    overlap(a, &seen.map(|v| v / *n as f32))
                } else {
                    0.0
                }
            });
        // With the thing's own colours known: also how much of them, in the amount its size at
        // this scale needs, the disc around the candidate holds; the two count alike.
        let own =
            self.own_colours
                .as_ref()
                .zip(disc.as_ref())
                .map(|((share, count), (seen, _))| {
                    let expected = count * scale * scale;
                    share
                        .iter()
                        .zip(seen)
                        .map(|(s, w)| (f64::from(*s) * expected).min(f64::from(*w)))
                        .sum::<f64>()
                        / expected.max(1.0)
                });
        let colours = match (around, own) {
            (Some(a), Some(o)) => 0.5 * (a + o),
            (a, o) => a.or(o).unwrap_or(0.0),
        };
        // From another side, either the pattern still holds (a round thing) or the colours do.
        if pattern_weight < 0.0 {
            return Some(
                (PATTERN_WEIGHT * pattern + (1.0 - PATTERN_WEIGHT) * colours)
                    .max(colours - SIDEWAYS_DISCOUNT),
            );
        }
        Some(pattern_weight * pattern + (1.0 - pattern_weight) * colours)
    }

    /// The best exact score within `reach` pixels of `around`, at `scale` and a step either
    /// side of it.
    pub fn refine(
        &self,
        view: &Prepared,
        around: [f64; 2],
        scale: f64,
        reach: i64,
    ) -> Option<([f64; 2], f64, f64)> {
        self.refine_with(view, around, scale, reach, PATTERN_WEIGHT)
    }

    /// [`Exemplar::refine`] with the pattern counted `pattern_weight` ([`Exemplar::score_with`]).
    pub fn refine_with(
        &self,
        view: &Prepared,
        around: [f64; 2],
        scale: f64,
        reach: i64,
        pattern_weight: f64,
    ) -> Option<([f64; 2], f64, f64)> {
        [scale / 1.1, scale, scale * 1.1]
            .into_iter()
            .filter_map(|s| self.refine_at(view, around, s, reach, pattern_weight))
            .max_by(|a, b| a.1.total_cmp(&b.1))
    }

    /// The best exact score within `reach` pixels of `around` at `scale`.
    fn refine_at(
        &self,
        view: &Prepared,
        around: [f64; 2],
        scale: f64,
        reach: i64,
        pattern_weight: f64,
    ) -> Option<([f64; 2], f64, f64)> {
        let mut best: Option<([f64; 2], f64, f64)> = None;
        for dy in -reach..=reach {
            for dx in -reach..=reach {
                let uv = [around[0].round() + dx as f64, around[1].round() + dy as f64];
                if let Some(v) = self.score_with(view, uv, scale, pattern_weight)
                    && best.is_none_or(|b| v > b.1)
                {
                    best = Some((uv, v, scale));
                }
            }
        }
        best
    }
}

/// Pictures for the tests.
#[cfg(test)]
mod testing {
    use crate::imaging::Rgb;

    /// A grey image with a red square and a blue square of side 12 at the given corners.
    pub(super) fn picture(red: (usize, usize), blue: (usize, usize)) -> Rgb {
        let mut img = Rgb::new(160, 120);
        for (i, v) in img.data.iter_mut().enumerate() {
            *v = 90 + ((i / 3 * 7919) % 23) as u8; // faint texture
        }
        for (at, c) in [(red, [220u8, 30, 30]), (blue, [30u8, 40, 220])] {
            for y in at.1..at.1 + 12 {
                for x in at.0..at.0 + 12 {
                    let i = (y * 160 + x) * 3;
                    img.data[i..i + 3].copy_from_slice(&c);
                }
            }
        }
        img
    }
}

#[cfg(test)]
mod tests {
    use super::testing::picture;
    use super::*;

    #[test]
    fn the_exact_score_ignores_what_is_outside_the_mask() {
        let instruction = picture((40, 40), (54, 40));
        let ins = Prepared::new(&instruction, 1);
        let mask = Mask::new([45.5, 45.5], 10.0, |x, _| x < 53);
        let ex = Exemplar::new(&ins, &ins, [45.5, 45.5], 10.0, mask);
        // The view's red square has a different neighbour: the masked score is still ~1.
        let view = Prepared::new(&picture((100, 70), (20, 20)), 1);
        let s = ex.score_at(&view, [105.5, 75.5], 1.0).unwrap();
        assert!(s > 0.9, "{s}");
    }

    /// The disc's colour counts are those of the pixels (every other one each way, for a disc
    /// of radius 6 or more) whose centres lie within the radius, whatever the centre and
    /// radius, at the image's edges too.
    #[test]
    fn a_disc_counts_exactly_the_pixels_inside_it() {
        let img = Prepared::new(&picture((40, 40), (54, 40)), 1);
        let bins = img.bins().to_vec();
        for (cx, cy, r) in [
            (45.5, 45.5, 10.0),
            (45.3, 46.7, 6.0),
            (2.2, 3.9, 7.5),
            (158.6, 118.1, 12.25),
            (80.0, 60.0, 5.99),
            (80.0, 60.0, 1.0),
            (80.5, 0.5, 30.0),
            (-3.0, 50.0, 8.0),
        ] {
            let (h, n) = img.histogram_counts([cx, cy], r);
            let step = if r >= 6.0 { 2 } else { 1 };
            let ((x0, x1), (y0, y1)) = img.disc_box([cx, cy], r);
            let mut want = [0f32; BINS];
            let mut count = 0usize;
            for y in (y0..=y1).step_by(step) {
                for x in (x0..=x1).step_by(step) {
                    if (x as f64 - cx).powi(2) + (y as f64 - cy).powi(2) <= r * r {
                        want[bins[y * img.w + x] as usize] += (step * step) as f32;
                        count += step * step;
                    }
                }
            }
            assert_eq!(h, want, "disc at ({cx}, {cy}) of radius {r}");
            assert_eq!(n, count as f64, "disc at ({cx}, {cy}) of radius {r}");
        }
    }

    /// A view that is the instruction mirrored left to right matches the mirrored template
    /// exactly where the patch went, and the unmirrored one not; a view filter that keeps every
    /// pixel changes nothing.
    #[test]
    fn the_mirrored_template_matches_the_mirrored_view() {
        let instruction = picture((40, 40), (54, 40));
        let ins = Prepared::new(&instruction, 1);
        let mut flipped = instruction.clone();
        for y in 0..flipped.height {
            for x in 0..flipped.width {
                let (to, from) = (
                    (y * flipped.width + x) * 3,
                    (y * flipped.width + flipped.width - 1 - x) * 3,
                );
                flipped.data[to..to + 3].copy_from_slice(&instruction.data[from..from + 3]);
            }
        }
        let view = Prepared::new(&flipped, 1);
        let mask = Mask::new([50.0, 46.0], 11.0, |x, _| x != 47);
        let t = template(&ins, [50.0, 46.0], 11, 1.0, &mask).unwrap();
        // The patch centred on x = 50 lies centred on 159 − 50 = 109 in the mirrored view.
        let (x, y) = (109 - 11, 46 - 11);
        let every: &ViewFilter = &|_, _, _| true;
        let (fast, n) = masked_ncc_at(&view, &t, x, y, None, true);
        let (slow, m) = masked_ncc_at(&view, &t, x, y, Some(every), true);
        assert_eq!(n, m);
        // (the fast path sums the products in f32: a relative error of about 6e-8 per
        // addition over a thousand or so of them)
        assert!((fast - slow).abs() < 1e-5, "{fast} against {slow}");
        assert!(fast > 1.0 - 1e-6, "{fast}");
        let (unmirrored, _) = masked_ncc_at(&view, &t, x, y, None, false);
        assert!(unmirrored < 0.9, "{unmirrored}");
    }
}
