//! Samples cross process boundaries intact, in Rust and in Python, and a peer with another
//! payload layout is refused.

use crate::harness::Sandbox;
use iceoryx2::prelude::*;
use ipc_schema::channels::{Channel, Qos, Track};
use std::time::Duration;

const N: u64 = 50;

/// The `probe pub` pattern, restated here from its documentation (tools/src/pattern.rs).
fn check_track_json(i: u64, j: &serde_json::Value) {
    let f = |k: &str| j[k].clone();
    assert_eq!(f("sequence"), i);
    assert_eq!(f("trajectory_id"), i / 10 + 1);
    assert_eq!(f("sampling"), i % 6);
    assert_eq!(f("flags"), i % 8);
    assert_eq!(f("t_us"), 1_000_000 + 1_000 * i);
    assert_eq!(f("dt_us"), if i.is_multiple_of(10) { 0 } else { 1_000 });
    assert_eq!(f("x_px").as_f64(), Some(0.5 * i as f64));
    assert_eq!(f("y_px").as_f64(), Some(240.0 - 0.25 * i as f64));
    assert_eq!(j["stamp"]["data_time_us"], 1_000_000 + 1_000 * i);
    assert!(
        j["stamp"]["publish_time_ns"]
            .as_u64()
            .is_some_and(|t| t > 0)
    );
}

#[test]
fn a_sample_published_by_one_process_arrives_field_by_field_in_another() {
    let mut sb = Sandbox::new("");
    let mut echo = sb.evcatch();
    echo.args([
        "probe",
        "echo",
        "track",
        "--json",
        "-n",
        &N.to_string(),
        "--timeout",
        "30",
        "--config",
    ])
    .arg(&sb.config);
    let echo = sb.spawn(echo);
    let mut publ = sb.evcatch();
    publ.args([
        "probe",
        "pub",
        "track",
        "-n",
        &N.to_string(),
        "--rate",
        "2000",
        "--config",
    ])
    .arg(&sb.config);
    let published = sb.run(publ, Duration::from_secs(30));
    assert!(published.status.success(), "{}", published.stderr);
    let echoed = sb.wait(echo, Duration::from_secs(30));
    assert!(echoed.status.success(), "{}", echoed.stderr);
    let lines: Vec<&str> = echoed.stdout.lines().collect();
    assert_eq!(lines.len() as u64, N);
    for (i, line) in lines.iter().enumerate() {
        let j: serde_json::Value = serde_json::from_str(line).expect("JSON line");
        check_track_json(i as u64, &j);
    }
    sb.finish();
}

/// A payload that claims the track sample's type name but has another layout, as a peer built
/// against another schema version would.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("evcatch::TrackSample@2")]
#[repr(C)]
struct ImpostorTrack {
    a: u64,
}

/// The track channel with the impostor's payload.
struct ImpostorChannel;
impl Channel for ImpostorChannel {
    type Payload = ImpostorTrack;
    type Header = ();
    const NAME: &'static str = Track::NAME;
    const QOS: Qos = Track::QOS;
}

/// The track channel name with the prediction payload: a wrong type under the right name.
struct WrongTypeChannel;
impl Channel for WrongTypeChannel {
    type Payload = ipc_schema::Prediction;
    type Header = ();
    const NAME: &'static str = Track::NAME;
    const QOS: Qos = Track::QOS;
}

#[test]
fn a_peer_with_another_type_or_layout_is_refused() {
    let mut sb = Sandbox::new("");
    {
        let ipc = sb.ipc("test-impostor");
        let _impostor = ipc
            .outbox::<ImpostorChannel>()
            .expect("the first creator wins");
        // In-process, through the runtime: refused with a typed error naming the channel.
        let right = sb.ipc("test-right");
        let err = right.inbox::<Track>().expect_err("layout differs");
        assert!(
            matches!(err, evcatch_runtime::IpcError::WrongType { .. }),
            "{err}"
        );
        assert!(
            err.to_string().contains(&format!("{}/track", sb.instance)),
            "{err}"
        );
        let err = right
            .outbox::<WrongTypeChannel>()
            .expect_err("type differs");
        assert!(
            matches!(err, evcatch_runtime::IpcError::WrongType { .. }),
            "{err}"
        );

        // Cross-process: the predictor refuses to start, with one line, exit 1.
        let mut cmd = sb.evcatch();
        cmd.args(["service", "predictor", "--config"])
            .arg(&sb.config);
        let done = sb.run(cmd, Duration::from_secs(20));
        assert_eq!(done.status.code(), Some(1), "{}", done.stderr);
        let last = done
            .stderr_lines()
            .last()
            .map(|s| s.to_string())
            .unwrap_or_default();
        assert!(
            last.contains("different payload type or layout"),
            "{}",
            done.stderr
        );
    }
    sb.finish();
}

fn python_with_iceoryx2() -> Result<(), String> {
    let out = std::process::Command::new("python3")
        .args([
            "-c",
            "import iceoryx2, sys; sys.exit(0 if iceoryx2.__file__ else 1)",
        ])
        .output()
        .map_err(|e| format!("python3 not runnable: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err("the PyPI package iceoryx2 is not installed".into())
    }
}

#[test]
fn python_reads_every_field_of_a_live_rust_channel() {
    if let Err(why) = python_with_iceoryx2() {
        // CI installs it (.ci/run); elsewhere say why this check did not run.
        assert!(
            std::env::var_os("CI").is_none(),
            "CI must run the cross-language test: {why}"
        );
        eprintln!(
            "SKIPPED python_reads_every_field_of_a_live_rust_channel: {why} (pip install iceoryx2==0.10.0)"
        );
        return;
    }
    let mut sb = Sandbox::new("");
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/py/check_track_pattern.py");
    let mut py = std::process::Command::new("python3");
    py.arg(script)
        .args([
            "--instance",
            &sb.instance,
            "--prefix",
            &sb.prefix,
            "--count",
            &N.to_string(),
            "--root",
        ])
        .arg(sb.dir.join("iox2"));
    let py = sb.spawn(py);
    let mut publ = sb.evcatch();
    publ.args([
        "probe",
        "pub",
        "track",
        "-n",
        &N.to_string(),
        "--rate",
        "2000",
        "--wait",
        "30",
        "--config",
    ])
    .arg(&sb.config);
    let published = sb.run(publ, Duration::from_secs(40));
    let checked = sb.wait(py, Duration::from_secs(40));
    assert!(
        published.status.success(),
        "publisher: {}",
        published.stderr
    );
    assert!(
        checked.status.success(),
        "python: {}{}",
        checked.stdout,
        checked.stderr
    );
    assert!(
        checked.stdout.contains(&format!("{N} samples ok")),
        "{}",
        checked.stdout
    );
    sb.finish();
}
