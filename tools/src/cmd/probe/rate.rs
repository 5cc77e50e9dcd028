//! `probe hz` and `probe bw`: receive rate, data-time rate and bandwidth of one channel over a
//! sliding window, like `ros2 topic hz` and `ros2 topic bw`.

use super::CliError;
use super::tap::{Tap, open_tap};
use evcatch_runtime::monotonic_ns;
use evcatch_runtime::wait_loop::{self, Flow};
use evcatch_runtime::{Ipc, WaitMode};
#[cfg(test)]
use serde_json::Value;
use serde_json::json;
use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// Which report a meter prints.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Report {
    /// Rates and intervals.
    Hz,
    /// Bytes per second and sample sizes.
    Bw,
}

/// Options shared by `hz` and `bw`.
#[derive(Debug, Clone, Copy)]
pub struct MeterOpts {
    /// Length of the sliding window.
    pub window: Duration,
    /// Stop after this many samples.
    pub count: Option<u64>,
    /// Fail when `count` is not reached within this time.
    pub timeout: Option<Duration>,
    /// Stop (successfully) after this time.
    pub duration: Option<Duration>,
    /// One JSON object per report.
    pub json: bool,
}

#[derive(Debug, Clone, Copy)]
struct Seen {
    recv_ns: u64,
    data_us: i64,
    size: usize,
}

/// The samples of the last `window`, and the statistics over them.
#[derive(Debug, Default)]
pub struct Window {
    samples: VecDeque<Seen>,
    total: u64,
}

/// Statistics over one window.
#[derive(Debug, Clone, PartialEq)]
pub struct Stats {
    /// Samples in the window.
    pub samples: usize,
    /// Samples since the start.
    pub total: u64,
    /// Receive rate: (n − 1) / (last − first receive time), Hz.
    pub rate_hz: Option<f64>,
    /// Data-time rate: (n − 1) / (last − first `stamp.data_time_us`), Hz.
    pub data_rate_hz: Option<f64>,
    /// Receive intervals, seconds: min, max, mean, standard deviation.
    pub interval_s: Option<[f64; 4]>,
    /// Sample size on the wire, bytes: mean, min, max.
    pub size: [f64; 3],
    /// Mean size × receive rate, bytes per second.
    pub bytes_per_s: Option<f64>,
}

impl Window {
    /// Adds a sample received at `recv_ns` (CLOCK_MONOTONIC).
    pub fn push(&mut self, recv_ns: u64, data_us: i64, size: usize) {
        self.samples.push_back(Seen {
            recv_ns,
            data_us,
            size,
        });
        self.total += 1;
    }

    /// Drops the samples received before `now_ns − window`.
    pub fn trim(&mut self, now_ns: u64, window: Duration) {
        let start = now_ns.saturating_sub(window.as_nanos() as u64);
        while self.samples.front().is_some_and(|s| s.recv_ns < start) {
            self.samples.pop_front();
        }
    }

    /// Samples since the start.
    pub fn total(&self) -> u64 {
        self.total
    }

    /// Statistics over the window (`None` when it is empty).
    pub fn stats(&self) -> Option<Stats> {
        let (first, last) = (self.samples.front()?, self.samples.back()?);
        let n = self.samples.len();
        let per = |span: f64| (n > 1 && span > 0.0).then(|| (n - 1) as f64 / span);
        let rate_hz = per((last.recv_ns - first.recv_ns) as f64 * 1e-9);
        let data_rate_hz = per(last.data_us.saturating_sub(first.data_us) as f64 * 1e-6);
        let intervals: Vec<f64> = self
            .samples
            .iter()
            .zip(self.samples.iter().skip(1))
            .map(|(a, b)| b.recv_ns.saturating_sub(a.recv_ns) as f64 * 1e-9)
            .collect();
        let interval_s = (!intervals.is_empty()).then(|| {
            let mean = intervals.iter().sum::<f64>() / intervals.len() as f64;
            let var =
                intervals.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / intervals.len() as f64;
            let min = intervals.iter().copied().fold(f64::INFINITY, f64::min);
            let max = intervals.iter().copied().fold(0.0, f64::max);
            [min, max, mean, var.sqrt()]
        });
        let sizes = self.samples.iter().map(|s| s.size as f64);
        let mean = sizes.clone().sum::<f64>() / n as f64;
        let size = [
            mean,
            sizes.clone().fold(f64::INFINITY, f64::min),
            sizes.fold(0.0, f64::max),
        ];
        Some(Stats {
            samples: n,
            total: self.total,
            rate_hz,
            data_rate_hz,
            interval_s,
            size,
            bytes_per_s: rate_hz.map(|r| r * mean),
        })
    }
}

fn opt(x: Option<f64>, f: impl Fn(f64) -> String) -> String {
    x.map_or_else(|| "-".to_string(), f)
}

/// `1.5 KB/s`, with decimal units like `ros2 topic bw`.
fn human_bytes(b: f64) -> String {
    match b {
        b if b >= 1e9 => format!("{:.2} GB", b / 1e9),
        b if b >= 1e6 => format!("{:.2} MB", b / 1e6),
        b if b >= 1e3 => format!("{:.2} KB", b / 1e3),
        b => format!("{b:.0} B"),
    }
}

/// One report line.
pub fn render(report: Report, channel: &str, s: &Stats, window: Duration, json: bool) -> String {
    let iv = s.interval_s;
    if json {
        let mut j = json!({ "channel": channel, "samples": s.samples, "total": s.total, "window_s": window.as_secs_f64() });
        let m = j.as_object_mut().expect("an object");
        match report {
            Report::Hz => {
                m.insert("rate_hz".into(), s.rate_hz.into());
                m.insert("data_rate_hz".into(), s.data_rate_hz.into());
                for (k, i) in [
                    ("interval_min_s", 0),
                    ("interval_max_s", 1),
                    ("interval_mean_s", 2),
                    ("interval_std_s", 3),
                ] {
                    m.insert(k.into(), iv.map(|v| v[i]).into());
                }
            }
            Report::Bw => {
                m.insert("bytes_per_s".into(), s.bytes_per_s.into());
                m.insert("size_mean".into(), s.size[0].into());
                m.insert("size_min".into(), s.size[1].into());
                m.insert("size_max".into(), s.size[2].into());
                m.insert("rate_hz".into(), s.rate_hz.into());
            }
        }
        return j.to_string();
    }
    match report {
        Report::Hz => format!(
            "{channel}: average rate: {} Hz  data-time rate: {} Hz  min: {} max: {} std dev: {}  window: {}",
            opt(s.rate_hz, |r| format!("{r:.3}")),
            opt(s.data_rate_hz, |r| format!("{r:.3}")),
            opt(iv.map(|v| v[0]), |d| format!("{:.3} ms", d * 1e3)),
            opt(iv.map(|v| v[1]), |d| format!("{:.3} ms", d * 1e3)),
            opt(iv.map(|v| v[3]), |d| format!("{:.3} ms", d * 1e3)),
            s.samples
        ),
        Report::Bw => format!(
            "{channel}: {}/s from {} samples  mean: {} min: {} max: {}  rate: {} Hz",
            opt(s.bytes_per_s, human_bytes),
            s.samples,
            human_bytes(s.size[0]),
            human_bytes(s.size[1]),
            human_bytes(s.size[2]),
            opt(s.rate_hz, |r| format!("{r:.3}"))
        ),
    }
}

/// Measures `channel` and prints one report per second, and a last one at the end.
pub fn meter(ipc: &Ipc, channel: &str, report: Report, o: MeterOpts) -> Result<(), CliError> {
    if o.window.is_zero() {
        return Err(CliError::Usage("--window must be positive".into()));
    }
    let tap: Box<dyn Tap> = open_tap(ipc, channel)?;
    let name = tap.kind().channel;
    let start = Instant::now();
    let mut window = Window::default();
    let mut next_report = start + Duration::from_secs(1);
    let mut reported_empty = false;
    let print = |window: &Window, reported_empty: &mut bool| match window.stats() {
        Some(s) => {
            super::say(format_args!(
                "{}",
                render(report, name, &s, o.window, o.json)
            ));
            *reported_empty = false;
        }
        None if window.total() > 0 && !*reported_empty && !o.json => {
            super::say(format_args!(
                "{name}: no new samples in the last {:.1} s",
                o.window.as_secs_f64()
            ));
            *reported_empty = true;
        }
        None => {}
    };
    wait_loop::run(
        &[tap.listener()],
        WaitMode::Waitset,
        Duration::from_millis(20),
        || {
            tap.drain(&mut |raw| {
                if o.count.is_none_or(|c| window.total() < c) {
                    window.push(monotonic_ns(), raw.stamp.data_time_us, raw.wire_size());
                }
            })?;
            if o.count.is_some_and(|c| window.total() >= c) {
                return Ok(Flow::Stop);
            }
            if o.duration.is_some_and(|d| start.elapsed() >= d) {
                return Ok(Flow::Stop);
            }
            if o.timeout.is_some_and(|t| start.elapsed() > t) {
                return Err(CliError::Other(format!(
                    "timed out after {} sample(s) on `{name}`",
                    window.total()
                )));
            }
            if Instant::now() >= next_report {
                next_report += Duration::from_secs(1);
                window.trim(monotonic_ns(), o.window);
                print(&window, &mut reported_empty);
            }
            Ok(Flow::Continue)
        },
    )?;
    // The last report covers the window up to the last sample (not up to now), so a run that
    // stops at `--count` reports the rate the samples came at.
    if let Some(last) = window.samples.back().map(|s| s.recv_ns) {
        window.trim(last, o.window);
    }
    print(&window, &mut reported_empty);
    if window.total() == 0 && !o.json {
        eprintln!("no samples on `{name}`");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn window_statistics_follow_the_samples() {
        let mut w = Window::default();
        // 11 samples 2 ms apart in receive time, 1 ms apart in data time, 48 bytes each.
        for i in 0..11u64 {
            w.push(1_000_000_000 + i * 2_000_000, 5_000 + i as i64 * 1_000, 48);
        }
        let s = w.stats().expect("samples");
        assert_eq!(s.samples, 11);
        assert!((s.rate_hz.expect("rate") - 500.0).abs() < 1e-6);
        assert!((s.data_rate_hz.expect("data rate") - 1000.0).abs() < 1e-6);
        let iv = s.interval_s.expect("intervals");
        assert!((iv[0] - 0.002).abs() < 1e-12 && (iv[1] - 0.002).abs() < 1e-12 && iv[3] < 1e-9);
        assert!((s.bytes_per_s.expect("bw") - 24_000.0).abs() < 1e-6);
        // Samples older than the window go.
        w.trim(1_000_000_000 + 20_000_000, Duration::from_millis(10));
        assert_eq!(w.stats().expect("samples").samples, 6);
        assert_eq!(w.total(), 11);
        w.trim(10_000_000_000, Duration::from_millis(10));
        assert!(w.stats().is_none());
    }

    #[test]
    fn one_sample_has_no_rate() {
        let mut w = Window::default();
        w.push(5, 0, 10);
        let s = w.stats().expect("one sample");
        assert!(s.rate_hz.is_none() && s.interval_s.is_none() && s.bytes_per_s.is_none());
        assert!(
            render(Report::Hz, "track", &s, Duration::from_secs(1), false)
                .contains("average rate: - Hz")
        );
        let j: Value = serde_json::from_str(&render(
            Report::Bw,
            "track",
            &s,
            Duration::from_secs(1),
            true,
        ))
        .expect("json");
        assert_eq!(j["size_mean"], 10.0);
        assert!(j["bytes_per_s"].is_null());
    }
}
