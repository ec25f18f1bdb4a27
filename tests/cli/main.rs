//! Black-box tests of the `crossinstruct` command line: the real binary, real pipes.

use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Output, Stdio};

use serde_json::{Value, json};

fn fixtures() -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/fixtures/metaworld");
    assert!(
        dir.join("MANIFEST.json").exists(),
        "fixtures missing at {}",
        dir.display()
    );
    dir
}

fn read_json(path: PathBuf) -> Value {
    serde_json::from_str(&std::fs::read_to_string(&path).expect("fixture readable"))
        .expect("fixture parses")
}

/// The calibrations and ground truth of one Meta-World fixture scene, e.g. `coffee-push-v3/seed101`.
fn fixture_cameras_and_truth(scene_dir: &str) -> (Vec<Value>, Value) {
    let dir = fixtures().join(scene_dir);
    let scene = read_json(dir.join("scene.json"));
    let cameras = scene["views"]
        .as_array()
        .expect("views")
        .iter()
        .map(|v| v["camera"].clone())
        .collect();
    (cameras, read_json(dir.join("truth.json")))
}

fn run(args: &[&str], stdin: &str) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_crossinstruct"))
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("binary starts");
    child
        .stdin
        .take()
        .expect("stdin")
        .write_all(stdin.as_bytes())
        .expect("write stdin");
    child.wait_with_output().expect("binary finishes")
}

#[test]
fn lift_recovers_fixture_points_from_their_pixels() {
    let (cameras, truth) = fixture_cameras_and_truth("coffee-push-v3/seed101");
    let points = truth["points"].as_array().unwrap();
    let tracks: Vec<Value> = points
        .iter()
        .map(|p| {
            Value::Array(
                p["pixels"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|px| px["uv"].clone())
                    .collect(),
            )
        })
        .chain([json!([[100.0, 100.0], null])])
        .collect();
    let request =
        json!({"cameras": cameras, "pixel_sigma": 1.0, "method": "optimal", "tracks": tracks});
    let out = run(&["lift"], &request.to_string());
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let response: Value = serde_json::from_slice(&out.stdout).expect("stdout is JSON");
    let lifted = response["points"].as_array().unwrap();
    assert_eq!(lifted.len(), points.len() + 1);
    for (p, l) in points.iter().zip(lifted) {
        let error: f64 = (0..3)
            .map(|i| (p["position"][i].as_f64().unwrap() - l["mean"][i].as_f64().unwrap()).powi(2))
            .sum::<f64>()
            .sqrt();
        // Published pixels are rounded to 1e-3 px: a few µm at these depths.
        assert!(error < 2e-5, "{}: error {error} m", p["name"]);
        assert_eq!(l["views_used"], 2);
        let cov = &l["cov"];
        assert!(cov[0][0].as_f64().unwrap() > 0.0 && cov[0][1] == cov[1][0]);
    }
    let last = lifted.last().unwrap();
    assert!(
        last["error"].as_str().unwrap().contains("seen in 1 view"),
        "{last}"
    );
}

#[test]
fn lift_raycast_method_runs_from_the_command_line() {
    let (cameras, truth) = fixture_cameras_and_truth("plate-slide-v3/seed102");
    let plate = &truth["points"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == "plate")
        .unwrap();
    let track: Vec<Value> = plate["pixels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["uv"].clone())
        .collect();
    let request =
        json!({"cameras": cameras, "pixel_sigma": 1.0, "method": "raycast", "tracks": [track]});
    let out = run(&["lift"], &request.to_string());
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let response: Value = serde_json::from_slice(&out.stdout).unwrap();
    let mean = &response["points"][0]["mean"];
    let error: f64 = (0..3)
        .map(|i| (plate["position"][i].as_f64().unwrap() - mean[i].as_f64().unwrap()).powi(2))
        .sum::<f64>()
        .sqrt();
    // Ray casting quantises depth (≈ 9 mm steps) and accepts pairs within δ = 1 cm.
    assert!(error < 0.01, "raycast error {error} m");
}

#[test]
fn lift_rejects_malformed_input_with_a_message_and_a_failing_exit() {
    for (input, expect) in [
        ("{not json", "not a valid lift request"),
        (r#"{"cameras": [], "tracks": []}"#, "at least 2 cameras"),
        (
            r#"{"cameras": 3, "tracks": []}"#,
            "not a valid lift request",
        ),
    ] {
        let out = run(&["lift"], input);
        assert!(!out.status.success(), "{input} should fail");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            stderr.contains(expect),
            "{input}: stderr {stderr:?} lacks {expect:?}"
        );
        assert!(
            out.stdout.is_empty(),
            "nothing on stdout for a failed request"
        );
    }
}

#[test]
fn lift_names_the_bad_field_of_a_calibration() {
    let camera = |fx: f64| {
        json!({"width": 640, "height": 480, "fx": fx, "fy": 600.0, "cx": 320.0, "cy": 240.0,
               "world_from_camera": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]})
    };
    let request = json!({"cameras": [camera(600.0), camera(-1.0)], "tracks": []});
    let out = run(&["lift"], &request.to_string());
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("cameras[1]") && stderr.contains("fx") && stderr.contains("-1"),
        "{stderr}"
    );
}

#[test]
fn a_short_eval_prints_table_one_and_writes_json() {
    let dir = std::env::temp_dir().join(format!("crossinstruct-eval-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let short_eval = |jobs: &str| {
        let json_path = dir.join(format!("eval-{jobs}.json"));
        let out = run(
            &[
                "eval",
                "--tasks",
                "push-button,lift-block",
                "--seeds",
                "2",
                "--mode",
                "both",
                "--jobs",
                jobs,
                "--json",
                json_path.to_str().expect("utf-8 path"),
            ],
            "",
        );
        assert!(
            out.status.success(),
            "stderr: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let report: Value = read_json(json_path);
        (String::from_utf8_lossy(&out.stdout).into_owned(), report)
    };
    let (table, report) = short_eval("2");
    assert!(
        table.contains("| task | crossinstruct success | vlm_only success"),
        "{table}"
    );
    assert!(
        table.contains("| push-button |") && table.contains("| lift-block |"),
        "{table}"
    );
    let rows = report["rows"].as_array().expect("rows");
    // 2 tasks × 2 held-out seeds × 2 modes, none on the demo seed.
    assert_eq!(rows.len(), 8);
    assert!(rows.iter().all(|r| r["seed"] != 0));
    for r in rows {
        assert!(r["success"].is_boolean() && r["reason"].is_string());
        // Each lifted keypoint names the ground-truth point it is nearest to.
        let keypoints = r["keypoints"].as_array().expect("keypoints");
        if r["keypoint_error_mm"].is_number() {
            assert!(!keypoints.is_empty(), "{r}");
        }
        for k in keypoints {
            assert!(k["label"].is_string() && k["nearest"].is_string(), "{k}");
            assert!(k["error_mm"].as_f64().is_some_and(|e| e >= 0.0), "{k}");
        }
    }
    // Pressing a button: the button's keypoint is found on the button.
    assert!(rows.iter().any(|r| {
        r["task"] == "push-button"
            && r["keypoints"]
                .as_array()
                .is_some_and(|k| k.iter().any(|k| k["nearest"] == "button"))
    }));
    // Plans run side by side give the rows one worker gives, in the same order (timings aside).
    let (_, alone) = short_eval("1");
    let without_timing = |rows: &Value| -> Vec<Value> {
        let mut rows = rows.as_array().expect("rows").clone();
        for r in &mut rows {
            r.as_object_mut().expect("row object").remove("plan_ms");
        }
        rows
    };
    assert_eq!(
        without_timing(&report["rows"]),
        without_timing(&alone["rows"])
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn eval_refuses_zero_workers() {
    let out = run(&["eval", "--jobs", "0"], "");
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("--jobs"), "{stderr}");
}

#[test]
fn eval_refuses_an_unknown_task_by_name() {
    let out = run(&["eval", "--tasks", "juggle"], "");
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("unknown task \"juggle\"") && stderr.contains("slide-block"),
        "{stderr}"
    );
}

#[test]
fn plan_runs_a_committed_task_fixture_from_files() {
    let (plan, out_path) = plan_task_fixture("push-button");
    assert_eq!(
        plan["waypoints"].as_array().map(Vec::len),
        Some(50),
        "H = 50 by default"
    );
    assert!(!plan["keypoints"].as_array().expect("keypoints").is_empty());
    exports_a_plan_on_disk(&out_path, &plan);
    let _ = std::fs::remove_file(out_path);

    let missing = run(
        &["plan", "--instruction", "nope.json", "--scene", "nope.json"],
        "",
    );
    assert!(!missing.status.success());
    assert!(String::from_utf8_lossy(&missing.stderr).contains("nope.json"));
}

/// "Pick each cup, place on its colour", sketched as four circles with an arrow each: the plan
/// names every circled cup and its arrow's end, and runs one pick-and-place per cup: each grasp
/// closes on a different cup (within the eval's 1.5 cm grasp tolerance of its axis) and
/// releases it over the plate of its colour (within the plate's radius less 1 cm, as the eval
/// checks). The yellow cup and plate look alike to the exemplar search; only their colour
/// regions' shapes tell them apart.
#[test]
fn a_place_with_one_arrow_per_object_moves_every_object() {
    let (plan, out_path) = plan_task_fixture("cups-on-plates");
    let _ = std::fs::remove_file(out_path);
    let roles: Vec<&str> = plan["keypoints"]
        .as_array()
        .expect("keypoints")
        .iter()
        .filter_map(|k| k["metadata"]["role"].as_str())
        .collect();
    assert_eq!(
        roles.iter().filter(|r| **r == "object").count(),
        4,
        "{roles:?}"
    );
    assert_eq!(
        roles.iter().filter(|r| **r == "target").count(),
        4,
        "{roles:?}"
    );
    let grips: Vec<bool> = plan["waypoints"]
        .as_array()
        .expect("waypoints")
        .iter()
        .map(|w| w["gripper"].as_f64().expect("gripper") > 0.5)
        .collect();
    let changes: Vec<bool> = grips
        .windows(2)
        .filter(|w| w[0] != w[1])
        .map(|w| w[1])
        .collect();
    assert_eq!(
        changes,
        [true, false, true, false, true, false, true, false],
        "close, open, four times"
    );
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fixtures/tasks/cups-on-plates");
    let truth = read_json(root.join("scene/truth.json"));
    let objects = truth["objects"].as_array().expect("objects");
    let xy = |v: &Value| [0, 1].map(|k| v[k].as_f64().expect("number"));
    let at = |i: usize| xy(&plan["waypoints"][i]["mean"]);
    let distance = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]);
    let nearest = |p: [f64; 2], kind: &str| {
        objects
            .iter()
            .filter(|o| o["name"].as_str().is_some_and(|n| n.starts_with(kind)))
            .map(|o| (distance(p, xy(&o["position"])), o))
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .expect("an object of the kind")
    };
    let events: Vec<usize> = (1..grips.len())
        .filter(|&i| grips[i] != grips[i - 1])
        .collect();
    let mut moved = Vec::new();
    for pair in events.chunks(2) {
        let (grasp, release) = (at(pair[0]), at(pair[1]));
        let (off_cup, cup) = nearest(grasp, "cup-");
        assert!(
            off_cup <= 0.015,
            "grasp {grasp:?} is {off_cup} m from {}",
            cup["name"]
        );
        let (off_plate, plate) = nearest(release, "plate-");
        assert_eq!(
            plate["colour"], cup["colour"],
            "{} went to {}",
            cup["name"], plate["name"]
        );
        assert!(
            off_plate <= 0.04,
            "{} released {off_plate} m from its plate",
            cup["name"]
        );
        moved.push(cup["name"].clone());
    }
    moved.sort_by_key(|n| n.to_string());
    moved.dedup();
    assert_eq!(moved.len(), 4, "each cup once: {moved:?}");
}

/// "close" with a loop around a drawer's black handle and an arrow into the cabinet, planned on
/// two held-out scenes: seed 8 (the old pointer missed this handle and pushed beside the drawer)
/// and seed 10, whose drawer is open further than the sketched one. The handle is found where
/// it is, told from the gripper's black fingers by its region's shape. The hand comes from in
/// front of the handle and pushes, at the drawer's height and within its width, far enough for
/// the front to reach the cabinet: the 1.5 cm hand touches the front at most its radius ahead of
/// it, and the eval allows 1 cm still open.
#[test]
fn closing_a_drawer_pushes_its_handle_until_the_front_is_shut() {
    let instruction = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../fixtures/tasks/close-drawer/instruction.json");
    for seed in [8, 10] {
        let scene =
            crossinstruct_scenes::generate(crossinstruct_scenes::Task::CloseDrawer, seed, 2);
        let dir = std::env::temp_dir().join(format!(
            "crossinstruct-drawer-{seed}-{}",
            std::process::id()
        ));
        std::fs::create_dir_all(&dir).expect("scene dir");
        for (i, png) in scene.render_png().iter().enumerate() {
            std::fs::write(dir.join(format!("view{i}.png")), png).expect("view");
        }
        let (body, truth) = crossinstruct_scenes::fixtures::scene_json(&scene, "drawer");
        std::fs::write(dir.join("scene.json"), body.to_string()).expect("scene.json");
        let out_path = dir.join("plan.json");
        let out = run(
            &[
                "plan",
                "--instruction",
                instruction.to_str().expect("utf-8 path"),
                "--scene",
                dir.join("scene.json").to_str().expect("utf-8 path"),
                "--out",
                out_path.to_str().expect("utf-8 path"),
            ],
            "",
        );
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let plan = read_json(out_path);
        let _ = std::fs::remove_dir_all(&dir);

        let point = |v: &Value| [0, 1, 2].map(|k| v[k].as_f64().expect("number"));
        let handle = truth["points"]
            .as_array()
            .expect("points")
            .iter()
            .find(|p| p["name"] == "drawer")
            .map(|p| point(&p["position"]))
            .expect("the handle's truth point");
        let drawer = &truth["objects"][0];
        let centre = point(&drawer["position"]);
        let half = [0, 1, 2].map(|k| drawer["shape"]["half"][k].as_f64().expect("half size"));
        let closed_front = centre[1] - half[1];
        let found = plan["keypoints"]
            .as_array()
            .expect("keypoints")
            .iter()
            .find(|k| k["metadata"]["role"] == "object")
            .map(|k| point(&k["position"]))
            .expect("the circled object was lifted");
        let off = (0..3)
            .map(|k| (found[k] - handle[k]).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(
            off < 0.01,
            "seed {seed}: handle found {off} m from where it is: {found:?}"
        );
        let pushing: Vec<[f64; 3]> = plan["waypoints"]
            .as_array()
            .expect("waypoints")
            .iter()
            .map(|w| point(&w["mean"]))
            .filter(|p| p[2] < 2.0 * half[2] && (p[0] - centre[0]).abs() < half[0])
            .collect();
        let first = pushing
            .first()
            .expect("the hand comes down in front of the drawer");
        assert!(
            first[1] < handle[1],
            "seed {seed}: the push starts at {first:?}"
        );
        let furthest = pushing
            .iter()
            .map(|p| p[1])
            .fold(f64::NEG_INFINITY, f64::max);
        assert!(
            furthest >= closed_front - 0.015 - 0.01,
            "seed {seed}: the hand stops at y = {furthest}; the front closes at {closed_front}"
        );
    }
}

/// "3×" over an arrow drawn along a red line, with no circle: the plan finds the line's ends by
/// its colour in both views and saws along it, three times, on the table.
#[test]
fn a_path_drawn_along_a_marked_line_follows_the_line() {
    let (plan, out_path) = plan_task_fixture("saw");
    let _ = std::fs::remove_file(out_path);
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fixtures/tasks/saw");
    let truth = read_json(root.join("scene/truth.json"));
    let line = &truth["objects"][0];
    let centre = [0, 1].map(|k| line["position"][k].as_f64().expect("number"));
    let yaw = line["yaw"].as_f64().expect("yaw");
    let half = line["shape"]["half"][0].as_f64().expect("half length");
    let (axis, normal) = ([yaw.cos(), yaw.sin()], [-yaw.sin(), yaw.cos()]);
    let waypoints = plan["waypoints"].as_array().expect("waypoints");
    let mut along = Vec::new();
    for w in waypoints {
        let p = [0, 1, 2].map(|k| w["mean"][k].as_f64().expect("number"));
        let d = [p[0] - centre[0], p[1] - centre[1]];
        // On the line (its half-width 6 mm plus the check's 1.5 cm), on the table.
        let off = d[0] * normal[0] + d[1] * normal[1];
        assert!(off.abs() < 0.015, "{off} m off the line at {p:?}");
        assert!(p[2].abs() < 0.02, "{p:?} is not on the table");
        along.push(d[0] * axis[0] + d[1] * axis[1]);
    }
    // Three strokes end to end: the path reverses twice and covers nearly the whole line.
    let reversals = along
        .windows(3)
        .filter(|w| (w[1] - w[0]) * (w[2] - w[1]) < 0.0)
        .count();
    assert_eq!(reversals, 2, "{along:?}");
    let (lo, hi) = along
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| {
            (l.min(*v), h.max(*v))
        });
    assert!(
        hi - lo > 1.8 * half,
        "covers {:.3} m of {:.3}",
        hi - lo,
        2.0 * half
    );
}

/// "Pick" the ball, "drop" it at an arrow that ends in the air above a red hoop: the plan
/// releases the ball over the middle of the ring, not where the arrow's tip happens to be.
#[test]
fn a_drop_above_a_ring_releases_over_its_middle() {
    let (plan, out_path) = plan_task_fixture("basketball-in-hoop");
    let _ = std::fs::remove_file(out_path);
    let root =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fixtures/tasks/basketball-in-hoop");
    let truth = read_json(root.join("scene/truth.json"));
    let hoop = truth["objects"]
        .as_array()
        .and_then(|a| a.iter().find(|o| o["name"] == "hoop"))
        .expect("a hoop in the truth");
    let centre = [0, 1].map(|k| hoop["position"][k].as_f64().expect("number"));
    let ring_radius = hoop["shape"]["ring_radius"].as_f64().expect("ring radius");
    let height = hoop["shape"]["height"].as_f64().expect("height");
    let waypoints = plan["waypoints"].as_array().expect("waypoints");
    let grip = |i: usize| waypoints[i]["gripper"].as_f64().expect("gripper") > 0.5;
    let release = (1..waypoints.len())
        .find(|&i| grip(i - 1) && !grip(i))
        .expect("the ball is released");
    let p = [0, 1, 2].map(|k| waypoints[release]["mean"][k].as_f64().expect("number"));
    let off = (p[0] - centre[0]).hypot(p[1] - centre[1]);
    // Within the ring by a margin of a third of its radius, and not below it.
    assert!(
        off < ring_radius / 3.0,
        "released {off:.3} m from the ring's middle"
    );
    assert!(
        p[2] >= height,
        "released at {:.3} m, the ring is at {height} m",
        p[2]
    );
}

/// `crossinstruct plan` on a committed task fixture (its instruction and its demo scene): the
/// plan, and the file it was written to (the caller removes it).
fn plan_task_fixture(task: &str) -> (Value, PathBuf) {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../fixtures/tasks")
        .join(task);
    let out_path =
        std::env::temp_dir().join(format!("crossinstruct-{task}-{}.json", std::process::id()));
    let out = run(
        &[
            "plan",
            "--instruction",
            root.join("instruction.json").to_str().expect("utf-8 path"),
            "--scene",
            root.join("scene/scene.json").to_str().expect("utf-8 path"),
            "--out",
            out_path.to_str().expect("utf-8 path"),
        ],
        "",
    );
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    (read_json(out_path.clone()), out_path)
}

/// `crossinstruct export` on a plan from `crossinstruct plan`: nobody has approved it, so the
/// robot formats need `--allow-unapproved`; the JSON export carries the plan and reads back.
fn exports_a_plan_on_disk(plan_path: &std::path::Path, plan: &Value) {
    let plan_arg = plan_path.to_str().expect("utf-8 path");
    let refused = run(&["export", "--plan", plan_arg, "--format", "csv"], "");
    assert!(!refused.status.success());
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(stderr.contains("--allow-unapproved"), "{stderr}");

    let csv = run(
        &[
            "export",
            "--plan",
            plan_arg,
            "--format",
            "csv",
            "--allow-unapproved",
        ],
        "",
    );
    assert!(
        csv.status.success(),
        "{}",
        String::from_utf8_lossy(&csv.stderr)
    );
    let text = String::from_utf8_lossy(&csv.stdout);
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("t,x,y,z,qx,qy,qz,qw,gripper,sx,sy,sz"));
    assert_eq!(lines.count(), 50);

    let json_path = plan_path.with_extension("export.json");
    let exported = run(
        &[
            "export",
            "--plan",
            plan_arg,
            "--format",
            "json",
            "--out",
            json_path.to_str().expect("utf-8 path"),
        ],
        "",
    );
    assert!(
        exported.status.success(),
        "{}",
        String::from_utf8_lossy(&exported.stderr)
    );
    let envelope = read_json(json_path.clone());
    assert_eq!(envelope["format"], "crossinstruct.plan");
    assert!(
        envelope["plan"] == *plan,
        "the export changed the plan's numbers"
    );
    assert_eq!(envelope["provenance"]["review_status"], "pending");
    assert!(envelope["provenance"]["job_id"].is_null());
    // An export is itself a valid input, with its review status.
    let again = run(
        &[
            "export",
            "--plan",
            json_path.to_str().expect("utf-8 path"),
            "--format",
            "rlbench",
            "--allow-unapproved",
        ],
        "",
    );
    assert!(
        again.status.success(),
        "{}",
        String::from_utf8_lossy(&again.stderr)
    );
    let actions: Value = serde_json::from_slice(&again.stdout).expect("rlbench json");
    assert_eq!(actions.as_array().map(Vec::len), Some(50));
    let bad = run(
        &[
            "export",
            "--plan",
            plan_arg,
            "--format",
            "npz",
            "--samples",
            "0",
        ],
        "",
    );
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--samples"));
    let _ = std::fs::remove_file(json_path);
}
