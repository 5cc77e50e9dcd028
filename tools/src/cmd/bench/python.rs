//! The Python interpreter that runs the benchmarks' baselines (PyTorch for `bench lstm`, PyPI
//! `aedat` for `bench formats`): `--python PATH` or `EVCATCH_PYTHON`, else `python3`. One with
//! `tools/py/requirements.txt` installed reproduces every ratio of the README.

use std::path::PathBuf;

/// The environment variable naming the interpreter (the `--python` flag overrides it).
pub const PYTHON_ENV: &str = "EVCATCH_PYTHON";

/// How to get the baselines, appended to every "baseline skipped" line.
pub const INSTALL_HINT: &str = "python3 -m venv .venv-bench && .venv-bench/bin/pip install -r \
                                tools/py/requirements.txt, then --python .venv-bench/bin/python \
                                or EVCATCH_PYTHON";

/// `--python`: the interpreter of the Python baselines.
#[derive(clap::Args, Clone, Debug)]
pub struct PythonArg {
    /// Python interpreter for the baselines (PyTorch, PyPI aedat), e.g. a venv with
    /// tools/py/requirements.txt installed.
    #[arg(long = "python", env = PYTHON_ENV, default_value = "python3", value_name = "PATH")]
    pub path: PathBuf,
}

impl Default for PythonArg {
    /// `EVCATCH_PYTHON` when set and not empty, else `python3` (what clap would give).
    fn default() -> Self {
        PythonArg {
            path: std::env::var_os(PYTHON_ENV)
                .filter(|v| !v.is_empty())
                .map_or_else(|| PathBuf::from("python3"), PathBuf::from),
        }
    }
}

impl PythonArg {
    /// A command running this interpreter.
    pub fn command(&self) -> std::process::Command {
        std::process::Command::new(&self.path)
    }

    /// The interpreter as given, for messages.
    pub fn name(&self) -> String {
        self.path.display().to_string()
    }

    /// Why a baseline script could not run, in one line: the last line of its stderr (the
    /// exception, e.g. `ModuleNotFoundError: No module named 'aedat'`) or why the
    /// interpreter did not start.
    pub fn failure(&self, out: &std::io::Result<std::process::Output>) -> String {
        match out {
            Err(e) => format!("{} could not be started: {e}", self.name()),
            Ok(o) => {
                let err = String::from_utf8_lossy(&o.stderr);
                let last = err
                    .lines()
                    .rev()
                    .find(|l| !l.trim().is_empty())
                    .unwrap_or("")
                    .trim();
                if last.is_empty() {
                    format!("{} exited with {}", self.name(), o.status)
                } else {
                    format!("{}: {last}", self.name())
                }
            }
        }
    }
}
