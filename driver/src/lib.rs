//! The Cortex-M3 driver of the qekf coprocessor.
//!
//! Everything it knows about the hardware comes from `qekf-core`: register offsets and fields
//! from [`regmap`], word addresses of the matrix memory from [`MemMap`], the update forms from
//! [`program`](qekf_core::program). It is generic over a [`Bus`]: [`Mmio`] (volatile accesses
//! on the target), or on the host a simulated coprocessor (the sequencer model, the RustHDL
//! circuit, Verilator).
//!
//! A step, as the firmware runs it: write A~'s non-zeros and Q~ ([`Driver::write_word`] at
//! [`MemMap`] addresses), [`Driver::predict`]; write H~'s non-zeros, R~ and nu~,
//! [`Driver::update`]; read dx~ with [`Driver::read_word`]. Every status flag surfaces as a
//! typed [`Error`]; nothing panics.
//!
//! The batch accesses ([`Driver::write_words`], [`Driver::write_gather`] with a [`Gather`]
//! table, [`Driver::read_words`], [`Driver::read_words_i32`], [`Driver::read_tri_diag_i32`])
//! check the window once for
//! the whole batch (a running prediction, words outside the map, a table that reaches past its
//! source) and refuse it before any word reaches the bus; then each word is one bus access and
//! its loop, nothing else (on the Cortex-M3 about 3 to 13 instructions a word besides the
//! access, where a checked single-word access takes about 40).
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

/// The window's byte offset of the matrix-memory words `addr..addr + len` of a map of `words`
/// words, if they are all in it.
#[inline(always)]
fn words_offset(addr: Addr, len: usize, words: usize) -> Option<u32> {
    (usize::from(addr) + len <= words).then(|| regmap::MEM.word_offset(u32::from(addr)))
}

/// The shift that sign-extends a W-bit word in a bus word ([`extend`]; W <= 32: the bus is 32
/// bits wide).
#[inline(always)]
fn ext_shift(word_bits: u32) -> u32 {
    32u32.saturating_sub(word_bits)
}

/// A bus word as its W-bit word, sign-extended (`sh = ext_shift(W)`).
#[inline(always)]
fn extend(v: u32, sh: u32) -> i64 {
    i64::from(((v as i32) << sh) >> sh)
}

/// The consecutive words at byte offset `off` into `dst`, sign-extended from W bits.
#[inline(always)]
fn read_i32<B: Bus>(bus: &mut B, mut off: u32, word_bits: u32, dst: &mut [i32]) -> Result<(), B::Error> {
    let sh = ext_shift(word_bits);
    for d in dst {
        let v = bus.read(off)? as i32;
        *d = (v << sh) >> sh;
        off += 4;
    }
    Ok(())
}

/// The memory window at the gate's pause ([`Driver::gate`]): the driver's bus and word accesses,
/// borrowed apart from its memory map (which the gate reads at the same time).
struct PausedPort<'a, B: Bus> {
    bus: &'a mut B,
    words: usize,
    word_bits: u32,
}

impl<B: Bus> WordPort for PausedPort<'_, B> {
    type Error = Error<B::Error>;
    fn read_word(&mut self, addr: Addr) -> Result<i64, Self::Error> {
        let off = words_offset(addr, 1, self.words).ok_or(Error::BadArgument)?;
        Ok(extend(self.bus.read(off).map_err(Error::Bus)?, ext_shift(self.word_bits)))
    }
    fn write_word(&mut self, addr: Addr, raw: i64) -> Result<(), Self::Error> {
        let off = words_offset(addr, 1, self.words).ok_or(Error::BadArgument)?;
        self.bus.write(off, raw as u32).map_err(Error::Bus)
    }
    fn read_words_i32(&mut self, addr: Addr, dst: &mut [i32]) -> Result<(), Self::Error> {
        let off = words_offset(addr, dst.len(), self.words).ok_or(Error::BadArgument)?;
        read_i32(self.bus, off, self.word_bits, dst).map_err(Error::Bus)
    }
}

/// An index table for [`Driver::write_gather`] with its largest index, worked out once
/// (`const`), so that a batch checks it against the source in one compare.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Gather<'a> {
    index: &'a [u16],
    max: u16,
}

impl<'a> Gather<'a> {
    pub const fn new(index: &'a [u16]) -> Gather<'a> {
        let (mut max, mut k) = (0, 0);
        while k < index.len() {
            if index[k] > max {
                max = index[k];
            }
            k += 1;
        }
        Gather { index, max }
    }

    /// The first `n` entries (all of them if there are fewer); the largest index stays an upper
    /// bound of theirs.
    pub fn prefix(&self, n: usize) -> Gather<'a> {
        let n = n.min(self.index.len());
        Gather { index: self.index.split_at(n).0, max: self.max }
    }

    pub fn len(&self) -> usize {
        self.index.len()
    }

    pub fn is_empty(&self) -> bool {
        self.index.is_empty()
    }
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
        self.window_words(addr, 1)
    }

    /// The byte offset of matrix-memory words `addr..addr + len`, checked once for a batch of
    /// accesses: as [`Driver::write_word`]'s (a prediction running, words outside the map).
    #[inline]
    fn window_words(&self, addr: Addr, len: usize) -> Result<u32, Error<B::Error>> {
        if self.running {
            return Err(Error::Running);
        }
        words_offset(addr, len, self.map.words).ok_or(Error::BadArgument)
    }

    /// Writes `words` to the consecutive matrix-memory words from `addr` (the low W bits of
    /// each), with one check of the window for the batch ([`Driver::write_word`]'s errors,
    /// before any word is written): each word is one bus write and nothing else.
    pub fn write_words(&mut self, addr: Addr, words: &[i64]) -> Result<(), Error<B::Error>> {
        let mut off = self.window_words(addr, words.len())?;
        for &w in words {
            self.bus.write(off, w as u32).map_err(Error::Bus)?;
            off += 4;
        }
        Ok(())
    }

    /// Writes a gathered buffer: word `k` of the consecutive matrix-memory words from `addr` is
    /// `src[index[k]]` ([`Gather`]; its low 32 bits: the device keeps the low W). The window and
    /// the table's largest index are checked once for the batch, before any word is written
    /// ([`Driver::write_word`]'s errors, or [`Error::BadArgument`]); then each word is one bus
    /// write. (No compare with a copy of the device's words: for A~'s state rows and H~ nearly
    /// every word changes every step, so a compare costs more M3 instructions than the few
    /// writes it saves cost bus cycles.)
    pub fn write_gather(&mut self, addr: Addr, src: &[i64], index: &Gather<'_>) -> Result<(), Error<B::Error>> {
        let mut off = self.window_words(addr, index.index.len())?;
        if !index.index.is_empty() && usize::from(index.max) >= src.len() {
            return Err(Error::BadArgument);
        }
        for &i in index.index {
            // SAFETY: every entry of a `Gather` is at most its `max` (worked out by
            // `Gather::new` over the whole table, whose fields are private; `prefix` keeps it),
            // and `max < src.len()` was checked above. A per-word check here cost 3 of the
            // loop's 8 M3 instructions (the compiler cannot see the table's bound).
            let w = unsafe { *src.get_unchecked(usize::from(i)) } as u32;
            self.bus.write(off, w).map_err(Error::Bus)?;
            off += 4;
        }
        Ok(())
    }

    /// Reads the consecutive matrix-memory words from `addr` into `dst` (each sign-extended from
    /// W bits), with one check of the window for the batch ([`Driver::read_word`]'s errors,
    /// before any word is read).
    pub fn read_words(&mut self, addr: Addr, dst: &mut [i64]) -> Result<(), Error<B::Error>> {
        let mut off = self.window_words(addr, dst.len())?;
        let sh = ext_shift(self.word_bits);
        for d in dst {
            *d = extend(self.bus.read(off).map_err(Error::Bus)?, sh);
            off += 4;
        }
        Ok(())
    }

    /// Reads the diagonal of the packed lower triangle at `addr` (row i from word i(i+1)/2, so
    /// the diagonal word i is at i(i+3)/2) into `dst` as `i32`s, each sign-extended from W bits:
    /// one check of the window (the triangle's `dst.len()` rows) for the batch, then one bus
    /// read per word, the offset stepped by the row's length (no index table).
    pub fn read_tri_diag_i32(&mut self, addr: Addr, dst: &mut [i32]) -> Result<(), Error<B::Error>> {
        let n = dst.len();
        let mut off = self.window_words(addr, n * (n + 1) / 2)?;
        let sh = ext_shift(self.word_bits);
        let mut step = 8;
        for d in dst {
            let v = self.bus.read(off).map_err(Error::Bus)? as i32;
            *d = (v << sh) >> sh;
            off += step;
            step += 4;
        }
        Ok(())
    }

    /// Reads the consecutive matrix-memory words from `addr` into `dst` as `i32`s (each
    /// sign-extended from W bits; W <= 32), with one check of the window for the batch
    /// ([`Driver::read_word`]'s errors, before any word is read).
    pub fn read_words_i32(&mut self, addr: Addr, dst: &mut [i32]) -> Result<(), Error<B::Error>> {
        let off = self.window_words(addr, dst.len())?;
        read_i32(&mut self.bus, off, self.word_bits, dst).map_err(Error::Bus)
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
        Ok(extend(self.bus.read(off).map_err(Error::Bus)?, ext_shift(self.word_bits)))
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
        let cfg = self.reg(&regmap::CTRL)?
            & !(regmap::CTRL_START_PREDICT.mask()
                | regmap::CTRL_START_UPDATE.mask()
                | regmap::CTRL_START_STEP.mask()
                | regmap::CTRL_SOFT_RESET.mask());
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
    pub fn gate<X: Arith<V = i64>>(
        &mut self,
        x: &mut X,
        mem: &mut Memory<i64, X::R>,
        rows: usize,
        th: &Thresholds,
    ) -> Result<Decision, Error<B::Error>> {
        if !self.paused {
            return Err(Error::NotPaused);
        }
        // Paused, so not running: the window is the bus's, the map only bounds it.
        let mut port = PausedPort { bus: &mut self.bus, words: self.map.words, word_bits: self.word_bits };
        coproc_gate::gate_paused(x, mem, &self.map, rows, th, &mut port)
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
    fn read_words_i32(&mut self, addr: Addr, dst: &mut [i32]) -> Result<(), Self::Error> {
        Driver::read_words_i32(self, addr, dst)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A bus that answers ID and CONFIG, records writes (the last 8 memory-window ones too),
    /// reports the coprocessor idle and done on every STATUS read and answers a window read
    /// with `word(offset)`.
    struct Fake {
        writes: u32,
        reads: u32,
        log: [(u32, u32); 8],
    }

    impl Fake {
        fn new() -> Fake {
            Fake { writes: 0, reads: 0, log: [(0, 0); 8] }
        }
        /// What the window holds at `offset`: alternately negative and positive 26-bit words
        /// with bits set above bit 25 (to be sign-extended away).
        fn word(offset: u32) -> u32 {
            let k = (offset - regmap::MEM.offset) / 4;
            if k % 2 == 0 {
                0xFE00_0000 | (0x02FF_FFFF - k)
            } else {
                0x0400_0000 | k
            }
        }
    }

    impl Bus for Fake {
        type Error = Never;
        fn read(&mut self, offset: u32) -> Result<u32, Never> {
            self.reads += 1;
            Ok(match offset {
                o if o == regmap::ID.offset => regmap::ID_VALUE,
                o if o == regmap::CONFIG.offset => regmap::CONFIG_WORD_BITS.val(26),
                o if o == regmap::STATUS.offset => regmap::STATUS_DONE.val(1),
                o if o >= regmap::MEM.offset => Fake::word(o),
                _ => 0,
            })
        }
        fn write(&mut self, offset: u32, value: u32) -> Result<(), Never> {
            if offset >= regmap::MEM.offset {
                self.log[self.writes as usize % 8] = (offset, value);
            }
            self.writes += 1;
            Ok(())
        }
    }

    #[test]
    fn batches_are_checked_once_and_refused_whole() {
        let mut d = Driver::init(Fake::new(), 26).unwrap();
        let words = d.map().words;
        let (last, src) = ((words - 4) as Addr, [5i64, -6, 7, -(1 << 40) - 8]);
        let mut dst = [0i64; 4];
        // Past the end of the map, an index outside the source: nothing reaches the bus.
        let before = (d.bus_mut().writes, d.bus_mut().reads);
        assert_eq!(d.write_words(last + 1, &src), Err(Error::BadArgument));
        assert_eq!(d.read_words(last + 1, &mut dst), Err(Error::BadArgument));
        assert_eq!(d.write_gather(last + 1, &src, &Gather::new(&[0, 1, 2, 3])), Err(Error::BadArgument));
        assert_eq!(d.write_gather(last, &src, &Gather::new(&[0, 4, 2, 1])), Err(Error::BadArgument));
        assert_eq!(d.write_gather(last, &src, &Gather::new(&[0, 4, 2, 1, 3]).prefix(4)), Err(Error::BadArgument));
        assert_eq!(d.write_words(Addr::MAX, &src[..1]), Err(Error::BadArgument));
        assert_eq!((d.bus_mut().writes, d.bus_mut().reads), before);
        // While a prediction runs: refused as single words are.
        d.start_predict().unwrap();
        let before = (d.bus_mut().writes, d.bus_mut().reads);
        assert_eq!(d.write_words(0, &src), Err(Error::Running));
        assert_eq!(d.read_words(0, &mut dst), Err(Error::Running));
        assert_eq!(d.write_gather(0, &src, &Gather::new(&[0, 1, 2, 3])), Err(Error::Running));
        assert_eq!((d.bus_mut().writes, d.bus_mut().reads), before);
        d.finish().unwrap();
        // The last words of the map are in range.
        d.write_words(last, &src).unwrap();
        let off = |k: u32| regmap::MEM.word_offset(u32::from(last) + k);
        let n = d.bus_mut().writes as usize;
        assert_eq!(d.bus_mut().log[(n - 1) % 8], (off(3), (-(1i64 << 40) - 8) as u32));
        assert_eq!(d.bus_mut().log[(n - 4) % 8], (off(0), 5));
        d.read_words(last, &mut dst).unwrap();
        for (k, &v) in dst.iter().enumerate() {
            let w = Fake::word(off(k as u32));
            assert_eq!(v, i64::from(((w << 6) as i32) >> 6), "word {k}: sign-extended from 26 bits");
            assert_eq!(v, d.read_word(last + k as Addr).unwrap());
        }
    }

    #[test]
    fn words_are_read_as_i32() {
        let mut d = Driver::init(Fake::new(), 26).unwrap();
        let mut s = [7i32; 12];
        let reads = d.bus_mut().reads;
        d.read_words_i32(100, &mut s[..10]).unwrap();
        assert_eq!(d.bus_mut().reads - reads, 10);
        for (k, &v) in s.iter().enumerate() {
            if k < 10 {
                assert_eq!(i64::from(v), d.read_word(100 + k as Addr).unwrap(), "word {k}");
            } else {
                assert_eq!(v, 7, "word {k} untouched");
            }
        }
        // Past the map's end: refused before any read; while running, too.
        let (words, reads) = (d.map().words, d.bus_mut().reads);
        assert_eq!(d.read_words_i32((words - 11) as Addr, &mut s), Err(Error::BadArgument));
        assert_eq!(d.bus_mut().reads, reads);
        d.read_words_i32((words - 12) as Addr, &mut s).unwrap();
        d.start_predict().unwrap();
        assert_eq!(d.read_words_i32(0, &mut s), Err(Error::Running));
    }

    #[test]
    fn a_triangle_s_diagonal_is_read_word_for_word() {
        let mut d = Driver::init(Fake::new(), 26).unwrap();
        let mut diag = [0i32; 6];
        let reads = d.bus_mut().reads;
        d.read_tri_diag_i32(40, &mut diag).unwrap();
        assert_eq!(d.bus_mut().reads - reads, 6);
        for (i, &v) in diag.iter().enumerate() {
            // Row i starts at i (i + 1) / 2; its diagonal is i words on.
            assert_eq!(i64::from(v), d.read_word((40 + i * (i + 1) / 2 + i) as Addr).unwrap(), "diagonal word {i}");
        }
        // The triangle (21 words for 6 rows) must fit the map; while running, refused.
        let (words, reads) = (d.map().words, d.bus_mut().reads);
        assert_eq!(d.read_tri_diag_i32((words - 20) as Addr, &mut diag), Err(Error::BadArgument));
        assert_eq!(d.bus_mut().reads, reads);
        d.read_tri_diag_i32((words - 21) as Addr, &mut diag).unwrap();
        d.start_predict().unwrap();
        assert_eq!(d.read_tri_diag_i32(0, &mut diag), Err(Error::Running));
    }

    #[test]
    fn write_gather_writes_every_word_of_the_table() {
        let mut d = Driver::init(Fake::new(), 26).unwrap();
        let src = [10i64, 11, 12, 13, 14, 15];
        let index = Gather::new(&[5u16, 0, 3]);
        assert_eq!((index.len(), index.prefix(2).len(), index.prefix(9).len()), (3, 2, 3));
        let w0 = d.bus_mut().writes;
        d.write_gather(7, &src, &index).unwrap();
        assert_eq!(d.bus_mut().writes - w0, 3);
        let log = d.bus_mut().log;
        let at = |k: usize| log[(w0 as usize + k) % 8];
        let off = |k: u32| regmap::MEM.word_offset(k);
        assert_eq!((at(0), at(1), at(2)), ((off(7), 15), (off(8), 10), (off(9), 13)));
        // Only the low 32 bits reach the device.
        let src2 = [10i64 + (1 << 32), 11, 12, 13, 14, -1];
        d.write_gather(7, &src2, &index.prefix(2)).unwrap();
        let log = d.bus_mut().log;
        assert_eq!((log[(w0 as usize + 3) % 8], log[(w0 as usize + 4) % 8]), ((off(7), u32::MAX), (off(8), 10)));
        assert_eq!(d.bus_mut().writes - w0, 5);
    }

    #[test]
    fn a_running_prediction_guards_the_window_and_new_commands() {
        let mut d = Driver::init(Fake::new(), 26).unwrap();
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
