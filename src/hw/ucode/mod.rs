//! The microcode ROM: the sequencer's op streams ([`crate::qmodel::microcode`]) encoded as
//! ROM words, with the plan's shifts folded in, and the Rust models of what the sequencer
//! does with them: [`UcodeImage::decode`] (the words back to ops, following the sequencer's pointers),
//! [`RomExecutor`] (the ops executed with the lane's integer semantics) and [`cycle_model`]
//! (the clock count of a command, exactly as the RTL counts it in `CYCLES`). The circuit holds
//! the term stream compactly, as loops with address generators ([`CompactImage`], "Compact
//! microcode" below), expanded by the term generator ([`LoopGen`]) into exactly the term words
//! described here.
//!
//! # Format
//!
//! The ROM is built for L MAC lanes ([`SUPPORTED_LANES`]: 1, 2, 4, 8; [`UcodeImage::lanes`]), the
//! design "L terms of one dot per clock". Two ROMs, read in parallel, both streamed in order:
//! the **op ROM** ([`OP_BITS`] = 26-bit headers, one per op) and the **term ROM**
//! ([`term_bits`]: 24-bit words at L = 1, 25 L bits at L > 1; one per lane command that reads
//! from it). Keeping headers out of the term stream means the header of the next op is
//! already on the op ROM's output when the last term of an op issues: ops follow each other
//! with no bubble.
//!
//! Op header (bit ranges):
//!
//! | bits | field | what |
//! | --- | --- | --- |
//! | `[1:0]` | `kind` | 0 dot, 1 sqrt, 2 recip, 3 scale |
//! | `[5:2]` | `n` / `aux` | dot: lane commands (1..=15, the first command and the term words); sqrt: pivot index; recip, scale: inverse slot (the exponent-file entry) |
//! | `[7:6]` | `first` | dot: the first command: 0 `Mul` (first term; with `sub` the negated `Mul`, [`MacCmd::Nmul`](super::mac::MacCmd), of a subtracted dot whose addend is folded), 1 `Load` (the addend), 2 `Clear` (no addend and no term, or a subtracted dot), 3 `Load` of the op's own `dst` (an in-place update: no term word) |
//! | `[8]` | `sub` | dot: terms are `Msub` (else `Mac`) |
//! | `[13:9]` | `shape` | index into the shape table |
//! | `[25:14]` | `dst` | the word written; [`TMP_FIELD`] = `0xFFF` is the TMP register |
//!
//! Term word at L = 1: `a` in `[11:0]`, `b` in `[23:12]` (word addresses; `0xFFF` reads TMP).
//! At L > 1 it holds L pairs, pair j in `[25j + 24 : 25j]`: `a` in its bits `[11:0]`, `b` in
//! `[23:12]` and a zero flag `z` in bit 24 (a zero product: the RTL forces that pair's `b` to
//! 0). Zero pairs are written `a = 0, b = 0, z = 1`; pair 0 is never one. (Word 0, A~'s first,
//! is host input: the encoder refuses an op that writes it, so a zero pair never waits for a
//! write-back.) A dot's lane commands: the first command if any (a `Load`: its own word, pair
//! 0 = `(addend, 0)`, the rest zero pairs; a `Clear` or a `Load` of `dst`: no term word), then
//! its terms in chunks of L in the microcode's order, one term word each, the last padded
//! with zero pairs (with no first command the first chunk is the `Mul`). A scale has one word,
//! `(numerator, inverse)` (the numerator a scratch word, or TMP); a sqrt and a recip one,
//! `(x, 0)`; each padded with zero pairs. The matrix memory has 2,509 words, so `0xFFF` is
//! never a memory word.
//!
//! **Folded addend** (issue #14 part 3, [`folds`]): at L > 1 a dot with an addend whose last
//! chunk has a free pair (`terms % L != 0`) and whose shape allows it ([`UcodeImage::fold_const`]:
//! d = addend_shift - product_shift in 0..=W - 2, or W - 1 in a subtracted dot) has no `Load` command: its addend is the pair
//! `(addend, FOLD_FIELD)` after its last term (a `Load` of dst's addend is dst), the header's
//! `first` is `Mul` (with `sub`: the negated `Mul`) and `n` = ceil(terms / L). The lane reads
//! that pair's b as `+/-2^d` (negative with `sub`), so `(addend * b) << product_shift` adds
//! `addend << addend_shift` exactly, in the command's one accumulate.
//!
//! Shape table ([`SHAPE_BITS`] = 19-bit entries, at most 32, shared by value): dot: the lane's
//! [`LaneShifts`](super::mac::LaneShifts) (`product_shift [5:0]`, `addend_shift [11:6]`, `rshift [18:12]`); sqrt:
//! `e = 2 F_L - F_x` (`[9:0]`, two's complement, the square-root unit's `e` port); scale:
//! `c = F_num - F_out + W - 3 - F_x` (`[9:0]`, two's complement), F_x the format the slot's
//! reciprocal was taken of. Recip ops use entry 0 (no constant); their x must be a memory word
//! (the leading-zero count is taken on the memory's read port).
//!
//! **Reciprocal exponent.** `datapath::recip_raw` normalises: with `b` the bit length of x,
//! the mantissa has `F = W - 3 + b - F_x` fractional bits. The sequencer counts leading zeros
//! (`lzc`, of the W-bit word): `b = W - lzc`, the reciprocal unit's `e = F_x + F = 2W - 3 -
//! lzc`, and `b` goes into the exponent file at the op's slot. A scale then writes back
//! with `s = c + b` (the lane's `rshift = s`, or for s < 0 `product_shift = -s`, `rshift = 0`,
//! exact as long as the accumulator holds the raised product, checked here).
//!
//! **Commands.** [`Command::index`]: 0 predict, 1 update 14 rows symmetric, 2 update 14
//! published, 3 update 6 symmetric, 4 update 6 published. Each has a [`CommandEntry`]: where
//! its ops and terms start, how many ops, and one optional jump of each pointer (the published
//! update shares its first 1,379 (14 rows) or 519 (6 rows) ops, the innovation covariance and
//! the Cholesky, with the symmetric one, then jumps to its own tail). Both ROMs end with one
//! zero pad word (the sequencer's prefetch reads one past the end).
//!
//! **Lane semantics** ([`RomExecutor`]): each lane command adds to the accumulator (a first
//! `Mul` loads it) the exact sum of its pairs' products, shifted (`Msub`: subtracts it): one
//! accumulator operation per lane command, so the sticky overflow flag is checked per lane
//! command. At L = 1 that is the sequential dot; at any L the value is the same (mod 2^A).
//!
//! # Cycle model
//!
//! Cycle 0 is the clock of the start strobe; the core is busy from cycle 1. The start loads
//! the op and term ROMs' prefetch queues ([`super::prefetch`]), whose first words reach the
//! queues' heads in cycle 2 ([`START_ISSUE`]): the first issue. Every clock the sequencer
//! issues at most one lane command: it presents the term word's addresses to the memory
//! (cycle I), the operands reach the lane in cycle I + 1, the lane writes back after
//! [`MAC_LATENCY`](super::mac::MAC_LATENCY) = 8 clocks and the sequencer writes the word at
//! the end of cycle I + [`ISSUE_TO_WRITE`] = I + 9. A command stalls only while one of the
//! words of its real pairs has a write-back in flight: a memory word written by a command
//! issued in the last 9 cycles, TMP written by one issued in the last 8 (TMP is read a cycle
//! later, from its register). The queues never run dry while the sequencer takes a word a
//! clock, so nothing else stalls. A square root or reciprocal reads x in cycle I, registers it
//! (SX, I + 1) and decides its failure in I + 2 (SY: x below the threshold of the unit's
//! function, [`crate::hw::sqrt::sqrt_fail_threshold`], [`crate::hw::recip::recip_fail_threshold`];
//! a failing pivot stops the command there, nothing after it issued) and starts its unit (a
//! square root in I + 2; a reciprocal in I + 3, when the memory's count of x is registered; its
//! unit has a load clock, [`crate::hw::recip`]); the units run two iterations a clock, so the
//! result is written at the end of I + [`serial_clocks`] - 1 (I + 2 + S for a square root, S =
//! [`crate::hw::sqrt::sqrt_cycles`] = 1 + floor(W / 2); I + 3 + R for a reciprocal, R =
//! [`crate::hw::recip::recip_cycles`] = 2 + floor((W - 1) / 2)). The next op may issue in
//! I + 3 ([`SERIAL_ISSUE_CLOCKS`]): every command of an op whose dst is the serial op's (a
//! read of the result, TMP too, or a write) and a second serial op wait until the cycle after
//! its write-back, and no command that writes back issues in the cycle ISSUE_TO_WRITE before
//! it (the memory's one write port: the *hole*). After the last op the core waits for the last
//! write-back (a lane's or a serial op's)
//! and is idle (done) the cycle after: `CYCLES` = the busy clocks. So a command takes (lane
//! commands) + (stalls: RAW, on a serial result, the hole) + (3 per sqrt or recip) + (the final
//! drain) clocks; the
//! lane commands are, per dot, ceil(terms / L) plus one with an addend that does not fold or a
//! `Clear`, and one per scale. [`cycle_model`] computes it from the decoded ROM; [`CycleCount::macs`] counts
//! products, the work bound is `macs / L`.
//!
//! For W = 26 (the vendored-trace plan) at L = 1: predict 2,510 clocks for 2,474 MACs (no stall);
//! the 14-row update 12,695 for 11,748 MACs (symmetric: 808 loads/clears, 44 stall clocks, 84
//! held by the serial ops; 13,362 with 490 serial clocks when they blocked the issue and the
//! finish phase was not interleaved, 840 when they ran one bit a clock) and 15,551 for 14,268
//! (published); the 6-row update 4,880 / 5,526
//! ([`cycle_trace`] op by op; `qekf cycles` per hot spot). The program batches its divisions (a
//! Cholesky column, a column of G or K: every numerator into a word of its own, then the scales), so a
//! scale never waits for its own numerator; when every numerator went through the one TMP register
//! the 14-row update took 15,510 clocks, 2,136 of them stalls.
//!
//! # The innovation gate
//!
//! With CTRL.GATE_EN an update (alone, or chained in a step) pauses after its innovation phase
//! (the ops writing M and S: [`Microcode::pause`](crate::qmodel::microcode::Microcode::pause) of them) so that the host can gate the
//! measurement groups and patch the excluded rows (`qekf_core::coproc_gate`). No ROM bit marks
//! the spot (the op ROM's 26 bits are full, and so are the ECP5-25F's block RAMs): each
//! [`CommandEntry`] holds `pause_left`, the value of the sequencer's ops-left counter at the
//! last innovation op, and the sequencer compares the two as it takes an op (a third small
//! table of constants beside the op and term pointer tables; 0 for the prediction). The
//! published update shares the symmetric one's innovation, so both pause at the same op.
//!
//! CYCLES and SAT_COUNT count per *segment*: the pause ends the first (start to pause,
//! including the drain of its last write-backs, with the DONE pulse as at a command's end),
//! the RESUME strobe starts the second (its clock is cycle 0; the next op and its term word are
//! at the full queues' heads, so the first issue is in cycle 1, [`RESUME_ISSUE`]; nothing is in
//! flight).
//! [`segments_cycle_model`] gives each segment's clocks; the second is `trace_ops` of the
//! remaining ops from an empty pipeline. The pause costs the first segment's drain (at most
//! `ISSUE_TO_WRITE + 1` clocks; 10 for the 14-row step at W = 26, L = 1: 15,204 against
//! 15,194), and nothing at all without GATE_EN (the same clocks as before, `tests/cycles.rs`).
//!
//! # More lanes (L = 2, 4, 8)
//!
//! *L terms of one dot per clock*: the ROM side here (format, decoder, executor, cycle model;
//! `qekf cycles --lanes L`), the circuit in [`super::coproc`] (L multipliers whose products are
//! summed into one accumulate-add per clock, [`super::mac::MulSum`]; the scoreboard compares 2L
//! addresses per stage, [`super::fetch::TermFetch`]; 2L memory copies), generated and simulated
//! at W = 26 (`replay --engine rtl|verilator --lanes L`: the states of L = 1, CYCLES = this
//! model). At W = 26 the 14-row step command (symmetric) takes 15,194 / 8,611 / 5,173 / 3,448
//! clocks at L = 1 / 2 / 4 / 8 for 14,222 MACs: 1.07 / 1.21 / 1.46 / 1.95 times `macs / L`
//! (8,667 / 5,256 / 3,545 at L = 2 / 4 / 8 before the Cholesky's subtracted numerators folded
//! their addend with -2^(W-1); 15,861 / 9,368 / 5,982 / 4,282 while the serial ops blocked the
//! issue and the finish phase was not interleaved; 9,567 / 6,593 / 4,946 at L = 2 / 4 / 8 before
//! the addends folded); what grows is the share of the lane commands without L products: the
//! scales, the addend loads left (a dot whose terms fill every chunk, or whose shape does not
//! fold) and the short dots (A's sparse rows); at L = 8 the 2,707 ops bound the step (1.28
//! times that). The
//! other design, *L lanes on independent dots* scheduled by the compiler (VLIW bundles padded
//! with `Nop`), is not built.
//!
//! 2L operand reads per clock cost 2L copies of the 2,509-word memory (5 DP16KD each at
//! W = 26). With the term words in a ROM the ECP5-25F was full at L = 1 (56 of 56 with two
//! copies and the ROMs), the 45F's 108 held L = 4 (101), and L = 8 (16 copies, a 200-bit term
//! ROM) needed the 85F. Banking (P, M, G striped over banks by column, conflict-free for the
//! dense products but not for A's and H's sparse rows) would trade copies for a scheduling
//! constraint; it is not built.
//!
//! # Compact microcode (GitHub issue #14 part 2)
//!
//! The term stream is held as **loops** ([`CompactImage`], its module doc: one [`Loop`] per run
//! of ops of one kind whose `dst`, addend and operand addresses follow rules; operand address
//! generators [`AddrGen`]: linear/quadratic strides, P's packed triangle read symmetric, rows of
//! M or T at H's columns from a 110-entry index table), 683 of them for the five commands at
//! W = 26. The circuit's term fetch expands them ([`super::termgen`], model [`LoopGen`]): a
//! loop ROM of 683 x [`TERM_LOOP_BITS`] = 96 bits (a loop ahead, each command's first loop and
//! first word constants; a loop entered at the read of the previous loop's last word, so the
//! word emitted is a function of registers only) feeds per-lane address units behind the term
//! prefetch queue, one term word per read, so the queue's heads are the term words above on
//! the same clocks (the cycle model and every figure here are unchanged). [`UcodeImage::rom_size`]
//! (`qekf codegen`, `qekf cycles`): the op ROM (5,289 x 26) and the loop ROM with the tables
//! are 203,974 bits and at most 15 DP16KD at every L, against 855,072 bits / 54 at L = 1 and
//! 1.24 Mbit / 75 at L = 4 with a term word per lane command (the shipped plan; this
//! module's test plan gives the same, both having 18 shapes). Placed on the ECP5-25F (`qekf synth --target ecp5-25f
//! --word-bits 26 --lanes L`): 21 of its 56 DP16KD at L = 1 (74.1 MHz), 45 at L = 4
//! (59.3 MHz). The op headers can come from the same loops ([`CompactImage::expand`],
//! [`LOOP_BITS`] = 127-bit loop words: 79,124 bits, 8 DP16KD in all; [`UcodeImage::compact_size`]); that op generator is modelled, not
//! built.

mod compact;
mod cycles;
mod decode;
mod encode;
mod exec;
mod format;
mod loopgen;
mod size;
#[cfg(test)]
mod test_plan;

pub use self::compact::{
    term_loop, AddrGen, Col, CompactEntry, CompactImage, CompactSize, Lin1, Loop, GEN_BITS, LOOP_BITS, LOOP_FIELDS, MAX_REPS, TABLE_BITS,
    TERM_LOOP_BITS,
};
pub use self::cycles::{
    cycle_model, cycle_trace, run_ops, segments_cycle_model, serial_clocks, step_cycle_model, CycleCount, ISSUE_TO_WRITE, RESUME_ISSUE,
    SERIAL_ISSUE_CLOCKS, START_ISSUE,
};
pub use self::encode::UcodeImage;
pub use self::exec::{ExecError, RomExecutor};
pub use self::format::{
    check_lanes, fold_bit, fold_const, folds, term_bits, word_pair, Command, CommandEntry, First, RomOp, TermWord, CMD_OP_BITS, COMMAND_BITS,
    EXP_BITS, EXP_SLOTS, FIRST_CLEAR, FIRST_LOAD, FIRST_LOAD_DST, FIRST_MUL, FOLD_FIELD, KIND_DOT, KIND_RECIP, KIND_SCALE, KIND_SQRT,
    MAX_DOT_COMMANDS, MEM_ADDR_BITS, N_COMMANDS, OP_BITS, OP_PTR_BITS, PAIR_BITS, SHAPE_BITS, SHAPE_INDEX_BITS, SUPPORTED_LANES, TERM_BITS,
    TERM_PTR_BITS, TMP_FIELD,
};
pub use self::loopgen::{EntryRegs, GenRegs, GenStream, GenWord, LoopGen, OpRegs};
pub use self::size::{dp16kd_blocks, RomSize};
