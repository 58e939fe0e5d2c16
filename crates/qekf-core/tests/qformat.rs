//! Tests of `qekf_core::qformat` against its documented semantics (Q1..Q9).

use proptest::prelude::*;
use qekf_core::qformat::*;
use Overflow::{Saturate, Wrap};
use Rounding::{Nearest, Truncate};

fn q(word_bits: u32, frac_bits: i32) -> QFormat {
    QFormat::new(word_bits, frac_bits).unwrap()
}

/// Any valid format.
fn any_format() -> impl Strategy<Value = QFormat> {
    format_upto(MAX_WORD_BITS)
}

/// Any valid format of at most `max_w` bits.
fn format_upto(max_w: u32) -> impl Strategy<Value = QFormat> {
    (MIN_WORD_BITS..=max_w, MIN_FRAC_BITS..=MAX_FRAC_BITS).prop_map(|(w, f)| q(w, f))
}

/// Raw values of `fmt` with log-uniform magnitudes (so small and extreme values both occur).
fn raw_in(fmt: QFormat) -> impl Strategy<Value = i64> {
    (any::<i64>(), 0..64u32).prop_map(move |(v, sh)| fmt.wrap((v >> sh) as i128))
}

/// A format and a raw value in it.
fn format_and_raw(max_w: u32) -> impl Strategy<Value = (QFormat, i64)> {
    format_upto(max_w).prop_flat_map(|f| (Just(f), raw_in(f)))
}

/// An i128 with a log-uniform magnitude below 2^(128 - min_shift).
fn wide(min_shift: u32) -> impl Strategy<Value = i128> {
    (any::<i128>(), min_shift..128u32).prop_map(|(v, sh)| v >> sh)
}

// ---------------------------------------------------------------- Q1 formats

#[test]
fn new_checks_the_ranges() {
    assert_eq!(QFormat::new(7, 0), Err(FormatError::WordBits(7)));
    assert_eq!(QFormat::new(65, 0), Err(FormatError::WordBits(65)));
    assert_eq!(QFormat::new(16, -65), Err(FormatError::FracBits(-65)));
    assert_eq!(QFormat::new(16, 127), Err(FormatError::FracBits(127)));
    assert_eq!(QFormat::new(8, -64), Ok(QFormat { word_bits: 8, frac_bits: -64 }));
    assert_eq!(QFormat::new(64, 126), Ok(QFormat { word_bits: 64, frac_bits: 126 }));
}

#[test]
fn raw_range_is_twos_complement() {
    assert_eq!((q(8, 0).min_raw(), q(8, 0).max_raw()), (-128, 127));
    assert_eq!((q(33, 5).min_raw(), q(33, 5).max_raw()), (-(1 << 32), (1 << 32) - 1));
    assert_eq!((q(64, 0).min_raw(), q(64, 0).max_raw()), (i64::MIN, i64::MAX));
    assert!(q(8, 0).contains(-128) && q(8, 0).contains(127));
    assert!(!q(8, 0).contains(-129) && !q(8, 0).contains(128));
    assert_eq!(q(8, 0).wrap(200), -56);
    assert_eq!(q(8, 0).wrap(-129), 127);
    assert_eq!(q(16, 20).int_bits(), -4);
}

#[test]
fn resolution_and_to_f64_are_exact_powers_of_two() {
    assert_eq!(q(16, 16).resolution(), 2f64.powi(-16));
    assert_eq!(q(16, -64).resolution(), 2f64.powi(64));
    assert_eq!(q(8, 126).resolution(), 2f64.powi(-126));
    assert_eq!(q(64, 126).to_f64(i64::MIN), -(2f64.powi(-63)));
    assert_eq!(q(64, -64).to_f64(i64::MAX), 2f64.powi(127)); // raw rounds to 2^63
    assert_eq!(q(32, 16).to_f64(-98304), -1.5);
    assert_eq!(q(8, -4).to_f64(3), 48.0);
}

#[test]
fn errors_display() {
    assert_eq!(FormatError::WordBits(7).to_string(), "word_bits 7 outside 8..=64");
    assert_eq!(FormatError::FracBits(200).to_string(), "frac_bits 200 outside -64..=126");
    assert!(!FormatError::Overflow.to_string().is_empty());
}

#[cfg(feature = "std")]
#[test]
fn errors_are_std_errors() {
    let e: Box<dyn std::error::Error> = Box::new(FormatError::NotFinite);
    assert_eq!(e.to_string(), "value is NaN or infinite");
}

// ---------------------------------------------------------------- Q4 requantize

/// `v / 2^s` rounded, by a formula independent of the implementation (s in 1..=126).
fn reference_round(v: i128, s: u32, rounding: Rounding) -> i128 {
    let unit = 1i128 << s;
    match rounding {
        Truncate => v.div_euclid(unit),
        Nearest => {
            let magnitude = (v.unsigned_abs() + (1u128 << (s - 1))) >> s; // away from zero
            if v < 0 {
                -(magnitude as i128)
            } else {
                magnitude as i128
            }
        }
    }
}

/// Q4's overflow step on an exact integer r, by an independent formula.
fn reference_fit(r: i128, to: QFormat, overflow: Overflow) -> (i64, bool) {
    let (lo, hi) = (to.min_raw() as i128, to.max_raw() as i128);
    if (lo..=hi).contains(&r) {
        return (r as i64, false);
    }
    let raw = match overflow {
        Saturate => r.clamp(lo, hi),
        Wrap => (r - lo).rem_euclid(1i128 << to.word_bits) + lo,
    };
    (raw as i64, true)
}

#[test]
fn requantize_ties_round_away_from_zero() {
    let to = q(16, 0);
    // (v, s, nearest, truncate): v / 2^s is 1.5, -1.5, -0.5, 0.5, -1.25, -1.75, 2.5, -2.5
    let cases = [(3, 1, 2, 1), (-3, 1, -2, -2), (-1, 1, -1, -1), (1, 1, 1, 0), (-5, 2, -1, -2), (-7, 2, -2, -2), (5, 1, 3, 2), (-5, 1, -3, -3)];
    for (v, s, nearest, truncate) in cases {
        assert_eq!(requantize(v, s, to, Nearest, Saturate), (nearest, false), "{v}/2^{s}");
        assert_eq!(requantize(v, s, to, Truncate, Saturate), (truncate, false), "{v}/2^{s}");
    }
}

#[test]
fn requantize_most_negative_values() {
    let f = q(16, 8);
    let min = f.min_raw() as i128;
    assert_eq!(requantize(min, 8, f, Nearest, Saturate), (-32768, false)); // s = 0
    assert_eq!(requantize(min, 8, q(16, 4), Truncate, Wrap), (-2048, false));
    assert_eq!(requantize(min, 8, q(16, 9), Truncate, Wrap), (0, true)); // -2^16 wraps to 0
    assert_eq!(requantize(min, 8, q(16, 9), Truncate, Saturate), (-32768, true));
    // The most negative i128.
    let m = i128::MIN;
    assert_eq!(requantize(m, 0, q(64, 0), Truncate, Saturate), (i64::MIN, true));
    assert_eq!(requantize(m, 0, q(64, 0), Truncate, Wrap), (0, true));
    assert_eq!(requantize(m, 64, q(64, 0), Nearest, Wrap), (i64::MIN, false)); // -2^63
    assert_eq!(requantize(m, 127, q(8, 0), Nearest, Wrap), (-1, false));
    assert_eq!(requantize(m, 128, q(8, 0), Nearest, Wrap), (-1, false)); // tie -1/2
    assert_eq!(requantize(m, 128, q(8, 0), Truncate, Wrap), (-1, false));
    assert_eq!(requantize(m, 129, q(8, 0), Nearest, Wrap), (0, false));
    assert_eq!(requantize(m, 129, q(8, 0), Truncate, Wrap), (-1, false));
    assert_eq!(requantize(i128::MAX, 128, q(8, 0), Nearest, Wrap), (0, false));
}

#[test]
fn requantize_s_zero_only_fits() {
    let to = q(8, 3);
    assert_eq!(requantize(-128, 3, to, Nearest, Saturate), (-128, false));
    assert_eq!(requantize(127, 3, to, Truncate, Wrap), (127, false));
    assert_eq!(requantize(200, 3, to, Truncate, Saturate), (127, true));
    assert_eq!(requantize(200, 3, to, Nearest, Wrap), (-56, true));
    assert_eq!(requantize(-129, 3, to, Truncate, Saturate), (-128, true));
    assert_eq!(requantize(-129, 3, to, Truncate, Wrap), (127, true));
}

#[test]
fn requantize_negative_s_is_an_exact_left_shift() {
    let to = q(8, 4);
    assert_eq!(requantize(3, 0, to, Nearest, Saturate), (48, false));
    assert_eq!(requantize(-8, 0, to, Truncate, Saturate), (-128, false));
    assert_eq!(requantize(8, 0, to, Truncate, Saturate), (127, true));
    assert_eq!(requantize(8, 0, to, Truncate, Wrap), (-128, true));
    assert_eq!(requantize(-9, 0, to, Truncate, Saturate), (-128, true));
    assert_eq!(requantize(-9, 0, to, Truncate, Wrap), (112, true));
    // Shifts of 64 and more: only zero survives; the low bits of the product are zero.
    let big = q(64, 126);
    assert_eq!(requantize(1, 0, big, Truncate, Saturate), (i64::MAX, true));
    assert_eq!(requantize(-1, -10, big, Nearest, Saturate), (i64::MIN, true)); // shift 136
    assert_eq!(requantize(-1, -10, big, Nearest, Wrap), (0, true));
    assert_eq!(requantize(0, i32::MIN, big, Nearest, Wrap), (0, false));
    assert_eq!(requantize(3, 62, q(64, 124), Nearest, Wrap), (3 << 62, true)); // shift 62
}

#[test]
fn requantize_shifts_of_64_and_more() {
    let to = q(64, 0);
    let three_halves = 3i128 << 63; // 1.5 * 2^64
    assert_eq!(requantize(three_halves, 64, to, Nearest, Wrap), (2, false));
    assert_eq!(requantize(three_halves, 64, to, Truncate, Wrap), (1, false));
    assert_eq!(requantize(-three_halves, 64, to, Nearest, Wrap), (-2, false));
    assert_eq!(requantize(-three_halves, 64, to, Truncate, Wrap), (-2, false));
    assert_eq!(requantize(i128::MAX, 126, to, Nearest, Wrap), (2, false));
    assert_eq!(requantize(i128::MAX, 126, to, Truncate, Wrap), (1, false));
    assert_eq!(requantize(i128::MAX, 127, to, Nearest, Wrap), (1, false));
    assert_eq!(requantize(i128::MAX, 127, to, Truncate, Wrap), (0, false));
    assert_eq!(requantize(-1, 200, to, Truncate, Wrap), (-1, false));
    assert_eq!(requantize(-1, 200, to, Nearest, Wrap), (0, false));
    assert_eq!(requantize(i128::MAX, i32::MAX, to, Nearest, Wrap), (0, false));
    assert_eq!(requantize(i128::MIN, i32::MAX, to, Truncate, Wrap), (-1, false));
}

proptest! {
    /// Right shifts (s in 1..=126) of any i128 against the reference formulas.
    #[test]
    fn requantize_right_shift_matches_reference(
        v in wide(0), s in 1..=126i32, to in any_format(),
        nearest: bool, saturate: bool,
    ) {
        let rounding = if nearest { Nearest } else { Truncate };
        let overflow = if saturate { Saturate } else { Wrap };
        let r = reference_round(v, s as u32, rounding);
        let from = to.frac_bits + s;
        prop_assert_eq!(requantize(v, from, to, rounding, overflow), reference_fit(r, to, overflow));
    }

    /// Left shifts (s in -60..=0) against exact multiplication.
    #[test]
    fn requantize_left_shift_matches_reference(
        v: i64, k in 0..=60i32, to in any_format(), saturate: bool,
    ) {
        let overflow = if saturate { Saturate } else { Wrap };
        let r = (v as i128) << k;
        let from = to.frac_bits - k;
        prop_assert_eq!(requantize(v as i128, from, to, Nearest, overflow), reference_fit(r, to, overflow));
        prop_assert_eq!(requantize(v as i128, from, to, Truncate, overflow), reference_fit(r, to, overflow));
    }

    /// The hardware form of Nearest, `(v + 2^(s-1) - [v < 0]) >>> s`, is the same function.
    #[test]
    fn nearest_hardware_formula(v: i64, s in 1..=62u32) {
        let v = v as i128;
        let hw = (v + (1i128 << (s - 1)) - (v < 0) as i128) >> s;
        let (r, o) = requantize(v, s as i32, q(64, 0), Nearest, Wrap);
        prop_assert!(!o);
        prop_assert_eq!(r as i128, hw);
    }

    /// Q9: truncate error in [0, 1 ulp), nearest error <= 1/2 ulp, left shifts exact.
    #[test]
    fn requantize_error_bounds(v in wide(2), s in -70..=125i32, to in any_format()) {
        let from_frac = to.frac_bits + s;
        for rounding in [Truncate, Nearest] {
            let (r, overflowed) = requantize(v, from_frac, to, rounding, Saturate);
            if overflowed {
                continue;
            }
            if s <= 0 || v == 0 {
                prop_assert!(v == 0 || -s < 63);
                prop_assert_eq!(r as i128, if v == 0 { 0 } else { v << -s.min(0) });
                continue;
            }
            // The error in units of 2^-from_frac: e = v - r 2^s (|v| < 2^126, s <= 125).
            let unit = 1i128 << s;
            let e = v - r as i128 * unit;
            match rounding {
                Truncate => prop_assert!(0 <= e && e < unit, "v {} s {} r {}", v, s, r),
                Nearest => prop_assert!(e.abs() <= unit / 2, "v {} s {} r {}", v, s, r),
            }
        }
    }
}

// ---------------------------------------------------------------- Q4 fast path for i64 values

/// `requantize_i64(v, ..)` and `requantize(v as i128, ..)` agree on value and flag.
fn fast_path_agrees(v: i64, from_frac: i32, to: QFormat) -> Result<(), TestCaseError> {
    for rounding in [Nearest, Truncate] {
        for overflow in [Saturate, Wrap] {
            prop_assert_eq!(
                requantize_i64(v, from_frac, to, rounding, overflow),
                requantize(v as i128, from_frac, to, rounding, overflow),
                "v {} from_frac {} to {:?} {:?} {:?}",
                v,
                from_frac,
                to,
                rounding,
                overflow
            );
        }
    }
    Ok(())
}

/// The edges: zero, +-1, the extreme i64 values and ties at every shift, shifts of 63, 64,
/// 65 and beyond 128 both ways, every word length, and the extreme `from_frac`.
#[test]
fn requantize_i64_equals_requantize_at_the_edges() {
    let mut values = vec![0i64, 1, -1, 2, -2, 3, -3, i64::MAX, i64::MIN, i64::MAX - 1, i64::MIN + 1];
    for k in 0..63 {
        values.extend([1i64 << k, -(1i64 << k), (1i64 << k) + 1, -(1i64 << k) - 1, (3i64 << k) >> 1]);
    }
    let shifts = (-70..=70).chain([-200, -128, -127, 127, 128, 129, 200]);
    for to in [q(8, 0), q(8, -64), q(13, 7), q(26, 18), q(32, 30), q(33, -5), q(63, 10), q(64, 0), q(64, 126), q(64, -64)] {
        for s in shifts.clone() {
            for &v in &values {
                fast_path_agrees(v, to.frac_bits + s, to).unwrap();
            }
        }
        for from_frac in [i32::MIN, i32::MIN + 1, -1, 0, i32::MAX - 1, i32::MAX] {
            for &v in &values {
                fast_path_agrees(v, from_frac, to).unwrap();
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(4096))]
    /// Any i64 (log-uniform magnitude), any shift that matters (and some that do not), any
    /// format, both roundings and both overflow rules: bit-equal value and flag.
    #[test]
    fn requantize_i64_equals_requantize(v: i64, sh in 0..64u32, s in -140..=140i32, to in any_format()) {
        fast_path_agrees(v >> sh, to.frac_bits + s, to)?;
    }

    /// Arbitrary `from_frac` (the shift need not be small).
    #[test]
    fn requantize_i64_equals_requantize_any_from_frac(v: i64, from_frac: i32, to in any_format()) {
        fast_path_agrees(v, from_frac, to)?;
    }
}

// ---------------------------------------------------------------- Q3 accumulator

/// Reduce `x` modulo 2^w into `[-2^(w-1), 2^(w-1))` (w <= 125, |x| < 2^126).
fn reference_wrap(x: i128, w: u32) -> i128 {
    let half = 1i128 << (w - 1);
    (x + half).rem_euclid(1i128 << w) - half
}

#[test]
fn guard_bits_are_ceil_log2() {
    let cases = [(0, 0), (1, 0), (2, 1), (3, 2), (4, 2), (5, 3), (25, 5), (1024, 10), (1025, 11)];
    for (terms, bits) in cases {
        assert_eq!(guard_bits_for(terms), bits, "{terms} terms");
    }
    assert_eq!(guard_bits_for(u32::MAX), 32);
}

/// Q3a: the worst case (every product min * min) fits 2W + G bits, and for a power-of-two
/// term count it does not fit 2W + G - 1 bits, so the rule cannot be shortened there.
#[test]
fn guard_bits_suffice_and_are_tight_for_powers_of_two() {
    for w in [8u32, 16, 24, 31] {
        let f = q(w, 0);
        for terms in 1..=300u32 {
            let g = guard_bits_for(terms);
            let mut acc = Accumulator::for_products(f, f, terms);
            assert_eq!(acc.width_bits(), 2 * w + g);
            let mut short = Accumulator::new(2 * w + g - 1, 0);
            for _ in 0..terms {
                acc.mac(f.min_raw(), f.min_raw());
                short.mac(f.min_raw(), f.min_raw());
            }
            assert!(!acc.overflowed(), "w {w}, {terms} terms");
            assert_eq!(acc.value(), terms as i128 * (f.min_raw() as i128).pow(2));
            if terms.is_power_of_two() {
                assert!(short.overflowed(), "w {w}, {terms} terms");
            }
        }
    }
}

#[test]
fn accumulator_wraps_at_its_width() {
    let mut acc = Accumulator::new(8, 0);
    acc.add(127);
    assert!(!acc.overflowed());
    acc.add(1);
    assert_eq!((acc.value(), acc.overflowed()), (-128, true));
    acc.add(-1); // back in range: the flag is sticky
    assert_eq!((acc.value(), acc.overflowed()), (127, true));
    acc.clear();
    assert_eq!((acc.value(), acc.overflowed()), (0, false));
    acc.load(-129);
    assert_eq!((acc.value(), acc.overflowed()), (127, true));
    acc.load(-128);
    assert_eq!((acc.value(), acc.overflowed()), (-128, false));
    // A passage out of range and back within one add is no overflow: only the exact sum counts.
    acc.add(255);
    assert_eq!((acc.value(), acc.overflowed()), (127, false));

    // Width 127, where the exact sum can leave i128 itself.
    let max = (1i128 << 126) - 1;
    let mut wide = Accumulator::new(127, 0);
    wide.load(max);
    assert!(!wide.overflowed());
    wide.add(i128::MAX); // exact 3 * 2^126 - 2 = 2^126 - 2 (mod 2^127)
    assert_eq!((wide.value(), wide.overflowed()), (max - 1, true));
    wide.load(-max - 1);
    wide.add(i128::MIN); // exact -3 * 2^126 = -2^126 (mod 2^127)
    assert_eq!((wide.value(), wide.overflowed()), (-max - 1, true));
    wide.load(-max - 1);
    wide.mac(i64::MIN, i64::MIN); // -2^126 + 2^126 = 0, in range
    assert_eq!((wide.value(), wide.overflowed()), (0, false));
    wide.mac(i64::MIN, i64::MIN); // 2^126 = max + 1: out of range
    assert_eq!((wide.value(), wide.overflowed()), (-max - 1, true));
}

#[test]
#[should_panic(expected = "accumulator width")]
fn accumulator_width_above_127_panics() {
    let _ = Accumulator::new(128, 0);
}

#[test]
fn write_back_reports_the_sticky_flag() {
    let f = q(16, 8);
    let mut acc = Accumulator::for_products(f, f, 4);
    assert_eq!(acc.frac_bits(), 16);
    acc.mac(384, 256); // 1.5 * 1.0
    assert_eq!(acc.write_back(f, Nearest, Saturate), (384, false));
    acc.mac(-1, 1); // 1.5 - 2^-16: nearest is still 1.5, truncate drops an ulp
    assert_eq!(acc.write_back(f, Nearest, Saturate), (384, false));
    assert_eq!(acc.write_back(f, Truncate, Saturate), (383, false));
    assert_eq!(acc.write_back(q(8, 8), Truncate, Saturate), (127, true));
    let mut small = Accumulator::new(10, 0);
    small.add(600); // wraps to 600 - 1024 = -424
    assert_eq!(small.write_back(q(16, 0), Truncate, Wrap), (-424, true));
}

proptest! {
    /// Value and flag after any sequence of adds equal the modular reference.
    #[test]
    fn accumulator_matches_modular_reference(
        width in 1..=100u32, frac in -10..=60i32,
        adds in prop::collection::vec(wide(27), 1..24),
    ) {
        let mut acc = Accumulator::new(width, frac);
        let (mut value, mut flag) = (0i128, false);
        for v in adds {
            let exact = value + v;
            value = reference_wrap(exact, width);
            flag |= value != exact;
            acc.add(v);
            prop_assert_eq!((acc.value(), acc.overflowed()), (value, flag));
        }
        prop_assert_eq!(acc.frac_bits(), frac);
    }

    /// mac is the exact product added, also at the extremes of i64.
    #[test]
    fn mac_adds_exact_products(
        pairs in prop::collection::vec((any::<i64>(), any::<i64>()), 1..8), width in 1..=127u32,
    ) {
        let mut by_mac = Accumulator::new(width, 0);
        let mut by_add = Accumulator::new(width, 0);
        for (a, b) in pairs {
            by_mac.mac(a, b);
            by_add.add(mul_exact(a, b));
            prop_assert_eq!(mul_exact(a, b), a as i128 * b as i128);
        }
        prop_assert_eq!(by_mac, by_add);
    }

    /// A dot product in a Q3a accumulator never overflows and equals the exact sum.
    #[test]
    fn dot_product_in_rule_width_is_exact(
        w in 8..=40u32, pairs in prop::collection::vec((any::<i64>(), any::<i64>()), 1..40),
    ) {
        let f = q(w, 0);
        let mut acc = Accumulator::for_products(f, f, pairs.len() as u32);
        let mut exact = 0i128;
        for (a, b) in pairs {
            let (a, b) = (f.wrap(a as i128), f.wrap(b as i128));
            acc.mac(a, b);
            exact += a as i128 * b as i128;
        }
        prop_assert!(!acc.overflowed());
        prop_assert_eq!(acc.value(), exact);
    }
}

// ---------------------------------------------------------------- Q6 f64 conversion

#[test]
fn from_f64_rounds_and_saturates() {
    let f = q(8, 0);
    assert_eq!(f.from_f64(2.5, Nearest), Ok((3, false)));
    assert_eq!(f.from_f64(-2.5, Nearest), Ok((-3, false)));
    assert_eq!(f.from_f64(-0.5, Nearest), Ok((-1, false)));
    assert_eq!(f.from_f64(-0.5, Truncate), Ok((-1, false)));
    assert_eq!(f.from_f64(0.49999999999999994, Nearest), Ok((0, false)));
    assert_eq!(f.from_f64(-0.0, Nearest), Ok((0, false)));
    assert_eq!(f.from_f64(127.4, Nearest), Ok((127, false)));
    assert_eq!(f.from_f64(127.5, Nearest), Ok((127, true))); // rounds to 128 first
    assert_eq!(f.from_f64(127.9, Truncate), Ok((127, false)));
    assert_eq!(f.from_f64(-128.4, Nearest), Ok((-128, false)));
    assert_eq!(f.from_f64(-128.5, Nearest), Ok((-128, true)));
    assert_eq!(f.from_f64(-128.1, Truncate), Ok((-128, true))); // floor is -129
    assert_eq!(f.from_f64(1e300, Truncate), Ok((127, true)));
    assert_eq!(f.from_f64(-f64::MAX, Nearest), Ok((-128, true)));
    assert_eq!(q(8, -4).from_f64(24.0, Nearest), Ok((2, false)));
    assert_eq!(q(8, -4).from_f64(24.0, Truncate), Ok((1, false)));
    assert_eq!(q(64, 0).from_f64(2f64.powi(62), Nearest), Ok((1 << 62, false)));
    assert_eq!(q(64, 0).from_f64(2f64.powi(63), Nearest), Ok((i64::MAX, true)));
    assert_eq!(q(64, 0).from_f64(-(2f64.powi(63)), Nearest), Ok((i64::MIN, false)));
    // Subnormals and tiny values: no underflow to the wrong side.
    let tiny = -f64::from_bits(1); // -2^-1074
    assert_eq!(q(8, -64).from_f64(tiny, Truncate), Ok((-1, false)));
    assert_eq!(q(8, -64).from_f64(tiny, Nearest), Ok((0, false)));
    assert_eq!(q(64, 126).from_f64(f64::MIN_POSITIVE, Truncate), Ok((0, false)));
    assert_eq!(q(16, 126).from_f64(2f64.powi(-126), Truncate), Ok((1, false)));
}

#[test]
fn from_f64_rejects_nan_and_infinities() {
    let f = q(32, 16);
    for v in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        assert_eq!(f.from_f64(v, Nearest), Err(FormatError::NotFinite));
        assert_eq!(f.from_f64(v, Truncate), Err(FormatError::NotFinite));
    }
}

proptest! {
    /// Every raw of a format with W <= 53 survives to_f64 then from_f64 unchanged.
    #[test]
    fn f64_round_trip((f, raw) in format_and_raw(53)) {
        for rounding in [Truncate, Nearest] {
            prop_assert_eq!(f.from_f64(f.to_f64(raw), rounding), Ok((raw, false)));
        }
    }

    /// W = 64 raws round-trip through f64 when they have at most 53 significant bits.
    #[test]
    fn f64_round_trip_wide(raw: i64, sh in 11..64u32, frac in MIN_FRAC_BITS..=MAX_FRAC_BITS) {
        let f = q(64, frac);
        let raw = raw >> sh;
        prop_assert_eq!(f.to_f64(raw), raw as f64 * 2f64.powi(-frac));
        prop_assert_eq!(f.from_f64(f.to_f64(raw), Nearest), Ok((raw, false)));
    }

    /// Q9 for from_f64 (W <= 52, so the neighbours below are exact in f64).
    #[test]
    fn from_f64_error_bounds(w in 8..=52u32, frac in -40..=80i32, x in -1.0..1.0f64, sh in 0..60u32) {
        let f = q(w, frac);
        // A value in (or just beyond) the range of f, with a log-uniform magnitude.
        let v = x * f.to_f64(f.max_raw()) * 1.01 * 2f64.powi(-(sh as i32));
        let res = f.resolution();
        let (t, t_over) = f.from_f64(v, Truncate).unwrap();
        if !t_over {
            prop_assert!(t as f64 * res <= v && v < (t as f64 + 1.0) * res, "{} {}", v, t);
        } else {
            prop_assert!(v >= (f.max_raw() as f64 + 1.0) * res || v < f.min_raw() as f64 * res);
        }
        let (n, n_over) = f.from_f64(v, Nearest).unwrap();
        if !n_over {
            let (lo, hi) = ((2.0 * n as f64 - 1.0) * res / 2.0, (2.0 * n as f64 + 1.0) * res / 2.0);
            prop_assert!(lo <= v && v <= hi, "{} {}", v, n);
        }
    }
}

// ---------------------------------------------------------------- Q7, Q8 sqrt and reciprocal

/// An (x format, out format) pair where out is placed so that the square root of x's range
/// roughly fits it: results and overflows both occur.
fn sqrt_formats(max_w: u32) -> impl Strategy<Value = (QFormat, QFormat, i64)> {
    (format_upto(max_w), MIN_WORD_BITS..=max_w, -4..=4i32).prop_flat_map(|(xf, wo, delta)| {
        let half_int = (xf.word_bits as i32 - 1 - xf.frac_bits).div_euclid(2);
        let of = (wo as i32 - 1 - half_int + delta).clamp(MIN_FRAC_BITS, MAX_FRAC_BITS);
        (Just(xf), Just(q(wo, of)), raw_in(xf).prop_map(|x| if x < 0 { !x } else { x }))
    })
}

/// Likewise for the reciprocal: out needs about F_x + 1 integer bits.
fn recip_formats(max_w: u32) -> impl Strategy<Value = (QFormat, QFormat, i64)> {
    (format_upto(max_w), MIN_WORD_BITS..=max_w, -4..=4i32).prop_flat_map(|(xf, wo, delta)| {
        let of = (wo as i32 - 2 - xf.frac_bits + delta).clamp(MIN_FRAC_BITS, MAX_FRAC_BITS);
        (Just(xf), Just(q(wo, of)), raw_in(xf).prop_map(|x| if x < 0 { !x } else { x }.max(1)))
    })
}

#[test]
fn sqrt_known_values() {
    let (x, out) = (q(32, 16), q(32, 30));
    assert_eq!(sqrt_floor(2 << 16, x, out), Ok(1518500249)); // floor(sqrt(2) 2^30)
    assert_eq!(sqrt_floor(4 << 16, q(32, 16), q(32, 16)), Ok(2 << 16));
    assert_eq!(sqrt_floor(0, x, out), Ok(0));
    assert_eq!(sqrt_floor(1, q(8, 0), q(8, 0)), Ok(1));
    assert_eq!(sqrt_floor(3, q(8, 0), q(8, 0)), Ok(1));
    assert_eq!(sqrt_floor(-1, x, out), Err(FormatError::Negative));
    assert_eq!(sqrt_floor(200, q(8, 0), q(8, 0)), Err(FormatError::RawOutOfRange));
    assert_eq!(sqrt_floor(i32::MAX as i64, q(32, 0), q(16, 0)), Err(FormatError::Overflow));
    assert_eq!(sqrt_floor(1 << 30, q(32, 0), q(16, 0)), Err(FormatError::Overflow)); // 2^15
    assert_eq!(sqrt_floor((1 << 30) - 1, q(32, 0), q(16, 0)), Ok(32767));
    // Extreme shifts: 2 F_out - F_x = 316 and -254.
    assert_eq!(sqrt_floor(1, q(8, -64), q(64, 126)), Err(FormatError::Overflow));
    assert_eq!(sqrt_floor(i64::MAX, q(64, 126), q(64, -64)), Ok(0));
    assert_eq!(sqrt_floor(i64::MAX, q(64, 0), q(64, 0)), Ok(3037000499));
    assert_eq!(sqrt_iterations(q(32, 0)), 31);
    let cases = [
        (2 << 16, x, out),
        (i32::MAX as i64, q(32, 0), q(16, 0)),
        (1, q(8, -64), q(64, 126)),
        (i64::MAX, q(64, 0), q(64, 0)),
        (i64::MAX, q(64, 126), q(64, -64)),
    ];
    for (xv, xf, of) in cases {
        assert_eq!(sqrt_nonrestoring(xv, xf, of), sqrt_floor(xv, xf, of), "{xv} {xf:?} {of:?}");
    }
    assert_eq!(sqrt_nonrestoring(-1, x, out), Err(FormatError::Negative));
    assert_eq!(sqrt_nonrestoring(1 << 40, x, out), Err(FormatError::RawOutOfRange));
}

#[test]
fn recip_known_values() {
    let (x, out) = (q(32, 16), q(32, 30));
    assert_eq!(recip_floor(3 << 16, x, out), Ok(357913941)); // floor(2^30 / 3)
    assert_eq!(recip_floor(1 << 16, x, q(32, 16)), Ok(1 << 16));
    assert_eq!(recip_floor(1 << 16, x, q(32, 31)), Err(FormatError::Overflow)); // 1.0 needs 2^31
    assert_eq!(recip_floor(1 << 16, x, q(32, 29)), Ok(1 << 29));
    assert_eq!(recip_floor(0, x, out), Err(FormatError::NotPositive));
    assert_eq!(recip_floor(-5, x, out), Err(FormatError::NotPositive));
    assert_eq!(recip_floor(1 << 40, x, out), Err(FormatError::RawOutOfRange));
    assert_eq!(recip_floor(1, q(16, -64), q(16, 0)), Ok(0)); // F_x + F_out < 0
    assert_eq!(recip_floor(1, q(64, 126), q(64, 126)), Err(FormatError::Overflow));
    assert_eq!(recip_floor(i64::MAX, q(64, 63), q(64, 62)), Ok(1 << 62)); // 2^125 / (2^63 - 1)
    assert_eq!(recip_iterations(q(24, 0)), 23);
    let cases = [(3 << 16, x, out), (1 << 16, x, q(32, 31)), (1, q(64, 126), q(64, 126))];
    for (xv, xf, of) in cases {
        assert_eq!(recip_restoring(xv, xf, of), recip_floor(xv, xf, of));
    }
    assert_eq!(recip_restoring(0, x, out), Err(FormatError::NotPositive));
    assert_eq!(recip_restoring(1 << 40, x, out), Err(FormatError::RawOutOfRange));
}

/// Every input of 8..12-bit formats, over a spread of binary points.
#[test]
fn bit_serial_units_equal_references_exhaustively() {
    for (wx, wo) in [(8, 8), (8, 12), (12, 8), (12, 12)] {
        for fx in -6..=14 {
            for fo in -6..=14 {
                let (xf, of) = (q(wx, fx), q(wo, fo));
                for x in xf.min_raw()..=xf.max_raw() {
                    assert_eq!(sqrt_nonrestoring(x, xf, of), sqrt_floor(x, xf, of), "{x} {xf:?} {of:?}");
                    assert_eq!(recip_restoring(x, xf, of), recip_floor(x, xf, of), "{x} {xf:?} {of:?}");
                }
            }
        }
    }
}

proptest! {
    #[test]
    fn sqrt_nonrestoring_equals_sqrt_floor((xf, of, x) in sqrt_formats(MAX_WORD_BITS)) {
        prop_assert_eq!(sqrt_nonrestoring(x, xf, of), sqrt_floor(x, xf, of));
    }

    #[test]
    fn recip_restoring_equals_recip_floor((xf, of, x) in recip_formats(MAX_WORD_BITS)) {
        prop_assert_eq!(recip_restoring(x, xf, of), recip_floor(x, xf, of));
    }

    /// Q9 for sqrt against f64 (widths <= 24, so f64 resolves the floor exactly).
    #[test]
    fn sqrt_error_bound((xf, of, x) in sqrt_formats(24)) {
        let root = xf.to_f64(x).sqrt() / of.resolution(); // sqrt(value) in out units
        match sqrt_floor(x, xf, of) {
            Ok(r) => prop_assert!(r as f64 <= root && root < r as f64 + 1.0, "{} {}", r, root),
            Err(e) => {
                prop_assert_eq!(e, FormatError::Overflow);
                prop_assert!(root >= of.max_raw() as f64 + 1.0);
            }
        }
    }

    /// Q9 for the reciprocal against f64 (widths <= 24, so a result below 2^23 from x below
    /// 2^23 means F_x + F_out < 46, and f64 resolves the floor exactly).
    #[test]
    fn recip_error_bound((xf, of, x) in recip_formats(24)) {
        let inv = 1.0 / xf.to_f64(x) / of.resolution(); // 1 / value in out units
        match recip_floor(x, xf, of) {
            Ok(r) => prop_assert!(r as f64 <= inv && inv < r as f64 + 1.0, "{} {}", r, inv),
            Err(e) => {
                prop_assert_eq!(e, FormatError::Overflow);
                prop_assert!(inv >= of.max_raw() as f64 + 1.0);
            }
        }
    }
}
