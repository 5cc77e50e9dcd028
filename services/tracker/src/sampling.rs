//! From centre updates to track samples: full rate, spatial sampling (a sample every Δ px of
//! motion, the paper's `events`), and temporal subsampling of the full-rate track (the latest
//! position every 1/33 s or 1/10 s).

use crate::com::{Centre, Mark};
use ipc_schema::{Sampling, Stamp, TRACK_END, TRACK_FIRST, TrackSample};

/// One track sample, before it is stamped for the wire.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackPoint {
    /// Trajectory id.
    pub trajectory: u32,
    /// Time of the position, µs.
    pub t_us: i64,
    /// Time since this trajectory's previous sample, µs (0 for the first).
    pub dt_us: i64,
    /// Column.
    pub x: f64,
    /// Row.
    pub y: f64,
    /// First sample of its trajectory.
    pub first: bool,
    /// Last sample (the crossing of the interception column).
    pub end: bool,
}

impl TrackPoint {
    /// The wire sample of this point (sampled by `sampling`, numbered `sequence`, trajectory
    /// id as given), unstamped: the one place a track point's fields are copied, used by the
    /// live shell and the offline chain alike — so both see the same f32 positions.
    pub fn to_sample(&self, sampling: Sampling, sequence: u64, trajectory_id: u32) -> TrackSample {
        let flags = if self.first { TRACK_FIRST } else { 0 } | if self.end { TRACK_END } else { 0 };
        TrackSample {
            stamp: Stamp {
                data_time_us: self.t_us,
                publish_time_ns: 0,
            },
            sequence,
            trajectory_id,
            sampling: sampling as u8,
            flags,
            _pad: [0; 2],
            t_us: self.t_us,
            dt_us: self.dt_us,
            x_px: self.x as f32,
            y_px: self.y as f32,
        }
    }
}

/// Turns centre updates into samples of one sampling mode.
#[derive(Debug, Clone)]
pub struct Sampler {
    mode: Sampling,
    delta_px: f64,
    period_us: i64,
    trajectory: u32,
    last_out: Option<(i64, f64, f64)>,
    latest: Option<Centre>,
    latest_sent: bool,
    next_tick_us: i64,
}

impl Sampler {
    /// A sampler; `delta_px` is used by `Events`, the periods by the temporal modes.
    /// Frame modes behave like `Full` (every frame's centroid is a sample).
    pub fn new(mode: Sampling, delta_px: f64) -> Self {
        let period_us = match mode {
            Sampling::Events33Hz => 1_000_000 / 33,
            Sampling::Events10Hz => 100_000,
            _ => 0,
        };
        Sampler {
            mode,
            delta_px,
            period_us,
            trajectory: 0,
            last_out: None,
            latest: None,
            latest_sent: true,
            next_tick_us: 0,
        }
    }

    /// The sampling mode.
    pub fn mode(&self) -> Sampling {
        self.mode
    }

    fn emit(&mut self, c: &Centre, end: bool, out: &mut impl FnMut(TrackPoint)) {
        let first = self.last_out.is_none() || c.trajectory != self.trajectory;
        let dt = if first {
            0
        } else {
            self.last_out.map_or(0, |l| (c.t_us - l.0).max(0))
        };
        self.trajectory = c.trajectory;
        self.last_out = Some((c.t_us, c.x, c.y));
        out(TrackPoint {
            trajectory: c.trajectory,
            t_us: c.t_us,
            dt_us: dt,
            x: c.x,
            y: c.y,
            first,
            end,
        });
    }

    /// Takes one centre update; `now_us` is the time of the event that caused it.
    pub fn push(&mut self, c: Centre, now_us: i64, out: &mut impl FnMut(TrackPoint)) {
        if c.trajectory != self.trajectory || c.mark == Mark::First {
            // A new trajectory: temporal ticks restart from its first position.
            self.last_out = None;
            self.next_tick_us = now_us;
        }
        match self.mode {
            Sampling::Events => {
                let moved = self
                    .last_out
                    .is_none_or(|l| (c.x - l.1).hypot(c.y - l.2) > self.delta_px);
                if moved || c.mark == Mark::End {
                    self.emit(&c, c.mark == Mark::End, out);
                }
            }
            Sampling::Events33Hz | Sampling::Events10Hz => {
                self.tick(now_us, out);
                self.latest = Some(c);
                self.latest_sent = false;
                if self.last_out.is_none() || c.mark == Mark::End {
                    self.emit(&c, c.mark == Mark::End, out);
                    self.latest_sent = true;
                }
            }
            _ => self.emit(&c, c.mark == Mark::End, out),
        }
    }

    /// Lets the clock reach `now_us`: temporal modes emit the latest position at each tick.
    pub fn tick(&mut self, now_us: i64, out: &mut impl FnMut(TrackPoint)) {
        if self.period_us == 0 {
            return;
        }
        while self.last_out.is_some() && now_us >= self.next_tick_us + self.period_us {
            self.next_tick_us += self.period_us;
            if let (Some(c), false) = (self.latest, self.latest_sent) {
                self.emit(&c, false, out);
                self.latest_sent = true;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn c(traj: u32, t_us: i64, x: f64, mark: Mark) -> Centre {
        Centre {
            trajectory: traj,
            t_us,
            x,
            y: 10.0,
            mark,
        }
    }

    #[test]
    fn spatial_sampling_outputs_every_delta_px_and_the_end() {
        let mut s = Sampler::new(Sampling::Events, 2.0);
        let mut got = vec![];
        s.push(c(1, 0, 0.0, Mark::First), 0, &mut |p| got.push(p));
        for i in 1..=50 {
            s.push(
                c(1, i * 100, i as f64 * 0.25, Mark::Along),
                i * 100,
                &mut |p| got.push(p),
            );
        }
        s.push(c(1, 5_100, 12.6, Mark::End), 5_100, &mut |p| got.push(p));
        let xs: Vec<f64> = got.iter().map(|p| p.x).collect();
        assert_eq!(xs, vec![0.0, 2.25, 4.5, 6.75, 9.0, 11.25, 12.6]);
        assert!(got[0].first && got[0].dt_us == 0 && got[1].dt_us == 900);
        assert!(got.last().is_some_and(|p| p.end));
    }

    #[test]
    fn temporal_sampling_gives_the_latest_position_each_period() {
        let mut s = Sampler::new(Sampling::Events10Hz, 2.0);
        let mut got = vec![];
        s.push(c(1, 0, 0.0, Mark::First), 0, &mut |p| got.push(p));
        for i in 1..=350 {
            // updates every ms
            s.push(c(1, i * 1000, i as f64, Mark::Along), i * 1000, &mut |p| {
                got.push(p)
            });
        }
        let t: Vec<i64> = got.iter().map(|p| p.t_us).collect();
        // First sample, then at every 100 ms tick the latest update before it.
        assert_eq!(t, vec![0, 99_000, 199_000, 299_000]);
        // A new trajectory starts its own ticks.
        s.push(c(2, 400_000, 5.0, Mark::First), 400_000, &mut |p| {
            got.push(p)
        });
        assert!(
            got.last()
                .is_some_and(|p| p.first && p.trajectory == 2 && p.dt_us == 0)
        );
    }
}
