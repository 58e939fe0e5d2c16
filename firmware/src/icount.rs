//! Instruction counting on QEMU with `-icount`, through SysTick.
//!
//! QEMU does not model the DWT cycle counter (`DWT.CYCCNT` reads 0), but under
//! `-icount shift=S` its virtual clock advances exactly `2^S` ns per guest instruction, and
//! SysTick (processor clock) on `mps2-an385` is clocked by the board's 25 MHz SYSCLK: one tick
//! per 40 ns of virtual time. So an interval of `n` instructions lasts `n * 2^S / 40` ticks,
//! give or take one tick for the phase:
//!
//! | S | ticks per instruction | result |
//! | --- | --- | --- |
//! | 0 | 1/40 | resolution 40 instructions (SysTick does *not* count instructions) |
//! | 3 | 1/5 | resolution 5 |
//! | 7 | 3.2 | exact: `n = round(ticks * 40 / 2^S)`, since the phase error is < 1 tick |
//!
//! `S >= 7` gives exact counts; `sim/qemu/run-firmware.sh` uses 7. [`Icount::init`] finds `S`
//! by timing a loop of known length, measures the cost of a measurement, and in exact mode
//! self-tests: a loop of `n` iterations must measure exactly `2(n - 1)` instructions more
//! than a loop of one.
//!
//! SysTick runs with reload `0xFF_FFFF`, counting down; its exception counts wraps, which
//! extends the 24-bit counter to 56 bits, so intervals of any length can be measured (a wrap
//! comes every 2^24 ticks: 5.2 M instructions at S = 7, 671 M at S = 0). The handler's own
//! instructions are subtracted from an interval for each wrap inside it (its cost is
//! calibrated in exact mode).
//!
//! On real hardware, use `DWT.CYCCNT` instead: this module only makes sense under QEMU.

use core::sync::atomic::{AtomicU32, Ordering};
use cortex_m::peripheral::{syst::SystClkSource, SCB, SYST};
use cortex_m_rt::exception;

/// SysTick reload: the full 24-bit range.
pub const RELOAD: u32 = 0x00FF_FFFF;
/// Virtual nanoseconds per SysTick tick (QEMU mps2 SYSCLK = 25 MHz).
pub const TICK_NS: u64 = 40;
/// Smallest shift at which counts are exact (2^7 / 40 = 3.2 ticks per instruction).
pub const EXACT_SHIFT: u32 = 7;

static WRAPS: AtomicU32 = AtomicU32::new(0);

#[exception]
fn SysTick() {
    // Only this handler writes WRAPS: a plain load/store suffices.
    WRAPS.store(WRAPS.load(Ordering::Relaxed).wrapping_add(1), Ordering::Relaxed);
}

/// A point in time: extended SysTick ticks, and the number of wrap interrupts taken so far.
#[derive(Clone, Copy, Debug)]
struct Mark {
    ticks: u64,
    handled: u32,
}

/// The extended SysTick tick count (monotonic, 56 bits): a time stamp for the bridge
/// (`bridge.rs`), whose host turns intervals into instructions.
#[cfg_attr(not(feature = "coproc"), allow(dead_code))]
pub fn ticks() -> u64 {
    now().ticks
}

/// Reads the extended tick count (monotonic, 56 bits).
#[inline(never)]
fn now() -> Mark {
    loop {
        let w1 = WRAPS.load(Ordering::Relaxed);
        let cvr = SYST::get_current();
        let pending = SCB::is_pendst_pending();
        let w2 = WRAPS.load(Ordering::Relaxed);
        if w1 == w2 {
            // The period starts where the exception is raised, at the 1 -> 0 step: CVR runs
            // 0, RELOAD, RELOAD - 1, ..., 1 (and reads 0 after `clear_current` until the
            // first tick, which raises nothing).
            let phase = RELOAD.wrapping_sub(cvr).wrapping_add(1) & RELOAD;
            // A wrap whose exception is not taken yet: the period has just begun.
            let w = if pending && phase < RELOAD / 2 { w1.wrapping_add(1) } else { w1 };
            let ticks = (u64::from(w) << 24) | u64::from(phase);
            return Mark { ticks, handled: w1 };
        }
    }
}

/// Runs `n` iterations of a 2-instruction loop (`subs`, `bne`): `2n` instructions (nothing
/// for `n == 0`). With a constant `n` the only other instruction is one move of `n`.
#[inline(always)]
pub fn spin(n: u32) {
    if n == 0 {
        return;
    }
    // SAFETY: a register-only loop.
    unsafe { core::arch::asm!("1: subs {0}, #1", "bne 1b", inout(reg) n => _, options(nomem, nostack)) };
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CalibrationError {
    /// The known loop's tick count matches no `-icount shift` (not running under QEMU
    /// `-icount`?): `ticks` ticks for `instructions` instructions.
    NoShift { ticks: u64, instructions: u64 },
    /// In exact mode a loop of `n` iterations did not measure `2n` more instructions than one
    /// of 1.
    SelfTest { n: u32, measured: u64 },
    /// No calibration interval with exactly one wrap interrupt was found, or the handler
    /// cost looks wrong.
    Handler,
}

impl core::fmt::Display for CalibrationError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            Self::NoShift { ticks, instructions } => write!(
                f,
                "{ticks} SysTick ticks for {instructions} instructions match no -icount shift \
                 (run under qemu-system-arm -icount shift=7)"
            ),
            Self::SelfTest { n, measured } => {
                write!(f, "self-test: spin({n}) measured {measured} instructions beyond spin(1), expected {}", 2 * (n - 1))
            }
            Self::Handler => write!(f, "could not calibrate the SysTick wrap handler"),
        }
    }
}

/// Times one call of `f`: (ticks, wrap interrupts taken). Not inlined, so the instructions
/// around the call are the same for every `f`.
#[inline(never)]
fn raw(f: &mut dyn FnMut()) -> (u64, u32) {
    let a = now();
    f();
    let b = now();
    (b.ticks - a.ticks, b.handled.wrapping_sub(a.handled))
}

/// A calibrated instruction counter.
#[derive(Clone, Copy, Debug)]
pub struct Icount {
    shift: u32,
    /// Instructions of `measure(|| ())` (subtracted by `measure`).
    overhead: u64,
    /// Instructions of `measure_dyn(&mut || ())` (subtracted by `measure_dyn`).
    overhead_dyn: u64,
    /// Instructions of one wrap interrupt (subtracted per wrap inside an interval).
    handler: u64,
}

impl Icount {
    /// Starts SysTick (reload 0xFF_FFFF, processor clock, wrap interrupt) and calibrates.
    pub fn init(mut syst: SYST) -> Result<Self, CalibrationError> {
        syst.disable_counter();
        syst.set_clock_source(SystClkSource::Core);
        syst.set_reload(RELOAD);
        syst.clear_current();
        syst.enable_interrupt();
        syst.enable_counter();
        // SysTick is ours from now on (`syst` is consumed here); the handler and `now` use
        // the registers directly.

        // 1. The shift, from a loop of 2 * 250_000 instructions.
        const K: u32 = 250_000;
        let instructions = 2 * u64::from(K);
        let (ticks, _) = raw(&mut || spin(K));
        let shift = (0..=12u32)
            .find(|&s| {
                let expect = (instructions << s) / TICK_NS;
                ticks.abs_diff(expect) <= expect / 100 + 2
            })
            .ok_or(CalibrationError::NoShift { ticks, instructions })?;
        let mut ic = Self { shift, overhead: 0, overhead_dyn: 0, handler: 0 };

        // 2. The cost of measuring nothing (minimum of a few, to skip a wrap): through
        // `measure_dyn`, then through `measure`'s wrapper.
        ic.overhead_dyn = (0..4).map(|_| ic.instructions(raw(&mut || ()).0)).min().unwrap_or(0);
        ic.overhead = ic.overhead_dyn + (0..4).map(|_| ic.measure(|| ()).1).min().unwrap_or(0);

        if ic.exact() {
            // 3. The wrap handler's cost: time one loop length until one interval holds
            // exactly one wrap and another none (icount is deterministic: so is this).
            let wrap_instr = ((1u64 << 24) * TICK_NS) >> shift;
            let n = (wrap_instr / 5).min(u64::from(u32::MAX / 2)) as u32;
            let (mut none, mut one) = (None, None);
            for _ in 0..32 {
                let (ticks, wraps) = raw(&mut || spin(n));
                let count = ic.instructions(ticks);
                match wraps {
                    0 => none = Some(count),
                    1 => one = Some(count),
                    _ => {}
                }
                if none.is_some() && one.is_some() {
                    break;
                }
            }
            match (none, one) {
                (Some(x), Some(y)) if y > x && y - x < 100 => ic.handler = y - x,
                _ => return Err(CalibrationError::Handler),
            }

            // 4. Self-test: exact differences of loop lengths. (Constant lengths: each closure
            // is one `mov`, the loop, and a return.)
            let base = ic.measure_dyn(&mut || spin(1));
            let runs = [
                (2, ic.measure_dyn(&mut || spin(2))),
                (3, ic.measure_dyn(&mut || spin(3))),
                (7, ic.measure_dyn(&mut || spin(7))),
                (100, ic.measure_dyn(&mut || spin(100))),
                (1000, ic.measure_dyn(&mut || spin(1000))),
            ];
            for (n, m) in runs {
                let measured = m.wrapping_sub(base);
                if measured != 2 * u64::from(n - 1) {
                    return Err(CalibrationError::SelfTest { n, measured });
                }
            }
        }
        Ok(ic)
    }

    /// The `-icount shift` QEMU runs with.
    pub fn shift(&self) -> u32 {
        self.shift
    }

    /// Whether counts are exact (shift >= 7).
    pub fn exact(&self) -> bool {
        self.shift >= EXACT_SHIFT
    }

    /// Resolution of a count, in instructions (1 when exact; approximate below shift 7).
    pub fn resolution(&self) -> u64 {
        if self.exact() {
            1
        } else {
            TICK_NS.div_ceil(1 << self.shift)
        }
    }

    /// Instructions of measuring an empty closure with [`measure`](Self::measure) (subtracted
    /// from its counts).
    pub fn overhead(&self) -> u64 {
        self.overhead
    }

    /// Instructions of one SysTick wrap interrupt (exact mode; else 0).
    pub fn handler_cost(&self) -> u64 {
        self.handler
    }

    /// Ticks to instructions, rounded to nearest.
    pub fn instructions(&self, ticks: u64) -> u64 {
        let half = (1u64 << self.shift) >> 1;
        (ticks * TICK_NS + half) >> self.shift
    }

    /// Instructions of one call of `f`, beyond those of calling an empty closure (so an
    /// empty `f` measures 0; a non-empty one includes its own prologue and epilogue). Wrap
    /// interrupts inside the call are not counted.
    pub fn measure_dyn(&self, f: &mut dyn FnMut()) -> u64 {
        self.count(raw(f), self.overhead_dyn)
    }

    /// Runs `f` and counts its instructions: 0 for an empty `f`; otherwise its body, its
    /// prologue and epilogue and the moving out of its result (a few instructions). Wrap
    /// interrupts inside the call are not counted.
    pub fn measure<R>(&self, f: impl FnOnce() -> R) -> (R, u64) {
        let mut f = Some(f);
        let mut out = None;
        let timed = raw(&mut || {
            if let Some(f) = f.take() {
                out = Some(f());
            }
        });
        match out {
            Some(r) => (r, self.count(timed, self.overhead)),
            // `raw` always calls the closure once.
            None => unreachable!(),
        }
    }

    fn count(&self, (ticks, wraps): (u64, u32), overhead: u64) -> u64 {
        self.instructions(ticks).saturating_sub(overhead + u64::from(wraps) * self.handler)
    }
}
