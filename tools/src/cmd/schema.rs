//! `evcatch schema`: the wire contract as Markdown (the body of `ipc-schema/README.md`).

use super::CliError;
use ipc_schema::channels::*;

/// Options of `evcatch schema`.
#[derive(clap::Args)]
pub struct SchemaArgs {
    /// Print only the payload layout tables (what `ipc-schema/README.md` must contain).
    #[arg(long)]
    layouts: bool,
}

fn qos_row<C: Channel>() -> String {
    let q = C::QOS;
    format!(
        "| `{}` | {} | {} | {} | {} | {} | {} |\n",
        C::NAME, q.history_size, q.subscriber_max_buffer_size, q.max_publishers, q.max_subscribers,
        q.enable_safe_overflow, q.initial_max_slice_len
    )
}

/// The channel table in Markdown.
pub fn channels_markdown() -> String {
    let mut s = String::from(
        "| channel | history | buffer | max publishers | max subscribers | safe overflow | initial slice len |\n|---|---:|---:|---:|---:|---|---:|\n",
    );
    s += &qos_row::<Events>();
    s += &qos_row::<Frames>();
    s += &qos_row::<TruthCh>();
    s += &qos_row::<Track>();
    s += &qos_row::<Predictions>();
    s += &qos_row::<Commands>();
    s += &qos_row::<RobotStates>();
    s += &qos_row::<Outcomes>();
    s += &qos_row::<HealthCh>();
    s
}

/// Prints the schema.
pub fn run(a: SchemaArgs) -> Result<(), CliError> {
    if !a.layouts {
        println!("## Channels (schema version {})\n\n{}", ipc_schema::SCHEMA_VERSION, channels_markdown());
        println!("## Payloads\n");
    }
    print!("{}", ipc_schema::layout_markdown());
    Ok(())
}
