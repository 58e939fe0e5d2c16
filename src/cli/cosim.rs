//! `qekf cosim`: the Cortex-M3 firmware under QEMU drives the simulated coprocessor over the
//! semihosting bridge (`crate::cosim`), or runs its all-software path; writes the states CSV
//! (byte-identical to `qekf replay --engine fixed --host m3` at the same plan) and prints the
//! `end-to-end:` line.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

use super::{FixedArgs, GateArgs, HwArgs, InputArgs, WordArgs};
use crate::cosim::{self, CosimConfig, CosimEngine};
use crate::ekf::LossPolicy;
use crate::output;

#[derive(Args, Clone, Debug)]
pub struct CosimArgs {
    #[command(flatten)]
    pub inputs: InputArgs,
    /// Where the hot spots run: the Verilated coprocessor, the RustHDL circuit (slow, for
    /// debugging), or the firmware's all-software path.
    #[arg(long, value_enum, default_value_t = CosimEngine::Verilator)]
    pub engine: CosimEngine,
    #[command(flatten)]
    pub word: WordArgs,
    #[command(flatten)]
    pub hw: HwArgs,
    /// The firmware's innovation gate (a rebuild of the firmware).
    #[command(flatten)]
    pub gate: GateArgs,
    /// Write the states CSV (the header of reference_states.csv) here.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write the per-step costs (cycles, M3 instructions by part, bus cycles, waits,
    /// coprocessor clocks, transfers) as CSV here.
    #[arg(long, value_name = "F")]
    pub steps_csv: Option<PathBuf>,
    /// Plot where each step's cycles go (SVG).
    #[arg(long, value_name = "F")]
    pub plot: Option<PathBuf>,
    /// Write every bridge request (kind, offset, value) with the M3 instructions before it
    /// here (CSV): where the driver's time goes.
    #[arg(long, value_name = "F")]
    pub bridge_log: Option<PathBuf>,
    /// Seed of the Verilated model's random power-up values.
    #[arg(long, default_value_t = 1)]
    pub verilator_seed: u32,
    /// Seconds before QEMU is stopped.
    #[arg(long, default_value_t = 1800)]
    pub timeout: u64,
    /// Keep the work directory (the firmware's plan, its log, the FIFOs) here instead of a
    /// temporary one.
    #[arg(long, value_name = "DIR")]
    pub work_dir: Option<PathBuf>,
    #[command(flatten)]
    pub fixed: FixedArgs,
}

pub fn run(a: &CosimArgs) -> Result<()> {
    let mut inputs = a.inputs.paths();
    inputs.extend(a.fixed.paths());
    let outputs: Vec<_> = [("--out", &a.out), ("--steps-csv", &a.steps_csv), ("--plot", &a.plot), ("--bridge-log", &a.bridge_log)]
        .into_iter()
        .filter_map(|(n, p)| p.as_deref().map(|p| (n, p)))
        .collect();
    output::check_outputs(&inputs, &outputs)?;
    if a.hw.lanes != 1 && a.engine == CosimEngine::Software {
        bail!("--lanes {}: the software engine has no lanes", a.hw.lanes);
    }
    let (setup, trace) = a.inputs.load()?;
    // What the firmware's build encodes into sensor packets must fit them: say so here, not
    // as a panic of its build script.
    crate::m3::samples(&trace)?;
    let plan = a.fixed.plan(&setup, LossPolicy::ReuseLast, a.word.word_bits)?;
    if a.fixed.update_form != super::UpdateFormArg::Symmetric {
        bail!("--update-form: the firmware runs the symmetric update");
    }
    let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.subsec_nanos());
    let work = a.work_dir.clone().unwrap_or_else(|| std::env::temp_dir().join(format!("qekf-cosim-{}-{nanos}", std::process::id())));
    std::fs::create_dir_all(&work).with_context(|| format!("creating {}", work.display()))?;
    let r = run_in(a, &work, plan, &trace);
    if a.work_dir.is_none() {
        let _ = std::fs::remove_dir_all(&work);
    }
    r
}

fn run_in(a: &CosimArgs, work: &std::path::Path, plan: crate::qmodel::ScalingPlan, trace: &crate::trace::Trace) -> Result<()> {
    let work = work.to_path_buf();
    let cfg = CosimConfig {
        engine: a.engine,
        lanes: a.hw.lanes,
        setup: a.inputs.setup.clone(),
        trace: a.inputs.trace.clone(),
        plan,
        verilator_seed: a.verilator_seed,
        timeout_s: a.timeout,
        gate: a.gate.on(),
        bridge_log: a.bridge_log.clone(),
    };
    let steps = trace.len().saturating_sub(1) as u64;
    let bar = ProgressBar::new(steps);
    bar.set_style(
        ProgressStyle::with_template("cosim [{bar:40}] {pos}/{len} steps, {elapsed} (eta {eta})").unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    eprintln!("cosim: building the firmware and the {:?} coprocessor (W = {}, L = {})...", a.engine, a.word.word_bits, a.hw.lanes);
    let r = cosim::cosim(&cfg, &work, |k| bar.set_position(k.max(0) as u64));
    bar.finish_and_clear();
    let r = r?;
    std::fs::write(work.join("firmware.log"), r.log.join("\n") + "\n").ok();
    let mut lines = Vec::new();
    if let Some(p) = &a.out {
        output::write_file(p, |w| output::write_states(w, &r.rows))?;
        lines.push(format!("wrote {} rows to {}", r.rows.len(), p.display()));
    }
    if let Some(p) = &a.steps_csv {
        output::write_file(p, |w| cosim::write_steps_csv(w, &r.steps))?;
        lines.push(format!("wrote {} step costs to {}", r.steps.len(), p.display()));
    }
    if let Some(p) = &a.plot {
        let title =
            format!("qekf cosim --engine {:?} --word-bits {} --lanes {}: cycles per step", a.engine, a.word.word_bits, a.hw.lanes).to_lowercase();
        output::write_via_temp(p, |tmp| cosim::plot_steps(tmp, &r.steps, &title))?;
        lines.push(format!("wrote {}", p.display()));
    }
    lines.push(
        format!("engine {:?}, W = {}, L = {}, {} steps (trace {})", a.engine, a.word.word_bits, a.hw.lanes, r.steps.len(), trace.source.display())
            .to_lowercase(),
    );
    if a.engine != CosimEngine::Software {
        lines.push(format!("bridge: {} transfers, {} instructions of bridge code per call subtracted", r.transfers, r.bridge_overhead));
    }
    if let Some(m) = cosim::mean_14_row(&r.steps) {
        lines.push(format!(
            "per 14-row step (mean): host share {:.0}, scaling {:.0}, gate decision {:.0}, driver and other M3 work {:.0}, the firmware's instruction counting {:.0} instructions; bus {:.0} cycles in {:.0} transfers; waiting {:.0} cycles",
            m.host, m.scaling, m.gate, m.driver, m.metering, m.bus, m.transfers, m.wait
        ));
        if a.engine != CosimEngine::Software {
            lines.push(format!(
                "per 14-row step (mean): host share, scaling and driver together {:.0} instructions (the M3's share besides the gate decision and the instruction counting)",
                m.host + m.scaling + m.driver
            ));
        }
        lines.push(format!("per 14-row step (mean): {:.3} ms at 25 MHz, {:.0} steps/s", m.cycles / 25e3, 25e6 / m.cycles));
    }
    lines.push(format!(
        "health: saturations {}, gate rejections {} (groups), Cholesky failures {}, host-share range errors {}, out-of-envelope steps {}",
        r.saturations,
        r.gate.total(),
        r.cholesky_failures,
        r.host_failures,
        r.out_of_envelope
    ));
    lines.push(a.gate.summary_line(&r.gate));
    lines.push(cosim::end_to_end_line(&r.steps));
    let text: String = lines.iter().map(|l| format!("{l}\n")).collect();
    if a.out.is_some() {
        eprint!("{text}");
    } else {
        print!("{text}");
    }
    Ok(())
}
