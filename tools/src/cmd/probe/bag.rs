//! `probe record` and `probe play`: channels to and from MCAP files.
//!
//! # File layout
//!
//! * One MCAP channel per evcatch channel, topic `/<channel>` (`/track`), message encoding
//!   `json`, with a `jsonschema` schema named after the payload's iceoryx2 type
//!   (`evcatch::TrackSample@2`; event batches `evcatch::EventBatchHeader@2+evcatch::Event@2[]`).
//! * Each message is the JSON object `probe echo --json` prints: every field of the payload's
//!   layout table by name, the `Stamp` nested (`stamp.data_time_us` is the data time), padding
//!   left out, non-finite floats as `null`, `uint8_t` arrays of 65+ elements (the frame's
//!   pixels) as base64 without their trailing zero bytes.
//! * An event batch is one message: the header's fields plus `events`, an object of columns
//!   with one array per `Event` field (`t_us`, `x`, `y`, `polarity`), `count` elements each.
//! * Log time = receive time in the recorder (CLOCK_MONOTONIC, ns); publish time = the
//!   sample's `stamp.publish_time_ns` (CLOCK_MONOTONIC of the publisher, ns); sequence = the
//!   message's index on its channel in the file.
//! * The binary payload can be rebuilt without this program: the schema's `description` and
//!   its `evcatch_layout` annotation, and the channel metadata (`evcatch.type`, `evcatch.size`,
//!   `evcatch.layout` = `name:offset:size:c_type;…`), give the little-endian `#[repr(C)]`
//!   layout with every offset; a metadata record `evcatch` states the clocks.
//!
//! The file is written by the output rules of `crate::output` (a temporary renamed into place
//! when complete, also on Ctrl-C; a device written directly).

use super::CliError;
use super::tap::{Kind, Sink, Tap, from_bytes, known_channels, open_sink, open_tap, type_name_of};
use crate::decode::{
    columns_schema, decode_columns, decode_fields, encode_columns, encode_fields, flat_layout,
    flat_layout_text, object_schema,
};
use evcatch_runtime::wait_loop::{self, Flow};
use evcatch_runtime::{Ipc, WaitMode, monotonic_ns};
use ipc_schema::Event;
use ipc_schema::layout::Layout;
use serde_json::{Map, Value, json};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Topic of a channel in the file.
pub fn topic_of(channel: &str) -> String {
    format!("/{channel}")
}

fn layout_json(fields: &[ipc_schema::layout::FieldLayout]) -> Value {
    Value::Array(
        flat_layout(fields)
            .into_iter()
            .map(|(name, offset, size, c_type)| json!({ "name": name, "offset": offset, "size": size, "c_type": c_type }))
            .collect(),
    )
}

/// The `jsonschema` schema of a channel's messages, with the binary layout as an annotation.
pub fn schema_of(kind: &Kind) -> Value {
    let mut schema = object_schema(&kind.fields);
    let mut binary = json!({
        "type_name": kind.type_name,
        "c_name": kind.c_name,
        "size": kind.size,
        "endianness": "little",
        "layout": layout_json(&kind.fields),
    });
    let mut description = format!(
        "{} ({}): a {}-byte little-endian #[repr(C)] struct; fields name:offset:size:C type = {}",
        kind.type_name,
        kind.c_name,
        kind.size,
        flat_layout_text(&kind.fields)
    );
    if kind.events {
        let fields = Event::fields();
        schema["properties"]["events"] = columns_schema(&fields);
        schema["properties"]["events"]["description"] =
            "the batch's events as columns: one array per Event field, `count` elements each"
                .into();
        if let Some(r) = schema["required"].as_array_mut() {
            r.push("events".into());
        }
        binary["element"] = json!({
            "type_name": type_name_of::<Event>(),
            "c_name": Event::C_NAME,
            "size": size_of::<Event>(),
            "layout": layout_json(&fields),
            "form": "columnar",
        });
        description += &format!(
            "; followed by `count` {} ({}, {} bytes each: {}), here the column object `events`",
            type_name_of::<Event>(),
            Event::C_NAME,
            size_of::<Event>(),
            flat_layout_text(&fields)
        );
    }
    let o = schema
        .as_object_mut()
        .expect("object_schema makes an object");
    let mut top = Map::new();
    top.insert(
        "$schema".into(),
        "https://json-schema.org/draft/2020-12/schema".into(),
    );
    top.insert("title".into(), kind.schema_name().into());
    top.insert("description".into(), description.into());
    top.append(o);
    top.insert("evcatch_layout".into(), binary);
    Value::Object(top)
}

fn channel_metadata(kind: &Kind, instance: &str) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    m.insert("evcatch.channel".into(), kind.channel.into());
    m.insert("evcatch.instance".into(), instance.into());
    m.insert("evcatch.type".into(), kind.type_name.into());
    m.insert("evcatch.size".into(), kind.size.to_string());
    m.insert("evcatch.layout".into(), flat_layout_text(&kind.fields));
    if kind.events {
        m.insert(
            "evcatch.element_type".into(),
            type_name_of::<Event>().into(),
        );
        m.insert(
            "evcatch.element_size".into(),
            size_of::<Event>().to_string(),
        );
        m.insert(
            "evcatch.element_layout".into(),
            flat_layout_text(&Event::fields()),
        );
        m.insert("evcatch.events_form".into(), "columnar".into());
    }
    m
}

fn file_metadata(instance: &str) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    for (k, v) in [
        (
            "log_time",
            "receive time in the recording process: CLOCK_MONOTONIC, ns",
        ),
        (
            "publish_time",
            "the sample's stamp.publish_time_ns: CLOCK_MONOTONIC of the publisher, ns",
        ),
        (
            "data_time",
            "the field stamp.data_time_us of every message: sensor time base, µs",
        ),
        (
            "message_encoding",
            "json: the payload's fields by name (see each schema's evcatch_layout for the bytes)",
        ),
        (
            "events",
            "one message per batch: header fields plus `events`, one array per Event field",
        ),
        ("floats", "null stands for NaN or ±infinity"),
        (
            "byte_arrays",
            "uint8_t arrays of 65+ elements are base64, trailing zero bytes left out",
        ),
    ] {
        m.insert(k.to_string(), v.to_string());
    }
    m.insert(
        "schema_version".into(),
        ipc_schema::SCHEMA_VERSION.to_string(),
    );
    m.insert("instance".into(), instance.into());
    m.insert("evcatch_version".into(), env!("CARGO_PKG_VERSION").into());
    m
}

/// The JSON message of one sample.
pub fn message_json(kind: &Kind, bytes: &[u8], events: Option<&[Event]>) -> Map<String, Value> {
    let mut j = decode_fields(bytes, &kind.fields);
    if let Some(events) = events {
        // SAFETY: `Event` is `#[repr(C)]` with explicit padding, so its bytes are initialised.
        let raw = unsafe {
            std::slice::from_raw_parts(events.as_ptr().cast::<u8>(), size_of_val(events))
        };
        j.insert(
            "events".into(),
            Value::Object(decode_columns(raw, size_of::<Event>(), &Event::fields())),
        );
    }
    j
}

/// Options of `probe record`.
#[derive(Debug, Clone)]
pub struct RecordOpts {
    /// Output file.
    pub out: PathBuf,
    /// Stop after this time.
    pub duration: Option<Duration>,
    /// Stop after this many messages (all channels together).
    pub count: Option<u64>,
}

/// The channels named on the command line (`all` = every channel), deduplicated.
pub fn resolve_channels(names: &[String]) -> Result<Vec<Kind>, CliError> {
    let mut out: Vec<Kind> = vec![];
    for n in names {
        let list: Vec<&str> = if n == "all" {
            known_channels()
        } else {
            vec![n.as_str()]
        };
        for c in list {
            let k = Kind::named(c)?;
            if !out.iter().any(|o| o.channel == k.channel) {
                out.push(k);
            }
        }
    }
    if out.is_empty() {
        return Err(CliError::Usage(
            "name at least one channel, or `all`".into(),
        ));
    }
    Ok(out)
}

type McapWriter = mcap::Writer<crate::output::Output>;

fn mcap_err(path: &Path) -> impl Fn(mcap::McapError) -> CliError + '_ {
    move |e| CliError::Other(format!("{}: {e}", path.display()))
}

/// Records channels into an MCAP file until `--count`, `--duration` or Ctrl-C (by the output
/// rules of `crate::output`: a failed or interrupted-by-error recording leaves no file).
pub fn record(ipc: &Ipc, names: &[String], o: RecordOpts) -> Result<(), CliError> {
    let kinds = resolve_channels(names)?;
    let taps: Vec<Box<dyn Tap>> = kinds
        .iter()
        .map(|k| open_tap(ipc, k.channel))
        .collect::<Result<_, _>>()?;
    let out = crate::output::Output::create(&o.out, &[])?;
    // Ctrl-C ends the recording, which is then completed and kept.
    out.finish_on_signal();
    let counts = record_into(ipc, &kinds, &taps, out, &o)?;
    let total: u64 = counts.iter().sum();
    let per: Vec<String> = kinds
        .iter()
        .zip(&counts)
        .map(|(k, n)| format!("{}: {n}", k.channel))
        .collect();
    eprintln!(
        "recorded {total} message(s) ({}) to {}",
        per.join(", "),
        o.out.display()
    );
    Ok(())
}

fn record_into(
    ipc: &Ipc,
    kinds: &[Kind],
    taps: &[Box<dyn Tap>],
    out: crate::output::Output,
    o: &RecordOpts,
) -> Result<Vec<u64>, CliError> {
    let err = mcap_err(&o.out);
    let mut w: McapWriter = mcap::WriteOptions::new()
        .compression(None)
        .library(format!(
            "evcatch {} ({})",
            env!("CARGO_PKG_VERSION"),
            mcap::LIBRARY_IDENTIFIER
        ))
        .create(out)
        .map_err(&err)?;
    w.write_metadata(&mcap::records::Metadata {
        name: "evcatch".into(),
        metadata: file_metadata(ipc.instance()),
    })
    .map_err(&err)?;
    let mut ids = vec![];
    for k in kinds {
        let schema =
            serde_json::to_vec(&schema_of(k)).map_err(|e| CliError::Other(e.to_string()))?;
        let sid = w
            .add_schema(&k.schema_name(), "jsonschema", &schema)
            .map_err(&err)?;
        ids.push(
            w.add_channel(
                sid,
                &topic_of(k.channel),
                "json",
                &channel_metadata(k, ipc.instance()),
            )
            .map_err(&err)?,
        );
    }
    let names: Vec<&str> = kinds.iter().map(|k| k.channel).collect();
    eprintln!(
        "recording {} to {} (Ctrl-C stops)",
        names.join(", "),
        o.out.display()
    );
    let mut counts = vec![0u64; kinds.len()];
    let start = Instant::now();
    let listeners: Vec<_> = taps.iter().map(|t| t.listener()).collect();
    let mut failed: Option<CliError> = None;
    wait_loop::run(
        &listeners,
        WaitMode::Waitset,
        Duration::from_millis(20),
        || {
            for (i, tap) in taps.iter().enumerate() {
                let kind = &kinds[i];
                tap.drain(&mut |raw| {
                    if failed.is_some() || o.count.is_some_and(|c| counts.iter().sum::<u64>() >= c)
                    {
                        return;
                    }
                    let log_time = monotonic_ns();
                    let data = match serde_json::to_vec(&message_json(kind, raw.bytes, raw.events))
                    {
                        Ok(d) => d,
                        Err(e) => {
                            failed = Some(CliError::Other(e.to_string()));
                            return;
                        }
                    };
                    let header = mcap::records::MessageHeader {
                        channel_id: ids[i],
                        sequence: counts[i] as u32,
                        log_time,
                        publish_time: raw.stamp.publish_time_ns,
                    };
                    match w.write_to_known_channel(&header, &data) {
                        Ok(()) => counts[i] += 1,
                        Err(e) => failed = Some(err(e)),
                    }
                })?;
            }
            if let Some(e) = failed.take() {
                return Err(e);
            }
            let total: u64 = counts.iter().sum();
            if o.count.is_some_and(|c| total >= c)
                || o.duration.is_some_and(|d| start.elapsed() >= d)
            {
                return Ok(Flow::Stop);
            }
            Ok(Flow::Continue)
        },
    )?;
    w.finish().map_err(&err)?;
    w.into_inner().commit()?;
    Ok(counts)
}

/// One recorded message, rebuilt as payload bytes.
#[derive(Debug, Clone)]
pub struct Recorded {
    /// Index into `Recording::kinds`.
    pub channel: usize,
    /// Receive time at recording, ns.
    pub log_time: u64,
    /// When it is played, ns after the first message: the log times with every pause longer
    /// than [`LONGEST_PAUSE_NS`] shortened to it.
    pub play_ns: u64,
    /// The payload (the header for event batches), `Kind::size` bytes.
    pub bytes: Vec<u8>,
    /// The events of a batch.
    pub events: Option<Vec<Event>>,
}

/// Longest pause `probe play` reproduces, ns: a longer one (a corrupt `log_time`, a recording
/// resumed hours later) plays as this, the way a time jump in an event recording is a gap.
pub const LONGEST_PAUSE_NS: u64 = 1_000_000_000;

/// A whole MCAP file, checked against this build's types.
#[derive(Debug)]
pub struct Recording {
    /// The channels in the file.
    pub kinds: Vec<Kind>,
    /// Every message, by log time.
    pub messages: Vec<Recorded>,
    /// Pauses longer than [`LONGEST_PAUSE_NS`], shortened to it.
    pub shortened_pauses: usize,
}

/// Checks that a recorded channel is one of ours with this build's schema.
fn check_channel(ch: &mcap::Channel<'_>) -> Result<Kind, String> {
    let name = ch.topic.strip_prefix('/').unwrap_or(&ch.topic);
    let kind =
        Kind::named(name).map_err(|_| format!("topic `{}` is not an evcatch channel", ch.topic))?;
    let schema = ch
        .schema
        .as_ref()
        .ok_or_else(|| format!("channel `{}` has no schema", ch.topic))?;
    let ours = kind.schema_name();
    if schema.name != ours {
        return Err(format!(
            "channel `{}` was recorded as `{}`, but this build's type is `{ours}` (another schema version?)",
            ch.topic, schema.name
        ));
    }
    if schema.encoding != "jsonschema" || ch.message_encoding != "json" {
        return Err(format!(
            "channel `{}`: schema encoding `{}` / message encoding `{}`, expected `jsonschema` / `json`",
            ch.topic, schema.encoding, ch.message_encoding
        ));
    }
    // The same type name with another layout would be a schema bug; refuse it all the same.
    let recorded: Value = serde_json::from_slice(&schema.data)
        .map_err(|e| format!("channel `{}`: schema is not JSON: {e}", ch.topic))?;
    if let Some(layout) = recorded.get("evcatch_layout")
        && (layout.get("size") != Some(&Value::from(kind.size))
            || layout.get("layout") != Some(&layout_json(&kind.fields)))
    {
        return Err(format!(
            "channel `{}`: `{ours}` was recorded with another layout than this build's",
            ch.topic
        ));
    }
    Ok(kind)
}

/// Rebuilds one message's payload from its JSON.
pub fn message_bytes(kind: &Kind, data: &[u8]) -> Result<(Vec<u8>, Option<Vec<Event>>), String> {
    let mut obj: Map<String, Value> = match serde_json::from_slice(data) {
        Ok(Value::Object(o)) => o,
        Ok(other) => return Err(format!("expected a JSON object, got {}", json_kind(&other))),
        Err(e) => return Err(format!("not JSON: {e}")),
    };
    let events = if kind.events {
        let cols = match obj.remove("events") {
            Some(Value::Object(c)) => c,
            _ => return Err("missing `events` (an object of columns)".into()),
        };
        let (raw, n) = encode_columns(&cols, size_of::<Event>(), &Event::fields())
            .map_err(|e| format!("events: {e}"))?;
        Some((
            raw.chunks_exact(size_of::<Event>())
                .map(from_bytes::<Event>)
                .collect::<Vec<_>>(),
            n,
        ))
    } else {
        None
    };
    let bytes = encode_fields(&obj, &kind.fields, kind.size)?;
    if let Some((_, n)) = &events {
        let h: ipc_schema::EventBatchHeader = from_bytes(&bytes);
        if h.count as usize != *n {
            return Err(format!("`count` is {} but `events` has {n}", h.count));
        }
    }
    Ok((bytes, events.map(|(e, _)| e)))
}

fn json_kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

impl Recording {
    /// Keeps only the messages of `keep` (and those channels).
    pub fn retain(&mut self, keep: &[Kind]) {
        let old = std::mem::take(&mut self.kinds);
        let map: Vec<Option<usize>> = old
            .iter()
            .map(|k| {
                keep.iter().any(|c| c.channel == k.channel).then(|| {
                    self.kinds.push(k.clone());
                    self.kinds.len() - 1
                })
            })
            .collect();
        self.messages.retain_mut(|m| match map[m.channel] {
            Some(i) => {
                m.channel = i;
                true
            }
            None => false,
        });
    }
}

/// Reads and checks a whole recording: any problem is one error naming the file.
pub fn load(path: &Path) -> Result<Recording, CliError> {
    let fail = |what: String| CliError::Other(format!("{}: {what}", path.display()));
    let buf = evcatch_runtime::input::read(path, evcatch_runtime::input::MAX_DATA_BYTES)
        .map_err(|e| fail(e.to_string()))?;
    if !buf.starts_with(mcap::MAGIC) {
        return Err(fail("not an MCAP file (no MCAP magic at the start)".into()));
    }
    mcap::read::footer(&buf).map_err(|e| fail(format!("truncated or damaged MCAP file ({e})")))?;
    let stream =
        mcap::MessageStream::new(&buf).map_err(|e| fail(format!("cannot read MCAP ({e})")))?;
    let mut kinds: Vec<Kind> = vec![];
    let mut by_id: BTreeMap<u16, usize> = BTreeMap::new();
    let mut messages = vec![];
    for (n, m) in stream.enumerate() {
        let m = m.map_err(|e| fail(format!("truncated or damaged MCAP file ({e})")))?;
        let idx = match by_id.get(&m.channel.id) {
            Some(&i) => i,
            None => {
                let kind = check_channel(&m.channel).map_err(fail)?;
                if kinds.iter().any(|k| k.channel == kind.channel) {
                    return Err(fail(format!("channel `{}` appears twice", m.channel.topic)));
                }
                kinds.push(kind);
                by_id.insert(m.channel.id, kinds.len() - 1);
                kinds.len() - 1
            }
        };
        let (bytes, events) = message_bytes(&kinds[idx], &m.data).map_err(|e| {
            fail(format!(
                "message {n} on `{}` does not fit `{}`: {e}",
                m.channel.topic,
                kinds[idx].schema_name()
            ))
        })?;
        messages.push(Recorded {
            channel: idx,
            log_time: m.log_time,
            play_ns: 0,
            bytes,
            events,
        });
    }
    messages.sort_by_key(|m| m.log_time);
    let shortened_pauses = schedule(&mut messages);
    Ok(Recording {
        kinds,
        messages,
        shortened_pauses,
    })
}

/// Sets every message's play time from the log times (sorted), pauses longer than
/// [`LONGEST_PAUSE_NS`] shortened to it; returns how many were.
fn schedule(messages: &mut [Recorded]) -> usize {
    let (mut shortened, mut at) = (0, 0u64);
    let mut previous = messages.first().map_or(0, |m| m.log_time);
    for m in messages {
        let pause = m.log_time - previous;
        if pause > LONGEST_PAUSE_NS {
            shortened += 1;
        }
        at += pause.min(LONGEST_PAUSE_NS);
        m.play_ns = at;
        previous = m.log_time;
    }
    shortened
}

/// Options of `probe play`.
#[derive(Debug, Clone, Copy)]
pub struct PlayOpts {
    /// Speed factor of the recorded timing; 0 = as fast as possible.
    pub rate: f64,
    /// Start over at the end, until Ctrl-C.
    pub looped: bool,
    /// Wait for this many subscribers on every channel first.
    pub subscribers: usize,
    /// Give up waiting for subscribers after this time.
    pub wait: Duration,
    /// After the last message, stay at most this long while anyone is subscribed.
    pub keep_alive: Duration,
}

/// Sleeps until `until`, in slices, so Ctrl-C is seen; false on Ctrl-C.
fn sleep_until(until: Instant) -> bool {
    loop {
        if evcatch_runtime::signals::shutdown_requested() {
            return false;
        }
        let Some(left) = until.checked_duration_since(Instant::now()) else {
            return true;
        };
        std::thread::sleep(left.min(Duration::from_millis(50)));
    }
}

/// Republishes a loaded recording on its channels.
pub fn play(ipc: &Ipc, rec: &Recording, o: PlayOpts) -> Result<(), CliError> {
    let mut sinks: Vec<Box<dyn Sink>> = rec
        .kinds
        .iter()
        .map(|k| open_sink(ipc, k.channel))
        .collect::<Result<_, _>>()?;
    let start = Instant::now();
    while let Some((k, s)) = rec
        .kinds
        .iter()
        .zip(&sinks)
        .find(|(_, s)| s.subscriber_count() < o.subscribers)
    {
        if start.elapsed() > o.wait || evcatch_runtime::signals::shutdown_requested() {
            return Err(CliError::Other(format!(
                "only {} of {} subscriber(s) on `{}` after {:?}",
                s.subscriber_count(),
                o.subscribers,
                k.channel,
                o.wait
            )));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let mut published = 0u64;
    'outer: loop {
        let begin = Instant::now();
        for m in &rec.messages {
            if o.rate > 0.0 {
                let due = begin + Duration::from_secs_f64(m.play_ns as f64 * 1e-9 / o.rate);
                if !sleep_until(due) {
                    break 'outer;
                }
            } else if evcatch_runtime::signals::shutdown_requested() {
                break 'outer;
            }
            sinks[m.channel].publish(&m.bytes, m.events.as_deref())?;
            published += 1;
        }
        if !o.looped || rec.messages.is_empty() {
            break;
        }
    }
    if published > 0 {
        super::tap::keep_alive(
            || sinks.iter().map(|s| s.subscriber_count()).sum(),
            o.keep_alive,
        );
    }
    let names: Vec<&str> = rec.kinds.iter().map(|k| k.channel).collect();
    eprintln!(
        "played {published} message(s) on {}{}",
        if names.is_empty() {
            "no channel".to_string()
        } else {
            names.join(", ")
        },
        match rec.shortened_pauses {
            0 => String::new(),
            n => format!(
                " ({n} pause(s) longer than {} s played as {0} s)",
                LONGEST_PAUSE_NS as f64 * 1e-9
            ),
        }
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pause_longer_than_a_second_plays_as_one_second() {
        let at = |log_time: u64| Recorded {
            channel: 0,
            log_time,
            play_ns: 0,
            bytes: vec![],
            events: None,
        };
        // A message stamped 0 (sorted first) and one ~30 years on: neither waits for long.
        let mut m = vec![
            at(0),
            at(5_000_000_000_000),
            at(5_000_000_400_000),
            at(u64::MAX),
        ];
        assert_eq!(schedule(&mut m), 2);
        let play: Vec<u64> = m.iter().map(|m| m.play_ns).collect();
        assert_eq!(
            play,
            [
                0,
                LONGEST_PAUSE_NS,
                LONGEST_PAUSE_NS + 400_000,
                2 * LONGEST_PAUSE_NS + 400_000
            ]
        );
        assert_eq!(schedule(&mut []), 0);
    }

    #[test]
    fn every_channel_round_trips_through_json() {
        for name in known_channels() {
            let kind = Kind::named(name).expect("our channel");
            // A byte pattern in every field (floats made of such bytes are finite or NaN; NaN
            // would not round-trip bit for bit, so floats get plain values).
            let mut bytes: Vec<u8> = (0..kind.size).map(|i| (i * 7 + 3) as u8).collect();
            for (n, o, s, t) in flat_layout(&kind.fields) {
                if n.contains("_pad") {
                    bytes[o..o + s].fill(0);
                } else if t.starts_with("float") || t.starts_with("double") {
                    let w = if t.starts_with("float") { 4 } else { 8 };
                    for (i, c) in bytes[o..o + s].chunks_exact_mut(w).enumerate() {
                        let v = 1.25 + i as f64;
                        if w == 4 {
                            c.copy_from_slice(&(v as f32).to_le_bytes())
                        } else {
                            c.copy_from_slice(&v.to_le_bytes())
                        }
                    }
                }
            }
            let events: Vec<Event> = (0..3)
                .map(|i| Event {
                    t_us: -4 + i,
                    x: 1279,
                    y: i as u16,
                    polarity: 1,
                    _pad: [0; 3],
                })
                .collect();
            let ev = kind.events.then_some(events.as_slice());
            if kind.events {
                bytes[kind
                    .fields
                    .iter()
                    .find(|f| f.name == "count")
                    .expect("count")
                    .offset..][..4]
                    .copy_from_slice(&3u32.to_le_bytes());
            }
            let j = serde_json::to_vec(&message_json(&kind, &bytes, ev)).expect("json");
            let (back, back_events) =
                message_bytes(&kind, &j).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(back, bytes, "{name}");
            assert_eq!(back_events.as_deref(), ev, "{name}");
            let schema = schema_of(&kind);
            assert_eq!(schema["title"], kind.schema_name());
            assert_eq!(schema["evcatch_layout"]["size"], kind.size);
        }
    }

    #[test]
    fn json_that_does_not_fit_the_layout_is_refused() {
        let kind = Kind::named("track").expect("track");
        let good = message_json(&kind, &[0u8; size_of::<ipc_schema::TrackSample>()], None);
        let with = |k: &str, v: Value| {
            let mut j = good.clone();
            j.insert(k.into(), v);
            serde_json::to_vec(&j).expect("json")
        };
        for (data, why) in [
            (with("sequence", json!(-1)), "range"),
            (with("sampling", json!(256)), "range"),
            (with("x_px", json!("a")), "number"),
            (with("t_us", json!(1.5)), "integer"),
            (with("bogus", json!(1)), "unknown field"),
            (
                with("stamp", json!({ "data_time_us": 1 })),
                "missing field `stamp.publish_time_ns`",
            ),
            (b"[1]".to_vec(), "object"),
            (b"{".to_vec(), "not JSON"),
        ] {
            let e = message_bytes(&kind, &data).expect_err(why);
            assert!(e.contains(why), "{why}: {e}");
        }
        let mut j = good.clone();
        j.remove("flags");
        assert!(
            message_bytes(&kind, &serde_json::to_vec(&j).expect("json"))
                .expect_err("missing")
                .contains("missing field `flags`")
        );
    }
}
