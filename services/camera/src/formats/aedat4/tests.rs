//! Tests of the AEDAT 4.0 reader: hand-made files built from the format description (so the
//! reader is not only checked against itself or one writer), hostile inputs, and the shared
//! field recordings against an independent decoder.

use super::*;
use crate::formats::detect;
use rand::{Rng, RngCore, SeedableRng};
use std::io::Cursor;

// ---- building files -----------------------------------------------------------------------

/// An IOHeader flatbuffer laid out by hand: root offset, "IOHE", vtable, table, string.
fn io_header(compression: i32, data_table: i64, xml: &str) -> Vec<u8> {
    let mut b = Vec::new();
    b.extend_from_slice(&20u32.to_le_bytes()); // root: table at 20
    b.extend_from_slice(b"IOHE");
    // vtable at 8: 10 bytes (3 fields), table of 20 bytes; fields at +4, +8, +16
    for v in [10u16, 20, 4, 8, 16] {
        b.extend_from_slice(&v.to_le_bytes());
    }
    b.extend_from_slice(&[0, 0]); // pad to 20
    assert_eq!(b.len(), 20);
    b.extend_from_slice(&(20i32 - 8).to_le_bytes()); // soffset to the vtable
    b.extend_from_slice(&compression.to_le_bytes()); // 24
    b.extend_from_slice(&data_table.to_le_bytes()); // 28
    b.extend_from_slice(&4u32.to_le_bytes()); // 36 → string at 40
    b.extend_from_slice(&(xml.len() as u32).to_le_bytes());
    b.extend_from_slice(xml.as_bytes());
    b.push(0);
    b
}

/// A declared stream: `(id, typeIdentifier, Some((sizeX, sizeY)))`.
type StreamSpec<'a> = (i32, &'a str, Option<(u16, u16)>);

/// The stream XML in the layout DV writes.
fn stream_xml(streams: &[StreamSpec]) -> String {
    let mut x =
        String::from("<dv version=\"2.0\">\n    <node name=\"outInfo\" path=\"/outInfo/\">\n");
    for (id, ty, size) in streams {
        x += &format!("        <node name=\"{id}\" path=\"/outInfo/{id}/\">\n");
        x += "            <attr key=\"compression\" type=\"string\">NONE</attr>\n";
        x += &format!("            <attr key=\"typeIdentifier\" type=\"string\">{ty}</attr>\n");
        if let Some((w, h)) = size {
            x += &format!("            <node name=\"info\" path=\"/outInfo/{id}/info/\">\n");
            x += &format!("                <attr key=\"sizeX\" type=\"int\">{w}</attr>\n");
            x += &format!("                <attr key=\"sizeY\" type=\"int\">{h}</attr>\n");
            x += "                <attr key=\"source\" type=\"string\">test &amp; co</attr>\n";
            x += "            </node>\n";
        }
        x += "        </node>\n";
    }
    x += "    </node>\n</dv>\n";
    x
}

/// A size-prefixed EventPacket flatbuffer: prefix, root offset, "EVTS", vtable, table, vector.
fn event_packet(events: &[Event]) -> Vec<u8> {
    let mut b = Vec::new();
    b.extend_from_slice(&16u32.to_le_bytes()); // root: table at 16
    b.extend_from_slice(b"EVTS");
    for v in [6u16, 8, 4] {
        b.extend_from_slice(&v.to_le_bytes()); // vtable at 8: one field at +4
    }
    b.extend_from_slice(&[0, 0]);
    b.extend_from_slice(&8i32.to_le_bytes()); // 16: soffset → vtable at 8
    b.extend_from_slice(&4u32.to_le_bytes()); // 20: → vector at 24
    b.extend_from_slice(&(events.len() as u32).to_le_bytes());
    for e in events {
        b.extend_from_slice(&e.t_us.to_le_bytes());
        b.extend_from_slice(&(e.x as i16).to_le_bytes());
        b.extend_from_slice(&(e.y as i16).to_le_bytes());
        b.extend_from_slice(&[e.polarity, 0xAA, 0xBB, 0xCC]); // padding must be ignored
    }
    let mut out = (b.len() as u32).to_le_bytes().to_vec();
    out.extend_from_slice(&b);
    out
}

fn compress(compression: i32, raw: &[u8]) -> Vec<u8> {
    match compression {
        0 => raw.to_vec(),
        1 | 2 => {
            use std::io::Write;
            let mut enc = lz4_flex::frame::FrameEncoder::new(Vec::new());
            enc.write_all(raw).expect("lz4 write");
            enc.finish().expect("lz4 finish")
        }
        3 | 4 => zstd::bulk::compress(raw, if compression == 4 { 19 } else { 3 }).expect("zstd"),
        _ => unreachable!(),
    }
}

/// One packet of a file under construction.
enum Pkt {
    Events(i32, Vec<Event>),
    Raw(i32, Vec<u8>),
}

/// A whole file; with `table` the header points at a fake data table after the packets.
fn file(compression: i32, xml: &str, packets: &[Pkt], table: bool) -> Vec<u8> {
    let mut body = Vec::new();
    for p in packets {
        let (id, bytes) = match p {
            Pkt::Events(id, ev) => (*id, compress(compression, &event_packet(ev))),
            Pkt::Raw(id, bytes) => (*id, bytes.clone()),
        };
        body.extend_from_slice(&id.to_le_bytes());
        body.extend_from_slice(&(bytes.len() as i32).to_le_bytes());
        body.extend_from_slice(&bytes);
    }
    let header_len = io_header(compression, 0, xml).len();
    let dt = if table {
        (18 + header_len + body.len()) as i64
    } else {
        -1
    };
    let header = io_header(compression, dt, xml);
    let mut f = MAGIC.to_vec();
    f.extend_from_slice(&(header.len() as i32).to_le_bytes());
    f.extend_from_slice(&header);
    f.extend_from_slice(&body);
    if table {
        // Not a packet: garbage here must never be read as one.
        f.extend_from_slice(&[0xFF; 8]);
        f.extend_from_slice(b"a data table that is not a packet");
    }
    f
}

fn ev(t: i64, x: u16, y: u16, p: u8) -> Event {
    Event {
        t_us: t,
        x,
        y,
        polarity: p,
        _pad: [0; 3],
    }
}

fn some_events(n: usize, t0: i64) -> Vec<Event> {
    (0..n)
        .map(|i| {
            ev(
                t0 + i as i64 * 7,
                (i * 13 % 640) as u16,
                (i * 7 % 480) as u16,
                (i % 3 == 0) as u8,
            )
        })
        .collect()
}

fn open(bytes: Vec<u8>) -> Result<Box<dyn EventReader>, FormatError> {
    reader(Box::new(Cursor::new(bytes)))
}

/// Reads everything with `max` per call; the error, if any, ends the read.
fn read_all(bytes: Vec<u8>, max: usize) -> (Vec<Event>, Option<FormatError>) {
    let mut out = Vec::new();
    let mut r = match open(bytes) {
        Ok(r) => r,
        Err(e) => return (out, Some(e)),
    };
    for _ in 0..10_000_000 {
        match r.read_events(&mut out, max) {
            Ok(0) => return (out, None),
            Ok(n) => assert!(n <= max, "appended {n} > max {max}"),
            Err(e) => return (out, Some(e)),
        }
    }
    panic!("reader did not terminate");
}

fn same(a: &[Event], b: &[Event]) -> bool {
    a.len() == b.len()
        && a.iter()
            .zip(b)
            .all(|(a, b)| a.t_us == b.t_us && a.x == b.x && a.y == b.y && a.polarity == b.polarity)
}

const XML_ONE: &[StreamSpec] = &[(0, "EVTS", Some((640, 480)))];

fn three_packet_file(compression: i32, table: bool) -> (Vec<u8>, Vec<Event>) {
    let a = some_events(5, 100);
    let b = some_events(3, 1000);
    let c = some_events(9, 5000);
    let xml = stream_xml(&[
        (0, "EVTS", Some((640, 480))),
        (1, "FRME", Some((640, 480))),
        (2, "IMUS", None),
    ]);
    let f = file(
        compression,
        &xml,
        &[
            Pkt::Events(0, a.clone()),
            Pkt::Raw(
                1,
                b"not even a flatbuffer: frames are skipped undecoded".to_vec(),
            ),
            Pkt::Events(0, b.clone()),
            Pkt::Raw(2, vec![]),
            Pkt::Events(0, vec![]),
            Pkt::Events(0, c.clone()),
        ],
        table,
    );
    (f, [a, b, c].concat())
}

// ---- well-formed files --------------------------------------------------------------------

#[test]
fn hand_made_files_read_back_for_every_compression() {
    for compression in 0..=4 {
        for table in [false, true] {
            let (f, want) = three_packet_file(compression, table);
            let len = f.len() as u64;
            let mut r = open(f).expect("open");
            assert_eq!(r.format(), Format::Aedat4);
            assert_eq!(
                r.sensor(),
                Some(SensorSize {
                    width: 640,
                    height: 480
                })
            );
            let mut got = Vec::new();
            while r.read_events(&mut got, 1000).expect("read") > 0 {}
            assert!(same(&got, &want), "compression {compression} table {table}");
            assert_eq!(r.read_events(&mut got, 10).expect("after end"), 0);
            if !table {
                assert_eq!(r.bytes_read(), len, "all compressed bytes consumed");
            } else {
                assert!(r.bytes_read() < len, "the data table is not read");
            }
        }
    }
}

#[test]
fn polarity_and_coordinates_follow_the_struct_layout() {
    let events = vec![
        ev(-5, 0, 0, 1),
        ev(i64::MAX, 65535, 32768, 0),
        ev(42, 303, 239, 7),
    ];
    let f = file(0, &stream_xml(XML_ONE), &[Pkt::Events(0, events)], false);
    let (got, e) = read_all(f, 100);
    assert!(e.is_none());
    assert_eq!((got[0].t_us, got[0].polarity), (-5, 1));
    assert_eq!(
        (got[1].t_us, got[1].x, got[1].y, got[1].polarity),
        (i64::MAX, 65535, 32768, 0)
    );
    assert_eq!(got[2].polarity, 1, "any non-zero bool is ON");
    assert!(got.iter().all(|e| e._pad == [0; 3]));
}

#[test]
fn non_event_streams_are_skipped() {
    let (f, want) = three_packet_file(3, false);
    let (got, e) = read_all(f, usize::MAX);
    assert!(e.is_none(), "{e:?}");
    assert!(same(&got, &want));
}

#[test]
fn only_the_first_event_stream_is_delivered() {
    let xml = stream_xml(&[(3, "EVTS", Some((100, 50))), (1, "EVTS", Some((346, 260)))]);
    let a = some_events(4, 10);
    let b = some_events(6, 20);
    let f = file(
        0,
        &xml,
        &[Pkt::Events(3, a), Pkt::Events(1, b.clone())],
        false,
    );
    let r = open(f.clone()).expect("open");
    assert_eq!(
        r.sensor(),
        Some(SensorSize {
            width: 346,
            height: 260
        })
    );
    let (got, e) = read_all(f, 100);
    assert!(e.is_none());
    assert!(same(&got, &b));
}

#[test]
fn small_max_carries_over_without_loss_or_duplication() {
    for compression in [0, 1, 3] {
        let (f, want) = three_packet_file(compression, true);
        for max in [1, 2, 3, 4, 7, 16, 17] {
            let mut r = open(f.clone()).expect("open");
            let mut got = Vec::new();
            loop {
                let before = got.len();
                let n = r.read_events(&mut got, max).expect("read");
                assert_eq!(got.len() - before, n);
                assert!(n <= max);
                if n == 0 {
                    break;
                }
            }
            assert!(same(&got, &want), "compression {compression} max {max}");
        }
    }
}

#[test]
fn detect_recognises_the_files() {
    for compression in [0, 2, 4] {
        let (f, _) = three_packet_file(compression, true);
        assert_eq!(detect(&f[..f.len().min(64)]), Some(Format::Aedat4));
    }
}

#[test]
fn missing_sensor_size_is_none() {
    let f = file(
        0,
        &stream_xml(&[(0, "EVTS", None)]),
        &[Pkt::Events(0, some_events(2, 0))],
        false,
    );
    let r = open(f).expect("open");
    assert_eq!(r.sensor(), None);
}

// ---- broken files -------------------------------------------------------------------------

#[test]
fn wrong_magic_is_unknown_format() {
    let (mut f, _) = three_packet_file(0, false);
    f[5] = b'X';
    let e = open(f).err().expect("must fail");
    assert_eq!((e.kind, e.offset), (FormatErrorKind::UnknownFormat, 0));
    let e = open(b"#!AER-DAT3.1\r\n".to_vec())
        .err()
        .expect("AEDAT 3 is not AEDAT 4");
    assert_eq!(e.kind, FormatErrorKind::UnknownFormat);
    let e = open(Vec::new()).err().expect("empty");
    assert_eq!(e.kind, FormatErrorKind::Truncated);
}

#[test]
fn truncation_anywhere_gives_an_error_or_a_correct_prefix() {
    for compression in [0, 1, 3] {
        for table in [false, true] {
            let (f, want) = three_packet_file(compression, table);
            let end_of_packets = if table { f.len() - 41 } else { f.len() };
            for cut in (0..f.len())
                .step_by(3)
                .chain([end_of_packets - 1, end_of_packets])
            {
                let (got, e) = read_all(f[..cut].to_vec(), 4);
                assert!(want.starts_with_events(&got), "cut {cut}: not a prefix");
                // A stream reader stops at the data table without reading it, so a cut inside
                // the table is invisible; everywhere before it must be reported.
                // Without a data table a cut between packets is a valid shorter file.
                let boundary = !table && (0..=6).any(|n| packet_offset(&f, n) == cut);
                if cut < end_of_packets && !boundary {
                    let e =
                        e.unwrap_or_else(|| panic!("cut {cut} of {} read as complete", f.len()));
                    assert!(
                        matches!(
                            e.kind,
                            FormatErrorKind::Truncated | FormatErrorKind::Corrupt
                        ),
                        "cut {cut}: {e:?}"
                    );
                    assert!(
                        e.offset <= cut as u64,
                        "cut {cut}: offset {} past the end",
                        e.offset
                    );
                } else {
                    assert!(e.is_none(), "cut {cut}: {e:?}");
                    assert!(boundary || got.len() == want.len());
                }
            }
        }
    }
}

trait Prefix {
    fn starts_with_events(&self, p: &[Event]) -> bool;
}
impl Prefix for Vec<Event> {
    fn starts_with_events(&self, p: &[Event]) -> bool {
        p.len() <= self.len() && same(&self[..p.len()], p)
    }
}

/// Byte offset of the n-th packet header (0-based) in a file built by `file`.
fn packet_offset(f: &[u8], n: usize) -> usize {
    let mut at = 18 + u32::from_le_bytes(f[14..18].try_into().expect("4")) as usize;
    for _ in 0..n {
        at += 8 + u32::from_le_bytes(f[at + 4..at + 8].try_into().expect("4")) as usize;
    }
    at
}

#[test]
fn corrupt_flatbuffer_offsets_are_corrupt_at_the_packet() {
    let good = some_events(4, 0);
    // Each patch is (offset in the uncompressed packet, bytes).
    let patches: &[(usize, &[u8])] = &[
        (4, &0xFFFF_FFF0u32.to_le_bytes()),  // root offset
        (20, &0x7FFF_0000i32.to_le_bytes()), // soffset to the vtable
        (12, &[0xFF, 0x7F]),                 // vtable length
        (16, &[0xF0, 0xFF]),                 // field 0 offset
        (24, &0x1000_0000u32.to_le_bytes()), // vector offset
        (28, &0x0FFF_FFFFu32.to_le_bytes()), // element count
        (0, &0xFFFF_FFFFu32.to_le_bytes()),  // size prefix
        (8, b"FRME"),                        // wrong file identifier
    ];
    for compression in [0, 3] {
        for (at, bytes) in patches {
            let mut raw = event_packet(&good);
            raw[*at..*at + bytes.len()].copy_from_slice(bytes);
            let f = file(
                compression,
                &stream_xml(XML_ONE),
                &[
                    Pkt::Events(0, good.clone()),
                    Pkt::Raw(0, compress(compression, &raw)),
                ],
                false,
            );
            let (got, e) = read_all(f.clone(), 100);
            assert!(same(&got, &good), "the good packet before it is delivered");
            let e = e.unwrap_or_else(|| panic!("patch at {at} accepted"));
            assert_eq!(e.kind, FormatErrorKind::Corrupt, "patch at {at}: {e:?}");
            assert_eq!(e.offset, packet_offset(&f, 1) as u64, "patch at {at}: {e}");
        }
    }
}

#[test]
fn absurd_packet_sizes_and_undeclared_streams_are_refused() {
    for (id, size) in [
        (0i32, -1i32),
        (0, i32::MIN),
        (0, (MAX_PACKET_BYTES + 1) as i32),
        (7, 4),
    ] {
        let mut f = file(
            0,
            &stream_xml(XML_ONE),
            &[Pkt::Events(0, some_events(2, 0))],
            false,
        );
        let at = f.len() as u64;
        f.extend_from_slice(&id.to_le_bytes());
        f.extend_from_slice(&size.to_le_bytes());
        f.extend_from_slice(&[0; 4]);
        let (got, e) = read_all(f, 100);
        assert_eq!(got.len(), 2);
        let e = e.expect("refused");
        assert_eq!((e.kind, e.offset), (FormatErrorKind::Corrupt, at), "{e}");
    }
}

#[test]
fn a_packet_running_into_the_data_table_is_corrupt() {
    let (mut f, _) = three_packet_file(0, true);
    let last = packet_offset(&f, 5);
    let size = u32::from_le_bytes(f[last + 4..last + 8].try_into().expect("4")) + 1;
    f[last + 4..last + 8].copy_from_slice(&size.to_le_bytes());
    let (_, e) = read_all(f, 100);
    let e = e.expect("refused");
    assert_eq!((e.kind, e.offset), (FormatErrorKind::Corrupt, last as u64));
}

#[test]
fn corrupt_compressed_data_is_corrupt() {
    for compression in [1, 3] {
        let mut packet = compress(compression, &event_packet(&some_events(50, 0)));
        let mid = packet.len() / 2;
        for b in &mut packet[mid..] {
            *b ^= 0x5A;
        }
        let f = file(
            compression,
            &stream_xml(XML_ONE),
            &[Pkt::Raw(0, packet)],
            false,
        );
        let (_, e) = read_all(f, 100);
        let e = e.expect("refused");
        assert_eq!(e.kind, FormatErrorKind::Corrupt, "{e}");
    }
}

#[test]
fn bad_headers_are_refused() {
    let header = |compression: i32, dt: i64, xml: &str| {
        let h = io_header(compression, dt, xml);
        let mut f = MAGIC.to_vec();
        f.extend_from_slice(&(h.len() as i32).to_le_bytes());
        f.extend_from_slice(&h);
        f
    };
    let xml = stream_xml(XML_ONE);
    let cases: Vec<(Vec<u8>, FormatErrorKind)> = vec![
        (header(9, -1, &xml), FormatErrorKind::Unsupported),
        (header(0, 3, &xml), FormatErrorKind::BadHeader),
        (
            header(0, -1, &stream_xml(&[(0, "FRME", Some((1, 1)))])),
            FormatErrorKind::Unsupported,
        ),
        (
            header(
                0,
                -1,
                "<dv><node name=\"outInfo\"><node name=\"x\"></node></node></dv>",
            ),
            FormatErrorKind::BadHeader,
        ),
        (
            header(0, -1, "<dv><node name=\"outInfo\">"),
            FormatErrorKind::BadHeader,
        ),
        (header(0, -1, "<dv></dv>"), FormatErrorKind::BadHeader),
        (
            [MAGIC.as_slice(), &(-4i32).to_le_bytes()].concat(),
            FormatErrorKind::BadHeader,
        ),
        (
            [MAGIC.as_slice(), &(100i32).to_le_bytes(), &[0; 10]].concat(),
            FormatErrorKind::Truncated,
        ),
        (
            [MAGIC.as_slice(), &(8i32).to_le_bytes(), &[0xFF; 8]].concat(),
            FormatErrorKind::BadHeader,
        ),
    ];
    for (i, (f, kind)) in cases.into_iter().enumerate() {
        let e = open(f).err().unwrap_or_else(|| panic!("case {i} accepted"));
        assert_eq!(e.kind, kind, "case {i}: {e}");
    }
}

#[test]
fn a_clean_end_before_the_promised_data_table_is_truncated() {
    let (f, want) = three_packet_file(3, true);
    // Cut at the start of the last packet: a packet boundary, but before the table.
    let cut = packet_offset(&f, 5);
    let (got, e) = read_all(f[..cut].to_vec(), 100);
    assert!(
        same(&got, &want[..want.len() - 9]),
        "every event before the cut is delivered"
    );
    let e = e.expect("the table is missing");
    assert_eq!((e.kind, e.offset), (FormatErrorKind::Truncated, cut as u64));
}

#[test]
fn errors_repeat_and_do_not_turn_into_end_of_file() {
    let (f, _) = three_packet_file(0, false);
    let mut r = open(f[..f.len() - 3].to_vec()).expect("open");
    let mut out = Vec::new();
    let first = loop {
        match r.read_events(&mut out, 1_000) {
            Ok(0) => panic!("a cut file must not end cleanly"),
            Ok(_) => {}
            Err(e) => break e,
        }
    };
    assert_eq!(r.read_events(&mut out, 1_000).err(), Some(first));
}

#[test]
fn random_bytes_never_panic_and_terminate() {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(0xAED4);
    let (valid, _) = three_packet_file(3, true);
    let (valid_lz4, _) = three_packet_file(1, false);
    for i in 0..200 {
        let len = rng.random_range(0..4096);
        let mut b = vec![0u8; len];
        rng.fill_bytes(&mut b);
        match i % 4 {
            0 => {}
            1 => b = [MAGIC.as_slice(), &b].concat(),
            // A valid file with a few random bytes flipped, and one cut at a random place.
            2 => {
                b = if i % 8 == 2 {
                    valid.clone()
                } else {
                    valid_lz4.clone()
                };
                for _ in 0..rng.random_range(1..6) {
                    let at = rng.random_range(14..b.len());
                    b[at] = rng.random();
                }
            }
            _ => {
                let mut v = valid.clone();
                v.truncate(rng.random_range(0..v.len()));
                v.extend_from_slice(&b[..b.len().min(64)]);
                b = v;
            }
        }
        let _ = read_all(b, rng.random_range(1..64));
    }
}

// ---- the shared field recordings ------------------------------------------------------------

const FIELD_DIR: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../../shared/field/recordings"
);

/// Per file: (name, events, first t, last t, Σx, Σy, ON count).
///
/// Measured with the independent PyPI `aedat` decoder (neuromorphicsystems, version 2.3.0,
/// numpy 2.4.6, Python 3.11.7):
///   python3 tools/py/aedat_reference.py /work/shared/field/recordings/field-0*.aedat4
/// They describe the shared files, not this reader.
const FIELD_EXPECTED: &[(&str, u64, i64, i64, u64, u64, u64)] = &[
    (
        "field-00.aedat4",
        1_341_557,
        985,
        99_593_485,
        200_143_352,
        199_622_477,
        682_738,
    ),
    (
        "field-01.aedat4",
        1_440_162,
        131,
        102_616_849,
        214_207_877,
        210_537_364,
        732_640,
    ),
    (
        "field-02.aedat4",
        895_750,
        1_143,
        104_644_252,
        137_416_909,
        124_483_926,
        459_177,
    ),
    (
        "field-03.aedat4",
        1_256_327,
        725,
        100_942_505,
        188_294_031,
        185_270_946,
        640_011,
    ),
    (
        "field-04.aedat4",
        965_923,
        52,
        101_251_454,
        147_963_183,
        140_413_606,
        494_116,
    ),
    (
        "field-05.aedat4",
        861_055,
        118,
        103_072_482,
        126_545_242,
        125_682_846,
        440_360,
    ),
    (
        "field-06.aedat4",
        1_270_141,
        43,
        100_253_941,
        194_966_983,
        175_639_477,
        647_744,
    ),
    (
        "field-07.aedat4",
        952_057,
        13,
        103_677_557,
        140_262_174,
        141_104_550,
        485_975,
    ),
    (
        "field-08.aedat4",
        1_048_597,
        192,
        102_358_928,
        154_416_280,
        156_194_484,
        534_409,
    ),
    (
        "field-09.aedat4",
        998_341,
        383,
        100_083_180,
        152_196_359,
        142_005_479,
        510_846,
    ),
];

/// Streams one recording and returns (events, first t, last t, Σx, Σy, ON, sensor, bytes read).
fn summarise(path: &std::path::Path) -> (u64, i64, i64, u64, u64, u64, Option<SensorSize>, u64) {
    let file = std::fs::File::open(path).expect("open recording");
    let mut r = reader(Box::new(std::io::BufReader::with_capacity(1 << 16, file))).expect("header");
    let mut buf = Vec::with_capacity(8192);
    let (mut n, mut first, mut last, mut sx, mut sy, mut on) = (0u64, None, 0i64, 0u64, 0u64, 0u64);
    loop {
        buf.clear();
        let k = r
            .read_events(&mut buf, 8192)
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        if k == 0 {
            break;
        }
        first.get_or_insert(buf[0].t_us);
        last = buf[k - 1].t_us;
        n += k as u64;
        for e in &buf {
            sx += e.x as u64;
            sy += e.y as u64;
            on += e.polarity as u64;
        }
    }
    (
        n,
        first.unwrap_or(0),
        last,
        sx,
        sy,
        on,
        r.sensor(),
        r.bytes_read(),
    )
}

#[test]
fn field_recordings_read_to_the_exact_event_counts() {
    let dir = std::path::Path::new(FIELD_DIR);
    if !dir.exists() {
        eprintln!("skipped: {FIELD_DIR} does not exist on this machine");
        return;
    }
    for &(name, events, first, last, sx, sy, on) in FIELD_EXPECTED {
        let path = dir.join(name);
        let (n, f, l, x, y, o, sensor, bytes) = summarise(&path);
        assert_eq!(
            (n, f, l, x, y, o),
            (events, first, last, sx, sy, on),
            "{name}"
        );
        assert_eq!(
            sensor,
            Some(SensorSize {
                width: 304,
                height: 240
            }),
            "{name}"
        );
        let len = std::fs::metadata(&path).expect("stat").len();
        assert!(bytes < len, "{name}: the data table at the end is not read");
    }
}

#[test]
#[ignore = "throughput measurement; run with --release -- --ignored throughput_aedat4 --nocapture"]
fn throughput_aedat4_field() {
    let dir = std::path::Path::new(FIELD_DIR);
    if !dir.exists() {
        eprintln!("skipped: {FIELD_DIR} does not exist on this machine");
        return;
    }
    let mut total_events = 0u64;
    let mut total_secs = 0f64;
    for &(name, ..) in FIELD_EXPECTED {
        let path = dir.join(name);
        // Warm the page cache so both decoders are timed on decoding, not on the disk.
        let _ = std::fs::read(&path);
        let t = std::time::Instant::now();
        let (n, ..) = summarise(&path);
        let s = t.elapsed().as_secs_f64();
        println!(
            "{name}: {n} events in {:.4} s = {:.1} Mev/s",
            s,
            n as f64 / s / 1e6
        );
        total_events += n;
        total_secs += s;
    }
    println!(
        "aedat4 total: {total_events} events in {total_secs:.4} s = {:.1} Mev/s",
        total_events as f64 / total_secs / 1e6
    );
}
