//! The two arithmetics the hot-spot program runs on: f64 (with a range observer, which is how
//! the scaling plan is derived) and the bit-exact Q-format model of the coprocessor datapath
//! (`qekf_core::datapath`, `no_std`, shared with the firmware).

use std::collections::BTreeMap;

pub use qekf_core::datapath::{FixedArith, FixedStats, Recip, MODEL_ACC_BITS};

use super::program::{Arith, Buf};

/// f64 arithmetic; records the largest magnitude written to each buffer.
#[derive(Debug, Clone, Default)]
pub struct F64Arith {
    pub ranges: BTreeMap<Buf, f64>,
}

impl F64Arith {
    fn see(&mut self, buf: Buf, v: f64) -> f64 {
        let e = self.ranges.entry(buf).or_insert(0.0);
        *e = e.max(v.abs());
        v
    }
}

impl Arith for F64Arith {
    type V = f64;
    fn input(&mut self, buf: Buf, v: f64) -> f64 {
        self.see(buf, v)
    }
    fn value(&self, _buf: Buf, v: f64) -> f64 {
        v
    }
    fn dot(&mut self, out: Buf, _dst: f64, addend: Option<(Buf, f64)>, _a: Buf, _b: Buf, terms: &[(f64, f64)], subtract: bool) -> f64 {
        let sum: f64 = terms.iter().map(|(a, b)| a * b).sum();
        let base = addend.map_or(0.0, |(_, v)| v);
        self.see(out, if subtract { base - sum } else { base + sum })
    }
    fn sqrt(&mut self, out: Buf, _dst: f64, _x_buf: Buf, x: f64) -> Option<f64> {
        (x > 0.0).then(|| self.see(out, x.sqrt()))
    }
    type R = f64;
    fn recip(&mut self, _dst: f64, _x_buf: Buf, x: f64) -> Option<f64> {
        (x > 0.0).then(|| self.see(Buf::InvD, 1.0 / x))
    }
    fn scale(&mut self, out: Buf, _dst: f64, _num_buf: Buf, num: f64, inv: f64) -> f64 {
        self.see(out, num * inv)
    }
}

/// What an arithmetic tells the engine about the envelope of its plan.
pub trait EnvelopeWatch {
    /// Whether words have a bounded range (fixed point): past the envelope the engine then
    /// clamps P~ back into it ([`crate::qmodel::LeanEngine`]).
    const BOUNDED: bool;
    /// A running count of events that only happen outside the envelope: saturations of every
    /// buffer but nu~ (a saturated nu~ word belongs to a group the gate rejects, by the plan's
    /// bound on nu~) and accumulator overflows.
    fn envelope_events(&self) -> u64;
}

impl EnvelopeWatch for F64Arith {
    const BOUNDED: bool = false;
    fn envelope_events(&self) -> u64 {
        0
    }
}

impl EnvelopeWatch for FixedArith {
    const BOUNDED: bool = true;
    fn envelope_events(&self) -> u64 {
        self.stats.total_saturations() - self.stats.saturations[Buf::Nu as usize] + self.stats.acc_overflows
    }
}
