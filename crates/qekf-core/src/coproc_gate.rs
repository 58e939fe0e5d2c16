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
use crate::program::{self, Arith, Memory, N_MEAS};

/// The S words the gate reads over `rows` rows (6 or 14), as `(i, j)` with `j <= i`: the lower
/// triangle in row order (105 words for 14 rows, 21 for 6; none for a row count without groups).
pub fn s_words(rows: usize) -> impl Iterator<Item = (usize, usize)> {
    let n = if groups(rows).is_empty() { 0 } else { rows };
    (0..n).flat_map(|i| (0..=i).map(move |j| (i, j)))
}

/// How many words [`s_words`] gives: `n (n + 1) / 2` for the rows with groups.
pub fn s_word_count(rows: usize) -> usize {
    let n = if groups(rows).is_empty() { 0 } else { rows };
    n * (n + 1) / 2
}

/// Word access to a coprocessor's matrix memory (raw W-bit words, sign-extended).
pub trait WordPort {
    type Error;
    fn read_word(&mut self, addr: Addr) -> Result<i64, Self::Error>;
    fn write_word(&mut self, addr: Addr, raw: i64) -> Result<(), Self::Error>;
    /// The lower triangle of the first `n` rows of `dst` (`dst[i][j]`, `j <= i`) from the
    /// consecutive words from `addr`, row by row (a port may check and transfer the batch at
    /// once; the default reads the words one by one).
    fn read_lower_triangle(&mut self, addr: Addr, n: usize, dst: &mut [[i64; N_MEAS]; N_MEAS]) -> Result<(), Self::Error> {
        let mut a = addr;
        for (i, row) in dst.iter_mut().enumerate().take(n) {
            for d in &mut row[..=i] {
                *d = self.read_word(a)?;
                a += 1;
            }
        }
        Ok(())
    }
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
    // The lower triangle is stored row by row: the words of `s_words` are consecutive from S's
    // base.
    let n = if groups(rows).is_empty() { 0 } else { rows.min(N_MEAS) };
    port.read_lower_triangle(map.s(0, 0), n, &mut mem.s)?;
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
    extern crate std;
    use super::*;

    /// A port that records the addresses it is asked for; its words: `diag` at the diagonal
    /// addresses of S, 1 elsewhere (a positive definite S).
    struct Recorder(std::vec::Vec<Addr>, std::vec::Vec<Addr>);

    const DIAG: i64 = 1000;

    impl WordPort for Recorder {
        type Error = ();
        fn read_word(&mut self, addr: Addr) -> Result<i64, ()> {
            self.0.push(addr);
            Ok(if self.1.contains(&addr) { DIAG } else { 1 })
        }
        fn write_word(&mut self, _addr: Addr, _raw: i64) -> Result<(), ()> {
            Ok(())
        }
    }

    /// `gate_paused` reads exactly the words of `s_words`, in order, into S's lower triangle.
    #[test]
    fn the_gate_reads_s_words() {
        let map = MemMap::new();
        for rows in [6, 14, 5] {
            let mut x = crate::datapath::FixedArith::new([crate::qformat::QFormat::new(26, 10).unwrap(); crate::program::Buf::COUNT], crate::qformat::Rounding::Nearest);
            let mut mem = Memory::default();
            let mut port = Recorder(std::vec::Vec::new(), (0..14).map(|i| map.s(i, i)).collect());
            let d = gate_paused(&mut x, &mut mem, &map, rows, &crate::gate::Thresholds::OPEN, &mut port).unwrap();
            assert_eq!(d.rejected, 0);
            let want: std::vec::Vec<Addr> = s_words(rows).map(|(i, j)| map.s(i, j)).collect();
            assert_eq!(port.0, want, "{rows} rows");
            for (i, j) in s_words(rows) {
                assert_eq!(mem.s[i][j], if i == j { DIAG } else { 1 }, "S[{i}][{j}]");
            }
        }
    }

    #[test]
    fn the_words_are_the_lower_triangle() {
        let w: [(usize, usize); 6] = [(0, 0), (1, 0), (1, 1), (2, 0), (2, 1), (2, 2)];
        assert!(s_words(6).take(6).eq(w.iter().copied()));
        assert_eq!(s_words(6).count(), 21);
        assert_eq!(s_words(14).count(), 105);
        assert!(s_words(14).all(|(i, j)| j <= i && i < 14));
        assert_eq!(s_words(5).count(), 0);
        for rows in 0..=14 {
            assert_eq!(s_word_count(rows), s_words(rows).count(), "{rows} rows");
        }
    }
}
