//! The bit-serial reciprocal unit: qformat Q8 `recip_restoring`, one quotient bit per clock.
//!
//! # Interface
//! Inputs `start`, `x` (W-bit word of format `x_fmt`), `e = F_x + F_out` ([`recip_shift`],
//! a signed [`E_BITS`]-bit port; valid formats give -128..=252). Outputs `busy`, `done`
//! (one-clock strobe), `q` (W bits, >= 0), `not_positive`, `overflow`.
//!
//! A `start` seen at a rising edge while not `busy` loads the unit in two clocks. The `start`
//! edge registers the divisor `d = x`, `not_positive = x <= 0` and, for the dividend `2^e`
//! with n = W - 1 ([`qformat::recip_iterations`]) quotient bits, what depends on e alone:
//! e < 0 gives q = 0 (no flag); 0 <= e < n shifts the dividend bit in at iteration e; e >= n
//! starts the W-bit unsigned remainder at `2^(e-n)`. The next edge (the *load* clock) makes
//! the one compare of x with e: `overflow` iff e >= n and `2^e >= d 2^n`, i.e.
//! `d <= 2^(e-n)` (Q8's order: a non-positive x reports only `not_positive`), and on an
//! error clears the remainder and sets the divisor to 1. (In one clock, the exponent, `e - n`,
//! the power of two and this compare were the coprocessor's critical path: 16.1 ns on the
//! ECP5-25F.) The next n edges run restoring division, one quotient bit each (the remainder
//! stays below d, so W - 1 register bits hold it); `done` and the result appear after the
//! n-th. So **a result takes n + 2 = W + 1 clocks from the `start` edge** ([`recip_cycles`]);
//! `busy` is high for the load clock and the n iteration clocks, `start` is ignored while
//! busy; `overflow` is valid from the load clock on. On an error the remainder is 0, the
//! divisor 1 and no bit is shifted in, so `q` ends 0; `q` and the flags hold until the next
//! start (`q` is 0 in the load clock, then shows the partial quotient, `final >> remaining`,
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

/// Clocks from the `start` edge to `done`: the load clock + `recip_iterations` + 1 = W + 1.
pub const fn recip_cycles(word_bits: u32) -> u32 {
    word_bits + RECIP_LOAD_CLOCKS
}

/// The reciprocal's load clock between its `start` edge and its first iteration.
pub const RECIP_LOAD_CLOCKS: u32 = 1;

/// Cycle-accurate reference of [`RecipUnit`]: `qformat::recip_restoring` with the unit's timing.
#[derive(Clone, Debug)]
pub struct RecipModel(SerialTiming);

impl RecipModel {
    pub fn new(word_bits: u32) -> RecipModel {
        RecipModel(SerialTiming::new(word_bits, RECIP_LOAD_CLOCKS))
    }

    /// One rising edge with `start` asserted (`Some`) or not.
    pub fn clock(&mut self, start: Option<SerialStart>) -> SerialOut {
        self.0.clock(start, |(x, x_fmt, out)| {
            match qformat::recip_restoring(x, x_fmt, out) {
                Ok(q) => (q, false, false),
                Err(FormatError::NotPositive) => (0, true, false),
                Err(FormatError::Overflow) => (0, false, true),
                Err(e) => unreachable!("recip of an in-range word: {e}"),
            }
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
    /// The `cnt` value at which the dividend bit is shifted in (0: never).
    inj_at: u32,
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

/// The `start` edge at the Verilog's widths: `(regs, not_positive)`.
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
        inj_at: if small { e as u32 + 1 } else { 0 },
        cnt: n,
        load: true,
        big,
        big_ovf,
    };
    (regs, np)
}

/// The load clock: the overflow compare, and on an error the registers that make `q` 0.
/// Returns `overflow`.
fn recip_load(r: &mut RecipRegs, np: bool) -> bool {
    let ovf = r.big && (r.big_ovf || r.d <= r.rem);
    if np || ovf {
        r.rem = 0;
        r.d = 1;
        r.inj_at = 0;
    }
    r.load = false;
    !np && ovf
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
            self.overflow.next = recip_load(r, self.not_positive.val());
        } else if self.busy.val() {
            let rem2 = (r.rem << 1) | (r.cnt == r.inj_at) as u128;
            let ge = rem2 >= r.d;
            r.rem = (if ge { rem2.wrapping_sub(r.d) } else { rem2 }) & ((1u128 << (w - 1)) - 1);
            let q = from_signed(self.q.val()) as u128;
            self.q.next = to_signed((((q << 1) | ge as u128) & ((1u128 << n) - 1)) as i128);
            r.cnt -= 1;
            if r.cnt == 0 {
                self.busy.next = false;
                self.done.next = true;
            }
        } else {
            self.done.next = false;
            if self.start.val() {
                let (regs, np) =
                    recip_start(w, from_signed(self.x.val()), from_signed(self.e.val()));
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
    let cw = super::counter_bits(n);
    format!(
        "\
// qformat Q8 recip_restoring, W = {w}: a load clock, then n = {n} iterations, one quotient
// bit per clock (src/hw/recip.rs). Dividend 2^e; unsigned remainder of {w} bits. The start
// registers what depends on e alone (the remainder's power of two); the load clock compares
// it with the divisor (the overflow check), so no clock has the exponent's arithmetic and
// the compare in series.
reg [{wm2}:0] rem;
reg [{wm2}:0] d;
reg [{cwm1}:0] inj_at;
reg [{cwm1}:0] cnt;
reg load;
reg big;
reg big_ovf;
initial begin
   rem = {wm1}'d0; d = {wm1}'d0; inj_at = {cw}'d0; cnt = {cw}'d0;
   load = 1'b0; big = 1'b0; big_ovf = 1'b0;
   busy = 1'b0; done = 1'b0; q = {w}'sd0; not_positive = 1'b0; overflow = 1'b0;
end
wire [{wm2}:0] xu = x[{wm2}:0];
wire e_small = !e[{em1}] && (e < {eb}'sd{n});
wire e_big = !e[{em1}] && !e_small;
wire [{em1}:0] e_k = e - {eb}'sd{n};
wire e_kovf = e_k >= {eb}'d{wm1};
wire [{wm2}:0] pow = {wm1}'d1 << e_k;
wire ld_np = x[{wm1}] || (x == {w}'sd0);
// The load clock: d = x, rem = 2^(e-n) (when e >= n).
wire ld_ovf = big && (big_ovf || (d <= rem));
wire ld_err = not_positive || ld_ovf;
// One restoring step: rem2 = 2 rem + [dividend bit] ({w} bits); the quotient bit is rem2 >= d.
// rem < d < 2^{wm1}, so the new remainder is exact at {wm1} bits.
wire [{wm1}:0] rem2 = {{rem, cnt == inj_at}};
wire ge = rem2 >= {{1'b0, d}};
always @(posedge clock) begin
   if (busy && load) begin
      load <= 1'b0;
      overflow <= !not_positive && ld_ovf;
      if (ld_err) begin
         rem <= {wm1}'d0;
         d <= {wm1}'d1;
         inj_at <= {cw}'d0;
      end
   end else if (busy) begin
      rem <= ge ? rem2[{wm2}:0] - d : rem2[{wm2}:0];
      q <= {{1'b0, q[{nm2}:0], ge}};
      cnt <= cnt - {cw}'d1;
      if (cnt == {cw}'d1) begin
         busy <= 1'b0;
         done <= 1'b1;
      end
   end else begin
      done <= 1'b0;
      if (start) begin
         rem <= e_big ? pow : {wm1}'d0;
         d <= xu;
         inj_at <= e_small ? e[{cwm1}:0] + {cw}'d1 : {cw}'d0;
         big <= e_big;
         big_ovf <= e_big && e_kovf;
         load <= 1'b1;
         q <= {w}'sd0;
         cnt <= {cw}'d{n};
         not_positive <= ld_np;
         overflow <= 1'b0;
         busy <= 1'b1;
      end
   end
end",
        wm1 = w - 1,
        wm2 = w - 2,
        nm2 = n - 2,
        cwm1 = cw - 1,
        em1 = E_BITS - 1,
        eb = E_BITS,
    )
}
