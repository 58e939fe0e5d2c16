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
    Ok(())
}
