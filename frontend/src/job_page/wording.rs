//! What the job page says, worked out from the model so the web layer only puts it in place:
//! the job's error line and stage list, the plan's summary, step and keypoint lines, the note
//! under the revision picker, the review history's words and the export panel's rows.

use crossinstruct_core::plan::{Keypoint, Plan, Stage, TranscriptEntry};

use crate::api::{Job, Review, RevisionSummary, StageState, stage_states};
use crate::review::{Edits, ExportLink, describe_listed, export_links, steps, when};

use super::JobPageModel;

/// The first characters of an id, as titles and file names show it.
pub fn short(id: &str) -> String {
    id.chars().take(8).collect()
}

/// What went wrong with the job, as a sentence (empty when nothing did).
pub fn job_error(job: &Job) -> String {
    match (job.status.as_str(), &job.error) {
        ("failed", Some(e)) => format!("The job failed: {e}"),
        ("failed", None) => "The job failed.".into(),
        ("cancelled", _) => "The job was cancelled.".into(),
        ("queued" | "running", Some(e)) => {
            format!("The last attempt failed and will be retried: {e}")
        }
        _ => String::new(),
    }
}

/// One pipeline stage in the progress list.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StageRow {
    pub name: &'static str,
    /// `waiting`, `running`, `done` or `failed` (the element's class and `data-state`).
    pub state: &'static str,
    pub mark: &'static str,
}

/// The job's stages (those of its mode) and where each stands.
pub fn stage_rows(job: &Job) -> Vec<StageRow> {
    let stages: Vec<&'static str> = Stage::for_mode(job.mode)
        .iter()
        .map(|s| s.as_str())
        .collect();
    let states = stage_states(&stages, &job.status, job.stage.as_deref());
    stages
        .into_iter()
        .zip(states)
        .map(|(name, state)| {
            let (state, mark) = match state {
                StageState::Waiting => ("waiting", "○"),
                StageState::Running => ("running", "◐"),
                StageState::Done => ("done", "●"),
                StageState::Failed => ("failed", "✕"),
            };
            StageRow { name, state, mark }
        })
        .collect()
}

/// The progress bar's CSS width and the percentage beside it.
pub fn progress(job: &Job) -> (String, String) {
    (
        format!("{:.1}%", (job.progress * 100.0).clamp(0.0, 100.0)),
        format!("{:.0}%", job.progress * 100.0),
    )
}

/// The line above the views: steps, keypoints and the backends that made the plan.
pub fn plan_summary(plan: &Plan) -> String {
    format!(
        "{} steps · {} keypoints · reasoner {} · pointer {}",
        plan.horizon,
        plan.keypoints.len(),
        plan.backends.reasoner,
        plan.backends.pointer
    )
}

/// Step `t` in words: where the waypoint is, how sure, and the gripper as it will be once the
/// pending edits are saved. `None` past the plan's waypoints.
pub fn step_info(plan: &Plan, edits: &Edits, t: usize) -> Option<String> {
    let wp = plan.waypoints.get(t)?;
    let sd = |k: usize| wp.cov[k][k].max(0.0).sqrt() * 100.0;
    let gripper = edits.gripper(plan, t).unwrap_or(wp.gripper);
    Some(format!(
        "x {:.3} m, y {:.3} m, z {:.3} m · σ {:.1} / {:.1} / {:.1} cm · gripper {}",
        wp.mean[0],
        wp.mean[1],
        wp.mean[2],
        sd(0),
        sd(1),
        sd(2),
        if gripper >= 0.5 { "closed" } else { "open" }
    ))
}

/// The time slider's label.
pub fn step_label(plan: &Plan, t: usize) -> String {
    format!("step {} of {}", t + 1, steps(plan))
}

/// Keypoint `k`'s row in the keypoint table: name, where each view sees it, its 3D position.
pub fn keypoint_row(k: usize, kp: &Keypoint) -> [String; 3] {
    let seen: Vec<String> = kp
        .pixels
        .iter()
        .enumerate()
        .map(|(v, p)| match p {
            Some(p) => format!(
                "view {}: ({:.0}, {:.0}) {:.0}%",
                v + 1,
                p.uv[0],
                p.uv[1],
                p.confidence * 100.0
            ),
            None => format!("view {}: not visible", v + 1),
        })
        .collect();
    let position = kp
        .position
        .map(|p| format!("({:.3}, {:.3}, {:.3}) m", p[0], p[1], p[2]))
        .unwrap_or_else(|| "—".into());
    [
        format!("{} {}", k + 1, kp.label),
        seen.join(" · "),
        position,
    ]
}

/// A transcript entry's one-line summary.
pub fn transcript_title(entry: &TranscriptEntry) -> String {
    format!(
        "{} · {} · {:.0} ms{}",
        entry.stage.as_str(),
        entry.backend,
        entry.duration_ms,
        if entry.cached { " · cached" } else { "" }
    )
}

/// The note beside the revision picker: who made it, when, its edits and comment.
pub fn revision_note(r: &RevisionSummary) -> String {
    let mut note = Vec::new();
    if let Some(a) = r.author.as_deref().filter(|a| !a.is_empty()) {
        note.push(format!("by {a}"));
    }
    if !r.created_at.is_empty() {
        note.push(when(&r.created_at));
    }
    if !r.edits.is_empty() {
        let edits: Vec<String> = r.edits.iter().map(describe_listed).collect();
        note.push(format!("edits: {}", edits.join("; ")));
    }
    if let Some(c) = r.comment.as_deref().filter(|c| !c.is_empty()) {
        note.push(format!("“{c}”"));
    }
    note.join(" · ")
}

/// A decision as the history shows it.
pub fn decision_word(decision: &str) -> &str {
    match decision {
        "approve" => "Approved",
        "reject" => "Rejected",
        other => other,
    }
}

/// A history entry's class: its decision, and whether it is of the revision on screen.
pub fn review_class(r: &Review, shown: Option<u32>) -> String {
    let on_screen = r.revision.is_some() && r.revision == shown;
    format!(
        "review review-{}{}",
        r.decision,
        if on_screen { " on-screen" } else { "" }
    )
}

/// The sentence above the export links.
pub fn export_note(r: &RevisionSummary) -> String {
    if r.is_approved() {
        format!(
            "Revision {} is approved: every format is available.",
            r.revision
        )
    } else {
        format!(
            "Revision {} is not approved: CSV, ROS 2 and RLBench, which go to a robot, wait for \
             approval.",
            r.revision
        )
    }
}

/// One export format in the panel: its link, the file name a download falls back to, and why
/// it is disabled (or a note that it is not approved) if so.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportRow {
    pub link: ExportLink,
    pub file: String,
    /// Set: the link is disabled, and this says why.
    pub why_not: Option<String>,
    /// A remark on an enabled link.
    pub note: Option<&'static str>,
}

impl JobPageModel {
    /// The export panel of the revision on screen: one row per format. Robot-facing ones wait
    /// for approval unless the reviewer ticked "export unapproved anyway"; npz waits for a
    /// sample count that is one.
    pub fn export_rows(&self) -> Vec<ExportRow> {
        let Some(r) = self.shown() else {
            return Vec::new();
        };
        let approved = r.is_approved();
        export_links(self.job_id(), r.revision, approved, self.export())
            .into_iter()
            .map(|link| {
                let why_not = if !link.enabled {
                    Some("approve this revision first".to_string())
                } else if link.key == "npz" {
                    self.samples_error().map(str::to_string)
                } else {
                    None
                };
                let note =
                    (why_not.is_none() && link.robot_facing && !approved).then_some("not approved");
                ExportRow {
                    file: format!("{}-r{}-{}", short(self.job_id()), r.revision, link.key),
                    link,
                    why_not,
                    note,
                }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::api::Revision;
    use crate::job_page::Event;

    fn job(status: &str, stage: Option<&str>, error: Option<&str>) -> Job {
        serde_json::from_value(serde_json::json!({
            "id": "0123456789abcdef", "status": status, "stage": stage, "error": error,
            "progress": 0.456, "mode": "vlm_only",
        }))
        .expect("a job")
    }

    #[test]
    fn the_error_line_says_what_went_wrong_and_whether_it_is_retried() {
        assert_eq!(
            job_error(&job("failed", None, Some("no views"))),
            "The job failed: no views"
        );
        assert_eq!(job_error(&job("failed", None, None)), "The job failed.");
        assert_eq!(
            job_error(&job("cancelled", None, Some("x"))),
            "The job was cancelled."
        );
        assert_eq!(
            job_error(&job("running", None, Some("timeout"))),
            "The last attempt failed and will be retried: timeout"
        );
        assert_eq!(job_error(&job("succeeded", None, Some("old"))), "");
    }

    #[test]
    fn stages_are_those_of_the_mode_with_their_states_and_progress_reads_as_percent() {
        let rows = stage_rows(&job("running", Some("drawing"), None));
        let names: Vec<&str> = rows.iter().map(|r| r.name).collect();
        assert_eq!(names, ["reasoning", "drawing", "lifting", "orienting"]);
        let states: Vec<&str> = rows.iter().map(|r| r.state).collect();
        assert_eq!(states, ["done", "running", "waiting", "waiting"]);
        assert_eq!(rows[1].mark, "◐");
        let failed = stage_rows(&job("failed", Some("lifting"), Some("x")));
        assert_eq!(failed[2].state, "failed");
        assert_eq!(failed[2].mark, "✕");
        assert_eq!(
            progress(&job("running", None, None)),
            ("45.6%".to_string(), "46%".to_string())
        );
    }

    #[test]
    fn revision_notes_and_history_entries_read_plainly() {
        let r: RevisionSummary = serde_json::from_value(serde_json::json!({
            "revision": 2, "parent": 1, "author": "ana", "comment": "nudged",
            "created_at": "2025-01-02T03:04:05Z", "status": "pending",
            "edits": [{"kind": "gripper", "from_step": 0, "to_step": 1, "gripper": 1.0}],
        }))
        .expect("a revision");
        assert_eq!(
            revision_note(&r),
            "by ana · 2025-01-02 03:04:05 UTC · edits: gripper closed on steps 1–2 · “nudged”"
        );
        assert!(export_note(&r).contains("is not approved"));
        assert_eq!(decision_word("approve"), "Approved");
        assert_eq!(decision_word("reject"), "Rejected");
        assert_eq!(decision_word("later"), "later");
        let review = Review {
            revision: Some(2),
            decision: "approve".into(),
            ..Review::default()
        };
        assert_eq!(
            review_class(&review, Some(2)),
            "review review-approve on-screen"
        );
        assert_eq!(review_class(&review, Some(1)), "review review-approve");
    }

    #[test]
    fn export_rows_say_why_a_format_is_not_offered() {
        let mut m = JobPageModel::default();
        assert!(m.export_rows().is_empty(), "no revision on screen yet");
        m.apply(Event::Opened {
            job_id: "0123456789abcdef".into(),
        });
        let revision: Revision = serde_json::from_value(serde_json::json!({
            "revision": 3, "status": "pending", "plan": Plan::default(),
        }))
        .expect("a revision");
        m.apply(Event::RevisionRead(revision));
        let rows = m.export_rows();
        let csv = rows.iter().find(|r| r.link.key == "csv").expect("csv");
        assert_eq!(csv.why_not.as_deref(), Some("approve this revision first"));
        assert_eq!(csv.file, "01234567-r3-csv");
        m.apply(Event::ExportAnyway(true));
        m.apply(Event::ExportSamples("0".into()));
        let rows = m.export_rows();
        let csv = rows.iter().find(|r| r.link.key == "csv").expect("csv");
        assert_eq!(
            (csv.why_not.as_deref(), csv.note),
            (None, Some("not approved"))
        );
        let npz = rows.iter().find(|r| r.link.key == "npz").expect("npz");
        assert!(
            npz.why_not
                .as_deref()
                .is_some_and(|w| w.contains("whole number"))
        );
        let json = rows.iter().find(|r| r.link.key == "json").expect("json");
        assert_eq!((json.why_not.as_deref(), json.note), (None, None));
    }
}
