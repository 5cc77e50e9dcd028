//! iniVation AEDAT 4.0 reader (the DV software's recording format).
//!
//! Layout, as written by dv-processing / dv-runtime and read by the `aedat` crate of
//! neuromorphicsystems (whose `Decoder` this reader follows at the end of the file):
//!
//! * `#!AER-DAT4.0\r\n`, an `int32` LE length and that many bytes of `IOHeader` flatbuffer:
//!   field 0 `compression` (NONE 0, LZ4 1, LZ4_HIGH 2, ZSTD 3, ZSTD_HIGH 4), field 1
//!   `dataTablePosition` (`int64`, −1 when the writer never finished), field 2 `infoNode`
//!   (XML naming each stream: id, `typeIdentifier`, `sizeX`/`sizeY`).
//! * Packets: `int32` stream id, `int32` byte size, then that many bytes which, once
//!   decompressed (one LZ4 frame or zstd frame per packet), are a *size-prefixed* flatbuffer
//!   with the stream type as file identifier (`EVTS`, `FRME`, `IMUS`, `TRIG`).
//! * `EventPacket` field 0 is a vector of `struct Event { int64 t; int16 x; int16 y; bool on; }`,
//!   16 bytes each (3 bytes of padding), `t` in µs.
//! * At `dataTablePosition` (when ≥ 0) the compressed `FileDataTable` follows with no packet
//!   header — the field recordings confirm this — so the packets end exactly there and the
//!   table is never read: a stream reader has no use for a seek index.
//!
//! * The network stream that DV's network outputs and dv-processing's `NetworkWriter` serve
//!   (TCP or a Unix socket) is the same bytes without the magic line: the IOHeader (its
//!   length is the flatbuffer's size prefix, identifier `IOHE`, `dataTablePosition` −1), then
//!   packets framed as above until the server goes away. `Aedat4Reader::stream` reads it with
//!   this very decoder; dumping a live stream with `#!AER-DAT4.0\r\n` in front gives a valid
//!   file.
//!
//! Flatbuffers and the XML are read by the small bounds-checked code below rather than by the
//! `flatbuffers` and an XML crate: neither is a dependency of this service, the two schemas
//! used here have three fields between them, and every read returning `Option` is what makes
//! "never panic on any input" checkable.

use super::{EventReader, Format, FormatError, FormatErrorKind, ReadReport, SensorSize};
use ipc_schema::Event;
use std::io::Read;
use zstd::zstd_safe;

/// The 14 bytes every AEDAT 4.0 file starts with.
pub const MAGIC: &[u8; 14] = b"#!AER-DAT4.0\r\n";

/// Packets above this size (compressed or decompressed) are refused as corrupt: a DV packet
/// holds milliseconds of data (the field recordings' are ~50 KiB), so anything this large is
/// a misread length, and refusing it keeps the reader's memory bounded.
pub const MAX_PACKET_BYTES: usize = 256 << 20;

/// The IOHeader carries the stream XML; a few KiB in practice, so 16 MiB is only a guard
/// against a garbage length.
const MAX_HEADER_BYTES: usize = 16 << 20;

/// Bytes of one `Event` struct in an `EventPacket`.
const EVENT_BYTES: usize = 16;

/// Packet compression declared by the IOHeader.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Compression {
    None,
    Lz4,
    Zstd,
}

/// A streaming AEDAT 4.0 reader over `input`: reads and checks the header, then decodes one
/// packet at a time. Events of the first event (`EVTS`) stream are delivered; other streams
/// (frames, IMU, triggers, further event streams) are read past without being decompressed.
pub fn reader(input: Box<dyn Read>) -> Result<Box<dyn EventReader>, FormatError> {
    Ok(Box::new(Aedat4Reader::file(input)?))
}

/// Where the reader is in its input.
enum State {
    /// More packets may follow.
    Reading,
    /// The last packet has been read; every later call returns `Ok(0)`.
    Done,
    /// An error was found; every later call returns it again, so a caller that retries
    /// cannot mistake a broken file for a finished one or loop on it.
    Failed(FormatError),
}

/// The AEDAT 4.0 decoder, for files (`file`) and for the network stream (`stream`).
pub struct Aedat4Reader {
    input: Box<dyn Read>,
    /// Bytes consumed from `input`: the file offset of the next unread byte.
    pos: u64,
    compression: Compression,
    /// File offset where the packets end (the data table), when the header gives one.
    data_table: Option<u64>,
    /// Streams the header declares; packets of any other id are corrupt.
    streams: Vec<StreamInfo>,
    /// Packets read past per declared stream (same order as `streams`).
    skipped_packets: Vec<u64>,
    /// Event packets whose flatbuffer held no events.
    empty_packets: u64,
    /// The stream whose events are delivered.
    event_stream: i32,
    sensor: Option<SensorSize>,
    /// The current packet as read from the file (reused between packets).
    compressed: Vec<u8>,
    /// The current event packet, decompressed (reused between packets).
    packet: Vec<u8>,
    /// Byte range of the not yet delivered events in `packet`.
    ev_at: usize,
    ev_end: usize,
    /// One zstd context for the whole file: creating one per packet costs more than
    /// decompressing a small packet.
    zstd: Option<zstd_safe::DCtx<'static>>,
    state: State,
    /// A network stream (no magic line before the header): hand each packet over as it is
    /// decoded, since the next may be milliseconds away; a file fills the caller's buffer,
    /// which decodes faster (`bench formats` on the field files: 21 → 34 Mev/s).
    live: bool,
}

fn err(kind: FormatErrorKind, offset: u64, message: &str) -> FormatError {
    FormatError::new(kind, offset, message)
}

/// Reads until `buf` is full or the input ends; returns how many bytes arrived, so a clean
/// end (0) can be told from a cut-off one.
fn read_up_to(input: &mut dyn Read, buf: &mut [u8], offset: u64) -> Result<usize, FormatError> {
    let mut n = 0;
    while n < buf.len() {
        match input.read(&mut buf[n..]) {
            Ok(0) => break,
            // `min` because a misbehaving `Read` may claim more than it was given.
            Ok(k) => n += k.min(buf.len() - n),
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(FormatError::io(offset + n as u64, &e)),
        }
    }
    Ok(n)
}

/// Reads `len` bytes into `buf` (cleared first). The buffer grows only as bytes arrive, so a
/// truncated file that claims a large packet costs no more memory than it holds.
fn read_exact_into(
    input: &mut dyn Read,
    buf: &mut Vec<u8>,
    len: usize,
    offset: u64,
) -> Result<usize, FormatError> {
    buf.clear();
    buf.reserve(len.min(1 << 20));
    input
        .take(len as u64)
        .read_to_end(buf)
        .map_err(|e| FormatError::io(offset + buf.len() as u64, &e))
}

impl Aedat4Reader {
    /// Reads the header of an AEDAT 4.0 file (magic line first).
    pub fn file(input: Box<dyn Read>) -> Result<Self, FormatError> {
        Self::new(input, true)
    }

    /// Reads the header of the AEDAT 4.0 network stream (no magic line; offsets in errors
    /// count from the first byte the server sent).
    pub fn stream(input: Box<dyn Read>) -> Result<Self, FormatError> {
        Self::new(input, false)
    }

    /// The streams the header declares.
    pub fn streams(&self) -> &[StreamInfo] {
        &self.streams
    }

    /// The id of the stream whose events are delivered.
    pub fn event_stream(&self) -> i32 {
        self.event_stream
    }

    fn new(mut input: Box<dyn Read>, with_magic: bool) -> Result<Self, FormatError> {
        if !with_magic {
            return Self::after_magic(input, 0);
        }
        let mut magic = [0u8; 14];
        let n = read_up_to(&mut *input, &mut magic, 0)?;
        if magic[..n] != MAGIC[..n] {
            return Err(err(
                FormatErrorKind::UnknownFormat,
                0,
                "not an AEDAT 4.0 file (no #!AER-DAT4.0 line)",
            ));
        }
        if n < MAGIC.len() {
            return Err(err(
                FormatErrorKind::Truncated,
                n as u64,
                "file ends inside the AEDAT 4.0 magic line",
            ));
        }
        Self::after_magic(input, MAGIC.len() as u64)
    }

    /// Reads the IOHeader that starts at offset `at` (14 in a file, 0 in a stream).
    fn after_magic(mut input: Box<dyn Read>, at: u64) -> Result<Self, FormatError> {
        let mut len_bytes = [0u8; 4];
        let n = read_up_to(&mut *input, &mut len_bytes, at)?;
        if n < 4 {
            return Err(err(
                FormatErrorKind::Truncated,
                at + n as u64,
                "input ends inside the IOHeader length",
            ));
        }
        let header_len = i32::from_le_bytes(len_bytes);
        if header_len <= 0 || header_len as usize > MAX_HEADER_BYTES {
            return Err(err(
                FormatErrorKind::BadHeader,
                at,
                &format!("IOHeader length {header_len} is not plausible"),
            ));
        }
        let header_len = header_len as usize;
        let mut header = Vec::new();
        let hdr = at + 4;
        let got = read_exact_into(&mut *input, &mut header, header_len, hdr)?;
        if got < header_len {
            return Err(err(
                FormatErrorKind::Truncated,
                hdr + got as u64,
                &format!("input ends inside the {header_len}-byte IOHeader"),
            ));
        }
        let packets_start = hdr + header_len as u64;
        let io = parse_io_header(&header).map_err(|m| err(FormatErrorKind::BadHeader, hdr, m))?;
        let compression = match io.compression {
            0 => Compression::None,
            1 | 2 => Compression::Lz4,
            3 | 4 => Compression::Zstd,
            other => {
                return Err(err(
                    FormatErrorKind::Unsupported,
                    hdr,
                    &format!("unknown AEDAT4 compression {other}"),
                ));
            }
        };
        let data_table = match io.data_table_position {
            p if p < 0 => None,
            p if (p as u64) < packets_start => {
                return Err(err(
                    FormatErrorKind::BadHeader,
                    hdr,
                    &format!("data table position {p} lies inside the header"),
                ));
            }
            p => Some(p as u64),
        };
        let info =
            parse_streams(io.info_node).map_err(|m| err(FormatErrorKind::BadHeader, hdr, &m))?;
        let (event_stream, sensor) = info
            .iter()
            .filter(|s| s.type_id == "EVTS")
            .min_by_key(|s| s.id)
            .map(|s| (s.id, s.sensor))
            .ok_or_else(|| {
                err(
                    FormatErrorKind::Unsupported,
                    hdr,
                    "the AEDAT4 file has no event (EVTS) stream",
                )
            })?;
        let zstd = match compression {
            Compression::Zstd => Some(zstd_safe::DCtx::try_create().ok_or_else(|| {
                err(
                    FormatErrorKind::Io,
                    hdr,
                    "cannot create a zstd decompression context",
                )
            })?),
            _ => None,
        };
        Ok(Aedat4Reader {
            input,
            pos: packets_start,
            compression,
            data_table,
            skipped_packets: vec![0; info.len()],
            empty_packets: 0,
            streams: info,
            event_stream,
            sensor,
            compressed: Vec::new(),
            packet: Vec::new(),
            ev_at: 0,
            ev_end: 0,
            zstd,
            state: State::Reading,
            live: at == 0,
        })
    }

    /// Reads packets until one of the event stream is decoded into `packet`/`ev_at..ev_end`.
    /// Returns false at the end of the file.
    fn next_event_packet(&mut self) -> Result<bool, FormatError> {
        loop {
            let start = self.pos;
            if self.data_table == Some(start) {
                return Ok(false);
            }
            let mut head = [0u8; 8];
            let n = read_up_to(&mut *self.input, &mut head, start)?;
            self.pos += n as u64;
            if n == 0 {
                return match self.data_table {
                    None => Ok(false),
                    Some(t) => Err(err(
                        FormatErrorKind::Truncated,
                        start,
                        &format!("file ends before the data table the header places at byte {t}"),
                    )),
                };
            }
            if n < 8 {
                return Err(err(
                    FormatErrorKind::Truncated,
                    self.pos,
                    &format!("file ends inside the packet header at byte {start}"),
                ));
            }
            let stream = i32::from_le_bytes([head[0], head[1], head[2], head[3]]);
            let size = i32::from_le_bytes([head[4], head[5], head[6], head[7]]);
            let Some(index) = self.streams.iter().position(|s| s.id == stream) else {
                return Err(err(
                    FormatErrorKind::Corrupt,
                    start,
                    &format!("packet of undeclared stream {stream}"),
                ));
            };
            if size < 0 || size as usize > MAX_PACKET_BYTES {
                return Err(err(
                    FormatErrorKind::Corrupt,
                    start,
                    &format!("packet size {size} is not plausible"),
                ));
            }
            let size = size as usize;
            if let Some(t) = self.data_table
                && start + 8 + size as u64 > t
            {
                return Err(err(
                    FormatErrorKind::Corrupt,
                    start,
                    &format!("packet of {size} bytes runs into the data table at byte {t}"),
                ));
            }
            if stream != self.event_stream {
                self.skipped_packets[index] += 1;
                // Skipped bytes still pass through a fixed buffer: no allocation per packet.
                let skipped = std::io::copy(
                    &mut (&mut *self.input).take(size as u64),
                    &mut std::io::sink(),
                )
                .map_err(|e| FormatError::io(self.pos, &e))?;
                self.pos += skipped;
                if (skipped as usize) < size {
                    return Err(err(
                        FormatErrorKind::Truncated,
                        self.pos,
                        &format!("file ends inside the {size}-byte packet at byte {start}"),
                    ));
                }
                continue;
            }
            let got = read_exact_into(&mut *self.input, &mut self.compressed, size, self.pos)?;
            self.pos += got as u64;
            if got < size {
                return Err(err(
                    FormatErrorKind::Truncated,
                    self.pos,
                    &format!("file ends inside the {size}-byte packet at byte {start}"),
                ));
            }
            self.decompress().map_err(|m| {
                err(
                    FormatErrorKind::Corrupt,
                    start,
                    &format!("event packet: {m}"),
                )
            })?;
            let (at, count) = event_elements(&self.packet).map_err(|m| {
                err(
                    FormatErrorKind::Corrupt,
                    start,
                    &format!("event packet: {m}"),
                )
            })?;
            self.ev_at = at;
            self.ev_end = at + count * EVENT_BYTES;
            if count > 0 {
                return Ok(true);
            }
            self.empty_packets += 1;
        }
    }

    /// Decompresses `compressed` into `packet`.
    fn decompress(&mut self) -> Result<(), String> {
        match self.compression {
            Compression::None => {
                std::mem::swap(&mut self.compressed, &mut self.packet);
                Ok(())
            }
            Compression::Lz4 => {
                self.packet.clear();
                let mut dec = lz4_flex::frame::FrameDecoder::new(&self.compressed[..]);
                (&mut dec)
                    .take(MAX_PACKET_BYTES as u64 + 1)
                    .read_to_end(&mut self.packet)
                    .map_err(|e| format!("LZ4 frame: {e}"))?;
                if self.packet.len() > MAX_PACKET_BYTES {
                    return Err("decompresses to more than 256 MiB".to_string());
                }
                Ok(())
            }
            Compression::Zstd => match self.zstd.as_mut() {
                Some(dctx) => zstd_decompress(dctx, &self.compressed, &mut self.packet),
                None => Err("no zstd context".to_string()),
            },
        }
    }
}

/// Decompresses a packet of one or more zstd frames with a reused context, capped at
/// `MAX_PACKET_BYTES` so a hostile frame cannot make the reader allocate without bound.
fn zstd_decompress(
    dctx: &mut zstd_safe::DCtx<'static>,
    src: &[u8],
    dst: &mut Vec<u8>,
) -> Result<(), String> {
    dctx.reset(zstd_safe::ResetDirective::SessionOnly)
        .map_err(|c| format!("zstd: {}", zstd_safe::get_error_name(c)))?;
    dst.clear();
    if let Ok(Some(n)) = zstd_safe::get_frame_content_size(src) {
        dst.reserve((n as usize).min(MAX_PACKET_BYTES));
    }
    let mut input = zstd_safe::InBuffer::around(src);
    loop {
        if dst.capacity() - dst.len() < 4096 {
            if dst.len() >= MAX_PACKET_BYTES {
                return Err("decompresses to more than 256 MiB".to_string());
            }
            dst.reserve(dst.len().clamp(64 << 10, MAX_PACKET_BYTES));
        }
        let (in_before, out_before) = (input.pos(), dst.len());
        let mut out = zstd_safe::OutBuffer::around_pos(dst, out_before);
        let hint = dctx
            .decompress_stream(&mut out, &mut input)
            .map_err(|c| format!("zstd: {}", zstd_safe::get_error_name(c)))?;
        let out_full = out.pos() == out.capacity();
        let input_done = input.pos() == src.len();
        if hint == 0 && input_done {
            return Ok(());
        }
        // With room left in the output, zstd has flushed all it can: asking for more input
        // when there is none means the frame is cut, and no progress means it never ends.
        if !out_full && (input_done || (input.pos() == in_before && dst.len() == out_before)) {
            return Err("zstd frame is cut short or malformed".to_string());
        }
    }
}

/// The IOHeader fields this reader uses.
struct IoHeader<'a> {
    compression: i32,
    data_table_position: i64,
    info_node: &'a str,
}

/// A flatbuffer table: its position and its vtable, both checked to lie inside the buffer.
struct Table<'a> {
    buf: &'a [u8],
    pos: usize,
    vtable: usize,
    vtable_len: usize,
}

fn u16_at(b: &[u8], at: usize) -> Option<u16> {
    Some(u16::from_le_bytes(
        b.get(at..at.checked_add(2)?)?.try_into().ok()?,
    ))
}
fn u32_at(b: &[u8], at: usize) -> Option<u32> {
    Some(u32::from_le_bytes(
        b.get(at..at.checked_add(4)?)?.try_into().ok()?,
    ))
}
fn i64_at(b: &[u8], at: usize) -> Option<i64> {
    Some(i64::from_le_bytes(
        b.get(at..at.checked_add(8)?)?.try_into().ok()?,
    ))
}

impl<'a> Table<'a> {
    /// The table at `pos` (the target of a uoffset).
    fn at(buf: &'a [u8], pos: usize) -> Option<Self> {
        let soffset = u32_at(buf, pos)? as i32 as i64;
        let vtable = usize::try_from(pos as i64 - soffset).ok()?;
        let vtable_len = u16_at(buf, vtable)? as usize;
        if vtable_len < 4 || vtable.checked_add(vtable_len)? > buf.len() {
            return None;
        }
        Some(Table {
            buf,
            pos,
            vtable,
            vtable_len,
        })
    }

    /// The buffer position of field `id`, or `Some(None)` when the field is absent (default).
    fn field(&self, id: usize, size: usize) -> Option<Option<usize>> {
        let slot = 4 + 2 * id;
        if slot + 2 > self.vtable_len {
            return Some(None);
        }
        let off = u16_at(self.buf, self.vtable + slot)? as usize;
        if off == 0 {
            return Some(None);
        }
        let at = self.pos.checked_add(off)?;
        if at.checked_add(size)? > self.buf.len() {
            return None;
        }
        Some(Some(at))
    }

    /// Follows the uoffset stored in field `id` (vectors, strings, sub-tables).
    fn indirect(&self, id: usize) -> Option<Option<usize>> {
        match self.field(id, 4)? {
            None => Some(None),
            Some(at) => Some(Some(at.checked_add(u32_at(self.buf, at)? as usize)?)),
        }
    }
}

fn parse_io_header(buf: &[u8]) -> Result<IoHeader<'_>, &'static str> {
    const BAD: &str = "IOHeader flatbuffer offset out of bounds";
    let root = u32_at(buf, 0).ok_or(BAD)? as usize;
    let t = Table::at(buf, root).ok_or(BAD)?;
    let compression = match t.field(0, 4).ok_or(BAD)? {
        Some(at) => u32_at(buf, at).ok_or(BAD)? as i32,
        None => 0,
    };
    let data_table_position = match t.field(1, 8).ok_or(BAD)? {
        Some(at) => i64_at(buf, at).ok_or(BAD)?,
        None => -1,
    };
    let s = t
        .indirect(2)
        .ok_or(BAD)?
        .ok_or("IOHeader has no infoNode")?;
    let len = u32_at(buf, s).ok_or(BAD)? as usize;
    let bytes = buf
        .get(s + 4..(s + 4).checked_add(len).ok_or(BAD)?)
        .ok_or(BAD)?;
    let info_node = std::str::from_utf8(bytes).map_err(|_| "IOHeader infoNode is not UTF-8")?;
    Ok(IoHeader {
        compression,
        data_table_position,
        info_node,
    })
}

/// Finds the `Event` vector of a size-prefixed `EventPacket`: returns the byte position of
/// its first element in `buf` and the element count, both checked against `buf`.
fn event_elements(buf: &[u8]) -> Result<(usize, usize), &'static str> {
    const BAD: &str = "flatbuffer offset out of bounds";
    let size = u32_at(buf, 0).ok_or("shorter than its size prefix")? as usize;
    let body = buf
        .get(4..size.checked_add(4).ok_or(BAD)?)
        .ok_or("size prefix exceeds the packet")?;
    if body.get(4..8) != Some(b"EVTS".as_slice()) {
        return Err("no EVTS file identifier");
    }
    let root = u32_at(body, 0).ok_or(BAD)? as usize;
    let t = Table::at(body, root).ok_or(BAD)?;
    let Some(v) = t.indirect(0).ok_or(BAD)? else {
        return Ok((0, 0));
    };
    let count = u32_at(body, v).ok_or(BAD)? as usize;
    let first = v + 4;
    let end = count
        .checked_mul(EVENT_BYTES)
        .and_then(|n| n.checked_add(first))
        .ok_or(BAD)?;
    if end > body.len() {
        return Err("event vector runs past the packet");
    }
    Ok((first + 4, count))
}

/// Converts 16-byte `Event` structs; the loop body is branch-free so it vectorises.
fn convert(src: &[u8], out: &mut Vec<Event>) {
    let (chunks, _) = src.as_chunks::<EVENT_BYTES>();
    out.extend(chunks.iter().map(|c| Event {
        t_us: i64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]),
        // The file's int16 bit pattern: negative coordinates are garbage the SensorFilter drops.
        x: u16::from_le_bytes([c[8], c[9]]),
        y: u16::from_le_bytes([c[10], c[11]]),
        polarity: (c[12] != 0) as u8,
        _pad: [0; 3],
    }));
}

impl EventReader for Aedat4Reader {
    fn format(&self) -> Format {
        Format::Aedat4
    }

    fn sensor(&self) -> Option<SensorSize> {
        self.sensor
    }

    fn read_events(&mut self, out: &mut Vec<Event>, max: usize) -> Result<usize, FormatError> {
        match &self.state {
            State::Reading => {}
            State::Done => return Ok(0),
            State::Failed(e) => return Err(e.clone()),
        }
        let mut appended = 0;
        while appended < max {
            if self.ev_at < self.ev_end {
                let n = ((self.ev_end - self.ev_at) / EVENT_BYTES).min(max - appended);
                let end = self.ev_at + n * EVENT_BYTES;
                if let Some(src) = self.packet.get(self.ev_at..end) {
                    convert(src, out);
                }
                self.ev_at = end;
                appended += n;
                if self.live && self.ev_at >= self.ev_end {
                    // A packet's worth is handed over at once: on a live stream the next
                    // packet may be milliseconds away.
                    break;
                }
                continue;
            }
            match self.next_event_packet() {
                Ok(true) => {}
                Ok(false) => {
                    self.state = State::Done;
                    break;
                }
                Err(e) => {
                    self.state = State::Failed(e.clone());
                    // Events already appended are good; the error comes with the next call.
                    if appended > 0 {
                        break;
                    }
                    return Err(e);
                }
            }
        }
        Ok(appended)
    }

    fn bytes_read(&self) -> u64 {
        self.pos
    }

    fn report(&self) -> ReadReport {
        let mut r = ReadReport::default();
        for (s, &n) in self.streams.iter().zip(&self.skipped_packets) {
            let why = if s.type_id == "EVTS" {
                "a further event stream; the first one is read"
            } else {
                "not events"
            };
            r.skip(
                format!("packets of stream {} ({}, {why})", s.id, s.type_id),
                n,
            );
        }
        r.skip("event packets holding no events", self.empty_packets);
        r
    }
}

// ---------------------------------------------------------------------------------------
// The stream list in the IOHeader's XML.

/// One stream the header declares.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StreamInfo {
    /// Stream id (the packets' first word).
    pub id: i32,
    /// Flatbuffer type: `EVTS`, `FRME`, `IMUS`, `TRIG`, ….
    pub type_id: String,
    /// `sizeX` × `sizeY` of its `info` node, when given.
    pub sensor: Option<SensorSize>,
    /// The `source` attribute of its `info` node (the camera's name), or empty.
    pub source: String,
    /// The `originalOutputName` attribute (DV's output name), or empty.
    pub name: String,
}

/// One XML element of the infoNode.
#[derive(Debug, Default)]
struct Element {
    name: String,
    attrs: Vec<(String, String)>,
    text: String,
    children: Vec<usize>,
}

impl Element {
    fn attr(&self, key: &str) -> Option<&str> {
        self.attrs
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }
}

/// Reads the streams under `<node name="outInfo">`: each child `<node name="ID">` has an
/// `<attr key="typeIdentifier">` and, for events and frames, `<node name="info">` with
/// `sizeX`/`sizeY` attrs.
fn parse_streams(xml: &str) -> Result<Vec<StreamInfo>, String> {
    let elems = parse_xml(xml)?;
    let out_info = elems
        .iter()
        .find(|e| e.name == "node" && e.attr("name") == Some("outInfo"))
        .ok_or("infoNode has no outInfo node")?;
    let child = |e: &Element, tag: &str, key: &str, value: &str| -> Option<usize> {
        e.children.iter().copied().find(|&c| {
            elems
                .get(c)
                .is_some_and(|c| c.name == tag && c.attr(key) == Some(value))
        })
    };
    let attr_text = |e: &Element, key: &str| -> Option<String> {
        child(e, "attr", "key", key)
            .and_then(|c| elems.get(c))
            .map(|c| c.text.trim().to_string())
    };
    let mut streams: Vec<StreamInfo> = Vec::new();
    for &c in &out_info.children {
        let Some(s) = elems.get(c).filter(|s| s.name == "node") else {
            continue;
        };
        let name = s.attr("name").unwrap_or("");
        let id: i32 = name
            .trim()
            .parse()
            .map_err(|_| format!("stream node name {name:?} is not a stream id"))?;
        if streams.iter().any(|o| o.id == id) {
            return Err(format!("stream {id} is declared twice"));
        }
        let type_id =
            attr_text(s, "typeIdentifier").ok_or(format!("stream {id} has no typeIdentifier"))?;
        let sensor = child(s, "node", "name", "info")
            .and_then(|i| elems.get(i))
            .and_then(|info| {
                let w: u16 = attr_text(info, "sizeX")?.parse().ok()?;
                let h: u16 = attr_text(info, "sizeY")?.parse().ok()?;
                (w > 0 && h > 0).then_some(SensorSize {
                    width: w,
                    height: h,
                })
            });
        let source = child(s, "node", "name", "info")
            .and_then(|i| elems.get(i))
            .and_then(|info| attr_text(info, "source"))
            .unwrap_or_default();
        let name = attr_text(s, "originalOutputName").unwrap_or_default();
        streams.push(StreamInfo {
            id,
            type_id,
            sensor,
            source,
            name,
        });
    }
    Ok(streams)
}

/// Replaces the five predefined entities and character references.
fn unescape(s: &str) -> String {
    if !s.contains('&') {
        return s.to_string();
    }
    let mut out = String::with_capacity(s.len());
    let mut rest = s;
    while let Some(i) = rest.find('&') {
        out.push_str(&rest[..i]);
        rest = &rest[i..];
        let Some(end) = rest.find(';').filter(|&e| e <= 12) else {
            out.push('&');
            rest = &rest[1..];
            continue;
        };
        let ent = &rest[1..end];
        let ch = match ent {
            "lt" => Some('<'),
            "gt" => Some('>'),
            "amp" => Some('&'),
            "quot" => Some('"'),
            "apos" => Some('\''),
            _ => ent
                .strip_prefix("#x")
                .map(|h| u32::from_str_radix(h, 16))
                .or_else(|| ent.strip_prefix('#').map(|d| d.parse::<u32>()))
                .and_then(|r| r.ok())
                .and_then(char::from_u32),
        };
        match ch {
            Some(c) => {
                out.push(c);
                rest = &rest[end + 1..];
            }
            None => {
                out.push('&');
                rest = &rest[1..];
            }
        }
    }
    out.push_str(rest);
    out
}

/// A minimal non-validating XML reader: elements, attributes and text (comments, `<?…?>`,
/// `<!…>` skipped, CDATA kept as text). Enough for the DV configuration tree; anything it
/// cannot make sense of is an error rather than a guess. Element 0 is a synthetic root.
fn parse_xml(xml: &str) -> Result<Vec<Element>, String> {
    let mut elems = vec![Element::default()];
    let mut stack = vec![0usize];
    let mut rest = xml;
    let skip_to = |r: &str, end: &str| -> Result<usize, String> {
        r.find(end)
            .map(|i| i + end.len())
            .ok_or_else(|| format!("unterminated XML markup (missing {end:?})"))
    };
    while !rest.is_empty() {
        let top = *stack.last().ok_or("unbalanced XML")?;
        if let Some(r) = rest.strip_prefix("<!--") {
            rest = &r[skip_to(r, "-->")?..];
        } else if let Some(r) = rest.strip_prefix("<![CDATA[") {
            let n = skip_to(r, "]]>")?;
            if let Some(e) = elems.get_mut(top) {
                e.text.push_str(&r[..n - 3]);
            }
            rest = &r[n..];
        } else if let Some(r) = rest.strip_prefix("<?") {
            rest = &r[skip_to(r, "?>")?..];
        } else if let Some(r) = rest.strip_prefix("<!") {
            rest = &r[skip_to(r, ">")?..];
        } else if let Some(r) = rest.strip_prefix("</") {
            let n = skip_to(r, ">")?;
            let name = r[..n - 1].trim();
            if stack.len() < 2 || elems.get(top).map(|e| e.name.as_str()) != Some(name) {
                return Err(format!("XML closing tag </{name}> does not match"));
            }
            stack.pop();
            rest = &r[n..];
        } else if let Some(r) = rest.strip_prefix('<') {
            let name_end = r
                .find(|c: char| c.is_whitespace() || c == '/' || c == '>')
                .ok_or("unterminated XML tag")?;
            let mut e = Element {
                name: r[..name_end].to_string(),
                ..Element::default()
            };
            if e.name.is_empty() {
                return Err("XML tag without a name".to_string());
            }
            let mut r = &r[name_end..];
            let self_closing = loop {
                r = r.trim_start();
                if let Some(t) = r.strip_prefix("/>") {
                    r = t;
                    break true;
                }
                if let Some(t) = r.strip_prefix('>') {
                    r = t;
                    break false;
                }
                let eq = r.find('=').ok_or("XML attribute without a value")?;
                let key = r[..eq].trim().to_string();
                let v = r[eq + 1..].trim_start();
                let quote = v
                    .chars()
                    .next()
                    .filter(|&q| q == '"' || q == '\'')
                    .ok_or("XML attribute value not quoted")?;
                let v = &v[1..];
                let close = v.find(quote).ok_or("unterminated XML attribute value")?;
                e.attrs.push((key, unescape(&v[..close])));
                r = &v[close + 1..];
            };
            if elems.len() >= 1_000_000 {
                return Err("XML has too many elements".to_string());
            }
            let id = elems.len();
            elems.push(e);
            if let Some(p) = elems.get_mut(top) {
                p.children.push(id);
            }
            if !self_closing {
                stack.push(id);
            }
            rest = r;
        } else {
            let n = rest.find('<').unwrap_or(rest.len());
            if let Some(e) = elems.get_mut(top) {
                e.text.push_str(&unescape(&rest[..n]));
            }
            rest = &rest[n..];
        }
    }
    if stack.len() != 1 {
        return Err("XML ends inside an element".to_string());
    }
    Ok(elems)
}

#[cfg(test)]
mod tests;
