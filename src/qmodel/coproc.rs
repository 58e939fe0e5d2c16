//! The coprocessor as the host sees it: a word memory laid out by [`MemMap`] and two commands.
//! [`CoprocEngine`] puts any [`Coprocessor`] (the sequencer's Rust model [`Machine`], the
//! RustHDL circuit, the Verilated circuit) behind [`CovarianceEngine`], doing exactly what the
//! M3 driver does: scale and quantise the host's A, Q, C, R and z - h, write them, start one
//! step command (prediction and update; the prediction alone in a step without an update),
//! wait, read dx (and P for reports).
//!
//! With the innovation gate (`Measurement::gate`), the step (or update) runs to the pause at
//! the end of its innovation phase ([`Coprocessor::step_to_gate`]); the host reads S's
//! lower triangle, decides and writes the excluded rows' words
//! ([`qekf_core::coproc_gate::gate_paused`]: `program::gate` on a scratch memory, with the
//! plan's arithmetic, as the fixed engine does in its own memory), then resumes
//! ([`Coprocessor::resume`]). The states are the fixed engine's, byte for byte.

use qekf_core::coproc_gate::{self, WordPort};
use qekf_core::datapath::{FixedStats, Recip};
use qekf_core::program::{Arith, Buf, Memory, UpdateForm, A_STRUCTURE, H_STRUCTURE, N_MEAS, N_STATE};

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
    /// The update with the innovation gate (CTRL.GATE_EN): its innovation phase (M, S), then
    /// paused: the host reads and patches the memory, then [`Coprocessor::resume`].
    fn update_to_gate(&mut self, rows: usize, form: UpdateForm) -> Result<(), EngineError>;
    /// A step with the innovation gate: the prediction and the update's innovation phase, then
    /// paused (the hardware: one `CTRL.START_STEP` with GATE_EN). This default is the two
    /// commands in turn, which leaves the same memory.
    fn step_to_gate(&mut self, rows: usize, form: UpdateForm) -> Result<(), EngineError> {
        self.predict()?;
        self.update_to_gate(rows, form)
    }
    /// Continues a paused update to its end (as [`Coprocessor::update`] would have).
    fn resume(&mut self) -> Result<(), EngineError>;
    /// Sticky saturation and overflow counts.
    fn stats(&self) -> FixedStats;
}

/// The sequencer's Rust model as a coprocessor: microcode compiled once, run by [`Machine`].
#[derive(Debug, Clone)]
pub struct ModelCoprocessor {
    pub machine: Machine,
    predict: Microcode,
    updates: Vec<((usize, UpdateForm), Microcode)>,
    /// Paused at the gate: the update's index in `updates`.
    paused: Option<usize>,
}

impl ModelCoprocessor {
    pub fn new(plan: &ScalingPlan) -> Self {
        let machine = Machine::new(plan.formats, plan.rounding);
        let predict = microcode::compile_predict(&machine.map);
        let updates = [6, N_MEAS]
            .into_iter()
            .flat_map(|r| [UpdateForm::Symmetric, UpdateForm::Published].map(|f| ((r, f), microcode::compile_update(&machine.map, r, f))))
            .collect();
        ModelCoprocessor { machine, predict, updates, paused: None }
    }

    fn code(&self, rows: usize, form: UpdateForm) -> Result<usize, EngineError> {
        self.updates.iter().position(|(k, _)| *k == (rows, form)).ok_or(EngineError::BadRows(rows))
    }

    /// Runs `ops` of update `i`; P is written only after the Cholesky, so a failing pivot
    /// leaves it as it was.
    fn run_update(&mut self, i: usize, ops: std::ops::Range<usize>) -> Result<(), EngineError> {
        let code = &self.updates[i].1;
        self.machine.run_ops(&code.ops[ops]).map_err(|e| {
            let v = self.machine.formats[Buf::TmpL as usize].to_f64(self.machine.tmp);
            machine_error(e, v)
        })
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
        let i = self.code(rows, form)?;
        self.paused = None;
        self.run_update(i, 0..self.updates[i].1.ops.len())
    }
    fn update_to_gate(&mut self, rows: usize, form: UpdateForm) -> Result<(), EngineError> {
        let i = self.code(rows, form)?;
        let pause = self.updates[i].1.pause.ok_or_else(|| EngineError::Backend("an update without a gate pause".into()))?;
        self.run_update(i, 0..pause)?;
        self.paused = Some(i);
        Ok(())
    }
    fn resume(&mut self) -> Result<(), EngineError> {
        let i = self.paused.take().ok_or_else(|| EngineError::Backend("model coprocessor: resume while not paused".into()))?;
        let code = &self.updates[i].1;
        self.run_update(i, code.pause.unwrap_or(0)..code.ops.len())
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
    /// The innovation gate's scratch memory: R~ and nu~ as written for the update, S's blocks
    /// as read at the pause.
    gate_mem: Box<Memory<i64, Recip>>,
    /// The last step left the plan's envelope (as [`crate::qmodel::LeanEngine`] decides it).
    left_envelope: bool,
    /// [`Self::envelope_events`] at the start of the step.
    events_at_step: u64,
}

impl<C: Coprocessor> CoprocEngine<C> {
    pub fn new(coproc: C, plan: &ScalingPlan, form: UpdateForm) -> Self {
        CoprocEngine {
            coproc,
            map: MemMap::new(),
            scaling: plan.scaling.clone(),
            form,
            quant: plan.arith(),
            p_cache: StateMat::zeros(),
            pending_predict: false,
            gate_mem: Box::default(),
            left_envelope: false,
            events_at_step: 0,
        }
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

    /// Events that only happen outside the envelope, as the fixed model counts them
    /// (`EnvelopeWatch`): saturations of every buffer but nu~ (host side and coprocessor) and
    /// accumulator overflows.
    fn envelope_events(&self) -> u64 {
        let s = self.stats();
        s.total_saturations() - s.saturations[Buf::Nu as usize] + s.acc_overflows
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
        self.events_at_step = self.envelope_events();
        self.left_envelope = false;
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
        let (quant, coproc, map, gm) = (&mut self.quant, &mut self.coproc, &self.map, &mut self.gate_mem);
        self.scaling.update_inputs(m, |inp| {
            let (addr, raw) = (
                match inp {
                    Input::H(r, j, _) => map.h(r, j).ok_or(EngineError::Backend(format!("H[{r}][{j}] has no word in the memory map")))?,
                    Input::R(r, _) => map.vec(Buf::R, r),
                    Input::Nu(r, _) => map.vec(Buf::Nu, r),
                    _ => return Ok(()),
                },
                quant.input(inp.buf(), inp.value()),
            );
            match inp {
                Input::R(r, _) => gm.r[r] = raw,
                Input::Nu(r, _) => gm.nu[r] = raw,
                _ => {}
            }
            coproc.write_word(addr, raw)
        })?;
        let with_predict = std::mem::take(&mut self.pending_predict);
        let mut gate = Decision::default();
        let run = match &m.gate {
            None if with_predict => self.coproc.step(rows, self.form),
            None => self.coproc.update(rows, self.form),
            Some(th) => {
                let to_gate = if with_predict { self.coproc.step_to_gate(rows, self.form) } else { self.coproc.update_to_gate(rows, self.form) };
                to_gate.and_then(|()| {
                    let mut port = Port(&mut self.coproc);
                    gate = coproc_gate::gate_paused(&mut self.quant, &mut self.gate_mem, &self.map, rows, th, &mut port)?;
                    self.coproc.resume()
                })
            }
        };
        // A step that stops at a pivot has still predicted P: read it back either way.
        self.refresh_p()?;
        run?;
        let fmt = self.quant.fmt(Buf::Dx);
        let mut dx = StateVec::zeros();
        for i in 0..N_STATE {
            dx[i] = fmt.to_f64(self.coproc.read_word(self.map.vec(Buf::Dx, i))?) * self.d(i);
        }
        Ok(Correction { dx, gate })
    }

    fn covariance(&self) -> StateMat {
        self.p_cache
    }

    /// The end of a step: the prediction of a step without an update, then the envelope check
    /// of [`crate::qmodel::LeanEngine`]'s `end_step`, on the words read back: a P~_ii above its limit
    /// ([`crate::qmodel::plan::Scaling::p_limit`]) clamps row and column i of P~ (P~_ii <- the
    /// plan's `p_clamp[i]`, the rest 0, written to the coprocessor's
    /// memory), and the step left the envelope if it did or if a word other than nu~ saturated
    /// or an accumulator overflowed.
    fn end_step(&mut self) -> Result<(), EngineError> {
        if std::mem::take(&mut self.pending_predict) {
            self.coproc.predict()?;
            self.refresh_p()?;
        }
        // P~_ii from the cache: the read-back words times D's powers of two, so exact.
        let past: Vec<usize> = (0..N_STATE).filter(|&i| self.p_cache[(i, i)] / (self.d(i) * self.d(i)) > self.scaling.p_limit(i)).collect();
        if !past.is_empty() {
            let zero = self.quant.input(Buf::P, 0.0);
            for &i in &past {
                let clamp = self.quant.input(Buf::P, self.scaling.p_clamp[i]);
                for j in 0..N_STATE {
                    let addr = if j <= i { self.map.p(i, j) } else { self.map.p(j, i) };
                    self.coproc.write_word(addr, if i == j { clamp } else { zero })?;
                }
            }
            self.refresh_p()?;
        }
        self.left_envelope = !past.is_empty() || self.envelope_events() != self.events_at_step;
        Ok(())
    }

    fn out_of_envelope(&self) -> bool {
        self.left_envelope
    }
}

/// A coprocessor's word accesses, for [`coproc_gate::gate_paused`].
struct Port<'a, C>(&'a mut C);

impl<C: Coprocessor> WordPort for Port<'_, C> {
    type Error = EngineError;
    fn read_word(&mut self, addr: Addr) -> Result<i64, EngineError> {
        self.0.read_word(addr)
    }
    fn write_word(&mut self, addr: Addr, raw: i64) -> Result<(), EngineError> {
        self.0.write_word(addr, raw)
    }
}

const _: () = assert!(A_STRUCTURE.len() == N_STATE && H_STRUCTURE.len() == N_MEAS);
