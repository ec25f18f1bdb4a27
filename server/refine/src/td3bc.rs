//! TD3+BC (Fujimoto & Gu, "A Minimalist Approach to Offline Reinforcement Learning", 2021) on
//! candle tensors, CPU: twin critics with clipped double-Q targets, target policy smoothing,
//! delayed actor and target updates (TD3), and the behaviour-cloning term in the actor's loss
//!
//! ```text
//! L_actor = −λ · mean Q₁(s, π(s)) + mean ‖π(s) − a‖²,   λ = α / mean |Q₁(s, π(s))|  (α = 2.5)
//! ```
//!
//! With `alpha: None` the BC term is dropped and this is plain TD3 (the from-scratch baseline).
//! States are normalised by the dataset's mean and standard deviation, which are stored with the
//! policy. Weights are initialised from the agent's own seeded generator (PyTorch's default
//! uniform ±1/√fan_in), so a run is reproducible bit for bit on one machine.

use std::collections::BTreeMap;
use std::path::Path;

use candle_core::{D, DType, Device, Tensor, Var};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

pub type Result<T> = std::result::Result<T, candle_core::Error>;

/// The algorithm's settings (defaults: the paper's).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Config {
    /// Width of both hidden layers of every network.
    pub hidden: usize,
    pub discount: f64,
    /// Polyak rate of the target networks.
    pub tau: f64,
    /// Target policy smoothing: noise σ and clip.
    pub policy_noise: f64,
    pub noise_clip: f64,
    /// Critic updates per actor (and target) update.
    pub policy_delay: u32,
    /// The BC weight α; `None` for plain TD3.
    pub alpha: Option<f64>,
    pub learning_rate: f64,
    pub batch_size: usize,
    pub seed: u64,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            hidden: 256,
            discount: 0.99,
            tau: 0.005,
            policy_noise: 0.2,
            noise_clip: 0.5,
            policy_delay: 2,
            alpha: Some(2.5),
            learning_rate: 3e-4,
            batch_size: 256,
            seed: 0,
        }
    }
}

/// Per-dimension affine normalisation of states.
#[derive(Debug, Clone, PartialEq)]
pub struct Normaliser {
    pub mean: Vec<f32>,
    pub std: Vec<f32>,
}

impl Normaliser {
    pub fn identity(dim: usize) -> Normaliser {
        Normaliser {
            mean: vec![0.0; dim],
            std: vec![1.0; dim],
        }
    }

    /// Mean and standard deviation over `states` (rows of `dim`); a constant dimension gets a
    /// floor of 1e-3 so that it does not blow up.
    pub fn fit(states: &[f32], dim: usize) -> Normaliser {
        let n = (states.len() / dim.max(1)).max(1) as f64;
        let mut mean = vec![0.0f64; dim];
        for row in states.chunks_exact(dim) {
            for (m, x) in mean.iter_mut().zip(row) {
                *m += f64::from(*x) / n;
            }
        }
        let mut var = vec![0.0f64; dim];
        for row in states.chunks_exact(dim) {
            for ((v, x), m) in var.iter_mut().zip(row).zip(&mean) {
                *v += (f64::from(*x) - m).powi(2) / n;
            }
        }
        Normaliser {
            mean: mean.iter().map(|m| *m as f32).collect(),
            std: var.iter().map(|v| (v.sqrt() + 1e-3) as f32).collect(),
        }
    }

    fn apply(&self, states: &mut [f32]) {
        let dim = self.mean.len();
        for row in states.chunks_exact_mut(dim) {
            for ((x, m), s) in row.iter_mut().zip(&self.mean).zip(&self.std) {
                *x = (*x - m) / s;
            }
        }
    }
}

/// A multi-layer perceptron: ReLU between layers, `tanh` on the output of an actor.
#[derive(Debug)]
struct Mlp {
    layers: Vec<(Var, Var)>,
    squash: bool,
}

impl Mlp {
    fn new(sizes: &[usize], squash: bool, rng: &mut ChaCha8Rng, device: &Device) -> Result<Mlp> {
        let mut layers = Vec::new();
        for pair in sizes.windows(2) {
            let (fan_in, fan_out) = (pair[0], pair[1]);
            let bound = 1.0 / (fan_in as f64).sqrt();
            let mut draw = |n: usize| -> Vec<f32> {
                (0..n)
                    .map(|_| rng.random_range(-bound..bound) as f32)
                    .collect()
            };
            // Stored (in, out), so a layer is one contiguous `x · W`.
            let w = Tensor::from_vec(draw(fan_in * fan_out), (fan_in, fan_out), device)?;
            let b = Tensor::from_vec(draw(fan_out), fan_out, device)?;
            layers.push((Var::from_tensor(&w)?, Var::from_tensor(&b)?));
        }
        Ok(Mlp { layers, squash })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let mut h = x.clone();
        let last = self.layers.len() - 1;
        for (i, (w, b)) in self.layers.iter().enumerate() {
            h = h.matmul(w.as_tensor())?.broadcast_add(b.as_tensor())?;
            if i < last {
                h = h.relu()?;
            }
        }
        if self.squash { h.tanh() } else { Ok(h) }
    }

    fn vars(&self) -> Vec<Var> {
        self.layers
            .iter()
            .flat_map(|(w, b)| [w.clone(), b.clone()])
            .collect()
    }

    fn copy(&self) -> Result<Mlp> {
        let layers = self
            .layers
            .iter()
            .map(|(w, b)| {
                Ok((
                    Var::from_tensor(&w.as_tensor().copy()?)?,
                    Var::from_tensor(&b.as_tensor().copy()?)?,
                ))
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Mlp {
            layers,
            squash: self.squash,
        })
    }

    /// θ_target ← τ θ + (1 − τ) θ_target.
    fn soft_update_from(&self, source: &Mlp, tau: f64) -> Result<()> {
        for ((tw, tb), (sw, sb)) in self.layers.iter().zip(&source.layers) {
            for (t, s) in [(tw, sw), (tb, sb)] {
                let mixed = ((s.as_tensor() * tau)? + (t.as_tensor() * (1.0 - tau))?)?;
                t.set(&mixed)?;
            }
        }
        Ok(())
    }

    fn named(&self, prefix: &str, out: &mut BTreeMap<String, Tensor>) {
        for (i, (w, b)) in self.layers.iter().enumerate() {
            out.insert(format!("{prefix}.{i}.weight"), w.as_tensor().clone());
            out.insert(format!("{prefix}.{i}.bias"), b.as_tensor().clone());
        }
    }
}

/// Transitions (s, a, r, s', done) as flat rows, for sampling minibatches.
#[derive(Debug, Clone, Default)]
pub struct Replay {
    pub state_dim: usize,
    pub action_dim: usize,
    pub states: Vec<f32>,
    pub actions: Vec<f32>,
    pub rewards: Vec<f32>,
    pub next_states: Vec<f32>,
    /// 1 − done: a terminal transition does not bootstrap.
    pub not_done: Vec<f32>,
    /// The episode was cut off by its step limit after this transition (D4RL's `timeouts`; it
    /// still bootstraps).
    pub timeouts: Vec<bool>,
}

impl Replay {
    pub fn new(state_dim: usize, action_dim: usize) -> Replay {
        Replay {
            state_dim,
            action_dim,
            ..Replay::default()
        }
    }

    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    pub fn push(&mut self, state: &[f32], action: &[f32], reward: f32, next: &[f32], done: bool) {
        debug_assert_eq!(state.len(), self.state_dim);
        debug_assert_eq!(action.len(), self.action_dim);
        self.states.extend_from_slice(state);
        self.actions.extend_from_slice(action);
        self.rewards.push(reward);
        self.next_states.extend_from_slice(next);
        self.not_done.push(if done { 0.0 } else { 1.0 });
        self.timeouts.push(false);
    }

    /// Appends every transition of `other` (of the same dimensions).
    pub fn extend(&mut self, other: &Replay) {
        debug_assert_eq!(
            (other.state_dim, other.action_dim),
            (self.state_dim, self.action_dim)
        );
        self.states.extend_from_slice(&other.states);
        self.actions.extend_from_slice(&other.actions);
        self.rewards.extend_from_slice(&other.rewards);
        self.next_states.extend_from_slice(&other.next_states);
        self.not_done.extend_from_slice(&other.not_done);
        self.timeouts.extend_from_slice(&other.timeouts);
    }

    /// Marks the last transition as the end of an episode that ran out of steps.
    pub fn mark_timeout(&mut self) {
        if let Some(last) = self.timeouts.last_mut() {
            *last = true;
        }
    }
}

struct Batch {
    states: Tensor,
    actions: Tensor,
    rewards: Tensor,
    next_states: Tensor,
    not_done: Tensor,
}

/// What one update did (for progress and curves).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct UpdateStats {
    pub critic_loss: f32,
    /// Only on the updates that also trained the actor.
    pub actor_loss: Option<f32>,
}

/// The learner: actor, twin critics and their targets, their optimisers, the normaliser.
pub struct Agent {
    config: Config,
    device: Device,
    state_dim: usize,
    action_dim: usize,
    normaliser: Normaliser,
    actor: Mlp,
    actor_target: Mlp,
    critics: [Mlp; 2],
    critic_targets: [Mlp; 2],
    actor_optimiser: AdamW,
    critic_optimiser: AdamW,
    rng: ChaCha8Rng,
    updates: u64,
}

impl Agent {
    pub fn new(
        state_dim: usize,
        action_dim: usize,
        normaliser: Normaliser,
        config: Config,
    ) -> Result<Agent> {
        let device = Device::Cpu;
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        let h = config.hidden;
        let actor = Mlp::new(&[state_dim, h, h, action_dim], true, &mut rng, &device)?;
        // The actor starts at zero output: for a residual policy, exactly the plan.
        if let Some((w, b)) = actor.layers.last() {
            w.set(&w.zeros_like()?)?;
            b.set(&b.zeros_like()?)?;
        }
        let critics = [
            Mlp::new(&[state_dim + action_dim, h, h, 1], false, &mut rng, &device)?,
            Mlp::new(&[state_dim + action_dim, h, h, 1], false, &mut rng, &device)?,
        ];
        let adam = |vars| {
            AdamW::new(
                vars,
                ParamsAdamW {
                    lr: config.learning_rate,
                    weight_decay: 0.0,
                    ..ParamsAdamW::default()
                },
            )
        };
        let actor_optimiser = adam(actor.vars())?;
        let critic_optimiser = adam([critics[0].vars(), critics[1].vars()].concat())?;
        Ok(Agent {
            actor_target: actor.copy()?,
            critic_targets: [critics[0].copy()?, critics[1].copy()?],
            actor,
            critics,
            actor_optimiser,
            critic_optimiser,
            normaliser,
            config,
            device,
            state_dim,
            action_dim,
            rng,
            updates: 0,
        })
    }

    pub fn config(&self) -> &Config {
        &self.config
    }

    /// The deterministic action for one state.
    pub fn act(&self, state: &[f32]) -> Result<Vec<f32>> {
        let mut s = state.to_vec();
        self.normaliser.apply(&mut s);
        let s = Tensor::from_vec(s, (1, self.state_dim), &self.device)?;
        self.actor.forward(&s)?.flatten_all()?.to_vec1()
    }

    fn sample(&mut self, replay: &Replay) -> Result<Batch> {
        let n = self.config.batch_size;
        let (sd, ad) = (self.state_dim, self.action_dim);
        let mut states = Vec::with_capacity(n * sd);
        let mut actions = Vec::with_capacity(n * ad);
        let mut rewards = Vec::with_capacity(n);
        let mut next_states = Vec::with_capacity(n * sd);
        let mut not_done = Vec::with_capacity(n);
        for _ in 0..n {
            let i = self.rng.random_range(0..replay.len());
            states.extend_from_slice(&replay.states[i * sd..(i + 1) * sd]);
            actions.extend_from_slice(&replay.actions[i * ad..(i + 1) * ad]);
            rewards.push(replay.rewards[i]);
            next_states.extend_from_slice(&replay.next_states[i * sd..(i + 1) * sd]);
            not_done.push(replay.not_done[i]);
        }
        self.normaliser.apply(&mut states);
        self.normaliser.apply(&mut next_states);
        let d = &self.device;
        Ok(Batch {
            states: Tensor::from_vec(states, (n, sd), d)?,
            actions: Tensor::from_vec(actions, (n, ad), d)?,
            rewards: Tensor::from_vec(rewards, (n, 1), d)?,
            next_states: Tensor::from_vec(next_states, (n, sd), d)?,
            not_done: Tensor::from_vec(not_done, (n, 1), d)?,
        })
    }

    /// One behaviour-cloning step of the actor on the replay's actions (pretraining). The
    /// critics learn the value of the cloned policy meanwhile, so that when the Q term of TD3+BC
    /// starts to steer the actor it is not an untrained critic that steers it.
    pub fn bc_update(&mut self, replay: &Replay) -> Result<f32> {
        let batch = self.sample(replay)?;
        let loss = (self.actor.forward(&batch.states)? - &batch.actions)?
            .sqr()?
            .mean_all()?;
        self.actor_optimiser.backward_step(&loss)?;
        self.critic_step(&batch)?;
        self.soft_update_targets()?;
        loss.to_scalar()
    }

    fn soft_update_targets(&mut self) -> Result<()> {
        let tau = self.config.tau;
        self.actor_target.soft_update_from(&self.actor, tau)?;
        for k in 0..2 {
            self.critic_targets[k].soft_update_from(&self.critics[k], tau)?;
        }
        Ok(())
    }

    /// One TD3(+BC) update from a minibatch of `replay` (the BC term on the same minibatch).
    pub fn update(&mut self, replay: &Replay) -> Result<UpdateStats> {
        self.update_towards(replay, None)
    }

    /// One TD3+BC update whose BC term holds the actor near `demonstrations` (a minibatch of
    /// their own) while the critics and the Q term learn from `replay`: online, the replay also
    /// holds the agent's own exploring episodes, which are not actions to imitate.
    pub fn update_towards(
        &mut self,
        replay: &Replay,
        demonstrations: Option<&Replay>,
    ) -> Result<UpdateStats> {
        let batch = self.sample(replay)?;
        let critic_loss = self.critic_step(&batch)?;
        self.updates += 1;
        let mut stats = UpdateStats {
            critic_loss,
            actor_loss: None,
        };
        if self
            .updates
            .is_multiple_of(u64::from(self.config.policy_delay.max(1)))
        {
            let imitated = match demonstrations {
                Some(demos) if self.config.alpha.is_some() && !demos.is_empty() => {
                    Some(self.sample(demos)?)
                }
                _ => None,
            };
            stats.actor_loss = Some(self.actor_step(&batch, imitated.as_ref())?);
            self.soft_update_targets()?;
        }
        Ok(stats)
    }

    /// The twin critics' step towards the clipped double-Q target.
    fn critic_step(&mut self, batch: &Batch) -> Result<f32> {
        let cfg = self.config;
        let n = cfg.batch_size;
        // Target policy smoothing: a' = clip(π'(s') + clip(ε, −c, c), −1, 1).
        let noise: Vec<f32> = (0..n * self.action_dim)
            .map(|_| {
                let e: f64 = StandardNormal.sample(&mut self.rng);
                (e * cfg.policy_noise).clamp(-cfg.noise_clip, cfg.noise_clip) as f32
            })
            .collect();
        let noise = Tensor::from_vec(noise, (n, self.action_dim), &self.device)?;
        let next_action =
            (self.actor_target.forward(&batch.next_states)? + noise)?.clamp(-1f32, 1f32)?;
        let next_input = Tensor::cat(&[&batch.next_states, &next_action], D::Minus1)?;
        let q1_next = self.critic_targets[0].forward(&next_input)?;
        let q2_next = self.critic_targets[1].forward(&next_input)?;
        let target = (&batch.rewards
            + ((q1_next.minimum(&q2_next)? * &batch.not_done)? * cfg.discount)?)?
            .detach();
        let input = Tensor::cat(&[&batch.states, &batch.actions], D::Minus1)?;
        let q1 = self.critics[0].forward(&input)?;
        let q2 = self.critics[1].forward(&input)?;
        let critic_loss =
            ((&q1 - &target)?.sqr()?.mean_all()? + (&q2 - &target)?.sqr()?.mean_all()?)?;
        self.critic_optimiser.backward_step(&critic_loss)?;
        critic_loss.to_scalar()
    }

    /// The actor's step: up the first critic, held near the data by the BC term (TD3+BC), or
    /// up the critic alone (TD3).
    fn actor_step(&mut self, batch: &Batch, imitated: Option<&Batch>) -> Result<f32> {
        let cfg = self.config;
        let pi = self.actor.forward(&batch.states)?;
        let q = self.critics[0].forward(&Tensor::cat(&[&batch.states, &pi], D::Minus1)?)?;
        let actor_loss = match cfg.alpha {
            Some(alpha) => {
                // λ normalises the Q term to the scale of the BC term; it is not trained.
                let scale: f32 = q.abs()?.mean_all()?.to_scalar()?;
                let lambda = alpha / f64::from(scale.max(1e-6));
                let bc = match imitated {
                    Some(demos) => (self.actor.forward(&demos.states)? - &demos.actions)?,
                    None => (&pi - &batch.actions)?,
                }
                .sqr()?
                .mean_all()?;
                ((q.mean_all()? * -lambda)? + bc)?
            }
            None => q.mean_all()?.neg()?,
        };
        self.actor_optimiser.backward_step(&actor_loss)?;
        actor_loss.to_scalar()
    }

    /// The policy as safetensors: the actor's layers (`actor.{i}.weight|bias`) and the state
    /// normalisation (`state_mean`, `state_std`); `sim/load_policy.py` reads it.
    pub fn save_policy(&self, path: &Path) -> Result<()> {
        std::fs::write(path, self.policy_bytes()?).map_err(candle_core::Error::wrap)
    }

    /// [`Agent::save_policy`]'s file, in memory (the server stores it with the refinement).
    pub fn policy_bytes(&self) -> Result<Vec<u8>> {
        let mut tensors = BTreeMap::new();
        self.actor.named("actor", &mut tensors);
        let dim = self.state_dim;
        tensors.insert(
            "state_mean".to_string(),
            Tensor::from_vec(self.normaliser.mean.clone(), dim, &self.device)?,
        );
        tensors.insert(
            "state_std".to_string(),
            Tensor::from_vec(self.normaliser.std.clone(), dim, &self.device)?,
        );
        safetensors::serialize(&tensors, None).map_err(candle_core::Error::wrap)
    }
}

/// A saved policy, for acting without the learner.
pub struct Policy {
    actor: Mlp,
    normaliser: Normaliser,
    state_dim: usize,
}

impl Policy {
    pub fn load(path: &Path) -> Result<Policy> {
        let device = Device::Cpu;
        let tensors = candle_core::safetensors::load(path, &device)?;
        let get = |name: &str| {
            tensors
                .get(name)
                .cloned()
                .ok_or_else(|| candle_core::Error::Msg(format!("the policy file has no `{name}`")))
        };
        let mean: Vec<f32> = get("state_mean")?.to_dtype(DType::F32)?.to_vec1()?;
        let std: Vec<f32> = get("state_std")?.to_dtype(DType::F32)?.to_vec1()?;
        let mut layers = Vec::new();
        while let (Ok(w), Ok(b)) = (
            get(&format!("actor.{}.weight", layers.len())),
            get(&format!("actor.{}.bias", layers.len())),
        ) {
            layers.push((Var::from_tensor(&w)?, Var::from_tensor(&b)?));
        }
        if layers.is_empty() {
            return Err(candle_core::Error::Msg(
                "the policy file has no actor layers".into(),
            ));
        }
        Ok(Policy {
            state_dim: mean.len(),
            actor: Mlp {
                layers,
                squash: true,
            },
            normaliser: Normaliser { mean, std },
        })
    }

    pub fn act(&self, state: &[f32]) -> Result<Vec<f32>> {
        let mut s = state.to_vec();
        self.normaliser.apply(&mut s);
        let s = Tensor::from_vec(s, (1, self.state_dim), &Device::Cpu)?;
        self.actor.forward(&s)?.flatten_all()?.to_vec1()
    }
}
