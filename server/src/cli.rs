//! Command-line interface: `crossinstruct <subcommand>`.

use std::io::{Read, Write};

use anyhow::Context;
use clap::{Parser, Subcommand};
use crossinstruct_core::lift_request::LiftRequest;

use crate::config::ServeArgs;

#[derive(Debug, Parser)]
#[command(
    name = "crossinstruct",
    version,
    about = "Sketched instructions to robot motion"
)]
#[command(args_conflicts_with_subcommands = true)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Option<Command>,
    /// With no subcommand, `crossinstruct` serves (these are `serve`'s flags).
    #[command(flatten)]
    pub serve: ServeArgs,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Serve the web UI and the REST API (the default).
    Serve(ServeArgs),
    /// Lift per-view pixel tracks to 3D Gaussians: JSON request on stdin, JSON result on stdout.
    Lift,
}

pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        None => serve(cli.serve),
        Some(Command::Serve(args)) => serve(args),
        Some(Command::Lift) => lift(std::io::stdin().lock(), std::io::stdout().lock()),
    }
}

/// `crossinstruct serve`: runs until SIGINT or SIGTERM.
pub fn serve(args: ServeArgs) -> anyhow::Result<()> {
    crate::telemetry::init();
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .thread_name("http")
        .build()
        .context("starting the async runtime")?;
    runtime.block_on(async {
        let app = crate::startup::Application::build(args).await?;
        app.run_until_stopped().await
    })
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
