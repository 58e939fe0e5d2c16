//! `qekf cycles`: the cycle report of the ROM for the trace's plan, optionally checked against
//! the RustHDL circuit on the first steps of the trace.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

use super::{FixedArgs, GateArgs, HwArgs, InputArgs, WordArgs};
use crate::ekf::{Filter, LossPolicy, Variant};
use crate::output;
use crate::qmodel::UpdateForm;

#[derive(Args, Clone, Debug)]
pub struct CyclesArgs {
    #[command(flatten)]
    pub inputs: InputArgs,
    #[command(flatten)]
    pub word: WordArgs,
    #[command(flatten)]
    pub hw: HwArgs,
    /// Also run the first N steps of the trace on the RustHDL coprocessor (behind the
    /// driver) and check that its CYCLES register equals the model for every command.
    #[arg(long, default_value_t = 0)]
    pub rtl_steps: usize,
    /// The innovation gate of the --rtl-steps filter.
    #[command(flatten)]
    pub gate: GateArgs,
    /// Also write the report (Markdown) to this file.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Also plot the clocks of each hot spot of a step (predict + the 14-row update of
    /// --update-form) as stacked bars (SVG).
    #[arg(long, value_name = "F")]
    pub plot: Option<PathBuf>,
    #[command(flatten)]
    pub fixed: FixedArgs,
}

pub fn run(a: &CyclesArgs) -> Result<()> {
    use crate::hw::{cycles, rtl::RtlCoprocessor, ucode};
    let mut inputs = a.inputs.paths();
    inputs.extend(a.fixed.paths());
    let outputs: Vec<_> = a.out.iter().map(|p| ("--out", p.as_path())).chain(a.plot.iter().map(|p| ("--plot", p.as_path()))).collect();
    output::check_outputs(&inputs, &outputs)?;
    let (setup, trace) = a.inputs.load()?;
    let lanes = a.hw.lanes;
    let plan = a.fixed.plan(&setup, crate::ekf::LossPolicy::ReuseLast, a.word.word_bits)?;
    let image = ucode::UcodeImage::for_plan(&plan, lanes)?;
    let reports = cycles::all_commands(&image)?;
    let text = cycles::markdown(&image, &reports);
    print!("{text}");
    if let Some(p) = &a.out {
        output::write_file(p, |w| w.write_all(text.as_bytes()))?;
    }
    if let Some(p) = &a.plot {
        let form: UpdateForm = a.fixed.update_form.into();
        let update = ucode::Command::Update { rows: qekf_core::program::N_MEAS, form };
        let step: Vec<&cycles::CommandCycles> = reports.iter().filter(|r| r.command == ucode::Command::Predict || r.command == update).collect();
        output::write_via_temp(p, |tmp| cycles::plot_svg(tmp, &image, &step))?;
        println!("wrote {}", p.display());
    }
    if a.rtl_steps > 0 {
        let steps = a.rtl_steps.min(trace.len().saturating_sub(1));
        let rtl = RtlCoprocessor::new(&plan, lanes)?;
        let mut f = a.gate.apply(Filter::new(
            setup,
            Variant::Published,
            LossPolicy::ReuseLast,
            crate::qmodel::coproc::CoprocEngine::new(rtl, &plan, a.fixed.update_form.into()),
        ));
        f.initialise(&trace.samples[0]);
        for (k, s) in trace.samples.iter().enumerate().skip(1).take(steps) {
            // A pivot that fails is a flagged state the check covers; anything else is an error.
            match f.step(s).failure {
                None | Some(crate::ekf::engine::EngineError::NotPositiveDefinite { .. }) => {}
                Some(e) => anyhow::bail!("step {k} on the RustHDL coprocessor: {e}"),
            }
        }
        let mut checked = 0;
        for rec in &f.engine.coproc.commands {
            let model = f.engine.coproc.modelled_cycles(rec)?;
            anyhow::ensure!(
                model == rec.cycles as u64,
                "{}: the RTL's CYCLES is {}, the model's {model}",
                cycles::command_name(rec.command),
                rec.cycles
            );
            checked += 1;
        }
        println!("\nRTL check: {checked} commands of the first {steps} steps on the RustHDL coprocessor; CYCLES equal to the model in every one");
    }
    Ok(())
}
