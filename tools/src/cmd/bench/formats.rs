//! Recording benchmarks: AEDAT4 decoding beside the PyPI `aedat` decoder on the same files,
//! EVT 2.0 / 3.0 decoding rates, simulator speed against real time, and decoder memory
//! against file length — each printed as a ratio to its baseline or target.

use super::python::{INSTALL_HINT, PythonArg};
use super::report::{self, Section};
use crate::cmd::CliError;
use evcatch_camera::config::CameraConfig;
use evcatch_camera::formats::{Format, SensorSize, open_reader, writer_for};
use evcatch_camera::source::{Chunk, EventSource, SimSource};
use ipc_schema::Event;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Options of `evcatch bench formats`.
#[derive(clap::Args)]
pub struct FormatsArgs {
    /// Folder of AEDAT4 recordings to decode beside PyPI `aedat` (skipped when absent).
    #[arg(long, default_value = "../shared/field/recordings")]
    field: PathBuf,
    /// Synthetic events per EVT file.
    #[arg(long, default_value_t = 20_000_000)]
    events: usize,
    /// Throws simulated for the simulator's speed.
    #[arg(long, default_value_t = 20)]
    throws: u32,
    /// Print JSON lines instead of the table.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    python: PythonArg,
}

impl FormatsArgs {
    /// The shorter settings of `bench all`: 10 M instead of 20 M synthetic events still
    /// decode for tens of milliseconds per pass (well above timer resolution and scheduler
    /// noise) while writing the four files takes half the time and memory.
    pub(super) fn quick(field: PathBuf, python: PythonArg) -> Self {
        FormatsArgs {
            field,
            events: 10_000_000,
            throws: 20,
            json: false,
            python,
        }
    }
}

/// One measured line of the formats table.
struct Row {
    what: String,
    value: f64,
    unit: &'static str,
    /// The baseline as printed by `bench formats` (a measured figure or the target).
    baseline: String,
    ratio: f64,
    target: &'static str,
    /// The measured baseline (name, value in `unit`), when there is one.
    measured_base: Option<(String, f64)>,
    /// Whether the target is met.
    met: bool,
}

/// Rows whose decoder memory grows by at most this factor for a 4× longer file count as
/// flat: a decoder that kept the file's events would grow by about 4.
const FLAT_RSS: f64 = 1.25;

impl Row {
    /// The row of the combined report.
    fn to_report(&self) -> report::Row {
        let r = report::Row::new("Camera", self.what.clone(), self.value, self.unit);
        match &self.measured_base {
            Some((what, v)) => r.vs(what.clone(), *v).target(self.target, self.met),
            None if self.ratio.is_finite() => r.ratio(self.ratio).target(self.target, self.met),
            // The baseline could not run (the reason is in the skipped list): no ratio, and
            // no verdict on a target that is a ratio.
            None => r,
        }
    }
}

/// Decodes a file with our reader: (events, Σx + Σy + ON checksum, seconds).
fn decode(path: &Path) -> Result<(u64, u64, f64), CliError> {
    let start = Instant::now();
    let mut r =
        open_reader(path).map_err(|e| CliError::Other(format!("{}: {e}", path.display())))?;
    let mut buf: Vec<Event> = Vec::with_capacity(1 << 16);
    let (mut n, mut sum) = (0u64, 0u64);
    loop {
        buf.clear();
        let k = r
            .read_events(&mut buf, 1 << 16)
            .map_err(|e| CliError::Other(format!("{}: {e}", path.display())))?;
        if k == 0 {
            break;
        }
        n += k as u64;
        for e in &buf {
            sum += e.x as u64 + e.y as u64 + e.polarity as u64;
        }
    }
    Ok((n, sum, start.elapsed().as_secs_f64()))
}

fn aedat_rows(
    dir: &Path,
    python: &PythonArg,
    rows: &mut Vec<Row>,
    skipped: &mut Vec<String>,
) -> Result<(), CliError> {
    let mut files: Vec<PathBuf> = match std::fs::read_dir(dir) {
        Ok(d) => d
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "aedat4"))
            .collect(),
        Err(e) => {
            let why = if e.kind() == std::io::ErrorKind::NotFound {
                "not found".to_string()
            } else {
                e.to_string()
            };
            skipped.push(format!(
                "bench formats: {}: {why}; AEDAT4 comparison skipped",
                dir.display()
            ));
            return Ok(());
        }
    };
    if files.is_empty() {
        skipped.push(format!(
            "bench formats: no .aedat4 file in {}; AEDAT4 comparison skipped",
            dir.display()
        ));
        return Ok(());
    }
    files.sort();
    let (mut n, mut secs) = (0u64, 0.0);
    for f in &files {
        let (k, _, s) = decode(f)?;
        n += k;
        secs += s;
    }
    let ours = n as f64 / secs / 1e6;
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/py/aedat_reference.py");
    let out = python.command().arg(script).args(&files).output();
    let (base, label) = match &out {
        Ok(o) if o.status.success() => {
            let text = String::from_utf8_lossy(&o.stdout);
            let mut bn = 0.0;
            let mut bs = 0.0;
            for line in text.lines() {
                let j: serde_json::Value = serde_json::from_str(line)
                    .map_err(|e| CliError::Other(format!("aedat_reference.py: {e}")))?;
                bn += j["events"].as_f64().unwrap_or(0.0);
                bs += j["seconds"].as_f64().unwrap_or(0.0);
            }
            if bn as u64 != n {
                return Err(CliError::Other(format!(
                    "PyPI aedat read {bn} events, evcatch {n}: the decoders disagree"
                )));
            }
            (bn / bs / 1e6, "PyPI aedat (decode + same sums)".to_string())
        }
        _ => {
            let why = python.failure(&out);
            skipped.push(format!(
                "bench formats: PyPI aedat baseline skipped: {why} ({INSTALL_HINT})"
            ));
            (
                f64::NAN,
                format!("PyPI aedat not available to {}", python.name()),
            )
        }
    };
    rows.push(Row {
        what: format!(
            "AEDAT4 decode, {} field files, {} Mev",
            files.len(),
            n / 1_000_000
        ),
        value: ours,
        unit: "Mev/s",
        baseline: format!("{label}: {base:.1} Mev/s"),
        ratio: ours / base,
        target: "ratio ≥ 1",
        measured_base: base
            .is_finite()
            .then(|| ("PyPI aedat, same files, same sums".to_string(), base)),
        met: ours / base >= 1.0,
    });
    Ok(())
}

/// Writes `n` synthetic camera-like events (bursts along rows at slowly rising time).
fn synthetic(n: usize) -> Vec<Event> {
    let mut v = Vec::with_capacity(n);
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut t = 0i64;
    while v.len() < n {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        t += (state >> 60) as i64;
        let y = ((state >> 20) % 240) as u16;
        let x0 = ((state >> 32) % 280) as u16;
        let p = ((state >> 13) & 1) as u8;
        for k in 0..((state >> 40) % 12 + 1) as u16 {
            v.push(Event {
                t_us: t,
                x: x0 + k * ((state >> 50) % 2 + 1) as u16,
                y,
                polarity: p,
                _pad: [0; 3],
            });
        }
    }
    v.truncate(n);
    v
}

fn write_file(path: &Path, format: Format, events: &[Event]) -> Result<(), CliError> {
    let f = std::fs::File::create(path)
        .map_err(|e| CliError::Other(format!("{}: {e}", path.display())))?;
    let mut w = writer_for(
        format,
        Box::new(std::io::BufWriter::with_capacity(1 << 20, f)),
        SensorSize {
            width: 304,
            height: 240,
        },
    )
    .map_err(|e| CliError::Other(e.to_string()))?;
    for c in events.chunks(1 << 16) {
        w.write_events(c)
            .map_err(|e| CliError::Other(e.to_string()))?;
    }
    w.finish().map_err(|e| CliError::Other(e.to_string()))
}

/// Options of the hidden `bench peak-rss`.
#[derive(clap::Args)]
pub struct PeakRssArgs {
    /// The program to run and its arguments.
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, required = true)]
    command: Vec<std::ffi::OsString>,
}

/// Runs a command and prints its peak resident memory (KiB, from wait4), its output
/// discarded; fails when the command does.
///
/// This runs as a small intermediate process because a child spawned straight from the
/// benchmark is started with vfork (shared memory until exec), and Linux records the
/// memory's high-water mark at exec as the child's peak — the benchmark's own, hundreds of
/// MiB after the synthetic events, not the decoder's.
pub fn peak_rss(a: PeakRssArgs) -> Result<(), CliError> {
    let Some((program, args)) = a.command.split_first() else {
        return Err(CliError::Usage("bench peak-rss: no command".into()));
    };
    let child = std::process::Command::new(program)
        .args(args)
        .stdout(std::process::Stdio::null())
        .spawn()
        .map_err(|e| CliError::Other(format!("{}: {e}", program.to_string_lossy())))?;
    let mut status = 0;
    // SAFETY: an all-zero rusage is valid; wait4 fills it for our own child.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: the pid is our unreaped child.
    let r = unsafe { libc::wait4(child.id() as libc::pid_t, &mut status, 0, &mut usage) };
    if r < 0 {
        return Err(CliError::Other(format!(
            "wait4: {}",
            std::io::Error::last_os_error()
        )));
    }
    if !(libc::WIFEXITED(status) && libc::WEXITSTATUS(status) == 0) {
        let status =
            <std::process::ExitStatus as std::os::unix::process::ExitStatusExt>::from_raw(status);
        return Err(CliError::Other(format!(
            "{} failed ({status})",
            program.to_string_lossy()
        )));
    }
    println!("{}", usage.ru_maxrss);
    Ok(())
}

/// Peak resident memory (KiB) of `evcatch info FILE`, measured through `bench peak-rss`.
fn child_peak_rss_kib(file: &Path) -> Result<i64, CliError> {
    let exe = std::env::current_exe().map_err(|e| CliError::Other(e.to_string()))?;
    let out = std::process::Command::new(&exe)
        .args(["bench", "peak-rss", "--"])
        .arg(&exe)
        .args(["info", "--json", "--sensor", "304x240"])
        .arg(file)
        .stderr(std::process::Stdio::inherit())
        .output()
        .map_err(|e| CliError::Other(format!("bench peak-rss: {e}")))?;
    let text = String::from_utf8_lossy(&out.stdout);
    match text.trim().parse::<i64>() {
        Ok(kib) if out.status.success() => Ok(kib),
        _ => Err(CliError::Other(format!(
            "decoder memory check of {} failed ({})",
            file.display(),
            out.status
        ))),
    }
}

fn evt_rows(n: usize, rows: &mut Vec<Row>) -> Result<(), CliError> {
    let dir = std::env::temp_dir().join(format!("evcatch-bench-formats-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| CliError::Other(e.to_string()))?;
    let result = (|| {
        let events = synthetic(n);
        // Files for the memory check, written now so the events can be freed before the
        // children run (a spawned child's peak RSS counts the parent's pages until exec).
        let short = dir.join("short.evt3");
        let long = dir.join("long.evt3");
        write_file(&short, Format::Evt3, &events[..n / 4])?;
        write_file(&long, Format::Evt3, &events)?;
        for (format, ext, target, target_label) in [
            (Format::Evt3, "evt3", 100.0, "≥ 100 Mev/s"),
            (Format::Evt2, "raw", 150.0, "≥ 150 Mev/s"),
        ] {
            let path = dir.join(format!("synthetic.{ext}"));
            write_file(&path, format, &events)?;
            let mut best = 0.0f64;
            for _ in 0..3 {
                let (k, _, s) = decode(&path)?;
                if k as usize != n {
                    return Err(CliError::Other(format!(
                        "{ext}: wrote {n} events, read back {k}"
                    )));
                }
                best = best.max(k as f64 / s / 1e6);
            }
            rows.push(Row {
                what: format!(
                    "{} decode, {} Mev synthetic, one core",
                    format.name(),
                    n / 1_000_000
                ),
                value: best,
                unit: "Mev/s",
                baseline: format!("target {target} Mev/s"),
                ratio: best / target,
                target: target_label,
                measured_base: None,
                met: best >= target,
            });
        }
        // Memory against length: the same decoder on a file 1× and 4× as long.
        drop(events);
        let (a, b) = (child_peak_rss_kib(&short)?, child_peak_rss_kib(&long)?);
        rows.push(Row {
            what: "decoder peak RSS, 4× longer file (evcatch info)".into(),
            value: b as f64 / 1024.0,
            unit: "MiB",
            baseline: format!("1× file: {:.1} MiB", a as f64 / 1024.0),
            ratio: b as f64 / a as f64,
            target: "≈ 1 (flat, ≤ 1.25)",
            measured_base: Some(("same decoder, 1× file".into(), a as f64 / 1024.0)),
            met: (b as f64 / a as f64) <= FLAT_RSS,
        });
        Ok(())
    })();
    let _ = std::fs::remove_dir_all(&dir);
    result
}

fn sim_row(throws: u32, rows: &mut Vec<Row>) -> Result<(), CliError> {
    let mut cfg = CameraConfig::default();
    cfg.sim.throws = throws;
    let mut src = SimSource::new(&cfg, &evcatch_geometry::SetupConfig::default())
        .map_err(|e| CliError::Other(e.to_string()))?;
    let mut chunk = Chunk::default();
    let (mut t, mut n) = (0i64, 0u64);
    let start = Instant::now();
    loop {
        chunk.clear();
        t += 50_000;
        let more = src
            .fill(t, &mut chunk)
            .map_err(|e| CliError::Other(e.to_string()))?;
        n += chunk.events.len() as u64;
        if !more {
            break;
        }
    }
    let wall = start.elapsed().as_secs_f64();
    let factor = t as f64 * 1e-6 / wall;
    rows.push(Row {
        what: format!(
            "simulator, {throws} throws, default settings ({:.1} Mev)",
            n as f64 / 1e6
        ),
        value: factor,
        unit: "× real time",
        baseline: "target 10× real time".into(),
        ratio: factor / 10.0,
        target: "≥ 10× real time",
        measured_base: None,
        met: factor >= 10.0,
    });
    Ok(())
}

/// Runs every recording benchmark: the rows and the parts skipped (with the reason).
fn measure(a: &FormatsArgs) -> Result<(Vec<Row>, Vec<String>), CliError> {
    if a.events < 4 {
        return Err(CliError::Usage(
            "--events must be at least 4 (the memory check decodes a quarter of them)".into(),
        ));
    }
    let (mut rows, mut skipped) = (vec![], vec![]);
    eprintln!("bench formats: AEDAT4 …");
    aedat_rows(&a.field, &a.python, &mut rows, &mut skipped)?;
    eprintln!("bench formats: EVT 3.0 / 2.0 …");
    evt_rows(a.events, &mut rows)?;
    eprintln!("bench formats: simulator …");
    sim_row(a.throws, &mut rows)?;
    Ok((rows, skipped))
}

/// Measures with `a` and returns the rows of the combined report.
pub(super) fn collect(a: &FormatsArgs) -> Result<Section, CliError> {
    let (rows, skipped) = measure(a)?;
    Ok(Section {
        rows: rows.iter().map(Row::to_report).collect(),
        skipped,
    })
}

/// Runs every recording benchmark and prints the table.
pub fn run(a: FormatsArgs) -> Result<(), CliError> {
    // 0 throws would mean "throw for ever" to the simulator.
    crate::cmd::in_range("--throws", a.throws, 1..=1_000)?;
    crate::cmd::in_range("--events", a.events, 1..=200_000_000)?;
    let (rows, skipped) = measure(&a)?;
    for s in &skipped {
        eprintln!("{s}");
    }
    if a.json {
        for r in &rows {
            println!(
                "{}",
                serde_json::json!({"bench": "formats", "what": r.what, "value": r.value, "unit": r.unit, "baseline": r.baseline, "ratio": r.ratio, "target": r.target})
            );
        }
        return Ok(());
    }
    println!(
        "{:<52} {:>10} {:<12} {:<44} {:>7} target",
        "benchmark", "value", "unit", "baseline", "ratio"
    );
    for r in &rows {
        println!(
            "{:<52} {:>10.1} {:<12} {:<44} {:>7.2} {}",
            r.what, r.value, r.unit, r.baseline, r.ratio, r.target
        );
    }
    Ok(())
}
