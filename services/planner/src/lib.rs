//! evcatch planner service: the convergence test, the strategies (conv, dec, closed-loop), the
//! pixel→height calibration, and its process shell.

pub mod calibration;
pub mod config;
pub mod convergence;
pub mod intercept;
pub mod plan;
pub mod shell;
