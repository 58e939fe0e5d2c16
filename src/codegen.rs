//! `qekf codegen`: everything `hdl/` holds, from one call: the coprocessor top with its
//! microcode ROM for the shipped plan (`data/plan/ranges.toml`), the register map as a C header and a Markdown
//! table, and the stand-alone datapath blocks. CI proves `hdl/` equals this output
//! (`tests/codegen.rs`).

use std::path::{Path, PathBuf};

use anyhow::Result;
use qekf_core::qformat::Rounding;

use crate::qmodel::{plan::DEFAULT_MARGIN_BITS, Ranges};

/// The word length of the stand-alone blocks kept in `hdl/` for reference and lint.
pub const BLOCKS_WORD_BITS: u32 = 24;

/// Every generated file as (name, text).
pub fn generate(word_bits: u32, lanes: u32) -> Result<Vec<(String, String)>> {
    let plan = Ranges::shipped()?.plan(word_bits, Rounding::Nearest, DEFAULT_MARGIN_BITS).map_err(anyhow::Error::msg)?;
    let mut files = crate::hw::coproc::generate_coproc_verilog(&crate::hw::ucode::UcodeImage::for_plan(&plan, lanes)?)?;
    files.extend(crate::hw::generate_verilog(&crate::hw::HwConfig::new(BLOCKS_WORD_BITS))?);
    let build = qekf_core::regmap::Build::new(word_bits, lanes);
    files.push(("qekf_regs.h".into(), qekf_core::regmap::c_header(Some(&build))));
    files.push(("REGISTERS.md".into(), qekf_core::regmap::markdown(Some(&build))));
    Ok(files)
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
