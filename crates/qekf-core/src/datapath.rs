//! The bit-exact datapath of the coprocessor: the [`Arith`] the hot-spot program runs on in
//! fixed point. Every word is in its buffer's [`QFormat`]; products and accumulation are exact
//! (qformat Q2, Q3), each written element is requantized once (Q4) with the plan's rounding and
//! saturation; square roots are floor roots (Q7), reciprocals normalised floor reciprocals (Q8).

use crate::kernels::Kernels;
use crate::program::{Arith, Buf, MacCounts, Memory, ProgramError, UpdateForm, N_MEAS};
use crate::qformat::{self, Accumulator, Overflow, QFormat, Rounding};

/// A reciprocal in the fixed model: `mantissa * 2^-frac_bits`, with a per-pivot binary point.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Recip {
    pub mantissa: i64,
    pub frac_bits: i32,
}

/// Saturation and accumulator-overflow counts of a fixed-point run, per buffer.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct FixedStats {
    /// Indexed by `Buf as usize`.
    pub saturations: [u64; Buf::COUNT],
    pub acc_overflows: u64,
}

impl FixedStats {
    pub fn total_saturations(&self) -> u64 {
        self.saturations.iter().sum()
    }

    /// The buffers that saturated, with their counts.
    pub fn saturated(&self) -> impl Iterator<Item = (Buf, u64)> + '_ {
        Buf::ALL.iter().map(|&b| (b, self.saturations[b as usize])).filter(|&(_, n)| n > 0)
    }
}

/// Width of the model's accumulator; an overflow of it is counted (and never happens with the
/// plans qekf derives, whose products and addends fit with room to spare).
pub const MODEL_ACC_BITS: u32 = 127;

/// The bit-exact datapath: words in per-buffer [`QFormat`]s, exact products and accumulation
/// (qformat Q2, Q3), one requantize per written element (Q4) with the plan's rounding and
/// saturation, floor square root (Q7) and floor reciprocal (Q8).
///
/// The formats are fixed at [`FixedArith::new`] (read them with [`FixedArith::fmt`] or
/// [`FixedArith::formats`]): the [`DotPlan`] of each kind of dot product is derived from them
/// once, on its first use, and kept.
#[derive(Debug, Clone)]
pub struct FixedArith {
    /// Indexed by `Buf as usize`.
    formats: [QFormat; Buf::COUNT],
    pub rounding: Rounding,
    pub stats: FixedStats,
    /// The last dot product's plan per output buffer and addend presence (index
    /// `2 out + has_addend`), with its key ([`plan_key`]; `u32::MAX`: empty).
    plans: [(u32, DotPlan); 2 * Buf::COUNT],
    /// The phases these formats let run as whole kernels ([`crate::kernels`]).
    pub(crate) kernels: Kernels,
}

/// The buffers of a dot product packed into one word (5 bits each; 31: no addend).
fn plan_key(out: Buf, a: Buf, b: Buf, addend: Option<Buf>) -> u32 {
    out as u32 | (a as u32) << 5 | (b as u32) << 10 | addend.map_or(31, |f| f as u32) << 15
}

impl FixedArith {
    pub fn new(formats: [QFormat; Buf::COUNT], rounding: Rounding) -> Self {
        let empty = DotPlan::new(formats[0], formats[0], None, formats[0]);
        FixedArith {
            formats,
            rounding,
            stats: FixedStats::default(),
            plans: [(u32::MAX, empty); 2 * Buf::COUNT],
            kernels: Kernels::new(&formats, rounding),
        }
    }

    /// Which phases of the program run as whole kernels over 32-bit words ([`crate::kernels`])
    /// rather than dot by dot: `[predict, innovation, finish (symmetric), finish (published)]`.
    /// Fixed by the formats; every phase of a plan with at most 32-bit words whose dots fit the
    /// short `i64` path (the firmware's plan) does.
    pub fn kernel_phases(&self) -> [bool; 4] {
        self.kernels.available()
    }

    pub fn fmt(&self, b: Buf) -> QFormat {
        self.formats[b as usize]
    }

    /// Every buffer's format, indexed by `Buf as usize`.
    pub fn formats(&self) -> &[QFormat; Buf::COUNT] {
        &self.formats
    }

    /// The plan of a dot product into `out` from `a` and `b` words and an optional addend.
    pub fn plan(&mut self, out: Buf, a: Buf, b: Buf, addend: Option<Buf>) -> &DotPlan {
        let key = plan_key(out, a, b, addend);
        let slot = 2 * out as usize + addend.is_some() as usize;
        if self.plans[slot].0 != key {
            let f = |b: Buf| self.formats[b as usize];
            self.plans[slot] = (key, DotPlan::new(f(a), f(b), addend.map(f), f(out)));
        }
        &self.plans[slot].1
    }

    fn saturated(&mut self, b: Buf) {
        self.stats.saturations[b as usize] += 1;
    }
}

/// The constant shifts of one dot product, fixed by the formats of its operands (qformat Q2-Q4):
/// the accumulator works at `acc_frac = max(F_a + F_b, F_add)`, products are shifted left by
/// `prod_shift`, the addend by `add_shift` (both exact), and the write-back drops
/// `acc_frac - F_out` bits. These are what the sequencer's microcode carries per dot product.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct DotShape {
    pub acc_frac: i32,
    pub prod_shift: u32,
    pub add_shift: u32,
    pub out: QFormat,
}

impl DotShape {
    pub fn new(a: QFormat, b: QFormat, addend: Option<QFormat>, out: QFormat) -> DotShape {
        let prod_frac = a.frac_bits + b.frac_bits;
        let acc_frac = addend.map_or(prod_frac, |f| f.frac_bits.max(prod_frac));
        let add_shift = addend.map_or(0, |f| (acc_frac - f.frac_bits) as u32);
        DotShape { acc_frac, prod_shift: (acc_frac - prod_frac) as u32, add_shift, out }
    }
}

/// What one write-back reported.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct WriteFlags {
    pub saturated: bool,
    pub acc_overflow: bool,
}

/// One dot product: `round_out(addend +/- sum a_i b_i)`, exact accumulation, one rounding.
pub fn dot_raw(
    shape: DotShape,
    rounding: Rounding,
    addend: Option<i64>,
    terms: impl Iterator<Item = (i64, i64)>,
    subtract: bool,
) -> (i64, WriteFlags) {
    let mut acc = Accumulator::new(MODEL_ACC_BITS, shape.acc_frac);
    if let Some(v) = addend {
        acc.add((v as i128) << shape.add_shift);
    }
    for (x, y) in terms {
        let p = qformat::mul_exact(x, y) << shape.prod_shift;
        acc.add(if subtract { -p } else { p });
    }
    // Q5 write-back; the i64 fast path of requantize (bit-equal) whenever the sum fits.
    let (raw, over) = match i64::try_from(acc.value()) {
        Ok(v) => qformat::requantize_i64(v, acc.frac_bits(), shape.out, rounding, Overflow::Saturate),
        Err(_) => qformat::requantize(acc.value(), acc.frac_bits(), shape.out, rounding, Overflow::Saturate),
    };
    let over = over || acc.overflowed();
    (raw, WriteFlags { saturated: over && !acc.overflowed(), acc_overflow: acc.overflowed() })
}

/// The worst-case magnitude of a dot's exact sum before its write-back: `n` products of an
/// `a` and a `b` word, each of magnitude at most `2^(W_a + W_b - 2)` (qformat Q3a), shifted
/// left by `prod_shift`, plus the addend (magnitude at most `2^(W_add - 1)`) shifted left by
/// `add_shift`: `n 2^(W_a + W_b - 2 + prod_shift) + 2^(W_add - 1 + add_shift)`. Every partial
/// sum of the accumulation is bounded by it too. `None` when it is at least `2^127`.
pub fn worst_case_sum(a: QFormat, b: QFormat, addend: Option<QFormat>, shape: DotShape, n: usize) -> Option<u128> {
    let prods = if n == 0 {
        0
    } else {
        let e = (a.word_bits + b.word_bits - 2).checked_add(shape.prod_shift)?;
        if e >= 127 {
            return None;
        }
        (n as u128).checked_mul(1u128 << e)?
    };
    let add = match addend {
        None => 0,
        Some(f) => {
            let e = (f.word_bits - 1).checked_add(shape.add_shift)?;
            if e >= 127 {
                return None;
            }
            1u128 << e
        }
    };
    prods.checked_add(add).filter(|&m| m < 1u128 << 127)
}

/// Bound on [`worst_case_sum`] under which a dot is accumulated in `i64` ([`DotPlan`]).
pub const I64_SUM_BOUND: u128 = i64::MAX as u128;
/// Bound on [`worst_case_sum`] under which its write-back is the short `i64` formula
/// `(v + bias) >> s` (no overflow: `|v| + 2^(s - 1) < 2^62 + 2^61`, with `1 <= s <= 62`).
pub const SHORT_WRITE_BACK_BOUND: u128 = 1 << 62;

/// The largest `n` with `worst_case_sum(.., n) <= bound` (saturated to `u32::MAX - 1`), as
/// `n + 1`; 0 when not even `n = 0` qualifies.
fn term_limit(a: QFormat, b: QFormat, addend: Option<QFormat>, shape: DotShape, bound: u128) -> u32 {
    let Some(base) = worst_case_sum(a, b, addend, shape, 0).filter(|&m| m <= bound) else { return 0 };
    let e = a.word_bits + b.word_bits - 2 + shape.prod_shift.min(127);
    let n_max = if e >= 127 { 0 } else { (bound - base) >> e };
    (n_max.min(u32::MAX as u128 - 1) + 1) as u32
}

/// Everything a dot product's arithmetic needs that depends only on the formats of its
/// buffers (computed once per kind of dot product, [`FixedArith`] keeps them): its
/// [`DotShape`] and which `i64` paths are exact for how many terms. With at most 32-bit
/// operand words and `worst_case_sum <= I64_SUM_BOUND` ([`DotPlan::takes_i64`]) no partial
/// sum, shift or the addition of the addend leaves an `i64`, so the model's 127-bit
/// accumulator cannot overflow and the `i64` write-back (`qformat::requantize_i64`) is the
/// `i128` one bit for bit. Each product is then one `i32 x i32 -> i64` multiply-accumulate
/// (`smlal` on the Cortex-M3). With `worst_case_sum <= SHORT_WRITE_BACK_BOUND` and a right
/// shift `s = acc_frac - F_out` in 1..=62 the write-back is qformat Q4's hardware formula
/// `(v + 2^(s-1) - [v < 0]) >>> s` (Nearest; `v >>> s` for Truncate) and a range check.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DotPlan {
    pub shape: DotShape,
    /// `n` terms take the `i64` accumulation iff `n < i64_limit` (0: never).
    pub i64_limit: u32,
    /// `n` terms take the short write-back iff `n < short_limit` (`<= i64_limit`).
    pub short_limit: u32,
    /// The write-back's right shift (when `short_limit > 0`).
    shift: u32,
    /// `2^(shift - 1) - 1`.
    half_minus_one: i64,
    min: i64,
    max: i64,
    /// Whether the addend can be added as a product `addend * 2^add_shift` of 32-bit factors:
    /// it has at most 32-bit words, `prod_shift = 0` and `add_shift <= 30` ([`ShortDot`]).
    add_mul_ok: bool,
}

impl DotPlan {
    pub fn new(a: QFormat, b: QFormat, addend: Option<QFormat>, out: QFormat) -> DotPlan {
        let shape = DotShape::new(a, b, addend, out);
        let narrow = a.word_bits <= 32 && b.word_bits <= 32;
        let i64_limit = if narrow { term_limit(a, b, addend, shape, I64_SUM_BOUND) } else { 0 };
        let s = shape.acc_frac as i64 - out.frac_bits as i64;
        let short = (1..=62).contains(&s);
        let short_limit = if short { term_limit(a, b, addend, shape, SHORT_WRITE_BACK_BOUND).min(i64_limit) } else { 0 };
        let shift = if short { s as u32 } else { 1 };
        let add_mul_ok = addend.is_some_and(|f| f.word_bits <= 32) && shape.prod_shift == 0 && shape.add_shift <= 30;
        DotPlan {
            shape,
            i64_limit,
            short_limit,
            shift,
            half_minus_one: (1i64 << (shift - 1)) - 1,
            min: out.min_raw(),
            max: out.max_raw(),
            add_mul_ok,
        }
    }

    /// Whether a dot of `n` terms is accumulated in `i64`.
    pub fn takes_i64(&self, n: usize) -> bool {
        n < self.i64_limit as usize
    }

    /// Whether a dot of `n` terms is written back by the short `i64` formula.
    pub fn takes_short_write_back(&self, n: usize) -> bool {
        n < self.short_limit as usize
    }

    /// [`dot_raw`] of this shape: the `i64` path where it is exact ([`DotPlan::takes_i64`]),
    /// the 127-bit accumulator otherwise. The words must be raw values of their formats.
    #[inline(always)]
    pub fn dot(
        &self,
        rounding: Rounding,
        addend: Option<i64>,
        terms: impl ExactSizeIterator<Item = (i64, i64)>,
        subtract: bool,
    ) -> (i64, WriteFlags) {
        if self.takes_i64(terms.len()) {
            self.dot_i64(rounding, addend, terms, subtract)
        } else {
            dot_raw(self.shape, rounding, addend, terms, subtract)
        }
    }

    /// The `i64` path (panics unless [`DotPlan::takes_i64`] for the number of terms): the same
    /// `(raw, flags)` as [`dot_raw`] bit for bit when every word is a raw value of its format.
    /// The products are summed unshifted and the sum shifted once (exact: within the bound).
    #[inline(always)]
    pub fn dot_i64(
        &self,
        rounding: Rounding,
        addend: Option<i64>,
        terms: impl ExactSizeIterator<Item = (i64, i64)>,
        subtract: bool,
    ) -> (i64, WriteFlags) {
        let n = terms.len();
        assert!(self.takes_i64(n), "dot of {n} terms outside the i64 bound");
        let mut sum = 0i64;
        for (x, y) in terms {
            debug_assert!(i32::try_from(x).is_ok() && i32::try_from(y).is_ok(), "operand outside 32 bits");
            sum += i64::from(x as i32) * i64::from(y as i32);
        }
        // Without an addend both shifts are 0 (DotShape::new); with one, at most one of them is
        // not (acc_frac is the larger of the two fraction counts). Exact: with terms,
        // prod_shift <= 62 - (W_a + W_b - 2); without, the sum is 0 and any shift is
        // (wrapping_shl reduces it modulo 64); add_shift <= 62 - (W_add - 1).
        let v = combine(self.shape.prod_shift, self.shape.add_shift, sum, addend, subtract);
        let (raw, saturated) = if self.takes_short_write_back(n) {
            short_write_back(v, self.shift, self.half_minus_one, self.min, self.max, rounding)
        } else {
            qformat::requantize_i64(v, self.shape.acc_frac, self.shape.out, rounding, Overflow::Saturate)
        };
        (raw, WriteFlags { saturated, acc_overflow: false })
    }
}

/// `addend 2^add_shift +/- sum 2^prod_shift`, the accumulator's exact value of an `i64` dot
/// ([`DotPlan::dot_i64`]) whose unshifted sum of products is `sum`.
#[inline(always)]
fn combine(prod_shift: u32, add_shift: u32, sum: i64, addend: Option<i64>, subtract: bool) -> i64 {
    match addend {
        None => {
            debug_assert!(prod_shift == 0);
            if subtract {
                -sum
            } else {
                sum
            }
        }
        Some(add) => {
            let (add, sum) =
                if prod_shift == 0 { (add.wrapping_shl(add_shift), sum) } else { (add.wrapping_shl(add_shift), sum.wrapping_shl(prod_shift)) };
            if subtract {
                add - sum
            } else {
                add + sum
            }
        }
    }
}

/// The short write-back (`short_write_back`, qformat Q4's hardware formula) to a format of at
/// most 32-bit words, prepared for a loop of write-backs with one shift and one rounding ([`ShortDot`], [`ShortScale`]), rearranged into the same
/// integers: the rounding bias `b(v) = 2^(s-1) - [v < 0]` (Nearest; 0 for Truncate),
/// `u = v + b(v)`, and the range check on `u` before the shift: with `min = -2^(W-1)` and
/// `max = 2^(W-1) - 1`, `min <= u >>> s <= max` iff `u >>> e` is 0 or -1 for `e = W - 1 + s`
/// (every `|u| < 2^63` passes when `e >= 63`). A saturated `u` has the sign of `v`
/// (`0 <= b(v) <= 2^(s-1)`), so the clamp picks the same end. Valid for `|v| <= 2^62` and
/// `1 <= s <= 62`, as `short_write_back`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WriteBack {
    /// `2^(s-1) - 1` (Nearest) or 0.
    bias: i64,
    /// 1 (Nearest: the bias is one more for `v >= 0`) or 0.
    round_up: i32,
    shift: u32,
    /// `e = min(W - 1 + s, 63)`.
    range_shift: u32,
    min: i32,
    max: i32,
}

impl WriteBack {
    fn new(shift: u32, out: QFormat, rounding: Rounding) -> WriteBack {
        debug_assert!((1..=62).contains(&shift) && out.word_bits <= 32);
        let nearest = rounding == Rounding::Nearest;
        WriteBack {
            bias: if nearest { (1i64 << (shift - 1)) - 1 } else { 0 },
            round_up: nearest as i32,
            shift,
            range_shift: (out.word_bits - 1 + shift).min(63),
            min: out.min_raw() as i32,
            max: out.max_raw() as i32,
        }
    }

    /// `short_write_back(v, ..)`: the raw word and whether it saturated.
    #[inline(always)]
    pub fn apply(&self, v: i64) -> (i32, bool) {
        let hi = (v >> 32) as i32;
        // |v| <= 2^62 and 0 <= bias + round_up <= 2^61: no overflow.
        let u = v + self.bias + i64::from(!(hi >> 31) & self.round_up);
        let (lo, hi) = (u as u32, (u >> 32) as i32);
        let in_range = if self.range_shift >= 32 {
            ((hi >> (self.range_shift - 32)) as u32).wrapping_add(1) <= 1
        } else {
            ((u >> self.range_shift) as u64).wrapping_add(1) <= 1
        };
        if in_range {
            // min <= u >>> shift <= max: its low 32 bits are the word.
            let r = if self.shift < 32 { (lo >> self.shift | (hi as u32) << (32 - self.shift)) as i32 } else { hi >> (self.shift - 32) };
            (r, false)
        } else {
            (if v < 0 { self.min } else { self.max }, true)
        }
    }
}

/// The `i64` path of one kind of dot product with the short write-back and 32-bit output
/// words, prepared for a loop of such dots ([`DotPlan::short_for`]) with its rounding: every
/// dot of at most the `n_max` terms it was prepared for takes it (both bounds grow with `n`),
/// so nothing is checked per dot. The software kernels ([`crate::kernels`]) keep one per kind
/// of dot of a phase. Its write-back is a [`WriteBack`]; an addend of at most 32 bits with
/// `prod_shift = 0` and `add_shift <= 30` is added as one more product,
/// `addend * 2^add_shift`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ShortDot {
    /// `2^add_shift` when the addend is added as a product; 0: by shifts.
    add_mul: i32,
    prod_shift: u32,
    add_shift: u32,
    wb: WriteBack,
}

impl ShortDot {
    /// [`DotPlan::dot_i64`] of a dot whose unshifted sum of `i32 x i32` products is `sum` (the
    /// words raw values of their formats, at most the prepared number of terms): the same
    /// `raw` and saturation flag (the accumulator cannot overflow on this path).
    #[inline(always)]
    pub fn write_back(&self, sum: i64, addend: Option<i64>, subtract: bool) -> (i32, bool) {
        let v = match addend {
            None => {
                if subtract {
                    -sum
                } else {
                    sum
                }
            }
            Some(add) if self.add_mul != 0 => {
                // A raw word of at most 32 bits times 2^add_shift <= 2^30: |.| <= 2^61.
                let add = i64::from(add as i32) * i64::from(self.add_mul);
                if subtract {
                    add - sum
                } else {
                    add + sum
                }
            }
            Some(_) => combine(self.prod_shift, self.add_shift, sum, addend, subtract),
        };
        self.wb.apply(v)
    }
}

impl DotPlan {
    /// The prepared `i64` path with the short write-back for dots of up to `n_max` terms and
    /// `rounding`, if [`DotPlan::takes_short_write_back`]`(n_max)` (so [`DotPlan::takes_i64`]:
    /// 32-bit operand words) and the output words have at most 32 bits; `None` otherwise.
    pub fn short_for(&self, n_max: usize, rounding: Rounding) -> Option<ShortDot> {
        let out = self.shape.out;
        if !self.takes_short_write_back(n_max) || out.word_bits > 32 {
            return None;
        }
        Some(ShortDot {
            add_mul: if self.add_mul_ok { 1 << self.shape.add_shift } else { 0 },
            prod_shift: self.shape.prod_shift,
            add_shift: self.shape.add_shift,
            wb: WriteBack::new(self.shift, out, rounding),
        })
    }
}

/// A multiply by one reciprocal on the short path ([`scale_raw`] with 32-bit words and a right
/// shift in 1..=62), prepared for the scales of a column (one pivot, one pair of formats, one
/// rounding), with a [`WriteBack`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ShortScale {
    mantissa: i32,
    wb: WriteBack,
}

impl ShortScale {
    /// `None` unless `num_fmt`, `out` and the mantissa fit 32 bits and the write-back's right
    /// shift `F_num + inv.frac_bits - F_out` is in 1..=62.
    pub fn new(num_fmt: QFormat, inv: Recip, out: QFormat, rounding: Rounding) -> Option<ShortScale> {
        let mantissa = i32::try_from(inv.mantissa).ok()?;
        let s = (num_fmt.frac_bits + inv.frac_bits) as i64 - out.frac_bits as i64;
        if num_fmt.word_bits > 32 || out.word_bits > 32 || !(1..=62).contains(&s) {
            return None;
        }
        Some(ShortScale { mantissa, wb: WriteBack::new(s as u32, out, rounding) })
    }

    /// [`scale_raw`] of a raw `num` of the prepared format: the same `(raw, saturated)`.
    #[inline(always)]
    pub fn apply(&self, num: i32) -> (i32, bool) {
        // |num mantissa| <= 2^62, as in scale_raw's fast path.
        self.wb.apply(i64::from(num) * i64::from(self.mantissa))
    }
}

/// qformat Q4 with saturation for `|v| <= 2^62` and a right shift `1 <= shift <= 62`, by its
/// hardware formula: `(v + 2^(shift-1) - [v < 0]) >>> shift` (Nearest) or `v >>> shift`
/// (Truncate), then the range check against `[min, max]`; `half_minus_one = 2^(shift-1) - 1`.
/// Equal to `requantize_i64(v, shift + F_out, out, rounding, Saturate)` under those bounds.
#[inline(always)]
fn short_write_back(v: i64, shift: u32, half_minus_one: i64, min: i64, max: i64, rounding: Rounding) -> (i64, bool) {
    let bias = match rounding {
        Rounding::Truncate => 0,
        Rounding::Nearest => half_minus_one + (v >= 0) as i64,
    };
    let r = (v + bias) >> shift;
    if min <= r && r <= max {
        (r, false)
    } else {
        (if v < 0 { min } else { max }, true)
    }
}

/// Floor square root of a pivot (qformat Q7): `None` when x is not positive or its root is 0
/// (not positive definite in the working precision); saturates (flagged) on overflow.
pub fn sqrt_raw(x: i64, x_fmt: QFormat, out: QFormat) -> Option<(i64, bool)> {
    if x <= 0 {
        return None;
    }
    match qformat::sqrt_floor(x, x_fmt, out) {
        Ok(0) => None,
        Ok(r) => Some((r, false)),
        Err(_) => Some((out.max_raw(), true)),
    }
}

/// Normalised reciprocal: for x > 0 with bit length b in format (W, F_x), the exponent is
/// e = b - 1 - F_x and the mantissa `recip_floor(x, x_fmt, QFormat(W, W - 2 + e))` (qformat
/// Q8), so it lies in (2^(W-3), 2^(W-2)]: full precision whatever the pivot's size. In hardware
/// e is a leading-zero count and shifts the write-back of [`scale_raw`].
pub fn recip_raw(x: i64, x_fmt: QFormat) -> Option<Recip> {
    if x <= 0 {
        return None;
    }
    let b = 64 - x.leading_zeros() as i32;
    let w = x_fmt.word_bits;
    let fmt = QFormat::new(w, w as i32 - 2 + b - 1 - x_fmt.frac_bits).ok()?;
    let mantissa = qformat::recip_floor(x, x_fmt, fmt).ok()?;
    Some(Recip { mantissa, frac_bits: fmt.frac_bits })
}

/// `round_out(num * inv)`: the multiply by a reciprocal that ends every division.
pub fn scale_raw(num: i64, num_fmt: QFormat, inv: Recip, out: QFormat, rounding: Rounding) -> (i64, bool) {
    let from = num_fmt.frac_bits + inv.frac_bits;
    match (i32::try_from(num), i32::try_from(inv.mantissa)) {
        // Words of at most 32 bits: the product fits an i64 (the fast path, bit-equal).
        // |a b| <= 2^62; the short write-back where the shift allows it (bit-equal too).
        (Ok(a), Ok(b)) => {
            let p = i64::from(a) * i64::from(b);
            let s = from as i64 - out.frac_bits as i64;
            if (1..=62).contains(&s) {
                short_write_back(p, s as u32, (1i64 << (s - 1)) - 1, out.min_raw(), out.max_raw(), rounding)
            } else {
                qformat::requantize_i64(p, from, out, rounding, Overflow::Saturate)
            }
        }
        _ => qformat::requantize(qformat::mul_exact(num, inv.mantissa), from, out, rounding, Overflow::Saturate),
    }
}

impl Arith for FixedArith {
    type V = i64;

    fn input(&mut self, buf: Buf, v: f64) -> i64 {
        // Host values are finite (the host checks); a NaN would be a host bug, not input.
        let (raw, over) = self.fmt(buf).from_f64(v, self.rounding).unwrap_or((0, true));
        if over {
            self.saturated(buf);
        }
        raw
    }

    fn value(&self, buf: Buf, v: i64) -> f64 {
        self.fmt(buf).to_f64(v)
    }

    fn dot(&mut self, out: Buf, dst: i64, addend: Option<(Buf, i64)>, a: Buf, b: Buf, terms: &[(i64, i64)], subtract: bool) -> i64 {
        self.dot_iter(out, dst, addend, a, b, terms.iter().copied(), subtract)
    }

    fn dot_iter<I>(&mut self, out: Buf, _dst: i64, addend: Option<(Buf, i64)>, a: Buf, b: Buf, terms: I, subtract: bool) -> i64
    where
        I: ExactSizeIterator<Item = (i64, i64)>,
    {
        let rounding = self.rounding;
        let (raw, flags) = self.plan(out, a, b, addend.map(|(buf, _)| buf)).dot(rounding, addend.map(|(_, v)| v), terms, subtract);
        if flags.acc_overflow {
            self.stats.acc_overflows += 1;
        }
        if flags.saturated {
            self.saturated(out);
        }
        raw
    }

    /// On the words (`decide_words`) where every S and nu word is exact in an `f64` (at most
    /// 53 bits), so the decision is `decide`'s on their values.
    fn gate_decision<S: Fn(usize, usize) -> i64>(
        &self,
        s: S,
        nu: &[i64; N_MEAS],
        rows: usize,
        th: &crate::gate::Thresholds,
    ) -> Option<crate::gate::Decision> {
        let (fs, fnu) = (self.fmt(Buf::S), self.fmt(Buf::Nu));
        (fs.word_bits <= 53 && fnu.word_bits <= 53).then(|| crate::gate::decide_words(th, rows, s, fs.frac_bits, |r| nu[r], fnu.frac_bits))
    }

    fn predict_phase(&mut self, mem: &mut Memory<i64, Recip>, macs: &mut MacCounts) -> bool {
        self.predict_kernel(mem, macs)
    }

    fn innovation_phase(&mut self, mem: &mut Memory<i64, Recip>, rows: usize, macs: &mut MacCounts) -> bool {
        self.innovation_kernel(mem, rows, macs)
    }

    fn finish_phase(
        &mut self,
        mem: &mut Memory<i64, Recip>,
        rows: usize,
        form: UpdateForm,
        macs: &mut MacCounts,
    ) -> Option<Result<(), ProgramError>> {
        self.finish_kernel(mem, rows, form, macs)
    }

    fn sqrt(&mut self, out: Buf, _dst: i64, x_buf: Buf, x: i64) -> Option<i64> {
        let (r, sat) = sqrt_raw(x, self.fmt(x_buf), self.fmt(out))?;
        if sat {
            self.saturated(out);
        }
        Some(r)
    }

    type R = Recip;

    fn recip(&mut self, _dst: Recip, x_buf: Buf, x: i64) -> Option<Recip> {
        recip_raw(x, self.fmt(x_buf))
    }

    fn scale(&mut self, out: Buf, _dst: i64, num_buf: Buf, num: i64, inv: Recip) -> i64 {
        let (raw, over) = scale_raw(num, self.fmt(num_buf), inv, self.fmt(out), self.rounding);
        if over {
            self.saturated(out);
        }
        raw
    }
}
