//! What EVT 2.0 and EVT 3.0 RAW files share: the `% key value` ASCII header, block-wise input and
//! output, and the checks a writer makes before encoding.
//!
//! Header rules follow OpenEB's `GenericHeader`: a header line starts with "% " (a bare "%" line
//! is accepted too), "% end" closes the header, and otherwise the data starts at the first line
//! that does not start with "% ". Checking the space, not just '%', matters because binary data
//! may well start with the byte 0x25.

use super::{FormatError, FormatErrorKind, SensorSize};
use ipc_schema::Event;
use std::io::{Read, Write};

/// Bytes asked from the input per read: large enough to amortise the `dyn Read` call, small
/// enough to stay in L2 cache while being decoded.
pub const BLOCK: usize = 1 << 16;

/// The EVT version a header declares.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Declared {
    /// EVT 2.0.
    Evt2,
    /// EVT 3.0.
    Evt3,
    /// Some other encoding (EVT 2.1, histograms…): decoding it as EVT 2.0/3.0 would give garbage.
    Other,
}

/// What a RAW header says about the data that follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RawHeader {
    /// Sensor size from `format …;width=W;height=H`, `geometry WxH` or `width`/`height` keys.
    pub sensor: Option<SensorSize>,
    /// Encoding from `evt X.Y` or `format EVTn;…`.
    pub declared: Option<Declared>,
}

/// A byte stream read one block at a time, with the stream offset of every byte known.
pub struct BlockInput {
    input: Box<dyn Read>,
    buf: Vec<u8>,
    start: usize,
    end: usize,
    /// Stream offset of `buf[0]`.
    base: u64,
}

impl BlockInput {
    /// Wraps `input`; nothing is read yet.
    pub fn new(input: Box<dyn Read>) -> Self {
        BlockInput {
            input,
            buf: vec![0; BLOCK],
            start: 0,
            end: 0,
            base: 0,
        }
    }

    /// The buffered bytes not consumed yet.
    #[inline]
    pub fn available(&self) -> &[u8] {
        self.buf.get(self.start..self.end).unwrap_or(&[])
    }

    /// Marks `n` available bytes as consumed.
    #[inline]
    pub fn consume(&mut self, n: usize) {
        self.start = (self.start + n).min(self.end);
    }

    /// Stream offset of the first unconsumed byte (= bytes consumed so far).
    #[inline]
    pub fn offset(&self) -> u64 {
        self.base + self.start as u64
    }

    /// Reads more bytes after the unconsumed ones; `Ok(0)` means end of input (or a full
    /// buffer, which callers avoid by consuming whole words before asking for more).
    pub fn fill(&mut self) -> Result<usize, FormatError> {
        if self.start > 0 {
            self.buf.copy_within(self.start..self.end, 0);
            self.base += self.start as u64;
            self.end -= self.start;
            self.start = 0;
        }
        let Some(free) = self.buf.get_mut(self.end..) else {
            return Ok(0);
        };
        if free.is_empty() {
            return Ok(0);
        }
        loop {
            match self.input.read(free) {
                Ok(n) => {
                    let n = n.min(free.len());
                    self.end += n;
                    return Ok(n);
                }
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(FormatError::io(self.base + self.end as u64, &e)),
            }
        }
    }

    /// Errors if the input ended with `1..word` bytes left: the file stopped inside a word.
    pub fn check_clean_end(&self) -> Result<(), FormatError> {
        match self.available().len() {
            0 => Ok(()),
            n => Err(FormatError::new(
                FormatErrorKind::Truncated,
                self.offset(),
                &format!("input ends inside a data word ({n} stray bytes)"),
            )),
        }
    }
}

/// The end of a reader's `read_events`: events decoded before a bad word are delivered
/// first (`Ok(delivered)`), and the error, kept in `failed`, comes on the next call and every
/// call after it.
pub fn deliver_then_fail(
    failed: &mut Option<FormatError>,
    delivered: usize,
    result: Result<usize, FormatError>,
) -> Result<usize, FormatError> {
    result.or_else(|e| {
        *failed = Some(e.clone());
        if delivered == 0 {
            Err(e)
        } else {
            Ok(delivered)
        }
    })
}

/// Reads and parses the header (if any), leaving `input` at the first data byte.
pub fn read_header(input: &mut BlockInput) -> Result<RawHeader, FormatError> {
    let mut fields = Fields::default();
    loop {
        let avail = input.available();
        let is_header_line = match avail {
            [b'%', b' ' | b'\n' | b'\r', ..] => true,
            [b'%'] | [] => {
                if input.fill()? == 0 {
                    break; // a lone '%' at the end is data (and truncated), not a header
                }
                continue;
            }
            _ => false,
        };
        if !is_header_line {
            break;
        }
        let line_offset = input.offset();
        let (line, used) = match avail.iter().position(|&b| b == b'\n') {
            Some(nl) => (avail.get(1..nl).unwrap_or(&[]), nl + 1),
            None if avail.len() >= BLOCK => {
                return Err(bad(line_offset, "header line longer than 64 KiB"));
            }
            None => {
                if input.fill()? > 0 {
                    continue;
                }
                // A header without a final newline at the very end of the file: a file with
                // no events, which OpenEB's getline-based parser accepts too.
                let avail = input.available();
                (avail.get(1..).unwrap_or(&[]), avail.len())
            }
        };
        let line = String::from_utf8_lossy(line);
        let ended = fields.parse_line(line.trim(), line_offset)?;
        input.consume(used);
        if ended {
            break;
        }
    }
    fields.finish(input.offset())
}

/// Buffered output: whole blocks go to the underlying writer, which need not be buffered.
pub struct BlockOutput {
    output: Box<dyn Write>,
    /// Bytes not handed to `output` yet.
    pub buf: Vec<u8>,
    written: u64,
}

impl BlockOutput {
    /// Wraps `output`; nothing is written until a block is full or `finish` is called.
    pub fn new(output: Box<dyn Write>) -> Self {
        BlockOutput {
            output,
            buf: Vec::with_capacity(BLOCK + 256),
            written: 0,
        }
    }

    /// Output offset of the next byte (writer errors name this position).
    pub fn offset(&self) -> u64 {
        self.written + self.buf.len() as u64
    }

    /// Hands the buffer over once it holds a block.
    #[inline]
    pub fn flush_if_full(&mut self) -> Result<(), FormatError> {
        if self.buf.len() >= BLOCK {
            self.flush_buf()
        } else {
            Ok(())
        }
    }

    fn flush_buf(&mut self) -> Result<(), FormatError> {
        self.output
            .write_all(&self.buf)
            .map_err(|e| FormatError::io(self.written, &e))?;
        self.written += self.buf.len() as u64;
        self.buf.clear();
        Ok(())
    }

    /// Writes everything and flushes the underlying writer.
    pub fn finish(&mut self) -> Result<(), FormatError> {
        self.flush_buf()?;
        self.output
            .flush()
            .map_err(|e| FormatError::io(self.written, &e))
    }
}

/// Checks a whole batch before any of it is encoded, so a refused batch writes nothing and the
/// writer stays usable: events inside `sensor`, polarity 0/1, time from `last_t` on, not
/// increasing, below `time_limit`. `offset` is the output position reported on refusal.
pub fn check_batch(
    events: &[Event],
    sensor: SensorSize,
    mut last_t: i64,
    time_limit: i64,
    offset: u64,
) -> Result<(), FormatError> {
    for (i, e) in events.iter().enumerate() {
        let why = if e.x >= sensor.width || e.y >= sensor.height {
            format!(
                "({}, {}) is outside the {}×{} sensor",
                e.x, e.y, sensor.width, sensor.height
            )
        } else if e.polarity > 1 {
            format!("polarity {} is not 0 or 1", e.polarity)
        } else if e.t_us < last_t {
            format!(
                "time {} µs goes back from {last_t} µs (times start at 0)",
                e.t_us
            )
        } else if e.t_us >= time_limit {
            format!(
                "time {} µs is past the format's range ({time_limit} µs)",
                e.t_us
            )
        } else {
            last_t = e.t_us;
            continue;
        };
        return Err(FormatError::new(
            FormatErrorKind::Corrupt,
            offset,
            &format!("event {i} of the batch: {why}"),
        ));
    }
    Ok(())
}

/// Refuses sensors whose addresses do not fit the 11-bit x/y fields of EVT 2.0 and 3.0.
pub fn check_sensor(sensor: SensorSize) -> Result<(), FormatError> {
    if sensor.width > 2048 || sensor.height > 2048 {
        return Err(FormatError::new(
            FormatErrorKind::Unsupported,
            0,
            "EVT 2.0/3.0 address at most 2048×2048 pixels",
        ));
    }
    Ok(())
}

/// Appends an OpenEB-style header for an `evt_version` ("2.0"/"3.0") file to `out`.
pub fn write_header(out: &mut Vec<u8>, evt_version: &str, format_name: &str, sensor: SensorSize) {
    let SensorSize { width, height } = sensor;
    let text = format!(
        "% evt {evt_version}\n% format {format_name};height={height};width={width}\n\
         % geometry {width}x{height}\n% end\n"
    );
    out.extend_from_slice(text.as_bytes());
}

fn bad(offset: u64, message: &str) -> FormatError {
    FormatError::new(FormatErrorKind::BadHeader, offset, message)
}

/// Header values seen so far; sizes are kept apart by source so conflicts can be reported.
#[derive(Default)]
struct Fields {
    format_size: Option<(u16, u16)>,
    geometry: Option<(u16, u16)>,
    width: Option<u16>,
    height: Option<u16>,
    declared: Option<Declared>,
}

impl Fields {
    /// Takes one header line without its leading '%'; returns true at "% end".
    fn parse_line(&mut self, line: &str, offset: u64) -> Result<bool, FormatError> {
        let (key, value) = match line.split_once(char::is_whitespace) {
            Some((k, v)) => (k, v.trim()),
            None => (line, ""),
        };
        let number = |v: &str| {
            v.trim()
                .parse::<u16>()
                .map_err(|_| bad(offset, &format!("bad size in header: {line}")))
        };
        match key {
            "end" => return Ok(true),
            "evt" => {
                let declared = match value {
                    "2.0" | "2" => Declared::Evt2,
                    "3.0" | "3" => Declared::Evt3,
                    _ => Declared::Other,
                };
                self.declare(declared, offset)?;
            }
            "format" => {
                let mut parts = value.split(';');
                let declared = match parts
                    .next()
                    .unwrap_or("")
                    .trim()
                    .to_ascii_uppercase()
                    .as_str()
                {
                    "EVT2" => Declared::Evt2,
                    "EVT3" => Declared::Evt3,
                    _ => Declared::Other,
                };
                self.declare(declared, offset)?;
                let (mut w, mut h) = (None, None);
                for part in parts {
                    match part.split_once('=') {
                        Some(("width", v)) => w = Some(number(v)?),
                        Some(("height", v)) => h = Some(number(v)?),
                        _ => {}
                    }
                }
                if let (Some(w), Some(h)) = (w, h) {
                    self.format_size = Some((w, h));
                }
            }
            "geometry" => {
                let (w, h) = value
                    .split_once('x')
                    .ok_or_else(|| bad(offset, &format!("bad geometry: {line}")))?;
                self.geometry = Some((number(w)?, number(h)?));
            }
            "width" => self.width = Some(number(value)?),
            "height" => self.height = Some(number(value)?),
            _ => {}
        }
        Ok(false)
    }

    fn declare(&mut self, declared: Declared, offset: u64) -> Result<(), FormatError> {
        match self.declared {
            Some(d) if d != declared => Err(bad(offset, "header declares two different encodings")),
            _ => {
                self.declared = Some(declared);
                Ok(())
            }
        }
    }

    fn finish(self, offset: u64) -> Result<RawHeader, FormatError> {
        let keys = match (self.width, self.height) {
            (Some(w), Some(h)) => Some((w, h)),
            _ => None,
        };
        let mut size = None;
        for candidate in [self.format_size, self.geometry, keys]
            .into_iter()
            .flatten()
        {
            match size {
                Some(s) if s != candidate => {
                    return Err(bad(offset, "header gives two different sensor sizes"));
                }
                _ => size = Some(candidate),
            }
        }
        let sensor = size
            .filter(|&(w, h)| w > 0 && h > 0)
            .map(|(width, height)| SensorSize { width, height });
        Ok(RawHeader {
            sensor,
            declared: self.declared,
        })
    }
}

/// Opens `input` as `expected`: reads the header and refuses one that declares another encoding.
pub fn open(
    input: Box<dyn Read>,
    expected: Declared,
) -> Result<(BlockInput, RawHeader), FormatError> {
    let mut input = BlockInput::new(input);
    let header = read_header(&mut input)?;
    match header.declared {
        Some(d) if d != expected => Err(bad(
            0,
            &format!("header declares {d:?} data, not {expected:?}"),
        )),
        _ => Ok((input, header)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Cursor;

    fn parse(bytes: &[u8]) -> Result<(RawHeader, u64, Vec<u8>), FormatError> {
        let mut input = BlockInput::new(Box::new(Cursor::new(bytes.to_vec())));
        let h = read_header(&mut input)?;
        Ok((h, input.offset(), input.available().to_vec()))
    }

    #[test]
    fn format_style_gives_size_and_encoding() {
        let text = b"% date 2023-03-29 16:37:46\n% evt 3.0\n% format EVT3;height=720;width=1280\n% end\n\x01\x02";
        let (h, off, rest) = parse(text).expect("header");
        assert_eq!(
            h.sensor,
            Some(SensorSize {
                width: 1280,
                height: 720
            })
        );
        assert_eq!(h.declared, Some(Declared::Evt3));
        assert_eq!(off, text.len() as u64 - 2);
        assert_eq!(rest, vec![1, 2]);
    }

    #[test]
    fn geometry_style_and_width_height_keys() {
        let (h, _, _) = parse(b"% evt 2.0\n% geometry 640x480\n% end\n").expect("header");
        assert_eq!(
            h.sensor,
            Some(SensorSize {
                width: 640,
                height: 480
            })
        );
        assert_eq!(h.declared, Some(Declared::Evt2));
        let (h, _, _) = parse(b"% width 304\n% height 240\n").expect("header");
        assert_eq!(
            h.sensor,
            Some(SensorSize {
                width: 304,
                height: 240
            })
        );
    }

    #[test]
    fn missing_size_is_none_and_no_header_is_fine() {
        let text = b"% date 2020-09-14 14:18:29\n% evt 3.0\n% end\n";
        let (h, off, _) = parse(text).expect("header");
        assert_eq!(h.sensor, None);
        assert_eq!(off, text.len() as u64);
        let (h, off, rest) = parse(b"\x00\x20").expect("no header");
        assert_eq!((h, off, rest), (RawHeader::default(), 0, vec![0, 0x20]));
    }

    #[test]
    fn header_ends_at_first_line_not_starting_with_percent_space() {
        // 0x25 0x22 is a data word whose first byte happens to be '%'.
        let (h, off, rest) = parse(b"% geometry 2x3\n%\"rest").expect("header");
        assert_eq!(
            h.sensor,
            Some(SensorSize {
                width: 2,
                height: 3
            })
        );
        assert_eq!(off, 15);
        assert_eq!(rest, b"%\"rest".to_vec());
        let (_, off, _) = parse(b"% evt 3.0\n% end\n% not header").expect("header");
        assert_eq!(off, 16, "nothing after % end is header");
    }

    #[test]
    fn malformed_or_conflicting_headers_are_bad() {
        let kind = |b: &[u8]| parse(b).map(|_| ()).map_err(|e| e.kind);
        assert_eq!(kind(b"% geometry 12by3\n"), Err(FormatErrorKind::BadHeader));
        assert_eq!(
            kind(b"% format EVT3;width=99999;height=1\n"),
            Err(FormatErrorKind::BadHeader)
        );
        assert_eq!(
            kind(b"% format EVT3;width=10;height=10\n% geometry 20x10\n"),
            Err(FormatErrorKind::BadHeader)
        );
        assert_eq!(
            kind(b"% evt 2.0\n% format EVT3\n"),
            Err(FormatErrorKind::BadHeader)
        );
        let mut long = b"% ".to_vec();
        long.extend(std::iter::repeat_n(b'a', BLOCK + 10));
        assert_eq!(kind(&long), Err(FormatErrorKind::BadHeader));
    }

    #[test]
    fn random_header_like_text_never_panics() {
        use rand::{Rng, SeedableRng};
        let pieces: [&[u8]; 12] = [
            b"% ",
            b"%",
            b"\n",
            b"\r\n",
            b"format EVT3;",
            b"width=",
            b"height=",
            b"geometry ",
            b"x",
            b"12",
            b"99999",
            b"end",
        ];
        let mut rng = rand_pcg::Pcg64::seed_from_u64(1);
        for _ in 0..500 {
            let bytes: Vec<u8> = (0..rng.random_range(0..30))
                .flat_map(|_| pieces[rng.random_range(0..pieces.len())].to_vec())
                .collect();
            if let Ok((_, off, rest)) = parse(&bytes) {
                assert_eq!(off as usize + rest.len(), bytes.len());
            }
        }
    }

    #[test]
    fn written_header_parses_back() {
        let mut out = Vec::new();
        write_header(
            &mut out,
            "3.0",
            "EVT3",
            SensorSize {
                width: 1280,
                height: 720,
            },
        );
        let (h, off, _) = parse(&out).expect("header");
        assert_eq!(
            h.sensor,
            Some(SensorSize {
                width: 1280,
                height: 720
            })
        );
        assert_eq!(h.declared, Some(Declared::Evt3));
        assert_eq!(off, out.len() as u64);
    }
}
