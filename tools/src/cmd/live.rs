//! `evcatch info tcp://…` and `evcatch convert tcp://… out.aedat4`: a live AEDAT 4.0 stream
//! (DV, dv-processing's NetworkWriter) described, measured and recorded, with the camera
//! service's own receiver (so it reconnects the same way).

use super::CliError;
use super::recording::open_writer;
use evcatch_camera::config::{NetworkAddress, NetworkConfig};
use evcatch_camera::formats::SensorFilter;
use evcatch_camera::live::{LiveMsg, LiveReceiver};
use ipc_schema::Event;
use std::path::Path;
use std::time::{Duration, Instant};

/// Reconnection for the CLI: quicker than the service's, since someone is watching.
fn cli_network() -> NetworkConfig {
    NetworkConfig {
        reconnect_min_ms: 100,
        reconnect_max_ms: 1_000,
        ..NetworkConfig::default()
    }
}

/// Waits up to `timeout` for the first connection; returns its message, or one error line
/// with the last reason the stream could not be had.
fn first_connection(
    rx: &LiveReceiver,
    addr: &NetworkAddress,
    timeout: Duration,
) -> Result<LiveMsg, CliError> {
    let until = Instant::now() + timeout;
    let mut last = String::from("nothing answered");
    while Instant::now() < until {
        if evcatch_runtime::signals::shutdown_requested() {
            break;
        }
        match rx.recv_timeout(Duration::from_millis(50)) {
            Some(m @ LiveMsg::Connected { .. }) => return Ok(m),
            Some(LiveMsg::Lost(why)) => last = why,
            _ => {}
        }
    }
    Err(CliError::Other(format!(
        "{addr}: no AEDAT 4.0 stream within {:.1} s ({last})",
        timeout.as_secs_f64()
    )))
}

/// `evcatch info tcp://…`: the stream description, then counts over `seconds` of wall time.
pub fn info(addr: &NetworkAddress, seconds: f64, json: bool) -> Result<(), CliError> {
    if !(seconds.is_finite() && (0.1..=3600.0).contains(&seconds)) {
        return Err(CliError::Usage(format!(
            "--seconds {seconds} is outside 0.1..=3600"
        )));
    }
    evcatch_runtime::signals::install().map_err(CliError::Other)?;
    let rx = LiveReceiver::start(addr.clone(), cli_network());
    let window = Duration::from_secs_f64(seconds);
    let LiveMsg::Connected {
        streams,
        event_stream,
        sensor,
    } = first_connection(&rx, addr, window.max(Duration::from_secs(3)))?
    else {
        return Err(CliError::Other(format!("{addr}: no stream header")));
    };
    if !json {
        println!("stream    {addr} (AEDAT 4.0 network stream)");
        for s in &streams {
            let size = s
                .sensor
                .map(|z| format!(" {}x{}", z.width, z.height))
                .unwrap_or_default();
            let reading = if s.id == event_stream {
                " ← read"
            } else {
                ""
            };
            println!(
                "  id {:<3} {}{size} {:?} from {:?}{reading}",
                s.id, s.type_id, s.name, s.source
            );
        }
    }
    let started = Instant::now();
    let (mut count, mut on, mut first, mut last) = (0u64, 0u64, None::<i64>, 0i64);
    let mut reconnects = 0u64;
    while started.elapsed() < window && !evcatch_runtime::signals::shutdown_requested() {
        match rx.recv_timeout(Duration::from_millis(20)) {
            Some(LiveMsg::Events(evs)) => {
                count += evs.len() as u64;
                on += evs.iter().map(|e| e.polarity as u64).sum::<u64>();
                if let (Some(a), Some(b)) = (evs.first(), evs.last()) {
                    first.get_or_insert(a.t_us);
                    last = b.t_us;
                }
            }
            Some(LiveMsg::Lost(why)) => {
                reconnects += 1;
                if !json {
                    eprintln!("info: {why}; reconnecting");
                }
            }
            _ => {}
        }
    }
    let wall = started.elapsed().as_secs_f64();
    let stats = rx.stop();
    let rate = count as f64 / wall.max(1e-9);
    if json {
        let j = serde_json::json!({
            "stream": addr.to_string(),
            "format": "aedat4-network",
            "width": sensor.width, "height": sensor.height,
            "streams": streams.iter().map(|s| serde_json::json!({
                "id": s.id, "type": s.type_id, "name": s.name, "source": s.source,
                "width": s.sensor.map(|z| z.width), "height": s.sensor.map(|z| z.height),
            })).collect::<Vec<_>>(),
            "event_stream": event_stream,
            "seconds": wall, "events": count, "on_events": on,
            "first_t_us": first, "last_t_us": first.map(|_| last),
            "rate_ev_s": rate, "reconnects": reconnects,
            "bytes": stats.bytes, "garbage": stats.garbage,
        });
        println!("{j}");
    } else {
        println!("sensor    {}x{}", sensor.width, sensor.height);
        println!("events    {count} ({on} ON) in {wall:.2} s of wall time");
        match first {
            Some(f) => println!(
                "time      {f} .. {last} µs sensor time ({:.3} s)",
                (last - f) as f64 * 1e-6
            ),
            None => println!("time      no events arrived"),
        }
        println!(
            "rate      {rate:.0} ev/s, {:.1} MB/s on the wire",
            stats.bytes as f64 / wall.max(1e-9) / 1e6
        );
        if reconnects > 0 || stats.garbage > 0 {
            println!(
                "link      {reconnects} losses, {} of them garbage from the server",
                stats.garbage
            );
        }
    }
    Ok(())
}

/// `evcatch convert tcp://… out.aedat4 [--duration S]`: records for `duration` seconds of wall
/// time (or until Ctrl-C), reconnecting as the camera service does; the file holds the
/// sensor's own timestamps. Events of a later connection older than the newest written are
/// dropped and counted (a file must stay in time order).
pub fn record(
    addr: &NetworkAddress,
    output: &Path,
    format: evcatch_camera::formats::Format,
    duration: Option<f64>,
) -> Result<(), CliError> {
    if let Some(d) = duration
        && !(d.is_finite() && d > 0.0 && d <= 30.0 * 86_400.0)
    {
        return Err(CliError::Usage(format!(
            "--duration {d} must be > 0 s (and at most 30 days)"
        )));
    }
    evcatch_runtime::signals::install().map_err(CliError::Other)?;
    let started = Instant::now();
    let deadline = duration.map(|d| started + Duration::from_secs_f64(d));
    let time_left = || {
        deadline.map_or(Duration::from_secs(3600 * 24 * 365), |d| {
            d.saturating_duration_since(Instant::now())
        })
    };
    let rx = LiveReceiver::start(addr.clone(), cli_network());
    let LiveMsg::Connected { sensor, .. } = first_connection(&rx, addr, time_left())? else {
        return Err(CliError::Other(format!("{addr}: no stream header")));
    };
    let (atomic, mut w) = open_writer(output, format, sensor, &[])?;
    // Ctrl-C ends the recording: what arrived until then is written.
    atomic.finish_on_signal();
    let mut filter = SensorFilter::new(sensor);
    let (mut count, mut newest, mut backwards, mut losses) = (0u64, i64::MIN, 0u64, 0u64);
    let write_err = |e: evcatch_camera::formats::FormatError| {
        CliError::Other(format!("{}: {e}", output.display()))
    };
    while !time_left().is_zero() && !evcatch_runtime::signals::shutdown_requested() {
        match rx.recv_timeout(time_left().min(Duration::from_millis(50))) {
            Some(LiveMsg::Events(mut evs)) => {
                filter.apply(&mut evs);
                let before = evs.len();
                evs.retain(|e: &Event| {
                    let keep = e.t_us >= newest;
                    if keep {
                        newest = e.t_us;
                    }
                    keep
                });
                backwards += (before - evs.len()) as u64;
                w.write_events(&evs).map_err(write_err)?;
                count += evs.len() as u64;
            }
            Some(LiveMsg::Lost(why)) => {
                losses += 1;
                eprintln!("convert: {why}; reconnecting");
            }
            Some(LiveMsg::Connected { sensor: s, .. }) if s != sensor => {
                eprintln!(
                    "convert: the reconnected stream declares {}x{}; events outside the file's {}x{} are dropped",
                    s.width, s.height, sensor.width, sensor.height
                );
            }
            _ => {}
        }
    }
    let stats = rx.stop();
    w.finish().map_err(write_err)?;
    atomic.commit()?;
    eprintln!(
        "{count} events written to {} in {:.1} s ({} connections, {losses} losses, {} dropped outside the sensor, {backwards} going back in time)",
        output.display(),
        started.elapsed().as_secs_f64(),
        stats.connections,
        filter.dropped()
    );
    Ok(())
}
