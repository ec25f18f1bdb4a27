//! Project automation, so that a fresh machine needs nothing installed by hand:
//!
//! - `cargo xtask test [ARGS]`: installs what the tests need (the wasm32 target, Debian's
//!   `chromium` and `chromium-driver`), checks formatting and lints, builds the core for wasm32,
//!   then runs `cargo test --workspace [ARGS]`.
//! - `cargo xtask run [ARGS]`: builds everything in release mode and starts the application
//!   (`crossinstruct serve [ARGS]`).

use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};

const WASM_TARGET: &str = "wasm32-unknown-unknown";

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = match args.first().map(String::as_str) {
        Some("test") => test(&args[1..]),
        Some("run") => run(&args[1..]),
        Some("setup") => setup(),
        _ => {
            eprintln!(
                "usage: cargo xtask <command>\n\n  test [ARGS]  set up, lint, then run every test (ARGS go to cargo test)\n  run [ARGS]   build and start the application (ARGS go to `crossinstruct serve`)\n  setup        only install what the tests need"
            );
            Err("unknown command".into())
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("xtask: {e}");
            ExitCode::FAILURE
        }
    }
}

type Result<T = ()> = std::result::Result<T, String>;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_default()
}

fn cargo() -> Command {
    let mut cmd = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()));
    cmd.current_dir(root());
    cmd
}

fn step(title: &str, cmd: &mut Command) -> Result {
    eprintln!("\n==> {title}");
    let status = cmd
        .status()
        .map_err(|e| format!("{title}: could not start: {e}"))?;
    if status.success() {
        Ok(())
    } else {
        Err(format!("{title} failed ({status})"))
    }
}

fn output_of(cmd: &mut Command) -> Option<String> {
    let out = cmd.output().ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).into_owned())
}

fn ensure_wasm_target() -> Result {
    let installed = output_of(
        Command::new("rustup")
            .args(["target", "list", "--installed"])
            .current_dir(root()),
    )
    .unwrap_or_default();
    if installed.lines().any(|l| l.trim() == WASM_TARGET) {
        return Ok(());
    }
    step(
        "rustup target add wasm32-unknown-unknown",
        Command::new("rustup")
            .args(["target", "add", WASM_TARGET])
            .current_dir(root()),
    )
}

fn ensure_chromium() -> Result {
    let have = |p: &str| Path::new(p).exists();
    if have("/usr/bin/chromium") && have("/usr/bin/chromedriver") {
        return Ok(());
    }
    let is_root = output_of(Command::new("id").arg("-u")).is_some_and(|s| s.trim() == "0");
    let apt = |args: &[&str]| {
        let mut cmd = if is_root {
            Command::new("apt-get")
        } else {
            Command::new("sudo")
        };
        if !is_root {
            cmd.arg("apt-get");
        }
        cmd.args(args).env("DEBIAN_FRONTEND", "noninteractive");
        cmd
    };
    step("apt-get update", &mut apt(&["update", "-qq"]))?;
    step(
        "apt-get install chromium chromium-driver",
        &mut apt(&[
            "install",
            "-y",
            "-qq",
            "--no-install-recommends",
            "chromium",
            "chromium-driver",
        ]),
    )
}

fn setup() -> Result {
    ensure_wasm_target()?;
    ensure_chromium()
}

fn test(extra: &[String]) -> Result {
    setup()?;
    step(
        "cargo fmt --check",
        cargo().args(["fmt", "--all", "--", "--check"]),
    )?;
    step(
        "cargo clippy",
        cargo().args([
            "clippy",
            "--workspace",
            "--all-targets",
            "--",
            "-D",
            "warnings",
        ]),
    )?;
    step(
        "core builds for wasm32",
        cargo().args(["build", "-p", "crossinstruct-core", "--target", WASM_TARGET]),
    )?;
    step(
        "cargo test --workspace",
        cargo().args(["test", "--workspace"]).args(extra),
    )
}

fn run(extra: &[String]) -> Result {
    ensure_wasm_target()?;
    step(
        "crossinstruct serve",
        cargo()
            .args(["run", "--release", "-p", "crossinstruct", "--", "serve"])
            .args(extra),
    )
}
