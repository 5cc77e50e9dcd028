//! The planner's process shell: predictions and robot state in, commands out.

use evcatch_runtime::{Flow, ServiceContext, ServiceError, ServiceShell, ShellSection};
use ipc_schema::ServiceKind;
use ipc_schema::channels::{Commands, Predictions, RobotStates};

/// `evcatch-planner` / `evcatch service planner`.
#[derive(Debug)]
pub struct PlannerShell;

impl ServiceShell for PlannerShell {
    const KIND: ServiceKind = ServiceKind::Planner;
    type Config = ShellSection;

    fn run(ctx: &mut ServiceContext, config: ShellSection) -> Result<(), ServiceError> {
        let mode = ctx.wait_mode(config.wait);
        let predictions = ctx.ipc.inbox_for::<Predictions>(mode)?;
        let states = ctx.ipc.inbox_for::<RobotStates>(mode)?;
        // Commands are published here once the convergence test and strategies land.
        let _commands = ctx.ipc.outbox::<Commands>()?;
        ctx.serve(mode, &[predictions.listener(), states.listener()], |counters| {
            counters.received += predictions.drain(|_| {})?;
            counters.received += states.drain(|_| {})?;
            Ok(Flow::Continue)
        })?;
        Ok(())
    }
}
