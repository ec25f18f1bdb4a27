//! The coarse-to-fine scan for an exemplar in a view: at every scale the masked template is
//! correlated with a grid of every other window of the view's coarse level (a full-density
//! 3×3 around each promising grid maximum places it), the best local maxima the caller allows
//! are kept apart from each other, and each is then placed, sized and scored exactly at full
//! resolution.

use super::template::{coarse_ncc_at, template};
use super::{CANDIDATES, Candidate, Exemplar, GRID_FLOOR, PATTERN_WEIGHT, Prepared, SCALES};
use crate::reasoning::sketch::dist;

impl Exemplar<'_> {
    /// The best [`CANDIDATES`] places of the exemplar in a view, coarse to fine, each scored
    /// exactly; `allowed` says which places of the view may hold it at all (view pixels and the
    /// radius of the thing there).
    pub fn search(
        &self,
        view_full: &Prepared,
        view_coarse: &Prepared,
        allowed: &dyn Fn([f64; 2], f64) -> bool,
    ) -> Vec<Candidate> {
        let k = view_coarse.factor as f64;
        let c = self.coarse.from_original(self.uv);
        let (w, h) = (view_coarse.w, view_coarse.h);
        // Best coarse score and its scale per coarse position, over all scales.
        let mut best = vec![(f64::NEG_INFINITY, 1.0f64); w * h];
        for &scale in &SCALES {
            let half = ((self.radius * scale / k).round() as usize).max(3);
            let Some(t) = template(self.coarse, c, half, scale, &self.mask) else {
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
            let (gw, gh) = (nx.div_ceil(2), ny.div_ceil(2));
            let mut grid = vec![f64::NEG_INFINITY; gw * gh];
            for (gy, y) in (0..ny).step_by(2).enumerate() {
                for (gx, x) in (0..nx).step_by(2).enumerate() {
                    grid[gy * gw + gx] = coarse_ncc_at(view_coarse, &t, x, y);
                }
            }
            for gy in 0..gh {
                for gx in 0..gw {
                    let g = grid[gy * gw + gx];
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
                                coarse_ncc_at(view_coarse, &t, x, y)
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
        // Local maxima (3×3) where the thing may be.
        let mut scored: Vec<(f64, usize, usize, f64)> = Vec::new();
        for y in 1..h.saturating_sub(1) {
            for x in 1..w.saturating_sub(1) {
                let (s, scale) = best[y * w + x];
                if s <= 0.2 {
                    continue;
                }
                let is_max =
                    (0..3).all(|dy| (0..3).all(|dx| best[(y + dy - 1) * w + x + dx - 1].0 <= s));
                if is_max
                    && allowed(
                        view_coarse.to_original([x as f64, y as f64]),
                        self.radius * scale,
                    )
                {
                    scored.push((s, x, y, scale));
                }
            }
        }
        scored.sort_by(|a, b| b.0.total_cmp(&a.0));
        let min_sep = (self.radius / k).max(2.0);
        let mut kept: Vec<(f64, usize, usize, f64)> = Vec::new();
        for s in scored {
            if kept.len() >= CANDIDATES {
                break;
            }
            if kept.iter().all(|q| {
                ((q.1 as f64 - s.1 as f64).powi(2) + (q.2 as f64 - s.2 as f64).powi(2)).sqrt()
                    > min_sep
            }) {
                kept.push(s);
            }
        }
        let mut found: Vec<Candidate> = kept
            .into_iter()
            .filter_map(|(_, x, y, scale)| {
                // The coarse scan places a thing well but sizes it poorly: placed at the coarse
                // size first, then every size tried there, then place and size fine-tuned.
                let at = view_coarse.to_original([x as f64, y as f64]);
                let reach = view_coarse.factor as i64 + 1;
                let (uv, _, _) = self.refine_at(view_full, at, scale, reach, PATTERN_WEIGHT)?;
                let (uv, _, scale) = SCALES
                    .iter()
                    .filter_map(|&s| self.refine_at(view_full, uv, s, 0, PATTERN_WEIGHT))
                    .max_by(|a, b| a.1.total_cmp(&b.1))?;
                let (uv, score, scale) = self.refine(view_full, uv, scale, 1)?;
                Some(Candidate {
                    uv,
                    score,
                    scale,
                    unmoved: false,
                    centred: false,
                    foreshortened: false,
                })
            })
            .collect();
        found.sort_by(|a, b| b.score.total_cmp(&a.score));
        found
    }

    /// How well the patch matches its own picture away from itself (no window overlapping
    /// it): what a texture (wood grain, bare table) scores anywhere, and a thing's patch
    /// nowhere but on a look-alike. −∞ when nothing matches.
    pub fn background_level(&self) -> f64 {
        let (centre, radius) = (self.uv, self.radius);
        let apart = |uv: [f64; 2], r: f64| dist(uv, centre) > radius + r;
        self.search(self.full, self.coarse, &apart)
            .iter()
            .filter(|c| apart(c.uv, radius * c.scale))
            .map(|c| c.score)
            .fold(f64::NEG_INFINITY, f64::max)
    }
}

#[cfg(test)]
mod tests {
    use super::super::testing::picture;
    use super::*;
    use crate::pointing::exemplar::Mask;

    /// Vertical grey stripes 8 px apart, with a red square of side 10 at (75, 55) if `square`.
    fn stripes(square: bool) -> Prepared {
        let mut img = crate::imaging::Rgb::new(160, 120);
        for y in 0..120 {
            for x in 0..160 {
                let v = (120.0 + 60.0 * (x as f64 * std::f64::consts::PI / 4.0).sin()) as u8;
                let red = square && (75..85).contains(&x) && (55..65).contains(&y);
                let c = if red { [220, 30, 30] } else { [v, v, v] };
                let i = (y * 160 + x) * 3;
                img.data[i..i + 3].copy_from_slice(&c);
            }
        }
        Prepared::new(&img, 1)
    }

    /// A patch of a texture matches its own picture elsewhere about as well as itself; a patch
    /// holding the one red square there matches nothing as well.
    #[test]
    fn a_texture_matches_its_own_picture_elsewhere_and_a_thing_does_not() {
        let level = |square: bool| {
            let img = stripes(square);
            let mask = Mask::new([80.0, 60.0], 10.0, |_, _| true);
            Exemplar::new(&img, &img, [80.0, 60.0], 10.0, mask).background_level()
        };
        let (texture, thing) = (level(false), level(true));
        assert!(texture >= 0.9, "the stripes elsewhere: {texture}");
        assert!(
            thing <= texture - 0.3,
            "the square: {thing}, the stripes: {texture}"
        );
    }

    #[test]
    fn a_masked_exemplar_finds_its_thing_and_not_its_neighbour() {
        // In the instruction the red square stands right next to the blue one; in the view
        // they are apart. The mask keeps only the red square's side of the patch.
        let instruction = picture((40, 40), (54, 40));
        let view = picture((100, 70), (20, 20));
        let (ins_full, ins_coarse) = (
            Prepared::new(&instruction, 1),
            Prepared::new(&instruction, 2),
        );
        let (view_full, view_coarse) = (Prepared::new(&view, 1), Prepared::new(&view, 2));
        let centre = [45.5, 45.5];
        let mask = Mask::new(centre, 10.0, |x, _| x < 53);
        let ex = Exemplar::new(&ins_full, &ins_coarse, centre, 10.0, mask);
        let found = ex.search(&view_full, &view_coarse, &|_, _| true);
        let best = found[0];
        // On the red square (12 px), not on the blue one beside it.
        assert!(
            (best.uv[0] - 105.5).abs() <= 6.0 && (best.uv[1] - 75.5).abs() <= 6.0,
            "{best:?}"
        );
        assert!(best.score > 0.7, "{best:?}");
        // A place the caller rules out is never a candidate.
        let found = ex.search(&view_full, &view_coarse, &|uv, _| uv[0] < 80.0);
        assert!(found.iter().all(|c| c.uv[0] < 80.0));
    }
}
