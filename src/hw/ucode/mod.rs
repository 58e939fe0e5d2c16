//! The microcode ROM: the sequencer's op streams ([`crate::qmodel::microcode`]) encoded as
//! ROM words, with the plan's shifts folded in, and the Rust models of what the sequencer
//! does with them: [`UcodeImage::decode`] (the words back to ops, following the sequencer's pointers),
//! [`RomExecutor`] (the ops executed with the lane's integer semantics) and [`cycle_model`]
//! (the clock count of a command, exactly as the RTL counts it in `CYCLES`).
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
//! | `[7:6]` | `first` | dot: the first command: 0 `Mul` (first term), 1 `Load` (the addend), 2 `Clear` (no addend and no term, or a subtracted dot), 3 `Load` of the op's own `dst` (an in-place update: no term word) |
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
//! Shape table ([`SHAPE_BITS`] = 19-bit entries, at most 32, shared by value): dot: the lane's
//! [`LaneShifts`] (`product_shift [5:0]`, `addend_shift [11:6]`, `rshift [18:12]`); sqrt:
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
//! Cycle 0 is the clock of the start strobe; the core is busy from cycle 1, in which the ROM
//! outputs hold the first op and term. Every clock the sequencer issues at most one lane
//! command: it presents the term word's addresses to the memory (cycle I), the operands reach
//! the lane in cycle I + 1, the lane writes back after [`MAC_LATENCY`] clocks and the
//! sequencer writes the word at the end of cycle I + 5. A command stalls only while one of
//! the words of its real pairs has a write-back in flight: a memory word written by a command
//! issued in the last 5 cycles, TMP written by one issued in the last 4 (TMP is read a cycle
//! later, from its register). A square root or reciprocal reads x in cycle I, registers it (and its
//! leading-zero count) in I + 1, starts its unit in I + 2, writes at the end of I + 2 + W and
//! the next op issues in I + 3 + W. After the last op the core waits for the last write-back
//! and is idle (done) the cycle after: `CYCLES` = the busy clocks. So a command takes (lane
//! commands) + (RAW stalls) + (W + 3 per sqrt and recip) + (the final drain) clocks; the
//! lane commands are, per dot, ceil(terms / L) plus one with an addend or a `Clear`, and one
//! per scale. [`cycle_model`] computes it from the decoded ROM; [`CycleCount::macs`] counts
//! products, the work bound is `macs / L`.
//!
//! For W = 26 (the vendored-trace plan) at L = 1: predict 2,505 clocks for 2,474 MACs (no stall);
//! the 14-row update 13,511 for 11,748 MACs (symmetric: 808 loads/clears, 137 stall clocks, 812 in
//! the serial units) and 16,301 for 14,268 (published); the 6-row update 5,215 / 5,829
//! ([`cycle_trace`] op by op; `qekf cycles` per hot spot). The program batches its divisions (a
//! Cholesky column, a column of G or K: every numerator into a scratch word, then the scales), so a
//! scale never waits for its own numerator; when every numerator went through the one TMP register
//! the 14-row update took 15,510 clocks, 2,136 of them stalls.
//!
//! # The innovation gate
//!
//! With CTRL.GATE_EN an update (alone, or chained in a step) pauses after its innovation phase
//! (the ops writing M and S: [`Microcode::pause`] of them) so that the host can gate the
//! measurement groups and patch the excluded rows (`qekf_core::coproc_gate`). No ROM bit marks
//! the spot (the op ROM's 26 bits are full, and so are the ECP5-25F's block RAMs): each
//! [`CommandEntry`] holds `pause_left`, the value of the sequencer's ops-left counter at the
//! last innovation op, and the sequencer compares the two as it takes an op (a third small
//! table of constants beside the op and term pointer tables; 0 for the prediction). The
//! published update shares the symmetric one's innovation, so both pause at the same op.
//!
//! CYCLES and SAT_COUNT count per *segment*: the pause ends the first (start to pause,
//! including the drain of its last write-backs, with the DONE pulse as at a command's end),
//! the RESUME strobe starts the second (its clock is cycle 0, the next op and its term word are
//! on the ROM outputs in cycle 1, as after a start, and nothing is in flight).
//! [`segments_cycle_model`] gives each segment's clocks; the second is [`trace_ops`] of the
//! remaining ops from an empty pipeline. The pause costs the first segment's drain (at most
//! `ISSUE_TO_WRITE + 1` clocks; 6 for the 14-row step at W = 26, L = 1: 16,016 against
//! 16,010), and nothing at all without GATE_EN (the same clocks as before, `tests/cycles.rs`).
//!
//! # More lanes (L = 2, 4, 8)
//!
//! *L terms of one dot per clock*: the ROM side here (format, decoder, executor, cycle model;
//! `qekf cycles --lanes L`), the circuit in [`super::coproc`] (L multipliers whose products are
//! summed into one accumulate-add per clock, [`super::mac::MulSum`]; the scoreboard compares 2L
//! addresses per stage, [`super::fetch::TermFetch`]; 2L memory copies), generated and simulated
//! at W = 26 (`replay --engine rtl|verilator --lanes L`: the states of L = 1, CYCLES = this
//! model). At W = 26 the 14-row step command (symmetric) takes 16,010 / 9,689 / 6,706 / 5,056
//! clocks at L = 1 / 2 / 4 / 8 for 14,222 MACs: 1.13 / 1.36 / 1.89 / 2.84 times `macs / L`;
//! what grows is the share of the serial units' 812 clocks, of the addend loads (one lane
//! command per dot with an addend) and of the write-back latency between dependent dots. The
//! other design, *L lanes on independent dots* scheduled by the compiler (VLIW bundles padded
//! with `Nop`), is not built.
//!
//! 2L operand reads per clock cost 2L copies of the 2,509-word memory (5 DP16KD each at
//! W = 26): the ECP5-25F is full at L = 1 (56 of 56 with two copies and the ROMs), the 45F's
//! 108 hold L = 4 (101), and L = 8 (16 copies, a 200-bit term ROM) needs the 85F. Banking (P,
//! M, G striped over banks by column, conflict-free for the dense products but not for A's and
//! H's sparse rows) would trade copies for a scheduling constraint; it is not built.

use std::collections::BTreeMap;

use num_bigint::BigUint;

use qekf_core::datapath::DotShape;
use qekf_core::program::{Buf, UpdateForm, N_MEAS};
use qekf_core::qformat::{self, Overflow, QFormat, Rounding};

use super::mac::{LaneShifts, MAC_LATENCY, MAX_RSHIFT, MAX_SHIFT};
use super::HwError;
use crate::qmodel::microcode::{self, MemMap, Microcode, Op, TMP};

/// Bits of a matrix-memory word address in the ROMs.
pub const MEM_ADDR_BITS: usize = 12;
/// The address field value that names the TMP register.
pub const TMP_FIELD: u32 = (1 << MEM_ADDR_BITS) - 1;
/// Width of an op header.
pub const OP_BITS: usize = 26;
/// Width of a term word at one lane (`a [11:0]`, `b [23:12]`); see [`term_bits`].
pub const TERM_BITS: usize = 24;
/// The lane counts the encoder builds a ROM for.
pub const SUPPORTED_LANES: [u32; 4] = [1, 2, 4, 8];
/// Bits of one `(a, b, z)` pair of a term word at L > 1.
pub const PAIR_BITS: usize = 2 * MEM_ADDR_BITS + 1;
/// Width of the op ROM's address (at most 8,192 headers).
pub const OP_PTR_BITS: usize = 13;
/// Width of the term ROM's address (at most 32,768 words).
pub const TERM_PTR_BITS: usize = 15;
/// Width of a shape-table index (at most 32 entries).
pub const SHAPE_INDEX_BITS: usize = 5;
/// Width of a shape-table entry.
pub const SHAPE_BITS: usize = 19;
/// Width of the command index.
pub const COMMAND_BITS: usize = 3;
/// Commands in the ROM.
pub const N_COMMANDS: usize = 5;
/// Width of an exponent-file entry (b = bit length of a positive W-bit pivot, < 32, held at
/// the width of the scale-shift adder).
pub const EXP_BITS: usize = 10;
/// Entries of the exponent file (one per inverse slot).
pub const EXP_SLOTS: usize = 16;
/// Width of `CommandEntry` fields packed for the op-pointer table: start, count, jump at, jump to.
pub const CMD_OP_BITS: usize = 4 * OP_PTR_BITS;
/// Width of the term-pointer table: start, jump at, jump to.
pub const CMD_TERM_BITS: usize = 3 * TERM_PTR_BITS;

/// Width of a term word at `lanes` MAC lanes: [`TERM_BITS`] = 24 at one lane, else
/// [`PAIR_BITS`] * L (pair j: `a` at `[25j + 11 : 25j]`, `b` at `[25j + 23 : 25j + 12]`, the
/// zero flag at `25j + 24`).
pub fn term_bits(lanes: u32) -> usize {
    if lanes == 1 {
        TERM_BITS
    } else {
        PAIR_BITS * lanes as usize
    }
}

/// `Ok` for a lane count in [`SUPPORTED_LANES`], else the [`HwError::Lanes`] naming them (the
/// error the circuit's builds give too).
pub fn check_lanes(lanes: u32) -> Result<(), HwError> {
    if SUPPORTED_LANES.contains(&lanes) {
        Ok(())
    } else {
        Err(HwError::Lanes {
            lanes,
            supported: super::WordSet::OneOf(&SUPPORTED_LANES),
        })
    }
}

/// A term word (up to [`term_bits`]`(8)` = 200 bits).
pub type TermWord = BigUint;

/// The term word of `pairs` (1..=L real pairs; the rest of the word zero pairs).
fn term_word(pairs: &[(u32, u32)], lanes: u32) -> TermWord {
    debug_assert!(!pairs.is_empty() && pairs.len() <= lanes as usize);
    let ab = |&(a, b): &(u32, u32)| (a | b << MEM_ADDR_BITS) as u64;
    if lanes == 1 {
        return BigUint::from(ab(&pairs[0]));
    }
    (0..lanes as usize)
        .map(|j| {
            let pair = pairs.get(j).map_or(1 << (2 * MEM_ADDR_BITS), ab);
            BigUint::from(pair) << (PAIR_BITS * j)
        })
        .fold(BigUint::default(), |w, p| w | p)
}

/// Pair `j` of a term word at L lanes as `(a, b, z)` (z: a zero pair; never at L = 1).
pub fn word_pair(w: &TermWord, j: usize, lanes: u32) -> (u32, u32, bool) {
    let base = if lanes == 1 { 0 } else { PAIR_BITS * j };
    let p = (w >> base).iter_u64_digits().next().unwrap_or(0) & ((1 << PAIR_BITS) - 1);
    let mask = (1u64 << MEM_ADDR_BITS) - 1;
    ((p & mask) as u32, ((p >> MEM_ADDR_BITS) & mask) as u32, lanes > 1 && p >> (2 * MEM_ADDR_BITS) & 1 == 1)
}

/// The real pairs of a term word (the zero pairs left out), checked: pair 0 is real, a zero
/// pair has `a = b = 0`, nothing above the word's width.
fn term_pairs(w: &TermWord, lanes: u32) -> Result<Vec<(u32, u32)>, HwError> {
    if w.bits() > term_bits(lanes) as u64 {
        return Err(HwError::Encode(format!(
            "term word {w:#x} wider than {} bits",
            term_bits(lanes)
        )));
    }
    if lanes == 1 {
        let (a, b, _) = word_pair(w, 0, 1);
        return Ok(vec![(a, b)]);
    }
    let mut pairs = Vec::with_capacity(lanes as usize);
    for j in 0..lanes as usize {
        let (a, b, z) = word_pair(w, j, lanes);
        let (ab, p) = ((a, b), (a | b << MEM_ADDR_BITS) as u64 | (z as u64) << (2 * MEM_ADDR_BITS));
        if p >> (2 * MEM_ADDR_BITS) == 0 {
            pairs.push(ab);
        } else if j == 0 || p != 1 << (2 * MEM_ADDR_BITS) {
            return Err(HwError::Encode(format!("term word {w:#x}: bad zero pair {j}")));
        }
    }
    Ok(pairs)
}

/// Header `kind` codes.
pub const KIND_DOT: u32 = 0;
pub const KIND_SQRT: u32 = 1;
pub const KIND_RECIP: u32 = 2;
pub const KIND_SCALE: u32 = 3;
/// Header `first` codes.
pub const FIRST_MUL: u32 = 0;
pub const FIRST_LOAD: u32 = 1;
pub const FIRST_CLEAR: u32 = 2;
pub const FIRST_LOAD_DST: u32 = 3;

/// Lane commands a dot may have (the 4-bit `n` field).
pub const MAX_DOT_COMMANDS: usize = 15;
/// Clocks from a command's issue (memory read) to the end of the cycle its word is written.
pub const ISSUE_TO_WRITE: u64 = 1 + MAC_LATENCY as u64;

/// A command of the coprocessor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Command {
    Predict,
    Update { rows: usize, form: UpdateForm },
}

impl Command {
    /// Every command, in index order.
    pub const ALL: [Command; N_COMMANDS] = [
        Command::Predict,
        Command::Update {
            rows: N_MEAS,
            form: UpdateForm::Symmetric,
        },
        Command::Update {
            rows: N_MEAS,
            form: UpdateForm::Published,
        },
        Command::Update {
            rows: 6,
            form: UpdateForm::Symmetric,
        },
        Command::Update {
            rows: 6,
            form: UpdateForm::Published,
        },
    ];

    /// The sequencer's command index (what the core computes from the start strobe, ROWS and
    /// UPDATE_FORM).
    pub fn index(self) -> usize {
        match self {
            Command::Predict => 0,
            Command::Update { rows, form } => {
                let base = if rows == N_MEAS { 1 } else { 3 };
                base + (form == UpdateForm::Published) as usize
            }
        }
    }

    /// The microcode of the command.
    pub fn compile(self, map: &MemMap) -> Microcode {
        match self {
            Command::Predict => microcode::compile_predict(map),
            Command::Update { rows, form } => microcode::compile_update(map, rows, form),
        }
    }
}

/// Where a command lives in the ROMs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CommandEntry {
    pub op_start: u32,
    pub op_count: u32,
    /// The innovation gate's pause: when CTRL.GATE_EN is set, the op taken while the op
    /// counter (ops left, `op_count` at the first op) equals this is the last before the pause
    /// (an update's last innovation op: `op_count - pause + 1` for [`Microcode::pause`] ops;
    /// 0: the command never pauses). A third table, beside the op and term pointers.
    pub pause_left: u32,
    /// When the op pointer would step to `op_jump_at` it goes to `op_jump_to` (0: no jump).
    pub op_jump_at: u32,
    pub op_jump_to: u32,
    pub term_start: u32,
    pub term_jump_at: u32,
    pub term_jump_to: u32,
}

impl CommandEntry {
    /// The op-pointer table word: start `[12:0]`, count `[25:13]`, jump at `[38:26]`, jump to
    /// `[51:39]`.
    pub fn op_word(&self) -> u64 {
        let b = OP_PTR_BITS as u32;
        self.op_start as u64
            | (self.op_count as u64) << b
            | (self.op_jump_at as u64) << (2 * b)
            | (self.op_jump_to as u64) << (3 * b)
    }

    /// The term-pointer table word: start `[14:0]`, jump at `[29:15]`, jump to `[44:30]`.
    pub fn term_word(&self) -> u64 {
        let b = TERM_PTR_BITS as u32;
        self.term_start as u64
            | (self.term_jump_at as u64) << b
            | (self.term_jump_to as u64) << (2 * b)
    }

    /// Ops before the innovation gate's pause, if the command has one.
    pub fn pause_index(&self) -> Option<u32> {
        (self.pause_left != 0).then(|| self.op_count + 1 - self.pause_left)
    }

    fn op_succ(&self, p: u32) -> u32 {
        if self.op_jump_at != 0 && p + 1 == self.op_jump_at {
            self.op_jump_to
        } else {
            p + 1
        }
    }

    fn term_succ(&self, p: u32) -> u32 {
        if self.term_jump_at != 0 && p + 1 == self.term_jump_at {
            self.term_jump_to
        } else {
            p + 1
        }
    }
}

/// The first lane command of a dot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum First {
    Mul,
    Load,
    Clear,
    /// `Load` of the op's own destination word (an in-place update, `P -= G G^T`): the
    /// addend's address is the header's `dst`, so it has no term word.
    LoadDst,
}

/// An op as the sequencer sees it: what the ROM words say.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum RomOp {
    /// `reads`: one entry per lane command that reads (all but a `Clear`), its real `(a, b)`
    /// pairs (1..=L; a `Load`'s and a `LoadDst`'s: `(addend, 0)` alone).
    Dot {
        first: First,
        subtract: bool,
        commands: u32,
        shape: u32,
        dst: u32,
        reads: Vec<Vec<(u32, u32)>>,
    },
    Sqrt {
        pivot: u32,
        shape: u32,
        dst: u32,
        x: u32,
    },
    Recip {
        slot: u32,
        dst: u32,
        x: u32,
    },
    Scale {
        slot: u32,
        shape: u32,
        dst: u32,
        /// The numerator: a memory word or [`TMP_FIELD`].
        num: u32,
        inv: u32,
    },
}

impl RomOp {
    /// Lane commands of the op (0 for the serial units).
    pub fn lane_commands(&self) -> u64 {
        match self {
            RomOp::Dot { commands, .. } => *commands as u64,
            RomOp::Scale { .. } => 1,
            _ => 0,
        }
    }

    fn header(&self) -> u32 {
        let (kind, n, first, sub, shape, dst) = match self {
            RomOp::Dot {
                first,
                subtract,
                commands,
                shape,
                dst,
                ..
            } => {
                let f = match first {
                    First::Mul => FIRST_MUL,
                    First::Load => FIRST_LOAD,
                    First::Clear => FIRST_CLEAR,
                    First::LoadDst => FIRST_LOAD_DST,
                };
                (KIND_DOT, *commands, f, *subtract as u32, *shape, *dst)
            }
            RomOp::Sqrt {
                pivot, shape, dst, ..
            } => (KIND_SQRT, *pivot, 0, 0, *shape, *dst),
            RomOp::Recip { slot, dst, .. } => (KIND_RECIP, *slot, 0, 0, 0, *dst),
            RomOp::Scale {
                slot, shape, dst, ..
            } => (KIND_SCALE, *slot, 0, 0, *shape, *dst),
        };
        kind | n << 2 | first << 6 | sub << 8 | shape << 9 | dst << 14
    }

    /// Products of the op (a dot's terms; 1 for a scale).
    pub fn macs(&self) -> u64 {
        match self {
            RomOp::Dot { first, reads, .. } => reads
                .iter()
                .skip(matches!(first, First::Load | First::LoadDst) as usize)
                .map(|p| p.len() as u64)
                .sum(),
            RomOp::Scale { .. } => 1,
            _ => 0,
        }
    }

    fn term_words(&self, lanes: u32) -> Vec<TermWord> {
        match self {
            RomOp::Dot { first, reads, .. } => reads
                .iter()
                .skip((*first == First::LoadDst) as usize)
                .map(|p| term_word(p, lanes))
                .collect(),
            RomOp::Sqrt { x, .. } | RomOp::Recip { x, .. } => vec![term_word(&[(*x, 0)], lanes)],
            RomOp::Scale { num, inv, .. } => vec![term_word(&[(*num, *inv)], lanes)],
        }
    }
}

/// Header fields.
fn field(word: u32, lsb: u32, bits: u32) -> u32 {
    (word >> lsb) & ((1 << bits) - 1)
}

/// Sign-extends the low `bits` bits.
fn sext(v: u32, bits: u32) -> i32 {
    ((v << (32 - bits)) as i32) >> (32 - bits)
}

/// The size of a ROM image ([`UcodeImage::rom_size`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RomSize {
    /// Op headers ([`OP_BITS`] each), term words ([`term_bits`] each), shape-table entries
    /// ([`SHAPE_BITS`] each; in logic, not block RAM), pad words included.
    pub ops: usize,
    pub terms: usize,
    pub shapes: usize,
    /// Total bits of the three.
    pub bits: usize,
    /// ECP5 DP16KD blocks of the op and term ROMs (an estimate: [`dp16kd_blocks`]).
    pub dp16kd: usize,
}

impl std::fmt::Display for RomSize {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "microcode: {} ops, {} term words, {} shapes; {} bits ({:.2} Mbit), at most {} ECP5 DP16KD block RAMs (one aspect ratio per ROM)",
            self.ops,
            self.terms,
            self.shapes,
            self.bits,
            self.bits as f64 / 1e6,
            self.dp16kd
        )
    }
}

/// Block RAMs of an ECP5 (DP16KD: 18 kbit, as 16384 x 1, 8192 x 2, 4096 x 4, 2048 x 9, 1024 x 18
/// or 512 x 36) for a ROM of `depth` words of `width` bits: the fewest over its aspect ratios,
/// blocks side by side for the width and stacked for the depth (what a synthesis tool can reach
/// without packing two ROMs into one block or mixing aspect ratios, so an upper estimate).
pub fn dp16kd_blocks(depth: usize, width: usize) -> usize {
    if depth == 0 || width == 0 {
        return 0;
    }
    [(16384, 1), (8192, 2), (4096, 4), (2048, 9), (1024, 18), (512, 36)].iter().map(|&(d, w)| depth.div_ceil(d) * width.div_ceil(w)).min().unwrap_or(0)
}

/// The ROM contents for one scaling plan.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UcodeImage {
    pub word_bits: u32,
    pub acc_bits: u32,
    pub rounding: Rounding,
    /// MAC lanes (one of [`SUPPORTED_LANES`]): the pairs of a term word.
    pub lanes: u32,
    /// Op headers, then one zero pad word.
    pub ops: Vec<u32>,
    /// Term words ([`term_bits`] wide), then one zero pad word.
    pub terms: Vec<TermWord>,
    /// The shape table (at most 32 entries).
    pub shapes: Vec<u32>,
    /// By [`Command::index`].
    pub commands: [CommandEntry; N_COMMANDS],
}

fn addr(a: microcode::Addr) -> Result<u32, HwError> {
    if a == TMP {
        Ok(TMP_FIELD)
    } else if (a as u32) < TMP_FIELD {
        Ok(a as u32)
    } else {
        Err(HwError::Encode(format!(
            "address {a} does not fit the {MEM_ADDR_BITS}-bit ROM fields"
        )))
    }
}

/// A destination address: never word 0, which the zero pairs of a term word name (the RTL's
/// scoreboard compares every pair's addresses; word 0 is A~'s first, host input).
fn dst_addr(a: microcode::Addr) -> Result<u32, HwError> {
    match addr(a)? {
        0 => Err(HwError::Encode(
            "an op writes word 0, which the zero pairs of the term words read".into(),
        )),
        d => Ok(d),
    }
}

/// Shape-table interning.
#[derive(Default)]
struct Shapes {
    words: Vec<u32>,
    index: BTreeMap<u32, u32>,
}

impl Shapes {
    fn intern(&mut self, word: u32) -> Result<u32, HwError> {
        if let Some(&i) = self.index.get(&word) {
            return Ok(i);
        }
        let i = self.words.len() as u32;
        if i >= 1 << SHAPE_INDEX_BITS {
            return Err(HwError::Encode(format!(
                "more than {} distinct shapes",
                1 << SHAPE_INDEX_BITS
            )));
        }
        self.words.push(word);
        self.index.insert(word, i);
        Ok(i)
    }
}

/// The formats and the lane geometry the encoder works with.
struct Encoder<'a> {
    formats: &'a [QFormat; Buf::COUNT],
    word_bits: u32,
    acc_bits: u32,
    lanes: u32,
    map: MemMap,
    shapes: Shapes,
}

impl Encoder<'_> {
    fn fmt(&self, b: Buf) -> QFormat {
        self.formats[b as usize]
    }

    fn slot(&self, a: microcode::Addr) -> Result<u32, HwError> {
        let base = self.map.base[Buf::InvD as usize] as u32;
        let s = (a as u32)
            .checked_sub(base)
            .filter(|&s| (s as usize) < N_MEAS);
        s.ok_or_else(|| HwError::Encode(format!("word {a} is not an inverse slot")))
    }

    /// `recip_x[slot]`: the format of the x each slot's reciprocal was taken of, in this command.
    fn rom_op(
        &mut self,
        op: &Op,
        recip_x: &mut [Option<QFormat>; N_MEAS],
    ) -> Result<RomOp, HwError> {
        Ok(match op {
            Op::Dot {
                out,
                dst,
                addend,
                a,
                b,
                terms,
                subtract,
            } => {
                let shape = DotShape::new(
                    self.fmt(*a),
                    self.fmt(*b),
                    addend.map(|(bf, _)| self.fmt(bf)),
                    self.fmt(*out),
                );
                let sh = LaneShifts::new(&shape)?;
                let word = sh.product_shift | sh.addend_shift << 6 | sh.rshift << 12;
                let first = match addend {
                    Some((_, ad)) if ad == dst => First::LoadDst,
                    Some(_) => First::Load,
                    None if terms.is_empty() || *subtract => First::Clear,
                    None => First::Mul,
                };
                // The addend alone, then the terms in chunks of L.
                let lanes = self.lanes as usize;
                let mut reads = Vec::with_capacity(terms.len().div_ceil(lanes) + 1);
                if let Some((_, ad)) = addend {
                    reads.push(vec![(addr(*ad)?, 0)]);
                }
                let pairs = terms
                    .iter()
                    .map(|&(x, y)| Ok((addr(x)?, addr(y)?)))
                    .collect::<Result<Vec<_>, HwError>>()?;
                reads.extend(pairs.chunks(lanes).map(<[_]>::to_vec));
                let commands = reads.len() + (first == First::Clear) as usize;
                if commands > MAX_DOT_COMMANDS {
                    return Err(HwError::Encode(format!(
                        "a dot of {commands} lane commands (at most {MAX_DOT_COMMANDS})"
                    )));
                }
                RomOp::Dot {
                    first,
                    subtract: *subtract,
                    commands: commands as u32,
                    shape: self.shapes.intern(word)?,
                    dst: dst_addr(*dst)?,
                    reads,
                }
            }
            Op::Sqrt {
                pivot,
                dst,
                x_buf,
                x,
            } => {
                let e = super::sqrt::sqrt_shift(self.fmt(*x_buf), self.fmt(Buf::L));
                if !(-512..512).contains(&e) {
                    return Err(HwError::Encode(format!(
                        "square-root shift {e} outside the 10-bit port"
                    )));
                }
                if *pivot as usize >= EXP_SLOTS {
                    return Err(HwError::Encode(format!(
                        "pivot {pivot} does not fit 4 bits"
                    )));
                }
                let word = (e as u32) & 0x3FF;
                RomOp::Sqrt {
                    pivot: *pivot as u32,
                    shape: self.shapes.intern(word)?,
                    dst: dst_addr(*dst)?,
                    x: addr(*x)?,
                }
            }
            Op::Recip { dst, x_buf, x } => {
                if *x == TMP {
                    return Err(HwError::Encode("a reciprocal of TMP (its leading zeros are counted on the memory's read port)".into()));
                }
                let slot = self.slot(*dst)?;
                recip_x[slot as usize] = Some(self.fmt(*x_buf));
                RomOp::Recip {
                    slot,
                    dst: dst_addr(*dst)?,
                    x: addr(*x)?,
                }
            }
            Op::Scale {
                out,
                dst,
                num_buf,
                num,
                inv,
            } => {
                let slot = self.slot(*inv)?;
                let fx = recip_x[slot as usize].ok_or_else(|| {
                    HwError::Encode(format!(
                        "a scale by inverse slot {slot} before its reciprocal"
                    ))
                })?;
                let w = self.word_bits as i32;
                let c =
                    self.fmt(*num_buf).frac_bits - self.fmt(*out).frac_bits + w - 3 - fx.frac_bits;
                if !(-256..256).contains(&c) {
                    return Err(HwError::Encode(format!(
                        "scale constant {c} outside 9 bits"
                    )));
                }
                // Every pivot bit length b in 1..W gives a shift the lane carries exactly.
                let headroom = self.acc_bits as i32 - 2 * w;
                for b in 1..w {
                    let s = c + b;
                    if s > MAX_RSHIFT as i32 || -s > MAX_SHIFT as i32 || -s > headroom {
                        return Err(HwError::ShiftRange {
                            product_shift: (-s).max(0) as u32,
                            addend_shift: 0,
                            rshift: s.max(0) as u32,
                        });
                    }
                }
                let word = (c as u32) & 0x3FF;
                RomOp::Scale {
                    slot,
                    shape: self.shapes.intern(word)?,
                    dst: dst_addr(*dst)?,
                    num: addr(*num)?,
                    inv: addr(*inv)?,
                }
            }
        })
    }
}

impl UcodeImage {
    /// Encodes every command for W-bit words in `formats` (indexed by `Buf as usize`), an
    /// `acc_bits`-bit lane accumulator, `rounding` and `lanes` MAC lanes (one of
    /// [`SUPPORTED_LANES`]).
    pub fn new(
        formats: &[QFormat; Buf::COUNT],
        rounding: Rounding,
        acc_bits: u32,
        lanes: u32,
    ) -> Result<UcodeImage, HwError> {
        check_lanes(lanes)?;
        let word_bits = formats[0].word_bits;
        if formats.iter().any(|f| f.word_bits != word_bits) {
            return Err(HwError::Encode(
                "the plan's buffers have different word lengths".into(),
            ));
        }
        super::mac::MacGeometry::new(word_bits, acc_bits)?;
        let map = MemMap::new();
        if map.words >= TMP_FIELD as usize {
            return Err(HwError::Encode(format!(
                "{} memory words do not fit {MEM_ADDR_BITS}-bit addresses",
                map.words
            )));
        }
        let mut enc = Encoder {
            formats,
            word_bits,
            acc_bits,
            lanes,
            map: map.clone(),
            shapes: Shapes::default(),
        };
        // Entry 0 is the recip ops' (unused) shape.
        enc.shapes.intern(0)?;
        let mut ops: Vec<u32> = Vec::new();
        let mut terms: Vec<TermWord> = Vec::new();
        let mut commands = [CommandEntry::default(); N_COMMANDS];
        // Contiguous layouts so far: (rom ops, op start, term start of each op).
        let mut laid: Vec<(Vec<RomOp>, u32, Vec<u32>)> = Vec::new();
        for cmd in Command::ALL {
            let code = cmd.compile(&map);
            let mut recip_x = [None; N_MEAS];
            let rom: Vec<RomOp> = code
                .ops
                .iter()
                .map(|op| enc.rom_op(op, &mut recip_x))
                .collect::<Result<_, _>>()?;
            // The longest prefix shared with an earlier contiguous layout (worth a jump if long).
            let best = laid
                .iter()
                .map(|(l, start, tstarts)| {
                    (
                        rom.iter().zip(l).take_while(|(x, y)| x == y).count(),
                        *start,
                        tstarts,
                    )
                })
                .max_by_key(|(n, _, _)| *n)
                .filter(|(n, _, _)| *n >= 16 && *n < rom.len());
            let entry = &mut commands[cmd.index()];
            entry.op_count = rom.len() as u32;
            entry.pause_left = match code.pause {
                None => 0,
                Some(k) if k >= 1 && k < rom.len() => (rom.len() - k + 1) as u32,
                Some(k) => return Err(HwError::Encode(format!("a pause after op {k} of {} ({cmd:?})", rom.len()))),
            };
            let tail_from = match best {
                Some((n, start, tstarts)) => {
                    let prefix_terms: usize = rom[..n].iter().map(|o| o.term_words(lanes).len()).sum();
                    entry.op_start = start;
                    entry.op_jump_at = start + n as u32;
                    entry.op_jump_to = ops.len() as u32;
                    entry.term_start = tstarts[0];
                    entry.term_jump_at = tstarts[0] + prefix_terms as u32;
                    entry.term_jump_to = terms.len() as u32;
                    n
                }
                None => {
                    entry.op_start = ops.len() as u32;
                    entry.term_start = terms.len() as u32;
                    0
                }
            };
            let start = ops.len() as u32;
            let mut tstarts = Vec::with_capacity(rom.len());
            for op in &rom[tail_from..] {
                ops.push(op.header());
                tstarts.push(terms.len() as u32);
                terms.extend(op.term_words(lanes));
            }
            if tail_from == 0 {
                laid.push((rom, start, tstarts));
            }
        }
        ops.push(0);
        terms.push(TermWord::default());
        if ops.len() > 1 << OP_PTR_BITS || terms.len() > 1 << TERM_PTR_BITS {
            return Err(HwError::Encode(format!(
                "{} headers / {} term words exceed the ROM pointers",
                ops.len(),
                terms.len()
            )));
        }
        Ok(UcodeImage {
            word_bits,
            acc_bits,
            rounding,
            lanes,
            ops,
            terms,
            shapes: enc.shapes.words,
            commands,
        })
    }

    /// The ROM for a scaling plan with the default accumulator and `lanes` MAC lanes.
    pub fn for_plan(plan: &crate::qmodel::ScalingPlan, lanes: u32) -> Result<UcodeImage, HwError> {
        UcodeImage::new(
            &plan.formats,
            plan.rounding,
            super::default_acc_bits(plan.word_bits),
            lanes,
        )
    }

    /// Width of this ROM's term words: [`term_bits`] of its lanes.
    pub fn term_bits(&self) -> usize {
        term_bits(self.lanes)
    }

    /// The microcode's size: op headers, term words, the shape table, their bits, and an
    /// estimate of the ECP5 block RAMs they fill ([`dp16kd_blocks`] per ROM).
    pub fn rom_size(&self) -> RomSize {
        let (ops, terms, shapes) = (self.ops.len(), self.terms.len(), self.shapes.len());
        let (tb, ob) = (self.term_bits(), OP_BITS);
        RomSize {
            ops,
            terms,
            shapes,
            bits: ops * ob + terms * tb + shapes * SHAPE_BITS,
            dp16kd: dp16kd_blocks(ops, ob) + dp16kd_blocks(terms, tb),
        }
    }

    /// The ops of `cmd` as the sequencer reads them: the pointers walked as the RTL walks them.
    pub fn decode(&self, cmd: Command) -> Result<Vec<RomOp>, HwError> {
        let e = &self.commands[cmd.index()];
        let (mut p, mut t) = (e.op_start, e.term_start);
        let mut out = Vec::with_capacity(e.op_count as usize);
        let range = |i: u32| HwError::Encode(format!("ROM pointer {i} out of range"));
        let get = |v: &Vec<u32>, i: u32| v.get(i as usize).copied().ok_or_else(|| range(i));
        // The real pairs of the next term word.
        let term = |t: &mut u32| -> Result<Vec<(u32, u32)>, HwError> {
            let w = self.terms.get(*t as usize).ok_or_else(|| range(*t))?;
            *t = e.term_succ(*t);
            term_pairs(w, self.lanes)
        };
        for _ in 0..e.op_count {
            let h = get(&self.ops, p)?;
            let (kind, n, first, sub, shape, dst) = (
                field(h, 0, 2),
                field(h, 2, 4),
                field(h, 6, 2),
                field(h, 8, 1),
                field(h, 9, 5),
                field(h, 14, 12),
            );
            out.push(match kind {
                KIND_DOT => {
                    let first = match first {
                        FIRST_MUL => First::Mul,
                        FIRST_LOAD => First::Load,
                        FIRST_CLEAR => First::Clear,
                        _ => First::LoadDst,
                    };
                    let from_rom = n
                        .checked_sub(matches!(first, First::Clear | First::LoadDst) as u32)
                        .filter(|_| n > 0)
                        .ok_or_else(|| HwError::Encode("a dot of no command".into()))?;
                    let own = (first == First::LoadDst).then(|| vec![(dst, 0)]);
                    let reads = own
                        .into_iter()
                        .map(Ok)
                        .chain((0..from_rom).map(|_| term(&mut t)))
                        .collect::<Result<_, _>>()?;
                    RomOp::Dot {
                        first,
                        subtract: sub == 1,
                        commands: n,
                        shape,
                        dst,
                        reads,
                    }
                }
                KIND_SQRT => RomOp::Sqrt {
                    pivot: n,
                    shape,
                    dst,
                    x: term(&mut t)?[0].0,
                },
                KIND_RECIP => RomOp::Recip {
                    slot: n,
                    dst,
                    x: term(&mut t)?[0].0,
                },
                _ => {
                    let (num, inv) = term(&mut t)?[0];
                    RomOp::Scale {
                        slot: n,
                        shape,
                        dst,
                        num,
                        inv,
                    }
                }
            });
            p = e.op_succ(p);
        }
        Ok(out)
    }

    /// What the encoder made of `cmd`'s microcode (for checking [`UcodeImage::decode`]).
    pub fn expected(
        &self,
        formats: &[QFormat; Buf::COUNT],
        cmd: Command,
    ) -> Result<Vec<RomOp>, HwError> {
        let map = MemMap::new();
        let mut enc = Encoder {
            formats,
            word_bits: self.word_bits,
            acc_bits: self.acc_bits,
            lanes: self.lanes,
            map: map.clone(),
            shapes: Shapes::default(),
        };
        for &w in &self.shapes {
            enc.shapes.intern(w)?;
        }
        let mut recip_x = [None; N_MEAS];
        let n = enc.shapes.words.len();
        let ops = cmd
            .compile(&map)
            .ops
            .iter()
            .map(|op| enc.rom_op(op, &mut recip_x))
            .collect::<Result<Vec<_>, _>>()?;
        if enc.shapes.words.len() != n {
            return Err(HwError::Encode("a shape missing from the table".into()));
        }
        Ok(ops)
    }

    /// The shape-table entry of a dot: `(product_shift, addend_shift, rshift)`.
    pub fn dot_shifts(&self, shape: u32) -> (u32, u32, u32) {
        let w = self.shapes[shape as usize];
        (field(w, 0, 6), field(w, 6, 6), field(w, 12, 7))
    }

    /// The lane shifts `(product_shift, rshift)` of a scale by a pivot of bit length `b`.
    pub fn scale_shifts(&self, shape: u32, b: u32) -> (u32, u32) {
        let s = sext(self.shapes[shape as usize], 10) + b as i32;
        if s < 0 {
            ((-s) as u32, 0)
        } else {
            (0, s as u32)
        }
    }

    /// The square-root unit's `e` of a sqrt op.
    pub fn sqrt_e(&self, shape: u32) -> i32 {
        sext(self.shapes[shape as usize], 10)
    }

    /// Memory image files: `(ops hex, terms hex)`, one word per line (`$readmemh`).
    pub fn hex_files(&self) -> (String, String) {
        fn hex<T: std::fmt::LowerHex>(v: &[T], digits: usize) -> String {
            v.iter().map(|w| format!("{w:0digits$x}\n")).collect()
        }
        (
            hex(&self.ops, OP_BITS.div_ceil(4)),
            hex(&self.terms, self.term_bits().div_ceil(4)),
        )
    }

    /// The lane commands of `cmd` (one per term word of a dot, chunks of L terms, plus one
    /// per `Clear` and `Load` of `dst`; one per scale).
    pub fn lane_commands(&self, cmd: Command) -> Result<u64, HwError> {
        Ok(self.decode(cmd)?.iter().map(RomOp::lane_commands).sum())
    }
}

/// Why the ROM executor stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExecError {
    NotPositiveDefinite {
        pivot: u32,
    },
    BadAddress(u32),
    /// The ROM does not decode.
    BadRom,
}

/// The ROM executed with the lane's integer semantics: what the sequencer computes, op by op
/// (no timing). Saturation and overflow counts as the RTL counts them.
#[derive(Debug, Clone)]
pub struct RomExecutor {
    pub mem: Vec<i64>,
    pub tmp: i64,
    /// Bit length of each slot's pivot (the exponent file).
    pub exp: [u32; EXP_SLOTS],
    pub saturations: u64,
    pub acc_overflows: u64,
}

impl RomExecutor {
    pub fn new(words: usize) -> RomExecutor {
        RomExecutor {
            mem: vec![0; words],
            tmp: 0,
            exp: [0; EXP_SLOTS],
            saturations: 0,
            acc_overflows: 0,
        }
    }

    fn read(&self, a: u32) -> Result<i64, ExecError> {
        if a == TMP_FIELD {
            return Ok(self.tmp);
        }
        self.mem
            .get(a as usize)
            .copied()
            .ok_or(ExecError::BadAddress(a))
    }

    fn write(&mut self, a: u32, v: i64) -> Result<(), ExecError> {
        if a == TMP_FIELD {
            self.tmp = v;
            return Ok(());
        }
        *self
            .mem
            .get_mut(a as usize)
            .ok_or(ExecError::BadAddress(a))? = v;
        Ok(())
    }

    /// The exact sum of the pairs' products.
    fn products(&self, pairs: &[(u32, u32)]) -> Result<i128, ExecError> {
        pairs.iter().try_fold(0i128, |s, &(a, b)| {
            Ok(s + qformat::mul_exact(self.read(a)?, self.read(b)?))
        })
    }

    /// Runs `cmd` to completion or to its first failing pivot.
    pub fn run(&mut self, image: &UcodeImage, cmd: Command) -> Result<(), ExecError> {
        let w = image.word_bits;
        let word = QFormat {
            word_bits: w,
            frac_bits: 0,
        };
        let a_bits = image.acc_bits;
        let ops = image.decode(cmd).map_err(|_| ExecError::BadRom)?;
        for op in &ops {
            match op {
                RomOp::Dot {
                    first,
                    subtract,
                    shape,
                    dst,
                    reads,
                    ..
                } => {
                    // One accumulator operation per lane command: the exact sum of its
                    // pairs' products.
                    let (psh, ash, rsh) = image.dot_shifts(*shape);
                    let mut acc = qformat::Accumulator::new(a_bits, 0);
                    let mut it = reads.iter();
                    match first {
                        First::Clear => acc.clear(),
                        First::Load | First::LoadDst => {
                            let &[(a, _)] = it.next().ok_or(ExecError::BadRom)?.as_slice() else {
                                return Err(ExecError::BadRom);
                            };
                            acc.load((self.read(a)? as i128) << ash);
                        }
                        First::Mul => {
                            acc.load(self.products(it.next().ok_or(ExecError::BadRom)?)? << psh);
                        }
                    }
                    for pairs in it {
                        let p = self.products(pairs)? << psh;
                        acc.add(if *subtract { -p } else { p });
                    }
                    self.write_back(&acc, rsh, word, image.rounding, *dst)?;
                }
                RomOp::Scale {
                    slot,
                    shape,
                    dst,
                    num,
                    inv,
                } => {
                    let (psh, rsh) = image.scale_shifts(*shape, self.exp[*slot as usize]);
                    let mut acc = qformat::Accumulator::new(a_bits, 0);
                    acc.load(qformat::mul_exact(self.read(*num)?, self.read(*inv)?) << psh);
                    self.write_back(&acc, rsh, word, image.rounding, *dst)?;
                }
                RomOp::Sqrt {
                    pivot,
                    shape,
                    dst,
                    x,
                } => {
                    let e = image.sqrt_e(*shape);
                    let xv = self.read(*x)?;
                    // e = 2 F_out - F_x with F_out = 0.
                    let x_fmt = QFormat {
                        word_bits: w,
                        frac_bits: -e,
                    };
                    let out = QFormat {
                        word_bits: w,
                        frac_bits: 0,
                    };
                    match qformat::sqrt_nonrestoring(xv, x_fmt, out) {
                        Ok(r) if r > 0 && xv > 0 => self.write(*dst, r)?,
                        Err(qformat::FormatError::Overflow) => {
                            self.saturations += 1;
                            self.write(*dst, out.max_raw())?;
                        }
                        _ => return Err(ExecError::NotPositiveDefinite { pivot: *pivot }),
                    }
                }
                RomOp::Recip { slot, dst, x } => {
                    let xv = self.read(*x)?;
                    if xv <= 0 {
                        return Err(ExecError::NotPositiveDefinite { pivot: *slot });
                    }
                    let b = 64 - xv.leading_zeros();
                    // e = F_x + F_out = 2W - 3 - lzc = W - 3 + b, with F_x = 0.
                    let e = w as i32 - 3 + b as i32;
                    let q = qformat::recip_restoring(
                        xv,
                        word,
                        QFormat {
                            word_bits: w,
                            frac_bits: e,
                        },
                    )
                    .map_err(|_| ExecError::NotPositiveDefinite { pivot: *slot })?;
                    self.exp[*slot as usize] = b;
                    self.write(*dst, q)?;
                }
            }
        }
        Ok(())
    }

    /// The lane's write-back: one requantize of the accumulator (saturating), the flags, the
    /// word.
    fn write_back(
        &mut self,
        acc: &qformat::Accumulator,
        rshift: u32,
        word: QFormat,
        rounding: Rounding,
        dst: u32,
    ) -> Result<(), ExecError> {
        let (y, sat) =
            qformat::requantize(acc.value(), rshift as i32, word, rounding, Overflow::Saturate);
        self.flags(sat, acc.overflowed());
        self.write(dst, y)
    }

    fn flags(&mut self, sat: bool, acc_ovf: bool) {
        if acc_ovf {
            self.acc_overflows += 1;
        } else if sat {
            self.saturations += 1;
        }
    }
}

/// The clock count of a command and where it goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CycleCount {
    /// Busy clocks: what `CYCLES` reads.
    pub cycles: u64,
    /// Lane commands issued (a dot's term words, chunks of L terms, + addend loads + clears;
    /// scales).
    pub lane_commands: u64,
    /// Clocks a command waited for a write-back.
    pub stalls: u64,
    /// Clocks of the square roots and reciprocals (W + 3 each: operand, start, W, write).
    pub serial: u64,
    /// Multiply-accumulates (terms and scales): the work bound, `macs / L` clocks.
    pub macs: u64,
}

/// The RTL's clock count for `cmd` (see the module doc), stopping after the sqrt of pivot
/// `stop_at` if given (a failing Cholesky).
pub fn cycle_model(
    image: &UcodeImage,
    cmd: Command,
    stop_at: Option<u32>,
) -> Result<CycleCount, HwError> {
    cycle_trace(image, cmd, stop_at).map(|(total, _)| total)
}

/// [`cycle_model`] op by op: the total and, for each op executed (in ROM order), its share:
/// the clocks from the end of the previous op's issue (the start strobe's clock for the
/// first) to the end of its own, the last op also taking the final drain, so the shares'
/// `cycles` add up to the total; likewise its lane commands, stalls, serial clocks and MACs.
pub fn cycle_trace(
    image: &UcodeImage,
    cmd: Command,
    stop_at: Option<u32>,
) -> Result<(CycleCount, Vec<CycleCount>), HwError> {
    trace_ops(image, &image.decode(cmd)?, stop_at)
}

/// The clock count of a step (`CTRL.START_STEP`): the prediction's ops and then the update's,
/// one stream (the core goes from the prediction's last op to the update's first with no
/// bubble), stopping after the sqrt of pivot `stop_at` if given.
pub fn step_cycle_model(
    image: &UcodeImage,
    rows: usize,
    form: UpdateForm,
    stop_at: Option<u32>,
) -> Result<CycleCount, HwError> {
    let mut ops = image.decode(Command::Predict)?;
    ops.extend(image.decode(Command::Update { rows, form })?);
    trace_ops(image, &ops, stop_at).map(|(total, _)| total)
}

/// The ops the sequencer runs for `cmd` (an update chained after the prediction with
/// `with_predict`: a step, `CTRL.START_STEP`), and the number of them before the innovation
/// gate's pause (an update's; `None` for the prediction alone).
pub fn run_ops(image: &UcodeImage, cmd: Command, with_predict: bool) -> Result<(Vec<RomOp>, Option<usize>), HwError> {
    let mut ops = if with_predict && cmd != Command::Predict { image.decode(Command::Predict)? } else { Vec::new() };
    let base = ops.len();
    ops.extend(image.decode(cmd)?);
    Ok((ops, image.commands[cmd.index()].pause_index().map(|k| base + k as usize)))
}

/// The clock counts of the segments of a run (see the module doc, "The innovation gate"):
/// with `gate` (CTRL.GATE_EN) an update runs as two segments, start to pause and resume to done,
/// each with its own CYCLES (the first drains its write-backs before the pause, the second
/// starts on an empty pipeline); without, one segment, [`cycle_model`] or [`step_cycle_model`].
/// A failing pivot `stop_at` stops the last segment.
pub fn segments_cycle_model(
    image: &UcodeImage,
    cmd: Command,
    with_predict: bool,
    gate: bool,
    stop_at: Option<u32>,
) -> Result<Vec<CycleCount>, HwError> {
    let (ops, pause) = run_ops(image, cmd, with_predict)?;
    Ok(match pause.filter(|_| gate) {
        Some(k) => vec![trace_ops(image, &ops[..k], None)?.0, trace_ops(image, &ops[k..], stop_at)?.0],
        None => vec![trace_ops(image, &ops, stop_at)?.0],
    })
}

fn trace_ops(
    image: &UcodeImage,
    ops: &[RomOp],
    stop_at: Option<u32>,
) -> Result<(CycleCount, Vec<CycleCount>), HwError> {
    let w = image.word_bits as u64;
    let mut c = CycleCount::default();
    let mut per_op: Vec<CycleCount> = Vec::with_capacity(ops.len());
    let mut before = (0u64, c);
    // The cycle the next command may issue in; the last write-back cycle of each word.
    let mut cur: u64 = 1;
    let mut written: BTreeMap<u32, u64> = BTreeMap::new();
    let mut last_wb: u64 = 0;
    let ready = |written: &BTreeMap<u32, u64>, a: u32| -> u64 {
        match written.get(&a) {
            // TMP is read from its register one clock after the issue.
            Some(&wb) if a == TMP_FIELD => wb,
            Some(&wb) => wb + 1,
            None => 0,
        }
    };
    for op in ops {
        let stop = match op {
            RomOp::Dot {
                first,
                commands,
                dst,
                reads,
                ..
            } => {
                c.macs += op.macs();
                let mut reads = reads.iter();
                let bad = || HwError::Encode("a dot with fewer reads than commands".into());
                for k in 0..*commands {
                    // Ready when every word of all its pairs is (an addend load: the addend).
                    let needs = match (k, first) {
                        (0, First::Clear) => 0,
                        (0, First::Load | First::LoadDst) => {
                            ready(&written, reads.next().and_then(|p| p.first()).ok_or_else(bad)?.0)
                        }
                        _ => reads
                            .next()
                            .ok_or_else(bad)?
                            .iter()
                            .map(|&(a, b)| ready(&written, a).max(ready(&written, b)))
                            .max()
                            .unwrap_or(0),
                    };
                    let issue = cur.max(needs);
                    c.stalls += issue - cur;
                    c.lane_commands += 1;
                    cur = issue + 1;
                    if k + 1 == *commands {
                        last_wb = issue + ISSUE_TO_WRITE;
                        written.insert(*dst, last_wb);
                    }
                }
                false
            }
            RomOp::Scale { dst, num, inv, .. } => {
                let issue = cur
                    .max(ready(&written, *num))
                    .max(ready(&written, *inv));
                c.stalls += issue - cur;
                c.lane_commands += 1;
                c.macs += 1;
                cur = issue + 1;
                last_wb = issue + ISSUE_TO_WRITE;
                written.insert(*dst, last_wb);
                false
            }
            RomOp::Sqrt { x, dst, .. } | RomOp::Recip { x, dst, .. } => {
                let issue = cur.max(ready(&written, *x));
                c.stalls += issue - cur;
                c.serial += w + 3;
                let wb = issue + 2 + w;
                written.insert(*dst, wb);
                last_wb = last_wb.max(wb);
                cur = wb + 1;
                matches!((op, stop_at), (RomOp::Sqrt { pivot, .. }, Some(p)) if *pivot == p)
            }
        };
        per_op.push(CycleCount {
            cycles: cur - before.0,
            lane_commands: c.lane_commands - before.1.lane_commands,
            stalls: c.stalls - before.1.stalls,
            serial: c.serial - before.1.serial,
            macs: c.macs - before.1.macs,
        });
        before = (cur, c);
        if stop {
            break;
        }
    }
    // Drain: the cycle after the last write-back (or after the last issue) ends the command.
    c.cycles = cur.max(last_wb + 1);
    if let Some(last) = per_op.last_mut() {
        last.cycles += c.cycles - cur;
    }
    Ok((c, per_op))
}

#[cfg(test)]
mod tests {
    use std::sync::OnceLock;

    use qekf_core::program::N_STATE;
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};

    use super::*;

    #[test]
    fn block_ram_estimate_takes_the_best_aspect_ratio() {
        assert_eq!(dp16kd_blocks(0, 24), 0);
        assert_eq!(dp16kd_blocks(1024, 18), 1);
        assert_eq!(dp16kd_blocks(512, 36), 1);
        assert_eq!(dp16kd_blocks(1025, 18), 2);
        // 29,884 x 24: 15 deep x 3 wide at 2048 x 9 beats 30 x 2 at 1024 x 18.
        assert_eq!(dp16kd_blocks(29_884, 24), 45);
        assert_eq!(dp16kd_blocks(5_289, 26), 9);
    }
    use crate::qmodel::plan::DEFAULT_MARGIN_BITS;
    use crate::qmodel::{Ranges, ScalingPlan};

    fn ranges() -> &'static Ranges {
        static R: OnceLock<Ranges> = OnceLock::new();
        R.get_or_init(|| {
            let setup = crate::setup::Setup::vendored().unwrap();
            let trace = crate::trace::Trace::vendored().unwrap();
            Ranges::calibrate(&setup, &trace, true)
        })
    }

    /// The vendored-trace plan (what `qekf cycles` and `hdl/` use).
    fn plan(w: u32) -> ScalingPlan {
        ranges().plan(w, Rounding::Nearest, DEFAULT_MARGIN_BITS).unwrap()
    }

    const UPDATE_14: [Command; 2] = [Command::ALL[1], Command::ALL[2]];

    #[test]
    fn the_rom_decodes_to_the_encoded_microcode_at_every_lane_count() {
        for w in [16, 26, 32] {
            let plan = plan(w);
            for lanes in SUPPORTED_LANES {
                let img = UcodeImage::for_plan(&plan, lanes).unwrap();
                assert_eq!((img.lanes, img.term_bits()), (lanes, term_bits(lanes)));
                for c in Command::ALL {
                    let rom = img.decode(c).unwrap();
                    assert_eq!(rom, img.expected(&plan.formats, c).unwrap(), "W = {w}, L = {lanes}, {c:?}");
                    assert_eq!(rom.len(), c.compile(&MemMap::new()).ops.len());
                    for op in &rom {
                        if let RomOp::Dot { first, reads, .. } = op {
                            let load = matches!(first, First::Load | First::LoadDst);
                            for (k, pairs) in reads.iter().enumerate() {
                                let n = if load && k == 0 { 1 } else { lanes as usize };
                                assert!(!pairs.is_empty() && pairs.len() <= n, "{op:?}");
                            }
                        }
                    }
                }
                assert!(img.terms.iter().all(|t| t.bits() <= img.term_bits() as u64));
                let (_, hex) = img.hex_files();
                assert!(hex.lines().all(|l| l.len() == img.term_bits().div_ceil(4)));
            }
        }
    }

    #[test]
    fn lane_commands_are_the_first_commands_the_chunks_of_l_terms_and_the_scales() {
        let plan = plan(26);
        let map = MemMap::new();
        for lanes in SUPPORTED_LANES {
            let img = UcodeImage::for_plan(&plan, lanes).unwrap();
            for c in Command::ALL {
                let want: u64 = c
                    .compile(&map)
                    .ops
                    .iter()
                    .map(|op| match op {
                        Op::Dot { addend, terms, subtract, .. } => {
                            let first = addend.is_some() || terms.is_empty() || *subtract;
                            first as u64 + terms.len().div_ceil(lanes as usize) as u64
                        }
                        Op::Scale { .. } => 1,
                        Op::Sqrt { .. } | Op::Recip { .. } => 0,
                    })
                    .sum();
                assert_eq!(img.lane_commands(c).unwrap(), want, "L = {lanes}, {c:?}");
                assert_eq!(cycle_model(&img, c, None).unwrap().lane_commands, want);
            }
        }
    }

    /// Random words; for an update a positive-definite P and S, so that it runs to the end.
    fn random_memory(rng: &mut StdRng, plan: &ScalingPlan, for_update: bool) -> Vec<i64> {
        let map = MemMap::new();
        let w = plan.word_bits;
        let mut mem: Vec<i64> = (0..map.words).map(|_| rng.gen_range(-(1i64 << (w - 6))..(1 << (w - 6)))).collect();
        if for_update {
            let put = |mem: &mut Vec<i64>, b: Buf, a: u16, v: f64| {
                mem[a as usize] = plan.formats[b as usize].from_f64(v, Rounding::Nearest).unwrap().0;
            };
            for i in 0..N_STATE {
                for j in 0..=i {
                    let v = if i == j { rng.gen_range(0.2..1.0) } else { rng.gen_range(-0.01..0.01) };
                    put(&mut mem, Buf::P, map.p(i, j), v);
                }
            }
            for r in 0..N_MEAS {
                for j in 0..N_STATE {
                    if let Some(a) = map.h(r, j) {
                        put(&mut mem, Buf::H, a, rng.gen_range(-0.5..0.5));
                    }
                }
                put(&mut mem, Buf::R, map.vec(Buf::R, r), rng.gen_range(0.5..1.5));
                put(&mut mem, Buf::Nu, map.vec(Buf::Nu, r), rng.gen_range(-1.0..1.0));
            }
        }
        mem
    }

    #[test]
    fn the_executor_at_l_lanes_equals_the_one_lane_executor_word_for_word() {
        let mut rng = StdRng::seed_from_u64(24);
        for w in [16, 26] {
            let plan = plan(w);
            let one = UcodeImage::for_plan(&plan, 1).unwrap();
            let more: Vec<UcodeImage> = [2, 4].map(|l| UcodeImage::for_plan(&plan, l).unwrap()).into();
            for round in 0..2 {
                for c in Command::ALL {
                    // Round 1 is noise throughout (an update fails at some pivot).
                    let mem = random_memory(&mut rng, &plan, c != Command::Predict && round == 0);
                    let mut ex1 = RomExecutor::new(mem.len());
                    ex1.mem = mem.clone();
                    let r1 = ex1.run(&one, c);
                    if round == 0 && w == 26 {
                        assert_eq!(r1, Ok(()), "{c:?}");
                    }
                    for img in &more {
                        let mut ex = RomExecutor::new(mem.len());
                        ex.mem = mem.clone();
                        let r = ex.run(img, c);
                        let what = format!("W = {w}, L = {}, {c:?}, round {round}", img.lanes);
                        assert_eq!(r, r1, "{what}");
                        assert!(ex.mem == ex1.mem && ex.tmp == ex1.tmp && ex.exp == ex1.exp, "{what}: memories differ");
                        assert_eq!((ex.saturations, ex.acc_overflows), (ex1.saturations, ex1.acc_overflows), "{what}");
                    }
                }
            }
        }
    }

    /// The one-lane figures the README and hdl/README quote (W = 26, the vendored-trace plan).
    #[test]
    fn one_lane_cycle_figures_are_unchanged() {
        let img = UcodeImage::for_plan(&plan(26), 1).unwrap();
        let cycles: Vec<u64> = Command::ALL.iter().map(|&c| cycle_model(&img, c, None).unwrap().cycles).collect();
        assert_eq!(cycles, [2_505, 13_511, 16_301, 5_215, 5_829]);
        let u = cycle_model(&img, UPDATE_14[0], None).unwrap();
        assert_eq!((u.macs, u.lane_commands - u.macs, u.stalls, u.serial), (11_748, 808, 137, 812));
        let step = step_cycle_model(&img, N_MEAS, UpdateForm::Symmetric, None).unwrap();
        assert_eq!((step.cycles, step.macs), (16_010, 14_222));
        assert_eq!(step_cycle_model(&img, N_MEAS, UpdateForm::Published, None).unwrap().cycles, 18_800);
    }

    #[test]
    fn more_lanes_take_fewer_cycles_but_no_fewer_than_macs_over_l() {
        let plan = plan(26);
        let one = UcodeImage::for_plan(&plan, 1).unwrap();
        for lanes in [2, 4, 8] {
            let img = UcodeImage::for_plan(&plan, lanes).unwrap();
            let l = lanes as u64;
            for c in Command::ALL {
                let (c1, cl) = (cycle_model(&one, c, None).unwrap(), cycle_model(&img, c, None).unwrap());
                println!("L = {lanes}, {c:?}: {cl:?} (L = 1: {} cycles)", c1.cycles);
                assert_eq!(cl.macs, c1.macs, "{c:?}: the products do not change");
                assert_eq!(cl.serial, c1.serial);
                assert!(cl.cycles < c1.cycles, "L = {lanes}, {c:?}: {cl:?} vs {c1:?}");
                assert!(cl.cycles >= cl.macs.div_ceil(l), "L = {lanes}, {c:?}: {cl:?}");
                // The same sum as at one lane: issue slots, stalls, serial units, the drain.
                assert_eq!(cl.cycles, cl.lane_commands + cl.stalls + cl.serial + 1 + ISSUE_TO_WRITE, "{c:?}");
                // A failing Cholesky stops after its sqrt at every L.
                if c != Command::Predict {
                    assert!(cycle_model(&img, c, Some(3)).unwrap().cycles < cl.cycles);
                }
            }
            for form in [UpdateForm::Symmetric, UpdateForm::Published] {
                let (s1, sl) = (
                    step_cycle_model(&one, N_MEAS, form, None).unwrap(),
                    step_cycle_model(&img, N_MEAS, form, None).unwrap(),
                );
                println!("L = {lanes}, step {form:?}: {sl:?}");
                assert!(sl.cycles < s1.cycles && sl.cycles >= sl.macs.div_ceil(l));
            }
        }
    }

    #[test]
    fn an_unsupported_lane_count_is_an_error_naming_the_supported_ones() {
        let plan = plan(26);
        for lanes in [0, 3, 16] {
            let e = UcodeImage::for_plan(&plan, lanes).unwrap_err();
            assert!(matches!(e, HwError::Lanes { lanes: l, .. } if l == lanes), "{e:?}");
            let e = e.to_string();
            assert!(e.contains(&format!("{lanes} MAC lanes not supported")) && e.contains("[1, 2, 4, 8]"), "{e}");
        }
    }

    #[test]
    fn term_word_layout() {
        let big = |v: u128| BigUint::from(v);
        // One lane: a [11:0], b [23:12], no zero flag.
        assert_eq!(term_word(&[(0x123, 0x456)], 1), big(0x456123));
        assert_eq!(term_pairs(&big(0x456123), 1).unwrap(), [(0x123, 0x456)]);
        // L pairs of 25 bits, z at 25j + 24; the padding is (0, 0, z = 1).
        let z = 1u128 << 24;
        assert_eq!(term_word(&[(1, 2)], 2), big(1 | 2 << 12 | z << 25));
        let w = term_word(&[(1, 2), (3, 4), (5, TMP_FIELD)], 4);
        assert_eq!(w, big(1 | 2 << 12 | (3 | 4 << 12) << 25 | (5 | (TMP_FIELD as u128) << 12) << 50 | z << 75));
        assert_eq!(term_pairs(&w, 4).unwrap(), [(1, 2), (3, 4), (5, TMP_FIELD)]);
        // Eight lanes: 200 bits, pair 7 at [199:175].
        let w8 = term_word(&[(1, 2), (3, 4), (5, 6), (7, 8), (9, 10), (11, 12), (13, 14), (15, 16)], 8);
        assert_eq!(w8.bits(), 175 + 12 + 5, "b = 16 of pair 7 is the top bit");
        assert_eq!(word_pair(&w8, 7, 8), (15, 16, false));
        assert_eq!(term_pairs(&w8, 8).unwrap().len(), 8);
        let w8z = term_word(&[(1, 2)], 8);
        assert_eq!((w8z.bits(), word_pair(&w8z, 7, 8)), (200, (0, 0, true)));
        assert_eq!(term_bits(1), 24);
        assert_eq!(term_bits(2), 50);
        assert_eq!(term_bits(4), 100);
        assert_eq!(term_bits(8), 200);
        // Pair 0 is never a zero pair; a zero pair names no address; nothing above the word.
        assert!(term_pairs(&big(z), 2).is_err());
        assert!(term_pairs(&big(1 | (z | 7) << 25), 2).is_err());
        assert!(term_pairs(&big(1 << 50), 2).is_err());
        assert!(term_pairs(&big(1 << 24), 1).is_err());
        // No op may write word 0, which every zero pair names.
        assert!(dst_addr(0).is_err() && dst_addr(1) == Ok(1) && dst_addr(TMP) == Ok(TMP_FIELD));
    }
}
