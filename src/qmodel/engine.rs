//! The hot-spot program behind the [`CovarianceEngine`] interface: the host share converts A, C,
//! R and z - h into scaled words, the program runs on an [`Arith`], and dx comes back. With
//! [`F64Arith`] this is the lean f64 filter; with [`FixedArith`] it is the bit-exact model of
//! the coprocessor.

use crate::ekf::engine::{Correction, CovarianceEngine, Decision, EngineError, Measurement};
use crate::ekf::model::{StateMat, StateVec};
use crate::N_STATE;

use super::arith::{EnvelopeWatch, F64Arith, FixedArith};
use super::plan::{Input, Scaling, ScalingPlan};
use super::program::{self, Arith, Buf, MacCounts, Memory, ProgramError, UpdateForm};

/// The program, its memory and its scaling.
#[derive(Debug, Clone)]
pub struct LeanEngine<X: Arith> {
    pub arith: X,
    pub mem: Memory<X::V, X::R>,
    pub scaling: Scaling,
    pub form: UpdateForm,
    /// Multiply-accumulates of the last step, per phase.
    pub macs: MacCounts,
    /// The last step left the envelope ([`CovarianceEngine::out_of_envelope`]).
    pub left_envelope: bool,
    /// States whose P~_ii passed 1 (its calibrated maximum) in the last step, as a bit mask.
    pub p_past_max: u32,
    events_at_step: u64,
    name: String,
}

/// The lean program in f64 (scaled units are exact in real arithmetic, so this is the
/// reference the fixed-point model is measured against when isolating quantisation).
pub type F64Lean = LeanEngine<F64Arith>;
/// The bit-exact Q-format model of the coprocessor.
pub type FixedEngine = LeanEngine<FixedArith>;

impl F64Lean {
    pub fn f64(scaling: Scaling, form: UpdateForm) -> Self {
        LeanEngine::new(F64Arith::default(), scaling, form, "f64-lean".into())
    }
}

impl FixedEngine {
    pub fn fixed(plan: &ScalingPlan, form: UpdateForm) -> Self {
        let name = format!("fixed (W = {}, {:?})", plan.word_bits, plan.rounding);
        LeanEngine::new(plan.arith(), plan.scaling.clone(), form, name)
    }
}

impl<X: Arith> LeanEngine<X> {
    pub fn new(arith: X, scaling: Scaling, form: UpdateForm, name: String) -> Self {
        LeanEngine {
            arith,
            mem: Memory::default(),
            scaling,
            form,
            macs: MacCounts::default(),
            left_envelope: false,
            p_past_max: 0,
            events_at_step: 0,
            name,
        }
    }

    fn d(&self, i: usize) -> f64 {
        self.scaling.state_scale(i)
    }
}

fn program_error(e: ProgramError) -> EngineError {
    match e {
        ProgramError::NotPositiveDefinite { pivot, value } => EngineError::NotPositiveDefinite { pivot, value },
    }
}

impl<X: Arith + EnvelopeWatch> CovarianceEngine for LeanEngine<X> {
    fn name(&self) -> String {
        self.name.clone()
    }

    fn reset(&mut self, p0: &StateMat) {
        for i in 0..N_STATE {
            for j in 0..=i {
                let v = p0[(i, j)] / (self.d(i) * self.d(j));
                self.mem.p[i][j] = self.arith.input(Buf::P, v);
            }
        }
    }

    fn predict(&mut self, a: &StateMat, q_diag: &StateVec) -> Result<(), EngineError> {
        // The step's envelope events start before its inputs' conversions (a saturated A~ word
        // is one), as in `CoprocEngine` and the M3's filter.
        self.events_at_step = self.arith.envelope_events();
        self.left_envelope = false;
        let (arith, mem) = (&mut self.arith, &mut self.mem);
        self.scaling.predict_inputs(a, q_diag, |inp| {
            let w = arith.input(inp.buf(), inp.value());
            match inp {
                Input::A(i, j, _) => mem.a[i][j] = w,
                Input::Q(i, _) => mem.q[i] = w,
                _ => {}
            }
            Ok(())
        })?;
        self.macs = MacCounts::default();
        program::predict(&mut self.arith, &mut self.mem, &mut self.macs);
        Ok(())
    }

    fn update(&mut self, m: &Measurement) -> Result<Correction, EngineError> {
        let rows = m.rows;
        let (arith, mem) = (&mut self.arith, &mut self.mem);
        self.scaling.update_inputs(m, |inp| {
            let w = arith.input(inp.buf(), inp.value());
            match inp {
                Input::H(r, j, _) => mem.h[r][j] = w,
                Input::R(r, _) => mem.r[r] = w,
                Input::Nu(r, _) => mem.nu[r] = w,
                _ => {}
            }
            Ok(())
        })?;
        let saved = self.mem.p;
        program::innovation(&mut self.arith, &mut self.mem, rows, &mut self.macs);
        let gate = match &m.gate {
            Some(th) => program::gate(&mut self.arith, &mut self.mem, rows, th, |_, _| {}),
            None => Decision::default(),
        };
        if let Err(e) = program::finish(&mut self.arith, &mut self.mem, rows, self.form, &mut self.macs) {
            self.mem.p = saved;
            return Err(program_error(e));
        }
        let dx = StateVec::from_fn(|i, _| self.arith.value(Buf::Dx, self.mem.dx[i]) * self.d(i));
        Ok(Correction { dx, gate })
    }

    fn covariance(&self) -> StateMat {
        StateMat::from_fn(|i, j| self.arith.value(Buf::P, self.mem.p_at(i, j)) * self.d(i) * self.d(j))
    }

    /// The end of a step: the envelope check. The step left the envelope if a word other than
    /// nu~ saturated, an accumulator overflowed, or some P~_ii ended above its limit
    /// ([`Scaling::p_limit`]: 1, or 4^-bump; P_ii past its calibrated maximum). In a bounded arithmetic (fixed point) every such state i is then
    /// clamped back into the envelope: P~_ii <- the plan's `p_clamp[i]` (the largest P~_ii
    /// over the calibration) and row and column i of P~ <- 0 (P stays symmetric and positive
    /// semi-definite: the other states keep their covariance, state i gets the largest
    /// variance the envelope has and no correlation). When the data returns, the
    /// measurements pull P~ back down and the flag stops.
    fn end_step(&mut self) -> Result<(), EngineError> {
        let mut past = 0u32;
        for i in 0..N_STATE {
            if self.arith.value(Buf::P, self.mem.p[i][i]) > self.scaling.p_limit(i) {
                past |= 1 << i;
            }
        }
        if X::BOUNDED && past != 0 {
            let zero = self.arith.input(Buf::P, 0.0);
            let clamp: [X::V; N_STATE] =
                core::array::from_fn(|i| if past & (1 << i) != 0 { self.arith.input(Buf::P, self.scaling.p_clamp[i]) } else { zero });
            self.mem.clamp_p(past, |i| clamp[i], zero);
        }
        self.p_past_max = past;
        // An unbounded arithmetic (f64) has no envelope: it only reports where P~ went.
        self.left_envelope = X::BOUNDED && (past != 0 || self.arith.envelope_events() != self.events_at_step);
        Ok(())
    }

    fn out_of_envelope(&self) -> bool {
        self.left_envelope
    }
}
