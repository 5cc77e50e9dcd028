//! `evcatch track`: runs the tracker core on a recording, as the live service would.

use super::CliError;
use evcatch_camera::formats::SensorSize;
use evcatch_camera::source::{Chunk, EventSource, ReplaySource};
use evcatch_tracker::TrackerConfig;
use evcatch_tracker::TrackerCore;
use evcatch_tracker::config::SamplingName;
use evcatch_tracker::eval::{evaluate, parse_reference};
use ipc_schema::Sampling;
use std::io::Write;
use std::path::PathBuf;

/// Options of `evcatch track`.
#[derive(clap::Args)]
pub struct TrackArgs {
    /// The recording.
    recording: PathBuf,
    /// events (Δ px), events33hz, events10hz or full (default: `[tracker] sampling`).
    #[arg(long)]
    sampling: Option<String>,
    /// Write the CSV here instead of standard output.
    #[arg(long, short)]
    out: Option<PathBuf>,
    /// Deployment config whose `[tracker]` to use (default: the checkout's deploy/evcatch.toml, else built-in defaults).
    #[arg(long, short = 'c')]
    config: Option<PathBuf>,
    /// Sensor size for formats without a header (ECD, YARP), e.g. 304x240.
    #[arg(long, value_name = "WxH")]
    sensor: Option<String>,
    /// A reference track CSV (`throw,t_us,x_px,y_px`): print detection and RMSE as JSON.
    #[arg(long)]
    reference: Option<PathBuf>,
}

/// Tracks a recording and writes `trajectory,t_us,x_px,y_px`.
pub fn run(a: TrackArgs) -> Result<(), CliError> {
    let inputs: Vec<&std::path::Path> =
        [Some(&a.recording), a.config.as_ref(), a.reference.as_ref()]
            .into_iter()
            .flatten()
            .map(|p| p.as_path())
            .collect();
    if let Some(out) = &a.out {
        crate::output::refuse_inputs(out, &inputs)?;
    }
    let file = super::load_config(a.config.clone())?;
    let mut cfg: TrackerConfig = file.section("tracker")?;
    let line = file
        .section::<evcatch_geometry::SetupConfig>("setup")?
        .line();
    if let Some(s) = &a.sampling {
        let mode = SamplingName::try_from(s.clone()).map_err(CliError::Usage)?;
        if matches!(mode.0, Sampling::Frames30Hz | Sampling::Frames60Hz) {
            return Err(CliError::Usage(
                "frame samplings need frames; recordings hold events".into(),
            ));
        }
        cfg.sampling = mode;
    }
    let sensor = match &a.sensor {
        Some(s) => Some(super::recording::parse_sensor(s)?),
        None => None,
    };
    let reference = match &a.reference {
        Some(p) => Some(
            parse_reference(
                &evcatch_runtime::input::read_to_string(p, evcatch_runtime::input::MAX_DATA_BYTES)
                    .map_err(|e| CliError::Other(format!("{}: {e}", p.display())))?,
            )
            .map_err(|e| CliError::Other(format!("{}: {e}", p.display())))?,
        ),
        None => None,
    };
    let mut src =
        ReplaySource::open(&a.recording, sensor).map_err(|e| CliError::Other(e.to_string()))?;
    let SensorSize { width, height } = src.sensor();
    let mut core = TrackerCore::new(&cfg, line, width, height);
    let mut points = vec![];
    let mut chunk = Chunk::default();
    let mut t = src.start_us().map_err(|e| CliError::Other(e.to_string()))?;
    let mut quiet_since = t;
    let mut delivered = 0u64;
    loop {
        chunk.clear();
        t += 10_000;
        let more = src
            .fill(t, &mut chunk)
            .map_err(|e| CliError::Other(e.to_string()))?;
        delivered += chunk.events.len() as u64;
        core.push_events(&chunk.events, &mut |p| points.push(p));
        core.advance(t, &mut |p| points.push(p));
        if !more {
            break;
        }
        if !chunk.events.is_empty() {
            quiet_since = t;
        } else {
            // A time jump is a gap: skipped once the tracker has let go of the last ball.
            t = evcatch_camera::source::skip_settled_gap(&mut src, t, 10_000, quiet_since)
                .map_err(|e| CliError::Other(e.to_string()))?;
        }
    }
    // A `--sensor` too small for an ECD or YARP file drops its events; without a word the
    // CSV would just come out empty. (The report counts the source's own drops too.)
    let skipped: u64 = src.report().skipped.iter().map(|(_, n)| n).sum();
    if delivered == 0 && skipped > 0 {
        return Err(CliError::Other(format!(
            "{}: all {} events were dropped (outside the {width}x{height} sensor or out of time \
             order): check --sensor",
            a.recording.display(),
            skipped
        )));
    }
    for (what, n) in src.report().skipped {
        eprintln!("track: skipped {n} {what}");
    }
    let mut text = String::from("trajectory,t_us,x_px,y_px\n");
    for p in &points {
        text.push_str(&format!(
            "{},{},{:.3},{:.3}\n",
            p.trajectory, p.t_us, p.x, p.y
        ));
    }
    match &a.out {
        Some(path) => crate::output::write_file(path, text.as_bytes(), &inputs)?,
        None => std::io::stdout()
            .write_all(text.as_bytes())
            .map_err(|e| CliError::Other(e.to_string()))?,
    }
    if let Some(refs) = reference {
        let e = evaluate(&points, &refs);
        eprintln!(
            "{}",
            serde_json::json!({
                "recording": a.recording.display().to_string(), "sampling": cfg.sampling.0.as_str(),
                "throws": e.throws, "detected_once": e.detected_once, "missed": e.missed, "split": e.split,
                "spurious": e.spurious, "rmse_px": e.rmse_px, "samples": e.samples,
            })
        );
    }
    Ok(())
}
