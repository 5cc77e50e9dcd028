//! One module per CLI verb.

pub mod bench;
pub mod calibrate;
pub mod clean;
pub mod config;
pub mod config_files;
pub mod ctl;
pub mod eval;
pub mod learn;
pub mod live;
pub mod plot;
pub mod posture;
pub mod probe;
pub mod recording;
pub mod replay;
pub mod run;
pub mod schema;
pub mod service;
pub mod setup;
pub mod track;

use evcatch_runtime::{ConfigError, IpcError};
use std::process::ExitCode;

/// A verb's failure: config problems exit 2, everything else 1.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// Bad config or arguments.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// IPC failure.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// Bad usage that clap cannot see.
    #[error("{0}")]
    Usage(String),
    /// Anything else.
    #[error("{0}")]
    Other(String),
}

impl From<evcatch_runtime::ServiceError> for CliError {
    /// A service core's error keeps its kind: a config error still exits 2.
    fn from(e: evcatch_runtime::ServiceError) -> Self {
        use evcatch_runtime::ServiceError;
        match e {
            ServiceError::Config(c) => CliError::Config(c),
            ServiceError::Ipc(i) => CliError::Ipc(i),
            ServiceError::Runtime(m) => CliError::Other(m),
        }
    }
}

/// `text` with every control character escaped (`\n`, `\u{1b}`): an error that quotes a
/// damaged file's bytes stays one line and sends the terminal no escape sequences.
fn one_line(text: &str) -> String {
    let plain: String = text
        .chars()
        .map(|c| {
            if c.is_control() {
                c.escape_default().to_string()
            } else {
                c.to_string()
            }
        })
        .collect();
    compact_numbers(&plain)
}

/// Rewrites runs of digits (and a decimal point) longer than 24 characters in exponent form:
/// the many messages that quote a value with f64's `Display` spell 1e300 with 301 digits.
fn compact_numbers(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut run = String::new();
    let flush = |run: &mut String, out: &mut String| {
        out.push_str(&evcatch_runtime::limits::show(&run));
        run.clear();
    };
    for c in text.chars() {
        if c.is_ascii_digit() || (c == '.' && !run.is_empty() && !run.contains('.')) {
            run.push(c);
        } else {
            flush(&mut run, &mut out);
            out.push(c);
        }
    }
    flush(&mut run, &mut out);
    out
}

/// Prints one error line and maps it to the exit code.
pub fn report(r: Result<(), CliError>) -> ExitCode {
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("evcatch: error: {}", one_line(&e.to_string()));
            ExitCode::from(match e {
                CliError::Config(_) | CliError::Usage(_) => 2,
                _ => 1,
            })
        }
    }
}

/// Longest time a CLI option may give, s (about 31 years: an `Instant` plus it cannot overflow).
pub const MAX_SECONDS: f64 = 1e9;

/// A number of seconds from the command line: finite, 0..=`MAX_SECONDS`.
pub fn seconds_arg(what: &str, s: f64) -> Result<std::time::Duration, String> {
    if !(s.is_finite() && (0.0..=MAX_SECONDS).contains(&s)) {
        return Err(format!(
            "{what} must be a number of seconds in 0..={MAX_SECONDS:e}, got {}",
            evcatch_runtime::limits::show(s)
        ));
    }
    std::time::Duration::try_from_secs_f64(s).map_err(|e| format!("{what}: {e}"))
}

/// Most worker threads any `--threads` may ask for.
pub const MAX_THREADS: usize = 1024;

/// Worker threads for `jobs` units of work: `--threads` (1..=[`MAX_THREADS`]) or every core,
/// never more than there are units.
pub fn worker_threads(flag: Option<usize>, jobs: usize) -> Result<usize, CliError> {
    let n = match flag {
        Some(n) => in_range("--threads", n, 1..=MAX_THREADS)?,
        None => std::thread::available_parallelism().map_or(2, |n| n.get()),
    };
    Ok(n.clamp(1, jobs.max(1)))
}

/// Runs `work` on `threads` scoped workers that share the units through a counter of their
/// own: when the system refuses a thread, the ones started do the work (a refused first
/// thread is an error, not a panic).
pub fn run_workers<F: Fn() + Sync>(threads: usize, work: F) -> Result<(), CliError> {
    let mut refused = None;
    let started = std::thread::scope(|s| {
        let mut started = 0;
        for _ in 0..threads {
            match std::thread::Builder::new().spawn_scoped(s, &work) {
                Ok(_) => started += 1,
                Err(e) => {
                    refused = Some(e);
                    break;
                }
            }
        }
        started
    });
    match (started, refused) {
        (0, Some(e)) => Err(CliError::Other(format!(
            "cannot start a worker thread: {e}"
        ))),
        _ => Ok(()),
    }
}

/// An integer option within `range` (the bound the config applies to the same quantity).
pub fn in_range<T: PartialOrd + std::fmt::Display + Copy>(
    what: &str,
    v: T,
    range: std::ops::RangeInclusive<T>,
) -> Result<T, CliError> {
    if range.contains(&v) {
        Ok(v)
    } else {
        Err(CliError::Usage(format!(
            "{what} {} is outside {}..={}",
            evcatch_runtime::limits::show(v),
            range.start(),
            range.end()
        )))
    }
}

/// The one rule for which deployment config a verb uses: `--config FILE` when given, else the
/// checkout's `deploy/evcatch.toml` when run from the checkout, else the built-in defaults
/// (which equal that file, section by section: a test holds them together).
pub fn default_config(explicit: Option<std::path::PathBuf>) -> Option<std::path::PathBuf> {
    explicit.or_else(|| {
        let p = std::path::PathBuf::from("deploy/evcatch.toml");
        p.exists().then_some(p)
    })
}

/// Loads the deployment config by the rule of [`default_config`].
pub fn load_config(
    explicit: Option<std::path::PathBuf>,
) -> Result<evcatch_runtime::ConfigFile, CliError> {
    Ok(match default_config(explicit) {
        Some(p) => {
            let file = evcatch_runtime::ConfigFile::load(&p)?;
            // The files it names are noted where a verb reads them (a model when the predictor
            // is built, the calibration by replay): training a model the deployment names is
            // no overwrite of an input.
            crate::output::note_input(file.path());
            file
        }
        None => evcatch_runtime::ConfigFile::defaults(),
    })
}

/// Marks a deployment's config and every file it names as inputs no output of a tool on the
/// live deployment may replace (its services read them).
fn note_config(file: &evcatch_runtime::ConfigFile) {
    crate::output::note_input(file.path());
    for p in file.named_paths() {
        crate::output::note_input(&p);
    }
}

/// Opens an IPC node for a CLI tool on the deployment in `config`.
pub fn tool_ipc(
    config: Option<std::path::PathBuf>,
    role: &str,
) -> Result<evcatch_runtime::Ipc, CliError> {
    let args = evcatch_runtime::ServiceArgs {
        config: default_config(config),
        generation: 0,
    };
    let (file, dep) = evcatch_runtime::service::load_config(&args)?;
    note_config(&file);
    evcatch_runtime::logging::init("warn", role);
    evcatch_runtime::signals::install().map_err(CliError::Other)?;
    Ok(evcatch_runtime::Ipc::new(
        &file,
        &dep,
        &format!("{role}-{}", std::process::id()),
    )?)
}

/// Writes `bytes` to `path` by the output rules of [`crate::output`]: a failure never leaves
/// a half-written file under the real name.
pub fn write_atomic(path: &std::path::Path, bytes: &[u8]) -> Result<(), CliError> {
    crate::output::write_file(path, bytes, &[])
}

#[cfg(test)]
mod tests {
    #[test]
    fn long_numbers_in_an_error_line_are_written_in_exponent_form() {
        let huge = format!("speed {} is outside 0..=100", 1e300);
        assert_eq!(super::one_line(&huge), "speed 1e300 is outside 0..=100");
        let tiny = format!("scale {} too small", 1e-300);
        assert_eq!(super::one_line(&tiny), "scale 1e-300 too small");
        // Ordinary numbers, versions and addresses stay as they are.
        for keep in [
            "u64 18446744073709551615 at 10.0.0.2:7 v1.2.3",
            "0.25 and 1e9",
        ] {
            assert_eq!(super::one_line(keep), keep);
        }
    }

    #[test]
    fn an_error_quoting_control_bytes_stays_one_plain_line() {
        let quoted = "header `% geometry 304x240\u{1b}]0;pwned\u{7}\u{1b}[2J`\nnext\tline";
        let line = super::one_line(quoted);
        assert!(!line.chars().any(char::is_control), "{line}");
        assert_eq!(
            line,
            "header `% geometry 304x240\\u{1b}]0;pwned\\u{7}\\u{1b}[2J`\\nnext\\tline"
        );
        assert_eq!(super::one_line("ok: γ 0.5 — fine"), "ok: γ 0.5 — fine");
    }
}
