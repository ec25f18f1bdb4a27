//! The orienting stage (DESIGN §2): an orientation and a gripper value for every step of the
//! lifted path. The OpenAI reasoner chooses keyframes ([`crate::openai`]); the built-in one
//! keeps the hand pointing down, takes the gripper from the drawing's events, and turns the
//! fingers' closing axis across a push or slide, so the fingers' flat faces meet what they
//! push square on.

use crossinstruct_core::domain::Quaternion;
use crossinstruct_core::trajectory::orientation_from_axes;
use nalgebra::Vector3;

use crate::backend::{OrientInput, OrientingOut};

/// The built-in orientation and gripper for every step.
pub fn builtin(input: &OrientInput<'_>) -> (OrientingOut, Quaternion) {
    let h = input.means.len();
    let motion = input.drawing.motion.as_ref();
    let gripper = motion
        .map(|m| m.gripper.clone())
        .filter(|g| g.len() == h)
        .unwrap_or_else(|| vec![0.0; h]);
    let along = motion
        .and_then(|m| m.push_direction)
        .map(|d| Vector3::new(d[0], d[1], d[2]))
        .unwrap_or_else(Vector3::x);
    let q = orientation_from_axes(-Vector3::z(), along);
    (
        OrientingOut {
            orientations: vec![q; h],
            gripper,
        },
        q,
    )
}
