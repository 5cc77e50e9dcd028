//! The LSTM: weights in PyTorch's layout, the cell shared by inference and training, a
//! run-time step that allocates nothing, and batched back-propagation through time.

pub mod cell;
pub mod kernels;
pub mod select;
pub mod train;
pub mod weights;

pub use weights::LstmWeights;
