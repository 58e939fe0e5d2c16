//! The bit-exact datapath of the coprocessor: the [`Arith`] the hot-spot program runs on in
//! fixed point. Every word is in its buffer's [`QFormat`]; products and accumulation are exact
//! (qformat Q2, Q3), each written element is requantized once (Q4) with the plan's rounding and
//! saturation; square roots are floor roots (Q7), reciprocals normalised floor reciprocals (Q8).

use crate::program::{Arith, Buf};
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
#[derive(Debug, Clone)]
pub struct FixedArith {
    /// Indexed by `Buf as usize`.
    pub formats: [QFormat; Buf::COUNT],
    pub rounding: Rounding,
    pub stats: FixedStats,
}

impl FixedArith {
    pub fn new(formats: [QFormat; Buf::COUNT], rounding: Rounding) -> Self {
        FixedArith { formats, rounding, stats: FixedStats::default() }
    }

    pub fn fmt(&self, b: Buf) -> QFormat {
        self.formats[b as usize]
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
pub fn dot_raw(shape: DotShape, rounding: Rounding, addend: Option<i64>, terms: impl Iterator<Item = (i64, i64)>, subtract: bool) -> (i64, WriteFlags) {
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
        (Ok(a), Ok(b)) => qformat::requantize_i64(i64::from(a) * i64::from(b), from, out, rounding, Overflow::Saturate),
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

    fn dot(&mut self, out: Buf, _dst: i64, addend: Option<(Buf, i64)>, a: Buf, b: Buf, terms: &[(i64, i64)], subtract: bool) -> i64 {
        let shape = DotShape::new(self.fmt(a), self.fmt(b), addend.map(|(buf, _)| self.fmt(buf)), self.fmt(out));
        let (raw, flags) = dot_raw(shape, self.rounding, addend.map(|(_, v)| v), terms.iter().copied(), subtract);
        if flags.acc_overflow {
            self.stats.acc_overflows += 1;
        }
        if flags.saturated {
            self.saturated(out);
        }
        raw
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
