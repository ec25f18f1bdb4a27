//! The lifting stage (DESIGN §2): the views' 2D trajectories, paired step by step, lifted to a
//! Gaussian per step in the world frame by ray casting under Gaussian pixel noise
//! ([`crossinstruct_core::lift`], at the Cramér–Rao bound). Also how a single keypoint's pixels
//! become a 3D position, which pointing and drawing use: where the hand can reach it, so never
//! far below the workspace's floor.

use crossinstruct_core::camera::Camera;
use crossinstruct_core::lift::{LiftOptions, Lifter, Observation, lift_track};
use crossinstruct_core::plan::PointedPixel;
use crossinstruct_core::trajectory::{Correspondence, correspond};
use nalgebra::{Matrix2, Point2, Point3, Vector2};

use crate::PipelineError;
use crate::backend::Context;

/// How far (metres) a lifted waypoint may lie outside the scene's workspace before the plan is
/// refused as not physically meaningful.
const WORKSPACE_MARGIN: f64 = 0.05;

/// One lifted step: mean, covariance (row-major, m²), reprojection error (px).
pub type LiftedStep = ([f64; 3], [[f64; 3]; 3], f64);

/// Pairs the views' trajectories step by step and lifts each step to a Gaussian; refuses steps
/// that cannot be lifted or land well outside the workspace.
pub fn lift_trajectories(
    ctx: &Context<'_>,
    trajectories: &[Vec<[f64; 2]>],
    h: usize,
) -> Result<Vec<LiftedStep>, PipelineError> {
    let tracks = correspond(&ctx.cameras, trajectories, h, Correspondence::Index);
    let sigma = ctx.input.options.pixel_sigma;
    let obs: Vec<Vec<Option<Observation>>> = tracks
        .iter()
        .map(|step| {
            step.iter()
                .map(|p| Some(Observation::isotropic(Point2::new(p[0], p[1]), sigma)))
                .collect()
        })
        .collect();
    let lifted = lift_track(&ctx.cameras, &obs, &LiftOptions::default());
    let mut out = Vec::with_capacity(h);
    for (t, r) in lifted.into_iter().enumerate() {
        let p = r.map_err(|e| {
            PipelineError::Permanent(format!(
                "step {t} of the drawn trajectories cannot be lifted: {e}"
            ))
        })?;
        let mean = [p.mean.x, p.mean.y, p.mean.z];
        if let Some(ws) = &ctx.input.scene.workspace
            && !ws.contains(mean, WORKSPACE_MARGIN)
        {
            return Err(PipelineError::Permanent(format!(
                "step {t} lifts to ({:.3}, {:.3}, {:.3}) m, more than {WORKSPACE_MARGIN} m outside the workspace {:?}–{:?}: the drawn trajectories do not agree between views",
                mean[0], mean[1], mean[2], ws.min, ws.max
            )));
        }
        let mut cov = [[0.0; 3]; 3];
        for (i, row) in cov.iter_mut().enumerate() {
            for (j, c) in row.iter_mut().enumerate() {
                *c = p.cov[(i, j)];
            }
        }
        out.push((mean, cov, p.reprojection_error_px));
    }
    Ok(out)
}

/// Lifts one keypoint's pixels (two or more views). Only a consistent lift counts: pixels far
/// from each other's epipolar lines, or a point well outside the workspace, mean the views
/// found different things.
pub fn lift_pixels(ctx: &Context<'_>, pixels: &[Option<PointedPixel>]) -> Option<[f64; 3]> {
    lift_pixels_gaussian(ctx, pixels).map(|(mean, _)| mean)
}

/// [`lift_pixels`] with the position's covariance (m², row-major) under the configured pixel
/// noise: the unconstrained lift's, also for a point put onto the floor (an upper bound there;
/// its one user, the grasp depth, is nil at the floor whatever it says).
pub fn lift_pixels_gaussian(
    ctx: &Context<'_>,
    pixels: &[Option<PointedPixel>],
) -> Option<([f64; 3], [[f64; 3]; 3])> {
    let sigma = ctx.input.options.pixel_sigma.max(1e-3);
    let obs: Vec<Option<Observation>> = pixels
        .iter()
        .map(|p| p.map(|p| Observation::isotropic(Point2::new(p.uv[0], p.uv[1]), sigma)))
        .collect();
    if obs.iter().flatten().count() < 2 || obs.len() != ctx.cameras.len() {
        return None;
    }
    let p = Lifter::new()
        .lift(&ctx.cameras, &obs, &LiftOptions::default(), 0)
        .ok()?;
    let mut mean = [p.mean.x, p.mean.y, p.mean.z];
    let mut error_px = p.reprojection_error_px;
    // A keypoint is a place for the hand to reach, which it cannot below the workspace's floor.
    // Rays meeting far below it — further than the pixels' noise explains, three standard
    // deviations of the point's height — found two different points (a thin line's end, seen
    // nearly along the line in one view and matched a little along it), and put the point off
    // to the side as well; the likeliest place the hand can reach is on the floor, where the
    // projections come nearest the pixels. (A point a hair below the floor is where it is: a
    // marker on a table the hand's reach stops a millimetre above.)
    if let Some(floor) = ctx.input.scene.workspace.as_ref().map(|w| w.min[2])
        && mean[2] < floor - 3.0 * p.cov[(2, 2)].max(0.0).sqrt()
    {
        (mean, error_px) = on_floor(&ctx.cameras, pixels, floor, [mean[0], mean[1]])?;
    }
    let consistent = error_px <= 3.0 * sigma + 4.0
        && ctx
            .input
            .scene
            .workspace
            .as_ref()
            .is_none_or(|w| w.contains(mean, WORKSPACE_MARGIN));
    let cov = [0, 1, 2].map(|i| [0, 1, 2].map(|j| p.cov[(i, j)]));
    consistent.then_some((mean, cov))
}

/// The point at height `z` whose projections come nearest `pixels` (least squares, by
/// Gauss–Newton from `start`), and its RMS reprojection error (px).
fn on_floor(
    cameras: &[Camera],
    pixels: &[Option<PointedPixel>],
    z: f64,
    start: [f64; 2],
) -> Option<([f64; 3], f64)> {
    let residuals = |xy: &Vector2<f64>| -> Option<Vec<(Vector2<f64>, Matrix2<f64>)>> {
        cameras
            .iter()
            .zip(pixels)
            .filter_map(|(camera, p)| p.map(|p| (camera, p)))
            .map(|(camera, p)| {
                let (q, j) = camera.project_with_jacobian(&Point3::new(xy.x, xy.y, z))?;
                Some((
                    Vector2::new(p.uv[0] - q.x, p.uv[1] - q.y),
                    j.fixed_columns::<2>(0).into_owned(),
                ))
            })
            .collect()
    };
    let mut xy = Vector2::new(start[0], start[1]);
    for _ in 0..20 {
        let (mut jtj, mut jtr) = (Matrix2::zeros(), Vector2::zeros());
        for (r, j) in residuals(&xy)? {
            jtj += j.transpose() * j;
            jtr += j.transpose() * r;
        }
        let step = jtj.try_inverse()? * jtr;
        xy += step;
        if step.norm() < 1e-9 {
            break;
        }
    }
    let r = residuals(&xy)?;
    let rms = (r.iter().map(|(r, _)| r.norm_squared()).sum::<f64>() / r.len().max(1) as f64).sqrt();
    Some(([xy.x, xy.y, z], rms))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn cameras() -> Vec<Camera> {
        let at = |x: f64, y: f64| {
            Camera::look_at(
                640,
                480,
                560.0,
                Point3::new(x, y, 0.8),
                Point3::new(0.0, 0.6, 0.0),
                Vector3::z(),
            )
            .expect("a camera")
        };
        vec![at(-0.6, -0.2), at(0.7, 0.0)]
    }

    fn seen(cameras: &[Camera], p: Point3<f64>, nudge: [f64; 2]) -> Vec<Option<PointedPixel>> {
        cameras
            .iter()
            .enumerate()
            .map(|(v, c)| {
                let q = c.project(&p).expect("in front");
                let d = if v == 0 { nudge } else { [0.0, 0.0] };
                Some(PointedPixel {
                    uv: [q.x + d[0], q.y + d[1]],
                    confidence: 1.0,
                })
            })
            .collect()
    }

    /// The exact pixels of a point on the floor give that point back from a start 5 cm away,
    /// with no reprojection error.
    #[test]
    fn on_floor_finds_the_floor_point_the_pixels_show() {
        let cameras = cameras();
        let truth = Point3::new(0.12, 0.55, 0.0);
        let (p, rms) = on_floor(
            &cameras,
            &seen(&cameras, truth, [0.0, 0.0]),
            0.0,
            [0.17, 0.6],
        )
        .expect("solved");
        assert!((Point3::from(p) - truth).norm() < 1e-9, "{p:?}");
        assert!(rms < 1e-6, "{rms}");
    }

    /// Pixels a few pixels apart in one view move the point on the floor by about the distance
    /// those pixels span on the floor there, not by the metres a ray meeting below the floor
    /// would: its error is no more than the nudge's footprint (pixels × depth / focal length).
    #[test]
    fn on_floor_stays_near_the_point_when_one_view_is_a_little_off() {
        let cameras = cameras();
        let truth = Point3::new(0.0, 0.6, 0.0);
        let nudge = [4.0, 3.0];
        let (p, _) =
            on_floor(&cameras, &seen(&cameras, truth, nudge), 0.0, [0.0, 0.6]).expect("solved");
        let depth = cameras[0].point_in_camera(&truth).z;
        let footprint = nudge[0].hypot(nudge[1]) * depth / 560.0;
        // A ray that grazes the floor at 45° or so spreads a pixel over up to √2 times that.
        assert!(
            (Point3::from(p) - truth).norm() <= 2.0 * footprint,
            "{p:?} is {} m off, footprint {footprint} m",
            (Point3::from(p) - truth).norm()
        );
        assert_eq!(p[2], 0.0);
    }
}
