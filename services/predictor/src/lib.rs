//! evcatch predictor service: end-point predictors (the seed's stateful LSTM and a physics
//! baseline) behind one interface, training, and the process shell.

pub mod accuracy;
pub mod compat;
pub mod dataset;
pub mod endpoint;
pub mod handover;
pub mod lstm;
pub mod lstm_predictor;
pub mod model;
pub mod physics;
pub mod sample_check;
pub mod session;
pub mod shell;
pub mod training;

pub use endpoint::{EndPoint, EndPointPredictor, TrackInput};
pub use sample_check::{SampleCheck, SampleProblem};
