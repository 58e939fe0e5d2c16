//! `qekf evaluate`: a trace replayed on the f64 or the fixed engine and scored against its truth
//! (the Table-7 report of [`crate::evaluate`]), with the per-sample errors and the SVG plots.

use std::path::{Path, PathBuf};

use anyhow::Result;
use clap::{Args, ValueEnum};

use super::{progress_bar, FilterArgs, GateArgs, WordArgs};
use crate::ekf::model::StateMat;
use crate::ekf::{F64Published, Filter};
use crate::evaluate::{evaluate_with, plot, write_errors, EvalOptions, CALIBRATION_SAMPLES, PLOT_FILES};
use crate::output;
use crate::setup::{Setup, VENDORED_SETUP};
use crate::simulate::Truth;
use crate::trace::Trace;

/// `qekf evaluate`: replay a trace and compare with a truth (Table 7).
#[derive(Args, Clone, Debug)]
pub struct EvaluateArgs {
    /// Sensor trace (trace.csv format), e.g. from `qekf simulate`.
    #[arg(long)]
    pub trace: PathBuf,
    /// Truth trajectory (expNN_truth.csv format) with every k of the trace.
    #[arg(long)]
    pub truth: PathBuf,
    /// Setup file.
    #[arg(long, default_value = VENDORED_SETUP)]
    pub setup: PathBuf,
    #[command(flatten)]
    pub filter: FilterArgs,
    #[command(flatten)]
    pub gate: GateArgs,
    /// Samples skipped at the start (calibration).
    #[arg(long, default_value_t = CALIBRATION_SAMPLES)]
    pub skip: usize,
    /// Write pose.svg and error.svg here.
    #[arg(long)]
    pub plot_dir: Option<PathBuf>,
    /// Write the per-sample errors (CSV) here.
    #[arg(long)]
    pub errors_out: Option<PathBuf>,
    /// Which engine runs the hot spots.
    #[arg(long, value_enum, default_value_t = EvalEngine::F64)]
    pub engine: EvalEngine,
    /// Word length of the fixed engine (its scaling plan is calibrated on the evaluated trace).
    #[command(flatten)]
    pub word: WordArgs,
}

/// Engines `qekf evaluate` can score.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum EvalEngine {
    /// The published covariance algebra in f64.
    F64,
    /// The bit-exact Q-format model (symmetric update, round to nearest).
    Fixed,
}

/// Runs `qekf evaluate` with the f64 engine and prints the report.
pub fn run(args: &EvaluateArgs) -> Result<()> {
    let inputs = [("--setup", args.setup.as_path()), ("--trace", args.trace.as_path()), ("--truth", args.truth.as_path())];
    let plots: Vec<PathBuf> = args.plot_dir.iter().flat_map(|d| PLOT_FILES.map(|f| d.join(f))).collect();
    let outputs: Vec<(&str, &Path)> =
        args.errors_out.iter().map(|p| ("--errors-out", p.as_path())).chain(plots.iter().map(|p| ("--plot-dir", p.as_path()))).collect();
    output::check_outputs(&inputs, &outputs)?;
    let (variant, loss_policy) = (args.filter.variant, args.filter.loss_policy);
    let setup = Setup::load(&args.setup)?;
    let trace = Trace::load(&args.trace)?;
    let truth = Truth::load(&args.truth)?;
    let opts = EvalOptions { skip: args.skip, ..EvalOptions::default() };
    let pb = progress_bar(trace.len(), "filter");
    let report = match args.engine {
        EvalEngine::F64 => {
            let filter = args.gate.apply(Filter::new(setup, variant, loss_policy, F64Published::new(&StateMat::zeros())));
            evaluate_with(filter, &trace, &truth, &opts, |i| pb.set_position(i as u64 + 1))?
        }
        EvalEngine::Fixed => {
            let plan = crate::qmodel::Ranges::shipped()?
                .plan(args.word.word_bits, qekf_core::qformat::Rounding::Nearest, crate::qmodel::plan::DEFAULT_MARGIN_BITS)
                .map_err(anyhow::Error::msg)?;
            let engine = crate::qmodel::FixedEngine::fixed(&plan, crate::qmodel::UpdateForm::Symmetric);
            let filter = args.gate.apply(Filter::new(setup, variant, loss_policy, engine));
            evaluate_with(filter, &trace, &truth, &opts, |i| pb.set_position(i as u64 + 1))?
        }
    };
    pb.finish_and_clear();
    println!("{report}");
    if let Some(path) = &args.errors_out {
        output::write_file(path, |w| write_errors(&report, w))?;
        eprintln!("wrote per-sample errors to {}", path.display());
    }
    if let Some(dir) = &args.plot_dir {
        for f in plot(&report, dir)? {
            eprintln!("wrote {}", f.display());
        }
    }
    Ok(())
}
