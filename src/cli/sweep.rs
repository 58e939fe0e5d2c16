//! `qekf sweep`: accuracy of the fixed-point model against f64 for a range of word lengths.

use std::ops::RangeInclusive;
use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

use super::{FilterArgs, FixedArgs, InputArgs};
use crate::output;
use crate::sweep::{self, SweepConfig};

#[derive(Args, Clone, Debug)]
pub struct SweepArgs {
    #[command(flatten)]
    pub inputs: InputArgs,
    /// Word lengths, e.g. 12..=48.
    #[arg(long, default_value = "12..=48", value_parser = super::parse_word_range)]
    pub word_bits: RangeInclusive<u32>,
    // The sweep runs with the setup's innovation gate on.
    #[command(flatten)]
    pub filter: FilterArgs,
    /// CSV output.
    #[arg(long, default_value = "sweep.csv")]
    pub out: PathBuf,
    /// SVG plot of error vs word length.
    #[arg(long, default_value = "sweep.svg")]
    pub plot: PathBuf,
    /// Sweep a set of runs (an envelope-format file, e.g. the held-out data/validation.toml)
    /// instead of --trace: per word length the largest error over the runs, each under its
    /// own loss policy.
    #[arg(long, value_name = "F")]
    pub set: Option<PathBuf>,
    /// Instead of the sweep: what each buffer's format costs at word length W (the errors with
    /// that buffer at the plan's format and every other one 12 bits wider; no CSV or plot).
    #[arg(long, value_name = "W")]
    pub attribute: Option<u32>,
    #[command(flatten)]
    pub fixed: FixedArgs,
}

fn run_attribute(a: &SweepArgs, w: u32) -> Result<()> {
    let setup = crate::setup::Setup::load(&a.inputs.setup)?;
    let f = &a.fixed;
    let cfg = SweepConfig {
        variant: a.filter.variant,
        policy: a.filter.loss_policy,
        form: f.update_form.into(),
        rounding: f.rounding.into(),
        margin_bits: f.margin_bits,
    };
    let ranges = f.ranges(&setup, a.filter.loss_policy)?;
    let (runs, what) = match &a.set {
        Some(path) => (
            crate::envelope::Envelope::load(path)?
                .runs(&setup, || {})?
                .into_iter()
                .map(|r| (r.spec.label.clone(), r.trace, r.spec.policy))
                .collect::<Vec<_>>(),
            path.display().to_string(),
        ),
        None => (vec![(String::new(), crate::trace::Trace::load(&a.inputs.trace)?, a.filter.loss_policy)], a.inputs.trace.display().to_string()),
    };
    let set_runs: Vec<sweep::SetRun> = runs.iter().map(|(l, t, p)| sweep::SetRun { label: l, trace: t, policy: *p }).collect();
    let bar = ProgressBar::new(crate::qmodel::Buf::COUNT as u64 + 1)
        .with_style(ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} plans, {elapsed}").expect("static template"))
        .with_message("attribute");
    let rows = sweep::attribute(&setup, &set_runs, &ranges, w, &cfg, || bar.inc(1)).map_err(anyhow::Error::msg)?;
    bar.finish_and_clear();
    println!("what each buffer's format costs at W = {w} on {what} ({} runs; plan: {}): the largest error vs f64 with that buffer at W = {w} and every other one {} bits wider", runs.len(), ranges.source, sweep::ATTRIBUTE_EXTRA_BITS);
    println!("{:>8} {:>10} {:>12} {:>12} {:>6} {:>6}", "buffer", "format", "max mm", "max deg", "sat", "chol");
    let plan = ranges.plan(w, cfg.rounding, cfg.margin_bits).map_err(anyhow::Error::msg)?;
    for (b, r) in &rows {
        let (name, fmt) = match b {
            None => ("(none)".to_string(), "all wider".to_string()),
            Some(b) => {
                let q = plan.formats[*b as usize];
                (b.name().to_string(), format!("Q{}.{}", q.word_bits as i32 - q.frac_bits, q.frac_bits))
            }
        };
        println!(
            "{:>8} {:>10} {:>12.3e} {:>12.3e} {:>6} {:>6}",
            name, fmt, r.errors.max_pos_mm, r.errors.max_att_deg, r.saturations, r.cholesky_failures
        );
    }
    Ok(())
}

pub fn run(a: &SweepArgs) -> Result<()> {
    if let Some(w) = a.attribute {
        return run_attribute(a, w);
    }
    let mut inputs = a.inputs.paths();
    inputs.extend(a.fixed.paths());
    inputs.extend(a.set.iter().map(|p| ("--set", p.as_path())));
    output::check_outputs(&inputs, &[("--out", a.out.as_path()), ("--plot", a.plot.as_path())])?;
    let setup = crate::setup::Setup::load(&a.inputs.setup)?;
    let f = &a.fixed;
    let cfg = SweepConfig {
        variant: a.filter.variant,
        policy: a.filter.loss_policy,
        form: f.update_form.into(),
        rounding: f.rounding.into(),
        margin_bits: f.margin_bits,
    };
    let ranges = f.ranges(&setup, a.filter.loss_policy)?;
    let n = a.word_bits.clone().count() as u64;
    let bar = ProgressBar::new(n)
        .with_style(ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} word lengths, {elapsed} (eta {eta})").expect("static template"))
        .with_message("sweep");
    let t = std::time::Instant::now();
    let (rows, title, what) = match &a.set {
        Some(path) => {
            let env = crate::envelope::Envelope::load(path)?;
            let runs = env.runs(&setup, || {})?;
            let set_runs: Vec<sweep::SetRun> =
                runs.iter().map(|r| sweep::SetRun { label: &r.spec.label, trace: &r.trace, policy: r.spec.policy }).collect();
            let (rows, f64_gate) =
                sweep::sweep_set(&setup, &set_runs, &ranges, a.word_bits.clone(), &cfg, || bar.inc(1)).map_err(anyhow::Error::msg)?;
            println!("{} runs of {} (f64: {f64_gate} gate rejections); plan: {}", runs.len(), path.display(), ranges.source);
            let name = path.file_name().map_or_else(String::new, |n| n.to_string_lossy().into_owned());
            (rows, format!("fixed point vs f64, {} runs of {name}, shipped plan", runs.len()), "every run of the set")
        }
        None => {
            let trace = crate::trace::Trace::load(&a.inputs.trace)?;
            let rows = sweep::sweep(&setup, &trace, &ranges, a.word_bits.clone(), &cfg, || bar.inc(1)).map_err(anyhow::Error::msg)?;
            println!("plan: {}", ranges.source);
            (
                rows,
                format!(
                    "fixed point vs f64, {} steps of {}",
                    trace.len() - 1,
                    trace.source.file_name().map_or_else(String::new, |n| n.to_string_lossy().into_owned())
                ),
                "the whole trace",
            )
        }
    };
    bar.finish_and_clear();
    output::write_file(&a.out, |w| sweep::write_csv(w, &rows))?;
    output::write_via_temp(&a.plot, |tmp| sweep::plot_svg(tmp, &rows, &title))?;
    println!(
        "{:>4} {:>12} {:>12} {:>12} {:>12} {:>6} {:>6} {:>6} {:>6} {:>8}",
        "W", "max mm", "rms mm", "max deg", "rms deg", "sat", "chol", "gate", "ooe", "diverged"
    );
    for r in &rows {
        let e = &r.errors;
        println!(
            "{:>4} {:>12.3e} {:>12.3e} {:>12.3e} {:>12.3e} {:>6} {:>6} {:>6} {:>6} {:>8}",
            r.word_bits,
            e.max_pos_mm,
            e.rms_pos_mm,
            e.max_att_deg,
            e.rms_att_deg,
            r.saturations,
            r.cholesky_failures,
            r.gate_rejections,
            r.out_of_envelope,
            r.diverged
        );
    }
    println!("wrote {} and {} in {:.1} s", a.out.display(), a.plot.display(), t.elapsed().as_secs_f64());
    match sweep::smallest_sufficient(&rows, sweep::TARGET_MM, sweep::TARGET_DEG) {
        Some(w) => println!("smallest word length within {} mm and {} deg of f64 over {what}: {w} bits", sweep::TARGET_MM, sweep::TARGET_DEG),
        None => println!("no word length in the sweep stays within {} mm and {} deg of f64 over {what}", sweep::TARGET_MM, sweep::TARGET_DEG),
    }
    Ok(())
}
