//! The term generator's Verilog (issue #14 part 2): the term ROM of today's sequencer replaced
//! by the loop ROM of [`CompactImage`] and the address generators that expand it, one term
//! word per read, behind the term fetch's prefetch queue ([`super::fetch::TermFetch`]). The
//! design and its clock-level model are [`crate::hw::ucode::LoopGen`] (module doc there): the
//! queue's read emits the word at the generator's position into `dout` and steps; the queue's
//! heads are today's term words on today's clocks.
//!
//! It is `Verilog::Custom` text, like the rest of the term fetch it sits in (the prefetch queue
//! and the scoreboard): the generator's per-lane address units are written out per lane and
//! operand, its tables are `case` functions, and the loop ROM a `$readmemh` array with a
//! registered read, which RustHDL's `#[hdl_gen]` subset does not express (no arrays, no
//! functions, no generated per-lane code). The RustHDL simulation runs the model; the two are
//! tied by the term fetch's own differential test (`tests/sequencer_diff.rs`: the block alone
//! in RustHDL and in Verilator at L = 1, 2, 4, 8 under random loads, chained streams, pops,
//! resets and scoreboard traffic, every output every clock) and by the coprocessor's
//! (`tests/hw_coproc.rs`: the top's Verilog in Icarus clock by clock against the RustHDL
//! circuit; `tests/verilator_diff.rs`; the replays at L = 1, 4, 8 in `scripts/test.sh`).
//!
//! **Timing.** The registers hold the position of the next word to emit, so the word a read
//! puts into `dout` (`g_word`) is a function of registers only: `cur` (the position's loop)
//! and the rep and lane registers, through `col_tab`, `tri_row` and the address adder. A loop
//! is entered at the read of the previous loop's last word (`s_done`): the loop ROM's output
//! (`lq`) goes only into the registers' entry values (`en_*`), and the read of the loop after
//! it issues then. A stream's first word (a command's on `load`, a step's second command's on
//! `rd_next`) is a constant (`first_word`) like its first loop; that read sets the registers
//! to a position after it and issues the loop ROM's read of the loop after that position's,
//! which is back in time (the read-ahead below: the position is three words on, its loop and
//! that read constants by start). Before this, the word was decoded
//! from the loop ROM's output in the clock it was entered: that path (25.6 ns, the ROM's
//! 5.6 ns clock-to-out, the entry mux, the field decode, `col_tab`, `tri_row` and the adder)
//! held the coprocessor to 39.1 MHz on the ECP5-25F at L = 1. The read strobes (`load`,
//! `rd_next`, from the queue's registers) enter only the final multiplexers: the registers'
//! next values are computed from `cur` and from a stream's first loop apart, and the loop
//! ROM's enable from registers (through the step's decode they were the next critical path,
//! 15.3 ns). The addresses are one add after a table: Sym's row start `P0 + tri` by row and
//! by index-table entry beside the max/min compare, Idx's column times its stride by entry
//! and by column (compare, max, `tri` and a three-input add, then the stride's shifts and
//! adds, were the next two, 14.7 and 14.4 ns). Placed (`qekf synth --target ecp5-25f
//! --word-bits 26 --lanes L`): 74.1 MHz at L = 1 (the square root's start is critical, not
//! the generator), 59.3 MHz at L = 4, where the loop entry is: the loop ROM's output through
//! the decode and lane 3's first offset (`ib + 3 ts + 3 tt`) into its register, 16.9 ns.
//! So at L > 1 the loop ROM holds beside each loop word its lanes' entry values (lanes 1..L)
//! and steps, per operand, precomputed by the model ([`LoopGen::entry_lanes`]) and each as
//! narrow as the loops allow (`lane_slots`; 91 bits at L = 4, 186-bit ROM words): a loop's
//! entry is the ROM's output through the picks only. At L = 1 the word is the term loop word
//! (the entry values there are a field and `ts`).
//!
//! **Read ahead.** The word at the position is not emitted into `dout` the read it is
//! computed: a read moves `g_q` into `dout`, stage B's word (from the `t_*` registers) into
//! `g_q`, stage A's table lookups of the position's registers (`col_tab`, `tri_tab`, `tri_p`,
//! the stride tables) into `t_*`, and steps. So the registers hold the position three words
//! past `dout`: a stream's first read puts its first word into `dout` and its second and third
//! into `g_sq` and `g_sq2` (constants by start, `first_word`, `second_word`, `third_word`;
//! at the stream's second read, `g_s1`, they move into `dout` and `g_q`), sets the registers
//! to its fourth word's position (`start_pos`, the model's registers there,
//! [`LoopGen::entry_regs`]; in the first loop or, when it has three words, in a later one:
//! its loop `pos_loop` and the loop ROM's read `pos_read` of the loop after it are constants by
//! start too) and issues that read. The queue's words and clocks do not move (its model is the
//! same [`LoopGen`]). History of this path: `g_word` went into `dout` through the first-word
//! pick (lane 3's b register through the Idx/Sym tables, the address add, the pair multiplexer
//! and the pick, then across the chip to `dout`, 14.67 ns, 68.2 MHz at L = 4); with one read
//! ahead (`g_q`), 71.7 MHz at L = 4 (14,656 LUT4, 3,392 FF), the critical path then on the
//! issue side (the op ROM queue's head through the hazards and `go` into the fetch's ahead
//! hazard `hazt_q`, 13.95 ns, 10.29 ns of it routing), and 78.7 MHz at L = 1 (the loop entry:
//! the loop ROM's output into `b_s0`, 12.71 ns), before the serial units ran beside the issue;
//! merged with them, L = 4 placed at 64.1 MHz with its path through the op ROM queue's count
//! into the loop ROM's read address: the loop ROM's address at a stream's first read and the
//! loop pointer after it were two successors of the start register through the jump's compare.
//! As constants by start: 74.5 MHz at L = 4 with that alone, the critical path then on the
//! issue side (the serial counter into the fetch's hazards); with that mended too, 73.0 MHz,
//! the path back here: lane 3's b register through the Idx tables (`tab14`/`tab25`, five LUT
//! levels), the address add and the pair multiplexer into `g_q`, 13.69 ns, which the second
//! stage (`t_*`) cuts after the tables: placed with it, 74.3 MHz at L = 4, the critical path
//! then the matrix memory's output into the lane's b operand register (67.8 MHz in another
//! synthesis of the same logic, the fetch's hazards critical; README, "Placed and routed").
//!
//! **Folded addends** (issue #14 part 3, [`crate::hw::ucode::folds`]): `c_fold` (the loop's
//! fold bit and `terms % L != 0`, from `cur`) drops a `Load`'s addend word (`c_ld`), and lane
//! j > 0 of a word emits `(g_add, FOLD_FIELD)` when the terms left equal j (`c_fold{j}`, a
//! compare of `g_tl` beside `c_real{j}`'s, registered in stage A): one more input of the
//! pair's existing zero mux.
//!
//! Ports it uses (the prefetch's, [`super::prefetch::prefetch_verilog`] with a generator):
//! `clock`, `reset`, `load` with `e_start`, `e_jat`, `e_jto` (the command's first loop and jump),
//! `rd_en`, `rd_cur`, `rd_next` (the queue's read, in the current stream or the first of a
//! step's second stream) and `n_start`, `n_jat`, `n_jto` (the second stream); it drives
//! `g_word`, the word at its position.

use std::sync::Arc;

use crate::hw::ucode::{term_loop as f, CompactImage, GenRegs, GenWord, Loop, LoopGen, FOLD_FIELD, TERM_LOOP_BITS, TERM_PTR_BITS};

/// A lane value the loop ROM holds precomputed beside each loop word (L > 1): operand `x`'s
/// lane `j` entry value (`step` false: `{x}_l{j}`, lanes 1.. only) or step (`{x}_s{j}`), `bits`
/// wide (signed) at bit `at` of the ROM word.
#[derive(Debug, Clone, Copy)]
struct LaneSlot {
    x: usize,
    step: bool,
    j: usize,
    bits: usize,
    at: usize,
}

/// The entry lane values of loop `i` in slot order (as the registers take them, 16 bits).
fn slot_values(c: &CompactImage, lanes: usize, i: usize) -> Vec<i64> {
    // The loop as its term word decodes (what the Verilog's decode sees).
    let lp = Loop::from_term_word(c.loops[i].term_word());
    let mut v = vec![];
    for g in [&lp.a, &lp.b] {
        let (init, step) = LoopGen::entry_lanes(g, lanes as u32);
        v.extend(init[1..].iter().copied());
        v.extend(step.iter().copied());
    }
    v
}

/// The ROM's lane slots at L lanes (none at L = 1: there the entry values are a field and
/// `ts`), each as narrow as every loop's value allows, after the term loop word's bits.
fn lane_slots(c: &CompactImage, lanes: usize) -> Vec<LaneSlot> {
    if lanes == 1 {
        return vec![];
    }
    let mut slots = vec![];
    for x in 0..2 {
        slots.extend((1..lanes).map(|j| LaneSlot { x, step: false, j, bits: 1, at: 0 }));
        slots.extend((0..lanes).map(|j| LaneSlot { x, step: true, j, bits: 1, at: 0 }));
    }
    for i in 0..c.loops.len() {
        for (s, v) in slots.iter_mut().zip(slot_values(c, lanes, i)) {
            assert!((-(1 << 14)..1 << 14).contains(&v), "loop {i}: a lane value ({v}) past 15 bits");
            while !(-(1i64 << (s.bits - 1))..1i64 << (s.bits - 1)).contains(&v) {
                s.bits += 1;
            }
        }
    }
    let mut at = TERM_LOOP_BITS;
    for s in &mut slots {
        s.at = at;
        at += s.bits;
    }
    slots
}

/// Loop `i`'s ROM word at L lanes as hex digits: its term loop word, then the lane slots.
fn rom_word_hex(c: &CompactImage, slots: &[LaneSlot], lanes: usize, i: usize) -> String {
    let w = c.loops[i].term_word();
    let mut bits: Vec<bool> = (0..TERM_LOOP_BITS).map(|k| w >> k & 1 == 1).collect();
    if !slots.is_empty() {
        for (s, v) in slots.iter().zip(slot_values(c, lanes, i)) {
            bits.extend((0..s.bits).map(|k| v >> k & 1 == 1));
        }
    }
    crate::hw::bits::hex_lsb_first(&bits)
}

/// Width of the loop ROM's words at L lanes.
pub fn term_rom_bits(c: &CompactImage, lanes: usize) -> usize {
    lane_slots(c, lanes).last().map_or(TERM_LOOP_BITS, |s| s.at + s.bits)
}

/// The loop ROM at L lanes as a `$readmemh` file: at L = 1 the term loop words
/// ([`CompactImage::term_hex`]); at L > 1 each with its lane registers' entry values and steps
/// after it, precomputed (their adds from the ROM's output were the critical path at L = 4).
pub fn term_rom_hex(c: &CompactImage, lanes: usize) -> String {
    if lanes == 1 {
        return c.term_hex();
    }
    let slots = lane_slots(c, lanes);
    (0..c.loops.len()).map(|i| rom_word_hex(c, &slots, lanes, i) + "\n").collect()
}

/// `{W{x[hi]}}, x[hi:lo]` sign-extended to 16 bits.
fn sx(v: &str, hi: usize, lo: usize) -> String {
    let w = hi - lo + 1;
    format!("{{{{{}{{{v}[{hi}]}}}}, {v}[{hi}:{lo}]}}", 16 - w)
}

/// Zero-extended to 16 bits.
fn zx(v: &str, hi: usize, lo: usize) -> String {
    let w = hi - lo + 1;
    format!("{{{}'d0, {v}[{hi}:{lo}]}}", 16 - w)
}

/// `c * e` for a constant c >= 0 (16-bit signed), as shifts and adds: a `*` would be mapped
/// to a DSP block by synthesis (twelve of the ECP5-25F's 28 at L = 4).
fn cmul(c: i64, e: &str) -> String {
    assert!(c >= 0);
    let terms: Vec<String> = (0..16).filter(|k| c >> k & 1 == 1).map(|k| if k == 0 { e.to_string() } else { format!("({e} << {k})") }).collect();
    match terms.len() {
        0 => "16'sd0".into(),
        1 => terms[0].clone(),
        _ => format!("({})", terms.join(" + ")),
    }
}

/// The generator's registers below `cur` as (name, bits), in `start_pos`'s order: `g_k`, `g_r`,
/// `g_tl`, `g_add`, `g_adds`, then per operand `{x}_rep`, `{x}_reps`, `{x}_cst` and per lane
/// `{x}_l{j}`, `{x}_s{j}`, `{x}_rb{j}`, `{x}_sb{j}` (the names without `g_`).
fn reg_fields(lanes: usize) -> Vec<(String, usize)> {
    let mut v = vec![("k".to_string(), 4), ("r".into(), 5), ("tl".into(), 5), ("add".into(), 16), ("adds".into(), 16)];
    for x in ["a", "b"] {
        v.extend(["rep", "reps", "cst"].map(|r| (format!("{x}_{r}"), 16)));
        for j in 0..lanes {
            v.extend(["l", "s", "rb", "sb"].map(|r| (format!("{x}_{r}{j}"), 16)));
        }
    }
    v
}

/// Register `name` ([`reg_fields`]) of the model's [`GenRegs`].
fn reg_value(g: &GenRegs, name: &str) -> i64 {
    match name {
        "k" => g.k,
        "r" => g.r,
        "tl" => g.tl,
        "add" => g.add,
        "adds" => g.adds,
        _ => {
            let (x, r) = name.split_once('_').unwrap();
            let o = &g.opnd[(x == "b") as usize];
            let lane = |v: &[i64], p: &str| v[r[p.len()..].parse::<usize>().unwrap()];
            match r {
                "rep" => o.rep,
                "reps" => o.reps,
                "cst" => o.cst,
                _ if r.starts_with("rb") => lane(&o.rb, "rb"),
                _ if r.starts_with("sb") => lane(&o.sb, "sb"),
                _ if r.starts_with('l') => lane(&o.l, "l"),
                _ if r.starts_with('s') => lane(&o.s, "s"),
                _ => unreachable!("{name}"),
            }
        }
    }
}

fn c2(t: i64) -> i64 {
    t * (t - 1) / 2
}

/// The generator's Verilog for L lanes, term words of `tb` bits, the loop ROM read from `file`.
pub fn termgen_verilog(lanes: usize, c: &CompactImage, file: &str, tb: usize) -> String {
    let l = lanes as i64;
    let lg = lanes.trailing_zeros();
    // `tl`: the term loop word (the position's loop `cur`); `tr`: the ROM's word, the lane
    // slots after it at L > 1 (`lq`; `f_w`, the position's loop after a stream's first read).
    let tl = TERM_LOOP_BITS;
    let slots = lane_slots(c, lanes);
    let tr = term_rom_bits(c, lanes);
    let pre = !slots.is_empty();
    let n = c.loops.len();
    let am = TERM_PTR_BITS - 1;
    let img = Arc::new(c.clone());
    let mut v = String::new();
    let mut line = |s: String| {
        v += &s;
        v.push('\n');
    };
    line(format!(
        "// Term generator (src/hw/termgen.rs, model src/hw/ucode/loopgen.rs): the loop ROM\n\
         // ({n} x {tr} bits from {file}, registered read, one loop ahead) and the address\n\
         // generators that expand it into term words, one per read of the prefetch queue. The\n\
         // registers hold the position of the next word: the word read is a function of\n\
         // registers only; a loop is entered at the read of the previous loop's last word."
    ));
    line(format!("reg [{}:0] lrom [0:{}];", tr - 1, n - 1));
    if pre {
        line(format!("reg [{}:0] lq;", tr - 1));
        line(format!("reg [{}:0] cur;", tl - 1));
    } else {
        line(format!("reg [{}:0] lq, cur;", tl - 1));
    }
    line(format!("reg [{am}:0] lp, g_jat, g_jto;"));
    line("reg [4:0] g_r, g_tl;".into());
    line("reg [3:0] g_k;".into());
    line(format!("reg [{}:0] g_q, g_sq, g_sq2;", tb - 1));
    line("reg g_s1;".into());
    line("reg signed [15:0] g_add, g_adds;".into());
    let ops = ["a", "b"];
    for x in ops {
        line(format!("reg signed [15:0] {x}_rep, {x}_reps, {x}_cst;"));
        let lanes_regs: Vec<String> =
            (0..lanes).flat_map(|j| [format!("{x}_l{j}"), format!("{x}_s{j}"), format!("{x}_rb{j}"), format!("{x}_sb{j}")]).collect();
        line(format!("reg signed [15:0] {};", lanes_regs.join(", ")));
    }
    // Initial values.
    let mut init = vec![
        format!("$readmemh(\"{file}\", lrom);"),
        format!("lq = {tr}'d0; cur = {tl}'d0;"),
        format!("lp = {TERM_PTR_BITS}'d0; g_jat = {TERM_PTR_BITS}'d0; g_jto = {TERM_PTR_BITS}'d0;"),
        "g_r = 5'd0; g_tl = 5'd0; g_k = 4'd0; g_add = 16'sd0; g_adds = 16'sd0;".into(),
        format!("g_q = {tb}'d0; g_sq = {tb}'d0; g_sq2 = {tb}'d0; g_s1 = 1'b0;"),
    ];
    for x in ops {
        init.push(format!("{x}_rep = 16'sd0; {x}_reps = 16'sd0; {x}_cst = 16'sd0;"));
        for j in 0..lanes {
            init.push(format!("{x}_l{j} = 16'sd0; {x}_s{j} = 16'sd0; {x}_rb{j} = 16'sd0; {x}_sb{j} = 16'sd0;"));
        }
    }
    line(format!("initial begin\n   {}\nend", init.join("\n   ")));
    // Tables: each stream's first loop and first word (constants of the entry table), the
    // index table, tri.
    let mut starts: Vec<u32> = c.commands.iter().filter(|e| e.count > 0).map(|e| e.start).collect();
    starts.sort();
    starts.dedup();
    // A stream's first read emits its first word into `dout` and its next two into the
    // read-ahead (`g_sq`, `g_sq2`), the registers take its fourth word's position, and the
    // loop ROM's read of the loop after that position's issues; so a stream has four words
    // or more (`LoopGen::entry_regs` asserts it). The position's loop (the term loop word
    // `cur` takes, `pos_loop`), the three words, the registers there (`start_pos`), the loop
    // ROM's address (`pos_read`, the loop after the position's) and the pointer after it
    // (`pos_after`) are constants by start: the successor of a start register through the
    // jump's compare, twice, was the critical path at L = 4 (the op ROM queue's second stream
    // `n_start` through two adds and compares into `lp`, 15.60 ns, 64.1 MHz). Streams that
    // share a start (the update's two forms) may differ in their jump, but not within their
    // first loops: asserted, as the tables are keyed by the start alone.
    let fields = reg_fields(lanes);
    let spb: usize = fields.iter().map(|f| f.1).sum();
    let mask = (1u32 << TERM_PTR_BITS) - 1;
    let mut tabs: Vec<(&str, usize, Vec<(u32, String)>)> =
        ["pos_loop", "first_word", "second_word", "third_word", "start_pos", "pos_read", "pos_after"]
            .iter()
            .zip([tl, tb, tb, tb, spb, TERM_PTR_BITS, TERM_PTR_BITS])
            .map(|(&n, w)| (n, w, vec![]))
            .collect();
    for &s in &starts {
        let mut per: Vec<Vec<String>> = c
            .commands
            .iter()
            .filter(|e| e.count > 0 && e.start == s)
            .map(|e| {
                let succ = |p: u32| if e.jump_at != 0 && p + 1 == e.jump_at { e.jump_to } else { p + 1 };
                let er = LoopGen::entry_regs(img.clone(), lanes as u32, *e, 3);
                let [GenWord::Term(w0), GenWord::Term(w1), GenWord::Term(w2)] = &er.words[..] else {
                    unreachable!("a term stream's words are term words")
                };
                let pos = (0..er.entered).fold(s, |p, _| succ(p));
                let read = succ(pos);
                let mut bits = vec![];
                for (name, w) in &fields {
                    let v = reg_value(&er.regs, name);
                    bits.extend((0..*w).map(|k| v >> k & 1 == 1));
                }
                vec![
                    format!("{tl}'h{:x}", c.loops[pos as usize].term_word()),
                    format!("{tb}'h{w0:x}"),
                    format!("{tb}'h{w1:x}"),
                    format!("{tb}'h{w2:x}"),
                    format!("{spb}'h{}", crate::hw::bits::hex_lsb_first(&bits)),
                    format!("{TERM_PTR_BITS}'d{}", read & mask),
                    format!("{TERM_PTR_BITS}'d{}", succ(read) & mask),
                ]
            })
            .collect();
        per.dedup();
        assert_eq!(
            per.len(),
            1,
            "term streams from loop {s} start differently (a jump within their first loops): the start tables need the jump in their key"
        );
        for (t, v) in tabs.iter_mut().zip(per.remove(0)) {
            t.2.push((s, v));
        }
    }
    for (name, w, rows) in tabs {
        let mut f = format!("function automatic [{}:0] {name}(input [{am}:0] s);\n   case (s)\n", w - 1);
        for (s, v) in rows {
            f += &format!("      {TERM_PTR_BITS}'d{s}: {name} = {v};\n");
        }
        f += &format!("      default: {name} = {w}'d0;\n   endcase\nendfunction");
        line(f);
    }
    let mut tab = "function automatic [4:0] col_tab(input [6:0] i);\n   case (i)\n".to_string();
    for (i, &t) in c.table.iter().enumerate() {
        tab += &format!("      7'd{i}: col_tab = 5'd{t};\n");
    }
    tab += "      default: col_tab = 5'd0;\n   endcase\nendfunction";
    line(tab);
    // P's packed triangle: `P0 + i (i + 1) / 2` (row i's first word), by row and by index-table
    // entry (the row the table names), so the Sym address is one add after a table.
    let p0 = c.p_base;
    let tri = |i: u32| (if i < 25 { p0 + i * (i + 1) / 2 } else { p0 }) & 0xFFF;
    let mut tp = "function automatic [11:0] tri_p(input [4:0] i);\n   case (i)\n".to_string();
    for i in 0..25 {
        tp += &format!("      5'd{i}: tri_p = 12'd{};\n", tri(i));
    }
    tp += &format!("      default: tri_p = 12'd{};\n   endcase\nendfunction", tri(25));
    line(tp);
    let mut tt = "function automatic [11:0] tri_tab(input [6:0] i);\n   case (i)\n".to_string();
    for (i, &t) in c.table.iter().enumerate() {
        tt += &format!("      7'd{i}: tri_tab = 12'd{};\n", tri(t));
    }
    tt += &format!("      default: tri_tab = 12'd{};\n   endcase\nendfunction", tri(0));
    line(tt);
    // Idx: the column times the stride (14 or 25), by index-table entry and by column.
    for st in [14u32, 25] {
        let mut m = format!("function automatic [9:0] tab{st}(input [6:0] i);\n   case (i)\n");
        for (i, &t) in c.table.iter().enumerate() {
            m += &format!("      7'd{i}: tab{st} = 10'd{};\n", st * t);
        }
        m += &format!("      default: tab{st} = 10'd0;\n   endcase\nendfunction");
        line(m);
        let mut m = format!("function automatic [9:0] mul{st}(input [4:0] i);\n   case (i)\n");
        for i in 0..32u32 {
            m += &format!("      5'd{i}: mul{st} = 10'd{};\n", st * i);
        }
        m += "   endcase\nendfunction";
        line(m);
    }
    // Two decodes, each of one word and only of the fields its uses read (verilator -Wall:
    // no unused bits): `cur`, the position's loop (the word emitted, and the step past it);
    // `lq`, the loop ROM's output (the first position of the loop entered when `cur` is used
    // up); not `f_w`, the loop of a stream's position after its first read (a constant by
    // start, `pos_loop`, as are the registers there, `start_pos`). The registers' next values
    // are computed from each and picked by `g_const` (a stream's first read) last, so the
    // queue's read strobes (`load`, `rd_next`) enter only the final multiplexers.
    line("wire g_ent_load = load;".into());
    line("wire g_const = load || rd_next;".into());
    line(format!("wire [{}:0] f_w = g_ent_load ? pos_loop(e_start) : pos_loop(n_start);", tl - 1));
    // The registers at a stream's fourth word (`f_N_*`), constants by start.
    line(format!("wire [{}:0] g_sp = g_ent_load ? start_pos(e_start) : start_pos(n_start);", spb - 1));
    let mut at = 0;
    for (name, w) in &fields {
        let sg = if *w == 16 { "signed " } else { "" };
        line(format!("wire {sg}[{}:0] f_N_{name} = g_sp[{}:{at}];", w - 1, at + w - 1));
        at += w;
    }
    let opnds = [("a", f::A_MODE, f::A_FIELDS), ("b", f::B_MODE, f::B_FIELDS)];
    let init_lane = |q: &str, b: &str, j: i64| {
        let mut t = vec![b.to_string()];
        if j > 0 {
            t.push(cmul(j, &format!("{q}_ts")));
        }
        if c2(j) > 0 {
            t.push(cmul(c2(j), &format!("{q}_tt")));
        }
        t.join(" + ")
    };
    let step_lane = |q: &str, j: i64| {
        let mut t = vec![cmul(l, &format!("{q}_ts"))];
        if l * j + c2(l) > 0 {
            t.push(cmul(l * j + c2(l), &format!("{q}_tt")));
        }
        t.join(" + ")
    };
    // The decode of word `w` as prefix `p`: `entry` (the first position's register values
    // `{p}_E_*`), `step` (the step's fields), `word` (the address modes of the emitted word).
    let decode = |line: &mut dyn FnMut(String), p: &str, w: &str, entry: bool, step: bool, word: bool| {
        if entry || step {
            line(format!("wire [3:0] {p}_terms = {w}[{}:{}];", f::TERMS + 3, f::TERMS));
        }
        if step || word {
            line(format!("wire [1:0] {p}_kind = {w}[{}:{}];", f::KIND + 1, f::KIND));
            line(format!("wire [1:0] {p}_first = {w}[{}:{}];", f::FIRST + 1, f::FIRST));
            // A folded addend (issue #14 part 3, `LoopGen::folds`): the loop's fold bit and a
            // free pair in the last word (terms % L != 0; never at L = 1). Its `Load` word goes.
            let fold = if lanes > 1 { format!("{p}_terms[{}:0] != {lg}'d0", lg - 1) } else { "1'b0".into() };
            line(format!("wire {p}_fold = {w}[{}] && {fold};", f::FOLD));
            line(format!("wire {p}_ld = {p}_kind == 2'd0 && {p}_first == 2'd1 && !{p}_fold;"));
        }
        if step {
            line(format!("wire [4:0] {p}_reps1 = {w}[{}:{}];", f::REPS1 + 4, f::REPS1));
            line(format!("wire signed [15:0] {p}_addd = {};", sx(w, f::ADD_DD + 1, f::ADD_DD)));
            line(format!("wire {p}_dot = {p}_kind == 2'd0;"));
            line(format!("wire [4:0] {p}_chunks = ({{1'b0, {p}_terms}} + 5'd{}) >> {lg};", lanes - 1));
            line(format!("wire [4:0] {p}_wpr = {p}_dot ? ({{4'd0, {p}_ld}} + {p}_chunks) : 5'd1;"));
        }
        if entry {
            line(format!("wire signed [15:0] {p}_E_add0 = {};", zx(w, f::ADD_D0 + 11, f::ADD_D0)));
            line(format!("wire signed [15:0] {p}_E_adds0 = {};", sx(w, f::ADD_DS + 5, f::ADD_DS)));
        }
        for (x, mo, fo) in opnds {
            let q = format!("{p}_{x}");
            line(format!("wire [1:0] {q}_mode = {w}[{}:{mo}];", mo + 1));
            line(format!("wire {q}_lin = {q}_mode == 2'd0;"));
            line(format!("wire {q}_sym = {q}_mode == 2'd1;"));
            line(format!("wire {q}_tab = {q}_sym ? {w}[{}] : {w}[{}];", fo + 7, fo + 15));
            if word {
                line(format!("wire {q}_s25 = {w}[{}];", fo + 14));
            }
            if !(entry || step) {
                continue;
            }
            // The col fields cf[11:0] (Sym: f[19:8], Idx: f[27:16]), read at an entry only: the
            // rep step's values are registers from there on.
            if entry {
                line(format!("wire [11:0] {q}_cf = {q}_sym ? {w}[{}:{}] : {w}[{}:{}];", fo + 19, fo + 8, fo + 27, fo + 16));
            }
            if entry && !pre {
                line(format!(
                    "wire signed [15:0] {q}_ts = {q}_lin ? {} : {q}_tab ? 16'sd1 : {};",
                    sx(w, fo + 26, fo + 21),
                    sx(&format!("{q}_cf"), 9, 7)
                ));
            }
            if step || (lanes > 1 && !pre) {
                line(format!("wire signed [15:0] {q}_tt = {q}_lin ? {} : 16'sd0;", sx(w, fo + 28, fo + 27)));
            }
            if step {
                line(format!("wire signed [15:0] {q}_rdd = {q}_lin ? {} : 16'sd0;", sx(w, fo + 20, fo + 19)));
                line(format!("wire signed [15:0] {q}_sdd = {};", cmul(l * l, &format!("{q}_tt"))));
            }
            if entry {
                line(format!("wire signed [15:0] {q}_E_rep = {q}_sym ? {} : {};", zx(w, fo + 4, fo), zx(w, fo + 11, fo)));
                line(format!(
                    "wire signed [15:0] {q}_E_reps = {q}_lin ? {} : {q}_sym ? {} : {};",
                    sx(w, fo + 18, fo + 12),
                    sx(w, fo + 6, fo + 5),
                    sx(w, fo + 13, fo + 12)
                ));
                line(format!("wire signed [15:0] {q}_E_crep = {q}_tab ? {} : {};", zx(&format!("{q}_cf"), 6, 0), zx(&format!("{q}_cf"), 4, 0)));
                // The col's step per rep (Lin: none; its rep moves the base `rep` instead).
                line(format!(
                    "wire signed [15:0] {q}_E_cst = {q}_lin ? 16'sd0 : {q}_tab ? {} : {};",
                    sx(&format!("{q}_cf"), 11, 7),
                    sx(&format!("{q}_cf"), 6, 5)
                ));
                // A rep's lane base (Lin: 0; a col: its rep part).
                line(format!("wire signed [15:0] {q}_ib = {q}_lin ? 16'sd0 : {q}_E_crep;"));
                // At L > 1 lane j's entry value (j > 0) and step are the ROM word's slots.
                let xi = if x == "a" { 0 } else { 1 };
                let slot = |st: bool, j: usize| {
                    let s = slots.iter().find(|s| s.x == xi && s.step == st && s.j == j).expect("a lane slot");
                    sx(w, s.at + s.bits - 1, s.at)
                };
                for j in 0..lanes {
                    let lj = if pre && j > 0 { slot(false, j) } else { init_lane(&q, &format!("{q}_ib"), j as i64) };
                    let sj = if pre { slot(true, j) } else { step_lane(&q, j as i64) };
                    line(format!("wire signed [15:0] {q}_E_l{j} = {lj};"));
                    line(format!("wire signed [15:0] {q}_E_s{j} = {sj};"));
                }
            }
        }
    };
    // The step past the word at position `src` (loop `p`): each register's next value `{p}_N_*`
    // (`enter`: when the loop is used up, the entry values of `en`).
    let step = |line: &mut dyn FnMut(String), p: &str, src: &dyn Fn(&str) -> String, enter: Option<&str>| {
        line(format!("wire {p}_addw = {p}_ld && {} == 4'd0;", src("k")));
        line(format!("wire {p}_lastw = {{1'b0, {}}} + 5'd1 == {p}_wpr;", src("k")));
        line(format!("wire {p}_lastr = {} == {p}_reps1;", src("r")));
        let pick = |bits: &str, name: &str, word: String, rep: String, ent: String| {
            let e = match enter {
                Some(_) => ent,
                None => rep.clone(),
            };
            format!("wire {bits}{p}_N_{name} = !{p}_lastw ? {word} : !{p}_lastr ? {rep} : {e};")
        };
        let en = |r: &str| enter.map_or(String::new(), |e| format!("{e}_E_{r}"));
        line(pick("[3:0] ", "k", format!("{} + 4'd1", src("k")), "4'd0".into(), "4'd0".into()));
        line(pick("[4:0] ", "r", src("r"), format!("{} + 5'd1", src("r")), "5'd0".into()));
        line(pick(
            "[4:0] ",
            "tl",
            format!("{p}_addw ? {} : {} - 5'd{lanes}", src("tl"), src("tl")),
            format!("{{1'b0, {p}_terms}}"),
            enter.map_or(String::new(), |e| format!("{{1'b0, {e}_terms}}")),
        ));
        line(pick("signed [15:0] ", "add", src("add"), format!("{} + {}", src("add"), src("adds")), en("add0")));
        line(pick("signed [15:0] ", "adds", src("adds"), format!("{} + {p}_addd", src("adds")), en("adds0")));
        for (x, _, _) in opnds {
            let q = format!("{p}_{x}");
            let s = |r: &str| src(&format!("{x}_{r}"));
            let enx = |r: &str| enter.map_or(String::new(), |e| format!("{e}_{x}_E_{r}"));
            line(pick("signed [15:0] ", &format!("{x}_rep"), s("rep"), format!("{} + {}", s("rep"), s("reps")), enx("rep")));
            line(pick("signed [15:0] ", &format!("{x}_reps"), s("reps"), format!("{} + {q}_rdd", s("reps")), enx("reps")));
            // A rep's lane values are registers too (the lane's first value `rb`, its first
            // step `sb`, the col's step per rep `cst`; set at a loop's entry): a rep step is
            // one add of two registers. Computed from `cur`'s fields there (the col step's
            // decode, `crep + cstep` and each lane's `+ j ts + C(j, 2) tt`), it was the critical
            // path at L = 4: 14.75 ns, 67.8 MHz on the ECP5-25F.
            let cst = s("cst");
            line(pick("signed [15:0] ", &format!("{x}_cst"), cst.clone(), cst.clone(), enx("cst")));
            for j in 0..lanes {
                let (lj, sj, rb, sb) = (s(&format!("l{j}")), s(&format!("s{j}")), s(&format!("rb{j}")), s(&format!("sb{j}")));
                // The next rep's first value, one add for the lane and its rep-start register.
                line(format!("wire signed [15:0] {q}_nb{j} = {rb} + {cst};"));
                let nb = format!("{q}_nb{j}");
                line(pick("signed [15:0] ", &format!("{x}_rb{j}"), rb.clone(), nb.clone(), enx(&format!("l{j}"))));
                line(pick("signed [15:0] ", &format!("{x}_sb{j}"), sb.clone(), sb.clone(), enx(&format!("s{j}"))));
                line(pick("signed [15:0] ", &format!("{x}_l{j}"), format!("{p}_addw ? {lj} : {lj} + {sj}"), nb, enx(&format!("l{j}"))));
                line(pick("signed [15:0] ", &format!("{x}_s{j}"), format!("{p}_addw ? {sj} : {sj} + {q}_sdd"), sb, enx(&format!("s{j}"))));
            }
        }
    };
    decode(&mut line, "c", "cur", false, true, true);
    decode(&mut line, "en", "lq", true, false, false);
    let reg = |r: &str| match r {
        "k" | "r" | "tl" | "add" | "adds" => format!("g_{r}"),
        _ => r.to_string(),
    };
    step(&mut line, "c", &reg, Some("en"));
    line("wire c_done = c_lastw && c_lastr;".into());
    // The word at the position (loop `cur`, the registers): a Load's addend word, or L pairs
    // of terms (zero pairs past the rep's terms), in two stages a read apart. Stage A, the
    // tables of the registers (`col_tab`, `tri_tab`, `tri_p`, the strides), into the `t_*`
    // registers at the read; stage B, from them, the Sym compare, the address adds and the
    // pair multiplexer into `g_q`. In one stage (lane 3's b register through the Idx tables,
    // the add and the pair multiplexer into `g_q`, 13.69 ns) it was the critical path at L = 4.
    // Sym: P0 + tri(max(x, c)) + min(x, c), as the row's first word of x or of c (both from
    // tables) plus the other; Lin: rep + l; Idx: rep + the column times its stride.
    let mut treg: Vec<(String, usize)> = vec![];
    for (x, _, _) in opnds {
        let q = format!("c_{x}");
        line(format!("wire [11:0] {q}_tx = tri_p({x}_rep[4:0]);"));
        treg.extend([(format!("t_{x}_sym"), 1), (format!("t_{x}_tx"), 12), (format!("t_{x}_rep"), 12)]);
        for j in 0..lanes {
            line(format!("wire [4:0] {q}_c{j} = {q}_tab ? col_tab({x}_l{j}[6:0]) : {x}_l{j}[4:0];"));
            line(format!(
                "wire [9:0] {q}_ix{j} = {q}_tab ? ({q}_s25 ? tab25({x}_l{j}[6:0]) : tab14({x}_l{j}[6:0])) : ({q}_s25 ? mul25({x}_l{j}[4:0]) : mul14({x}_l{j}[4:0]));"
            ));
            // The other addend: Sym's row start of c (`tri`), Lin's l, Idx's column times stride.
            line(format!(
                "wire [11:0] {q}_u{j} = {q}_sym ? ({q}_tab ? tri_tab({x}_l{j}[6:0]) : tri_p({x}_l{j}[4:0]))\n   \
                 : {q}_lin ? {x}_l{j}[11:0] : {{2'd0, {q}_ix{j}}};"
            ));
            treg.extend([(format!("t_{x}_c{j}"), 5), (format!("t_{x}_u{j}"), 12)]);
        }
    }
    for j in 0..lanes {
        line(format!("wire c_real{j} = !c_addw && g_tl > 5'd{j};"));
        treg.push((format!("t_real{j}"), 1));
        if j > 0 {
            // A folded addend's pair `(addend, FOLD_FIELD)`: lane `terms % L` of the last word,
            // where the terms left (`g_tl`) equal the lane.
            line(format!("wire c_fold{j} = c_fold && g_tl == 5'd{j};"));
            treg.push((format!("t_fold{j}"), 1));
        }
    }
    treg.extend([("t_addw".to_string(), 1), ("t_add".to_string(), 12)]);
    let tnext = |r: &str| -> String {
        let n = r.strip_prefix("t_").unwrap();
        match n {
            "addw" => "c_addw".into(),
            "add" => "g_add[11:0]".into(),
            _ if n.ends_with("_rep") => format!("{n}[11:0]"),
            _ => format!("c_{n}"),
        }
    };
    for (r, w) in &treg {
        line(if *w == 1 { format!("reg {r};") } else { format!("reg [{}:0] {r};", w - 1) });
    }
    line(format!("initial begin\n   {}\nend", treg.iter().map(|(r, w)| format!("{r} = {w}'d0;")).collect::<Vec<_>>().join(" ")));
    // Stage B.
    for (x, _, _) in opnds {
        let t = format!("t_{x}");
        for j in 0..lanes {
            line(format!("wire {t}_ge{j} = {t}_rep[4:0] >= {t}_c{j};"));
            line(format!("wire [11:0] {t}_sy{j} = {t}_ge{j} ? {t}_tx + {{7'd0, {t}_c{j}}} : {t}_u{j} + {{7'd0, {t}_rep[4:0]}};"));
            line(format!("wire [11:0] {x}_ad{j} = {t}_sym ? {t}_sy{j} : {t}_rep + {t}_u{j};"));
        }
    }
    for j in 0..lanes {
        if j == 0 {
            line(format!("wire [11:0] g_pa{j} = t_addw ? t_add : t_real{j} ? a_ad{j} : 12'd0;"));
            line(format!("wire [11:0] g_pb{j} = t_real{j} ? b_ad{j} : 12'd0;"));
        } else {
            line(format!("wire [11:0] g_pa{j} = t_real{j} ? a_ad{j} : t_fold{j} ? t_add : 12'd0;"));
            line(format!("wire [11:0] g_pb{j} = t_real{j} ? b_ad{j} : t_fold{j} ? 12'h{FOLD_FIELD:x} : 12'd0;"));
        }
        if lanes > 1 {
            let z = if j == 0 { "!t_addw && !t_real0".to_string() } else { format!("!t_real{j} && !t_fold{j}") };
            line(format!("wire g_pz{j} = {z};"));
        }
    }
    let parts: Vec<String> = (0..lanes)
        .rev()
        .flat_map(|j| {
            let mut p = vec![];
            if lanes > 1 {
                p.push(format!("g_pz{j}"));
            }
            p.push(format!("g_pb{j}"));
            p.push(format!("g_pa{j}"));
            p
        })
        .collect();
    line(format!("wire [{}:0] g_word = {{{}}};", tb - 1, parts.join(", ")));
    // The loop ROM's read: the loop after the one entered (at a stream's first word, or when
    // the loop is used up at this read).
    let succ = |s: &str, jat: &str, jto: &str| format!("(({s} + {TERM_PTR_BITS}'d1) == {jat}) ? {jto} : ({s} + {TERM_PTR_BITS}'d1)");
    line("wire g_enter = g_const || c_done;".into());
    line(format!("wire [{am}:0] g_ra_e = pos_read(e_start);"));
    line(format!("wire [{am}:0] g_ra_n = pos_read(n_start);"));
    line(format!("wire [{am}:0] g_raddr = !g_const ? lp : g_ent_load ? g_ra_e : g_ra_n;"));
    line(format!("wire [{am}:0] g_jat_now = !g_const ? g_jat : g_ent_load ? e_jat : n_jat;"));
    line(format!("wire [{am}:0] g_jto_now = !g_const ? g_jto : g_ent_load ? e_jto : n_jto;"));
    // The position after the read, the successor of each candidate computed apart and picked
    // by the strobes last (through `g_raddr`, the start strobe's path from the sequencer's
    // state ran on through its add and compare: 12.97 ns, the critical path at L = 1); a
    // stream's a constant by start, `pos_after`.
    line(format!("wire [{am}:0] g_lp_c = {};", succ("lp", "g_jat", "g_jto")));
    line(format!("wire [{am}:0] g_lp_e = pos_after(e_start);"));
    line(format!("wire [{am}:0] g_lp_n = pos_after(n_start);"));
    let k = (usize::BITS - (n - 1).max(1).leading_zeros()) as usize;
    let read = if k >= TERM_PTR_BITS {
        "lq <= lrom[g_raddr];".to_string()
    } else {
        format!("lq <= (g_raddr[{am}:{k}] == {}'d0) ? lrom[g_raddr[{}:0]] : {tr}'d0;", TERM_PTR_BITS - k, k - 1)
    };
    let mut regs = vec!["g_k".to_string(), "g_r".into(), "g_tl".into(), "g_add".into(), "g_adds".into()];
    for (x, _, _) in opnds {
        regs.extend([format!("{x}_rep"), format!("{x}_reps"), format!("{x}_cst")]);
        for j in 0..lanes {
            regs.extend([format!("{x}_l{j}"), format!("{x}_s{j}"), format!("{x}_rb{j}"), format!("{x}_sb{j}")]);
        }
    }
    let mut upd = String::new();
    upd += "always @(posedge clock) begin\n   if (rd_en) begin\n";
    upd += &if pre {
        format!("      cur <= g_const ? f_w : c_done ? lq[{0}:0] : cur;\n", tl - 1)
    } else {
        "      cur <= g_const ? f_w : c_done ? lq : cur;\n".to_string()
    };
    for r in &regs {
        let n = r.strip_prefix("g_").unwrap_or(r);
        upd += &format!("      {r} <= g_const ? f_N_{n} : c_N_{n};\n");
    }
    upd += &format!(
        "      if (g_enter) begin\n         {read}\n         lp <= !g_const ? g_lp_c : g_ent_load ? g_lp_e : g_lp_n;\n         g_jat <= g_jat_now; g_jto <= g_jto_now;\n      end\n"
    );
    // The word at the position goes through the `t_*` registers (stage A's tables) into
    // `g_q`, a register behind the queue's `dout` (two reads ahead): nothing after the tables
    // but a flip-flop, nothing after the address adder and the pair multiplexer but a
    // flip-flop placed beside them. At a stream's first read `dout` takes the first word,
    // `g_sq` the second and `g_sq2` the third (constants; at the next read, `g_s1`, `dout`
    // takes `g_sq` and `g_q` takes `g_sq2`, while stage A works on the fourth word's position,
    // which the registers took at the first read).
    for (r, _) in &treg {
        upd += &format!("      {r} <= {};\n", tnext(r));
    }
    upd += "      g_q <= g_s1 ? g_sq2 : g_word;\n      if (g_const) begin\n         g_sq <= g_sw;\n         g_sq2 <= g_tw;\n      end\n      g_s1 <= g_const;\n";
    upd += "      // The queue's read: a stream's first word, its second, or the word read ahead.\n";
    upd += "      dout <= g_const ? g_fw : g_s1 ? g_sq : g_q;\n   end\nend";
    // A stream's first word, a net of its own (`keep`): the word's adders then meet only the
    // last multiplexer (abc had folded the first-word tables in after them, four LUT levels
    // between the address adder and `dout`: 14.4 ns, the critical path at L = 4).
    line(format!("(* keep *) wire [{}:0] g_fw = g_ent_load ? first_word(e_start) : first_word(n_start);", tb - 1));
    line(format!("wire [{}:0] g_sw = g_ent_load ? second_word(e_start) : second_word(n_start);", tb - 1));
    line(format!("wire [{}:0] g_tw = g_ent_load ? third_word(e_start) : third_word(n_start);", tb - 1));
    line(upd);
    v
}
