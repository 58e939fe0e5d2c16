//! The address generator's clock-level model ([`LoopGen`]): what the hardware that replaces
//! the op and term ROMs will do, register by register, with the [`CompactImage`]'s loop ROM
//! behind it (issue #14 part 2; the term stream's Verilog is [`crate::hw::termgen`], the op
//! stream's generator is modelled only).
//!
//! **Where it sits.** One generator in place of each ROM behind its prefetch queue
//! ([`crate::hw::prefetch`]): the queue's read (`rd_en`, one word per clock at most, in stream
//! order) becomes the generator's `read`, which emits the word at its current position into
//! the queue's `dout` register and steps. The queue, its room rule and its counter of words
//! left stay as they are; the generator follows the command's loops itself (its entry: first
//! loop, loops, one jump, and a step's chained entry). So the queue's heads are the same words
//! on the same clocks as with today's ROMs (`tests` below: the two side by side under random
//! pops), the issue logic reads only registers, and the cycle counts do not move.
//!
//! **Datapath** (no multiplier: adds, and constant multiples by the lane index and L):
//! - the loop of the position (`cur`) and the next (`nxt`, read from the loop ROM one loop
//!   ahead). The registers always hold the position of the next word to emit, so the word a
//!   read emits is a function of registers only (no loop-ROM output in front of it: that path,
//!   the ROM's clock-to-out through the field decode and the address tables into the queue's
//!   `dout`, set Fmax before, 39.1 MHz on the ECP5-25F): a loop is entered at the read of the
//!   previous loop's last word (the registers take its first position from `nxt`), and the
//!   read of the one after issues then, so loops of one word follow each other with no bubble.
//!   A stream's first word (a command's, or a step's second command's) is a constant of the
//!   entry table, like its first loop: the read that emits it sets the registers to the
//!   position after it and issues the loop ROM's read of the second loop, which is back in
//!   time because every stream's first loop has two words or more (checked: T = A P's and
//!   M = P H^T's first rows). So the load emits its first word in its own clock and
//!   `START_ISSUE` stays 2. Every loop emits at least one word of each stream (checked);
//! - per rep: `dst` and the addend (value and step, the step moving by `dd`), the `n` field,
//!   and per operand its rep part (Lin: `base + r rs + rr C(r, 2)` as value and step; Sym: x;
//!   Idx: `base + r rs`; a col's `y0 + r ry` or `tp + r rtp`);
//! - per lane j and operand, for the term `t = k L + j` of the rep's k-th word: Lin's
//!   `t ts + tt C(t, 2)` as value and step (the step moving by `tt L^2`), a col's `y0 + t ty` or
//!   table index `tp + t` (step `L ty`, `L`); then the address: Lin `rep + lane`, Sym
//!   `P0 + tri(max(x, c)) + min(x, c)` (a 25-entry `tri` table), Idx `rep + stride c`
//!   (`stride` 14 or 25: shifts and adds), the col read from the index table (110 x 5 bits).

use super::compact::{AddrGen, Col, CompactEntry, CompactImage, Loop};
use super::format::{folds, term_word, First, TermWord, FOLD_FIELD, KIND_DOT, MEM_ADDR_BITS};

/// The stream a generator emits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GenStream {
    /// Op headers (one per rep; `n` of a dot its lane commands at L).
    Ops,
    /// Term words (a `Load`'s addend word unless it folds, then `ceil(terms / L)` words of L
    /// pairs per rep, a folded addend's pair after the last term; one
    /// word per rep of a sqrt, a recip or a scale; none for a `Clear` or a `Load` of `dst`).
    Terms,
}

/// A word a generator emits: a header (in the low bits) or a term word.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum GenWord {
    Op(u32),
    Term(TermWord),
}

/// The term generator's registers as its Verilog names them ([`LoopGen::entry_regs`]):
/// `g_k`, `g_r`, `g_tl`, `g_add`, `g_adds` and per operand [`OpRegs`].
#[derive(Debug, Clone)]
pub struct GenRegs {
    pub k: i64,
    pub r: i64,
    pub tl: i64,
    pub add: i64,
    pub adds: i64,
    pub opnd: [OpRegs; 2],
}

/// A term stream's start as the term generator's Verilog takes it ([`LoopGen::entry_regs`]).
#[derive(Debug, Clone)]
pub struct EntryRegs {
    /// The words a stream's first read puts into the queue's `dout` and the read-ahead.
    pub words: Vec<GenWord>,
    /// The registers at the position after them.
    pub regs: GenRegs,
    /// The loops past the stream's first one the position has entered (0: still in it).
    pub entered: u32,
}

/// One operand's Verilog registers: `{x}_rep`, `{x}_reps` (Lin: the rep step; Sym, Idx: the
/// constant rx or rs), `{x}_cst` (the col's step per rep; Lin: 0), and per lane `{x}_l{j}`,
/// `{x}_s{j}` (value and step) and `{x}_rb{j}`, `{x}_sb{j}` (the same at the rep's first word).
#[derive(Debug, Clone)]
pub struct OpRegs {
    pub rep: i64,
    pub reps: i64,
    pub cst: i64,
    pub l: Vec<i64>,
    pub s: Vec<i64>,
    pub rb: Vec<i64>,
    pub sb: Vec<i64>,
}

/// One operand's registers (module doc, "Datapath").
#[derive(Debug, Clone, Default)]
struct Opnd {
    /// Rep part: value and step.
    rep: i64,
    rep_step: i64,
    /// The col's rep part (Sym, Idx).
    col_rep: i64,
    /// Per lane: value and step of the term part (Lin: the address offset; a col: the
    /// column, or its table index).
    lane: Vec<i64>,
    lane_step: Vec<i64>,
}

fn c2(t: i64) -> i64 {
    t * (t - 1) / 2
}

impl Opnd {
    /// The registers at rep 0 of loop `g`.
    fn start(g: &AddrGen, lanes: i64) -> Opnd {
        let mut o = Opnd::default();
        match *g {
            AddrGen::Lin { base, rs, .. } => {
                o.rep = base as i64;
                o.rep_step = rs as i64;
            }
            AddrGen::Sym { x0, col, .. } => {
                o.rep = x0 as i64;
                o.col_rep = col_rep0(&col);
            }
            AddrGen::Idx { base, col, .. } => {
                o.rep = base as i64;
                o.col_rep = col_rep0(&col);
            }
        }
        o.lanes_start(g, lanes);
        o
    }

    /// The lane registers at the first word of a rep (from the rep registers).
    fn lanes_start(&mut self, g: &AddrGen, lanes: i64) {
        let (init, step): (Vec<i64>, Vec<i64>) = (0..lanes)
            .map(|j| match *g {
                AddrGen::Lin { ts, tt, .. } => {
                    let (ts, tt) = (ts as i64, tt as i64);
                    (j * ts + tt * c2(j), lanes * ts + tt * (lanes * j + c2(lanes)))
                }
                AddrGen::Sym { col, .. } | AddrGen::Idx { col, .. } => match col {
                    Col::Lin { ty, .. } => (self.col_rep + j * ty as i64, lanes * ty as i64),
                    Col::Tab { .. } => (self.col_rep + j, lanes),
                },
            })
            .unzip();
        self.lane = init;
        self.lane_step = step;
    }

    /// The next word of the rep.
    fn next_word(&mut self, g: &AddrGen, lanes: i64) {
        for j in 0..self.lane.len() {
            self.lane[j] += self.lane_step[j];
            if let AddrGen::Lin { tt, .. } = *g {
                self.lane_step[j] += tt as i64 * lanes * lanes;
            }
        }
    }

    /// The next rep.
    fn next_rep(&mut self, g: &AddrGen, lanes: i64) {
        match *g {
            AddrGen::Lin { rr, .. } => {
                self.rep += self.rep_step;
                self.rep_step += rr as i64;
            }
            AddrGen::Sym { rx, col, .. } => {
                self.rep += rx as i64;
                self.col_rep += col_rep_step(&col);
            }
            AddrGen::Idx { rs, col, .. } => {
                self.rep += rs as i64;
                self.col_rep += col_rep_step(&col);
            }
        }
        self.lanes_start(g, lanes);
    }

    /// Lane j's address.
    fn addr(&self, g: &AddrGen, j: usize, p_base: i64, table: &[u32]) -> i64 {
        let col = |c: &Col| match c {
            Col::Lin { .. } => self.lane[j],
            Col::Tab { .. } => table.get(self.lane[j] as usize).copied().unwrap_or(0) as i64,
        };
        match g {
            AddrGen::Lin { .. } => self.rep + self.lane[j],
            AddrGen::Sym { col: c, .. } => {
                let (x, y) = (self.rep, col(c));
                let (i, k) = if x >= y { (x, y) } else { (y, x) };
                p_base + i * (i + 1) / 2 + k
            }
            AddrGen::Idx { stride, col: c, .. } => self.rep + *stride as i64 * col(c),
        }
    }
}

fn col_rep0(c: &Col) -> i64 {
    match *c {
        Col::Lin { y0, .. } => y0 as i64,
        Col::Tab { tp, .. } => tp as i64,
    }
}

fn col_rep_step(c: &Col) -> i64 {
    match *c {
        Col::Lin { ry, .. } => ry as i64,
        Col::Tab { rtp, .. } => rtp as i64,
    }
}

/// The loop order of a stream: its entry's loops (one jump), then a step's chained entry's.
#[derive(Debug, Clone, Copy, Default)]
struct Order {
    e: CompactEntry,
    p: u32,
    left: u32,
}

impl Order {
    fn new(e: CompactEntry) -> Order {
        Order { e, p: e.start, left: e.count }
    }

    /// The next loop's index, if any.
    fn take(&mut self) -> Option<u32> {
        if self.left == 0 {
            return None;
        }
        let p = self.p;
        self.left -= 1;
        self.p = if self.e.jump_at != 0 && p + 1 == self.e.jump_at { self.e.jump_to } else { p + 1 };
        Some(p)
    }
}

/// The generator of one stream (module doc).
#[derive(Debug, Clone)]
pub struct LoopGen {
    img: std::sync::Arc<CompactImage>,
    lanes: u32,
    stream: GenStream,
    order: Order,
    chain: Option<Order>,
    /// The loop of the position.
    cur: Option<Loop>,
    /// The loop ROM's output: the loop after `cur` and the clock its read was issued.
    nxt: Option<(Loop, u64)>,
    /// A stream's first loop (a constant), whose first word the next read emits.
    first: Option<Loop>,
    r: u32,
    k: u32,
    dst: (i64, i64),
    add: (i64, i64),
    n: i64,
    a: Opnd,
    b: Opnd,
    clock: u64,
}

impl LoopGen {
    pub fn new(img: std::sync::Arc<CompactImage>, lanes: u32, stream: GenStream) -> LoopGen {
        LoopGen {
            img,
            lanes,
            stream,
            order: Order::default(),
            chain: None,
            cur: None,
            nxt: None,
            first: None,
            r: 0,
            k: 0,
            dst: (0, 0),
            add: (0, 0),
            n: 0,
            a: Opnd::default(),
            b: Opnd::default(),
            clock: 0,
        }
    }

    /// Words of this stream per rep of `l`.
    pub fn words_per_rep(&self, l: &Loop) -> u32 {
        match self.stream {
            GenStream::Ops => 1,
            GenStream::Terms if l.kind != KIND_DOT => 1,
            GenStream::Terms => self.load_word(l) as u32 + l.terms.div_ceil(self.lanes),
        }
    }

    /// Does `l` fold its addend at this L ([`folds`])?
    pub fn folds(&self, l: &Loop) -> bool {
        l.kind == KIND_DOT && folds(l.first, l.fold, l.terms, self.lanes)
    }

    /// Does a rep of `l` start with a `Load`'s addend word (a `Load` that does not fold)?
    fn load_word(&self, l: &Loop) -> bool {
        l.kind == KIND_DOT && l.first == First::Load && !self.folds(l)
    }

    /// Load a command's entry (and a step's second): its first loop is a constant of the entry
    /// table, and so is its first word, which the next read (in the load's clock) emits.
    pub fn load(&mut self, first: CompactEntry, second: Option<CompactEntry>) {
        self.order = Order::new(first);
        self.chain = second.map(Order::new);
        self.cur = None;
        self.nxt = None;
        self.first = self.order.take().map(|p| self.img.loops[p as usize]);
    }

    /// [`LoopGen::load`] by the prefetch queue's streams: a command's entry is named by its first
    /// loop and its jump (`start`, `jat` of the [`Stream`](crate::hw::prefetch::Stream)).
    pub fn load_streams(&mut self, first: crate::hw::prefetch::Stream, second: Option<crate::hw::prefetch::Stream>) {
        let entry = |s: crate::hw::prefetch::Stream| {
            *self.img.commands.iter().find(|e| e.start == s.start && e.jump_at == s.jat).expect("a term stream that is no command's")
        };
        let (f, n) = (entry(first), second.map(entry));
        self.load(f, n);
    }

    /// The loop ROM's read of the loop after `cur` (none past the stream's last loop: a
    /// step's second stream starts from constants).
    fn fetch_next(&mut self) {
        self.nxt = self.order.take().map(|p| (self.img.loops[p as usize], self.clock));
    }

    /// A stream's first word at `lanes`: the word of loop `p`'s first position (the Verilog's
    /// constant, [`crate::hw::termgen`]).
    pub fn entry_word(img: std::sync::Arc<CompactImage>, lanes: u32, stream: GenStream, p: u32) -> GenWord {
        let mut g = LoopGen::new(img, lanes, stream);
        g.enter(g.img.loops[p as usize]);
        g.word().expect("a word")
    }

    /// Operand generator `g`'s lane registers at the entry of its loop at `lanes` lanes: per
    /// lane, the term part's value and step (at L > 1 the term generator's loop ROM holds them
    /// beside each loop word, [`crate::hw::termgen`]).
    pub fn entry_lanes(g: &AddrGen, lanes: u32) -> (Vec<i64>, Vec<i64>) {
        let o = Opnd::start(g, lanes as i64);
        (o.lane, o.lane_step)
    }

    /// A term stream's first `n` words (command entry `e`) and the term generator's registers
    /// at the position after them, as [`crate::hw::termgen`]'s Verilog holds them (its constants
    /// for a stream's first read, which emits the first word into the queue's `dout` and puts
    /// the next ones into the registers of its read-ahead pipeline), and how many loops past
    /// the first the position has entered by then. The stream must have more than `n` words.
    pub fn entry_regs(img: std::sync::Arc<CompactImage>, lanes: u32, e: CompactEntry, n: usize) -> EntryRegs {
        let mut g = LoopGen::new(img, lanes, GenStream::Terms);
        g.load(e, None);
        let words: Vec<GenWord> = (0..n).map(|_| g.clock(true).expect("a word of the stream")).collect();
        let Some(l) = g.cur else {
            panic!("L = {lanes}: a term stream from loop {} of {n} words or fewer (the term generator's read-ahead needs {})", e.start, n + 1)
        };
        assert!(l.terms < 16, "a loop of stream {}: terms past the 4-bit field", e.start);
        // Loops taken from the order: the first, those entered since, and the one whose ROM
        // read is outstanding (`nxt`).
        let entered = e.count - g.order.left - 1 - g.nxt.is_some() as u32;
        let lanes_i = lanes as i64;
        // The Verilog's `tl`: the terms left at the word (`terms` at a rep's first word and at
        // the word after a Load's addend word, then L fewer per word).
        let lw = g.load_word(&l) as i64;
        let tl = if l.kind == KIND_DOT { l.terms as i64 - lanes_i * (g.k as i64 - lw).max(0) } else { l.terms as i64 };
        let opnd = |o: &Opnd, gen: &AddrGen| {
            let mut start = o.clone();
            start.lanes_start(gen, lanes_i);
            let (reps, cst) = match *gen {
                AddrGen::Lin { .. } => (o.rep_step, 0),
                AddrGen::Sym { rx, col, .. } => (rx as i64, col_rep_step(&col)),
                AddrGen::Idx { rs, col, .. } => (rs as i64, col_rep_step(&col)),
            };
            OpRegs { rep: o.rep, reps, cst, l: o.lane.clone(), s: o.lane_step.clone(), rb: start.lane, sb: start.lane_step }
        };
        let regs = GenRegs { k: g.k as i64, r: g.r as i64, tl, add: g.add.0, adds: g.add.1, opnd: [opnd(&g.a, &l.a), opnd(&g.b, &l.b)] };
        EntryRegs { words, regs, entered }
    }

    fn enter(&mut self, l: Loop) {
        assert!(self.words_per_rep(&l) >= 1, "a loop with no word of the {:?} stream", self.stream);
        let lanes = self.lanes as i64;
        self.cur = Some(l);
        self.r = 0;
        self.k = 0;
        self.dst = (l.dst.d0 as i64, l.dst.ds as i64);
        self.add = (l.addend.d0 as i64, l.addend.ds as i64);
        self.n = l.n0 as i64;
        self.a = Opnd::start(&l.a, lanes);
        self.b = Opnd::start(&l.b, lanes);
    }

    /// The word at the current position (what a read puts into the queue's `dout`).
    pub fn word(&self) -> Option<GenWord> {
        if let Some(l) = self.first {
            let mut g = self.clone();
            g.first = None;
            g.enter(l);
            return g.word();
        }
        let l = self.cur.as_ref()?;
        let addr = |v: i64| (v as u32) & ((1 << MEM_ADDR_BITS) - 1);
        Some(match self.stream {
            GenStream::Ops => {
                let fold = self.folds(l);
                let n = if l.kind == KIND_DOT { (l.first != First::Mul && !fold) as u32 + l.terms.div_ceil(self.lanes) } else { self.n as u32 };
                let first = match l.first {
                    _ if fold => 0,
                    First::Mul => 0,
                    First::Load => 1,
                    First::Clear => 2,
                    First::LoadDst => 3,
                };
                GenWord::Op(l.kind | n << 2 | first << 6 | (l.subtract as u32) << 8 | l.shape << 9 | addr(self.dst.0) << 14)
            }
            GenStream::Terms => {
                if self.load_word(l) && self.k == 0 {
                    return Some(GenWord::Term(term_word(&[(addr(self.add.0), 0)], self.lanes)));
                }
                let chunk = self.k - self.load_word(l) as u32;
                let mut pairs: Vec<(u32, u32)> = (0..self.lanes as usize)
                    .take_while(|&j| chunk * self.lanes + (j as u32) < l.terms)
                    .map(|j| {
                        let (p0, t) = (self.img.p_base as i64, &self.img.table);
                        (addr(self.a.addr(&l.a, j, p0, t)), addr(self.b.addr(&l.b, j, p0, t)))
                    })
                    .collect();
                // A folded addend: the pair after the last term (lane `terms % L` of the last
                // word; the terms left, `g_tl` in the Verilog, equal its lane).
                if self.folds(l) && pairs.len() < self.lanes as usize {
                    pairs.push((addr(self.add.0), FOLD_FIELD));
                }
                GenWord::Term(term_word(&pairs, self.lanes))
            }
        })
    }

    /// One clock: a read emits the word at the position and steps.
    pub fn clock(&mut self, read: bool) -> Option<GenWord> {
        self.clock += 1;
        if !read {
            return None;
        }
        if let Some(l) = self.first.take() {
            // A stream's first word, a constant: the registers take the position after it, and
            // the loop ROM's read of the second loop issues now (back before the first loop is
            // used up, since it has a second word).
            assert!(
                self.words_per_rep(&l) * l.reps >= 2,
                "a {:?} stream whose first loop has one word (its successor's loop-ROM read would not be back in time)",
                self.stream
            );
            self.enter(l);
            let w = self.word();
            let used_up = self.step(&l);
            debug_assert!(!used_up);
            self.fetch_next();
            return w;
        }
        let w = self.word();
        let Some(l) = self.cur else { return w };
        if self.step(&l) {
            // The loop is used up at this read: the next takes the position now (its ROM read
            // issued at this loop's entry, a clock or more ago), and the read of the one after
            // issues. Past the stream's last loop, a step's second stream is next.
            match self.nxt.take() {
                Some((next, issued)) => {
                    assert!(issued < self.clock, "loop ROM read not back in time");
                    self.enter(next);
                    self.fetch_next();
                }
                None => {
                    self.cur = None;
                    if let Some(mut o) = self.chain.take() {
                        self.first = o.take().map(|p| self.img.loops[p as usize]);
                        self.order = o;
                    }
                }
            }
        }
        w
    }

    /// Step the position past the word just emitted; true when loop `l` is used up.
    fn step(&mut self, l: &Loop) -> bool {
        let lanes = self.lanes as i64;
        self.k += 1;
        if self.k < self.words_per_rep(l) {
            if !(self.load_word(l) && self.k == 1) {
                self.a.next_word(&l.a, lanes);
                self.b.next_word(&l.b, lanes);
            }
            return false;
        }
        self.k = 0;
        self.r += 1;
        if self.r < l.reps {
            self.dst = (self.dst.0 + self.dst.1, self.dst.1 + l.dst.dd as i64);
            self.add = (self.add.0 + self.add.1, self.add.1 + l.addend.dd as i64);
            self.n += l.rn as i64;
            self.a.next_rep(&l.a, lanes);
            self.b.next_rep(&l.b, lanes);
            return false;
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};

    use super::*;
    use crate::hw::prefetch::{Prefetch, Stream};
    use crate::hw::ucode::test_plan::plan;
    use crate::hw::ucode::{Command, UcodeImage, SUPPORTED_LANES};

    /// Today's streams of a command: (ops stream, terms stream).
    fn streams(img: &UcodeImage, c: Command) -> (Stream, Stream) {
        let e = img.commands[c.index()];
        let ops = img.decode(c).unwrap();
        let words = ops.iter().map(|o| o.term_words(img.lanes).len() as u32).sum();
        (
            Stream { start: e.op_start, count: e.op_count, jat: e.op_jump_at, jto: e.op_jump_to },
            Stream { start: e.term_start, count: words, jat: e.term_jump_at, jto: e.term_jump_to },
        )
    }

    /// The prefetch queue over today's ROM and over the generator, side by side under random
    /// pops: the same heads every clock, for every command and every step, at every L.
    #[test]
    fn the_generator_behind_the_prefetch_queue_gives_the_roms_heads_clock_by_clock() {
        let plan = plan(26);
        let mut rng = StdRng::seed_from_u64(14);
        let mut compared = 0u64;
        for lanes in SUPPORTED_LANES {
            let img = UcodeImage::for_plan(&plan, lanes).unwrap();
            let compact = std::sync::Arc::new(CompactImage::new(&img).unwrap());
            let runs: Vec<(Command, Option<Command>)> =
                Command::ALL.iter().map(|&c| (c, None)).chain(Command::ALL[1..].iter().map(|&c| (Command::Predict, Some(c)))).collect();
            for (c, second) in runs {
                for stream in [GenStream::Ops, GenStream::Terms] {
                    let pick = |s: (Stream, Stream)| if stream == GenStream::Ops { s.0 } else { s.1 };
                    let first = pick(streams(&img, c));
                    let next = second.map(|s| pick(streams(&img, s)));
                    let rom = |a: u32| -> GenWord {
                        match stream {
                            GenStream::Ops => GenWord::Op(img.ops.get(a as usize).copied().unwrap_or(0)),
                            GenStream::Terms => GenWord::Term(img.terms.get(a as usize).cloned().unwrap_or_default()),
                        }
                    };
                    let mut old: Prefetch<usize> = Prefetch::default();
                    let mut new: Prefetch<usize> = Prefetch::default();
                    // The new queue holds indices into the words the generator emitted.
                    let mut gen = LoopGen::new(compact.clone(), lanes, stream);
                    let mut emitted: Vec<GenWord> = Vec::new();
                    let bits = if stream == GenStream::Ops { 13 } else { 15 };
                    let load = Some((first, next));
                    old.clock(false, load, false, bits, |a| a as usize);
                    gen.load(compact.commands[c.index()], second.map(|s| compact.commands[s.index()]));
                    emitted.push(gen.clock(true).expect("a first word"));
                    new.clock(false, load, false, bits, |_| 0);
                    let total = first.count + next.map_or(0, |n| n.count);
                    let (mut popped, mut clocks) = (0, 0);
                    while popped < total {
                        clocks += 1;
                        assert!(clocks < 4 * total + 100, "L = {lanes}, {c:?}/{second:?} {stream:?}: stuck");
                        let (ho, hn) = (old.head(), new.head());
                        assert_eq!(ho.is_some(), hn.is_some(), "L = {lanes}, {c:?}: heads differ in presence");
                        if let (Some(a), Some(i)) = (ho, hn) {
                            compared += 1;
                            assert_eq!(rom(a as u32), emitted[i], "L = {lanes}, {c:?}/{second:?} {stream:?}, word {popped}");
                        }
                        let pop = ho.is_some() && rng.gen_bool(0.8);
                        popped += pop as u32;
                        // The generator steps exactly when the queue reads.
                        let before = emitted.len();
                        let read = std::cell::Cell::new(false);
                        new.clock(false, None, pop, bits, |_| {
                            read.set(true);
                            before
                        });
                        if read.get() {
                            emitted.push(gen.clock(true).expect("a word for every read"));
                        } else {
                            gen.clock(false);
                        }
                        old.clock(false, None, pop, bits, |a| a as usize);
                    }
                    assert!(gen.word().is_none(), "L = {lanes}, {c:?}/{second:?} {stream:?}: words left over");
                }
            }
        }
        // Heads compared (a head is compared every clock it waits: more than the words).
        assert!(compared > 4 * 2 * (5289 + 7508), "{compared}");
        println!("{compared} heads compared");
    }
}
