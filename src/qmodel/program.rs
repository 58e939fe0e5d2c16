//! The lean hot-spot program lives in `qekf_core::program` (`no_std`: the firmware runs the
//! same code); this module re-exports it.

pub use qekf_core::program::*;
