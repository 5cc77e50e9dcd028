//! The centre-of-mass tracker of the seed (its lab's COMtracker), event by event.
//!
//! Detection: consecutive batches of `n_events` events; a batch whose spread is small enough
//! (k·σ < roi/2 on both axes, k = 1.036 for 70 % of a normal spread inside the ROI) starts a
//! trajectory at the batch's mean. Tracking: the last `n_events` events that fell inside a
//! square ROI, which re-centres on their centre of mass after every event; the centre of mass
//! is the ball. The position is stamped with the mean time of the events it averages — the
//! time that centroid actually describes — which removes the lag a queue of past events would
//! otherwise add. A trajectory ends when the ball crosses the interception column, or is lost
//! when nothing moved for `reset_us`.

use ipc_schema::Event;
use serde::Deserialize;
use std::collections::VecDeque;

/// Tracker parameters (the seed's defaults).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ComConfig {
    /// Events per detection batch and in the tracking queue (N).
    pub n_events: usize,
    /// Side of the square ROI, pixels.
    pub roi_px: f64,
    /// Compactness factor k in k·σ < roi/2.
    pub k: f64,
    /// Spatial sampling step Δ: a sample when the centre moved more than this, pixels.
    pub delta_px: f64,
    /// Back to detection when the centre has not moved Δ for this long, µs.
    pub reset_us: i64,
    /// The interception column: crossing it ends the trajectory, pixels.
    pub interception_x_px: f64,
}

impl Default for ComConfig {
    fn default() -> Self {
        ComConfig {
            n_events: 300,
            roi_px: 80.0,
            k: 1.036,
            delta_px: 2.0,
            reset_us: 1_000_000,
            interception_x_px: 290.0,
        }
    }
}

impl ComConfig {
    /// Returns `(key, problem)` for the first invalid value.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        if !(10..=100_000).contains(&self.n_events) {
            return Err((
                "n_events",
                format!("{} is outside 10..=100000", self.n_events),
            ));
        }
        for (k, v, lo, hi) in [
            ("roi_px", self.roi_px, 4.0, 2000.0),
            ("k", self.k, 0.1, 10.0),
            ("delta_px", self.delta_px, 0.0, 100.0),
        ] {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return Err((k, format!("{v} is outside {lo}..={hi}")));
            }
        }
        evcatch_runtime::limits::check_interception_x(self.interception_x_px, None)
            .map_err(|m| ("interception_x_px", m))?;
        if !(1_000..=60_000_000).contains(&self.reset_us) {
            return Err((
                "reset_us",
                format!("{} is outside 1000..=60000000", self.reset_us),
            ));
        }
        Ok(())
    }
}

/// What a centre update means for the trajectory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mark {
    /// First position of a new trajectory.
    First,
    /// A position along the way.
    Along,
    /// The crossing of the interception column: the trajectory's last position.
    End,
}

/// One centre-of-mass update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Centre {
    /// Trajectory id (from 1, new on every detection).
    pub trajectory: u32,
    /// Mean time of the averaged events, µs.
    pub t_us: i64,
    /// Column.
    pub x: f64,
    /// Row.
    pub y: f64,
    /// Place in the trajectory.
    pub mark: Mark,
}

#[derive(Debug, Clone)]
enum State {
    Detecting,
    Tracking,
    /// Crossed the interception column: ignore the ball until it leaves.
    Finished {
        since_us: i64,
    },
}

/// The tracker.
#[derive(Debug, Clone)]
pub struct ComTracker {
    cfg: ComConfig,
    state: State,
    batch: Vec<(f64, f64, i64)>,
    queue: VecDeque<(f32, f32, i64)>,
    sum: (f64, f64, i128),
    centre: (f64, f64),
    trajectory: u32,
    /// Last time the centre moved more than Δ from `anchor` (the seed's "output").
    last_move_us: i64,
    anchor: (f64, f64),
    emitted_first: bool,
}

impl ComTracker {
    /// A tracker in detection.
    pub fn new(cfg: ComConfig) -> Self {
        ComTracker {
            cfg,
            state: State::Detecting,
            batch: Vec::with_capacity(cfg.n_events),
            queue: VecDeque::with_capacity(cfg.n_events + 1),
            sum: (0.0, 0.0, 0),
            centre: (0.0, 0.0),
            trajectory: 0,
            last_move_us: 0,
            anchor: (0.0, 0.0),
            emitted_first: false,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &ComConfig {
        &self.cfg
    }

    /// True while a trajectory is being tracked.
    pub fn is_tracking(&self) -> bool {
        matches!(self.state, State::Tracking)
    }

    /// Feeds one event; calls `out` for every centre update it causes (at most one).
    #[inline]
    pub fn push(&mut self, e: &Event, out: &mut impl FnMut(Centre)) {
        self.expire(e.t_us);
        match self.state {
            State::Detecting => self.detect(e),
            State::Tracking => self.track(e, out),
            State::Finished { since_us } => {
                // The crossed ball leaves the view within tens of ms; start detecting again
                // once the ROI has been quiet or a reset time has passed.
                let (x, y) = (e.x as f64, e.y as f64);
                let inside = (x - self.centre.0).abs() < self.cfg.roi_px / 2.0
                    && (y - self.centre.1).abs() < self.cfg.roi_px / 2.0;
                if inside {
                    self.last_move_us = e.t_us;
                }
                if e.t_us - self.last_move_us > 50_000 || e.t_us - since_us > self.cfg.reset_us {
                    self.state = State::Detecting;
                    self.batch.clear();
                }
            }
        }
    }

    /// Moves the clock without an event (to notice a lost ball during silence).
    pub fn expire(&mut self, now_us: i64) {
        if matches!(self.state, State::Tracking) && now_us - self.last_move_us > self.cfg.reset_us {
            self.state = State::Detecting;
            self.batch.clear();
        }
    }

    fn detect(&mut self, e: &Event) {
        self.batch.push((e.x as f64, e.y as f64, e.t_us));
        if self.batch.len() < self.cfg.n_events {
            return;
        }
        let n = self.batch.len() as f64;
        let (mx, my) = self
            .batch
            .iter()
            .fold((0.0, 0.0), |a, p| (a.0 + p.0, a.1 + p.1));
        let (mx, my) = (mx / n, my / n);
        let (vx, vy) = self.batch.iter().fold((0.0, 0.0), |a, p| {
            (a.0 + (p.0 - mx).powi(2), a.1 + (p.1 - my).powi(2))
        });
        let sigma = (vx / n).sqrt().max((vy / n).sqrt());
        let compact = self.cfg.k * sigma < self.cfg.roi_px / 2.0;
        // A compact blob beyond the interception column is a ball that already crossed.
        if compact && mx < self.cfg.interception_x_px {
            self.trajectory += 1;
            self.state = State::Tracking;
            self.queue.clear();
            self.sum = (0.0, 0.0, 0);
            let half = self.cfg.roi_px / 2.0;
            let batch = std::mem::take(&mut self.batch);
            for &(x, y, t) in &batch {
                if (x - mx).abs() < half && (y - my).abs() < half {
                    self.enqueue(x as f32 + 0.5, y as f32 + 0.5, t);
                }
            }
            self.batch = batch;
            self.centre = (mx + 0.5, my + 0.5);
            self.anchor = self.centre;
            self.last_move_us = e.t_us;
            self.emitted_first = false;
        }
        self.batch.clear();
    }

    #[inline]
    fn enqueue(&mut self, x: f32, y: f32, t: i64) {
        self.queue.push_back((x, y, t));
        self.sum.0 += x as f64;
        self.sum.1 += y as f64;
        self.sum.2 += t as i128;
        if self.queue.len() > self.cfg.n_events
            && let Some((ox, oy, ot)) = self.queue.pop_front()
        {
            self.sum.0 -= ox as f64;
            self.sum.1 -= oy as f64;
            self.sum.2 -= ot as i128;
        }
    }

    #[inline]
    fn track(&mut self, e: &Event, out: &mut impl FnMut(Centre)) {
        let (x, y) = (e.x as f64 + 0.5, e.y as f64 + 0.5);
        let half = self.cfg.roi_px / 2.0;
        if (x - self.centre.0).abs() >= half || (y - self.centre.1).abs() >= half {
            return;
        }
        self.enqueue(x as f32, y as f32, e.t_us);
        let n = self.queue.len() as f64;
        self.centre = (self.sum.0 / n, self.sum.1 / n);
        let t_mean = (self.sum.2 / self.queue.len() as i128) as i64;
        // "Nothing output for reset_us" = the centre did not move Δ: a blob that stays put
        // (a flickering light, a hot cluster) is released instead of holding the tracker.
        if (self.centre.0 - self.anchor.0).hypot(self.centre.1 - self.anchor.1)
            > self.cfg.delta_px.max(0.5)
        {
            self.anchor = self.centre;
            self.last_move_us = e.t_us;
        }
        let mark = if !self.emitted_first {
            self.emitted_first = true;
            Mark::First
        } else if self.centre.0 >= self.cfg.interception_x_px {
            self.state = State::Finished { since_us: e.t_us };
            Mark::End
        } else {
            Mark::Along
        };
        out(Centre {
            trajectory: self.trajectory,
            t_us: t_mean,
            x: self.centre.0,
            y: self.centre.1,
            mark,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ev(t_us: i64, x: u16, y: u16) -> Event {
        Event {
            t_us,
            x,
            y,
            polarity: 1,
            _pad: [0; 3],
        }
    }

    /// Events of a disc of radius `r` centred at (cx, cy): one event per pixel of its rim.
    fn rim(t_us: i64, cx: f64, cy: f64, r: f64) -> Vec<Event> {
        (0..32)
            .map(|k| {
                let a = k as f64 / 32.0 * std::f64::consts::TAU;
                ev(
                    t_us + k,
                    (cx + r * a.cos()) as u16,
                    (cy + r * a.sin()) as u16,
                )
            })
            .collect()
    }

    #[test]
    fn scattered_noise_is_not_detected_and_a_compact_blob_is() {
        let cfg = ComConfig {
            n_events: 64,
            ..Default::default()
        };
        let mut t = ComTracker::new(cfg);
        let mut got = vec![];
        let mut state = 12345u64;
        for i in 0..640 {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1);
            t.push(
                &ev(
                    i,
                    ((state >> 33) % 304) as u16,
                    ((state >> 17) % 240) as u16,
                ),
                &mut |c| got.push(c),
            );
        }
        assert!(
            !t.is_tracking() && got.is_empty(),
            "uniform noise has σ ≈ 88 px: k·σ > 40"
        );
        for k in 0..4 {
            for e in rim(1000 + k * 100, 100.0, 120.0, 5.0) {
                t.push(&e, &mut |c| got.push(c));
            }
        }
        assert!(t.is_tracking());
        assert!(!got.is_empty() && got[0].mark == Mark::First && got[0].trajectory == 1);
        let last = got.last().expect("updates");
        assert!(
            (last.x - 100.5).abs() < 1.0 && (last.y - 120.5).abs() < 1.0,
            "{last:?}"
        );
    }

    #[test]
    fn follows_a_moving_blob_ends_at_the_column_and_is_lost_after_silence() {
        let cfg = ComConfig {
            n_events: 64,
            interception_x_px: 200.0,
            ..Default::default()
        };
        let mut t = ComTracker::new(cfg);
        let mut got = vec![];
        // A blob moving right at 1 px per 1000 µs from x = 100.
        for step in 0..150 {
            let cx = 100.0 + step as f64;
            for e in rim(step * 1000, cx, 100.0, 4.0) {
                t.push(&e, &mut |c| got.push(c));
            }
        }
        let end = got
            .iter()
            .position(|c| c.mark == Mark::End)
            .expect("crossed the column");
        assert!(got[end].x >= 200.0 && got[end - 1].x < 200.0);
        // Positions are stamped with the mean time of their events: the centroid describes
        // where the blob was then (x ≈ 100.5 + t/1000), not where it is now.
        for c in &got[10..end] {
            let expect = 100.5 + c.t_us as f64 / 1000.0;
            assert!(
                (c.x - expect).abs() < 1.0,
                "{} vs {expect} at {}",
                c.x,
                c.t_us
            );
        }
        // After the end no more updates for that ball.
        assert_eq!(got.len(), end + 1);
        // Silence longer than reset_us: back to detection.
        let mut t = ComTracker::new(ComConfig {
            n_events: 64,
            ..Default::default()
        });
        for e in rim(0, 50.0, 50.0, 4.0)
            .iter()
            .chain(rim(100, 50.0, 50.0, 4.0).iter())
        {
            t.push(e, &mut |_| {});
        }
        assert!(t.is_tracking());
        t.expire(2_000_000);
        assert!(!t.is_tracking());
    }
}
