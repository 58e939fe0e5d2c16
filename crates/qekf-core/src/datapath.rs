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

    fn dot(&mut self, out: Buf, addend: Option<(Buf, i64)>, a: Buf, b: Buf, terms: &[(i64, i64)], subtract: bool) -> i64 {
        let prod_frac = self.fmt(a).frac_bits + self.fmt(b).frac_bits;
        let add_frac = addend.map(|(buf, _)| self.fmt(buf).frac_bits);
        // The accumulator takes the finer of the two binary points; both align by exact left
        // shifts, so nothing is rounded before the write-back.
        let acc_frac = add_frac.map_or(prod_frac, |f| f.max(prod_frac));
        let mut acc = Accumulator::new(MODEL_ACC_BITS, acc_frac);
        if let (Some((_, v)), Some(f)) = (addend, add_frac) {
            acc.add((v as i128) << (acc_frac - f));
        }
        let shift = acc_frac - prod_frac;
        for &(x, y) in terms {
            let p = qformat::mul_exact(x, y) << shift;
            acc.add(if subtract { -p } else { p });
        }
        if acc.overflowed() {
            self.stats.acc_overflows += 1;
        }
        let (raw, over) = acc.write_back(self.fmt(out), self.rounding, Overflow::Saturate);
        if over {
            self.saturated(out);
        }
        raw
    }

    fn sqrt(&mut self, out: Buf, x_buf: Buf, x: i64) -> Option<i64> {
        if x <= 0 {
            return None;
        }
        match qformat::sqrt_floor(x, self.fmt(x_buf), self.fmt(out)) {
            Ok(0) => None,
            Ok(r) => Some(r),
            Err(_) => {
                self.saturated(out);
                Some(self.fmt(out).max_raw())
            }
        }
    }

    type R = Recip;

    /// Normalised reciprocal: for x with bit length b in format (W, F_x), the exponent is
    /// e = b - 1 - F_x and the mantissa `recip_floor(x, x_fmt, QFormat(W, W - 2 + e))`, so the
    /// mantissa lies in (2^(W-3), 2^(W-2)]: full precision whatever the pivot's size. In
    /// hardware the exponent is a leading-zero count and shifts the write-back of `scale`.
    fn recip(&mut self, x_buf: Buf, x: i64) -> Option<Recip> {
        if x <= 0 {
            return None;
        }
        let xf = self.fmt(x_buf);
        let b = 64 - x.leading_zeros() as i32;
        let w = xf.word_bits;
        let fmt = QFormat::new(w, w as i32 - 2 + b - 1 - xf.frac_bits).ok()?;
        let mantissa = qformat::recip_floor(x, xf, fmt).ok()?;
        Some(Recip { mantissa, frac_bits: fmt.frac_bits })
    }

    fn scale(&mut self, out: Buf, num_buf: Buf, num: i64, inv: Recip) -> i64 {
        let from = self.fmt(num_buf).frac_bits + inv.frac_bits;
        let (raw, over) = qformat::requantize(qformat::mul_exact(num, inv.mantissa), from, self.fmt(out), self.rounding, Overflow::Saturate);
        if over {
            self.saturated(out);
        }
        raw
    }
}
