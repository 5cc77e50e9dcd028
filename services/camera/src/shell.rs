//! The camera's process shell: a source, with no inputs.

use evcatch_runtime::{Flow, ServiceContext, ServiceError, ServiceShell, ShellSection};
use ipc_schema::ServiceKind;
use ipc_schema::channels::{Frames, TruthCh};

/// `evcatch-camera` / `evcatch service camera`.
#[derive(Debug)]
pub struct CameraShell;

impl ServiceShell for CameraShell {
    const KIND: ServiceKind = ServiceKind::Camera;
    type Config = ShellSection;

    fn run(ctx: &mut ServiceContext, config: ShellSection) -> Result<(), ServiceError> {
        // The channels exist (with the schema's QoS) from the moment the camera is up; batches,
        // frames and truth are published here once the simulator and readers land.
        let _events = ctx.ipc.events_outbox()?;
        let _frames = ctx.ipc.outbox::<Frames>()?;
        let _truth = ctx.ipc.outbox::<TruthCh>()?;
        let mode = ctx.wait_mode(config.wait);
        ctx.serve(mode, &[], |_| Ok(Flow::Continue))?;
        Ok(())
    }
}
