//! The plan review's logic, kept out of the browser layer so it is tested natively: where a
//! view's image sits on its canvas, which marker a pointer grabs, the reviewer's pending edits
//! and how they change what is drawn, and the wording and links of the review panel (revision
//! labels, review history, export links).

use crossinstruct_core::plan::Plan;

use crate::api::{Edit, Review, RevisionSummary};

/// The server refuses more edits than this in one revision.
pub const MAX_EDITS: usize = 100;

/// How far from a marker (in CSS pixels on screen, whatever the canvas's scale) a pointer still
/// grabs it: a fingertip's width, a little more than the 6 px keypoint marker.
pub const HIT_RADIUS_PX: f64 = 12.0;

/// How a view's image is drawn on its canvas: scaled to fit, anchored at the top-left corner.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fit {
    /// CSS pixels per image pixel.
    pub scale: f64,
    pub image_width: f64,
    pub image_height: f64,
}

impl Fit {
    /// The fit of an `image_width × image_height` image on a `canvas_width × canvas_height`
    /// (CSS pixels) canvas.
    pub fn new(canvas_width: f64, canvas_height: f64, image_width: f64, image_height: f64) -> Fit {
        let (iw, ih) = (image_width.max(1.0), image_height.max(1.0));
        let scale = (canvas_width / iw).min(canvas_height / ih);
        Fit {
            scale: if scale.is_finite() && scale > 0.0 {
                scale
            } else {
                1.0
            },
            image_width: iw,
            image_height: ih,
        }
    }

    /// A point on the canvas (CSS pixels from its top-left corner) in image pixels.
    pub fn to_image(&self, at: [f64; 2]) -> [f64; 2] {
        [at[0] / self.scale, at[1] / self.scale]
    }

    /// An image pixel on the canvas, in CSS pixels.
    pub fn to_canvas(&self, uv: [f64; 2]) -> [f64; 2] {
        [uv[0] * self.scale, uv[1] * self.scale]
    }

    /// `radius` screen pixels in image pixels.
    pub fn image_radius(&self, radius: f64) -> f64 {
        radius / self.scale
    }

    /// Where a marker at `origin` (image pixels) goes when the pointer that grabbed it at
    /// `from` moves to `to` (CSS pixels): by the pointer's motion, so a marker grabbed off its
    /// centre does not jump under the pointer. Clamped like [`Fit::clamp`].
    pub fn dragged(&self, origin: [f64; 2], from: [f64; 2], to: [f64; 2]) -> [f64; 2] {
        self.clamp([
            origin[0] + (to[0] - from[0]) / self.scale,
            origin[1] + (to[1] - from[1]) / self.scale,
        ])
    }

    /// `uv` kept on the image (the server refuses pixels outside it) and rounded to a tenth of
    /// a pixel, finer than any hand places a marker.
    pub fn clamp(&self, uv: [f64; 2]) -> [f64; 2] {
        let keep = |x: f64, max: f64| ((x.clamp(0.0, max - 1.0)) * 10.0).round() / 10.0;
        [
            keep(uv[0], self.image_width.max(1.0)),
            keep(uv[1], self.image_height.max(1.0)),
        ]
    }
}

/// What a pointer grabbed in one view.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    /// Keypoint `i`'s marker.
    Keypoint(usize),
    /// Step `t` of the view's 2D trajectory.
    Step(usize),
}

fn distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// The marker under `at` (image pixels) within `radius` (image pixels): the nearest keypoint if
/// any is in reach, else the nearest trajectory step. Keypoints win because their markers are
/// drawn on top and the trajectory usually runs right through them, so a pointer on a red
/// marker means the keypoint.
pub fn hit_test(
    keypoints: &[(usize, [f64; 2])],
    trajectory: &[[f64; 2]],
    at: [f64; 2],
    radius: f64,
) -> Option<Target> {
    let nearest = |points: &mut dyn Iterator<Item = (usize, [f64; 2])>| {
        points
            .map(|(i, p)| (i, distance(p, at)))
            .filter(|(_, d)| *d <= radius)
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(i, _)| i)
    };
    if let Some(k) = nearest(&mut keypoints.iter().copied()) {
        return Some(Target::Keypoint(k));
    }
    nearest(&mut trajectory.iter().copied().enumerate()).map(Target::Step)
}

/// The reviewer's edits not saved yet, in the order they are sent. One edit per marker: moving
/// the same keypoint (or step) again replaces its edit, so the list reads as "what changes",
/// not as a log of every drag.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Edits {
    list: Vec<Edit>,
}

impl Edits {
    pub fn list(&self) -> &[Edit] {
        &self.list
    }

    pub fn is_empty(&self) -> bool {
        self.list.is_empty()
    }

    pub fn len(&self) -> usize {
        self.list.len()
    }

    pub fn clear(&mut self) {
        self.list.clear();
    }

    pub fn remove(&mut self, i: usize) {
        if i < self.list.len() {
            self.list.remove(i);
        }
    }

    /// Adds `edit`, replacing an earlier edit of the same marker. Refused beyond
    /// [`MAX_EDITS`], with the sentence to show.
    pub fn push(&mut self, edit: Edit) -> Result<(), String> {
        let same = |e: &Edit| match (e, &edit) {
            (
                Edit::Keypoint {
                    keypoint: a,
                    view: va,
                    ..
                },
                Edit::Keypoint {
                    keypoint: b,
                    view: vb,
                    ..
                },
            ) => a == b && va == vb,
            (
                Edit::TrajectoryPoint {
                    view: va, step: a, ..
                },
                Edit::TrajectoryPoint {
                    view: vb, step: b, ..
                },
            ) => a == b && va == vb,
            _ => false,
        };
        if let Some(slot) = self.list.iter_mut().find(|e| same(e)) {
            *slot = edit;
            return Ok(());
        }
        if self.list.len() >= MAX_EDITS {
            return Err(format!(
                "A revision holds at most {MAX_EDITS} edits: save these first."
            ));
        }
        self.list.push(edit);
        Ok(())
    }

    /// Keypoint `k`'s pixel in `view` as it will be once saved: its edit's, else the plan's.
    pub fn keypoint_uv(&self, plan: &Plan, k: usize, view: usize) -> Option<[f64; 2]> {
        let edited = self.list.iter().rev().find_map(|e| match e {
            Edit::Keypoint {
                keypoint,
                view: v,
                uv,
            } if *keypoint == k && *v == view => Some(*uv),
            _ => None,
        });
        edited.or_else(|| {
            plan.keypoints
                .get(k)?
                .pixels
                .get(view)
                .copied()
                .flatten()
                .map(|p| p.uv)
        })
    }

    /// Whether keypoint `k` has an edit in `view`.
    pub fn moves_keypoint(&self, k: usize, view: usize) -> bool {
        self.list.iter().any(|e| {
            matches!(e, Edit::Keypoint { keypoint, view: v, .. } if *keypoint == k && *v == view)
        })
    }

    /// The keypoints seen in `view`, where they are drawn.
    pub fn keypoints_in(&self, plan: &Plan, view: usize) -> Vec<(usize, [f64; 2])> {
        (0..plan.keypoints.len())
            .filter_map(|k| Some((k, self.keypoint_uv(plan, k, view)?)))
            .collect()
    }

    /// `view`'s 2D trajectory with the moved steps where they were dragged. Only the dragged
    /// steps move here: how neighbours follow (falloff, re-lifting) is the server's to compute
    /// when the revision is saved, and a guess drawn now would show a plan that will not exist.
    pub fn trajectory(&self, plan: &Plan, view: usize) -> Vec<[f64; 2]> {
        let mut points = plan.trajectories_2d.get(view).cloned().unwrap_or_default();
        for e in &self.list {
            if let Edit::TrajectoryPoint {
                view: v, step, uv, ..
            } = e
                && *v == view
                && let Some(p) = points.get_mut(*step)
            {
                *p = *uv;
            }
        }
        points
    }

    /// The steps of `view` that have an edit.
    pub fn moved_steps(&self, view: usize) -> Vec<usize> {
        self.list
            .iter()
            .filter_map(|e| match e {
                Edit::TrajectoryPoint { view: v, step, .. } if *v == view => Some(*step),
                _ => None,
            })
            .collect()
    }

    /// The gripper at `step` once saved: the last gripper edit covering it, else the plan's.
    pub fn gripper(&self, plan: &Plan, step: usize) -> Option<f64> {
        let edited = self.list.iter().rev().find_map(|e| match e {
            Edit::Gripper {
                from_step,
                to_step,
                gripper,
            } if (*from_step..=*to_step).contains(&step) => Some(*gripper),
            _ => None,
        });
        edited.or_else(|| plan.waypoints.get(step).map(|w| w.gripper))
    }
}

/// The number of steps of a plan (its waypoints, or its horizon before lifting).
pub fn steps(plan: &Plan) -> usize {
    plan.waypoints.len().max(plan.horizon)
}

/// A gripper edit from the form: steps as the page shows them (1-based, like the time slider),
/// sent 0-based.
pub fn gripper_edit(from: &str, to: &str, closed: bool, steps: usize) -> Result<Edit, String> {
    let parse = |s: &str, what: &str| {
        s.trim()
            .parse::<usize>()
            .ok()
            .filter(|n| (1..=steps).contains(n))
            .ok_or_else(|| format!("The {what} step must be a number from 1 to {steps}."))
    };
    let (a, b) = (parse(from, "first")?, parse(to, "last")?);
    if a > b {
        return Err(format!(
            "The first step ({a}) must not come after the last ({b})."
        ));
    }
    Ok(Edit::Gripper {
        from_step: a - 1,
        to_step: b - 1,
        gripper: if closed { 1.0 } else { 0.0 },
    })
}

/// An edit in words, for the pending list and the revision notes (steps and views 1-based, as
/// the page shows them everywhere else).
pub fn describe(edit: &Edit, plan: Option<&Plan>) -> String {
    let label = |k: usize| {
        plan.and_then(|p| p.keypoints.get(k))
            .map(|kp| format!(" “{}”", kp.label))
            .unwrap_or_default()
    };
    match edit {
        Edit::Keypoint { keypoint, view, uv } => format!(
            "keypoint {}{} in view {} to ({:.0}, {:.0})",
            keypoint + 1,
            label(*keypoint),
            view + 1,
            uv[0],
            uv[1]
        ),
        Edit::TrajectoryPoint {
            view,
            step,
            uv,
            spread,
        } => {
            let follow = match spread {
                0 => String::new(),
                s => format!(", ±{s} steps follow"),
            };
            format!(
                "step {} in view {} to ({:.0}, {:.0}){follow}",
                step + 1,
                view + 1,
                uv[0],
                uv[1]
            )
        }
        Edit::Gripper {
            from_step,
            to_step,
            gripper,
        } => {
            let state = match *gripper {
                g if g >= 1.0 => "closed".to_string(),
                g if g <= 0.0 => "open".to_string(),
                g => format!("at {g:.2}"),
            };
            let steps = if from_step == to_step {
                format!("step {}", from_step + 1)
            } else {
                format!("steps {}–{}", from_step + 1, to_step + 1)
            };
            format!("gripper {state} on {steps}")
        }
        Edit::Unknown => "an edit of a kind this page does not show".into(),
    }
}

/// Why the revision on screen cannot be edited, if it cannot.
pub fn edit_blocked(revision: &RevisionSummary) -> Option<String> {
    revision.is_approved().then(|| {
        format!(
            "Revision {} is approved, and an approved plan never changes. To change it, reject it \
             first, or edit a revision that is not approved.",
            revision.revision
        )
    })
}

/// A revision in the picker: number, where it came from, who made it, its status.
pub fn revision_label(r: &RevisionSummary) -> String {
    let origin = match (r.parent, r.author.as_deref()) {
        (None, _) => "planned".to_string(),
        (Some(p), Some(a)) if !a.is_empty() => format!("from r{p} by {a}"),
        (Some(p), _) => format!("from r{p}"),
    };
    format!("r{} · {origin} · {}", r.revision, r.status)
}

/// The revisions newest first (the server's order; sorted again so a page never depends on it).
pub fn newest_first(revisions: &mut [RevisionSummary]) {
    revisions.sort_by_key(|r| std::cmp::Reverse(r.revision));
}

/// The review history newest first, across revisions. RFC 3339 times in one zone sort as text;
/// the sort is stable, so equal times keep the server's (newest-first) order.
pub fn history(mut reviews: Vec<Review>) -> Vec<Review> {
    reviews.sort_by(|a, b| b.created_at.cmp(&a.created_at));
    reviews
}

/// An RFC 3339 time as a person reads it: `2025-01-02T03:04:05.123Z` → `2025-01-02 03:04:05 UTC`.
pub fn when(rfc3339: &str) -> String {
    let Some((date, time)) = rfc3339.split_once('T') else {
        return rfc3339.to_string();
    };
    let utc = time.ends_with('Z') || time.ends_with("+00:00");
    let clock: String = time
        .chars()
        .take_while(|c| c.is_ascii_digit() || *c == ':')
        .collect();
    if utc {
        format!("{date} {clock} UTC")
    } else {
        let zone = &time[clock.len()..];
        let zone = zone.trim_start_matches(|c: char| c == '.' || c.is_ascii_digit());
        format!("{date} {clock} {zone}").trim_end().to_string()
    }
}

/// One export format offered as a download link.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportLink {
    /// Stable name for the element (`export-csv`, `export-ros2-yaml`, …).
    pub key: &'static str,
    pub label: &'static str,
    pub href: String,
    /// csv, ros2 and rlbench go to a robot, so the server wants an approved revision for them.
    pub robot_facing: bool,
    pub enabled: bool,
}

/// The choices the export panel offers besides the format.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExportOptions {
    pub samples: u32,
    pub correlated: bool,
    pub allow_unapproved: bool,
}

impl Default for ExportOptions {
    fn default() -> Self {
        ExportOptions {
            samples: 100,
            correlated: false,
            allow_unapproved: false,
        }
    }
}

/// Percent-encodes a path segment or query value (ids are plain today; a future id scheme must
/// not break the links).
pub fn encode(s: &str) -> String {
    s.bytes()
        .map(|b| match b {
            b'A'..=b'Z' | b'a'..=b'z' | b'0'..=b'9' | b'-' | b'_' | b'.' | b'~' => {
                char::from(b).to_string()
            }
            _ => format!("%{b:02X}"),
        })
        .collect()
}

/// The export links of revision `revision` of job `job_id`.
pub fn export_links(
    job_id: &str,
    revision: u32,
    approved: bool,
    options: ExportOptions,
) -> Vec<ExportLink> {
    let formats: [(&str, &str, &str, bool); 6] = [
        ("json", "JSON (plan)", "format=json", false),
        ("csv", "CSV (waypoints)", "format=csv", true),
        (
            "ros2-json",
            "ROS 2 (JSON)",
            "format=ros2&encoding=json",
            true,
        ),
        (
            "ros2-yaml",
            "ROS 2 (YAML)",
            "format=ros2&encoding=yaml",
            true,
        ),
        ("rlbench", "RLBench", "format=rlbench", true),
        ("npz", "NumPy samples (npz)", "format=npz", false),
    ];
    let base = format!("/api/jobs/{}/export", encode(job_id));
    formats
        .into_iter()
        .map(|(key, label, query, robot_facing)| {
            let mut q = query.to_string();
            if key == "npz" {
                q.push_str(&format!(
                    "&samples={}&correlated={}",
                    options.samples, options.correlated
                ));
            }
            q.push_str(&format!("&revision={revision}"));
            let gated = robot_facing && !approved;
            if gated && options.allow_unapproved {
                q.push_str("&allow_unapproved=true");
            }
            ExportLink {
                key,
                label,
                href: format!("{base}?{q}"),
                robot_facing,
                enabled: !gated || options.allow_unapproved,
            }
        })
        .collect()
}

/// The npz sample count from its field: a whole number from 1 up.
pub fn parse_samples(text: &str) -> Result<u32, String> {
    text.trim()
        .parse::<u32>()
        .ok()
        .filter(|n| *n >= 1)
        .ok_or_else(|| "The number of samples must be a whole number from 1 up.".into())
}

/// The file name a `Content-Disposition: attachment; filename="…"` header gives, if any.
pub fn attachment_name(header: &str) -> Option<String> {
    header.split(';').find_map(|part| {
        let (key, value) = part.trim().split_once('=')?;
        if !key.trim().eq_ignore_ascii_case("filename") {
            return None;
        }
        let name = value.trim().trim_matches('"');
        // Only a plain name: a path from a header is never followed.
        let name = name.rsplit(['/', '\\']).next().unwrap_or_default();
        (!name.is_empty()).then(|| name.to_string())
    })
}

/// The revision a review route names: `#/jobs/{id}/revisions/{n}`.
pub fn revision_in_route(route: &[String]) -> Option<u32> {
    match route {
        [_, _, r, n, ..] if r == "revisions" => n.parse().ok(),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crossinstruct_core::plan::{Keypoint, PointedPixel};
    use crossinstruct_core::trajectory::Waypoint;

    fn plan() -> Plan {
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

    #[test]
    fn the_fit_maps_between_canvas_and_image_pixels() {
        // A 640×480 image on a 320×240 canvas: half size.
        let fit = Fit::new(320.0, 240.0, 640.0, 480.0);
        assert_eq!(fit.scale, 0.5);
        assert_eq!(fit.to_image([50.0, 20.0]), [100.0, 40.0]);
        assert_eq!(fit.to_canvas([100.0, 40.0]), [50.0, 20.0]);
        assert_eq!(fit.image_radius(12.0), 24.0);
        // A canvas of another shape: the narrower side decides.
        assert_eq!(Fit::new(640.0, 100.0, 640.0, 480.0).scale, 100.0 / 480.0);
        // Nothing to fit yet (image not loaded, canvas not laid out) is not a division by zero.
        assert_eq!(Fit::new(0.0, 0.0, 0.0, 0.0).scale, 1.0);
        assert_eq!(fit.clamp([-3.0, 500.04]), [0.0, 479.0]);
        assert_eq!(fit.clamp([12.345, 7.0]), [12.3, 7.0]);
        // A drag moves the marker by the pointer's motion, in image pixels, wherever it was
        // grabbed, and never off the image.
        assert_eq!(
            fit.dragged([100.0, 40.0], [53.0, 18.0], [83.0, 38.0]),
            [160.0, 80.0]
        );
        assert_eq!(
            fit.dragged([630.0, 40.0], [0.0, 0.0], [100.0, 0.0]),
            [639.0, 40.0]
        );
    }

    #[test]
    fn a_pointer_grabs_the_nearest_marker_in_reach_keypoints_first() {
        let p = plan();
        let edits = Edits::default();
        let kps = edits.keypoints_in(&p, 0);
        let traj = edits.trajectory(&p, 0);
        // On the keypoint, with trajectory step 0 two pixels away: the keypoint wins.
        assert_eq!(
            hit_test(&kps, &traj, [101.0, 51.0], 10.0),
            Some(Target::Keypoint(0))
        );
        // Between steps 1 and 2, nearer 2.
        assert_eq!(
            hit_test(&kps, &traj, [133.0, 66.0], 10.0),
            Some(Target::Step(2))
        );
        // Out of reach of everything.
        assert_eq!(hit_test(&kps, &traj, [300.0, 300.0], 10.0), None);
        // The reach is in image pixels: 12 screen px on a half-size canvas reach 24 image px.
        let fit = Fit::new(320.0, 240.0, 640.0, 480.0);
        let at = fit.to_image([70.0, 45.0]); // 20 image px below step 2
        assert_eq!(
            hit_test(&kps, &traj, at, fit.image_radius(HIT_RADIUS_PX)),
            Some(Target::Step(2))
        );
        assert_eq!(hit_test(&kps, &traj, at, HIT_RADIUS_PX), None);
        // Keypoint 1 is not visible in view 0, so it cannot be grabbed there.
        assert!(kps.iter().all(|(k, _)| *k == 0));
    }

    #[test]
    fn pending_edits_change_what_is_drawn_and_one_marker_has_one_edit() {
        let p = plan();
        let mut edits = Edits::default();
        let moved = |uv| Edit::Keypoint {
            keypoint: 1,
            view: 1,
            uv,
        };
        edits.push(moved([190.0, 100.0])).expect("push");
        edits.push(moved([180.0, 90.0])).expect("push");
        assert_eq!(edits.len(), 1, "the second drag replaced the first");
        assert_eq!(edits.keypoint_uv(&p, 1, 1), Some([180.0, 90.0]));
        assert!(edits.moves_keypoint(1, 1) && !edits.moves_keypoint(0, 1));
        assert_eq!(edits.keypoint_uv(&p, 0, 1), Some([10.0, 10.0]));
        assert_eq!(edits.keypoint_uv(&p, 1, 0), None);
        // The moved marker is grabbed where it is drawn now.
        let kps = edits.keypoints_in(&p, 1);
        assert_eq!(
            hit_test(&kps, &[], [181.0, 91.0], 5.0),
            Some(Target::Keypoint(1))
        );

        edits
            .push(Edit::TrajectoryPoint {
                view: 0,
                step: 2,
                uv: [150.0, 90.0],
                spread: 1,
            })
            .expect("push");
        assert_eq!(edits.trajectory(&p, 0)[2], [150.0, 90.0]);
        assert_eq!(
            edits.trajectory(&p, 0)[1],
            [120.0, 60.0],
            "neighbours are the server's to move"
        );
        assert_eq!(edits.trajectory(&p, 1), p.trajectories_2d[1]);
        assert_eq!(edits.moved_steps(0), vec![2]);

        edits
            .push(gripper_edit("2", "3", false, 4).expect("valid"))
            .expect("push");
        assert_eq!(edits.gripper(&p, 1), Some(0.0));
        assert_eq!(edits.gripper(&p, 3), Some(0.0));
        assert_eq!(edits.gripper(&p, 0), Some(0.0));
        edits
            .push(gripper_edit("3", "3", true, 4).expect("valid"))
            .expect("push");
        assert_eq!(edits.gripper(&p, 2), Some(1.0), "the later edit wins");
        assert_eq!(edits.len(), 4, "gripper edits accumulate");

        edits.remove(0);
        assert_eq!(edits.keypoint_uv(&p, 1, 1), Some([200.0, 120.0]));
        edits.remove(99);
        assert_eq!(edits.len(), 3);
    }

    #[test]
    fn more_than_a_hundred_edits_are_refused() {
        let mut edits = Edits::default();
        for step in 0..MAX_EDITS {
            edits
                .push(Edit::TrajectoryPoint {
                    view: 0,
                    step,
                    uv: [1.0, 1.0],
                    spread: 0,
                })
                .expect("within the limit");
        }
        let more = Edit::TrajectoryPoint {
            view: 1,
            step: 0,
            uv: [1.0, 1.0],
            spread: 0,
        };
        assert!(edits.push(more).unwrap_err().contains("100"));
        // Replacing one still works at the limit.
        let again = Edit::TrajectoryPoint {
            view: 0,
            step: 5,
            uv: [2.0, 2.0],
            spread: 0,
        };
        assert!(edits.push(again).is_ok());
    }

    #[test]
    fn the_gripper_form_counts_steps_from_one() {
        assert_eq!(
            gripper_edit(" 1", "4", true, 4),
            Ok(Edit::Gripper {
                from_step: 0,
                to_step: 3,
                gripper: 1.0
            })
        );
        assert!(
            gripper_edit("0", "2", true, 4)
                .unwrap_err()
                .contains("1 to 4")
        );
        assert!(
            gripper_edit("1", "5", true, 4)
                .unwrap_err()
                .contains("last")
        );
        assert!(
            gripper_edit("3", "2", true, 4)
                .unwrap_err()
                .contains("after")
        );
        assert!(gripper_edit("x", "2", true, 4).is_err());
    }

    #[test]
    fn edits_read_as_sentences() {
        let p = plan();
        let kp = Edit::Keypoint {
            keypoint: 0,
            view: 1,
            uv: [12.4, 30.6],
        };
        assert_eq!(
            describe(&kp, Some(&p)),
            "keypoint 1 “red block” in view 2 to (12, 31)"
        );
        assert_eq!(describe(&kp, None), "keypoint 1 in view 2 to (12, 31)");
        let step = Edit::TrajectoryPoint {
            view: 0,
            step: 9,
            uv: [1.0, 2.0],
            spread: 3,
        };
        assert_eq!(
            describe(&step, None),
            "step 10 in view 1 to (1, 2), ±3 steps follow"
        );
        let g = gripper_edit("5", "8", true, 10).expect("valid");
        assert_eq!(describe(&g, None), "gripper closed on steps 5–8");
        let g = gripper_edit("5", "5", false, 10).expect("valid");
        assert_eq!(describe(&g, None), "gripper open on step 5");
    }

    fn summary(
        revision: u32,
        parent: Option<u32>,
        author: Option<&str>,
        status: &str,
    ) -> RevisionSummary {
        RevisionSummary {
            revision,
            parent,
            author: author.map(String::from),
            comment: None,
            edits: vec![],
            status: status.into(),
            created_at: String::new(),
            latest_review: None,
        }
    }

    #[test]
    fn revisions_are_labelled_and_approved_ones_are_not_editable() {
        let r1 = summary(1, None, None, "approved");
        let r2 = summary(2, Some(1), Some("ana"), "pending");
        let r3 = summary(3, Some(1), None, "rejected");
        assert_eq!(revision_label(&r1), "r1 · planned · approved");
        assert_eq!(revision_label(&r2), "r2 · from r1 by ana · pending");
        assert_eq!(revision_label(&r3), "r3 · from r1 · rejected");
        assert!(edit_blocked(&r1).expect("blocked").contains("approved"));
        assert_eq!(edit_blocked(&r2), None);
        assert_eq!(edit_blocked(&r3), None);
        let mut list = vec![r1, r3, r2];
        newest_first(&mut list);
        let order: Vec<u32> = list.iter().map(|r| r.revision).collect();
        assert_eq!(order, [3, 2, 1]);
    }

    #[test]
    fn history_is_newest_first_and_times_read_plainly() {
        let review = |id: &str, at: &str| Review {
            id: id.into(),
            created_at: at.into(),
            ..Review::default()
        };
        let sorted = history(vec![
            review("a", "2025-01-02T10:00:00Z"),
            review("b", "2025-01-03T09:00:00Z"),
            review("c", "2025-01-01T23:00:00Z"),
        ]);
        let ids: Vec<&str> = sorted.iter().map(|r| r.id.as_str()).collect();
        assert_eq!(ids, ["b", "a", "c"]);
        assert_eq!(
            when("2025-01-02T03:04:05.123456Z"),
            "2025-01-02 03:04:05 UTC"
        );
        assert_eq!(when("2025-01-02T03:04:05+00:00"), "2025-01-02 03:04:05 UTC");
        assert_eq!(
            when("2025-01-02T03:04:05+02:00"),
            "2025-01-02 03:04:05 +02:00"
        );
        assert_eq!(when("yesterday"), "yesterday");
    }

    #[test]
    fn export_links_name_the_revision_and_gate_robot_formats() {
        let links = export_links("job 1", 3, false, ExportOptions::default());
        let keys: Vec<&str> = links.iter().map(|l| l.key).collect();
        assert_eq!(
            keys,
            ["json", "csv", "ros2-json", "ros2-yaml", "rlbench", "npz"]
        );
        let by = |links: &[ExportLink], key: &str| {
            links
                .iter()
                .find(|l| l.key == key)
                .cloned()
                .expect("the link")
        };
        assert_eq!(
            by(&links, "json").href,
            "/api/jobs/job%201/export?format=json&revision=3"
        );
        assert!(by(&links, "json").enabled && by(&links, "npz").enabled);
        assert_eq!(
            by(&links, "npz").href,
            "/api/jobs/job%201/export?format=npz&samples=100&correlated=false&revision=3"
        );
        for key in ["csv", "ros2-json", "ros2-yaml", "rlbench"] {
            let l = by(&links, key);
            assert!(l.robot_facing && !l.enabled, "{key} waits for approval");
        }
        assert_eq!(
            by(&links, "ros2-yaml").href,
            "/api/jobs/job%201/export?format=ros2&encoding=yaml&revision=3"
        );

        // "Export unapproved anyway" opens them and says so in the request.
        let anyway = ExportOptions {
            allow_unapproved: true,
            samples: 7,
            correlated: true,
        };
        let links = export_links("j", 3, false, anyway);
        let csv = by(&links, "csv");
        assert!(csv.enabled);
        assert_eq!(
            csv.href,
            "/api/jobs/j/export?format=csv&revision=3&allow_unapproved=true"
        );
        assert_eq!(
            by(&links, "npz").href,
            "/api/jobs/j/export?format=npz&samples=7&correlated=true&revision=3"
        );

        // An approved revision needs no such flag.
        let links = export_links("j", 2, true, anyway);
        assert!(links.iter().all(|l| l.enabled));
        assert_eq!(
            by(&links, "rlbench").href,
            "/api/jobs/j/export?format=rlbench&revision=2"
        );
    }

    #[test]
    fn small_parsers_take_only_what_they_should() {
        assert_eq!(parse_samples(" 250 "), Ok(250));
        assert!(parse_samples("0").is_err() && parse_samples("-3").is_err());
        assert!(parse_samples("1.5").is_err());
        assert_eq!(
            attachment_name(r#"attachment; filename="j1-r2.csv""#).as_deref(),
            Some("j1-r2.csv")
        );
        assert_eq!(
            attachment_name("attachment; filename=plan.json").as_deref(),
            Some("plan.json")
        );
        assert_eq!(
            attachment_name(r#"attachment; filename="../../etc/passwd""#).as_deref(),
            Some("passwd")
        );
        assert_eq!(attachment_name("attachment"), None);
        let route = |s: &str| s.split('/').map(String::from).collect::<Vec<_>>();
        assert_eq!(revision_in_route(&route("jobs/j1/revisions/4")), Some(4));
        assert_eq!(revision_in_route(&route("jobs/j1")), None);
        assert_eq!(revision_in_route(&route("jobs/j1/revisions/x")), None);
    }
}
