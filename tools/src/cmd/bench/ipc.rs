//! One-hop IPC latency: evcatch's runtime between two processes, beside iceoryx2's own
//! benchmark method (ping-pong between two pinned threads on raw iceoryx2 ports).
//!
//! Both sides are measured here, the same way: per round trip with CLOCK_MONOTONIC, one hop =
//! round trip / 2, on cores 0 and 1. iceoryx2's benchmark (benchmarks/publish-subscribe in
//! its repository) reports total time / (2 × iterations); that figure is printed as `mean`.
//! The baseline is a re-implementation of that method, not a copy of its code.

use super::report::{Row, Section};
use super::stats::{Summary, summarize};
use crate::cmd::{CliError, in_range};
use evcatch_runtime::wait_loop::{self, Flow};
use evcatch_runtime::{ConfigFile, DeploymentConfig, Ipc, WaitMode, monotonic_ns};
use iceoryx2::prelude::*;
use ipc_schema::channels::{BenchPing, BenchPong};
use ipc_schema::{PING_FILL, Ping};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::Barrier;
use std::time::{Duration, Instant};

/// Options of `evcatch bench ipc`.
#[derive(clap::Args)]
pub struct IpcArgs {
    /// Measured round trips in busy-poll mode.
    #[arg(long, default_value_t = 200_000)]
    iterations: usize,
    /// Measured round trips in WaitSet mode (each costs two wake-ups).
    #[arg(long, default_value_t = 20_000)]
    waitset_iterations: usize,
    /// Round trips discarded before measuring.
    #[arg(long, default_value_t = 2_000)]
    warmup: usize,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    json: bool,
}

/// Options of the hidden echo side.
#[derive(clap::Args)]
pub struct EchoArgs {
    /// The benchmark's temporary deployment config.
    #[arg(long)]
    config: PathBuf,
    /// busy-poll or waitset.
    #[arg(long)]
    mode: String,
    /// CPU to pin to.
    #[arg(long)]
    cpu: Option<usize>,
}

fn parse_mode(s: &str) -> Result<WaitMode, CliError> {
    match s {
        "busy-poll" => Ok(WaitMode::BusyPoll),
        "waitset" => Ok(WaitMode::Waitset),
        other => Err(CliError::Usage(format!(
            "unknown mode `{other}` (busy-poll, waitset)"
        ))),
    }
}

/// Pins the calling thread to `cpu` (ignored where the machine has fewer CPUs).
fn pin(cpu: usize) {
    // SAFETY: a zeroed cpu_set_t is valid; CPU_SET stays inside it for cpu < CPU_SETSIZE.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if cpu < libc::CPU_SETSIZE as usize {
            libc::CPU_SET(cpu, &mut set);
            let _ = libc::sched_setaffinity(0, size_of::<libc::cpu_set_t>(), &set);
        }
    }
}

/// A private iceoryx2 domain for one measurement; removed with everything in it on drop.
struct TempDomain {
    dir: PathBuf,
    config: PathBuf,
}

impl TempDomain {
    fn new(tag: &str) -> Result<Self, CliError> {
        let dir = std::env::temp_dir().join(format!("evcatch-bench-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir)
            .map_err(|e| CliError::Other(format!("{}: {e}", dir.display())))?;
        let config = dir.join("bench.toml");
        let text = format!(
            "[deployment]\ninstance = \"bench\"\niceoryx2_prefix = \"evb{}{tag}_\"\niceoryx2_root = \"{}\"\n",
            std::process::id(),
            dir.join("iox2").display()
        );
        std::fs::write(&config, text)
            .map_err(|e| CliError::Other(format!("{}: {e}", config.display())))?;
        Ok(TempDomain { dir, config })
    }

    fn load(&self) -> Result<(ConfigFile, DeploymentConfig), CliError> {
        let file = ConfigFile::load(&self.config)?;
        let dep = file.section("deployment")?;
        Ok((file, dep))
    }

    fn iceoryx2_config(&self) -> Result<iceoryx2::config::Config, CliError> {
        let (file, dep) = self.load()?;
        Ok(evcatch_runtime::ipc::iceoryx2_config(&file, &dep)?)
    }
}

impl Drop for TempDomain {
    fn drop(&mut self) {
        if let Ok(c) = self.iceoryx2_config() {
            let _ = Ipc::cleanup_domain(&c, None);
        }
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn ping(sequence: u64) -> Ping {
    Ping {
        sequence,
        fill: [0xA5; PING_FILL],
        ..Default::default()
    }
}

/// The echo process: answers every ping on the pong channel until told to stop.
pub fn echo(a: EchoArgs) -> Result<(), CliError> {
    let mode = parse_mode(&a.mode)?;
    if let Some(cpu) = a.cpu {
        pin(cpu);
    }
    let file = ConfigFile::load(&a.config)?;
    let dep: DeploymentConfig = file.section("deployment")?;
    evcatch_runtime::signals::install().map_err(CliError::Other)?;
    let ipc = Ipc::new(&file, &dep, &format!("bench-echo-{}", std::process::id()))?;
    let pings = ipc.inbox_for::<BenchPing>(mode)?;
    let mut pongs = ipc.outbox::<BenchPong>()?;
    let parent = std::os::unix::process::parent_id();
    let mut idle_polls = 0u64;
    wait_loop::run(&[pings.listener()], mode, Duration::from_millis(50), || {
        while let Some(p) = pings.receive()? {
            if p.sequence == u64::MAX {
                return Ok(Flow::Stop);
            }
            pongs.publish(p)?;
            idle_polls = 0;
        }
        idle_polls += 1;
        // Never outlive the benchmark: stop when the parent is gone.
        if idle_polls % 1_000_000 == 1 && std::os::unix::process::parent_id() != parent {
            return Ok(Flow::Stop);
        }
        Ok::<_, CliError>(Flow::Continue)
    })?;
    Ok(())
}

/// Reaps the echo child on every path out of a measurement.
struct EchoChild(Child);

impl Drop for EchoChild {
    fn drop(&mut self) {
        let deadline = Instant::now() + Duration::from_secs(2);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.0.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// evcatch: `Outbox::publish` / `Inbox::receive` between this process and an echo process.
fn measure_evcatch(mode: WaitMode, iterations: usize, warmup: usize) -> Result<Vec<f64>, CliError> {
    let domain = TempDomain::new(if mode == WaitMode::BusyPoll {
        "eb"
    } else {
        "ew"
    })?;
    let exe = std::env::current_exe().map_err(|e| CliError::Other(e.to_string()))?;
    let mode_name = if mode == WaitMode::BusyPoll {
        "busy-poll"
    } else {
        "waitset"
    };
    let (file, dep) = domain.load()?;
    let ipc = Ipc::new(&file, &dep, &format!("bench-ping-{}", std::process::id()))?;
    let mut pings = ipc.outbox::<BenchPing>()?;
    let pongs = ipc.inbox_for::<BenchPong>(mode)?;
    let child = Command::new(exe)
        .args([
            "bench", "ipc-echo", "--mode", mode_name, "--cpu", "1", "--config",
        ])
        .arg(&domain.config)
        .stdin(Stdio::null())
        .spawn()
        .map_err(|e| CliError::Other(format!("cannot start the echo process: {e}")))?;
    let mut child = EchoChild(child);
    pin(0);

    // Handshake: ping until the echo answers (its ports connect asynchronously).
    let start = Instant::now();
    loop {
        if start.elapsed() > Duration::from_secs(10) {
            return Err(CliError::Other(
                "the echo process did not answer within 10 s".into(),
            ));
        }
        if let Ok(Some(status)) = child.0.try_wait() {
            return Err(CliError::Other(format!(
                "the echo process exited ({status})"
            )));
        }
        pings.publish(ping(0))?;
        std::thread::sleep(Duration::from_millis(2));
        if pongs.drain(|_| {})? > 0 {
            break;
        }
    }

    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<evcatch_runtime::ipc::Svc>()
        .map_err(|e| CliError::Other(format!("WaitSet: {e:?}")))?;
    let _guard = match pongs.listener() {
        Some(l) => Some(
            waitset
                .attach_notification(l)
                .map_err(|e| CliError::Other(format!("WaitSet attach: {e:?}")))?,
        ),
        None => None,
    };
    pongs.clear_notifications();

    let mut out = Vec::with_capacity(iterations);
    for i in 0..(warmup + iterations) as u64 {
        let seq = i + 1;
        let t0 = monotonic_ns();
        pings.publish(ping(seq))?;
        let deadline = Instant::now() + Duration::from_secs(2);
        loop {
            if mode == WaitMode::Waitset {
                waitset
                    .wait_and_process_once_with_timeout(
                        |_| CallbackProgression::Continue,
                        Duration::from_millis(200),
                    )
                    .map_err(|e| CliError::Other(format!("WaitSet wait: {e:?}")))?;
                pongs.clear_notifications();
            }
            match pongs.receive()? {
                Some(p) if p.sequence == seq => break,
                Some(_) => {}
                None if Instant::now() > deadline => {
                    return Err(CliError::Other(format!(
                        "round trip {seq} lost (no answer within 2 s)"
                    )));
                }
                None => {}
            }
        }
        let rtt = monotonic_ns() - t0;
        if i as usize >= warmup {
            out.push(rtt as f64 / 2.0);
        }
    }
    pings.publish(ping(u64::MAX))?;
    drop(child);
    Ok(out)
}

fn err(what: &str, e: &dyn std::fmt::Debug) -> CliError {
    CliError::Other(format!("baseline {what}: {e:?}"))
}

fn waitset() -> Result<WaitSet<ipc::Service>, CliError> {
    WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| err("waitset", &e))
}

type RawPubSub =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [u8], ()>;
type RawEvent = iceoryx2::service::port_factory::event::PortFactory<ipc::Service>;

/// One side of the baseline ping-pong: raw iceoryx2 ports, no evcatch code.
struct Peer {
    tx: iceoryx2::port::publisher::Publisher<ipc::Service, [u8], ()>,
    rx: iceoryx2::port::subscriber::Subscriber<ipc::Service, [u8], ()>,
    notify: iceoryx2::port::notifier::Notifier<ipc::Service>,
    listen: iceoryx2::port::listener::Listener<ipc::Service>,
}

/// Bytes per baseline sample: the size of evcatch's `Ping`.
const SIZE: usize = size_of::<Ping>();

impl Peer {
    fn new(
        out: &RawPubSub,
        out_ev: &RawEvent,
        inp: &RawPubSub,
        inp_ev: &RawEvent,
    ) -> Result<Self, CliError> {
        Ok(Peer {
            tx: out
                .publisher_builder()
                .initial_max_slice_len(SIZE)
                .create()
                .map_err(|e| err("publisher", &e))?,
            rx: inp
                .subscriber_builder()
                .create()
                .map_err(|e| err("subscriber", &e))?,
            notify: out_ev
                .notifier_builder()
                .create()
                .map_err(|e| err("notifier", &e))?,
            listen: inp_ev
                .listener_builder()
                .create()
                .map_err(|e| err("listener", &e))?,
        })
    }

    fn send(&self, mode: WaitMode) -> Result<(), CliError> {
        let sample = self
            .tx
            .loan_slice_uninit(SIZE)
            .map_err(|e| err("loan", &e))?;
        sample
            .write_from_fn(|_| 0u8)
            .send()
            .map_err(|e| err("send", &e))?;
        if mode == WaitMode::Waitset {
            self.notify.notify().map_err(|e| err("notify", &e))?;
        }
        Ok(())
    }

    fn receive(&self, ws: &WaitSet<ipc::Service>, mode: WaitMode) -> Result<(), CliError> {
        loop {
            if mode == WaitMode::Waitset {
                ws.wait_and_process_once_with_timeout(
                    |_| CallbackProgression::Continue,
                    Duration::from_millis(200),
                )
                .map_err(|e| err("wait", &e))?;
                let _ = self.listen.try_wait(|_| {});
            }
            if self.rx.receive().map_err(|e| err("receive", &e))?.is_some() {
                return Ok(());
            }
        }
    }
}

/// iceoryx2's method: raw `[u8]` publish-subscribe (history 0, buffer 1, safe overflow) between
/// two threads pinned to cores 0 and 1; in WaitSet mode each send is followed by an event
/// notification and the receiver sleeps in a WaitSet, as evcatch's services do.
fn measure_iceoryx2(
    mode: WaitMode,
    iterations: usize,
    warmup: usize,
) -> Result<(Vec<f64>, f64), CliError> {
    let domain = TempDomain::new(if mode == WaitMode::BusyPoll {
        "ib"
    } else {
        "iw"
    })?;
    let config = domain.iceoryx2_config()?;
    let node = NodeBuilder::new()
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| CliError::Other(format!("node: {e:?}")))?;
    let make = |name: &str| -> Result<_, CliError> {
        let sn = ServiceName::new(name).map_err(|e| err("name", &e))?;
        let ps = node
            .service_builder(&sn)
            .publish_subscribe::<[u8]>()
            .max_publishers(1)
            .max_subscribers(1)
            .history_size(0)
            .subscriber_max_buffer_size(1)
            .enable_safe_overflow(true)
            .create()
            .map_err(|e| err("service", &e))?;
        let ev = node
            .service_builder(&sn)
            .event()
            .create()
            .map_err(|e| err("event", &e))?;
        Ok((ps, ev))
    };
    let (a2b, a2b_ev) = make("a2b")?;
    let (b2a, b2a_ev) = make("b2a")?;
    let total = warmup + iterations;
    let startup = Barrier::new(2);

    let result = std::thread::scope(|s| -> Result<(Vec<f64>, f64), CliError> {
        let responder = s.spawn(|| -> Result<(), CliError> {
            pin(1);
            let peer = Peer::new(&b2a, &b2a_ev, &a2b, &a2b_ev)?;
            let ws = waitset()?;
            let _g = ws
                .attach_notification(&peer.listen)
                .map_err(|e| err("attach", &e))?;
            startup.wait();
            for _ in 0..total {
                peer.receive(&ws, mode)?;
                peer.send(mode)?;
            }
            Ok(())
        });

        pin(0);
        let peer = Peer::new(&a2b, &a2b_ev, &b2a, &b2a_ev)?;
        let ws = waitset()?;
        let _g = ws
            .attach_notification(&peer.listen)
            .map_err(|e| err("attach", &e))?;
        startup.wait();
        // Both threads' ports exist now; give the connections a moment to be established.
        std::thread::sleep(Duration::from_millis(20));
        let mut out = Vec::with_capacity(iterations);
        let mut measured_start = 0;
        for i in 0..total {
            if i == warmup {
                measured_start = monotonic_ns();
            }
            let t0 = monotonic_ns();
            peer.send(mode)?;
            peer.receive(&ws, mode)?;
            if i >= warmup {
                out.push((monotonic_ns() - t0) as f64 / 2.0);
            }
        }
        let mean = (monotonic_ns() - measured_start) as f64 / (2.0 * iterations as f64);
        responder
            .join()
            .map_err(|_| CliError::Other("baseline responder panicked".into()))??;
        Ok((out, mean))
    });
    drop(node);
    result
}

/// One mode's comparison: evcatch's runtime beside iceoryx2's method, same clock, same cores.
#[derive(serde::Serialize)]
struct ModeResult {
    mode: &'static str,
    iterations: usize,
    evcatch: Summary,
    iceoryx2_method: Summary,
    /// iceoryx2's own figure: total time / (2 × iterations).
    iceoryx2_method_total_mean_ns: f64,
    ratio_p50: f64,
    ratio_p99: f64,
}

impl IpcArgs {
    /// The shorter settings of `bench all`: a quarter of the busy-poll and half of the
    /// WaitSet round trips still give thousands of samples beyond the p99 rank, and the
    /// whole IPC part then takes seconds instead of tens of seconds on a loaded machine.
    pub(super) fn quick() -> Self {
        IpcArgs {
            iterations: 50_000,
            waitset_iterations: 10_000,
            warmup: 1_000,
            json: false,
        }
    }
}

/// Restores the calling thread's CPU affinity on drop. The measurement pins this thread to
/// core 0; without this, everything `bench all` runs afterwards — and every process it
/// spawns, which inherits the mask — would be confined to that one core.
struct AffinityGuard(Option<libc::cpu_set_t>);

impl AffinityGuard {
    fn save() -> Self {
        // SAFETY: a zeroed cpu_set_t is valid and sched_getaffinity writes at most its size.
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            let ok = libc::sched_getaffinity(0, size_of::<libc::cpu_set_t>(), &mut set) == 0;
            AffinityGuard(ok.then_some(set))
        }
    }
}

impl Drop for AffinityGuard {
    fn drop(&mut self) {
        if let Some(set) = &self.0 {
            // SAFETY: `set` is the mask read by sched_getaffinity for this thread.
            let _ = unsafe { libc::sched_setaffinity(0, size_of::<libc::cpu_set_t>(), set) };
        }
    }
}

/// Runs both modes, both sides.
fn measure(a: &IpcArgs) -> Result<Vec<ModeResult>, CliError> {
    let _affinity = AffinityGuard::save();
    let mut rows = vec![];
    for (mode, name, n) in [
        (WaitMode::BusyPoll, "busy-poll", a.iterations),
        (WaitMode::Waitset, "waitset", a.waitset_iterations),
    ] {
        if n == 0 {
            return Err(CliError::Usage("iterations must be > 0".into()));
        }
        eprintln!("bench ipc: {name}: evcatch, {n} round trips …");
        let mut ours = measure_evcatch(mode, n, a.warmup)?;
        eprintln!("bench ipc: {name}: iceoryx2 method, {n} round trips …");
        let (mut base, base_mean) = measure_iceoryx2(mode, n, a.warmup)?;
        let ours = summarize(&mut ours);
        let base = summarize(&mut base);
        rows.push(ModeResult {
            mode: name,
            iterations: n,
            ratio_p50: ours.p50_ns / base.p50_ns,
            ratio_p99: ours.p99_ns / base.p99_ns,
            evcatch: ours,
            iceoryx2_method: base,
            iceoryx2_method_total_mean_ns: base_mean,
        });
    }
    Ok(rows)
}

/// The target of the comparison: evcatch's runtime adds at most 50 % to iceoryx2's own
/// one-hop latency.
const MAX_RATIO_P50: f64 = 1.5;

/// The report rows: p50 (with the target) and p99 of each mode, in µs.
fn rows(results: &[ModeResult]) -> Vec<Row> {
    let mut out = vec![];
    for r in results {
        let mode = if r.mode == "waitset" {
            "WaitSet"
        } else {
            "busy-poll"
        };
        let what = format!(
            "IPC one hop, {}-byte sample, 2 processes, {mode}, {} trips",
            size_of::<Ping>(),
            r.iterations
        );
        out.push(
            Row::new(
                "Foundation",
                format!("{what}: p50"),
                r.evcatch.p50_ns / 1e3,
                "µs",
            )
            .vs(
                "iceoryx2 method (2 threads) p50",
                r.iceoryx2_method.p50_ns / 1e3,
            )
            .target(
                format!("ratio ≤ {MAX_RATIO_P50}"),
                r.ratio_p50 <= MAX_RATIO_P50,
            ),
        );
        out.push(
            Row::new(
                "Foundation",
                format!("{what}: p99"),
                r.evcatch.p99_ns / 1e3,
                "µs",
            )
            .vs("iceoryx2 method p99", r.iceoryx2_method.p99_ns / 1e3),
        );
    }
    out
}

/// Measures with `a` and returns the rows of the combined report.
pub(super) fn collect(a: &IpcArgs) -> Result<Section, CliError> {
    Ok(Section {
        rows: rows(&measure(a)?),
        skipped: vec![],
    })
}

/// Runs both modes, both sides, and prints the comparison.
pub fn run(a: IpcArgs) -> Result<(), CliError> {
    in_range("--iterations", a.iterations, 1..=100_000_000)?;
    in_range("--waitset-iterations", a.waitset_iterations, 1..=10_000_000)?;
    in_range("--warmup", a.warmup, 0..=10_000_000)?;
    evcatch_runtime::logging::init("warn", "bench");
    let rows = measure(&a)?;
    if a.json {
        println!(
            "{}",
            serde_json::json!({ "bench": "ipc", "sample_bytes": size_of::<Ping>(), "rows": rows })
        );
        return Ok(());
    }
    println!(
        "one hop (round trip / 2), {}-byte sample, cores 0 and 1; times in µs",
        size_of::<Ping>()
    );
    println!(
        "{:<10} {:>9} | {:>9} {:>9} {:>9} | {:>9} {:>9} {:>9} | {:>9} {:>9}",
        "mode",
        "trips",
        "evcatch",
        "p99",
        "mean",
        "iox2-way",
        "p99",
        "mean",
        "ratio p50",
        "ratio p99"
    );
    for r in &rows {
        println!(
            "{:<10} {:>9} | {:>9.2} {:>9.2} {:>9.2} | {:>9.2} {:>9.2} {:>9.2} | {:>9.2} {:>9.2}",
            r.mode,
            r.iterations,
            r.evcatch.p50_ns / 1e3,
            r.evcatch.p99_ns / 1e3,
            r.evcatch.mean_ns / 1e3,
            r.iceoryx2_method.p50_ns / 1e3,
            r.iceoryx2_method.p99_ns / 1e3,
            r.iceoryx2_method_total_mean_ns / 1e3,
            r.ratio_p50,
            r.ratio_p99
        );
    }
    println!(
        "target: ratio p50 ≤ 1.5 (evcatch's runtime adds ≤ 50 % to iceoryx2's own one-hop latency)"
    );
    Ok(())
}
