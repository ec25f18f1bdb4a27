//! What the OpenAI reasoner asks for and how it reads the answers: the strict JSON schema of
//! each stage, and the readers that turn an answer (already parsed as JSON) into the stage's
//! output — in the original images' pixels — or say what in it breaks the schema
//! ([`SchemaProblem`], which is sent back to the model for its one repair round).

use crossinstruct_core::domain::Quaternion;
use crossinstruct_core::trajectory::interpolate_orientations;
use serde_json::{Value, json};

use crate::backend::{
    DrawingOut, Exemplar, KeypointHints, KeypointSpec, OrientingOut, ReasoningOut, Role,
};
use crate::imaging::Scale;

/// What in an answer breaks the schema, in words the model can act on. Pixel coordinates are
/// the sent (downscaled) image's.
#[derive(Debug, thiserror::Error)]
pub enum SchemaProblem {
    /// The message is not JSON at all. (The parser's message is part of the text, so it is not
    /// also the `source`.)
    #[error("the answer is not JSON ({0})")]
    NotJson(serde_json::Error),
    /// `keypoints`, `trajectories` or `keyframes` is missing or not an array.
    #[error("`{0}` must be an array")]
    NotAnArray(&'static str),
    #[error("`keypoints` is empty: name at least one keypoint")]
    NoKeypoints,
    #[error("keypoints[{0}].label must be a non-empty string")]
    BadLabel(usize),
    #[error("keypoints[{0}].instruction_uv must be [u, v] or null")]
    BadInstructionUv(usize),
    #[error(
        "keypoints[{keypoint}].instruction_uv {uv:?} lies outside the {width}×{height} instruction image"
    )]
    InstructionUvOutside {
        keypoint: usize,
        uv: [f64; 2],
        width: f64,
        height: f64,
    },
    #[error("trajectories[{0}].view must be an integer")]
    BadView(usize),
    #[error("trajectories[{trajectory}].view = {view}, but there are only {views} views")]
    NoSuchView {
        trajectory: usize,
        view: usize,
        views: usize,
    },
    #[error("trajectories[{0}].points must be an array")]
    BadPoints(usize),
    #[error("trajectories[{trajectory}] has {points} points; at least 2 are needed")]
    TooFewPoints { trajectory: usize, points: usize },
    #[error("trajectories[{trajectory}].points[{point}] must be [u, v]")]
    BadPoint { trajectory: usize, point: usize },
    #[error(
        "trajectories[{trajectory}].points[{point}] = {uv:?} is far outside the {width}×{height} image"
    )]
    PointFarOutside {
        trajectory: usize,
        point: usize,
        uv: [f64; 2],
        width: f64,
        height: f64,
    },
    #[error("no trajectory for view(s) {0:?}: give one per view")]
    MissingViews(Vec<usize>),
    #[error("`keyframes` is empty")]
    NoKeyframes,
    #[error("keyframes[{0}].t must be a step index")]
    BadStep(usize),
    #[error("keyframes[{keyframe}].t = {t} but the path has {steps} steps")]
    NoSuchStep {
        keyframe: usize,
        t: usize,
        steps: usize,
    },
    #[error("keyframes[{0}].orientation must be [x, y, z, w]")]
    BadOrientation(usize),
    #[error("keyframes[{0}].orientation must be 4 numbers of a non-zero quaternion")]
    ZeroOrientation(usize),
    #[error("keyframes[{0}].gripper must be a number")]
    BadGripper(usize),
    #[error("keyframes[{keyframe}].gripper = {gripper} must be between 0 and 1")]
    GripperOutOfRange { keyframe: usize, gripper: f64 },
}

fn uv_of(v: &Value) -> Option<[f64; 2]> {
    let a = v.as_array()?;
    if a.len() != 2 {
        return None;
    }
    let p = [a[0].as_f64()?, a[1].as_f64()?];
    p.iter().all(|x| x.is_finite()).then_some(p)
}

/// Reads the reasoning stage's answer (already parsed as JSON) into keypoints, or says what in
/// it breaks the schema. `instruction_size` is the size of the instruction image as sent;
/// `scale` maps it back to the original.
pub fn parse_reasoning(
    v: &Value,
    instruction_size: (f64, f64),
    scale: &Scale,
) -> Result<ReasoningOut, SchemaProblem> {
    let (iw, ih) = instruction_size;
    let ins_scale = scale;
    let kps = v
        .get("keypoints")
        .and_then(Value::as_array)
        .ok_or(SchemaProblem::NotAnArray("keypoints"))?;
    if kps.is_empty() {
        return Err(SchemaProblem::NoKeypoints);
    }
    let mut out = Vec::new();
    for (i, k) in kps.iter().enumerate() {
        let label = k
            .get("label")
            .and_then(Value::as_str)
            .filter(|l| !l.trim().is_empty())
            .ok_or(SchemaProblem::BadLabel(i))?;
        let role = match k.get("role").and_then(Value::as_str).unwrap_or("object") {
            "target" => Role::Target,
            "start" => Role::Start,
            "via" => Role::Via,
            _ => Role::Object,
        };
        let mut hints = KeypointHints {
            role,
            ..KeypointHints::default()
        };
        match k.get("instruction_uv") {
            None | Some(Value::Null) => {}
            Some(uv) => {
                let p = uv_of(uv).ok_or(SchemaProblem::BadInstructionUv(i))?;
                if p[0] < -1.0 || p[1] < -1.0 || p[0] > iw || p[1] > ih {
                    return Err(SchemaProblem::InstructionUvOutside {
                        keypoint: i,
                        uv: p,
                        width: iw,
                        height: ih,
                    });
                }
                let orig = ins_scale.to_original(p);
                hints.instruction_uv = Some(orig);
                // Lets the built-in pointer use the patch there as an exemplar.
                hints.exemplar = Some(Exemplar {
                    instruction: 0,
                    uv: orig,
                    radius_px: 14.0 * ins_scale.factor[0].max(1.0),
                    outline: None,
                });
            }
        }
        out.push(KeypointSpec {
            label: label.trim().to_string(),
            hints,
            metadata: Default::default(),
        });
    }
    let task = v
        .get("task")
        .and_then(Value::as_str)
        .unwrap_or("")
        .to_string();
    Ok(ReasoningOut {
        keypoints: out,
        program: None,
        notes: json!({"task": task}),
    })
}

/// Reads the drawing stage's answer: one trajectory per view, in the original views' pixels.
/// `views` holds each view's scale and its size as sent; `keypoints` is how many keypoints the
/// plan has (the answer draws none of them).
pub fn parse_drawing(
    v: &Value,
    views: &[(Scale, f64, f64)],
    keypoints: usize,
) -> Result<DrawingOut, SchemaProblem> {
    let m = views.len();
    let trs = v
        .get("trajectories")
        .and_then(Value::as_array)
        .ok_or(SchemaProblem::NotAnArray("trajectories"))?;
    let mut out: Vec<Option<Vec<[f64; 2]>>> = vec![None; m];
    for (i, t) in trs.iter().enumerate() {
        let view = t
            .get("view")
            .and_then(Value::as_u64)
            .ok_or(SchemaProblem::BadView(i))? as usize;
        if view >= m {
            return Err(SchemaProblem::NoSuchView {
                trajectory: i,
                view,
                views: m,
            });
        }
        let pts = t
            .get("points")
            .and_then(Value::as_array)
            .ok_or(SchemaProblem::BadPoints(i))?;
        if pts.len() < 2 {
            return Err(SchemaProblem::TooFewPoints {
                trajectory: i,
                points: pts.len(),
            });
        }
        let (s, w, h) = views[view];
        let mut line = Vec::with_capacity(pts.len());
        for (j, p) in pts.iter().enumerate() {
            let p = uv_of(p).ok_or(SchemaProblem::BadPoint {
                trajectory: i,
                point: j,
            })?;
            if p[0] < -w * 0.5 || p[1] < -h * 0.5 || p[0] > w * 1.5 || p[1] > h * 1.5 {
                return Err(SchemaProblem::PointFarOutside {
                    trajectory: i,
                    point: j,
                    uv: p,
                    width: w,
                    height: h,
                });
            }
            line.push(s.to_original(p));
        }
        out[view] = Some(line);
    }
    let missing: Vec<usize> = (0..m).filter(|v| out[*v].is_none()).collect();
    if !missing.is_empty() {
        return Err(SchemaProblem::MissingViews(missing));
    }
    Ok(DrawingOut {
        trajectories_2d: out.into_iter().flatten().collect(),
        keypoint_pixels: vec![None; keypoints],
        motion: None,
        notes: json!({}),
    })
}

/// Reads the orienting stage's answer: keyframes, interpolated to an orientation and a gripper
/// value for each of the `steps` steps.
pub fn parse_orienting(v: &Value, steps: usize) -> Result<OrientingOut, SchemaProblem> {
    let h = steps;
    let kf = v
        .get("keyframes")
        .and_then(Value::as_array)
        .ok_or(SchemaProblem::NotAnArray("keyframes"))?;
    if kf.is_empty() {
        return Err(SchemaProblem::NoKeyframes);
    }
    let mut keys: Vec<(f64, Quaternion, f64)> = Vec::new();
    for (i, k) in kf.iter().enumerate() {
        let t = k
            .get("t")
            .and_then(Value::as_u64)
            .ok_or(SchemaProblem::BadStep(i))? as usize;
        if t >= h {
            return Err(SchemaProblem::NoSuchStep {
                keyframe: i,
                t,
                steps: h,
            });
        }
        let q = k
            .get("orientation")
            .and_then(Value::as_array)
            .ok_or(SchemaProblem::BadOrientation(i))?;
        let q: Vec<f64> = q.iter().filter_map(Value::as_f64).collect();
        if q.len() != 4 || q.iter().map(|v| v * v).sum::<f64>().sqrt() < 1e-6 {
            return Err(SchemaProblem::ZeroOrientation(i));
        }
        let g = k
            .get("gripper")
            .and_then(Value::as_f64)
            .ok_or(SchemaProblem::BadGripper(i))?;
        if !(0.0..=1.0).contains(&g) {
            return Err(SchemaProblem::GripperOutOfRange {
                keyframe: i,
                gripper: g,
            });
        }
        keys.push((t as f64, [q[0], q[1], q[2], q[3]], g));
    }
    keys.sort_by(|a, b| a.0.total_cmp(&b.0));
    let orientations =
        interpolate_orientations(&keys.iter().map(|k| (k.0, k.1)).collect::<Vec<_>>(), h);
    let gripper = (0..h)
        .map(|t| {
            keys.iter()
                .rev()
                .find(|k| k.0 <= t as f64)
                .unwrap_or(&keys[0])
                .2
        })
        .collect();
    Ok(OrientingOut {
        orientations,
        gripper,
    })
}

pub fn reasoning_schema() -> Value {
    json!({
        "type": "object",
        "properties": {
            "task": {"type": "string"},
            "keypoints": {"type": "array", "items": {
                "type": "object",
                "properties": {
                    "label": {"type": "string"},
                    "role": {"type": "string"},
                    "instruction_uv": {"type": ["array", "null"], "items": {"type": "number"}}
                },
                "required": ["label", "role", "instruction_uv"],
                "additionalProperties": false
            }}
        },
        "required": ["task", "keypoints"],
        "additionalProperties": false
    })
}

pub fn drawing_schema() -> Value {
    json!({
        "type": "object",
        "properties": {
            "trajectories": {"type": "array", "items": {
                "type": "object",
                "properties": {
                    "view": {"type": "integer"},
                    "points": {"type": "array", "items": {"type": "array", "items": {"type": "number"}}}
                },
                "required": ["view", "points"],
                "additionalProperties": false
            }}
        },
        "required": ["trajectories"],
        "additionalProperties": false
    })
}

pub fn orienting_schema() -> Value {
    json!({
        "type": "object",
        "properties": {
            "keyframes": {"type": "array", "items": {
                "type": "object",
                "properties": {
                    "t": {"type": "integer"},
                    "orientation": {"type": "array", "items": {"type": "number"}},
                    "gripper": {"type": "number"}
                },
                "required": ["t", "orientation", "gripper"],
                "additionalProperties": false
            }}
        },
        "required": ["keyframes"],
        "additionalProperties": false
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn problem<T>(read: Result<T, SchemaProblem>) -> String {
        read.err().expect("a schema problem").to_string()
    }

    #[test]
    fn a_problem_says_where_in_the_answer_it_is() {
        let one = Scale { factor: [1.0, 1.0] };
        let size = (640.0, 480.0);
        assert_eq!(
            problem(parse_reasoning(&json!({"keypoints": 3}), size, &one)),
            "`keypoints` must be an array"
        );
        let outside = json!({"keypoints": [{"label": "cup", "instruction_uv": [700.5, 2]}]});
        assert_eq!(
            problem(parse_reasoning(&outside, size, &one)),
            "keypoints[0].instruction_uv [700.5, 2.0] lies outside the 640×480 instruction image"
        );
        let views = [(one, 320.0, 240.0); 2];
        let drawn =
            |trajectories: Value| parse_drawing(&json!({"trajectories": trajectories}), &views, 1);
        assert_eq!(
            problem(drawn(json!([{"view": 2, "points": []}]))),
            "trajectories[0].view = 2, but there are only 2 views"
        );
        assert_eq!(
            problem(drawn(json!([{"view": 0, "points": [[0, 0], [999, 0]]}]))),
            "trajectories[0].points[1] = [999.0, 0.0] is far outside the 320×240 image"
        );
        assert_eq!(
            problem(drawn(json!([{"view": 1, "points": [[0, 0], [9, 0]]}]))),
            "no trajectory for view(s) [0]: give one per view"
        );
        let keyframe = |t: u64, gripper: f64| {
            parse_orienting(
                &json!({"keyframes": [{"t": t, "orientation": [0, 0, 0, 1], "gripper": gripper}]}),
                5,
            )
        };
        assert_eq!(
            problem(keyframe(5, 0.0)),
            "keyframes[0].t = 5 but the path has 5 steps"
        );
        assert_eq!(
            problem(keyframe(0, 1.5)),
            "keyframes[0].gripper = 1.5 must be between 0 and 1"
        );
        assert_eq!(keyframe(0, 1.0).unwrap().gripper, vec![1.0; 5]);
    }
}
