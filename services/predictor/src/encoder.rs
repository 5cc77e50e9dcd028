//! What a model sees of each track sample and how its outputs become an end point — the one
//! code path of training (`training::sequences`) and running (`LstmPredictor`), so the two
//! cannot drift apart.
//!
//! A plain model (the seed's) sees (x, y, dt) and answers the rows and the time still to go.
//! A physics-informed model also runs the physics baseline on the same samples (in the model's
//! frame, with the priors its metadata records): it sees the physics answer as two more
//! inputs and answers a *correction* to it. Trained from a zero head it starts as the physics
//! baseline, and keeping the best validation epoch means it ends no worse on its validation
//! set; what it learns is where the hand-written model is wrong (lens, perspective, bounce
//! spread, the first samples before a fit is possible).
//!
//! Either kind may also see input deltas (normalisation `delta_scale_px`): the move since
//! the previous sample, two inputs after (x, y, dt).

use crate::endpoint::{EndPoint, EndPointPredictor, TrackInput};
use crate::model::{ModelMeta, Normalisation};
use crate::physics::{PhysicsConfig, PhysicsPredictor};
use serde::{Deserialize, Serialize};

/// Most inputs a model takes: (x, y, dt), with deltas (dx, dy), and with a physics prior the
/// physics answer.
pub const MAX_INPUTS: usize = 7;
/// Physics and delta features are clamped to ± this many units: an extrapolation that has not
/// settled (one sample, a ball nearly still) or a jump in the track must not saturate the gates.
const FEATURE_LIMIT: f32 = 8.0;
/// Largest scale of any input or output unit (px or µs): a model file whose metadata scales
/// an output by more answers rows and times beyond any lab.
pub const MAX_SCALE: f64 = 1e9;
/// Smallest such scale: below a thousandth of a px or µs the scaled inputs leave f32's range
/// (a 1e-300 px input scale trained to NaN).
pub const MIN_SCALE: f64 = 1e-3;
/// The correction never shrinks below this fraction of its scale, however close the crossing.
const MIN_CORRECTION_SHARE: f64 = 0.02;

/// The physics baseline a physics-informed model corrects, and the scales of its features and
/// of the correction (metadata `physics_prior`, JSON).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhysicsPrior {
    /// The physics settings, in the model's frame (gravity and rows in its pixels).
    pub physics: PhysicsConfig,
    /// Input 3 is (ŷ_phys − y) / this, px.
    pub feature_y_scale_px: f64,
    /// Input 4 is (t̂_phys − t) / this, µs.
    pub feature_t_scale_us: f64,
    /// Output 0 is (ŷ_F − ŷ_phys) / this, px.
    pub correction_y_scale_px: f64,
    /// Output 1 is (t̂_F − t̂_phys) / this, µs.
    pub correction_t_scale_us: f64,
    /// Both corrections shrink in proportion to the time the physics says is still to go,
    /// below this horizon, µs: the extrapolation's own error shrinks as the crossing nears
    /// (to the sample noise at the end), and a correction of the same size as early on would
    /// only add the network's noise to the best answer there is.
    pub correction_horizon_us: f64,
}

impl PhysicsPrior {
    /// A prior over `physics` with scales that suit a ball flight of a few hundred pixels:
    /// features in units of 30 px and 0.1 s, corrections in units of 10 px and 20 ms (the size
    /// of the physics baseline's early errors) from half a second before the crossing on.
    pub fn new(physics: PhysicsConfig) -> Self {
        PhysicsPrior {
            physics,
            feature_y_scale_px: 30.0,
            feature_t_scale_us: 100_000.0,
            correction_y_scale_px: 10.0,
            correction_t_scale_us: 20_000.0,
            correction_horizon_us: 500_000.0,
        }
    }

    /// Returns `(key, problem)` for the first invalid value.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        for (k, v) in [
            ("feature_y_scale_px", self.feature_y_scale_px),
            ("feature_t_scale_us", self.feature_t_scale_us),
            ("correction_y_scale_px", self.correction_y_scale_px),
            ("correction_t_scale_us", self.correction_t_scale_us),
            ("correction_horizon_us", self.correction_horizon_us),
        ] {
            if !(v.is_finite() && (MIN_SCALE..=MAX_SCALE).contains(&v)) {
                return Err((k, format!("{v} is outside {MIN_SCALE:e}..={MAX_SCALE:e}")));
            }
        }
        self.physics.validate()
    }

    /// The share of the correction scales that applies with the physics answer `base` for
    /// sample `s`: the time still to go over the horizon, in [`MIN_CORRECTION_SHARE`], 1].
    fn share(&self, s: &TrackInput, base: &EndPoint) -> f64 {
        let share = (base.t_f_us - s.t_us) as f64 / self.correction_horizon_us;
        if share.is_finite() {
            share.clamp(MIN_CORRECTION_SHARE, 1.0)
        } else {
            1.0
        }
    }
}

/// `d / scale` as an input, within ± [`FEATURE_LIMIT`] (0 when not finite).
fn bounded(d: f64, scale: f64) -> f32 {
    let f = (d / scale) as f32;
    if f.is_finite() {
        f.clamp(-FEATURE_LIMIT, FEATURE_LIMIT)
    } else {
        0.0
    }
}

/// Turns samples into model inputs and model outputs into end points, for one model.
#[derive(Debug, Clone)]
pub struct Encoder {
    norm: Normalisation,
    prior: Option<(PhysicsPrior, PhysicsPredictor)>,
    /// The physics answer to the newest encoded sample (with a prior).
    base: Option<EndPoint>,
    /// The previous sample's (x, y) in this trajectory, px (with deltas).
    previous: Option<(f64, f64)>,
}

impl Encoder {
    /// The encoder of a model with this metadata.
    pub fn new(meta: &ModelMeta) -> Self {
        Encoder {
            norm: meta.normalisation,
            prior: meta.prior.as_ref().map(|p| {
                (
                    p.clone(),
                    PhysicsPredictor::new(p.physics.clone(), &meta.geometry),
                )
            }),
            base: None,
            previous: None,
        }
    }

    /// Inputs per step the model takes: 3, two more with deltas, two more with a prior.
    pub fn inputs(&self) -> usize {
        self.norm.inputs() + if self.prior.is_some() { 2 } else { 0 }
    }

    /// Forgets the trajectory in flight (the physics keeps what it learned of the bounce row,
    /// as the physics predictor always does).
    pub fn reset(&mut self) {
        if let Some((_, p)) = &mut self.prior {
            p.reset();
        }
        self.base = None;
        self.previous = None;
    }

    /// The inputs for sample `s` (the first `inputs()` are used); steps the physics.
    pub fn encode(&mut self, s: &TrackInput) -> [f32; MAX_INPUTS] {
        let [x, y, dt] = self.norm.encode(s);
        let mut v = [x, y, dt, 0.0, 0.0, 0.0, 0.0];
        let mut next = 3;
        if let Some(scale) = self.norm.delta_scale_px {
            let (px, py) = self.previous.unwrap_or((s.x_px, s.y_px));
            v[3] = bounded(s.x_px - px, scale);
            v[4] = bounded(s.y_px - py, scale);
            self.previous = Some((s.x_px, s.y_px));
            next = 5;
        }
        if let Some((prior, physics)) = &mut self.prior {
            let e = physics.step(s);
            v[next] = bounded(e.y_f_px - s.y_px, prior.feature_y_scale_px);
            v[next + 1] = bounded((e.t_f_us - s.t_us) as f64, prior.feature_t_scale_us);
            self.base = Some(e);
        }
        v
    }

    /// The training target for the newest encoded sample `s` of a trajectory crossing at
    /// (`y_f_px`, `t_f_us`).
    pub fn target(&self, s: &TrackInput, y_f_px: f64, t_f_us: i64) -> [f32; 2] {
        match (&self.prior, self.base) {
            (Some((p, _)), Some(b)) => {
                let k = p.share(s, &b);
                [
                    ((y_f_px - b.y_f_px) / (k * p.correction_y_scale_px)) as f32,
                    ((t_f_us - b.t_f_us) as f64 / (k * p.correction_t_scale_us)) as f32,
                ]
            }
            _ => self.norm.target(s, y_f_px, t_f_us),
        }
    }

    /// The end point the model's output `out` means for the newest encoded sample `s`.
    pub fn decode(&self, out: &[f32], s: &TrackInput) -> EndPoint {
        match (&self.prior, self.base) {
            (Some((p, _)), Some(b)) => {
                let k = p.share(s, &b);
                let dy = out.first().copied().unwrap_or(0.0) as f64 * k * p.correction_y_scale_px;
                let dt = out.get(1).copied().unwrap_or(0.0) as f64 * k * p.correction_t_scale_us;
                EndPoint {
                    y_f_px: b.y_f_px + dy,
                    t_f_us: b.t_f_us.saturating_add(dt.round() as i64),
                }
            }
            _ => self.norm.decode(out, s),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use evcatch_geometry::SetupConfig;
    use ipc_schema::Sampling;

    fn meta(prior: Option<PhysicsPrior>) -> ModelMeta {
        ModelMeta {
            sampling: "events".into(),
            geometry: SetupConfig::default(),
            normalisation: Normalisation::default(),
            prior,
            manifest: serde_json::Value::Null,
        }
    }

    /// A closed-form ballistic flight in the default lab: x = 20 + 600 t, y = 60 + 50 t + ½ g t².
    fn flight(k: usize) -> TrackInput {
        let t = k as f64 * 0.004;
        let g = SetupConfig::default().gravity_px_s2();
        TrackInput {
            trajectory: 1,
            t_us: (t * 1e6).round() as i64,
            dt_us: if k == 0 { 0 } else { 4000 },
            x_px: 20.0 + 600.0 * t,
            y_px: 60.0 + 50.0 * t + 0.5 * g * t * t,
            sampling: Sampling::Events,
        }
    }

    #[test]
    fn a_zero_output_is_the_physics_answer_and_targets_invert_decoding() {
        let mut enc = Encoder::new(&meta(Some(PhysicsPrior::new(PhysicsConfig::default()))));
        let mut physics = PhysicsPredictor::new(PhysicsConfig::default(), &SetupConfig::default());
        assert_eq!(enc.inputs(), 5);
        for k in 0..30 {
            let s = flight(k);
            let x = enc.encode(&s);
            let want = physics.step(&s);
            let got = enc.decode(&[0.0, 0.0], &s);
            assert_eq!(got, want, "sample {k}");
            // The features are the physics answer relative to the sample.
            let fy = ((want.y_f_px - s.y_px) / 30.0) as f32;
            assert!((x[3] - fy.clamp(-FEATURE_LIMIT, FEATURE_LIMIT)).abs() < 1e-6);
            // A model that outputs the target reproduces the label.
            let (y_f, t_f) = (150.0, 400_000);
            let tgt = enc.target(&s, y_f, t_f);
            let back = enc.decode(&tgt, &s);
            assert!((back.y_f_px - y_f).abs() < 1e-3 && (back.t_f_us - t_f).abs() <= 1);
        }
    }

    #[test]
    fn deltas_are_the_moves_since_the_previous_sample_and_come_before_the_physics() {
        let mut m = meta(Some(PhysicsPrior::new(PhysicsConfig::default())));
        m.normalisation.delta_scale_px = Some(2.0);
        let mut enc = Encoder::new(&m);
        let mut physics = PhysicsPredictor::new(PhysicsConfig::default(), &SetupConfig::default());
        assert_eq!(enc.inputs(), 7);
        for k in 0..20 {
            let s = flight(k);
            let x = enc.encode(&s);
            // x = 20 + 600 t: 2.4 px a step, 1.2 units; y from the closed form.
            let (dx, dy) = if k == 0 {
                (0.0, 0.0)
            } else {
                let p = flight(k - 1);
                (s.x_px - p.x_px, s.y_px - p.y_px)
            };
            assert!(
                (x[3] as f64 - dx / 2.0).abs() < 1e-5,
                "sample {k}: {}",
                x[3]
            );
            assert!(
                (x[4] as f64 - dy / 2.0).abs() < 1e-5,
                "sample {k}: {}",
                x[4]
            );
            let want = physics.step(&s);
            let fy = (((want.y_f_px - s.y_px) / 30.0) as f32).clamp(-FEATURE_LIMIT, FEATURE_LIMIT);
            assert!((x[5] - fy).abs() < 1e-6, "sample {k}");
        }
        assert!((enc.encode(&flight(20))[3] - 1.2).abs() < 1e-5);
        // A reset starts the next trajectory from no move.
        enc.reset();
        let x = enc.encode(&flight(7));
        assert_eq!((x[3], x[4]), (0.0, 0.0));
        // A jump (a track switching to another blob) is bounded like the physics features.
        let mut far = flight(8);
        far.x_px += 1e4;
        assert_eq!(enc.encode(&far)[3], FEATURE_LIMIT);
    }

    #[test]
    fn a_plain_model_encodes_as_its_normalisation() {
        let m = meta(None);
        let mut enc = Encoder::new(&m);
        assert_eq!(enc.inputs(), 3);
        let s = flight(3);
        let x = enc.encode(&s);
        assert_eq!(&x[..3], &m.normalisation.encode(&s));
        assert_eq!(
            enc.target(&s, 100.0, 5),
            m.normalisation.target(&s, 100.0, 5)
        );
        assert_eq!(
            enc.decode(&[0.1, 0.2], &s),
            m.normalisation.decode(&[0.1, 0.2], &s)
        );
    }
}
