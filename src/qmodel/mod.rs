//! The bit-accurate Q-format model of the hot spots: the lean hot-spot program
//! ([`program`]), the arithmetics it runs on ([`arith`]: f64 and fixed point), the scaling plan
//! ([`plan`]) and the engine that puts them behind [`crate::ekf::CovarianceEngine`]
//! ([`engine`]). The arithmetic itself is specified once, in `qekf_core::qformat`.

pub mod arith;
pub mod coproc;
pub mod engine;
pub mod microcode;
pub mod plan;
pub mod program;

pub use arith::{F64Arith, FixedArith, FixedStats};
pub use engine::{F64Lean, FixedEngine, LeanEngine};
pub use plan::{Ranges, Scaling, ScalingPlan};
pub use program::{Buf, UpdateForm};
