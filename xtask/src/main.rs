//! Project automation, so that a fresh machine needs nothing installed by hand:
//!
//! - `cargo xtask test [ARGS]`: installs what the tests need (the wasm32 target, Debian's
//!   `chromium` and `chromium-driver`, Python with NumPy, PyYAML and jsonschema, the EGL libraries
//!   and venv module the simulator sidecar needs), checks formatting and lints, builds the core for wasm32,
//!   then runs `cargo test --workspace [ARGS]`.
//! - `cargo xtask run [ARGS]`: builds the WASM bundle and everything else in release mode and
//!   starts the application (`crossinstruct serve [ARGS]`).
//! - `cargo xtask bundle`: only (re)builds the browser bundle in `static/pkg/`. `test` and `run`
//!   do this first; it is skipped when the bundle is newer than every source it is built from.

use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};

const WASM_TARGET: &str = "wasm32-unknown-unknown";

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = match args.first().map(String::as_str) {
        Some("test") => test(&args[1..]),
        Some("run") => run(&args[1..]),
        Some("setup") => setup(),
        Some("bundle") => ensure_wasm_target().and_then(|()| bundle()),
        _ => {
            eprintln!(
                "usage: cargo xtask <command>\n\n  test [ARGS]  set up, lint, then run every test (ARGS go to cargo test)\n  run [ARGS]   build and start the application (ARGS go to `crossinstruct serve`)\n  setup        only install what the tests need\n  bundle       only build the browser bundle (static/pkg/)"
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

/// The checkout being worked on. `cargo run` (which `cargo xtask` is) sets CARGO_MANIFEST_DIR
/// for the process; it is read at run time because the compiled-in value names whichever
/// checkout built this binary, and checkouts sharing a CARGO_TARGET_DIR (as CI's persistent
/// cache does) reuse one build.
fn root() -> PathBuf {
    let manifest_dir = std::env::var_os("CARGO_MANIFEST_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")));
    manifest_dir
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

/// Installs Debian packages with apt-get (through sudo when not root).
fn apt_install(packages: &[&str]) -> Result {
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
    let mut args = vec!["install", "-y", "-qq", "--no-install-recommends"];
    args.extend_from_slice(packages);
    step(
        &format!("apt-get install {}", packages.join(" ")),
        &mut apt(&args),
    )
}

fn ensure_chromium() -> Result {
    let have = |p: &str| Path::new(p).exists();
    if have("/usr/bin/chromium") && have("/usr/bin/chromedriver") {
        return Ok(());
    }
    apt_install(&["chromium", "chromium-driver"])
}

/// The export tests read files with independent readers: Debian's Python with NumPy, PyYAML and
/// jsonschema (`/usr/bin/python3`, not whatever `python3` is first on the PATH).
fn ensure_python_readers() -> Result {
    let ready = Command::new("/usr/bin/python3")
        .args(["-c", "import numpy, yaml, jsonschema"])
        .stderr(std::process::Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if ready {
        return Ok(());
    }
    apt_install(&[
        "python3",
        "python3-numpy",
        "python3-yaml",
        "python3-jsonschema",
    ])
}

/// The simulator sidecar (`sim/`) renders with MuJoCo through EGL on Mesa's software
/// rasteriser, and its Python environment is made with the venv module. (The environment itself
/// is made on first use by `crossinstruct_refine::venv`, so the product and the tests share it.)
fn ensure_simulator_libraries() -> Result {
    const PACKAGES: [&str; 5] = [
        "python3-venv",
        "libegl1",
        "libegl-mesa0",
        "libgl1-mesa-dri",
        "libgles2",
    ];
    let installed = |package: &str| {
        output_of(Command::new("dpkg-query").args(["-W", "-f=${Status}", package]))
            .is_some_and(|status| status.trim() == "install ok installed")
    };
    let missing: Vec<&str> = PACKAGES.into_iter().filter(|p| !installed(p)).collect();
    if missing.is_empty() {
        return Ok(());
    }
    apt_install(&missing)
}

fn setup() -> Result {
    ensure_wasm_target()?;
    ensure_chromium()?;
    ensure_python_readers()?;
    ensure_simulator_libraries()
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
        "cargo clippy (frontend, wasm32)",
        cargo().args([
            "clippy",
            "-p",
            "crossinstruct-frontend",
            "--target",
            WASM_TARGET,
            "--",
            "-D",
            "warnings",
        ]),
    )?;
    step(
        "core builds for wasm32",
        cargo().args(["build", "-p", "crossinstruct-core", "--target", WASM_TARGET]),
    )?;
    bundle()?;
    step(
        "cargo test --workspace",
        cargo().args(["test", "--workspace"]).args(extra),
    )
}

fn run(extra: &[String]) -> Result {
    ensure_wasm_target()?;
    bundle()?;
    step(
        "crossinstruct serve",
        cargo()
            .args(["run", "--release", "-p", "crossinstruct", "--", "serve"])
            .args(extra)
            // The bundle just built, in this checkout (see `root`); an explicit
            // CROSSINSTRUCT_STATIC_DIR or --static-dir still wins.
            .env(
                "CROSSINSTRUCT_STATIC_DIR",
                std::env::var_os("CROSSINSTRUCT_STATIC_DIR")
                    .unwrap_or_else(|| root().join("static").into_os_string()),
            ),
    )
}

/// Where cargo puts build output: `CARGO_TARGET_DIR` when set (CI sets one), else `<root>/target`.
fn target_dir() -> PathBuf {
    match std::env::var_os("CARGO_TARGET_DIR") {
        Some(dir) if !dir.is_empty() => {
            let dir = PathBuf::from(dir);
            if dir.is_absolute() {
                dir
            } else {
                root().join(dir)
            }
        }
        _ => root().join("target"),
    }
}

/// The newest modification time of any file under `path` (or of `path` itself).
fn newest_mtime(path: &Path) -> Option<std::time::SystemTime> {
    let meta = std::fs::metadata(path).ok()?;
    if meta.is_file() {
        return meta.modified().ok();
    }
    std::fs::read_dir(path)
        .ok()?
        .filter_map(|entry| entry.ok())
        .filter_map(|entry| newest_mtime(&entry.path()))
        .max()
}

/// Builds `crossinstruct-frontend` for wasm32 (release) and runs wasm-bindgen on it, writing the
/// ES module bundle the UI loads to `static/pkg/`. No wasm-opt: Debian's binaryen miscompiles.
fn bundle() -> Result {
    let root = root();
    let out_dir = root.join("static").join("pkg");
    let bundle_wasm = out_dir.join("crossinstruct_frontend_bg.wasm");
    let sources = [
        root.join("frontend"),
        root.join("core").join("src"),
        root.join("core").join("Cargo.toml"),
        root.join("Cargo.lock"),
    ];
    let newest_source = sources.iter().filter_map(|p| newest_mtime(p)).max();
    if let (Some(built), Some(source)) = (newest_mtime(&bundle_wasm), newest_source)
        && out_dir.join("crossinstruct_frontend.js").exists()
        && built > source
    {
        eprintln!("\n==> browser bundle is up to date ({})", out_dir.display());
        return Ok(());
    }
    step(
        "build crossinstruct-frontend for wasm32",
        cargo().args([
            "build",
            "-p",
            "crossinstruct-frontend",
            "--lib",
            "--release",
            "--target",
            WASM_TARGET,
            // Size matters more than speed for a download, except in our own crate: its stroke
            // rasteriser repaints 2,000 strokes per frame. These apply to this build only (the
            // wasm32 artifacts live apart from the native ones, so nothing else rebuilds).
            "--config",
            "profile.release.opt-level=\"s\"",
            "--config",
            "profile.release.package.crossinstruct-frontend.opt-level=3",
            "--config",
            "profile.release.lto=true",
            "--config",
            "profile.release.codegen-units=1",
            "--config",
            "profile.release.debug=false",
            // 128-bit wasm SIMD (every current browser: Chrome 91, Firefox 89, Safari 16.4):
            // the rasteriser's per-pixel loop is written branch-free so that it vectorises.
            "--config",
            "target.wasm32-unknown-unknown.rustflags=[\"-Ctarget-feature=+simd128\"]",
        ]),
    )?;
    let input = target_dir()
        .join(WASM_TARGET)
        .join("release")
        .join("crossinstruct_frontend.wasm");
    eprintln!(
        "\n==> wasm-bindgen {} -> {}",
        input.display(),
        out_dir.display()
    );
    let mut bindgen = wasm_bindgen_cli_support::Bindgen::new();
    bindgen
        .input_path(&input)
        .web(true)
        .map_err(|e| format!("wasm-bindgen: {e}"))?
        // `init()` without arguments then finds the .wasm next to the generated .js.
        .omit_default_module_path(false)
        .typescript(false);
    bindgen
        .generate(&out_dir)
        .map_err(|e| format!("wasm-bindgen: {e:#}"))?;
    Ok(())
}
