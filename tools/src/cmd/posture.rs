//! `evcatch posture`: scores the arm's reference posture on the configured gripper line and
//! searches for a faster one (`evcatch_panda::posture`), printed as the config line to use.

use super::CliError;
use evcatch_panda::config::FrankaConfig;
use evcatch_panda::posture::{PostureScore, search, toml_joints};
use std::path::PathBuf;

/// Options of `evcatch posture`.
#[derive(clap::Args)]
pub struct PostureArgs {
    /// Deployment config whose `[franka.line]` and height range to search (default:
    /// deploy/evcatch.toml when present, else built-in defaults).
    #[arg(long, short = 'c', value_name = "FILE")]
    config: Option<PathBuf>,
}

fn describe(s: &PostureScore) -> String {
    format!(
        "{:.2} m/s² over the crossings, {:.2} at the line's ends",
        s.crossings_mps2, s.ends_mps2
    )
}

/// Prints the configured posture's score, the searched one's and its `reference_rad` line.
pub fn run(a: PostureArgs) -> Result<(), CliError> {
    let file = super::load_config(a.config)?;
    let franka: FrankaConfig = file.section("franka")?;
    let line = franka.line();
    let found = search(&line).map_err(|e| CliError::Other(format!("posture: {e}")))?;
    let gain = found.best.crossings_mps2 / found.start.crossings_mps2 - 1.0;
    println!(
        "configured {}: {}",
        toml_joints(&line.reference),
        describe(&found.start)
    );
    if gain > 1e-9 {
        println!(
            "found      {}: {} (+{:.1} % over the crossings)",
            toml_joints(&found.reference),
            describe(&found.best),
            100.0 * gain
        );
        println!(
            "[franka.line]\nreference_rad = {}",
            toml_joints(&found.reference)
        );
    } else {
        println!("no faster posture near it: keep it");
    }
    Ok(())
}
