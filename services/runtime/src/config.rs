//! One TOML file for the whole deployment, a section per service.
//!
//! Every key has a default that runs the simulation, so a missing file section (or no file at
//! all) is valid. An unknown key, a wrong type or an out-of-range value is an error whose one
//! line names the file, the section and the key; binaries exit with code 2 on it.

use serde::Deserialize;
use serde::de::DeserializeOwned;
use std::path::{Path, PathBuf};

/// A configuration problem; `Display` is the one line a binary prints.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("config {path}: cannot read: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not valid TOML.
    #[error("config {path}: {message}")]
    Syntax {
        /// The file.
        path: PathBuf,
        /// The parser's message, with line and column.
        message: String,
    },
    /// A section has an unknown key or a value of the wrong type.
    #[error("config {path}: [{section}] {message}")]
    Section {
        /// The file.
        path: PathBuf,
        /// The section (`tracker`).
        section: String,
        /// What is wrong, naming the key.
        message: String,
    },
    /// A value is out of range or inconsistent.
    #[error("config {path}: [{section}] {key}: {message}")]
    Value {
        /// The file.
        path: PathBuf,
        /// The section.
        section: String,
        /// The key.
        key: String,
        /// What is wrong with it.
        message: String,
    },
    /// A section name no service knows.
    #[error("config {path}: unknown section [{section}] (known: {known})")]
    UnknownSection {
        /// The file.
        path: PathBuf,
        /// The section found.
        section: String,
        /// The sections that exist.
        known: String,
    },
}

/// A section's own range checks, run after it was parsed.
pub trait Validate {
    /// Returns `(key, problem)` for the first bad value.
    fn validate(&self) -> Result<(), (&'static str, String)>;
}

/// The parsed configuration file (or the empty one that means "all defaults").
#[derive(Debug, Clone)]
pub struct ConfigFile {
    path: PathBuf,
    pub(crate) table: toml::Table,
}

impl ConfigFile {
    /// Reads and parses `path`.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = crate::input::read_to_string(path, crate::input::MAX_CONFIG_BYTES).map_err(
            |source| ConfigError::Read {
                path: path.to_owned(),
                source,
            },
        )?;
        Self::parse(path, &text)
    }

    /// Parses `text` as if read from `path`.
    pub fn parse(path: &Path, text: &str) -> Result<Self, ConfigError> {
        let table: toml::Table =
            text.parse()
                .map_err(|e: toml::de::Error| ConfigError::Syntax {
                    path: path.to_owned(),
                    message: format!(
                        "{}: {}",
                        location(text, e.span()),
                        e.message().trim().replace('\n', "; ")
                    ),
                })?;
        Ok(ConfigFile {
            path: path.to_owned(),
            table,
        })
    }

    /// The configuration with every default (no file).
    pub fn defaults() -> Self {
        ConfigFile {
            path: PathBuf::from("<defaults>"),
            table: toml::Table::new(),
        }
    }

    /// The file this came from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Resolves a path written in the file: relative paths are relative to the file's folder.
    pub fn resolve(&self, p: &Path) -> PathBuf {
        if p.is_absolute() {
            return p.to_owned();
        }
        match self.path.parent() {
            Some(dir) if self.table_is_from_file() => dir.join(p),
            _ => p.to_owned(),
        }
    }

    fn table_is_from_file(&self) -> bool {
        self.path.as_os_str() != "<defaults>"
    }

    /// Parses and validates section `name` (defaults when absent).
    pub fn section<T: DeserializeOwned + Default + Validate>(
        &self,
        name: &str,
    ) -> Result<T, ConfigError> {
        self.parse_value(name, self.table.get(name))
    }

    /// Parses and validates the table at a dotted path (`camera.sim.lens`; defaults when
    /// absent): how one service reads a part of another's section without depending on the
    /// crate that owns the whole section.
    pub fn subsection<T: DeserializeOwned + Default + Validate>(
        &self,
        path: &str,
    ) -> Result<T, ConfigError> {
        self.parse_value(path, self.value_at(path))
    }

    /// The value at a dotted path (`camera.sim.interception_x_px`), if the file sets it.
    pub fn value_at(&self, path: &str) -> Option<&toml::Value> {
        let mut parts = path.split('.');
        let mut value = self.table.get(parts.next()?)?;
        for part in parts {
            value = value.as_table()?.get(part)?;
        }
        Some(value)
    }

    fn parse_value<T: DeserializeOwned + Default + Validate>(
        &self,
        name: &str,
        found: Option<&toml::Value>,
    ) -> Result<T, ConfigError> {
        let value: T = match found {
            None => T::default(),
            // serde_path_to_error names the offending key even for type errors, which the
            // plain `toml::Value` deserializer does not.
            Some(toml::Value::Table(t)) => {
                serde_path_to_error::deserialize(toml::Value::Table(t.clone())).map_err(|e| {
                    let path = e.path().to_string();
                    let inner = e.into_inner();
                    let message = inner.message().trim().to_string();
                    ConfigError::Section {
                        path: self.path.clone(),
                        section: name.to_string(),
                        message: if path == "." || message.contains(&format!("`{path}`")) {
                            message
                        } else {
                            format!("{path}: {message}")
                        },
                    }
                })?
            }
            Some(_) => {
                return Err(ConfigError::Section {
                    path: self.path.clone(),
                    section: name.to_string(),
                    message: "must be a table ([section])".into(),
                });
            }
        };
        value
            .validate()
            .map_err(|(key, message)| ConfigError::Value {
                path: self.path.clone(),
                section: name.to_string(),
                key: key.to_string(),
                message,
            })?;
        Ok(value)
    }

    /// The error for `[section] key` of this file: a file it names is missing or broken, or a
    /// value disagrees with another section (exit 2, like any config error).
    pub fn value_error(&self, section: &str, key: &str, message: String) -> ConfigError {
        ConfigError::Value {
            path: self.path.clone(),
            section: section.to_string(),
            key: key.to_string(),
            message,
        }
    }

    /// Rejects a top-level section that is not in `known`.
    pub fn check_sections(&self, known: &[&str]) -> Result<(), ConfigError> {
        for key in self.table.keys() {
            if !known.contains(&key.as_str()) {
                return Err(ConfigError::UnknownSection {
                    path: self.path.clone(),
                    section: key.clone(),
                    known: known.join(", "),
                });
            }
        }
        Ok(())
    }
}

fn location(text: &str, span: Option<std::ops::Range<usize>>) -> String {
    match span {
        Some(r) => {
            let before = &text[..r.start.min(text.len())];
            let line = before.matches('\n').count() + 1;
            let col = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
            format!("line {line}, column {col}")
        }
        None => "invalid TOML".to_string(),
    }
}

/// How a service waits for input.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum WaitMode {
    /// Sleep in an iceoryx2 WaitSet until a publisher notifies (tens of µs per wake-up, no CPU).
    #[default]
    Waitset,
    /// Spin on the subscribers (1–2 µs, but one core is burnt).
    BusyPoll,
}

/// `[deployment]`: what every process of one deployment shares.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DeploymentConfig {
    /// Deployment instance: prefix of every channel name (`<instance>/track`).
    pub instance: String,
    /// An iceoryx2 config file (`deploy/iceoryx2.toml`); the stock `iox2` CLI reads the same one.
    pub iceoryx2_config: Option<PathBuf>,
    /// Overrides the iceoryx2 file prefix in /dev/shm (isolates tests).
    pub iceoryx2_prefix: Option<String>,
    /// Overrides the iceoryx2 root folder (default /tmp/iceoryx2).
    pub iceoryx2_root: Option<PathBuf>,
    /// Heartbeat period of every service, ms.
    pub heartbeat_ms: u64,
    /// Longest sleep of a wait loop, ms: the bound on how late a service sees a shutdown.
    pub tick_ms: u64,
    /// Default wait mode of the services.
    pub wait: WaitMode,
    /// Default log level (`RUST_LOG` overrides it).
    pub log: String,
}

impl Default for DeploymentConfig {
    fn default() -> Self {
        DeploymentConfig {
            instance: "evcatch".into(),
            iceoryx2_config: None,
            iceoryx2_prefix: None,
            iceoryx2_root: None,
            heartbeat_ms: 100,
            tick_ms: 50,
            wait: WaitMode::Waitset,
            log: "info".into(),
        }
    }
}

/// Levels a bare log directive may name.
const LOG_LEVELS: [&str; 6] = ["off", "error", "warn", "info", "debug", "trace"];

/// A `log` filter `EnvFilter` parses and whose bare directives are levels: `EnvFilter` reads a
/// bare `inof` as "everything of target `inof`", which silences the whole deployment for a typo.
fn check_log_filter(filter: &str) -> Result<(), String> {
    if tracing_subscriber::EnvFilter::try_new(filter).is_err() {
        return Err(format!(
            "`{filter}` is not a log filter (try info, debug, warn)"
        ));
    }
    for d in filter.split(',').map(str::trim).filter(|d| !d.is_empty()) {
        if !d.contains('=') && !LOG_LEVELS.contains(&d.to_ascii_lowercase().as_str()) {
            return Err(format!(
                "`{d}` is not a level ({}); a target takes one: `{d}=debug`",
                LOG_LEVELS.join(", ")
            ));
        }
    }
    Ok(())
}

impl Validate for DeploymentConfig {
    fn validate(&self) -> Result<(), (&'static str, String)> {
        let ok_name = |s: &str| {
            !s.is_empty()
                && s.len() <= 48
                && s.chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        };
        if !ok_name(&self.instance) {
            return Err((
                "instance",
                format!(
                    "`{}` must be 1–48 characters of A–Z a–z 0–9 _ -",
                    self.instance
                ),
            ));
        }
        if let Some(p) = &self.iceoryx2_prefix
            && (!ok_name(p) || p.len() > 32)
        {
            return Err((
                "iceoryx2_prefix",
                format!("`{p}` must be 1–32 characters of A–Z a–z 0–9 _ -"),
            ));
        }
        if let Some(r) = &self.iceoryx2_root
            && r.as_os_str().is_empty()
        {
            // iceoryx2 would put its `nodes/` and `services/` folders under `/`.
            return Err((
                "iceoryx2_root",
                "is empty (a folder such as \"/tmp/iceoryx2\")".into(),
            ));
        }
        if !(1..=60_000).contains(&self.heartbeat_ms) {
            return Err((
                "heartbeat_ms",
                format!("{} is outside 1..=60000", self.heartbeat_ms),
            ));
        }
        if !(1..=1_000).contains(&self.tick_ms) {
            return Err(("tick_ms", format!("{} is outside 1..=1000", self.tick_ms)));
        }
        check_log_filter(&self.log).map_err(|m| ("log", m))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::check_log_filter;

    #[test]
    fn a_log_filter_takes_levels_and_target_levels_but_no_bare_word() {
        for ok in [
            "info",
            "WARN",
            "warn,evcatch_planner=debug",
            "off",
            "info,iceoryx2=warn",
        ] {
            assert!(check_log_filter(ok).is_ok(), "{ok}");
        }
        let e = check_log_filter("inof").expect_err("typo");
        assert!(
            e.contains("`inof` is not a level") && e.contains("`inof=debug`"),
            "{e}"
        );
        assert!(check_log_filter("info,evcatch_tracker").is_err());
        assert!(check_log_filter("x=notalevel").is_err());
    }
}
