//! The term fetch alone (`hw::fetch::TermFetch`: the term generator of `hw::termgen`, its
//! prefetch queue, the scoreboard and the X-stage operand flags), RustHDL's simulation (the
//! clock-level model `hw::ucode::LoopGen` behind `hw::prefetch::Prefetch`) against its
//! `Verilog::Custom` text in Verilator, at L = 1, 2, 4 and 8, on the shipped plan's loops.
//!
//! The whole coprocessor runs this block too (`tests/hw_coproc.rs`, `tests/verilator_diff.rs`),
//! but only as the sequencer drives it: here the stimulus is random within the block's
//! contract, so that pop patterns, loads in mid-stream, a step's chained second stream, resets
//! and scoreboard traffic the program never makes are covered. The contract (what the core
//! guarantees): it pops and asserts `go` only with a word at the head (`hv`), and the read
//! addresses and hazards are read only then (with an empty queue the Verilog's head register
//! holds a stale word; the model's is zero). Every other output is compared every clock, after
//! the settle with the clock low and after the rising edge.
//!
//! Verilator is required (`.ci/run` installs it).

use std::sync::Arc;

use qekf::hw::bits::{from_bits, to_bits};
use qekf::hw::coproc::{term_stream, DEFAULT_WORD_BITS};
use qekf::hw::fetch::{TermFetch, DEPTH, DST_BITS, TERM_STREAM_BITS};
use qekf::hw::termgen::term_rom_hex;
use qekf::hw::ucode::{term_bits, CompactImage, UcodeImage, MEM_ADDR_BITS, TMP_FIELD};
use qekf::hw::verilator::{default_build_dir, verilate};
use qekf::qmodel::Ranges;
use qekf::setup::Setup;
use qekf::trace::Trace;
use qekf_core::qformat::Rounding;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rust_hdl::prelude::*;

/// The block's ports as (name, bits): inputs, then outputs.
fn ports(l: usize) -> (Vec<(&'static str, usize)>, Vec<(&'static str, usize)>) {
    let ins = vec![
        ("reset", 1),
        ("load", 1),
        ("e_first", TERM_STREAM_BITS),
        ("chain", 1),
        ("e_next", TERM_STREAM_BITS),
        ("pop", 1),
        ("issue", 1),
        ("wb", 1),
        ("dst", MEM_ADDR_BITS),
        ("go", 1),
        ("own_load", 1),
    ];
    let outs = vec![
        ("hv", 1),
        ("d_w", DEPTH),
        ("d_dst", DST_BITS),
        ("raddr_a", MEM_ADDR_BITS * l),
        ("raddr_b", MEM_ADDR_BITS * l),
        ("haz_b", 1),
        ("haz_t", 1),
        ("x_atmp", l),
        ("x_btmp", l),
        ("x_bzero", l),
        ("x_atmp0", 1),
    ];
    (ins, outs)
}

/// The outputs read only with a word at the head (the contract in the module doc).
const HEAD_ONLY: [&str; 4] = ["raddr_a", "raddr_b", "haz_b", "haz_t"];

/// The Verilator harness takes ports of up to 64 bits: a wrapper around RustHDL's `top` that
/// splits every wider output into 64-bit chunks `{name}_{k}`.
fn wrapper(l: usize) -> String {
    let (ins, outs) = ports(l);
    let range = |w: usize| if w == 1 { String::new() } else { format!("[{}:0] ", w - 1) };
    // As RustHDL writes a module (what the harness's port parser reads): the names, then one
    // declaration a line.
    let (mut names, mut decl) = (vec!["clock".to_string()], vec!["input wire clock;".to_string()]);
    let mut conn = vec![".clock(clock)".to_string()];
    let mut body = String::new();
    for (n, w) in &ins {
        names.push(n.to_string());
        decl.push(format!("input wire {}{n};", range(*w)));
        conn.push(format!(".{n}({n})"));
    }
    for (n, w) in &outs {
        body += &format!("wire {}{n};\n", range(*w));
        conn.push(format!(".{n}({n})"));
        for (k, lo) in (0..*w).step_by(64).enumerate() {
            let hi = (lo + 64).min(*w) - 1;
            names.push(format!("{n}_{k}"));
            decl.push(format!("output wire {}{n}_{k};", range(hi - lo + 1)));
            body += &format!("assign {n}_{k} = {n}{};\n", if *w == 1 { String::new() } else { format!("[{hi}:{lo}]") });
        }
    }
    format!(
        "module tf_wrap({});\n{}\n{body}top fetch(\n   {}\n);\nendmodule\n",
        names.join(","),
        decl.join("\n"),
        conn.join(",\n   ")
    )
}

fn image(lanes: u32) -> UcodeImage {
    let ranges = Ranges::calibrate(&Setup::vendored().unwrap(), &Trace::vendored().unwrap(), true);
    let plan = ranges.plan(DEFAULT_WORD_BITS, Rounding::Nearest, 1).unwrap();
    UcodeImage::for_plan(&plan, lanes).unwrap()
}

/// `clocks` random clocks through both simulators; `Err` names the first difference.
fn case<const TB: usize, const L: usize, const LA: usize>(seed: u64, clocks: usize) -> Result<Stats, String> {
    assert_eq!(TB, term_bits(L as u32));
    let img = image(L as u32);
    let compact = Arc::new(CompactImage::new(&img).unwrap());
    let streams: Vec<u64> =
        (0..img.commands.len()).filter(|&c| compact.commands[c].count > 0).map(|c| term_stream(&img, &compact, c)).collect();
    assert!(streams.len() >= 2, "the plan's commands with term streams");
    let dir = default_build_dir().join(format!("term-fetch-l{L}"));
    std::fs::create_dir_all(&dir).unwrap();
    let rom = dir.join("term_loops.hex");
    std::fs::write(&rom, term_rom_hex(&compact, L)).unwrap();
    let mut dut = TermFetch::<TB, L, LA>::new(compact.clone(), rom.to_str().unwrap());
    dut.connect_all();
    let sources = vec![("top.v".to_string(), generate_verilog(&dut)), ("tf_wrap.v".to_string(), wrapper(L))];
    let mut vl = verilate(&sources, "tf_wrap", &default_build_dir(), false, seed as u32 | 1).map_err(|e| format!("verilate: {e}"))?;
    let (ins, outs) = ports(L);
    let port = |vl: &qekf_sim::VerilatedTop, n: &str| vl.port(n).unwrap_or_else(|| panic!("no port {n}"));
    let clk = port(&vl, "clock");
    let in_idx: Vec<usize> = ins.iter().map(|(n, _)| port(&vl, n)).collect();
    let out_idx: Vec<Vec<usize>> =
        outs.iter().map(|(n, w)| (0..w.div_ceil(64)).map(|k| port(&vl, &format!("{n}_{k}"))).collect()).collect();
    let mut rng = StdRng::seed_from_u64(seed);
    let mut stats = Stats::default();
    let sample = |dut: &TermFetch<TB, L, LA>| -> Vec<u128> {
        vec![
            dut.hv.val() as u128,
            from_bits(dut.d_w.val()),
            from_bits(dut.d_dst.val()),
            from_bits(dut.raddr_a.val()),
            from_bits(dut.raddr_b.val()),
            dut.haz_b.val() as u128,
            dut.haz_t.val() as u128,
            from_bits(dut.x_atmp.val()),
            from_bits(dut.x_btmp.val()),
            from_bits(dut.x_bzero.val()),
            dut.x_atmp0.val() as u128,
        ]
    };
    let settle = |dut: &mut TermFetch<TB, L, LA>, high: bool| {
        dut.clock.next = Clock { clk: high };
        assert!(simulate(dut, 64), "RustHDL did not settle");
    };
    settle(&mut dut, false);
    let mut idle = 0;
    for k in 0..clocks {
        let now = sample(&dut);
        let hv = now[0] == 1;
        idle = if hv { 0 } else { idle + 1 };
        // The head's read addresses, so that writes hit them (the hazards).
        let (ra, rb) = (now[3], now[4]);
        let pick = |rng: &mut StdRng| -> u64 {
            let j = rng.gen_range(0..L) as u32 * MEM_ADDR_BITS as u32;
            match rng.gen_range(0..10) {
                0..=2 => ((ra >> j) & 0xFFF) as u64,
                3..=5 => ((rb >> j) & 0xFFF) as u64,
                6 => TMP_FIELD as u64,
                _ => rng.gen_range(0..1 << MEM_ADDR_BITS),
            }
        };
        let load = (rng.gen_bool(0.01) || idle > 6 || k == 0) as u64;
        if load == 1 {
            idle = 0;
        }
        let v = vec![
            rng.gen_bool(0.003) as u64,
            load,
            streams[rng.gen_range(0..streams.len())],
            rng.gen_bool(0.4) as u64,
            streams[rng.gen_range(0..streams.len())],
            (hv && rng.gen_bool(0.75)) as u64,
            rng.gen_bool(0.6) as u64,
            rng.gen_bool(0.5) as u64,
            pick(&mut rng),
            (hv && rng.gen_bool(0.7)) as u64,
            rng.gen_bool(0.3) as u64,
        ];
        stats.loads += load as usize;
        stats.pops += v[5] as usize;
        dut.reset.next = v[0] == 1;
        dut.load.next = v[1] == 1;
        dut.e_first.next = to_bits(v[2] as u128);
        dut.chain.next = v[3] == 1;
        dut.e_next.next = to_bits(v[4] as u128);
        dut.pop.next = v[5] == 1;
        dut.issue.next = v[6] == 1;
        dut.wb.next = v[7] == 1;
        dut.dst.next = to_bits(v[8] as u128);
        dut.go.next = v[9] == 1;
        dut.own_load.next = v[10] == 1;
        for (&i, &x) in in_idx.iter().zip(&v) {
            vl.set(i, x);
        }
        for (phase, high) in [("with the clock low", false), ("after the rising edge", true)] {
            settle(&mut dut, high);
            vl.set(clk, high as u64);
            vl.eval();
            let want = sample(&dut);
            let hv = want[0] == 1;
            stats.haz += (hv && (want[5] == 1 || want[6] == 1)) as usize;
            for (j, ((n, _), idx)) in outs.iter().zip(&out_idx).enumerate() {
                if !hv && HEAD_ONLY.contains(n) {
                    continue;
                }
                let got = idx.iter().enumerate().fold(0u128, |a, (c, &i)| a | (vl.get(i) as u128) << (64 * c));
                if got != want[j] {
                    return Err(format!(
                        "L = {L}, seed {seed:#x}: first difference at clock {k} {phase}: `{n}`: RustHDL {:#x}, Verilator {got:#x} (inputs {v:?})",
                        want[j]
                    ));
                }
            }
        }
    }
    Ok(stats)
}

#[derive(Debug, Default)]
struct Stats {
    loads: usize,
    pops: usize,
    haz: usize,
}

fn run<const TB: usize, const L: usize, const LA: usize>() {
    for seed in [1u64, 0x5eed_0000 + L as u64] {
        let s = case::<TB, L, LA>(seed, 6_000).unwrap_or_else(|e| panic!("term fetch: {e}"));
        // The stimulus did what it is for: many streams started, most words read, hazards seen.
        assert!(s.loads > 50 && s.pops > 2_000 && s.haz > 100, "L = {L}: weak stimulus {s:?}");
    }
}

#[test]
fn term_fetch_rusthdl_equals_verilator_l1() {
    run::<24, 1, 12>();
}

#[test]
fn term_fetch_rusthdl_equals_verilator_l2() {
    run::<50, 2, 24>();
}

#[test]
fn term_fetch_rusthdl_equals_verilator_l4() {
    run::<100, 4, 48>();
}

#[test]
fn term_fetch_rusthdl_equals_verilator_l8() {
    run::<200, 8, 96>();
}
