//! CrossInstruct's second half (the paper's §IV): the plan's trajectory distribution seeds
//! reinforcement learning in a simulator.
//!
//! - [`sidecar`]: the Meta-World v3 simulator (MuJoCo, gymnasium) as a supervised child process
//!   speaking line-delimited JSON (`sim/PROTOCOL.md`); every call is bounded in time.
//! - [`controller`]: the tracking controller that executes a trajectory, with documented gains
//!   and the plan's gripper timing; [`episode`]: one episode with it, optionally recorded.
//! - [`venv`]: the sidecar's Python environment, created from the pinned `sim/requirements.txt`
//!   when missing.

pub mod controller;
pub mod episode;
pub mod output;
pub mod refine;
pub mod sidecar;
pub mod td3bc;
pub mod venv;
