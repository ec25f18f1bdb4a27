//! The client of the simulator sidecar (`sim/sidecar.py`, protocol in `sim/PROTOCOL.md`): spawns
//! it, speaks one JSON line per request and answer, and keeps every call bounded in time.
//!
//! A sidecar that misbehaves — does not answer in time, exits, or writes anything that is not an
//! answer line — is killed at once and every later call fails with the same message, so a job that
//! uses it fails with a clear error instead of hanging. A request the sidecar refuses (`ok: false`,
//! e.g. an unknown task) is an ordinary error; the sidecar stays up.

use std::collections::VecDeque;
use std::ffi::OsString;
use std::io::{BufRead, BufReader, Read, Write};
use std::path::PathBuf;
use std::process::{Child, ChildStdin, Command, ExitStatus, Stdio};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::venv::{SimEnvironment, tail};

/// The protocol version this client speaks (`hello` answers it).
pub const PROTOCOL: u32 = 1;

/// How long each kind of call may take before the sidecar is declared hung.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    /// Start-up and `hello` (imports MuJoCo and Meta-World: a few seconds).
    pub start: Duration,
    /// `reset`, including the first construction of a task's environment and its renders.
    pub reset: Duration,
    /// `step`.
    pub step: Duration,
    /// The longest answer line accepted (renders are base64 PNGs inside it).
    pub max_line_bytes: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            start: Duration::from_secs(120),
            reset: Duration::from_secs(120),
            step: Duration::from_secs(10),
            max_line_bytes: 64 << 20,
        }
    }
}

/// The tasks of Meta-World 3.1.1 (the pinned version), sorted: the server checks a requested
/// task against this list before it starts a simulator; the Meta-World test checks the list
/// against what the sidecar says it has.
pub const META_WORLD_TASKS: [&str; 50] = [
    "assembly-v3",
    "basketball-v3",
    "bin-picking-v3",
    "box-close-v3",
    "button-press-topdown-v3",
    "button-press-topdown-wall-v3",
    "button-press-v3",
    "button-press-wall-v3",
    "coffee-button-v3",
    "coffee-pull-v3",
    "coffee-push-v3",
    "dial-turn-v3",
    "disassemble-v3",
    "door-close-v3",
    "door-lock-v3",
    "door-open-v3",
    "door-unlock-v3",
    "drawer-close-v3",
    "drawer-open-v3",
    "faucet-close-v3",
    "faucet-open-v3",
    "hammer-v3",
    "hand-insert-v3",
    "handle-press-side-v3",
    "handle-press-v3",
    "handle-pull-side-v3",
    "handle-pull-v3",
    "lever-pull-v3",
    "peg-insert-side-v3",
    "peg-unplug-side-v3",
    "pick-out-of-hole-v3",
    "pick-place-v3",
    "pick-place-wall-v3",
    "plate-slide-back-side-v3",
    "plate-slide-back-v3",
    "plate-slide-side-v3",
    "plate-slide-v3",
    "push-back-v3",
    "push-v3",
    "push-wall-v3",
    "reach-v3",
    "reach-wall-v3",
    "shelf-place-v3",
    "soccer-v3",
    "stick-pull-v3",
    "stick-push-v3",
    "sweep-into-v3",
    "sweep-v3",
    "window-close-v3",
    "window-open-v3",
];

/// The program to run as the sidecar.
#[derive(Debug, Clone)]
pub struct SidecarCommand {
    pub program: PathBuf,
    pub args: Vec<OsString>,
    pub envs: Vec<(OsString, OsString)>,
}

impl SidecarCommand {
    /// The real sidecar in a prepared environment ([`crate::venv::ensure`]).
    pub fn meta_world(env: &SimEnvironment) -> Self {
        SidecarCommand {
            program: env.python.clone(),
            args: vec!["-u".into(), env.script.clone().into_os_string()],
            envs: vec![
                // MuJoCo renders off-screen through EGL (Mesa's llvmpipe on a machine without GPU).
                (
                    "MUJOCO_GL".into(),
                    std::env::var_os("MUJOCO_GL").unwrap_or_else(|| "egl".into()),
                ),
                ("PYTHONDONTWRITEBYTECODE".into(), "1".into()),
            ],
        }
    }

    /// Any program speaking the protocol (tests use scripted fakes).
    pub fn new(program: impl Into<PathBuf>) -> Self {
        SidecarCommand {
            program: program.into(),
            args: Vec::new(),
            envs: Vec::new(),
        }
    }

    pub fn arg(mut self, arg: impl Into<OsString>) -> Self {
        self.args.push(arg.into());
        self
    }
}

#[derive(Debug, thiserror::Error)]
pub enum SidecarError {
    #[error("could not start the simulator `{program}`: {source}")]
    Spawn {
        program: String,
        source: std::io::Error,
    },
    #[error(
        "the simulator did not answer `{op}` within {} s and was stopped{}",
        .after.as_secs_f64(), last_output(.stderr)
    )]
    Timeout {
        op: &'static str,
        after: Duration,
        stderr: String,
    },
    #[error("the simulator exited ({status}) while answering `{op}`{}", last_output(.stderr))]
    Crashed {
        op: &'static str,
        status: String,
        stderr: String,
    },
    #[error(
        "the simulator answered `{op}` with a line that is not the protocol's ({reason}): `{line}`; it was stopped"
    )]
    Garbage {
        op: &'static str,
        reason: String,
        line: String,
    },
    #[error("the simulator refused `{op}`: {message}")]
    Refused { op: &'static str, message: String },
    #[error("the simulator speaks protocol {found}, this program speaks {PROTOCOL}")]
    Version { found: u32 },
    #[error("the simulator is stopped after an earlier failure: {0}")]
    Stopped(String),
}

impl SidecarError {
    /// Whether the sidecar is still usable after this error (only a refused request leaves it so).
    pub fn is_fatal(&self) -> bool {
        !matches!(self, SidecarError::Refused { .. })
    }
}

fn last_output(stderr: &str) -> String {
    if stderr.trim().is_empty() {
        String::new()
    } else {
        format!("; its last output: {}", tail(stderr, 600))
    }
}

#[derive(Debug, Serialize)]
#[serde(tag = "op", rename_all = "snake_case")]
enum Request<'a> {
    Hello,
    Reset {
        task: &'a str,
        seed: u64,
        cameras: &'a [String],
        size: u32,
    },
    Step {
        action: [f64; 4],
    },
    Close,
}

/// `hello`'s answer.
#[derive(Debug, Clone, Deserialize)]
pub struct Hello {
    pub protocol: u32,
    /// Package versions (metaworld, mujoco, gymnasium).
    #[serde(default)]
    pub engine: std::collections::BTreeMap<String, Option<String>>,
    pub tasks: Vec<String>,
}

/// What the simulator observes after a reset or a step.
#[derive(Debug, Clone, Deserialize, PartialEq)]
pub struct Observation {
    /// Meta-World's observation (39 numbers in v3: hand xyz, gripper opening, two objects' position
    /// and quaternion, the previous frame's 18, the goal).
    pub vector: Vec<f64>,
    /// The tool centre point between the fingers, world frame (m).
    pub tcp: [f64; 3],
    /// The task's goal position, world frame (m).
    pub goal: [f64; 3],
}

/// One calibrated render.
#[derive(Debug, Clone, Deserialize)]
pub struct RenderedView {
    pub camera: String,
    /// Calibration JSON of DESIGN §3 (`opencv` convention).
    pub calibration: crossinstruct_core::camera::CameraCalibration,
    /// The image as PNG bytes.
    #[serde(rename = "png", deserialize_with = "base64_bytes")]
    pub png: Vec<u8>,
}

/// `reset`'s answer.
#[derive(Debug, Clone, Deserialize)]
pub struct ResetAnswer {
    pub observation: Observation,
    #[serde(default)]
    pub views: Vec<RenderedView>,
    /// The reachable box of the tool centre point, world frame (m).
    pub workspace: crossinstruct_core::domain::Workspace,
    pub max_steps: u32,
}

/// `step`'s answer.
#[derive(Debug, Clone, Deserialize)]
pub struct StepAnswer {
    pub observation: Observation,
    pub reward: f64,
    pub success: bool,
    pub truncated: bool,
}

fn base64_bytes<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Vec<u8>, D::Error> {
    use base64::Engine as _;
    let text = String::deserialize(d)?;
    base64::engine::general_purpose::STANDARD
        .decode(text)
        .map_err(serde::de::Error::custom)
}

enum LineEvent {
    Line(String),
    TooLong,
    Eof,
}

/// A running sidecar. Dropping it kills the process.
pub struct Sidecar {
    child: Child,
    stdin: Option<ChildStdin>,
    lines: Receiver<LineEvent>,
    stderr: Arc<Mutex<VecDeque<u8>>>,
    limits: Limits,
    stopped: Option<String>,
}

const STDERR_TAIL: usize = 8 << 10;

impl Sidecar {
    /// Starts the sidecar and checks that it speaks this protocol.
    pub fn spawn(
        command: &SidecarCommand,
        limits: Limits,
    ) -> Result<(Sidecar, Hello), SidecarError> {
        let mut child = Command::new(&command.program)
            .args(&command.args)
            .envs(command.envs.iter().map(|(k, v)| (k, v)))
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|source| SidecarError::Spawn {
                program: command.program.display().to_string(),
                source,
            })?;
        let stdout = child.stdout.take();
        let stderr_pipe = child.stderr.take();
        let (tx, lines) = mpsc::channel();
        if let Some(stdout) = stdout {
            let max = limits.max_line_bytes;
            std::thread::Builder::new()
                .name("sidecar-stdout".into())
                .spawn(move || read_lines(stdout, max, tx))
                .map_err(|source| SidecarError::Spawn {
                    program: command.program.display().to_string(),
                    source,
                })?;
        }
        let stderr = Arc::new(Mutex::new(VecDeque::new()));
        if let Some(mut pipe) = stderr_pipe {
            let keep = Arc::clone(&stderr);
            // Without a reader the pipe would fill and block a chatty sidecar.
            let _ = std::thread::Builder::new()
                .name("sidecar-stderr".into())
                .spawn(move || {
                    let mut buf = [0u8; 4096];
                    while let Ok(n) = pipe.read(&mut buf) {
                        if n == 0 {
                            break;
                        }
                        if let Ok(mut tail) = keep.lock() {
                            tail.extend(&buf[..n]);
                            let excess = tail.len().saturating_sub(STDERR_TAIL);
                            tail.drain(..excess);
                        }
                    }
                });
        }
        let mut sidecar = Sidecar {
            stdin: child.stdin.take(),
            child,
            lines,
            stderr,
            limits,
            stopped: None,
        };
        let hello: Hello = sidecar.call("hello", &Request::Hello, limits.start)?;
        if hello.protocol != PROTOCOL {
            let error = SidecarError::Version {
                found: hello.protocol,
            };
            sidecar.stop(error.to_string());
            return Err(error);
        }
        Ok((sidecar, hello))
    }

    /// Starts a new episode of `task` in the layout `seed`, with renders of `cameras` (square,
    /// `size` pixels; none when empty).
    pub fn reset(
        &mut self,
        task: &str,
        seed: u64,
        cameras: &[String],
        size: u32,
    ) -> Result<ResetAnswer, SidecarError> {
        let limit = self.limits.reset;
        self.call(
            "reset",
            &Request::Reset {
                task,
                seed,
                cameras,
                size,
            },
            limit,
        )
    }

    /// One control step: `[dx, dy, dz, grip]`, each in [-1, 1] (Meta-World's action space).
    pub fn step(&mut self, action: [f64; 4]) -> Result<StepAnswer, SidecarError> {
        let limit = self.limits.step;
        self.call("step", &Request::Step { action }, limit)
    }

    /// Asks the sidecar to exit, and makes sure it has.
    pub fn close(mut self) -> Result<(), SidecarError> {
        if self.stopped.is_none() {
            let limit = self.limits.step;
            let _: serde::de::IgnoredAny = self.call("close", &Request::Close, limit)?;
        }
        Ok(())
    }

    fn call<T: DeserializeOwned>(
        &mut self,
        op: &'static str,
        request: &Request<'_>,
        limit: Duration,
    ) -> Result<T, SidecarError> {
        if let Some(reason) = &self.stopped {
            return Err(SidecarError::Stopped(reason.clone()));
        }
        // Serialising our own request type cannot fail; a write error means the sidecar is gone,
        // which the read below reports with its exit status.
        let mut line = serde_json::to_string(request).unwrap_or_default();
        line.push('\n');
        if let Some(stdin) = self.stdin.as_mut() {
            let _ = stdin
                .write_all(line.as_bytes())
                .and_then(|()| stdin.flush());
        }
        let event = self.lines.recv_timeout(limit);
        let line = match event {
            Ok(LineEvent::Line(line)) => line,
            Ok(LineEvent::TooLong) => {
                return Err(self.fail(SidecarError::Garbage {
                    op,
                    reason: format!("longer than {} bytes", self.limits.max_line_bytes),
                    line: String::new(),
                }));
            }
            Ok(LineEvent::Eof) | Err(RecvTimeoutError::Disconnected) => {
                let status = self.wait_briefly();
                let stderr = self.stderr_text();
                return Err(self.fail(SidecarError::Crashed { op, status, stderr }));
            }
            Err(RecvTimeoutError::Timeout) => {
                let _ = self.child.kill();
                let _ = self.child.wait();
                let stderr = self.stderr_text();
                return Err(self.fail(SidecarError::Timeout {
                    op,
                    after: limit,
                    stderr,
                }));
            }
        };
        let garbage = |reason: String| SidecarError::Garbage {
            op,
            reason,
            line: tail(&line, 200),
        };
        let value: serde_json::Value = match serde_json::from_str(&line) {
            Ok(v) => v,
            Err(e) => return Err(self.fail(garbage(format!("not JSON: {e}")))),
        };
        match value.get("ok").and_then(serde_json::Value::as_bool) {
            Some(true) => {}
            Some(false) => {
                let message = value
                    .get("error")
                    .and_then(serde_json::Value::as_str)
                    .unwrap_or("no reason given")
                    .to_string();
                return Err(SidecarError::Refused { op, message });
            }
            None => return Err(self.fail(garbage("no boolean \"ok\"".into()))),
        }
        match serde_json::from_value(value) {
            Ok(answer) => Ok(answer),
            Err(e) => Err(self.fail(garbage(format!("not a `{op}` answer: {e}")))),
        }
    }

    /// Marks the sidecar unusable and kills it; returns the error for the caller to pass on.
    fn fail(&mut self, error: SidecarError) -> SidecarError {
        self.stop(error.to_string());
        error
    }

    fn stop(&mut self, reason: String) {
        self.stopped = Some(reason);
        self.stdin = None;
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// The exit status of a sidecar whose output ended (it may take a moment to be reaped).
    fn wait_briefly(&mut self) -> String {
        for _ in 0..50 {
            if let Ok(Some(status)) = self.child.try_wait() {
                return describe(status);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        "closed its output".into()
    }

    fn stderr_text(&self) -> String {
        // The stderr reader may still be draining the last words of a dying process.
        std::thread::sleep(Duration::from_millis(50));
        self.stderr
            .lock()
            .map(|tail| {
                let bytes: Vec<u8> = tail.iter().copied().collect();
                String::from_utf8_lossy(&bytes).into_owned()
            })
            .unwrap_or_default()
    }
}

fn describe(status: ExitStatus) -> String {
    match status.code() {
        Some(code) => format!("exit status {code}"),
        None => {
            #[cfg(unix)]
            {
                use std::os::unix::process::ExitStatusExt;
                if let Some(signal) = status.signal() {
                    return format!("killed by signal {signal}");
                }
            }
            status.to_string()
        }
    }
}

impl Drop for Sidecar {
    fn drop(&mut self) {
        if self.stopped.is_none() {
            self.stop("dropped".into());
        }
    }
}

/// Reads `\n`-terminated lines, refusing one longer than `max` bytes (the rest of the stream is
/// then out of step and is not read).
fn read_lines(stdout: impl Read, max: usize, tx: mpsc::Sender<LineEvent>) {
    let mut reader = BufReader::with_capacity(1 << 16, stdout);
    let mut line = Vec::new();
    loop {
        let buf = match reader.fill_buf() {
            Ok([]) | Err(_) => {
                let _ = tx.send(LineEvent::Eof);
                return;
            }
            Ok(buf) => buf,
        };
        let (chunk, end) = match buf.iter().position(|&b| b == b'\n') {
            Some(i) => (&buf[..i], Some(i + 1)),
            None => (buf, None),
        };
        if line.len() + chunk.len() > max {
            let _ = tx.send(LineEvent::TooLong);
            return;
        }
        line.extend_from_slice(chunk);
        let used = end.unwrap_or(buf.len());
        reader.consume(used);
        if end.is_some() {
            let text = String::from_utf8_lossy(&line).into_owned();
            line.clear();
            if tx.send(LineEvent::Line(text)).is_err() {
                return;
            }
        }
    }
}
