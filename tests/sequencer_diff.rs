//! The sequencer's `Verilog::Custom` blocks alone, RustHDL's simulation (the hand-written
//! `update()` and its models) against their Verilog in Verilator, under random stimulus within
//! each block's contract, every output every clock (after the settle with the clock low and
//! after the rising edge), on the shipped plan's microcode:
//! - the term fetch (`hw::fetch::TermFetch`: the term generator of `hw::termgen`, its prefetch
//!   queue, the scoreboard and the X-stage operand flags; model `hw::ucode::LoopGen` behind
//!   `hw::prefetch::Prefetch`) at L = 1, 2, 4 and 8;
//! - the op ROM (`hw::coproc::OpRom`: its prefetch queue reading a block RAM a clock ahead, the
//!   entry table's first two headers, the shape table, the exponent file and `haz_d`).
//!
//! The whole coprocessor runs these blocks too (`tests/hw_coproc.rs`, `tests/verilator_diff.rs`),
//! but only as the sequencer drives them: here pop patterns, loads in mid-stream, a step's
//! chained second stream, resets and scoreboard traffic the program never makes are covered.
//! The contract (what the core guarantees): it pops, asserts `go` and pushes a write of the
//! head's dst only with a word at the head (`hv`; the term fetch pops and issues only when the
//! core goes, `pop_if` and `issue_if` gated by `go`), and reads what the head decodes to only then
//! (with an empty queue the Verilog's head register holds a stale word; the model's is zero).
//!
//! Verilator is required (`.ci/run` installs it).

use std::sync::{Arc, OnceLock};

use qekf::hw::bits::{from_bits, to_bits};
use qekf::hw::coproc::{term_stream, OpRom, DEFAULT_WORD_BITS};
use qekf::hw::fetch::{TermFetch, AHEAD, AHEAD_DST_BITS, DEPTH, DST_BITS, TERM_STREAM_BITS};
use qekf::hw::mac::{RSHIFT_BITS, SHIFT_BITS};
use qekf::hw::termgen::term_rom_hex;
use qekf::hw::ucode::{term_bits, CompactImage, UcodeImage, CMD_OP_BITS, EXP_BITS, FOLD_FIELD, MEM_ADDR_BITS, SHAPE_BITS, TMP_FIELD};
use qekf::hw::verilator::{default_build_dir, verilate};
use qekf::qmodel::Ranges;
use qekf::setup::Setup;
use qekf::trace::Trace;
use qekf_core::qformat::Rounding;
use qekf_sim::VerilatedTop;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rust_hdl::prelude::*;

/// A block's ports as (name, bits), inputs and outputs, and the outputs read only with a word
/// at the head.
struct Ports {
    ins: Vec<(&'static str, usize)>,
    outs: Vec<(&'static str, usize)>,
    head_only: &'static [&'static str],
}

/// The Verilator harness takes ports of up to 64 bits: a wrapper `wrap` around RustHDL's `top`
/// that splits every port into 64-bit chunks `{name}_{k}`.
fn wrapper(p: &Ports) -> String {
    let range = |w: usize| if w == 1 { String::new() } else { format!("[{}:0] ", w - 1) };
    // As RustHDL writes a module (what the harness's port parser reads): the names, then one
    // declaration a line.
    let (mut names, mut decl) = (vec!["clock".to_string()], vec!["input wire clock;".to_string()]);
    let mut conn = vec![".clock(clock)".to_string()];
    let mut body = String::new();
    for (dir, list) in [("input", &p.ins), ("output", &p.outs)] {
        for (n, w) in list {
            body += &format!("wire {}{n};\n", range(*w));
            conn.push(format!(".{n}({n})"));
            for (k, lo) in (0..*w).step_by(64).enumerate() {
                let hi = (lo + 64).min(*w) - 1;
                names.push(format!("{n}_{k}"));
                decl.push(format!("{dir} wire {}{n}_{k};", range(hi - lo + 1)));
                let part = if *w == 1 { String::new() } else { format!("[{hi}:{lo}]") };
                body += &if dir == "input" { format!("assign {n}{part} = {n}_{k};\n") } else { format!("assign {n}_{k} = {n}{part};\n") };
            }
        }
    }
    format!("module wrap({});\n{}\n{body}top dut(\n   {}\n);\nendmodule\n", names.join(","), decl.join("\n"), conn.join(",\n   "))
}

/// The shipped plan's microcode at L lanes (the calibration once per test binary).
fn image(lanes: u32) -> UcodeImage {
    static R: OnceLock<Ranges> = OnceLock::new();
    let ranges = R.get_or_init(|| Ranges::calibrate(&Setup::vendored().unwrap(), &Trace::vendored().unwrap(), true));
    let plan = ranges.plan(DEFAULT_WORD_BITS, Rounding::Nearest, 1).unwrap();
    UcodeImage::for_plan(&plan, lanes).unwrap()
}

/// A block under test: RustHDL's circuit with its raw ports (in the order of its [`Ports`]).
trait Dut: Block {
    fn set_clock(&mut self, high: bool);
    fn apply(&mut self, v: &[u128]);
    fn sample(&self) -> Vec<u128>;
}

/// `clocks` clocks through both simulators, the inputs of each from `stim` (given the outputs
/// before it); `Err` names the first difference. Returns how many clocks had a word at the
/// head and a hazard up.
fn lockstep<D: Dut>(
    block: &str,
    dut: &mut D,
    ports: &Ports,
    vl: &mut VerilatedTop,
    clocks: usize,
    mut stim: impl FnMut(usize, &[u128]) -> Vec<u128>,
    hazard: usize,
) -> Result<usize, String> {
    let port = |vl: &VerilatedTop, n: &str| vl.port(n).ok_or_else(|| format!("{block}: no port `{n}` in the wrapper"));
    let chunks = |vl: &VerilatedTop, list: &[(&str, usize)]| -> Result<Vec<Vec<usize>>, String> {
        list.iter().map(|(n, w)| (0..w.div_ceil(64)).map(|k| port(vl, &format!("{n}_{k}"))).collect()).collect()
    };
    let clk = port(vl, "clock")?;
    let (in_idx, out_idx) = (chunks(vl, &ports.ins)?, chunks(vl, &ports.outs)?);
    let settle = |dut: &mut D, high: bool| -> Result<(), String> {
        dut.set_clock(high);
        simulate(dut, 64).then_some(()).ok_or_else(|| format!("{block}: RustHDL did not settle"))
    };
    settle(dut, false)?;
    let mut hazards = 0;
    for k in 0..clocks {
        let v = stim(k, &dut.sample());
        dut.apply(&v);
        for (idx, &x) in in_idx.iter().zip(&v) {
            for (c, &i) in idx.iter().enumerate() {
                vl.set(i, (x >> (64 * c)) as u64);
            }
        }
        for (phase, high) in [("with the clock low", false), ("after the rising edge", true)] {
            settle(dut, high)?;
            vl.set(clk, high as u64);
            vl.eval();
            let want = dut.sample();
            let hv = want[0] == 1;
            hazards += (high && hv && want[hazard] == 1) as usize;
            for (j, ((n, _), idx)) in ports.outs.iter().zip(&out_idx).enumerate() {
                if !hv && ports.head_only.contains(n) {
                    continue;
                }
                let got = idx.iter().enumerate().fold(0u128, |a, (c, &i)| a | (vl.get(i) as u128) << (64 * c));
                if got != want[j] {
                    return Err(format!(
                        "{block}: first difference at clock {k} {phase}: `{n}`: RustHDL {:#x}, Verilator {got:#x} (inputs {v:x?})",
                        want[j]
                    ));
                }
            }
        }
    }
    Ok(hazards)
}

// ---------------------------------------------------------------------------------------------
// The term fetch
// ---------------------------------------------------------------------------------------------

fn fetch_ports(l: usize) -> Ports {
    Ports {
        ins: vec![
            ("reset", 1),
            ("load", 1),
            ("e_first", TERM_STREAM_BITS),
            ("chain", 1),
            ("e_next", TERM_STREAM_BITS),
            ("pop_if", 1),
            ("issue_if", 1),
            ("wb", 1),
            ("dst", MEM_ADDR_BITS),
            ("go", 1),
            ("own_load", 1),
            ("s_keep", 1),
            ("s_dst", MEM_ADDR_BITS),
        ],
        outs: vec![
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
            ("x_bfold", l),
            ("x_atmp0", 1),
        ],
        head_only: &["raddr_a", "raddr_b", "haz_b", "haz_t"],
    }
}

impl<const TB: usize, const L: usize, const LA: usize> Dut for TermFetch<TB, L, LA> {
    fn set_clock(&mut self, high: bool) {
        self.clock.next = Clock { clk: high };
    }
    fn apply(&mut self, v: &[u128]) {
        self.reset.next = v[0] == 1;
        self.load.next = v[1] == 1;
        self.e_first.next = to_bits(v[2]);
        self.chain.next = v[3] == 1;
        self.e_next.next = to_bits(v[4]);
        self.pop_if.next = v[5] == 1;
        self.issue_if.next = v[6] == 1;
        self.wb.next = v[7] == 1;
        self.dst.next = to_bits(v[8]);
        self.go.next = v[9] == 1;
        self.own_load.next = v[10] == 1;
        self.s_keep.next = v[11] == 1;
        self.s_dst.next = to_bits(v[12]);
    }
    fn sample(&self) -> Vec<u128> {
        vec![
            self.hv.val() as u128,
            from_bits(self.d_w.val()),
            from_bits(self.d_dst.val()),
            from_bits(self.raddr_a.val()),
            from_bits(self.raddr_b.val()),
            self.haz_b.val() as u128,
            self.haz_t.val() as u128,
            from_bits(self.x_atmp.val()),
            from_bits(self.x_btmp.val()),
            from_bits(self.x_bzero.val()),
            from_bits(self.x_bfold.val()),
            self.x_atmp0.val() as u128,
        ]
    }
}

/// Random loads (one of the plan's term streams, often with a chained second), pops of a
/// word at the head, resets, and scoreboard writes, many of the head's own read addresses.
fn fetch_case<const TB: usize, const L: usize, const LA: usize>(seed: u64, clocks: usize) -> Result<Stats, String> {
    assert_eq!(TB, term_bits(L as u32));
    let img = image(L as u32);
    let compact = Arc::new(CompactImage::new(&img).unwrap());
    let streams: Vec<u128> =
        (0..img.commands.len()).filter(|&c| compact.commands[c].count > 0).map(|c| term_stream(&img, &compact, c) as u128).collect();
    assert!(streams.len() >= 2, "the plan's commands with term streams");
    let dir = default_build_dir().join(format!("term-fetch-l{L}"));
    std::fs::create_dir_all(&dir).unwrap();
    let rom = dir.join("term_loops.hex");
    std::fs::write(&rom, term_rom_hex(&compact, L)).unwrap();
    let mut dut = TermFetch::<TB, L, LA>::new(compact.clone(), rom.to_str().unwrap());
    dut.connect_all();
    let ports = fetch_ports(L);
    let sources = vec![("top.v".to_string(), generate_verilog(&dut)), ("wrap.v".to_string(), wrapper(&ports))];
    let mut vl = verilate(&sources, "wrap", &default_build_dir(), false, seed as u32 | 1).map_err(|e| format!("verilate: {e}"))?;
    let mut rng = StdRng::seed_from_u64(seed);
    let mut stats = Stats::default();
    let mut idle = 0;
    let stim = |k: usize, now: &[u128]| {
        let hv = now[0] == 1;
        idle = if hv { 0 } else { idle + 1 };
        // The head's read addresses, so that writes hit them (the hazards).
        let (ra, rb) = (now[3], now[4]);
        let mut pick = |rng: &mut StdRng| -> u128 {
            let j = rng.gen_range(0..L) * MEM_ADDR_BITS;
            match rng.gen_range(0..10) {
                0..=2 => (ra >> j) & 0xFFF,
                3..=5 => (rb >> j) & 0xFFF,
                6 => [TMP_FIELD, FOLD_FIELD][rng.gen_range(0..2)] as u128,
                _ => rng.gen_range(0..1 << MEM_ADDR_BITS),
            }
        };
        let load = rng.gen_bool(0.01) || idle > 6 || k == 0;
        if load {
            idle = 0;
        }
        let dst = pick(&mut rng);
        let v = vec![
            rng.gen_bool(0.003) as u128,
            load as u128,
            streams[rng.gen_range(0..streams.len())],
            rng.gen_bool(0.4) as u128,
            streams[rng.gen_range(0..streams.len())],
            (hv && rng.gen_bool(0.75)) as u128,
            rng.gen_bool(0.6) as u128,
            rng.gen_bool(0.5) as u128,
            dst,
            (hv && rng.gen_bool(0.85)) as u128,
            rng.gen_bool(0.3) as u128,
            // A serial op in flight (its dst often one the head reads).
            rng.gen_bool(0.3) as u128,
            pick(&mut rng),
        ];
        stats.loads += load as usize;
        // The fetch pops when the sequencer goes (`pop = go && pop_if`).
        stats.pops += (v[5] & v[9]) as usize;
        v
    };
    let hazards = lockstep(&format!("term fetch, L = {L}, seed {seed:#x}"), &mut dut, &ports, &mut vl, clocks, stim, 5)?;
    Ok(Stats { hazards, ..stats })
}

/// What the stimulus did (checked, so that a weak one fails).
#[derive(Debug, Default)]
struct Stats {
    loads: usize,
    pops: usize,
    hazards: usize,
    serial_hazards: usize,
    thresholds: usize,
}

fn fetch_run<const TB: usize, const L: usize, const LA: usize>() {
    for seed in [1u64, 0x5eed_0000 + L as u64] {
        let s = fetch_case::<TB, L, LA>(seed, 6_000).unwrap_or_else(|e| panic!("{e}"));
        // Many streams started, most words read, hazards seen at the head.
        assert!(s.loads > 50 && s.pops > 2_000 && s.hazards > 100, "term fetch, L = {L}: weak stimulus {s:?}");
    }
}

#[test]
fn term_fetch_rusthdl_equals_verilator_l1() {
    fetch_run::<24, 1, 12>();
}

#[test]
fn term_fetch_rusthdl_equals_verilator_l2() {
    fetch_run::<50, 2, 24>();
}

#[test]
fn term_fetch_rusthdl_equals_verilator_l4() {
    fetch_run::<100, 4, 48>();
}

#[test]
fn term_fetch_rusthdl_equals_verilator_l8() {
    fetch_run::<200, 8, 96>();
}

// ---------------------------------------------------------------------------------------------
// The op ROM
// ---------------------------------------------------------------------------------------------

fn op_rom_ports() -> Ports {
    Ports {
        ins: vec![
            ("load", 1),
            ("e_first", CMD_OP_BITS),
            ("chain", 1),
            ("e_next", CMD_OP_BITS),
            ("pop", 1),
            ("reset", 1),
            ("exp_we", 1),
            ("exp_waddr", 4),
            ("exp_wdata", EXP_BITS),
            ("sb_w", AHEAD),
            ("sb_dst", AHEAD_DST_BITS),
            ("sb_push", 1),
            ("s_keep", 1),
            ("s_dst", MEM_ADDR_BITS),
        ],
        outs: vec![
            ("hv", 1),
            ("kind", 2),
            ("n", 4),
            ("first", 2),
            ("sub", 1),
            ("dst", MEM_ADDR_BITS),
            ("shape", SHAPE_BITS),
            ("scale_psh", SHIFT_BITS),
            ("scale_rsh", RSHIFT_BITS),
            ("haz_d", 1),
            ("fold_k", W),
            ("haz_s", 1),
            ("sqrt_thr", W),
        ],
        head_only: &["kind", "n", "first", "sub", "dst", "shape", "scale_psh", "scale_rsh", "haz_d", "fold_k", "haz_s", "sqrt_thr"],
    }
}

/// The op ROM's word length (the default build's).
const W: usize = 26;

impl Dut for OpRom<W> {
    fn set_clock(&mut self, high: bool) {
        self.clock.next = Clock { clk: high };
    }
    fn apply(&mut self, v: &[u128]) {
        self.load.next = v[0] == 1;
        self.e_first.next = to_bits(v[1]);
        self.chain.next = v[2] == 1;
        self.e_next.next = to_bits(v[3]);
        self.pop.next = v[4] == 1;
        self.reset.next = v[5] == 1;
        self.exp_we.next = v[6] == 1;
        self.exp_waddr.next = to_bits(v[7]);
        self.exp_wdata.next = to_bits(v[8]);
        self.sb_w.next = to_bits(v[9]);
        self.sb_dst.next = to_bits(v[10]);
        self.sb_push.next = v[11] == 1;
        self.s_keep.next = v[12] == 1;
        self.s_dst.next = to_bits(v[13]);
    }
    fn sample(&self) -> Vec<u128> {
        vec![
            self.hv.val() as u128,
            from_bits(self.kind.val()),
            from_bits(self.n.val()),
            from_bits(self.first.val()),
            self.sub.val() as u128,
            from_bits(self.dst.val()),
            from_bits(self.shape.val()),
            from_bits(self.scale_psh.val()),
            from_bits(self.scale_rsh.val()),
            self.haz_d.val() as u128,
            from_bits(self.fold_k.val()),
            self.haz_s.val() as u128,
            from_bits(self.sqrt_thr.val()),
        ]
    }
}

/// Random loads of the plan's op streams (often chained), pops of a head, exponent writes, and
/// a scoreboard whose entries are often the head's dst.
fn op_rom_case(seed: u64, clocks: usize) -> Result<Stats, String> {
    assert_eq!(W as u32, DEFAULT_WORD_BITS);
    // At L = 4 (the op headers do not depend on L, but the folded addends' constants do: none
    // at L = 1).
    let img = image(4);
    let dir = default_build_dir().join("op-rom");
    std::fs::create_dir_all(&dir).unwrap();
    let rom = dir.join("ops.hex");
    std::fs::write(&rom, img.hex_files().0).unwrap();
    let streams: Vec<u128> = img.commands.iter().map(|c| c.op_word() as u128).collect();
    let mut dut = OpRom::<W>::new(&img, rom.to_str().unwrap());
    dut.connect_all();
    let ports = op_rom_ports();
    let sources = vec![("top.v".to_string(), generate_verilog(&dut)), ("wrap.v".to_string(), wrapper(&ports))];
    let mut vl = verilate(&sources, "wrap", &default_build_dir(), false, seed as u32 | 1).map_err(|e| format!("verilate: {e}"))?;
    let mut rng = StdRng::seed_from_u64(seed);
    let mut stats = Stats::default();
    let mut idle = 0;
    let stim = |k: usize, now: &[u128]| {
        let hv = now[0] == 1;
        idle = if hv { 0 } else { idle + 1 };
        let load = rng.gen_bool(0.01) || idle > 6 || k == 0;
        if load {
            idle = 0;
        }
        let head_dst = now[5];
        let mut sb_dst = 0u128;
        for s in 0..AHEAD {
            let d = if rng.gen_bool(0.3) {
                head_dst
            } else if rng.gen_bool(0.1) {
                TMP_FIELD as u128
            } else {
                rng.gen_range(0..1 << MEM_ADDR_BITS)
            };
            sb_dst |= d << (MEM_ADDR_BITS * s);
        }
        let v = vec![
            load as u128,
            streams[rng.gen_range(0..streams.len())],
            rng.gen_bool(0.4) as u128,
            streams[rng.gen_range(0..streams.len())],
            (hv && rng.gen_bool(0.75)) as u128,
            rng.gen_bool(0.003) as u128,
            rng.gen_bool(0.1) as u128,
            rng.gen_range(0..16),
            rng.gen_range(0..1 << EXP_BITS),
            rng.gen_range(0..1 << AHEAD),
            sb_dst,
            (hv && rng.gen_bool(0.3)) as u128,
            // A serial op in flight, its dst often the head's (or the head after a pop).
            rng.gen_bool(0.5) as u128,
            if rng.gen_bool(0.5) { head_dst } else { rng.gen_range(0..1 << MEM_ADDR_BITS) },
        ];
        stats.loads += load as usize;
        stats.pops += v[4] as usize;
        // haz_s up with a word at the head; a square root's threshold at the head (the streams
        // restart often, so few heads reach a Cholesky).
        stats.serial_hazards += (hv && now[11] == 1) as usize;
        stats.thresholds += (hv && now[12] != 0) as usize;
        v
    };
    let hazards = lockstep(&format!("op ROM, seed {seed:#x}"), &mut dut, &ports, &mut vl, clocks, stim, 9)?;
    Ok(Stats { hazards, ..stats })
}

#[test]
fn op_rom_rusthdl_equals_verilator() {
    for seed in [1u64, 0x0b5e_ed00] {
        let s = op_rom_case(seed, 6_000).unwrap_or_else(|e| panic!("{e}"));
        println!("op ROM, seed {seed:#x}: {s:?}");
        assert!(s.loads > 50 && s.pops > 2_000 && s.hazards > 100 && s.serial_hazards > 100, "op ROM: weak stimulus {s:?}");
    }
}
