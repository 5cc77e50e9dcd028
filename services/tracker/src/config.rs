//! `[tracker]`.

use crate::com::ComConfig;
use crate::frame_tracker::FrameTrackerConfig;
use crate::prefilter::PrefilterConfig;
use evcatch_runtime::{Validate, WaitMode};
use ipc_schema::Sampling;
use serde::Deserialize;

/// What the tracker reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Input {
    /// Event batches (the paper's tracker).
    #[default]
    Events,
    /// Frames of the frame camera (the RGB baseline).
    Frames,
}

/// A sampling mode as written in the config (`events`, `events33hz`, …).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(try_from = "String")]
pub struct SamplingName(pub Sampling);

impl TryFrom<String> for SamplingName {
    type Error = String;
    fn try_from(s: String) -> Result<Self, String> {
        Sampling::from_name(&s)
            .map(SamplingName)
            .ok_or_else(|| format!("unknown sampling `{s}` (full, events, events33hz, events10hz, frames60hz, frames30hz)"))
    }
}

/// `[tracker]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackerConfig {
    /// `events` or `frames`.
    pub input: Input,
    /// What the published track is sampled like.
    pub sampling: SamplingName,
    /// Centre-of-mass tracker.
    pub com: ComConfig,
    /// Event pre-filters.
    pub prefilter: PrefilterConfig,
    /// Frame baseline segmentation.
    pub frames: FrameTrackerConfig,
    /// Overrides `[deployment] wait`.
    pub wait: Option<WaitMode>,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        TrackerConfig {
            input: Input::Events,
            sampling: SamplingName(Sampling::Events),
            com: ComConfig::default(),
            prefilter: PrefilterConfig::default(),
            frames: FrameTrackerConfig::default(),
            wait: None,
        }
    }
}

impl Validate for TrackerConfig {
    fn validate(&self) -> Result<(), (&'static str, String)> {
        self.com
            .validate()
            .map_err(|(k, m)| ("com", format!("{k}: {m}")))?;
        self.prefilter
            .validate()
            .map_err(|(k, m)| ("prefilter", format!("{k}: {m}")))?;
        self.frames
            .validate()
            .map_err(|(k, m)| ("frames", format!("{k}: {m}")))?;
        let frame_mode = matches!(self.sampling.0, Sampling::Frames60Hz | Sampling::Frames30Hz);
        if frame_mode != (self.input == Input::Frames) {
            return Err((
                "sampling",
                "frames60hz/frames30hz go with input = \"frames\", the others with events".into(),
            ));
        }
        Ok(())
    }
}
