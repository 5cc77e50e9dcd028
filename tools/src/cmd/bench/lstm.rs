//! The LSTM's run-time step (batch 1, H = 350, with the head) beside PyTorch's `LSTMCell` +
//! `Linear` on one thread (`tools/py/bench_lstm_torch.py`), printed as a ratio.
//!
//! Every weight precision runs with the fastest kernel this CPU has (`--all-kernels` adds the
//! slower ones). The machine is shared and noisy, so the steps are timed in rounds that
//! alternate between the variants, each round after a short warm-up, and the percentiles are
//! taken over all rounds: drifting background load hits every variant alike.

use super::formats::python_failure;
use super::report::{Row, Section};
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

impl LstmArgs {
    /// The shorter settings of `bench all`: 10 000 steps per variant (100 beyond the p99
    /// rank) in 5 rounds — about a second of stepping instead of two to four.
    pub(super) fn quick() -> Self {
        LstmArgs {
            hidden: 350,
            steps: 10_000,
            rounds: 5,
            all_kernels: false,
        }
    }
}

/// What one run measured.
struct Outcome {
    /// Rounds the steps were split into.
    rounds: usize,
    /// Sum of the outputs: keeps the steps from being optimised away; printed as a check.
    sink: f32,
    /// "i16 weights, avx512 kernel" → step latency, ns.
    ours: Vec<(String, Summary)>,
    /// PyTorch's step p50 and p99, µs; Err(why) when the baseline could not run.
    base: Result<(f64, f64), String>,
}

/// The speed-up over PyTorch's step that the run-time LSTM has to reach (p50).
const TARGET_SPEEDUP: f64 = 5.0;

/// Runs the step benchmark and the PyTorch baseline (when PyTorch is installed).
fn measure(a: &LstmArgs) -> Result<Outcome, CliError> {
    if a.hidden == 0 || a.steps == 0 {
        return Err(CliError::Usage("--hidden and --steps must be > 0".into()));
    }
    let w = LstmWeights::init(3, a.hidden, 2, 1);
    let mut variants: Vec<(LstmStep, Vec<f64>)> = Vec::new();
    for precision in Precision::ALL {
        let isas = if a.all_kernels {
            Isa::available(precision)
        } else {
            vec![Isa::best(precision)]
        };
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
        .map(|(step, lat)| {
            (
                format!(
                    "{} weights, {} kernel",
                    step.precision().name(),
                    step.kernel().name()
                ),
                summarize(lat),
            )
        })
        .collect();
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/py/bench_lstm_torch.py");
    let out = std::process::Command::new("python3")
        .args([
            script,
            "--step-only",
            "--threads",
            "1",
            "--hidden",
            &a.hidden.to_string(),
        ])
        .output();
    let base = match &out {
        Ok(o) if o.status.success() => String::from_utf8_lossy(&o.stdout)
            .lines()
            .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
            .find(|j| j["bench"] == "lstm_step")
            .map(|j| {
                (
                    j["p50_us"].as_f64().unwrap_or(f64::NAN),
                    j["p99_us"].as_f64().unwrap_or(f64::NAN),
                )
            })
            .ok_or_else(|| "bench_lstm_torch.py printed no lstm_step line".to_string()),
        _ => Err(python_failure(&out)),
    };
    Ok(Outcome {
        rounds,
        sink,
        ours,
        base,
    })
}

/// Measures with `a` and returns the rows of the combined report: p50 (with the speed-up
/// target) and p99 of every weight precision, beside PyTorch's.
pub(super) fn collect(a: &LstmArgs) -> Result<Section, CliError> {
    let o = measure(a)?;
    let mut rows = vec![];
    for (name, s) in &o.ours {
        let what = format!("LSTM step, H = {}, batch 1, {name}", a.hidden);
        let (p50, p99) = (s.p50_ns / 1e3, s.p99_ns / 1e3);
        match o.base {
            Ok((b50, b99)) => {
                rows.push(
                    Row::new("Predictor", format!("{what}: p50"), p50, "µs")
                        .vs("PyTorch LSTMCell + Linear, 1 thread, p50", b50)
                        .ratio(b50 / p50)
                        .target(
                            format!("speed-up ≥ {TARGET_SPEEDUP}×"),
                            b50 / p50 >= TARGET_SPEEDUP,
                        ),
                );
                rows.push(
                    Row::new("Predictor", format!("{what}: p99"), p99, "µs")
                        .vs("PyTorch p99", b99)
                        .ratio(b99 / p99),
                );
            }
            Err(_) => {
                rows.push(Row::new("Predictor", format!("{what}: p50"), p50, "µs"));
                rows.push(Row::new("Predictor", format!("{what}: p99"), p99, "µs"));
            }
        }
    }
    let skipped = match &o.base {
        Ok(_) => vec![],
        Err(why) => vec![format!(
            "bench lstm: PyTorch baseline skipped: {why} (pip install torch numpy)"
        )],
    };
    Ok(Section { rows, skipped })
}

/// Runs the step benchmark and the PyTorch baseline (when PyTorch is installed) and prints
/// them.
pub fn run(a: LstmArgs) -> Result<(), CliError> {
    let Outcome {
        rounds,
        sink,
        ours,
        base,
    } = measure(&a)?;
    let base = base.ok();
    println!(
        "LSTM step, batch 1, H = {}, with head, {rounds} alternating rounds (checksum {sink:.3})",
        a.hidden
    );
    for (name, s) in &ours {
        let ratio = match base {
            Some((p50, p99)) => format!(
                "   speed-up p50 {:5.2}×  p99 {:5.2}×",
                p50 / (s.p50_ns / 1e3),
                p99 / (s.p99_ns / 1e3)
            ),
            None => String::new(),
        };
        println!(
            "evcatch {name:<28} p50 {:>7.1} µs   p99 {:>7.1} µs{ratio}",
            s.p50_ns / 1e3,
            s.p99_ns / 1e3
        );
    }
    match base {
        Some((p50, p99)) => {
            println!(
                "PyTorch {:<28} p50 {p50:>7.1} µs   p99 {p99:>7.1} µs   (target: evcatch ≥ 5× faster)",
                "LSTMCell + Linear, 1 thread"
            );
        }
        None => println!(
            "PyTorch               not available (pip install torch) — no baseline this run"
        ),
    }
    Ok(())
}
