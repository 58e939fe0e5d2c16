//! `qekf codegen`: everything `hdl/` holds, from one call: the coprocessor top with its
//! microcode ROM for the shipped plan (`data/plan/ranges.toml`), the register map as a C header (with the matrix
//! memory map and the plan's formats), a Markdown table and a CMSIS-SVD file, and the
//! stand-alone datapath blocks. CI proves `hdl/` equals this output
//! (`tests/codegen.rs`).

use std::path::{Path, PathBuf};

use anyhow::Result;
use qekf_core::memmap::{self, MemMap};
use qekf_core::plan::PlanWords;
use qekf_core::qformat::Rounding;
use qekf_core::regmap;

use crate::qmodel::{plan::DEFAULT_MARGIN_BITS, Ranges};

/// The word length of the stand-alone blocks kept in `hdl/` for reference and lint.
pub const BLOCKS_WORD_BITS: u32 = 24;

/// The scaling plan `hdl/` is built for: the shipped ranges' (`data/plan/ranges.toml`, over the
/// envelope), at `word_bits`, nearest rounding, the default margin (the microcode ROM and the
/// header's Q formats both come from it).
pub fn plan(word_bits: u32) -> Result<crate::qmodel::plan::ScalingPlan> {
    Ranges::shipped()?.plan(word_bits, Rounding::Nearest, DEFAULT_MARGIN_BITS).map_err(anyhow::Error::msg)
}

/// Every generated file as (name, text).
pub fn generate(word_bits: u32, lanes: u32) -> Result<Vec<(String, String)>> {
    let plan = plan(word_bits)?;
    let mut files = crate::hw::coproc::generate_coproc_verilog(&crate::hw::ucode::UcodeImage::for_plan(&plan, lanes)?)?;
    files.extend(crate::hw::generate_verilog(&crate::hw::HwConfig::new(BLOCKS_WORD_BITS))?);
    files.push(("qekf_regs.h".into(), c_header(word_bits, lanes, &plan.words())));
    files.push(("REGISTERS.md".into(), registers_md(word_bits, lanes, &plan.words())));
    let mut bridge_h = String::new();
    qekf_core::bridge::write_c_header(&mut bridge_h).expect("writing to a String cannot fail");
    files.push(("qekf_bridge.h".into(), bridge_h));
    files.push(("qekf_coproc.svd".into(), regmap::svd(&crate::hw::coproc::build(word_bits, lanes), regmap::BASE_PLACEHOLDER)));
    Ok(files)
}

/// The C header: the register map of the coprocessor's build (`hw::coproc::build`: the memory
/// words the slave decodes) and the matrix memory map with the formats of `plan`.
pub fn c_header(word_bits: u32, lanes: u32, plan: &PlanWords) -> String {
    let build = crate::hw::coproc::build(word_bits, lanes);
    let mut s = String::new();
    regmap::write_c_header_with(&mut s, Some(&build), |o| memmap::write_c_memmap(o, &MemMap::new(), plan)).expect("writing to a String cannot fail");
    s
}

/// The register table of the coprocessor's build, then the host buffers of the matrix memory.
pub fn registers_md(word_bits: u32, lanes: u32, plan: &PlanWords) -> String {
    let build = crate::hw::coproc::build(word_bits, lanes);
    let mut s = regmap::markdown(Some(&build));
    s.push('\n');
    memmap::write_markdown_memmap(&mut s, &MemMap::new(), plan).expect("writing to a String cannot fail");
    s
}

/// Writes [`generate`]'s files into `dir`, each through a temporary file beside it
/// ([`crate::output::write_file`]).
pub fn write(word_bits: u32, lanes: u32, dir: &Path) -> Result<Vec<PathBuf>> {
    let files = generate(word_bits, lanes)?;
    std::fs::create_dir_all(dir).map_err(|e| anyhow::anyhow!("cannot create {}: {e}", dir.display()))?;
    let mut written = Vec::with_capacity(files.len());
    for (name, text) in files {
        let path = dir.join(name);
        crate::output::write_file(&path, |w| w.write_all(text.as_bytes()))?;
        written.push(path);
    }
    Ok(written)
}
