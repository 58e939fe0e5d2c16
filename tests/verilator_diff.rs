//! Differential tests: RustHDL's built-in simulator against Verilator on the Verilog RustHDL
//! generates, block by block and for the whole coprocessor.
//!
//! Every block the project generates (the MAC lane, the square-root and reciprocal units, the
//! AHB slave, the coprocessor top) gets the same random vectors (proptest) in both
//! simulators. The Verilated model (`-O3 --x-assign unique --x-initial unique`, [`qekf_sim`])
//! starts from random power-up values (`randReset(2)`, a seed per case); RustHDL from its
//! declared initial values. Every clock both are compared twice, every output: after the
//! inputs settle with the clock low (combinational paths), and after the rising edge. A
//! mismatch names the block, the case (its seed), the first differing clock and phase, the
//! signal, both values and the inputs of that clock.
//!
//! The whole coprocessor also runs real commands: the vendored trace through the M3 driver
//! with both simulators in lock step behind one AHB master, and the `verilator` engine on its
//! own against the `rtl` engine (same states, same CYCLES and bus clocks for every command).
//!
//! Verilator is required: `.ci/run` installs it; without it these tests fail and say how to
//! install it (`apt-get install -y --no-install-recommends verilator g++ make`).

use std::cell::RefCell;
use std::path::PathBuf;
use std::rc::Rc;
use std::sync::OnceLock;

use proptest::prelude::*;
use qekf::ekf::{CovarianceEngine, Filter, LossPolicy, Variant};
use qekf::hw::ahb::{ahb_module_name, generate_ahb_verilog, AhbSlave, HSIZE_WORD, HTRANS_IDLE, HTRANS_NONSEQ};
use qekf::hw::bits::{from_bits, to_bits, zext};
use qekf::hw::coproc::{
    build_top, generate_coproc_verilog_with_rom_prefix, lzc_reference, lzc_test_module, top_module_name, AhbIn, AhbOut, AhbPins, DEFAULT_WORD_BITS,
};
use qekf::hw::mac::MacLane;
use qekf::hw::recip::RecipUnit;
use qekf::hw::rtl::{AhbMaster, RtlCoprocessor};
use qekf::hw::sqrt::SqrtUnit;
use qekf::hw::ucode::UcodeImage;
use qekf::hw::verify::VectorDut;
use qekf::hw::verilator::{default_build_dir, verilate, verilator_coprocessor, VerilatorOptions, VerilatorTop};
use qekf::hw::{generate_verilog, Clocked, HwConfig, HwError};
use qekf::qmodel::coproc::CoprocEngine;
use qekf::qmodel::{Ranges, ScalingPlan, UpdateForm};
use qekf::setup::Setup;
use qekf::trace::Trace;
use qekf_core::qformat::Rounding;
use qekf_core::regmap::{self, Build};
use qekf_sim::VerilatedTop;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rust_hdl::prelude::Block;

#[path = "common/outliers.rs"]
mod outliers;
use outliers::{outlier_thresholds, outlier_trace};

// ---------------------------------------------------------------------------------------------
// Blocks: a circuit as named raw ports, stepped in both simulators
// ---------------------------------------------------------------------------------------------

/// A RustHDL block driven by raw port values (names as in its Verilog).
trait RawDut {
    fn inputs(&self) -> Vec<(&'static str, u32)>;
    fn outputs(&self) -> Vec<(&'static str, u32)>;
    fn apply(&mut self, v: &[u64]);
    fn sample(&self) -> Vec<u64>;
    /// Clock low (`false`) or high, then settle.
    fn edge(&mut self, high: bool) -> Result<(), HwError>;
}

/// The blocks of `qekf::hw::verify` (MAC lane, serial units) through their vector interface.
struct Vector<D: VectorDut>(Box<D>);

impl<D: VectorDut> RawDut for Vector<D> {
    fn inputs(&self) -> Vec<(&'static str, u32)> {
        self.0.input_ports().iter().map(|p| (p.name, p.bits)).collect()
    }
    fn outputs(&self) -> Vec<(&'static str, u32)> {
        self.0.output_ports().iter().map(|p| (p.name, p.bits)).collect()
    }
    fn apply(&mut self, v: &[u64]) {
        let v: Vec<u128> = v.iter().map(|&x| x as u128).collect();
        self.0.apply(&v);
    }
    fn sample(&self) -> Vec<u64> {
        self.0.sample().into_iter().map(|x| x as u64).collect()
    }
    fn edge(&mut self, high: bool) -> Result<(), HwError> {
        Clocked::edge(&mut *self.0, high)
    }
}

/// The AHB slave as a stand-alone top (`qekf_ahb_wW`): every input pin, the core's and the
/// memory's included, is a raw port.
struct Slave<const W: usize>(Box<AhbSlave<W>>);

const SLAVE_INPUTS: [&str; 18] = [
    "hresetn",
    "hsel",
    "haddr",
    "htrans",
    "hwrite",
    "hsize",
    "hwdata",
    "hready",
    "mem_rdata",
    "busy",
    "done",
    "err_saturated",
    "err_not_pd",
    "err_acc_overflow",
    "npd_pivot",
    "cycles",
    "sat_count",
    "paused",
];
const SLAVE_OUTPUTS: [&str; 16] = [
    "hrdata",
    "hreadyout",
    "hresp",
    "mem_addr",
    "mem_wdata",
    "mem_we",
    "mem_re",
    "start_predict",
    "start_update",
    "start_step",
    "rows",
    "update_form",
    "soft_reset",
    "irq",
    "resume",
    "gate_en",
];

impl<const W: usize> RawDut for Slave<W> {
    fn inputs(&self) -> Vec<(&'static str, u32)> {
        let w = W as u32;
        let bits = [1, 1, regmap::APERTURE_BITS, 2, 1, 3, 32, 1, w, 1, 1, 1, 1, 1, regmap::PIVOT_BITS, 32, 32, 1];
        SLAVE_INPUTS.iter().copied().zip(bits).collect()
    }
    fn outputs(&self) -> Vec<(&'static str, u32)> {
        let w = W as u32;
        let bits = [32, 1, 1, regmap::MEM_INDEX_BITS, w, 1, 1, 1, 1, 1, regmap::CTRL_ROWS.width, 1, 1, 1, 1, 1];
        SLAVE_OUTPUTS.iter().copied().zip(bits).collect()
    }
    fn apply(&mut self, v: &[u64]) {
        let s = &mut self.0;
        s.hresetn.next = v[0] & 1 == 1;
        s.hsel.next = v[1] & 1 == 1;
        s.haddr.next = to_bits(v[2] as u128);
        s.htrans.next = to_bits(v[3] as u128);
        s.hwrite.next = v[4] & 1 == 1;
        s.hsize.next = to_bits(v[5] as u128);
        s.hwdata.next = to_bits(v[6] as u128);
        s.hready.next = v[7] & 1 == 1;
        s.mem_rdata.next = to_bits(v[8] as u128);
        s.busy.next = v[9] & 1 == 1;
        s.done.next = v[10] & 1 == 1;
        s.err_saturated.next = v[11] & 1 == 1;
        s.err_not_pd.next = v[12] & 1 == 1;
        s.err_acc_overflow.next = v[13] & 1 == 1;
        s.npd_pivot.next = to_bits(v[14] as u128);
        s.cycles.next = to_bits(v[15] as u128);
        s.sat_count.next = to_bits(v[16] as u128);
        s.paused.next = v[17] & 1 == 1;
    }
    fn sample(&self) -> Vec<u64> {
        let s = &self.0;
        vec![
            from_bits(s.hrdata.val()) as u64,
            s.hreadyout.val() as u64,
            s.hresp.val() as u64,
            from_bits(s.mem_addr.val()) as u64,
            from_bits(s.mem_wdata.val()) as u64,
            s.mem_we.val() as u64,
            s.mem_re.val() as u64,
            s.start_predict.val() as u64,
            s.start_update.val() as u64,
            s.start_step.val() as u64,
            from_bits(s.rows.val()) as u64,
            s.update_form.val() as u64,
            s.soft_reset.val() as u64,
            s.irq.val() as u64,
            s.resume.val() as u64,
            s.gate_en.val() as u64,
        ]
    }
    fn edge(&mut self, high: bool) -> Result<(), HwError> {
        Clocked::edge(&mut *self.0, high)
    }
}

fn build_dir() -> PathBuf {
    default_build_dir()
}

/// Verilates `sources` (top `top`) with power-up seed `seed`; Verilator missing is a failure
/// that says how to install it.
fn verilated(sources: &[(String, String)], top: &str, seed: u32) -> VerilatedTop {
    verilate(sources, top, &build_dir(), false, seed).unwrap_or_else(|e| panic!("{top}: {e}"))
}

fn describe(names: &[(&str, u32)], v: &[u64]) -> String {
    names.iter().zip(v).map(|((n, _), x)| format!("{n}={x:#x}")).collect::<Vec<_>>().join(" ")
}

/// The same vectors through the RustHDL block and the Verilated one; every output compared
/// after the settle with the clock low and after the rising edge. `Err` names the first
/// difference. Returns the sampled outputs (after each edge) for coverage checks.
fn lockstep(block: &str, case: u64, dut: &mut dyn RawDut, vl: &mut VerilatedTop, clk: &str, vectors: &[Vec<u64>]) -> Result<Vec<Vec<u64>>, String> {
    let ins = dut.inputs();
    let outs = dut.outputs();
    let port = |n: &str| vl.port(n).ok_or_else(|| format!("{block}: the Verilated top has no port `{n}`"));
    let clk = port(clk)?;
    let in_idx: Vec<usize> = ins.iter().map(|(n, _)| port(n)).collect::<Result<_, _>>()?;
    let out_idx: Vec<usize> = outs.iter().map(|(n, _)| port(n)).collect::<Result<_, _>>()?;
    for ((n, w), &i) in ins.iter().chain(&outs).zip(in_idx.iter().chain(&out_idx)) {
        if vl.ports[i].width != *w {
            return Err(format!("{block}: port `{n}` is {} bits in the Verilog, {w} in RustHDL", vl.ports[i].width));
        }
    }
    let mut trace = Vec::with_capacity(vectors.len());
    for (k, v) in vectors.iter().enumerate() {
        let v: Vec<u64> = v.iter().zip(&ins).map(|(&x, (_, w))| zext(x as i128, *w) as u64).collect();
        dut.apply(&v);
        for (&i, &x) in in_idx.iter().zip(&v) {
            vl.set(i, x);
        }
        for (phase, high) in [("with the clock low (settled inputs)", false), ("after the rising edge", true)] {
            dut.edge(high).map_err(|e| format!("{block}, case {case:#x}: RustHDL at clock {k}: {e}"))?;
            vl.set(clk, high as u64);
            vl.eval();
            let want = dut.sample();
            let got: Vec<u64> = out_idx.iter().map(|&i| vl.get(i)).collect();
            if let Some(j) = (0..outs.len()).find(|&j| want[j] != got[j]) {
                return Err(format!(
                    "{block}, case {case:#x} ({} clocks): first difference at clock {k} {phase}: signal `{}`: RustHDL {:#x}, Verilator {:#x}\n  inputs: {}\n  RustHDL outputs: {}\n  Verilator outputs: {}",
                    vectors.len(),
                    outs[j].0,
                    want[j],
                    got[j],
                    describe(&ins, &v),
                    describe(&outs, &want),
                    describe(&outs, &got)
                ));
            }
            if high {
                trace.push(want);
            }
        }
    }
    Ok(trace)
}

/// A word biased to the edges: zero, +-1, the extremes, small values, or any bit pattern.
fn word(rng: &mut StdRng, w: u32) -> u64 {
    let m = if w >= 64 { u64::MAX } else { (1u64 << w) - 1 };
    let min = 1u64 << (w - 1);
    match rng.gen_range(0..8) {
        0 => 0,
        1 => 1,
        2 => m,
        3 => min,
        4 => min - 1,
        5 => rng.gen_range(0..64),
        _ => rng.gen::<u64>() & m,
    }
}

fn mac_vectors(seed: u64, len: usize, w: u32, acc_bits: u32) -> Vec<Vec<u64>> {
    let mut rng = StdRng::seed_from_u64(seed);
    (0..len)
        .map(|_| {
            let cmd = [0u64, 1, 2, 2, 3, 3, 3, 3, 4, 4, 4, 5, 5, 6, 7][rng.gen_range(0..15)];
            let shift = if rng.gen_bool(0.5) { 0 } else { rng.gen_range(0..64) };
            let rshift = if rng.gen_bool(0.7) { rng.gen_range(0..=(2 * w + 8) as u64) } else { rng.gen::<u64>() };
            let _ = acc_bits;
            // Then the operand selects (tmp, a_tmp, b_tmp, b_zero, b_fold, kf): random here, both simulators
            // run the same circuit.
            vec![
                cmd,
                word(&mut rng, w),
                word(&mut rng, w),
                shift,
                rng.gen_bool(0.3) as u64,
                rshift,
                rng.gen_bool(0.5) as u64,
                word(&mut rng, w),
                rng.gen_bool(0.2) as u64,
                rng.gen_bool(0.2) as u64,
                rng.gen_bool(0.1) as u64,
                rng.gen_bool(0.1) as u64,
                word(&mut rng, w),
            ]
        })
        .collect()
}

fn serial_vectors(seed: u64, len: usize, w: u32) -> Vec<Vec<u64>> {
    let mut rng = StdRng::seed_from_u64(seed);
    (0..len)
        .map(|_| {
            let e = if rng.gen_bool(0.8) { rng.gen_range(-(w as i64) - 4..=3 * w as i64) as u64 } else { rng.gen::<u64>() };
            vec![rng.gen_bool(0.4) as u64, word(&mut rng, w), e]
        })
        .collect()
}

fn mac_case<const W: usize, const P: usize>(acc_bits: u32, seed: u64, len: usize) -> Result<Vec<Vec<u64>>, String> {
    let cfg = HwConfig { word_bits: W as u32, acc_bits };
    let files = generate_verilog(&cfg).map_err(|e| e.to_string())?;
    let top = cfg.module_names()[0].clone();
    let sources: Vec<_> = files.into_iter().filter(|(n, _)| n.starts_with(&top)).collect();
    let mut vl = verilated(&sources, &top, seed as u32 | 1);
    let mut lane = MacLane::<W, P>::new(acc_bits).map_err(|e| e.to_string())?;
    lane.connect_all();
    let mut dut = Vector(Box::new(lane));
    let block = format!("MAC lane {top} (A = {acc_bits})");
    lockstep(&block, seed, &mut dut, &mut vl, "clock", &mac_vectors(seed, len, W as u32, acc_bits))
}

#[derive(Clone, Copy, Debug)]
enum Serial {
    Sqrt,
    Recip,
}

fn serial_case<const W: usize>(unit: Serial, seed: u64, len: usize) -> Result<Vec<Vec<u64>>, String> {
    let cfg = HwConfig::new(W as u32);
    let files = generate_verilog(&cfg).map_err(|e| e.to_string())?;
    let [_, sqrt, recip] = cfg.module_names();
    let top = match unit {
        Serial::Sqrt => sqrt,
        Serial::Recip => recip,
    };
    let sources: Vec<_> = files.into_iter().filter(|(n, _)| n.starts_with(&top)).collect();
    let mut vl = verilated(&sources, &top, seed as u32 | 1);
    let vectors = serial_vectors(seed, len, W as u32);
    let block = match unit {
        Serial::Sqrt => format!("square-root unit {top}"),
        Serial::Recip => format!("reciprocal unit {top}"),
    };
    match unit {
        Serial::Sqrt => {
            let mut u = SqrtUnit::<W>::new().map_err(|e| e.to_string())?;
            u.connect_all();
            lockstep(&block, seed, &mut Vector(Box::new(u)), &mut vl, "clock", &vectors)
        }
        Serial::Recip => {
            let mut u = RecipUnit::<W>::new().map_err(|e| e.to_string())?;
            u.connect_all();
            lockstep(&block, seed, &mut Vector(Box::new(u)), &mut vl, "clock", &vectors)
        }
    }
}

/// Random pins for the stand-alone slave: mostly legal transfers to registers and the window
/// (and reset pulses, wait states, misuse), random core and memory inputs.
fn slave_vectors(seed: u64, len: usize, w: u32, mem_words: u32) -> Vec<Vec<u64>> {
    let mut rng = StdRng::seed_from_u64(seed);
    let offsets: Vec<u32> = regmap::REGISTERS.iter().map(|r| r.offset).collect();
    let mut v: Vec<Vec<u64>> = Vec::with_capacity(len);
    let mut ctrl_write = false;
    for k in 0..len {
        let haddr = match rng.gen_range(0..5) {
            0 | 4 if rng.gen_bool(0.7) => regmap::CTRL.offset,
            1 | 2 => offsets[rng.gen_range(0..offsets.len())],
            3 => regmap::MEM.offset + 4 * rng.gen_range(0..mem_words + 2),
            _ => rng.gen::<u32>(),
        } as u64;
        let hsize = if rng.gen_bool(0.9) { HSIZE_WORD as u64 } else { rng.gen_range(0..8) };
        let htrans = [HTRANS_IDLE, HTRANS_NONSEQ, HTRANS_NONSEQ, 1, 3][rng.gen_range(0..5)] as u64;
        // After a CTRL write's address phase, mostly a well-formed command word: one start
        // bit, valid ROWS, any form and IRQ_EN.
        let hwdata = match if ctrl_write && rng.gen_bool(0.8) { 0 } else { rng.gen_range(0..3) } {
            0 => {
                (1 << [0, 1, 2, regmap::CTRL_RESUME.lsb][rng.gen_range(0..4)]
                    | [regmap::ROWS_IMU, regmap::ROWS_FULL][rng.gen_range(0..2)] << regmap::CTRL_ROWS.lsb
                    | rng.gen_range(0..2) << regmap::CTRL_UPDATE_FORM.lsb
                    | rng.gen_range(0..2) << regmap::CTRL_IRQ_EN.lsb
                    | rng.gen_range(0..2) << regmap::CTRL_GATE_EN.lsb) as u64
            }
            1 => rng.gen::<u32>() as u64,
            _ => rng.gen_range(0..0x2000),
        };
        v.push(vec![
            (k >= 2 && rng.gen_bool(0.98)) as u64,
            rng.gen_bool(0.7) as u64,
            haddr,
            htrans,
            rng.gen_bool(0.5) as u64,
            hsize,
            hwdata,
            rng.gen_bool(0.9) as u64,
            word(&mut rng, w),
            rng.gen_bool(0.1) as u64,
            rng.gen_bool(0.1) as u64,
            rng.gen_bool(0.05) as u64,
            rng.gen_bool(0.05) as u64,
            rng.gen_bool(0.05) as u64,
            rng.gen::<u64>(),
            rng.gen::<u32>() as u64,
            rng.gen::<u32>() as u64,
            rng.gen_bool(0.3) as u64,
        ]);
        let x = &v[k];
        ctrl_write = x[2] == regmap::CTRL.offset as u64 && x[1] == 1 && x[3] >= HTRANS_NONSEQ as u64 && x[4] == 1;
    }
    v
}

fn slave_case<const W: usize>(seed: u64, len: usize) -> Result<Vec<Vec<u64>>, String> {
    let build = Build { mem_words: 40, ..Build::new(W as u32, 1) };
    let files = generate_ahb_verilog(&build).map_err(|e| format!("{e:?}"))?;
    let top = ahb_module_name(W as u32);
    let mut vl = verilated(&files, &top, seed as u32 | 1);
    let mut s = Box::new(AhbSlave::<W>::new(&build).map_err(|e| format!("{e:?}"))?);
    s.connect_all();
    lockstep(&format!("AHB slave {top}"), seed, &mut Slave(s), &mut vl, "hclk", &slave_vectors(seed, len, W as u32, build.mem_words))
}

fn ones(trace: &[Vec<u64>], i: usize) -> usize {
    trace.iter().filter(|o| o[i] != 0).count()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 12, max_shrink_iters: 0, ..ProptestConfig::default() })]

    #[test]
    fn mac_lane_rusthdl_equals_verilator(seed in any::<u64>(), len in 200usize..600) {
        // W = 24 with the default accumulator; W = 18 with a narrow one (saturations and
        // accumulator overflows are frequent).
        let t = mac_case::<24, 48>(56, seed, len).map_err(TestCaseError::fail)?;
        prop_assert!(ones(&t, 0) > len / 10, "weak vectors: {} write-backs", ones(&t, 0));
        let t = mac_case::<18, 36>(24, seed ^ 0x18, len).map_err(TestCaseError::fail)?;
        prop_assert!(ones(&t, 2) + ones(&t, 3) > 0, "weak vectors: no saturation or overflow");
    }

    #[test]
    fn sqrt_unit_rusthdl_equals_verilator(seed in any::<u64>(), len in 200usize..800) {
        let t = serial_case::<24>(Serial::Sqrt, seed, len).map_err(TestCaseError::fail)?;
        prop_assert!(ones(&t, 1) > 0, "weak vectors: no result");
        serial_case::<32>(Serial::Sqrt, seed ^ 0x32, len).map_err(TestCaseError::fail)?;
    }

    #[test]
    fn recip_unit_rusthdl_equals_verilator(seed in any::<u64>(), len in 200usize..800) {
        let t = serial_case::<24>(Serial::Recip, seed, len).map_err(TestCaseError::fail)?;
        prop_assert!(ones(&t, 1) > 0, "weak vectors: no result");
        serial_case::<32>(Serial::Recip, seed ^ 0x32, len).map_err(TestCaseError::fail)?;
    }

    #[test]
    // At least 800 clocks: with 300..800 about one case in a hundred had no start or never set
    // GATE_EN (the weak-vector checks below failed a CI run); 1,500 cases at 800..1600 all pass.
    fn ahb_slave_rusthdl_equals_verilator(seed in any::<u64>(), len in 800usize..1600) {
        let t = slave_case::<24>(seed, len).map_err(TestCaseError::fail)?;
        // Some transfers complete with an ERROR response and some strobe the core.
        prop_assert!(ones(&t, 2) > 0 && ones(&t, 7) + ones(&t, 8) > 0, "weak vectors: {} error clocks, {} starts", ones(&t, 2), ones(&t, 7) + ones(&t, 8));
        prop_assert!(ones(&t, 15) > 0, "weak vectors: GATE_EN never set");
        slave_case::<32>(seed ^ 0x32, len / 2).map_err(TestCaseError::fail)?;
    }
}

/// The matrix memory's leading-zero count (custom Verilog, a balanced tree: src/hw/coproc/mem.rs)
/// against the RustHDL memory's count at every word length the coprocessor is built for: zero,
/// every leading-one position with random bits below it, all ones.
#[test]
fn memory_leading_zero_count_verilog_equals_the_model() {
    for w in [16usize, 18, 24, 26, 32] {
        let (top, text) = lzc_test_module(w);
        let mut vl = verilated(&[(format!("{top}.v"), text)], &top, 1);
        let (x, n) = (vl.port("x").unwrap(), vl.port("n").unwrap());
        let mut rng = StdRng::seed_from_u64(w as u64);
        let mask = (1u64 << w) - 1;
        let mut words = vec![0, mask];
        for p in 0..w {
            words.push(1 << p);
            words.extend((0..64).map(|_| (1u64 << p) | (rng.gen::<u64>() & ((1u64 << p) - 1))));
        }
        for v in words {
            vl.set(x, v);
            vl.eval();
            assert_eq!(vl.get(n), lzc_reference(v, w), "W = {w}, x = {v:#x}");
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The whole coprocessor
// ---------------------------------------------------------------------------------------------

fn ranges() -> &'static Ranges {
    static R: OnceLock<Ranges> = OnceLock::new();
    R.get_or_init(|| Ranges::calibrate(&Setup::vendored().unwrap(), &Trace::vendored().unwrap(), true))
}

fn plan() -> ScalingPlan {
    ranges().plan(DEFAULT_WORD_BITS, Rounding::Nearest, 1).unwrap()
}

fn image() -> UcodeImage {
    UcodeImage::for_plan(&plan(), 1).unwrap()
}

/// Both simulators of the coprocessor top behind one set of pins: every settle and every
/// clock drives both and compares all their outputs. The first difference is kept (and the
/// simulation stops with an error, so the master and driver stop too).
struct Both {
    top: String,
    rust: Box<dyn AhbPins>,
    vl: VerilatorTop,
    clocks: u64,
    settles: u64,
    pins: AhbIn,
    case: String,
    first_mismatch: Option<String>,
}

#[derive(Clone)]
struct SharedBoth(Rc<RefCell<Both>>);

impl Both {
    fn new(image: &UcodeImage, seed: u32, case: &str) -> Both {
        let opts = VerilatorOptions { seed, ..VerilatorOptions::default() };
        Both {
            top: top_module_name(image.word_bits, image.lanes),
            rust: build_top(image).unwrap(),
            vl: VerilatorTop::new(image, &opts).unwrap_or_else(|e| panic!("{e}")),
            clocks: 0,
            settles: 0,
            pins: AhbIn::default(),
            case: case.to_string(),
            first_mismatch: None,
        }
    }

    fn compare(&mut self, phase: &str) -> Result<(), HwError> {
        let (a, b) = (self.rust.sample(), self.vl.sample());
        if a == b {
            return Ok(());
        }
        let f = |o: &AhbOut| [("hrdata", o.hrdata), ("hreadyout", o.hreadyout as u32), ("hresp", o.hresp as u32), ("irq", o.irq as u32)];
        let sig = f(&a)
            .iter()
            .zip(f(&b))
            .find(|(x, y)| x.1 != y.1)
            .map(|(x, y)| format!("`{}`: RustHDL {:#x}, Verilator {:#x}", x.0, x.1, y.1))
            .unwrap_or_default();
        let msg = format!(
            "coprocessor {}, {}: first difference at clock {} {phase}: signal {sig}\n  pins: {:x?}\n  RustHDL {a:x?}\n  Verilator {b:x?}",
            self.top, self.case, self.clocks, self.pins
        );
        self.first_mismatch.get_or_insert(msg.clone());
        Err(HwError::Check(msg))
    }
}

impl AhbPins for SharedBoth {
    fn word_bits(&self) -> u32 {
        self.0.borrow().rust.word_bits()
    }
    fn drive(&mut self, pins: &AhbIn) {
        let mut b = self.0.borrow_mut();
        b.pins = *pins;
        b.rust.drive(pins);
        b.vl.drive(pins);
    }
    fn settle(&mut self) -> Result<(), HwError> {
        let mut b = self.0.borrow_mut();
        b.rust.settle()?;
        b.vl.settle()?;
        b.settles += 1;
        b.compare("with the clock low (settled inputs)")
    }
    fn clock(&mut self) -> Result<(), HwError> {
        let mut b = self.0.borrow_mut();
        b.rust.clock()?;
        b.vl.clock()?;
        let r = b.compare("after the rising edge");
        b.clocks += 1;
        r
    }
    fn sample(&self) -> AhbOut {
        self.0.borrow().rust.sample()
    }
}

fn image_cached() -> &'static UcodeImage {
    static I: OnceLock<UcodeImage> = OnceLock::new();
    I.get_or_init(image)
}

/// What the random bus test does.
#[derive(Clone, Debug)]
enum Op {
    Write(u32, u32),
    Read(u32),
    /// Pins with no protocol: random address, transfer type, size, HREADY, and resets.
    Raw(Vec<AhbIn>),
    Idle(u64),
    /// Starts a command and polls STATUS until it is done (bounded).
    Command(u32),
}

fn offset(rng: &mut StdRng) -> u32 {
    let regs = regmap::REGISTERS;
    match rng.gen_range(0..5) {
        0 | 1 => regs[rng.gen_range(0..regs.len())].offset,
        2 | 3 => regmap::MEM.offset + 4 * rng.gen_range(0..2500),
        _ => rng.gen::<u32>() & (regmap::APERTURE_BYTES - 1),
    }
}

fn bus_ops(seed: u64, n: usize) -> Vec<Op> {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut ops = Vec::new();
    for _ in 0..n {
        ops.push(match rng.gen_range(0..20) {
            0..=7 => Op::Write(offset(&mut rng), if rng.gen_bool(0.5) { rng.gen() } else { rng.gen_range(0..0x4000) }),
            8..=14 => Op::Read(offset(&mut rng)),
            15 | 16 => Op::Raw(
                (0..rng.gen_range(1..8))
                    .map(|_| AhbIn {
                        hresetn: rng.gen_bool(0.95),
                        hsel: rng.gen_bool(0.6),
                        haddr: offset(&mut rng) ^ if rng.gen_bool(0.2) { rng.gen_range(1..4) } else { 0 },
                        htrans: rng.gen_range(0..4),
                        hwrite: rng.gen(),
                        hsize: if rng.gen_bool(0.8) { HSIZE_WORD } else { rng.gen_range(0..8) },
                        hwdata: rng.gen(),
                        hready: rng.gen_bool(0.8),
                    })
                    .collect(),
            ),
            17 => Op::Idle(rng.gen_range(1..20)),
            _ => {
                // START_PREDICT, START_UPDATE or START_STEP with ROWS (6, 14 or a bad value) and a form.
                let start = [regmap::CTRL_START_PREDICT, regmap::CTRL_START_UPDATE, regmap::CTRL_START_STEP][rng.gen_range(0..3)].mask();
                let rows = [regmap::ROWS_IMU, regmap::ROWS_FULL, rng.gen_range(0..16)][rng.gen_range(0..3)];
                Op::Command(start | rows << regmap::CTRL_ROWS.lsb | (rng.gen::<u32>() & 1) << regmap::CTRL_UPDATE_FORM.lsb)
            }
        });
    }
    ops
}

fn run_bus_case(seed: u64, n: usize) -> Result<(u64, u32), String> {
    let case = format!("case {seed:#x} ({n} bus operations)");
    let both = SharedBoth(Rc::new(RefCell::new(Both::new(image_cached(), seed as u32 | 1, &case))));
    let fail = |b: &SharedBoth, e: String| b.0.borrow().first_mismatch.clone().unwrap_or(e);
    let mut m = AhbMaster::from_pins(Box::new(both.clone())).map_err(|e| fail(&both, e.to_string()))?;
    let mut commands = 0;
    // Random memory contents first (the core's commands then compute on them).
    let mut rng = StdRng::seed_from_u64(seed ^ 0xdada);
    for i in 0..qekf_core::memmap::MemMap::new().words as u32 {
        if rng.gen_bool(0.25) {
            let _ = m.transfer(true, regmap::MEM.offset + 4 * i, rng.gen::<u32>() >> rng.gen_range(0..24));
        }
    }
    for op in bus_ops(seed, n) {
        let r = match op {
            Op::Write(o, d) => m.transfer(true, o, d).map(|_| ()),
            Op::Read(o) => m.transfer(false, o, 0).map(|_| ()),
            Op::Idle(k) => m.idle(k).map_err(qekf::hw::rtl::BusFault::Sim),
            Op::Raw(pins) => {
                let mut p = both.clone();
                let mut r = Ok(());
                for x in pins {
                    p.drive(&x);
                    r = p.settle().and_then(|_| p.clock());
                    if r.is_err() {
                        break;
                    }
                }
                // Back to the master's idle pins.
                r.and_then(|_| m.idle(1)).map_err(qekf::hw::rtl::BusFault::Sim)
            }
            Op::Command(ctrl) => {
                commands += 1;
                let mut r = m.transfer(true, regmap::CTRL.offset, ctrl).map(|_| ());
                for _ in 0..12_000 {
                    match m.transfer(false, regmap::STATUS.offset, 0) {
                        Ok(s) if s & regmap::STATUS_BUSY.mask() == 0 => break,
                        Ok(_) => {}
                        Err(e) => {
                            r = Err(e);
                            break;
                        }
                    }
                }
                r
            }
        };
        if let Some(msg) = both.0.borrow().first_mismatch.clone() {
            return Err(msg);
        }
        // An ERROR response or a hung transfer is the same in both simulators: carry on.
        if let Err(qekf::hw::rtl::BusFault::Sim(e)) = r {
            return Err(format!("{case}: simulation failed: {e}"));
        }
    }
    let b = both.0.borrow();
    Ok((b.clocks, commands))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 6, max_shrink_iters: 0, ..ProptestConfig::default() })]

    /// Random bus transfers (registers, the window, unmapped and misaligned addresses, wrong
    /// sizes, protocol-free pins, resets) and commands on random memory, clock by clock.
    #[test]
    fn coprocessor_random_bus_rusthdl_equals_verilator(seed in any::<u64>(), n in 40usize..120) {
        let (clocks, _) = run_bus_case(seed, n).map_err(TestCaseError::fail)?;
        prop_assert!(clocks > 2 * n as u64, "{clocks} clocks for {n} operations");
    }
}

/// The vendored trace's first steps through the M3 driver, both simulators in lock step behind
/// one master: every predict and update, every clock.
#[test]
fn coprocessor_trace_commands_rusthdl_equals_verilator_every_clock() {
    trace_commands_in_lockstep(image_cached(), 6);
}

/// The same at 4 and 8 MAC lanes (L pairs per term word, 2L memory copies; at 8 lanes the
/// packed operands are 208 bits wide).
#[test]
fn multi_lane_coprocessor_trace_commands_rusthdl_equals_verilator_every_clock() {
    for (lanes, steps) in [(4, 4), (8, 3)] {
        let img = UcodeImage::for_plan(&plan(), lanes).unwrap();
        trace_commands_in_lockstep(&img, steps);
    }
}

fn trace_commands_in_lockstep(image: &UcodeImage, steps: usize) {
    let f = lockstep_run(image, &Trace::vendored().unwrap(), steps, None);
    // The default gate: every update pauses at the gate and resumes (CYCLES per segment).
    assert!(f.engine.coproc.commands.iter().all(|c| c.gate_cycles.is_some()), "{:?}", f.engine.coproc.commands);
}

/// The outlier trace with thresholds that reject groups: the pause, the host's patches and the
/// resume in lock step, every clock.
#[test]
fn coprocessor_gated_outlier_trace_rusthdl_equals_verilator_every_clock() {
    let steps = 10;
    let th = outlier_thresholds(&plan(), steps);
    let f = lockstep_run(image_cached(), &outlier_trace(), steps, Some(th));
    assert!(f.stats.gate.total() > 0, "{}", f.stats.gate);
}

/// `steps` steps of `trace` through the driver with both simulators in lock step behind one
/// master (the gate at `th`, or the setup's).
fn lockstep_run(image: &UcodeImage, trace: &Trace, steps: usize, th: Option<qekf_core::gate::Thresholds>) -> Filter<CoprocEngine<RtlCoprocessor>> {
    let both = SharedBoth(Rc::new(RefCell::new(Both::new(image, 0x7ace, &format!("L = {}, first {steps} steps, gate {th:?}", image.lanes)))));
    let master = AhbMaster::from_pins(Box::new(both.clone())).unwrap();
    let co = RtlCoprocessor::with_master(image.clone(), master, "lockstep").unwrap();
    let plan = plan();
    let mut f =
        Filter::new(Setup::vendored().unwrap(), Variant::Published, LossPolicy::ReuseLast, CoprocEngine::new(co, &plan, UpdateForm::Symmetric));
    if let Some(th) = th {
        f = f.with_gate(Some(th));
    }
    f.initialise(&trace.samples[0]);
    for s in &trace.samples[1..=steps] {
        f.step(s);
        if let Some(m) = both.0.borrow().first_mismatch.clone() {
            panic!("{m}");
        }
    }
    let commands = &f.engine.coproc.commands;
    assert_eq!(commands.len(), steps, "one step command (prediction and update) per step: {commands:?}");
    assert!(commands.iter().all(|c| c.with_predict), "{commands:?}");
    assert!(commands.iter().all(|c| c.cycles > 0 && c.bus_clocks > c.cycles as u64 && c.not_pd.is_none()), "{commands:?}");
    {
        let b = both.0.borrow();
        assert!(b.clocks >= f.engine.coproc.bus_counters().clocks && b.settles > 0, "{} clocks compared", b.clocks);
    }
    for rec in &f.engine.coproc.commands {
        let segs = f.engine.coproc.modelled_segments(rec).unwrap();
        assert_eq!((rec.cycles as u64, rec.gate_cycles.map(u64::from)), (segs.iter().sum(), rec.gate_cycles.map(|_| segs[0])), "{rec:?}");
    }
    f
}

/// The outlier trace gated on the `verilator` engine: the fixed engine's states byte for byte,
/// the same decision at every step, groups rejected.
#[test]
fn outlier_trace_gated_verilator_equals_fixed() {
    let steps = 12;
    let plan = plan();
    let th = outlier_thresholds(&plan, steps);
    let trace = outlier_trace();
    let opts = VerilatorOptions { seed: 777, ..VerilatorOptions::default() };
    let vl = verilator_coprocessor(image_cached().clone(), &opts).unwrap_or_else(|e| panic!("{e}"));
    let setup = Setup::vendored().unwrap();
    let mut fixed =
        Filter::new(setup.clone(), Variant::Published, LossPolicy::ReuseLast, qekf::qmodel::FixedEngine::fixed(&plan, UpdateForm::Symmetric))
            .with_gate(Some(th));
    let mut v =
        Filter::new(setup, Variant::Published, LossPolicy::ReuseLast, CoprocEngine::new(vl, &plan, UpdateForm::Symmetric)).with_gate(Some(th));
    fixed.initialise(&trace.samples[0]);
    v.initialise(&trace.samples[0]);
    for (k, s) in trace.samples[1..=steps].iter().enumerate() {
        let (a, b) = (fixed.step(s), v.step(s));
        assert_eq!((&a.failure, a.rows, a.gate), (&b.failure, b.rows, b.gate), "step {}", k + 1);
        assert!(fixed.x == v.x && fixed.engine.covariance() == v.engine.covariance(), "step {}: states differ", k + 1);
    }
    assert_eq!(fixed.stats.gate, v.stats.gate);
    assert!(v.stats.gate.gyro > 0 && v.stats.gate.marker > 0, "{}", v.stats.gate);
    for rec in &v.engine.coproc.commands {
        assert_eq!(rec.cycles as u64, v.engine.coproc.modelled_cycles(rec).unwrap(), "{rec:?}");
    }
}

/// The `verilator` engine on its own (its build, its seed) against the `rtl` engine: the same
/// states after every step, the same CYCLES, bus clocks and polls for every command.
#[test]
fn verilator_engine_equals_rtl_engine_states_and_cycles() {
    let steps = 5;
    let plan = plan();
    let trace = Trace::vendored().unwrap();
    let opts = VerilatorOptions { seed: 12345, ..VerilatorOptions::default() };
    let vl = verilator_coprocessor(image_cached().clone(), &opts).unwrap_or_else(|e| panic!("{e}"));
    let rtl = RtlCoprocessor::with_image(image_cached().clone()).unwrap();
    let mut a =
        Filter::new(Setup::vendored().unwrap(), Variant::Published, LossPolicy::ReuseLast, CoprocEngine::new(vl, &plan, UpdateForm::Symmetric));
    let mut b =
        Filter::new(Setup::vendored().unwrap(), Variant::Published, LossPolicy::ReuseLast, CoprocEngine::new(rtl, &plan, UpdateForm::Symmetric));
    a.initialise(&trace.samples[0]);
    b.initialise(&trace.samples[0]);
    for (k, s) in trace.samples[1..=steps].iter().enumerate() {
        a.step(s);
        b.step(s);
        assert!(a.x == b.x && a.engine.covariance() == b.engine.covariance(), "step {}: states differ between verilator and rtl", k + 1);
    }
    assert_eq!(a.engine.coproc.commands, b.engine.coproc.commands, "command records (CYCLES, bus clocks, polls)");
    assert_eq!(a.engine.coproc.command_digest(), b.engine.coproc.command_digest());
    assert_eq!(a.engine.coproc.bus_counters().clocks, b.engine.coproc.bus_counters().clocks);
    assert!(a.engine.coproc.report().starts_with("verilator coprocessor: "));
}

/// The ROM files are read at the absolute path the Verilog names, so the model runs from any
/// working directory; the path is in the Verilog.
#[test]
fn rom_files_are_read_at_an_absolute_path() {
    let img = image_cached();
    let files = generate_coproc_verilog_with_rom_prefix(img, "/abs/dir/").unwrap();
    let top = top_module_name(img.word_bits, img.lanes);
    let text: String = files.iter().filter(|(n, _)| n.ends_with(".v")).map(|(_, t)| t.as_str()).collect();
    assert!(text.contains(&format!("/abs/dir/{top}_ops.hex")) && text.contains(&format!("/abs/dir/{top}_term_loops.hex")));
    let dir = build_dir();
    assert!(dir.is_absolute() || std::env::var_os("QEKF_VERILATOR_DIR").is_some(), "{}", dir.display());
}

/// A VCD build writes a waveform with the top's pins in it.
#[test]
fn vcd_waveform_of_the_coprocessor() {
    let dir = tempfile::tempdir().unwrap();
    let vcd = dir.path().join("coproc.vcd");
    let opts = VerilatorOptions { seed: 3, vcd: Some(vcd.clone()), vcd_clocks: Some(50), build_dir: None };
    let top = VerilatorTop::new(image_cached(), &opts).unwrap_or_else(|e| panic!("{e}"));
    let mut m = AhbMaster::from_pins(Box::new(top)).unwrap();
    let id = m.transfer(false, regmap::ID.offset, 0).unwrap();
    assert_eq!(id, regmap::ID_VALUE);
    m.idle(100).unwrap();
    drop(m);
    let text = std::fs::read_to_string(&vcd).unwrap();
    for sig in ["hclk", "hresetn", "haddr", "hrdata", "hreadyout"] {
        assert!(text.contains(&format!(" {sig} ")), "no {sig} in the VCD");
    }
    // 50 clocks dumped, two samples each, then closed.
    let stamps = text.lines().filter(|l| l.starts_with('#')).count();
    assert!((90..=102).contains(&stamps), "{stamps} time stamps");
}
