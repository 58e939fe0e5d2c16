//! The coprocessor as the host sees it: a word memory laid out by [`MemMap`] and two commands.
//! [`CoprocEngine`] puts any [`Coprocessor`] (the sequencer's Rust model [`Machine`], the
//! RustHDL circuit, the Verilated circuit) behind [`CovarianceEngine`], doing exactly what the
//! M3 driver does: scale and quantise the host's A, Q, C, R and z - h, write them, start one
//! step command (prediction and update; the prediction alone in a step without an update),
//! wait, read dx (and P for reports).

use qekf_core::datapath::FixedStats;
use qekf_core::program::{Arith, Buf, UpdateForm, A_STRUCTURE, H_STRUCTURE, N_MEAS, N_STATE};

use super::microcode::{self, Addr, Machine, MachineError, MemMap, Microcode};
use super::plan::{Input, Scaling, ScalingPlan};
use super::FixedArith;
use crate::ekf::engine::{Correction, CovarianceEngine, Decision, EngineError, Measurement};
use crate::ekf::model::{StateMat, StateVec};

/// What a coprocessor offers its host.
pub trait Coprocessor {
    fn name(&self) -> String;
    fn write_word(&mut self, addr: Addr, raw: i64) -> Result<(), EngineError>;
    fn read_word(&mut self, addr: Addr) -> Result<i64, EngineError>;
    /// P <- A P A^T + Q.
    fn predict(&mut self) -> Result<(), EngineError>;
    /// The update over `rows` measurement rows; a non-positive pivot is
    /// [`EngineError::NotPositiveDefinite`] with P left as it was.
    fn update(&mut self, rows: usize, form: UpdateForm) -> Result<(), EngineError>;
    /// A whole step: the prediction, then the update (A, Q, H, R and nu all written before).
    /// The hardware runs it as one command (`CTRL.START_STEP`); this default is the two
    /// commands in turn, which leaves the same memory.
    fn step(&mut self, rows: usize, form: UpdateForm) -> Result<(), EngineError> {
        self.predict()?;
        self.update(rows, form)
    }
    /// Sticky saturation and overflow counts.
    fn stats(&self) -> FixedStats;
}

/// The sequencer's Rust model as a coprocessor: microcode compiled once, run by [`Machine`].
#[derive(Debug, Clone)]
pub struct ModelCoprocessor {
    pub machine: Machine,
    predict: Microcode,
    updates: Vec<((usize, UpdateForm), Microcode)>,
}

impl ModelCoprocessor {
    pub fn new(plan: &ScalingPlan) -> Self {
        let machine = Machine::new(plan.formats, plan.rounding);
        let predict = microcode::compile_predict(&machine.map);
        let updates = [6, N_MEAS]
            .into_iter()
            .flat_map(|r| [UpdateForm::Symmetric, UpdateForm::Published].map(|f| ((r, f), microcode::compile_update(&machine.map, r, f))))
            .collect();
        ModelCoprocessor { machine, predict, updates }
    }
}

fn machine_error(e: MachineError, value: f64) -> EngineError {
    match e {
        MachineError::NotPositiveDefinite { pivot } => EngineError::NotPositiveDefinite { pivot: pivot as usize, value },
        MachineError::BadAddress(a) => EngineError::Backend(format!("microcode addresses word {a} outside the memory")),
    }
}

impl Coprocessor for ModelCoprocessor {
    fn name(&self) -> String {
        "model".into()
    }
    fn write_word(&mut self, addr: Addr, raw: i64) -> Result<(), EngineError> {
        let slot = self.machine.mem.get_mut(addr as usize).ok_or_else(|| EngineError::Backend(format!("write to word {addr} outside the memory")))?;
        *slot = raw;
        Ok(())
    }
    fn read_word(&mut self, addr: Addr) -> Result<i64, EngineError> {
        self.machine.mem.get(addr as usize).copied().ok_or_else(|| EngineError::Backend(format!("read of word {addr} outside the memory")))
    }
    fn predict(&mut self) -> Result<(), EngineError> {
        self.machine.run(&self.predict).map_err(|e| machine_error(e, 0.0))
    }
    fn update(&mut self, rows: usize, form: UpdateForm) -> Result<(), EngineError> {
        let code = self.updates.iter().find(|(k, _)| *k == (rows, form)).map(|(_, c)| c).ok_or(EngineError::BadRows(rows))?;
        // P is written only after the Cholesky, so a failing pivot leaves it as it was.
        self.machine.run(code).map_err(|e| {
            let v = self.machine.formats[Buf::TmpL as usize].to_f64(self.machine.tmp);
            machine_error(e, v)
        })
    }
    fn stats(&self) -> FixedStats {
        self.machine.stats.clone()
    }
}

/// A coprocessor behind the hot-spot interface, with the host share of the driver.
#[derive(Debug, Clone)]
pub struct CoprocEngine<C: Coprocessor> {
    pub coproc: C,
    pub map: MemMap,
    pub scaling: Scaling,
    pub form: UpdateForm,
    /// Quantises host values with the plan's formats (and counts input saturations).
    quant: FixedArith,
    /// P as last read back (after every command), for reports and the states CSV.
    p_cache: StateMat,
    /// A, Q written, the prediction not started: it starts with the update, as one step
    /// command, or on its own at the end of a step without an update.
    pending_predict: bool,
}

impl<C: Coprocessor> CoprocEngine<C> {
    pub fn new(coproc: C, plan: &ScalingPlan, form: UpdateForm) -> Self {
        CoprocEngine { coproc, map: MemMap::new(), scaling: plan.scaling.clone(), form, quant: plan.arith(), p_cache: StateMat::zeros(), pending_predict: false }
    }

    /// Reads P back (the lower triangle) into the cache.
    fn refresh_p(&mut self) -> Result<(), EngineError> {
        let fmt = self.quant.fmt(Buf::P);
        for i in 0..N_STATE {
            for j in 0..=i {
                let v = fmt.to_f64(self.coproc.read_word(self.map.p(i, j))?) * self.d(i) * self.d(j);
                self.p_cache[(i, j)] = v;
                self.p_cache[(j, i)] = v;
            }
        }
        Ok(())
    }

    fn d(&self, i: usize) -> f64 {
        self.scaling.state_scale(i)
    }

    fn put(&mut self, buf: Buf, addr: Addr, v: f64) -> Result<(), EngineError> {
        let raw = self.quant.input(buf, v);
        self.coproc.write_word(addr, raw)
    }

    /// Saturations of the inputs (host side) and of the coprocessor.
    pub fn stats(&self) -> FixedStats {
        let mut s = self.coproc.stats();
        for (b, n) in self.quant.stats.saturated() {
            s.saturations[b as usize] += n;
        }
        s.acc_overflows += self.quant.stats.acc_overflows;
        s
    }
}

impl<C: Coprocessor> CovarianceEngine for CoprocEngine<C> {
    fn name(&self) -> String {
        format!("{} coprocessor", self.coproc.name())
    }

    fn reset(&mut self, p0: &StateMat) {
        for i in 0..N_STATE {
            for j in 0..=i {
                let v = p0[(i, j)] / (self.d(i) * self.d(j));
                let addr = self.map.p(i, j);
                // A backend that fails here fails again, reported, at the next command.
                let _ = self.put(Buf::P, addr, v);
            }
        }
        let _ = self.refresh_p();
    }

    fn predict(&mut self, a: &StateMat, q_diag: &StateVec) -> Result<(), EngineError> {
        let (quant, coproc, map) = (&mut self.quant, &mut self.coproc, &self.map);
        self.scaling.predict_inputs(a, q_diag, |inp| {
            let addr = match inp {
                Input::A(i, j, _) => map.a(i, j).ok_or(EngineError::Backend(format!("A[{i}][{j}] has no word in the memory map")))?,
                Input::Q(i, _) => map.vec(Buf::Q, i),
                _ => return Ok(()),
            };
            coproc.write_word(addr, quant.input(inp.buf(), inp.value()))
        })?;
        // A pending prediction of the last step would have been started by `end_step`.
        self.pending_predict = true;
        Ok(())
    }

    fn update(&mut self, m: &Measurement) -> Result<Correction, EngineError> {
        let rows = m.rows;
        if m.gate.is_some() {
            return Err(EngineError::Backend("the innovation gate is not yet wired to the coprocessor engines (run with --gate off)".into()));
        }
        let (quant, coproc, map) = (&mut self.quant, &mut self.coproc, &self.map);
        self.scaling.update_inputs(m, |inp| {
            let addr = match inp {
                Input::H(r, j, _) => map.h(r, j).ok_or(EngineError::Backend(format!("H[{r}][{j}] has no word in the memory map")))?,
                Input::R(r, _) => map.vec(Buf::R, r),
                Input::Nu(r, _) => map.vec(Buf::Nu, r),
                _ => return Ok(()),
            };
            coproc.write_word(addr, quant.input(inp.buf(), inp.value()))
        })?;
        let run = if std::mem::take(&mut self.pending_predict) {
            self.coproc.step(rows, self.form)
        } else {
            self.coproc.update(rows, self.form)
        };
        // A step that stops at a pivot has still predicted P: read it back either way.
        self.refresh_p()?;
        run?;
        let fmt = self.quant.fmt(Buf::Dx);
        let mut dx = StateVec::zeros();
        for i in 0..N_STATE {
            dx[i] = fmt.to_f64(self.coproc.read_word(self.map.vec(Buf::Dx, i))?) * self.d(i);
        }
        Ok(Correction { dx, gate: Decision::default() })
    }

    fn covariance(&self) -> StateMat {
        self.p_cache
    }

    fn end_step(&mut self) -> Result<(), EngineError> {
        if std::mem::take(&mut self.pending_predict) {
            self.coproc.predict()?;
            self.refresh_p()?;
        }
        Ok(())
    }
}

const _: () = assert!(A_STRUCTURE.len() == N_STATE && H_STRUCTURE.len() == N_MEAS);
