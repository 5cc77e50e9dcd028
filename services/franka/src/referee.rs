//! The referee of the simulation: from the ball's crossing (truth) and the gripper's height
//! over time it decides hit or miss. The gripper is 2 cm tall and the ball's radius is 2.5 cm,
//! so the gripper touches the ball when their centres are within 3.5 cm at the crossing.

use std::collections::VecDeque;

/// Gripper half-height plus ball radius, m (the seed's 3.5 cm budget).
pub const HIT_TOLERANCE_M: f64 = 0.01 + 0.025;

/// Gripper history kept, µs (longer than any throw's crossing delay).
const HISTORY_US: i64 = 3_000_000;

/// Where and when the ball crosses the interception line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Crossing {
    /// Throw counter (simulation) or row of the truth file.
    pub throw_id: u32,
    /// Crossing time, µs (sensor time base).
    pub t_us: i64,
    /// Ball centre height above the table at the crossing, m.
    pub ball_z_m: f64,
}

/// The verdict for one throw.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Verdict {
    /// Throw counter.
    pub throw_id: u32,
    /// Crossing time, µs.
    pub t_us: i64,
    /// Whether the gripper touched the ball.
    pub hit: bool,
    /// Gripper height minus ball height at the crossing, m.
    pub error_z_m: f64,
    /// Ball height, m.
    pub ball_z_m: f64,
    /// Gripper height, m.
    pub gripper_z_m: f64,
    /// Trajectory the gripper's motion served at the crossing (0 = none).
    pub trajectory: u32,
}

/// Collects crossings and gripper heights; judges each crossing once its time has passed.
#[derive(Debug, Default)]
pub struct Referee {
    pending: Vec<Crossing>,
    judged: Vec<u32>,
    history: VecDeque<(i64, f64, u32)>,
}

impl Referee {
    /// An empty referee.
    pub fn new() -> Self {
        Referee::default()
    }

    /// Announces a crossing (repeats of a known throw are ignored; non-finite ones dropped).
    pub fn expect(&mut self, c: Crossing) {
        if !c.ball_z_m.is_finite()
            || self.judged.contains(&c.throw_id)
            || self.pending.iter().any(|p| p.throw_id == c.throw_id)
        {
            return;
        }
        self.pending.push(c);
    }

    /// Records the gripper height at `t_us` (times must not go backwards; older ones are dropped).
    pub fn record(&mut self, t_us: i64, gripper_z_m: f64, trajectory: u32) {
        if self.history.back().is_some_and(|(t, _, _)| *t >= t_us) {
            return;
        }
        self.history.push_back((t_us, gripper_z_m, trajectory));
        while self
            .history
            .front()
            .is_some_and(|(t, _, _)| *t < t_us - HISTORY_US)
        {
            self.history.pop_front();
        }
    }

    fn gripper_at(&self, t_us: i64) -> Option<(f64, u32)> {
        let i = self.history.partition_point(|(t, _, _)| *t < t_us);
        if i == 0 || i >= self.history.len() {
            return self
                .history
                .get(i)
                .filter(|(t, _, _)| *t == t_us)
                .map(|(_, z, tr)| (*z, *tr));
        }
        let (t0, z0, _) = self.history[i - 1];
        let (t1, z1, tr) = self.history[i];
        let f = (t_us - t0) as f64 / (t1 - t0) as f64;
        Some((z0 + (z1 - z0) * f, tr))
    }

    /// Judges every crossing whose time the gripper history has passed.
    pub fn verdicts(&mut self) -> Vec<Verdict> {
        let Some(&(latest, _, _)) = self.history.back() else {
            return vec![];
        };
        let mut out = vec![];
        let mut i = 0;
        while i < self.pending.len() {
            let c = self.pending[i];
            if c.t_us > latest {
                i += 1;
                continue;
            }
            self.pending.swap_remove(i);
            self.judged.push(c.throw_id);
            if let Some((z, trajectory)) = self.gripper_at(c.t_us) {
                let error = z - c.ball_z_m;
                out.push(Verdict {
                    throw_id: c.throw_id,
                    t_us: c.t_us,
                    hit: error.abs() <= HIT_TOLERANCE_M,
                    error_z_m: error,
                    ball_z_m: c.ball_z_m,
                    gripper_z_m: z,
                    trajectory,
                });
            }
        }
        if self.judged.len() > 1024 {
            self.judged.drain(..512);
        }
        out.sort_by_key(|v| v.t_us);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hit_within_three_and_a_half_centimetres_at_the_crossing_time() {
        let mut r = Referee::new();
        r.expect(Crossing {
            throw_id: 0,
            t_us: 10_500,
            ball_z_m: 0.30,
        });
        r.expect(Crossing {
            throw_id: 1,
            t_us: 20_000,
            ball_z_m: 0.30,
        });
        r.expect(Crossing {
            throw_id: 0,
            t_us: 10_500,
            ball_z_m: 0.30,
        });
        // Gripper rises 1 cm per ms from 0.2 m at t = 0.
        for k in 0..=15 {
            r.record(k * 1000, 0.2 + 0.01 * k as f64, 4);
        }
        let v = r.verdicts();
        assert_eq!(v.len(), 1, "the second crossing is still ahead");
        // At 10.5 ms the gripper is at 0.305 m (interpolated): 5 mm above the ball.
        assert!((v[0].gripper_z_m - 0.305).abs() < 1e-12 && v[0].hit && v[0].trajectory == 4);
        for k in 16..=25 {
            r.record(k * 1000, 0.2 + 0.01 * k as f64, 4);
        }
        let v = r.verdicts();
        // At 20 ms: 0.4 m, 10 cm off.
        assert_eq!(v.len(), 1);
        assert!(!v[0].hit && (v[0].error_z_m - 0.1).abs() < 1e-12);
        assert!(r.verdicts().is_empty(), "judged once");
    }

    #[test]
    fn just_inside_the_budget_hits_just_outside_misses_and_nan_is_ignored() {
        let mut r = Referee::new();
        r.expect(Crossing {
            throw_id: 5,
            t_us: 0,
            ball_z_m: 0.466,
        });
        r.expect(Crossing {
            throw_id: 6,
            t_us: 0,
            ball_z_m: 0.534 + 0.002,
        });
        r.expect(Crossing {
            throw_id: 7,
            t_us: 0,
            ball_z_m: f64::NAN,
        });
        r.record(0, 0.5, 0);
        let v = r.verdicts();
        assert_eq!(v.len(), 2);
        let hit = |id| v.iter().find(|x| x.throw_id == id).map(|x| x.hit);
        assert_eq!(hit(5), Some(true));
        assert_eq!(hit(6), Some(false));
    }
}
