//! The refinement experiment (the paper's second half): plan each training layout, draw
//! trajectories from p(τ), execute them in the simulator as demonstrations, then learn a policy
//! from them with TD3+BC, and compare in the same run, on held-back layouts, with the open-loop
//! plan, BC alone, and TD3 from scratch on the same budget of simulator steps.
//!
//! **Two conditionings** ([`Conditioning`]). *State* (the default): the policy sees what the
//! simulator observes (Meta-World's 39-number observation: hand position, gripper opening,
//! objects, goal) and outputs the whole action, cloned from what the controller did in the
//! demonstrations; once trained it needs no plan, and where the planner misread a held-back
//! layout it acts on what the simulator observes of it instead. *Residual*: the policy's action
//! is a correction added to the plan's own action (the tracking controller on the plan the
//! episode is given: the mean when evaluated), so a policy that outputs zero *is* the open-loop
//! plan (see [`rollout`]); it sees the observation and where the plan is: the tracked waypoint
//! (xyz), its gripper state and the fraction of the plan done (a [`Tracker`] runs beside the
//! policy and advances as the hand reaches waypoints). It stays close to the plan, and so keeps
//! the plan's mistakes on a layout the planner got wrong. TD3 from scratch sees the observation
//! only. **Action:** Meta-World's `[dx, dy, dz, grip]` in [−1, 1] (a hand motion of
//! 1 cm per unit and the gripper). **Reward:** Meta-World's dense reward / 10 (so at most 1 a
//! step); an episode ends at its first success (a terminal: no bootstrap) or after 500 steps (a
//! time-out: bootstrapped). The success step earns what staying successful would have earned,
//! `1 / (1 − γ)`: Meta-World's episodes do not stop at success, and a terminal worth one step's
//! reward would make hovering near success worth more than reaching it, so the critic would
//! teach the actor to avoid success.
//!
//! **Schedule.** (1) dataset: per training layout the plan's mean and `samples` trajectories
//! drawn from p(τ) with temporally correlated noise (their σ scaled by `spread`), each executed
//! as the plan of its episode: the controller tracks the draw, and the state the observation
//! (under *residual* also the draw's waypoints, with a recorded residual of zero: recording a
//! draw as a residual against the *mean* would teach the policy to keep whatever offset the
//! hand has from the plan, since a draw's offset is visible in the state — cloned, the policy
//! undoes the controller's correction). What varies across demonstrations is where the draw
//! runs relative to the scene, and the outcome: the critic learns which succeed where; (2) BC:
//! the actor
//! is pretrained on the actions of the demonstrations that succeeded (`bc_steps`) and evaluated:
//! that is the `bc` rate;
//! (3) the same agent is trained offline with TD3+BC (`offline_steps`), then (4) online for
//! `online_steps` simulator steps (one update per step, Gaussian exploration noise), with the
//! dataset kept in the replay buffer; (5) TD3 from scratch gets the same `online_steps`,
//! starting with uniformly random actions. Online, a policy that needs no plan meets a fresh
//! layout every episode (`fresh_layouts_from`; never a held-back one), as a learner does from an
//! environment's resets: what it has not seen in 50 demonstrated layouts it can meet there; a
//! residual policy trains on the training layouts, whose plans it acts on. Every `eval_every`
//! steps both are evaluated on the held-back layouts: the learning curve.

use std::time::Instant;

use crossinstruct_core::trajectory::{SampleNoise, TrajectoryDistribution, Waypoint};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::controller::{Gains, Target, Tracker};
use crate::sidecar::{Observation, ResetAnswer, Sidecar, SidecarError};
use crate::td3bc::{Agent, Config, Normaliser, Replay};

/// Meta-World v3's observation length.
pub const OBSERVATION_DIM: usize = 39;
/// The plan-seeded policy's state: the observation, the tracked waypoint, its gripper, progress.
pub const PLAN_STATE_DIM: usize = OBSERVATION_DIM + 5;
pub const ACTION_DIM: usize = 4;
const REWARD_SCALE: f32 = 0.1;

/// The reward of the step that succeeds: the discounted value of the best reward (1 after
/// scaling) forever, i.e. of the absorbing success state the episode stands for.
fn success_reward(discount: f64) -> f32 {
    (1.0 / (1.0 - discount.clamp(0.0, 0.999))) as f32
}

/// The plan with every waypoint's σ times `spread` (its covariance times `spread²`).
fn widened(plan: &[Waypoint], spread: f64) -> Vec<Waypoint> {
    let scale = spread * spread;
    plan.iter()
        .map(|w| Waypoint {
            cov: w.cov.map(|row| row.map(|c| c * scale)),
            ..*w
        })
        .collect()
}

/// A waypoint's positional σ per axis (m): the root of its covariance's mean diagonal.
fn axis_sigma(w: &Waypoint) -> f64 {
    ((w.cov[0][0] + w.cov[1][1] + w.cov[2][2]) / 3.0)
        .max(0.0)
        .sqrt()
}

/// What the plan-seeded policy sees and what it outputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Conditioning {
    /// The observation and where the layout's plan is; the action is a residual on the plan's
    /// own tracking action. Every layout it acts on must be planned first, and it inherits that
    /// plan's mistakes: a correction larger than the plan's own action is out of its reach.
    Residual,
    /// The observation alone; the action is the whole action, learned from what the tracking
    /// controller did in the demonstrations. Once trained it needs no plan: it acts on what the
    /// simulator observes of a layout (objects and goal), as TD3 from scratch does.
    State,
}

impl std::str::FromStr for Conditioning {
    type Err = String;

    /// The names the API uses: `state`, `residual`.
    fn from_str(text: &str) -> Result<Conditioning, String> {
        match text {
            "residual" => Ok(Conditioning::Residual),
            "state" => Ok(Conditioning::State),
            _ => Err(format!("`{text}` is neither `state` nor `residual`")),
        }
    }
}

impl Conditioning {
    pub fn state_dim(self) -> usize {
        match self {
            Conditioning::Residual => PLAN_STATE_DIM,
            Conditioning::State => OBSERVATION_DIM,
        }
    }
}

/// Plans one layout from its renders (the server plugs the planning pipeline in here).
pub trait Planner {
    fn plan(&mut self, seed: u64, layout: &ResetAnswer) -> Result<Vec<Waypoint>, String>;
}

/// The experiment's settings.
#[derive(Debug, Clone)]
pub struct Setup {
    pub task: String,
    pub train_seeds: Vec<u64>,
    pub eval_seeds: Vec<u64>,
    /// Trajectories drawn from p(τ) per training layout (besides the mean).
    pub samples: usize,
    /// Length scale (plan steps) of the correlated sampling noise.
    pub length_scale: f64,
    /// The draws' spread relative to p(τ): every waypoint's covariance is scaled by its square
    /// (1: p(τ) as lifted).
    pub spread: f64,
    pub bc_steps: u64,
    pub offline_steps: u64,
    pub online_steps: u64,
    pub eval_every: u64,
    /// σ of the Gaussian exploration noise on actions, online.
    pub exploration: f64,
    /// Where online episodes run under `State` (TD3+BC and TD3 from scratch alike): `Some(first)`,
    /// a fresh layout every episode (`first`, `first + 1`, …, passing over the held-back
    /// layouts), as an environment's resets give a learner; `None`, the planned training layouts
    /// in turn. Under `Residual` both train on the training layouts: the residual policy acts on
    /// their plans (see [`Setup::online_layouts_from`]).
    pub fresh_layouts_from: Option<u64>,
    /// TD3+BC's settings; `alpha` is the BC weight (λ's α).
    pub config: Config,
    pub conditioning: Conditioning,
    /// Renders the planner gets of each layout.
    pub cameras: Vec<String>,
    pub size: u32,
}

impl Setup {
    /// The defaults for a task: a policy of the observation alone, trained on dev seeds 101–150
    /// and evaluated on held-back 201–220. A policy that must find the objects from the
    /// observation needs the layouts' variety: cloned from 10 layouts it succeeded on 55 % of
    /// plate-slide's held-back layouts, from 30 on 75 %, from 50 on 85–90 %. α is 0.1, not
    /// Fujimoto and Gu's 2.5: on datasets this small (about a hundred thousand transitions of
    /// near-identical draws) the critic's action gradient is extrapolation, and at 2.5 the offline
    /// phase took plate-slide's cloned policy from 75 % to 5 % (0.25: 45 %).
    pub fn for_task(task: &str) -> Setup {
        Setup {
            task: task.to_string(),
            train_seeds: (101..=150).collect(),
            eval_seeds: (201..=220).collect(),
            samples: 10,
            length_scale: 5.0,
            spread: 1.0,
            bc_steps: 3000,
            offline_steps: 1000,
            online_steps: 10_000,
            eval_every: 2500,
            exploration: 0.1,
            fresh_layouts_from: Some(1001),
            config: Config {
                alpha: Some(0.1),
                ..Config::default()
            },
            conditioning: Conditioning::State,
            cameras: vec!["corner4".into(), "corner".into()],
            size: 480,
        }
    }

    /// The first fresh layout online episodes run on, if they run on fresh layouts: only under
    /// `State` (under `Residual` TD3 from scratch trains where the plan-seeded policy does, on
    /// the same layouts).
    pub fn online_layouts_from(&self) -> Option<u64> {
        self.fresh_layouts_from
            .filter(|_| self.conditioning == Conditioning::State)
    }
}

/// One point of a learning curve.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct CurvePoint {
    pub method: &'static str,
    /// Simulator steps of online training so far.
    pub env_steps: u64,
    pub updates: u64,
    pub success_rate: f64,
}

#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct DatasetSummary {
    /// The draws' mean positional σ (mm, per axis, over waypoints and layouts).
    pub sigma_mm: f64,
    pub episodes: usize,
    pub transitions: usize,
    pub successful_episodes: usize,
}

/// The experiment's result: success rates on the held-back layouts.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Report {
    pub task: String,
    pub train_seeds: Vec<u64>,
    pub eval_seeds: Vec<u64>,
    /// What the learned policies acted on.
    pub conditioning: Conditioning,
    pub open_loop: f64,
    pub bc: f64,
    pub td3_bc: f64,
    pub td3: f64,
    pub dataset: DatasetSummary,
    pub curve: Vec<CurvePoint>,
    /// The first of the fresh layouts online episodes ran on (none: the training layouts).
    pub online_layouts_from: Option<u64>,
    /// Layouts the planner could not plan (left out of training, failures in `open_loop`).
    pub unplanned: Vec<(u64, String)>,
    pub online_steps: u64,
    pub elapsed_seconds: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum RefineError {
    #[error(transparent)]
    Simulator(#[from] SidecarError),
    #[error("learning failed: {0}")]
    Learning(#[from] candle_core::Error),
    #[error("no training layout could be planned ({0})")]
    NothingPlanned(String),
    /// Preparing the simulator or writing the result failed.
    #[error("{0}")]
    Environment(String),
    #[error("cancelled")]
    Cancelled,
}

/// What the experiment tells its caller as it goes; `cancelled` is asked between episodes.
pub trait Hooks {
    fn progress(&mut self, _fraction: f64, _message: &str) {}
    fn curve_point(&mut self, _point: &CurvePoint) {}
    /// A rate measured once, before any online step (`open_loop`, `bc`), as soon as it is known.
    fn baseline(&mut self, _method: &'static str, _rate: f64) {}
    fn cancelled(&mut self) -> bool {
        false
    }
}

/// Hooks that do nothing.
pub struct Quiet;
impl Hooks for Quiet {}

/// The result and what was learned.
pub struct Outcome {
    pub report: Report,
    pub policy: Agent,
    pub dataset: Replay,
}

enum Driver<'a> {
    /// The tracking controller on the plan the episode is given (the mean, or a trajectory
    /// drawn from p(τ)): the residual is zero throughout.
    Plan,
    Policy {
        agent: &'a Agent,
        noise: f64,
        rng: &'a mut ChaCha8Rng,
    },
    Random {
        rng: &'a mut ChaCha8Rng,
    },
}

struct Rollout {
    success: bool,
    steps: u64,
}

fn features(observation: &Observation, reference: Option<&Tracker>) -> Vec<f32> {
    let mut state: Vec<f32> = observation.vector.iter().map(|v| *v as f32).collect();
    state.resize(OBSERVATION_DIM, 0.0);
    if let Some(tracker) = reference {
        let target = tracker.target().unwrap_or(Target {
            xyz: observation.tcp,
            closed: false,
        });
        state.extend(target.xyz.map(|v| v as f32));
        state.push(if target.closed { 1.0 } else { 0.0 });
        state.push(tracker.progress() as f32);
    }
    state
}

/// The plan's own action: the tracker on the plan's mean, holding its last waypoint once done.
fn base_action(reference: &mut Tracker, tcp: [f64; 3]) -> [f64; 4] {
    if let Some(action) = reference.act(tcp) {
        return action;
    }
    let last = reference.target().unwrap_or(Target {
        xyz: tcp,
        closed: false,
    });
    let gain = Gains::default().stop;
    [
        (gain * (last.xyz[0] - tcp[0])).clamp(-1.0, 1.0),
        (gain * (last.xyz[1] - tcp[1])).clamp(-1.0, 1.0),
        (gain * (last.xyz[2] - tcp[2])).clamp(-1.0, 1.0),
        if last.closed { 1.0 } else { -1.0 },
    ]
}

/// One episode from a fresh reset of `seed`; transitions go to `record`.
///
/// With a `plan` the learned action is a *residual* on the plan's own action (the tracker on its
/// mean): the simulator gets `clip(base + r, −1, 1)` and the dataset records `r`. A policy that
/// outputs zero is the open-loop plan, which is where TD3+BC starts from and what its BC term
/// holds it near. A demonstration drawn from p(τ) is given the draw as its plan and follows it:
/// its residuals are zero, and what varies across demonstrations is the plan the state shows
/// and the outcome (see [`run`]). Without a plan (TD3 from scratch) `r` is the action.
fn rollout(
    sidecar: &mut Sidecar,
    setup: &Setup,
    seed: u64,
    plan: Option<&[Waypoint]>,
    mut driver: Driver<'_>,
    mut record: Option<&mut Replay>,
    budget: u64,
) -> Result<Rollout, RefineError> {
    let reset = sidecar.reset(&setup.task, seed, &[], 64)?;
    let limit = u64::from(reset.max_steps).min(budget);
    let mut observation = reset.observation;
    let mut reference = plan.map(|p| Tracker::new(Target::from_plan(p), Gains::default()));
    // Under `Conditioning::State` a demonstration's plan drives the controller but is not part
    // of the state, and the recorded action is the controller's whole action.
    let shown = setup.conditioning == Conditioning::Residual;
    let mut steps = 0u64;
    while steps < limit {
        let state = features(&observation, reference.as_ref().filter(|_| shown));
        // The plan's own action; following the plan is exactly that action (residual zero),
        // and a plan followed to its end ends the episode.
        let following = matches!(driver, Driver::Plan);
        let base = match reference.as_mut() {
            Some(r) if following => match r.act(observation.tcp) {
                Some(action) => action,
                None => break,
            },
            Some(r) => base_action(r, observation.tcp),
            None if following => break,
            None => [0.0; 4],
        };
        let action: [f64; 4] = match &mut driver {
            Driver::Plan => base,
            Driver::Policy { agent, noise, rng } => {
                let r = agent.act(&state)?;
                std::array::from_fn(|k| {
                    let e: f64 = StandardNormal.sample(*rng);
                    (base[k] + (f64::from(r[k]) + *noise * e).clamp(-1.0, 1.0)).clamp(-1.0, 1.0)
                })
            }
            Driver::Random { rng } => std::array::from_fn(|_| rng.random_range(-1.0..1.0)),
        };
        let recorded: [f64; 4] = if shown {
            std::array::from_fn(|k| (action[k] - base[k]).clamp(-1.0, 1.0))
        } else {
            action
        };
        let answer = sidecar.step(action)?;
        steps += 1;
        let next = features(&answer.observation, reference.as_ref().filter(|_| shown));
        if let Some(replay) = record.as_deref_mut() {
            let reward = if answer.success {
                success_reward(setup.config.discount)
            } else {
                answer.reward as f32 * REWARD_SCALE
            };
            replay.push(
                &state,
                &recorded.map(|v| v as f32),
                reward,
                &next,
                answer.success,
            );
        }
        observation = answer.observation;
        if answer.success {
            return Ok(Rollout {
                success: true,
                steps,
            });
        }
        if answer.truncated {
            break;
        }
    }
    if let Some(replay) = record
        && steps > 0
    {
        replay.mark_timeout();
    }
    Ok(Rollout {
        success: false,
        steps,
    })
}

struct Layouts {
    /// (seed, plan) of every layout that could be planned.
    plans: Vec<(u64, Vec<Waypoint>)>,
    unplanned: Vec<(u64, String)>,
}

fn plan_layouts(
    sidecar: &mut Sidecar,
    planner: &mut dyn Planner,
    setup: &Setup,
    seeds: &[u64],
    hooks: &mut dyn Hooks,
    (from, to): (f64, f64),
) -> Result<Layouts, RefineError> {
    let mut layouts = Layouts {
        plans: Vec::new(),
        unplanned: Vec::new(),
    };
    for (i, &seed) in seeds.iter().enumerate() {
        if hooks.cancelled() {
            return Err(RefineError::Cancelled);
        }
        hooks.progress(
            from + (to - from) * i as f64 / seeds.len().max(1) as f64,
            &format!("planning layout {seed} ({} of {})", i + 1, seeds.len()),
        );
        let layout = sidecar.reset(&setup.task, seed, &setup.cameras, setup.size)?;
        match planner.plan(seed, &layout) {
            Ok(waypoints) if !waypoints.is_empty() => layouts.plans.push((seed, waypoints)),
            Ok(_) => layouts
                .unplanned
                .push((seed, "a plan without waypoints".into())),
            Err(e) => layouts.unplanned.push((seed, e)),
        }
    }
    Ok(layouts)
}

/// Runs `n` learning updates, asking between every hundred whether to stop (a hundred updates
/// take a few seconds at most).
fn repeat(
    n: u64,
    hooks: &mut dyn Hooks,
    mut update: impl FnMut() -> candle_core::Result<()>,
) -> Result<(), RefineError> {
    for i in 0..n {
        if i % 100 == 0 && i > 0 && hooks.cancelled() {
            return Err(RefineError::Cancelled);
        }
        update()?;
    }
    Ok(())
}

/// Success rate of a policy on the evaluation layouts (deterministic actions).
fn evaluate(
    sidecar: &mut Sidecar,
    setup: &Setup,
    agent: &Agent,
    eval_plans: &[(u64, Option<Vec<Waypoint>>)],
    with_plan: bool,
    hooks: &mut dyn Hooks,
) -> Result<f64, RefineError> {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut successes = 0usize;
    for (seed, plan) in eval_plans {
        if hooks.cancelled() {
            return Err(RefineError::Cancelled);
        }
        let plan = if with_plan {
            match plan {
                Some(p) => Some(p.as_slice()),
                None => continue, // no plan, no plan-seeded policy: a failure
            }
        } else {
            None
        };
        let driver = Driver::Policy {
            agent,
            noise: 0.0,
            rng: &mut rng,
        };
        if rollout(sidecar, setup, *seed, plan, driver, None, u64::MAX)?.success {
            successes += 1;
        }
    }
    Ok(successes as f64 / eval_plans.len().max(1) as f64)
}

/// Runs the whole experiment.
pub fn run(
    sidecar: &mut Sidecar,
    planner: &mut dyn Planner,
    setup: &Setup,
    hooks: &mut dyn Hooks,
) -> Result<Outcome, RefineError> {
    let began = Instant::now();
    let mut rng = ChaCha8Rng::seed_from_u64(setup.config.seed);

    // Plans: training layouts for the dataset, held-back layouts for the open-loop rate and for
    // the plan-seeded policy's state.
    let train = plan_layouts(
        sidecar,
        planner,
        setup,
        &setup.train_seeds,
        hooks,
        (0.0, 0.05),
    )?;
    if train.plans.is_empty() {
        let reasons: Vec<String> = train
            .unplanned
            .iter()
            .take(3)
            .map(|(s, e)| format!("layout {s}: {e}"))
            .collect();
        return Err(RefineError::NothingPlanned(reasons.join("; ")));
    }
    let held = plan_layouts(
        sidecar,
        planner,
        setup,
        &setup.eval_seeds,
        hooks,
        (0.05, 0.1),
    )?;
    let mut eval_plans: Vec<(u64, Option<Vec<Waypoint>>)> = setup
        .eval_seeds
        .iter()
        .map(|&s| {
            (
                s,
                held.plans
                    .iter()
                    .find(|(p, _)| *p == s)
                    .map(|(_, w)| w.clone()),
            )
        })
        .collect();
    eval_plans.sort_by_key(|(s, _)| *s);

    // Open loop: the plan's mean, tracked.
    hooks.progress(
        0.1,
        "executing the open-loop plans on the held-back layouts",
    );
    let mut open_successes = 0usize;
    for (seed, plan) in &eval_plans {
        if let Some(plan) = plan {
            let run = rollout(
                sidecar,
                setup,
                *seed,
                Some(plan),
                Driver::Plan,
                None,
                u64::MAX,
            )?;
            open_successes += usize::from(run.success);
        }
    }
    let open_loop = open_successes as f64 / eval_plans.len().max(1) as f64;
    hooks.baseline("open_loop", open_loop);

    // The dataset from p(τ).
    let state_dim = setup.conditioning.state_dim();
    let residual = setup.conditioning == Conditioning::Residual;
    let mut dataset = Replay::new(state_dim, ACTION_DIM);
    // Behaviour cloning copies the demonstrations that succeeded: a draw that missed (or a
    // training layout the planner got wrong) is a lesson for the critic, not one to imitate.
    let mut succeeded = Replay::new(state_dim, ACTION_DIM);
    let mut summary = DatasetSummary {
        sigma_mm: 0.0,
        episodes: 0,
        transitions: 0,
        successful_episodes: 0,
    };
    let total = train.plans.len() * (setup.samples + 1);
    let mut sigmas = Vec::new();
    for (i, (seed, plan)) in train.plans.iter().enumerate() {
        let distribution = TrajectoryDistribution {
            waypoints: widened(plan, setup.spread),
        };
        sigmas.extend(distribution.waypoints.iter().map(axis_sigma));
        let noise = SampleNoise::Correlated {
            length_scale: setup.length_scale,
        };
        let mut trajectories = vec![plan.iter().map(|w| w.mean).collect::<Vec<_>>()];
        trajectories.extend(distribution.sample(setup.samples, noise, setup.config.seed ^ seed));
        for (k, trajectory) in trajectories.iter().enumerate() {
            if hooks.cancelled() {
                return Err(RefineError::Cancelled);
            }
            let done = i * (setup.samples + 1) + k;
            hooks.progress(
                0.1 + 0.15 * done as f64 / total as f64,
                &format!("demonstrations from p(τ): {done} of {total} episodes"),
            );
            // The draw is the plan this episode is given: its waypoints (with the plan's
            // gripper states) are what the state shows and what the controller tracks.
            let drawn: Vec<Waypoint> = plan
                .iter()
                .zip(trajectory)
                .map(|(w, xyz)| Waypoint { mean: *xyz, ..*w })
                .collect();
            let mut episode = Replay::new(state_dim, ACTION_DIM);
            let run = rollout(
                sidecar,
                setup,
                *seed,
                Some(&drawn),
                Driver::Plan,
                Some(&mut episode),
                u64::MAX,
            )?;
            dataset.extend(&episode);
            if run.success {
                succeeded.extend(&episode);
            }
            summary.episodes += 1;
            summary.successful_episodes += usize::from(run.success);
        }
    }
    summary.transitions = dataset.len();
    summary.sigma_mm = 1000.0 * sigmas.iter().sum::<f64>() / sigmas.len().max(1) as f64;

    // BC, then TD3+BC offline, then online.
    let normaliser = Normaliser::fit(&dataset.states, state_dim);
    let mut agent = Agent::new(state_dim, ACTION_DIM, normaliser.clone(), setup.config)?;
    hooks.progress(0.25, "behaviour cloning on the demonstrations");
    let cloned = if succeeded.len() >= setup.config.batch_size {
        &succeeded
    } else {
        &dataset
    };
    repeat(setup.bc_steps, hooks, || agent.bc_update(cloned).map(drop))?;
    let bc = evaluate(sidecar, setup, &agent, &eval_plans, residual, hooks)?;
    hooks.baseline("bc", bc);
    hooks.progress(
        0.3,
        &format!(
            "BC: {:.0} % on the held-back layouts; TD3+BC offline",
            bc * 100.0
        ),
    );
    repeat(setup.offline_steps, hooks, || {
        agent.update_towards(&dataset, Some(cloned)).map(drop)
    })?;
    let mut curve = Vec::new();
    let mut point =
        |method: &'static str, env_steps: u64, updates: u64, rate: f64, hooks: &mut dyn Hooks| {
            let p = CurvePoint {
                method,
                env_steps,
                updates,
                success_rate: rate,
            };
            hooks.curve_point(&p);
            curve.push(p);
        };
    let rate = evaluate(sidecar, setup, &agent, &eval_plans, residual, hooks)?;
    point("td3_bc", 0, setup.offline_steps, rate, hooks);

    let mut replay = dataset.clone();
    let td3_bc = online(
        sidecar,
        setup,
        &mut agent,
        &mut replay,
        &train.plans,
        &eval_plans,
        Learner::Seeded { residual },
        Some(cloned),
        &mut rng,
        hooks,
        (0.35, 0.7),
        &mut |steps, updates, rate, hooks| {
            point("td3_bc", steps, setup.offline_steps + updates, rate, hooks)
        },
    )?;

    // TD3 from scratch: the observation only, no demonstrations, the same online budget.
    let scratch_states: Vec<f32> = dataset
        .states
        .chunks_exact(state_dim)
        .flat_map(|row| row[..OBSERVATION_DIM].to_vec())
        .collect();
    let scratch_config = Config {
        alpha: None,
        ..setup.config
    };
    let mut scratch = Agent::new(
        OBSERVATION_DIM,
        ACTION_DIM,
        Normaliser::fit(&scratch_states, OBSERVATION_DIM),
        scratch_config,
    )?;
    let mut scratch_replay = Replay::new(OBSERVATION_DIM, ACTION_DIM);
    let td3 = online(
        sidecar,
        setup,
        &mut scratch,
        &mut scratch_replay,
        &train.plans,
        &eval_plans,
        Learner::Scratch,
        None,
        &mut rng,
        hooks,
        (0.7, 1.0),
        &mut |steps, updates, rate, hooks| point("td3", steps, updates, rate, hooks),
    )?;

    let mut unplanned = train.unplanned;
    unplanned.extend(held.unplanned);
    Ok(Outcome {
        report: Report {
            task: setup.task.clone(),
            train_seeds: setup.train_seeds.clone(),
            eval_seeds: setup.eval_seeds.clone(),
            conditioning: setup.conditioning,
            open_loop,
            bc,
            td3_bc,
            td3,
            dataset: summary,
            curve,
            online_layouts_from: setup.online_layouts_from(),
            unplanned,
            online_steps: setup.online_steps,
            elapsed_seconds: began.elapsed().as_secs_f64(),
        },
        policy: agent,
        dataset,
    })
}

/// Who learns online: the agent seeded by the demonstrations (acting on the layout's plan when
/// `residual`), or TD3 from scratch.
#[derive(Clone, Copy)]
enum Learner {
    Seeded { residual: bool },
    Scratch,
}

/// Online training for `setup.online_steps` simulator steps; returns the final success rate.
#[allow(clippy::too_many_arguments)]
fn online(
    sidecar: &mut Sidecar,
    setup: &Setup,
    agent: &mut Agent,
    replay: &mut Replay,
    train_plans: &[(u64, Vec<Waypoint>)],
    eval_plans: &[(u64, Option<Vec<Waypoint>>)],
    learner: Learner,
    demonstrations: Option<&Replay>,
    rng: &mut ChaCha8Rng,
    hooks: &mut dyn Hooks,
    (from, to): (f64, f64),
    point: &mut dyn FnMut(u64, u64, f64, &mut dyn Hooks),
) -> Result<f64, RefineError> {
    let with_plan = matches!(learner, Learner::Seeded { residual: true });
    let name = match learner {
        Learner::Seeded { .. } => "TD3+BC",
        Learner::Scratch => "TD3 from scratch",
    };
    // From scratch, the first steps explore with uniformly random actions (as TD3 does).
    let warmup = match learner {
        Learner::Seeded { .. } => 0,
        Learner::Scratch => (setup.online_steps / 10).min(10_000),
    };
    // (a held-back layout trained on would no longer be held back)
    let mut fresh = setup
        .online_layouts_from()
        .map(|first| (first..).filter(|s| !setup.eval_seeds.contains(s)));
    let mut steps = 0u64;
    let mut updates = 0u64;
    let mut next_eval = setup.eval_every.max(1);
    let mut episode = 0usize;
    let mut last_rate = 0.0;
    while steps < setup.online_steps {
        if hooks.cancelled() {
            return Err(RefineError::Cancelled);
        }
        let (seed, plan) = match fresh.as_mut().and_then(Iterator::next) {
            Some(seed) => (seed, None),
            None => {
                let (seed, plan) = &train_plans[episode % train_plans.len()];
                (*seed, with_plan.then_some(plan.as_slice()))
            }
        };
        episode += 1;
        let before = replay.len();
        let mut episode_rng = ChaCha8Rng::seed_from_u64(rng.random());
        let driver = if steps < warmup {
            Driver::Random {
                rng: &mut episode_rng,
            }
        } else {
            Driver::Policy {
                agent,
                noise: setup.exploration,
                rng: &mut episode_rng,
            }
        };
        // Episodes are cut at the next evaluation and at the budget (a time-out, bootstrapped),
        // so every method gets exactly the same steps and the curve its points where asked.
        let left = setup.online_steps.min(next_eval) - steps;
        let run = rollout(sidecar, setup, seed, plan, driver, Some(replay), left)?;
        debug_assert_eq!(replay.len() - before, run.steps as usize);
        steps += run.steps;
        // One update per simulator step, after the episode (the policy is fixed within one).
        if steps >= warmup && replay.len() >= setup.config.batch_size {
            repeat(run.steps, hooks, || {
                agent.update_towards(replay, demonstrations).map(drop)
            })?;
            updates += run.steps;
        }
        hooks.progress(
            from + (to - from)
                * (steps.min(setup.online_steps) as f64 / setup.online_steps.max(1) as f64),
            &format!("{name} online: {steps} of {} steps", setup.online_steps),
        );
        if steps >= next_eval || steps >= setup.online_steps {
            last_rate = evaluate(sidecar, setup, agent, eval_plans, with_plan, hooks)?;
            point(steps.min(setup.online_steps), updates, last_rate, hooks);
            next_eval += setup.eval_every.max(1);
        }
    }
    Ok(last_rate)
}
