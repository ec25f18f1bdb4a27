//! The real sidecar: Meta-World v3 on MuJoCo, through the protocol. The first run creates the
//! Python environment (`crossinstruct_refine::venv`; `cargo xtask test` installs the EGL libraries
//! it renders with).

use crossinstruct_core::camera::Camera;
use crossinstruct_refine::sidecar::{Limits, META_WORLD_TASKS, Sidecar, SidecarCommand};
use crossinstruct_refine::venv;
use nalgebra::Point3;

fn meta_world() -> Sidecar {
    let env = venv::ensure(&venv::default_dir(), |step| eprintln!("{step}"))
        .unwrap_or_else(|e| panic!("the simulator's environment: {e}"));
    let (sidecar, hello) = Sidecar::spawn(&SidecarCommand::meta_world(&env), Limits::default())
        .unwrap_or_else(|e| panic!("the sidecar should start: {e}"));
    let mut tasks = hello.tasks.clone();
    tasks.sort();
    assert_eq!(tasks, META_WORLD_TASKS, "the sidecar's tasks");
    assert_eq!(
        hello.engine.get("metaworld"),
        Some(&Some("3.1.1".to_string()))
    );
    sidecar
}

#[test]
fn a_short_episode_renders_calibrated_views_moves_the_hand_and_replays_bit_for_bit() {
    let mut sidecar = meta_world();
    let cameras = vec!["corner4".to_string(), "corner".to_string()];
    let first = sidecar
        .reset("shelf-place-v3", 201, &cameras, 96)
        .unwrap_or_else(|e| panic!("reset: {e}"));
    assert_eq!(first.observation.vector.len(), 39);
    assert_eq!(first.views.len(), 2);

    // The published calibration is the camera that took the picture: the hand (the tool centre
    // point, which is in view of both corner cameras) projects inside each image.
    let tcp = Point3::from(first.observation.tcp);
    for view in &first.views {
        let decoded = image::load_from_memory(&view.png).expect("a PNG");
        assert_eq!((decoded.width(), decoded.height()), (96, 96));
        let camera = Camera::from_calibration(&view.calibration).expect("a valid calibration");
        let pixel = camera.project(&tcp).expect("in front of the camera");
        assert!(
            camera.contains(pixel, 0.0),
            "{}: the hand projects to {pixel:?}, outside the image",
            view.camera
        );
    }
    let lo = first.workspace.min;
    let hi = first.workspace.max;
    assert!((0..3).all(|k| lo[k] <= first.observation.tcp[k] && first.observation.tcp[k] <= hi[k]));

    // Ten steps straight up at full speed: Meta-World moves the mocap 1 cm per unit per step; the
    // hand follows it through a weld constraint, so it rises by most of the 10 cm, not more.
    let mut last = first.observation.clone();
    for _ in 0..10 {
        last = sidecar
            .step([0.0, 0.0, 1.0, -1.0])
            .expect("step")
            .observation;
    }
    let rise = last.tcp[2] - first.observation.tcp[2];
    assert!((0.04..=0.105).contains(&rise), "rose {rise} m");

    // A layout is fixed by its seed, whatever ran before.
    let again = sidecar
        .reset("shelf-place-v3", 201, &[], 64)
        .expect("reset again");
    assert_eq!(again.observation, first.observation);
    let other = sidecar
        .reset("shelf-place-v3", 202, &[], 64)
        .expect("another layout");
    assert_ne!(
        other.observation.vector[4..7],
        first.observation.vector[4..7]
    );

    let unknown = sidecar.reset("no-such-task-v3", 0, &[], 64).unwrap_err();
    assert!(
        unknown.to_string().contains("unknown Meta-World v3 task"),
        "{unknown}"
    );
    sidecar.close().expect("close");
}
