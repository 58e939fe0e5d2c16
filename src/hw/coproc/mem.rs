//! The matrix memory ([`MatrixMem`]): the words the core computes on, in 2L copies for 2L
//! reads per clock; the host's port while the core is idle; the leading-zero count on pair 0's
//! read port a (the reciprocal's normalising exponent).

use rust_hdl::prelude::*;

use crate::hw::bits::{from_bits, to_bits};
use crate::hw::sqrt::E_BITS;
use crate::hw::ucode::MEM_ADDR_BITS;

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
    /// Leading zeros of pair 0's `rdata_a` (W for 0) as it was two clocks before: the
    /// reciprocal's normalising exponent. The word is registered (`rd_a0_q`), then its count:
    /// neither the block RAM's output and the count (17.0 ns on the ECP5-25F, with the
    /// count as a priority chain) nor the count and the reciprocal's start are one path.
    /// The core reads it two clocks after the operand, in SZ, while the read port holds.
    pub lzc_a: Signal<Out, Bits<E_BITS>>,
    _words: Vec<u64>,
    /// The words on read ports a and b of each pair.
    _rdata: (Vec<u64>, Vec<u64>),
    /// The registered word (`rd_a0_q`) and its registered count.
    _rd_q: u64,
    _lzc: u64,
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
            _rd_q: 0,
            _lzc: W as u64,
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
                (self.host_we.val(), self.host_addr.val(), self.host_wdata.val())
            };
            self._lzc = leading_zeros(self._rd_q, W);
            self._rd_q = self._rdata.0[0];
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
        self.rdata_a.next = crate::hw::bits::pack(da.iter().map(|&w| w as u128), W);
        self.rdata_b.next = crate::hw::bits::pack(db.iter().map(|&w| w as u128), W);
        self.host_rdata.next = to_bits(a0 as u128);
        self.lzc_a.next = self._lzc.into();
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
// Matrix memory (src/hw/coproc/mem.rs): {n} x {W} bits, {copies} copies written together, one read
// port each (read-before-write): {L} operand pair(s) per clock. {copies} simple dual-port block
// RAMs. The host port has the write port and pair 0's read port a while core_sel is low.
{decl}reg [{wm1}:0] rd_a0_q;
integer i;
initial begin
   for (i = 0; i < {n}; i = i + 1) begin
{init}   end
   rdata_a = {LW}'d0;
   rdata_b = {LW}'d0;
   rd_a0_q = {W}'d0;
   lzc_a = {E_BITS}'d{W};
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
// Pair 0's word registered, then its leading-zero count registered (two clocks after the word).
reg [{em1}:0] lzc_n;
{lzc}
always @(posedge clock) begin
   rd_a0_q <= rdata_a0;
   lzc_a <= lzc_n;
end",
            em1 = E_BITS - 1,
            copies = 2 * L,
            lzc = lzc_verilog(W, "rd_a0_q", "lzc_n", E_BITS),
        ))
    }
}

/// `n` = leading zeros of the W-bit `x` (W for 0) as a balanced tree: `x` padded with ones
/// below to P = 2^k bits (so a zero word counts W), then k levels that each join two groups'
/// (all-zero, count) pairs. (A priority chain, `if x[W-1] ... else if x[W-2] ...`, became a
/// chain of about 16 LUT levels behind the block RAM's output: 17.0 ns, the coprocessor's
/// critical path on the ECP5-25F; the tree is k = 5 levels at W = 26.) Custom Verilog like the
/// rest of the memory; [`lzc_test_module`] wraps it for the differential test
/// (tests/verilator_diff.rs, against [`leading_zeros`]).
fn lzc_verilog(w: usize, x: &str, n: &str, bits: usize) -> String {
    let k = (usize::BITS - (w - 1).leading_zeros()) as usize;
    let p = 1usize << k;
    assert!(k <= bits && w >= 2);
    // Level 0: group i is bit i of the padded word (x, then P - W ones); its all-zero flag is
    // the inverted bit (a padding bit's is 0).
    let pad = p - w;
    let z = |l: usize, i: usize| match (l, i) {
        (0, i) if i < pad => "1'b0".to_string(),
        (0, i) => format!("!{x}[{}]", i - pad),
        _ => format!("lzc_z{l}_{i}"),
    };
    let mut s = String::new();
    // A group's all-zero flag is needed by its parent's count (a high half) and by its
    // parent's flag; the top group's flag only without padding (a zero word).
    fn flag_used(l: usize, i: usize, k: usize, top: bool) -> bool {
        if l == k {
            top
        } else {
            i % 2 == 1 || flag_used(l + 1, i / 2, k, top)
        }
    }
    let flag_used = |l: usize, i: usize| flag_used(l, i, k, p == w);
    for l in 1..=k {
        for i in 0..(p >> l) {
            let (hi, lo) = (2 * i + 1, 2 * i);
            if flag_used(l, i) {
                s += &format!("wire {} = {} & {};\n", z(l, i), z(l - 1, hi), z(l - 1, lo));
            }
            // The count of group i at level l (l bits): the high half's, or, when the high
            // half is all zero, its 2^(l-1) plus the low half's.
            if l == 1 {
                s += &format!("wire [0:0] lzc_c1_{i} = {};\n", z(0, hi));
            } else {
                s += &format!(
                    "wire [{lm1}:0] lzc_c{l}_{i} = {} ? {{1'b1, lzc_c{pl}_{lo}}} : {{1'b0, lzc_c{pl}_{hi}}};\n",
                    z(l - 1, hi),
                    lm1 = l - 1,
                    pl = l - 1
                );
            }
        }
    }
    if p == w {
        s + &format!("always @(*) {n} = {} ? {bits}'d{w} : {{{}'d0, lzc_c{k}_0}};", z(k, 0), bits - k)
    } else {
        s + &format!("always @(*) {n} = {{{}'d0, lzc_c{k}_0}};", bits - k)
    }
}

/// A module `qekf_lzc_w{w}` (`x` W bits in, `n` [`E_BITS`] bits out) around the memory's
/// leading-zero count, for the differential test (tests/verilator_diff.rs).
pub fn lzc_test_module(w: usize) -> (String, String) {
    let name = format!("qekf_lzc_w{w}");
    let text = format!(
        "module {name}(x,n);\ninput wire [{}:0] x;\noutput reg [{}:0] n;\n{}\nendmodule\n",
        w - 1,
        E_BITS - 1,
        lzc_verilog(w, "x", "n", E_BITS)
    );
    (name, text)
}

/// Leading zeros of a W-bit word (W for 0): the reference of the memory's count.
pub fn lzc_reference(x: u64, w: usize) -> u64 {
    leading_zeros(x, w)
}
