//! The `rtl` engine: the RustHDL coprocessor ([`super::coproc::CoprocTop`]) stepped clock by
//! clock, reached only through its AHB-Lite port, driven by the M3 driver (`qekf-driver`).
//!
//! [`AhbMaster`] is a single-transfer AHB-Lite master: each [`Bus`] access is an address
//! phase and a data phase, every clock of which steps the whole circuit (the core runs in the
//! same clocks: a STATUS poll is two clocks of the command). A register access or a memory
//! write takes 2 clocks, a memory read 3 (the slave's wait state). [`RtlCoprocessor`] uses
//! [`Driver`] for every access, so the engine issues exactly the firmware's register sequence,
//! and never falls back to a model.

use std::cell::RefCell;
use std::fmt;
use std::rc::Rc;
use std::time::Instant;

use qekf_core::datapath::FixedStats;
use qekf_core::memmap::Addr;
use qekf_core::program::{Buf, UpdateForm};
use qekf_core::regmap;
use qekf_driver::{Bus, Driver, Error as DriverError};

use super::ahb::{HSIZE_WORD, HTRANS_IDLE, HTRANS_NONSEQ};
use super::ahb_pins::{AhbIn, AhbOut, AhbPins};
use super::coproc::build_top;
use super::ucode::{Command, UcodeImage};
use super::HwError;
use crate::ekf::engine::EngineError;
use crate::qmodel::coproc::Coprocessor;
use crate::qmodel::ScalingPlan;

/// Clocks a data phase may last before the master gives up (the slave needs at most 2).
const MAX_DATA_PHASE: u32 = 16;

/// What an AHB transfer can end in besides OKAY.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BusFault {
    /// The slave answered ERROR.
    Error { offset: u32, write: bool },
    /// The slave held HREADYOUT low for longer than any transfer takes.
    Hung { offset: u32 },
    /// The simulation itself failed.
    Sim(HwError),
}

impl fmt::Display for BusFault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BusFault::Error { offset, write } => {
                write!(f, "AHB ERROR response to a {} at 0x{offset:04X}", if *write { "write" } else { "read" })
            }
            BusFault::Hung { offset } => {
                write!(f, "AHB transfer at 0x{offset:04X} never completed")
            }
            BusFault::Sim(e) => e.fmt(f),
        }
    }
}

impl From<HwError> for BusFault {
    fn from(e: HwError) -> Self {
        BusFault::Sim(e)
    }
}

/// Bus and simulator counters.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct BusCounters {
    /// Clocks simulated (all of them: every clock is a bus clock of the master).
    pub clocks: u64,
    /// AHB transfers.
    pub transfers: u64,
    /// Wall time spent stepping the circuit.
    pub seconds: f64,
}

impl BusCounters {
    /// Simulator speed.
    pub fn clocks_per_second(&self) -> f64 {
        if self.seconds > 0.0 {
            self.clocks as f64 / self.seconds
        } else {
            0.0
        }
    }
}

/// A single-transfer AHB-Lite master driving the top's pins.
pub struct AhbMaster {
    top: Box<dyn AhbPins>,
    pins: AhbIn,
    pub counters: BusCounters,
    /// When recording: per clock, the pins driven during it and the outputs after its edge.
    pub trace: Option<Vec<(AhbIn, AhbOut)>>,
}

impl AhbMaster {
    /// The RustHDL coprocessor for `image`, held in reset for two clocks.
    pub fn new(image: &UcodeImage) -> Result<AhbMaster, HwError> {
        AhbMaster::from_pins(build_top(image)?)
    }

    /// A master for any implementation of the top's pins (e.g. a Verilated model), held in
    /// reset for two clocks.
    pub fn from_pins(top: Box<dyn AhbPins>) -> Result<AhbMaster, HwError> {
        let mut m =
            AhbMaster { top, pins: AhbIn { hsize: HSIZE_WORD, hready: true, ..AhbIn::default() }, counters: BusCounters::default(), trace: None };
        m.reset()?;
        Ok(m)
    }

    /// HRESETn low for two clocks.
    pub fn reset(&mut self) -> Result<(), HwError> {
        let t = Instant::now();
        self.pins.hresetn = false;
        for _ in 0..2 {
            self.clock()?;
        }
        self.pins.hresetn = true;
        self.clock()?;
        self.counters.seconds += t.elapsed().as_secs_f64();
        Ok(())
    }

    fn clock(&mut self) -> Result<(), HwError> {
        self.top.drive(&self.pins);
        self.top.clock()?;
        self.counters.clocks += 1;
        if let Some(t) = self.trace.as_mut() {
            t.push((self.pins, self.top.sample()));
        }
        Ok(())
    }

    /// Runs `n` idle clocks (no transfer).
    pub fn idle(&mut self, n: u64) -> Result<(), HwError> {
        let t = Instant::now();
        self.pins.hsel = false;
        self.pins.htrans = HTRANS_IDLE;
        for _ in 0..n {
            self.clock()?;
        }
        self.counters.seconds += t.elapsed().as_secs_f64();
        Ok(())
    }

    /// Idle clocks until the slave's `irq` output is high, at most `max`: the clocks run and
    /// whether irq is high. `irq` is a register output, so it is sampled after each edge (and
    /// once before the first: a high irq runs no clock).
    pub fn idle_until_irq(&mut self, max: u64) -> Result<(u64, bool), HwError> {
        let t = Instant::now();
        self.pins.hsel = false;
        self.pins.htrans = HTRANS_IDLE;
        self.top.drive(&self.pins);
        self.top.settle()?;
        let mut n = 0;
        let mut high = self.top.sample().irq;
        while !high && n < max {
            self.clock()?;
            n += 1;
            high = self.top.sample().irq;
        }
        self.counters.seconds += t.elapsed().as_secs_f64();
        Ok((n, high))
    }

    /// One transfer: the address phase clock, then data-phase clocks until HREADYOUT.
    pub fn transfer(&mut self, write: bool, offset: u32, wdata: u32) -> Result<u32, BusFault> {
        let t = Instant::now();
        let r = self.transfer_inner(write, offset, wdata);
        self.counters.seconds += t.elapsed().as_secs_f64();
        self.counters.transfers += 1;
        r
    }

    fn transfer_inner(&mut self, write: bool, offset: u32, wdata: u32) -> Result<u32, BusFault> {
        // Address phase: the previous transfer is complete, so HREADY is high.
        self.pins.hsel = true;
        self.pins.htrans = HTRANS_NONSEQ;
        self.pins.hwrite = write;
        self.pins.hsize = HSIZE_WORD;
        self.pins.haddr = offset & (regmap::APERTURE_BYTES - 1);
        self.pins.hready = true;
        self.clock()?;
        // Data phase.
        self.pins.hsel = false;
        self.pins.htrans = HTRANS_IDLE;
        self.pins.hwdata = wdata;
        for _ in 0..MAX_DATA_PHASE {
            self.top.drive(&self.pins);
            self.top.settle()?;
            let o = self.top.sample();
            // One slave: HREADY is its HREADYOUT.
            self.pins.hready = o.hreadyout;
            self.clock()?;
            if o.hreadyout {
                return if o.hresp { Err(BusFault::Error { offset, write }) } else { Ok(o.hrdata) };
            }
        }
        Err(BusFault::Hung { offset })
    }

    /// The matrix memory as the circuit holds it (a debugging probe, not a bus access).
    pub fn probe_memory(&self) -> Option<Vec<u64>> {
        self.top.memory()
    }

    /// The RustHDL simulator's settle work so far (None for the Verilated top).
    pub fn settle_stats(&self) -> Option<crate::hw::coproc::SettleStats> {
        self.top.settle_stats()
    }

    pub fn word_bits(&self) -> u32 {
        self.top.word_bits()
    }
}

/// The settle work per clock, for the report: `, P settle passes a clock (slave S, core C,
/// memory M runs)` (what the RustHDL simulation's speed is made of, independent of the load).
fn settle_work(st: &crate::hw::coproc::SettleStats, clocks: u64) -> String {
    let per = |n: u64| n as f64 / clocks.max(1) as f64;
    format!(
        ", {:.2} settle passes a clock (slave {:.2}, core {:.2}, memory {:.2} runs)",
        per(st.passes),
        per(st.runs[0]),
        per(st.runs[1]),
        per(st.runs[2])
    )
}

/// The master shared between the driver and the engine (which reads its counters).
#[derive(Clone)]
pub struct SharedBus(pub Rc<RefCell<AhbMaster>>);

impl Bus for SharedBus {
    type Error = BusFault;
    fn read(&mut self, offset: u32) -> Result<u32, BusFault> {
        self.0.borrow_mut().transfer(false, offset, 0)
    }
    fn write(&mut self, offset: u32, value: u32) -> Result<(), BusFault> {
        self.0.borrow_mut().transfer(true, offset, value).map(|_| ())
    }
}

/// One finished (or stopped) command. A command gated at the innovation gate runs as two
/// segments (start to pause, resume to done), each with its own CYCLES and SAT_COUNT: the
/// record holds their sums, and the first segment's CYCLES in `gate_cycles`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CommandRecord {
    pub command: Command,
    /// The CYCLES register after it (the sum over its segments).
    pub cycles: u32,
    /// Bus clocks from the start write to the last status read of the command (with the
    /// host's reads and writes at the pause).
    pub bus_clocks: u64,
    /// STATUS polls (0 for a segment the driver reported saturated: it does not return them then).
    pub polls: u32,
    /// SAT_COUNT (the sum over the segments).
    pub saturations: u32,
    /// The command stopped at this Cholesky pivot.
    pub not_pd: Option<u32>,
    /// A step (`CTRL.START_STEP`): the prediction ran first, in the same command.
    pub with_predict: bool,
    /// Paused at the innovation gate (CTRL.GATE_EN): the CYCLES of the segment to the pause.
    pub gate_cycles: Option<u32>,
}

/// The RustHDL coprocessor behind the driver.
pub struct RtlCoprocessor {
    name: String,
    bus: Rc<RefCell<AhbMaster>>,
    driver: Driver<SharedBus>,
    image: UcodeImage,
    stats: FixedStats,
    /// Every command so far, in order.
    pub commands: Vec<CommandRecord>,
    /// P's word range in the matrix memory, and the reads of it so far (the engine's
    /// read-back for reports, counted apart in [`RtlCoprocessor::report`]).
    p_words: (Addr, Addr),
    p_reads: u64,
    /// A command paused at the gate: its record so far and the bus clock count at its start.
    paused: Option<(CommandRecord, u64)>,
}

impl fmt::Debug for RtlCoprocessor {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("RtlCoprocessor").field("word_bits", &self.image.word_bits).field("commands", &self.commands.len()).finish()
    }
}

fn driver_error(e: DriverError<BusFault>) -> EngineError {
    EngineError::Backend(format!("rtl coprocessor: {}", describe(&e)))
}

fn describe(e: &DriverError<BusFault>) -> String {
    match e {
        DriverError::Bus(f) => f.to_string(),
        other => format!("{other:?}"),
    }
}

impl RtlCoprocessor {
    /// The circuit for `plan` (W = `plan.word_bits`, one of
    /// [`super::coproc::COPROC_WORD_BITS`]) and `lanes` MAC lanes ([`super::coproc::COPROC_BUILDS`]),
    /// its microcode ROM encoded for the plan, brought
    /// up by the driver (ID, CONFIG, soft reset).
    pub fn new(plan: &ScalingPlan, lanes: u32) -> Result<RtlCoprocessor, HwError> {
        let image = UcodeImage::for_plan(plan, lanes)?;
        RtlCoprocessor::with_image(image)
    }

    /// The circuit for a given ROM image.
    pub fn with_image(image: UcodeImage) -> Result<RtlCoprocessor, HwError> {
        let master = AhbMaster::new(&image)?;
        RtlCoprocessor::with_master(image, master, "rtl")
    }

    /// Any implementation of the top's pins for `image` behind the same driver sequence (a
    /// Verilated top: `name` "verilator").
    pub fn with_master(image: UcodeImage, master: AhbMaster, name: &str) -> Result<RtlCoprocessor, HwError> {
        let bus = Rc::new(RefCell::new(master));
        let driver = Driver::init(SharedBus(bus.clone()), image.word_bits).map_err(|e| HwError::Driver(describe(&e)))?;
        Ok(RtlCoprocessor {
            name: name.into(),
            bus,
            driver,
            image,
            stats: FixedStats::default(),
            commands: Vec::new(),
            p_words: {
                let m = qekf_core::memmap::MemMap::new();
                let base = m.base[Buf::P as usize];
                (base, base + m.len[Buf::P as usize] as Addr)
            },
            p_reads: 0,
            paused: None,
        })
    }

    /// The ROM image the circuit runs.
    pub fn image(&self) -> &UcodeImage {
        &self.image
    }

    /// Bus and simulator counters (clocks, transfers, wall time).
    pub fn bus_counters(&self) -> BusCounters {
        self.bus.borrow().counters
    }

    /// The cycle model's count for `rec` (a command, or a step; the sum of its segments when
    /// it paused at the gate): what its CYCLES must read.
    pub fn modelled_cycles(&self, rec: &CommandRecord) -> Result<u64, HwError> {
        Ok(self.modelled_segments(rec)?.iter().sum())
    }

    /// The cycle model's count of each segment of `rec` (one, or two when it paused at the
    /// gate: `rec.gate_cycles` must equal the first).
    pub fn modelled_segments(&self, rec: &CommandRecord) -> Result<Vec<u64>, HwError> {
        let segs = super::ucode::segments_cycle_model(&self.image, rec.command, rec.with_predict, rec.gate_cycles.is_some(), rec.not_pd)?;
        Ok(segs.iter().map(|c| c.cycles).collect())
    }

    /// The last command's record.
    pub fn last_command(&self) -> Option<&CommandRecord> {
        self.commands.last()
    }

    /// Sum of CYCLES over the commands `pred` picks: `(commands, cycles)`.
    pub fn cycles_of(&self, pred: impl Fn(&CommandRecord) -> bool) -> (u64, u64) {
        self.commands.iter().filter(|r| pred(r)).fold((0, 0), |(n, c), r| (n + 1, c + r.cycles as u64))
    }

    /// A hash (FNV-1a) of every command's record (command, CYCLES, bus clocks, polls,
    /// SAT_COUNT, stop pivot), in order: equal digests mean the same cycle figures throughout.
    pub fn command_digest(&self) -> u64 {
        let text: String = self
            .commands
            .iter()
            .map(|r| format!("{:?},{},{},{},{},{:?},{:?};", r.command, r.cycles, r.bus_clocks, r.polls, r.saturations, r.not_pd, r.gate_cycles))
            .collect();
        qekf_sim::fnv1a(text.bytes())
    }

    /// One line on the commands, the bus and the simulator, for reports: the name, the cycle
    /// figures (identical between the engines: everything up to `; simulated at`) and the
    /// simulator speed.
    pub fn report(&self) -> String {
        let (ns, cs) = self.cycles_of(|r| r.with_predict);
        let (np, cp) = self.cycles_of(|r| r.command == Command::Predict);
        let (nu, cu) = self.cycles_of(|r| r.command != Command::Predict && !r.with_predict);
        let stopped = self.commands.iter().filter(|r| r.not_pd.is_some()).count();
        let gated = self.commands.iter().filter(|r| r.gate_cycles.is_some()).count();
        let polls: u64 = self.commands.iter().map(|r| r.polls as u64).sum();
        let bus = self.bus_counters();
        format!(
            "{} coprocessor: {ns} steps (prediction and update, one command), {} cycles on average; \
             {np} predictions alone, {} cycles each; {nu} updates alone, {} cycles on average; {gated} paused at the innovation gate; {stopped} stopped at a pivot; \
             {} bus clocks, {} transfers ({polls} STATUS polls, {} reads of P for the report, {} the driver's inputs, commands and results); \
             command digest {:016x}; simulated at {:.0} clocks/s{}",
            self.name,
            cs.checked_div(ns).unwrap_or(0),
            cp.checked_div(np).unwrap_or(0),
            cu.checked_div(nu).unwrap_or(0),
            bus.clocks,
            bus.transfers,
            self.p_reads,
            bus.transfers.saturating_sub(polls + self.p_reads),
            self.command_digest(),
            bus.clocks_per_second(),
            self.bus.borrow().settle_stats().map(|st| settle_work(&st, bus.clocks)).unwrap_or_default()
        )
    }

    /// The matrix memory as the circuit holds it (a probe for debugging, not through the bus).
    pub fn probe_memory(&self) -> Option<Vec<u64>> {
        self.bus.borrow().probe_memory()
    }

    /// A register read over the bus (outside the driver's sequence: used only where the
    /// driver's result drops a count, see `RtlCoprocessor::run`, and by tests, e.g. SAT_COUNT
    /// after a failing pivot, which the driver does not read).
    pub fn reg(&mut self, r: &regmap::Reg) -> Result<u32, EngineError> {
        SharedBus(self.bus.clone()).read(r.offset).map_err(|e| EngineError::Backend(format!("rtl coprocessor: {e}")))
    }

    /// A whole step as one command (`CTRL.START_STEP`): the prediction, then the update over
    /// `rows` rows; A, Q, H, R and nu must all be in memory. Recorded as the update with
    /// `with_predict`.
    pub fn step(&mut self, rows: usize, form: UpdateForm) -> Result<(), EngineError> {
        if rows != 6 && rows != qekf_core::program::N_MEAS {
            return Err(EngineError::BadRows(rows));
        }
        self.run_with(Command::Update { rows, form }, true)
    }

    fn run(&mut self, command: Command) -> Result<(), EngineError> {
        self.run_with(command, false)
    }

    fn run_with(&mut self, command: Command, with_predict: bool) -> Result<(), EngineError> {
        self.start(command, with_predict, false)
    }

    /// Starts `command` (a step with `with_predict`); with `gate` (an update) it runs to the
    /// innovation gate's pause and the record waits for [`Coprocessor::resume`].
    fn start(&mut self, command: Command, with_predict: bool, gate: bool) -> Result<(), EngineError> {
        if let Some((rec, _)) = &self.paused {
            return Err(EngineError::Backend(format!("{} coprocessor: a start while {:?} is paused at the gate", self.name, rec.command)));
        }
        let clocks0 = self.bus.borrow().counters.clocks;
        let r = match (command, with_predict, gate) {
            (Command::Predict, _, _) => self.driver.predict(),
            (Command::Update { rows, form }, false, false) => self.driver.update(rows as u32, form),
            (Command::Update { rows, form }, true, false) => self.driver.step(rows as u32, form),
            (Command::Update { rows, form }, false, true) => self.driver.update_to_gate(rows as u32, form),
            (Command::Update { rows, form }, true, true) => self.driver.step_to_gate(rows as u32, form),
        };
        let mut rec = CommandRecord { command, cycles: 0, bus_clocks: 0, polls: 0, saturations: 0, not_pd: None, with_predict, gate_cycles: None };
        let out = self.segment(&mut rec, r);
        if out.is_ok() && self.driver.paused() {
            rec.gate_cycles = Some(rec.cycles);
            self.paused = Some((rec, clocks0));
            return Ok(());
        }
        self.finish(rec, clocks0);
        out
    }

    /// Continues the command paused at the gate; its record is complete after this.
    fn resume_paused(&mut self) -> Result<(), EngineError> {
        let Some((mut rec, clocks0)) = self.paused.take() else {
            return Err(EngineError::Backend(format!("{} coprocessor: resume while not paused", self.name)));
        };
        let r = self.driver.resume();
        let out = self.segment(&mut rec, r);
        self.finish(rec, clocks0);
        out
    }

    /// Adds one segment's result (`r`, the driver's) to `rec`.
    fn segment(&mut self, rec: &mut CommandRecord, r: Result<qekf_driver::Done, DriverError<BusFault>>) -> Result<(), EngineError> {
        let (mut cycles, mut sats) = (0, 0);
        let out = match r {
            Ok(done) => {
                cycles = done.cycles;
                rec.polls += done.polls;
                Ok(())
            }
            // Saturated results are in memory, clamped: the segment completed.
            Err(DriverError::Saturated { count, cycles: c }) => {
                cycles = c;
                sats = count;
                Ok(())
            }
            // The driver reports the flag, not the counts: read them (two extra reads).
            Err(DriverError::AccumulatorOverflow) => {
                self.stats.acc_overflows += 1;
                cycles = self.reg(&regmap::CYCLES)?;
                sats = self.reg(&regmap::SAT_COUNT)?;
                Ok(())
            }
            Err(DriverError::NotPositiveDefinite { pivot }) => {
                cycles = self.reg(&regmap::CYCLES)?;
                rec.not_pd = Some(pivot);
                // The radicand (TMP) is not on the bus.
                Err(EngineError::NotPositiveDefinite { pivot: pivot as usize, value: f64::NAN })
            }
            Err(e) => Err(driver_error(e)),
        };
        rec.cycles += cycles;
        rec.saturations += sats;
        // SAT_COUNT is the total; the register map does not say which buffer saturated.
        self.stats.saturations[Buf::P as usize] += sats as u64;
        out
    }

    fn finish(&mut self, mut rec: CommandRecord, clocks0: u64) {
        rec.bus_clocks = self.bus.borrow().counters.clocks - clocks0;
        self.commands.push(rec);
    }
}

impl Coprocessor for RtlCoprocessor {
    fn name(&self) -> String {
        self.name.clone()
    }

    fn write_word(&mut self, addr: Addr, raw: i64) -> Result<(), EngineError> {
        self.driver.write_word(addr, raw).map_err(driver_error)
    }

    fn read_word(&mut self, addr: Addr) -> Result<i64, EngineError> {
        // The engine reads P back after every command for the states CSV; firmware would not.
        let p = (self.p_words.0..self.p_words.1).contains(&addr);
        let v = self.driver.read_word(addr).map_err(driver_error)?;
        self.p_reads += p as u64;
        Ok(v)
    }

    fn predict(&mut self) -> Result<(), EngineError> {
        self.run(Command::Predict)
    }

    /// One `CTRL.START_STEP` command.
    fn step(&mut self, rows: usize, form: UpdateForm) -> Result<(), EngineError> {
        RtlCoprocessor::step(self, rows, form)
    }

    fn update(&mut self, rows: usize, form: UpdateForm) -> Result<(), EngineError> {
        if rows != 6 && rows != qekf_core::program::N_MEAS {
            return Err(EngineError::BadRows(rows));
        }
        self.run(Command::Update { rows, form })
    }

    /// One `CTRL.START_UPDATE` with GATE_EN, to the pause.
    fn update_to_gate(&mut self, rows: usize, form: UpdateForm) -> Result<(), EngineError> {
        if rows != 6 && rows != qekf_core::program::N_MEAS {
            return Err(EngineError::BadRows(rows));
        }
        self.start(Command::Update { rows, form }, false, true)
    }

    /// One `CTRL.START_STEP` with GATE_EN, to the pause.
    fn step_to_gate(&mut self, rows: usize, form: UpdateForm) -> Result<(), EngineError> {
        if rows != 6 && rows != qekf_core::program::N_MEAS {
            return Err(EngineError::BadRows(rows));
        }
        self.start(Command::Update { rows, form }, true, true)
    }

    fn resume(&mut self) -> Result<(), EngineError> {
        self.resume_paused()
    }

    /// Saturations as `SAT_COUNT` reports them: the total of each command, all counted under
    /// `P` (the register map has no per-buffer counts); accumulator overflows per command.
    fn stats(&self) -> FixedStats {
        self.stats.clone()
    }
}
