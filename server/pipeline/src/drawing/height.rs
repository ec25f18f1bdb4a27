//! How high a found thing stands: the pointer places a thing at the middle of what the views
//! see of it, but what is let go onto it must come down onto its top (a bin's rim stands twice
//! as high as its middle).
//!
//! A view's silhouette of the thing holds all of it, so the vertical line up from the thing's
//! place stays inside the silhouette at least up to the thing's top; above the top it leaves
//! the silhouette where the line of sight passes over the thing's far edge. Each view thus
//! bounds the top from above, by more the more it looks down on a wide thing; views from
//! different sides bound it from different sides, and the least bound is the estimate.

use std::collections::HashSet;

use crossinstruct_core::camera::Camera;
use crossinstruct_core::plan::PointedPixel;
use nalgebra::Point3;

use crate::backend::Context;
use crate::pointing::exemplar::Prepared;
use crate::pointing::region;

/// Steps (metres) the vertical line is walked up in, and how far at most.
const STEP: f64 = 0.005;
const REACH: f64 = 0.5;
/// How far (pixels) a thing's region may run from where it was found: a thing in view, not
/// the table.
const REGION_LIMIT_PX: f64 = 250.0;
/// Fewest pixels a silhouette must have to say anything.
const MIN_PIXELS: usize = 20;

/// The height (world z) of the top of the thing found at `at`, seen at `pixels` (per view),
/// or `None` when no view's silhouette of it is known.
pub fn top_of(ctx: &Context<'_>, pixels: &[Option<PointedPixel>], at: [f64; 3]) -> Option<f64> {
    pixels
        .iter()
        .enumerate()
        .filter_map(|(v, p)| {
            let p = p.as_ref()?;
            silhouette_bound(&ctx.full_view(v), &ctx.cameras[v], p.uv, at)
        })
        .reduce(f64::min)
}

/// How high the vertical line up from `at` stays inside the silhouette of the thing seen at
/// `uv` in one view.
fn silhouette_bound(img: &Prepared, camera: &Camera, uv: [f64; 2], at: [f64; 3]) -> Option<f64> {
    let colour = region::colour_at(img, uv, 3.0)?;
    let pixels: HashSet<(i64, i64)> =
        region::grow_pixels(img, uv, colour, 3.0, REGION_LIMIT_PX, &|_, _| true)?
            .into_iter()
            .collect();
    if pixels.len() < MIN_PIXELS {
        return None;
    }
    let inside = |z: f64| {
        camera
            .project(&Point3::new(at[0], at[1], z))
            .is_some_and(|q| pixels.contains(&(q.x.round() as i64, q.y.round() as i64)))
    };
    if !inside(at[2]) {
        return None;
    }
    let mut z = at[2];
    while z + STEP <= at[2] + REACH && inside(z + STEP) {
        z += STEP;
    }
    Some(z)
}
