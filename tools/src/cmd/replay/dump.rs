//! `evcatch replay --dump-samples FILE.jsonl`: every wire payload the offline chain computes,
//! one JSON object a line, in the order the chain computes them — what a live deployment's
//! `track`, `prediction` and `command` channels carry for the same recording, so the two can be
//! compared sample for sample (tests/offline_live.rs does).

use crate::cmd::CliError;
use crate::decode::decode;
use crate::output::Output;
use evcatch_pipeline::replay::WireSample;
use ipc_schema::channels::{Channel, Commands, Predictions, Track};
use serde_json::{Map, Value};
use std::io::Write;
use std::path::{Path, PathBuf};

/// A dump being written by the output rules of `crate::output` (a temporary renamed into
/// place when the replay succeeds, a device written directly), so a failed replay never
/// leaves a half-written FILE.
pub struct Dump {
    out: Output,
    error: Option<std::io::Error>,
    path: PathBuf,
}

/// One payload as a JSON line: `{"channel": NAME, …fields}`.
fn line(sample: &WireSample) -> Value {
    let (channel, fields) = match sample {
        WireSample::Track(s) => (Track::NAME, decode(s)),
        WireSample::Prediction(p) => (Predictions::NAME, decode(p)),
        WireSample::Command(c) => (Commands::NAME, decode(c)),
    };
    let mut m = Map::new();
    m.insert("channel".into(), Value::from(channel));
    m.extend(fields);
    Value::Object(m)
}

impl Dump {
    /// Starts a dump to `path`, refused when it is the recording itself.
    pub fn create(path: &Path, recording: &Path) -> Result<Dump, CliError> {
        Ok(Dump {
            out: Output::create(path, &[recording])?,
            error: None,
            path: path.to_owned(),
        })
    }

    /// Writes one payload (the first write error is kept for `finish`).
    pub fn write(&mut self, sample: &WireSample) {
        if self.error.is_none()
            && let Err(e) = writeln!(self.out, "{}", line(sample))
        {
            self.error = Some(e);
        }
    }

    /// Completes the file (`ok`: the replay succeeded), or removes it.
    pub fn finish(self, ok: bool) -> Result<(), CliError> {
        if let Some(e) = self.error {
            return Err(CliError::Other(format!("{}: {e}", self.path.display())));
        }
        if ok { self.out.commit() } else { Ok(()) }
    }
}
