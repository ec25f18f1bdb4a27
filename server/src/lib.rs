//! The CrossInstruct server and command line as a library, so that `main.rs` stays thin and the
//! black-box tests can reach the same code.

pub mod cli;
pub mod config;
pub mod demo;
pub mod error;
pub mod export;
pub mod extract;
pub mod ids;
pub mod model;
pub mod refine_cli;
pub mod refinement;
pub mod review_policy;
pub mod revise;
pub mod routes;
pub mod security;
pub mod serve;
pub mod sim_cli;
pub mod startup;
pub mod state;
pub mod store;
pub mod telemetry;
pub mod worker;
