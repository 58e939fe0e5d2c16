//! Q10: `qekf_core::qformat` against the `fixed` crate, bit for bit.
//!
//! For each format `fixed` has, addition, multiplication, rounding to an integer and
//! conversions must give the same bits and overflow flags as `requantize` with the rounding
//! the semantics name (Truncate for `fixed`'s multiplication and conversions, Nearest for its
//! `round`). Two documented differences are pinned down too: `fixed`'s float conversion rounds
//! ties to even, and its `saturating_round` saturates to MAX/MIN rather than to an integer.

use fixed::types::{I16F16, I16F48, I24F8, I32F32, I8F24};
use proptest::prelude::*;
use qekf_core::qformat::*;
use Overflow::{Saturate, Wrap};
use Rounding::{Nearest, Truncate};

fn q(word_bits: u32, frac_bits: i32) -> QFormat {
    QFormat::new(word_bits, frac_bits).unwrap()
}

/// Raw bits with log-uniform magnitudes, so that products overflow only some of the time.
macro_rules! raw_strategy {
    ($Bits:ty) => {
        (any::<$Bits>(), 0..<$Bits>::BITS).prop_map(|(v, sh)| v >> sh)
    };
}

/// The operations of one `fixed` format against ours.
macro_rules! same_format {
    ($name:ident, $Fix:ty, $Bits:ty) => {
        mod $name {
            use super::*;

            const W: u32 = <$Bits>::BITS;
            const F: i32 = <$Fix>::FRAC_NBITS as i32;

            fn fmt() -> QFormat {
                q(W, F)
            }

            fn fix(raw: $Bits) -> $Fix {
                <$Fix>::from_bits(raw)
            }

            fn bits(x: $Fix) -> i64 {
                x.to_bits() as i64
            }

            proptest! {
                #[test]
                fn add(a in raw_strategy!($Bits), b in raw_strategy!($Bits)) {
                    let sum = a as i128 + b as i128;
                    let (wrapped, w_over) = requantize(sum, F, fmt(), Truncate, Wrap);
                    let (saturated, s_over) = requantize(sum, F, fmt(), Truncate, Saturate);
                    let (f_wrapped, f_over) = fix(a).overflowing_add(fix(b));
                    prop_assert_eq!((wrapped, w_over), (bits(f_wrapped), f_over));
                    prop_assert_eq!(wrapped, bits(fix(a).wrapping_add(fix(b))));
                    prop_assert_eq!((saturated, s_over), (bits(fix(a).saturating_add(fix(b))), f_over));
                }

                #[test]
                fn mul(a in raw_strategy!($Bits), b in raw_strategy!($Bits)) {
                    let product = mul_exact(a as i64, b as i64);
                    let (wrapped, w_over) = requantize(product, 2 * F, fmt(), Truncate, Wrap);
                    let (saturated, s_over) = requantize(product, 2 * F, fmt(), Truncate, Saturate);
                    let (f_wrapped, f_over) = fix(a).overflowing_mul(fix(b));
                    prop_assert_eq!((wrapped, w_over), (bits(f_wrapped), f_over));
                    prop_assert_eq!(wrapped, bits(fix(a).wrapping_mul(fix(b))));
                    prop_assert_eq!((saturated, s_over), (bits(fix(a).saturating_mul(fix(b))), f_over));
                }

                /// Round to integer: Nearest to frac 0 (then back to F) equals `overflowing_round`.
                #[test]
                fn round(a in raw_strategy!($Bits)) {
                    let int_fmt = q(W - F as u32, 0);
                    let (n, over) = requantize(a as i128, F, int_fmt, Nearest, Wrap);
                    let (back, back_over) = requantize(n as i128, 0, fmt(), Truncate, Wrap);
                    prop_assert!(!back_over);
                    let (f_round, f_over) = fix(a).overflowing_round();
                    prop_assert_eq!((back, over), (bits(f_round), f_over));
                    if !over {
                        prop_assert_eq!(back, bits(fix(a).round()));
                    }
                    // Only positive values can overflow (MAX rounds up); `fixed` then saturates
                    // to MAX, which is not an integer, and we to the largest integer.
                    let saturated = fix(a).saturating_round();
                    if over {
                        prop_assert_eq!(saturated, <$Fix>::MAX);
                        let (ours, _) = requantize(a as i128, F, int_fmt, Nearest, Saturate);
                        let ours = requantize(ours as i128, 0, fmt(), Truncate, Wrap).0;
                        prop_assert_eq!(ours, bits(<$Fix>::MAX) & !((1 << F) - 1));
                    } else {
                        prop_assert_eq!(bits(saturated), back);
                    }
                }

                /// `int()` (the integer part) is Truncate to frac 0.
                #[test]
                fn int_part(a in raw_strategy!($Bits)) {
                    let (n, over) = requantize(a as i128, F, q(W - F as u32, 0), Truncate, Wrap);
                    prop_assert!(!over);
                    prop_assert_eq!(requantize(n as i128, 0, fmt(), Truncate, Wrap), (bits(fix(a).int()), false));
                }

                #[test]
                fn to_f64(a in raw_strategy!($Bits)) {
                    prop_assert_eq!(fmt().to_f64(a as i64), fix(a).to_num::<f64>());
                }

                /// `from_num(f64)` agrees with our Nearest except on exact ties, where `fixed`
                /// rounds to even and we round away from zero.
                #[test]
                fn from_f64(a in raw_strategy!($Bits), kind in 0..3u8, u in 0.0..1.0f64) {
                    let res = fmt().resolution();
                    let v = match kind {
                        0 => a as f64 * res,                       // on the grid
                        1 => (2.0 * a as f64 + 1.0) * res / 2.0,   // a tie (if exact)
                        _ => (a as f64 + u) * res * 1.5,           // anywhere, some overflow
                    };
                    let (ours, over) = fmt().from_f64(v, Nearest).unwrap();
                    let (theirs, f_over) = <$Fix>::overflowing_from_num(v);
                    let saturated = bits(<$Fix>::saturating_from_num(v));
                    let doubled = v / res * 2.0; // exact: a power-of-two scaling
                    let tie = doubled.fract() == 0.0 && doubled.rem_euclid(2.0) == 1.0;
                    if tie {
                        // ours is away from zero, theirs the even neighbour (flags may differ
                        // only at MIN - 1/2, which is not generated).
                        prop_assert_eq!(over, f_over);
                        if !over {
                            prop_assert_eq!(ours as f64 * res, v + v.signum() * res / 2.0);
                            prop_assert_eq!(bits(theirs) % 2, 0);
                            prop_assert!((ours - bits(theirs)).abs() <= 1);
                        }
                    } else {
                        prop_assert_eq!(over, f_over);
                        prop_assert_eq!(ours, saturated);
                        if !over {
                            prop_assert_eq!(ours, bits(theirs));
                        }
                    }
                    let (t, t_over) = fmt().from_f64(v, Truncate).unwrap();
                    if !t_over && t.unsigned_abs() < 1 << 52 {
                        // Truncate is floor (the neighbours are exact f64s here).
                        prop_assert!(t as f64 * res <= v && v < (t as f64 + 1.0) * res);
                    }
                }
            }
        }
    };
}

same_format!(i16f16, I16F16, i32);
same_format!(i32f32, I32F32, i64);
same_format!(i8f24, I8F24, i32);
same_format!(i24f8, I24F8, i32);
same_format!(i16f48, I16F48, i64);

/// Conversion from one `fixed` format to another: Truncate, with Wrap and Saturate.
macro_rules! conversion {
    ($name:ident, $From:ty, $FromBits:ty, $To:ty, $ToBits:ty) => {
        proptest! {
            #[test]
            fn $name(a in raw_strategy!($FromBits)) {
                let from = <$From>::from_bits(a);
                let to = q(<$ToBits>::BITS, <$To>::FRAC_NBITS as i32);
                let from_frac = <$From>::FRAC_NBITS as i32;
                let (wrapped, over) = requantize(a as i128, from_frac, to, Truncate, Wrap);
                let (saturated, s_over) = requantize(a as i128, from_frac, to, Truncate, Saturate);
                let (f_wrapped, f_over) = <$To>::overflowing_from_num(from);
                prop_assert_eq!((wrapped, over), (f_wrapped.to_bits() as i64, f_over));
                prop_assert_eq!(wrapped, <$To>::wrapping_from_num(from).to_bits() as i64);
                prop_assert_eq!(saturated, <$To>::saturating_from_num(from).to_bits() as i64);
                prop_assert_eq!(s_over, <$To>::checked_from_num(from).is_none());
                if !over {
                    prop_assert_eq!(wrapped, <$To>::from_num(from).to_bits() as i64);
                }
            }
        }
    };
}

conversion!(i32f32_to_i16f16, I32F32, i64, I16F16, i32);
conversion!(i16f16_to_i32f32, I16F16, i32, I32F32, i64);
conversion!(i8f24_to_i24f8, I8F24, i32, I24F8, i32);
conversion!(i24f8_to_i8f24, I24F8, i32, I8F24, i32);
conversion!(i16f48_to_i16f16, I16F48, i64, I16F16, i32);
conversion!(i16f16_to_i16f48, I16F16, i32, I16F48, i64);
conversion!(i16f48_to_i8f24, I16F48, i64, I8F24, i32);
conversion!(i32f32_to_i16f48, I32F32, i64, I16F48, i64);

/// The proptests above could pass vacuously if `fixed` rounded to nearest too; this pins that
/// its multiplication truncates (floor) where Nearest would round up, also for negatives.
#[test]
fn fixed_mul_floors_where_nearest_rounds() {
    let (a, b) = (I16F16::from_bits(3), I16F16::from_bits(0x0000_c000)); // 3 ulp * 0.75
    assert_eq!((a * b).to_bits(), 2); // 2.25 ulp -> 2
    let (a, b) = (I16F16::from_bits(-3), I16F16::from_bits(0x0000_c000));
    assert_eq!((a * b).to_bits(), -3); // -2.25 ulp -> -3 (floor, not toward zero)
    let p = mul_exact(-3, 0xc000);
    assert_eq!(requantize(p, 32, q(32, 16), Truncate, Wrap), (-3, false));
    assert_eq!(requantize(p, 32, q(32, 16), Nearest, Wrap), (-2, false));
}

#[test]
fn fixed_float_ties_go_to_even_ours_away() {
    let f = q(32, 16);
    for (v, ours, even) in [(2.5, 3, 2), (3.5, 4, 4), (-2.5, -3, -2), (-0.5, -1, 0)] {
        let v_fix = v * f.resolution();
        assert_eq!(f.from_f64(v_fix, Nearest), Ok((ours, false)));
        assert_eq!(I16F16::from_num(v_fix).to_bits(), even);
    }
    // `round()` on a fixed value is half away from zero, like ours.
    assert_eq!(I16F16::from_num(-2.5).round(), I16F16::from_num(-3));
    assert_eq!(I16F16::from_num(2.5).round(), I16F16::from_num(3));
}
