//! `[camera]`: where events come from, how they are batched and paced.

use crate::sim::SimConfig;
use crate::sim::frames::FrameConfig;
use evcatch_runtime::{Validate, WaitMode};
use serde::Deserialize;
use std::path::PathBuf;

/// Where the camera's events come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Source {
    /// The built-in simulator (ball world, event sensor, frame camera, truth).
    #[default]
    Sim,
    /// A recording (`[camera.replay] file`).
    Replay,
}

/// `[camera.replay]`.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReplayConfig {
    /// The recording (AEDAT4, EVT 2.0/3.0, ECD text or YARP AE log; detected from content).
    pub file: Option<PathBuf>,
    /// Sensor size for formats without a header (ECD, YARP): `[width, height]`.
    pub sensor: Option<[u16; 2]>,
    /// Start again from the beginning at the end of the file.
    pub repeat: bool,
}

/// `[camera]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    /// `sim` or `replay`.
    pub source: Source,
    /// Data time covered by one event batch, µs.
    pub batch_us: i64,
    /// Pace: 1 = real time, 2 = twice as fast, 0 = as fast as possible.
    pub speed: f64,
    /// Overrides `[deployment] wait`.
    pub wait: Option<WaitMode>,
    /// The simulator.
    pub sim: SimConfig,
    /// The frame camera (simulation only).
    pub frames: FrameConfig,
    /// The recording to replay.
    pub replay: ReplayConfig,
}

impl Default for CameraConfig {
    fn default() -> Self {
        CameraConfig {
            source: Source::Sim,
            batch_us: 1_000,
            speed: 1.0,
            wait: None,
            sim: SimConfig::default(),
            frames: FrameConfig::default(),
            replay: ReplayConfig::default(),
        }
    }
}

impl Validate for CameraConfig {
    fn validate(&self) -> Result<(), (&'static str, String)> {
        if !(10..=1_000_000).contains(&self.batch_us) {
            return Err((
                "batch_us",
                format!("{} is outside 10..=1000000", self.batch_us),
            ));
        }
        if !(self.speed.is_finite() && (0.0..=1000.0).contains(&self.speed)) {
            return Err((
                "speed",
                format!(
                    "{} is outside 0..=1000 (0 = as fast as possible)",
                    self.speed
                ),
            ));
        }
        // Nested keys are reported with their path; `Validate` wants a static key, so the
        // message carries the dotted path.
        if let Err((k, m)) = self.sim.validate() {
            return Err(("sim", format!("{k}: {m}")));
        }
        if let Err((k, m)) = self.frames.validate() {
            return Err(("frames", format!("{k}: {m}")));
        }
        if self.source == Source::Replay && self.replay.file.is_none() {
            return Err((
                "replay",
                "source = \"replay\" needs [camera.replay] file".into(),
            ));
        }
        if let Some([w, h]) = self.replay.sensor
            && let Err(m) = evcatch_runtime::limits::check_sensor(w, h)
        {
            return Err(("replay", format!("sensor {m}")));
        }
        Ok(())
    }
}
