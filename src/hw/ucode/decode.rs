//! The decoder: the ROM words back to ops ([`UcodeImage::decode`]), the pointers walked as
//! the sequencer walks them (with each command's jump).

use super::encode::UcodeImage;
use super::format::{field, term_pairs, Command, CommandEntry, First, RomOp, FIRST_CLEAR, FIRST_LOAD, FIRST_MUL, KIND_DOT, KIND_RECIP, KIND_SQRT};
use crate::hw::HwError;

impl CommandEntry {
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

impl UcodeImage {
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
            let (kind, n, first, sub, shape, dst) =
                (field(h, 0, 2), field(h, 2, 4), field(h, 6, 2), field(h, 8, 1), field(h, 9, 5), field(h, 14, 12));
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
                    let reads = own.into_iter().map(Ok).chain((0..from_rom).map(|_| term(&mut t))).collect::<Result<_, _>>()?;
                    RomOp::Dot { first, subtract: sub == 1, commands: n, shape, dst, reads }
                }
                KIND_SQRT => RomOp::Sqrt { pivot: n, shape, dst, x: term(&mut t)?[0].0 },
                KIND_RECIP => RomOp::Recip { slot: n, dst, x: term(&mut t)?[0].0 },
                _ => {
                    let (num, inv) = term(&mut t)?[0];
                    RomOp::Scale { slot: n, shape, dst, num, inv }
                }
            });
            p = e.op_succ(p);
        }
        Ok(out)
    }

    /// The lane commands of `cmd` (one per term word of a dot, chunks of L terms, plus one
    /// per `Clear` and `Load` of `dst`; one per scale).
    pub fn lane_commands(&self, cmd: Command) -> Result<u64, HwError> {
        Ok(self.decode(cmd)?.iter().map(RomOp::lane_commands).sum())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hw::ucode::test_plan::plan;
    use crate::hw::ucode::{term_bits, SUPPORTED_LANES};
    use crate::qmodel::microcode::MemMap;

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
}
