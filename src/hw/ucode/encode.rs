//! The encoder: [`UcodeImage`], the ROM contents for one scaling plan, built from the
//! microcode of every command ([`UcodeImage::new`]): each op as a header and its term words,
//! the shifts of the plan folded into the shape table, the published update sharing the
//! symmetric one's prefix by a jump; and the ROM files.

use std::collections::BTreeMap;

use qekf_core::datapath::DotShape;
use qekf_core::program::{Buf, N_MEAS};
use qekf_core::qformat::{QFormat, Rounding};

use super::format::{
    addr, check_lanes, dst_addr, fold_const, folds, term_bits, Command, CommandEntry, First, RomOp, TermWord, EXP_SLOTS, FOLD_FIELD,
    MAX_DOT_COMMANDS, MEM_ADDR_BITS, N_COMMANDS, OP_BITS, OP_PTR_BITS, SHAPE_INDEX_BITS, TERM_PTR_BITS, TMP_FIELD,
};
use crate::hw::mac::{LaneShifts, MAX_RSHIFT, MAX_SHIFT};
use crate::hw::HwError;
use crate::qmodel::microcode::{self, MemMap, Op, TMP};

/// The ROM contents for one scaling plan.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UcodeImage {
    pub word_bits: u32,
    pub acc_bits: u32,
    pub rounding: Rounding,
    /// MAC lanes (one of [`SUPPORTED_LANES`](super::SUPPORTED_LANES)): the pairs of a term word.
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
            return Err(HwError::Encode(format!("more than {} distinct shapes", 1 << SHAPE_INDEX_BITS)));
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
        let s = (a as u32).checked_sub(base).filter(|&s| (s as usize) < N_MEAS);
        s.ok_or_else(|| HwError::Encode(format!("word {a} is not an inverse slot")))
    }

    /// `recip_x[slot]`: the format of the x each slot's reciprocal was taken of, in this command.
    fn rom_op(&mut self, op: &Op, recip_x: &mut [Option<QFormat>; N_MEAS]) -> Result<RomOp, HwError> {
        Ok(match op {
            Op::Dot { out, dst, addend, a, b, terms, subtract } => {
                let shape = DotShape::new(self.fmt(*a), self.fmt(*b), addend.map(|(bf, _)| self.fmt(bf)), self.fmt(*out));
                let sh = LaneShifts::new(&shape)?;
                let word = sh.product_shift | sh.addend_shift << 6 | sh.rshift << 12;
                let mut first = match addend {
                    Some((_, ad)) if ad == dst => First::LoadDst,
                    Some(_) => First::Load,
                    None if terms.is_empty() || *subtract => First::Clear,
                    None => First::Mul,
                };
                // The addend alone, then the terms in chunks of L; or (issue #14 part 3) the
                // terms in chunks of L with the addend folded into the last chunk's first free
                // pair, `(addend, FOLD_FIELD)`, the first command a `Mul` (subtracted: the
                // negated `Mul`, header `first = Mul` with `sub`).
                let lanes = self.lanes as usize;
                let shape_folds = fold_const(self.word_bits, (sh.product_shift, sh.addend_shift, sh.rshift), *subtract).is_some();
                let fold = folds(first, shape_folds, terms.len() as u32, self.lanes);
                let mut reads = Vec::with_capacity(terms.len().div_ceil(lanes) + 1);
                if let (Some((_, ad)), false) = (addend, fold) {
                    reads.push(vec![(addr(*ad)?, 0)]);
                }
                let pairs = terms.iter().map(|&(x, y)| Ok((addr(x)?, addr(y)?))).collect::<Result<Vec<_>, HwError>>()?;
                reads.extend(pairs.chunks(lanes).map(<[_]>::to_vec));
                if let (Some((_, ad)), true) = (addend, fold) {
                    reads.last_mut().expect("a folding dot has terms").push((addr(*ad)?, FOLD_FIELD));
                    first = First::Mul;
                }
                let commands = reads.len() + (first == First::Clear) as usize;
                if commands > MAX_DOT_COMMANDS {
                    return Err(HwError::Encode(format!("a dot of {commands} lane commands (at most {MAX_DOT_COMMANDS})")));
                }
                RomOp::Dot { first, subtract: *subtract, commands: commands as u32, shape: self.shapes.intern(word)?, dst: dst_addr(*dst)?, reads }
            }
            Op::Sqrt { pivot, dst, x_buf, x } => {
                let e = crate::hw::sqrt::sqrt_shift(self.fmt(*x_buf), self.fmt(Buf::L));
                if !(-512..512).contains(&e) {
                    return Err(HwError::Encode(format!("square-root shift {e} outside the 10-bit port")));
                }
                if *pivot as usize >= EXP_SLOTS {
                    return Err(HwError::Encode(format!("pivot {pivot} does not fit 4 bits")));
                }
                let word = (e as u32) & 0x3FF;
                RomOp::Sqrt { pivot: *pivot as u32, shape: self.shapes.intern(word)?, dst: dst_addr(*dst)?, x: addr(*x)? }
            }
            Op::Recip { dst, x_buf, x } => {
                if *x == TMP {
                    return Err(HwError::Encode("a reciprocal of TMP (its leading zeros are counted on the memory's read port)".into()));
                }
                let slot = self.slot(*dst)?;
                recip_x[slot as usize] = Some(self.fmt(*x_buf));
                RomOp::Recip { slot, dst: dst_addr(*dst)?, x: addr(*x)? }
            }
            Op::Scale { out, dst, num_buf, num, inv } => {
                let slot = self.slot(*inv)?;
                let fx = recip_x[slot as usize].ok_or_else(|| HwError::Encode(format!("a scale by inverse slot {slot} before its reciprocal")))?;
                let w = self.word_bits as i32;
                let c = self.fmt(*num_buf).frac_bits - self.fmt(*out).frac_bits + w - 3 - fx.frac_bits;
                if !(-256..256).contains(&c) {
                    return Err(HwError::Encode(format!("scale constant {c} outside 9 bits")));
                }
                // Every pivot bit length b in 1..W gives a shift the lane carries exactly.
                let headroom = self.acc_bits as i32 - 2 * w;
                for b in 1..w {
                    let s = c + b;
                    if s > MAX_RSHIFT as i32 || -s > MAX_SHIFT as i32 || -s > headroom {
                        return Err(HwError::ShiftRange { product_shift: (-s).max(0) as u32, addend_shift: 0, rshift: s.max(0) as u32 });
                    }
                }
                let word = (c as u32) & 0x3FF;
                RomOp::Scale { slot, shape: self.shapes.intern(word)?, dst: dst_addr(*dst)?, num: addr(*num)?, inv: addr(*inv)? }
            }
        })
    }
}

impl UcodeImage {
    /// Encodes every command for W-bit words in `formats` (indexed by `Buf as usize`), an
    /// `acc_bits`-bit lane accumulator, `rounding` and `lanes` MAC lanes (one of
    /// [`SUPPORTED_LANES`](super::SUPPORTED_LANES)).
    pub fn new(formats: &[QFormat; Buf::COUNT], rounding: Rounding, acc_bits: u32, lanes: u32) -> Result<UcodeImage, HwError> {
        check_lanes(lanes)?;
        let word_bits = formats[0].word_bits;
        if formats.iter().any(|f| f.word_bits != word_bits) {
            return Err(HwError::Encode("the plan's buffers have different word lengths".into()));
        }
        crate::hw::mac::MacGeometry::new(word_bits, acc_bits)?;
        let map = MemMap::new();
        if map.words >= TMP_FIELD as usize {
            return Err(HwError::Encode(format!("{} memory words do not fit {MEM_ADDR_BITS}-bit addresses", map.words)));
        }
        let mut enc = Encoder { formats, word_bits, acc_bits, lanes, map: map.clone(), shapes: Shapes::default() };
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
            let rom: Vec<RomOp> = code.ops.iter().map(|op| enc.rom_op(op, &mut recip_x)).collect::<Result<_, _>>()?;
            // The longest prefix shared with an earlier contiguous layout (worth a jump if long).
            let best = laid
                .iter()
                .map(|(l, start, tstarts)| (rom.iter().zip(l).take_while(|(x, y)| x == y).count(), *start, tstarts))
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
            return Err(HwError::Encode(format!("{} headers / {} term words exceed the ROM pointers", ops.len(), terms.len())));
        }
        Ok(UcodeImage { word_bits, acc_bits, rounding, lanes, ops, terms, shapes: enc.shapes.words, commands })
    }

    /// The ROM for a scaling plan with the default accumulator and `lanes` MAC lanes.
    pub fn for_plan(plan: &crate::qmodel::ScalingPlan, lanes: u32) -> Result<UcodeImage, HwError> {
        UcodeImage::new(&plan.formats, plan.rounding, crate::hw::default_acc_bits(plan.word_bits), lanes)
    }

    /// Width of this ROM's term words: [`term_bits`] of its lanes.
    pub fn term_bits(&self) -> usize {
        term_bits(self.lanes)
    }

    /// What the encoder made of `cmd`'s microcode (for checking [`UcodeImage::decode`]).
    pub fn expected(&self, formats: &[QFormat; Buf::COUNT], cmd: Command) -> Result<Vec<RomOp>, HwError> {
        let map = MemMap::new();
        let mut enc =
            Encoder { formats, word_bits: self.word_bits, acc_bits: self.acc_bits, lanes: self.lanes, map: map.clone(), shapes: Shapes::default() };
        for &w in &self.shapes {
            enc.shapes.intern(w)?;
        }
        let mut recip_x = [None; N_MEAS];
        let n = enc.shapes.words.len();
        let ops = cmd.compile(&map).ops.iter().map(|op| enc.rom_op(op, &mut recip_x)).collect::<Result<Vec<_>, _>>()?;
        if enc.shapes.words.len() != n {
            return Err(HwError::Encode("a shape missing from the table".into()));
        }
        Ok(ops)
    }

    /// Memory image files: `(ops hex, terms hex)`, one word per line (`$readmemh`).
    pub fn hex_files(&self) -> (String, String) {
        fn hex<T: std::fmt::LowerHex>(v: &[T], digits: usize) -> String {
            v.iter().map(|w| format!("{w:0digits$x}\n")).collect()
        }
        (hex(&self.ops, OP_BITS.div_ceil(4)), hex(&self.terms, self.term_bits().div_ceil(4)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hw::ucode::cycle_model;
    use crate::hw::ucode::test_plan::plan;
    use crate::hw::ucode::SUPPORTED_LANES;
    use qekf_core::qformat;

    #[test]
    fn lane_commands_are_the_first_commands_the_chunks_of_l_terms_and_the_scales() {
        let plan = plan(26);
        let map = MemMap::new();
        for lanes in SUPPORTED_LANES {
            let img = UcodeImage::for_plan(&plan, lanes).unwrap();
            for c in Command::ALL {
                let mut folded = 0u64;
                let want: u64 = c
                    .compile(&map)
                    .ops
                    .iter()
                    .map(|op| match op {
                        Op::Dot { out, addend, a, b, terms, subtract, .. } => {
                            // The addend folds (issue #14 part 3) where the last chunk has a free
                            // pair and +/-2^d, d = addend_shift - product_shift, is a W-bit operand
                            // (2^d for d <= 24; -2^25, the operand's minimum, in a subtracted dot).
                            let f = |x: Buf| plan.formats[x as usize];
                            let shape = DotShape::new(f(*a), f(*b), addend.map(|(x, _)| f(x)), f(*out));
                            let sh = LaneShifts::new(&shape).unwrap();
                            let d = sh.addend_shift as i64 - sh.product_shift as i64;
                            let fits = (0..=24).contains(&d) || (*subtract && d == 25);
                            let fold = addend.is_some() && fits && terms.len() % lanes as usize != 0;
                            folded += fold as u64;
                            let first = (addend.is_some() && !fold) || (addend.is_none() && (terms.is_empty() || *subtract));
                            first as u64 + terms.len().div_ceil(lanes as usize) as u64
                        }
                        Op::Scale { .. } => 1,
                        Op::Sqrt { .. } | Op::Recip { .. } => 0,
                    })
                    .sum();
                assert_eq!(img.lane_commands(c).unwrap(), want, "L = {lanes}, {c:?}");
                assert_eq!(cycle_model(&img, c, None).unwrap().lane_commands, want);
                // Every folded dot: a `Mul` first, its addend the last pair of its last chunk.
                let ops = img.decode(c).unwrap();
                let mut seen = 0;
                for op in &ops {
                    if let RomOp::Dot { first, reads, .. } = op {
                        let n = reads.iter().flatten().filter(|p| p.1 == FOLD_FIELD).count();
                        if n > 0 {
                            seen += 1;
                            assert_eq!((n, *first), (1, First::Mul), "{op:?}");
                            assert_eq!(reads.last().unwrap().last().unwrap().1, FOLD_FIELD, "{op:?}");
                        }
                    }
                }
                assert_eq!(seen, folded, "L = {lanes}, {c:?}: folded dots");
                // The plan's update has foldable dots at every L > 1 (P - G G^T: 14 terms).
                if lanes > 1 && c != Command::Predict {
                    assert!(folded > 0, "L = {lanes}, {c:?}: no dot folded");
                }
                if lanes == 1 {
                    assert_eq!(folded, 0);
                }
            }
        }
    }

    /// The exactness of a fold: `(x * k) << product_shift` is `x << addend_shift` (or its
    /// negation in a subtracted dot, whose commands subtract) for every W-bit x, exactly where
    /// [`fold_const`] allows it; the product stays within the 2W-bit pair product.
    #[test]
    fn a_folded_addend_is_exact_and_only_where_representable() {
        for w in [16u32, 26, 32] {
            let q = QFormat { word_bits: w, frac_bits: 0 };
            let xs = [q.min_raw() as i64, q.min_raw() as i64 + 1, -1, 0, 1, 12345 % (1 << (w - 2)), q.max_raw() as i64];
            for psh in 0..=MAX_SHIFT {
                for ash in 0..=MAX_SHIFT {
                    for sub in [false, true] {
                        let k = fold_const(w, (psh, ash, 0), sub);
                        let d = ash as i64 - psh as i64;
                        let fits = (0..=w as i64 - 2).contains(&d) || (sub && d == w as i64 - 1);
                        assert_eq!(k.is_some(), fits, "W = {w}, shifts {psh} {ash}, sub {sub}");
                        let Some(k) = k else { continue };
                        assert!(q.contains(k as i128), "{k} is a W-bit operand");
                        for &x in &xs {
                            let p = qformat::mul_exact(x, k);
                            assert!(p.abs() <= 1i128 << (2 * w - 2));
                            let v = if sub { -(p << psh) } else { p << psh };
                            assert_eq!(v, (x as i128) << ash, "W = {w}, x = {x}, shifts {psh} {ash}, sub {sub}");
                        }
                    }
                }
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
}
