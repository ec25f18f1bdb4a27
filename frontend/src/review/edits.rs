//! The reviewer's edits not saved yet ([`Edits`]): one per marker, at most [`MAX_EDITS`], and
//! how they change what is drawn; the gripper form's edit and every edit in words.

use crossinstruct_core::plan::Plan;

use crate::api::Edit;

/// The server refuses more edits than this in one revision.
pub const MAX_EDITS: usize = 100;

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
    }
}

/// A listed edit in words (revision notes): one of a kind this page does not know says so.
pub fn describe_listed(edit: &crate::api::ListedEdit) -> String {
    match edit {
        crate::api::ListedEdit::Known(edit) => describe(edit, None),
        crate::api::ListedEdit::Unknown(_) => "an edit of a kind this page does not show".into(),
    }
}

#[cfg(test)]
mod tests {
    use crate::api::Edit;
    use crate::review::test_plan as plan;
    use crate::review::*;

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
}
