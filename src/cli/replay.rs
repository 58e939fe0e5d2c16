//! `qekf replay`: a trace through the filter on one engine; a summary, or the states CSV.
//!
//! The summary always has a `health:` line (saturations, gate rejections, Cholesky failures,
//! bus/simulator errors, out-of-envelope steps) and a line beginning exactly `gate:` (`gate:
//! rejected gyro G, acc A, marker M (groups)`, or `gate: off`). With `--out` the summary goes to
//! stderr. A bus or simulator error, or a non-finite state or covariance, ends the run with an
//! error (non-zero exit).

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};

use super::{FilterArgs, FixedArgs, GateArgs, HwArgs, InputArgs, WordArgs};
use crate::ekf::{self, CovForm, CovarianceEngine, F64Published, Filter, Replay, Variant};
use crate::output;
use crate::qmodel::{F64Lean, FixedEngine};
use crate::setup::Setup;
use crate::sweep;
use crate::trace::{Trace, VENDORED_TRACE};

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Engine {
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

/// Which host share drives a fixed-point engine.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Host {
    /// The model's host share in f64 (f, A, h, C, z - h as the f64 filter computes them),
    /// quantised into the plan's formats: the fixed-point figures of the sweep, the envelope
    /// and the validation set are measured this way, isolating the hot spots' word length.
    F64,
    /// The M3's integer host share (`qekf_core::filter`, 32-bit words) fed the trace as the
    /// sensor packets carry it: the deployed system bit for bit (`qekf cosim` writes the same
    /// bytes). Published gyro rows or corrected, either loss policy; no envelope clamp.
    M3,
}

#[derive(Args, Clone, Debug)]
pub struct ReplayArgs {
    #[command(flatten)]
    pub inputs: InputArgs,
    /// Which engine runs the hot spots.
    #[arg(long, value_enum, default_value_t = Engine::F64)]
    pub engine: Engine,
    /// The host share of the fixed, rtl and verilator engines (default f64: the model the
    /// accuracy figures are measured with; m3: what the firmware computes).
    #[arg(long, value_enum, default_value_t = Host::F64)]
    pub host: Host,
    #[command(flatten)]
    pub filter: FilterArgs,
    #[command(flatten)]
    pub gate: GateArgs,
    /// Covariance update form of the f64 engine (published: (I - K C) P).
    #[arg(long, value_enum, default_value_t = CovForm::Published)]
    pub cov_form: CovForm,
    /// Write the states CSV (header of reference_states.csv) here; the summary then goes to
    /// stderr.
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub word: WordArgs,
    #[command(flatten)]
    pub hw: HwArgs,
    /// Dump a VCD waveform of the coprocessor's signals (open it with GTKWave; verilator
    /// engine only).
    #[arg(long, value_name = "FILE")]
    pub vcd: Option<PathBuf>,
    /// Clocks the VCD covers, from power-up (a whole-trace waveform is gigabytes).
    #[arg(long, default_value_t = 50_000, value_name = "N")]
    pub vcd_clocks: u64,
    /// Seed of the Verilated model's random power-up values (default: a fresh one, printed).
    #[arg(long, value_name = "N")]
    pub verilator_seed: Option<u32>,
    #[command(flatten)]
    pub fixed: FixedArgs,
}

/// What an engine adds to the summary.
#[derive(Default)]
struct Extra {
    /// Saturated write-backs (an f64 engine has none).
    saturations: u64,
    lines: Vec<String>,
}

pub fn run(a: &ReplayArgs) -> Result<()> {
    let engine = a.engine;
    let lanes = a.hw.lanes;
    if lanes != 1 && !matches!(engine, Engine::Rtl | Engine::Verilator) {
        anyhow::bail!("--lanes {lanes}: only the rtl and verilator engines have lanes (the model's states do not depend on them)");
    }
    if a.vcd.is_some() && engine != Engine::Verilator {
        anyhow::bail!("--vcd needs --engine verilator (the RustHDL simulator of --engine rtl writes no waveform)");
    }
    let mut inputs = a.inputs.paths();
    inputs.extend(a.fixed.paths());
    inputs.push(("the reference", std::path::Path::new(output::VENDORED_REFERENCE)));
    let outputs: Vec<(&str, &std::path::Path)> =
        a.out.iter().map(|p| ("--out", p.as_path())).chain(a.vcd.iter().map(|p| ("--vcd", p.as_path()))).collect();
    output::check_outputs(&inputs, &outputs)?;

    let (setup, trace) = a.inputs.load()?;
    let vendored = same_file(&a.inputs.trace, VENDORED_TRACE.as_ref());
    // Only the f64 engine is meant to reproduce the published implementation.
    let compare_reference = vendored && a.filter.variant == Variant::Published && engine == Engine::F64;
    let (variant, policy) = (a.filter.variant, a.filter.loss_policy);
    let form = a.fixed.update_form.into();
    if a.host == Host::M3 {
        return replay_m3(a, &setup, &trace);
    }
    match engine {
        Engine::F64 => {
            let f = a.gate.apply(Filter::new(setup, variant, policy, F64Published::with_form(&Default::default(), a.cov_form)));
            replay_and_report(a, f, &trace, compare_reference, &ProgressBar::hidden(), |_, _| Ok(Extra::default()))
        }
        Engine::F64Lean => {
            let ranges = a.fixed.ranges(&setup, policy)?;
            let reference = f64_run(a, &setup, &trace);
            let f = a.gate.apply(Filter::new(setup, variant, policy, F64Lean::f64(ranges.scaling.clone(), form)));
            replay_and_report(a, f, &trace, compare_reference, &ProgressBar::hidden(), |r, _| {
                Ok(Extra { saturations: 0, lines: vec![f64_deviation(r, &reference)] })
            })
        }
        Engine::Fixed => {
            let plan = a.fixed.plan(&setup, policy, a.word.word_bits)?;
            let reference = f64_run(a, &setup, &trace);
            let f = a.gate.apply(Filter::new(setup, variant, policy, FixedEngine::fixed(&plan, form)));
            replay_and_report(a, f, &trace, compare_reference, &ProgressBar::hidden(), |r, f| {
                let st = &f.engine.arith.stats;
                let m = f.engine.macs;
                Ok(Extra {
                    saturations: st.total_saturations(),
                    lines: vec![
                        f64_deviation(r, &reference),
                        format!("saturations: {} {:?}; accumulator overflows: {}; Cholesky failures: {}", st.total_saturations(), st.saturated().map(|(b, n)| format!("{}: {n}", b.name())).collect::<Vec<_>>(), st.acc_overflows, r.stats.failures),
                        format!("MACs of the last step: predict {}, innovation {}, Cholesky {}, solves {}, update {} (total {}), {} square roots, {} reciprocals", m.predict, m.innovation, m.cholesky, m.solve, m.update, m.total(), m.sqrt, m.recip),
                    ],
                })
            })
        }
        Engine::Rtl | Engine::Verilator => {
            let plan = a.fixed.plan(&setup, policy, a.word.word_bits)?;
            let reference = f64_run(a, &setup, &trace);
            let (rtl, note) = if engine == Engine::Verilator {
                use crate::hw::verilator::{fresh_seed, verilator_coprocessor, VerilatorOptions};
                let seed = a.verilator_seed.unwrap_or_else(fresh_seed);
                let opts = VerilatorOptions { seed, vcd: a.vcd.clone(), vcd_clocks: Some(a.vcd_clocks), build_dir: None };
                let image = crate::hw::ucode::UcodeImage::for_plan(&plan, lanes)?;
                let c = verilator_coprocessor(image, &opts).context("the verilator engine")?;
                let mut note = format!("Verilator model: random power-up values, seed {seed} (--verilator-seed {seed} repeats them)");
                if let Some(v) = &a.vcd {
                    note += &format!("; VCD of the first {} clocks in {}", a.vcd_clocks, v.display());
                }
                (c, Some(note))
            } else {
                (crate::hw::rtl::RtlCoprocessor::new(&plan, lanes)?, None)
            };
            let f = a.gate.apply(Filter::new(setup, variant, policy, crate::qmodel::coproc::CoprocEngine::new(rtl, &plan, form)));
            let template = format!(
                "{} [{{bar:40}}] {{pos}}/{{len}} steps, {{elapsed}} (eta {{eta}})",
                if engine == Engine::Verilator { "verilator" } else { "rtl" }
            );
            let bar = ProgressBar::new(trace.len() as u64).with_style(ProgressStyle::with_template(&template).expect("static template"));
            let r = replay_and_report(a, f, &trace, compare_reference, &bar, |r, f| {
                let mut lines = vec![f64_deviation(r, &reference), f.engine.coproc.report().to_string()];
                lines.extend(note.clone());
                let st = f.engine.stats();
                lines.push(format!(
                    "saturations (SAT_COUNT): {}; accumulator overflows: {}; Cholesky failures: {}",
                    st.total_saturations(),
                    st.acc_overflows,
                    r.stats.failures
                ));
                Ok(Extra { saturations: st.total_saturations(), lines })
            });
            bar.finish_and_clear();
            r
        }
    }
}

/// `--host m3`: the deployed filter (`crate::m3`), its hot spots in software (`fixed`) or on
/// the rtl or Verilated coprocessor behind the M3 driver.
fn replay_m3(a: &ReplayArgs, setup: &Setup, trace: &Trace) -> Result<()> {
    use crate::m3::{self, M3Options};
    use qekf_core::filter::Software;
    let plan = a.fixed.plan(setup, a.filter.loss_policy, a.word.word_bits)?;
    let o = M3Options {
        variant: a.filter.variant,
        form: a.fixed.update_form.into(),
        policy: a.filter.loss_policy,
        gate: a.gate.on().then_some(setup.gate),
    };
    let bar = ProgressBar::new(trace.len().saturating_sub(1) as u64)
        .with_style(ProgressStyle::with_template("m3 [{bar:40}] {pos}/{len} steps, {elapsed} (eta {eta})").expect("static template"));
    let progress = |i: usize| bar.set_position(i as u64);
    let (run, name) = match a.engine {
        Engine::F64 | Engine::F64Lean => anyhow::bail!("--host m3 needs a fixed-point engine: fixed, rtl or verilator"),
        Engine::Fixed => (m3::run(setup, trace, plan.words(), &o, Software, progress)?, "fixed (software hot spots)".to_string()),
        Engine::Rtl | Engine::Verilator => {
            let image = crate::hw::ucode::UcodeImage::for_plan(&plan, a.hw.lanes)?;
            let master = if a.engine == Engine::Verilator {
                use crate::hw::verilator::{fresh_seed, VerilatorOptions, VerilatorTop};
                let opts = VerilatorOptions {
                    seed: a.verilator_seed.unwrap_or_else(fresh_seed),
                    vcd: a.vcd.clone(),
                    vcd_clocks: Some(a.vcd_clocks),
                    build_dir: None,
                };
                crate::hw::rtl::AhbMaster::from_pins(Box::new(VerilatorTop::new(&image, &opts).context("the verilator engine")?))?
            } else {
                crate::hw::rtl::AhbMaster::new(&image)?
            };
            let bus = crate::hw::rtl::SharedBus(std::rc::Rc::new(std::cell::RefCell::new(master)));
            let driver = qekf_driver::Driver::init(bus, plan.word_bits).map_err(|e| anyhow::anyhow!("bringing up the coprocessor: {e:?}"))?;
            let name = format!("{:?} coprocessor, L = {}, behind the M3 driver", a.engine, a.hw.lanes).to_lowercase();
            (m3::run(setup, trace, plan.words(), &o, qekf_driver::CoprocHotSpots::new(driver), progress)?, name)
        }
    };
    bar.finish_and_clear();
    let mut lines = Vec::new();
    if let Some(path) = &a.out {
        output::write_file(path, |w| output::write_states(w, &run.rows))?;
        lines.push(format!("wrote {} rows to {}", run.rows.len(), path.display()));
    }
    lines.push(format!(
        "engine {name}, host m3, W = {}, variant {:?}, loss policy {:?}, gate {}",
        plan.word_bits,
        a.filter.variant,
        a.filter.loss_policy,
        if a.gate.on() { "on" } else { "off" }
    ));
    lines.push(format!("steps: {} (trace {})", run.stats.steps, trace.source.display()));
    let f64_rows = f64_run(a, setup, trace);
    let e = sweep::pose_errors(&Replay { rows: run.rows.clone(), ..f64_rows.clone() }, &f64_rows);
    lines.push(format!(
        "largest deviation from the f64 engine: {:.3e} mm, {:.3e} deg (rms {:.3e} mm, {:.3e} deg)",
        e.max_pos_mm, e.max_att_deg, e.rms_pos_mm, e.rms_att_deg
    ));
    let st = &run.stats;
    lines.push(format!(
        "lost input: imu reused {}, imu absent {}, markers reused {}, camera rows dropped {}; failed updates {}; host-share range errors {}",
        st.imu_reused, st.imu_absent, st.camera_reused, st.camera_absent, st.cholesky_failures, st.host_failures
    ));
    let stats = ekf::RunStats {
        steps: st.steps,
        failures: st.cholesky_failures,
        backend_errors: st.device_errors,
        gate: st.gate,
        out_of_envelope: st.out_of_envelope,
        ..Default::default()
    };
    lines.push(health_line(run.saturations, &stats));
    lines.push(a.gate.summary_line(&st.gate));
    print_summary(&lines, a.out.is_some())
}

/// The f64 run the fixed-point engines are compared with: the same variant, loss policy and gate.
fn f64_run(a: &ReplayArgs, setup: &Setup, trace: &Trace) -> Replay {
    let mut f = a.gate.apply(Filter::new(setup.clone(), a.filter.variant, a.filter.loss_policy, F64Published::new(&Default::default())));
    ekf::replay(&mut f, trace, |_| {})
}

fn same_file(a: &std::path::Path, b: &std::path::Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    }
}

fn f64_deviation(r: &Replay, f64_run: &Replay) -> String {
    let e = sweep::pose_errors(r, f64_run);
    format!(
        "largest deviation from the f64 engine: {:.3e} mm, {:.3e} deg (rms {:.3e} mm, {:.3e} deg)",
        e.max_pos_mm, e.max_att_deg, e.rms_pos_mm, e.rms_att_deg
    )
}

fn replay_and_report<E: CovarianceEngine>(
    a: &ReplayArgs,
    mut f: Filter<E>,
    trace: &Trace,
    compare_reference: bool,
    bar: &ProgressBar,
    extra: impl FnOnce(&Replay, &Filter<E>) -> Result<Extra>,
) -> Result<()> {
    let name = f.engine.name();
    let r = ekf::try_replay(&mut f, trace, |i| bar.set_position(i as u64 + 1))?;
    bar.finish_and_clear();
    let mut lines = Vec::new();
    if let Some(path) = &a.out {
        output::write_file(path, |w| output::write_states(w, &r.rows))?;
        lines.push(format!("wrote {} rows to {}", r.rows.len(), path.display()));
    }
    let steps = r.stats.steps;
    lines.push(format!("engine {name}, variant {:?}, loss policy {:?}, gate {}", f.variant, f.policy, if a.gate.on() { "on" } else { "off" }));
    lines.push(format!("steps: {steps} (trace {})", trace.source.display()));
    lines.push(format!("mean time per step: {:.2} us", r.step_seconds / steps.max(1) as f64 * 1e6));
    let (p, rpy) = ekf::filter::pose_mm_deg(&f.x);
    lines.push(format!("final position: x {:.3} mm, y {:.3} mm, z {:.3} mm", p[0], p[1], p[2]));
    lines.push(format!("final attitude: roll {:.4} deg, pitch {:.4} deg, yaw {:.4} deg", rpy[0], rpy[1], rpy[2]));
    let st = &r.stats;
    lines.push(format!(
        "lost input: imu reused {}, imu absent {}, markers reused {}, camera rows dropped {}; failed updates {}",
        st.imu_reused, st.imu_absent, st.camera_reused, st.camera_absent, st.failures
    ));
    let extra = extra(&r, &f)?;
    lines.extend(extra.lines);
    lines.push(health_line(extra.saturations, st));
    lines.push(a.gate.summary_line(&st.gate));
    if compare_reference {
        lines.extend(reference_lines(&r)?);
    }
    print_summary(&lines, a.out.is_some())
}

/// The summary's lines, on stderr when the states CSV goes to a file (`--out`), else on stdout.
fn print_summary(lines: &[String], to_stderr: bool) -> Result<()> {
    let text: String = lines.iter().map(|l| format!("{l}\n")).collect();
    if to_stderr {
        std::io::stderr().write_all(text.as_bytes())?;
    } else {
        std::io::stdout().write_all(text.as_bytes())?;
    }
    Ok(())
}

/// The `health:` line: everything that went wrong and was recovered from, each counted apart.
pub fn health_line(saturations: u64, st: &ekf::RunStats) -> String {
    // `RunStats::out_of_envelope`: steps the engine flagged past its plan's envelope
    // (`CovarianceEngine::out_of_envelope`; never for f64).
    format!(
        "health: saturations {saturations}, gate rejections {} (groups), Cholesky failures {}, bus/simulator errors {}, out-of-envelope steps {}",
        st.gate.total(),
        st.failures,
        st.backend_errors,
        st.out_of_envelope
    )
}

fn reference_lines(r: &Replay) -> Result<Vec<String>> {
    let reference = output::read_states(output::VENDORED_REFERENCE)?;
    let tol = output::REFERENCE_TOLERANCE;
    Ok(match output::compare(&r.rows, &reference, tol) {
        Ok(d) => {
            let verdict = if d.ratio <= 1.0 { "matches" } else { "DOES NOT match" };
            let (dp, da) = r.rows.iter().zip(&reference).fold((0.0f64, 0.0f64), |(mp, ma), (a, b)| {
                let (p, q) = ekf::filter::pose_deviation(&a.x, &b.x);
                (mp.max(p), ma.max(q))
            });
            vec![
                format!(
                    "reference_states.csv: {verdict} (tolerance {:e} rel / {:e} abs); largest deviation at k = {}, {}: {:e} vs {:e} ({:.3} of tolerance)",
                    tol.rel, tol.abs, d.k, d.column, d.ours, d.reference, d.ratio
                ),
                format!("largest pose deviation from the reference: {dp:.3e} mm, {da:.3e} deg"),
            ]
        }
        Err(e) => vec![format!("reference_states.csv: cannot compare ({e})")],
    })
}
