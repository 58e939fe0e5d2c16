//! The op ROM ([`OpRom`]): the op headers of the microcode ROM, the shape table on their
//! output, the exponent file and the scale shifts of a header's slot (the format is
//! [`crate::hw::ucode`]'s).

use rust_hdl::prelude::*;

use crate::hw::bits::from_bits;
use crate::hw::fetch::{ahead_hazard, ahead_hazard_verilog, Issue, AHEAD, AHEAD_DST_BITS};
use crate::hw::mac::{RSHIFT_BITS, SHIFT_BITS};
use crate::hw::prefetch::{next_head_pick, prefetch_verilog, Prefetch, Stream};
use crate::hw::ucode::{UcodeImage, CMD_OP_BITS, EXP_BITS, MEM_ADDR_BITS, OP_BITS, OP_PTR_BITS, SHAPE_BITS, SHAPE_INDEX_BITS};

/// The op ROM with what hangs off its output: the fields of the header at the head of its
/// prefetch queue ([`crate::hw::prefetch`]: `load`, `e_first`, `chain`, `e_next`, `pop`, `hv`;
/// the ROM a registered read, `$readmemh`; `kind`, `n`, `first`, `sub`, `dst` as in
/// [`crate::hw::ucode`]), `shape` = the shape table at the header's shape index (a register
/// in the Verilog, looked up a clock ahead from the queue's next head like `haz_d`),
/// and the exponent file (written at the clock edge: `exp_we`, `exp_waddr`, `exp_wdata` = b)
/// with the scale shifts of the header's slot: `s = c + b` (c = `shape[9:0]`), `scale_psh =
/// -s` if s < 0, else `scale_rsh = s` (both clamped to their ports; the encoder keeps s in
/// range). `haz_d`: the header's dst has a write in flight in the core's scoreboard, a
/// register computed a clock ahead from the next head and the next scoreboard
/// (`ahead_hazard_verilog`; `sb_w`, `sb_dst`: the term fetch's `d_w`, `d_dst` but the last
/// stage; `sb_push`: the core issues a write of the head's dst this clock). `fold_k`: the
/// W-bit constant `+/-2^d` of a folded addend's pair for the head's shape and `sub`
/// ([`UcodeImage::fold_const`]; 0 where the shape does not fold), a second table on the same
/// fields as the shape table's (a table of the constant, no shift after it; registered a clock ahead like `shape`).
/// `sqrt_thr`: a square root's failure threshold for the head's shape (the root of x fails iff
/// `x < sqrt_thr`, [`crate::hw::sqrt::sqrt_fail_threshold`] of the shape's e; 0 for shapes no
/// square root uses), a third table on the shape index, registered a clock ahead like `shape`.
/// `haz_s`: the header's dst is the pending serial op's (`s_keep`: a serial op is in flight and
/// still will be the next clock; `s_dst` its dst), a register computed a clock ahead from the
/// next head like `haz_d` (the core holds every command of such an op: a read of the serial
/// result, or a write before it). Everything here is combinational on
/// registers, so the sequencer reads it without a combinational path back to its own outputs.
/// An op header's `dst` field (`[25:14]`, `hw::ucode`'s header table; `q0[25:14]` in the
/// Verilog below).
fn header_dst(h: u64) -> u32 {
    ((h >> 14) & 0xFFF) as u32
}

#[derive(LogicBlock)]
pub struct OpRom<const W: usize> {
    pub clock: Signal<In, Clock>,
    pub load: Signal<In, Bit>,
    pub e_first: Signal<In, Bits<{ CMD_OP_BITS }>>,
    pub chain: Signal<In, Bit>,
    pub e_next: Signal<In, Bits<{ CMD_OP_BITS }>>,
    pub pop: Signal<In, Bit>,
    pub reset: Signal<In, Bit>,
    pub hv: Signal<Out, Bit>,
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
    pub fold_k: Signal<Out, Bits<W>>,
    pub sb_w: Signal<In, Bits<AHEAD>>,
    pub sb_dst: Signal<In, Bits<AHEAD_DST_BITS>>,
    pub sb_push: Signal<In, Bit>,
    pub haz_d: Signal<Out, Bit>,
    pub s_keep: Signal<In, Bit>,
    pub s_dst: Signal<In, Bits<MEM_ADDR_BITS>>,
    pub haz_s: Signal<Out, Bit>,
    pub sqrt_thr: Signal<Out, Bits<W>>,
    _rom: Vec<u64>,
    _shapes: Vec<u64>,
    /// `fold_k` by `shape << 1 | sub` (the foldable shapes only).
    _fold: Vec<(u64, u64)>,
    _exp: [u64; 16],
    _queue: Prefetch<u64>,
    _file: String,
    /// Each command's op stream (packed) with the headers of its first two ops (the queue's
    /// first two words after a load).
    _first: Vec<(u64, u64, u64)>,
    /// `haz_d`'s register.
    _haz: bool,
    /// `haz_s`'s register.
    _hazs: bool,
    /// `sqrt_thr` by shape index (the square roots' shapes only).
    _thr: Vec<(u64, u64)>,
}

impl<const W: usize> OpRom<W> {
    pub fn new(image: &UcodeImage, file: &str) -> Self {
        assert!(image.ops.len() <= 1 << OP_PTR_BITS && image.shapes.len() <= 1 << SHAPE_INDEX_BITS);
        OpRom {
            clock: Default::default(),
            load: Default::default(),
            e_first: Default::default(),
            chain: Default::default(),
            e_next: Default::default(),
            pop: Default::default(),
            reset: Default::default(),
            hv: Default::default(),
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
            fold_k: Default::default(),
            sb_w: Default::default(),
            sb_dst: Default::default(),
            sb_push: Default::default(),
            haz_d: Default::default(),
            s_keep: Default::default(),
            s_dst: Default::default(),
            haz_s: Default::default(),
            sqrt_thr: Default::default(),
            _rom: image.ops.iter().map(|&w| w as u64).collect(),
            _shapes: image.shapes.iter().map(|&w| w as u64).collect(),
            _fold: (0..image.shapes.len() as u32)
                .flat_map(|sh| [false, true].map(|sub| (sh, sub)))
                .filter_map(|(sh, sub)| {
                    let k = image.fold_const(sh, sub)?;
                    Some(((sh as u64) << 1 | sub as u64, (k as u64) & ((1u64 << W) - 1)))
                })
                .collect(),
            _exp: [0; 16],
            _queue: Prefetch::default(),
            _file: file.into(),
            _first: image
                .commands
                .iter()
                .map(|c| {
                    let s = Stream::unpack(c.op_word() as u128, OP_PTR_BITS as u32);
                    assert!(s.count >= 2, "the op ROM's queue reads a command's first two headers from a table: a command with fewer ops");
                    let second = if s.start + 1 == s.jat { s.jto } else { s.start + 1 };
                    let w = |a: u32| image.ops.get(a as usize).copied().unwrap_or(0) as u64;
                    (c.op_word(), w(s.start), w(second))
                })
                .collect(),
            _haz: false,
            _hazs: false,
            _thr: sqrt_thresholds(image),
        }
    }
}

/// `(shape index, threshold)` of every shape a square root's header names
/// ([`crate::hw::sqrt::sqrt_fail_threshold`] of its e, [`UcodeImage::sqrt_e`]).
fn sqrt_thresholds(image: &UcodeImage) -> Vec<(u64, u64)> {
    let mut shapes: Vec<u32> = image.ops.iter().filter(|&&h| h & 3 == crate::hw::ucode::KIND_SQRT).map(|&h| (h >> 9) & 0x1F).collect();
    shapes.sort_unstable();
    shapes.dedup();
    shapes.into_iter().map(|sh| (sh as u64, crate::hw::sqrt::sqrt_fail_threshold(image.word_bits, image.sqrt_e(sh)))).collect()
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

impl<const W: usize> Logic for OpRom<W> {
    fn update(&mut self) {
        if self.clock.pos_edge() {
            let load = self.load.val().then(|| {
                let s = |v: u128| Stream::unpack(v, OP_PTR_BITS as u32);
                let second = self.chain.val().then(|| s(from_bits(self.e_next.val())));
                (s(from_bits(self.e_first.val())), second)
            });
            // The scoreboard's new entry is a write of the head's dst (before the edge).
            let dst = header_dst(self._queue.head_or_default());
            let (sb_w, sb_dst, push) = (from_bits(self.sb_w.val()), from_bits(self.sb_dst.val()), self.sb_push.val());
            let reset = self.reset.val();
            let rom = &self._rom;
            self._queue.clock(reset, load, self.pop.val(), OP_PTR_BITS as u32, |a| rom.get(a as usize).copied().unwrap_or(0));
            let next = header_dst(self._queue.head_or_default());
            self._haz = !reset && ahead_hazard(sb_w, sb_dst, push, dst, next);
            self._hazs = !reset && self.s_keep.val() && next == from_bits(self.s_dst.val()) as u32;
            if self.exp_we.val() {
                self._exp[self.exp_waddr.val().index()] = self.exp_wdata.val().to_u64();
            }
        }
        let h = self._queue.head_or_default();
        self.hv.next = self._queue.head().is_some();
        let shape = self._shapes.get(((h >> 9) & 0x1F) as usize).copied().unwrap_or(0);
        let (psh, rsh) = scale_ports(shape & 0x3FF, self._exp[((h >> 2) & 0xF) as usize]);
        self.kind.next = (h & 3).into();
        self.n.next = ((h >> 2) & 0xF).into();
        self.first.next = ((h >> 6) & 3).into();
        self.sub.next = (h >> 8) & 1 == 1;
        self.dst.next = u64::from(header_dst(h)).into();
        self.shape.next = shape.into();
        self.scale_psh.next = psh.into();
        self.scale_rsh.next = rsh.into();
        let fi = (h >> 8) & 0x3F;
        self.fold_k.next = self._fold.iter().find(|&&(i, _)| i == fi).map_or(0, |&(_, k)| k).into();
        self.haz_d.next = self._haz;
        self.haz_s.next = self._hazs;
        let si = (h >> 9) & 0x1F;
        self.sqrt_thr.next = self._thr.iter().find(|&&(i, _)| i == si).map_or(0, |&(_, t)| t).into();
    }

    fn connect(&mut self) {
        self.hv.connect();
        self.kind.connect();
        self.n.connect();
        self.first.connect();
        self.sub.connect();
        self.dst.connect();
        self.shape.connect();
        self.scale_psh.connect();
        self.scale_rsh.connect();
        self.fold_k.connect();
        self.haz_d.connect();
        self.haz_s.connect();
        self.sqrt_thr.connect();
    }

    fn hdl(&self) -> Verilog {
        let mut cases = String::new();
        for (i, v) in self._shapes.iter().enumerate() {
            cases += &format!("      5'd{i}: shape_of = {SHAPE_BITS}'h{v:x};\n");
        }
        if self._shapes.len() < 1 << SHAPE_INDEX_BITS {
            cases += &format!("      default: shape_of = {SHAPE_BITS}'h0;\n");
        }
        let mut fold = String::new();
        for &(i, k) in &self._fold {
            fold += &format!("      6'd{i}: fold_of = {W}'h{k:x};\n");
        }
        let mut thr = String::new();
        for &(i, t) in &self._thr {
            thr += &format!("      5'd{i}: thr_of = {W}'h{t:x};\n");
        }
        let (haz_decl, haz_stmt) =
            ahead_hazard_verilog("hazd_q", &|w| vec![format!("{w}[25:14]")], "sb_w", "sb_dst", "q0[25:14]", None, Issue::Direct { push: "sb_push" });
        let pick = |x: &str| next_head_pick(|w| format!("{x}_{w}"), "pop");
        let init: String = (0..16).map(|i| format!("   e[{i}] = {EXP_BITS}'d0;\n")).collect();
        Verilog::Custom(format!(
            "\
// Op ROM (src/hw/coproc/op_rom.rs): {n} x {OP_BITS} bits from {file}, registered read,
// through its prefetch queue; the shape table on the queue's head; the exponent file and the
// scale shifts of the head's slot.
reg [{om1}:0] rom [0:{nm1}];
{queue}
reg [{em1}:0] e [0:15];
reg hazd_q;
// The shape table's and the fold constants' words of the head, registered a clock ahead from
// the queue's next head (as the hazards; both tables are constants): the table lookup after
// the head register ran on through the scale add and its negation into the core's shift
// register (13.45 ns, the critical path at L = 4). Read only with a word at the head.
reg [{sm1}:0] shape_q;
reg [{wm1}:0] fold_q;
reg [{wm1}:0] thr_q;
// The square roots' failure thresholds by shape (x < thr fails: a negative radicand or a zero
// root), registered a clock ahead like the shape.
function automatic [{wm1}:0] thr_of(input [4:0] i);
   case (i)
{thr}      default: thr_of = {W}'d0;
   endcase
endfunction
// haz_s: the next head's dst is the pending serial op's (s_keep, s_dst), the three compares
// from registers and the queue's update picking last, as the hazards.
reg hazs_q;
wire hs_q0 = q0[25:14] == s_dst;
wire hs_q1 = q1[25:14] == s_dst;
wire hs_dout = dout[25:14] == s_dst;
function automatic [{sm1}:0] shape_of(input [4:0] i);
   case (i)
{cases}   endcase
endfunction
function automatic [{wm1}:0] fold_of(input [5:0] i);
   case (i)
{fold}      default: fold_of = {W}'d0;
   endcase
endfunction
// The tables of each word the next head may be (q0, q1, dout), picked by the queue's update
// last (as the hazards): `pop` comes from the sequencer's issue decision, so it meets one
// multiplexer, not the multiplexer and the tables after it.
(* keep *) wire [{sm1}:0] sh_q0 = shape_of(q0[13:9]);
(* keep *) wire [{sm1}:0] sh_q1 = shape_of(q1[13:9]);
(* keep *) wire [{sm1}:0] sh_dout = shape_of(dout[13:9]);
(* keep *) wire [{wm1}:0] fk_q0 = fold_of(q0[13:8]);
(* keep *) wire [{wm1}:0] fk_q1 = fold_of(q1[13:8]);
(* keep *) wire [{wm1}:0] fk_dout = fold_of(dout[13:8]);
(* keep *) wire [{wm1}:0] th_q0 = thr_of(q0[13:9]);
(* keep *) wire [{wm1}:0] th_q1 = thr_of(q1[13:9]);
(* keep *) wire [{wm1}:0] th_dout = thr_of(dout[13:9]);
initial begin
   $readmemh(\"{file}\", rom);
   hazd_q = 1'b0;
   hazs_q = 1'b0;
   thr_q = {W}'d0;
   shape_q = {SHAPE_BITS}'d0;
   fold_q = {W}'d0;
{init}end
{haz_decl}always @(posedge clock) begin
   if (exp_we) e[exp_waddr] <= exp_wdata;
   shape_q <= {pick_sh};
   fold_q <= {pick_fk};
   thr_q <= {pick_th};
   hazs_q <= !reset && s_keep && ({pick_hs});
{haz_stmt}end
always @(*) haz_d = hazd_q;
always @(*) haz_s = hazs_q;
always @(*) sqrt_thr = thr_q;
always @(*) begin
   hv = v0;
   kind = q0[1:0];
   n = q0[5:2];
   first = q0[7:6];
   sub = q0[8];
   dst = q0[25:14];
end
always @(*) shape = shape_q;
// A folded addend's constant by (shape, sub).
always @(*) fold_k = fold_q;
wire [{em1}:0] s = shape[{em1}:0] + e[q0[5:2]];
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
            sm1 = SHAPE_BITS - 1,
            wm1 = W - 1,
            em1 = EXP_BITS - 1,
            em2 = EXP_BITS - 2,
            hi = EXP_BITS - 6,
            hi2 = EXP_BITS - 8,
            file = self._file,
            queue = prefetch_verilog(OP_BITS, OP_PTR_BITS, "rom", self._rom.len(), &self._first),
            pick_sh = pick("sh"),
            pick_fk = pick("fk"),
            pick_th = pick("th"),
            pick_hs = pick("hs"),
        ))
    }
}
