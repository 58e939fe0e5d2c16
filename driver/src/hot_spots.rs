//! The filter's hot spots on the coprocessor: [`CoprocHotSpots`] puts a [`Driver`] behind
//! `qekf_core::filter::HotSpots`, so the firmware's filter (`qekf_core::filter::Filter`) runs
//! the same step with its hot spots in hardware.
//!
//! A step, as the filter calls it:
//! 1. [`HotSpots::predict`]: the A~ words of the rows that depend on the state go to their
//!    memory map addresses (only the quaternion rows of A do, `A_STATE_ROWS`; the rest are
//!    written once, at [`HotSpots::load`]), then CTRL.START_PREDICT, and it returns: the M3
//!    computes h, C and z - h while the coprocessor propagates P~. The words are gathered by a
//!    constant table of where each word of the memory map is in the filter's memory
//!    ([`Driver::write_gather`], one window check per buffer).
//! 2. [`HotSpots::update`]: waits for the prediction, writes the H~ words of the update's rows
//!    and nu~, runs the update (with the gate: to the pause, [`Driver::gate`],
//!    [`Driver::resume`]) and reads dx~.
//! 3. [`HotSpots::check_p_diag`]: reads P~'s diagonal back ([`Driver::read_tri_diag_i32`]) for
//!    the filter's envelope check; [`HotSpots::write_p_row`] writes a clamped row back.
//!
//! The words are bit-exact to the software's (`qekf_core::filter::Software`): the coprocessor
//! runs the same program on the same datapath, and the gate is decided by the same function on
//! the S words read back. A saturation flag is counted ([`HotSpots::device_saturations`]), not
//! an error: the results are in memory, clamped, as the software's would be.

use qekf_core::datapath::{FixedArith, Recip};
use qekf_core::filter::{HotSpotError, HotSpots, A_STATE_ROWS};
use qekf_core::gate::{Decision, Thresholds};
use qekf_core::memmap::{Addr, MemMap};
use qekf_core::program::{Buf, MacCounts, Memory, UpdateForm, A_STRUCTURE, H_STRUCTURE, N_MEAS, N_STATE};

use crate::{Bus, Done, Driver, Error, Gather};

/// Number of A~ words (A's structure) and H~ words (H's structure).
const A_WORDS: usize = {
    let mut n = 0;
    let mut i = 0;
    while i < N_STATE {
        n += A_STRUCTURE[i].len();
        i += 1;
    }
    n
};
const H_WORDS: usize = {
    let mut n = 0;
    let mut i = 0;
    while i < N_MEAS {
        n += H_STRUCTURE[i].len();
        i += 1;
    }
    n
};

/// Where each A~ word of the memory map (A's structure, row by row) is in the filter's
/// `mem.a` read as one flat array: `row * N_STATE + column`.
const A_INDEX: [u16; A_WORDS] = {
    let mut t = [0u16; A_WORDS];
    let (mut i, mut k) = (0, 0);
    while i < N_STATE {
        let mut c = 0;
        while c < A_STRUCTURE[i].len() {
            t[k] = (i * N_STATE + A_STRUCTURE[i][c]) as u16;
            k += 1;
            c += 1;
        }
        i += 1;
    }
    t
};

/// Where each H~ word of the memory map is in `mem.h` read as one flat array.
const H_INDEX: [u16; H_WORDS] = {
    let mut t = [0u16; H_WORDS];
    let (mut r, mut k) = (0, 0);
    while r < N_MEAS {
        let mut c = 0;
        while c < H_STRUCTURE[r].len() {
            t[k] = (r * N_STATE + H_STRUCTURE[r][c]) as u16;
            k += 1;
            c += 1;
        }
        r += 1;
    }
    t
};

/// The A~ words of the rows that depend on the state (the first words of the memory map's A~):
/// the others are written once, at [`HotSpots::load`].
const A_STATE_WORDS: usize = {
    let (mut n, mut i) = (0, 0);
    while i < A_STATE_ROWS {
        n += A_STRUCTURE[i].len();
        i += 1;
    }
    n
};

/// The tables as [`Driver::write_gather`] takes them.
const A_GATHER: Gather<'static> = Gather::new(&A_INDEX);
const H_GATHER: Gather<'static> = Gather::new(&H_INDEX);

/// The H~ words of the first `r` rows: `H_PREFIX[r]` (rows after the update's keep theirs).
const H_PREFIX: [usize; N_MEAS + 1] = {
    let mut t = [0; N_MEAS + 1];
    let mut r = 0;
    while r < N_MEAS {
        t[r + 1] = t[r] + H_STRUCTURE[r].len();
        r += 1;
    }
    t
};

/// Counts of one step's device work, for reports.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DeviceCounts {
    /// Coprocessor clocks (CYCLES summed over the step's command segments).
    pub cycles: u64,
    /// Matrix-memory words written and read.
    pub words_written: u32,
    pub words_read: u32,
    /// Command segments run.
    pub segments: u32,
}

/// The coprocessor behind the filter's hot-spot interface.
pub struct CoprocHotSpots<B: Bus> {
    pub driver: Driver<B>,
    map: MemMap,
    /// Saturated elements the coprocessor reported (SAT_COUNT), summed.
    saturations: u64,
    /// Accumulator overflows it reported.
    overflows: u64,
    /// This step's counts (reset by [`HotSpots::predict`]).
    pub step: DeviceCounts,
    /// Counts over the run.
    pub total: DeviceCounts,
}

fn device<E>(e: &Error<E>) -> HotSpotError {
    match e {
        Error::NotPositiveDefinite { pivot } => HotSpotError::NotPositiveDefinite { pivot: *pivot as usize },
        Error::Bus(_) => HotSpotError::Device("bus error"),
        Error::NoDevice { .. } => HotSpotError::Device("no coprocessor"),
        Error::WordBits { .. } => HotSpotError::Device("word length mismatch"),
        Error::Timeout { .. } => HotSpotError::Device("timeout"),
        Error::Saturated { .. } => HotSpotError::Device("saturated"),
        Error::AccumulatorOverflow => HotSpotError::Device("accumulator overflow"),
        Error::BusMisuse => HotSpotError::Device("bus misuse"),
        Error::BadArgument => HotSpotError::Device("bad argument"),
        Error::NotPaused => HotSpotError::Device("not paused"),
        Error::Running => HotSpotError::Device("a command is still running"),
    }
}

impl<B: Bus> CoprocHotSpots<B> {
    pub fn new(driver: Driver<B>) -> Self {
        let map = driver.map().clone();
        CoprocHotSpots { driver, map, saturations: 0, overflows: 0, step: DeviceCounts::default(), total: DeviceCounts::default() }
    }

    /// Gives the driver back.
    pub fn release(self) -> Driver<B> {
        self.driver
    }

    fn write(&mut self, addr: Addr, raw: i64) -> Result<(), HotSpotError> {
        self.count_writes(1);
        self.driver.write_word(addr, raw).map_err(|e| device(&e))
    }

    fn count_writes(&mut self, n: u32) {
        self.step.words_written += n;
        self.total.words_written += n;
    }

    fn count_reads(&mut self, n: u32) {
        self.step.words_read += n;
        self.total.words_read += n;
    }

    /// A command segment's result: a saturation is counted and is not an error.
    fn segment(&mut self, r: Result<Done, Error<B::Error>>) -> Result<(), HotSpotError> {
        let cycles = match r {
            Ok(d) => d.cycles,
            Err(Error::Saturated { count, cycles }) => {
                self.saturations += u64::from(count);
                cycles
            }
            Err(Error::AccumulatorOverflow) => {
                // Flagged like a saturation by the software datapath (it counts and goes on).
                self.overflows += 1;
                0
            }
            Err(e) => return Err(device(&e)),
        };
        self.step.cycles += u64::from(cycles);
        self.step.segments += 1;
        self.total.cycles += u64::from(cycles);
        self.total.segments += 1;
        Ok(())
    }
}

impl<B: Bus> HotSpots for CoprocHotSpots<B> {
    /// Q~, R~, P~0, and every A~ and H~ word (the constant ones, the others as they are).
    fn load(&mut self, _arith: &mut FixedArith, mem: &Memory<i64, Recip>) -> Result<(), HotSpotError> {
        for i in 0..N_STATE {
            self.write(self.map.vec(Buf::Q, i), mem.q[i])?;
            for j in 0..=i {
                self.write(self.map.p(i, j), mem.p[i][j])?;
            }
        }
        for r in 0..N_MEAS {
            self.write(self.map.vec(Buf::R, r), mem.r[r])?;
        }
        // Every A~ and H~ word as it is now (the constant ones included: after this, only A~'s
        // state rows and H~ change).
        let (a0, h0) = (self.map.base[Buf::A as usize], self.map.base[Buf::H as usize]);
        for (k, &i) in A_INDEX.iter().enumerate() {
            let w = mem.a.as_flattened()[usize::from(i)];
            self.write(a0 + k as Addr, w)?;
        }
        for (k, &i) in H_INDEX.iter().enumerate() {
            let w = mem.h.as_flattened()[usize::from(i)];
            self.write(h0 + k as Addr, w)?;
        }
        Ok(())
    }

    fn predict(&mut self, _arith: &mut FixedArith, mem: &mut Memory<i64, Recip>, _macs: &mut MacCounts) -> Result<(), HotSpotError> {
        // A command still running (a step that ended early) finishes first.
        self.settle()?;
        self.step = DeviceCounts::default();
        let a0 = self.map.base[Buf::A as usize];
        self.driver.write_gather(a0, mem.a.as_flattened(), &A_GATHER.prefix(A_STATE_WORDS)).map_err(|e| device(&e))?;
        self.count_writes(A_STATE_WORDS as u32);
        self.driver.start_predict().map_err(|e| device(&e))
    }

    fn update(
        &mut self,
        arith: &mut FixedArith,
        mem: &mut Memory<i64, Recip>,
        rows: usize,
        form: UpdateForm,
        gate: Option<&Thresholds>,
        _macs: &mut MacCounts,
    ) -> Result<Option<Decision>, HotSpotError> {
        self.settle()?;
        let rows = rows.min(N_MEAS);
        // Rows past `rows` are not used by this update: they keep their words.
        let h = H_PREFIX[rows];
        let h0 = self.map.base[Buf::H as usize];
        self.driver.write_gather(h0, mem.h.as_flattened(), &H_GATHER.prefix(h)).map_err(|e| device(&e))?;
        self.driver.write_words(self.map.vec(Buf::Nu, 0), &mem.nu[..rows]).map_err(|e| device(&e))?;
        self.count_writes((h + rows) as u32);
        let decision = match gate {
            None => {
                let r = self.driver.update(rows as u32, form);
                self.segment(r)?;
                None
            }
            Some(th) => {
                let r = self.driver.update_to_gate(rows as u32, form);
                self.segment(r)?;
                let d = self.driver.gate(arith, mem, rows, th).map_err(|e| device(&e))?;
                self.count_reads(qekf_core::coproc_gate::s_word_count(rows) as u32);
                let r = self.driver.resume();
                self.segment(r)?;
                Some(d)
            }
        };
        self.driver.read_words(self.map.vec(Buf::Dx, 0), &mut mem.dx).map_err(|e| device(&e))?;
        self.count_reads(N_STATE as u32);
        Ok(decision)
    }

    fn settle(&mut self) -> Result<(), HotSpotError> {
        if !self.driver.running() {
            return Ok(());
        }
        let r = self.driver.finish();
        self.segment(r)
    }

    /// P~'s diagonal read back in one batch ([`Driver::read_tri_diag_i32`]), then each word
    /// compared with its limit.
    fn check_p_diag(&mut self, mem: &mut Memory<i64, Recip>, limit: &[i64; N_STATE]) -> Result<u32, HotSpotError> {
        let mut d = [0i32; N_STATE];
        self.driver.read_tri_diag_i32(self.map.base[Buf::P as usize], &mut d).map_err(|e| device(&e))?;
        self.count_reads(N_STATE as u32);
        let mut past = 0u32;
        let mut bit = 1u32;
        for (k, ((row, &w), &l)) in mem.p.iter_mut().zip(&d).zip(limit).enumerate() {
            let w = i64::from(w);
            // `get_mut`: k < N_STATE = the row's length, without a panic path.
            if let Some(p) = row.get_mut(k) {
                *p = w;
            }
            if w > l {
                past |= bit;
            }
            bit <<= 1;
        }
        Ok(past)
    }

    fn write_p_row(&mut self, mem: &Memory<i64, Recip>, i: usize) -> Result<(), HotSpotError> {
        for j in 0..N_STATE {
            let (r, c) = if j <= i { (i, j) } else { (j, i) };
            self.write(self.map.p(r, c), mem.p[r][c])?;
        }
        Ok(())
    }

    fn device_saturations(&self) -> u64 {
        self.saturations + self.overflows
    }
}
