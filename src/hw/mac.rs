//! The MAC lane: one dot product `round_out(addend +/- sum a_i b_i)` per command stream, as
//! qformat Q2 (exact products), Q3 (wrapping accumulator of explicit width with a sticky
//! overflow flag) and Q4/Q5 (one requantize: right shift, Truncate or Nearest, Saturate).
//!
//! # Interface (one term per clock)
//! Each clock the lane takes a command `cmd` with operands `a`, `b` (W-bit two's complement),
//! a term left shift `shift` (0..=63, [`MAX_SHIFT`]) and the write-back fields `last`,
//! `rshift` (0..=127, [`MAX_RSHIFT`]) and `nearest`:
//!
//! | cmd | code | accumulator |
//! | --- | --- | --- |
//! | `Nop` | 0 (and 7) | unchanged |
//! | `Clear` | 1 | value 0, flag cleared |
//! | `Load` | 2 | `load(a << shift)`: the addend (b is ignored; the lane feeds b = 1) |
//! | `Mac` | 3 | `add((a * b) << shift)` |
//! | `Msub` | 4 | `add(-((a * b) << shift))` |
//! | `Mul` | 5 | `load((a * b) << shift)`: first term of a dot without addend (saves the clear) |
//! | `Nmul` | 6 | `load(-((a * b) << shift))`: the first command of a subtracted dot whose addend is folded into a term chunk (issue #14 part 3) |
//!
//! `load` is qformat's `clear(); add(v)`. The accumulator has A bits (runtime `acc_bits`,
//! W <= A <= 125); sums wrap modulo 2^A and the sticky flag is set exactly when the exact sum
//! leaves the A-bit range (Q3), also when the shifted term alone does not fit.
//!
//! A command with `last = 1` writes the dot back after its own accumulation: the accumulator
//! value v is requantized as qformat Q4 with `from_frac - to.frac_bits = rshift` (floor
//! `v >>> s`, or round half away from zero, `nearest`), saturated to W bits; outputs `y`,
//! `sat` (the requantize flag) and `acc_ovf` (the sticky accumulator flag; Q5's flag is
//! `sat | acc_ovf`) and a one-clock `valid` strobe. Between write-backs `y`, `sat` and
//! `acc_ovf` hold. Right shifts s < 0 (to a finer format than the accumulator) are not a port
//! value: [`LaneShifts`] raises the accumulator's binary point instead, which is exact unless
//! the A-bit accumulator then overflows (flagged).
//!
//! **L lanes.** A lane built for L lanes ([`MacLane`]'s `L`, [`MulSum`]) takes L operand pairs
//! per command (`a`, `b` packed, [`MacIn::more`] in the model) and accumulates the exact sum of
//! their products: `Mac` adds `(sum a_j b_j) << shift`, so the A-bit range is checked once per
//! command (at L = 1 once per term, as above). `Load` takes pair 0's `a` alone.
//!
//! # Pipeline and latency
//! Eight register stages, so that no stage holds more than one wide operation (ECP5-25F,
//! W = 26, the lane alone: 84 MHz, against 41 MHz with the four stages it had before); a
//! command presented before rising edge n is
//! 1. edge n: captured in the operand registers (`mul.a_r`, `mul.b_r`, `accum.c1_*`),
//! 2. edge n+1: the partial products (W <= 18: one 18 x 18 product per pair; wider: four,
//!    [`MUL_SPLIT_BITS`]), each a DSP block with its output register,
//! 3. edge n+2: each pair's product (the partials added),
//! 4. edge n+3: the product sum `mul.p` (L > 1: the adder of the L products; L = 1 a register),
//! 5. edge n+4: the shifted term `accum.v = p << shift` and whether it fits,
//! 6. edge n+5: the accumulator register (`accum.acc`, `accum.ovf`),
//! 7. edge n+6: the write-back's rounding add (`accum.t = acc + bias`; the shift and both
//!    biases were registered from the control in stages 5 and 6),
//! 8. edge n+7: the write-back registers (`y = sat(t >>> s)`, `sat`, `acc_ovf`, `valid`).
//!
//! So a `last` command's result is visible after its 8th rising edge ([`MAC_LATENCY`] = 8)
//! and back-to-back dots need no bubble: the write-back of one dot reads the accumulator on
//! the same edge the next dot's first command replaces it. A dot of k commands (addend load
//! or `Mul`, then terms) occupies the lane for k clocks.
//!
//! # Files
//! [`MacModel`] is the cycle-accurate reference built on `qekf_core::qformat`; [`MacLane`]
//! is the RustHDL circuit ([`MulSum`] and [`MacAccum`], both with a `Verilog::Custom` body
//! whose Rust `update()` mirrors the Verilog bit for bit at the same widths).

use qekf_core::datapath::DotShape;
use qekf_core::qformat::{self, Accumulator, Overflow, QFormat, Rounding};
use rust_hdl::prelude::*;

use super::bits::{field, fits, from_bits, from_signed, pack, sext, to_signed};
use super::HwError;

/// Width of the `cmd` port.
pub const CMD_BITS: usize = 3;
/// Width of the term left-shift port `shift`.
pub const SHIFT_BITS: usize = 6;
/// Largest term left shift.
pub const MAX_SHIFT: u32 = (1 << SHIFT_BITS) - 1;
/// Width of the write-back right-shift port `rshift`.
pub const RSHIFT_BITS: usize = 7;
/// Largest write-back right shift.
pub const MAX_RSHIFT: u32 = (1 << RSHIFT_BITS) - 1;
/// Rising edges from a command to its write-back outputs.
pub const MAC_LATENCY: usize = 8;
/// Largest accumulator width (the requantizer works at A + 2 <= 127 bits).
pub const MAX_ACC_BITS: u32 = 125;
/// Word widths the lane supports (2W + MAX_SHIFT must fit the 127-bit model).
pub const MIN_WORD_BITS: u32 = 8;
pub const MAX_WORD_BITS: u32 = 32;

/// A lane command (the `cmd` port code is the discriminant).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum MacCmd {
    #[default]
    Nop = 0,
    Clear = 1,
    Load = 2,
    Mac = 3,
    Msub = 4,
    Mul = 5,
    Nmul = 6,
}

impl MacCmd {
    pub const ALL: [MacCmd; 7] = [MacCmd::Nop, MacCmd::Clear, MacCmd::Load, MacCmd::Mac, MacCmd::Msub, MacCmd::Mul, MacCmd::Nmul];

    /// The `cmd` port code.
    pub const fn code(self) -> u8 {
        self as u8
    }

    /// The command a port code means (7 is `Nop`).
    pub const fn from_code(code: u8) -> MacCmd {
        match code & 7 {
            1 => MacCmd::Clear,
            2 => MacCmd::Load,
            3 => MacCmd::Mac,
            4 => MacCmd::Msub,
            5 => MacCmd::Mul,
            6 => MacCmd::Nmul,
            _ => MacCmd::Nop,
        }
    }
}

/// Most MAC lanes a lane circuit is built with (L terms of one dot per clock).
pub const MAX_LANES: usize = 8;

/// One clock of lane input.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MacIn {
    pub cmd: MacCmd,
    pub a: i64,
    pub b: i64,
    /// The other terms of this command in an L-lane build (pairs 1..L; zero pairs are (0, 0)):
    /// the command adds `a * b + sum a_j * b_j`. Ignored by `Load` (the addend alone).
    pub more: [(i64, i64); MAX_LANES - 1],
    /// Term left shift, 0..=[`MAX_SHIFT`].
    pub shift: u32,
    /// Write the dot back after this command.
    pub last: bool,
    /// Write-back right shift s, 0..=[`MAX_RSHIFT`] (read with `last`).
    pub rshift: u32,
    /// Write-back rounding (read with `last`).
    pub rounding: Rounding,
}

impl Default for MacIn {
    fn default() -> Self {
        MacIn { cmd: MacCmd::Nop, a: 0, b: 0, more: [(0, 0); MAX_LANES - 1], shift: 0, last: false, rshift: 0, rounding: Rounding::Truncate }
    }
}

impl MacIn {
    pub fn op(cmd: MacCmd, a: i64, b: i64, shift: u32) -> MacIn {
        MacIn { cmd, a, b, shift, ..MacIn::default() }
    }

    /// The exact sum of the command's products (`a` alone for a `Load`: b is fed 1 and the
    /// other pairs 0).
    pub fn product_sum(&self) -> i128 {
        if self.cmd == MacCmd::Load {
            return self.a as i128;
        }
        let more: i128 = self.more.iter().map(|&(a, b)| qformat::mul_exact(a, b)).sum();
        qformat::mul_exact(self.a, self.b) + more
    }
}

/// The lane's registered outputs after a clock.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct MacOut {
    /// A write-back happened on this edge.
    pub valid: bool,
    /// The last written-back word.
    pub y: i64,
    /// Its requantize (saturation) flag.
    pub sat: bool,
    /// The sticky accumulator overflow flag at its write-back.
    pub acc_ovf: bool,
}

/// Lane geometry: word width W and accumulator width A.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct MacGeometry {
    pub word_bits: u32,
    pub acc_bits: u32,
}

impl MacGeometry {
    pub fn new(word_bits: u32, acc_bits: u32) -> Result<MacGeometry, HwError> {
        if !(MIN_WORD_BITS..=MAX_WORD_BITS).contains(&word_bits) {
            return Err(HwError::WordBits { word_bits, supported: super::WordSet::Range(MIN_WORD_BITS, MAX_WORD_BITS) });
        }
        if !(word_bits..=MAX_ACC_BITS).contains(&acc_bits) {
            return Err(HwError::AccBits { word_bits, acc_bits });
        }
        Ok(MacGeometry { word_bits, acc_bits })
    }

    /// The word format at binary point 0 (the lane works on raw integers).
    pub fn word(&self) -> QFormat {
        QFormat { word_bits: self.word_bits, frac_bits: 0 }
    }

    fn check(&self, x: &MacIn) {
        let w = self.word();
        assert!(
            w.contains(x.a as i128) && w.contains(x.b as i128) && x.more.iter().all(|&(a, b)| w.contains(a as i128) && w.contains(b as i128)),
            "operand outside {} bits: {x:?}",
            self.word_bits
        );
        assert!(x.shift <= MAX_SHIFT && x.rshift <= MAX_RSHIFT, "shift out of range: {x:?}");
    }
}

/// The cycle-accurate reference of [`MacLane`], on `qekf_core::qformat`.
#[derive(Clone, Debug)]
pub struct MacModel {
    geometry: MacGeometry,
    /// Commands in stages 1 (operand regs), 2 (partial products), 3 (pair products), 4
    /// (product sum), 5 (shifted term).
    stages: [MacIn; 5],
    acc: Accumulator,
    /// Write-backs requantized at the accumulation (stage 4) and one edge later (stage 5):
    /// `(y, sat, acc_ovf)`.
    wb: [Option<(i64, bool, bool)>; 2],
    out: MacOut,
}

impl MacModel {
    pub fn new(geometry: MacGeometry) -> MacModel {
        MacModel { geometry, stages: [MacIn::default(); 5], acc: Accumulator::new(geometry.acc_bits, 0), wb: [None; 2], out: MacOut::default() }
    }

    pub fn geometry(&self) -> MacGeometry {
        self.geometry
    }

    /// The accumulator (value and sticky flag) as of the last edge.
    pub fn accumulator(&self) -> &Accumulator {
        &self.acc
    }

    /// One rising edge with `inp` at the inputs; returns the outputs after it.
    pub fn clock(&mut self, inp: MacIn) -> MacOut {
        self.geometry.check(&inp);
        // Stage 8: the write-back requantized two edges ago reaches the outputs.
        self.out.valid = self.wb[1].is_some();
        if let Some((y, sat, acc_ovf)) = self.wb[1] {
            self.out.y = y;
            self.out.sat = sat;
            self.out.acc_ovf = acc_ovf;
        }
        self.wb[1] = self.wb[0];
        // Stage 6: accumulate the command in stage 5; a dot's last command requantizes.
        let t = self.stages[4];
        let v = t.product_sum() << t.shift;
        match t.cmd {
            MacCmd::Nop => {}
            MacCmd::Clear => self.acc.clear(),
            MacCmd::Load | MacCmd::Mul => self.acc.load(v),
            MacCmd::Nmul => self.acc.load(-v),
            MacCmd::Mac => self.acc.add(v),
            MacCmd::Msub => self.acc.add(-v),
        }
        self.wb[0] = t.last.then(|| {
            let (y, sat) = qformat::requantize(self.acc.value(), t.rshift as i32, self.geometry.word(), t.rounding, Overflow::Saturate);
            (y, sat, self.acc.overflowed())
        });
        self.stages.rotate_right(1);
        self.stages[0] = inp;
        self.out
    }
}

/// The lane's port values for one dot product of shape `shape` (`qekf_core::datapath`'s
/// microcode shifts): term shift, addend shift and write-back shift s. When the output is
/// finer than the accumulator (`acc_frac < F_out`, qformat Q4's exact left shift) the lane
/// raises the accumulator's binary point to F_out instead (terms and addend shifted left by
/// the difference, s = 0): the same result unless the A-bit accumulator then overflows, which
/// it reports.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LaneShifts {
    pub product_shift: u32,
    pub addend_shift: u32,
    pub rshift: u32,
}

impl LaneShifts {
    pub fn new(shape: &DotShape) -> Result<LaneShifts, HwError> {
        let s = shape.acc_frac as i64 - shape.out.frac_bits as i64;
        let raise = (-s).max(0) as u64;
        let product_shift = shape.prod_shift as u64 + raise;
        let addend_shift = shape.add_shift as u64 + raise;
        let rshift = s.max(0) as u64;
        if product_shift > MAX_SHIFT as u64 || addend_shift > MAX_SHIFT as u64 || rshift > MAX_RSHIFT as u64 {
            let c = |v: u64| v.min(u32::MAX as u64) as u32;
            return Err(HwError::ShiftRange { product_shift: c(product_shift), addend_shift: c(addend_shift), rshift: c(rshift) });
        }
        Ok(LaneShifts { product_shift: product_shift as u32, addend_shift: addend_shift as u32, rshift: rshift as u32 })
    }
}

/// The lane commands of one dot product (what the sequencer issues), as
/// `qekf_core::datapath::dot_raw(shape, rounding, addend, terms, subtract)` computes it:
/// `Load` of the addend, or `Mul` for the first term (`Clear` if there is no term, or for a
/// subtracted dot without addend), then `Mac`/`Msub` per term, `last` on the final command.
/// One command per clock; the result appears [`MAC_LATENCY`] clocks after the last.
pub fn dot_commands(shape: &DotShape, addend: Option<i64>, terms: &[(i64, i64)], subtract: bool, rounding: Rounding) -> Result<Vec<MacIn>, HwError> {
    let sh = LaneShifts::new(shape)?;
    let term = if subtract { MacCmd::Msub } else { MacCmd::Mac };
    let mut cmds = Vec::with_capacity(terms.len() + 1);
    match addend {
        Some(v) => cmds.push(MacIn::op(MacCmd::Load, v, 0, sh.addend_shift)),
        None if terms.is_empty() || subtract => cmds.push(MacIn::op(MacCmd::Clear, 0, 0, 0)),
        None => {}
    }
    for &(a, b) in terms {
        let cmd = if cmds.is_empty() { MacCmd::Mul } else { term };
        cmds.push(MacIn::op(cmd, a, b, sh.product_shift));
    }
    let last = cmds.last_mut().expect("at least one command");
    last.last = true;
    last.rshift = sh.rshift;
    last.rounding = rounding;
    Ok(cmds)
}

// ---------------------------------------------------------------------------------------------
// The circuit

/// Bits of the sum of L products of W-bit words: `2W + log2 L` (L a power of two; exact).
pub const fn product_sum_bits(word_bits: usize, lanes: usize) -> usize {
    2 * word_bits + lanes.trailing_zeros() as usize
}

/// Registered sum of L signed products `p = sum_j a_j * b_j` (LW = L W, S =
/// [`product_sum_bits`]), latency 4: operand registers, partial products, pair products, the
/// sum register (module doc, "Pipeline and latency"). Each partial product is an 18 x 18
/// multiplier with registered operands and output, the shape yosys maps to one DSP block; the
/// adders of the partials and of the L products each have their own stage.
///
/// The operands are chosen on their way into the operand registers: pair j's a is `a` field j
/// (W bits at `[jW + W - 1 : jW]`) or `tmp` if `a_tmp[j]`; its b is `b` field j, or `tmp` if
/// `b_tmp[j]`, or 0 if `b_zero[j]` (a zero pair), or `kf` if `b_fold[j]` (a folded addend's
/// pair: the dot's constant `+/-2^d`, a register of the core, [`crate::hw::ucode::FOLD_FIELD`]);
/// with `load` b is 1 for pair 0 and 0 for the others (the addend alone). The fold select is
/// one more input of the mux that was there, in front of the operand registers: no stage added.
#[derive(LogicBlock)]
pub struct MulSum<const W: usize, const L: usize, const LW: usize, const S: usize> {
    pub clock: Signal<In, Clock>,
    pub load: Signal<In, Bit>,
    pub a: Signal<In, Bits<LW>>,
    pub b: Signal<In, Bits<LW>>,
    pub tmp: Signal<In, Bits<W>>,
    pub a_tmp: Signal<In, Bits<L>>,
    pub b_tmp: Signal<In, Bits<L>>,
    pub b_zero: Signal<In, Bits<L>>,
    pub b_fold: Signal<In, Bits<L>>,
    pub kf: Signal<In, Bits<W>>,
    pub p: Signal<Out, Signed<S>>,
    a_r: Signal<Local, Bits<LW>>,
    b_r: Signal<Local, Bits<LW>>,
    _regs: MulRegs,
}

/// Operand split for the DSP blocks: W <= 18 is one 18 x 18 multiplier per pair; a wider
/// word is `hi * 2^17 + lo` (lo the 17 low bits, unsigned; hi signed), four 18 x 18
/// partial products per pair.
pub const MUL_SPLIT_BITS: u32 = 17;

/// The registers of [`MulSum`] after its operand registers (the names of its Verilog): the
/// partial products of each pair (`ll, lh, hl, hh`; W <= 18: the product in `ll`), then each
/// pair's product.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
struct MulRegs {
    partial: Vec<[i128; 4]>,
    pair: Vec<i128>,
}

/// The partial products `(ll, lh, hl, hh)` of `a * b` for W-bit words (W <= 18: `(a b, 0, 0, 0)`).
fn partial_products(a: i128, b: i128, w: u32) -> [i128; 4] {
    if w <= 18 {
        return [a * b, 0, 0, 0];
    }
    let m = (1i128 << MUL_SPLIT_BITS) - 1;
    let (al, ah, bl, bh) = (a & m, a >> MUL_SPLIT_BITS, b & m, b >> MUL_SPLIT_BITS);
    [al * bl, al * bh, ah * bl, ah * bh]
}

/// The product from its partials.
fn pair_product(p: &[i128; 4]) -> i128 {
    (p[3] << (2 * MUL_SPLIT_BITS)) + ((p[1] + p[2]) << MUL_SPLIT_BITS) + p[0]
}

impl<const W: usize, const L: usize, const LW: usize, const S: usize> Default for MulSum<W, L, LW, S> {
    fn default() -> Self {
        assert!(LW == L * W && L.is_power_of_two() && L <= MAX_LANES, "MulSum<W, L, LW, S> needs LW = L W with L in 1, 2, 4, 8");
        assert_eq!(S, product_sum_bits(W, L), "MulSum<W, L, LW, S> needs S = 2W + log2 L");
        assert!(S as u32 + MAX_SHIFT <= 127, "the shifted product sum must fit 127 bits");
        MulSum {
            clock: Default::default(),
            load: Default::default(),
            a: Default::default(),
            b: Default::default(),
            tmp: Default::default(),
            a_tmp: Default::default(),
            b_tmp: Default::default(),
            b_zero: Default::default(),
            b_fold: Default::default(),
            kf: Default::default(),
            p: Default::default(),
            a_r: Default::default(),
            b_r: Default::default(),
            _regs: MulRegs { partial: vec![[0; 4]; L], pair: vec![0; L] },
        }
    }
}

/// Bit `j` of an `n`-bit Verilog signal (a 1-bit RustHDL signal is declared without a range).
pub fn bit_select(name: &str, j: usize, n: usize) -> String {
    if n == 1 {
        name.to_string()
    } else {
        format!("{name}[{j}]")
    }
}

/// Word j of L packed W-bit words, sign-extended.
pub fn lane_word(packed: u128, j: usize, w: usize) -> i128 {
    sext((packed >> (j * w)) as i128, w as u32)
}

impl<const W: usize, const L: usize, const LW: usize, const S: usize> Logic for MulSum<W, L, LW, S> {
    fn update(&mut self) {
        if self.clock.pos_edge() {
            // Read the registers before writing them: RustHDL's `val()` of a `Local` or `Out`
            // signal is its `next` (blocking), unlike the Verilog's non-blocking `<=`.
            let (a, b) = (self.a_r.val(), self.b_r.val());
            let word = |v: &Bits<LW>, j: usize| sext(field::<LW, W>(v, j) as i128, W as u32);
            let r = &mut self._regs;
            // Latest stage first: each reads the registers as they were before this edge.
            self.p.next = to_signed(r.pair.iter().sum::<i128>());
            for j in 0..L {
                r.pair[j] = pair_product(&r.partial[j]);
                r.partial[j] = partial_products(word(&a, j), word(&b, j), W as u32);
            }
            let tmp = from_bits(self.tmp.val());
            let (ia, ib) = (self.a.val(), self.b.val());
            let (at, bt, bz, bf) =
                (from_bits(self.a_tmp.val()), from_bits(self.b_tmp.val()), from_bits(self.b_zero.val()), from_bits(self.b_fold.val()));
            let kf = from_bits(self.kf.val());
            let load = self.load.val();
            let bit = |v: u128, j: usize| (v >> j) & 1 == 1;
            let na = (0..L).map(|j| if bit(at, j) { tmp } else { field::<LW, W>(&ia, j) });
            let nb = (0..L).map(|j| {
                if load {
                    (j == 0) as u128
                } else if bit(bz, j) {
                    0
                } else if bit(bf, j) {
                    kf
                } else if bit(bt, j) {
                    tmp
                } else {
                    field::<LW, W>(&ib, j)
                }
            });
            self.a_r.next = pack(na, W);
            self.b_r.next = pack(nb, W);
        }
    }

    fn connect(&mut self) {
        self.p.connect();
        self.a_r.connect();
        self.b_r.connect();
    }

    fn hdl(&self) -> Verilog {
        let lanes = L;
        let wm1 = W - 1;
        let split = MUL_SPLIT_BITS as usize;
        let mut wires = String::new();
        let mut regs = String::new();
        let mut init = String::new();
        let mut sel = String::new();
        let mut stages = String::new();
        let mut pairs = Vec::new();
        for j in 0..lanes {
            let (hi, lo) = (j * W + W - 1, j * W);
            let one = if j == 0 { format!("{W}'d1") } else { format!("{W}'d0") };
            let (at, bt, bz, bf) = (bit_select("a_tmp", j, L), bit_select("b_tmp", j, L), bit_select("b_zero", j, L), bit_select("b_fold", j, L));
            sel += &format!(
                "   a_r[{hi}:{lo}] <= {at} ? tmp : a[{hi}:{lo}];\n   b_r[{hi}:{lo}] <= load ? {one} : {bz} ? {W}'d0 : {bf} ? kf : {bt} ? tmp : b[{hi}:{lo}];\n"
            );
            if W <= 18 {
                wires += &format!("wire signed [{wm1}:0] a{j} = a_r[{hi}:{lo}];\nwire signed [{wm1}:0] b{j} = b_r[{hi}:{lo}];\n");
                regs += &format!("reg signed [{pm1}:0] ll{j}, pp{j};\n", pm1 = 2 * W - 1);
                init += &format!("   ll{j} = {P}'sd0; pp{j} = {P}'sd0;\n", P = 2 * W);
                stages += &format!("   ll{j} <= a{j} * b{j};\n   pp{j} <= ll{j};\n");
            } else {
                let ext = 35 - W;
                wires += &format!(
                    "wire signed [17:0] al{j} = {{1'b0, a_r[{l}:{lo}]}};\n\
wire signed [17:0] ah{j} = {{{{{ext}{{a_r[{hi}]}}}}, a_r[{hi}:{s}]}};\n\
wire signed [17:0] bl{j} = {{1'b0, b_r[{l}:{lo}]}};\n\
wire signed [17:0] bh{j} = {{{{{ext}{{b_r[{hi}]}}}}, b_r[{hi}:{s}]}};\n",
                    l = lo + split - 1,
                    s = lo + split,
                );
                regs += &format!("reg signed [35:0] ll{j}, lh{j}, hl{j}, hh{j};\nreg signed [{pm1}:0] pp{j};\n", pm1 = 2 * W - 1);
                for q in ["ll", "lh", "hl", "hh"] {
                    regs += &format!("wire signed [{pm1}:0] e{q}{j} = {{{{{x}{{{q}{j}[35]}}}}, {q}{j}}};\n", pm1 = 2 * W - 1, x = 2 * W - 36);
                }
                init += &format!("   ll{j} = 36'sd0; lh{j} = 36'sd0; hl{j} = 36'sd0; hh{j} = 36'sd0; pp{j} = {P}'sd0;\n", P = 2 * W);
                stages += &format!(
                    "   ll{j} <= al{j} * bl{j};\n   lh{j} <= al{j} * bh{j};\n   hl{j} <= ah{j} * bl{j};\n   hh{j} <= ah{j} * bh{j};\n\
   pp{j} <= (ehh{j} <<< {s2}) + ((elh{j} + ehl{j}) <<< {split}) + ell{j};\n",
                    s2 = 2 * split
                );
            }
            // Each pair's product sign-extended to the sum's width by hand (the context would
            // widen it the same; `verilator -Wall` flags the implicit widening as WIDTH).
            pairs.push(if S > 2 * W { format!("$signed({{{{{x}{{pp{j}[{m}]}}}}, pp{j}}})", x = S - 2 * W, m = 2 * W - 1) } else { format!("pp{j}") });
        }
        let split_doc = if W <= 18 {
            format!("one {W} x {W} multiplier per pair (a DSP block)")
        } else {
            format!("four 18 x 18 partial products per pair (DSP blocks): a = ah 2^{split} + al, al the {split} low bits (unsigned), ah signed")
        };
        Verilog::Custom(format!(
            "\
// qformat Q2: the exact sum of {lanes} product(s) of {W} x {W} bits in {S} bits, pipelined
// for Fmax: operand registers, {split_doc}; each pair's
// product (2W bits, exact: every partial sign-extends to the product's width); the sum of
// the pairs (each sign-extended to {S} bits, so the sum is exact). The operand
// muxes (TMP, zero pair, a folded addend's constant kf, the Load's b = 1) sit in front of the
// operand registers.
{regs}initial begin
   a_r = {LW}'d0;
   b_r = {LW}'d0;
{init}   p = {S}'sd0;
end
{wires}always @(posedge clock) begin
{sel}{stages}   p <= {sum};
end",
            sum = pairs.join(" + "),
        ))
    }
}

/// The lane's control pipeline, accumulator (stage 3) and write-back (stage 4): see the module
/// doc. `p` is the product (sum) from [`MulSum`], two clocks after the command that made it.
#[derive(LogicBlock)]
pub struct MacAccum<const W: usize, const P: usize> {
    pub clock: Signal<In, Clock>,
    pub cmd: Signal<In, Bits<CMD_BITS>>,
    pub shift: Signal<In, Bits<SHIFT_BITS>>,
    pub last: Signal<In, Bit>,
    pub rshift: Signal<In, Bits<RSHIFT_BITS>>,
    pub nearest: Signal<In, Bit>,
    pub p: Signal<In, Signed<P>>,
    pub valid: Signal<Out, Bit>,
    pub y: Signal<Out, Signed<W>>,
    pub sat: Signal<Out, Bit>,
    pub acc_ovf: Signal<Out, Bit>,
    _acc_bits: u32,
    _regs: AccumRegs,
}

/// Control fields of one command as they travel the pipeline.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
struct Ctl {
    cmd: u8,
    shift: u32,
    last: bool,
    rshift: u32,
    nearest: bool,
}

/// The registers of [`MacAccum`] (the same names as in its Verilog).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
struct AccumRegs {
    c1: Ctl,
    c2: Ctl,
    c3: Ctl,
    c4: Ctl,
    c5: Ctl,
    c6: Ctl,
    /// Stage 5: the shifted term fitted to A + 2 bits, and whether it fits A + 1 bits.
    v: i128,
    v_fits: bool,
    acc: i128,
    ovf: bool,
    /// Stage 7: the write-back's rounded accumulator `t = acc + bias`, its shift, its flag.
    c7_last: bool,
    t: i128,
    s: u32,
    t_ovf: bool,
}

impl<const W: usize, const P: usize> MacAccum<W, P> {
    pub fn new(acc_bits: u32) -> Result<Self, HwError> {
        MacGeometry::new(W as u32, acc_bits)?;
        assert!(P >= 2 * W && P <= 2 * W + 3, "MacAccum<W, P> needs P = 2W + log2 L");
        Ok(MacAccum {
            clock: Default::default(),
            cmd: Default::default(),
            shift: Default::default(),
            last: Default::default(),
            rshift: Default::default(),
            nearest: Default::default(),
            p: Default::default(),
            valid: Default::default(),
            y: Default::default(),
            sat: Default::default(),
            acc_ovf: Default::default(),
            _acc_bits: acc_bits,
            _regs: AccumRegs::default(),
        })
    }
}

impl<const W: usize, const P: usize> MacAccum<W, P> {
    /// The accumulator register `(acc, ovf)` (a simulation probe).
    pub fn accumulator(&self) -> (i128, bool) {
        (self._regs.acc, self._regs.ovf)
    }
}

/// Width of the shifted product `p << shift` before it is fitted to the accumulator.
const fn shifted_bits(p_bits: u32) -> u32 {
    p_bits + MAX_SHIFT
}

/// Stage 3, at the Verilog's widths: the term `p << shift` fitted to A + 2 bits, and whether
/// it fits A + 1 bits (if not, no sum with it fits A bits).
fn shift_term(p: i128, shift: u32, a_bits: u32, p_bits: u32) -> (i128, bool) {
    let se = shifted_bits(p_bits);
    let v_full = sext(p << shift, se);
    let v_fits = se <= a_bits + 1 || fits(v_full, a_bits + 1);
    (sext(v_full, a_bits + 2), v_fits)
}

/// Stage 4, at the Verilog's widths: returns the new `(acc, ovf)`.
fn accumulate(acc: i128, ovf: bool, a_bits: u32, cmd: u8, v: i128, v_fits: bool) -> (i128, bool) {
    let cmd = MacCmd::from_code(cmd);
    let base = if matches!(cmd, MacCmd::Load | MacCmd::Mul | MacCmd::Nmul) { 0 } else { acc };
    let sum = sext(if matches!(cmd, MacCmd::Msub | MacCmd::Nmul) { base - v } else { base + v }, a_bits + 2);
    let ok = v_fits && fits(sum, a_bits);
    match cmd {
        MacCmd::Nop => (acc, ovf),
        MacCmd::Clear => (0, false),
        MacCmd::Load | MacCmd::Mul | MacCmd::Nmul => (sext(sum, a_bits), !ok),
        MacCmd::Mac | MacCmd::Msub => (sext(sum, a_bits), ovf || !ok),
    }
}

/// Stage 5, at the Verilog's widths: `(t, s)`, the accumulator plus the rounding bias at
/// A + 2 bits and the clamped shift.
fn round_bias(acc: i128, a_bits: u32, rshift: u32, nearest: bool) -> (i128, u32) {
    let r_bits = a_bits + 2;
    let s = rshift.min(a_bits + 1);
    let round = nearest && s != 0;
    let half = if round { 1i128 << (s - 1) } else { 0 };
    let bias = half - (round && acc < 0) as i128;
    (sext(acc + bias, r_bits), s)
}

/// Stage 6, at the Verilog's widths: `(y, sat)`, `t >>> s` saturated to W bits.
fn shift_saturate(t: i128, s: u32, w_bits: u32) -> (i128, bool) {
    let r = t >> s;
    if fits(r, w_bits) {
        (r, false)
    } else if r < 0 {
        (-(1i128 << (w_bits - 1)), true)
    } else {
        ((1i128 << (w_bits - 1)) - 1, true)
    }
}

impl<const W: usize, const P: usize> Logic for MacAccum<W, P> {
    fn update(&mut self) {
        if !self.clock.pos_edge() {
            return;
        }
        let (a_bits, w_bits, p_bits) = (self._acc_bits, W as u32, P as u32);
        let r = &mut self._regs;
        // Every stage reads the registers as they were before this edge: latest stage first.
        // Stage 8: shift and saturate the write-back rounded on the previous edge.
        self.valid.next = r.c7_last;
        if r.c7_last {
            let (y, sat) = shift_saturate(r.t, r.s, w_bits);
            self.y.next = to_signed(y);
            self.sat.next = sat;
            self.acc_ovf.next = r.t_ovf;
        }
        // Stage 7: round the accumulator of the dot whose last command was accumulated on the
        // previous edge.
        r.c7_last = r.c6.last;
        if r.c6.last {
            let (t, s) = round_bias(r.acc, a_bits, r.c6.rshift, r.c6.nearest);
            r.t = t;
            r.s = s;
            r.t_ovf = r.ovf;
        }
        // Stage 6: accumulate the term shifted on the previous edge.
        let (acc, ovf) = accumulate(r.acc, r.ovf, a_bits, r.c5.cmd, r.v, r.v_fits);
        r.acc = acc;
        r.ovf = ovf;
        // Stage 5: shift the product (sum) of the command in stage 4.
        let (v, v_fits) = shift_term(from_signed(self.p.val()), r.c4.shift, a_bits, p_bits);
        r.v = v;
        r.v_fits = v_fits;
        r.c6 = r.c5;
        r.c5 = r.c4;
        r.c4 = r.c3;
        r.c3 = r.c2;
        r.c2 = r.c1;
        r.c1 = Ctl {
            cmd: from_bits(self.cmd.val()) as u8,
            shift: from_bits(self.shift.val()) as u32,
            last: self.last.val(),
            rshift: from_bits(self.rshift.val()) as u32,
            nearest: self.nearest.val(),
        };
    }

    fn connect(&mut self) {
        self.valid.connect();
        self.y.connect();
        self.sat.connect();
        self.acc_ovf.connect();
    }

    fn hdl(&self) -> Verilog {
        Verilog::Custom(accum_verilog(W as u32, P as u32, self._acc_bits))
    }
}

fn accum_verilog(w: u32, p: u32, a: u32) -> String {
    let se = shifted_bits(p);
    let r = a + 2;
    // v = p << shift fitted to A + 2 bits, and whether it fits A + 1 bits.
    let (v_fits, v) = if se <= a + 1 {
        ("1'b1".to_string(), format!("{{{{{}{{v_full[{}]}}}}, v_full}}", a + 2 - se, se - 1))
    } else if se == a + 2 {
        (format!("v_full[{}] == v_full[{}]", se - 1, a), "v_full".to_string())
    } else {
        (format!("v_full[{}:{a}] == {{{}{{v_full[{a}]}}}}", se - 1, se - a), format!("v_full[{}:0]", a + 1))
    };
    let am1 = a - 1;
    format!(
        "\
// MAC lane stages 5 to 8 (src/hw/mac.rs): W = {w}, product {p} bits, accumulator A = {a} bits.
localparam [2:0] CMD_CLEAR = 3'd1;
localparam [2:0] CMD_LOAD = 3'd2;
localparam [2:0] CMD_MAC = 3'd3;
localparam [2:0] CMD_MSUB = 3'd4;
localparam [2:0] CMD_MUL = 3'd5;
localparam [2:0] CMD_NMUL = 3'd6;
// Control of the command in stage k (1: operand regs, 2: partial products, 3: pair
// products, 4: product sum, 5: shifted term, 6: accumulated, 7: rounded write-back).
reg [2:0] c1_cmd, c2_cmd, c3_cmd, c4_cmd, c5_cmd;
reg [5:0] c1_sh, c2_sh, c3_sh, c4_sh;
reg c1_last, c2_last, c3_last, c4_last, c5_last, c6_last, c7_last;
reg [6:0] c1_rs, c2_rs, c3_rs, c4_rs, c5_s, c6_s;
reg c1_nr, c2_nr, c3_nr, c4_nr, c5_nr;
reg [{r_m1}:0] c6_half, c6_half_m1;
reg [{r_m1}:0] v;
reg v_ok;
reg [{am1}:0] acc;
reg ovf;
reg [{r_m1}:0] t;
reg [6:0] t_s;
reg t_ovf;
initial begin
   c1_cmd = 3'd0; c2_cmd = 3'd0; c3_cmd = 3'd0; c4_cmd = 3'd0; c5_cmd = 3'd0;
   c1_sh = 6'd0; c2_sh = 6'd0; c3_sh = 6'd0; c4_sh = 6'd0;
   c1_last = 1'b0; c2_last = 1'b0; c3_last = 1'b0; c4_last = 1'b0; c5_last = 1'b0;
   c6_last = 1'b0; c7_last = 1'b0;
   c1_rs = 7'd0; c2_rs = 7'd0; c3_rs = 7'd0; c4_rs = 7'd0; c5_s = 7'd0; c6_s = 7'd0;
   c1_nr = 1'b0; c2_nr = 1'b0; c3_nr = 1'b0; c4_nr = 1'b0; c5_nr = 1'b0;
   c6_half = {r}'d0; c6_half_m1 = {r}'d0;
   v = {r}'d0; v_ok = 1'b0; acc = {a}'d0; ovf = 1'b0; t = {r}'d0; t_s = 7'd0; t_ovf = 1'b0;
   valid = 1'b0; y = {w}'sd0; sat = 1'b0; acc_ovf = 1'b0;
end
// Stage 5: the term p << shift at {r} bits; if it does not fit {a}+1 bits no sum with it
// fits {a} bits.
wire [{se_m1}:0] v_full = {{{{{se_p}{{p[{p_m1}]}}}}, p}} << c4_sh;
wire v_fits = {v_fits};
// Stage 6, qformat Q3: the exact sum acc +/- v modulo 2^{a}; ovf sticks when the exact sum
// leaves the {a}-bit range.
wire first = (c5_cmd == CMD_LOAD) || (c5_cmd == CMD_MUL) || (c5_cmd == CMD_NMUL);
wire [{r_m1}:0] base = first ? {r}'d0 : {{{{2{{acc[{am1}]}}}}, acc}};
wire [{r_m1}:0] sum = (c5_cmd == CMD_MSUB || c5_cmd == CMD_NMUL) ? base - v : base + v;
wire sum_ok = v_ok && (sum[{a_p1}:{am1}] == {{3{{sum[{am1}]}}}});
// Stage 7, qformat Q4 (first half): t = acc + bias at {r} bits, s clamped to {a_p1} (every
// larger s gives the same result), bias = 2^(s-1) - [acc < 0] for Nearest (half away from
// zero). The shift and both biases depend on control alone: the clamp is registered with
// stage 5's control (c5_s), both biases with stage 6's (no carry chain: masks), so stage 7
// is one add.
wire [6:0] s4_eff = (c4_rs > 7'd{a_p1}) ? 7'd{a_p1} : c4_rs;
wire round5 = c5_nr && (c5_s != 7'd0);
wire [{r_m1}:0] half5 = round5 ? ({r}'d1 << (c5_s - 7'd1)) : {r}'d0;
wire [{r_m1}:0] half5_m1 = round5 ? ~({{{r}{{1'b1}}}} << (c5_s - 7'd1)) : {r}'d0;
wire [{r_m1}:0] bias = acc[{am1}] ? c6_half_m1 : c6_half;
// Stage 8, qformat Q4 (second half): r = t >>> s, saturated to {w} bits.
wire signed [{r_m1}:0] rq = $signed(t) >>> t_s;
wire rq_fits = rq[{r_m1}:{w_m1}] == {{{rw}{{rq[{w_m1}]}}}};
always @(posedge clock) begin
   valid <= c7_last;
   if (c7_last) begin
      y <= rq_fits ? rq[{w_m1}:0] : (rq[{r_m1}] ? {{1'b1, {{{w_m1}{{1'b0}}}}}} : {{1'b0, {{{w_m1}{{1'b1}}}}}});
      sat <= !rq_fits;
      acc_ovf <= t_ovf;
   end
   c7_last <= c6_last;
   if (c6_last) begin
      t <= {{{{2{{acc[{am1}]}}}}, acc}} + bias;
      t_s <= c6_s;
      t_ovf <= ovf;
   end
   case (c5_cmd)
      CMD_CLEAR: begin acc <= {a}'d0; ovf <= 1'b0; end
      CMD_LOAD, CMD_MUL, CMD_NMUL: begin acc <= sum[{am1}:0]; ovf <= !sum_ok; end
      CMD_MAC, CMD_MSUB: begin acc <= sum[{am1}:0]; ovf <= ovf || !sum_ok; end
      default: begin end
   endcase
   v <= {v};
   v_ok <= v_fits;
   c6_last <= c5_last; c6_s <= c5_s; c6_half <= half5; c6_half_m1 <= half5_m1;
   c5_cmd <= c4_cmd; c5_last <= c4_last; c5_s <= s4_eff; c5_nr <= c4_nr;
   c4_cmd <= c3_cmd; c4_sh <= c3_sh; c4_last <= c3_last; c4_rs <= c3_rs; c4_nr <= c3_nr;
   c3_cmd <= c2_cmd; c3_sh <= c2_sh; c3_last <= c2_last; c3_rs <= c2_rs; c3_nr <= c2_nr;
   c2_cmd <= c1_cmd; c2_sh <= c1_sh; c2_last <= c1_last; c2_rs <= c1_rs; c2_nr <= c1_nr;
   c1_cmd <= cmd; c1_sh <= shift; c1_last <= last; c1_rs <= rshift; c1_nr <= nearest;
end",
        se_m1 = se - 1,
        se_p = se - p,
        p_m1 = p - 1,
        r_m1 = r - 1,
        a_p1 = a + 1,
        w_m1 = w - 1,
        rw = r - w + 1,
    )
}

/// The MAC lane circuit: [`MulSum`] and [`MacAccum`]. Ports as in the module doc; `cmd` is a
/// [`MacCmd`] code, `nearest` selects `Nearest`. An L-lane build (LW = L W, S =
/// [`product_sum_bits`]) takes L operand pairs packed in `a` and `b` (pair j at bits
/// `[jW + W - 1 : jW]`) and accumulates their sum per command; `tmp`, `a_tmp`, `b_tmp`,
/// `b_zero` select the TMP register or a zero for a pair's operand ([`MulSum`]; the core's
/// operand muxes, 0 in a stand-alone lane). The defaults are the one-lane lane (P = 2W).
#[derive(LogicBlock)]
pub struct MacLane<const W: usize, const P: usize, const L: usize = 1, const LW: usize = W, const S: usize = P> {
    pub clock: Signal<In, Clock>,
    pub cmd: Signal<In, Bits<CMD_BITS>>,
    pub a: Signal<In, Bits<LW>>,
    pub b: Signal<In, Bits<LW>>,
    pub tmp: Signal<In, Bits<W>>,
    pub a_tmp: Signal<In, Bits<L>>,
    pub b_tmp: Signal<In, Bits<L>>,
    pub b_zero: Signal<In, Bits<L>>,
    pub b_fold: Signal<In, Bits<L>>,
    pub kf: Signal<In, Bits<W>>,
    pub shift: Signal<In, Bits<SHIFT_BITS>>,
    pub last: Signal<In, Bit>,
    pub rshift: Signal<In, Bits<RSHIFT_BITS>>,
    pub nearest: Signal<In, Bit>,
    pub valid: Signal<Out, Bit>,
    pub y: Signal<Out, Signed<W>>,
    pub sat: Signal<Out, Bit>,
    pub acc_ovf: Signal<Out, Bit>,
    pub mul: MulSum<W, L, LW, S>,
    pub accum: MacAccum<W, S>,
    load_code: Constant<Bits<CMD_BITS>>,
}

impl<const W: usize, const P: usize, const L: usize, const LW: usize, const S: usize> MacLane<W, P, L, LW, S> {
    pub fn new(acc_bits: u32) -> Result<Self, HwError> {
        assert_eq!(P, 2 * W, "MacLane<W, P, ..> needs P = 2W");
        Ok(MacLane {
            clock: Default::default(),
            cmd: Default::default(),
            a: Default::default(),
            b: Default::default(),
            tmp: Default::default(),
            a_tmp: Default::default(),
            b_tmp: Default::default(),
            b_zero: Default::default(),
            b_fold: Default::default(),
            kf: Default::default(),
            shift: Default::default(),
            last: Default::default(),
            rshift: Default::default(),
            nearest: Default::default(),
            valid: Default::default(),
            y: Default::default(),
            sat: Default::default(),
            acc_ovf: Default::default(),
            mul: MulSum::default(),
            accum: MacAccum::new(acc_bits)?,
            load_code: Constant::new((MacCmd::Load.code() as u64).into()),
        })
    }

    /// Lanes of the circuit (operand pairs per command).
    pub const LANES: usize = L;

    pub fn geometry(&self) -> MacGeometry {
        MacGeometry { word_bits: W as u32, acc_bits: self.accum._acc_bits }
    }

    /// Drive the inputs from `x` (values truncated to the port widths, as on the wires; pairs
    /// beyond the circuit's L are not driven).
    pub fn set_inputs(&mut self, x: &MacIn) {
        let word = |v: i64| super::bits::zext(v as i128, W as u32);
        let pairs: Vec<(i64, i64)> = std::iter::once((x.a, x.b)).chain(x.more).take(L).collect();
        self.cmd.next = super::bits::to_bits(x.cmd.code() as u128);
        self.a.next = pack(pairs.iter().map(|p| word(p.0)), W);
        self.b.next = pack(pairs.iter().map(|p| word(p.1)), W);
        self.shift.next = super::bits::to_bits(x.shift as u128);
        self.last.next = x.last;
        self.rshift.next = super::bits::to_bits(x.rshift as u128);
        self.nearest.next = x.rounding == Rounding::Nearest;
    }

    /// The outputs as they are now.
    pub fn mac_out(&self) -> MacOut {
        MacOut { valid: self.valid.val(), y: from_signed(self.y.val()) as i64, sat: self.sat.val(), acc_ovf: self.acc_ovf.val() }
    }
}

/// The operand pairs 0..L of `x` packed as the lane's `a` and `b` ports (W-bit fields; L W
/// <= 128: the vector testbenches' width).
pub fn pack_pairs(x: &MacIn, lanes: usize, w: usize) -> (u128, u128) {
    let field = |v: i64, j: usize| super::bits::zext(v as i128, w as u32) << (j * w);
    let pairs = std::iter::once((x.a, x.b)).chain(x.more.iter().copied()).take(lanes);
    pairs.enumerate().fold((0, 0), |(a, b), (j, (x, y))| (a | field(x, j), b | field(y, j)))
}

impl<const W: usize, const P: usize, const L: usize, const LW: usize, const S: usize> Logic for MacLane<W, P, L, LW, S> {
    #[hdl_gen]
    fn update(&mut self) {
        self.mul.clock.next = self.clock.val();
        self.accum.clock.next = self.clock.val();
        self.mul.load.next = self.cmd.val() == self.load_code.val();
        self.mul.a.next = self.a.val();
        self.mul.b.next = self.b.val();
        self.mul.tmp.next = self.tmp.val();
        self.mul.a_tmp.next = self.a_tmp.val();
        self.mul.b_tmp.next = self.b_tmp.val();
        self.mul.b_zero.next = self.b_zero.val();
        self.mul.b_fold.next = self.b_fold.val();
        self.mul.kf.next = self.kf.val();
        self.accum.cmd.next = self.cmd.val();
        self.accum.shift.next = self.shift.val();
        self.accum.last.next = self.last.val();
        self.accum.rshift.next = self.rshift.val();
        self.accum.nearest.next = self.nearest.val();
        self.accum.p.next = self.mul.p.val();
        self.valid.next = self.accum.valid.val();
        self.y.next = self.accum.y.val();
        self.sat.next = self.accum.sat.val();
        self.acc_ovf.next = self.accum.acc_ovf.val();
    }
}
