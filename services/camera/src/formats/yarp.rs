//! YARP `AE` datalog (`data.log` written by `yarpdatadumper` from a robotology/event-driven
//! event port, as recorded in the iCub event-driven lab).
//!
//! Each line is `<seq> <time> AE (<ts> <addr> <ts> <addr> ...)`: the dumper's packet number and
//! its (wall-clock) envelope time, then the `vBottle` as text — a tag and a list of 32-bit words,
//! with no count or header word, one `(timestamp, address)` pair per event. A line may hold
//! several `TAG (list)` sections (`AE (...) FLOW (...)`); only `AE` sections are decoded.
//! What this reader assumes, and where it comes from (robotology/event-driven unless named):
//!
//! * Address word (`lib/include/event-driven/vCodec.h` default 24-bit codec,
//!   `ev2/event-driven/core/codec.h`, event-driven-robotics/bimvee `importIitYarp.py`):
//!   bit 0 polarity, x from bit 1, y from bit 12, bit 22 channel (0 = left, 1 = right camera),
//!   bits 23.. mark non-DVS words (ATIS exposure/APS, skin, IMU, audio samples share `AE`
//!   bottles in zynqGrabber output). The 2017-era codec declares x as bits 1–10 and y as bits
//!   12–20 (bit 11 filler, bit 21 a corner flag); ev2 and bimvee widen them to bits 1–11 and
//!   12–21 for larger sensors. We decode the wide fields: they agree on every ATIS (304×240)
//!   recording, read Gen3/Gen4 recordings correctly, and a corner-flagged event from an old
//!   processing stage lands outside the sensor (so `SensorFilter` drops it) instead of
//!   silently aliasing.
//! * Polarity: event-driven's C++ treats `p == 1` as positive (vPreProcess sends `p == 0` to
//!   its "NEG" ports; the Prophesee bridge stores Metavision's `p`, 1 = ON). We map bit 0 = 1
//!   to ON. Note that bimvee inverts it on import and export.
//! * Timestamps: a 30-bit tick counter (`VLIB_TIMER_BITS` = 30) of 80 ns ticks
//!   (`VLIB_CLOCK_PERIOD_NS` = 80), masked with `2^30 - 1` on decode (`codec_vEvent.cpp`), so a
//!   set top bit (the old "timestamp word" marker) is ignored. Both are build options, not
//!   stored in the file; the Prophesee bridge wants 1000 ns. `YarpAeReader::with_options`
//!   takes another tick length.
//! * There is no sensor size anywhere in `data.log` or `info.log`, and the 24-bit codec is
//!   used for 304×240 ATIS and larger Prophesee sensors alike, so `sensor()` is `None`.
//! * ev2's binary bottles (`AE <duration> "<escaped bytes>"`, bimvee `exportAsEv2`) are
//!   reported as `Unsupported`.

use super::{
    EventReader, EventWriter, Format, FormatError, FormatErrorKind, ReadReport, SensorSize,
};
use ipc_schema::Event;
use std::io::{BufRead, BufReader, Read, Write};

/// Tick length of event-driven's default build (`VLIB_CLOCK_PERIOD_NS`), in nanoseconds.
pub const DEFAULT_TICK_NS: u32 = 80;
/// The timestamp counter wraps after 2^30 ticks (`VLIB_TIMER_BITS`).
const WRAP: i64 = 1 << 30;
const TS_MASK: u32 = (1 << 30) - 1;
/// Any of these bits set means the word is not a DVS event (bimvee's `dvsBool`).
const NON_DVS: u32 = 0xFF80_0000;
/// A bottle line longer than this is refused rather than buffered (about 3 M events).
const MAX_LINE: u64 = 64 << 20;

/// Which camera of a stereo log to read (the address word's bit 22).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum YarpChannel {
    /// Channel bit 0: the left camera.
    Left,
    /// Channel bit 1: the right camera.
    Right,
    /// Both cameras on one pixel grid (only meaningful when they see the same scene apart
    /// from a small offset; evcatch tracks on one sensor).
    Both,
}

impl YarpChannel {
    /// `left`, `right` or `both`.
    pub fn name(self) -> &'static str {
        match self {
            YarpChannel::Left => "left",
            YarpChannel::Right => "right",
            YarpChannel::Both => "both",
        }
    }

    /// Whether an event of channel bit `bit` is kept.
    fn keeps(self, bit: usize) -> bool {
        match self {
            YarpChannel::Left => bit == 0,
            YarpChannel::Right => bit == 1,
            YarpChannel::Both => true,
        }
    }
}

impl std::str::FromStr for YarpChannel {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.trim().to_ascii_lowercase().as_str() {
            "left" | "0" => Ok(YarpChannel::Left),
            "right" | "1" => Ok(YarpChannel::Right),
            "both" => Ok(YarpChannel::Both),
            other => Err(format!(
                "channel `{other}` is not left, right or both (the YARP address's bit 22)"
            )),
        }
    }
}

/// A streaming YARP `AE` reader over `input`, keeping the left camera (channel 0).
pub fn reader(input: Box<dyn Read>) -> Result<Box<dyn EventReader>, FormatError> {
    reader_channel(input, YarpChannel::Left)
}

/// A streaming YARP `AE` reader keeping `channel`. Stereo logs interleave both cameras in one
/// time base; evcatch consumes one sensor at a time, and mixing them would put two images on
/// one pixel grid, so `Both` is only ever an explicit choice.
pub fn reader_channel(
    input: Box<dyn Read>,
    channel: YarpChannel,
) -> Result<Box<dyn EventReader>, FormatError> {
    Ok(Box::new(YarpAeReader::with_options(
        input,
        channel,
        DEFAULT_TICK_NS,
    )?))
}

/// DVS events per channel (`[left, right]`) in a whole log: what `open_reader_with` reads
/// first when no channel is chosen, to take the one channel present. Counts up to the first
/// error (the real read reports that error where it is).
pub fn count_channels(input: Box<dyn Read>) -> [u64; 2] {
    let Ok(mut r) = YarpAeReader::with_options(input, YarpChannel::Both, DEFAULT_TICK_NS) else {
        return [0, 0];
    };
    let mut out = Vec::with_capacity(1 << 16);
    loop {
        out.clear();
        match r.read_events(&mut out, 1 << 16) {
            Ok(0) | Err(_) => return r.channel_events,
            Ok(_) => {}
        }
    }
}

/// A streaming YARP `AE` writer: channel 0, 80 ns ticks, at most `EVENTS_PER_BOTTLE` events per
/// line. `sensor` is not written (the format has no place for it). The line's time field holds
/// the first event's time in seconds (the recording's time base, not a wall clock). Times are
/// stored modulo the 30-bit counter (85.9 s), so readers see the first event's time modulo
/// that, and consecutive events must be less than 42.9 s apart for the wrap to be recoverable.
pub fn writer(
    output: Box<dyn Write>,
    sensor: SensorSize,
) -> Result<Box<dyn EventWriter>, FormatError> {
    let _ = sensor;
    Ok(Box::new(YarpAeWriter {
        out: output,
        buf: Vec::new(),
        flushed: 0,
        seq: 0,
        last_ticks: None,
    }))
}

/// Where the reader is within the current line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum State {
    /// Need the next line.
    Idle,
    /// Between `TAG (list)` sections of a bottle line.
    Sections,
    /// Inside the list of an `AE` section.
    InAe,
}

/// Streaming YARP `AE` reader. Use it directly (rather than through `reader`) for the
/// counters of what was skipped.
pub struct YarpAeReader {
    input: BufReader<Box<dyn Read>>,
    /// The current line, reused for every line.
    line: Vec<u8>,
    /// File offset of `line[0]`.
    line_start: u64,
    /// End of the line's content (before '\n').
    content_end: usize,
    has_newline: bool,
    cur: usize,
    state: State,
    line_no: u64,
    saw_ae: bool,
    /// A timestamp word waiting for its address word.
    pending_ts: Option<u32>,
    channel: YarpChannel,
    /// DVS events seen per channel bit (kept or not).
    channel_events: [u64; 2],
    tick_ns: u32,
    last_raw: Option<u32>,
    /// Unwrapped time in ticks.
    ticks: i64,
    skipped_lines: u64,
    non_dvs_words: u64,
    other_channel: u64,
    /// Once failed, the same error again, so callers can't loop past corruption.
    failed: Option<FormatError>,
}

impl YarpAeReader {
    /// A reader keeping `channel`, with timestamp ticks of `tick_ns` nanoseconds.
    pub fn with_options(
        input: Box<dyn Read>,
        channel: YarpChannel,
        tick_ns: u32,
    ) -> Result<Self, FormatError> {
        if tick_ns == 0 {
            return Err(FormatError::new(
                FormatErrorKind::Unsupported,
                0,
                "YARP AE tick length must be > 0 ns",
            ));
        }
        Ok(YarpAeReader {
            input: BufReader::with_capacity(1 << 16, input),
            line: Vec::new(),
            line_start: 0,
            content_end: 0,
            has_newline: false,
            cur: 0,
            state: State::Idle,
            line_no: 0,
            saw_ae: false,
            pending_ts: None,
            channel,
            channel_events: [0, 0],
            tick_ns,
            last_raw: None,
            ticks: 0,
            skipped_lines: 0,
            non_dvs_words: 0,
            other_channel: 0,
            failed: None,
        })
    }

    /// Non-blank lines that were not `AE` bottles (other bottle types, images, text).
    pub fn skipped_lines(&self) -> u64 {
        self.skipped_lines
    }

    /// Words in `AE` bottles that are not DVS events (IMU, skin, audio, exposure samples).
    pub fn non_dvs_words(&self) -> u64 {
        self.non_dvs_words
    }

    /// DVS events of the channel not selected.
    pub fn other_channel_events(&self) -> u64 {
        self.other_channel
    }

    fn error(&self, kind: FormatErrorKind, at: usize, what: &str) -> FormatError {
        FormatError::new(
            kind,
            self.line_start + at as u64,
            &format!("line {}: {what}", self.line_no),
        )
    }

    /// Reads the next line into `line`; `Ok(false)` at end of input.
    fn next_line(&mut self) -> Result<bool, FormatError> {
        self.line_start += self.line.len() as u64;
        self.line.clear();
        self.cur = 0;
        let n = (&mut self.input)
            .take(MAX_LINE)
            .read_until(b'\n', &mut self.line)
            .map_err(|e| FormatError::io(self.line_start, &e))?;
        if n == 0 {
            return Ok(false);
        }
        self.line_no += 1;
        self.has_newline = self.line.last() == Some(&b'\n');
        if !self.has_newline && self.line.len() as u64 >= MAX_LINE {
            return Err(self.error(
                FormatErrorKind::Corrupt,
                0,
                &format!("longer than {MAX_LINE} bytes"),
            ));
        }
        self.content_end = self.line.len() - self.has_newline as usize;
        Ok(true)
    }

    /// Decides what the new line is: sets `Sections` at its first tag, or skips it.
    fn start_line(&mut self) {
        let b = &self.line[..self.content_end];
        let mut i = skip_ws(b, 0);
        if i == b.len() {
            self.state = State::Idle;
            return;
        }
        // `<seq> <rx time> [<tx time>]` before the bottle: yarpdatadumper can log both stamps.
        let mut numbers = 0;
        while i < b.len() && (b[i].is_ascii_digit() || b[i] == b'-' || b[i] == b'.') {
            let start = i;
            while i < b.len() && matches!(b[i], b'0'..=b'9' | b'.' | b'-' | b'+' | b'e' | b'E') {
                i += 1;
            }
            if i < b.len() && !is_ws(b[i]) || !b[start..i].iter().any(u8::is_ascii_digit) {
                numbers = 0;
                break;
            }
            numbers += 1;
            i = skip_ws(b, i);
        }
        if !(1..=3).contains(&numbers) || i == b.len() || !b[i].is_ascii_alphabetic() {
            self.skipped_lines += 1;
            self.state = State::Idle;
            return;
        }
        self.cur = i;
        self.saw_ae = false;
        self.pending_ts = None;
        self.state = State::Sections;
    }

    /// Handles one `TAG (...)` section (or the end of the line) at `cur`.
    fn next_section(&mut self) -> Result<(), FormatError> {
        let b = &self.line[..self.content_end];
        let i = skip_ws(b, self.cur);
        if i == b.len() {
            if !self.saw_ae {
                self.skipped_lines += 1;
            }
            self.state = State::Idle;
            return Ok(());
        }
        let mut j = i;
        while j < b.len() && (b[j].is_ascii_alphanumeric() || b[j] == b'_') {
            j += 1;
        }
        let tag_is_ae = &b[i..j] == b"AE";
        let k = skip_ws(b, j);
        let opens = k < b.len() && b[k] == b'(';
        if j == i || (j < b.len() && !is_ws(b[j]) && b[j] != b'(') {
            return self.not_a_section(i);
        }
        if tag_is_ae {
            if opens {
                self.cur = k + 1;
                self.saw_ae = true;
                self.pending_ts = None;
                self.state = State::InAe;
                return Ok(());
            }
            if k < b.len() && (b[k].is_ascii_digit() || b[k] == b'"') {
                return Err(self.error(
                    FormatErrorKind::Unsupported,
                    i,
                    "binary (ev2) AE bottle; only integer-list AE bottles are supported",
                ));
            }
            return Err(self.error(FormatErrorKind::Corrupt, k, "AE is not followed by '('"));
        }
        if !opens {
            return self.not_a_section(i);
        }
        // Another event type's list: step over it, nested lists included.
        let mut depth = 0usize;
        let mut m = k;
        while m < b.len() {
            match b[m] {
                b'(' => depth += 1,
                b')' => {
                    depth -= 1;
                    if depth == 0 {
                        break;
                    }
                }
                _ => {}
            }
            m += 1;
        }
        if m == b.len() {
            return self.not_a_section(i);
        }
        self.cur = m + 1;
        Ok(())
    }

    /// Text that is not a `TAG (list)` section: a foreign line is skipped, but garbage after an
    /// `AE` section means the bottle itself is malformed.
    fn not_a_section(&mut self, at: usize) -> Result<(), FormatError> {
        if self.saw_ae {
            if !self.has_newline && at >= self.content_end {
                return Err(self.error(
                    FormatErrorKind::Truncated,
                    at,
                    "input ends inside the bottle",
                ));
            }
            return Err(self.error(
                FormatErrorKind::Corrupt,
                at,
                "unexpected text in the AE bottle line",
            ));
        }
        self.skipped_lines += 1;
        self.state = State::Idle;
        Ok(())
    }

    /// Decodes words of the `AE` list at `cur` until `max` events are in `out` or the list ends.
    fn decode_ae(
        &mut self,
        out: &mut Vec<Event>,
        max: usize,
        n: &mut usize,
    ) -> Result<(), FormatError> {
        let end = self.content_end;
        while *n < max {
            let i = skip_ws(&self.line[..end], self.cur);
            if i == end {
                let (kind, what) = if self.has_newline {
                    (FormatErrorKind::Corrupt, "AE bottle is not closed by ')'")
                } else {
                    (
                        FormatErrorKind::Truncated,
                        "input ends inside the AE bottle",
                    )
                };
                return Err(self.error(kind, i, what));
            }
            if self.line[i] == b')' {
                if self.pending_ts.is_some() {
                    return Err(self.error(
                        FormatErrorKind::Corrupt,
                        i,
                        "odd number of words in the AE bottle (a timestamp without its address)",
                    ));
                }
                self.cur = i + 1;
                self.state = State::Sections;
                return Ok(());
            }
            let (word, next) = match parse_word(&self.line[..end], i) {
                Some(v) => v,
                None => {
                    return Err(self.error(
                        FormatErrorKind::Corrupt,
                        i,
                        "AE bottle word is not a 32-bit integer",
                    ));
                }
            };
            if next == end && !self.has_newline {
                // A word at the very end of a cut input may itself be cut short.
                return Err(self.error(
                    FormatErrorKind::Truncated,
                    next,
                    "input ends inside the AE bottle",
                ));
            }
            self.cur = next;
            match self.pending_ts.take() {
                None => self.pending_ts = Some(word),
                Some(ts) => {
                    if let Some(ev) = self.event(ts, word) {
                        out.push(ev);
                        *n += 1;
                    }
                }
            }
        }
        Ok(())
    }

    /// Unwraps `ts` and decodes `addr`; `None` for words that are not kept.
    fn event(&mut self, ts: u32, addr: u32) -> Option<Event> {
        let raw = ts & TS_MASK;
        // Every word shares the sensor's counter, whatever its type or channel, so all of them
        // advance the unwrapping. The step is taken modulo 2^30 into [-2^29, 2^29): a drop by
        // more than half the range is a wrap, and a small drop is an event slightly out of
        // order (stereo streams merge two sources), not a wrap.
        match self.last_raw {
            None => self.ticks = raw as i64,
            Some(last) => {
                let d = (raw.wrapping_sub(last) & TS_MASK) as i64;
                let d = if d >= WRAP / 2 { d - WRAP } else { d };
                self.ticks = self.ticks.saturating_add(d);
            }
        }
        self.last_raw = Some(raw);
        if addr & NON_DVS != 0 {
            self.non_dvs_words += 1;
            return None;
        }
        let bit = ((addr >> 22) & 1) as usize;
        self.channel_events[bit] += 1;
        if !self.channel.keeps(bit) {
            self.other_channel += 1;
            return None;
        }
        let ns = self.ticks as i128 * self.tick_ns as i128;
        let t_us = ns
            .div_euclid(1000)
            .clamp(i64::MIN as i128, i64::MAX as i128) as i64;
        Some(Event {
            t_us,
            x: ((addr >> 1) & 0x7FF) as u16,
            y: ((addr >> 12) & 0x3FF) as u16,
            polarity: (addr & 1) as u8,
            _pad: [0; 3],
        })
    }

    fn step(
        &mut self,
        out: &mut Vec<Event>,
        max: usize,
        n: &mut usize,
    ) -> Result<bool, FormatError> {
        match self.state {
            State::Idle => {
                if !self.next_line()? {
                    return Ok(false);
                }
                self.start_line();
            }
            State::Sections => self.next_section()?,
            State::InAe => self.decode_ae(out, max, n)?,
        }
        Ok(true)
    }
}

impl EventReader for YarpAeReader {
    fn format(&self) -> Format {
        Format::YarpAe
    }

    fn sensor(&self) -> Option<SensorSize> {
        None
    }

    fn read_events(&mut self, out: &mut Vec<Event>, max: usize) -> Result<usize, FormatError> {
        if let Some(e) = &self.failed {
            return Err(e.clone());
        }
        let mut n = 0;
        while n < max {
            match self.step(out, max, &mut n) {
                Ok(true) => {}
                Ok(false) => break,
                Err(e) => {
                    // Events decoded before the error are good: they come first, the error
                    // with the next call and every call after it.
                    self.failed = Some(e.clone());
                    if n > 0 {
                        break;
                    }
                    return Err(e);
                }
            }
        }
        Ok(n)
    }

    fn report(&self) -> ReadReport {
        let mut r = ReadReport {
            channels: vec![
                ("left", self.channel_events[0]),
                ("right", self.channel_events[1]),
            ],
            ..ReadReport::default()
        };
        r.skip(
            "words in AE bottles that are not DVS events (IMU, skin, audio, exposure)",
            self.non_dvs_words,
        );
        let other = match self.channel {
            YarpChannel::Left => "right",
            YarpChannel::Right => "left",
            YarpChannel::Both => "",
        };
        r.skip(
            format!("events of the {other} camera (channel bit 22; choose with --channel)"),
            self.other_channel,
        );
        r.skip("lines that are not AE bottles", self.skipped_lines);
        let kept = match self.channel {
            YarpChannel::Left => self.channel_events[0],
            YarpChannel::Right => self.channel_events[1],
            YarpChannel::Both => 1,
        };
        if kept == 0 && self.other_channel > 0 {
            r.empty_because = Some(format!(
                "the {} camera holds no events; the {other} holds {}: choose it with \
                 --channel {other} (or [camera.replay] channel = \"{other}\")",
                self.channel.name(),
                self.other_channel
            ));
        }
        r
    }

    fn bytes_read(&self) -> u64 {
        self.line_start
            + if self.state == State::Idle {
                self.line.len()
            } else {
                self.cur
            } as u64
    }
}

#[inline]
fn is_ws(c: u8) -> bool {
    c == b' ' || c == b'\t' || c == b'\r'
}

#[inline]
fn skip_ws(b: &[u8], mut i: usize) -> usize {
    while i < b.len() && is_ws(b[i]) {
        i += 1;
    }
    i
}

/// A word of the list: YARP prints int32 (so negative when the top bit is set), other tools
/// print uint32; both mean the same 32 bits.
#[inline]
fn parse_word(b: &[u8], mut i: usize) -> Option<(u32, usize)> {
    let neg = b.get(i) == Some(&b'-');
    if neg {
        i += 1;
    }
    let start = i;
    let mut v: i64 = 0;
    while i < b.len() && b[i].is_ascii_digit() {
        v = v * 10 + (b[i] - b'0') as i64;
        if v > u32::MAX as i64 {
            return None;
        }
        i += 1;
    }
    if i == start || (i < b.len() && !is_ws(b[i]) && b[i] != b')') {
        return None;
    }
    if neg {
        if v > 1 << 31 {
            return None;
        }
        Some(((-v) as i32 as u32, i))
    } else {
        Some((v as u32, i))
    }
}

/// Events per bottle line; bimvee groups by 2 ms, which is a few hundred to thousands.
const EVENTS_PER_BOTTLE: usize = 1000;

/// Streaming YARP `AE` writer.
struct YarpAeWriter {
    out: Box<dyn Write>,
    buf: Vec<u8>,
    flushed: u64,
    seq: u64,
    /// Unwrapped ticks of the previous event, to refuse gaps a reader could not unwrap.
    last_ticks: Option<i64>,
}

impl YarpAeWriter {
    fn refuse(&self, k: usize, what: &str) -> FormatError {
        FormatError::new(
            FormatErrorKind::Corrupt,
            self.flushed,
            &format!("event {k} of the batch: {what}"),
        )
    }
}

impl EventWriter for YarpAeWriter {
    fn write_events(&mut self, events: &[Event]) -> Result<(), FormatError> {
        use std::fmt::Write as _;
        for (c, chunk) in events.chunks(EVENTS_PER_BOTTLE).enumerate() {
            let mut line = String::with_capacity(chunk.len() * 20 + 48);
            let t0 = chunk[0].t_us;
            if t0 < 0 {
                return Err(self.refuse(c * EVENTS_PER_BOTTLE, "negative time"));
            }
            let _ = write!(
                line,
                "{} {}.{:06} AE (",
                self.seq,
                t0 / 1_000_000,
                t0 % 1_000_000
            );
            let mut last = self.last_ticks;
            for (j, e) in chunk.iter().enumerate() {
                let k = c * EVENTS_PER_BOTTLE + j;
                if e.t_us < 0 {
                    return Err(self.refuse(k, "negative time"));
                }
                if e.polarity > 1 || e.x > 0x7FF || e.y > 0x3FF {
                    return Err(self.refuse(
                        k,
                        "polarity > 1, x > 2047 or y > 1023 do not fit the AE word",
                    ));
                }
                // Ceiling, so that the reader's floor of ticks × 80 ns gives the same µs back.
                let ns = e.t_us as i128 * 1000;
                let ticks = ((ns + DEFAULT_TICK_NS as i128 - 1) / DEFAULT_TICK_NS as i128) as i64;
                if let Some(prev) = last
                    && (ticks - prev).abs() >= WRAP / 2
                {
                    return Err(self.refuse(k, "more than 42.9 s from the previous event; the 30-bit counter can't carry it"));
                }
                last = Some(ticks);
                let addr = ((e.y as u32) << 12) | ((e.x as u32) << 1) | e.polarity as u32;
                if j > 0 {
                    line.push(' ');
                }
                let _ = write!(line, "{} {}", (ticks as u64 as u32) & TS_MASK, addr);
            }
            line.push_str(")\n");
            self.last_ticks = last;
            self.seq += 1;
            self.buf.extend_from_slice(line.as_bytes());
            if self.buf.len() >= 1 << 16 {
                self.out
                    .write_all(&self.buf)
                    .map_err(|e| FormatError::io(self.flushed, &e))?;
                self.flushed += self.buf.len() as u64;
                self.buf.clear();
            }
        }
        Ok(())
    }

    fn finish(mut self: Box<Self>) -> Result<(), FormatError> {
        self.out
            .write_all(&self.buf)
            .map_err(|e| FormatError::io(self.flushed, &e))?;
        self.flushed += self.buf.len() as u64;
        self.out
            .flush()
            .map_err(|e| FormatError::io(self.flushed, &e))
    }
}

#[cfg(test)]
// A test should stop at the first unexpected error, which is what unwrap does.
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use std::cell::RefCell;
    use std::io::Cursor;
    use std::rc::Rc;

    fn ev(t_us: i64, x: u16, y: u16, p: u8) -> Event {
        Event {
            t_us,
            x,
            y,
            polarity: p,
            _pad: [0; 3],
        }
    }

    fn open(data: &[u8], channel: u8) -> YarpAeReader {
        let channel = if channel == 0 {
            YarpChannel::Left
        } else {
            YarpChannel::Right
        };
        YarpAeReader::with_options(
            Box::new(Cursor::new(data.to_vec())),
            channel,
            DEFAULT_TICK_NS,
        )
        .unwrap()
    }

    fn drain(r: &mut dyn EventReader, max: usize) -> Result<Vec<Event>, FormatError> {
        let mut out = Vec::new();
        for _ in 0..10_000_000 {
            let before = out.len();
            let n = r.read_events(&mut out, max)?;
            assert_eq!(out.len() - before, n);
            assert!(n <= max);
            if n == 0 {
                return Ok(out);
            }
        }
        panic!("reader did not terminate");
    }

    fn read_all(data: &[u8]) -> Result<Vec<Event>, FormatError> {
        drain(&mut open(data, 0), 1000)
    }

    #[test]
    fn decodes_every_address_field() {
        // Hand-computed: p = bit 0, x = bits 1–11, y = bits 12–21, channel = bit 22.
        let text = b"0 1.0 AE (0 1 0 2 0 4094 0 4096 0 4190208 0 979551 0 4194304 0 4194305)\n";
        let evs = read_all(text).unwrap();
        assert_eq!(
            evs,
            vec![
                ev(0, 0, 0, 1),
                ev(0, 1, 0, 0),
                ev(0, 2047, 0, 0),
                ev(0, 0, 1, 0),
                ev(0, 0, 1023, 0),
                ev(0, 303, 239, 1)
            ]
        );
        let mut r = open(text, 1);
        assert_eq!(
            drain(&mut r, 100).unwrap(),
            vec![ev(0, 0, 0, 0), ev(0, 0, 0, 1)]
        );
        assert_eq!(r.other_channel_events(), 6);
        assert_eq!(r.sensor(), None);
        assert_eq!(r.format(), Format::YarpAe);
    }

    #[test]
    fn converts_80_ns_ticks_to_microseconds() {
        // 12 ticks = 960 ns, 13 = 1040 ns, 12500 = 1 ms, 2^30 - 1 = 85 899 345.84 µs.
        let text = b"0 0.5 AE (12 0 13 0 12500 0)\n";
        let t: Vec<i64> = read_all(text).unwrap().iter().map(|e| e.t_us).collect();
        assert_eq!(t, vec![0, 1, 1000]);
        assert_eq!(
            read_all(b"0 0.5 AE (1073741823 0)\n").unwrap()[0].t_us,
            85_899_345
        );
        let mut r = YarpAeReader::with_options(
            Box::new(Cursor::new(b"0 0 AE (7 0)\n".to_vec())),
            YarpChannel::Left,
            1000,
        )
        .unwrap();
        assert_eq!(drain(&mut r, 10).unwrap()[0].t_us, 7);
    }

    #[test]
    fn unwraps_the_30_bit_counter() {
        // 2^30 - 125 then 125: 250 ticks later across the wrap = 20 µs.
        let text = b"0 0 AE (1073741699 0 125 0)\n1 0 AE (600000000 0 5 0 2 0)\n";
        let t: Vec<i64> = read_all(text).unwrap().iter().map(|e| e.t_us).collect();
        let w = 1i64 << 30;
        assert_eq!(t[0], 1_073_741_699 * 80 / 1000);
        assert_eq!(t[1], (w + 125) * 80 / 1000);
        // A jump forward by more than half the range is a straggler from before the wrap…
        assert_eq!(t[2], 600_000_000 * 80 / 1000);
        // …and the counter then wraps once, not twice.
        assert_eq!(t[3], (w + 5) * 80 / 1000);
        // A small drop is an out-of-order event, not a wrap.
        assert_eq!(t[4], (w + 2) * 80 / 1000);
        // The top bits (old timestamp marker, YARP's signed print) are masked off:
        // -2140812352 = 0x8065CBC0 → 0x0065CBC0 = 6671296 ticks = 533703.68 µs.
        let t = read_all(b"0 0 AE (-2140812352 0 2154154944 2)\n").unwrap();
        assert_eq!(t, vec![ev(533_703, 0, 0, 0), ev(533_703, 1, 0, 0)]);
    }

    #[test]
    fn selects_one_channel() {
        let text = b"1 0.1 AE (100 2 200 4194306 300 6 400 4194310)\n";
        let left = drain(
            reader(Box::new(Cursor::new(text.to_vec())))
                .unwrap()
                .as_mut(),
            10,
        )
        .unwrap();
        assert_eq!(left, vec![ev(8, 1, 0, 0), ev(24, 3, 0, 0)]);
        let mut r =
            reader_channel(Box::new(Cursor::new(text.to_vec())), YarpChannel::Right).unwrap();
        let right = drain(r.as_mut(), 10).unwrap();
        assert_eq!(right, vec![ev(16, 1, 0, 0), ev(32, 3, 0, 0)]);
        let report = r.report();
        assert_eq!(report.channels, vec![("left", 2), ("right", 2)]);
        assert!(report.empty_because.is_none());
        let both = drain(
            reader_channel(Box::new(Cursor::new(text.to_vec())), YarpChannel::Both)
                .unwrap()
                .as_mut(),
            10,
        )
        .unwrap();
        assert_eq!(both.len(), 4);
        assert_eq!(count_channels(Box::new(Cursor::new(text.to_vec()))), [2, 2]);
        assert_eq!("RIGHT".parse::<YarpChannel>(), Ok(YarpChannel::Right));
        assert!(
            "2".parse::<YarpChannel>()
                .unwrap_err()
                .contains("left, right or both")
        );
    }

    #[test]
    fn a_right_camera_log_read_as_left_says_why_it_is_empty() {
        // Every address has bit 22 set, as in the lab's /vPreProcess/right:o log.
        let text = b"1 0.1 AE (100 4194306 200 4194308)\n2 0.2 AE (300 4194310)\n";
        let mut r = reader(Box::new(Cursor::new(text.to_vec()))).unwrap();
        assert!(drain(r.as_mut(), 10).unwrap().is_empty());
        let report = r.report();
        assert_eq!(report.channels, vec![("left", 0), ("right", 3)]);
        let why = report.empty_because.unwrap();
        assert!(
            why.contains("left camera holds no events; the right holds 3"),
            "{why}"
        );
        assert!(why.contains("--channel right"), "{why}");
        assert_eq!(count_channels(Box::new(Cursor::new(text.to_vec()))), [0, 3]);
    }

    #[test]
    fn skips_and_counts_lines_that_are_not_ae_bottles() {
        let text = b"Type: Bottle;\n\n1 0.1 IMUS (1 2 3 4)\n2 0.2 AE (10 2)\n\
            1368 1571751370.660680 [mat] [rgb] (3 230400 8 320 240) {45 43}\n\
            hello\n3 0.3 FLOW (1 2 3 4) AE (20 4)\n4 0.4 AE (30 6) SKE (1 (2 3))\n5 0.5 0.51 AE (40 8)\n";
        let mut r = open(text, 0);
        let evs = drain(&mut r, 100).unwrap();
        assert_eq!(
            evs.iter().map(|e| e.x).collect::<Vec<_>>(),
            vec![1, 2, 3, 4]
        );
        assert_eq!(r.skipped_lines(), 4);
        assert_eq!(r.bytes_read(), text.len() as u64);
    }

    #[test]
    fn skips_non_dvs_words_in_ae_bottles() {
        // Bit 23 (exposure/APS), 24 (skin), 25 (IMU sample); they still advance the clock.
        let text = b"0 0 AE (1000 8388608 2000 16777216 3000 33554432 4000 2)\n";
        let mut r = open(text, 0);
        assert_eq!(drain(&mut r, 10).unwrap(), vec![ev(320, 1, 0, 0)]);
        assert_eq!(r.non_dvs_words(), 3);
    }

    #[test]
    fn crlf_and_final_line_without_newline_are_fine() {
        let evs = read_all(b"0 0 AE (125 3)\r\n1 0 AE ( 250 5 )").unwrap();
        assert_eq!(evs, vec![ev(10, 1, 0, 1), ev(20, 2, 0, 1)]);
    }

    #[test]
    fn malformed_bottles_are_corrupt_with_offsets() {
        let cases: [(&[u8], u64); 7] = [
            (b"0 0 AE (1 2)\n1 0 AE (1 x2)\n", 23),
            (b"0 0 AE (1 2 3)\n", 13),
            (b"0 0 AE (1 2\n1 0 AE (3 4)\n", 11),
            (b"0 0 AE (4294967296 2)\n", 8),
            (b"0 0 AE (-2147483649 2)\n", 8),
            (b"0 0 AE [1 2]\n", 7),
            (b"0 0 AE (1 2) junk\n", 13),
        ];
        for (bad, offset) in cases {
            let e = read_all(bad).unwrap_err();
            assert_eq!(
                e.kind,
                FormatErrorKind::Corrupt,
                "{:?}: {}",
                String::from_utf8_lossy(bad),
                e
            );
            assert_eq!(
                e.offset,
                offset,
                "{:?}: {}",
                String::from_utf8_lossy(bad),
                e
            );
        }
        let mut r = open(b"0 0 AE (1 2)\n1 0 AE (1 x2)\n", 0);
        let mut out = Vec::new();
        // The event before the bad word comes first, the error with the next call.
        assert_eq!(r.read_events(&mut out, 10).unwrap(), 1);
        let e = r.read_events(&mut out, 10).unwrap_err();
        assert!(e.message.contains("line 2"), "{}", e.message);
        assert_eq!(out.len(), 1);
        assert_eq!(r.read_events(&mut out, 10).unwrap_err(), e);
    }

    #[test]
    fn bottle_cut_at_end_of_input_is_truncated() {
        let e = read_all(b"0 0 AE (1 2)\n1 0 AE (3 4 5").unwrap_err();
        assert_eq!(e.kind, FormatErrorKind::Truncated);
        assert_eq!(e.offset, 26);
        assert_eq!(
            read_all(b"0 0 AE (3 4 ").unwrap_err().kind,
            FormatErrorKind::Truncated
        );
    }

    #[test]
    fn ev2_binary_bottles_are_unsupported() {
        let e = read_all(b"0 0.5 AE 1234 \"\x01\x02\"\n").unwrap_err();
        assert_eq!(e.kind, FormatErrorKind::Unsupported);
        assert_eq!(e.offset, 6);
    }

    #[test]
    fn small_max_carries_the_rest_of_a_bottle_over() {
        let mut text = Vec::new();
        let mut expect = Vec::new();
        for line in 0..5u32 {
            let mut words = Vec::new();
            for k in 0..17u32 {
                let ts = 1_073_741_000u32.wrapping_add((line * 17 + k) * 125) & TS_MASK;
                words.push(format!("{ts} {}", (k << 1) | (line & 1)));
            }
            text.extend_from_slice(
                format!("{line} 0.{line} AE ({})\n", words.join(" ")).as_bytes(),
            );
        }
        for line in 0..5i64 {
            for k in 0..17i64 {
                expect.push(ev(
                    (1_073_741_000 + (line * 17 + k) * 125) * 80 / 1000,
                    k as u16,
                    0,
                    (line & 1) as u8,
                ));
            }
        }
        for max in [1, 2, 5, 16, 17, 18, 1000] {
            let mut r = open(&text, 0);
            assert_eq!(drain(&mut r, max).unwrap(), expect, "max {max}");
            assert_eq!(r.bytes_read(), text.len() as u64);
        }
    }

    #[test]
    fn detect_recognises_yarp() {
        assert_eq!(
            super::super::detect(b"0 1571751370.660680 AE (-2140812352 15133 -2140811609 13118)\n"),
            Some(Format::YarpAe)
        );
        assert_eq!(
            super::super::detect(b"12 0.000000 AE (1 2)\n"),
            Some(Format::YarpAe)
        );
    }

    #[derive(Clone, Default)]
    struct Shared(Rc<RefCell<Vec<u8>>>);

    impl Write for Shared {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            self.0.borrow_mut().extend_from_slice(buf);
            Ok(buf.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn write_read_round_trip() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(9);
        let mut t = rng.random_range(0..80_000_000i64);
        let events: Vec<Event> = (0..3000)
            .map(|_| {
                t += rng.random_range(0..200_000);
                ev(
                    t,
                    rng.random_range(0..2048),
                    rng.random_range(0..1024),
                    rng.random_range(0..2),
                )
            })
            .collect();
        let sink = Shared::default();
        let mut w = writer(
            Box::new(sink.clone()),
            SensorSize {
                width: 304,
                height: 240,
            },
        )
        .unwrap();
        w.write_events(&events[..1234]).unwrap();
        w.write_events(&events[1234..]).unwrap();
        w.finish().unwrap();
        let text = sink.0.borrow().clone();
        assert_eq!(super::super::detect(&text[..4096]), Some(Format::YarpAe));
        assert_eq!(drain(&mut open(&text, 0), 77).unwrap(), events);

        let sink = Shared::default();
        let mut w = writer(
            Box::new(sink),
            SensorSize {
                width: 304,
                height: 240,
            },
        )
        .unwrap();
        assert!(w.write_events(&[ev(-1, 0, 0, 0)]).is_err());
        assert!(w.write_events(&[ev(0, 2048, 0, 0)]).is_err());
        assert!(
            w.write_events(&[ev(0, 0, 0, 0), ev(50_000_000, 0, 0, 0)])
                .is_err()
        );
    }

    #[test]
    fn random_bytes_never_panic_and_terminate() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(43);
        let alphabet = b"0123456789 .\n\r\t-()AEIMUS\"";
        for k in 0..200 {
            let len = rng.random_range(0..4096);
            let mut data = Vec::with_capacity(len + 64);
            if k % 3 == 0 {
                data.extend_from_slice(b"0 0.1 AE (1 2 3 4)\n1 0.2 AE (5 6");
            }
            for _ in 0..len {
                let b = if k % 2 == 0 {
                    alphabet[rng.random_range(0..alphabet.len())]
                } else {
                    rng.random()
                };
                data.push(b);
            }
            let mut r = open(&data, (k % 2) as u8);
            let mut out = Vec::new();
            for _ in 0..(data.len() + 2) {
                match r.read_events(&mut out, rng.random_range(1..50)) {
                    Ok(0) | Err(_) => break,
                    Ok(_) => {}
                }
            }
            assert!(r.bytes_read() <= data.len() as u64);
        }
    }
}
