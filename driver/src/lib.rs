//! The Cortex-M3 driver of the qekf coprocessor.
//!
//! Everything it knows about the hardware comes from `qekf-core`: register offsets and fields
//! from [`regmap`], word addresses of the matrix memory from [`MemMap`], the update forms from
//! [`program`]. It is generic over a [`Bus`]: [`Mmio`] (volatile accesses on the target), or on
//! the host a simulated coprocessor (the sequencer model, the RustHDL circuit, Verilator).
//!
//! A step, as the firmware runs it: write A~'s non-zeros and Q~ ([`Driver::write_word`] at
//! [`MemMap`] addresses), [`Driver::predict`]; write H~'s non-zeros, R~ and nu~,
//! [`Driver::update`]; read dx~ with [`Driver::read_word`]. Every status flag surfaces as a
//! typed [`Error`]; nothing panics.
//!
//! With the innovation gate ([`qekf_core::gate`]): [`Driver::step_to_gate`] (or
//! [`Driver::update_to_gate`]) runs up to the end of the update's innovation phase and returns
//! with the coprocessor PAUSED; [`Driver::gate`] reads S's lower triangle, decides and writes
//! the excluded rows' words ([`qekf_core::coproc_gate`], the model's own functions);
//! [`Driver::resume`] runs the rest of the update. Each segment's [`Done::cycles`] is its own
//! CYCLES (start to pause, resume to done).
#![no_std]
#![deny(unsafe_op_in_unsafe_fn)]

use qekf_core::coproc_gate::{self, WordPort};
use qekf_core::gate::{Decision, Thresholds};
use qekf_core::memmap::{Addr, MemMap};
use qekf_core::program::{Arith, Memory, UpdateForm};
use qekf_core::regmap::{self, Reg};

mod hot_spots;
pub use hot_spots::{CoprocHotSpots, DeviceCounts};

/// 32-bit register access at byte offsets from the coprocessor's base.
pub trait Bus {
    type Error;
    fn read(&mut self, offset: u32) -> Result<u32, Self::Error>;
    fn write(&mut self, offset: u32, value: u32) -> Result<(), Self::Error>;
    /// Whether [`Bus::wait_irq`] can wait for the coprocessor's `irq` line. If it can, the
    /// driver sets CTRL.IRQ_EN and sleeps on the line instead of polling STATUS.
    fn has_irq(&self) -> bool {
        false
    }
    /// Sleeps until the coprocessor's `irq` output is high (as `wfi` with its interrupt line
    /// pending would), at most `budget` clocks; `Ok(false)` if it did not rise by then.
    fn wait_irq(&mut self, budget: u32) -> Result<bool, Self::Error> {
        let _ = budget;
        Ok(false)
    }
}

/// Volatile memory-mapped access at a base address (the target's bus).
pub struct Mmio {
    base: usize,
}

impl Mmio {
    /// # Safety
    /// `base` must be the coprocessor's AHB base address, valid for `regmap::APERTURE_BYTES`
    /// bytes of device memory, and nothing else may access that range meanwhile.
    pub const unsafe fn new(base: usize) -> Mmio {
        Mmio { base }
    }
}

/// An MMIO access cannot fail in software (a bus fault is a HardFault).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Never {}

impl Bus for Mmio {
    type Error = Never;
    fn read(&mut self, offset: u32) -> Result<u32, Never> {
        // SAFETY: `new`'s contract: base + offset lies in the device's aperture.
        Ok(unsafe { core::ptr::read_volatile((self.base + offset as usize) as *const u32) })
    }
    fn write(&mut self, offset: u32, value: u32) -> Result<(), Never> {
        // SAFETY: as for `read`.
        unsafe { core::ptr::write_volatile((self.base + offset as usize) as *mut u32, value) };
        Ok(())
    }
}

/// What can go wrong, each status flag as its own variant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Error<E> {
    /// The bus itself failed (an AHB ERROR response on the host models).
    Bus(E),
    /// ID did not read "QEKF": no coprocessor at this address.
    NoDevice { id: u32 },
    /// The coprocessor was built for another word length than the driver was configured for.
    WordBits { hardware: u32, expected: u32 },
    /// A command did not finish within the poll budget.
    Timeout { polls: u32 },
    /// The innovation covariance was not positive definite at this Cholesky pivot; P is as
    /// before the update (recoverable: skip the update).
    NotPositiveDefinite { pivot: u32 },
    /// Results saturated during the last command (`count` elements); the results are in
    /// memory, clamped: usable, but the scaling plan does not fit this input.
    Saturated { count: u32, cycles: u32 },
    /// A MAC accumulator overflowed (a scaling-plan error).
    AccumulatorOverflow,
    /// The coprocessor flagged bus misuse (window access or start while busy, bad rows,
    /// unmapped address).
    BusMisuse,
    /// A row count other than 6 or 14, or an address outside the memory map.
    BadArgument,
    /// A gated command finished without pausing at the innovation gate, or a gate or resume was
    /// asked for while the coprocessor is not paused.
    NotPaused,
    /// A command started by [`Driver::start_predict`] is still running: the memory window and
    /// new commands wait for [`Driver::finish`] (on the bus they would be misuse).
    Running,
}

/// Result of a finished command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Done {
    /// Coprocessor clocks of the command (CYCLES).
    pub cycles: u32,
    /// STATUS polls until DONE.
    pub polls: u32,
    /// The command stopped at the innovation gate (STATUS.PAUSED): [`Driver::resume`] goes on.
    pub paused: bool,
}

/// The driver.
pub struct Driver<B: Bus> {
    bus: B,
    map: MemMap,
    word_bits: u32,
    /// STATUS polls before a command counts as timed out.
    pub poll_budget: u32,
    /// The last command stopped at the innovation gate and was not resumed yet.
    paused: bool,
    /// The bus can sleep on the irq line ([`Bus::has_irq`]): CTRL.IRQ_EN is set in every
    /// command and [`Driver::wait`] sleeps before its first STATUS read.
    irq: bool,
    /// A command was started by [`Driver::start_predict`] and not waited for.
    running: bool,
}

impl<B: Bus> Driver<B> {
    /// Checks ID and CONFIG, soft-resets the core and clears every flag.
    pub fn init(bus: B, expected_word_bits: u32) -> Result<Self, Error<B::Error>> {
        let irq = bus.has_irq();
        let mut d = Driver { bus, map: MemMap::new(), word_bits: expected_word_bits, poll_budget: 1_000_000, paused: false, irq, running: false };
        let id = d.reg(&regmap::ID)?;
        if id != regmap::ID_VALUE {
            return Err(Error::NoDevice { id });
        }
        let hw = regmap::CONFIG_WORD_BITS.get(d.reg(&regmap::CONFIG)?);
        if hw != expected_word_bits {
            return Err(Error::WordBits { hardware: hw, expected: expected_word_bits });
        }
        d.set(&regmap::CTRL, regmap::CTRL_SOFT_RESET.val(1))?;
        d.set(&regmap::ERROR, u32::MAX)?;
        d.set(&regmap::STATUS, regmap::STATUS_DONE.val(1))?;
        Ok(d)
    }

    /// Whether the last command stopped at the innovation gate (until [`Driver::resume`]).
    pub fn paused(&self) -> bool {
        self.paused
    }

    /// The memory map the driver addresses.
    pub fn map(&self) -> &MemMap {
        &self.map
    }

    /// The bus (for a bus with side channels, such as the cosimulation bridge's step marks).
    pub fn bus_mut(&mut self) -> &mut B {
        &mut self.bus
    }

    /// Gives the bus back.
    pub fn release(self) -> B {
        self.bus
    }

    fn reg(&mut self, r: &Reg) -> Result<u32, Error<B::Error>> {
        self.bus.read(r.offset).map_err(Error::Bus)
    }

    fn set(&mut self, r: &Reg, v: u32) -> Result<(), Error<B::Error>> {
        self.bus.write(r.offset, v).map_err(Error::Bus)
    }

    #[inline]
    fn window(&self, addr: Addr) -> Result<u32, Error<B::Error>> {
        if self.running {
            return Err(Error::Running);
        }
        if (addr as usize) < self.map.words {
            Ok(regmap::MEM.word_offset(addr as u32))
        } else {
            Err(Error::BadArgument)
        }
    }

    /// Writes one matrix-memory word (the low W bits of `raw`).
    #[inline]
    pub fn write_word(&mut self, addr: Addr, raw: i64) -> Result<(), Error<B::Error>> {
        let off = self.window(addr)?;
        self.bus.write(off, raw as u32).map_err(Error::Bus)
    }

    /// Reads one matrix-memory word, sign-extended from W bits.
    #[inline]
    pub fn read_word(&mut self, addr: Addr) -> Result<i64, Error<B::Error>> {
        let off = self.window(addr)?;
        let v = self.bus.read(off).map_err(Error::Bus)? as i32 as i64;
        let sh = 64 - self.word_bits;
        Ok((v << sh) >> sh)
    }

    /// P <- A P A^T + Q; waits for it.
    pub fn predict(&mut self) -> Result<Done, Error<B::Error>> {
        self.start_predict()?;
        self.finish()
    }

    /// Starts P <- A P A^T + Q and returns at once: the host may compute meanwhile, but must
    /// not touch the memory window before [`Driver::finish`] (a window access while BUSY is
    /// misuse).
    pub fn start_predict(&mut self) -> Result<(), Error<B::Error>> {
        if self.running {
            return Err(Error::Running);
        }
        let cfg = self.reg(&regmap::CTRL)? & !(regmap::CTRL_START_PREDICT.mask() | regmap::CTRL_START_UPDATE.mask() | regmap::CTRL_START_STEP.mask() | regmap::CTRL_SOFT_RESET.mask());
        let cfg = regmap::CTRL_IRQ_EN.set(cfg, self.irq as u32);
        self.set(&regmap::CTRL, regmap::CTRL_START_PREDICT.set(cfg, 1))?;
        self.running = true;
        Ok(())
    }

    /// Whether a command started by [`Driver::start_predict`] was not waited for yet.
    pub fn running(&self) -> bool {
        self.running
    }

    /// Waits for the command [`Driver::start_predict`] started (at once if none is running).
    pub fn finish(&mut self) -> Result<Done, Error<B::Error>> {
        if !self.running {
            return Ok(Done { cycles: 0, polls: 0, paused: false });
        }
        self.wait()
    }

    /// The update over `rows` (6 or 14) measurement rows; waits for it.
    pub fn update(&mut self, rows: u32, form: UpdateForm) -> Result<Done, Error<B::Error>> {
        if self.running {
            return Err(Error::Running);
        }
        if !regmap::CTRL_ROWS.allows(rows) {
            return Err(Error::BadArgument);
        }
        let cfg = regmap::ctrl_word(rows, form, self.irq);
        self.set(&regmap::CTRL, cfg)?;
        self.set(&regmap::CTRL, regmap::CTRL_START_UPDATE.set(cfg, 1))?;
        self.wait()
    }

    /// A whole step as one command: the prediction, then the update over `rows` (6 or 14)
    /// rows (A, Q, H, R and nu all written before); waits for it. `Done::cycles` counts both.
    pub fn step(&mut self, rows: u32, form: UpdateForm) -> Result<Done, Error<B::Error>> {
        if self.running {
            return Err(Error::Running);
        }
        if !regmap::CTRL_ROWS.allows(rows) {
            return Err(Error::BadArgument);
        }
        let cfg = regmap::ctrl_word(rows, form, self.irq);
        self.set(&regmap::CTRL, cfg)?;
        self.set(&regmap::CTRL, regmap::CTRL_START_STEP.set(cfg, 1))?;
        self.wait()
    }

    /// The update over `rows` rows with the innovation gate (CTRL.GATE_EN): runs its innovation
    /// phase and waits for the pause (`Done::paused`; the result's cycles are the segment's).
    pub fn update_to_gate(&mut self, rows: u32, form: UpdateForm) -> Result<Done, Error<B::Error>> {
        self.start_gated(rows, form, regmap::CTRL_START_UPDATE.mask())
    }

    /// A whole step with the innovation gate: the prediction and the update's innovation phase
    /// as one command segment, waiting for the pause.
    pub fn step_to_gate(&mut self, rows: u32, form: UpdateForm) -> Result<Done, Error<B::Error>> {
        self.start_gated(rows, form, regmap::CTRL_START_STEP.mask())
    }

    fn start_gated(&mut self, rows: u32, form: UpdateForm, start: u32) -> Result<Done, Error<B::Error>> {
        if self.running {
            return Err(Error::Running);
        }
        if !regmap::CTRL_ROWS.allows(rows) {
            return Err(Error::BadArgument);
        }
        let cfg = regmap::ctrl_word_gated(rows, form, self.irq, true);
        self.set(&regmap::CTRL, cfg)?;
        self.set(&regmap::CTRL, cfg | start)?;
        let r = self.wait();
        // A saturation is reported, but the command is paused all the same.
        if !self.paused && !matches!(r, Err(Error::Bus(_) | Error::Timeout { .. })) {
            return Err(Error::NotPaused);
        }
        r
    }

    /// At the pause: reads S's lower triangle, decides each group by `th` and writes the words
    /// that exclude the rejected rows, all by [`coproc_gate::gate_paused`]. `x` is the plan's
    /// arithmetic; `mem` a scratch memory whose `r` and `nu` hold the R~ and nu~ words written for
    /// this update (its `s` is overwritten).
    pub fn gate<X: Arith<V = i64>>(&mut self, x: &mut X, mem: &mut Memory<i64, X::R>, rows: usize, th: &Thresholds) -> Result<Decision, Error<B::Error>> {
        if !self.paused {
            return Err(Error::NotPaused);
        }
        let map = self.map.clone();
        coproc_gate::gate_paused(x, mem, &map, rows, th, self)
    }

    /// Continues the update paused at the innovation gate (the Cholesky, the solves, P); waits
    /// for it. The result's cycles are this segment's.
    pub fn resume(&mut self) -> Result<Done, Error<B::Error>> {
        if !self.paused {
            return Err(Error::NotPaused);
        }
        let cfg = self.reg(&regmap::CTRL)? & regmap::CTRL.access_mask(regmap::Access::Rw);
        self.set(&regmap::CTRL, regmap::CTRL_RESUME.set(cfg, 1))?;
        self.wait()
    }

    /// Sleeps on the irq line if the bus can ([`Bus::wait_irq`]), polls STATUS until DONE, then
    /// turns the sticky flags into a result and clears them.
    fn wait(&mut self) -> Result<Done, Error<B::Error>> {
        let mut polls = 0;
        self.paused = false;
        self.running = false;
        if self.irq && !self.bus.wait_irq(self.poll_budget).map_err(Error::Bus)? {
            return Err(Error::Timeout { polls: 0 });
        }
        let paused = loop {
            let st = self.reg(&regmap::STATUS)?;
            polls += 1;
            if regmap::STATUS_DONE.is_set(st) && !regmap::STATUS_BUSY.is_set(st) {
                break regmap::STATUS_PAUSED.is_set(st);
            }
            if polls >= self.poll_budget {
                return Err(Error::Timeout { polls });
            }
        };
        self.paused = paused;
        self.set(&regmap::STATUS, regmap::STATUS_DONE.val(1))?;
        let cycles = self.reg(&regmap::CYCLES)?;
        let err = self.reg(&regmap::ERROR)?;
        if err != 0 {
            self.set(&regmap::ERROR, err)?;
        }
        if regmap::ERROR_BUS_MISUSE.is_set(err) {
            return Err(Error::BusMisuse);
        }
        if regmap::ERROR_NOT_PD.is_set(err) {
            return Err(Error::NotPositiveDefinite { pivot: regmap::ERROR_NPD_PIVOT.get(err) });
        }
        if regmap::ERROR_ACC_OVERFLOW.is_set(err) {
            return Err(Error::AccumulatorOverflow);
        }
        if regmap::ERROR_SATURATED.is_set(err) {
            let count = self.reg(&regmap::SAT_COUNT)?;
            return Err(Error::Saturated { count, cycles });
        }
        Ok(Done { cycles, polls, paused })
    }
}

/// The driver's word accesses, for [`coproc_gate::gate_paused`].
impl<B: Bus> WordPort for Driver<B> {
    type Error = Error<B::Error>;
    fn read_word(&mut self, addr: Addr) -> Result<i64, Self::Error> {
        Driver::read_word(self, addr)
    }
    fn write_word(&mut self, addr: Addr, raw: i64) -> Result<(), Self::Error> {
        Driver::write_word(self, addr, raw)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A bus that answers ID and CONFIG, records writes and reports the coprocessor idle and
    /// done on every STATUS read.
    struct Fake {
        writes: u32,
    }

    impl Bus for Fake {
        type Error = Never;
        fn read(&mut self, offset: u32) -> Result<u32, Never> {
            Ok(match offset {
                o if o == regmap::ID.offset => regmap::ID_VALUE,
                o if o == regmap::CONFIG.offset => regmap::CONFIG_WORD_BITS.val(26),
                o if o == regmap::STATUS.offset => regmap::STATUS_DONE.val(1),
                _ => 0,
            })
        }
        fn write(&mut self, _offset: u32, _value: u32) -> Result<(), Never> {
            self.writes += 1;
            Ok(())
        }
    }

    #[test]
    fn a_running_prediction_guards_the_window_and_new_commands() {
        let mut d = Driver::init(Fake { writes: 0 }, 26).unwrap();
        d.start_predict().unwrap();
        assert!(d.running());
        let before = d.bus_mut().writes;
        assert_eq!(d.write_word(0, 1), Err(Error::Running));
        assert_eq!(d.read_word(0), Err(Error::Running));
        assert_eq!(d.update(14, UpdateForm::Symmetric), Err(Error::Running));
        assert_eq!(d.step_to_gate(14, UpdateForm::Symmetric), Err(Error::Running));
        assert_eq!(d.start_predict(), Err(Error::Running));
        assert_eq!(d.bus_mut().writes, before, "nothing reached the bus");
        let done = d.finish().unwrap();
        assert!(!d.running() && !done.paused);
        d.write_word(0, 1).unwrap();
        assert_eq!(d.finish().unwrap().polls, 0, "nothing to wait for");
    }
}
