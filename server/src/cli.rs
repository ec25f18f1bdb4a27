//! Command-line interface: `crossinstruct <subcommand>`.

use std::io::{Read, Write};

use anyhow::Context;
use clap::{Parser, Subcommand};
use crossinstruct_core::lift_request::LiftRequest;

#[derive(Debug, Parser)]
#[command(
    name = "crossinstruct",
    version,
    about = "Sketched instructions to robot motion"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Lift per-view pixel tracks to 3D Gaussians: JSON request on stdin, JSON result on stdout.
    Lift,
}

pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Lift => lift(std::io::stdin().lock(), std::io::stdout().lock()),
    }
}

/// `crossinstruct lift`: reads a [`LiftRequest`] and writes a `LiftResponse`.
pub fn lift(mut input: impl Read, mut output: impl Write) -> anyhow::Result<()> {
    let mut text = String::new();
    input
        .read_to_string(&mut text)
        .context("reading the request from stdin")?;
    let request: LiftRequest =
        serde_json::from_str(&text).context("the request on stdin is not a valid lift request")?;
    let response = request.run()?;
    serde_json::to_writer(&mut output, &response)?;
    writeln!(output)?;
    Ok(())
}
