//! What a ROM image costs: its words and bits, and the ECP5 block RAMs they fill
//! ([`RomSize`], [`UcodeImage::rom_size`]): the op ROM and the term generator's loop ROM
//! of the circuit, and the term ROM of one word per lane command they replaced.

use super::compact::{CompactImage, TABLE_BITS, TERM_LOOP_BITS};
use super::encode::UcodeImage;
use super::format::{OP_BITS, SHAPE_BITS};
use crate::hw::HwError;

/// The size of a ROM image ([`UcodeImage::rom_size`]): the op ROM and the term generator's
/// loop ROM of the circuit ([`super::CompactImage`]), and the term ROM of one word per lane
/// command it replaced.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RomSize {
    /// Op headers ([`OP_BITS`] each) and term loops ([`TERM_LOOP_BITS`] each), pad words
    /// included; the term words they stand for ([`term_bits`](super::term_bits) each, as the
    /// term ROM held them); index-table ([`TABLE_BITS`]) and shape-table entries
    /// ([`SHAPE_BITS`] each; both in logic, not block RAM).
    pub ops: usize,
    pub term_loops: usize,
    pub terms: usize,
    pub table: usize,
    pub shapes: usize,
    /// Total bits of the op ROM, the loop ROM and the tables.
    pub bits: usize,
    /// ECP5 DP16KD blocks of the op and loop ROMs (an estimate: [`dp16kd_blocks`]).
    pub dp16kd: usize,
    /// The same with the term ROM of one word per lane command instead of the loops.
    pub term_rom_bits: usize,
    pub term_rom_dp16kd: usize,
}

impl std::fmt::Display for RomSize {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "microcode: {} ops ({OP_BITS} bits), {} term loops ({TERM_LOOP_BITS} bits) for {} term words, index table {} x {TABLE_BITS}, {} shapes; {} bits ({:.2} Mbit), at most {} ECP5 DP16KD block RAMs (one aspect ratio per ROM); with a term word per lane command {} bits, {} DP16KD",
            self.ops,
            self.term_loops,
            self.terms,
            self.table,
            self.shapes,
            self.bits,
            self.bits as f64 / 1e6,
            self.dp16kd,
            self.term_rom_bits,
            self.term_rom_dp16kd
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
    [(16384, 1), (8192, 2), (4096, 4), (2048, 9), (1024, 18), (512, 36)]
        .iter()
        .map(|&(d, w)| depth.div_ceil(d) * width.div_ceil(w))
        .min()
        .unwrap_or(0)
}

impl UcodeImage {
    /// The microcode's size as the circuit holds it: op headers, the term generator's loops and
    /// tables, their bits, and an estimate of the ECP5 block RAMs they fill ([`dp16kd_blocks`]
    /// per ROM); and the term ROM's of one word per lane command, for comparison.
    pub fn rom_size(&self) -> Result<RomSize, HwError> {
        let c = CompactImage::new(self)?;
        let (ops, terms, shapes) = (self.ops.len(), self.terms.len(), self.shapes.len());
        let (tb, ob) = (self.term_bits(), OP_BITS);
        let tables = c.table.len() * TABLE_BITS + shapes * SHAPE_BITS;
        Ok(RomSize {
            ops,
            term_loops: c.loops.len(),
            terms,
            table: c.table.len(),
            shapes,
            bits: ops * ob + c.loops.len() * TERM_LOOP_BITS + tables,
            dp16kd: dp16kd_blocks(ops, ob) + dp16kd_blocks(c.loops.len(), TERM_LOOP_BITS),
            term_rom_bits: ops * ob + terms * tb + shapes * SHAPE_BITS,
            term_rom_dp16kd: dp16kd_blocks(ops, ob) + dp16kd_blocks(terms, tb),
        })
    }
}

#[cfg(test)]
mod tests {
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
}
