//! The tracking controller that executes a trajectory in the simulator: the plan's mean, or one
//! trajectory drawn from p(τ).
//!
//! Meta-World moves the hand's mocap by 1 cm per unit of action per step; the controller is a
//! proportional one on the tool centre point, `a = clip(k (x_target − tcp), −1, 1)`:
//!
//! - **Stop points** (the last waypoint, and every waypoint where the gripper changes) are tracked
//!   with gain [`Gains::stop`] = 10 until within [`Gains::stop_tolerance`] = 5 mm.
//! - **Pass points** (all others) with gain [`Gains::pass`] = 25 until within
//!   [`Gains::pass_tolerance`] = 1 cm, so a dense plan is not slower than a sparse one.
//! - **Blocked**: a waypoint the hand cannot reach (a pressed button, a drawer at its stop) is
//!   given up once the hand got less than 0.25 mm/step closer over 12 steps (4 once one was
//!   blocked), or after 60 steps.
//! - **Gripper timing** (the plan's): a waypoint's gripper value is the state the gripper must be
//!   in *at* it. The hand reaches it with the previous state, then switches and holds
//!   [`Gains::hold_steps`] = 15 steps (closing takes about as long), then goes on.
//! - After the last waypoint the hand holds it [`Gains::settle_steps`] = 10 steps.
//!
//! Orientation is not commanded: Meta-World's Sawyer keeps its hand pointing down.

/// The controller's settings (defaults as documented above).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gains {
    pub stop: f64,
    pub pass: f64,
    pub stop_tolerance: f64,
    pub pass_tolerance: f64,
    pub max_steps_per_waypoint: u32,
    pub stall_steps: u32,
    pub hold_steps: u32,
    pub settle_steps: u32,
}

impl Default for Gains {
    fn default() -> Self {
        Gains {
            stop: 10.0,
            pass: 25.0,
            stop_tolerance: 0.005,
            pass_tolerance: 0.01,
            max_steps_per_waypoint: 60,
            stall_steps: 12,
            hold_steps: 15,
            settle_steps: 10,
        }
    }
}

/// One target of the tracked trajectory.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Target {
    pub xyz: [f64; 3],
    /// The gripper state at this point: closed when ≥ 0.5.
    pub closed: bool,
}

impl Target {
    /// The plan's mean.
    pub fn from_plan(waypoints: &[crossinstruct_core::trajectory::Waypoint]) -> Vec<Target> {
        waypoints
            .iter()
            .map(|w| Target {
                xyz: w.mean,
                closed: w.gripper >= 0.5,
            })
            .collect()
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Moving,
    Holding(u32),
    Settling(u32),
    Done,
}

/// Executes targets one step at a time: give it the tool centre point, get the next action.
#[derive(Debug, Clone)]
pub struct Tracker {
    targets: Vec<Target>,
    gains: Gains,
    index: usize,
    phase: Phase,
    closed: bool,
    steps_here: u32,
    trail: Vec<f64>,
    blocked_before: bool,
}

impl Tracker {
    /// Meta-World starts every episode with the gripper open.
    pub fn new(targets: Vec<Target>, gains: Gains) -> Tracker {
        let phase = if targets.is_empty() {
            Phase::Done
        } else {
            Phase::Moving
        };
        Tracker {
            targets,
            gains,
            index: 0,
            phase,
            closed: false,
            steps_here: 0,
            trail: Vec::new(),
            blocked_before: false,
        }
    }

    /// Which waypoint is being tracked (for progress and datasets).
    pub fn waypoint(&self) -> usize {
        self.index.min(self.targets.len().saturating_sub(1))
    }

    /// The waypoint being tracked (the last one once the trajectory is done).
    pub fn target(&self) -> Option<Target> {
        self.targets.get(self.waypoint()).copied()
    }

    /// How far along the trajectory the tracker is, from 0 to 1.
    pub fn progress(&self) -> f64 {
        match self.phase {
            Phase::Done | Phase::Settling(_) => 1.0,
            _ => self.index as f64 / self.targets.len().max(1) as f64,
        }
    }

    /// The next action `[dx, dy, dz, grip]` for the hand at `tcp`, or `None` once the trajectory
    /// is done.
    pub fn act(&mut self, tcp: [f64; 3]) -> Option<[f64; 4]> {
        loop {
            match self.phase {
                Phase::Done => return None,
                Phase::Settling(left) => {
                    if left == 0 {
                        self.phase = Phase::Done;
                        continue;
                    }
                    self.phase = Phase::Settling(left - 1);
                    let last = self.targets[self.targets.len() - 1].xyz;
                    return Some(self.action(last, tcp, self.gains.stop));
                }
                Phase::Holding(left) => {
                    if left == 0 {
                        self.advance();
                        continue;
                    }
                    self.phase = Phase::Holding(left - 1);
                    let here = self.targets[self.index].xyz;
                    return Some(self.action(here, tcp, self.gains.stop));
                }
                Phase::Moving => {
                    let target = self.targets[self.index];
                    let change = target.closed != self.closed;
                    let stop = change || self.index + 1 == self.targets.len();
                    let (gain, tolerance) = if stop {
                        (self.gains.stop, self.gains.stop_tolerance)
                    } else {
                        (self.gains.pass, self.gains.pass_tolerance)
                    };
                    let distance = dist(target.xyz, tcp);
                    let stall = if self.blocked_before {
                        4
                    } else {
                        self.gains.stall_steps
                    } as usize;
                    let n = self.trail.len();
                    let stalled = n > stall
                        && self.trail[n - 1 - stall] - self.trail[n - 1] < 0.00025 * stall as f64;
                    let out_of_time = self.steps_here >= self.gains.max_steps_per_waypoint;
                    if distance < tolerance || stalled || out_of_time {
                        self.blocked_before = distance >= tolerance && stalled;
                        if change {
                            self.closed = target.closed;
                            self.phase = Phase::Holding(self.gains.hold_steps);
                        } else {
                            self.advance();
                        }
                        continue;
                    }
                    self.steps_here += 1;
                    let action = self.action(target.xyz, tcp, gain);
                    // The distance after this step is seen at the next call; the trail keeps the
                    // distance before each step, which measures progress just as well.
                    self.trail.push(distance);
                    return Some(action);
                }
            }
        }
    }

    fn advance(&mut self) {
        self.steps_here = 0;
        self.trail.clear();
        if self.index + 1 < self.targets.len() {
            self.index += 1;
            self.phase = Phase::Moving;
        } else {
            self.phase = Phase::Settling(self.gains.settle_steps);
        }
    }

    fn action(&self, target: [f64; 3], tcp: [f64; 3], gain: f64) -> [f64; 4] {
        let grip = if self.closed { 1.0 } else { -1.0 };
        [
            (gain * (target[0] - tcp[0])).clamp(-1.0, 1.0),
            (gain * (target[1] - tcp[1])).clamp(-1.0, 1.0),
            (gain * (target[2] - tcp[2])).clamp(-1.0, 1.0),
            grip,
        ]
    }
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An ideal point hand that moves by 1 cm per unit action, clipped like Meta-World's.
    fn simulate(
        tracker: &mut Tracker,
        mut tcp: [f64; 3],
        wall_z: f64,
    ) -> (Vec<[f64; 4]>, [f64; 3]) {
        let mut actions = Vec::new();
        while let Some(a) = tracker.act(tcp) {
            for k in 0..3 {
                tcp[k] += 0.01 * a[k];
            }
            tcp[2] = tcp[2].max(wall_z);
            actions.push(a);
            assert!(actions.len() < 2000, "the tracker must finish");
        }
        (actions, tcp)
    }

    #[test]
    fn reaches_each_stop_point_within_its_tolerance_and_closes_there() {
        let targets = vec![
            Target {
                xyz: [0.1, 0.0, 0.2],
                closed: false,
            },
            Target {
                xyz: [0.1, 0.0, 0.05],
                closed: true,
            },
            Target {
                xyz: [0.0, 0.1, 0.2],
                closed: true,
            },
        ];
        let gains = Gains::default();
        let mut tracker = Tracker::new(targets, gains);
        let (actions, end) = simulate(&mut tracker, [0.0, 0.0, 0.2], f64::NEG_INFINITY);
        // P-control with gain 10 on a hand moving 1 cm per unit: the error shrinks by 10 % per step
        // (|a| < 1), so the end is within the stop tolerance of the last target, and every step
        // that settles there keeps it so.
        assert!(dist(end, [0.0, 0.1, 0.2]) < gains.stop_tolerance);
        let first_closed = actions.iter().position(|a| a[3] > 0.0).expect("it closes");
        // Closing happens at the second target, after holding: at least the approach of 15 cm
        // (15 steps at full speed) plus the first leg.
        assert!(first_closed >= 15 + 10);
        assert_eq!(
            actions[first_closed..first_closed + gains.hold_steps as usize]
                .iter()
                .filter(|a| a[3] > 0.0)
                .count(),
            gains.hold_steps as usize
        );
    }

    #[test]
    fn a_blocked_waypoint_is_given_up_instead_of_pushed_at_forever() {
        // A press through a surface at z = 0.1: the hand stops there and the target at z = 0 is
        // never reached; the tracker moves on after the stall window, not after 60 steps.
        let targets = vec![
            Target {
                xyz: [0.0, 0.0, 0.0],
                closed: false,
            },
            Target {
                xyz: [0.0, 0.0, 0.3],
                closed: false,
            },
        ];
        let mut tracker = Tracker::new(targets, Gains::default());
        let (actions, end) = simulate(&mut tracker, [0.0, 0.0, 0.2], 0.1);
        let pushing = actions.iter().take_while(|a| a[2] < 0.0).count();
        // 10 steps to the surface at full speed, then a full 12-step window without progress.
        assert!(
            pushing <= 10 + 12 + 1,
            "gave up after the stall window ({pushing} steps)"
        );
        assert!(dist(end, [0.0, 0.0, 0.3]) < Gains::default().stop_tolerance);
    }
}
