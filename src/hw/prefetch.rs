//! The prefetch queue in front of each microcode stream (GitHub issue #14, part 1: a decoupled
//! front end). The op ROM ([`super::coproc::OpRom`]) and the term fetch
//! ([`super::fetch::TermFetch`]) each stream their words through one: its own address
//! counter reads the ROM ahead of the sequencer into a three-word queue (the term fetch's
//! queue reads the term generator instead, [`prefetch_gen_verilog`], which steps on its reads:
//! issue #14 part 2), so the sequencer's issue decision reads only registers (the queue's
//! head) and never drives a ROM address.
//! The loop that set Fmax before (ROM output, scoreboard compare, go, pointer, ROM address)
//! is cut at the queue.
//!
//! **Control flow is static**, so the queue never has to be flushed while a command runs: a
//! command's words are a start address, a count and at most one jump (`jat`: the address
//! after which the stream continues at `jto`; [`super::ucode::CommandEntry`]); a step
//! (CTRL.START_STEP) names its second command's entry at the start (`chain`), and the
//! counter switches to it when the first command's words are all read. After the last word it
//! stops reading.
//!
//! **Timing.** `load` (the start strobe, core idle) clears the queue and reads the entry's
//! first word in the same clock; it reaches the head the clock after next, so a command's
//! first issue is in its cycle 2 (one clock later than a ROM read straight into the issue
//! stage). A read is issued only when the queue has room for it whatever the sequencer does
//! (`occupancy + in flight < 3`, all registers), which sustains one word per clock: the
//! queue never runs dry while the sequencer takes a word every clock, and it is full after a
//! stall, a serial op or a pause (so a RESUME issues in its cycle 1, as before).
//!
//! The model ([`Prefetch`]) and the Verilog ([`prefetch_verilog`]) are one design in two
//! languages, tied by the coprocessor's differential tests (`tests/hw_coproc.rs`: the top's
//! Verilog in Icarus clock by clock against the RustHDL circuit, whose leaves run this model).

/// A command's word stream: `start`, `count` words, one optional jump (`jat` = 0: none).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Stream {
    pub start: u32,
    pub count: u32,
    pub jat: u32,
    pub jto: u32,
}

impl Stream {
    /// Unpack `start | count << b | jat << 2b | jto << 3b` (the entry-point table's layout).
    pub fn unpack(word: u128, b: u32) -> Stream {
        let f = |i: u32| ((word >> (i * b)) & ((1 << b) - 1)) as u32;
        Stream { start: f(0), count: f(1), jat: f(2), jto: f(3) }
    }

    /// The packed word (see [`Stream::unpack`]).
    pub fn pack(&self, b: u32) -> u128 {
        self.start as u128 | (self.count as u128) << b | (self.jat as u128) << (2 * b) | (self.jto as u128) << (3 * b)
    }

    fn succ(&self, a: u32, mask: u32) -> u32 {
        let n = (a + 1) & mask;
        if n == self.jat {
            self.jto
        } else {
            n
        }
    }
}

/// Queue depth (module doc: the smallest that sustains one word per clock).
pub const QUEUE_DEPTH: usize = 3;

/// The cycle-accurate model of one prefetch queue over a ROM of `T` words.
#[derive(Clone, Debug, Default)]
pub struct Prefetch<T: Copy + Default> {
    /// The next address to read, the words of the current stream left to read, its jump.
    fa: u32,
    left: u32,
    cur: Stream,
    /// A step's second stream, taken when the first is read.
    chain: bool,
    next: Stream,
    /// The ROM's output register and whether it holds a word read for the queue.
    dout: T,
    inflight: bool,
    q: [T; QUEUE_DEPTH],
    v: [bool; QUEUE_DEPTH],
}

impl<T: Copy + Default> Prefetch<T> {
    /// The head of the queue, if any.
    pub fn head(&self) -> Option<T> {
        self.v[0].then_some(self.q[0])
    }

    /// The head, or the default word when the queue is empty (what the Verilog's head
    /// register holds is then irrelevant: the sequencer does not read it).
    pub fn head_or_default(&self) -> T {
        self.head().unwrap_or_default()
    }

    /// One rising edge. `load`: the start strobe with the command's stream and, for a step,
    /// the second one; `pop`: the sequencer takes the head; `addr_bits`: the ROM address width.
    pub fn clock(&mut self, reset: bool, load: Option<(Stream, Option<Stream>)>, pop: bool, addr_bits: u32, rom: impl Fn(u32) -> T) {
        let mask = (1u32 << addr_bits) - 1;
        if reset {
            *self = Prefetch { dout: self.dout, ..Prefetch::default() };
            return;
        }
        if let Some((first, second)) = load {
            self.v = [false; QUEUE_DEPTH];
            self.cur = first;
            self.chain = second.is_some();
            self.next = second.unwrap_or_default();
            self.inflight = first.count != 0;
            if self.inflight {
                self.dout = rom(first.start);
            }
            self.fa = first.succ(first.start, mask);
            self.left = first.count.saturating_sub(1);
            return;
        }
        let occupancy = self.v.iter().filter(|&&v| v).count() + self.inflight as usize;
        // The queue (valid entries first): drop the head on a pop, append the word read last
        // clock. The sequencer pops only a valid head, and a read is issued only with room.
        let mut n = self.v.iter().filter(|&&v| v).count();
        if pop {
            assert!(n > 0, "prefetch queue: pop of an empty queue");
            self.q.rotate_left(1);
            n -= 1;
        }
        if self.inflight {
            assert!(n < QUEUE_DEPTH, "prefetch queue overflow");
            self.q[n] = self.dout;
            n += 1;
        }
        for (i, v) in self.v.iter_mut().enumerate() {
            *v = i < n;
        }
        // The read: only when the queue has room whatever the sequencer does next.
        self.inflight = false;
        if occupancy < QUEUE_DEPTH {
            if self.left != 0 {
                self.dout = rom(self.fa);
                self.inflight = true;
                self.fa = self.cur.succ(self.fa, mask);
                self.left -= 1;
            } else if self.chain && self.next.count != 0 {
                self.cur = self.next;
                self.chain = false;
                self.dout = rom(self.cur.start);
                self.inflight = true;
                self.fa = self.cur.succ(self.cur.start, mask);
                self.left = self.cur.count - 1;
            }
        }
    }
}

/// The Verilog of one prefetch queue, inside a ROM block: the ROM `rom` (words `[tb-1:0]`,
/// `$readmemh`, `n` words) read into `dout`; ports `reset`, `load`, `pop`, the packed streams
/// `e_first`, `e_next` (4 x `ab` bits, [`Stream::pack`]) and `chain` (take `e_next` after
/// `e_first`); `entries`: for each stream `e_first` can name (packed), the ROM's words at its
/// first and second addresses (every such stream has two words or more). The head is `q0`
/// (valid `v0`).
///
/// `dout` is a register behind the block RAM's output (whose 5.8 ns before any logic would
/// otherwise run into what compares the queue's next head): the RAM reads a clock ahead, at the
/// address the counter will read next (its next state from its registers: `ra_nx`, enabled
/// while the stream has a word left), and `dout` takes the RAM's word the clock after, so it
/// holds the word of the counter's read of the clock before, as if read straight into it. A
/// load's first two words cannot be read ahead (the load is this clock's): they come from
/// `entries` into `dout` at the load and the clock after. The queue's words and timing are
/// [`Prefetch`]'s.
pub fn prefetch_verilog(tb: usize, ab: usize, rom: &str, n: usize, entries: &[(u64, u64, u64)]) -> String {
    queue_verilog(tb, ab, Some((rom, n, entries)))
}

/// The queue's head the next clock, as a Verilog expression: `x(w)` of the word that will be
/// there (`w` = `q0`, `q1` or `dout`, the queue's registers), picked by the queue's update
/// (`load`, `pop`, `v0`, `v1`) last. A block computes what it registers a clock ahead for each
/// candidate word apart and picks with this, so the pop (from the sequencer's late issue
/// decision) meets one multiplexer.
pub(crate) fn next_head_pick(x: impl Fn(&str) -> String, pop: &str) -> String {
    format!("load ? {} : {pop} ? (v1 ? {} : {}) : (!v0 ? {} : {})", x("q0"), x("q1"), x("dout"), x("dout"), x("q0"))
}

/// The prefetch queue in front of a word generator instead of a ROM (the term generator,
/// [`super::termgen`]): no address counter (the generator follows its loops and the jump
/// itself); the generator's block reads its word into `dout` on `rd_en`; `rd_cur`, `rd_next`, `e_start`, `e_jat`,
/// `e_jto`, `n_start`, `n_jat`, `n_jto` are the generator's. The model is the same
/// [`Prefetch`] (its addresses unused).
pub fn prefetch_gen_verilog(tb: usize, ab: usize) -> String {
    queue_verilog(tb, ab, None)
}

fn queue_verilog(tb: usize, ab: usize, rom_read: Option<(&str, usize, &[(u64, u64, u64)])>) -> String {
    let (tm, am) = (tb - 1, ab - 1);
    let f = |i: usize, s: &str| format!("{s}[{}:{}]", (i + 1) * ab - 1, i * ab);
    let rom = rom_read.is_some();
    // The address counter and the jump registers exist only in front of a ROM.
    let (regs, regs_init, regs_reset, wires, load_addr, cur_addr, next_addr, read) = if let Some((rom_name, n, entries)) = rom_read {
        let mut cases = String::new();
        let mut seen = std::collections::BTreeSet::new();
        for &(entry, first, second) in entries {
            if seen.insert(entry) {
                cases += &format!("      {}'h{entry:x}: begin first_w = {tb}'h{first:x}; second_w = {tb}'h{second:x}; end\n", 4 * ab);
            }
        }
        (
            "fa, left, c_jat, c_jto, n_start, n_count, n_jat, n_jto",
            format!("fa = {ab}'d0; left = {ab}'d0; c_jat = {ab}'d0; c_jto = {ab}'d0;"),
            format!("fa <= {ab}'d0; left <= {ab}'d0; c_jat <= {ab}'d0; c_jto <= {ab}'d0;"),
            format!(
                "wire [{am}:0] e_inc = e_start + {ab}'d1;\nwire [{am}:0] fa_inc = fa + {ab}'d1;\nwire [{am}:0] n_inc = n_start + {ab}'d1;\n"
            ),
            "      c_jat <= e_jat; c_jto <= e_jto;\n      fa <= (e_inc == e_jat) ? e_jto : e_inc;\n".to_string(),
            "         fa <= fa_nx;\n".to_string(),
            "         c_jat <= n_jat; c_jto <= n_jto;\n         fa <= fa_nx;\n".to_string(),
            format!(
                "// The read a clock ahead: the counter's next state (the address of its next read; a\n\
                 // load's are the entries' words).\n\
                 wire [{am}:0] fa_nx = rd_cur ? ((fa_inc == c_jat) ? c_jto : fa_inc)\n\
                 \x20  : rd_next ? ((n_inc == n_jat) ? n_jto : n_inc) : fa;\n\
                 wire [{am}:0] left_nx = rd_cur ? left - {ab}'d1 : rd_next ? n_count - {ab}'d1 : left;\n\
                 wire chain_nx = rd_next ? 1'b0 : chain_q;\n\
                 wire [{am}:0] ra_nx = (left_nx != {ab}'d0) ? fa_nx : n_start;\n\
                 wire re_nx = !reset && !load && (left_nx != {ab}'d0 || (chain_nx && n_count != {ab}'d0));\n\
                 // A load's first two words: the entries' words ({n} words in the ROM).\n\
                 reg [{tm}:0] rom_q, second_q, first_w, second_w;\n\
                 reg load_q;\n\
                 initial begin rom_q = {tb}'d0; second_q = {tb}'d0; load_q = 1'b0; end\n\
                 always @(*) begin\n   case (e_first)\n{cases}      default: begin first_w = {tb}'d0; second_w = {tb}'d0; end\n   endcase\nend\n@READ@\
                 \x20  if (re_nx) rom_q <= {rom_name}[ra_nx];\n\
                 \x20  load_q <= load && !reset;\n\
                 \x20  if (load) second_q <= second_w;\n\
                 \x20  dout <= load ? first_w : load_q ? second_q : rom_q;\n",
            ),
        )
    } else {
        (
            "left, n_start, n_count, n_jat, n_jto",
            format!("left = {ab}'d0;"),
            format!("left <= {ab}'d0;"),
            String::new(),
            String::new(),
            String::new(),
            String::new(),
            format!("wire rd_en = !reset && (load ? (e_count != {ab}'d0) : (rd_cur || rd_next));\n@READ@"),
        )
    };
    let (read_decl, read_stmt) = read.split_once("@READ@").unwrap();
    // In front of a generator, the generator's block reads its word into `dout`.
    let read_stmt = if rom { read_stmt.to_string() } else { String::new() };
    let what = if rom {
        "its own address counter reads the ROM ahead into a\n// three-word queue"
    } else {
        "the generator's words are read ahead into a\n// three-word queue"
    };
    format!(
        "\
// Prefetch queue (src/hw/prefetch.rs): {what}; the head (q0, valid v0) is a register, so the issue decision never drives
// a ROM address. A read is issued only while occupancy + in flight < 3.
reg [{tm}:0] dout, q0, q1, q2;
reg v0, v1, v2, inflight;
reg [{am}:0] {regs};
reg chain_q;
initial begin
   dout = {tb}'d0; q0 = {tb}'d0; q1 = {tb}'d0; q2 = {tb}'d0;
   v0 = 1'b0; v1 = 1'b0; v2 = 1'b0; inflight = 1'b0; chain_q = 1'b0;
   {regs_init}
   n_start = {ab}'d0; n_count = {ab}'d0; n_jat = {ab}'d0; n_jto = {ab}'d0;
end
wire [{am}:0] e_start = {e0};
wire [{am}:0] e_count = {e1};
wire [{am}:0] e_jat = {e2};
wire [{am}:0] e_jto = {e3};
{wires}wire [2:0] occ = {{2'b0, v0}} + {{2'b0, v1}} + {{2'b0, v2}} + {{2'b0, inflight}};
wire room = occ < 3'd3;
wire rd_cur = room && left != {ab}'d0;
wire rd_next = room && left == {ab}'d0 && chain_q && n_count != {ab}'d0;
{read_decl}always @(posedge clock) begin
   if (reset) begin
      v0 <= 1'b0; v1 <= 1'b0; v2 <= 1'b0; inflight <= 1'b0; chain_q <= 1'b0;
      {regs_reset}
      n_start <= {ab}'d0; n_count <= {ab}'d0; n_jat <= {ab}'d0; n_jto <= {ab}'d0;
   end else if (load) begin
      v0 <= 1'b0; v1 <= 1'b0; v2 <= 1'b0;
{load_addr}      chain_q <= chain;
      n_start <= {n0}; n_count <= {n1}; n_jat <= {n2}; n_jto <= {n3};
      inflight <= e_count != {ab}'d0;
      left <= (e_count == {ab}'d0) ? {ab}'d0 : e_count - {ab}'d1;
   end else begin
      if (pop) begin
         q0 <= v1 ? q1 : dout;
         q1 <= v2 ? q2 : dout;
         q2 <= dout;
         v0 <= v1 || inflight;
         v1 <= v2 || (v1 && inflight);
         v2 <= v2 && inflight;
      end else begin
         if (!v0) q0 <= dout;
         else if (!v1) q1 <= dout;
         else if (!v2) q2 <= dout;
         v0 <= v0 || inflight;
         v1 <= v1 || (v0 && inflight);
         v2 <= v2 || (v1 && inflight);
      end
      inflight <= rd_cur || rd_next;
      if (rd_cur) begin
{cur_addr}         left <= left - {ab}'d1;
      end else if (rd_next) begin
{next_addr}         chain_q <= 1'b0;
         left <= n_count - {ab}'d1;
      end
   end
{read_stmt}end",
        e0 = f(0, "e_first"),
        e1 = f(1, "e_first"),
        e2 = f(2, "e_first"),
        e3 = f(3, "e_first"),
        n0 = f(0, "e_next"),
        n1 = f(1, "e_next"),
        n2 = f(2, "e_next"),
        n3 = f(3, "e_next"),
    )
}
