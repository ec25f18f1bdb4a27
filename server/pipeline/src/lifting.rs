//! The lifting stage (DESIGN §2): the views' 2D trajectories, paired step by step, lifted to a
//! Gaussian per step in the world frame by ray casting under Gaussian pixel noise
//! ([`crossinstruct_core::lift`], at the Cramér–Rao bound). Also how a single keypoint's pixels
//! become a 3D position, which pointing and drawing use.

use crossinstruct_core::lift::{LiftOptions, Lifter, Observation, lift_track};
use crossinstruct_core::plan::PointedPixel;
use crossinstruct_core::trajectory::{Correspondence, correspond};
use nalgebra::Point2;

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
/// noise.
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
    let mean = [p.mean.x, p.mean.y, p.mean.z];
    let consistent = p.reprojection_error_px <= 3.0 * sigma + 4.0
        && ctx
            .input
            .scene
            .workspace
            .as_ref()
            .is_none_or(|w| w.contains(mean, WORKSPACE_MARGIN));
    let cov = [0, 1, 2].map(|i| [0, 1, 2].map(|j| p.cov[(i, j)]));
    consistent.then_some((mean, cov))
}
