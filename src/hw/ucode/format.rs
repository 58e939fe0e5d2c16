//! The ROM format (the module doc of [`crate::hw::ucode`], "Format"): the widths and the
//! bit layout of the op headers, the term words and the command tables; the header codes; the
//! commands and their entries; the op as the sequencer sees it ([`RomOp`]) and its words;
//! the address fields; the shape table's fields.

use num_bigint::BigUint;

use qekf_core::program::{UpdateForm, N_MEAS};

use super::encode::UcodeImage;
use crate::hw::HwError;
use crate::qmodel::microcode::{self, MemMap, Microcode, TMP};

/// Bits of a matrix-memory word address in the ROMs.
pub const MEM_ADDR_BITS: usize = 12;
/// The address field value that names the TMP register.
pub const TMP_FIELD: u32 = (1 << MEM_ADDR_BITS) - 1;
/// The `b` field of a **folded addend's pair** `(addend, FOLD_FIELD)` (issue #14 part 3): the
/// lane reads `b` as the constant `+/-2^d` of the dot's shape ([`UcodeImage::fold_const`]), not
/// from memory. No op writes it (the memory has 2,509 words), so it never stalls.
pub const FOLD_FIELD: u32 = TMP_FIELD - 1;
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
        Err(HwError::Lanes { lanes, supported: crate::hw::WordSet::OneOf(&SUPPORTED_LANES) })
    }
}

/// A term word (up to [`term_bits`]`(8)` = 200 bits).
pub type TermWord = BigUint;

/// The term word of `pairs` (1..=L real pairs; the rest of the word zero pairs).
pub(super) fn term_word(pairs: &[(u32, u32)], lanes: u32) -> TermWord {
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
pub(super) fn term_pairs(w: &TermWord, lanes: u32) -> Result<Vec<(u32, u32)>, HwError> {
    if w.bits() > term_bits(lanes) as u64 {
        return Err(HwError::Encode(format!("term word {w:#x} wider than {} bits", term_bits(lanes))));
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
        Command::Update { rows: N_MEAS, form: UpdateForm::Symmetric },
        Command::Update { rows: N_MEAS, form: UpdateForm::Published },
        Command::Update { rows: 6, form: UpdateForm::Symmetric },
        Command::Update { rows: 6, form: UpdateForm::Published },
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
        self.op_start as u64 | (self.op_count as u64) << b | (self.op_jump_at as u64) << (2 * b) | (self.op_jump_to as u64) << (3 * b)
    }

    /// Ops before the innovation gate's pause, if the command has one.
    pub fn pause_index(&self) -> Option<u32> {
        (self.pause_left != 0).then(|| self.op_count + 1 - self.pause_left)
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
    /// pairs (1..=L; a `Load`'s and a `LoadDst`'s: `(addend, 0)` alone; a folded addend is the
    /// pair `(addend, FOLD_FIELD)`, last in the last chunk, [`folds`]).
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

    pub(super) fn header(&self) -> u32 {
        let (kind, n, first, sub, shape, dst) = match self {
            RomOp::Dot { first, subtract, commands, shape, dst, .. } => {
                let f = match first {
                    First::Mul => FIRST_MUL,
                    First::Load => FIRST_LOAD,
                    First::Clear => FIRST_CLEAR,
                    First::LoadDst => FIRST_LOAD_DST,
                };
                (KIND_DOT, *commands, f, *subtract as u32, *shape, *dst)
            }
            RomOp::Sqrt { pivot, shape, dst, .. } => (KIND_SQRT, *pivot, 0, 0, *shape, *dst),
            RomOp::Recip { slot, dst, .. } => (KIND_RECIP, *slot, 0, 0, 0, *dst),
            RomOp::Scale { slot, shape, dst, .. } => (KIND_SCALE, *slot, 0, 0, *shape, *dst),
        };
        kind | n << 2 | first << 6 | sub << 8 | shape << 9 | dst << 14
    }

    /// Products of the op (a dot's terms; 1 for a scale).
    pub fn macs(&self) -> u64 {
        match self {
            RomOp::Dot { first, reads, .. } => reads
                .iter()
                .skip(matches!(first, First::Load | First::LoadDst) as usize)
                .map(|p| p.iter().filter(|&&(_, b)| b != FOLD_FIELD).count() as u64)
                .sum(),
            RomOp::Scale { .. } => 1,
            _ => 0,
        }
    }

    pub(super) fn term_words(&self, lanes: u32) -> Vec<TermWord> {
        match self {
            RomOp::Dot { first, reads, .. } => reads.iter().skip((*first == First::LoadDst) as usize).map(|p| term_word(p, lanes)).collect(),
            RomOp::Sqrt { x, .. } | RomOp::Recip { x, .. } => vec![term_word(&[(*x, 0)], lanes)],
            RomOp::Scale { num, inv, .. } => vec![term_word(&[(*num, *inv)], lanes)],
        }
    }
}

/// Header fields.
pub(super) fn field(word: u32, lsb: u32, bits: u32) -> u32 {
    (word >> lsb) & ((1 << bits) - 1)
}

/// Sign-extends the low `bits` bits.
pub(super) fn sext(v: u32, bits: u32) -> i32 {
    ((v << (32 - bits)) as i32) >> (32 - bits)
}

pub(super) fn addr(a: microcode::Addr) -> Result<u32, HwError> {
    if a == TMP {
        Ok(TMP_FIELD)
    } else if (a as u32) < FOLD_FIELD {
        Ok(a as u32)
    } else {
        Err(HwError::Encode(format!("address {a} does not fit the {MEM_ADDR_BITS}-bit ROM fields")))
    }
}

/// A destination address: never word 0, which the zero pairs of a term word name (the RTL's
/// scoreboard compares every pair's addresses; word 0 is A~'s first, host input).
pub(super) fn dst_addr(a: microcode::Addr) -> Result<u32, HwError> {
    match addr(a)? {
        0 => Err(HwError::Encode("an op writes word 0, which the zero pairs of the term words read".into())),
        d => Ok(d),
    }
}

// The shape table's fields.
impl UcodeImage {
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

    /// The constant `b` of a folded addend's pair ([`FOLD_FIELD`]) in a dot of shape `shape`:
    /// `+/-2^d`, d = addend_shift - product_shift, so that `(addend * b) << product_shift` is
    /// `+/-(addend << addend_shift)` exactly; negative in a subtracted dot (its commands
    /// subtract their products' sum, so the addend is still added). `None` where the addend
    /// cannot fold: d < 0, or +/-2^d past the W-bit signed operand (d > W - 2, but for
    /// d = W - 1 in a subtracted dot: -2^(W-1) is the operand's minimum; the Cholesky's
    /// numerators `S - sum L L` are such dots at W = 26); then the dot keeps its `Load`
    /// command. The product `addend * b` is at most 2^(2W - 2) in magnitude,
    /// within the lane's 2W-bit pair product.
    pub fn fold_const(&self, shape: u32, subtract: bool) -> Option<i64> {
        fold_const(self.word_bits, self.dot_shifts(shape), subtract)
    }

    /// The bit mask of the shapes whose addend can fold ([`UcodeImage::fold_const`]), bit
    /// `shape << 1 | sub` (a plain and a subtracted dot of one shape may differ).
    pub fn fold_shapes(&self) -> u64 {
        (0..self.shapes.len() as u32)
            .flat_map(|s| [(s, false), (s, true)])
            .filter(|&(s, sub)| self.fold_const(s, sub).is_some())
            .fold(0, |m, (s, sub)| m | 1 << fold_bit(s, sub))
    }

    /// The square-root unit's `e` of a sqrt op.
    pub fn sqrt_e(&self, shape: u32) -> i32 {
        sext(self.shapes[shape as usize], 10)
    }
}

/// [`UcodeImage::fold_const`] for W-bit words and the shifts `(product_shift, addend_shift, _)`.
pub fn fold_const(word_bits: u32, (psh, ash, _): (u32, u32, u32), subtract: bool) -> Option<i64> {
    let d = ash.checked_sub(psh).filter(|&d| d + 2 <= word_bits || (subtract && d + 1 == word_bits))?;
    Some(if subtract { -(1i64 << d) } else { 1i64 << d })
}

/// A shape's bit in [`UcodeImage::fold_shapes`]'s mask: `shape << 1 | sub`.
pub fn fold_bit(shape: u32, subtract: bool) -> u32 {
    shape << 1 | subtract as u32
}

/// Does a dot fold its addend at `lanes` lanes (issue #14 part 3)? When it has an addend
/// (`Load`, `LoadDst`) whose shape allows it (`shape_folds`: [`fold_const`] is `Some`), terms, and
/// a free pair in its last chunk of L terms (`terms % L != 0`, so never at L = 1): then the
/// addend rides in that free pair, `(addend, FOLD_FIELD)` right after the last term, and the
/// dot takes `ceil(terms / L)` lane commands instead of `1 + ceil(terms / L)`.
pub fn folds(first: First, shape_folds: bool, terms: u32, lanes: u32) -> bool {
    matches!(first, First::Load | First::LoadDst) && shape_folds && lanes > 1 && terms % lanes != 0
}

#[cfg(test)]
mod tests {
    use super::*;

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
