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

use evcatch_geometry::InterceptionLine;
use ipc_schema::Event;
use serde::Deserialize;
use std::collections::VecDeque;

/// A blob is detected only when its centre lies this many of its own spreads (the larger σ of
/// the batch events inside the ROI) inside the view: a ball still entering is cut by the border, and its
/// centroid sits off the ball's centre — the first samples of a trajectory would carry that
/// bias into the prediction (2σ ≈ 1.4 radii of a rim of events).
pub const EDGE_SIGMAS: f64 = 2.0;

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
}

impl Default for ComConfig {
    fn default() -> Self {
        ComConfig {
            n_events: 300,
            roi_px: 80.0,
            k: 1.036,
            delta_px: 2.0,
            reset_us: 1_000_000,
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
    /// Crossing it ends a trajectory; a blob already past it is not a new throw.
    line: InterceptionLine,
    /// The sensor's width and height, px, when known: a blob cut by its border waits.
    view: Option<(f64, f64)>,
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
    pub fn new(cfg: ComConfig, line: InterceptionLine) -> Self {
        ComTracker {
            cfg,
            line,
            view: None,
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

    /// This tracker on a `width` × `height` sensor: a blob is detected only once it is clear
    /// of the border ([`EDGE_SIGMAS`]).
    pub fn in_view(mut self, width: u16, height: u16) -> Self {
        self.view = Some((width as f64, height as f64));
        self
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
        // A compact blob beyond the interception line is a ball that already crossed.
        if compact && !self.line.crossed(mx) && self.clear_of_border(mx, my) {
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

    /// Whether the blob of the batch around (mx, my) is inside the view by [`EDGE_SIGMAS`]
    /// of its own spread (always, when the view is unknown).
    fn clear_of_border(&self, mx: f64, my: f64) -> bool {
        let Some((w, h)) = self.view else {
            return true;
        };
        let half = self.cfg.roi_px / 2.0;
        let (mut n, mut vx, mut vy) = (0.0, 0.0, 0.0);
        for &(x, y, _) in &self.batch {
            let (dx, dy) = (x - mx, y - my);
            if dx.abs() < half && dy.abs() < half {
                n += 1.0;
                vx += dx * dx;
                vy += dy * dy;
            }
        }
        if n == 0.0 {
            return false;
        }
        // Pixel x covers [x, x + 1): the centre is at +0.5, as the tracked centre is.
        let (cx, cy) = (mx + 0.5, my + 0.5);
        // The ball is round: its larger spread measures it, since a ball half in view shows
        // its full height but a sliver of its width.
        let m = EDGE_SIGMAS * (vx / n).max(vy / n).sqrt();
        cx - m >= 0.0 && cx + m <= w && cy - m >= 0.0 && cy + m <= h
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
        } else if self.line.crossed(self.centre.0) {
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
    use evcatch_geometry::Direction;

    fn ltr(column_px: f64) -> InterceptionLine {
        InterceptionLine {
            column_px,
            direction: Direction::LeftToRight,
        }
    }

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

    /// The part inside the view (x ≥ 0) of the rim of a disc of radius `r` at (cx, cy): 32
    /// events spread evenly over the visible arc (a ball entering shows only that).
    fn visible_rim(t_us: i64, cx: f64, cy: f64, r: f64) -> Vec<Event> {
        let arc: Vec<(f64, f64)> = (0..256)
            .map(|k| {
                let a = k as f64 / 256.0 * std::f64::consts::TAU;
                (cx + r * a.cos(), cy + r * a.sin())
            })
            .filter(|(x, _)| *x >= 0.0)
            .collect();
        (0..32)
            .map(|k| {
                let (x, y) = arc[k * arc.len() / 32];
                ev(t_us + k as i64, x as u16, y as u16)
            })
            .collect()
    }

    #[test]
    fn a_ball_cut_by_the_border_is_detected_once_it_is_in_view() {
        let cfg = ComConfig {
            n_events: 64,
            ..Default::default()
        };
        let feed = |t: &mut ComTracker, cx: f64, t0: i64| {
            let mut got = vec![];
            for k in 0..2 {
                for e in visible_rim(t0 + k * 100, cx, 120.0, 5.0) {
                    t.push(&e, &mut |c| got.push(c));
                }
            }
            t.is_tracking()
        };
        // Half a ball at the left border: its centroid would sit 2 px off the ball's centre.
        let mut t = ComTracker::new(cfg, ltr(290.0)).in_view(304, 240);
        assert!(!feed(&mut t, 0.5, 0), "a ball half in view is not detected");
        assert!(!feed(&mut t, 4.0, 1000), "nor one 4 px in, a radius of 5");
        assert!(feed(&mut t, 12.0, 2000), "a ball wholly in view is");
        // Without a known view (the seed's tracker) the half ball starts a trajectory.
        let mut seed = ComTracker::new(cfg, ltr(290.0));
        assert!(feed(&mut seed, 0.5, 0));
        // The same at the bottom border.
        let mut t = ComTracker::new(cfg, ltr(290.0)).in_view(304, 123);
        assert!(!feed(&mut t, 100.0, 0), "cut by the bottom row");
    }

    #[test]
    fn scattered_noise_is_not_detected_and_a_compact_blob_is() {
        let cfg = ComConfig {
            n_events: 64,
            ..Default::default()
        };
        let mut t = ComTracker::new(cfg, ltr(290.0));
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
            ..Default::default()
        };
        let mut t = ComTracker::new(cfg, ltr(200.0));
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
        let mut t = ComTracker::new(
            ComConfig {
                n_events: 64,
                ..Default::default()
            },
            ltr(290.0),
        );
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

    #[test]
    fn a_right_to_left_lab_detects_the_ball_on_the_right_and_ends_it_at_its_column() {
        let cfg = ComConfig {
            n_events: 64,
            ..Default::default()
        };
        let line = InterceptionLine {
            column_px: 100.0,
            direction: Direction::RightToLeft,
        };
        let mut t = ComTracker::new(cfg, line);
        let mut got = vec![];
        // A blob moving left at 1 px per 1000 µs from x = 250: right of the column, so a
        // left-to-right rule would call it "already crossed" and never detect it.
        for step in 0..200 {
            let cx = 250.0 - step as f64;
            for e in rim(step * 1000, cx, 100.0, 4.0) {
                t.push(&e, &mut |c| got.push(c));
            }
        }
        let end = got
            .iter()
            .position(|c| c.mark == Mark::End)
            .expect("crossed the column");
        assert!(
            got[end].x <= 100.0 && got[end - 1].x > 100.0,
            "{:?}",
            &got[end - 1..=end]
        );
        assert_eq!(got.len(), end + 1, "nothing after the crossing");
        // A blob already past the column (left of it) is not a new throw.
        let mut past = ComTracker::new(cfg, line);
        for step in 0..50 {
            for e in rim(step * 1000, 60.0 - step as f64 * 0.1, 100.0, 4.0) {
                past.push(&e, &mut |_| {});
            }
        }
        assert!(!past.is_tracking());
    }
}
