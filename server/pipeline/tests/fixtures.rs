//! The built-in backends end to end on every Meta-World fixture (4 tasks × 3 seeds), checked
//! against truth.json with the tolerances of the fixtures' README, plus the pipeline's contract:
//! shapes, progress, transcript, `vlm_only`, cancellation and clear failures.

mod common;

use common::*;
use crossinstruct_core::plan::{Mode, Plan, Stage};
use crossinstruct_core::trajectory::Waypoint;
use crossinstruct_pipeline::{
    Pipeline, PipelineConfig, PipelineError, PlanOptions, load_job_input,
};
use std::path::PathBuf;

async fn plan(task: &str, seed: &str) -> Plan {
    let p = Pipeline::new(PipelineConfig::default()).unwrap();
    let sink = Sink::default();
    let plan = p
        .run(&job(task, seed, Mode::Crossinstruct), &sink)
        .await
        .unwrap_or_else(|e| panic!("{task}/{seed}: {e}"));
    check_shape(&plan, 2);
    // Progress: every stage, in order, ending at 1.
    let reports = sink.reports.lock().unwrap();
    let stages: Vec<Stage> = reports.iter().map(|r| r.stage).collect();
    for s in Stage::ALL {
        assert!(stages.contains(&s), "{task}/{seed}: no progress for {s:?}");
    }
    assert!(reports.windows(2).all(|w| w[0].fraction <= w[1].fraction));
    assert_eq!(reports.last().unwrap().fraction, 1.0);
    plan
}

fn check_shape(plan: &Plan, views: usize) {
    assert_eq!(plan.horizon, 50);
    assert_eq!(plan.waypoints.len(), 50);
    assert_eq!(plan.trajectories_2d.len(), views);
    assert!(plan.trajectories_2d.iter().all(|t| t.len() == 50));
    assert!(plan.keypoints.iter().all(|k| k.pixels.len() == views));
    for w in &plan.waypoints {
        let n: f64 = w.orientation.iter().map(|v| v * v).sum::<f64>().sqrt();
        assert!((n - 1.0).abs() < 1e-9);
        assert!(w.gripper == 0.0 || w.gripper == 1.0);
        assert!(w.cov[0][0] > 0.0 && w.cov[1][1] > 0.0 && w.cov[2][2] > 0.0);
    }
    let stages: Vec<Stage> = plan.transcript.iter().map(|e| e.stage).collect();
    for s in Stage::for_mode(plan.mode) {
        assert!(stages.contains(s), "no transcript entry for {s:?}");
    }
}

/// The object keypoint (role "object") lands on the named object in every view.
fn object_on_target(plan: &Plan, task: &str, seed: &str, label: &str) {
    let k = plan
        .keypoints
        .iter()
        .find(|k| k.metadata.get("role").and_then(|r| r.as_str()) == Some("object"))
        .expect("an object keypoint");
    for (v, px) in k.pixels.iter().enumerate() {
        let image = format!("{seed}/view{v}.png");
        let (_, truth, radius) = pointing_targets(task, &image)
            .into_iter()
            .find(|t| t.0 == label)
            .unwrap();
        let px = px.unwrap_or_else(|| panic!("{task} {image}: {label} not found"));
        let d = dist2(px.uv, truth);
        assert!(
            d <= radius,
            "{task} {image}: {label} at {:?}, truth {truth:?}, {d:.1} px > {radius}",
            px.uv
        );
    }
}

fn xy(a: [f64; 3]) -> [f64; 2] {
    [a[0], a[1]]
}

/// The step where the gripper first closes, and the first where it opens after that.
fn grasp_and_release(plan: &Plan) -> (usize, Option<usize>) {
    let close = plan
        .waypoints
        .iter()
        .position(|w| w.gripper >= 0.5)
        .expect("a gripper close");
    let open = plan.waypoints[close..]
        .iter()
        .position(|w| w.gripper < 0.5)
        .map(|i| close + i);
    (close, open)
}

#[tokio::test]
async fn coffee_push_takes_the_mug_and_lets_go_of_it_on_the_marker() {
    for seed in SEEDS {
        let task = "coffee-push-v3";
        let plan = plan(task, seed).await;
        object_on_target(&plan, task, seed, "the mug");
        let mug = truth_point(task, seed, "mug");
        let goal = truth_point(task, seed, "goal");
        let (close, open) = grasp_and_release(&plan);
        let at = plan.waypoints[close].mean;
        assert!(
            dist(at, mug) <= 0.015,
            "{seed}: closes at {at:?}, mug {mug:?}"
        );
        assert!(plan.waypoints[..close].iter().all(|w| w.gripper == 0.0));
        // Slid along the table at the mug's height, let go of within 7 cm of the marker.
        let open = open.expect("lets go of the mug");
        let carried = &plan.waypoints[close..open];
        assert!(
            carried.iter().all(|w| (w.mean[2] - at[2]).abs() <= 0.01),
            "{seed}: lifted"
        );
        let release = plan.waypoints[open].mean;
        assert!(
            dist2(xy(release), xy(goal)) <= 0.07,
            "{seed}: lets go at {release:?}, goal {goal:?}"
        );
    }
}

/// The plan's lowest waypoint within `radius` metres (across) of the vertical through `point`.
fn lowest_over(plan: &Plan, point: [f64; 3], radius: f64) -> Option<&Waypoint> {
    plan.waypoints
        .iter()
        .filter(|w| dist2(xy(w.mean), xy(point)) <= radius)
        .min_by(|a, b| a.mean[2].total_cmp(&b.mean[2]))
}

#[tokio::test]
async fn button_press_comes_down_onto_the_button_along_the_arrow() {
    for seed in SEEDS {
        let task = "button-press-topdown-v3";
        let plan = plan(task, seed).await;
        let button = truth_point(task, seed, "button");
        let goal = truth_point(task, seed, "goal");
        let lowest = lowest_over(&plan, button, 0.05).expect("reaches the button");
        // Down past the depth the cap must reach (what is pressed stops the hand), over the cap.
        assert!(
            lowest.mean[2] <= goal[2],
            "{seed}: lowest z {} above goal {}",
            lowest.mean[2],
            goal[2]
        );
        // Within the cap's radius (2.5 cm) of its axis: on the cap.
        assert!(
            dist2(xy(lowest.mean), xy(button)) <= 0.025,
            "{seed}: presses at {:?}, button {button:?}",
            lowest.mean
        );
        // The arrow is drawn straight down onto the cap: once above it (5 cm over the cap, within
        // 3 cm of its vertical), the hand stays over the cap down to the lowest point.
        let above = plan.waypoints[..lowest.t]
            .iter()
            .rposition(|w| w.mean[2] >= button[2] + 0.05 && dist2(xy(w.mean), xy(button)) <= 0.03)
            .expect("comes from above the cap");
        for w in &plan.waypoints[above..=lowest.t] {
            assert!(
                dist2(xy(w.mean), xy(button)) <= 0.03,
                "{seed}: step {} at {:?}, button {button:?}",
                w.t,
                w.mean
            );
        }
        // The arrow turns down in the air right above the cap (drawn within a few pixels of
        // its vertical, 5 mm there): that turn goes with the cap, wherever the wall behind it
        // is, so the descent starts over the cap, 10 cm up.
        let descent = plan.waypoints[..lowest.t]
            .iter()
            .rposition(|w| w.mean[2] >= button[2] + 0.10)
            .expect("comes from 10 cm above the cap");
        let start = plan.waypoints[descent].mean;
        assert!(
            dist2(xy(start), xy(button)) <= 0.015,
            "{seed}: the descent starts at {start:?}, button {button:?}"
        );
        assert!(
            plan.waypoints.iter().all(|w| w.gripper == 1.0),
            "pressed with a closed fist"
        );
    }
}

#[tokio::test]
async fn plate_slide_pushes_from_behind_towards_the_net() {
    for seed in SEEDS {
        let task = "plate-slide-v3";
        let plan = plan(task, seed).await;
        object_on_target(&plan, task, seed, "the plate");
        let plate = truth_point(task, seed, "plate");
        let goal = truth_point(task, seed, "goal");
        // Too flat to hold: pushed with the closed fist, from behind, at the plate's height.
        assert!(plan.waypoints.iter().all(|w| w.gripper == 1.0));
        let low: Vec<_> = plan
            .waypoints
            .iter()
            .filter(|w| (w.mean[2] - plate[2]).abs() <= 0.015)
            .collect();
        let (behind, last) = (
            low.first().expect("comes down to the plate"),
            low.last().expect("pushes"),
        );
        // Behind as seen from the goal: at least 3 cm back from the plate, within 3 cm of the
        // line from the goal through it.
        let g = [goal[0] - plate[0], goal[1] - plate[1]];
        let u = [g[0] / g[0].hypot(g[1]), g[1] / g[0].hypot(g[1])];
        let b = [behind.mean[0] - plate[0], behind.mean[1] - plate[1]];
        let (back, across) = (
            -(b[0] * u[0] + b[1] * u[1]),
            (b[0] * u[1] - b[1] * u[0]).abs(),
        );
        assert!(
            back >= 0.03 && across <= 0.03,
            "{seed}: not behind the plate: {:?} ({back} m back, {across} m across)",
            behind.mean
        );
        let d = [last.mean[0] - behind.mean[0], last.mean[1] - behind.mean[1]];
        let cos = (d[0] * g[0] + d[1] * g[1]) / (d[0].hypot(d[1]) * g[0].hypot(g[1]));
        assert!(
            cos >= 25f64.to_radians().cos(),
            "{seed}: pushes {:.0}° off the goal",
            cos.acos().to_degrees()
        );
        // The fist stops short of the goal with the plate ahead of it (the truth plan: 6 cm).
        assert!(
            last.mean[1] <= goal[1] + 0.02 && last.mean[1] >= goal[1] - 0.12,
            "{seed}: ends at {:?}",
            last.mean
        );
    }
}

#[tokio::test]
async fn window_close_moves_the_handle_along_minus_x_until_it_stops() {
    for seed in SEEDS {
        let task = "window-close-v3";
        let plan = plan(task, seed).await;
        let handle = truth_point(task, seed, "handle");
        let goal = truth_point(task, seed, "goal");
        let (close, open) = grasp_and_release(&plan);
        let open = open.expect("lets go");
        let moved = &plan.waypoints[close..=open];
        // Along −x, level, from the handle's side of the window on past where it closes
        // ("close": until the window stops the hand). Where along the bar the hand takes it is
        // only as good as the side view's match of the bar (see the pointer test).
        assert!(
            moved
                .windows(2)
                .all(|w| w[1].mean[0] <= w[0].mean[0] + 1e-9)
        );
        let z0 = moved[0].mean[2];
        assert!(
            moved.iter().all(|w| (w.mean[2] - z0).abs() <= 0.01),
            "{seed}: not level"
        );
        assert!(
            (moved[0].mean[0] - handle[0]).abs() <= 0.06,
            "{seed}: starts at {:?}, handle {handle:?}",
            moved[0].mean
        );
        let end = moved[moved.len() - 1].mean;
        assert!(
            end[0] <= goal[0],
            "{seed}: stops at x = {:.3}, goal {:.3}",
            end[0],
            goal[0]
        );
    }
}

/// The keypoint of the thing circled in the instruction.
fn circled(plan: &Plan) -> [f64; 3] {
    plan.keypoints
        .iter()
        .find(|k| k.label.starts_with("the thing circled"))
        .and_then(|k| k.position)
        .expect("the circled thing is placed")
}

/// Truth point `name` of a `fixtures/sim` layout, with the plan's circled keypoint asserted
/// within `tolerance` metres of it.
fn circled_near(plan: &Plan, task: &str, seed: &str, name: &str, tolerance: f64) -> [f64; 3] {
    let truth = sim_truth_point(task, seed, name);
    let found = circled(plan);
    assert!(
        dist(found, truth) <= tolerance,
        "{name} found at {found:?}, truth {truth:?}"
    );
    truth
}

/// The built-in plan for a layout of `fixtures/sim`.
async fn sim_plan(task: &str, seed: &str) -> Plan {
    let p = Pipeline::new(PipelineConfig::default()).unwrap();
    p.run(&sim_job(task, seed), &Sink::default()).await.unwrap()
}

/// The red end of the lever stands just below the gripper, and the red arm runs along the
/// epipolar line of the lever in the second view: the arm, far larger than the lever's end, is
/// not it. The end is about 4 cm long, its truth is its top centre and the keypoint its centroid:
/// within 3 cm.
#[tokio::test]
async fn handle_press_takes_the_red_lever_not_the_red_arm_behind_it() {
    let (task, seed) = ("handle-press-v3", "seed107");
    let plan = sim_plan(task, seed).await;
    let handle = circled_near(&plan, task, seed, "handle", 0.03);
    // And the press comes down over it, to the depth it must be pressed to.
    let goal = sim_truth_point(task, seed, "goal");
    let lowest = lowest_over(&plan, handle, 0.03).expect("reaches the lever");
    assert!(
        lowest.mean[2] <= goal[2] + 0.02,
        "lowest over the lever {:?}, goal {goal:?}",
        lowest.mean
    );
}

/// A door-open layout's plan: where it placed the bar (the circled keypoint, asserted on the
/// bar: within 3 cm of the middle of a bar 10 cm long), the bar's true axis, and where the
/// gripper closes (the first waypoint with it closed).
async fn door_grasp(seed: &str) -> ([f64; 3], [f64; 3], [f64; 3]) {
    let task = "door-open-v3";
    let plan = sim_plan(task, seed).await;
    let handle = circled_near(&plan, task, seed, "handle", 0.03);
    let (close, _) = grasp_and_release(&plan);
    (circled(&plan), handle, plan.waypoints[close].mean)
}

/// The door's handle moved a bar's half length along itself since the instruction, so in the
/// instruction's own view much of the bar lies where the bar was and did not change. Found
/// whole where it was, the bar is followed into the second view (which sees it end on, past
/// the gripper's finger) and now read there also with its own colours, as the finds of what
/// moved are; it was not, and the bar's far end won (4.5 cm off; the plan failed in the
/// simulator). The hand then closes on the bar, at or below its axis.
#[tokio::test]
async fn door_open_takes_the_handle_bar_where_much_of_it_did_not_change() {
    let (_, handle, grasp) = door_grasp("seed108").await;
    assert!(
        grasp[2] <= handle[2] && dist(grasp, handle) <= 0.03,
        "closes at {grasp:?}, the bar's axis at {handle:?}"
    );
}

/// Pads closing above a bar's axis push it out of the hand; in the simulator the door then
/// stays shut (Meta-World door-open, seed 116: placed 6 mm above the axis, the plan failed; 1
/// cm lower it succeeded). The hand closes below where the bar was placed by twice the
/// standard deviation of that height, which takes it below the axis here.
#[tokio::test]
async fn door_open_closes_the_hand_below_the_bar_it_placed() {
    let (placed, handle, grasp) = door_grasp("seed116").await;
    assert!(
        grasp[2] < placed[2] - 0.005 && grasp[2] <= handle[2],
        "closes at {grasp:?}; the bar placed at {placed:?}, its axis at {handle:?}"
    );
}

/// A small brown block on a brown wooden table: in the second view the epipolar line of the
/// block runs on over the wood, whose grain the patch around the block resembles as well as the
/// block itself. The block's own colour is not on the wood.
#[tokio::test]
async fn sweep_into_takes_the_brown_cube_not_the_wood_beside_it() {
    let (task, seed) = ("sweep-into-v3", "seed103");
    let plan = sim_plan(task, seed).await;
    // The wood the old choice took lay 13 cm off, below the table.
    let cube = circled_near(&plan, task, seed, "cube", 0.02);
    // The sweep starts at the cube.
    let nearest = plan
        .waypoints
        .iter()
        .map(|w| dist(w.mean, cube))
        .fold(f64::INFINITY, f64::min);
    assert!(nearest <= 0.02, "the plan passes {nearest} m from the cube");
}

/// The block's match in the instruction's own view sits a few pixels off the block, and the
/// epipolar line of that match passes beside the block in the second view, over wood only.
/// Followed from the block's own region instead, the line crosses it.
#[tokio::test]
async fn sweep_into_follows_the_cube_from_its_own_region_when_its_match_sits_off_it() {
    let (task, seed) = ("sweep-into-v3", "seed124");
    let plan = sim_plan(task, seed).await;
    // Followed from the match alone, the keypoint lay 15 cm off, below the table.
    circled_near(&plan, task, seed, "cube", 0.02);
}

/// The red goal marker stands just behind the mug as the second view sees it: hidden there,
/// its epipolar line is matched on something else, 8 cm off the height the mug is pushed at.
/// The view that took the instruction sees the marker; the push goes there.
#[tokio::test]
async fn a_push_goes_where_the_instruction_view_sees_its_end_when_the_other_view_cannot() {
    let (task, seed) = ("coffee-push-v3", "seed112");
    let plan = sim_plan(task, seed).await;
    let (mug, goal) = (
        sim_truth_point(task, seed, "mug"),
        sim_truth_point(task, seed, "goal"),
    );
    // The push's end: of the waypoints at the mug's height, the one it is carried farthest to.
    let end = plan
        .waypoints
        .iter()
        .map(|w| w.mean)
        .filter(|p| (p[2] - mug[2]).abs() <= 0.03)
        .max_by(|a, b| dist2(xy(*a), xy(mug)).total_cmp(&dist2(xy(*b), xy(mug))))
        .expect("a push at the mug's height");
    // The mug must end within 7 cm of the marker; carried by the sketch's move instead, the
    // push ended 11 cm short of it.
    let off = dist2(xy(end), xy(goal));
    assert!(
        off <= 0.05,
        "the push ends at {end:?}, {off} m from {goal:?}"
    );
}

/// A white mug, and the gripper's white fingers standing where they stood when the instruction
/// was drawn. In the second view the mug's epipolar line crosses the fingers, which match the
/// mug better than the mug does there; taken, they put the mug 12 cm up in the air and the push
/// 20 cm off it. The view the instruction was drawn from shows the fingers unmoved on that
/// find's own epipolar line: the mug is looked for elsewhere, and found.
#[tokio::test]
async fn the_gripper_that_stood_still_is_not_taken_for_the_mug_beside_it() {
    let (task, seed) = ("coffee-push-v3", "seed104");
    let plan = sim_plan(task, seed).await;
    circled_near(&plan, task, seed, "mug", 0.02);
}

/// The saw task's fixture (`fixtures/tasks/saw`, our own renderer): an arrow drawn along a
/// thin red line from one end to the other, "3×", planned for a layout where the line has
/// turned. A patch at either end of a thin line matches anywhere along it, so each end is found
/// at an end of the line's own bar; and the path, carried by two ends that turned, keeps to
/// the line instead of bowing off it.
#[tokio::test]
async fn a_stroke_drawn_along_a_line_is_found_at_its_ends_and_keeps_to_it() {
    let (plan, truth) = own_task_plan("saw").await;
    let line = &truth["objects"][0];
    let at = |k: usize| line["position"][k].as_f64().unwrap();
    let (yaw, half) = (
        line["yaw"].as_f64().unwrap(),
        line["shape"]["half"][0].as_f64().unwrap(),
    );
    let (s, c) = yaw.sin_cos();
    // Where a point is along the line from its centre, and how far across it.
    let on_line = |p: [f64; 3]| {
        let (dx, dy) = (p[0] - at(0), p[1] - at(1));
        (c * dx + s * dy, -s * dx + c * dy)
    };
    // The arrow runs from 0.9 of the way to one end to 0.9 of the way to the other.
    let mut ends: Vec<f64> = plan
        .keypoints
        .iter()
        .map(|k| {
            let p = k
                .position
                .unwrap_or_else(|| panic!("{} is placed", k.label));
            let (along, across) = on_line(p);
            assert!(
                across.abs() <= 0.01 && p[2].abs() <= 0.01,
                "{} at {p:?}: {across} m across the line",
                k.label
            );
            along
        })
        .collect();
    ends.sort_by(f64::total_cmp);
    for (end, expected) in ends.iter().zip([-0.9 * half, 0.9 * half]) {
        assert!(
            (end - expected).abs() <= 0.02,
            "an end at {end} along the line, drawn at {expected}"
        );
    }
    // Within the saw check's 1.5 cm of the line, all the way.
    for w in &plan.waypoints {
        let (along, across) = on_line(w.mean);
        assert!(
            across.abs() <= 0.015 && along.abs() <= half + 0.02,
            "step {}: {across} m across the line, {along} along",
            w.t
        );
    }
}

/// The built-in plan for a task of our own renderer's fixtures (`fixtures/tasks/<task>`), with
/// its truth.
async fn own_task_plan(task: &str) -> (Plan, serde_json::Value) {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures/tasks")
        .join(task);
    let input = load_job_input(
        &[root.join("instruction.json")],
        &root.join("scene/scene.json"),
        Mode::Crossinstruct,
        PlanOptions::default(),
    )
    .expect("fixture loads");
    let plan = Pipeline::new(PipelineConfig::default())
        .unwrap()
        .run(&input, &Sink::default())
        .await
        .unwrap();
    (plan, json(&root.join("scene/truth.json")))
}

/// "pick" the ball, "drop" it at the bin (`fixtures/tasks/rubbish-in-bin`, our own renderer):
/// the pointer places the bin at the middle of what the views see of it, 7 cm up a 14 cm bin;
/// the ball is let go above the rim, over the bin.
#[tokio::test]
async fn what_is_dropped_into_a_bin_is_let_go_above_its_rim() {
    let (plan, truth) = own_task_plan("rubbish-in-bin").await;
    let object = |name: &str| {
        truth["objects"]
            .as_array()
            .and_then(|o| o.iter().find(|o| o["name"] == name))
            .cloned()
            .unwrap_or_else(|| panic!("{name} in truth"))
    };
    let (bin, ball) = (object("bin"), object("rubbish"));
    let f = |v: &serde_json::Value| v.as_f64().unwrap();
    let (centre, half) = (&bin["position"], &bin["shape"]["half"]);
    let rim = 2.0 * f(&half[2]);
    let ball_radius = f(&ball["shape"]["radius"]);
    let release = plan
        .waypoints
        .windows(2)
        .find(|w| w[0].gripper == 1.0 && w[1].gripper == 0.0)
        .map(|w| w[0].mean)
        .expect("the ball is let go");
    // Held by its middle, the ball's bottom is a radius below the hand.
    assert!(
        release[2] - ball_radius >= rim,
        "let go at {release:?}, the rim at {rim} m"
    );
    for k in 0..2 {
        assert!(
            (release[k] - f(&centre[k])).abs() <= f(&half[k]) - ball_radius,
            "let go at {release:?}, not over the bin at {centre}"
        );
    }
}

/// Four cups, each circled and carried by an arrow to the plate of its colour
/// (`fixtures/tasks/cups-on-plates`, our own renderer). The yellow cup's patch matches the
/// yellow plate best, 5 cm from where the plate's arrow end is found, on the same plate: one
/// spot, so the cup is looked for again and found. The blue and yellow plates stand a row
/// behind the cups, 40 cm deeper from the instruction's camera: drawn on a thing, each end is
/// that thing however deep it is.
#[tokio::test]
async fn each_cup_and_each_plate_is_found_where_it_is() {
    let (plan, truth) = own_task_plan("cups-on-plates").await;
    let position = |name: &str| {
        let o = truth["objects"]
            .as_array()
            .and_then(|o| o.iter().find(|o| o["name"] == name))
            .unwrap_or_else(|| panic!("{name} in truth"));
        [0, 1, 2].map(|k| o["position"][k].as_f64().unwrap())
    };
    let expected = [
        "cup-red",
        "plate-red",
        "cup-green",
        "plate-green",
        "cup-blue",
        "plate-blue",
        "cup-yellow",
        "plate-yellow",
    ];
    assert_eq!(plan.keypoints.len(), expected.len());
    for (k, name) in plan.keypoints.iter().zip(expected) {
        let found = k
            .position
            .unwrap_or_else(|| panic!("{} is placed", k.label));
        let at = position(name);
        // (the truth is the thing's base centre, the find its middle: a cup is 6 cm tall)
        let off = dist2(xy(found), xy(at));
        assert!(off <= 0.03, "{}: {found:?}, {name} at {at:?}", k.label);
    }
    // And each cup is let go over its plate, in the order drawn.
    let releases: Vec<[f64; 3]> = plan
        .waypoints
        .windows(2)
        .filter(|w| w[0].gripper == 1.0 && w[1].gripper == 0.0)
        .map(|w| w[0].mean)
        .collect();
    assert_eq!(releases.len(), 4, "{releases:?}");
    for (r, plate) in releases.iter().zip(expected.iter().skip(1).step_by(2)) {
        let at = position(plate);
        assert!(
            dist2(xy(*r), xy(at)) <= 0.03,
            "let go at {r:?}, {plate} at {at:?}"
        );
    }
}

#[tokio::test]
async fn vlm_only_skips_pointing_and_still_plans() {
    let p = Pipeline::new(PipelineConfig::default()).unwrap();
    let sink = Sink::default();
    let plan = p
        .run(&job("coffee-push-v3", "seed101", Mode::VlmOnly), &sink)
        .await
        .unwrap();
    assert_eq!(plan.mode, Mode::VlmOnly);
    check_shape(&plan, 2);
    assert!(plan.transcript.iter().all(|e| e.stage != Stage::Pointing));
    assert!(
        sink.reports
            .lock()
            .unwrap()
            .iter()
            .all(|r| r.stage != Stage::Pointing)
    );
    assert_eq!(plan.backends.pointer, "none");
}

#[tokio::test]
async fn cancellation_stops_between_stages() {
    let p = Pipeline::new(PipelineConfig::default()).unwrap();
    let sink = Sink {
        cancel_after: Some(1),
        ..Sink::default()
    };
    let r = p
        .run(
            &job("coffee-push-v3", "seed101", Mode::Crossinstruct),
            &sink,
        )
        .await;
    assert_eq!(r.unwrap_err(), PipelineError::Cancelled);
}

#[tokio::test]
async fn an_uninterpretable_sketch_fails_permanently_saying_why() {
    let p = Pipeline::new(PipelineConfig::default()).unwrap();
    let mut input = job("coffee-push-v3", "seed101", Mode::Crossinstruct);
    input.instructions[0].sketch.texts[0].text = "juggle".into();
    input.instructions[0]
        .sketch
        .strokes
        .retain(|s| s.kind == crossinstruct_core::domain::StrokeKind::Ellipse);
    match p.run(&input, &Sink::default()).await {
        Err(PipelineError::Permanent(m)) => {
            assert!(m.contains("no arrow") && m.contains("stroke 1"), "{m}")
        }
        other => panic!("expected a permanent failure, got {other:?}"),
    }
    let mut one_view = job("coffee-push-v3", "seed101", Mode::Crossinstruct);
    one_view.scene.views.truncate(1);
    assert!(
        matches!(p.run(&one_view, &Sink::default()).await, Err(PipelineError::Permanent(m)) if m.contains("2 calibrated views"))
    );
}

#[tokio::test]
async fn an_arrow_labelled_with_a_word_outside_the_vocabulary_is_followed_as_drawn() {
    // The coffee sketch, its label replaced by a word the reasoner does not know: the arrow is
    // followed as drawn from the mug to the marker, the gripper never changes, and the
    // transcript says how the word was read.
    let p = Pipeline::new(PipelineConfig::default()).unwrap();
    for seed in SEEDS {
        let mut input = job("coffee-push-v3", seed, Mode::Crossinstruct);
        input.instructions[0].sketch.texts[0].text = "frobnicate".into();
        let plan = p
            .run(&input, &Sink::default())
            .await
            .unwrap_or_else(|e| panic!("{seed}: {e}"));
        let (mug, goal) = (
            truth_point("coffee-push-v3", seed, "mug"),
            truth_point("coffee-push-v3", seed, "goal"),
        );
        assert!(
            plan.waypoints.iter().all(|w| w.gripper == 0.0),
            "{seed}: the gripper changed"
        );
        let (first, last) = (
            plan.waypoints[0].mean,
            plan.waypoints[plan.waypoints.len() - 1].mean,
        );
        assert!(
            dist2(xy(first), xy(mug)) <= 0.03,
            "{seed}: starts at {first:?}, mug {mug:?}"
        );
        assert!(
            dist2(xy(last), xy(goal)) <= 0.05,
            "{seed}: ends at {last:?}, goal {goal:?}"
        );
        let reading = plan
            .transcript
            .iter()
            .find(|e| e.stage == Stage::Reasoning)
            .map(|e| e.response.to_string())
            .unwrap_or_default();
        assert!(
            reading.contains("frobnicate → not in the vocabulary: follow the arrow as drawn"),
            "{reading}"
        );
    }
}

#[tokio::test]
async fn plan_files_writes_the_plan() {
    let root = fixtures();
    let out = std::env::temp_dir().join(format!("crossinstruct-plan-{}.json", std::process::id()));
    let plan = crossinstruct_pipeline::plan_files(
        &root.join("coffee-push-v3/demo/instruction.json"),
        &root.join("coffee-push-v3/seed102/scene.json"),
        Mode::Crossinstruct,
        Some(&out),
    )
    .await
    .unwrap();
    let back: Plan = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    assert_eq!(back.waypoints.len(), plan.waypoints.len());
    assert_eq!(back.backends.reasoner, "builtin-reasoner");
    let _ = std::fs::remove_file(out);
}

#[test]
fn the_pipeline_is_shareable_and_its_future_can_be_spawned() {
    fn send_sync<T: Send + Sync>() {}
    fn send<T: Send>(_: &T) {}
    send_sync::<Pipeline>();
    let p = Pipeline::new(PipelineConfig::default()).unwrap();
    let input = job("coffee-push-v3", "seed101", Mode::Crossinstruct);
    let sink = Sink::default();
    let fut = p.run(&input, &sink);
    send(&fut);
}
