//! The LSTM's run-time step (batch 1, H = 350, with the head) beside PyTorch's `LSTMCell` +
//! `Linear` on one thread (`tools/py/bench_lstm_torch.py`), printed as a ratio.
//!
//! Every weight precision runs with the fastest kernel this CPU has (`--all-kernels` adds the
//! slower ones). The machine is shared and noisy, so the steps are timed in rounds that
//! alternate between the variants, each round after a short warm-up, and the percentiles are
//! taken over all rounds: drifting background load hits every variant alike.

use super::stats::{Summary, summarize};
use crate::cmd::CliError;
use evcatch_predictor::lstm::LstmWeights;
use evcatch_predictor::lstm::cell::{LstmStep, Precision};
use evcatch_predictor::lstm::kernels::Isa;
use evcatch_runtime::monotonic_ns;

/// Options of `evcatch bench lstm`.
#[derive(clap::Args)]
pub struct LstmArgs {
    /// Hidden units.
    #[arg(long, default_value_t = 350)]
    hidden: usize,
    /// Timed steps per variant (over all rounds).
    #[arg(long, default_value_t = 20_000)]
    steps: usize,
    /// Rounds the timed steps are split into, alternating between the variants.
    #[arg(long, default_value_t = 5)]
    rounds: usize,
    /// Also time the slower kernels of each precision (AVX2, portable).
    #[arg(long)]
    all_kernels: bool,
}

/// Runs the step benchmark and the PyTorch baseline (when PyTorch is installed).
pub fn run(a: LstmArgs) -> Result<(), CliError> {
    let w = LstmWeights::init(3, a.hidden, 2, 1);
    let mut variants: Vec<(LstmStep, Vec<f64>)> = Vec::new();
    for precision in Precision::ALL {
        let isas = if a.all_kernels { Isa::available(precision) } else { vec![Isa::best(precision)] };
        for isa in isas {
            if let Some(step) = LstmStep::with_kernel(&w, precision, isa) {
                variants.push((step, Vec::with_capacity(a.steps)));
            }
        }
    }
    let rounds = a.rounds.max(1);
    let per_round = a.steps.div_ceil(rounds);
    let mut sink = 0.0f32;
    for _ in 0..rounds {
        for (step, lat) in variants.iter_mut() {
            let mut x = [0.3f32, 0.5, 0.03];
            for _ in 0..400 {
                sink += step.step(&x)[0];
            }
            for k in 0..per_round {
                x[0] = (k % 300) as f32 / 300.0;
                let t0 = monotonic_ns();
                sink += step.step(&x)[0];
                lat.push((monotonic_ns() - t0) as f64);
            }
        }
    }
    let ours: Vec<(String, Summary)> = variants
        .iter_mut()
        .map(|(step, lat)| (format!("{} weights, {} kernel", step.precision().name(), step.kernel().name()), summarize(lat)))
        .collect();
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
    let base = base.map(|j| (j["p50_us"].as_f64().unwrap_or(f64::NAN), j["p99_us"].as_f64().unwrap_or(f64::NAN)));
    println!("LSTM step, batch 1, H = {}, with head, {rounds} alternating rounds (checksum {sink:.3})", a.hidden);
    for (name, s) in &ours {
        let ratio = match base {
            Some((p50, p99)) => format!("   speed-up p50 {:5.2}×  p99 {:5.2}×", p50 / (s.p50_ns / 1e3), p99 / (s.p99_ns / 1e3)),
            None => String::new(),
        };
        println!("evcatch {name:<28} p50 {:>7.1} µs   p99 {:>7.1} µs{ratio}", s.p50_ns / 1e3, s.p99_ns / 1e3);
    }
    match base {
        Some((p50, p99)) => {
            println!("PyTorch {:<28} p50 {p50:>7.1} µs   p99 {p99:>7.1} µs   (target: evcatch ≥ 5× faster)", "LSTMCell + Linear, 1 thread");
        }
        None => println!("PyTorch               not available (pip install torch) — no baseline this run"),
    }
    Ok(())
}
