//! The host share of the innovation gate on the coprocessor, written once for every host (the
//! M3 driver, the model's coprocessor engine): with the command PAUSED after its innovation
//! phase (`regmap`: CTRL.GATE_EN, STATUS.PAUSED, CTRL.RESUME), read the words of S the gate
//! needs (each group's diagonal block, lower triangle: [`s_block_words`]), decide and exclude by
//! [`crate::program::gate`] on a scratch [`Memory`] (the very function the fixed-point model
//! runs between `innovation` and `finish`, so the decision and the excluded words are the
//! model's bit for bit), and write every word it excludes back at its [`MemMap`] address.

use crate::gate::{groups, Decision, Thresholds};
use crate::memmap::{Addr, MemMap};
use crate::program::{self, Arith, Memory};

/// The S words the gate reads over `rows` rows, as `(i, j)` with `j <= i`: every group's
/// diagonal block, lower triangle, in group and row order (24 words for 14 rows, 12 for 6).
pub fn s_block_words(rows: usize) -> impl Iterator<Item = (usize, usize)> {
    groups(rows).iter().flat_map(|g| g.rows().flat_map(move |i| (g.first..=i).map(move |j| (i, j))))
}

/// Word access to a coprocessor's matrix memory (raw W-bit words, sign-extended).
pub trait WordPort {
    type Error;
    fn read_word(&mut self, addr: Addr) -> Result<i64, Self::Error>;
    fn write_word(&mut self, addr: Addr, raw: i64) -> Result<(), Self::Error>;
}

/// The gate on a paused coprocessor: `mem.r` and `mem.nu` must hold the R~ and nu~ words the
/// host wrote for this update (`mem.s` is filled here from the port); `x` is the plan's
/// arithmetic (its formats convert the words to values, as in the model). Every word
/// [`program::exclude`] writes goes to the port at its address; the first error stops the
/// writes and is returned.
pub fn gate_paused<X: Arith<V = i64>, P: WordPort>(
    x: &mut X,
    mem: &mut Memory<i64, X::R>,
    map: &MemMap,
    rows: usize,
    th: &Thresholds,
    port: &mut P,
) -> Result<Decision, P::Error> {
    for (i, j) in s_block_words(rows) {
        mem.s[i][j] = port.read_word(map.s(i, j))?;
    }
    let mut failed = None;
    let d = program::gate(x, mem, rows, th, |w, v| {
        if failed.is_none() {
            failed = port.write_word(map.excluded(w), v).err();
        }
    });
    match failed {
        Some(e) => Err(e),
        None => Ok(d),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_block_words_are_each_groups_lower_triangle() {
        let w: [(usize, usize); 12] = [(0, 0), (1, 0), (1, 1), (2, 0), (2, 1), (2, 2), (3, 3), (4, 3), (4, 4), (5, 3), (5, 4), (5, 5)];
        assert!(s_block_words(6).eq(w.iter().copied()));
        assert_eq!(s_block_words(14).count(), 24);
        assert!(s_block_words(14).skip(12).eq([(6, 6), (7, 6), (7, 7), (8, 8), (9, 8), (9, 9), (10, 10), (11, 10), (11, 11), (12, 12), (13, 12), (13, 13)]));
        assert_eq!(s_block_words(5).count(), 0);
    }
}
