//! Differential verification of generated Verilog against the RustHDL simulation, and lint.
//!
//! The same input vectors (one per clock) go through the RustHDL circuit (direct stepping,
//! [`run_rust`]) and through the generated Verilog in Icarus Verilog or Verilator
//! ([`run_hdl`]: a generated testbench reads the packed vectors with `$readmemh`, applies one
//! per clock while the clock is low, and after each rising edge writes the packed outputs).
//! Outputs are compared as bit patterns, so an `x` or `z` in the Verilog is a mismatch.
//!
//! Missing tools are an error ([`ToolError::Missing`]) that says how to install them, never a
//! silent pass.

use std::fmt;
use std::path::{Path, PathBuf};
use std::process::Command;

use super::bits::{from_signed, to_bits, to_signed, zext};
use super::mac::{MacCmd, MacIn, MacLane, CMD_BITS, RSHIFT_BITS, SHIFT_BITS};
use super::recip::RecipUnit;
use super::sqrt::{SqrtUnit, E_BITS};
use super::{Clocked, HwError};
use qekf_core::qformat::Rounding;

/// How to install the HDL tools (Debian/Ubuntu).
pub const INSTALL_HINT: &str = "apt-get install -y --no-install-recommends verilator iverilog yosys";

/// A port of a circuit under test (the clock excluded).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Port {
    pub name: &'static str,
    pub bits: u32,
}

const fn port(name: &'static str, bits: u32) -> Port {
    Port { name, bits }
}

/// A circuit that can be driven from, and sampled into, raw bit patterns.
pub trait VectorDut: Clocked {
    fn input_ports(&self) -> Vec<Port>;
    fn output_ports(&self) -> Vec<Port>;
    /// Drive the inputs (same order as `input_ports`).
    fn apply(&mut self, values: &[u128]);
    /// The outputs now (same order as `output_ports`).
    fn sample(&self) -> Vec<u128>;
}

/// One clock per vector: apply, [`Clocked::cycle`], sample.
pub fn run_rust<D: VectorDut>(dut: &mut D, vectors: &[Vec<u128>]) -> Result<Vec<Vec<u128>>, HwError> {
    let mut out = Vec::with_capacity(vectors.len());
    for v in vectors {
        dut.apply(v);
        dut.cycle()?;
        out.push(dut.sample());
    }
    Ok(out)
}

/// Clock rate of the RustHDL direct stepping: [`run_rust`] over `vectors`, in cycles per
/// second of wall time (for the report; not a test).
pub fn rust_cycles_per_second<D: VectorDut>(dut: &mut D, vectors: &[Vec<u128>]) -> Result<f64, HwError> {
    let t = std::time::Instant::now();
    run_rust(dut, vectors)?;
    Ok(vectors.len() as f64 / t.elapsed().as_secs_f64())
}

/// An HDL simulator.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Simulator {
    Icarus,
    Verilator,
}

/// A tool problem (not a mismatch).
#[derive(Debug, Clone)]
pub enum ToolError {
    /// The program is not installed.
    Missing { tool: &'static str },
    /// It ran and failed.
    Failed { command: String, output: String },
    /// Its output could not be read.
    Output(String),
}

impl fmt::Display for ToolError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ToolError::Missing { tool } => {
                write!(f, "`{tool}` is not installed (not on PATH); install the HDL tools with: {INSTALL_HINT}")
            }
            ToolError::Failed { command, output } => write!(f, "`{command}` failed:\n{output}"),
            ToolError::Output(e) => write!(f, "simulator output: {e}"),
        }
    }
}

impl std::error::Error for ToolError {}

fn run(cmd: &mut Command, tool: &'static str) -> Result<String, ToolError> {
    let shown = format!("{cmd:?}");
    let out = cmd.output().map_err(|e| match e.kind() {
        std::io::ErrorKind::NotFound => ToolError::Missing { tool },
        _ => ToolError::Failed { command: shown.clone(), output: e.to_string() },
    })?;
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    if out.status.success() {
        Ok(text)
    } else {
        Err(ToolError::Failed { command: shown, output: text })
    }
}

fn write_sources(dir: &Path, sources: &[(String, String)]) -> Result<Vec<PathBuf>, ToolError> {
    std::fs::create_dir_all(dir).map_err(|e| ToolError::Output(format!("{}: {e}", dir.display())))?;
    sources
        .iter()
        .map(|(name, text)| {
            let p = dir.join(name);
            std::fs::write(&p, text).map_err(|e| ToolError::Output(format!("{}: {e}", p.display())))?;
            Ok(p)
        })
        .collect()
}

/// `verilator --lint-only -Wall` on `sources` with top module `top`; returns its output.
/// Any warning fails (no waivers).
pub fn lint(sources: &[(String, String)], top: &str, dir: &Path) -> Result<String, ToolError> {
    let files = write_sources(dir, sources)?;
    run(Command::new("verilator").arg("--lint-only").arg("-Wall").arg("--top-module").arg(top).args(&files).current_dir(dir), "verilator")
}

/// Total width of `ports`.
fn width(ports: &[Port]) -> u32 {
    ports.iter().map(|p| p.bits).sum()
}

/// The ports' values concatenated (first port most significant) as hex digits, at any width
/// (the lane's inputs pass 128 bits at W = 32 since the folded addend's constant).
fn pack_hex(ports: &[Port], values: &[u128]) -> String {
    assert_eq!(ports.len(), values.len());
    // The last port is the least significant.
    let mut bits: Vec<bool> = vec![];
    for (p, &v) in ports.iter().zip(values).rev() {
        let z = zext(v as i128, p.bits);
        bits.extend((0..p.bits).map(|k| z >> k & 1 == 1));
    }
    super::bits::hex_lsb_first(&bits)
}

fn unpack(ports: &[Port], mut packed: u128) -> Vec<u128> {
    let mut out = vec![0; ports.len()];
    for (i, p) in ports.iter().enumerate().rev() {
        out[i] = zext(packed as i128, p.bits);
        packed = if p.bits >= 128 { 0 } else { packed >> p.bits };
    }
    out
}

/// The testbench: `vectors.hex` (one packed input word per line, first port in the high
/// bits) -> `outputs.hex` (one packed output word per clock).
pub fn testbench(top: &str, inputs: &[Port], outputs: &[Port], count: usize) -> String {
    let iw = width(inputs);
    let mut conns = vec![".clock(clock)".to_string()];
    let mut hi = iw;
    for p in inputs {
        conns.push(format!(".{}(cur[{}:{}])", p.name, hi - 1, hi - p.bits));
        hi -= p.bits;
    }
    let mut decls = String::new();
    for p in outputs {
        decls += &format!("   wire [{}:0] o_{};\n", p.bits - 1, p.name);
        conns.push(format!(".{0}(o_{0})", p.name));
    }
    let packed_out = outputs.iter().map(|p| format!("o_{}", p.name)).collect::<Vec<_>>().join(", ");
    format!(
        "\
`timescale 1ns/1ps
module qekf_tb;
   reg clock;
   reg [{iwm1}:0] vec [0:{last}];
   reg [{iwm1}:0] cur;
{decls}   integer i, fo;
   {top} dut(
      {conns}
   );
   initial begin
      clock = 1'b0;
      cur = {iw}'d0;
      $readmemh(\"vectors.hex\", vec);
      fo = $fopen(\"outputs.hex\", \"w\");
      for (i = 0; i < {count}; i = i + 1) begin
         cur = vec[i];
         #5 clock = 1'b1;
         #1 $fdisplay(fo, \"%h\", {{{packed_out}}});
         #4 clock = 1'b0;
      end
      $fclose(fo);
      $finish;
   end
endmodule
",
        iwm1 = iw - 1,
        last = count.max(1) - 1,
        conns = conns.join(",\n      "),
    )
}

/// Run `vectors` through the Verilog `sources` (top module `top`) in `sim`, in `dir`; returns
/// the sampled outputs, one row per clock.
pub fn run_hdl(
    sim: Simulator,
    sources: &[(String, String)],
    top: &str,
    inputs: &[Port],
    outputs: &[Port],
    vectors: &[Vec<u128>],
    dir: &Path,
) -> Result<Vec<Vec<u128>>, ToolError> {
    assert!(width(outputs) <= 128, "packed output ports must fit 128 bits");
    let mut all = sources.to_vec();
    all.push(("qekf_tb.v".into(), testbench(top, inputs, outputs, vectors.len())));
    let files = write_sources(dir, &all)?;
    let hex: String = vectors.iter().map(|v| pack_hex(inputs, v) + "\n").collect();
    std::fs::write(dir.join("vectors.hex"), hex).map_err(|e| ToolError::Output(e.to_string()))?;
    let _ = std::fs::remove_file(dir.join("outputs.hex"));
    match sim {
        Simulator::Icarus => {
            run(
                Command::new("iverilog").arg("-g2005").arg("-o").arg("qekf_tb.vvp").arg("-s").arg("qekf_tb").args(&files).current_dir(dir),
                "iverilog",
            )?;
            run(Command::new("vvp").arg("-n").arg("qekf_tb.vvp").current_dir(dir), "vvp")?;
        }
        Simulator::Verilator => {
            run(
                Command::new("verilator")
                    .args(["--binary", "--timing", "-Wno-fatal", "-Wno-lint", "-Wno-style", "-O1"])
                    .args(["--top-module", "qekf_tb", "-o", "qekf_tb_sim", "--Mdir", "obj_dir"])
                    .args(&files)
                    .current_dir(dir),
                "verilator",
            )?;
            run(Command::new(dir.join("obj_dir").join("qekf_tb_sim")).current_dir(dir), "verilator")?;
        }
    }
    let text = std::fs::read_to_string(dir.join("outputs.hex")).map_err(|e| ToolError::Output(format!("outputs.hex: {e}")))?;
    let rows = text
        .lines()
        .map(|l| {
            u128::from_str_radix(l.trim(), 16).map(|v| unpack(outputs, v)).map_err(|_| ToolError::Output(format!("not a hex word (x/z?): {l:?}")))
        })
        .collect::<Result<Vec<_>, _>>()?;
    if rows.len() != vectors.len() {
        return Err(ToolError::Output(format!("{} output rows for {} vectors", rows.len(), vectors.len())));
    }
    Ok(rows)
}

/// The first clock where two output traces differ, described port by port.
pub fn first_mismatch(ports: &[Port], expected: &[Vec<u128>], got: &[Vec<u128>]) -> Option<String> {
    if expected.len() != got.len() {
        return Some(format!("{} vs {} clocks", expected.len(), got.len()));
    }
    let (clk, (e, g)) = expected.iter().zip(got).enumerate().find(|(_, (e, g))| e != g)?;
    let ports: Vec<String> = ports
        .iter()
        .zip(e.iter().zip(g))
        .map(|(p, (e, g))| format!("{}={e:#x}{}", p.name, if e == g { String::new() } else { format!(" (hdl {g:#x})") }))
        .collect();
    Some(format!("clock {clk}: {}", ports.join(" ")))
}

// ---------------------------------------------------------------------------------------------
// The blocks as vector circuits

impl<const W: usize, const P: usize, const L: usize, const LW: usize, const S: usize> VectorDut for MacLane<W, P, L, LW, S> {
    fn input_ports(&self) -> Vec<Port> {
        vec![
            port("cmd", CMD_BITS as u32),
            port("a", LW as u32),
            port("b", LW as u32),
            port("shift", SHIFT_BITS as u32),
            port("last", 1),
            port("rshift", RSHIFT_BITS as u32),
            port("nearest", 1),
            port("tmp", W as u32),
            port("a_tmp", L as u32),
            port("b_tmp", L as u32),
            port("b_zero", L as u32),
            port("b_fold", L as u32),
            port("kf", W as u32),
        ]
    }
    fn output_ports(&self) -> Vec<Port> {
        vec![port("valid", 1), port("y", W as u32), port("sat", 1), port("acc_ovf", 1)]
    }
    fn apply(&mut self, v: &[u128]) {
        self.cmd.next = to_bits(v[0]);
        self.a.next = to_bits(v[1]);
        self.b.next = to_bits(v[2]);
        self.shift.next = to_bits(v[3]);
        self.last.next = v[4] & 1 == 1;
        self.rshift.next = to_bits(v[5]);
        self.nearest.next = v[6] & 1 == 1;
        let at = |i: usize| v.get(i).copied().unwrap_or(0);
        self.tmp.next = to_bits(at(7));
        self.a_tmp.next = to_bits(at(8));
        self.b_tmp.next = to_bits(at(9));
        self.b_zero.next = to_bits(at(10));
        self.b_fold.next = to_bits(at(11));
        self.kf.next = to_bits(at(12));
    }
    fn sample(&self) -> Vec<u128> {
        vec![self.valid.val() as u128, zext(from_signed(self.y.val()), W as u32), self.sat.val() as u128, self.acc_ovf.val() as u128]
    }
}

/// A lane input as a raw vector (the order of [`MacLane`]'s `input_ports`): one lane.
pub fn mac_vector(x: &MacIn) -> Vec<u128> {
    mac_vector_lanes(x, 1, 64)
}

/// A lane input as a raw vector for an L-lane lane of W-bit words (pairs packed in a and b).
pub fn mac_vector_lanes(x: &MacIn, lanes: usize, word_bits: usize) -> Vec<u128> {
    let (a, b) = if lanes == 1 { (x.a as u128, x.b as u128) } else { super::mac::pack_pairs(x, lanes, word_bits) };
    vec![
        x.cmd.code() as u128,
        a,
        b,
        x.shift as u128,
        x.last as u128,
        x.rshift as u128,
        (x.rounding == Rounding::Nearest) as u128,
        // The core's operand selects (TMP, zero pairs, a folded addend's flag and constant):
        // unused by a stand-alone lane.
        0,
        0,
        0,
        0,
        0,
        0,
    ]
}

/// The lane input a raw vector means (inverse of [`mac_vector`] for in-range fields).
pub fn mac_input(v: &[u128], word_bits: u32) -> MacIn {
    mac_input_lanes(v, 1, word_bits)
}

/// The lane input a raw vector of an L-lane lane means (inverse of [`mac_vector_lanes`]).
pub fn mac_input_lanes(v: &[u128], lanes: usize, word_bits: u32) -> MacIn {
    let w = word_bits as usize;
    let word = |packed: u128, j: usize| super::mac::lane_word(packed, j, w) as i64;
    let mut more = [(0, 0); super::mac::MAX_LANES - 1];
    for (j, m) in more.iter_mut().enumerate().take(lanes - 1) {
        *m = (word(v[1], j + 1), word(v[2], j + 1));
    }
    MacIn {
        cmd: MacCmd::from_code(v[0] as u8),
        a: word(v[1], 0),
        b: word(v[2], 0),
        more,
        shift: v[3] as u32,
        last: v[4] & 1 == 1,
        rshift: v[5] as u32,
        rounding: if v[6] & 1 == 1 { Rounding::Nearest } else { Rounding::Truncate },
    }
}

macro_rules! serial_dut {
    ($ty:ident, $value:ident, $domain:ident) => {
        impl<const W: usize> VectorDut for $ty<W> {
            fn input_ports(&self) -> Vec<Port> {
                vec![port("start", 1), port("x", W as u32), port("e", E_BITS as u32)]
            }
            fn output_ports(&self) -> Vec<Port> {
                vec![port("busy", 1), port("done", 1), port(stringify!($value), W as u32), port(stringify!($domain), 1), port("overflow", 1)]
            }
            fn apply(&mut self, v: &[u128]) {
                self.start.next = v[0] & 1 == 1;
                self.x.next = to_signed(v[1] as i128);
                self.e.next = to_signed(v[2] as i128);
            }
            fn sample(&self) -> Vec<u128> {
                vec![
                    self.busy.val() as u128,
                    self.done.val() as u128,
                    zext(from_signed(self.$value.val()), W as u32),
                    self.$domain.val() as u128,
                    self.overflow.val() as u128,
                ]
            }
        }
    };
}

serial_dut!(SqrtUnit, root, negative);
serial_dut!(RecipUnit, q, not_positive);

/// A serial-unit input as a raw vector: `(start, x, e)`.
pub fn serial_vector(start: bool, x: i64, e: i32) -> Vec<u128> {
    vec![start as u128, x as u128, e as u128]
}
