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
    /// The consecutive words from `addr` into `dst`, each sign-extended from the device's word
    /// length (a port may check and transfer the batch at once; the default reads them one by
    /// one). Words of a coprocessor's matrix memory fit an `i32`.
    fn read_words_i32(&mut self, addr: Addr, dst: &mut [i32]) -> Result<(), Self::Error> {
        for (k, d) in dst.iter_mut().enumerate() {
            *d = self.read_word(addr + k as Addr)? as i32;
        }
        Ok(())
    }
}

/// Most S words the gate reads ([`s_word_count`] of 14 rows).
pub const S_WORDS_MAX: usize = N_MEAS * (N_MEAS + 1) / 2;

/// The gate on a paused coprocessor: `mem.r` and `mem.nu` must hold the R~ and nu~ words the
/// host wrote for this update; `x` is the plan's arithmetic (its formats convert the words to
/// values, as in the model). The S words of [`s_words`] are read in one batch and decided on
/// where they are ([`program::gate_decision`], the model's decision bit for bit); every word
/// [`program::exclude`] then writes (into `mem`, a scratch memory) goes to the port at its
/// address. The first error stops the writes and is returned.
pub fn gate_paused<X: Arith<V = i64>, P: WordPort>(
    x: &mut X,
    mem: &mut Memory<i64, X::R>,
    map: &MemMap,
    rows: usize,
    th: &Thresholds,
    port: &mut P,
) -> Result<Decision, P::Error> {
    // The lower triangle is stored row by row: the words of `s_words` are consecutive from S's
    // base, row i from word i (i + 1) / 2.
    let mut s = [0i32; S_WORDS_MAX];
    let n = s_word_count(rows).min(S_WORDS_MAX);
    port.read_words_i32(map.s(0, 0), &mut s[..n])?;
    let d = program::gate_decision(x, |r, c| i64::from(s[r * (r + 1) / 2 + c]), &mem.nu, rows, th);
    let mut failed = None;
    program::exclude_rejected(x, mem, rows, &d, |w, v| {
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

    /// `gate_paused` reads exactly the words of `s_words`, in order, and decides on them as the
    /// model's gate does on the same words in its memory.
    #[test]
    fn the_gate_reads_s_words() {
        let map = MemMap::new();
        for rows in [6, 14, 5] {
            for th in [crate::gate::Thresholds::OPEN, crate::gate::Thresholds { gyro: 1e-9, acc: 1e-9, marker: 1e-9 }] {
                let mut x = crate::datapath::FixedArith::new(
                    [crate::qformat::QFormat::new(26, 10).unwrap(); crate::program::Buf::COUNT],
                    crate::qformat::Rounding::Nearest,
                );
                let mut mem = Memory::default();
                mem.nu = core::array::from_fn(|r| 3 + r as i64);
                let mut model = mem.clone();
                let mut port = Recorder(std::vec::Vec::new(), (0..14).map(|i| map.s(i, i)).collect());
                let d = gate_paused(&mut x, &mut mem, &map, rows, &th, &mut port).unwrap();
                let want: std::vec::Vec<Addr> = s_words(rows).map(|(i, j)| map.s(i, j)).collect();
                assert_eq!(port.0, want, "{rows} rows");
                for (i, j) in s_words(rows) {
                    model.s[i][j] = if i == j { DIAG } else { 1 };
                }
                let m = program::gate(&mut x, &mut model, rows, &th, |_, _| {});
                assert_eq!(d, m, "{rows} rows, {th:?}");
                assert_eq!(d.rejected != 0, th.gyro < 1.0 && rows != 5, "{d:?}");
                assert_eq!((mem.m, mem.nu), (model.m, model.nu), "the exclusions");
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
