//! The job page's reducer, event by event: what each does to the state and what it answers.

use crossinstruct_core::plan::{Keypoint, Plan, PointedPixel};
use crossinstruct_core::trajectory::Waypoint;

use super::*;
use crate::review::MAX_EDITS;

fn plan() -> Plan {
    let waypoint = |g: f64| Waypoint {
        t: 0,
        mean: [0.0; 3],
        cov: [[0.0; 3]; 3],
        orientation: [0.0, 0.0, 0.0, 1.0],
        gripper: g,
    };
    Plan {
        horizon: 4,
        keypoints: vec![Keypoint {
            label: "red block".into(),
            metadata: Default::default(),
            pixels: vec![Some(PointedPixel {
                uv: [100.0, 50.0],
                confidence: 0.9,
            })],
            position: None,
        }],
        trajectories_2d: vec![vec![
            [10.0, 10.0],
            [60.0, 40.0],
            [120.0, 80.0],
            [200.0, 120.0],
        ]],
        waypoints: vec![waypoint(0.0), waypoint(1.0), waypoint(1.0), waypoint(0.0)],
        ..Plan::default()
    }
}

fn summary(revision: u32, status: &str) -> RevisionSummary {
    RevisionSummary {
        revision,
        parent: None,
        author: None,
        comment: None,
        edits: vec![],
        status: status.into(),
        created_at: String::new(),
        latest_review: None,
    }
}

fn revision(n: u32, status: &str) -> Revision {
    Revision {
        summary: summary(n, status),
        plan: plan(),
    }
}

fn job(status: &str) -> Job {
    serde_json::from_value(serde_json::json!({"id": "j1", "status": status})).expect("a job")
}

/// A page showing revision 1 (pending) of job j1, in edit mode.
fn editing() -> JobPageModel {
    let mut m = JobPageModel::default();
    m.apply(Event::Opened {
        job_id: "j1".into(),
    });
    m.apply(Event::RevisionRead(revision(1, "pending")));
    assert_eq!(m.apply(Event::EditingToggled), Outcome::Changed);
    assert!(m.editing());
    m
}

/// One image pixel per CSS pixel.
const FIT: Fit = Fit {
    scale: 1.0,
    image_width: 640.0,
    image_height: 480.0,
};

fn down(at: [f64; 2]) -> Event {
    Event::PointerDown(Pointer {
        view: 0,
        id: 7,
        at,
        fit: FIT,
        spread: 0,
    })
}

fn moved(id: i32, at: [f64; 2]) -> Event {
    Event::PointerMoved(Pointer {
        view: 0,
        id,
        at,
        fit: FIT,
        spread: 2,
    })
}

#[test]
fn opening_starts_afresh_and_leaving_makes_older_loads_stale() {
    let mut m = editing();
    let generation = m.generation();
    m.apply(Event::GripperSet {
        from: "1".into(),
        to: "2".into(),
        closed: true,
    });
    assert!(m.has_pending_edits());
    m.apply(Event::Left);
    assert!(!m.has_pending_edits(), "leaving drops unsaved edits");
    assert!(!m.is_current(generation) && m.is_current(generation + 1));
    m.apply(Event::Opened {
        job_id: "j2".into(),
    });
    assert_eq!(m.job_id(), "j2");
    assert!(m.plan().is_none() && m.revisions().is_empty() && !m.editing());
    assert_eq!(
        m.generation(),
        generation + 1,
        "opening keeps the generation"
    );
}

#[test]
fn stream_events_change_the_job_field_by_field() {
    let mut m = JobPageModel::default();
    let progress = |stage: &str| Event::Progress {
        event: JobEvent {
            stage: Some(stage.into()),
            progress: Some(0.5),
            ..JobEvent::default()
        },
        status: false,
    };
    assert_eq!(
        m.apply(progress("pointing")),
        Outcome::Unchanged,
        "no job yet"
    );
    let mut queued = job("running");
    queued.error = Some("timeout".into());
    m.apply(Event::JobRead(queued));
    assert_eq!(m.apply(progress("pointing")), Outcome::Changed);
    let j = m.job().expect("the job");
    assert_eq!((j.stage.as_deref(), j.progress), (Some("pointing"), 0.5));
    assert_eq!(
        j.error.as_deref(),
        Some("timeout"),
        "progress keeps the error"
    );
    m.apply(Event::Progress {
        event: JobEvent {
            status: Some("succeeded".into()),
            ..JobEvent::default()
        },
        status: true,
    });
    let j = m.job().expect("the job");
    assert!(
        j.is_finished() && j.error.is_none(),
        "a status event says the error"
    );
    assert_eq!(j.stage.as_deref(), Some("pointing"));
}

#[test]
fn view_sizes_come_from_the_images_or_else_the_cameras() {
    let view = serde_json::json!({
        "image_id": "i",
        "camera": {"width": 64, "height": 48, "fx": 50.0, "fy": 50.0, "cx": 32.0, "cy": 24.0,
                   "world_from_camera": [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0],
                                         [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]},
    });
    let scene: Scene = serde_json::from_value(serde_json::json!({
        "id": "s", "name": "s", "views": [view.clone(), view.clone(), view],
    }))
    .expect("a scene");
    let mut m = JobPageModel::default();
    m.apply(Event::SceneRead {
        scene,
        image_sizes: vec![Some((640, 480)), Some((0, 0))],
    });
    assert!(m.scene().is_some());
    assert_eq!(m.fit(0, 320.0, 240.0).scale, 0.5);
    assert_eq!(
        m.fit(1, 64.0, 48.0).scale,
        1.0,
        "an empty image: the camera's size"
    );
    assert_eq!(
        m.fit(2, 128.0, 96.0).scale,
        2.0,
        "no image: the camera's size"
    );
    assert_eq!(
        m.fit(3, 10.0, 10.0).scale,
        1.0,
        "an unknown view: the canvas's own"
    );
}

#[test]
fn revisions_are_kept_newest_first_and_the_one_on_screen_stays_fresh() {
    let mut m = JobPageModel::default();
    assert_eq!(
        m.apply(Event::RevisionRead(revision(2, "pending"))),
        Outcome::Shown { frame_3d: true }
    );
    m.apply(Event::RevisionsListed(vec![
        summary(1, "pending"),
        summary(3, "pending"),
        summary(2, "approved"),
    ]));
    let order: Vec<u32> = m.revisions().iter().map(|r| r.revision).collect();
    assert_eq!(order, [3, 2, 1]);
    assert_eq!(m.latest_revision(), Some(3));
    assert!(
        m.shown().expect("shown").is_approved(),
        "refreshed from the list"
    );
    // Opening another keeps the 3D camera where the reviewer put it.
    assert_eq!(
        m.apply(Event::RevisionRead(revision(4, "pending"))),
        Outcome::Shown { frame_3d: false }
    );
    assert_eq!(
        m.latest_revision(),
        Some(4),
        "a new revision joins the list"
    );
}

#[test]
fn showing_a_revision_clamps_the_step_and_drops_what_belonged_to_the_last_one() {
    let mut m = editing();
    m.apply(Event::StepChosen(9));
    m.apply(Event::ExportAnyway(true));
    m.apply(Event::GripperSet {
        from: "1".into(),
        to: "1".into(),
        closed: true,
    });
    m.apply(Event::RevisionRead(revision(2, "pending")));
    assert_eq!(m.step(), 3);
    assert!(!m.has_pending_edits() && !m.export().allow_unapproved);
    assert!(
        m.editing(),
        "a revision that is not approved stays editable"
    );
    m.apply(Event::RevisionRead(revision(3, "approved")));
    assert!(!m.editing(), "an approved revision cannot be edited");
    assert_eq!(m.apply(Event::EditingToggled), Outcome::Changed);
    assert!(!m.editing(), "nor can editing start on it");
}

#[test]
fn the_page_asks_before_pending_edits_go() {
    let mut m = editing();
    assert_eq!(m.confirm_stop_editing(), None);
    assert_eq!(m.confirm_switch(2), None);
    assert_eq!(m.confirm_approve("approve", 1), None);
    m.apply(Event::GripperSet {
        from: "1".into(),
        to: "2".into(),
        closed: false,
    });
    assert_eq!(
        m.confirm_stop_editing().as_deref(),
        Some("Stop editing and discard 1 unsaved edit(s)?")
    );
    assert_eq!(
        m.confirm_switch(2).as_deref(),
        Some("Discard your 1 unsaved edit(s) and show revision 2?")
    );
    assert!(
        m.confirm_approve("approve", 1)
            .is_some_and(|q| q.contains("revision 1"))
    );
    assert_eq!(
        m.confirm_approve("reject", 1),
        None,
        "a rejection keeps them"
    );
}

#[test]
fn gripper_edits_are_checked_against_the_plan() {
    let mut m = editing();
    let set = |from: &str, to: &str| Event::GripperSet {
        from: from.into(),
        to: to.into(),
        closed: true,
    };
    assert!(matches!(m.apply(set("1", "9")), Outcome::Refused(w) if w.contains("1 to 4")));
    assert!(!m.has_pending_edits());
    assert_eq!(m.apply(set("2", "3")), Outcome::Changed);
    assert_eq!(m.edits().gripper(m.plan().expect("plan"), 2), Some(1.0));
    m.apply(Event::EditRemoved(0));
    assert!(!m.has_pending_edits());
    m.apply(set("2", "3"));
    m.apply(Event::EditsDiscarded);
    assert!(!m.has_pending_edits());
}

#[test]
fn dragging_a_marker_edits_it_and_a_click_or_a_cancel_changes_nothing() {
    let mut m = editing();
    // Hovering shows what a press would grab.
    assert_eq!(m.apply(moved(7, [101.0, 51.0])), Outcome::Hover(true));
    assert_eq!(m.apply(moved(7, [400.0, 400.0])), Outcome::Hover(false));
    // A press on the keypoint grabs it; a move within the click slop does nothing yet.
    assert_eq!(m.apply(down([101.0, 51.0])), Outcome::Changed);
    let drag = m.drag().expect("a drag");
    assert_eq!(
        (drag.target, drag.origin),
        (Target::Keypoint(0), [100.0, 50.0])
    );
    assert_eq!(m.apply(moved(7, [102.0, 52.0])), Outcome::Unchanged);
    assert_eq!(
        m.apply(moved(8, [150.0, 90.0])),
        Outcome::Hover(false),
        "another pointer"
    );
    // Past it, the marker follows the pointer's motion.
    assert_eq!(m.apply(moved(7, [121.0, 61.0])), Outcome::Changed);
    assert_eq!(
        m.edits().list(),
        [Edit::Keypoint {
            keypoint: 0,
            view: 0,
            uv: [120.0, 60.0]
        }]
    );
    assert_eq!(
        m.apply(Event::PointerUp {
            pointer: 8,
            cancelled: false
        }),
        Outcome::Unchanged
    );
    m.apply(Event::PointerUp {
        pointer: 7,
        cancelled: false,
    });
    assert!(
        m.drag().is_none() && m.edits().len() == 1,
        "the drag's edit stays"
    );

    // A click on a trajectory step leaves the edits as they were.
    m.apply(down([60.0, 40.0]));
    assert_eq!(m.drag().map(|d| d.target), Some(Target::Step(1)));
    m.apply(Event::PointerUp {
        pointer: 7,
        cancelled: false,
    });
    assert_eq!(m.edits().len(), 1);
    // So does a drag the browser cancels, however far it went.
    m.apply(down([60.0, 40.0]));
    m.apply(moved(7, [90.0, 90.0]));
    assert_eq!(
        m.edits().list()[1],
        Edit::TrajectoryPoint {
            view: 0,
            step: 1,
            uv: [90.0, 90.0],
            spread: 2
        }
    );
    m.apply(Event::PointerUp {
        pointer: 7,
        cancelled: true,
    });
    assert_eq!(m.edits().len(), 1);
}

#[test]
fn nothing_is_grabbed_outside_edit_mode_or_beyond_the_edit_limit() {
    let mut m = JobPageModel::default();
    m.apply(Event::RevisionRead(revision(1, "pending")));
    assert_eq!(m.apply(down([101.0, 51.0])), Outcome::Unchanged);
    assert_eq!(m.apply(moved(7, [101.0, 51.0])), Outcome::Unchanged);
    assert!(m.drag().is_none());

    let mut m = editing();
    assert_eq!(
        m.apply(down([400.0, 400.0])),
        Outcome::Unchanged,
        "nothing there"
    );
    for _ in 0..MAX_EDITS {
        m.apply(Event::GripperSet {
            from: "1".into(),
            to: "1".into(),
            closed: true,
        });
    }
    assert!(matches!(m.apply(down([101.0, 51.0])), Outcome::Refused(w) if w.contains("100")));
    assert!(m.drag().is_none());
}

#[test]
fn an_approval_ends_editing_and_a_rejection_does_not() {
    let mut m = editing();
    m.apply(Event::GripperSet {
        from: "1".into(),
        to: "1".into(),
        closed: true,
    });
    m.apply(Event::RevisionsListed(vec![summary(1, "rejected")]));
    m.apply(Event::ReviewRecorded);
    assert!(m.editing() && m.has_pending_edits());
    m.apply(Event::RevisionsListed(vec![summary(1, "approved")]));
    m.apply(Event::ReviewRecorded);
    assert!(!m.editing() && !m.has_pending_edits());
}

#[test]
fn reviews_are_kept_newest_first_and_export_options_follow_the_form() {
    let mut m = JobPageModel::default();
    let review = |id: &str, at: &str| Review {
        id: id.into(),
        created_at: at.into(),
        ..Review::default()
    };
    m.apply(Event::ReviewsListed(vec![
        review("a", "2025-01-01T00:00:00Z"),
        review("b", "2025-01-02T00:00:00Z"),
    ]));
    let ids: Vec<&str> = m.reviews().iter().map(|r| r.id.as_str()).collect();
    assert_eq!(ids, ["b", "a"]);
    m.apply(Event::ExportCorrelated(true));
    m.apply(Event::ExportSamples(" 250 ".into()));
    assert_eq!((m.export().samples, m.export().correlated), (250, true));
    assert_eq!(m.samples_error(), None);
    m.apply(Event::ExportSamples("many".into()));
    assert_eq!(m.export().samples, 250, "the last good count stays");
    assert!(m.samples_error().is_some());
}
