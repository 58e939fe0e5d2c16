//! `qekf plan`: the scaling plan, printed or written as Rust for the firmware.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

use super::{FixedArgs, WordArgs};
use crate::output;
use crate::setup::{Setup, VENDORED_SETUP};

#[derive(Args, Clone, Debug)]
pub struct PlanArgs {
    /// Setup file (the plan comes from the shipped ranges, `--ranges F` or `--calibration F`).
    #[arg(long, default_value = VENDORED_SETUP)]
    pub setup: PathBuf,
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
    let mut inputs = vec![("--setup", a.setup.as_path())];
    inputs.extend(a.fixed.paths());
    let outputs: Vec<_> = a.emit_rust.iter().map(|p| ("--emit-rust", p.as_path())).collect();
    output::check_outputs(&inputs, &outputs)?;
    let setup = Setup::load(&a.setup)?;
    let plan = a.fixed.plan(&setup, crate::ekf::LossPolicy::ReuseLast, a.word.word_bits)?;
    print!("{plan}");
    if let Some(path) = &a.emit_rust {
        let text = plan.emit_rust();
        output::write_file(path, |w| w.write_all(text.as_bytes()))?;
        println!("wrote {}", path.display());
    }
    Ok(())
}
