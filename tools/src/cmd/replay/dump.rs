//! `evcatch replay --dump-samples FILE.jsonl`: every wire payload the offline chain computes,
//! one JSON object a line, in the order the chain computes them — what a live deployment's
//! `track`, `prediction` and `command` channels carry for the same recording, so the two can be
//! compared sample for sample (tests/offline_live.rs does).

use crate::cmd::CliError;
use crate::decode::decode;
use evcatch_pipeline::replay::WireSample;
use ipc_schema::channels::{Channel, Commands, Predictions, Track};
use serde_json::{Map, Value};
use std::io::Write;
use std::path::{Path, PathBuf};

/// A dump being written: to `<FILE>.partial` beside the target, renamed when complete, so a
/// failed replay never leaves a half-written FILE.
pub struct Dump {
    path: PathBuf,
    partial: PathBuf,
    out: std::io::BufWriter<std::fs::File>,
    error: Option<std::io::Error>,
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
    /// Starts a dump to `path`.
    pub fn create(path: &Path) -> Result<Dump, CliError> {
        let mut name = path.as_os_str().to_owned();
        name.push(".partial");
        let partial = PathBuf::from(name);
        let file = std::fs::File::create(&partial)
            .map_err(|e| CliError::Other(format!("{}: {e}", path.display())))?;
        Ok(Dump {
            path: path.to_owned(),
            partial,
            out: std::io::BufWriter::new(file),
            error: None,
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
    pub fn finish(mut self, ok: bool) -> Result<(), CliError> {
        let result = match self.error.take() {
            Some(e) => Err(e),
            None => self.out.flush(),
        };
        drop(self.out);
        let result = result.and_then(|()| {
            if ok {
                std::fs::rename(&self.partial, &self.path)
            } else {
                Ok(())
            }
        });
        if !ok || result.is_err() {
            let _ = std::fs::remove_file(&self.partial);
        }
        result.map_err(|e| CliError::Other(format!("{}: {e}", self.path.display())))
    }
}
