//! The sidecar's Python environment: a virtual environment with the pinned packages of
//! `sim/requirements.txt`, made on first use, remade when the pins change.
//!
//! The sidecar script and the pins are compiled into the binary and written into the environment,
//! so an installed `crossinstruct` needs no checkout to run a simulation.

use std::fs::{self, File};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// `sim/sidecar.py`, as compiled in.
pub const SIDECAR_SCRIPT: &str = include_str!("../../../sim/sidecar.py");
/// `sim/requirements.txt`, as compiled in.
pub const REQUIREMENTS: &str = include_str!("../../../sim/requirements.txt");

const STAMP: &str = ".crossinstruct-requirements";

#[derive(Debug, thiserror::Error)]
pub enum VenvError {
    #[error("{what} in {dir}: {source}")]
    Io {
        what: &'static str,
        dir: PathBuf,
        source: std::io::Error,
    },
    #[error(
        "could not create the simulator's Python environment with `{python} -m venv {dir}` ({detail}); \
         install Python 3.11 or newer with its venv module (Debian: apt-get install python3-venv), \
         or point CROSSINSTRUCT_SIM_PYTHON at such a Python"
    )]
    NoVenv {
        python: String,
        dir: PathBuf,
        detail: String,
    },
    #[error(
        "could not install the simulator's packages (sim/requirements.txt) into {dir}: {detail}; \
         PyPI must be reachable once"
    )]
    Pip { dir: PathBuf, detail: String },
}

/// A ready environment: the interpreter and the sidecar script to give it.
#[derive(Debug, Clone)]
pub struct SimEnvironment {
    pub python: PathBuf,
    pub script: PathBuf,
}

/// `$CROSSINSTRUCT_SIM_VENV`, else `~/.cache/crossinstruct-sim-venv`.
pub fn default_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("CROSSINSTRUCT_SIM_VENV").filter(|d| !d.is_empty()) {
        return PathBuf::from(dir);
    }
    let home = std::env::var_os("HOME").map_or_else(|| PathBuf::from("."), PathBuf::from);
    home.join(".cache").join("crossinstruct-sim-venv")
}

/// Makes sure the environment in `dir` exists with the compiled-in pins and script. `progress`
/// hears about the slow steps (creating the environment, installing packages: a minute or two the
/// first time). Concurrent callers, in this process or another, wait for each other.
pub fn ensure(dir: &Path, progress: impl FnMut(&str)) -> Result<SimEnvironment, VenvError> {
    let base = std::env::var("CROSSINSTRUCT_SIM_PYTHON").unwrap_or_else(|_| "python3".into());
    ensure_with(dir, &base, progress)
}

/// [`ensure`] with the Python that creates the environment named.
pub fn ensure_with(
    dir: &Path,
    base: &str,
    mut progress: impl FnMut(&str),
) -> Result<SimEnvironment, VenvError> {
    let io = |what: &'static str| {
        let dir = dir.to_path_buf();
        move |source| VenvError::Io { what, dir, source }
    };
    fs::create_dir_all(dir).map_err(io("creating the environment's directory"))?;
    let lock = File::create(dir.join(".lock")).map_err(io("opening the lock file"))?;
    lock.lock().map_err(io("locking the environment"))?;

    let python = dir.join("bin").join("python");
    if !python.exists() {
        progress(&format!(
            "creating the simulator's Python environment in {}",
            dir.display()
        ));
        let failed = failure(Command::new(base).args(["-m", "venv"]).arg(dir));
        if let Some(detail) = failed {
            return Err(VenvError::NoVenv {
                python: base.to_string(),
                dir: dir.to_path_buf(),
                detail,
            });
        }
    }

    let stamp = dir.join(STAMP);
    if fs::read_to_string(&stamp).ok().as_deref() != Some(REQUIREMENTS) {
        progress("installing the simulator's packages (MuJoCo, Meta-World; once)");
        let requirements = dir.join("requirements.txt");
        fs::write(&requirements, REQUIREMENTS).map_err(io("writing requirements.txt"))?;
        let pip = [
            "-m",
            "pip",
            "install",
            "--disable-pip-version-check",
            "-q",
            "-r",
        ];
        let failed = failure(Command::new(&python).args(pip).arg(&requirements));
        if let Some(detail) = failed {
            return Err(VenvError::Pip {
                dir: dir.to_path_buf(),
                detail,
            });
        }
        fs::write(&stamp, REQUIREMENTS).map_err(io("writing the install stamp"))?;
    }

    let script_dir = dir.join("crossinstruct");
    let script = script_dir.join("sidecar.py");
    if fs::read_to_string(&script).ok().as_deref() != Some(SIDECAR_SCRIPT) {
        fs::create_dir_all(&script_dir).map_err(io("creating the script directory"))?;
        // Written aside and renamed, so a sidecar starting meanwhile never reads half a script.
        let partial = script_dir.join("sidecar.py.partial");
        fs::write(&partial, SIDECAR_SCRIPT).map_err(io("writing the sidecar script"))?;
        fs::rename(&partial, &script).map_err(io("installing the sidecar script"))?;
    }
    Ok(SimEnvironment { python, script })
}

/// Runs `command` to the end; `None` when it succeeded, else what went wrong (the end of its
/// stderr, or why it could not start).
fn failure(command: &mut Command) -> Option<String> {
    match command.stdin(Stdio::null()).output() {
        Ok(o) if o.status.success() => None,
        Ok(o) => Some(tail(&String::from_utf8_lossy(&o.stderr), 600)),
        Err(e) => Some(e.to_string()),
    }
}

/// The last `max` bytes of `text` (at a character boundary), for error messages.
pub(crate) fn tail(text: &str, max: usize) -> String {
    let text = text.trim();
    if text.len() <= max {
        return text.to_string();
    }
    let mut start = text.len() - max;
    while !text.is_char_boundary(start) {
        start += 1;
    }
    format!("…{}", &text[start..])
}
