//! The tracker's process shell: events in, track samples out.

use crate::batch_check::BatchCheck;
use evcatch_runtime::{Flow, ServiceContext, ServiceError, ServiceShell, ShellSection};
use ipc_schema::ServiceKind;
use ipc_schema::channels::Track;

/// `evcatch-tracker` / `evcatch service tracker`.
#[derive(Debug)]
pub struct TrackerShell;

impl ServiceShell for TrackerShell {
    const KIND: ServiceKind = ServiceKind::Tracker;
    type Config = ShellSection;

    fn run(ctx: &mut ServiceContext, config: ShellSection) -> Result<(), ServiceError> {
        let mode = ctx.wait_mode(config.wait);
        let events = ctx.ipc.events_inbox_for(mode)?;
        // Track samples are published here once the centre-of-mass core lands (Tracker issue).
        let _track = ctx.ipc.outbox::<Track>()?;
        let mut check = BatchCheck::new();
        ctx.serve(mode, &[events.listener()], |counters| {
            while let Some(v) = events.receive_batch(|h, e| check.check(h, e, |_| {}))? {
                counters.received += v.valid + v.out_of_range + v.backwards;
                counters.dropped += v.out_of_range + v.backwards;
            }
            Ok(Flow::Continue)
        })?;
        Ok(())
    }
}
