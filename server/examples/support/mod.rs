//! What the benchmark examples share: their arguments, the release binary they start, the
//! Meta-World fixtures they plan on, and the server's memory as `/proc` reports it.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

pub fn arg(name: &str, default: u64) -> u64 {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

pub fn binary() -> PathBuf {
    if let Some(p) = std::env::var_os("CROSSINSTRUCT_BIN") {
        return PathBuf::from(p);
    }
    // target/<profile>/examples/<example> → target/<profile>/crossinstruct
    let exe = std::env::current_exe().expect("current exe");
    let bin = exe
        .parent()
        .and_then(Path::parent)
        .map(|d| d.join("crossinstruct"))
        .expect("target dir");
    if !bin.is_file() {
        eprintln!(
            "{} is missing: run `cargo build --release -p crossinstruct` first",
            bin.display()
        );
        std::process::exit(2);
    }
    bin
}

pub fn fixtures() -> PathBuf {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    for c in [
        manifest.join("../../shared/fixtures/metaworld"),
        manifest.join("../shared/fixtures/metaworld"),
    ] {
        if c.join("MANIFEST.json").is_file() {
            return c;
        }
    }
    eprintln!(
        "the Meta-World fixtures (shared/fixtures/metaworld beside the repository) are missing"
    );
    std::process::exit(2);
}

/// (VmRSS, VmHWM) in KiB.
pub fn memory(pid: u32) -> (u64, u64) {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    let field = |name: &str| {
        status
            .lines()
            .find(|l| l.starts_with(name))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|v| v.parse().ok())
            .unwrap_or(0)
    };
    (field("VmRSS:"), field("VmHWM:"))
}

pub fn percentile(sorted: &[Duration], p: f64) -> Duration {
    if sorted.is_empty() {
        return Duration::ZERO;
    }
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

/// Starts the release server on a free loopback port with `args` after `serve`, its data in
/// `data_dir`; returns the process and its base URL once it says where it listens.
pub fn start_server(args: &[&str], data_dir: &Path) -> (Child, String) {
    let mut child = Command::new(binary())
        .arg("serve")
        .args(["--addr", "127.0.0.1:0", "--data-dir"])
        .arg(data_dir)
        .args(args)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("start the server");
    let mut lines = BufReader::new(child.stdout.take().expect("stdout")).lines();
    let base = loop {
        match lines.next() {
            Some(Ok(l)) => {
                if let Some(u) = l.strip_prefix("listening on ") {
                    break u.trim().to_string();
                }
            }
            _ => panic!("the server did not start"),
        }
    };
    std::thread::spawn(move || for _ in lines {});
    #[allow(deprecated)]
    let _ = rustls::crypto::ring::default_provider().install_default();
    (child, base)
}
