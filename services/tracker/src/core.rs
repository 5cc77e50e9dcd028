//! The tracker's functional core: pre-filter → centre of mass → sampling, event by event.
//! The service shell and `evcatch track` both run exactly this.

use crate::com::ComTracker;
use crate::config::TrackerConfig;
use crate::prefilter::Prefilter;
use crate::sampling::{Sampler, TrackPoint};
use ipc_schema::{Event, Sampling};

/// Events in, track points out.
#[derive(Debug, Clone)]
pub struct TrackerCore {
    pre: Prefilter,
    com: ComTracker,
    sampler: Sampler,
    filtered: u64,
}

impl TrackerCore {
    /// A core for a `width` × `height` sensor.
    pub fn new(cfg: &TrackerConfig, width: u16, height: u16) -> Self {
        TrackerCore {
            pre: Prefilter::new(cfg.prefilter, width, height),
            com: ComTracker::new(cfg.com),
            sampler: Sampler::new(cfg.sampling.0, cfg.com.delta_px),
            filtered: 0,
        }
    }

    /// The sampling of the output.
    pub fn sampling(&self) -> Sampling {
        self.sampler.mode()
    }

    /// Events removed by the pre-filters so far.
    pub fn filtered(&self) -> u64 {
        self.filtered
    }

    /// Feeds time-ordered events.
    pub fn push_events(&mut self, events: &[Event], out: &mut impl FnMut(TrackPoint)) {
        let active = self.pre.is_active();
        for e in events {
            if active && !self.pre.keep(e) {
                self.filtered += 1;
                continue;
            }
            let sampler = &mut self.sampler;
            self.com.push(e, &mut |c| sampler.push(c, e.t_us, out));
        }
        if let Some(last) = events.last() {
            self.sampler.tick(last.t_us, out);
        }
    }

    /// Lets data time reach `now_us` without events (lost-ball timeout, temporal ticks).
    pub fn advance(&mut self, now_us: i64, out: &mut impl FnMut(TrackPoint)) {
        self.com.expire(now_us);
        if self.com.is_tracking() {
            self.sampler.tick(now_us, out);
        }
    }
}
