//! `qekf plan`: the scaling plan, printed or written as Rust for the firmware.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

use super::{FixedArgs, InputArgs, WordArgs};
use crate::output;

#[derive(Args, Clone, Debug)]
pub struct PlanArgs {
    #[command(flatten)]
    pub inputs: InputArgs,
    #[command(flatten)]
    pub word: WordArgs,
    /// Also write the plan as Rust source (`pub const PLAN: qekf_core::plan::PlanWords`),
    /// e.g. firmware/src/plan_generated.rs.
    #[arg(long, value_name = "F")]
    pub emit_rust: Option<PathBuf>,
    #[command(flatten)]
    pub fixed: FixedArgs,
}

pub fn run(a: &PlanArgs) -> Result<()> {
    let mut inputs = a.inputs.paths();
    inputs.extend(a.fixed.paths());
    let outputs: Vec<_> = a.emit_rust.iter().map(|p| ("--emit-rust", p.as_path())).collect();
    output::check_outputs(&inputs, &outputs)?;
    let (setup, trace) = a.inputs.load()?;
    let plan = a.fixed.plan(&setup, &trace, a.word.word_bits)?;
    print!("{plan}");
    if let Some(path) = &a.emit_rust {
        let text = plan.emit_rust();
        output::write_file(path, |w| w.write_all(text.as_bytes()))?;
        println!("wrote {}", path.display());
    }
    Ok(())
}
