//! ROS 2 messages, field for field: `nav_msgs/msg/Path` (a `PoseStamped` per step) and
//! `trajectory_msgs/msg/MultiDOFJointTrajectory` (one `end_effector` joint, a `Transform` and a
//! `Twist` velocity per point). Times come from the step lengths at the configured speeds.

use crossinstruct_core::plan::Plan;
use serde_json::{Value, json};

use super::{ExportOptions, MIN_STEP_SECONDS, RosMessage, rotation_between};

/// The joint the multi-DOF trajectory moves: the end effector as a whole.
pub const JOINT_NAME: &str = "end_effector";

/// `builtin_interfaces/msg/Time` and `Duration` share this shape: whole seconds and the rest in
/// nanoseconds (0 ≤ nanosec < 10⁹).
fn time(seconds: f64) -> Value {
    let total_ns = (seconds.max(0.0) * 1e9).round() as u64;
    json!({ "sec": (total_ns / 1_000_000_000) as i64, "nanosec": total_ns % 1_000_000_000 })
}

fn vector3(v: [f64; 3]) -> Value {
    json!({ "x": v[0], "y": v[1], "z": v[2] })
}

fn quaternion(q: [f64; 4]) -> Value {
    let q = crossinstruct_core::trajectory::normalize_quaternion(q);
    json!({ "x": q[0], "y": q[1], "z": q[2], "w": q[3] })
}

/// Seconds from the start at each step: each step lasts long enough to cover its distance at
/// `speed` and its rotation at `angular_speed`, and at least [`MIN_STEP_SECONDS`].
pub fn times_from_start(plan: &Plan, options: &ExportOptions) -> Vec<f64> {
    let mut t = 0.0;
    let mut out = Vec::with_capacity(plan.waypoints.len());
    for (i, w) in plan.waypoints.iter().enumerate() {
        if i > 0 {
            let prev = &plan.waypoints[i - 1];
            let d = (0..3)
                .map(|k| (w.mean[k] - prev.mean[k]).powi(2))
                .sum::<f64>()
                .sqrt();
            let angle = rotation_between(prev.orientation, w.orientation).norm();
            t += (d / options.speed)
                .max(angle / options.angular_speed)
                .max(MIN_STEP_SECONDS);
        }
        out.push(t);
    }
    out
}

fn header(frame_id: &str, seconds: f64) -> Value {
    json!({ "stamp": time(seconds), "frame_id": frame_id })
}

pub fn path(plan: &Plan, options: &ExportOptions, times: &[f64]) -> Value {
    let poses: Vec<Value> = plan
        .waypoints
        .iter()
        .zip(times)
        .map(|(w, &t)| {
            json!({
                "header": header(&options.frame_id, t),
                "pose": { "position": vector3(w.mean), "orientation": quaternion(w.orientation) },
            })
        })
        .collect();
    json!({ "header": header(&options.frame_id, 0.0), "poses": poses })
}

pub fn multi_dof(plan: &Plan, options: &ExportOptions, times: &[f64]) -> Value {
    let n = plan.waypoints.len();
    let points: Vec<Value> = (0..n)
        .map(|i| {
            let w = &plan.waypoints[i];
            // Central differences inside; the arm starts and ends at rest.
            let (linear, angular) = if i == 0 || i + 1 == n {
                ([0.0; 3], [0.0; 3])
            } else {
                let (a, b) = (&plan.waypoints[i - 1], &plan.waypoints[i + 1]);
                let dt = (times[i + 1] - times[i - 1]).max(f64::EPSILON);
                let omega = rotation_between(a.orientation, b.orientation) / dt;
                (
                    [0, 1, 2].map(|k| (b.mean[k] - a.mean[k]) / dt),
                    [omega.x, omega.y, omega.z],
                )
            };
            json!({
                "transforms": [{ "translation": vector3(w.mean), "rotation": quaternion(w.orientation) }],
                "velocities": [{ "linear": vector3(linear), "angular": vector3(angular) }],
                "accelerations": [],
                "time_from_start": time(times[i]),
            })
        })
        .collect();
    json!({
        "header": header(&options.frame_id, 0.0),
        "joint_names": [JOINT_NAME],
        "points": points,
    })
}

pub fn messages(plan: &Plan, options: &ExportOptions) -> Value {
    let times = times_from_start(plan, options);
    match options.message {
        RosMessage::Path => path(plan, options, &times),
        RosMessage::MultiDof => multi_dof(plan, options, &times),
        RosMessage::Both => json!({
            "path": path(plan, options, &times),
            "trajectory": multi_dof(plan, options, &times),
        }),
    }
}
