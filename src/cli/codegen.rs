//! `qekf codegen`: all of `hdl/` (see [`crate::codegen`]).

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

use super::{HwArgs, WordArgs};

#[derive(Args, Clone, Debug)]
pub struct CodegenArgs {
    #[command(flatten)]
    pub word: WordArgs,
    #[command(flatten)]
    pub hw: HwArgs,
    /// Output directory.
    #[arg(long, default_value = "hdl")]
    pub out: PathBuf,
}

pub fn run(a: &CodegenArgs) -> Result<()> {
    let written = crate::codegen::write(a.word.word_bits, a.hw.lanes, &a.out)?;
    for f in &written {
        println!("wrote {}", f.display());
    }
    // Files of an older generation are not removed (another --word-bits may own them), but
    // named: tests/codegen.rs fails on any file in hdl/ the generator does not write.
    if let Ok(entries) = std::fs::read_dir(&a.out) {
        let mut stale: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with("qekf_")))
            .filter(|p| !written.contains(p))
            .collect();
        stale.sort();
        for p in stale {
            eprintln!("warning: {} was not written by this generation (left from an older one? remove it)", p.display());
        }
    }
    let plan = crate::codegen::plan(a.word.word_bits)?;
    let image = crate::hw::ucode::UcodeImage::for_plan(&plan, a.hw.lanes)?;
    println!("{}", image.rom_size()?);
    println!("{}", image.compact_size()?);
    Ok(())
}
