//! The LSTM behind the `EndPointPredictor` interface.

use crate::endpoint::{EndPoint, EndPointPredictor, TrackInput};
use crate::lstm::cell::LstmStep;
use crate::model::Model;

/// A loaded model with its run-time state.
#[derive(Debug, Clone)]
pub struct LstmPredictor {
    model: Model,
    step: LstmStep,
    id: u64,
}

impl LstmPredictor {
    /// Prepares `model` for stepping.
    pub fn new(model: Model) -> Self {
        let step = LstmStep::new(&model.weights);
        let id = model.id();
        LstmPredictor { model, step, id }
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
        self.model.meta.normalisation.decode(out, s.t_us)
    }

    fn model_id(&self) -> u64 {
        self.id
    }
}
