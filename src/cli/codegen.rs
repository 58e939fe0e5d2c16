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
    for f in crate::codegen::write(a.word.word_bits, a.hw.lanes, &a.out)? {
        println!("wrote {}", f.display());
    }
    let plan = crate::codegen::plan(a.word.word_bits)?;
    println!("{}", crate::hw::ucode::UcodeImage::for_plan(&plan, a.hw.lanes)?.rom_size());
    Ok(())
}
