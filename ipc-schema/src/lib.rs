//! `ipc-schema`: the one crate every evcatch process shares.
//!
//! It holds the wire contract and nothing else: the `#[repr(C)]` payloads (with their iceoryx2
//! type names and schema versions), the channel names, the QoS each channel is created with,
//! and a machine-readable layout table from which `README.md` is generated for C++ and Python
//! peers. No I/O, no runtime: a process that binds these types needs only this crate.

pub mod channels;
pub mod codes;
pub mod layout;
pub mod payloads;

pub use channels::{Channel, Qos};
pub use codes::{
    CommandKind, ControlCommand, HealthState, RobotStatus, Sampling, ServiceKind, Strategy,
};
pub use payloads::*;

/// Version of the wire contract as a whole; bumped with any payload's `@N` type-name suffix.
pub const SCHEMA_VERSION: u32 = 2;

/// Renders the layout of every payload as Markdown (the body of `ipc-schema/README.md`).
pub fn layout_markdown() -> String {
    use iceoryx2::prelude::ZeroCopySend;
    use layout::markdown_table;
    // SAFETY: `type_name` is an unsafe trait fn only because implementers must keep it unique;
    // reading it has no precondition.
    let name = |n: &'static str| n;
    let mut out = String::new();
    macro_rules! t {
        ($($ty:ty),*) => { $( out.push_str(&markdown_table::<$ty>(name(unsafe { <$ty as ZeroCopySend>::type_name() }))); out.push('\n'); )* };
    }
    t!(
        Stamp,
        Event,
        EventBatchHeader,
        Frame,
        Truth,
        TrackSample,
        Prediction,
        RobotCommand,
        RobotState,
        Outcome,
        Health,
        Ping,
        SwapOrder,
        ControlRequest
    );
    out
}
