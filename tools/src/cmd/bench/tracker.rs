//! Tracker throughput on a field recording (or simulated throws) and the processing latency
//! of one event batch — the events → track-sample latency inside the service.

use super::report::{Row, Section};
use super::stats::{Summary, summarize};
use crate::cmd::CliError;
use evcatch_camera::CameraConfig;
use evcatch_camera::source::{Chunk, EventSource, ReplaySource, SimSource};
use evcatch_runtime::monotonic_ns;
use evcatch_tracker::{TrackerConfig, TrackerCore};
use ipc_schema::Event;
use std::path::PathBuf;

/// Options of `evcatch bench tracker`.
#[derive(clap::Args)]
pub struct TrackerArgs {
    /// Recording to track (default: the first field recording, else 30 simulated throws).
    #[arg(long, default_value = "../shared/field/recordings/field-00.aedat4")]
    recording: PathBuf,
    /// Passes over the recording (the best is reported).
    #[arg(long, default_value_t = 3)]
    passes: usize,
}

impl TrackerArgs {
    /// The settings of `bench all`: the first recording of `field`, two passes (the best of
    /// two is as stable as the best of three on this short recording, and a pass costs a
    /// few hundred milliseconds on a loaded machine).
    pub(super) fn quick(field: &std::path::Path) -> Self {
        TrackerArgs {
            recording: field.join("field-00.aedat4"),
            passes: 2,
        }
    }
}

/// A recording's name, its events in batches, and the sensor size.
type Loaded = (String, Vec<Vec<Event>>, u16, u16);

/// Loads every event of the recording as 1 ms batches; without the recording, 30 simulated
/// throws (noted in `notes`) so the throughput is still measured on camera-like data.
fn load(a: &TrackerArgs, notes: &mut Vec<String>) -> Result<Loaded, CliError> {
    let mut src: Box<dyn EventSource> = if a.recording.exists() {
        Box::new(
            // The source's errors name the recording.
            ReplaySource::open(&a.recording, None).map_err(|e| CliError::Other(e.to_string()))?,
        )
    } else {
        let mut cfg = CameraConfig::default();
        cfg.sim.throws = 30;
        notes.push(format!(
            "bench tracker: {} not found; using 30 simulated throws",
            a.recording.display()
        ));
        Box::new(
            SimSource::new(&cfg, &evcatch_geometry::SetupConfig::default())
                .map_err(|e| CliError::Other(e.to_string()))?,
        )
    };
    let s = src.sensor();
    let mut t = src.start_us().map_err(|e| CliError::Other(e.to_string()))?;
    let mut batches = vec![];
    let mut chunk = Chunk::default();
    loop {
        chunk.clear();
        t += 1_000;
        let more = src
            .fill(t, &mut chunk)
            .map_err(|e| CliError::Other(e.to_string()))?;
        batches.push(chunk.events.clone());
        if !more {
            break;
        }
    }
    let name = if a.recording.exists() {
        a.recording.display().to_string()
    } else {
        "30 simulated throws".into()
    };
    Ok((name, batches, s.width, s.height))
}

/// What one run measured.
struct Outcome {
    /// What was tracked (the recording's path or "30 simulated throws").
    name: String,
    /// Events tracked per pass.
    events: usize,
    /// Track samples of the last pass.
    samples: usize,
    /// Best throughput over the passes, Mev/s.
    best: f64,
    /// Per-batch latency of the best pass, ns.
    latency: Summary,
    /// Notes for the report (the recording was missing).
    notes: Vec<String>,
}

/// The throughput target on one core, Mev/s.
const TARGET_MEVS: f64 = 20.0;

fn measure(a: &TrackerArgs) -> Result<Outcome, CliError> {
    let mut notes = vec![];
    let (name, batches, w, h) = load(a, &mut notes)?;
    let n: usize = batches.iter().map(Vec::len).sum();
    let cfg = TrackerConfig::default();
    let (mut best, mut lat) = (0.0f64, vec![]);
    let mut samples = 0usize;
    for _ in 0..a.passes.max(1) {
        let mut core =
            TrackerCore::new(&cfg, evcatch_geometry::SetupConfig::default().line(), w, h);
        let mut per_batch = Vec::with_capacity(batches.len());
        samples = 0;
        let start = monotonic_ns();
        for b in &batches {
            let t0 = monotonic_ns();
            core.push_events(b, &mut |_| samples += 1);
            if !b.is_empty() {
                per_batch.push((monotonic_ns() - t0) as f64);
            }
        }
        let rate = n as f64 / ((monotonic_ns() - start) as f64 * 1e-9) / 1e6;
        if rate > best {
            best = rate;
            lat = per_batch;
        }
    }
    Ok(Outcome {
        name,
        events: n,
        samples,
        best,
        latency: summarize(&mut lat),
        notes,
    })
}

/// Measures with `a` and returns the rows of the combined report.
pub(super) fn collect(a: &TrackerArgs) -> Result<Section, CliError> {
    let o = measure(a)?;
    let on = o.name.rsplit('/').next().unwrap_or(&o.name).to_string();
    let rows = vec![
        Row::new(
            "Tracker",
            format!(
                "throughput on {on} ({:.1} Mev), one core",
                o.events as f64 / 1e6
            ),
            o.best,
            "Mev/s",
        )
        .ratio(o.best / TARGET_MEVS)
        .target(format!("≥ {TARGET_MEVS} Mev/s"), o.best >= TARGET_MEVS),
        Row::new(
            "Tracker",
            "1 ms event batch → its track samples: p50",
            o.latency.p50_ns / 1e3,
            "µs",
        ),
        Row::new(
            "Tracker",
            "1 ms event batch → its track samples: p99",
            o.latency.p99_ns / 1e3,
            "µs",
        ),
    ];
    Ok(Section {
        rows,
        skipped: o.notes,
    })
}

/// Runs the benchmark and prints it.
pub fn run(a: TrackerArgs) -> Result<(), CliError> {
    crate::cmd::in_range("--passes", a.passes, 1..=1_000)?;
    let o = measure(&a)?;
    for n in &o.notes {
        eprintln!("{n}");
    }
    let (name, samples, best, l) = (&o.name, o.samples, o.best, o.latency);
    println!(
        "tracker on {name}: {:.1} Mev, {samples} track samples",
        o.events as f64 / 1e6
    );
    println!(
        "throughput  {best:.1} Mev/s on one core   target 20 Mev/s   ratio {:.2}",
        best / TARGET_MEVS
    );
    println!(
        "latency     1 ms batch → its track samples: p50 {:.2} µs, p99 {:.2} µs (batches with events)",
        l.p50_ns / 1e3,
        l.p99_ns / 1e3
    );
    Ok(())
}
