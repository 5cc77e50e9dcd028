//! The Franka driver's process shell: commands (and truth, in simulation) in; the 1 kHz robot
//! state and the referee's outcomes out.

use crate::config::{Backend, FrankaConfig};
use crate::motion::MotionRequest;
use crate::referee::{Crossing, Referee};
use crate::sim_robot::{SimPanda, TICK_US};
use evcatch_runtime::clock::SensorClock;
use evcatch_runtime::{ServiceContext, ServiceError, ServiceShell};
use ipc_schema::channels::{Commands, Outcomes, RobotStates, TruthCh};
use ipc_schema::{Outcome, ServiceKind, Stamp, TRUTH_CROSSING_KNOWN};

/// `evcatch-franka` / `evcatch service franka`.
#[derive(Debug)]
pub struct FrankaShell;

impl ServiceShell for FrankaShell {
    const KIND: ServiceKind = ServiceKind::Franka;
    type Config = FrankaConfig;

    fn run(ctx: &mut ServiceContext, config: FrankaConfig) -> Result<(), ServiceError> {
        if config.backend == Backend::Fci {
            return crate::fci::run(ctx, &config);
        }
        let mode = ctx.wait_mode(config.wait);
        let commands = ctx.ipc.inbox_for::<Commands>(mode)?;
        let truth = ctx.ipc.inbox_for::<TruthCh>(mode)?;
        let mut states = ctx.ipc.outbox::<RobotStates>()?;
        let mut outcomes = ctx.ipc.outbox::<Outcomes>()?;
        let mut robot = SimPanda::new(&config.line(), &config.motion, 0)
            .map_err(|e| ServiceError::Runtime(e.to_string()))?;
        let mut clock = SensorClock::new();
        let mut referee = Referee::new();
        let mut started = false;
        let mut sequence = 0u64;
        let mut unsynced_ticks = 0u64;
        let every = config.state_every_ticks as u64;
        let tick = std::time::Duration::from_micros(TICK_US as u64);
        let mut next = std::time::Instant::now();
        ctx.run_timed(|counters| {
            // Truth first: it sets the sensor clock and announces crossings.
            while let Some(t) = truth.receive()? {
                counters.received += 1;
                if clock.observe(&t.stamp) && started {
                    tracing::info!("sensor clock jumped: robot clock resynchronised");
                    started = false;
                }
                if t.flags & TRUTH_CROSSING_KNOWN != 0 {
                    referee.expect(Crossing { throw_id: t.throw_id, t_us: t.crossing_time_us, ball_z_m: t.crossing_z_m as f64 });
                }
            }
            if !started && let Some(now) = clock.now_us() {
                robot.set_clock(now);
                started = true;
            }
            while let Some(c) = commands.receive()? {
                counters.received += 1;
                if !started {
                    clock.observe(&c.stamp);
                    if let Some(now) = clock.now_us() {
                        robot.set_clock(now);
                        started = true;
                    }
                }
                match MotionRequest::from_payload(&c) {
                    Ok(r) => {
                        if let Err(e) = robot.command(&r) {
                            counters.errors += 1;
                            tracing::warn!(trajectory = r.trajectory, kind = %r.kind, target_m = r.target_z_m, "{e}");
                        }
                    }
                    Err(e) => {
                        counters.dropped += 1;
                        tracing::debug!(sequence = c.sequence, "command skipped: {e}");
                    }
                }
            }
            if let Some(now) = clock.now_us().filter(|_| started) {
                let mut err = None;
                robot.advance_to(now, |t| {
                    referee.record(t.t_us, t.axis.position, t.trajectory);
                    if ((t.t_us / TICK_US) as u64).is_multiple_of(every) && err.is_none() {
                        err = states.publish(t.to_state(sequence)).err();
                        sequence += 1;
                        counters.published += 1;
                    }
                });
                if let Some(e) = err {
                    return Err(e.into());
                }
                for v in referee.verdicts() {
                    tracing::info!(throw = v.throw_id, hit = v.hit, error_cm = v.error_z_m * 100.0, "referee");
                    outcomes.publish(Outcome {
                        stamp: Stamp { data_time_us: v.t_us, publish_time_ns: 0 },
                        throw_id: v.throw_id,
                        trajectory_id: v.trajectory,
                        hit: v.hit as u8,
                        _pad: [0; 7],
                        error_z_m: v.error_z_m,
                        ball_z_m: v.ball_z_m,
                        gripper_z_m: v.gripper_z_m,
                    })?;
                    counters.published += 1;
                }
            } else {
                // No sensor time yet (a replayed recording carries no truth, and a planner
                // commands nothing before it knows where the robot is): the robot waits at
                // home; its state goes out at the control rate, stamped with the robot's own
                // clock, as the FCI backend publishes before its first command.
                unsynced_ticks += 1;
                if unsynced_ticks.is_multiple_of(every) {
                    states.publish(robot.tick_state().to_state(sequence))?;
                    sequence += 1;
                    counters.published += 1;
                }
            }
            next += tick;
            let now = std::time::Instant::now();
            if next < now {
                next = now;
            }
            Ok(Some(next))
        })?;
        Ok(())
    }
}
