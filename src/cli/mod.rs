//! The `qekf` command line: one module per subcommand (its `#[derive(Args)]` and its run
//! function), and the argument groups they share: [`InputArgs`] (`--setup`, `--trace`),
//! [`WordArgs`] (`--word-bits`, one default for every command: [`DEFAULT_WORD_BITS`]),
//! [`FixedArgs`] (the fixed-point options), [`HwArgs`] (`--lanes`), [`FilterArgs`] (`--variant`,
//! `--loss-policy`) and [`GateArgs`] (`--gate on|off`).

pub mod codegen;
pub mod cosim;
pub mod cycles;
pub mod envelope;
pub mod evaluate;
pub mod gate;
pub mod plan;
pub mod replay;
pub mod simulate;
pub mod sweep;
pub mod synth;

use std::path::{Path, PathBuf};

use anyhow::Result;
use clap::{Args, Parser, Subcommand, ValueEnum};
use qekf_core::qformat::Rounding;

use crate::ekf::{CovarianceEngine, Filter, LossPolicy, Variant};
use crate::qmodel::{Ranges, UpdateForm};
use crate::setup::{Setup, VENDORED_SETUP};
use crate::trace::{Trace, VENDORED_TRACE};

/// The one default word length of every command (the fixed engine, the plan, the generated
/// hardware, synthesis, cycles, evaluate): the sweep's smallest sufficient word length.
pub const DEFAULT_WORD_BITS: u32 = crate::hw::coproc::DEFAULT_WORD_BITS;

#[derive(Parser)]
#[command(name = "qekf", version, about = "Quaternion EKF pose estimation with an FPGA coprocessor")]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand)]
pub enum Command {
    /// Replay a trace through the filter and write or summarise the states.
    Replay(replay::ReplayArgs),
    /// Accuracy of the fixed-point model against f64 for a range of word lengths.
    Sweep(sweep::SweepArgs),
    /// Write the generated Verilog (one module per file): the coprocessor top with its microcode
    /// ROM for the vendored-trace plan, the register map as a C header (with the matrix memory
    /// map and the plan's formats), a Markdown table and a CMSIS-SVD file, and the stand-alone
    /// datapath blocks where they exist at this word length.
    Codegen(codegen::CodegenArgs),
    /// Synthesise (and place and route) the generated Verilog for an FPGA; print resources and Fmax.
    Synth(synth::SynthArgs),
    /// Simulate sensor data (trace.csv format) from a truth trajectory.
    Simulate(simulate::SimulateArgs),
    /// Replay a trace against a truth trajectory: Table-7 report, SVG plots.
    Evaluate(evaluate::EvaluateArgs),
    /// Coprocessor cycles per hot spot: MACs, lane commands, write-back stalls, serial-unit
    /// clocks, cycles and the ratio to the MACs / L bound, for every command of the ROM.
    Cycles(cycles::CyclesArgs),
    /// Print the scaling plan (state scaling, whitening, the Q format of every buffer).
    Plan(plan::PlanArgs),
    /// The innovation gate's NIS statistics on a trace and the thresholds they give
    /// (`--derive-default`: the default thresholds from their data).
    Gate(gate::GateArgs),
    /// The Cortex-M3 firmware under QEMU drives the simulated coprocessor (Verilator or
    /// RustHDL) over a semihosting bridge, or runs its all-software path: the states CSV and
    /// the end-to-end cycles per step.
    Cosim(cosim::CosimArgs),
    /// Calibrate the scaling ranges over an operating envelope and write them
    /// (data/plan/ranges.toml: the default plan of every engine).
    Envelope(envelope::EnvelopeArgs),
}

/// Runs one command.
pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Replay(a) => replay::run(&a),
        Command::Sweep(a) => sweep::run(&a),
        Command::Codegen(a) => codegen::run(&a),
        Command::Synth(a) => synth::run(&a),
        Command::Simulate(a) => simulate::run(&a),
        Command::Evaluate(a) => evaluate::run(&a),
        Command::Cycles(a) => cycles::run(&a),
        Command::Plan(a) => plan::run(&a),
        Command::Gate(a) => gate::run(&a),
        Command::Envelope(a) => envelope::run(&a),
        Command::Cosim(a) => cosim::run(&a),
    }
}

/// A progress bar on stderr (hidden when stderr is not a terminal).
pub(crate) fn progress_bar(len: usize, what: &str) -> indicatif::ProgressBar {
    let pb = indicatif::ProgressBar::with_draw_target(Some(len as u64), indicatif::ProgressDrawTarget::stderr());
    if let Ok(style) = indicatif::ProgressStyle::with_template("{msg} {bar:40} {pos}/{len} [{elapsed}]") {
        pb.set_style(style);
    }
    pb.set_message(what.to_string());
    pb
}

/// `--setup` and `--trace`.
#[derive(Args, Clone, Debug)]
pub struct InputArgs {
    /// Setup file (constants of the platform and filter; at most 1 MiB).
    #[arg(long, default_value = VENDORED_SETUP)]
    pub setup: PathBuf,
    /// Sensor trace in the documented CSV format (at most 64 MiB and 1,000,000 samples).
    #[arg(long, default_value = VENDORED_TRACE)]
    pub trace: PathBuf,
}

impl InputArgs {
    pub fn load(&self) -> Result<(Setup, Trace)> {
        Ok((Setup::load(&self.setup)?, Trace::load(&self.trace)?))
    }

    /// The input paths with their options, for [`crate::output::check_outputs`].
    pub fn paths(&self) -> Vec<(&'static str, &Path)> {
        vec![("--setup", self.setup.as_path()), ("--trace", self.trace.as_path())]
    }
}

/// `--word-bits W`.
#[derive(Args, Clone, Debug)]
pub struct WordArgs {
    /// Word length of the fixed-point datapath (the fixed engine, the plan, the hardware).
    #[arg(long, default_value_t = DEFAULT_WORD_BITS, value_parser = clap::value_parser!(u32).range(8..=64))]
    pub word_bits: u32,
}

/// The lane counts built, from [`crate::hw::coproc::COPROC_BUILDS`]: `1 at W = 16, 18, ...; 2, 4,
/// 8 at W = 26`.
pub fn lanes_built_text() -> String {
    use crate::hw::coproc::COPROC_BUILDS;
    let mut lanes: Vec<u32> = COPROC_BUILDS.iter().map(|&(_, l)| l).collect();
    lanes.sort_unstable();
    lanes.dedup();
    let mut groups: Vec<(Vec<u32>, Vec<u32>)> = Vec::new(); // (word lengths, lanes)
    for l in lanes {
        let ws: Vec<u32> = COPROC_BUILDS.iter().filter(|&&(_, bl)| bl == l).map(|&(w, _)| w).collect();
        match groups.iter_mut().find(|(g, _)| *g == ws) {
            Some((_, ls)) => ls.push(l),
            None => groups.push((ws, vec![l])),
        }
    }
    let join = |v: &[u32]| v.iter().map(u32::to_string).collect::<Vec<_>>().join(", ");
    groups.iter().map(|(ws, ls)| format!("{} at W = {}", join(ls), join(ws))).collect::<Vec<_>>().join("; ")
}

fn lanes_help() -> String {
    format!("MAC lanes of the coprocessor (L terms of a dot per clock; the states are the same at every L). Built: {}", lanes_built_text())
}

/// `--lanes L`.
#[derive(Args, Clone, Debug)]
pub struct HwArgs {
    #[arg(long, default_value_t = 1, help = lanes_help())]
    pub lanes: u32,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum RoundingArg {
    /// Round half away from zero (qformat Q4).
    Nearest,
    /// Floor.
    Truncate,
}

impl From<RoundingArg> for Rounding {
    fn from(r: RoundingArg) -> Self {
        match r {
            RoundingArg::Nearest => Rounding::Nearest,
            RoundingArg::Truncate => Rounding::Truncate,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum UpdateFormArg {
    /// P <- P - G G^T, G = M L^-T: symmetric by construction, no gain matrix.
    Symmetric,
    /// P <- P - K M^T, K = M S^-1: the published (I - K H) P on one triangle.
    Published,
}

impl From<UpdateFormArg> for UpdateForm {
    fn from(f: UpdateFormArg) -> Self {
        match f {
            UpdateFormArg::Symmetric => UpdateForm::Symmetric,
            UpdateFormArg::Published => UpdateForm::Published,
        }
    }
}

/// The fixed-point options (`replay`, `sweep`, `plan`, `cycles`).
#[derive(Args, Clone, Debug)]
pub struct FixedArgs {
    /// Rounding of every write-back.
    #[arg(long, value_enum, default_value_t = RoundingArg::Nearest)]
    pub rounding: RoundingArg,
    /// Covariance update of the hot-spot program.
    #[arg(long, value_enum, default_value_t = UpdateFormArg::Symmetric)]
    pub update_form: UpdateFormArg,
    /// Integer bits of headroom above the calibrated range of every buffer.
    #[arg(long, default_value_t = crate::qmodel::plan::DEFAULT_MARGIN_BITS)]
    pub margin_bits: i32,
    /// Calibration trace for the scaling plan, replayed under the loss policy (default: the
    /// shipped ranges, data/plan/ranges.toml, calibrated over data/envelope.toml).
    #[arg(long, conflicts_with = "ranges")]
    pub calibration: Option<PathBuf>,
    /// A ranges file written by `qekf envelope --out F` (a plan for another envelope) instead
    /// of the shipped one.
    #[arg(long, value_name = "F")]
    pub ranges: Option<PathBuf>,
    /// Pass measurement rows unwhitened (the plain Q-format baseline).
    #[arg(long)]
    pub no_whiten: bool,
}

impl FixedArgs {
    /// The shipped ranges, those of `--ranges F`, or those of `--calibration F` (replayed under
    /// `policy` with the setup's gate); `--no-whiten` without a calibration trace recalibrates
    /// the shipped envelope unwhitened.
    pub fn ranges(&self, setup: &Setup, policy: LossPolicy) -> Result<Ranges> {
        if let Some(p) = &self.ranges {
            let bytes = crate::trace::read_capped(p, crate::setup::MAX_SETUP_BYTES)?;
            let text = String::from_utf8(bytes).map_err(|_| anyhow::anyhow!("{}: not UTF-8 text", p.display()))?;
            return crate::envelope::ranges_from_toml(p, &text);
        }
        match &self.calibration {
            Some(p) => Ranges::calibrate_with(setup, &Trace::load(p)?, policy, Some(setup.gate), !self.no_whiten).map_err(anyhow::Error::msg),
            None if self.no_whiten => crate::envelope::calibrate(setup, &crate::envelope::Envelope::load(crate::envelope::ENVELOPE)?, false),
            None => Ranges::shipped(),
        }
    }

    pub fn plan(&self, setup: &Setup, policy: LossPolicy, word_bits: u32) -> Result<crate::qmodel::plan::ScalingPlan> {
        self.ranges(setup, policy)?.plan(word_bits, self.rounding.into(), self.margin_bits).map_err(anyhow::Error::msg)
    }

    /// The calibration input, if any, for [`crate::output::check_outputs`].
    pub fn paths(&self) -> Vec<(&'static str, &Path)> {
        self.calibration.iter().map(|p| ("--calibration", p.as_path())).chain(self.ranges.iter().map(|p| ("--ranges", p.as_path()))).collect()
    }
}

/// `--variant` and `--loss-policy`.
#[derive(Args, Clone, Debug)]
pub struct FilterArgs {
    /// Gyro-row Jacobian as published, or corrected.
    #[arg(long, value_enum, default_value_t = Variant::Published)]
    pub variant: Variant,
    /// What to do when IMU samples or markers are lost.
    #[arg(long, value_enum, default_value_t = LossPolicy::ReuseLast)]
    pub loss_policy: LossPolicy,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum GateArg {
    /// Reject measurement groups whose NIS exceeds the setup's `[gate]` thresholds.
    On,
    /// No gate: the published filter.
    Off,
}

/// `--gate on|off`.
#[derive(Args, Clone, Debug)]
pub struct GateArgs {
    /// The innovation gate (NIS per measurement group, thresholds from the setup's `[gate]`);
    /// off is the published filter.
    #[arg(long, value_enum, default_value_t = GateArg::On)]
    pub gate: GateArg,
}

impl GateArgs {
    pub fn on(&self) -> bool {
        self.gate == GateArg::On
    }

    /// The filter with the gate on (the setup's thresholds) or off.
    pub fn apply<E: CovarianceEngine>(&self, f: Filter<E>) -> Filter<E> {
        let thresholds = self.on().then_some(f.setup.gate);
        f.with_gate(thresholds)
    }

    /// The `gate:` line of the summaries: `gate: off`, or `gate: rejected gyro G, acc A, marker M
    /// (groups)`.
    pub fn summary_line(&self, counts: &qekf_core::gate::GateCounts) -> String {
        if self.on() {
            format!("gate: {counts}")
        } else {
            "gate: off".to_string()
        }
    }
}

/// Parses `12..=48`, `12..48` or a single `24`.
pub fn parse_word_range(s: &str) -> Result<std::ops::RangeInclusive<u32>, String> {
    let bad = || format!("`{s}`: expected a word length or a range like 12..=48");
    let (lo, hi) = if let Some((a, b)) = s.split_once("..=") {
        (a.trim().parse().map_err(|_| bad())?, b.trim().parse().map_err(|_| bad())?)
    } else if let Some((a, b)) = s.split_once("..") {
        let hi: u32 = b.trim().parse().map_err(|_| bad())?;
        (a.trim().parse().map_err(|_| bad())?, hi.checked_sub(1).ok_or_else(bad)?)
    } else {
        let w = s.trim().parse().map_err(|_| bad())?;
        (w, w)
    };
    if lo > hi || lo < 8 || hi > 64 {
        return Err(format!("`{s}`: word lengths must lie in 8..=64, low to high"));
    }
    Ok(lo..=hi)
}
