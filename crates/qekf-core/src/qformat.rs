//! Fixed-point number formats: the one definition of every fixed-point operation in qekf.
//!
//! The bit-accurate model, the hardware generator (MAC lanes, square root and reciprocal
//! units) and the firmware driver all compute through this module, and generated Verilog
//! must match it bit for bit. The rules below are numbered so that RTL comments can cite
//! them ("qformat Q4").
//!
//! # Semantics
//!
//! **Q1 Words.** A format `QFormat { word_bits: W, frac_bits: F }` is a W-bit two's-complement
//! word, 8 <= W <= 64, whose integer `raw` means the real number `raw * 2^-F`, with
//! -64 <= F <= 126 (F may exceed W or be negative: the binary point may lie outside the
//! word). `raw` lies in `[min_raw, max_raw] = [-2^(W-1), 2^(W-1) - 1]`. One ulp is `2^-F`.
//! The F range keeps every `raw * 2^-F` (|raw| < 2^63) a normal, finite `f64`, and every sum
//! of two F's a valid `i32`.
//!
//! **Q2 Products.** `mul_exact(a, b) = a * b`, exactly (an `i128`); its fraction bits are
//! `F_a + F_b`. Nothing is rounded until write-back (Q4).
//!
//! **Q3 Accumulator.** An accumulator has an explicit width A (1 <= A <= 127) and fraction
//! bits; it holds a value in `[-2^(A-1), 2^(A-1) - 1]`. `add(v)` and `mac(a, b)` (= `add(a*b)`)
//! replace the value by the exact sum reduced modulo 2^A into that range (two's-complement
//! wrap: keep the low A bits, sign-extend). A sticky `overflowed` flag is set exactly when the
//! exact sum lies outside the range; `clear()` zeroes value and flag, `load(v)` is
//! `clear(); add(v)`. Width rule (Q3a): a sum of n products of a W_a-bit and a W_b-bit word
//! never overflows an accumulator of `W_a + W_b + guard_bits_for(n)` bits, where
//! `guard_bits_for(n) = ceil(log2 n)` (0 for n <= 1). Proof: every product lies in
//! `(-2^(W_a+W_b-2), 2^(W_a+W_b-2)]`, so with G = ceil(log2 n) the sum's magnitude is at most
//! `2^(W_a+W_b+G-2)`, which is below `2^(W_a+W_b+G-1) - 1`. (`floor(log2 n)` is the tight
//! minimum; `ceil` spends at most one spare bit and is the rule the hardware uses.)
//! Consequence: for W = 64 words only an accumulator of explicit, smaller width exists.
//!
//! **Q4 Requantize (write-back).** `requantize(v, from_frac, to, rounding, overflow)` is the
//! only step that rounds or overflows. Let `s = from_frac - to.frac_bits`.
//! * s > 0 (drop s bits): `Truncate` is `floor(v / 2^s)`, i.e. an arithmetic shift right
//!   `v >>> s`. `Nearest` is round half away from zero: `floor(v / 2^s + 1/2)` for v >= 0 and
//!   `ceil(v / 2^s - 1/2)` for v < 0; in hardware `(v + 2^(s-1) - [v < 0]) >>> s`, with the
//!   add done one bit wider than v. Any s is allowed (for s >= 128 the quotient's magnitude is
//!   at most 1/2, so Truncate gives 0 or -1 and Nearest gives 0, or -1 for the tie
//!   `v = -2^127, s = 128`).
//! * s <= 0: exact left shift `v * 2^-s` (no rounding).
//!
//! Then the exact shifted-and-rounded integer r is fitted to `to`'s W bits. If r is in
//! `[min_raw, max_raw]` the result is r and the flag is false. Otherwise the flag is true and
//! the result is: `Saturate`, `max_raw` if r > 0 else `min_raw`; `Wrap`, the low W bits of r,
//! sign-extended. Rounding always happens before the overflow check, so e.g. `Nearest` of
//! `max_raw + 1/2` overflows.
//!
//! **Q5 Accumulator write-back.** `Accumulator::write_back(to, ..)` is
//! `requantize(value, acc_frac, to, ..)`; its flag is the requantize flag OR the
//! accumulator's sticky flag (a wrapped accumulator never yields a trusted result).
//!
//! **Q6 Conversion from and to `f64`.** `from_f64(v, rounding)` is `requantize` of the exact
//! value of v (every finite `f64` is `m * 2^e`, with integer m, |m| < 2^53) with `Saturate`;
//! NaN and infinities are an error. `to_f64(raw) = raw * 2^-F`, exact when |raw| < 2^53
//! (otherwise `raw` is rounded to 53 bits, nearest, ties to even, as `raw as f64` does).
//!
//! **Q7 Square root.** `sqrt_floor(x, x_fmt, out)` is `floor(sqrt(x * 2^-F_x))` in units of
//! `out`, exactly: the largest r with `r^2 <= x * 2^(2 F_out - F_x)`. Errors: x outside
//! `x_fmt` (`RawOutOfRange`), x < 0 (`Negative`), result above `out.max_raw` (`Overflow`;
//! never saturates). The hardware runs `sqrt_nonrestoring`: radicand
//! `N = floor(x * 2^(2 F_out - F_x))` (a fixed shift), `Overflow` iff `N >= 4^n`, then
//! `n = W_out - 1` iterations (`sqrt_iterations`) of the non-restoring recurrence (one root
//! bit each; the circuit runs two per clock), with a signed remainder of n + 2 bits.
//!
//! **Q8 Reciprocal.** `recip_floor(x, x_fmt, out)` is `floor(2^(F_x + F_out) / x)`, i.e.
//! `floor(1 / value(x))` in units of `out` (0 when `F_x + F_out < 0`). Errors: x outside
//! `x_fmt`, x <= 0 (`NotPositive`), result above `out.max_raw` (`Overflow`). The hardware runs
//! `recip_restoring`: `Overflow` iff `2^(F_x + F_out) >= x * 2^n`, then `n = W_out - 1`
//! iterations (`recip_iterations`) of restoring division (one quotient bit each; the circuit
//! runs two per clock), with an unsigned remainder of `W_x` bits.
//!
//! **Q9 Error bounds** (when no overflow is reported). Let t be the target's ulp. Truncate
//! and the floor functions (Q7, Q8): `0 <= exact - result < t`. Nearest: `|exact - result| <= t/2`.
//! s <= 0: exact.
//!
//! **Q10 Agreement with the `fixed` crate** (checked by `tests/qformat_vs_fixed.rs`): with
//! Truncate, requantize gives the same bits and overflow flags as `fixed`'s multiplication
//! (`wrapping_mul`, `saturating_mul`, `overflowing_mul`) and fixed-to-fixed conversion
//! (`wrapping_from_num`, `saturating_from_num`); addition matches `wrapping_add` and
//! `saturating_add`; Nearest to `frac_bits = 0` matches `overflowing_round`. `fixed` differs
//! in two places: its float-to-fixed `from_num` rounds ties to even (ours: away from zero),
//! and `saturating_round` saturates to the format's MAX/MIN (which carry fraction bits),
//! not to the largest integer.

use core::fmt;

/// Smallest allowed `word_bits` (Q1).
pub const MIN_WORD_BITS: u32 = 8;
/// Largest allowed `word_bits` (Q1).
pub const MAX_WORD_BITS: u32 = 64;
/// Smallest allowed `frac_bits` (Q1).
pub const MIN_FRAC_BITS: i32 = -64;
/// Largest allowed `frac_bits` (Q1).
pub const MAX_FRAC_BITS: i32 = 126;
/// Largest accumulator width (Q3).
pub const MAX_ACC_BITS: u32 = 127;

/// A two's-complement word of `word_bits` bits meaning `raw * 2^-frac_bits` (Q1).
///
/// Build it with [`QFormat::new`]; the methods assume the Q1 ranges hold.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct QFormat {
    pub word_bits: u32,
    pub frac_bits: i32,
}

/// How dropped fraction bits are rounded (Q4).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Rounding {
    /// Floor: arithmetic shift right.
    Truncate,
    /// Round half away from zero.
    Nearest,
}

/// What happens when a result does not fit the target word (Q4). Both report it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Overflow {
    /// Clamp to `min_raw` / `max_raw`.
    Saturate,
    /// Keep the low W bits, sign-extended.
    Wrap,
}

/// Why a format could not be built or an operation has no result.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum FormatError {
    /// `word_bits` outside `MIN_WORD_BITS..=MAX_WORD_BITS`.
    WordBits(u32),
    /// `frac_bits` outside `MIN_FRAC_BITS..=MAX_FRAC_BITS`.
    FracBits(i32),
    /// NaN or infinity given to `from_f64`.
    NotFinite,
    /// A raw input lies outside its stated format's range.
    RawOutOfRange,
    /// Square root of a negative number.
    Negative,
    /// Reciprocal of zero or a negative number.
    NotPositive,
    /// The result does not fit the output format.
    Overflow,
}

impl fmt::Display for FormatError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            FormatError::WordBits(w) => {
                write!(f, "word_bits {w} outside {MIN_WORD_BITS}..={MAX_WORD_BITS}")
            }
            FormatError::FracBits(b) => {
                write!(f, "frac_bits {b} outside {MIN_FRAC_BITS}..={MAX_FRAC_BITS}")
            }
            FormatError::NotFinite => f.write_str("value is NaN or infinite"),
            FormatError::RawOutOfRange => f.write_str("raw value outside its format's range"),
            FormatError::Negative => f.write_str("square root of a negative number"),
            FormatError::NotPositive => f.write_str("reciprocal of a number <= 0"),
            FormatError::Overflow => f.write_str("result does not fit the output format"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for FormatError {}

impl QFormat {
    /// A format with the Q1 ranges checked.
    pub const fn new(word_bits: u32, frac_bits: i32) -> Result<QFormat, FormatError> {
        if word_bits < MIN_WORD_BITS || word_bits > MAX_WORD_BITS {
            return Err(FormatError::WordBits(word_bits));
        }
        if frac_bits < MIN_FRAC_BITS || frac_bits > MAX_FRAC_BITS {
            return Err(FormatError::FracBits(frac_bits));
        }
        Ok(QFormat { word_bits, frac_bits })
    }

    /// Integer bits including the sign bit: `word_bits - frac_bits` (may be negative).
    pub const fn int_bits(self) -> i32 {
        self.word_bits as i32 - self.frac_bits
    }

    /// `-2^(W-1)`.
    pub const fn min_raw(self) -> i64 {
        i64::MIN >> (64 - self.word_bits)
    }

    /// `2^(W-1) - 1`.
    pub const fn max_raw(self) -> i64 {
        i64::MAX >> (64 - self.word_bits)
    }

    /// Whether `v` is a raw value of this format.
    pub const fn contains(self, v: i128) -> bool {
        self.min_raw() as i128 <= v && v <= self.max_raw() as i128
    }

    /// The low W bits of `v`, sign-extended (the `Wrap` rule of Q4).
    pub const fn wrap(self, v: i128) -> i64 {
        sign_extend(v, self.word_bits) as i64
    }

    /// Q6: `v` in this format; the flag reports saturation. NaN and infinities are an error.
    pub fn from_f64(self, v: f64, rounding: Rounding) -> Result<(i64, bool), FormatError> {
        let (mantissa, exp) = decompose(v)?;
        Ok(requantize(mantissa as i128, -exp, self, rounding, Overflow::Saturate))
    }

    /// Q6: `raw * 2^-F`, exact when |raw| < 2^53.
    pub fn to_f64(self, raw: i64) -> f64 {
        raw as f64 * pow2(-self.frac_bits)
    }

    /// One ulp, `2^-F`.
    pub fn resolution(self) -> f64 {
        pow2(-self.frac_bits)
    }
}

/// `2^k` for -1022 <= k <= 1023, built exactly from its bits.
fn pow2(k: i32) -> f64 {
    debug_assert!((-1022..=1023).contains(&k));
    f64::from_bits(((k + 1023) as u64) << 52)
}

/// A finite `v` as `(m, e)` with `v == m * 2^e` exactly.
fn decompose(v: f64) -> Result<(i64, i32), FormatError> {
    let bits = v.to_bits();
    let biased = ((bits >> 52) & 0x7ff) as i32;
    let fraction = (bits & ((1u64 << 52) - 1)) as i64;
    let (m, e) = match biased {
        0x7ff => return Err(FormatError::NotFinite),
        0 => (fraction, -1074),
        _ => (fraction | 1 << 52, biased - 1075),
    };
    Ok((if v.is_sign_negative() { -m } else { m }, e))
}

/// The low `bits` bits of `v`, sign-extended (1 <= bits <= 128).
const fn sign_extend(v: i128, bits: u32) -> i128 {
    let unused = 128 - bits;
    (v << unused) >> unused
}

/// Q2: the exact product; its fraction bits are the sum of the operands'.
pub fn mul_exact(a: i64, b: i64) -> i128 {
    a as i128 * b as i128
}

/// Q4: the one rounding and overflow step. Returns `(raw, overflowed)`.
pub fn requantize(v: i128, from_frac: i32, to: QFormat, rounding: Rounding, overflow: Overflow) -> (i64, bool) {
    let s = from_frac as i64 - to.frac_bits as i64;
    let (exact, low) = if s > 0 {
        let r = shift_right_round(v, s as u64, rounding);
        (Some(r), r)
    } else {
        shift_left(v, s.unsigned_abs())
    };
    match exact {
        Some(r) if to.contains(r) => (r as i64, false),
        _ => {
            let raw = match overflow {
                Overflow::Saturate if v < 0 => to.min_raw(),
                Overflow::Saturate => to.max_raw(),
                Overflow::Wrap => to.wrap(low),
            };
            (raw, true)
        }
    }
}

/// Q4 for a value that fits an `i64`, in `i64` arithmetic only: the same `(raw, overflowed)`
/// as `requantize(v as i128, from_frac, to, rounding, overflow)`, bit for bit, for every `v`,
/// `from_frac` and valid `to` (`tests/qformat.rs` proves it by proptest and at the edges).
///
/// The fast path of every caller whose value fits 64 bits (the host share's sums, the
/// datapath's write-backs and divisions at W <= 32): on the Cortex-M3 the `i128` path spends
/// most of its ~170 instructions per rounding on 128-bit shifts, masks and compares.
pub fn requantize_i64(v: i64, from_frac: i32, to: QFormat, rounding: Rounding, overflow: Overflow) -> (i64, bool) {
    let s = from_frac as i64 - to.frac_bits as i64;
    // (the exact shifted-and-rounded integer if it fits an i64, its low 64 bits)
    let (exact, low) = if s > 0 {
        let r = shift_right_round_i64(v, s as u64, rounding);
        (Some(r), r)
    } else {
        let k = s.unsigned_abs();
        if v == 0 {
            (Some(0), 0)
        } else if k >= 64 {
            // |v 2^k| >= 2^64: fits no format; its low 64 bits are 0.
            (None, 0)
        } else {
            let low = ((v as u64) << k) as i64;
            (if low >> k == v { Some(low) } else { None }, low)
        }
    };
    match exact {
        Some(r) if to.min_raw() <= r && r <= to.max_raw() => (r, false),
        _ => {
            let raw = match overflow {
                Overflow::Saturate if v < 0 => to.min_raw(),
                Overflow::Saturate => to.max_raw(),
                Overflow::Wrap => {
                    let unused = 64 - to.word_bits;
                    (low << unused) >> unused
                }
            };
            (raw, true)
        }
    }
}

/// `v / 2^s` rounded as Q4 says, for s >= 1, in `i64` (the result always fits).
fn shift_right_round_i64(v: i64, s: u64, rounding: Rounding) -> i64 {
    if s >= 64 {
        // |v / 2^s| <= 1/2, with equality only for v = -2^63, s = 64 (a tie: away from zero).
        return match rounding {
            Rounding::Truncate => v >> 63,
            Rounding::Nearest => -((s == 64 && v == i64::MIN) as i64),
        };
    }
    let floor = v >> s;
    match rounding {
        Rounding::Truncate => floor,
        Rounding::Nearest => {
            let rem = (v as u64) & (u64::MAX >> (64 - s)); // v - floor * 2^s
            let half = 1u64 << (s - 1);
            let up = rem > half || (rem == half && v >= 0);
            floor + up as i64
        }
    }
}

/// `v / 2^s` rounded as Q4 says, for s >= 1.
fn shift_right_round(v: i128, s: u64, rounding: Rounding) -> i128 {
    if s > 128 {
        // |v / 2^s| <= 1/4: floor is 0 or -1, nearest is 0.
        return match rounding {
            Rounding::Truncate => v >> 127,
            Rounding::Nearest => 0,
        };
    }
    let floor = v >> s.min(127); // for s = 128, v >> 127 is floor(v / 2^128) too
    match rounding {
        Rounding::Truncate => floor,
        Rounding::Nearest => {
            let rem = (v as u128) & (u128::MAX >> (128 - s)); // v - floor * 2^s
            let half = 1u128 << (s - 1);
            let up = rem > half || (rem == half && v >= 0);
            floor + up as i128
        }
    }
}

/// `v * 2^k`: `(Some(exact) if it fits an i128, low 128 bits)`.
fn shift_left(v: i128, k: u64) -> (Option<i128>, i128) {
    if v == 0 {
        return (Some(0), 0);
    }
    if k >= 128 {
        return (None, 0);
    }
    let low = v << k;
    (if low >> k == v { Some(low) } else { None }, low)
}

/// Q3a: `ceil(log2(terms))` guard bits (0 for `terms <= 1`).
pub const fn guard_bits_for(terms: u32) -> u32 {
    if terms <= 1 {
        0
    } else {
        u32::BITS - (terms - 1).leading_zeros()
    }
}

/// A wrapping accumulator of explicit width with a sticky overflow flag (Q3, Q5).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Accumulator {
    width_bits: u32,
    frac_bits: i32,
    value: i128,
    overflowed: bool,
}

impl Accumulator {
    /// A cleared accumulator. Panics unless `1 <= width_bits <= MAX_ACC_BITS`.
    pub const fn new(width_bits: u32, frac_bits: i32) -> Accumulator {
        assert!(width_bits >= 1 && width_bits <= MAX_ACC_BITS, "accumulator width must be 1..=127 bits");
        Accumulator { width_bits, frac_bits, value: 0, overflowed: false }
    }

    /// The Q3a accumulator for sums of `terms` products of an `a` word and a `b` word:
    /// width `W_a + W_b + guard_bits_for(terms)`, fraction bits `F_a + F_b`. Panics if that
    /// width exceeds `MAX_ACC_BITS`.
    pub const fn for_products(a: QFormat, b: QFormat, terms: u32) -> Accumulator {
        let width = a.word_bits + b.word_bits + guard_bits_for(terms);
        Accumulator::new(width, a.frac_bits + b.frac_bits)
    }

    /// Zero the value and the flag.
    pub fn clear(&mut self) {
        self.value = 0;
        self.overflowed = false;
    }

    /// `clear(); add(v)`.
    pub fn load(&mut self, v: i128) {
        self.clear();
        self.add(v);
    }

    /// `add(a * b)`.
    pub fn mac(&mut self, a: i64, b: i64) {
        self.add(mul_exact(a, b));
    }

    /// `value += v` modulo 2^width; the flag sticks if the exact sum left the range.
    pub fn add(&mut self, v: i128) {
        let exact = self.value.checked_add(v);
        let wrapped = sign_extend(self.value.wrapping_add(v), self.width_bits);
        self.overflowed |= exact != Some(wrapped);
        self.value = wrapped;
    }

    pub fn value(&self) -> i128 {
        self.value
    }

    pub fn overflowed(&self) -> bool {
        self.overflowed
    }

    pub fn frac_bits(&self) -> i32 {
        self.frac_bits
    }

    pub fn width_bits(&self) -> u32 {
        self.width_bits
    }

    /// Q5: requantize the value; the flag includes the sticky accumulator flag.
    pub fn write_back(&self, to: QFormat, rounding: Rounding, overflow: Overflow) -> (i64, bool) {
        let (raw, overflowed) = requantize(self.value, self.frac_bits, to, rounding, overflow);
        (raw, overflowed || self.overflowed)
    }
}

fn check_raw(x: i64, x_fmt: QFormat) -> Result<(), FormatError> {
    if x_fmt.contains(x as i128) {
        Ok(())
    } else {
        Err(FormatError::RawOutOfRange)
    }
}

/// Q7: `floor(sqrt(value(x)))` in `out` units, exactly (reference; see `sqrt_nonrestoring`).
pub fn sqrt_floor(x: i64, x_fmt: QFormat, out: QFormat) -> Result<i64, FormatError> {
    check_raw(x, x_fmt)?;
    if x < 0 {
        return Err(FormatError::Negative);
    }
    let e = 2 * out.frac_bits as i64 - x_fmt.frac_bits as i64;
    // The radicand N = floor(x 2^e) in a u64 when it fits: r^2 <= x 2^e iff r^2 <= N, so the
    // result is isqrt(N) unless that exceeds `max_raw` (the bisection below, exactly).
    let radicand = if e >= 0 {
        (e < 64 && (x as u64).leading_zeros() as i64 >= e).then(|| (x as u64) << e)
    } else {
        Some(if e <= -64 { 0 } else { (x as u64) >> e.unsigned_abs() })
    };
    if let Some(n) = radicand {
        let r = n.isqrt();
        return if r > out.max_raw() as u64 { Err(FormatError::Overflow) } else { Ok(r as i64) };
    }
    let fits = |r: u64| square_at_most(r, x as u64, e);
    let top = out.max_raw() as u64;
    if fits(top + 1) {
        return Err(FormatError::Overflow);
    }
    // Largest r in [0, top] with fits(r), by bisection: fits(lo) holds, fits(hi + 1) fails.
    let (mut lo, mut hi) = (0u64, top);
    while lo < hi {
        let mid = lo + (hi - lo).div_ceil(2);
        if fits(mid) {
            lo = mid;
        } else {
            hi = mid - 1;
        }
    }
    Ok(lo as i64)
}

/// `r^2 <= x * 2^e`, exactly (r <= 2^63, so r^2 <= 2^126).
fn square_at_most(r: u64, x: u64, e: i64) -> bool {
    let sq = r as u128 * r as u128;
    if e >= 0 {
        let len = (u64::BITS - x.leading_zeros()) as i64;
        // x 2^e >= 2^127 exceeds every r^2; otherwise it fits a u128.
        x != 0 && len + e >= 128 || sq <= (x as u128) << e.min(127)
    } else {
        // r^2 2^k <= x  <=>  r^2 <= floor(x / 2^k)
        let k = e.unsigned_abs();
        sq <= if k >= 64 { 0 } else { (x >> k) as u128 }
    }
}

/// Q7: clocks (root bits) of the square-root unit writing to `out`.
pub const fn sqrt_iterations(out: QFormat) -> u32 {
    out.word_bits - 1
}

/// Q7: the non-restoring square root the hardware runs; equals `sqrt_floor`.
pub fn sqrt_nonrestoring(x: i64, x_fmt: QFormat, out: QFormat) -> Result<i64, FormatError> {
    check_raw(x, x_fmt)?;
    if x < 0 {
        return Err(FormatError::Negative);
    }
    let n = sqrt_iterations(out);
    let e = 2 * out.frac_bits as i64 - x_fmt.frac_bits as i64;
    let radicand = radicand(x as u64, e, 2 * n).ok_or(FormatError::Overflow)?;
    let (mut q, mut r) = (0i128, 0i128); // root so far, signed remainder
    for i in (0..n).rev() {
        let pair = ((radicand >> (2 * i)) & 3) as i128;
        r = if r >= 0 { 4 * r + pair - (4 * q + 1) } else { 4 * r + pair + (4 * q + 3) };
        q = 2 * q + (r >= 0) as i128;
    }
    Ok(q as i64)
}

/// `floor(x * 2^e)` if it is below `2^bits` (bits <= 126), else None.
fn radicand(x: u64, e: i64, bits: u32) -> Option<u128> {
    let n = if e >= 0 {
        let len = u64::BITS - x.leading_zeros();
        if x != 0 && e as u64 + len as u64 > bits as u64 {
            return None;
        }
        (x as u128) << e.min(127)
    } else {
        let k = e.unsigned_abs();
        if k >= 64 {
            0
        } else {
            (x >> k) as u128
        }
    };
    if n >> bits == 0 {
        Some(n)
    } else {
        None
    }
}

/// Q8: `floor(2^(F_x + F_out) / x)`, exactly (reference; see `recip_restoring`).
pub fn recip_floor(x: i64, x_fmt: QFormat, out: QFormat) -> Result<i64, FormatError> {
    check_raw(x, x_fmt)?;
    if x <= 0 {
        return Err(FormatError::NotPositive);
    }
    let e = x_fmt.frac_bits as i64 + out.frac_bits as i64;
    if e < 0 {
        return Ok(0);
    }
    if e >= 128 {
        return Err(FormatError::Overflow); // quotient >= 2^128 / 2^63
    }
    // In u64 where 2^e fits (the same quotient; a 64-bit division is far cheaper on 32-bit cores).
    let q = if e < 64 { ((1u64 << e) / x as u64) as u128 } else { (1u128 << e) / x as u128 };
    if q > out.max_raw() as u128 {
        return Err(FormatError::Overflow);
    }
    Ok(q as i64)
}

/// Q8: clocks (quotient bits) of the reciprocal unit writing to `out`.
pub const fn recip_iterations(out: QFormat) -> u32 {
    out.word_bits - 1
}

/// Q8: the restoring division the hardware runs; equals `recip_floor`.
pub fn recip_restoring(x: i64, x_fmt: QFormat, out: QFormat) -> Result<i64, FormatError> {
    check_raw(x, x_fmt)?;
    if x <= 0 {
        return Err(FormatError::NotPositive);
    }
    let e = x_fmt.frac_bits as i64 + out.frac_bits as i64;
    if e < 0 {
        return Ok(0);
    }
    let n = recip_iterations(out) as i64;
    let d = x as u128;
    // Dividend 2^e. Overflow iff 2^e >= d 2^n; else the remainder starts at floor(2^e / 2^n).
    let mut rem = 0u128;
    if e >= n {
        let k = e - n;
        if k >= 63 || d <= 1u128 << k {
            return Err(FormatError::Overflow);
        }
        rem = 1u128 << k;
    }
    let mut q = 0i64;
    for i in (0..n).rev() {
        rem = 2 * rem + (i == e) as u128; // shift in dividend bit i
        let bit = rem >= d;
        if bit {
            rem -= d;
        }
        q = 2 * q + bit as i64;
    }
    Ok(q)
}
