//! `evcatch bench`: benchmarks printed side by side with a baseline.

use super::CliError;

/// Benchmark verbs.
#[derive(clap::Subcommand)]
pub enum BenchCmd {
    /// One-hop IPC latency (placeholder until written).
    Ipc,
}

/// Runs a benchmark.
pub fn run(_cmd: BenchCmd) -> Result<(), CliError> {
    Err(CliError::Other("not yet".into()))
}
