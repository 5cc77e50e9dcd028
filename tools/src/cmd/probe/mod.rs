//! `evcatch probe`: ROS-2-style tools for live channels — list them, echo samples, publish a
//! test pattern, measure rate (`hz`) and bandwidth (`bw`), record to MCAP and play it back.

mod bag;
mod rate;
mod tap;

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
    /// List the deployment's channels: publishers, subscribers, nodes and the rate heard.
    ///
    /// One row per existing channel; the rate comes from listening for `--listen` seconds
    /// (the listener is counted among the subscribers only after the counts were taken).
    List {
        /// Seconds to listen to every channel for its rate (0: no rate column).
        #[arg(long, default_value_t = 0.5)]
        listen: f64,
        /// Deployment config.
        #[arg(long, short = 'c')]
        config: Option<PathBuf>,
    },
    /// Print the samples of a channel as they arrive.
    Echo {
        /// track, prediction, command, robot_state, outcome, truth, health, swap, events, frames.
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
    /// Print the receive rate of a channel, like `ros2 topic hz`.
    ///
    /// One line per second over a sliding window: the average receive rate, the rate in data
    /// time (from `stamp.data_time_us`), and min/max/std dev of the receive interval; a last
    /// line when it stops (`--count`, `--duration`, Ctrl-C). Example:
    /// `track: average rate: 499.981 Hz  data-time rate: 1000.000 Hz  min: 1.712 ms max: 2.301 ms std dev: 0.041 ms  window: 500`
    Hz {
        #[command(flatten)]
        meter: MeterArgs,
    },
    /// Print the bandwidth of a channel, like `ros2 topic bw`.
    ///
    /// Bytes per second = mean sample size × receive rate over the sliding window; the size of
    /// an event batch is its header plus its real slice length. Example:
    /// `track: 24.00 KB/s from 500 samples  mean: 48 B min: 48 B max: 48 B  rate: 500.012 Hz`
    Bw {
        #[command(flatten)]
        meter: MeterArgs,
    },
    /// Record channels into an MCAP file (JSON messages with a JSON Schema per channel).
    ///
    /// Readable by `mcap cat --json` and Foxglove; each schema also carries the payload's
    /// binary layout. Written to FILE.partial and renamed when done, also on Ctrl-C.
    Record {
        /// Channels to record (track, prediction, …), or `all`.
        #[arg(required = true)]
        channels: Vec<String>,
        /// Output file.
        #[arg(long, short = 'o', value_name = "FILE.mcap")]
        out: PathBuf,
        /// Stop after this many seconds.
        #[arg(long)]
        duration: Option<f64>,
        /// Stop after this many messages (all channels together).
        #[arg(long, short = 'n')]
        count: Option<u64>,
        /// Deployment config.
        #[arg(long, short = 'c')]
        config: Option<PathBuf>,
    },
    /// Republish an MCAP file made by `probe record` on its channels, with its timing.
    ///
    /// The payloads are rebuilt from the JSON through the layout tables; a file that is not
    /// MCAP, is truncated, was recorded with another schema version, or holds JSON that does
    /// not fit the layout is refused before anything is published.
    Play {
        /// The recording.
        file: PathBuf,
        /// Speed factor of the recorded timing (2 = twice as fast); 0 = as fast as possible.
        #[arg(long, default_value_t = 1.0)]
        rate: f64,
        /// Start over at the end, until Ctrl-C.
        #[arg(long = "loop")]
        looped: bool,
        /// Play only these channels (default: every channel in the file).
        #[arg(long = "channel", value_name = "CHANNEL")]
        channels: Vec<String>,
        /// Wait until every played channel has this many subscribers before sending.
        #[arg(long, default_value_t = 0)]
        subscribers: usize,
        /// Give up waiting for subscribers after this many seconds.
        #[arg(long, default_value_t = 10.0)]
        wait: f64,
        /// After the last message, stay until the subscribers have gone, at most this many
        /// seconds (a reader slow to start still gets everything); 0: exit at once.
        #[arg(long, default_value_t = 1.0)]
        keep_alive: f64,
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
        /// After the last sample, stay until the subscribers have gone, at most this many
        /// seconds (a reader slow to start still gets everything); 0: exit at once.
        #[arg(long, default_value_t = 1.0)]
        keep_alive: f64,
        /// Deployment config.
        #[arg(long, short = 'c')]
        config: Option<PathBuf>,
    },
}

/// Options of `hz` and `bw`.
#[derive(clap::Args)]
pub struct MeterArgs {
    /// track, prediction, command, robot_state, outcome, truth, health, swap, events, frames.
    channel: String,
    /// Length of the sliding window, seconds.
    #[arg(long, default_value_t = 10.0)]
    window: f64,
    /// Stop after this many samples (and print the last report).
    #[arg(long, short = 'n')]
    count: Option<u64>,
    /// Stop after this many seconds without reaching `--count` (exit 1).
    #[arg(long)]
    timeout: Option<f64>,
    /// Stop after this many seconds (exit 0).
    #[arg(long)]
    duration: Option<f64>,
    /// One JSON object per report instead of text.
    #[arg(long)]
    json: bool,
    /// Deployment config.
    #[arg(long, short = 'c')]
    config: Option<PathBuf>,
}

/// One line on standard output. A closed stdout (`| head`) ends the probe quietly, as a
/// shutdown: `println!` panicked with a backtrace there.
pub(crate) fn say(line: std::fmt::Arguments<'_>) {
    use std::io::Write;
    if writeln!(std::io::stdout(), "{line}").is_err() {
        evcatch_runtime::signals::request_shutdown();
    }
}

/// Seconds from the command line, checked.
fn seconds(what: &str, s: f64) -> Result<Duration, CliError> {
    crate::cmd::seconds_arg(what, s).map_err(CliError::Usage)
}

fn meter(m: MeterArgs, report: rate::Report) -> Result<(), CliError> {
    tap::Kind::named(&m.channel)?;
    let o = rate::MeterOpts {
        window: seconds("--window", m.window)?,
        count: m.count,
        timeout: m.timeout.map(|t| seconds("--timeout", t)).transpose()?,
        duration: m.duration.map(|t| seconds("--duration", t)).transpose()?,
        json: m.json,
    };
    let ipc = tool_ipc(m.config, "probe")?;
    rate::meter(&ipc, &m.channel, report, o)
}

/// Runs a probe verb.
pub fn run(cmd: ProbeCmd) -> Result<(), CliError> {
    match cmd {
        ProbeCmd::List { listen, config } => list(config, seconds("--listen", listen)?),
        ProbeCmd::Hz { meter: m } => meter(m, rate::Report::Hz),
        ProbeCmd::Bw { meter: m } => meter(m, rate::Report::Bw),
        ProbeCmd::Record {
            channels,
            out,
            duration,
            count,
            config,
        } => {
            bag::resolve_channels(&channels)?;
            let o = bag::RecordOpts {
                out,
                duration: duration.map(|d| seconds("--duration", d)).transpose()?,
                count,
            };
            let ipc = tool_ipc(config, "probe")?;
            bag::record(&ipc, &channels, o)
        }
        ProbeCmd::Play {
            file,
            rate,
            looped,
            channels,
            subscribers,
            wait,
            keep_alive,
            config,
        } => {
            evcatch_runtime::limits::check_playback_speed(rate)
                .map_err(|m| CliError::Usage(format!("--rate: {m}")))?;
            let o = bag::PlayOpts {
                rate,
                looped,
                subscribers,
                wait: seconds("--wait", wait)?,
                keep_alive: seconds("--keep-alive", keep_alive)?,
            };
            // The whole file is read and checked before anything touches the deployment.
            let mut rec = bag::load(&file)?;
            if !channels.is_empty() {
                rec.retain(&bag::resolve_channels(&channels)?);
            }
            let ipc = tool_ipc(config, "probe")?;
            bag::play(&ipc, &rec, o)
        }
        ProbeCmd::Echo {
            channel,
            json,
            count,
            timeout,
            config,
        } => {
            let timeout = timeout.map(|t| seconds("--timeout", t)).transpose()?;
            let ipc = tool_ipc(config, "probe")?;
            let opts = EchoOpts {
                json,
                count,
                timeout,
            };
            match channel.as_str() {
                "track" => echo::<Track>(&ipc, opts),
                "prediction" => echo::<Predictions>(&ipc, opts),
                "command" => echo::<Commands>(&ipc, opts),
                "robot_state" => echo::<RobotStates>(&ipc, opts),
                "outcome" => echo::<Outcomes>(&ipc, opts),
                "truth" => echo::<TruthCh>(&ipc, opts),
                "health" => echo::<HealthCh>(&ipc, opts),
                "swap" => echo::<SwapOrders>(&ipc, opts),
                "events" => echo_events(&ipc, opts),
                "frames" => echo_frames(&ipc, opts),
                other => Err(tap::unknown_channel(other)),
            }
        }
        ProbeCmd::Pub {
            channel,
            count,
            rate,
            subscribers,
            wait,
            keep_alive,
            config,
        } => {
            evcatch_runtime::limits::check_sample_rate_hz(rate)
                .map_err(|m| CliError::Usage(format!("--rate: {m}")))?;
            let p = PubOpts {
                count,
                period: seconds("1 / --rate", 1.0 / rate)?,
                subscribers,
                wait: seconds("--wait", wait)?,
                keep_alive: seconds("--keep-alive", keep_alive)?,
            };
            let ipc = tool_ipc(config, "probe")?;
            match channel.as_str() {
                "track" => publish::<Track>(&ipc, p, crate::pattern::track),
                "prediction" => publish::<Predictions>(&ipc, p, crate::pattern::prediction),
                other => Err(CliError::Usage(format!(
                    "`probe pub` sends the test pattern on track or prediction, not `{other}`"
                ))),
            }
        }
    }
}

fn list(config: Option<PathBuf>, listen: Duration) -> Result<(), CliError> {
    let ipc = tool_ipc(config, "probe")?;
    let prefix = format!("{}/", ipc.instance());
    // Every service of the instance: a channel is a publish-subscribe service plus the event
    // service of the same name that wakes its readers.
    let mut nodes: std::collections::BTreeMap<String, usize> = Default::default();
    let mut others = vec![];
    ipc::Service::list(ipc.config(), |s| {
        let name = s.static_details.name().to_string();
        if let Some(short) = name.strip_prefix(&prefix) {
            let n = s.dynamic_details.as_ref().map_or(0, |d| d.nodes.len());
            let pattern = format!("{:?}", s.static_details.messaging_pattern());
            if pattern.starts_with("PublishSubscribe") {
                nodes.insert(short.to_string(), n);
            } else if !pattern.starts_with("Event") {
                others.push((
                    short.to_string(),
                    pattern.split('(').next().unwrap_or("").to_string(),
                    n,
                ));
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| CliError::Other(format!("cannot list services: {e:?}")))?;
    // Counts first, before this process attaches its own subscribers for the rate.
    let rows: Vec<ListRow> = nodes
        .iter()
        .map(|(name, n)| (name.clone(), tap::port_counts(&ipc, name), *n))
        .collect();
    let rates = if listen.is_zero() {
        None
    } else {
        Some(listen_rates(&ipc, &rows, listen)?)
    };
    let rate_head = if rates.is_some() {
        format!(" {:>10}", "rate")
    } else {
        String::new()
    };
    say(format_args!(
        "{:<14} {:>10} {:>11} {:>5}{rate_head}",
        "channel", "publishers", "subscribers", "nodes"
    ));
    for (i, (name, counts, n)) in rows.iter().enumerate() {
        let (p, s) = counts.map_or(("?".to_string(), "?".to_string()), |(p, s)| {
            (p.to_string(), s.to_string())
        });
        let rate = match rates.as_ref().and_then(|r| r[i]) {
            Some(hz) => format!(" {hz:>7.1} Hz"),
            None if rates.is_some() => format!(" {:>10}", "-"),
            None => String::new(),
        };
        say(format_args!("{name:<14} {p:>10} {s:>11} {n:>5}{rate}"));
    }
    for (name, pattern, n) in others {
        say(format_args!("{name:<14} ({pattern}, {n} node(s))"));
    }
    Ok(())
}

/// Listens to every known channel of `rows` for `listen`; the samples heard per second.
/// A channel of `probe list`: name, (publishers, subscribers) if it could be opened, nodes.
type ListRow = (String, Option<(usize, usize)>, usize);

fn listen_rates(
    ipc: &Ipc,
    rows: &[ListRow],
    listen: Duration,
) -> Result<Vec<Option<f64>>, CliError> {
    let taps: Vec<Option<Box<dyn tap::Tap>>> = rows
        .iter()
        .map(|(name, counts, _)| counts.and_then(|_| tap::open_tap(ipc, name).ok()))
        .collect();
    // History a late subscriber gets on connect is not part of the rate.
    for t in taps.iter().flatten() {
        t.drain(&mut |_| {})?;
    }
    let mut heard = vec![0u64; taps.len()];
    let start = Instant::now();
    let listeners: Vec<_> = taps.iter().flatten().map(|t| t.listener()).collect();
    wait_loop::run(
        &listeners,
        WaitMode::Waitset,
        Duration::from_millis(20),
        || {
            for (i, t) in taps.iter().enumerate() {
                if let Some(t) = t {
                    heard[i] += t.drain(&mut |_| {})?;
                }
            }
            Ok::<_, CliError>(if start.elapsed() >= listen {
                Flow::Stop
            } else {
                Flow::Continue
            })
        },
    )?;
    let secs = start.elapsed().as_secs_f64();
    Ok(taps
        .iter()
        .zip(heard)
        .map(|(t, n)| t.as_ref().map(|_| n as f64 / secs))
        .collect())
}

#[derive(Clone, Copy)]
struct EchoOpts {
    json: bool,
    count: Option<u64>,
    timeout: Option<Duration>,
}

/// How long `echo` waits in silence before it says that nothing arrives.
const QUIET_NOTE_AFTER: Duration = Duration::from_secs(3);

/// Runs the wait loop until `count` samples were printed, a timeout, or Ctrl-C.
fn echo_loop(
    listener: Option<&iceoryx2::port::listener::Listener<evcatch_runtime::ipc::Svc>>,
    opts: EchoOpts,
    mut drain: impl FnMut() -> Result<u64, CliError>,
) -> Result<(), CliError> {
    let start = Instant::now();
    let (mut seen, mut said) = (0, false);
    let exit = wait_loop::run(
        &[listener],
        WaitMode::Waitset,
        Duration::from_millis(20),
        || {
            seen += drain()?;
            // Like `ros2 topic echo` it waits for a publisher; but not without a word.
            if seen == 0 && !said && opts.timeout.is_none() && start.elapsed() > QUIET_NOTE_AFTER {
                eprintln!(
                    "probe: nothing received in {} s: is the deployment running with this \
                     config? (waiting; --timeout S gives up)",
                    QUIET_NOTE_AFTER.as_secs()
                );
                said = true;
            }
            if opts.count.is_some_and(|c| seen >= c) {
                return Ok(Flow::Stop);
            }
            if opts.timeout.is_some_and(|t| start.elapsed() > t) {
                return Err(CliError::Other(format!("timed out after {seen} sample(s)")));
            }
            Ok(Flow::Continue)
        },
    )?;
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
                say(format_args!("{}", serde_json::Value::Object(decode(&v))));
            } else {
                say(format_args!("{v:?}"));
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
                say(format_args!("{}", serde_json::Value::Object(j)));
            } else {
                say(format_args!("{h:?} ({} events)", events.len()));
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
                say(format_args!("{}", serde_json::Value::Object(j)));
            } else {
                say(format_args!("{f:?}"));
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
    keep_alive: Duration,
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
    eprintln!(
        "published {} sample(s) on {}",
        outbox.published(),
        outbox.channel()
    );
    if outbox.published() > 0 {
        tap::keep_alive(|| outbox.subscriber_count(), p.keep_alive);
    }
    Ok(())
}
