//! Every payload that crosses a process boundary.
//!
//! All structs are `#[repr(C)]` with explicit padding fields (named `_pad*`, always zero), so
//! the layout has no hidden holes and a C++ or Python process can bind it byte for byte. The
//! iceoryx2 type name carries the schema version (`…@2`): a peer built against another version
//! is refused when it opens the channel, instead of misreading bytes.

#![allow(missing_docs)] // fields are documented in ipc-schema/README.md, generated from this file

use crate::layout::{CType, FieldLayout, Layout, payload};
use iceoryx2::prelude::ZeroCopySend;

payload! {
    /// Times every sample carries: when the data was sensed, and when it was published.
    pub struct Stamp as "evcatch_stamp_t", "evcatch::Stamp@2" {
        /// Data time: sensor clock, µs (for simulation: simulated time).
        pub data_time_us: i64,
        /// Publish time: CLOCK_MONOTONIC, ns, taken right before `send`.
        pub publish_time_ns: u64,
    }
}

payload! {
    /// One change-detection event.
    pub struct Event as "evcatch_event_t", "evcatch::Event@2" {
        /// Timestamp, µs, in the recording's or sensor's time base.
        pub t_us: i64,
        /// Column, 0 = left.
        pub x: u16,
        /// Row, 0 = top.
        pub y: u16,
        /// 1 = ON (brighter), 0 = OFF.
        pub polarity: u8,
        pub _pad: [u8; 3],
    }
}

payload! {
    /// User header of an event batch; the events themselves are the slice payload.
    pub struct EventBatchHeader as "evcatch_event_batch_header_t", "evcatch::EventBatchHeader@2" {
        /// `data_time_us` = timestamp of the last event of the batch.
        pub stamp: Stamp,
        /// Batch counter, +1 per batch; a gap means batches were lost.
        pub sequence: u64,
        /// Timestamp of the first event, µs.
        pub first_time_us: i64,
        /// Timestamp of the last event, µs.
        pub last_time_us: i64,
        /// Events the producer dropped since it started (outside the sensor, overflow).
        pub dropped: u64,
        /// Sensor width, pixels (≤ 1280).
        pub width: u16,
        /// Sensor height, pixels (≤ 720).
        pub height: u16,
        /// Number of events in the slice.
        pub count: u32,
    }
}

/// Largest frame the frame channel carries (640 × 480 RGB).
pub const FRAME_MAX_WIDTH: usize = 640;
/// Largest frame height.
pub const FRAME_MAX_HEIGHT: usize = 480;
/// Bytes reserved for pixels: width × height × 3 channels.
pub const FRAME_MAX_BYTES: usize = FRAME_MAX_WIDTH * FRAME_MAX_HEIGHT * 3;

/// A grey or RGB image of the frame camera (the paper's frames baseline).
///
/// Pixels are row-major, `channels` bytes per pixel, rows packed (`width × channels` bytes).
/// The struct is about 900 KiB: loan it from the publisher and fill it in place, never build it
/// on the stack.
#[derive(Clone, Copy, ZeroCopySend)]
#[type_name("evcatch::Frame@2")]
#[repr(C)]
pub struct Frame {
    /// `data_time_us` = middle of the exposure.
    pub stamp: Stamp,
    /// Frame counter.
    pub sequence: u64,
    /// Exposure start, µs.
    pub exposure_start_us: i64,
    /// Exposure end, µs.
    pub exposure_end_us: i64,
    /// Image width, pixels (≤ 640).
    pub width: u16,
    /// Image height, pixels (≤ 480).
    pub height: u16,
    /// 1 = grey, 3 = RGB.
    pub channels: u8,
    pub _pad: [u8; 3],
    /// Pixel bytes; only the first `width × height × channels` are meaningful.
    pub data: [u8; FRAME_MAX_BYTES],
}

impl core::fmt::Debug for Frame {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Frame")
            .field("stamp", &self.stamp)
            .field("sequence", &self.sequence)
            .field("exposure_start_us", &self.exposure_start_us)
            .field("exposure_end_us", &self.exposure_end_us)
            .field("width", &self.width)
            .field("height", &self.height)
            .field("channels", &self.channels)
            .finish_non_exhaustive()
    }
}

impl Layout for Frame {
    const C_NAME: &'static str = "evcatch_frame_t";
    fn fields() -> Vec<FieldLayout> {
        macro_rules! f {
            ($n:ident, $t:ty) => {
                FieldLayout {
                    name: stringify!($n),
                    offset: core::mem::offset_of!(Frame, $n),
                    size: size_of::<$t>(),
                    c_type: <$t as CType>::c_type(),
                }
            };
        }
        vec![
            f!(stamp, Stamp),
            f!(sequence, u64),
            f!(exposure_start_us, i64),
            f!(exposure_end_us, i64),
            f!(width, u16),
            f!(height, u16),
            f!(channels, u8),
            f!(_pad, [u8; 3]),
            f!(data, [u8; FRAME_MAX_BYTES]),
        ]
    }
}

payload! {
    /// Ground truth of the simulated world (simulation only).
    pub struct Truth as "evcatch_truth_t", "evcatch::Truth@2" {
        /// `data_time_us` = simulated time of this state.
        pub stamp: Stamp,
        /// Throw counter, from 0.
        pub throw_id: u32,
        /// Bit set of `TRUTH_*` flags.
        pub flags: u32,
        /// Ball centre, pixels (image projection).
        pub x_px: f32,
        pub y_px: f32,
        /// Ball centre, metres, world frame (x towards the robot, z up, origin on the table).
        pub x_m: f64,
        pub y_m: f64,
        pub z_m: f64,
        /// Crossing of the interception column, valid when `TRUTH_CROSSING_KNOWN` is set.
        pub crossing_time_us: i64,
        pub crossing_y_px: f32,
        /// Height of the ball centre above the table at the crossing, metres.
        pub crossing_z_m: f32,
    }
}

/// `Truth::flags`: the ball is inside the camera's field of view.
pub const TRUTH_IN_VIEW: u32 = 1 << 0;
/// `Truth::flags`: the crossing fields are valid.
pub const TRUTH_CROSSING_KNOWN: u32 = 1 << 1;

payload! {
    /// One output sample of the tracker.
    pub struct TrackSample as "evcatch_track_sample_t", "evcatch::TrackSample@2" {
        /// `data_time_us` = `t_us`.
        pub stamp: Stamp,
        /// Sample counter of the publishing tracker, +1 per sample.
        pub sequence: u64,
        /// New id on every detection.
        pub trajectory_id: u32,
        /// A `Sampling` value.
        pub sampling: u8,
        /// Bit set of `TRACK_*` flags.
        pub flags: u8,
        pub _pad: [u8; 2],
        /// Time of the position, µs (sensor time base).
        pub t_us: i64,
        /// Time since the previous sample of this trajectory, µs (0 for the first).
        pub dt_us: i64,
        /// Ball centre, pixels.
        pub x_px: f32,
        pub y_px: f32,
    }
}

/// `TrackSample::flags`: first sample of a trajectory.
pub const TRACK_FIRST: u8 = 1 << 0;
/// `TrackSample::flags`: the trajectory ended here (crossed the interception column or lost).
pub const TRACK_END: u8 = 1 << 1;
/// `TrackSample::flags`: the upstream service restarted; the previous trajectory was cut.
pub const TRACK_UPSTREAM_RESTART: u8 = 1 << 2;

payload! {
    /// One end-point prediction, answering exactly one track sample.
    pub struct Prediction as "evcatch_prediction_t", "evcatch::Prediction@2" {
        /// `data_time_us` = `t_us` of the answered track sample.
        pub stamp: Stamp,
        /// Prediction counter of the publishing predictor.
        pub sequence: u64,
        /// `sequence` of the track sample this answers.
        pub track_sequence: u64,
        pub trajectory_id: u32,
        /// Predictor generation: +1 on every restart or hot-swap.
        pub generation: u32,
        /// Predicted crossing time of the interception column, µs (sensor time base).
        pub t_f_us: i64,
        /// Identifies the weights (first 8 bytes of their hash); 0 for the physics baseline.
        pub model_id: u64,
        /// Predicted crossing height, pixels (row).
        pub y_f_px: f32,
        /// Convergence measure γ, px/s (NaN until enough predictions).
        pub gamma: f32,
        /// Time spent computing this prediction, ns.
        pub compute_ns: u32,
        pub _pad: [u8; 4],
    }
}

payload! {
    /// A motion request from the planner to the robot driver.
    pub struct RobotCommand as "evcatch_robot_command_t", "evcatch::RobotCommand@2" {
        /// `data_time_us` = data time of the prediction that caused it.
        pub stamp: Stamp,
        pub sequence: u64,
        pub trajectory_id: u32,
        /// A `Strategy` value.
        pub strategy: u8,
        /// A `CommandKind` value.
        pub kind: u8,
        pub _pad: [u8; 2],
        /// Target gripper height above the table, metres.
        pub target_z_m: f64,
        /// When to start moving, µs (sensor time base).
        pub start_time_us: i64,
        /// When the gripper must be at the target, µs (sensor time base).
        pub arrival_time_us: i64,
    }
}

payload! {
    /// The robot driver's state, published at its control rate.
    pub struct RobotState as "evcatch_robot_state_t", "evcatch::RobotState@2" {
        pub stamp: Stamp,
        pub sequence: u64,
        /// Joint positions, rad.
        pub q: [f64; 7],
        /// Joint velocities, rad/s.
        pub dq: [f64; 7],
        /// Gripper height above the table, metres.
        pub gripper_z_m: f64,
        /// Gripper vertical velocity, m/s.
        pub gripper_vz_mps: f64,
        /// A `RobotStatus` value.
        pub status: u32,
        /// Bit set of limits at or over their bound (`LIMIT_*`).
        pub limit_flags: u32,
        /// Trajectory the current motion serves (0 = none).
        pub trajectory_id: u32,
        pub _pad: [u8; 4],
    }
}

payload! {
    /// The referee's verdict for one throw (simulation) or the driver's report (real robot).
    pub struct Outcome as "evcatch_outcome_t", "evcatch::Outcome@2" {
        /// `data_time_us` = crossing time.
        pub stamp: Stamp,
        pub throw_id: u32,
        pub trajectory_id: u32,
        /// 1 = hit, 0 = miss.
        pub hit: u8,
        pub _pad: [u8; 7],
        /// Gripper height minus ball height at the crossing, metres.
        pub error_z_m: f64,
        /// Ball centre height at the crossing, metres.
        pub ball_z_m: f64,
        /// Gripper height at the crossing, metres.
        pub gripper_z_m: f64,
    }
}

payload! {
    /// A service's heartbeat and counters, published every heartbeat period.
    pub struct Health as "evcatch_health_t", "evcatch::Health@2" {
        pub stamp: Stamp,
        /// Process id of the publisher.
        pub pid: u32,
        /// Generation: +1 on every (re)start of this service by the supervisor.
        pub generation: u32,
        /// A `ServiceKind` value.
        pub service: u8,
        /// A `HealthState` value.
        pub state: u8,
        pub _pad: [u8; 6],
        /// Samples received on all inputs.
        pub received: u64,
        /// Samples published on all outputs.
        pub published: u64,
        /// Input samples dropped (lost, out of range, wrong sequence).
        pub dropped: u64,
        /// Errors handled without stopping.
        pub errors: u64,
        /// Heartbeats published so far.
        pub beats: u64,
    }
}

/// Bytes of opaque filler in a `Ping`, so the sample is 64 bytes like a small control message.
pub const PING_FILL: usize = 32;

payload! {
    /// A 64-byte diagnostic sample: `evcatch bench ipc` measures one-hop latency with it.
    pub struct Ping as "evcatch_ping_t", "evcatch::Ping@2" {
        pub stamp: Stamp,
        /// Round-trip counter; `u64::MAX` asks the echo side to stop.
        pub sequence: u64,
        /// Filler, echoed back unchanged (two arrays: `Default` stops at 32 elements).
        pub fill: [u8; PING_FILL],
        pub fill2: [u8; 8],
    }
}

payload! {
    /// A predictor hot-swap hand-over: the predictor of `old_generation` answers the track
    /// samples with `sequence < handover_sequence` and then exits; the one of `new_generation`
    /// answers from `handover_sequence` on. Both see the same samples, so every sample gets
    /// exactly one prediction.
    pub struct SwapOrder as "evcatch_swap_order_t", "evcatch::SwapOrder@2" {
        /// `data_time_us` = the supervisor's latest track sample time.
        pub stamp: Stamp,
        /// Generation of the running predictor.
        pub old_generation: u32,
        /// Generation of its replacement.
        pub new_generation: u32,
        /// Hand-over sequence H: the old predictor answers the track samples before it.
        pub handover_sequence: u64,
        /// `SWAP_PHASE_HAND_OVER`: the old predictor answers before H, then exits; the new one
        /// keeps computing and holding. `SWAP_PHASE_RETIRED`: the old one has exited; the new
        /// one publishes, from H on, every held answer the old one did not publish.
        pub phase: u32,
        pub _pad: [u8; 4],
    }
}

/// `SwapOrder::phase`: hand over at H (first of the two messages of a hot-swap).
pub const SWAP_PHASE_HAND_OVER: u32 = 0;
/// `SwapOrder::phase`: the old predictor has exited (second message).
pub const SWAP_PHASE_RETIRED: u32 = 1;

/// Bytes of a `ControlRequest`'s text argument (8 × 32: `Default` stops at 32 elements).
pub const CONTROL_ARG_BYTES: usize = 256;

payload! {
    /// A request to the supervisor on the `control` request-response service; the response is
    /// a UTF-8 JSON document (a byte slice).
    pub struct ControlRequest as "evcatch_control_request_t", "evcatch::ControlRequest@2" {
        /// Chosen by the client, echoed in the response.
        pub sequence: u64,
        /// A `ControlCommand` value.
        pub command: u8,
        /// A `ServiceKind` value (for restart and swap).
        pub service: u8,
        pub _pad: [u8; 6],
        /// NUL-padded UTF-8 text: for swap, `model=PATH` and/or `exec=PATH` separated by `\n`.
        pub arg: [[u8; 32]; 8],
    }
}

impl ControlRequest {
    /// Stores `text` in `arg`; false if it does not fit (`CONTROL_ARG_BYTES` bytes).
    pub fn set_arg(&mut self, text: &str) -> bool {
        let b = text.as_bytes();
        if b.len() > CONTROL_ARG_BYTES {
            return false;
        }
        self.arg = [[0; 32]; 8];
        for (i, byte) in b.iter().enumerate() {
            self.arg[i / 32][i % 32] = *byte;
        }
        true
    }

    /// The text in `arg` (up to the first NUL), if it is UTF-8.
    pub fn arg_text(&self) -> Option<String> {
        let bytes: Vec<u8> = self
            .arg
            .iter()
            .flatten()
            .copied()
            .take_while(|b| *b != 0)
            .collect();
        String::from_utf8(bytes).ok()
    }
}

/// A payload that carries a `Stamp` (every channel payload or header does).
pub trait Stamped {
    /// The sample's times.
    fn stamp(&self) -> &Stamp;
    /// The sample's times, for the publisher to fill in.
    fn stamp_mut(&mut self) -> &mut Stamp;
}

macro_rules! stamped {
    ($($t:ty),*) => { $(impl Stamped for $t {
        fn stamp(&self) -> &Stamp { &self.stamp }
        fn stamp_mut(&mut self) -> &mut Stamp { &mut self.stamp }
    })* };
}
stamped!(
    Ping,
    SwapOrder,
    EventBatchHeader,
    Frame,
    Truth,
    TrackSample,
    Prediction,
    RobotCommand,
    RobotState,
    Outcome,
    Health
);
