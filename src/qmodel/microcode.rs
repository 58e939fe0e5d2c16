//! The hot-spot program compiled to the coprocessor's instruction stream, and the Rust model of
//! the sequencer that executes it.
//!
//! [`compile_predict`] and [`compile_update`] runs the very program of `qekf_core::program` on a recording arithmetic whose
//! words are memory addresses, so the microcode cannot drift from the model: each dot product,
//! square root, reciprocal and scale becomes one [`Op`] naming the addresses it reads and writes
//! in the matrix memory laid out by [`MemMap`]. [`Machine`] executes ops on a flat word memory
//! with the datapath functions of `qekf_core::datapath`; the RTL sequencer executes the same ops.

use qekf_core::datapath::{self, DotShape, FixedStats, Recip};
pub use qekf_core::memmap::{Addr, MemMap, NONE, TMP};
use qekf_core::program::{self, Arith, Buf, MacCounts, UpdateForm, N_MEAS};
use qekf_core::qformat::{QFormat, Rounding};

/// One instruction of the sequencer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Op {
    /// `dst <- round(addend +/- sum mem[a] mem[b])` (`dst` may be [`TMP`]).
    Dot { out: Buf, dst: Addr, addend: Option<(Buf, Addr)>, a: Buf, b: Buf, terms: Vec<(Addr, Addr)>, subtract: bool },
    /// `dst <- floor sqrt(x)`; a non-positive x (or a zero root) is pivot `pivot` failing.
    Sqrt { pivot: u8, dst: Addr, x_buf: Buf, x: Addr },
    /// `dst <- mantissa of 1 / mem[x]`, its exponent into the exponent file at `dst`'s slot.
    Recip { dst: Addr, x_buf: Buf, x: Addr },
    /// `dst <- round(num * inv)`, `num` a numerator (a scratch word or [`TMP`]), inv a
    /// reciprocal written by `Recip`.
    Scale { out: Buf, dst: Addr, num_buf: Buf, num: Addr, inv: Addr },
}

impl Op {
    /// Multiply-accumulate terms of the op (1 for a scale).
    pub fn macs(&self) -> usize {
        match self {
            Op::Dot { terms, .. } => terms.len(),
            Op::Scale { .. } => 1,
            _ => 0,
        }
    }
}

/// The arithmetic that records instead of computing.
struct Recorder {
    ops: Vec<Op>,
    pivots: u8,
}

impl Arith for Recorder {
    type V = Addr;
    type R = Addr;
    fn input(&mut self, _buf: Buf, _v: f64) -> Addr {
        NONE
    }
    fn value(&self, _buf: Buf, _v: Addr) -> f64 {
        0.0
    }
    fn dot(&mut self, out: Buf, dst: Addr, addend: Option<(Buf, Addr)>, a: Buf, b: Buf, terms: &[(Addr, Addr)], subtract: bool) -> Addr {
        self.ops.push(Op::Dot { out, dst, addend, a, b, terms: terms.to_vec(), subtract });
        dst
    }
    fn sqrt(&mut self, _out: Buf, dst: Addr, x_buf: Buf, x: Addr) -> Option<Addr> {
        self.ops.push(Op::Sqrt { pivot: self.pivots, dst, x_buf, x });
        self.pivots += 1;
        Some(dst)
    }
    fn recip(&mut self, dst: Addr, x_buf: Buf, x: Addr) -> Option<Addr> {
        self.ops.push(Op::Recip { dst, x_buf, x });
        Some(dst)
    }
    fn scale(&mut self, out: Buf, dst: Addr, num_buf: Buf, num: Addr, inv: Addr) -> Addr {
        self.ops.push(Op::Scale { out, dst, num_buf, num, inv });
        dst
    }
}

/// The microcode of one command.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Microcode {
    pub ops: Vec<Op>,
    /// The program's own count of its multiply-accumulates, by phase.
    pub counts: MacCounts,
    /// An update's innovation gate: the number of ops of its innovation phase (M, S), after
    /// which the sequencer pauses when gating (`None` for the prediction).
    pub pause: Option<usize>,
}

impl Microcode {
    pub fn macs(&self) -> usize {
        self.ops.iter().map(Op::macs).sum()
    }
}

/// The prediction command.
pub fn compile_predict(map: &MemMap) -> Microcode {
    let mut rec = Recorder { ops: Vec::new(), pivots: 0 };
    let mut mem = map.addresses();
    let mut counts = MacCounts::default();
    program::predict(&mut rec, &mut mem, &mut counts);
    Microcode { ops: rec.ops, counts, pause: None }
}

/// The update command over the first `rows` measurement rows.
pub fn compile_update(map: &MemMap, rows: usize, form: UpdateForm) -> Microcode {
    let mut rec = Recorder { ops: Vec::new(), pivots: 0 };
    let mut mem = map.addresses();
    // The recorder's square roots never fail, so the whole program is recorded: the
    // innovation phase, then (where the gate runs between them) the rest, as `program::update`.
    let mut counts = MacCounts::default();
    program::innovation(&mut rec, &mut mem, rows, &mut counts);
    let pause = Some(rec.ops.len());
    let _ = program::finish(&mut rec, &mut mem, rows, form, &mut counts);
    Microcode { ops: rec.ops, counts, pause }
}

/// Why a command stopped.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum MachineError {
    NotPositiveDefinite {
        pivot: u8,
    },
    /// An op named an address outside the memory (a compiler bug, reported, never a panic).
    BadAddress(Addr),
}

/// The sequencer's Rust model: executes microcode on a flat memory of words.
#[derive(Debug, Clone)]
pub struct Machine {
    pub map: MemMap,
    pub mem: Vec<i64>,
    pub tmp: i64,
    /// Binary point of each reciprocal mantissa (the exponent file), by InvD slot.
    pub inv_frac: [i32; N_MEAS],
    pub formats: [QFormat; Buf::COUNT],
    pub rounding: Rounding,
    pub stats: FixedStats,
}

impl Machine {
    pub fn new(formats: [QFormat; Buf::COUNT], rounding: Rounding) -> Machine {
        let map = MemMap::new();
        let words = map.words;
        Machine { map, mem: vec![0; words], tmp: 0, inv_frac: [0; N_MEAS], formats, rounding, stats: FixedStats::default() }
    }

    fn fmt(&self, b: Buf) -> QFormat {
        self.formats[b as usize]
    }

    fn read(&self, a: Addr) -> Result<i64, MachineError> {
        if a == TMP {
            return Ok(self.tmp);
        }
        self.mem.get(a as usize).copied().ok_or(MachineError::BadAddress(a))
    }

    fn write(&mut self, a: Addr, v: i64) -> Result<(), MachineError> {
        if a == TMP {
            self.tmp = v;
            return Ok(());
        }
        *self.mem.get_mut(a as usize).ok_or(MachineError::BadAddress(a))? = v;
        Ok(())
    }

    fn inv_slot(&self, a: Addr) -> Result<usize, MachineError> {
        let base = self.map.base[Buf::InvD as usize];
        (a as usize).checked_sub(base as usize).filter(|&s| s < N_MEAS).ok_or(MachineError::BadAddress(a))
    }

    /// Runs one command to completion, or to the first failing pivot.
    pub fn run(&mut self, code: &Microcode) -> Result<(), MachineError> {
        self.run_ops(&code.ops)
    }

    /// Runs a part of a command's ops (e.g. an update's innovation phase, `ops[..pause]`, and
    /// the rest after the host's gate) to its end or its first failing pivot.
    pub fn run_ops(&mut self, ops: &[Op]) -> Result<(), MachineError> {
        for op in ops {
            match op {
                Op::Dot { out, dst, addend, a, b, terms, subtract } => {
                    let shape = DotShape::new(self.fmt(*a), self.fmt(*b), addend.map(|(bf, _)| self.fmt(bf)), self.fmt(*out));
                    let add = addend.map(|(_, ad)| self.read(ad)).transpose()?;
                    let mut vals = Vec::with_capacity(terms.len());
                    for &(x, y) in terms {
                        vals.push((self.read(x)?, self.read(y)?));
                    }
                    let (v, flags) = datapath::dot_raw(shape, self.rounding, add, vals.into_iter(), *subtract);
                    self.count(*out, flags.saturated, flags.acc_overflow);
                    self.write(*dst, v)?;
                }
                Op::Sqrt { pivot, dst, x_buf, x } => {
                    let Some((v, sat)) = datapath::sqrt_raw(self.read(*x)?, self.fmt(*x_buf), self.fmt(Buf::L)) else {
                        return Err(MachineError::NotPositiveDefinite { pivot: *pivot });
                    };
                    self.count(Buf::L, sat, false);
                    self.write(*dst, v)?;
                }
                Op::Recip { dst, x_buf, x } => {
                    let slot = self.inv_slot(*dst)?;
                    // A positive root always has a reciprocal; a failure here is reported as the pivot's.
                    let Some(r) = datapath::recip_raw(self.read(*x)?, self.fmt(*x_buf)) else {
                        return Err(MachineError::NotPositiveDefinite { pivot: slot as u8 });
                    };
                    self.inv_frac[slot] = r.frac_bits;
                    self.write(*dst, r.mantissa)?;
                }
                Op::Scale { out, dst, num_buf, num, inv } => {
                    let slot = self.inv_slot(*inv)?;
                    let r = Recip { mantissa: self.read(*inv)?, frac_bits: self.inv_frac[slot] };
                    let (v, sat) = datapath::scale_raw(self.read(*num)?, self.fmt(*num_buf), r, self.fmt(*out), self.rounding);
                    self.count(*out, sat, false);
                    self.write(*dst, v)?;
                }
            }
        }
        Ok(())
    }

    fn count(&mut self, b: Buf, saturated: bool, acc_overflow: bool) {
        if saturated {
            self.stats.saturations[b as usize] += 1;
        }
        if acc_overflow {
            self.stats.acc_overflows += 1;
        }
    }
}
