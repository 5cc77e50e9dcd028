//! evcatch predictor service: end-point predictors (the seed's stateful LSTM and a physics
//! baseline) behind one interface, training, and the process shell.

pub mod accuracy;
pub mod compat;
pub mod encoder;
pub mod endpoint;
pub mod frame_map;
pub mod gamma;
pub mod handover;
pub mod labelled;
pub mod lstm;
pub mod lstm_predictor;
pub mod model;
pub mod paired;
pub mod physics;
pub mod sample_check;
pub mod session;
pub mod shell;
pub mod spec;
pub mod training;

pub use endpoint::{EndPoint, EndPointPredictor, TrackInput};
pub use sample_check::{SampleCheck, SampleProblem};
