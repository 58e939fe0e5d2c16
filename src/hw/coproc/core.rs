//! The sequencer core ([`Core`]): the state machine that runs the microcode ROM on the matrix
//! memory through the MAC lane and the serial units, with the op ROM and the term fetch
//! beside it. Its states, the step's chaining and the innovation gate are described in the
//! module doc of [`crate::hw::coproc`].

use rust_hdl::prelude::*;

use super::op_rom::OpRom;
use crate::hw::ahb::{PIVOT_BITS, ROWS_BITS};
use crate::hw::fetch::{TermFetch, AHEAD, AHEAD_DST_BITS, DEPTH, TERM_STREAM_BITS};
use crate::hw::prefetch::Stream;

// The write-back below names the scoreboard's last stage (bit 8, `d_dst[107:96]`).
const _: () = assert!(DEPTH == 9, "core.rs names the scoreboard's stages: update them with MAC_LATENCY");
use crate::hw::mac::{MacCmd, MacLane, CMD_BITS, RSHIFT_BITS, SHIFT_BITS};
use crate::hw::recip::RecipUnit;
use crate::hw::sqrt::{SqrtUnit, E_BITS};
use crate::hw::ucode::{self, UcodeImage, MEM_ADDR_BITS, OP_PTR_BITS, SHAPE_BITS, TERM_PTR_BITS};
use crate::hw::{Clocked, HwError};

/// Sequencer states (the `s_*` constants).
const S_IDLE: u64 = 0;
const S_RUN: u64 = 1;
/// A serial op's operand is registered (the clock after its issue).
const S_SX: u64 = 2;
const S_DRAIN: u64 = 4;
/// A serial op's failure is decided (and a square root starts).
const S_SY: u64 = 5;
/// Stopped at the innovation gate: not busy (the memory is the host's), waiting for `resume`.
const S_PAUSE: u64 = 6;

fn k<const N: usize>(v: u64) -> Constant<Bits<N>> {
    Constant::new(v.into())
}

/// The sequencer core for W-bit words (P = 2W) and L MAC lanes (operand pairs per lane
/// command: TB = [`ucode::term_bits`], LA = 12 L, LW = W L, S = [`crate::hw::mac::product_sum_bits`];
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
    pub op_rom: OpRom<W>,
    pub fetch: TermFetch<TB, L, LA>,
    // Sequencer registers
    state: DFF<Bits<3>>,
    ops_left: DFF<Bits<OP_PTR_BITS>>,
    k: DFF<Bits<4>>,
    // The X stage (operands reach the lane)
    x_cmd: DFF<Bits<CMD_BITS>>,
    x_shift: DFF<Bits<SHIFT_BITS>>,
    x_last: DFF<Bit>,
    x_rshift: DFF<Bits<RSHIFT_BITS>>,
    /// A folded addend's constant `+/-2^d` for the command issued (the op ROM's `fold_k`).
    x_fold_k: DFF<Bits<W>>,
    // (The writes in flight, the scoreboard, and the operand flags are in `fetch`.)
    tmp: DFF<Bits<W>>,
    // A serial op's operand and its leading zeros, registered (SX) before the unit starts (SY).
    ser_x: DFF<Bits<W>>,
    ser_e: DFF<Bits<E_BITS>>,
    /// The serial op in flight (issue #14 part 3: the sequencer issues on while it runs): its
    /// failure threshold (x < it fails), dst, kind and slot, latched when it issues (SX for the
    /// threshold), `ser_pend` from its issue to its write-back, `ser_cnt` the clocks left to
    /// the write-back (0: this clock), `ser_rz` the reciprocal's start (the clock after SY).
    ser_thr: DFF<Bits<W>>,
    ser_dst: DFF<Bits<MEM_ADDR_BITS>>,
    ser_sqrt: DFF<Bit>,
    ser_slot: DFF<Bits<4>>,
    ser_pend: DFF<Bit>,
    ser_cnt: DFF<Bits<5>>,
    /// The serial scoreboard entry for the hazards a clock ahead (`s_keep` of the fetch and the
    /// op ROM: in flight and still the next clock), a register of its own: `ser_pend &
    /// ser_cnt != 0` of the next clock (computed from `ser_cnt` after the write-back compare,
    /// it ran into every hazard compare of the fetch: 13.42 ns, the critical path at L = 4).
    ser_keep: DFF<Bit>,
    ser_rz: DFF<Bit>,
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
    c_nmul: Constant<Bits<CMD_BITS>>,
    k_tmp: Constant<Bits<MEM_ADDR_BITS>>,
    k_rows_full: Constant<Bits<ROWS_BITS>>,
    k_zero4: Constant<Bits<4>>,
    k_one4: Constant<Bits<4>>,
    k_one_op: Constant<Bits<OP_PTR_BITS>>,
    k_zero32: Constant<Bits<32>>,
    k_one32: Constant<Bits<32>>,
    k_max_w: Constant<Bits<W>>,
    k_sign_w: Constant<Bits<W>>,
    k_recip_e: Constant<Bits<E_BITS>>,
    k_w10: Constant<Bits<E_BITS>>,
    /// The reciprocal's failure threshold ([`crate::hw::recip::recip_fail_threshold`]).
    k_recip_thr: Constant<Bits<W>>,
    /// `ser_cnt` after a square root's or a reciprocal's issue: its serial clocks - 2.
    k_cnt_sqrt: Constant<Bits<5>>,
    k_cnt_recip: Constant<Bits<5>>,
    /// `ser_cnt` at the write-port hole: a lane command issued now would write back with the
    /// serial op ([`ucode::ISSUE_TO_WRITE`] clocks on).
    k_cnt_hole: Constant<Bits<5>>,
    k_zero5: Constant<Bits<5>>,
    k_one5: Constant<Bits<5>>,
    nearest: Constant<Bit>,
    // The command entry points (`CommandEntry::op_word`, `term_word`), by command index.
    k_ops0: Constant<Bits<{ ucode::CMD_OP_BITS }>>,
    k_ops1: Constant<Bits<{ ucode::CMD_OP_BITS }>>,
    k_ops2: Constant<Bits<{ ucode::CMD_OP_BITS }>>,
    k_ops3: Constant<Bits<{ ucode::CMD_OP_BITS }>>,
    k_ops4: Constant<Bits<{ ucode::CMD_OP_BITS }>>,
    k_terms0: Constant<Bits<TERM_STREAM_BITS>>,
    k_terms1: Constant<Bits<TERM_STREAM_BITS>>,
    k_terms2: Constant<Bits<TERM_STREAM_BITS>>,
    k_terms3: Constant<Bits<TERM_STREAM_BITS>>,
    k_terms4: Constant<Bits<TERM_STREAM_BITS>>,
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
    // Read address a: the term word's, or the header's dst for a `Load` of dst.
    haz_t: Signal<Local, Bit>,
    haz_d: Signal<Local, Bit>,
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
    t_pop: Signal<Local, Bit>,
    heads: Signal<Local, Bit>,
    opnd_a: Signal<Local, Bits<W>>,
    rc_e: Signal<Local, Bits<E_BITS>>,
    rc_b: Signal<Local, Bits<E_BITS>>,
    root_u: Signal<Local, Bits<W>>,
    ser_val: Signal<Local, Bits<W>>,
    ser_sat: Signal<Local, Bit>,
    ser_wb: Signal<Local, Bit>,
    ser_err: Signal<Local, Bit>,
    units_busy: Signal<Local, Bit>,
    in_sy: Signal<Local, Bit>,
    ser_fail: Signal<Local, Bit>,
    ser_pass: Signal<Local, Bit>,
    hole: Signal<Local, Bit>,
    wb_val: Signal<Local, Bits<W>>,
    wb_lane: Signal<Local, Bit>,
    pipe_busy: Signal<Local, Bit>,
    busy_now: Signal<Local, Bit>,
    start: Signal<Local, Bit>,
    e_op: Signal<Local, Bits<{ ucode::CMD_OP_BITS }>>,
    e_term: Signal<Local, Bits<TERM_STREAM_BITS>>,
    // The update's entry point by ROWS and UPDATE_FORM (a step's second command).
    u_op: Signal<Local, Bits<{ ucode::CMD_OP_BITS }>>,
    u_term: Signal<Local, Bits<TERM_STREAM_BITS>>,
    u_pause: Signal<Local, Bits<OP_PTR_BITS>>,
    chain_go: Signal<Local, Bit>,
    start_now: Signal<Local, Bit>,
    e_pause: Signal<Local, Bits<OP_PTR_BITS>>,
    in_pause: Signal<Local, Bit>,
    resume_now: Signal<Local, Bit>,
}

impl<const W: usize, const P: usize, const L: usize, const TB: usize, const LA: usize, const LW: usize, const S: usize> Core<W, P, L, TB, LA, LW, S> {
    /// The core running `image` (whose word length must be W, its lanes L); `file_stem` names
    /// the ROM files its Verilog reads (`{file_stem}_ops.hex`, `{file_stem}_term_loops.hex`: the
    /// op headers, and the loops the term generator expands, [`ucode::CompactImage`]).
    pub fn new(image: &UcodeImage, file_stem: &str) -> Result<Self, HwError> {
        if image.word_bits != W as u32 || P != 2 * W {
            return Err(HwError::WordBits { word_bits: image.word_bits, supported: crate::hw::WordSet::OneOf(&[W as u32]) });
        }
        if image.lanes != L as u32 {
            return Err(HwError::Lanes { lanes: image.lanes, supported: crate::hw::WordSet::OneOf(&[L as u32]) });
        }
        let c = |m: MacCmd| k::<CMD_BITS>(m.code() as u64);
        let recip_thr = crate::hw::recip::recip_fail_threshold(W as u32)
            .ok_or_else(|| HwError::Encode(format!("W = {W}: the reciprocal's failing words are no prefix (no threshold)")))?;
        // The write-port hole must come after the serial op's issue (a lane command issued
        // before it writes back before it), and the counter must hold its clocks.
        for recip in [false, true] {
            let clocks = ucode::serial_clocks(W as u32, recip);
            if clocks < ucode::ISSUE_TO_WRITE + 2 || clocks - 2 >= 32 {
                return Err(HwError::Encode(format!("W = {W}: serial ops of {clocks} clocks do not fit the sequencer")));
            }
        }
        let compact = std::sync::Arc::new(ucode::CompactImage::new(image)?);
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
            fetch: TermFetch::new(compact.clone(), &format!("{file_stem}_term_loops.hex")),
            state: Default::default(),
            ops_left: Default::default(),
            k: Default::default(),
            x_cmd: Default::default(),
            x_shift: Default::default(),
            x_last: Default::default(),
            x_rshift: Default::default(),
            x_fold_k: Default::default(),
            tmp: Default::default(),
            ser_x: Default::default(),
            ser_e: Default::default(),
            ser_thr: Default::default(),
            ser_dst: Default::default(),
            ser_sqrt: Default::default(),
            ser_slot: Default::default(),
            ser_pend: Default::default(),
            ser_cnt: Default::default(),
            ser_keep: Default::default(),
            ser_rz: Default::default(),
            cyc: Default::default(),
            satc: Default::default(),
            done_r: Default::default(),
            s_idle: k(S_IDLE),
            s_run: k(S_RUN),
            s_sx: k(S_SX),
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
            c_nmul: c(MacCmd::Nmul),
            k_tmp: k(ucode::TMP_FIELD as u64),
            k_rows_full: k(qekf_core::regmap::ROWS_FULL as u64),
            k_zero4: k(0),
            k_one4: k(1),
            k_one_op: k(1),
            k_zero32: k(0),
            k_one32: k(1),
            k_max_w: k((1 << (W - 1)) - 1),
            k_sign_w: k(1 << (W - 1)),
            k_recip_e: k(2 * W as u64 - 3),
            k_w10: k(W as u64),
            k_recip_thr: k(recip_thr),
            k_cnt_sqrt: k(ucode::serial_clocks(W as u32, false) - 2),
            k_cnt_recip: k(ucode::serial_clocks(W as u32, true) - 2),
            k_cnt_hole: k(ucode::ISSUE_TO_WRITE),
            k_zero5: k(0),
            k_one5: k(1),
            nearest: Constant::new(image.rounding == qekf_core::qformat::Rounding::Nearest),
            k_ops0: k(image.commands[0].op_word()),
            k_ops1: k(image.commands[1].op_word()),
            k_ops2: k(image.commands[2].op_word()),
            k_ops3: k(image.commands[3].op_word()),
            k_ops4: k(image.commands[4].op_word()),
            k_terms0: k(term_stream(image, &compact, 0)),
            k_terms1: k(term_stream(image, &compact, 1)),
            k_terms2: k(term_stream(image, &compact, 2)),
            k_terms3: k(term_stream(image, &compact, 3)),
            k_terms4: k(term_stream(image, &compact, 4)),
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
            haz_t: Default::default(),
            haz_d: Default::default(),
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
            t_pop: Default::default(),
            heads: Default::default(),
            opnd_a: Default::default(),
            rc_e: Default::default(),
            rc_b: Default::default(),
            root_u: Default::default(),
            ser_val: Default::default(),
            ser_sat: Default::default(),
            ser_wb: Default::default(),
            ser_err: Default::default(),
            units_busy: Default::default(),
            in_sy: Default::default(),
            ser_fail: Default::default(),
            ser_pass: Default::default(),
            hole: Default::default(),
            wb_val: Default::default(),
            wb_lane: Default::default(),
            pipe_busy: Default::default(),
            busy_now: Default::default(),
            start: Default::default(),
            e_op: Default::default(),
            e_term: Default::default(),
            u_op: Default::default(),
            u_term: Default::default(),
            u_pause: Default::default(),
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
            self, clock, state, ops_left, k, x_cmd, x_shift, x_last, x_rshift, x_fold_k, tmp, ser_x, ser_e, ser_thr, ser_dst, ser_sqrt, ser_slot,
            ser_pend, ser_cnt, ser_keep, ser_rz, cyc, satc, done_r, chain, pause_left, pausing
        );
        self.lane.clock.next = self.clock.val();
        self.sqrt.clock.next = self.clock.val();
        self.recip.clock.next = self.clock.val();
        self.op_rom.clock.next = self.clock.val();
        self.fetch.clock.next = self.clock.val();
        self.fetch.reset.next = self.reset.val();

        // Decode the op header and the term word at the heads of the prefetch queues.
        self.h_kind.next = self.op_rom.kind.val();
        self.h_n.next = self.op_rom.n.val();
        self.h_first.next = self.op_rom.first.val();
        self.h_sub.next = self.op_rom.sub.val();
        self.h_dst.next = self.op_rom.dst.val();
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
                } else if self.h_sub.val() {
                    // A subtracted dot's first Mul (its addend folded into a term chunk).
                    self.cmd.next = self.c_nmul.val();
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

        // Scoreboard: a read of a word with a write in flight stalls (TMP is read a clock
        // later, from its register, so its write-back stage does not stall). Pair 0's a is the
        // term word's (the fetch's `haz_t`) or the header's dst (the op ROM's `haz_d`), picked by
        // `own_load`; every other read is the fetch's `haz_b`. All three are registers, computed
        // a clock ahead from the queues' next heads and the next scoreboard (so no compare runs
        // into `go`): the op ROM reads the fetch's scoreboard and this clock's new entry
        // (`sb_push`, below with the fetch's).
        self.op_rom.sb_w.next = self.fetch.d_w.val().get_bits::<AHEAD>(0);
        self.op_rom.sb_dst.next = self.fetch.d_dst.val().get_bits::<AHEAD_DST_BITS>(0);
        self.haz_t.next = self.fetch.haz_t.val();
        self.haz_d.next = self.op_rom.haz_d.val();
        self.haz_a.next = self.haz_t.val();
        if self.own_load.val() {
            self.haz_a.next = self.haz_d.val();
        }
        self.in_run.next = self.state.q.val() == self.s_run.val();
        // The heads of the prefetch queues (registers): the op's header, and its term word
        // unless the command reads none (a Clear, a Load of dst).
        self.t_pop.next = self.uses_a.val() & !self.own_load.val();
        self.heads.next = self.op_rom.hv.val() & (self.fetch.hv.val() | !self.t_pop.val());
        // The serial op in flight (all registers): an op whose dst is its dst waits for its
        // write-back (a read of the result, or a write that must come after it: the op ROM's
        // `haz_s`, with the reads of it in the fetch's `haz_b`/`haz_t`), a second serial op
        // waits for it too (the unit free, one result in flight), and at the write-port hole no
        // command that writes issues (it would write back in the serial op's clock).
        self.hole.next = self.ser_pend.q.val() & (self.ser_cnt.q.val() == self.k_cnt_hole.val());
        self.go.next = self.in_run.val()
            & self.heads.val()
            & !((self.uses_a.val() & self.haz_a.val()) | (self.uses_b.val() & self.fetch.haz_b.val()))
            & !self.op_rom.haz_s.val()
            & !(self.is_serial.val() & self.ser_pend.q.val())
            & !(self.hole.val() & self.last_cmd.val());
        self.issue.next = self.go.val() & !self.is_serial.val();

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
        self.lane.b_fold.next = self.fetch.x_bfold.val();
        self.lane.kf.next = self.x_fold_k.q.val();
        self.lane.shift.next = self.x_shift.q.val();
        self.lane.last.next = self.x_last.q.val();
        self.lane.rshift.next = self.x_rshift.q.val();
        self.lane.nearest.next = self.nearest.val();

        // Issue.
        self.x_cmd.d.next = self.c_nop.val();
        self.x_last.d.next = false;
        self.fetch.go.next = self.go.val();
        self.fetch.own_load.next = self.own_load.val();
        // The fetch gates its pop and issue by `go` itself (`go` arrives last: its hazards a
        // clock ahead are computed for both values of `go` and picked by it).
        self.fetch.issue_if.next = !self.is_serial.val();
        self.fetch.wb.next = self.last_cmd.val();
        self.fetch.dst.next = self.h_dst.val();
        self.op_rom.sb_push.next = self.issue.val() & self.last_cmd.val();
        self.fetch.pop_if.next = self.t_pop.val();
        // A serial op's issue: its operand is read (registered in SX), its header latched (the
        // op ROM's head moves on once its failure is decided, in SY).
        if self.go.val() & self.is_serial.val() {
            self.state.d.next = self.s_sx.val();
            self.ser_dst.d.next = self.h_dst.val();
            self.ser_sqrt.d.next = self.is_sqrt.val();
            self.ser_slot.d.next = self.h_n.val();
        }
        if self.issue.val() {
            self.x_cmd.d.next = self.cmd.val();
            self.x_shift.d.next = self.shift.val();
            self.x_last.d.next = self.last_cmd.val();
            self.x_rshift.d.next = self.rshift.val();
            self.x_fold_k.d.next = self.op_rom.fold_k.val();
            if self.last_cmd.val() {
                self.k.d.next = self.k_zero4.val();
            } else {
                self.k.d.next = self.k_next.val();
            }
        }

        // Serial units (issue #14 part 3): register the operand and its threshold (SX); decide
        // the failure (SY) by an exact compare with the threshold of the unit's function, and
        // on a failure stop there (nothing after the op has issued: SX and SY issue nothing);
        // else start the unit (a square root in SY; a reciprocal the clock after, `ser_rz`,
        // when the memory's leading-zero count of x is registered) and issue on (RUN) while it
        // runs. The write-back comes `ser_cnt` clocks on, the same number for every op of a
        // kind ([`ucode::serial_clocks`]), from the unit's held result.
        if self.state.q.val() == self.s_sx.val() {
            self.ser_x.d.next = self.opnd_a.val();
            self.ser_e.d.next = self.sh.val().get_bits::<E_BITS>(0);
            self.ser_thr.d.next = self.k_recip_thr.val();
            if self.is_sqrt.val() {
                self.ser_thr.d.next = self.op_rom.sqrt_thr.val();
            }
            self.state.d.next = self.s_sy.val();
        }
        self.sqrt.start.next = false;
        self.recip.start.next = false;
        self.sqrt.x.next = signed_cast(self.ser_x.q.val());
        self.recip.x.next = signed_cast(self.ser_x.q.val());
        self.sqrt.e.next = signed_cast(self.ser_e.q.val());
        // The reciprocal's exponent: the memory's registered count of x, valid in the clock
        // after SY (the read port's word of the issue clock, registered twice: an op issued
        // from then on changes it only a clock later).
        self.rc_e.next = self.k_recip_e.val() - self.mem_lzc_a.val();
        self.recip.e.next = signed_cast(self.rc_e.val());
        self.rc_b.next = self.k_w10.val() - self.mem_lzc_a.val();
        self.op_rom.exp_we.next = false;
        self.op_rom.exp_waddr.next = self.ser_slot.q.val();
        self.op_rom.exp_wdata.next = self.rc_b.val();
        self.in_sy.next = self.state.q.val() == self.s_sy.val();
        // A negative x, or below the threshold (a zero root, a reciprocal that overflows).
        self.ser_fail.next = (self.ser_x.q.val() & self.k_sign_w.val()).any() | (self.ser_x.q.val() < self.ser_thr.q.val());
        self.ser_pass.next = self.in_sy.val() & !self.ser_fail.val();
        self.ser_rz.d.next = false;
        if self.in_sy.val() {
            if self.ser_fail.val() {
                self.state.d.next = self.s_drain.val();
            } else {
                self.state.d.next = self.s_run.val();
                if self.ser_sqrt.q.val() {
                    self.sqrt.start.next = true;
                } else {
                    self.ser_rz.d.next = true;
                }
            }
        }
        if self.ser_rz.q.val() {
            self.recip.start.next = true;
            self.op_rom.exp_we.next = true;
        }
        self.ser_wb.next = self.ser_pend.q.val() & (self.ser_cnt.q.val() == self.k_zero5.val());
        if self.ser_pend.q.val() {
            self.ser_cnt.d.next = self.ser_cnt.q.val() - self.k_one5.val();
            if self.ser_wb.val() {
                self.ser_pend.d.next = false;
            }
        }
        if self.go.val() & self.is_serial.val() {
            self.ser_pend.d.next = true;
            self.ser_cnt.d.next = self.k_cnt_recip.val();
            if self.is_sqrt.val() {
                self.ser_cnt.d.next = self.k_cnt_sqrt.val();
            }
        }
        if self.in_sy.val() & self.ser_fail.val() {
            self.ser_pend.d.next = false;
        }
        // The scoreboard's serial entry for the next clock's hazards (the fetch's and the op
        // ROM's): in flight now and still the next clock, `ser_pend & !ser_wb`, registered
        // (`ser_keep`, set below from the next `ser_pend` and `ser_cnt`). (Its first clocks, SX
        // and SY, issue nothing, so the hazards need not see the issue itself.)
        self.fetch.s_keep.next = self.ser_keep.q.val();
        self.fetch.s_dst.next = self.ser_dst.q.val();
        self.op_rom.s_keep.next = self.ser_keep.q.val();
        self.op_rom.s_dst.next = self.ser_dst.q.val();
        self.root_u.next = unsigned_cast(self.sqrt.root.val());
        self.ser_val.next = unsigned_cast(self.recip.q.val());
        self.ser_sat.next = false;
        // The unit's own error flags cannot be up at the write-back (SY stopped every operand
        // that raises them): if one were, its held result (0) is not written.
        self.ser_err.next = self.recip.not_positive.val() | self.recip.overflow.val();
        if self.ser_sqrt.q.val() {
            self.ser_val.next = self.root_u.val();
            self.ser_sat.next = self.sqrt.overflow.val();
            self.ser_err.next = self.sqrt.negative.val();
            if self.sqrt.overflow.val() {
                self.ser_val.next = self.k_max_w.val();
            }
        }

        // Op completion: the next header.
        self.op_take.next = (self.issue.val() & self.last_cmd.val()) | self.ser_pass.val();
        self.op_rom.pop.next = self.op_take.val();
        if self.op_take.val() {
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

        // Write-back: the lane's (the scoreboard's last stage) or a serial unit's (never in the
        // same clock: the hole); TMP is a register.
        self.wb_val.next = unsigned_cast(self.lane.y.val());
        self.mem_we.next = false;
        self.mem_waddr.next = self.fetch.d_dst.val().get_bits::<MEM_ADDR_BITS>(96);
        self.mem_wdata.next = self.wb_val.val();
        self.err_saturated.next = false;
        self.err_acc_overflow.next = false;
        self.err_not_pd.next = false;
        self.npd_pivot.next = self.h_n.val();
        self.wb_lane.next = self.fetch.d_w.val().get_bit(8) & self.lane.valid.val();
        if self.wb_lane.val() {
            if self.fetch.d_dst.val().get_bits::<MEM_ADDR_BITS>(96) == self.k_tmp.val() {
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
        if self.ser_wb.val() & !self.ser_err.val() {
            self.mem_waddr.next = self.ser_dst.q.val();
            self.mem_wdata.next = self.ser_val.val();
            if self.ser_dst.q.val() == self.k_tmp.val() {
                self.tmp.d.next = self.ser_val.val();
            } else {
                self.mem_we.next = true;
            }
            if self.ser_sat.val() {
                self.err_saturated.next = true;
                self.satc.d.next = self.satc.q.val() + self.k_one32.val();
            }
        }
        // A failing pivot: the op is still the op ROM's head (`npd_pivot` its n).
        if self.in_sy.val() & self.ser_fail.val() {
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
        // The drain waits for the serial op in flight (and, by the same clock, its unit).
        self.units_busy.next = self.sqrt.busy.val() | self.sqrt.done.val() | self.recip.busy.val() | self.recip.done.val();
        self.pipe_busy.next = self.fetch.d_w.val().any() | self.ser_pend.q.val() | self.units_busy.val();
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
        self.start.next = self.start_predict.val() | self.start_update.val() | self.start_step.val();
        self.u_op.next = self.k_ops3.val();
        self.u_term.next = self.k_terms3.val();
        self.u_pause.next = self.k_pause3.val();
        if self.rows.val() == self.k_rows_full.val() {
            if self.update_form.val() {
                self.u_op.next = self.k_ops2.val();
                self.u_term.next = self.k_terms2.val();
                self.u_pause.next = self.k_pause2.val();
            } else {
                self.u_op.next = self.k_ops1.val();
                self.u_term.next = self.k_terms1.val();
                self.u_pause.next = self.k_pause1.val();
            }
        } else if self.update_form.val() {
            self.u_op.next = self.k_ops4.val();
            self.u_term.next = self.k_terms4.val();
            self.u_pause.next = self.k_pause4.val();
        }
        self.e_op.next = self.u_op.val();
        self.e_term.next = self.u_term.val();
        self.e_pause.next = self.u_pause.val();
        if self.start_predict.val() | self.start_step.val() {
            self.e_op.next = self.k_ops0.val();
            self.e_term.next = self.k_terms0.val();
            self.e_pause.next = self.k_pause0.val();
        }
        // A step goes from the prediction's last op straight to the update's first (the
        // strobes are low by now, so the entry point is the update's).
        self.chain_go.next = self.op_take.val() & (self.ops_left.q.val() == self.k_one_op.val()) & self.chain.q.val();
        self.start_now.next = !self.busy_now.val() & self.start.val();
        // A start loads both prefetch queues with the command's streams (a step: the
        // prediction's, then the update's, which the queues take on their own); at a start,
        // or a step's update, the issue side loads its op count and pause point.
        self.op_rom.load.next = self.start_now.val();
        self.op_rom.e_first.next = self.e_op.val();
        self.op_rom.e_next.next = self.u_op.val();
        self.op_rom.chain.next = self.start_step.val();
        self.fetch.load.next = self.start_now.val();
        self.fetch.e_first.next = self.e_term.val();
        self.fetch.e_next.next = self.u_term.val();
        self.fetch.chain.next = self.start_step.val();
        self.op_rom.reset.next = self.reset.val();
        if self.chain_go.val() | self.start_now.val() {
            self.ops_left.d.next = self.e_op.val().get_bits::<OP_PTR_BITS>(13);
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
        // A resume continues a paused command where it stopped (the queues hold the next op
        // and its term words), as a new segment: the counters restart.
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
            self.ser_pend.d.next = false;
            self.ser_rz.d.next = false;
        }
        // `s_keep` of the next clock: the next `ser_pend` and `ser_cnt`, as set above.
        self.ser_keep.d.next = self.ser_pend.d.val() & (self.ser_cnt.d.val() != self.k_zero5.val());
    }
}

impl<const W: usize, const P: usize, const L: usize, const TB: usize, const LA: usize, const LW: usize, const S: usize> Clocked
    for Core<W, P, L, TB, LA, LW, S>
{
    fn clock_mut(&mut self) -> &mut Signal<In, Clock> {
        &mut self.clock
    }
}

/// Command `c`'s term stream ([`Stream`] at [`TERM_PTR_BITS`]): its first loop, the term words
/// its ops take (a dot one per lane command but a `Clear` or a `Load` of dst, any other op one),
/// and its jump in the term generator's loops ([`ucode::CompactImage`]).
pub fn term_stream(image: &UcodeImage, compact: &ucode::CompactImage, c: usize) -> u64 {
    let e = &image.commands[c];
    let l = &compact.commands[c];
    let (mut p, mut words) = (e.op_start, 0u32);
    for _ in 0..e.op_count {
        let h = image.ops[p as usize] as u64;
        let (kind, n, first) = (h & 3, ((h >> 2) & 0xF) as u32, (h >> 6) & 3);
        words +=
            if kind == ucode::KIND_DOT as u64 { n - (first == ucode::FIRST_CLEAR as u64 || first == ucode::FIRST_LOAD_DST as u64) as u32 } else { 1 };
        p = if e.op_jump_at != 0 && p + 1 == e.op_jump_at { e.op_jump_to } else { p + 1 };
    }
    let stream = Stream { start: l.start, count: words, jat: l.jump_at, jto: l.jump_to };
    stream.pack(TERM_PTR_BITS as u32) as u64
}
