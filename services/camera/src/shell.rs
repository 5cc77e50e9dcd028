//! The camera's process shell: a source paced in data time, published as event batches (and
//! truth and frames in simulation).

use crate::config::{CameraConfig, Source};
use crate::formats::SensorFilter;
use crate::live::{LiveBatcher, LiveInput, LiveMsg, LiveReceiver};
use crate::source::{Chunk, open_source, skip_gap, skip_long_gap};
use evcatch_runtime::{ServiceContext, ServiceError, ServiceShell, monotonic_ns};
use ipc_schema::channels::{Frames, TruthCh};
use ipc_schema::{
    EventBatchHeader, FRAME_MAX_BYTES, FRAME_MAX_HEIGHT, FRAME_MAX_WIDTH, ServiceKind, Stamp,
};
use std::time::{Duration, Instant};

/// Longest the camera publishes batches that are due before it lets its loop run (heartbeat,
/// shutdown): well inside the shortest heartbeat deadline a config may set (three periods).
const BUSY_YIELD: Duration = Duration::from_millis(20);

/// Most events in one shared-memory sample; a denser batch is split.
pub const MAX_EVENTS_PER_SAMPLE: usize = 1 << 16;

/// `evcatch-camera` / `evcatch service camera`.
#[derive(Debug)]
pub struct CameraShell;

/// Longest a first camera waits for its first events subscriber before its clock starts.
const SUBSCRIBER_WAIT: Duration = Duration::from_secs(5);

impl ServiceShell for CameraShell {
    const KIND: ServiceKind = ServiceKind::Camera;
    type Config = CameraConfig;

    fn run(ctx: &mut ServiceContext, mut config: CameraConfig) -> Result<(), ServiceError> {
        match &config.source {
            Source::Network(addr) => {
                return run_live(ctx, LiveInput::Network(addr.clone()), &config);
            }
            Source::Usb(selector) => {
                return run_live(ctx, LiveInput::Usb(selector.clone()), &config);
            }
            Source::Sim | Source::Replay => {}
        }
        // A restarted camera (generation > 0) must not send time backwards or repeat throw
        // numbers: its data time starts at CLOCK_MONOTONIC (µs), past anything an earlier
        // generation running at real time can have reached, its throw ids are offset by
        // generation << 16, and a simulation draws new throws.
        let generation = ctx.generation;
        let base_us = if generation > 0 {
            (monotonic_ns() / 1000) as i64
        } else {
            0
        };
        let throw_base = (generation & 0xFFFF) << 16;
        config.sim.seed = config.sim.seed.wrapping_add(generation as u64);
        let setup: evcatch_geometry::SetupConfig = ctx.file.section("setup")?;
        // Like every path in the file, relative to its folder (a service under systemd runs
        // in `/`, not where the file is).
        config.replay.file = config.replay.file.map(|p| ctx.file.resolve(&p));
        // A recording that cannot be opened is the config's fault (exit 2).
        // A simulated throw distribution that admits no throw is the config's fault too: it
        // fails the same way however often it is restarted.
        let config_path = ctx.file.path().to_owned();
        let source_error = move |e: crate::source::SourceError| -> ServiceError {
            match e {
                crate::source::SourceError::Sim(crate::sim::simulator::SimError::NoThrow(_)) => {
                    evcatch_runtime::ConfigError::Value {
                        path: config_path.clone(),
                        section: "camera".into(),
                        key: "sim.distribution".into(),
                        message: e.to_string(),
                    }
                    .into()
                }
                _ => ServiceError::Runtime(e.to_string()),
            }
        };
        let mut source = open_source(&config, &setup).map_err(|e| match e {
            crate::source::SourceError::Sim(_) => source_error(e),
            _ => ctx
                .file
                .value_error("camera", "replay.file", e.to_string())
                .into(),
        })?;
        let sensor = source.sensor();
        if config.frames.enabled
            && (sensor.width as usize > FRAME_MAX_WIDTH
                || sensor.height as usize > FRAME_MAX_HEIGHT)
        {
            return Err(ServiceError::Runtime(format!(
                "frames of {}×{} exceed the frame channel's {FRAME_MAX_WIDTH}×{FRAME_MAX_HEIGHT}",
                sensor.width, sensor.height
            )));
        }
        let mut events = ctx.ipc.events_outbox()?;
        let mut truth = ctx.ipc.outbox::<TruthCh>()?;
        let mut frames = ctx.ipc.outbox::<Frames>()?;
        let t0 = source
            .start_us()
            .map_err(|e| ServiceError::Runtime(e.to_string()))?;
        // The first generation's clock starts when the first events subscriber (the tracker)
        // is there, or after SUBSCRIBER_WAIT: started side by side, the camera would otherwise
        // replay the first few hundred ms of a recording to nobody. A restarted camera's
        // subscribers are already there.
        let mut wall0: Option<Instant> = None;
        let wait_until = Instant::now() + SUBSCRIBER_WAIT;
        // A subscriber is counted as soon as its port exists, which can be a moment before the
        // publisher can reach its queue: the clock starts one tick after it is first seen,
        // with the connections updated, so the first batch is not sent to nobody.
        let mut subscriber_seen = false;
        let batch_us = config.batch_us;
        let mut next_end = t0 + batch_us;
        let mut sequence = 0u64;
        let mut frame_sequence = 0u64;
        let mut chunk = Chunk::default();
        let mut live = true;
        let mut skipped_us = 0i64;
        tracing::info!(?config.source, width = sensor.width, height = sensor.height, speed = config.speed, "camera source open");
        ctx.run_timed(|counters| {
            if !live {
                return Ok(None);
            }
            let wall0 = match wall0 {
                Some(w) => w,
                None if generation == 0 && !subscriber_seen && Instant::now() < wait_until => {
                    if events.subscriber_count() > 0 {
                        subscriber_seen = true;
                        events.update_connections()?;
                    }
                    return Ok(Some(Instant::now() + Duration::from_millis(2)));
                }
                None => *wall0.insert(Instant::now()),
            };
            // Data time the wall clock has reached (speed 0: everything, one batch per call).
            let due = |end: i64, skipped: i64| -> Option<Instant> {
                (config.speed > 0.0).then(|| {
                    let data_s = (end - t0 - skipped) as f64 * 1e-6;
                    wall0 + Duration::from_secs_f64(data_s / config.speed)
                })
            };
            let mut batches = 0;
            let busy_since = Instant::now();
            while due(next_end, skipped_us).is_none_or(|d| d <= Instant::now()) {
                chunk.clear();
                live = source.fill(next_end, &mut chunk).map_err(&source_error)?;
                if base_us != 0 {
                    chunk.events.iter_mut().for_each(|e| e.t_us += base_us);
                }
                let header = EventBatchHeader {
                    stamp: Stamp {
                        data_time_us: next_end + base_us,
                        publish_time_ns: 0,
                    },
                    sequence,
                    first_time_us: next_end - batch_us + base_us,
                    last_time_us: next_end + base_us,
                    dropped: source.dropped(),
                    width: sensor.width,
                    height: sensor.height,
                    count: 0,
                };
                for part in chunk
                    .events
                    .chunks(MAX_EVENTS_PER_SAMPLE)
                    .chain(chunk.events.is_empty().then_some(&[][..]))
                {
                    events.publish_batch(EventBatchHeader { sequence, ..header }, part)?;
                    sequence += 1;
                    counters.published += 1;
                }
                for t in &chunk.truth {
                    let mut t = *t;
                    t.stamp.data_time_us += base_us;
                    t.crossing_time_us += base_us;
                    t.throw_id |= throw_base;
                    truth.publish(t)?;
                    counters.published += 1;
                }
                for f in &chunk.frames {
                    frames.publish_in_place(|out| {
                        out.stamp.data_time_us =
                            (f.exposure_start_us + f.exposure_end_us) / 2 + base_us;
                        out.sequence = frame_sequence;
                        out.exposure_start_us = f.exposure_start_us + base_us;
                        out.exposure_end_us = f.exposure_end_us + base_us;
                        out.width = f.width;
                        out.height = f.height;
                        out.channels = f.channels;
                        let n = f.data.len().min(FRAME_MAX_BYTES);
                        out.data[..n].copy_from_slice(&f.data[..n]);
                    })?;
                    frame_sequence += 1;
                    counters.published += 1;
                }
                counters.dropped = source.dropped();
                next_end += batch_us;
                if chunk.events.is_empty() {
                    // A time jump in a recording is a gap, skipped in one step: the next
                    // batch carries the later time (the subscribers' timeouts run on batch
                    // times, and a flood of empty batches would only push real ones out of
                    // slow readers' queues). As fast as possible, every gap; paced by the
                    // wall clock, a gap longer than any lost-ball timeout, keeping a short
                    // real pause (`skip_long_gap`).
                    let from = next_end - batch_us;
                    let to = if config.speed == 0.0 {
                        skip_gap(source.as_mut(), from, batch_us)
                    } else {
                        skip_long_gap(source.as_mut(), from, batch_us)
                    }
                    .map_err(|e| ServiceError::Runtime(e.to_string()))?;
                    if to > from {
                        tracing::warn!(
                            from_us = from,
                            to_us = to,
                            "time jump in the recording skipped"
                        );
                        skipped_us += to - from;
                        next_end = to + batch_us;
                    }
                }
                batches += 1;
                if !live {
                    tracing::info!(
                        batches = sequence,
                        "source ended; camera idle until stopped"
                    );
                    return Ok(None);
                }
                // As fast as possible, or behind a speed the source cannot keep up with
                // (a simulator asked for 1000× real time): yield to the heartbeat and the
                // shutdown now and then, or the supervisor kills the camera as hung.
                if (config.speed == 0.0 && batches >= 64) || busy_since.elapsed() >= BUSY_YIELD {
                    return Ok(Some(Instant::now()));
                }
            }
            Ok(due(next_end, skipped_us))
        })
    }
}

/// The camera on a live AEDAT 4.0 stream: events are published as their packets arrive, in
/// the sensor's time base (a restarted camera service needs no offset: the sensor clock goes
/// on). The server going away is logged and counted by the receiver, which reconnects; the
/// service keeps running and publishes nothing meanwhile.
fn run_live(
    ctx: &mut ServiceContext,
    addr: LiveInput,
    config: &CameraConfig,
) -> Result<(), ServiceError> {
    let mut events = ctx.ipc.events_outbox()?;
    let rx = LiveReceiver::start_input(addr.clone(), config.network);
    let mut batcher = LiveBatcher::new(config.batch_us);
    let mut filter: Option<SensorFilter> = None;
    let mut dropped_before = 0u64;
    let mut sensor = crate::formats::SensorSize {
        width: 0,
        height: 0,
    };
    let mut sequence = 0u64;
    tracing::info!(source = %addr, "camera source: live");
    ctx.run_timed(|counters| {
        // Block briefly for the next packet (the loop's heartbeat runs between calls), then take
        // whatever else is waiting, up to a bound so shutdown stays prompt under load.
        let mut msg = rx.recv_timeout(Duration::from_millis(5));
        let mut handled = 0;
        while let Some(m) = msg.take() {
            match m {
                LiveMsg::Connected { sensor: s, .. } => {
                    if s != sensor {
                        tracing::info!(width = s.width, height = s.height, "live sensor");
                    }
                    // A new connection may declare another sensor; earlier drops stay counted.
                    dropped_before += filter.as_ref().map_or(0, SensorFilter::dropped);
                    filter = Some(SensorFilter::new(s));
                    sensor = s;
                }
                LiveMsg::Events(mut evs) => {
                    if let Some(f) = filter.as_mut() {
                        f.apply(&mut evs);
                    }
                    let dropped = dropped_before
                        + batcher.dropped()
                        + filter.as_ref().map_or(0, SensorFilter::dropped);
                    batcher.push(&mut evs, |b, part| -> Result<(), ServiceError> {
                        for chunk in part.chunks(MAX_EVENTS_PER_SAMPLE) {
                            let header = EventBatchHeader {
                                stamp: Stamp {
                                    data_time_us: b.last_time_us,
                                    publish_time_ns: 0,
                                },
                                sequence,
                                first_time_us: b.first_time_us,
                                last_time_us: b.last_time_us,
                                dropped,
                                width: sensor.width,
                                height: sensor.height,
                                count: 0,
                            };
                            events.publish_batch(header, chunk)?;
                            sequence += 1;
                            counters.published += 1;
                        }
                        Ok(())
                    })?;
                    counters.dropped = dropped;
                }
                LiveMsg::Lost(_) => {
                    // Logged by the receiver; counted as a lost connection in its stats.
                }
            }
            handled += 1;
            if handled < 256 {
                msg = rx.try_recv();
            }
        }
        Ok(Some(Instant::now()))
    })?;
    let stats = rx.stop();
    tracing::info!(
        connections = stats.connections,
        lost = stats.lost,
        garbage = stats.garbage,
        connect_failures = stats.connect_failures,
        events = stats.events,
        "live stream closed"
    );
    Ok(())
}
