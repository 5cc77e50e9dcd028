//! The simulator: throws one after another, rendered into events (and optionally frames), with
//! ground truth. Deterministic for a seed: the throws, the sensor noise and the frame noise
//! come from three separate random streams, so changing the sensor model or turning frames on
//! does not change which throws are made.

use super::ball::BallPhysics;
use super::esim::{Disc, EsimConfig, EventSensor};
use super::frames::{FrameConfig, FrameImage, render};
use super::throws::{Throw, ThrowDistribution, draw_throw};
use evcatch_geometry::SetupConfig;
use evcatch_geometry::camera_model::{Camera, LensConfig};
use ipc_schema::{Event, Stamp, TRUTH_CROSSING_KNOWN, TRUTH_IN_VIEW, Truth};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::Deserialize;

/// `[camera.sim]`: everything about the simulated world and sensor.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// Seed of every random choice.
    pub seed: u64,
    /// Number of throws, then only background noise (0 = throw forever).
    pub throws: u32,
    /// Period of truth samples during a throw, µs.
    pub truth_period_us: i64,
    /// Simulated time of the first throw, s.
    pub first_throw_s: f64,
    /// Camera intrinsics and pose.
    pub lens: LensConfig,
    /// Event sensor model.
    pub sensor: EsimConfig,
    /// Ball physics.
    pub ball: BallPhysics,
    /// Throw distribution.
    pub distribution: ThrowDistribution,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            seed: 1,
            throws: 0,
            truth_period_us: 1_000,
            first_throw_s: 0.5,
            lens: LensConfig::default(),
            sensor: EsimConfig::default(),
            ball: BallPhysics::default(),
            distribution: ThrowDistribution::default(),
        }
    }
}

impl SimConfig {
    /// Returns `(key, problem)` for the first invalid value; keys are dotted
    /// (`sensor.contrast_on`).
    pub fn validate(&self) -> Result<(), (String, String)> {
        let nest = |p: &str, r: Result<(), (&'static str, String)>| {
            r.map_err(|(k, m)| (format!("{p}.{k}"), m))
        };
        nest("lens", self.lens.validate())?;
        nest("sensor", self.sensor.validate())?;
        nest("ball", self.ball.validate())?;
        nest("distribution", self.distribution.validate())?;
        if !(100..=1_000_000).contains(&self.truth_period_us) {
            return Err((
                "truth_period_us".into(),
                format!("{} is outside 100..=1000000", self.truth_period_us),
            ));
        }
        if !(self.first_throw_s.is_finite() && (0.0..=3600.0).contains(&self.first_throw_s)) {
            return Err((
                "first_throw_s".into(),
                format!("{} is outside 0..=3600", self.first_throw_s),
            ));
        }
        Ok(())
    }
}

/// What a finished throw was (one row of `truth.csv`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThrowRecord {
    /// Throw counter from 0.
    pub throw: u32,
    /// Start of the flight (ball entering the view), µs.
    pub t_start_us: i64,
    /// Crossing of the interception column, µs.
    pub t_cross_us: i64,
    /// Image row of the ball centre at the crossing.
    pub y_cross_px: f64,
    /// The interception column.
    pub x_cross_px: f64,
    /// Height of the ball centre above the table at the crossing, m.
    pub z_cross_m: f64,
    /// From entering the view to the crossing, s.
    pub duration_s: f64,
    /// Ball speed at the crossing, m/s.
    pub speed_mps: f64,
    /// Bounces before the crossing.
    pub bounces: u32,
}

/// Why the simulator cannot go on.
#[derive(Debug, Clone, thiserror::Error)]
pub enum SimError {
    /// A configuration value is invalid.
    #[error("[camera.sim] {0}: {1}")]
    Config(String, String),
    /// The distribution's acceptance ranges admit (almost) no throw.
    #[error(
        "no throw satisfies the distribution's ranges in {0} draws or several seconds of flights; widen [camera.sim.distribution]"
    )]
    NoThrow(u32),
}

/// The running simulation.
#[derive(Debug)]
pub struct Simulator {
    cfg: SimConfig,
    camera: Camera,
    sensor: EventSensor,
    frames: Option<FrameConfig>,
    throw_rng: Pcg64Mcg,
    sensor_rng: Pcg64Mcg,
    frame_rng: Pcg64Mcg,
    t_us: i64,
    setup: SetupConfig,
    current: Option<Throw>,
    next_start_us: i64,
    next_id: u32,
    next_truth_us: i64,
    next_frame_us: i64,
    records: Vec<ThrowRecord>,
}

impl Simulator {
    /// A simulator at time 0 rendering the lab `setup` (direction, interception column, table
    /// row, scale) through `cfg`'s lens, with optional frame camera.
    pub fn new(
        cfg: &SimConfig,
        frames: Option<FrameConfig>,
        setup: &SetupConfig,
    ) -> Result<Self, SimError> {
        cfg.validate().map_err(|(k, m)| SimError::Config(k, m))?;
        setup
            .check(Some((cfg.lens.width, cfg.lens.height)))
            .map_err(|(k, m)| SimError::Config(format!("[setup] {k}"), m))?;
        if let Some(f) = &frames {
            f.validate()
                .map_err(|(k, m)| SimError::Config(format!("frames.{k}"), m))?;
        }
        let mut sensor_rng = Pcg64Mcg::seed_from_u64(cfg.seed ^ 0x5EED_5E45_0000_0001);
        let sensor = EventSensor::new(cfg.sensor, cfg.lens.width, cfg.lens.height, &mut sensor_rng);
        Ok(Simulator {
            camera: Camera::new(cfg.lens, setup),
            setup: *setup,
            sensor,
            frames,
            throw_rng: Pcg64Mcg::seed_from_u64(cfg.seed),
            sensor_rng,
            frame_rng: Pcg64Mcg::seed_from_u64(cfg.seed ^ 0xF2A3_E000_0000_0002),
            t_us: 0,
            current: None,
            next_start_us: (cfg.first_throw_s * 1e6) as i64,
            next_id: 0,
            next_truth_us: 0,
            next_frame_us: 0,
            records: vec![],
            cfg: cfg.clone(),
        })
    }

    /// Simulated time reached so far, µs.
    pub fn now_us(&self) -> i64 {
        self.t_us
    }

    /// The throws completed so far.
    pub fn records(&self) -> &[ThrowRecord] {
        &self.records
    }

    /// True when the configured number of throws is done (never for `throws = 0`).
    pub fn all_throws_done(&self) -> bool {
        self.cfg.throws > 0 && self.records.len() as u32 >= self.cfg.throws
    }

    /// The camera model.
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// Image column of a camera-frame column: the camera on the other side of the table (a
    /// right-to-left setup) sees the throw plane mirrored. The throws are flown in the camera's
    /// own frame, where the ball always enters on the left.
    fn image_u(&self, u: f64) -> f64 {
        self.setup.direction.mirror_u(u, self.cfg.lens.width)
    }

    fn disc_at(&self, t_us: i64) -> Option<Disc> {
        let throw = self.current.as_ref()?;
        let (x, z) = throw.position(t_us)?;
        let (u, v, r) = self.camera.project_ball(x, z, self.cfg.ball.radius_m)?;
        Some(Disc {
            u: self.image_u(u),
            v,
            r,
        })
    }

    fn start_throw_if_due(&mut self) -> Result<(), SimError> {
        if self.current.is_some() || self.all_throws_done() || self.t_us < self.next_start_us {
            return Ok(());
        }
        const TRIES: u32 = 100_000;
        let column_u = self.image_u(self.setup.interception_x_px);
        let throw = draw_throw(
            &mut self.throw_rng,
            &self.cfg.distribution,
            &self.cfg.ball,
            &self.camera,
            column_u,
            self.next_id,
            self.next_start_us,
            TRIES,
        )
        .ok_or(SimError::NoThrow(TRIES))?;
        self.next_id += 1;
        self.next_truth_us = throw.t_start_us;
        self.current = Some(throw);
        Ok(())
    }

    fn finish_throw_if_over(&mut self) {
        let Some(t) = &self.current else { return };
        if self.t_us < t.t_end_us() {
            return;
        }
        self.records.push(ThrowRecord {
            throw: t.id,
            t_start_us: t.t_start_us,
            t_cross_us: t.t_cross_us,
            y_cross_px: t.y_cross_px,
            x_cross_px: self.setup.interception_x_px,
            z_cross_m: t.z_cross_m,
            duration_s: t.time_to_cross_s(),
            speed_mps: t.speed_cross_mps,
            bounces: t.bounces_before_crossing,
        });
        let g = self.cfg.distribution.gap_s;
        let gap = if g[0] == g[1] {
            g[0]
        } else {
            self.throw_rng.random_range(g[0]..g[1])
        };
        self.next_start_us = t.t_end_us() + (gap * 1e6) as i64;
        self.current = None;
    }

    /// Step end from `t_us`: short enough that the ball moves ≤ `max_step_px`, and never past
    /// `limit` or a throw boundary.
    fn step_end(&self, limit: i64) -> i64 {
        let max = self.cfg.sensor.max_step_us;
        let mut end = (self.t_us + max).min(limit);
        if let Some(t) = &self.current {
            end = end.min(t.t_end_us().max(self.t_us + 1));
            if let (Some(a), Some(b)) = (self.disc_at(self.t_us), self.disc_at(self.t_us + 100)) {
                let speed_px_per_us = (b.u - a.u).hypot(b.v - a.v) / 100.0;
                if speed_px_per_us > 0.0 {
                    let dt = (self.cfg.sensor.max_step_px / speed_px_per_us) as i64;
                    end = end.min(self.t_us + dt.clamp(10, max));
                }
            }
        } else if !self.all_throws_done() && self.next_start_us > self.t_us {
            end = end.min(self.next_start_us);
        }
        end.max(self.t_us + 1)
    }

    fn truth(&self, t_us: i64, throw: &Throw) -> Option<Truth> {
        let (x, z) = throw.position(t_us)?;
        let (u, v, _) = self.camera.project_ball(x, z, self.cfg.ball.radius_m)?;
        let u = self.image_u(u);
        let w = self.cfg.lens.width as f64;
        let h = self.cfg.lens.height as f64;
        let in_view = (0.0..w).contains(&u) && (0.0..h).contains(&v);
        Some(Truth {
            stamp: Stamp {
                data_time_us: t_us,
                publish_time_ns: 0,
            },
            throw_id: throw.id,
            flags: TRUTH_CROSSING_KNOWN | if in_view { TRUTH_IN_VIEW } else { 0 },
            x_px: u as f32,
            y_px: v as f32,
            x_m: x,
            y_m: 0.0,
            z_m: z,
            crossing_time_us: throw.t_cross_us,
            crossing_y_px: throw.y_cross_px as f32,
            crossing_z_m: throw.z_cross_m as f32,
        })
    }

    /// Advances the simulation to `t_end_us`, appending the events (time-ordered), truth
    /// samples and frames of that interval.
    pub fn advance(
        &mut self,
        t_end_us: i64,
        events: &mut Vec<Event>,
        truth: &mut Vec<Truth>,
        frames: &mut Vec<FrameImage>,
    ) -> Result<(), SimError> {
        while self.t_us < t_end_us {
            self.start_throw_if_due()?;
            let t1 = self.step_end(t_end_us);
            let (d0, d1) = (self.disc_at(self.t_us), self.disc_at(t1));
            self.sensor
                .step(self.t_us, t1, d0, d1, &mut self.sensor_rng, events);
            if let Some(throw) = &self.current {
                while self.next_truth_us <= t1 && self.next_truth_us <= throw.t_end_us() {
                    if self.next_truth_us > self.t_us || self.next_truth_us == throw.t_start_us {
                        truth.extend(self.truth(self.next_truth_us, throw));
                    }
                    self.next_truth_us += self.cfg.truth_period_us;
                }
            }
            if let Some(fc) = self.frames {
                let period = fc.period_us();
                while self.next_frame_us + period <= t1 {
                    let t0 = self.next_frame_us;
                    let exposure = ((period as f64) * fc.exposure_fraction) as i64;
                    let (w, h) = (self.cfg.lens.width, self.cfg.lens.height);
                    let mut rng =
                        std::mem::replace(&mut self.frame_rng, Pcg64Mcg::seed_from_u64(0));
                    frames.push(render(
                        &fc,
                        w,
                        h,
                        t0,
                        t0 + exposure,
                        |t| self.disc_at(t),
                        &mut rng,
                    ));
                    self.frame_rng = rng;
                    self.next_frame_us += period;
                }
            }
            self.t_us = t1;
            self.finish_throw_if_over();
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(cfg: &SimConfig, until_us: i64) -> (Vec<Event>, Vec<Truth>, Vec<ThrowRecord>) {
        let mut sim = Simulator::new(cfg, None, &SetupConfig::default()).expect("valid config");
        let (mut ev, mut tr, mut fr) = (vec![], vec![], vec![]);
        let mut t = 0;
        while t < until_us {
            t += 1_000;
            sim.advance(t, &mut ev, &mut tr, &mut fr)
                .expect("simulates");
        }
        (ev, tr, sim.records().to_vec())
    }

    #[test]
    fn the_same_seed_gives_the_same_events_and_throws_are_independent_of_the_sensor() {
        let cfg = SimConfig {
            throws: 2,
            ..Default::default()
        };
        let (e1, t1, r1) = run(&cfg, 4_000_000);
        let (e2, _, r2) = run(&cfg, 4_000_000);
        assert_eq!(e1.len(), e2.len());
        assert!(e1 == e2);
        assert_eq!(r1, r2);
        assert!(!t1.is_empty());
        let quieter = SimConfig {
            sensor: EsimConfig {
                background_rate_hz: 0.0,
                ..Default::default()
            },
            ..cfg.clone()
        };
        let (_, _, r3) = run(&quieter, 4_000_000);
        assert_eq!(r1, r3, "same throws whatever the sensor noise");
    }

    #[test]
    fn events_are_time_ordered_inside_the_sensor_and_follow_the_ball() {
        let cfg = SimConfig {
            throws: 1,
            ..Default::default()
        };
        let (ev, truth, rec) = run(&cfg, 3_000_000);
        assert_eq!(rec.len(), 1);
        assert!(ev.windows(2).all(|w| w[0].t_us <= w[1].t_us));
        assert!(ev.iter().all(|e| e.x < 304 && e.y < 240 && e.polarity <= 1));
        // Events during the flight cluster around the true ball position.
        let r = rec[0];
        let mid = (r.t_start_us + r.t_cross_us) / 2;
        let tr = truth
            .iter()
            .min_by_key(|t| (t.stamp.data_time_us - mid).abs())
            .expect("truth");
        let near: Vec<&Event> = ev.iter().filter(|e| (e.t_us - mid).abs() < 2_000).collect();
        let close = near
            .iter()
            .filter(|e| (e.x as f32 - tr.x_px).hypot(e.y as f32 - tr.y_px) < 10.0)
            .count();
        assert!(
            close * 10 > near.len() * 8,
            "{close} of {} events near the ball",
            near.len()
        );
        // Truth crossing equals the record.
        assert!(truth.iter().all(|t| t.crossing_time_us == r.t_cross_us));
    }
}
