//! Fast write-backs for the per-step conversions of [`crate::filter`] (A~, H~, nu~, x + D dx~):
//! `qformat::requantize_i64` with `Overflow::Saturate`, bit for bit, with the shift and the
//! target's range worked out once per buffer instead of once per word.
//!
//! On the Cortex-M3 the generic `requantize_i64` spends ~60 instructions per word on deriving
//! the shift, the format's range and the rounding from runtime values; [`Target::convert`]
//! spends ~15 (an `i64` shift by a per-word amount, the rounding increment, two compares).

use crate::qformat::{requantize_i64, Overflow, QFormat, Rounding};

/// A write-back target: a format and a rounding, with the format's range precomputed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Target {
    pub to: QFormat,
    pub rounding: Rounding,
    min: i64,
    max: i64,
}

impl Target {
    pub fn new(to: QFormat, rounding: Rounding) -> Target {
        Target { to, rounding, min: to.min_raw(), max: to.max_raw() }
    }

    /// `requantize_i64(v, from_frac, self.to, self.rounding, Overflow::Saturate)`, bit for bit.
    #[inline]
    pub fn requantize(&self, v: i64, from_frac: i32) -> (i64, bool) {
        self.convert(v, from_frac - self.to.frac_bits)
    }

    /// The same with the shift `s = from_frac - to.frac_bits` given.
    #[inline]
    pub fn convert(&self, v: i64, s: i32) -> (i64, bool) {
        let r = if (2..=62).contains(&s) && v != i64::MIN {
            match self.rounding {
                // Half away from zero: (v + 2^(s-1) - [v < 0]) >> s, without the add's overflow.
                Rounding::Nearest => (((v - i64::from(v < 0)) >> (s - 1)) + 1) >> 1,
                Rounding::Truncate => v >> s,
            }
        } else if (-62..=0).contains(&s) {
            let k = -s;
            let t = v << k;
            if t >> k != v {
                return self.saturate(v);
            }
            t
        } else {
            return requantize_i64(v, s + self.to.frac_bits, self.to, self.rounding, Overflow::Saturate);
        };
        if r < self.min || r > self.max {
            self.saturate(v)
        } else {
            (r, false)
        }
    }

    #[cold]
    fn saturate(&self, v: i64) -> (i64, bool) {
        (if v < 0 { self.min } else { self.max }, true)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic stream of i64 values of every magnitude (xorshift, shifted).
    fn values() -> impl Iterator<Item = i64> {
        let mut s = 0x9e37_79b9_7f4a_7c15u64;
        (0..20_000).map(move |i| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            let v = (s as i64) >> (i % 64);
            match i % 97 {
                0 => i64::MIN,
                1 => i64::MAX,
                2 => -(1 << (i % 63)),
                3 => 1 << (i % 63),
                4 => (1 << (i % 62)) + (1 << (i % 62) >> 1) * if i % 2 == 0 { 1 } else { -1 },
                _ => v,
            }
        })
    }

    /// `convert` is `requantize_i64` with `Saturate`, bit for bit, for every shift, rounding
    /// and a range of word widths, including ties and the edges.
    #[test]
    fn convert_is_requantize_i64() {
        for (n, v) in values().enumerate() {
            let word_bits = [8, 16, 26, 31, 32, 48, 64][n % 7];
            let frac = (n as i32 % 90) - 30;
            let to = QFormat::new(word_bits, frac).unwrap();
            for rounding in [Rounding::Nearest, Rounding::Truncate] {
                let t = Target::new(to, rounding);
                for from in [frac - 70, frac - 63, frac - 3, frac, frac + 1, frac + 2, frac + 17, frac + 31, frac + 32, frac + 62, frac + 63, frac + 80] {
                    let want = requantize_i64(v, from, to, rounding, Overflow::Saturate);
                    assert_eq!(t.requantize(v, from), want, "v={v} from={from} to={to:?} {rounding:?}");
                }
            }
        }
    }
}
