//! The real Panda through the Franka Control Interface (`--features fci`, via the
//! `libfranka-rs` crate, EUPL-1.2: a pure-Rust FCI client, so no C++ libfranka is needed).
//!
//! The same `SimPanda` runs as the reference model at the robot's 1 kHz: it takes the
//! commands, refuses any that would break a limit (before motion, with the reason), and yields
//! the gripper height and joints of every tick; the robot is commanded the Cartesian pose on the
//! line at that height with the orientation it had at start, and the model's elbow (joint 3):
//! every limit was checked on the model's joints, and the robot's own IK would otherwise keep
//! the elbow where it started, a different joint motion. The arm must start in the line's
//! posture ([`posture_mismatch`]). Robot state is published from what the robot reports. There
//! is no referee on a real robot (no truth channel).
//!
//! Tested without a robot: it builds in CI, and the command path (decoding, limit checks,
//! profiles) is the simulated one, covered by its tests. Not tested: a real control loop.

use crate::config::FrankaConfig;
use crate::kinematics::Joints;
use evcatch_panda::posture::toml_joints;
use evcatch_runtime::{ServiceContext, ServiceError};

/// How far a real joint may sit from the line's posture at start, rad: beyond it the first
/// commanded pose would pull the arm into the model's posture at once (a reflex stop).
pub const POSTURE_TOLERANCE_RAD: f64 = 0.05;

/// Why the arm's joints `actual` are not the line's posture `expected` at the same height (the
/// first joint off by more than [`POSTURE_TOLERANCE_RAD`], or a joint that is not a number),
/// as the line to print; `None` when they are.
pub fn posture_mismatch(expected: &Joints, actual: &Joints) -> Option<String> {
    let off = (0..7).find(|&i| {
        let d = (actual[i] - expected[i]).abs();
        d.is_nan() || d > POSTURE_TOLERANCE_RAD
    })?;
    Some(format!(
        "the arm is not in the line's posture: joint {} is at {:.3} rad, the posture has {:.3} \
         (joints {} against {}); move it there first, or set [franka.line] reference_rad = {} \
         to adopt this one",
        off + 1,
        actual[off],
        expected[off],
        toml_joints(actual),
        toml_joints(expected),
        toml_joints(actual)
    ))
}

/// Runs the driver against a real robot until shutdown.
#[cfg(not(feature = "fci"))]
pub fn run(_ctx: &mut ServiceContext, _config: &FrankaConfig) -> Result<(), ServiceError> {
    Err(ServiceError::Runtime("franka backend `fci` needs a build with `--features fci` (cargo build -p evcatch-franka --features fci)".into()))
}

/// Runs the driver against a real robot until shutdown.
#[cfg(feature = "fci")]
pub fn run(ctx: &mut ServiceContext, config: &FrankaConfig) -> Result<(), ServiceError> {
    use crate::motion::MotionRequest;
    use crate::sim_robot::SimPanda;
    use evcatch_runtime::clock::SensorClock;
    use evcatch_runtime::signals;
    use franka::{CartesianPose, MotionFinished, Robot, RobotState as FciState};
    use ipc_schema::channels::{Commands, RobotStates};
    use ipc_schema::{HealthState, RobotState, Stamp};

    let fail = |what: &str, e: franka::exception::FrankaException| {
        ServiceError::Runtime(format!("fci {}: {what}: {e}", config.fci.robot_ip))
    };
    let mut robot =
        Robot::new(config.fci.robot_ip.as_str(), None, None).map_err(|e| fail("connect", e))?;
    robot
        .set_default_behavior()
        .map_err(|e| fail("default behaviour", e))?;
    let start = robot.read_once().map_err(|e| fail("read state", e))?;
    let line = config.line();
    let (x, y, z) = (start.O_T_EE[12], start.O_T_EE[13], start.O_T_EE[14]);
    let height = z - line.table_z_m;
    let off_line = ((x - line.x_m).powi(2) + (y - line.y_m).powi(2)).sqrt();
    if off_line > 0.01 || !line.contains(height) {
        return Err(ServiceError::Runtime(format!(
            "fci: the gripper is at ({x:.3}, {y:.3}, {z:.3}) m, not on the line ({:.3}, {:.3}) within its range: move it there first",
            line.x_m, line.y_m
        )));
    }
    let motion = crate::motion::MotionConfig {
        home_height_m: height,
        ..config.motion
    };
    let mut reference =
        SimPanda::new(&line, &motion, 0).map_err(|e| ServiceError::Runtime(e.to_string()))?;
    if let Some(why) = posture_mismatch(&reference.tick_state().q, &start.q) {
        return Err(ServiceError::Runtime(format!("fci: {why}")));
    }
    // The flip of joint 4 the robot's IK keeps; joint 3 follows the model.
    let flip = start.elbow[1];
    let mode = ctx.wait_mode(config.wait);
    let commands = ctx.ipc.inbox_for::<Commands>(mode)?;
    let mut states = ctx.ipc.outbox::<RobotStates>()?;
    let mut clock = SensorClock::new();
    let mut sequence = 0u64;
    let pose0 = start.O_T_EE;
    let heartbeat = &mut ctx.heartbeat;
    let counters = &mut ctx.counters;
    heartbeat.beat(HealthState::Ready, counters)?;
    let mut failure: Option<ServiceError> = None;
    let callback = |state: &FciState, _dt: &std::time::Duration| -> CartesianPose {
        let mut out = CartesianPose::new(pose0, None);
        loop {
            match commands.receive() {
                Ok(Some(c)) => {
                    counters.received += 1;
                    clock.observe(&c.stamp);
                    match MotionRequest::from_payload(&c) {
                        Ok(r) => {
                            if let Err(e) = reference.command(&r) {
                                counters.errors += 1;
                                tracing::warn!("{e}");
                            }
                        }
                        Err(_) => counters.dropped += 1,
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    failure = Some(e.into());
                    break;
                }
            }
        }
        let tick = reference.step();
        out.O_T_EE[14] = line.table_z_m + tick.axis.position;
        out.elbow = Some([tick.q[2], flip]);
        let now = clock.now_us().unwrap_or(tick.t_us);
        let published = states.publish(RobotState {
            stamp: Stamp {
                data_time_us: now,
                publish_time_ns: 0,
            },
            sequence,
            q: state.q,
            dq: state.dq,
            gripper_z_m: state.O_T_EE[14] - line.table_z_m,
            gripper_vz_mps: tick.axis.velocity,
            status: tick.status as u32,
            limit_flags: tick.limit_flags,
            trajectory_id: tick.trajectory,
            _pad: [0; 4],
        });
        if let Err(e) = published {
            failure = Some(e.into());
        }
        sequence += 1;
        counters.published += 1;
        if let Err(e) = heartbeat.beat_if_due(HealthState::Ready, counters) {
            failure = Some(e.into());
        }
        if signals::shutdown_requested() || failure.is_some() {
            out.motion_finished()
        } else {
            out
        }
    };
    robot
        .control_cartesian_pose(callback, None, None, None)
        .map_err(|e| fail("control loop", e))?;
    failure.map_or(Ok(()), Err)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ik::default_line;
    use crate::line_path::LinePath;

    #[test]
    fn an_arm_in_the_line_posture_passes_and_one_elsewhere_is_told_what_to_do() {
        let path = LinePath::new(&default_line()).expect("default line");
        let expected = path.joints(0.28);
        assert_eq!(posture_mismatch(&expected, &expected), None);
        let mut near = expected;
        near[6] += 0.04;
        assert_eq!(posture_mismatch(&expected, &near), None);
        // The old default posture, elbow merely swung sideways, at the same height.
        let old = LinePath::new(&crate::ik::VerticalLine {
            reference: [1.6, -0.785, -1.6, -2.356, 0.0, 1.571, 0.785],
            ..default_line()
        })
        .expect("old posture reaches the line")
        .joints(0.28);
        let why = posture_mismatch(&expected, &old).expect("a different posture");
        assert!(
            why.contains("reference_rad = [") && !why.contains('\n'),
            "{why}"
        );
        let mut nan = expected;
        nan[2] = f64::NAN;
        assert!(posture_mismatch(&expected, &nan).is_some());
    }
}
