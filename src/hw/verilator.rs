//! The `verilator` engine: the generated Verilog of the coprocessor (the same text `qekf
//! codegen` writes to `hdl/`, for the replayed plan's ROM image), Verilated with `-O3
//! --x-assign unique --x-initial unique` by [`qekf_sim`], started from random power-up values
//! (`randReset(2)` with a seed), and driven through [`AhbPins`] by the same [`AhbMaster`] and
//! M3 driver as the `rtl` engine ([`RtlCoprocessor::with_master`]): the same register
//! sequence, clock for clock. There is no fallback to a model: without Verilator (or g++) the
//! engine is an error that says how to install it.
//!
//! Builds go to [`default_build_dir`]: the sources under `src-<hash>/` (the ROM files beside
//! them, read by `$readmemh` at their absolute path, so the model runs from any directory), the
//! shared libraries under `lib/` (keyed by a hash of the sources; a second run reuses them).

use std::fmt;
use std::path::{Path, PathBuf};

use qekf_sim::{Port, SimError, VerilatedTop};

use super::ahb_pins::{AhbIn, AhbOut, AhbPins};
use super::coproc::{generate_coproc_verilog, generate_coproc_verilog_with_rom_prefix, top_module_name};
use super::rtl::{AhbMaster, RtlCoprocessor};
use super::ucode::UcodeImage;
use super::HwError;

/// What can stop the Verilator engine.
#[derive(Debug)]
pub enum VerilatorError {
    /// Verilator or g++ missing, a failed build, a bad port list, a library that does not load.
    Sim(SimError),
    /// Generating the Verilog, or the driver's bring-up.
    Hw(HwError),
    /// Writing the sources.
    Io(String),
    /// The Verilated top does not have the port the engine drives.
    MissingPort(String),
}

impl fmt::Display for VerilatorError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            VerilatorError::Sim(e) => e.fmt(f),
            VerilatorError::Hw(e) => e.fmt(f),
            VerilatorError::Io(e) => write!(f, "Verilator build directory: {e}"),
            VerilatorError::MissingPort(p) => write!(f, "the Verilated top has no port `{p}`"),
        }
    }
}

impl std::error::Error for VerilatorError {}

impl From<SimError> for VerilatorError {
    fn from(e: SimError) -> Self {
        VerilatorError::Sim(e)
    }
}

impl From<HwError> for VerilatorError {
    fn from(e: HwError) -> Self {
        VerilatorError::Hw(e)
    }
}

/// Where Verilator builds go: `$QEKF_VERILATOR_DIR`; else `qekf-verilator/` in the cargo
/// target directory (`$CARGO_TARGET_DIR`, or the nearest ancestor of the running executable
/// that holds cargo's `CACHEDIR.TAG`); else `qekf/verilator` in the user's cache directory;
/// else the temporary directory.
pub fn default_build_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("QEKF_VERILATOR_DIR") {
        return PathBuf::from(d);
    }
    if let Some(d) = std::env::var_os("CARGO_TARGET_DIR") {
        return absolute(Path::new(&d)).join("qekf-verilator");
    }
    if let Ok(exe) = std::env::current_exe() {
        if let Some(t) = exe.ancestors().skip(1).find(|a| a.join("CACHEDIR.TAG").is_file()) {
            return t.join("qekf-verilator");
        }
    }
    if let Some(d) = std::env::var_os("XDG_CACHE_HOME") {
        return PathBuf::from(d).join("qekf").join("verilator");
    }
    if let Some(h) = std::env::var_os("HOME") {
        return PathBuf::from(h).join(".cache").join("qekf").join("verilator");
    }
    std::env::temp_dir().join("qekf-verilator")
}

fn absolute(p: &Path) -> PathBuf {
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        std::env::current_dir().map(|d| d.join(p)).unwrap_or_else(|_| p.to_path_buf())
    }
}

/// Writes `files` into `dir` (created), each only if its content differs, through a temporary
/// file and a rename (another process may be reading it). Returns the paths.
fn write_files(dir: &Path, files: &[(String, String)]) -> Result<Vec<PathBuf>, VerilatorError> {
    std::fs::create_dir_all(dir).map_err(|e| VerilatorError::Io(format!("{}: {e}", dir.display())))?;
    let mut out = Vec::with_capacity(files.len());
    for (name, text) in files {
        let path = dir.join(name);
        if std::fs::read_to_string(&path).ok().as_deref() != Some(text.as_str()) {
            let tmp = dir.join(format!(".{name}.{}", std::process::id()));
            std::fs::write(&tmp, text).map_err(|e| VerilatorError::Io(format!("{}: {e}", tmp.display())))?;
            std::fs::rename(&tmp, &path).map_err(|e| VerilatorError::Io(format!("{}: {e}", path.display())))?;
        }
        out.push(path);
    }
    Ok(out)
}

/// Verilates generated Verilog `sources` (`(file name, text)`, as the generators return them;
/// files not ending in `.v` are written beside them but not compiled) with top `top`, under
/// `dir` (`src-<hash>/` and `lib/`), and loads it with power-up seed `seed`. `trace` builds the
/// VCD support in (a separate library).
pub fn verilate(sources: &[(String, String)], top: &str, dir: &Path, trace: bool, seed: u32) -> Result<VerilatedTop, VerilatorError> {
    verilate_in(&source_dir(sources, top, dir), sources, top, dir, trace, seed)
}

/// The directory of `sources` under `dir`: named by their hash.
fn source_dir(sources: &[(String, String)], top: &str, dir: &Path) -> PathBuf {
    let texts: Vec<&str> = sources.iter().flat_map(|(n, t)| [n.as_str(), t.as_str()]).collect();
    dir.join(format!("src-{top}-{:016x}", qekf_sim::fnv1a_parts(&texts)))
}

/// [`verilate`] with the sources written into `src`.
fn verilate_in(src: &Path, sources: &[(String, String)], top: &str, dir: &Path, trace: bool, seed: u32) -> Result<VerilatedTop, VerilatorError> {
    let paths = write_files(src, sources)?;
    let verilog: Vec<PathBuf> = paths.into_iter().filter(|p| p.extension().is_some_and(|e| e == "v")).collect();
    let (lib, ports) = qekf_sim::build(&verilog, top, &dir.join("lib"), trace)?;
    Ok(VerilatedTop::load(&lib, ports, seed)?)
}

/// How to run the Verilated coprocessor.
#[derive(Debug, Clone, Default)]
pub struct VerilatorOptions {
    /// Seed of the random power-up values.
    pub seed: u32,
    /// Dump a VCD waveform here (a `--trace` build).
    pub vcd: Option<PathBuf>,
    /// Stop the waveform after this many clocks (`None`: the whole run).
    pub vcd_clocks: Option<u64>,
    /// Build directory ([`default_build_dir`] if `None`).
    pub build_dir: Option<PathBuf>,
}

/// The Verilated coprocessor top behind its AHB pins: one batched call into the model per
/// settle or clock ([`VerilatedTop::settle_all`], [`VerilatedTop::step_all`]).
pub struct VerilatorTop {
    vl: VerilatedTop,
    word_bits: u32,
    clk: usize,
    /// hresetn, hsel, haddr, htrans, hwrite, hsize, hwdata, hready.
    ins: [usize; 8],
    /// hrdata, hreadyout, hresp, irq.
    outs: [usize; 4],
    inputs: Vec<u64>,
    outputs: Vec<u64>,
    clocks: u64,
    vcd_left: Option<u64>,
}

impl fmt::Debug for VerilatorTop {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("VerilatorTop").field("word_bits", &self.word_bits).field("clocks", &self.clocks).finish()
    }
}

fn find(ports: &[Port], name: &str) -> Result<usize, VerilatorError> {
    ports.iter().position(|p| p.name == name).ok_or_else(|| VerilatorError::MissingPort(name.into()))
}

impl VerilatorTop {
    /// Generates the coprocessor's Verilog for `image`, Verilates it (or reuses the build) and
    /// loads it. The model has not been reset: [`AhbMaster::from_pins`] does that.
    pub fn new(image: &UcodeImage, opts: &VerilatorOptions) -> Result<VerilatorTop, VerilatorError> {
        let dir = absolute(&opts.build_dir.clone().unwrap_or_else(default_build_dir));
        let top = top_module_name(image.word_bits, image.lanes);
        // The ROM files live beside the sources, whose directory is named by the hash of the
        // sources (ROM contents included); the Verilog reads them at that absolute path.
        let src = source_dir(&generate_coproc_verilog(image)?, &top, &dir);
        let prefix = format!("{}/", src.display());
        let files = generate_coproc_verilog_with_rom_prefix(image, &prefix)?;
        let mut vl = verilate_in(&src, &files, &top, &dir, opts.vcd.is_some(), opts.seed)?;
        if let Some(path) = &opts.vcd {
            vl.open_vcd(path)?;
        }
        VerilatorTop::from_model(vl, image.word_bits, opts.vcd.as_ref().and(opts.vcd_clocks))
    }

    /// Any loaded model with the coprocessor top's pins.
    pub fn from_model(vl: VerilatedTop, word_bits: u32, vcd_clocks: Option<u64>) -> Result<VerilatorTop, VerilatorError> {
        let p = &vl.ports;
        let clk = find(p, "hclk")?;
        let ins = [
            find(p, "hresetn")?,
            find(p, "hsel")?,
            find(p, "haddr")?,
            find(p, "htrans")?,
            find(p, "hwrite")?,
            find(p, "hsize")?,
            find(p, "hwdata")?,
            find(p, "hready")?,
        ];
        let outs = [find(p, "hrdata")?, find(p, "hreadyout")?, find(p, "hresp")?, find(p, "irq")?];
        let n = p.len();
        Ok(VerilatorTop { vl, word_bits, clk, ins, outs, inputs: vec![0; n], outputs: vec![0; n], clocks: 0, vcd_left: vcd_clocks })
    }

    /// Clocks run so far.
    pub fn clocks(&self) -> u64 {
        self.clocks
    }

    /// The loaded model (for probes and tests).
    pub fn model(&mut self) -> &mut VerilatedTop {
        &mut self.vl
    }

    fn sim(e: SimError) -> HwError {
        HwError::Check(format!("Verilator: {e}"))
    }
}

impl AhbPins for VerilatorTop {
    fn word_bits(&self) -> u32 {
        self.word_bits
    }

    fn drive(&mut self, p: &AhbIn) {
        let v = [p.hresetn as u64, p.hsel as u64, p.haddr as u64, p.htrans as u64, p.hwrite as u64, p.hsize as u64, p.hwdata as u64, p.hready as u64];
        for (&i, v) in self.ins.iter().zip(v) {
            self.inputs[i] = v;
        }
    }

    fn settle(&mut self) -> Result<(), HwError> {
        self.vl.settle_all(&self.inputs, &mut self.outputs).map_err(VerilatorTop::sim)
    }

    fn clock(&mut self) -> Result<(), HwError> {
        self.vl.step_all(self.clk, &self.inputs, &mut self.outputs).map_err(VerilatorTop::sim)?;
        self.clocks += 1;
        if let Some(n) = self.vcd_left.as_mut() {
            *n = n.saturating_sub(1);
            if *n == 0 {
                self.vl.close_vcd();
                self.vcd_left = None;
            }
        }
        Ok(())
    }

    fn sample(&self) -> AhbOut {
        let o = |k: usize| self.outputs[self.outs[k]];
        AhbOut { hrdata: o(0) as u32, hreadyout: o(1) & 1 == 1, hresp: o(2) & 1 == 1, irq: o(3) & 1 == 1 }
    }
}

/// The Verilated coprocessor for `image` behind the M3 driver: the `verilator` engine.
pub fn verilator_coprocessor(image: UcodeImage, opts: &VerilatorOptions) -> Result<RtlCoprocessor, VerilatorError> {
    let top = VerilatorTop::new(&image, opts)?;
    let master = AhbMaster::from_pins(Box::new(top))?;
    Ok(RtlCoprocessor::with_master(image, master, "verilator")?)
}

/// A seed for the power-up values that differs from run to run (the clock's nanoseconds and
/// the process id), for callers that do not choose one.
pub fn fresh_seed() -> u32 {
    let t = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos() as u64).unwrap_or(0);
    let h = qekf_sim::fnv1a_parts(&[t.to_string(), std::process::id().to_string()]);
    // randSeed 0 means "pick one" in Verilator; keep it explicit.
    ((h ^ (h >> 32)) as u32).max(1)
}
