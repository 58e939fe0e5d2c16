//! The f64 reference EKF: models (host share), the hot-spot engine interface, and the step.

pub mod engine;
pub mod filter;
pub mod gate;
pub mod model;

pub use engine::{CovForm, CovarianceEngine, EngineError, F64Published, Measurement};
pub use filter::{replay, try_replay, Filter, LossPolicy, Replay, ReplayError, RunStats, Source, StateRow, StepReport};
pub use model::Variant;
