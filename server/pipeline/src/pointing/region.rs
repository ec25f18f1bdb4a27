//! The region of a thing: the connected pixels of about one colour around a point, grown from
//! it. It places a thing by its own outline rather than by where a patch around it matched
//! best — the patch holds the table and whatever else is near, and its best match drifts with
//! them; a ball's or a target mat's own pixels do not. "About one colour" is what shading
//! leaves of a surface: the same hue and saturation (or, for greys, the same brightness) at
//! any brightness.

use super::exemplar::Prepared;

/// Hue (degrees), saturation and value.
pub type Hsv = (f64, f64, f64);

/// A grown region: its centroid (pixels of the image) and how many pixels it has.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Region {
    pub centroid: [f64; 2],
    pub area: usize,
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
    let mut pixels = Vec::new();
    let ((x0, x1), (y0, y1)) = img.disc_box(at, r);
    for y in y0..=y1 {
        for x in x0..=x1 {
            if (x as f64 - at[0]).powi(2) + (y as f64 - at[1]).powi(2) <= r * r {
                pixels.push(hsv[y * img.w + x]);
            }
        }
    }
    let seed = pixels
        .iter()
        .step_by((pixels.len() / 24).max(1))
        .max_by_key(|&&c| pixels.iter().filter(|&&p| alike(c, p)).count())?;
    let like: Vec<&Hsv> = pixels.iter().filter(|&&p| alike(*seed, p)).collect();
    let n = like.len() as f64;
    // Hues are averaged as directions.
    let (hx, hy) = like.iter().fold((0.0, 0.0), |a, c| {
        let h = c.0.to_radians();
        (a.0 + h.cos(), a.1 + h.sin())
    });
    let hue = hy.atan2(hx).to_degrees().rem_euclid(360.0);
    Some((
        hue,
        like.iter().map(|c| c.1).sum::<f64>() / n,
        like.iter().map(|c| c.2).sum::<f64>() / n,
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
    match grow_from(img, seed, colour, reach, limit, allowed) {
        Grown::Region(r) => Some(r),
        Grown::NoColour | Grown::Larger => None,
    }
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
    grow_from(img, seed, colour, reach, limit, &|_, _| true) == Grown::Larger
}

/// Whether `colour` is a colour, not a grey: shading changes a surface's brightness, not its
/// hue and saturation, so only a coloured surface keeps its colour in every view.
pub fn is_coloured(colour: Hsv) -> bool {
    colour.1 >= GREY && colour.2 >= DARK
}

/// Whether no pixel within `reach` of `seed` has `colour`.
pub fn lacks(img: &Prepared, seed: [f64; 2], colour: Hsv, reach: f64) -> bool {
    nearest_alike(img, seed, colour, reach, &|_, _| true).is_none()
}

/// The pixel within `reach` of `seed` nearest to it that has `colour` and is `allowed`.
fn nearest_alike(
    img: &Prepared,
    seed: [f64; 2],
    colour: Hsv,
    reach: f64,
    allowed: &dyn Fn(i64, i64) -> bool,
) -> Option<(i64, i64)> {
    let (sx, sy) = (seed[0].round() as i64, seed[1].round() as i64);
    let r = reach.ceil() as i64;
    (-r..=r)
        .flat_map(|dy| (-r..=r).map(move |dx| (dx, dy)))
        .filter(|(dx, dy)| ((dx * dx + dy * dy) as f64) <= reach * reach)
        .filter(|&(dx, dy)| {
            allowed(sx + dx, sy + dy)
                && hsv_at(img, sx + dx, sy + dy).is_some_and(|c| alike(c, colour))
        })
        .min_by_key(|(dx, dy)| dx * dx + dy * dy)
        .map(|(dx, dy)| (sx + dx, sy + dy))
}

/// The colour of pixel `(x, y)`, `None` outside the image.
fn hsv_at(img: &Prepared, x: i64, y: i64) -> Option<Hsv> {
    let (w, h) = (img.w as i64, img.h as i64);
    (x >= 0 && y >= 0 && x < w && y < h).then(|| img.hsv()[(y * w + x) as usize])
}

fn grow_from(
    img: &Prepared,
    seed: [f64; 2],
    colour: Hsv,
    reach: f64,
    limit: f64,
    allowed: &dyn Fn(i64, i64) -> bool,
) -> Grown {
    let at = |x: i64, y: i64| hsv_at(img, x, y);
    let (sx, sy) = (seed[0].round() as i64, seed[1].round() as i64);
    let Some(start) = nearest_alike(img, seed, colour, reach, allowed) else {
        return Grown::NoColour;
    };
    let mut seen = std::collections::HashSet::new();
    seen.insert(start);
    let mut stack = vec![start];
    let (mut n, mut cx, mut cy) = (0usize, 0.0, 0.0);
    while let Some((x, y)) = stack.pop() {
        if ((x - sx).pow(2) + (y - sy).pow(2)) as f64 > limit * limit {
            return Grown::Larger;
        }
        n += 1;
        cx += x as f64;
        cy += y as f64;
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
    Grown::Region(Region {
        centroid: [cx / n as f64, cy / n as f64],
        area: n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::imaging::Rgb;

    /// Grey wood-like noise with an orange disc of radius 8 at (40, 30), shaded left to right.
    fn picture() -> Prepared {
        let mut img = Rgb::new(100, 80);
        for y in 0..80 {
            for x in 0..100 {
                let i = (y * 100 + x) * 3;
                let inside = (x as f64 - 40.0).powi(2) + (y as f64 - 30.0).powi(2) <= 64.0;
                let c = if inside {
                    let shade = 0.6 + 0.4 * (x as f64 - 32.0) / 16.0;
                    [
                        (250.0 * shade) as u8,
                        (130.0 * shade) as u8,
                        (20.0 * shade) as u8,
                    ]
                } else {
                    let v = 120 + ((x * 7 + y * 13) % 11) as u8;
                    [v, v, v]
                };
                img.data[i..i + 3].copy_from_slice(&c);
            }
        }
        Prepared::new(&img, 1)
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
}
