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
//! tied by the coprocessor's differential tests (`tests/hw_coproc.rs`: the top's Verilog in
//! Icarus clock by clock against the RustHDL circuit; `tests/verilator_diff.rs`; the replays at
//! L = 1, 4, 8 in `scripts/test.sh`).
//!
//! **Timing (to do).** Placed on the ECP5-25F at L = 1 the coprocessor runs at 39.1 MHz (62.0
//! before): the critical path (25.6 ns) runs from the loop ROM's output (`lq`, 5.6 ns
//! clock-to-out) through the entry mux (`s_w`), the field decode and the lane's initial
//! column, `col_tab`, `tri_row` and the address adder into `dout`. The fix is to enter a loop
//! at the read of the previous loop's last word (the registers then always hold the position
//! of the next word, and `g_word` is a function of registers only; `lq` goes only into the
//! registers' entry values), with each command's first word a constant like its first loop.
//! The loop ROM's one-loop lookahead still suffices when each command's first loop has two
//! words or more (all do: the first loops are T = A P's and M = P H^T's first rows).
//!
//! Ports it uses (the prefetch's, [`super::prefetch::prefetch_verilog`] with a generator):
//! `clock`, `reset`, `load` with `e_start`, `e_jat`, `e_jto` (the command's first loop and jump),
//! `rd_en`, `rd_cur`, `rd_next` (the queue's read, in the current stream or the first of a
//! step's second stream) and `n_start`, `n_jat`, `n_jto` (the second stream); it drives
//! `g_word`, the word at its position.

use crate::hw::ucode::{term_loop as f, CompactImage, GEN_BITS, TERM_LOOP_BITS, TERM_PTR_BITS};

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

fn c2(t: i64) -> i64 {
    t * (t - 1) / 2
}

/// The generator's Verilog for L lanes, term words of `tb` bits, the loop ROM read from `file`.
pub fn termgen_verilog(lanes: usize, c: &CompactImage, file: &str, tb: usize) -> String {
    let l = lanes as i64;
    let lg = lanes.trailing_zeros();
    let tl = TERM_LOOP_BITS;
    let n = c.loops.len();
    let am = TERM_PTR_BITS - 1;
    let mut v = String::new();
    let mut line = |s: String| {
        v += &s;
        v.push('\n');
    };
    line(format!(
        "// Term generator (src/hw/termgen.rs, model src/hw/ucode/loopgen.rs): the loop ROM\n\
         // ({n} x {tl} bits from {file}, registered read, one loop ahead) and the address\n\
         // generators that expand it into term words, one per read of the prefetch queue."
    ));
    line(format!("reg [{}:0] lrom [0:{}];", tl - 1, n - 1));
    line(format!("reg [{}:0] lq, cur;", tl - 1));
    line(format!("reg [{am}:0] lp, g_jat, g_jto;"));
    line("reg g_done;".into());
    line("reg [4:0] g_r, g_tl;".into());
    line("reg [3:0] g_k;".into());
    line("reg signed [15:0] g_add, g_adds;".into());
    let ops = ["a", "b"];
    for x in ops {
        line(format!("reg signed [15:0] {x}_rep, {x}_reps, {x}_crep;"));
        let lanes_regs: Vec<String> = (0..lanes).flat_map(|j| [format!("{x}_l{j}"), format!("{x}_s{j}")]).collect();
        line(format!("reg signed [15:0] {};", lanes_regs.join(", ")));
    }
    // Initial values.
    let mut init = vec![
        format!("$readmemh(\"{file}\", lrom);"),
        format!("lq = {tl}'d0; cur = {tl}'d0;"),
        format!("lp = {TERM_PTR_BITS}'d0; g_jat = {TERM_PTR_BITS}'d0; g_jto = {TERM_PTR_BITS}'d0;"),
        "g_done = 1'b0; g_r = 5'd0; g_tl = 5'd0; g_k = 4'd0; g_add = 16'sd0; g_adds = 16'sd0;".into(),
    ];
    for x in ops {
        init.push(format!("{x}_rep = 16'sd0; {x}_reps = 16'sd0; {x}_crep = 16'sd0;"));
        for j in 0..lanes {
            init.push(format!("{x}_l{j} = 16'sd0; {x}_s{j} = 16'sd0;"));
        }
    }
    line(format!("initial begin\n   {}\nend", init.join("\n   ")));
    // Tables: each command's first loop (a constant of the entry table), the index table, tri.
    let mut starts: Vec<u32> = c.commands.iter().map(|e| e.start).collect();
    starts.sort();
    starts.dedup();
    let mut fl = format!("function automatic [{}:0] first_loop(input [{am}:0] s);\n   case (s)\n", tl - 1);
    for s in starts {
        fl += &format!("      {TERM_PTR_BITS}'d{s}: first_loop = {tl}'h{:x};\n", c.loops[s as usize].term_word());
    }
    fl += &format!("      default: first_loop = {tl}'d0;\n   endcase\nendfunction");
    line(fl);
    let mut tab = "function automatic [4:0] col_tab(input [6:0] i);\n   case (i)\n".to_string();
    for (i, &t) in c.table.iter().enumerate() {
        tab += &format!("      7'd{i}: col_tab = 5'd{t};\n");
    }
    tab += "      default: col_tab = 5'd0;\n   endcase\nendfunction";
    line(tab);
    let mut tri = "function automatic [8:0] tri_row(input [4:0] i);\n   case (i)\n".to_string();
    for i in 0..25 {
        tri += &format!("      5'd{i}: tri_row = 9'd{};\n", i * (i + 1) / 2);
    }
    tri += "      default: tri_row = 9'd0;\n   endcase\nendfunction";
    line(tri);
    // The source: a loop entered now (the entry's first, a step's second's first, the next
    // from the ROM once the current one is used up) or the registers.
    line("wire g_ent_load = load;".into());
    line("wire g_ent_next = !load && rd_next;".into());
    line("wire g_ent_rom = !load && !rd_next && rd_cur && g_done;".into());
    line("wire g_enter = g_ent_load || g_ent_next || g_ent_rom;".into());
    line(format!(
        "wire [{}:0] s_w = g_ent_load ? first_loop(e_start) : g_ent_next ? first_loop(n_start) : g_ent_rom ? lq : cur;",
        tl - 1
    ));
    line(format!("wire [1:0] s_kind = s_w[{}:{}];", f::KIND + 1, f::KIND));
    line(format!("wire [1:0] s_first = s_w[{}:{}];", f::FIRST + 1, f::FIRST));
    line(format!("wire [4:0] s_reps1 = s_w[{}:{}];", f::REPS1 + 4, f::REPS1));
    line(format!("wire [3:0] s_terms = s_w[{}:{}];", f::TERMS + 3, f::TERMS));
    line(format!("wire signed [15:0] s_add0 = {};", zx("s_w", f::ADD_D0 + 11, f::ADD_D0)));
    line(format!("wire signed [15:0] s_adds0 = {};", sx("s_w", f::ADD_DS + 5, f::ADD_DS)));
    line(format!("wire signed [15:0] s_addd = {};", sx("s_w", f::ADD_DD + 1, f::ADD_DD)));
    line("wire s_dot = s_kind == 2'd0;".into());
    line("wire s_ld = s_dot && s_first == 2'd1;".into());
    line("wire [3:0] src_k = g_enter ? 4'd0 : g_k;".into());
    line("wire [4:0] src_r = g_enter ? 5'd0 : g_r;".into());
    line("wire [4:0] src_tl = g_enter ? {1'b0, s_terms} : g_tl;".into());
    line("wire signed [15:0] src_add = g_enter ? s_add0 : g_add;".into());
    line("wire signed [15:0] src_adds = g_enter ? s_adds0 : g_adds;".into());
    line("wire s_addw = s_ld && src_k == 4'd0;".into());
    line(format!("wire [4:0] s_chunks = ({{1'b0, s_terms}} + 5'd{}) >> {lg};", lanes - 1));
    line("wire [4:0] s_wpr = s_dot ? ({4'd0, s_ld} + s_chunks) : 5'd1;".into());
    line("wire s_lastw = {1'b0, src_k} + 5'd1 == s_wpr;".into());
    line("wire s_lastr = src_r == s_reps1;".into());
    // The operands' generators.
    let p0 = c.p_base;
    for (x, (mo, fo)) in ops.iter().zip([(f::A_MODE, f::A_FIELDS), (f::B_MODE, f::B_FIELDS)]) {
        let x = *x;
        line(format!("wire [1:0] {x}_mode = s_w[{}:{mo}];", mo + 1));
        line(format!("wire [{}:0] {x}_f = s_w[{}:{fo}];", GEN_BITS - 1, fo + GEN_BITS - 1));
        line(format!("wire {x}_lin = {x}_mode == 2'd0;"));
        line(format!("wire {x}_sym = {x}_mode == 2'd1;"));
        line(format!("wire {x}_tab = {x}_sym ? {x}_f[7] : {x}_f[15];"));
        line(format!("wire [11:0] {x}_cf = {x}_sym ? {x}_f[19:8] : {x}_f[27:16];"));
        line(format!("wire signed [15:0] {x}_e_rep = {x}_sym ? {} : {};", zx(&format!("{x}_f"), 4, 0), zx(&format!("{x}_f"), 11, 0)));
        line(format!(
            "wire signed [15:0] {x}_e_reps = {x}_lin ? {} : {x}_sym ? {} : {};",
            sx(&format!("{x}_f"), 18, 12),
            sx(&format!("{x}_f"), 6, 5),
            sx(&format!("{x}_f"), 13, 12)
        ));
        line(format!("wire signed [15:0] {x}_rdd = {x}_lin ? {} : 16'sd0;", sx(&format!("{x}_f"), 20, 19)));
        line(format!("wire signed [15:0] {x}_e_col = {x}_tab ? {} : {};", zx(&format!("{x}_cf"), 6, 0), zx(&format!("{x}_cf"), 4, 0)));
        line(format!("wire signed [15:0] {x}_cstep = {x}_tab ? {} : {};", sx(&format!("{x}_cf"), 11, 7), sx(&format!("{x}_cf"), 6, 5)));
        line(format!(
            "wire signed [15:0] {x}_ts = {x}_lin ? {} : {x}_tab ? 16'sd1 : {};",
            sx(&format!("{x}_f"), 26, 21),
            sx(&format!("{x}_cf"), 9, 7)
        ));
        line(format!("wire signed [15:0] {x}_tt = {x}_lin ? {} : 16'sd0;", sx(&format!("{x}_f"), 28, 27)));
        line(format!("wire {x}_s25 = {x}_f[14];"));
        // Sources.
        line(format!("wire signed [15:0] {x}_src_rep = g_enter ? {x}_e_rep : {x}_rep;"));
        line(format!("wire signed [15:0] {x}_src_reps = g_enter ? {x}_e_reps : {x}_reps;"));
        line(format!("wire signed [15:0] {x}_src_crep = g_enter ? {x}_e_col : {x}_crep;"));
        // A rep's lane base (Lin: 0; a col: its rep part), at entry and at the next rep.
        line(format!("wire signed [15:0] {x}_ib = {x}_lin ? 16'sd0 : {x}_e_col;"));
        line(format!("wire signed [15:0] {x}_nb = {x}_lin ? 16'sd0 : {x}_src_crep + {x}_cstep;"));
        line(format!("wire signed [15:0] {x}_sdd = {};", cmul(l * l, &format!("{x}_tt"))));
        line(format!("wire [4:0] {x}_x = {x}_src_rep[4:0];"));
        for j in 0..lanes {
            let ji = j as i64;
            let init = |b: &str| format!("{b} + {} + {}", cmul(ji, &format!("{x}_ts")), cmul(c2(ji), &format!("{x}_tt")));
            let step = format!("{} + {}", cmul(l, &format!("{x}_ts")), cmul(l * ji + c2(l), &format!("{x}_tt")));
            line(format!("wire signed [15:0] {x}_i{j} = {};", init(&format!("{x}_ib"))));
            line(format!("wire signed [15:0] {x}_n{j} = {};", init(&format!("{x}_nb"))));
            line(format!("wire signed [15:0] {x}_st{j} = {step};"));
            line(format!("wire signed [15:0] {x}_src_l{j} = g_enter ? {x}_i{j} : {x}_l{j};"));
            line(format!("wire signed [15:0] {x}_src_s{j} = g_enter ? {x}_st{j} : {x}_s{j};"));
            line(format!("wire [4:0] {x}_c{j} = {x}_tab ? col_tab({x}_src_l{j}[6:0]) : {x}_src_l{j}[4:0];"));
            line(format!("wire {x}_ge{j} = {x}_x >= {x}_c{j};"));
            line(format!("wire [4:0] {x}_mx{j} = {x}_ge{j} ? {x}_x : {x}_c{j};"));
            line(format!("wire [4:0] {x}_mn{j} = {x}_ge{j} ? {x}_c{j} : {x}_x;"));
            line(format!(
                "wire [11:0] {x}_ad{j} = {x}_lin ? {x}_src_rep[11:0] + {x}_src_l{j}[11:0]\n   \
                 : {x}_sym ? 12'd{p0} + {{3'd0, tri_row({x}_mx{j})}} + {{7'd0, {x}_mn{j}}}\n   \
                 : {x}_src_rep[11:0] + ({x}_s25 ? {{3'd0, {x}_c{j}, 4'd0}} + {{4'd0, {x}_c{j}, 3'd0}} + {{7'd0, {x}_c{j}}} : {{3'd0, {x}_c{j}, 4'd0}} - {{6'd0, {x}_c{j}, 1'd0}});"
            ));
        }
    }
    // The word at the position: a Load's addend word, or L pairs of terms (zero pairs past
    // the rep's terms).
    for j in 0..lanes {
        let a = if j == 0 { "src_add[11:0]".to_string() } else { "12'd0".to_string() };
        line(format!("wire g_real{j} = !s_addw && src_tl > 5'd{j};"));
        line(format!("wire [11:0] g_pa{j} = s_addw ? {a} : g_real{j} ? a_ad{j} : 12'd0;"));
        line(format!("wire [11:0] g_pb{j} = g_real{j} ? b_ad{j} : 12'd0;"));
        if lanes > 1 {
            let z = if j == 0 { "!s_addw && !g_real0".to_string() } else { format!("!g_real{j}") };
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
    // The loop ROM's read: the loop after the one entered.
    let succ = |s: &str, jat: &str, jto: &str| format!("(({s} + {TERM_PTR_BITS}'d1) == {jat}) ? {jto} : ({s} + {TERM_PTR_BITS}'d1)");
    line(format!("wire [{am}:0] g_raddr = g_ent_rom ? lp : g_ent_load ? {} : {};", succ("e_start", "e_jat", "e_jto"), succ("n_start", "n_jat", "n_jto")));
    line(format!("wire [{am}:0] g_jat_now = g_ent_load ? e_jat : g_ent_next ? n_jat : g_jat;"));
    line(format!("wire [{am}:0] g_jto_now = g_ent_load ? e_jto : g_ent_next ? n_jto : g_jto;"));
    let k = (usize::BITS - (n - 1).max(1).leading_zeros()) as usize;
    let read = if k >= TERM_PTR_BITS {
        "lq <= lrom[g_raddr];".to_string()
    } else {
        format!("lq <= (g_raddr[{am}:{k}] == {}'d0) ? lrom[g_raddr[{}:0]] : {tl}'d0;", TERM_PTR_BITS - k, k - 1)
    };
    let mut upd = String::new();
    upd += "always @(posedge clock) begin\n   if (reset) begin\n      g_done <= 1'b0;\n   end else if (rd_en) begin\n      cur <= s_w;\n";
    upd += "      if (!s_lastw) begin\n         g_k <= src_k + 4'd1; g_r <= src_r; g_done <= 1'b0;\n         g_add <= src_add; g_adds <= src_adds;\n";
    for x in ops {
        upd += &format!("         {x}_rep <= {x}_src_rep; {x}_reps <= {x}_src_reps; {x}_crep <= {x}_src_crep;\n");
    }
    upd += "         if (s_addw) begin\n            g_tl <= src_tl;\n";
    for x in ops {
        for j in 0..lanes {
            upd += &format!("            {x}_l{j} <= {x}_src_l{j}; {x}_s{j} <= {x}_src_s{j};\n");
        }
    }
    upd += &format!("         end else begin\n            g_tl <= src_tl - 5'd{lanes};\n");
    for x in ops {
        for j in 0..lanes {
            upd += &format!("            {x}_l{j} <= {x}_src_l{j} + {x}_src_s{j}; {x}_s{j} <= {x}_src_s{j} + {x}_sdd;\n");
        }
    }
    upd += "         end\n      end else if (!s_lastr) begin\n         g_k <= 4'd0; g_r <= src_r + 5'd1; g_done <= 1'b0; g_tl <= {1'b0, s_terms};\n";
    upd += "         g_add <= src_add + src_adds; g_adds <= src_adds + s_addd;\n";
    for x in ops {
        upd += &format!("         {x}_rep <= {x}_src_rep + {x}_src_reps; {x}_reps <= {x}_src_reps + {x}_rdd; {x}_crep <= {x}_src_crep + {x}_cstep;\n");
        for j in 0..lanes {
            upd += &format!("         {x}_l{j} <= {x}_n{j}; {x}_s{j} <= {x}_st{j};\n");
        }
    }
    upd += "      end else begin\n         g_done <= 1'b1;\n      end\n";
    upd += &format!(
        "      if (g_enter) begin\n         {read}\n         lp <= ((g_raddr + {TERM_PTR_BITS}'d1) == g_jat_now) ? g_jto_now : (g_raddr + {TERM_PTR_BITS}'d1);\n         g_jat <= g_jat_now; g_jto <= g_jto_now;\n      end\n"
    );
    upd += "   end\n   // The queue's read: the word at the position (the generator steps on the same reads).\n   if (rd_en) dout <= g_word;\nend";
    line(upd);
    v
}
