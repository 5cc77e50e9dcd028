//! The config section of a service whose core has no parameters of its own yet.

use crate::config::{Validate, WaitMode};
use serde::Deserialize;

/// `[<service>]` keys every service shell understands.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ShellSection {
    /// Overrides `[deployment] wait` for this service (choose per hop: `waitset` or `busy-poll`).
    pub wait: Option<WaitMode>,
}

impl Validate for ShellSection {
    fn validate(&self) -> Result<(), (&'static str, String)> {
        Ok(())
    }
}
