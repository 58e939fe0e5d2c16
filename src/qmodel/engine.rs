//! The hot-spot program behind the [`CovarianceEngine`] interface: the host share converts A, C,
//! R and z - h into scaled words, the program runs on an [`Arith`], and dx comes back. With
//! [`F64Arith`] this is the lean f64 filter; with [`FixedArith`] it is the bit-exact model of
//! the coprocessor.

use crate::ekf::engine::{CovarianceEngine, EngineError, Measurement};
use crate::ekf::model::{StateMat, StateVec};
use crate::{N_MEAS, N_STATE};

use super::arith::{F64Arith, FixedArith};
use super::plan::{Scaling, ScalingPlan};
use super::program::{self, Arith, Buf, MacCounts, Memory, ProgramError, UpdateForm, A_STRUCTURE, H_STRUCTURE};

/// The program, its memory and its scaling.
#[derive(Debug, Clone)]
pub struct LeanEngine<X: Arith> {
    pub arith: X,
    pub mem: Memory<X::V, X::R>,
    pub scaling: Scaling,
    pub form: UpdateForm,
    /// Multiply-accumulates of the last step, per phase.
    pub macs: MacCounts,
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
        LeanEngine { arith, mem: Memory::default(), scaling, form, macs: MacCounts::default(), name }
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

impl<X: Arith> CovarianceEngine for LeanEngine<X> {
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
        if !a.iter().chain(q_diag.iter()).all(|v| v.is_finite()) {
            return Err(EngineError::NonFinite("A or Q"));
        }
        // A~ = D^-1 A D on its static structure; anything outside it is a host bug.
        for (i, cols) in A_STRUCTURE.iter().enumerate() {
            for j in 0..N_STATE {
                if a[(i, j)] != 0.0 && !cols.contains(&j) {
                    return Err(EngineError::Backend(format!("A[{i}][{j}] = {:e} is outside the static structure", a[(i, j)])));
                }
            }
            for &j in cols.iter() {
                self.mem.a[i][j] = self.arith.input(Buf::A, a[(i, j)] * self.d(j) / self.d(i));
            }
        }
        for i in 0..N_STATE {
            self.mem.q[i] = self.arith.input(Buf::Q, q_diag[i] / (self.d(i) * self.d(i)));
        }
        self.macs = MacCounts::default();
        program::predict(&mut self.arith, &mut self.mem, &mut self.macs);
        Ok(())
    }

    fn update(&mut self, m: &Measurement) -> Result<StateVec, EngineError> {
        let rows = m.rows;
        if rows == 0 || rows > N_MEAS {
            return Err(EngineError::BadRows(rows));
        }
        let finite = m.c.rows(0, rows).iter().chain(m.innovation.rows(0, rows).iter()).chain(m.r_diag.rows(0, rows).iter()).all(|v| v.is_finite());
        if !finite {
            return Err(EngineError::NonFinite("C, z - h or R"));
        }
        if let Some(r) = (0..rows).find(|&r| m.r_diag[r] <= 0.0) {
            return Err(EngineError::Backend(format!("R[{r}] = {:e}: a measurement variance must be positive", m.r_diag[r])));
        }
        for (r, cols) in H_STRUCTURE.iter().enumerate().take(rows) {
            let w = self.scaling.row_weight(r, m.r_diag[r]);
            for j in 0..N_STATE {
                if m.c[(r, j)] != 0.0 && !cols.contains(&j) {
                    return Err(EngineError::Backend(format!("C[{r}][{j}] = {:e} is outside the static structure", m.c[(r, j)])));
                }
            }
            for &j in cols.iter() {
                self.mem.h[r][j] = self.arith.input(Buf::H, m.c[(r, j)] * w * self.d(j));
            }
            self.mem.r[r] = self.arith.input(Buf::R, m.r_diag[r] * w * w);
            self.mem.nu[r] = self.arith.input(Buf::Nu, m.innovation[r] * w);
        }
        let saved = self.mem.p;
        if let Err(e) = program::update(&mut self.arith, &mut self.mem, rows, self.form, &mut self.macs) {
            self.mem.p = saved;
            return Err(program_error(e));
        }
        let dx = StateVec::from_fn(|i, _| self.arith.value(Buf::Dx, self.mem.dx[i]) * self.d(i));
        Ok(dx)
    }

    fn covariance(&self) -> StateMat {
        StateMat::from_fn(|i, j| self.arith.value(Buf::P, self.mem.p_at(i, j)) * self.d(i) * self.d(j))
    }
}
