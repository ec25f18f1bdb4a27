//! Plans in the formats robot stacks and learning code read unchanged: the whole plan as JSON,
//! one CSV row per step, ROS 2 `nav_msgs/Path` + `trajectory_msgs/MultiDOFJointTrajectory`
//! (JSON or YAML), RLBench end-effector-pose actions, and trajectories sampled from p(τ) as a
//! D4RL-style offline-RL dataset in a NumPy `.npz`. Pure functions from a plan to bytes: the
//! API's `/export` and `crossinstruct export` share them.

mod npz;
mod ros2;
mod yaml;

use crossinstruct_core::plan::{Backends, Mode, Plan};
use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    Json,
    Csv,
    Ros2,
    Rlbench,
    Npz,
}

impl Format {
    /// Formats a robot executes directly: these need an approved revision.
    pub fn is_robot_facing(self) -> bool {
        matches!(self, Format::Csv | Format::Ros2 | Format::Rlbench)
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Format::Json => "json",
            Format::Csv => "csv",
            Format::Ros2 => "ros2",
            Format::Rlbench => "rlbench",
            Format::Npz => "npz",
        }
    }

    pub fn parse(s: &str) -> Option<Format> {
        Some(match s {
            "json" => Format::Json,
            "csv" => Format::Csv,
            "ros2" => Format::Ros2,
            "rlbench" => Format::Rlbench,
            "npz" => Format::Npz,
            _ => return None,
        })
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Encoding {
    #[default]
    Json,
    Yaml,
}

/// Which ROS 2 message(s) to write.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum RosMessage {
    /// `{"path": nav_msgs/msg/Path, "trajectory": trajectory_msgs/msg/MultiDOFJointTrajectory}`.
    #[default]
    Both,
    /// Exactly one `nav_msgs/msg/Path`, ready for `ros2 topic pub`.
    Path,
    /// Exactly one `trajectory_msgs/msg/MultiDOFJointTrajectory`.
    MultiDof,
}

/// Everything a format may be tuned by; each field has a documented default.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportOptions {
    pub encoding: Encoding,
    pub message: RosMessage,
    /// End-effector speed used to time the ROS trajectory (m/s).
    pub speed: f64,
    /// Rotation speed used to time the ROS trajectory (rad/s).
    pub angular_speed: f64,
    pub frame_id: String,
    pub samples: usize,
    pub seed: u64,
    pub correlated: bool,
    /// Length scale of the correlated noise, in steps.
    pub length_scale: f64,
}

impl Default for ExportOptions {
    fn default() -> Self {
        ExportOptions {
            encoding: Encoding::Json,
            message: RosMessage::Both,
            speed: 0.1,
            angular_speed: 0.5,
            frame_id: "world".into(),
            samples: 100,
            seed: 0,
            correlated: false,
            length_scale: 5.0,
        }
    }
}

/// The sampled dataset is held in memory; this bounds it (rows = samples × horizon).
pub const MAX_SAMPLE_ROWS: usize = 2_000_000;
pub const MAX_SAMPLES: usize = 100_000;
/// A step of a ROS trajectory lasts at least this long, so `time_from_start` strictly increases
/// even where the arm only turns the gripper.
pub const MIN_STEP_SECONDS: f64 = 0.05;

/// An option that cannot be used; `field` names the query parameter.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{detail}")]
pub struct ExportError {
    pub field: &'static str,
    pub detail: String,
}

impl ExportOptions {
    pub fn validate(&self, plan: &Plan) -> Result<(), ExportError> {
        let bad = |field, detail: String| Err(ExportError { field, detail });
        if !(self.speed.is_finite() && self.speed > 0.0 && self.speed <= 10.0) {
            return bad(
                "speed",
                format!("speed must be in (0, 10] m/s, got {}", self.speed),
            );
        }
        if !(self.angular_speed.is_finite()
            && self.angular_speed > 0.0
            && self.angular_speed <= 50.0)
        {
            return bad(
                "angular_speed",
                format!(
                    "angular_speed must be in (0, 50] rad/s, got {}",
                    self.angular_speed
                ),
            );
        }
        let frame_ok = !self.frame_id.is_empty()
            && self.frame_id.len() <= 256
            && self
                .frame_id
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || "_/-.".contains(c));
        if !frame_ok {
            return bad(
                "frame_id",
                format!(
                    "frame_id must be 1 to 256 characters of letters, digits, `_`, `/`, `-`, `.`; got {:?}",
                    self.frame_id
                ),
            );
        }
        if !(1..=MAX_SAMPLES).contains(&self.samples) {
            return bad(
                "samples",
                format!(
                    "samples must be between 1 and {MAX_SAMPLES}, got {}",
                    self.samples
                ),
            );
        }
        let rows = self.samples.saturating_mul(plan.waypoints.len());
        if rows > MAX_SAMPLE_ROWS {
            return bad(
                "samples",
                format!(
                    "{} samples × {} steps = {rows} rows; at most {MAX_SAMPLE_ROWS} per export (ask for fewer samples)",
                    self.samples,
                    plan.waypoints.len()
                ),
            );
        }
        if !(self.length_scale.is_finite() && self.length_scale > 0.0 && self.length_scale <= 1e4) {
            return bad(
                "length_scale",
                format!(
                    "length_scale must be in (0, 10000] steps, got {}",
                    self.length_scale
                ),
            );
        }
        Ok(())
    }
}

/// Where a plan came from, carried in the JSON export so a file on disk can be traced back.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Provenance {
    /// `null` for a plan made by `crossinstruct plan` outside the server.
    pub job_id: Option<String>,
    pub revision: u32,
    pub parent_revision: Option<u32>,
    pub instruction_ids: Vec<String>,
    pub scene_id: Option<String>,
    #[schema(value_type = String)]
    pub mode: Mode,
    #[schema(value_type = Object)]
    pub backends: Backends,
    /// `pending`, `approved` or `rejected`: the revision's latest review.
    pub review_status: String,
    /// The latest review of this revision, if any.
    #[schema(value_type = Option<Object>)]
    pub review: Option<serde_json::Value>,
    /// Which program wrote the file.
    pub generator: String,
}

/// The `json` export: a versioned envelope around the plan.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PlanExport {
    pub format: String,
    pub format_version: u32,
    pub provenance: Provenance,
    pub plan: Plan,
}

pub const EXPORT_FORMAT: &str = "crossinstruct.plan";

/// `provenance.generator`: which program wrote a file.
pub const GENERATOR: &str = concat!("crossinstruct ", env!("CARGO_PKG_VERSION"));

/// One export, ready to send or write.
#[derive(Debug, Clone)]
pub struct Exported {
    pub bytes: Vec<u8>,
    pub content_type: &'static str,
    pub extension: &'static str,
}

/// Writes the `npz` dataset to `out` as it is produced (see [`npz::write_dataset`]): the server
/// streams it instead of holding the file. The caller has passed [`check_npz`] first.
pub fn write_npz<W: std::io::Write>(
    out: W,
    plan: &Plan,
    options: &ExportOptions,
) -> Result<W, ExportError> {
    npz::write_dataset(out, plan, options).map_err(|e| ExportError {
        field: "format",
        detail: format!("cannot write the npz: {e}"),
    })
}

/// Checks an `npz` export can be written within `max_bytes`, without writing it.
pub fn check_npz(plan: &Plan, options: &ExportOptions, max_bytes: u64) -> Result<(), ExportError> {
    options.validate(plan)?;
    if plan.waypoints.is_empty() {
        return Err(ExportError {
            field: "format",
            detail: "the plan has no waypoints to export".into(),
        });
    }
    let bytes = npz::estimated_bytes(options.samples, plan.waypoints.len());
    if bytes > max_bytes {
        return Err(ExportError {
            field: "samples",
            detail: format!(
                "{} samples × {} steps make a {:.1} MiB file; this server writes at most {:.1} MiB \
                 per export (ask for fewer samples)",
                options.samples,
                plan.waypoints.len(),
                bytes as f64 / 1048576.0,
                max_bytes as f64 / 1048576.0
            ),
        });
    }
    Ok(())
}

/// Writes `plan` in `format`. The caller has already decided that the format may be written
/// (robot-facing formats need an approved revision).
pub fn export(
    plan: &Plan,
    provenance: &Provenance,
    format: Format,
    options: &ExportOptions,
) -> Result<Exported, ExportError> {
    options.validate(plan)?;
    if plan.waypoints.is_empty() {
        return Err(ExportError {
            field: "format",
            detail: "the plan has no waypoints to export".into(),
        });
    }
    Ok(match format {
        Format::Json => Exported {
            bytes: serde_json::to_vec_pretty(&PlanExport {
                format: EXPORT_FORMAT.into(),
                format_version: 1,
                provenance: provenance.clone(),
                plan: plan.clone(),
            })
            .map_err(|e| ExportError {
                field: "format",
                detail: format!("cannot write JSON: {e}"),
            })?,
            content_type: "application/json",
            extension: "json",
        },
        Format::Csv => Exported {
            bytes: csv(plan).into_bytes(),
            content_type: "text/csv; charset=utf-8",
            extension: "csv",
        },
        Format::Rlbench => Exported {
            bytes: serde_json::to_vec(&rlbench(plan)).unwrap_or_default(),
            content_type: "application/json",
            extension: "rlbench.json",
        },
        Format::Ros2 => {
            let value = ros2::messages(plan, options);
            match options.encoding {
                Encoding::Json => Exported {
                    bytes: serde_json::to_vec_pretty(&value).unwrap_or_default(),
                    content_type: "application/json",
                    extension: "ros2.json",
                },
                Encoding::Yaml => Exported {
                    bytes: yaml::to_yaml(&value).into_bytes(),
                    content_type: "application/yaml",
                    extension: "ros2.yaml",
                },
            }
        }
        Format::Npz => Exported {
            bytes: npz::dataset(plan, options).map_err(|e| ExportError {
                field: "format",
                detail: format!("cannot write the npz: {e}"),
            })?,
            content_type: "application/octet-stream",
            extension: "npz",
        },
    })
}

/// `t,x,y,z,qx,qy,qz,qw,gripper,sx,sy,sz`: the step index, the mean position (m), the unit
/// quaternion, the gripper (0 open, 1 closed) and the per-axis standard deviations (m).
pub fn csv(plan: &Plan) -> String {
    let mut out = String::from("t,x,y,z,qx,qy,qz,qw,gripper,sx,sy,sz\n");
    for w in &plan.waypoints {
        let s = |i: usize| w.cov[i][i].max(0.0).sqrt();
        let fields = [
            w.mean[0],
            w.mean[1],
            w.mean[2],
            w.orientation[0],
            w.orientation[1],
            w.orientation[2],
            w.orientation[3],
            w.gripper,
            s(0),
            s(1),
            s(2),
        ];
        out.push_str(&w.t.to_string());
        for f in fields {
            out.push(',');
            out.push_str(&f.to_string());
        }
        out.push('\n');
    }
    out
}

/// RLBench's `EndEffectorPoseViaPlanning` action per waypoint: `[x, y, z, qx, qy, qz, qw,
/// gripper_open]`, with `gripper_open` 1.0 when the gripper is open (our gripper < 0.5).
pub fn rlbench(plan: &Plan) -> Vec<[f64; 8]> {
    plan.waypoints
        .iter()
        .map(|w| {
            let q = w.orientation;
            [
                w.mean[0],
                w.mean[1],
                w.mean[2],
                q[0],
                q[1],
                q[2],
                q[3],
                if w.gripper < 0.5 { 1.0 } else { 0.0 },
            ]
        })
        .collect()
}

pub(crate) fn unit(q: [f64; 4]) -> UnitQuaternion<f64> {
    let q = crossinstruct_core::trajectory::normalize_quaternion(q);
    UnitQuaternion::new_normalize(nalgebra::Quaternion::new(q[3], q[0], q[1], q[2]))
}

/// The world-frame rotation taking orientation `a` to `b`, as an axis-angle vector (rad).
pub(crate) fn rotation_between(a: [f64; 4], b: [f64; 4]) -> Vector3<f64> {
    (unit(b) * unit(a).inverse()).scaled_axis()
}
