//! The MAC lane (src/hw/mac.rs): model == qformat reference and == the Q-format datapath's
//! `dot`/`scale`; RustHDL circuit == model cycle by cycle; generated Verilog lint-clean and ==
//! RustHDL simulation cycle by cycle in Icarus Verilog and Verilator.

use proptest::prelude::*;
use qekf::hw::bits::zext;
use qekf::hw::mac::*;
use qekf::hw::verify::{self, first_mismatch, mac_input, mac_vector, run_hdl, run_rust, Simulator, VectorDut};
use qekf::hw::{generate_verilog, HwConfig};
use qekf_core::datapath::{dot_raw, scale_raw, DotShape, Recip};
use qekf_core::qformat::{self, Accumulator, Overflow, QFormat, Rounding};

/// One dot product of the Q-format program, with its formats.
#[derive(Clone, Debug)]
struct Dot {
    shape: DotShape,
    addend: Option<i64>,
    terms: Vec<(i64, i64)>,
    subtract: bool,
    rounding: Rounding,
}

fn word(w: u32) -> impl Strategy<Value = i64> {
    let f = QFormat { word_bits: w, frac_bits: 0 };
    let (lo, hi) = (f.min_raw(), f.max_raw());
    prop_oneof![
        4 => lo..=hi,
        2 => -300i64..=300,
        1 => prop::sample::select(vec![lo, lo + 1, -1, 0, 1, hi - 1, hi]),
        1 => (0u32..w - 1).prop_map(|k| 1i64 << k),
        1 => (0u32..w - 1).prop_map(|k| -(1i64 << k)),
    ]
}

fn rounding() -> impl Strategy<Value = Rounding> {
    prop_oneof![Just(Rounding::Truncate), Just(Rounding::Nearest)]
}

/// Dots whose shifts the lane can carry: Fa, Fb around the word, the addend and output binary
/// points near the products'.
fn dot(w: u32) -> impl Strategy<Value = Dot> {
    (
        -6i32..=(w as i32 + 6),
        -6i32..=(w as i32 + 6),
        prop::option::of(-40i32..=8),
        prop_oneof![3 => 0i32..=(2 * w as i32 + 4), 1 => -8i32..=0, 1 => 0i32..=80],
        prop::collection::vec((word(w), word(w)), 0..=25),
        any::<bool>(),
        rounding(),
        word(w),
    )
        .prop_map(move |(fa, fb, add_delta, out_delta, terms, subtract, rounding, addend)| {
            let prod = fa + fb;
            let addend_frac = add_delta.map(|d| prod + d);
            let acc = prod.max(addend_frac.unwrap_or(prod));
            let out_frac = (acc - out_delta).max(qformat::MIN_FRAC_BITS);
            let f = |frac| QFormat::new(w, frac).unwrap();
            Dot {
                shape: DotShape::new(f(fa), f(fb), addend_frac.map(f), f(out_frac)),
                addend: addend_frac.map(|_| addend),
                terms,
                subtract,
                rounding,
            }
        })
}

/// The dot straight from qformat with an A-bit accumulator: the lane's arithmetic contract.
fn dot_reference(d: &Dot, g: MacGeometry) -> (i64, bool, bool) {
    let sh = LaneShifts::new(&d.shape).unwrap();
    let mut acc = Accumulator::new(g.acc_bits, d.shape.out.frac_bits + sh.rshift as i32);
    if let Some(v) = d.addend {
        acc.add((v as i128) << sh.addend_shift);
    }
    for &(a, b) in &d.terms {
        let p = qformat::mul_exact(a, b) << sh.product_shift;
        acc.add(if d.subtract { -p } else { p });
    }
    let (y, sat) = qformat::requantize(acc.value(), acc.frac_bits(), d.shape.out, d.rounding, Overflow::Saturate);
    (y, sat, acc.overflowed())
}

/// Run dots back to back through the model; one output per dot.
fn model_dots(g: MacGeometry, dots: &[Dot]) -> Vec<MacOut> {
    let mut m = MacModel::new(g);
    let mut outs = Vec::new();
    for cmd in stream(dots).iter().chain(std::iter::repeat_n(&MacIn::default(), MAC_LATENCY)) {
        let o = m.clock(*cmd);
        if o.valid {
            outs.push(o);
        }
    }
    outs
}

fn stream(dots: &[Dot]) -> Vec<MacIn> {
    dots.iter().flat_map(|d| dot_commands(&d.shape, d.addend, &d.terms, d.subtract, d.rounding).unwrap()).collect()
}

/// The datapath model's dot product (`qekf_core::datapath::dot_raw`, what `FixedArith::dot`
/// runs): `(y, saturated)`; `saturated` is the requantize flag (the model's accumulator never
/// overflows here).
fn datapath_dot(d: &Dot) -> (i64, bool) {
    let (y, flags) = dot_raw(d.shape, d.rounding, d.addend, d.terms.iter().copied(), d.subtract);
    assert!(!flags.acc_overflow);
    (y, flags.saturated)
}

fn width() -> impl Strategy<Value = u32> {
    prop_oneof![Just(18u32), Just(24u32), Just(32u32)]
}

fn geometry() -> impl Strategy<Value = MacGeometry> {
    width()
        .prop_flat_map(|w| (Just(w), prop_oneof![3 => Just(2 * w + 8), 1 => w..=(2 * w + 8), 1 => (2 * w + 8)..=MAX_ACC_BITS]))
        .prop_map(|(w, a)| MacGeometry::new(w, a).unwrap())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    /// The model, fed the sequencer's command stream for back-to-back dots, writes back exactly
    /// what qformat computes with an A-bit accumulator (values, saturation, sticky overflow).
    #[test]
    fn model_matches_qformat((g, dots) in geometry().prop_flat_map(|g| (Just(g), prop::collection::vec(dot(g.word_bits), 1..6)))) {
        let outs = model_dots(g, &dots);
        prop_assert_eq!(outs.len(), dots.len());
        for (d, o) in dots.iter().zip(&outs) {
            let (y, sat, ovf) = dot_reference(d, g);
            prop_assert_eq!((o.y, o.sat, o.acc_ovf), (y, sat, ovf), "{:?}", d);
        }
    }

    /// Without an accumulator overflow the lane's result is the Q-format datapath's dot
    /// (`dot_raw`, 127-bit accumulator) with the same saturation flag; with the default
    /// A = 2W + 8, no term shift and an addend shift <= 8, 25-term dots never overflow (Q3a).
    #[test]
    fn model_matches_datapath_dot((w, d) in width().prop_flat_map(|w| (Just(w), dot(w)))) {
        let g = MacGeometry::new(w, qekf::hw::default_acc_bits(w)).unwrap();
        let o = model_dots(g, std::slice::from_ref(&d))[0];
        let sh = LaneShifts::new(&d.shape).unwrap();
        if sh.product_shift == 0 && sh.addend_shift <= 8 {
            prop_assert!(!o.acc_ovf);
        }
        if !o.acc_ovf {
            prop_assert_eq!((o.y, o.sat), datapath_dot(&d), "{:?}", d);
        }
    }

    /// `scale` (the multiply by a normalised reciprocal that ends every division) is a
    /// one-term dot on the lane: the datapath's `scale_raw`.
    #[test]
    fn model_matches_datapath_scale(
        (w, num, mant) in width().prop_flat_map(|w| (Just(w), word(w), word(w))),
        f_num in -4i32..30, f_inv in 0i32..70, drop in 0i32..=60, r in rounding(),
    ) {
        let f = |frac| QFormat::new(w, frac).unwrap();
        let f_out = f_num + f_inv - drop;
        let inv = Recip { mantissa: mant, frac_bits: f_inv };
        let d = Dot {
            shape: DotShape::new(f(f_num), f(f_inv), None, f(f_out)),
            addend: None, terms: vec![(num, inv.mantissa)], subtract: false, rounding: r,
        };
        let g = MacGeometry::new(w, qekf::hw::default_acc_bits(w)).unwrap();
        let o = model_dots(g, std::slice::from_ref(&d))[0];
        prop_assert!(!o.acc_ovf);
        prop_assert_eq!((o.y, o.sat), scale_raw(num, f(f_num), inv, f(f_out), r));
    }
}

#[test]
fn model_examples() {
    let g = MacGeometry::new(18, 44).unwrap();
    let f = |frac| QFormat::new(18, frac).unwrap();
    let dot = |terms: Vec<(i64, i64)>, addend: Option<i64>, subtract, rounding| Dot {
        shape: DotShape::new(f(1), f(1), addend.map(|_| f(2)), f(0)),
        addend,
        terms,
        subtract,
        rounding,
    };
    let y = |d: Dot| model_dots(g, &[d])[0];
    // 3 * 5 + 2 * 7 = 29 at frac 2 -> frac 0: 7.25 -> 7 (Truncate and Nearest).
    assert_eq!(y(dot(vec![(3, 5), (2, 7)], None, false, Rounding::Truncate)), MacOut { valid: true, y: 7, sat: false, acc_ovf: false });
    assert_eq!(y(dot(vec![(3, 5), (2, 7)], None, false, Rounding::Nearest)).y, 7);
    // 0 - 29 = -7.25: floor -8, nearest -7; the tie -7.5 goes away from zero, to -8.
    assert_eq!(y(dot(vec![(3, 5), (2, 7)], Some(0), true, Rounding::Truncate)).y, -8);
    assert_eq!(y(dot(vec![(3, 5), (2, 7)], Some(0), true, Rounding::Nearest)).y, -7);
    assert_eq!(y(dot(vec![(3, 10)], Some(0), true, Rounding::Nearest)).y, -8);
    assert_eq!(y(dot(vec![(3, 10)], Some(0), false, Rounding::Nearest)).y, 8);
    // Saturation: max * max.
    assert_eq!(y(dot(vec![(131071, 131071)], None, false, Rounding::Truncate)), MacOut { valid: true, y: 131071, sat: true, acc_ovf: false });
    // A 36-bit accumulator holds one (-2^17)^2 = 2^34 but not two (2^35 > 2^35 - 1): sticky.
    let a36 = MacGeometry::new(18, 36).unwrap();
    assert!(!model_dots(a36, &[dot(vec![(-131072, -131072)], None, false, Rounding::Truncate)])[0].acc_ovf);
    let o = model_dots(a36, &[dot(vec![(-131072, -131072); 2], None, false, Rounding::Truncate)])[0];
    assert!(o.acc_ovf && o.y == -131072 && o.sat, "wrapped to -2^35: {o:?}");
    let o = model_dots(a36, &[dot(vec![(-131072, -131072), (-131072, -131072), (-131072, 131071)], None, false, Rounding::Truncate)])[0];
    assert!(o.acc_ovf && o.y == 131071 && o.sat, "wrapped back in range, still flagged: {o:?}");
    // Latency: a lone `Mul` + last presented at the first edge is written back at the
    // MAC_LATENCY-th (the sixth).
    let mut m = MacModel::new(g);
    let mut cmd = MacIn::op(MacCmd::Mul, 6, 7, 0);
    cmd.last = true;
    let outs: Vec<MacOut> = std::iter::once(cmd).chain(std::iter::repeat(MacIn::default())).take(MAC_LATENCY + 2).map(|c| m.clock(c)).collect();
    assert_eq!(outs.iter().position(|o| o.valid), Some(MAC_LATENCY - 1));
    assert_eq!(outs[MAC_LATENCY - 1].y, 42);
}

// ---------------------------------------------------------------------------------------------
// The circuit

/// Random raw lane inputs: every command code (7 is Nop), shifts across their ports.
fn raw_vectors(w: u32, len: usize) -> impl Strategy<Value = Vec<Vec<u128>>> {
    let v = (
        prop_oneof![1 => Just(0u8), 1 => Just(1u8), 2 => Just(2u8), 4 => Just(3u8), 3 => Just(4u8), 2 => Just(5u8), 1 => 6u8..=7],
        word(w),
        word(w),
        prop_oneof![4 => Just(0u32), 3 => 0u32..=8, 1 => 0u32..=MAX_SHIFT],
        prop::bool::weighted(0.3),
        prop_oneof![3 => 0u32..=(2 * w + 8), 1 => 0u32..=MAX_RSHIFT],
        any::<bool>(),
    )
        .prop_map(move |(cmd, a, b, shift, last, rshift, nearest)| {
            // tmp, a_tmp, b_tmp, b_zero, b_fold, kf: the core's operand selects, unused by a stand-alone lane.
            vec![cmd as u128, zext(a as i128, w), zext(b as i128, w), shift as u128, last as u128, rshift as u128, nearest as u128, 0, 0, 0, 0, 0, 0]
        });
    prop::collection::vec(v, len)
}

fn model_trace(g: MacGeometry, vectors: &[Vec<u128>]) -> Vec<Vec<u128>> {
    let mut m = MacModel::new(g);
    vectors
        .iter()
        .map(|v| {
            let o = m.clock(mac_input(v, g.word_bits));
            vec![o.valid as u128, zext(o.y as i128, g.word_bits), o.sat as u128, o.acc_ovf as u128]
        })
        .collect()
}

fn lane_trace<const W: usize, const P: usize>(acc_bits: u32, vectors: &[Vec<u128>]) -> Vec<Vec<u128>> {
    use rust_hdl::prelude::Block;
    let mut lane = MacLane::<W, P>::new(acc_bits).unwrap();
    lane.connect_all();
    run_rust(&mut lane, vectors).unwrap()
}

fn check_lane<const W: usize, const P: usize>(acc_bits: u32, vectors: &[Vec<u128>]) -> Result<(), TestCaseError> {
    let g = MacGeometry::new(W as u32, acc_bits).unwrap();
    let lane = MacLane::<W, P>::new(acc_bits).unwrap();
    let want = model_trace(g, vectors);
    let got = lane_trace::<W, P>(acc_bits, vectors);
    prop_assert!(want == got, "A = {acc_bits}: {}", first_mismatch(&lane.output_ports(), &want, &got).unwrap());
    Ok(())
}

/// Directed corner cases: the accumulator at its extremes (-2^(A-1), 2^(A-1) - 1, around 0),
/// written back with every interesting s (0, 1, A-1, A, A+1, A+2, 127) and both roundings;
/// sums that overflow by one and come back.
fn edge_vectors(w: u32, a: u32) -> Vec<Vec<u128>> {
    let word = QFormat { word_bits: w, frac_bits: 0 };
    let (lo, hi) = (word.min_raw(), word.max_raw());
    let up = (a - w).min(MAX_SHIFT);
    let mut cmds = Vec::new();
    let wb = |s: u32, rounding| MacIn { cmd: MacCmd::Nop, last: true, rshift: s, rounding, ..MacIn::default() };
    let shifts = [0, 1, a - 1, a, a + 1, a + 2, MAX_RSHIFT];
    for (v, sh) in [(lo, up), (hi, up), (-1, 0), (1, 0), (lo, 0), (hi, 0), (-3, 1), (3, 1)] {
        for s in shifts {
            for r in [Rounding::Truncate, Rounding::Nearest] {
                cmds.push(MacIn::op(MacCmd::Load, v, 0, sh));
                cmds.push(wb(s.min(MAX_RSHIFT), r));
            }
        }
    }
    // max + 1 (overflows by one), then - 1 (back in range, still flagged); min - 1.
    let unit = a.saturating_sub(w).min(MAX_SHIFT);
    cmds.push(MacIn::op(MacCmd::Load, hi, 0, unit));
    cmds.push(MacIn::op(MacCmd::Mac, 1, 1, unit));
    cmds.push(wb(a - w, Rounding::Truncate));
    cmds.push(MacIn::op(MacCmd::Msub, 1, 1, unit));
    cmds.push(wb(a - w, Rounding::Nearest));
    cmds.push(MacIn::op(MacCmd::Load, lo, 0, unit));
    cmds.push(MacIn::op(MacCmd::Msub, 1, 1, unit));
    cmds.push(wb(0, Rounding::Nearest));
    cmds.push(MacIn::op(MacCmd::Clear, 0, 0, 0));
    cmds.push(wb(0, Rounding::Nearest));
    // Largest product, largest shift.
    cmds.push(MacIn { last: true, rshift: MAX_RSHIFT, ..MacIn::op(MacCmd::Mul, lo, lo, MAX_SHIFT) });
    cmds.push(MacIn { last: true, rshift: a + 1, ..MacIn::op(MacCmd::Msub, lo, lo, MAX_SHIFT) });
    cmds.extend(std::iter::repeat_n(MacIn::default(), MAC_LATENCY));
    cmds.iter().map(|c| mac_vector(c).into_iter().enumerate().map(|(i, v)| if i == 1 || i == 2 { zext(v as i128, w) } else { v }).collect()).collect()
}

#[test]
fn lane_edge_cases_match_model() {
    for a in [18, 19, 44, 60, MAX_ACC_BITS] {
        check_lane::<18, 36>(a, &edge_vectors(18, a)).unwrap();
    }
    for a in [24, 56, MAX_ACC_BITS] {
        check_lane::<24, 48>(a, &edge_vectors(24, a)).unwrap();
    }
    for a in [32, 72, MAX_ACC_BITS] {
        check_lane::<32, 64>(a, &edge_vectors(32, a)).unwrap();
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1024, ..ProptestConfig::default() })]

    /// The RustHDL lane equals the model at every clock, for W = 18, 24, 32 and accumulators
    /// from W bits (overflows everywhere) to 2W + 8 and beyond.
    #[test]
    fn lane_w18_matches_model(a in prop_oneof![Just(44u32), 18u32..=MAX_ACC_BITS], v in raw_vectors(18, 300)) {
        check_lane::<18, 36>(a, &v)?;
    }

    #[test]
    fn lane_w24_matches_model(a in prop_oneof![Just(56u32), 24u32..=MAX_ACC_BITS], v in raw_vectors(24, 300)) {
        check_lane::<24, 48>(a, &v)?;
    }

    #[test]
    fn lane_w32_matches_model(a in prop_oneof![Just(72u32), 32u32..=MAX_ACC_BITS], v in raw_vectors(32, 300)) {
        check_lane::<32, 64>(a, &v)?;
    }

    /// Back-to-back dots from the sequencer's command stream through the circuit: each
    /// write-back is the Q-format datapath's dot (when the A-bit accumulator did not wrap).
    #[test]
    fn lane_dots_match_datapath(dots in prop::collection::vec(dot(24), 1..8)) {
        let g = MacGeometry::new(24, qekf::hw::default_acc_bits(24)).unwrap();
        let mut cmds = stream(&dots);
        cmds.extend(std::iter::repeat_n(MacIn::default(), MAC_LATENCY));
        let vectors: Vec<Vec<u128>> = cmds.iter().map(mac_vector).map(|mut v| { v[1] = zext(v[1] as i128, 24); v[2] = zext(v[2] as i128, 24); v }).collect();
        let trace = lane_trace::<24, 48>(g.acc_bits, &vectors);
        let outs: Vec<&Vec<u128>> = trace.iter().filter(|o| o[0] == 1).collect();
        prop_assert_eq!(outs.len(), dots.len());
        for (d, o) in dots.iter().zip(outs) {
            if o[3] == 0 {
                prop_assert_eq!((qekf::hw::bits::sext(o[1] as i128, 24) as i64, o[2] == 1), datapath_dot(d), "{:?}", d);
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The generated Verilog

fn mac_sources(w: u32, acc_bits: u32) -> (String, Vec<(String, String)>) {
    let config = HwConfig { word_bits: w, acc_bits };
    let files = generate_verilog(&config).unwrap();
    let top = config.module_names()[0].clone();
    let mac: Vec<_> = files.into_iter().filter(|(n, _)| n.starts_with(&top)).collect();
    (top, mac)
}

#[test]
fn mac_verilog_is_lint_clean() {
    for w in qekf::hw::SUPPORTED_WORD_BITS {
        for a in [w, qekf::hw::default_acc_bits(w), MAX_ACC_BITS] {
            let (top, files) = mac_sources(w, a);
            let dir = tempfile::tempdir().unwrap();
            if let Err(e) = verify::lint(&files, &top, dir.path()) {
                panic!("verilator --lint-only -Wall on {top} (W = {w}, A = {a}): {e}");
            }
        }
    }
}

fn random_lane_vectors(w: u32, len: usize, seed: u64) -> Vec<Vec<u128>> {
    use proptest::strategy::ValueTree;
    use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
    let mut seed_bytes = [0u8; 32];
    seed_bytes[..8].copy_from_slice(&seed.to_le_bytes());
    let rng = TestRng::from_seed(RngAlgorithm::ChaCha, &seed_bytes);
    let mut runner = TestRunner::new_with_rng(Config::default(), rng);
    raw_vectors(w, len).new_tree(&mut runner).unwrap().current()
}

fn differential<const W: usize, const P: usize>(sim: Simulator, acc_bits: u32, len: usize) {
    use rust_hdl::prelude::Block;
    let mut vectors = edge_vectors(W as u32, acc_bits);
    vectors.extend(random_lane_vectors(W as u32, len, 0x5eed + W as u64));
    let mut lane = MacLane::<W, P>::new(acc_bits).unwrap();
    lane.connect_all();
    let (ins, outs) = (lane.input_ports(), lane.output_ports());
    let want = run_rust(&mut lane, &vectors).unwrap();
    let (top, files) = mac_sources(W as u32, acc_bits);
    let dir = tempfile::tempdir().unwrap();
    let got = run_hdl(sim, &files, &top, &ins, &outs, &vectors, dir.path()).unwrap_or_else(|e| panic!("{sim:?} on {top}: {e}"));
    if let Some(m) = first_mismatch(&outs, &want, &got) {
        panic!("{sim:?} {top} (A = {acc_bits}) differs from the RustHDL simulation at {m}");
    }
    // The vectors exercise what they should.
    let count = |i: usize| want.iter().filter(|o| o[i] == 1).count();
    let sat_possible = acc_bits > W as u32 + 2;
    let ovf_likely = acc_bits <= 2 * W as u32 + 8;
    assert!(
        count(0) > len / 5 && (count(2) > 0 || !sat_possible) && (count(3) > 0 || !ovf_likely),
        "weak vectors: {} write-backs, {} sat, {} ovf",
        count(0),
        count(2),
        count(3)
    );
}

#[test]
fn mac_verilog_matches_rusthdl_in_icarus() {
    differential::<18, 36>(Simulator::Icarus, 44, 3000);
    differential::<18, 36>(Simulator::Icarus, 18, 1000);
    differential::<24, 48>(Simulator::Icarus, 56, 3000);
    differential::<24, 48>(Simulator::Icarus, MAX_ACC_BITS, 1000);
    differential::<32, 64>(Simulator::Icarus, 72, 3000);
    differential::<32, 64>(Simulator::Icarus, 40, 1000);
}

#[test]
fn mac_verilog_matches_rusthdl_in_verilator() {
    differential::<24, 48>(Simulator::Verilator, 56, 5000);
}

/// Prints the RustHDL direct-stepping speed (`cargo test --test hw_mac sim_speed -- --nocapture`).
#[test]
fn sim_speed() {
    use rust_hdl::prelude::Block;
    let vectors = random_lane_vectors(24, 20_000, 7);
    let mut lane = MacLane::<24, 48>::new(56).unwrap();
    lane.connect_all();
    let r = verify::rust_cycles_per_second(&mut lane, &vectors).unwrap();
    let vectors32 = random_lane_vectors(32, 20_000, 7);
    let mut lane32 = MacLane::<32, 64>::new(125).unwrap();
    lane32.connect_all();
    let r32 = verify::rust_cycles_per_second(&mut lane32, &vectors32).unwrap();
    println!("RustHDL MAC lane: W = 24, A = 56: {r:.0} cycles/s; W = 32, A = 125: {r32:.0} cycles/s");
}

// ---------------------------------------------------------------------------------------------
// L lanes: L terms of one dot per command

/// Random commands of an L-lane lane: L operand pairs each, raw vectors (operand selects 0).
fn lane_vectors_at(lanes: usize, w: u32, len: usize, seed: u64) -> Vec<Vec<u128>> {
    use rand::{Rng, SeedableRng};
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let word = |rng: &mut rand::rngs::StdRng| {
        let (lo, hi) = (-(1i64 << (w - 1)), (1i64 << (w - 1)) - 1);
        match rng.gen_range(0..6) {
            0 => lo,
            1 => hi,
            2 => rng.gen_range(-300..=300),
            _ => rng.gen_range(lo..=hi),
        }
    };
    (0..len)
        .map(|_| {
            let mut x = MacIn::op(
                MacCmd::from_code(rng.gen_range(0..8)),
                word(&mut rng),
                word(&mut rng),
                if rng.gen_bool(0.5) { 0 } else { rng.gen_range(0..=MAX_SHIFT) },
            );
            for m in x.more.iter_mut().take(lanes - 1) {
                *m = (word(&mut rng), word(&mut rng));
            }
            x.last = rng.gen_bool(0.3);
            x.rshift = rng.gen_range(0..=2 * w + 8);
            x.rounding = if rng.gen_bool(0.5) { Rounding::Nearest } else { Rounding::Truncate };
            verify::mac_vector_lanes(&x, lanes, w as usize)
        })
        .collect()
}

/// An L-lane lane (W = 26, the lanes' build) against the model, clock by clock: every command
/// accumulates the exact sum of its L products, the overflow flag checked once per command.
#[test]
fn multi_lane_lane_matches_model() {
    use rust_hdl::prelude::Block;
    fn at<const L: usize, const LW: usize, const S: usize>(acc_bits: u32, seed: u64) {
        let g = MacGeometry::new(26, acc_bits).unwrap();
        let vectors = lane_vectors_at(L, 26, 2000, seed);
        let mut m = MacModel::new(g);
        let want: Vec<Vec<u128>> = vectors
            .iter()
            .map(|v| {
                let o = m.clock(verify::mac_input_lanes(v, L, 26));
                vec![o.valid as u128, zext(o.y as i128, 26), o.sat as u128, o.acc_ovf as u128]
            })
            .collect();
        let mut lane = MacLane::<26, 52, L, LW, S>::new(acc_bits).unwrap();
        lane.connect_all();
        let got = run_rust(&mut lane, &vectors).unwrap();
        assert!(want == got, "L = {L}, A = {acc_bits}: {}", first_mismatch(&lane.output_ports(), &want, &got).unwrap());
        assert!(
            want.iter().any(|o| o[3] == 1) && want.iter().any(|o| o[0] == 1 && o[3] == 0),
            "L = {L}: the vectors overflow and also write back in range"
        );
        // (Its Verilog is run against the RustHDL circuit inside the coprocessor: the 4-lane
        // top in lock step with Verilator, tests/verilator_diff.rs; the vector testbench's
        // packed ports stop at 128 bits.)
    }
    at::<2, 52, 53>(60, 2);
    at::<4, 104, 54>(60, 4);
    at::<4, 104, 54>(qekf::hw::default_acc_bits(26), 40);
}

/// Eight lanes (208-bit packed operands, past the vector testbench's 128 bits): the circuit
/// driven through `set_inputs`, clock by clock, against the model.
#[test]
fn eight_lane_lane_matches_model() {
    use qekf::hw::Clocked;
    use rand::{Rng, SeedableRng};
    use rust_hdl::prelude::Block;
    let g = MacGeometry::new(26, 60).unwrap();
    let mut lane = MacLane::<26, 52, 8, 208, 55>::new(g.acc_bits).unwrap();
    lane.connect_all();
    let mut model = MacModel::new(g);
    let mut rng = rand::rngs::StdRng::seed_from_u64(8);
    let word = |rng: &mut rand::rngs::StdRng| rng.gen_range(-(1i64 << 25)..(1i64 << 25));
    let (mut written, mut overflowed) = (0, 0);
    for k in 0..1500 {
        let mut x = MacIn::op(
            MacCmd::from_code(rng.gen_range(0..8)),
            word(&mut rng),
            word(&mut rng),
            if rng.gen_bool(0.5) { 0 } else { rng.gen_range(0..=MAX_SHIFT) },
        );
        for m in x.more.iter_mut() {
            *m = (word(&mut rng), word(&mut rng));
        }
        x.last = rng.gen_bool(0.3);
        x.rshift = rng.gen_range(0..=60);
        lane.set_inputs(&x);
        lane.cycle().unwrap();
        let want = model.clock(x);
        assert_eq!(lane.mac_out(), want, "clock {k}: {x:?}");
        written += want.valid as u32;
        overflowed += (want.valid && want.acc_ovf) as u32;
    }
    assert!(written > 100 && overflowed > 0 && overflowed < written, "{written} write-backs, {overflowed} overflowed");
}
