//! Exports of a reviewed plan through the API, read back by independent readers (Debian's
//! Python: jsonschema, csv, PyYAML, NumPy).

use std::path::{Path, PathBuf};

use serde_json::{Value, json};

use crate::helpers::{TestApp, assert_problem, spawn_app};
use crate::reviews::{planned_job, review};

fn python() -> PathBuf {
    std::env::var_os("CROSSINSTRUCT_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("/usr/bin/python3"))
}

/// Runs tests/readers.py and returns what it printed.
fn read_with_python(args: &[&Path]) -> Value {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/readers.py");
    let out = std::process::Command::new(python())
        .arg(script)
        .args(args)
        .output()
        .expect("Debian's python3 (cargo xtask setup installs it with numpy, yaml, jsonschema)");
    assert!(
        out.status.success(),
        "readers.py {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("readers.py prints JSON")
}

async fn export(app: &TestApp, id: &str, query: &str) -> reqwest::Response {
    app.get(&format!("/api/jobs/{id}/export?{query}"))
        .send()
        .await
        .unwrap()
}

async fn export_to(app: &TestApp, id: &str, query: &str, dir: &Path, name: &str) -> PathBuf {
    let r = export(app, id, query).await;
    assert_eq!(r.status(), 200, "{query}: {:?}", r.text().await);
    let disposition = r.headers()["content-disposition"]
        .to_str()
        .unwrap()
        .to_string();
    assert!(
        disposition.starts_with("attachment; filename=\""),
        "{disposition}"
    );
    let path = dir.join(name);
    std::fs::write(&path, r.bytes().await.unwrap()).unwrap();
    path
}

fn num(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

#[tokio::test]
async fn robot_formats_need_approval_and_every_export_loads_in_an_independent_reader() {
    let app = spawn_app().await;
    let (id, plan) = planned_job(&app).await;
    let dir = tempfile::tempdir().unwrap();
    let h = plan["waypoints"].as_array().unwrap().len();

    // Before approval: json and npz work, robot-facing formats are refused unless overridden.
    for format in ["csv", "ros2", "rlbench"] {
        let p = assert_problem(
            export(&app, &id, &format!("format={format}")).await,
            409,
            None,
        )
        .await;
        assert!(
            p["detail"].as_str().unwrap().contains("allow_unapproved"),
            "{p}"
        );
        assert_eq!(
            export(&app, &id, &format!("format={format}&allow_unapproved=true"))
                .await
                .status(),
            200
        );
    }
    assert_eq!(
        export(&app, &id, "format=npz&samples=2").await.status(),
        200
    );
    for (query, status) in [
        ("format=pdf", 422),
        ("format=npz&samples=0", 422),
        ("format=ros2&allow_unapproved=true&speed=-1", 422),
        ("format=ros2&allow_unapproved=true&frame_id=a%20b", 422),
        ("format=json&revision=4", 404),
        ("format=json&colour=red", 400),
        ("format=npz&samples=many", 400),
    ] {
        assert_problem(export(&app, &id, query).await, status, None).await;
    }
    let r = review(&app, &id, json!({"decision": "approve", "reviewer": "ben"})).await;
    assert_eq!(r.status(), 201);

    // json: valid against the OpenAPI document's PlanExport schema, and carries provenance.
    let openapi = dir.path().join("openapi.json");
    std::fs::write(
        &openapi,
        app.get_json("/api/openapi.json").await.to_string(),
    )
    .unwrap();
    let json_path = export_to(&app, &id, "format=json", dir.path(), "plan.json").await;
    let verdict = read_with_python(&[
        Path::new("schema"),
        &openapi,
        Path::new("PlanExport"),
        &json_path,
    ]);
    assert_eq!(verdict["valid"], true, "{verdict}");
    let exported: Value = serde_json::from_slice(&std::fs::read(&json_path).unwrap()).unwrap();
    assert_eq!(exported["plan"], plan);
    assert_eq!(exported["provenance"]["job_id"], id);
    assert_eq!(exported["provenance"]["revision"], 1);
    assert_eq!(exported["provenance"]["review_status"], "approved");
    assert_eq!(exported["provenance"]["review"]["reviewer"], "ben");
    // The schema check can fail: a plan with a malformed waypoint is refused.
    let mut broken = exported.clone();
    broken["plan"]["waypoints"][0]["mean"] = json!([1.0, 2.0]);
    let broken_path = dir.path().join("broken.json");
    std::fs::write(&broken_path, broken.to_string()).unwrap();
    let verdict = read_with_python(&[
        Path::new("schema"),
        &openapi,
        Path::new("PlanExport"),
        &broken_path,
    ]);
    assert_eq!(verdict["valid"], false, "{verdict}");

    // csv: read by column name.
    let csv_path = export_to(&app, &id, "format=csv", dir.path(), "plan.csv").await;
    let table = read_with_python(&[Path::new("csv"), &csv_path]);
    assert_eq!(
        table["columns"],
        json!([
            "t", "x", "y", "z", "qx", "qy", "qz", "qw", "gripper", "sx", "sy", "sz"
        ])
    );
    let rows = table["rows"].as_array().unwrap();
    assert_eq!(rows.len(), h);
    for (row, w) in rows.iter().zip(plan["waypoints"].as_array().unwrap()) {
        assert_eq!(num(&row["t"]), num(&w["t"]));
        for (i, c) in ["x", "y", "z"].iter().enumerate() {
            assert_eq!(num(&row[c]), num(&w["mean"][i]));
        }
        for (i, c) in ["sx", "sy", "sz"].iter().enumerate() {
            let sd = num(&row[c]);
            assert!((sd * sd - num(&w["cov"][i][i])).abs() <= 1e-12 + 1e-9 * sd * sd);
        }
        for (i, c) in ["qx", "qy", "qz", "qw"].iter().enumerate() {
            assert!((num(&row[c]) - num(&w["orientation"][i])).abs() < 1e-12);
        }
        assert_eq!(num(&row["gripper"]), num(&w["gripper"]));
    }

    // rlbench: [x, y, z, qx, qy, qz, qw, gripper_open] per waypoint.
    let r = export(&app, &id, "format=rlbench").await;
    let actions: Vec<Vec<f64>> = r.json().await.unwrap();
    assert_eq!(actions.len(), h);
    for (a, w) in actions.iter().zip(plan["waypoints"].as_array().unwrap()) {
        assert_eq!(a.len(), 8);
        assert_eq!(a[0], num(&w["mean"][0]));
        let open = if num(&w["gripper"]) < 0.5 { 1.0 } else { 0.0 };
        assert_eq!(a[7], open);
    }

    // ros2: the YAML (as `ros2 topic pub` reads it, PyYAML) equals the JSON and follows the
    // message definitions field by field.
    let yaml_path = export_to(
        &app,
        &id,
        "format=ros2&encoding=yaml&speed=0.2&frame_id=base_link",
        dir.path(),
        "ros2.yaml",
    )
    .await;
    let from_yaml = read_with_python(&[Path::new("yaml"), &yaml_path]);
    let from_json: Value = export(&app, &id, "format=ros2&speed=0.2&frame_id=base_link")
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(from_yaml, from_json, "YAML and JSON encodings differ");
    check_path(&from_yaml["path"], &plan, "base_link");
    check_multi_dof(&from_yaml["trajectory"], &plan, "base_link", 0.2);
    let only_path = export_to(
        &app,
        &id,
        "format=ros2&encoding=yaml&message=path",
        dir.path(),
        "path.yaml",
    )
    .await;
    check_path(
        &read_with_python(&[Path::new("yaml"), &only_path]),
        &plan,
        "world",
    );

    // npz: numpy reads it; sampled means converge to the plan's mean; correlated samples are
    // smoother by the roughness measure of readers.py.
    let mut errors = Vec::new();
    for n in [10, 1000] {
        let npz = export_to(
            &app,
            &id,
            &format!("format=npz&samples={n}&seed=3"),
            dir.path(),
            &format!("s{n}.npz"),
        )
        .await;
        let stats = read_with_python(&[Path::new("npz"), &npz, &json_path]);
        let rows = (n * h) as u64;
        for (name, shape, dtype) in [
            ("observations", json!([rows, 8]), "float32"),
            ("next_observations", json!([rows, 8]), "float32"),
            ("actions", json!([rows, 7]), "float32"),
            ("rewards", json!([rows]), "float32"),
            ("terminals", json!([rows]), "bool"),
            ("timeouts", json!([rows]), "bool"),
            ("episode_ids", json!([rows]), "int64"),
            ("episode_starts", json!([n]), "int64"),
        ] {
            assert_eq!(stats["arrays"][name]["shape"], shape, "{name}");
            assert_eq!(stats["arrays"][name]["dtype"], dtype, "{name}");
        }
        assert_eq!(stats["episodes"], n);
        assert_eq!(stats["episode_starts_ok"], true);
        assert_eq!(stats["episode_ids_ok"], true);
        assert_eq!(stats["terminals"], n);
        assert_eq!(stats["terminal_at_ends"], true);
        assert_eq!(stats["timeouts"], 0);
        assert_eq!(num(&stats["reward_sum"]), n as f64);
        assert!(num(&stats["actions_chain_max_error_m"]) < 1e-5, "{stats}");
        assert!(num(&stats["quaternion_norm_max_error"]) < 1e-5, "{stats}");
        // Each per-axis mean error is N(0, σ²/n): its RMS is ≈ σ/√n; 3× leaves room for the
        // spread of an RMS over 3H values.
        let sigma = num(&stats["mean_sigma_m"]);
        let err = num(&stats["rms_mean_error_m"]);
        assert!(
            err < 3.0 * sigma / (n as f64).sqrt(),
            "n = {n}: {err} vs σ = {sigma}"
        );
        errors.push(err);
    }
    // 100× the samples: the error shrinks by √100 = 10 in expectation; 4× is a safe margin.
    assert!(
        errors[1] < errors[0] / 4.0,
        "means do not converge: {errors:?}"
    );

    let independent = export_to(
        &app,
        &id,
        "format=npz&samples=300&seed=1",
        dir.path(),
        "i.npz",
    )
    .await;
    let correlated = export_to(
        &app,
        &id,
        "format=npz&samples=300&seed=1&correlated=true&length_scale=5",
        dir.path(),
        "c.npz",
    )
    .await;
    let rough_i =
        num(&read_with_python(&[Path::new("npz"), &independent, &json_path])["roughness"]);
    let rough_c = num(&read_with_python(&[Path::new("npz"), &correlated, &json_path])["roughness"]);
    // Independent: 6 in expectation. Squared-exponential, l = 5 steps: 6 - 8k(1) + 2k(2) ≈ 0.005.
    assert!(
        (5.0..7.0).contains(&rough_i),
        "independent roughness {rough_i}"
    );
    assert!(rough_c < 0.1, "correlated roughness {rough_c}");
}

fn check_time(t: &Value) -> f64 {
    let obj = t
        .as_object()
        .expect("builtin_interfaces Time/Duration is a message");
    assert_eq!(obj.len(), 2, "{t}");
    let sec = t["sec"].as_i64().expect("sec: int32");
    let nanosec = t["nanosec"].as_u64().expect("nanosec: uint32");
    assert!(i32::try_from(sec).is_ok() && nanosec < 1_000_000_000, "{t}");
    sec as f64 + nanosec as f64 * 1e-9
}

fn check_header(header: &Value, frame_id: &str) {
    let obj = header.as_object().expect("std_msgs/Header");
    assert_eq!(obj.len(), 2, "{header}");
    check_time(&header["stamp"]);
    assert_eq!(header["frame_id"], frame_id);
}

/// geometry_msgs Point/Vector3 (x, y, z) or Quaternion (x, y, z, w): float64 fields only.
fn check_floats(v: &Value, fields: &[&str]) -> Vec<f64> {
    let obj = v.as_object().expect("a message");
    assert_eq!(obj.len(), fields.len(), "{v}");
    fields
        .iter()
        .map(|f| {
            assert!(v[*f].is_f64(), "{f} must be float64 (a YAML float): {v}");
            num(&v[*f])
        })
        .collect()
}

/// nav_msgs/msg/Path: header, poses: geometry_msgs/PoseStamped[] (header, pose{position, orientation}).
fn check_path(path: &Value, plan: &Value, frame_id: &str) {
    let obj = path.as_object().expect("nav_msgs/Path");
    assert_eq!(obj.len(), 2);
    check_header(&path["header"], frame_id);
    let poses = path["poses"].as_array().unwrap();
    let waypoints = plan["waypoints"].as_array().unwrap();
    assert_eq!(poses.len(), waypoints.len());
    for (pose, w) in poses.iter().zip(waypoints) {
        check_header(&pose["header"], frame_id);
        assert_eq!(pose["pose"].as_object().unwrap().len(), 2);
        let p = check_floats(&pose["pose"]["position"], &["x", "y", "z"]);
        let q = check_floats(&pose["pose"]["orientation"], &["x", "y", "z", "w"]);
        for i in 0..3 {
            assert_eq!(p[i], num(&w["mean"][i]));
        }
        let norm = q.iter().map(|c| c * c).sum::<f64>().sqrt();
        assert!((norm - 1.0).abs() < 1e-9);
    }
}

/// trajectory_msgs/msg/MultiDOFJointTrajectory: header, joint_names: string[], points:
/// MultiDOFJointTrajectoryPoint[] (transforms: Transform[], velocities: Twist[],
/// accelerations: Twist[], time_from_start: Duration).
fn check_multi_dof(traj: &Value, plan: &Value, frame_id: &str, speed: f64) {
    assert_eq!(traj.as_object().unwrap().len(), 3);
    check_header(&traj["header"], frame_id);
    assert_eq!(traj["joint_names"], json!(["end_effector"]));
    let points = traj["points"].as_array().unwrap();
    let waypoints = plan["waypoints"].as_array().unwrap();
    assert_eq!(points.len(), waypoints.len());
    let mut previous: Option<(f64, Vec<f64>)> = None;
    for (point, w) in points.iter().zip(waypoints) {
        assert_eq!(point.as_object().unwrap().len(), 4, "{point}");
        let transforms = point["transforms"].as_array().unwrap();
        assert_eq!(transforms.len(), 1, "one transform per joint");
        assert_eq!(transforms[0].as_object().unwrap().len(), 2);
        let p = check_floats(&transforms[0]["translation"], &["x", "y", "z"]);
        check_floats(&transforms[0]["rotation"], &["x", "y", "z", "w"]);
        for i in 0..3 {
            assert_eq!(p[i], num(&w["mean"][i]));
        }
        for twist in point["velocities"].as_array().unwrap() {
            assert_eq!(twist.as_object().unwrap().len(), 2);
            check_floats(&twist["linear"], &["x", "y", "z"]);
            check_floats(&twist["angular"], &["x", "y", "z"]);
        }
        assert!(point["accelerations"].is_array());
        let t = check_time(&point["time_from_start"]);
        if let Some((t0, p0)) = &previous {
            // Strictly increasing, and no step faster than the configured speed.
            assert!(t > *t0, "time_from_start must increase");
            let d = (0..3).map(|i| (p[i] - p0[i]).powi(2)).sum::<f64>().sqrt();
            assert!(
                d / (t - t0) <= speed * (1.0 + 1e-6) + 1e-9,
                "{d} m in {} s",
                t - t0
            );
        }
        previous = Some((t, p));
    }
}
