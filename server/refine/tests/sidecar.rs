//! The sidecar client against scripted fakes (`fake_sidecar.py`): the protocol's happy path, and
//! every way a sidecar can misbehave (garbage, a hang, a crash, an endless line, a wrong version).

use std::path::PathBuf;
use std::time::{Duration, Instant};

use crossinstruct_refine::controller::Target;
use crossinstruct_refine::episode::{self, EpisodeOptions};
use crossinstruct_refine::sidecar::{Limits, Sidecar, SidecarCommand, SidecarError};

fn fake(mode: &str) -> SidecarCommand {
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fake_sidecar.py");
    SidecarCommand::new("python3").arg(script).arg(mode)
}

fn quick() -> Limits {
    Limits {
        start: Duration::from_secs(20),
        reset: Duration::from_secs(20),
        step: Duration::from_millis(500),
        max_line_bytes: 1 << 20,
    }
}

fn started(mode: &str) -> Sidecar {
    match Sidecar::spawn(&fake(mode), quick()) {
        Ok((sidecar, hello)) => {
            assert_eq!(hello.tasks, ["point-v0"]);
            sidecar
        }
        Err(e) => panic!("the {mode} fake should start: {e}"),
    }
}

#[test]
fn a_tracked_episode_reaches_the_goal_and_reports_the_simulators_success() {
    let mut sidecar = started("good");
    let targets = vec![
        Target {
            xyz: [0.1, 0.6, 0.2],
            closed: false,
        },
        Target {
            xyz: [0.1, 0.6, 0.1],
            closed: true,
        },
    ];
    let options = EpisodeOptions {
        record: true,
        ..EpisodeOptions::default()
    };
    let run = episode::track(&mut sidecar, "point-v0", 101, targets, options).expect("episode");
    assert!(run.success, "{run:?}");
    let first = run.success_step.expect("success step") as usize;
    assert_eq!(run.transitions.len(), first, "stops at the first success");
    let last = run.transitions.last().expect("steps");
    assert!(last.terminal);
    // Transitions chain: each starts where the last one ended.
    for pair in run.transitions.windows(2) {
        assert_eq!(pair[0].next_observation, pair[1].observation);
    }
    sidecar.close().expect("close");
}

#[test]
fn a_refused_request_is_an_error_and_the_sidecar_stays_up() {
    let mut sidecar = started("good");
    let err = sidecar.reset("no-such-task", 0, &[], 64).unwrap_err();
    assert!(!err.is_fatal());
    assert!(
        err.to_string().contains("unknown task 'no-such-task'"),
        "{err}"
    );
    sidecar
        .reset("point-v0", 0, &[], 64)
        .expect("still serving");
}

#[test]
fn a_line_that_is_not_the_protocol_stops_the_sidecar_with_the_line_in_the_message() {
    let mut sidecar = started("garbage");
    let err = sidecar.reset("point-v0", 0, &[], 64).unwrap_err();
    assert!(matches!(err, SidecarError::Garbage { .. }), "{err:?}");
    let text = err.to_string();
    assert!(
        text.contains("not JSON") && text.contains("Warning: something printed"),
        "{text}"
    );
    // Every later call fails at once with the same reason.
    let again = sidecar.step([0.0; 4]).unwrap_err();
    assert!(matches!(again, SidecarError::Stopped(_)), "{again:?}");
    assert!(again.to_string().contains("Warning: something printed"));
}

#[test]
fn json_without_ok_is_refused_as_garbage() {
    let mut sidecar = started("noanswer");
    let err = sidecar.reset("point-v0", 0, &[], 64).unwrap_err();
    assert!(err.to_string().contains("no boolean \"ok\""), "{err}");
}

#[test]
fn a_hung_sidecar_is_killed_after_the_steps_time_limit() {
    let mut sidecar = started("hang");
    sidecar.reset("point-v0", 0, &[], 64).expect("reset");
    let began = Instant::now();
    let err = sidecar.step([0.0; 4]).unwrap_err();
    let waited = began.elapsed();
    assert!(
        matches!(err, SidecarError::Timeout { op: "step", .. }),
        "{err:?}"
    );
    assert!(err.to_string().contains("within 0.5 s"), "{err}");
    // Bounded by the limit (plus the kill), not by the fake's hour-long sleep.
    assert!(waited < Duration::from_secs(10), "{waited:?}");
}

#[test]
fn a_crash_names_the_exit_status_and_the_sidecars_last_words() {
    let mut sidecar = started("crash");
    let err = sidecar.reset("point-v0", 0, &[], 64).unwrap_err();
    let text = err.to_string();
    assert!(
        matches!(err, SidecarError::Crashed { op: "reset", .. }),
        "{err:?}"
    );
    assert!(text.contains("exit status 3"), "{text}");
    assert!(
        text.contains("RuntimeError: boom in the simulator"),
        "{text}"
    );
}

#[test]
fn an_endless_line_is_cut_off_at_the_limit() {
    let mut sidecar = started("long");
    let err = sidecar.reset("point-v0", 0, &[], 64).unwrap_err();
    assert!(
        err.to_string().contains("longer than 1048576 bytes"),
        "{err}"
    );
}

#[test]
fn another_protocol_version_is_refused_at_start() {
    let err = Sidecar::spawn(&fake("version"), quick())
        .err()
        .expect("refused");
    assert!(
        matches!(err, SidecarError::Version { found: 99 }),
        "{err:?}"
    );
}

#[test]
fn a_missing_program_is_a_start_error_naming_it() {
    let command = SidecarCommand::new("/nonexistent/python-for-crossinstruct");
    let err = Sidecar::spawn(&command, quick())
        .err()
        .expect("no such program");
    assert!(
        err.to_string()
            .contains("/nonexistent/python-for-crossinstruct"),
        "{err}"
    );
}

#[test]
fn an_environment_that_cannot_be_made_says_which_python_failed_and_what_to_install() {
    let dir = tempfile::tempdir().expect("temp dir");
    let err = crossinstruct_refine::venv::ensure_with(
        &dir.path().join("venv"),
        "/nonexistent/python3-for-crossinstruct",
        |_| {},
    )
    .expect_err("no such Python");
    let text = err.to_string();
    assert!(
        text.contains("/nonexistent/python3-for-crossinstruct -m venv"),
        "{text}"
    );
    assert!(text.contains("CROSSINSTRUCT_SIM_PYTHON"), "{text}");
}
