//! Type-erased access to any channel: what it carries (`Kind`), a subscriber that hands out raw
//! payload bytes (`Tap`), and a publisher that takes them (`Sink`). The rate meters, the
//! recorder and the player work on bytes and layout tables only, so one code path serves every
//! channel.

use super::CliError;
use evcatch_runtime::ipc::Svc;
use evcatch_runtime::{Inbox, Ipc, Outbox};
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::{PortFactory, ZeroCopySend};
use ipc_schema::channels::*;
use ipc_schema::layout::{FieldLayout, Layout};
use ipc_schema::{Event, EventBatchHeader, Stamp, Stamped};
use std::time::{Duration, Instant};

/// Calls `f::<C>(args…)` for the single-struct channel `C` named `name`, else evaluates `other`.
/// The one list of single-struct channels the probes know.
macro_rules! with_struct_channel {
    ($name:expr, $($f:ident)::+ ($($a:expr),*), $other:expr) => {{
        let name: &str = $name;
        if name == Track::NAME { $($f)::+::<Track>($($a),*) }
        else if name == Predictions::NAME { $($f)::+::<Predictions>($($a),*) }
        else if name == Commands::NAME { $($f)::+::<Commands>($($a),*) }
        else if name == RobotStates::NAME { $($f)::+::<RobotStates>($($a),*) }
        else if name == Outcomes::NAME { $($f)::+::<Outcomes>($($a),*) }
        else if name == TruthCh::NAME { $($f)::+::<TruthCh>($($a),*) }
        else if name == HealthCh::NAME { $($f)::+::<HealthCh>($($a),*) }
        else if name == Frames::NAME { $($f)::+::<Frames>($($a),*) }
        else if name == SwapOrders::NAME { $($f)::+::<SwapOrders>($($a),*) }
        else { $other }
    }};
}

/// What a channel carries, from its payload's layout table.
#[derive(Debug, Clone)]
pub struct Kind {
    /// Channel name (`track`).
    pub channel: &'static str,
    /// iceoryx2 type name of the payload (or of the batch header): `evcatch::TrackSample@2`.
    pub type_name: &'static str,
    /// C struct name.
    pub c_name: &'static str,
    /// Size of the payload (or batch header), bytes.
    pub size: usize,
    /// Layout table of the payload (or batch header).
    pub fields: Vec<FieldLayout>,
    /// The event channel: a header plus a slice of `Event`.
    pub events: bool,
}

/// The iceoryx2 type name of a payload.
pub fn type_name_of<T: ZeroCopySend>() -> &'static str {
    // SAFETY: `type_name` is unsafe to implement (names must be unique), not to call.
    unsafe { <T as ZeroCopySend>::type_name() }
}

impl Kind {
    fn of<T: Layout + ZeroCopySend>(channel: &'static str, events: bool) -> Kind {
        Kind {
            channel,
            type_name: type_name_of::<T>(),
            c_name: T::C_NAME,
            size: size_of::<T>(),
            fields: T::fields(),
            events,
        }
    }

    fn of_channel<C: Channel>() -> Option<Kind>
    where
        C::Payload: Layout + ZeroCopySend + Sized,
    {
        Some(Kind::of::<C::Payload>(C::NAME, false))
    }

    /// The channel named `name`, if the probes know it.
    pub fn lookup(name: &str) -> Option<Kind> {
        with_struct_channel!(
            name,
            Kind::of_channel(),
            (name == Events::NAME).then(|| Kind::of::<EventBatchHeader>(Events::NAME, true))
        )
    }

    /// The channel named `name`, or a usage error listing the channels.
    pub fn named(name: &str) -> Result<Kind, CliError> {
        Kind::lookup(name).ok_or_else(|| unknown_channel(name))
    }

    /// The name of the recorded schema: the payload's type name, and for event batches the
    /// header's type name followed by `+` and the event's type name with `[]`.
    pub fn schema_name(&self) -> String {
        if self.events {
            format!("{}+{}[]", self.type_name, type_name_of::<Event>())
        } else {
            self.type_name.to_string()
        }
    }
}

/// The usage error for a channel name that is none of ours.
pub fn unknown_channel(name: &str) -> CliError {
    CliError::Usage(format!(
        "unknown channel `{name}` (one of {})",
        known_channels().join(", ")
    ))
}

/// Every channel of the schema these probes handle, in `ALL_CHANNELS` order.
pub fn known_channels() -> Vec<&'static str> {
    ALL_CHANNELS
        .iter()
        .copied()
        .filter(|c| Kind::lookup(c).is_some())
        .collect()
}

/// One received sample, as bytes.
pub struct Raw<'a> {
    /// The payload (for event batches: the header).
    pub bytes: &'a [u8],
    /// The events of a batch.
    pub events: Option<&'a [Event]>,
    /// The sample's stamp.
    pub stamp: Stamp,
}

impl Raw<'_> {
    /// Bytes the sample occupies on the wire: the payload, or the header plus the real slice.
    pub fn wire_size(&self) -> usize {
        self.bytes.len() + self.events.map_or(0, size_of_val)
    }
}

/// The bytes of a `#[repr(C)]` payload.
pub fn bytes_of<T: Copy>(v: &T) -> &[u8] {
    // SAFETY: every schema payload is `#[repr(C)]` without implicit padding (asserted by the
    // schema's layout tests), so all `size_of::<T>()` bytes are initialised.
    unsafe { std::slice::from_raw_parts((v as *const T).cast::<u8>(), size_of::<T>()) }
}

/// A subscriber on one channel that hands out raw samples.
pub trait Tap {
    /// What the channel carries.
    fn kind(&self) -> &Kind;
    /// The listener to wait on.
    fn listener(&self) -> Option<&Listener<Svc>>;
    /// Calls `f` on every queued sample published since the tap opened (not the history a new
    /// subscriber receives first); returns how many there were.
    fn drain(&self, f: &mut dyn FnMut(Raw<'_>)) -> Result<u64, CliError>;
}

/// Whether a sample is live traffic for a tap opened at `since_ns`: a new subscriber first
/// receives the channel's history (2048 track samples, published long before), which `hz`,
/// `bw` and `record` took for a burst at the moment they started.
fn is_live(stamp: &Stamp, since_ns: u64) -> bool {
    stamp.publish_time_ns >= since_ns
}

struct StructTap<C: Channel> {
    kind: Kind,
    inbox: Inbox<C>,
    since_ns: u64,
}

impl<C: Channel> Tap for StructTap<C>
where
    C::Payload: ZeroCopySend + Copy + Stamped,
{
    fn kind(&self) -> &Kind {
        &self.kind
    }
    fn listener(&self) -> Option<&Listener<Svc>> {
        self.inbox.listener()
    }
    fn drain(&self, f: &mut dyn FnMut(Raw<'_>)) -> Result<u64, CliError> {
        let mut n = 0;
        // In place: a frame is 900 KiB and is never copied out of shared memory.
        while let Some(()) = self.inbox.receive_with(|v| {
            if is_live(v.stamp(), self.since_ns) {
                n += 1;
                f(Raw {
                    bytes: bytes_of(v),
                    events: None,
                    stamp: *v.stamp(),
                })
            }
        })? {}
        Ok(n)
    }
}

struct EventsTap {
    kind: Kind,
    inbox: Inbox<Events>,
    since_ns: u64,
}

impl Tap for EventsTap {
    fn kind(&self) -> &Kind {
        &self.kind
    }
    fn listener(&self) -> Option<&Listener<Svc>> {
        self.inbox.listener()
    }
    fn drain(&self, f: &mut dyn FnMut(Raw<'_>)) -> Result<u64, CliError> {
        let mut n = 0;
        while let Some(()) = self.inbox.receive_batch(|h, events| {
            if is_live(&h.stamp, self.since_ns) {
                n += 1;
                f(Raw {
                    bytes: bytes_of(h),
                    events: Some(events),
                    stamp: h.stamp,
                })
            }
        })? {}
        Ok(n)
    }
}

/// Subscribes to channel `name`: the samples published from now on (not its history).
pub fn open_tap(ipc: &Ipc, name: &str) -> Result<Box<dyn Tap>, CliError> {
    let kind = Kind::named(name)?;
    let since_ns = evcatch_runtime::monotonic_ns();
    fn s<C: Channel>(ipc: &Ipc, kind: Kind, since_ns: u64) -> Result<Box<dyn Tap>, CliError>
    where
        C::Payload: ZeroCopySend + Copy + Stamped,
    {
        Ok(Box::new(StructTap::<C> {
            kind,
            inbox: ipc.inbox::<C>()?,
            since_ns,
        }))
    }
    let events = kind.events;
    with_struct_channel!(name, s(ipc, kind.clone(), since_ns), {
        debug_assert!(events);
        Ok(Box::new(EventsTap {
            kind,
            inbox: ipc.events_inbox()?,
            since_ns,
        }))
    })
}

/// Keeps a publisher up after its last sample until its subscribers have gone, at most
/// `at_most` (Ctrl-C ends it at once), like `ros2 topic pub --keep-alive`. A subscriber reaches
/// a publisher's samples through the publisher's entry in the channel, which goes with the
/// publisher, and it looks the entry up only when it next receives: one that had not looked
/// yet when the publisher exited lost every sample (iceoryx2 0.10; a `record` slow to start
/// under load wrote an empty file). A reader that takes what it wanted and leaves (`record -n`,
/// `echo -n`) ends the wait at once.
pub fn keep_alive(subscribers: impl Fn() -> usize, at_most: Duration) {
    let until = Instant::now() + at_most;
    while subscribers() > 0
        && Instant::now() < until
        && !evcatch_runtime::signals::shutdown_requested()
    {
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// A publisher on one channel that takes payload bytes.
pub trait Sink {
    /// Subscribers connected to the channel.
    fn subscriber_count(&self) -> usize;
    /// Publishes one sample: `bytes` is the payload (the header for event batches), exactly
    /// `Kind::size` long; the publish time is stamped anew.
    fn publish(&mut self, bytes: &[u8], events: Option<&[Event]>) -> Result<(), CliError>;
}

struct StructSink<C: Channel> {
    outbox: Outbox<C>,
}

impl<C: Channel> Sink for StructSink<C>
where
    C::Payload: ZeroCopySend + Copy + Stamped,
{
    fn subscriber_count(&self) -> usize {
        self.outbox.subscriber_count()
    }
    fn publish(&mut self, bytes: &[u8], _events: Option<&[Event]>) -> Result<(), CliError> {
        assert_eq!(
            bytes.len(),
            size_of::<C::Payload>(),
            "payload size checked by the caller"
        );
        Ok(self.outbox.publish_in_place(|v| {
            // SAFETY: `bytes` has exactly the payload's size, and the payload is plain integers,
            // floats and arrays of them, so any byte pattern of that size is a valid value.
            unsafe {
                std::ptr::copy_nonoverlapping(
                    bytes.as_ptr(),
                    (v as *mut C::Payload).cast::<u8>(),
                    bytes.len(),
                )
            }
        })?)
    }
}

struct EventsSink {
    outbox: Outbox<Events>,
}

impl Sink for EventsSink {
    fn subscriber_count(&self) -> usize {
        self.outbox.subscriber_count()
    }
    fn publish(&mut self, bytes: &[u8], events: Option<&[Event]>) -> Result<(), CliError> {
        let header: EventBatchHeader = from_bytes(bytes);
        Ok(self.outbox.publish_batch(header, events.unwrap_or(&[]))?)
    }
}

/// A payload value from its bytes.
pub fn from_bytes<T: Copy + ZeroCopySend>(bytes: &[u8]) -> T {
    assert_eq!(
        bytes.len(),
        size_of::<T>(),
        "payload size checked by the caller"
    );
    // SAFETY: the length is checked; schema payloads are plain integers, floats and arrays, so
    // any byte pattern is a valid value; `read_unaligned` needs no alignment.
    unsafe { std::ptr::read_unaligned(bytes.as_ptr().cast::<T>()) }
}

/// Publishes on channel `name`.
pub fn open_sink(ipc: &Ipc, name: &str) -> Result<Box<dyn Sink>, CliError> {
    Kind::named(name)?;
    fn s<C: Channel>(ipc: &Ipc) -> Result<Box<dyn Sink>, CliError>
    where
        C::Payload: ZeroCopySend + Copy + Stamped,
    {
        Ok(Box::new(StructSink::<C> {
            outbox: ipc.outbox::<C>()?,
        }))
    }
    with_struct_channel!(
        name,
        s(ipc),
        Ok(Box::new(EventsSink {
            outbox: ipc.events_outbox()?
        }))
    )
}

/// Publisher and subscriber counts of channel `name` if it exists, without attaching a port.
pub fn port_counts(ipc: &Ipc, name: &str) -> Option<(usize, usize)> {
    // Opening with no requirements checks only the types; it attaches no publisher or
    // subscriber, so the counts are the deployment's own.
    fn c<C: Channel>(ipc: &Ipc) -> Option<(usize, usize)>
    where
        C::Payload: ZeroCopySend + Sized,
    {
        let sn = iceoryx2::prelude::ServiceName::new(&ipc.name_of::<C>()).ok()?;
        let service = ipc
            .node()
            .service_builder(&sn)
            .publish_subscribe::<C::Payload>()
            .user_header::<C::Header>()
            .open()
            .ok()?;
        let d = service.dynamic_config();
        Some((d.number_of_publishers(), d.number_of_subscribers()))
    }
    fn events(ipc: &Ipc) -> Option<(usize, usize)> {
        let sn = iceoryx2::prelude::ServiceName::new(&ipc.name_of::<Events>()).ok()?;
        let service = ipc
            .node()
            .service_builder(&sn)
            .publish_subscribe::<[Event]>()
            .user_header::<EventBatchHeader>()
            .open()
            .ok()?;
        let d = service.dynamic_config();
        Some((d.number_of_publishers(), d.number_of_subscribers()))
    }
    with_struct_channel!(
        name,
        c(ipc),
        if name == Events::NAME {
            events(ipc)
        } else {
            None
        }
    )
}
