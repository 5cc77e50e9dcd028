//! The LSTM behind the `EndPointPredictor` interface.

use crate::endpoint::{EndPoint, EndPointPredictor, TrackInput};
use crate::lstm::cell::{LstmStep, Precision};
use crate::lstm::kernels::Isa;
use crate::model::Model;

/// A loaded model with its run-time state.
#[derive(Debug, Clone)]
pub struct LstmPredictor {
    model: Model,
    step: LstmStep,
    id: u64,
}

impl LstmPredictor {
    /// Prepares `model` for stepping with f32 weights.
    pub fn new(model: Model) -> Self {
        Self::with_precision(model, Precision::F32)
    }

    /// Prepares `model` for stepping with its matrix stored in `precision`.
    pub fn with_precision(model: Model, precision: Precision) -> Self {
        let step = LstmStep::with_precision(&model.weights, precision);
        let id = model.id();
        LstmPredictor { model, step, id }
    }

    /// As `with_precision` with the `isa` kernel, or `None` where this CPU cannot run it.
    pub fn with_kernel(model: Model, precision: Precision, isa: Isa) -> Option<Self> {
        let step = LstmStep::with_kernel(&model.weights, precision, isa)?;
        let id = model.id();
        Some(LstmPredictor { model, step, id })
    }

    /// The step's matrix kernel.
    pub fn kernel(&self) -> Isa {
        self.step.kernel()
    }

    /// The model.
    pub fn model(&self) -> &Model {
        &self.model
    }
}

impl EndPointPredictor for LstmPredictor {
    fn reset(&mut self) {
        self.step.reset();
    }

    fn step(&mut self, s: &TrackInput) -> EndPoint {
        let x = self.model.meta.normalisation.encode(s);
        let out = self.step.step(&x);
        self.model.meta.normalisation.decode(out, s)
    }

    fn model_id(&self) -> u64 {
        self.id
    }
}
