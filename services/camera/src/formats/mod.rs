//! Event recording formats: streaming readers (constant memory, format detected from content)
//! and writers.
//!
//! Every reader turns bytes into `ipc_schema::Event`s in the recording's own time base (µs).
//! A reader never panics and never loops forever on bad input: corrupt, truncated or foreign
//! bytes give one `FormatError` that names the byte offset. Events outside the sensor are the
//! caller's business (`SensorFilter` counts and drops them), so a reader reports what the
//! file says.

pub mod aedat4;
pub mod aedat4_write;
#[cfg(test)]
mod conformance;
pub mod ecd;
pub mod error;
pub mod evt2;
pub mod evt3;
pub mod evt_header;
pub mod sensor_filter;
pub mod yarp;

pub use error::{FormatError, FormatErrorKind};
pub use sensor_filter::SensorFilter;

use ipc_schema::Event;
use std::io::Read;
use std::path::Path;

/// The recording formats evcatch reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Format {
    /// iniVation AEDAT 4.0 (event packets; LZ4 or zstd compression).
    Aedat4,
    /// Prophesee EVT 2.0 RAW.
    Evt2,
    /// Prophesee EVT 3.0 RAW.
    Evt3,
    /// Event Camera Dataset text: `t x y p` per line, t in seconds.
    Ecd,
    /// YARP `AE` datalog (`data.log`) of the iCub event-driven lab.
    YarpAe,
}

impl Format {
    /// Lower-case name (`aedat4`, `evt2`, `evt3`, `ecd`, `yarp`).
    pub fn name(self) -> &'static str {
        match self {
            Format::Aedat4 => "aedat4",
            Format::Evt2 => "evt2",
            Format::Evt3 => "evt3",
            Format::Ecd => "ecd",
            Format::YarpAe => "yarp",
        }
    }

    /// The format of a `name()`.
    pub fn from_name(name: &str) -> Option<Format> {
        [
            Format::Aedat4,
            Format::Evt2,
            Format::Evt3,
            Format::Ecd,
            Format::YarpAe,
        ]
        .into_iter()
        .find(|f| f.name() == name)
    }
}

/// A sensor size in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SensorSize {
    /// Columns.
    pub width: u16,
    /// Rows.
    pub height: u16,
}

/// A streaming event reader.
pub trait EventReader {
    /// The format being read.
    fn format(&self) -> Format;
    /// The sensor size the file declares, if it declares one.
    fn sensor(&self) -> Option<SensorSize>;
    /// Appends up to `max` events to `out` (`max` ≥ 1); returns how many were appended.
    /// `Ok(0)` means the end of the stream. Memory stays bounded by `max` plus one block of
    /// the file format, whatever the file length.
    fn read_events(&mut self, out: &mut Vec<Event>, max: usize) -> Result<usize, FormatError>;
    /// Bytes consumed from the input so far (for progress and error offsets).
    fn bytes_read(&self) -> u64;
    /// What the reader has read past so far without delivering it, and why, and (for formats
    /// that interleave several sensors) events per channel: `evcatch info` prints it, so no
    /// word of a file disappears without a count.
    fn report(&self) -> ReadReport {
        ReadReport::default()
    }
}

/// What a reader read past, with counts (see `EventReader::report`).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ReadReport {
    /// DVS events per channel the file holds, delivered or not (YARP: `left`, `right`).
    pub channels: Vec<(&'static str, u64)>,
    /// Things read past without being delivered: (what and why, count). Zero counts are left
    /// out.
    pub skipped: Vec<(String, u64)>,
    /// Set when the reader delivered nothing although the file holds events it was told not
    /// to deliver (a YARP channel chosen that holds none): one line saying what to do.
    pub empty_because: Option<String>,
}

impl ReadReport {
    /// Adds a skipped count (left out when zero).
    pub fn skip(&mut self, what: impl Into<String>, count: u64) {
        if count > 0 {
            self.skipped.push((what.into(), count));
        }
    }
}

/// A streaming event writer.
pub trait EventWriter {
    /// Appends events (in time order).
    fn write_events(&mut self, events: &[Event]) -> Result<(), FormatError>;
    /// Flushes everything; the file is complete only after this returns Ok.
    fn finish(self: Box<Self>) -> Result<(), FormatError>;
}

/// Guesses the format from the first bytes of a file (at least 64 bytes when available).
pub fn detect(head: &[u8]) -> Option<Format> {
    if head.starts_with(b"#!AER-DAT4.0") {
        return Some(Format::Aedat4);
    }
    if head.starts_with(b"% ") || head.starts_with(b"%\n") {
        let text = String::from_utf8_lossy(&head[..head.len().min(4096)]).to_ascii_lowercase();
        if text.contains("evt 3.0") || text.contains("format evt3") || text.contains("evt3") {
            return Some(Format::Evt3);
        }
        if text.contains("evt 2.0") || text.contains("format evt2") || text.contains("evt2") {
            return Some(Format::Evt2);
        }
        return None;
    }
    // Text formats: look at the first lines that are neither blank nor comments.
    let text = String::from_utf8_lossy(&head[..head.len().min(4096)]);
    if let Some(line) = text
        .lines()
        .map(str::trim)
        .find(|l| !l.is_empty() && !l.starts_with('#'))
    {
        let words: Vec<&str> = line.split_whitespace().collect();
        // YARP datalog: "<seq> <time> [<time>] TAG (…)" — a counter, one or two stamps, a tag.
        if words.len() >= 4
            && words[0].parse::<u64>().is_ok()
            && words[1].parse::<f64>().is_ok()
            && line.contains('(')
        {
            let tag_at = if words[2].parse::<f64>().is_ok() {
                3
            } else {
                2
            };
            if words.get(tag_at).is_some_and(|w| {
                w.chars()
                    .all(|c| c.is_ascii_uppercase() || c.is_ascii_digit())
            }) {
                return Some(Format::YarpAe);
            }
        }
        // ECD: "t x y p".
        if words.len() == 4
            && words[0].parse::<f64>().is_ok()
            && words[1].parse::<u32>().is_ok()
            && words[2].parse::<u32>().is_ok()
            && words[3].parse::<u8>().is_ok()
        {
            return Some(Format::Ecd);
        }
    }
    None
}

/// Format chosen by a file name's extension (for writers).
pub fn format_from_extension(path: &Path) -> Option<Format> {
    match path.extension()?.to_str()?.to_ascii_lowercase().as_str() {
        "aedat4" => Some(Format::Aedat4),
        "raw" | "evt2" => Some(Format::Evt2),
        "evt3" => Some(Format::Evt3),
        "txt" | "ecd" => Some(Format::Ecd),
        "log" => Some(Format::YarpAe),
        _ => None,
    }
}

/// Options for opening a recording.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReaderOptions {
    /// The camera of a stereo YARP log; `None`: the one channel present, and the left when
    /// the log holds both. Other formats refuse a channel.
    pub channel: Option<yarp::YarpChannel>,
}

/// A reader opened with `open_reader_with`, and what the user should be told about the choice
/// made for them (one line each).
pub struct Opened {
    /// The reader.
    pub reader: Box<dyn EventReader>,
    /// Notes for the user: which YARP channel was taken and what the other holds.
    pub notes: Vec<String>,
}

/// Opens a recording with `options`, detecting its format from its first bytes.
pub fn open_reader_with(path: &Path, options: &ReaderOptions) -> Result<Opened, FormatError> {
    let format = detect_file(path)?;
    let open_input = || -> Result<Box<dyn Read>, FormatError> {
        let file = evcatch_runtime::input::open(path).map_err(|e| FormatError::io(0, &e))?;
        Ok(Box::new(std::io::BufReader::with_capacity(1 << 16, file)))
    };
    let mut notes = Vec::new();
    let reader = match (format, options.channel) {
        (Format::YarpAe, Some(channel)) => yarp::reader_channel(open_input()?, channel)?,
        (Format::YarpAe, None) => {
            // Reading the log twice costs little (text, parsed at >100 MB/s) and is the only way
            // to know which cameras it holds before the first event is delivered.
            let [left, right] = yarp::count_channels(open_input()?);
            let channel = if left == 0 && right > 0 {
                notes.push(format!(
                    "YARP log: only the right camera (channel bit 22 set): reading its {right} events"
                ));
                yarp::YarpChannel::Right
            } else {
                if right > 0 {
                    notes.push(format!(
                        "YARP log holds both cameras: reading the left ({left} events); the right holds {right} (--channel right or both)"
                    ));
                }
                yarp::YarpChannel::Left
            };
            yarp::reader_channel(open_input()?, channel)?
        }
        (other, Some(channel)) => {
            return Err(FormatError::new(
                FormatErrorKind::Unsupported,
                0,
                &format!(
                    "channel {} applies to stereo YARP logs; this is {} (leave --channel / [camera.replay] channel out)",
                    channel.name(),
                    other.name()
                ),
            ));
        }
        (other, None) => reader_for(other, open_input()?)?,
    };
    Ok(Opened { reader, notes })
}

/// The format of the file at `path`, from its first bytes.
fn detect_file(path: &Path) -> Result<Format, FormatError> {
    let mut f = evcatch_runtime::input::open(path).map_err(|e| FormatError::io(0, &e))?;
    let mut head = vec![0u8; 4096];
    let mut n = 0;
    while n < head.len() {
        match f.read(&mut head[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(FormatError::io(n as u64, &e)),
        }
    }
    head.truncate(n);
    detect(&head).ok_or_else(|| {
        FormatError::new(
            FormatErrorKind::UnknownFormat,
            0,
            "not AEDAT4, EVT 2.0/3.0, ECD text or a YARP AE log",
        )
    })
}

/// Opens a recording, detecting its format from its first bytes (a YARP log: the left camera).
pub fn open_reader(path: &Path) -> Result<Box<dyn EventReader>, FormatError> {
    let format = detect_file(path)?;
    let file = evcatch_runtime::input::open(path).map_err(|e| FormatError::io(0, &e))?;
    let input = std::io::BufReader::with_capacity(1 << 16, file);
    reader_for(format, Box::new(input))
}

/// A reader of `format` over any byte stream.
pub fn reader_for(
    format: Format,
    input: Box<dyn Read>,
) -> Result<Box<dyn EventReader>, FormatError> {
    match format {
        Format::Aedat4 => aedat4::reader(input),
        Format::Evt2 => evt2::reader(input),
        Format::Evt3 => evt3::reader(input),
        Format::Ecd => ecd::reader(input),
        Format::YarpAe => yarp::reader(input),
    }
}

/// A writer of `format` for a sensor of `sensor` pixels.
pub fn writer_for(
    format: Format,
    output: Box<dyn std::io::Write>,
    sensor: SensorSize,
) -> Result<Box<dyn EventWriter>, FormatError> {
    match format {
        Format::Aedat4 => aedat4_write::writer(output, sensor),
        Format::Ecd => ecd::writer(output, sensor),
        Format::Evt2 => evt2::writer(output, sensor),
        Format::Evt3 => evt3::writer(output, sensor),
        Format::YarpAe => yarp::writer(output, sensor),
    }
}

/// Decodes `data` as `format` to the end or the first error, with a bound on the number of
/// calls: what the fuzz targets and the random-bytes tests run. Returns the events read.
pub fn decode_bounded(format: Format, data: &[u8]) -> usize {
    let input: Box<dyn Read> = Box::new(std::io::Cursor::new(data.to_vec()));
    let Ok(mut r) = reader_for(format, input) else {
        return 0;
    };
    let (mut out, mut total) = (Vec::new(), 0);
    // Every call makes progress, ends or fails: more calls than bytes would be a hang.
    for _ in 0..(data.len() + 2) {
        out.clear();
        match r.read_events(&mut out, 4096) {
            Ok(0) | Err(_) => break,
            Ok(n) => total += n,
        }
    }
    total
}

#[cfg(test)]
mod detect_tests {
    use super::*;

    #[test]
    fn text_formats_are_detected_past_comments_and_non_event_lines() {
        assert_eq!(detect(b"# events\n\n0.000100 3 4 1\n"), Some(Format::Ecd));
        assert_eq!(
            detect(b"12 1612345678.5 IMUS (1 2)\n13 1612345678.6 AE (5 6)\n"),
            Some(Format::YarpAe)
        );
        assert_eq!(detect(b"7 1.25 1.5 AE (1 2 3 4)\n"), Some(Format::YarpAe));
        assert_eq!(detect(b"#!AER-DAT4.0\r\n"), Some(Format::Aedat4));
        assert_eq!(detect(b"hello world\n"), None);
        assert_eq!(detect(b""), None);
    }
}
