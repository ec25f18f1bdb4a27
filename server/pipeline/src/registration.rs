//! Which scene camera, if any, took an instruction image — found by looking, not assumed.
//!
//! A lab's cameras mostly stay put, and the operator sketches on a picture from one of them.
//! Then everything in the scene that did not move (the table, the walls, the robot at rest)
//! is at the same pixels in the instruction image and in that view, and only what moved
//! differs. The test is exactly that: the instruction is *registered* to a view when most of
//! its edges (pixels where the image changes, which a moved camera would misplace) show the
//! same colours in the view, allowing a shift of up to [`MAX_SHIFT`] pixels for a camera
//! that was nudged. Flat regions do not count: they agree whatever the camera did.
//!
//! A registered instruction gives two things no appearance model can: the instruction's
//! camera is that view's calibration (so the sketch can be lifted through it), and the pixels
//! that *changed* between the two pictures mark what moved — the things the sketch is about —
//! apart from everything static, such as the robot's own arm and gripper.

use crate::imaging::Rgb;

/// Largest shift (pixels) between an instruction image and a view of the same camera.
pub const MAX_SHIFT: i64 = 2;
/// Fraction of the instruction's edge pixels that must agree with a view to register.
const MIN_AGREEMENT: f64 = 0.6;
/// Largest colour difference (per channel, 0..1) of two pictures of one static thing: sensor
/// noise and compression, with a margin.
const SAME: f64 = 0.08;
/// A colour difference above this (per channel, 0..1) is a change in the scene.
const CHANGED: f64 = 0.12;
/// Luminance gradient (0..1 per pixel) above which a pixel is an edge.
const EDGE: f64 = 0.06;

/// An instruction image registered to a view.
#[derive(Debug, Clone)]
pub struct Registered {
    pub view: usize,
    /// The view pixel of instruction pixel `p` is `p + shift`.
    pub shift: [i64; 2],
    /// Fraction of the instruction's edge pixels that agree with the view.
    pub agreement: f64,
    width: usize,
    height: usize,
    /// Per instruction pixel: whether the view shows something else there.
    changed: Vec<bool>,
}

impl Registered {
    /// The view pixel of an instruction pixel.
    pub fn to_view(&self, p: [f64; 2]) -> [f64; 2] {
        [p[0] + self.shift[0] as f64, p[1] + self.shift[1] as f64]
    }

    /// Whether the scene changed at instruction pixel `(x, y)` (outside the image: no).
    pub fn changed_at_instruction(&self, x: i64, y: i64) -> bool {
        x >= 0
            && y >= 0
            && (x as usize) < self.width
            && (y as usize) < self.height
            && self.changed[y as usize * self.width + x as usize]
    }

    /// Whether the scene changed within `reach` pixels (a square) of instruction pixel `(x, y)`:
    /// a moved thing with a rim of what was around it.
    pub fn changed_near_instruction(&self, x: i64, y: i64, reach: i64) -> bool {
        (-reach..=reach)
            .any(|dy| (-reach..=reach).any(|dx| self.changed_at_instruction(x + dx, y + dy)))
    }

    /// The thing that moved nearest to instruction pixel `centre`, within `radius`: the
    /// connected region of changed pixels (8-connected) closest to it, as its pixels, centroid
    /// and the largest distance of a pixel from the centroid. `None` when nothing changed there.
    pub fn moved_near(&self, centre: [f64; 2], radius: f64) -> Option<Moved> {
        let r = radius.ceil() as i64;
        let (cx, cy) = (centre[0].round() as i64, centre[1].round() as i64);
        let within =
            |x: i64, y: i64| ((x - cx) * (x - cx) + (y - cy) * (y - cy)) as f64 <= radius * radius;
        let mut seen = std::collections::HashSet::new();
        let mut best: Option<(f64, Vec<(i64, i64)>)> = None;
        for y in cy - r..=cy + r {
            for x in cx - r..=cx + r {
                if !within(x, y) || !self.changed_at_instruction(x, y) || !seen.insert((x, y)) {
                    continue;
                }
                let mut region = vec![(x, y)];
                let mut stack = vec![(x, y)];
                while let Some((px, py)) = stack.pop() {
                    for dy in -1..=1 {
                        for dx in -1..=1 {
                            let (qx, qy) = (px + dx, py + dy);
                            if within(qx, qy)
                                && self.changed_at_instruction(qx, qy)
                                && seen.insert((qx, qy))
                            {
                                region.push((qx, qy));
                                stack.push((qx, qy));
                            }
                        }
                    }
                }
                let d = region
                    .iter()
                    .map(|&(px, py)| (((px - cx).pow(2) + (py - cy).pow(2)) as f64).sqrt())
                    .fold(f64::INFINITY, f64::min);
                if best.as_ref().is_none_or(|b| d < b.0) {
                    best = Some((d, region));
                }
            }
        }
        let (_, pixels) = best?;
        let n = pixels.len() as f64;
        let centroid = [
            pixels.iter().map(|p| p.0 as f64).sum::<f64>() / n,
            pixels.iter().map(|p| p.1 as f64).sum::<f64>() / n,
        ];
        let extent = pixels
            .iter()
            .map(|&(x, y)| {
                ((x as f64 - centroid[0]).powi(2) + (y as f64 - centroid[1]).powi(2)).sqrt()
            })
            .fold(0.0, f64::max);
        Some(Moved {
            pixels,
            centroid,
            extent,
        })
    }

    /// Whether the scene changed at view pixel `(x, y)`.
    pub fn changed_at_view(&self, x: i64, y: i64) -> bool {
        self.changed_at_instruction(x - self.shift[0], y - self.shift[1])
    }

    /// Fraction of the view pixels within `radius` of `centre` where the scene changed.
    pub fn changed_fraction_in_view(&self, centre: [f64; 2], radius: f64) -> f64 {
        let r = radius.max(1.0);
        let (mut n, mut changed) = (0usize, 0usize);
        let ri = r.ceil() as i64;
        let (cx, cy) = (centre[0].round() as i64, centre[1].round() as i64);
        for dy in -ri..=ri {
            for dx in -ri..=ri {
                if (dx * dx + dy * dy) as f64 > r * r {
                    continue;
                }
                n += 1;
                changed += usize::from(self.changed_at_view(cx + dx, cy + dy));
            }
        }
        changed as f64 / n.max(1) as f64
    }
}

/// A thing that moved, as seen in the instruction image.
#[derive(Debug, Clone)]
pub struct Moved {
    pub pixels: Vec<(i64, i64)>,
    pub centroid: [f64; 2],
    /// The largest distance of one of its pixels from the centroid.
    pub extent: f64,
}

/// For each instruction of a job, the view it is registered to, if any, and the view whose
/// picture looks most like it (the one that stands in for its camera when none took it).
#[derive(Debug, Clone, Default)]
pub struct Registration {
    pub instructions: Vec<Option<std::sync::Arc<Registered>>>,
    pub most_alike: Vec<Option<usize>>,
}

impl Registration {
    pub fn of(instructions: &[Rgb], views: &[Rgb]) -> Registration {
        let registered: Vec<Option<std::sync::Arc<Registered>>> = instructions
            .iter()
            .map(|i| register(i, views).map(std::sync::Arc::new))
            .collect();
        // (only needed where no view took the instruction)
        let most_alike = instructions
            .iter()
            .zip(&registered)
            .map(|(i, r)| match r {
                Some(r) => Some(r.view),
                None => most_alike(i, views),
            })
            .collect();
        Registration {
            instructions: registered,
            most_alike,
        }
    }

    /// The view whose picture looks most like instruction `instruction`'s (the one it is
    /// registered to, when it is).
    pub fn most_alike(&self, instruction: usize) -> Option<usize> {
        self.most_alike.get(instruction).copied().flatten()
    }

    pub fn get(&self, instruction: usize) -> Option<&std::sync::Arc<Registered>> {
        self.instructions.get(instruction).and_then(Option::as_ref)
    }
}

fn luminance(img: &Rgb, x: usize, y: usize) -> f64 {
    let p = img.get(x, y);
    (0.299 * f64::from(p[0]) + 0.587 * f64::from(p[1]) + 0.114 * f64::from(p[2])) / 255.0
}

fn max_difference(a: [u8; 3], b: [u8; 3]) -> f64 {
    (0..3)
        .map(|k| (f64::from(a[k]) - f64::from(b[k])).abs())
        .fold(0.0, f64::max)
        / 255.0
}

/// Below this gradient (luminance per pixel) a pixel counts as flat in [`edge_thumbnail`]: the
/// noise of an 8-bit image, so flat regions of any brightness look alike.
const FLAT_GRADIENT: f64 = 0.01;

/// A small picture of where an image has edges: `w`×`h` cells, each the mean over its pixels of
/// the logarithm of the luminance gradient's magnitude (central differences). Brighter or
/// dimmer light scales every gradient by one factor, which the logarithm makes an offset that a
/// correlation removes; so two pictures of one scene from about one place look alike under
/// other light, where their luminance may not (a light from the other side darkens what it
/// brightened).
fn edge_thumbnail(img: &Rgb, w: usize, h: usize) -> Vec<f64> {
    let mut out = vec![0.0; w * h];
    let mut n = vec![0usize; w * h];
    if img.width < 3 || img.height < 3 {
        return out;
    }
    let width = img.width;
    let lum: Vec<f64> = (0..img.height)
        .flat_map(|y| (0..width).map(move |x| (x, y)))
        .map(|(x, y)| luminance(img, x, y))
        .collect();
    // (every other pixel each way: a cell holds a few hundred, far more than its mean needs)
    for y in (1..img.height - 1).step_by(2) {
        for x in (1..width - 1).step_by(2) {
            let i = y * width + x;
            let gx = (lum[i + 1] - lum[i - 1]) / 2.0;
            let gy = (lum[i + width] - lum[i - width]) / 2.0;
            let c = (y * h / img.height) * w + x * w / img.width;
            out[c] += (gx.hypot(gy) + FLAT_GRADIENT).ln();
            n[c] += 1;
        }
    }
    out.iter()
        .zip(&n)
        .map(|(v, n)| v / (*n).max(1) as f64)
        .collect()
}

/// The view whose picture looks most like the instruction image: the largest normalised
/// correlation of their 40×30 edge thumbnails ([`edge_thumbnail`]), over shifts of up to a
/// fifth of the picture (the same scene from about the same place has its edges in about the
/// same places whatever moved; from the other side it does not).
fn most_alike(instruction: &Rgb, views: &[Rgb]) -> Option<usize> {
    const W: usize = 40;
    const H: usize = 30;
    let a = edge_thumbnail(instruction, W, H);
    let ncc = |b: &[f64], dx: i64, dy: i64| {
        let mut pairs = Vec::new();
        for y in 0..H as i64 {
            for x in 0..W as i64 {
                let (u, v) = (x + dx, y + dy);
                if u >= 0 && v >= 0 && u < W as i64 && v < H as i64 {
                    pairs.push((
                        a[(y * W as i64 + x) as usize],
                        b[(v * W as i64 + u) as usize],
                    ));
                }
            }
        }
        let n = pairs.len() as f64;
        let (ma, mb) = (
            pairs.iter().map(|p| p.0).sum::<f64>() / n,
            pairs.iter().map(|p| p.1).sum::<f64>() / n,
        );
        let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
        for (p, q) in &pairs {
            sab += (p - ma) * (q - mb);
            saa += (p - ma).powi(2);
            sbb += (q - mb).powi(2);
        }
        if saa * sbb > 0.0 {
            sab / (saa * sbb).sqrt()
        } else {
            0.0
        }
    };
    views
        .iter()
        .enumerate()
        .map(|(v, view)| {
            let b = edge_thumbnail(view, W, H);
            let best = (-8..=8)
                .flat_map(|dx| (-6..=6).map(move |dy| (dx, dy)))
                .map(|(dx, dy)| ncc(&b, dx, dy))
                .fold(f64::NEG_INFINITY, f64::max);
            (v, best)
        })
        .max_by(|x, y| x.1.total_cmp(&y.1))
        .map(|(v, _)| v)
}

/// The best-agreeing view of the same size and shift, when it agrees well enough.
fn register(instruction: &Rgb, views: &[Rgb]) -> Option<Registered> {
    let (w, h) = (instruction.width, instruction.height);
    if w < 8 || h < 8 {
        return None;
    }
    // Edge pixels of the instruction image, every other one in each direction (plenty).
    let m = MAX_SHIFT as usize + 1;
    let mut edges = Vec::new();
    for y in (m..h - m).step_by(2) {
        for x in (m..w - m).step_by(2) {
            let gx = luminance(instruction, x + 1, y) - luminance(instruction, x - 1, y);
            let gy = luminance(instruction, x, y + 1) - luminance(instruction, x, y - 1);
            if (gx * gx + gy * gy).sqrt() / 2.0 > EDGE {
                edges.push((x, y));
            }
        }
    }
    if edges.len() < 100 {
        return None;
    }
    let mut best: Option<(usize, [i64; 2], f64)> = None;
    // Smaller shifts first, so that of equally good ones the smallest is kept.
    let mut shifts: Vec<[i64; 2]> = (-MAX_SHIFT..=MAX_SHIFT)
        .flat_map(|sy| (-MAX_SHIFT..=MAX_SHIFT).map(move |sx| [sx, sy]))
        .collect();
    shifts.sort_by_key(|s| s[0].abs() + s[1].abs());
    for (v, view) in views.iter().enumerate() {
        if view.width != w || view.height != h {
            continue;
        }
        for &[sx, sy] in &shifts {
            let agree = edges
                .iter()
                .filter(|&&(x, y)| {
                    let q = view.get((x as i64 + sx) as usize, (y as i64 + sy) as usize);
                    max_difference(instruction.get(x, y), q) <= SAME
                })
                .count();
            let fraction = agree as f64 / edges.len() as f64;
            if best.is_none_or(|b| fraction > b.2) {
                best = Some((v, [sx, sy], fraction));
            }
        }
    }
    let (view, shift, agreement) = best.filter(|b| b.2 >= MIN_AGREEMENT)?;
    let other = &views[view];
    let mut raw = vec![false; w * h];
    for y in 0..h {
        for x in 0..w {
            let (vx, vy) = (x as i64 + shift[0], y as i64 + shift[1]);
            if vx < 0 || vy < 0 || vx as usize >= w || vy as usize >= h {
                continue;
            }
            raw[y * w + x] =
                max_difference(instruction.get(x, y), other.get(vx as usize, vy as usize))
                    > CHANGED;
        }
    }
    // A pixel changed when most of its 3×3 neighbourhood did: single pixels that differ are
    // noise or an edge shifted by a fraction of a pixel.
    let mut changed = vec![false; w * h];
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let mut n = 0;
            for dy in 0..3 {
                for dx in 0..3 {
                    n += usize::from(raw[(y + dy - 1) * w + x + dx - 1]);
                }
            }
            changed[y * w + x] = n >= 5;
        }
    }
    Some(Registered {
        view,
        shift,
        agreement,
        width: w,
        height: h,
        changed,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A speckled grey picture (3-px cells of pseudo-random brightness, so that a shift of a
    /// pixel shows), shifted right by `offset` pixels, with a bright square at `at`.
    fn picture(w: usize, h: usize, offset: usize, at: (usize, usize)) -> Rgb {
        let mut img = Rgb::new(w, h);
        for y in 0..h {
            for x in 0..w {
                let (cx, cy) = ((x + 64 - offset) / 3, y / 3);
                let hash = (cx.wrapping_mul(73_856_093) ^ cy.wrapping_mul(19_349_663)) % 180;
                let v = 40 + hash as u8;
                let i = (y * w + x) * 3;
                img.data[i..i + 3].copy_from_slice(&[v, v, v]);
            }
        }
        for y in at.1..at.1 + 10 {
            for x in at.0..at.0 + 10 {
                let i = (y * w + x) * 3;
                img.data[i..i + 3].copy_from_slice(&[250, 20, 20]);
            }
        }
        img
    }

    #[test]
    fn the_same_camera_registers_and_only_the_moved_thing_changed() {
        let instruction = picture(120, 90, 0, (20, 20));
        let other_camera = picture(120, 90, 7, (20, 20));
        let same_camera = picture(120, 90, 0, (70, 50));
        let r = Registration::of(&[instruction], &[other_camera, same_camera]);
        let reg = r.get(0).expect("registered");
        assert_eq!(reg.view, 1);
        assert_eq!(reg.shift, [0, 0]);
        assert!(reg.agreement > 0.9, "{}", reg.agreement);
        // Where the square was and where it is now changed; the board did not.
        assert!(reg.changed_at_instruction(25, 25));
        assert!(reg.changed_at_view(75, 55));
        assert!(!reg.changed_at_view(40, 70));
        assert!(reg.changed_fraction_in_view([75.0, 55.0], 3.0) > 0.9);
    }

    #[test]
    fn a_nudged_camera_registers_with_its_shift() {
        let instruction = picture(120, 90, 0, (20, 20));
        let mut nudged = Rgb::new(120, 90);
        for y in 0..90usize {
            for x in 0..120usize {
                let (sx, sy) = (x.saturating_sub(2).min(119), y.saturating_sub(1).min(89));
                let p = instruction.get(sx, sy);
                let i = (y * 120 + x) * 3;
                nudged.data[i..i + 3].copy_from_slice(&p);
            }
        }
        let reg = Registration::of(&[instruction], &[nudged])
            .get(0)
            .cloned()
            .expect("registered");
        assert_eq!(reg.shift, [2, 1]);
    }

    #[test]
    fn a_different_camera_does_not_register() {
        let instruction = picture(120, 90, 0, (20, 20));
        let other = picture(120, 90, 7, (20, 20));
        assert!(Registration::of(&[instruction], &[other]).get(0).is_none());
    }
}
