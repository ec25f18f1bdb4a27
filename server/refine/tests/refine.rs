//! The refinement experiment end to end on the scripted point-hand sidecar (`fake_sidecar.py
//! good`: the hand moves 1 cm per unit of action; success within 2 cm of the goal), with a
//! planner that plans a straight line to the goal: every rate, the curve, the dataset, and what
//! is written to disk, read back by independent readers (NumPy, the Python policy loader).

use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;

use crossinstruct_core::trajectory::Waypoint;
use crossinstruct_refine::output;
use crossinstruct_refine::refine::{
    self, Conditioning, CurvePoint, Hooks, OBSERVATION_DIM, PLAN_STATE_DIM, Planner, RefineError,
    Setup,
};
use crossinstruct_refine::sidecar::{Limits, ResetAnswer, Sidecar, SidecarCommand};
use crossinstruct_refine::td3bc::{Config, Policy};

fn fake() -> Sidecar {
    fake_logging(None)
}

/// The fake, appending each reset's seed to `resets` when given.
fn fake_logging(resets: Option<&std::path::Path>) -> Sidecar {
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fake_sidecar.py");
    let mut command = SidecarCommand::new("python3").arg(script).arg("good");
    if let Some(path) = resets {
        command = command.arg(path);
    }
    let limits = Limits {
        step: Duration::from_secs(5),
        ..Limits::default()
    };
    Sidecar::spawn(&command, limits).expect("the fake starts").0
}

/// Straight to the goal the simulator reports, in `n` steps, closing at the end.
struct StraightLine {
    n: usize,
}

impl Planner for StraightLine {
    fn plan(&mut self, seed: u64, layout: &ResetAnswer) -> Result<Vec<Waypoint>, String> {
        if seed == 999 {
            return Err("the sketch's anchors were not found".into());
        }
        let (a, b) = (layout.observation.tcp, layout.observation.goal);
        Ok((0..self.n)
            .map(|t| {
                let f = t as f64 / (self.n - 1) as f64;
                Waypoint {
                    t,
                    mean: std::array::from_fn(|k| a[k] + f * (b[k] - a[k])),
                    cov: [[1e-4, 0.0, 0.0], [0.0, 1e-4, 0.0], [0.0, 0.0, 1e-4]],
                    orientation: [1.0, 0.0, 0.0, 0.0],
                    gripper: if t + 1 == self.n { 1.0 } else { 0.0 },
                }
            })
            .collect())
    }
}

#[derive(Default)]
struct Recorded {
    fractions: Vec<f64>,
    points: Vec<CurvePoint>,
    baselines: Vec<(&'static str, f64)>,
    cancel_after: Option<usize>,
}

impl Hooks for Recorded {
    fn progress(&mut self, fraction: f64, _message: &str) {
        self.fractions.push(fraction);
    }
    fn curve_point(&mut self, point: &CurvePoint) {
        self.points.push(point.clone());
    }
    fn baseline(&mut self, method: &'static str, rate: f64) {
        self.baselines.push((method, rate));
    }
    fn cancelled(&mut self) -> bool {
        self.cancel_after.is_some_and(|n| self.fractions.len() >= n)
    }
}

/// The experiment on the fake with the 8-step straight line as the planner; it must succeed.
fn straight_line_refinement(sidecar: &mut Sidecar, setup: &Setup) -> refine::Outcome {
    refine::run(
        sidecar,
        &mut StraightLine { n: 8 },
        setup,
        &mut Recorded::default(),
    )
    .unwrap_or_else(|e| panic!("refinement: {e}"))
}

fn small_setup() -> Setup {
    Setup {
        train_seeds: vec![101, 102],
        eval_seeds: vec![201, 202, 999],
        samples: 2,
        bc_steps: 30,
        offline_steps: 30,
        online_steps: 120,
        eval_every: 60,
        config: Config {
            hidden: 16,
            batch_size: 32,
            ..Config::default()
        },
        cameras: Vec::new(),
        conditioning: Conditioning::Residual,
        ..Setup::for_task("point-v0")
    }
}

#[test]
fn a_refinement_reports_every_rate_and_its_curve_and_writes_what_readers_can_load() {
    let mut sidecar = fake();
    let mut hooks = Recorded::default();
    let setup = small_setup();
    let outcome = refine::run(&mut sidecar, &mut StraightLine { n: 8 }, &setup, &mut hooks)
        .unwrap_or_else(|e| panic!("refinement: {e}"));
    let report = &outcome.report;

    // The straight line reaches the goal: the open loop succeeds on both planned held-back
    // layouts; layout 999 has no plan, which counts as a failure for every plan-seeded method.
    assert_eq!(report.open_loop, 2.0 / 3.0);
    assert_eq!(report.unplanned.len(), 1);
    assert!(report.unplanned[0].1.contains("anchors were not found"));
    for rate in [report.bc, report.td3_bc, report.td3] {
        assert!((0.0..=1.0).contains(&rate));
    }
    assert!(report.bc <= 2.0 / 3.0 && report.td3_bc <= 2.0 / 3.0);
    // Demonstrations: per training layout the mean and 2 samples, all recorded.
    assert_eq!(report.dataset.episodes, 2 * 3);
    assert_eq!(report.dataset.transitions, outcome.dataset.len());
    // The planner's σ is 1 cm per axis at every waypoint, drawn at spread 1.
    assert!((report.dataset.sigma_mm - 10.0).abs() < 1e-9);
    assert_eq!(outcome.dataset.state_dim, PLAN_STATE_DIM);
    // The curve: TD3+BC after its offline phase, then every 60 online steps for both methods,
    // ending at the budget; the hooks heard every point; progress only goes forward to 1.
    assert_eq!(report.curve, hooks.points);
    assert_eq!(
        hooks.baselines,
        [("open_loop", report.open_loop), ("bc", report.bc)]
    );
    for method in ["td3_bc", "td3"] {
        let points: Vec<_> = report.curve.iter().filter(|p| p.method == method).collect();
        assert!(points.len() >= 2, "{method}: {points:?}");
        assert_eq!(points.last().map(|p| p.env_steps), Some(setup.online_steps));
        assert!(points.windows(2).all(|w| w[0].env_steps < w[1].env_steps));
    }
    assert!(hooks.fractions.windows(2).all(|w| w[0] <= w[1] + 1e-12));
    assert!(
        hooks
            .fractions
            .last()
            .is_some_and(|f| (f - 1.0).abs() < 1e-9)
    );

    // On disk: the dataset as NumPy reads it, the curve, and the policy as the Python loader
    // reads it, acting as the Rust policy does.
    let dir = tempfile::tempdir().expect("temp dir");
    let npz = dir.path().join("dataset.npz");
    output::write_dataset(&npz, &outcome.dataset).expect("dataset");
    let check = format!(
        "import numpy as np; d = np.load({npz:?}); n = {n}\n\
         assert sorted(d.files) == ['actions', 'next_observations', 'observations', 'rewards', 'terminals', 'timeouts'], d.files\n\
         assert d['observations'].shape == (n, {dim}) and d['observations'].dtype == np.float32\n\
         assert d['next_observations'].shape == (n, {dim}) and d['actions'].shape == (n, 4)\n\
         assert d['rewards'].shape == (n,) and d['terminals'].dtype == np.bool_\n\
         assert (d['terminals'] | d['timeouts']).sum() == {episodes}, 'every episode ends once'\n\
         # Each demonstration follows the draw it is given as its plan: its residuals are zero,\n\
         # and the draws differ in the waypoint the state shows (columns 39-41).\n\
         assert (d['actions'] == 0).all()\n\
         assert len({{tuple(r) for r in d['observations'][:, 39:42].round(6)}}) > 1\n\
         assert d['terminals'].sum() == {successes}\n\
         # The success step is worth the absorbing success state, 1 / (1 - 0.99); the others\n\
         # are the fake's -distance / 10.\n\
         assert np.allclose(d['rewards'][d['terminals']], 100.0)\n\
         assert (d['rewards'][~d['terminals']] <= 0).all()\n",
        npz = npz.display().to_string(),
        n = outcome.dataset.len(),
        dim = PLAN_STATE_DIM,
        episodes = report.dataset.episodes,
        successes = report.dataset.successful_episodes,
    );
    let numpy = Command::new("/usr/bin/python3")
        .args(["-c", &check])
        .output()
        .expect("python3");
    assert!(
        numpy.status.success(),
        "{}",
        String::from_utf8_lossy(&numpy.stderr)
    );

    let csv = output::curve_csv(report);
    assert!(csv.starts_with("method,env_steps,updates,success_rate\nopen_loop,0,0,"));
    assert_eq!(csv.lines().count(), 3 + report.curve.len());
    let png = image::load_from_memory(&output::curve_png(report)).expect("a PNG");
    assert_eq!((png.width(), png.height()), (640, 400));

    let policy_path = dir.path().join("policy.safetensors");
    outcome.policy.save_policy(&policy_path).expect("policy");
    let state: Vec<f32> = outcome.dataset.states[..PLAN_STATE_DIM].to_vec();
    let ours = Policy::load(&policy_path)
        .expect("load")
        .act(&state)
        .expect("act");
    let loader = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../sim/load_policy.py");
    let args: Vec<String> = state.iter().map(|v| v.to_string()).collect();
    let python = Command::new("/usr/bin/python3")
        .arg(&loader)
        .arg(&policy_path)
        .args(&args)
        .output()
        .expect("python3");
    assert!(
        python.status.success(),
        "{}",
        String::from_utf8_lossy(&python.stderr)
    );
    let theirs: Vec<f32> = serde_json::from_slice(&python.stdout).expect("JSON actions");
    assert_eq!(theirs.len(), 4);
    for (a, b) in ours.iter().zip(&theirs) {
        // float32 in both; summation order differs, so agree to rounding.
        assert!((a - b).abs() < 1e-4, "{ours:?} vs {theirs:?}");
    }
}

#[test]
fn nothing_to_learn_from_when_no_training_layout_can_be_planned() {
    let mut sidecar = fake();
    let setup = Setup {
        train_seeds: vec![999],
        ..small_setup()
    };
    let err = refine::run(
        &mut sidecar,
        &mut StraightLine { n: 4 },
        &setup,
        &mut Recorded::default(),
    )
    .err()
    .expect("refused");
    assert!(matches!(err, RefineError::NothingPlanned(_)), "{err:?}");
    assert!(
        err.to_string()
            .contains("layout 999: the sketch's anchors were not found"),
        "{err}"
    );
}

#[test]
fn a_cancelled_refinement_stops_between_episodes() {
    let mut sidecar = fake();
    let mut hooks = Recorded {
        cancel_after: Some(3),
        ..Recorded::default()
    };
    let err = refine::run(
        &mut sidecar,
        &mut StraightLine { n: 4 },
        &small_setup(),
        &mut hooks,
    )
    .err()
    .expect("cancelled");
    assert!(matches!(err, RefineError::Cancelled), "{err:?}");
    // The sidecar is still usable: a cancel is not a broken simulator.
    sidecar
        .reset("point-v0", 0, &[], 64)
        .expect("still serving");
}

#[test]
fn a_state_policy_learns_the_controllers_whole_action_and_needs_no_plan_to_act() {
    let mut sidecar = fake();
    let setup = Setup {
        conditioning: Conditioning::State,
        bc_steps: 400,
        offline_steps: 0,
        online_steps: 60,
        eval_every: 60,
        ..small_setup()
    };
    let outcome = straight_line_refinement(&mut sidecar, &setup);
    let report = &outcome.report;
    // The observation alone is the state, and what is recorded is the controller's action: the
    // goal lies +10 cm in x and −10 cm in z of the hand's start, so the hand is driven that way.
    assert_eq!(outcome.dataset.state_dim, OBSERVATION_DIM);
    let actions = &outcome.dataset.actions;
    let mean =
        |k: usize| actions.iter().skip(k).step_by(4).sum::<f32>() / (actions.len() / 4) as f32;
    assert!(
        mean(0) > 0.1 && mean(2) < -0.1,
        "dx {} dz {}",
        mean(0),
        mean(2)
    );
    assert!(mean(1).abs() < 0.5 * mean(0), "dy {}", mean(1));
    // Layout 999 has no plan: the open loop fails there, but a policy of the observation alone
    // acts on it like on any other (every layout of the fake has the same goal), so cloned from
    // the demonstrations it reaches the goal on all three held-back layouts.
    assert_eq!(report.open_loop, 2.0 / 3.0);
    assert_eq!(report.bc, 1.0, "{report:?}");
}

#[test]
fn online_a_state_policy_meets_a_fresh_layout_every_episode_and_a_residual_one_its_training_layouts()
 {
    let dir = tempfile::tempdir().expect("temp dir");
    // Layout 1002 is held back: no learner may train on it.
    let held_back = [201, 202, 1002];
    let resets_of = |conditioning: Conditioning| {
        let log = dir.path().join(format!("{conditioning:?}.log"));
        let mut sidecar = fake_logging(Some(&log));
        let setup = Setup {
            conditioning,
            eval_seeds: held_back.to_vec(),
            ..small_setup()
        };
        let outcome = straight_line_refinement(&mut sidecar, &setup);
        let mut seeds: Vec<u64> = std::fs::read_to_string(&log)
            .expect("the fake logged its resets")
            .lines()
            .map(|l| l.parse().expect("a seed"))
            .collect();
        // (planning and every evaluation reset the held-back layouts in order; what is left
        // is training)
        let mut training = Vec::new();
        while !seeds.is_empty() {
            if seeds.starts_with(&held_back) {
                seeds.drain(..held_back.len());
            } else {
                training.push(seeds.remove(0));
            }
        }
        (outcome.report, training)
    };
    let (report, seeds) = resets_of(Conditioning::State);
    assert_eq!(report.online_layouts_from, Some(1001));
    let fresh: Vec<u64> = seeds.iter().copied().filter(|&s| s >= 1001).collect();
    // TD3+BC's episodes, then TD3's, each on 1001, 1002, … (the same layouts for both).
    let first_run: Vec<u64> = fresh
        .iter()
        .copied()
        .take_while({
            let mut last = 1000;
            move |&s| std::mem::replace(&mut last, s) < s
        })
        .collect();
    assert!(first_run.len() >= 2, "{seeds:?}");
    let expected: Vec<u64> = (1001..)
        .filter(|s| !held_back.contains(s))
        .take(first_run.len())
        .collect();
    assert_eq!(first_run, expected);
    assert!(
        fresh.len() > first_run.len(),
        "TD3 trains on them too: {seeds:?}"
    );

    let (report, seeds) = resets_of(Conditioning::Residual);
    assert_eq!(report.online_layouts_from, None);
    assert!(seeds.iter().all(|s| [101, 102].contains(s)), "{seeds:?}");
}
