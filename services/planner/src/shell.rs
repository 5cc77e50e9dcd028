//! The planner's process shell: predictions and robot state in, commands out.

use crate::calibration::Calibration;
use crate::config::{PlannerConfig, load_calibration};
use crate::plan::{Planner, PredictionIn, planning_state};
use evcatch_geometry::SetupConfig;
use evcatch_geometry::camera_model::LensConfig;
use evcatch_panda::capability::capability;
use evcatch_panda::config::FrankaConfig;
use evcatch_panda::profile::AxisState;
use evcatch_runtime::{Flow, ServiceContext, ServiceError, ServiceShell};
use ipc_schema::ServiceKind;
use ipc_schema::channels::{Commands, Predictions, RobotStates};

/// `evcatch-planner` / `evcatch service planner`.
#[derive(Debug)]
pub struct PlannerShell;

/// Builds the planner of a deployment — its `[planner]`, the robot's capability from `[franka]`
/// and, for `calibration = "sim"`, the lab `setup` seen through the lens of `[camera.sim]` —
/// and returns its calibration.
pub fn planner_for(
    file: &evcatch_runtime::ConfigFile,
    config: &PlannerConfig,
    setup: &SetupConfig,
) -> Result<(Planner, Calibration), ServiceError> {
    let franka: FrankaConfig = file.section("franka")?;
    let (model, _) = capability(&franka.line(), &franka.motion)
        .map_err(|e| ServiceError::Runtime(e.to_string()))?;
    // `sim` calibration renders the lab `[setup]` through the simulator's lens (read from its
    // part of the camera section, so the planner does not link the camera service).
    let lens: LensConfig = file.subsection("camera.sim.lens")?;
    let calibration = load_calibration(&config.calibration, &lens, setup, |p| file.resolve(p))
        .map_err(|e| file.value_error("planner", "calibration", e.to_string()))?;
    tracing::info!(model = calibration.model.name(), strategy = %config.strategy, "calibration loaded");
    Ok((
        Planner::new(config.decision(), model, calibration.model),
        calibration,
    ))
}

impl ServiceShell for PlannerShell {
    const KIND: ServiceKind = ServiceKind::Planner;
    type Config = PlannerConfig;

    fn run(ctx: &mut ServiceContext, config: PlannerConfig) -> Result<(), ServiceError> {
        let setup: SetupConfig = ctx.file.section("setup")?;
        let (mut planner, _) = planner_for(&ctx.file, &config, &setup)?;
        let mode = ctx.wait_mode(config.wait);
        let predictions = ctx.ipc.inbox_for::<Predictions>(mode)?;
        let states = ctx.ipc.inbox_for::<RobotStates>(mode)?;
        let mut commands = ctx.ipc.outbox::<Commands>()?;
        let mut robot = AxisState::at_rest(f64::NAN);
        let mut sequence = 0u64;
        // The hot-swap hands over without double answers; a second predictor started by hand
        // (or a future protocol) could still answer a sample twice: take the first answer of
        // every track sample (the tracker numbers them in order).
        let mut last_answered: Option<(u32, u64)> = None;
        ctx.serve(mode, &[predictions.listener(), states.listener()], |counters| {
            while let Some(s) = states.receive()? {
                counters.received += 1;
                if let Some(state) = planning_state(&s) {
                    robot = state;
                }
            }
            while let Some(p) = predictions.receive()? {
                counters.received += 1;
                if last_answered.is_some_and(|(traj, seq)| traj == p.trajectory_id && p.track_sequence <= seq) {
                    counters.dropped += 1;
                    continue;
                }
                last_answered = Some((p.trajectory_id, p.track_sequence));
                if !robot.position.is_finite() {
                    // No robot state yet: nothing to plan from.
                    counters.dropped += 1;
                    continue;
                }
                let input = PredictionIn::from(&p);
                if !(input.y_f_px.is_finite()) {
                    counters.dropped += 1;
                    continue;
                }
                if let Some(c) = planner.on_prediction(&input, &robot) {
                    commands.publish(c.to_payload(sequence))?;
                    sequence += 1;
                    counters.published += 1;
                }
                for r in planner.take_finished() {
                    tracing::info!(trajectory = r.trajectory, t_conv_us = ?r.t_conv_us, feasible = r.feasible, reason = %r.reason, "throw planned");
                }
            }
            Ok(Flow::Continue)
        })?;
        Ok(())
    }
}
