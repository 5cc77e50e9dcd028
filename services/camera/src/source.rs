//! Event sources behind one interface: the simulator and recordings. The camera shell, the
//! CLI (`info`, `convert`, `simulate`) and `evcatch replay` all read events through this.

use crate::config::{CameraConfig, Source};
use crate::formats::{
    EventReader, FormatError, ReadReport, ReaderOptions, SensorFilter, SensorSize, open_reader_with,
};
use crate::sim::frames::FrameImage;
use crate::sim::simulator::SimError;
use crate::sim::{Simulator, ThrowRecord};
use evcatch_geometry::SetupConfig;
use ipc_schema::{Event, Truth};
use std::path::Path;

/// Why a source stopped.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// The recording is unreadable or corrupt.
    #[error("{path}: {error}")]
    Format {
        /// The file.
        path: String,
        /// What and where.
        error: FormatError,
    },
    /// The simulator cannot go on.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// The configuration cannot work.
    #[error("{0}")]
    Config(String),
    /// A header-less format (ECD, YARP) was opened without a sensor size.
    #[error("{0}")]
    NoSensor(String),
    /// The recording delivered no events, and the reader knows why (one line).
    #[error("{path}: {why}")]
    Empty {
        /// The file.
        path: String,
        /// What to do about it.
        why: String,
    },
}

/// Data of one interval of data time.
#[derive(Debug, Default)]
pub struct Chunk {
    /// Events, time-ordered, inside the sensor.
    pub events: Vec<Event>,
    /// Ground truth (simulation only).
    pub truth: Vec<Truth>,
    /// Frames (simulation with the frame camera on).
    pub frames: Vec<FrameImage>,
}

impl Chunk {
    /// Empties the chunk, keeping its allocations.
    pub fn clear(&mut self) {
        self.events.clear();
        self.truth.clear();
        self.frames.clear();
    }
}

/// A source of events (and, in simulation, truth and frames), read interval by interval.
pub trait EventSource {
    /// Sensor size.
    fn sensor(&self) -> SensorSize;
    /// Data time where the stream starts, µs.
    fn start_us(&mut self) -> Result<i64, SourceError>;
    /// Appends everything with data time < `t_end_us`. Returns false once the stream has
    /// ended (everything was delivered).
    fn fill(&mut self, t_end_us: i64, chunk: &mut Chunk) -> Result<bool, SourceError>;
    /// Events dropped so far (outside the sensor, out of time order).
    fn dropped(&self) -> u64;
    /// Data time of the next event not yet delivered, when the source knows it without
    /// producing more (a recording does; the simulator does not). A reader that stepped into an
    /// empty window uses it to skip a time jump in one step: a gap, not a hang.
    fn next_event_us(&mut self) -> Result<Option<i64>, SourceError> {
        Ok(None)
    }
}

/// Where a reader stepping through `src` in windows of `window_us` goes on after an empty
/// window ending at `t_us`: to the window holding the next event when that is later (a time jump
/// in the data is a gap, crossed in one step), else `t_us`. Window starts stay on the grid.
pub fn skip_gap(src: &mut dyn EventSource, t_us: i64, window_us: i64) -> Result<i64, SourceError> {
    Ok(match src.next_event_us()? {
        Some(next) if window_us > 0 && next >= t_us.saturating_add(window_us) => {
            t_us + (next - t_us) / window_us * window_us
        }
        _ => t_us,
    })
}

/// How long a consumer with state (the tracker, the offline chain's robot, the live camera's
/// subscribers) steps through a stretch without events before the rest of it is skipped:
/// longer than the longest lost-ball timeout (`[tracker.com] reset_us` ≤ 60 s) plus the 2 s the
/// offline chain lets the robot settle, so that skipping changes no result, µs.
pub const SETTLE_US: i64 = 65_000_000;

/// [`skip_gap`] for a consumer with state: skips only once nothing arrived for [`SETTLE_US`]
/// (`quiet_since_us`: end of the last window that had events, or the start). Short pauses are
/// stepped through as before; a time jump costs at most `SETTLE_US` of steps.
pub fn skip_settled_gap(
    src: &mut dyn EventSource,
    t_us: i64,
    window_us: i64,
    quiet_since_us: i64,
) -> Result<i64, SourceError> {
    if t_us.saturating_sub(quiet_since_us) < SETTLE_US {
        return Ok(t_us);
    }
    skip_gap(src, t_us, window_us)
}

/// Real time a paced replay keeps of a skipped gap, µs: the pause between two throws a robot
/// needs to return home in, whatever the recording's gap.
pub const KEPT_PAUSE_US: i64 = 2_000_000;

/// [`skip_gap`] for a replay paced by the wall clock: a gap of at least [`SETTLE_US`] is
/// crossed at once, up to [`KEPT_PAUSE_US`] before the next event (the batch that crosses it
/// carries the later data time, so consumers' lost-ball timeouts, which run on data time,
/// expire as if the gap had passed); shorter pauses are replayed as they were recorded.
/// Waiting `SETTLE_US` on the wall clock first would stall a live replay for a minute.
pub fn skip_long_gap(
    src: &mut dyn EventSource,
    t_us: i64,
    window_us: i64,
) -> Result<i64, SourceError> {
    Ok(match src.next_event_us()? {
        Some(next) if window_us > 0 && next.saturating_sub(t_us) >= SETTLE_US => {
            let to = next - KEPT_PAUSE_US;
            t_us + (to - t_us) / window_us * window_us
        }
        _ => t_us,
    })
}

/// The simulator as a source; it ends when its configured throws are done (never for 0).
#[derive(Debug)]
pub struct SimSource {
    sim: Simulator,
    end_us: Option<i64>,
}

/// Simulated time kept after the last throw, so the ball's exit is complete, µs.
pub const SIM_TAIL_US: i64 = 500_000;

impl SimSource {
    /// The simulator of `cfg` rendering the lab `setup` (frames per `cfg.frames`).
    pub fn new(cfg: &CameraConfig, setup: &SetupConfig) -> Result<Self, SourceError> {
        let frames = cfg.frames.enabled.then_some(cfg.frames);
        Ok(SimSource {
            sim: Simulator::new(&cfg.sim, frames, setup)?,
            end_us: None,
        })
    }

    /// The throws finished so far.
    pub fn records(&self) -> &[ThrowRecord] {
        self.sim.records()
    }

    /// The simulator.
    pub fn simulator(&self) -> &Simulator {
        &self.sim
    }
}

impl EventSource for SimSource {
    fn sensor(&self) -> SensorSize {
        let c = self.sim.camera().config();
        SensorSize {
            width: c.width,
            height: c.height,
        }
    }

    fn start_us(&mut self) -> Result<i64, SourceError> {
        Ok(0)
    }

    fn fill(&mut self, t_end_us: i64, chunk: &mut Chunk) -> Result<bool, SourceError> {
        let end = match self.end_us {
            Some(e) => t_end_us.min(e),
            None => t_end_us,
        };
        if end > self.sim.now_us() {
            self.sim
                .advance(end, &mut chunk.events, &mut chunk.truth, &mut chunk.frames)?;
        }
        if self.end_us.is_none() && self.sim.all_throws_done() {
            self.end_us = Some(self.sim.now_us() + SIM_TAIL_US);
        }
        Ok(self.end_us.is_none_or(|e| self.sim.now_us() < e))
    }

    fn dropped(&self) -> u64 {
        0
    }
}

/// Events read from a recording per call to the reader.
const READ_BLOCK: usize = 1 << 16;

/// How to open a recording.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReplayOptions {
    /// Sensor size for header-less formats (ECD, YARP). A file that declares its own size
    /// refuses a different one: filtering a 640×480 file to 10×10 would drop nearly every
    /// event without a word.
    pub sensor: Option<SensorSize>,
    /// Format options (the YARP channel).
    pub reader: ReaderOptions,
}

/// A recording as a source.
pub struct ReplaySource {
    path: String,
    reader: Box<dyn EventReader>,
    notes: Vec<String>,
    delivered: u64,
    empty_is_error: bool,
    sensor: SensorSize,
    filter: SensorFilter,
    pending: Vec<Event>,
    next: usize,
    newest_us: i64,
    backwards: u64,
    ended: bool,
}

impl std::fmt::Debug for ReplaySource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ReplaySource")
            .field("path", &self.path)
            .field("sensor", &self.sensor)
            .finish_non_exhaustive()
    }
}

impl ReplaySource {
    /// Opens `path`; `sensor` supplies the sensor size for header-less formats (and must
    /// agree with the size a file declares).
    pub fn open(path: &Path, sensor: Option<SensorSize>) -> Result<Self, SourceError> {
        Self::open_with(
            path,
            &ReplayOptions {
                sensor,
                ..ReplayOptions::default()
            },
        )
    }

    /// Opens `path` with `options`.
    pub fn open_with(path: &Path, options: &ReplayOptions) -> Result<Self, SourceError> {
        let name = path.display().to_string();
        let opened =
            open_reader_with(path, &options.reader).map_err(|error| SourceError::Format {
                path: name.clone(),
                error,
            })?;
        let reader = opened.reader;
        let sensor = match (options.sensor, reader.sensor()) {
            (Some(given), Some(declared)) if given != declared => {
                return Err(SourceError::Config(format!(
                    "{name}: the file declares a {}x{} sensor; the given {}x{} conflicts with it (leave --sensor / [camera.replay] sensor out)",
                    declared.width, declared.height, given.width, given.height
                )));
            }
            (given, declared) => given.or(declared),
        };
        let sensor = sensor.ok_or_else(|| {
            SourceError::NoSensor(format!(
                "{name}: the {} format declares no sensor size; give one ([camera.replay] sensor = [W, H] or --sensor WxH)",
                reader.format().name()
            ))
        })?;
        for n in &opened.notes {
            tracing::info!("{name}: {n}");
        }
        Ok(ReplaySource {
            path: name,
            reader,
            notes: opened.notes,
            delivered: 0,
            empty_is_error: true,
            sensor,
            filter: SensorFilter::new(sensor),
            pending: Vec::with_capacity(READ_BLOCK),
            next: 0,
            newest_us: i64::MIN,
            backwards: 0,
            ended: false,
        })
    }

    /// The format being read.
    pub fn format(&self) -> crate::formats::Format {
        self.reader.format()
    }

    /// Bytes of the file consumed so far.
    pub fn bytes_read(&self) -> u64 {
        self.reader.bytes_read()
    }

    /// What the user should be told about choices made for them (the YARP channel taken).
    pub fn notes(&self) -> &[String] {
        &self.notes
    }

    /// By default a recording that ends without delivering anything, while its reader knows
    /// why (events only on the other YARP channel), is an error (`SourceError::Empty`);
    /// `evcatch info` turns that off to print the counts instead.
    pub fn set_empty_is_error(&mut self, on: bool) {
        self.empty_is_error = on;
    }

    /// What was read past so far, and why: the reader's counts plus the events outside the
    /// sensor and out of time order that this source dropped.
    pub fn report(&self) -> ReadReport {
        let mut r = self.reader.report();
        r.skip(
            format!(
                "events outside the {}x{} sensor or with a polarity other than 0/1",
                self.sensor.width, self.sensor.height
            ),
            self.filter.dropped(),
        );
        r.skip("events going back in time", self.backwards);
        r
    }

    /// Ensures `pending[next..]` is not empty unless the file has ended.
    fn refill(&mut self) -> Result<(), SourceError> {
        while self.next >= self.pending.len() && !self.ended {
            self.pending.clear();
            self.next = 0;
            let n = self
                .reader
                .read_events(&mut self.pending, READ_BLOCK)
                .map_err(|error| SourceError::Format {
                    path: self.path.clone(),
                    error,
                })?;
            if n == 0 {
                self.ended = true;
                if self.delivered == 0
                    && self.empty_is_error
                    && let Some(why) = self.reader.report().empty_because
                {
                    return Err(SourceError::Empty {
                        path: self.path.clone(),
                        why,
                    });
                }
            }
            self.filter.apply(&mut self.pending);
            self.delivered += self.pending.len() as u64;
        }
        Ok(())
    }
}

impl EventSource for ReplaySource {
    fn sensor(&self) -> SensorSize {
        self.sensor
    }

    fn start_us(&mut self) -> Result<i64, SourceError> {
        self.refill()?;
        Ok(self.pending.get(self.next).map_or(0, |e| e.t_us))
    }

    fn fill(&mut self, t_end_us: i64, chunk: &mut Chunk) -> Result<bool, SourceError> {
        loop {
            self.refill()?;
            let Some(e) = self.pending.get(self.next) else {
                return Ok(false);
            };
            if e.t_us >= t_end_us {
                return Ok(true);
            }
            self.next += 1;
            if e.t_us < self.newest_us {
                // Time going backwards in a recording: counted and skipped, so every consumer
                // sees a monotonic stream.
                self.backwards += 1;
                continue;
            }
            self.newest_us = e.t_us;
            chunk.events.push(*e);
        }
    }

    fn dropped(&self) -> u64 {
        self.filter.dropped() + self.backwards
    }

    fn next_event_us(&mut self) -> Result<Option<i64>, SourceError> {
        self.refill()?;
        Ok(self.pending.get(self.next).map(|e| e.t_us))
    }
}

/// A recording played again and again, shifted in time so the stream stays monotonic.
#[derive(Debug)]
pub struct Repeating {
    path: std::path::PathBuf,
    options: ReplayOptions,
    inner: ReplaySource,
    offset_us: i64,
    last_us: i64,
    dropped_before: u64,
    events_this_pass: u64,
}

impl Repeating {
    /// Opens `path` for endless replay.
    pub fn open(path: &Path, sensor: Option<SensorSize>) -> Result<Self, SourceError> {
        Self::open_with(
            path,
            ReplayOptions {
                sensor,
                ..ReplayOptions::default()
            },
        )
    }

    /// Opens `path` for endless replay with `options`.
    pub fn open_with(path: &Path, options: ReplayOptions) -> Result<Self, SourceError> {
        let inner = ReplaySource::open_with(path, &options)?;
        Ok(Repeating {
            path: path.to_owned(),
            options,
            inner,
            offset_us: 0,
            last_us: 0,
            dropped_before: 0,
            events_this_pass: 0,
        })
    }
}

impl EventSource for Repeating {
    fn sensor(&self) -> SensorSize {
        self.inner.sensor()
    }

    fn start_us(&mut self) -> Result<i64, SourceError> {
        self.inner.start_us()
    }

    fn fill(&mut self, t_end_us: i64, chunk: &mut Chunk) -> Result<bool, SourceError> {
        let first = chunk.events.len();
        let more = self.inner.fill(t_end_us - self.offset_us, chunk)?;
        for e in &mut chunk.events[first..] {
            e.t_us += self.offset_us;
        }
        self.last_us = chunk.events.last().map_or(self.last_us, |e| e.t_us);
        self.events_this_pass += (chunk.events.len() - first) as u64;
        if !more {
            if self.events_this_pass == 0 {
                return Ok(false); // nothing to repeat
            }
            self.events_this_pass = 0;
            // Start again one millisecond after the last event of this pass.
            self.dropped_before += self.inner.dropped();
            self.inner = ReplaySource::open_with(&self.path, &self.options)?;
            let start = self.inner.start_us()?;
            self.offset_us = self.last_us.max(t_end_us) + 1_000 - start;
        }
        Ok(true)
    }

    fn dropped(&self) -> u64 {
        self.dropped_before + self.inner.dropped()
    }

    fn next_event_us(&mut self) -> Result<Option<i64>, SourceError> {
        Ok(self.inner.next_event_us()?.map(|t| t + self.offset_us))
    }
}

/// The source `cfg` asks for (the simulator rendering the lab `setup`, or a recording; a live
/// stream is read by the camera shell through `live::LiveReceiver`, which paces itself).
pub fn open_source(
    cfg: &CameraConfig,
    setup: &SetupConfig,
) -> Result<Box<dyn EventSource>, SourceError> {
    match &cfg.source {
        Source::Sim => Ok(Box::new(SimSource::new(cfg, setup)?)),
        Source::Replay => {
            let file = cfg
                .replay
                .file
                .as_ref()
                .ok_or_else(|| SourceError::Config("[camera.replay] file is not set".into()))?;
            let options = ReplayOptions {
                sensor: cfg.replay.sensor.map(|[w, h]| SensorSize {
                    width: w,
                    height: h,
                }),
                reader: ReaderOptions {
                    channel: cfg.replay.channel,
                },
            };
            if cfg.replay.repeat {
                Ok(Box::new(Repeating::open_with(file, options)?))
            } else {
                Ok(Box::new(ReplaySource::open_with(file, &options)?))
            }
        }
        Source::Network(addr) => Err(SourceError::Config(format!(
            "{addr} is a live stream, not a source that can be replayed"
        ))),
        Source::Usb(rest) => Err(SourceError::Config(format!(
            "usb:{rest} is a live camera, not a source that can be replayed"
        ))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One event far in the future (a flipped byte) is a gap crossed in one step: the windows
    /// a reader steps through stay few, whatever the jump.
    #[test]
    fn a_time_jump_is_crossed_in_one_step() {
        let dir = std::env::temp_dir().join(format!("evcatch-gap-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let path = dir.join("jump.txt");
        std::fs::write(
            &path,
            "0.000001 10 10 1\n0.000002 11 10 1\n100000000.0 12 10 1\n",
        )
        .expect("write");
        let sensor = SensorSize {
            width: 304,
            height: 240,
        };
        let mut src = ReplaySource::open(&path, Some(sensor)).expect("opens");
        let window = 50_000;
        let mut t = src.start_us().expect("start");
        let (mut steps, mut events) = (0, 0);
        let mut chunk = Chunk::default();
        loop {
            chunk.clear();
            t += window;
            let more = src.fill(t, &mut chunk).expect("reads");
            events += chunk.events.len();
            steps += 1;
            if !more {
                break;
            }
            if chunk.events.is_empty() {
                let next = skip_gap(&mut src, t, window).expect("peeks");
                assert_eq!((next - t) % window, 0, "windows stay on the grid");
                t = next;
            }
            assert!(steps < 10, "stepping window by window through the gap");
        }
        assert_eq!(events, 3);
        assert_eq!(src.next_event_us().expect("ended"), None);
        // A consumer with state steps through SETTLE_US first, then skips the rest.
        let mut src = ReplaySource::open(&path, Some(sensor)).expect("opens");
        let mut t = src.start_us().expect("start");
        let (quiet_since, mut steps) = (t + window, 0);
        loop {
            chunk.clear();
            t += window;
            if !src.fill(t, &mut chunk).expect("reads") {
                break;
            }
            steps += 1;
            if chunk.events.is_empty() {
                t = skip_settled_gap(&mut src, t, window, quiet_since).expect("peeks");
            }
            assert!(steps < 2 * SETTLE_US / window, "never skipped");
        }
        assert!(
            steps >= SETTLE_US / window,
            "skipped before settling: {steps} steps"
        );
        // A paced replay crosses the long gap at once, keeping KEPT_PAUSE_US of it, on the
        // grid; a pause shorter than SETTLE_US is not skipped.
        let mut src = ReplaySource::open(&path, Some(sensor)).expect("opens");
        let t = src.start_us().expect("start") + window;
        chunk.clear();
        src.fill(t, &mut chunk).expect("reads");
        let to = skip_long_gap(&mut src, t, window).expect("peeks");
        assert_eq!((to - t) % window, 0, "windows stay on the grid");
        let next = 100_000_000_000_000;
        assert!(
            next - to >= KEPT_PAUSE_US && next - to < KEPT_PAUSE_US + window,
            "{to}"
        );
        let short = dir.join("pause.txt");
        std::fs::write(&short, "0.000001 10 10 1\n3.0 12 10 1\n").expect("write");
        let mut src = ReplaySource::open(&short, Some(sensor)).expect("opens");
        let t = src.start_us().expect("start") + window;
        chunk.clear();
        src.fill(t, &mut chunk).expect("reads");
        assert_eq!(skip_long_gap(&mut src, t, window).expect("peeks"), t);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
