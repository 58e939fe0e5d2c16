//! The term fetch: the term stream, the write-back scoreboard and the X-stage operand flags of
//! the core ([`super::coproc::Core`]), for L operand pairs per lane command.
//!
//! A term word ([`super::ucode`]) holds L `(a, b)` address pairs (L > 1: 25 bits each, the
//! top bit `z` marking a zero pair). The words come from the term generator
//! ([`super::termgen`], model [`super::ucode::LoopGen`]): the loop ROM of
//! [`super::ucode::CompactImage`] expanded one word per read of the prefetch queue (the term
//! stream's entry points name loops: [`super::ucode::CompactEntry`]). Every output the sequencer reads is a register or
//! combinational on this block's registers only (the ROM's output word and the scoreboard),
//! and every input is consumed at the clock edge: so the core's one `always @(*)` process and
//! this block's never form a combinational loop in Verilator's eyes, whatever L is.
//!
//! | port | dir | what |
//! | --- | --- | --- |
//! | `load`, `e_first`, `chain`, `e_next` | in | a command starts: its term stream (and a step's second), [`super::prefetch`] |
//! | `pop_if` | in | the sequencer takes the head word if it goes (`pop = go && pop_if`: the queue's next word is the head the next clock) |
//! | `hv` | out | the queue's head holds a word |
//! | `issue_if`, `wb`, `dst` | in | a lane command issues if the sequencer goes (`issue = go && issue_if`; `wb`: it is its dot's last, writing `dst`): the scoreboard's stage 1 |
//! | `reset` | in | drops every write in flight |
//! | `go`, `own_load` | in | the command reads its operands now: register the X-stage flags (`own_load`: pair 0's a is the header's dst, never TMP); `go` arrives last, so it gates `pop_if` and `issue_if` here, and the hazards a clock ahead are computed for both of its values and picked by it |
//! | `d_w`, `d_dst` | out | the scoreboard, [`DEPTH`] stages packed: bit s of `d_w` a write in flight in stage s + 1 (1 = X stage ... `DEPTH` = write-back), its word at `d_dst[12s + 11 : 12s]` |
//! | `raddr_a`, `raddr_b` | out | the L pairs' read addresses (12 bits each, pair j at `[12j + 11 : 12j]`) |
//! | `haz_b` | out | a read of pair 0's b or of any other pair's a or b has a write in flight (pair 0's a is the core's: it may be the header's dst); a register in the Verilog, computed a clock ahead from the next head and the next scoreboard (`ahead_hazard_verilog`) |
//! | `haz_t` | out | pair 0's a of the head word has a write in flight (the core uses it unless the op reads the header's dst, whose hazard is the op ROM's `haz_d`); a register as `haz_b` |
//! | `x_atmp`, `x_btmp`, `x_bzero`, `x_bfold` | out | per pair, for the operands now at the memory's outputs: a reads TMP, b reads TMP, b is a zero pair's, b is a folded addend's constant (`b` = [`ucode::FOLD_FIELD`], a compare into a register like TMP's) (L bits) |
//! | `x_atmp0` | out | `x_atmp[0]` |
//! | `s_keep`, `s_dst` | in | a serial op (square root, reciprocal) is in flight and still will be the next clock, writing `s_dst` (the core's registers): `haz_b` and `haz_t` take reads of `s_dst` as hazards too (TMP included: a serial result is read the clock after its write-back, [`crate::hw::ucode::cycle_model`]) |

use rust_hdl::prelude::*;

use std::cell::{Cell, RefCell};
use std::sync::Arc;

use super::bits::{from_bits, to_bits};
use super::prefetch::{prefetch_gen_verilog, Prefetch, Stream};
use super::ucode::{self, CompactImage, GenStream, GenWord, LoopGen, MEM_ADDR_BITS, TERM_PTR_BITS, TMP_FIELD};

/// A term word as its L pairs `(a, b, z)` (at most 8).
type Pairs = [(u32, u32, bool); 8];

/// Width of a packed term stream ([`Stream::pack`] at [`TERM_PTR_BITS`]).
pub const TERM_STREAM_BITS: usize = 4 * TERM_PTR_BITS;

/// Scoreboard depth: a command's write-back is [`ucode::ISSUE_TO_WRITE`] clocks after its issue.
pub const DEPTH: usize = ucode::ISSUE_TO_WRITE as usize;
/// Width of the packed `d_dst` port.
pub const DST_BITS: usize = DEPTH * MEM_ADDR_BITS;

/// The term fetch for term words of TB bits, L pairs, LA = 12 L address bits.
#[derive(LogicBlock)]
pub struct TermFetch<const TB: usize, const L: usize, const LA: usize> {
    pub clock: Signal<In, Clock>,
    pub reset: Signal<In, Bit>,
    pub load: Signal<In, Bit>,
    pub e_first: Signal<In, Bits<TERM_STREAM_BITS>>,
    pub chain: Signal<In, Bit>,
    pub e_next: Signal<In, Bits<TERM_STREAM_BITS>>,
    pub pop_if: Signal<In, Bit>,
    pub hv: Signal<Out, Bit>,
    pub issue_if: Signal<In, Bit>,
    pub wb: Signal<In, Bit>,
    pub dst: Signal<In, Bits<MEM_ADDR_BITS>>,
    pub go: Signal<In, Bit>,
    pub own_load: Signal<In, Bit>,
    pub d_w: Signal<Out, Bits<DEPTH>>,
    pub d_dst: Signal<Out, Bits<DST_BITS>>,
    pub raddr_a: Signal<Out, Bits<LA>>,
    pub raddr_b: Signal<Out, Bits<LA>>,
    pub haz_b: Signal<Out, Bit>,
    pub haz_t: Signal<Out, Bit>,
    pub x_atmp: Signal<Out, Bits<L>>,
    pub x_btmp: Signal<Out, Bits<L>>,
    pub x_bzero: Signal<Out, Bits<L>>,
    pub x_bfold: Signal<Out, Bits<L>>,
    pub x_atmp0: Signal<Out, Bit>,
    pub s_keep: Signal<In, Bit>,
    pub s_dst: Signal<In, Bits<MEM_ADDR_BITS>>,
    /// The loops the generator expands, and its model.
    _compact: Arc<CompactImage>,
    _gen: RefCell<LoopGen>,
    _file: String,
    _regs: FetchRegs,
    _queue: Prefetch<Pairs>,
    _outputs_set: bool,
}

/// The registers of [`TermFetch`] (the names of its Verilog).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
struct FetchRegs {
    /// `(write, dst)` of stages 1..=DEPTH.
    d: [(bool, u32); DEPTH],
    x_atmp: u32,
    x_btmp: u32,
    x_bzero: u32,
    x_bfold: u32,
    /// `(s_keep, s_dst)` registered: the serial op's write pending this clock.
    s: (bool, u32),
}

impl<const TB: usize, const L: usize, const LA: usize> TermFetch<TB, L, LA> {
    /// The fetch of the term stream of `compact`'s loops (the term loop ROM read at `file` by
    /// the Verilog's `$readmemh`), expanded by the term generator ([`super::termgen`]).
    pub fn new(compact: Arc<CompactImage>, file: &str) -> Self {
        assert!(
            TB == ucode::term_bits(L as u32) && LA == MEM_ADDR_BITS * L && !compact.loops.is_empty() && L <= 8,
            "TermFetch<TB, L, LA> needs TB = term_bits(L), LA = 12 L"
        );
        assert!(compact.loops.len() <= 1 << TERM_PTR_BITS);
        TermFetch {
            clock: Default::default(),
            reset: Default::default(),
            load: Default::default(),
            e_first: Default::default(),
            chain: Default::default(),
            e_next: Default::default(),
            pop_if: Default::default(),
            hv: Default::default(),
            issue_if: Default::default(),
            wb: Default::default(),
            dst: Default::default(),
            go: Default::default(),
            own_load: Default::default(),
            d_w: Default::default(),
            d_dst: Default::default(),
            raddr_a: Default::default(),
            raddr_b: Default::default(),
            haz_b: Default::default(),
            haz_t: Default::default(),
            x_atmp: Default::default(),
            x_btmp: Default::default(),
            x_bzero: Default::default(),
            x_bfold: Default::default(),
            x_atmp0: Default::default(),
            s_keep: Default::default(),
            s_dst: Default::default(),
            _gen: RefCell::new(LoopGen::new(compact.clone(), L as u32, GenStream::Terms)),
            _compact: compact,
            _file: file.into(),
            _regs: FetchRegs::default(),
            _queue: Prefetch::default(),
            _outputs_set: false,
        }
    }

    /// Pair `j` of the head word (an empty queue: all zero).
    fn pair(&self, head: Pairs, j: usize) -> (u32, u32, bool) {
        head[j]
    }

    fn hazard(&self, x: u32) -> bool {
        let d = &self._regs.d;
        d[..DEPTH - 1].iter().any(|&(w, dst)| w && dst == x)
            || (d[DEPTH - 1].0 && d[DEPTH - 1].1 == x && x != TMP_FIELD)
            || (self._regs.s.0 && self._regs.s.1 == x)
    }
}

/// The scoreboard stages a hazard computed a clock ahead reads (`ahead_hazard_verilog`):
/// stages 0..DEPTH-2 (the last leaves), packed as `d_w`, `d_dst`.
pub const AHEAD: usize = DEPTH - 1;
/// Width of the packed `d_dst` of the [`AHEAD`] stages.
pub const AHEAD_DST_BITS: usize = AHEAD * MEM_ADDR_BITS;

/// The next clock's hazard for a read of `x`, from this clock's scoreboard (stages
/// 0..DEPTH-2 packed in `d_w`, `d_dst`: they move on one stage, the write-back stage, the
/// last, not stalling a read of TMP) and its new entry (`push`: a write of `dst`): what
/// `ahead_hazard_verilog` registers.
pub(crate) fn ahead_hazard(d_w: u128, d_dst: u128, push: bool, dst: u32, x: u32) -> bool {
    (push && dst == x)
        || (0..AHEAD).any(|s| {
            let (w, d) = ((d_w >> s) & 1 == 1, ((d_dst >> (MEM_ADDR_BITS * s)) & 0xFFF) as u32);
            w && d == x && (s + 1 < DEPTH - 1 || x != TMP_FIELD)
        })
}

impl<const TB: usize, const L: usize, const LA: usize> Logic for TermFetch<TB, L, LA> {
    fn update(&mut self) {
        // Every output is a register or a function of registers: recompute them only when the
        // registers change (an edge), and once at the start.
        let edge = self.clock.pos_edge();
        if !edge && self._outputs_set {
            return;
        }
        self._outputs_set = true;
        if edge {
            let old = self._regs;
            let head = self._queue.head_or_default();
            let mut r = old;
            let reset = self.reset.val();
            for s in (1..DEPTH).rev() {
                r.d[s] = (old.d[s - 1].0 && !reset, old.d[s - 1].1);
            }
            let issue = self.go.val() && self.issue_if.val();
            r.d[0].0 = issue && self.wb.val() && !reset;
            r.s = (self.s_keep.val() && !reset, from_bits(self.s_dst.val()) as u32);
            if issue {
                r.d[0].1 = from_bits(self.dst.val()) as u32;
            }
            if self.go.val() {
                let (mut xa, mut xb, mut xz, mut xf) = (0, 0, 0, 0);
                for j in 0..L {
                    let (a, b, z) = self.pair(head, j);
                    let a_tmp = a == TMP_FIELD && !(j == 0 && self.own_load.val());
                    xa |= (a_tmp as u32) << j;
                    xb |= ((b == TMP_FIELD) as u32) << j;
                    xz |= (z as u32) << j;
                    xf |= ((b == ucode::FOLD_FIELD) as u32) << j;
                }
                (r.x_atmp, r.x_btmp, r.x_bzero, r.x_bfold) = (xa, xb, xz, xf);
            }
            self._regs = r;
            let load = self.load.val().then(|| {
                let s = |v: u128| Stream::unpack(v, TERM_PTR_BITS as u32);
                let second = self.chain.val().then(|| s(from_bits(self.e_next.val())));
                (s(from_bits(self.e_first.val())), second)
            });
            // The generator steps exactly when the queue reads (its word into `dout`).
            let gen = &self._gen;
            if let Some((first, second)) = load {
                gen.borrow_mut().load_streams(first, second);
            }
            let read = Cell::new(false);
            self._queue.clock(reset, load, self.go.val() && self.pop_if.val(), TERM_PTR_BITS as u32, |_| {
                read.set(true);
                let w = gen.borrow_mut().clock(true);
                let mut p: Pairs = Default::default();
                if let Some(GenWord::Term(w)) = &w {
                    for (j, pj) in p.iter_mut().enumerate().take(L) {
                        *pj = ucode::word_pair(w, j, L as u32);
                    }
                }
                p
            });
            if !read.get() {
                gen.borrow_mut().clock(false);
            }
        }
        let r = self._regs;
        let head = self._queue.head_or_default();
        self.hv.next = self._queue.head().is_some();
        let (mut ra, mut rb, mut haz) = (0u128, 0u128, false);
        for j in 0..L {
            let (a, b, _) = self.pair(head, j);
            ra |= (a as u128) << (MEM_ADDR_BITS * j);
            rb |= (b as u128) << (MEM_ADDR_BITS * j);
            haz |= self.hazard(b) || (j > 0 && self.hazard(a));
        }
        self.d_w.next = to_bits(r.d.iter().enumerate().map(|(s, d)| (d.0 as u128) << s).sum());
        self.d_dst.next = to_bits(r.d.iter().enumerate().map(|(s, d)| (d.1 as u128) << (MEM_ADDR_BITS * s)).sum());
        self.raddr_a.next = to_bits(ra);
        self.raddr_b.next = to_bits(rb);
        self.haz_b.next = haz;
        self.haz_t.next = self.hazard(self.pair(head, 0).0);
        self.x_atmp.next = to_bits(r.x_atmp as u128);
        self.x_btmp.next = to_bits(r.x_btmp as u128);
        self.x_bzero.next = to_bits(r.x_bzero as u128);
        self.x_bfold.next = to_bits(r.x_bfold as u128);
        self.x_atmp0.next = r.x_atmp & 1 == 1;
    }

    fn connect(&mut self) {
        self.hv.connect();
        self.d_w.connect();
        self.d_dst.connect();
        self.raddr_a.connect();
        self.raddr_b.connect();
        self.haz_b.connect();
        self.haz_t.connect();
        self.x_atmp.connect();
        self.x_btmp.connect();
        self.x_bzero.connect();
        self.x_bfold.connect();
        self.x_atmp0.connect();
    }

    fn hdl(&self) -> Verilog {
        Verilog::Custom(fetch_verilog(TB, L, &self._compact, &self._file))
    }
}

/// How the queue's pop and the scoreboard's push reach [`ahead_hazard_verilog`]'s register.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Issue<'a> {
    /// The block's `pop` and the push's condition `push` as they are.
    Direct { push: &'a str },
    /// `pop = go && pop_if`, `push = go && push_if`, where `go` is the sequencer's late issue
    /// decision: the register's next value is computed for both values of `go` apart
    /// (`{reg}_g1`, `{reg}_g0`, kept as nets of their own) and `go` picks between them last,
    /// so `go` meets one multiplexer before the register, not the queue's pick and the push's
    /// compare (through them, `go` into `hazt_q` was the critical path at L = 4, 13.95 ns).
    Split { go: &'a str, pop_if: &'a str, push_if: &'a str },
}

/// Hazard register `reg` computed a clock ahead, in a block with a prefetch queue
/// ([`super::prefetch`]'s `q0`, `q1`, `dout`, `v0`, `v1`, `load`, `pop`, and `reset`): high the
/// clock after when a read of the next head (`reads(w)`: its addresses in word `w`, for `w` =
/// `q0`, `q1`, `dout`) has a write in flight in the next scoreboard, i.e. in stages
/// 0..DEPTH-2 of the packed scoreboard `dw`, `dd` (as [`TermFetch`]'s `d_w`, `d_dst`) shifted
/// on (the write-back stage, the last, excepts TMP: it is read from its register) or in this
/// clock's new entry (a push, [`Issue`]: a write of `dst`), or (`serial` = `(keep, sdst)`) a
/// serial op's write of `sdst` pending the next clock. The compares with the scoreboard run
/// from registers; the queue's update (`load`, the pop) and the push pick among them last.
/// Returns the declarations and the statement for the block's `always @(posedge clock)`.
pub(crate) fn ahead_hazard_verilog(
    reg: &str,
    reads: &dyn Fn(&str) -> Vec<String>,
    dw: &str,
    dd: &str,
    dst: &str,
    serial: Option<(&str, &str)>,
    issue: Issue<'_>,
) -> (String, String) {
    let am1 = MEM_ADDR_BITS - 1;
    let tmp = format!("{MEM_ADDR_BITS}'h{TMP_FIELD:x}");
    let w_at = |s: usize| super::mac::bit_select(dw, s, DEPTH);
    let d_at = |s: usize| format!("{dd}[{}:{}]", MEM_ADDR_BITS * s + am1, MEM_ADDR_BITS * s);
    let hz_next = |x: &str| {
        let mut t: Vec<String> = (0..DEPTH - 2).map(|s| format!("({} && {} == {x})", w_at(s), d_at(s))).collect();
        t.push(format!("({} && {} == {x} && {x} != {tmp})", w_at(DEPTH - 2), d_at(DEPTH - 2)));
        if let Some((keep, sdst)) = serial {
            t.push(format!("({keep} && {sdst} == {x})"));
        }
        t.join(" || ")
    };
    let push_if = match issue {
        Issue::Direct { push } => push,
        Issue::Split { push_if, .. } => push_if,
    };
    let mut pre = String::new();
    for w in ["q0", "q1", "dout"] {
        let xs = reads(w);
        let old: Vec<String> = xs.iter().map(|x| format!("({})", hz_next(x))).collect();
        let new: Vec<String> = xs.iter().map(|x| format!("({dst} == {x})")).collect();
        pre += &format!(
            "wire {reg}_n_{w} = {};\nwire {reg}_d_{w} = {};\nwire {reg}_x_{w} = {reg}_n_{w} || (({push_if}) && {reg}_d_{w});\n",
            old.join("\n   || "),
            new.join(" || ")
        );
    }
    let pick = |x: &str, pop: &str| super::prefetch::next_head_pick(|w| format!("{reg}_{x}_{w}"), pop);
    let stmt = match issue {
        Issue::Direct { .. } => format!("   {reg} <= !reset && ({});\n", pick("x", "pop")),
        Issue::Split { go, pop_if, .. } => {
            // go = 0: no pop, no push (the queue's head stays; only the scoreboard moves on).
            pre += &format!(
                "(* keep *) wire {reg}_g1 = {};\n(* keep *) wire {reg}_g0 = load ? {reg}_n_q0 : (!v0 ? {reg}_n_dout : {reg}_n_q0);\n",
                pick("x", pop_if)
            );
            format!("   {reg} <= !reset && ({go} ? {reg}_g1 : {reg}_g0);\n")
        }
    };
    (pre, stmt)
}

fn fetch_verilog(tb: usize, l: usize, compact: &CompactImage, file: &str) -> String {
    let am1 = MEM_ADDR_BITS - 1;
    let tmp = format!("{MEM_ADDR_BITS}'h{TMP_FIELD:x}");
    let mut fields = String::new();
    let fold = format!("{MEM_ADDR_BITS}'h{:x}", ucode::FOLD_FIELD);
    let (mut ra, mut rb, mut xa, mut xb, mut xz, mut xf) = (vec![], vec![], vec![], vec![], vec![], vec![]);
    let dw = |s: usize| super::mac::bit_select("d_w", s, DEPTH);
    let dd = |s: usize| format!("d_dst[{}:{}]", MEM_ADDR_BITS * s + am1, MEM_ADDR_BITS * s);
    // `haz_b` and `haz_t` a clock ahead (the compares of the 2 L reads into `go`).
    let reads_b = |w: &str| {
        let mut xs = vec![];
        for j in 0..l {
            let base = if l == 1 { 0 } else { 25 * j };
            xs.push(format!("{w}[{}:{}]", base + 23, base + 12));
            if j > 0 {
                xs.push(format!("{w}[{}:{base}]", base + 11));
            }
        }
        xs
    };
    let reads_t = |w: &str| vec![format!("{w}[{am1}:0]")];
    let serial = Some(("s_keep", "s_dst"));
    let split = Issue::Split { go: "go", pop_if: "pop_if", push_if: "issue_if && wb" };
    let (pre_b, shift_b) = ahead_hazard_verilog("haz_q", &reads_b, "d_w", "d_dst", "dst", serial, split);
    let (pre_t, shift_t) = ahead_hazard_verilog("hazt_q", &reads_t, "d_w", "d_dst", "dst", serial, split);
    let pre = pre_b + &pre_t;
    let mut shift = String::new();
    shift += &shift_b;
    shift += &shift_t;
    shift += &format!("   {} <= issue && wb && !reset;\n", dw(0));
    shift += &format!("   if (issue) {} <= dst;\n", dd(0));
    for s in 1..DEPTH {
        shift += &format!("   {} <= {} && !reset;\n   {} <= {};\n", dw(s), dw(s - 1), dd(s), dd(s - 1));
    }
    for j in 0..l {
        let base = if l == 1 { 0 } else { 25 * j };
        fields += &format!("wire [{am1}:0] a{j} = q0[{}:{base}];\nwire [{am1}:0] b{j} = q0[{}:{}];\n", base + 11, base + 23, base + 12);
        if l > 1 {
            fields += &format!("wire z{j} = q0[{}];\n", base + 24);
        }
        ra.push(format!("a{j}"));
        rb.push(format!("b{j}"));
        xa.push(if j == 0 { format!("a{j} == {tmp} && !own_load") } else { format!("a{j} == {tmp}") });
        xb.push(format!("b{j} == {tmp}"));
        xf.push(format!("b{j} == {fold}"));
        // At L = 1 there is no z bit (the encoder never marks pair 0 at any L).
        xz.push(if l == 1 { "1'b0".to_string() } else { format!("z{j}") });
    }
    let cat = |v: &[String]| {
        let parts: Vec<String> = v.iter().rev().map(|s| format!("({s})")).collect();
        format!("{{{}}}", parts.join(", "))
    };
    let cat_plain = |v: &[String]| {
        let parts: Vec<&str> = v.iter().rev().map(String::as_str).collect();
        format!("{{{}}}", parts.join(", "))
    };
    format!(
        "\
// Term fetch (src/hw/fetch.rs): the term generator (the loop ROM from {file} and its
// address generators) through its prefetch queue, {l} address pair(s) per {tb}-bit word (the
// queue's head), the write-back scoreboard and the X-stage operand flags.
// The sequencer's pop and issue: `go` (its late decision) gates them here.
wire pop = go && pop_if;
wire issue = go && issue_if;
{queue}
{generator}
reg haz_q, hazt_q;
initial begin
   haz_q = 1'b0; hazt_q = 1'b0;
   d_w = {DEPTH}'d0;
   d_dst = {DST_BITS}'d0;
   x_atmp = {l}'d0; x_btmp = {l}'d0; x_bzero = {l}'d0; x_bfold = {l}'d0;
end
{fields}{pre}always @(posedge clock) begin
{shift}   if (go) begin
      x_atmp <= {xa};
      x_btmp <= {xb};
      x_bzero <= {xz};
      x_bfold <= {xf};
   end
end
always @(*) hv = v0;
always @(*) raddr_a = {ra};
always @(*) raddr_b = {rb};
always @(*) haz_b = haz_q;
always @(*) haz_t = hazt_q;
always @(*) x_atmp0 = {x0};",
        xa = cat(&xa),
        xb = cat(&xb),
        xz = cat(&xz),
        xf = cat(&xf),
        ra = cat_plain(&ra),
        rb = cat_plain(&rb),
        x0 = super::mac::bit_select("x_atmp", 0, l),
        queue = prefetch_gen_verilog(tb, TERM_PTR_BITS),
        generator = super::termgen::termgen_verilog(l, compact, file, tb),
    )
}
