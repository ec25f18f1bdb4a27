//! The JSON shapes of the server's API (DESIGN §5) as the UI reads them, and the wording of
//! problems for people. Geometry comes as core's own types; everything else is parsed leniently
//! (unknown fields ignored) so a newer server does not break an older page.

use crossinstruct_core::camera::CameraCalibration;
use crossinstruct_core::domain::{Stroke, TextLabel, Workspace};
use crossinstruct_core::plan::{Mode, Plan};
use serde::{Deserialize, Serialize};

/// `{items, next_cursor}`.
#[derive(Debug, Clone, Deserialize)]
pub struct Page<T> {
    pub items: Vec<T>,
    #[serde(default)]
    pub next_cursor: Option<String>,
}

/// An RFC 9457 problem, as every error of the API is.
#[derive(Debug, Clone, Default, Deserialize)]
pub struct Problem {
    #[serde(default)]
    pub title: String,
    #[serde(default)]
    pub status: u16,
    #[serde(default)]
    pub detail: String,
}

impl Problem {
    /// The sentence to show a person: the server's detail, which says what to fix.
    pub fn message(&self) -> String {
        match (self.title.is_empty(), self.detail.is_empty()) {
            (_, false) => self.detail.clone(),
            (false, true) => self.title.clone(),
            (true, true) => format!("the server answered {}", self.status),
        }
    }
}

#[derive(Debug, Clone, Deserialize)]
pub struct Image {
    pub id: String,
    pub width: u32,
    pub height: u32,
}

#[derive(Debug, Clone, Deserialize)]
pub struct Instruction {
    pub id: String,
    pub title: String,
    pub image_id: String,
    #[serde(default)]
    pub strokes: Vec<Stroke>,
    #[serde(default)]
    pub texts: Vec<TextLabel>,
    #[serde(default)]
    pub updated_at: String,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct View {
    pub image_id: String,
    pub camera: CameraCalibration,
}

#[derive(Debug, Clone, Deserialize)]
pub struct Scene {
    pub id: String,
    pub name: String,
    pub views: Vec<View>,
    #[serde(default)]
    pub workspace: Option<Workspace>,
    #[serde(default)]
    pub created_at: String,
}

/// `POST /api/scenes` body.
#[derive(Debug, Clone, Serialize)]
pub struct SceneBody {
    pub name: String,
    pub views: Vec<View>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub workspace: Option<Workspace>,
}

/// `POST /api/jobs` body.
#[derive(Debug, Clone, Serialize)]
pub struct JobRequest {
    pub instruction_ids: Vec<String>,
    pub scene_id: String,
    pub mode: Mode,
}

#[derive(Debug, Clone, Deserialize)]
pub struct Job {
    pub id: String,
    pub status: String,
    #[serde(default)]
    pub stage: Option<String>,
    #[serde(default)]
    pub progress: f64,
    #[serde(default)]
    pub message: Option<String>,
    #[serde(default)]
    pub error: Option<String>,
    #[serde(default)]
    pub mode: Mode,
    #[serde(default)]
    pub instruction_ids: Vec<String>,
    #[serde(default)]
    pub scene_id: String,
    #[serde(default)]
    pub created_at: String,
    /// The latest revision of the plan (none until the job succeeded).
    #[serde(default)]
    pub revision: Option<u32>,
    /// The review status of that revision.
    #[serde(default)]
    pub review_status: Option<String>,
}

/// Whether a job's or refinement's status is final.
pub fn is_final(status: &str) -> bool {
    matches!(status, "succeeded" | "failed" | "cancelled")
}

impl Job {
    pub fn is_finished(&self) -> bool {
        is_final(&self.status)
    }
}

/// The data of an SSE `status` or `progress` event (fields absent in one kind are `None`).
#[derive(Debug, Clone, Default, Deserialize)]
pub struct JobEvent {
    #[serde(default)]
    pub status: Option<String>,
    #[serde(default)]
    pub stage: Option<String>,
    #[serde(default)]
    pub progress: Option<f64>,
    #[serde(default)]
    pub message: Option<String>,
    #[serde(default)]
    pub error: Option<String>,
}

/// `POST /api/jobs/{id}/reviews` body: a decision on one revision.
#[derive(Debug, Clone, Serialize)]
pub struct ReviewBody {
    pub decision: String,
    pub reviewer: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub comment: Option<String>,
    /// The revision on screen; without it the server would judge its latest, which may be a
    /// revision someone else saved since this page loaded.
    pub revision: u32,
}

/// A recorded review of one revision.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
pub struct Review {
    #[serde(default)]
    pub id: String,
    #[serde(default)]
    pub revision: Option<u32>,
    #[serde(default)]
    pub decision: String,
    #[serde(default)]
    pub reviewer: String,
    #[serde(default)]
    pub comment: Option<String>,
    #[serde(default)]
    pub created_at: String,
}

/// One change a reviewer makes to a plan: core's type, the one the server applies.
pub use crossinstruct_core::edit::Edit;

/// An edit as a revision lists it: one this page knows, or one of a kind from a newer server
/// (listed, never sent), so a new kind never breaks the revision list.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum ListedEdit {
    Known(Edit),
    Unknown(serde::de::IgnoredAny),
}

impl PartialEq<Edit> for ListedEdit {
    fn eq(&self, other: &Edit) -> bool {
        matches!(self, ListedEdit::Known(e) if e == other)
    }
}

/// A revision body states only what the reviewer set: a spread of 0 is the contract's default.
fn edits_as_set<S: serde::Serializer>(edits: &[Edit], serializer: S) -> Result<S::Ok, S::Error> {
    use serde::ser::{Error, SerializeSeq};
    let mut seq = serializer.serialize_seq(Some(edits.len()))?;
    for edit in edits {
        let mut value = serde_json::to_value(edit).map_err(S::Error::custom)?;
        if let Some(fields) = value.as_object_mut()
            && fields.get("spread").and_then(serde_json::Value::as_u64) == Some(0)
        {
            fields.remove("spread");
        }
        seq.serialize_element(&value)?;
    }
    seq.end()
}

/// A revision of a job's plan without the plan itself (the revision list's items).
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct RevisionSummary {
    pub revision: u32,
    #[serde(default)]
    pub parent: Option<u32>,
    #[serde(default)]
    pub author: Option<String>,
    #[serde(default)]
    pub comment: Option<String>,
    #[serde(default)]
    pub edits: Vec<ListedEdit>,
    /// pending, approved or rejected: the decision of its latest review.
    #[serde(default = "pending")]
    pub status: String,
    #[serde(default)]
    pub created_at: String,
    #[serde(default)]
    pub latest_review: Option<Review>,
}

fn pending() -> String {
    "pending".into()
}

impl RevisionSummary {
    pub fn is_approved(&self) -> bool {
        self.status == "approved"
    }
}

/// `GET /api/jobs/{id}/revisions/{n}` and the answer to saving one: the summary and its plan.
#[derive(Debug, Clone, Deserialize)]
pub struct Revision {
    #[serde(flatten)]
    pub summary: RevisionSummary,
    pub plan: Plan,
}

/// `POST /api/jobs/{id}/revisions` body.
#[derive(Debug, Clone, Serialize)]
pub struct RevisionBody {
    /// The revision the edits were made on (so they never land on a newer one unseen).
    pub parent: u32,
    pub author: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub comment: Option<String>,
    #[serde(serialize_with = "edits_as_set")]
    pub edits: Vec<Edit>,
}

/// The state of one pipeline stage in the progress display.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StageState {
    Waiting,
    Running,
    Done,
    Failed,
}

/// Each stage's state given the job's status and the stage it last reported: earlier stages
/// are done, the current one runs (or failed), later ones wait; all done once it succeeded.
pub fn stage_states(stages: &[&str], status: &str, current: Option<&str>) -> Vec<StageState> {
    let at = current.and_then(|c| stages.iter().position(|s| *s == c));
    stages
        .iter()
        .enumerate()
        .map(|(i, _)| match (status, at) {
            ("succeeded", _) => StageState::Done,
            (_, None) => StageState::Waiting,
            (_, Some(a)) if i < a => StageState::Done,
            ("failed" | "cancelled", Some(a)) if i == a => StageState::Failed,
            ("running", Some(a)) if i == a => StageState::Running,
            _ => StageState::Waiting,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn problems_read_as_their_detail() {
        let p: Problem = serde_json::from_str(
            r#"{"type":"urn:x","title":"Unprocessable Entity","status":422,"detail":"views[1].camera: focal length `fx` must be positive, got -1"}"#,
        )
        .expect("problem");
        assert!(p.message().starts_with("views[1].camera"));
        let bare = Problem {
            status: 502,
            ..Problem::default()
        };
        assert_eq!(bare.message(), "the server answered 502");
    }

    #[test]
    fn stage_states_follow_the_job() {
        let stages = ["reasoning", "pointing", "drawing"];
        use StageState::*;
        assert_eq!(
            stage_states(&stages, "queued", None),
            [Waiting, Waiting, Waiting]
        );
        assert_eq!(
            stage_states(&stages, "running", Some("pointing")),
            [Done, Running, Waiting]
        );
        assert_eq!(
            stage_states(&stages, "failed", Some("drawing")),
            [Done, Done, Failed]
        );
        assert_eq!(
            stage_states(&stages, "succeeded", Some("drawing")),
            [Done, Done, Done]
        );
    }

    #[test]
    fn revisions_and_reviews_parse_from_the_contracts_shape() {
        let page: Page<RevisionSummary> = serde_json::from_str(
            r#"{"items":[{"job_id":"j1","revision":2,"parent":1,"author":"ana","comment":null,
                "edits":[{"kind":"keypoint","keypoint":0,"view":1,"uv":[10.5,20]},
                         {"kind":"trajectory_point","view":0,"step":3,"uv":[1,2],"spread":2},
                         {"kind":"gripper","from_step":4,"to_step":9,"gripper":1.0},
                         {"kind":"orientation","step":1}],
                "status":"approved","created_at":"2025-01-02T03:04:05Z",
                "latest_review":{"id":"rev_1","job_id":"j1","revision":2,"decision":"approve",
                    "reviewer":"bo","comment":null,"created_at":"2025-01-02T03:05:00Z"}},
              {"job_id":"j1","revision":1,"parent":null,"author":null,"comment":null,"edits":[],
               "status":"pending","created_at":"2025-01-01T00:00:00Z","latest_review":null}],
              "next_cursor":null}"#,
        )
        .expect("revisions");
        let r2 = &page.items[0];
        assert!(r2.is_approved());
        assert_eq!(r2.parent, Some(1));
        assert_eq!(
            r2.edits[0],
            Edit::Keypoint {
                keypoint: 0,
                view: 1,
                uv: [10.5, 20.0]
            }
        );
        assert_eq!(
            r2.edits[3],
            ListedEdit::Unknown(serde::de::IgnoredAny),
            "a newer kind does not break the list"
        );
        assert_eq!(
            r2.latest_review.as_ref().map(|r| r.reviewer.as_str()),
            Some("bo")
        );
        assert_eq!(page.items[1].parent, None);
        assert!(!page.items[1].is_approved());
    }

    #[test]
    fn edits_serialise_as_the_contract_tags_them() {
        let edits = vec![
            Edit::TrajectoryPoint {
                view: 1,
                step: 7,
                uv: [3.0, 4.0],
                spread: 0,
            },
            Edit::Gripper {
                from_step: 2,
                to_step: 5,
                gripper: 0.0,
            },
        ];
        let body = RevisionBody {
            parent: 1,
            author: "ana".into(),
            comment: None,
            edits,
        };
        let json = serde_json::to_value(&body).expect("json");
        assert_eq!(
            json,
            serde_json::json!({"parent": 1, "author": "ana", "edits": [
                {"kind": "trajectory_point", "view": 1, "step": 7, "uv": [3.0, 4.0]},
                {"kind": "gripper", "from_step": 2, "to_step": 5, "gripper": 0.0}]})
        );
        let review = ReviewBody {
            decision: "reject".into(),
            reviewer: "bo".into(),
            comment: Some("too low".into()),
            revision: 2,
        };
        assert_eq!(
            serde_json::to_value(&review).expect("json"),
            serde_json::json!({"decision":"reject","reviewer":"bo","comment":"too low","revision":2})
        );
    }

    #[test]
    fn jobs_parse_from_the_servers_shape() {
        let job: Job = serde_json::from_str(
            r#"{"id":"j1","status":"running","stage":"pointing","progress":0.3,"message":null,
                "error":null,"mode":"vlm_only","instruction_ids":["i1"],"scene_id":"s1",
                "attempts":1,"max_attempts":3,"cancel_requested":false,"created_at":"t",
                "updated_at":"t","started_at":null,"finished_at":null,
                "revision":null,"review_status":null}"#,
        )
        .expect("job");
        assert_eq!(job.mode, Mode::VlmOnly);
        assert!(!job.is_finished());
        assert_eq!(job.revision, None);
    }
}

/// A refinement of a job (`/api/jobs/{id}/refinements/{n}`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct Refinement {
    pub job_id: String,
    pub n: u32,
    pub status: String,
    #[serde(default)]
    pub progress: f64,
    #[serde(default)]
    pub message: Option<String>,
    #[serde(default)]
    pub error: Option<String>,
    pub settings: RefinementSettings,
    #[serde(default)]
    pub curve: Vec<CurvePoint>,
    #[serde(default)]
    pub report: Option<RefinementReport>,
    #[serde(default)]
    pub policy_url: Option<String>,
    #[serde(default)]
    pub dataset_url: Option<String>,
}

impl Refinement {
    pub fn is_finished(&self) -> bool {
        is_final(&self.status)
    }
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct RefinementSettings {
    pub task: String,
    pub steps: u64,
    #[serde(default)]
    pub seeds: Vec<u64>,
    #[serde(default)]
    pub eval_seeds: Vec<u64>,
}

/// One evaluation on the held-back layouts.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct CurvePoint {
    pub method: String,
    pub env_steps: u64,
    pub success_rate: f64,
}

/// The success rates of a finished refinement.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct RefinementReport {
    pub open_loop: f64,
    pub bc: f64,
    pub td3: f64,
    pub td3_bc: f64,
}
