//! The scaling plan the unit tests of the ROM share (built once per test binary).

use std::sync::OnceLock;

use qekf_core::qformat::Rounding;

use crate::qmodel::plan::DEFAULT_MARGIN_BITS;
use crate::qmodel::{Ranges, ScalingPlan};

fn ranges() -> &'static Ranges {
    static R: OnceLock<Ranges> = OnceLock::new();
    R.get_or_init(|| {
        let setup = crate::setup::Setup::vendored().unwrap();
        let trace = crate::trace::Trace::vendored().unwrap();
        Ranges::calibrate(&setup, &trace, true)
    })
}

/// The vendored-trace plan (what `qekf cycles` and `hdl/` use).
pub(super) fn plan(w: u32) -> ScalingPlan {
    ranges().plan(w, Rounding::Nearest, DEFAULT_MARGIN_BITS).unwrap()
}
