//! The serial square-root unit: qformat Q7 `sqrt_nonrestoring`, two root bits per clock.
//!
//! # Interface
//! Inputs `start`, `x` (W-bit word of format `x_fmt`), `e = 2 F_out - F_x` ([`sqrt_shift`],
//! a signed [`E_BITS`]-bit port; every pair of valid Q1 formats gives -254..=316). Outputs
//! `busy`, `done` (one-clock strobe), `root` (W bits, >= 0), `negative`, `overflow`.
//!
//! A `start` seen at a rising edge while not `busy` loads the unit: radicand
//! `N = floor(x 2^e)` (2n bits, n = W - 1 = [`qformat::sqrt_iterations`]), the flags
//! `negative = x < 0` and `overflow = N >= 4^n` (Q7's order: a negative x reports only
//! `negative`). The next edges run the non-restoring recurrence, **two iterations per clock**
//! (radix 4 as two radix-2 steps in series in one clock: the same recurrence as Q7, so the
//! same bits), with a signed remainder of n + 2 bits (the register keeps n + 1: every
//! remainder but the last fits, and of the last only the sign, the last root bit, is used).
//! An odd n (an even W, the deployed case) runs n + 1 iterations on the radicand with a
//! leading zero pair: that first half-step takes r = 0 to -1 and gives a root bit 0 (dropped:
//! the root register keeps n bits), and the step after it from r = -1 gives `4 (-1) + p + 3 =
//! p - 1`, what Q7's first step gives from r = 0, so every later remainder and bit is Q7's.
//! `done` and the result appear after the last double step, ceil(n / 2) edges after the start.
//! So **a result takes 1 + ceil(n / 2) = 1 + floor(W / 2) clocks from the `start` edge**
//! ([`sqrt_cycles`]: 14 at W = 26); `busy` is high for the ceil(n / 2) iteration clocks,
//! `start` is ignored while busy, and a new operation may start on the edge after `done`. The
//! two steps of a clock are two carry chains, the second computed for both signs of the
//! first's remainder (add and subtract) and chosen by that sign, so the second chain ripples
//! behind the first instead of after it. On an error the iterations hold `root` at 0 (the
//! radicand register takes x shifted as it comes: zeroing it put the overflow's reduction
//! and the clamp of e in series with the shift, once the coprocessor's critical path, 13.5 ns
//! on the ECP5-25F); `root` and the flags hold until the next start (`root` shows the partial
//! root, `final >> remaining`, while busy).

use qekf_core::qformat::{self, FormatError, QFormat};
use rust_hdl::prelude::*;

use super::bits::{from_signed, sext, to_signed};
use super::HwError;

/// Width of the signed `e` port of the square-root and reciprocal units.
pub const E_BITS: usize = 10;

/// The `e` input for `x_fmt -> out`: `2 F_out - F_x`.
pub const fn sqrt_shift(x_fmt: QFormat, out: QFormat) -> i32 {
    2 * out.frac_bits - x_fmt.frac_bits
}

/// Clocks from the `start` edge to `done`: the start edge, then `sqrt_iterations` = W - 1
/// iterations two per clock (an odd count padded with a leading zero pair): 1 + floor(W / 2).
pub const fn sqrt_cycles(word_bits: u32) -> u32 {
    1 + (word_bits - 1).div_ceil(2)
}

/// The sequencer's failure rule for a square root (issue #14 part 3: decided from the operand
/// right after its issue, so nothing after a failing pivot runs): the root of x (a W-bit word,
/// `e = 2 F_out - F_x` with F_out = 0, [`sqrt_shift`]) fails, a negative radicand or a zero root
/// without overflow (what [`crate::hw::ucode::RomExecutor`] and the fixed model stop at), iff
/// `x < T` for the T returned here, in 1..=2^(W-1) (2^(W-1): every word fails). Found by
/// bisection over qformat Q7 (the unit's function, bit for bit): passing (`root > 0` or an
/// overflow, which saturates) is monotone in x >= 0, since the radicand floor(x 2^e) is and the
/// overflow is a suffix (`tests/hw_sqrt_recip.rs` checks the rule against the function).
pub fn sqrt_fail_threshold(word_bits: u32, e: i32) -> u64 {
    let x_fmt = QFormat { word_bits, frac_bits: -e };
    let out = QFormat { word_bits, frac_bits: 0 };
    let pass = |x: i64| match qformat::sqrt_nonrestoring(x, x_fmt, out) {
        Ok(r) => r > 0,
        Err(FormatError::Overflow) => true,
        Err(_) => false,
    };
    let max = (1i64 << (word_bits - 1)) - 1;
    if !pass(max) {
        return 1 << (word_bits - 1);
    }
    // fail(lo), pass(hi): x = 0 always fails (a zero root or, for an overflowing e, ...: 0 never
    // overflows).
    debug_assert!(!pass(0));
    crate::hw::first_passing(0, max, pass) as u64
}

/// Iterations a serial unit runs per clock.
pub const BITS_PER_CLOCK: u32 = 2;

/// The unit's outputs after a clock.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct SerialOut {
    pub busy: bool,
    pub done: bool,
    /// `root` (square root) or `q` (reciprocal).
    pub value: i64,
    /// `negative` (square root) or `not_positive` (reciprocal).
    pub domain: bool,
    pub overflow: bool,
}

/// An operation handed to a bit-serial model: `(x, x_fmt, out)`.
pub type SerialStart = (i64, QFormat, QFormat);

/// Timing shared by the square-root and reciprocal models: the result of the reference
/// function is revealed as the hardware computes it, [`BITS_PER_CLOCK`] bits a clock after
/// the first busy clock.
#[derive(Clone, Debug)]
pub(crate) struct SerialTiming {
    pub word_bits: u32,
    /// Iterations in the first clock after the `start` edge (the square root's first double
    /// step: 1 for an odd count, its leading zero pair; the reciprocal's load clock: 1 for an
    /// odd count, else 0).
    pub first_bits: u32,
    /// The overflow flag appears after the first busy clock (the reciprocal's load clock),
    /// not at the `start` edge.
    pub late_overflow: bool,
    /// In the first busy clock.
    pub first: bool,
    pub remaining: u32,
    pub result: i64,
    /// The overflow flag until the load clock.
    pub pending_overflow: bool,
    pub out: SerialOut,
}

impl SerialTiming {
    pub fn new(word_bits: u32, first_bits: u32, late_overflow: bool) -> Self {
        SerialTiming {
            word_bits,
            first_bits,
            late_overflow,
            first: false,
            remaining: 0,
            result: 0,
            pending_overflow: false,
            out: SerialOut::default(),
        }
    }

    /// One edge; `reference` runs on an accepted start and returns `(result, domain, overflow)`.
    pub fn clock(&mut self, start: Option<SerialStart>, reference: impl FnOnce(SerialStart) -> (i64, bool, bool)) -> SerialOut {
        let n = self.word_bits - 1;
        if self.out.busy {
            let step = if self.first { self.first_bits } else { BITS_PER_CLOCK };
            assert!(step <= self.remaining, "the iterations do not end on a clock");
            self.remaining -= step;
            if self.first && self.late_overflow {
                self.out.overflow = self.pending_overflow;
            }
            self.first = false;
            self.out.busy = self.remaining != 0;
            self.out.done = self.remaining == 0;
        } else {
            self.out.done = false;
            if let Some(op) = start {
                assert!(op.1.word_bits == self.word_bits && op.2.word_bits == self.word_bits, "the unit's formats are {} bits wide", self.word_bits);
                assert!(op.1.contains(op.0 as i128), "x outside its format");
                let (result, domain, overflow) = reference(op);
                self.result = result;
                self.out.domain = domain;
                self.pending_overflow = overflow;
                self.out.overflow = overflow && !self.late_overflow;
                self.remaining = n;
                self.first = true;
                self.out.busy = true;
            }
        }
        self.out.value = if self.out.busy || self.out.done { self.result >> self.remaining } else { self.out.value };
        self.out
    }
}

/// Cycle-accurate reference of [`SqrtUnit`]: `qformat::sqrt_nonrestoring` with the unit's timing.
#[derive(Clone, Debug)]
pub struct SqrtModel(SerialTiming);

impl SqrtModel {
    pub fn new(word_bits: u32) -> SqrtModel {
        // An odd count's first double step is its leading zero pair and one iteration.
        let n = word_bits - 1;
        SqrtModel(SerialTiming::new(word_bits, if n % 2 == 1 { 1 } else { 2 }, false))
    }

    /// One rising edge with `start` asserted (`Some`) or not.
    pub fn clock(&mut self, start: Option<SerialStart>) -> SerialOut {
        self.0.clock(start, |(x, x_fmt, out)| match qformat::sqrt_nonrestoring(x, x_fmt, out) {
            Ok(r) => (r, false, false),
            Err(FormatError::Negative) => (0, true, false),
            Err(FormatError::Overflow) => (0, false, true),
            Err(e) => unreachable!("sqrt of an in-range word: {e}"),
        })
    }
}

/// The square-root circuit for W-bit words (see the module doc).
#[derive(LogicBlock)]
pub struct SqrtUnit<const W: usize> {
    pub clock: Signal<In, Clock>,
    pub start: Signal<In, Bit>,
    pub x: Signal<In, Signed<W>>,
    pub e: Signal<In, Signed<E_BITS>>,
    pub busy: Signal<Out, Bit>,
    pub done: Signal<Out, Bit>,
    pub root: Signal<Out, Signed<W>>,
    pub negative: Signal<Out, Bit>,
    pub overflow: Signal<Out, Bit>,
    _regs: SqrtRegs,
}

/// The registers of [`SqrtUnit`] besides its outputs (the Verilog's names).
#[derive(Clone, Copy, Debug, Default)]
struct SqrtRegs {
    rad: u128,
    r: i128,
    q: u128,
    cnt: u32,
}

impl<const W: usize> SqrtUnit<W> {
    pub fn new() -> Result<Self, HwError> {
        super::check_serial_width(W as u32)?;
        Ok(SqrtUnit {
            clock: Default::default(),
            start: Default::default(),
            x: Default::default(),
            e: Default::default(),
            busy: Default::default(),
            done: Default::default(),
            root: Default::default(),
            negative: Default::default(),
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
            value: from_signed(self.root.val()) as i64,
            domain: self.negative.val(),
            overflow: self.overflow.val(),
        }
    }
}

/// Load step at the Verilog's widths: `(radicand, negative, overflow)`.
///
/// The shifts take e's low bits unclamped (the clamp was on the unit's start path, the
/// coprocessor's critical one): a left shift beyond 2n is caught by `e > 2n` beside it (an
/// overflow unless x's magnitude bits are 0, when every shift gives 0), a right shift of
/// `-e = !e + 1` is `x >> 1 >> !e` with !e's low bits, and one beyond their range gives 0
/// by a compare beside it. On an error (`negative` or `overflow`) the radicand is left as it
/// comes: the iterations mask the root to 0 instead (so no clock has the overflow's
/// reduction in series with the radicand's multiplexer).
fn sqrt_load(w: u32, x: i128, e: i128) -> (u128, bool, bool) {
    let n = w - 1;
    let n2 = 2 * n;
    let xw = n2 + w - 1; // width of x << e before the overflow check
    let lb = super::counter_bits(n2);
    let rb = super::counter_bits(w - 1);
    let neg = x < 0;
    let xu = (x as u128) & ((1u128 << (w - 1)) - 1);
    let (rad, ovf) = if e >= 0 {
        let el = (e as u32) & ((1 << lb) - 1);
        let wide = (xu << el) & ((1u128 << xw) - 1); // < 2^(w - 1 + 2^lb) <= 2^94 before the mask
        let big = e > n2 as i128;
        (wide & ((1u128 << n2) - 1), (big && xu != 0) || wide >> n2 != 0)
    } else {
        let rbig = e < -(1i128 << rb);
        let er = (!e as u32) & ((1 << rb) - 1);
        (if rbig { 0 } else { (xu >> 1) >> er }, false)
    };
    (rad, neg, !neg && ovf)
}

/// Iterations the square root runs for W-bit words: n = W - 1, padded to an even count with
/// a leading zero pair.
const fn sqrt_padded(w: u32) -> u32 {
    let n = w - 1;
    n + n % 2
}

/// One clock's two non-restoring steps at the Verilog's widths: `(r, q)` from the register
/// `r` (n + 1 bits), the root `q` (n bits) and the next two radicand pairs. Each step is
/// computed for both signs (add and subtract) and chosen by the sign: the first by the
/// registered one, the second by the first's remainder `ra`. `ra` fits n + 1 bits (it is
/// never the last remainder), so its bits n and n + 1 are both its sign: the select reads
/// bit n (a carry stage sooner), the root bit bit n + 1.
fn sqrt_double(n: u32, r: i128, q: u128, pa: u128, pb: u128) -> (i128, u128) {
    let q = q as i128;
    let r4a = sext((r << 2) | pa as i128, n + 2);
    let ra = if r < 0 { sext(r4a + (4 * q + 3), n + 2) } else { sext(r4a - (4 * q + 1), n + 2) };
    let ra_sel = (ra >> n) & 1 == 1;
    let qa = ra >= 0;
    let r4b = sext((ra << 2) | pb as i128, n + 2);
    // ra < 0: q' = 2q, add 4q' + 3; ra >= 0: q' = 2q + 1, subtract 4q' + 1.
    let rb = if ra_sel { sext(r4b + (8 * q + 3), n + 2) } else { sext(r4b - (8 * q + 5), n + 2) };
    let qb = rb >= 0;
    (rb, ((q as u128) << 2) | (qa as u128) << 1 | qb as u128)
}

impl<const W: usize> Logic for SqrtUnit<W> {
    fn update(&mut self) {
        if !self.clock.pos_edge() {
            return;
        }
        let w = W as u32;
        let n = w - 1;
        let m = sqrt_padded(w);
        let r = &mut self._regs;
        if self.busy.val() {
            let pa = (r.rad >> (2 * m - 2)) & 3;
            let pb = (r.rad >> (2 * m - 4)) & 3;
            r.rad = (r.rad << 4) & ((1u128 << (2 * m)) - 1);
            let (rn, q) = sqrt_double(n, r.r, r.q, pa, pb);
            r.r = sext(rn, n + 1);
            // On an error the root stays 0 (the radicand is not cleared at the start).
            r.q = if self.negative.val() || self.overflow.val() { 0 } else { q & ((1u128 << n) - 1) };
            r.cnt -= 1;
            self.root.next = to_signed(r.q as i128);
            if r.cnt == 0 {
                self.busy.next = false;
                self.done.next = true;
            }
        } else {
            self.done.next = false;
            if self.start.val() {
                let (rad, neg, ovf) = sqrt_load(w, from_signed(self.x.val()), from_signed(self.e.val()));
                *r = SqrtRegs { rad, r: 0, q: 0, cnt: m / 2 };
                self.root.next = to_signed(0);
                self.negative.next = neg;
                self.overflow.next = ovf;
                self.busy.next = true;
            }
        }
    }

    fn connect(&mut self) {
        self.busy.connect();
        self.done.connect();
        self.root.connect();
        self.negative.connect();
        self.overflow.connect();
    }

    fn hdl(&self) -> Verilog {
        Verilog::Custom(sqrt_verilog(W as u32))
    }
}

fn sqrt_verilog(w: u32) -> String {
    let n = w - 1;
    let n2 = 2 * n;
    let m = sqrt_padded(w);
    let m2 = 2 * m;
    let xw = n2 + w - 1; // width of x << e before the overflow check
    let cw = super::counter_bits(m / 2);
    let pad = if m > n {
        "An odd n runs n + 1 iterations: the radicand register has a leading zero pair, whose\n\
         // half-step takes r from 0 to -1 with a root bit 0 (shifted out of the n-bit root); the\n\
         // step after it gives 4(-1) + p + 3 = p - 1, Q7's first remainder."
            .to_string()
    } else {
        "An even n runs as it is.".to_string()
    };
    let ld_rad_ext = if m > n { "{2'b00, ld_rad}".to_string() } else { "ld_rad".to_string() };
    format!(
        "\
// qformat Q7 sqrt_nonrestoring, W = {w}: n = {n} iterations, two root bits per clock
// (src/hw/sqrt.rs). Radicand N = floor(x 2^e), {n2} bits; overflow iff N >= 4^{n}.
// {pad}
// Custom text (RustHDL's hdl_gen has no variable shifts of these widths); update() mirrors it.
reg [{m2m1}:0] rad;
reg [{n}:0] r;
reg [{cwm1}:0] cnt;
initial begin
   rad = {m2}'d0; r = {np1}'d0; cnt = {cw}'d0;
   busy = 1'b0; done = 1'b0; root = {w}'sd0; negative = 1'b0; overflow = 1'b0;
end
wire [{wm2}:0] xu = x[{wm2}:0];
// Shift amounts unclamped (a clamp of e was on the coprocessor's critical path, 13.5 ns on
// the ECP5-25F): a left shift by e's low bits, a left shift beyond {n2} caught by e_big beside
// it (an overflow unless xu = 0, when every shift gives 0); a right shift by -e = !e + 1 as
// xu >> 1 >> !e's low bits, one beyond their range (e_rbig) giving 0.
wire [{lbm1}:0] e_left = e[{lbm1}:0];
wire [{rbm1}:0] e_rnot = ~e[{rbm1}:0];
wire e_big = !e[{em1}] && (e > {eb}'sd{n2});
wire e_rbig = e[{em1}] && !(&e[{em2}:{rb}]);
wire [{xwm1}:0] x_wide = {{{{{n2}{{1'b0}}}}, xu}} << e_left;
wire [{wm2}:0] x_right = {{1'b0, xu[{wm2}:1]}} >> e_rnot;
wire ld_ovf = !e[{em1}] && ((e_big && (xu != {wm1}'d0)) || (x_wide[{xwm1}:{n2}] != {xw_hi}'d0));
wire [{n2m1}:0] ld_rad = e[{em1}] ? (e_rbig ? {n2}'d0 : {{{{{n2_w}{{1'b0}}}}, x_right}}) : x_wide[{n2m1}:0];
// On an error (negative, overflow) the radicand is loaded as it comes and the iterations keep
// the root at 0 instead, so neither the overflow's reduction nor the sign gates the radicand.
wire err = negative || overflow;
// Two non-restoring steps a clock: r = 4r + pair -/+ (4q + 1 / 4q + 3) at {np2} bits, each
// computed both ways and chosen by the sign (the first by r's, registered; the second by the
// first's), so the second pair of carry chains ripples behind the first. The first remainder
// ra is never the last: it fits {np1} bits, so ra[{n}] = ra[{np1}] is its sign (the select
// reads bit {n}, a carry stage sooner). Before the last step q < 2^({n}-1), so |r| <= 2q + 1
// fits the {np1}-bit register; the last remainder is only needed for its sign (the last bit).
wire [{np1}:0] r4a = {{r[{nm1}:0], rad[{m2m1}:{m2m2}]}};
wire [{np1}:0] ra_add = r4a + {{root[{nm1}:0], 2'b11}};
wire [{np1}:0] ra_sub = r4a - {{root[{nm1}:0], 2'b01}};
wire [{np1}:0] ra = r[{n}] ? ra_add : ra_sub;
wire [{np1}:0] r4b = {{ra[{nm1}:0], rad[{m2m3}:{m2m4}]}};
wire [{np1}:0] rb_add = r4b + {{root[{nm2}:0], 3'b011}};
wire [{np1}:0] rb_sub = r4b - {{root[{nm2}:0], 3'b101}};
wire [{np1}:0] rb = ra[{n}] ? rb_add : rb_sub;
always @(posedge clock) begin
   if (busy) begin
      rad <= {{rad[{m2m5}:0], 4'b0000}};
      r <= rb[{n}:0];
      root <= err ? {w}'sd0 : {{1'b0, root[{nm3}:0], !ra[{np1}], !rb[{np1}]}};
      cnt <= cnt - {cw}'d1;
      if (cnt == {cw}'d1) begin
         busy <= 1'b0;
         done <= 1'b1;
      end
   end else begin
      done <= 1'b0;
      if (start) begin
         rad <= {ld_rad_ext};
         r <= {np1}'d0;
         root <= {w}'sd0;
         cnt <= {cw}'d{half};
         negative <= x[{wm1}];
         overflow <= !x[{wm1}] && ld_ovf;
         busy <= 1'b1;
      end
   end
end",
        m2m1 = m2 - 1,
        m2m2 = m2 - 2,
        m2m3 = m2 - 3,
        m2m4 = m2 - 4,
        m2m5 = m2 - 5,
        half = m / 2,
        n2m1 = n2 - 1,
        np2 = n + 2,
        np1 = n + 1,
        nm1 = n - 1,
        nm2 = n - 2,
        nm3 = n - 3,
        cwm1 = cw - 1,
        wm1 = w - 1,
        wm2 = w - 2,
        em1 = E_BITS - 1,
        eb = E_BITS,
        xwm1 = xw - 1,
        xw_hi = xw - n2,
        n2_w = n2 - (w - 1),
        em2 = E_BITS - 2,
        lbm1 = super::counter_bits(n2) - 1,
        rb = super::counter_bits(w - 1),
        rbm1 = super::counter_bits(w - 1) - 1,
    )
}
