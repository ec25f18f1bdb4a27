//! One episode in the simulator: reset a layout, track a trajectory with the [`Tracker`], and
//! report Meta-World's own success (`info["success"]` at any step of the episode).

use crate::controller::{Gains, Target, Tracker};
use crate::sidecar::{Observation, Sidecar, SidecarError};

/// One recorded step.
#[derive(Debug, Clone, PartialEq)]
pub struct Transition {
    pub observation: Observation,
    pub action: [f64; 4],
    pub reward: f64,
    pub next_observation: Observation,
    /// The episode ended after this step (success when stopping on success, or the step limit).
    pub terminal: bool,
}

/// What an episode did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Episode {
    pub success: bool,
    /// The first step (1-based) at which the simulator reported success.
    pub success_step: Option<u32>,
    pub steps: u32,
    pub total_reward: f64,
    /// Filled when recording was asked for.
    pub transitions: Vec<Transition>,
}

/// How to run an episode.
#[derive(Debug, Clone, Copy)]
pub struct EpisodeOptions {
    pub gains: Gains,
    /// End the episode at the first success (evaluations); datasets keep going.
    pub stop_on_success: bool,
    pub record: bool,
}

impl Default for EpisodeOptions {
    fn default() -> Self {
        EpisodeOptions {
            gains: Gains::default(),
            stop_on_success: true,
            record: false,
        }
    }
}

/// Tracks `targets` in layout `seed` of `task`, from a fresh reset.
pub fn track(
    sidecar: &mut Sidecar,
    task: &str,
    seed: u64,
    targets: Vec<Target>,
    options: EpisodeOptions,
) -> Result<Episode, SidecarError> {
    let reset = sidecar.reset(task, seed, &[], 64)?;
    let max_steps = reset.max_steps;
    let mut observation = reset.observation;
    let mut tracker = Tracker::new(targets, options.gains);
    let mut episode = Episode::default();
    while episode.steps < max_steps {
        let Some(action) = tracker.act(observation.tcp) else {
            break;
        };
        let answer = sidecar.step(action)?;
        episode.steps += 1;
        episode.total_reward += answer.reward;
        if answer.success && episode.success_step.is_none() {
            episode.success = true;
            episode.success_step = Some(episode.steps);
        }
        let terminal = answer.truncated || (options.stop_on_success && answer.success);
        if options.record {
            episode.transitions.push(Transition {
                observation: observation.clone(),
                action,
                reward: answer.reward,
                next_observation: answer.observation.clone(),
                terminal,
            });
        }
        observation = answer.observation;
        if terminal {
            break;
        }
    }
    Ok(episode)
}
