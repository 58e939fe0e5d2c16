//! The host share of the innovation gate on the coprocessor, written once for every host (the
//! M3 driver, the model's coprocessor engine): with the command PAUSED after its innovation
//! phase (`regmap`: CTRL.GATE_EN, STATUS.PAUSED, CTRL.RESUME), read the words of S the gate
//! needs (its lower triangle over the update's rows: the leave-one-out tests condition each
//! group on the others, [`s_words`]), decide and exclude by
//! [`crate::program::gate`] on a scratch [`Memory`] (the very function the fixed-point model
//! runs between `innovation` and `finish`, so the decision and the excluded words are the
//! model's bit for bit), and write every word it excludes back at its [`MemMap`] address.

use crate::gate::{groups, Decision, Thresholds};
use crate::memmap::{Addr, MemMap};
use crate::program::{self, Arith, Memory};

/// The S words the gate reads over `rows` rows (6 or 14), as `(i, j)` with `j <= i`: the lower
/// triangle in row order (105 words for 14 rows, 21 for 6; none for a row count without groups).
pub fn s_words(rows: usize) -> impl Iterator<Item = (usize, usize)> {
    let n = if groups(rows).is_empty() { 0 } else { rows };
    (0..n).flat_map(|i| (0..=i).map(move |j| (i, j)))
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
    // The lower triangle is stored row by row: the words are consecutive from S's base.
    let s0 = map.s(0, 0);
    for (k, (i, j)) in s_words(rows).enumerate() {
        debug_assert_eq!(map.s(i, j), s0 + k as Addr);
        mem.s[i][j] = port.read_word(s0 + k as Addr)?;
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
    fn the_words_are_the_lower_triangle() {
        let w: [(usize, usize); 6] = [(0, 0), (1, 0), (1, 1), (2, 0), (2, 1), (2, 2)];
        assert!(s_words(6).take(6).eq(w.iter().copied()));
        assert_eq!(s_words(6).count(), 21);
        assert_eq!(s_words(14).count(), 105);
        assert!(s_words(14).all(|(i, j)| j <= i && i < 14));
        assert_eq!(s_words(5).count(), 0);
    }
}
