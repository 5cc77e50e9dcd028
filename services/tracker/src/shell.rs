//! The tracker's process shell: events (or frames) in, track samples out.

use crate::batch_check::BatchCheck;
use crate::config::{Input, TrackerConfig};
use crate::core::TrackerCore;
use crate::frame_tracker::FrameFrontEnd;
use crate::sampling::TrackPoint;
use evcatch_geometry::SetupConfig;
use evcatch_runtime::{Counters, Flow, Outbox, ServiceContext, ServiceError, ServiceShell};
use ipc_schema::channels::{Frames, Track};
use ipc_schema::{Sampling, ServiceKind};

/// `evcatch-tracker` / `evcatch service tracker`.
#[derive(Debug)]
pub struct TrackerShell;

/// Stamps track points for the wire and publishes them.
struct Publisher {
    outbox: Outbox<Track>,
    sampling: Sampling,
    sequence: u64,
    /// Trajectory ids are offset by the process generation (`generation << 20`): a restarted
    /// tracker never reuses an id, so downstream services see the trajectory in flight cut
    /// (it never ends) and a new one begin, instead of one trajectory with a jump.
    id_base: u32,
}

impl Publisher {
    fn publish(&mut self, p: &TrackPoint, counters: &mut Counters) -> Result<(), ServiceError> {
        self.outbox.publish(p.to_sample(
            self.sampling,
            self.sequence,
            self.id_base | (p.trajectory & 0xF_FFFF),
        ))?;
        self.sequence += 1;
        counters.published += 1;
        Ok(())
    }
}

impl ServiceShell for TrackerShell {
    const KIND: ServiceKind = ServiceKind::Tracker;
    type Config = TrackerConfig;

    fn run(ctx: &mut ServiceContext, config: TrackerConfig) -> Result<(), ServiceError> {
        let line = ctx.file.section::<SetupConfig>("setup")?.line();
        let mode = ctx.wait_mode(config.wait);
        let mut publisher = Publisher {
            outbox: ctx.ipc.outbox::<Track>()?,
            sampling: config.sampling.0,
            sequence: 0,
            id_base: (ctx.generation & 0xFFF) << 20,
        };
        let mut points: Vec<TrackPoint> = Vec::with_capacity(256);
        match config.input {
            Input::Events => {
                let events = ctx.ipc.events_inbox_for(mode)?;
                let mut check = BatchCheck::new();
                let mut core: Option<TrackerCore> = None;
                let mut kept = Vec::with_capacity(1 << 16);
                ctx.serve(mode, &[events.listener()], |counters| {
                    loop {
                        kept.clear();
                        let got = events.receive_batch(|h, ev| {
                            let v = check.check(h, ev, |e| kept.push(*e));
                            // The sensor size comes with the stream; the core is built for it.
                            let c = core.get_or_insert_with(|| {
                                TrackerCore::new(&config, line, h.width, h.height)
                            });
                            c.push_events(&kept, &mut |p| points.push(p));
                            c.advance(h.last_time_us, &mut |p| points.push(p));
                            v
                        })?;
                        let Some(v) = got else { break };
                        counters.received += v.valid + v.out_of_range + v.backwards;
                        counters.dropped += v.out_of_range + v.backwards + v.lost_batches;
                        for p in points.drain(..) {
                            publisher.publish(&p, counters)?;
                        }
                    }
                    Ok(Flow::Continue)
                })?;
            }
            Input::Frames => {
                let frames = ctx.ipc.inbox_for::<Frames>(mode)?;
                let mut front = FrameFrontEnd::new(config.frames, line, config.com.reset_us);
                ctx.serve(mode, &[frames.listener()], |counters| {
                    while let Some(found) = frames.receive_with(|f| {
                        let (w, h, ch) = (f.width as usize, f.height as usize, f.channels as usize);
                        front.push_frame(w, h, ch, &f.data, f.stamp.data_time_us)
                    })? {
                        counters.received += 1;
                        if let Some(p) = found {
                            publisher.publish(&p, counters)?;
                        }
                    }
                    Ok(Flow::Continue)
                })?;
            }
        }
        Ok(())
    }
}
