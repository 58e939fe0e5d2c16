//! `qekf synth`: yosys + nextpnr on the generated Verilog; resources and Fmax.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use qekf_core::qformat::Rounding;

use super::{HwArgs, WordArgs};
use crate::qmodel::Ranges;

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum SynthTop {
    /// The coprocessor top (AHB slave, sequencer, memory, microcode ROM, MAC lane, serial units).
    Coprocessor,
    /// The MAC lane alone.
    MacLane,
}

#[derive(Args, Clone, Debug)]
pub struct SynthArgs {
    #[arg(long, value_enum)]
    pub target: crate::synth::Target,
    #[command(flatten)]
    pub word: WordArgs,
    #[command(flatten)]
    pub hw: HwArgs,
    /// What to synthesise: the whole coprocessor (default) or the MAC lane alone.
    #[arg(long, value_enum, default_value_t = SynthTop::Coprocessor)]
    pub top: SynthTop,
    /// Clock target for place-and-route, MHz (the default is issue #14's goal: nextpnr's
    /// timing-driven placement works on the paths that miss it; a miss is reported, not an
    /// error).
    #[arg(long, default_value_t = 75.0)]
    pub freq: f64,
    /// nextpnr's placer seed (default: nextpnr's own, so a run is reproducible). A design a
    /// MHz short of a target may meet it with another seed; the yosys netlist of the same
    /// sources is reused, so a seed costs only the placement.
    #[arg(long)]
    pub seed: Option<u64>,
    /// nextpnr's router: router1 (nextpnr's default) or router2 (its other; not faster on the
    /// coprocessor here, README "Synthesis").
    #[arg(long, value_enum, default_value_t = crate::synth::Router::Router1)]
    pub router: crate::synth::Router,
    /// Working directory for netlists and logs.
    #[arg(long, default_value = "target/synth")]
    pub work: PathBuf,
}

pub fn run(a: &SynthArgs) -> Result<()> {
    let (word_bits, lanes, top, target) = (a.word.word_bits, a.hw.lanes, a.top, a.target);
    if lanes != 1 && top == SynthTop::MacLane {
        anyhow::bail!("--lanes {lanes}: the stand-alone MAC lane is synthesised with one lane; the coprocessor (--top coprocessor) has lanes");
    }
    let dir = a.work.join(format!("{}-w{word_bits}-l{lanes}-{top:?}", target.name()).to_lowercase());
    let (files, top, clock) = match top {
        SynthTop::MacLane => {
            let cfg = crate::hw::HwConfig::new(word_bits);
            (crate::hw::write_verilog(&cfg, &dir.join("hdl"))?, cfg.module_names()[0].clone(), "clock")
        }
        SynthTop::Coprocessor => {
            let plan = Ranges::shipped()?.plan(word_bits, Rounding::Nearest, crate::qmodel::plan::DEFAULT_MARGIN_BITS).map_err(anyhow::Error::msg)?;
            let files = crate::hw::coproc::write_coproc_verilog(&crate::hw::ucode::UcodeImage::for_plan(&plan, lanes)?, &dir.join("hdl"))?;
            let vfiles: Vec<PathBuf> = files.into_iter().filter(|f| f.extension().is_some_and(|e| e == "v")).collect();
            let top = vfiles.first().and_then(|f| f.file_stem()).map(|s| s.to_string_lossy().into_owned()).context("no Verilog generated")?;
            (vfiles, top, "hclk")
        }
    };
    eprintln!("synthesising {top} for {} ...", target.name());
    let report =
        crate::synth::synth(target, &files, &top, clock, crate::synth::PnrOptions { freq_mhz: a.freq, seed: a.seed, router: a.router }, &dir)?;
    print!("{report}");
    Ok(())
}
