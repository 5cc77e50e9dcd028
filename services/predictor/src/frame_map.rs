//! A learned model predicts in the geometry it was trained in (its metadata says which: the
//! direction of travel, the interception column, the table row, the scale). A lab with another
//! geometry is served by mapping its samples into the model's frame — mirrored so the flight
//! runs the model's way, shifted so the interception column and the table coincide, scaled by
//! the ratio of the scales — and the model's answer back. Time is not touched. The map is a
//! similarity of the image, so ballistic flight stays ballistic (gravity in px/s² scales with
//! px/m) and the model sees the kind of tracks it learned from.

use crate::endpoint::{EndPoint, EndPointPredictor, TrackInput};
use crate::physics::PhysicsConfig;
use evcatch_geometry::SetupConfig;

/// The similarity from a lab's image to a model's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameMap {
    lab: SetupConfig,
    model: SetupConfig,
    /// Model px per lab px.
    scale: f64,
}

impl FrameMap {
    /// The map from `lab` to `model`.
    pub fn between(lab: &SetupConfig, model: &SetupConfig) -> Self {
        FrameMap {
            lab: *lab,
            model: *model,
            scale: model.px_per_m / lab.px_per_m,
        }
    }

    /// Whether the two frames are the same (nothing to map).
    pub fn is_identity(&self) -> bool {
        let (l, m) = (&self.lab, &self.model);
        l.direction == m.direction
            && l.interception_x_px == m.interception_x_px
            && l.table_row_px == m.table_row_px
            && l.px_per_m == m.px_per_m
    }

    /// A lab column in the model's frame: the same distance still to travel, scaled.
    pub fn x(&self, x: f64) -> f64 {
        let ahead = self.scale * self.lab.line().ahead(x);
        self.model.interception_x_px - self.model.direction.sign() * ahead
    }

    /// A lab row in the model's frame: the same height above the table, scaled.
    pub fn y(&self, y: f64) -> f64 {
        self.model.table_row_px + self.scale * (y - self.lab.table_row_px)
    }

    /// The lab's physics settings as the model's frame sees them: every length scaled, the
    /// bounce row mapped (gravity and the bounce row resolved from the lab first), so a
    /// physics predictor in the model's frame answers what the lab's own would, mapped.
    pub fn physics(&self, cfg: &PhysicsConfig) -> PhysicsConfig {
        let c = cfg.resolved(&self.lab);
        let k = self.scale;
        PhysicsConfig {
            gravity_px_s2: c.gravity_px_s2.map(|g| g * k),
            gravity_sigma_px_s2: c.gravity_sigma_px_s2 * k,
            horizontal_accel_sigma_px_s2: c.horizontal_accel_sigma_px_s2 * k,
            bounce_row_px: c.bounce_row_px.map(|r| self.y(r)),
            bounce_row_sigma_px: c.bounce_row_sigma_px * k,
            bounce_window_px: c.bounce_window_px * k,
            bounce_hysteresis_px: c.bounce_hysteresis_px * k,
            noise_px: c.noise_px * k,
            default_vx_px_s: c.default_vx_px_s * k,
            ..c
        }
    }

    /// A model row back in the lab's frame.
    pub fn y_back(&self, y: f64) -> f64 {
        self.lab.table_row_px + (y - self.model.table_row_px) / self.scale
    }
}

/// A predictor that answers in a lab's frame while thinking in its own.
pub struct Mapped<P> {
    inner: P,
    map: FrameMap,
}

impl<P> Mapped<P> {
    /// `inner` served through `map`.
    pub fn new(inner: P, map: FrameMap) -> Self {
        Mapped { inner, map }
    }
}

impl<P: EndPointPredictor> EndPointPredictor for Mapped<P> {
    fn reset(&mut self) {
        self.inner.reset();
    }

    fn step(&mut self, s: &TrackInput) -> EndPoint {
        let inner = TrackInput {
            x_px: self.map.x(s.x_px),
            y_px: self.map.y(s.y_px),
            ..*s
        };
        let e = self.inner.step(&inner);
        EndPoint {
            y_f_px: self.map.y_back(e.y_f_px),
            t_f_us: e.t_f_us,
        }
    }

    fn model_id(&self) -> u64 {
        self.inner.model_id()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use evcatch_geometry::Direction;

    fn lab_b() -> SetupConfig {
        SetupConfig {
            interception_x_px: 14.0,
            direction: Direction::RightToLeft,
            table_row_px: 150.0,
            px_per_m: 185.0,
            ..Default::default()
        }
    }

    #[test]
    fn the_line_and_the_table_map_onto_the_models_and_distances_scale() {
        let m = FrameMap::between(&lab_b(), &SetupConfig::default());
        assert!(!m.is_identity());
        // The line maps onto the line, the table onto the table.
        assert!((m.x(14.0) - 290.0).abs() < 1e-9);
        assert!((m.y(150.0) - 222.0).abs() < 1e-9);
        // 185 lab px right of the line (1 m still to travel, right to left) is 200 model px
        // left of the model's line (1 m still to travel, left to right).
        assert!((m.x(14.0 + 185.0) - 90.0).abs() < 1e-9);
        // 0.5 m above the table: 92.5 lab px up, 100 model px up; and back.
        assert!((m.y(150.0 - 92.5) - 122.0).abs() < 1e-9);
        assert!((m.y_back(122.0) - 57.5).abs() < 1e-9);
        let same = FrameMap::between(&SetupConfig::default(), &SetupConfig::default());
        assert!(same.is_identity());
        assert_eq!(same.x(123.0), 123.0);
    }

    /// The physics of lab B, mapped into the default frame, answers there what lab B's own
    /// physics answers in lab B, mapped: a closed-form flight rendered in both frames.
    #[test]
    fn mapped_physics_answers_as_the_labs_own() {
        use crate::physics::PhysicsPredictor;
        let (lab, model) = (lab_b(), SetupConfig::default());
        let map = FrameMap::between(&lab, &model);
        let cfg = PhysicsConfig::default();
        let mut own = PhysicsPredictor::new(cfg.clone(), &lab);
        let mut seen = PhysicsPredictor::new(map.physics(&cfg), &model);
        let g = lab.gravity_px_s2();
        for k in 0..60 {
            let t = k as f64 * 0.003;
            // Right to left from x = 250 at 500 px/s, falling from row 40.
            let (x, y) = (250.0 - 500.0 * t, 40.0 + 30.0 * t + 0.5 * g * t * t);
            let s = TrackInput {
                trajectory: 1,
                t_us: (t * 1e6).round() as i64,
                dt_us: if k == 0 { 0 } else { 3000 },
                x_px: x,
                y_px: y,
                sampling: ipc_schema::Sampling::Events,
            };
            let a = own.step(&s);
            let b = seen.step(&TrackInput {
                x_px: map.x(x),
                y_px: map.y(y),
                ..s
            });
            assert!(
                (map.y_back(b.y_f_px) - a.y_f_px).abs() < 1e-6 * (1.0 + a.y_f_px.abs()),
                "sample {k}: {} vs {}",
                map.y_back(b.y_f_px),
                a.y_f_px
            );
            assert!((b.t_f_us - a.t_f_us).abs() <= 1, "sample {k}");
        }
    }

    /// A predictor that answers "the ball crosses at its current row, now".
    struct Here;
    impl EndPointPredictor for Here {
        fn reset(&mut self) {}
        fn step(&mut self, s: &TrackInput) -> EndPoint {
            EndPoint {
                y_f_px: s.y_px,
                t_f_us: s.t_us,
            }
        }
        fn model_id(&self) -> u64 {
            1
        }
    }

    #[test]
    fn answers_come_back_in_the_labs_rows() {
        let mut p = Mapped::new(Here, FrameMap::between(&lab_b(), &SetupConfig::default()));
        let e = p.step(&TrackInput {
            trajectory: 1,
            t_us: 5,
            dt_us: 0,
            x_px: 100.0,
            y_px: 120.0,
            sampling: ipc_schema::Sampling::Events,
        });
        assert!((e.y_f_px - 120.0).abs() < 1e-9 && e.t_f_us == 5);
    }
}
