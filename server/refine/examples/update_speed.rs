//! How fast TD3+BC learns on this machine: updates per second at the default network size
//! (two hidden layers of 256) and batch (256), for the refinement's state (44) and action (4).
//!
//!     cargo run --release -p crossinstruct-refine --example update_speed

use std::time::Instant;

use crossinstruct_refine::refine::{ACTION_DIM, PLAN_STATE_DIM};
use crossinstruct_refine::td3bc::{Agent, Config, Normaliser, Replay};

fn main() -> Result<(), candle_core::Error> {
    let mut replay = Replay::new(PLAN_STATE_DIM, ACTION_DIM);
    for i in 0..10_000 {
        let s: Vec<f32> = (0..PLAN_STATE_DIM)
            .map(|k| ((i * 7 + k) % 13) as f32 / 13.0)
            .collect();
        let a: Vec<f32> = (0..ACTION_DIM)
            .map(|k| ((i + k) % 5) as f32 / 5.0 - 0.5)
            .collect();
        replay.push(&s, &a, 0.1, &s, i % 200 == 199);
    }
    for hidden in [64, 128, 256] {
        let config = Config {
            hidden,
            ..Config::default()
        };
        let mut agent = Agent::new(
            PLAN_STATE_DIM,
            ACTION_DIM,
            Normaliser::identity(PLAN_STATE_DIM),
            config,
        )?;
        let n = 300;
        let began = Instant::now();
        for _ in 0..n {
            agent.update(&replay)?;
        }
        let update = began.elapsed().as_secs_f64() / n as f64;
        let began = Instant::now();
        for _ in 0..n {
            agent.act(&replay.states[..PLAN_STATE_DIM])?;
        }
        let act = began.elapsed().as_secs_f64() / n as f64;
        println!(
            "hidden {hidden:>3}: {:>7.0} updates/s ({:.2} ms each), act {:.3} ms",
            1.0 / update,
            update * 1e3,
            act * 1e3
        );
    }
    Ok(())
}
