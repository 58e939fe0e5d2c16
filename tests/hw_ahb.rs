//! Tests of the AHB-Lite slave (`src/hw/ahb.rs`) against the register map (`qekf_core::regmap`).
//!
//! The circuit is stepped directly (no threaded `Simulation`): each clock the bench drives the
//! inputs, lets the circuit settle with the clock low, samples the outputs (what the master and
//! the core see in that clock), then raises the clock. A small pipelined AHB-Lite master model
//! issues the transfers (overlapping address and data phases, honouring HREADY, optionally
//! cancelling after an ERROR), a one-port memory with one clock of read latency answers the
//! memory port, and a fake core answers the start strobes. Every clock the outputs are compared
//! with a pure-Rust reference model of the register file written from the regmap's
//! documentation, and the bus timing with what the AHB-Lite protocol and the module doc
//! require (zero-wait OKAY, one wait state on window reads, two-cycle ERROR).

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::process::Command;

use proptest::prelude::*;
use proptest::strategy::ValueTree;
use qekf::hw::ahb::*;
use qekf::hw::SETTLE_ITERS;
use qekf_core::regmap::{self, *};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rust_hdl::prelude::*;

// ---------------------------------------------------------------------------------------------
// Signals
// ---------------------------------------------------------------------------------------------

/// What the core drives.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
struct CoreIn {
    busy: bool,
    /// Paused at the innovation gate.
    paused: bool,
    done: bool,
    saturated: bool,
    not_pd: bool,
    acc_overflow: bool,
    pivot: u32,
    cycles: u32,
    sat_count: u32,
}

/// What the master and the interconnect drive.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct BusIn {
    hresetn: bool,
    hsel: bool,
    haddr: u32,
    htrans: u32,
    hwrite: bool,
    hsize: u32,
    hwdata: u32,
    hready: bool,
}

impl BusIn {
    const IDLE: BusIn =
        BusIn { hresetn: true, hsel: false, haddr: 0, htrans: HTRANS_IDLE, hwrite: false, hsize: HSIZE_WORD, hwdata: 0, hready: true };
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
struct Outs {
    hrdata: u32,
    hreadyout: bool,
    hresp: bool,
    mem_addr: u32,
    mem_wdata: u32,
    mem_we: bool,
    mem_re: bool,
    start_predict: bool,
    start_update: bool,
    start_step: bool,
    resume: bool,
    rows: u32,
    update_form: bool,
    gate_en: bool,
    soft_reset: bool,
    irq: bool,
}

/// One clock as the circuit saw it (for replaying in an HDL simulator).
#[derive(Clone, Copy, Debug)]
struct Clk {
    bus: BusIn,
    core: CoreIn,
    mem_rdata: u32,
    outs: Outs,
}

// ---------------------------------------------------------------------------------------------
// The circuit with its memory
// ---------------------------------------------------------------------------------------------

struct Dut<const W: usize> {
    s: Box<AhbSlave<W>>,
    mem: Vec<u32>,
    mem_rdata: u32,
    mem_words: u32,
    trace: Vec<Clk>,
}

impl<const W: usize> Dut<W> {
    fn new(build: &Build, mem: Vec<u32>) -> Self {
        let mut s = Box::new(AhbSlave::<W>::new(build).expect("build"));
        s.connect_all();
        check_all(&*s).expect("RustHDL connection check");
        Dut { s, mem, mem_rdata: 0, mem_words: build.mem_words, trace: Vec::new() }
    }

    fn drive(&mut self, b: &BusIn, c: &CoreIn) {
        let s = &mut self.s;
        s.hresetn.next = b.hresetn;
        s.hsel.next = b.hsel;
        s.haddr.next = ((b.haddr & (APERTURE_BYTES - 1)) as u64).into();
        s.htrans.next = (b.htrans as u64).into();
        s.hwrite.next = b.hwrite;
        s.hsize.next = (b.hsize as u64).into();
        s.hwdata.next = (b.hwdata as u64).into();
        s.hready.next = b.hready;
        s.mem_rdata.next = (self.mem_rdata as u64).into();
        s.busy.next = c.busy;
        s.paused.next = c.paused;
        s.done.next = c.done;
        s.err_saturated.next = c.saturated;
        s.err_not_pd.next = c.not_pd;
        s.err_acc_overflow.next = c.acc_overflow;
        s.npd_pivot.next = (c.pivot as u64).into();
        s.cycles.next = (c.cycles as u64).into();
        s.sat_count.next = (c.sat_count as u64).into();
    }

    /// Settle with the clock low: the outputs of this clock.
    fn settle(&mut self) {
        self.s.hclk.next = Clock { clk: false };
        assert!(simulate(&mut *self.s, SETTLE_ITERS), "the circuit did not settle");
    }

    fn outs(&self) -> Outs {
        let s = &self.s;
        Outs {
            hrdata: s.hrdata.val().to_u64() as u32,
            hreadyout: s.hreadyout.val(),
            hresp: s.hresp.val(),
            mem_addr: s.mem_addr.val().to_u64() as u32,
            mem_wdata: s.mem_wdata.val().to_u64() as u32,
            mem_we: s.mem_we.val(),
            mem_re: s.mem_re.val(),
            start_predict: s.start_predict.val(),
            start_update: s.start_update.val(),
            start_step: s.start_step.val(),
            resume: s.resume.val(),
            rows: s.rows.val().to_u64() as u32,
            update_form: s.update_form.val(),
            gate_en: s.gate_en.val(),
            soft_reset: s.soft_reset.val(),
            irq: s.irq.val(),
        }
    }

    /// The rising edge (the memory acts on this clock's port).
    fn edge(&mut self, b: &BusIn, c: &CoreIn) {
        let o = self.outs();
        self.trace.push(Clk { bus: *b, core: *c, mem_rdata: self.mem_rdata, outs: o });
        assert!(!(o.mem_we && o.mem_re), "memory port: read and write in one clock");
        if o.mem_we || o.mem_re {
            assert!(o.mem_addr < self.mem_words, "memory port: word {} outside the {} mapped words", o.mem_addr, self.mem_words);
        }
        if o.mem_we {
            self.mem[o.mem_addr as usize] = o.mem_wdata;
        }
        if o.mem_re {
            self.mem_rdata = self.mem[o.mem_addr as usize];
        }
        self.s.hclk.next = Clock { clk: true };
        assert!(simulate(&mut *self.s, SETTLE_ITERS), "the circuit did not settle");
    }
}

// ---------------------------------------------------------------------------------------------
// The reference model of the register file (from the regmap's "Behaviour")
// ---------------------------------------------------------------------------------------------

/// What happens on the bus at a rising edge, as the master sees it.
#[derive(Clone, Copy, Debug, Default)]
struct Events {
    /// An address phase with an ERROR response was taken.
    bad_address: bool,
    /// A register write completes: (offset, HWDATA).
    reg_write: Option<(u32, u32)>,
    /// A window write completes: (word, HWDATA).
    mem_write: Option<(u32, u32)>,
    /// The first clock of a window read: word.
    mem_read: Option<u32>,
}

#[derive(Clone, Debug)]
struct Model {
    build: Build,
    ctrl: u32,
    scratch: u32,
    done: bool,
    pending: bool,
    error: u32,
    pivot: u32,
    cycles: u32,
    sat_count: u32,
    start_predict: bool,
    start_update: bool,
    start_step: bool,
    resume: bool,
    soft_reset: bool,
    mem: Vec<u32>,
}

impl Model {
    fn new(build: &Build, mem: Vec<u32>) -> Model {
        let mut m = Model {
            build: *build,
            ctrl: 0,
            scratch: 0,
            done: false,
            pending: false,
            error: 0,
            pivot: 0,
            cycles: 0,
            sat_count: 0,
            start_predict: false,
            start_update: false,
            start_step: false,
            resume: false,
            soft_reset: false,
            mem,
        };
        m.reset_registers();
        m
    }

    fn reset_registers(&mut self) {
        let b = self.build;
        self.ctrl = CTRL.reset_value(&b);
        self.scratch = SCRATCH.reset_value(&b);
        self.done = STATUS_DONE.is_set(STATUS.reset_value(&b));
        self.pending = false;
        self.error = ERROR.reset_value(&b) & !ERROR_NPD_PIVOT.mask();
        self.pivot = ERROR_NPD_PIVOT.get(ERROR.reset_value(&b));
        self.cycles = CYCLES.reset_value(&b);
        self.sat_count = SAT_COUNT.reset_value(&b);
        self.start_predict = false;
        self.start_update = false;
        self.start_step = false;
        self.resume = false;
    }

    fn busy(&self, core: &CoreIn) -> bool {
        core.busy || self.pending
    }

    fn irq(&self) -> bool {
        self.done && CTRL_IRQ_EN.is_set(self.ctrl)
    }

    /// A register read in this clock.
    fn read(&self, offset: u32, core: &CoreIn) -> u32 {
        let b = &self.build;
        match offset {
            o if o == ID.offset => ID.reset_value(b),
            o if o == CONFIG.offset => b.config_word(),
            o if o == CTRL.offset => self.ctrl & CTRL.read_mask(),
            o if o == STATUS.offset => {
                let w = STATUS_BUSY.set(0, self.busy(core) as u32);
                let w = STATUS_DONE.set(w, self.done as u32);
                let w = STATUS_PAUSED.set(w, core.paused as u32);
                STATUS_IRQ.set(w, self.irq() as u32)
            }
            o if o == ERROR.offset => self.error | ERROR_NPD_PIVOT.val(self.pivot),
            o if o == CYCLES.offset => self.cycles,
            o if o == SAT_COUNT.offset => self.sat_count,
            o if o == SCRATCH.offset => self.scratch,
            o => panic!("model: no register at {o:#x}"),
        }
    }

    fn outs(&self) -> (bool, bool, bool, bool, bool, u32, bool, bool, bool) {
        (
            self.start_predict,
            self.start_update,
            self.start_step,
            self.resume,
            self.soft_reset,
            CTRL_ROWS.get(self.ctrl),
            CTRL_UPDATE_FORM.is_set(self.ctrl),
            CTRL_GATE_EN.is_set(self.ctrl),
            self.irq(),
        )
    }

    /// The rising edge; returns what a window read issued in this clock reads.
    fn edge(&mut self, core: &CoreIn, ev: &Events) -> Option<u32> {
        let busy = self.busy(core);
        let mut misuse = ev.bad_address;
        let mut read = None;
        if let Some((word, data)) = ev.mem_write {
            if busy {
                misuse = true;
            } else {
                self.mem[word as usize] = self.build.word_from_bus(data);
            }
        }
        if let Some(word) = ev.mem_read {
            if busy {
                misuse = true;
                read = Some(0);
            } else {
                read = Some(self.build.bus_from_word(self.mem[word as usize]));
            }
        }
        let (mut soft, mut start, mut sp, mut su, mut ss, mut clr_done, mut clear) = (false, false, false, false, false, false, 0);
        let mut resume = false;
        // BUSY or PAUSED: the configuration belongs to the command. A soft reset on its way to
        // the core (the strobe of the last clock) has ended the pause already.
        let paused = core.paused && !self.soft_reset;
        let locked = busy || paused;
        if let Some((offset, w)) = ev.reg_write {
            if offset == CTRL.offset {
                if CTRL_SOFT_RESET.is_set(w) {
                    soft = true;
                } else if !CTRL_ROWS.allows(CTRL_ROWS.get(w)) {
                    misuse = true;
                } else {
                    let (p, u, s) = (CTRL_START_PREDICT.is_set(w), CTRL_START_UPDATE.is_set(w), CTRL_START_STEP.is_set(w));
                    let starts = p as u32 + u as u32 + s as u32;
                    let rs = CTRL_RESUME.is_set(w);
                    let multi = starts > 1 || (rs && starts > 0);
                    let held = CTRL_ROWS.mask() | CTRL_UPDATE_FORM.mask() | CTRL_GATE_EN.mask();
                    let changed = (w & held) != (self.ctrl & held);
                    // RESUME only while PAUSED and not BUSY.
                    let resume_bad = rs && !(paused && !busy);
                    if multi || resume_bad {
                        misuse = true;
                    }
                    if locked {
                        if starts > 0 || changed {
                            misuse = true;
                        }
                        resume = rs && !resume_bad && !multi && !changed;
                        self.ctrl = CTRL_IRQ_EN.set(self.ctrl, CTRL_IRQ_EN.get(w));
                    } else {
                        self.ctrl = w & CTRL.access_mask(Access::Rw);
                        if starts == 1 && !multi {
                            (start, sp, su, ss) = (true, p, u, s);
                        }
                    }
                }
            } else if offset == STATUS.offset {
                clr_done = STATUS_DONE.is_set(w);
            } else if offset == ERROR.offset {
                clear = w & ERROR.access_mask(Access::W1c);
            } else if offset == SCRATCH.offset {
                self.scratch = w;
            }
        }
        self.done = core.done || (self.done && !(clr_done || start || resume));
        self.pending = start || resume || (self.pending && !(core.busy || core.done));
        let npd_held = ERROR_NOT_PD.is_set(self.error);
        let npd_clearing = ERROR_NOT_PD.is_set(clear);
        let mut set = 0;
        for (on, f) in
            [(core.saturated, ERROR_SATURATED), (core.not_pd, ERROR_NOT_PD), (core.acc_overflow, ERROR_ACC_OVERFLOW), (misuse, ERROR_BUS_MISUSE)]
        {
            if on {
                set |= f.mask();
            }
        }
        self.error = (self.error & !clear) | set;
        if core.not_pd && (!npd_held || npd_clearing) {
            self.pivot = core.pivot;
        } else if npd_clearing {
            self.pivot = 0;
        }
        if core.done {
            self.cycles = core.cycles;
            self.sat_count = core.sat_count;
        }
        self.start_predict = sp;
        self.start_update = su;
        self.start_step = ss;
        self.resume = resume;
        self.soft_reset = soft;
        if soft {
            self.reset_registers();
        }
        read
    }
}

// ---------------------------------------------------------------------------------------------
// The core
// ---------------------------------------------------------------------------------------------

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum CoreMode {
    /// Answers start strobes: busy for a few clocks, then a done pulse (with the last busy
    /// clock or after it), sometimes with errors.
    Fake,
    /// Random inputs every clock (the circuit's behaviour is defined for any input).
    Random,
    /// The test sets the inputs.
    Manual,
}

struct Core {
    mode: CoreMode,
    rng: StdRng,
    /// Busy clocks left; 0 = idle.
    left: u32,
    started: u32,
    done_after: bool,
    done_next: bool,
    /// The gate: the running command pauses at its end (`gate_next`), or is paused.
    gate_next: bool,
    paused: bool,
    manual: CoreIn,
}

impl Core {
    fn new(mode: CoreMode, seed: u64) -> Core {
        Core {
            mode,
            rng: StdRng::seed_from_u64(seed),
            left: 0,
            started: 0,
            done_after: false,
            done_next: false,
            gate_next: false,
            paused: false,
            manual: CoreIn::default(),
        }
    }

    fn errors(&mut self, c: &mut CoreIn) {
        c.saturated = self.rng.gen_bool(0.2);
        c.not_pd = self.rng.gen_bool(0.2);
        c.acc_overflow = self.rng.gen_bool(0.1);
        c.pivot = self.rng.gen_range(0..1 << regmap::PIVOT_BITS);
        c.cycles = self.rng.gen();
        c.sat_count = self.rng.gen();
    }

    fn inputs(&mut self) -> CoreIn {
        let mut c = CoreIn::default();
        match self.mode {
            CoreMode::Manual => return self.manual,
            CoreMode::Random => {
                c.busy = self.rng.gen_bool(0.3);
                c.paused = self.rng.gen_bool(0.2);
                c.done = self.rng.gen_bool(0.15);
                self.errors(&mut c);
                c.saturated &= self.rng.gen_bool(0.5);
                c.not_pd &= self.rng.gen_bool(0.5);
            }
            CoreMode::Fake => {
                c.busy = self.left > 0;
                c.paused = self.paused;
                let done = self.done_next || (self.left == 1 && !self.done_after);
                if done {
                    self.errors(&mut c);
                    c.done = true;
                }
                c.cycles = if done { self.started } else { self.rng.gen() };
            }
        }
        c
    }

    fn edge(&mut self, o: &Outs) {
        match self.mode {
            CoreMode::Fake => {
                self.done_next = self.left == 1 && self.done_after;
                let pause_now = self.gate_next && (self.done_next || (self.left == 1 && !self.done_after));
                if self.left > 0 {
                    self.left -= 1;
                }
                if pause_now {
                    // The gated update's first segment ended: paused until a resume.
                    self.paused = true;
                    self.gate_next = false;
                }
                if o.soft_reset {
                    self.left = 0;
                    self.done_next = false;
                    self.paused = false;
                    self.gate_next = false;
                } else if o.start_predict || o.start_update || o.start_step || o.resume {
                    assert!(self.left == 0 && !self.done_next && !pause_now, "the slave started the core while it was busy");
                    assert!(o.resume == self.paused, "a start while paused, or a resume while not");
                    self.paused = false;
                    self.gate_next = o.gate_en && (o.start_update || o.start_step);
                    self.left = self.rng.gen_range(1..20);
                    self.started = self.left;
                    self.done_after = self.rng.gen_bool(0.5);
                }
            }
            CoreMode::Manual => self.manual.done = false,
            CoreMode::Random => {}
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The master and the bench
// ---------------------------------------------------------------------------------------------

/// One AHB transfer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Xfer {
    /// To this slave (HSEL), else to another slave with `other_waits` wait states.
    ours: bool,
    addr: u32,
    write: bool,
    size: u32,
    data: u32,
    seq: bool,
    other_waits: u32,
}

impl Xfer {
    fn write(addr: u32, data: u32) -> Xfer {
        Xfer { ours: true, addr, write: true, size: HSIZE_WORD, data, seq: false, other_waits: 0 }
    }
    fn read(addr: u32) -> Xfer {
        Xfer { ours: true, addr, write: false, size: HSIZE_WORD, data: 0, seq: false, other_waits: 0 }
    }
}

/// What the master puts in an address phase.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Slot {
    Xfer(Xfer),
    /// HTRANS = IDLE (HSEL and the other signals random).
    Idle,
    /// HTRANS = BUSY to this slave.
    Busy,
}

/// How the slave must answer a transfer (from the regmap, not from the RTL).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Class {
    RegRead(u32),
    RegWrite(u32),
    MemRead(u32),
    MemWrite(u32),
    Error,
    Other,
}

fn classify(x: &Xfer, build: &Build) -> Class {
    if !x.ours {
        return Class::Other;
    }
    let off = x.addr & (APERTURE_BYTES - 1);
    if x.size != HSIZE_WORD || !off.is_multiple_of(4) {
        return Class::Error;
    }
    if register_at(off).is_some() {
        return if x.write { Class::RegWrite(off) } else { Class::RegRead(off) };
    }
    if build.in_window(off) {
        let word = (off - MEM.offset) / 4;
        return if x.write { Class::MemWrite(word) } else { Class::MemRead(word) };
    }
    Class::Error
}

/// A completed transfer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Done {
    xfer: Xfer,
    rdata: u32,
    error: bool,
    /// Wait states (clocks with HREADY low).
    waits: u32,
}

struct DataPhase {
    xfer: Xfer,
    class: Class,
    clocks: u32,
    other_left: u32,
    read: Option<u32>,
}

struct Bench<const W: usize> {
    build: Build,
    dut: Dut<W>,
    model: Model,
    core: Core,
    rng: StdRng,
    dphase: Option<DataPhase>,
    done: Vec<Done>,
    /// Cancel the next transfer after an ERROR (insert IDLE) with this probability.
    cancel_after_error: f64,
    clock: u64,
}

impl<const W: usize> Bench<W> {
    fn new(build: Build, mode: CoreMode, seed: u64) -> Self {
        let mut rng = StdRng::seed_from_u64(seed);
        let wmask = build.word_from_bus(u32::MAX);
        let mem: Vec<u32> = (0..build.mem_words).map(|_| rng.gen::<u32>() & wmask).collect();
        let mut b = Bench {
            build,
            dut: Dut::new(&build, mem.clone()),
            model: Model::new(&build, mem),
            core: Core::new(mode, seed ^ 0x5eed),
            rng,
            dphase: None,
            done: Vec::new(),
            cancel_after_error: 0.0,
            clock: 0,
        };
        b.reset();
        b
    }

    fn with_w(word_bits: u32) -> Build {
        Build::new(word_bits, 4)
    }

    /// Two clocks of HRESETn low.
    fn reset(&mut self) {
        for _ in 0..2 {
            let bus = BusIn { hresetn: false, ..BusIn::IDLE };
            let core = CoreIn::default();
            self.dut.drive(&bus, &core);
            self.dut.settle();
            self.dut.edge(&bus, &core);
        }
        let mem = self.model.mem.clone();
        self.model = Model::new(&self.build, mem);
        self.dphase = None;
        self.core.left = 0;
        self.core.done_next = false;
        self.core.paused = false;
        self.core.gate_next = false;
    }

    /// One clock with `slot` in the address phase; returns whether the slot was taken.
    fn clock(&mut self, slot: Slot) -> bool {
        let core = self.core.inputs();
        let garbage: u32 = self.rng.gen();
        let mut bus = match slot {
            Slot::Xfer(x) => BusIn {
                hresetn: true,
                hsel: x.ours,
                haddr: x.addr,
                htrans: if x.seq { HTRANS_SEQ } else { HTRANS_NONSEQ },
                hwrite: x.write,
                hsize: x.size,
                hwdata: garbage,
                hready: true,
            },
            Slot::Idle | Slot::Busy => BusIn {
                hresetn: true,
                hsel: slot == Slot::Busy || self.rng.gen_bool(0.5),
                haddr: if self.rng.gen_bool(0.5) { CTRL.offset } else { self.rng.gen() },
                htrans: if slot == Slot::Busy { HTRANS_BUSY } else { HTRANS_IDLE },
                hwrite: self.rng.gen(),
                hsize: self.rng.gen_range(0..8),
                hwdata: garbage,
                hready: true,
            },
        };
        if let Some(d) = &self.dphase {
            if d.xfer.write {
                bus.hwdata = d.xfer.data;
            }
        }
        // HREADY: the data-phase slave's HREADYOUT (ours depends on registers only).
        self.dut.drive(&bus, &core);
        self.dut.settle();
        bus.hready = match &self.dphase {
            Some(d) if d.xfer.ours => self.dut.outs().hreadyout,
            Some(d) => d.other_left == 0,
            None => true,
        };
        self.dut.drive(&bus, &core);
        self.dut.settle();
        let o = self.dut.outs();
        let busy = self.model.busy(&core);
        let ctx = format!("clock {}: bus {bus:x?} core {core:x?} outs {o:x?}", self.clock);

        // The data phase as the protocol and the model require it.
        let mut ev = Events::default();
        let (mut we, mut re) = (None, None);
        match &self.dphase {
            Some(d) if d.xfer.ours => {
                let first = d.clocks == 0;
                let (ready, resp, rdata) = match d.class {
                    Class::RegRead(off) => (true, false, Some(self.model.read(off, &core))),
                    Class::RegWrite(off) => {
                        ev.reg_write = Some((off, bus.hwdata));
                        (true, false, None)
                    }
                    Class::MemWrite(word) => {
                        ev.mem_write = Some((word, bus.hwdata));
                        if !busy {
                            we = Some((word, self.build.word_from_bus(bus.hwdata)));
                        }
                        (true, false, None)
                    }
                    Class::MemRead(word) if first => {
                        ev.mem_read = Some(word);
                        if !busy {
                            re = Some(word);
                        }
                        (false, false, None)
                    }
                    Class::MemRead(_) => (true, false, d.read),
                    Class::Error => (!first, true, None),
                    Class::Other => unreachable!(),
                };
                assert_eq!((o.hreadyout, o.hresp), (ready, resp), "HREADYOUT/HRESP for {:?} clock {}; {ctx}", d.class, d.clocks);
                assert_eq!(o.hrdata, rdata.unwrap_or(0), "HRDATA for {:?}; {ctx}", d.class);
            }
            _ => {
                assert!(o.hreadyout && !o.hresp && o.hrdata == 0, "no data phase: zero-wait OKAY expected; {ctx}");
            }
        }
        assert_eq!(o.mem_we, we.is_some(), "mem_we; {ctx}");
        assert_eq!(o.mem_re, re.is_some(), "mem_re; {ctx}");
        if let Some((word, data)) = we {
            assert_eq!((o.mem_addr, o.mem_wdata), (word, data), "memory write port; {ctx}");
        }
        if let Some(word) = re {
            assert_eq!(o.mem_addr, word, "memory read port; {ctx}");
        }
        let (sp, su, ss, rs, sr, rows, form, gate, irq) = self.model.outs();
        assert_eq!(
            (o.start_predict, o.start_update, o.start_step, o.resume, o.soft_reset, o.rows, o.update_form, o.gate_en, o.irq),
            (sp, su, ss, rs, sr, rows, form, gate, irq),
            "core control outputs (start_predict, start_update, start_step, resume, soft_reset, rows, update_form, gate_en, irq); {ctx}"
        );

        // The address phase.
        let taken = bus.hready;
        let next = match slot {
            Slot::Xfer(x) if bus.hready => {
                let class = classify(&x, &self.build);
                ev.bad_address = class == Class::Error;
                Some(DataPhase { xfer: x, class, clocks: 0, other_left: x.other_waits, read: None })
            }
            _ => None,
        };
        let read = self.model.edge(&core, &ev);
        self.dut.edge(&bus, &core);
        self.core.edge(&o);
        self.clock += 1;

        if bus.hready {
            if let Some(d) = self.dphase.take() {
                if d.xfer.ours {
                    self.done.push(Done { xfer: d.xfer, rdata: o.hrdata, error: o.hresp, waits: d.clocks });
                }
            }
            self.dphase = next;
        } else if let Some(d) = self.dphase.as_mut() {
            d.clocks += 1;
            if ev.mem_read.is_some() {
                d.read = read;
            }
            if !d.xfer.ours {
                d.other_left -= 1;
            }
        }
        taken
    }

    /// Run the slots through the pipeline until the last data phase completes; returns the
    /// completed transfers to this slave.
    fn run(&mut self, slots: &[Slot]) -> Vec<Done> {
        let start = self.done.len();
        let mut queue: VecDeque<Slot> = slots.iter().copied().collect();
        while !queue.is_empty() || self.dphase.is_some() {
            let first_error = matches!(&self.dphase, Some(d) if d.class == Class::Error && d.clocks == 0);
            if first_error && !queue.is_empty() && self.rng.gen_bool(self.cancel_after_error) {
                // AHB-Lite: during an ERROR response the master may cancel the next transfer
                // (drive IDLE); it retries it afterwards.
                queue.push_front(Slot::Idle);
            }
            let slot = queue.front().copied().unwrap_or(Slot::Idle);
            if self.clock(slot) && !queue.is_empty() {
                queue.pop_front();
            }
        }
        self.done[start..].to_vec()
    }

    fn idle(&mut self, n: usize) {
        for _ in 0..n {
            self.clock(Slot::Idle);
        }
    }

    fn one(&mut self, x: Xfer) -> Done {
        let d = self.run(&[Slot::Xfer(x)]);
        assert_eq!(d.len(), 1);
        d[0]
    }

    fn write(&mut self, addr: u32, data: u32) -> Done {
        let d = self.one(Xfer::write(addr, data));
        assert!(!d.error, "write {addr:#x}: ERROR");
        d
    }

    fn read(&mut self, addr: u32) -> u32 {
        let d = self.one(Xfer::read(addr));
        assert!(!d.error, "read {addr:#x}: ERROR");
        d.rdata
    }

    fn check_memory(&self) {
        assert_eq!(self.dut.mem, self.model.mem, "memory contents");
    }
}

type Bench24 = Bench<24>;

fn bench24(mode: CoreMode) -> Bench24 {
    Bench::new(Bench24::with_w(24), mode, 1)
}

fn word(i: u32) -> u32 {
    MEM.word_offset(i)
}

// ---------------------------------------------------------------------------------------------
// Directed tests
// ---------------------------------------------------------------------------------------------

fn reset_values_at<const W: usize>(build: Build) {
    let mut b = Bench::<W>::new(build, CoreMode::Manual, 7);
    for r in REGISTERS {
        assert_eq!(b.read(r.offset), r.reset_value(&build), "{} after reset (W = {W})", r.name);
    }
    assert_eq!(b.read(CONFIG.offset), build.config_word());
    assert_eq!(CONFIG_WORD_BITS.get(b.read(CONFIG.offset)), W as u32);
}

#[test]
fn reset_values_match_regmap() {
    reset_values_at::<24>(Build::new(24, 4));
    reset_values_at::<8>(Build { lanes: 1, mem_words: 16, ..Build::new(8, 1) });
    reset_values_at::<32>(Build { lanes: 255, n_state: 200, n_meas: 100, ..Build::new(32, 255) });
}

#[test]
fn power_up_values_are_reset_values() {
    // Without any HRESETn pulse (the Verilog `initial` values; the RustHDL start state).
    let build = Build::new(24, 4);
    let mut dut = Dut::<24>::new(&build, vec![0; build.mem_words as usize]);
    let core = CoreIn::default();
    for r in REGISTERS {
        let addr = BusIn { hsel: true, haddr: r.offset, htrans: HTRANS_NONSEQ, ..BusIn::IDLE };
        dut.drive(&addr, &core);
        dut.settle();
        dut.edge(&addr, &core);
        dut.drive(&BusIn::IDLE, &core);
        dut.settle();
        assert_eq!(dut.outs().hrdata, r.reset_value(&build), "{} at power-up", r.name);
        assert_eq!(dut.outs().rows, CTRL_ROWS.get(CTRL.reset_value(&build)));
        dut.edge(&BusIn::IDLE, &core);
    }
}

#[test]
fn scratch_write_read() {
    let mut b = bench24(CoreMode::Manual);
    for v in [0xDEAD_BEEF, 0, u32::MAX, 0x8000_0001, 0x1234_5678] {
        b.write(SCRATCH.offset, v);
        assert_eq!(b.read(SCRATCH.offset), v);
    }
    // Writes to RO registers are ignored (OKAY).
    b.write(ID.offset, 0);
    b.write(CONFIG.offset, 0);
    b.write(CYCLES.offset, 5);
    assert_eq!(b.read(ID.offset), ID_VALUE);
    assert_eq!(b.read(CYCLES.offset), 0);
    assert_eq!(b.read(SCRATCH.offset), 0x1234_5678);
    assert_eq!(b.read(ERROR.offset), 0, "writes to RO registers are not misuse");
}

#[test]
fn error_flags_are_sticky_and_w1c() {
    let mut b = bench24(CoreMode::Manual);
    b.core.manual = CoreIn { saturated: true, acc_overflow: true, ..Default::default() };
    b.idle(1);
    b.core.manual = CoreIn::default();
    b.idle(3);
    let sticky = ERROR_SATURATED.mask() | ERROR_ACC_OVERFLOW.mask();
    assert_eq!(b.read(ERROR.offset), sticky, "flags stay after the event");
    // Writing 0 leaves them, writing 1 to one clears only that one.
    b.write(ERROR.offset, 0);
    assert_eq!(b.read(ERROR.offset), sticky);
    b.write(ERROR.offset, ERROR_SATURATED.mask());
    assert_eq!(b.read(ERROR.offset), ERROR_ACC_OVERFLOW.mask());
    b.write(ERROR.offset, u32::MAX);
    assert_eq!(b.read(ERROR.offset), 0);

    // NOT_PD keeps the first pivot until cleared; the pivot reads 0 with NOT_PD clear.
    b.core.manual = CoreIn { not_pd: true, pivot: 9, ..Default::default() };
    b.idle(1);
    b.core.manual = CoreIn { not_pd: true, pivot: 3, ..Default::default() };
    b.idle(1);
    b.core.manual = CoreIn::default();
    let e = b.read(ERROR.offset);
    assert!(ERROR_NOT_PD.is_set(e));
    assert_eq!(ERROR_NPD_PIVOT.get(e), 9, "the first pivot is kept");
    b.write(ERROR.offset, ERROR_NPD_PIVOT.mask());
    assert_eq!(ERROR_NPD_PIVOT.get(b.read(ERROR.offset)), 9, "the pivot is RO: writing it does nothing");
    b.write(ERROR.offset, ERROR_NOT_PD.mask());
    assert_eq!(b.read(ERROR.offset), 0, "clearing NOT_PD clears the pivot");

    // A set in the same clock as the clear wins.
    b.core.manual = CoreIn { saturated: true, ..Default::default() };
    b.idle(1);
    let x = Xfer::write(ERROR.offset, ERROR_SATURATED.mask());
    b.run(&[Slot::Xfer(x)]); // the data phase clock has saturated high (sticky manual input)
    b.core.manual = CoreIn::default();
    assert!(ERROR_SATURATED.is_set(b.read(ERROR.offset)), "set wins over clear");
}

#[test]
fn strobes_self_clear_and_done_irq() {
    let mut b = bench24(CoreMode::Manual);
    let cfg = ctrl_word(ROWS_IMU, qekf_core::program::UpdateForm::Published, true);
    b.write(CTRL.offset, cfg | CTRL_START_UPDATE.mask());
    b.idle(2);
    // The strobe is high in exactly one clock (the one after the write's data phase), with the
    // new configuration.
    let trace = &b.dut.trace;
    let highs: Vec<_> = trace.iter().filter(|c| c.outs.start_update).collect();
    assert_eq!(highs.len(), 1, "start_update must be a one-clock strobe");
    assert_eq!((highs[0].outs.rows, highs[0].outs.update_form), (ROWS_IMU, true));
    assert!(!trace.iter().any(|c| c.outs.start_predict || c.outs.soft_reset));
    assert_eq!(b.read(CTRL.offset), cfg, "strobe bits read 0, configuration reads back");
    // Started, not yet seen by the core: BUSY.
    assert!(STATUS_BUSY.is_set(b.read(STATUS.offset)));
    b.core.manual = CoreIn { busy: true, ..Default::default() };
    b.idle(3);
    assert_eq!(b.read(STATUS.offset), STATUS_BUSY.mask());
    b.core.manual = CoreIn { busy: false, done: true, cycles: 1234, sat_count: 5, ..Default::default() };
    b.idle(1);
    let s = b.read(STATUS.offset);
    assert_eq!(s, STATUS_DONE.mask() | STATUS_IRQ.mask(), "DONE sticky, IRQ = DONE & IRQ_EN");
    assert!(b.dut.outs().irq);
    assert_eq!((b.read(CYCLES.offset), b.read(SAT_COUNT.offset)), (1234, 5), "latched at done");
    // IRQ_EN off: the line drops, DONE stays.
    b.write(CTRL.offset, ctrl_word(ROWS_IMU, qekf_core::program::UpdateForm::Published, false));
    assert_eq!(b.read(STATUS.offset), STATUS_DONE.mask());
    assert!(!b.dut.outs().irq);
    b.write(CTRL.offset, cfg);
    assert!(b.dut.outs().irq);
    // W1C acknowledges.
    b.write(STATUS.offset, STATUS_BUSY.mask() | STATUS_IRQ.mask());
    assert_eq!(b.read(STATUS.offset), STATUS_DONE.mask() | STATUS_IRQ.mask(), "writing RO bits does nothing");
    b.write(STATUS.offset, STATUS_DONE.mask());
    assert_eq!(b.read(STATUS.offset), 0);
    assert!(!b.dut.outs().irq);
    // The next start clears DONE too.
    b.core.manual = CoreIn { done: true, ..Default::default() };
    b.idle(1);
    assert!(STATUS_DONE.is_set(b.read(STATUS.offset)));
    b.write(CTRL.offset, cfg | CTRL_START_PREDICT.mask());
    assert_eq!(b.read(STATUS.offset), STATUS_BUSY.mask(), "a start clears DONE");
    assert_eq!(b.dut.trace.iter().filter(|c| c.outs.start_predict).count(), 1);
}

#[test]
fn soft_reset_restores_reset_values() {
    let mut b = bench24(CoreMode::Manual);
    b.write(SCRATCH.offset, 77);
    b.write(CTRL.offset, ctrl_word(ROWS_IMU, qekf_core::program::UpdateForm::Published, true));
    b.core.manual = CoreIn { done: true, saturated: true, cycles: 9, ..Default::default() };
    b.idle(1);
    b.core.manual = CoreIn::default();
    b.write(CTRL.offset, CTRL_SOFT_RESET.mask() | CTRL_START_PREDICT.mask()); // ROWS = 0: still a reset
    b.idle(2);
    assert_eq!(b.dut.trace.iter().filter(|c| c.outs.soft_reset).count(), 1, "one-clock soft_reset strobe");
    assert!(!b.dut.trace.iter().any(|c| c.outs.start_predict), "the rest of the write is ignored");
    for r in REGISTERS {
        assert_eq!(b.read(r.offset), r.reset_value(&b.build), "{} after SOFT_RESET", r.name);
    }
}

#[test]
fn window_read_has_one_wait_state_and_write_none() {
    let mut b = bench24(CoreMode::Manual);
    let w = b.write(word(5), 0x00AB_CDEF);
    assert_eq!(w.waits, 0);
    let r = b.one(Xfer::read(word(5)));
    assert_eq!((r.waits, r.error), (1, false), "window reads take exactly one wait state");
    assert_eq!(r.rdata, 0xFFAB_CDEF, "sign-extended");
    let reg = b.one(Xfer::read(SCRATCH.offset));
    assert_eq!(reg.waits, 0, "register reads take none");
    // The wait-state clock drives mem_re with the word index; the data clock does not.
    let t = &b.dut.trace;
    assert_eq!(t.iter().filter(|c| c.outs.mem_re).count(), 1);
    let i = t.iter().position(|c| c.outs.mem_re).unwrap();
    assert_eq!(t[i].outs.mem_addr, 5);
    assert!(!t[i].outs.hreadyout && t[i + 1].outs.hreadyout);
    b.check_memory();
}

fn window_words_at<const W: usize>() {
    let build = Build { mem_words: 32, ..Build::new(W as u32, 2) };
    let mut b = Bench::<W>::new(build, CoreMode::Manual, 3);
    let w = W as u32;
    let top = 1u32 << (w - 1);
    for (i, data) in [0u32, 1, u32::MAX, 0x8000_0000, 0x7FFF_FFFF, 0x1234_5678, top, top - 1, top | 0xF0F0_0000].into_iter().enumerate() {
        b.write(word(i as u32), data);
        let stored = build.word_from_bus(data);
        assert_eq!(b.dut.mem[i], stored, "W = {W}: the low W bits are stored");
        let expect = if w == 32 { data } else { (((data << (32 - w)) as i32) >> (32 - w)) as u32 };
        assert_eq!(b.read(word(i as u32)), expect, "W = {W}: read sign-extends {stored:#x}");
    }
    // The last mapped word works, the next one is unmapped.
    b.write(word(31), 3);
    assert_eq!(b.read(word(31)), 3);
    assert!(b.one(Xfer::read(word(32))).error);
    b.check_memory();
}

#[test]
fn window_sign_extends_reads_and_truncates_writes() {
    window_words_at::<8>();
    window_words_at::<24>();
    window_words_at::<26>();
    window_words_at::<32>();
}

#[test]
fn error_response_is_two_cycles() {
    let mut b = bench24(CoreMode::Manual);
    let cases = [
        Xfer::read(0x020),                                  // unmapped register slot
        Xfer::write(0x0FFC, 1),                             // just below the window
        Xfer::read(word(b.build.mem_words)),                // just past the mapped window
        Xfer::read(APERTURE_BYTES - 4),                     // top of the aperture
        Xfer::read(CTRL.offset + 2),                        // misaligned
        Xfer { size: 0, ..Xfer::read(ID.offset) },          // byte
        Xfer { size: 1, ..Xfer::write(SCRATCH.offset, 5) }, // halfword
        Xfer { size: 3, ..Xfer::read(word(0)) },            // doubleword
    ];
    for x in cases {
        let before = b.dut.trace.len();
        let d = b.one(x);
        assert!(d.error, "{x:?} must get ERROR");
        assert_eq!(d.waits, 1, "ERROR takes two clocks");
        let t = &b.dut.trace[before..];
        let resp: Vec<_> = t.iter().filter(|c| c.outs.hresp).map(|c| c.outs.hreadyout).collect();
        assert_eq!(resp, [false, true], "{x:?}: HRESP with HREADYOUT low, then high");
        assert!(!t.iter().any(|c| c.outs.mem_we || c.outs.mem_re), "{x:?}: no memory access");
        let e = b.read(ERROR.offset);
        assert_eq!(e, ERROR_BUS_MISUSE.mask(), "{x:?}: BUS_MISUSE");
        b.write(ERROR.offset, e);
    }
    assert_eq!(b.read(SCRATCH.offset), 0, "the halfword write had no effect");
}

#[test]
fn bus_misuse_while_busy_and_bad_ctrl() {
    let mut b = bench24(CoreMode::Manual);
    let cfg = ctrl_word(ROWS_FULL, qekf_core::program::UpdateForm::Symmetric, false);
    let misuse = |b: &mut Bench24| {
        let e = b.read(ERROR.offset);
        b.write(ERROR.offset, e);
        ERROR_BUS_MISUSE.is_set(e)
    };
    b.write(word(1), 11);
    b.core.manual = CoreIn { busy: true, ..Default::default() };
    let d = b.write(word(1), 22);
    assert!(!d.error, "OKAY response");
    assert_eq!(b.dut.mem[1], 11, "window write while busy is dropped");
    assert!(misuse(&mut b), "window write while busy");
    assert_eq!(b.read(word(1)), 0, "window read while busy returns 0");
    assert!(misuse(&mut b), "window read while busy");
    b.write(CTRL.offset, cfg | CTRL_START_PREDICT.mask());
    assert!(misuse(&mut b), "start while busy");
    assert!(!b.dut.trace.iter().any(|c| c.outs.start_predict));
    b.write(CTRL.offset, ctrl_word(ROWS_IMU, qekf_core::program::UpdateForm::Symmetric, true));
    assert!(misuse(&mut b), "changing ROWS while busy");
    assert_eq!(b.read(CTRL.offset), cfg | CTRL_IRQ_EN.mask(), "only IRQ_EN changed");
    b.write(CTRL.offset, cfg);
    assert!(!misuse(&mut b), "rewriting the same configuration while busy is fine");
    b.core.manual = CoreIn::default();
    for rows in (0..16).filter(|r| !CTRL_ROWS.allows(*r)) {
        b.write(CTRL.offset, CTRL_ROWS.val(rows) | CTRL_START_UPDATE.mask() | CTRL_IRQ_EN.mask());
        assert!(misuse(&mut b), "ROWS = {rows}");
        assert_eq!(b.read(CTRL.offset), cfg, "a bad ROWS write is ignored entirely");
    }
    for (x, y) in [(CTRL_START_PREDICT, CTRL_START_UPDATE), (CTRL_START_PREDICT, CTRL_START_STEP), (CTRL_START_UPDATE, CTRL_START_STEP)] {
        b.write(CTRL.offset, cfg | x.mask() | y.mask());
        assert!(misuse(&mut b), "two start bits: {} and {}", x.name, y.name);
    }
    assert!(!b.dut.trace.iter().any(|c| c.outs.start_predict || c.outs.start_update || c.outs.start_step));
    assert!(!misuse(&mut b));
    assert_eq!(b.read(word(1)), 11);
    b.check_memory();
}

#[test]
fn innovation_gate_pause_resume_and_misuse() {
    let mut b = bench24(CoreMode::Manual);
    let cfg = ctrl_word_gated(ROWS_FULL, qekf_core::program::UpdateForm::Symmetric, true, true);
    let misuse = |b: &mut Bench24| {
        let e = b.read(ERROR.offset);
        b.write(ERROR.offset, e);
        ERROR_BUS_MISUSE.is_set(e)
    };
    let resumes = |b: &Bench24| b.dut.trace.iter().filter(|c| c.outs.resume).count();
    b.write(CTRL.offset, cfg);
    assert!(b.dut.outs().gate_en, "GATE_EN reaches the core");
    assert!(!misuse(&mut b));
    // RESUME when not paused: ignored, misuse.
    b.write(CTRL.offset, cfg | CTRL_RESUME.mask());
    assert!(misuse(&mut b), "RESUME while idle");
    assert_eq!(resumes(&b), 0);
    // The core pauses: a done pulse, then PAUSED, not BUSY.
    b.core.manual = CoreIn { done: true, paused: true, cycles: 77, ..Default::default() };
    b.idle(1);
    b.core.manual = CoreIn { paused: true, ..Default::default() };
    assert_eq!(b.read(STATUS.offset), STATUS_DONE.mask() | STATUS_IRQ.mask() | STATUS_PAUSED.mask());
    assert_eq!(b.read(CYCLES.offset), 77, "CYCLES of the segment to the pause");
    // The memory is the host's while paused.
    b.write(word(2), 5);
    assert_eq!(b.read(word(2)), 5);
    assert!(!misuse(&mut b), "window access while paused");
    // A start, or a change of ROWS, UPDATE_FORM or GATE_EN, while paused: misuse, ignored.
    b.write(CTRL.offset, cfg | CTRL_START_PREDICT.mask());
    assert!(misuse(&mut b), "start while paused");
    for other in [
        ctrl_word_gated(ROWS_IMU, qekf_core::program::UpdateForm::Symmetric, false, true),
        ctrl_word_gated(ROWS_FULL, qekf_core::program::UpdateForm::Published, false, true),
        ctrl_word_gated(ROWS_FULL, qekf_core::program::UpdateForm::Symmetric, false, false),
    ] {
        b.write(CTRL.offset, other | CTRL_RESUME.mask());
        assert!(misuse(&mut b), "a configuration change while paused: {other:#x}");
        assert_eq!(b.read(CTRL.offset), cfg & !CTRL_IRQ_EN.mask(), "only IRQ_EN changed");
    }
    b.write(CTRL.offset, cfg | CTRL_RESUME.mask() | CTRL_START_STEP.mask());
    assert!(misuse(&mut b), "RESUME with a start bit");
    assert!(!b.dut.trace.iter().any(|c| c.outs.start_predict || c.outs.start_update || c.outs.start_step));
    assert_eq!(resumes(&b), 0);
    // RESUME with the configuration unchanged: one strobe, DONE cleared, BUSY until the core runs.
    b.write(CTRL.offset, cfg | CTRL_RESUME.mask());
    assert!(!misuse(&mut b), "a proper RESUME");
    assert_eq!(resumes(&b), 1);
    b.core.manual = CoreIn { busy: true, ..Default::default() };
    assert_eq!(b.read(STATUS.offset), STATUS_BUSY.mask(), "resumed: BUSY, DONE and PAUSED clear");
    b.write(CTRL.offset, cfg | CTRL_RESUME.mask());
    assert!(misuse(&mut b), "RESUME while busy");
    assert_eq!(resumes(&b), 1);
    b.check_memory();
}

#[test]
fn back_to_back_pipelined_transfers() {
    let mut b = bench24(CoreMode::Manual);
    let seq = |x: Xfer| Slot::Xfer(Xfer { seq: true, ..x });
    let slots = [
        Slot::Xfer(Xfer::write(SCRATCH.offset, 0xA5A5_0001)),
        seq(Xfer::read(SCRATCH.offset)), // reads the value written one clock earlier
        seq(Xfer::write(word(0), 0x11)),
        seq(Xfer::write(word(1), 0x22)),
        seq(Xfer::read(word(0))),
        seq(Xfer::read(word(1))),
        Slot::Busy,
        seq(Xfer::write(word(1), 0x33)),
        seq(Xfer::read(word(1))), // write then read of the same word, back to back
        seq(Xfer::read(ID.offset)),
        seq(Xfer::read(0x100)), // ERROR in the middle of a burst
        seq(Xfer::read(CONFIG.offset)),
    ];
    let start = b.dut.trace.len();
    let d = b.run(&slots);
    let clocks = b.dut.trace.len() - start;
    let got: Vec<_> = d.iter().map(|d| (d.rdata, d.error, d.waits)).collect();
    assert_eq!(
        got,
        [
            (0, false, 0),
            (0xA5A5_0001, false, 0),
            (0, false, 0),
            (0, false, 0),
            (0x11, false, 1),
            (0x22, false, 1),
            (0, false, 0),
            (0x33, false, 1),
            (ID_VALUE, false, 0),
            (0, true, 1),
            (b.build.config_word(), false, 0),
        ]
    );
    // 12 address phases + 4 wait states (3 reads, 1 error) + the last data phase: no bubbles.
    assert_eq!(clocks, 12 + 4 + 1);
}

#[test]
fn ignores_idle_busy_and_other_slaves() {
    let mut b = bench24(CoreMode::Manual);
    let other = |x: Xfer, waits| Slot::Xfer(Xfer { ours: false, other_waits: waits, ..x });
    let slots = [
        Slot::Idle,
        Slot::Busy,
        other(Xfer::write(SCRATCH.offset, 1), 2),
        other(Xfer::write(CTRL.offset, CTRL_SOFT_RESET.mask()), 0),
        Slot::Xfer(Xfer::write(SCRATCH.offset, 9)), // address phase held during the other's waits
        other(Xfer::read(0x777), 3),
        Slot::Xfer(Xfer::read(SCRATCH.offset)),
        Slot::Busy,
    ];
    let d = b.run(&slots);
    assert_eq!(d.len(), 2);
    assert_eq!((d[1].rdata, d[1].error), (9, false));
    assert_eq!(b.read(ERROR.offset), 0);
    assert!(!b.dut.trace.iter().any(|c| c.outs.soft_reset));
}

#[test]
fn every_word_of_the_aperture_decodes_as_the_regmap_says() {
    let build = Build { mem_words: 48, ..Build::new(8, 1) };
    let mut b = Bench::<8>::new(build, CoreMode::Manual, 5);
    // All word addresses of the register page and the window's edges, and a stride through
    // the rest of the aperture.
    let mut addrs: Vec<u32> = (0..0x400).step_by(4).collect();
    addrs.extend((MEM.offset - 64..MEM.offset + 4 * build.mem_words + 64).step_by(4));
    addrs.extend((0..APERTURE_BYTES).step_by(0x34));
    let slots: Vec<Slot> = addrs.iter().map(|&a| Slot::Xfer(Xfer { seq: true, ..Xfer::read(a & !3) })).collect();
    let d = b.run(&slots);
    for (a, d) in addrs.iter().zip(&d) {
        let a = a & !3;
        let mapped = register_at(a).is_some() || build.in_window(a);
        assert_eq!(!d.error, mapped, "address {a:#06x}");
    }
}

#[test]
fn bad_builds_are_rejected() {
    assert!(matches!(AhbSlave::<24>::new(&Build::new(16, 1)), Err(AhbError::WordBits { build: 16, circuit: Some(24) })));
    assert!(matches!(AhbSlave::<24>::new(&Build { mem_words: 0, ..Build::new(24, 1) }), Err(AhbError::Build(_))));
    assert!(matches!(AhbSlave::<24>::new(&Build { lanes: 256, ..Build::new(24, 1) }), Err(AhbError::Build(_))));
    assert!(matches!(generate_ahb_verilog(&Build::new(13, 1)), Err(AhbError::WordBits { build: 13, circuit: None })));
}

// ---------------------------------------------------------------------------------------------
// Random transactions against the reference model
// ---------------------------------------------------------------------------------------------

fn addr_strategy(mem_words: u32) -> impl Strategy<Value = u32> {
    prop_oneof![
        4 => proptest::sample::select(REGISTERS.iter().map(|r| r.offset).collect::<Vec<_>>()),
        3 => (0..mem_words).prop_map(word),
        1 => (mem_words.saturating_sub(2)..mem_words + 2).prop_map(word),
        1 => prop_oneof![Just(0x020u32), Just(MEM.offset - 4), Just(APERTURE_BYTES - 4), 0..APERTURE_BYTES],
        1 => (0u32..8, 1u32..4).prop_map(|(r, k)| r * 4 + k), // misaligned
    ]
}

/// A plausible CTRL word: mostly an allowed ROWS, start bits, rarely a soft reset.
fn ctrl_strategy() -> impl Strategy<Value = u32> {
    (prop_oneof![3 => Just(ROWS_IMU), 3 => Just(ROWS_FULL), 1 => 0u32..16], 0u32..4, any::<bool>(), any::<bool>(), 0u32..24, 0u32..4).prop_map(
        |(rows, start, form, irq, sr, gate)| {
            CTRL_ROWS.val(rows)
                | start
                | CTRL_UPDATE_FORM.set(0, form as u32)
                | CTRL_IRQ_EN.set(0, irq as u32)
                | CTRL_GATE_EN.set(0, (gate & 1) as u32)
                | CTRL_RESUME.set(0, (gate == 2) as u32)
                | if sr == 0 { CTRL_SOFT_RESET.mask() } else { 0 }
        },
    )
}

fn data_strategy() -> impl Strategy<Value = u32> {
    prop_oneof![
        2 => any::<u32>(),
        2 => ctrl_strategy(),
        1 => (0u32..16).prop_map(|v| v & 0xF), // W1C patterns for STATUS / ERROR
    ]
}

fn slot_strategy(mem_words: u32) -> impl Strategy<Value = Slot> {
    let xfer = (addr_strategy(mem_words), any::<bool>(), data_strategy(), any::<bool>(), prop_oneof![12 => Just(HSIZE_WORD), 1 => 0u32..8])
        .prop_map(|(addr, write, data, seq, size)| Xfer { ours: true, addr, write, size, data, seq, other_waits: 0 });
    prop_oneof![
        10 => xfer.prop_map(Slot::Xfer),
        // Commands, and the registers that show their effects, more often than at random.
        3 => ctrl_strategy().prop_map(|d| Slot::Xfer(Xfer::write(CTRL.offset, d))),
        2 => prop_oneof![Just(STATUS.offset), Just(ERROR.offset)].prop_map(|a| Slot::Xfer(Xfer::read(a))),
        1 => Just(Slot::Xfer(Xfer::write(STATUS.offset, STATUS_DONE.mask()))),
        // Clear the sticky flags often, so that each new misuse is visible.
        2 => Just(Slot::Xfer(Xfer::write(ERROR.offset, u32::MAX))),
        2 => Just(Slot::Idle),
        1 => Just(Slot::Busy),
        1 => (any::<u32>(), any::<bool>(), 0u32..3).prop_map(|(addr, write, waits)| Slot::Xfer(Xfer {
            ours: false,
            addr,
            write,
            size: HSIZE_WORD,
            data: 0,
            seq: false,
            other_waits: waits
        })),
    ]
}

fn random_run<const W: usize>(slots: &[Slot], seed: u64, mode: CoreMode, mem_words: u32) {
    let build = Build { mem_words, ..Build::new(W as u32, 3) };
    let mut b = Bench::<W>::new(build, mode, seed);
    b.cancel_after_error = 0.5;
    let d = b.run(slots);
    // The results the master saw, transfer by transfer, against the classification.
    let ours: Vec<_> = slots.iter().filter_map(|s| if let Slot::Xfer(x) = s { x.ours.then_some(*x) } else { None }).collect();
    assert_eq!(d.iter().map(|d| d.xfer).collect::<Vec<_>>(), ours, "every transfer completes once, in order");
    for d in &d {
        let class = classify(&d.xfer, &build);
        assert_eq!(d.error, class == Class::Error, "{d:x?}");
        let waits = match class {
            Class::MemRead(_) | Class::Error => 1,
            _ => 0,
        };
        assert_eq!(d.waits, waits, "{d:x?}");
    }
    // Quiet core: the final register values, read back.
    b.core.mode = CoreMode::Manual;
    b.core.manual = CoreIn::default();
    b.idle(2);
    b.check_memory();
    let core = CoreIn::default();
    for r in REGISTERS {
        let expect = b.model.read(r.offset, &core);
        assert_eq!(b.read(r.offset), expect, "{} at the end", r.name);
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, ..ProptestConfig::default() })]

    #[test]
    fn random_transactions_match_reference_model(
        slots in proptest::collection::vec(slot_strategy(40), 1..160),
        seed in any::<u64>(),
        random_core in any::<bool>(),
    ) {
        random_run::<24>(&slots, seed, if random_core { CoreMode::Random } else { CoreMode::Fake }, 40);
    }

    #[test]
    fn random_transactions_match_reference_model_w8_w32(
        slots in proptest::collection::vec(slot_strategy(8), 1..80),
        seed in any::<u64>(),
        random_core in any::<bool>(),
    ) {
        let mode = if random_core { CoreMode::Random } else { CoreMode::Fake };
        random_run::<8>(&slots, seed, mode, 8);
        random_run::<32>(&slots, seed, mode, 8);
    }
}

// ---------------------------------------------------------------------------------------------
// Generated Verilog: lint, and the same clocks in Icarus Verilog and Verilator
// ---------------------------------------------------------------------------------------------

fn work_dir(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("hw_ahb").join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn tool(cmd: &mut Command, name: &str) -> String {
    let out = cmd.output().unwrap_or_else(|e| {
        panic!("`{name}` could not be run ({e}); it is required (not skipped). Install the HDL tools with: {}", qekf::hw::verify::INSTALL_HINT)
    });
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "`{cmd:?}` failed:\n{text}");
    text
}

#[test]
fn verilog_lints_clean() {
    for build in [Build::new(24, 4), Build { mem_words: 100, ..Build::new(8, 1) }, Build::new(32, 16), Build::new(18, 2)] {
        let files = generate_ahb_verilog(&build).unwrap();
        let top = ahb_module_name(build.word_bits);
        assert_eq!(files[0].0, format!("{top}.v"));
        let dir = work_dir(&format!("lint_w{}", build.word_bits));
        match qekf::hw::verify::lint(&files, &top, &dir) {
            Ok(_) => {}
            Err(e) => panic!("verilator --lint-only -Wall on {top}: {e}"),
        }
    }
}

#[test]
fn verilog_ports_and_constants_come_from_the_regmap() {
    let build = Build::new(24, 4);
    let files = generate_ahb_verilog(&build).unwrap();
    let top = &files[0].1;
    for (decl, bits) in [
        ("input wire  [14:0] haddr;", APERTURE_BITS),
        ("output reg  [11:0] mem_addr;", MEM_INDEX_BITS),
        ("output reg  [3:0] rows;", CTRL_ROWS.width),
        ("input wire  [3:0] npd_pivot;", ERROR_NPD_PIVOT.width),
        ("output reg  [23:0] mem_wdata;", 24),
        ("input wire  [23:0] mem_rdata;", 24),
    ] {
        assert!(top.contains(decl), "missing `{decl}` ({bits} bits)");
    }
    for port in [
        "hclk",
        "hresetn",
        "hsel",
        "htrans",
        "hwrite",
        "hsize",
        "hwdata",
        "hready",
        "hrdata",
        "hreadyout",
        "hresp",
        "mem_we",
        "mem_re",
        "start_predict",
        "start_update",
        "start_step",
        "resume",
        "update_form",
        "gate_en",
        "soft_reset",
        "busy",
        "paused",
        "done",
        "err_saturated",
        "err_not_pd",
        "err_acc_overflow",
        "cycles",
        "sat_count",
        "irq",
    ] {
        assert!(
            top.lines().any(|l| l.trim_start().starts_with("input wire ") && l.trim_end().ends_with(&format!(" {port};"))
                || l.trim_start().starts_with("output reg ") && l.trim_end().ends_with(&format!(" {port};"))),
            "port {port}"
        );
    }
    let lp = |name: &str| format!("localparam  {name} = ");
    for (name, v) in [
        ("o_ctrl", CTRL.offset),
        ("o_scratch", SCRATCH.offset),
        ("mem_first", MEM.offset),
        ("mem_last", build.mem_end() - 4),
        ("k_id", ID_VALUE),
        ("k_config", build.config_word()),
        ("k_ctrl_reset", CTRL.reset_value(&build)),
        ("m_ctrl_cfg", CTRL.access_mask(Access::Rw)),
        ("m_err_w1c", ERROR.access_mask(Access::W1c)),
    ] {
        let line = top.lines().find(|l| l.trim_start().starts_with(&lp(name))).unwrap_or_else(|| panic!("no localparam {name}"));
        let lit = line.split('=').nth(1).unwrap().trim().trim_end_matches(';');
        let (_, digits) = lit.split_once('\'').unwrap();
        let value = match digits.split_at(1) {
            ("h", d) => u32::from_str_radix(d, 16).unwrap(),
            ("b", d) => u32::from_str_radix(d, 2).unwrap(),
            _ => panic!("literal {lit}"),
        };
        assert_eq!(value, v, "localparam {name}");
    }
    assert!(files.iter().any(|(n, t)| n == "qekf_ahb_w24_ctrl.v" && t.contains(&format!("initial q = 32'h{:x};", CTRL.reset_value(&build)))));
}

/// Packs `(value, bits)` fields, first field in the high bits, as hex.
fn pack_hex(fields: &[(u32, u32)]) -> String {
    let bits: Vec<bool> = fields.iter().flat_map(|&(v, n)| (0..n).rev().map(move |i| (v >> i) & 1 == 1)).collect();
    let pad = (4 - bits.len() % 4) % 4;
    let bits: Vec<bool> = std::iter::repeat_n(false, pad).chain(bits).collect();
    bits.chunks(4).map(|c| format!("{:x}", c.iter().fold(0, |a, &b| a * 2 + b as u32))).collect()
}

fn unpack_hex(hex: &str, widths: &[u32]) -> Option<Vec<u32>> {
    let total: u32 = widths.iter().sum();
    let mut bits = Vec::new();
    for c in hex.trim().chars() {
        let d = c.to_digit(16)?;
        bits.extend((0..4).rev().map(|i| (d >> i) & 1 == 1));
    }
    let bits = &bits[bits.len() - total as usize..];
    let mut out = Vec::new();
    let mut at = 0;
    for &w in widths {
        out.push(bits[at..at + w as usize].iter().fold(0u32, |a, &b| a << 1 | b as u32));
        at += w as usize;
    }
    Some(out)
}

const IN_PORTS: &[(&str, u32)] = &[
    ("hresetn", 1),
    ("hsel", 1),
    ("haddr", APERTURE_BITS),
    ("htrans", 2),
    ("hwrite", 1),
    ("hsize", 3),
    ("hwdata", 32),
    ("hready", 1),
    ("mem_rdata", 0), // W
    ("busy", 1),
    ("paused", 1),
    ("done", 1),
    ("err_saturated", 1),
    ("err_not_pd", 1),
    ("err_acc_overflow", 1),
    ("npd_pivot", regmap::PIVOT_BITS),
    ("cycles", 32),
    ("sat_count", 32),
];

const OUT_PORTS: &[(&str, u32)] = &[
    ("hrdata", 32),
    ("hreadyout", 1),
    ("hresp", 1),
    ("mem_addr", MEM_INDEX_BITS),
    ("mem_wdata", 0), // W
    ("mem_we", 1),
    ("mem_re", 1),
    ("start_predict", 1),
    ("start_update", 1),
    ("start_step", 1),
    ("resume", 1),
    ("rows", ROWS_BITS as u32),
    ("update_form", 1),
    ("gate_en", 1),
    ("soft_reset", 1),
    ("irq", 1),
];

fn ports(list: &[(&'static str, u32)], w: u32) -> Vec<(&'static str, u32)> {
    list.iter().map(|&(n, b)| (n, if b == 0 { w } else { b })).collect()
}

fn in_values(c: &Clk) -> Vec<u32> {
    let (b, k) = (&c.bus, &c.core);
    vec![
        b.hresetn as u32,
        b.hsel as u32,
        b.haddr & (APERTURE_BYTES - 1),
        b.htrans,
        b.hwrite as u32,
        b.hsize,
        b.hwdata,
        b.hready as u32,
        c.mem_rdata,
        k.busy as u32,
        k.paused as u32,
        k.done as u32,
        k.saturated as u32,
        k.not_pd as u32,
        k.acc_overflow as u32,
        k.pivot,
        k.cycles,
        k.sat_count,
    ]
}

fn out_values(o: &Outs) -> Vec<u32> {
    vec![
        o.hrdata,
        o.hreadyout as u32,
        o.hresp as u32,
        o.mem_addr,
        o.mem_wdata,
        o.mem_we as u32,
        o.mem_re as u32,
        o.start_predict as u32,
        o.start_update as u32,
        o.start_step as u32,
        o.resume as u32,
        o.rows,
        o.update_form as u32,
        o.gate_en as u32,
        o.soft_reset as u32,
        o.irq as u32,
    ]
}

fn testbench(top: &str, ins: &[(&str, u32)], outs: &[(&str, u32)], n: usize) -> String {
    let iw: u32 = ins.iter().map(|p| p.1).sum();
    let mut conns = vec![".hclk(hclk)".to_string()];
    let mut hi = iw;
    for (name, bits) in ins {
        conns.push(format!(".{name}(cur[{}:{}])", hi - 1, hi - bits));
        hi -= bits;
    }
    let mut decls = String::new();
    for (name, bits) in outs {
        decls += &format!("   wire [{}:0] o_{name};\n", bits - 1);
        conns.push(format!(".{name}(o_{name})"));
    }
    let packed = outs.iter().map(|p| format!("o_{}", p.0)).collect::<Vec<_>>().join(", ");
    format!(
        "`timescale 1ns/1ps
module ahb_tb;
   reg hclk;
   reg [{iwm1}:0] vec [0:{last}];
   reg [{iwm1}:0] cur;
{decls}   integer i, fo;
   {top} dut(
      {conns}
   );
   initial begin
      hclk = 1'b0;
      cur = {iw}'d0;
      $readmemh(\"vectors.hex\", vec);
      fo = $fopen(\"outputs.hex\", \"w\");
      for (i = 0; i < {n}; i = i + 1) begin
         cur = vec[i];
         #4 $fdisplay(fo, \"%h\", {{{packed}}});
         #1 hclk = 1'b1;
         #5 hclk = 1'b0;
      end
      $fclose(fo);
      $finish;
   end
endmodule
",
        iwm1 = iw - 1,
        last = n - 1,
        conns = conns.join(",\n      "),
    )
}

/// A trace of random traffic in the RustHDL simulation (from power-up: the RustHDL start state
/// is the Verilog's `initial` state), replayed clock by clock in `sim`.
fn cosim<const W: usize>(sim: &str, mode: CoreMode, seed: u64, n: usize) {
    let build = Build { mem_words: 40, ..Build::new(W as u32, 3) };
    let mut runner = proptest::test_runner::TestRunner::new_with_rng(
        ProptestConfig::default(),
        proptest::test_runner::TestRng::from_seed(proptest::test_runner::RngAlgorithm::ChaCha, &[seed as u8; 32]),
    );
    let slots = proptest::collection::vec(slot_strategy(40), n).new_tree(&mut runner).unwrap().current();
    let mut b = Bench::<W>::new(build, mode, seed);
    b.cancel_after_error = 0.3;
    b.run(&slots);
    let trace = b.dut.trace.clone();

    let w = W as u32;
    let (ins, outs) = (ports(IN_PORTS, w), ports(OUT_PORTS, w));
    let in_w: Vec<u32> = ins.iter().map(|p| p.1).collect();
    let out_w: Vec<u32> = outs.iter().map(|p| p.1).collect();
    let top = ahb_module_name(w);
    let dir = work_dir(&format!("{sim}_w{w}_{seed}"));
    let mut files = generate_ahb_verilog(&build).unwrap();
    files.push(("ahb_tb.v".into(), testbench(&top, &ins, &outs, trace.len())));
    let mut paths = Vec::new();
    for (name, text) in &files {
        std::fs::write(dir.join(name), text).unwrap();
        paths.push(dir.join(name));
    }
    let hex: String = trace.iter().map(|c| pack_hex(&in_values(c).into_iter().zip(in_w.iter().copied()).collect::<Vec<_>>()) + "\n").collect();
    std::fs::write(dir.join("vectors.hex"), hex).unwrap();
    match sim {
        "icarus" => {
            tool(Command::new("iverilog").args(["-g2005", "-o", "tb.vvp", "-s", "ahb_tb"]).args(&paths).current_dir(&dir), "iverilog");
            tool(Command::new("vvp").args(["-n", "tb.vvp"]).current_dir(&dir), "vvp");
        }
        "verilator" => {
            tool(
                Command::new("verilator")
                    .args(["--binary", "--timing", "-Wno-fatal", "-Wno-lint", "-Wno-style", "-O1"])
                    .args(["--top-module", "ahb_tb", "-o", "tb_sim", "--Mdir", "obj_dir"])
                    .args(&paths)
                    .current_dir(&dir),
                "verilator",
            );
            tool(Command::new(dir.join("obj_dir").join("tb_sim")).current_dir(&dir), "verilator");
        }
        _ => unreachable!(),
    }
    let text = std::fs::read_to_string(dir.join("outputs.hex")).unwrap();
    let rows: Vec<&str> = text.lines().collect();
    assert_eq!(rows.len(), trace.len(), "{sim}: one output row per clock");
    for (k, (row, c)) in rows.iter().zip(&trace).enumerate() {
        let got = unpack_hex(row, &out_w).unwrap_or_else(|| panic!("{sim} clock {k}: not a hex word (x/z?): {row}"));
        let want = out_values(&c.outs);
        if got != want {
            let diff: Vec<String> = outs
                .iter()
                .zip(want.iter().zip(&got))
                .filter(|(_, (a, b))| a != b)
                .map(|(p, (a, b))| format!("{}: RustHDL {a:#x}, {sim} {b:#x}", p.0))
                .collect();
            panic!("{sim} differs from RustHDL at clock {k} (inputs {:x?}): {}", c, diff.join("; "));
        }
    }
}

#[test]
fn verilog_matches_rusthdl_in_icarus() {
    cosim::<24>("icarus", CoreMode::Fake, 1, 500);
    cosim::<24>("icarus", CoreMode::Random, 2, 300);
    cosim::<8>("icarus", CoreMode::Fake, 3, 300);
    cosim::<32>("icarus", CoreMode::Random, 4, 300);
}

#[test]
fn verilog_matches_rusthdl_in_verilator() {
    cosim::<24>("verilator", CoreMode::Fake, 5, 500);
}
