//! The ROS-2-style probes against live channels: `probe hz` and `probe bw` measure what
//! `probe pub` sends, `probe record` writes MCAP that the `mcap` crate reads back field by
//! field, `probe play` republishes it, and bad recordings are refused with one line.

use crate::harness::{Finished, Sandbox};
use ipc_schema::layout::Layout;
use ipc_schema::{Event, EventBatchHeader, TrackSample};
use serde_json::Value;
use std::path::Path;
use std::time::Duration;

const LONG: Duration = Duration::from_secs(90);

/// The `probe pub track` pattern, restated from its documentation (tools/src/pattern.rs).
fn check_track_json(i: u64, j: &Value) {
    let f = |k: &str| j[k].clone();
    assert_eq!(f("sequence"), i, "{j}");
    assert_eq!(f("trajectory_id"), i / 10 + 1, "{j}");
    assert_eq!(f("sampling"), i % 6, "{j}");
    assert_eq!(f("flags"), i % 8, "{j}");
    assert_eq!(f("t_us"), 1_000_000 + 1_000 * i, "{j}");
    assert_eq!(
        f("dt_us"),
        if i.is_multiple_of(10) { 0 } else { 1_000 },
        "{j}"
    );
    assert_eq!(f("x_px").as_f64(), Some(0.5 * i as f64), "{j}");
    assert_eq!(f("y_px").as_f64(), Some(240.0 - 0.25 * i as f64), "{j}");
    assert_eq!(j["stamp"]["data_time_us"], 1_000_000 + 1_000 * i, "{j}");
    assert!(
        j["stamp"]["publish_time_ns"]
            .as_u64()
            .is_some_and(|t| t > 0),
        "{j}"
    );
}

fn last_json_line(done: &Finished) -> Value {
    let line = done
        .stdout
        .lines()
        .last()
        .unwrap_or_else(|| panic!("no report; stderr:\n{}", done.stderr));
    serde_json::from_str(line).expect("a JSON report line")
}

fn publish_track(sb: &mut Sandbox, n: u64, rate: u64, subscribers: usize) -> Finished {
    let mut publ = sb.evcatch();
    publ.args([
        "probe",
        "pub",
        "track",
        "-n",
        &n.to_string(),
        "--rate",
        &rate.to_string(),
    ])
    .args([
        "--subscribers",
        &subscribers.to_string(),
        "--wait",
        "60",
        "--config",
    ])
    .arg(&sb.config);
    let done = sb.run(publ, LONG);
    assert!(done.status.success(), "pub: {}", done.stderr);
    done
}

/// A subscriber finds a publisher's samples only when it next receives; `probe pub` stays
/// until its readers have gone (at most `--keep-alive`), so one that looks late still gets all.
#[test]
fn a_reader_that_looks_late_still_gets_every_published_sample() {
    const N: u64 = 5;
    let mut sb = Sandbox::new("");
    {
        let ipc = sb.ipc("test-late-reader");
        let inbox = ipc.inbox::<ipc_schema::channels::Track>().expect("inbox");
        let mut publ = sb.evcatch();
        publ.args(["probe", "pub", "track", "-n", &N.to_string()])
            .args(["--rate", "1000", "--keep-alive", "3600", "--config"])
            .arg(&sb.config);
        let publ = sb.spawn(publ);
        // Long enough for `pub` to have sent everything (about 10 ms after it starts), and it
        // is still there: this reader has not left.
        std::thread::sleep(Duration::from_secs(1));
        let mut got = vec![];
        let start = std::time::Instant::now();
        while (got.len() as u64) < N && start.elapsed() < LONG {
            while let Some(s) = inbox.receive().expect("receive") {
                got.push(s.sequence);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        assert_eq!(got, (0..N).collect::<Vec<_>>());
        // The reader leaves: `pub` ends without waiting out its keep-alive.
        drop(inbox);
        let done = sb.wait(publ, LONG);
        assert!(done.status.success(), "{}", done.stderr);
    }
    sb.finish();
}

#[test]
fn hz_and_bw_report_the_rate_and_bandwidth_of_the_publisher() {
    let mut sb = Sandbox::new("");
    let mut hz = sb.evcatch();
    hz.args([
        "probe",
        "hz",
        "track",
        "--count",
        "1000",
        "--json",
        "--timeout",
        "60",
        "--config",
    ])
    .arg(&sb.config);
    let hz = sb.spawn(hz);
    let mut bw = sb.evcatch();
    bw.args([
        "probe",
        "bw",
        "track",
        "--count",
        "1000",
        "--json",
        "--timeout",
        "60",
        "--config",
    ])
    .arg(&sb.config);
    let bw = sb.spawn(bw);
    publish_track(&mut sb, 1500, 500, 2);
    let hz = sb.wait(hz, LONG);
    let bw = sb.wait(bw, LONG);
    assert!(
        hz.status.success() && bw.status.success(),
        "hz: {}\nbw: {}",
        hz.stderr,
        bw.stderr
    );

    let h = last_json_line(&hz);
    assert_eq!(h["channel"], "track");
    assert_eq!(h["total"], 1000);
    // Wall-clock rates on a shared machine: only a broad band around the 500/s sent.
    let rate = h["rate_hz"].as_f64().expect("a rate");
    assert!((200.0..=800.0).contains(&rate), "receive rate {rate}: {h}");
    // The pattern's data time advances 1 ms per sample whatever the send rate.
    let data_rate = h["data_rate_hz"].as_f64().expect("a data rate");
    assert!(
        (data_rate - 1000.0).abs() < 1e-6,
        "data-time rate {data_rate}"
    );
    let (min, max) = (
        h["interval_min_s"].as_f64().expect("min"),
        h["interval_max_s"].as_f64().expect("max"),
    );
    assert!(min <= 1.0 / rate && 1.0 / rate <= max, "{h}");
    assert!(
        h["interval_std_s"].as_f64().is_some_and(|s| s >= 0.0),
        "{h}"
    );

    let b = last_json_line(&bw);
    let size = size_of::<TrackSample>() as f64;
    assert_eq!(b["size_mean"].as_f64(), Some(size), "{b}");
    assert_eq!(b["size_min"].as_f64(), Some(size), "{b}");
    assert_eq!(b["size_max"].as_f64(), Some(size), "{b}");
    let (bps, brate) = (
        b["bytes_per_s"].as_f64().expect("bytes/s"),
        b["rate_hz"].as_f64().expect("rate"),
    );
    assert!(
        (bps - size * brate).abs() < 1e-6 * bps,
        "bytes/s = size × rate: {b}"
    );
    assert!((200.0 * size..=800.0 * size).contains(&bps), "{b}");

    // The text form has the ros2-like fields.
    let mut text = sb.evcatch();
    text.args([
        "probe",
        "hz",
        "track",
        "--count",
        "20",
        "--timeout",
        "60",
        "--config",
    ])
    .arg(&sb.config);
    let text = sb.spawn(text);
    // 3 s of samples, not 20: the publisher counts subscriber ports, and one left by the
    // hz/bw above can still be listed for a moment, letting it start before this one exists.
    publish_track(&mut sb, 300, 100, 1);
    let text = sb.wait(text, LONG);
    assert!(text.status.success(), "{}", text.stderr);
    let line = text.stdout.lines().last().expect("a report");
    for key in [
        "average rate:",
        "data-time rate:",
        "min:",
        "max:",
        "std dev:",
        "window: 20",
    ] {
        assert!(line.contains(key), "`{key}` in {line}");
    }
    sb.finish();
}

/// Every message of a recording: (topic, sequence, log time, publish time, JSON).
fn read_mcap(path: &Path) -> Vec<(String, u32, u64, u64, Value)> {
    let buf = std::fs::read(path).expect("the recording exists");
    mcap::MessageStream::new(&buf)
        .expect("valid MCAP")
        .map(|m| {
            let m = m.expect("a valid message");
            let j: Value = serde_json::from_slice(&m.data).expect("JSON message");
            (
                m.channel.topic.clone(),
                m.sequence,
                m.log_time,
                m.publish_time,
                j,
            )
        })
        .collect()
}

fn record(sb: &mut Sandbox, args: &[&str], out: &Path) -> usize {
    let mut rec = sb.evcatch();
    rec.args(["probe", "record"])
        .args(args)
        .arg("-o")
        .arg(out)
        .arg("--config")
        .arg(&sb.config);
    sb.spawn(rec)
}

fn no_partial_files(sb: &Sandbox) {
    let partial: Vec<_> = std::fs::read_dir(&sb.dir)
        .expect("dir")
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().contains("partial"))
        .collect();
    assert!(partial.is_empty(), "left a partial file: {partial:?}");
}

#[test]
fn record_writes_a_self_describing_mcap_of_the_published_pattern() {
    const N: u64 = 100;
    let mut sb = Sandbox::new("");
    let out = sb.dir.join("track.mcap");
    let rec = record(
        &mut sb,
        &["track", "-n", &N.to_string(), "--duration", "60"],
        &out,
    );
    publish_track(&mut sb, N, 2000, 1);
    let done = sb.wait(rec, LONG);
    assert!(done.status.success(), "{}", done.stderr);
    assert!(
        done.stderr.contains(&format!("recorded {N} message(s)")),
        "{}",
        done.stderr
    );
    no_partial_files(&sb);

    let buf = std::fs::read(&out).expect("the recording exists");
    assert!(buf.starts_with(mcap::MAGIC) && buf.ends_with(mcap::MAGIC));
    let summary = mcap::Summary::read(&buf)
        .expect("a summary")
        .expect("summary section");
    assert_eq!(summary.stats.as_ref().expect("statistics").message_count, N);
    assert_eq!(summary.channels.len(), 1);
    let ch = summary.channels.values().next().expect("one channel");
    assert_eq!(ch.topic, "/track");
    assert_eq!(ch.message_encoding, "json");
    assert_eq!(ch.metadata["evcatch.type"], "evcatch::TrackSample@2");
    assert_eq!(
        ch.metadata["evcatch.size"],
        size_of::<TrackSample>().to_string()
    );
    let schema = ch.schema.as_ref().expect("a schema");
    assert_eq!(schema.name, "evcatch::TrackSample@2");
    assert_eq!(schema.encoding, "jsonschema");
    let s: Value = serde_json::from_slice(&schema.data).expect("schema JSON");
    assert_eq!(s["type"], "object");
    assert_eq!(
        s["properties"]["stamp"]["properties"]["data_time_us"]["type"],
        "integer"
    );
    assert_eq!(
        s["properties"]["x_px"]["type"],
        serde_json::json!(["number", "null"]),
        "floats may be null (NaN has no JSON form)"
    );
    assert!(s["properties"].get("_pad").is_none());
    // The binary layout, offsets included, from the schema alone.
    let layout = &s["evcatch_layout"];
    assert_eq!(layout["size"], size_of::<TrackSample>());
    let offset = |name: &str| {
        layout["layout"]
            .as_array()
            .expect("layout")
            .iter()
            .find(|f| f["name"] == name)
            .map(|f| f["offset"].clone())
    };
    for f in TrackSample::fields().iter().filter(|f| f.name != "stamp") {
        assert_eq!(offset(f.name), Some(f.offset.into()), "{}", f.name);
    }
    assert_eq!(offset("stamp.publish_time_ns"), Some(8.into()));
    assert!(
        s["description"]
            .as_str()
            .is_some_and(|d| d.contains("x_px:48:4:float")),
        "{}",
        s["description"]
    );

    // The clocks are stated in a metadata record.
    let meta: Vec<_> = mcap::read::LinearReader::new(&buf)
        .expect("valid MCAP")
        .filter_map(|r| match r.expect("a record") {
            mcap::records::Record::Metadata(m) => Some(m),
            _ => None,
        })
        .collect();
    let m = meta
        .iter()
        .find(|m| m.name == "evcatch")
        .expect("an `evcatch` metadata record");
    assert!(
        m.metadata["log_time"].contains("CLOCK_MONOTONIC"),
        "{:?}",
        m.metadata
    );

    let msgs = read_mcap(&out);
    assert_eq!(msgs.len() as u64, N);
    for (i, (topic, seq, log_time, publish_time, j)) in msgs.iter().enumerate() {
        assert_eq!(topic, "/track");
        assert_eq!(*seq as usize, i);
        check_track_json(i as u64, j);
        assert_eq!(Some(*publish_time), j["stamp"]["publish_time_ns"].as_u64());
        assert!(
            log_time >= publish_time,
            "received before it was published?"
        );
    }
    sb.finish();
}

#[test]
fn ctrl_c_still_finishes_a_valid_file() {
    let mut sb = Sandbox::new("");
    let out = sb.dir.join("all.mcap");
    let rec = record(&mut sb, &["all"], &out);
    publish_track(&mut sb, 30, 2000, 1);
    // The samples were sent; give the recorder a moment to write them, then interrupt it.
    std::thread::sleep(Duration::from_millis(500));
    sb.signal(rec, libc::SIGINT);
    let done = sb.wait(rec, LONG);
    assert!(done.status.success(), "{}", done.stderr);
    no_partial_files(&sb);
    let msgs = read_mcap(&out);
    assert_eq!(msgs.len(), 30, "{}", done.stderr);
    let buf = std::fs::read(&out).expect("file");
    let summary = mcap::Summary::read(&buf)
        .expect("summary")
        .expect("summary section");
    // `all` declares every channel, with a schema each.
    assert!(
        summary.channels.len() >= 10,
        "{:?}",
        summary
            .channels
            .values()
            .map(|c| &c.topic)
            .collect::<Vec<_>>()
    );
    assert!(summary.channels.values().all(|c| {
        c.schema
            .as_ref()
            .is_some_and(|s| s.name.starts_with("evcatch::"))
    }));
    sb.finish();
}

#[test]
fn play_republishes_the_recorded_samples() {
    const N: u64 = 60;
    let mut sb = Sandbox::new("");
    let out = sb.dir.join("track.mcap");
    let rec = record(
        &mut sb,
        &["track", "-n", &N.to_string(), "--duration", "60"],
        &out,
    );
    publish_track(&mut sb, N, 1000, 1);
    let done = sb.wait(rec, LONG);
    assert!(done.status.success(), "{}", done.stderr);
    let recorded = read_mcap(&out);

    for rate in ["1", "0"] {
        let mut echo = sb.evcatch();
        echo.args([
            "probe",
            "echo",
            "track",
            "--json",
            "-n",
            &N.to_string(),
            "--timeout",
            "60",
            "--config",
        ])
        .arg(&sb.config);
        let echo = sb.spawn(echo);
        let mut play = sb.evcatch();
        play.args(["probe", "play"])
            .arg(&out)
            .args([
                "--rate",
                rate,
                "--subscribers",
                "1",
                "--wait",
                "60",
                "--config",
            ])
            .arg(&sb.config);
        let played = sb.run(play, LONG);
        assert!(played.status.success(), "play: {}", played.stderr);
        assert!(
            played
                .stderr
                .contains(&format!("played {N} message(s) on track")),
            "{}",
            played.stderr
        );
        let echoed = sb.wait(echo, LONG);
        assert!(echoed.status.success(), "echo: {}", echoed.stderr);
        let lines: Vec<&str> = echoed.stdout.lines().collect();
        assert_eq!(lines.len() as u64, N);
        for (i, (line, (_, _, _, _, rec))) in lines.iter().zip(&recorded).enumerate() {
            let mut got: Value = serde_json::from_str(line).expect("JSON line");
            check_track_json(i as u64, &got);
            // Everything but the publish time (stamped anew by the player) is as recorded.
            let mut want = rec.clone();
            got["stamp"]["publish_time_ns"] = 0.into();
            want["stamp"]["publish_time_ns"] = 0.into();
            assert_eq!(got, want, "sample {i} at --rate {rate}");
        }
    }
    sb.finish();
}

#[test]
fn event_batches_are_recorded_as_columns_and_played_back() {
    const BATCHES: u64 = 5;
    let mut sb = Sandbox::new("");
    let out = sb.dir.join("events.mcap");
    let batch = |b: u64| -> (EventBatchHeader, Vec<Event>) {
        let events = (0..(b * 3 + 1))
            .map(|i| Event {
                t_us: (b * 100 + i) as i64,
                x: (i * 7 % 1280) as u16,
                y: b as u16,
                polarity: (i % 2) as u8,
                _pad: [0; 3],
            })
            .collect();
        (
            EventBatchHeader {
                sequence: b,
                dropped: b * 2,
                width: 1280,
                height: 720,
                ..Default::default()
            },
            events,
        )
    };
    let rec = record(
        &mut sb,
        &["events", "-n", &BATCHES.to_string(), "--duration", "60"],
        &out,
    );
    {
        let ipc = sb.ipc("test-events");
        let mut outbox = ipc.events_outbox().expect("events outbox");
        let t = std::time::Instant::now();
        while outbox.subscriber_count() < 1 {
            assert!(
                t.elapsed() < Duration::from_secs(60),
                "the recorder never subscribed"
            );
            std::thread::sleep(Duration::from_millis(5));
        }
        for b in 0..BATCHES {
            let (h, e) = batch(b);
            outbox.publish_batch(h, &e).expect("publish");
        }
        let done = sb.wait(rec, LONG);
        assert!(done.status.success(), "{}", done.stderr);
    }
    let msgs = read_mcap(&out);
    assert_eq!(msgs.len() as u64, BATCHES);
    for (b, (topic, _, _, _, j)) in msgs.iter().enumerate() {
        let (_, events) = batch(b as u64);
        assert_eq!(topic, "/events");
        assert_eq!(j["sequence"], b);
        assert_eq!(j["count"], events.len());
        assert_eq!(
            j["stamp"]["data_time_us"],
            events.last().expect("events").t_us
        );
        let col = |k: &str| {
            j["events"][k]
                .as_array()
                .expect("a column")
                .iter()
                .map(|v| v.as_i64().expect("int"))
                .collect::<Vec<_>>()
        };
        assert_eq!(
            col("t_us"),
            events.iter().map(|e| e.t_us).collect::<Vec<_>>()
        );
        assert_eq!(
            col("x"),
            events.iter().map(|e| i64::from(e.x)).collect::<Vec<_>>()
        );
        assert_eq!(
            col("polarity"),
            events
                .iter()
                .map(|e| i64::from(e.polarity))
                .collect::<Vec<_>>()
        );
    }

    // Played back: the same headers (but the publish time) and events.
    {
        let ipc = sb.ipc("test-events-in");
        let inbox = ipc.events_inbox().expect("events inbox");
        let mut play = sb.evcatch();
        play.args(["probe", "play"])
            .arg(&out)
            .args(["--rate", "1", "--subscribers", "1", "--config"])
            .arg(&sb.config);
        // Received while the player runs: a subscriber connects to a publisher's samples while
        // that publisher is alive.
        let play = sb.spawn(play);
        let mut got = vec![];
        let t = std::time::Instant::now();
        while (got.len() as u64) < BATCHES && t.elapsed() < Duration::from_secs(60) {
            match inbox
                .receive_batch(|h, e| (*h, e.to_vec()))
                .expect("receive")
            {
                Some(b) => got.push(b),
                None => std::thread::sleep(Duration::from_micros(200)),
            }
        }
        let played = sb.wait(play, LONG);
        assert!(played.status.success(), "{}", played.stderr);
        assert_eq!(got.len() as u64, BATCHES, "{}", played.stderr);
        for (b, (h, e)) in got.into_iter().enumerate() {
            let (mut want_h, want_e) = batch(b as u64);
            want_h.count = want_e.len() as u32;
            want_h.first_time_us = want_e[0].t_us;
            want_h.last_time_us = want_e.last().expect("events").t_us;
            want_h.stamp.data_time_us = want_h.last_time_us;
            want_h.stamp.publish_time_ns = h.stamp.publish_time_ns;
            assert_eq!(h, want_h);
            assert_eq!(e, want_e);
        }
    }
    sb.finish();
}

/// A one-channel MCAP file written here, as another tool or another build would.
fn write_mcap(path: &Path, schema_name: &str, schema: &[u8], message: &[u8]) {
    let mut w = mcap::Writer::new(std::io::BufWriter::new(
        std::fs::File::create(path).expect("create"),
    ))
    .expect("writer");
    let sid = w
        .add_schema(schema_name, "jsonschema", schema)
        .expect("schema");
    let cid = w
        .add_channel(sid, "/track", "json", &Default::default())
        .expect("channel");
    w.write_to_known_channel(
        &mcap::records::MessageHeader {
            channel_id: cid,
            sequence: 0,
            log_time: 1,
            publish_time: 1,
        },
        message,
    )
    .expect("message");
    w.finish().expect("finish");
}

#[test]
fn play_refuses_bad_recordings_with_one_line() {
    let mut sb = Sandbox::new("");
    let good = sb.dir.join("good.mcap");
    let rec = record(&mut sb, &["track", "-n", "20", "--duration", "60"], &good);
    publish_track(&mut sb, 20, 2000, 1);
    let done = sb.wait(rec, LONG);
    assert!(done.status.success(), "{}", done.stderr);

    let bytes = std::fs::read(&good).expect("recording");
    let truncated = sb.dir.join("truncated.mcap");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).expect("write");
    let not_mcap = sb.write("not.mcap", "this is not an MCAP file\n");
    let empty = sb.write("empty.mcap", "");
    let message = read_mcap(&good)[0].4.to_string();
    // Another schema version than this build's (2).
    let v3 = sb.dir.join("v3.mcap");
    write_mcap(&v3, "evcatch::TrackSample@3", b"{}", message.as_bytes());
    let misfit = sb.dir.join("misfit.mcap");
    let mut bad = read_mcap(&good)[0].4.clone();
    bad["x_px"] = "left".into();
    write_mcap(
        &misfit,
        "evcatch::TrackSample@2",
        b"{}",
        bad.to_string().as_bytes(),
    );
    let out_of_range = sb.dir.join("range.mcap");
    let mut bad = read_mcap(&good)[0].4.clone();
    bad["sampling"] = 300.into();
    write_mcap(
        &out_of_range,
        "evcatch::TrackSample@2",
        b"{}",
        bad.to_string().as_bytes(),
    );

    for (file, why) in [
        (&not_mcap, "not an MCAP file"),
        (&empty, "not an MCAP file"),
        (&truncated, "truncated"),
        (&v3, "evcatch::TrackSample@3"),
        (&misfit, "x_px"),
        (&out_of_range, "sampling"),
    ] {
        let mut play = sb.evcatch();
        play.args(["probe", "play"])
            .arg(file)
            .arg("--config")
            .arg(&sb.config);
        let done = sb.run(play, LONG);
        assert_eq!(
            done.status.code(),
            Some(1),
            "{}: {}",
            file.display(),
            done.stderr
        );
        let lines = done.stderr_lines();
        assert_eq!(
            lines.len(),
            1,
            "{}: one line, got:\n{}",
            file.display(),
            done.stderr
        );
        assert!(
            lines[0].starts_with("evcatch: error:") && lines[0].contains(why),
            "{}: {}",
            file.display(),
            lines[0]
        );
        assert!(!done.stderr.contains("panicked"));
    }
    sb.finish();
}

fn track_sample(sequence: u64) -> TrackSample {
    TrackSample {
        stamp: ipc_schema::Stamp {
            data_time_us: sequence as i64 * 1000,
            publish_time_ns: 0,
        },
        sequence,
        trajectory_id: 1,
        sampling: 0,
        flags: 0,
        _pad: [0; 2],
        t_us: sequence as i64 * 1000,
        dt_us: 1000,
        x_px: 10.0,
        y_px: 20.0,
    }
}

/// A new subscriber first receives the channel's history (the track channel keeps 2048
/// samples): `hz`, `bw` and `record` took it for traffic of the moment they started (millions
/// of Hz, a recording of samples published long before). They now count what is published
/// after they start.
#[test]
fn hz_and_record_skip_the_history_a_new_subscriber_receives() {
    let mut sb = Sandbox::new("");
    let ipc = sb.ipc("test-publisher");
    let mut track = ipc
        .outbox::<ipc_schema::channels::Track>()
        .expect("track outbox");
    for i in 0..100 {
        track.publish(track_sample(i)).expect("publish");
    }
    // Only history is there: nothing to count.
    let mut hz = sb.evcatch();
    hz.args([
        "probe",
        "hz",
        "track",
        "--count",
        "5",
        "--timeout",
        "2",
        "--config",
    ])
    .arg(&sb.config);
    let done = sb.run(hz, LONG);
    assert_eq!(
        done.status.code(),
        Some(1),
        "{}\n{}",
        done.stdout,
        done.stderr
    );
    assert!(done.stderr.contains("after 0 sample(s)"), "{}", done.stderr);

    let out = sb.dir.join("live.mcap");
    let rec = record(&mut sb, &["track", "--duration", "3"], &out);
    let start = std::time::Instant::now();
    let mut next = 100;
    while !sb.has_exited(rec) && start.elapsed() < LONG {
        track.publish(track_sample(next)).expect("publish");
        next += 1;
        std::thread::sleep(Duration::from_millis(10));
    }
    let done = sb.wait(rec, LONG);
    assert!(done.status.success(), "{}", done.stderr);
    let messages = read_mcap(&out);
    assert!(!messages.is_empty(), "nothing recorded: {}", done.stderr);
    for (_, _, _, _, j) in &messages {
        let seq = j["sequence"].as_u64().expect("a sequence");
        assert!(seq >= 100, "history sample {seq} recorded");
    }
    drop(track);
    drop(ipc);
    sb.finish();
}

/// `probe … | head` used to panic with a backtrace ("failed printing to stdout") once the
/// reader had gone; a closed stdout now ends the probe quietly.
#[test]
fn a_probe_whose_reader_has_gone_ends_quietly() {
    let mut sb = Sandbox::new("");
    let mut sh = std::process::Command::new("bash");
    sh.arg("-c")
        .arg("set -o pipefail; \"$0\" probe list --config \"$1\" | true")
        .arg(env!("CARGO_BIN_EXE_evcatch"))
        .arg(&sb.config);
    let done = sb.run(sh, LONG);
    assert!(!done.stderr.contains("panicked"), "{}", done.stderr);
    assert!(done.status.success(), "{}", done.stderr);
    sb.finish();
}
