//! `qekf cosim`: the firmware in the loop. The Cortex-M3 firmware (`firmware/`, built with
//! feature `coproc`) runs under QEMU mps2-an385 and drives the generated coprocessor through
//! `qekf-driver`; every register access is a transfer on the simulated circuit's AHB pins
//! (the Verilated top, or the RustHDL circuit), carried over the semihosting bridge
//! (`qekf_core::bridge`, `firmware/src/bridge.rs`): two host FIFOs, one request and one
//! response per transfer.
//!
//! # The cycle timeline
//!
//! One clock drives the M3 and the coprocessor (25 MHz, the paper's system clock), and the
//! M3 is taken at one cycle per instruction. The host keeps the time `t` in cycles:
//! * between two transfers the M3 executed `n` instructions (from the requests' SysTick
//!   stamps, exact under `-icount shift=7`, less the bridge's calibrated overhead): `t += n`,
//!   and a running coprocessor is clocked `n` times meanwhile (it stops being clocked once its
//!   irq rises: an idle circuit does not change);
//! * a transfer is clocked on the pins, address phase and data phase with the wait states the
//!   slave inserts (HREADYOUT low): `t +=` its clocks, counted as bus cycles B. The M3's load
//!   or store instruction itself is inside these cycles;
//! * the driver sleeps on the irq line (`Bus::wait_irq`, as `wfi` would): the circuit is
//!   clocked until irq is high, `t +=` those clocks, counted as the wait.
//!
//! So per step T = I + B + wait exactly, where I is the M3's instructions outside the bridge,
//! and the coprocessor clocks C (its CYCLES register, summed over the step's command
//! segments) overlap I wherever the firmware computes while the coprocessor runs (the
//! prediction runs while the M3 computes h, C and z - h). T is what the M3 waits for end to
//! end: the step's critical path.
//!
//! I's parts come from the firmware's own counts (`instr,` lines): the host share and the
//! scaling, and its `metering`, the instructions its counting of them adds (a measurement's
//! cost times their number: the parts' counts leave it out, the bridge's stamps cannot); the
//! gate's decision is the work between the last S read and the next transfer; the driver is
//! the rest.
//!
//! `--engine software` runs the firmware without `coproc` (the hot spots in software on the
//! M3): T = I, the firmware's own exact count of the step (`instr,` lines, the measurements'
//! own instructions left out).

use std::fs;
use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};

use anyhow::{bail, Context, Result};
use qekf_core::bridge::{self, Kind, Request, Response, Status, REQUEST_BYTES, VERSION};
use qekf_core::memmap::MemMap;
use qekf_core::program::Buf;
use qekf_core::regmap;

use crate::ekf::StateRow;
use crate::hw::rtl::AhbMaster;

/// Where the hot spots run in a cosimulation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum CosimEngine {
    /// The generated Verilog, Verilated, behind the bridge.
    Verilator,
    /// The RustHDL circuit, stepped clock by clock behind the bridge (slower; for debugging).
    Rtl,
    /// The firmware's all-software path (the hot spots on the M3, no coprocessor).
    Software,
}

/// One step's cost.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StepCost {
    pub k: i64,
    /// Measurement rows of its update (0: none).
    pub rows: u32,
    /// Cycles from the step's start to its end (the critical path).
    pub cycles: u64,
    /// M3 instructions (outside the bridge).
    pub instr: u64,
    /// Of which the host share (f, A, h, C, z - h) and the scaling, from the firmware's own
    /// counts (`instr,` lines), and the gate's decision (the M3's work between reading S back
    /// and its next transfer).
    pub host: u64,
    pub scaling: u64,
    pub gate: u64,
    /// The firmware's measuring of those parts (its `instr,` lines' `metering`: the number of
    /// measured parts times the cost of one): instructions of the cosimulation's firmware only,
    /// not of the driver. 0 for `--engine software`, whose I is the parts' own sum.
    pub metering: u64,
    /// Bus cycles of the transfers (address and data phases, wait states included).
    pub bus: u64,
    /// Cycles asleep on the irq line.
    pub wait: u64,
    /// Coprocessor clocks (CYCLES, summed over the step's command segments).
    pub coproc: u64,
    pub transfers: u64,
}

impl StepCost {
    /// The driver's own instructions: the rest of I (besides the metering).
    pub fn driver(&self) -> u64 {
        self.instr.saturating_sub(self.host + self.scaling + self.gate + self.metering)
    }
}

/// What the bridge's host does with a transfer: the simulated circuit behind its pins.
pub trait Device {
    /// One transfer: the read data (0 for a write) and the clocks it took, or the slave's
    /// ERROR response (`Ok(None)`).
    fn transfer(&mut self, write: bool, offset: u32, value: u32) -> Result<(Option<u32>, u64), String>;
    /// Idle clocks until the irq output is high, at most `max`: the clocks run and whether
    /// it is high.
    fn run_until_irq(&mut self, max: u64) -> Result<(u64, bool), String>;
}

impl Device for AhbMaster {
    fn transfer(&mut self, write: bool, offset: u32, value: u32) -> Result<(Option<u32>, u64), String> {
        let before = self.counters.clocks;
        let r = AhbMaster::transfer(self, write, offset, value);
        let clocks = self.counters.clocks - before;
        match r {
            Ok(d) => Ok((Some(d), clocks)),
            Err(crate::hw::rtl::BusFault::Error { .. }) => Ok((None, clocks)),
            Err(e) => Err(e.to_string()),
        }
    }
    fn run_until_irq(&mut self, max: u64) -> Result<(u64, bool), String> {
        self.idle_until_irq(max).map_err(|e| e.to_string())
    }
}

#[derive(Debug, Clone, Copy, Default)]
struct StepAcc {
    k: i64,
    t0: u64,
    instr: u64,
    bus: u64,
    wait: u64,
    coproc: u64,
    gate: u64,
    transfers: u64,
    /// The last request was a read of S (the gate's read-back).
    after_s: bool,
}

/// The host side of the bridge: the cycle timeline over a [`Device`].
#[derive(Debug, Default)]
pub struct Timeline {
    shift: Option<u32>,
    /// The bridge's instructions outside the stamped window, per call ([`Kind::Calibrate`]).
    pub overhead: u64,
    calibrations: u32,
    /// Cycles since the firmware said hello.
    pub t: u64,
    /// A command is running (started and its irq not seen yet).
    busy: bool,
    step: Option<StepAcc>,
    pub steps: Vec<StepCost>,
    pub transfers: u64,
    /// The firmware's verdict ([`Kind::Bye`]): `Some(true)` = ok.
    pub bye: Option<bool>,
    /// Simulator failures (each answered with [`Status::SimError`]).
    pub errors: Vec<String>,
    s_words: (u32, u32),
    /// Every request with the M3 work before it (`--bridge-log`): kind, offset, value, work.
    pub log: Option<Vec<(Kind, u32, u32, u64)>>,
}

impl Timeline {
    pub fn new() -> Timeline {
        let m = MemMap::new();
        let s0 = m.base[Buf::S as usize] as u32;
        let s1 = s0 + m.len[Buf::S as usize] as u32;
        Timeline { s_words: (regmap::MEM.word_offset(s0), regmap::MEM.word_offset(s1)), ..Timeline::default() }
    }

    /// Handles one request.
    pub fn handle(&mut self, r: &Request, dev: &mut dyn Device) -> Response {
        let ok = |data| Response { status: Status::Ok, data };
        let Some(shift) = self.shift else {
            if r.kind != Kind::Hello {
                return Response { status: Status::BadRequest, data: 0 };
            }
            self.shift = Some(r.offset);
            return ok(VERSION);
        };
        // The M3's work since the last call returned.
        let raw = bridge::instructions(r.t_in.saturating_sub(r.t_prev_out), shift);
        if r.kind == Kind::Calibrate {
            self.calibrations += 1;
            // The second of two back-to-back calls: nothing but the bridge in between.
            if self.calibrations == 2 {
                self.overhead = raw;
            }
            return ok(0);
        }
        let work = raw.saturating_sub(self.overhead);
        if let Some(l) = self.log.as_mut() {
            l.push((r.kind, r.offset, r.value, work));
        }
        if let Err(e) = self.advance(work, dev) {
            return self.sim_error(e);
        }
        let reads_s = r.kind == Kind::Read && self.is_s(r.offset);
        if let Some(s) = self.step.as_mut() {
            s.instr += work;
            if s.after_s && !reads_s {
                s.gate += work;
                s.after_s = false;
            }
        }
        match r.kind {
            Kind::Hello => Response { status: Status::BadRequest, data: 0 },
            Kind::Calibrate => unreachable!("handled above"),
            Kind::Read | Kind::Write => {
                let write = r.kind == Kind::Write;
                let (data, clocks) = match dev.transfer(write, r.offset, r.value) {
                    Ok(x) => x,
                    Err(e) => return self.sim_error(e),
                };
                self.t += clocks;
                self.transfers += 1;
                let is_s = !write && self.is_s(r.offset);
                if let Some(s) = self.step.as_mut() {
                    s.bus += clocks;
                    s.transfers += 1;
                    if is_s {
                        s.after_s = true;
                    }
                    if !write && r.offset == regmap::CYCLES.offset {
                        s.coproc += u64::from(data.unwrap_or(0));
                    }
                }
                if write && r.offset == regmap::CTRL.offset {
                    let starts = regmap::CTRL_START_PREDICT.mask()
                        | regmap::CTRL_START_UPDATE.mask()
                        | regmap::CTRL_START_STEP.mask()
                        | regmap::CTRL_RESUME.mask();
                    if r.value & starts != 0 {
                        self.busy = true;
                    }
                    if regmap::CTRL_SOFT_RESET.is_set(r.value) {
                        self.busy = false;
                    }
                }
                match data {
                    Some(d) => ok(if write { 0 } else { d }),
                    None => Response { status: Status::BusError, data: 0 },
                }
            }
            Kind::WaitIrq => match dev.run_until_irq(u64::from(r.value)) {
                Ok((n, high)) => {
                    self.t += n;
                    if let Some(s) = self.step.as_mut() {
                        s.wait += n;
                    }
                    if high {
                        self.busy = false;
                    }
                    ok(u32::from(high))
                }
                Err(e) => self.sim_error(e),
            },
            Kind::StepBegin => {
                self.step = Some(StepAcc { k: i64::from(r.value), t0: self.t, ..StepAcc::default() });
                ok(0)
            }
            Kind::StepEnd => {
                if let Some(s) = self.step.take() {
                    self.steps.push(StepCost {
                        k: s.k,
                        rows: r.offset,
                        cycles: self.t - s.t0,
                        instr: s.instr,
                        host: 0,
                        scaling: 0,
                        gate: s.gate,
                        metering: 0,
                        bus: s.bus,
                        wait: s.wait,
                        coproc: s.coproc,
                        transfers: s.transfers,
                    });
                }
                ok(0)
            }
            Kind::Bye => {
                self.bye = Some(r.value == 0);
                ok(0)
            }
        }
    }

    fn is_s(&self, offset: u32) -> bool {
        (self.s_words.0..self.s_words.1).contains(&offset)
    }

    /// `n` cycles of M3 work: a running coprocessor is clocked along (until its irq rises).
    fn advance(&mut self, n: u64, dev: &mut dyn Device) -> Result<(), String> {
        self.t += n;
        if self.busy && n > 0 {
            let (_, high) = dev.run_until_irq(n)?;
            if high {
                self.busy = false;
            }
        }
        Ok(())
    }

    fn sim_error(&mut self, e: String) -> Response {
        self.errors.push(e);
        Response { status: Status::SimError, data: 0 }
    }
}

/// What a cosimulation is asked to do.
#[derive(Debug, Clone)]
pub struct CosimConfig {
    pub engine: CosimEngine,
    pub lanes: u32,
    pub setup: PathBuf,
    pub trace: PathBuf,
    /// The firmware's plan at the run's word length (`ScalingPlan::emit_rust`).
    pub plan: crate::qmodel::ScalingPlan,
    /// Seed of the Verilated model's power-up values.
    pub verilator_seed: u32,
    /// Seconds before QEMU is stopped.
    pub timeout_s: u64,
    /// The innovation gate (the setup's thresholds) in the firmware's filter.
    pub gate: bool,
    /// Write every bridge request with the M3's work before it here (CSV).
    pub bridge_log: Option<PathBuf>,
}

/// What a cosimulation gives.
#[derive(Debug, Clone)]
pub struct CosimResult {
    /// The states, from the firmware's `state,` lines.
    pub rows: Vec<StateRow>,
    pub steps: Vec<StepCost>,
    /// The firmware's output.
    pub log: Vec<String>,
    /// Instructions of the bridge per call outside the stamps (subtracted; 0 for software).
    pub bridge_overhead: u64,
    pub transfers: u64,
    /// The firmware's counters (its `filter:` line).
    pub gate: qekf_core::gate::GateCounts,
    pub saturations: u64,
    pub cholesky_failures: u64,
    pub host_failures: u64,
    pub out_of_envelope: u64,
}

/// `key=value` fields of the firmware's `filter:` line.
fn filter_counter(log: &[String], key: &str) -> Result<u64> {
    let line = log.iter().find(|l| l.starts_with("filter: ")).context("the firmware printed no `filter:` line")?;
    let v = line
        .split_whitespace()
        .find_map(|f| f.strip_prefix(key).and_then(|r| r.strip_prefix('=')))
        .with_context(|| format!("no {key} in {line:?}"))?;
    v.parse().with_context(|| format!("{key} in {line:?}"))
}

/// The repository root (firmware/ lives there).
fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn absolute(p: &Path) -> Result<PathBuf> {
    std::path::absolute(p).with_context(|| format!("{}", p.display()))
}

/// Builds the firmware for this run (release, thumbv7m) and returns its ELF.
pub fn build_firmware(cfg: &CosimConfig, work: &Path) -> Result<PathBuf> {
    let coproc = cfg.engine != CosimEngine::Software;
    let plan_rs = work.join("plan.rs");
    fs::write(&plan_rs, cfg.plan.emit_rust()).with_context(|| format!("writing {}", plan_rs.display()))?;
    let target = root().join("target").join("cosim").join(if coproc { "coproc" } else { "software" });
    let mut cmd = Command::new("cargo");
    cmd.args(["build", "--release", "--quiet", "--locked"]);
    if coproc {
        cmd.args(["--features", "coproc"]);
    }
    let status = cmd
        .current_dir(root().join("firmware"))
        .env("CARGO_TARGET_DIR", &target)
        .env("QEKF_FIRMWARE_TRACE", absolute(&cfg.trace)?)
        .env("QEKF_FIRMWARE_SETUP", absolute(&cfg.setup)?)
        .env("QEKF_FIRMWARE_PLAN", absolute(&plan_rs)?)
        .env("QEKF_FIRMWARE_GATE", if cfg.gate { "on" } else { "off" })
        .status()
        .context("running cargo to build the firmware (is the thumbv7m-none-eabi target installed? `rustup target add thumbv7m-none-eabi`)")?;
    if !status.success() {
        bail!("building the firmware failed ({status})");
    }
    Ok(target.join("thumbv7m-none-eabi").join("release").join("qekf-firmware"))
}

fn mkfifo(p: &Path) -> Result<()> {
    let st = Command::new("mkfifo").arg(p).status().context("running mkfifo")?;
    if !st.success() {
        bail!("mkfifo {} failed", p.display());
    }
    Ok(())
}

/// Runs the firmware under QEMU with the bridge served by `dev` (`None`: software, no bridge).
pub fn run_firmware(
    elf: &Path,
    work: &Path,
    dev: Option<&mut dyn Device>,
    timeout_s: u64,
    record: bool,
    mut progress: impl FnMut(i64),
) -> Result<(Vec<String>, Option<Timeline>)> {
    let (req, rsp) = (work.join(bridge::REQUEST_FIFO), work.join(bridge::RESPONSE_FIFO));
    if dev.is_some() {
        for p in [&req, &rsp] {
            let _ = fs::remove_file(p);
            mkfifo(p)?;
        }
    }
    let mut child = Command::new("timeout")
        .arg(timeout_s.to_string())
        .args(["qemu-system-arm", "-M", "mps2-an385", "-cpu", "cortex-m3", "-nographic", "-monitor", "none", "-serial", "none"])
        .args(["-semihosting-config", "enable=on,target=native", "-icount", "shift=7", "-kernel"])
        .arg(elf)
        .current_dir(work)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .context("starting qemu-system-arm (apt-get install qemu-system-arm)")?;
    let stdout = child.stdout.take().context("QEMU's stdout")?;
    let mut stderr = child.stderr.take().context("QEMU's stderr")?;
    let log = Arc::new(Mutex::new(Vec::new()));
    let reader = {
        let log = log.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(std::io::Result::ok) {
                log.lock().map(|mut l| l.push(line)).ok();
            }
        })
    };
    let err_reader = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = stderr.read_to_string(&mut s);
        s
    });
    // When QEMU exits, unblock a FIFO open the server may still be waiting in.
    let child = Arc::new(Mutex::new(child));
    let watchdog = {
        let (child, req, rsp) = (child.clone(), req.clone(), rsp.clone());
        std::thread::spawn(move || loop {
            let done = child.lock().map(|mut c| c.try_wait().ok().flatten()).ok().flatten();
            if let Some(status) = done {
                use std::os::unix::fs::OpenOptionsExt;
                const O_NONBLOCK: i32 = 0o4000; // Linux
                let _ = fs::OpenOptions::new().write(true).custom_flags(O_NONBLOCK).open(&req);
                let _ = fs::OpenOptions::new().read(true).custom_flags(O_NONBLOCK).open(&rsp);
                return status;
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        })
    };
    let timeline = match dev {
        None => None,
        Some(dev) => Some(serve(&req, &rsp, dev, record, &mut progress)?),
    };
    let status = watchdog.join().map_err(|_| anyhow::anyhow!("the QEMU watchdog panicked"))?;
    let _ = reader.join();
    let qemu_err = err_reader.join().unwrap_or_default();
    let log = std::mem::take(&mut *log.lock().map_err(|_| anyhow::anyhow!("log lock"))?);
    if status.code() == Some(124) {
        bail!("QEMU timed out after {timeout_s} s (firmware output: {} lines; last: {:?})", log.len(), log.last());
    }
    if !status.success() {
        let errors: Vec<&String> = log.iter().filter(|l| l.starts_with("error:") || l.starts_with("result:")).collect();
        bail!(
            "the firmware failed ({status}): {errors:?}{}",
            if qemu_err.trim().is_empty() { String::new() } else { format!("; QEMU: {}", qemu_err.trim()) }
        );
    }
    Ok((log, timeline))
}

/// Serves the bridge until the firmware says bye or goes away.
fn serve(req: &Path, rsp: &Path, dev: &mut dyn Device, record: bool, progress: &mut dyn FnMut(i64)) -> Result<Timeline> {
    // The firmware opens the request FIFO first, then the response FIFO: the same order here.
    let mut rq = fs::File::open(req).with_context(|| format!("opening {}", req.display()))?;
    let mut rs = fs::OpenOptions::new().write(true).open(rsp).with_context(|| format!("opening {}", rsp.display()))?;
    let mut tl = Timeline::new();
    if record {
        tl.log = Some(Vec::new());
    }
    let mut buf = [0u8; REQUEST_BYTES];
    loop {
        match rq.read_exact(&mut buf) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => break,
            Err(e) => return Err(e).context("reading a bridge request"),
        }
        let resp = match Request::from_bytes(&buf) {
            Ok(r) => {
                let resp = tl.handle(&r, dev);
                if r.kind == Kind::StepEnd {
                    progress(i64::from(r.value));
                }
                resp
            }
            Err(_) => Response { status: Status::BadRequest, data: 0 },
        };
        if rs.write_all(&resp.to_bytes()).is_err() {
            break;
        }
        if tl.bye.is_some() {
            break;
        }
    }
    Ok(tl)
}

/// The firmware's per-step counts (`instr,k,imu_packet,marker_packet,host,scaling,hot_spots,step,metering`).
fn instr_lines(log: &[String]) -> Result<Vec<(i64, [u64; 5])>> {
    log.iter()
        .filter(|l| l.starts_with("instr,"))
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            if f.len() != 9 {
                bail!("malformed firmware line {l:?}");
            }
            let n = |i: usize| f[i].parse::<u64>().with_context(|| format!("field {i} of {l:?}"));
            Ok((f[1].parse().with_context(|| format!("k of {l:?}"))?, [n(4)?, n(5)?, n(6)?, n(7)?, n(8)?]))
        })
        .collect()
}

/// Runs one cosimulation: builds the firmware, the circuit, runs QEMU, collects states and costs.
pub fn cosim(cfg: &CosimConfig, work: &Path, progress: impl FnMut(i64)) -> Result<CosimResult> {
    let elf = build_firmware(cfg, work)?;
    let (log, timeline) = match cfg.engine {
        CosimEngine::Software => run_firmware(&elf, work, None, cfg.timeout_s, false, progress)?,
        CosimEngine::Rtl | CosimEngine::Verilator => {
            let image = crate::hw::ucode::UcodeImage::for_plan(&cfg.plan, cfg.lanes)?;
            let mut master = if cfg.engine == CosimEngine::Verilator {
                let opts = crate::hw::verilator::VerilatorOptions { seed: cfg.verilator_seed, vcd: None, vcd_clocks: None, build_dir: None };
                let top = crate::hw::verilator::VerilatorTop::new(&image, &opts).context("building the Verilated coprocessor")?;
                AhbMaster::from_pins(Box::new(top))?
            } else {
                AhbMaster::new(&image)?
            };
            run_firmware(&elf, work, Some(&mut master), cfg.timeout_s, cfg.bridge_log.is_some(), progress)?
        }
    };
    if let (Some(path), Some(Some(log))) = (&cfg.bridge_log, timeline.as_ref().map(|t| &t.log)) {
        crate::output::write_file(path, |w| {
            writeln!(w, "kind,offset,value,work_before")?;
            for (k, o, v, n) in log {
                writeln!(w, "{k:?},{o:#x},{v:#x},{n}")?;
            }
            Ok(())
        })?;
    }
    if let Some(tl) = &timeline {
        if let Some(e) = tl.errors.first() {
            bail!("the simulated coprocessor failed ({} errors), first: {e}", tl.errors.len());
        }
        if tl.bye != Some(true) {
            bail!("the firmware did not finish cleanly over the bridge (bye: {:?})", tl.bye);
        }
    }
    if log.last().map(String::as_str) != Some("result: ok") {
        let errors: Vec<&String> = log.iter().filter(|l| l.starts_with("error:")).collect();
        bail!("the firmware reported failure: {:?} {errors:?}", log.last());
    }
    let words = cfg.plan.words();
    let rows = log.iter().filter(|l| l.starts_with("state,")).map(|l| crate::m3::parse_state_line(l, &words)).collect::<Result<Vec<_>>>()?;
    let counts = instr_lines(&log)?;
    let mut steps = match &timeline {
        Some(tl) => tl.steps.clone(),
        None => counts.iter().map(|&(k, c)| StepCost { k, instr: c[3], cycles: c[3], ..StepCost::default() }).collect(),
    };
    // Rows of each step, and the host and scaling parts, from the firmware's lines.
    let state_rows: Vec<(i64, u32)> = log
        .iter()
        .filter(|l| l.starts_with("state,"))
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f.get(1).and_then(|v| v.parse().ok()).unwrap_or(-1), f.get(3).and_then(|v| v.parse().ok()).unwrap_or(0))
        })
        .collect();
    if steps.len() != counts.len() || steps.len() != state_rows.len() {
        bail!("{} step costs, {} instr lines and {} state lines: the bridge and the firmware disagree", steps.len(), counts.len(), state_rows.len());
    }
    for ((s, (k, c)), (k2, rows)) in steps.iter_mut().zip(&counts).zip(&state_rows) {
        if s.k != *k || k != k2 {
            bail!("step k = {} on the bridge, {k} in the firmware's instr line, {k2} in its state line", s.k);
        }
        s.rows = *rows;
        s.host = c[0];
        s.scaling = c[1];
        // In the bridge's I only (the software's I is the parts' sum).
        s.metering = if timeline.is_some() { c[4] } else { 0 };
    }
    let count = |k: &str| filter_counter(&log, k);
    let gate = qekf_core::gate::GateCounts { gyro: count("gate_gyro")? as u32, acc: count("gate_acc")? as u32, marker: count("gate_marker")? as u32 };
    let (saturations, cholesky_failures, host_failures, out_of_envelope) =
        (count("saturations")?, count("cholesky_failures")?, count("host_failures")?, count("out_of_envelope")?);
    Ok(CosimResult {
        rows,
        steps,
        bridge_overhead: timeline.as_ref().map_or(0, |t| t.overhead),
        transfers: timeline.as_ref().map_or(0, |t| t.transfers),
        gate,
        saturations,
        cholesky_failures,
        host_failures,
        out_of_envelope,
        log,
    })
}

/// The mean of each part over the 14-row steps ([`mean_14_row`]).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct MeanCost {
    pub cycles: f64,
    pub instr: f64,
    pub bus: f64,
    pub coproc: f64,
    pub wait: f64,
    pub host: f64,
    pub scaling: f64,
    pub gate: f64,
    pub driver: f64,
    pub metering: f64,
    pub transfers: f64,
}

/// Mean of the 14-row steps' costs (`None` if there are none).
pub fn mean_14_row(steps: &[StepCost]) -> Option<MeanCost> {
    let s: Vec<&StepCost> = steps.iter().filter(|s| s.rows == 14).collect();
    if s.is_empty() {
        return None;
    }
    let n = s.len() as f64;
    let m = |f: fn(&StepCost) -> u64| s.iter().map(|c| f(c) as f64).sum::<f64>() / n;
    Some(MeanCost {
        cycles: m(|c| c.cycles),
        instr: m(|c| c.instr),
        bus: m(|c| c.bus),
        coproc: m(|c| c.coproc),
        wait: m(|c| c.wait),
        host: m(|c| c.host),
        scaling: m(|c| c.scaling),
        gate: m(|c| c.gate),
        driver: m(StepCost::driver),
        metering: m(|c| c.metering),
        transfers: m(|c| c.transfers),
    })
}

/// The contract line: `end-to-end: mean T cycles per 14-row step at 25 MHz (M3 instructions
/// I, bus cycles B, coprocessor clocks C)`.
pub fn end_to_end_line(steps: &[StepCost]) -> String {
    match mean_14_row(steps) {
        Some(m) => format!(
            "end-to-end: mean {:.0} cycles per 14-row step at 25 MHz (M3 instructions {:.0}, bus cycles {:.0}, coprocessor clocks {:.0})",
            m.cycles, m.instr, m.bus, m.coproc
        ),
        None => "end-to-end: no 14-row step".to_string(),
    }
}

/// The per-step CSV.
pub fn write_steps_csv(w: &mut dyn Write, steps: &[StepCost]) -> std::io::Result<()> {
    writeln!(w, "k,rows,cycles,m3_instructions,host,scaling,gate,driver,bus_cycles,wait_cycles,coprocessor_clocks,transfers,metering")?;
    for s in steps {
        writeln!(
            w,
            "{},{},{},{},{},{},{},{},{},{},{},{},{}",
            s.k,
            s.rows,
            s.cycles,
            s.instr,
            s.host,
            s.scaling,
            s.gate,
            s.driver(),
            s.bus,
            s.wait,
            s.coproc,
            s.transfers,
            s.metering
        )?;
    }
    Ok(())
}

/// Where the cycles go, step by step: stacked bars of host share, scaling, gate, driver, bus
/// and wait (SVG).
pub fn plot_steps(path: &Path, steps: &[StepCost], title: &str) -> Result<()> {
    use plotters::prelude::*;
    let root = SVGBackend::new(path, (1100, 520)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e}"))?;
    let kmax = steps.iter().map(|s| s.k).max().unwrap_or(1) as f64 + 1.0;
    let kmin = steps.iter().map(|s| s.k).min().unwrap_or(0) as f64;
    let ymax = steps.iter().map(|s| s.cycles).max().unwrap_or(1) as f64 * 1.1;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(80)
        .build_cartesian_2d(kmin..kmax, 0.0..ymax)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    chart.configure_mesh().x_desc("step k").y_desc("cycles at 25 MHz").draw().map_err(|e| anyhow::anyhow!("{e}"))?;
    type Part = (&'static str, RGBColor, fn(&StepCost) -> u64);
    let parts: [Part; 7] = [
        ("host share (f, A, h, C, z - h)", RGBColor(31, 119, 180), |s| s.host),
        ("scaling", RGBColor(255, 127, 14), |s| s.scaling),
        ("gate decision", RGBColor(214, 39, 40), |s| s.gate),
        ("driver and hot spots on the M3", RGBColor(148, 103, 189), StepCost::driver),
        ("the firmware's instruction counting", RGBColor(188, 189, 34), |s| s.metering),
        ("bus transfers", RGBColor(44, 160, 44), |s| s.bus),
        ("waiting for the coprocessor", RGBColor(127, 127, 127), |s| s.wait),
    ];
    for (pi, (name, color, f)) in parts.iter().enumerate() {
        let bars: Vec<Rectangle<(f64, f64)>> = steps
            .iter()
            .map(|s| {
                let below: u64 = parts[..pi].iter().map(|p| (p.2)(s)).sum();
                let x = s.k as f64;
                Rectangle::new([(x, below as f64), (x + 0.9, (below + f(s)) as f64)], color.filled())
            })
            .collect();
        let c = *color;
        chart
            .draw_series(bars)
            .map_err(|e| anyhow::anyhow!("{e}"))?
            .label(*name)
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 10, y + 5)], c.filled()));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A device whose command takes `busy` clocks; transfers take 2 clocks (3 for reads).
    struct Fake {
        busy: u64,
        clocks: u64,
    }

    impl Device for Fake {
        fn transfer(&mut self, write: bool, offset: u32, value: u32) -> Result<(Option<u32>, u64), String> {
            let n = if write { 2 } else { 3 };
            self.run_until_irq(n).map(|_| ())?;
            if write && offset == regmap::CTRL.offset && value & regmap::CTRL_START_PREDICT.mask() != 0 {
                self.busy = 100;
            }
            Ok((Some(if offset == regmap::CYCLES.offset { 100 } else { 0 }), n))
        }
        fn run_until_irq(&mut self, max: u64) -> Result<(u64, bool), String> {
            let n = self.busy.min(max);
            self.busy -= n;
            self.clocks += n;
            Ok((n, self.busy == 0))
        }
    }

    fn req(kind: Kind, offset: u32, value: u32, t_prev_out: u64, t_in: u64) -> Request {
        // Stamps in ticks at shift 7: 3.2 ticks per instruction, given here in instructions.
        Request { kind, offset, value, t_in: t_in * 32 / 10, t_prev_out: t_prev_out * 32 / 10 }
    }

    #[test]
    fn the_timeline_overlaps_work_with_a_running_command() {
        let mut tl = Timeline::new();
        let mut dev = Fake { busy: 0, clocks: 0 };
        assert_eq!(tl.handle(&req(Kind::Hello, 7, VERSION, 0, 0), &mut dev).data, VERSION);
        tl.handle(&req(Kind::Calibrate, 0, 0, 0, 10), &mut dev);
        tl.handle(&req(Kind::Calibrate, 0, 0, 10, 15), &mut dev);
        assert_eq!(tl.overhead, 5);
        tl.handle(&req(Kind::StepBegin, 0, 1, 15, 20), &mut dev);
        // Start a command (2 bus cycles), compute 60 instructions (+5 overhead), wait for it.
        let start = regmap::CTRL_START_PREDICT.mask();
        tl.handle(&req(Kind::Write, regmap::CTRL.offset, start, 20, 25), &mut dev);
        tl.handle(&req(Kind::WaitIrq, 0, 1000, 25, 90), &mut dev);
        tl.handle(&req(Kind::Read, regmap::CYCLES.offset, 0, 90, 95), &mut dev);
        tl.handle(&req(Kind::StepEnd, 14, 1, 95, 100), &mut dev);
        let s = tl.steps[0];
        // I: 0 + 60 + 0 + 0 instructions beyond the overhead; B: 2 + 3; the command's 100
        // clocks: 60 overlapped with the work, 40 waited.
        assert_eq!((s.instr, s.bus, s.wait, s.coproc), (60, 5, 40, 100));
        assert_eq!(s.cycles, s.instr + s.bus + s.wait);
        assert_eq!(s.cycles, 105);
        assert_eq!(dev.clocks, 100, "the command ran for its 100 clocks, no more");
    }

    #[test]
    fn the_driver_is_the_rest_of_i_besides_the_metering() {
        let s = StepCost { instr: 100, host: 10, scaling: 5, gate: 20, metering: 7, ..StepCost::default() };
        assert_eq!(s.driver(), 58);
        let log = ["instr,3,786,932,8284,4224,104956,117464,1048".to_string()];
        assert_eq!(instr_lines(&log).unwrap(), vec![(3, [8284, 4224, 104956, 117464, 1048])]);
        // The firmware's lines before the metering column: refused, not misread.
        assert!(instr_lines(&["instr,3,786,932,8284,4224,104956,117464".to_string()]).is_err());
    }

    #[test]
    fn requests_before_hello_are_refused() {
        let mut tl = Timeline::new();
        let mut dev = Fake { busy: 0, clocks: 0 };
        assert_eq!(tl.handle(&req(Kind::Read, 0, 0, 0, 0), &mut dev).status, Status::BadRequest);
    }
}
