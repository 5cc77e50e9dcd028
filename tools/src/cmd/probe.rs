//! `evcatch probe`: list channels, echo samples, publish a test pattern.

use super::{CliError, tool_ipc};
use crate::decode::decode;
use evcatch_runtime::wait_loop::{self, Flow};
use evcatch_runtime::{Ipc, WaitMode};
use iceoryx2::prelude::*;
use ipc_schema::channels::*;
use ipc_schema::layout::Layout;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// Probe verbs.
#[derive(clap::Subcommand)]
pub enum ProbeCmd {
    /// List the deployment's channels with the number of nodes attached.
    List {
        /// Deployment config.
        #[arg(long, short = 'c')]
        config: Option<PathBuf>,
    },
    /// Print the samples of a channel as they arrive.
    Echo {
        /// track, prediction, command, robot_state, outcome, truth, health, events, frames.
        channel: String,
        /// One JSON object per line instead of Rust debug text.
        #[arg(long)]
        json: bool,
        /// Stop after this many samples.
        #[arg(long, short = 'n')]
        count: Option<u64>,
        /// Stop after this many seconds without reaching `--count` (exit 1).
        #[arg(long)]
        timeout: Option<f64>,
        /// Deployment config.
        #[arg(long, short = 'c')]
        config: Option<PathBuf>,
    },
    /// Publish the test pattern (see tools/src/pattern.rs) on a channel.
    Pub {
        /// track or prediction.
        channel: String,
        /// Samples to send.
        #[arg(long, short = 'n', default_value_t = 100)]
        count: u64,
        /// Samples per second.
        #[arg(long, default_value_t = 1000.0)]
        rate: f64,
        /// Wait until this many subscribers are connected before sending.
        #[arg(long, default_value_t = 1)]
        subscribers: usize,
        /// Give up waiting for subscribers after this many seconds.
        #[arg(long, default_value_t = 10.0)]
        wait: f64,
        /// Deployment config.
        #[arg(long, short = 'c')]
        config: Option<PathBuf>,
    },
}

/// Runs a probe verb.
pub fn run(cmd: ProbeCmd) -> Result<(), CliError> {
    match cmd {
        ProbeCmd::List { config } => list(config),
        ProbeCmd::Echo { channel, json, count, timeout, config } => {
            let ipc = tool_ipc(config, "probe")?;
            let opts = EchoOpts { json, count, timeout: timeout.map(Duration::from_secs_f64) };
            match channel.as_str() {
                "track" => echo::<Track>(&ipc, opts),
                "prediction" => echo::<Predictions>(&ipc, opts),
                "command" => echo::<Commands>(&ipc, opts),
                "robot_state" => echo::<RobotStates>(&ipc, opts),
                "outcome" => echo::<Outcomes>(&ipc, opts),
                "truth" => echo::<TruthCh>(&ipc, opts),
                "health" => echo::<HealthCh>(&ipc, opts),
                "events" => echo_events(&ipc, opts),
                "frames" => echo_frames(&ipc, opts),
                other => Err(CliError::Usage(format!("unknown channel `{other}` (one of {})", ALL_CHANNELS.join(", ")))),
            }
        }
        ProbeCmd::Pub { channel, count, rate, subscribers, wait, config } => {
            if !(rate.is_finite() && rate > 0.0) {
                return Err(CliError::Usage(format!("--rate must be positive, got {rate}")));
            }
            let ipc = tool_ipc(config, "probe")?;
            let p = PubOpts { count, period: Duration::from_secs_f64(1.0 / rate), subscribers, wait: Duration::from_secs_f64(wait) };
            match channel.as_str() {
                "track" => publish::<Track>(&ipc, p, crate::pattern::track),
                "prediction" => publish::<Predictions>(&ipc, p, crate::pattern::prediction),
                other => Err(CliError::Usage(format!("`probe pub` sends the test pattern on track or prediction, not `{other}`"))),
            }
        }
    }
}

fn list(config: Option<PathBuf>) -> Result<(), CliError> {
    let ipc = tool_ipc(config, "probe")?;
    let prefix = format!("{}/", ipc.instance());
    let mut rows = vec![];
    ipc::Service::list(ipc.config(), |s| {
        let name = s.static_details.name().to_string();
        if name.starts_with(&prefix) {
            let nodes = s.dynamic_details.as_ref().map_or(0, |d| d.nodes.len());
            rows.push((name, format!("{:?}", s.static_details.messaging_pattern()), nodes));
        }
        CallbackProgression::Continue
    })
    .map_err(|e| CliError::Other(format!("cannot list services: {e:?}")))?;
    rows.sort();
    println!("{:<32} {:<18} nodes", "service", "pattern");
    for (name, pattern, nodes) in rows {
        let pattern = pattern.split('(').next().unwrap_or("").to_string();
        println!("{name:<32} {pattern:<18} {nodes}");
    }
    Ok(())
}

#[derive(Clone, Copy)]
struct EchoOpts {
    json: bool,
    count: Option<u64>,
    timeout: Option<Duration>,
}

/// Runs the wait loop until `count` samples were printed, a timeout, or Ctrl-C.
fn echo_loop(
    listener: Option<&iceoryx2::port::listener::Listener<evcatch_runtime::ipc::Svc>>,
    opts: EchoOpts,
    mut drain: impl FnMut() -> Result<u64, CliError>,
) -> Result<(), CliError> {
    let start = Instant::now();
    let mut seen = 0;
    let exit = wait_loop::run(&[listener], WaitMode::Waitset, Duration::from_millis(20), || {
        seen += drain()?;
        if opts.count.is_some_and(|c| seen >= c) {
            return Ok(Flow::Stop);
        }
        if opts.timeout.is_some_and(|t| start.elapsed() > t) {
            return Err(CliError::Other(format!("timed out after {seen} sample(s)")));
        }
        Ok(Flow::Continue)
    })?;
    let _ = exit;
    Ok(())
}

impl From<String> for CliError {
    fn from(s: String) -> Self {
        CliError::Other(s)
    }
}

fn echo<C: Channel>(ipc: &Ipc, opts: EchoOpts) -> Result<(), CliError>
where
    C::Payload: ZeroCopySend + Copy + Layout + std::fmt::Debug,
{
    let inbox = ipc.inbox::<C>()?;
    let mut printed = 0u64;
    echo_loop(inbox.listener(), opts, || {
        let mut n = 0;
        while opts.count.is_none_or(|c| printed < c) {
            let Some(v) = inbox.receive()? else { break };
            if opts.json {
                println!("{}", serde_json::Value::Object(decode(&v)));
            } else {
                println!("{v:?}");
            }
            printed += 1;
            n += 1;
        }
        Ok(n)
    })
}

fn echo_events(ipc: &Ipc, opts: EchoOpts) -> Result<(), CliError> {
    let inbox = ipc.events_inbox()?;
    echo_loop(inbox.listener(), opts, || {
        let mut n = 0;
        while let Some(()) = inbox.receive_batch(|h, events| {
            if opts.json {
                let mut j = decode(h);
                j.insert("events_in_slice".into(), events.len().into());
                println!("{}", serde_json::Value::Object(j));
            } else {
                println!("{h:?} ({} events)", events.len());
            }
        })? {
            n += 1;
        }
        Ok(n)
    })
}

fn echo_frames(ipc: &Ipc, opts: EchoOpts) -> Result<(), CliError> {
    let inbox = ipc.inbox::<Frames>()?;
    echo_loop(inbox.listener(), opts, || {
        let mut n = 0;
        while let Some(()) = inbox.receive_with(|f| {
            if opts.json {
                let mut j = decode(&f.stamp);
                j.insert("sequence".into(), f.sequence.into());
                j.insert("width".into(), f.width.into());
                j.insert("height".into(), f.height.into());
                j.insert("channels".into(), f.channels.into());
                println!("{}", serde_json::Value::Object(j));
            } else {
                println!("{f:?}");
            }
        })? {
            n += 1;
        }
        Ok(n)
    })
}

struct PubOpts {
    count: u64,
    period: Duration,
    subscribers: usize,
    wait: Duration,
}

fn publish<C: Channel>(ipc: &Ipc, p: PubOpts, make: fn(u64) -> C::Payload) -> Result<(), CliError>
where
    C::Payload: ZeroCopySend + Copy + ipc_schema::Stamped,
{
    let mut outbox = ipc.outbox::<C>()?;
    let start = Instant::now();
    while outbox.subscriber_count() < p.subscribers {
        if start.elapsed() > p.wait || evcatch_runtime::signals::shutdown_requested() {
            return Err(CliError::Other(format!(
                "only {} of {} subscriber(s) on `{}` after {:?}",
                outbox.subscriber_count(),
                p.subscribers,
                outbox.channel(),
                p.wait
            )));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let t0 = Instant::now();
    for i in 0..p.count {
        if evcatch_runtime::signals::shutdown_requested() {
            break;
        }
        let due = t0 + p.period.mul_f64(i as f64);
        if let Some(d) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
        outbox.publish(make(i))?;
    }
    eprintln!("published {} sample(s) on {}", outbox.published(), outbox.channel());
    Ok(())
}
