//! The Franka driver's process shell: commands (and truth, in simulation) in; state and outcomes out.

use evcatch_runtime::{Flow, ServiceContext, ServiceError, ServiceShell, ShellSection};
use ipc_schema::ServiceKind;
use ipc_schema::channels::{Commands, Outcomes, RobotStates, TruthCh};

/// `evcatch-franka` / `evcatch service franka`.
#[derive(Debug)]
pub struct FrankaShell;

impl ServiceShell for FrankaShell {
    const KIND: ServiceKind = ServiceKind::Franka;
    type Config = ShellSection;

    fn run(ctx: &mut ServiceContext, config: ShellSection) -> Result<(), ServiceError> {
        let mode = ctx.wait_mode(config.wait);
        let commands = ctx.ipc.inbox_for::<Commands>(mode)?;
        let truth = ctx.ipc.inbox_for::<TruthCh>(mode)?;
        // The 1 kHz robot state and the referee's outcomes are published here once the
        // simulated Panda lands.
        let _states = ctx.ipc.outbox::<RobotStates>()?;
        let _outcomes = ctx.ipc.outbox::<Outcomes>()?;
        ctx.serve(mode, &[commands.listener(), truth.listener()], |counters| {
            counters.received += commands.drain(|_| {})?;
            counters.received += truth.drain(|_| {})?;
            Ok(Flow::Continue)
        })?;
        Ok(())
    }
}
