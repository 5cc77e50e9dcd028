//! Channel names and the QoS each channel is created with.
//!
//! Whoever creates a channel fixes its QoS and an opener asking for more is refused, so every
//! process creates or opens a channel only through these constants (the runtime does it in one
//! place). A channel's full iceoryx2 service name is `<instance>/<name>`: the deployment
//! instance keeps two deployments, or two parallel tests, apart.

use crate::payloads::{
    Event, EventBatchHeader, Frame, Health, Outcome, Ping, Prediction, RobotCommand, RobotState,
    SwapOrder, TrackSample, Truth,
};
use core::fmt::Debug;
use iceoryx2::prelude::{IceoryxSend, ZeroCopySend};

/// Quality of service of one publish-subscribe channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Samples a late subscriber receives on connect.
    pub history_size: usize,
    /// Samples queued per subscriber before the oldest is overwritten (or the sender blocks).
    pub subscriber_max_buffer_size: usize,
    /// Samples a subscriber may hold at once.
    pub subscriber_max_borrowed_samples: usize,
    /// Samples a publisher may hold loaned at once.
    pub publisher_max_loaned_samples: usize,
    /// Publishers allowed at once (2 where a replacement starts beside the old process).
    pub max_publishers: usize,
    /// Subscribers allowed at once (services, supervisor, probes, recorders).
    pub max_subscribers: usize,
    /// Nodes allowed to hold the channel open.
    pub max_nodes: usize,
    /// Overwrite the oldest queued sample instead of blocking a slow reader's publisher.
    pub enable_safe_overflow: bool,
    /// For slice payloads: elements reserved per sample before the publisher reallocates.
    pub initial_max_slice_len: usize,
}

impl Qos {
    /// A single-struct channel with the given buffer and publisher count.
    const fn fixed(buffer: usize, max_publishers: usize) -> Self {
        Qos {
            history_size: 0,
            subscriber_max_buffer_size: buffer,
            subscriber_max_borrowed_samples: 4,
            publisher_max_loaned_samples: 4,
            max_publishers,
            max_subscribers: 12,
            max_nodes: 24,
            enable_safe_overflow: true,
            initial_max_slice_len: 1,
        }
    }
}

/// A channel: its name, payload, user header and QoS, fixed at compile time.
pub trait Channel: 'static {
    /// Payload type (a struct, or a slice for events).
    type Payload: Debug + IceoryxSend + ?Sized + 'static;
    /// iceoryx2 user header (`()` for single-struct channels).
    type Header: Debug + ZeroCopySend + Default + Copy + 'static;
    /// Name inside the deployment instance (`track`).
    const NAME: &'static str;
    /// How the channel is created.
    const QOS: Qos;
}

macro_rules! channel {
    ($(#[$m:meta])* $marker:ident, $name:literal, $payload:ty, $header:ty, $qos:expr) => {
        $(#[$m])*
        #[derive(Debug, Clone, Copy)]
        pub struct $marker;
        impl Channel for $marker {
            type Payload = $payload;
            type Header = $header;
            const NAME: &'static str = $name;
            const QOS: Qos = $qos;
        }
    };
}

channel!(
    /// Event batches from the camera: `[Event]` slices with an `EventBatchHeader`.
    Events, "events", [Event], EventBatchHeader,
    Qos { initial_max_slice_len: 16_384, subscriber_max_buffer_size: 64, ..Qos::fixed(64, 2) }
);
channel!(
    /// Frames of the frame camera (baseline). Large samples: a short queue.
    Frames, "frames", Frame, (),
    Qos { subscriber_max_buffer_size: 4, publisher_max_loaned_samples: 2, subscriber_max_borrowed_samples: 2, ..Qos::fixed(4, 2) }
);
channel!(
    /// Ground truth of the simulated world.
    TruthCh, "truth", Truth, (), Qos::fixed(256, 2)
);
channel!(
    /// Track samples from the tracker. The history lets a predictor started beside the running
    /// one (hot-swap) receive the trajectory in flight and rebuild its state.
    Track, "track", TrackSample, (), Qos { history_size: 2048, ..Qos::fixed(2048, 2) }
);
channel!(
    /// Predictions; two publishers at once so a new predictor can start beside the old one.
    Predictions, "prediction", Prediction, (), Qos::fixed(256, 2)
);
channel!(
    /// Motion commands from the planner.
    Commands, "command", RobotCommand, (), Qos::fixed(64, 2)
);
channel!(
    /// Robot state from the driver (1 kHz in simulation); the latest one is kept for late readers.
    RobotStates, "robot_state", RobotState, (), Qos { history_size: 1, ..Qos::fixed(64, 2) }
);
channel!(
    /// Hand-over orders of a predictor hot-swap, from the supervisor to both predictors.
    SwapOrders, "swap", SwapOrder, (), Qos { history_size: 1, ..Qos::fixed(8, 1) }
);
channel!(
    /// Hit/miss verdicts.
    Outcomes, "outcome", Outcome, (), Qos { history_size: 4, ..Qos::fixed(64, 2) }
);
channel!(
    /// Heartbeats of every service; one publisher per service, spares for restarts and swaps.
    HealthCh, "health", Health, (), Qos { max_publishers: 16, ..Qos::fixed(64, 16) }
);

channel!(
    /// Latency benchmark, outbound leg: a one-sample queue like iceoryx2's own benchmark.
    BenchPing, "bench/ping", Ping, (), Qos { subscriber_max_buffer_size: 1, ..Qos::fixed(1, 1) }
);
channel!(
    /// Latency benchmark, return leg.
    BenchPong, "bench/pong", Ping, (), Qos { subscriber_max_buffer_size: 1, ..Qos::fixed(1, 1) }
);

/// The names of every channel, for probes and cleanup.
pub const ALL_CHANNELS: &[&str] = &[
    Events::NAME,
    Frames::NAME,
    TruthCh::NAME,
    Track::NAME,
    Predictions::NAME,
    Commands::NAME,
    RobotStates::NAME,
    Outcomes::NAME,
    HealthCh::NAME,
    SwapOrders::NAME,
];

/// The full iceoryx2 service name of a channel in a deployment instance.
pub fn service_name(instance: &str, channel: &str) -> String {
    format!("{instance}/{channel}")
}

fn qos_row<C: Channel>() -> String {
    let q = C::QOS;
    format!(
        "| `{}` | {} | {} | {} | {} | {} | {} |\n",
        C::NAME,
        q.history_size,
        q.subscriber_max_buffer_size,
        q.max_publishers,
        q.max_subscribers,
        q.enable_safe_overflow,
        q.initial_max_slice_len
    )
}

/// The channel QoS table in Markdown (part of `ipc-schema/README.md`).
pub fn qos_markdown() -> String {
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
    s += &qos_row::<SwapOrders>();
    s += &qos_row::<BenchPing>();
    s += &qos_row::<BenchPong>();
    s
}
