//! The software datapath's `i64` path (`qekf_core::datapath::DotPlan`) against the 127-bit
//! model (`dot_raw`, the definition the RTL is bit-exact to):
//!
//! * the bound: for every plan word length 16..=48, every kind of dot product the program
//!   issues (recorded from the program itself, with its term counts) and a grid of fraction
//!   bits, the `i64` path is taken exactly when both operand words have at most 32 bits and
//!   the worst-case |sum| (recomputed here from the formats) is at most `i64::MAX`; the short
//!   write-back only under `2^62` with a right shift in 1..=62; and at the worst-case operands
//!   (every product at its extreme, the addend at its extreme) both paths give the same
//!   `(raw, flags)`;
//! * a proptest: random formats, term counts and words (with min / max / 0 / +-1 raw values
//!   over-represented): `DotPlan::dot` and, where taken, `dot_i64` equal `dot_raw`;
//! * the prepared short path of the kernels (`ShortDot::write_back`, `ShortScale::apply`)
//!   against `dot_raw` and the i128 requantize of the product, by proptest;
//! * the whole program (predict, innovation, gate exclusion, finish in both forms) on
//!   `FixedArith` (its phase kernels where the formats admit them, `qekf_core::kernels`)
//!   against the same program dot by dot on another `FixedArith` and against a reference
//!   arithmetic built only from the wide model functions (`dot_raw`, i128 requantize, the
//!   hardware's non-restoring square root and restoring division): the same memory words,
//!   results, MAC counts, saturation counts and overflow counts, with both the kernels and the
//!   dot-by-dot fallback exercised.

use std::collections::BTreeSet;

use proptest::prelude::*;
use qekf_core::datapath::{dot_raw, DotPlan, DotShape, FixedArith, Recip, ShortScale};
use qekf_core::program::{self, Arith, Buf, MacCounts, Memory, UpdateForm, N_MEAS, N_STATE};
use qekf_core::qformat::{self, Overflow, QFormat, Rounding};

#[path = "../../../firmware/src/plan_generated.rs"]
mod plan_generated;

/// One kind of dot product: output, operand and addend buffers and the term count.
type DotKind = (Buf, Buf, Buf, Option<Buf>, usize);

/// Records the dot products the program issues (words are dummies).
#[derive(Default)]
struct Shapes(BTreeSet<DotKind>);

impl Arith for Shapes {
    type V = u8;
    type R = u8;
    fn input(&mut self, _: Buf, _: f64) -> u8 {
        0
    }
    fn value(&self, _: Buf, _: u8) -> f64 {
        0.0
    }
    fn dot(&mut self, out: Buf, _: u8, addend: Option<(Buf, u8)>, a: Buf, b: Buf, terms: &[(u8, u8)], _: bool) -> u8 {
        self.0.insert((out, a, b, addend.map(|(f, _)| f), terms.len()));
        0
    }
    fn sqrt(&mut self, _: Buf, _: u8, _: Buf, _: u8) -> Option<u8> {
        Some(1)
    }
    fn recip(&mut self, _: u8, _: Buf, _: u8) -> Option<u8> {
        Some(1)
    }
    fn scale(&mut self, _: Buf, _: u8, _: Buf, _: u8, _: u8) -> u8 {
        0
    }
}

/// Every kind of dot product of a step: predict, then updates over 6 and 14 rows in both
/// forms, with a gate exclusion of a row.
fn program_dots() -> BTreeSet<DotKind> {
    let mut x = Shapes::default();
    let mut mem = Memory::<u8, u8>::default();
    let mut macs = MacCounts::default();
    program::predict(&mut x, &mut mem, &mut macs);
    for rows in [6, N_MEAS] {
        for form in [UpdateForm::Symmetric, UpdateForm::Published] {
            program::innovation(&mut x, &mut mem, rows, &mut macs);
            program::exclude(&mut x, &mut mem, rows, 0, |_, _| {});
            program::finish(&mut x, &mut mem, rows, form, &mut macs).unwrap();
        }
    }
    x.0
}

fn q(w: u32, f: i32) -> QFormat {
    QFormat::new(w, f).unwrap()
}

/// The worst-case |sum| recomputed from scratch: the accumulator's fraction bits are the
/// larger of the products' and the addend's; n products of magnitude <= 2^(Wa-1) 2^(Wb-1),
/// the addend's magnitude <= 2^(Wadd-1), both scaled to the accumulator's binary point.
/// `None`: 2^127 or more.
fn bound(a: QFormat, b: QFormat, add: Option<QFormat>, n: usize) -> Option<u128> {
    let prod_frac = a.frac_bits + b.frac_bits;
    let acc_frac = add.map_or(prod_frac, |f| f.frac_bits.max(prod_frac));
    let pow = |e: i64| if e < 127 { Some(1u128 << e) } else { None };
    let prods = if n == 0 { 0 } else { (n as u128).checked_mul(pow((a.word_bits + b.word_bits - 2) as i64 + (acc_frac - prod_frac) as i64)?)? };
    let addend = match add {
        None => 0,
        Some(f) => pow((f.word_bits - 1) as i64 + (acc_frac - f.frac_bits) as i64)?,
    };
    prods.checked_add(addend).filter(|&m| m < 1 << 127)
}

/// Both paths at the extreme operands: every product at +2^(Wa+Wb-2) (min * min) or at
/// min * max, the addend at min or max, adding or subtracting.
fn check_extremes(plan: &DotPlan, a: QFormat, b: QFormat, add: Option<QFormat>, n: usize) {
    for rounding in [Rounding::Nearest, Rounding::Truncate] {
        for (x, y) in [(a.min_raw(), b.min_raw()), (a.min_raw(), b.max_raw()), (a.max_raw(), b.max_raw())] {
            let terms = vec![(x, y); n];
            let addends: Vec<Option<i64>> = match add {
                None => vec![None],
                Some(f) => vec![Some(f.min_raw()), Some(f.max_raw()), Some(0)],
            };
            for addend in addends {
                for subtract in [false, true] {
                    let wide = dot_raw(plan.shape, rounding, addend, terms.iter().copied(), subtract);
                    let fast = plan.dot_i64(rounding, addend, terms.iter().copied(), subtract);
                    assert_eq!(fast, wide, "{a:?} {b:?} {add:?} n={n} x={x} y={y} addend={addend:?} subtract={subtract}");
                    assert!(!wide.1.acc_overflow);
                }
            }
        }
    }
}

#[test]
fn the_i64_path_is_taken_exactly_where_the_worst_case_sum_fits() {
    let dots = program_dots();
    // Every dot of the program, including the 25-term P update and the empty numerators.
    assert!(dots.iter().any(|d| d.4 == 0) && dots.iter().any(|d| d.4 == N_MEAS) && dots.len() > 20, "{}", dots.len());
    let mut taken = 0usize;
    let mut wide = 0usize;
    for w in 16..=48u32 {
        let fracs = [-8, 0, w as i32 / 2, w as i32 - 2, w as i32 + 6, 2 * w as i32];
        for &(out, a, b, add, n) in &dots {
            for &fa in &fracs {
                for &fb in &fracs {
                    for &fadd in if add.is_some() { &fracs[..] } else { &fracs[..1] } {
                        let (qa, qb, qo) = (q(w, fa), q(w, fb), q(w, (fa + fb - w as i32 / 2).clamp(-64, 126)));
                        // an operand buffer may be the addend's too (P - G G^T reads P)
                        let qadd = add.map(|_| q(w, fadd));
                        let _ = out;
                        let plan = DotPlan::new(qa, qb, qadd, qo);
                        let fits = w <= 32 && bound(qa, qb, qadd, n).is_some_and(|m| m <= i64::MAX as u128);
                        assert_eq!(plan.takes_i64(n), fits, "W={w} {a:?} {b:?} {add:?} n={n}: {qa:?} {qb:?} {qadd:?}");
                        let s = plan.shape.acc_frac as i64 - qo.frac_bits as i64;
                        let short = fits && bound(qa, qb, qadd, n).is_some_and(|m| m <= 1 << 62) && (1..=62).contains(&s);
                        assert_eq!(plan.takes_short_write_back(n), short, "W={w} n={n}");
                        if fits {
                            taken += 1;
                            check_extremes(&plan, qa, qb, qadd, n);
                        } else {
                            wide += 1;
                        }
                    }
                }
            }
        }
    }
    // Both paths occur over the sweep's word lengths.
    assert!(taken > 1000 && wide > 1000, "taken {taken}, wide {wide}");
}

#[test]
fn every_dot_of_the_firmware_plan_and_none_at_48_bits_takes_the_i64_path() {
    let plan = plan_generated::PLAN;
    let f = |b: Buf| plan.formats[b as usize];
    for (out, a, b, add, n) in program_dots() {
        let p = DotPlan::new(f(a), f(b), add.map(f), f(out));
        assert!(p.takes_i64(n) && p.takes_short_write_back(n), "firmware plan (W = {}): {out:?} = {a:?} {b:?} {add:?}, {n} terms", plan.word_bits);
        let q48 = q(48, 40);
        assert!(!DotPlan::new(q48, q48, add.map(|_| q48), q48).takes_i64(n));
    }
}

/// A raw value of `fmt`, with the extremes over-represented.
fn word(fmt: QFormat) -> impl Strategy<Value = i64> {
    prop_oneof![
        Just(fmt.min_raw()),
        Just(fmt.max_raw()),
        Just(0i64),
        Just(1i64),
        Just(-1i64),
        (any::<i64>(), 0..64u32).prop_map(move |(v, sh)| fmt.wrap((v >> sh) as i128)),
    ]
}

fn format(max_w: u32) -> impl Strategy<Value = QFormat> {
    (8..=max_w, -20..=60i32).prop_map(|(w, f)| q(w, f))
}

type Case = (QFormat, QFormat, Option<QFormat>, QFormat, Vec<(i64, i64)>, Option<i64>, bool, bool);

fn case() -> impl Strategy<Value = Case> {
    (format(40), format(40), proptest::option::of(format(40)), format(40), 0..=25usize, any::<bool>(), any::<bool>())
        .prop_flat_map(|(a, b, add, out, n, subtract, nearest)| {
            let terms = proptest::collection::vec((word(a), word(b)), n);
            let addend = match add {
                Some(f) => word(f).prop_map(Some).boxed(),
                None => Just(None).boxed(),
            };
            (Just(a), Just(b), Just(add), Just(out), terms, addend, Just(subtract), Just(nearest))
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(20000))]
    #[test]
    fn fast_and_wide_paths_agree(c in case()) {
        let (a, b, add, out, terms, addend, subtract, nearest) = c;
        let rounding = if nearest { Rounding::Nearest } else { Rounding::Truncate };
        let plan = DotPlan::new(a, b, add, out);
        prop_assert_eq!(plan.shape, DotShape::new(a, b, add, out));
        let wide = dot_raw(plan.shape, rounding, addend, terms.iter().copied(), subtract);
        prop_assert_eq!(plan.dot(rounding, addend, terms.iter().copied(), subtract), wide);
        if plan.takes_i64(terms.len()) {
            prop_assert_eq!(plan.dot_i64(rounding, addend, terms.iter().copied(), subtract), wide);
        }
        // The kernels' prepared path, for this many terms or more.
        for n_max in [terms.len(), terms.len() + 7] {
            let short = plan.short_for(n_max, rounding);
            prop_assert_eq!(short.is_some(), plan.takes_short_write_back(n_max) && out.word_bits <= 32);
            if let Some(d) = short {
                let sum: i64 = terms.iter().map(|&(x, y)| i64::from(x as i32) * i64::from(y as i32)).sum();
                let (raw, sat) = d.write_back(sum, addend, subtract);
                prop_assert_eq!((i64::from(raw), qekf_core::datapath::WriteFlags { saturated: sat, acc_overflow: false }), wide);
            }
        }
    }

    #[test]
    fn the_prepared_scale_equals_the_wide_one(
        (num_fmt, num) in format(32).prop_flat_map(|f| (Just(f), word(f))),
        (w, x_frac, x) in (16..=32u32, -10..=40i32).prop_flat_map(|(w, f)| (Just(w), Just(f), word(q(w, f)).prop_filter("positive", |&x| x > 0))),
        out in format(32),
        nearest in any::<bool>(),
    ) {
        let rounding = if nearest { Rounding::Nearest } else { Rounding::Truncate };
        let Some(inv) = qekf_core::datapath::recip_raw(x, q(w, x_frac)) else { return Ok(()) };
        let from = num_fmt.frac_bits + inv.frac_bits;
        let wide = qformat::requantize(qformat::mul_exact(num, inv.mantissa), from, out, rounding, Overflow::Saturate);
        prop_assert_eq!(qekf_core::datapath::scale_raw(num, num_fmt, inv, out, rounding), wide);
        let s = from as i64 - out.frac_bits as i64;
        let short = ShortScale::new(num_fmt, inv, out, rounding);
        prop_assert_eq!(short.is_some(), (1..=62).contains(&s));
        if let Some(sc) = short {
            let (raw, sat) = sc.apply(num as i32);
            prop_assert_eq!((i64::from(raw), sat), wide);
        }
    }
}

/// Today's model built from the wide definitions only (no i64 path anywhere).
struct Reference {
    formats: [QFormat; Buf::COUNT],
    rounding: Rounding,
    saturations: [u64; Buf::COUNT],
    acc_overflows: u64,
}

impl Reference {
    fn fmt(&self, b: Buf) -> QFormat {
        self.formats[b as usize]
    }
}

impl Arith for Reference {
    type V = i64;
    type R = Recip;
    fn input(&mut self, buf: Buf, v: f64) -> i64 {
        let (raw, over) = self.fmt(buf).from_f64(v, self.rounding).unwrap();
        self.saturations[buf as usize] += over as u64;
        raw
    }
    fn value(&self, buf: Buf, v: i64) -> f64 {
        self.fmt(buf).to_f64(v)
    }
    fn dot(&mut self, out: Buf, _: i64, addend: Option<(Buf, i64)>, a: Buf, b: Buf, terms: &[(i64, i64)], subtract: bool) -> i64 {
        let shape = DotShape::new(self.fmt(a), self.fmt(b), addend.map(|(f, _)| self.fmt(f)), self.fmt(out));
        let (raw, flags) = dot_raw(shape, self.rounding, addend.map(|(_, v)| v), terms.iter().copied(), subtract);
        self.acc_overflows += flags.acc_overflow as u64;
        self.saturations[out as usize] += flags.saturated as u64;
        raw
    }
    fn sqrt(&mut self, out: Buf, _: i64, x_buf: Buf, x: i64) -> Option<i64> {
        if x <= 0 {
            return None;
        }
        match qformat::sqrt_nonrestoring(x, self.fmt(x_buf), self.fmt(out)) {
            Ok(0) => None,
            Ok(r) => Some(r),
            Err(_) => {
                self.saturations[out as usize] += 1;
                Some(self.fmt(out).max_raw())
            }
        }
    }
    fn recip(&mut self, _: Recip, x_buf: Buf, x: i64) -> Option<Recip> {
        if x <= 0 {
            return None;
        }
        let xf = self.fmt(x_buf);
        let b = 64 - x.leading_zeros() as i32;
        let fmt = QFormat::new(xf.word_bits, xf.word_bits as i32 - 2 + b - 1 - xf.frac_bits).ok()?;
        let mantissa = qformat::recip_restoring(x, xf, fmt).ok()?;
        Some(Recip { mantissa, frac_bits: fmt.frac_bits })
    }
    fn scale(&mut self, out: Buf, _: i64, num_buf: Buf, num: i64, inv: Recip) -> i64 {
        let from = self.fmt(num_buf).frac_bits + inv.frac_bits;
        let (raw, over) = qformat::requantize(qformat::mul_exact(num, inv.mantissa), from, self.fmt(out), self.rounding, Overflow::Saturate);
        self.saturations[out as usize] += over as u64;
        raw
    }
}

/// Memory with random words of each buffer's format in what the program reads, P positive
/// definite-ish (a dominant diagonal) so that the Cholesky usually succeeds.
fn random_memory(formats: &[QFormat; Buf::COUNT], seed: u64) -> Memory<i64, Recip> {
    let mut s = seed | 1;
    let mut next = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        s
    };
    let mut w = |b: Buf, shift: u32| {
        let f = formats[b as usize];
        let r = next();
        match r % 16 {
            0 => f.min_raw(),
            1 => f.max_raw(),
            _ => f.wrap(((r as i64) >> (64 - f.word_bits + shift.min(f.word_bits - 2))) as i128),
        }
    };
    let mut m = Memory::<i64, Recip>::default();
    for i in 0..N_STATE {
        for j in 0..N_STATE {
            m.a[i][j] = w(Buf::A, 2);
            m.t[i][j] = w(Buf::T, 0);
        }
        for j in 0..i {
            m.p[i][j] = w(Buf::P, 6);
        }
        m.p[i][i] = formats[Buf::P as usize].max_raw() >> 1;
        m.q[i] = w(Buf::Q, 0).abs();
    }
    for r in 0..N_MEAS {
        for j in 0..N_STATE {
            m.h[r][j] = w(qekf_core::program::h_buf(r), 3);
        }
        m.r[r] = formats[Buf::R as usize].max_raw() >> 2;
        m.nu[r] = w(Buf::Nu, 0);
    }
    m
}

#[test]
fn the_firmware_plan_runs_every_phase_as_a_kernel() {
    let plan = plan_generated::PLAN;
    assert_eq!(FixedArith::new(plan.formats, plan.rounding).kernel_phases(), [true; 4]);
    // Not for every plan: 48-bit words run dot by dot.
    assert_eq!(FixedArith::new([q(48, 40); Buf::COUNT], Rounding::Nearest).kernel_phases(), [false; 4]);
}

#[test]
fn the_program_on_fixed_arith_equals_the_wide_model() {
    let (mut factored, mut saturated, mut runs) = (0, 0, 0);
    // Failed pivots whose finish phase ran as a kernel (it then falls back to the definition).
    let mut kernel_failures = 0;
    // Runs per phase (predict, innovation, finish) with the kernels, and without.
    let (mut kernel_runs, mut stepwise_runs) = ([0u32; 3], [0u32; 3]);
    for (k, &(w, rounding)) in [(16, Rounding::Nearest), (20, Rounding::Truncate), (26, Rounding::Nearest), (30, Rounding::Nearest), (31, Rounding::Truncate), (32, Rounding::Nearest), (40, Rounding::Nearest), (48, Rounding::Truncate)].iter().enumerate() {
        for seed in 0..6u64 {
            // Fraction bits per buffer: a spread that gives both paths, every shift direction
            // and saturations.
            let formats: [QFormat; Buf::COUNT] = std::array::from_fn(|i| q(w, (w as i32 - 4) - ((i as i32 * 7 + seed as i32 * 3) % 13)));
            // Built with the other rounding and then switched: the kernels follow the field.
            let other = if rounding == Rounding::Nearest { Rounding::Truncate } else { Rounding::Nearest };
            let mut fast = FixedArith::new(formats, if seed % 2 == 0 { rounding } else { other });
            fast.rounding = rounding;
            let mut each = FixedArith::new(formats, rounding);
            let mut wide = Reference { formats, rounding, saturations: [0; Buf::COUNT], acc_overflows: 0 };
            let mem0 = random_memory(&formats, 0x9e37_79b9_7f4a_7c15 ^ (seed * 1000 + k as u64));
            // Fewer rows too (the firmware's update is over 14, a lost camera gives 6).
            let rows = if seed == 5 { 6 } else { N_MEAS };
            let kp = fast.kernel_phases();
            for form in [UpdateForm::Symmetric, UpdateForm::Published] {
                let (mut mf, mut me, mut mw) = (mem0.clone(), mem0.clone(), mem0.clone());
                let (mut cf, mut ce, mut cw) = (MacCounts::default(), MacCounts::default(), MacCounts::default());
                program::predict(&mut fast, &mut mf, &mut cf);
                program::dot_by_dot::predict(&mut each, &mut me, &mut ce);
                program::predict(&mut wide, &mut mw, &mut cw);
                program::innovation(&mut fast, &mut mf, rows, &mut cf);
                program::dot_by_dot::innovation(&mut each, &mut me, rows, &mut ce);
                program::innovation(&mut wide, &mut mw, rows, &mut cw);
                program::exclude(&mut fast, &mut mf, rows, 3, |_, _| {});
                program::exclude(&mut each, &mut me, rows, 3, |_, _| {});
                program::exclude(&mut wide, &mut mw, rows, 3, |_, _| {});
                let rf = program::finish(&mut fast, &mut mf, rows, form, &mut cf);
                let re = program::dot_by_dot::finish(&mut each, &mut me, rows, form, &mut ce);
                let rw = program::finish(&mut wide, &mut mw, rows, form, &mut cw);
                assert_eq!(rf, rw, "W={w} seed={seed}");
                assert_eq!(re, rw, "W={w} seed={seed}");
                runs += 1;
                factored += rf.is_ok() as u32;
                saturated += (fast.stats.total_saturations() > 0) as u32;
                let finish_kernel = kp[2 + (form == UpdateForm::Published) as usize];
                kernel_failures += (finish_kernel && rf.is_err()) as u32;
                for (i, on) in [kp[0], kp[1], finish_kernel].into_iter().enumerate() {
                    if on {
                        kernel_runs[i] += 1;
                    } else {
                        stepwise_runs[i] += 1;
                    }
                }
                assert_eq!(cf, cw);
                assert_eq!(ce, cw);
                assert_eq!(format!("{mf:?}"), format!("{mw:?}"), "W={w} seed={seed} {form:?} kernels {kp:?}");
                assert_eq!(format!("{me:?}"), format!("{mw:?}"), "W={w} seed={seed} {form:?}");
                assert_eq!(fast.stats.saturations, wide.saturations, "W={w} seed={seed} kernels {kp:?}");
                assert_eq!(each.stats.saturations, wide.saturations, "W={w} seed={seed}");
                assert_eq!(fast.stats.acc_overflows, wide.acc_overflows, "W={w} seed={seed}");
                assert_eq!(each.stats.acc_overflows, wide.acc_overflows, "W={w} seed={seed}");
            }
        }
    }
    // Not vacuous: a fifth of the runs or more get through the Cholesky, and saturations occur;
    // every phase runs both as a kernel and dot by dot in a fair share of the runs.
    assert!(factored * 5 >= runs && saturated > 0, "{factored} of {runs} factored, {saturated} saturated");
    assert!(kernel_failures > 0, "no failed pivot in a finish kernel");
    for i in 0..3 {
        assert!(kernel_runs[i] * 5 >= runs && stepwise_runs[i] * 5 >= runs, "phase {i}: {} kernel runs, {} dot by dot, of {runs}", kernel_runs[i], stepwise_runs[i]);
    }
}
