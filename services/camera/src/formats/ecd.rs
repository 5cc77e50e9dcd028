//! Event Camera Dataset text (`events.txt` of Mueggler et al.): one `t x y p` line per event,
//! `t` in seconds as a decimal, `p` 0 (OFF) or 1 (ON).
//!
//! The reader parses straight out of reused byte blocks (no `String` per line, no float
//! parsing): text is the slowest format evcatch reads, and going through `f64` would lose
//! microseconds at large times (`f64` has ~15.9 significant digits; `1234567.123456` s already
//! needs 13 and some recordings carry Unix times).

use super::{
    EventReader, EventWriter, Format, FormatError, FormatErrorKind, ReadReport, SensorSize,
};
use ipc_schema::Event;
use std::io::{Read, Write};

/// First block size; large enough that refills and compaction are rare.
const BLOCK: usize = 256 * 1024;
/// A line longer than this is not ECD; refusing it keeps memory bounded on foreign input.
const MAX_LINE: usize = 1 << 20;
/// `read` may legitimately be interrupted, but not forever.
const MAX_INTERRUPTS: u32 = 1000;

/// A streaming ECD reader over `input`. ECD has no header, so `sensor()` is `None`.
pub fn reader(input: Box<dyn Read>) -> Result<Box<dyn EventReader>, FormatError> {
    Ok(Box::new(EcdReader::new(input)))
}

/// A streaming ECD writer. `sensor` is accepted for symmetry with the other writers but not
/// written: ECD has nowhere to put it.
pub fn writer(
    output: Box<dyn Write>,
    sensor: SensorSize,
) -> Result<Box<dyn EventWriter>, FormatError> {
    let _ = sensor;
    Ok(Box::new(EcdWriter {
        out: output,
        buf: Vec::with_capacity(OUT_BLOCK + 64),
        flushed: 0,
    }))
}

/// Streaming ECD reader state: one block buffer, reused for the whole file.
struct EcdReader {
    input: Box<dyn Read>,
    buf: Vec<u8>,
    /// Next unparsed byte in `buf`.
    pos: usize,
    /// End of valid data in `buf`.
    filled: usize,
    /// End of the last complete line in `buf` (or `filled` at end of input): lines before it
    /// can be parsed in one pass without checking for the end of the block.
    complete: usize,
    eof: bool,
    /// File offset of `buf[0]`.
    base: u64,
    /// Lines consumed so far (for error messages).
    line_no: u64,
    /// Events delivered so far (lines minus these are blank or comment lines).
    events: u64,
    /// Once a reader has failed it keeps failing the same way, so callers can't loop on it.
    failed: Option<FormatError>,
}

/// Why a line did not parse.
enum LineError {
    Malformed(&'static str),
    /// The line ended before all four fields; `Truncated` if the input ended there.
    EndedEarly(usize),
    Negative,
    Polarity,
    Coordinate,
    TimeRange,
}

impl EcdReader {
    fn new(input: Box<dyn Read>) -> Self {
        EcdReader {
            input,
            buf: vec![0; BLOCK],
            pos: 0,
            filled: 0,
            complete: 0,
            eof: false,
            base: 0,
            line_no: 0,
            events: 0,
            failed: None,
        }
    }

    /// Makes at least one complete line available after `pos`; `Ok(false)` at end of input.
    fn fill(&mut self) -> Result<bool, FormatError> {
        let mut interrupts = 0;
        loop {
            if self.pos > 0 {
                self.buf.copy_within(self.pos..self.filled, 0);
                self.filled -= self.pos;
                self.base += self.pos as u64;
                self.pos = 0;
                self.complete = 0;
            }
            if self.eof {
                self.complete = self.filled;
                return Ok(self.filled > 0);
            }
            if self.filled == self.buf.len() {
                if self.buf.len() >= MAX_LINE {
                    return Err(FormatError::new(
                        FormatErrorKind::Corrupt,
                        self.base,
                        &format!(
                            "line {}: longer than {} bytes, not ECD text",
                            self.line_no + 1,
                            MAX_LINE
                        ),
                    ));
                }
                let len = (self.buf.len() * 2).min(MAX_LINE);
                self.buf.resize(len, 0);
            }
            let old = self.filled;
            match self.input.read(&mut self.buf[old..]) {
                Ok(0) => self.eof = true,
                // A reader claiming more than it was given is broken; don't index past the block.
                Ok(n) => self.filled = (old + n).min(self.buf.len()),
                Err(e)
                    if e.kind() == std::io::ErrorKind::Interrupted
                        && interrupts < MAX_INTERRUPTS =>
                {
                    interrupts += 1;
                    continue;
                }
                Err(e) => return Err(FormatError::io(self.base + old as u64, &e)),
            }
            if self.eof {
                self.complete = self.filled;
                return Ok(self.filled > 0);
            }
            if let Some(k) = self.buf[old..self.filled].iter().rposition(|&c| c == b'\n') {
                self.complete = old + k + 1;
                return Ok(true);
            }
        }
    }

    fn line_error(&self, start: usize, e: LineError) -> FormatError {
        let line = self.line_no + 1;
        let (kind, what) = match e {
            LineError::Malformed(what) => (FormatErrorKind::Corrupt, what),
            LineError::EndedEarly(at) => {
                // Only a last line without '\n' can have been cut by the end of the input.
                if self.eof && at >= self.complete {
                    (
                        FormatErrorKind::Truncated,
                        "input ends inside the line (expected `t x y p`)",
                    )
                } else {
                    (
                        FormatErrorKind::Corrupt,
                        "too few fields (expected `t x y p`)",
                    )
                }
            }
            LineError::Negative => (FormatErrorKind::Corrupt, "negative time"),
            LineError::Polarity => (FormatErrorKind::Corrupt, "polarity is not 0 or 1"),
            LineError::Coordinate => (FormatErrorKind::Corrupt, "coordinate does not fit 16 bits"),
            LineError::TimeRange => (
                FormatErrorKind::Corrupt,
                "time does not fit 64-bit microseconds",
            ),
        };
        FormatError::new(
            kind,
            self.base + start as u64,
            &format!("line {line}: {what}"),
        )
    }
}

impl EventReader for EcdReader {
    fn format(&self) -> Format {
        Format::Ecd
    }

    fn sensor(&self) -> Option<SensorSize> {
        None
    }

    fn read_events(&mut self, out: &mut Vec<Event>, max: usize) -> Result<usize, FormatError> {
        if let Some(e) = &self.failed {
            return Err(e.clone());
        }
        let mut n = 0;
        out.reserve(max.min(1 << 16));
        while n < max {
            if self.pos >= self.complete {
                match self.fill() {
                    Ok(true) => {}
                    Ok(false) => break,
                    Err(e) => {
                        // Events decoded before the error come first; the error comes with
                        // the next call and every call after it.
                        self.failed = Some(e.clone());
                        self.events += n as u64;
                        return if n > 0 { Ok(n) } else { Err(e) };
                    }
                }
            }
            // Locals keep the hot loop free of borrow juggling and repeated field loads.
            let data = &self.buf[..self.complete];
            let mut pos = self.pos;
            let mut lines = 0u64;
            let mut failure = None;
            while n < max && pos < data.len() {
                match parse_line(data, pos) {
                    Ok((ev, next)) => {
                        pos = next;
                        lines += 1;
                        if let Some(ev) = ev {
                            out.push(ev);
                            n += 1;
                        }
                    }
                    Err(e) => {
                        failure = Some(e);
                        break;
                    }
                }
            }
            self.pos = pos;
            self.line_no += lines;
            if let Some(e) = failure {
                let err = self.line_error(pos, e);
                self.failed = Some(err.clone());
                self.events += n as u64;
                return if n > 0 { Ok(n) } else { Err(err) };
            }
        }
        self.events += n as u64;
        Ok(n)
    }

    fn report(&self) -> ReadReport {
        let mut r = ReadReport::default();
        r.skip(
            "blank or comment lines",
            self.line_no.saturating_sub(self.events),
        );
        r
    }

    fn bytes_read(&self) -> u64 {
        self.base + self.pos as u64
    }
}

#[inline]
fn skip_blanks(b: &[u8], mut i: usize) -> usize {
    while i < b.len() && (b[i] == b' ' || b[i] == b'\t') {
        i += 1;
    }
    i
}

/// Is `i` at the end of the line (end of data, '\n', or "\r\n"/final '\r')?
#[inline]
fn at_line_end(b: &[u8], i: usize) -> bool {
    i >= b.len() || b[i] == b'\n' || (b[i] == b'\r' && (i + 1 == b.len() || b[i + 1] == b'\n'))
}

/// Index just past the line terminator at `i` (which `at_line_end` accepted).
#[inline]
fn past_line_end(b: &[u8], i: usize) -> usize {
    if i >= b.len() {
        b.len()
    } else if b[i] == b'\n' {
        i + 1
    } else {
        (i + 2).min(b.len())
    }
}

/// After a field: at least one blank, then the next field.
#[inline]
fn separator(b: &[u8], i: usize) -> Result<usize, LineError> {
    if at_line_end(b, i) {
        return Err(LineError::EndedEarly(i));
    }
    if b[i] != b' ' && b[i] != b'\t' {
        return Err(LineError::Malformed("expected a space between fields"));
    }
    let j = skip_blanks(b, i);
    if at_line_end(b, j) {
        return Err(LineError::EndedEarly(j));
    }
    Ok(j)
}

/// Scales a fraction with fewer than 6 digits to microseconds.
const POW10: [u64; 7] = [1, 10, 100, 1000, 10_000, 100_000, 1_000_000];

/// A decimal integer at `i`, capped at `limit`; `over` is the error beyond it.
#[inline]
fn uint(b: &[u8], mut i: usize, limit: u32, over: LineError) -> Result<(u32, usize), LineError> {
    let start = i;
    let mut v: u32 = 0;
    while i < b.len() && b[i].is_ascii_digit() {
        // Saturating keeps runs of zeros ("000001") legal without a per-digit limit check.
        v = v.saturating_mul(10).saturating_add((b[i] - b'0') as u32);
        i += 1;
    }
    if v > limit {
        return Err(over);
    }
    if i == start {
        return Err(LineError::Malformed("expected an unsigned integer"));
    }
    Ok((v, i))
}

/// Parses the line starting at `start`: the event (None for blank and comment lines) and the
/// index of the next line. `b` ends at a line end or at the end of the input.
#[inline]
fn parse_line(b: &[u8], start: usize) -> Result<(Option<Event>, usize), LineError> {
    let mut i = skip_blanks(b, start);
    if at_line_end(b, i) {
        return Ok((None, past_line_end(b, i)));
    }
    match b[i] {
        b'#' => {
            let end = b[i..]
                .iter()
                .position(|&c| c == b'\n')
                .map_or(b.len(), |k| i + k + 1);
            return Ok((None, end));
        }
        b'-' => return Err(LineError::Negative),
        _ => {}
    }

    // Time: integer seconds, then up to 6 fraction digits exactly, the 7th rounds half up
    // (digits beyond it can't change a half-up decision).
    // Up to 12 integer digits can't overflow (10^12 s = 10^18 µs < i64::MAX), so the common
    // case accumulates unchecked and only longer numbers take the checked path.
    let int_start = i;
    let mut secs: u64 = 0;
    while i < b.len() && b[i].is_ascii_digit() {
        secs = secs.wrapping_mul(10).wrapping_add((b[i] - b'0') as u64);
        i += 1;
    }
    let digits = i - int_start;
    if digits > 12 {
        secs = 0;
        for &c in &b[int_start..i] {
            secs = secs
                .checked_mul(10)
                .and_then(|s| s.checked_add((c - b'0') as u64))
                .ok_or(LineError::TimeRange)?;
        }
    }
    let mut frac: u64 = 0;
    let mut frac_digits = 0;
    let mut round_up = false;
    if i < b.len() && b[i] == b'.' {
        i += 1;
        let frac_start = i;
        while i < b.len() && b[i].is_ascii_digit() {
            if i - frac_start < 6 {
                frac = frac * 10 + (b[i] - b'0') as u64;
            } else if i - frac_start == 6 {
                round_up = b[i] >= b'5';
            }
            i += 1;
        }
        frac_digits = i - frac_start;
    }
    if digits + frac_digits == 0 {
        return Err(LineError::Malformed(
            "time is not a decimal number of seconds",
        ));
    }
    if frac_digits < 6 {
        frac *= POW10[6 - frac_digits];
    }
    let t_us = secs
        .checked_mul(1_000_000)
        .and_then(|t| t.checked_add(frac + round_up as u64))
        .filter(|&t| t <= i64::MAX as u64)
        .ok_or(LineError::TimeRange)? as i64;

    i = separator(b, i)?;
    if b[i] == b'-' {
        return Err(LineError::Coordinate);
    }
    let (x, j) = uint(b, i, u16::MAX as u32, LineError::Coordinate)?;
    i = separator(b, j)?;
    if b[i] == b'-' {
        return Err(LineError::Coordinate);
    }
    let (y, j) = uint(b, i, u16::MAX as u32, LineError::Coordinate)?;
    i = separator(b, j)?;
    if b[i] == b'-' || b[i] == b'+' {
        return Err(LineError::Polarity);
    }
    let (p, j) = uint(b, i, 1, LineError::Polarity)?;
    i = skip_blanks(b, j);
    if !at_line_end(b, i) {
        return Err(if b[i].is_ascii_digit() || b[i] == b'.' {
            LineError::Polarity
        } else {
            LineError::Malformed("unexpected text after the polarity")
        });
    }
    let ev = Event {
        t_us,
        x: x as u16,
        y: y as u16,
        polarity: p as u8,
        _pad: [0; 3],
    };
    Ok((Some(ev), past_line_end(b, i)))
}

/// Output is gathered in blocks so the underlying writer sees few, large writes.
const OUT_BLOCK: usize = 64 * 1024;

/// Streaming ECD writer.
struct EcdWriter {
    out: Box<dyn Write>,
    buf: Vec<u8>,
    /// Bytes handed to `out` so far (for error offsets).
    flushed: u64,
}

impl EcdWriter {
    fn flush_block(&mut self) -> Result<(), FormatError> {
        self.out
            .write_all(&self.buf)
            .map_err(|e| FormatError::io(self.flushed, &e))?;
        self.flushed += self.buf.len() as u64;
        self.buf.clear();
        Ok(())
    }
}

/// Appends the decimal digits of `v`.
#[inline]
fn push_uint(buf: &mut Vec<u8>, mut v: u64) {
    let mut tmp = [0u8; 20];
    let mut k = tmp.len();
    loop {
        k -= 1;
        tmp[k] = b'0' + (v % 10) as u8;
        v /= 10;
        if v == 0 {
            break;
        }
    }
    buf.extend_from_slice(&tmp[k..]);
}

impl EventWriter for EcdWriter {
    fn write_events(&mut self, events: &[Event]) -> Result<(), FormatError> {
        for (k, e) in events.iter().enumerate() {
            // Refuse what the reader would refuse, so every file written reads back.
            if e.t_us < 0 {
                return Err(FormatError::new(
                    FormatErrorKind::Corrupt,
                    self.flushed + self.buf.len() as u64,
                    &format!(
                        "event {k} of the batch has a negative time ({} µs); ECD times are ≥ 0",
                        e.t_us
                    ),
                ));
            }
            if e.polarity > 1 {
                return Err(FormatError::new(
                    FormatErrorKind::Corrupt,
                    self.flushed + self.buf.len() as u64,
                    &format!(
                        "event {k} of the batch has polarity {}; ECD polarity is 0 or 1",
                        e.polarity
                    ),
                ));
            }
            let t = e.t_us as u64;
            push_uint(&mut self.buf, t / 1_000_000);
            let frac = (t % 1_000_000) as u32;
            let mut digits = [b'.', b'0', b'0', b'0', b'0', b'0', b'0'];
            let mut f = frac;
            for d in digits[1..].iter_mut().rev() {
                *d = b'0' + (f % 10) as u8;
                f /= 10;
            }
            self.buf.extend_from_slice(&digits);
            self.buf.push(b' ');
            push_uint(&mut self.buf, e.x as u64);
            self.buf.push(b' ');
            push_uint(&mut self.buf, e.y as u64);
            self.buf.push(b' ');
            self.buf.push(b'0' + e.polarity);
            self.buf.push(b'\n');
            if self.buf.len() >= OUT_BLOCK {
                self.flush_block()?;
            }
        }
        Ok(())
    }

    fn finish(mut self: Box<Self>) -> Result<(), FormatError> {
        self.flush_block()?;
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

    fn read_all_max(data: &[u8], max: usize) -> Result<Vec<Event>, FormatError> {
        let mut r = reader(Box::new(Cursor::new(data.to_vec())))?;
        let mut out = Vec::new();
        let mut calls = 0;
        loop {
            let before = out.len();
            let n = r.read_events(&mut out, max)?;
            assert_eq!(out.len() - before, n);
            assert!(n <= max);
            if n == 0 {
                return Ok(out);
            }
            calls += 1;
            assert!(calls < 10_000_000);
        }
    }

    fn read_all(data: &[u8]) -> Result<Vec<Event>, FormatError> {
        read_all_max(data, 1000)
    }

    /// Hands out at most `chunk` bytes per read, to cross block boundaries everywhere.
    struct Trickle {
        data: Vec<u8>,
        pos: usize,
        chunk: usize,
    }

    impl Read for Trickle {
        fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
            let n = self.chunk.min(buf.len()).min(self.data.len() - self.pos);
            buf[..n].copy_from_slice(&self.data[self.pos..self.pos + n]);
            self.pos += n;
            Ok(n)
        }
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

    fn write_all(events: &[Event]) -> Result<Vec<u8>, FormatError> {
        let sink = Shared::default();
        let mut w = writer(
            Box::new(sink.clone()),
            SensorSize {
                width: 240,
                height: 180,
            },
        )?;
        w.write_events(events)?;
        w.finish()?;
        let v = sink.0.borrow().clone();
        Ok(v)
    }

    #[test]
    fn reads_exact_events_from_hand_written_lines() {
        let text = b"0.003811000 96 133 0\n0.003820001 127 171 1\n12 0 65535 1\n";
        let evs = read_all(text).unwrap();
        assert_eq!(
            evs,
            vec![
                ev(3811, 96, 133, 0),
                ev(3820, 127, 171, 1),
                ev(12_000_000, 0, 65535, 1)
            ]
        );
        let r = reader(Box::new(Cursor::new(text.to_vec()))).unwrap();
        assert_eq!(r.sensor(), None);
        assert_eq!(r.format(), Format::Ecd);
    }

    #[test]
    fn rounds_half_up_beyond_six_decimals() {
        let text = b"0.0000005 1 1 1\n0.00000049999 1 1 1\n1.9999995 1 1 1\n0.1234564999 1 1 1\n7. 1 1 0\n.5 1 1 0\n";
        let t: Vec<i64> = read_all(text).unwrap().iter().map(|e| e.t_us).collect();
        assert_eq!(t, vec![1, 0, 2_000_000, 123_456, 7_000_000, 500_000]);
    }

    #[test]
    fn large_times_are_exact() {
        let text = b"1234567.123456 5 6 1\n1700000000.999999 1 2 0\n9223372036854.775807 0 0 0\n";
        let t: Vec<i64> = read_all(text).unwrap().iter().map(|e| e.t_us).collect();
        assert_eq!(t, vec![1_234_567_123_456, 1_700_000_000_999_999, i64::MAX]);
        // One more µs no longer fits.
        let e = read_all(b"9223372036854.775808 0 0 0\n").unwrap_err();
        assert_eq!(e.kind, FormatErrorKind::Corrupt);
        let e = read_all(b"99999999999999999999 0 0 0\n").unwrap_err();
        assert_eq!(e.kind, FormatErrorKind::Corrupt);
    }

    #[test]
    fn spaces_tabs_and_crlf_are_accepted() {
        let text = b"  0.000001 1 2 1  \r\n\t0.000002\t3  4\t0\t\r\n0.000003 5 6 1\r\n";
        assert_eq!(
            read_all(text).unwrap(),
            vec![ev(1, 1, 2, 1), ev(2, 3, 4, 0), ev(3, 5, 6, 1)]
        );
    }

    #[test]
    fn blank_and_comment_lines_are_skipped() {
        let text =
            b"# ECD events\n\n   \n\r\n0.5 1 2 1\n# 1 2 3 4\n  # indented comment\n0.6 3 4 0";
        assert_eq!(
            read_all(text).unwrap(),
            vec![ev(500_000, 1, 2, 1), ev(600_000, 3, 4, 0)]
        );
    }

    #[test]
    fn final_line_without_newline_is_read() {
        assert_eq!(read_all(b"1 2 3 1").unwrap(), vec![ev(1_000_000, 2, 3, 1)]);
        assert_eq!(
            read_all(b"1 2 3 1\r").unwrap(),
            vec![ev(1_000_000, 2, 3, 1)]
        );
        assert_eq!(read_all(b"").unwrap(), vec![]);
    }

    #[test]
    fn malformed_line_is_corrupt_with_offset_and_line_number() {
        let text = b"0.1 1 2 1\n0.2 1 2 1\nhello world\n0.3 1 2 1\n";
        let mut r = reader(Box::new(Cursor::new(text.to_vec()))).unwrap();
        let mut out = Vec::new();
        // The events before the bad line come first, the error with the next call.
        assert_eq!(r.read_events(&mut out, 100).unwrap(), 2);
        assert_eq!(out.len(), 2);
        let e = r.read_events(&mut out, 100).unwrap_err();
        assert_eq!(e.kind, FormatErrorKind::Corrupt);
        assert_eq!(e.offset, 20);
        assert!(e.message.contains("line 3"), "{}", e.message);
        assert_eq!(out.len(), 2);
        // A failed reader stays failed instead of skipping ahead.
        assert_eq!(r.read_events(&mut out, 100).unwrap_err(), e);

        for (bad, offset) in [
            (&b"0.1 1 2 1\n0.2 1,2 1\n"[..], 10),
            (b"0.1 1 2 1 7\n", 0),
            (b"1e-3 1 2 1\n", 0),
            (b"0.1 1 2\n0.2 1 2 1\n", 0),
            (b"0.1 1 2 x\n", 0),
            (b"0.1 a 2 1\n", 0),
            (b"0.1  \n", 0),
        ] {
            let e = read_all(bad).unwrap_err();
            assert_eq!(
                e.kind,
                FormatErrorKind::Corrupt,
                "{:?}",
                String::from_utf8_lossy(bad)
            );
            assert_eq!(e.offset, offset, "{:?}", String::from_utf8_lossy(bad));
        }
    }

    #[test]
    fn negative_time_bad_polarity_and_big_coordinates_are_corrupt() {
        for (bad, what) in [
            (&b"0 1 1 1\n-0.5 1 2 1\n"[..], "negative time"),
            (b"0.5 1 2 -1\n", "polarity"),
            (b"0.5 1 2 2\n", "polarity"),
            (b"0.5 1 2 10\n", "polarity"),
            (b"0.5 65536 2 1\n", "16 bits"),
            (b"0.5 1 70000 1\n", "16 bits"),
            (b"0.5 -1 2 1\n", "16 bits"),
        ] {
            let e = read_all(bad).unwrap_err();
            assert_eq!(e.kind, FormatErrorKind::Corrupt);
            assert!(e.message.contains(what), "{} / {}", e.message, what);
        }
        assert_eq!(read_all(b"0 1 1 1\n-0.5 1 2 1\n").unwrap_err().offset, 8);
    }

    #[test]
    fn line_cut_by_end_of_input_is_truncated() {
        let e = read_all(b"0.1 1 2 1\n0.2 1 2").unwrap_err();
        assert_eq!(e.kind, FormatErrorKind::Truncated);
        assert_eq!(e.offset, 10);
        let e = read_all(b"0.1 1 2 1\n0.2 ").unwrap_err();
        assert_eq!(e.kind, FormatErrorKind::Truncated);
    }

    #[test]
    fn small_max_carries_over_without_loss_or_duplicates() {
        let mut text = Vec::new();
        let mut expect = Vec::new();
        for k in 0..100u16 {
            text.extend_from_slice(
                format!(
                    "{}.{:06} {} {} {}\n",
                    k / 10,
                    k as u32 * 777,
                    k,
                    k + 1,
                    k % 2
                )
                .as_bytes(),
            );
            expect.push(ev(
                (k / 10) as i64 * 1_000_000 + k as i64 * 777,
                k,
                k + 1,
                (k % 2) as u8,
            ));
            if k % 7 == 0 {
                text.extend_from_slice(b"# comment\n\n");
            }
        }
        for max in [1, 3, 7, 100, 1000] {
            assert_eq!(read_all_max(&text, max).unwrap(), expect, "max {max}");
        }
        for chunk in [1, 2, 5, 64] {
            let mut r = reader(Box::new(Trickle {
                data: text.clone(),
                pos: 0,
                chunk,
            }))
            .unwrap();
            let mut out = Vec::new();
            while r.read_events(&mut out, 3).unwrap() > 0 {}
            assert_eq!(out, expect, "chunk {chunk}");
            assert_eq!(r.bytes_read(), text.len() as u64);
        }
    }

    #[test]
    fn long_comment_line_crosses_blocks() {
        let mut text = b"0.1 1 2 1\n#".to_vec();
        text.extend(std::iter::repeat_n(b'x', BLOCK * 2 + 17));
        text.extend_from_slice(b"\n0.2 3 4 0\n");
        assert_eq!(
            read_all(&text).unwrap(),
            vec![ev(100_000, 1, 2, 1), ev(200_000, 3, 4, 0)]
        );
        // Beyond MAX_LINE a "line" is refused instead of buffered.
        let huge = vec![b'7'; MAX_LINE + 10];
        assert_eq!(read_all(&huge).unwrap_err().kind, FormatErrorKind::Corrupt);
    }

    #[test]
    fn bytes_read_counts_consumed_bytes() {
        let text = b"0.1 1 2 1\n0.2 1 2 1\n";
        let mut r = reader(Box::new(Cursor::new(text.to_vec()))).unwrap();
        let mut out = Vec::new();
        assert_eq!(r.read_events(&mut out, 1).unwrap(), 1);
        assert_eq!(r.bytes_read(), 10);
        assert_eq!(r.read_events(&mut out, 5).unwrap(), 1);
        assert_eq!(r.read_events(&mut out, 5).unwrap(), 0);
        assert_eq!(r.bytes_read(), 20);
    }

    #[test]
    fn writer_prints_six_decimals_exactly() {
        let text = write_all(&[
            ev(1_234_567, 1, 2, 1),
            ev(0, 0, 0, 0),
            ev(5, 65535, 7, 0),
            ev(1_234_567_123_456, 3, 4, 1),
        ])
        .unwrap();
        assert_eq!(
            String::from_utf8(text).unwrap(),
            "1.234567 1 2 1\n0.000000 0 0 0\n0.000005 65535 7 0\n1234567.123456 3 4 1\n"
        );
    }

    #[test]
    fn writer_refuses_negative_times_and_bad_polarity() {
        assert_eq!(
            write_all(&[ev(-1, 0, 0, 0)]).unwrap_err().kind,
            FormatErrorKind::Corrupt
        );
        assert_eq!(
            write_all(&[ev(1, 0, 0, 2)]).unwrap_err().kind,
            FormatErrorKind::Corrupt
        );
    }

    #[test]
    fn write_read_round_trip_of_seeded_random_events() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(0xECD0);
        let mut t = rng.random_range(0..2_000_000_000_000i64);
        let events: Vec<Event> = (0..5000)
            .map(|_| {
                t += rng.random_range(0..5000);
                ev(t, rng.random(), rng.random(), rng.random_range(0..2))
            })
            .collect();
        let text = write_all(&events).unwrap();
        assert_eq!(
            super::super::detect(&text[..text.len().min(4096)]),
            Some(Format::Ecd)
        );
        assert_eq!(read_all_max(&text, 333).unwrap(), events);
    }

    #[test]
    fn detect_recognises_ecd() {
        assert_eq!(
            super::super::detect(b"0.003811000 96 133 0\n0.003820001 127 171 1\n"),
            Some(Format::Ecd)
        );
        assert_eq!(
            super::super::detect(b"1.234567 1 2 1\r\n"),
            Some(Format::Ecd)
        );
    }

    #[test]
    fn random_bytes_never_panic_and_terminate() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(42);
        let alphabet = b"0123456789 .\n\r\t#-+ex";
        for k in 0..200 {
            let len = rng.random_range(0..4096);
            let mut data = Vec::with_capacity(len + 32);
            if k % 3 == 0 {
                data.extend_from_slice(b"0.5 1 2 1\n0.6 3 4 0\n");
            }
            for _ in 0..len {
                let b = if k % 2 == 0 {
                    alphabet[rng.random_range(0..alphabet.len())]
                } else {
                    rng.random()
                };
                data.push(b);
            }
            let mut r = reader(Box::new(Cursor::new(data.clone()))).unwrap();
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

    /// CPU time of this thread (Linux), to measure throughput independent of machine load.
    fn thread_cpu_ns() -> Option<u64> {
        let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
        s.split_whitespace().next()?.parse().ok()
    }

    #[test]
    #[ignore]
    fn throughput_ecd() {
        let n = 5_000_000usize;
        let mut rng = rand_pcg::Pcg64::seed_from_u64(1);
        let mut t = 1_000_000_000i64;
        let events: Vec<Event> = (0..n)
            .map(|_| {
                t += rng.random_range(0..3);
                ev(
                    t,
                    rng.random_range(0..1280),
                    rng.random_range(0..720),
                    rng.random_range(0..2),
                )
            })
            .collect();
        let start = std::time::Instant::now();
        let text = write_all(&events).unwrap();
        let wt = start.elapsed().as_secs_f64();
        let input = Box::new(Cursor::new(text.clone()));
        let cpu0 = thread_cpu_ns();
        let start = std::time::Instant::now();
        let mut r = reader(input).unwrap();
        let mut out = Vec::with_capacity(n);
        let mut batch = Vec::with_capacity(65536);
        loop {
            batch.clear();
            if r.read_events(&mut batch, 65536).unwrap() == 0 {
                break;
            }
            out.extend_from_slice(&batch);
        }
        let rt = start.elapsed().as_secs_f64();
        // Shared machines are often loaded; the thread's CPU time shows the parser's own speed.
        if let (Some(a), Some(b)) = (cpu0, thread_cpu_ns()) {
            println!(
                "ECD read: {:.1} Mev/s of thread CPU time",
                n as f64 / ((b - a) as f64 / 1e9) / 1e6
            );
        }
        assert_eq!(out, events);
        println!(
            "ECD {} events, {:.1} MB: write {:.1} Mev/s, read {:.1} Mev/s ({:.0} MB/s)",
            n,
            text.len() as f64 / 1e6,
            n as f64 / wt / 1e6,
            n as f64 / rt / 1e6,
            text.len() as f64 / rt / 1e6
        );
    }
}
