//! The AHB-Lite slave of the coprocessor: the register file and the memory window of
//! [`qekf_core::regmap`], generated from that map (GitHub issue #4, "AHB-Lite slave + register
//! map described once").
//!
//! [`AhbSlave`] is a RustHDL circuit (`#[hdl_gen]` control logic, so the simulated circuit and
//! the generated Verilog come from one description). Nothing in it is a hand-copied number: the
//! decoder's offsets, the window bounds, the field positions and masks, the allowed ROWS values,
//! the reset values and the CONFIG word are `Constant`s built in [`AhbSlave::new`] from the
//! regmap's const data and the [`Build`]; port widths are regmap constants ([`ADDR_BITS`],
//! [`MEM_ADDR_BITS`], [`ROWS_BITS`], [`PIVOT_BITS`]). Compile-time checks below tie the
//! circuit to the map: the registers it decodes are exactly [`regmap::REGISTERS`], and the
//! fields it gives behaviour to (strobes, flags, stored configuration) are exactly the map's
//! fields of each access type. A map change the circuit does not implement fails to compile.
//! The behaviour is the one documented in [`qekf_core::regmap`] ("Behaviour").
//!
//! # Ports
//!
//! | port | dir | bits | what |
//! | --- | --- | --- | --- |
//! | `hclk` | in | 1 | HCLK |
//! | `hresetn` | in | 1 | HRESETn, active low, sampled at the rising edge (synchronous); power-up values equal the reset values |
//! | `hsel` | in | 1 | HSELx |
//! | `haddr` | in | [`ADDR_BITS`] (15) | `HADDR[14:0]`: the slave decodes its 32 KiB aperture, the interconnect the rest |
//! | `htrans` | in | 2 | HTRANS: IDLE 0, BUSY 1, NONSEQ 2, SEQ 3 |
//! | `hwrite` | in | 1 | HWRITE |
//! | `hsize` | in | 3 | HSIZE: only WORD (2) is supported |
//! | `hwdata` | in | 32 | HWDATA (data phase) |
//! | `hready` | in | 1 | HREADY from the interconnect |
//! | `hrdata` | out | 32 | HRDATA (0 outside a read data phase) |
//! | `hreadyout` | out | 1 | HREADYOUT |
//! | `hresp` | out | 1 | HRESP: 0 OKAY, 1 ERROR |
//! | `mem_addr` | out | [`MEM_ADDR_BITS`] (12) | matrix-memory word index |
//! | `mem_wdata` | out | W | low W bits of HWDATA |
//! | `mem_we` | out | 1 | write `mem_wdata` at `mem_addr` at this rising edge |
//! | `mem_re` | out | 1 | read `mem_addr`; the word must be on `mem_rdata` in the next clock |
//! | `mem_rdata` | in | W | read data, one clock after `mem_re` (held while no new read) |
//! | `start_predict` | out | 1 | one-clock strobe |
//! | `start_update` | out | 1 | one-clock strobe (with `rows`, `update_form`) |
//! | `start_step` | out | 1 | one-clock strobe: prediction then update (with `rows`, `update_form`) |
//! | `resume` | out | 1 | one-clock strobe: continue the command paused at the innovation gate |
//! | `rows` | out | [`ROWS_BITS`] (4) | CTRL.ROWS: always 6 or 14; constant while BUSY or PAUSED |
//! | `update_form` | out | 1 | CTRL.UPDATE_FORM: 0 symmetric, 1 published; constant while BUSY or PAUSED |
//! | `gate_en` | out | 1 | CTRL.GATE_EN: an update pauses after its innovation phase; constant while BUSY or PAUSED |
//! | `soft_reset` | out | 1 | one-clock strobe: reset the core |
//! | `busy` | in | 1 | the core runs a command |
//! | `paused` | in | 1 | the core waits for `resume` (never with `busy`; the memory is the host's) |
//! | `done` | in | 1 | one-clock pulse: the command finished |
//! | `err_saturated`, `err_not_pd`, `err_acc_overflow` | in | 1 | error events (sticky in ERROR; any clock they are high) |
//! | `npd_pivot` | in | [`PIVOT_BITS`] (4) | the failing pivot, valid with `err_not_pd` |
//! | `cycles`, `sat_count` | in | 32 | the core's counts, latched on `done` |
//! | `irq` | out | 1 | level: STATUS.DONE and CTRL.IRQ_EN |
//!
//! # Timing
//!
//! An address phase is taken when `hsel & hready & HTRANS in {NONSEQ, SEQ}` at a rising edge.
//! Its data phase is then one of (clocks after that edge):
//!
//! | transfer | clock 1 | clock 2 |
//! | --- | --- | --- |
//! | register read or write, window write | `hreadyout` 1, OKAY (write takes effect at the end) | - |
//! | window read | `hreadyout` 0, `mem_re` 1 (the wait state) | `hreadyout` 1, OKAY, `hrdata` = the word sign-extended |
//! | unmapped, misaligned, HSIZE != WORD | `hreadyout` 0, ERROR | `hreadyout` 1, ERROR |
//!
//! so back-to-back transfers pipeline with no bubble (the next address phase overlaps the data
//! phase). IDLE and BUSY transfers get the zero-wait OKAY response. Window accesses while
//! BUSY (sampled in the clock `mem_we` or `mem_re` would be high) do not reach the memory, so
//! `mem_we`/`mem_re` are never high while `busy` (or a start not yet seen by the core): the top
//! can give the memory port to the core on `busy`. The core contract: `busy` rises at the
//! latest on the clock after a start strobe and stays high until its `done` pulse; `done`
//! may come with the last busy clock or after it.
//!
//! # Generating
//!
//! [`generate_ahb_verilog`] makes the Verilog for a [`Build`] (top module [`ahb_module_name`],
//! `qekf_ahb_wW`; one file per module, sub-modules `qekf_ahb_wW_<register>`). It passes
//! `verilator --lint-only -Wall` with no waiver (`tests/hw_ahb.rs`).
//!
//! Integration note: RustHDL makes one `always @(*)` block of the kernel, which reads every
//! input and drives every output. Verilator orders logic per block, so a top that joins this
//! slave to a core whose kernel likewise reads `mem_*`/`start_*` and drives `busy`/`err_*`/
//! `mem_rdata` sees a block-level loop (`UNOPTFLAT`) although every real path through the two
//! goes through a register; the slave's own combinational paths from core inputs to core
//! outputs are only `busy` -> `mem_we`/`mem_re` (the memory gating).

use std::fmt;
use std::path::{Path, PathBuf};

use qekf_core::regmap::{self, Access, Build, BuildError, Field, Reg};
use rust_hdl::prelude::*;

use super::{Clocked, HwError};

/// Width of `haddr`: the regmap's aperture.
pub const ADDR_BITS: usize = regmap::APERTURE_BITS as usize;
/// Width of `mem_addr`: a word index of the window.
pub const MEM_ADDR_BITS: usize = regmap::MEM_INDEX_BITS as usize;
/// Width of `rows`.
pub const ROWS_BITS: usize = regmap::CTRL_ROWS.width as usize;
/// Width of `npd_pivot`.
pub const PIVOT_BITS: usize = regmap::PIVOT_BITS as usize;

/// HTRANS codes.
pub const HTRANS_IDLE: u32 = 0;
pub const HTRANS_BUSY: u32 = 1;
pub const HTRANS_NONSEQ: u32 = 2;
pub const HTRANS_SEQ: u32 = 3;
/// HSIZE of a 32-bit word.
pub const HSIZE_WORD: u32 = 2;

/// Word widths [`generate_ahb_verilog`] can build (RustHDL widths are type parameters).
pub const AHB_WORD_BITS: [u32; 8] = super::SUPPORTED_WORD_BITS;

/// Why the slave could not be built or generated.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum AhbError {
    /// The build does not fit the register map.
    Build(BuildError),
    /// The build's word width is not the circuit's, or not one of [`AHB_WORD_BITS`].
    WordBits { build: u32, circuit: Option<u32> },
    /// RustHDL's check or simulation failed.
    Hw(HwError),
    /// Writing the Verilog failed.
    Io(String),
}

impl fmt::Display for AhbError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            AhbError::Build(e) => write!(f, "build does not fit the register map: {e}"),
            AhbError::WordBits { build, circuit: Some(c) } => write!(f, "build has W = {build}, the circuit W = {c}"),
            AhbError::WordBits { build, circuit: None } => {
                write!(f, "word width {build} not supported (one of {AHB_WORD_BITS:?})")
            }
            AhbError::Hw(e) => e.fmt(f),
            AhbError::Io(e) => write!(f, "writing Verilog: {e}"),
        }
    }
}

impl std::error::Error for AhbError {}

impl From<HwError> for AhbError {
    fn from(e: HwError) -> Self {
        AhbError::Hw(e)
    }
}

// ---------------------------------------------------------------------------------------------
// Compile-time ties to the register map
// ---------------------------------------------------------------------------------------------

/// The registers the circuit decodes, in its order (the `o_*` constants of [`AhbSlave`]).
const DECODED: [Reg; 8] =
    [regmap::ID, regmap::CONFIG, regmap::CTRL, regmap::STATUS, regmap::ERROR, regmap::CYCLES, regmap::SAT_COUNT, regmap::SCRATCH];

const fn masks(fields: &[Field]) -> u32 {
    let mut m = 0;
    let mut i = 0;
    while i < fields.len() {
        m |= fields[i].mask();
        i += 1;
    }
    m
}

const fn one_bit(fields: &[Field]) -> bool {
    let mut i = 0;
    while i < fields.len() {
        if fields[i].width != 1 {
            return false;
        }
        i += 1;
    }
    true
}

// Every register of the map is decoded, and nothing else.
const _: () = {
    assert!(DECODED.len() == regmap::REGISTERS.len(), "the AHB slave does not decode every regmap register");
    let mut i = 0;
    while i < DECODED.len() {
        assert!(
            DECODED[i].offset == regmap::REGISTERS[i].offset && regmap::str_eq(DECODED[i].name, regmap::REGISTERS[i].name),
            "the AHB slave's registers differ from regmap::REGISTERS"
        );
        i += 1;
    }
};
// The fields the circuit gives behaviour to are exactly the map's fields of each access.
const _: () = {
    use regmap::*;
    let strobes = [CTRL_START_PREDICT, CTRL_START_UPDATE, CTRL_START_STEP, CTRL_RESUME, CTRL_SOFT_RESET];
    assert!(one_bit(&strobes) && CTRL.access_mask(Access::Wo) == masks(&strobes));
    assert!(one_bit(&[CTRL_UPDATE_FORM, CTRL_IRQ_EN, CTRL_GATE_EN]));
    assert!(CTRL.access_mask(Access::Rw) == masks(&[CTRL_ROWS, CTRL_UPDATE_FORM, CTRL_IRQ_EN, CTRL_GATE_EN]));
    assert!(CTRL.access_mask(Access::Ro) == 0 && CTRL_ROWS.only_values && CTRL_ROWS.values.len() == 2);
    let status = [STATUS_BUSY, STATUS_DONE, STATUS_IRQ, STATUS_PAUSED];
    assert!(one_bit(&status) && STATUS.fields_mask() == masks(&status));
    assert!(STATUS.access_mask(Access::W1c) == STATUS_DONE.mask());
    let flags = [ERROR_SATURATED, ERROR_NOT_PD, ERROR_ACC_OVERFLOW, ERROR_BUS_MISUSE];
    assert!(one_bit(&flags) && ERROR.access_mask(Access::W1c) == masks(&flags));
    assert!(ERROR.access_mask(Access::Ro) == ERROR_NPD_PIVOT.mask());
    assert!(SCRATCH.access_mask(Access::Rw) == u32::MAX);
    assert!(matches!(CONFIG.reset, Reset::Build));
    // mem_addr = haddr[MEM_ADDR_BITS + 1 : 2] - MEM.offset / 4 (mod 2^MEM_ADDR_BITS).
    assert!(MEM_MAX_WORDS == 1 << MEM_INDEX_BITS && MEM_INDEX_BITS + 2 <= APERTURE_BITS);
    assert!(MEM.offset.is_multiple_of(4));
};

// ---------------------------------------------------------------------------------------------
// Leaf blocks (hdl_gen has no concatenation or sign extension)
// ---------------------------------------------------------------------------------------------

/// A register with a power-up value (Verilog `initial`): RustHDL's `DFF` with an initial value
/// other than 0.
#[derive(LogicBlock)]
pub struct InitDff<const N: usize> {
    pub d: Signal<In, Bits<N>>,
    pub q: Signal<Out, Bits<N>>,
    pub clock: Signal<In, Clock>,
    _init: u64,
}

impl<const N: usize> InitDff<N> {
    pub fn new(init: u64) -> Self {
        assert!(N <= 64);
        InitDff { d: Default::default(), q: Signal::new_with_default(init.into()), clock: Default::default(), _init: init }
    }
}

impl<const N: usize> Logic for InitDff<N> {
    fn update(&mut self) {
        if self.clock.pos_edge() {
            self.q.next = self.d.val();
        }
    }
    fn connect(&mut self) {
        self.q.connect();
    }
    fn hdl(&self) -> Verilog {
        Verilog::Custom(format!("initial q = {N}'h{:x};\nalways @(posedge clock) q <= d;", self._init))
    }
}

/// `y` = `a` sign-extended to 32 bits (combinational).
#[derive(LogicBlock, Default)]
pub struct SignExtend<const W: usize> {
    pub a: Signal<In, Bits<W>>,
    pub y: Signal<Out, Bits<32>>,
}

/// `raw` (W bits) sign-extended to 32 bits.
pub const fn sign_extend(raw: u32, word_bits: u32) -> u32 {
    let unused = 32 - word_bits;
    (((raw << unused) as i32) >> unused) as u32
}

impl<const W: usize> Logic for SignExtend<W> {
    fn update(&mut self) {
        self.y.next = (sign_extend(self.a.val().to_u64() as u32, W as u32) as u64).into();
    }
    fn connect(&mut self) {
        self.y.connect();
    }
    fn hdl(&self) -> Verilog {
        if W == 32 {
            Verilog::Custom("always @(*) y = a;".into())
        } else {
            Verilog::Custom(format!("always @(*) y = {{{{{}{{a[{}]}}}}, a}};", 32 - W, W - 1))
        }
    }
}

/// `y` = `a` at bits `lsb .. lsb + N` of a zero word (combinational).
#[derive(LogicBlock)]
pub struct Place<const N: usize> {
    pub a: Signal<In, Bits<N>>,
    pub y: Signal<Out, Bits<32>>,
    _lsb: usize,
}

impl<const N: usize> Place<N> {
    pub fn new(lsb: usize) -> Self {
        assert!(N >= 1 && lsb + N <= 32);
        Place { a: Default::default(), y: Default::default(), _lsb: lsb }
    }
}

impl<const N: usize> Logic for Place<N> {
    fn update(&mut self) {
        self.y.next = (self.a.val().to_u64() << self._lsb).into();
    }
    fn connect(&mut self) {
        self.y.connect();
    }
    fn hdl(&self) -> Verilog {
        Verilog::Custom(format!("always @(*) begin\n   y = 32'h0;\n   y[{}:{}] = a;\nend", self._lsb + N - 1, self._lsb))
    }
}

// ---------------------------------------------------------------------------------------------
// The slave
// ---------------------------------------------------------------------------------------------

/// Data-phase states (the `s_*` constants).
const S_IDLE: u64 = 0;
/// Zero-wait data phase: register read or write, window write.
const S_OKAY: u64 = 1;
/// Window read, first clock: `mem_re`, HREADYOUT low.
const S_RD_WAIT: u64 = 2;
/// Window read, second clock: the word on HRDATA.
const S_RD_DATA: u64 = 3;
/// ERROR response, first clock (HREADYOUT low) and second clock.
const S_ERR1: u64 = 4;
const S_ERR2: u64 = 5;

/// The AHB-Lite slave for W-bit matrix-memory words (see the module doc for ports and timing,
/// [`qekf_core::regmap`] for the registers' behaviour).
#[derive(LogicBlock)]
pub struct AhbSlave<const W: usize> {
    // AHB-Lite
    pub hclk: Signal<In, Clock>,
    pub hresetn: Signal<In, Bit>,
    pub hsel: Signal<In, Bit>,
    pub haddr: Signal<In, Bits<ADDR_BITS>>,
    pub htrans: Signal<In, Bits<2>>,
    pub hwrite: Signal<In, Bit>,
    pub hsize: Signal<In, Bits<3>>,
    pub hwdata: Signal<In, Bits<32>>,
    pub hready: Signal<In, Bit>,
    pub hrdata: Signal<Out, Bits<32>>,
    pub hreadyout: Signal<Out, Bit>,
    pub hresp: Signal<Out, Bit>,
    // Matrix memory
    pub mem_addr: Signal<Out, Bits<MEM_ADDR_BITS>>,
    pub mem_wdata: Signal<Out, Bits<W>>,
    pub mem_we: Signal<Out, Bit>,
    pub mem_re: Signal<Out, Bit>,
    pub mem_rdata: Signal<In, Bits<W>>,
    // Control to the core
    pub start_predict: Signal<Out, Bit>,
    pub start_update: Signal<Out, Bit>,
    pub start_step: Signal<Out, Bit>,
    pub resume: Signal<Out, Bit>,
    pub rows: Signal<Out, Bits<ROWS_BITS>>,
    pub update_form: Signal<Out, Bit>,
    pub gate_en: Signal<Out, Bit>,
    pub soft_reset: Signal<Out, Bit>,
    // Status from the core
    pub busy: Signal<In, Bit>,
    pub paused: Signal<In, Bit>,
    pub done: Signal<In, Bit>,
    pub err_saturated: Signal<In, Bit>,
    pub err_not_pd: Signal<In, Bit>,
    pub err_acc_overflow: Signal<In, Bit>,
    pub npd_pivot: Signal<In, Bits<PIVOT_BITS>>,
    pub cycles: Signal<In, Bits<32>>,
    pub sat_count: Signal<In, Bits<32>>,
    pub irq: Signal<Out, Bit>,
    // Bus state: the data phase in progress
    dp_state: DFF<Bits<3>>,
    dp_write: DFF<Bit>,
    dp_mem: DFF<Bit>,
    dp_addr: DFF<Bits<ADDR_BITS>>,
    rd_void: DFF<Bit>,
    // Register file
    ctrl: InitDff<32>,
    scratch: DFF<Bits<32>>,
    done_flag: DFF<Bit>,
    pending: DFF<Bit>,
    err_flags: DFF<Bits<32>>,
    pivot: DFF<Bits<PIVOT_BITS>>,
    cycles_q: DFF<Bits<32>>,
    sat_count_q: DFF<Bits<32>>,
    start_predict_q: DFF<Bit>,
    start_update_q: DFF<Bit>,
    start_step_q: DFF<Bit>,
    resume_q: DFF<Bit>,
    soft_reset_q: DFF<Bit>,
    rd_ext: SignExtend<W>,
    pivot_place: Place<PIVOT_BITS>,
    // Constants (from the regmap and the build)
    s_idle: Constant<Bits<3>>,
    s_okay: Constant<Bits<3>>,
    s_rd_wait: Constant<Bits<3>>,
    s_rd_data: Constant<Bits<3>>,
    s_err1: Constant<Bits<3>>,
    s_err2: Constant<Bits<3>>,
    k_nonseq: Constant<Bits<2>>,
    k_seq: Constant<Bits<2>>,
    k_word: Constant<Bits<3>>,
    k_zero2: Constant<Bits<2>>,
    k_zero32: Constant<Bits<32>>,
    k_zero_addr: Constant<Bits<ADDR_BITS>>,
    k_zero_pivot: Constant<Bits<PIVOT_BITS>>,
    k_id: Constant<Bits<32>>,
    k_config: Constant<Bits<32>>,
    k_ctrl_reset: Constant<Bits<32>>,
    k_rows_a: Constant<Bits<ROWS_BITS>>,
    k_rows_b: Constant<Bits<ROWS_BITS>>,
    o_id: Constant<Bits<ADDR_BITS>>,
    o_config: Constant<Bits<ADDR_BITS>>,
    o_ctrl: Constant<Bits<ADDR_BITS>>,
    o_status: Constant<Bits<ADDR_BITS>>,
    o_error: Constant<Bits<ADDR_BITS>>,
    o_cycles: Constant<Bits<ADDR_BITS>>,
    o_sat_count: Constant<Bits<ADDR_BITS>>,
    o_scratch: Constant<Bits<ADDR_BITS>>,
    mem_first: Constant<Bits<ADDR_BITS>>,
    mem_last: Constant<Bits<ADDR_BITS>>,
    mem_first_word: Constant<Bits<MEM_ADDR_BITS>>,
    f_start_predict: Constant<Bits<5>>,
    f_start_update: Constant<Bits<5>>,
    f_start_step: Constant<Bits<5>>,
    f_resume: Constant<Bits<5>>,
    f_soft_reset: Constant<Bits<5>>,
    f_rows: Constant<Bits<5>>,
    f_update_form: Constant<Bits<5>>,
    f_irq_en: Constant<Bits<5>>,
    f_gate_en: Constant<Bits<5>>,
    f_done: Constant<Bits<5>>,
    m_ctrl_cfg: Constant<Bits<32>>,
    m_ctrl_held: Constant<Bits<32>>,
    m_irq_en: Constant<Bits<32>>,
    m_busy: Constant<Bits<32>>,
    m_done: Constant<Bits<32>>,
    m_irq: Constant<Bits<32>>,
    m_paused: Constant<Bits<32>>,
    m_err_w1c: Constant<Bits<32>>,
    m_saturated: Constant<Bits<32>>,
    m_not_pd: Constant<Bits<32>>,
    m_acc_overflow: Constant<Bits<32>>,
    m_bus_misuse: Constant<Bits<32>>,
    // Combinational intermediates
    a_xfer: Signal<Local, Bit>,
    a_reg: Signal<Local, Bit>,
    a_win: Signal<Local, Bit>,
    a_ok: Signal<Local, Bit>,
    d_completing: Signal<Local, Bit>,
    accept: Signal<Local, Bit>,
    eff_busy: Signal<Local, Bit>,
    d_wr: Signal<Local, Bit>,
    d_reg_wr: Signal<Local, Bit>,
    d_mem_wr: Signal<Local, Bit>,
    misuse_addr: Signal<Local, Bit>,
    misuse_mem: Signal<Local, Bit>,
    misuse_ctrl: Signal<Local, Bit>,
    ctrl_wr: Signal<Local, Bit>,
    w_rows: Signal<Local, Bits<ROWS_BITS>>,
    w_rows_ok: Signal<Local, Bit>,
    w_sp: Signal<Local, Bit>,
    w_su: Signal<Local, Bit>,
    w_ss: Signal<Local, Bit>,
    w_rs: Signal<Local, Bit>,
    w_start: Signal<Local, Bit>,
    // More than one start bit (RESUME counts as one) in a CTRL write.
    w_multi: Signal<Local, Bit>,
    w_sr: Signal<Local, Bit>,
    soft_rst: Signal<Local, Bit>,
    ctrl_ok: Signal<Local, Bit>,
    held_change: Signal<Local, Bit>,
    start_ok: Signal<Local, Bit>,
    // BUSY or PAUSED: the configuration is the command's.
    locked: Signal<Local, Bit>,
    resume_ok: Signal<Local, Bit>,
    resume_bad: Signal<Local, Bit>,
    clr_done: Signal<Local, Bit>,
    irq_now: Signal<Local, Bit>,
    err_wr: Signal<Local, Bit>,
    err_clr: Signal<Local, Bits<32>>,
    e_sat: Signal<Local, Bits<32>>,
    e_npd: Signal<Local, Bits<32>>,
    e_acc: Signal<Local, Bits<32>>,
    e_mis: Signal<Local, Bits<32>>,
    npd_clearing: Signal<Local, Bit>,
    npd_held: Signal<Local, Bit>,
    st_busy: Signal<Local, Bits<32>>,
    st_done: Signal<Local, Bits<32>>,
    st_irq: Signal<Local, Bits<32>>,
    st_paused: Signal<Local, Bits<32>>,
    reg_rdata: Signal<Local, Bits<32>>,
}

fn k<const N: usize>(v: u64) -> Constant<Bits<N>> {
    Constant::new(v.into())
}

impl<const W: usize> AhbSlave<W> {
    /// The slave for `build` (whose `word_bits` must be W): CONFIG reads
    /// `build.config_word()`, the window maps `build.mem_words` words.
    pub fn new(build: &Build) -> Result<Self, AhbError> {
        build.check().map_err(AhbError::Build)?;
        if build.word_bits != W as u32 {
            return Err(AhbError::WordBits { build: build.word_bits, circuit: Some(W as u32) });
        }
        let off = |r: &Reg| -> Constant<Bits<ADDR_BITS>> { k(r.offset as u64) };
        let bit = |f: &Field| k::<5>(f.lsb as u64);
        let m = |v: u32| k::<32>(v as u64);
        let ctrl_reset = regmap::CTRL.reset_value(build);
        Ok(AhbSlave {
            hclk: Default::default(),
            hresetn: Default::default(),
            hsel: Default::default(),
            haddr: Default::default(),
            htrans: Default::default(),
            hwrite: Default::default(),
            hsize: Default::default(),
            hwdata: Default::default(),
            hready: Default::default(),
            hrdata: Default::default(),
            hreadyout: Default::default(),
            hresp: Default::default(),
            mem_addr: Default::default(),
            mem_wdata: Default::default(),
            mem_we: Default::default(),
            mem_re: Default::default(),
            mem_rdata: Default::default(),
            start_predict: Default::default(),
            start_update: Default::default(),
            start_step: Default::default(),
            resume: Default::default(),
            rows: Default::default(),
            update_form: Default::default(),
            gate_en: Default::default(),
            soft_reset: Default::default(),
            busy: Default::default(),
            paused: Default::default(),
            done: Default::default(),
            err_saturated: Default::default(),
            err_not_pd: Default::default(),
            err_acc_overflow: Default::default(),
            npd_pivot: Default::default(),
            cycles: Default::default(),
            sat_count: Default::default(),
            irq: Default::default(),
            dp_state: Default::default(),
            dp_write: Default::default(),
            dp_mem: Default::default(),
            dp_addr: Default::default(),
            rd_void: Default::default(),
            ctrl: InitDff::new(ctrl_reset as u64),
            scratch: Default::default(),
            done_flag: Default::default(),
            pending: Default::default(),
            err_flags: Default::default(),
            pivot: Default::default(),
            cycles_q: Default::default(),
            sat_count_q: Default::default(),
            start_predict_q: Default::default(),
            start_update_q: Default::default(),
            start_step_q: Default::default(),
            resume_q: Default::default(),
            soft_reset_q: Default::default(),
            rd_ext: Default::default(),
            pivot_place: Place::new(regmap::ERROR_NPD_PIVOT.lsb as usize),
            s_idle: k(S_IDLE),
            s_okay: k(S_OKAY),
            s_rd_wait: k(S_RD_WAIT),
            s_rd_data: k(S_RD_DATA),
            s_err1: k(S_ERR1),
            s_err2: k(S_ERR2),
            k_nonseq: k(HTRANS_NONSEQ as u64),
            k_seq: k(HTRANS_SEQ as u64),
            k_word: k(HSIZE_WORD as u64),
            k_zero2: k(0),
            k_zero32: k(0),
            k_zero_addr: k(0),
            k_zero_pivot: k(0),
            k_id: m(regmap::ID.reset_value(build)),
            k_config: m(regmap::CONFIG.reset_value(build)),
            k_ctrl_reset: m(ctrl_reset),
            k_rows_a: k(regmap::CTRL_ROWS.values[0].value as u64),
            k_rows_b: k(regmap::CTRL_ROWS.values[1].value as u64),
            o_id: off(&regmap::ID),
            o_config: off(&regmap::CONFIG),
            o_ctrl: off(&regmap::CTRL),
            o_status: off(&regmap::STATUS),
            o_error: off(&regmap::ERROR),
            o_cycles: off(&regmap::CYCLES),
            o_sat_count: off(&regmap::SAT_COUNT),
            o_scratch: off(&regmap::SCRATCH),
            mem_first: k(regmap::MEM.offset as u64),
            mem_last: k(build.mem_end() as u64 - 4),
            mem_first_word: k(((regmap::MEM.offset >> 2) & ((1 << MEM_ADDR_BITS) - 1)) as u64),
            f_start_predict: bit(&regmap::CTRL_START_PREDICT),
            f_start_update: bit(&regmap::CTRL_START_UPDATE),
            f_start_step: bit(&regmap::CTRL_START_STEP),
            f_resume: bit(&regmap::CTRL_RESUME),
            f_soft_reset: bit(&regmap::CTRL_SOFT_RESET),
            f_rows: bit(&regmap::CTRL_ROWS),
            f_update_form: bit(&regmap::CTRL_UPDATE_FORM),
            f_irq_en: bit(&regmap::CTRL_IRQ_EN),
            f_gate_en: bit(&regmap::CTRL_GATE_EN),
            f_done: bit(&regmap::STATUS_DONE),
            m_ctrl_cfg: m(regmap::CTRL.access_mask(Access::Rw)),
            m_ctrl_held: m(regmap::CTRL_ROWS.mask() | regmap::CTRL_UPDATE_FORM.mask() | regmap::CTRL_GATE_EN.mask()),
            m_irq_en: m(regmap::CTRL_IRQ_EN.mask()),
            m_busy: m(regmap::STATUS_BUSY.mask()),
            m_done: m(regmap::STATUS_DONE.mask()),
            m_irq: m(regmap::STATUS_IRQ.mask()),
            m_paused: m(regmap::STATUS_PAUSED.mask()),
            m_err_w1c: m(regmap::ERROR.access_mask(Access::W1c)),
            m_saturated: m(regmap::ERROR_SATURATED.mask()),
            m_not_pd: m(regmap::ERROR_NOT_PD.mask()),
            m_acc_overflow: m(regmap::ERROR_ACC_OVERFLOW.mask()),
            m_bus_misuse: m(regmap::ERROR_BUS_MISUSE.mask()),
            a_xfer: Default::default(),
            a_reg: Default::default(),
            a_win: Default::default(),
            a_ok: Default::default(),
            d_completing: Default::default(),
            accept: Default::default(),
            eff_busy: Default::default(),
            d_wr: Default::default(),
            d_reg_wr: Default::default(),
            d_mem_wr: Default::default(),
            misuse_addr: Default::default(),
            misuse_mem: Default::default(),
            misuse_ctrl: Default::default(),
            ctrl_wr: Default::default(),
            w_rows: Default::default(),
            w_rows_ok: Default::default(),
            w_sp: Default::default(),
            w_su: Default::default(),
            w_ss: Default::default(),
            w_rs: Default::default(),
            w_start: Default::default(),
            w_multi: Default::default(),
            w_sr: Default::default(),
            soft_rst: Default::default(),
            ctrl_ok: Default::default(),
            held_change: Default::default(),
            start_ok: Default::default(),
            locked: Default::default(),
            resume_ok: Default::default(),
            resume_bad: Default::default(),
            clr_done: Default::default(),
            irq_now: Default::default(),
            err_wr: Default::default(),
            err_clr: Default::default(),
            e_sat: Default::default(),
            e_npd: Default::default(),
            e_acc: Default::default(),
            e_mis: Default::default(),
            npd_clearing: Default::default(),
            npd_held: Default::default(),
            st_busy: Default::default(),
            st_done: Default::default(),
            st_irq: Default::default(),
            st_paused: Default::default(),
            reg_rdata: Default::default(),
        })
    }
}

impl<const W: usize> Logic for AhbSlave<W> {
    /// The whole slave, as one RustHDL kernel (one `always @(*)` block in the Verilog).
    ///
    /// A rule the kernel keeps so that the RustHDL simulation (which re-runs the kernel until
    /// nothing changes) and the Verilog (one pass of blocking assignments) agree: every local
    /// is assigned (a default, then overrides) before it is read, and no local is read in its
    /// own assignment chain (no `x = x | m`), since the simulation would read the previous
    /// settle's value there. `tests/hw_ahb.rs` replays RustHDL traces in Icarus and Verilator.
    #[hdl_gen]
    fn update(&mut self) {
        dff_setup!(
            self,
            hclk,
            dp_state,
            dp_write,
            dp_mem,
            dp_addr,
            rd_void,
            ctrl,
            scratch,
            done_flag,
            pending,
            err_flags,
            pivot,
            cycles_q,
            sat_count_q,
            start_predict_q,
            start_update_q,
            start_step_q,
            resume_q,
            soft_reset_q
        );
        self.rd_ext.a.next = self.mem_rdata.val();
        self.pivot_place.a.next = self.pivot.q.val();

        // Address phase
        self.a_xfer.next =
            self.hsel.val() & self.hready.val() & ((self.htrans.val() == self.k_nonseq.val()) | (self.htrans.val() == self.k_seq.val()));
        self.a_reg.next = (self.haddr.val() == self.o_id.val())
            | (self.haddr.val() == self.o_config.val())
            | (self.haddr.val() == self.o_ctrl.val())
            | (self.haddr.val() == self.o_status.val())
            | (self.haddr.val() == self.o_error.val())
            | (self.haddr.val() == self.o_cycles.val())
            | (self.haddr.val() == self.o_sat_count.val())
            | (self.haddr.val() == self.o_scratch.val());
        self.a_win.next = (self.haddr.val() >= self.mem_first.val()) & (self.haddr.val() <= self.mem_last.val());
        self.a_ok.next = (self.hsize.val() == self.k_word.val())
            & (self.haddr.val().get_bits::<2>(0) == self.k_zero2.val())
            & (self.a_reg.val() | self.a_win.val());
        self.d_completing.next = (self.dp_state.q.val() == self.s_idle.val())
            | (self.dp_state.q.val() == self.s_okay.val())
            | (self.dp_state.q.val() == self.s_rd_data.val())
            | (self.dp_state.q.val() == self.s_err2.val());
        self.accept.next = self.d_completing.val() & self.a_xfer.val();
        self.misuse_addr.next = self.accept.val() & !self.a_ok.val();
        self.eff_busy.next = self.busy.val() | self.pending.q.val();

        // Data phase state
        if self.dp_state.q.val() == self.s_rd_wait.val() {
            self.dp_state.d.next = self.s_rd_data.val();
            self.rd_void.d.next = self.eff_busy.val();
        } else if self.dp_state.q.val() == self.s_err1.val() {
            self.dp_state.d.next = self.s_err2.val();
        } else if self.hready.val() {
            if self.a_xfer.val() {
                if self.a_ok.val() {
                    self.dp_write.d.next = self.hwrite.val();
                    self.dp_mem.d.next = self.a_win.val();
                    self.dp_addr.d.next = self.haddr.val();
                    if self.a_win.val() & !self.hwrite.val() {
                        self.dp_state.d.next = self.s_rd_wait.val();
                    } else {
                        self.dp_state.d.next = self.s_okay.val();
                    }
                } else {
                    self.dp_state.d.next = self.s_err1.val();
                }
            } else {
                self.dp_state.d.next = self.s_idle.val();
            }
        }
        self.hreadyout.next = !((self.dp_state.q.val() == self.s_rd_wait.val()) | (self.dp_state.q.val() == self.s_err1.val()));
        self.hresp.next = (self.dp_state.q.val() == self.s_err1.val()) | (self.dp_state.q.val() == self.s_err2.val());

        // Writes
        self.d_wr.next = (self.dp_state.q.val() == self.s_okay.val()) & self.hready.val() & self.dp_write.q.val();
        self.d_reg_wr.next = self.d_wr.val() & !self.dp_mem.q.val();
        self.d_mem_wr.next = self.d_wr.val() & self.dp_mem.q.val();
        self.mem_we.next = self.d_mem_wr.val() & !self.eff_busy.val();
        self.mem_re.next = (self.dp_state.q.val() == self.s_rd_wait.val()) & !self.eff_busy.val();
        self.mem_addr.next = self.dp_addr.q.val().get_bits::<MEM_ADDR_BITS>(2) - self.mem_first_word.val();
        self.mem_wdata.next = self.hwdata.val().get_bits::<W>(0);
        self.misuse_mem.next = (self.d_mem_wr.val() | (self.dp_state.q.val() == self.s_rd_wait.val())) & self.eff_busy.val();

        // CTRL
        self.ctrl_wr.next = self.d_reg_wr.val() & (self.dp_addr.q.val() == self.o_ctrl.val());
        self.w_rows.next = self.hwdata.val().get_bits::<ROWS_BITS>(self.f_rows.val().index());
        self.w_rows_ok.next = (self.w_rows.val() == self.k_rows_a.val()) | (self.w_rows.val() == self.k_rows_b.val());
        self.w_sp.next = self.hwdata.val().get_bit(self.f_start_predict.val().index());
        self.w_su.next = self.hwdata.val().get_bit(self.f_start_update.val().index());
        self.w_ss.next = self.hwdata.val().get_bit(self.f_start_step.val().index());
        self.w_rs.next = self.hwdata.val().get_bit(self.f_resume.val().index());
        self.w_start.next = self.w_sp.val() | self.w_su.val() | self.w_ss.val();
        self.w_multi.next = (self.w_sp.val() & self.w_su.val())
            | (self.w_sp.val() & self.w_ss.val())
            | (self.w_su.val() & self.w_ss.val())
            | (self.w_rs.val() & self.w_start.val());
        self.w_sr.next = self.hwdata.val().get_bit(self.f_soft_reset.val().index());
        self.soft_rst.next = self.ctrl_wr.val() & self.w_sr.val();
        self.ctrl_ok.next = self.ctrl_wr.val() & !self.w_sr.val() & self.w_rows_ok.val();
        self.held_change.next = (self.hwdata.val() & self.m_ctrl_held.val()) != (self.ctrl.q.val() & self.m_ctrl_held.val());
        // PAUSED as the core will see it: a soft reset on its way to the core (the registered
        // strobe) has ended the pause already.
        self.locked.next = self.eff_busy.val() | (self.paused.val() & !self.soft_reset_q.q.val());
        self.start_ok.next = self.ctrl_ok.val() & !self.locked.val() & self.w_start.val() & !self.w_multi.val();
        // RESUME: only while PAUSED (not BUSY), with the configuration unchanged.
        self.resume_bad.next = self.w_rs.val() & !(self.paused.val() & !self.soft_reset_q.q.val() & !self.eff_busy.val());
        self.resume_ok.next = self.ctrl_ok.val() & self.w_rs.val() & !self.resume_bad.val() & !self.w_multi.val() & !self.held_change.val();
        self.misuse_ctrl.next = self.ctrl_wr.val()
            & !self.w_sr.val()
            & (!self.w_rows_ok.val()
                | (self.locked.val() & (self.w_start.val() | self.held_change.val()))
                | self.resume_bad.val()
                | self.w_multi.val());
        if self.ctrl_ok.val() {
            if self.locked.val() {
                self.ctrl.d.next = (self.ctrl.q.val() & !self.m_irq_en.val()) | (self.hwdata.val() & self.m_irq_en.val());
            } else {
                self.ctrl.d.next = self.hwdata.val() & self.m_ctrl_cfg.val();
            }
        }
        self.start_predict_q.d.next = self.start_ok.val() & self.w_sp.val();
        self.start_update_q.d.next = self.start_ok.val() & self.w_su.val();
        self.start_step_q.d.next = self.start_ok.val() & self.w_ss.val();
        self.resume_q.d.next = self.resume_ok.val();
        self.soft_reset_q.d.next = self.soft_rst.val();
        self.start_predict.next = self.start_predict_q.q.val();
        self.start_update.next = self.start_update_q.q.val();
        self.start_step.next = self.start_step_q.q.val();
        self.resume.next = self.resume_q.q.val();
        self.soft_reset.next = self.soft_reset_q.q.val();
        self.rows.next = self.ctrl.q.val().get_bits::<ROWS_BITS>(self.f_rows.val().index());
        self.update_form.next = self.ctrl.q.val().get_bit(self.f_update_form.val().index());
        self.gate_en.next = self.ctrl.q.val().get_bit(self.f_gate_en.val().index());

        // STATUS
        self.clr_done.next =
            self.d_reg_wr.val() & (self.dp_addr.q.val() == self.o_status.val()) & self.hwdata.val().get_bit(self.f_done.val().index());
        self.done_flag.d.next = self.done.val() | (self.done_flag.q.val() & !(self.clr_done.val() | self.start_ok.val() | self.resume_ok.val()));
        self.pending.d.next = self.start_ok.val() | self.resume_ok.val() | (self.pending.q.val() & !(self.busy.val() | self.done.val()));
        self.irq_now.next = self.done_flag.q.val() & self.ctrl.q.val().get_bit(self.f_irq_en.val().index());
        self.irq.next = self.irq_now.val();

        // ERROR
        self.err_wr.next = self.d_reg_wr.val() & (self.dp_addr.q.val() == self.o_error.val());
        self.err_clr.next = self.k_zero32.val();
        if self.err_wr.val() {
            self.err_clr.next = self.hwdata.val() & self.m_err_w1c.val();
        }
        self.e_sat.next = self.k_zero32.val();
        if self.err_saturated.val() {
            self.e_sat.next = self.m_saturated.val();
        }
        self.e_npd.next = self.k_zero32.val();
        if self.err_not_pd.val() {
            self.e_npd.next = self.m_not_pd.val();
        }
        self.e_acc.next = self.k_zero32.val();
        if self.err_acc_overflow.val() {
            self.e_acc.next = self.m_acc_overflow.val();
        }
        self.e_mis.next = self.k_zero32.val();
        if self.misuse_addr.val() | self.misuse_mem.val() | self.misuse_ctrl.val() {
            self.e_mis.next = self.m_bus_misuse.val();
        }
        self.err_flags.d.next =
            (self.err_flags.q.val() & !self.err_clr.val()) | self.e_sat.val() | self.e_npd.val() | self.e_acc.val() | self.e_mis.val();
        self.npd_clearing.next = (self.err_clr.val() & self.m_not_pd.val()).any();
        self.npd_held.next = (self.err_flags.q.val() & self.m_not_pd.val()).any();
        if self.err_not_pd.val() & (!self.npd_held.val() | self.npd_clearing.val()) {
            self.pivot.d.next = self.npd_pivot.val();
        } else if self.npd_clearing.val() {
            self.pivot.d.next = self.k_zero_pivot.val();
        }

        // CYCLES, SAT_COUNT, SCRATCH
        if self.done.val() {
            self.cycles_q.d.next = self.cycles.val();
            self.sat_count_q.d.next = self.sat_count.val();
        }
        if self.d_reg_wr.val() & (self.dp_addr.q.val() == self.o_scratch.val()) {
            self.scratch.d.next = self.hwdata.val();
        }

        // Read data
        self.st_busy.next = self.k_zero32.val();
        if self.eff_busy.val() {
            self.st_busy.next = self.m_busy.val();
        }
        self.st_done.next = self.k_zero32.val();
        if self.done_flag.q.val() {
            self.st_done.next = self.m_done.val();
        }
        self.st_irq.next = self.k_zero32.val();
        if self.irq_now.val() {
            self.st_irq.next = self.m_irq.val();
        }
        self.st_paused.next = self.k_zero32.val();
        if self.paused.val() {
            self.st_paused.next = self.m_paused.val();
        }
        self.reg_rdata.next = self.k_zero32.val();
        if self.dp_addr.q.val() == self.o_id.val() {
            self.reg_rdata.next = self.k_id.val();
        } else if self.dp_addr.q.val() == self.o_config.val() {
            self.reg_rdata.next = self.k_config.val();
        } else if self.dp_addr.q.val() == self.o_ctrl.val() {
            self.reg_rdata.next = self.ctrl.q.val();
        } else if self.dp_addr.q.val() == self.o_status.val() {
            self.reg_rdata.next = self.st_busy.val() | self.st_done.val() | self.st_irq.val() | self.st_paused.val();
        } else if self.dp_addr.q.val() == self.o_error.val() {
            self.reg_rdata.next = self.err_flags.q.val() | self.pivot_place.y.val();
        } else if self.dp_addr.q.val() == self.o_cycles.val() {
            self.reg_rdata.next = self.cycles_q.q.val();
        } else if self.dp_addr.q.val() == self.o_sat_count.val() {
            self.reg_rdata.next = self.sat_count_q.q.val();
        } else if self.dp_addr.q.val() == self.o_scratch.val() {
            self.reg_rdata.next = self.scratch.q.val();
        }
        self.hrdata.next = self.k_zero32.val();
        if (self.dp_state.q.val() == self.s_okay.val()) & !self.dp_write.q.val() & !self.dp_mem.q.val() {
            self.hrdata.next = self.reg_rdata.val();
        }
        if (self.dp_state.q.val() == self.s_rd_data.val()) & !self.rd_void.q.val() {
            self.hrdata.next = self.rd_ext.y.val();
        }

        // Resets
        if self.soft_rst.val() | !self.hresetn.val() {
            self.ctrl.d.next = self.k_ctrl_reset.val();
            self.scratch.d.next = self.k_zero32.val();
            self.done_flag.d.next = false;
            self.pending.d.next = false;
            self.err_flags.d.next = self.k_zero32.val();
            self.pivot.d.next = self.k_zero_pivot.val();
            self.cycles_q.d.next = self.k_zero32.val();
            self.sat_count_q.d.next = self.k_zero32.val();
            self.start_predict_q.d.next = false;
            self.start_update_q.d.next = false;
            self.start_step_q.d.next = false;
            self.resume_q.d.next = false;
        }
        if !self.hresetn.val() {
            self.dp_state.d.next = self.s_idle.val();
            self.dp_write.d.next = false;
            self.dp_mem.d.next = false;
            self.dp_addr.d.next = self.k_zero_addr.val();
            self.rd_void.d.next = false;
            self.soft_reset_q.d.next = false;
        }
    }
}

impl<const W: usize> Clocked for AhbSlave<W> {
    fn clock_mut(&mut self) -> &mut Signal<In, Clock> {
        &mut self.hclk
    }
}

/// The top module's name for W-bit words: `qekf_ahb_wW`.
pub fn ahb_module_name(word_bits: u32) -> String {
    format!("qekf_ahb_w{word_bits}")
}

fn generate_at<const W: usize>(build: &Build) -> Result<Vec<(String, String)>, AhbError> {
    let name = ahb_module_name(W as u32);
    let mut slave = AhbSlave::<W>::new(build)?;
    slave.connect_all();
    let modules = super::verilog_modules(&slave, &name)?;
    Ok(modules
        .into_iter()
        .map(|(module, body)| {
            let text = format!(
                "// Generated by qekf::hw::ahb::generate_ahb_verilog (src/hw/ahb.rs) from qekf_core::regmap\n\
                 // for W = {}, {} lanes, {} memory words (CONFIG = 0x{:08X}); do not edit.\n{body}",
                build.word_bits,
                build.lanes,
                build.mem_words,
                build.config_word()
            );
            (format!("{module}.v"), text)
        })
        .collect())
}

/// The Verilog of the AHB slave for `build`: `(file name, text)`, one module per file, the top
/// ([`ahb_module_name`]) first.
pub fn generate_ahb_verilog(build: &Build) -> Result<Vec<(String, String)>, AhbError> {
    match build.word_bits {
        8 => generate_at::<8>(build),
        12 => generate_at::<12>(build),
        16 => generate_at::<16>(build),
        18 => generate_at::<18>(build),
        20 => generate_at::<20>(build),
        24 => generate_at::<24>(build),
        26 => generate_at::<26>(build),
        32 => generate_at::<32>(build),
        w => Err(AhbError::WordBits { build: w, circuit: None }),
    }
}

/// [`generate_ahb_verilog`] written into `dir` (created if missing); returns the paths written.
pub fn write_ahb_verilog(build: &Build, dir: &Path) -> Result<Vec<PathBuf>, AhbError> {
    let files = generate_ahb_verilog(build)?;
    std::fs::create_dir_all(dir).map_err(|e| AhbError::Io(format!("{}: {e}", dir.display())))?;
    let mut written = Vec::with_capacity(files.len());
    for (name, text) in files {
        let path = dir.join(name);
        std::fs::write(&path, text).map_err(|e| AhbError::Io(format!("{}: {e}", path.display())))?;
        written.push(path);
    }
    Ok(written)
}
