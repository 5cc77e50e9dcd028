//! `evcatch clean`: removes what crashed processes of a deployment left in shared memory.

use super::CliError;
use std::path::PathBuf;

/// Options of `evcatch clean`.
#[derive(clap::Args)]
pub struct CleanArgs {
    /// Deployment config whose iceoryx2 prefix and root to clean.
    #[arg(long, short = 'c', value_name = "FILE")]
    config: Option<PathBuf>,
}

/// Cleans the stale resources of every dead node.
pub fn run(a: CleanArgs) -> Result<(), CliError> {
    let ipc = super::tool_ipc(a.config, "clean")?;
    let c = evcatch_runtime::Ipc::cleanup_domain(ipc.config(), Some(ipc.node()));
    let global = &ipc.config().global;
    let lock = evcatch_supervisor::instance_lock::remove_stale(
        &PathBuf::from(global.root_path().to_string()),
        &global.prefix.to_string(),
        ipc.instance(),
    )
    .map_err(CliError::Other)?;
    println!(
        "cleaned {} dead node(s); {} live node(s) of other processes; domain segment {}; {}",
        c.dead_nodes,
        c.others_alive,
        if c.segment_removed {
            "removed"
        } else {
            "kept (in use)"
        },
        if lock {
            "stale supervisor lock removed"
        } else {
            "no stale supervisor lock"
        }
    );
    Ok(())
}
