//! The `qekf` command line.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use std::ops::RangeInclusive;

use clap::{Args, Parser, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use qekf::qmodel::{F64Lean, FixedEngine, Ranges, UpdateForm};
use qekf::sweep::{self, SweepConfig};
use qekf_core::qformat::Rounding;

use qekf::ekf::{self, CovForm, CovarianceEngine, Filter, LossPolicy, Variant};
use qekf::output;
use qekf::setup::{Setup, VENDORED_SETUP};
use qekf::trace::{Trace, VENDORED_TRACE};

#[derive(Parser)]
#[command(name = "qekf", version, about = "Quaternion EKF pose estimation with an FPGA coprocessor")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum Engine {
    /// The published covariance algebra in f64 (reproduces reference_states.csv).
    F64,
    /// The coprocessor's lean hot-spot program in f64 (scaled units; exact in real arithmetic).
    F64Lean,
    /// The bit-exact Q-format model of the coprocessor.
    Fixed,
    /// The RustHDL coprocessor (AHB slave + sequencer + MAC lane), stepped clock by clock
    /// behind the M3 driver.
    Rtl,
    /// The coprocessor's generated Verilog, Verilated (random power-up values), behind the
    /// same M3 driver and AHB master as `rtl`.
    Verilator,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum RoundingArg {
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
enum SynthTop {
    /// The coprocessor top (AHB slave, sequencer, memory, microcode ROM, MAC lane, serial units).
    Coprocessor,
    /// The MAC lane alone.
    MacLane,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum UpdateFormArg {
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

/// The fixed-point options shared by `replay`, `sweep` and `plan`.
#[derive(Args, Clone, Debug)]
struct FixedArgs {
    /// Rounding of every write-back.
    #[arg(long, value_enum, default_value_t = RoundingArg::Nearest)]
    rounding: RoundingArg,
    /// Covariance update of the hot-spot program.
    #[arg(long, value_enum, default_value_t = UpdateFormArg::Symmetric)]
    update_form: UpdateFormArg,
    /// Integer bits of headroom above the calibrated range of every buffer.
    #[arg(long, default_value_t = qekf::qmodel::plan::DEFAULT_MARGIN_BITS)]
    margin_bits: i32,
    /// Calibration trace for the scaling plan, replayed under the loss policy (default: the
    /// shipped ranges, data/plan/ranges.toml, calibrated over data/envelope.toml).
    #[arg(long, conflicts_with = "ranges")]
    calibration: Option<PathBuf>,
    /// A ranges file written by `qekf envelope --out F` (a plan for another envelope) instead
    /// of the shipped one.
    #[arg(long, value_name = "F")]
    ranges: Option<PathBuf>,
    /// Pass measurement rows unwhitened (the plain Q-format baseline).
    #[arg(long)]
    no_whiten: bool,
}

impl FixedArgs {
    /// The shipped ranges, or those of `--calibration F` (replayed under `policy` with the
    /// setup's gate); `--no-whiten` without a calibration trace recalibrates the shipped
    /// envelope unwhitened.
    fn ranges(&self, setup: &Setup, policy: LossPolicy) -> Result<Ranges> {
        if let Some(p) = &self.ranges {
            let text = std::fs::read_to_string(p).with_context(|| format!("cannot read {}", p.display()))?;
            return qekf::envelope::ranges_from_toml(p, &text);
        }
        match &self.calibration {
            Some(p) => Ranges::calibrate_with(setup, &Trace::load(p)?, policy, Some(setup.gate), !self.no_whiten).map_err(anyhow::Error::msg),
            None if self.no_whiten => qekf::envelope::calibrate(setup, &qekf::envelope::Envelope::load(qekf::envelope::ENVELOPE)?, false),
            None => Ranges::shipped(),
        }
    }
}

/// Parses `12..=48`, `12..48` or a single `24`.
fn parse_word_range(s: &str) -> Result<RangeInclusive<u32>, String> {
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

#[derive(Subcommand)]
enum Command {
    /// Replay a trace through the filter and write or summarise the states.
    Replay {
        /// Setup file (constants of the platform and filter).
        #[arg(long, default_value = VENDORED_SETUP)]
        setup: PathBuf,
        /// Sensor trace in the documented CSV format.
        #[arg(long, default_value = VENDORED_TRACE)]
        trace: PathBuf,
        /// Which engine runs the hot spots.
        #[arg(long, value_enum, default_value_t = Engine::F64)]
        engine: Engine,
        /// Gyro-row Jacobian as published, or corrected.
        #[arg(long, value_enum, default_value_t = Variant::Published)]
        variant: Variant,
        /// Covariance update form of the f64 engine (published: (I - K C) P).
        #[arg(long, value_enum, default_value_t = CovForm::Published)]
        cov_form: CovForm,
        /// What to do when IMU samples or markers are lost.
        #[arg(long, value_enum, default_value_t = LossPolicy::ReuseLast)]
        loss_policy: LossPolicy,
        /// Write the states CSV (header of reference_states.csv) here instead of a summary.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Word length of the fixed engine.
        #[arg(long, default_value_t = DEFAULT_WORD_BITS, value_parser = clap::value_parser!(u32).range(8..=64))]
        word_bits: u32,
        /// MAC lanes of the coprocessor (rtl and verilator engines): 1, or 2 or 4 at W = 26
        /// (L terms of a dot per clock; the states are the same at every L).
        #[arg(long, default_value_t = 1)]
        lanes: u32,
        /// Dump a VCD waveform of the coprocessor's signals (open it with GTKWave; verilator
        /// engine only).
        #[arg(long, value_name = "FILE")]
        vcd: Option<PathBuf>,
        /// Clocks the VCD covers, from power-up (a whole-trace waveform is gigabytes).
        #[arg(long, default_value_t = 50_000, value_name = "N")]
        vcd_clocks: u64,
        /// Seed of the Verilated model's random power-up values (default: a fresh one, printed).
        #[arg(long, value_name = "N")]
        verilator_seed: Option<u32>,
        #[command(flatten)]
        fixed: FixedArgs,
    },
    /// Accuracy of the fixed-point model against f64 for a range of word lengths.
    Sweep {
        #[arg(long, default_value = VENDORED_SETUP)]
        setup: PathBuf,
        #[arg(long, default_value = VENDORED_TRACE)]
        trace: PathBuf,
        /// Word lengths, e.g. 12..=48.
        #[arg(long, default_value = "12..=48", value_parser = parse_word_range)]
        word_bits: RangeInclusive<u32>,
        #[arg(long, value_enum, default_value_t = Variant::Published)]
        variant: Variant,
        #[arg(long, value_enum, default_value_t = LossPolicy::ReuseLast)]
        loss_policy: LossPolicy,
        /// CSV output.
        #[arg(long, default_value = "sweep.csv")]
        out: PathBuf,
        /// SVG plot of error vs word length.
        #[arg(long, default_value = "sweep.svg")]
        plot: PathBuf,
        /// Sweep a set of runs (an envelope-format file, e.g. the held-out data/validation.toml)
        /// instead of --trace: per word length the largest error over the runs, each under its
        /// own loss policy.
        #[arg(long, value_name = "F")]
        set: Option<PathBuf>,
        #[command(flatten)]
        fixed: FixedArgs,
    },
    /// Write the generated Verilog (one module per file): the coprocessor top with its microcode
    /// ROM for the vendored-trace plan, the register map as a C header and a Markdown table, and
    /// the stand-alone datapath blocks where they exist at this word length.
    Codegen {
        /// Word length of the datapath.
        #[arg(long, default_value_t = qekf::hw::coproc::DEFAULT_WORD_BITS)]
        word_bits: u32,
        /// MAC lanes: 1, or 2 or 4 at W = 26.
        #[arg(long, default_value_t = 1)]
        lanes: u32,
        /// Output directory.
        #[arg(long, default_value = "hdl")]
        out: PathBuf,
    },
    /// Synthesise (and place and route) the generated Verilog for an FPGA; print resources and Fmax.
    Synth {
        #[arg(long, value_enum)]
        target: qekf::synth::Target,
        /// Word length of the datapath.
        #[arg(long, default_value_t = 24)]
        word_bits: u32,
        /// MAC lanes of the coprocessor: 1, or 2 or 4 at W = 26.
        #[arg(long, default_value_t = 1)]
        lanes: u32,
        /// What to synthesise: the whole coprocessor (default) or the MAC lane alone.
        #[arg(long, value_enum, default_value_t = SynthTop::Coprocessor)]
        top: SynthTop,
        /// Clock target for place-and-route, MHz.
        #[arg(long, default_value_t = 50.0)]
        freq: f64,
        /// Working directory for netlists and logs.
        #[arg(long, default_value = "target/synth")]
        work: PathBuf,
    },
    /// Simulate sensor data (trace.csv format) from a truth trajectory.
    Simulate(qekf::simulate::SimulateArgs),
    /// Replay a trace against a truth trajectory: Table-7 report, SVG plots.
    Evaluate(qekf::evaluate::EvaluateArgs),
    /// Calibrate the scaling ranges over an operating envelope and write them
    /// (data/plan/ranges.toml: the default plan of every engine).
    Envelope(qekf::envelope::EnvelopeArgs),
    /// Coprocessor cycles per hot spot: MACs, lane commands, write-back stalls, serial-unit
    /// clocks, cycles and the ratio to the MACs / L bound, for every command of the ROM.
    Cycles {
        #[arg(long, default_value = VENDORED_SETUP)]
        setup: PathBuf,
        #[arg(long, default_value = VENDORED_TRACE)]
        trace: PathBuf,
        /// Word length of the datapath.
        #[arg(long, default_value_t = qekf::hw::coproc::DEFAULT_WORD_BITS)]
        word_bits: u32,
        /// MAC lanes of the ROM and the cycle model (one of 1, 2, 4).
        #[arg(long, default_value_t = 1)]
        lanes: u32,
        /// Also run the first N steps of the trace on the RustHDL coprocessor (behind the
        /// driver) and check that its CYCLES register equals the model for every command.
        #[arg(long, default_value_t = 0)]
        rtl_steps: usize,
        /// Also write the report (Markdown) to this file.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Also plot the clocks of each hot spot of a step (predict + the 14-row update of
        /// --update-form) as stacked bars (SVG).
        #[arg(long, value_name = "F")]
        plot: Option<PathBuf>,
        #[command(flatten)]
        fixed: FixedArgs,
    },
    /// Print the scaling plan (state scaling, whitening, the Q format of every buffer).
    Plan {
        #[arg(long, default_value = VENDORED_SETUP)]
        setup: PathBuf,
        #[arg(long, default_value_t = DEFAULT_WORD_BITS, value_parser = clap::value_parser!(u32).range(8..=64))]
        word_bits: u32,
        /// Also write the plan as Rust source (`pub const PLAN: qekf_core::plan::PlanWords`),
        /// e.g. firmware/src/plan_generated.rs.
        #[arg(long, value_name = "F")]
        emit_rust: Option<PathBuf>,
        #[command(flatten)]
        fixed: FixedArgs,
    },
}

/// The default word length of the fixed engine and the generated hardware.
const DEFAULT_WORD_BITS: u32 = 32;

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Cycles { setup, trace, word_bits, lanes, rtl_steps, out, plot, fixed } => cycles(&setup, &trace, word_bits, lanes, rtl_steps, out, plot, &fixed),
        Command::Replay { setup, trace, engine, variant, cov_form, loss_policy, out, word_bits, lanes, vcd, vcd_clocks, verilator_seed, fixed } => {
            if lanes != 1 && !matches!(engine, Engine::Rtl | Engine::Verilator) {
                anyhow::bail!("--lanes {lanes}: only the rtl and verilator engines have lanes (the model's states do not depend on them)");
            }
            if vcd.is_some() && engine != Engine::Verilator {
                anyhow::bail!("--vcd needs --engine verilator (the RustHDL simulator of --engine rtl writes no waveform)");
            }
            let setup = Setup::load(&setup)?;
            let trace_data = Trace::load(&trace)?;
            let vendored = same_file(&trace, VENDORED_TRACE.as_ref());
            // Only the f64 engine is meant to reproduce the published implementation.
            let compare_reference = vendored && variant == Variant::Published && engine == Engine::F64;
            let cfg = SweepConfig { variant, policy: loss_policy, form: fixed.update_form.into(), rounding: fixed.rounding.into(), margin_bits: fixed.margin_bits };
            match engine {
                Engine::F64 => {
                    let f = Filter::new(setup, variant, loss_policy, ekf::F64Published::with_form(&Default::default(), cov_form));
                    replay_and_report(f, &trace_data, compare_reference, out, |_, _| Ok(()))
                }
                Engine::F64Lean => {
                    let ranges = fixed.ranges(&setup, loss_policy)?;
                    let f64_run = sweep::f64_replay(&setup, &trace_data, &cfg);
                    let f = Filter::new(setup, variant, loss_policy, F64Lean::f64(ranges.scaling.clone(), fixed.update_form.into()));
                    replay_and_report(f, &trace_data, compare_reference, out, |r, _| {
                        print_f64_deviation(r, &f64_run);
                        Ok(())
                    })
                }
                Engine::Rtl | Engine::Verilator => {
                    let ranges = fixed.ranges(&setup, loss_policy)?;
                    let plan = ranges.plan(word_bits, cfg.rounding, cfg.margin_bits).map_err(anyhow::Error::msg)?;
                    let f64_run = sweep::f64_replay(&setup, &trace_data, &cfg);
                    let (rtl, note) = if engine == Engine::Verilator {
                        use qekf::hw::verilator::{fresh_seed, verilator_coprocessor, VerilatorOptions};
                        let seed = verilator_seed.unwrap_or_else(fresh_seed);
                        let opts = VerilatorOptions { seed, vcd: vcd.clone(), vcd_clocks: Some(vcd_clocks), build_dir: None };
                        let image = qekf::hw::ucode::UcodeImage::for_plan(&plan, lanes)?;
                        let c = verilator_coprocessor(image, &opts).context("the verilator engine")?;
                        let mut note = format!("Verilator model: random power-up values, seed {seed} (--verilator-seed {seed} repeats them)");
                        if let Some(v) = &vcd {
                            note += &format!("; VCD of the first {vcd_clocks} clocks in {}", v.display());
                        }
                        (c, Some(note))
                    } else {
                        (qekf::hw::rtl::RtlCoprocessor::new(&plan, lanes)?, None)
                    };
                    let f = Filter::new(setup, variant, loss_policy, qekf::qmodel::coproc::CoprocEngine::new(rtl, &plan, fixed.update_form.into()));
                    let template = format!("{} [{{bar:40}}] {{pos}}/{{len}} steps, {{elapsed}} (eta {{eta}})", if engine == Engine::Verilator { "verilator" } else { "rtl" });
                    let bar = ProgressBar::new(trace_data.len() as u64).with_style(ProgressStyle::with_template(&template).expect("static template"));
                    let r = replay_with_progress(f, &trace_data, compare_reference, out, &bar, true, |r, f| {
                        print_f64_deviation(r, &f64_run);
                        println!("{}", f.engine.coproc.report());
                        if let Some(n) = &note {
                            println!("{n}");
                        }
                        let st = f.engine.stats();
                        println!("saturations (SAT_COUNT): {}; accumulator overflows: {}; Cholesky failures: {}", st.total_saturations(), st.acc_overflows, r.stats.failures);
                        Ok(())
                    });
                    bar.finish_and_clear();
                    r
                }
                Engine::Fixed => {
                    let ranges = fixed.ranges(&setup, loss_policy)?;
                    let plan = ranges.plan(word_bits, cfg.rounding, cfg.margin_bits).map_err(anyhow::Error::msg)?;
                    let f64_run = sweep::f64_replay(&setup, &trace_data, &cfg);
                    let f = Filter::new(setup, variant, loss_policy, FixedEngine::fixed(&plan, fixed.update_form.into()));
                    replay_and_report(f, &trace_data, compare_reference, out, |r, f| {
                        print_f64_deviation(r, &f64_run);
                        let st = &f.engine.arith.stats;
                        println!("saturations: {} {:?}; accumulator overflows: {}; Cholesky failures: {}", st.total_saturations(), st.saturated().map(|(b, n)| format!("{}: {n}", b.name())).collect::<Vec<_>>(), st.acc_overflows, r.stats.failures);
                        let m = f.engine.macs;
                        println!("MACs of the last step: predict {}, innovation {}, Cholesky {}, solves {}, update {} (total {}), {} square roots, {} reciprocals", m.predict, m.innovation, m.cholesky, m.solve, m.update, m.total(), m.sqrt, m.recip);
                        Ok(())
                    })
                }
            }
        }
        Command::Sweep { setup, trace, word_bits, variant, loss_policy, out, plot, set, fixed } => {
            let setup = Setup::load(&setup)?;
            let cfg = SweepConfig { variant, policy: loss_policy, form: fixed.update_form.into(), rounding: fixed.rounding.into(), margin_bits: fixed.margin_bits };
            let ranges = fixed.ranges(&setup, loss_policy)?;
            let n = word_bits.clone().count() as u64;
            let bar = ProgressBar::new(n).with_style(ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} word lengths, {elapsed} (eta {eta})").expect("static template")).with_message("sweep");
            let t = std::time::Instant::now();
            let (rows, title, what) = match &set {
                Some(path) => {
                    let env = qekf::envelope::Envelope::load(path)?;
                    let runs = env.runs(&setup, || {})?;
                    let set_runs: Vec<sweep::SetRun> = runs.iter().map(|r| sweep::SetRun { label: &r.spec.label, trace: &r.trace, policy: r.spec.policy }).collect();
                    let (rows, f64_gate) = sweep::sweep_set(&setup, &set_runs, &ranges, word_bits, &cfg, || bar.inc(1)).map_err(anyhow::Error::msg)?;
                    println!("{} runs of {} (f64: {f64_gate} gate rejections); plan: {}", runs.len(), path.display(), ranges.source);
                    let name = path.file_name().map_or_else(String::new, |n| n.to_string_lossy().into_owned());
                    (rows, format!("fixed point vs f64, {} runs of {name}, shipped plan", runs.len()), "every run of the set")
                }
                None => {
                    let trace_data = Trace::load(&trace)?;
                    let rows = sweep::sweep(&setup, &trace_data, &ranges, word_bits, &cfg, || bar.inc(1)).map_err(anyhow::Error::msg)?;
                    println!("plan: {}", ranges.source);
                    (rows, format!("fixed point vs f64, {} steps of {}", trace_data.len() - 1, trace_data.source.file_name().map_or_else(String::new, |n| n.to_string_lossy().into_owned())), "the whole trace")
                }
            };
            bar.finish_and_clear();
            let file = std::fs::File::create(&out).with_context(|| format!("cannot create {}", out.display()))?;
            sweep::write_csv(std::io::BufWriter::new(file), &rows).with_context(|| format!("cannot write {}", out.display()))?;
            sweep::plot_svg(&plot, &rows, &title)?;
            println!("{:>4} {:>12} {:>12} {:>12} {:>12} {:>6} {:>6} {:>6} {:>6} {:>8}", "W", "max mm", "rms mm", "max deg", "rms deg", "sat", "chol", "gate", "ooe", "diverged");
            for r in &rows {
                let e = &r.errors;
                println!("{:>4} {:>12.3e} {:>12.3e} {:>12.3e} {:>12.3e} {:>6} {:>6} {:>6} {:>6} {:>8}", r.word_bits, e.max_pos_mm, e.rms_pos_mm, e.max_att_deg, e.rms_att_deg, r.saturations, r.cholesky_failures, r.gate_rejections, r.out_of_envelope, r.diverged);
            }
            println!("wrote {} and {} in {:.1} s", out.display(), plot.display(), t.elapsed().as_secs_f64());
            match sweep::smallest_sufficient(&rows, sweep::TARGET_MM, sweep::TARGET_DEG) {
                Some(w) => println!("smallest word length within {} mm and {} deg of f64 over {what}: {w} bits", sweep::TARGET_MM, sweep::TARGET_DEG),
                None => println!("no word length in the sweep stays within {} mm and {} deg of f64 over {what}", sweep::TARGET_MM, sweep::TARGET_DEG),
            }
            Ok(())
        }
        Command::Codegen { word_bits, lanes, out } => {
            let files = qekf::codegen::write(word_bits, lanes, &out)?;
            for f in &files {
                println!("wrote {}", f.display());
            }
            Ok(())
        }
        Command::Synth { target, word_bits, lanes, top, freq, work } => {
            if lanes != 1 && top == SynthTop::MacLane {
                anyhow::bail!("--lanes {lanes}: the stand-alone MAC lane is synthesised with one lane; the coprocessor (--top coprocessor) has lanes");
            }
            let dir = work.join(format!("{}-w{word_bits}-l{lanes}-{top:?}", target.name()).to_lowercase());
            let (files, top, clock) = match top {
                SynthTop::MacLane => {
                    let cfg = qekf::hw::HwConfig::new(word_bits);
                    (qekf::hw::write_verilog(&cfg, &dir.join("hdl"))?, cfg.module_names()[0].clone(), "clock")
                }
                SynthTop::Coprocessor => {
                    let plan = Ranges::shipped()?.plan(word_bits, Rounding::Nearest, qekf::qmodel::plan::DEFAULT_MARGIN_BITS).map_err(anyhow::Error::msg)?;
                    let files = qekf::hw::coproc::write_coproc_verilog(&qekf::hw::ucode::UcodeImage::for_plan(&plan, lanes)?, &dir.join("hdl"))?;
                    let vfiles: Vec<PathBuf> = files.into_iter().filter(|f| f.extension().is_some_and(|e| e == "v")).collect();
                    let top = vfiles.first().and_then(|f| f.file_stem()).map(|s| s.to_string_lossy().into_owned()).context("no Verilog generated")?;
                    (vfiles, top, "hclk")
                }
            };
            eprintln!("synthesising {top} for {} ...", target.name());
            let report = qekf::synth::synth(target, &files, &top, clock, freq, &dir)?;
            print!("{report}");
            Ok(())
        }
        Command::Simulate(args) => qekf::simulate::run_simulate(&args),
        Command::Evaluate(args) => qekf::evaluate::run_evaluate(&args),
        Command::Envelope(args) => qekf::envelope::run_envelope(&args),
        Command::Plan { setup, word_bits, emit_rust, fixed } => {
            let setup = Setup::load(&setup)?;
            let plan = fixed.ranges(&setup, LossPolicy::ReuseLast)?.plan(word_bits, fixed.rounding.into(), fixed.margin_bits).map_err(anyhow::Error::msg)?;
            print!("{plan}");
            if let Some(path) = emit_rust {
                std::fs::write(&path, plan.emit_rust()).with_context(|| format!("cannot write {}", path.display()))?;
                println!("wrote {}", path.display());
            }
            Ok(())
        }
    }
}

fn same_file(a: &std::path::Path, b: &std::path::Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    }
}

fn print_f64_deviation(r: &ekf::Replay, f64_run: &ekf::Replay) {
    let e = sweep::pose_errors(r, f64_run);
    println!("largest deviation from the f64 engine: {:.3e} mm, {:.3e} deg (rms {:.3e} mm, {:.3e} deg)", e.max_pos_mm, e.max_att_deg, e.rms_pos_mm, e.rms_att_deg);
}

fn replay_and_report<E: CovarianceEngine>(
    f: Filter<E>,
    trace: &Trace,
    compare_reference: bool,
    out: Option<PathBuf>,
    extra: impl FnOnce(&ekf::Replay, &Filter<E>) -> Result<()>,
) -> Result<()> {
    replay_with_progress(f, trace, compare_reference, out, &ProgressBar::hidden(), false, extra)
}

fn replay_with_progress<E: CovarianceEngine>(
    mut f: Filter<E>,
    trace: &Trace,
    compare_reference: bool,
    out: Option<PathBuf>,
    bar: &ProgressBar,
    extra_with_out: bool,
    extra: impl FnOnce(&ekf::Replay, &Filter<E>) -> Result<()>,
) -> Result<()> {
    let name = f.engine.name();
    let r = ekf::replay(&mut f, trace, |i| bar.set_position(i as u64 + 1));
    if let Some(path) = out {
        let file = std::fs::File::create(&path).with_context(|| format!("cannot create {}", path.display()))?;
        output::write_states(std::io::BufWriter::new(file), &r.rows).with_context(|| format!("cannot write {}", path.display()))?;
        eprintln!("wrote {} rows to {}", r.rows.len(), path.display());
        // The coprocessor engines' counters (cycles, bus clocks, simulator speed) still go out.
        if extra_with_out {
            bar.finish_and_clear();
            extra(&r, &f)?;
        }
        return Ok(());
    }
    let steps = r.stats.steps;
    println!("engine {name}, variant {:?}, loss policy {:?}", f.variant, f.policy);
    println!("steps: {steps} (trace {})", trace.source.display());
    println!("mean time per step: {:.2} us", r.step_seconds / steps.max(1) as f64 * 1e6);
    let (p, rpy) = ekf::filter::pose_mm_deg(&f.x);
    println!("final position: x {:.3} mm, y {:.3} mm, z {:.3} mm", p[0], p[1], p[2]);
    println!("final attitude: roll {:.4} deg, pitch {:.4} deg, yaw {:.4} deg", rpy[0], rpy[1], rpy[2]);
    let st = &r.stats;
    println!(
        "lost input: imu reused {}, imu absent {}, markers reused {}, camera rows dropped {}; failed updates {}",
        st.imu_reused, st.imu_absent, st.camera_reused, st.camera_absent, st.failures
    );
    println!("gate: {}; steps out of the plan's envelope: {}", st.gate, st.out_of_envelope);
    extra(&r, &f)?;
    if compare_reference {
        let reference = output::read_states(output::VENDORED_REFERENCE)?;
        let tol = output::REFERENCE_TOLERANCE;
        match output::compare(&r.rows, &reference, tol) {
            Ok(d) => {
                let verdict = if d.ratio <= 1.0 { "matches" } else { "DOES NOT match" };
                println!(
                    "reference_states.csv: {verdict} (tolerance {:e} rel / {:e} abs); largest deviation at k = {}, {}: {:e} vs {:e} ({:.3} of tolerance)",
                    tol.rel, tol.abs, d.k, d.column, d.ours, d.reference, d.ratio
                );
                let (dp, da) = r.rows.iter().zip(&reference).fold((0.0f64, 0.0f64), |(mp, ma), (a, b)| {
                    let (p, q) = ekf::filter::pose_deviation(&a.x, &b.x);
                    (mp.max(p), ma.max(q))
                });
                println!("largest pose deviation from the reference: {dp:.3e} mm, {da:.3e} deg");
            }
            Err(e) => println!("reference_states.csv: cannot compare ({e})"),
        }
    }
    Ok(())
}

/// `qekf cycles`: the cycle report of the ROM for the trace's plan, optionally checked
/// against the RustHDL circuit on the first steps of the trace.
#[allow(clippy::too_many_arguments)]
fn cycles(setup: &Path, trace: &Path, word_bits: u32, lanes: u32, rtl_steps: usize, out: Option<PathBuf>, plot: Option<PathBuf>, fixed: &FixedArgs) -> Result<()> {
    use qekf::hw::{cycles, rtl::RtlCoprocessor, ucode};
    let setup = Setup::load(setup)?;
    let trace = Trace::load(trace)?;
    let plan = fixed.ranges(&setup, LossPolicy::ReuseLast)?.plan(word_bits, fixed.rounding.into(), fixed.margin_bits).map_err(anyhow::Error::msg)?;
    let image = ucode::UcodeImage::for_plan(&plan, lanes)?;
    let reports = cycles::all_commands(&image)?;
    let text = cycles::markdown(&image, &reports);
    print!("{text}");
    if let Some(p) = out {
        std::fs::write(&p, &text).with_context(|| format!("writing {}", p.display()))?;
    }
    if let Some(p) = plot {
        let form: UpdateForm = fixed.update_form.into();
        let update = ucode::Command::Update { rows: qekf_core::program::N_MEAS, form };
        let step: Vec<&cycles::CommandCycles> = reports.iter().filter(|r| r.command == ucode::Command::Predict || r.command == update).collect();
        cycles::plot_svg(&p, &image, &step)?;
        println!("wrote {}", p.display());
    }
    if rtl_steps > 0 {
        let steps = rtl_steps.min(trace.len().saturating_sub(1));
        let rtl = RtlCoprocessor::new(&plan, lanes)?;
        let mut f = Filter::new(setup, Variant::Published, LossPolicy::ReuseLast, qekf::qmodel::coproc::CoprocEngine::new(rtl, &plan, fixed.update_form.into()));
        f.initialise(&trace.samples[0]);
        for (k, s) in trace.samples.iter().enumerate().skip(1).take(steps) {
            // A pivot that fails is a flagged state the check covers; anything else is an error.
            match f.step(s).failure {
                None | Some(qekf::ekf::engine::EngineError::NotPositiveDefinite { .. }) => {}
                Some(e) => anyhow::bail!("step {k} on the RustHDL coprocessor: {e}"),
            }
        }
        let mut checked = 0;
        for rec in &f.engine.coproc.commands {
            let model = f.engine.coproc.modelled_cycles(rec)?;
            anyhow::ensure!(model == rec.cycles as u64, "{}: the RTL's CYCLES is {}, the model's {model}", cycles::command_name(rec.command), rec.cycles);
            checked += 1;
        }
        println!("\nRTL check: {checked} commands of the first {steps} steps on the RustHDL coprocessor; CYCLES equal to the model in every one");
    }
    Ok(())
}
