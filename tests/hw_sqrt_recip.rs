//! The bit-serial square-root and reciprocal units (src/hw/sqrt.rs, src/hw/recip.rs): models
//! == qformat Q7/Q8 (`sqrt_nonrestoring` = `sqrt_floor`, `recip_restoring` = `recip_floor`,
//! error flags included) and the datapath's normalised reciprocal; RustHDL circuits == models
//! cycle by cycle (exhaustively for W = 8 and W = 9: an odd and an even iteration count, two
//! bits per clock); generated Verilog lint-clean and == RustHDL simulation cycle by cycle in
//! Icarus Verilog and Verilator.

use proptest::prelude::*;
use qekf::hw::bits::{sext, zext};
use qekf::hw::recip::{recip_cycles, recip_shift, RecipModel, RecipUnit};
use qekf::hw::sqrt::{sqrt_cycles, SerialOut, SerialStart, SqrtModel, SqrtUnit, E_BITS};
use qekf::hw::verify::{self, first_mismatch, run_hdl, run_rust, serial_vector, Simulator, VectorDut};
use qekf::hw::{generate_verilog, verilog_modules, HwConfig};
use qekf_core::qformat::{self, FormatError, QFormat};
use rust_hdl::prelude::Block;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Unit {
    Sqrt,
    Recip,
}

/// Formats with a given `e` (binary points outside Q1's range are fine for the raw functions:
/// they only use F through e). This reaches every value of the `e` port.
fn formats_for(unit: Unit, w: u32, e: i32) -> (QFormat, QFormat) {
    let q = |f| QFormat { word_bits: w, frac_bits: f };
    match unit {
        Unit::Sqrt => (q(-e), q(0)),
        Unit::Recip => (q(e), q(0)),
    }
}

/// qformat's answer as the unit reports it: `(value, domain flag, overflow flag)`.
fn reference(unit: Unit, (x, x_fmt, out): SerialStart) -> (i64, bool, bool) {
    let r = match unit {
        Unit::Sqrt => qformat::sqrt_nonrestoring(x, x_fmt, out),
        Unit::Recip => qformat::recip_restoring(x, x_fmt, out),
    };
    match r {
        Ok(v) => (v, false, false),
        Err(FormatError::Negative | FormatError::NotPositive) => (0, true, false),
        Err(FormatError::Overflow) => (0, false, true),
        Err(e) => panic!("{e}"),
    }
}

fn model_clock(unit: Unit, w: u32) -> Box<dyn FnMut(Option<SerialStart>) -> SerialOut> {
    match unit {
        Unit::Sqrt => {
            let mut m = SqrtModel::new(w);
            Box::new(move |s| m.clock(s))
        }
        Unit::Recip => {
            let mut m = RecipModel::new(w);
            Box::new(move |s| m.clock(s))
        }
    }
}

/// One operation through a model: the result at `done` and the clocks it took.
fn model_op(unit: Unit, op: SerialStart) -> (SerialOut, u32) {
    let mut clock = model_clock(unit, op.1.word_bits);
    let mut o = clock(Some(op));
    let mut clocks = 1;
    while !o.done {
        o = clock(None);
        clocks += 1;
        assert!(clocks < 100);
    }
    (o, clocks)
}

fn word(w: u32) -> impl Strategy<Value = i64> {
    let f = QFormat { word_bits: w, frac_bits: 0 };
    let (lo, hi) = (f.min_raw(), f.max_raw());
    prop_oneof![
        4 => lo..=hi,
        2 => 0i64..=hi.min(300),
        1 => prop::sample::select(vec![lo, -1, 0, 1, 2, 3, 4, hi - 1, hi]),
        2 => (0u32..w - 1).prop_map(|k| 1i64 << k),
        1 => (1u32..w - 1).prop_map(|k| (1i64 << k) - 1),
    ]
}

/// Even W (an odd iteration count n = W - 1: the square root's leading zero pair, the
/// reciprocal's first iteration in its load clock) and odd W (an even count).
fn width() -> impl Strategy<Value = u32> {
    prop_oneof![Just(8u32), Just(9u32), Just(16u32), Just(17u32), Just(18u32), Just(24u32), Just(25u32), Just(26u32), Just(31u32), Just(32u32)]
}

/// Valid Q1 formats of width w.
fn formats(w: u32) -> impl Strategy<Value = (QFormat, QFormat)> {
    let f = move |frac| QFormat::new(w, frac).unwrap();
    prop_oneof![
        3 => (-4i32..=(w as i32 + 4), -4i32..=(w as i32 + 4)),
        1 => (qformat::MIN_FRAC_BITS..=qformat::MAX_FRAC_BITS, qformat::MIN_FRAC_BITS..=qformat::MAX_FRAC_BITS),
    ]
    .prop_map(move |(a, b)| (f(a), f(b)))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    /// The models give qformat's results and flags (and the floor reference agrees) after
    /// exactly 1 + floor(W / 2) clocks (the square root) and 2 + floor((W - 1) / 2) (the
    /// reciprocal: its load clock).
    #[test]
    fn models_match_qformat((w, x, (x_fmt, out)) in width().prop_flat_map(|w| (Just(w), word(w), formats(w)))) {
        let (o, clocks) = model_op(Unit::Sqrt, (x, x_fmt, out));
        prop_assert_eq!(clocks, sqrt_cycles(w));
        prop_assert_eq!(clocks, 1 + w / 2);
        prop_assert_eq!((o.value, o.domain, o.overflow), reference(Unit::Sqrt, (x, x_fmt, out)));
        let floor = qformat::sqrt_floor(x, x_fmt, out);
        prop_assert_eq!(floor.ok(), (!o.domain && !o.overflow).then_some(o.value));

        let (o, clocks) = model_op(Unit::Recip, (x, x_fmt, out));
        prop_assert_eq!(clocks, recip_cycles(w));
        prop_assert_eq!(clocks, 2 + (w - 1) / 2);
        prop_assert_eq!((o.value, o.domain, o.overflow), reference(Unit::Recip, (x, x_fmt, out)));
        let floor = qformat::recip_floor(x, x_fmt, out);
        prop_assert_eq!(floor.ok(), (!o.domain && !o.overflow).then_some(o.value));
    }

    /// The datapath's normalised reciprocal (`recip_raw`) is the unit with e = W - 3 + bitlen(x).
    #[test]
    fn recip_unit_gives_normalised_reciprocal((w, x, f_x) in width().prop_flat_map(|w| (Just(w), 1i64..=QFormat { word_bits: w, frac_bits: 0 }.max_raw(), -8i32..=(w as i32 + 8)))) {
        let x_fmt = QFormat::new(w, f_x).unwrap();
        let want = qekf_core::datapath::recip_raw(x, x_fmt).unwrap();
        let e = w as i32 - 3 + (64 - x.leading_zeros() as i32);
        prop_assert_eq!(recip_shift(x_fmt, QFormat { word_bits: w, frac_bits: want.frac_bits }), e);
        let (o, _) = model_op(Unit::Recip, (x, x_fmt, QFormat { word_bits: w, frac_bits: want.frac_bits }));
        prop_assert_eq!((o.value, o.domain, o.overflow), (want.mantissa, false, false));
    }
}

#[test]
fn examples() {
    let q = |w, f| QFormat::new(w, f).unwrap();
    // sqrt(2) in Q2.22 from Q4.20: floor(1.41421356 * 2^22) = 5931641.
    let (o, clocks) = model_op(Unit::Sqrt, (2 << 20, q(24, 20), q(24, 22)));
    assert_eq!((o.value, o.domain, o.overflow, clocks), (5931641, false, false, 13));
    assert!(model_op(Unit::Sqrt, (-1, q(24, 20), q(24, 22))).0.domain);
    assert!(model_op(Unit::Sqrt, (1 << 22, q(24, 20), q(24, 22))).0.overflow, "sqrt(4) > 2 - ulp");
    // 1 / 3 in Q1.23 from Q8.16: floor(2^39 / (3 * 2^16)) = 2796202.
    let (o, clocks) = model_op(Unit::Recip, (3 << 16, q(24, 16), q(24, 23)));
    assert_eq!((o.value, o.domain, o.overflow, clocks), (2796202, false, false, 13));
    // Two bits per clock: W = 26 (the deployed width, 25 iterations) takes 14 clocks in each unit.
    assert_eq!((sqrt_cycles(26), recip_cycles(26)), (14, 14));
    // An even count (W = 25: 24 iterations): 13 and 14.
    assert_eq!((sqrt_cycles(25), recip_cycles(25)), (13, 14));
    assert!(model_op(Unit::Recip, (0, q(24, 16), q(24, 23))).0.domain);
    assert!(model_op(Unit::Recip, (1 << 15, q(24, 16), q(24, 23))).0.overflow, "1 / 0.5 >= 1");
}

// ---------------------------------------------------------------------------------------------
// The circuits

/// Raw vectors: starts (often while busy, which the unit ignores), words, and e over the
/// whole port including values no valid format pair gives.
fn raw_vectors(w: u32, len: usize) -> impl Strategy<Value = Vec<Vec<u128>>> {
    let e_max = (1i32 << (E_BITS - 1)) - 1;
    let v = (prop::bool::weighted(0.4), word(w), prop_oneof![4 => -(w as i32) - 4..=(3 * w as i32), 1 => -e_max - 1..=e_max])
        .prop_map(move |(s, x, e)| vec![s as u128, zext(x as i128, w), zext(e as i128, E_BITS as u32)]);
    prop::collection::vec(v, len)
}

fn model_trace(unit: Unit, w: u32, vectors: &[Vec<u128>]) -> Vec<Vec<u128>> {
    let mut clock = model_clock(unit, w);
    vectors
        .iter()
        .map(|v| {
            let x = sext(v[1] as i128, w) as i64;
            let e = sext(v[2] as i128, E_BITS as u32) as i32;
            let (x_fmt, out) = formats_for(unit, w, e);
            let o = clock((v[0] == 1).then_some((x, x_fmt, out)));
            vec![o.busy as u128, o.done as u128, zext(o.value as i128, w), o.domain as u128, o.overflow as u128]
        })
        .collect()
}

fn circuit_trace<const W: usize>(unit: Unit, vectors: &[Vec<u128>]) -> Vec<Vec<u128>> {
    match unit {
        Unit::Sqrt => {
            let mut u = SqrtUnit::<W>::new().unwrap();
            u.connect_all();
            run_rust(&mut u, vectors).unwrap()
        }
        Unit::Recip => {
            let mut u = RecipUnit::<W>::new().unwrap();
            u.connect_all();
            run_rust(&mut u, vectors).unwrap()
        }
    }
}

fn ports<const W: usize>(unit: Unit) -> (Vec<verify::Port>, Vec<verify::Port>) {
    match unit {
        Unit::Sqrt => {
            let u = SqrtUnit::<W>::new().unwrap();
            (u.input_ports(), u.output_ports())
        }
        Unit::Recip => {
            let u = RecipUnit::<W>::new().unwrap();
            (u.input_ports(), u.output_ports())
        }
    }
}

fn check_circuit<const W: usize>(unit: Unit, vectors: &[Vec<u128>]) -> Result<(), TestCaseError> {
    let want = model_trace(unit, W as u32, vectors);
    let got = circuit_trace::<W>(unit, vectors);
    prop_assert!(want == got, "{unit:?} W = {W}: {}", first_mismatch(&ports::<W>(unit).1, &want, &got).unwrap());
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    /// The RustHDL units equal the models at every clock (busy, done, partial and final
    /// results, flags), for even W (an odd iteration count) 16, 18, 24, 26, 32 and odd W
    /// (an even count) 17, 25, 31 (W = 8, 9: exhaustively below).
    #[test]
    fn sqrt_w16_matches_model(v in raw_vectors(16, 300)) { check_circuit::<16>(Unit::Sqrt, &v)?; }
    #[test]
    fn sqrt_w17_matches_model(v in raw_vectors(17, 300)) { check_circuit::<17>(Unit::Sqrt, &v)?; }
    #[test]
    fn sqrt_w25_matches_model(v in raw_vectors(25, 300)) { check_circuit::<25>(Unit::Sqrt, &v)?; }
    #[test]
    fn sqrt_w26_matches_model(v in raw_vectors(26, 300)) { check_circuit::<26>(Unit::Sqrt, &v)?; }
    #[test]
    fn sqrt_w31_matches_model(v in raw_vectors(31, 300)) { check_circuit::<31>(Unit::Sqrt, &v)?; }
    #[test]
    fn recip_w16_matches_model(v in raw_vectors(16, 300)) { check_circuit::<16>(Unit::Recip, &v)?; }
    #[test]
    fn recip_w17_matches_model(v in raw_vectors(17, 300)) { check_circuit::<17>(Unit::Recip, &v)?; }
    #[test]
    fn recip_w25_matches_model(v in raw_vectors(25, 300)) { check_circuit::<25>(Unit::Recip, &v)?; }
    #[test]
    fn recip_w26_matches_model(v in raw_vectors(26, 300)) { check_circuit::<26>(Unit::Recip, &v)?; }
    #[test]
    fn recip_w31_matches_model(v in raw_vectors(31, 300)) { check_circuit::<31>(Unit::Recip, &v)?; }
    #[test]
    fn sqrt_w18_matches_model(v in raw_vectors(18, 300)) { check_circuit::<18>(Unit::Sqrt, &v)?; }
    #[test]
    fn sqrt_w24_matches_model(v in raw_vectors(24, 300)) { check_circuit::<24>(Unit::Sqrt, &v)?; }
    #[test]
    fn sqrt_w32_matches_model(v in raw_vectors(32, 300)) { check_circuit::<32>(Unit::Sqrt, &v)?; }
    #[test]
    fn recip_w18_matches_model(v in raw_vectors(18, 300)) { check_circuit::<18>(Unit::Recip, &v)?; }
    #[test]
    fn recip_w24_matches_model(v in raw_vectors(24, 300)) { check_circuit::<24>(Unit::Recip, &v)?; }
    #[test]
    fn recip_w32_matches_model(v in raw_vectors(32, 300)) { check_circuit::<32>(Unit::Recip, &v)?; }
}

/// Every W-bit x with every e from -12 to 2W + 4 (all clamping regions of both units), one
/// operation after another (start asserted while busy too), circuit == model == qformat.
fn circuits_exhaustive<const W: usize>() {
    let w = W as u32;
    let half = 1i64 << (w - 1);
    for unit in [Unit::Sqrt, Unit::Recip] {
        // One operation every `clocks`.
        let clocks = if unit == Unit::Sqrt { sqrt_cycles(w) } else { recip_cycles(w) } as usize;
        let mut vectors = Vec::new();
        let es = -12i32..=(2 * w as i32 + 4);
        for e in es.clone() {
            for x in -half..half {
                vectors.push(serial_vector(true, x, e));
                vectors.extend(std::iter::repeat_n(serial_vector(true, 0, 0), clocks - 1));
            }
        }
        let got = circuit_trace::<W>(unit, &vectors);
        let want = model_trace(unit, w, &vectors);
        assert!(want == got, "{unit:?} W = {W}: {}", first_mismatch(&ports::<W>(unit).1, &want, &got).unwrap());
        // And each done row is qformat's result for its operation.
        let (mut ops, mut flags) = (0, [0; 2]);
        for (i, row) in got.iter().enumerate().filter(|(_, r)| r[1] == 1) {
            let v = &vectors[i + 1 - clocks];
            let (x, e) = (sext(v[1] as i128, w) as i64, sext(v[2] as i128, E_BITS as u32) as i32);
            let (x_fmt, out) = formats_for(unit, w, e);
            let (value, dom, ovf) = reference(unit, (x, x_fmt, out));
            assert_eq!((sext(row[2] as i128, w) as i64, row[3] == 1, row[4] == 1), (value, dom, ovf), "{unit:?} W = {W}: x = {x}, e = {e}");
            ops += 1;
            flags[0] += dom as usize;
            flags[1] += ovf as usize;
        }
        assert_eq!(ops, es.count() * (1 << w));
        assert!(flags[0] > 0 && flags[1] > 0, "{unit:?} W = {W}: {flags:?}");
    }
}

/// W = 8: 7 iterations (odd: the square root's leading zero pair, the reciprocal's first
/// iteration in its load clock).
#[test]
fn w8_circuits_exhaustive() {
    circuits_exhaustive::<8>();
}

/// W = 9: 8 iterations (even: four double steps each).
#[test]
fn w9_circuits_exhaustive() {
    circuits_exhaustive::<9>();
}

// ---------------------------------------------------------------------------------------------
// The generated Verilog

fn sources(unit: Unit, w: u32) -> (String, Vec<(String, String)>) {
    let config = HwConfig::new(w);
    let top = config.module_names()[if unit == Unit::Sqrt { 1 } else { 2 }].clone();
    let files = generate_verilog(&config).unwrap().into_iter().filter(|(n, _)| *n == format!("{top}.v")).collect();
    (top, files)
}

/// The unit's Verilog for any W (odd W are no `HwConfig` width: an even iteration count).
fn unit_sources<const W: usize>(unit: Unit) -> (String, Vec<(String, String)>) {
    let top = format!("qekf_{}_w{W}", if unit == Unit::Sqrt { "sqrt" } else { "recip" });
    let modules = match unit {
        Unit::Sqrt => {
            let mut u = SqrtUnit::<W>::new().unwrap();
            u.connect_all();
            verilog_modules(&u, &top).unwrap()
        }
        Unit::Recip => {
            let mut u = RecipUnit::<W>::new().unwrap();
            u.connect_all();
            verilog_modules(&u, &top).unwrap()
        }
    };
    (top, modules.into_iter().map(|(m, t)| (format!("{m}.v"), t)).collect())
}

fn sources_any<const W: usize>(unit: Unit) -> (String, Vec<(String, String)>) {
    if qekf::hw::SUPPORTED_WORD_BITS.contains(&(W as u32)) {
        sources(unit, W as u32)
    } else {
        unit_sources::<W>(unit)
    }
}

#[test]
fn serial_verilog_is_lint_clean() {
    // Odd W: an even iteration count (no leading zero pair, no step in the load clock).
    for unit in [Unit::Sqrt, Unit::Recip] {
        for (top, files) in [unit_sources::<9>(unit), unit_sources::<17>(unit), unit_sources::<25>(unit), unit_sources::<31>(unit)] {
            let dir = tempfile::tempdir().unwrap();
            if let Err(e) = verify::lint(&files, &top, dir.path()) {
                panic!("verilator --lint-only -Wall on {top}: {e}");
            }
        }
    }
    for w in qekf::hw::SUPPORTED_WORD_BITS {
        for unit in [Unit::Sqrt, Unit::Recip] {
            let (top, files) = sources(unit, w);
            let dir = tempfile::tempdir().unwrap();
            if let Err(e) = verify::lint(&files, &top, dir.path()) {
                panic!("verilator --lint-only -Wall on {top}: {e}");
            }
        }
    }
}

fn random_vectors(w: u32, len: usize, seed: u64) -> Vec<Vec<u128>> {
    use proptest::strategy::ValueTree;
    use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
    let mut seed_bytes = [0u8; 32];
    seed_bytes[..8].copy_from_slice(&seed.to_le_bytes());
    let mut runner = TestRunner::new_with_rng(Config::default(), TestRng::from_seed(RngAlgorithm::ChaCha, &seed_bytes));
    raw_vectors(w, len).new_tree(&mut runner).unwrap().current()
}

fn differential<const W: usize>(sim: Simulator, unit: Unit, len: usize) {
    let vectors = random_vectors(W as u32, len, 0xabc + W as u64);
    let want = circuit_trace::<W>(unit, &vectors);
    let (ins, outs) = ports::<W>(unit);
    let (top, files) = sources_any::<W>(unit);
    let dir = tempfile::tempdir().unwrap();
    let got = run_hdl(sim, &files, &top, &ins, &outs, &vectors, dir.path()).unwrap_or_else(|e| panic!("{sim:?} on {top}: {e}"));
    if let Some(m) = first_mismatch(&outs, &want, &got) {
        panic!("{sim:?} {top} differs from the RustHDL simulation at {m}");
    }
    let count = |i: usize| want.iter().filter(|o| o[i] == 1).count();
    assert!(count(1) > len / (2 * W) && count(3) > 0 && count(4) > 0, "weak vectors: {} done, {} domain, {} overflow", count(1), count(3), count(4));
}

#[test]
fn serial_verilog_matches_rusthdl_in_icarus() {
    for unit in [Unit::Sqrt, Unit::Recip] {
        differential::<8>(Simulator::Icarus, unit, 3000);
        differential::<9>(Simulator::Icarus, unit, 3000);
        differential::<17>(Simulator::Icarus, unit, 4000);
        differential::<18>(Simulator::Icarus, unit, 4000);
        differential::<25>(Simulator::Icarus, unit, 4000);
        differential::<26>(Simulator::Icarus, unit, 4000);
        differential::<24>(Simulator::Icarus, unit, 4000);
        differential::<32>(Simulator::Icarus, unit, 4000);
    }
}

#[test]
fn serial_verilog_matches_rusthdl_in_verilator() {
    differential::<24>(Simulator::Verilator, Unit::Sqrt, 6000);
    differential::<24>(Simulator::Verilator, Unit::Recip, 6000);
    differential::<25>(Simulator::Verilator, Unit::Sqrt, 6000);
    differential::<25>(Simulator::Verilator, Unit::Recip, 6000);
}

/// Prints the RustHDL direct-stepping speed (`cargo test --test hw_sqrt_recip sim_speed -- --nocapture`).
#[test]
fn sim_speed() {
    let vectors = random_vectors(24, 20_000, 7);
    let mut s = SqrtUnit::<24>::new().unwrap();
    s.connect_all();
    let rs = verify::rust_cycles_per_second(&mut s, &vectors).unwrap();
    let mut r = RecipUnit::<24>::new().unwrap();
    r.connect_all();
    let rr = verify::rust_cycles_per_second(&mut r, &vectors).unwrap();
    println!("RustHDL W = 24: sqrt {rs:.0} cycles/s, recip {rr:.0} cycles/s");
}

// ---------------------------------------------------------------------------------------------
// The sequencer's failure rule (issue #14 part 3): a serial op's failure decided at its issue
// by one compare with a threshold, the same decision as the function's (and so the ROM
// executor's and the fixed model's).
// ---------------------------------------------------------------------------------------------

/// The square root fails (what the sequencer stops at): a negative x, or a zero root that is no
/// overflow.
fn sqrt_fails(w: u32, e: i32, x: i64) -> bool {
    let (x_fmt, out) = formats_for(Unit::Sqrt, w, e);
    match qformat::sqrt_nonrestoring(x, x_fmt, out) {
        Ok(r) => r == 0,
        Err(FormatError::Overflow) => false,
        Err(_) => true,
    }
}

/// The coprocessor's reciprocal of an integer x (e = W - 3 + bit length) fails.
fn recip_fails(w: u32, x: i64) -> bool {
    if x <= 0 {
        return true;
    }
    let b = 64 - x.leading_zeros() as i32;
    let (x_fmt, out) = (QFormat { word_bits: w, frac_bits: 0 }, QFormat { word_bits: w, frac_bits: w as i32 - 3 + b });
    qformat::recip_restoring(x, x_fmt, out).is_err()
}

#[test]
fn the_failure_thresholds_decide_as_the_functions_do() {
    use qekf::hw::recip::recip_fail_threshold;
    use qekf::hw::sqrt::sqrt_fail_threshold;
    // Exhaustively at W = 12 over every e the port takes a root at, and at W = 16 for some.
    for (w, es) in [(12u32, (-40..=40).collect::<Vec<i32>>()), (16, vec![-30, -17, -16, -15, -3, -1, 0, 1, 2, 7, 29, 30, 31, 40])] {
        for e in es {
            let t = sqrt_fail_threshold(w, e) as i64;
            for x in -(1i64 << (w - 1))..(1 << (w - 1)) {
                assert_eq!(sqrt_fails(w, e, x), x < t, "W = {w}, e = {e}, x = {x}: threshold {t}");
            }
        }
        let t = recip_fail_threshold(w).unwrap() as i64;
        for x in -(1i64 << (w - 1))..(1 << (w - 1)) {
            assert_eq!(recip_fails(w, x), x < t, "W = {w}, x = {x}: threshold {t}");
        }
    }
    // At the built widths: around each threshold, at the ends and at random words.
    let mut rng = 0x9e37_79b9_7f4a_7c15u64;
    for w in [16u32, 18, 24, 26, 32] {
        assert_eq!(recip_fail_threshold(w), Some(1), "W = {w}: only x <= 0 fails");
        for e in -(2 * w as i32)..=(2 * w as i32) {
            let t = sqrt_fail_threshold(w, e) as i64;
            let max = (1i64 << (w - 1)) - 1;
            let mut xs = vec![-(max + 1), -1, 0, 1, t - 1, t, t + 1, max];
            for _ in 0..64 {
                rng ^= rng << 13;
                rng ^= rng >> 7;
                rng ^= rng << 17;
                xs.push(sext(rng as i128 & ((1 << w) - 1), w) as i64);
            }
            for x in xs.into_iter().filter(|&x| -(max + 1) <= x && x <= max) {
                assert_eq!(sqrt_fails(w, e, x), x < t, "W = {w}, e = {e}, x = {x}: threshold {t}");
            }
        }
    }
}
