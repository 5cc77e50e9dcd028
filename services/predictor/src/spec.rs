//! Which predictor to run, parsed once — from the `[predictor]` section or from a CLI flag —
//! and the one factory that builds it. The live shell, `replay`, `predict`, `accuracy` and the
//! evaluation all go through here, so the word `physics` and the weight precision are read in
//! one place.

use crate::endpoint::EndPointPredictor;
use crate::frame_map::{FrameMap, Mapped};
use crate::lstm::cell::Precision;
use crate::lstm::select::{ISA_ENV, KernelChoice, time_precisions};
use crate::lstm_predictor::LstmPredictor;
use crate::model::Model;
use crate::physics::{PhysicsConfig, PhysicsPredictor};
use evcatch_geometry::SetupConfig;
use ipc_schema::Sampling;
use std::path::{Path, PathBuf};

/// The word that names the physics baseline where a model file could stand.
pub const PHYSICS: &str = "physics";

/// A predictor to build.
#[derive(Debug, Clone, PartialEq)]
pub enum PredictorSpec {
    /// The ballistic baseline with these parameters.
    Physics(PhysicsConfig),
    /// A trained LSTM from a `.safetensors` file.
    Lstm {
        /// The model file.
        path: PathBuf,
        /// Weight storage of the run-time step: one, or several to time at load and keep the
        /// fastest of (`precision = "auto"`).
        precisions: Vec<Precision>,
        /// The step's kernel (`EVCATCH_LSTM_ISA` overrides it).
        kernel: KernelChoice,
    },
}

/// Why a predictor could not be built.
#[derive(Debug, thiserror::Error)]
pub enum SpecError {
    /// The model file is missing, unreadable or malformed.
    #[error("{0}")]
    Model(String),
    /// The physics parameters are out of range.
    #[error("[predictor.physics] {0}: {1}")]
    Physics(&'static str, String),
    /// The kernel asked for cannot run here, or `EVCATCH_LSTM_ISA` is malformed.
    #[error("{0}")]
    Kernel(String),
    /// The model's metadata names a sampling this build does not know.
    #[error("{path}: unknown sampling `{name}` in the model metadata")]
    Sampling {
        /// The model file.
        path: PathBuf,
        /// The name found.
        name: String,
    },
}

/// A built predictor and what it was built for.
pub struct BuiltPredictor {
    /// The predictor.
    pub predictor: Box<dyn EndPointPredictor + Send>,
    /// The sampling a learned model was trained on (`None`: the baseline answers any).
    pub sampling: Option<Sampling>,
    /// The geometry a learned model was trained in (`None` for the baseline, which works in
    /// the lab's own); the lab's samples are mapped into it.
    pub trained_in: Option<SetupConfig>,
}

impl std::fmt::Debug for BuiltPredictor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BuiltPredictor")
            .field("sampling", &self.sampling)
            .field("trained_in", &self.trained_in)
            .finish()
    }
}

impl PredictorSpec {
    /// `model` as written in a config or on the command line: `physics`, or a model file
    /// (relative paths resolved by `resolve`).
    pub fn parse(
        model: &str,
        precision: Precision,
        physics: &PhysicsConfig,
        resolve: impl Fn(&Path) -> PathBuf,
    ) -> Self {
        if model.trim() == PHYSICS {
            PredictorSpec::Physics(physics.clone())
        } else {
            PredictorSpec::Lstm {
                path: resolve(Path::new(model)),
                precisions: vec![precision],
                kernel: KernelChoice::Auto,
            }
        }
    }

    /// Whether this is the physics baseline.
    pub fn is_physics(&self) -> bool {
        matches!(self, PredictorSpec::Physics(_))
    }

    /// A short name for reports: `physics` or the model file's stem.
    pub fn label(&self) -> String {
        match self {
            PredictorSpec::Physics(_) => PHYSICS.into(),
            PredictorSpec::Lstm { path, .. } => path
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| path.display().to_string()),
        }
    }

    /// Builds the predictor for the lab `setup` (loads and checks the model file; a model
    /// trained in another geometry answers through a [`FrameMap`]).
    pub fn build(&self, setup: &SetupConfig) -> Result<BuiltPredictor, SpecError> {
        match self {
            PredictorSpec::Physics(cfg) => {
                cfg.validate().map_err(|(k, m)| SpecError::Physics(k, m))?;
                Ok(BuiltPredictor {
                    predictor: Box::new(PhysicsPredictor::new(cfg.clone(), setup)),
                    sampling: None,
                    trained_in: None,
                })
            }
            PredictorSpec::Lstm {
                path,
                precisions,
                kernel,
            } => {
                let m = Model::load(path).map_err(|e| SpecError::Model(e.to_string()))?;
                let sampling =
                    Sampling::from_name(&m.meta.sampling).ok_or_else(|| SpecError::Sampling {
                        path: path.clone(),
                        name: m.meta.sampling.clone(),
                    })?;
                let trained_in = m.meta.geometry;
                let (choice, from) = match KernelChoice::from_env().map_err(SpecError::Kernel)? {
                    Some(c) => (c, ISA_ENV),
                    None => (*kernel, "config"),
                };
                let kernel_err =
                    |e: String| SpecError::Kernel(format!("{from}: kernel {}: {e}", choice.name()));
                let precision = match precisions.as_slice() {
                    [] => Precision::default(),
                    [only] => *only,
                    several => {
                        // ~2000 steps of each: a few tens of ms, once.
                        let timed = time_precisions(&m.weights, choice, several, 2000)
                            .map_err(kernel_err)?;
                        let list: Vec<String> = timed
                            .iter()
                            .map(|t| {
                                format!(
                                    "{} {} {:.1} µs",
                                    t.precision.name(),
                                    t.isa.name(),
                                    t.median_ns / 1e3
                                )
                            })
                            .collect();
                        tracing::info!(timed = %list.join(", "), "precision auto: the fastest on this CPU is chosen");
                        timed[0].precision
                    }
                };
                let isa = choice.resolve(precision).map_err(kernel_err)?;
                let lstm = LstmPredictor::with_kernel(m, precision, isa).ok_or_else(|| {
                    kernel_err(format!("the {} kernel does not run here", isa.name()))
                })?;
                tracing::info!(
                    model = %path.display(),
                    precision = precision.name(),
                    kernel = isa.name(),
                    asked = choice.name(),
                    by = from,
                    "LSTM step kernel chosen"
                );
                let map = FrameMap::between(setup, &trained_in);
                let predictor: Box<dyn EndPointPredictor + Send> = if map.is_identity() {
                    Box::new(lstm)
                } else {
                    Box::new(Mapped::new(lstm, map))
                };
                Ok(BuiltPredictor {
                    predictor,
                    sampling: Some(sampling),
                    trained_in: Some(trained_in),
                })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn physics_is_the_one_word_and_anything_else_a_model_path() {
        let phys = PhysicsConfig::default();
        let here = |p: &Path| Path::new("/cfg").join(p);
        assert!(PredictorSpec::parse("physics", Precision::I16, &phys, here).is_physics());
        assert_eq!(
            PredictorSpec::parse("m/e.safetensors", Precision::F16, &phys, here),
            PredictorSpec::Lstm {
                path: "/cfg/m/e.safetensors".into(),
                precisions: vec![Precision::F16],
                kernel: KernelChoice::Auto,
            }
        );
    }

    #[test]
    fn a_missing_model_is_one_error_naming_the_file() {
        let spec = PredictorSpec::Lstm {
            path: "/nonexistent/x.safetensors".into(),
            precisions: vec![Precision::F32],
            kernel: KernelChoice::Auto,
        };
        let e = spec
            .build(&SetupConfig::default())
            .expect_err("no such file")
            .to_string();
        assert!(e.contains("/nonexistent/x.safetensors"), "{e}");
    }

    #[test]
    fn the_shipped_models_carry_their_sampling() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models");
        for (file, want) in [
            ("events.safetensors", Sampling::Events),
            ("events33hz.safetensors", Sampling::Events33Hz),
            ("events10hz.safetensors", Sampling::Events10Hz),
        ] {
            let spec = PredictorSpec::Lstm {
                path: Path::new(dir).join(file),
                precisions: vec![Precision::F32],
                kernel: KernelChoice::Auto,
            };
            let built = spec
                .build(&SetupConfig::default())
                .expect("shipped model loads");
            assert_eq!(built.sampling, Some(want), "{file}");
        }
    }
}
