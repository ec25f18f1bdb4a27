//! The CrossInstruct server and command line as a library, so that `main.rs` stays thin and the
//! black-box tests can reach the same code.

pub mod cli;
