//! A reviewer's correction of a plan, as `POST /api/jobs/{id}/revisions` takes it and the job
//! page sends it: one type for the server (which applies it) and the frontend (which builds it).

use serde::{Deserialize, Serialize};

/// One correction. Pixels are in the view image's pixel frame (DESIGN §3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Edit {
    /// Moves keypoint `keypoint`'s pixel in `view` to `uv` (it becomes visible there if it was
    /// not); its 3D position is lifted again, and the trajectory of that view near the old pixel
    /// follows it.
    Keypoint {
        keypoint: usize,
        view: usize,
        uv: [f64; 2],
    },
    /// Moves step `step` of `view`'s 2D trajectory to `uv`; the `spread` steps on either side
    /// follow with a raised-cosine falloff.
    TrajectoryPoint {
        view: usize,
        step: usize,
        uv: [f64; 2],
        #[serde(default)]
        spread: usize,
    },
    /// Sets the gripper (0 open, 1 closed) on steps `from_step..=to_step`.
    Gripper {
        from_step: usize,
        to_step: usize,
        gripper: f64,
    },
}
