//! Fast write-backs for the per-step conversions of [`crate::filter`] (A~, H~, nu~, x + D dx~):
//! `qformat::requantize_i64` with `Overflow::Saturate`, bit for bit, with the shift and the
//! target's range worked out once per buffer instead of once per word.
//!
//! On the Cortex-M3 the generic `requantize_i64` spends ~60 instructions per word on deriving
//! the shift, the format's range and the rounding from runtime values; [`Target::convert`]
//! spends ~15 (an `i64` shift by a per-word amount, the rounding increment, two compares).
//!
//! [`Narrow`] is the same conversion for words of at most 30 bits with the shift fixed when
//! the filter is built (formats are fixed per plan): the result is computed in 32-bit halves
//! (no `i64` shift by a variable amount, which the Cortex-M3 does in ~8 instructions) and
//! checked against the word range with one unsigned compare.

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

/// [`Target::convert`] for a target of at most 30 bits and a shift in `2..=62` (checked by
/// [`Narrow::shift`] when the tables are built), in 32-bit arithmetic. `NEAREST` must be
/// `rounding == Rounding::Nearest` (the caller dispatches on the plan's rounding once).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Narrow {
    min: i32,
    /// `max - min` (the range check is `(r - min) as u32 <= span`).
    span: u32,
    max: i32,
}

impl Narrow {
    /// The fast conversion into `to`, if its words have at most 30 bits.
    pub fn new(to: QFormat) -> Option<Narrow> {
        (to.word_bits <= 30).then(|| {
            let (min, max) = (to.min_raw() as i32, to.max_raw() as i32);
            Narrow { min, max, span: max.wrapping_sub(min) as u32 }
        })
    }

    /// The shift `from_frac - to_frac` as the fast path takes it, or `None` (use
    /// [`Target::convert`]).
    pub fn shift(from_frac: i32, to_frac: i32) -> Option<u8> {
        let s = from_frac - to_frac;
        (2..=62).contains(&s).then_some(s as u8)
    }

    /// `Target::convert(v, s)` with `2 <= s <= 62` and `|v| < 2^62`.
    #[inline(always)]
    pub fn convert<const NEAREST: bool>(&self, v: i64, s: u32) -> (i64, bool) {
        // Nearest (half away from zero) is (((v - [v < 0]) >> (s - 1)) + 1) >> 1; truncation
        // is v >> s. w = u >> k, k in 1..=62, as an i32 when it fits.
        let (u, k) = if NEAREST { (v - i64::from(v < 0), s - 1) } else { (v, s) };
        let hi = (u >> 32) as i32;
        let w = if k >= 32 {
            hi >> (k - 32)
        } else {
            // u >> k fits an i32 iff bits 31 + k.. of u are all sign: hi >> (k - 1) is 0 or -1.
            if ((hi >> (k - 1)) as u32).wrapping_add(1) > 1 {
                // |u >> k| > 2^31 - 1: |result| >= 2^30, beyond a 30-bit word.
                return self.saturate(v < 0);
            }
            ((u as u32 >> k) | ((hi as u32) << (32 - k))) as i32
        };
        self.check(if NEAREST { (w >> 1) + (w & 1) } else { w }, v < 0)
    }

    /// The same for an `i32` value (no `i32::MIN`: it takes the `i64` path).
    #[inline(always)]
    pub fn convert_i32<const NEAREST: bool>(&self, v: i32, s: u32) -> (i64, bool) {
        if s >= 32 || v == i32::MIN {
            return self.convert::<NEAREST>(v.into(), s);
        }
        let w = if NEAREST { (v - i32::from(v < 0)) >> (s - 1) } else { v >> s };
        self.check(if NEAREST { (w >> 1) + (w & 1) } else { w }, v < 0)
    }

    /// The shift [`Narrow::mul_hi`] takes for the shift `s` (2..=62), if the product's
    /// conversion needs only its high word (s - 1 >= 32 nearest, s >= 32 truncating).
    pub fn hi_shift(s: u8, rounding: Rounding) -> Option<u8> {
        let k = match rounding {
            Rounding::Nearest => s - 1,
            Rounding::Truncate => s,
        };
        k.checked_sub(32)
    }

    /// `convert(m * c, s)` for `0 < m < 2^31`, given `kk = hi_shift(s)`: from the high word of
    /// one multiply-accumulate (sign(m c) = sign(c), so u = m c - (m c < 0) is `SMLAL` onto
    /// c's sign).
    #[inline(always)]
    pub fn mul_hi<const NEAREST: bool>(&self, m: i32, c: i32, kk: u32) -> (i64, bool) {
        let u = if NEAREST { i64::from(c >> 31) + i64::from(m) * i64::from(c) } else { i64::from(m) * i64::from(c) };
        let w = ((u >> 32) as i32) >> kk;
        self.check(if NEAREST { (w >> 1) + (w & 1) } else { w }, c < 0)
    }

    /// `convert(m * c, s)` for `0 < m < 2^31` and a shift whose conversion needs both words
    /// of the product: `k = s - 1` (nearest) or `s` (truncating) in `1..=31`, from one
    /// multiply-accumulate as [`Narrow::mul_hi`] and a funnel shift of its two words.
    #[inline(always)]
    pub fn mul_lo<const NEAREST: bool>(&self, m: i32, c: i32, k: u32) -> (i64, bool) {
        let u = if NEAREST { i64::from(c >> 31) + i64::from(m) * i64::from(c) } else { i64::from(m) * i64::from(c) };
        let hi = (u >> 32) as i32;
        // u >> k fits an i32 iff bits 31 + k.. of u are all sign: hi >> (k - 1) is 0 or -1.
        if ((hi >> (k - 1)) as u32).wrapping_add(1) > 1 {
            // |u >> k| > 2^31 - 1: |result| >= 2^30, beyond a 30-bit word.
            return self.saturate(c < 0);
        }
        let w = ((u as u32 >> k) | ((hi as u32) << (32 - k))) as i32;
        self.check(if NEAREST { (w >> 1) + (w & 1) } else { w }, c < 0)
    }

    /// The code [`Narrow::mul`] takes for the shift `s` (2..=62): [`Narrow::hi_shift`] flagged
    /// [`Narrow::HI`] where the high word suffices, else [`Narrow::mul_lo`]'s shift.
    pub fn mul_code(s: u8, rounding: Rounding) -> u8 {
        match Narrow::hi_shift(s, rounding) {
            Some(kk) => kk | Narrow::HI,
            None => match rounding {
                Rounding::Nearest => s - 1,
                Rounding::Truncate => s,
            },
        }
    }

    /// The flag of a [`Narrow::mul_code`] for the high-word path.
    pub const HI: u8 = 0x80;

    /// `convert(m * c, s)` for `0 < m < 2^31`, given `code = mul_code(s)`: [`Narrow::mul_hi`]
    /// or [`Narrow::mul_lo`] (a word's choice, so a row's words each take the cheaper one).
    #[inline(always)]
    pub fn mul<const NEAREST: bool>(&self, m: i32, c: i32, code: u8) -> (i64, bool) {
        if code & Narrow::HI != 0 {
            self.mul_hi::<NEAREST>(m, c, u32::from(code & 0x3f))
        } else {
            self.mul_lo::<NEAREST>(m, c, u32::from(code))
        }
    }

    #[inline(always)]
    fn check(&self, r: i32, negative: bool) -> (i64, bool) {
        if (r.wrapping_sub(self.min) as u32) > self.span {
            return self.saturate(negative);
        }
        (r.into(), false)
    }

    #[cold]
    fn saturate(&self, negative: bool) -> (i64, bool) {
        ((if negative { self.min } else { self.max }).into(), true)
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
                for from in
                    [frac - 70, frac - 63, frac - 3, frac, frac + 1, frac + 2, frac + 17, frac + 31, frac + 32, frac + 62, frac + 63, frac + 80]
                {
                    let want = requantize_i64(v, from, to, rounding, Overflow::Saturate);
                    assert_eq!(t.requantize(v, from), want, "v={v} from={from} to={to:?} {rounding:?}");
                }
            }
        }
    }

    /// `Narrow::convert` (and `convert_i32` on values that fit an i32) is `Target::convert`,
    /// bit for bit, for every shift it accepts and words of 8 to 30 bits.
    #[test]
    fn narrow_is_convert() {
        let mut checked = 0;
        for (n, v) in values().enumerate() {
            let v = v >> 2; // |v| < 2^62
            let word_bits = [8, 16, 24, 26, 29, 30][n % 6];
            let frac = (n as i32 % 90) - 30;
            let to = QFormat::new(word_bits, frac).unwrap();
            let narrow = Narrow::new(to).unwrap();
            for s in 0..70 {
                let Some(k) = Narrow::shift(frac + s, frac) else {
                    assert!(!(2..=62).contains(&s));
                    continue;
                };
                for rounding in [Rounding::Nearest, Rounding::Truncate] {
                    let want = Target::new(to, rounding).convert(v, s);
                    let (got, got32) = match rounding {
                        Rounding::Nearest => {
                            (narrow.convert::<true>(v, k.into()), i32::try_from(v).ok().map(|w| narrow.convert_i32::<true>(w, k.into())))
                        }
                        Rounding::Truncate => {
                            (narrow.convert::<false>(v, k.into()), i32::try_from(v).ok().map(|w| narrow.convert_i32::<false>(w, k.into())))
                        }
                    };
                    assert_eq!(got, want, "v={v} s={s} to={to:?} {rounding:?}");
                    if let Some(g) = got32 {
                        assert_eq!(g, want, "i32 v={v} s={s} to={to:?} {rounding:?}");
                    }
                    checked += 1;
                }
            }
        }
        assert!(checked > 1_000_000);
        // mul_hi: m c with 0 < m < 2^31, every shift whose conversion reads the high word.
        let mut hi_checked = 0;
        for (n, v) in values().enumerate() {
            let (m, c) = (((v as u64 >> 33) as i32).max(1), (v >> (n % 33)) as i32);
            let to = QFormat::new([8, 18, 26, 30][n % 4], (n as i32 % 50) - 10).unwrap();
            let narrow = Narrow::new(to).unwrap();
            for s in 2..=62u8 {
                for rounding in [Rounding::Nearest, Rounding::Truncate] {
                    let Some(kk) = Narrow::hi_shift(s, rounding) else { continue };
                    let want = Target::new(to, rounding).convert(i64::from(m) * i64::from(c), s.into());
                    let got = match rounding {
                        Rounding::Nearest => narrow.mul_hi::<true>(m, c, kk.into()),
                        Rounding::Truncate => narrow.mul_hi::<false>(m, c, kk.into()),
                    };
                    assert_eq!(got, want, "m={m} c={c} s={s} to={to:?} {rounding:?}");
                    hi_checked += 1;
                }
            }
        }
        assert!(hi_checked > 500_000);
        // mul: every shift, through whichever path its code names.
        let mut paths = [0; 2];
        for (n, v) in values().enumerate().take(8000) {
            let (m, c) = (((v as u64 >> 33) as i32).max(1), (v >> (n % 33)) as i32);
            let to = QFormat::new([8, 18, 26, 30][n % 4], (n as i32 % 50) - 10).unwrap();
            let narrow = Narrow::new(to).unwrap();
            for s in 2..=62u8 {
                for rounding in [Rounding::Nearest, Rounding::Truncate] {
                    let code = Narrow::mul_code(s, rounding);
                    paths[usize::from(code & Narrow::HI != 0)] += 1;
                    let want = Target::new(to, rounding).convert(i64::from(m) * i64::from(c), s.into());
                    let got = match rounding {
                        Rounding::Nearest => narrow.mul::<true>(m, c, code),
                        Rounding::Truncate => narrow.mul::<false>(m, c, code),
                    };
                    assert_eq!(got, want, "m={m} c={c} s={s} to={to:?} {rounding:?}");
                }
            }
        }
        assert!(paths[0] > 200_000 && paths[1] > 200_000, "{paths:?}");
        assert!(Narrow::new(QFormat::new(31, 0).unwrap()).is_none());
    }
}
