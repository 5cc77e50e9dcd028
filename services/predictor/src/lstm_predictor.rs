//! The LSTM behind the `EndPointPredictor` interface.

use crate::encoder::Encoder;
use crate::endpoint::{EndPoint, EndPointPredictor, TrackInput};
use crate::lstm::cell::{LstmStep, Precision};
use crate::lstm::kernels::Isa;
use crate::model::Model;

/// A loaded model with its run-time state.
#[derive(Debug, Clone)]
pub struct LstmPredictor {
    model: Model,
    step: LstmStep,
    encoder: Encoder,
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
        Self::assemble(model, step)
    }

    /// As `with_precision` with the `isa` kernel, or `None` where this CPU cannot run it.
    pub fn with_kernel(model: Model, precision: Precision, isa: Isa) -> Option<Self> {
        let step = LstmStep::with_kernel(&model.weights, precision, isa)?;
        Some(Self::assemble(model, step))
    }

    fn assemble(model: Model, step: LstmStep) -> Self {
        LstmPredictor {
            id: model.id(),
            encoder: Encoder::new(&model.meta),
            model,
            step,
        }
    }

    /// The step's matrix kernel.
    pub fn kernel(&self) -> Isa {
        self.step.kernel()
    }

    /// The parameter bytes one step reads (see `LstmStep::weight_bytes`).
    pub fn weight_bytes(&self) -> usize {
        self.step.weight_bytes()
    }

    /// The model.
    pub fn model(&self) -> &Model {
        &self.model
    }
}

impl EndPointPredictor for LstmPredictor {
    fn reset(&mut self) {
        self.step.reset();
        self.encoder.reset();
    }

    fn step(&mut self, s: &TrackInput) -> EndPoint {
        let x = self.encoder.encode(s);
        let out = self.step.step(&x);
        self.encoder.decode(out, s)
    }

    fn model_id(&self) -> u64 {
        self.id
    }
}
