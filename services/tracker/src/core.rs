//! The tracker's functional core: pre-filter → centre of mass → sampling, event by event.
//! The service shell, `evcatch track`, replay and the dataset's fan-out (one centre-of-mass
//! pass feeding several samplings) all run exactly this.

use crate::com::ComTracker;
use crate::config::TrackerConfig;
use crate::prefilter::{Prefilter, PrefilterConfig};
use crate::sampling::{Sampler, TrackPoint};
use evcatch_geometry::InterceptionLine;
use ipc_schema::{Event, Sampling};

/// Events in, track points out.
#[derive(Debug, Clone)]
pub struct TrackerCore {
    pre: Prefilter,
    com: ComTracker,
    /// The first is the output's sampling; more make one pass serve several (datasets).
    samplers: Vec<Sampler>,
    filtered: u64,
    /// The correlation test of detection (`detection_correlation_us`), when on.
    detection: Option<Prefilter>,
}

impl TrackerCore {
    /// A core for a `width` × `height` sensor whose trajectories end at `line`.
    pub fn new(cfg: &TrackerConfig, line: InterceptionLine, width: u16, height: u16) -> Self {
        Self::with_samplings(cfg, line, width, height, &[cfg.sampling.0])
    }

    /// A core whose one centre-of-mass pass feeds every sampling of `samplings` (output `k`
    /// of [`push_events_fanned`](Self::push_events_fanned) is `samplings[k]`); the config's own
    /// sampling is not used. `samplings` must not be empty.
    pub fn with_samplings(
        cfg: &TrackerConfig,
        line: InterceptionLine,
        width: u16,
        height: u16,
        samplings: &[Sampling],
    ) -> Self {
        assert!(
            !samplings.is_empty(),
            "a tracker needs at least one sampling"
        );
        TrackerCore {
            pre: Prefilter::new(cfg.prefilter, width, height),
            com: {
                // With the detection filter, a ball is detected on its first events — while it is
                // still entering the view — so it also waits for the ball to be clear of the
                // border; without it, noise in the batch already holds detection back (the
                // seed's tracker, which the shipped models were trained on).
                let com = ComTracker::new(cfg.com, line);
                if cfg.prefilter.detection_correlation_us > 0 {
                    com.in_view(width, height)
                } else {
                    com
                }
            },
            samplers: samplings
                .iter()
                .map(|&s| Sampler::new(s, cfg.com.delta_px))
                .collect(),
            filtered: 0,
            detection: (cfg.prefilter.detection_correlation_us > 0).then(|| {
                let only_correlation = PrefilterConfig {
                    refractory_us: 0,
                    correlation_us: cfg.prefilter.detection_correlation_us,
                    detection_correlation_us: 0,
                };
                Prefilter::new(only_correlation, width, height)
            }),
        }
    }

    /// The sampling of the output (the first, when several).
    pub fn sampling(&self) -> Sampling {
        self.samplers[0].mode()
    }

    /// Events removed by the pre-filters so far (the detection filter's included).
    pub fn filtered(&self) -> u64 {
        self.filtered
    }

    /// Feeds time-ordered events.
    pub fn push_events(&mut self, events: &[Event], out: &mut impl FnMut(TrackPoint)) {
        self.push_events_fanned(events, &mut |_, p| out(p));
    }

    /// Feeds time-ordered events; `out(k, point)` gets the points of sampling `k`.
    pub fn push_events_fanned(
        &mut self,
        events: &[Event],
        out: &mut impl FnMut(usize, TrackPoint),
    ) {
        let active = self.pre.is_active();
        for e in events {
            if active && !self.pre.keep(e) {
                self.filtered += 1;
                continue;
            }
            // The detection filter sees every event (its memory must stay current), but only
            // drops one while no ball is tracked.
            if let Some(d) = self.detection.as_mut()
                && !d.keep(e)
                && !self.com.is_tracking()
            {
                self.filtered += 1;
                continue;
            }
            let samplers = &mut self.samplers;
            self.com.push(e, &mut |c| {
                for (k, s) in samplers.iter_mut().enumerate() {
                    s.push(c, e.t_us, &mut |p| out(k, p));
                }
            });
        }
        if let Some(last) = events.last() {
            self.tick(last.t_us, out);
        }
    }

    fn tick(&mut self, now_us: i64, out: &mut impl FnMut(usize, TrackPoint)) {
        for (k, s) in self.samplers.iter_mut().enumerate() {
            s.tick(now_us, &mut |p| out(k, p));
        }
    }

    /// Lets data time reach `now_us` without events (lost-ball timeout, temporal ticks).
    pub fn advance(&mut self, now_us: i64, out: &mut impl FnMut(TrackPoint)) {
        self.com.expire(now_us);
        if self.com.is_tracking() {
            self.tick(now_us, &mut |_, p| out(p));
        }
    }
}
