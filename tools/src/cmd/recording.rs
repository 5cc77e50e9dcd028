//! `evcatch info`, `evcatch convert` and `evcatch simulate`: recordings on disk.

use super::CliError;
use crate::output::Output;
use evcatch_camera::config::CameraConfig;
use evcatch_camera::formats::{EventWriter, SensorSize, format_from_extension, writer_for};
use evcatch_camera::source::{Chunk, EventSource, ReplaySource, SimSource, skip_gap};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Data time read per step while streaming a file, µs (bounds memory by the densest 50 ms).
const WINDOW_US: i64 = 50_000;

/// Parses `WIDTHxHEIGHT`.
pub fn parse_sensor(s: &str) -> Result<SensorSize, CliError> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| CliError::Usage(format!("--sensor `{s}` must be WIDTHxHEIGHT")))?;
    let (w, h) = (w.trim().parse::<u16>(), h.trim().parse::<u16>());
    match (w, h) {
        (Ok(w), Ok(h)) if evcatch_runtime::limits::check_sensor(w, h).is_ok() => Ok(SensorSize {
            width: w,
            height: h,
        }),
        _ => Err(CliError::Usage(format!(
            "--sensor `{s}` must be WIDTHxHEIGHT within {}x{}",
            evcatch_runtime::limits::MAX_SENSOR.0,
            evcatch_runtime::limits::MAX_SENSOR.1
        ))),
    }
}

fn source_err(e: evcatch_camera::source::SourceError) -> CliError {
    CliError::Other(e.to_string())
}

/// Options of `evcatch info`.
#[derive(clap::Args)]
pub struct InfoArgs {
    /// The recording.
    file: PathBuf,
    /// One JSON object instead of text.
    #[arg(long)]
    json: bool,
    /// Sensor size for formats without a header (ECD, YARP), e.g. 304x240.
    #[arg(long, value_name = "WxH")]
    sensor: Option<String>,
}

/// Summarises a recording: format, sensor, event count, time range, mean and peak rate.
pub fn info(a: InfoArgs) -> Result<(), CliError> {
    let sensor = a.sensor.as_deref().map(parse_sensor).transpose()?;
    // A header-less format (ECD, YARP) is summarised against the largest sensor we support.
    let (mut src, declared) = match ReplaySource::open(&a.file, sensor) {
        Ok(s) => (s, true),
        Err(evcatch_camera::source::SourceError::Config(_)) => (
            ReplaySource::open(
                &a.file,
                Some(SensorSize {
                    width: 1280,
                    height: 720,
                }),
            )
            .map_err(source_err)?,
            false,
        ),
        Err(e) => return Err(source_err(e)),
    };
    let start = src.start_us().map_err(source_err)?;
    let mut chunk = Chunk::default();
    let (mut count, mut first, mut last) = (0u64, None::<i64>, start);
    let (mut on, mut peak_per_ms) = (0u64, 0usize);
    let mut t = start;
    loop {
        chunk.clear();
        let more = src.fill(t + WINDOW_US, &mut chunk).map_err(source_err)?;
        for e in &chunk.events {
            first.get_or_insert(e.t_us);
            last = e.t_us;
            on += e.polarity as u64;
        }
        // Peak rate over 1 ms windows inside this window.
        let mut i = 0;
        while i < chunk.events.len() {
            let t0 = chunk.events[i].t_us;
            let j = chunk.events[i..].partition_point(|e| e.t_us < t0 + 1_000) + i;
            peak_per_ms = peak_per_ms.max(j - i);
            i = j;
        }
        count += chunk.events.len() as u64;
        t += WINDOW_US;
        if !more {
            break;
        }
        if chunk.events.is_empty() {
            t = skip_gap(&mut src, t, WINDOW_US).map_err(source_err)?;
        }
    }
    let first = first.unwrap_or(start);
    let duration_s = (last - first) as f64 * 1e-6;
    let mean = if duration_s > 0.0 {
        count as f64 / duration_s
    } else {
        0.0
    };
    let s = src.sensor();
    let j = serde_json::json!({
        "file": a.file.display().to_string(),
        "format": src.format().name(),
        "width": s.width, "height": s.height, "sensor_declared": declared,
        "events": count, "on_events": on, "dropped": src.dropped(),
        "first_t_us": first, "last_t_us": last, "duration_s": duration_s,
        "mean_rate_ev_s": mean, "peak_rate_ev_s": peak_per_ms as f64 * 1e3,
        "bytes": src.bytes_read(),
    });
    if a.json {
        println!("{j}");
    } else {
        println!("file      {}", a.file.display());
        println!("format    {}", src.format().name());
        if declared {
            println!("sensor    {}x{}", s.width, s.height);
        } else {
            println!(
                "sensor    not declared by the format (checked against 1280x720; give --sensor WxH)"
            );
        }
        println!(
            "events    {count} ({on} ON), {} dropped (outside the sensor or out of time order)",
            src.dropped()
        );
        println!("time      {first} .. {last} µs ({duration_s:.3} s)");
        println!(
            "rate      mean {:.0} ev/s, peak {:.0} ev/s (1 ms window)",
            mean,
            peak_per_ms as f64 * 1e3
        );
    }
    Ok(())
}

/// The output format of `path`, checked before any work (a usage error, exit 2).
fn output_format(path: &Path) -> Result<evcatch_camera::formats::Format, CliError> {
    use evcatch_camera::formats::Format;
    match format_from_extension(path) {
        Some(f @ (Format::Ecd | Format::Evt2 | Format::Evt3 | Format::YarpAe)) => Ok(f),
        Some(f) => Err(CliError::Usage(format!(
            "{}: writing {} is not supported (use .txt/.ecd, .raw/.evt2 or .evt3)",
            path.display(),
            f.name()
        ))),
        None => Err(CliError::Usage(format!(
            "{}: unknown output extension (use .txt/.ecd, .raw/.evt2 or .evt3)",
            path.display()
        ))),
    }
}

fn open_writer(
    path: &Path,
    sensor: SensorSize,
    inputs: &[&Path],
) -> Result<(Output, Box<dyn EventWriter>), CliError> {
    let format = output_format(path)?;
    let mut out = Output::create(path, inputs)?;
    let w = writer_for(format, out.detached_writer()?, sensor)
        .map_err(|e| CliError::Other(format!("{}: {e}", path.display())))?;
    Ok((out, w))
}

/// Options of `evcatch convert`.
#[derive(clap::Args)]
pub struct ConvertArgs {
    /// Input recording (format detected from content).
    input: PathBuf,
    /// Output recording (format from the extension: .txt/.ecd, .raw/.evt2, .evt3).
    output: PathBuf,
    /// Sensor size for inputs without a header (ECD, YARP), e.g. 304x240.
    #[arg(long, value_name = "WxH")]
    sensor: Option<String>,
}

/// Converts between formats, streaming.
pub fn convert(a: ConvertArgs) -> Result<(), CliError> {
    let sensor = a.sensor.as_deref().map(parse_sensor).transpose()?;
    output_format(&a.output)?;
    crate::output::refuse_inputs(&a.output, &[&a.input])?;
    let mut src = ReplaySource::open(&a.input, sensor).map_err(source_err)?;
    let (atomic, mut w) = open_writer(&a.output, src.sensor(), &[&a.input])?;
    let mut t = src.start_us().map_err(source_err)?;
    let mut chunk = Chunk::default();
    let mut count = 0u64;
    loop {
        chunk.clear();
        let more = src.fill(t + WINDOW_US, &mut chunk).map_err(source_err)?;
        w.write_events(&chunk.events)
            .map_err(|e| CliError::Other(format!("{}: {e}", a.output.display())))?;
        count += chunk.events.len() as u64;
        t += WINDOW_US;
        if !more {
            break;
        }
        if chunk.events.is_empty() {
            t = skip_gap(&mut src, t, WINDOW_US).map_err(source_err)?;
        }
    }
    w.finish()
        .map_err(|e| CliError::Other(format!("{}: {e}", a.output.display())))?;
    atomic.commit()?;
    eprintln!(
        "{count} events written to {} ({} dropped)",
        a.output.display(),
        src.dropped()
    );
    Ok(())
}

/// Options of `evcatch simulate`.
#[derive(clap::Args)]
pub struct SimulateArgs {
    /// Number of throws.
    #[arg(long, default_value_t = 10)]
    throws: u32,
    /// Output recording (.txt/.ecd, .raw/.evt2, .evt3).
    #[arg(long, short)]
    out: PathBuf,
    /// Also write the throws' truth as CSV.
    #[arg(long)]
    truth: Option<PathBuf>,
    /// Also write a calibration session as `pixel_y,robot_z_m` pairs (the lab's protocol: 8
    /// heights × 10 acquisitions, 0.3 px of noise) for `evcatch calibrate`.
    #[arg(long)]
    calibration: Option<PathBuf>,
    /// Seed (overrides `[camera.sim] seed`).
    #[arg(long)]
    seed: Option<u64>,
    /// Deployment config whose `[camera.sim]` to use (default: built-in defaults).
    #[arg(long, short = 'c')]
    config: Option<PathBuf>,
}

/// Header of a truth CSV: the field recordings' columns, plus the ball's height at the
/// crossing (which only a simulation knows).
pub const TRUTH_HEADER: &str =
    "throw,t_start_us,t_cross_us,y_cross_px,x_cross_px,duration_s,speed_mps,z_cross_m";

/// Simulates throws into a recording and its truth.
pub fn simulate(a: SimulateArgs) -> Result<(), CliError> {
    if a.throws == 0 {
        return Err(CliError::Usage("--throws must be at least 1".into()));
    }
    let outputs: Vec<&Path> = [Some(&a.out), a.truth.as_ref(), a.calibration.as_ref()]
        .into_iter()
        .flatten()
        .map(|p| p.as_path())
        .collect();
    crate::output::refuse_same_outputs(&outputs)?;
    let inputs: Vec<&Path> = a.config.iter().map(|p| p.as_path()).collect();
    for o in &outputs {
        crate::output::refuse_inputs(o, &inputs)?;
    }
    output_format(&a.out)?;
    let mut cfg: CameraConfig = match &a.config {
        Some(p) => {
            // The whole file is checked, as `run` would: a bad section elsewhere is an error.
            let file = evcatch_runtime::ConfigFile::load(p)?;
            super::config::check(&file)?;
            file.section("camera")?
        }
        None => CameraConfig::default(),
    };
    cfg.sim.throws = a.throws;
    cfg.frames.enabled = false;
    if let Some(s) = a.seed {
        cfg.sim.seed = s;
    }
    let mut src = SimSource::new(&cfg).map_err(source_err)?;
    let (atomic, mut w) = open_writer(&a.out, src.sensor(), &inputs)?;
    let mut chunk = Chunk::default();
    let mut t = 0;
    let mut reported = 0;
    let started = std::time::Instant::now();
    loop {
        chunk.clear();
        let more = src.fill(t + WINDOW_US, &mut chunk).map_err(source_err)?;
        w.write_events(&chunk.events)
            .map_err(|e| CliError::Other(format!("{}: {e}", a.out.display())))?;
        t += WINDOW_US;
        let done = src.records().len();
        if done > reported {
            reported = done;
            eprintln!(
                "simulate: throw {done}/{} ({:.1} s simulated)",
                a.throws,
                t as f64 * 1e-6
            );
        }
        if !more {
            break;
        }
    }
    w.finish()
        .map_err(|e| CliError::Other(format!("{}: {e}", a.out.display())))?;
    if let Some(path) = &a.truth {
        let mut out = Output::create(path, &inputs)?;
        let io = |e: std::io::Error| CliError::Other(format!("{}: {e}", path.display()));
        writeln!(out, "{TRUTH_HEADER}").map_err(io)?;
        for r in src.records() {
            writeln!(
                out,
                "{},{},{},{:.3},{:.1},{:.4},{:.3},{:.4}",
                r.throw,
                r.t_start_us,
                r.t_cross_us,
                r.y_cross_px,
                r.x_cross_px,
                r.duration_s,
                r.speed_mps,
                r.z_cross_m
            )
            .map_err(io)?;
        }
        out.commit()?;
    }
    if let Some(path) = &a.calibration {
        let cam = evcatch_camera::sim::camera_model::Camera::new(cfg.sim.lens);
        let pairs = evcatch_camera::sim::calibration_pairs::calibration_pairs(
            &cam,
            cfg.sim.interception_x_px,
            &evcatch_camera::sim::calibration_pairs::lab_heights(),
            10,
            0.3,
            cfg.sim.seed,
        );
        let mut text = String::from("pixel_y,robot_z_m\n");
        for p in pairs {
            text.push_str(&format!("{:.3},{:.4}\n", p.pixel_y, p.robot_z_m));
        }
        crate::output::write_file(path, text.as_bytes(), &inputs)?;
    }
    atomic.commit()?;
    let wall = started.elapsed().as_secs_f64();
    eprintln!(
        "simulate: {} throws, {:.1} s of data in {:.2} s ({:.0}× real time) → {}",
        a.throws,
        t as f64 * 1e-6,
        wall,
        t as f64 * 1e-6 / wall.max(1e-9),
        a.out.display()
    );
    Ok(())
}
