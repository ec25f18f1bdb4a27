//! Fuzzing of what the pipeline reads from the network: Molmo's point text and the OpenAI
//! reasoner's reply (its envelope and the reasoning answer inside). A bounded number of proptest
//! cases per parser run in the test suite (`PROPTEST_CASES` raises it). Whatever a backend
//! sends is either read into values within their ranges or refused with a message — never a
//! panic.

use crossinstruct_pipeline::http::message_content;
use crossinstruct_pipeline::imaging::Scale;
use crossinstruct_pipeline::molmo::parse_points;
use crossinstruct_pipeline::openai::parse_reasoning;
use proptest::prelude::*;
use serde_json::{Value, json};

fn config() -> ProptestConfig {
    ProptestConfig {
        cases: std::env::var("PROPTEST_CASES")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(1000),
        ..ProptestConfig::default()
    }
}

/// Text made of the pieces a points answer is built from, in any order.
fn point_text() -> impl Strategy<Value = String> {
    let piece = prop_oneof![
        Just("<point".to_string()),
        Just("<points".to_string()),
        Just(">".to_string()),
        Just("</point>".to_string()),
        Just(" x=\"".to_string()),
        Just(" y=\"".to_string()),
        Just(" x1=\"".to_string()),
        Just(" y1=\"".to_string()),
        Just(" x2=\"".to_string()),
        Just(" y2=\"".to_string()),
        Just("\"".to_string()),
        Just(" alt=\"".to_string()),
        (-1e4f64..1e4).prop_map(|v| format!("{v}")),
        Just("NaN".to_string()),
        Just("inf".to_string()),
        Just("1e999".to_string()),
        ".{0,8}",
    ];
    proptest::collection::vec(piece, 0..40).prop_map(|parts| parts.concat())
}

/// JSON values of any shape, a few levels deep.
fn any_json() -> impl Strategy<Value = Value> {
    let leaf = prop_oneof![
        Just(Value::Null),
        any::<bool>().prop_map(Value::Bool),
        (-1e6f64..1e6).prop_map(|v| json!(v)),
        any::<i64>().prop_map(|v| json!(v)),
        ".{0,20}".prop_map(Value::String),
    ];
    leaf.prop_recursive(4, 64, 8, |inner| {
        prop_oneof![
            proptest::collection::vec(inner.clone(), 0..6).prop_map(Value::Array),
            proptest::collection::btree_map(
                prop_oneof![
                    Just("keypoints".to_string()),
                    Just("label".to_string()),
                    Just("role".to_string()),
                    Just("instruction_uv".to_string()),
                    Just("task".to_string()),
                    Just("choices".to_string()),
                    Just("message".to_string()),
                    Just("content".to_string()),
                    Just("refusal".to_string()),
                    Just("finish_reason".to_string()),
                    "[a-z]{1,6}",
                ],
                inner,
                0..6
            )
            .prop_map(|m| Value::Object(m.into_iter().collect())),
        ]
    })
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn molmo_points_are_percentages_whatever_the_text(text in point_text()) {
        for p in parse_points(&text) {
            prop_assert!(p.iter().all(|v| v.is_finite() && (0.0..=100.0).contains(v)), "{text:?} gave {p:?}");
        }
    }

    #[test]
    fn molmo_points_survive_arbitrary_unicode(text in ".{0,400}") {
        let _ = parse_points(&text);
    }

    #[test]
    fn an_openai_envelope_is_read_or_refused(body in any_json()) {
        if let Err(e) = message_content(&body, "reasoner") {
            prop_assert!(!e.to_string().is_empty());
        }
    }

    #[test]
    fn a_reasoning_answer_is_read_within_the_instruction_or_refused(
        answer in any_json(),
        size in (1.0f64..2000.0, 1.0f64..2000.0),
        factor in 1.0f64..4.0,
    ) {
        let scale = Scale { factor: [factor, factor] };
        match parse_reasoning(&answer, size, &scale) {
            Ok(out) => {
                prop_assert!(!out.keypoints.is_empty());
                for k in &out.keypoints {
                    prop_assert!(!k.label.trim().is_empty());
                    if let Some(uv) = k.hints.instruction_uv {
                        // Within the image as sent, mapped back to the original.
                        prop_assert!(uv[0] >= -factor * 2.0 && uv[0] <= (size.0 + 0.5) * factor);
                        prop_assert!(uv[1] >= -factor * 2.0 && uv[1] <= (size.1 + 0.5) * factor);
                    }
                }
            }
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }

    #[test]
    fn reasoning_answers_shaped_like_the_schema_are_read_or_refused(
        labels in proptest::collection::vec(".{0,12}", 0..5),
        uvs in proptest::collection::vec(proptest::option::of((-50.0f64..700.0, -50.0f64..700.0)), 0..5),
    ) {
        let keypoints: Vec<Value> = labels
            .iter()
            .zip(uvs.iter().chain(std::iter::repeat(&None)))
            .map(|(l, uv)| json!({"label": l, "role": "object", "instruction_uv": uv.map(|(u, v)| [u, v])}))
            .collect();
        let answer = json!({"keypoints": keypoints, "task": "t"});
        let _ = parse_reasoning(&answer, (640.0, 480.0), &Scale { factor: [1.0, 1.0] });
    }
}
