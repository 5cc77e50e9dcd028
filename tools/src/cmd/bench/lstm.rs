//! The LSTM's run-time step (batch 1, H = 350, with the head) beside PyTorch's `LSTMCell` +
//! `Linear` on one thread (`tools/py/bench_lstm_torch.py`), printed as a ratio.

use super::stats::summarize;
use crate::cmd::CliError;
use evcatch_predictor::lstm::LstmWeights;
use evcatch_predictor::lstm::cell::{LstmStep, Precision};
use evcatch_runtime::monotonic_ns;

/// Options of `evcatch bench lstm`.
#[derive(clap::Args)]
pub struct LstmArgs {
    /// Hidden units.
    #[arg(long, default_value_t = 350)]
    hidden: usize,
    /// Timed steps.
    #[arg(long, default_value_t = 20_000)]
    steps: usize,
}

/// Runs the step benchmark and the PyTorch baseline (when PyTorch is installed).
pub fn run(a: LstmArgs) -> Result<(), CliError> {
    let w = LstmWeights::init(3, a.hidden, 2, 1);
    let mut sink = 0.0f32;
    let mut measure = |precision: Precision| {
        let mut step = LstmStep::with_precision(&w, precision);
        let mut x = [0.3f32, 0.5, 0.03];
        for _ in 0..2_000 {
            sink += step.step(&x)[0];
        }
        let mut lat = Vec::with_capacity(a.steps);
        for k in 0..a.steps {
            x[0] = (k % 300) as f32 / 300.0;
            let t0 = monotonic_ns();
            sink += step.step(&x)[0];
            lat.push((monotonic_ns() - t0) as f64);
        }
        summarize(&mut lat)
    };
    let ours32 = measure(Precision::F32);
    let ours = measure(Precision::F16);
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/py/bench_lstm_torch.py");
    let out = std::process::Command::new("python3")
        .args([script, "--step-only", "--threads", "1", "--hidden", &a.hidden.to_string()])
        .output();
    let base = out.ok().filter(|o| o.status.success()).and_then(|o| {
        String::from_utf8_lossy(&o.stdout)
            .lines()
            .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
            .find(|j| j["bench"] == "lstm_step")
    });
    println!("LSTM step, batch 1, H = {}, with head (checksum {sink:.3})", a.hidden);
    println!("evcatch f32 weights   p50 {:>7.1} µs   p99 {:>7.1} µs", ours32.p50_ns / 1e3, ours32.p99_ns / 1e3);
    println!("evcatch f16 weights   p50 {:>7.1} µs   p99 {:>7.1} µs   (the service's default)", ours.p50_ns / 1e3, ours.p99_ns / 1e3);
    match base {
        Some(j) => {
            let (p50, p99) = (j["p50_us"].as_f64().unwrap_or(f64::NAN), j["p99_us"].as_f64().unwrap_or(f64::NAN));
            println!("PyTorch               p50 {p50:>7.1} µs   p99 {p99:>7.1} µs   (LSTMCell + Linear, 1 thread)");
            println!(
                "speed-up  f32 p50 {:.2}×  p99 {:.2}×   f16 p50 {:.2}×  p99 {:.2}×   (target ≥ 5×)",
                p50 / (ours32.p50_ns / 1e3),
                p99 / (ours32.p99_ns / 1e3),
                p50 / (ours.p50_ns / 1e3),
                p99 / (ours.p99_ns / 1e3)
            );
        }
        None => println!("PyTorch               not available (pip install torch) — no baseline this run"),
    }
    Ok(())
}
