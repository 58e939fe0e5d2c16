//! `qekf envelope`: the scaling ranges calibrated over an operating envelope and written as a
//! ranges file (by default the shipped `data/plan/ranges.toml`), or with `--search-bump W` the
//! envelope's `state_bump` line searched (see [`crate::envelope`]).

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::Args;

use super::progress_bar;
use crate::envelope::{calibrate_runs, ranges_to_toml, search_bump, Envelope, ENVELOPE, SHIPPED_RANGES};
use crate::qmodel::Buf;
use crate::setup::{Setup, VENDORED_SETUP};

/// `qekf envelope`: calibrate the ranges over an envelope and write the ranges file.
#[derive(Args, Clone, Debug)]
pub struct EnvelopeArgs {
    /// The envelope (runs to calibrate over).
    #[arg(long, default_value = ENVELOPE)]
    pub envelope: PathBuf,
    /// Setup file (the filter and its gate thresholds).
    #[arg(long, default_value = VENDORED_SETUP)]
    pub setup: PathBuf,
    /// Where to write the ranges.
    #[arg(long, default_value = SHIPPED_RANGES)]
    pub out: PathBuf,
    /// Pass measurement rows unwhitened.
    #[arg(long)]
    pub no_whiten: bool,
    /// Instead of writing ranges: search the extra state exponents (`state_bump`) that give the
    /// smallest error at this word length on the envelope's own runs ([`search_bump`]) and
    /// print the `state_bump = [...]` line to put into the envelope file.
    #[arg(long, value_name = "W")]
    pub search_bump: Option<u32>,
}

/// Runs `qekf envelope`.
pub fn run(args: &EnvelopeArgs) -> Result<()> {
    let t = std::time::Instant::now();
    let setup = Setup::load(&args.setup)?;
    let env = Envelope::load(&args.envelope)?;
    let pb = progress_bar(env.distinct_traces(), "simulate");
    let runs = env.runs(&setup, || pb.inc(1))?;
    pb.finish_and_clear();
    if let Some(w) = args.search_bump {
        if w < 3 {
            bail!("--search-bump {w}: the word length must be at least 3");
        }
        println!(
            "searching state_bump at W = {w} on the {} runs of {} (each candidate: a calibration and {} fixed-point replays)",
            runs.len(),
            args.envelope.display(),
            3 * runs.len()
        );
        let (bump, score) = search_bump(&setup, &env, &runs, !args.no_whiten, w, |line| println!("  {line} [{:.0} s]", t.elapsed().as_secs_f64()))?;
        println!(
            "best score {score:.3} (the mean of max(mm / 0.1, deg / 0.01) at W = {} .. {}; <= 1 at W meets the line); put into {}:",
            w - 1,
            w + 1,
            args.envelope.display()
        );
        println!("state_bump = {bump:?}");
        return Ok(());
    }
    let pb = progress_bar(3 * runs.len(), "calibrate");
    let ranges = calibrate_runs(&setup, &env, &runs, !args.no_whiten, || pb.inc(1))?;
    pb.finish_and_clear();
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    std::fs::write(&args.out, ranges_to_toml(&ranges)).with_context(|| format!("cannot write {}", args.out.display()))?;
    let samples: usize = runs.iter().map(|r| r.trace.len()).sum();
    println!("{} runs ({} traces, {samples} samples) calibrated in {:.1} s", runs.len(), env.distinct_traces(), t.elapsed().as_secs_f64());
    println!("state exponents: {:?}", ranges.scaling.state_exp);
    for b in Buf::ALL {
        println!("  {:<6} max |v| {:.3e}", b.name(), ranges.max_abs[&b]);
    }
    println!("wrote {}", args.out.display());
    Ok(())
}
