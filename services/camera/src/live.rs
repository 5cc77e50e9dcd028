//! Live input: the AEDAT 4.0 network stream that DV's network outputs and dv-processing's
//! `NetworkWriter` serve, over TCP or a Unix socket.
//!
//! `LiveReceiver` runs one thread that connects, decodes with the AEDAT 4.0 file reader's own
//! decoder (`Aedat4Reader::stream`), and hands over one message per packet. A server that goes
//! away, cannot be reached, falls silent or sends garbage is counted, logged and connected to
//! again with exponential back-off, forever: a camera service never exits for it. Times are the
//! sensor's own (µs, DV: since the Unix epoch), so a reconnection shows as a gap in data time,
//! which the tracker takes as the end of any trajectory.
//!
//! A USB camera (feature `usb`) is read by the same thread and loop: opened, read buffer by
//! buffer, and opened again with the same back-off when it fails (`LiveInput::Usb`).
//!
//! `LiveBatcher` is the pure part: it turns the packets into time-ordered event batches.

use crate::config::{NetworkAddress, NetworkConfig};
use crate::formats::aedat4::{Aedat4Reader, StreamInfo};
use crate::formats::{EventReader, SensorSize};
use ipc_schema::Event;
use std::io::Read;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// What the receiving thread hands over.
#[derive(Debug)]
pub enum LiveMsg {
    /// A connection was made and its header read.
    Connected {
        /// The streams the server describes.
        streams: Vec<StreamInfo>,
        /// The id of the event stream whose events follow.
        event_stream: i32,
        /// Its sensor size.
        sensor: SensorSize,
    },
    /// The events of one packet, in the sensor's time base.
    Events(Vec<Event>),
    /// The connection was lost (or could not be made) for the reason given; reconnecting.
    Lost(String),
}

/// Counts kept by the receiving thread.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LiveStats {
    /// Connections made (header read).
    pub connections: u64,
    /// Attempts that found no server (refused, unreachable, timed out).
    pub connect_failures: u64,
    /// Connections the server closed, or that fell silent past the idle timeout.
    pub lost: u64,
    /// Connections dropped for bytes that are not an AEDAT 4.0 stream.
    pub garbage: u64,
    /// Events received.
    pub events: u64,
    /// Bytes received on connections whose header was read.
    pub bytes: u64,
}

/// A socket of either kind, so the owner can shut it down to wake a blocked read.
enum Conn {
    Tcp(std::net::TcpStream),
    #[cfg(unix)]
    Unix(std::os::unix::net::UnixStream),
}

impl Conn {
    fn shutdown(&self) {
        let _ = match self {
            Conn::Tcp(s) => s.shutdown(std::net::Shutdown::Both),
            #[cfg(unix)]
            Conn::Unix(s) => s.shutdown(std::net::Shutdown::Both),
        };
    }
}

/// Connects to `addr` within `timeout`, reads time out after `idle`. Returns the stream to read
/// and a second handle to the same socket (for shutting it down).
fn connect(
    addr: &NetworkAddress,
    timeout: Duration,
    idle: Duration,
) -> std::io::Result<(Box<dyn Read + Send>, Conn)> {
    match addr {
        NetworkAddress::Tcp { host, port } => {
            use std::net::ToSocketAddrs;
            let mut last = None;
            for a in (host.as_str(), *port).to_socket_addrs()? {
                match std::net::TcpStream::connect_timeout(&a, timeout) {
                    Ok(s) => {
                        s.set_read_timeout(Some(idle))?;
                        // Packets are small and latency matters more than throughput.
                        s.set_nodelay(true)?;
                        let handle = s.try_clone()?;
                        return Ok((Box::new(QuickAck(s)), Conn::Tcp(handle)));
                    }
                    Err(e) => last = Some(e),
                }
            }
            Err(last.unwrap_or_else(|| std::io::Error::other("the host name resolves to nothing")))
        }
        #[cfg(unix)]
        NetworkAddress::Unix(path) => {
            let s = std::os::unix::net::UnixStream::connect(path)?;
            s.set_read_timeout(Some(idle))?;
            let handle = s.try_clone()?;
            Ok((Box::new(s), Conn::Unix(handle)))
        }
        #[cfg(not(unix))]
        NetworkAddress::Unix(_) => Err(std::io::Error::other(
            "Unix sockets are not available on this platform",
        )),
    }
}

/// A TCP stream that asks Linux to acknowledge at once before every read. DV and
/// dv-processing write each packet as a small header and a body without TCP_NODELAY, so Nagle's
/// algorithm on the server holds the body until the header is acknowledged, and a delayed ACK
/// here (up to 40 ms) would add that much to every packet's latency.
struct QuickAck(std::net::TcpStream);

impl Read for QuickAck {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        #[cfg(target_os = "linux")]
        {
            use std::os::fd::AsRawFd;
            let on: libc::c_int = 1;
            // SAFETY: a valid socket descriptor and a c_int option of the right size; a failure
            // only costs latency, so its result is ignored.
            unsafe {
                libc::setsockopt(
                    self.0.as_raw_fd(),
                    libc::IPPROTO_TCP,
                    libc::TCP_QUICKACK,
                    (&on as *const libc::c_int).cast(),
                    size_of::<libc::c_int>() as libc::socklen_t,
                )
            };
        }
        self.0.read(buf)
    }
}

/// Counts the bytes read through it (for the stats), without a lock per read.
struct Counted<R> {
    inner: R,
    bytes: Arc<std::sync::atomic::AtomicU64>,
}

impl<R: Read> Read for Counted<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.bytes.fetch_add(n as u64, Ordering::Relaxed);
        Ok(n)
    }
}

/// What a live receiver reads.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LiveInput {
    /// An AEDAT 4.0 network stream.
    Network(NetworkAddress),
    /// A USB camera (`usb:` selector text; feature `usb`).
    Usb(String),
}

impl std::fmt::Display for LiveInput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LiveInput::Network(a) => a.fmt(f),
            LiveInput::Usb(s) => write!(f, "usb:{s}"),
        }
    }
}

/// Receives a live stream on a thread of its own; dropping it stops the thread.
pub struct LiveReceiver {
    rx: Receiver<LiveMsg>,
    stop: Arc<AtomicBool>,
    conn: Arc<Mutex<Option<Conn>>>,
    stats: Arc<Mutex<LiveStats>>,
    bytes: Arc<std::sync::atomic::AtomicU64>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl std::fmt::Debug for LiveReceiver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveReceiver")
            .field("stats", &self.stats())
            .finish_non_exhaustive()
    }
}

/// Packets buffered between the receiving thread and its consumer. The thread blocks when the
/// consumer falls this far behind (the server then buffers, and DV drops what it must).
const QUEUE_PACKETS: usize = 1024;

impl LiveReceiver {
    /// Starts receiving from `addr`.
    pub fn start(addr: NetworkAddress, cfg: NetworkConfig) -> Self {
        Self::start_input(LiveInput::Network(addr), cfg)
    }

    /// Starts receiving from `input`.
    pub fn start_input(input: LiveInput, cfg: NetworkConfig) -> Self {
        let (tx, rx) = std::sync::mpsc::sync_channel(QUEUE_PACKETS);
        let stop = Arc::new(AtomicBool::new(false));
        let conn = Arc::new(Mutex::new(None));
        let stats = Arc::new(Mutex::new(LiveStats::default()));
        let bytes = Arc::new(std::sync::atomic::AtomicU64::new(0));
        let worker = Worker {
            addr: input,
            cfg,
            tx,
            stop: stop.clone(),
            conn: conn.clone(),
            stats: stats.clone(),
            bytes: bytes.clone(),
        };
        let thread = std::thread::Builder::new()
            .name("live-aedat4".into())
            .spawn(move || worker.run())
            .ok();
        LiveReceiver {
            rx,
            stop,
            conn,
            stats,
            bytes,
            thread,
        }
    }

    /// The next message, waiting at most `timeout`; `None` when nothing came (or the thread
    /// could not be started).
    pub fn recv_timeout(&self, timeout: Duration) -> Option<LiveMsg> {
        self.rx.recv_timeout(timeout).ok()
    }

    /// The next message if one is waiting.
    pub fn try_recv(&self) -> Option<LiveMsg> {
        self.rx.try_recv().ok()
    }

    /// Counts so far.
    pub fn stats(&self) -> LiveStats {
        let mut s = self.stats.lock().map(|s| *s).unwrap_or_default();
        s.bytes = self.bytes.load(Ordering::Relaxed);
        s
    }

    /// Stops the thread and waits for it.
    pub fn stop(mut self) -> LiveStats {
        self.halt();
        self.stats()
    }

    fn halt(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Ok(c) = self.conn.lock()
            && let Some(c) = c.as_ref()
        {
            c.shutdown();
        }
        // Unblock a send waiting for room.
        while self.rx.try_recv().is_ok() {}
        if let Some(t) = self.thread.take() {
            while !t.is_finished() {
                while self.rx.try_recv().is_ok() {}
                std::thread::sleep(Duration::from_millis(2));
            }
            let _ = t.join();
        }
    }
}

impl Drop for LiveReceiver {
    fn drop(&mut self) {
        self.halt();
    }
}

struct Worker {
    addr: LiveInput,
    cfg: NetworkConfig,
    tx: SyncSender<LiveMsg>,
    stop: Arc<AtomicBool>,
    conn: Arc<Mutex<Option<Conn>>>,
    stats: Arc<Mutex<LiveStats>>,
    bytes: Arc<std::sync::atomic::AtomicU64>,
}

/// The wait before the next connection: `min` after one that delivered events, doubling up to
/// `max` while connections fail (cannot connect, or end before any event).
#[derive(Debug, Clone)]
struct Backoff {
    min: Duration,
    max: Duration,
    next: Duration,
    failures_in_a_row: u64,
}

impl Backoff {
    fn new(min: Duration, max: Duration) -> Self {
        Backoff {
            min,
            max,
            next: min,
            failures_in_a_row: 0,
        }
    }

    /// The wait after a connection ended; `delivered`: it brought events.
    fn after(&mut self, delivered: bool) -> Duration {
        if delivered {
            self.next = self.min;
            self.failures_in_a_row = 0;
        } else {
            self.failures_in_a_row += 1;
        }
        let wait = self.next;
        self.next = (self.next * 2).min(self.max.max(self.min));
        wait
    }
}

/// How one connection ended.
enum End {
    /// Stop was asked for, or the consumer is gone.
    Stop,
    /// Reconnect after the back-off; the text says why, the flag whether the connection
    /// delivered events (which resets the back-off: a header followed by garbage or nothing
    /// does not, or a broken server is asked again every `reconnect_min_ms` for ever).
    Retry(String, bool),
}

impl Worker {
    fn count(&self, f: impl FnOnce(&mut LiveStats)) {
        if let Ok(mut s) = self.stats.lock() {
            f(&mut s);
        }
    }

    /// Sends `msg`, waiting for room but not past a stop request.
    fn send(&self, mut msg: LiveMsg) -> bool {
        loop {
            match self.tx.try_send(msg) {
                Ok(()) => return true,
                Err(TrySendError::Disconnected(_)) => return false,
                Err(TrySendError::Full(m)) => {
                    if self.stop.load(Ordering::SeqCst) {
                        return false;
                    }
                    msg = m;
                    std::thread::sleep(Duration::from_micros(200));
                }
            }
        }
    }

    /// Sleeps `d` in small steps; false when stopped meanwhile.
    fn pause(&self, d: Duration) -> bool {
        let until = Instant::now() + d;
        while Instant::now() < until {
            if self.stop.load(Ordering::SeqCst) {
                return false;
            }
            std::thread::sleep(Duration::from_millis(10).min(d));
        }
        !self.stop.load(Ordering::SeqCst)
    }

    fn run(self) {
        let mut backoff = Backoff::new(
            Duration::from_millis(self.cfg.reconnect_min_ms),
            Duration::from_millis(self.cfg.reconnect_max_ms),
        );
        while !self.stop.load(Ordering::SeqCst) {
            match self.connection() {
                End::Stop => return,
                End::Retry(why, delivered) => {
                    let wait = backoff.after(delivered);
                    let failures_in_a_row = backoff.failures_in_a_row;
                    // One line per loss; while nothing answers, the first failure and then
                    // every 20th, so a camera left off does not flood the log.
                    if failures_in_a_row <= 1 || failures_in_a_row.is_multiple_of(20) {
                        tracing::warn!(
                            address = %self.addr,
                            retry_in_ms = wait.as_millis() as u64,
                            failures_in_a_row,
                            "live stream: {why}"
                        );
                    }
                    if !self.send(LiveMsg::Lost(why)) || !self.pause(wait) {
                        return;
                    }
                }
            }
        }
    }

    /// One connection: connect, read the header, forward packets until it ends.
    fn connection(&self) -> End {
        let addr = match &self.addr {
            LiveInput::Network(a) => a,
            LiveInput::Usb(selector) => return self.usb_session(selector),
        };
        let idle = Duration::from_millis(self.cfg.idle_timeout_ms);
        let (input, handle) = match connect(addr, Duration::from_secs(2), idle) {
            Ok(c) => c,
            Err(e) => {
                self.count(|s| s.connect_failures += 1);
                return End::Retry(format!("cannot connect: {e}"), false);
            }
        };
        if let Ok(mut c) = self.conn.lock() {
            *c = Some(handle);
        }
        // A stop asked for while connecting found no socket to shut down: honour it here.
        if self.stop.load(Ordering::SeqCst) {
            if let Ok(mut c) = self.conn.lock()
                && let Some(c) = c.take()
            {
                c.shutdown();
            }
            return End::Stop;
        }
        let end = self.read_stream(input);
        if let Ok(mut c) = self.conn.lock()
            && let Some(c) = c.take()
        {
            c.shutdown();
        }
        end
    }

    fn read_stream(&self, input: Box<dyn Read + Send>) -> End {
        let input = Counted {
            inner: input,
            bytes: self.bytes.clone(),
        };
        let mut reader = match Aedat4Reader::stream(Box::new(input)) {
            Ok(r) => r,
            Err(e) => return self.failed(e, true),
        };
        let Some(sensor) = reader.sensor() else {
            self.count(|s| s.garbage += 1);
            return End::Retry(
                "the stream's event stream declares no sensor size".into(),
                false,
            );
        };
        self.count(|s| s.connections += 1);
        tracing::info!(address = %self.addr, width = sensor.width, height = sensor.height, "live stream connected");
        let hello = LiveMsg::Connected {
            streams: reader.streams().to_vec(),
            event_stream: reader.event_stream(),
            sensor,
        };
        if !self.send(hello) {
            return End::Stop;
        }
        let mut delivered = false;
        loop {
            let mut events = Vec::new();
            match reader.read_events(&mut events, 1 << 16) {
                Ok(0) => {
                    if self.stop.load(Ordering::SeqCst) {
                        return End::Stop;
                    }
                    self.count(|s| s.lost += 1);
                    return End::Retry("the server closed the connection".into(), delivered);
                }
                Ok(n) => {
                    delivered = true;
                    self.count(|s| s.events += n as u64);
                    if !self.send(LiveMsg::Events(events)) {
                        return End::Stop;
                    }
                }
                Err(e) => {
                    return match self.failed(e, false) {
                        End::Retry(why, _) => End::Retry(why, delivered),
                        stop => stop,
                    };
                }
            }
        }
    }

    /// One opening of a USB camera: open, then forward its buffers until it fails.
    #[cfg(feature = "usb")]
    fn usb_session(&self, selector: &str) -> End {
        let selector = match crate::usb::UsbSelector::parse(selector) {
            Ok(s) => s,
            Err(e) => return End::Retry(e, false),
        };
        let mut cam = match crate::usb::UsbCamera::open(&selector) {
            Ok(c) => c,
            Err(e) => {
                self.count(|s| s.connect_failures += 1);
                return End::Retry(e, false);
            }
        };
        self.count(|s| s.connections += 1);
        let sensor = cam.sensor();
        tracing::info!(
            camera = cam.name(),
            width = sensor.width,
            height = sensor.height,
            "USB camera open"
        );
        let hello = LiveMsg::Connected {
            streams: vec![StreamInfo {
                id: 0,
                type_id: "EVTS".into(),
                sensor: Some(sensor),
                source: cam.name().to_string(),
                name: "usb".into(),
            }],
            event_stream: 0,
            sensor,
        };
        if !self.send(hello) {
            return End::Stop;
        }
        while !self.stop.load(Ordering::SeqCst) {
            let mut events = Vec::new();
            if let Err(e) = cam.read(Duration::from_millis(50), &mut events) {
                self.count(|s| s.lost += 1);
                return End::Retry(e, true);
            }
            if !events.is_empty() {
                self.count(|s| s.events += events.len() as u64);
                if !self.send(LiveMsg::Events(events)) {
                    return End::Stop;
                }
            }
        }
        End::Stop
    }

    /// Without the `usb` feature the configuration check refuses `usb:` before this runs.
    #[cfg(not(feature = "usb"))]
    fn usb_session(&self, selector: &str) -> End {
        End::Retry(crate::config::usb_refusal(selector), false)
    }

    /// A decoding error: a stop (the socket was shut down on purpose), a lost link (I/O,
    /// silence, a cut packet) or garbage.
    fn failed(&self, e: crate::formats::FormatError, in_header: bool) -> End {
        use crate::formats::FormatErrorKind as K;
        if self.stop.load(Ordering::SeqCst) {
            return End::Stop;
        }
        let lost = matches!(e.kind, K::Io | K::Truncated);
        if lost {
            self.count(|s| s.lost += 1);
        } else {
            self.count(|s| s.garbage += 1);
        }
        let what = if in_header { "header: " } else { "" };
        let why = if lost {
            format!("the connection was lost ({what}{e})")
        } else {
            format!("the server sent bytes that are not an AEDAT 4.0 stream ({what}{e})")
        };
        End::Retry(why, false)
    }
}

/// Turns packets into event batches of at most `batch_us` of data time each, keeping data time
/// monotonic: events older than the newest one already batched are dropped and counted.
#[derive(Debug, Clone)]
pub struct LiveBatcher {
    batch_us: i64,
    newest: i64,
    dropped: u64,
}

/// One batch: events with `first_time_us <= t <= last_time_us`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LiveBatch {
    /// Start of the data time the batch covers, µs.
    pub first_time_us: i64,
    /// End of the data time covered: the batch window's end, or for the newest batch of a
    /// packet its last event (later events may still come for the rest of the window).
    pub last_time_us: i64,
}

impl LiveBatcher {
    /// Batches of `batch_us` (> 0) of data time.
    pub fn new(batch_us: i64) -> Self {
        LiveBatcher {
            batch_us: batch_us.max(1),
            newest: i64::MIN,
            dropped: 0,
        }
    }

    /// Events dropped for going back in time.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Splits `events` (one packet, in arrival order) at window boundaries and calls `emit`
    /// for each non-empty part, oldest first. Events going back in time are dropped first.
    pub fn push<E>(
        &mut self,
        events: &mut Vec<Event>,
        mut emit: impl FnMut(LiveBatch, &[Event]) -> Result<(), E>,
    ) -> Result<(), E> {
        let mut newest = self.newest;
        let before = events.len();
        events.retain(|e| {
            let keep = e.t_us >= newest;
            if keep {
                newest = e.t_us;
            }
            keep
        });
        self.dropped += (before - events.len()) as u64;
        let mut rest = &events[..];
        while let Some(first) = rest.first() {
            let start = first.t_us - first.t_us.rem_euclid(self.batch_us);
            let end = start.saturating_add(self.batch_us);
            let n = rest.partition_point(|e| e.t_us < end);
            let (part, tail) = rest.split_at(n);
            let last_time_us = if tail.is_empty() {
                part[part.len() - 1].t_us
            } else {
                end
            };
            emit(
                LiveBatch {
                    first_time_us: start,
                    last_time_us,
                },
                part,
            )?;
            rest = tail;
        }
        self.newest = newest;
        Ok(())
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn ev(t_us: i64) -> Event {
        Event {
            t_us,
            x: 1,
            y: 2,
            polarity: 1,
            _pad: [0; 3],
        }
    }

    #[test]
    fn packets_are_split_at_window_boundaries_and_time_never_goes_back() {
        let mut b = LiveBatcher::new(1000);
        let mut got = Vec::new();
        let mut p = vec![ev(1_000_500), ev(1_000_999), ev(1_001_000), ev(1_002_300)];
        b.push(&mut p, |h, part| {
            got.push((h, part.len()));
            Ok::<(), ()>(())
        })
        .unwrap();
        let w = |f, l| LiveBatch {
            first_time_us: f,
            last_time_us: l,
        };
        assert_eq!(
            got,
            vec![
                (w(1_000_000, 1_001_000), 2),
                (w(1_001_000, 1_002_000), 1),
                (w(1_002_000, 1_002_300), 1)
            ]
        );
        // A later packet with an event from before the newest one: dropped and counted.
        got.clear();
        let mut p = vec![ev(1_002_000), ev(1_002_300), ev(1_002_400)];
        b.push(&mut p, |h, part| {
            got.push((h, part.len()));
            Ok::<(), ()>(())
        })
        .unwrap();
        assert_eq!(b.dropped(), 1);
        assert_eq!(got, vec![(w(1_002_000, 1_002_400), 2)]);
        // Negative times (a sensor clock before 1970) still split on whole windows.
        let mut b = LiveBatcher::new(1000);
        let mut n = 0;
        b.push(&mut vec![ev(-1500), ev(-1), ev(0)], |h, part| {
            n += 1;
            assert!(part.iter().all(|e| e.t_us >= h.first_time_us));
            assert!(part.iter().all(|e| e.t_us < h.first_time_us + 1000));
            Ok::<(), ()>(())
        })
        .unwrap();
        assert_eq!(n, 3);
    }

    /// A server that sends a valid header and then garbage used to be asked again every
    /// `reconnect_min_ms` for ever: only a connection that delivered events resets the wait.
    #[test]
    fn the_wait_doubles_while_connections_bring_no_events_and_resets_after_one_that_does() {
        let ms = Duration::from_millis;
        let mut b = Backoff::new(ms(100), ms(1000));
        let waits: Vec<u128> = (0..6).map(|_| b.after(false).as_millis()).collect();
        assert_eq!(waits, [100, 200, 400, 800, 1000, 1000]);
        assert_eq!(b.failures_in_a_row, 6);
        assert_eq!(b.after(true), ms(100));
        assert_eq!(b.failures_in_a_row, 0);
        assert_eq!(b.after(false), ms(200));
        // A maximum below the minimum waits the minimum.
        let mut b = Backoff::new(ms(50), ms(10));
        assert_eq!([b.after(false), b.after(false)], [ms(50), ms(50)]);
    }

    /// A loopback server that first sends garbage, then closes, then serves a valid stream:
    /// the receiver counts the garbage, reconnects and delivers the events of the second
    /// connection exactly. (The real peer, dv-processing, is in tests/live.rs.)
    #[test]
    fn garbage_is_counted_and_the_receiver_reconnects() {
        use crate::formats::aedat4::MAGIC;
        use crate::formats::{Format, writer_for};
        use std::io::Write;
        let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let port = listener.local_addr().unwrap().port();
        let evs: Vec<Event> = (0..100).map(|i| ev(1_000_000 + i * 10)).collect();
        // A valid stream: an AEDAT4 file without its magic line.
        let sink = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        struct Sink(std::sync::Arc<std::sync::Mutex<Vec<u8>>>);
        impl Write for Sink {
            fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
                self.0.lock().unwrap().extend_from_slice(b);
                Ok(b.len())
            }
            fn flush(&mut self) -> std::io::Result<()> {
                Ok(())
            }
        }
        let sensor = SensorSize {
            width: 304,
            height: 240,
        };
        let mut w = writer_for(Format::Aedat4, Box::new(Sink(sink.clone())), sensor).unwrap();
        w.write_events(&evs).unwrap();
        w.finish().unwrap();
        let stream = sink.lock().unwrap()[MAGIC.len()..].to_vec();
        let server = std::thread::spawn(move || {
            let (mut c, _) = listener.accept().unwrap();
            c.write_all(&[0x12; 64]).unwrap();
            drop(c);
            let (mut c, _) = listener.accept().unwrap();
            c.write_all(&stream).unwrap();
            // Keep the connection open until the client has read everything.
            std::thread::sleep(Duration::from_millis(300));
        });
        let rx = LiveReceiver::start(
            NetworkAddress::Tcp {
                host: "127.0.0.1".into(),
                port,
            },
            NetworkConfig {
                reconnect_min_ms: 20,
                reconnect_max_ms: 100,
                idle_timeout_ms: 5_000,
            },
        );
        let (mut got, mut lost, mut connected) = (Vec::new(), Vec::new(), 0);
        let until = Instant::now() + Duration::from_secs(20);
        while got.len() < evs.len() && Instant::now() < until {
            match rx.recv_timeout(Duration::from_millis(50)) {
                Some(LiveMsg::Events(e)) => got.extend(e),
                Some(LiveMsg::Lost(why)) => lost.push(why),
                Some(LiveMsg::Connected { sensor: s, .. }) => {
                    assert_eq!(s, sensor);
                    connected += 1;
                }
                None => {}
            }
        }
        server.join().unwrap();
        let stats = rx.stop();
        assert_eq!(got, evs);
        assert_eq!(connected, 1);
        assert!(lost[0].contains("not an AEDAT 4.0 stream"), "{lost:?}");
        assert_eq!(stats.garbage, 1);
        assert_eq!(stats.connections, 1);
        assert_eq!(stats.events, 100);
    }
}
