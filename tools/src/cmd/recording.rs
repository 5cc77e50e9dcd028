//! `evcatch info`, `evcatch convert` and `evcatch simulate`: recordings on disk.

use super::CliError;
use crate::output::Output;
use evcatch_camera::config::CameraConfig;
use evcatch_camera::config::NetworkAddress;
use evcatch_camera::formats::yarp::YarpChannel;
use evcatch_camera::formats::{
    EventWriter, ReaderOptions, SensorSize, format_from_extension, writer_for,
};
use evcatch_camera::source::{
    Chunk, EventSource, ReplayOptions, ReplaySource, SimSource, skip_gap,
};
use evcatch_geometry::{Direction, SetupConfig};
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
    use evcatch_camera::source::SourceError as E;
    match e {
        // A sensor or channel that conflicts with the file: the command line is wrong.
        E::Config(_) | E::NoSensor(_) => CliError::Usage(e.to_string()),
        e => CliError::Other(e.to_string()),
    }
}

/// A live stream address (`tcp://HOST:PORT`, `unix:PATH`) given where a file may be, or
/// `None` for a file path.
pub fn live_address(p: &Path) -> Result<Option<NetworkAddress>, CliError> {
    match p.to_str().and_then(NetworkAddress::parse) {
        None => Ok(None),
        Some(r) => r.map(Some).map_err(CliError::Usage),
    }
}

fn parse_channel(s: Option<&str>) -> Result<Option<YarpChannel>, CliError> {
    s.map(|c| {
        c.parse::<YarpChannel>()
            .map_err(|e| CliError::Usage(format!("--channel: {e}")))
    })
    .transpose()
}

/// Options of `evcatch info`.
#[derive(clap::Args)]
pub struct InfoArgs {
    /// The recording, or a live stream: tcp://HOST:PORT or unix:PATH.
    file: PathBuf,
    /// One JSON object instead of text.
    #[arg(long)]
    json: bool,
    /// Sensor size for formats without a header (ECD, YARP), e.g. 304x240.
    #[arg(long, value_name = "WxH")]
    sensor: Option<String>,
    /// The camera of a stereo YARP log: left, right or both (default: the one present, the
    /// left when it holds both).
    #[arg(long, value_name = "left|right|both")]
    channel: Option<String>,
    /// A live stream: how long to measure its rate, seconds.
    #[arg(long, default_value_t = 3.0, value_name = "S")]
    seconds: f64,
}

/// Summarises a recording: format, sensor, event count, time range, mean and peak rate, what
/// was skipped and why; or a live stream's description and rate over a few seconds.
pub fn info(a: InfoArgs) -> Result<(), CliError> {
    if let Some(addr) = live_address(&a.file)? {
        return super::live::info(&addr, a.seconds, a.json);
    }
    let sensor = a.sensor.as_deref().map(parse_sensor).transpose()?;
    let reader = ReaderOptions {
        channel: parse_channel(a.channel.as_deref())?,
    };
    // A header-less format (ECD, YARP) is summarised against the largest sensor we support.
    let (mut src, declared) =
        match ReplaySource::open_with(&a.file, &ReplayOptions { sensor, reader }) {
            Ok(s) => (s, true),
            Err(evcatch_camera::source::SourceError::NoSensor(_)) => (
                ReplaySource::open_with(
                    &a.file,
                    &ReplayOptions {
                        sensor: Some(SensorSize {
                            width: 1280,
                            height: 720,
                        }),
                        reader,
                    },
                )
                .map_err(source_err)?,
                false,
            ),
            Err(e) => return Err(source_err(e)),
        };
    src.set_empty_is_error(false);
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
    let report = src.report();
    let j = serde_json::json!({
        "file": a.file.display().to_string(),
        "format": src.format().name(),
        "width": s.width, "height": s.height, "sensor_declared": declared,
        "events": count, "on_events": on, "dropped": src.dropped(),
        "first_t_us": first, "last_t_us": last, "duration_s": duration_s,
        "mean_rate_ev_s": mean, "peak_rate_ev_s": peak_per_ms as f64 * 1e3,
        "bytes": src.bytes_read(),
        "channels": report.channels.iter().map(|(k, v)| ((*k).to_string(), serde_json::json!(v))).collect::<serde_json::Map<_, _>>(),
        "skipped": report.skipped.iter().map(|(k, v)| serde_json::json!({"what": k, "count": v})).collect::<Vec<_>>(),
        "notes": src.notes(),
        "empty_because": report.empty_because,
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
        if !report.channels.is_empty() {
            let list: Vec<String> = report
                .channels
                .iter()
                .map(|(k, v)| format!("{k} {v}"))
                .collect();
            println!("channels  {} (DVS events per camera)", list.join(", "));
        }
        for (i, (what, n)) in report.skipped.iter().enumerate() {
            let label = if i == 0 { "skipped" } else { "" };
            println!("{label:<9} {n} {what}");
        }
        for n in src.notes() {
            println!("note      {n}");
        }
        if let Some(why) = &report.empty_because {
            println!("empty     {why}");
        }
    }
    Ok(())
}

/// The output format of `path`, checked before any work (a usage error, exit 2).
/// The names `--format` takes.
pub(super) const FORMAT_NAMES: [&str; 5] = ["aedat4", "evt2", "evt3", "ecd", "yarp"];

/// The format to write `path` in: `named` (`--format`) when given — a device, a pipe or `-`
/// has no extension to go by — else the extension's.
pub(super) fn output_format(
    path: &Path,
    named: Option<&str>,
) -> Result<evcatch_camera::formats::Format, CliError> {
    if path.to_str().and_then(NetworkAddress::parse).is_some() {
        return Err(CliError::Usage(format!(
            "{}: a live stream can be read, not written",
            path.display()
        )));
    }
    if let Some(n) = named {
        return evcatch_camera::formats::Format::from_name(n)
            .ok_or_else(|| CliError::Usage(format!("unknown --format {n:?}")));
    }
    // Every format the readers know has a writer.
    format_from_extension(path).ok_or_else(|| {
        CliError::Usage(format!(
            "{}: unknown output extension (use .aedat4, .txt/.ecd, .raw/.evt2, .evt3 or .log, or --format)",
            path.display()
        ))
    })
}

pub(super) fn open_writer(
    path: &Path,
    format: evcatch_camera::formats::Format,
    sensor: SensorSize,
    inputs: &[&Path],
) -> Result<(Output, Box<dyn EventWriter>), CliError> {
    let mut out = Output::create(path, inputs)?;
    let w = writer_for(format, out.detached_writer()?, sensor)
        .map_err(|e| CliError::Other(format!("{}: {e}", path.display())))?;
    Ok((out, w))
}

/// Options of `evcatch convert`.
#[derive(clap::Args)]
pub struct ConvertArgs {
    /// Input recording (format detected from content), or a live stream: tcp://HOST:PORT or
    /// unix:PATH.
    input: PathBuf,
    /// Output recording (format from the extension: .aedat4, .txt/.ecd, .raw/.evt2, .evt3,
    /// .log; or `--format`), a device, a pipe, or `-` for stdout.
    output: PathBuf,
    /// Output format, whatever the output's name (required for `-`, devices and pipes).
    #[arg(long, value_parser = FORMAT_NAMES)]
    format: Option<String>,
    /// Sensor size for inputs without a header (ECD, YARP), e.g. 304x240.
    #[arg(long, value_name = "WxH")]
    sensor: Option<String>,
    /// The camera of a stereo YARP log: left, right or both (default: the one present, the
    /// left when it holds both).
    #[arg(long, value_name = "left|right|both")]
    channel: Option<String>,
    /// A live stream: seconds of wall-clock time to record (default: until Ctrl-C).
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
}

/// Converts between formats, streaming; records a live stream.
pub fn convert(a: ConvertArgs) -> Result<(), CliError> {
    if let Some(addr) = live_address(&a.input)? {
        if a.sensor.is_some() || a.channel.is_some() {
            return Err(CliError::Usage(
                "--sensor and --channel apply to recordings; a live stream declares its sensor"
                    .into(),
            ));
        }
        let format = output_format(&a.output, a.format.as_deref())?;
        return super::live::record(&addr, &a.output, format, a.duration);
    }
    if a.duration.is_some() {
        return Err(CliError::Usage(
            "--duration applies to live streams (tcp://HOST:PORT, unix:PATH)".into(),
        ));
    }
    let sensor = a.sensor.as_deref().map(parse_sensor).transpose()?;
    let format = output_format(&a.output, a.format.as_deref())?;
    crate::output::refuse_inputs(&a.output, &[&a.input])?;
    let reader = ReaderOptions {
        channel: parse_channel(a.channel.as_deref())?,
    };
    let mut src =
        ReplaySource::open_with(&a.input, &ReplayOptions { sensor, reader }).map_err(source_err)?;
    for n in src.notes() {
        eprintln!("convert: {n}");
    }
    let (atomic, mut w) = open_writer(&a.output, format, src.sensor(), &[&a.input])?;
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
    for (what, n) in src.report().skipped {
        eprintln!("convert: skipped {n} {what}");
    }
    eprintln!(
        "{count} events written to {} ({} dropped)",
        a.output.display(),
        src.dropped()
    );
    Ok(())
}

/// Options of `evcatch simulate`.
#[derive(clap::Args)]
// A roll of −10° or a column given as −… must parse as a number, not as a flag.
#[command(allow_negative_numbers = true)]
pub struct SimulateArgs {
    /// Number of throws.
    #[arg(long, default_value_t = 10)]
    throws: u32,
    /// Output recording (format from the extension: .aedat4, .txt/.ecd, .raw/.evt2, .evt3, .log).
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
    /// Deployment config whose `[camera.sim]` and `[setup]` to use (default: the checkout's
    /// deploy/evcatch.toml, else built-in defaults).
    #[arg(long, short = 'c')]
    config: Option<PathBuf>,
    /// The lab to render (overrides `[setup]`): which way the ball travels.
    #[arg(long, value_parser = ["left-to-right", "right-to-left"])]
    direction: Option<String>,
    /// The lab's interception column, px.
    #[arg(long)]
    interception_x: Option<f64>,
    /// Row of the table surface, px.
    #[arg(long)]
    table_row: Option<f64>,
    /// Image scale on the throw plane, px/m.
    #[arg(long)]
    px_per_m: Option<f64>,
    /// Camera roll, degrees (a camera that is not level).
    #[arg(long)]
    roll_deg: Option<f64>,
    /// Render a lab drawn from this seed (direction, interception column, table row, scale,
    /// roll, lens, bounce statistics; printed on stderr), then the flags above on top.
    #[arg(long)]
    random_lab: Option<u64>,
    /// Output format, whatever `--out`'s name (required for `-`, devices and pipes).
    #[arg(long, value_parser = FORMAT_NAMES)]
    format: Option<String>,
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
    let format = output_format(&a.out, a.format.as_deref())?;
    let file = super::load_config(a.config.clone())?;
    // Every section is checked, as `run` would: a bad section elsewhere is an error (the
    // files it names are not: this may be the recording it will replay).
    if a.config.is_some() {
        super::config::check_sections(&file)?;
    }
    let mut cfg: CameraConfig = file.section("camera")?;
    let mut setup: SetupConfig = file.section("setup")?;
    if let Some(seed) = a.random_lab {
        let lab = evcatch_pipeline::randomise::draw_lab(
            &cfg,
            &setup,
            &evcatch_pipeline::randomise::LabRanges::default(),
            seed,
        );
        (cfg, setup) = (lab.camera, lab.setup);
        let d = &cfg.sim.distribution;
        eprintln!(
            "simulate: lab {seed}: {}, interception column {}, table row {}, {:.1} px/m, roll {:.2}°, k1 {:.3}, restitution {:.2}–{:.2}, tangential loss {:.2}–{:.2}",
            setup.direction.as_str(),
            setup.interception_x_px,
            setup.table_row_px,
            setup.px_per_m,
            cfg.sim.lens.roll_deg,
            cfg.sim.lens.k1,
            d.restitution[0],
            d.restitution[1],
            d.tangential_loss[0],
            d.tangential_loss[1]
        );
    }
    if let Some(d) = &a.direction {
        setup.direction = Direction::from_name(d)
            .ok_or_else(|| CliError::Usage(format!("unknown --direction {d:?}")))?;
    }
    for (v, slot) in [
        (a.interception_x, &mut setup.interception_x_px),
        (a.table_row, &mut setup.table_row_px),
        (a.px_per_m, &mut setup.px_per_m),
        (a.roll_deg, &mut cfg.sim.lens.roll_deg),
    ] {
        if let Some(v) = v {
            *slot = v;
        }
    }
    setup
        .check(Some((cfg.sim.lens.width, cfg.sim.lens.height)))
        .map_err(|(k, m)| CliError::Usage(format!("[setup] {k}: {m}")))?;
    cfg.sim
        .lens
        .validate()
        .map_err(|(k, m)| CliError::Usage(format!("[camera.sim.lens] {k}: {m}")))?;
    cfg.sim.throws = a.throws;
    cfg.frames.enabled = false;
    if let Some(s) = a.seed {
        cfg.sim.seed = s;
    }
    let mut src = SimSource::new(&cfg, &setup).map_err(source_err)?;
    let (atomic, mut w) = open_writer(&a.out, format, src.sensor(), &inputs)?;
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
        let cam = evcatch_camera::sim::camera_model::Camera::new(cfg.sim.lens, &setup);
        // Rows do not depend on the mirror; the column is found in the camera's own frame.
        let column = setup
            .direction
            .mirror_u(setup.interception_x_px, cfg.sim.lens.width);
        let pairs = evcatch_camera::sim::calibration_pairs::calibration_pairs(
            &cam,
            column,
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
