//! The region of a thing: the connected pixels of about one colour around a point, grown from
//! it. It places a thing by its own outline rather than by where a patch around it matched
//! best — the patch holds the table and whatever else is near, and its best match drifts with
//! them; a ball's or a target mat's own pixels do not. "About one colour" is what shading
//! leaves of a surface: the same hue and saturation (or, for greys, the same brightness) at
//! any brightness.

use super::exemplar::Prepared;

/// Hue (degrees), saturation and value.
pub type Hsv = (f64, f64, f64);

/// A grown region: its centroid (pixels of the image), how many pixels it has, and their
/// spread about the centroid (the mean of dx², dy² and dx·dy).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Region {
    pub centroid: [f64; 2],
    pub area: usize,
    pub spread: [f64; 3],
}

/// How many times as long along the world's vertical as across one region must be to another
/// for the two to be a thing standing and a thing lying (a cup and a plate): a thing taller
/// than wide is seen longer along the vertical than across from any camera looking down at a
/// slant, a flat thing shorter (foreshortened); a cube may be either, 0.9-1.35 times from 30-60°
/// above and any side, well within this of itself.
const POSTURE_FACTOR: f64 = 1.8;

impl Region {
    /// How many times as long along `up` (the image direction of the world's vertical at it) as
    /// across the region is (standard deviations of its pixels).
    pub fn uprightness(&self, up: [f64; 2]) -> Option<f64> {
        let [sxx, syy, sxy] = self.spread;
        let norm = up[0].hypot(up[1]);
        if norm <= 0.0 || !norm.is_finite() {
            return None;
        }
        let (ux, uy) = (up[0] / norm, up[1] / norm);
        let along = ux * ux * sxx + 2.0 * ux * uy * sxy + uy * uy * syy;
        let across = uy * uy * sxx - 2.0 * ux * uy * sxy + ux * ux * syy;
        // (a pixel's own width, variance 1/12, is the least spread either way)
        Some(((along + 1.0 / 12.0) / (across + 1.0 / 12.0)).sqrt())
    }
}

/// Whether regions this upright (see [`Region::uprightness`]) are one thing standing and another
/// lying: one longer along the vertical than across, the other shorter, by [`POSTURE_FACTOR`].
pub fn stand_otherwise(a: f64, b: f64) -> bool {
    (a >= 1.0) != (b >= 1.0) && a.max(b) >= POSTURE_FACTOR * a.min(b)
}

/// Sums over a region's pixels, for its [`Region`].
#[derive(Default)]
struct Moments {
    n: usize,
    sx: f64,
    sy: f64,
    sxx: f64,
    syy: f64,
    sxy: f64,
}

impl Moments {
    fn add(&mut self, x: i64, y: i64) {
        let (x, y) = (x as f64, y as f64);
        self.n += 1;
        self.sx += x;
        self.sy += y;
        self.sxx += x * x;
        self.syy += y * y;
        self.sxy += x * y;
    }

    fn region(&self) -> Region {
        let n = self.n as f64;
        let (cx, cy) = (self.sx / n, self.sy / n);
        Region {
            centroid: [cx, cy],
            area: self.n,
            spread: [
                (self.sxx / n - cx * cx).max(0.0),
                (self.syy / n - cy * cy).max(0.0),
                self.sxy / n - cx * cy,
            ],
        }
    }
}

/// Saturation below which a colour is a grey, and value below which it is black.
const GREY: f64 = 0.25;
const DARK: f64 = 0.15;
/// How far hues of one coloured surface may differ (degrees).
const HUE_SPREAD: f64 = 18.0;
/// How far the saturation of one coloured surface may differ (shading changes brightness far
/// more than saturation).
const SATURATION_SPREAD: f64 = 0.2;
/// How far the brightness of one grey surface may differ.
const GREY_SPREAD: f64 = 0.15;

/// Whether two colours are of one surface.
fn alike(a: Hsv, b: Hsv) -> bool {
    match (is_coloured(a), is_coloured(b)) {
        (true, true) => {
            let d = (a.0 - b.0).abs();
            d.min(360.0 - d) <= HUE_SPREAD && (a.1 - b.1).abs() <= SATURATION_SPREAD
        }
        (false, false) => (a.2 - b.2).abs() <= GREY_SPREAD,
        _ => false,
    }
}

/// The colour of most of the disc of `radius` around `at`: the mean of the pixels alike to the
/// pixel that has the most alike neighbours there. `None` for an empty disc.
pub fn colour_at(img: &Prepared, at: [f64; 2], radius: f64) -> Option<Hsv> {
    let hsv = img.hsv();
    let r = radius.max(1.0);
    let pixels: Vec<Hsv> = disc(img, at, r)
        .map(|(x, y)| hsv[y as usize * img.w + x as usize])
        .collect();
    let (seed, _) = commonest(&pixels)?;
    let like: Vec<Hsv> = pixels.into_iter().filter(|&p| alike(seed, p)).collect();
    mean(&like)
}

/// The mean of `colours` (`None` for none); hues are averaged as directions.
fn mean(colours: &[Hsv]) -> Option<Hsv> {
    if colours.is_empty() {
        return None;
    }
    let n = colours.len() as f64;
    let (hx, hy) = colours.iter().fold((0.0, 0.0), |a, c| {
        let h = c.0.to_radians();
        (a.0 + h.cos(), a.1 + h.sin())
    });
    let hue = hy.atan2(hx).to_degrees().rem_euclid(360.0);
    Some((
        hue,
        colours.iter().map(|c| c.1).sum::<f64>() / n,
        colours.iter().map(|c| c.2).sum::<f64>() / n,
    ))
}

/// How `colour` looks within `reach` of `seed` in this picture: the mean of the pixels there
/// alike to it (`None` for none). A thing's paint and light differ from scene to scene, and one
/// whose hue lies near the edge of what is alike to the instruction's would otherwise be grown
/// only over its faces on that side of the edge (the darker front of a block, not its top).
pub fn shade_near(img: &Prepared, seed: [f64; 2], colour: Hsv, reach: f64) -> Option<Hsv> {
    let like: Vec<Hsv> = disc(img, seed, reach.max(1.0))
        .filter_map(|(x, y)| hsv_at(img, x, y))
        .filter(|&c| alike(c, colour))
        .collect();
    mean(&like)
}

/// The pixels of `img` within `radius` of `at`, row by row.
fn disc(img: &Prepared, at: [f64; 2], radius: f64) -> impl Iterator<Item = (i64, i64)> {
    let ((x0, x1), (y0, y1)) = img.disc_box(at, radius);
    (y0..=y1)
        .flat_map(move |y| (x0..=x1).map(move |x| (x as i64, y as i64)))
        .filter(move |&(x, y)| {
            (x as f64 - at[0]).powi(2) + (y as f64 - at[1]).powi(2) <= radius * radius
        })
}

/// Of `colours`, one alike to the most of them, and how many (a couple of dozen are tried: a
/// surface of one colour is found among them however it is shaded). `None` for none.
fn commonest(colours: &[Hsv]) -> Option<(Hsv, usize)> {
    colours
        .iter()
        .step_by((colours.len() / 24).max(1))
        .map(|&c| (c, colours.iter().filter(|&&p| alike(c, p)).count()))
        .max_by_key(|&(_, n)| n)
}

/// A thing within the disc of `radius` around `at` apart from the surface of colour `surface`
/// it lies on: the commonest other colour there and the pixels of its region, bounded within
/// `limit` (a peg's top just below a pen's point drawn above it). Only a colour, not a grey:
/// the grain and the shadows of a surface are its own colour darker.
pub fn other_thing(
    img: &Prepared,
    at: [f64; 2],
    radius: f64,
    surface: Hsv,
    limit: f64,
) -> Option<(Hsv, Vec<(i64, i64)>)> {
    let others: Vec<Hsv> = disc(img, at, radius)
        .filter_map(|(x, y)| hsv_at(img, x, y))
        .filter(|&c| is_coloured(c) && !alike(c, surface))
        .collect();
    let (seed, _) = commonest(&others)?;
    Some((
        seed,
        grow_pixels(img, at, seed, radius, limit, &|_, _| true)?,
    ))
}

/// The region of pixels alike to `colour`, 4-connected, grown from the pixel alike to it
/// nearest to `seed` (within `reach`), allowed where `allowed` holds and within `limit` of the
/// seed. `None` when no pixel near the seed has the colour, or the region reaches `limit` (it
/// is part of something larger than the thing, the table under a marker).
pub fn grow(
    img: &Prepared,
    seed: [f64; 2],
    colour: Hsv,
    reach: f64,
    limit: f64,
    allowed: &dyn Fn(i64, i64) -> bool,
) -> Option<Region> {
    match grow_from(img, seed, colour, reach, limit, allowed, None) {
        Grown::Region(r) => Some(r),
        Grown::NoColour | Grown::Larger => None,
    }
}

/// The region of `colour` at `seed` (as [`grow`], with no limit) when it ends inside the
/// picture: a thing larger than a patch (a bin an arrow ends in), not the surface everything
/// stands on, which runs out of the picture. `None` when it reaches the picture's border.
pub fn within_picture(img: &Prepared, seed: [f64; 2], colour: Hsv, reach: f64) -> Option<Region> {
    let (w, h) = (img.w as i64, img.h as i64);
    let inside = |x: i64, y: i64| x > 0 && y > 0 && x < w - 1 && y < h - 1;
    // A pixel at the border is not allowed: a region that would take one stops short of it,
    // and one that stopped so is told by a neighbour at the border of its colour.
    let mut pixels = Vec::new();
    let grown = grow_from(
        img,
        seed,
        colour,
        reach,
        f64::INFINITY,
        &inside,
        Some(&mut pixels),
    );
    let Grown::Region(r) = grown else {
        return None;
    };
    let at_border = pixels.iter().any(|&(x, y)| {
        [(x + 1, y), (x - 1, y), (x, y + 1), (x, y - 1)]
            .into_iter()
            .any(|(qx, qy)| {
                !inside(qx, qy) && hsv_at(img, qx, qy).is_some_and(|c| alike(c, colour))
            })
    });
    (!at_border).then_some(r)
}

/// The region these pixels make: their centroid, how many they are, and their spread.
pub fn region_of<'a>(pixels: impl IntoIterator<Item = &'a (i64, i64)>) -> Region {
    let mut m = Moments::default();
    for &(x, y) in pixels {
        m.add(x, y);
    }
    m.region()
}

/// What growing a region from a seed came to.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Grown {
    /// No pixel near the seed has the colour.
    NoColour,
    /// The region reaches the limit: part of something larger.
    Larger,
    Region(Region),
}

/// Whether the region of `colour` at `seed` runs beyond `limit`: what is there is part of
/// something larger of that colour.
pub fn runs_beyond(img: &Prepared, seed: [f64; 2], colour: Hsv, reach: f64, limit: f64) -> bool {
    grow_from(img, seed, colour, reach, limit, &|_, _| true, None) == Grown::Larger
}

/// Whether `colour` is a colour, not a grey: shading changes a surface's brightness, not its
/// hue and saturation, so only a coloured surface keeps its colour in every view.
pub fn is_coloured(colour: Hsv) -> bool {
    colour.1 >= GREY && colour.2 >= DARK
}

/// A thing's pixels and a rim of `rim` pixels around them (a square of that half-width about
/// each): what a thing's outline is told by against what is around it.
pub struct Outline {
    pixels: std::collections::HashSet<(i64, i64)>,
    rim: i64,
}

impl Outline {
    pub fn new(pixels: impl IntoIterator<Item = (i64, i64)>, rim: i64) -> Self {
        Outline {
            pixels: pixels.into_iter().collect(),
            rim,
        }
    }

    /// Whether `(x, y)` is one of the thing's pixels.
    pub fn holds(&self, x: i64, y: i64) -> bool {
        self.pixels.contains(&(x, y))
    }

    /// Whether `(x, y)` is a pixel of the thing or of its rim.
    pub fn near(&self, x: i64, y: i64) -> bool {
        let r = self.rim;
        (-r..=r).any(|dy| (-r..=r).any(|dx| self.holds(x + dx, y + dy)))
    }

    /// The thing's pixels.
    pub fn pixels(&self) -> impl Iterator<Item = &(i64, i64)> {
        self.pixels.iter()
    }

    /// The share of its rim's pixels in `img` that have `colour`: all of it for a thing seen
    /// whole on a surface of that colour, less for one something else stands against or in
    /// front of.
    pub fn rim_share(&self, img: &Prepared, colour: Hsv) -> f64 {
        let r = self.rim.max(1);
        let rim: std::collections::HashSet<(i64, i64)> = self
            .pixels
            .iter()
            .flat_map(|&(x, y)| {
                (-r..=r).flat_map(move |dy| (-r..=r).map(move |dx| (x + dx, y + dy)))
            })
            .filter(|&(x, y)| !self.holds(x, y))
            .collect();
        let alike_count = rim
            .iter()
            .filter(|&&(x, y)| hsv_at(img, x, y).is_some_and(|c| alike(c, colour)))
            .count();
        alike_count as f64 / rim.len().max(1) as f64
    }
}

/// Where a thing partly hidden in a picture lies whole (the centre of its whole outline): its
/// `shape` (pixels of the instruction, where it showed whole) at `scale` (picture pixels per
/// instruction pixel, as large as the thing is), moved so that it covers the thing's pixels
/// `seen` in the picture and as little as it can of the `surface` it stands on — what is seen
/// of that surface is not behind the thing, while what hides the rest of it (the gripper's
/// fingers) may be. Every placement whose cost (pixels) is within one and a fiftieth of the
/// outline of the best is as likely: their mean. `None` with nothing seen.
pub fn completed(
    img: &Prepared,
    shape: &[(i64, i64)],
    scale: f64,
    seen: &[(i64, i64)],
    surface: Hsv,
) -> Option<[f64; 2]> {
    if shape.is_empty() || seen.is_empty() || scale <= 0.0 {
        return None;
    }
    let of_shape: std::collections::HashSet<(i64, i64)> = shape.iter().copied().collect();
    let centre = region_of(shape).centroid;
    let radius = shape
        .iter()
        .map(|&(x, y)| (x as f64 - centre[0]).hypot(y as f64 - centre[1]))
        .fold(0.0, f64::max)
        + 1.0;
    // The outline at the picture's scale, as offsets from its centre.
    let reach = (radius * scale).ceil() as i64;
    let outline: Vec<(i64, i64)> = (-reach..=reach)
        .flat_map(|dy| (-reach..=reach).map(move |dx| (dx, dy)))
        .filter(|&(dx, dy)| {
            let x = (centre[0] + dx as f64 / scale).round() as i64;
            let y = (centre[1] + dy as f64 / scale).round() as i64;
            of_shape.contains(&(x, y))
        })
        .collect();
    if outline.is_empty() {
        return None;
    }
    let at = region_of(seen).centroid;
    let (ax, ay) = (at[0].round() as i64, at[1].round() as i64);
    // What each pixel near the seen part is: its own (+1 covered), the surface (-1 covered).
    let side = 2 * reach + 1;
    let box_side = 2 * side + 1;
    let (bx, by) = (ax - side, ay - side);
    let mut worth = vec![0i32; (box_side * box_side) as usize];
    for y in 0..box_side {
        for x in 0..box_side {
            if hsv_at(img, bx + x, by + y).is_some_and(|c| alike(c, surface)) {
                worth[(y * box_side + x) as usize] = -1;
            }
        }
    }
    let mut outside = 0i64;
    for &(x, y) in seen {
        let (x, y) = (x - bx, y - by);
        if (0..box_side).contains(&x) && (0..box_side).contains(&y) {
            worth[(y * box_side + x) as usize] = 1;
        } else {
            outside += 1;
        }
    }
    // Each placement's cost: the surface it covers and what of the thing it leaves out.
    let seen_inside = seen.len() as i64 - outside;
    let costs: Vec<((i64, i64), i64)> = (-reach..=reach)
        .flat_map(|dy| (-reach..=reach).map(move |dx| (dx, dy)))
        .map(|(dx, dy)| {
            let (cx, cy) = (side + dx, side + dy);
            let (mut covered_surface, mut covered_seen) = (0i64, 0i64);
            for &(ox, oy) in &outline {
                match worth[((cy + oy) * box_side + cx + ox) as usize] {
                    1 => covered_seen += 1,
                    -1 => covered_surface += 1,
                    _ => {}
                }
            }
            (
                (dx, dy),
                covered_surface + seen_inside - covered_seen + outside,
            )
        })
        .collect();
    let best = costs.iter().map(|&(_, c)| c).min()?;
    let slack = best + 1 + outline.len() as i64 / 50;
    let near_best: Vec<(i64, i64)> = costs
        .iter()
        .filter(|&&(_, c)| c <= slack)
        .map(|&(d, _)| d)
        .collect();
    let n = near_best.len() as f64;
    let (sx, sy) = near_best.iter().fold((0.0, 0.0), |a, &(dx, dy)| {
        (a.0 + dx as f64, a.1 + dy as f64)
    });
    Some([ax as f64 + sx / n, ay as f64 + sy / n])
}

/// The coloured surface a thing is set in (a drawer's front, for its handle): the commonest
/// colour other than the thing's own `colour` in the ring of pixels within `radius` of its
/// region's `centre` and beyond the rim of its `outline`, when that colour covers most of the
/// ring. `None` for a thing standing apart from any one surface of a colour.
pub fn surround(
    img: &Prepared,
    outline: &Outline,
    colour: Hsv,
    centre: [f64; 2],
    radius: f64,
) -> Option<Hsv> {
    let ring: Vec<Hsv> = disc(img, centre, radius)
        .filter(|&(x, y)| !outline.near(x, y))
        .filter_map(|(x, y)| hsv_at(img, x, y))
        .collect();
    let others: Vec<Hsv> = ring
        .iter()
        .copied()
        .filter(|&c| is_coloured(c) && !alike(c, colour))
        .collect();
    let (seed, count) = commonest(&others)?;
    (2 * count > ring.len()).then_some(seed)
}

/// Whether no pixel within `reach` of `seed` has `colour`.
pub fn lacks(img: &Prepared, seed: [f64; 2], colour: Hsv, reach: f64) -> bool {
    nearest_alike(img, seed, colour, reach, &|_, _| true).is_none()
}

/// The colour of the coloured pixel nearest to `at` within `reach`: what a pen's point drawn
/// on a thin coloured thing lies on, when the pen is a few pixels off it.
pub fn coloured_near(img: &Prepared, at: [f64; 2], reach: f64) -> Option<Hsv> {
    let (x, y) = nearest_where(at, reach, |x, y| hsv_at(img, x, y).is_some_and(is_coloured))?;
    hsv_at(img, x, y)
}

/// The pixel within `reach` of `seed` nearest to it that has `colour` and is `allowed`.
fn nearest_alike(
    img: &Prepared,
    seed: [f64; 2],
    colour: Hsv,
    reach: f64,
    allowed: &dyn Fn(i64, i64) -> bool,
) -> Option<(i64, i64)> {
    nearest_where(seed, reach, |x, y| {
        allowed(x, y) && hsv_at(img, x, y).is_some_and(|c| alike(c, colour))
    })
}

/// The pixel within `reach` of `seed` nearest to it where `ok` holds.
fn nearest_where(seed: [f64; 2], reach: f64, ok: impl Fn(i64, i64) -> bool) -> Option<(i64, i64)> {
    let (sx, sy) = (seed[0].round() as i64, seed[1].round() as i64);
    let r = reach.ceil() as i64;
    (-r..=r)
        .flat_map(|dy| (-r..=r).map(move |dx| (dx, dy)))
        .filter(|(dx, dy)| ((dx * dx + dy * dy) as f64) <= reach * reach)
        .filter(|&(dx, dy)| ok(sx + dx, sy + dy))
        .min_by_key(|(dx, dy)| dx * dx + dy * dy)
        .map(|(dx, dy)| (sx + dx, sy + dy))
}

/// Whether pixel `(x, y)` is alike to one of `colours`.
pub fn is_one_of(img: &Prepared, x: i64, y: i64, colours: &[Hsv]) -> bool {
    hsv_at(img, x, y).is_some_and(|c| colours.iter().any(|&k| alike(c, k)))
}

/// The colour of pixel `(x, y)`, `None` outside the image.
fn hsv_at(img: &Prepared, x: i64, y: i64) -> Option<Hsv> {
    let (w, h) = (img.w as i64, img.h as i64);
    (x >= 0 && y >= 0 && x < w && y < h).then(|| img.hsv()[(y * w + x) as usize])
}

/// A thing far longer than wide (a line drawn on the table, a bar): its centroid, its long axis
/// (unit, pixels) and how far its pixels reach along that axis either side of the centroid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bar {
    pub centroid: [f64; 2],
    pub axis: [f64; 2],
    /// Least and greatest offset of its pixels along `axis` from the centroid.
    pub along: [f64; 2],
}

/// How many times its spread across a region's spread along its axis must be for it to be a
/// bar: a line or a rod, not a blob seen at a slant (a disc seen at 20° is 3 times wider than
/// high).
const BAR_ELONGATION: f64 = 4.0;

impl Bar {
    pub fn length(&self) -> f64 {
        self.along[1] - self.along[0]
    }

    /// The point `offset` pixels along the axis from the centroid.
    pub fn at(&self, offset: f64) -> [f64; 2] {
        [
            self.centroid[0] + self.axis[0] * offset,
            self.centroid[1] + self.axis[1] * offset,
        ]
    }

    /// Offset of `p` along the axis from the centroid.
    pub fn offset_of(&self, p: [f64; 2]) -> f64 {
        (p[0] - self.centroid[0]) * self.axis[0] + (p[1] - self.centroid[1]) * self.axis[1]
    }
}

/// How many directions out from a loop's centre a ring is looked for in, and how many must
/// meet it.
const RING_RAYS: usize = 16;
pub const RING_MET: usize = 12;

/// A ring around `centre`: the pixels of one colour met first along most rays out from it
/// (within `reach`), where the centre itself shows something else — what is seen through the
/// ring's hole, behind it — and that end within `limit` of where a ray met them (a thing, not
/// the surface around it). Returned with its colour and how far its pixels come to its
/// centroid (the hole's radius): a ring's centroid lies in its hole, where a hoop's ball goes.
pub fn ring_around(
    img: &Prepared,
    centre: [f64; 2],
    reach: f64,
    limit: f64,
) -> Option<(Hsv, Region, f64)> {
    let hits: Vec<Hsv> = (0..RING_RAYS)
        .filter_map(|k| {
            ray_hit(centre, k, reach, |x, y| {
                hsv_at(img, x, y).filter(|&c| is_coloured(c))
            })
        })
        .map(|(_, c)| c)
        .collect();
    let colour = *hits
        .iter()
        .max_by_key(|&&c| hits.iter().filter(|&&h| alike(c, h)).count())?;
    if hits.iter().filter(|&&h| alike(colour, h)).count() < RING_MET
        || nearest_alike(img, centre, colour, 2.0, &|_, _| true).is_some()
    {
        return None;
    }
    let (region, hole) = ring_of(img, centre, colour, reach, limit, RING_MET)?;
    let off = (region.centroid[0] - centre[0]).hypot(region.centroid[1] - centre[1]);
    (off <= hole).then_some((colour, region, hole))
}

/// The ring of `colour` around `centre` (see [`ring_around`]): every piece of that colour met
/// along the rays out from it within `reach`, when at least `met` rays meet one (a ring a post
/// stands in front of is seen in pieces), each ending within `limit` of where a ray met it.
/// Returned with its hole's radius.
pub fn ring_of(
    img: &Prepared,
    centre: [f64; 2],
    colour: Hsv,
    reach: f64,
    limit: f64,
    met: usize,
) -> Option<(Region, f64)> {
    let hits: Vec<(i64, i64)> = (0..RING_RAYS)
        .filter_map(|k| {
            ray_hit(centre, k, reach, |x, y| {
                hsv_at(img, x, y).filter(|&c| alike(c, colour))
            })
        })
        .map(|(p, _)| p)
        .collect();
    if hits.len() < met {
        return None;
    }
    let mut pixels: std::collections::HashSet<(i64, i64)> = std::collections::HashSet::new();
    for &(x, y) in &hits {
        if pixels.contains(&(x, y)) {
            continue;
        }
        let mut piece = Vec::new();
        let at = [x as f64, y as f64];
        match grow_from(img, at, colour, 0.5, limit, &|_, _| true, Some(&mut piece)) {
            Grown::Region(_) => pixels.extend(piece),
            Grown::NoColour | Grown::Larger => return None,
        }
    }
    let region = region_of(&pixels);
    let [cx, cy] = region.centroid;
    let hole = pixels
        .iter()
        .map(|&(x, y)| (x as f64 - cx).hypot(y as f64 - cy))
        .fold(f64::INFINITY, f64::min);
    Some((region, hole))
}

/// The first pixel along ray `k` of [`RING_RAYS`] out from `centre`, within `reach`, where
/// `hit` says something, with what it says.
fn ray_hit<T>(
    centre: [f64; 2],
    k: usize,
    reach: f64,
    hit: impl Fn(i64, i64) -> Option<T>,
) -> Option<((i64, i64), T)> {
    let a = std::f64::consts::TAU * k as f64 / RING_RAYS as f64;
    (1..=reach.ceil() as i64).find_map(|t| {
        let x = (centre[0] + t as f64 * a.cos()).round() as i64;
        let y = (centre[1] + t as f64 * a.sin()).round() as i64;
        hit(x, y).map(|c| ((x, y), c))
    })
}

/// The region of `colour` at `seed` (as [`grow`]) when it is a bar.
pub fn bar(img: &Prepared, seed: [f64; 2], colour: Hsv, reach: f64, limit: f64) -> Option<Bar> {
    bar_of(&grow_pixels(img, seed, colour, reach, limit, &|_, _| true)?)
}

/// The pixels of the region of `colour` at `seed` (as [`grow`]).
pub fn grow_pixels(
    img: &Prepared,
    seed: [f64; 2],
    colour: Hsv,
    reach: f64,
    limit: f64,
    allowed: &dyn Fn(i64, i64) -> bool,
) -> Option<Vec<(i64, i64)>> {
    let mut pixels = Vec::new();
    match grow_from(img, seed, colour, reach, limit, allowed, Some(&mut pixels)) {
        Grown::Region(_) => Some(pixels),
        Grown::NoColour | Grown::Larger => None,
    }
}

/// Every region of `colour` in the image (its connected regions, 4-connected) whose area is
/// within `areas`.
pub fn regions_of(
    img: &Prepared,
    colour: Hsv,
    areas: std::ops::RangeInclusive<f64>,
) -> Vec<Region> {
    components(img, colour, *areas.start())
        .into_iter()
        .filter(|pixels| areas.contains(&(pixels.len() as f64)))
        .map(|pixels| region_of(&pixels))
        .collect()
}

/// Every bar of `colour` in the image at least `min_length` pixels long: its connected
/// regions (4-connected) that are bars.
pub fn bars(img: &Prepared, colour: Hsv, min_length: f64) -> Vec<Bar> {
    // (a bar of that length has at least that many pixels)
    components(img, colour, min_length)
        .into_iter()
        .filter_map(|pixels| bar_of(&pixels))
        .filter(|b| b.length() >= min_length)
        .collect()
}

/// The pixels of every connected region (4-connected) of `colour` with at least `min_pixels`.
fn components(img: &Prepared, colour: Hsv, min_pixels: f64) -> Vec<Vec<(i64, i64)>> {
    let hsv = img.hsv();
    let (w, h) = (img.w, img.h);
    let mut seen = vec![false; w * h];
    let mut found = Vec::new();
    for start in 0..w * h {
        if seen[start] || !alike(hsv[start], colour) {
            continue;
        }
        seen[start] = true;
        let mut stack = vec![start];
        let mut pixels = Vec::new();
        while let Some(i) = stack.pop() {
            let (x, y) = (i % w, i / w);
            pixels.push((x as i64, y as i64));
            let mut visit = |j: usize| {
                if !seen[j] && alike(hsv[j], colour) {
                    seen[j] = true;
                    stack.push(j);
                }
            };
            if x + 1 < w {
                visit(i + 1);
            }
            if x > 0 {
                visit(i - 1);
            }
            if y + 1 < h {
                visit(i + w);
            }
            if y > 0 {
                visit(i - w);
            }
        }
        if pixels.len() as f64 >= min_pixels {
            found.push(pixels);
        }
    }
    found
}

/// The bar these pixels make, if they make one.
fn bar_of(pixels: &[(i64, i64)]) -> Option<Bar> {
    if pixels.is_empty() {
        return None;
    }
    let Region {
        centroid: [cx, cy],
        spread: [sxx, syy, sxy],
        ..
    } = region_of(pixels);
    // Eigenvalues of the 2x2 covariance.
    let mean = 0.5 * (sxx + syy);
    let root = (0.25 * (sxx - syy).powi(2) + sxy * sxy).sqrt();
    let (long, short) = (mean + root, (mean - root).max(0.0));
    // A pixel's own width (variance 1/12) is the least spread across.
    if long < BAR_ELONGATION.powi(2) * (short + 1.0 / 12.0) {
        return None;
    }
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let axis = [angle.cos(), angle.sin()];
    let mut along = [f64::INFINITY, f64::NEG_INFINITY];
    for &(x, y) in pixels {
        let t = (x as f64 - cx) * axis[0] + (y as f64 - cy) * axis[1];
        along = [along[0].min(t), along[1].max(t)];
    }
    Some(Bar {
        centroid: [cx, cy],
        axis,
        along,
    })
}

/// The region grown from `seed` (see [`grow`]), also keeping its pixels in `pixels` when
/// given.
fn grow_from(
    img: &Prepared,
    seed: [f64; 2],
    colour: Hsv,
    reach: f64,
    limit: f64,
    allowed: &dyn Fn(i64, i64) -> bool,
    mut pixels: Option<&mut Vec<(i64, i64)>>,
) -> Grown {
    let at = |x: i64, y: i64| hsv_at(img, x, y);
    let (sx, sy) = (seed[0].round() as i64, seed[1].round() as i64);
    let Some(start) = nearest_alike(img, seed, colour, reach, allowed) else {
        return Grown::NoColour;
    };
    let mut seen = std::collections::HashSet::new();
    seen.insert(start);
    let mut stack = vec![start];
    let mut m = Moments::default();
    while let Some((x, y)) = stack.pop() {
        if ((x - sx).pow(2) + (y - sy).pow(2)) as f64 > limit * limit {
            return Grown::Larger;
        }
        m.add(x, y);
        if let Some(p) = pixels.as_deref_mut() {
            p.push((x, y));
        }
        for (qx, qy) in [(x + 1, y), (x - 1, y), (x, y + 1), (x, y - 1)] {
            if !seen.contains(&(qx, qy))
                && allowed(qx, qy)
                && at(qx, qy).is_some_and(|c| alike(c, colour))
            {
                seen.insert((qx, qy));
                stack.push((qx, qy));
            }
        }
    }
    Grown::Region(m.region())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::imaging::Rgb;

    /// A 100 by 80 picture of `ground` (given its grain, 0 to 1, at each pixel), painted where
    /// `paint` says.
    fn painted_over(
        ground: impl Fn(f64) -> [u8; 3],
        paint: impl Fn(f64, f64) -> Option<[u8; 3]>,
    ) -> Prepared {
        let mut img = Rgb::new(100, 80);
        for y in 0..80 {
            for x in 0..100 {
                let grain = ((x * 7 + y * 13) % 11) as f64 / 10.0;
                let c = paint(x as f64, y as f64).unwrap_or_else(|| ground(grain));
                let i = (y * 100 + x) * 3;
                img.data[i..i + 3].copy_from_slice(&c);
            }
        }
        Prepared::new(&img, 1)
    }

    /// Grey wood-like noise, painted where `paint` says.
    fn painted(paint: impl Fn(f64, f64) -> Option<[u8; 3]>) -> Prepared {
        painted_over(|grain| [(120.0 + 10.0 * grain).round() as u8; 3], paint)
    }

    /// An orange disc of radius 8 at (40, 30), shaded left to right.
    fn picture() -> Prepared {
        painted(|x, y| {
            let inside = (x - 40.0).powi(2) + (y - 30.0).powi(2) <= 64.0;
            let shade = 0.6 + 0.4 * (x - 32.0) / 16.0;
            inside.then_some({
                [
                    (250.0 * shade) as u8,
                    (130.0 * shade) as u8,
                    (20.0 * shade) as u8,
                ]
            })
        })
    }

    /// Wood (a brown of hue 30) with grain, painted where `paint` says.
    fn on_wood(paint: impl Fn(f64, f64) -> Option<[u8; 3]>) -> Prepared {
        painted_over(
            |grain| {
                let k = 0.85 + 0.15 * grain;
                [153.0 * k, 107.0 * k, 61.0 * k].map(|c| c as u8)
            },
            paint,
        )
    }

    const YELLOW: [u8; 3] = [217, 185, 26];
    const FINGER: [u8; 3] = [40, 40, 45];

    /// A yellow square of side 16 centred at (50, 40); where `hidden` says, a dark finger in
    /// front of it and of the wood around.
    fn square_behind(hidden: impl Fn(f64, f64) -> bool) -> Prepared {
        on_wood(|x, y| {
            if hidden(x, y) {
                Some(FINGER)
            } else {
                ((42.0..58.0).contains(&x) && (32.0..48.0).contains(&y)).then_some(YELLOW)
            }
        })
    }

    /// The instruction's square: side 12, centred at (20.5, 20.5) of its picture.
    fn instruction_square() -> Vec<(i64, i64)> {
        (15..27)
            .flat_map(|y| (15..27).map(move |x| (x, y)))
            .collect()
    }

    fn seen_yellow(img: &Prepared, at: [f64; 2]) -> Vec<(i64, i64)> {
        let colour = colour_at(img, at, 1.5).unwrap();
        grow_pixels(img, at, colour, 2.0, 60.0, &|_, _| true).unwrap()
    }

    #[test]
    fn a_thing_hidden_in_part_is_placed_by_its_whole_outline() {
        let wood = colour_at(&on_wood(|_, _| None), [10.0, 10.0], 5.0).unwrap();
        // A finger over all but the square's right quarter (x 54..58), and the wood above and
        // below it: the only place the whole square covers what shows and no wood is its own.
        let img = square_behind(|x, y| x < 54.0 && (25.0..60.0).contains(&y));
        let seen = seen_yellow(&img, [56.0, 40.0]);
        assert_eq!(seen.len(), 4 * 16);
        // (the instruction's side 12 at 16/12 the size; the square's pixels are centred at
        // (49.5, 39.5), and its scaled outline is exact to a pixel's rounding)
        let at = completed(&img, &instruction_square(), 16.0 / 12.0, &seen, wood).unwrap();
        assert!(
            (at[0] - 49.5).abs() <= 1.0 && (at[1] - 39.5).abs() <= 1.0,
            "{at:?}"
        );
        // What shows is off the middle by six pixels.
        let shown = region_of(&seen).centroid;
        assert!((shown[0] - 55.5).abs() < 0.1, "{shown:?}");
        // Seen whole, it is placed at its own middle.
        let whole = square_behind(|_, _| false);
        let seen = seen_yellow(&whole, [50.0, 40.0]);
        let at = completed(&whole, &instruction_square(), 16.0 / 12.0, &seen, wood).unwrap();
        assert!(
            (at[0] - 49.5).abs() <= 1.0 && (at[1] - 39.5).abs() <= 1.0,
            "{at:?}"
        );
    }

    #[test]
    fn a_things_rim_is_all_its_surface_only_when_nothing_stands_against_it() {
        let wood = colour_at(&on_wood(|_, _| None), [10.0, 10.0], 5.0).unwrap();
        let pixels = |img: &Prepared| seen_yellow(img, [50.0, 40.0]);
        let whole = square_behind(|_, _| false);
        let share = Outline::new(pixels(&whole), 2).rim_share(&whole, wood);
        assert!(share > 0.99, "{share}");
        // A finger along its left side, covering a quarter of its rim.
        let img = square_behind(|x, y| (38.0..42.0).contains(&x) && (20.0..60.0).contains(&y));
        let share = Outline::new(pixels(&img), 2).rim_share(&img, wood);
        assert!((0.6..0.85).contains(&share), "{share}");
    }

    #[test]
    fn a_thing_repainted_is_grown_whole_with_its_own_shade() {
        // The instruction's yellow is of hue 50; the scene's block, repainted, is of hue 66 on
        // its front and 70 on its top: only the front is alike to the instruction's colour.
        let instruction = colour_at(&on_wood(|_, _| Some(YELLOW)), [5.0, 5.0], 3.0).unwrap();
        let img = on_wood(|x, y| {
            let inside = (42.0..58.0).contains(&x) && (32.0..48.0).contains(&y);
            inside.then_some(if y < 40.0 {
                [174, 204, 24]
            } else {
                [186, 204, 24]
            })
        });
        let front = grow(&img, [50.0, 44.0], instruction, 2.0, 60.0, &|_, _| true).unwrap();
        assert_eq!(front.area, 16 * 8);
        let shade = shade_near(&img, [50.0, 44.0], instruction, 2.0).unwrap();
        let block = grow(&img, [50.0, 44.0], shade, 2.0, 60.0, &|_, _| true).unwrap();
        assert_eq!(block.area, 16 * 16);
        assert!((block.centroid[1] - 39.5).abs() < 0.1, "{block:?}");
    }

    #[test]
    fn a_shaded_thing_is_one_region_centred_on_itself() {
        let img = picture();
        let colour = colour_at(&img, [41.0, 31.0], 4.0).unwrap();
        // Grown from a point off its centre, the region is the whole disc.
        let r = grow(&img, [35.0, 28.0], colour, 3.0, 30.0, &|_, _| true).unwrap();
        assert!(
            (r.centroid[0] - 40.0).abs() < 0.3 && (r.centroid[1] - 30.0).abs() < 0.3,
            "{r:?}"
        );
        assert!((190..=215).contains(&r.area), "{r:?}");
    }

    /// A dark square of side 8 at (36..44, 26..34), with `around(x, y)` painting what is near
    /// it (the grey noise elsewhere).
    fn dark_square_in(around: impl Fn(f64, f64) -> Option<[u8; 3]>) -> (Prepared, Vec<(i64, i64)>) {
        let square = |x: f64, y: f64| (36.0..44.0).contains(&x) && (26.0..34.0).contains(&y);
        let img = painted(|x, y| {
            if square(x, y) {
                Some([20, 20, 24])
            } else {
                around(x, y)
            }
        });
        let pixels = (26..34)
            .flat_map(|y| (36..44).map(move |x| (x, y)))
            .collect();
        (img, pixels)
    }

    /// `surround` of the dark square's pixels with a rim of 2, out to 12 px from its centre.
    fn surround_of(img: &Prepared, pixels: &[(i64, i64)], colour: Hsv) -> Option<Hsv> {
        let centre = region_of(pixels).centroid;
        let outline = Outline::new(pixels.iter().copied(), 2);
        surround(img, &outline, colour, centre, 12.0)
    }

    /// A handle set in a drawer's front: the front's colour, which covers the ring around it,
    /// is its surround. On grey it has none (a grey is no colour a view keeps), nor between
    /// two colours of which neither covers most of the ring.
    #[test]
    fn a_things_surround_is_the_one_colour_covering_most_of_the_ring_around_it() {
        let orange = [240, 120, 20];
        let (img, pixels) = dark_square_in(|x, y| {
            ((x - 40.0).abs() <= 20.0 && (y - 30.0).abs() <= 20.0).then_some(orange)
        });
        let dark = hsv_at(&img, 40, 30).expect("in the picture");
        let front = surround_of(&img, &pixels, dark).expect("the front is around it");
        // (orange's hue: 60° × (120 − 20) / (240 − 20))
        assert!((front.0 - 27.3).abs() < 0.5 && front.1 > 0.9, "{front:?}");
        let (img, pixels) = dark_square_in(|_, _| None);
        assert_eq!(surround_of(&img, &pixels, dark), None);
        // Orange on the left, blue on the right: each covers half the ring, less than most.
        let (img, pixels) =
            dark_square_in(|x, _| Some(if x < 40.0 { orange } else { [20, 60, 240] }));
        assert_eq!(surround_of(&img, &pixels, dark), None);
    }

    #[test]
    fn a_region_larger_than_its_limit_is_no_thing() {
        let img = picture();
        let grey = colour_at(&img, [80.0, 60.0], 5.0).unwrap();
        assert!(grow(&img, [80.0, 60.0], grey, 3.0, 20.0, &|_, _| true).is_none());
        assert!(runs_beyond(&img, [80.0, 60.0], grey, 3.0, 20.0));
        // The orange disc (radius 8) fits within 12 px of its centre; nothing orange is at the
        // grey place.
        let orange = colour_at(&img, [41.0, 31.0], 4.0).unwrap();
        assert!(!runs_beyond(&img, [40.0, 30.0], orange, 3.0, 12.0));
        assert!(!runs_beyond(&img, [80.0, 60.0], orange, 3.0, 12.0));
    }

    /// A red line 3 px wide from (20, 20) to (80, 50), and an orange disc of radius 8 at
    /// (20, 65).
    fn line_picture() -> Prepared {
        let (a, b): ([f64; 2], [f64; 2]) = ([20.0, 20.0], [80.0, 50.0]);
        let len = (b[0] - a[0]).hypot(b[1] - a[1]);
        let dir = [(b[0] - a[0]) / len, (b[1] - a[1]) / len];
        painted(|x, y| {
            let (dx, dy) = (x - a[0], y - a[1]);
            let t = dx * dir[0] + dy * dir[1];
            let across = (dx * dir[1] - dy * dir[0]).abs();
            if (0.0..=len).contains(&t) && across <= 1.5 {
                Some([200, 20, 20])
            } else if (x - 20.0).powi(2) + (y - 65.0).powi(2) <= 64.0 {
                Some([250, 130, 20])
            } else {
                None
            }
        })
    }

    #[test]
    fn a_line_is_a_bar_whose_ends_are_the_lines_ends_and_a_disc_is_none() {
        let img = line_picture();
        let red = coloured_near(&img, [50.0, 38.0], 3.0).unwrap();
        let found = bars(&img, red, 10.0);
        assert_eq!(found.len(), 1, "{found:?}");
        let b = found[0];
        // The line is 67 px long; its pixels reach about a pixel past its ends either way.
        let ends = [b.at(b.along[0]), b.at(b.along[1])];
        let near = |p: [f64; 2], q: [f64; 2]| (p[0] - q[0]).hypot(p[1] - q[1]) <= 2.0;
        assert!(
            (near(ends[0], [20.0, 20.0]) && near(ends[1], [80.0, 50.0]))
                || (near(ends[1], [20.0, 20.0]) && near(ends[0], [80.0, 50.0])),
            "{b:?}"
        );
        // Grown from a point on it, the same bar.
        assert!(bar(&img, [40.0, 30.0], red, 2.0, 100.0).is_some());
        let orange = colour_at(&img, [20.0, 65.0], 3.0).unwrap();
        assert!(bar(&img, [20.0, 65.0], orange, 2.0, 100.0).is_none());
        assert!(bars(&img, orange, 5.0).is_empty());
    }

    #[test]
    fn a_thing_beside_a_pens_point_on_the_surface_is_found_and_a_surfaces_grain_is_none() {
        // The pen's point 8 px above the orange disc's top, on the grey surface.
        let img = picture();
        let grey = colour_at(&img, [40.0, 14.0], 4.0).unwrap();
        let (orange, pixels) = other_thing(&img, [40.0, 14.0], 12.0, grey, 36.0).expect("the disc");
        assert!(alike(orange, colour_at(&img, [40.0, 30.0], 4.0).unwrap()));
        let r = region_of(&pixels);
        assert!((r.centroid[0] - 40.0).abs() < 0.5 && (r.centroid[1] - 30.0).abs() < 0.5);
        assert!((190..=215).contains(&r.area), "{r:?}");
        assert!(other_thing(&img, [80.0, 60.0], 12.0, grey, 36.0).is_none());
        // Brown wood whose grain is the same brown darker: no thing in it.
        let wood = painted(|x, _| {
            let shade = 0.65 + 0.35 * (0.5 + 0.5 * (x / 3.0).sin());
            Some([160.0 * shade, 100.0 * shade, 50.0 * shade].map(|c| c as u8))
        });
        let brown = colour_at(&wood, [50.0, 40.0], 4.0).unwrap();
        assert!(is_coloured(brown));
        assert!(other_thing(&wood, [50.0, 40.0], 12.0, brown, 36.0).is_none());
    }

    #[test]
    fn a_region_ending_inside_the_picture_is_a_thing_and_the_surface_is_none() {
        // The orange disc ends inside the picture; the grey surface runs out of it.
        let img = picture();
        let orange = colour_at(&img, [41.0, 31.0], 4.0).unwrap();
        let r = within_picture(&img, [38.0, 29.0], orange, 3.0).expect("the disc");
        assert!((r.centroid[0] - 40.0).abs() < 0.3 && (r.centroid[1] - 30.0).abs() < 0.3);
        let grey = colour_at(&img, [80.0, 60.0], 5.0).unwrap();
        assert!(within_picture(&img, [80.0, 60.0], grey, 3.0).is_none());
        // A disc cut by the picture's edge does not end inside it.
        let cut = painted(|x, y| {
            ((x - 5.0).powi(2) + (y - 40.0).powi(2) <= 100.0).then_some([250, 130, 20])
        });
        assert!(within_picture(&cut, [6.0, 40.0], orange, 3.0).is_none());
    }

    #[test]
    fn the_regions_of_a_colour_are_its_connected_parts_of_the_sizes_asked() {
        // The line picture: a red line (about 200 px) and an orange disc (about 200 px).
        let img = line_picture();
        let orange = colour_at(&img, [20.0, 65.0], 3.0).unwrap();
        let found = regions_of(&img, orange, 100.0..=400.0);
        assert_eq!(found.len(), 1, "{found:?}");
        let r = found[0];
        assert!((r.centroid[0] - 20.0).abs() < 0.3 && (r.centroid[1] - 65.0).abs() < 0.3);
        // Outside the sizes asked, none; the red line is not orange.
        assert!(regions_of(&img, orange, 300.0..=900.0).is_empty());
        let red = coloured_near(&img, [50.0, 38.0], 3.0).unwrap();
        let lines = regions_of(&img, red, 100.0..=400.0);
        assert_eq!(lines.len(), 1);
        assert!(
            (lines[0].centroid[0] - 50.0).abs() < 1.0 && (lines[0].centroid[1] - 35.0).abs() < 1.0
        );
    }

    #[test]
    fn a_colour_is_lacking_only_where_none_of_it_is_near() {
        let img = picture();
        let orange = colour_at(&img, [41.0, 31.0], 4.0).unwrap();
        assert!(is_coloured(orange));
        assert!(!is_coloured(colour_at(&img, [80.0, 60.0], 5.0).unwrap()));
        // The disc's rim is at x = 48: 3 px from x = 51, 6 px from x = 54.
        assert!(!lacks(&img, [51.0, 30.0], orange, 3.5));
        assert!(lacks(&img, [54.0, 30.0], orange, 3.5));
        assert!(lacks(&img, [80.0, 60.0], orange, 3.5));
    }

    /// A red ring (an ellipse band, radii 22 × 12 to 26 × 16) around (50, 40) on the grey
    /// surface, and, when `post`, a grey post 4 px wide standing in front of it, cutting it in
    /// two.
    fn ring_picture(post: bool) -> Prepared {
        painted(|x, y| {
            let e = |a: f64, b: f64| ((x - 50.0) / a).powi(2) + ((y - 40.0) / b).powi(2);
            let on_post = post && (x - 60.0).abs() <= 2.0;
            (e(22.0, 12.0) > 1.0 && e(26.0, 16.0) <= 1.0 && !on_post).then_some([200, 25, 25])
        })
    }

    #[test]
    fn a_ring_around_a_loops_centre_is_found_with_its_hole_and_its_centroid_in_it() {
        for post in [false, true] {
            let img = ring_picture(post);
            let (colour, r, hole) = ring_around(&img, [51.0, 41.0], 40.0, 80.0)
                .unwrap_or_else(|| panic!("the ring (post {post})"));
            assert!(is_coloured(colour));
            // (its pieces are one ring: the post takes 4 px of each side's band)
            assert!(
                (r.centroid[0] - 50.0).abs() < 1.0 && (r.centroid[1] - 40.0).abs() < 0.5,
                "post {post}: {r:?}"
            );
            // The hole's least radius is the inner ellipse's short one.
            assert!((hole - 12.0).abs() <= 1.0, "post {post}: hole {hole}");
            // In another picture of it, the ring is found by its colour around its hole.
            let (again, _) = ring_of(&img, [49.0, 39.0], colour, 30.0, 80.0, RING_MET / 2)
                .expect("the ring again");
            assert!((again.centroid[0] - r.centroid[0]).abs() < 0.5, "{again:?}");
        }
    }

    #[test]
    fn a_solid_thing_a_surface_and_a_place_beside_a_ring_are_no_ring() {
        // The orange disc: its centre shows its own colour.
        assert!(ring_around(&picture(), [40.0, 30.0], 20.0, 40.0).is_none());
        // A grey thing on orange wood: what is around it runs on beyond the limit.
        let on_wood = painted(|x, y| {
            ((x - 50.0).powi(2) + (y - 40.0).powi(2) > 100.0).then_some([190, 110, 40])
        });
        assert!(ring_around(&on_wood, [50.0, 40.0], 30.0, 60.0).is_none());
        // A place off the ring, outside it: most rays meet nothing of it.
        assert!(ring_around(&ring_picture(false), [88.0, 40.0], 40.0, 80.0).is_none());
    }

    /// The region of `pixels`, as a grown region would be.
    fn region(pixels: impl Iterator<Item = (i64, i64)>) -> Region {
        let pixels: Vec<(i64, i64)> = pixels.collect();
        region_of(&pixels)
    }

    #[test]
    fn a_regions_uprightness_is_its_spread_along_the_vertical_over_its_spread_across() {
        // n pixels in a row spread with variance (n² − 1)/12; with a pixel's own width, n²/12:
        // a block 12 wide and 30 tall is 2.5 times as long along the vertical, exactly.
        let block = region((0..12).flat_map(|x| (0..30).map(move |y| (x + 7, y + 3))));
        let up = block.uprightness([0.0, -1.0]).expect("upright");
        assert!((up - 2.5).abs() < 1e-9, "{up}");
        // Seen along the other axis it is as much shorter; which way the vertical points is
        // all that matters, not its sign or length.
        let across = block.uprightness([3.0, 0.0]).expect("across");
        assert!((across - 0.4).abs() < 1e-9, "{across}");
        // A disc's spread is a quarter of its radius squared every way: a round thing seen
        // from above is neither.
        let disc = region(
            (-20i64..=20)
                .flat_map(|x| (-20i64..=20).map(move |y| (x, y)))
                .filter(|(x, y)| x * x + y * y <= 400),
        );
        let slanted = disc.uprightness([1.0, 1.0]).expect("slanted");
        assert!((slanted - 1.0).abs() < 0.01, "{slanted}");
        assert!(disc.uprightness([0.0, 0.0]).is_none());
    }

    #[test]
    fn a_cup_and_a_plate_stand_otherwise_and_a_cube_from_two_sides_does_not() {
        // A cup seen from 45° above (1.6) and a plate (0.6); a cup partly hidden (1.25) and a
        // plate seen from nearer its axis (0.7).
        assert!(stand_otherwise(1.6, 0.6) && stand_otherwise(0.6, 1.6));
        assert!(stand_otherwise(1.25, 0.69));
        // A cube from two sides (0.95 and 1.35); two cups; a plate and a disc seen nearly from
        // above (0.6 and 1.05: less than the factor apart).
        assert!(!stand_otherwise(0.95, 1.35));
        assert!(!stand_otherwise(1.2, 1.6));
        assert!(!stand_otherwise(0.6, 1.05));
    }
}
