//! The JSON shapes of the server's API (DESIGN §5) as the UI reads them, and the wording of
//! problems for people. Geometry comes as core's own types; everything else is parsed leniently
//! (unknown fields ignored) so a newer server does not break an older page.

use crossinstruct_core::camera::CameraCalibration;
use crossinstruct_core::domain::{Stroke, TextLabel, Workspace};
use crossinstruct_core::plan::Mode;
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
}

impl Job {
    pub fn is_finished(&self) -> bool {
        matches!(self.status.as_str(), "succeeded" | "failed" | "cancelled")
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

/// `POST /api/jobs/{id}/reviews` body.
#[derive(Debug, Clone, Serialize)]
pub struct ReviewBody {
    pub decision: String,
    pub reviewer: String,
    pub comment: String,
}

/// A recorded review (issue 7's shape: extra fields are ignored).
#[derive(Debug, Clone, Deserialize)]
pub struct Review {
    #[serde(default)]
    pub decision: String,
    #[serde(default)]
    pub reviewer: String,
    #[serde(default)]
    pub comment: String,
    #[serde(default)]
    pub created_at: String,
}

/// The review history, whether the server answers a list or a `{items}` page.
pub fn parse_reviews(text: &str) -> Result<Vec<Review>, serde_json::Error> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Either {
        List(Vec<Review>),
        Page { items: Vec<Review> },
        Wrapped { reviews: Vec<Review> },
    }
    Ok(match serde_json::from_str::<Either>(text)? {
        Either::List(v) | Either::Page { items: v } | Either::Wrapped { reviews: v } => v,
    })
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
    fn reviews_parse_in_either_shape() {
        let one = r#"{"decision":"approve","reviewer":"ana","comment":"ok","id":"r1"}"#;
        assert_eq!(parse_reviews(&format!("[{one}]")).expect("list").len(), 1);
        let page = parse_reviews(&format!(r#"{{"items":[{one},{one}],"next_cursor":null}}"#));
        assert_eq!(page.expect("page").len(), 2);
        assert!(parse_reviews("{}").is_err());
    }

    #[test]
    fn jobs_parse_from_the_servers_shape() {
        let job: Job = serde_json::from_str(
            r#"{"id":"j1","status":"running","stage":"pointing","progress":0.3,"message":null,
                "error":null,"mode":"vlm_only","instruction_ids":["i1"],"scene_id":"s1",
                "attempts":1,"max_attempts":3,"cancel_requested":false,"created_at":"t",
                "updated_at":"t","started_at":null,"finished_at":null}"#,
        )
        .expect("job");
        assert_eq!(job.mode, Mode::VlmOnly);
        assert!(!job.is_finished());
    }
}
