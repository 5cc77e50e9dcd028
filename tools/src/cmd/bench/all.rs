//! `evcatch bench all`: the component benchmarks one after another with shorter settings,
//! combined into one Markdown report (and optionally a JSON array of its rows).
//!
//! A part whose input is missing (the field recordings, a Python package for a baseline)
//! is left out with a one-line reason instead of failing the report; a part that fails is
//! reported the same way and makes the command exit non-zero after the report is written,
//! so what was measured is never lost.

use super::python::PythonArg;
use super::report::{Row, Section, json_array, markdown_table};
use super::{formats, ipc, lstm, pipeline, tracker};
use crate::cmd::{CliError, write_atomic};
use evcatch_predictor::lstm::select::{ISA_ENV, KernelChoice};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Options of `evcatch bench all`.
#[derive(clap::Args)]
pub struct AllArgs {
    /// Also write the report (Markdown) to this file, atomically.
    #[arg(long, value_name = "FILE.md")]
    out: Option<PathBuf>,
    /// Also write the rows as a JSON array to this file, atomically.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Folder of the field recordings (AEDAT4 baseline, tracker throughput).
    #[arg(long, default_value = "../shared/field/recordings")]
    field: PathBuf,
    /// Seconds of throws per mode in the pipeline part. Robot commands come at ≈ 8 per
    /// second, so 15 s gives ≈ 120 per mode for the command hops' p99 (8 s gave 66, where
    /// the p99 is the maximum); it is also the setting of the README's figures.
    #[arg(long, default_value_t = 15.0)]
    pipeline_seconds: f64,
    /// Parts to leave out, comma-separated: ipc, formats, tracker, lstm, pipeline.
    #[arg(long, value_delimiter = ',')]
    skip: Vec<String>,
    /// The LSTM kernels to time: auto (the fastest this CPU runs), avx512, avx2 or portable.
    #[arg(long, env = ISA_ENV, value_parser = KernelChoice::parse, default_value = "auto")]
    isa: KernelChoice,
    #[command(flatten)]
    python: PythonArg,
}

/// The parts in the order they run: cheapest and least disturbing first, the live pipeline
/// (six processes) last.
const PARTS: [&str; 5] = ["ipc", "formats", "tracker", "lstm", "pipeline"];

/// The machine's state beside the numbers: without it a slow figure on a loaded machine
/// reads like a regression.
struct Context {
    command: String,
    cwd: String,
    date: String,
    nproc: usize,
    cpu: Option<String>,
    load_start: String,
    load_end: String,
    seconds: f64,
}

/// `/proc/loadavg`'s three averages, or why they are unknown.
fn loadavg() -> String {
    match std::fs::read_to_string("/proc/loadavg") {
        Ok(s) => s.split_whitespace().take(3).collect::<Vec<_>>().join(" "),
        Err(e) => format!("unknown ({e})"),
    }
}

/// The CPU's model name from /proc/cpuinfo, when it has one.
fn cpu_model() -> Option<String> {
    let info = std::fs::read_to_string("/proc/cpuinfo").ok()?;
    let line = info.lines().find(|l| l.starts_with("model name"))?;
    Some(line.split_once(':')?.1.trim().to_string())
}

/// Quotes an argument for a POSIX shell when it needs it, so the printed command line can
/// be pasted back as it was run.
fn shell_quote(s: &str) -> String {
    let plain = !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./=:,+@%".contains(c));
    if plain {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', r"'\''"))
    }
}

/// Seconds since the Unix epoch as `YYYY-MM-DD HH:MM:SS UTC` (no date library in the
/// workspace; days → civil date after Howard Hinnant's `civil_from_days`).
fn utc_date(secs: u64) -> String {
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1_460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02} {:02}:{:02}:{:02} UTC",
        rem / 3_600,
        rem / 60 % 60,
        rem % 60
    )
}

/// The whole report: context, the table, what was left out and why, and how to read the
/// ratio column.
fn render(ctx: &Context, rows: &[Row], skipped: &[String]) -> String {
    let mut s = String::from("# evcatch bench all\n\n");
    s.push_str(&format!(
        "- command: `{}` (in `{}`)\n",
        ctx.command, ctx.cwd
    ));
    s.push_str(&format!("- date: {}\n", ctx.date));
    s.push_str(&format!(
        "- nproc: {}{}\n",
        ctx.nproc,
        ctx.cpu
            .as_ref()
            .map_or(String::new(), |c| format!(" ({c})"))
    ));
    s.push_str(&format!(
        "- load average (1, 5, 15 min): at start {}, at end {}\n",
        ctx.load_start, ctx.load_end
    ));
    s.push_str(&format!(
        "- duration: {:.1} s, release build of evcatch {}\n\n",
        ctx.seconds,
        env!("CARGO_PKG_VERSION")
    ));
    s.push_str(&markdown_table(rows));
    s.push_str(
        "\nratio: value ÷ baseline, or value ÷ the target's number where there is no baseline; \
         for the LSTM step rows it is the speed-up, baseline ÷ value. The target says which \
         direction is good.\n",
    );
    if !skipped.is_empty() {
        s.push_str("\nLeft out:\n\n");
        for k in skipped {
            s.push_str(&format!("- {k}\n"));
        }
    }
    s
}

/// Fails fast on an output path that cannot be written, instead of after minutes of
/// measuring.
fn check_out(flag: &str, p: &Path) -> Result<(), CliError> {
    let dir = p
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    if !dir.is_dir() {
        return Err(CliError::Usage(format!(
            "{flag} {}: {} is not a directory",
            p.display(),
            dir.display()
        )));
    }
    if p.is_dir() {
        return Err(CliError::Usage(format!(
            "{flag} {}: is a directory",
            p.display()
        )));
    }
    Ok(())
}

/// Runs every part and prints (and writes) the report.
pub fn run(a: AllArgs) -> Result<(), CliError> {
    for s in &a.skip {
        if !PARTS.contains(&s.as_str()) {
            return Err(CliError::Usage(format!(
                "--skip: unknown part `{s}` (one of {})",
                PARTS.join(", ")
            )));
        }
    }
    if !(a.pipeline_seconds.is_finite() && a.pipeline_seconds >= 2.0) {
        return Err(CliError::Usage(
            "--pipeline-seconds must be at least 2".into(),
        ));
    }
    if let Some(p) = &a.out {
        check_out("--out", p)?;
    }
    if let Some(p) = &a.json {
        check_out("--json", p)?;
    }
    if let (Some(o), Some(j)) = (&a.out, &a.json)
        && o == j
    {
        return Err(CliError::Usage(
            "--out and --json must be different files".into(),
        ));
    }
    evcatch_runtime::logging::init("warn", "bench");
    let started = Instant::now();
    let unix = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let load_start = loadavg();
    let mut rows: Vec<Row> = vec![];
    let mut skipped: Vec<String> = vec![];
    let mut failed = 0usize;
    for part in PARTS {
        if a.skip.iter().any(|s| s == part) {
            skipped.push(format!("bench {part}: left out (--skip)"));
            continue;
        }
        eprintln!("bench all: {part} … (load average {})", loadavg());
        let t0 = Instant::now();
        let r: Result<Section, CliError> = match part {
            "ipc" => ipc::collect(&ipc::IpcArgs::quick()),
            "formats" => formats::collect(&formats::FormatsArgs::quick(
                a.field.clone(),
                a.python.clone(),
            )),
            "tracker" => tracker::collect(&tracker::TrackerArgs::quick(&a.field)),
            "lstm" => lstm::collect(&lstm::LstmArgs::quick(a.isa, a.python.clone())),
            _ => pipeline::collect(&pipeline::PipelineArgs::quick(a.pipeline_seconds)),
        };
        match r {
            Ok(s) => {
                rows.extend(s.rows);
                skipped.extend(s.skipped);
            }
            Err(e) => {
                failed += 1;
                skipped.push(format!("bench {part}: FAILED: {e}"));
            }
        }
        eprintln!("bench all: {part} took {:.1} s", t0.elapsed().as_secs_f64());
    }
    let ctx = Context {
        command: std::env::args()
            .map(|s| shell_quote(&s))
            .collect::<Vec<_>>()
            .join(" "),
        cwd: std::env::current_dir()
            .map_or_else(|e| format!("unknown ({e})"), |d| d.display().to_string()),
        date: utc_date(unix),
        nproc: std::thread::available_parallelism().map_or(0, |n| n.get()),
        cpu: cpu_model(),
        load_start,
        load_end: loadavg(),
        seconds: started.elapsed().as_secs_f64(),
    };
    let text = render(&ctx, &rows, &skipped);
    print!("{text}");
    if let Some(p) = &a.out {
        write_atomic(p, text.as_bytes())?;
        eprintln!("bench all: report written to {}", p.display());
    }
    if let Some(p) = &a.json {
        let j = json_array(&rows).map_err(|e| CliError::Other(format!("JSON: {e}")))?;
        write_atomic(p, j.as_bytes())?;
        eprintln!("bench all: rows written to {}", p.display());
    }
    if failed > 0 {
        return Err(CliError::Other(format!(
            "{failed} part(s) of the report failed (see \"Left out\")"
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dates_are_civil_utc() {
        assert_eq!(utc_date(0), "1970-01-01 00:00:00 UTC");
        assert_eq!(utc_date(951_782_400), "2000-02-29 00:00:00 UTC");
        assert_eq!(utc_date(1_780_000_000), "2026-05-28 20:26:40 UTC");
    }

    #[test]
    fn command_lines_paste_back() {
        assert_eq!(shell_quote("--out"), "--out");
        assert_eq!(shell_quote("/tmp/a b.md"), "'/tmp/a b.md'");
        assert_eq!(shell_quote("it's"), r"'it'\''s'");
        assert_eq!(shell_quote(""), "''");
    }

    #[test]
    fn report_has_context_table_and_reasons() {
        let ctx = Context {
            command: "evcatch bench all".into(),
            cwd: "/work/main".into(),
            date: utc_date(0),
            nproc: 2,
            cpu: None,
            load_start: "0.10 0.20 0.30".into(),
            load_end: "1.00 0.50 0.40".into(),
            seconds: 61.0,
        };
        let rows = [Row::new("Tracker", "throughput", 43.6, "Mev/s")
            .ratio(2.18)
            .target("≥ 20 Mev/s", true)];
        let text = render(
            &ctx,
            &rows,
            &["bench formats: PyPI aedat baseline skipped: No module named 'aedat'".into()],
        );
        assert!(text.contains("- command: `evcatch bench all` (in `/work/main`)"));
        assert!(text.contains("- nproc: 2\n"));
        assert!(text.contains("at start 0.10 0.20 0.30, at end 1.00 0.50 0.40"));
        assert!(
            text.contains("| Tracker | throughput | 43.6 Mev/s | — | 2.18 | ≥ 20 Mev/s | yes |")
        );
        assert!(text.contains("Left out:\n\n- bench formats: PyPI aedat baseline skipped"));
    }
}
