//! The small enumerations carried as integer fields, with checked conversions.
//!
//! Payload fields stay plain integers (a C or Python peer may write any value); a receiver
//! converts with `TryFrom` and counts a value it does not know as a dropped sample.

/// Declares a `#[repr(u8)]` enum with its wire value, a stable text name and `TryFrom<u8>`.
macro_rules! wire_enum {
    ($(#[$m:meta])* pub enum $name:ident { $( $(#[$vm:meta])* $v:ident = $n:literal => $s:literal ),* $(,)? }) => {
        $(#[$m])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        #[repr(u8)]
        pub enum $name { $( $(#[$vm])* $v = $n ),* }

        impl $name {
            /// Every value, in wire order.
            pub const ALL: &'static [$name] = &[$($name::$v),*];
            /// The stable text name (used in config files, CSV and JSON).
            pub fn as_str(self) -> &'static str { match self { $($name::$v => $s),* } }
            /// Parses the text name.
            pub fn from_name(s: &str) -> Option<Self> { match s { $($s => Some($name::$v),)* _ => None } }
        }

        impl TryFrom<u8> for $name {
            type Error = UnknownCode;
            fn try_from(v: u8) -> Result<Self, UnknownCode> {
                match v { $($n => Ok($name::$v),)* _ => Err(UnknownCode { what: stringify!($name), value: v }) }
            }
        }

        impl core::fmt::Display for $name {
            fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result { f.write_str(self.as_str()) }
        }
    };
}

/// A wire value that no variant of the enum has (`TryFrom<u8>` error).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UnknownCode {
    /// The enum's name.
    pub what: &'static str,
    /// The value received.
    pub value: u8,
}

impl core::fmt::Display for UnknownCode {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "unknown {} code {}", self.what, self.value)
    }
}

impl std::error::Error for UnknownCode {}

wire_enum! {
    /// How a track was sampled (`TrackSample::sampling`).
    pub enum Sampling {
        /// Every centre-of-mass update.
        Full = 0 => "full",
        /// Spatial sampling: a sample when the ball moved more than Δ px (the paper's `events`).
        Events = 1 => "events",
        /// Latest position every 1/33 s.
        Events33Hz = 2 => "events33hz",
        /// Latest position every 1/10 s.
        Events10Hz = 3 => "events10hz",
        /// Frame camera at 60 Hz.
        Frames60Hz = 4 => "frames60hz",
        /// Frame camera at 30 Hz.
        Frames30Hz = 5 => "frames30hz",
    }
}

wire_enum! {
    /// When the planner lets the robot move (`RobotCommand::strategy`).
    pub enum Strategy {
        /// Move at convergence, ignore later predictions.
        Conv = 0 => "conv",
        /// Wait until the latest possible start, then move.
        Dec = 1 => "dec",
        /// Start at convergence and re-target on every prediction.
        ClosedLoop = 2 => "closed-loop",
    }
}

wire_enum! {
    /// What a `RobotCommand` asks for.
    pub enum CommandKind {
        /// A new motion to `target_z_m`.
        Move = 0 => "move",
        /// Change the target of the motion in progress.
        Retarget = 1 => "retarget",
        /// Go back to the waiting pose.
        Home = 2 => "home",
        /// Stop the motion in progress, within limits.
        Abort = 3 => "abort",
    }
}

wire_enum! {
    /// `RobotState::status` (stored as u32 on the wire; values fit in u8).
    pub enum RobotStatus {
        /// At rest, ready for a command.
        Idle = 0 => "idle",
        /// Executing a motion.
        Moving = 1 => "moving",
        /// A command was refused or a limit tripped; see `limit_flags`.
        Error = 2 => "error",
    }
}

wire_enum! {
    /// Which service published a `Health` sample.
    pub enum ServiceKind {
        /// Event camera (simulated or replay).
        Camera = 0 => "camera",
        /// Centre-of-mass tracker.
        Tracker = 1 => "tracker",
        /// LSTM or physics end-point predictor.
        Predictor = 2 => "predictor",
        /// Convergence test and strategies.
        Planner = 3 => "planner",
        /// Franka Panda driver (simulated or FCI).
        Franka = 4 => "franka",
        /// Spawns, watches and restarts the others.
        Supervisor = 5 => "supervisor",
    }
}

wire_enum! {
    /// What a `ControlRequest` asks the supervisor.
    pub enum ControlCommand {
        /// Every service's state, as JSON.
        Status = 0 => "status",
        /// Restart one service now.
        Restart = 1 => "restart",
        /// Stop the deployment.
        Stop = 2 => "stop",
        /// Replace the predictor process while it runs.
        Swap = 3 => "swap",
    }
}

wire_enum! {
    /// `Health::state`.
    pub enum HealthState {
        /// Ports being opened.
        Starting = 0 => "starting",
        /// Running its loop.
        Ready = 1 => "ready",
        /// Shutting down after a request.
        Stopping = 2 => "stopping",
    }
}

/// `RobotState::limit_flags`: a joint position limit.
pub const LIMIT_JOINT_POSITION: u32 = 1 << 0;
/// A joint velocity limit.
pub const LIMIT_JOINT_VELOCITY: u32 = 1 << 1;
/// A joint acceleration limit.
pub const LIMIT_JOINT_ACCELERATION: u32 = 1 << 2;
/// A joint jerk limit.
pub const LIMIT_JOINT_JERK: u32 = 1 << 3;
/// The Cartesian translation velocity limit (1.7 m/s).
pub const LIMIT_CARTESIAN_VELOCITY: u32 = 1 << 4;
/// The Cartesian translation acceleration limit (13 m/s²).
pub const LIMIT_CARTESIAN_ACCELERATION: u32 = 1 << 5;
/// The Cartesian translation jerk limit (6500 m/s³).
pub const LIMIT_CARTESIAN_JERK: u32 = 1 << 6;
/// The target is outside the reachable vertical line.
pub const LIMIT_WORKSPACE: u32 = 1 << 7;
