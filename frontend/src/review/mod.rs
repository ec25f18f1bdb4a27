//! The plan review's logic, kept out of the browser layer so it is tested natively: where a
//! view's image sits on its canvas and which marker a pointer grabs ([`markers`]), the
//! reviewer's pending edits and how they change what is drawn ([`edits`]), and the wording and
//! links of the review panel: revision labels, review history, export links ([`panel`]).
//! The job page's state that uses them is [`crate::job_page`].

pub mod edits;
pub mod markers;
pub mod panel;

pub use edits::{Edits, MAX_EDITS, describe, describe_listed, gripper_edit, steps};
pub use markers::{Fit, HIT_RADIUS_PX, Target, hit_test};
pub use panel::{
    ExportLink, ExportOptions, attachment_name, edit_blocked, encode, export_links, history,
    newest_first, parse_samples, revision_in_route, revision_label, when,
};

/// The plan the tests of these modules review: two keypoints (the second not visible in view
/// 0) and a four-step trajectory in each of two views.
#[cfg(test)]
pub(crate) fn test_plan() -> crossinstruct_core::plan::Plan {
    use crossinstruct_core::plan::{Keypoint, Plan, PointedPixel};
    use crossinstruct_core::trajectory::Waypoint;

    let kp = |label: &str, pixels: Vec<Option<[f64; 2]>>| Keypoint {
        label: label.into(),
        metadata: Default::default(),
        pixels: pixels
            .into_iter()
            .map(|p| {
                p.map(|uv| PointedPixel {
                    uv,
                    confidence: 0.9,
                })
            })
            .collect(),
        position: None,
    };
    let waypoint = |g: f64| Waypoint {
        t: 0,
        mean: [0.0; 3],
        cov: [[0.0; 3]; 3],
        orientation: [0.0, 0.0, 0.0, 1.0],
        gripper: g,
    };
    Plan {
        horizon: 4,
        keypoints: vec![
            kp("red block", vec![Some([100.0, 50.0]), Some([10.0, 10.0])]),
            kp("goal", vec![None, Some([200.0, 120.0])]),
        ],
        trajectories_2d: vec![
            vec![[100.0, 52.0], [120.0, 60.0], [140.0, 70.0], [160.0, 80.0]],
            vec![[10.0, 10.0], [60.0, 40.0], [120.0, 80.0], [200.0, 120.0]],
        ],
        waypoints: vec![waypoint(0.0), waypoint(1.0), waypoint(1.0), waypoint(0.0)],
        ..Plan::default()
    }
}
