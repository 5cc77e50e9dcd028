//! `[camera]`: where events come from, how they are batched and paced.

use crate::sim::SimConfig;
use crate::sim::frames::FrameConfig;
use evcatch_runtime::{Validate, WaitMode};
use serde::Deserialize;
use std::path::PathBuf;

/// Where the camera's events come from: `"sim"`, `"replay"`, `"tcp://HOST:PORT"`,
/// `"unix:PATH"` or `"usb:…"`.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize, Default)]
#[serde(try_from = "String")]
pub enum Source {
    /// The built-in simulator (ball world, event sensor, frame camera, truth).
    #[default]
    Sim,
    /// A recording (`[camera.replay] file`).
    Replay,
    /// A live AEDAT 4.0 network stream (DV's network output, dv-processing's NetworkWriter).
    Network(NetworkAddress),
    /// A USB camera (`usb:` and what follows; see `usb::UsbSelector`), in builds with the
    /// cargo feature `usb`.
    Usb(String),
}

/// Where a live AEDAT 4.0 stream is served.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum NetworkAddress {
    /// `tcp://HOST:PORT`.
    Tcp {
        /// Host name or address (`[::1]` for IPv6).
        host: String,
        /// Port.
        port: u16,
    },
    /// `unix:PATH`: a local (Unix domain) socket.
    Unix(PathBuf),
}

impl std::fmt::Display for NetworkAddress {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            NetworkAddress::Tcp { host, port } => write!(f, "tcp://{host}:{port}"),
            NetworkAddress::Unix(p) => write!(f, "unix:{}", p.display()),
        }
    }
}

impl NetworkAddress {
    /// Parses `tcp://HOST:PORT` or `unix:PATH` (`unix://PATH` too); `None` for anything that
    /// starts otherwise, an error for a malformed address.
    pub fn parse(s: &str) -> Option<Result<Self, String>> {
        if let Some(rest) = s.strip_prefix("tcp://") {
            let rest = rest.trim_end_matches('/');
            let parsed = rest
                .rsplit_once(':')
                .and_then(|(h, p)| Some((h, p.parse::<u16>().ok()?)))
                .filter(|(h, p)| !h.is_empty() && *p > 0)
                .map(|(h, port)| NetworkAddress::Tcp {
                    host: h.trim_start_matches('[').trim_end_matches(']').to_string(),
                    port,
                })
                .ok_or_else(|| format!("`{s}` is not tcp://HOST:PORT (port 1..=65535)"));
            return Some(parsed);
        }
        let rest = s.strip_prefix("unix:")?;
        let path = rest.strip_prefix("//").unwrap_or(rest);
        Some(if path.is_empty() {
            Err(format!("`{s}` names no socket path (unix:/path/to/socket)"))
        } else {
            Ok(NetworkAddress::Unix(PathBuf::from(path)))
        })
    }
}

impl TryFrom<String> for Source {
    type Error = String;
    fn try_from(s: String) -> Result<Self, String> {
        match s.as_str() {
            "sim" => Ok(Source::Sim),
            "replay" => Ok(Source::Replay),
            other if other.starts_with("usb:") => Ok(Source::Usb(other["usb:".len()..].into())),
            other => NetworkAddress::parse(other)
                .ok_or_else(|| {
                    format!(
                        "unknown source `{other}`: expected \"sim\", \"replay\", \"tcp://HOST:PORT\", \"unix:PATH\" or \"usb:…\""
                    )
                })?
                .map(Source::Network),
        }
    }
}

/// `[camera.network]`: how a live stream is received.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NetworkConfig {
    /// First wait before reconnecting to a server that went away, ms (doubles per failure).
    pub reconnect_min_ms: u64,
    /// Longest wait between reconnection attempts, ms.
    pub reconnect_max_ms: u64,
    /// A connection silent for this long is taken as lost and made again, ms (a camera sends
    /// noise events every millisecond or so, so silence means the link is dead).
    pub idle_timeout_ms: u64,
}

impl Default for NetworkConfig {
    fn default() -> Self {
        NetworkConfig {
            reconnect_min_ms: 100,
            reconnect_max_ms: 5_000,
            idle_timeout_ms: 10_000,
        }
    }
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
    /// The camera of a stereo YARP log: `left`, `right` or `both`; unset: the one present
    /// (the left, with a note, when the log holds both).
    pub channel: Option<crate::formats::yarp::YarpChannel>,
}

/// `[camera]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    /// `sim`, `replay`, `tcp://HOST:PORT` or `unix:PATH`.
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
    /// The live network stream.
    pub network: NetworkConfig,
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
            network: NetworkConfig::default(),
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
        evcatch_runtime::limits::check_playback_speed(self.speed).map_err(|m| ("speed", m))?;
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
        if let Source::Usb(rest) = &self.source {
            if !crate::USB_SUPPORT {
                return Err(("source", usb_refusal(rest)));
            }
            crate::usb::UsbSelector::parse(rest).map_err(|e| ("source", e))?;
        }
        let n = &self.network;
        if !(1..=60_000).contains(&n.reconnect_min_ms)
            || !(n.reconnect_min_ms..=600_000).contains(&n.reconnect_max_ms)
        {
            return Err((
                "network",
                format!(
                    "reconnect_min_ms {} / reconnect_max_ms {} must satisfy 1 <= min <= 60000 and min <= max <= 600000",
                    n.reconnect_min_ms, n.reconnect_max_ms
                ),
            ));
        }
        if !(100..=3_600_000).contains(&n.idle_timeout_ms) {
            return Err((
                "network",
                format!(
                    "idle_timeout_ms {} is outside 100..=3600000",
                    n.idle_timeout_ms
                ),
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

/// Why `usb:` sources are refused by this build (one line).
pub fn usb_refusal(rest: &str) -> String {
    format!(
        "source \"usb:{rest}\": this build has no USB camera support (build with \
         --features evcatch-camera/usb, or serve the camera with DV or dv-processing and set \
         source = \"tcp://HOST:PORT\")"
    )
}
