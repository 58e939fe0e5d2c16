//! What a ROM image costs: its words and bits, and the ECP5 block RAMs they fill
//! ([`RomSize`], [`UcodeImage::rom_size`]).

use super::encode::UcodeImage;
use super::format::{OP_BITS, SHAPE_BITS};

/// The size of a ROM image ([`UcodeImage::rom_size`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RomSize {
    /// Op headers ([`OP_BITS`] each), term words ([`term_bits`](super::term_bits) each), shape-table entries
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

impl UcodeImage {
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
