//! The services' cores composed offline, in one process and deterministically: what `evcatch
//! replay`, `dataset`, `finetune` and `eval` run. It sits above the services (which never
//! depend on each other) so that the live binaries link only their own core.

pub mod dataset;
pub mod labelled_loop;
pub mod randomise;
pub mod replay;
pub mod session_fit;
pub mod truth;
