//! The OpenAI-compatible reasoner and the Molmo pointer against a local mock server that speaks
//! the chat-completions protocol with recorded answers (from the coffee-push fixture's truth):
//! the full five-stage path, retries, refusals, truncation, schema repair, Molmo's no-point and
//! out-of-range answers, the cache, and that keys and image bytes never reach the transcript.

mod common;

use std::sync::Arc;
use std::time::Duration;

use common::mock::*;
use common::*;
use crossinstruct_core::plan::{Mode, Stage};
use crossinstruct_pipeline::{JobInput, Pipeline, PipelineError};
use serde_json::{Value, json};

async fn setup() -> (Arc<Mock>, Pipeline, JobInput) {
    let input = job(TASK, SEED, Mode::Crossinstruct);
    let mock = Arc::new(recorded(&input, Duration::ZERO));
    let base = start(mock.clone()).await;
    (mock, Pipeline::new(config(&base)).unwrap(), input)
}

fn count(mock: &Mock, key: &str) -> usize {
    mock.requests
        .lock()
        .unwrap()
        .iter()
        .filter(|r| r.0 == key)
        .count()
}

fn queue(mock: &Mock, key: &str, replies: Vec<Reply>) {
    mock.queued
        .lock()
        .unwrap()
        .insert(key.into(), replies.into());
}

#[tokio::test]
async fn full_five_stage_path_with_openai_reasoner_and_molmo_pointer() {
    let (mock, pipeline, input) = setup().await;
    let sink = Sink::default();
    let plan = pipeline.run(&input, &sink).await.unwrap();
    assert_eq!(plan.backends.reasoner, "openai:o3");
    assert_eq!(plan.backends.pointer, "molmo:allenai/Molmo-7B-D-0924");
    // Molmo's percent answers come back as the truth pixels.
    for (k, name) in [(0, "mug"), (1, "goal")] {
        for v in 0..2 {
            let px = plan.keypoints[k].pixels[v].expect("pointed");
            assert!(
                dist2(px.uv, truth_pixel(name, v)) < 0.05,
                "{name} view {v}: {:?}",
                px.uv
            );
        }
        let pos = plan.keypoints[k].position.expect("lifted");
        assert!(dist(pos, truth_point(TASK, SEED, name)) < 1e-3);
    }
    // The drawn trajectories, scaled back from 320 px exactly, lift to the truth plan's ends.
    let t = json(&fixtures().join(TASK).join(SEED).join("truth.json"));
    let wp = t["plan"]["waypoints"].as_array().unwrap();
    let pos = |w: &Value| -> [f64; 3] { [0, 1, 2].map(|k| w["position"][k].as_f64().unwrap()) };
    assert!(
        dist(plan.waypoints[0].mean, pos(&wp[0])) < 0.003,
        "{:?}",
        plan.waypoints[0].mean
    );
    assert!(dist(plan.waypoints[49].mean, pos(&wp[3])) < 0.003);
    assert_eq!(plan.waypoints[19].gripper, 0.0);
    assert_eq!(plan.waypoints[20].gripper, 1.0);
    // Requests: strict schemas, o-series token field, no temperature, key in the header only.
    let requests = mock.requests.lock().unwrap();
    assert_eq!(
        requests
            .iter()
            .filter(|r| r.0.starts_with("point:"))
            .count(),
        4
    );
    for (key, body, auth) in requests.iter() {
        if key.starts_with("point:") {
            assert_eq!(auth, &None);
            continue;
        }
        assert_eq!(auth.as_deref(), Some(format!("Bearer {KEY}").as_str()));
        assert_eq!(body["response_format"]["type"], "json_schema");
        assert_eq!(body["response_format"]["json_schema"]["strict"], true);
        assert!(body.get("max_completion_tokens").is_some() && body.get("temperature").is_none());
    }
    drop(requests);
    // The transcript: every stage, images by hash, never the key or image bytes.
    let text = serde_json::to_string(&plan.transcript).unwrap();
    assert!(!text.contains(KEY));
    assert!(!text.contains("data:image"));
    assert!(text.contains("image_sha256"));
    for s in Stage::ALL {
        assert!(
            plan.transcript.iter().any(|e| e.stage == s),
            "no transcript for {s:?}"
        );
    }
    assert_eq!(
        plan.transcript
            .iter()
            .filter(|e| e.stage == Stage::Pointing)
            .count(),
        4
    );
}

#[tokio::test]
async fn identical_calls_are_answered_from_the_cache_unless_disabled() {
    let (mock, pipeline, mut input) = setup().await;
    pipeline.run(&input, &Sink::default()).await.unwrap();
    let first = mock.requests.lock().unwrap().len();
    let again = pipeline.run(&input, &Sink::default()).await.unwrap();
    assert_eq!(
        mock.requests.lock().unwrap().len(),
        first,
        "second run hit the server"
    );
    assert!(
        again
            .transcript
            .iter()
            .filter(|e| e.backend != "core-lifter:optimal")
            .all(|e| e.cached)
    );
    input.options.use_cache = false;
    let fresh = pipeline.run(&input, &Sink::default()).await.unwrap();
    assert_eq!(mock.requests.lock().unwrap().len(), 2 * first);
    assert!(fresh.transcript.iter().all(|e| !e.cached));
}

#[tokio::test]
async fn a_429_then_200_is_retried_and_succeeds() {
    let (mock, pipeline, input) = setup().await;
    queue(
        &mock,
        "reasoning",
        vec![(429, json!({"error": {"message": "rate limited"}}))],
    );
    pipeline.run(&input, &Sink::default()).await.unwrap();
    assert_eq!(count(&mock, "reasoning"), 2);
}

#[tokio::test]
async fn three_500s_fail_transiently_with_the_reason() {
    let (mock, pipeline, input) = setup().await;
    let e500 = (500, json!({"error": {"message": "model overloaded"}}));
    queue(&mock, "reasoning", vec![e500.clone(), e500.clone(), e500]);
    match pipeline.run(&input, &Sink::default()).await {
        Err(PipelineError::Transient(m)) => {
            assert!(
                m.contains("3 attempts")
                    && m.contains("HTTP 500")
                    && m.contains("model overloaded"),
                "{m}"
            );
            assert!(!m.contains(KEY));
        }
        other => panic!(
            "expected a transient failure, got {:?}",
            other.map(|p| p.waypoints.len())
        ),
    }
    assert_eq!(count(&mock, "reasoning"), 3);
}

#[tokio::test]
async fn other_4xx_are_not_retried() {
    let (mock, pipeline, input) = setup().await;
    queue(
        &mock,
        "reasoning",
        vec![(401, json!({"error": {"message": "invalid api key"}}))],
    );
    match pipeline.run(&input, &Sink::default()).await {
        Err(PipelineError::Permanent(m)) => assert!(
            m.contains("HTTP 401") && m.contains("invalid api key"),
            "{m}"
        ),
        other => panic!(
            "expected a permanent failure, got {:?}",
            other.map(|p| p.waypoints.len())
        ),
    }
    assert_eq!(count(&mock, "reasoning"), 1);
}

#[tokio::test]
async fn malformed_json_gets_one_repair_round_then_fails() {
    let (mock, pipeline, input) = setup().await;
    // Repaired: the second answer is good.
    queue(
        &mock,
        "reasoning",
        vec![(
            200,
            completion("{\"task\": \"x\", \"keypoints\": [", "stop"),
        )],
    );
    pipeline.run(&input, &Sink::default()).await.unwrap();
    assert_eq!(count(&mock, "reasoning"), 2);
    let last = mock
        .requests
        .lock()
        .unwrap()
        .iter()
        .rev()
        .find(|r| r.0 == "reasoning")
        .unwrap()
        .1
        .clone();
    let msgs = last["messages"].as_array().unwrap();
    assert!(
        msgs.last().unwrap()["content"]
            .as_str()
            .unwrap()
            .contains("does not match the required JSON schema")
    );
    // Broken twice: a clear failure (and broken answers are not cached).
    let mut input = input;
    input.options.use_cache = false;
    let bad = (200, completion("{\"keypoints\": 3}", "stop"));
    queue(&mock, "reasoning", vec![bad.clone(), bad]);
    match pipeline.run(&input, &Sink::default()).await {
        Err(PipelineError::Permanent(m)) => assert!(
            m.contains("broke the schema twice") && m.contains("keypoints"),
            "{m}"
        ),
        other => panic!(
            "expected a permanent failure, got {:?}",
            other.map(|p| p.waypoints.len())
        ),
    }
}

#[tokio::test]
async fn a_refusal_fails_with_its_message() {
    let (mock, pipeline, input) = setup().await;
    let refusal = json!({"choices": [{"index": 0, "message": {"role": "assistant", "content": null, "refusal": "I can't help with that."}, "finish_reason": "stop"}]});
    queue(&mock, "drawing", vec![(200, refusal)]);
    match pipeline.run(&input, &Sink::default()).await {
        Err(PipelineError::Permanent(m)) => assert!(
            m.contains("refused") && m.contains("I can't help with that."),
            "{m}"
        ),
        other => panic!(
            "expected a permanent failure, got {:?}",
            other.map(|p| p.waypoints.len())
        ),
    }
}

#[tokio::test]
async fn a_truncated_answer_fails_saying_so() {
    let (mock, pipeline, input) = setup().await;
    queue(
        &mock,
        "orienting",
        vec![(
            200,
            completion("{\"keyframes\": [{\"t\": 0, \"orient", "length"),
        )],
    );
    match pipeline.run(&input, &Sink::default()).await {
        Err(PipelineError::Permanent(m)) => {
            assert!(m.contains("cut off") && m.contains("length"), "{m}")
        }
        other => panic!(
            "expected a permanent failure, got {:?}",
            other.map(|p| p.waypoints.len())
        ),
    }
}

#[tokio::test]
async fn molmo_with_no_point_or_x_150_means_not_visible() {
    let (mock, pipeline, input) = setup().await;
    mock.points.lock().unwrap().insert(
        ("the red marker".into(), 1),
        "I don't see a red marker.".into(),
    );
    mock.points.lock().unwrap().insert(
        ("the mug".into(), 1),
        r#"<point x="150" y="40" alt="the mug">the mug</point>"#.into(),
    );
    let plan = pipeline.run(&input, &Sink::default()).await.unwrap();
    assert!(plan.keypoints[0].pixels[0].is_some());
    assert_eq!(plan.keypoints[0].pixels[1], None, "x=150 is discarded");
    assert_eq!(plan.keypoints[1].pixels[1], None, "no point: not visible");
    assert_eq!(
        plan.keypoints[0].position, None,
        "seen in one view only: not lifted"
    );
    let pointing: Vec<_> = plan
        .transcript
        .iter()
        .filter(|e| e.stage == Stage::Pointing)
        .collect();
    assert!(pointing.iter().any(|e| e.response["visible"] == false
        && e.response["content"].as_str().unwrap().contains("150")));
}

#[tokio::test]
async fn pointing_calls_run_concurrently() {
    let input = job(TASK, SEED, Mode::Crossinstruct);
    let mock = Arc::new(recorded(&input, Duration::from_millis(150)));
    let base = start(mock.clone()).await;
    let pipeline = Pipeline::new(config(&base)).unwrap();
    let plan = pipeline.run(&input, &Sink::default()).await.unwrap();
    let pointing_ms: Vec<f64> = plan
        .transcript
        .iter()
        .filter(|e| e.stage == Stage::Pointing)
        .map(|e| e.duration_ms)
        .collect();
    assert_eq!(pointing_ms.len(), 4);
    // Four 150 ms calls in parallel, not 600 ms in a row: the stage's span is checked from the
    // progress the sink would see, but the calls' own durations must each be about one call.
    assert!(pointing_ms.iter().all(|d| *d >= 150.0));
    let started = std::time::Instant::now();
    let _ = pipeline
        .run(
            &JobInput {
                options: crossinstruct_pipeline::PlanOptions {
                    use_cache: false,
                    ..Default::default()
                },
                ..input.clone()
            },
            &Sink::default(),
        )
        .await
        .unwrap();
    // 3 reasoner calls + 1 round of pointing = 4 × 150 ms on the critical path; serial pointing
    // would add 450 ms more.
    assert!(
        started.elapsed() < Duration::from_millis(4 * 150 + 400),
        "took {:?}",
        started.elapsed()
    );
}
