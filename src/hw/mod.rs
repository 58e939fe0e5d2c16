//! Hardware blocks of the coprocessor datapath, each a RustHDL circuit with its Rust model and
//! tests beside it (GitHub issue #4, part 1), and the Verilog generator for them.
//!
//! | block | circuit | model | what |
//! | --- | --- | --- | --- |
//! | [`mac`] | [`mac::MacLane`] | [`mac::MacModel`] | one dot product per command stream: exact products (qformat Q2), A-bit wrapping accumulator with sticky flag (Q3), one requantize (Q4/Q5); latency [`mac::MAC_LATENCY`] = 4 |
//! | [`sqrt`] | [`sqrt::SqrtUnit`] | [`sqrt::SqrtModel`] | Q7 `sqrt_nonrestoring`, two bits per clock, 1 + floor(W / 2) clocks |
//! | [`recip`] | [`recip::RecipUnit`] | [`recip::RecipModel`] | Q8 `recip_restoring`, a load clock (with the first bit when W - 1 is odd), then two bits per clock: 2 + floor((W - 1) / 2) clocks |
//!
//! The multiplier, accumulator, requantizer and serial units are leaf blocks with a
//! `Verilog::Custom` body and a hand-written `update()` that mirrors the Verilog at the same
//! bit widths (RustHDL's `#[hdl_gen]` has no wide multiplies and no shifts of `Signed`). The
//! models are separate code on `qekf_core::qformat`. Three proofs tie them together
//! (`tests/hw_mac.rs`, `tests/hw_sqrt_recip.rs`): model == qformat reference, circuit in the
//! RustHDL simulator == model cycle by cycle, generated Verilog in Icarus and Verilator ==
//! RustHDL simulator cycle by cycle ([`verify`]); and every generated file passes
//! `verilator --lint-only -Wall` with no waiver.
//!
//! [`generate_verilog`] makes the files for one [`HwConfig`]; [`write_verilog`] writes them
//! (`hdl/` holds them for W = 24; a test checks they are up to date).
//!
//! The coprocessor around them (issue #4, part 2):
//!
//! | module | circuit | model | what |
//! | --- | --- | --- | --- |
//! | [`ucode`] | the ROM contents ([`ucode::UcodeImage`]) | [`ucode::RomExecutor`], [`ucode::cycle_model`] | the microcode of `qmodel::microcode` as op-header and term words, the plan's shifts folded in; format and cycle model |
//! | [`ahb`] | [`ahb::AhbSlave`] | | the AHB-Lite slave and register file of `qekf_core::regmap` |
//! | [`ahb_pins`] | | | the top's AHB-Lite pins as values and the top behind them ([`ahb_pins::AhbPins`]): what the master drives, the RustHDL top or its Verilated model |
//! | [`coproc`] | [`coproc::CoprocTop`] = slave + [`coproc::Core`] + [`coproc::MatrixMem`] | `qmodel::microcode::Machine` | the sequencer, one MAC lane, the serial units, the memory; Verilog in `hdl/qekf_coproc_w26*` |
//! | [`rtl`] | [`rtl::RtlCoprocessor`] | | the `rtl` engine: the circuit stepped clock by clock behind the M3 driver over AHB |
//!
//! `tests/hw_coproc.rs` ties them: ROM executor == `Machine`; the circuit's memory, read over
//! the bus, == `Machine`'s after every command, CYCLES == the cycle model; the top's Verilog in
//! Icarus == the RustHDL circuit clock by clock; lint and synthesis of the top.

pub mod ahb;
pub mod ahb_pins;
pub mod bits;
pub mod coproc;
pub mod cycles;
pub mod fetch;
pub mod mac;
pub mod prefetch;
pub mod recip;
pub mod rtl;
pub mod sqrt;
pub mod termgen;
pub mod ucode;
pub mod verify;
pub mod verilator;

use std::fmt;
use std::path::{Path, PathBuf};

use rust_hdl::core::check_error::check_all;
use rust_hdl::core::module_defines::ModuleDefines;
use rust_hdl::prelude::*;

use mac::MacLane;
use recip::RecipUnit;
use sqrt::SqrtUnit;

/// The word widths a circuit is built for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WordSet {
    /// The lane's and the serial units' arithmetic: any width in the range.
    Range(u32, u32),
    /// Monomorphised circuits: one of these.
    OneOf(&'static [u32]),
}

impl fmt::Display for WordSet {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            WordSet::Range(lo, hi) => write!(f, "{lo} to {hi} bits"),
            WordSet::OneOf(ws) => write!(f, "one of {ws:?}"),
        }
    }
}

/// Why a block could not be built, simulated or generated.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum HwError {
    /// Word width outside what the circuit is built for: `supported` says what is.
    WordBits { word_bits: u32, supported: WordSet },
    /// A number of MAC lanes the circuit (or the ROM encoder) is not built for.
    Lanes { lanes: u32, supported: WordSet },
    /// Accumulator width outside `W..=mac::MAX_ACC_BITS`.
    AccBits { word_bits: u32, acc_bits: u32 },
    /// A dot product needs a shift the lane's ports cannot carry.
    ShiftRange { product_shift: u32, addend_shift: u32, rshift: u32 },
    /// RustHDL's connection/loop check failed.
    Check(String),
    /// The RustHDL simulation did not settle.
    NoConvergence,
    /// Writing the Verilog failed.
    Io(String),
    /// The microcode does not fit the ROM format ([`ucode`]).
    Encode(String),
    /// The driver could not bring the coprocessor up ([`rtl`]).
    Driver(String),
}

impl fmt::Display for HwError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            HwError::WordBits { word_bits, supported } => write!(f, "word width {word_bits} not supported ({supported})"),
            HwError::Lanes { lanes, supported } => write!(f, "{lanes} MAC lanes not supported ({supported})"),
            HwError::AccBits { word_bits, acc_bits } => {
                write!(f, "accumulator width {acc_bits} outside {word_bits}..={}", mac::MAX_ACC_BITS)
            }
            HwError::ShiftRange { product_shift, addend_shift, rshift } => write!(
                f,
                "dot product shifts out of range: product {product_shift} / addend {addend_shift} (max {}), \
                 write-back {rshift} (max {})",
                mac::MAX_SHIFT,
                mac::MAX_RSHIFT
            ),
            HwError::Check(e) => write!(f, "RustHDL check failed: {e}"),
            HwError::NoConvergence => f.write_str("RustHDL simulation did not settle"),
            HwError::Io(e) => write!(f, "writing Verilog: {e}"),
            HwError::Encode(e) => write!(f, "microcode ROM: {e}"),
            HwError::Driver(e) => write!(f, "coprocessor driver: {e}"),
        }
    }
}

impl std::error::Error for HwError {}

/// Word widths [`generate_verilog`] can build (RustHDL widths are type parameters).
pub const SUPPORTED_WORD_BITS: [u32; 8] = [8, 12, 16, 18, 20, 24, 26, 32];

/// What to generate: word width W (all buffers) and MAC accumulator width A.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct HwConfig {
    pub word_bits: u32,
    pub acc_bits: u32,
}

impl HwConfig {
    /// W-bit words with the default accumulator [`default_acc_bits`].
    pub fn new(word_bits: u32) -> HwConfig {
        HwConfig { word_bits, acc_bits: default_acc_bits(word_bits) }
    }

    /// Module (and file stem) names: `qekf_mac_w24`, `qekf_sqrt_w24`, `qekf_recip_w24`.
    pub fn module_names(&self) -> [String; 3] {
        let w = self.word_bits;
        [format!("qekf_mac_w{w}"), format!("qekf_sqrt_w{w}"), format!("qekf_recip_w{w}")]
    }
}

/// 2W + 8: 2W product bits, 5 guard bits for the longest dot (25 terms, qformat Q3a) and 3
/// bits of headroom for term shifts. The scaling plan may ask for another width.
pub const fn default_acc_bits(word_bits: u32) -> u32 {
    2 * word_bits + 8
}

pub(crate) fn check_serial_width(w: u32) -> Result<(), HwError> {
    if (mac::MIN_WORD_BITS..=mac::MAX_WORD_BITS).contains(&w) {
        Ok(())
    } else {
        Err(HwError::WordBits { word_bits: w, supported: WordSet::Range(mac::MIN_WORD_BITS, mac::MAX_WORD_BITS) })
    }
}

/// Bits of a counter that holds 0..=n.
pub(crate) const fn counter_bits(n: u32) -> u32 {
    u32::BITS - n.leading_zeros()
}

/// RustHDL's `generate_verilog` with the top module named `name`: the same connection check,
/// the same generator. RustHDL names sub-modules by path (`name$child`); these become
/// `name_child`. Returns one `(module name, text)` per module, the top first.
pub fn verilog_modules<B: Block>(uut: &B, name: &str) -> Result<Vec<(String, String)>, HwError> {
    check_all(uut).map_err(|e| HwError::Check(format!("{e:?}")))?;
    let mut defines = ModuleDefines::default();
    uut.accept(name, &mut defines);
    let text = rename_submodules(&defines.defines(), name)?;
    let mut modules = split_modules(&text)?;
    modules.sort_by_key(|(m, _)| m != name);
    Ok(modules)
}

fn is_ident(c: char) -> bool {
    c.is_ascii_alphanumeric() || c == '_' || c == '$'
}

/// Every identifier that starts with `top$` (a sub-module name) with `$` replaced by `_`.
fn rename_submodules(text: &str, top: &str) -> Result<String, HwError> {
    let prefix = format!("{top}$");
    let mut out = String::with_capacity(text.len());
    let mut renamed = std::collections::BTreeMap::new();
    let mut rest = text;
    while let Some(i) = rest.find(&prefix) {
        let boundary = rest[..i].chars().next_back().is_none_or(|c| !is_ident(c));
        let end = i + rest[i..].find(|c: char| !is_ident(c)).unwrap_or(rest.len() - i);
        out += &rest[..i];
        if boundary {
            let old = &rest[i..end];
            let new = old.replace('$', "_");
            if let Some(prev) = renamed.insert(new.clone(), old.to_string()) {
                if prev != old {
                    return Err(HwError::Check(format!("module names {prev} and {old} both become {new}")));
                }
            }
            out += &new;
        } else {
            out += &rest[i..end];
        }
        rest = &rest[end..];
    }
    out += rest;
    Ok(out)
}

/// The `module ... endmodule` blocks of `text`, by name.
fn split_modules(text: &str) -> Result<Vec<(String, String)>, HwError> {
    let mut modules = Vec::new();
    let mut current: Option<(String, String)> = None;
    for line in text.lines() {
        if let Some(rest) = line.strip_prefix("module ") {
            let name: String = rest.chars().take_while(|&c| is_ident(c)).collect();
            current = Some((name, String::new()));
        }
        if let Some((_, body)) = current.as_mut() {
            body.push_str(line);
            body.push('\n');
        }
        if line.starts_with("endmodule") {
            let m = current.take().ok_or_else(|| HwError::Check("endmodule without module".into()))?;
            modules.push(m);
        }
    }
    if current.is_some() || modules.is_empty() {
        return Err(HwError::Check("unbalanced module/endmodule in generated Verilog".into()));
    }
    Ok(modules)
}

/// One generated file per module: `(file name, text)` with a header naming the generator.
fn module_files(modules: Vec<(String, String)>, config: &HwConfig) -> Vec<(String, String)> {
    modules
        .into_iter()
        .map(|(name, body)| {
            let acc = match name.starts_with("qekf_mac_") {
                true => format!(", accumulator A = {}", config.acc_bits),
                false => String::new(),
            };
            let text = format!("// Generated by qekf::hw::generate_verilog (src/hw) for W = {}{acc}; do not edit.\n{body}", config.word_bits);
            (format!("{name}.v"), text)
        })
        .collect()
}

/// Build the three blocks for `config` at word width `W` (P = 2W), connected, and hand them
/// to `f`. This is the one place a runtime width becomes a type.
macro_rules! with_blocks {
    ($config:expr, $f:ident) => {{
        let c: &HwConfig = $config;
        match c.word_bits {
            8 => $f::<8, 16>(c),
            12 => $f::<12, 24>(c),
            16 => $f::<16, 32>(c),
            18 => $f::<18, 36>(c),
            20 => $f::<20, 40>(c),
            24 => $f::<24, 48>(c),
            26 => $f::<26, 52>(c),
            32 => $f::<32, 64>(c),
            w => Err(HwError::WordBits { word_bits: w, supported: WordSet::OneOf(&SUPPORTED_WORD_BITS) }),
        }
    }};
}

fn generate_at<const W: usize, const P: usize>(c: &HwConfig) -> Result<Vec<(String, String)>, HwError> {
    let [mac_name, sqrt_name, recip_name] = c.module_names();
    let mut lane = MacLane::<W, P>::new(c.acc_bits)?;
    lane.connect_all();
    let mut sqrt = SqrtUnit::<W>::new()?;
    sqrt.connect_all();
    let mut recip = RecipUnit::<W>::new()?;
    recip.connect_all();
    let mut modules = verilog_modules(&lane, &mac_name)?;
    modules.extend(verilog_modules(&sqrt, &sqrt_name)?);
    modules.extend(verilog_modules(&recip, &recip_name)?);
    Ok(module_files(modules, c))
}

/// The Verilog of the MAC lane, square-root and reciprocal units for `config`:
/// `(file name, text)`, one module per file, named as the file. The tops are
/// [`HwConfig::module_names`]; the lane's sub-modules are `qekf_mac_wW_mul` (the DSP
/// multiplier) and `qekf_mac_wW_accum`.
pub fn generate_verilog(config: &HwConfig) -> Result<Vec<(String, String)>, HwError> {
    with_blocks!(config, generate_at)
}

/// [`generate_verilog`] written into `dir` (created if missing); returns the paths written.
pub fn write_verilog(config: &HwConfig, dir: &Path) -> Result<Vec<PathBuf>, HwError> {
    write_files(dir, generate_verilog(config)?)
}

/// Writes generated `(file name, text)` pairs into `dir` (created if missing); returns the
/// paths written.
pub fn write_files(dir: &Path, files: Vec<(String, String)>) -> Result<Vec<PathBuf>, HwError> {
    std::fs::create_dir_all(dir).map_err(|e| HwError::Io(format!("{}: {e}", dir.display())))?;
    let mut written = Vec::with_capacity(files.len());
    for (name, text) in files {
        let path = dir.join(name);
        std::fs::write(&path, text).map_err(|e| HwError::Io(format!("{}: {e}", path.display())))?;
        written.push(path);
    }
    Ok(written)
}

/// Iterations [`Clocked::cycle`] allows for the circuit to settle after an input or clock change.
pub const SETTLE_ITERS: usize = 100;

/// A block with a `clock` input, stepped directly (no threaded `Simulation`).
pub trait Clocked: Block + Sized {
    fn clock_mut(&mut self) -> &mut Signal<In, Clock>;

    /// One clock: the clock falls and the circuit settles with the inputs set since the last
    /// cycle, then one rising edge and settle. Read the registered outputs after it.
    fn cycle(&mut self) -> Result<(), HwError> {
        self.edge(false)?;
        self.edge(true)
    }

    /// Half a clock: the clock goes to `high` and the circuit settles.
    fn edge(&mut self, high: bool) -> Result<(), HwError> {
        self.clock_mut().next = Clock { clk: high };
        if simulate(self, SETTLE_ITERS) {
            Ok(())
        } else {
            Err(HwError::NoConvergence)
        }
    }
}

impl<const W: usize, const P: usize, const L: usize, const LW: usize, const S: usize> Clocked for MacLane<W, P, L, LW, S> {
    fn clock_mut(&mut self) -> &mut Signal<In, Clock> {
        &mut self.clock
    }
}

impl<const W: usize> Clocked for SqrtUnit<W> {
    fn clock_mut(&mut self) -> &mut Signal<In, Clock> {
        &mut self.clock
    }
}

impl<const W: usize> Clocked for RecipUnit<W> {
    fn clock_mut(&mut self) -> &mut Signal<In, Clock> {
        &mut self.clock
    }
}

/// The first x in (lo, hi] with `pass(x)`, by bisection, for a predicate that is false at `lo`,
/// true at `hi` and monotone between (the serial units' failure thresholds).
pub(crate) fn first_passing(mut lo: i64, mut hi: i64, pass: impl Fn(i64) -> bool) -> i64 {
    while hi - lo > 1 {
        let mid = lo + (hi - lo) / 2;
        if pass(mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    hi
}
