//! The coprocessor: the sequencer core around the MAC lane and the serial units, the matrix
//! memory, and the top with the AHB-Lite slave (GitHub issue #4, part 2).
//!
//! [`Core`] executes the microcode ROM of [`super::ucode`] (format and cycle model there) on
//! the matrix memory; [`CoprocTop`] = [`super::ahb::AhbSlave`] + [`Core`] + [`MatrixMem`]:
//! the whole coprocessor as the Cortex-M3 sees it, generated to `hdl/` as `qekf_coproc_wW`
//! ([`generate_coproc_verilog`]) with its ROM files `qekf_coproc_wW_{ops,terms}.hex`.
//!
//! # Blocks
//!
//! | block | what | FPGA resource |
//! | --- | --- | --- |
//! | [`MatrixMem`] (top) | 2,509 W-bit words, 2L copies written together: 2L reads per clock (operand pairs a, b of L lanes); the host port (the slave's) has it while the core is idle; a leading-zero count on pair 0's read port a | 2L simple dual-port block RAMs |
//! | [`OpRom`] `core.op_rom` | op headers, the shape table on its output, the exponent file and the scale shifts | block RAM + LUTs |
//! | [`TermFetch`] `core.fetch` | term words (L address pairs each), the write-back scoreboard and the operand flags | block RAM + LUTs |
//! | `core.lane` ([`super::mac::MacLane`]) | one MAC lane taking L products per clock (L terms of one dot) | DSP |
//! | `core.sqrt`, `core.recip` | the bit-serial units, W clocks each | LUTs |
//!
//! The sequencer (the `#[hdl_gen]` logic of [`Core`]) is a state machine: IDLE, RUN
//! (issue one lane command per clock, or read a serial op's operand), SX (register the operand,
//! its leading-zero count and the square root's shift), SY (start the serial unit, once it is free), SW (wait for it;
//! write back, or stop with NOT_PD and the pivot), DRAIN (wait for the last write-back, then
//! pulse `done`), PAUSE (the innovation gate, below). A five-stage shadow of the lane
//! pipeline (`fetch.d1..d5`: write enable and destination of each command in flight) is the
//! scoreboard: a command one of whose read addresses is being written stalls, nothing else
//! does. At L lanes the widths are const parameters (`Core<W, P, L, TB, LA, LW, S>`, the
//! defaults one lane); every part that depends on L (the term word's pairs, their hazards and
//! operand flags, the memory copies, the L products) is a leaf block with a `Verilog::Custom`
//! body and a Rust model, so the sequencer is the same at every L. The command entry points are constants selected by the start strobe, ROWS and
//! UPDATE_FORM. A step (`start_step`, CTRL.START_STEP) starts at the prediction's entry with
//! `chain` set: when the prediction's last op issues, the pointers load the update's entry in
//! the same clock and the core stays in RUN (no drain, no bubble), so CYCLES is the two
//! commands' clocks less the prediction's drain ([`super::ucode::step_cycle_model`]). `reset` (synchronous: HRESETn or CTRL.SOFT_RESET) returns the sequencer to
//! IDLE and drops every write in flight; all registers also have `initial` values.
//!
//! The innovation gate: with `gate_en` (CTRL.GATE_EN), the op taken while the ops-left counter
//! equals the command's `pause_left` (a constant table beside the entry points, loaded with
//! them, also at a step's chaining) sends the core to DRAIN with `pausing` set; when the drain
//! ends it pulses `done` and goes to PAUSE (a seventh state: not busy, so the memory is the
//! host's; `paused` high) instead of IDLE. There the pointers hold the next op and its term
//! word on the ROM outputs; `resume` (CTRL.RESUME) returns to RUN with the clock and saturation
//! counters cleared, a new segment ([`super::ucode`], "The innovation gate"). Without
//! `gate_en` nothing changes, clock for clock.
//!
//! The status ports follow the slave's contract (`src/hw/ahb.rs`): `busy` from the clock after
//! the start strobe to the last clock of the command, `done` the clock after; `err_*`
//! one-clock events; `cycles` (the busy clocks) and `sat_count` of the command, latched by the
//! slave on `done`.
//!
//! RustHDL puts each block's logic into one `always @(*)`; so that Verilator sees no false
//! combinational loop, every leaf the sequencer reads is registered or combinational on its
//! own registers only, and the top's wiring is one statement per wire.

use std::path::{Path, PathBuf};

use qekf_core::memmap::MemMap;
use qekf_core::regmap::Build;
use rust_hdl::prelude::*;

use super::ahb::{AhbError, AhbSlave, ADDR_BITS, PIVOT_BITS, ROWS_BITS};
use super::bits::{from_bits, to_bits};
use super::mac::{MacCmd, MacLane, CMD_BITS, RSHIFT_BITS, SHIFT_BITS};
use super::recip::RecipUnit;
use super::sqrt::{SqrtUnit, E_BITS};
use super::ucode::{
    self, UcodeImage, EXP_BITS, MEM_ADDR_BITS, OP_BITS, OP_PTR_BITS, SHAPE_BITS, SHAPE_INDEX_BITS,
    TERM_PTR_BITS,
};
use super::fetch::TermFetch;
use super::{Clocked, HwError};

/// The top's pins ([`super::ahb_pins`]), also reachable here, beside [`build_top`].
pub use super::ahb_pins::{AhbIn, AhbOut, AhbPins};

/// Word widths the coprocessor top is built for (each is a monomorphised circuit).
pub const COPROC_WORD_BITS: [u32; 5] = [16, 18, 24, 26, 32];

/// The default build: the sweep's smallest sufficient word length.
pub const DEFAULT_WORD_BITS: u32 = 26;

/// The (W, L) builds of the coprocessor top (each a monomorphised circuit): every word width
/// at one lane, the default width at 2, 4 and 8 lanes.
pub const COPROC_BUILDS: [(u32, u32); 8] = [(16, 1), (18, 1), (24, 1), (26, 1), (32, 1), (26, 2), (26, 4), (26, 8)];

// ---------------------------------------------------------------------------------------------
// Leaf blocks
// ---------------------------------------------------------------------------------------------

/// The matrix memory: `words` W-bit words in 2L copies written together (`we`, `waddr`,
/// `wdata`), each with a registered read port: operand pair j reads `raddr_a`, `raddr_b`
/// field j (12 bits at `[12j + 11 : 12j]`) into `rdata_a`, `rdata_b` field j (W bits) on the
/// next clock, held while `re_a` / `re_b` is low. Pair 0's a reads `own_addr` instead when
/// `own` is high (an in-place update's addend: the header's dst). Reads return the word
/// before a write in the same clock. 2L simple dual-port block RAMs. While `core_sel` is low
/// the host port (`host_*`: the slave's memory port) has the write port and pair 0's read
/// port a; `host_rdata` is its word.
#[derive(LogicBlock)]
pub struct MatrixMem<const W: usize, const L: usize = 1, const LA: usize = MEM_ADDR_BITS, const LW: usize = W> {
    pub clock: Signal<In, Clock>,
    pub core_sel: Signal<In, Bit>,
    pub host_addr: Signal<In, Bits<MEM_ADDR_BITS>>,
    pub host_wdata: Signal<In, Bits<W>>,
    pub host_we: Signal<In, Bit>,
    pub host_re: Signal<In, Bit>,
    pub host_rdata: Signal<Out, Bits<W>>,
    pub we: Signal<In, Bit>,
    pub waddr: Signal<In, Bits<MEM_ADDR_BITS>>,
    pub wdata: Signal<In, Bits<W>>,
    pub re_a: Signal<In, Bit>,
    pub raddr_a: Signal<In, Bits<LA>>,
    pub own: Signal<In, Bit>,
    pub own_addr: Signal<In, Bits<MEM_ADDR_BITS>>,
    pub rdata_a: Signal<Out, Bits<LW>>,
    pub re_b: Signal<In, Bit>,
    pub raddr_b: Signal<In, Bits<LA>>,
    pub rdata_b: Signal<Out, Bits<LW>>,
    /// Leading zeros of pair 0's `rdata_a` (W for 0): the reciprocal's normalising exponent.
    pub lzc_a: Signal<Out, Bits<E_BITS>>,
    _words: Vec<u64>,
    /// The words on read ports a and b of each pair.
    _rdata: (Vec<u64>, Vec<u64>),
    _outputs_set: bool,
}

impl<const W: usize, const L: usize, const LA: usize, const LW: usize> MatrixMem<W, L, LA, LW> {
    pub fn new(words: usize) -> Self {
        assert!(words <= 1 << MEM_ADDR_BITS && W <= 64);
        assert!(LA == MEM_ADDR_BITS * L && LW == W * L && LA <= 128, "MatrixMem<W, L, LA, LW> needs LA = 12 L, LW = W L");
        MatrixMem {
            clock: Default::default(),
            core_sel: Default::default(),
            host_addr: Default::default(),
            host_wdata: Default::default(),
            host_we: Default::default(),
            host_re: Default::default(),
            host_rdata: Default::default(),
            we: Default::default(),
            waddr: Default::default(),
            wdata: Default::default(),
            re_a: Default::default(),
            raddr_a: Default::default(),
            own: Default::default(),
            own_addr: Default::default(),
            rdata_a: Default::default(),
            re_b: Default::default(),
            raddr_b: Default::default(),
            rdata_b: Default::default(),
            lzc_a: Default::default(),
            _words: vec![0; words],
            _rdata: (vec![0; L], vec![0; L]),
            _outputs_set: false,
        }
    }

    /// The memory contents (a simulation probe; the bus is the way in).
    pub fn words(&self) -> &[u64] {
        &self._words
    }
}

/// Leading zeros of a W-bit word (W for 0).
fn leading_zeros(x: u64, w: usize) -> u64 {
    if x == 0 {
        w as u64
    } else {
        (x.leading_zeros() - (64 - w as u32)) as u64
    }
}

impl<const W: usize, const L: usize, const LA: usize, const LW: usize> Logic for MatrixMem<W, L, LA, LW> {
    fn update(&mut self) {
        // The outputs are the read registers and functions of them: recompute them only on an
        // edge, and once at the start.
        let edge = self.clock.pos_edge();
        if !edge && self._outputs_set {
            return;
        }
        self._outputs_set = true;
        if edge {
            let words = &self._words;
            let rd = |a: u128| words.get(a as usize).copied().unwrap_or(0);
            let field = |v: u128, j: usize| (v >> (MEM_ADDR_BITS * j)) & 0xFFF;
            let core = self.core_sel.val();
            let (ra, rb) = (from_bits(self.raddr_a.val()), from_bits(self.raddr_b.val()));
            let a0 = if !core {
                from_bits(self.host_addr.val())
            } else if self.own.val() {
                from_bits(self.own_addr.val())
            } else {
                field(ra, 0)
            };
            let re_a = if core { self.re_a.val() } else { self.host_re.val() };
            let (we, waddr, wdata) = if core {
                (self.we.val(), self.waddr.val(), self.wdata.val())
            } else {
                (
                    self.host_we.val(),
                    self.host_addr.val(),
                    self.host_wdata.val(),
                )
            };
            let (mut da, mut db) = std::mem::take(&mut self._rdata);
            if re_a {
                da[0] = rd(a0);
                for (j, d) in da.iter_mut().enumerate().skip(1) {
                    *d = rd(field(ra, j));
                }
            }
            if self.re_b.val() {
                for (j, d) in db.iter_mut().enumerate() {
                    *d = rd(field(rb, j));
                }
            }
            self._rdata = (da, db);
            if we {
                if let Some(w) = self._words.get_mut(waddr.index()) {
                    *w = wdata.to_u64();
                }
            }
        }
        let (da, db) = &self._rdata;
        let a0 = da[0];
        self.rdata_a.next = super::bits::pack(da.iter().map(|&w| w as u128), W);
        self.rdata_b.next = super::bits::pack(db.iter().map(|&w| w as u128), W);
        self.host_rdata.next = to_bits(a0 as u128);
        self.lzc_a.next = leading_zeros(a0, W).into();
    }

    fn connect(&mut self) {
        self.host_rdata.connect();
        self.rdata_a.connect();
        self.rdata_b.connect();
        self.lzc_a.connect();
    }

    fn hdl(&self) -> Verilog {
        let n = self._words.len();
        let (wm1, nm1, am1) = (W - 1, n - 1, MEM_ADDR_BITS - 1);
        let mut decl = String::new();
        let mut init = String::new();
        let mut writes = String::new();
        let mut reads = String::new();
        for j in 0..L {
            for x in ["a", "b"] {
                decl += &format!("reg [{wm1}:0] bank_{x}{j} [0:{nm1}];\n");
                init += &format!("      bank_{x}{j}[i] = {W}'d0;\n");
                writes += &format!("      bank_{x}{j}[w_addr] <= w_data;\n");
            }
            let (hi, lo) = (W * j + W - 1, W * j);
            let (ahi, alo) = (MEM_ADDR_BITS * j + am1, MEM_ADDR_BITS * j);
            let a_addr = if j == 0 { "a0_addr".to_string() } else { format!("raddr_a[{ahi}:{alo}]") };
            reads += &format!(
                "   if (a_re) rdata_a[{hi}:{lo}] <= bank_a{j}[{a_addr}];\n   if (re_b) rdata_b[{hi}:{lo}] <= bank_b{j}[raddr_b[{ahi}:{alo}]];\n"
            );
        }
        Verilog::Custom(format!(
            "\
// Matrix memory (src/hw/coproc.rs): {n} x {W} bits, {copies} copies written together, one read
// port each (read-before-write): {L} operand pair(s) per clock. {copies} simple dual-port block
// RAMs. The host port has the write port and pair 0's read port a while core_sel is low.
{decl}integer i;
initial begin
   for (i = 0; i < {n}; i = i + 1) begin
{init}   end
   rdata_a = {LW}'d0;
   rdata_b = {LW}'d0;
end
wire a_re = core_sel ? re_a : host_re;
wire [{am1}:0] a0_addr = !core_sel ? host_addr : (own ? own_addr : raddr_a[{am1}:0]);
wire w_en = core_sel ? we : host_we;
wire [{am1}:0] w_addr = core_sel ? waddr : host_addr;
wire [{wm1}:0] w_data = core_sel ? wdata : host_wdata;
always @(posedge clock) begin
   if (w_en) begin
{writes}   end
{reads}end
wire [{wm1}:0] rdata_a0 = rdata_a[{wm1}:0];
always @(*) host_rdata = rdata_a0;
{lzc}",
            copies = 2 * L,
            lzc = lzc_verilog(W, "rdata_a0", "lzc_a", E_BITS),
        ))
    }
}

/// `n` = leading zeros of the W-bit `x` (W for 0), as a priority chain.
fn lzc_verilog(w: usize, x: &str, n: &str, bits: usize) -> String {
    let mut s = String::from("always @(*) begin\n");
    for i in 0..w {
        let kw = if i == 0 { "if" } else { "else if" };
        s += &format!("   {kw} ({x}[{}]) {n} = {bits}'d{i};\n", w - 1 - i);
    }
    s + &format!("   else {n} = {bits}'d{w};\nend")
}

/// The op ROM with what hangs off its output: the fields of header `addr` of the previous
/// clock (registered read, `$readmemh`; `kind`, `n`, `first`, `sub`, `dst` as in
/// [`super::ucode`]), `shape` = the shape table at the header's shape index,
/// and the exponent file (written at the clock edge: `exp_we`, `exp_waddr`, `exp_wdata` = b)
/// with the scale shifts of the header's slot: `s = c + b` (c = `shape[9:0]`), `scale_psh =
/// -s` if s < 0, else `scale_rsh = s` (both clamped to their ports; the encoder keeps s in
/// range). Everything here is combinational on registers, so the sequencer reads it without
/// a combinational path back to its own outputs.
#[derive(LogicBlock)]
pub struct OpRom {
    pub clock: Signal<In, Clock>,
    pub addr: Signal<In, Bits<OP_PTR_BITS>>,
    pub exp_we: Signal<In, Bit>,
    pub exp_waddr: Signal<In, Bits<4>>,
    pub exp_wdata: Signal<In, Bits<EXP_BITS>>,
    pub kind: Signal<Out, Bits<2>>,
    pub n: Signal<Out, Bits<4>>,
    pub first: Signal<Out, Bits<2>>,
    pub sub: Signal<Out, Bit>,
    pub dst: Signal<Out, Bits<MEM_ADDR_BITS>>,
    pub shape: Signal<Out, Bits<SHAPE_BITS>>,
    pub scale_psh: Signal<Out, Bits<SHIFT_BITS>>,
    pub scale_rsh: Signal<Out, Bits<RSHIFT_BITS>>,
    _rom: Vec<u64>,
    _shapes: Vec<u64>,
    _exp: [u64; 16],
    _dout: u64,
    _file: String,
}

impl OpRom {
    pub fn new(image: &UcodeImage, file: &str) -> Self {
        assert!(image.ops.len() <= 1 << OP_PTR_BITS && image.shapes.len() <= 1 << SHAPE_INDEX_BITS);
        OpRom {
            clock: Default::default(),
            addr: Default::default(),
            exp_we: Default::default(),
            exp_waddr: Default::default(),
            exp_wdata: Default::default(),
            kind: Default::default(),
            n: Default::default(),
            first: Default::default(),
            sub: Default::default(),
            dst: Default::default(),
            shape: Default::default(),
            scale_psh: Default::default(),
            scale_rsh: Default::default(),
            _rom: image.ops.iter().map(|&w| w as u64).collect(),
            _shapes: image.shapes.iter().map(|&w| w as u64).collect(),
            _exp: [0; 16],
            _dout: 0,
            _file: file.into(),
        }
    }
}

/// The scale shifts `(psh, rsh)` of `s = c + b` at the Verilog's 10-bit widths.
fn scale_ports(c10: u64, b: u64) -> (u64, u64) {
    let s = (c10 + b) & 0x3FF;
    let ns = (0x400 - s) & 0x3FF;
    if s >> 9 == 1 {
        (if ns >> 6 != 0 { 63 } else { ns & 63 }, 0)
    } else {
        (0, if s >> 7 != 0 { 127 } else { s })
    }
}

impl Logic for OpRom {
    fn update(&mut self) {
        if self.clock.pos_edge() {
            self._dout = self._rom.get(self.addr.val().index()).copied().unwrap_or(0);
            if self.exp_we.val() {
                self._exp[self.exp_waddr.val().index()] = self.exp_wdata.val().to_u64();
            }
        }
        let h = self._dout;
        let shape = self
            ._shapes
            .get(((h >> 9) & 0x1F) as usize)
            .copied()
            .unwrap_or(0);
        let (psh, rsh) = scale_ports(shape & 0x3FF, self._exp[((h >> 2) & 0xF) as usize]);
        self.kind.next = (h & 3).into();
        self.n.next = ((h >> 2) & 0xF).into();
        self.first.next = ((h >> 6) & 3).into();
        self.sub.next = (h >> 8) & 1 == 1;
        self.dst.next = ((h >> 14) & 0xFFF).into();
        self.shape.next = shape.into();
        self.scale_psh.next = psh.into();
        self.scale_rsh.next = rsh.into();
    }

    fn connect(&mut self) {
        self.kind.connect();
        self.n.connect();
        self.first.connect();
        self.sub.connect();
        self.dst.connect();
        self.shape.connect();
        self.scale_psh.connect();
        self.scale_rsh.connect();
    }

    fn hdl(&self) -> Verilog {
        let mut cases = String::new();
        for (i, v) in self._shapes.iter().enumerate() {
            cases += &format!("      5'd{i}: shape = {SHAPE_BITS}'h{v:x};\n");
        }
        if self._shapes.len() < 1 << SHAPE_INDEX_BITS {
            cases += &format!("      default: shape = {SHAPE_BITS}'h0;\n");
        }
        let init: String = (0..16)
            .map(|i| format!("   e[{i}] = {EXP_BITS}'d0;\n"))
            .collect();
        Verilog::Custom(format!(
            "\
// Op ROM (src/hw/ucode.rs): {n} x {OP_BITS} bits from {file}, registered read; the shape
// table on its output; the exponent file and the scale shifts of the header's slot.
reg [{om1}:0] rom [0:{nm1}];
reg [{om1}:0] dout;
reg [{em1}:0] e [0:15];
initial begin
   $readmemh(\"{file}\", rom);
   dout = {OP_BITS}'d0;
{init}end
always @(posedge clock) begin
   dout <= rom[addr];
   if (exp_we) e[exp_waddr] <= exp_wdata;
end
always @(*) begin
   kind = dout[1:0];
   n = dout[5:2];
   first = dout[7:6];
   sub = dout[8];
   dst = dout[25:14];
end
always @(*) begin
   case (dout[13:9])
{cases}   endcase
end
wire [{em1}:0] s = shape[{em1}:0] + e[dout[5:2]];
wire [{em1}:0] ns = {EXP_BITS}'d0 - s;
always @(*) begin
   if (s[{em1}]) begin
      scale_psh = (ns[{em1}:6] != {hi}'d0) ? 6'd63 : ns[5:0];
      scale_rsh = 7'd0;
   end else begin
      scale_psh = 6'd0;
      scale_rsh = (s[{em2}:7] != {hi2}'d0) ? 7'd127 : s[6:0];
   end
end",
            n = self._rom.len(),
            nm1 = self._rom.len() - 1,
            om1 = OP_BITS - 1,
            em1 = EXP_BITS - 1,
            em2 = EXP_BITS - 2,
            hi = EXP_BITS - 6,
            hi2 = EXP_BITS - 8,
            file = self._file,
        ))
    }
}

// ---------------------------------------------------------------------------------------------
// The core
// ---------------------------------------------------------------------------------------------

/// Sequencer states (the `s_*` constants).
const S_IDLE: u64 = 0;
const S_RUN: u64 = 1;
const S_SX: u64 = 2;
const S_SW: u64 = 3;
const S_DRAIN: u64 = 4;
const S_SY: u64 = 5;
/// Stopped at the innovation gate: not busy (the memory is the host's), waiting for `resume`.
const S_PAUSE: u64 = 6;

fn k<const N: usize>(v: u64) -> Constant<Bits<N>> {
    Constant::new(v.into())
}

/// The sequencer core for W-bit words (P = 2W) and L MAC lanes (operand pairs per lane
/// command: TB = [`ucode::term_bits`], LA = 12 L, LW = W L, S = [`super::mac::product_sum_bits`];
/// the defaults are the one-lane core). See the module doc.
#[derive(LogicBlock)]
pub struct Core<
    const W: usize,
    const P: usize,
    const L: usize = 1,
    const TB: usize = { ucode::TERM_BITS },
    const LA: usize = MEM_ADDR_BITS,
    const LW: usize = W,
    const S: usize = P,
> {
    pub clock: Signal<In, Clock>,
    pub reset: Signal<In, Bit>,
    // The matrix memory's core port (the memory owns it while `busy`)
    pub mem_we: Signal<Out, Bit>,
    pub mem_waddr: Signal<Out, Bits<MEM_ADDR_BITS>>,
    pub mem_wdata: Signal<Out, Bits<W>>,
    pub mem_re_a: Signal<Out, Bit>,
    pub mem_raddr_a: Signal<Out, Bits<LA>>,
    /// Pair 0's a reads `mem_own_addr` (the header's dst: an in-place update's addend).
    pub mem_own: Signal<Out, Bit>,
    pub mem_own_addr: Signal<Out, Bits<MEM_ADDR_BITS>>,
    pub mem_re_b: Signal<Out, Bit>,
    pub mem_raddr_b: Signal<Out, Bits<LA>>,
    pub mem_rdata_a: Signal<In, Bits<LW>>,
    pub mem_rdata_b: Signal<In, Bits<LW>>,
    pub mem_lzc_a: Signal<In, Bits<E_BITS>>,
    // Commands
    pub start_predict: Signal<In, Bit>,
    pub start_update: Signal<In, Bit>,
    /// The prediction, then the update (one command).
    pub start_step: Signal<In, Bit>,
    pub rows: Signal<In, Bits<ROWS_BITS>>,
    pub update_form: Signal<In, Bit>,
    /// An update pauses after its innovation phase (constant while busy or paused).
    pub gate_en: Signal<In, Bit>,
    /// Continue a paused command.
    pub resume: Signal<In, Bit>,
    // Status
    pub busy: Signal<Out, Bit>,
    /// Paused at the innovation gate (never with `busy`).
    pub paused: Signal<Out, Bit>,
    pub done: Signal<Out, Bit>,
    pub err_saturated: Signal<Out, Bit>,
    pub err_not_pd: Signal<Out, Bit>,
    pub err_acc_overflow: Signal<Out, Bit>,
    pub npd_pivot: Signal<Out, Bits<PIVOT_BITS>>,
    pub cycles: Signal<Out, Bits<32>>,
    pub sat_count: Signal<Out, Bits<32>>,
    // Blocks
    pub lane: MacLane<W, P, L, LW, S>,
    pub sqrt: SqrtUnit<W>,
    pub recip: RecipUnit<W>,
    pub op_rom: OpRom,
    pub fetch: TermFetch<TB, L, LA>,
    // Sequencer registers
    state: DFF<Bits<3>>,
    op_p: DFF<Bits<OP_PTR_BITS>>,
    tp: DFF<Bits<TERM_PTR_BITS>>,
    ops_left: DFF<Bits<OP_PTR_BITS>>,
    k: DFF<Bits<4>>,
    op_jat: DFF<Bits<OP_PTR_BITS>>,
    op_jto: DFF<Bits<OP_PTR_BITS>>,
    t_jat: DFF<Bits<TERM_PTR_BITS>>,
    t_jto: DFF<Bits<TERM_PTR_BITS>>,
    // The X stage (operands reach the lane)
    x_cmd: DFF<Bits<CMD_BITS>>,
    x_shift: DFF<Bits<SHIFT_BITS>>,
    x_last: DFF<Bit>,
    x_rshift: DFF<Bits<RSHIFT_BITS>>,
    // (The writes in flight, the scoreboard, and the operand flags are in `fetch`.)
    tmp: DFF<Bits<W>>,
    // A serial op's operand and its leading zeros, registered (SX) before the unit starts (SY).
    ser_x: DFF<Bits<W>>,
    ser_lzc: DFF<Bits<E_BITS>>,
    ser_e: DFF<Bits<E_BITS>>,
    cyc: DFF<Bits<32>>,
    satc: DFF<Bits<32>>,
    done_r: DFF<Bit>,
    // A step: the update follows when the prediction's last op issues.
    chain: DFF<Bit>,
    // The innovation gate: the ops-left value whose op is the last before the pause (0: none),
    // and a drain that ends in the pause.
    pause_left: DFF<Bits<OP_PTR_BITS>>,
    pausing: DFF<Bit>,
    // Constants
    s_idle: Constant<Bits<3>>,
    s_run: Constant<Bits<3>>,
    s_sx: Constant<Bits<3>>,
    s_sw: Constant<Bits<3>>,
    s_drain: Constant<Bits<3>>,
    s_sy: Constant<Bits<3>>,
    s_pause: Constant<Bits<3>>,
    k_dot: Constant<Bits<2>>,
    k_sqrt: Constant<Bits<2>>,
    k_recip: Constant<Bits<2>>,
    k_scale: Constant<Bits<2>>,
    f_load: Constant<Bits<2>>,
    f_clear: Constant<Bits<2>>,
    f_load_dst: Constant<Bits<2>>,
    c_nop: Constant<Bits<CMD_BITS>>,
    c_clear: Constant<Bits<CMD_BITS>>,
    c_load: Constant<Bits<CMD_BITS>>,
    c_mac: Constant<Bits<CMD_BITS>>,
    c_msub: Constant<Bits<CMD_BITS>>,
    c_mul: Constant<Bits<CMD_BITS>>,
    k_tmp: Constant<Bits<MEM_ADDR_BITS>>,
    k_rows_full: Constant<Bits<ROWS_BITS>>,
    k_zero4: Constant<Bits<4>>,
    k_one4: Constant<Bits<4>>,
    k_one_op: Constant<Bits<OP_PTR_BITS>>,
    k_one_t: Constant<Bits<TERM_PTR_BITS>>,
    k_zero32: Constant<Bits<32>>,
    k_one32: Constant<Bits<32>>,
    k_zero_w: Constant<Bits<W>>,
    k_max_w: Constant<Bits<W>>,
    k_recip_e: Constant<Bits<E_BITS>>,
    k_w10: Constant<Bits<E_BITS>>,
    nearest: Constant<Bit>,
    // The command entry points (`CommandEntry::op_word`, `term_word`), by command index.
    k_ops0: Constant<Bits<{ ucode::CMD_OP_BITS }>>,
    k_ops1: Constant<Bits<{ ucode::CMD_OP_BITS }>>,
    k_ops2: Constant<Bits<{ ucode::CMD_OP_BITS }>>,
    k_ops3: Constant<Bits<{ ucode::CMD_OP_BITS }>>,
    k_ops4: Constant<Bits<{ ucode::CMD_OP_BITS }>>,
    k_terms0: Constant<Bits<{ ucode::CMD_TERM_BITS }>>,
    k_terms1: Constant<Bits<{ ucode::CMD_TERM_BITS }>>,
    k_terms2: Constant<Bits<{ ucode::CMD_TERM_BITS }>>,
    k_terms3: Constant<Bits<{ ucode::CMD_TERM_BITS }>>,
    k_terms4: Constant<Bits<{ ucode::CMD_TERM_BITS }>>,
    // `CommandEntry::pause_left`, by command index.
    k_pause0: Constant<Bits<OP_PTR_BITS>>,
    k_pause1: Constant<Bits<OP_PTR_BITS>>,
    k_pause2: Constant<Bits<OP_PTR_BITS>>,
    k_pause3: Constant<Bits<OP_PTR_BITS>>,
    k_pause4: Constant<Bits<OP_PTR_BITS>>,
    // Combinational
    h_kind: Signal<Local, Bits<2>>,
    h_n: Signal<Local, Bits<4>>,
    h_first: Signal<Local, Bits<2>>,
    h_sub: Signal<Local, Bit>,
    h_dst: Signal<Local, Bits<MEM_ADDR_BITS>>,
    t_a: Signal<Local, Bits<MEM_ADDR_BITS>>,
    // Read address a: the term word's, or the header's dst for a `Load` of dst.
    ra: Signal<Local, Bits<MEM_ADDR_BITS>>,
    own_load: Signal<Local, Bit>,
    sh: Signal<Local, Bits<SHAPE_BITS>>,
    is_dot: Signal<Local, Bit>,
    is_scale: Signal<Local, Bit>,
    is_sqrt: Signal<Local, Bit>,
    is_serial: Signal<Local, Bit>,
    k0: Signal<Local, Bit>,
    k_next: Signal<Local, Bits<4>>,
    cmd: Signal<Local, Bits<CMD_BITS>>,
    shift: Signal<Local, Bits<SHIFT_BITS>>,
    rshift: Signal<Local, Bits<RSHIFT_BITS>>,
    last_cmd: Signal<Local, Bit>,
    uses_a: Signal<Local, Bit>,
    uses_b: Signal<Local, Bit>,
    haz_a: Signal<Local, Bit>,
    in_run: Signal<Local, Bit>,
    go: Signal<Local, Bit>,
    issue: Signal<Local, Bit>,
    op_take: Signal<Local, Bit>,
    op_succ: Signal<Local, Bits<OP_PTR_BITS>>,
    t_succ: Signal<Local, Bits<TERM_PTR_BITS>>,
    opnd_a: Signal<Local, Bits<W>>,
    rc_e: Signal<Local, Bits<E_BITS>>,
    rc_b: Signal<Local, Bits<E_BITS>>,
    unit_busy: Signal<Local, Bit>,
    root_u: Signal<Local, Bits<W>>,
    ser_done: Signal<Local, Bit>,
    ser_val: Signal<Local, Bits<W>>,
    ser_sat: Signal<Local, Bit>,
    ser_npd: Signal<Local, Bit>,
    ser_wb: Signal<Local, Bit>,
    ser_ok: Signal<Local, Bit>,
    wb_val: Signal<Local, Bits<W>>,
    wb_lane: Signal<Local, Bit>,
    pipe_busy: Signal<Local, Bit>,
    busy_now: Signal<Local, Bit>,
    start: Signal<Local, Bit>,
    e_op: Signal<Local, Bits<{ ucode::CMD_OP_BITS }>>,
    e_term: Signal<Local, Bits<{ ucode::CMD_TERM_BITS }>>,
    chain_go: Signal<Local, Bit>,
    start_now: Signal<Local, Bit>,
    e_pause: Signal<Local, Bits<OP_PTR_BITS>>,
    in_pause: Signal<Local, Bit>,
    resume_now: Signal<Local, Bit>,
}

impl<const W: usize, const P: usize, const L: usize, const TB: usize, const LA: usize, const LW: usize, const S: usize>
    Core<W, P, L, TB, LA, LW, S>
{
    /// The core running `image` (whose word length must be W, its lanes L); `file_stem` names
    /// the ROM files its Verilog reads (`{file_stem}_ops.hex`, `{file_stem}_terms.hex`).
    pub fn new(image: &UcodeImage, file_stem: &str) -> Result<Self, HwError> {
        if image.word_bits != W as u32 || P != 2 * W {
            return Err(HwError::WordBits {
                word_bits: image.word_bits,
                supported: super::WordSet::OneOf(&[W as u32]),
            });
        }
        if image.lanes != L as u32 {
            return Err(HwError::Lanes {
                lanes: image.lanes,
                supported: super::WordSet::OneOf(&[L as u32]),
            });
        }
        let c = |m: MacCmd| k::<CMD_BITS>(m.code() as u64);
        Ok(Core {
            clock: Default::default(),
            reset: Default::default(),
            mem_we: Default::default(),
            mem_waddr: Default::default(),
            mem_wdata: Default::default(),
            mem_re_a: Default::default(),
            mem_raddr_a: Default::default(),
            mem_own: Default::default(),
            mem_own_addr: Default::default(),
            mem_re_b: Default::default(),
            mem_raddr_b: Default::default(),
            mem_rdata_a: Default::default(),
            mem_rdata_b: Default::default(),
            mem_lzc_a: Default::default(),
            start_predict: Default::default(),
            start_update: Default::default(),
            start_step: Default::default(),
            rows: Default::default(),
            update_form: Default::default(),
            gate_en: Default::default(),
            resume: Default::default(),
            busy: Default::default(),
            paused: Default::default(),
            done: Default::default(),
            err_saturated: Default::default(),
            err_not_pd: Default::default(),
            err_acc_overflow: Default::default(),
            npd_pivot: Default::default(),
            cycles: Default::default(),
            sat_count: Default::default(),
            lane: MacLane::new(image.acc_bits)?,
            sqrt: SqrtUnit::new()?,
            recip: RecipUnit::new()?,
            op_rom: OpRom::new(image, &format!("{file_stem}_ops.hex")),
            fetch: TermFetch::new(&image.terms, &format!("{file_stem}_terms.hex")),
            state: Default::default(),
            op_p: Default::default(),
            tp: Default::default(),
            ops_left: Default::default(),
            k: Default::default(),
            op_jat: Default::default(),
            op_jto: Default::default(),
            t_jat: Default::default(),
            t_jto: Default::default(),
            x_cmd: Default::default(),
            x_shift: Default::default(),
            x_last: Default::default(),
            x_rshift: Default::default(),
            tmp: Default::default(),
            ser_x: Default::default(),
            ser_lzc: Default::default(),
            ser_e: Default::default(),
            cyc: Default::default(),
            satc: Default::default(),
            done_r: Default::default(),
            s_idle: k(S_IDLE),
            s_run: k(S_RUN),
            s_sx: k(S_SX),
            s_sw: k(S_SW),
            s_drain: k(S_DRAIN),
            s_sy: k(S_SY),
            s_pause: k(S_PAUSE),
            k_dot: k(ucode::KIND_DOT as u64),
            k_sqrt: k(ucode::KIND_SQRT as u64),
            k_recip: k(ucode::KIND_RECIP as u64),
            k_scale: k(ucode::KIND_SCALE as u64),
            f_load: k(ucode::FIRST_LOAD as u64),
            f_clear: k(ucode::FIRST_CLEAR as u64),
            f_load_dst: k(ucode::FIRST_LOAD_DST as u64),
            c_nop: c(MacCmd::Nop),
            c_clear: c(MacCmd::Clear),
            c_load: c(MacCmd::Load),
            c_mac: c(MacCmd::Mac),
            c_msub: c(MacCmd::Msub),
            c_mul: c(MacCmd::Mul),
            k_tmp: k(ucode::TMP_FIELD as u64),
            k_rows_full: k(qekf_core::regmap::ROWS_FULL as u64),
            k_zero4: k(0),
            k_one4: k(1),
            k_one_op: k(1),
            k_one_t: k(1),
            k_zero32: k(0),
            k_one32: k(1),
            k_zero_w: k(0),
            k_max_w: k((1 << (W - 1)) - 1),
            k_recip_e: k(2 * W as u64 - 3),
            k_w10: k(W as u64),
            nearest: Constant::new(image.rounding == qekf_core::qformat::Rounding::Nearest),
            k_ops0: k(image.commands[0].op_word()),
            k_ops1: k(image.commands[1].op_word()),
            k_ops2: k(image.commands[2].op_word()),
            k_ops3: k(image.commands[3].op_word()),
            k_ops4: k(image.commands[4].op_word()),
            k_terms0: k(image.commands[0].term_word()),
            k_terms1: k(image.commands[1].term_word()),
            k_terms2: k(image.commands[2].term_word()),
            k_terms3: k(image.commands[3].term_word()),
            k_terms4: k(image.commands[4].term_word()),
            k_pause0: k(image.commands[0].pause_left as u64),
            k_pause1: k(image.commands[1].pause_left as u64),
            k_pause2: k(image.commands[2].pause_left as u64),
            k_pause3: k(image.commands[3].pause_left as u64),
            k_pause4: k(image.commands[4].pause_left as u64),
            h_kind: Default::default(),
            h_n: Default::default(),
            h_first: Default::default(),
            h_sub: Default::default(),
            h_dst: Default::default(),
            t_a: Default::default(),
            ra: Default::default(),
            own_load: Default::default(),
            sh: Default::default(),
            is_dot: Default::default(),
            is_scale: Default::default(),
            is_sqrt: Default::default(),
            is_serial: Default::default(),
            k0: Default::default(),
            k_next: Default::default(),
            cmd: Default::default(),
            shift: Default::default(),
            rshift: Default::default(),
            last_cmd: Default::default(),
            uses_a: Default::default(),
            uses_b: Default::default(),
            haz_a: Default::default(),
            in_run: Default::default(),
            go: Default::default(),
            issue: Default::default(),
            op_take: Default::default(),
            op_succ: Default::default(),
            t_succ: Default::default(),
            opnd_a: Default::default(),
            rc_e: Default::default(),
            rc_b: Default::default(),
            unit_busy: Default::default(),
            root_u: Default::default(),
            ser_done: Default::default(),
            ser_val: Default::default(),
            ser_sat: Default::default(),
            ser_npd: Default::default(),
            ser_wb: Default::default(),
            ser_ok: Default::default(),
            wb_val: Default::default(),
            wb_lane: Default::default(),
            pipe_busy: Default::default(),
            busy_now: Default::default(),
            start: Default::default(),
            e_op: Default::default(),
            e_term: Default::default(),
            chain: Default::default(),
            chain_go: Default::default(),
            start_now: Default::default(),
            pause_left: Default::default(),
            pausing: Default::default(),
            e_pause: Default::default(),
            in_pause: Default::default(),
            resume_now: Default::default(),
        })
    }
}

impl<const W: usize, const P: usize, const L: usize, const TB: usize, const LA: usize, const LW: usize, const S: usize> Logic
    for Core<W, P, L, TB, LA, LW, S>
{
    #[hdl_gen]
    fn update(&mut self) {
        dff_setup!(
            self, clock, state, op_p, tp, ops_left, k, op_jat, op_jto, t_jat, t_jto, x_cmd,
            x_shift, x_last, x_rshift, tmp, ser_x, ser_lzc, ser_e, cyc, satc, done_r, chain,
            pause_left, pausing
        );
        self.lane.clock.next = self.clock.val();
        self.sqrt.clock.next = self.clock.val();
        self.recip.clock.next = self.clock.val();
        self.op_rom.clock.next = self.clock.val();
        self.fetch.clock.next = self.clock.val();
        self.fetch.reset.next = self.reset.val();

        // Decode the op header and the term word on the ROM outputs.
        self.h_kind.next = self.op_rom.kind.val();
        self.h_n.next = self.op_rom.n.val();
        self.h_first.next = self.op_rom.first.val();
        self.h_sub.next = self.op_rom.sub.val();
        self.h_dst.next = self.op_rom.dst.val();
        self.t_a.next = self.fetch.t_a.val();
        self.sh.next = self.op_rom.shape.val();
        self.is_dot.next = self.h_kind.val() == self.k_dot.val();
        self.is_scale.next = self.h_kind.val() == self.k_scale.val();
        self.is_sqrt.next = self.h_kind.val() == self.k_sqrt.val();
        self.is_serial.next = self.is_sqrt.val() | (self.h_kind.val() == self.k_recip.val());
        self.k0.next = self.k.q.val() == self.k_zero4.val();
        self.k_next.next = self.k.q.val() + self.k_one4.val();

        // The lane command of this issue slot.
        self.cmd.next = self.c_mul.val();
        self.shift.next = self.sh.val().get_bits::<SHIFT_BITS>(0);
        self.rshift.next = self.sh.val().get_bits::<RSHIFT_BITS>(12);
        self.last_cmd.next = true;
        self.uses_a.next = true;
        self.uses_b.next = true;
        self.own_load.next = false;
        if self.is_dot.val() {
            self.last_cmd.next = self.k_next.val() == self.h_n.val();
            if self.k0.val() {
                if self.h_first.val() == self.f_load.val() {
                    self.cmd.next = self.c_load.val();
                    self.shift.next = self.sh.val().get_bits::<SHIFT_BITS>(6);
                    self.uses_b.next = false;
                } else if self.h_first.val() == self.f_load_dst.val() {
                    self.cmd.next = self.c_load.val();
                    self.shift.next = self.sh.val().get_bits::<SHIFT_BITS>(6);
                    self.uses_b.next = false;
                    self.own_load.next = true;
                } else if self.h_first.val() == self.f_clear.val() {
                    self.cmd.next = self.c_clear.val();
                    self.uses_a.next = false;
                    self.uses_b.next = false;
                }
            } else if self.h_sub.val() {
                self.cmd.next = self.c_msub.val();
            } else {
                self.cmd.next = self.c_mac.val();
            }
        }
        if self.is_scale.val() {
            self.shift.next = self.op_rom.scale_psh.val();
            self.rshift.next = self.op_rom.scale_rsh.val();
        }
        if self.is_serial.val() {
            self.uses_b.next = false;
        }

        self.ra.next = self.t_a.val();
        if self.own_load.val() {
            self.ra.next = self.h_dst.val();
        }

        // Scoreboard: a read of a word with a write in flight stalls (TMP is read a clock
        // later, from its register, so its write-back stage does not stall). Pair 0's a here
        // (it may be the header's dst), every other read in the fetch (`haz_b`).
        self.haz_a.next = (self.fetch.d1_w.val() & (self.fetch.d1_dst.val() == self.ra.val()))
            | (self.fetch.d2_w.val() & (self.fetch.d2_dst.val() == self.ra.val()))
            | (self.fetch.d3_w.val() & (self.fetch.d3_dst.val() == self.ra.val()))
            | (self.fetch.d4_w.val() & (self.fetch.d4_dst.val() == self.ra.val()))
            | (self.fetch.d5_w.val()
                & (self.fetch.d5_dst.val() == self.ra.val())
                & (self.ra.val() != self.k_tmp.val()));
        self.in_run.next = self.state.q.val() == self.s_run.val();
        self.go.next = self.in_run.val()
            & !((self.uses_a.val() & self.haz_a.val())
                | (self.uses_b.val() & self.fetch.haz_b.val()));
        self.issue.next = self.go.val() & !self.is_serial.val();

        // Pointer successors (one jump per command).
        self.op_succ.next = self.op_p.q.val() + self.k_one_op.val();
        if self.op_succ.val() == self.op_jat.q.val() {
            self.op_succ.next = self.op_jto.q.val();
        }
        self.t_succ.next = self.tp.q.val() + self.k_one_t.val();
        if self.t_succ.val() == self.t_jat.q.val() {
            self.t_succ.next = self.t_jto.q.val();
        }

        // X stage: the operands of the command issued last clock reach the lane (its operand
        // muxes pick TMP or a zero pair's 0); pair 0's a also feeds the serial units.
        self.opnd_a.next = self.mem_rdata_a.val().get_bits::<W>(0);
        if self.fetch.x_atmp0.val() {
            self.opnd_a.next = self.tmp.q.val();
        }
        self.lane.cmd.next = self.x_cmd.q.val();
        self.lane.a.next = self.mem_rdata_a.val();
        self.lane.b.next = self.mem_rdata_b.val();
        self.lane.tmp.next = self.tmp.q.val();
        self.lane.a_tmp.next = self.fetch.x_atmp.val();
        self.lane.b_tmp.next = self.fetch.x_btmp.val();
        self.lane.b_zero.next = self.fetch.x_bzero.val();
        self.lane.shift.next = self.x_shift.q.val();
        self.lane.last.next = self.x_last.q.val();
        self.lane.rshift.next = self.x_rshift.q.val();
        self.lane.nearest.next = self.nearest.val();

        // Issue.
        self.x_cmd.d.next = self.c_nop.val();
        self.x_last.d.next = false;
        self.fetch.go.next = self.go.val();
        self.fetch.own_load.next = self.own_load.val();
        self.fetch.issue.next = self.issue.val();
        self.fetch.wb.next = self.last_cmd.val();
        self.fetch.dst.next = self.h_dst.val();
        self.fetch.addr.next = self.tp.q.val();
        if self.go.val() {
            if self.uses_a.val() & !self.own_load.val() {
                self.tp.d.next = self.t_succ.val();
                self.fetch.addr.next = self.t_succ.val();
            }
            if self.is_serial.val() {
                self.state.d.next = self.s_sx.val();
            }
        }
        if self.issue.val() {
            self.x_cmd.d.next = self.cmd.val();
            self.x_shift.d.next = self.shift.val();
            self.x_last.d.next = self.last_cmd.val();
            self.x_rshift.d.next = self.rshift.val();
            if self.last_cmd.val() {
                self.k.d.next = self.k_zero4.val();
            } else {
                self.k.d.next = self.k_next.val();
            }
        }

        // Serial units: register the operand (SX), start when the unit is free (SY), wait (SW).
        // The reciprocal's exponent: x is a memory word, its leading zeros come with it.
        if self.state.q.val() == self.s_sx.val() {
            self.ser_x.d.next = self.opnd_a.val();
            self.ser_lzc.d.next = self.mem_lzc_a.val();
            self.ser_e.d.next = self.sh.val().get_bits::<E_BITS>(0);
            self.state.d.next = self.s_sy.val();
        }
        self.sqrt.start.next = false;
        self.recip.start.next = false;
        self.sqrt.x.next = signed_cast(self.ser_x.q.val());
        self.recip.x.next = signed_cast(self.ser_x.q.val());
        self.sqrt.e.next = signed_cast(self.ser_e.q.val());
        self.rc_e.next = self.k_recip_e.val() - self.ser_lzc.q.val();
        self.recip.e.next = signed_cast(self.rc_e.val());
        self.rc_b.next = self.k_w10.val() - self.ser_lzc.q.val();
        self.op_rom.exp_we.next = false;
        self.op_rom.exp_waddr.next = self.h_n.val();
        self.op_rom.exp_wdata.next = self.rc_b.val();
        self.unit_busy.next = self.recip.busy.val();
        if self.is_sqrt.val() {
            self.unit_busy.next = self.sqrt.busy.val();
        }
        if (self.state.q.val() == self.s_sy.val()) & !self.unit_busy.val() {
            if self.is_sqrt.val() {
                self.sqrt.start.next = true;
            } else {
                self.recip.start.next = true;
                self.op_rom.exp_we.next = true;
            }
            self.state.d.next = self.s_sw.val();
        }
        self.root_u.next = unsigned_cast(self.sqrt.root.val());
        self.ser_done.next = self.recip.done.val();
        self.ser_val.next = unsigned_cast(self.recip.q.val());
        self.ser_sat.next = false;
        self.ser_npd.next = self.recip.not_positive.val() | self.recip.overflow.val();
        if self.is_sqrt.val() {
            self.ser_done.next = self.sqrt.done.val();
            self.ser_val.next = self.root_u.val();
            self.ser_sat.next = self.sqrt.overflow.val();
            self.ser_npd.next = self.sqrt.negative.val()
                | ((self.root_u.val() == self.k_zero_w.val()) & !self.sqrt.overflow.val());
            if self.sqrt.overflow.val() {
                self.ser_val.next = self.k_max_w.val();
            }
        }
        self.ser_wb.next = (self.state.q.val() == self.s_sw.val()) & self.ser_done.val();
        self.ser_ok.next = self.ser_wb.val() & !self.ser_npd.val();
        if self.ser_wb.val() {
            if self.ser_npd.val() {
                self.state.d.next = self.s_drain.val();
            } else {
                self.state.d.next = self.s_run.val();
            }
        }

        // Op completion: the next header.
        self.op_take.next = (self.issue.val() & self.last_cmd.val()) | self.ser_ok.val();
        self.op_rom.addr.next = self.op_p.q.val();
        if self.op_take.val() {
            self.op_p.d.next = self.op_succ.val();
            self.op_rom.addr.next = self.op_succ.val();
            self.ops_left.d.next = self.ops_left.q.val() - self.k_one_op.val();
            if self.ops_left.q.val() == self.k_one_op.val() {
                self.state.d.next = self.s_drain.val();
            }
            // The innovation gate: the last innovation op, with gating on: drain, then pause.
            if self.gate_en.val() & (self.ops_left.q.val() == self.pause_left.q.val()) {
                self.state.d.next = self.s_drain.val();
                self.pausing.d.next = true;
            }
        }

        // Write-back: the lane's (d5) or a serial unit's; TMP is a register.
        self.wb_val.next = unsigned_cast(self.lane.y.val());
        self.mem_we.next = false;
        self.mem_waddr.next = self.fetch.d5_dst.val();
        self.mem_wdata.next = self.wb_val.val();
        self.err_saturated.next = false;
        self.err_acc_overflow.next = false;
        self.err_not_pd.next = false;
        self.npd_pivot.next = self.h_n.val();
        self.wb_lane.next = self.fetch.d5_w.val() & self.lane.valid.val();
        if self.wb_lane.val() {
            if self.fetch.d5_dst.val() == self.k_tmp.val() {
                self.tmp.d.next = self.wb_val.val();
            } else {
                self.mem_we.next = true;
            }
            if self.lane.acc_ovf.val() {
                self.err_acc_overflow.next = true;
            } else if self.lane.sat.val() {
                self.err_saturated.next = true;
                self.satc.d.next = self.satc.q.val() + self.k_one32.val();
            }
        }
        if self.ser_ok.val() {
            self.mem_waddr.next = self.h_dst.val();
            self.mem_wdata.next = self.ser_val.val();
            if self.h_dst.val() == self.k_tmp.val() {
                self.tmp.d.next = self.ser_val.val();
            } else {
                self.mem_we.next = true;
            }
            if self.ser_sat.val() {
                self.err_saturated.next = true;
                self.satc.d.next = self.satc.q.val() + self.k_one32.val();
            }
        }
        if self.ser_wb.val() & self.ser_npd.val() {
            self.err_not_pd.next = true;
        }

        // Memory reads: the term word's addresses on an issue (pair 0's a: the header's dst
        // for a `Load` of dst).
        self.mem_raddr_a.next = self.fetch.raddr_a.val();
        self.mem_own.next = self.own_load.val();
        self.mem_own_addr.next = self.h_dst.val();
        self.mem_raddr_b.next = self.fetch.raddr_b.val();
        self.mem_re_a.next = self.go.val();
        self.mem_re_b.next = self.go.val();

        // Drain, done, counters.
        self.pipe_busy.next = self.fetch.d1_w.val()
            | self.fetch.d2_w.val()
            | self.fetch.d3_w.val()
            | self.fetch.d4_w.val()
            | self.fetch.d5_w.val();
        self.done_r.d.next = false;
        if (self.state.q.val() == self.s_drain.val()) & !self.pipe_busy.val() {
            self.state.d.next = self.s_idle.val();
            if self.pausing.q.val() {
                self.state.d.next = self.s_pause.val();
                self.pausing.d.next = false;
            }
            self.done_r.d.next = true;
        }
        self.in_pause.next = self.state.q.val() == self.s_pause.val();
        self.busy_now.next = (self.state.q.val() != self.s_idle.val()) & !self.in_pause.val();
        if self.busy_now.val() {
            self.cyc.d.next = self.cyc.q.val() + self.k_one32.val();
        }

        // Idle (the memory is the host's): a start loads the command's entry point.
        self.start.next =
            self.start_predict.val() | self.start_update.val() | self.start_step.val();
        self.e_op.next = self.k_ops0.val();
        self.e_term.next = self.k_terms0.val();
        self.e_pause.next = self.k_pause0.val();
        if !(self.start_predict.val() | self.start_step.val()) {
            if self.rows.val() == self.k_rows_full.val() {
                if self.update_form.val() {
                    self.e_op.next = self.k_ops2.val();
                    self.e_term.next = self.k_terms2.val();
                    self.e_pause.next = self.k_pause2.val();
                } else {
                    self.e_op.next = self.k_ops1.val();
                    self.e_term.next = self.k_terms1.val();
                    self.e_pause.next = self.k_pause1.val();
                }
            } else if self.update_form.val() {
                self.e_op.next = self.k_ops4.val();
                self.e_term.next = self.k_terms4.val();
                self.e_pause.next = self.k_pause4.val();
            } else {
                self.e_op.next = self.k_ops3.val();
                self.e_term.next = self.k_terms3.val();
                self.e_pause.next = self.k_pause3.val();
            }
        }
        // A step goes from the prediction's last op straight to the update's first (the
        // strobes are low by now, so the entry point is the update's).
        self.chain_go.next = self.op_take.val()
            & (self.ops_left.q.val() == self.k_one_op.val())
            & self.chain.q.val();
        self.start_now.next = !self.busy_now.val() & self.start.val();
        // A start, or a step's update: the pointers load the entry point, the core runs.
        if self.chain_go.val() | self.start_now.val() {
            self.op_p.d.next = self.e_op.val().get_bits::<OP_PTR_BITS>(0);
            self.op_rom.addr.next = self.e_op.val().get_bits::<OP_PTR_BITS>(0);
            self.ops_left.d.next = self.e_op.val().get_bits::<OP_PTR_BITS>(13);
            self.op_jat.d.next = self.e_op.val().get_bits::<OP_PTR_BITS>(26);
            self.op_jto.d.next = self.e_op.val().get_bits::<OP_PTR_BITS>(39);
            self.tp.d.next = self.e_term.val().get_bits::<TERM_PTR_BITS>(0);
            self.fetch.addr.next = self.e_term.val().get_bits::<TERM_PTR_BITS>(0);
            self.t_jat.d.next = self.e_term.val().get_bits::<TERM_PTR_BITS>(15);
            self.t_jto.d.next = self.e_term.val().get_bits::<TERM_PTR_BITS>(30);
            self.pause_left.d.next = self.e_pause.val();
            self.state.d.next = self.s_run.val();
        }
        if self.chain_go.val() {
            self.chain.d.next = false;
        }
        // A start also clears the counters and arms the step's chaining.
        if self.start_now.val() {
            self.chain.d.next = self.start_step.val();
            self.k.d.next = self.k_zero4.val();
            self.cyc.d.next = self.k_zero32.val();
            self.satc.d.next = self.k_zero32.val();
        }
        // A resume continues a paused command where it stopped (the pointers held the next op
        // and its term word on the ROM outputs), as a new segment: the counters restart.
        self.resume_now.next = self.in_pause.val() & self.resume.val() & !self.start.val();
        if self.resume_now.val() {
            self.state.d.next = self.s_run.val();
            self.cyc.d.next = self.k_zero32.val();
            self.satc.d.next = self.k_zero32.val();
        }
        self.busy.next = self.busy_now.val();
        self.paused.next = self.in_pause.val();
        self.done.next = self.done_r.q.val();
        self.cycles.next = self.cyc.q.val();
        self.sat_count.next = self.satc.q.val();

        // Synchronous reset: back to IDLE, every write in flight dropped.
        if self.reset.val() {
            self.state.d.next = self.s_idle.val();
            self.done_r.d.next = false;
            self.x_cmd.d.next = self.c_nop.val();
            self.x_last.d.next = false;
            self.k.d.next = self.k_zero4.val();
            self.cyc.d.next = self.k_zero32.val();
            self.satc.d.next = self.k_zero32.val();
            self.chain.d.next = false;
            self.pausing.d.next = false;
            self.sqrt.start.next = false;
            self.recip.start.next = false;
            self.op_rom.exp_we.next = false;
        }
    }
}

impl<const W: usize, const P: usize, const L: usize, const TB: usize, const LA: usize, const LW: usize, const S: usize> Clocked
    for Core<W, P, L, TB, LA, LW, S>
{
    fn clock_mut(&mut self) -> &mut Signal<In, Clock> {
        &mut self.clock
    }
}

// ---------------------------------------------------------------------------------------------
// The top
// ---------------------------------------------------------------------------------------------

/// The coprocessor: [`AhbSlave`] + [`Core`]. Its ports are the slave's AHB-Lite ports and
/// `irq` (see `src/hw/ahb.rs`); `hresetn` and `CTRL.SOFT_RESET` reset the core.
#[derive(LogicBlock)]
pub struct CoprocTop<
    const W: usize,
    const P: usize,
    const L: usize = 1,
    const TB: usize = { ucode::TERM_BITS },
    const LA: usize = MEM_ADDR_BITS,
    const LW: usize = W,
    const S: usize = P,
> {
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
    pub irq: Signal<Out, Bit>,
    pub slave: AhbSlave<W>,
    pub core: Core<W, P, L, TB, LA, LW, S>,
    pub mem: MatrixMem<W, L, LA, LW>,
}

/// The register-map build of the coprocessor for W-bit words and L lanes: the memory map's words.
pub fn build(word_bits: u32, lanes: u32) -> Build {
    Build {
        mem_words: MemMap::new().words as u32,
        ..Build::new(word_bits, lanes)
    }
}

/// The top module's name: `qekf_coproc_wW`, `qekf_coproc_wW_lL` for L > 1 lanes.
pub fn top_module_name(word_bits: u32, lanes: u32) -> String {
    if lanes == 1 {
        format!("qekf_coproc_w{word_bits}")
    } else {
        format!("qekf_coproc_w{word_bits}_l{lanes}")
    }
}

impl<const W: usize, const P: usize, const L: usize, const TB: usize, const LA: usize, const LW: usize, const S: usize>
    CoprocTop<W, P, L, TB, LA, LW, S>
{
    /// The top for `image`; its Verilog reads the ROMs from `qekf_coproc_wW_{ops,terms}.hex`.
    pub fn new(image: &UcodeImage) -> Result<Self, HwError> {
        CoprocTop::with_rom_prefix(image, "")
    }

    /// The top whose Verilog reads the ROM files at `{rom_prefix}qekf_coproc_wW_*.hex` (e.g. an
    /// absolute directory for a simulator that runs elsewhere).
    pub fn with_rom_prefix(image: &UcodeImage, rom_prefix: &str) -> Result<Self, HwError> {
        let slave = AhbSlave::new(&build(W as u32, L as u32)).map_err(|e| match e {
            AhbError::Hw(h) => h,
            e => HwError::Check(e.to_string()),
        })?;
        Ok(CoprocTop {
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
            irq: Default::default(),
            slave,
            core: Core::new(image, &format!("{rom_prefix}{}", top_module_name(W as u32, L as u32)))?,
            mem: MatrixMem::new(MemMap::new().words),
        })
    }
}

/// The top's wiring, one `always @(*)` per wire: the slave's and the core's logic are each one
/// process, so wiring them in one process would look like a combinational loop to Verilator.
const TOP_WIRING: &str = "\
always @(*) slave$hclk = hclk;
always @(*) core$clock = hclk;
always @(*) mem$clock = hclk;
always @(*) slave$hresetn = hresetn;
always @(*) slave$hsel = hsel;
always @(*) slave$haddr = haddr;
always @(*) slave$htrans = htrans;
always @(*) slave$hwrite = hwrite;
always @(*) slave$hsize = hsize;
always @(*) slave$hwdata = hwdata;
always @(*) slave$hready = hready;
always @(*) hrdata = slave$hrdata;
always @(*) hreadyout = slave$hreadyout;
always @(*) hresp = slave$hresp;
always @(*) irq = slave$irq;
always @(*) mem$host_addr = slave$mem_addr;
always @(*) mem$host_wdata = slave$mem_wdata;
always @(*) mem$host_we = slave$mem_we;
always @(*) mem$host_re = slave$mem_re;
always @(*) slave$mem_rdata = mem$host_rdata;
always @(*) mem$core_sel = core$busy;
always @(*) mem$we = core$mem_we;
always @(*) mem$waddr = core$mem_waddr;
always @(*) mem$wdata = core$mem_wdata;
always @(*) mem$re_a = core$mem_re_a;
always @(*) mem$raddr_a = core$mem_raddr_a;
always @(*) mem$own = core$mem_own;
always @(*) mem$own_addr = core$mem_own_addr;
always @(*) mem$re_b = core$mem_re_b;
always @(*) mem$raddr_b = core$mem_raddr_b;
always @(*) core$mem_rdata_a = mem$rdata_a;
always @(*) core$mem_rdata_b = mem$rdata_b;
always @(*) core$mem_lzc_a = mem$lzc_a;
always @(*) core$start_predict = slave$start_predict;
always @(*) core$start_update = slave$start_update;
always @(*) core$start_step = slave$start_step;
always @(*) core$rows = slave$rows;
always @(*) core$update_form = slave$update_form;
always @(*) core$gate_en = slave$gate_en;
always @(*) core$resume = slave$resume;
always @(*) slave$paused = core$paused;
always @(*) slave$busy = core$busy;
always @(*) slave$done = core$done;
always @(*) slave$err_saturated = core$err_saturated;
always @(*) slave$err_not_pd = core$err_not_pd;
always @(*) slave$err_acc_overflow = core$err_acc_overflow;
always @(*) slave$npd_pivot = core$npd_pivot;
always @(*) slave$cycles = core$cycles;
always @(*) slave$sat_count = core$sat_count;
always @(*) core$reset = !hresetn | slave$soft_reset;";

impl<const W: usize, const P: usize, const L: usize, const TB: usize, const LA: usize, const LW: usize, const S: usize> Logic
    for CoprocTop<W, P, L, TB, LA, LW, S>
{
    fn update(&mut self) {
        self.slave.hclk.next = self.hclk.val();
        self.core.clock.next = self.hclk.val();
        self.mem.clock.next = self.hclk.val();
        self.slave.hresetn.next = self.hresetn.val();
        self.slave.hsel.next = self.hsel.val();
        self.slave.haddr.next = self.haddr.val();
        self.slave.htrans.next = self.htrans.val();
        self.slave.hwrite.next = self.hwrite.val();
        self.slave.hsize.next = self.hsize.val();
        self.slave.hwdata.next = self.hwdata.val();
        self.slave.hready.next = self.hready.val();
        self.hrdata.next = self.slave.hrdata.val();
        self.hreadyout.next = self.slave.hreadyout.val();
        self.hresp.next = self.slave.hresp.val();
        self.irq.next = self.slave.irq.val();
        self.mem.host_addr.next = self.slave.mem_addr.val();
        self.mem.host_wdata.next = self.slave.mem_wdata.val();
        self.mem.host_we.next = self.slave.mem_we.val();
        self.mem.host_re.next = self.slave.mem_re.val();
        self.slave.mem_rdata.next = self.mem.host_rdata.val();
        self.mem.core_sel.next = self.core.busy.val();
        self.mem.we.next = self.core.mem_we.val();
        self.mem.waddr.next = self.core.mem_waddr.val();
        self.mem.wdata.next = self.core.mem_wdata.val();
        self.mem.re_a.next = self.core.mem_re_a.val();
        self.mem.raddr_a.next = self.core.mem_raddr_a.val();
        self.mem.own.next = self.core.mem_own.val();
        self.mem.own_addr.next = self.core.mem_own_addr.val();
        self.mem.re_b.next = self.core.mem_re_b.val();
        self.mem.raddr_b.next = self.core.mem_raddr_b.val();
        self.core.mem_rdata_a.next = self.mem.rdata_a.val();
        self.core.mem_rdata_b.next = self.mem.rdata_b.val();
        self.core.mem_lzc_a.next = self.mem.lzc_a.val();
        self.core.start_predict.next = self.slave.start_predict.val();
        self.core.start_update.next = self.slave.start_update.val();
        self.core.start_step.next = self.slave.start_step.val();
        self.core.rows.next = self.slave.rows.val();
        self.core.update_form.next = self.slave.update_form.val();
        self.core.gate_en.next = self.slave.gate_en.val();
        self.core.resume.next = self.slave.resume.val();
        self.slave.paused.next = self.core.paused.val();
        self.slave.busy.next = self.core.busy.val();
        self.slave.done.next = self.core.done.val();
        self.slave.err_saturated.next = self.core.err_saturated.val();
        self.slave.err_not_pd.next = self.core.err_not_pd.val();
        self.slave.err_acc_overflow.next = self.core.err_acc_overflow.val();
        self.slave.npd_pivot.next = self.core.npd_pivot.val();
        self.slave.cycles.next = self.core.cycles.val();
        self.slave.sat_count.next = self.core.sat_count.val();
        self.core.reset.next = !self.hresetn.val() | self.slave.soft_reset.val();
    }

    fn connect(&mut self) {
        self.slave.hclk.connect();
        self.core.clock.connect();
        self.mem.clock.connect();
        self.slave.hresetn.connect();
        self.slave.hsel.connect();
        self.slave.haddr.connect();
        self.slave.htrans.connect();
        self.slave.hwrite.connect();
        self.slave.hsize.connect();
        self.slave.hwdata.connect();
        self.slave.hready.connect();
        self.hrdata.connect();
        self.hreadyout.connect();
        self.hresp.connect();
        self.irq.connect();
        self.mem.host_addr.connect();
        self.mem.host_wdata.connect();
        self.mem.host_we.connect();
        self.mem.host_re.connect();
        self.slave.mem_rdata.connect();
        self.mem.core_sel.connect();
        self.mem.we.connect();
        self.mem.waddr.connect();
        self.mem.wdata.connect();
        self.mem.re_a.connect();
        self.mem.raddr_a.connect();
        self.mem.own.connect();
        self.mem.own_addr.connect();
        self.mem.re_b.connect();
        self.mem.raddr_b.connect();
        self.core.mem_rdata_a.connect();
        self.core.mem_rdata_b.connect();
        self.core.mem_lzc_a.connect();
        self.core.start_predict.connect();
        self.core.start_update.connect();
        self.core.start_step.connect();
        self.core.rows.connect();
        self.core.update_form.connect();
        self.core.gate_en.connect();
        self.core.resume.connect();
        self.slave.paused.connect();
        self.slave.busy.connect();
        self.slave.done.connect();
        self.slave.err_saturated.connect();
        self.slave.err_not_pd.connect();
        self.slave.err_acc_overflow.connect();
        self.slave.npd_pivot.connect();
        self.slave.cycles.connect();
        self.slave.sat_count.connect();
        self.core.reset.connect();
    }

    fn hdl(&self) -> Verilog {
        Verilog::Custom(TOP_WIRING.into())
    }
}

impl<const W: usize, const P: usize, const L: usize, const TB: usize, const LA: usize, const LW: usize, const S: usize> Clocked
    for CoprocTop<W, P, L, TB, LA, LW, S>
{
    fn clock_mut(&mut self) -> &mut Signal<In, Clock> {
        &mut self.hclk
    }
}

/// Something done with the top of one build, generic over the build's widths (see [`dispatch`]).
trait WithTop {
    type Out;
    fn run<const W: usize, const P: usize, const L: usize, const TB: usize, const LA: usize, const LW: usize, const S: usize>(
        self,
        image: &UcodeImage,
    ) -> Result<Self::Out, HwError>;
}

/// Calls `f` with the monomorphised top of `image`'s (W, L) ([`COPROC_BUILDS`]).
fn dispatch<F: WithTop>(image: &UcodeImage, f: F) -> Result<F::Out, HwError> {
    match (image.word_bits, image.lanes) {
        (16, 1) => f.run::<16, 32, 1, 24, 12, 16, 32>(image),
        (18, 1) => f.run::<18, 36, 1, 24, 12, 18, 36>(image),
        (24, 1) => f.run::<24, 48, 1, 24, 12, 24, 48>(image),
        (26, 1) => f.run::<26, 52, 1, 24, 12, 26, 52>(image),
        (32, 1) => f.run::<32, 64, 1, 24, 12, 32, 64>(image),
        (26, 2) => f.run::<26, 52, 2, 50, 24, 52, 53>(image),
        (26, 4) => f.run::<26, 52, 4, 100, 48, 104, 54>(image),
        (26, 8) => f.run::<26, 52, 8, 200, 96, 208, 55>(image),
        (w, 1) => Err(HwError::WordBits {
            word_bits: w,
            supported: super::WordSet::OneOf(&COPROC_WORD_BITS),
        }),
        (w, l) if COPROC_WORD_BITS.contains(&w) => Err(HwError::Lanes {
            lanes: l,
            supported: super::WordSet::OneOf(lanes_built(w)),
        }),
        (w, _) => Err(HwError::WordBits {
            word_bits: w,
            supported: super::WordSet::OneOf(&COPROC_WORD_BITS),
        }),
    }
}

/// The lane counts the coprocessor is built with at W-bit words.
pub fn lanes_built(word_bits: u32) -> &'static [u32] {
    if word_bits == DEFAULT_WORD_BITS {
        &[1, 2, 4, 8]
    } else {
        &[1]
    }
}

/// Builds the top for `image` at its word width and lanes (one of [`COPROC_BUILDS`]), connected.
pub fn build_top(image: &UcodeImage) -> Result<Box<dyn AhbPins>, HwError> {
    struct Top;
    impl WithTop for Top {
        type Out = Box<dyn AhbPins>;
        fn run<const W: usize, const P: usize, const L: usize, const TB: usize, const LA: usize, const LW: usize, const S: usize>(
            self,
            image: &UcodeImage,
        ) -> Result<Self::Out, HwError> {
            let mut top = CoprocTop::<W, P, L, TB, LA, LW, S>::new(image)?;
            top.connect_all();
            rust_hdl::core::check_error::check_all(&top)
                .map_err(|e| HwError::Check(format!("{e:?}")))?;
            Ok(Box::new(top))
        }
    }
    dispatch(image, Top)
}

/// The Verilog of the coprocessor for `image`: `(file name, text)`, one module per file (the
/// top [`top_module_name`] first), then the two ROM files the Verilog reads (by their bare
/// names: run the tools in their directory, as yosys, Icarus and Verilator's `--lint-only` do).
pub fn generate_coproc_verilog(image: &UcodeImage) -> Result<Vec<(String, String)>, HwError> {
    generate_coproc_verilog_with_rom_prefix(image, "")
}

/// [`generate_coproc_verilog`] with the ROM files read at `{rom_prefix}{name}` (a compiled
/// Verilator model opens them relative to its working directory at run time).
pub fn generate_coproc_verilog_with_rom_prefix(
    image: &UcodeImage,
    rom_prefix: &str,
) -> Result<Vec<(String, String)>, HwError> {
    struct Gen<'a>(&'a str);
    impl WithTop for Gen<'_> {
        type Out = Vec<(String, String)>;
        fn run<const W: usize, const P: usize, const L: usize, const TB: usize, const LA: usize, const LW: usize, const S: usize>(
            self,
            image: &UcodeImage,
        ) -> Result<Self::Out, HwError> {
            let name = top_module_name(W as u32, L as u32);
            let mut top = CoprocTop::<W, P, L, TB, LA, LW, S>::with_rom_prefix(image, self.0)?;
            top.connect_all();
            let modules = super::verilog_modules(&top, &name)?;
            let header = format!(
                "// Generated by qekf::hw::coproc::generate_coproc_verilog (src/hw) for W = {W}, accumulator A = {}, {L} lane{},\n\
                 // {} rounding, {} op headers / {} term words of microcode; do not edit.\n",
                image.acc_bits,
                if L == 1 { "" } else { "s" },
                match image.rounding {
                    qekf_core::qformat::Rounding::Nearest => "nearest",
                    qekf_core::qformat::Rounding::Truncate => "truncating",
                },
                image.ops.len() - 1,
                image.terms.len() - 1,
            );
            let mut files: Vec<(String, String)> = modules
                .into_iter()
                .map(|(m, body)| (format!("{m}.v"), format!("{header}{body}")))
                .collect();
            let (ops, terms) = image.hex_files();
            files.push((format!("{name}_ops.hex"), ops));
            files.push((format!("{name}_terms.hex"), terms));
            Ok(files)
        }
    }
    dispatch(image, Gen(rom_prefix))
}

/// [`generate_coproc_verilog`] written into `dir` (created if missing); returns the paths.
pub fn write_coproc_verilog(image: &UcodeImage, dir: &Path) -> Result<Vec<PathBuf>, HwError> {
    super::write_files(dir, generate_coproc_verilog(image)?)
}
