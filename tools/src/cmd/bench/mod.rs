//! `evcatch bench`: benchmarks printed side by side with a baseline, as ratios.
//!
//! Each component benchmark prints its own table when run alone and also returns
//! [`report::Row`]s, which `bench all` combines into one report.

mod all;
mod bandwidth;
mod chaos;
mod formats;
mod ipc;
mod live;
mod lstm;
mod pipeline;
mod python;
pub mod report;
mod stats;
mod supervised;
mod tracker;

use super::CliError;

/// Benchmark verbs.
#[derive(clap::Subcommand)]
pub enum BenchCmd {
    /// One-hop IPC latency of a 64-byte sample between two processes, busy-poll and WaitSet,
    /// beside iceoryx2's own benchmark method (two threads, raw iceoryx2) on this machine.
    Ipc(ipc::IpcArgs),
    /// Recording decoders and the simulator: AEDAT4 beside PyPI aedat, EVT 2.0/3.0 rates,
    /// simulator speed, decoder memory against file length.
    Formats(formats::FormatsArgs),
    /// Tracker throughput on a field recording and per-batch processing latency.
    Tracker(tracker::TrackerArgs),
    /// The LSTM run-time step beside PyTorch's LSTMCell (one thread).
    Lstm(lstm::LstmArgs),
    /// Latency per hop and end to end with every process live (busy-poll and WaitSet), and
    /// each service's CPU and resident memory.
    Pipeline(pipeline::PipelineArgs),
    /// The live camera hop: dv-processing's NetworkWriter → camera service → track sample
    /// latency (p50/p99), beside the file replay's camera batch → track sample.
    Live(live::LiveArgs),
    /// A supervised simulated deployment with a random service killed every few seconds:
    /// throws lost per kill, crash-to-ready time, /dev/shm before and after.
    Chaos(chaos::ChaosArgs),
    /// ipc, formats, tracker, lstm and pipeline with shorter settings (a few minutes), as one
    /// Markdown table beside their baselines and targets; parts whose input is missing are
    /// left out with the reason.
    All(all::AllArgs),
    /// The echo side of `bench ipc` (started by it as a child process).
    #[command(hide = true)]
    IpcEcho(ipc::EchoArgs),
    /// Runs a command and prints its peak RSS in KiB (used by `bench formats`).
    #[command(hide = true)]
    PeakRss(formats::PeakRssArgs),
}

/// Runs a benchmark.
pub fn run(cmd: BenchCmd) -> Result<(), CliError> {
    match cmd {
        BenchCmd::Ipc(a) => ipc::run(a),
        BenchCmd::IpcEcho(a) => ipc::echo(a),
        BenchCmd::PeakRss(a) => formats::peak_rss(a),
        BenchCmd::Formats(a) => formats::run(a),
        BenchCmd::Tracker(a) => tracker::run(a),
        BenchCmd::Lstm(a) => lstm::run(a),
        BenchCmd::Chaos(a) => chaos::run(a),
        BenchCmd::Pipeline(a) => pipeline::run(a),
        BenchCmd::Live(a) => live::run(a),
        BenchCmd::All(a) => all::run(a),
    }
}
