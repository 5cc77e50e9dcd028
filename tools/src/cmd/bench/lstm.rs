//! The LSTM's run-time step (batch 1, H = 350, with the head) beside PyTorch's `LSTMCell` +
//! `Linear` on one thread (`tools/py/bench_lstm_torch.py`), printed as a ratio.
//!
//! Every weight precision runs with the fastest kernel this CPU has (`--all-kernels` adds the
//! slower ones; `--isa` or `EVCATCH_LSTM_ISA` forces one, e.g. the AVX2 kernels on an AVX-512
//! CPU). The machine is shared and noisy, so the steps are timed in rounds that alternate
//! between the variants, each round after a short warm-up, and the percentiles are taken over
//! all rounds: drifting background load hits every variant alike.
//!
//! Beside each p50 stands its physical floor: the step streams all its weights once, so it
//! cannot be faster than their bytes over this core's read bandwidth from a buffer of their
//! size (L2 where they fit, L3 beyond), measured here with the kernel's own vector loads.

use super::bandwidth::{l2_bytes, read_bandwidth};
use super::python::{INSTALL_HINT, PythonArg};
use super::report::{Row, Section};
use super::stats::{Summary, summarize};
use crate::cmd::CliError;
use evcatch_geometry::SetupConfig;
use evcatch_predictor::encoder::PhysicsPrior;
use evcatch_predictor::endpoint::{EndPointPredictor, TrackInput};
use evcatch_predictor::lstm::LstmWeights;
use evcatch_predictor::lstm::cell::{LstmStep, Precision};
use evcatch_predictor::lstm::kernels::Isa;
use evcatch_predictor::lstm::select::{ISA_ENV, KernelChoice};
use evcatch_predictor::lstm_predictor::LstmPredictor;
use evcatch_predictor::model::{Model, ModelMeta, Normalisation};
use evcatch_predictor::physics::PhysicsConfig;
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
    #[arg(long, conflicts_with = "isa")]
    all_kernels: bool,
    /// The kernels to time: auto (the fastest this CPU runs), avx512, avx2 or portable.
    #[arg(long, env = ISA_ENV, value_parser = KernelChoice::parse, default_value = "auto")]
    isa: KernelChoice,
    #[command(flatten)]
    python: PythonArg,
}

impl LstmArgs {
    /// The shorter settings of `bench all`: 10 000 steps per variant (100 beyond the p99
    /// rank) in 5 rounds — about a second of stepping instead of two to four.
    pub(super) fn quick(isa: KernelChoice, python: PythonArg) -> Self {
        LstmArgs {
            hidden: 350,
            steps: 10_000,
            rounds: 5,
            all_kernels: false,
            isa,
            python,
        }
    }
}

/// The physical floor of one variant: its weight bytes over the read bandwidth from a buffer
/// of that size.
#[derive(Debug, Clone, Copy)]
struct Floor {
    bytes: usize,
    /// Bytes per second.
    bandwidth: f64,
}

impl Floor {
    fn ns(&self) -> f64 {
        self.bytes as f64 / self.bandwidth * 1e9
    }

    /// "993 KiB of a 2048 KiB L2 ÷ 178 GB/s read": the weights' size beside the L2's (near
    /// or over it they are partly read from L3, which the bandwidth of that buffer shows).
    fn describe(&self, l2: Option<usize>) -> String {
        let kib = |b: usize| b as f64 / 1024.0;
        let of = match l2 {
            Some(l2) => format!(" of a {:.0} KiB L2", kib(l2)),
            None => String::new(),
        };
        format!(
            "{:.0} KiB{of} ÷ {:.0} GB/s read",
            kib(self.bytes),
            self.bandwidth / 1e9
        )
    }
}

/// The CPU's model name from /proc/cpuinfo ("unknown CPU" where it has none).
pub(super) fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|info| {
            let line = info.lines().find(|l| l.starts_with("model name"))?;
            Some(line.split_once(':')?.1.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into())
}

/// The vector extensions the kernels look for that this CPU has, for the report.
fn cpu_features() -> String {
    #[cfg(target_arch = "x86_64")]
    {
        let mut f = vec![];
        macro_rules! has {
            ($($name:tt),*) => {
                $(if std::is_x86_feature_detected!($name) { f.push($name); })*
            };
        }
        has!(
            "avx2",
            "fma",
            "f16c",
            "avx512f",
            "avx512bw",
            "avx512vnni",
            "avxvnni"
        );
        if f.is_empty() {
            "SSE2 only".into()
        } else {
            f.join(" ")
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        std::env::consts::ARCH.to_string()
    }
}

/// What one run measured.
struct Outcome {
    /// Rounds the steps were split into.
    rounds: usize,
    /// Sum of the outputs: keeps the steps from being optimised away; printed as a check.
    sink: f32,
    /// "i16 weights, avx512 kernel" → step latency, ns, and the physical floor.
    ours: Vec<(String, Summary, Floor)>,
    /// PyTorch's step p50 and p99, µs; Err(why) when the baseline could not run.
    base: Result<(f64, f64), String>,
    /// This CPU's L2 size (bytes) and read bandwidth (bytes/s) over half of it.
    l2: Option<(usize, f64)>,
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
        let isas = match a.isa {
            KernelChoice::Auto if a.all_kernels => Isa::available(precision),
            choice => vec![
                choice
                    .resolve(precision)
                    .map_err(|e| CliError::Usage(format!("--isa {}: {e}", choice.name())))?,
            ],
        };
        for isa in isas {
            if let Some(step) = LstmStep::with_kernel(&w, precision, isa) {
                variants.push((step, Vec::with_capacity(a.steps)));
            }
        }
    }
    // The floors first, on a quiet cache: ~30 ms of reading per variant.
    let floors: Vec<Floor> = variants
        .iter()
        .map(|(step, _)| {
            let bytes = step.weight_bytes();
            Floor {
                bytes,
                bandwidth: read_bandwidth(bytes, step.kernel(), 30_000_000),
            }
        })
        .collect();
    let l2 = l2_bytes().map(|b| {
        (
            b,
            read_bandwidth(b / 2, Isa::best(Precision::F32), 30_000_000),
        )
    });
    let rounds = a.rounds.max(1);
    let per_round = a.steps.div_ceil(rounds);
    let mut sink = 0.0f32;
    // The shipped kind of model as the service steps it: the physics baseline, then the i16
    // LSTM on its five inputs, then the decoding.
    let informed_isa = a
        .isa
        .resolve(Precision::I16)
        .map_err(|e| CliError::Usage(format!("--isa {}: {e}", a.isa.name())))?;
    let mut informed = physics_informed(a.hidden, informed_isa).ok_or_else(|| {
        CliError::Usage(format!(
            "this CPU cannot run the {} kernel",
            informed_isa.name()
        ))
    })?;
    let informed_floor = Floor {
        bytes: informed.weight_bytes(),
        bandwidth: read_bandwidth(informed.weight_bytes(), informed.kernel(), 30_000_000),
    };
    let mut informed_lat = Vec::with_capacity(a.steps);
    for round in 0..rounds {
        for k in 0..per_round {
            let s = ballistic_sample(round * per_round + k);
            let t0 = monotonic_ns();
            sink += informed.step(&s).y_f_px as f32;
            informed_lat.push((monotonic_ns() - t0) as f64);
        }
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
    let mut ours: Vec<(String, Summary, Floor)> = variants
        .iter_mut()
        .zip(floors)
        .map(|((step, lat), floor)| {
            (
                format!(
                    "{} weights, {} kernel",
                    step.precision().name(),
                    step.kernel().name()
                ),
                summarize(lat),
                floor,
            )
        })
        .collect();
    ours.push((
        format!(
            "physics-informed (physics step + i16 {} LSTM on 5 inputs)",
            informed.kernel().name()
        ),
        summarize(&mut informed_lat),
        informed_floor,
    ));
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/py/bench_lstm_torch.py");
    let out = a
        .python
        .command()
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
        _ => Err(a.python.failure(&out)),
    };
    Ok(Outcome {
        rounds,
        sink,
        ours,
        base,
        l2,
    })
}

/// A physics-informed predictor of hidden size `h` (random weights: the time does not depend
/// on their values) with the service's default precision on the `isa` kernel; `None` where
/// this CPU cannot run that kernel.
fn physics_informed(h: usize, isa: Isa) -> Option<LstmPredictor> {
    let meta = ModelMeta {
        sampling: "events".into(),
        geometry: SetupConfig::default(),
        normalisation: Normalisation::default(),
        prior: Some(PhysicsPrior::new(
            PhysicsConfig::default().resolved(&SetupConfig::default()),
        )),
        manifest: serde_json::Value::Null,
    };
    let model = Model {
        weights: LstmWeights::init(5, h, 2, 1),
        meta,
    };
    LstmPredictor::with_kernel(model, Precision::I16, isa)
}

/// Sample `k` of an endless series of closed-form throws (150 samples of 4 ms each, a new
/// trajectory id each): what the physics step works through live.
fn ballistic_sample(k: usize) -> TrackInput {
    let (traj, j) = (k / 150, k % 150);
    let t = j as f64 * 0.004;
    TrackInput {
        trajectory: traj as u32,
        t_us: (traj as i64) * 2_000_000 + (t * 1e6) as i64,
        dt_us: if j == 0 { 0 } else { 4000 },
        x_px: 10.0 + 500.0 * t,
        y_px: 80.0 + 40.0 * t + 0.5 * 1962.0 * t * t,
        sampling: ipc_schema::Sampling::Events,
    }
}

/// Measures with `a` and returns the rows of the combined report: p50 (with the speed-up
/// target) and p99 of every weight precision, beside PyTorch's.
pub(super) fn collect(a: &LstmArgs) -> Result<Section, CliError> {
    let o = measure(a)?;
    let l2 = o.l2.map(|(b, _)| b);
    let mut rows = vec![];
    for (name, s, floor) in &o.ours {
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
        rows.push(Row::new(
            "Predictor",
            format!(
                "{what}: physical floor, weights ÷ read bandwidth ({}; p50 = {:.2}× the floor)",
                floor.describe(l2),
                s.p50_ns / floor.ns()
            ),
            floor.ns() / 1e3,
            "µs",
        ));
    }
    let skipped = match &o.base {
        Ok(_) => vec![],
        Err(why) => vec![format!(
            "bench lstm: PyTorch baseline skipped: {why} ({INSTALL_HINT})"
        )],
    };
    Ok(Section { rows, skipped })
}

/// Runs the step benchmark and the PyTorch baseline (when PyTorch is installed) and prints
/// them.
pub fn run(a: LstmArgs) -> Result<(), CliError> {
    crate::cmd::in_range(
        "--hidden",
        a.hidden,
        1..=evcatch_predictor::model::MAX_HIDDEN,
    )?;
    crate::cmd::in_range("--steps", a.steps, 1..=100_000_000)?;
    crate::cmd::in_range("--rounds", a.rounds, 1..=1_000)?;
    let Outcome {
        rounds,
        sink,
        ours,
        base,
        l2,
    } = measure(&a)?;
    println!("CPU: {} ({}), one thread", cpu_model(), cpu_features());
    match l2 {
        Some((bytes, bw)) => println!(
            "L2: {} KiB per core, read bandwidth {:.0} GB/s ({} loads over {} KiB)",
            bytes / 1024,
            bw / 1e9,
            Isa::best(Precision::F32).name(),
            bytes / 2048
        ),
        None => println!("L2: size not reported by this system"),
    }
    let why = base.as_ref().err().cloned();
    let base = base.ok();
    println!(
        "LSTM step, batch 1, H = {}, with head, {rounds} alternating rounds (checksum {sink:.3})",
        a.hidden
    );
    let l2 = l2.map(|(b, _)| b);
    for (name, s, floor) in &ours {
        let ratio = match base {
            Some((p50, p99)) => format!(
                "   speed-up p50 {:5.2}×  p99 {:5.2}×",
                p50 / (s.p50_ns / 1e3),
                p99 / (s.p99_ns / 1e3)
            ),
            None => String::new(),
        };
        println!(
            "evcatch {name:<28} p50 {:>7.1} µs   p99 {:>7.1} µs{ratio}   floor {:>5.1} µs ({})",
            s.p50_ns / 1e3,
            s.p99_ns / 1e3,
            floor.ns() / 1e3,
            floor.describe(l2)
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
            "PyTorch               not available — no baseline this run: {} ({INSTALL_HINT})",
            why.unwrap_or_default()
        ),
    }
    Ok(())
}
