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
    assert!(table.contains("| oracle (ceiling) |"), "{table}");
    let rows = report["rows"].as_array().expect("rows");
    // 2 tasks × 2 held-out seeds × 2 modes, on the test split by default: seeds no rule was
    // tuned on, none of them the demo seed.
    assert_eq!(rows.len(), 8);
    assert!(
        rows.iter()
            .all(|r| r["seed"].as_u64().is_some_and(|s| s >= 1001)),
        "{rows:?}"
    );
    // The ceiling: each scene's reference plan, judged by the same check, passes.
    let oracle = report["oracle"].as_array().expect("oracle rows");
    assert_eq!(oracle.len(), 4);
    assert!(oracle.iter().all(|r| r["success"] == true), "{oracle:?}");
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

/// "close" with a loop around a drawer's black handle and an arrow into the cabinet, planned on
/// two held-out scenes of the lab the instruction was drawn in: seed 8 and seed 10, whose drawer
/// is open further than the sketched one; and on seed 12 of the varied scenes, whose cameras
/// moved so far that no view took the instruction image, under other light: the view from the
/// instruction's side stands in for its camera, not the one from the other side, which drew the
/// push along the cabinet's front. The handle is found where it is (not on the gripper's black fingers beside it), taken,
/// and moved into the cabinet far enough for the front to shut (the eval allows 1 cm still open).
#[test]
fn closing_a_drawer_pushes_its_handle_until_the_front_is_shut() {
    use crossinstruct_scenes::Setting;
    for (seed, setting) in [(8, Setting::Lab), (10, Setting::Lab), (12, Setting::Varied)] {
        let (plan, truth) = plan_generated(crossinstruct_scenes::Task::CloseDrawer, seed, setting);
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
        // The hand takes the handle, and moves it into the cabinet on past the arrow's end
        // ("close": until the drawer stops it), at the handle's height: far enough for the front
        // to reach the cabinet whatever this drawer's opening.
        let waypoints = plan["waypoints"].as_array().expect("waypoints");
        let closed = |w: &Value| w["gripper"].as_f64().expect("gripper") > 0.5;
        let grasp = waypoints
            .iter()
            .position(closed)
            .expect("the hand takes the handle");
        let at = point(&waypoints[grasp]["mean"]);
        let off = (0..3)
            .map(|k| (at[k] - handle[k]).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(
            off < 0.015,
            "seed {seed}: takes the handle {off} m from it: {at:?}"
        );
        let held: Vec<[f64; 3]> = waypoints[grasp..]
            .iter()
            .take_while(|w| closed(w))
            .map(|w| point(&w["mean"]))
            .collect();
        assert!(
            held.iter().all(|p| (p[2] - at[2]).abs() < 0.01),
            "seed {seed}: not level"
        );
        let furthest = held.iter().map(|p| p[1]).fold(f64::NEG_INFINITY, f64::max);
        // Shut, the handle (2 cm in front of the drawer's front) is 2 cm in front of the
        // cabinet's.
        let shut = closed_front - 0.02;
        assert!(
            furthest >= shut - 0.01,
            "seed {seed}: the hand stops at y = {furthest}; shut, the handle is at {shut}"
        );
    }
}

/// `crossinstruct plan --instruction .. --scene .. --out ..`, which must succeed: the plan.
fn plan_files(
    instruction: &std::path::Path,
    scene: &std::path::Path,
    out_path: &std::path::Path,
) -> Value {
    let out = run(
        &[
            "plan",
            "--instruction",
            instruction.to_str().expect("utf-8 path"),
            "--scene",
            scene.to_str().expect("utf-8 path"),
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
    read_json(out_path.to_path_buf())
}

/// `crossinstruct plan` with a task's committed instruction on one generated scene: the plan and
/// the scene's truth.
fn plan_generated(
    task: crossinstruct_scenes::Task,
    seed: u64,
    setting: crossinstruct_scenes::Setting,
) -> (Value, Value) {
    let instruction = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!(
        "../fixtures/tasks/{}/instruction.json",
        task.name()
    ));
    let scene = crossinstruct_scenes::generate_in(task, seed, 2, setting);
    let dir = std::env::temp_dir().join(format!(
        "crossinstruct-{}-{seed}-{}",
        task.name(),
        std::process::id()
    ));
    std::fs::create_dir_all(&dir).expect("scene dir");
    for (i, png) in scene.render_png().iter().enumerate() {
        std::fs::write(dir.join(format!("view{i}.png")), png).expect("view");
    }
    let (body, truth) = crossinstruct_scenes::fixtures::scene_json(&scene, task.name());
    std::fs::write(dir.join("scene.json"), body.to_string()).expect("scene.json");
    let plan = plan_files(
        &instruction,
        &dir.join("scene.json"),
        &dir.join("plan.json"),
    );
    let _ = std::fs::remove_dir_all(&dir);
    (plan, truth)
}

/// "3×" along a thin red line, on seed 9 of the varied scenes: one view sees the line nearly
/// end on, and its find of the arrow's end sits a little along the line from the other view's,
/// so their rays meet 3 cm below the table and 2.6 cm to the side of the line. Lifted where the
/// hand can reach — on the workspace's floor, nearest the pixels — the end is on the line, and
/// the saw strokes keep to it: within the 1.5 cm the eval allows across it, wherever the hand is
/// down on the line.
#[test]
fn sawing_keeps_to_the_line_where_one_view_sees_it_end_on() {
    let (plan, truth) = plan_generated(
        crossinstruct_scenes::Task::Saw,
        9,
        crossinstruct_scenes::Setting::Varied,
    );
    let Line {
        centre: [x0, y0],
        direction: [c, s],
        half,
    } = line_of(&truth);
    let number = |v: &Value| v.as_f64().expect("number");
    let mut along_line = Vec::new();
    for w in plan["waypoints"].as_array().expect("waypoints") {
        let p = [0, 1, 2].map(|k| number(&w["mean"][k]));
        let (dx, dy) = (p[0] - x0, p[1] - y0);
        let (along, across) = (dx * c + dy * s, -dx * s + dy * c);
        if p[2] <= 0.04 && along.abs() <= half {
            along_line.push((along, across));
        }
    }
    let worst = along_line.iter().map(|a| a.1.abs()).fold(0.0, f64::max);
    assert!(worst <= 0.015, "{worst} m across the line: {along_line:?}");
    let reach = along_line
        .iter()
        .map(|a| a.0)
        .fold(f64::NEG_INFINITY, f64::max)
        - along_line.iter().map(|a| a.0).fold(f64::INFINITY, f64::min);
    assert!(reach >= half, "the strokes cover {reach} m of the line");
}

/// "3×" along the red line from one end to the other, on seed 11 of the varied scenes: the
/// second view offers both of the line's ends to each anchor, and the tail took the head's end
/// there (its rays then met 9 cm above the table, 14.5 cm from its own end). Two ends of bars
/// that one view finds at one end are one spot, and the less sure looks again.
#[test]
fn the_two_ends_of_a_line_drawn_along_are_its_two_ends_in_every_view() {
    let (plan, truth) = plan_generated(
        crossinstruct_scenes::Task::Saw,
        11,
        crossinstruct_scenes::Setting::Varied,
    );
    let Line {
        centre,
        direction,
        half,
    } = line_of(&truth);
    let number = |v: &Value| v.as_f64().expect("number");
    let end = |sign: f64| [0, 1].map(|k| centre[k] + sign * half * direction[k]);
    let off = |k: usize, e: [f64; 2]| {
        let p = &plan["keypoints"][k]["position"];
        (number(&p[0]) - e[0]).hypot(number(&p[1]) - e[1])
    };
    let (a, b) = (end(-1.0), end(1.0));
    let paired = (off(0, a).max(off(1, b))).min(off(0, b).max(off(1, a)));
    // (within a patch's reach of each end: the eval wants the strokes within 1.5 cm of the line)
    assert!(
        paired <= 0.03,
        "the ends are found {paired} m off the line's ends"
    );
}

/// The saw's line on the table, from a generated scene's truth: its centre, its direction
/// (unit) and half its length (metres).
struct Line {
    centre: [f64; 2],
    direction: [f64; 2],
    half: f64,
}

fn line_of(truth: &Value) -> Line {
    let line = truth["objects"]
        .as_array()
        .expect("objects")
        .iter()
        .find(|o| o["name"] == "line")
        .expect("the line");
    let number = |v: &Value| v.as_f64().expect("number");
    let (s, c) = number(&line["yaw"]).sin_cos();
    Line {
        centre: [number(&line["position"][0]), number(&line["position"][1])],
        direction: [c, s],
        half: number(&line["shape"]["half"][0]),
    }
}

/// The distance (metres) from keypoint `k` of `plan` to the truth's named point `name`.
fn keypoint_off(plan: &Value, k: usize, truth: &Value, name: &str) -> f64 {
    let point = truth["points"]
        .as_array()
        .expect("points")
        .iter()
        .find(|p| p["name"] == name)
        .unwrap_or_else(|| panic!("no point {name}"));
    let at = |v: &Value, i: usize| v[i].as_f64().expect("number");
    let (p, q) = (&plan["keypoints"][k]["position"], &point["position"]);
    (0..3)
        .map(|i| (at(p, i) - at(q, i)).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// Plans each varied layout of `seeds` of `task` through the CLI and asserts its keypoint `k`
/// lies within `metres` of the ground-truth point `name`.
fn keypoint_within(
    task: crossinstruct_scenes::Task,
    seeds: &[u64],
    k: usize,
    name: &str,
    metres: f64,
) {
    for &seed in seeds {
        let (plan, truth) = plan_generated(task, seed, crossinstruct_scenes::Setting::Varied);
        let off = keypoint_off(&plan, k, &truth, name);
        assert!(
            off <= metres,
            "seed {seed}: keypoint {k} is {off} m off {name}"
        );
    }
}

/// A ball on wood of about its colour, in the varied scenes (seeds 1 and 2): each view's search
/// ranks wood grain, matched at a third of the ball's size, above the ball; the ball is what
/// both views' searches found where the calibrations put one thing, and it is taken.
#[test]
fn a_thing_both_views_find_is_taken_over_better_ranked_lookalikes() {
    keypoint_within(
        crossinstruct_scenes::Task::BasketballInHoop,
        &[1, 2],
        0,
        "ball",
        0.02,
    );
}

/// The hoop, circled, in the varied scenes (seeds 11 and 14): a red ring around nothing,
/// whose loop's centre shows the backboard behind it. Taken for what its hole shows, it was
/// found on the backboard's edge or the post, 12–28 cm off; it is the ring, whose centroid
/// lies in its hole, and the ball is let go there.
#[test]
fn a_circled_ring_is_found_at_its_hole_not_on_what_shows_through_it() {
    // (the eval wants the ball let go within 5.5 cm of the ring's centre)
    keypoint_within(
        crossinstruct_scenes::Task::BasketballInHoop,
        &[11, 14],
        1,
        "hoop",
        0.02,
    );
}

/// Four cups, each carried to the plate of its colour, on seed 17 of the varied scenes: the
/// red plate's patch (an arrow's end) and the red cup's loop both land on the cup, where the
/// plate's match is not of the plate's size, and so do the green ones; the plate's keypoint is
/// the one that looks again (it used to be the cup's, the less sure, which then took the plate).
#[test]
fn of_two_keypoints_on_one_spot_the_one_found_at_the_wrong_size_looks_again() {
    use crossinstruct_scenes::{Setting, Task};
    let (plan, truth) = plan_generated(Task::CupsOnPlates, 17, Setting::Varied);
    for (k, cup, plate) in [(0, "cup-red", "plate-red"), (2, "cup-green", "plate-green")] {
        let (c, p) = (
            keypoint_off(&plan, k, &truth, cup),
            keypoint_off(&plan, k + 1, &truth, plate),
        );
        // (on the cup: its centre is 4 cm from its rim's edge)
        assert!(c <= 0.04 && p <= 0.02, "{cup} {c} m, {plate} {p} m off");
    }
}

/// "lift" drawn from a circled block straight up into the air, on seeds 3 and 5 of the varied
/// scenes. The arrow's end shows bare wood, which both views match somewhere (seed 5: two
/// spots of grain whose rays meet 40 cm from the block); no better than the instruction
/// matches its own wood elsewhere, the find says nothing, and the end goes up with the block.
/// How far up comes from the block's size in the views against the instruction's (its own
/// region's; the loose loop's patch matched at half of it, and the lift came out 7 cm).
#[test]
fn a_lift_drawn_into_the_air_goes_up_from_the_block_as_far_as_drawn() {
    use crossinstruct_scenes::{Setting, Task};
    for seed in [3, 5] {
        let (plan, truth) = plan_generated(Task::LiftBlock, seed, Setting::Varied);
        let block = truth["points"]
            .as_array()
            .expect("points")
            .iter()
            .find(|p| p["name"] == "block-2")
            .expect("block-2");
        let at = |v: &Value, i: usize| v[i].as_f64().expect("number");
        let end = &plan["waypoints"]
            .as_array()
            .expect("waypoints")
            .last()
            .expect("a waypoint")["mean"];
        let aside =
            (at(end, 0) - at(&block["position"], 0)).hypot(at(end, 1) - at(&block["position"], 1));
        let up = at(end, 2) - at(&block["position"], 2);
        // (the eval wants the block 8 cm up; in the lab scenes the same sketch goes 10–15 cm)
        assert!(
            aside <= 0.03 && up >= 0.08,
            "seed {seed}: the lift ends {aside} m aside and {up} m above the block"
        );
    }
}

/// "pull" drawn from the marked block of a tower out into the air, on seeds 4 and 10 of the
/// varied scenes: the arrow's end, on bare wood, is matched on wood 40 cm from the tower in
/// both views, a little better than the instruction's own wood matches away from the end (more
/// wood in a view, other scales: by chance). Such a find is the texture again, and the pull goes
/// out with the block as drawn, far enough for the eval's check.
#[test]
fn a_pull_drawn_into_the_air_is_not_sent_to_wood_matched_a_little_better_elsewhere() {
    for seed in [4, 10] {
        succeeds_on_varied(crossinstruct_scenes::Task::Jenga, seed);
    }
}

/// A block circled loosely, on seeds 5 and 8 of the varied scenes: its patch, table and all,
/// matches at half the block's size, and one view sees the block whole at 1.5 times the
/// instruction's size. Its region there is the block (it was refused as too large for the
/// matched scale, and the match's own place, 12 px up the block, put the keypoint 2.5–2.8 cm
/// off).
#[test]
fn a_thing_is_placed_by_its_whole_region_when_the_loops_patch_matched_it_small() {
    // (the eval's grasp takes a block within 1.5 cm of its centre)
    keypoint_within(
        crossinstruct_scenes::Task::InsertOnPeg,
        &[5, 8],
        0,
        "square-block",
        0.01,
    );
}

/// Plans varied layout `seed` of `task` through the CLI and asserts the eval's own check
/// passes it.
fn succeeds_on_varied(task: crossinstruct_scenes::Task, seed: u64) {
    use crossinstruct_scenes::Setting;
    let (plan, _) = plan_generated(task, seed, Setting::Varied);
    let scene = crossinstruct_scenes::generate_in(task, seed, 2, Setting::Varied);
    let waypoints: Vec<crossinstruct_core::trajectory::Waypoint> =
        serde_json::from_value(plan["waypoints"].clone()).expect("waypoints");
    let outcome = crossinstruct_scenes::check(&scene, &waypoints);
    assert!(outcome.success, "seed {seed}: {}", outcome.reason);
}

/// `crossinstruct plan` on a committed task fixture (its instruction and its demo scene): the
/// plan, and the file it was written to (the caller removes it).
fn plan_task_fixture(task: &str) -> (Value, PathBuf) {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../fixtures/tasks")
        .join(task);
    let out_path =
        std::env::temp_dir().join(format!("crossinstruct-{task}-{}.json", std::process::id()));
    let plan = plan_files(
        &root.join("instruction.json"),
        &root.join("scene/scene.json"),
        &out_path,
    );
    (plan, out_path)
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

#[test]
fn refine_runs_the_experiment_on_meta_world_and_writes_its_report_curve_policy_and_dataset() {
    let out = tempfile::tempdir().expect("temp dir");
    let dir = out.path().join("run");
    let json_path = out.path().join("report.json");
    let (dir_arg, json_arg) = (
        dir.to_str().expect("utf-8"),
        json_path.to_str().expect("utf-8"),
    );
    // A tiny budget: what is measured here is the plumbing (the committed instruction planned by
    // the built-in backends on the simulator's renders, demonstrations, BC, TD3+BC, TD3, the
    // evaluation), not what it learns.
    let result = run(
        &[
            "refine",
            "--task",
            "shelf-place-v3",
            "--seeds",
            "101",
            "--eval-seeds",
            "201",
            "--steps",
            "60",
            "--samples",
            "1",
            "--bc-steps",
            "5",
            "--offline-steps",
            "5",
            "--eval-every",
            "60",
            "--hidden",
            "16",
            "--out",
            dir_arg,
            "--json",
            json_arg,
        ],
        "",
    );
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert!(result.status.success(), "{stderr}");
    let stdout = String::from_utf8_lossy(&result.stdout);
    for name in ["open_loop", "bc", "td3", "td3_bc"] {
        assert!(stdout.contains(&format!("  {name} ")), "{stdout}");
    }
    let report = read_json(json_path);
    assert_eq!(report, read_json(dir.join("report.json")));
    assert_eq!(report["task"], "shelf-place-v3");
    assert_eq!(report["conditioning"], "state");
    for name in ["open_loop", "bc", "td3", "td3_bc"] {
        let rate = report[name].as_f64().unwrap_or(-1.0);
        assert!((0.0..=1.0).contains(&rate), "{name}: {report}");
    }
    // One held-back layout, planned: the open loop either solves it or not.
    assert!(
        report["unplanned"].as_array().is_some_and(Vec::is_empty),
        "{report}"
    );
    assert_eq!(report["dataset"]["episodes"], 2);
    let csv = std::fs::read_to_string(dir.join("curve.csv")).expect("curve.csv");
    assert!(
        csv.starts_with("method,env_steps,updates,success_rate\n"),
        "{csv}"
    );
    for file in ["curve.png", "policy.safetensors", "dataset.npz"] {
        let meta = std::fs::metadata(dir.join(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
        assert!(meta.len() > 100, "{file} is empty");
    }
}

#[test]
fn refine_without_an_instruction_for_the_task_says_how_to_sketch_one() {
    let out = tempfile::tempdir().expect("temp dir");
    let dir = out.path().to_str().expect("utf-8");
    let result = run(&["refine", "--task", "door-open-v3", "--out", dir], "");
    assert!(!result.status.success());
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert!(
        stderr.contains("no committed instruction for door-open-v3"),
        "{stderr}"
    );
    assert!(
        stderr.contains("crossinstruct sim scene --task door-open-v3 --seed 0"),
        "{stderr}"
    );
    let bad = run(&["refine", "--seeds", "9-3", "--out", dir], "");
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("9-3"));
}

/// The yellow cup and the yellow plate, on seeds 4 and 5 of the varied scenes: the cup's patch
/// matched the plate (lit otherwise, the cup's own yellow had drifted) and the plate's the cup.
/// A cup stands and a plate lies, from any camera looking down at a slant: the cup seen lying
/// in every view is the plate, and every cup goes on its plate (before, the yellow one did not).
#[test]
fn a_cup_is_not_taken_for_a_plate_of_its_colour() {
    for seed in [4, 5] {
        succeeds_on_varied(crossinstruct_scenes::Task::CupsOnPlates, seed);
    }
}

/// The red cup, circled under the gripper in the instruction, on seeds 1 and 7 of the varied
/// scenes: the fingers hide half of it there, so the region its find grew in a view, from the
/// cup's edge, ran past what that half allows and was refused; the cup was placed where the
/// find put its centre instead, 2.4 cm off. It reaches as far as its loop is wide.
#[test]
fn a_thing_cut_short_in_the_instruction_is_placed_by_its_whole_region_in_a_view() {
    keypoint_within(
        crossinstruct_scenes::Task::CupsOnPlates,
        &[1, 7],
        0,
        "cup-red",
        0.01,
    );
}

/// The yellow plate the last arrow ends on, on seed 50 of the varied scenes: the second view
/// sees it nearer and longer than the instruction does, and its region, grown from the find at
/// its rim, ran past twice the root of the plate's area and was refused (the plate was placed
/// at the rim, 4.6 cm off, and the cup put down half off it).
#[test]
fn a_flat_thing_found_by_its_rim_is_placed_at_its_middle() {
    keypoint_within(
        crossinstruct_scenes::Task::CupsOnPlates,
        &[50],
        7,
        "plate-yellow",
        0.01,
    );
}

/// The drawer's dark handle, on seeds 15 and 30 of the varied scenes: the second view sees the
/// drawer's front at a slant, the handle there matches its patch less well than the gripper's
/// dark fingers on its epipolar line do, and the fingers were taken (56 and 14 cm off). The handle
/// is set in the orange front in the instruction, and is seen in it from anywhere; the fingers
/// in the air have none of it around them.
#[test]
fn a_thing_set_in_a_surface_is_not_found_where_none_of_it_is() {
    keypoint_within(
        crossinstruct_scenes::Task::CloseDrawer,
        &[15, 30],
        0,
        "drawer",
        0.02,
    );
}

/// The red cup, circled under the gripper in the instruction, on seeds 13 and 15 of the varied
/// scenes: its loop holds the gripper's fingertips too, and the whole loop's patch was matched
/// where fingers and red are (3 and 5 cm off). The cup is its red region and a rim around it.
#[test]
fn a_circled_thing_is_matched_by_its_own_outline_not_by_what_else_its_loop_holds() {
    // (the eval's grasp takes a cup within about its radius, 2.4 cm)
    keypoint_within(
        crossinstruct_scenes::Task::CupsOnPlates,
        &[13, 15],
        0,
        "cup-red",
        0.01,
    );
}

/// "3×" along a red line, on seeds 15 and 16 of the varied scenes, whose two views look at the
/// line from opposite sides. Seed 15: one view sees the line nearly end on, so its ends look
/// shorter there than their depth says, and the true pairing of ends failed the size test;
/// a bar's end is sized by the bar's length, which says nothing of depth. Seed 16: one end's
/// sight lines cross the other end's 11 cm above the table, and that pairing met as well as
/// the true one; paired together, the other ends then meet 16 cm below it, so it is not taken.
/// Before, the strokes were drawn in the air (no stroke along the line).
#[test]
fn a_lines_ends_are_paired_across_views_together_whatever_their_foreshortening() {
    for seed in [15, 16] {
        succeeds_on_varied(crossinstruct_scenes::Task::Saw, seed);
    }
}

/// The arrow's end drawn just above the peg's top, on seeds 89, 125 and 196 of the varied
/// scenes, where one view sees the gripper's fingers right behind the peg and the instruction
/// shows wood there: the whole patch was matched on wood at the table's far edge, with none of
/// the peg near, and the block was carried 23–33 cm from the peg. The end is placed beside
/// where the peg itself is found (on seed 196 the peg hidden in part behind the gripper, found
/// by its whole outline).
#[test]
fn an_arrows_end_drawn_beside_a_thing_is_found_beside_it_when_something_stands_behind() {
    for seed in [89, 125, 196] {
        succeeds_on_varied(crossinstruct_scenes::Task::InsertOnPeg, seed);
    }
}

/// The arrow's end drawn just above the peg's top, on seeds 35, 152 and 179 of the varied
/// scenes: matched in each view on its own, the point in the air landed at heights the two
/// views disagree on, and the joint choice slid one find along its epipolar line, 1.5–3 cm to
/// the peg's side; the block was let go off the peg. Placed beside the peg found jointly —
/// along each view's vertical as far in metres as the instruction drew it — it is above it.
#[test]
fn an_arrows_end_drawn_above_a_thing_is_placed_above_it_in_every_view() {
    for seed in [35, 152, 179] {
        succeeds_on_varied(crossinstruct_scenes::Task::InsertOnPeg, seed);
    }
}

/// The block half behind the gripper's fingers in one view (seeds 39, 99 and 193 of the
/// varied scenes): placed at the middle of what shows, it was 2.2–3.4 cm off, and the gripper
/// closed beside it. Seen smaller there than the other view says it is, it is placed by its
/// whole outline where that covers what shows and none of the table.
#[test]
fn a_thing_hidden_in_part_in_a_view_is_placed_by_its_whole_outline() {
    keypoint_within(
        crossinstruct_scenes::Task::InsertOnPeg,
        &[39, 99, 193],
        0,
        "square-block",
        0.012,
    );
}

/// A block repainted so its hue lies at the edge of what is alike to the instruction's (seed
/// 110 of the varied scenes): only its darker front was of the instruction's colour, and the
/// block was placed 3 cm low, at that front's middle. It is grown with its own shade in each
/// view.
#[test]
fn a_thing_repainted_is_grown_with_its_own_shade_in_each_view() {
    keypoint_within(
        crossinstruct_scenes::Task::InsertOnPeg,
        &[110],
        0,
        "square-block",
        0.012,
    );
}
