//! Demo tasks for CrossInstruct: a seeded tabletop scene generator rendered by a small software
//! rasteriser (with exact calibrations and ground truth), a sketched instruction per task, and
//! kinematic success checks of plans. `crossinstruct eval` and the server's demo data use it.

pub mod check;
pub mod eval;
pub mod fixtures;
pub mod oracle;
pub mod raster;
pub mod tasks;
pub mod world;

pub use check::{Outcome, check};
pub use tasks::{
    DEMO_SEED, Instruction, Scene, Setting, Task, generate, generate_in, instruction,
    instruction_on,
};
