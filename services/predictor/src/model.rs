//! A trained model on disk: safetensors with PyTorch's parameter names, plus the metadata that
//! says how to feed it and read it.
//!
//! Tensors: `lstm.weight_ih_l0` [4H, 3], `lstm.weight_hh_l0` [4H, H], `lstm.bias_ih_l0` [4H],
//! `lstm.bias_hh_l0` [4H] (gates i, f, g, o), `head.weight` [2, H], `head.bias` [2], all F32 —
//! the `state_dict()` of a PyTorch module with an `nn.LSTM(3, H, batch_first=True)` named
//! `lstm` and an `nn.Linear(H, 2)` named `head`, so a model trained in PyTorch loads unchanged.
//!
//! Encoding (metadata `normalisation`, JSON; defaults shown):
//! - inputs x/`x_scale` (304), y/`y_scale` (240), dt/`dt_scale_us` (100 000 µs: 1 = 100 ms),
//!   and with `delta_scale_px` set the move since the previous sample, (Δx, Δy)/`delta_scale_px`
//!   (absent: the seed's three inputs);
//! - outputs [(ŷ_F − y)/`out_y_scale` (240), (t̂_F − t)/`out_t_scale_us` (10⁶ µs)]: the rows
//!   the ball still has to travel to its crossing (`residual_y = true`; with `false`, the
//!   crossing row itself), and the time still to go before the crossing, in seconds, both
//!   from the sample's own position and time.

use crate::encoder::PhysicsPrior;
use crate::endpoint::{EndPoint, TrackInput};
use crate::lstm::LstmWeights;
use evcatch_geometry::{Direction, SetupConfig};
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::Path;

/// Most hidden units a model may have (`train --hidden` allows 2048; the seed's is 350).
pub const MAX_HIDDEN: usize = 4096;

/// Format tag in the metadata; a file without it (or another version) is refused.
pub const FORMAT: &str = "evcatch-lstm/1";

/// How track samples map to the model's inputs and its outputs back to pixels and µs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Normalisation {
    /// Input x is x_px / x_scale.
    pub x_scale: f64,
    /// Input y is y_px / y_scale.
    pub y_scale: f64,
    /// Input dt is dt_us / dt_scale_us.
    pub dt_scale_us: f64,
    /// Output 0 is ŷ_F / out_y_scale.
    pub out_y_scale: f64,
    /// Output 1 is (t̂_F − t) / out_t_scale_us.
    pub out_t_scale_us: f64,
    /// Output 0 is the remaining drop (ŷ_F − y) / out_y_scale instead of ŷ_F / out_y_scale:
    /// the target shrinks to 0 as the ball nears the column, so late predictions are fine
    /// corrections instead of absolute rows.
    #[serde(default)]
    pub residual_y: bool,
    /// Input deltas: inputs 3 and 4 are the move since the trajectory's previous sample,
    /// (x − x₋₁)/this and (y − y₋₁)/this px (0 at a trajectory's first sample), so the
    /// network reads the velocity directly instead of differencing absolute positions in its
    /// state. `None` (the seed's model): three inputs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delta_scale_px: Option<f64>,
}

impl Default for Normalisation {
    fn default() -> Self {
        Normalisation {
            x_scale: 304.0,
            y_scale: 240.0,
            dt_scale_us: 100_000.0,
            out_y_scale: 240.0,
            out_t_scale_us: 1e6,
            residual_y: true,
            delta_scale_px: None,
        }
    }
}

impl Normalisation {
    /// Inputs per step this encoding makes: (x, y, dt), and with deltas (dx, dy).
    pub fn inputs(&self) -> usize {
        if self.delta_scale_px.is_some() { 5 } else { 3 }
    }

    /// The model input of one sample.
    #[inline]
    pub fn encode(&self, s: &TrackInput) -> [f32; 3] {
        [
            (s.x_px / self.x_scale) as f32,
            (s.y_px / self.y_scale) as f32,
            (s.dt_us as f64 / self.dt_scale_us) as f32,
        ]
    }

    /// The training target for sample `s` of a trajectory crossing at (`y_f`, `t_f`).
    #[inline]
    pub fn target(&self, s: &TrackInput, y_f_px: f64, t_f_us: i64) -> [f32; 2] {
        let y = if self.residual_y {
            y_f_px - s.y_px
        } else {
            y_f_px
        };
        [
            (y / self.out_y_scale) as f32,
            ((t_f_us - s.t_us) as f64 / self.out_t_scale_us) as f32,
        ]
    }

    /// The end point a model output means for sample `s`.
    #[inline]
    pub fn decode(&self, out: &[f32], s: &TrackInput) -> EndPoint {
        let mut y = out.first().copied().unwrap_or(0.0) as f64 * self.out_y_scale;
        if self.residual_y {
            y += s.y_px;
        }
        let tau = out.get(1).copied().unwrap_or(0.0) as f64 * self.out_t_scale_us;
        EndPoint {
            y_f_px: y,
            t_f_us: s.t_us.saturating_add(tau.round() as i64),
        }
    }
}

/// Everything about a model besides its weights.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelMeta {
    /// The sampling it was trained for (`events`, `events33hz`, `events10hz`).
    pub sampling: String,
    /// The geometry it was trained in (direction, interception column, table row, scale);
    /// files from before these keys were written were all trained in the default lab.
    pub geometry: SetupConfig,
    /// Input and output encoding of x, y and dt.
    pub normalisation: Normalisation,
    /// The physics baseline a physics-informed model corrects (two more inputs, and outputs
    /// that are corrections to it; see `encoder`); `None` for the seed's plain LSTM.
    pub prior: Option<PhysicsPrior>,
    /// How it was trained (data, seed, epochs, losses, time), free-form JSON.
    pub manifest: serde_json::Value,
}

/// Weights plus metadata.
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    /// Parameters.
    pub weights: LstmWeights,
    /// Metadata.
    pub meta: ModelMeta,
}

/// Why a model file was refused.
#[derive(Debug, thiserror::Error)]
#[error("model {path}: {message}")]
pub struct ModelError {
    /// The file.
    pub path: String,
    /// What is wrong.
    pub message: String,
}

const NAMES: [&str; 6] = [
    "lstm.weight_ih_l0",
    "lstm.weight_hh_l0",
    "lstm.bias_ih_l0",
    "lstm.bias_hh_l0",
    "head.weight",
    "head.bias",
];

fn f32s(bytes: &[u8]) -> Vec<f32> {
    bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

impl Model {
    /// Parses a model from the bytes of a safetensors file (`path` names it in errors).
    pub fn from_bytes(path: &str, bytes: &[u8]) -> Result<Self, ModelError> {
        let err = |m: String| ModelError {
            path: path.to_string(),
            message: m,
        };
        let (_, header) = SafeTensors::read_metadata(bytes)
            .map_err(|e| err(format!("not a safetensors file: {e}")))?;
        let st = SafeTensors::deserialize(bytes)
            .map_err(|e| err(format!("not a safetensors file: {e}")))?;
        let meta: HashMap<String, String> = header.metadata().clone().unwrap_or_default();
        match meta.get("format").map(String::as_str) {
            Some(FORMAT) => {}
            Some(other) => return Err(err(format!("format `{other}`, expected `{FORMAT}`"))),
            None => return Err(err(format!("no `format` metadata (expected `{FORMAT}`)"))),
        }
        // A tensor evcatch does not read means a different network (a second layer, a
        // projection) whose outputs these six alone would not reproduce.
        let mut extra: Vec<&str> = st
            .names()
            .into_iter()
            .filter(|n| !NAMES.contains(n))
            .collect();
        if !extra.is_empty() {
            extra.sort_unstable();
            return Err(err(format!(
                "tensor `{}` is not part of the 1-layer LSTM + linear head evcatch runs ({})",
                extra[0],
                NAMES.join(", ")
            )));
        }
        let mut tensors = Vec::with_capacity(6);
        for name in NAMES {
            let t = st
                .tensor(name)
                .map_err(|_| err(format!("tensor `{name}` is missing")))?;
            if t.dtype() != Dtype::F32 {
                return Err(err(format!(
                    "tensor `{name}` is {:?}, expected F32",
                    t.dtype()
                )));
            }
            tensors.push((t.shape().to_vec(), f32s(t.data())));
        }
        let (ih, hh) = (&tensors[0].0, &tensors[1].0);
        if ih.len() != 2 || hh.len() != 2 || ih[0] % 4 != 0 {
            return Err(err(format!(
                "lstm.weight_ih_l0 {ih:?} / weight_hh_l0 {hh:?} are not [4H, I] / [4H, H]"
            )));
        }
        let (hidden, input) = (ih[0] / 4, ih[1]);
        if !(1..=MAX_HIDDEN).contains(&hidden) {
            return Err(err(format!(
                "{hidden} hidden units: evcatch runs 1..={MAX_HIDDEN}"
            )));
        }
        let output = tensors[4].0.first().copied().unwrap_or(0);
        let want: [Vec<usize>; 6] = [
            vec![4 * hidden, input],
            vec![4 * hidden, hidden],
            vec![4 * hidden],
            vec![4 * hidden],
            vec![output, hidden],
            vec![output],
        ];
        for ((name, (shape, _)), w) in NAMES.iter().zip(&tensors).zip(&want) {
            if shape != w {
                return Err(err(format!(
                    "tensor `{name}` has shape {shape:?}, expected {w:?}"
                )));
            }
        }
        let prior: Option<PhysicsPrior> = match meta.get("physics_prior") {
            Some(j) => {
                let p: PhysicsPrior = serde_json::from_str(j)
                    .map_err(|e| err(format!("metadata `physics_prior`: {e}")))?;
                p.validate()
                    .map_err(|(k, m)| err(format!("metadata `physics_prior` {k}: {m}")))?;
                Some(p)
            }
            None => None,
        };
        let normalisation: Normalisation = match meta.get("normalisation") {
            Some(j) => serde_json::from_str(j)
                .map_err(|e| err(format!("metadata `normalisation`: {e}")))?,
            None => return Err(err("no `normalisation` metadata".into())),
        };
        for (k, v) in [
            ("x_scale", normalisation.x_scale),
            ("y_scale", normalisation.y_scale),
            ("dt_scale_us", normalisation.dt_scale_us),
            ("out_y_scale", normalisation.out_y_scale),
            ("out_t_scale_us", normalisation.out_t_scale_us),
        ]
        .into_iter()
        .chain(normalisation.delta_scale_px.map(|v| ("delta_scale_px", v)))
        {
            use crate::encoder::{MAX_SCALE, MIN_SCALE};
            if !(v.is_finite() && (MIN_SCALE..=MAX_SCALE).contains(&v)) {
                return Err(err(format!(
                    "normalisation {k} = {v} is outside {MIN_SCALE:e}..={MAX_SCALE:e}"
                )));
            }
        }
        let inputs = normalisation.inputs() + if prior.is_some() { 2 } else { 0 };
        if input != inputs || output != 2 {
            let with = match (normalisation.delta_scale_px.is_some(), prior.is_some()) {
                (false, false) => "",
                (true, false) => " with input deltas",
                (false, true) => " with a physics prior",
                (true, true) => " with input deltas and a physics prior",
            };
            return Err(err(format!(
                "the model maps {input} inputs to {output} outputs; evcatch needs {inputs} → 2{with}"
            )));
        }
        let mut it = tensors.into_iter().map(|(_, v)| v);
        let mut next = || it.next().unwrap_or_default();
        let weights = LstmWeights {
            input,
            hidden,
            output,
            weight_ih: next(),
            weight_hh: next(),
            bias_ih: next(),
            bias_hh: next(),
            head_weight: next(),
            head_bias: next(),
        };
        weights.check().map_err(err)?;
        let sampling = meta
            .get("sampling")
            .cloned()
            .ok_or_else(|| err("no `sampling` metadata".into()))?;
        if ipc_schema::Sampling::from_name(&sampling).is_none() {
            return Err(err(format!(
                "unknown `sampling` {sampling:?} in the metadata (events, events33hz, events10hz, \
                 frames30hz, frames60hz)"
            )));
        }
        let interception_x_px = meta
            .get("interception_x_px")
            .and_then(|v| v.parse::<f64>().ok())
            .filter(|v| v.is_finite())
            .ok_or_else(|| err("no valid `interception_x_px` metadata".into()))?;
        let mut geometry = SetupConfig {
            interception_x_px,
            ..SetupConfig::default()
        };
        if let Some(d) = meta.get("direction") {
            geometry.direction = Direction::from_name(d)
                .ok_or_else(|| err(format!("unknown `direction` {d:?} in the metadata")))?;
        }
        for (key, slot) in [
            ("table_row_px", &mut geometry.table_row_px),
            ("px_per_m", &mut geometry.px_per_m),
        ] {
            if let Some(v) = meta.get(key) {
                *slot = v
                    .parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| {
                        err(format!("`{key}` = {v:?} in the metadata is not a number"))
                    })?;
            }
        }
        geometry
            .check(None)
            .map_err(|(k, m)| err(format!("metadata {k}: {m}")))?;
        let manifest = meta
            .get("manifest")
            .and_then(|m| serde_json::from_str(m).ok())
            .unwrap_or(serde_json::Value::Null);
        Ok(Model {
            weights,
            meta: ModelMeta {
                sampling,
                geometry,
                normalisation,
                prior,
                manifest,
            },
        })
    }

    /// Loads a model file.
    pub fn load(path: &Path) -> Result<Self, ModelError> {
        let name = path.display().to_string();
        let bytes = evcatch_runtime::input::read(path, evcatch_runtime::input::MAX_DATA_BYTES)
            .map_err(|e| ModelError {
                path: name.clone(),
                message: format!("cannot read: {e}"),
            })?;
        Self::from_bytes(&name, &bytes)
    }

    /// The safetensors bytes of this model.
    pub fn to_bytes(&self) -> Result<Vec<u8>, String> {
        let w = &self.weights;
        let (h, i, o) = (w.hidden, w.input, w.output);
        let shapes: [Vec<usize>; 6] = [
            vec![4 * h, i],
            vec![4 * h, h],
            vec![4 * h],
            vec![4 * h],
            vec![o, h],
            vec![o],
        ];
        let bytes: Vec<Vec<u8>> = w
            .params()
            .iter()
            .map(|t| t.iter().flat_map(|v| v.to_le_bytes()).collect())
            .collect();
        let mut views = Vec::with_capacity(6);
        for ((name, shape), b) in NAMES.iter().zip(shapes).zip(&bytes) {
            views.push((
                name.to_string(),
                TensorView::new(Dtype::F32, shape, b).map_err(|e| e.to_string())?,
            ));
        }
        let mut meta = HashMap::new();
        meta.insert("format".to_string(), FORMAT.to_string());
        meta.insert("sampling".to_string(), self.meta.sampling.clone());
        let g = &self.meta.geometry;
        meta.insert(
            "interception_x_px".to_string(),
            g.interception_x_px.to_string(),
        );
        meta.insert("direction".to_string(), g.direction.as_str().to_string());
        meta.insert("table_row_px".to_string(), g.table_row_px.to_string());
        meta.insert("px_per_m".to_string(), g.px_per_m.to_string());
        meta.insert(
            "normalisation".to_string(),
            serde_json::to_string(&self.meta.normalisation).map_err(|e| e.to_string())?,
        );
        if let Some(p) = &self.meta.prior {
            meta.insert(
                "physics_prior".to_string(),
                serde_json::to_string(p).map_err(|e| e.to_string())?,
            );
        }
        meta.insert("manifest".to_string(), self.meta.manifest.to_string());
        safetensors::serialize(views, Some(meta)).map_err(|e| e.to_string())
    }

    /// Writes the model to a regular file (a temporary renamed into place: never
    /// half-written). A device, a symlink or a folder is refused, since the rename would
    /// replace it; the CLI writes models by its output rules instead, which handle those.
    pub fn save(&self, path: &Path) -> Result<(), ModelError> {
        let name = path.display().to_string();
        let err = |m: String| ModelError {
            path: name.clone(),
            message: m,
        };
        if std::fs::symlink_metadata(path).is_ok_and(|m| !m.is_file()) {
            return Err(err("not a regular file: refusing to replace it".into()));
        }
        let bytes = self.to_bytes().map_err(err)?;
        let tmp = path.with_extension(format!("safetensors.{}.partial", std::process::id()));
        std::fs::write(&tmp, bytes)
            .and_then(|_| std::fs::rename(&tmp, path))
            .map_err(|e| {
                let _ = std::fs::remove_file(&tmp); // a full disk leaves nothing behind
                err(format!("cannot write: {e}"))
            })
    }

    /// The model id published with every prediction.
    pub fn id(&self) -> u64 {
        self.weights.fingerprint()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> Model {
        Model {
            weights: LstmWeights::init(3, 6, 2, 1),
            meta: ModelMeta {
                sampling: "events".into(),
                geometry: SetupConfig::default(),
                normalisation: Normalisation::default(),
                prior: None,
                manifest: serde_json::json!({"epochs": 3}),
            },
        }
    }

    #[test]
    fn a_device_or_link_is_not_replaced() {
        // A link (to a device, say) stays a link; the test never points one at a real device,
        // so a regression cannot replace one.
        let dir = std::env::temp_dir().join(format!("evcatch-model-link-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let link = dir.join("m.safetensors");
        let _ = std::fs::remove_file(&link);
        std::os::unix::fs::symlink(dir.join("elsewhere"), &link).expect("symlink");
        let err = model().save(&link).expect_err("refused");
        assert!(err.to_string().contains("not a regular file"), "{err}");
        assert!(std::fs::symlink_metadata(&link).is_ok_and(|m| m.is_symlink()));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn save_and_load_round_trip_exactly() {
        let m = model();
        let bytes = m.to_bytes().expect("serialises");
        let back = Model::from_bytes("mem", &bytes).expect("loads");
        assert_eq!(back, m);
        assert_eq!(back.id(), m.id());
    }

    #[test]
    fn a_physics_informed_model_round_trips_and_needs_its_five_inputs() {
        let mut m = model();
        m.meta.prior = Some(crate::encoder::PhysicsPrior::new(
            crate::physics::PhysicsConfig::default(),
        ));
        // Three inputs with a prior: refused when loaded.
        let e = Model::from_bytes("m", &m.to_bytes().expect("serialises")).expect_err("3 inputs");
        assert!(e.to_string().contains("needs 5"), "{e}");
        m.weights = LstmWeights::init(5, 6, 2, 1);
        let back = Model::from_bytes("m", &m.to_bytes().expect("serialises")).expect("loads");
        assert_eq!(back, m);
        // Five inputs without one: refused too.
        m.meta.prior = None;
        assert!(Model::from_bytes("m", &m.to_bytes().expect("serialises")).is_err());
    }

    #[test]
    fn a_model_with_input_deltas_round_trips_and_needs_two_more_inputs() {
        let mut m = model();
        m.meta.normalisation.delta_scale_px = Some(2.0);
        let e = Model::from_bytes("m", &m.to_bytes().expect("serialises")).expect_err("3 inputs");
        assert!(
            e.to_string().contains("needs 5") && e.to_string().contains("deltas"),
            "{e}"
        );
        m.weights = LstmWeights::init(5, 6, 2, 1);
        let back = Model::from_bytes("m", &m.to_bytes().expect("serialises")).expect("loads");
        assert_eq!(back, m);
        // With a prior too: seven.
        m.meta.prior = Some(crate::encoder::PhysicsPrior::new(
            crate::physics::PhysicsConfig::default(),
        ));
        let e = Model::from_bytes("m", &m.to_bytes().expect("serialises")).expect_err("5 inputs");
        assert!(e.to_string().contains("needs 7"), "{e}");
        m.weights = LstmWeights::init(7, 6, 2, 1);
        assert_eq!(
            Model::from_bytes("m", &m.to_bytes().expect("serialises")).ok(),
            Some(m.clone())
        );
        // A scale that is not a positive number is refused.
        m.meta.normalisation.delta_scale_px = Some(0.0);
        let e = Model::from_bytes("m", &m.to_bytes().expect("serialises")).expect_err("scale 0");
        assert!(e.to_string().contains("delta_scale_px"), "{e}");
    }

    #[test]
    fn corrupt_and_mismatched_files_are_refused_with_a_reason() {
        let bytes = model().to_bytes().expect("serialises");
        let e = Model::from_bytes("m", &bytes[..bytes.len() / 2]).expect_err("truncated");
        assert!(e.to_string().contains("model m:"), "{e}");
        assert!(Model::from_bytes("m", b"garbage").is_err());
        // Wrong shapes: a head of 3 outputs.
        let mut w = model();
        w.weights = LstmWeights::init(3, 6, 3, 1);
        let e = Model::from_bytes("m", &w.to_bytes().expect("serialises")).expect_err("3 outputs");
        assert!(
            e.to_string().contains("3 → 2") || e.to_string().contains("outputs"),
            "{e}"
        );
        // No hidden units.
        let mut w = model();
        w.weights = LstmWeights::init(3, 0, 2, 1);
        let e = Model::from_bytes("m", &w.to_bytes().expect("serialises")).expect_err("hidden 0");
        assert!(e.to_string().contains("0 hidden units"), "{e}");
        // NaN weights.
        let mut w = model();
        w.weights.weight_hh[3] = f32::NAN;
        let e = Model::from_bytes("m", &w.to_bytes().expect("serialises")).expect_err("NaN");
        assert!(e.to_string().contains("NaN"), "{e}");
        // A sampling no service publishes.
        let mut w = model();
        w.meta.sampling = "events5hz".into();
        let e = Model::from_bytes("m", &w.to_bytes().expect("serialises")).expect_err("sampling");
        assert!(
            e.to_string().contains("unknown `sampling` \"events5hz\""),
            "{e}"
        );
        // A second layer's tensor beside the six evcatch reads.
        let st = SafeTensors::deserialize(&bytes).expect("parses");
        let (_, header) = SafeTensors::read_metadata(&bytes).expect("header");
        let extra = [0u8; 8];
        let mut views: Vec<(String, TensorView)> = NAMES
            .iter()
            .map(|n| {
                let t = st.tensor(n).expect("tensor");
                let v = TensorView::new(t.dtype(), t.shape().to_vec(), t.data()).expect("view");
                (n.to_string(), v)
            })
            .collect();
        views.push((
            "lstm.weight_ih_l1".into(),
            TensorView::new(Dtype::F32, vec![2], &extra).expect("view"),
        ));
        let two = safetensors::serialize(views, header.metadata().clone()).expect("two layers");
        let e = Model::from_bytes("m", &two).expect_err("extra tensor");
        assert!(
            e.to_string()
                .contains("tensor `lstm.weight_ih_l1` is not part"),
            "{e}"
        );
        // Missing metadata.
        let raw =
            safetensors::serialize(Vec::<(String, TensorView)>::new(), None).expect("empty file");
        assert!(
            Model::from_bytes("m", &raw)
                .expect_err("no format")
                .to_string()
                .contains("format")
        );
    }

    #[test]
    fn encoding_round_trips_the_end_point() {
        let n = Normalisation {
            residual_y: false,
            ..Default::default()
        };
        let s = TrackInput {
            trajectory: 1,
            t_us: 1_000_000,
            dt_us: 50_000,
            x_px: 152.0,
            y_px: 60.0,
            sampling: ipc_schema::Sampling::Events,
        };
        let t = n.target(&s, 180.0, 1_250_000);
        assert_eq!(t, [0.75, 0.25]);
        assert_eq!(
            n.decode(&t, &s),
            EndPoint {
                y_f_px: 180.0,
                t_f_us: 1_250_000
            }
        );
        assert_eq!(n.encode(&s), [0.5, 0.25, 0.5]);
        let r = Normalisation::default();
        let t = r.target(&s, 180.0, 1_250_000);
        assert_eq!(t, [0.5, 0.25], "120 rows still to go");
        assert_eq!(
            r.decode(&t, &s),
            EndPoint {
                y_f_px: 180.0,
                t_f_us: 1_250_000
            }
        );
    }
}
