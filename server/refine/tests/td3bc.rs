//! TD3+BC on a tiny deterministic task whose answer is known: reach a goal on a line.
//!
//! The demonstrations are what an open-loop plan with a systematic error gives: they head for
//! `goal + 0.3` (plus the spread of p(τ), σ = 0.2 on that target). Behaviour cloning copies the
//! error, so it ends about 0.3 from the goal; the reward (−distance) tells TD3+BC which of the
//! demonstrated actions are better, and its policy ends much closer. Plain TD3 on the same
//! offline data, without the BC term, extrapolates to actions no demonstration took.

use crossinstruct_refine::td3bc::{Agent, Config, Normaliser, Policy, Replay};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

const HORIZON: usize = 15;
const SPEED: f32 = 0.1;
const BIAS: f32 = 0.3;

/// x' = x + 0.1 a, from x = 0; the state is (x, goal).
fn step(x: f32, a: f32) -> f32 {
    x + SPEED * a.clamp(-1.0, 1.0)
}

fn dataset(episodes: usize, seed: u64) -> Replay {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut replay = Replay::new(2, 1);
    for _ in 0..episodes {
        let goal: f32 = rng.random_range(-0.6..0.6);
        let aim = goal + BIAS + 0.2 * (rng.random::<f32>() * 2.0 - 1.0) * 1.7;
        let mut x = 0.0f32;
        for t in 0..HORIZON {
            let a = (3.0 * (aim - x)).clamp(-1.0, 1.0);
            let next = step(x, a);
            let reward = -(next - goal).abs();
            replay.push(&[x, goal], &[a], reward, &[next, goal], t + 1 == HORIZON);
            x = next;
        }
    }
    replay
}

/// Mean final distance to the goal over fixed test goals.
fn evaluate(act: impl Fn(&[f32]) -> f32) -> f32 {
    let goals: Vec<f32> = (0..9).map(|i| -0.5 + 0.125 * i as f32).collect();
    let total: f32 = goals
        .iter()
        .map(|&goal| {
            let mut x = 0.0;
            for _ in 0..HORIZON {
                x = step(x, act(&[x, goal]));
            }
            (x - goal).abs()
        })
        .sum();
    total / goals.len() as f32
}

fn config(alpha: Option<f64>) -> Config {
    Config {
        hidden: 64,
        batch_size: 128,
        discount: 0.9,
        alpha,
        learning_rate: 1e-3,
        seed: 7,
        ..Config::default()
    }
}

fn agent(replay: &Replay, alpha: Option<f64>) -> Agent {
    let normaliser = Normaliser::fit(&replay.states, 2);
    Agent::new(2, 1, normaliser, config(alpha)).expect("agent")
}

#[test]
fn td3_bc_corrects_the_demonstrations_systematic_error_that_bc_copies() {
    let replay = dataset(200, 1);
    let demo = evaluate(|s| (3.0 * (s[1] + BIAS - s[0])).clamp(-1.0, 1.0));

    let mut bc = agent(&replay, Some(2.5));
    for _ in 0..1500 {
        bc.bc_update(&replay).expect("bc");
    }
    let bc_error = evaluate(|s| bc.act(s).expect("act")[0]);

    let mut td3_bc = agent(&replay, Some(2.5));
    for _ in 0..4000 {
        td3_bc.update(&replay).expect("update");
    }
    let td3_bc_error = evaluate(|s| td3_bc.act(s).expect("act")[0]);

    eprintln!(
        "final distance: demonstrations {demo:.3}, BC {bc_error:.3}, TD3+BC {td3_bc_error:.3}"
    );
    // The demonstrator ends BIAS off; BC copies that within a few centimetres.
    assert!((demo - BIAS).abs() < 0.02, "{demo}");
    assert!(
        (bc_error - BIAS).abs() < 0.1,
        "BC should copy the error: {bc_error}"
    );
    // TD3+BC closes most of the gap.
    assert!(
        td3_bc_error < 0.5 * bc_error,
        "TD3+BC {td3_bc_error} vs BC {bc_error}"
    );
}

#[test]
fn training_is_reproducible_and_a_saved_policy_acts_as_the_agent_did() {
    let replay = dataset(20, 2);
    let run = || {
        let mut a = agent(&replay, Some(2.5));
        let losses: Vec<f32> = (0..50)
            .map(|_| a.update(&replay).expect("update").critic_loss)
            .collect();
        (a, losses)
    };
    let (first, losses) = run();
    let (_, again) = run();
    assert_eq!(losses, again, "same seed, same data: same updates");

    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("policy.safetensors");
    first.save_policy(&path).expect("save");
    let policy = Policy::load(&path).expect("load");
    for state in [[0.0, 0.2], [0.3, -0.4], [-0.1, 0.5]] {
        assert_eq!(
            policy.act(&state).expect("act"),
            first.act(&state).expect("act")
        );
    }
}

#[test]
fn the_bc_term_holds_the_actor_to_the_demonstrations_not_to_the_replays_other_episodes() {
    let demonstrations = dataset(200, 3);
    // The replay also holds as many episodes of an explorer that always pushes the other way.
    let mut replay = demonstrations.clone();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for _ in 0..200 {
        let goal: f32 = rng.random_range(-0.6..0.6);
        let mut x = 0.0f32;
        for t in 0..HORIZON {
            let next = step(x, -1.0);
            replay.push(
                &[x, goal],
                &[-1.0],
                -(next - goal).abs(),
                &[next, goal],
                t + 1 == HORIZON,
            );
            x = next;
        }
    }
    let demo = evaluate(|s| (3.0 * (s[1] + BIAS - s[0])).clamp(-1.0, 1.0));
    // A BC weight this large makes both learners imitators: what differs is whom they imitate.
    let train = |towards: Option<&Replay>| {
        let mut a = agent(&replay, Some(0.01));
        for _ in 0..1500 {
            a.update_towards(&replay, towards).expect("update");
        }
        evaluate(|s| a.act(s).expect("act")[0])
    };
    let held = train(Some(&demonstrations));
    let mixed = train(None);
    eprintln!(
        "final distance: demonstrations {demo:.3}, held to them {held:.3}, to the replay {mixed:.3}"
    );
    assert!(
        (held - demo).abs() < 0.1,
        "held {held} vs demonstrations {demo}"
    );
    assert!(
        mixed > held + 0.1,
        "imitating the whole replay {mixed} vs {held}"
    );
}
