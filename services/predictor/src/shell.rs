//! The predictor's process shell: track samples in, predictions out.

use crate::sample_check::SampleCheck;
use evcatch_runtime::{Flow, ServiceContext, ServiceError, ServiceShell, ShellSection};
use ipc_schema::ServiceKind;
use ipc_schema::channels::{Predictions, Track};

/// `evcatch-predictor` / `evcatch service predictor`.
#[derive(Debug)]
pub struct PredictorShell;

impl ServiceShell for PredictorShell {
    const KIND: ServiceKind = ServiceKind::Predictor;
    type Config = ShellSection;

    fn run(ctx: &mut ServiceContext, config: ShellSection) -> Result<(), ServiceError> {
        let mode = ctx.wait_mode(config.wait);
        let track = ctx.ipc.inbox_for::<Track>(mode)?;
        // One prediction per valid sample is published here once the LSTM core lands.
        let _predictions = ctx.ipc.outbox::<Predictions>()?;
        let mut check = SampleCheck::new();
        ctx.serve(mode, &[track.listener()], |counters| {
            while let Some(s) = track.receive()? {
                counters.received += 1;
                if let Err(problem) = check.check(&s) {
                    counters.dropped += 1;
                    tracing::debug!(?problem, sequence = s.sequence, "track sample skipped");
                }
            }
            Ok(Flow::Continue)
        })?;
        Ok(())
    }
}
