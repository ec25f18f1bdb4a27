//! The generator against its own ground truth, and every task's success check against
//! hand-made plans: a correct one passes, one 2 cm short fails, one whose gripper never closes
//! fails (for tasks that need the gripper).

use crossinstruct_scenes::oracle::{self, Spoil, needs_gripper};
use crossinstruct_scenes::world::Shape;
use crossinstruct_scenes::{Task, check, generate, instruction};

#[test]
fn calibrations_reproject_sphere_centres_onto_where_they_were_drawn() {
    let mut checked = 0;
    for task in [Task::RubbishInBin, Task::BasketballInHoop] {
        for seed in 0..4 {
            let scene = generate(task, seed, 3);
            let frames = scene.render();
            let owners = scene.item_owners();
            for (index, object) in scene.objects.iter().enumerate() {
                let Shape::Sphere { radius } = object.shape else {
                    continue;
                };
                for (camera, frame) in scene.cameras.iter().zip(&frames) {
                    let (mut su, mut sv, mut n) = (0.0, 0.0, 0.0);
                    for (k, &item) in frame.item_at.iter().enumerate() {
                        if owners.get(item as usize).copied().flatten() == Some(index) {
                            su += (k % frame.width as usize) as f64;
                            sv += (k / frame.width as usize) as f64;
                            n += 1.0;
                        }
                    }
                    // Only unoccluded views say where the sphere was drawn: its outline's area is
                    // about π(f·r/d)².
                    let depth = camera.point_in_camera(&object.centre()).z;
                    let expected = std::f64::consts::PI * (camera.fx * radius / depth).powi(2);
                    if n < 0.97 * expected {
                        continue;
                    }
                    let drawn = nalgebra::Point2::new(su / n, sv / n);
                    let projected = camera.project(&object.centre()).expect("in front");
                    // A sphere's outline is an ellipse whose centre sits off the projected centre
                    // by about (r/d)²·(distance from the principal point): under 0.2 px here; the
                    // faceted mesh and pixel sampling add less than 0.1 px.
                    let error = (drawn - projected).norm();
                    assert!(
                        error < 0.5,
                        "{task:?} seed {seed}: drawn {drawn:?} projected {projected:?}"
                    );
                    checked += 1;
                }
            }
        }
    }
    assert!(checked >= 16, "only {checked} views checked");
}

#[test]
fn scenes_are_deterministic_by_seed_and_vary_across_seeds() {
    let a = generate(Task::CupsOnPlates, 3, 2);
    let b = generate(Task::CupsOnPlates, 3, 2);
    assert_eq!(a.objects, b.objects);
    assert_eq!(a.render_png(), b.render_png());
    let c = generate(Task::CupsOnPlates, 4, 2);
    assert_ne!(a.objects, c.objects);
}

#[test]
fn every_success_check_passes_a_correct_plan_and_fails_a_spoiled_one() {
    for task in Task::ALL {
        for seed in [0, 7, 13] {
            let scene = generate(task, seed, 2);
            let good = check(&scene, &oracle::plan(&scene, Spoil::NONE));
            assert!(
                good.success,
                "{task:?} seed {seed}: correct plan failed: {}",
                good.reason
            );
            let short = check(
                &scene,
                &oracle::plan(
                    &scene,
                    Spoil {
                        shortfall: 0.02,
                        gripper: true,
                    },
                ),
            );
            assert!(
                !short.success,
                "{task:?} seed {seed}: a plan 2 cm short passed"
            );
            assert!(!short.reason.is_empty());
            if needs_gripper(task) {
                let open = check(
                    &scene,
                    &oracle::plan(
                        &scene,
                        Spoil {
                            shortfall: 0.0,
                            gripper: false,
                        },
                    ),
                );
                assert!(
                    !open.success,
                    "{task:?} seed {seed}: a plan that never grasps passed"
                );
                assert_eq!(open.reason, "gripper never closed", "{task:?}");
            }
        }
    }
}

#[test]
fn an_empty_plan_fails() {
    let scene = generate(Task::SlideBlock, 1, 2);
    assert!(!check(&scene, &[]).success);
}

#[test]
fn every_instruction_is_a_valid_sketch_on_its_image() {
    for task in Task::ALL {
        let ins = instruction(task);
        assert!(
            !ins.sketch.strokes.is_empty() && !ins.sketch.texts.is_empty(),
            "{task:?}"
        );
        ins.sketch
            .validate(ins.width, ins.height)
            .unwrap_or_else(|e| panic!("{task:?}: {e}"));
        assert!(ins.image_png.starts_with(b"\x89PNG"));
    }
}

#[test]
fn committed_task_fixtures_match_the_generator() {
    // If this fails after a deliberate change to the generator or an instruction, regenerate with
    // `cargo run -p crossinstruct-scenes --example write_fixtures` and commit the result.
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/tasks");
    for task in Task::ALL {
        for file in crossinstruct_scenes::fixtures::task_files(task) {
            let committed = std::fs::read(root.join(&file.path))
                .unwrap_or_else(|e| panic!("fixtures/tasks/{}: {e}", file.path));
            assert!(
                committed == file.bytes,
                "fixtures/tasks/{} is stale",
                file.path
            );
        }
    }
}

/// The varied setting moves every camera off the demonstration's rig by at most what it says
/// (20° about the table's vertical and 20 cm), misreports each calibration by 1–2 px, and keeps
/// the demonstration seed nominal; the lab keeps the demonstration's cameras within 3 cm and
/// reports them exactly.
#[test]
fn varied_scenes_move_cameras_and_misreport_calibrations_within_their_ranges() {
    use crossinstruct_scenes::{Setting, generate_in};
    let demo = generate_in(Task::SlideBlock, 0, 2, Setting::Varied);
    let mut turned = 0;
    for seed in 1001..1021 {
        let varied = generate_in(Task::SlideBlock, seed, 2, Setting::Varied);
        let lab = generate_in(Task::SlideBlock, seed, 2, Setting::Lab);
        for i in 0..2 {
            let (nominal, moved, nudged) = (
                demo.cameras[i].centre(),
                varied.cameras[i].centre(),
                lab.cameras[i].centre(),
            );
            // An orbit of up to 20° at the rig's ~1 m from the table centre, then 20 cm.
            let target = nalgebra::Point3::new(0.0, 0.62, 0.05);
            let radius = (nominal - target).xy().norm();
            let orbit = 2.0 * (20f64.to_radians() / 2.0).sin() * radius;
            assert!(
                (moved - nominal).norm() <= orbit + 0.2 + 1e-9,
                "seed {seed}"
            );
            assert!((nudged - nominal).norm() <= 0.03 * 3f64.sqrt() + 1e-9);
            let angle = (moved - target).xy().angle(&(nominal - target).xy());
            if angle > 5f64.to_radians() {
                turned += 1;
            }
            let reported = &varied.calibrations()[i];
            let error =
                (reported.cx - varied.cameras[i].cx).hypot(reported.cy - varied.cameras[i].cy);
            assert!((1.0..=2.0).contains(&error), "seed {seed}: {error} px");
            let exact = &lab.calibrations()[i];
            assert_eq!((exact.cx, exact.cy), (lab.cameras[i].cx, lab.cameras[i].cy));
        }
    }
    // Uniform in ±20°: about three quarters of 40 cameras turn by more than 5°.
    assert!(turned >= 20, "only {turned} of 40 cameras turned");
    assert_eq!(demo.calibrations()[0].cx, demo.cameras[0].cx);
}
