//! Reviewer corrections of a plan: move a keypoint or a 2D trajectory point in one view, or
//! change the gripper over a span of steps. Applying edits never touches the parent plan; it
//! returns a new plan in which every step whose pixels moved is lifted again, through the same
//! optimal lifter (and pixel σ) the pipeline used, so the distribution stays honest.

use std::collections::BTreeSet;

use crossinstruct_core::camera::Camera;
pub use crossinstruct_core::edit::Edit;
use crossinstruct_core::lift::{LiftOptions, Observation, lift_point};
use crossinstruct_core::plan::{Plan, PointedPixel, Stage, TranscriptEntry};
use nalgebra::Point2;

/// How far (pixels) a moved keypoint pulls the trajectory of its view with it: trajectory points
/// at distance d from the keypoint's old pixel move by exp(-d²/2r²) of its displacement.
pub const KEYPOINT_PULL_RADIUS_PX: f64 = 20.0;

/// Displacements smaller than this fraction are not worth re-lifting a step for.
const NEGLIGIBLE_WEIGHT: f64 = 0.01;

pub const MAX_EDITS: usize = 100;

/// Why a set of edits cannot be applied; `field` is the JSON path of the edit at fault.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{detail}")]
pub struct EditError {
    pub field: String,
    pub detail: String,
}

fn fail(field: String, detail: impl Into<String>) -> EditError {
    EditError {
        field,
        detail: detail.into(),
    }
}

fn check_view(cameras: &[Camera], view: usize, field: &str) -> Result<(), EditError> {
    if view >= cameras.len() {
        return Err(fail(
            format!("{field}.view"),
            format!(
                "view {view} does not exist; the scene has views 0..{}",
                cameras.len().saturating_sub(1)
            ),
        ));
    }
    Ok(())
}

fn check_pixel(camera: &Camera, uv: [f64; 2], field: &str) -> Result<(), EditError> {
    let inside = uv.iter().all(|c| c.is_finite())
        && (0.0..=camera.width as f64).contains(&uv[0])
        && (0.0..=camera.height as f64).contains(&uv[1]);
    if !inside {
        return Err(fail(
            format!("{field}.uv"),
            format!(
                "pixel ({}, {}) is outside the {}×{} image",
                uv[0], uv[1], camera.width, camera.height
            ),
        ));
    }
    Ok(())
}

fn check_step(plan: &Plan, step: usize, field: String) -> Result<(), EditError> {
    if step >= plan.waypoints.len() {
        return Err(fail(
            field,
            format!(
                "step {step} does not exist; the plan has steps 0..{}",
                plan.waypoints.len().saturating_sub(1)
            ),
        ));
    }
    Ok(())
}

/// Applies `edits` in order to a copy of `parent`, re-lifting every step and keypoint whose
/// pixels moved. `cameras` are the job's views, `pixel_sigma` its lifting σ.
pub fn apply_edits(
    parent: &Plan,
    cameras: &[Camera],
    pixel_sigma: f64,
    edits: &[Edit],
) -> Result<Plan, EditError> {
    if edits.is_empty() || edits.len() > MAX_EDITS {
        return Err(fail(
            "edits".into(),
            format!("give 1 to {MAX_EDITS} edits, got {}", edits.len()),
        ));
    }
    if parent.trajectories_2d.len() != cameras.len() {
        return Err(fail(
            "edits".into(),
            format!(
                "the plan has {} view trajectories but the scene {} cameras",
                parent.trajectories_2d.len(),
                cameras.len()
            ),
        ));
    }
    let mut plan = parent.clone();
    let mut moved_steps = BTreeSet::new();
    let mut moved_keypoints = BTreeSet::new();
    for (i, edit) in edits.iter().enumerate() {
        let field = format!("edits[{i}]");
        match *edit {
            Edit::Keypoint { keypoint, view, uv } => {
                check_view(cameras, view, &field)?;
                check_pixel(&cameras[view], uv, &field)?;
                let n = plan.keypoints.len();
                let kp = plan.keypoints.get_mut(keypoint).ok_or_else(|| {
                    fail(
                        format!("{field}.keypoint"),
                        format!("keypoint {keypoint} does not exist; the plan has {n}"),
                    )
                })?;
                kp.pixels.resize(cameras.len(), None);
                let old = kp.pixels[view].map(|p| p.uv);
                kp.pixels[view] = Some(PointedPixel {
                    uv,
                    // Placed by a person looking at the image.
                    confidence: 1.0,
                });
                moved_keypoints.insert(keypoint);
                if let Some(old) = old {
                    let delta = [uv[0] - old[0], uv[1] - old[1]];
                    let r2 = KEYPOINT_PULL_RADIUS_PX * KEYPOINT_PULL_RADIUS_PX;
                    for (t, p) in plan.trajectories_2d[view].iter_mut().enumerate() {
                        let d2 = (p[0] - old[0]).powi(2) + (p[1] - old[1]).powi(2);
                        let w = (-d2 / (2.0 * r2)).exp();
                        if w >= NEGLIGIBLE_WEIGHT {
                            p[0] += w * delta[0];
                            p[1] += w * delta[1];
                            moved_steps.insert(t);
                        }
                    }
                }
            }
            Edit::TrajectoryPoint {
                view,
                step,
                uv,
                spread,
            } => {
                check_view(cameras, view, &field)?;
                check_pixel(&cameras[view], uv, &field)?;
                check_step(&plan, step, format!("{field}.step"))?;
                let track = &mut plan.trajectories_2d[view];
                if step >= track.len() {
                    return Err(fail(
                        format!("{field}.step"),
                        format!("view {view}'s trajectory has only {} points", track.len()),
                    ));
                }
                let delta = [uv[0] - track[step][0], uv[1] - track[step][1]];
                let spread = spread.min(track.len());
                let lo = step.saturating_sub(spread);
                let hi = (step + spread).min(track.len() - 1);
                for (t, p) in track.iter_mut().enumerate().take(hi + 1).skip(lo) {
                    let k = t.abs_diff(step) as f64;
                    let w = 0.5 * (1.0 + (std::f64::consts::PI * k / (spread as f64 + 1.0)).cos());
                    p[0] += w * delta[0];
                    p[1] += w * delta[1];
                    moved_steps.insert(t);
                }
            }
            Edit::Gripper {
                from_step,
                to_step,
                gripper,
            } => {
                check_step(&plan, from_step, format!("{field}.from_step"))?;
                check_step(&plan, to_step, format!("{field}.to_step"))?;
                if from_step > to_step {
                    return Err(fail(
                        format!("{field}.to_step"),
                        format!("to_step {to_step} comes before from_step {from_step}"),
                    ));
                }
                if !(gripper.is_finite() && (0.0..=1.0).contains(&gripper)) {
                    return Err(fail(
                        format!("{field}.gripper"),
                        format!("gripper must be between 0 (open) and 1 (closed), got {gripper}"),
                    ));
                }
                for w in &mut plan.waypoints[from_step..=to_step] {
                    w.gripper = gripper;
                }
            }
        }
    }

    let started = std::time::Instant::now();
    let options = LiftOptions::default();
    let sigma = pixel_sigma.max(1e-3);
    let mut worst_error_px: f64 = 0.0;
    for &t in &moved_steps {
        let obs: Vec<Option<Observation>> = plan
            .trajectories_2d
            .iter()
            .map(|track| {
                track
                    .get(t)
                    .map(|p| Observation::isotropic(Point2::new(p[0], p[1]), sigma))
            })
            .collect();
        let lifted = lift_point(cameras, &obs, &options).map_err(|e| {
            fail(
                "edits".into(),
                format!("after these edits step {t} cannot be lifted: {e}"),
            )
        })?;
        worst_error_px = worst_error_px.max(lifted.reprojection_error_px);
        let w = &mut plan.waypoints[t];
        w.mean = [lifted.mean.x, lifted.mean.y, lifted.mean.z];
        for (i, row) in w.cov.iter_mut().enumerate() {
            for (j, c) in row.iter_mut().enumerate() {
                *c = lifted.cov[(i, j)];
            }
        }
    }
    for &k in &moved_keypoints {
        let kp = &mut plan.keypoints[k];
        let obs: Vec<Option<Observation>> = kp
            .pixels
            .iter()
            .map(|p| p.map(|p| Observation::isotropic(Point2::new(p.uv[0], p.uv[1]), sigma)))
            .collect();
        kp.position = lift_point(cameras, &obs, &options)
            .ok()
            .map(|p| [p.mean.x, p.mean.y, p.mean.z]);
    }
    plan.transcript.push(TranscriptEntry {
        stage: Stage::Lifting,
        backend: "core-lifter:optimal (review edit)".into(),
        request: serde_json::json!({
            "edits": edits,
            "relifted_steps": moved_steps,
            "relifted_keypoints": moved_keypoints,
            "pixel_sigma": pixel_sigma,
        }),
        response: serde_json::json!({ "max_reprojection_error_px": worst_error_px }),
        duration_ms: started.elapsed().as_secs_f64() * 1e3,
        cached: false,
    });
    Ok(plan)
}
