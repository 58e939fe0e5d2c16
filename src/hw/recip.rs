//! The serial reciprocal unit: qformat Q8 `recip_restoring`, two quotient bits per clock.
//!
//! # Interface
//! Inputs `start`, `x` (W-bit word of format `x_fmt`), `e = F_x + F_out` ([`recip_shift`],
//! a signed [`E_BITS`]-bit port; valid formats give -128..=252). Outputs `busy`, `done`
//! (one-clock strobe), `q` (W bits, >= 0), `not_positive`, `overflow`.
//!
//! A `start` seen at a rising edge while not `busy` loads the unit in two clocks. The `start`
//! edge registers the divisor `d = x`, `not_positive = x <= 0` and, for the dividend `2^e`
//! with n = W - 1 ([`qformat::recip_iterations`]) quotient bits, what depends on e alone:
//! e < 0 gives q = 0 (no flag); 0 <= e < n puts the dividend's one bit into an n-bit shift
//! register (`dvd = 2^e`, shifted out MSB first, one bit per iteration); e >= n starts the
//! W-bit unsigned remainder at `2^(e-n)`. The next edge (the *load* clock) makes the one
//! compare of x with e: `overflow` iff e >= n and `2^e >= d 2^n`, i.e. `d <= 2^(e-n)` (Q8's
//! order: a non-positive x reports only `not_positive`). (In one clock, the exponent,
//! `e - n`, the power of two and this compare were the coprocessor's critical path: 16.1 ns
//! on the ECP5-25F; the start decodes the powers of two by compares of e with constants, as a
//! shifter after the core's subtract that makes e was 13.2 ns.) An odd n (an even W, the deployed case) also runs the first iteration in
//! the load clock (beside the compare; its bit is kept only without an error). The next
//! floor(n / 2) edges run restoring division, **two quotient bits per clock** (radix 4 as two
//! radix-2 steps in one clock: Q8's recurrence, so the same bits; the remainder stays below d,
//! so W - 1 register bits hold it); `done` and the result appear after the last. So **a
//! result takes 2 + floor(n / 2) = 2 + floor((W - 1) / 2) clocks from the `start` edge**
//! ([`recip_cycles`]: 14 at W = 26); `busy` is high for the load clock and the iteration
//! clocks, `start` is ignored while busy; `overflow` is valid from the load clock on. The
//! second step of a clock is computed for both outcomes of the first (from its difference
//! and from its unreduced remainder) and chosen by the first's quotient bit, so its carry
//! chains run beside the first's, not after them. On an error the iterations hold `q` at 0
//! (the remainder and divisor run on as they come: a clear in the load clock put the compare
//! in front of the remainder's multiplexers); `q` and the flags hold until the next start
//! (`q` is 0 after the start edge, then shows the partial quotient, `final >> remaining`,
//! while busy).

use qekf_core::qformat::{self, FormatError, QFormat};
use rust_hdl::prelude::*;

use super::bits::{from_signed, to_signed};
use super::sqrt::{SerialOut, SerialStart, SerialTiming, E_BITS};
use super::HwError;

/// The `e` input for `x_fmt -> out`: `F_x + F_out`.
pub const fn recip_shift(x_fmt: QFormat, out: QFormat) -> i32 {
    x_fmt.frac_bits + out.frac_bits
}

/// Clocks from the `start` edge to `done`: the start edge, the load clock (with the first
/// iteration when their count is odd), then `recip_iterations` = W - 1 iterations two per
/// clock: 2 + floor((W - 1) / 2).
pub const fn recip_cycles(word_bits: u32) -> u32 {
    1 + RECIP_LOAD_CLOCKS + (word_bits - 1) / 2
}

/// The reciprocal's load clock between its `start` edge and its first iteration.
pub const RECIP_LOAD_CLOCKS: u32 = 1;

/// The sequencer's failure rule for a reciprocal (as [`crate::hw::sqrt::sqrt_fail_threshold`]):
/// the coprocessor's reciprocal of a W-bit integer x takes `e = W - 3 + b` (b = x's bit length,
/// from the memory's leading-zero count, F_x = 0), and fails (x <= 0, or a quotient that
/// overflows: what [`crate::hw::ucode::RomExecutor`] stops at) iff `x < T` for the T returned
/// here. For each bit length b the quotient 2^e / x falls as x grows (e fixed), so the
/// overflowing words of length b are a prefix of [2^(b-1), 2^b); bisection finds each. `None`
/// if the failing words are not a prefix of the positive words (no single threshold: never at
/// these exponents, whose quotients lie in (2^(W-3), 2^(W-2)]).
pub fn recip_fail_threshold(word_bits: u32) -> Option<u64> {
    let w = word_bits;
    let word = QFormat { word_bits: w, frac_bits: 0 };
    let fails = |x: i64| {
        let b = 64 - x.leading_zeros();
        qformat::recip_restoring(x, word, QFormat { word_bits: w, frac_bits: w as i32 - 3 + b as i32 }).is_err()
    };
    // The first passing word of each bit length (2^b: none).
    let mut t: Option<u64> = None;
    for b in 1..w {
        let (first, last) = (1i64 << (b - 1), (1i64 << b) - 1);
        let p = if !fails(first) {
            first
        } else if fails(last) {
            last + 1
        } else {
            crate::hw::first_passing(first, last, |x| !fails(x))
        };
        match t {
            // Everything from T on must pass: this whole length does.
            Some(_) if p != first => return None,
            Some(_) => {}
            None if p <= last => t = Some(p as u64),
            None => {}
        }
    }
    Some(t.unwrap_or(1 << (w - 1)))
}

/// Cycle-accurate reference of [`RecipUnit`]: `qformat::recip_restoring` with the unit's timing.
#[derive(Clone, Debug)]
pub struct RecipModel(SerialTiming);

impl RecipModel {
    pub fn new(word_bits: u32) -> RecipModel {
        // The load clock runs the first iteration of an odd count.
        RecipModel(SerialTiming::new(word_bits, (word_bits - 1) % 2, true))
    }

    /// One rising edge with `start` asserted (`Some`) or not.
    pub fn clock(&mut self, start: Option<SerialStart>) -> SerialOut {
        self.0.clock(start, |(x, x_fmt, out)| match qformat::recip_restoring(x, x_fmt, out) {
            Ok(q) => (q, false, false),
            Err(FormatError::NotPositive) => (0, true, false),
            Err(FormatError::Overflow) => (0, false, true),
            Err(e) => unreachable!("recip of an in-range word: {e}"),
        })
    }
}

/// The reciprocal circuit for W-bit words (see the module doc).
#[derive(LogicBlock)]
pub struct RecipUnit<const W: usize> {
    pub clock: Signal<In, Clock>,
    pub start: Signal<In, Bit>,
    pub x: Signal<In, Signed<W>>,
    pub e: Signal<In, Signed<E_BITS>>,
    pub busy: Signal<Out, Bit>,
    pub done: Signal<Out, Bit>,
    pub q: Signal<Out, Signed<W>>,
    pub not_positive: Signal<Out, Bit>,
    pub overflow: Signal<Out, Bit>,
    _regs: RecipRegs,
}

/// The registers of [`RecipUnit`] besides its outputs (the Verilog's names).
#[derive(Clone, Copy, Debug, Default)]
struct RecipRegs {
    rem: u128,
    d: u128,
    /// The dividend's bits still to shift in (n bits, MSB first).
    dvd: u128,
    /// Double steps left.
    cnt: u32,
    /// The load clock follows.
    load: bool,
    /// e >= n, and with it e - n >= W - 1 (an overflow whatever x).
    big: bool,
    big_ovf: bool,
}

impl<const W: usize> RecipUnit<W> {
    pub fn new() -> Result<Self, HwError> {
        super::check_serial_width(W as u32)?;
        Ok(RecipUnit {
            clock: Default::default(),
            start: Default::default(),
            x: Default::default(),
            e: Default::default(),
            busy: Default::default(),
            done: Default::default(),
            q: Default::default(),
            not_positive: Default::default(),
            overflow: Default::default(),
            _regs: Default::default(),
        })
    }

    /// Drive the inputs: `start` with `(x, e)`, or idle.
    pub fn set_inputs(&mut self, start: bool, x: i64, e: i32) {
        self.start.next = start;
        self.x.next = to_signed(x as i128);
        self.e.next = to_signed(e as i128);
    }

    pub fn serial_out(&self) -> SerialOut {
        SerialOut {
            busy: self.busy.val(),
            done: self.done.val(),
            value: from_signed(self.q.val()) as i64,
            domain: self.not_positive.val(),
            overflow: self.overflow.val(),
        }
    }
}

/// The `start` edge at the Verilog's widths: `(regs, not_positive)`. (The circuit decodes the
/// powers of two by comparing e with each constant: `rem`'s bit j is e == n + j, `dvd`'s bit
/// j is e == j.)
fn recip_start(w: u32, x: i128, e: i128) -> (RecipRegs, bool) {
    let n = w - 1;
    let np = x <= 0;
    let xu = (x as u128) & ((1u128 << (w - 1)) - 1);
    let small = (0..n as i128).contains(&e);
    let big = e >= n as i128;
    let k = (e - n as i128) as u32;
    let big_ovf = big && k >= w - 1;
    let regs = RecipRegs {
        rem: if big && !big_ovf { 1u128 << k } else { 0 },
        d: xu,
        dvd: if small { 1u128 << e } else { 0 },
        cnt: n / 2,
        load: true,
        big,
        big_ovf,
    };
    (regs, np)
}

/// One restoring step at the Verilog's widths: `rem2 = 2 rem + bit` (W bits) against d, as
/// the circuit computes it: `(rem2 >= d, rem2[W-2:0] - d mod 2^(W-1), rem2[W-2:0])`.
fn recip_step(w: u32, rem2: u128, d: u128) -> (bool, u128, u128) {
    let low = rem2 & ((1u128 << (w - 1)) - 1);
    (rem2 >= d, low.wrapping_sub(d) & ((1u128 << (w - 1)) - 1), low)
}

/// One clock's two restoring steps: `(rem, q)` from the remainder, the divisor, the next two
/// dividend bits `b1`, `b2` and the quotient so far (n bits). The second step runs from both
/// of the first's outcomes (its difference `ta` if its bit is 1, its remainder `rem2a` if 0),
/// and the first's bit chooses.
fn recip_double(w: u32, rem: u128, d: u128, b1: u128, b2: u128, q: u128) -> (u128, u128) {
    let n = w - 1;
    let (gea, ta, rem2a_low) = recip_step(w, (rem << 1) | b1, d);
    let (geb_1, tb_1, rb_1) = recip_step(w, (ta << 1) | b2, d);
    let (geb_0, tb_0, rb_0) = recip_step(w, (rem2a_low << 1) | b2, d);
    let (geb, rem) = if gea { (geb_1, if geb_1 { tb_1 } else { rb_1 }) } else { (geb_0, if geb_0 { tb_0 } else { rb_0 }) };
    (rem, ((q << 2) | (gea as u128) << 1 | geb as u128) & ((1u128 << n) - 1))
}

/// The load clock: the overflow compare and the first iteration of an odd count (its bit kept
/// only without an error; the iterations hold `q` at 0 after an error). Returns
/// `(overflow, q)`.
fn recip_load(w: u32, r: &mut RecipRegs, np: bool) -> (bool, u128) {
    let n = w - 1;
    let ovf = r.big && (r.big_ovf || r.d <= r.rem);
    let err = np || ovf;
    let mut q = 0;
    if n % 2 == 1 {
        let (ge, t, low) = recip_step(w, (r.rem << 1) | (r.dvd >> (n - 1)), r.d);
        r.rem = if ge { t } else { low };
        r.dvd = (r.dvd << 1) & ((1u128 << n) - 1);
        q = (ge && !err) as u128;
    }
    r.load = false;
    (!np && ovf, q)
}

impl<const W: usize> Logic for RecipUnit<W> {
    fn update(&mut self) {
        if !self.clock.pos_edge() {
            return;
        }
        let w = W as u32;
        let n = w - 1;
        let r = &mut self._regs;
        if self.busy.val() && r.load {
            let (ovf, q) = recip_load(w, r, self.not_positive.val());
            self.overflow.next = ovf;
            self.q.next = to_signed(q as i128);
        } else if self.busy.val() {
            let q = from_signed(self.q.val()) as u128;
            let (b1, b2) = ((r.dvd >> (n - 1)) & 1, (r.dvd >> (n - 2)) & 1);
            let (rem, q) = recip_double(w, r.rem, r.d, b1, b2, q);
            r.rem = rem;
            r.dvd = (r.dvd << 2) & ((1u128 << n) - 1);
            // On an error q stays 0 (the load clock does not clear the remainder).
            let err = self.not_positive.val() || self.overflow.val();
            self.q.next = to_signed(if err { 0 } else { q as i128 });
            r.cnt -= 1;
            if r.cnt == 0 {
                self.busy.next = false;
                self.done.next = true;
            }
        } else {
            self.done.next = false;
            if self.start.val() {
                let (regs, np) = recip_start(w, from_signed(self.x.val()), from_signed(self.e.val()));
                *r = regs;
                self.q.next = to_signed(0);
                self.not_positive.next = np;
                self.overflow.next = false;
                self.busy.next = true;
            }
        }
    }

    fn connect(&mut self) {
        self.busy.connect();
        self.done.connect();
        self.q.connect();
        self.not_positive.connect();
        self.overflow.connect();
    }

    fn hdl(&self) -> Verilog {
        Verilog::Custom(recip_verilog(W as u32))
    }
}

fn recip_verilog(w: u32) -> String {
    let n = w - 1;
    let cw = super::counter_bits(n / 2);
    let odd = n % 2 == 1;
    let hot_top = n + w - 2;
    let hot = (0..=hot_top)
        .rev()
        .map(|j| format!("e == {E_BITS}'sd{j}"))
        .collect::<Vec<_>>()
        .chunks(8)
        .map(|c| c.join(", "))
        .collect::<Vec<_>>()
        .join(",\n   ");
    // The load clock of an odd count runs the first iteration (step a) beside the compare.
    let load_step = if odd {
        format!(
            "
      rem <= ge_a ? t_a : rem2_a[{wm2}:0];
      dvd <= {{dvd[{nm2}:0], 1'b0}};
      q <= {{{{{n}{{1'b0}}}}, ge_a && !ld_err}};",
            wm2 = w - 2,
            nm2 = n - 2,
        )
    } else {
        String::new()
    };
    format!(
        "\
// qformat Q8 recip_restoring, W = {w}: a load clock{odd_note}, then two quotient bits per
// clock, n = {n} iterations in all (src/hw/recip.rs). Dividend 2^e; unsigned remainder of {w}
// bits. The start registers what depends on e alone (the remainder's power of two, or the
// dividend's bit in dvd); the load clock compares it with the divisor (the overflow check),
// so no clock has the exponent's arithmetic and the compare in series.
reg [{wm2}:0] rem;
reg [{wm2}:0] d;
reg [{nm1}:0] dvd;
reg [{cwm1}:0] cnt;
reg load;
reg big;
reg big_ovf;
initial begin
   rem = {wm1}'d0; d = {wm1}'d0; dvd = {n}'d0; cnt = {cw}'d0;
   load = 1'b0; big = 1'b0; big_ovf = 1'b0;
   busy = 1'b0; done = 1'b0; q = {w}'sd0; not_positive = 1'b0; overflow = 1'b0;
end
wire [{wm2}:0] xu = x[{wm2}:0];
wire e_small = !e[{em1}] && (e < {eb}'sd{n});
wire e_big = !e[{em1}] && !e_small;
// e - n >= {wm1}: an overflow whatever x.
wire e_kovf = e > {eb}'sd{hot_top};
// The powers of two, one-hot in e over 0..={hot_top}: 2^e for the dividend (e < {n}), 2^(e-{n}) for
// the remainder. Compares with constants, not shifters: e comes from the core's subtract, and
// with a shifter (and e - {n} before it) this was the coprocessor's critical path, 13.2 ns.
wire [{hot_top}:0] e_hot = {{{hot}}};
wire ld_np = x[{wm1}] || (x == {w}'sd0);
// The load clock: d = x, rem = 2^(e-n) (when e >= n).
wire ld_ovf = big && (big_ovf || (d <= rem));
{ld_err}// After an error (the flags registered) the iterations hold q at 0: the load clock's compare
// gates only the flag and the first bit, not the remainder (in front of its multiplexers the
// compare and the clear were the unit's longest path).
wire err = not_positive || overflow;
// Two restoring steps a clock: rem2 = 2 rem + [dividend bit] ({w} bits); the quotient bit is
// rem2 >= d, the new remainder rem2 - d or rem2 (below d < 2^{wm1}: exact at {wm1} bits).
// Step b runs from both outcomes of step a (t_a if its bit is 1, rem2_a if 0) beside it;
// step a's bit chooses.
wire [{wm1}:0] rem2_a = {{rem, dvd[{nm1}]}};
wire ge_a = rem2_a >= {{1'b0, d}};
wire [{wm2}:0] t_a = rem2_a[{wm2}:0] - d;
wire [{wm1}:0] rem2_b1 = {{t_a, dvd[{nm2}]}};
wire ge_b1 = rem2_b1 >= {{1'b0, d}};
wire [{wm2}:0] t_b1 = rem2_b1[{wm2}:0] - d;
wire [{wm1}:0] rem2_b0 = {{rem2_a[{wm2}:0], dvd[{nm2}]}};
wire ge_b0 = rem2_b0 >= {{1'b0, d}};
wire [{wm2}:0] t_b0 = rem2_b0[{wm2}:0] - d;
wire ge_b = ge_a ? ge_b1 : ge_b0;
wire [{wm2}:0] rem_b = ge_a ? (ge_b1 ? t_b1 : rem2_b1[{wm2}:0]) : (ge_b0 ? t_b0 : rem2_b0[{wm2}:0]);
always @(posedge clock) begin
   if (busy && load) begin
      load <= 1'b0;
      overflow <= !not_positive && ld_ovf;{load_step}
   end else if (busy) begin
      rem <= rem_b;
      dvd <= {{dvd[{nm3}:0], 2'b00}};
      q <= err ? {w}'sd0 : {{1'b0, q[{nm3}:0], ge_a, ge_b}};
      cnt <= cnt - {cw}'d1;
      if (cnt == {cw}'d1) begin
         busy <= 1'b0;
         done <= 1'b1;
      end
   end else begin
      done <= 1'b0;
      if (start) begin
         rem <= e_hot[{hot_top}:{n}];
         d <= xu;
         dvd <= e_hot[{nm1}:0];
         big <= e_big;
         big_ovf <= e_kovf;
         load <= 1'b1;
         q <= {w}'sd0;
         cnt <= {cw}'d{half};
         not_positive <= ld_np;
         overflow <= 1'b0;
         busy <= 1'b1;
      end
   end
end",
        ld_err = if odd { "// The load clock's first bit is kept only without an error.\nwire ld_err = not_positive || ld_ovf;\n" } else { "" },
        odd_note = if odd { " (with the first iteration: n is odd)" } else { "" },
        half = n / 2,
        wm1 = w - 1,
        wm2 = w - 2,
        nm1 = n - 1,
        nm2 = n - 2,
        nm3 = n - 3,
        cwm1 = cw - 1,
        hot_top = hot_top,
        hot = hot,
        em1 = E_BITS - 1,
        eb = E_BITS,
    )
}
