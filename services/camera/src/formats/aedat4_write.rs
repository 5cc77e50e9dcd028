//! iniVation AEDAT 4.0 writer: what `evcatch convert … out.aedat4` writes, live streams
//! included, so a recording of a DV camera keeps the sensor's own timestamps and opens in DV.
//!
//! The layout is the one `aedat4.rs` describes: the magic line, a size-prefixed `IOHeader`
//! flatbuffer (no compression, `dataTablePosition` −1: the file is written as a stream and DV
//! rebuilds its seek index on open), then one packet per at most `EVENTS_PER_PACKET` events:
//! stream id 0, byte size, and a size-prefixed `EventPacket` flatbuffer. The flatbuffers are
//! laid out by hand (two fixed tables) with every scalar aligned to its size from the start of
//! its size prefix, as the flatbuffers verifier in dv-processing checks.

use super::aedat4::MAGIC;
use super::evt_header::{BlockOutput, check_batch};
use super::{EventWriter, FormatError, SensorSize};
use ipc_schema::Event;
use std::io::Write;

/// Events per packet: DV's own packets hold a few thousand at most; smaller packets let a
/// reader start sooner, larger ones cost fewer headers.
pub const EVENTS_PER_PACKET: usize = 4096;

/// A streaming AEDAT 4.0 writer for a `sensor`-sized event stream (id 0).
pub fn writer(
    output: Box<dyn Write>,
    sensor: SensorSize,
) -> Result<Box<dyn EventWriter>, FormatError> {
    let mut out = BlockOutput::new(output);
    out.buf.extend_from_slice(MAGIC);
    out.buf.extend_from_slice(&io_header(&info_xml(sensor)));
    Ok(Box::new(Aedat4Writer {
        out,
        sensor,
        last_t: i64::MIN,
    }))
}

struct Aedat4Writer {
    out: BlockOutput,
    sensor: SensorSize,
    last_t: i64,
}

impl EventWriter for Aedat4Writer {
    fn write_events(&mut self, events: &[Event]) -> Result<(), FormatError> {
        check_batch(
            events,
            self.sensor,
            self.last_t,
            i64::MAX,
            self.out.offset(),
        )?;
        for chunk in events.chunks(EVENTS_PER_PACKET) {
            let buf = &mut self.out.buf;
            // Packet header: stream id, then the size of the size-prefixed flatbuffer.
            let body = 32 + 16 * chunk.len();
            buf.extend_from_slice(&0i32.to_le_bytes());
            buf.extend_from_slice(&(body as i32).to_le_bytes());
            event_packet(buf, chunk);
            self.out.flush_if_full()?;
        }
        if let Some(e) = events.last() {
            self.last_t = e.t_us;
        }
        Ok(())
    }

    fn finish(mut self: Box<Self>) -> Result<(), FormatError> {
        self.out.finish()
    }
}

/// The stream description DV writes: one event stream, id 0, with the sensor size.
fn info_xml(sensor: SensorSize) -> String {
    format!(
        "<dv version=\"2.0\">\n    <node name=\"outInfo\" path=\"/outInfo/\">\n        \
         <node name=\"0\" path=\"/outInfo/0/\">\n            \
         <attr key=\"compression\" type=\"string\">NONE</attr>\n            \
         <attr key=\"originalModuleName\" type=\"string\">evcatch</attr>\n            \
         <attr key=\"originalOutputName\" type=\"string\">events</attr>\n            \
         <attr key=\"typeIdentifier\" type=\"string\">EVTS</attr>\n            \
         <node name=\"info\" path=\"/outInfo/0/info/\">\n                \
         <attr key=\"sizeX\" type=\"int\">{}</attr>\n                \
         <attr key=\"sizeY\" type=\"int\">{}</attr>\n                \
         <attr key=\"source\" type=\"string\">evcatch</attr>\n            \
         </node>\n        </node>\n    </node>\n</dv>\n",
        sensor.width, sensor.height
    )
}

fn u16s(buf: &mut Vec<u8>, v: &[u16]) {
    for x in v {
        buf.extend_from_slice(&x.to_le_bytes());
    }
}

/// A size-prefixed `IOHeader` (identifier `IOHE`): compression NONE, no data table, `xml`.
/// Positions below count from the size prefix.
pub fn io_header(xml: &str) -> Vec<u8> {
    let mut b = Vec::with_capacity(64 + xml.len());
    b.extend_from_slice(&0u32.to_le_bytes()); // 0: size prefix, set at the end
    b.extend_from_slice(&20u32.to_le_bytes()); // 4: root table at 24 (relative to 4)
    b.extend_from_slice(b"IOHE"); // 8
    // 12: vtable — its length, the table's length, then fields 0 (compression),
    // 1 (dataTablePosition), 2 (infoNode) at table + 16, + 8, + 4; two bytes of padding.
    u16s(&mut b, &[10, 20, 16, 8, 4, 0]);
    b.extend_from_slice(&12i32.to_le_bytes()); // 24: table → vtable at 24 − 12
    b.extend_from_slice(&16u32.to_le_bytes()); // 28: infoNode string at 44 (relative to 28)
    b.extend_from_slice(&(-1i64).to_le_bytes()); // 32: dataTablePosition (8-aligned)
    b.extend_from_slice(&0i32.to_le_bytes()); // 40: compression NONE
    b.extend_from_slice(&(xml.len() as u32).to_le_bytes()); // 44: string length
    b.extend_from_slice(xml.as_bytes());
    b.push(0); // flatbuffer strings are NUL-terminated
    while b.len() % 4 != 0 {
        b.push(0);
    }
    let size = (b.len() - 4) as u32;
    b[..4].copy_from_slice(&size.to_le_bytes());
    b
}

/// Appends a size-prefixed `EventPacket` (identifier `EVTS`) of `events`: 32 bytes of
/// header, then the 16-byte `Event` structs 8-aligned from the size prefix.
pub fn event_packet(b: &mut Vec<u8>, events: &[Event]) {
    let size = (28 + 16 * events.len()) as u32;
    b.extend_from_slice(&size.to_le_bytes()); // 0: size prefix
    b.extend_from_slice(&16u32.to_le_bytes()); // 4: root table at 20 (relative to 4)
    b.extend_from_slice(b"EVTS"); // 8
    u16s(b, &[6, 8, 4, 0]); // 12: vtable (field 0 at table + 4), 2 bytes of padding
    b.extend_from_slice(&8i32.to_le_bytes()); // 20: table → vtable at 20 − 8
    b.extend_from_slice(&4u32.to_le_bytes()); // 24: events vector at 28 (relative to 24)
    b.extend_from_slice(&(events.len() as u32).to_le_bytes()); // 28: vector length
    for e in events {
        // 32 + 16k: struct Event { int64 t; int16 x; int16 y; bool on; } + 3 padding bytes.
        b.extend_from_slice(&e.t_us.to_le_bytes());
        b.extend_from_slice(&e.x.to_le_bytes());
        b.extend_from_slice(&e.y.to_le_bytes());
        b.extend_from_slice(&[e.polarity, 0, 0, 0]);
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::formats::aedat4::Aedat4Reader;
    use crate::formats::{EventReader, writer_for};
    use std::sync::{Arc, Mutex};

    #[derive(Clone, Default)]
    struct Shared(Arc<Mutex<Vec<u8>>>);
    impl Write for Shared {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(buf);
            Ok(buf.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn the_header_declares_the_sensor_and_a_stream_reader_reads_it_without_the_magic() {
        let sink = Shared::default();
        let sensor = SensorSize {
            width: 346,
            height: 260,
        };
        let mut w =
            writer_for(super::super::Format::Aedat4, Box::new(sink.clone()), sensor).unwrap();
        let evs: Vec<Event> = (0..5000)
            .map(|i| Event {
                t_us: 1_700_000_000_000_000 + i * 3,
                x: (i % 346) as u16,
                y: (i % 260) as u16,
                polarity: (i % 2) as u8,
                _pad: [0; 3],
            })
            .collect();
        w.write_events(&evs).unwrap();
        w.finish().unwrap();
        let bytes = sink.0.lock().unwrap().clone();
        // The network stream is the file without its magic line.
        let mut r =
            Aedat4Reader::stream(Box::new(std::io::Cursor::new(bytes[14..].to_vec()))).unwrap();
        assert_eq!(r.sensor(), Some(sensor));
        assert_eq!(r.streams()[0].type_id, "EVTS");
        let mut out = Vec::new();
        while r.read_events(&mut out, 1000).unwrap() > 0 {}
        assert_eq!(out, evs);
        assert_eq!(r.bytes_read(), bytes.len() as u64 - 14);
        // Every scalar of the event vector is 8-aligned from the packet's size prefix.
        let first_packet = 14 + 4 + u32::from_le_bytes(bytes[14..18].try_into().unwrap()) as usize;
        assert_eq!(
            &bytes[first_packet + 8 + 32..first_packet + 8 + 40],
            &evs[0].t_us.to_le_bytes()
        );
    }
}
